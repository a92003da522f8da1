//! The double-DQN TD target and the loss (DESIGN section 4, paper eq. 11):
//!
//! ```text
//! a* = argmax_a Q_main(s', a);  y = r + gamma * (1 - terminal) * Q_target(s', a*)
//! L  = mean over the batch of (y - Q_main(s, a))^2      (option: Huber, delta 1)
//! (option: advantage learning, y - alpha (max_b Q_main(s, b) - Q_main(s, a)), [`Loss`])
//! ```
//!
//! [`td_target`] runs on the CPU backend's passes ([`cpu`]); the loss kind and the loss of one
//! sample ([`loss_term`]) live in [`super::shared`], next to what the reference and the
//! batch-major path share, and are re-exported here.

use super::cpu;
use super::spec::NetSpec;

pub use super::shared::{loss_term, Loss, LossKind};

/// TD targets y `[B]` for next windows `s2` [B, n, D], rewards `r`, discounts `gamma` and
/// terminal flags `done` (1.0 = terminal, no bootstrap), both nets in eval mode.
pub fn td_target(spec: &NetSpec, main: &[f32], target: &[f32], s2: &[f32], r: &[f32], gamma: &[f32], done: &[f32]) -> Vec<f32> {
    let a = spec.actions;
    let (qm, qt) = cpu::forward2(spec, main, target, s2);
    (0..r.len())
        .map(|i| {
            let best = cpu::argmax(&qm[i * a..(i + 1) * a]);
            r[i] + gamma[i] * (1.0 - done[i]) * qt[i * a + best]
        })
        .collect()
}
