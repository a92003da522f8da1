//! The native CPU backend's network: forward and backward (BPTT) of one sample, and the
//! batched versions, parallel over fixed chunks of samples with a fixed-order reduction.
//! This is also the reference the WGSL kernels are checked against.
//!
//! Everything is generic over [`Real`] so that the finite-difference tests can run the very
//! same code in f64. In f32 (the backend) [`forward`] (eval mode) and [`loss_and_grad`] run the
//! lane-wise versions of [`super::lanes`] (8 samples per vector, same equations), which the tests
//! check against this per-sample code.
//!
//! GRU equations exactly as `torch.nn.GRU` (gate rows in the order reset, update, new):
//!
//! ```text
//! r  = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
//! z  = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
//! nn = tanh(W_in x + b_in + r * (W_hn h + b_hn))
//! h' = (1 - z) * nn + z * h
//! ```

use super::spec::{Model, NetSpec};
use crate::hash;
use rayon::prelude::*;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// Samples per parallel work item. Gradients are summed inside a chunk in sample order and the
/// chunk sums are added in chunk order, so results do not depend on the number of threads.
pub const CHUNK: usize = 64;

/// Largest per-lane gradient (bytes, all lanes) for which [`loss_and_grad`] in f32 takes the
/// lane-wise path.
pub const LANE_GRAD_BYTES: usize = 512 << 10;

/// The float type the network code runs in (f32 for the backend, f64 for the tests).
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + std::fmt::Debug
    + 'static
{
    fn of(x: f32) -> Self;
    fn to_f64(self) -> f64;
    fn exp(self) -> Self;
    fn tanh(self) -> Self;
    /// A faster batched eval forward for this float type, if it has one (f32: the lane-wise
    /// forward of [`super::lanes`]); Q `[B, A]` of windows `x` [B, n, D].
    fn fast_forward(_net: &Net<'_, Self>, _x: &[Self]) -> Option<Vec<Self>> {
        None
    }
    /// A faster loss-and-gradient of chunk `c` (see [`loss_and_grad`]), if this type has one
    /// (f32: the lane-wise train pass of [`super::lanes`]).
    #[allow(clippy::too_many_arguments)]
    fn fast_grad_chunk(
        _net: &Net<'_, Self>,
        _s: &[Self],
        _actions: &[u32],
        _y: &[Self],
        _kind: super::LossKind,
        _drop: Option<Dropout>,
        _c: usize,
    ) -> Option<(Self, Vec<Self>)> {
        None
    }
    /// As `fast_forward` for two nets on the same windows: (Q of `a`, Q of `b`).
    fn fast_forward2(_a: &Net<'_, Self>, _b: &Net<'_, Self>, _x: &[Self]) -> Option<(Vec<Self>, Vec<Self>)> {
        None
    }
}

impl Real for f32 {
    fn of(x: f32) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn exp(self) -> Self {
        f32::exp(self)
    }
    fn fast_forward(net: &Net<'_, f32>, x: &[f32]) -> Option<Vec<f32>> {
        Some(forward_lanes(net, None, x).0)
    }
    fn fast_grad_chunk(
        net: &Net<'_, f32>,
        s: &[f32],
        actions: &[u32],
        y: &[f32],
        kind: super::LossKind,
        drop: Option<Dropout>,
        c: usize,
    ) -> Option<(f32, Vec<f32>)> {
        // per-lane gradient accumulators must stay in cache: for large nets the per-sample
        // path, which accumulates one gradient, is faster
        if net.spec.num_params() * super::lanes::LANES * 4 > LANE_GRAD_BYTES {
            return None;
        }
        Some(grad_chunk_lanes(net, s, actions, y, kind, drop, c))
    }
    fn fast_forward2(a: &Net<'_, f32>, b: &Net<'_, f32>, x: &[f32]) -> Option<(Vec<f32>, Vec<f32>)> {
        let (qa, qb) = forward_lanes(a, Some(b), x);
        Some((qa, qb.unwrap()))
    }
    /// tanh from one exp, as the WGSL kernels compute it (shaders/nn_common.wgsl): about 3x
    /// faster than libm's tanhf, within 1e-7 absolute of it.
    fn tanh(self) -> Self {
        let e = f32::exp(-2.0 * self.abs());
        let t = (1.0 - e) / (1.0 + e);
        if self < 0.0 {
            -t
        } else {
            t
        }
    }
}

/// The lane-wise eval forward over fixed chunks of samples, in parallel, of one net or two
/// (on the same windows).
fn forward_lanes(net: &Net<'_, f32>, second: Option<&Net<'_, f32>>, x: &[f32]) -> (Vec<f32>, Option<Vec<f32>>) {
    use super::lanes::{self, LANES};
    let spec = net.spec;
    let (wl, a) = (spec.window_len(), spec.actions);
    let mut q = vec![0.0f32; x.len() / wl * a];
    let mut q2 = second.map(|_| vec![0.0f32; q.len()]);
    let mut q2s: Vec<Option<&mut [f32]>> = match q2.as_mut() {
        Some(v) => v.chunks_mut(CHUNK * a).map(Some).collect(),
        None => (0..q.len().div_ceil(CHUNK * a)).map(|_| None).collect(),
    };
    q.par_chunks_mut(CHUNK * a).zip(q2s.par_iter_mut()).enumerate().for_each(|(c, (qc, q2c))| {
        let mut s = lanes::Scratch::new(net);
        let count = qc.len() / a;
        for g in (0..count).step_by(LANES) {
            let cnt = LANES.min(count - g);
            let s0 = c * CHUNK + g;
            let q2g = q2c.as_deref_mut().map(|v| &mut v[g * a..(g + cnt) * a]);
            lanes::forward_group2(net, second, &x[s0 * wl..(s0 + cnt) * wl], cnt, &mut qc[g * a..(g + cnt) * a], q2g, &mut s);
        }
    });
    (q, q2)
}

/// Loss terms and gradient of chunk `c`, lane-wise: groups of LANES samples in order, each lane
/// accumulating its own gradient, the lanes added in lane order at the end.
fn grad_chunk_lanes(
    net: &Net<'_, f32>,
    s: &[f32],
    actions: &[u32],
    y: &[f32],
    kind: super::LossKind,
    drop: Option<Dropout>,
    c: usize,
) -> (f32, Vec<f32>) {
    use super::lanes::{self, LANES};
    let wl = net.spec.window_len();
    let b = actions.len();
    let mut ts = lanes::TrainScratch::new(net);
    let mut loss = 0.0f32;
    let end = ((c + 1) * CHUNK).min(b);
    let mut g0 = c * CHUNK;
    while g0 < end {
        let cnt = LANES.min(end - g0);
        loss += lanes::train_group(net, &s[g0 * wl..(g0 + cnt) * wl], &actions[g0..g0 + cnt], &y[g0..g0 + cnt], cnt, g0, b, kind, drop, &mut ts);
        g0 += cnt;
    }
    let grad = ts.grad.iter().map(|v| {
        let mut acc = 0.0f32;
        for x in v {
            acc += *x;
        }
        acc
    }).collect();
    (loss, grad)
}

impl Real for f64 {
    fn of(x: f32) -> Self {
        x as f64
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
}

fn zero<T: Real>() -> T {
    T::of(0.0)
}
fn one<T: Real>() -> T {
    T::of(1.0)
}
fn sigmoid<T: Real>(x: T) -> T {
    one::<T>() / (one::<T>() + (-x).exp())
}

/// Dropout of one training forward: unit `site` of sample `sample` is kept when
/// `unit_f32(hash4(seed, iteration, sample * sites + site, DROPOUT)) >= p` and then scaled by
/// 1 / (1 - p) (u32 arithmetic wraps, as in WGSL).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dropout {
    pub p: f32,
    pub seed: u32,
    pub iteration: u32,
}

impl Dropout {
    /// The multiplier (0 or 1 / (1 - p)) of one site.
    pub fn scale(&self, sample: usize, site: usize, sites: usize) -> f32 {
        if self.p <= 0.0 {
            return 1.0;
        }
        let slot = (sample as u32).wrapping_mul(sites as u32).wrapping_add(site as u32);
        let u = hash::unit_f32(hash::hash4(self.seed, self.iteration, slot, hash::purpose::DROPOUT));
        if u < self.p {
            0.0
        } else {
            1.0 / (1.0 - self.p)
        }
    }
}

/// Dropout applied to one sample: the mask parameters and the sample's global index.
#[derive(Clone, Copy, Debug)]
pub struct SampleDropout {
    pub dropout: Dropout,
    pub sample: usize,
}

/// What the backward pass of one sample needs from its forward pass, and the scratch space
/// of both passes (allocated once per chunk of samples, reused for each sample).
#[derive(Clone, Debug)]
pub struct Tape<T> {
    /// Per GRU layer l and step t (index l * n + t): [x (in_l), h_prev, r, z, nn, hn] with
    /// hn = W_hn h_prev + b_hn; x is the layer input after dropout.
    gru: Vec<Vec<T>>,
    /// Dropout multipliers of the inputs of layer l >= 1 at step t (index (l - 1) * n + t).
    gru_mask: Vec<Vec<T>>,
    /// Input of each dense layer (after ReLU and dropout for k >= 1).
    dense_in: Vec<Vec<T>>,
    /// Pre-activation output of each dense layer (the last one is Q).
    dense_pre: Vec<Vec<T>>,
    /// Dropout multipliers of the input of dense layer k >= 1 (index k - 1).
    dense_mask: Vec<Vec<T>>,
    // scratch: hidden state per layer, W x and W h of one step [3H], gradient buffers
    h: Vec<Vec<T>>,
    acc_x: Vec<T>,
    acc_h: Vec<T>,
    dh: Vec<Vec<T>>,
    dx: Vec<T>,
    dhp: Vec<T>,
    d_ih: Vec<T>,
    d_hh: Vec<T>,
    dense_d: Vec<Vec<T>>,
}

impl<T: Real> Tape<T> {
    /// The input of dense layer `k` recorded by the last forward.
    pub fn dense_input(&self, k: usize) -> &[T] {
        &self.dense_in[k]
    }

    /// Q `[A]` of the last forward.
    pub fn q(&self) -> &[T] {
        self.dense_pre.last().unwrap()
    }

    pub fn new(spec: &NetSpec) -> Self {
        let (n, h) = (spec.window, spec.hidden);
        let gru_on = spec.model == Model::Gru;
        let layers = if gru_on { spec.layers } else { 0 };
        let v = |len: usize| vec![zero::<T>(); len];
        let shapes = spec.dense_shapes();
        Tape {
            gru: (0..layers * n).map(|i| v(spec.gru_input(i / n) + 5 * h)).collect(),
            gru_mask: (0..layers.saturating_sub(1) * n).map(|_| vec![one(); h]).collect(),
            dense_in: shapes.iter().map(|&(_, i)| v(i)).collect(),
            dense_pre: shapes.iter().map(|&(o, _)| v(o)).collect(),
            dense_mask: shapes.iter().skip(1).map(|&(_, i)| vec![one(); i]).collect(),
            h: (0..layers).map(|_| v(h)).collect(),
            acc_x: v(3 * h),
            acc_h: v(3 * h),
            dh: (0..layers).map(|_| v(h)).collect(),
            dx: v(spec.obs.max(h)),
            dhp: v(h),
            d_ih: v(3 * h),
            d_hh: v(3 * h),
            dense_d: shapes.iter().map(|&(o, i)| v(o.max(i))).collect(),
        }
    }
}

/// out[i] = sum_j W[i, j] x[j] from the transposed matrix `wt` [len(x), len(out)], summed over
/// j in order (the same sums as row-by-row dot products, but all rows at once, which the
/// compiler vectorises).
fn matvec_t<T: Real>(wt: &[T], x: &[T], out: &mut [T]) {
    let m = out.len();
    out.fill(zero());
    for (j, xj) in x.iter().enumerate() {
        for (o, w) in out.iter_mut().zip(&wt[j * m..(j + 1) * m]) {
            *o += *w * *xj;
        }
    }
}

/// W `[rows, cols]` (row-major at `w[off..]`) transposed to `[cols, rows]`.
fn transpose<T: Real>(w: &[T], off: usize, rows: usize, cols: usize) -> Vec<T> {
    let mut t = vec![zero::<T>(); rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            t[j * rows + i] = w[off + i * cols + j];
        }
    }
    t
}

/// A network ready to run: the flat parameters and, for the forward pass, every weight matrix
/// transposed once (so that one step's matrix-vector products run over contiguous rows).
pub struct Net<'a, T> {
    pub spec: &'a NetSpec,
    pub w: &'a [T],
    /// Per GRU layer: W_ih^T `[in, 3H]` and W_hh^T `[H, 3H]`.
    pub(crate) wih_t: Vec<Vec<T>>,
    pub(crate) whh_t: Vec<Vec<T>>,
    /// Per dense layer: W^T `[in, out]`.
    pub(crate) dense_t: Vec<Vec<T>>,
}

impl<'a, T: Real> Net<'a, T> {
    pub fn new(spec: &'a NetSpec, w: &'a [T]) -> Self {
        let (mut wih_t, mut whh_t) = (Vec::new(), Vec::new());
        if spec.model == Model::Gru {
            for l in 0..spec.layers {
                let o = spec.gru_offsets(l);
                wih_t.push(transpose(w, o.w_ih, 3 * spec.hidden, o.input));
                whh_t.push(transpose(w, o.w_hh, 3 * spec.hidden, spec.hidden));
            }
        }
        let dense_t = spec.dense_offsets().iter().map(|d| transpose(w, d.w, d.out, d.input)).collect();
        Net { spec, w, wih_t, whh_t, dense_t }
    }

    /// Q-values `[A]` of one window `x` [n, D] (row-major), left in `tape` (see [`Tape::q`]),
    /// which also records what backward needs. With `drop`, that sample's dropout masks apply
    /// (train mode).
    pub fn forward_sample<'t>(&self, x: &[T], drop: Option<SampleDropout>, tape: &'t mut Tape<T>) -> &'t [T] {
        let spec = self.spec;
        let w = self.w;
        let sites = spec.dropout_sites();
        let mask = |site: usize| -> T {
            match drop {
                Some(d) => T::of(d.dropout.scale(d.sample, site, sites)),
                None => one(),
            }
        };
        let (n, d_obs) = (spec.window, spec.obs);
        let Tape { gru, gru_mask, dense_in, dense_pre, dense_mask, h: state, acc_x, acc_h, .. } = tape;
        match spec.model {
            Model::Mlp => dense_in[0].copy_from_slice(&x[(n - 1) * d_obs..n * d_obs]),
            Model::Gru => {
                let (h, layers) = (spec.hidden, spec.layers);
                for s in state.iter_mut() {
                    s.fill(zero());
                }
                for t in 0..n {
                    for l in 0..layers {
                        let o = spec.gru_offsets(l);
                        let inp = o.input;
                        let (xs, rest) = gru[l * n + t].split_at_mut(inp);
                        let (hp, gates) = rest.split_at_mut(h);
                        if l == 0 {
                            xs.copy_from_slice(&x[t * d_obs..(t + 1) * d_obs]);
                        } else {
                            let ms = &mut gru_mask[(l - 1) * n + t];
                            for j in 0..h {
                                ms[j] = mask(spec.dropout_site_gru(l, t, j));
                                xs[j] = state[l - 1][j] * ms[j];
                            }
                        }
                        hp.copy_from_slice(&state[l]);
                        matvec_t(&self.wih_t[l], xs, acc_x);
                        matvec_t(&self.whh_t[l], hp, acc_h);
                        for i in 0..h {
                            let r = sigmoid(w[o.b_ih + i] + acc_x[i] + w[o.b_hh + i] + acc_h[i]);
                            let z = sigmoid(w[o.b_ih + h + i] + acc_x[h + i] + w[o.b_hh + h + i] + acc_h[h + i]);
                            let hn = w[o.b_hh + 2 * h + i] + acc_h[2 * h + i];
                            let nn = (w[o.b_ih + 2 * h + i] + acc_x[2 * h + i] + r * hn).tanh();
                            gates[i] = r;
                            gates[h + i] = z;
                            gates[2 * h + i] = nn;
                            gates[3 * h + i] = hn;
                            state[l][i] = (one::<T>() - z) * nn + z * hp[i];
                        }
                    }
                }
                dense_in[0].copy_from_slice(&state[layers - 1]);
            }
        }
        // dense head: ReLU (then dropout) between layers
        for (k, d) in spec.dense_offsets().iter().enumerate() {
            if k > 0 {
                let cur = &mut dense_in[k..];
                for j in 0..d.input {
                    let m = mask(spec.dropout_site_dense(k - 1, j));
                    let v = dense_pre[k - 1][j];
                    let relu = if v > zero() { v } else { zero() };
                    cur[0][j] = relu * m;
                    dense_mask[k - 1][j] = m;
                }
            }
            let out = &mut dense_pre[k];
            matvec_t(&self.dense_t[k], &dense_in[k], out);
            for (i, o) in out.iter_mut().enumerate() {
                *o = w[d.b + i] + *o;
            }
        }
        dense_pre.last().unwrap()
    }

    /// Add the gradient of one sample to `grad` (length P), given dL/dQ `dq` `[A]` and the tape
    /// of that sample's forward. Backpropagates through the dense head and through time over
    /// the GRU window.
    pub fn backward_sample(&self, tape: &mut Tape<T>, dq: &[T], grad: &mut [T]) {
        let spec = self.spec;
        let w = self.w;
        let dense = spec.dense_offsets();
        let Tape { gru, gru_mask, dense_in, dense_pre, dense_mask, dh, dx, dhp, d_ih, d_hh, dense_d, .. } = tape;
        // dense_d[k][..out] = dL/dpre_k
        let last = dense.len() - 1;
        dense_d[last][..dq.len()].copy_from_slice(dq);
        for k in (0..dense.len()).rev() {
            let d = dense[k];
            let x = &dense_in[k];
            let (lower, upper) = dense_d.split_at_mut(k);
            let dout = &upper[0][..d.out];
            // din = W^T dout, into the layer below's delta buffer (or dh of the top GRU layer)
            let din: &mut [T] = if k > 0 {
                &mut lower[k - 1][..d.input]
            } else if spec.model == Model::Gru {
                &mut dh[spec.layers - 1][..]
            } else {
                &mut dx[..0]
            };
            din.fill(zero());
            let dl = din.len();
            for i in 0..d.out {
                let g = dout[i];
                grad[d.b + i] += g;
                let row = d.w + i * d.input;
                for (gr, xj) in grad[row..row + d.input].iter_mut().zip(x) {
                    *gr += g * *xj;
                }
                for (dj, wj) in din.iter_mut().zip(&w[row..row + dl]) {
                    *dj += *wj * g;
                }
            }
            if k > 0 {
                // through dropout and ReLU of the previous layer's output
                let pre = &dense_pre[k - 1];
                let m = &dense_mask[k - 1];
                for j in 0..d.input {
                    din[j] = if pre[j] > zero() { din[j] * m[j] } else { zero() };
                }
            }
        }
        if spec.model == Model::Mlp {
            return;
        }
        // GRU, BPTT: time backwards, within a step from the top layer down. dh[l] holds
        // dL/dh(l, t) (from step t + 1, plus from the layer above at step t).
        let (n, h, layers) = (spec.window, spec.hidden, spec.layers);
        for d in dh.iter_mut().take(layers - 1) {
            d.fill(zero());
        }
        for t in (0..n).rev() {
            for l in (0..layers).rev() {
                let o = spec.gru_offsets(l);
                let inp = o.input;
                let rec = &gru[l * n + t];
                let (x, hp) = (&rec[..inp], &rec[inp..inp + h]);
                let b = inp + h;
                if l + 1 < layers {
                    let m = &gru_mask[l * n + t];
                    for j in 0..h {
                        dh[l][j] += dx[j] * m[j];
                    }
                }
                for i in 0..h {
                    let (r, z, nn, hn) = (rec[b + i], rec[b + h + i], rec[b + 2 * h + i], rec[b + 3 * h + i]);
                    let d = dh[l][i];
                    let dnn = d * (one::<T>() - z);
                    let dz = d * (hp[i] - nn);
                    dhp[i] = d * z;
                    let dan = dnn * (one::<T>() - nn * nn);
                    let dr = dan * hn;
                    d_ih[i] = dr * r * (one::<T>() - r);
                    d_ih[h + i] = dz * z * (one::<T>() - z);
                    d_ih[2 * h + i] = dan;
                    d_hh[i] = d_ih[i];
                    d_hh[h + i] = d_ih[h + i];
                    d_hh[2 * h + i] = dan * r;
                }
                let dxl = &mut dx[..inp];
                dxl.fill(zero());
                for row in 0..3 * h {
                    grad[o.b_ih + row] += d_ih[row];
                    grad[o.b_hh + row] += d_hh[row];
                    let (wi, wh) = (o.w_ih + row * inp, o.w_hh + row * h);
                    let (gi, gh) = (d_ih[row], d_hh[row]);
                    for (gr, xj) in grad[wi..wi + inp].iter_mut().zip(x) {
                        *gr += gi * *xj;
                    }
                    for (gr, hj) in grad[wh..wh + h].iter_mut().zip(hp) {
                        *gr += gh * *hj;
                    }
                    if l > 0 {
                        for (dj, wj) in dxl.iter_mut().zip(&w[wi..wi + inp]) {
                            *dj += *wj * gi;
                        }
                    }
                    for (dj, wj) in dhp.iter_mut().zip(&w[wh..wh + h]) {
                        *dj += *wj * gh;
                    }
                }
                dh[l].copy_from_slice(dhp);
            }
        }
    }
}

/// Q-values `[B, A]` of a batch of windows `x` [B, n, D]; `drop` = Some for a train-mode forward
/// (sample indices are positions in this batch).
pub fn forward<T: Real>(spec: &NetSpec, w: &[T], x: &[T], drop: Option<Dropout>) -> Vec<T> {
    let wl = spec.window_len();
    let a = spec.actions;
    let b = x.len() / wl;
    let net = Net::new(spec, w);
    if drop.is_none() {
        if let Some(q) = T::fast_forward(&net, x) {
            return q;
        }
    }
    let mut q = vec![zero::<T>(); b * a];
    q.par_chunks_mut(CHUNK * a).enumerate().for_each(|(c, qc)| {
        let mut tape = Tape::new(spec);
        for (k, qs) in qc.chunks_mut(a).enumerate() {
            let s = c * CHUNK + k;
            let sd = drop.map(|dropout| SampleDropout { dropout, sample: s });
            qs.copy_from_slice(net.forward_sample(&x[s * wl..(s + 1) * wl], sd, &mut tape));
        }
    });
    q
}

/// Eval-mode Q `[B, A]` of two nets (e.g. main and target) on the same windows `x` [B, n, D].
pub fn forward2<T: Real>(spec: &NetSpec, a: &[T], b: &[T], x: &[T]) -> (Vec<T>, Vec<T>) {
    let (na, nb) = (Net::new(spec, a), Net::new(spec, b));
    if let Some(q) = T::fast_forward2(&na, &nb, x) {
        return q;
    }
    (forward(spec, a, x, None), forward(spec, b, x, None))
}

/// Argmax with the first maximum winning (as `torch.argmax` on CPU and the WGSL kernels).
pub fn argmax<T: Real>(q: &[T]) -> usize {
    let mut best = 0;
    for (i, v) in q.iter().enumerate() {
        if *v > q[best] {
            best = i;
        }
    }
    best
}

/// Per-sample loss value and dL/dQ for one sample (the mean over the batch divides by `batch`).
pub fn loss_term<T: Real>(kind: super::LossKind, q_a: T, y: T, batch: usize) -> (T, T) {
    let d = q_a - y;
    let inv_b = one::<T>() / T::of(batch as f32);
    match kind {
        super::LossKind::Mse => (d * d, T::of(2.0) * d * inv_b),
        super::LossKind::Huber => {
            let ad = if d > zero() { d } else { -d };
            if ad < one() {
                (T::of(0.5) * d * d, d * inv_b)
            } else {
                let sign = if d > zero() { one::<T>() } else { -one::<T>() };
                (ad - T::of(0.5), sign * inv_b)
            }
        }
    }
}

/// Loss (mean over the batch) of Q_main(s, a) against the targets `y`, and its gradient
/// with respect to every parameter (length P). `s` [B, n, D], `actions` `[B]`, `y` `[B]`.
pub fn loss_and_grad<T: Real>(
    spec: &NetSpec,
    w: &[T],
    s: &[T],
    actions: &[u32],
    y: &[T],
    kind: super::LossKind,
    drop: Option<Dropout>,
) -> (T, Vec<T>) {
    let wl = spec.window_len();
    let b = actions.len();
    let p = spec.num_params();
    let net = Net::new(spec, w);
    let chunks: Vec<(T, Vec<T>)> = (0..b.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            if let Some(r) = T::fast_grad_chunk(&net, s, actions, y, kind, drop, c) {
                return r;
            }
            let mut g = vec![zero::<T>(); p];
            let mut loss = zero::<T>();
            let mut tape = Tape::new(spec);
            let mut dq = vec![zero::<T>(); spec.actions];
            for i in c * CHUNK..((c + 1) * CHUNK).min(b) {
                let sd = drop.map(|dropout| SampleDropout { dropout, sample: i });
                let a = actions[i] as usize;
                let q_a = net.forward_sample(&s[i * wl..(i + 1) * wl], sd, &mut tape)[a];
                let (l, dqa) = loss_term(kind, q_a, y[i], b);
                loss += l;
                dq.fill(zero());
                dq[a] = dqa;
                net.backward_sample(&mut tape, &dq, &mut g);
            }
            (loss, g)
        })
        .collect();
    let mut grad = vec![zero::<T>(); p];
    let mut loss = zero::<T>();
    for (l, g) in chunks {
        loss += l;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += *b;
        }
    }
    (loss / T::of(b as f32), grad)
}
