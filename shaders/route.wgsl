// The window route of an observation: the WGSL twin of src/env/route.rs (its module docs define
// the word), composed into the env step kernel and the replay gather (a relabelled goal has its
// own route). The CPU searches with A*; this plain iteration reaches the same integer fixed
// point (src/env/route.rs tests it against the same iteration), so the words are equal.
//
// The search square is 13 x 13 with the robot at its centre (6, 6): the k x k patch around it,
// then the ring of outside cells at Chebyshev distance r + 1 (r = (k - 1) / 2), each fixed at its
// octile distance to the goal. Every free patch cell takes the least of its legal moves' cost
// plus the target's cost-to-go, sweep after sweep, until a sweep changes nothing.

const ROUTE_SIDE: i32 = 13;
const ROUTE_CENTRE: i32 = 84; // 6 * 13 + 6
const ROUTE_CARDINAL: u32 = 1000u;
const ROUTE_DIAGONAL: u32 = 1414u;
const ROUTE_INF: u32 = 0x7fffffffu;
const ROUTE_BLOCKED: u32 = 15u;
const ROUTE_MAX_OFFSET: i32 = 2048;

fn route_octile(dx: i32, dy: i32) -> u32 {
    let a = u32(abs(dx));
    let b = u32(abs(dy));
    let hi = max(a, b);
    let lo = min(a, b);
    return ROUTE_CARDINAL * (hi - lo) + ROUTE_DIAGONAL * lo;
}

// The route word of patch words `patch_bits` (side k, odd 3 ..= 11) with the goal at offset
// (dx, dy) cells from the robot (src/env/route.rs `route_word`).
fn route_word(patch_bits: vec4<u32>, k: u32, goal_dx: i32, goal_dy: i32) -> u32 {
    let dx = clamp(goal_dx, -ROUTE_MAX_OFFSET, ROUTE_MAX_OFFSET);
    let dy = clamp(goal_dy, -ROUTE_MAX_OFFSET, ROUTE_MAX_OFFSET);
    let r = (i32(k) - 1) / 2;
    var blocked: array<u32, 169>;
    var v: array<u32, 169>;
    for (var c = 0; c < ROUTE_SIDE * ROUTE_SIDE; c++) {
        let di = c % ROUTE_SIDE - 6;
        let dj = c / ROUTE_SIDE - 6;
        let cheb = max(abs(di), abs(dj));
        blocked[c] = 0u;
        v[c] = ROUTE_INF;
        if (cheb <= r) {
            let bit = u32((dj + r) * i32(k) + di + r);
            blocked[c] = (patch_bits[bit / 32u] >> (bit % 32u)) & 1u;
        } else if (cheb == r + 1) {
            v[c] = route_octile(dx - di, dy - dj);
        }
    }
    if (abs(dx) <= r && abs(dy) <= r) {
        let g = ROUTE_CENTRE + dy * ROUTE_SIDE + dx;
        if (blocked[g] == 0u) { v[g] = 0u; }
    }
    loop {
        var changed = false;
        for (var c = 0; c < ROUTE_SIDE * ROUTE_SIDE; c++) {
            let di = c % ROUTE_SIDE - 6;
            let dj = c / ROUTE_SIDE - 6;
            if (max(abs(di), abs(dj)) > r || blocked[c] != 0u) { continue; }
            var best = v[c];
            for (var a = 0u; a < 8u; a++) {
                let q = route_q(&blocked, &v, c, a);
                best = min(best, q);
            }
            if (best < v[c]) {
                v[c] = best;
                changed = true;
            }
        }
        if (!changed) { break; }
    }
    var q: array<u32, 8>;
    var best = ROUTE_INF;
    for (var a = 0u; a < 8u; a++) {
        q[a] = route_q(&blocked, &v, ROUTE_CENTRE, a);
        best = min(best, q[a]);
    }
    var word = 0u;
    for (var a = 0u; a < 8u; a++) {
        var nib = ROUTE_BLOCKED;
        if (q[a] < ROUTE_INF) { nib = min(14u, (q[a] - best + 125u) / 250u); }
        word = word | (nib << (4u * a));
    }
    return word;
}

// Move a from square cell c: its cost plus the target's cost-to-go, ROUTE_INF when the move is
// blocked on the belief (the target, or on a diagonal a cell beside it) or the target has none.
fn route_q(blocked: ptr<function, array<u32, 169>>, v: ptr<function, array<u32, 169>>, c: i32, a: u32) -> u32 {
    let ax = action_dx(a);
    let ay = action_dy(a);
    let t = c + ay * ROUTE_SIDE + ax;
    let diagonal = ax != 0 && ay != 0;
    if ((*blocked)[t] != 0u || (diagonal && ((*blocked)[c + ax] != 0u || (*blocked)[c + ay * ROUTE_SIDE] != 0u))) {
        return ROUTE_INF;
    }
    let to_go = (*v)[t];
    if (to_go >= ROUTE_INF) { return ROUTE_INF; }
    return to_go + select(ROUTE_CARDINAL, ROUTE_DIAGONAL, diagonal);
}
