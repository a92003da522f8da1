//! The CPU backend's fast path: the network of [`super::reference`] (same equations, same
//! dropout masks and loss) run on [`LANES`] samples at once, every value a `[f32; LANES]` with
//! one sample per lane, so that each step of the GRU and of the dense head is a handful of wide
//! vector operations, as the WGSL kernels run one sample per invocation. Batches are split into
//! fixed chunks of [`CHUNK`] samples run in parallel; in train mode every lane accumulates its
//! own gradient, the lanes are added in lane order at the end of a chunk and the chunks in
//! chunk order, so results do not depend on the number of threads.
//!
//! The forward sums run in the reference's order; only e^x differs (a polynomial,
//! `exp_lanes`, within a few ulp of libm), and gradients are summed in a different order (per
//! lane, then over lanes), so this path and the reference agree to f32 rounding
//! (tests/nn_fast_vs_reference.rs bounds it: Q and loss 1e-5, gradients 1e-4 relative).

#![allow(clippy::needless_range_loop)] // lane loops `for k in 0..LANES` are the point here

use super::shared::{loss_term, Dropout, LossKind, Net};
use super::spec::{Model, NetSpec};
use rayon::prelude::*;

/// Samples per parallel work item (a whole number of lane groups).
pub const CHUNK: usize = 64;

/// Largest per-lane gradient (bytes, all lanes) for which the lane-wise train pass is the faster
/// one (see [`lane_gradients_fit`]).
const LANE_GRAD_BYTES: usize = 512 << 10;

/// Whether the per-lane gradient accumulators of `spec` ([`LANES`] copies of the P parameters)
/// stay in cache. For larger nets the per-sample reference, which accumulates one gradient per
/// chunk, is faster; the CPU backend then runs that ([`super::cpu::loss_and_grad`]).
pub fn lane_gradients_fit(spec: &NetSpec) -> bool {
    spec.num_params() * LANES * 4 <= LANE_GRAD_BYTES
}

/// Eval-mode Q `[B, A]` of windows `x` [B, n, D].
pub fn forward(spec: &NetSpec, w: &[f32], x: &[f32]) -> Vec<f32> {
    forward_lanes(&Net::new(spec, w), None, x).0
}

/// Eval-mode Q `[B, A]` of two nets (e.g. main and target) on the same windows `x` [B, n, D],
/// loading each group's windows once.
pub fn forward2(spec: &NetSpec, a: &[f32], b: &[f32], x: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (qa, qb) = forward_lanes(&Net::new(spec, a), Some(&Net::new(spec, b)), x);
    (qa, qb.unwrap())
}

/// Loss (mean over the batch) of Q(s, a) against the targets `y`, and its gradient with respect
/// to every parameter (length P), as [`super::reference::loss_and_grad`]. `s` [B, n, D],
/// `actions` `[B]`, `y` `[B]`; `drop` = Some for dropout (sample indices are positions in this
/// batch).
pub fn loss_and_grad(
    spec: &NetSpec,
    w: &[f32],
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    kind: LossKind,
    drop: Option<Dropout>,
) -> (f32, Vec<f32>) {
    let b = actions.len();
    let net = Net::new(spec, w);
    let chunks: Vec<(f32, Vec<f32>)> =
        (0..b.div_ceil(CHUNK)).into_par_iter().map(|c| grad_chunk(&net, s, actions, y, kind, drop, c)).collect();
    let mut grad = vec![0.0f32; spec.num_params()];
    let mut loss = 0.0f32;
    for (l, g) in chunks {
        loss += l;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += *b;
        }
    }
    (loss / b as f32, grad)
}

/// The eval forward over fixed chunks of samples, in parallel, of one net or two (on the same
/// windows).
fn forward_lanes(net: &Net<'_, f32>, second: Option<&Net<'_, f32>>, x: &[f32]) -> (Vec<f32>, Option<Vec<f32>>) {
    let spec = net.spec;
    let (wl, a) = (spec.window_len(), spec.actions);
    let mut q = vec![0.0f32; x.len() / wl * a];
    let mut q2 = second.map(|_| vec![0.0f32; q.len()]);
    let mut q2s: Vec<Option<&mut [f32]>> = match q2.as_mut() {
        Some(v) => v.chunks_mut(CHUNK * a).map(Some).collect(),
        None => (0..q.len().div_ceil(CHUNK * a)).map(|_| None).collect(),
    };
    q.par_chunks_mut(CHUNK * a).zip(q2s.par_iter_mut()).enumerate().for_each(|(c, (qc, q2c))| {
        let mut s = Scratch::new(net);
        let count = qc.len() / a;
        for g in (0..count).step_by(LANES) {
            let cnt = LANES.min(count - g);
            let s0 = c * CHUNK + g;
            let q2g = q2c.as_deref_mut().map(|v| &mut v[g * a..(g + cnt) * a]);
            forward_group(net, second, &x[s0 * wl..(s0 + cnt) * wl], cnt, &mut qc[g * a..(g + cnt) * a], q2g, &mut s);
        }
    });
    (q, q2)
}

/// Loss terms and gradient of chunk `c`: groups of LANES samples in order, each lane
/// accumulating its own gradient, the lanes added in lane order at the end.
fn grad_chunk(
    net: &Net<'_, f32>,
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    kind: LossKind,
    drop: Option<Dropout>,
    c: usize,
) -> (f32, Vec<f32>) {
    let wl = net.spec.window_len();
    let b = actions.len();
    let mut ts = TrainScratch::new(net);
    let mut loss = 0.0f32;
    let end = ((c + 1) * CHUNK).min(b);
    let mut g0 = c * CHUNK;
    while g0 < end {
        let cnt = LANES.min(end - g0);
        loss += train_group(net, &s[g0 * wl..(g0 + cnt) * wl], &actions[g0..g0 + cnt], &y[g0..g0 + cnt], cnt, g0, b, kind, drop, &mut ts);
        g0 += cnt;
    }
    let grad = ts
        .grad
        .iter()
        .map(|v| {
            let mut acc = 0.0f32;
            for x in v {
                acc += *x;
            }
            acc
        })
        .collect();
    (loss, grad)
}

/// Samples per group.
pub const LANES: usize = 8;
type V = [f32; LANES];
const ZERO: V = [0.0; LANES];

/// e^x lane by lane without a libm call (so that it vectorises): x = n ln2 + r with Cody-Waite
/// constants, Cephes' degree-6 polynomial for e^r, 2^n built in the exponent bits. x is clamped
/// to [-87, 88] (e^x is then 1.6e-38 .. 1.7e38).
#[inline(always)]
fn exp_lanes(x: &V) -> V {
    let magic = 12582912.0f32; // 1.5 * 2^23: adding it rounds to an integer kept in the low bits
    let mut out = ZERO;
    for k in 0..LANES {
        let xc = x[k].clamp(-87.0, 88.0);
        let t = xc * std::f32::consts::LOG2_E + magic;
        let n = t - magic;
        let r = xc - n * 0.693_359_4 - n * -2.121_944_4e-4;
        let mut p = 1.987_569_1e-4f32;
        p = p * r + 1.398_199_9e-3;
        p = p * r + 8.333_452e-3;
        p = p * r + 4.166_579_6e-2;
        p = p * r + 1.666_666_5e-1;
        p = p * r + 0.5;
        let e = p * r * r + r + 1.0;
        // n as an integer is bits(t) - bits(magic) (|n| < 2^22)
        let ni = t.to_bits().wrapping_sub(magic.to_bits());
        let scale = f32::from_bits(ni.wrapping_add(127) << 23);
        out[k] = e * scale;
    }
    out
}

#[inline(always)]
fn sigmoid(x: &V) -> V {
    let mut m = ZERO;
    for k in 0..LANES {
        m[k] = -x[k];
    }
    let e = exp_lanes(&m);
    let mut o = ZERO;
    for k in 0..LANES {
        o[k] = 1.0 / (1.0 + e[k]);
    }
    o
}

/// tanh as the reference computes it in f32: (1 - e) / (1 + e) with e = exp(-2|x|), sign restored.
#[inline(always)]
fn tanh(x: &V) -> V {
    let mut m = ZERO;
    for k in 0..LANES {
        m[k] = -2.0 * x[k].abs();
    }
    let e = exp_lanes(&m);
    let mut o = ZERO;
    for k in 0..LANES {
        let t = (1.0 - e[k]) / (1.0 + e[k]);
        o[k] = if x[k] < 0.0 { -t } else { t };
    }
    o
}

/// Unit `i` of one GRU step over the lanes (torch.nn.GRU, gate rows reset, update, new), from
/// the products `ax` = W_ih x and `ah` = W_hh h [3H lanes] and the biases at `b_ih`, `b_hh`:
/// (r, z, nn, hn) with hn = W_hn h + b_hn.
#[allow(clippy::too_many_arguments)]
fn gru_gates(w: &[f32], b_ih: usize, b_hh: usize, h: usize, i: usize, ax: &[V], ah: &[V]) -> (V, V, V, V) {
    let mut pr = ZERO;
    let mut pz = ZERO;
    let mut hn = ZERO;
    for k in 0..LANES {
        pr[k] = w[b_ih + i] + ax[i][k] + w[b_hh + i] + ah[i][k];
        pz[k] = w[b_ih + h + i] + ax[h + i][k] + w[b_hh + h + i] + ah[h + i][k];
        hn[k] = w[b_hh + 2 * h + i] + ah[2 * h + i][k];
    }
    let r = sigmoid(&pr);
    let z = sigmoid(&pz);
    let mut pn = ZERO;
    for k in 0..LANES {
        pn[k] = w[b_ih + 2 * h + i] + ax[2 * h + i][k] + r[k] * hn[k];
    }
    (r, z, tanh(&pn), hn)
}

/// out[i] = sum_j W[i, j] x[j] (lane by lane) from W^T `wt` [len(x), len(out)], j in order.
#[inline(always)]
fn matvec_t(wt: &[f32], x: &[V], out: &mut [V]) {
    let m = out.len();
    for o in out.iter_mut() {
        *o = ZERO;
    }
    for (j, xj) in x.iter().enumerate() {
        for (o, w) in out.iter_mut().zip(&wt[j * m..(j + 1) * m]) {
            for k in 0..LANES {
                o[k] += *w * xj[k];
            }
        }
    }
}

/// Scratch of one group, allocated once per chunk of samples.
struct Scratch {
    /// The group's windows, lane-wise [n * D].
    xg: Vec<V>,
    h: Vec<V>,
    x: Vec<V>,
    acc_x: Vec<V>,
    acc_h: Vec<V>,
    a: Vec<V>,
    b: Vec<V>,
}

impl Scratch {
    fn new(net: &Net<f32>) -> Self {
        let s = net.spec;
        let (l, h) = if s.model == Model::Gru { (s.layers, s.hidden) } else { (0, 0) };
        let widest = s.dense_shapes().iter().map(|&(o, i)| o.max(i)).max().unwrap_or(0);
        Scratch {
            xg: vec![ZERO; s.window * s.obs],
            h: vec![ZERO; l * h],
            x: vec![ZERO; s.obs.max(h)],
            acc_x: vec![ZERO; 3 * h],
            acc_h: vec![ZERO; 3 * h],
            a: vec![ZERO; widest],
            b: vec![ZERO; widest],
        }
    }
}

/// Q `[count, A]` of windows `x` [count, n, D] (count <= LANES; missing lanes compute on zeros),
/// written to `q`, and with `second` that net's Q on the same windows, written to `q2`.
/// Compiled twice: for the baseline target and with AVX2 (one 8-wide register per value; chosen
/// at run time). Both do the same operations in the same order (no fused multiply-add), so their
/// results are bit-identical.
fn forward_group(
    net: &Net<f32>,
    second: Option<&Net<f32>>,
    x: &[f32],
    count: usize,
    q: &mut [f32],
    q2: Option<&mut [f32]>,
    s: &mut Scratch,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { group_avx2(net, second, x, count, q, q2, s) };
    }
    group_impl(net, second, x, count, q, q2, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn group_avx2(
    net: &Net<f32>,
    second: Option<&Net<f32>>,
    x: &[f32],
    count: usize,
    q: &mut [f32],
    q2: Option<&mut [f32]>,
    s: &mut Scratch,
) {
    group_impl(net, second, x, count, q, q2, s)
}

#[inline(always)]
fn group_impl(net: &Net<f32>, second: Option<&Net<f32>>, x: &[f32], count: usize, q: &mut [f32], q2: Option<&mut [f32]>, s: &mut Scratch) {
    let wl = net.spec.window_len();
    for (e, v) in s.xg.iter_mut().enumerate() {
        for k in 0..LANES {
            v[k] = if k < count { x[k * wl + e] } else { 0.0 };
        }
    }
    run_group(net, count, q, s);
    if let (Some(n2), Some(q2)) = (second, q2) {
        run_group(n2, count, q2, s);
    }
}

#[inline(always)]
fn run_group(net: &Net<f32>, count: usize, q: &mut [f32], s: &mut Scratch) {
    let spec = net.spec;
    let w = net.w;
    let (n, d) = (spec.window, spec.obs);
    let input_len = match spec.model {
        Model::Mlp => {
            s.a[..d].copy_from_slice(&s.xg[(n - 1) * d..n * d]);
            d
        }
        Model::Gru => {
            let (h, layers) = (spec.hidden, spec.layers);
            for v in s.h.iter_mut() {
                *v = ZERO;
            }
            for t in 0..n {
                s.x[..d].copy_from_slice(&s.xg[t * d..(t + 1) * d]);
                for l in 0..layers {
                    let o = spec.gru_offsets(l);
                    let inp = o.input;
                    matvec_t(&net.wih_t[l], &s.x[..inp], &mut s.acc_x);
                    matvec_t(&net.whh_t[l], &s.h[l * h..(l + 1) * h], &mut s.acc_h);
                    let (ax, ah) = (&s.acc_x, &s.acc_h);
                    for i in 0..h {
                        let (_, z, nn, _) = gru_gates(w, o.b_ih, o.b_hh, h, i, ax, ah);
                        let hp = &mut s.h[l * h + i];
                        for k in 0..LANES {
                            hp[k] = (1.0 - z[k]) * nn[k] + z[k] * hp[k];
                        }
                    }
                    s.x[..h].copy_from_slice(&s.h[l * h..(l + 1) * h]);
                }
            }
            s.a[..h].copy_from_slice(&s.x[..h]);
            h
        }
    };
    // dense head, ReLU between layers
    let dense = spec.dense_offsets();
    let mut len = input_len;
    for (kd, dl) in dense.iter().enumerate() {
        debug_assert_eq!(len, dl.input);
        if kd > 0 {
            for v in s.a[..len].iter_mut() {
                for k in 0..LANES {
                    v[k] = if v[k] > 0.0 { v[k] } else { 0.0 };
                }
            }
        }
        matvec_t(&net.dense_t[kd], &s.a[..dl.input], &mut s.b[..dl.out]);
        for (i, v) in s.b[..dl.out].iter_mut().enumerate() {
            for k in 0..LANES {
                v[k] += w[dl.b + i];
            }
        }
        std::mem::swap(&mut s.a, &mut s.b);
        len = dl.out;
    }
    let a = spec.actions;
    for k in 0..count {
        for i in 0..a {
            q[k * a + i] = s.a[i][k];
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Train mode: forward with dropout and a tape, loss, backward through time, lane-wise. Every
// lane accumulates its own gradient (`TrainScratch::grad`, [P] of lanes); the lanes are added
// in lane order at the end of a chunk. Same equations as reference::{forward_sample,
// backward_sample}; padded lanes get dL/dQ = 0 and so add nothing.

/// Tape and gradient accumulators of one chunk's groups.
struct TrainScratch {
    xg: Vec<V>,
    /// Per (l, t) a block [x (in_l), h_prev, r, z, nn, hn] at `block[l] + t * (in_l + 5H)`.
    gru: Vec<V>,
    block: Vec<usize>,
    gru_mask: Vec<V>,
    dense_in: Vec<Vec<V>>,
    dense_pre: Vec<Vec<V>>,
    dense_mask: Vec<Vec<V>>,
    dense_d: Vec<Vec<V>>,
    h: Vec<V>,
    acc_x: Vec<V>,
    acc_h: Vec<V>,
    dh: Vec<V>,
    dx: Vec<V>,
    dhp: Vec<V>,
    d_ih: Vec<V>,
    d_hh: Vec<V>,
    /// Per-lane gradient `[P]`.
    grad: Vec<V>,
}

impl TrainScratch {
    fn new(net: &Net<f32>) -> Self {
        let s = net.spec;
        let (l, h) = if s.model == Model::Gru { (s.layers, s.hidden) } else { (0, 0) };
        let mut block = Vec::new();
        let mut off = 0;
        for k in 0..l {
            block.push(off);
            off += s.window * (s.gru_input(k) + 5 * h);
        }
        let shapes = s.dense_shapes();
        TrainScratch {
            xg: vec![ZERO; s.window * s.obs],
            gru: vec![ZERO; off],
            block,
            gru_mask: vec![[1.0; LANES]; l.saturating_sub(1) * s.window * h],
            dense_in: shapes.iter().map(|&(_, i)| vec![ZERO; i]).collect(),
            dense_pre: shapes.iter().map(|&(o, _)| vec![ZERO; o]).collect(),
            dense_mask: shapes.iter().skip(1).map(|&(_, i)| vec![[1.0; LANES]; i]).collect(),
            dense_d: shapes.iter().map(|&(o, i)| vec![ZERO; o.max(i)]).collect(),
            h: vec![ZERO; l * h],
            acc_x: vec![ZERO; 3 * h],
            acc_h: vec![ZERO; 3 * h],
            dh: vec![ZERO; l * h],
            dx: vec![ZERO; s.obs.max(h)],
            dhp: vec![ZERO; h],
            d_ih: vec![ZERO; 3 * h],
            d_hh: vec![ZERO; 3 * h],
            grad: vec![ZERO; s.num_params()],
        }
    }
}

/// One group of `count` samples starting at sample `b0` of the batch (windows `x` [count, n, D],
/// actions, targets y): forward in train mode, loss terms (returned, summed in sample order),
/// backward into `ts.grad`. `batch` is B (the mean's divisor).
#[allow(clippy::too_many_arguments)]
fn train_group(
    net: &Net<f32>,
    x: &[f32],
    actions: &[u32],
    y: &[f32],
    count: usize,
    b0: usize,
    batch: usize,
    kind: LossKind,
    drop: Option<Dropout>,
    ts: &mut TrainScratch,
) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { train_group_avx2(net, x, actions, y, count, b0, batch, kind, drop, ts) };
    }
    train_group_impl(net, x, actions, y, count, b0, batch, kind, drop, ts)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn train_group_avx2(
    net: &Net<f32>,
    x: &[f32],
    actions: &[u32],
    y: &[f32],
    count: usize,
    b0: usize,
    batch: usize,
    kind: LossKind,
    drop: Option<Dropout>,
    ts: &mut TrainScratch,
) -> f32 {
    train_group_impl(net, x, actions, y, count, b0, batch, kind, drop, ts)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn train_group_impl(
    net: &Net<f32>,
    x: &[f32],
    actions: &[u32],
    y: &[f32],
    count: usize,
    b0: usize,
    batch: usize,
    kind: LossKind,
    drop: Option<Dropout>,
    ts: &mut TrainScratch,
) -> f32 {
    let spec = net.spec;
    let w = net.w;
    let (n, d) = (spec.window, spec.obs);
    let wl = n * d;
    let sites = spec.dropout_sites();
    let mask = |site: usize| -> V {
        let mut m = [1.0f32; LANES];
        if let Some(dr) = drop {
            for (k, mk) in m.iter_mut().enumerate().take(count) {
                *mk = dr.scale(b0 + k, site, sites);
            }
        }
        m
    };
    for (e, v) in ts.xg.iter_mut().enumerate() {
        for k in 0..LANES {
            v[k] = if k < count { x[k * wl + e] } else { 0.0 };
        }
    }
    // ---- forward ----
    match spec.model {
        Model::Mlp => {
            let xs = &ts.xg[(n - 1) * d..n * d];
            ts.dense_in[0].copy_from_slice(xs);
        }
        Model::Gru => {
            let (h, layers) = (spec.hidden, spec.layers);
            for v in ts.h.iter_mut() {
                *v = ZERO;
            }
            for t in 0..n {
                for l in 0..layers {
                    let o = spec.gru_offsets(l);
                    let inp = o.input;
                    let base = ts.block[l] + t * (inp + 5 * h);
                    let (xs, rest) = ts.gru[base..base + inp + 5 * h].split_at_mut(inp);
                    let (hp, gates) = rest.split_at_mut(h);
                    if l == 0 {
                        xs.copy_from_slice(&ts.xg[t * d..(t + 1) * d]);
                    } else {
                        for j in 0..h {
                            let m = mask(spec.dropout_site_gru(l, t, j));
                            ts.gru_mask[((l - 1) * n + t) * h + j] = m;
                            let hv = ts.h[(l - 1) * h + j];
                            for k in 0..LANES {
                                xs[j][k] = hv[k] * m[k];
                            }
                        }
                    }
                    hp.copy_from_slice(&ts.h[l * h..(l + 1) * h]);
                    matvec_t(&net.wih_t[l], xs, &mut ts.acc_x);
                    matvec_t(&net.whh_t[l], hp, &mut ts.acc_h);
                    let (ax, ah) = (&ts.acc_x, &ts.acc_h);
                    for i in 0..h {
                        let (r, z, nn, hn) = gru_gates(w, o.b_ih, o.b_hh, h, i, ax, ah);
                        gates[i] = r;
                        gates[h + i] = z;
                        gates[2 * h + i] = nn;
                        gates[3 * h + i] = hn;
                        let st = &mut ts.h[l * h + i];
                        for k in 0..LANES {
                            st[k] = (1.0 - z[k]) * nn[k] + z[k] * hp[i][k];
                        }
                    }
                }
            }
            ts.dense_in[0].copy_from_slice(&ts.h[(layers - 1) * h..layers * h]);
        }
    }
    let dense = spec.dense_offsets();
    for (kd, dl) in dense.iter().enumerate() {
        if kd > 0 {
            for j in 0..dl.input {
                let m = mask(spec.dropout_site_dense(kd - 1, j));
                let pre = ts.dense_pre[kd - 1][j];
                let mut v = ZERO;
                for k in 0..LANES {
                    v[k] = (if pre[k] > 0.0 { pre[k] } else { 0.0 }) * m[k];
                }
                ts.dense_in[kd][j] = v;
                ts.dense_mask[kd - 1][j] = m;
            }
        }
        let out = &mut ts.dense_pre[kd];
        matvec_t(&net.dense_t[kd], &ts.dense_in[kd], out);
        for (i, v) in out.iter_mut().enumerate() {
            for k in 0..LANES {
                v[k] += w[dl.b + i];
            }
        }
    }
    // ---- loss and dL/dQ ----
    let last = dense.len() - 1;
    let mut loss = 0.0f32;
    {
        let q = &ts.dense_pre[last];
        let dq = &mut ts.dense_d[last];
        for v in dq.iter_mut() {
            *v = ZERO;
        }
        for k in 0..count {
            let a = actions[k] as usize;
            let (l, g) = loss_term(kind, q[a][k], y[k], batch);
            loss += l;
            dq[a][k] = g;
        }
    }
    // ---- backward: dense head ----
    for kd in (0..dense.len()).rev() {
        let dl = dense[kd];
        let (lower, upper) = ts.dense_d.split_at_mut(kd);
        let dout = &upper[0][..dl.out];
        let xin = &ts.dense_in[kd];
        let din: &mut [V] = if kd > 0 {
            &mut lower[kd - 1][..dl.input]
        } else if spec.model == Model::Gru {
            let lh = (spec.layers - 1) * spec.hidden;
            &mut ts.dh[lh..lh + spec.hidden]
        } else {
            &mut ts.dx[..0]
        };
        for v in din.iter_mut() {
            *v = ZERO;
        }
        let dlen = din.len();
        for i in 0..dl.out {
            let g = dout[i];
            let gb = &mut ts.grad[dl.b + i];
            for k in 0..LANES {
                gb[k] += g[k];
            }
            let row = dl.w + i * dl.input;
            for (gr, xj) in ts.grad[row..row + dl.input].iter_mut().zip(xin) {
                for k in 0..LANES {
                    gr[k] += g[k] * xj[k];
                }
            }
            for (dj, wj) in din.iter_mut().zip(&w[row..row + dlen]) {
                for k in 0..LANES {
                    dj[k] += *wj * g[k];
                }
            }
        }
        if kd > 0 {
            let pre = &ts.dense_pre[kd - 1];
            let m = &ts.dense_mask[kd - 1];
            for j in 0..dl.input {
                for k in 0..LANES {
                    din[j][k] = if pre[j][k] > 0.0 { din[j][k] * m[j][k] } else { 0.0 };
                }
            }
        }
    }
    if spec.model == Model::Mlp {
        return loss;
    }
    // ---- backward: GRU through time ----
    let (h, layers) = (spec.hidden, spec.layers);
    for v in ts.dh[..(layers - 1) * h].iter_mut() {
        *v = ZERO;
    }
    for t in (0..n).rev() {
        for l in (0..layers).rev() {
            let o = spec.gru_offsets(l);
            let inp = o.input;
            let base = ts.block[l] + t * (inp + 5 * h);
            let rec = &ts.gru[base..base + inp + 5 * h];
            let (xs, hp) = (&rec[..inp], &rec[inp..inp + h]);
            let b = inp + h;
            let dh = &mut ts.dh[l * h..(l + 1) * h];
            if l + 1 < layers {
                let m = &ts.gru_mask[(l * n + t) * h..(l * n + t + 1) * h];
                for j in 0..h {
                    for k in 0..LANES {
                        dh[j][k] += ts.dx[j][k] * m[j][k];
                    }
                }
            }
            for i in 0..h {
                let (r, z, nn, hn) = (rec[b + i], rec[b + h + i], rec[b + 2 * h + i], rec[b + 3 * h + i]);
                let mut dar = ZERO;
                let mut daz = ZERO;
                let mut dan = ZERO;
                let mut dhn = ZERO;
                let mut dp = ZERO;
                for k in 0..LANES {
                    let dv = dh[i][k];
                    let dnn = dv * (1.0 - z[k]);
                    let dz = dv * (hp[i][k] - nn[k]);
                    dp[k] = dv * z[k];
                    dan[k] = dnn * (1.0 - nn[k] * nn[k]);
                    let dr = dan[k] * hn[k];
                    dar[k] = dr * r[k] * (1.0 - r[k]);
                    daz[k] = dz * z[k] * (1.0 - z[k]);
                    dhn[k] = dan[k] * r[k];
                }
                ts.dhp[i] = dp;
                ts.d_ih[i] = dar;
                ts.d_ih[h + i] = daz;
                ts.d_ih[2 * h + i] = dan;
                ts.d_hh[i] = dar;
                ts.d_hh[h + i] = daz;
                ts.d_hh[2 * h + i] = dhn;
            }
            let dxl = &mut ts.dx[..inp];
            for v in dxl.iter_mut() {
                *v = ZERO;
            }
            for row in 0..3 * h {
                let (gi, gh) = (ts.d_ih[row], ts.d_hh[row]);
                let (bi, bh) = (o.b_ih + row, o.b_hh + row);
                for k in 0..LANES {
                    ts.grad[bi][k] += gi[k];
                }
                for k in 0..LANES {
                    ts.grad[bh][k] += gh[k];
                }
                let (wi, wh) = (o.w_ih + row * inp, o.w_hh + row * h);
                for (gr, xj) in ts.grad[wi..wi + inp].iter_mut().zip(xs) {
                    for k in 0..LANES {
                        gr[k] += gi[k] * xj[k];
                    }
                }
                for (gr, hj) in ts.grad[wh..wh + h].iter_mut().zip(hp) {
                    for k in 0..LANES {
                        gr[k] += gh[k] * hj[k];
                    }
                }
                if l > 0 {
                    for (dj, wj) in dxl.iter_mut().zip(&w[wi..wi + inp]) {
                        for k in 0..LANES {
                            dj[k] += *wj * gi[k];
                        }
                    }
                }
                for (dj, wj) in ts.dhp.iter_mut().zip(&w[wh..wh + h]) {
                    for k in 0..LANES {
                        dj[k] += *wj * gh[k];
                    }
                }
            }
            ts.dh[l * h..(l + 1) * h].copy_from_slice(&ts.dhp);
        }
    }
    loss
}
