//! The CPU backend's fast lane-wise path (nn::fast) against the per-sample reference
//! (nn::reference), both in f32, on the same random inputs: batch sizes that leave partial lane
//! groups and several chunks (B up to 300), the paper net, a wider GRU (H = 32, L = 2), a tiny
//! odd-sized one and the mlp, with and without dropout, MSE and Huber.
//!
//! Tolerances (common::assert_close, relative to max(|want|, 0.1 max|want|)): eval Q 1e-5 and
//! loss 1e-5, gradients 1e-4, the bounds the lane-wise code was checked with when it was added.
//! The forward sums run in the same order and only e^x differs (by a few ulp), which the GRU
//! carries through its n steps: Q agrees within 3e-6 here. A gradient entry is a sum of B
//! per-sample terms, each through BPTT, taken in another order (per lane, then over lanes),
//! which in f32 leaves up to 2e-5 here. The fast path has no optimiser of its own (the CPU backend's Adam and SGD are
//! nn::optim, shared with nothing else), so there is no optimiser step to compare here.
mod common;
use common::assert_close;
use gridnav::nn::shared::Dropout;
use gridnav::nn::{cpu, fast, reference, Batch, LossKind, NetSpec};

fn name(spec: &NetSpec, b: usize) -> String {
    format!("{:?} n{} L{} H{} p{} B{b}", spec.model, spec.window, spec.layers, spec.hidden, spec.dropout)
}

fn dropout_of(spec: &NetSpec, seed: u32) -> Option<Dropout> {
    (spec.dropout > 0.0).then_some(Dropout { p: spec.dropout, seed, iteration: 2 })
}

/// Eval-mode Q of the fast forward against the reference forward, weights 3x the default init
/// (so that gates saturate a little).
#[test]
fn fast_forward_matches_the_reference() {
    for spec in [NetSpec::paper(), NetSpec::gru(11, 8, 2, 32), NetSpec::gru(4, 1, 2, 3), NetSpec::mlp(11, 8)] {
        for b in [1usize, 13, 300] {
            let batch = Batch::random(&spec, b, 21);
            let w: Vec<f32> = spec.init(2).iter().map(|x| x * 3.0).collect();
            let want = reference::forward(&spec, &w, &batch.s, None);
            assert_close(&format!("{}: Q", name(&spec, b)), &fast::forward(&spec, &w, &batch.s), &want, 1e-5);
        }
    }
}

/// The two-net forward of the TD target (main and target on the same windows) against the
/// reference forward of each net.
#[test]
fn fast_forward_of_two_nets_matches_the_reference() {
    for spec in [NetSpec::paper(), NetSpec::gru(11, 8, 2, 32), NetSpec::mlp(11, 8)] {
        let b = 300;
        let batch = Batch::random(&spec, b, 22);
        let (main, target) = (spec.init(3), spec.init(4));
        let (qm, qt) = fast::forward2(&spec, &main, &target, &batch.s2);
        assert_close(&format!("{}: Q main", name(&spec, b)), &qm, &reference::forward(&spec, &main, &batch.s2, None), 1e-5);
        assert_close(&format!("{}: Q target", name(&spec, b)), &qt, &reference::forward(&spec, &target, &batch.s2, None), 1e-5);
    }
}

/// Loss and every gradient entry of the fast train pass against the reference's.
#[test]
fn fast_gradient_matches_the_reference() {
    let specs = [
        NetSpec::paper(),
        NetSpec::paper().with_dropout(0.2),
        NetSpec::gru(11, 8, 2, 32).with_dropout(0.1),
        NetSpec::mlp(11, 8).with_dropout(0.1),
    ];
    for spec in specs {
        assert!(fast::lane_gradients_fit(&spec), "{}: the CPU backend would not run the fast path", name(&spec, 0));
        for (b, kind) in [(77usize, LossKind::Huber), (300, LossKind::Mse), (300, LossKind::Huber)] {
            let batch = Batch::random(&spec, b, 31);
            let w = spec.init(6);
            // targets spread around Q, so that Huber sees both of its branches
            let y: Vec<f32> = batch.r.iter().map(|r| 3.0 * r).collect();
            let drop = dropout_of(&spec, 5);
            let (lf, gf) = fast::loss_and_grad(&spec, &w, &batch.s, &batch.a, &y, kind, drop);
            let (lr, gr) = reference::loss_and_grad(&spec, &w, &batch.s, &batch.a, &y, kind, drop);
            let what = format!("{} {kind:?}", name(&spec, b));
            assert_close(&format!("{what}: loss"), &[lf], &[lr], 1e-5);
            for t in spec.tensors() {
                let r = t.offset..t.offset + t.len();
                assert!(gr[r.clone()].iter().any(|g| *g != 0.0), "{what} {}: zero reference gradient", t.name);
                assert_close(&format!("{what}: gradient {}", t.name), &gf[r.clone()], &gr[r], 1e-4);
            }
        }
    }
}

/// The CPU backend runs the fast train pass where the per-lane gradients fit in cache and the
/// reference elsewhere: its results are bit-identical to the one it picked.
#[test]
fn cpu_backend_picks_fast_or_reference_by_size() {
    let small = NetSpec::paper();
    let large = NetSpec::gru(11, 2, 2, 48);
    assert!(fast::lane_gradients_fit(&small));
    assert!(!fast::lane_gradients_fit(&large), "{} params: pick a larger net", large.num_params());
    for (spec, fast_path) in [(small, true), (large, false)] {
        let batch = Batch::random(&spec, 100, 41);
        let w = spec.init(8);
        let got = cpu::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse, None);
        let want = if fast_path {
            fast::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse, None)
        } else {
            reference::loss_and_grad(&spec, &w, &batch.s, &batch.a, &batch.r, LossKind::Mse, None)
        };
        let which = if fast_path { "fast" } else { "reference" };
        assert_eq!(got.0.to_bits(), want.0.to_bits(), "{}: loss {} vs {which} {}", name(&spec, 100), got.0, want.0);
        for (i, (a, b)) in got.1.iter().zip(&want.1).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "{}: gradient {i}: {a} vs {which} {b}", name(&spec, 100));
        }
        // and eval Q is the fast forward whatever the size
        let q = cpu::forward(&spec, &w, &batch.s, None);
        assert!(
            q.iter().zip(&fast::forward(&spec, &w, &batch.s)).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{}: eval Q is not the fast forward",
            name(&spec, 100)
        );
    }
}
