// Moving obstacles (src/env/bank.rs, `MapBank::mover_at`, `hits_mover`, `free_moves`): the
// helpers the act and step kernels share. Composed after env.wgsl; the kernel declares `p`
// (StepParams), `cells`, `mover_ranges [M]` (first mover, count of each map), `movers [K]` and
// `mover_cells [C]` (packed x | y << 16). The host generates DIR_ACTIONS.

struct MoverRec {
    path_base: u32,
    path_len: u32,
    phase: u32,
    period: u32,
}

// The action of direction (sx, sy) (signs, not both 0): 3 bits at 3 ((sx + 1) + 3 (sy + 1)).
fn dir_action(sx: i32, sy: i32) -> u32 {
    return (DIR_ACTIONS >> (3u * u32((sx + 1) + 3 * (sy + 1)))) & 7u;
}

// The packed cell of mover i at step t.
fn mover_at(i: u32, t: u32) -> u32 {
    let mv = movers[i];
    let k = (t % mv.period + mv.phase) % mv.period;
    return mover_cells[mv.path_base + select(mv.period - k, k, k < mv.path_len)];
}

// The movers' part of the collision rule on map `map`: the robot going from the packed cell
// `here` to `there` between t and t+1 collides when `there` is a mover's cell at t+1 or a mover
// goes `there` -> `here`.
fn hits_mover(map: u32, here: u32, there: u32, t: u32) -> bool {
    let mr = mover_ranges[map];
    for (var i = mr.x; i < mr.x + mr.y; i++) {
        let m0 = mover_at(i, t);
        let m1 = mover_at(i, t + 1u);
        if (m1 == there || (m0 == there && m1 == here)) {
            return true;
        }
    }
    return false;
}

// The moves from (x, y) of map `map` at step t that are no collision, bit a for action a.
fn free_moves(m: MapInfo, map: u32, x: u32, y: u32, t: u32) -> u32 {
    let rays = cells[m.cell_base + y * p.stride + x].rays;
    var free = 0u;
    for (var a = 0u; a < 8u; a++) {
        if (((rays >> (4u * a)) & 15u) != 0u) {
            let there = u32(i32(x) + action_dx(a)) | (u32(i32(y) + action_dy(a)) << 16u);
            if (!hits_mover(map, x | (y << 16u), there, t)) {
                free |= 1u << a;
            }
        }
    }
    return free;
}
