// Acting windows [envs, window, D] (Ring::act_window): one invocation per window row.
// Row j of env e holds, with i = window - 1 - j and t = the env's step-in-episode and k its
// iteration: the current observation for i = 0, o_t of slot (k - i) for 1 <= i <= t, else 0;
// each as its OBS floats, then its PATCH_FLOATS patch floats, then its VISIT_FLOATS visit floats,
// then its ROUTE_FLOATS route floats.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> obs: array<f32>;
@group(0) @binding(3) var<storage, read_write> windows: array<f32>;
// the occupancy words of every env's current observation: PATCH_WORDS patch words, then the
// visit words, then the route word (Rust `Occupancy`)
@group(0) @binding(4) var<storage, read> occupancy: array<array<u32, 7>>;
// the ring's parts: bindings 5, ... (generated)

@compute @workgroup_size(WG)
fn act_window(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= rp.envs * rp.window) { return; }
    let e = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let t = state[e * SW + S_STEP];
    let k = state[e * SW + S_ITER];
    let dst = idx * D;
    if (i == 0u) {
        for (var c = 0u; c < OBS; c++) { windows[dst + c] = obs[e * OBS + c]; }
        for (var c = 0u; c < PATCH_FLOATS; c++) { windows[dst + OBS + c] = bit_float(occupancy[e][c / 32u], c); }
        for (var c = 0u; c < VISIT_FLOATS; c++) {
            windows[dst + OBS + PATCH_FLOATS + c] = bit_float(occupancy[e][PATCH_WORDS + c / 32u], c);
        }
        for (var a = 0u; a < ROUTE_FLOATS; a++) { windows[dst + OBS + PATCH_FLOATS + VISIT_FLOATS + a] = route_float(occupancy[e][ROUTE_WORD], a); }
    } else if (i <= t) {
        let src = ((k - i) % rp.rows) * rp.envs + e;
        for (var c = 0u; c < OBS; c++) { windows[dst + c] = bitcast<f32>(ring_word(src, T_OBS + c)); }
        for (var c = 0u; c < PATCH_FLOATS; c++) { windows[dst + OBS + c] = ring_bit(src, T_OCC, c); }
        for (var c = 0u; c < VISIT_FLOATS; c++) { windows[dst + OBS + PATCH_FLOATS + c] = ring_bit(src, T_OCC + PATCH_WORDS, c); }
        let route = ring_word(src, T_OCC + ROUTE_WORD);
        for (var a = 0u; a < ROUTE_FLOATS; a++) { windows[dst + OBS + PATCH_FLOATS + VISIT_FLOATS + a] = route_float(route, a); }
    } else {
        for (var c = 0u; c < D; c++) { windows[dst + c] = 0.0; }
    }
}
