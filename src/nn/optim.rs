//! Optimisers over the flat parameter buffer and global gradient-norm clipping, as PyTorch's
//! `torch.optim.SGD`, `torch.optim.Adam` (no weight decay, no amsgrad) and
//! `torch.nn.utils.clip_grad_norm_`. The WGSL optimiser kernel uses the same formulas and the
//! same per-step coefficients ([`adam_coeffs`]).

use serde::{Deserialize, Serialize};

/// Which optimiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum OptimKind {
    /// Plain SGD (the paper).
    Sgd,
    /// Adam (the default).
    #[default]
    Adam,
}

/// Optimiser settings (DESIGN section 4 defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub kind: OptimKind,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// Global gradient-norm clip; 0 turns clipping off.
    pub clip: f32,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig { kind: OptimKind::Adam, lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, clip: 10.0 }
    }
}

/// Adam's per-step coefficients for step `t` (1-based): (lr / (1 - beta1^t), sqrt(1 - beta2^t)),
/// computed in f64 on the host and handed to the kernel as f32.
pub fn adam_coeffs(cfg: &OptimConfig, t: u32) -> (f32, f32) {
    let bc1 = 1.0 - (cfg.beta1 as f64).powi(t as i32);
    let bc2 = 1.0 - (cfg.beta2 as f64).powi(t as i32);
    ((cfg.lr as f64 / bc1) as f32, bc2.sqrt() as f32)
}

/// The clip factor for gradient norm `norm`: max_norm / (norm + 1e-6) when that is below 1,
/// else 1 (`clip_grad_norm_`). `max_norm` 0 = no clipping.
pub fn clip_scale(norm: f32, max_norm: f32) -> f32 {
    if max_norm <= 0.0 {
        return 1.0;
    }
    let c = max_norm / (norm + 1e-6);
    if c < 1.0 {
        c
    } else {
        1.0
    }
}

/// The L2 norm of `g`, summed in f32 in index order.
pub fn grad_norm(g: &[f32]) -> f32 {
    let mut s = 0.0f32;
    for x in g {
        s += x * x;
    }
    s.sqrt()
}

/// Optimiser state for one network.
#[derive(Clone, Debug)]
pub struct Optimizer {
    pub cfg: OptimConfig,
    /// Adam's first and second moments (unused by SGD).
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// Steps taken so far.
    pub t: u32,
}

impl Optimizer {
    pub fn new(cfg: OptimConfig, params: usize) -> Self {
        Optimizer { cfg, m: vec![0.0; params], v: vec![0.0; params], t: 0 }
    }

    /// One step on `w` with gradient `g` multiplied by `scale` (the clip factor).
    pub fn step(&mut self, w: &mut [f32], g: &[f32], scale: f32) {
        self.t += 1;
        let c = self.cfg;
        match c.kind {
            OptimKind::Sgd => {
                for (p, gi) in w.iter_mut().zip(g) {
                    *p -= c.lr * (gi * scale);
                }
            }
            OptimKind::Adam => {
                let (step_size, bc2_sqrt) = adam_coeffs(&c, self.t);
                for i in 0..w.len() {
                    let gi = g[i] * scale;
                    self.m[i] = c.beta1 * self.m[i] + (1.0 - c.beta1) * gi;
                    self.v[i] = c.beta2 * self.v[i] + (1.0 - c.beta2) * gi * gi;
                    let denom = self.v[i].sqrt() / bc2_sqrt + c.eps;
                    w[i] -= step_size * (self.m[i] / denom);
                }
            }
        }
    }
}
