//! Host side of `shaders/replay*.wgsl`: the replay-ring windows on the device, the twin of
//! [`crate::agent::replay::Ring`] (same functions, same shapes), plus two small kernels of the
//! training loop. Pipelines and bind groups are built once in [`ReplayGpu::new`]:
//!
//! - `act_window` (N * n invocations): the acting windows `[N, n, D]` (D = 11 + k^2 + v^2 with a
//!   k x k occupancy patch and v x v visit marks) from the env state (step-in-episode, iteration), the current observations
//!   and occupancy words and the ring, as [`Ring::act_window`]; the eval forward reads them.
//! - `gather` (B * n invocations): for the B ring slots uploaded with [`ReplayGpu::write_slots`]
//!   (B * 4 bytes per update), s, s' `[B, n, D]`, actions `[B]` and `[R * reward_scale, G,
//!   done, 0]` `[B]` (the n-step target, [`Ring::n_step_target`]) written straight into the
//!   updater's batch buffers, as [`Ring::sample_windows`] and [`Ring::gather`], bit for bit;
//!   with the relabel words `[B]` of [`ReplayGpu::write_relabel`] (hindsight goals, B * 4 bytes
//!   per update while relabelling is on) as [`Ring::gather_relabelled`].
//! - `loss_add` (1 invocation): adds the last update's mean loss to a device accumulator (Kahan
//!   sum, no float atomics, nothing read back per update).
//! - `polyak` (P invocations): target <- target + tau (main - target).
//!
//! The ring may be split over several bindings ([`SplitArray`]): the two kernels that read it
//! get its declarations and `ring_word(slot, w)` generated for its number of parts.

use super::env::EnvGpu;
use super::kernel::{read_back, storage_from, storage_zeroed, uniform_from, Binding, Kernel};
use super::nn::GpuUpdater;
use super::shader::{self, compose_with, Const, Generated, Module, WORKGROUP_SIZE};
use super::split::{SplitArray, SplitLayout};
use super::{GpuContext, GpuError};
use crate::agent::replay::{GoalRule, Ring, GOAL_OBS, MAX_N_STEP, NO_RELABEL};
use crate::env::{EnvState, Transition, OBS_DIM, PATCH_WORDS, ROUTE_FLOATS, ROUTE_WORD};
use bytemuck::{Pod, Zeroable};
use std::mem::{offset_of, size_of};

/// `struct Replay` of replay.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct ReplayParams {
    pub envs: u32,
    pub rows: u32,
    pub window: u32,
    /// Samples of the gather (B), or parameters of the Polyak update (P).
    pub count: u32,
    pub reward_scale: f32,
    pub tau: f32,
    /// Most transitions of one n-step target (the gather).
    pub n_step: u32,
    /// 1.0, read at run time: the gather multiplies each discounted reward by it before the
    /// add, so a compiler that fuses that multiply-add rounds as the CPU does (replay_gather.wgsl).
    pub one: f32,
}

/// `struct Hindsight` of replay_gather.wgsl: the reward rule of relabelled samples ([`GoalRule`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct HindsightParams {
    pub r_goal: f32,
    pub pen_cardinal: f32,
    pub pen_diagonal: f32,
    pub gamma_goal: f32,
    pub goal_inv_scale: f32,
    pub _pad: [u32; 3],
}

impl HindsightParams {
    pub fn new(rule: &GoalRule) -> Self {
        HindsightParams {
            r_goal: rule.r_goal,
            pen_cardinal: rule.pen_cardinal,
            pen_diagonal: rule.pen_diagonal,
            gamma_goal: rule.gamma_goal,
            goal_inv_scale: rule.goal_inv_scale,
            _pad: [0; 3],
        }
    }
}

/// The layout constants of the replay kernels, taken from the Rust structs (word offsets), for
/// windows with a patch of side `patch`, visit marks of side `visits` (0 = off) and the route
/// on or off: D = 11 + patch^2 + visits^2 (+ 8 with the route) floats per window row.
pub fn consts(patch: usize, visits: usize, route: bool) -> Vec<Const> {
    let w = |bytes: usize| bytes / 4;
    let route_floats = if route { ROUTE_FLOATS } else { 0 };
    vec![
        Const::u32("D", crate::env::input_dim(patch as u32, visits as u32, route)),
        Const::u32("OBS", OBS_DIM),
        Const::u32("PATCH_FLOATS", patch * patch),
        Const::u32("VISIT_FLOATS", visits * visits),
        Const::u32("ROUTE_FLOATS", route_floats),
        Const::u32("PATCH_SIDE", patch),
        Const::u32("PATCH_WORDS", PATCH_WORDS),
        Const::u32("ROUTE_WORD", ROUTE_WORD),
        Const::u32("T_OCC", w(offset_of!(Transition, occupancy))),
        Const::u32("T_NEXT_OCC", w(offset_of!(Transition, next_occupancy))),
        Const::u32("TW", w(size_of::<Transition>())),
        Const::u32("T_OBS", w(offset_of!(Transition, obs))),
        Const::u32("T_NEXT", w(offset_of!(Transition, next_obs))),
        Const::u32("T_ACTION", w(offset_of!(Transition, action))),
        Const::u32("T_REWARD", w(offset_of!(Transition, reward))),
        Const::u32("T_GAMMA", w(offset_of!(Transition, gamma))),
        Const::u32("T_TERMINAL", w(offset_of!(Transition, terminal))),
        Const::u32("T_TRUNCATED", w(offset_of!(Transition, truncated))),
        Const::u32("T_STEP", w(offset_of!(Transition, step))),
        Const::u32("T_POS", w(offset_of!(Transition, pos))),
        Const::u32("T_NEXT_POS", w(offset_of!(Transition, next_pos))),
        Const::u32("GOAL_OBS", GOAL_OBS),
        Const::u32("NO_RELABEL", NO_RELABEL as usize),
        Const::u32("SW", w(size_of::<EnvState>())),
        Const::u32("S_STEP", w(offset_of!(EnvState, step))),
        Const::u32("S_ITER", w(offset_of!(EnvState, iteration))),
    ]
}

/// The source of one replay kernel: replay.wgsl (the struct), then `kernels` (the ring helpers
/// for the kernels that read the ring, and the kernel's bindings and entry point); for a kernel
/// that reads the ring, its parts (bindings from `ring.1`, read-only) and `ring_word`. Window
/// rows carry a patch of side `patch`, visit marks of side `visits` (0 = off) and the route or
/// not; the gather also gets route.wgsl (a relabelled goal has its own route).
pub(crate) fn kernel_source(
    label: &str,
    kernel: &[Module],
    ring: Option<(&SplitLayout, u32)>,
    patch: usize,
    visits: usize,
    route: bool,
) -> String {
    let gathers = kernel.contains(&shader::REPLAY_GATHER);
    let modules: Vec<Module> =
        std::iter::once(shader::REPLAY).chain(gathers.then_some(shader::ROUTE)).chain(kernel.iter().copied()).collect();
    let mut consts = consts(patch, visits, route);
    let mut generated: Vec<Generated> = Vec::new();
    if let Some((r, first)) = ring {
        consts.push(r.part_const("ring"));
        let decls = r.declarations("ring", "u32", Binding::ReadOnly, first);
        let word = r.accessor("ring", "fn ring_word(slot: u32, w: u32) -> u32", "slot", "return {part}[{i} * TW + w];");
        generated.push(SplitArray::generated("replay ring parts", &[decls, word]));
    }
    compose_with(label, WORKGROUP_SIZE, &modules, &consts, &generated)
}

/// The replay kernels of one trainer, bound to its env and updater buffers.
pub struct ReplayGpu {
    pub ring: Ring,
    pub batch: usize,
    pub params: ReplayParams,
    /// Acting windows [N, n, D].
    pub windows: wgpu::Buffer,
    /// Ring slots of the next gather [B].
    pub slots: wgpu::Buffer,
    /// Relabel words of the next gather [B] (all [`NO_RELABEL`] while `relabelling` is false).
    pub relabel: wgpu::Buffer,
    /// The reward rule of relabelled samples.
    pub rule: GoalRule,
    /// Whether `relabel` holds words other than [`NO_RELABEL`].
    relabelling: std::cell::Cell<bool>,
    /// Loss accumulator [sum, compensation, 0, 0].
    pub loss_acc: wgpu::Buffer,
    polyak_uniform: wgpu::Buffer,
    // uniforms only the bind groups below read, kept with them
    _act_uniform: wgpu::Buffer,
    _gather_uniform: wgpu::Buffer,
    _hindsight_uniform: wgpu::Buffer,
    act_window: Kernel,
    gather: Kernel,
    loss_add: Kernel,
    polyak: Kernel,
    act_group: wgpu::BindGroup,
    gather_group: wgpu::BindGroup,
    loss_group: wgpu::BindGroup,
    polyak_group: wgpu::BindGroup,
    /// Parameters P of the net.
    params_len: usize,
}

impl ReplayGpu {
    /// Kernels over `env`'s state, observations and ring, writing `learner`'s batch buffers for
    /// batches of `learner.batch` slots with n-step targets of at most `n_step` transitions,
    /// returns multiplied by `reward_scale`.
    pub fn new(ctx: &GpuContext, env: &EnvGpu, learner: &GpuUpdater, reward_scale: f32, n_step: usize) -> Result<Self, GpuError> {
        let n = env.n;
        let spec = learner.spec();
        let (patch, visits, route) = (env.cfg.patch as usize, env.cfg.visits as usize, env.cfg.route);
        let d = crate::env::input_dim(env.cfg.patch, env.cfg.visits, route);
        if spec.obs != d {
            return Err(GpuError::Invalid(format!(
                "the net reads {} observation floats, the env with patch = {patch}, visits = {visits} and route = {route} gives {d} (11 + patch^2 + visits^2, + 8 with the route)",
                spec.obs
            )));
        }
        if !(1..=MAX_N_STEP).contains(&n_step) {
            return Err(GpuError::Invalid(format!("n_step = {n_step} is outside 1..={MAX_N_STEP}")));
        }
        let ring = Ring { envs: n, rows: env.cfg.capacity / n, window: spec.window, n_step, patch, visits, route };
        if ring.rows + 1 < ring.window + n_step {
            return Err(GpuError::Invalid(format!(
                "the replay ring holds {} steps per env, fewer than window + n_step - 1 = {}",
                ring.rows,
                ring.window + n_step - 1
            )));
        }
        let batch = learner.batch;
        let p = spec.num_params();
        let base = ReplayParams {
            envs: n as u32,
            rows: ring.rows as u32,
            window: ring.window as u32,
            count: 0,
            reward_scale,
            tau: 0.0,
            n_step: n_step as u32,
            one: 1.0,
        };
        let params = ReplayParams { count: batch as u32, ..base };
        let act_uniform = uniform_from(ctx, "replay act params", &[base])?;
        let gather_uniform = uniform_from(ctx, "replay gather params", &[params])?;
        let polyak_uniform = uniform_from(ctx, "replay polyak params", &[ReplayParams { count: p as u32, ..base }])?;
        let windows = storage_zeroed(ctx, "replay act windows", (n * ring.window * ring.row_len() * 4) as u64)?;
        let slots = storage_zeroed(ctx, "replay slots", (batch * 4) as u64)?;
        let rule = GoalRule::of(&env.cfg);
        let hindsight_uniform = uniform_from(ctx, "replay hindsight params", &[HindsightParams::new(&rule)])?;
        let relabel = storage_from(ctx, "replay relabel words", &vec![NO_RELABEL; batch])?;
        let loss_acc = storage_zeroed(ctx, "replay loss accumulator", 16)?;

        use Binding::{ReadOnly as R, ReadWrite as W, Uniform as U};
        let build = |label: &'static str, entry: &str, modules: &[Module], bindings: &[Binding], ring: Option<(&SplitLayout, u32)>| {
            Kernel::new(ctx, label, &kernel_source(label, modules, ring, patch, visits, route), entry, bindings)
        };
        let ring_helpers = shader::REPLAY_RING;
        let parts = &env.ring;
        let with_ring = |fixed: &[Binding]| -> Vec<Binding> { fixed.iter().copied().chain(parts.bindings(R)).collect() };
        let act_window = build(
            "replay.act_window",
            "act_window",
            &[ring_helpers, shader::REPLAY_ACT_WINDOW],
            &with_ring(&[U, R, R, W, R]),
            Some((&parts.layout, 5)),
        )?;
        let gather = build(
            "replay.gather",
            "gather",
            &[ring_helpers, shader::REPLAY_GATHER],
            &with_ring(&[U, R, W, W, W, W, U, R]),
            Some((&parts.layout, 8)),
        )?;
        let loss_add = build("replay.loss_add", "loss_add", &[shader::REPLAY_LOSS_ADD], &[R, W], None)?;
        let polyak = build("replay.polyak", "polyak", &[shader::REPLAY_POLYAK], &[U, R, W], None)?;
        let act_buffers: Vec<&wgpu::Buffer> =
            [&act_uniform, &env.state, &env.obs, &windows, &env.occupancy].into_iter().chain(&parts.parts).collect();
        let act_group = act_window.bind(ctx, &act_buffers);
        let [s, s2, actions, rgd] = learner.batch_buffers();
        let gather_buffers: Vec<&wgpu::Buffer> =
            [&gather_uniform, &slots, s, s2, actions, rgd, &hindsight_uniform, &relabel].into_iter().chain(&parts.parts).collect();
        let gather_group = gather.bind(ctx, &gather_buffers);
        let loss_group = loss_add.bind(ctx, &[learner.stats_buffer(), &loss_acc]);
        let (w, _) = learner.main_buffers();
        let (wt, _) = learner.target_buffers();
        let polyak_group = polyak.bind(ctx, &[&polyak_uniform, w, wt]);
        Ok(ReplayGpu {
            ring,
            batch,
            params,
            windows,
            slots,
            relabel,
            rule,
            relabelling: std::cell::Cell::new(false),
            loss_acc,
            polyak_uniform,
            _act_uniform: act_uniform,
            _gather_uniform: gather_uniform,
            _hindsight_uniform: hindsight_uniform,
            act_window,
            gather,
            loss_add,
            polyak,
            act_group,
            gather_group,
            loss_group,
            polyak_group,
            params_len: p,
        })
    }

    /// Upload the B ring slots of the next gather (takes effect with the next submit; a gather
    /// recorded before must be submitted first). Errors: wrong count, a slot outside the ring.
    pub fn write_slots(&self, ctx: &GpuContext, slots: &[u32]) -> Result<(), GpuError> {
        if slots.len() != self.batch {
            return Err(GpuError::Invalid(format!("{} slots for a batch of {}", slots.len(), self.batch)));
        }
        let cap = (self.ring.rows * self.ring.envs) as u32;
        if let Some(s) = slots.iter().find(|s| **s >= cap) {
            return Err(GpuError::Invalid(format!("ring slot {s} is outside the ring of {cap} slots")));
        }
        ctx.queue.write_buffer(&self.slots, 0, bytemuck::cast_slice(slots));
        Ok(())
    }

    /// Upload the relabel words [B] of the next gather ([`Ring::draw_relabel`]; empty: none
    /// relabelled, which uploads nothing unless the last words relabelled some). Same timing as
    /// [`ReplayGpu::write_slots`]. Errors: [`Ring::check_relabel`].
    pub fn write_relabel(&self, ctx: &GpuContext, words: &[u32]) -> Result<(), GpuError> {
        self.ring.check_relabel(words, self.batch, &self.rule).map_err(GpuError::Invalid)?;
        if !words.is_empty() {
            ctx.queue.write_buffer(&self.relabel, 0, bytemuck::cast_slice(words));
            self.relabelling.set(true);
        } else if self.relabelling.get() {
            ctx.queue.write_buffer(&self.relabel, 0, bytemuck::cast_slice(&vec![NO_RELABEL; self.batch]));
            self.relabelling.set(false);
        }
        Ok(())
    }

    /// Set the Polyak rate (takes effect with the next submit).
    pub fn set_tau(&mut self, ctx: &GpuContext, tau: f32) {
        self.params.tau = tau;
        let p = ReplayParams { count: self.params_len as u32, ..self.params };
        ctx.queue.write_buffer(&self.polyak_uniform, 0, bytemuck::bytes_of(&p));
    }

    /// Record the acting windows.
    pub fn encode_act_window(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.act_window.dispatch(pass, &self.act_group, (self.ring.envs * self.ring.window) as u32);
    }

    /// Record the gather of the uploaded slots into the updater's batch buffers.
    pub fn encode_gather(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.gather.dispatch(pass, &self.gather_group, (self.batch * self.ring.window) as u32);
    }

    /// Record adding the last update's mean loss to the accumulator.
    pub fn encode_loss_add(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.loss_add.dispatch(pass, &self.loss_group, 1);
    }

    /// Record target <- target + tau (main - target) on the storage copy of the target.
    pub fn encode_polyak(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.polyak.dispatch(pass, &self.polyak_group, self.params_len as u32);
    }

    /// Read the accumulated loss sum back and zero the accumulator (log intervals only).
    pub fn take_loss_sum(&self, ctx: &GpuContext) -> Result<f64, GpuError> {
        let acc: Vec<f32> = read_back(ctx, &self.loss_acc, 2)?;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("replay loss clear") });
        enc.clear_buffer(&self.loss_acc, 0, None);
        ctx.queue.submit([enc.finish()]);
        Ok(acc[0] as f64 - acc[1] as f64)
    }

    /// The acting windows [N, n, D] (tests).
    pub fn read_windows(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(ctx, &self.windows, self.ring.envs * self.ring.window * self.ring.row_len())
    }

    /// Record the acting windows alone and submit (tests).
    pub fn run_act_window(&self, ctx: &GpuContext) {
        submit_pass(ctx, "replay act windows", |pass| self.encode_act_window(pass));
    }

    /// Upload `slots`, record the gather alone and submit (tests).
    pub fn run_gather(&self, ctx: &GpuContext, slots: &[u32]) -> Result<(), GpuError> {
        self.run_gather_relabelled(ctx, slots, &[])
    }

    /// Upload `slots` and the relabel words `relabel`, record the gather alone and submit (tests).
    pub fn run_gather_relabelled(&self, ctx: &GpuContext, slots: &[u32], relabel: &[u32]) -> Result<(), GpuError> {
        self.write_slots(ctx, slots)?;
        self.write_relabel(ctx, relabel)?;
        submit_pass(ctx, "replay gather", |pass| self.encode_gather(pass));
        Ok(())
    }
}

/// One compute pass recorded by `f`, submitted without waiting.
pub fn submit_pass(ctx: &GpuContext, label: &str, f: impl FnOnce(&mut wgpu::ComputePass<'_>)) {
    let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes: None });
        f(&mut pass);
    }
    ctx.queue.submit([enc.finish()]);
}

#[cfg(test)]
mod tests {
    use super::super::shader::{self, tests::validate};
    use super::super::split::SplitLayout;

    /// The composed source of every replay kernel parses and validates (naga, as wgpu does when
    /// it builds the pipelines) and defines its entry point; the ring readers with the ring in
    /// one part and in three.
    #[test]
    fn every_kernel_source_validates() {
        let ring = shader::REPLAY_RING;
        let (one, three) = (SplitLayout::new(64, 64), SplitLayout::new(64, 30));
        for (modules, entry, parts, patch, visits, route) in [
            (vec![ring, shader::REPLAY_ACT_WINDOW], "act_window", Some((&one, 5)), 0, 0, false),
            (vec![ring, shader::REPLAY_ACT_WINDOW], "act_window", Some((&three, 5)), 5, 3, true),
            (vec![ring, shader::REPLAY_GATHER], "gather", Some((&one, 8)), 0, 5, false),
            (vec![ring, shader::REPLAY_GATHER], "gather", Some((&three, 8)), 7, 7, true),
            (vec![shader::REPLAY_LOSS_ADD], "loss_add", None, 0, 0, false),
            (vec![shader::REPLAY_POLYAK], "polyak", None, 0, 0, false),
        ] {
            let s = super::kernel_source(entry, &modules, parts, patch, visits, route);
            let d = 11 + patch * patch + visits * visits + if route { 8 } else { 0 };
            assert!(s.contains(&format!("const D: u32 = {d}u;")) && s.contains("const T_OCC: u32 = 30u;"), "{entry}");
            // 44 words per transition: the occupancy words of o_t at 30..37, of o_t+1 at 37..44
            assert!(s.contains("const TW: u32 = 44u;") && s.contains("const T_NEXT_OCC: u32 = 37u;"), "{entry}");
            assert!(s.contains("const ROUTE_WORD: u32 = 6u;"), "{entry}");
            assert!(s.contains("const PATCH_WORDS: u32 = 4u;"), "{entry}");
            let m = validate(entry, &s);
            assert!(m.entry_points.iter().any(|e| e.name == entry), "no entry point {entry}");
        }
    }
}
