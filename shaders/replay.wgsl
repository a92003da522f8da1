// Replay-ring windows on the device (the WGSL twin of src/agent/replay.rs, same functions and
// shapes), the loss accumulator of the log interval and the Polyak target update.
// The host prepends the layout constants (src/gpu/replay.rs, `header`):
//   D (obs floats), TW (words per Transition), T_OBS, T_NEXT, T_ACTION, T_REWARD, T_GAMMA,
//   T_TERMINAL, T_STEP (word offsets in a Transition), SW (words per EnvState), S_STEP, S_ITER.
// The ring and the env state are read as raw u32 words (floats through bitcast), so the layout
// follows the Rust structs without a second struct definition to keep in step.
//
// Ring geometry (src/env/mod.rs): step k of env e lives at slot (k mod rows) * envs + e.

struct Replay {
    envs: u32,
    rows: u32,
    window: u32,
    // samples of the gather (B), or parameters of the Polyak update (P)
    count: u32,
    reward_scale: f32,
    tau: f32,
    _pad0: u32,
    _pad1: u32,
}

fn linear(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

// ---- ring helpers ----
// (prepended by the host to the kernels that read the ring: they declare `rp` and `ring`)
// The first word of o_t (field T_OBS) or of the true o_{t+1} (field T_NEXT) of ring slot `slot`.
fn obs_at(slot: u32, field: u32) -> u32 {
    return slot * TW + field;
}

// The slot i steps earlier of the same env as `slot`, wrapping (Ring::sample_windows).
fn back(slot: u32, i: u32) -> u32 {
    let cap = rp.rows * rp.envs;
    return (slot + cap - (i % rp.rows) * rp.envs) % cap;
}

// ---- kernel act_window ----
// Acting windows [envs, window, D] (Ring::act_window): one invocation per window row.
// Row j of env e holds, with i = window - 1 - j and t = the env's step-in-episode and k its
// iteration: the current observation for i = 0, o_t of slot (k - i) for 1 <= i <= t, else 0.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> obs: array<f32>;
@group(0) @binding(3) var<storage, read> ring: array<u32>;
@group(0) @binding(4) var<storage, read_write> windows: array<f32>;

@compute @workgroup_size(64)
fn act_window(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear(gid, nwg);
    if (idx >= rp.envs * rp.window) { return; }
    let e = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let t = state[e * SW + S_STEP];
    let k = state[e * SW + S_ITER];
    let dst = idx * D;
    if (i == 0u) {
        for (var c = 0u; c < D; c++) { windows[dst + c] = obs[e * D + c]; }
    } else if (i <= t) {
        let o = obs_at(((k - i) % rp.rows) * rp.envs + e, T_OBS);
        for (var c = 0u; c < D; c++) { windows[dst + c] = bitcast<f32>(ring[o + c]); }
    } else {
        for (var c = 0u; c < D; c++) { windows[dst + c] = 0.0; }
    }
}

// ---- kernel gather ----
// The learning batch of `count` ring slots (Ring::sample_windows + Ring::gather), written
// straight into the updater's batch buffers: s, s2 [B, window, D], actions [B],
// rgd [B] = (r * reward_scale, gamma, terminal, 0). One invocation per window row: with
// i = window - 1 - j, t = the slot's step-in-episode and back(i) the slot i steps earlier of the
// same env, s[j] = o_t of back(i) for i <= t (else 0); s2[j] = the true o_{t+1} of the slot for
// i = 0, o_t of back(i - 1) for 1 <= i <= t + 1 (else 0). Row j = 0 also writes a and rgd.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> slots: array<u32>;
@group(0) @binding(2) var<storage, read> ring: array<u32>;
@group(0) @binding(3) var<storage, read_write> s: array<f32>;
@group(0) @binding(4) var<storage, read_write> s2: array<f32>;
@group(0) @binding(5) var<storage, read_write> actions: array<u32>;
@group(0) @binding(6) var<storage, read_write> rgd: array<vec4<f32>>;

@compute @workgroup_size(64)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear(gid, nwg);
    if (idx >= rp.count * rp.window) { return; }
    let b = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let slot = slots[b];
    let t = ring[slot * TW + T_STEP];
    let dst = idx * D;
    if (i <= t) {
        let o = obs_at(back(slot, i), T_OBS);
        for (var c = 0u; c < D; c++) { s[dst + c] = bitcast<f32>(ring[o + c]); }
    } else {
        for (var c = 0u; c < D; c++) { s[dst + c] = 0.0; }
    }
    if (i == 0u) {
        let o = obs_at(slot, T_NEXT);
        for (var c = 0u; c < D; c++) { s2[dst + c] = bitcast<f32>(ring[o + c]); }
    } else if (i <= t + 1u) {
        let o = obs_at(back(slot, i - 1u), T_OBS);
        for (var c = 0u; c < D; c++) { s2[dst + c] = bitcast<f32>(ring[o + c]); }
    } else {
        for (var c = 0u; c < D; c++) { s2[dst + c] = 0.0; }
    }
    if (j == 0u) {
        let base = slot * TW;
        actions[b] = ring[base + T_ACTION];
        let r = bitcast<f32>(ring[base + T_REWARD]) * rp.reward_scale;
        let g = bitcast<f32>(ring[base + T_GAMMA]);
        rgd[b] = vec4<f32>(r, g, f32(ring[base + T_TERMINAL]), 0.0);
    }
}

// ---- kernel loss_add ----
// acc = [sum, compensation, 0, 0]: add the last update's mean loss (stats[2]) with Kahan
// compensation. One invocation: no float atomics, no readback per update.
@group(0) @binding(0) var<storage, read> stats: array<f32>;
@group(0) @binding(1) var<storage, read_write> acc: array<f32>;

@compute @workgroup_size(1)
fn loss_add() {
    let y = stats[2] - acc[1];
    let t = acc[0] + y;
    acc[1] = (t - acc[0]) - y;
    acc[0] = t;
}

// ---- kernel polyak ----
// target <- target + tau * (main - target) over the P = count parameters.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read_write> wt: array<f32>;

@compute @workgroup_size(64)
fn polyak(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear(gid, nwg);
    if (p >= rp.count) { return; }
    wt[p] += rp.tau * (w[p] - wt[p]);
}
