//! Host side of `shaders/env*.wgsl`: N grid environments stepped on the GPU, the twin of
//! [`crate::env::EnvCpu`] (same buffers, same names, same shapes; see `src/env/mod.rs` for the
//! semantics). Pipelines and bind groups are built once; nothing is read back inside the step
//! loop. Buffers:
//!
//! - `maps [M]` MapInfo, `cells [M * stride * max_height]` Cell, `pairs [P]` PairRec (the map bank)
//! - `q [N, 8]` f32 (input of `act`), `actions [N]` u32
//! - `cell_occupancy [M * stride * max_height]` vec4<u32> (the bank's patch words; one zero
//!   entry when the patch is off)
//! - `state [N]` EnvState, `stats [N]` EnvStats, `obs [N, 11]` f32 and `occupancy [N]`
//!   array<u32, 7> (the current observations' occupancy words: 4 patch words, 2 visit words, the
//!   route word)
//! - `visited [N * visit_words]` u32 (every env's visited-cells bitset; one zero word when visit
//!   marks are off)
//! - `mover_ranges [M]` vec2<u32>, `movers [K]` MoverRec, `mover_cells [C]` u32 and
//!   `mover_reward [25]` f32 (the bank's movers; one zero entry each of the last three when no
//!   map has movers)
//! - `ring [capacity]` Transition (the replay ring), split over several bindings when it is
//!   larger than one ([`SplitArray`]; the step kernel writes it through `ring_store`)
//! - `partials [ceil(N / 256)]`, `total [1]` EnvStats (the statistics reduction)

use super::kernel::{check_size, read_back, storage_from, storage_zeroed, uniform_from, Binding, Kernel};
use super::shader::{self, compose_with, Const, Generated, Module, WORKGROUP_SIZE};
use super::split::{SplitArray, SplitLayout};
use super::{GpuContext, GpuError};
use crate::env::bank::{MoverRec, DIR_ACTIONS};
use crate::env::cpu::{initial_state, initial_visits, occupancy_of};
use crate::env::params::STATS_CHUNK;
use crate::env::stats::EpisodeSummary;
use crate::env::{
    ActParams, BankSize, EnvConfig, EnvError, EnvState, EnvStats, MapBank, Occupancy, StepParams, Transition, OBS_DIM, OCC_WORDS,
    PATCH_WORDS, ROUTE_WORD,
};
use crate::map::field::CRITICAL_RADIUS;
use crate::map::{AreaType, NUM_ACTIONS};

// shaders/env.wgsl spells the occupancy words as array<u32, 7> (4 patch words, 2 visit words, the
// route word).
const _: () = assert!(OCC_WORDS == 7 && PATCH_WORDS == 4 && ROUTE_WORD == 6);

/// Iterations recorded per submit by [`EnvGpu::run`] (several dispatches per submit: wgpu30.md).
pub const ITERATIONS_PER_SUBMIT: usize = 16;

/// Storage bindings of the step kernel besides the ring's parts (maps, cells, pairs, actions,
/// state, stats, obs, cell_occupancy, occupancy, mover_ranges, movers, mover_cells,
/// mover_reward, visited); the ring's parts follow them from binding 15.
pub const STEP_STORAGE_BINDINGS: u32 = 14;

/// The source of one env kernel: the hash, env.wgsl (structs and helpers) and `kernel` (its
/// bindings and entry point), with the constants the env shares with the CPU twin, and the
/// ring's declarations and `ring_store` for the step kernel (`ring`).
pub(crate) fn kernel_source(label: &str, kernel: Module, ring: Option<&SplitLayout>) -> String {
    let mut consts = vec![
        Const::u32("OBS_DIM", OBS_DIM),
        Const::u32("STATS_CHUNK", STATS_CHUNK),
        Const::u32("AREA_CRITICAL", AreaType::Critical as usize),
        Const::u32("AREA_OBSTACLE", AreaType::Obstacle as usize),
    ];
    let mut generated = Vec::new();
    if let Some(r) = ring {
        consts.push(r.part_const("ring"));
        generated.push(ring_store(r));
    }
    // the act and step kernels see the movers
    let movers = kernel == shader::ENV_ACT || kernel == shader::ENV_STEP;
    if movers {
        consts.push(Const::u32("DIR_ACTIONS", DIR_ACTIONS as usize));
        consts.push(Const::u32("CRITICAL_RADIUS", CRITICAL_RADIUS as usize));
    }
    let mut files = vec![shader::HASH, shader::ENV];
    if movers {
        files.push(shader::ENV_MOVERS);
    }
    // the step kernel computes the route of every observation
    if kernel == shader::ENV_STEP {
        files.push(shader::ROUTE);
    }
    files.push(kernel);
    compose_with(label, WORKGROUP_SIZE, &files, &consts, &generated)
}

/// The ring's bindings (from 15, read_write) and `fn ring_store(slot: u32, t: Transition)`.
fn ring_store(r: &SplitLayout) -> Generated {
    let decls = r.declarations("ring", "Transition", Binding::ReadWrite, 1 + STEP_STORAGE_BINDINGS);
    let store = r.accessor("ring", "fn ring_store(slot: u32, t: Transition)", "slot", "{part}[{i}] = t;");
    SplitArray::generated("replay ring parts", &[decls, store])
}

/// N environments on a wgpu device.
pub struct EnvGpu {
    pub cfg: EnvConfig,
    pub n: usize,
    pub act_params: ActParams,
    act_uniform: wgpu::Buffer,
    /// The map bank (maps, cells, pairs), rewritten in place by [`EnvGpu::replace_bank`].
    maps: wgpu::Buffer,
    cells: wgpu::Buffer,
    pairs: wgpu::Buffer,
    cell_occupancy: wgpu::Buffer,
    /// The bank's movers (rewritten with the bank).
    mover_ranges: wgpu::Buffer,
    movers: wgpu::Buffer,
    mover_cells: wgpu::Buffer,
    mover_reward: wgpu::Buffer,
    bank_size: BankSize,
    /// Words per env of `visited` (0 with visit marks off).
    visit_words: usize,
    pub q: wgpu::Buffer,
    pub actions: wgpu::Buffer,
    pub state: wgpu::Buffer,
    pub stats: wgpu::Buffer,
    pub obs: wgpu::Buffer,
    /// The occupancy words of every env's current observation [N] array<u32, 6>: the patch words
    /// (zeros with the patch off), then the visit words (zeros with visit marks off).
    pub occupancy: wgpu::Buffer,
    /// Every env's visited-cells bitset [N * visit_words] (one zero word with visit marks off).
    pub visited: wgpu::Buffer,
    /// The replay ring [capacity] Transition, in one or more parts.
    pub ring: SplitArray,
    pub partials: wgpu::Buffer,
    total: wgpu::Buffer,
    act_kernel: Kernel,
    step_kernel: Kernel,
    /// `restart` of env_step.wgsl, with the step kernel's bindings.
    restart_kernel: Kernel,
    partial_kernel: Kernel,
    total_kernel: Kernel,
    act_group: wgpu::BindGroup,
    step_group: wgpu::BindGroup,
    restart_group: wgpu::BindGroup,
    partial_group: wgpu::BindGroup,
    total_group: wgpu::BindGroup,
}

impl EnvGpu {
    /// Upload `bank`, build the pipelines and the initial state (the same as the CPU's). Errors:
    /// a bad config (N = 0, N above 65536, capacity), buffers above the adapter's limits.
    pub fn new(ctx: &GpuContext, bank: &MapBank, cfg: &EnvConfig) -> Result<EnvGpu, EnvError> {
        Self::with_ring_parts(ctx, bank, cfg, None)
    }

    /// [`EnvGpu::new`] with ring parts of at most `max_part_bytes` (None: one storage binding's
    /// worth); tests use it to split a small ring.
    pub fn with_ring_parts(ctx: &GpuContext, bank: &MapBank, cfg: &EnvConfig, max_part_bytes: Option<u64>) -> Result<EnvGpu, EnvError> {
        let (state0, obs0) = initial_state(bank, cfg)?;
        let n = cfg.n;
        let step_params = StepParams::of_bank(cfg, bank);
        let act_params = ActParams { n: n as u32, seed: cfg.seed, epsilon: 1.0, safe: cfg.safe_exploration as u32 };
        let step_uniform = uniform_from(ctx, "env.step_params", &[step_params])?;
        let act_uniform = uniform_from(ctx, "env.act_params", &[act_params])?;
        let maps = storage_from(ctx, "env map bank: maps", &bank.maps)?;
        let cells = storage_from(ctx, "env map bank: cells", &bank.cells)?;
        let pairs = storage_from(ctx, "env map bank: pairs", &bank.pairs)?;
        let cell_occupancy = if bank.occupancy.is_empty() {
            storage_from(ctx, "env map bank: occupancy (patch off)", &[[0u32; PATCH_WORDS]])?
        } else {
            storage_from(ctx, "env map bank: occupancy", &bank.occupancy)?
        };
        let mover_ranges = storage_from(ctx, "env map bank: mover ranges", &bank.mover_ranges)?;
        let movers = if bank.movers.is_empty() {
            storage_from(ctx, "env map bank: movers (none)", &[MoverRec { path_base: 0, path_len: 1, phase: 0, period: 1 }])?
        } else {
            storage_from(ctx, "env map bank: movers", &bank.movers)?
        };
        let mover_cells = if bank.mover_cells.is_empty() {
            storage_from(ctx, "env map bank: mover cells (none)", &[0u32])?
        } else {
            storage_from(ctx, "env map bank: mover cells", &bank.mover_cells)?
        };
        let mover_reward = storage_from(ctx, "env map bank: mover reward", &bank.mover_critical[..])?;
        let q = storage_zeroed(ctx, "env.q", (n * NUM_ACTIONS * 4) as u64)?;
        let actions = storage_zeroed(ctx, "env.actions", (n * 4) as u64)?;
        let state = storage_from(ctx, "env.state", &state0)?;
        let stats = storage_zeroed(ctx, "env.stats", (n * std::mem::size_of::<EnvStats>()) as u64)?;
        let obs = storage_from(ctx, "env.obs", &obs0)?;
        // the visited-cells bitsets: checked against the adapter's limits before they are made
        let visited_bytes = (n * step_params.visit_words as usize * 4) as u64;
        let what = format!(
            "env.visited (the visited-cells bitsets of visits = {}: {n} envs x {} words for the bank's padded {}x{} cells)",
            cfg.visits, step_params.visit_words, bank.stride, bank.max_height
        );
        check_size(ctx, &what, visited_bytes, true)?;
        let visited0 = initial_visits(bank, &step_params, &state0);
        let occupancy = storage_from(ctx, "env.occupancy", &occupancy_of(bank, &step_params, &state0, &visited0))?;
        let visited = storage_from(ctx, "env.visited", &visited0)?;
        let ring = SplitArray::zeroed(
            ctx,
            "env replay ring",
            cfg.capacity,
            std::mem::size_of::<Transition>(),
            max_part_bytes,
            STEP_STORAGE_BINDINGS,
        )?;
        let chunks = n.div_ceil(STATS_CHUNK);
        let partials = storage_zeroed(ctx, "env.stats_partials", (chunks * std::mem::size_of::<EnvStats>()) as u64)?;
        let total = storage_zeroed(ctx, "env.stats_total", std::mem::size_of::<EnvStats>() as u64)?;

        use Binding::{ReadOnly as R, ReadWrite as W, Uniform as U};
        let build = |label: &'static str, entry: &str, kernel: Module, bindings: &[Binding], ring: Option<&SplitLayout>| {
            Kernel::new(ctx, label, &kernel_source(label, kernel, ring), entry, bindings)
        };
        let act_kernel = build("env.act_one", "act_one", shader::ENV_ACT, &[U, R, R, W, U, R, R, R, R, R], None)?;
        let step_bindings: Vec<Binding> = [U, R, R, R, R, W, W, W, R, W, R, R, R, R, W].into_iter().chain(ring.bindings(W)).collect();
        let step_kernel = build("env.step_one", "step_one", shader::ENV_STEP, &step_bindings, Some(&ring.layout))?;
        let restart_kernel = build("env.restart", "restart", shader::ENV_STEP, &step_bindings, Some(&ring.layout))?;
        let partial_kernel = build("env.stats_partial", "stats_partial", shader::ENV_STATS_PARTIAL, &[U, R, W], None)?;
        let total_kernel = build("env.stats_total", "stats_total", shader::ENV_STATS_TOTAL, &[U, R, W], None)?;
        let act_group =
            act_kernel.bind(ctx, &[&act_uniform, &state, &q, &actions, &step_uniform, &maps, &cells, &mover_ranges, &movers, &mover_cells]);
        let step_buffers: Vec<&wgpu::Buffer> = [
            &step_uniform,
            &maps,
            &cells,
            &pairs,
            &actions,
            &state,
            &stats,
            &obs,
            &cell_occupancy,
            &occupancy,
            &mover_ranges,
            &movers,
            &mover_cells,
            &mover_reward,
            &visited,
        ]
        .into_iter()
        .chain(&ring.parts)
        .collect();
        let step_group = step_kernel.bind(ctx, &step_buffers);
        let restart_group = restart_kernel.bind(ctx, &step_buffers);
        let partial_group = partial_kernel.bind(ctx, &[&step_uniform, &stats, &partials]);
        let total_group = total_kernel.bind(ctx, &[&step_uniform, &partials, &total]);
        Ok(EnvGpu {
            cfg: cfg.clone(),
            n,
            act_params,
            act_uniform,
            maps,
            cells,
            pairs,
            cell_occupancy,
            mover_ranges,
            movers,
            mover_cells,
            mover_reward,
            bank_size: bank.size(),
            visit_words: step_params.visit_words as usize,
            q,
            actions,
            state,
            stats,
            obs,
            occupancy,
            visited,
            ring,
            partials,
            total,
            act_kernel,
            step_kernel,
            restart_kernel,
            partial_kernel,
            total_kernel,
            act_group,
            step_group,
            restart_group,
            partial_group,
            total_group,
        })
    }

    /// Probability of a random action in [`EnvGpu::encode_act`]; takes effect with the next submit.
    pub fn set_epsilon(&mut self, ctx: &GpuContext, epsilon: f32) {
        self.act_params.epsilon = epsilon;
        ctx.queue.write_buffer(&self.act_uniform, 0, bytemuck::bytes_of(&self.act_params));
    }

    /// Replace the Q buffer `[N, 8]` (tests and benchmarks; a trainer writes it on the GPU).
    pub fn write_q(&self, ctx: &GpuContext, q: &[f32]) -> Result<(), GpuError> {
        if q.len() != self.n * NUM_ACTIONS {
            return Err(GpuError::Invalid(format!("q has {} values, expected N * 8 = {}", q.len(), self.n * NUM_ACTIONS)));
        }
        ctx.queue.write_buffer(&self.q, 0, bytemuck::cast_slice(q));
        Ok(())
    }

    /// Replace the actions `[N]`.
    pub fn write_actions(&self, ctx: &GpuContext, actions: &[u32]) -> Result<(), GpuError> {
        if actions.len() != self.n {
            return Err(GpuError::Invalid(format!("{} actions for {} environments", actions.len(), self.n)));
        }
        ctx.queue.write_buffer(&self.actions, 0, bytemuck::cast_slice(actions));
        Ok(())
    }

    /// Replace the map bank by `bank` of the same size as the one this env was built with
    /// ([`BankSize::check_replacement`]): its buffers are rewritten in place (no buffer or bind
    /// group is made) and every env begins a new episode at its current iteration on the new
    /// bank (`restart` of env_step.wgsl, the twin of [`crate::env::EnvCpu::replace_bank`]);
    /// statistics and the ring are kept. Submits; does not wait. Commands recorded but not yet
    /// submitted would see the new bank: submit them first.
    pub fn replace_bank(&self, ctx: &GpuContext, bank: &MapBank) -> Result<(), EnvError> {
        self.bank_size.check_replacement(&bank.size())?;
        ctx.queue.write_buffer(&self.maps, 0, bytemuck::cast_slice(&bank.maps));
        ctx.queue.write_buffer(&self.cells, 0, bytemuck::cast_slice(&bank.cells));
        ctx.queue.write_buffer(&self.pairs, 0, bytemuck::cast_slice(&bank.pairs));
        if !bank.occupancy.is_empty() {
            ctx.queue.write_buffer(&self.cell_occupancy, 0, bytemuck::cast_slice(&bank.occupancy));
        }
        ctx.queue.write_buffer(&self.mover_ranges, 0, bytemuck::cast_slice(&bank.mover_ranges));
        if !bank.movers.is_empty() {
            ctx.queue.write_buffer(&self.movers, 0, bytemuck::cast_slice(&bank.movers));
            ctx.queue.write_buffer(&self.mover_cells, 0, bytemuck::cast_slice(&bank.mover_cells));
        }
        ctx.queue.write_buffer(&self.mover_reward, 0, bytemuck::cast_slice(&bank.mover_critical[..]));
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("env.restart") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("env.restart"), timestamp_writes: None });
            self.restart_kernel.dispatch(&mut pass, &self.restart_group, self.n as u32);
        }
        ctx.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Record epsilon-greedy actions from `q` into `actions`.
    pub fn encode_act(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.act_kernel.dispatch(pass, &self.act_group, self.n as u32);
    }

    /// Record one step of every environment with `actions`.
    pub fn encode_step(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.step_kernel.dispatch(pass, &self.step_group, self.n as u32);
    }

    /// Submit `steps` iterations (epsilon-greedy then step when `act`, else steps with the
    /// current actions), [`ITERATIONS_PER_SUBMIT`] per submit. Does not wait.
    pub fn run(&self, ctx: &GpuContext, steps: usize, act: bool) {
        let mut left = steps;
        while left > 0 {
            let batch = left.min(ITERATIONS_PER_SUBMIT);
            let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("env.run") });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("env.run"), timestamp_writes: None });
                for _ in 0..batch {
                    if act {
                        self.encode_act(&mut pass);
                    }
                    self.encode_step(&mut pass);
                }
            }
            ctx.queue.submit([enc.finish()]);
            left -= batch;
        }
    }

    /// Reduce the statistics on the GPU in the fixed order and read back one EnvStats.
    pub fn stats(&self, ctx: &GpuContext) -> Result<EpisodeSummary, GpuError> {
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("env.stats") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("env.stats"), timestamp_writes: None });
            self.partial_kernel.dispatch(&mut pass, &self.partial_group, self.n.div_ceil(STATS_CHUNK) as u32);
            self.total_kernel.dispatch(&mut pass, &self.total_group, 1);
        }
        ctx.queue.submit([enc.finish()]);
        let total: Vec<EnvStats> = read_back(ctx, &self.total, 1)?;
        Ok(EpisodeSummary::from_total(total[0]))
    }

    /// Zero the per-environment statistics.
    pub fn clear_stats(&self, ctx: &GpuContext) {
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.stats, 0, None);
        ctx.queue.submit([enc.finish()]);
    }

    /// Read-backs for tests and log intervals (never inside the step loop).
    pub fn read_state(&self, ctx: &GpuContext) -> Result<Vec<EnvState>, GpuError> {
        read_back(ctx, &self.state, self.n)
    }
    pub fn read_stats(&self, ctx: &GpuContext) -> Result<Vec<EnvStats>, GpuError> {
        read_back(ctx, &self.stats, self.n)
    }
    pub fn read_obs(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(ctx, &self.obs, self.n * OBS_DIM)
    }
    pub fn read_occupancy(&self, ctx: &GpuContext) -> Result<Vec<Occupancy>, GpuError> {
        read_back(ctx, &self.occupancy, self.n)
    }
    /// The visited-cells bitsets [N * visit_words] (empty with visit marks off).
    pub fn read_visited(&self, ctx: &GpuContext) -> Result<Vec<u32>, GpuError> {
        read_back(ctx, &self.visited, self.visit_words * self.n)
    }
    pub fn read_actions(&self, ctx: &GpuContext) -> Result<Vec<u32>, GpuError> {
        read_back(ctx, &self.actions, self.n)
    }
    pub fn read_ring(&self, ctx: &GpuContext) -> Result<Vec<Transition>, GpuError> {
        self.ring.read_all(ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::super::shader::{self, tests::validate};
    use super::super::split::SplitLayout;

    /// The composed source of every env kernel parses and validates (naga, as wgpu does when it
    /// builds the pipelines) and defines its entry point; the step kernel with the ring in one
    /// part and in three.
    #[test]
    fn every_kernel_source_validates() {
        let (one, three) = (SplitLayout::new(64, 64), SplitLayout::new(64, 30));
        for (kernel, entry, ring) in [
            (shader::ENV_ACT, "act_one", None),
            (shader::ENV_STEP, "restart", Some(&three)),
            (shader::ENV_STEP, "step_one", Some(&one)),
            (shader::ENV_STEP, "step_one", Some(&three)),
            (shader::ENV_STEP, "restart", Some(&one)),
            (shader::ENV_STATS_PARTIAL, "stats_partial", None),
            (shader::ENV_STATS_TOTAL, "stats_total", None),
        ] {
            let m = validate(kernel.name, &super::kernel_source(kernel.name, kernel, ring));
            assert!(m.entry_points.iter().any(|e| e.name == entry), "{}: no entry point {entry}", kernel.name);
        }
    }
}
