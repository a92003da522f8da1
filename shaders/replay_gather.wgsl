// The learning batch of `count` ring slots (Ring::sample_windows + Ring::gather), written
// straight into the updater's batch buffers: s, s2 [B, window, D], actions [B],
// rgd [B] = (r * reward_scale, gamma, terminal, 0). One invocation per window row: with
// i = window - 1 - j, t = the slot's step-in-episode and back(i) the slot i steps earlier of the
// same env, s[j] = o_t of back(i) for i <= t (else 0); s2[j] = the true o_{t+1} of the slot for
// i = 0, o_t of back(i - 1) for 1 <= i <= t + 1 (else 0). Row j = 0 also writes a and rgd.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> slots: array<u32>;
@group(0) @binding(2) var<storage, read_write> s: array<f32>;
@group(0) @binding(3) var<storage, read_write> s2: array<f32>;
@group(0) @binding(4) var<storage, read_write> actions: array<u32>;
@group(0) @binding(5) var<storage, read_write> rgd: array<vec4<f32>>;
// the ring's parts: bindings 6, ... (generated)

@compute @workgroup_size(WG)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= rp.count * rp.window) { return; }
    let b = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let slot = slots[b];
    let t = ring_word(slot, T_STEP);
    let dst = idx * D;
    if (i <= t) {
        let src = back(slot, i);
        for (var c = 0u; c < D; c++) { s[dst + c] = bitcast<f32>(ring_word(src, T_OBS + c)); }
    } else {
        for (var c = 0u; c < D; c++) { s[dst + c] = 0.0; }
    }
    if (i == 0u) {
        for (var c = 0u; c < D; c++) { s2[dst + c] = bitcast<f32>(ring_word(slot, T_NEXT + c)); }
    } else if (i <= t + 1u) {
        let src = back(slot, i - 1u);
        for (var c = 0u; c < D; c++) { s2[dst + c] = bitcast<f32>(ring_word(src, T_OBS + c)); }
    } else {
        for (var c = 0u; c < D; c++) { s2[dst + c] = 0.0; }
    }
    if (j == 0u) {
        actions[b] = ring_word(slot, T_ACTION);
        let r = bitcast<f32>(ring_word(slot, T_REWARD)) * rp.reward_scale;
        let g = bitcast<f32>(ring_word(slot, T_GAMMA));
        rgd[b] = vec4<f32>(r, g, f32(ring_word(slot, T_TERMINAL)), 0.0);
    }
}
