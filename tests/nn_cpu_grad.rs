//! The reference backward pass (nn::reference) against central finite differences in f64, for
//! every parameter of small random networks: both models, L = 1 and 3, MSE and Huber, with
//! dropout. Step 1e-5; the difference quotient is good to about 1e-6 relative there (a wrong
//! term shows as an error of order 1), so the bound is 1e-4 relative to max(|fd|, 0.1 max|fd|)
//! per tensor (common::assert_close). Also: results do not depend on the thread count.
mod common;
use gridnav::nn::{batched, cpu, reference, shared::Dropout, Batch, Loss, LossKind, NetSpec};

fn check(spec: &NetSpec, kind: LossKind, dropout: Option<Dropout>) {
    let b = 5;
    let batch = Batch::random(spec, b, 11);
    // larger weights than the default init, so that gates saturate a little and errors show
    let w: Vec<f64> = spec.init(3).iter().map(|x| *x as f64 * 2.0).collect();
    let s: Vec<f64> = batch.s.iter().map(|x| *x as f64).collect();
    let y: Vec<f64> = batch.r.iter().map(|x| *x as f64 * 3.0).collect();
    let loss = |w: &[f64]| reference::loss_and_grad(spec, w, &s, &batch.a, &y, kind.into(), dropout).0;
    let (_, grad) = reference::loss_and_grad(spec, &w, &s, &batch.a, &y, kind.into(), dropout);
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
    check(&spec, LossKind::Mse, Some(Dropout { p: 0.3, seed: 9, iteration: 2 }));
}

#[test]
fn mlp_matches_finite_differences() {
    check(&NetSpec::mlp(4, 3), LossKind::Mse, None);
    check(&NetSpec::mlp(4, 3), LossKind::Huber, None);
    let spec = NetSpec::mlp(4, 2).with_dropout(0.2);
    check(&spec, LossKind::Mse, Some(Dropout { p: 0.2, seed: 1, iteration: 0 }));
}

/// The batch-major path, the reference (both in f32) and the CPU backend's passes give
/// bit-identical losses and gradients on 1, 2 and 3 threads (B = 300: several chunks).
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let spec = NetSpec::paper().with_dropout(0.1);
    let drop = Some(Dropout { p: 0.1, seed: 4, iteration: 3 });
    let batch = Batch::random(&spec, 300, 5);
    let w = spec.init(1);
    type Pass = fn(&NetSpec, &[f32], &[f32], &[u32], &[f32], Loss, Option<Dropout>) -> (f32, Vec<f32>);
    let passes: [(&str, Pass); 3] =
        [("batched", batched::loss_and_grad), ("reference", reference::loss_and_grad::<f32>), ("cpu", cpu::loss_and_grad)];
    for (name, pass) in passes {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| pass(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse.into(), drop))
        };
        let (l1, g1) = run(1);
        for threads in [2, 3] {
            let (l, g) = run(threads);
            assert_eq!(l1.to_bits(), l.to_bits(), "{name}: loss {l1} on 1 thread, {l} on {threads}");
            for (i, (a, b)) in g1.iter().zip(&g).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "{name}: gradient {i}: {a} on 1 thread, {b} on {threads}");
            }
        }
    }
}
