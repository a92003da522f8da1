//! The native CPU backend's network passes, in f32: the batch-major passes of
//! [`super::batched`] (matrix products over chunks of samples), which compute the functions of
//! the per-sample reference [`super::reference`] (tests/nn_fast_vs_reference.rs checks that they
//! agree). They replaced the lane-wise passes (8 samples per vector, one matrix-vector product
//! per sample and step), which were slower at every net and batch size measured
//! (docs/BENCHMARKS_NN.md). This module only names them for the backend; shapes and modes are
//! documented on the functions in [`super::batched`].

pub use super::batched::{forward, forward2, loss_and_grad, weighted_loss_and_grad};
pub use super::shared::{argmax, Dropout};
