//! What the reference network code ([`super::reference`]) and the batch-major path
//! ([`super::batched`]) both use, so that neither imports the other: the float trait, the weights
//! with their matrices transposed once, dropout masks, the loss kind and the loss of one sample,
//! argmax. Plain data and pure functions, no network passes.

use super::spec::{Model, NetSpec};
use crate::hash;
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// The float type the reference runs in (f32 for the backend, f64 for the tests).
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
    fn exp(self) -> Self;
    fn tanh(self) -> Self;
}

impl Real for f32 {
    fn of(x: f32) -> Self {
        x
    }
    fn exp(self) -> Self {
        f32::exp(self)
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

impl Real for f64 {
    fn of(x: f32) -> Self {
        x as f64
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
}

/// e^x without a libm call, so that loops over it vectorise: x = n ln2 + r with Cody-Waite
/// constants, Cephes' degree-6 polynomial for e^r, 2^n built in the exponent bits. x is clamped
/// to [-87, 88] (e^x is then 1.6e-38 .. 1.7e38); within a few ulp of libm's expf. Used by the
/// batch-major path ([`super::batched`]), not by the reference.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    let magic = 12582912.0f32; // 1.5 * 2^23: adding it rounds to an integer kept in the low bits
    let xc = x.clamp(-87.0, 88.0);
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
    e * f32::from_bits(ni.wrapping_add(127) << 23)
}

/// A network ready to run: the flat parameters and every weight matrix transposed once (so
/// that one step's matrix-vector products run over contiguous rows).
pub struct Net<'a, T> {
    pub spec: &'a NetSpec,
    pub w: &'a [T],
    /// Per GRU layer: W_ih^T `[in, 3H]` and W_hh^T `[H, 3H]`.
    pub wih_t: Vec<Vec<T>>,
    pub whh_t: Vec<Vec<T>>,
    /// Per dense layer: W^T `[in, out]`.
    pub dense_t: Vec<Vec<T>>,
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
}

/// W `[rows, cols]` (row-major at `w[off..]`) transposed to `[cols, rows]`.
fn transpose<T: Real>(w: &[T], off: usize, rows: usize, cols: usize) -> Vec<T> {
    let mut t = vec![T::of(0.0); rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            t[j * rows + i] = w[off + i * cols + j];
        }
    }
    t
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

/// Which regression loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    /// Mean squared error (the paper).
    #[default]
    Mse,
    /// Huber with delta 1 (`torch.nn.functional.smooth_l1_loss`).
    Huber,
}

impl LossKind {
    /// 0 = mse, 1 = huber (the code the WGSL kernels take).
    pub fn code(self) -> u32 {
        match self {
            LossKind::Mse => 0,
            LossKind::Huber => 1,
        }
    }
}

/// The regression loss of an update: its kind and the advantage-learning coefficient.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Loss {
    pub kind: LossKind,
    /// Advantage learning (Bellemare et al. 2016, "Increasing the action gap"): the target of a
    /// sample (s, a) is y - action_gap * (max_b Q(s, b) - Q(s, a)), with the main net's Q(s, .)
    /// of the same train forward, not differentiated; 0 = the plain double-DQN target. The
    /// greedy action's target is unchanged; the others' gaps grow by 1 / (1 - action_gap).
    pub action_gap: f32,
}

impl From<LossKind> for Loss {
    fn from(kind: LossKind) -> Loss {
        Loss { kind, action_gap: 0.0 }
    }
}

impl Loss {
    /// Loss value and dL/dQ(s, a) of one sample with Q(s, a) = `q_a`, max_b Q(s, b) = `q_max` and
    /// TD target `y`, for the mean over a batch of `batch` samples ([`loss_term`] against the
    /// advantage-learning target).
    pub fn term<T: Real>(self, q_a: T, q_max: T, y: T, batch: usize) -> (T, T) {
        loss_term(self.kind, q_a, y - T::of(self.action_gap) * (q_max - q_a), batch)
    }

    /// |d|, the absolute error against the (advantage-learning) target, of a sample whose loss
    /// value is `l` (the inverse of [`loss_term`]'s loss on d >= 0): the priority of prioritised
    /// replay.
    pub fn td_error_of(self, l: f32) -> f32 {
        let l = l.max(0.0);
        match self.kind {
            LossKind::Mse => l.sqrt(),
            LossKind::Huber if l < 0.5 => (2.0 * l).sqrt(),
            LossKind::Huber => l + 0.5,
        }
    }
}

/// What a weighted loss pass returns: the mean loss over the batch and the per-sample losses
/// `[B]` (both unweighted), and the gradient of the importance-weighted mean (length P).
#[derive(Clone, Debug, PartialEq)]
pub struct LossGrad<T> {
    pub loss: T,
    pub per_sample: Vec<T>,
    pub grad: Vec<T>,
}

/// Loss value of one sample with Q(s, a) = `q_a` and target `y`, and its dL/dQ(s, a) for the
/// mean over a batch of `batch` samples (the loss values are summed, then divided by `batch`).
pub fn loss_term<T: Real>(kind: LossKind, q_a: T, y: T, batch: usize) -> (T, T) {
    let d = q_a - y;
    let inv_b = T::of(1.0) / T::of(batch as f32);
    match kind {
        LossKind::Mse => (d * d, T::of(2.0) * d * inv_b),
        LossKind::Huber => {
            let ad = if d > T::of(0.0) { d } else { -d };
            if ad < T::of(1.0) {
                (T::of(0.5) * d * d, d * inv_b)
            } else {
                let sign = if d > T::of(0.0) { T::of(1.0) } else { -T::of(1.0) };
                (ad - T::of(0.5), sign * inv_b)
            }
        }
    }
}

/// Argmax with the first maximum winning (as `torch.argmax` on CPU and the WGSL kernels).
pub fn argmax<T: PartialOrd>(q: &[T]) -> usize {
    let mut best = 0;
    for (i, v) in q.iter().enumerate() {
        if *v > q[best] {
            best = i;
        }
    }
    best
}
