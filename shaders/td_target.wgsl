// Double-DQN TD target (nn::loss::td_target) of one wave of tiles, both nets in eval mode:
//   a* = argmax_a Q_main(s', a) (first maximum);  y = r + gamma * (1 - done) * Q_target(s', a*)
// One invocation per sample of the wave (sample ps.first * TILE + i, state slot i), steps
// ps.t0 .. ps.t1 - 1 in this dispatch; the last one writes y. Invocations past the batch run on
// its last sample (no early return, see gru.wgsl) and write no y. Bindings 0 (WM) and 1 (WT) are
// declared by nn_wm_*.wgsl and nn_wt_*.wgsl. rgd[i] = (r, gamma, done, 0).
@group(0) @binding(2) var<uniform> ps: Pass;
// s2 [B, N, D] (a buffer of its own: reading it as the second half of one buffer with s, at an
// offset from a uniform, ran 5x slower on lavapipe)
@group(0) @binding(3) var<storage, read> win: array<f32>;
@group(0) @binding(4) var<storage, read> rgd: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> st: array<f32>;
@group(0) @binding(6) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG)
fn td_target(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    fetch_lane = li;
    let i = linear_id(gid, nwg);
    let bg = ps.first * TILE + i;
    let valid = i < ps.rows * TILE && bg < ps.count;
    let xi = min(bg, ps.count - 1u);
    // both nets step by step, side by side: each step's input is read once (gru.wgsl; the mlp
    // has no steps, L = 0)
    eval_begin_WM(i, ps.t0);
    eval_begin_WT(i, ps.t0);
    for (var t = ps.t0; t < ps.t1 && L > 0u; t++) {
        eval_read_x0(xi, t);
        eval_step_WM();
        eval_step_WT();
    }
    eval_end_WM(i, ps.t1);
    eval_end_WT(i, ps.t1);
    if (ps.t1 == N) {
        let qm = eval_head_WM(i, xi);
        var best = 0u;
        var bestq = qm[0];
        for (var k = 1u; k < A; k++) {
            if (qm[k] > bestq) { best = k; bestq = qm[k]; }
        }
        let qt = eval_head_WT(i, xi);
        let t = rgd[xi];
        if (valid) { y[bg] = t.x + t.y * (1.0 - t.z) * qt[best]; }
    }
}
