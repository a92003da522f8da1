//! The native CPU backend's network passes, in f32: the batch-major passes of
//! [`super::batched`] (matrix products over chunks of samples), which compute the functions of
//! the per-sample reference [`super::reference`] (tests/nn_fast_vs_reference.rs checks that they
//! agree). They replaced the lane-wise passes (8 samples per vector, one matrix-vector product
//! per sample and step), which were slower at every net and batch size measured
//! (docs/BENCHMARKS_NN.md).

use super::batched;
use super::shared::LossKind;
use super::spec::NetSpec;

pub use super::shared::{argmax, Dropout};

/// Q-values `[B, A]` of a batch of windows `x` [B, n, D]: eval mode (`drop` = None) or train
/// mode (`drop` = Some; sample indices are positions in this batch).
pub fn forward(spec: &NetSpec, w: &[f32], x: &[f32], drop: Option<Dropout>) -> Vec<f32> {
    batched::forward(spec, w, x, drop)
}

/// Eval-mode Q `[B, A]` of two nets (e.g. main and target) on the same windows `x` [B, n, D].
pub fn forward2(spec: &NetSpec, a: &[f32], b: &[f32], x: &[f32]) -> (Vec<f32>, Vec<f32>) {
    batched::forward2(spec, a, b, x)
}

/// Loss (mean over the batch) of Q(s, a) against the targets `y` and its gradient (length P).
/// `s` [B, n, D], `actions` `[B]`, `y` `[B]`.
pub fn loss_and_grad(
    spec: &NetSpec,
    w: &[f32],
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    kind: LossKind,
    drop: Option<Dropout>,
) -> (f32, Vec<f32>) {
    batched::loss_and_grad(spec, w, s, actions, y, kind, drop)
}
