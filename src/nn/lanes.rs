//! The CPU backend's fast eval forward (no dropout): [`LANES`] samples at once, every value
//! a `[f32; LANES]` with one sample per lane, so that each step of the GRU and of the dense
//! head is a handful of wide vector operations, as the WGSL kernels run one sample per
//! invocation. Same equations and the same summation order as [`super::cpu::Net::forward_sample`];
//! only e^x differs (a polynomial, [`exp_lanes`], within a few ulp of libm), which the tests
//! bound at 1e-5 relative. `cpu::forward` uses it for f32 in eval mode (act, TD targets).

use super::cpu::Net;
use super::spec::Model;

/// Samples per group.
pub const LANES: usize = 8;
type V = [f32; LANES];
const ZERO: V = [0.0; LANES];

/// e^x lane by lane without a libm call (so that it vectorises): x = n ln2 + r with Cody-Waite
/// constants, Cephes' degree-6 polynomial for e^r, 2^n built in the exponent bits. x is clamped
/// to [-87, 88] (e^x is then 1.6e-38 .. 1.7e38).
#[inline(always)]
pub fn exp_lanes(x: &V) -> V {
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
        p = p * r + 5.000_000_1e-1;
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

/// tanh as the reference computes it: (1 - e) / (1 + e) with e = exp(-2|x|), sign restored.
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
pub struct Scratch {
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
    pub fn new(net: &Net<f32>) -> Self {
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

/// Q [count, A] of windows `x` [count, n, D] (count <= LANES; missing lanes compute on zeros),
/// written to `q`. Compiled twice: for the baseline target and with AVX2 (one 8-wide register
/// per value; chosen at run time). Both do the same operations in the same order (no fused
/// multiply-add), so their results are bit-identical.
pub fn forward_group(net: &Net<f32>, x: &[f32], count: usize, q: &mut [f32], s: &mut Scratch) {
    forward_group2(net, None, x, count, q, None, s)
}

/// As [`forward_group`] for two nets on the same windows (the main and target nets of a TD
/// target), loading the windows once.
pub fn forward_group2(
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
                        let mut pr = ZERO;
                        let mut pz = ZERO;
                        let mut hn = ZERO;
                        for k in 0..LANES {
                            pr[k] = w[o.b_ih + i] + ax[i][k] + w[o.b_hh + i] + ah[i][k];
                            pz[k] = w[o.b_ih + h + i] + ax[h + i][k] + w[o.b_hh + h + i] + ah[h + i][k];
                            hn[k] = w[o.b_hh + 2 * h + i] + ah[2 * h + i][k];
                        }
                        let r = sigmoid(&pr);
                        let z = sigmoid(&pz);
                        let mut pn = ZERO;
                        for k in 0..LANES {
                            pn[k] = w[o.b_ih + 2 * h + i] + ax[2 * h + i][k] + r[k] * hn[k];
                        }
                        let nn = tanh(&pn);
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
                v[k] = w[dl.b + i] + v[k];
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
