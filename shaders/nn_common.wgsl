// Shared structs and helpers of the network kernels, composed after hash.wgsl. The host
// generates the constants of one network spec (D, N, L, H, LH, F, A, P, PV4, NT, SITES, P_DROP,
// INV_KEEP, TILE, REC, CARRY, the dense offsets DWk/DBk and the tape offsets INk/DLk;
// src/gpu/nn.rs, `consts`).

// gpu::nn::PassParams: one dispatch's samples and time steps. count: the samples (B, or the
// windows of an eval forward); rows, first: the wave of `rows` tiles of TILE samples starting
// at tile `first` (train kernels); accumulate: 0 in the first wave of an update, 1 after;
// t0, t1: the window steps this dispatch runs (the recurrent state in between lives in
// storage: the tape, or the eval state buffer); slots: samples the eval state buffer holds.
struct Pass { count: u32, rows: u32, first: u32, accumulate: u32, t0: u32, t1: u32, slots: u32, _pad: u32 }

// gpu::nn::UpdateParams: the settings of one update.
struct Update {
    iteration: u32, seed: u32, loss_kind: u32, batch: u32,
    lr: f32, beta1: f32, beta2: f32, eps: f32,
    step_size: f32, bc2_sqrt: f32, clip: f32, optim: u32,
    action_gap: f32, _p0: u32, _p1: u32, _p2: u32,
}

// The invocation's local index, for the weight fetch (nn_fetch_*.wgsl); every entry point sets it.
var<private> fetch_lane: u32;

// sum_c w[c] x[c], pairwise
fn dot8(w: array<f32, 8>, x: array<f32, 8>) -> f32 {
    return ((w[0] * x[0] + w[1] * x[1]) + (w[2] * x[2] + w[3] * x[3])) + ((w[4] * x[4] + w[5] * x[5]) + (w[6] * x[6] + w[7] * x[7]));
}

// acc + w x, element-wise
fn axpy8(acc: array<f32, 8>, w: array<f32, 8>, x: f32) -> array<f32, 8> {
    return array<f32, 8>(
        acc[0] + w[0] * x, acc[1] + w[1] * x, acc[2] + w[2] * x, acc[3] + w[3] * x,
        acc[4] + w[4] * x, acc[5] + w[5] * x, acc[6] + w[6] * x, acc[7] + w[7] * x,
    );
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// tanh from one exp, stable for any |x| (exp(-2|x|) only underflows); the builtin's precision
// and overflow behaviour vary between drivers.
fn tanh_f(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    let t = (1.0 - e) / (1.0 + e);
    return select(t, -t, x < 0.0);
}

// Dropout multiplier (0 or 1 / (1 - p)) of `site` of global sample `sample`, as
// nn::cpu::Dropout::scale: slot = sample * SITES + site (wrapping u32).
fn drop_mask(seed: u32, iteration: u32, sample: u32, site: u32) -> f32 {
    if (P_DROP <= 0.0) { return 1.0; }
    let u = unit_f32(hash4(seed, iteration, sample * SITES + site, PURPOSE_DROPOUT));
    return select(INV_KEEP, 0.0, u < P_DROP);
}

// ---- flat parameter layout of the gru model (nn::spec::NetSpec::gru_offsets) ----
fn in_size(l: u32) -> u32 {
    return select(H, D, l == 0u);
}
fn layer_base(l: u32) -> u32 {
    if (l == 0u) { return 0u; }
    return 3u * H * D + 3u * H * H + 6u * H + (l - 1u) * (6u * H * H + 6u * H);
}
fn off_wih(l: u32) -> u32 { return layer_base(l); }
fn off_whh(l: u32) -> u32 { return layer_base(l) + 3u * H * in_size(l); }
fn off_bih(l: u32) -> u32 { return off_whh(l) + 3u * H * H; }
fn off_bhh(l: u32) -> u32 { return off_bih(l) + 3u * H; }

// ---- per-sample tape of a training forward (gpu::nn::RecordLayout) ----
// For layer l and step t, a block of in_size(l) + 5H floats: [x | h_prev | r z nn hn], where
// backward overwrites r z nn hn with the deltas d_r d_z d_n d_hn; then the head's fields; then
// the backward's carry: dL/dh of every layer [LH] at CARRY, dL/dx of the layer above [H] at
// CARRY + LH.
fn block_size(l: u32) -> u32 { return in_size(l) + 5u * H; }
fn block(l: u32, t: u32) -> u32 {
    var base = 0u;
    if (l > 0u) { base = N * block_size(0u) + (l - 1u) * N * block_size(1u); }
    return base + t * block_size(l);
}
