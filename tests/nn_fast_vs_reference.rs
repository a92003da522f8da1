//! The CPU backend's fast path, the batch-major passes (nn::batched), against the per-sample
//! reference (nn::reference) on the same random inputs, on nets that cover its layouts: several
//! chunks and a partial last chunk (B = 300 splits into chunks of 128 or 64), one-step windows
//! (no recurrent product), one layer, H = 64, the mlp; with and without dropout, MSE and Huber.
//!
//! Tolerances (common::assert_close, relative to max(|want|, 0.1 max|want|)): eval Q 1e-5 and
//! loss 1e-5, gradients 1e-4, the bounds the lane-wise path this one replaced was held to. The
//! reference runs in f64 here (the same generic code; its own rounding is ~1e-15), so each bound
//! holds the f32 batched path against the exact value of the same equations. (Against the f32
//! reference the difference would be the sum of both paths' f32 rounding: at H = 64 with 3x
//! weights the f32 reference alone is 1.3e-5 off the f64 value of Q, the batched path 6e-6.)
//! The batched path sums its matrix products in another order than the reference (with fused
//! multiply-adds where the CPU has them) and takes e^x from a polynomial; measured worst here:
//! Q 6.2e-6, loss 6.3e-7, gradients 4.6e-6. It has no optimiser of its own (the CPU backend's
//! Adam and SGD are nn::optim), so there is no optimiser step to compare.
mod common;
use common::assert_close;
use gridnav::nn::shared::Dropout;
use gridnav::nn::{batched, cpu, reference, Batch, Loss, LossKind, NetSpec};

fn name(spec: &NetSpec, b: usize) -> String {
    format!("{:?} n{} L{} H{} p{} B{b}", spec.model, spec.window, spec.layers, spec.hidden, spec.dropout)
}

fn dropout_of(spec: &NetSpec, seed: u32) -> Option<Dropout> {
    (spec.dropout > 0.0).then_some(Dropout { p: spec.dropout, seed, iteration: 2 })
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|x| *x as f64).collect()
}

fn batched_specs() -> Vec<NetSpec> {
    vec![
        NetSpec::paper(),
        NetSpec::gru(11, 8, 2, 32),
        NetSpec::gru(4, 1, 2, 3),
        NetSpec::gru(11, 4, 1, 32),
        NetSpec::gru(11, 3, 3, 64),
        NetSpec::mlp(11, 8),
    ]
}

/// Eval-mode Q of the batched forward (one net and two nets) against the reference forward,
/// weights 3x the default init (so that gates saturate a little).
#[test]
fn batched_forward_matches_the_reference() {
    for spec in batched_specs() {
        for b in [1usize, 13, 300] {
            let batch = Batch::random(&spec, b, 23);
            let w: Vec<f32> = spec.init(2).iter().map(|x| x * 3.0).collect();
            let want = reference::forward(&spec, &f64s(&w), &f64s(&batch.s), None);
            assert_close(&format!("{}: batched Q", name(&spec, b)), &batched::forward(&spec, &w, &batch.s, None), &want, 1e-5);
            let w2 = spec.init(4);
            let (qa, qb) = batched::forward2(&spec, &w, &w2, &batch.s);
            assert_close(&format!("{}: batched Q of net 1 of 2", name(&spec, b)), &qa, &want, 1e-5);
            let want2 = reference::forward(&spec, &f64s(&w2), &f64s(&batch.s), None);
            assert_close(&format!("{}: batched Q of net 2 of 2", name(&spec, b)), &qb, &want2, 1e-5);
        }
    }
}

/// Loss and every gradient entry of the batched train pass against the reference's, with and
/// without dropout, MSE and Huber.
#[test]
fn batched_gradient_matches_the_reference() {
    for base in batched_specs() {
        for p in [0.0, 0.2] {
            let spec = base.clone().with_dropout(p);
            let gap = |kind, action_gap| Loss { kind, action_gap };
            for (b, kind) in [
                (1usize, gap(LossKind::Mse, 0.0)),
                (77, gap(LossKind::Huber, 0.0)),
                (300, gap(LossKind::Mse, 0.0)),
                (130, gap(LossKind::Huber, 0.7)),
            ] {
                let batch = Batch::random(&spec, b, 33);
                let w = spec.init(6);
                let y: Vec<f32> = batch.r.iter().map(|r| 3.0 * r).collect();
                let drop = dropout_of(&spec, 5);
                let (lf, gf) = batched::loss_and_grad(&spec, &w, &batch.s, &batch.a, &y, kind, drop);
                let (lr, gr) = reference::loss_and_grad(&spec, &f64s(&w), &f64s(&batch.s), &batch.a, &f64s(&y), kind, drop);
                let what = format!("{} {kind:?} batched", name(&spec, b));
                assert_close(&format!("{what}: loss"), &[lf], &[lr], 1e-5);
                for t in spec.tensors() {
                    let r = t.offset..t.offset + t.len();
                    // (with a window of 1, h_prev is always 0 and W_hh gets no gradient)
                    if b > 1 && !(spec.window == 1 && t.name.starts_with("gru.weight_hh")) {
                        assert!(gr[r.clone()].iter().any(|g| *g != 0.0), "{what} {}: zero reference gradient", t.name);
                    }
                    assert_close(&format!("{what}: gradient {}", t.name), &gf[r.clone()], &gr[r], 1e-4);
                }
            }
        }
    }
}

/// The batched passes give bit-identical Q, loss and gradient on 1, 2 and 3 threads (B = 3000:
/// 24 or 47 chunks in 16 groups, so groups of one and of several chunks; B = 200: two chunks).
#[test]
fn batched_results_do_not_depend_on_the_thread_count() {
    for spec in [NetSpec::paper().with_dropout(0.1), NetSpec::gru(11, 4, 2, 64), NetSpec::mlp(11, 8).with_dropout(0.1)] {
        for b in [200usize, 3000] {
            let drop = dropout_of(&spec, 4);
            let batch = Batch::random(&spec, b, 5);
            let w = spec.init(1);
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| {
                    let (l, g) = batched::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse.into(), drop);
                    (l, g, batched::forward(&spec, &w, &batch.s, None))
                })
            };
            let (l1, g1, q1) = run(1);
            for threads in [2, 3] {
                let (l, g, q) = run(threads);
                let what = format!("{} on {threads} threads", name(&spec, b));
                assert_eq!(l1.to_bits(), l.to_bits(), "{what}: loss {l} against {l1} on 1 thread");
                for (i, (a, b)) in g1.iter().zip(&g).enumerate() {
                    assert_eq!(a.to_bits(), b.to_bits(), "{what}: gradient {i}: {b} against {a} on 1 thread");
                }
                for (i, (a, b)) in q1.iter().zip(&q).enumerate() {
                    assert_eq!(a.to_bits(), b.to_bits(), "{what}: Q {i}: {b} against {a} on 1 thread");
                }
            }
        }
    }
}

/// The train-mode forward (dropout on) of the batched path against the reference's.
#[test]
fn batched_train_forward_matches_the_reference() {
    for spec in [NetSpec::paper().with_dropout(0.2), NetSpec::gru(11, 4, 2, 64).with_dropout(0.1), NetSpec::mlp(11, 8).with_dropout(0.3)] {
        let b = 300;
        let batch = Batch::random(&spec, b, 24);
        let w = spec.init(5);
        let drop = dropout_of(&spec, 7);
        let want = reference::forward(&spec, &f64s(&w), &f64s(&batch.s), drop);
        assert_close(&format!("{}: batched train Q", name(&spec, b)), &batched::forward(&spec, &w, &batch.s, drop), &want, 1e-5);
    }
}

/// The CPU backend's passes are the batched ones, bit for bit.
#[test]
fn cpu_backend_runs_the_batched_passes() {
    for spec in [NetSpec::paper(), NetSpec::gru(11, 2, 2, 48)] {
        let batch = Batch::random(&spec, 100, 41);
        let (w, w2) = (spec.init(8), spec.init(9));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let got = cpu::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse.into(), None);
        let want = batched::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse.into(), None);
        assert_eq!(got.0.to_bits(), want.0.to_bits(), "{}: loss", name(&spec, 100));
        assert_eq!(bits(&got.1), bits(&want.1), "{}: gradient", name(&spec, 100));
        assert_eq!(
            bits(&cpu::forward(&spec, &w, &batch.s, None)),
            bits(&batched::forward(&spec, &w, &batch.s, None)),
            "{}: Q",
            name(&spec, 100)
        );
        let (qa, qb) = cpu::forward2(&spec, &w, &w2, &batch.s);
        let (ra, rb) = batched::forward2(&spec, &w, &w2, &batch.s);
        assert_eq!((bits(&qa), bits(&qb)), (bits(&ra), bits(&rb)), "{}: Q of two nets", name(&spec, 100));
    }
}

/// Advantage learning is the plain loss against targets shifted by the net's own action gaps:
/// the reference with action_gap 0.5 equals the reference without it against
/// y - 0.5 (max_b Q(s, b) - Q(s, a)) from a separate forward (loss and every gradient entry), on
/// a GRU and an mlp, MSE and Huber, and the shift is not nothing (random actions are mostly not
/// the greedy ones).
#[test]
fn advantage_learning_is_the_loss_against_gap_shifted_targets() {
    for spec in [NetSpec::paper(), NetSpec::mlp(11, 8)] {
        for kind in [LossKind::Mse, LossKind::Huber] {
            let b = 90;
            let batch = Batch::random(&spec, b, 21);
            let (w, s) = (f64s(&spec.init(2)), f64s(&batch.s));
            let q = reference::forward(&spec, &w, &s, None);
            let na = spec.actions;
            // targets near Q(s, a), so that residuals and action gaps are of one size
            let y: Vec<f64> = (0..b).map(|i| q[i * na + batch.a[i] as usize] + 0.01 * batch.r[i] as f64).collect();
            let gaps: Vec<f64> = (0..b)
                .map(|i| {
                    let row = &q[i * na..(i + 1) * na];
                    row.iter().cloned().fold(f64::MIN, f64::max) - row[batch.a[i] as usize]
                })
                .collect();
            assert!(gaps.iter().filter(|g| **g > 1e-3).count() > b / 2, "{gaps:?}");
            let shifted: Vec<f64> = y.iter().zip(&gaps).map(|(y, g)| y - 0.5 * g).collect();
            let with = reference::loss_and_grad(&spec, &w, &s, &batch.a, &y, Loss { kind, action_gap: 0.5 }, None);
            let plain = reference::loss_and_grad(&spec, &w, &s, &batch.a, &shifted, kind.into(), None);
            let what = format!("{:?} {kind:?}", spec.model);
            assert_close(&format!("{what}: loss"), &[with.0], &[plain.0], 1e-12);
            assert_close(&format!("{what}: gradient"), &with.1, &plain.1, 1e-12);
            let unshifted = reference::loss_and_grad(&spec, &w, &s, &batch.a, &y, kind.into(), None);
            assert!(
                (unshifted.0 - with.0).abs() > 0.1 * unshifted.0.abs(),
                "{what}: the gap term changes the loss: {} against {}",
                with.0,
                unshifted.0
            );
        }
    }
}

/// Importance weights (prioritised replay), brute force: the reference's weighted gradient is
/// (1 / B) sum_i w_i grad_i with grad_i the unweighted gradient of sample i alone (a batch of
/// one), its per-sample losses are those single-sample losses and its mean loss their
/// unweighted mean; the batched path's weighted gradient and per-sample losses equal the
/// reference's (f64) at the usual bounds, also with dropout. GRU with Huber, mlp with MSE,
/// B = 150 (a partial chunk); weights in [0, 1) with some exactly 0.
#[test]
fn importance_weights_scale_each_samples_gradient() {
    for (spec, kind) in [(NetSpec::paper(), LossKind::Huber), (NetSpec::mlp(11, 8), LossKind::Mse)] {
        let b = 150;
        let batch = Batch::random(&spec, b, 33);
        let w32 = spec.init(4);
        let (w, s) = (f64s(&w32), f64s(&batch.s));
        let y: Vec<f64> = batch.r.iter().map(|r| *r as f64).collect();
        let weight: Vec<f32> = (0..b).map(|i| ((i * 13) % 10) as f32 / 10.0).collect();
        let what = format!("{:?} {kind:?}", spec.model);
        let got = reference::weighted_loss_and_grad(&spec, &w, &s, &batch.a, &y, &f64s(&weight), kind.into(), None);
        let wl = spec.window_len();
        let (mut want, mut losses) = (vec![0.0f64; spec.num_params()], Vec::new());
        for i in 0..b {
            let (l, g) = reference::loss_and_grad(&spec, &w, &s[i * wl..(i + 1) * wl], &batch.a[i..=i], &y[i..=i], kind.into(), None);
            losses.push(l);
            for (acc, g) in want.iter_mut().zip(&g) {
                *acc += weight[i] as f64 * g / b as f64;
            }
        }
        assert_close(&format!("{what}: weighted gradient"), &got.grad, &want, 1e-10);
        assert_close(&format!("{what}: per-sample losses"), &got.per_sample, &losses, 1e-12);
        let mean = losses.iter().sum::<f64>() / b as f64;
        assert_close(&format!("{what}: mean loss"), &[got.loss], &[mean], 1e-12);
        for spec in [spec.clone(), spec.clone().with_dropout(0.1)] {
            let drop = dropout_of(&spec, 9);
            let want = reference::weighted_loss_and_grad(&spec, &w, &s, &batch.a, &y, &f64s(&weight), kind.into(), drop);
            let fast = batched::weighted_loss_and_grad(&spec, &w32, &batch.s, &batch.a, &batch.r, &weight, kind.into(), drop);
            let what = format!("{what} p{}", spec.dropout);
            assert_close(&format!("{what}: batched weighted gradient"), &fast.grad, &want.grad, 1e-4);
            assert_close(&format!("{what}: batched per-sample losses"), &fast.per_sample, &want.per_sample, 1e-5);
            assert_close(&format!("{what}: batched mean loss"), &[fast.loss], &[want.loss], 1e-5);
        }
    }
}
