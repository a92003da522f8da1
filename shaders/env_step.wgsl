// One step of every environment (src/env/cpu.rs `step_one`), and the restart of every episode
// when the map bank is replaced (`restart`). Composed after env.wgsl and env_movers.wgsl. The
// replay ring [capacity] Transition may be split over several bindings (15, 16, ...): the host
// generates their declarations and `fn ring_store(slot: u32, t: Transition)` (src/gpu/split.rs).
// The episode step t is the movers' clock: o_t sees them at t, the move and o_{t+1} at t+1.
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> maps: array<MapInfo>;
@group(0) @binding(2) var<storage, read> cells: array<Cell>;
@group(0) @binding(3) var<storage, read> pairs: array<PairRec>;
@group(0) @binding(4) var<storage, read> actions: array<u32>;
@group(0) @binding(5) var<storage, read_write> state: array<EnvState>;
@group(0) @binding(6) var<storage, read_write> stats: array<EnvStats>;
@group(0) @binding(7) var<storage, read_write> obs: array<f32>;
// the patch bits of every bank cell (one dummy entry when the patch is off), and the patch and
// visit words of every env's current observation
@group(0) @binding(8) var<storage, read> cell_occupancy: array<vec4<u32>>;
@group(0) @binding(9) var<storage, read_write> occupancy: array<array<u32, 7>>;
// the movers of the bank (one dummy entry each when no map has movers) and the movers' part of
// the reward field, [(dy + 2) * 5 + dx + 2] for a mover at offset (dx, dy) from the cell
@group(0) @binding(10) var<storage, read> mover_ranges: array<vec2<u32>>;
@group(0) @binding(11) var<storage, read> movers: array<MoverRec>;
@group(0) @binding(12) var<storage, read> mover_cells: array<u32>;
@group(0) @binding(13) var<storage, read> mover_reward: array<f32>;
// every env's visited-cells bitset [N * visit_words], bit y * stride + x (one dummy word when
// visit marks are off)
@group(0) @binding(14) var<storage, read_write> visited: array<u32>;

// Mark cell (x, y) visited in env e's bitset (src/env/cpu.rs `mark_visited`).
fn mark_visited(e: u32, x: u32, y: u32) {
    let b = y * p.stride + x;
    let w = e * p.visit_words + b / 32u;
    visited[w] = visited[w] | (1u << (b % 32u));
}

// Begin the visits of env e's episode in state s (`start_visits`): clear, mark the start.
fn start_visits(e: u32, s: EnvState) {
    if (p.visits == 0u) { return; }
    for (var i = 0u; i < p.visit_words; i++) {
        visited[e * p.visit_words + i] = 0u;
    }
    mark_visited(e, s.x, s.y);
}

// The visit marks of env e at (x, y) of map m (`visit_marks`): bit j k + i = cell
// (x - r + i, y - r + j) inside the map and visited; 0 when visit marks are off.
fn visit_marks(e: u32, m: MapInfo, x: u32, y: u32) -> vec2<u32> {
    var w = vec2<u32>(0u, 0u);
    let k = i32(p.visits);
    let r = (k - 1) / 2;
    for (var j = 0; j < k; j++) {
        let cy = i32(y) - r + j;
        if (cy < 0 || cy >= i32(m.height)) { continue; }
        for (var i = 0; i < k; i++) {
            let cx = i32(x) - r + i;
            if (cx < 0 || cx >= i32(m.width)) { continue; }
            let b = u32(cy) * p.stride + u32(cx);
            let v = (visited[e * p.visit_words + b / 32u] >> (b % 32u)) & 1u;
            let bit = u32(j * k + i);
            if (bit < 32u) {
                w.x |= v << bit;
            } else {
                w.y |= v << (bit - 32u);
            }
        }
    }
    return w;
}

fn cell_at(m: MapInfo, x: u32, y: u32) -> Cell {
    return cells[m.cell_base + y * p.stride + x];
}

// The cell (x, y) of map `map` as the robot senses it at step t (src/env/bank.rs
// `MapBank::cell_at_step`): rays cut before the movers at t, area and reward with the movers' part.
fn cell_at_step(m: MapInfo, map: u32, x: u32, y: u32, t: u32) -> Cell {
    var c = cell_at(m, x, y);
    let mr = mover_ranges[map];
    let r = i32(CRITICAL_RADIUS);
    var part = 0.0;
    var any = false;
    for (var i = mr.x; i < mr.x + mr.y; i++) {
        let q = mover_at(i, t);
        let dx = i32(q & 0xFFFFu) - i32(x);
        let dy = i32(q >> 16u) - i32(y);
        let ax = abs(dx);
        let ay = abs(dy);
        if (dx == 0 && dy == 0) {
            continue;
        }
        if (ax <= r && ay <= r) {
            let v = mover_reward[u32((dy + r) * (2 * r + 1) + dx + r)];
            part = select(v, min(part, v), any);
            any = true;
        }
        if (ax == 0 || ay == 0 || ax == ay) {
            let a = dir_action(sign(dx), sign(dy));
            let cut = u32(max(ax, ay) - 1);
            if (cut < ((c.rays >> (4u * a)) & 15u)) {
                c.rays = (c.rays & ~(15u << (4u * a))) | (cut << (4u * a));
            }
        }
    }
    if (any && c.area != AREA_OBSTACLE) {
        c.reward = select(part, min(c.reward, part), c.area == AREA_CRITICAL);
        c.area = AREA_CRITICAL;
    }
    return c;
}

// The occupancy words of a robot at (x, y) of map `map` at step t (src/env/bank.rs
// `MapBank::occupancy_at_step`): the static bits and the movers' cells at t, the own cell free.
fn occupancy_at_step(m: MapInfo, map: u32, x: u32, y: u32, t: u32) -> vec4<u32> {
    if (p.patch_side == 0u) {
        return vec4<u32>(0u);
    }
    var w = cell_occupancy[m.cell_base + y * p.stride + x];
    let k = i32(p.patch_side);
    let r = (k - 1) / 2;
    let mr = mover_ranges[map];
    for (var n = mr.x; n < mr.x + mr.y; n++) {
        let q = mover_at(n, t);
        let i = i32(q & 0xFFFFu) - i32(x) + r;
        let j = i32(q >> 16u) - i32(y) + r;
        if (i >= 0 && i < k && j >= 0 && j < k && !(i == r && j == r)) {
            let bit = u32(j * k + i);
            w[bit / 32u] |= 1u << (bit % 32u);
        }
    }
    return w;
}

// The occupancy words of env e's observation at (x, y) of map `map` at step t with the goal at
// (gx, gy) (src/env/cpu.rs `occupancy_words`): the patch, the visit marks of its bitset (the
// cell already marked) and the route over the patch (0 when off).
fn observed_occupancy(e: u32, m: MapInfo, map: u32, x: u32, y: u32, t: u32, gx: u32, gy: u32) -> array<u32, 7> {
    let patch_bits = occupancy_at_step(m, map, x, y, t);
    var route = 0u;
    if (p.route != 0u) {
        route = route_word(patch_bits, p.patch_side, i32(gx) - i32(x), i32(gy) - i32(y));
    }
    return occupancy_words(patch_bits, visit_marks(e, m, x, y), route);
}

// The map of the episode env e begins at `iteration` (src/env/cpu.rs `episode_map`).
fn episode_map(e: u32, iteration: u32, map: u32) -> u32 {
    if (p.draw_maps != 0u) {
        return hash4(p.seed, iteration, e, PURPOSE_MAP) % p.num_maps;
    }
    return map;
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

@compute @workgroup_size(WG)
fn step_one(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= p.n) { return; }
    var s = state[e];
    var st = stats[e];
    let a = actions[e] % 8u;
    let m = maps[s.map];
    let t = s.step;
    let cell = cell_at(m, s.x, s.y);
    let o_t = observe(cell_at_step(m, s.map, s.x, s.y, t), s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale);
    let there = u32(i32(s.x) + action_dx(a)) | (u32(i32(s.y) + action_dy(a)) << 16u);
    let legal = ((cell.rays >> (4u * a)) & 15u) != 0u && !hits_mover(s.map, s.x | (s.y << 16u), there, t);
    // branch-free: a collision "moves" by (0, 0), so the target cell is the current one
    let dx = select(0, action_dx(a), legal);
    let dy = select(0, action_dy(a), legal);
    let x0 = s.x;
    let y0 = s.y;
    let nx = u32(i32(s.x) + dx);
    let ny = u32(i32(s.y) + dy);
    let next = cell_at_step(m, s.map, nx, ny, t + 1u);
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
    let o_next = observe(next, nx, ny, s.gx, s.gy, m, p.goal_inv_scale);

    let slot = (s.iteration % p.ring_rows) * p.n + e;
    var tr: Transition;
    for (var i = 0u; i < 8u; i++) {
        tr.obs[i] = ray_value(o_t.rays, i);
        tr.next_obs[i] = ray_value(o_next.rays, i);
    }
    tr.obs[8] = o_t.dx;
    tr.obs[9] = o_t.dy;
    tr.obs[10] = o_t.dist;
    tr.next_obs[8] = o_next.dx;
    tr.next_obs[9] = o_next.dy;
    tr.next_obs[10] = o_next.dist;
    tr.action = a;
    tr.reward = reward;
    tr.gamma = gamma;
    tr.terminal = u32(terminal);
    tr.truncated = u32(truncated);
    tr.step = s.step;
    tr.pos = x0 | (y0 << 16u);
    tr.next_pos = nx | (ny << 16u);
    tr.occupancy = occupancy[e];
    if (p.visits != 0u) {
        mark_visited(e, nx, ny);
    }
    tr.next_occupancy = observed_occupancy(e, m, s.map, nx, ny, t1, s.gx, s.gy);
    ring_store(slot, tr);

    let k1 = s.iteration + 1u;
    var o_now = o_next;
    var occ_now = tr.next_occupancy;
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
        s = reset_env(e, k1, episode_map(e, k1, s.map));
        let m1 = maps[s.map];
        o_now = observe(cell_at_step(m1, s.map, s.x, s.y, 0u), s.x, s.y, s.gx, s.gy, m1, p.goal_inv_scale);
        start_visits(e, s);
        occ_now = observed_occupancy(e, m1, s.map, s.x, s.y, 0u, s.gx, s.gy);
    } else {
        s.step = t1;
        s.iteration = k1;
    }
    write_obs(e, o_now);
    occupancy[e] = occ_now;
    state[e] = s;
    stats[e] = st;
}

// Every environment begins a new episode at its current iteration (src/env/cpu.rs
// `restart_env`), after the host replaced the map bank; statistics and the ring stay as they are.
@compute @workgroup_size(WG)
fn restart(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= p.n) { return; }
    let k = state[e].iteration;
    let s = reset_env(e, k, episode_map(e, k, state[e].map));
    let m = maps[s.map];
    write_obs(e, observe(cell_at_step(m, s.map, s.x, s.y, 0u), s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale));
    start_visits(e, s);
    occupancy[e] = observed_occupancy(e, m, s.map, s.x, s.y, 0u, s.gx, s.gy);
    state[e] = s;
}
