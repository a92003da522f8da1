//! The CPU backend's backward pass against central finite differences in f64, for every
//! parameter of small random networks: both models, L = 1 and 3, MSE and Huber, with dropout.
//! Step 1e-5; the difference quotient is good to about 1e-6 relative there (a wrong term shows
//! as an error of order 1), so the bound is 1e-4 relative to max(|fd|, 1e-3 max|fd|).
mod common;
use gridnav::nn::{cpu, Batch, LossKind, NetSpec};

fn check(spec: &NetSpec, kind: LossKind, dropout: Option<cpu::Dropout>) {
    let b = 5;
    let batch = Batch::random(spec, b, 11);
    // larger weights than the default init, so that gates saturate a little and errors show
    let w: Vec<f64> = spec.init(3).iter().map(|x| *x as f64 * 2.0).collect();
    let s: Vec<f64> = batch.s.iter().map(|x| *x as f64).collect();
    let y: Vec<f64> = batch.r.iter().map(|x| *x as f64 * 3.0).collect();
    let loss = |w: &[f64]| cpu::loss_and_grad(spec, w, &s, &batch.a, &y, kind, dropout).0;
    let (_, grad) = cpu::loss_and_grad(spec, &w, &s, &batch.a, &y, kind, dropout);
    let eps = 1e-5;
    let mut fd = vec![0.0f64; w.len()];
    let mut wp = w.clone();
    for i in 0..w.len() {
        wp[i] = w[i] + eps;
        let lp = loss(&wp);
        wp[i] = w[i] - eps;
        let lm = loss(&wp);
        wp[i] = w[i];
        fd[i] = (lp - lm) / (2.0 * eps);
    }
    for t in spec.tensors() {
        let r = t.offset..t.offset + t.len();
        assert!(fd[r.clone()].iter().any(|g| *g != 0.0), "{:?} {}: zero gradient", spec.model, t.name);
        common::assert_close(&format!("{:?} L={} {kind:?} {}", spec.model, spec.layers, t.name), &grad[r.clone()], &fd[r], 1e-4);
    }
}

#[test]
fn gru_one_layer_matches_finite_differences() {
    check(&NetSpec::gru(3, 4, 1, 5), LossKind::Mse, None);
}

#[test]
fn gru_three_layers_matches_finite_differences() {
    check(&NetSpec::gru(3, 4, 3, 4), LossKind::Mse, None);
    check(&NetSpec::gru(3, 3, 3, 4), LossKind::Huber, None);
}

#[test]
fn gru_with_dropout_matches_finite_differences() {
    let spec = NetSpec::gru(3, 3, 3, 4).with_dropout(0.3);
    check(&spec, LossKind::Mse, Some(cpu::Dropout { p: 0.3, seed: 9, iteration: 2 }));
}

#[test]
fn mlp_matches_finite_differences() {
    check(&NetSpec::mlp(4, 3), LossKind::Mse, None);
    check(&NetSpec::mlp(4, 3), LossKind::Huber, None);
    let spec = NetSpec::mlp(4, 2).with_dropout(0.2);
    check(&spec, LossKind::Mse, Some(cpu::Dropout { p: 0.2, seed: 1, iteration: 0 }));
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let spec = NetSpec::paper();
    let batch = Batch::random(&spec, 300, 5);
    let w = spec.init(1);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| cpu::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse, None))
    };
    let (l1, g1) = run(1);
    let (l3, g3) = run(3);
    assert_eq!(l1.to_bits(), l3.to_bits());
    assert!(g1.iter().zip(&g3).all(|(a, b)| a.to_bits() == b.to_bits()));
}

/// The lane-wise f32 eval forward (used by `cpu::forward` in eval mode) against the per-sample
/// reference forward, batch sizes that leave partial groups and chunks.
#[test]
fn lane_forward_matches_the_per_sample_forward() {
    for spec in [NetSpec::paper(), NetSpec::gru(5, 3, 1, 32), NetSpec::gru(4, 1, 2, 3), NetSpec::mlp(11, 8)] {
        for b in [1usize, 13, 200] {
            let batch = Batch::random(&spec, b, 21);
            let w: Vec<f32> = spec.init(2).iter().map(|x| x * 3.0).collect();
            let q = cpu::forward(&spec, &w, &batch.s, None);
            let net = cpu::Net::new(&spec, &w);
            let mut tape = cpu::Tape::new(&spec);
            let wl = spec.window_len();
            let want: Vec<f32> = (0..b).flat_map(|i| net.forward_sample(&batch.s[i * wl..(i + 1) * wl], None, &mut tape).to_vec()).collect();
            common::assert_close(&format!("{:?} H{} L{} B{b}: lane forward", spec.model, spec.hidden, spec.layers), &q, &want, 1e-5);
        }
    }
}

/// The lane-wise f32 train pass (used by `cpu::loss_and_grad` for f32) against the per-sample
/// reference run in f64 on the same f32 inputs: loss and every gradient entry.
#[test]
fn lane_gradient_matches_the_per_sample_reference() {
    let cases = [
        (NetSpec::paper().with_dropout(0.2), Some(cpu::Dropout { p: 0.2, seed: 3, iteration: 1 })),
        (NetSpec::gru(5, 3, 1, 32), None),
        (NetSpec::mlp(11, 8).with_dropout(0.1), Some(cpu::Dropout { p: 0.1, seed: 5, iteration: 7 })),
    ];
    for (spec, drop) in cases {
        for b in [3usize, 77] {
            let batch = Batch::random(&spec, b, 31);
            let w = spec.init(6);
            let (l32, g32) = cpu::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Huber, drop);
            let w64: Vec<f64> = w.iter().map(|x| *x as f64).collect();
            let s64: Vec<f64> = batch.s.iter().map(|x| *x as f64).collect();
            let y64: Vec<f64> = batch.r.iter().map(|x| *x as f64).collect();
            let (l64, g64) = cpu::loss_and_grad(&spec, &w64, &s64, &batch.a, &y64, LossKind::Huber, drop);
            let name = format!("{:?} H{} L{} B{b}", spec.model, spec.hidden, spec.layers);
            common::assert_close(&format!("{name}: loss"), &[l32], &[l64], 1e-5);
            common::assert_close(&format!("{name}: gradient"), &g32, &g64, 1e-4);
        }
    }
}
