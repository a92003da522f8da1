// Eval forward of the main net: Q [count, A] for windows win [count, N, D], steps ps.t0 ..
// ps.t1 - 1 in this dispatch (the last one also computes Q). Invocations past the last window
// run on it too (no early return, see gru.wgsl) into state slots of their own and write no Q.
// Binding 0 (the weights, WM) is declared by nn_wm_uniform.wgsl or nn_wm_storage.wgsl.
@group(0) @binding(1) var<uniform> ps: Pass;
@group(0) @binding(2) var<storage, read> win: array<f32>;
@group(0) @binding(3) var<storage, read_write> st: array<f32>;
@group(0) @binding(4) var<storage, read_write> q_out: array<f32>;

@compute @workgroup_size(WG)
fn forward(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    fetch_lane = li;
    let i = linear_id(gid, nwg);
    let xi = min(i, ps.count - 1u);
    eval_steps_WM(i, xi, ps.t0, ps.t1);
    if (ps.t1 == N) {
        let q = eval_head_WM(i, xi);
        if (i < ps.count) {
            for (var k = 0u; k < A; k++) { q_out[i * A + k] = q[k]; }
        }
    }
}
