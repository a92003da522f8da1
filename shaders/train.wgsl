// One double-DQN update's per-sample training passes over one wave of tiles (src/gpu/nn.rs):
// one invocation per sample of the wave (sample ps.first * TILE + i, in tile i / TILE of the
// tape), steps ps.t0 .. ps.t1 - 1 in this dispatch. Invocations past the batch run on its last
// sample (no early return, see gru.wgsl) in tape slots of their own, write no loss and take
// dL/dQ = 0, so that all their deltas are 0.
//  - `train`: the train forward steps ps.t0 .. ps.t1 - 1 of the main net on s, recording the tape;
//  - `head_loss`: after the last step, the head, the loss term and dL/dQ (nn::Loss::term: MSE or
//    Huber, mean over the whole batch, against the TD targets y of td_target.wgsl less the
//    advantage-learning term; dL/dQ times the sample's importance weight), and the head's
//    backward;
//  - `backward`: the backward (BPTT) steps ps.t1 - 1 down to ps.t0.
// grad_partial.wgsl then sums each tile's gradient from its tapes. Binding 0 (WM) is declared
// by nn_wm_*.wgsl; on software adapters binding 9 (the gate record for `train`, its texture for
// `backward`) by nn_gates_texture.wgsl.
@group(0) @binding(1) var<uniform> ps: Pass;
@group(0) @binding(2) var<uniform> up: Update;
@group(0) @binding(3) var<storage, read> win: array<f32>;
@group(0) @binding(4) var<storage, read> actions: array<u32>;
@group(0) @binding(5) var<storage, read> y: array<f32>;
@group(0) @binding(6) var<storage, read_write> loss: array<f32>;
// the tapes of one wave [rows][REC][TILE]
@group(0) @binding(7) var<storage, read_write> rec: array<f32>;
// importance weights of prioritised replay [B] (1 each without)
@group(0) @binding(8) var<storage, read> weight: array<f32>;

var<private> tape_base: u32;

// Tape field k of the tile's local sample b: field-major, so that neighbouring invocations
// (samples) touch neighbouring addresses.
fn ri(b: u32, k: u32) -> u32 {
    return tape_base + k * TILE + b;
}

// What every entry point starts with: the weight fetch's lane and the invocation's tile of the
// tape; returns the invocation's index i in the wave (its sample: wave_sample(i)).
fn enter(gid: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    fetch_lane = li;
    let i = linear_id(gid, nwg);
    tape_base = (i / TILE) * REC * TILE;
    return i;
}

// The global sample of invocation i of the wave (past the batch: its last sample).
fn wave_sample(i: u32) -> u32 {
    return min(ps.first * TILE + i, ps.count - 1u);
}

@compute @workgroup_size(WG)
fn train(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = enter(gid, nwg, li);
    train_steps(i % TILE, wave_sample(i), ps.t0, ps.t1);
}

// The head's entry point, a dispatch of its own after the last step's. On lavapipe the code
// after a loop can slow the loop: in an experiment the eval forward's steps (gru.wgsl) took 26 ms
// at B = 4096 in the train entry point with the head's code after them, never run, and 17 ms
// without it. (For train_steps itself the split measured within the noise.)
@compute @workgroup_size(WG)
fn head_loss(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = enter(gid, nwg, li);
    let valid = i < ps.rows * TILE && ps.first * TILE + i < ps.count;
    let bg = wave_sample(i);
    let bl = i % TILE;
    train_head(bl, bg);
    let a = actions[bg];
    // advantage learning (nn::Loss): y - action_gap (max_b Q(s, b) - Q(s, a))
    var q_max = hd(DQ);
    for (var k = 1u; k < A; k++) { q_max = max(q_max, hd(DQ + k)); }
    let q_a = hd(DQ + a);
    let d = q_a - (y[bg] - up.action_gap * (q_max - q_a));
    let inv_b = 1.0 / f32(up.batch);
    var l = d * d;
    var g = 2.0 * d * inv_b;
    if (up.loss_kind == 1u) {
        if (abs(d) < 1.0) {
            l = 0.5 * d * d;
            g = d * inv_b;
        } else {
            l = abs(d) - 0.5;
            g = select(-1.0, 1.0, d > 0.0) * inv_b;
        }
    }
    if (valid) { loss[bg] = l; }
    // dL/dQ of the weighted mean (the loss above is unweighted); 0 for an invocation past the
    // batch, so that all its deltas are 0 and its tape slots add nothing in grad_partial.wgsl
    g = g * weight[bg];
    for (var k = 0u; k < A; k++) { hd_set(bl, DQ + k, select(0.0, g, valid && k == a)); }
    head_backward(bl, bg);
}

@compute @workgroup_size(WG)
fn backward(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = enter(gid, nwg, li);
    backward_steps(i % TILE, wave_sample(i), ps.t0, ps.t1);
}
