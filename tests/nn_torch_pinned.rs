//! The reference `gru` forward (nn::reference, in f64 and in f32) pinned against torch.nn.GRU
//! (torch 2.15.0, float64), numbers printed by scripts/torch_gru_reference.py: D = 3, H = 5,
//! L = 3, T = 4, B = 2, parameters w[i] = 0.5 sin(0.37 i + 0.1) in state_dict order, inputs
//! x[k] = cos(0.91 k + 0.3). The fast path is checked against the reference in
//! tests/nn_fast_vs_reference.rs.
#![allow(clippy::excessive_precision)] // the numbers exactly as the script printed them
mod common;
use gridnav::nn::shared::{Net, Real};
use gridnav::nn::{reference, NetSpec};

// last hidden state of the top layer [B, H]
const H_LAST: [f64; 10] = [
    -3.24175695843697709e-01,
    -7.36219793126252298e-01,
    -1.92246711305421453e-01,
    7.08514894213973401e-01,
    -2.83264939296686169e-01,
    -3.19543045342987719e-01,
    -7.36243004006221335e-01,
    -1.93574729071598173e-01,
    7.13486565073721879e-01,
    -2.85466875197183390e-01,
];
// Q-values [B, 8]
const Q: [f64; 16] = [
    -2.77718787641343945e-01,
    -4.63610958418665664e+00,
    -1.40679304176721143e+00,
    3.95455008738403802e+00,
    2.27780479035349703e+00,
    -3.18068169759106656e+00,
    -2.52403274269663402e+00,
    3.28677032748491271e+00,
    -2.72169101624727072e-01,
    -4.63077741522355701e+00,
    -1.41108667068758820e+00,
    3.94820650203271351e+00,
    2.28060411077553482e+00,
    -3.17367869834924354e+00,
    -2.52518242167753870e+00,
    3.27949650740970000e+00,
];

fn case() -> (NetSpec, Vec<f64>, Vec<f64>) {
    let spec = NetSpec::gru(3, 4, 3, 5);
    let w = (0..spec.num_params()).map(|i| 0.5 * (0.37 * i as f64 + 0.1).sin()).collect();
    let x = (0..2 * 4 * 3).map(|k| (0.91 * k as f64 + 0.3).cos()).collect();
    (spec, w, x)
}

/// The top layer's last hidden state of both samples: the head's input recorded in the tape.
fn h_last<T: Real>(spec: &NetSpec, w: &[T], x: &[T]) -> Vec<T> {
    let net = Net::new(spec, w);
    let mut tape = reference::Tape::new(spec);
    let mut h = Vec::new();
    for b in 0..2 {
        reference::forward_sample(&net, &x[b * 12..(b + 1) * 12], None, &mut tape);
        h.extend_from_slice(tape.dense_input(0));
    }
    h
}

#[test]
fn reference_gru_forward_matches_torch_in_f64_and_f32() {
    let (spec, w, x) = case();
    assert_eq!(spec.num_params(), 1414, "torch's parameter count");
    let q = reference::forward(&spec, &w, &x, None);
    common::assert_close("reference Q f64 vs torch", &q, &Q, 1e-12);
    common::assert_close("reference h_last f64 vs torch", &h_last(&spec, &w, &x), &H_LAST, 1e-12);
    let w32: Vec<f32> = w.iter().map(|v| *v as f32).collect();
    let x32: Vec<f32> = x.iter().map(|v| *v as f32).collect();
    let q32 = reference::forward(&spec, &w32, &x32, None);
    common::assert_close("reference Q f32 vs torch", &q32, &Q, 1e-5);
    common::assert_close("reference h_last f32 vs torch", &h_last(&spec, &w32, &x32), &H_LAST, 1e-5);
}
