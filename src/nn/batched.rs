//! The CPU backend's batch-major network passes: the equations of [`super::reference`] (same
//! dropout masks, same loss) computed for a chunk of samples at once, so that the work of every
//! layer is a few matrix products (the `gemm` crate) and element-wise loops over contiguous
//! rows, instead of one matrix-vector product per sample.
//!
//! Layout of a chunk of `c` samples over a window of n steps: every activation is a matrix
//! `[features, n * c]`, column `t * c + k` = sample k of the chunk at step t (samples are the
//! fast axis, so the gate loops run over `c` contiguous floats). The GRU runs layer by layer
//! (equivalent to the reference's step-by-step order: layer l at step t needs layer l - 1 at
//! step t and itself at t - 1), so per layer:
//!
//! - forward: `GI = W_ih X` for all n steps in one product `[3H, in] x [in, n c]`, then per step
//!   `GH = W_hh h_{t-1}` (`[3H, H] x [H, c]`) and the gates element-wise;
//! - backward (through time, top layer first): per step the gate deltas element-wise and
//!   `dh_{t-1} += W_hh^T dGH` (`[H, 3H] x [3H, c]`); then for all steps at once `dW_ih += dGI X^T`
//!   and `dW_hh += dGH H_prev^T` (products over the n c columns) and the input delta
//!   `dX = W_ih^T dGI`.
//!
//! The dense head is one product per layer over the chunk.
//!
//! Fixed reduction order: the chunk size depends only on the net and the batch size
//! ([`chunk_size`]), the chunks are dealt to at most [`GROUPS`] groups by index, a group runs its
//! chunks in order and accumulates them into its own gradient, and the group gradients are added
//! in group order. Every matrix product is one single-threaded `gemm` call whose shape depends
//! only on those sizes, so a result is bit-identical for any number of threads
//! (tests/nn_fast_vs_reference.rs checks 1 against 2 and 3 threads).
//!
//! Against the reference: the products sum in another order (and with fused multiply-adds
//! where the CPU has them) and e^x is [`exp_approx`]; tests/nn_fast_vs_reference.rs holds this
//! path to the bounds the lane-wise path it replaced was held to (Q and loss 1e-5, gradients
//! 1e-4 relative).

use super::shared::{exp_approx, Dropout, Loss, LossGrad};
use super::spec::{Model, NetSpec};
use rayon::prelude::*;

/// Most gradient accumulators of one train pass (the fixed reduction tree: chunks -> groups ->
/// total). Enough for 16 threads; more only costs memory and adds.
pub const GROUPS: usize = 16;

/// Samples per chunk for `spec` at batch size `b`: 128 for nets with up to 16 hidden units and
/// for the mlp (the per-step products are tiny, the element-wise loops want long rows), 64 for
/// wider nets (so that one chunk's tape stays near the L2 cache), never more than needed to
/// split `b` into two chunks (two threads) when `b` allows chunks of at least 16.
pub fn chunk_size(spec: &NetSpec, b: usize) -> usize {
    let widest = if spec.model == Model::Gru { spec.hidden } else { 0 };
    let base = if widest <= 16 { 128 } else { 64 };
    let half = b.div_ceil(2).next_multiple_of(16);
    base.min(half.max(16))
}

/// dst (m x n, row stride `rsd`, unit column stride) = `acc` ? dst + A B : A B, A (m x k) with
/// element (i, p) at `a[i * a_rs + p * a_cs]`, B (k x n) with element (p, j) at
/// `b[p * b_rs + j * b_cs]`. One single-threaded gemm call (the bounds are checked here).
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    rsd: usize,
    acc: bool,
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!((m - 1) * rsd + n <= dst.len(), "matmul: destination too small");
    if k == 0 {
        if !acc {
            for i in 0..m {
                dst[i * rsd..i * rsd + n].fill(0.0);
            }
        }
        return;
    }
    assert!((m - 1) * a_rs + (k - 1) * a_cs < a.len(), "matmul: left operand too small");
    assert!((k - 1) * b_rs + (n - 1) * b_cs < b.len(), "matmul: right operand too small");
    // SAFETY: every element the call reads or writes lies in the slices (checked just above),
    // and dst does not alias a or b (a &mut and two & borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            rsd as isize,
            acc,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// The column block `col..col + cn` of rows `rows` (strictly increasing) of the matrix `m` with
/// row stride `s`, as disjoint mutable slices.
#[inline(always)]
fn rows_mut<const R: usize>(m: &mut [f32], rows: [usize; R], s: usize, col: usize, cn: usize) -> [&mut [f32]; R] {
    let mut rest = m;
    let mut taken = 0;
    rows.map(|r| {
        debug_assert!(r * s >= taken);
        let tail = std::mem::take(&mut rest);
        let (_, from_row) = tail.split_at_mut(r * s - taken);
        let (row, after) = from_row.split_at_mut(s);
        rest = after;
        taken = (r + 1) * s;
        &mut row[col..col + cn]
    })
}

/// (row, column) strides of a row-major weight matrix with `cols` columns as the operand W.
fn w_op(cols: usize) -> (usize, usize) {
    (cols, 1)
}
/// The same matrix as the operand W^T.
fn wt_op(cols: usize) -> (usize, usize) {
    (1, cols)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

/// tanh as the f32 reference computes it: (1 - e) / (1 + e) with e = e^(-2|x|), sign restored.
#[inline(always)]
fn tanh(x: f32) -> f32 {
    let e = exp_approx(-2.0 * x.abs());
    let t = (1.0 - e) / (1.0 + e);
    if x < 0.0 {
        -t
    } else {
        t
    }
}

/// Buffers of one chunk, allocated once per group for chunks of up to `cap` samples. Matrices
/// of a chunk of c samples use `n * c` (or `c`) columns at the front of each buffer.
struct Work {
    /// What the buffers were sized for: (net, cap, train, dropout).
    key: (NetSpec, usize, bool, bool),
    cap: usize,
    /// Whether the last forward applied dropout (and so filled the masks).
    dropout: bool,
    /// Per GRU layer: its input after dropout `[in_l, n c]` (layer 0: the windows).
    x: Vec<Vec<f32>>,
    /// Per GRU layer: its outputs h_t `[H, n c]`.
    hout: Vec<Vec<f32>>,
    /// Per GRU layer: gates r, z, nn and hn = W_hn h + b_hn `[4H, n c]` (train only).
    gates: Vec<Vec<f32>>,
    /// Dropout multipliers of the input of GRU layer l >= 1 (index l - 1) `[H, n c]`.
    gru_mask: Vec<Vec<f32>>,
    /// W_ih X `[3H, n c]`, W_hh h_{t-1} `[3H, c]`.
    gi: Vec<f32>,
    gh: Vec<f32>,
    /// Dense layer inputs `[in_k, c]` (after ReLU and dropout for k >= 1), pre-activations
    /// `[out_k, c]`, dropout multipliers of the inputs of layers k >= 1, deltas `[out_k, c]`.
    dense_in: Vec<Vec<f32>>,
    dense_pre: Vec<Vec<f32>>,
    dense_mask: Vec<Vec<f32>>,
    dense_d: Vec<Vec<f32>>,
    /// Backward: gate deltas towards W_ih (r, z, n) and W_hh (r, z, hn) `[3H, n c]`, the delta
    /// arriving at each h_t from above `[H, n c]`, the recurrent delta `[H, c]`, the input delta
    /// `[H, n c]`.
    d_ih: Vec<f32>,
    d_hh: Vec<f32>,
    d_above: Vec<f32>,
    d_rec: Vec<f32>,
    d_x: Vec<f32>,
    /// `cap` zeros (h_{-1}).
    zeros: Vec<f32>,
}

impl Work {
    /// Buffers for chunks of up to `cap` samples; `train`: with the tape and the backward's
    /// buffers; `dropout`: with the dropout masks and the masked layer inputs.
    fn new(spec: &NetSpec, cap: usize, train: bool, dropout: bool) -> Self {
        let n = spec.window;
        let (layers, h) = if spec.model == Model::Gru { (spec.layers, spec.hidden) } else { (0, 0) };
        let s = n * cap;
        let v = |len: usize| vec![0.0f32; len];
        let tv = |len: usize| if train { vec![0.0f32; len] } else { Vec::new() };
        let dv = |len: usize| if dropout { vec![0.0f32; len] } else { Vec::new() };
        let shapes = spec.dense_shapes();
        Work {
            key: (spec.clone(), cap, train, dropout),
            cap,
            dropout: false,
            x: (0..layers).map(|l| if l == 0 { v(spec.obs * s) } else { dv(h * s) }).collect(),
            hout: (0..layers).map(|_| v(h * s)).collect(),
            gates: (0..layers).map(|_| tv(4 * h * s)).collect(),
            gru_mask: (1..layers.max(1)).map(|_| dv(h * s)).collect(),
            gi: v(3 * h * s),
            gh: v(3 * h * cap),
            dense_in: shapes.iter().map(|&(_, i)| v(i * cap)).collect(),
            dense_pre: shapes.iter().map(|&(o, _)| v(o * cap)).collect(),
            dense_mask: shapes.iter().skip(1).map(|&(_, i)| dv(i * cap)).collect(),
            dense_d: shapes.iter().map(|&(o, _)| tv(o * cap)).collect(),
            d_ih: tv(3 * h * s),
            d_hh: tv(3 * h * s),
            d_above: tv(h * s),
            d_rec: tv(h * cap),
            d_x: tv(h * s),
            zeros: v(cap),
        }
    }
}

thread_local! {
    /// Each thread's most recently used buffers (at most [`CACHED`]), so that a pass does not
    /// allocate and zero them again: every buffer is written before it is read.
    static CACHE: std::cell::RefCell<Vec<Work>> = const { std::cell::RefCell::new(Vec::new()) };
}
const CACHED: usize = 4;

/// Run `f` on this thread's buffers for (spec, cap, train, dropout), made on first use.
fn with_work<R>(spec: &NetSpec, cap: usize, train: bool, dropout: bool, f: impl FnOnce(&mut Work) -> R) -> R {
    let found = CACHE.with(|c| {
        let mut c = c.borrow_mut();
        let i = c.iter().position(|w| w.key.1 == cap && w.key.2 == train && w.key.3 == dropout && w.key.0 == *spec)?;
        Some(c.swap_remove(i))
    });
    let mut work = found.unwrap_or_else(|| Work::new(spec, cap, train, dropout));
    let r = f(&mut work);
    CACHE.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() >= CACHED {
            c.remove(0);
        }
        c.push(work);
    });
    r
}

/// Q-values `[B, A]` of windows `x` [B, n, D]: eval mode (`drop` = None) or train mode
/// (`drop` = Some; sample indices are positions in this batch).
pub fn forward(spec: &NetSpec, w: &[f32], x: &[f32], drop: Option<Dropout>) -> Vec<f32> {
    forward_nets(spec, &[w], x, drop).pop().unwrap()
}

/// Eval-mode Q `[B, A]` of two nets (e.g. main and target) on the same windows `x` [B, n, D].
pub fn forward2(spec: &NetSpec, a: &[f32], b: &[f32], x: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut q = forward_nets(spec, &[a, b], x, None);
    let qb = q.pop().unwrap();
    (q.pop().unwrap(), qb)
}

/// Q of each net in `nets` on the windows `x` (train mode with `drop`), chunks in parallel
/// (each chunk writes its own rows: nothing is reduced).
fn forward_nets(spec: &NetSpec, nets: &[&[f32]], x: &[f32], drop: Option<Dropout>) -> Vec<Vec<f32>> {
    let (wl, a) = (spec.window_len(), spec.actions);
    let b = x.len() / wl;
    let c = chunk_size(spec, b);
    let mut q: Vec<Vec<f32>> = nets.iter().map(|_| vec![0.0f32; b * a]).collect();
    // one task per chunk: its rows of every net's Q
    let mut rows: Vec<Vec<&mut [f32]>> = (0..b.div_ceil(c)).map(|_| Vec::with_capacity(nets.len())).collect();
    for qn in q.iter_mut() {
        for (r, qc) in rows.iter_mut().zip(qn.chunks_mut(c * a)) {
            r.push(qc);
        }
    }
    rows.par_iter_mut().enumerate().for_each(|(ci, outs)| {
        with_work(spec, c, false, drop.is_some(), |work| {
            let b0 = ci * c;
            let cn = c.min(b - b0);
            gather(spec, &x[b0 * wl..(b0 + cn) * wl], cn, work);
            for (w, out) in nets.iter().zip(outs.iter_mut()) {
                run_chunk(spec, w, cn, b0, drop, false, work);
                let pre = work.dense_pre.last().unwrap();
                for k in 0..cn {
                    for i in 0..a {
                        out[k * a + i] = pre[i * cn + k];
                    }
                }
            }
        })
    });
    q
}

/// Loss (mean over the batch) of Q(s, a) against the targets `y` and its gradient (length P),
/// as [`super::reference::loss_and_grad`]. `s` [B, n, D], `actions` `[B]`, `y` `[B]`; `drop` =
/// Some for dropout (sample indices are positions in this batch).
pub fn loss_and_grad(
    spec: &NetSpec,
    w: &[f32],
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    loss_fn: Loss,
    drop: Option<Dropout>,
) -> (f32, Vec<f32>) {
    let out = weighted_loss_and_grad(spec, w, s, actions, y, &[], loss_fn, drop);
    (out.loss, out.grad)
}

/// [`loss_and_grad`] with importance weights `weight` [B] (empty = 1 each), as
/// [`super::reference::weighted_loss_and_grad`]: the gradient of the weighted mean, the
/// unweighted mean loss and per-sample losses `[B]`.
#[allow(clippy::too_many_arguments)]
pub fn weighted_loss_and_grad(
    spec: &NetSpec,
    w: &[f32],
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    weight: &[f32],
    loss_fn: Loss,
    drop: Option<Dropout>,
) -> LossGrad<f32> {
    let b = actions.len();
    let p = spec.num_params();
    if b == 0 {
        return LossGrad { loss: f32::NAN, per_sample: Vec::new(), grad: vec![0.0; p] };
    }
    let wl = spec.window_len();
    let c = chunk_size(spec, b);
    let chunks = b.div_ceil(c);
    let groups = chunks.min(GROUPS);
    // each group's chunks are contiguous in the batch, so the groups' per-sample losses in
    // group order are the batch's
    let parts: Vec<(f32, Vec<f32>, Vec<f32>)> = (0..groups)
        .into_par_iter()
        .map(|g| {
            with_work(spec, c, true, drop.is_some(), |work| {
                let mut grad = vec![0.0f32; p];
                let mut loss = 0.0f32;
                let mut losses = Vec::new();
                for ci in g * chunks / groups..(g + 1) * chunks / groups {
                    let b0 = ci * c;
                    let cn = c.min(b - b0);
                    gather(spec, &s[b0 * wl..(b0 + cn) * wl], cn, work);
                    run_chunk(spec, w, cn, b0, drop, true, work);
                    let wc = if weight.is_empty() { &[][..] } else { &weight[b0..b0 + cn] };
                    let first = losses.len();
                    losses.resize(first + cn, 0.0);
                    let oc = &mut losses[first..];
                    loss += backward_chunk(spec, w, cn, &actions[b0..b0 + cn], &y[b0..b0 + cn], wc, b, loss_fn, oc, work, &mut grad);
                }
                (loss, grad, losses)
            })
        })
        .collect();
    let mut grad = vec![0.0f32; p];
    let mut loss = 0.0f32;
    let mut per_sample = Vec::with_capacity(b);
    for (l, g, ls) in parts {
        loss += l;
        per_sample.extend(ls);
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += *b;
        }
    }
    LossGrad { loss: loss / b as f32, per_sample, grad }
}

/// The chunk's windows `x` [cn, n, D] into the layer-0 input `[D, n cn]` (the mlp: the newest
/// observation into the first dense input `[D, cn]`). A transpose, done in blocks of
/// [`GATHER_BLOCK`] samples: each destination row segment is written contiguously from the
/// block's source rows, which stay in L1 (writing one sample at a time down the columns was 16%
/// of a training iteration of configs/generalise-gru.toml).
fn gather(spec: &NetSpec, x: &[f32], cn: usize, work: &mut Work) {
    let (n, d) = (spec.window, spec.obs);
    let (dst, cols, steps) = match spec.model {
        Model::Mlp => (&mut work.dense_in[0], cn, n - 1..n),
        Model::Gru => (&mut work.x[0], n * cn, 0..n),
    };
    for k0 in (0..cn).step_by(GATHER_BLOCK) {
        let kb = GATHER_BLOCK.min(cn - k0);
        for (tc, t) in steps.clone().enumerate() {
            // the block's observations at step t, [kb][D]
            let rows: [&[f32]; GATHER_BLOCK] = std::array::from_fn(|kk| {
                let k = k0 + kk.min(kb - 1);
                &x[(k * n + t) * d..][..d]
            });
            for j in 0..d {
                let out = &mut dst[j * cols + tc * cn + k0..][..kb];
                for (kk, v) in out.iter_mut().enumerate() {
                    *v = rows[kk][j];
                }
            }
        }
    }
}

/// Samples per block of [`gather`]'s transpose.
const GATHER_BLOCK: usize = 16;

/// Define `fn $name(args) -> ret` that runs `$body` (an `#[inline(always)]` function) compiled
/// for AVX-512, for AVX2 + FMA, or for the baseline target, whichever the CPU has: the
/// element-wise loops then run in the widest registers. No floating-point contraction happens in
/// any of them (Rust does not fuse a * b + c on its own), so the three give the same bits.
macro_rules! multiversion {
    ($(#[$m:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty => $body:ident) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx512($($arg: $ty),*) -> $ret {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($arg: $ty),*) -> $ret {
                    $body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
                    // SAFETY: the CPU has these features (checked just above).
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

multiversion! {
    /// Forward of one chunk of `cn` samples (the first at `b0` of the batch) whose inputs
    /// [`gather`] put in `work`: Q ends in the last `dense_pre` `[A, cn]`. `train` keeps what the
    /// backward needs; `drop` applies dropout (train mode).
    fn run_chunk(spec: &NetSpec, w: &[f32], cn: usize, b0: usize, drop: Option<Dropout>, train: bool, work: &mut Work) -> () => run_chunk_impl
}

#[inline(always)]
fn run_chunk_impl(spec: &NetSpec, w: &[f32], cn: usize, b0: usize, drop: Option<Dropout>, train: bool, work: &mut Work) {
    debug_assert!(cn <= work.cap);
    work.dropout = drop.is_some();
    let sites = spec.dropout_sites();
    let n = spec.window;
    let s = n * cn;
    if spec.model == Model::Gru {
        let h = spec.hidden;
        for l in 0..spec.layers {
            let o = spec.gru_offsets(l);
            let inp = o.input;
            // this layer's input: the windows, or the layer below's outputs (after dropout)
            let (below, here) = work.hout.split_at_mut(l);
            let hout = &mut here[0];
            let input: &[f32] = if l == 0 {
                &work.x[0]
            } else if let Some(dr) = drop {
                let (xs, m) = (&mut work.x[l], &mut work.gru_mask[l - 1]);
                let src = &below[l - 1];
                for j in 0..h {
                    for t in 0..n {
                        let site = spec.dropout_site_gru(l, t, j);
                        for k in 0..cn {
                            let e = j * s + t * cn + k;
                            m[e] = dr.scale(b0 + k, site, sites);
                            xs[e] = src[e] * m[e];
                        }
                    }
                }
                &work.x[l]
            } else {
                &below[l - 1]
            };
            let gi = &mut work.gi;
            matmul(3 * h, s, inp, gi, s, false, &w[o.w_ih..], w_op(inp), input, (s, 1));
            let (b_ih, b_hh) = (&w[o.b_ih..o.b_ih + 3 * h], &w[o.b_hh..o.b_hh + 3 * h]);
            for t in 0..n {
                let gh = &mut work.gh;
                if t == 0 {
                    gh[..3 * h * cn].fill(0.0);
                } else {
                    matmul(3 * h, cn, h, gh, cn, false, &w[o.w_hh..], w_op(h), &hout[(t - 1) * cn..], (s, 1));
                }
                let gates = if train { Some(&mut work.gates[l][..]) } else { None };
                gru_step(h, cn, s, t, gi, gh, b_ih, b_hh, hout, gates, &work.zeros);
            }
        }
        // the top layer's last output into the dense head
        let top = &work.hout[spec.layers - 1];
        let d0 = &mut work.dense_in[0];
        for j in 0..h {
            d0[j * cn..(j + 1) * cn].copy_from_slice(&top[j * s + (n - 1) * cn..][..cn]);
        }
    }
    let dense = spec.dense_offsets();
    for (kd, dl) in dense.iter().enumerate() {
        if kd > 0 {
            let pre = &work.dense_pre[kd - 1];
            let inp = &mut work.dense_in[kd];
            match drop {
                Some(dr) => {
                    let m = &mut work.dense_mask[kd - 1];
                    for j in 0..dl.input {
                        let site = spec.dropout_site_dense(kd - 1, j);
                        for k in 0..cn {
                            let e = j * cn + k;
                            m[e] = dr.scale(b0 + k, site, sites);
                            let v = pre[e];
                            inp[e] = (if v > 0.0 { v } else { 0.0 }) * m[e];
                        }
                    }
                }
                None => {
                    for (d, v) in inp[..dl.input * cn].iter_mut().zip(&pre[..dl.input * cn]) {
                        *d = if *v > 0.0 { *v } else { 0.0 };
                    }
                }
            }
        }
        let out = &mut work.dense_pre[kd];
        matmul(dl.out, cn, dl.input, out, cn, false, &w[dl.w..], w_op(dl.input), &work.dense_in[kd], (cn, 1));
        for i in 0..dl.out {
            let bias = w[dl.b + i];
            for v in &mut out[i * cn..(i + 1) * cn] {
                *v += bias;
            }
        }
    }
}

/// Width of the blocks the element-wise loops work in (one AVX-512 register, two AVX2 ones):
/// values are copied into fixed-size local arrays, which the compiler keeps in registers and
/// vectorises (it cannot prove that a dozen rows of one buffer do not overlap).
const BLOCK: usize = 16;
type Blk = [f32; BLOCK];

/// Elements `k0..k0 + m` of `src` (m <= BLOCK) as a block, zero-padded.
#[inline(always)]
fn load(src: &[f32], k0: usize, m: usize) -> Blk {
    let mut v = [0.0f32; BLOCK];
    if m == BLOCK {
        v.copy_from_slice(&src[k0..k0 + BLOCK]);
    } else {
        v[..m].copy_from_slice(&src[k0..k0 + m]);
    }
    v
}

/// The first `m` elements of `v` into `dst[k0..k0 + m]`.
#[inline(always)]
fn store(dst: &mut [f32], k0: usize, m: usize, v: &Blk) {
    if m == BLOCK {
        dst[k0..k0 + BLOCK].copy_from_slice(v);
    } else {
        dst[k0..k0 + m].copy_from_slice(&v[..m]);
    }
}

/// The gates and h_t of one GRU layer at step `t` for the chunk: `gi` = W_ih x `[3H, s]`
/// (column block t), `gh` = W_hh h_{t-1} `[3H, cn]`, biases `b_ih`, `b_hh` `[3H]`; h_{t-1} and
/// h_t are column blocks t - 1 and t of `hout` `[H, s]` (h_{-1} = `zeros`); `gates` `[4H, s]`
/// keeps r, z, nn and hn.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gru_step(
    h: usize,
    cn: usize,
    s: usize,
    t: usize,
    gi: &[f32],
    gh: &[f32],
    b_ih: &[f32],
    b_hh: &[f32],
    hout: &mut [f32],
    mut gates: Option<&mut [f32]>,
    zeros: &[f32],
) {
    let col = t * cn;
    for i in 0..h {
        let (gir, giz, gin) = (&gi[i * s + col..][..cn], &gi[(h + i) * s + col..][..cn], &gi[(2 * h + i) * s + col..][..cn]);
        let (ghr, ghz, ghn) = (&gh[i * cn..][..cn], &gh[(h + i) * cn..][..cn], &gh[(2 * h + i) * cn..][..cn]);
        let (bir, biz, bin) = (b_ih[i], b_ih[h + i], b_ih[2 * h + i]);
        let (bhr, bhz, bhn) = (b_hh[i], b_hh[h + i], b_hh[2 * h + i]);
        let row = &mut hout[i * s..(i + 1) * s];
        let (prev, cur) = row.split_at_mut(col);
        let hp: &[f32] = if t == 0 { &zeros[..cn] } else { &prev[col - cn..col] };
        let out = &mut cur[..cn];
        let mut tape = gates.as_deref_mut().map(|g| rows_mut(g, [i, h + i, 2 * h + i, 3 * h + i], s, col, cn));
        let mut k0 = 0;
        while k0 < cn {
            let m = BLOCK.min(cn - k0);
            let (xr, xz, xn) = (load(gir, k0, m), load(giz, k0, m), load(gin, k0, m));
            let (yr, yz, yn) = (load(ghr, k0, m), load(ghz, k0, m), load(ghn, k0, m));
            let hpv = load(hp, k0, m);
            let (mut r, mut z, mut nn, mut hn, mut hv) =
                ([0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK]);
            for k in 0..BLOCK {
                r[k] = sigmoid(bir + xr[k] + bhr + yr[k]);
                z[k] = sigmoid(biz + xz[k] + bhz + yz[k]);
                hn[k] = bhn + yn[k];
                nn[k] = tanh(bin + xn[k] + r[k] * hn[k]);
                hv[k] = (1.0 - z[k]) * nn[k] + z[k] * hpv[k];
            }
            store(out, k0, m, &hv);
            if let Some([gr, gz, gn, gh]) = tape.as_mut() {
                store(gr, k0, m, &r);
                store(gz, k0, m, &z);
                store(gn, k0, m, &nn);
                store(gh, k0, m, &hn);
            }
            k0 += m;
        }
    }
}

/// The sum of `v` in a fixed order that vectorises: BLOCK running sums over the elements
/// i = k (mod BLOCK), then those added in order.
#[inline(always)]
fn sum(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; BLOCK];
    let mut blocks = v.chunks_exact(BLOCK);
    for b in &mut blocks {
        for k in 0..BLOCK {
            acc[k] += b[k];
        }
    }
    for (k, x) in blocks.remainder().iter().enumerate() {
        acc[k] += *x;
    }
    let mut total = 0.0f32;
    for a in acc {
        total += a;
    }
    total
}

multiversion! {
    /// Loss terms (returned, summed in sample order) and the backward of the chunk
    /// [`run_chunk`] ran in train mode, added into `grad` [P]. `batch` is B (the mean's divisor).
    fn backward_chunk(
        spec: &NetSpec,
        w: &[f32],
        cn: usize,
        actions: &[u32],
        y: &[f32],
        weight: &[f32],
        batch: usize,
        loss_fn: Loss,
        losses: &mut [f32],
        work: &mut Work,
        grad: &mut [f32],
    ) -> f32 => backward_chunk_impl
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn backward_chunk_impl(
    spec: &NetSpec,
    w: &[f32],
    cn: usize,
    actions: &[u32],
    y: &[f32],
    weight: &[f32],
    batch: usize,
    loss_fn: Loss,
    losses: &mut [f32],
    work: &mut Work,
    grad: &mut [f32],
) -> f32 {
    let dense = spec.dense_offsets();
    let last = dense.len() - 1;
    let na = spec.actions;
    // ---- loss and dL/dQ ----
    let mut loss = 0.0f32;
    {
        let q = &work.dense_pre[last];
        let dq = &mut work.dense_d[last];
        dq[..na * cn].fill(0.0);
        for k in 0..cn {
            let a = actions[k] as usize;
            // max_b Q(s, b)
            let q_max = (1..na).fold(q[k], |m, b| if q[b * cn + k] > m { q[b * cn + k] } else { m });
            let (l, g) = loss_fn.term(q[a * cn + k], q_max, y[k], batch);
            loss += l;
            losses[k] = l;
            dq[a * cn + k] = weight.get(k).map_or(g, |&wk| g * wk);
        }
    }
    let n = spec.window;
    let s = n * cn;
    let gru = spec.model == Model::Gru;
    // ---- dense head ----
    for kd in (0..dense.len()).rev() {
        let dl = dense[kd];
        let (lower, upper) = work.dense_d.split_at_mut(kd);
        let dout = &upper[0][..dl.out * cn];
        // dW += dout x^T, db += row sums
        matmul(dl.out, dl.input, cn, &mut grad[dl.w..], dl.input, true, dout, (cn, 1), &work.dense_in[kd], (1, cn));
        for i in 0..dl.out {
            grad[dl.b + i] += sum(&dout[i * cn..(i + 1) * cn]);
        }
        // the delta of this layer's input: into the layer below, or into the top GRU layer's
        // last output
        if kd > 0 {
            let din = &mut lower[kd - 1];
            matmul(dl.input, cn, dl.out, din, cn, false, &w[dl.w..], wt_op(dl.input), dout, (cn, 1));
            let pre = &work.dense_pre[kd - 1][..dl.input * cn];
            let din = &mut din[..dl.input * cn];
            if work.dropout {
                let m = &work.dense_mask[kd - 1][..dl.input * cn];
                for ((d, p), m) in din.iter_mut().zip(pre).zip(m) {
                    *d = if *p > 0.0 { *d * *m } else { 0.0 };
                }
            } else {
                for (d, p) in din.iter_mut().zip(pre) {
                    *d = if *p > 0.0 { *d } else { 0.0 };
                }
            }
        } else if gru {
            let h = spec.hidden;
            let da = &mut work.d_above;
            da[..h * s].fill(0.0);
            // [H, cn] with row stride s, at column block n - 1
            matmul(h, cn, dl.out, &mut da[(n - 1) * cn..], s, false, &w[dl.w..], wt_op(dl.input), dout, (cn, 1));
        }
    }
    if !gru {
        return loss;
    }
    // ---- GRU, through time, top layer first ----
    let h = spec.hidden;
    for l in (0..spec.layers).rev() {
        let o = spec.gru_offsets(l);
        let inp = o.input;
        let (hout, gates) = (&work.hout[l], &work.gates[l]);
        let (d_ih, d_hh, d_above, d_rec) = (&mut work.d_ih, &mut work.d_hh, &work.d_above, &mut work.d_rec);
        d_rec[..h * cn].fill(0.0);
        for t in (0..n).rev() {
            let col = t * cn;
            for i in 0..h {
                let r = &gates[i * s + col..][..cn];
                let z = &gates[(h + i) * s + col..][..cn];
                let nn = &gates[(2 * h + i) * s + col..][..cn];
                let hn = &gates[(3 * h + i) * s + col..][..cn];
                let above = &d_above[i * s + col..][..cn];
                let hp: &[f32] = if t == 0 { &work.zeros[..cn] } else { &hout[i * s + col - cn..][..cn] };
                let rec = &mut d_rec[i * cn..(i + 1) * cn];
                // rows i (r), h + i (z), 2h + i (n) of both delta matrices at column block t
                let [ir, iz, in_] = rows_mut(d_ih, [i, h + i, 2 * h + i], s, col, cn);
                let [hr, hz, hn_] = rows_mut(d_hh, [i, h + i, 2 * h + i], s, col, cn);
                let mut k0 = 0;
                while k0 < cn {
                    let m = BLOCK.min(cn - k0);
                    let (rv, zv, nv, hnv) = (load(r, k0, m), load(z, k0, m), load(nn, k0, m), load(hn, k0, m));
                    let (recv, abv, hpv) = (load(rec, k0, m), load(above, k0, m), load(hp, k0, m));
                    let (mut dp, mut dar, mut daz, mut dan, mut dhn) =
                        ([0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK]);
                    for k in 0..BLOCK {
                        let d = recv[k] + abv[k];
                        let dnn = d * (1.0 - zv[k]);
                        let dz = d * (hpv[k] - nv[k]);
                        dp[k] = d * zv[k];
                        dan[k] = dnn * (1.0 - nv[k] * nv[k]);
                        let dr = dan[k] * hnv[k];
                        dar[k] = dr * rv[k] * (1.0 - rv[k]);
                        daz[k] = dz * zv[k] * (1.0 - zv[k]);
                        dhn[k] = dan[k] * rv[k];
                    }
                    store(rec, k0, m, &dp);
                    store(ir, k0, m, &dar);
                    store(iz, k0, m, &daz);
                    store(in_, k0, m, &dan);
                    store(hr, k0, m, &dar);
                    store(hz, k0, m, &daz);
                    store(hn_, k0, m, &dhn);
                    k0 += m;
                }
            }
            if t > 0 {
                // dh_{t-1} = dh_t z + W_hh^T dGH_t
                matmul(h, cn, 3 * h, d_rec, cn, true, &w[o.w_hh..], wt_op(h), &d_hh[col..], (s, 1));
            }
        }
        // weight and bias gradients over all steps at once
        let x: &[f32] = if l == 0 || work.dropout { &work.x[l] } else { &work.hout[l - 1] };
        matmul(3 * h, inp, s, &mut grad[o.w_ih..], inp, true, d_ih, (s, 1), x, (1, s));
        if n > 1 {
            // step 0 has h_prev = 0: columns cn.. of dGH against columns ..s - cn of the outputs
            matmul(3 * h, h, s - cn, &mut grad[o.w_hh..], h, true, &d_hh[cn..], (s, 1), hout, (1, s));
        }
        for row in 0..3 * h {
            grad[o.b_ih + row] += sum(&d_ih[row * s..(row + 1) * s]);
            grad[o.b_hh + row] += sum(&d_hh[row * s..(row + 1) * s]);
        }
        if l > 0 {
            // the delta of this layer's input = the delta arriving at the layer below's outputs
            // (through the dropout of that input)
            if work.dropout {
                let dx = &mut work.d_x;
                matmul(h, s, 3 * h, dx, s, false, &w[o.w_ih..], wt_op(inp), &work.d_ih, (s, 1));
                let m = &work.gru_mask[l - 1];
                for ((da, dx), m) in work.d_above[..h * s].iter_mut().zip(&dx[..h * s]).zip(&m[..h * s]) {
                    *da = *dx * *m;
                }
            } else {
                matmul(h, s, 3 * h, &mut work.d_above, s, false, &w[o.w_ih..], wt_op(inp), &work.d_ih, (s, 1));
            }
        }
    }
    loss
}
