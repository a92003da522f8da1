//! The network kernels (DESIGN sections 4-6): eval forward, double-DQN TD target, train forward
//! with loss and backward (BPTT), gradient reduction, gradient norm and clipping, optimiser step, and
//! the host side that owns their pipelines ([`NetKernels`], the registry, built once per network
//! spec) and the buffers of one learner ([`GpuUpdater`]).
//!
//! Kernel shape (shared/notes/wgpu30.md): one invocation per sample, time-major (all GRU layers
//! inside one loop over the window), the state in small private arrays, weights in a uniform
//! buffer when they fit its 64 KiB binding (about 4x faster than storage on lavapipe), else in a
//! read-only storage buffer. The spec's sizes are compiled into each shader as constants
//! ([`consts`]), so each spec gets its own pipelines; [`KernelSources`] composes them.
//!
//! One update = 3 + 2 * chunks dispatches in one compute pass and one submit:
//! `td_target` (B invocations), then per chunk of samples `train` (forward main(s) in train mode,
//! loss, dL/dQ, backward into a per-sample record) and `reduce` (one invocation per parameter,
//! fixed-order sum over the chunk, added to the previous chunks' sum), then `grad_norm` (one
//! workgroup) and `step` (one invocation per parameter), then a buffer copy of the new weights
//! into the uniform copy. No float atomics: same inputs and adapter give the same bits.
//! The batch is split into chunks only when the per-sample records of the whole batch would
//! not fit one storage binding (64 MiB at most).

use super::kernel::{self, Binding, Kernel};
use super::shader::{self, compose, Const, Module, WORKGROUP_SIZE};
use super::{GpuContext, GpuError};
use crate::nn::{optim, spec::Model, Batch, NetSpec, OptimKind, UpdateConfig, UpdateStats};
use bytemuck::{Pod, Zeroable};

/// Largest per-chunk record buffer (bytes) before the batch is split into chunks.
pub const MAX_RECORD_BYTES: u64 = 64 << 20;

/// Where the kernels read the weights from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightAccess {
    /// `var<uniform>` (the net fits max_uniform_buffer_binding_size).
    Uniform,
    /// `var<storage, read>` (larger nets).
    Storage,
}

/// Per-sample record of a training forward (offsets in floats). GRU: for layer l and step t a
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

/// How `reduce.wgsl` sums one tensor's gradient from the records (see the shader).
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

/// `struct Chunk` of the shaders: which samples one dispatch covers.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct ChunkParams {
    pub count: u32,
    pub offset: u32,
    /// 0 for the first chunk of an update (reduce writes), 1 after (reduce adds).
    pub accumulate: u32,
    /// Samples per chunk as allocated: record field k of sample b is at k * stride + b.
    pub stride: u32,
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
/// both `grad_norm` and `step`).
pub struct KernelSources {
    pub forward: String,
    pub td_target: String,
    pub train: String,
    pub reduce: String,
    pub optim: String,
}

impl KernelSources {
    pub fn new(spec: &NetSpec, access: WeightAccess) -> Self {
        let consts = consts(spec);
        let (wm, wt) = match access {
            WeightAccess::Uniform => (shader::NN_WM_UNIFORM, shader::NN_WT_UNIFORM),
            WeightAccess::Storage => (shader::NN_WM_STORAGE, shader::NN_WT_STORAGE),
        };
        let (eval, train) = match spec.model {
            Model::Gru => (shader::GRU, shader::GRU_TRAIN),
            Model::Mlp => (shader::MLP, shader::MLP_TRAIN),
        };
        let nn = |label: &str, modules: &[Module]| {
            let all: Vec<Module> = [shader::HASH, shader::NN_COMMON].iter().chain(modules).copied().collect();
            compose(label, &all, &consts)
        };
        KernelSources {
            forward: nn("nn forward", &[wm, eval.instance("WM"), shader::NN_FORWARD]),
            td_target: nn("nn td_target", &[wm, wt, eval.instance("WM"), eval.instance("WT"), shader::TD_TARGET]),
            train: nn("nn train", &[wm, shader::DENSE, train, shader::TRAIN]),
            reduce: nn("nn reduce", &[shader::REDUCE]),
            optim: nn("nn optim", &[shader::OPTIM]),
        }
    }
}

/// The kernel registry of one network spec: every pipeline and bind-group layout, built once.
pub struct NetKernels {
    pub spec: NetSpec,
    pub access: WeightAccess,
    pub forward: Kernel,
    pub td_target: Kernel,
    pub train: Kernel,
    pub reduce: Kernel,
    pub grad_norm: Kernel,
    pub step: Kernel,
}

impl NetKernels {
    pub fn new(ctx: &GpuContext, spec: &NetSpec) -> Result<Self, GpuError> {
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
        let src = KernelSources::new(spec, access);
        use Binding::{ReadOnly as R, ReadWrite as RW, Uniform as U};
        let forward = Kernel::new(ctx, "nn forward", &src.forward, "forward", &[w, U, R, RW])?;
        let td_target = Kernel::new(ctx, "nn td_target", &src.td_target, "td_target", &[w, w, U, R, R, RW])?;
        let train = Kernel::new(ctx, "nn train", &src.train, "train", &[w, U, U, R, R, R, RW, RW])?;
        let reduce = Kernel::new(ctx, "nn reduce", &src.reduce, "reduce", &[U, R, R, RW])?;
        let optim_layout = [U, RW, R, R, RW, RW, RW];
        let grad_norm = Kernel::new(ctx, "nn grad_norm", &src.optim, "grad_norm", &optim_layout)?;
        let step = Kernel::new(ctx, "nn step", &src.optim, "step", &optim_layout)?;
        Ok(NetKernels { spec: spec.clone(), access, forward, td_target, train, reduce, grad_norm, step })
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
/// buffers for a fixed batch size, and cached bind groups.
pub struct GpuUpdater {
    pub kernels: NetKernels,
    pub cfg: UpdateConfig,
    pub batch: usize,
    /// Samples per chunk of the train/reduce dispatches.
    pub chunk: usize,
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
    s: wgpu::Buffer,
    s2: wgpu::Buffer,
    actions: wgpu::Buffer,
    rgd: wgpu::Buffer,
    y: wgpu::Buffer,
    loss: wgpu::Buffer,
    stats: wgpu::Buffer,
    up: wgpu::Buffer,
    chunks: Vec<ChunkParams>,
    g_td: wgpu::BindGroup,
    g_train: Vec<wgpu::BindGroup>,
    g_reduce: Vec<wgpu::BindGroup>,
    g_norm: wgpu::BindGroup,
    g_step: wgpu::BindGroup,
    // buffers only the bind groups above read, kept with them
    /// The per-sample records of one chunk [REC, chunk] (field-major).
    _records: wgpu::Buffer,
    /// One [`GradDesc`] per tensor.
    _grad_descs: wgpu::Buffer,
    /// The [`ChunkParams`] of the whole batch (td_target).
    _batch_chunk: wgpu::Buffer,
    /// The [`ChunkParams`] of each chunk (train, reduce).
    _chunk_params: Vec<wgpu::Buffer>,
}

impl GpuUpdater {
    /// A learner for batches of `batch` samples, main = target = `main` (length P).
    pub fn new(ctx: &GpuContext, spec: &NetSpec, cfg: UpdateConfig, batch: usize, main: &[f32]) -> Result<Self, GpuError> {
        Self::with_max_chunk(ctx, spec, cfg, batch, main, usize::MAX)
    }

    /// As [`GpuUpdater::new`] with at most `max_chunk` samples per train/reduce dispatch
    /// (rounded down to a multiple of 64; tests use it to exercise chunking).
    pub fn with_max_chunk(
        ctx: &GpuContext,
        spec: &NetSpec,
        cfg: UpdateConfig,
        batch: usize,
        main: &[f32],
        max_chunk: usize,
    ) -> Result<Self, GpuError> {
        spec.validate().map_err(|e| GpuError::Invalid(e.to_string()))?;
        let p = spec.num_params();
        // sizes first: compiling the kernels of a net that cannot run would only waste time
        kernel::check_size(ctx, "nn weights", p as u64 * 4, true)?;
        kernel::check_size(ctx, "nn windows", (batch * spec.window_len()) as u64 * 4, true)?;
        if main.len() != p {
            return Err(GpuError::Invalid(format!("{} parameters given, the spec has {p}", main.len())));
        }
        if batch == 0 {
            return Err(GpuError::Invalid("batch size 0".into()));
        }
        let rl = RecordLayout::new(spec);
        let rec_bytes = rl.len as u64 * 4;
        let budget = MAX_RECORD_BYTES.min(ctx.limits.max_storage_buffer_binding_size);
        let fit = (budget / rec_bytes) as usize / 64 * 64;
        if fit == 0 {
            return Err(GpuError::BufferTooLarge {
                what: "records of 64 samples".into(),
                bytes: 64 * rec_bytes,
                limit: budget,
                limit_name: "max_storage_buffer_binding_size",
            });
        }
        let chunk = batch.min(fit).min((max_chunk / 64 * 64).max(64));
        let kernels = NetKernels::new(ctx, spec)?;
        let wl = spec.window_len();
        let f4 = 4u64;
        let w = kernel::storage_from(ctx, "nn w", main)?;
        let wt = kernel::storage_from(ctx, "nn w target", main)?;
        let wu = weight_view(ctx, kernels.access, "nn w uniform", main)?;
        let wtu = weight_view(ctx, kernels.access, "nn w target uniform", main)?;
        let adam_m = kernel::storage_zeroed(ctx, "nn adam m", p as u64 * f4)?;
        let adam_v = kernel::storage_zeroed(ctx, "nn adam v", p as u64 * f4)?;
        let grad = kernel::storage_zeroed(ctx, "nn grad", p as u64 * f4)?;
        let s = kernel::storage_zeroed(ctx, "nn s", (batch * wl) as u64 * f4)?;
        let s2 = kernel::storage_zeroed(ctx, "nn s2", (batch * wl) as u64 * f4)?;
        let actions = kernel::storage_zeroed(ctx, "nn actions", batch as u64 * f4)?;
        let rgd = kernel::storage_zeroed(ctx, "nn r gamma done", batch as u64 * 16)?;
        let y = kernel::storage_zeroed(ctx, "nn y", batch as u64 * f4)?;
        let loss = kernel::storage_zeroed(ctx, "nn loss", batch as u64 * f4)?;
        let rec = kernel::storage_zeroed(ctx, "nn records", chunk as u64 * rec_bytes)?;
        let stats = kernel::storage_zeroed(ctx, "nn stats", 16)?;
        let descs = kernel::storage_from(ctx, "nn grad descriptors", &grad_descs(spec))?;
        let up = uniform_rw(ctx, "nn update params", &UpdateParams::zeroed())?;
        let all = ChunkParams { count: batch as u32, offset: 0, accumulate: 0, stride: batch as u32 };
        let batch_chunk = uniform_rw(ctx, "nn batch chunk", &all)?;
        let chunks: Vec<ChunkParams> = (0..batch.div_ceil(chunk))
            .map(|c| ChunkParams {
                count: (chunk.min(batch - c * chunk)) as u32,
                offset: (c * chunk) as u32,
                accumulate: (c > 0) as u32,
                stride: chunk as u32,
            })
            .collect();
        let chunk_params: Vec<wgpu::Buffer> = chunks.iter().map(|c| uniform_rw(ctx, "nn chunk", c)).collect::<Result<_, _>>()?;
        let wm_view = wu.as_ref().unwrap_or(&w);
        let wt_view = wtu.as_ref().unwrap_or(&wt);
        let g_td = kernels.td_target.bind(ctx, &[wm_view, wt_view, &batch_chunk, &s2, &rgd, &y]);
        let g_train = chunk_params.iter().map(|cb| kernels.train.bind(ctx, &[wm_view, cb, &up, &s, &actions, &y, &rec, &loss])).collect();
        let g_reduce = chunk_params.iter().map(|cb| kernels.reduce.bind(ctx, &[cb, &descs, &rec, &grad])).collect();
        let g_norm = kernels.grad_norm.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        let g_step = kernels.step.bind(ctx, &[&up, &stats, &grad, &loss, &w, &adam_m, &adam_v]);
        Ok(GpuUpdater {
            kernels,
            cfg,
            batch,
            chunk,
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
            stats,
            up,
            chunks,
            g_td,
            g_train,
            g_reduce,
            g_norm,
            g_step,
            _records: rec,
            _grad_descs: descs,
            _batch_chunk: batch_chunk,
            _chunk_params: chunk_params,
        })
    }

    pub fn spec(&self) -> &NetSpec {
        &self.kernels.spec
    }

    /// Dispatches recorded by one [`GpuUpdater::update`].
    pub fn dispatches_per_update(&self) -> usize {
        3 + 2 * self.chunks.len()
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
        ctx.queue.write_buffer(&self.s, 0, bytemuck::cast_slice(&b.s));
        ctx.queue.write_buffer(&self.s2, 0, bytemuck::cast_slice(&b.s2));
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

    /// One update on the uploaded batch: recorded in one pass and submitted; nothing waits.
    pub fn update(&mut self, ctx: &GpuContext) {
        ctx.queue.write_buffer(&self.up, 0, bytemuck::bytes_of(&self.update_params()));
        let k = &self.kernels;
        let p = self.spec().num_params() as u32;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn update") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nn update"), timestamp_writes: None });
            k.td_target.dispatch(&mut pass, &self.g_td, self.batch as u32);
            for (c, ch) in self.chunks.iter().enumerate() {
                k.train.dispatch(&mut pass, &self.g_train[c], ch.count);
                k.reduce.dispatch(&mut pass, &self.g_reduce[c], p);
            }
            k.grad_norm.dispatch(&mut pass, &self.g_norm, WORKGROUP_SIZE);
            k.step.dispatch(&mut pass, &self.g_step, p);
        }
        if let Some(wu) = &self.wu {
            enc.copy_buffer_to_buffer(&self.w, 0, wu, 0, p as u64 * 4);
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

    /// Seconds per update spent in each stage (td_target, train, reduce, norm + step), each
    /// stage submitted alone `reps` times on the uploaded batch and waited for. For the
    /// benchmark; it changes the gradient and optimiser state buffers.
    pub fn time_stages(&self, ctx: &GpuContext, reps: usize) -> Result<Vec<(&'static str, f64)>, GpuError> {
        let k = &self.kernels;
        let p = self.spec().num_params() as u32;
        let mut out = Vec::new();
        for (stage, name) in ["td_target", "train", "reduce", "norm_step"].into_iter().enumerate() {
            kernel::wait_idle(ctx)?;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(name) });
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(name), timestamp_writes: None });
                    match stage {
                        0 => k.td_target.dispatch(&mut pass, &self.g_td, self.batch as u32),
                        1 => {
                            for (c, ch) in self.chunks.iter().enumerate() {
                                k.train.dispatch(&mut pass, &self.g_train[c], ch.count);
                            }
                        }
                        2 => {
                            for g in &self.g_reduce {
                                k.reduce.dispatch(&mut pass, g, p);
                            }
                        }
                        _ => {
                            k.grad_norm.dispatch(&mut pass, &self.g_norm, WORKGROUP_SIZE);
                            k.step.dispatch(&mut pass, &self.g_step, p);
                        }
                    }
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
        let cb = uniform_rw(ctx, "nn forward chunk", &ChunkParams { count: b as u32, offset: 0, accumulate: 0, stride: b as u32 })?;
        let wm_view = self.wu.as_ref().unwrap_or(&self.w);
        let g = self.kernels.forward.bind(ctx, &[wm_view, &cb, &x, &q]);
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("nn forward") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nn forward"), timestamp_writes: None });
            self.kernels.forward.dispatch(&mut pass, &g, b as u32);
        }
        ctx.queue.submit([enc.finish()]);
        kernel::read_back(ctx, &q, b * spec.actions)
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
    /// accesses.
    #[test]
    fn every_kernel_source_validates() {
        for spec in [NetSpec::paper(), NetSpec::paper().with_dropout(0.1), NetSpec::gru(5, 2, 1, 3), NetSpec::mlp(11, 8).with_dropout(0.2)]
        {
            for access in [WeightAccess::Uniform, WeightAccess::Storage] {
                let s = KernelSources::new(&spec, access);
                for (name, src) in
                    [("forward", &s.forward), ("td_target", &s.td_target), ("train", &s.train), ("reduce", &s.reduce), ("optim", &s.optim)]
                {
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
}
