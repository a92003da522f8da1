// Grid environments stepped in parallel, one environment per invocation: the WGSL twin of
// src/env/cpu.rs (same functions, same names, same shapes). hash.wgsl is prepended.
// Buffers: maps [M], cells [M * stride * max_height], pairs [P], actions [N], q [N, 8],
// state [N], stats [N], obs [N, 11], ring [capacity], partials [ceil(N / 256)], total [1].

struct StepParams {
    n: u32,
    ring_rows: u32,
    seed: u32,
    collision_end: u32,
    r_goal: f32,
    r_obstacle: f32,
    pen_cardinal: f32,
    pen_diagonal: f32,
    gamma_goal: f32,
    gamma_obstacle: f32,
    gamma_critical: f32,
    gamma_otherwise: f32,
    stride: u32,
    num_maps: u32,
    _pad0: u32,
    _pad1: u32,
}

struct ActParams {
    n: u32,
    seed: u32,
    epsilon: f32,
    safe: u32,
}

struct MapInfo {
    width: u32,
    height: u32,
    cell_base: u32,
    pair_base: u32,
    pair_count: u32,
    step_limit: u32,
    diagonal: f32,
    _pad: u32,
}

struct Cell {
    rays: u32,
    area: u32,
    reward: f32,
}

struct PairRec {
    sx: u32,
    sy: u32,
    gx: u32,
    gy: u32,
    opt_cardinal: u32,
    opt_diagonal: u32,
}

struct EnvState {
    x: u32,
    y: u32,
    gx: u32,
    gy: u32,
    map: u32,
    step: u32,
    iteration: u32,
    cardinal: u32,
    diagonal: u32,
    opt_cardinal: u32,
    opt_diagonal: u32,
    ret: f32,
}

struct EnvStats {
    episodes: u32,
    successes: u32,
    collisions: u32,
    truncations: u32,
    length_sum: u32,
    return_sum: f32,
    ratio_sum: f32,
    _pad: u32,
}

struct Transition {
    obs: array<f32, 11>,
    next_obs: array<f32, 11>,
    action: u32,
    reward: f32,
    gamma: f32,
    terminal: u32,
    truncated: u32,
    step: u32,
}

const OBS_DIM: u32 = 11u;
const STATS_CHUNK: u32 = 256u;
const AREA_CRITICAL: u32 = 1u;
const SQRT2: f32 = 1.41421356237309504880;
// dx + 1 and dy + 1 of the 8 actions [N, S, W, E, NW, NE, SW, SE], 2 bits per action (no
// dynamically indexed private arrays)
fn action_dx(a: u32) -> i32 {
    // dx: N 0, S 0, W -1, E 1, NW -1, NE 1, SW -1, SE 1
    return i32((0x8885u >> (2u * a)) & 3u) - 1;
}

fn action_dy(a: u32) -> i32 {
    // dy: N -1, S 1, W 0, E 0, NW -1, NE -1, SW 1, SE 1
    return i32((0xA058u >> (2u * a)) & 3u) - 1;
}

fn path_cost(cardinal: u32, diagonal: u32) -> f32 {
    return f32(cardinal) + f32(diagonal) * SQRT2;
}

// The observation of src/env/cpu.rs `observe`, as 8 packed rays and 3 floats.
struct Obs {
    rays: u32,
    dx: f32,
    dy: f32,
    dist: f32,
}

fn observe(cell: Cell, x: u32, y: u32, gx: u32, gy: u32, m: MapInfo) -> Obs {
    let dx = f32(i32(gx) - i32(x));
    let dy = f32(i32(gy) - i32(y));
    return Obs(cell.rays, dx / f32(m.width), dy / f32(m.height), sqrt(dx * dx + dy * dy) / m.diagonal);
}

fn ray_value(rays: u32, a: u32) -> f32 {
    return f32((rays >> (4u * a)) & 15u) * 0.125;
}

fn add_stats(a: EnvStats, b: EnvStats) -> EnvStats {
    var r = a;
    r.episodes = a.episodes + b.episodes;
    r.successes = a.successes + b.successes;
    r.collisions = a.collisions + b.collisions;
    r.truncations = a.truncations + b.truncations;
    r.length_sum = a.length_sum + b.length_sum;
    r.return_sum = a.return_sum + b.return_sum;
    r.ratio_sum = a.ratio_sum + b.ratio_sum;
    return r;
}

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

// ---- kernel act ----
// Epsilon-greedy actions from Q [N, 8] (src/env/cpu.rs `act_one`).
@group(0) @binding(0) var<uniform> ap: ActParams;
@group(0) @binding(1) var<storage, read> state: array<EnvState>;
@group(0) @binding(2) var<storage, read> q: array<f32>;
@group(0) @binding(3) var<storage, read_write> actions: array<u32>;
@group(0) @binding(4) var<storage, read> obs: array<f32>;

@compute @workgroup_size(64)
fn act_one(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= ap.n) { return; }
    let k = state[e].iteration;
    let u = unit_f32(hash4(ap.seed, k, e, PURPOSE_EPSILON));
    if (u < ap.epsilon) {
        let h = hash4(ap.seed, k, e, PURPOSE_RANDOM_ACTION);
        var free = 0u;
        for (var a = 0u; a < 8u; a++) {
            if (obs[e * 11u + a] > 0.0) { free += 1u; }
        }
        if (ap.safe == 0u || free == 0u) {
            actions[e] = h % 8u;
            return;
        }
        var pick = h % free;
        for (var a = 0u; a < 8u; a++) {
            if (obs[e * 11u + a] > 0.0) {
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

// ---- kernel step ----
// One step of every environment (src/env/cpu.rs `step_one`).
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> maps: array<MapInfo>;
@group(0) @binding(2) var<storage, read> cells: array<Cell>;
@group(0) @binding(3) var<storage, read> pairs: array<PairRec>;
@group(0) @binding(4) var<storage, read> actions: array<u32>;
@group(0) @binding(5) var<storage, read_write> state: array<EnvState>;
@group(0) @binding(6) var<storage, read_write> stats: array<EnvStats>;
@group(0) @binding(7) var<storage, read_write> obs: array<f32>;
@group(0) @binding(8) var<storage, read_write> ring: array<Transition>;

fn cell_at(m: MapInfo, x: u32, y: u32) -> Cell {
    return cells[m.cell_base + y * p.stride + x];
}

fn reset_env(e: u32, iteration: u32, map: u32) -> EnvState {
    let m = maps[map];
    let h = hash4(p.seed, iteration, e, PURPOSE_START_GOAL);
    let pr = pairs[m.pair_base + h % m.pair_count];
    return EnvState(pr.sx, pr.sy, pr.gx, pr.gy, map, 0u, iteration, 0u, 0u, pr.opt_cardinal, pr.opt_diagonal, 0.0);
}

fn write_obs(e: u32, o: Obs) {
    let base = e * OBS_DIM;
    for (var a = 0u; a < 8u; a++) {
        obs[base + a] = ray_value(o.rays, a);
    }
    obs[base + 8u] = o.dx;
    obs[base + 9u] = o.dy;
    obs[base + 10u] = o.dist;
}

@compute @workgroup_size(64)
fn step_one(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= p.n) { return; }
    var s = state[e];
    var st = stats[e];
    let a = actions[e] % 8u;
    let m = maps[s.map];
    let cell = cell_at(m, s.x, s.y);
    let o_t = observe(cell, s.x, s.y, s.gx, s.gy, m);
    let legal = ((cell.rays >> (4u * a)) & 15u) != 0u;
    // branch-free: a collision "moves" by (0, 0), so the target cell is the current one
    let dx = select(0, action_dx(a), legal);
    let dy = select(0, action_dy(a), legal);
    let nx = u32(i32(s.x) + dx);
    let ny = u32(i32(s.y) + dy);
    let next = cell_at(m, nx, ny);
    let diag = a >= 4u;
    let reached = legal && nx == s.gx && ny == s.gy;
    let pen = select(p.pen_cardinal, p.pen_diagonal, diag);
    let reward = select(p.r_obstacle, select(next.reward, p.r_goal, reached) + pen, legal);
    let gamma_free = select(p.gamma_otherwise, p.gamma_critical, next.area == AREA_CRITICAL);
    let gamma = select(p.gamma_obstacle, select(gamma_free, p.gamma_goal, reached), legal);
    let terminal = select(p.collision_end != 0u, reached, legal);
    s.diagonal += u32(legal && diag);
    s.cardinal += u32(legal && !diag);
    st.collisions += u32(!legal);
    let t1 = s.step + 1u;
    let truncated = !terminal && t1 >= m.step_limit;
    s.x = nx;
    s.y = ny;
    s.ret = s.ret + reward;
    let o_next = observe(next, nx, ny, s.gx, s.gy, m);

    let slot = (s.iteration % p.ring_rows) * p.n + e;
    for (var i = 0u; i < 8u; i++) {
        ring[slot].obs[i] = ray_value(o_t.rays, i);
        ring[slot].next_obs[i] = ray_value(o_next.rays, i);
    }
    ring[slot].obs[8] = o_t.dx;
    ring[slot].obs[9] = o_t.dy;
    ring[slot].obs[10] = o_t.dist;
    ring[slot].next_obs[8] = o_next.dx;
    ring[slot].next_obs[9] = o_next.dy;
    ring[slot].next_obs[10] = o_next.dist;
    ring[slot].action = a;
    ring[slot].reward = reward;
    ring[slot].gamma = gamma;
    ring[slot].terminal = u32(terminal);
    ring[slot].truncated = u32(truncated);
    ring[slot].step = s.step;

    let k1 = s.iteration + 1u;
    var o_now = o_next;
    if (terminal || truncated) {
        st.episodes += 1u;
        st.length_sum += t1;
        st.return_sum = st.return_sum + s.ret;
        st.truncations += u32(truncated);
        if (reached) {
            st.successes += 1u;
            let same = s.cardinal == s.opt_cardinal && s.diagonal == s.opt_diagonal;
            let ratio = path_cost(s.cardinal, s.diagonal) / path_cost(s.opt_cardinal, s.opt_diagonal);
            st.ratio_sum = st.ratio_sum + select(ratio, 1.0, same);
        }
        s = reset_env(e, k1, s.map);
        o_now = observe(cell_at(m, s.x, s.y), s.x, s.y, s.gx, s.gy, m);
    } else {
        s.step = t1;
        s.iteration = k1;
    }
    write_obs(e, o_now);
    state[e] = s;
    stats[e] = st;
}

// ---- kernel stats_partial ----
// partials[c] = the sum of stats over environments c * 256 .. (c + 1) * 256, in index order.
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> stats: array<EnvStats>;
@group(0) @binding(2) var<storage, read_write> partials: array<EnvStats>;

@compute @workgroup_size(64)
fn stats_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = linear_id(gid, nwg);
    let begin = c * STATS_CHUNK;
    if (begin >= p.n) { return; }
    let end = min(begin + STATS_CHUNK, p.n);
    var acc = EnvStats(0u, 0u, 0u, 0u, 0u, 0.0, 0.0, 0u);
    for (var e = begin; e < end; e++) {
        acc = add_stats(acc, stats[e]);
    }
    partials[c] = acc;
}

// ---- kernel stats_total ----
// total[0] = the sum of the partials in order (one invocation).
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> partials: array<EnvStats>;
@group(0) @binding(2) var<storage, read_write> total: array<EnvStats>;

@compute @workgroup_size(64)
fn stats_total(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x != 0u || gid.y != 0u) { return; }
    let chunks = (p.n + STATS_CHUNK - 1u) / STATS_CHUNK;
    var acc = EnvStats(0u, 0u, 0u, 0u, 0u, 0.0, 0.0, 0u);
    for (var c = 0u; c < chunks; c++) {
        acc = add_stats(acc, partials[c]);
    }
    total[0] = acc;
}
