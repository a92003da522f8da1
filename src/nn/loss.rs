//! The double-DQN TD target and the loss (DESIGN section 4, paper eq. 11):
//!
//! ```text
//! a* = argmax_a Q_main(s', a);  y = r + gamma * (1 - terminal) * Q_target(s', a*)
//! L  = mean over the batch of (y - Q_main(s, a))^2      (option: Huber, delta 1)
//! ```

use super::cpu::{self, Real};
use super::spec::NetSpec;
use serde::{Deserialize, Serialize};

/// Which regression loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    /// Mean squared error (the paper).
    #[default]
    Mse,
    /// Huber with delta 1 (`torch.nn.functional.smooth_l1_loss`).
    Huber,
}

impl LossKind {
    /// 0 = mse, 1 = huber (the code the WGSL kernels take).
    pub fn code(self) -> u32 {
        match self {
            LossKind::Mse => 0,
            LossKind::Huber => 1,
        }
    }
}

/// TD targets y [B] for next windows `s2` [B, n, D], rewards `r`, discounts `gamma` and
/// terminal flags `done` (1.0 = terminal, no bootstrap), both nets in eval mode.
pub fn td_target<T: Real>(spec: &NetSpec, main: &[T], target: &[T], s2: &[T], r: &[T], gamma: &[T], done: &[T]) -> Vec<T> {
    let a = spec.actions;
    let (qm, qt) = cpu::forward2(spec, main, target, s2);
    (0..r.len())
        .map(|i| {
            let best = cpu::argmax(&qm[i * a..(i + 1) * a]);
            r[i] + gamma[i] * (T::of(1.0) - done[i]) * qt[i * a + best]
        })
        .collect()
}
