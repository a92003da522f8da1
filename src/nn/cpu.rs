//! The native CPU backend's network: forward and backward (BPTT) of one sample, and the
//! batched versions, parallel over fixed chunks of samples with a fixed-order reduction.
//! This is also the reference the WGSL kernels are checked against.
//!
//! Everything is generic over [`Real`] so that the finite-difference tests can run the very
//! same code in f64; the backend itself runs in f32.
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
    fn tanh(self) -> Self {
        f32::tanh(self)
    }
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

/// What the backward pass of one sample needs from its forward pass.
#[derive(Clone, Debug)]
pub struct Tape<T> {
    /// Per GRU layer l and step t (index l * n + t): [x (in_l), h_prev, r, z, nn, hn] with
    /// hn = W_hn h_prev + b_hn; x is the layer input after dropout.
    gru: Vec<Vec<T>>,
    /// Dropout multipliers of the inputs of layer l >= 1 at step t (index (l - 1) * n + t).
    gru_mask: Vec<Vec<T>>,
    /// Input of each dense layer (after ReLU and dropout for k >= 1).
    dense_in: Vec<Vec<T>>,
    /// Pre-activation output of each dense layer.
    dense_pre: Vec<Vec<T>>,
    /// Dropout multipliers of the input of dense layer k >= 1 (index k - 1).
    dense_mask: Vec<Vec<T>>,
}

impl<T: Real> Tape<T> {
    /// The input of dense layer `k` recorded by the last forward.
    pub fn dense_input(&self, k: usize) -> &[T] {
        &self.dense_in[k]
    }

    pub fn new(spec: &NetSpec) -> Self {
        let (n, h) = (spec.window, spec.hidden);
        let (gru, gru_mask) = if spec.model == Model::Gru {
            let gru = (0..spec.layers * n).map(|i| vec![zero(); spec.gru_input(i / n) + 5 * h]).collect();
            let mask = (0..(spec.layers - 1) * n).map(|_| vec![one(); h]).collect();
            (gru, mask)
        } else {
            (Vec::new(), Vec::new())
        };
        let shapes = spec.dense_shapes();
        Tape {
            gru,
            gru_mask,
            dense_in: shapes.iter().map(|&(_, i)| vec![zero(); i]).collect(),
            dense_pre: shapes.iter().map(|&(o, _)| vec![zero(); o]).collect(),
            dense_mask: shapes.iter().skip(1).map(|&(_, i)| vec![one(); i]).collect(),
        }
    }
}

fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut s = zero();
    for (x, y) in a.iter().zip(b) {
        s += *x * *y;
    }
    s
}

/// Q-values [A] of one window `x` [n, D] (row-major). With `drop`, the dropout masks of that
/// sample are applied (train mode). The tape, when given, records what backward needs.
pub fn forward_sample<T: Real>(
    spec: &NetSpec,
    w: &[T],
    x: &[T],
    drop: Option<SampleDropout>,
    mut tape: Option<&mut Tape<T>>,
) -> Vec<T> {
    let sites = spec.dropout_sites();
    let mask = |site: usize| -> T {
        match drop {
            Some(d) => T::of(d.dropout.scale(d.sample, site, sites)),
            None => one(),
        }
    };
    let (n, d_obs) = (spec.window, spec.obs);
    // input of the first dense layer
    let head_in: Vec<T> = match spec.model {
        Model::Mlp => x[(n - 1) * d_obs..n * d_obs].to_vec(),
        Model::Gru => {
            let (h, layers) = (spec.hidden, spec.layers);
            let mut state = vec![vec![zero::<T>(); h]; layers];
            for t in 0..n {
                let mut input: Vec<T> = x[t * d_obs..(t + 1) * d_obs].to_vec();
                for l in 0..layers {
                    if l > 0 {
                        for (j, v) in input.iter_mut().enumerate() {
                            let m = mask(spec.dropout_site_gru(l, t, j));
                            *v = *v * m;
                            if let Some(tp) = tape.as_deref_mut() {
                                tp.gru_mask[(l - 1) * n + t][j] = m;
                            }
                        }
                    }
                    let o = spec.gru_offsets(l);
                    let inp = o.input;
                    let hp = &state[l];
                    let mut hnew = vec![zero::<T>(); h];
                    let mut rec: Option<&mut Vec<T>> = tape.as_deref_mut().map(|tp| &mut tp.gru[l * n + t]);
                    if let Some(r) = rec.as_deref_mut() {
                        r[..inp].copy_from_slice(&input);
                        r[inp..inp + h].copy_from_slice(hp);
                    }
                    for i in 0..h {
                        let row = |base: usize, g: usize, len: usize| &w[base + (g * h + i) * len..base + (g * h + i + 1) * len];
                        let ar = w[o.b_ih + i] + dot(row(o.w_ih, 0, inp), &input) + w[o.b_hh + i] + dot(row(o.w_hh, 0, h), hp);
                        let az = w[o.b_ih + h + i] + dot(row(o.w_ih, 1, inp), &input) + w[o.b_hh + h + i] + dot(row(o.w_hh, 1, h), hp);
                        let an = w[o.b_ih + 2 * h + i] + dot(row(o.w_ih, 2, inp), &input);
                        let hn = w[o.b_hh + 2 * h + i] + dot(row(o.w_hh, 2, h), hp);
                        let r = sigmoid(ar);
                        let z = sigmoid(az);
                        let nn = (an + r * hn).tanh();
                        hnew[i] = (one::<T>() - z) * nn + z * hp[i];
                        if let Some(rc) = rec.as_deref_mut() {
                            let b = inp + h;
                            rc[b + i] = r;
                            rc[b + h + i] = z;
                            rc[b + 2 * h + i] = nn;
                            rc[b + 3 * h + i] = hn;
                        }
                    }
                    state[l] = hnew;
                    input = state[l].clone();
                }
            }
            state[layers - 1].clone()
        }
    };
    // dense head: ReLU (then dropout) between layers
    let dense = spec.dense_offsets();
    let mut a = head_in;
    for (k, d) in dense.iter().enumerate() {
        if k > 0 {
            for (j, v) in a.iter_mut().enumerate() {
                let m = mask(spec.dropout_site_dense(k - 1, j));
                let relu = if *v > zero() { *v } else { zero() };
                *v = relu * m;
                if let Some(tp) = tape.as_deref_mut() {
                    tp.dense_mask[k - 1][j] = m;
                }
            }
        }
        let mut out = vec![zero::<T>(); d.out];
        for (i, o) in out.iter_mut().enumerate() {
            *o = w[d.b + i] + dot(&w[d.w + i * d.input..d.w + (i + 1) * d.input], &a);
        }
        if let Some(tp) = tape.as_deref_mut() {
            tp.dense_in[k].copy_from_slice(&a);
            tp.dense_pre[k].copy_from_slice(&out);
        }
        a = out;
    }
    a
}

/// Add the gradient of one sample to `grad` (length P), given dL/dQ `dq` [A] and the sample's
/// tape. Backpropagates through the dense head and through time over the GRU window.
pub fn backward_sample<T: Real>(spec: &NetSpec, w: &[T], tape: &Tape<T>, dq: &[T], grad: &mut [T]) {
    let dense = spec.dense_offsets();
    let mut dout: Vec<T> = dq.to_vec();
    let mut din: Vec<T> = Vec::new();
    for k in (0..dense.len()).rev() {
        let d = dense[k];
        let x = &tape.dense_in[k];
        din = vec![zero(); d.input];
        for i in 0..d.out {
            let g = dout[i];
            grad[d.b + i] += g;
            let row = d.w + i * d.input;
            for j in 0..d.input {
                grad[row + j] += g * x[j];
                din[j] += w[row + j] * g;
            }
        }
        if k > 0 {
            // through dropout and ReLU of the previous layer's output
            let pre = &tape.dense_pre[k - 1];
            let m = &tape.dense_mask[k - 1];
            dout = (0..d.input).map(|j| if pre[j] > zero() { din[j] * m[j] } else { zero() }).collect();
        }
    }
    if spec.model == Model::Mlp {
        return;
    }
    // GRU, BPTT: time backwards, within a step from the top layer down
    let (n, h, layers) = (spec.window, spec.hidden, spec.layers);
    let mut dh_next: Vec<Vec<T>> = vec![vec![zero(); h]; layers]; // dL/dh(l, t) from step t+1
    dh_next[layers - 1] = din; // dL/d(last h of the top layer)
    for t in (0..n).rev() {
        let mut dx_above: Vec<T> = Vec::new();
        for l in (0..layers).rev() {
            let o = spec.gru_offsets(l);
            let inp = o.input;
            let rec = &tape.gru[l * n + t];
            let (x, hp) = (&rec[..inp], &rec[inp..inp + h]);
            let b = inp + h;
            let mut dh = dh_next[l].clone();
            if l + 1 < layers {
                let m = &tape.gru_mask[l * n + t];
                for j in 0..h {
                    dh[j] += dx_above[j] * m[j];
                }
            }
            let mut dx = vec![zero::<T>(); inp];
            let mut dhp = vec![zero::<T>(); h];
            for i in 0..h {
                let (r, z, nn, hn) = (rec[b + i], rec[b + h + i], rec[b + 2 * h + i], rec[b + 3 * h + i]);
                let dnn = dh[i] * (one::<T>() - z);
                let dz = dh[i] * (hp[i] - nn);
                dhp[i] += dh[i] * z;
                let dan = dnn * (one::<T>() - nn * nn);
                let dr = dan * hn;
                let dhn = dan * r;
                let dar = dr * r * (one::<T>() - r);
                let daz = dz * z * (one::<T>() - z);
                let d_ih = [dar, daz, dan];
                let d_hh = [dar, daz, dhn];
                for g in 0..3 {
                    let row = g * h + i;
                    grad[o.b_ih + row] += d_ih[g];
                    grad[o.b_hh + row] += d_hh[g];
                    let (wi, wh) = (o.w_ih + row * inp, o.w_hh + row * h);
                    for j in 0..inp {
                        grad[wi + j] += d_ih[g] * x[j];
                        dx[j] += w[wi + j] * d_ih[g];
                    }
                    for j in 0..h {
                        grad[wh + j] += d_hh[g] * hp[j];
                        dhp[j] += w[wh + j] * d_hh[g];
                    }
                }
            }
            dh_next[l] = dhp;
            dx_above = dx;
        }
    }
}

/// Q-values [B, A] of a batch of windows `x` [B, n, D]; `drop` = Some for a train-mode forward
/// (sample indices are positions in this batch).
pub fn forward<T: Real>(spec: &NetSpec, w: &[T], x: &[T], drop: Option<Dropout>) -> Vec<T> {
    let wl = spec.window_len();
    let a = spec.actions;
    let b = x.len() / wl;
    let mut q = vec![zero::<T>(); b * a];
    q.par_chunks_mut(CHUNK * a).enumerate().for_each(|(c, qc)| {
        for (k, qs) in qc.chunks_mut(a).enumerate() {
            let s = c * CHUNK + k;
            let sd = drop.map(|dropout| SampleDropout { dropout, sample: s });
            qs.copy_from_slice(&forward_sample(spec, w, &x[s * wl..(s + 1) * wl], sd, None));
        }
    });
    q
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
/// with respect to every parameter (length P). `s` [B, n, D], `actions` [B], `y` [B].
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
    let chunks: Vec<(T, Vec<T>)> = (0..b.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut g = vec![zero::<T>(); p];
            let mut loss = zero::<T>();
            let mut tape = Tape::new(spec);
            for i in c * CHUNK..((c + 1) * CHUNK).min(b) {
                let sd = drop.map(|dropout| SampleDropout { dropout, sample: i });
                let q = forward_sample(spec, w, &s[i * wl..(i + 1) * wl], sd, Some(&mut tape));
                let a = actions[i] as usize;
                let (l, dqa) = loss_term(kind, q[a], y[i], b);
                loss += l;
                let mut dq = vec![zero::<T>(); spec.actions];
                dq[a] = dqa;
                backward_sample(spec, w, &tape, &dq, &mut g);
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
