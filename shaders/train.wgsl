// Train step of one chunk of samples: forward main(s) in train mode, the loss term and dL/dQ
// (nn::cpu::loss_term: MSE or Huber, mean over the whole batch), then backward. One invocation
// per sample; binding 0 (WM) is declared by nn_wm_*.wgsl.
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<uniform> up: Update;
@group(0) @binding(3) var<storage, read> win: array<f32>;
@group(0) @binding(4) var<storage, read> actions: array<u32>;
@group(0) @binding(5) var<storage, read> y: array<f32>;
@group(0) @binding(6) var<storage, read_write> rec: array<f32>;
@group(0) @binding(7) var<storage, read_write> loss: array<f32>;

// Records are stored field-major: field k of local sample b at rec[k * stride + b], so that
// neighbouring invocations (samples) touch neighbouring addresses.
fn ri(b: u32, k: u32) -> u32 {
    return k * chunk.stride + b;
}

@compute @workgroup_size(WG)
fn train(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let bl = linear_id(gid, nwg);
    if (bl >= chunk.count) { return; }
    let bg = chunk.offset + bl;
    train_forward(bl, bg);
    let rb = bl;
    let a = actions[bg];
    let d = rec[ri(rb, DQ + a)] - y[bg];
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
    for (var k = 0u; k < A; k++) { rec[ri(rb, DQ + k)] = select(0.0, g, k == a); }
    train_backward(bl, bg);
}
