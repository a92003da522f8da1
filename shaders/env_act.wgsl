// Epsilon-greedy actions from Q [N, 8] (src/env/cpu.rs `act_one`). Composed after env.wgsl.
@group(0) @binding(0) var<uniform> ap: ActParams;
@group(0) @binding(1) var<storage, read> state: array<EnvState>;
@group(0) @binding(2) var<storage, read> q: array<f32>;
@group(0) @binding(3) var<storage, read_write> actions: array<u32>;
@group(0) @binding(4) var<storage, read> obs: array<f32>;

@compute @workgroup_size(WG)
fn act_one(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= ap.n) { return; }
    let k = state[e].iteration;
    let u = unit_f32(hash4(ap.seed, k, e, PURPOSE_EPSILON));
    if (u < ap.epsilon) {
        let h = hash4(ap.seed, k, e, PURPOSE_RANDOM_ACTION);
        var free = 0u;
        for (var a = 0u; a < 8u; a++) {
            if (obs[e * OBS_DIM + a] > 0.0) { free += 1u; }
        }
        if (ap.safe == 0u || free == 0u) {
            actions[e] = h % 8u;
            return;
        }
        var pick = h % free;
        for (var a = 0u; a < 8u; a++) {
            if (obs[e * OBS_DIM + a] > 0.0) {
                if (pick == 0u) {
                    actions[e] = a;
                    return;
                }
                pick -= 1u;
            }
        }
    }
    let base = e * 8u;
    var best = 0u;
    var best_q = q[base];
    for (var a = 1u; a < 8u; a++) {
        let v = q[base + a];
        if (v > best_q) {
            best = a;
            best_q = v;
        }
    }
    actions[e] = best;
}
