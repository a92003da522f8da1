//! Tables of reachable (start, goal) pairs with their optimal lengths, computed on the host.
//! Environments draw their episodes from such a table, so every episode can be scored against
//! the optimum (DESIGN section 3).

use super::{Grid, MapError, Pos};
use crate::plan::{check_query, distance_field, AStar};
use rand::{RngExt, SeedableRng};

/// One reachable query and its exact optimal length (8-connected, no corner cutting).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    pub start: Pos,
    pub goal: Pos,
    pub optimal: f32,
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
