//! The device abstraction the training loop runs over: the same five operations on the native
//! CPU backend ([`CpuBackend`]) and on a wgpu device ([`crate::agent::gpu_backend`]), with the
//! same buffers and semantics, so a CPU run reproduces a GPU run from the same seed.

use super::replay::{GoalRule, NStep, Ring};
use super::AgentError;
use crate::env::{EnvCpu, EpisodeSummary, MapBank, OBS_DIM};
use crate::nn::{cpu, Batch, CpuUpdater, NetSpec};
use rayon::prelude::*;

/// What the loop reads back at a log interval (the only readbacks in the loop).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogCounters {
    /// Episodes finished since the last log, with their statistics.
    pub episodes: EpisodeSummary,
    /// Mean loss over the updates since the last log (NaN without updates).
    pub loss: f64,
    /// Mean over the N environments of max_a Q_main(window, a) at the last act, in reward
    /// units (divided by the reward scale).
    pub mean_q: f64,
    /// Updates since the last log.
    pub updates: u64,
}

/// Parameters and optimiser state: what a checkpoint holds.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnerState {
    pub main: Vec<f32>,
    pub target: Vec<f32>,
    /// Adam moments (zeros for SGD) and the optimiser's step count.
    pub adam_m: Vec<f32>,
    pub adam_v: Vec<f32>,
    pub opt_steps: u32,
}

/// One device's implementation of the loop's steps. Shapes: N environments, windows
/// [N, n, D] (D = 11 + k^2 + v^2 with a k x k occupancy patch and v x v visit marks), Q [N, 8], the replay ring
/// [replay_steps * N] transitions.
pub trait Backend {
    /// 1. act: the main net (eval mode) on every env's window, then epsilon-greedy actions.
    fn act(&mut self, epsilon: f32) -> Result<(), AgentError>;
    /// 2. step: every env steps with its action and writes the transition into the ring.
    fn step(&mut self) -> Result<(), AgentError>;
    /// 3. learn: one double-DQN update on the ring slots `slots` [B], with hindsight relabelling
    ///    by the words `relabel` [B] ([`Ring::draw_relabel`]; empty: none relabelled) and the
    ///    importance weights `weight` [B] of prioritised replay (empty: 1 each).
    fn learn(&mut self, slots: &[u32], relabel: &[u32], weight: &[f32]) -> Result<(), AgentError>;
    /// The per-sample losses `[B]` (unweighted) of the update before the last [`Backend::learn`],
    /// once (None before the second update, or when taken already). One update behind, so that
    /// the GPU backend reads a copy that finished while the last update still runs, and the
    /// host never waits for the update it just submitted. Only kept when the backend was built
    /// with prioritised replay on (`priority_alpha` > 0); None otherwise.
    fn previous_losses(&mut self) -> Result<Option<Vec<f32>>, AgentError>;
    /// The learning rate of the next updates (the loop's schedule).
    fn set_lr(&mut self, lr: f32);
    /// 4. target sync: hard copy (`tau` = None) or Polyak with rate `tau`.
    fn sync_target(&mut self, tau: Option<f32>) -> Result<(), AgentError>;
    /// 5. log: read back and clear the counters.
    fn read_log(&mut self) -> Result<LogCounters, AgentError>;
    /// The learner's parameters and optimiser state.
    fn learner_state(&mut self) -> Result<LearnerState, AgentError>;
    /// Replace the learner's parameters and optimiser state (resume).
    fn load_learner_state(&mut self, s: &LearnerState) -> Result<(), AgentError>;
    /// "cpu", "software" or "gpu", and the adapter's name ("native" for the CPU).
    fn device(&self) -> (String, String);
    /// Replace the map bank by `bank`, built under the run's env config and with the same
    /// number of maps, padded size and total pair count as the bank the backend was built with
    /// ([`crate::env::BankSize`]; [`MapBank::with_shape`] makes such banks), else an error and
    /// nothing changes. The bank's buffers are rewritten in place. Every env begins a new episode
    /// at its current iteration on the new bank, as after an auto-reset (its unfinished episode
    /// is not counted in the statistics); the replay ring is kept: its transitions stay valid
    /// and windows never reach back past an episode start.
    fn replace_bank(&mut self, bank: MapBank) -> Result<(), AgentError>;
    /// From the next update on, regress on `targets` instead of the TD target (`exact_targets`;
    /// the native CPU backend only, an error elsewhere). The update still runs the target
    /// forwards on s' (their result is multiplied by 0), so its cost stays that of a TD update.
    fn set_exact_targets(&mut self, targets: ExactTargets) -> Result<(), AgentError>;
}

/// Why a wgpu backend refuses exact targets.
pub const EXACT_TARGETS_CPU_ONLY: &str = "exact_targets = true runs on the cpu device only (--device cpu)";

/// Exact learning targets (`exact_targets`, a diagnostic): Q*(cell, a) of the value-iteration
/// optimum of one map and goal, in reward units.
#[derive(Clone, Debug, PartialEq)]
pub struct ExactTargets {
    /// The map's width.
    pub width: u32,
    /// `[height * width * 8]`: Q*(cell, a) at `(y * width + x) * 8 + a` (0 for blocked cells).
    pub q_star: Vec<f32>,
}

/// The native CPU backend: [`EnvCpu`] for the envs and the ring, [`CpuUpdater`] for learning,
/// both parallel over environments / samples with fixed-order reductions.
pub struct CpuBackend {
    pub env: EnvCpu,
    pub learner: CpuUpdater,
    pub ring: Ring,
    /// Reward multiplier of the TD target (Q-values are in reward units times this).
    pub reward_scale: f32,
    /// Acting windows [N, n, D].
    windows: Vec<f32>,
    /// The learning batch, its buffers reused from update to update (s and s' are megabytes at
    /// B = 512 with a patch: allocating them afresh cost page faults and zeroing every update).
    batch: Batch,
    loss_sum: f64,
    updates: u64,
    /// With `keep_losses`, the per-sample losses of the update before the last one
    /// ([`Backend::previous_losses`]; the last one's are the learner's `losses`).
    keep_losses: bool,
    previous_losses: Option<Vec<f32>>,
    /// With `exact_targets`: the targets that replace the TD target.
    exact: Option<ExactTargets>,
}

impl CpuBackend {
    /// Targets of at most `n_step` transitions (`TrainConfig::n_step`, as the GPU backend takes
    /// it). The window rows have the env's occupancy patch and visit marks; the learner's net must
    /// read 11 + k^2 + v^2 floats per row (`TrainConfig::net_spec` of the same config does).
    pub fn new(env: EnvCpu, learner: CpuUpdater, reward_scale: f32, n_step: usize) -> Self {
        let n = env.n();
        let window = learner.spec.window;
        let (patch, visits, route) = (env.cfg.patch as usize, env.cfg.visits as usize, env.cfg.route);
        let ring = Ring { envs: n, rows: env.cfg.capacity / n, window, n_step, patch, visits, route };
        assert_eq!(
            learner.spec.obs,
            ring.row_len(),
            "the net reads {} floats per observation, the env with patch = {}, visits = {} and route = {} gives {}",
            learner.spec.obs,
            ring.patch,
            ring.visits,
            ring.route,
            ring.row_len()
        );
        CpuBackend {
            windows: vec![0.0; n * window * ring.row_len()],
            batch: Batch::default(),
            exact: None,
            env,
            learner,
            ring,
            reward_scale,
            loss_sum: 0.0,
            updates: 0,
            keep_losses: false,
            previous_losses: None,
        }
    }

    /// Keep each update's per-sample losses for [`Backend::previous_losses`] (prioritised replay).
    pub fn keep_losses(mut self) -> Self {
        self.keep_losses = true;
        self
    }

    pub fn spec(&self) -> &NetSpec {
        &self.learner.spec
    }
}

impl Backend for CpuBackend {
    fn act(&mut self, epsilon: f32) -> Result<(), AgentError> {
        let wl = self.ring.window * self.ring.row_len();
        let (ring, env) = (&self.ring, &self.env);
        self.windows.par_chunks_mut(wl).enumerate().for_each(|(e, w)| {
            let s = &env.state[e];
            ring.act_window(&env.ring, s.iteration as u64, e, s.step, &env.obs[e * OBS_DIM..(e + 1) * OBS_DIM], env.occupancy[e], w);
        });
        self.env.q = cpu::forward(&self.learner.spec, &self.learner.main, &self.windows, None);
        self.env.set_epsilon(epsilon);
        self.env.act();
        Ok(())
    }

    fn step(&mut self) -> Result<(), AgentError> {
        self.env.step();
        Ok(())
    }

    fn learn(&mut self, slots: &[u32], relabel: &[u32], weight: &[f32]) -> Result<(), AgentError> {
        let rule = GoalRule::new(&self.env.params);
        self.ring.check_relabel(relabel, slots.len(), &rule).map_err(AgentError::Invalid)?;
        check_weights(weight, slots.len())?;
        let relabel = (!relabel.is_empty()).then_some((relabel, &rule));
        gather_into(&self.ring, &self.env.ring, slots, relabel, self.reward_scale, &mut self.batch);
        self.batch.weight.clear();
        self.batch.weight.extend_from_slice(weight);
        if let Some(t) = &self.exact {
            // target r + gamma (1 - done) max Q' with done = 1: Q*(cell of o_t, a) itself
            for (i, &slot) in slots.iter().enumerate() {
                let tr = &self.env.ring[slot as usize];
                let (x, y) = crate::env::cpu::unpack_pos(tr.pos);
                self.batch.r[i] = t.q_star[((y * t.width + x) * 8 + tr.action) as usize] * self.reward_scale;
                self.batch.done[i] = 1.0;
            }
        }
        if self.keep_losses && !self.learner.losses.is_empty() {
            // the losses of the update before this one (none before the first)
            self.previous_losses = Some(std::mem::take(&mut self.learner.losses));
        }
        let stats = self.learner.update(&self.batch);
        self.loss_sum += stats.loss as f64;
        self.updates += 1;
        Ok(())
    }

    fn previous_losses(&mut self) -> Result<Option<Vec<f32>>, AgentError> {
        Ok(self.previous_losses.take())
    }

    fn set_lr(&mut self, lr: f32) {
        self.learner.cfg.optim.lr = lr;
        self.learner.opt.cfg.lr = lr;
    }

    fn sync_target(&mut self, tau: Option<f32>) -> Result<(), AgentError> {
        match tau {
            None => self.learner.sync_target(),
            Some(t) => {
                for (tp, mp) in self.learner.target.iter_mut().zip(&self.learner.main) {
                    *tp += t * (mp - *tp);
                }
            }
        }
        Ok(())
    }

    fn read_log(&mut self) -> Result<LogCounters, AgentError> {
        let episodes = self.env.stats();
        self.env.clear_stats();
        let a = self.learner.spec.actions;
        let mean_q = self.env.q.chunks(a).map(|q| q.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64).sum::<f64>()
            / self.env.n() as f64
            / self.reward_scale as f64;
        let loss = if self.updates == 0 { f64::NAN } else { self.loss_sum / self.updates as f64 };
        let out = LogCounters { episodes, loss, mean_q, updates: self.updates };
        self.loss_sum = 0.0;
        self.updates = 0;
        Ok(out)
    }

    fn learner_state(&mut self) -> Result<LearnerState, AgentError> {
        let l = &self.learner;
        Ok(LearnerState {
            main: l.main.clone(),
            target: l.target.clone(),
            adam_m: l.opt.m.clone(),
            adam_v: l.opt.v.clone(),
            opt_steps: l.opt.t,
        })
    }

    fn load_learner_state(&mut self, s: &LearnerState) -> Result<(), AgentError> {
        let l = &mut self.learner;
        l.main.copy_from_slice(&s.main);
        l.target.copy_from_slice(&s.target);
        l.opt.m.copy_from_slice(&s.adam_m);
        l.opt.v.copy_from_slice(&s.adam_v);
        l.opt.t = s.opt_steps;
        l.updates = s.opt_steps;
        Ok(())
    }

    fn device(&self) -> (String, String) {
        ("cpu".into(), "native".into())
    }

    fn set_exact_targets(&mut self, targets: ExactTargets) -> Result<(), AgentError> {
        self.exact = Some(targets);
        Ok(())
    }

    fn replace_bank(&mut self, bank: MapBank) -> Result<(), AgentError> {
        Ok(self.env.replace_bank(bank)?)
    }
}

/// Importance weights of a batch of `batch` samples: none (empty) or one finite, non-negative
/// weight per sample.
pub fn check_weights(weight: &[f32], batch: usize) -> Result<(), AgentError> {
    if !weight.is_empty() && weight.len() != batch {
        return Err(AgentError::Invalid(format!("{} importance weights for a batch of {batch}", weight.len())));
    }
    match weight.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
        Some(w) => Err(AgentError::Invalid(format!("importance weight {w} is not a finite number >= 0"))),
        None => Ok(()),
    }
}

/// [`Ring::gather_relabelled`] into `batch` (its buffers reused; the importance weights left
/// as they are), with the n-step targets and the windows computed in parallel over chunks of
/// samples (the same batch, bit for bit); each chunk first touches the ring transitions its
/// samples read ([`Ring::touch_sample`]), so their cache misses overlap.
fn gather_into(
    ring: &Ring,
    slots_ring: &[crate::env::Transition],
    slots: &[u32],
    relabel: Option<(&[u32], &GoalRule)>,
    reward_scale: f32,
    batch: &mut Batch,
) {
    const CHUNK: usize = 32;
    let wl = ring.window * ring.row_len();
    let b = slots.len();
    let word = |i: usize| relabel.map_or(super::replay::NO_RELABEL, |(w, _)| w[i]);
    // every float of a window is written (Ring::state_window, Ring::next_window)
    batch.s.resize(b * wl, 0.0);
    batch.s2.resize(b * wl, 0.0);
    let targets: Vec<NStep> = batch
        .s
        .par_chunks_mut(CHUNK * wl)
        .zip(batch.s2.par_chunks_mut(CHUNK * wl))
        .zip(slots.par_chunks(CHUNK))
        .enumerate()
        .flat_map_iter(|(c, ((w, w2), chunk))| {
            let first = c * CHUNK;
            let touched =
                chunk.iter().enumerate().fold(0, |a, (k, &slot)| a ^ ring.touch_sample(slots_ring, slot as usize, word(first + k)));
            std::hint::black_box(touched);
            let mut out = Vec::with_capacity(chunk.len());
            for (k, &slot) in chunk.iter().enumerate() {
                let (slot, i) = (slot as usize, first + k);
                let (target, goal) = ring.sample_target(slots_ring, slot, relabel.map(|(w, rule)| (w[i], rule)));
                let (w, w2) = (&mut w[k * wl..(k + 1) * wl], &mut w2[k * wl..(k + 1) * wl]);
                ring.state_window(slots_ring, slot, w);
                ring.next_window(slots_ring, target.last, w2);
                if let (Some(g), Some((_, rule))) = (goal, relabel) {
                    ring.relabel_windows(slots_ring, slot, target.last, g, rule, w, w2);
                }
                out.push(target);
            }
            out
        })
        .collect();
    batch.a.clear();
    batch.a.extend(slots.iter().map(|&slot| slots_ring[slot as usize].action));
    batch.r.clear();
    batch.r.extend(targets.iter().map(|t| t.ret * reward_scale));
    batch.gamma.clear();
    batch.gamma.extend(targets.iter().map(|t| t.gamma));
    batch.done.clear();
    batch.done.extend(targets.iter().map(|t| t.terminal as f32));
}

/// The backend of a run: the native CPU backend, or the GPU-resident one on a wgpu device
/// ([`crate::agent::GpuBackend`]), both built from the same config and task, with the same
/// initial parameters (`spec.init(seed)`), so the two reproduce each other.
pub fn make_backend(
    device: crate::gpu::Selected,
    cfg: &super::TrainConfig,
    task: &super::TrainTask,
) -> Result<Box<dyn Backend>, AgentError> {
    let gpu = matches!(device, crate::gpu::Selected::Wgpu(_));
    super::memory::MemoryEstimate::new(cfg, task, gpu).check(&device, cfg)?;
    let env_cfg = cfg.env_config();
    // the maps' movers travel with the bank (none: empty sets)
    let none = crate::map::Movers::default();
    let refs: Vec<(&crate::map::Grid, &crate::map::pairs::PairTable, &crate::map::Movers)> =
        task.maps.iter().enumerate().map(|(i, (_, g, t))| (g, t, task.movers_of(i).unwrap_or(&none))).collect();
    let bank = crate::env::MapBank::with_movers(&refs, &env_cfg)?;
    let spec = cfg.net_spec();
    match device {
        crate::gpu::Selected::Cpu => {
            let env = EnvCpu::new(bank, &env_cfg)?;
            let learner = CpuUpdater::new(&spec, cfg.update_config(), cfg.seed);
            let backend = CpuBackend::new(env, learner, cfg.reward_scale, cfg.n_step);
            Ok(Box::new(if cfg.priority_alpha > 0.0 { backend.keep_losses() } else { backend }))
        }
        crate::gpu::Selected::Wgpu(ctx) => Ok(Box::new(super::GpuBackend::new(*ctx, &bank, cfg)?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`gather_into`] a batch whose buffers held other values: s held a larger batch of NaNs
    /// (every float must be overwritten), s' nothing, the rest a batch of 7.
    fn gather(
        ring: &Ring,
        slots_ring: &[crate::env::Transition],
        slots: &[u32],
        relabel: Option<(&[u32], &GoalRule)>,
        reward_scale: f32,
    ) -> Batch {
        let wl = ring.window * ring.row_len();
        let mut batch = Batch {
            s: vec![f32::NAN; 2 * slots.len() * wl],
            a: vec![u32::MAX; 7],
            r: vec![f32::NAN; 7],
            done: vec![2.0; 7],
            ..Batch::default()
        };
        gather_into(ring, slots_ring, slots, relabel, reward_scale, &mut batch);
        batch
    }

    /// The parallel gather of the CPU backend gives the batch of `Ring::gather` (and of
    /// `Ring::gather_relabelled` with half the samples relabelled), also into reused buffers.
    #[test]
    fn parallel_gather_equals_the_ring_gather() {
        use rand::SeedableRng;
        let (bank, mut cfg, q) = crate::env::bench::setup(64).unwrap();
        (cfg.capacity, cfg.goal_scale) = (64 * 20, 8.0);
        let mut env = EnvCpu::new(bank, &cfg).unwrap();
        env.q.copy_from_slice(&q);
        env.set_epsilon(0.5);
        env.run(30, true);
        let slots: Vec<u32> = (0..300u32).map(|i| (i * 7919) % (64 * 20)).collect();
        for n_step in [1, 3, 8] {
            let ring = Ring { envs: 64, rows: 20, window: 8, n_step, patch: 0, visits: 0, route: false };
            assert_eq!(gather(&ring, &env.ring, &slots, None, 0.01), ring.gather(&env.ring, &slots, 0.01), "n_step = {n_step}");
            let words = ring.draw_relabel(&mut rand::rngs::StdRng::seed_from_u64(5), 30, &slots, 0.5, 8);
            let relabel = Some((&words[..], &GoalRule::new(&env.params)));
            let want = ring.gather_relabelled(&env.ring, &slots, relabel, 0.01);
            assert_eq!(gather(&ring, &env.ring, &slots, relabel, 0.01), want, "n_step = {n_step}, relabelled");
            assert_ne!(want, ring.gather(&env.ring, &slots, 0.01), "n_step = {n_step}: relabelling changed nothing");
        }
        // with a 5x5 occupancy patch and 3x3 visit marks: rows of 45 floats, 11, then 25 patch
        // bits, then 9 visit bits (at least the own cell in every row that holds an observation)
        let grid = crate::env::bench::random_grid(20, 20, 0.2, 7);
        let table = crate::map::pairs::PairTable::random(&grid, 64, 3, 7).unwrap();
        (cfg.patch, cfg.visits) = (5, 3);
        let mut env = EnvCpu::new(crate::env::MapBank::new(&[(&grid, &table)], &cfg).unwrap(), &cfg).unwrap();
        env.q.copy_from_slice(&q);
        env.set_epsilon(0.5);
        env.run(30, true);
        let ring = Ring { envs: 64, rows: 20, window: 8, n_step: 3, patch: 5, visits: 3, route: false };
        let b = gather(&ring, &env.ring, &slots, None, 0.01);
        assert_eq!(b, ring.gather(&env.ring, &slots, 0.01));
        assert_eq!(b.s.len(), 300 * 8 * 45);
        let set: f32 = b.s.chunks(45).map(|r| r[11..36].iter().sum::<f32>()).sum();
        assert!(set > 300.0 * 8.0, "{set} patch floats set");
        let rows = b.s.chunks(45).filter(|r| r[..11].iter().any(|v| *v != 0.0));
        let (rows, marks) = rows.fold((0, 0.0), |(n, m), r| (n + 1, m + r[36..].iter().sum::<f32>()));
        assert!(rows > 500 && marks > 1.5 * rows as f32, "{marks} visit floats set in {rows} observation rows");
        assert!(b.s.chunks(45).all(|r| r[..11].iter().all(|v| *v == 0.0) || r[36 + 4] == 1.0), "a row without its own cell marked");
    }

    /// With exact targets set, an update's batch holds r = Q*(cell of o_t, a) x reward_scale and
    /// done = 1 for every sample, so its TD target is Q* itself; the windows and actions are the
    /// ones the TD update drew.
    #[test]
    fn exact_targets_replace_the_td_target() {
        let (bank, mut cfg, q) = crate::env::bench::setup(64).unwrap();
        cfg.capacity = 64 * 20;
        let mut env = EnvCpu::new(bank, &cfg).unwrap();
        env.q.copy_from_slice(&q);
        env.set_epsilon(0.5);
        env.run(30, true);
        let tc = super::super::TrainConfig::default();
        let learner = CpuUpdater::new(&tc.net_spec(), tc.update_config(), 0);
        let mut backend = CpuBackend::new(env, learner, 0.01, 3);
        let slots: Vec<u32> = (0..200u32).map(|i| (i * 7919) % (64 * 20)).collect();
        backend.learn(&slots, &[], &[]).unwrap();
        let td = backend.batch.clone();
        let q_star: Vec<f32> = (0..20 * 20 * 8).map(|j| j as f32 * 0.25 - 100.0).collect();
        backend.set_exact_targets(ExactTargets { width: 20, q_star: q_star.clone() }).unwrap();
        backend.learn(&slots, &[], &[]).unwrap();
        let b = &backend.batch;
        assert_eq!((&b.s, &b.s2, &b.a), (&td.s, &td.s2, &td.a));
        for (i, &slot) in slots.iter().enumerate() {
            let tr = &backend.env.ring[slot as usize];
            let (x, y) = crate::env::cpu::unpack_pos(tr.pos);
            assert_eq!(b.r[i], q_star[((y * 20 + x) * 8 + tr.action) as usize] * 0.01, "sample {i} at ({x}, {y})");
            assert_eq!(b.done[i], 1.0, "sample {i}");
        }
        assert!(b.r.iter().zip(&td.r).filter(|(e, t)| e != t).count() > 190, "the targets did not change");
        let l = &backend.learner;
        let y = crate::nn::loss::td_target(&l.spec, &l.main, &l.target, &b.s2, &b.r, &b.gamma, &b.done);
        assert_eq!(y, b.r);
    }
}
