//! The network kernels (DESIGN sections 4-6): the eval forward, and one double-DQN update in one
//! compute pass: per wave of tiles of samples `td_target` (both nets' eval forwards on s', the
//! TD target), `train` (the train forward of the main net on s recording each sample's tape),
//! `head_loss` (the head, the loss, dL/dQ and the head's backward), `backward` (BPTT) and
//! `grad_partial` (each tile's gradient from its tapes); then `grad_sum` (the fixed-order tree
//! over the tiles' gradients), `grad_norm` (global norm, clip factor, mean loss) and `step` (SGD
//! or Adam), then a buffer copy of the new weights into the uniform copy. The host side owns their pipelines
//! ([`NetKernels`], the registry, built once per network spec) and the buffers and bind groups
//! of one learner ([`GpuUpdater`]), all made once.
//!
//! Shape (shared/notes/wgpu30.md): a workgroup owns a tile of samples (64 where the limits
//! allow, [`UpdatePlan`]); each invocation runs one sample time-major (all GRU layers inside each
//! step of the window) and computes its units in blocks of 8, so that every input, state and
//! delta value it reads serves 8 units (the matrix products of a layer step as a register tile
//! of 1 sample x 8 units x 8 weights). The weights come from a uniform buffer when they fit its
//! 64 KiB binding (about 4x faster than storage on lavapipe), else from a read-only storage
//! buffer, 8 at a time ([`WeightFetch`]): each invocation loads them itself on a GPU (all
//! invocations at the same address: a broadcast), while on a software adapter 8 invocations load
//! 8 different weights and share them by subgroup shuffles (there a same-address load is a
//! gather of all lanes). Weights are not staged in workgroup memory: on lavapipe that measured
//! slower than storage, and on a GPU a broadcast from the uniform or L1 cache serves the same
//! purpose. The spec's sizes are compiled into each shader as constants ([`consts`]), so each
//! spec gets its own pipelines; [`KernelSources`] composes them.
//!
//! Gradient: `grad_partial` takes blocks of 8 rows x 8 columns of a tensor per invocation,
//! reading the tapes 4 samples at a time (from a texture copy on software adapters, [`TapeRead`]).
//! On software adapters the backward also reads each unit's gates as one texel of a gate
//! texture, a copy of the gate record buffer that the train forward writes.
//!
//! Gradient without per-sample records of the parameters: each sample's tape holds a few floats
//! per unit and step ([`RecordLayout`]: inputs, gates, then deltas); `grad_partial` sums the
//! gradient of each row of [`row_tiles`] tiles ([`ROW_SAMPLES`] samples) from their tapes,
//! workgroups of consecutive blocks of parameters of one row, one invocation per block, into the
//! row of the partial buffer. A batch with more tiles than the budgets allow in one wave is done
//! in waves that reuse the tapes and add to the rows, so the memory is one wave's tapes plus rows
//! x P floats ([`UpdatePlan`]), whatever the batch.
//! `grad_sum` adds the rows in a fixed pairwise tree: no float atomics, and the same inputs on
//! the same adapter give the same bits.
//!
//! Steps across dispatches: within a dispatch each kernel keeps its working values (recurrent
//! state, the backward's carry, the head's fields) in private arrays, which on lavapipe cost a
//! tenth of a storage load; between dispatches they go through storage (the tape, the eval state
//! buffer of the eval forwards), so a pass can be split into dispatches of a few steps each.
//! lavapipe (Mesa 22.3) ends the loops of an invocation once they have run 65535 iterations in
//! all, silently: a wide net's window (H = 64, n = 8: about 200k) would come out wrong. On
//! adapters of the CPU type each pass is therefore split so that one dispatch stays within
//! [`CPU_LOOP_BUDGET`] ([`LoopCosts`]); on hardware GPUs each pass is one dispatch.

use super::kernel::{self, Binding, Kernel};
use super::shader::{self, compose_with, Const, Module, WORKGROUP_SIZE};
use super::{GpuContext, GpuError};
use crate::nn::{optim, spec::Model, Batch, NetSpec, OptimKind, UpdateConfig, UpdateStats};
use bytemuck::{Pod, Zeroable};

/// Samples per tile (the tape's unit: tile t's samples share slot t of the tape buffer and one
/// workgroup of the per-sample kernels); halved while one tile's tapes do not fit the budget or
/// the adapter's workgroup limits, down to [`MIN_TILE`] (8 fits every adapter; the subgroup
/// weight fetch shares weights among 8 invocations, the gradient kernel reads the tapes 4
/// samples at a time). 32: on lavapipe the train forward and the backward of the paper net at
/// B = 4096 took about 10% less time than with tiles of 64 (16: no better).
pub const PREFERRED_TILE: usize = 32;
pub const MIN_TILE: usize = 8;
/// Samples one row of partial gradients sums (`grad_partial`): [`row_tiles`] tiles of a wave
/// each. With a row per tile of 32 samples grad_partial and grad_sum took 1.3x and 2x the time.
pub const ROW_SAMPLES: usize = 64;

/// Tiles of `tile` samples per row of partial gradients.
pub fn row_tiles(tile: usize) -> usize {
    (ROW_SAMPLES / tile).max(1)
}
/// Most bytes of the tape buffer (one wave of tiles), and of the partial-gradient buffer; both
/// also stay within one storage binding.
pub const TAPE_BUDGET: u64 = 128 << 20;
pub const PARTIAL_BUDGET: u64 = 64 << 20;
/// Most bytes of the gate record and the gate texture of one wave ([`TapeRead::Texture`]).
pub const GATE_BUDGET: u64 = 64 << 20;
/// Loop iterations one invocation may run per dispatch on an adapter of the CPU type (lavapipe
/// stops an invocation's loops after 65535 in all); [`LoopCosts`] estimates them from above.
pub const CPU_LOOP_BUDGET: u64 = 40_000;

/// The loop budget of dispatches on `ctx`'s adapter: [`CPU_LOOP_BUDGET`] on a software
/// adapter, none on a hardware GPU.
pub fn loop_budget(ctx: &GpuContext) -> Option<u64> {
    (ctx.info.device_type == wgpu::DeviceType::Cpu).then_some(CPU_LOOP_BUDGET)
}

/// How the dot products fetch their weights (nn_fetch_*.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightFetch {
    /// Each invocation loads every weight (a broadcast on a GPU).
    Plain,
    /// 8 invocations load 8 weights and share them by subgroup shuffles, in subgroups of this
    /// many invocations (adapters of the CPU type, where a same-address load is a gather).
    Shuffle(u32),
}

impl WeightFetch {
    /// The fetch for `ctx`'s adapter: shuffles on a software adapter with subgroup operations of
    /// one fixed size of at least 8, else plain loads.
    pub fn for_adapter(ctx: &GpuContext) -> WeightFetch {
        let (min, max) = (ctx.info.subgroup_min_size, ctx.info.subgroup_max_size);
        let cpu = ctx.info.device_type == wgpu::DeviceType::Cpu;
        if cpu && ctx.features.contains(wgpu::Features::SUBGROUP) && min == max && min >= 8 && min.is_power_of_two() {
            WeightFetch::Shuffle(min)
        } else {
            WeightFetch::Plain
        }
    }
}

/// Where the kernels read the weights from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightAccess {
    /// `var<uniform>` (the net fits max_uniform_buffer_binding_size).
    Uniform,
    /// `var<storage, read>` (larger nets).
    Storage,
}

/// How `grad_partial` reads the tapes (nn_tape_*.wgsl), and the backward the gates the train
/// forward recorded (nn_gates_*.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TapeRead {
    /// From the tape's storage buffer, both.
    Storage,
    /// Through 2-D rgba32float textures `width` texels wide (adapters of the CPU type): on
    /// lavapipe a storage load is a loop over the lanes, and a texel fetch of 4 floats costs
    /// about a tenth of a storage load of 4. `grad_partial` reads a copy of the tape buffer made
    /// after each wave's backward; the train forward writes each unit's gates as one vec4 of a
    /// gate record buffer, copied into the gate texture, which the backward reads.
    Texture { width: u32 },
}

/// Texels per row of the tape texture (64 KiB rows), at most the adapter's largest 2-D texture.
pub const TAPE_TEXTURE_WIDTH: u32 = 4096;

impl TapeRead {
    /// The read for the tapes of `plan` on `ctx`'s adapter: textures on a software adapter
    /// where the tape's and the gates' textures fit its largest 2-D texture, else the storage
    /// buffer.
    pub fn for_adapter(ctx: &GpuContext, plan: &UpdatePlan) -> TapeRead {
        let max = ctx.limits.max_texture_dimension_2d;
        let width = TAPE_TEXTURE_WIDTH.min(max);
        let cpu = ctx.info.device_type == wgpu::DeviceType::Cpu;
        let rows = texture_rows(plan.tape_texels(), width).max(texture_rows(plan.gate_texels, width));
        if cpu && rows <= max as u64 {
            TapeRead::Texture { width }
        } else {
            TapeRead::Storage
        }
    }
}

/// Rows of a texture `width` texels wide for `texels` texels.
fn texture_rows(texels: u64, width: u32) -> u64 {
    texels.div_ceil(width as u64).max(1)
}

/// Bytes of an rgba32float texture.
fn texture_bytes(t: &wgpu::Texture) -> u64 {
    t.width() as u64 * t.height() as u64 * 16
}

/// The recurrent layers and units per layer (L, H) the kernels see: (1, 1) for the mlp model.
fn recurrent_dims(spec: &NetSpec) -> (usize, usize) {
    match spec.model {
        Model::Gru => (spec.layers, spec.hidden),
        Model::Mlp => (1, 1),
    }
}

/// Per-sample tape of a training forward (offsets in floats). GRU: for layer l and step t a
/// block [x (in_l) | h_prev (H) | r z nn hn (4H)] (the gates become deltas in backward), then
/// the head, then the backward's carry; mlp: the head only. Head: for dense layer k, its input
/// at `dense_in[k]` and its pre-activation (later dL/dpre) at `dense_pre[k]`; the last one
/// holds Q, then dL/dQ.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordLayout {
    /// Floats per sample.
    pub len: usize,
    /// Start of GRU layer l's blocks; block (l, t) at `layer[l] + t * block[l]`.
    pub layer: Vec<usize>,
    pub block: Vec<usize>,
    pub dense_in: Vec<usize>,
    pub dense_pre: Vec<usize>,
    /// The backward's carry (gru): dL/dh of every layer [L * H], then dL/dx [H].
    pub carry: usize,
}

impl RecordLayout {
    pub fn new(spec: &NetSpec) -> Self {
        let (mut layer, mut block) = (Vec::new(), Vec::new());
        let mut off = 0;
        if spec.model == Model::Gru {
            for l in 0..spec.layers {
                let bs = spec.gru_input(l) + 5 * spec.hidden;
                layer.push(off);
                block.push(bs);
                off += spec.window * bs;
            }
        }
        let (mut dense_in, mut dense_pre) = (Vec::new(), Vec::new());
        for (out, input) in spec.dense_shapes() {
            dense_in.push(off);
            dense_pre.push(off + input);
            off += input + out;
        }
        let carry = off;
        if spec.model == Model::Gru {
            off += (spec.layers + 1) * spec.hidden;
        }
        RecordLayout { len: off, layer, block, dense_in, dense_pre, carry }
    }
}

/// How `grad_partial.wgsl` sums one tensor's gradient from the tapes (see the shader).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct GradDesc {
    pub offset: u32,
    pub rows: u32,
    /// 0 for a bias.
    pub cols: u32,
    pub per_sample: u32,
    pub d0: u32,
    pub dstep: u32,
    pub gap_at: u32,
    pub gap: u32,
    pub x0: u32,
    pub xstep: u32,
    /// The tensor's first block of [`GRAD_BLOCK_ROWS`] x [`GRAD_BLOCK_COLS`] in grad_partial's
    /// numbering, and its blocks per group of rows (1 for a bias).
    pub tile0: u32,
    pub tcols: u32,
}

/// Rows and columns of a tensor's gradient one `grad_partial` invocation sums (a bias: rows).
pub const GRAD_BLOCK_ROWS: u32 = 8;
pub const GRAD_BLOCK_COLS: u32 = 8;

/// One descriptor per tensor, in the order of [`NetSpec::tensors`].
pub fn grad_descs(spec: &NetSpec) -> Vec<GradDesc> {
    let rl = RecordLayout::new(spec);
    let u = |x: usize| x as u32;
    let mut out = Vec::new();
    let none = u32::MAX;
    if spec.model == Model::Gru {
        let h = spec.hidden;
        for l in 0..spec.layers {
            let o = spec.gru_offsets(l);
            let (base, bs, inp) = (rl.layer[l], rl.block[l], o.input);
            let d0 = u(base + inp + h);
            let g = |offset: usize, cols: usize, gap_at: u32, gap: u32, x0: usize| GradDesc {
                offset: u(offset),
                rows: u(3 * h),
                cols: u(cols),
                per_sample: u(spec.window),
                d0,
                dstep: u(bs),
                gap_at,
                gap,
                x0: u(x0),
                xstep: u(bs),
                tile0: 0,
                tcols: 0,
            };
            out.push(g(o.w_ih, inp, none, 0, base));
            out.push(g(o.w_hh, h, u(2 * h), u(h), base + inp));
            out.push(g(o.b_ih, 0, none, 0, 0));
            out.push(g(o.b_hh, 0, u(2 * h), u(h), 0));
        }
    }
    for (k, d) in spec.dense_offsets().into_iter().enumerate() {
        let g = |offset: usize, cols: usize| GradDesc {
            offset: u(offset),
            rows: u(d.out),
            cols: u(cols),
            per_sample: 1,
            d0: u(rl.dense_pre[k]),
            dstep: 0,
            gap_at: none,
            gap: 0,
            x0: u(rl.dense_in[k]),
            xstep: 0,
            tile0: 0,
            tcols: 0,
        };
        out.push(g(d.w, d.input));
        out.push(g(d.b, 0));
    }
    // number the blocks tensor by tensor
    let mut next = 0;
    for d in &mut out {
        d.tcols = d.cols.max(1).div_ceil(GRAD_BLOCK_COLS);
        d.tile0 = next;
        next += d.rows.div_ceil(GRAD_BLOCK_ROWS) * d.tcols;
    }
    out
}

/// Blocks of [`GRAD_BLOCK_ROWS`] x [`GRAD_BLOCK_COLS`] of all tensors (the invocations of
/// `grad_partial` per tile).
pub fn grad_blocks(spec: &NetSpec) -> usize {
    grad_descs(spec).iter().map(|d| (d.rows.div_ceil(GRAD_BLOCK_ROWS) * d.tcols) as usize).sum()
}

/// `struct Pass` of the shaders: one dispatch's samples and window steps.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct PassParams {
    /// Samples (B for the update's kernels, windows for the eval forward).
    pub count: u32,
    /// Tiles of this wave (= rows of partial gradients it adds to).
    pub rows: u32,
    /// The wave's first tile.
    pub first: u32,
    /// 0 in the first wave of an update (the rows are written), 1 after (added to).
    pub accumulate: u32,
    /// The window steps t0 .. t1 - 1 of this dispatch.
    pub t0: u32,
    pub t1: u32,
    /// Samples the eval state buffer holds.
    pub slots: u32,
    pub pad: u32,
}

/// Loop iterations one invocation of each network kernel runs (upper estimates, counting every
/// iteration of every loop as the WGSL is written): per window step and for the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopCosts {
    /// One step of one net's eval forward (all layers).
    pub eval_step: u64,
    /// One net's eval head (and the state zeroing before step 0).
    pub eval_head: u64,
    /// One step of the train forward.
    pub train_step: u64,
    /// The train head, loss and the head's backward.
    pub train_head: u64,
    /// One backward step.
    pub backward_step: u64,
}

impl LoopCosts {
    pub fn new(spec: &NetSpec) -> LoopCosts {
        let (f, a, d) = (spec.fc as u64, spec.actions as u64, spec.obs as u64);
        // a dot product of `len` 8 weights at a time, its tail, and the loops' exits
        let dot = |len: u64| len / 8 + len % 8 + 2;
        // `nout` outputs of sums over `n` inputs, 8 outputs at a time, then one by one
        let mv = |nout: u64, n: u64| nout / 8 * (n + 10) + nout % 8 * (n + 2) + 2;
        let margin = |c: u64| c + c / 4 + 16;
        match spec.model {
            Model::Gru => {
                let (h, l) = (spec.hidden as u64, spec.layers);
                let inp = |k: usize| spec.gru_input(k) as u64;
                // blocks of 8 units over the inputs and the state, the last units one by one
                let layer = |k: usize| h / 8 * (inp(k) + h + 12) + h % 8 * (inp(k) + h + 4) + 4;
                let steps: u64 = (0..l).map(layer).sum::<u64>() + 2;
                // the train forward also copies each layer's input and new state (2H) and loads
                // the state once per dispatch (counted in every step)
                let train_step = steps + d + h + 2 * l as u64 + l as u64 * (3 * h + 3) + 2;
                // the eval forward also writes each layer's new state back (H) and loads and
                // saves the state once per dispatch (counted in every step, from above)
                let eval_step = steps + l as u64 * (h + 1) + 2 * l as u64 * h + 4;
                // (with the deltas' copy to the tape, 4H; the carry's load and save once per
                // dispatch are counted in every step below)
                let bwd = |k: usize| 7 * h + 7 + mv(h, 3 * h) + if k > 0 { mv(h, 3 * h) } else { 0 };
                let carry = (l as u64 + 1) * h;
                LoopCosts {
                    eval_step: margin(eval_step),
                    eval_head: margin(f * (dot(h) + a + 2) + 2 * a + carry),
                    train_step: margin(train_step),
                    train_head: margin(mv(f, h) + f + mv(a, f) + 2 * a + mv(f, a) + carry + mv(h, f)),
                    backward_step: margin((0..l).map(bwd).sum::<u64>() + 2 + 2 * (carry + 2)),
                }
            }
            Model::Mlp => {
                let head = f * (d + 2) + f * (f + a + 2) + 2 * a;
                let train_fwd = d + mv(f, d) + mv(f, f) + mv(a, f) + 2 * f + a;
                let train_bwd = mv(f, a) + mv(f, f) + 2 * f;
                LoopCosts {
                    eval_step: 0,
                    eval_head: margin(head),
                    train_step: 0,
                    train_head: margin(train_fwd + train_bwd),
                    backward_step: 0,
                }
            }
        }
    }
}

/// The window steps of each dispatch of a pass over `n` steps of `step` loop iterations each,
/// `last` more in the dispatch that ends the window (the head): every step in one dispatch
/// without a budget, else as many steps per dispatch as `budget` allows. Errors: one step and
/// the head alone are over the budget.
pub fn segments(n: usize, step: u64, last: u64, budget: Option<u64>, what: &str) -> Result<Vec<(u32, u32)>, GpuError> {
    let Some(budget) = budget else { return Ok(vec![(0, n as u32)]) };
    let over = || {
        GpuError::Invalid(format!(
            "{what}: one window step takes about {step} loop iterations per invocation (the head {last}), more than the {budget} a \
             software adapter runs per dispatch (lavapipe stops an invocation's loops after 65535): use a smaller net or a GPU"
        ))
    };
    if n == 0 || step == 0 {
        return if last <= budget { Ok(vec![(0, n as u32)]) } else { Err(over()) };
    }
    let mut out = Vec::new();
    let mut t0 = 0;
    while t0 < n {
        let mut t1 = t0;
        while t1 < n {
            let cost = step * (t1 + 1 - t0) as u64 + if t1 + 1 == n { last } else { 0 };
            if cost > budget {
                break;
            }
            t1 += 1;
        }
        if t1 == t0 {
            return Err(over());
        }
        out.push((t0 as u32, t1 as u32));
        t0 = t1;
    }
    Ok(out)
}

/// The eval forward's dispatches (window steps) for `spec` under `budget`.
pub fn eval_segments(spec: &NetSpec, budget: Option<u64>) -> Result<Vec<(u32, u32)>, GpuError> {
    let c = LoopCosts::new(spec);
    segments(spec.window, c.eval_step, c.eval_head, budget, "the eval forward")
}

/// How one update's work and memory are laid out, from the spec, the batch and the adapter's
/// limits ([`UpdatePlan::new`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UpdatePlan {
    /// Samples per tile.
    pub tile: usize,
    /// Tiles per wave.
    pub rows: usize,
    /// Rows of partial gradients: [`row_tiles`] tiles of a wave each, the same rows in every
    /// wave.
    pub partial_rows: usize,
    /// Waves of one update (each tile of the batch in one).
    pub waves: usize,
    /// Floats of one sample's tape.
    pub tape_len: usize,
    /// Bytes of the tape buffer (rows x tile x tape_len floats).
    pub tape_bytes: u64,
    /// Bytes of the partial gradients (partial_rows x P floats).
    pub partial_bytes: u64,
    /// Bytes of the TD target's eval state (2 nets x L x H per sample of a wave).
    pub state_bytes: u64,
    /// Texels of the gate texture of [`TapeRead::Texture`] (rows x tile x L x N x H).
    pub gate_texels: u64,
    /// The window steps of each dispatch of `td_target`, `train` and `backward` (the last in
    /// descending order of steps: the first dispatch takes the window's end).
    pub td: Vec<(u32, u32)>,
    pub train: Vec<(u32, u32)>,
    pub backward: Vec<(u32, u32)>,
}

impl UpdatePlan {
    /// The plan for batches of `batch` on an adapter with `limits` and loop budget `budget`
    /// ([`loop_budget`]), with at most `max_rows` rows (tests use it to make an update take
    /// several waves). Errors: one sample's tape, or one row of P floats, does not fit the budget
    /// or a storage binding; one window step is over the loop budget.
    pub fn new(
        spec: &NetSpec,
        batch: usize,
        limits: &wgpu::Limits,
        budget: Option<u64>,
        max_rows: Option<usize>,
    ) -> Result<UpdatePlan, GpuError> {
        let tape_len = RecordLayout::new(spec).len;
        let p = spec.num_params();
        let binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let tape_budget = TAPE_BUDGET.min(binding);
        let partial_budget = PARTIAL_BUDGET.min(binding);
        let row_tape = |tile: usize| (tile * tape_len * 4) as u64;
        let (l, h) = recurrent_dims(spec);
        let row_state = |tile: usize| (tile * 2 * l * h * 4) as u64;
        let max_wg = limits.max_compute_invocations_per_workgroup.min(limits.max_compute_workgroup_size_x) as usize;
        let mut tile = PREFERRED_TILE;
        while tile > MIN_TILE && (tile > max_wg || row_tape(tile) > tape_budget || row_state(tile) > binding) {
            tile /= 2;
        }
        if row_tape(tile) > tape_budget || row_state(tile) > binding {
            return Err(GpuError::BufferTooLarge {
                what: format!("the training tapes of a tile of {tile} samples"),
                bytes: row_tape(tile),
                limit: tape_budget,
                limit_name: "max_storage_buffer_binding_size",
            });
        }
        if (p * 4) as u64 > partial_budget {
            return Err(GpuError::BufferTooLarge {
                what: "one row of partial gradients".into(),
                bytes: (p * 4) as u64,
                limit: partial_budget,
                limit_name: "max_storage_buffer_binding_size",
            });
        }
        let tiles = batch.div_ceil(tile).max(1);
        let fit = ((tape_budget / row_tape(tile)) as usize)
            .min((partial_budget / (p as u64 * 4)) as usize * row_tiles(tile))
            .min((binding / row_state(tile)) as usize)
            .min(65535);
        let cap = fit.min(max_rows.unwrap_or(usize::MAX)).max(1);
        let waves = tiles.div_ceil(cap.min(tiles));
        let rows = tiles.div_ceil(waves);
        let c = LoopCosts::new(spec);
        let n = spec.window;
        let td = segments(n, 2 * c.eval_step, 2 * c.eval_head, budget, "the TD target")?;
        let train = segments(n, c.train_step, c.train_head, budget, "the train forward")?;
        let backward = match spec.model {
            // segments of the steps counted from the window's end
            Model::Gru => segments(n, c.backward_step, 0, budget, "the backward")?
                .into_iter()
                .map(|(r0, r1)| (n as u32 - r1, n as u32 - r0))
                .collect(),
            Model::Mlp => Vec::new(),
        };
        let partial_rows = rows.div_ceil(row_tiles(tile));
        Ok(UpdatePlan {
            tile,
            rows,
            partial_rows,
            waves,
            tape_len,
            tape_bytes: row_tape(tile) * rows as u64,
            partial_bytes: (partial_rows * p * 4) as u64,
            state_bytes: row_state(tile) * rows as u64,
            gate_texels: (rows * tile * l * spec.window * h) as u64,
            td,
            train,
            backward,
        })
    }

    /// The [`PassParams`] of wave `w` of batches of `batch`, for the window steps `steps`.
    pub fn pass(&self, batch: usize, w: usize, steps: (u32, u32)) -> PassParams {
        let tiles = batch.div_ceil(self.tile);
        let first = w * self.rows;
        PassParams {
            count: batch as u32,
            rows: self.rows.min(tiles - first) as u32,
            first: first as u32,
            accumulate: (w > 0) as u32,
            t0: steps.0,
            t1: steps.1,
            slots: (self.rows * self.tile) as u32,
            pad: 0,
        }
    }

    /// Texels of the tape texture of [`TapeRead::Texture`] (4 floats each).
    pub fn tape_texels(&self) -> u64 {
        self.tape_bytes.div_ceil(16)
    }

    /// Bytes of every buffer a [`GpuUpdater`] allocates for batches of `batch` (weights, target,
    /// their uniform copies, Adam moments, gradient, batch inputs, targets, losses, TD state,
    /// tape, partial gradients).
    pub fn buffer_bytes(&self, spec: &NetSpec, batch: usize) -> u64 {
        let p = spec.num_params() as u64 * 4;
        let b = batch as u64;
        let windows = 2 * b * spec.window_len() as u64 * 4;
        let per_sample = b * (4 + 16 + 4 + 4);
        7 * p + windows + per_sample + self.state_bytes + self.tape_bytes + self.partial_bytes
    }
}

/// `struct Update` of the shaders: the settings of one update (written before each submit).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct UpdateParams {
    pub iteration: u32,
    pub seed: u32,
    pub loss_kind: u32,
    pub batch: u32,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub step_size: f32,
    pub bc2_sqrt: f32,
    pub clip: f32,
    /// 0 = SGD, 1 = Adam.
    pub optim: u32,
    /// Advantage-learning coefficient (nn::Loss::action_gap).
    pub action_gap: f32,
    pub _pad: [u32; 3],
}

/// The WGSL constants of one spec, generated for every network kernel.
pub fn consts(spec: &NetSpec) -> Vec<Const> {
    let (l, h) = recurrent_dims(spec);
    let rl = RecordLayout::new(spec);
    let p = spec.dropout;
    let inv_keep = 1.0f32 / (1.0 - p);
    let mut c = vec![
        Const::u32("D", spec.obs),
        Const::u32("N", spec.window),
        Const::u32("L", l),
        Const::u32("H", h),
        Const::u32("LH", l * h),
        Const::u32("H4", 4 * h),
        Const::u32("XMAX", spec.obs.max(h)),
        Const::u32("F", spec.fc),
        Const::u32("A", spec.actions),
        Const::u32("P", spec.num_params()),
        // vec4s of the weights in a uniform buffer
        Const::u32("PV4", spec.num_params().div_ceil(4)),
        Const::u32("NT", spec.tensors().len()),
        Const::u32("SITES", spec.dropout_sites()),
        Const::u32("REC", rl.len),
        Const::u32("DQ", *rl.dense_pre.last().unwrap()),
        Const::u32("CARRY", rl.carry),
        // the head's fields (dense inputs, pre-activations, Q), mirrored in private memory
        Const::u32("HEAD0", rl.dense_in[0]),
        Const::u32("HEAD_LEN", rl.carry - rl.dense_in[0]),
        Const::u32("BLOCKS", grad_blocks(spec)),
        Const::u32("BLOCK_ROWS", GRAD_BLOCK_ROWS as usize),
        Const::u32("BLOCK_COLS", GRAD_BLOCK_COLS as usize),
    ];
    for (k, d) in spec.dense_offsets().iter().enumerate() {
        c.push(Const::u32(format!("DW{k}"), d.w));
        c.push(Const::u32(format!("DB{k}"), d.b));
        c.push(Const::u32(format!("IN{k}"), rl.dense_in[k]));
        c.push(Const::u32(format!("DL{k}"), rl.dense_pre[k]));
    }
    c.push(Const::f32("P_DROP", p));
    c.push(Const::f32("INV_KEEP", inv_keep));
    c
}

/// The composed WGSL of every network kernel of one spec and weight access (`train` holds the
/// entries `train` and `backward`, `optim` both `grad_norm` and `step`), tapes in tiles of
/// `tile` samples, one workgroup each in the per-sample kernels (td_target, train, backward).
pub struct KernelSources {
    pub fetch: WeightFetch,
    pub forward: String,
    pub td_target: String,
    pub train: String,
    pub grad_partial: String,
    pub grad_sum: String,
    pub optim: String,
}

impl KernelSources {
    pub fn new(spec: &NetSpec, access: WeightAccess, tile: usize, fetch: WeightFetch, tape: TapeRead) -> Self {
        let mut consts = consts(spec);
        consts.push(Const::u32("TILE", tile));
        consts.push(Const::u32("ROW_TILES", row_tiles(tile)));
        let (tape_read, gates) = match tape {
            TapeRead::Storage => (shader::NN_TAPE_STORAGE, shader::NN_GATES_STORAGE),
            TapeRead::Texture { width } => {
                consts.push(Const::u32("TAPE_TW", width as usize));
                (shader::NN_TAPE_TEXTURE, shader::NN_GATES_TEXTURE)
            }
        };
        let f = match fetch {
            WeightFetch::Plain => shader::NN_FETCH_PLAIN,
            WeightFetch::Shuffle(sg) => {
                consts.push(Const::u32("FETCH_SG", sg as usize));
                shader::NN_FETCH_SHUFFLE
            }
        };
        let (wm, wt) = match access {
            WeightAccess::Uniform => (shader::NN_WM_UNIFORM, shader::NN_WT_UNIFORM),
            WeightAccess::Storage => (shader::NN_WM_STORAGE, shader::NN_WT_STORAGE),
        };
        let (eval, train) = match spec.model {
            Model::Gru => (shader::GRU, shader::GRU_TRAIN),
            Model::Mlp => (shader::MLP, shader::MLP_TRAIN),
        };
        let nn_wg = |label: &str, wg: usize, modules: &[Module]| {
            let all: Vec<Module> = [shader::HASH, shader::NN_COMMON].iter().chain(modules).copied().collect();
            compose_with(label, wg as u32, &all, &consts, &[])
        };
        let nn = |label: &str, modules: &[Module]| nn_wg(label, WORKGROUP_SIZE as usize, modules);
        let state = shader::NN_STATE;
        let (fm, ft) = (f.instance("WM"), f.instance("WT"));
        KernelSources {
            fetch,
            forward: nn("nn forward", &[wm, fm, state, eval.instance("WM"), shader::NN_FORWARD]),
            td_target: nn_wg("nn td_target", tile, &[wm, wt, fm, ft, state, eval.instance("WM"), eval.instance("WT"), shader::TD_TARGET]),
            train: nn_wg("nn train", tile, &[wm, fm, shader::DENSE, gates, train, shader::TRAIN]),
            grad_partial: nn("nn grad_partial", &[tape_read, shader::GRAD_PARTIAL]),
            grad_sum: nn("nn grad_sum", &[shader::GRAD_SUM]),
            optim: nn("nn optim", &[shader::OPTIM]),
        }
    }
}

/// The kernel registry of one network spec: every pipeline and bind-group layout, built once.
pub struct NetKernels {
    pub spec: NetSpec,
    pub access: WeightAccess,
    pub fetch: WeightFetch,
    pub tape: TapeRead,
    /// Samples per tile of the tapes.
    pub tile: usize,
    pub forward: Kernel,
    pub td_target: Kernel,
    pub train: Kernel,
    /// The head, loss and the head's backward after the train steps (train.wgsl).
    pub head_loss: Kernel,
    pub backward: Kernel,
    pub grad_partial: Kernel,
    pub grad_sum: Kernel,
    pub grad_norm: Kernel,
    pub step: Kernel,
}

impl NetKernels {
    /// The kernels for tiles of `tile` samples, fetching weights as `fetch` asks (None: as
    /// [`WeightFetch::for_adapter`] says), `grad_partial` reading the tapes as `tape` says.
    pub fn new(ctx: &GpuContext, spec: &NetSpec, tile: usize, fetch: Option<WeightFetch>, tape: TapeRead) -> Result<Self, GpuError> {
        spec.validate().map_err(|e| GpuError::Invalid(e.to_string()))?;
        let p = spec.num_params();
        let access = if (p.div_ceil(4) * 16) as u64 <= ctx.limits.max_uniform_buffer_binding_size {
            WeightAccess::Uniform
        } else {
            WeightAccess::Storage
        };
        let w = match access {
            WeightAccess::Uniform => Binding::Uniform,
            WeightAccess::Storage => Binding::ReadOnly,
        };
        let fetch = match fetch.unwrap_or_else(|| WeightFetch::for_adapter(ctx)) {
            // the shuffles need whole subgroups of active invocations
            WeightFetch::Shuffle(sg) if (sg as usize) > tile => WeightFetch::Plain,
            f => f,
        };
        let src = KernelSources::new(spec, access, tile, fetch, tape);
        use Binding::{ReadOnly as R, ReadWrite as RW, Uniform as U};
        let tape_binding = match tape {
            TapeRead::Storage => R,
            TapeRead::Texture { .. } => Binding::Texture,
        };
        let forward = Kernel::new(ctx, "nn forward", &src.forward, "forward", &[w, U, R, RW, RW])?;
        let t = tile as u32;
        let td_target = Kernel::sized(ctx, "nn td_target", &src.td_target, "td_target", &[w, w, U, R, R, RW, RW], t)?;
        // with the gate texture (nn_gates_texture.wgsl) train and head_loss bind the gate record
        // at binding 9 (head_loss does not use it) and backward the texture
        let mut train_layout = vec![w, U, U, R, R, R, RW, RW, R];
        let mut backward_layout = train_layout.clone();
        if let TapeRead::Texture { .. } = tape {
            train_layout.push(RW);
            backward_layout.push(Binding::Texture);
        }
        let train = Kernel::sized(ctx, "nn train", &src.train, "train", &train_layout, t)?;
        let head_loss = Kernel::sized(ctx, "nn head_loss", &src.train, "head_loss", &train_layout, t)?;
        let backward = Kernel::sized(ctx, "nn backward", &src.train, "backward", &backward_layout, t)?;
        let grad_partial = Kernel::new(ctx, "nn grad_partial", &src.grad_partial, "grad_partial", &[U, U, tape_binding, RW])?;
        let grad_sum = Kernel::new(ctx, "nn grad_sum", &src.grad_sum, "grad_sum", &[U, R, RW])?;
        let optim_layout = [U, RW, R, R, RW, RW, RW];
        let grad_norm = Kernel::new(ctx, "nn grad_norm", &src.optim, "grad_norm", &optim_layout)?;
        let step = Kernel::new(ctx, "nn step", &src.optim, "step", &optim_layout)?;
        Ok(NetKernels {
            spec: spec.clone(),
            access,
            fetch,
            tape,
            tile,
            forward,
            td_target,
            train,
            head_loss,
            backward,
            grad_partial,
            grad_sum,
            grad_norm,
            step,
        })
    }
}

/// Copy `buffer` (whole rows of rgba32float texels) into `texture`: texel i = vec4 i, row-major.
fn copy_to_texture(enc: &mut wgpu::CommandEncoder, buffer: &wgpu::Buffer, texture: &wgpu::Texture) {
    enc.copy_buffer_to_texture(
        wgpu::TexelCopyBufferInfo {
            buffer,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(texture.width() * 16), rows_per_image: None },
        },
        texture.as_image_copy(),
        texture.size(),
    );
}

fn uniform_rw<T: Pod>(ctx: &GpuContext, label: &str, v: &T) -> Result<wgpu::Buffer, GpuError> {
    kernel::uniform_from(ctx, label, std::slice::from_ref(v))
}

/// A weight buffer the kernels read: the uniform copy, or the storage buffer itself.
fn weight_view(ctx: &GpuContext, access: WeightAccess, label: &str, w: &[f32]) -> Result<Option<wgpu::Buffer>, GpuError> {
    match access {
        WeightAccess::Uniform => {
            let mut padded = w.to_vec();
            padded.resize(w.len().div_ceil(4) * 4, 0.0);
            Ok(Some(kernel::uniform_from(ctx, label, &padded)?))
        }
        WeightAccess::Storage => Ok(None),
    }
}

/// The stages of an update, as [`GpuUpdater::time_stages`] names them.
pub const STAGES: [&str; 6] = ["td_target", "train", "backward", "grad_partial", "grad_sum", "norm_step"];

/// One recorded dispatch of an update: its stage (index into [`STAGES`]), bind group and size.
struct Dispatch {
    stage: usize,
    /// In the train stage: the head's entry point (`head_loss`) rather than the steps' (`train`).
    head: bool,
    /// Copy the gate record into the gate texture before this dispatch (the wave's first
    /// backward, with [`TapeRead::Texture`]).
    copy_gates: bool,
    group: wgpu::BindGroup,
    /// Invocations, or for `grad_partial` the workgroups across (parameter blocks) and down (tiles).
    size: (u32, u32),
}

/// An eval forward of the main net over `count` windows, bound once: the window steps of each
/// dispatch, their uniforms and bind groups, the eval state buffer.
pub struct EvalForward {
    pub count: usize,
    groups: Vec<wgpu::BindGroup>,
    _passes: Vec<wgpu::Buffer>,
    _state: wgpu::Buffer,
}

impl EvalForward {
    /// Record the forward's dispatches.
    pub fn encode(&self, kernels: &NetKernels, pass: &mut wgpu::ComputePass<'_>) {
        for g in &self.groups {
            kernels.forward.dispatch(pass, g, self.count as u32);
        }
    }

    /// Dispatches of one forward.
    pub fn dispatches(&self) -> usize {
        self.groups.len()
    }
}

/// Choices a [`GpuUpdater`] normally takes from the adapter, forced (tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UpdaterOptions {
    /// Most tiles per wave.
    pub max_rows: Option<usize>,
    /// The weight fetch (None: [`WeightFetch::for_adapter`]).
    pub fetch: Option<WeightFetch>,
    /// A loop budget per dispatch in place of the adapter's ([`loop_budget`]; tests set a small
    /// one so that every pass is split into dispatches).
    pub loop_budget: Option<u64>,
    /// How `grad_partial` reads the tapes (None: [`TapeRead::for_adapter`]).
    pub tape: Option<TapeRead>,
}

/// One double-DQN learner on a wgpu device: main and target weights, Adam state, the batch
/// buffers for a fixed batch size, the tapes, TD state and partial gradients of
/// [`UpdatePlan`], and every dispatch of an update with its bind group, made once.
pub struct GpuUpdater {
    pub kernels: NetKernels,
    pub cfg: UpdateConfig,
    pub batch: usize,
    pub plan: UpdatePlan,
    /// The adapter's loop budget ([`loop_budget`]).
    pub budget: Option<u64>,
    /// Updates done so far.
    pub updates: u32,
    w: wgpu::Buffer,
    wt: wgpu::Buffer,
    wu: Option<wgpu::Buffer>,
    wtu: Option<wgpu::Buffer>,
    grad: wgpu::Buffer,
    /// Adam's first and second moments [P] (zeros for SGD).
    adam_m: wgpu::Buffer,
    adam_v: wgpu::Buffer,
    /// s, s2 [B, n, D].
    s: wgpu::Buffer,
    s2: wgpu::Buffer,
    actions: wgpu::Buffer,
    rgd: wgpu::Buffer,
    y: wgpu::Buffer,
    /// Per-sample loss terms [B] (unweighted).
    loss: wgpu::Buffer,
    /// Importance weights [B] of the dL/dQ (prioritised replay; 1 each until set).
    weight: wgpu::Buffer,
    /// Whether `weight` holds other values than 1.
    weighted: bool,
    stats: wgpu::Buffer,
    up: wgpu::Buffer,
    /// Every dispatch of an update in order.
    dispatches: Vec<Dispatch>,
    g_norm: wgpu::BindGroup,
    g_step: wgpu::BindGroup,
    /// The tapes of one wave, and their copy that `grad_partial` reads with [`TapeRead::Texture`].
    tape: wgpu::Buffer,
    tape_texture: Option<wgpu::Texture>,
    /// The gates the train forward records for the backward, with [`TapeRead::Texture`]
    /// (nn_gates_texture.wgsl).
    gate_texture: Option<wgpu::Texture>,
    /// What the train forward writes for the gate texture: one vec4 per unit and step, copied
    /// in before the backward (on lavapipe the texture's own stores took about 12 ms at
    /// B = 4096, more than the buffer's stores and the copy).
    gates: Option<wgpu::Buffer>,
    // buffers only the bind groups above read, kept with them
    _held: Vec<wgpu::Buffer>,
}

impl GpuUpdater {
    /// A learner for batches of `batch` samples, main = target = `main` (length P).
    pub fn new(ctx: &GpuContext, spec: &NetSpec, cfg: UpdateConfig, batch: usize, main: &[f32]) -> Result<Self, GpuError> {
        Self::with_max_rows(ctx, spec, cfg, batch, main, None)
    }

    /// As [`GpuUpdater::new`] with at most `max_rows` tiles per wave (tests use it so that an
    /// update takes several waves).
    pub fn with_max_rows(
        ctx: &GpuContext,
        spec: &NetSpec,
        cfg: UpdateConfig,
        batch: usize,
        main: &[f32],
        max_rows: Option<usize>,
    ) -> Result<Self, GpuError> {
        Self::with_options(ctx, spec, cfg, batch, main, &UpdaterOptions { max_rows, ..Default::default() })
    }

    /// As [`GpuUpdater::new`] with the layout and weight fetch forced (tests).
    pub fn with_options(
        ctx: &GpuContext,
        spec: &NetSpec,
        cfg: UpdateConfig,
        batch: usize,
        main: &[f32],
        opts: &UpdaterOptions,
    ) -> Result<Self, GpuError> {
        let max_rows = opts.max_rows;
        spec.validate().map_err(|e| GpuError::Invalid(e.to_string()))?;
        let p = spec.num_params();
        if main.len() != p {
            return Err(GpuError::Invalid(format!("{} parameters given, the spec has {p}", main.len())));
        }
        if batch == 0 {
            return Err(GpuError::Invalid("batch size 0".into()));
        }
        // sizes first: compiling the kernels of a net that cannot run would only waste time
        kernel::check_size(ctx, "nn weights", p as u64 * 4, true)?;
        let wl = spec.window_len();
        kernel::check_size(ctx, "nn windows", (batch * wl) as u64 * 4, true)?;
        let budget = opts.loop_budget.or(loop_budget(ctx));
        let mut plan = UpdatePlan::new(spec, batch, &ctx.limits, budget, max_rows)?;
        eval_segments(spec, budget)?;
        let tape_read = opts.tape.unwrap_or_else(|| TapeRead::for_adapter(ctx, &plan));
        // with the gate texture: its record buffer and the texture within GATE_BUDGET, in
        // smaller waves where they would not fit
        // bytes per row of the wave: 16 per texel in the record and again in the texture
        let gate_row = plan.gate_texels / plan.rows as u64 * 2 * 16;
        if matches!(tape_read, TapeRead::Texture { .. }) && gate_row * plan.rows as u64 > GATE_BUDGET {
            let cap = ((GATE_BUDGET / gate_row.max(1)) as usize).max(1);
            plan = UpdatePlan::new(spec, batch, &ctx.limits, budget, Some(cap.min(max_rows.unwrap_or(usize::MAX))))?;
        }
        let kernels = NetKernels::new(ctx, spec, plan.tile, opts.fetch, tape_read)?;
        let f4 = 4u64;
        let w = kernel::storage_from(ctx, "nn w", main)?;
        let wt = kernel::storage_from(ctx, "nn w target", main)?;
        let wu = weight_view(ctx, kernels.access, "nn w uniform", main)?;
        let wtu = weight_view(ctx, kernels.access, "nn w target uniform", main)?;
        let adam_m = kernel::storage_zeroed(ctx, "nn adam m", p as u64 * f4)?;
        let adam_v = kernel::storage_zeroed(ctx, "nn adam v", p as u64 * f4)?;
        let grad = kernel::storage_zeroed(ctx, "nn grad", p as u64 * f4)?;
        let s = kernel::storage_zeroed(ctx, "nn windows s", (batch * wl) as u64 * f4)?;
        let s2 = kernel::storage_zeroed(ctx, "nn windows s'", (batch * wl) as u64 * f4)?;
        let actions = kernel::storage_zeroed(ctx, "nn actions", batch as u64 * f4)?;
        let rgd = kernel::storage_zeroed(ctx, "nn r gamma done", batch as u64 * 16)?;
        let y = kernel::storage_zeroed(ctx, "nn y", batch as u64 * f4)?;
        let loss = kernel::storage_zeroed(ctx, "nn loss", batch as u64 * f4)?;
        let weight = kernel::storage_from(ctx, "nn importance weights", &vec![1.0f32; batch])?;
        let state = kernel::storage_zeroed(ctx, "nn td state", plan.state_bytes)?;
        let texture = |label: &str, texels: u64, width: u32, usage: wgpu::TextureUsages| {
            let size = wgpu::Extent3d { width, height: texture_rows(texels, width) as u32, depth_or_array_layers: 1 };
            ctx.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | usage,
                view_formats: &[],
            })
        };
        let (tape_texture, gate_texture) = match tape_read {
            TapeRead::Storage => (None, None),
            TapeRead::Texture { width } => (
                Some(texture("nn training tape texture", plan.tape_texels(), width, wgpu::TextureUsages::COPY_DST)),
                Some(texture("nn gate texture", plan.gate_texels, width, wgpu::TextureUsages::COPY_DST)),
            ),
        };
        // the texture's copy takes whole rows of texels: the buffer is padded to them
        let tape_bytes = tape_texture.as_ref().map_or(plan.tape_bytes, texture_bytes);
        let tape = kernel::storage_zeroed(ctx, "nn training tape", tape_bytes)?;
        let tape_view = tape_texture.as_ref().map(|t| t.create_view(&Default::default()));
        let gate_view = gate_texture.as_ref().map(|t| t.create_view(&Default::default()));
        // the train forward's gate record, copied into the gate texture for the backward
        let gates = gate_texture.as_ref().map(|t| kernel::storage_zeroed(ctx, "nn gate record", texture_bytes(t))).transpose()?;
        let partials = kernel::storage_zeroed(ctx, "nn partial gradients", plan.partial_bytes)?;
        let stats = kernel::storage_zeroed(ctx, "nn stats", 16)?;
        let descs = kernel::uniform_from(ctx, "nn grad descriptors", &grad_descs(spec))?;
        let up = uniform_rw(ctx, "nn update params", &UpdateParams::zeroed())?;
        let wm_view = wu.as_ref().unwrap_or(&w);
        let wt_view = wtu.as_ref().unwrap_or(&wt);
        let k = &kernels;
        let mut dispatches = Vec::new();
        let mut held = Vec::new();
        let param_blocks = (grad_blocks(spec) as u32).div_ceil(k.grad_partial.workgroup_size).min(65535);
        for wave in 0..plan.waves {
            // `first`: the head's dispatch in the train stage, the wave's first in the backward
            let mut add = |stage: usize, steps: (u32, u32), first: bool| -> Result<(), GpuError> {
                let head = stage == 1 && first;
                let copy_gates = stage == 2 && first && gates.is_some();
                let pp = plan.pass(batch, wave, steps);
                let ub = uniform_rw(ctx, STAGES[stage], &pp)?;
                let invocations = pp.rows * plan.tile as u32;
                let (group, size) = match stage {
                    0 => (k.td_target.bind(ctx, &[wm_view, wt_view, &ub, &s2, &rgd, &state, &y]), (invocations, 1)),
                    1 | 2 => {
                        let mut r: Vec<wgpu::BindingResource> =
                            [wm_view, &ub, &up, &s, &actions, &y, &loss, &tape, &weight].iter().map(|b| b.as_entire_binding()).collect();
                        if stage == 1 {
                            r.extend(gates.as_ref().map(|g| g.as_entire_binding()));
                        } else {
                            r.extend(gate_view.as_ref().map(wgpu::BindingResource::TextureView));
                        }
                        let kernel = match (stage, head) {
                            (1, false) => &k.train,
                            (1, true) => &k.head_loss,
                            _ => &k.backward,
                        };
                        (kernel.bind_resources(ctx, r), (invocations, 1))
                    }
                    _ => {
                        let tapes = match &tape_view {
                            Some(view) => wgpu::BindingResource::TextureView(view),
                            None => tape.as_entire_binding(),
                        };
                        let group = k.grad_partial.bind_resources(
                            ctx,
                            vec![ub.as_entire_binding(), descs.as_entire_binding(), tapes, partials.as_entire_binding()],
                        );
                        (group, (param_blocks, pp.rows.div_ceil(row_tiles(plan.tile) as u32)))
                    }
                };
                dispatches.push(Dispatch { stage, head, copy_gates, group, size });
                held.push(ub);
                Ok(())
            };
            for &s in &plan.td {
                add(0, s, false)?;
            }
            for &s in &plan.train {
                add(1, s, false)?;
            }
            add(1, (spec.window as u32, spec.window as u32), true)?;
            for (n, &s) in plan.backward.iter().enumerate() {
                add(2, s, n == 0)?;
            }
            add(3, (0, 0), false)?;
        }
        let rows = uniform_rw(ctx, "nn rows", &PassParams { rows: plan.partial_rows as u32, ..plan.pass(batch, 0, (0, 0)) })?;
        dispatches.push(Dispatch {
            stage: 4,
            head: false,
            copy_gates: false,
            group: k.grad_sum.bind(ctx, &[&rows, &partials, &grad]),
            size: (p as u32, 1),
        });
        held.extend([rows, descs, state, partials]);
        let g_norm = kernels.grad_norm.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        let g_step = kernels.step.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        Ok(GpuUpdater {
            kernels,
            cfg,
            batch,
            plan,
            budget,
            updates: 0,
            w,
            wt,
            wu,
            wtu,
            grad,
            adam_m,
            adam_v,
            s,
            s2,
            actions,
            rgd,
            y,
            loss,
            weight,
            weighted: false,
            stats,
            up,
            dispatches,
            g_norm,
            g_step,
            tape,
            tape_texture,
            gate_texture,
            gates,
            _held: held,
        })
    }

    pub fn spec(&self) -> &NetSpec {
        &self.kernels.spec
    }

    /// Dispatches recorded by one [`GpuUpdater::update`].
    pub fn dispatches_per_update(&self) -> usize {
        // the recorded ones, then grad_norm and step
        self.dispatches.len() + 2
    }

    /// Upload a batch of exactly `self.batch` transitions (with its importance weights).
    pub fn upload_batch(&mut self, ctx: &GpuContext, b: &Batch) -> Result<(), GpuError> {
        let wl = self.spec().window_len();
        if b.len() != self.batch || b.s.len() != self.batch * wl || b.s2.len() != self.batch * wl {
            return Err(GpuError::Invalid(format!("batch of {} transitions, the updater was built for {}", b.len(), self.batch)));
        }
        if let Some(a) = b.a.iter().find(|a| **a as usize >= self.spec().actions) {
            return Err(GpuError::Invalid(format!("action {a} out of range")));
        }
        let rgd: Vec<[f32; 4]> = (0..b.len()).map(|i| [b.r[i], b.gamma[i], b.done[i], 0.0]).collect();
        ctx.queue.write_buffer(&self.s, 0, bytemuck::cast_slice(&b.s));
        ctx.queue.write_buffer(&self.s2, 0, bytemuck::cast_slice(&b.s2));
        ctx.queue.write_buffer(&self.actions, 0, bytemuck::cast_slice(&b.a));
        ctx.queue.write_buffer(&self.rgd, 0, bytemuck::cast_slice(&rgd));
        self.set_weights(ctx, &b.weight)
    }

    /// Importance weights [B] of the next updates' samples (empty: 1 each); the caller checks
    /// them ([`crate::agent::backend::check_weights`]).
    pub fn set_weights(&mut self, ctx: &GpuContext, weight: &[f32]) -> Result<(), GpuError> {
        if weight.is_empty() {
            if self.weighted {
                ctx.queue.write_buffer(&self.weight, 0, bytemuck::cast_slice(&vec![1.0f32; self.batch]));
                self.weighted = false;
            }
            return Ok(());
        }
        if weight.len() != self.batch {
            return Err(GpuError::Invalid(format!("{} importance weights, the updater was built for {}", weight.len(), self.batch)));
        }
        ctx.queue.write_buffer(&self.weight, 0, bytemuck::cast_slice(weight));
        self.weighted = true;
        Ok(())
    }

    /// The per-sample loss buffer `[B]` (unweighted) the update writes.
    pub fn loss_buffer(&self) -> &wgpu::Buffer {
        &self.loss
    }

    /// The uniform block of the next update.
    pub fn update_params(&self) -> UpdateParams {
        let o = self.cfg.optim;
        let (step_size, bc2_sqrt) = optim::adam_coeffs(&o, self.updates + 1);
        UpdateParams {
            iteration: self.updates,
            seed: self.cfg.dropout_seed,
            loss_kind: self.cfg.loss.kind.code(),
            batch: self.batch as u32,
            lr: o.lr,
            beta1: o.beta1,
            beta2: o.beta2,
            eps: o.eps,
            step_size,
            bc2_sqrt,
            clip: o.clip,
            optim: (o.kind == OptimKind::Adam) as u32,
            action_gap: self.cfg.loss.action_gap,
            _pad: [0; 3],
        }
    }

    /// Record the dispatches of one update whose stage passes `keep`, in order.
    /// Record the dispatches of the stages `keep` takes, in compute passes on `enc`; with
    /// [`TapeRead::Texture`] each `grad_partial` is preceded by the copy of the tapes into the
    /// texture (between two passes).
    fn encode(&self, enc: &mut wgpu::CommandEncoder, keep: impl Fn(usize) -> bool) {
        let k = &self.kernels;
        let desc = wgpu::ComputePassDescriptor { label: Some("nn update"), timestamp_writes: None };
        let mut pass = enc.begin_compute_pass(&desc).forget_lifetime();
        for d in self.dispatches.iter().filter(|d| keep(d.stage)) {
            match d.stage {
                0 => k.td_target.dispatch(&mut pass, &d.group, d.size.0),
                1 if d.head => k.head_loss.dispatch(&mut pass, &d.group, d.size.0),
                1 => k.train.dispatch(&mut pass, &d.group, d.size.0),
                2 => {
                    if let (true, Some(texture), Some(gates)) = (d.copy_gates, &self.gate_texture, &self.gates) {
                        drop(pass);
                        copy_to_texture(enc, gates, texture);
                        pass = enc.begin_compute_pass(&desc).forget_lifetime();
                    }
                    k.backward.dispatch(&mut pass, &d.group, d.size.0)
                }
                3 => {
                    if let Some(texture) = &self.tape_texture {
                        drop(pass);
                        copy_to_texture(enc, &self.tape, texture);
                        pass = enc.begin_compute_pass(&desc).forget_lifetime();
                    }
                    pass.set_pipeline(&k.grad_partial.pipeline);
                    pass.set_bind_group(0, &d.group, &[]);
                    pass.dispatch_workgroups(d.size.0, d.size.1, 1);
                }
                _ => k.grad_sum.dispatch(&mut pass, &d.group, d.size.0),
            }
        }
        if keep(5) {
            k.grad_norm.dispatch(&mut pass, &self.g_norm, WORKGROUP_SIZE);
            k.step.dispatch(&mut pass, &self.g_step, self.spec().num_params() as u32);
        }
    }

    /// Bytes of every buffer and texture this learner allocated ([`UpdatePlan::buffer_bytes`],
    /// the tape's padding to whole texture rows, its texture, the gate record and its texture).
    pub fn buffer_bytes(&self) -> u64 {
        let textures: u64 = [&self.tape_texture, &self.gate_texture].iter().filter_map(|t| t.as_ref()).map(texture_bytes).sum();
        let gates = self.gates.as_ref().map_or(0, |g| g.size());
        self.plan.buffer_bytes(self.spec(), self.batch) - self.plan.tape_bytes + self.tape.size() + textures + gates
    }

    /// One update on the uploaded batch: recorded in one pass and submitted; nothing waits.
    pub fn update(&mut self, ctx: &GpuContext) {
        ctx.queue.write_buffer(&self.up, 0, bytemuck::bytes_of(&self.update_params()));
        let p = self.spec().num_params() as u64;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn update") });
        self.encode(&mut enc, |_| true);
        if let Some(wu) = &self.wu {
            enc.copy_buffer_to_buffer(&self.w, 0, wu, 0, p * 4);
        }
        ctx.queue.submit([enc.finish()]);
        self.updates += 1;
    }

    /// target <- main (buffer copies).
    pub fn sync_target(&self, ctx: &GpuContext) {
        let bytes = self.spec().num_params() as u64 * 4;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn sync target") });
        enc.copy_buffer_to_buffer(&self.w, 0, &self.wt, 0, bytes);
        if let Some(wtu) = &self.wtu {
            enc.copy_buffer_to_buffer(&self.w, 0, wtu, 0, bytes);
        }
        ctx.queue.submit([enc.finish()]);
    }

    /// Overwrite the main net's parameters (length P).
    pub fn set_params(&self, ctx: &GpuContext, w: &[f32]) -> Result<(), GpuError> {
        self.write_weights(ctx, &self.w, self.wu.as_ref(), w)
    }

    /// Overwrite the target net's parameters (length P).
    pub fn set_target(&self, ctx: &GpuContext, w: &[f32]) -> Result<(), GpuError> {
        self.write_weights(ctx, &self.wt, self.wtu.as_ref(), w)
    }

    fn write_weights(&self, ctx: &GpuContext, storage: &wgpu::Buffer, uniform: Option<&wgpu::Buffer>, w: &[f32]) -> Result<(), GpuError> {
        if w.len() != self.spec().num_params() {
            return Err(GpuError::Invalid(format!("{} parameters given, the spec has {}", w.len(), self.spec().num_params())));
        }
        ctx.queue.write_buffer(storage, 0, bytemuck::cast_slice(w));
        if let Some(u) = uniform {
            ctx.queue.write_buffer(u, 0, bytemuck::cast_slice(w));
        }
        Ok(())
    }

    /// Seconds per update spent in each stage of [`STAGES`] (td_target = both nets' eval
    /// forwards on s' and the TD target; train = train forward, loss and the head's backward;
    /// backward = BPTT; grad_partial = each tile's gradient; grad_sum; norm_step = gradient norm,
    /// clipping and the optimiser step; with [`TapeRead::Texture`] grad_partial includes the
    /// copy of the tapes into their texture), each stage's dispatches submitted alone `reps` times on
    /// the uploaded batch and waited for. For the benchmark; it changes the gradient and
    /// optimiser state buffers.
    pub fn time_stages(&self, ctx: &GpuContext, reps: usize) -> Result<Vec<(&'static str, f64)>, GpuError> {
        ctx.queue.write_buffer(&self.up, 0, bytemuck::bytes_of(&self.update_params()));
        let mut out = Vec::new();
        for (stage, name) in STAGES.into_iter().enumerate() {
            if stage == 2 && self.plan.backward.is_empty() {
                continue;
            }
            kernel::wait_idle(ctx)?;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(name) });
                self.encode(&mut enc, |s| s == stage);
                ctx.queue.submit([enc.finish()]);
            }
            kernel::wait_idle(ctx)?;
            out.push((name, t0.elapsed().as_secs_f64() / reps as f64));
        }
        Ok(out)
    }

    /// The main net's parameters (readback).
    pub fn params(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        kernel::read_back(ctx, &self.w, self.spec().num_params())
    }

    /// The last update's gradient before clipping (readback).
    pub fn grad(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        kernel::read_back(ctx, &self.grad, self.spec().num_params())
    }

    /// The last update's TD targets `[B]` (readback).
    pub fn targets(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        kernel::read_back(ctx, &self.y, self.batch)
    }

    /// The last update's per-sample loss terms `[B]` (readback).
    pub fn losses(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        kernel::read_back(ctx, &self.loss, self.batch)
    }

    /// The last update's mean loss and gradient norm (a 16-byte readback).
    pub fn stats(&self, ctx: &GpuContext) -> Result<UpdateStats, GpuError> {
        let s: Vec<f32> = kernel::read_back(ctx, &self.stats, 4)?;
        Ok(UpdateStats { loss: s[2], grad_norm: s[0] })
    }

    /// The eval forward of the main net from `windows` [count, n, D] into `q` [count, A], bound
    /// once (the acting forward of a trainer).
    pub fn eval_forward(&self, ctx: &GpuContext, windows: &wgpu::Buffer, q: &wgpu::Buffer, count: usize) -> Result<EvalForward, GpuError> {
        let spec = self.spec();
        let (l, h) = recurrent_dims(spec);
        let lh = l * h;
        // whole workgroups of slots (the kernel never returns early)
        let slots = count.div_ceil(WORKGROUP_SIZE as usize) * WORKGROUP_SIZE as usize;
        let state = kernel::storage_zeroed(ctx, "nn eval state", (slots * 2 * lh * 4) as u64)?;
        let mut passes = Vec::new();
        let mut groups = Vec::new();
        for (t0, t1) in eval_segments(spec, self.budget)? {
            let pp = PassParams { count: count as u32, rows: 0, first: 0, accumulate: 0, t0, t1, slots: count as u32, pad: 0 };
            let ub = uniform_rw(ctx, "nn eval pass", &pp)?;
            groups.push(self.kernels.forward.bind(ctx, &[self.main_view(), &ub, windows, &state, q]));
            passes.push(ub);
        }
        Ok(EvalForward { count, groups, _passes: passes, _state: state })
    }

    /// Eval-mode Q `[B, A]` of the main net for windows [B, n, D]. A convenience for tests and
    /// evaluation: it allocates its own buffers and waits for the result.
    pub fn forward(&self, ctx: &GpuContext, windows: &[f32]) -> Result<Vec<f32>, GpuError> {
        let spec = self.spec();
        let b = windows.len() / spec.window_len();
        let x = kernel::storage_from(ctx, "nn forward windows", windows)?;
        let q = kernel::storage_zeroed(ctx, "nn forward q", (b * spec.actions) as u64 * 4)?;
        let f = self.eval_forward(ctx, &x, &q, b)?;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn forward") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nn forward"), timestamp_writes: None });
            f.encode(&self.kernels, &mut pass);
        }
        ctx.queue.submit([enc.finish()]);
        kernel::read_back(ctx, &q, b * spec.actions)
    }

    /// The main net's weights as the kernels read them (the uniform copy or the storage buffer).
    pub fn main_view(&self) -> &wgpu::Buffer {
        self.wu.as_ref().unwrap_or(&self.w)
    }

    // ---- buffers for a trainer that builds batches on the device (agent::gpu_backend) ----

    /// The batch inputs: s, s2 [B, n, D] f32, actions [B] u32, rgd [B] ([r, gamma, done, 0]).
    pub fn batch_buffers(&self) -> [&wgpu::Buffer; 4] {
        [&self.s, &self.s2, &self.actions, &self.rgd]
    }

    /// The main net's weights [P]: the storage buffer, and the uniform copy the kernels read
    /// when the access is [`WeightAccess::Uniform`].
    pub fn main_buffers(&self) -> (&wgpu::Buffer, Option<&wgpu::Buffer>) {
        (&self.w, self.wu.as_ref())
    }

    /// The target net's weights [P], as [`GpuUpdater::main_buffers`].
    pub fn target_buffers(&self) -> (&wgpu::Buffer, Option<&wgpu::Buffer>) {
        (&self.wt, self.wtu.as_ref())
    }

    /// The Adam moments m, v [P] (zeros for SGD).
    pub fn adam_buffers(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.adam_m, &self.adam_v)
    }

    /// [grad norm, clip scale, mean loss, 0] of the last update.
    pub fn stats_buffer(&self) -> &wgpu::Buffer {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The composed source of every network kernel parses and validates (naga, as wgpu does
    /// when it builds the pipelines), for both models, with and without dropout, both weight
    /// accesses, two tile sizes.
    #[test]
    fn every_kernel_source_validates() {
        for spec in [NetSpec::paper(), NetSpec::paper().with_dropout(0.1), NetSpec::gru(5, 2, 1, 3), NetSpec::mlp(11, 8).with_dropout(0.2)]
        {
            for (access, tile, fetch, tape) in [
                (WeightAccess::Uniform, 64, WeightFetch::Shuffle(8), TapeRead::Texture { width: TAPE_TEXTURE_WIDTH }),
                (WeightAccess::Storage, 16, WeightFetch::Plain, TapeRead::Storage),
            ] {
                let s = KernelSources::new(&spec, access, tile, fetch, tape);
                assert!(s.train.contains(&format!("const TILE: u32 = {tile}u;")) && s.train.contains(&format!("const WG: u32 = {tile}u;")));
                for (name, src) in [
                    ("forward", &s.forward),
                    ("td_target", &s.td_target),
                    ("train", &s.train),
                    ("grad_partial", &s.grad_partial),
                    ("grad_sum", &s.grad_sum),
                    ("optim", &s.optim),
                ] {
                    let label = format!("{:?} L{} H{} {access:?} {fetch:?}: {name}", spec.model, spec.layers, spec.hidden);
                    shader::tests::validate_with(&label, src, wgpu::naga::valid::Capabilities::SUBGROUP);
                }
            }
        }
    }

    #[test]
    fn record_layout_and_descriptors_cover_every_tensor() {
        for spec in [NetSpec::paper(), NetSpec::gru(5, 2, 1, 3), NetSpec::mlp(11, 8)] {
            let d = grad_descs(&spec);
            let t = spec.tensors();
            assert_eq!(d.len(), t.len());
            for (d, t) in d.iter().zip(&t) {
                assert_eq!(d.offset as usize, t.offset, "{}", t.name);
                let cols = if t.shape.len() == 2 { t.shape[1] } else { 0 };
                assert_eq!((d.rows as usize, d.cols as usize), (t.shape[0], cols), "{}", t.name);
            }
            let rl = RecordLayout::new(&spec);
            assert_eq!(rl.carry, rl.dense_pre.last().unwrap() + spec.actions);
            let carry = if spec.model == Model::Gru { (spec.layers + 1) * spec.hidden } else { 0 };
            assert_eq!(rl.len, rl.carry + carry);
        }
    }

    /// Without a loop budget every pass is one dispatch; with the software adapter's, the paper
    /// net still is, while H = 96 splits its window (n = 8) into dispatches that each stay
    /// within the budget, the backward's in descending order of steps.
    #[test]
    fn passes_are_split_to_fit_the_loop_budget() {
        let limits = wgpu::Limits::default();
        let paper = UpdatePlan::new(&NetSpec::paper(), 256, &limits, Some(CPU_LOOP_BUDGET), None).unwrap();
        assert_eq!((paper.td.clone(), paper.train.clone(), paper.backward.clone()), (vec![(0, 8)], vec![(0, 8)], vec![(0, 8)]));
        let h96 = NetSpec::gru(11, 8, 3, 96);
        let free = UpdatePlan::new(&h96, 256, &limits, None, None).unwrap();
        assert_eq!((free.td.len(), free.train.len(), free.backward.len()), (1, 1, 1));
        let cpu = UpdatePlan::new(&h96, 256, &limits, Some(CPU_LOOP_BUDGET), None).unwrap();
        assert!(cpu.td.len() > 1 && cpu.train.len() > 1 && cpu.backward.len() > 1, "{cpu:?}");
        let c = LoopCosts::new(&h96);
        for (list, step, head) in [(&cpu.td, 2 * c.eval_step, 2 * c.eval_head), (&cpu.train, c.train_step, c.train_head)] {
            assert_eq!((list[0].0, list.last().unwrap().1), (0, 8));
            for w in list.windows(2) {
                assert_eq!(w[0].1, w[1].0);
            }
            for &(t0, t1) in list.iter() {
                let cost = step * (t1 - t0) as u64 + if t1 == 8 { head } else { 0 };
                assert!(cost <= CPU_LOOP_BUDGET, "{t0}..{t1}: {cost}");
            }
        }
        assert_eq!((cpu.backward[0].1, cpu.backward.last().unwrap().0), (8, 0));
        assert!(cpu.backward.windows(2).all(|w| w[0].0 == w[1].1));
        // a step over the budget is an error that says why
        let wide = NetSpec::gru(11, 8, 3, 1024);
        let e = UpdatePlan::new(&wide, 64, &limits, Some(CPU_LOOP_BUDGET), None).unwrap_err().to_string();
        assert!(e.contains("65535") && e.contains("loop iterations"), "{e}");
    }

    /// The plan keeps every row's tape and gradient within the budgets, gives every tile a row,
    /// and shrinks the tile for a tape too large for the binding.
    #[test]
    fn update_plans_fit_the_budgets_and_cover_the_batch() {
        let limits = wgpu::Limits { max_storage_buffer_binding_size: 128 << 20, ..wgpu::Limits::default() };
        let h64 = NetSpec::gru(11, 8, 3, 64);
        for (spec, batch) in [(NetSpec::paper(), 300), (NetSpec::paper(), 4096), (h64.clone(), 4096), (h64.clone(), 65536)] {
            let plan = UpdatePlan::new(&spec, batch, &limits, None, None).unwrap();
            let tiles = batch.div_ceil(plan.tile);
            assert!(plan.rows * plan.waves >= tiles && plan.rows * (plan.waves - 1) < tiles, "{plan:?}");
            let covered: u32 = (0..plan.waves).map(|w| plan.pass(batch, w, (0, 0)).rows).sum();
            assert_eq!(covered as usize, tiles);
            assert!(plan.tape_bytes <= TAPE_BUDGET && plan.partial_bytes <= PARTIAL_BUDGET, "{plan:?}");
            assert_eq!(plan.tape_bytes, (plan.rows * plan.tile * RecordLayout::new(&spec).len * 4) as u64);
            // each row of partial gradients sums ROW_SAMPLES samples of a wave
            assert_eq!(plan.partial_rows, (plan.rows * plan.tile).div_ceil(ROW_SAMPLES), "{plan:?}");
            assert_eq!(plan.partial_bytes, (plan.partial_rows * spec.num_params() * 4) as u64);
        }
        // H = 64, B = 4096: the tapes of 32 samples are 1.15 MB, so 128 tiles take two waves, of
        // 32 rows of partial gradients
        let plan = UpdatePlan::new(&h64, 4096, &limits, None, None).unwrap();
        assert_eq!((plan.tile, plan.rows, plan.waves, plan.partial_rows), (32, 64, 2, 32));
        assert!(plan.buffer_bytes(&h64, 4096) <= 256 << 20, "{}", plan.buffer_bytes(&h64, 4096));
        // forced to 3 rows
        let plan = UpdatePlan::new(&NetSpec::paper(), 300, &limits, None, Some(3)).unwrap();
        assert_eq!((plan.tile, plan.rows, plan.waves, plan.partial_rows), (32, 3, 4, 2));
        let want = PassParams { count: 300, rows: 1, first: 9, accumulate: 1, t0: 2, t1: 5, slots: 96, pad: 0 };
        assert_eq!(plan.pass(300, 3, (2, 5)), want);
        // a small binding: the tile shrinks until one tile's tape fits
        let tiny = wgpu::Limits { max_storage_buffer_binding_size: 1 << 20, ..wgpu::Limits::default() };
        let plan = UpdatePlan::new(&h64, 4096, &tiny, None, None).unwrap();
        assert!(plan.tile < 64 && plan.tape_bytes <= 1 << 20, "{plan:?}");
    }
}
