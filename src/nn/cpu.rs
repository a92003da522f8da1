//! The native CPU backend's network passes, in f32: the fast lane-wise path ([`super::fast`])
//! wherever it applies, else the per-sample reference ([`super::reference`]), which computes
//! the same functions (tests/nn_fast_vs_reference.rs checks that they agree).

use super::shared::LossKind;
use super::spec::NetSpec;
use super::{fast, reference};

pub use super::shared::{argmax, Dropout};

/// Q-values `[B, A]` of a batch of windows `x` [B, n, D]: eval mode (`drop` = None) on the fast
/// path, train mode (`drop` = Some; sample indices are positions in this batch) on the
/// reference.
pub fn forward(spec: &NetSpec, w: &[f32], x: &[f32], drop: Option<Dropout>) -> Vec<f32> {
    match drop {
        None => fast::forward(spec, w, x),
        Some(_) => reference::forward(spec, w, x, drop),
    }
}

/// Eval-mode Q `[B, A]` of two nets (e.g. main and target) on the same windows `x` [B, n, D].
pub fn forward2(spec: &NetSpec, a: &[f32], b: &[f32], x: &[f32]) -> (Vec<f32>, Vec<f32>) {
    fast::forward2(spec, a, b, x)
}

/// Loss (mean over the batch) of Q(s, a) against the targets `y` and its gradient (length P):
/// the fast path when its per-lane gradients fit in cache ([`fast::lane_gradients_fit`]), else
/// the reference. `s` [B, n, D], `actions` `[B]`, `y` `[B]`.
pub fn loss_and_grad(
    spec: &NetSpec,
    w: &[f32],
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    kind: LossKind,
    drop: Option<Dropout>,
) -> (f32, Vec<f32>) {
    if fast::lane_gradients_fit(spec) {
        fast::loss_and_grad(spec, w, s, actions, y, kind, drop)
    } else {
        reference::loss_and_grad(spec, w, s, actions, y, kind, drop)
    }
}
