//! The GPU-resident backend: the loop's five operations as WGSL kernels on a wgpu device
//! (hardware GPU or the software adapter), with the semantics of [`CpuBackend`]
//! (`super::backend`), which is its reference.
//!
//! Everything lives on the device: env state, observations and the replay ring ([`EnvGpu`]),
//! the acting windows and the batch gather ([`ReplayGpu`]), the nets, Adam state and batch
//! buffers ([`GpuUpdater`]). Per iteration the host writes epsilon (16 bytes) and, per update,
//! the B ring slots it drew (B * 4 bytes, and B * 4 more for the relabel words while hindsight
//! relabelling is on, B * 4 more for the importance weights with prioritised replay); it reads
//! back only in [`Backend::read_log`] (episode statistics, the loss sum, Q [N, 8] for the mean
//! max-Q) and [`Backend::learner_state`], and with prioritised replay each update's B
//! per-sample losses one update later ([`Backend::previous_losses`]).
//!
//! Submits: commands are recorded into one pending encoder and submitted only when the host
//! must write a buffer that recorded commands read (epsilon, the slots, the Polyak rate), before
//! an update (the updater submits its own pass) and before any readback. A non-learning
//! iteration is one submit (act windows, eval forward, epsilon-greedy, env step); a learning
//! iteration is two: that one with the gather added, then the update (the loss accumulation and
//! the Polyak step ride with the next iteration's submit), and with prioritised replay a third,
//! the copy of the update's per-sample losses into a staging buffer ([`LaggedReadback`]). Measured on lavapipe with the default
//! config (N = 32, B = 128), on a busy machine: an update 8-10 ms (7 dispatches then, 8 since the head's own entry point; docs/BENCHMARKS.md).
//!
//! [`CpuBackend`]: super::backend::CpuBackend

use super::backend::{Backend, LearnerState, LogCounters};
use super::config::TrainConfig;
use super::replay::Ring;
use super::AgentError;
use crate::env::MapBank;
use crate::gpu::env::EnvGpu;
use crate::gpu::kernel::{read_back, LaggedReadback};
use crate::gpu::nn::{EvalForward, GpuUpdater};
use crate::gpu::replay::ReplayGpu;
use crate::gpu::{GpuContext, GpuError};
use crate::nn::NetSpec;

/// Buffer layouts smaller than the adapter's limits would give, so that tests exercise the
/// split ring and workgroups that take several tiles on small runs.
#[derive(Clone, Debug, Default)]
pub struct Layout {
    /// Most bytes per part of the replay ring (None: one storage binding's worth).
    pub ring_part_bytes: Option<u64>,
    /// Most workgroups of the train kernel (None: as many as the budgets allow).
    pub max_rows: Option<usize>,
}

/// The training loop's device operations on a wgpu device.
pub struct GpuBackend {
    pub ctx: GpuContext,
    pub env: EnvGpu,
    pub learner: GpuUpdater,
    pub replay: ReplayGpu,
    /// Reward multiplier of the TD target (Q-values are in reward units times this).
    pub reward_scale: f32,
    /// Eval forward of the main net from the acting windows into the env's Q [N, 8].
    act_forward: EvalForward,
    pending: Option<wgpu::CommandEncoder>,
    /// Whether the pending commands include an env act (which reads the epsilon uniform).
    pending_act: bool,
    tau: Option<f32>,
    updates: u64,
    /// Each update's per-sample losses, read one update later (prioritised replay only).
    losses: Option<LaggedReadback>,
}

impl GpuBackend {
    /// Envs over `bank` with `cfg.env_config()` (N = envs, a ring of `cfg.ring_rows()` x envs
    /// transitions), a learner for `cfg.net_spec()` initialised as the CPU backend's
    /// (`spec.init(seed)`, target = main) with batches of `cfg.batch`, rewards multiplied by
    /// `cfg.reward_scale` in the TD target, n-step targets of at most `cfg.n_step` transitions.
    pub fn new(ctx: GpuContext, bank: &MapBank, cfg: &TrainConfig) -> Result<Self, AgentError> {
        Self::with_layout(ctx, bank, cfg, &Layout::default())
    }

    /// [`GpuBackend::new`] with buffer layouts forced smaller than the adapter allows (tests).
    pub fn with_layout(ctx: GpuContext, bank: &MapBank, cfg: &TrainConfig, layout: &Layout) -> Result<Self, AgentError> {
        let (env_cfg, spec) = (&cfg.env_config(), &cfg.net_spec());
        let (update, seed, batch, reward_scale) = (cfg.update_config(), cfg.seed, cfg.batch, cfg.reward_scale);
        let env = EnvGpu::with_ring_parts(&ctx, bank, env_cfg, layout.ring_part_bytes)?;
        let learner = GpuUpdater::with_max_rows(&ctx, spec, update, batch, &spec.init(seed), layout.max_rows)?;
        let replay = ReplayGpu::new(&ctx, &env, &learner, reward_scale, cfg.n_step)?;
        let act_forward = learner.eval_forward(&ctx, &replay.windows, &env.q, env.n)?;
        let losses = (cfg.priority_alpha > 0.0).then(|| LaggedReadback::new(&ctx, "per-sample losses", batch as u64 * 4));
        Ok(GpuBackend {
            ctx,
            env,
            learner,
            replay,
            reward_scale,
            act_forward,
            pending: None,
            pending_act: false,
            tau: None,
            updates: 0,
            losses,
        })
    }

    pub fn spec(&self) -> &NetSpec {
        self.learner.spec()
    }

    /// Ring geometry (N envs, rows per env, window).
    pub fn ring(&self) -> Ring {
        self.replay.ring
    }

    /// Record a compute pass into the pending encoder.
    fn record(&mut self, label: &str, f: impl FnOnce(&Self, &mut wgpu::ComputePass<'_>)) {
        let mut enc = self
            .pending
            .take()
            .unwrap_or_else(|| self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("gpu backend") }));
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes: None });
            f(self, &mut pass);
        }
        self.pending = Some(enc);
    }

    /// Submit the pending commands, if any (does not wait).
    pub fn flush(&mut self) {
        if let Some(enc) = self.pending.take() {
            self.ctx.queue.submit([enc.finish()]);
        }
        self.pending_act = false;
    }

    fn read<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, count: usize) -> Result<Vec<T>, GpuError> {
        read_back(&self.ctx, buf, count)
    }
}

impl Backend for GpuBackend {
    fn set_lr(&mut self, lr: f32) {
        self.learner.cfg.optim.lr = lr;
    }

    fn act(&mut self, epsilon: f32) -> Result<(), AgentError> {
        // a recorded act of the previous iteration reads the old epsilon
        if self.pending_act {
            self.flush();
        }
        self.env.set_epsilon(&self.ctx, epsilon);
        self.record("act", |b, pass| {
            b.replay.encode_act_window(pass);
            b.act_forward.encode(&b.learner.kernels, pass);
            b.env.encode_act(pass);
        });
        self.pending_act = true;
        Ok(())
    }

    fn step(&mut self) -> Result<(), AgentError> {
        self.record("step", |b, pass| b.env.encode_step(pass));
        Ok(())
    }

    fn learn(&mut self, slots: &[u32], relabel: &[u32], weight: &[f32]) -> Result<(), AgentError> {
        super::backend::check_weights(weight, slots.len())?;
        // every gather recorded before has been submitted (below), so the slots may be replaced
        self.replay.write_slots(&self.ctx, slots)?;
        self.replay.write_relabel(&self.ctx, relabel)?;
        self.record("gather", |b, pass| b.replay.encode_gather(pass));
        self.flush();
        self.learner.set_weights(&self.ctx, weight)?;
        self.learner.update(&self.ctx);
        if let Some(l) = self.losses.as_mut() {
            l.push(&self.ctx, self.learner.loss_buffer());
        }
        self.record("loss", |b, pass| b.replay.encode_loss_add(pass));
        self.updates += 1;
        Ok(())
    }

    fn previous_losses(&mut self) -> Result<Option<Vec<f32>>, AgentError> {
        match self.losses.as_mut() {
            Some(l) => Ok(l.take_previous(&self.ctx)?),
            None => Ok(None),
        }
    }

    fn sync_target(&mut self, tau: Option<f32>) -> Result<(), AgentError> {
        match tau {
            None => {
                self.flush();
                self.learner.sync_target(&self.ctx);
            }
            Some(t) => {
                if self.tau != Some(t) {
                    self.flush();
                    self.replay.set_tau(&self.ctx, t);
                    self.tau = Some(t);
                }
                self.record("polyak", |b, pass| b.replay.encode_polyak(pass));
                if let (wt, Some(wtu)) = self.learner.target_buffers() {
                    let bytes = self.learner.spec().num_params() as u64 * 4;
                    self.pending.as_mut().expect("recorded above").copy_buffer_to_buffer(wt, 0, wtu, 0, bytes);
                }
            }
        }
        Ok(())
    }

    fn read_log(&mut self) -> Result<LogCounters, AgentError> {
        self.flush();
        let episodes = self.env.stats(&self.ctx)?;
        self.env.clear_stats(&self.ctx);
        let a = self.spec().actions;
        let q: Vec<f32> = self.read(&self.env.q, self.env.n * a)?;
        // the same expression as the CPU backend's
        let mean_q = q.chunks(a).map(|q| q.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64).sum::<f64>()
            / self.env.n as f64
            / self.reward_scale as f64;
        let loss = if self.updates == 0 { f64::NAN } else { self.replay.take_loss_sum(&self.ctx)? / self.updates as f64 };
        let out = LogCounters { episodes, loss, mean_q, updates: self.updates };
        self.updates = 0;
        Ok(out)
    }

    fn learner_state(&mut self) -> Result<LearnerState, AgentError> {
        self.flush();
        let p = self.spec().num_params();
        let (w, _) = self.learner.main_buffers();
        let (wt, _) = self.learner.target_buffers();
        let (m, v) = self.learner.adam_buffers();
        Ok(LearnerState {
            main: self.read(w, p)?,
            target: self.read(wt, p)?,
            adam_m: self.read(m, p)?,
            adam_v: self.read(v, p)?,
            opt_steps: self.learner.updates,
        })
    }

    fn load_learner_state(&mut self, s: &LearnerState) -> Result<(), AgentError> {
        self.flush();
        let p = self.spec().num_params();
        for (name, len) in [("main", s.main.len()), ("target", s.target.len()), ("adam_m", s.adam_m.len()), ("adam_v", s.adam_v.len())] {
            if len != p {
                return Err(AgentError::Invalid(format!("learner state: {name} has {len} values, the net has {p} parameters")));
            }
        }
        self.learner.set_params(&self.ctx, &s.main)?;
        self.learner.set_target(&self.ctx, &s.target)?;
        let (m, v) = self.learner.adam_buffers();
        self.ctx.queue.write_buffer(m, 0, bytemuck::cast_slice(&s.adam_m));
        self.ctx.queue.write_buffer(v, 0, bytemuck::cast_slice(&s.adam_v));
        self.learner.updates = s.opt_steps;
        Ok(())
    }

    fn set_exact_targets(&mut self, _targets: super::backend::ExactTargets) -> Result<(), AgentError> {
        Err(AgentError::BadInput(super::backend::EXACT_TARGETS_CPU_ONLY.into()))
    }

    fn replace_bank(&mut self, bank: MapBank) -> Result<(), AgentError> {
        // recorded steps must run on the old bank
        self.flush();
        Ok(self.env.replace_bank(&self.ctx, &bank)?)
    }

    fn device(&self) -> (String, String) {
        let kind = if self.ctx.info.device_type == wgpu::DeviceType::Cpu { "software" } else { "gpu" };
        (kind.into(), self.ctx.info.name.clone())
    }
}
