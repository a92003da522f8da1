//! Tables of reachable (start, goal) pairs with their optimal lengths, computed on the host.
//! Environments draw their episodes from such a table, so every episode can be scored against
//! the optimum (DESIGN section 3).

use super::{Grid, MapError, Pos, ACTIONS, NUM_ACTIONS};
use crate::plan::{check_query, distance_field, AStar};
use rand::{RngExt, SeedableRng};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// One reachable query and its exact optimal length (8-connected, no corner cutting).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    pub start: Pos,
    pub goal: Pos,
    pub optimal: f32,
}

/// Path cost of `cardinal` straight and `diagonal` diagonal moves in f32, the expression of the
/// env's optimality ratio (`env::path_cost`).
pub fn moves_cost(cardinal: u32, diagonal: u32) -> f32 {
    cardinal as f32 + diagonal as f32 * std::f32::consts::SQRT_2
}

/// Optimal (cardinal, diagonal) move counts from every cell to `goal`, `[height * width]`
/// row-major, `None` for obstacles and cells that do not reach the goal: one Dijkstra with octile
/// costs under the move rules of [`Grid::apply`] without corner cutting (symmetric, so the counts
/// from the goal are the same). Path lengths c + d sqrt 2 with different integer counts differ,
/// so the optimum determines its counts; costs are compared in f64 from the counts (exact far
/// beyond the 4096-cell sides maps may have).
pub fn optimal_moves(grid: &Grid, goal: Pos) -> Vec<Option<(u32, u32)>> {
    let mut best: Vec<Option<(u32, u32)>> = vec![None; grid.len()];
    if !grid.contains(goal) || grid.is_blocked(goal) {
        return best;
    }
    // on the padded mask (a blocked border) neighbours need no bounds tests: cell (x, y) is at
    // (y + 1) * pw + x + 1, and a diagonal (dx, dy) also needs the cells at +dx and +dy * pw free
    let (w, pw) = (grid.width(), grid.width() as isize + 2);
    let blocked = grid.padded_mask();
    let to_cell = |u: usize| (u / pw as usize - 1) * w + u % pw as usize - 1;
    let offsets: [(isize, isize, isize); NUM_ACTIONS] = std::array::from_fn(|a| {
        let (dx, dy) = (ACTIONS[a].0 as isize, ACTIONS[a].1 as isize);
        (dy * pw + dx, dx, dy * pw)
    });
    let mut dist = vec![f64::INFINITY; blocked.len()];
    let mut moves = vec![(0u32, 0u32); blocked.len()];
    let t = (goal.y as usize + 1) * pw as usize + goal.x as usize + 1;
    dist[t] = 0.0;
    // keys: the cost's f64 bits (non-negative floats order as their bits)
    let mut heap = BinaryHeap::from([Reverse((0u64, t as u32))]);
    while let Some(Reverse((key, u))) = heap.pop() {
        let u = u as usize;
        if dist[u].to_bits() < key {
            continue; // a shorter route reached u after this entry was pushed
        }
        let mu = moves[u];
        for (a, &(off, dx, dy)) in offsets.iter().enumerate() {
            let v = (u as isize + off) as usize;
            if blocked[v] || (a >= 4 && (blocked[(u as isize + dx) as usize] || blocked[(u as isize + dy) as usize])) {
                continue;
            }
            let mv = if a < 4 { (mu.0 + 1, mu.1) } else { (mu.0, mu.1 + 1) };
            let dv = mv.0 as f64 + mv.1 as f64 * std::f64::consts::SQRT_2;
            if dv < dist[v] {
                dist[v] = dv;
                moves[v] = mv;
                heap.push(Reverse((dv.to_bits(), v as u32)));
            }
        }
    }
    for (u, d) in dist.iter().enumerate() {
        if d.is_finite() {
            best[to_cell(u)] = Some(moves[u]);
        }
    }
    best
}

/// The pairs a table with a distance range holds: `count` pairs whose optimal length lies in
/// [`min`, `max`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairRange {
    pub count: usize,
    pub min: f64,
    /// `f64::INFINITY` for no upper limit.
    pub max: f64,
}

/// Starts per sampled goal in [`PairTable::in_range`]: count / 16 (at least 1), so a table has
/// pairs toward at least 16 goals where the map allows.
fn starts_per_goal(count: usize) -> usize {
    count.div_ceil(16).max(1)
}

/// Reachable (start, goal) pairs on one map.
#[derive(Clone, Debug, PartialEq)]
pub struct PairTable {
    pub pairs: Vec<Pair>,
}

impl PairTable {
    /// The paper's setting: one fixed start and goal. Errors if either is blocked or outside
    /// the map, or if the goal is unreachable.
    pub fn fixed(grid: &Grid, start: Pos, goal: Pos) -> Result<PairTable, MapError> {
        check_query(grid, start, goal).map_err(|e| MapError::Invalid(e.to_string()))?;
        let r = AStar::new().search(grid, start, goal, false);
        let Some(len) = r.length else {
            return Err(MapError::Invalid(format!("goal {goal} is unreachable from start {start}")));
        };
        Ok(PairTable { pairs: vec![Pair { start, goal, optimal: len as f32 }] })
    }

    /// Every free cell that reaches `goal` (other than the goal) as a start, with the goal:
    /// exploring starts for a fixed-goal task. Cells near the goal appear more often (a start at
    /// path distance d is listed 1 + floor(32 / (1 + d / 2)) times: 22x next to the goal, 3x from
    /// 30 cells away), so the goal's value is learned first and spreads outwards (a reverse
    /// curriculum). Errors if no cell reaches the goal.
    pub fn all_starts(grid: &Grid, goal: Pos) -> Result<PairTable, MapError> {
        let dist = distance_field(grid, goal, false);
        let pairs: Vec<Pair> = (0..grid.len())
            .filter(|&i| dist[i].is_finite() && grid.pos(i) != goal)
            .flat_map(|i| {
                let copies = 1 + (32.0 / (1.0 + dist[i] / 2.0)).floor() as usize;
                std::iter::repeat_n(Pair { start: grid.pos(i), goal, optimal: dist[i] as f32 }, copies)
            })
            .collect();
        if pairs.is_empty() {
            return Err(MapError::Invalid(format!("no free cell reaches the goal {goal}")));
        }
        Ok(PairTable { pairs })
    }

    /// Exactly `range.count` pairs with start != goal whose optimal length lies in [min, max],
    /// drawn from `seed`, with each pair's optimal (cardinal, diagonal) move counts (the second
    /// vector, in pair order). Goals are free cells in a seeded random order; each gets one
    /// [`optimal_moves`] field and gives up to count / 16 (at least 1) distinct starts drawn among
    /// the cells in range, until the table is full. At most max(64, 4 x the goals needed) goals
    /// are tried; if they give fewer pairs than `count` (a range few cells meet), the pairs found
    /// are repeated in order to fill the table, so every table of a bank has the same size.
    /// Errors if no tried goal has a start in range.
    pub fn in_range(grid: &Grid, range: PairRange, seed: u64) -> Result<(PairTable, Vec<(u32, u32)>), MapError> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut goals: Vec<usize> = (0..grid.len()).filter(|&i| !grid.blocked_mask()[i]).collect();
        let per_goal = starts_per_goal(range.count);
        let tries = goals.len().min((4 * range.count.div_ceil(per_goal)).max(64));
        let (mut pairs, mut moves) = (Vec::with_capacity(range.count), Vec::with_capacity(range.count));
        let mut candidates = Vec::new();
        for k in 0..tries {
            if pairs.len() >= range.count {
                break;
            }
            // partial Fisher-Yates: goals[k] is the k-th goal of the seeded order
            let j = rng.random_range(k..goals.len());
            goals.swap(k, j);
            let goal = grid.pos(goals[k]);
            let field = optimal_moves(grid, goal);
            candidates.clear();
            candidates.extend(field.iter().enumerate().filter_map(|(i, m)| {
                let m = (*m)?;
                let len = moves_cost(m.0, m.1) as f64;
                (m != (0, 0) && len >= range.min && len <= range.max).then_some(i)
            }));
            for c in 0..per_goal.min(candidates.len()).min(range.count - pairs.len()) {
                let j = rng.random_range(c..candidates.len());
                candidates.swap(c, j);
                let (start, m) = (grid.pos(candidates[c]), field[candidates[c]].unwrap());
                pairs.push(Pair { start, goal, optimal: moves_cost(m.0, m.1) });
                moves.push(m);
            }
        }
        if pairs.is_empty() {
            return Err(MapError::Invalid(format!(
                "no start/goal pair with optimal length in [{}, {}] on this {}x{} map ({tries} goals tried); widen the pair distance range",
                range.min,
                range.max,
                grid.width(),
                grid.height()
            )));
        }
        let found = pairs.len();
        for i in found..range.count {
            pairs.push(pairs[i % found]);
            moves.push(moves[i % found]);
        }
        Ok((PairTable { pairs }, moves))
    }

    /// Up to `count` distinct random reachable pairs with start != goal and Chebyshev distance
    /// at least `min_distance`, drawn from `seed`. Goals are drawn first; each gets a Dijkstra
    /// field and starts are drawn among the cells it reaches. Errors if no such pair exists.
    pub fn random(grid: &Grid, count: usize, min_distance: u32, seed: u64) -> Result<PairTable, MapError> {
        let free: Vec<Pos> = (0..grid.len()).map(|i| grid.pos(i)).filter(|p| grid.is_free(*p)).collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut pairs = Vec::with_capacity(count);
        let mut seen = std::collections::HashSet::new();
        let goals = free.len().min(count.max(1) * 2).min(64);
        for _ in 0..goals.max(1) * 4 {
            if pairs.len() >= count || free.is_empty() {
                break;
            }
            let goal = free[rng.random_range(0..free.len())];
            let dist = distance_field(grid, goal, false);
            let starts: Vec<Pos> = free
                .iter()
                .copied()
                .filter(|s| dist[grid.index(*s)].is_finite() && s.x.abs_diff(goal.x).max(s.y.abs_diff(goal.y)) >= min_distance.max(1))
                .collect();
            if starts.is_empty() {
                continue;
            }
            let per_goal = count.div_ceil(goals.max(1)).max(1);
            for _ in 0..per_goal {
                if pairs.len() >= count {
                    break;
                }
                let start = starts[rng.random_range(0..starts.len())];
                if seen.insert((start, goal)) {
                    pairs.push(Pair { start, goal, optimal: dist[grid.index(start)] as f32 });
                }
            }
        }
        if pairs.is_empty() {
            return Err(MapError::Invalid(format!(
                "no reachable start/goal pair at Chebyshev distance >= {min_distance} on this {}x{} map",
                grid.width(),
                grid.height()
            )));
        }
        Ok(PairTable { pairs })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::generate::generate;

    fn counts(path: &[Pos]) -> (u32, u32) {
        let d = path.windows(2).filter(|w| w[0].x != w[1].x && w[0].y != w[1].y).count() as u32;
        ((path.len() - 1) as u32 - d, d)
    }

    #[test]
    fn optimal_moves_agree_with_the_distance_field_and_astar() {
        for (size, cov, seed) in [(16, 0.0, 1), (24, 0.2, 2), (32, 0.3, 3), (20, 0.45, 4)] {
            let g = generate(size, cov, seed).unwrap().grid;
            let goal = (0..g.len()).map(|i| g.pos(i)).find(|p| g.is_free(*p)).unwrap();
            let field = optimal_moves(&g, goal);
            let dist = distance_field(&g, goal, false);
            let mut astar = AStar::new();
            for i in 0..g.len() {
                match field[i] {
                    None => assert!(dist[i].is_infinite(), "cell {i}"),
                    Some(m) => {
                        let len = m.0 as f64 + m.1 as f64 * std::f64::consts::SQRT_2;
                        assert!((len - dist[i]).abs() < 1e-9, "cell {i}: {len} vs {}", dist[i]);
                        if i % 7 == 0 {
                            let r = astar.search(&g, g.pos(i), goal, false);
                            assert_eq!(counts(&r.path.unwrap()), m, "cell {i}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn ranged_tables_hold_astar_optima_in_range() {
        let mut astar = AStar::new();
        for (size, cov, seed, min, max) in [(32, 0.2, 5u64, 1.0, 40.0), (24, 0.1, 6, 10.0, 20.0), (32, 0.3, 7, 30.0, f64::INFINITY)] {
            let g = generate(size, cov, seed).unwrap().grid;
            let range = PairRange { count: 64, min, max };
            let (t, moves) = PairTable::in_range(&g, range, seed).unwrap();
            assert_eq!((t.pairs.len(), moves.len()), (64, 64));
            let distinct: std::collections::HashSet<(Pos, Pos)> = t.pairs.iter().map(|p| (p.start, p.goal)).collect();
            assert_eq!(distinct.len(), 64, "a 32x32 map has 64 distinct pairs in range");
            let goals: std::collections::HashSet<Pos> = t.pairs.iter().map(|p| p.goal).collect();
            assert!(goals.len() >= 16, "count / 16 starts per goal: {} goals", goals.len());
            for (p, m) in t.pairs.iter().zip(&moves) {
                assert!(g.is_free(p.start) && g.is_free(p.goal) && p.start != p.goal);
                let r = astar.search(&g, p.start, p.goal, false);
                let len = r.length.unwrap();
                assert!((len - p.optimal as f64).abs() < 1e-4, "{len} vs {}", p.optimal);
                assert_eq!(counts(&r.path.unwrap()), *m);
                assert_eq!(p.optimal, moves_cost(m.0, m.1));
                assert!(p.optimal as f64 >= min && p.optimal as f64 <= max, "{} outside [{min}, {max}]", p.optimal);
            }
            let (again, _) = PairTable::in_range(&g, range, seed).unwrap();
            assert_eq!(again, t, "same seed, same table");
            let (other, _) = PairTable::in_range(&g, range, seed + 1).unwrap();
            assert_ne!(other, t, "another seed, another table");
        }
    }

    #[test]
    fn ranged_tables_fill_by_repeating_and_name_an_empty_range() {
        // a 3x1 corridor: pairs of length 1 or 2 only
        let g = Grid::new(3, 1);
        let (t, moves) = PairTable::in_range(&g, PairRange { count: 10, min: 2.0, max: 2.0 }, 0).unwrap();
        assert_eq!(t.pairs.len(), 10);
        assert!(t.pairs.iter().all(|p| p.optimal == 2.0 && p.start.x.abs_diff(p.goal.x) == 2));
        assert!(moves.iter().all(|m| *m == (2, 0)));
        let e = PairTable::in_range(&g, PairRange { count: 10, min: 3.0, max: 40.0 }, 0).unwrap_err().to_string();
        assert!(e.contains("no start/goal pair with optimal length in [3, 40] on this 3x1 map"), "{e}");
    }
}
