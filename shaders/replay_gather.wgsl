// The learning batch of `count` ring slots (Ring::n_step_target, Ring::sample_windows and
// Ring::gather), written straight into the updater's batch buffers: s, s2 [B, window, D],
// actions [B], rgd [B] = (R * reward_scale, G, done, 0), the n-step target of at most n_step
// transitions. One invocation per window row: with i = window - 1 - j, t = the slot's
// step-in-episode and back(x, i) the slot i steps earlier of the same env as slot x,
// s[j] = o_t of back(slot, i) for i <= t (else 0); with a = the last transition the target
// takes and t_a its step-in-episode, s2[j] = the true o_{t_a+1} of a for i = 0, o_t of
// back(a, i - 1) for 1 <= i <= t_a + 1 (else 0). Each row: the OBS observation floats, then the
// PATCH_FLOATS patch floats of the same observation's occupancy words 0..2, then its
// VISIT_FLOATS visit floats of its words 2..4. Row j = 0 also writes a and rgd.
// Hindsight relabelling (src/agent/replay.rs, module doc): a sample whose relabel word is not
// NO_RELABEL gets the goal g' of hindsight_goal; its n-step target is computed for g' (fields)
// and the goal features of its rows that hold an observation are recomputed for g'.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> slots: array<u32>;
@group(0) @binding(2) var<storage, read_write> s: array<f32>;
@group(0) @binding(3) var<storage, read_write> s2: array<f32>;
@group(0) @binding(4) var<storage, read_write> actions: array<u32>;
@group(0) @binding(5) var<storage, read_write> rgd: array<vec4<f32>>;
@group(0) @binding(6) var<uniform> hp: Hindsight;
// per sample: NO_RELABEL, or the offset of its hindsight goal (Ring::draw_relabel)
@group(0) @binding(7) var<storage, read> relabel: array<u32>;
// the ring's parts: bindings 8, ... (generated)

// The reward rule of relabelled samples (GoalRule, src/gpu/replay.rs HindsightParams).
struct Hindsight {
    r_goal: f32,
    pen_cardinal: f32,
    pen_diagonal: f32,
    gamma_goal: f32,
    // 1 / goal_scale (> 0 whenever a sample is relabelled)
    goal_inv_scale: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// The slot j steps later of the same env as `slot`, wrapping.
fn ahead(slot: u32, j: u32) -> u32 {
    let cap = rp.rows * rp.envs;
    return (slot + (j % rp.rows) * rp.envs) % cap;
}

// Whether transition `next` continues the episode of transition `prev` with terminal flag
// `terminal`: prev neither terminal nor truncated, next's step-in-episode one more.
fn continues(prev: u32, terminal: u32, next: u32) -> bool {
    return terminal == 0u && ring_word(prev, T_TRUNCATED) == 0u && ring_word(next, T_STEP) == ring_word(prev, T_STEP) + 1u;
}

// The hindsight goal of the sample at `slot` with relabel offset `offset` (Ring::hindsight_goal):
// next_pos of the last transition among the slot and the next `offset` of its episode that moved
// (next_pos != pos), NO_RELABEL if none did (no packed cell is NO_RELABEL: maps are at most 65535
// cells a side).
fn hindsight_goal(slot: u32, offset: u32) -> u32 {
    var goal = NO_RELABEL;
    var at = slot;
    let last_j = min(offset, rp.rows - 1u);
    for (var j = 0u; j <= last_j; j++) {
        if (j > 0u) {
            let next = ahead(slot, j);
            if (!continues(at, ring_word(at, T_TERMINAL), next)) { break; }
            at = next;
        }
        let p = ring_word(at, T_NEXT_POS);
        if (p != ring_word(at, T_POS)) { goal = p; }
    }
    return goal;
}

// Reward, discount and terminal flag of one transition with the goal at `goal` (GoalRule::fields):
// a move onto the goal reaches it (r_goal + the move's penalty, gamma_goal, terminal), anything
// else keeps its stored fields; NO_RELABEL: the stored fields.
struct Fields {
    r: f32,
    g: f32,
    terminal: u32,
}

fn fields(slot: u32, goal: u32) -> Fields {
    let next_pos = ring_word(slot, T_NEXT_POS);
    if (goal != NO_RELABEL && next_pos != ring_word(slot, T_POS) && next_pos == goal) {
        let pen = select(hp.pen_cardinal, hp.pen_diagonal, ring_word(slot, T_ACTION) >= 4u);
        return Fields(hp.r_goal + pen, hp.gamma_goal, 1u);
    }
    return Fields(bitcast<f32>(ring_word(slot, T_REWARD)), bitcast<f32>(ring_word(slot, T_GAMMA)), ring_word(slot, T_TERMINAL));
}

// The goal features at the packed cell `pos` with the goal at the packed cell `goal`, over the
// scale (GoalRule::goal_features, src/env/cpu.rs scaled_goal_features, env.wgsl observe).
fn goal_features(pos: u32, goal: u32) -> vec3<f32> {
    let dx = f32(i32(goal & 0xFFFFu) - i32(pos & 0xFFFFu));
    let dy = f32(i32(goal >> 16u) - i32(pos >> 16u));
    let dist = sqrt(dx * dx + dy * dy);
    let k = hp.goal_inv_scale;
    return vec3<f32>(clamp(dx * k, -1.0, 1.0), clamp(dy * k, -1.0, 1.0), min(dist * k, 1.0));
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
// step-in-episode is one more); each transition's fields for the goal `goal` (NO_RELABEL: the
// episode's, Ring::n_step_target_for). Order of the float operations, as on the CPU: R = r_0,
// G = g_0, then R = R + G * r_j, G = G * g_j. The product G * r_j is multiplied by rp.one (1.0,
// unknown to the compiler) before the add: a compiler that contracts that multiply-add into an
// fma then computes fma(round(G * r_j), 1, R) = round(round(G * r_j) + R), the CPU's two
// roundings, whether it fuses or not.
fn n_step_target(slot: u32, goal: u32) -> NStep {
    let f0 = fields(slot, goal);
    var out = NStep(slot, f0.r, f0.g, f0.terminal);
    for (var j = 1u; j < rp.n_step; j++) {
        let next = ahead(slot, j);
        if (!continues(out.last, out.terminal, next)) { break; }
        let f = fields(next, goal);
        out.ret = out.ret + (out.gamma * f.r) * rp.one;
        out.gamma = out.gamma * f.g;
        out.terminal = f.terminal;
        out.last = next;
    }
    return out;
}

// The route word of the window row of one observation of ring slot `src` whose occupancy words
// start at word `occ_w` (0 when the route is off): the stored one, or with a hindsight goal
// (goal != NO_RELABEL) the route over its patch to that goal from its cell at word `pos_w`
// (src/agent/replay.rs `Ring::route_word`).
fn row_route(src: u32, occ_w: u32, pos_w: u32, goal: u32) -> u32 {
    if (ROUTE_FLOATS == 0u) { return 0u; }
    if (goal == NO_RELABEL) { return ring_word(src, occ_w + ROUTE_WORD); }
    let pos = ring_word(src, pos_w);
    let patch_bits = vec4<u32>(ring_word(src, occ_w), ring_word(src, occ_w + 1u), ring_word(src, occ_w + 2u), ring_word(src, occ_w + 3u));
    let dx = i32(goal & 0xFFFFu) - i32(pos & 0xFFFFu);
    let dy = i32(goal >> 16u) - i32(pos >> 16u);
    return route_word(patch_bits, PATCH_SIDE, dx, dy);
}

// Float c of the window row of one observation of ring slot `src`: its OBS floats from word
// `obs_w`, then the PATCH_FLOATS patch floats of its occupancy words at `occ_w`, then the
// VISIT_FLOATS visit floats of its visit words at `occ_w + PATCH_WORDS` (the marks do not depend on the
// goal), then the ROUTE_FLOATS floats of its route word `route` (row_route); with a hindsight
// goal (goal != NO_RELABEL) the goal features recomputed for it from its cell at word `pos_w`.
fn row_float(src: u32, obs_w: u32, occ_w: u32, pos_w: u32, goal: u32, route: u32, c: u32) -> f32 {
    if (c >= OBS + PATCH_FLOATS + VISIT_FLOATS) {
        return route_float(route, c - OBS - PATCH_FLOATS - VISIT_FLOATS);
    }
    if (c >= OBS + PATCH_FLOATS) {
        return ring_bit(src, occ_w + PATCH_WORDS, c - OBS - PATCH_FLOATS);
    }
    if (c >= OBS) {
        return ring_bit(src, occ_w, c - OBS);
    }
    if (goal != NO_RELABEL && c >= GOAL_OBS && c < GOAL_OBS + 3u) {
        return goal_features(ring_word(src, pos_w), goal)[c - GOAL_OBS];
    }
    return bitcast<f32>(ring_word(src, obs_w + c));
}

@compute @workgroup_size(WG)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= rp.count * rp.window) { return; }
    let b = idx / rp.window;
    let j = idx % rp.window;
    let i = rp.window - 1u - j;
    let slot = slots[b];
    var goal = NO_RELABEL;
    let word = relabel[b];
    if (word != NO_RELABEL) { goal = hindsight_goal(slot, word); }
    let nst = n_step_target(slot, goal);
    let t = ring_word(slot, T_STEP);
    let dst = idx * D;
    if (i <= t) {
        let src = back(slot, i);
        let route = row_route(src, T_OCC, T_POS, goal);
        for (var c = 0u; c < D; c++) { s[dst + c] = row_float(src, T_OBS, T_OCC, T_POS, goal, route, c); }
    } else {
        for (var c = 0u; c < D; c++) { s[dst + c] = 0.0; }
    }
    let last = nst.last;
    let ta = ring_word(last, T_STEP);
    if (i == 0u) {
        let route = row_route(last, T_NEXT_OCC, T_NEXT_POS, goal);
        for (var c = 0u; c < D; c++) { s2[dst + c] = row_float(last, T_NEXT, T_NEXT_OCC, T_NEXT_POS, goal, route, c); }
    } else if (i <= ta + 1u) {
        let src = back(last, i - 1u);
        let route = row_route(src, T_OCC, T_POS, goal);
        for (var c = 0u; c < D; c++) { s2[dst + c] = row_float(src, T_OBS, T_OCC, T_POS, goal, route, c); }
    } else {
        for (var c = 0u; c < D; c++) { s2[dst + c] = 0.0; }
    }
    if (j == 0u) {
        actions[b] = ring_word(slot, T_ACTION);
        rgd[b] = vec4<f32>(nst.ret * rp.reward_scale, nst.gamma, f32(nst.terminal), 0.0);
    }
}
