// Grid environments stepped in parallel, one environment per invocation: the WGSL twin of
// src/env/cpu.rs (same functions, same names, same shapes). The structs, constants and helpers
// of the env kernels (env_act, env_step, env_stats_partial, env_stats_total.wgsl), composed
// after hash.wgsl; the host generates OBS_DIM, STATS_CHUNK and AREA_CRITICAL (src/gpu/env.rs).
// Buffers: maps [M], cells [M * stride * max_height], pairs [P], actions [N], q [N, 8],
// state [N], stats [N], obs [N, 11], ring [capacity], partials [ceil(N / 256)], total [1];
// with the occupancy patch on, cell_occupancy [M * stride * max_height] (vec4<u32>: the patch
// bits of every cell); occupancy [N] (array<u32, 7>: the 4 patch words, the 2 visit words and the
// route word of every env's current observation); with visit marks on, visited [N * visit_words] (every env's
// visited-cells bitset, bit y * stride + x).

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
    // 1 / goal_scale, or 0: goal features over the map's size
    goal_inv_scale: f32,
    // 1: every episode draws its map
    draw_maps: u32,
    // side k of the occupancy patch, 0 = off (the occupancy words are 0)
    patch_side: u32,
    // side k of the window of visit marks, 0 = off (the visit words are 0)
    visits: u32,
    // words per env of the visited-cells bitset (0 when visit marks are off)
    visit_words: u32,
    // 1: the occupancy words' route word is computed (route.wgsl), 0: it is 0
    route: u32,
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
    pos: u32,
    next_pos: u32,
    // occupancy words 0..4 (the patch), 4..6 (the visit marks) and 6 (the route) of o_t, then
    // of the true o_{t+1} (Rust `occupancy: [u32; 7]`, `next_occupancy: [u32; 7]`, see
    // occupancy_words)
    occupancy: array<u32, 7>,
    next_occupancy: array<u32, 7>,
}

// The occupancy words of an observation (src/env/cpu.rs `occupancy_words`): its patch words,
// then its visit words, then its route word.
fn occupancy_words(patch_bits: vec4<u32>, marks: vec2<u32>, route: u32) -> array<u32, 7> {
    return array<u32, 7>(patch_bits.x, patch_bits.y, patch_bits.z, patch_bits.w, marks.x, marks.y, route);
}

const SQRT2: f32 = 1.41421356237309504880;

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

// goal_inv_scale = 1 / S > 0: clamp(dx / S, -1, 1), clamp(dy / S, -1, 1), min(dist / S, 1)
// (src/env/cpu.rs `goal_features`); 0: over the map's width, height and diagonal
fn observe(cell: Cell, x: u32, y: u32, gx: u32, gy: u32, m: MapInfo, goal_inv_scale: f32) -> Obs {
    let dx = f32(i32(gx) - i32(x));
    let dy = f32(i32(gy) - i32(y));
    let dist = sqrt(dx * dx + dy * dy);
    if (goal_inv_scale > 0.0) {
        return Obs(cell.rays, clamp(dx * goal_inv_scale, -1.0, 1.0), clamp(dy * goal_inv_scale, -1.0, 1.0), min(dist * goal_inv_scale, 1.0));
    }
    return Obs(cell.rays, dx / f32(m.width), dy / f32(m.height), dist / m.diagonal);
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
