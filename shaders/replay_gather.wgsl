// The learning batch of `count` ring slots (Ring::n_step_target, Ring::sample_windows and
// Ring::gather), written straight into the updater's batch buffers: s, s2 [B, window, D],
// actions [B], rgd [B] = (R * reward_scale, G, done, 0), the n-step target of at most n_step
// transitions. One invocation per window row: with i = window - 1 - j, t = the slot's
// step-in-episode and back(x, i) the slot i steps earlier of the same env as slot x,
// s[j] = o_t of back(slot, i) for i <= t (else 0); with a = the last transition the target
// takes and t_a its step-in-episode, s2[j] = the true o_{t_a+1} of a for i = 0, o_t of
// back(a, i - 1) for 1 <= i <= t_a + 1 (else 0). Each row: the OBS observation floats, then the
// PATCH_FLOATS patch floats of the same observation's occupancy words. Row j = 0 also writes a
// and rgd.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> slots: array<u32>;
@group(0) @binding(2) var<storage, read_write> s: array<f32>;
@group(0) @binding(3) var<storage, read_write> s2: array<f32>;
@group(0) @binding(4) var<storage, read_write> actions: array<u32>;
@group(0) @binding(5) var<storage, read_write> rgd: array<vec4<f32>>;
// the ring's parts: bindings 6, ... (generated)

// The slot j steps later of the same env as `slot`, wrapping.
fn ahead(slot: u32, j: u32) -> u32 {
    let cap = rp.rows * rp.envs;
    return (slot + (j % rp.rows) * rp.envs) % cap;
}

// The n-step target of one sample (Ring::n_step_target): the slot of the last transition taken,
// the unscaled return R, the discount product G and the last terminal flag.
struct NStep {
    last: u32,
    ret: f32,
    gamma: f32,
    terminal: u32,
}

// Walks forward from `slot` in its env: takes transition j >= 1 while j < n_step, the previous
// one is neither terminal nor truncated, and transition j continues the episode (its
// step-in-episode is one more). Order of the float operations, as on the CPU: R = r_0,
// G = g_0, then R = R + G * r_j, G = G * g_j. The product G * r_j is multiplied by rp.one (1.0,
// unknown to the compiler) before the add: a compiler that contracts that multiply-add into an
// fma then computes fma(round(G * r_j), 1, R) = round(round(G * r_j) + R), the CPU's two
// roundings, whether it fuses or not.
fn n_step_target(slot: u32) -> NStep {
    let r0 = bitcast<f32>(ring_word(slot, T_REWARD));
    let g0 = bitcast<f32>(ring_word(slot, T_GAMMA));
    var out = NStep(slot, r0, g0, ring_word(slot, T_TERMINAL));
    for (var j = 1u; j < rp.n_step; j++) {
        let next = ahead(slot, j);
        let ended = out.terminal != 0u || ring_word(out.last, T_TRUNCATED) != 0u;
        if (ended || ring_word(next, T_STEP) != ring_word(out.last, T_STEP) + 1u) { break; }
        out.ret = out.ret + (out.gamma * bitcast<f32>(ring_word(next, T_REWARD))) * rp.one;
        out.gamma = out.gamma * bitcast<f32>(ring_word(next, T_GAMMA));
        out.terminal = ring_word(next, T_TERMINAL);
        out.last = next;
    }
    return out;
}

@compute @workgroup_size(WG)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= rp.count * rp.window) { return; }
    let b = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let slot = slots[b];
    let nst = n_step_target(slot);
    let t = ring_word(slot, T_STEP);
    let dst = idx * D;
    if (i <= t) {
        let src = back(slot, i);
        for (var c = 0u; c < OBS; c++) { s[dst + c] = bitcast<f32>(ring_word(src, T_OBS + c)); }
        let occ = ring_occupancy(src, T_OCC);
        for (var c = 0u; c < PATCH_FLOATS; c++) { s[dst + OBS + c] = patch_float(occ, c); }
    } else {
        for (var c = 0u; c < D; c++) { s[dst + c] = 0.0; }
    }
    let last = nst.last;
    let ta = ring_word(last, T_STEP);
    if (i == 0u) {
        for (var c = 0u; c < OBS; c++) { s2[dst + c] = bitcast<f32>(ring_word(last, T_NEXT + c)); }
        let occ = ring_occupancy(last, T_NEXT_OCC);
        for (var c = 0u; c < PATCH_FLOATS; c++) { s2[dst + OBS + c] = patch_float(occ, c); }
    } else if (i <= ta + 1u) {
        let src = back(last, i - 1u);
        for (var c = 0u; c < OBS; c++) { s2[dst + c] = bitcast<f32>(ring_word(src, T_OBS + c)); }
        let occ = ring_occupancy(src, T_OCC);
        for (var c = 0u; c < PATCH_FLOATS; c++) { s2[dst + OBS + c] = patch_float(occ, c); }
    } else {
        for (var c = 0u; c < D; c++) { s2[dst + c] = 0.0; }
    }
    if (j == 0u) {
        actions[b] = ring_word(slot, T_ACTION);
        rgd[b] = vec4<f32>(nst.ret * rp.reward_scale, nst.gamma, f32(nst.terminal), 0.0);
    }
}
