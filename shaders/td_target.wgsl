// Double-DQN TD target (nn::loss::td_target), both nets in eval mode:
//   a* = argmax_a Q_main(s', a) (first maximum);  y = r + gamma * (1 - done) * Q_target(s', a*)
// Bindings 0 (WM) and 1 (WT) are declared by nn_wm_*.wgsl and nn_wt_*.wgsl. rgd[i] = (r, gamma, done, 0).
@group(0) @binding(2) var<uniform> chunk: Chunk;
@group(0) @binding(3) var<storage, read> win: array<f32>;
@group(0) @binding(4) var<storage, read> rgd: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG)
fn td_target(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= chunk.count) { return; }
    let qm = qnet_WM(i);
    var best = 0u;
    var bestq = qm[0];
    for (var k = 1u; k < A; k++) {
        if (qm[k] > bestq) { best = k; bestq = qm[k]; }
    }
    var qt = qnet_WT(i);
    let t = rgd[i];
    y[i] = t.x + t.y * (1.0 - t.z) * qt[best];
}
