//! Planners: exact A* and the Dijkstra distance field ([`astar`]), the exact reward optimum by
//! value iteration ([`value_iteration`]), ant colony optimisation ([`aco`]), and the exact
//! references among moving obstacles: space-time A* and value iteration over (cell, t mod P)
//! ([`spacetime`]), and the baselines that replan every step on what the scan sees of the movers
//! ([`replan`]).

pub mod aco;
pub mod astar;
pub mod bench;
pub mod freespace;
pub mod replan;
pub mod spacetime;
pub mod value_iteration;

pub use astar::{distance_field, octile, path_length, AStar, SearchResult};

use crate::map::{Grid, Pos};

/// Errors in a planning query: each names the cell and what is wrong with it.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("{what} {pos} is outside the {width}x{height} map")]
    OutOfBounds { what: &'static str, pos: Pos, width: usize, height: usize },
    #[error("{what} {pos} is on an obstacle")]
    OnObstacle { what: &'static str, pos: Pos },
    #[error("goal {goal} is unreachable from start {start}")]
    Unreachable { start: Pos, goal: Pos },
    #[error("goal {goal} is unreachable from start {start} within {horizon} steps (moving obstacles)")]
    UnreachableWithin { start: Pos, goal: Pos, horizon: u32 },
    #[error("{what} {pos} is occupied by a moving obstacle at step {t}")]
    MoverAt { what: &'static str, pos: Pos, t: u32 },
    #[error("unknown algorithm `{0}`")]
    UnknownAlgo(String),
    #[error("{0}")]
    BadParam(String),
}

/// The greedy action among `actions` with values `q(a)`: the lowest index among exact ties (values
/// within 1e-12 of the best), which is the paper's action order. Shared by the value-iteration
/// policies ([`value_iteration`], [`spacetime`]).
pub fn greedy_action(actions: usize, q: impl Fn(usize) -> f64) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for a in 0..actions {
        let v = q(a);
        if v > best.1 + 1e-12 {
            best = (a, v);
        }
    }
    best.0
}

/// Check that `start` and `goal` are free cells inside `grid`.
pub fn check_query(grid: &Grid, start: Pos, goal: Pos) -> Result<(), PlanError> {
    for (what, pos) in [("start", start), ("goal", goal)] {
        if !grid.contains(pos) {
            return Err(PlanError::OutOfBounds { what, pos, width: grid.width(), height: grid.height() });
        }
        if grid.is_blocked(pos) {
            return Err(PlanError::OnObstacle { what, pos });
        }
    }
    Ok(())
}
