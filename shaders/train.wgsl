// One double-DQN update's per-sample work (src/gpu/nn.rs), one invocation per sample and one
// workgroup per tile of WG samples: the TD target on s' (both nets in eval mode;
// nn::loss::td_target: a* = argmax_a Q_main(s', a), first maximum; y = r + gamma (1 - done)
// Q_target(s', a*)), the train forward of the main net on s recording the sample's tape, the loss
// term and dL/dQ (nn::cpu::loss_term: MSE or Huber, mean over the whole batch), then the backward
// (BPTT) turning the tape's gates into deltas. A dispatch covers one wave of tb.rows tiles
// starting at tile tb.first; workgroup w keeps its tapes in slot w of the tape buffer, from
// which grad_partial.wgsl sums the tile's gradient.
// Bindings 0 (WM) and 1 (WT) are declared by nn_wm_*.wgsl and nn_wt_*.wgsl.
@group(0) @binding(2) var<uniform> tb: Tiles;
@group(0) @binding(3) var<uniform> up: Update;
// s [B, N, D] then s2 [B, N, D]: window i of s2 is window B + i
@group(0) @binding(4) var<storage, read> win: array<f32>;
@group(0) @binding(5) var<storage, read> actions: array<u32>;
// (r, gamma, done, 0) per sample
@group(0) @binding(6) var<storage, read> rgd: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> y: array<f32>;
@group(0) @binding(8) var<storage, read_write> loss: array<f32>;
// the tapes of one wave [rows][REC][WG]
@group(0) @binding(9) var<storage, read_write> rec: array<f32>;

var<private> tape_base: u32;

// Tape field k of the tile's local sample b: field-major, so that neighbouring invocations
// (samples) touch neighbouring addresses.
fn ri(b: u32, k: u32) -> u32 {
    return tape_base + k * WG + b;
}

@compute @workgroup_size(WG)
fn train(@builtin(local_invocation_index) bl: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let bg = (tb.first + wid.x) * WG + bl;
    if (bg >= tb.count) { return; }
    tape_base = wid.x * REC * WG;
    let qm = qnet_WM(tb.count + bg);
    var best = 0u;
    var bestq = qm[0];
    for (var k = 1u; k < A; k++) {
        if (qm[k] > bestq) { best = k; bestq = qm[k]; }
    }
    let qt = qnet_WT(tb.count + bg);
    let t = rgd[bg];
    let yv = t.x + t.y * (1.0 - t.z) * qt[best];
    y[bg] = yv;
    train_forward(bl, bg);
    let a = actions[bg];
    let d = rec[ri(bl, DQ + a)] - yv;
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
    loss[bg] = l;
    for (var k = 0u; k < A; k++) { rec[ri(bl, DQ + k)] = select(0.0, g, k == a); }
    train_backward(bl, bg);
}
