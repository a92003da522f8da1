//! The window route (issue 11): what a free-space planner over the occupancy patch says of each
//! action, as 8 more features of an observation (Learn-to-Follow's planned route beside a
//! learned follower, planned here over the robot's own view, so it needs no map).
//!
//! For a k x k patch (odd k, the robot's cell in its middle) and the goal offset (dx, dy) in
//! cells (each clamped to [-MAX_OFFSET, MAX_OFFSET]): the cells of the patch are as its bits say
//! (blocked or free), every cell outside it counts as free. A move follows the env's rules on
//! that belief (no corner cutting: a diagonal needs both cells beside it free). The cost-to-go
//! V(c) of a free patch cell is the cheapest path cost from c to the goal on the belief, where a
//! path that leaves the patch at cell t costs octile(t, goal) from there (the free-space
//! distance). Costs are integers, 1000 per straight move and 1414 per diagonal, so that every
//! backend computes the same numbers, whatever its algorithm.
//!
//! The route word holds one nibble per action a (bits 4a..4a+4): [`BLOCKED`] (15) when the move is
//! blocked on the belief or no path leads from its target to the goal, else
//! min(14, (q_a - q_best + 125) / 250) with q_a = cost(a) + V(target of a) and q_best the least
//! q: 0 for the moves on a cheapest route, then the extra cost in quarter cells. The network
//! reads nibble / 15 ([`route_floats`]).

use crate::map::{ACTIONS, NUM_ACTIONS};

/// Largest goal offset per axis, in cells, the route plans for (the search's keys stay below
/// 2^24).
pub const MAX_OFFSET: i32 = 2048;

/// Cost of a straight move, in the route's integer units.
pub const CARDINAL: u32 = 1000;
/// Cost of a diagonal move (sqrt 2, rounded down to the unit).
pub const DIAGONAL: u32 = 1414;
/// The nibble of a move that is blocked on the belief.
pub const BLOCKED: u32 = 15;
const INF: u32 = u32::MAX / 2;

/// Octile distance of an offset, in route units.
#[inline(always)]
fn octile(dx: i32, dy: i32) -> u32 {
    let (a, b) = (dx.unsigned_abs(), dy.unsigned_abs());
    let (hi, lo) = (a.max(b), a.min(b));
    CARDINAL * (hi - lo) + DIAGONAL * lo
}

/// Side of the square the search runs on: the largest patch (11) and one ring of outside cells.
const P: i32 = 13;
/// Cells of that square.
const PADDED: usize = (P * P) as usize;
/// Its centre, the robot's cell.
const CENTRE: i32 = (P / 2) * P + P / 2;
/// Move a as an index offset on the square.
const OFF: [i32; NUM_ACTIONS] = {
    let mut o = [0; NUM_ACTIONS];
    let mut a = 0;
    while a < NUM_ACTIONS {
        o[a] = ACTIONS[a].1 * P + ACTIONS[a].0;
        a += 1;
    }
    o
};

/// Per cell of the square: its Chebyshev distance from the centre (bits 0..8) and its octile
/// distance to the centre (bits 8..), the search's heuristic.
const CELL: [u32; PADDED] = {
    let mut t = [0; PADDED];
    let mut c = 0;
    while c < PADDED {
        let (dx, dy) = ((c as i32 % P - P / 2).unsigned_abs(), (c as i32 / P - P / 2).unsigned_abs());
        let (hi, lo) = if dx > dy { (dx, dy) } else { (dy, dx) };
        t[c] = hi | (CARDINAL * (hi - lo) + DIAGONAL * lo) << 8;
        c += 1;
    }
    t
};

/// The route word (module docs) of patch words `patch` with side `k` (odd, 3 ..= 11) and the goal
/// at offset (dx, dy) cells from the robot.
///
/// A* backwards from the goal side, on the patch centred in a 13 x 13 square whose cells at
/// Chebyshev distance r + 1 from the robot (the ring just outside the patch) are the sources,
/// each at its octile distance to the goal, and the goal cell the last source when it lies in the
/// patch. The key is the cost-to-go plus the octile distance on to the robot (consistent), so a
/// cell's cost-to-go is final when it is popped and the neighbour n of the robot is popped at its
/// q = V(n) + cost of the move to it; the search stops once every neighbour that can still
/// change its nibble is popped.
pub fn route_word(patch: &[u32], k: u32, dx: i32, dy: i32) -> u32 {
    let (dx, dy) = (dx.clamp(-MAX_OFFSET, MAX_OFFSET), dy.clamp(-MAX_OFFSET, MAX_OFFSET));
    let r = (k as i32 - 1) / 2;
    let o = P / 2 - r; // patch cell (i, j) at square cell (i + o, j + o)
    let mut blocked = [false; PADDED];
    for j in 0..k as i32 {
        for i in 0..k as i32 {
            let c = (j * k as i32 + i) as usize;
            blocked[((j + o) * P + i + o) as usize] = (patch[c / 32] >> (c % 32)) & 1 == 1;
        }
    }
    let in_patch = |c: i32| (CELL[c as usize] & 0xFF) as i32 <= r;
    // move a from square cell c is legal (c and its target within the ring)
    let legal = |c: i32, a: usize| {
        let (ax, ay) = ACTIONS[a];
        !blocked[(c + OFF[a]) as usize] && (ax == 0 || ay == 0 || (!blocked[(c + ax) as usize] && !blocked[(c + ay * P) as usize]))
    };
    let h = |c: usize| CELL[c] >> 8;
    let mut v = [INF; PADDED];
    let mut done = [false; PADDED];
    let mut heap = Heap::default();
    let (gx, gy) = (P / 2 + dx, P / 2 + dy);
    for j in P / 2 - r - 1..=P / 2 + r + 1 {
        for i in P / 2 - r - 1..=P / 2 + r + 1 {
            let c = (j * P + i) as usize;
            if (CELL[c] & 0xFF) as i32 == r + 1 {
                v[c] = octile(gx - i, gy - j);
                heap.push(v[c] + h(c), c as u32);
            }
        }
    }
    if dx.abs() <= r && dy.abs() <= r {
        let g = (gy * P + gx) as usize;
        if !blocked[g] {
            v[g] = 0;
            heap.push(h(g), g as u32);
        }
    }
    let mut pending: u32 = (0..NUM_ACTIONS).fold(0, |m, a| m | (legal(CENTRE, a) as u32) << a);
    let (mut best, mut cut) = (INF, false);
    while let Some((key, c)) = heap.pop() {
        let c = c as usize;
        if done[c] || key > v[c] + h(c) {
            continue;
        }
        done[c] = true;
        if (CELL[c] & 0xFF) == 1 {
            let a = OFF.iter().position(|&d| CENTRE + d == c as i32).unwrap_or(0);
            if pending >> a & 1 == 1 {
                pending &= !(1 << a);
                best = best.min(key);
            }
        }
        // every later neighbour's q is at least the key: 3.5 cells or more above the best, nibble 14
        if pending == 0 || (best < INF && key >= best + 14 * 250 - 125) {
            cut = pending != 0;
            break;
        }
        // relax the patch cells t that reach c in one move (moves are symmetric: t -> c is legal
        // exactly when c -> t is)
        let ci = c as i32;
        for (a, &d) in OFF.iter().enumerate() {
            let t = ci + d;
            if t < 0 || t >= PADDED as i32 || !in_patch(t) || !legal(ci, a) {
                continue;
            }
            let t = t as usize;
            let nv = v[c] + if a >= 4 { DIAGONAL } else { CARDINAL };
            if nv < v[t] {
                v[t] = nv;
                heap.push(nv + h(t), t as u32);
            }
        }
    }
    let mut word = 0;
    for (a, &d) in OFF.iter().enumerate() {
        let n = (CENTRE + d) as usize;
        let nib = if !legal(CENTRE, a) {
            BLOCKED
        } else if !done[n] {
            // cut: its cost-to-go is 3.5 cells worse than the best or more; else no route
            if cut {
                14
            } else {
                BLOCKED
            }
        } else {
            ((v[n] + h(n) - best + 125) / 250).min(14)
        };
        word |= nib << (4 * a);
    }
    word
}

/// A binary min-heap of (key, cell) packed as key << 8 | cell, on a fixed array: every cell is
/// pushed at most once per improvement of its cost-to-go, at most 8 times.
struct Heap {
    items: [u32; PADDED * NUM_ACTIONS],
    len: usize,
}

impl Default for Heap {
    fn default() -> Self {
        Heap { items: [0; PADDED * NUM_ACTIONS], len: 0 }
    }
}

impl Heap {
    #[inline(always)]
    fn push(&mut self, key: u32, cell: u32) {
        let mut i = self.len;
        self.items[i] = key << 8 | cell;
        self.len += 1;
        while i > 0 {
            let parent = (i - 1) / 2;
            if self.items[parent] <= self.items[i] {
                break;
            }
            self.items.swap(parent, i);
            i = parent;
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<(u32, u32)> {
        if self.len == 0 {
            return None;
        }
        let top = self.items[0];
        self.len -= 1;
        self.items[0] = self.items[self.len];
        let mut i = 0;
        loop {
            let (l, r) = (2 * i + 1, 2 * i + 2);
            let mut m = i;
            if l < self.len && self.items[l] < self.items[m] {
                m = l;
            }
            if r < self.len && self.items[r] < self.items[m] {
                m = r;
            }
            if m == i {
                break;
            }
            self.items.swap(m, i);
            i = m;
        }
        Some((top >> 8, top & 0xFF))
    }
}

/// The 8 route floats of a route word: nibble / 15 in action order.
pub fn route_floats(word: u32, out: &mut [f32]) {
    for (a, o) in out.iter_mut().enumerate().take(NUM_ACTIONS) {
        *o = ((word >> (4 * a)) & 15) as f32 * (1.0 / 15.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bellman-Ford by plain iteration over the patch: every free cell takes the best of its 8
    /// moves (outside the patch: octile) until nothing changes; then the word as the module says.
    fn reference(patch: &[u32], k: i32, dx: i32, dy: i32) -> u32 {
        let r = (k - 1) / 2;
        let (gi, gj) = (r + dx, r + dy);
        let inside = |i: i32, j: i32| i >= 0 && j >= 0 && i < k && j < k;
        let blocked = |i: i32, j: i32| inside(i, j) && (patch[((j * k + i) / 32) as usize] >> ((j * k + i) % 32)) & 1 == 1;
        let mut v = vec![u64::MAX; (k * k) as usize];
        let q = |v: &[u64], i: i32, j: i32, a: usize| -> u64 {
            let (ax, ay) = ACTIONS[a];
            let (ti, tj) = (i + ax, j + ay);
            if blocked(ti, tj) || (ax != 0 && ay != 0 && (blocked(i + ax, j) || blocked(i, j + ay))) {
                return u64::MAX;
            }
            let to_go = if inside(ti, tj) { v[(tj * k + ti) as usize] } else { octile(gi - ti, gj - tj) as u64 };
            to_go.saturating_add(if ax != 0 && ay != 0 { DIAGONAL } else { CARDINAL } as u64)
        };
        if inside(gi, gj) && !blocked(gi, gj) {
            v[(gj * k + gi) as usize] = 0;
        }
        loop {
            let mut changed = false;
            for c in 0..(k * k) {
                let (i, j) = (c % k, c / k);
                if blocked(i, j) {
                    continue;
                }
                let best = (0..8).map(|a| q(&v, i, j, a)).min().unwrap().min(v[c as usize]);
                if best < v[c as usize] {
                    v[c as usize] = best;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let qs: Vec<u64> = (0..8).map(|a| q(&v, r, r, a)).collect();
        let best = *qs.iter().min().unwrap();
        (0..8).fold(0, |w, a| {
            let nib = if qs[a] == u64::MAX { BLOCKED } else { ((qs[a] - best + 125) / 250).min(14) as u32 };
            w | nib << (4 * a)
        })
    }

    /// The Dijkstra word equals the plain iteration's on random patches of every side, at
    /// 15-45% obstacles, with goals inside and outside the patch.
    #[test]
    fn route_word_matches_plain_iteration() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut cases = 0;
        for k in [3u32, 5, 7, 9, 11] {
            for _ in 0..400 {
                let density = rng.random_range(0.15..0.45);
                let mut p = [0u32; 4];
                let r = (k - 1) / 2;
                for c in 0..k * k {
                    if c != r * k + r && rng.random::<f64>() < density {
                        p[(c / 32) as usize] |= 1 << (c % 32);
                    }
                }
                let (dx, dy) = (rng.random_range(-20..=20), rng.random_range(-20..=20));
                let (want, got) = (reference(&p, k as i32, dx, dy), route_word(&p, k, dx, dy));
                assert_eq!(got, want, "k {k} patch {p:x?} goal offset ({dx}, {dy}): {got:08x} against {want:08x}");
                cases += 1;
            }
        }
        assert_eq!(cases, 2000);
    }

    fn nibbles(w: u32) -> [u32; 8] {
        std::array::from_fn(|a| (w >> (4 * a)) & 15)
    }

    #[test]
    fn open_patch_prefers_the_straight_move_to_a_goal_east() {
        // [N, S, W, E, NW, NE, SW, SE]; goal 5 east: E 5000, NE/SE 1414 + 4414 (+828), N/S 1000 + 5414
        // (+1414), W 1000 + 6000 (+2000), NW/SW 1414 + 6414 (+2828)
        assert_eq!(nibbles(route_word(&[0; 4], 5, 5, 0)), [6, 6, 8, 0, 11, 3, 11, 3]);
    }

    #[test]
    fn a_wall_across_the_view_sends_the_route_around_it() {
        // 5 x 5, a wall in column 3 from row 0 to row 3: the way east is round its south end
        let mut p = [0u32; 4];
        for j in 0..4 {
            p[0] |= 1 << (j * 5 + 3);
        }
        let n = nibbles(route_word(&p, 5, 6, 0));
        assert_eq!(n[3], BLOCKED, "E into the wall");
        assert_eq!(n[5], BLOCKED, "NE into the wall");
        assert_eq!(n[7], BLOCKED, "SE into the wall");
        assert_eq!(n[1], 0, "S goes round the wall's south end: {n:?}");
        assert!(n[0] > 2 && n[4] > 2, "N and NW lead round the far end, outside the view: {n:?}");
    }
}
