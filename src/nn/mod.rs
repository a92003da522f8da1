//! The Q-network (DESIGN section 4): its spec and flat parameter layout ([`spec`]); the plain
//! per-sample forward and backward ([`reference`], generic over f32/f64, pinned against torch
//! and checked against finite differences); the same passes batch-major in f32, as matrix
//! products over chunks of samples ([`batched`], checked against the reference); what those two
//! share ([`shared`]: float trait, transposed weights, dropout masks, per-sample loss); the CPU
//! backend's passes ([`cpu`]); the
//! double-DQN target ([`loss`]); optimisers and clipping ([`optim`]); one full update on the
//! CPU ([`CpuUpdater`]; the GPU one is [`crate::gpu::nn::GpuUpdater`]) and the benchmark
//! (`bench`).

pub mod batched;
pub mod bench;
pub mod cpu;
pub mod loss;
pub mod optim;
pub mod reference;
pub mod shared;
pub mod spec;

pub use optim::{OptimConfig, OptimKind, Optimizer};
pub use shared::{Loss, LossGrad, LossKind};
pub use spec::{Model, NetSpec, TensorInfo};

use rand::{RngExt, SeedableRng};

/// A batch of replay transitions: windows s and s' [B, n, D], actions `[B]`, rewards `[B]`,
/// discounts `[B]`, terminal flags `[B]` (1.0 = terminal) and importance weights `[B]` of
/// prioritised replay (empty = 1 each).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub s: Vec<f32>,
    pub a: Vec<u32>,
    pub r: Vec<f32>,
    pub gamma: Vec<f32>,
    pub done: Vec<f32>,
    pub s2: Vec<f32>,
    pub weight: Vec<f32>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.a.len()
    }
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    /// Random transitions for tests and benchmarks: observations uniform in [0, 1), rewards
    /// in [-1, 1), gamma 0.99, 5% terminal.
    pub fn random(spec: &NetSpec, b: usize, seed: u64) -> Batch {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let wl = spec.window_len();
        let mut s: Vec<f32> = (0..b * wl).map(|_| rng.random_range(0.0..1.0)).collect();
        let mut s2: Vec<f32> = (0..b * wl).map(|_| rng.random_range(0.0..1.0)).collect();
        // a few windows start mid-episode: leading observations zero, as the gather writes them
        for i in (0..b).step_by(7) {
            let k = i % spec.window;
            s[i * wl..i * wl + k * spec.obs].fill(0.0);
            s2[i * wl..i * wl + k * spec.obs].fill(0.0);
        }
        Batch {
            s,
            a: (0..b).map(|_| rng.random_range(0..spec.actions as u32)).collect(),
            r: (0..b).map(|_| rng.random_range(-1.0..1.0)).collect(),
            gamma: vec![0.99; b],
            done: (0..b).map(|_| if rng.random_range(0.0..1.0) < 0.05 { 1.0 } else { 0.0 }).collect(),
            s2,
            weight: Vec::new(),
        }
    }
}

/// Settings of one double-DQN update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateConfig {
    pub loss: Loss,
    pub optim: OptimConfig,
    /// Seed of the dropout masks (the iteration is the update counter).
    pub dropout_seed: u32,
}

impl Default for UpdateConfig {
    fn default() -> Self {
        UpdateConfig { loss: LossKind::Mse.into(), optim: OptimConfig::default(), dropout_seed: 0x5eed }
    }
}

/// What one update reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateStats {
    pub loss: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// The CPU backend's double-DQN learner: main and target parameters, optimiser state.
pub struct CpuUpdater {
    pub spec: NetSpec,
    pub cfg: UpdateConfig,
    pub main: Vec<f32>,
    pub target: Vec<f32>,
    pub opt: Optimizer,
    /// Updates done so far (the dropout iteration of the next one).
    pub updates: u32,
    /// The last update's per-sample losses `[B]` (unweighted).
    pub losses: Vec<f32>,
}

impl CpuUpdater {
    /// Main net from `spec.init(seed)`, target = main.
    pub fn new(spec: &NetSpec, cfg: UpdateConfig, seed: u64) -> Self {
        let main = spec.init(seed);
        CpuUpdater {
            spec: spec.clone(),
            cfg,
            target: main.clone(),
            opt: Optimizer::new(cfg.optim, main.len()),
            main,
            updates: 0,
            losses: Vec::new(),
        }
    }

    /// The dropout of the next update's train forward (None when p = 0).
    pub fn dropout(&self) -> Option<cpu::Dropout> {
        (self.spec.dropout > 0.0).then_some(cpu::Dropout { p: self.spec.dropout, seed: self.cfg.dropout_seed, iteration: self.updates })
    }

    /// The gradient (before clipping) and loss the next update would use.
    pub fn loss_and_grad(&self, b: &Batch) -> (f32, Vec<f32>) {
        let out = self.weighted_loss_and_grad(b);
        (out.loss, out.grad)
    }

    /// The next update's losses and gradient, weighted by the batch's importance weights.
    fn weighted_loss_and_grad(&self, b: &Batch) -> LossGrad<f32> {
        let y = loss::td_target(&self.spec, &self.main, &self.target, &b.s2, &b.r, &b.gamma, &b.done);
        cpu::weighted_loss_and_grad(&self.spec, &self.main, &b.s, &b.a, &y, &b.weight, self.cfg.loss, self.dropout())
    }

    /// One update: TD target, loss and gradient, clipping, optimiser step.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        let LossGrad { loss, per_sample, grad } = self.weighted_loss_and_grad(b);
        let norm = optim::grad_norm(&grad);
        let scale = optim::clip_scale(norm, self.cfg.optim.clip);
        self.opt.step(&mut self.main, &grad, scale);
        self.updates += 1;
        self.losses = per_sample;
        UpdateStats { loss, grad_norm: norm }
    }

    /// target <- main.
    pub fn sync_target(&mut self) {
        self.target.copy_from_slice(&self.main);
    }
}
