//! The network kernels (DESIGN sections 4-6): eval forward, and one double-DQN update as
//! 2 x waves + 3 dispatches in one pass: per wave of tiles `train` (TD target, train forward,
//! loss, BPTT backward, fused; one workgroup per tile of samples) then `grad_partial` (each
//! tile's gradient from its tapes), then `grad_sum` (the fixed-order tree over the tiles'
//! gradients), `grad_norm` (global norm, clip factor, mean loss) and `step` (SGD or Adam), then
//! a buffer copy of the new weights into the uniform copy. The host side owns their pipelines
//! ([`NetKernels`], the registry, built once per network spec) and the buffers of one learner
//! ([`GpuUpdater`]).
//!
//! Shape (shared/notes/wgpu30.md): a workgroup of WG invocations owns a tile of WG samples x all
//! units; each invocation runs one sample time-major (all GRU layers inside one loop over the
//! window), weights read by every invocation at the same address (a broadcast), from a uniform
//! buffer when they fit its 64 KiB binding (about 4x faster than storage on lavapipe), else
//! from a read-only storage buffer. The spec's sizes are compiled into each shader as constants
//! ([`consts`]), so each spec gets its own pipelines; [`KernelSources`] composes them.
//!
//! Gradient without per-sample records of the parameters: each sample's forward keeps its tape
//! (inputs, gates, then deltas; [`RecordLayout`], a few floats per unit and step) in its tile's
//! slot of the tape buffer; `grad_partial` then sums each tile's gradient, workgroups of
//! consecutive parameters of one tile, one invocation per parameter, into the tile's row of the
//! partial buffer. A batch with more tiles than the budgets give rows is done in waves that
//! reuse the slots and add to the rows, so the memory is rows x (tape of one tile + P) floats
//! ([`UpdatePlan`]), whatever the batch. `grad_sum` adds the rows in a fixed pairwise tree: no
//! float atomics, and the same inputs on the same adapter give the same bits. (The gradient sum
//! is a kernel of its own, not a second phase of `train` behind a workgroup barrier: on lavapipe,
//! Mesa 22.3, a barrier in a kernel with the train kernel's private arrays corrupted them for
//! n = 8, H = 32.)

use super::kernel::{self, Binding, Kernel};
use super::shader::{self, compose_with, Const, Module, WORKGROUP_SIZE};
use super::{GpuContext, GpuError};
use crate::nn::{optim, spec::Model, Batch, NetSpec, OptimKind, UpdateConfig, UpdateStats};
use bytemuck::{Pod, Zeroable};

/// Samples per tile (= invocations per workgroup of the train kernel) when the adapter allows it
/// and one tile's tape fits; halved until both hold (the fallback ends at 1).
pub const PREFERRED_TILE: usize = 64;
/// Most bytes of the tape buffer (all workgroups' tile tapes), and of the partial-gradient
/// buffer; both also stay within one storage binding.
pub const TAPE_BUDGET: u64 = 128 << 20;
pub const PARTIAL_BUDGET: u64 = 64 << 20;

/// Where the kernels read the weights from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightAccess {
    /// `var<uniform>` (the net fits max_uniform_buffer_binding_size).
    Uniform,
    /// `var<storage, read>` (larger nets).
    Storage,
}

/// Per-sample tape of a training forward (offsets in floats). GRU: for layer l and step t a
/// block [x (in_l) | h_prev (H) | r z nn hn (4H)] (the gates become deltas in backward), then
/// the head; mlp: the head only. Head: for dense layer k, its input at `dense_in[k]` and its
/// pre-activation (later dL/dpre) at `dense_pre[k]`; the last one holds Q, then dL/dQ.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordLayout {
    /// Floats per sample.
    pub len: usize,
    /// Start of GRU layer l's blocks; block (l, t) at `layer[l] + t * block[l]`.
    pub layer: Vec<usize>,
    pub block: Vec<usize>,
    pub dense_in: Vec<usize>,
    pub dense_pre: Vec<usize>,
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
        RecordLayout { len: off, layer, block, dense_in, dense_pre }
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
    pub pad: [u32; 2],
}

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
                pad: [0; 2],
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
            pad: [0; 2],
        };
        out.push(g(d.w, d.input));
        out.push(g(d.b, 0));
    }
    out
}

/// `struct Tiles` of the shaders: the samples of one dispatch and the wave of tiles of the
/// train and gradient kernels.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct TileParams {
    /// Samples (B for the train kernel, windows for the eval forward).
    pub count: u32,
    /// Tiles of this wave (= rows of partial gradients it adds to).
    pub rows: u32,
    /// The wave's first tile.
    pub first: u32,
    /// 0 in the first wave of an update (the rows are written), 1 after (added to).
    pub accumulate: u32,
}

impl TileParams {
    /// `count` samples of an eval forward.
    pub fn samples(count: usize) -> TileParams {
        TileParams { count: count as u32, rows: 0, first: 0, accumulate: 0 }
    }
}

/// How one update's work and memory are laid out, from the spec, the batch and the adapter's
/// limits ([`UpdatePlan::new`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UpdatePlan {
    /// Samples per tile = invocations per workgroup of the train kernel.
    pub tile: usize,
    /// Tiles per wave = rows of partial gradients.
    pub rows: usize,
    /// Waves of one update (each tile of the batch in one).
    pub waves: usize,
    /// Floats of one sample's tape.
    pub tape_len: usize,
    /// Bytes of the tape buffer (rows x tile x tape_len floats).
    pub tape_bytes: u64,
    /// Bytes of the partial gradients (rows x P floats).
    pub partial_bytes: u64,
}

impl UpdatePlan {
    /// The plan for batches of `batch` on an adapter with `limits` (at most `max_rows` rows:
    /// tests use it to make an update take several waves). Errors: one sample's tape, or one row
    /// of P floats, does not fit the budget or a storage binding.
    pub fn new(spec: &NetSpec, batch: usize, limits: &wgpu::Limits, max_rows: Option<usize>) -> Result<UpdatePlan, GpuError> {
        let tape_len = RecordLayout::new(spec).len;
        let p = spec.num_params();
        let binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let tape_budget = TAPE_BUDGET.min(binding);
        let partial_budget = PARTIAL_BUDGET.min(binding);
        let row_tape = |tile: usize| (tile * tape_len * 4) as u64;
        let max_invocations = limits.max_compute_invocations_per_workgroup.min(limits.max_compute_workgroup_size_x) as usize;
        let mut tile = PREFERRED_TILE.min(max_invocations.max(1));
        while tile > 1 && row_tape(tile) > tape_budget {
            tile /= 2;
        }
        if row_tape(tile) > tape_budget {
            return Err(GpuError::BufferTooLarge {
                what: "the training tape of one sample".into(),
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
        let fit = ((tape_budget / row_tape(tile)) as usize).min((partial_budget / (p as u64 * 4)) as usize).min(65535);
        let cap = fit.min(max_rows.unwrap_or(usize::MAX)).max(1);
        let waves = tiles.div_ceil(cap.min(tiles));
        let rows = tiles.div_ceil(waves);
        Ok(UpdatePlan { tile, rows, waves, tape_len, tape_bytes: row_tape(tile) * rows as u64, partial_bytes: (rows * p * 4) as u64 })
    }

    /// The [`TileParams`] of wave `w` of batches of `batch`.
    pub fn wave(&self, batch: usize, w: usize) -> TileParams {
        let tiles = batch.div_ceil(self.tile);
        let first = w * self.rows;
        TileParams { count: batch as u32, rows: self.rows.min(tiles - first) as u32, first: first as u32, accumulate: (w > 0) as u32 }
    }

    /// Bytes of every buffer a [`GpuUpdater`] allocates for batches of `batch` (weights, target,
    /// their uniform copies, Adam moments, gradient, batch inputs, targets, losses, tape,
    /// partial gradients).
    pub fn buffer_bytes(&self, spec: &NetSpec, batch: usize) -> u64 {
        let p = spec.num_params() as u64 * 4;
        let b = batch as u64;
        let windows = 2 * b * spec.window_len() as u64 * 4;
        let per_sample = b * (4 + 16 + 4 + 4);
        7 * p + windows + per_sample + self.tape_bytes + self.partial_bytes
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
}

/// The WGSL constants of one spec, generated for every network kernel.
pub fn consts(spec: &NetSpec) -> Vec<Const> {
    let (l, h) = match spec.model {
        Model::Gru => (spec.layers, spec.hidden),
        Model::Mlp => (1, 1),
    };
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

/// The composed WGSL of every network kernel of one spec and weight access (`optim` holds
/// both `grad_norm` and `step`); the train kernel's workgroups hold `tile` samples.
pub struct KernelSources {
    pub forward: String,
    pub train: String,
    pub grad_partial: String,
    pub grad_sum: String,
    pub optim: String,
}

impl KernelSources {
    pub fn new(spec: &NetSpec, access: WeightAccess, tile: usize) -> Self {
        let (wm, wt) = match access {
            WeightAccess::Uniform => (shader::NN_WM_UNIFORM, shader::NN_WT_UNIFORM),
            WeightAccess::Storage => (shader::NN_WM_STORAGE, shader::NN_WT_STORAGE),
        };
        let (eval, train) = match spec.model {
            Model::Gru => (shader::GRU, shader::GRU_TRAIN),
            Model::Mlp => (shader::MLP, shader::MLP_TRAIN),
        };
        let mut consts = consts(spec);
        consts.push(Const::u32("TILE", tile));
        let nn = |label: &str, wg: usize, modules: &[Module]| {
            let all: Vec<Module> = [shader::HASH, shader::NN_COMMON].iter().chain(modules).copied().collect();
            compose_with(label, wg as u32, &all, &consts, &[])
        };
        let wg = WORKGROUP_SIZE as usize;
        KernelSources {
            forward: nn("nn forward", wg, &[wm, eval.instance("WM"), shader::NN_FORWARD]),
            train: nn("nn train", tile, &[wm, wt, eval.instance("WM"), eval.instance("WT"), shader::DENSE, train, shader::TRAIN]),
            grad_partial: nn("nn grad_partial", wg, &[shader::GRAD_PARTIAL]),
            grad_sum: nn("nn grad_sum", wg, &[shader::GRAD_SUM]),
            optim: nn("nn optim", wg, &[shader::OPTIM]),
        }
    }
}

/// The kernel registry of one network spec: every pipeline and bind-group layout, built once.
pub struct NetKernels {
    pub spec: NetSpec,
    pub access: WeightAccess,
    /// Samples per workgroup of `train`.
    pub tile: usize,
    pub forward: Kernel,
    pub train: Kernel,
    pub grad_partial: Kernel,
    pub grad_sum: Kernel,
    pub grad_norm: Kernel,
    pub step: Kernel,
}

impl NetKernels {
    pub fn new(ctx: &GpuContext, spec: &NetSpec, tile: usize) -> Result<Self, GpuError> {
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
        let src = KernelSources::new(spec, access, tile);
        use Binding::{ReadOnly as R, ReadWrite as RW, Uniform as U};
        let forward = Kernel::new(ctx, "nn forward", &src.forward, "forward", &[w, U, R, RW])?;
        let train = Kernel::sized(ctx, "nn train", &src.train, "train", &[w, w, U, U, R, R, R, RW, RW, RW], tile as u32)?;
        let grad_partial = Kernel::new(ctx, "nn grad_partial", &src.grad_partial, "grad_partial", &[U, U, R, RW])?;
        let grad_sum = Kernel::new(ctx, "nn grad_sum", &src.grad_sum, "grad_sum", &[U, R, RW])?;
        let optim_layout = [U, RW, R, R, RW, RW, RW];
        let grad_norm = Kernel::new(ctx, "nn grad_norm", &src.optim, "grad_norm", &optim_layout)?;
        let step = Kernel::new(ctx, "nn step", &src.optim, "step", &optim_layout)?;
        Ok(NetKernels { spec: spec.clone(), access, tile, forward, train, grad_partial, grad_sum, grad_norm, step })
    }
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

/// One double-DQN learner on a wgpu device: main and target weights, Adam state, the batch
/// buffers for a fixed batch size, the tape and partial gradients of [`UpdatePlan`], and
/// cached bind groups.
pub struct GpuUpdater {
    pub kernels: NetKernels,
    pub cfg: UpdateConfig,
    pub batch: usize,
    pub plan: UpdatePlan,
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
    /// s [B, n, D] then s2 [B, n, D].
    win: wgpu::Buffer,
    actions: wgpu::Buffer,
    rgd: wgpu::Buffer,
    y: wgpu::Buffer,
    loss: wgpu::Buffer,
    stats: wgpu::Buffer,
    up: wgpu::Buffer,
    /// Per wave: the train and grad_partial bind groups.
    g_train: Vec<wgpu::BindGroup>,
    g_partial: Vec<wgpu::BindGroup>,
    g_sum: wgpu::BindGroup,
    g_norm: wgpu::BindGroup,
    g_step: wgpu::BindGroup,
    // buffers only the bind groups above read, kept with them
    /// The tapes of one wave [rows, REC, tile].
    _tape: wgpu::Buffer,
    /// Each row's gradient [rows, P].
    _partials: wgpu::Buffer,
    /// One [`GradDesc`] per tensor (uniform).
    _grad_descs: wgpu::Buffer,
    /// The [`TileParams`] of each wave.
    _waves: Vec<wgpu::Buffer>,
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
        kernel::check_size(ctx, "nn windows (s and s')", (2 * batch * wl) as u64 * 4, true)?;
        let plan = UpdatePlan::new(spec, batch, &ctx.limits, max_rows)?;
        let kernels = NetKernels::new(ctx, spec, plan.tile)?;
        let f4 = 4u64;
        let w = kernel::storage_from(ctx, "nn w", main)?;
        let wt = kernel::storage_from(ctx, "nn w target", main)?;
        let wu = weight_view(ctx, kernels.access, "nn w uniform", main)?;
        let wtu = weight_view(ctx, kernels.access, "nn w target uniform", main)?;
        let adam_m = kernel::storage_zeroed(ctx, "nn adam m", p as u64 * f4)?;
        let adam_v = kernel::storage_zeroed(ctx, "nn adam v", p as u64 * f4)?;
        let grad = kernel::storage_zeroed(ctx, "nn grad", p as u64 * f4)?;
        let win = kernel::storage_zeroed(ctx, "nn windows (s and s')", (2 * batch * wl) as u64 * f4)?;
        let actions = kernel::storage_zeroed(ctx, "nn actions", batch as u64 * f4)?;
        let rgd = kernel::storage_zeroed(ctx, "nn r gamma done", batch as u64 * 16)?;
        let y = kernel::storage_zeroed(ctx, "nn y", batch as u64 * f4)?;
        let loss = kernel::storage_zeroed(ctx, "nn loss", batch as u64 * f4)?;
        let tape = kernel::storage_zeroed(ctx, "nn training tape", plan.tape_bytes)?;
        let partials = kernel::storage_zeroed(ctx, "nn partial gradients", plan.partial_bytes)?;
        let stats = kernel::storage_zeroed(ctx, "nn stats", 16)?;
        let descs = kernel::uniform_from(ctx, "nn grad descriptors", &grad_descs(spec))?;
        let up = uniform_rw(ctx, "nn update params", &UpdateParams::zeroed())?;
        let waves: Vec<wgpu::Buffer> =
            (0..plan.waves).map(|w| uniform_rw(ctx, "nn wave", &plan.wave(batch, w))).collect::<Result<_, _>>()?;
        let wm_view = wu.as_ref().unwrap_or(&w);
        let wt_view = wtu.as_ref().unwrap_or(&wt);
        let g_train =
            waves.iter().map(|tb| kernels.train.bind(ctx, &[wm_view, wt_view, tb, &up, &win, &actions, &rgd, &y, &loss, &tape])).collect();
        let g_partial = waves.iter().map(|tb| kernels.grad_partial.bind(ctx, &[tb, &descs, &tape, &partials])).collect();
        let g_sum = kernels.grad_sum.bind(ctx, &[&waves[0], &partials, &grad]);
        let g_norm = kernels.grad_norm.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        let g_step = kernels.step.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        Ok(GpuUpdater {
            kernels,
            cfg,
            batch,
            plan,
            updates: 0,
            w,
            wt,
            wu,
            wtu,
            grad,
            adam_m,
            adam_v,
            win,
            actions,
            rgd,
            y,
            loss,
            stats,
            up,
            g_train,
            g_partial,
            g_sum,
            g_norm,
            g_step,
            _tape: tape,
            _partials: partials,
            _grad_descs: descs,
            _waves: waves,
        })
    }

    pub fn spec(&self) -> &NetSpec {
        &self.kernels.spec
    }

    /// Dispatches recorded by one [`GpuUpdater::update`].
    pub fn dispatches_per_update(&self) -> usize {
        2 * self.plan.waves + 3
    }

    /// Upload a batch of exactly `self.batch` transitions.
    pub fn upload_batch(&self, ctx: &GpuContext, b: &Batch) -> Result<(), GpuError> {
        let wl = self.spec().window_len();
        if b.len() != self.batch || b.s.len() != self.batch * wl || b.s2.len() != self.batch * wl {
            return Err(GpuError::Invalid(format!("batch of {} transitions, the updater was built for {}", b.len(), self.batch)));
        }
        if let Some(a) = b.a.iter().find(|a| **a as usize >= self.spec().actions) {
            return Err(GpuError::Invalid(format!("action {a} out of range")));
        }
        let rgd: Vec<[f32; 4]> = (0..b.len()).map(|i| [b.r[i], b.gamma[i], b.done[i], 0.0]).collect();
        ctx.queue.write_buffer(&self.win, 0, bytemuck::cast_slice(&b.s));
        ctx.queue.write_buffer(&self.win, (self.batch * wl * 4) as u64, bytemuck::cast_slice(&b.s2));
        ctx.queue.write_buffer(&self.actions, 0, bytemuck::cast_slice(&b.a));
        ctx.queue.write_buffer(&self.rgd, 0, bytemuck::cast_slice(&rgd));
        Ok(())
    }

    /// The uniform block of the next update.
    pub fn update_params(&self) -> UpdateParams {
        let o = self.cfg.optim;
        let (step_size, bc2_sqrt) = optim::adam_coeffs(&o, self.updates + 1);
        UpdateParams {
            iteration: self.updates,
            seed: self.cfg.dropout_seed,
            loss_kind: self.cfg.loss.code(),
            batch: self.batch as u32,
            lr: o.lr,
            beta1: o.beta1,
            beta2: o.beta2,
            eps: o.eps,
            step_size,
            bc2_sqrt,
            clip: o.clip,
            optim: (o.kind == OptimKind::Adam) as u32,
        }
    }

    /// Record the stages of one update, those of `stages` (0 = train, 1 = grad_partial, 2 =
    /// grad_sum, 3 = grad_norm and step); train and grad_partial alternate wave by wave.
    fn encode(&self, pass: &mut wgpu::ComputePass<'_>, stages: &[usize]) {
        let k = &self.kernels;
        let p = self.spec().num_params() as u32;
        let param_blocks = p.div_ceil(k.grad_partial.workgroup_size).min(65535);
        for w in 0..self.plan.waves {
            let tiles = self.plan.wave(self.batch, w).rows;
            if stages.contains(&0) {
                k.train.dispatch_workgroups(pass, &self.g_train[w], tiles);
            }
            if stages.contains(&1) {
                pass.set_pipeline(&k.grad_partial.pipeline);
                pass.set_bind_group(0, &self.g_partial[w], &[]);
                pass.dispatch_workgroups(param_blocks, tiles, 1);
            }
        }
        if stages.contains(&2) {
            k.grad_sum.dispatch(pass, &self.g_sum, p);
        }
        if stages.contains(&3) {
            k.grad_norm.dispatch(pass, &self.g_norm, WORKGROUP_SIZE);
            k.step.dispatch(pass, &self.g_step, p);
        }
    }

    /// One update on the uploaded batch: recorded in one pass and submitted; nothing waits.
    pub fn update(&mut self, ctx: &GpuContext) {
        ctx.queue.write_buffer(&self.up, 0, bytemuck::bytes_of(&self.update_params()));
        let p = self.spec().num_params() as u64;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn update") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nn update"), timestamp_writes: None });
            self.encode(&mut pass, &[0, 1, 2, 3]);
        }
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

    /// Seconds per update spent in each stage (train = TD target, forward, loss and backward;
    /// grad_partial = each tile's gradient; grad_sum; norm_step = gradient norm, clipping and the
    /// optimiser step), each stage submitted alone `reps` times on the uploaded batch and waited
    /// for. For the benchmark; it changes the gradient and optimiser state buffers.
    pub fn time_stages(&self, ctx: &GpuContext, reps: usize) -> Result<Vec<(&'static str, f64)>, GpuError> {
        ctx.queue.write_buffer(&self.up, 0, bytemuck::bytes_of(&self.update_params()));
        let mut out = Vec::new();
        for (stage, name) in ["train", "grad_partial", "grad_sum", "norm_step"].into_iter().enumerate() {
            kernel::wait_idle(ctx)?;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(name) });
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(name), timestamp_writes: None });
                    self.encode(&mut pass, &[stage]);
                }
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

    /// Eval-mode Q `[B, A]` of the main net for windows [B, n, D]. A convenience for tests and
    /// evaluation: it allocates its own buffers and waits for the result.
    pub fn forward(&self, ctx: &GpuContext, windows: &[f32]) -> Result<Vec<f32>, GpuError> {
        let spec = self.spec();
        let b = windows.len() / spec.window_len();
        let x = kernel::storage_from(ctx, "nn forward windows", windows)?;
        let q = kernel::storage_zeroed(ctx, "nn forward q", (b * spec.actions) as u64 * 4)?;
        let cb = uniform_rw(ctx, "nn forward samples", &TileParams::samples(b))?;
        let g = self.kernels.forward.bind(ctx, &[self.main_view(), &cb, &x, &q]);
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn forward") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nn forward"), timestamp_writes: None });
            self.kernels.forward.dispatch(&mut pass, &g, b as u32);
        }
        ctx.queue.submit([enc.finish()]);
        kernel::read_back(ctx, &q, b * spec.actions)
    }

    /// The main net's weights as the kernels read them (the uniform copy or the storage buffer).
    pub fn main_view(&self) -> &wgpu::Buffer {
        self.wu.as_ref().unwrap_or(&self.w)
    }

    // ---- buffers for a trainer that builds batches on the device (agent::gpu_backend) ----

    /// The batch inputs: windows (s [B, n, D] then s2 [B, n, D]) f32, actions [B] u32, rgd [B]
    /// ([r, gamma, done, 0]).
    pub fn batch_buffers(&self) -> [&wgpu::Buffer; 3] {
        [&self.win, &self.actions, &self.rgd]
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
            for (access, tile) in [(WeightAccess::Uniform, 64), (WeightAccess::Storage, 16)] {
                let s = KernelSources::new(&spec, access, tile);
                assert!(s.train.contains(&format!("const WG: u32 = {tile}u;")));
                for (name, src) in [
                    ("forward", &s.forward),
                    ("train", &s.train),
                    ("grad_partial", &s.grad_partial),
                    ("grad_sum", &s.grad_sum),
                    ("optim", &s.optim),
                ] {
                    let label = format!("{:?} L{} H{} {access:?}: {name}", spec.model, spec.layers, spec.hidden);
                    shader::tests::validate(&label, src);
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
            assert_eq!(rl.len, rl.dense_pre.last().unwrap() + spec.actions);
        }
    }

    /// The plan keeps every row's tape and gradient within the budgets, gives every tile a row,
    /// and shrinks the tile for a tape too large for the binding.
    #[test]
    fn update_plans_fit_the_budgets_and_cover_the_batch() {
        let limits = wgpu::Limits { max_storage_buffer_binding_size: 128 << 20, ..wgpu::Limits::default() };
        let h64 = NetSpec::gru(11, 8, 3, 64);
        for (spec, batch) in [(NetSpec::paper(), 300), (NetSpec::paper(), 4096), (h64.clone(), 4096), (h64.clone(), 65536)] {
            let plan = UpdatePlan::new(&spec, batch, &limits, None).unwrap();
            let tiles = batch.div_ceil(plan.tile);
            assert!(plan.rows * plan.waves >= tiles && plan.rows * (plan.waves - 1) < tiles, "{plan:?}");
            let covered: u32 = (0..plan.waves).map(|w| plan.wave(batch, w).rows).sum();
            assert_eq!(covered as usize, tiles);
            assert!(plan.tape_bytes <= TAPE_BUDGET && plan.partial_bytes <= PARTIAL_BUDGET, "{plan:?}");
            assert_eq!(plan.tape_bytes, (plan.rows * plan.tile * RecordLayout::new(&spec).len * 4) as u64);
        }
        // H = 64, B = 4096: the tapes of 64 samples are 2.3 MB, so 64 tiles take two waves
        let plan = UpdatePlan::new(&h64, 4096, &limits, None).unwrap();
        assert_eq!((plan.tile, plan.rows, plan.waves), (64, 32, 2));
        assert!(plan.buffer_bytes(&h64, 4096) <= 256 << 20, "{}", plan.buffer_bytes(&h64, 4096));
        // forced to 3 rows
        let plan = UpdatePlan::new(&NetSpec::paper(), 300, &limits, Some(3)).unwrap();
        assert_eq!((plan.rows, plan.waves), (3, 2));
        assert_eq!(plan.wave(300, 1), TileParams { count: 300, rows: 2, first: 3, accumulate: 1 });
        // a small binding: the tile shrinks until one tile's tape fits
        let tiny = wgpu::Limits { max_storage_buffer_binding_size: 1 << 20, ..wgpu::Limits::default() };
        let plan = UpdatePlan::new(&h64, 4096, &tiny, None).unwrap();
        assert!(plan.tile < 64 && plan.tape_bytes <= 1 << 20, "{plan:?}");
    }
}
