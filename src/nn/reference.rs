//! The reference network: forward and backward (BPTT) of one sample at a time, plain and
//! generic over [`Real`], so that the finite-difference tests run the very same code in f64
//! and the torch-pinned test pins it in f64 and f32. The batch versions below run fixed chunks
//! of samples in parallel with a fixed-order reduction. The CPU backend runs the batch-major
//! form of the same equations ([`super::batched`], checked against this code by
//! tests/nn_fast_vs_reference.rs), not this code.
//!
//! GRU equations exactly as `torch.nn.GRU` (gate rows in the order reset, update, new):
//!
//! ```text
//! r  = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
//! z  = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
//! nn = tanh(W_in x + b_in + r * (W_hn h + b_hn))
//! h' = (1 - z) * nn + z * h
//! ```

use super::shared::{argmax, Dropout, Loss, LossGrad, Net, Real};
use super::spec::{Model, NetSpec};
use rayon::prelude::*;

/// Samples per parallel work item. Gradients are summed inside a chunk in sample order and the
/// chunk sums are added in chunk order, so results do not depend on the number of threads.
pub const CHUNK: usize = 64;

fn zero<T: Real>() -> T {
    T::of(0.0)
}
fn one<T: Real>() -> T {
    T::of(1.0)
}
fn sigmoid<T: Real>(x: T) -> T {
    one::<T>() / (one::<T>() + (-x).exp())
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

/// Q-values `[A]` of one window `x` [n, D] (row-major), kept in `tape`, which also records
/// what backward needs. With `drop`, that sample's dropout masks apply
/// (train mode).
pub fn forward_sample<'t, T: Real>(net: &Net<'_, T>, x: &[T], drop: Option<SampleDropout>, tape: &'t mut Tape<T>) -> &'t [T] {
    let spec = net.spec;
    let w = net.w;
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
                    matvec_t(&net.wih_t[l], xs, acc_x);
                    matvec_t(&net.whh_t[l], hp, acc_h);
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
        matvec_t(&net.dense_t[k], &dense_in[k], out);
        for (i, o) in out.iter_mut().enumerate() {
            *o = w[d.b + i] + *o;
        }
    }
    dense_pre.last().unwrap()
}

/// Add the gradient of one sample to `grad` (length P), given dL/dQ `dq` `[A]` and the tape
/// of that sample's forward. Backpropagates through the dense head and through time over
/// the GRU window.
pub fn backward_sample<T: Real>(net: &Net<'_, T>, tape: &mut Tape<T>, dq: &[T], grad: &mut [T]) {
    let spec = net.spec;
    let w = net.w;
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

/// Q-values `[B, A]` of a batch of windows `x` [B, n, D]; `drop` = Some for a train-mode forward
/// (sample indices are positions in this batch).
pub fn forward<T: Real>(spec: &NetSpec, w: &[T], x: &[T], drop: Option<Dropout>) -> Vec<T> {
    let wl = spec.window_len();
    let a = spec.actions;
    let b = x.len() / wl;
    let net = Net::new(spec, w);
    let mut q = vec![zero::<T>(); b * a];
    q.par_chunks_mut(CHUNK * a).enumerate().for_each(|(c, qc)| {
        let mut tape = Tape::new(spec);
        for (k, qs) in qc.chunks_mut(a).enumerate() {
            let s = c * CHUNK + k;
            let sd = drop.map(|dropout| SampleDropout { dropout, sample: s });
            qs.copy_from_slice(forward_sample(&net, &x[s * wl..(s + 1) * wl], sd, &mut tape));
        }
    });
    q
}

/// Loss (mean over the batch) of Q_main(s, a) against the targets `y`, and its gradient
/// with respect to every parameter (length P). `s` [B, n, D], `actions` `[B]`, `y` `[B]`.
pub fn loss_and_grad<T: Real>(
    spec: &NetSpec,
    w: &[T],
    s: &[T],
    actions: &[u32],
    y: &[T],
    loss_fn: Loss,
    drop: Option<Dropout>,
) -> (T, Vec<T>) {
    let out = weighted_loss_and_grad(spec, w, s, actions, y, &[], loss_fn, drop);
    (out.loss, out.grad)
}

/// [`loss_and_grad`] with importance weights `weight` [B] (prioritised replay; empty = 1 each):
/// the gradient is that of (1 / B) sum_i weight_i loss_i; the mean loss and the per-sample
/// losses [B] are unweighted.
#[allow(clippy::too_many_arguments)]
pub fn weighted_loss_and_grad<T: Real>(
    spec: &NetSpec,
    w: &[T],
    s: &[T],
    actions: &[u32],
    y: &[T],
    weight: &[T],
    loss_fn: Loss,
    drop: Option<Dropout>,
) -> LossGrad<T> {
    let wl = spec.window_len();
    let b = actions.len();
    let p = spec.num_params();
    let net = Net::new(spec, w);
    let chunks: Vec<(Vec<T>, Vec<T>)> = (0..b.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut g = vec![zero::<T>(); p];
            let mut losses = Vec::with_capacity(CHUNK);
            let mut tape = Tape::new(spec);
            let mut dq = vec![zero::<T>(); spec.actions];
            for i in c * CHUNK..((c + 1) * CHUNK).min(b) {
                let sd = drop.map(|dropout| SampleDropout { dropout, sample: i });
                let a = actions[i] as usize;
                let q = forward_sample(&net, &s[i * wl..(i + 1) * wl], sd, &mut tape);
                let q_max = q[argmax(q)];
                let (l, dqa) = loss_fn.term(q[a], q_max, y[i], b);
                losses.push(l);
                dq.fill(zero());
                dq[a] = weight.get(i).map_or(dqa, |&wi| dqa * wi);
                backward_sample(&net, &mut tape, &dq, &mut g);
            }
            (losses, g)
        })
        .collect();
    let mut grad = vec![zero::<T>(); p];
    let mut loss = zero::<T>();
    let mut per_sample = Vec::with_capacity(b);
    for (l, g) in chunks {
        // the chunk's sum first, as the chunk sums of the gradient
        let mut chunk_loss = zero::<T>();
        for v in l {
            chunk_loss += v;
            per_sample.push(v);
        }
        loss += chunk_loss;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += *b;
        }
    }
    LossGrad { loss: loss / T::of(b as f32), per_sample, grad }
}
