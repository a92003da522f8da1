//! The network kernels on the software adapter against the CPU backend, with the same random
//! inputs (B >= 300, more than one workgroup): eval forward (rel. err <= 1e-5), TD targets
//! (1e-5), gradient of one update (1e-4), mean loss and gradient norm (1e-4), parameters after
//! 3 Adam updates (1e-4). Cases cover H in {8, 32, 64}, L in {1, 3}, n in {1, 8}, both models,
//! MSE and Huber, SGD and Adam, dropout, clipping, weights in storage (too large for a uniform
//! binding), an update in several waves of tiles of samples, both weight fetches (subgroup
//! shuffles, as on this adapter, and the plain loads of a GPU), and H = 64 at B = 4096 (a net
//! whose per-sample gradient records, B x P floats, would need 1.1 GB; its window runs in
//! several dispatches here).
mod common;
use common::assert_close;
use common::test_adapter;
use gridnav::gpu;
use gridnav::gpu::nn::{GpuUpdater, LoopCosts, TapeRead, UpdaterOptions, WeightAccess, WeightFetch, TAPE_TEXTURE_WIDTH};
use gridnav::nn::{cpu, loss, Batch, CpuUpdater, Loss, LossKind, NetSpec, OptimKind, UpdateConfig};

fn case(spec: NetSpec, cfg: UpdateConfig, b: usize, max_rows: Option<usize>, access: WeightAccess) {
    case_with(spec, cfg, b, UpdaterOptions { max_rows, ..Default::default() }, access, 2);
}

/// [`case`] with `more` updates after the first before the parameters are compared; returns
/// the updater.
fn case_with(spec: NetSpec, cfg: UpdateConfig, b: usize, opts: UpdaterOptions, access: WeightAccess, more: u64) -> GpuUpdater {
    let max_rows = opts.max_rows;
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    let name = format!("{:?} D{} n{} L{} H{} p{}", spec.model, spec.obs, spec.window, spec.layers, spec.hidden, spec.dropout);
    let mut c = CpuUpdater::new(&spec, cfg, 17);
    let mut g = GpuUpdater::with_options(&ctx, &spec, cfg, b, &c.main, &opts).unwrap();
    assert_eq!(g.kernels.access, access, "{name}");
    if let Some(f) = opts.fetch {
        assert_eq!(g.kernels.fetch, f, "{name}");
    }
    if let Some(t) = opts.tape {
        assert_eq!(g.kernels.tape, t, "{name}");
    }
    if let Some(r) = max_rows {
        assert!(g.plan.rows <= r && g.plan.waves > 1, "{name}: {:?}", g.plan);
    }
    let batch = Batch::random(&spec, b, 5);
    // a target net that differs from the main net
    c.target = spec.init(99);
    g.set_target(&ctx, &c.target).unwrap();

    let q_cpu = cpu::forward(&spec, &c.main, &batch.s, None);
    assert_close(&format!("{name}: forward Q"), &g.forward(&ctx, &batch.s).unwrap(), &q_cpu, 1e-5);

    let y = loss::td_target(&spec, &c.main, &c.target, &batch.s2, &batch.r, &batch.gamma, &batch.done);
    g.upload_batch(&ctx, &batch).unwrap();
    g.update(&ctx);
    assert_close(&format!("{name}: TD targets"), &g.targets(&ctx).unwrap(), &y, 1e-5);
    let (loss_cpu, grad_cpu) = c.loss_and_grad(&batch);
    assert_close(&format!("{name}: gradient"), &g.grad(&ctx).unwrap(), &grad_cpu, 1e-4);
    let st = c.update(&batch);
    let sg = g.stats(&ctx).unwrap();
    eprintln!("{name}: loss {loss_cpu}, grad norm {} (clip {})", st.grad_norm, cfg.optim.clip);
    assert_close(&format!("{name}: loss, grad norm"), &[sg.loss, sg.grad_norm], &[loss_cpu, st.grad_norm], 1e-4);
    for k in 0..more {
        let bk = Batch::random(&spec, b, 100 + k);
        g.upload_batch(&ctx, &bk).unwrap();
        g.update(&ctx);
        c.update(&bk);
    }
    assert_close(&format!("{name}: parameters after {} updates", more + 1), &g.params(&ctx).unwrap(), &c.main, 1e-4);
    g
}

fn adam(loss: impl Into<Loss>) -> UpdateConfig {
    UpdateConfig { loss: loss.into(), ..Default::default() }
}

#[test]
fn paper_net_h8_l3_n8_with_dropout() {
    case(NetSpec::paper().with_dropout(0.1), adam(LossKind::Mse), 300, None, WeightAccess::Uniform);
}

/// The plain weight fetch (what a GPU uses) on the adapter that otherwise shares weights by
/// subgroup shuffles, with a batch that ends inside a subgroup of 8.
/// Every pass split into dispatches of a few window steps (a loop budget far below the
/// adapter's), with dropout: the recurrent state handed from one dispatch to the next through
/// the eval state buffer and the tape.
#[test]
fn paper_net_with_every_pass_split() {
    let spec = NetSpec::paper().with_dropout(0.1);
    let c = LoopCosts::new(&spec);
    let budget = (2 * c.eval_step + 2 * c.eval_head).max(c.train_step + c.train_head).max(3 * c.backward_step);
    let opts = UpdaterOptions { loop_budget: Some(budget), ..Default::default() };
    let plan = case_with(spec, adam(LossKind::Mse), 300, opts, WeightAccess::Uniform, 2).plan;
    assert!(plan.td.len() > 1 && plan.train.len() > 1 && plan.backward.len() > 1, "{plan:?}");
}

/// The tapes read from their storage buffer (what a GPU does) on the adapter that otherwise
/// reads them from a texture copy, with an update in several waves.
#[test]
fn gradient_from_the_tape_buffer() {
    let opts = UpdaterOptions { max_rows: Some(2), tape: Some(TapeRead::Storage), ..Default::default() };
    case_with(NetSpec::paper().with_dropout(0.1), adam(LossKind::Huber), 300, opts, WeightAccess::Uniform, 2);
}

#[test]
fn paper_net_with_the_plain_weight_fetch() {
    let opts = UpdaterOptions { fetch: Some(WeightFetch::Plain), ..Default::default() };
    case_with(NetSpec::paper(), adam(LossKind::Huber), 301, opts, WeightAccess::Uniform, 2);
}

#[test]
fn gru_h32_l1_n8_huber() {
    case(NetSpec::gru(11, 8, 1, 32), adam(LossKind::Huber), 320, None, WeightAccess::Uniform);
}

/// Advantage-learning targets (y less action_gap x the main net's action gap) in the train
/// kernel against the CPU's, on the paper net and an mlp.
#[test]
fn advantage_learning_targets() {
    let gap = |kind| Loss { kind, action_gap: 0.6 };
    case(NetSpec::paper(), adam(gap(LossKind::Huber)), 300, None, WeightAccess::Uniform);
    case(NetSpec::mlp(11, 8), adam(gap(LossKind::Mse)), 300, None, WeightAccess::Uniform);
}

/// Importance weights of prioritised replay: the train kernel's gradient of the weighted mean
/// and its unweighted per-sample losses against the CPU's, on the paper net (Huber) and an mlp
/// (MSE) at B = 300; the weights are checked to change the gradient, and an empty weight list
/// to put the device back on weights of 1.
#[test]
fn importance_weighted_updates() {
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    for (spec, kind) in [(NetSpec::paper(), LossKind::Huber), (NetSpec::mlp(11, 8), LossKind::Mse)] {
        let name = format!("{:?}", spec.model);
        let mut c = CpuUpdater::new(&spec, adam(kind), 17);
        let mut g = GpuUpdater::new(&ctx, &spec, adam(kind), 300, &c.main).unwrap();
        let mut batch = Batch::random(&spec, 300, 5);
        let (_, plain) = c.loss_and_grad(&batch);
        batch.weight = (0..300).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
        g.upload_batch(&ctx, &batch).unwrap();
        g.update(&ctx);
        let (_, weighted) = c.loss_and_grad(&batch);
        assert_close(&format!("{name}: weighted gradient"), &g.grad(&ctx).unwrap(), &weighted, 1e-4);
        c.update(&batch);
        assert_close(&format!("{name}: per-sample losses"), &g.losses(&ctx).unwrap(), &c.losses, 1e-5);
        let moved = plain.iter().zip(&weighted).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        let scale = plain.iter().map(|a| a.abs()).fold(0.0f32, f32::max);
        assert!(moved > 0.1 * scale, "{name}: the weights barely changed the gradient ({moved} of {scale})");
        batch.weight.clear();
        g.upload_batch(&ctx, &batch).unwrap();
        g.update(&ctx);
        let (_, unweighted) = c.loss_and_grad(&batch);
        assert_close(&format!("{name}: gradient after the weights are cleared"), &g.grad(&ctx).unwrap(), &unweighted, 1e-4);
    }
}

/// 19624 parameters: too large for a 64 KiB uniform binding, so the weights are read from
/// storage; 10 tiles of 32 in 5 waves of 2 (one row of partial gradients each), then in 4 waves
/// of at most 3 (rows of two tiles and of one; the last wave adds to the first row only).
#[test]
fn gru_h32_l3_n1_weights_in_storage_in_waves() {
    case(NetSpec::gru(11, 1, 3, 32), adam(LossKind::Mse), 300, Some(2), WeightAccess::Storage);
    case(NetSpec::gru(11, 1, 3, 32), adam(LossKind::Mse), 300, Some(3), WeightAccess::Storage);
}

#[test]
fn gru_h8_l1_n1_sgd() {
    let mut cfg = adam(LossKind::Mse);
    cfg.optim.kind = OptimKind::Sgd;
    cfg.optim.lr = 0.05;
    case(NetSpec::gru(11, 1, 1, 8), cfg, 310, None, WeightAccess::Uniform);
}

#[test]
fn mlp_n8_with_dropout_and_clipping() {
    let mut cfg = adam(LossKind::Mse);
    cfg.optim.clip = 0.5; // small enough to clip
    case(NetSpec::mlp(11, 8).with_dropout(0.2), cfg, 300, None, WeightAccess::Uniform);
}

/// The fully connected width is a config field (`fc`): widths other than the paper's 64, one
/// not a multiple of 4, on both models.
#[test]
fn other_fc_widths() {
    case(NetSpec { fc: 24, ..NetSpec::mlp(11, 8) }, adam(LossKind::Huber), 300, None, WeightAccess::Uniform);
    case(NetSpec { fc: 37, ..NetSpec::gru(11, 4, 2, 16) }, adam(LossKind::Mse), 300, None, WeightAccess::Uniform);
}

/// Hidden widths that are not a multiple of 8 (the units past the last block of 8, one by one)
/// and not a multiple of 4 (H = 10: the backward takes its gate rows one by one, `BW_ROWS8` = 0),
/// with dropout.
#[test]
fn hidden_widths_off_the_blocks_of_8() {
    case(NetSpec::gru(11, 3, 2, 12).with_dropout(0.1), adam(LossKind::Huber), 300, None, WeightAccess::Uniform);
    case(NetSpec::gru(11, 3, 3, 10).with_dropout(0.1), adam(LossKind::Mse), 300, None, WeightAccess::Uniform);
}

/// H = 64 at B = 4096 (69,384 parameters): per-sample gradient records would take B x P floats
/// = 1.1 GB; the tapes of one wave of tiles and the rows of partial gradients fit the software
/// adapter's 128 MiB bindings (two waves there) and all the updater's buffers stay within 256 MiB.
#[test]
fn gru_h64_b4096_fits_in_256_mib() {
    let spec = NetSpec::gru(11, 8, 3, 64);
    let g = case_with(spec.clone(), adam(LossKind::Huber), 4096, UpdaterOptions::default(), WeightAccess::Storage, 1);
    let bytes = g.buffer_bytes();
    eprintln!("H64 B4096: {:?}, tapes read as {:?}, {} MiB of buffers and textures", g.plan, g.kernels.tape, bytes >> 20);
    assert!(bytes <= 256 << 20, "{bytes} bytes");
    assert!((4096 * spec.num_params() * 4) as u64 > 4 * bytes);
}

/// The paper net (dropout 0.1, MSE, Adam), tapes read as `tape` says (None: as the adapter
/// decides), from the same initial weights: two updates on the same batch of 300 in waves of at
/// most 2 tiles; the gradient of the first and the parameters after the second.
fn two_updates(ctx: &gpu::GpuContext, tape: Option<TapeRead>) -> (Vec<f32>, Vec<f32>) {
    let spec = NetSpec::paper().with_dropout(0.1);
    let opts = UpdaterOptions { max_rows: Some(2), tape, ..Default::default() };
    let mut g = GpuUpdater::with_options(ctx, &spec, adam(LossKind::Mse), 300, &spec.init(4), &opts).unwrap();
    if let Some(t) = tape {
        assert_eq!(g.kernels.tape, t);
    }
    g.upload_batch(ctx, &Batch::random(&spec, 300, 8)).unwrap();
    g.update(ctx);
    let grad = g.grad(ctx).unwrap();
    g.update(ctx);
    (grad, g.params(ctx).unwrap())
}

/// Panics with the first index where `a` and `b` differ in their bits.
fn assert_same_bits(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    if let Some(i) = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits()) {
        panic!("{what} {i}: {} against {}", a[i], b[i]);
    }
}

#[test]
fn same_inputs_give_bit_identical_updates() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let (a, b) = (two_updates(&ctx, None), two_updates(&ctx, None));
    assert_same_bits("gradient", &a.0, &b.0);
    assert_same_bits("parameters", &a.1, &b.1);
}

/// The textures of a software adapter (the tape's copy, the gate texture) only move values:
/// the gradient and the parameters after 2 updates are bit-identical to those of the tapes
/// read from their storage buffer, in several waves.
#[test]
fn tape_textures_give_the_bits_of_the_tape_buffer() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let texture = two_updates(&ctx, Some(TapeRead::Texture { width: TAPE_TEXTURE_WIDTH }));
    let storage = two_updates(&ctx, Some(TapeRead::Storage));
    assert_same_bits("gradient (texture against storage)", &texture.0, &storage.0);
    assert_same_bits("parameters (texture against storage)", &texture.1, &storage.1);
}

#[test]
fn a_net_too_large_for_a_storage_binding_is_a_clear_error() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let spec = NetSpec::gru(11, 2, 3, 1600);
    let bytes = spec.num_params() as u64 * 4;
    assert!(bytes > ctx.limits.max_storage_buffer_binding_size as u64, "pick a larger net for this adapter");
    let w = vec![0.0f32; spec.num_params()];
    let err = GpuUpdater::new(&ctx, &spec, adam(LossKind::Mse), 64, &w).err().expect("must fail");
    assert!(err.to_string().contains("max_storage_buffer_binding_size"), "{err}");
}
