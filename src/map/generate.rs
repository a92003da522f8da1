//! The seeded map generator: square N x N maps at a given obstacle coverage, with a start and
//! a goal far apart that are connected (DESIGN section 2).

use super::{Grid, MapError, Pos, MAX_SIDE};
use crate::plan::AStar;
use rand::{seq::SliceRandom, SeedableRng};

/// A generated map with its scenario.
#[derive(Clone, Debug)]
pub struct Generated {
    pub grid: Grid,
    pub start: Pos,
    pub goal: Pos,
    /// Exact optimal length from start to goal.
    pub optimal: f64,
    /// Which attempt (0-based) produced the map: earlier ones had start and goal disconnected.
    pub attempt: u32,
}

/// Generate an `size` x `size` map with `round(coverage * size^2)` obstacle cells placed
/// uniformly at random from `seed`. The start is the free cell nearest the top-left corner and
/// the goal the free cell nearest the bottom-right corner (as in the paper's figures), both in
/// the same connected component and at Chebyshev distance >= size/2; an attempt that fails this
/// is redrawn (up to 1000 attempts, each from the same seeded stream).
pub fn generate(size: usize, coverage: f64, seed: u64) -> Result<Generated, MapError> {
    if !(2..=MAX_SIDE).contains(&size) {
        return Err(MapError::Invalid(format!("--size {size} is out of range (2..={MAX_SIDE})")));
    }
    if !(0.0..=0.6).contains(&coverage) || coverage.is_nan() {
        return Err(MapError::Invalid(format!("--coverage {coverage} is out of range (0..=0.6)")));
    }
    let cells = size * size;
    let obstacles = (coverage * cells as f64).round() as usize;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut astar = AStar::new();
    let mut order: Vec<usize> = (0..cells).collect();
    for attempt in 0..1000 {
        order.shuffle(&mut rng);
        let mut blocked = vec![false; cells];
        for &i in &order[..obstacles] {
            blocked[i] = true;
        }
        let grid = Grid::from_blocked(size, size, blocked);
        let nearest = |cx: f64, cy: f64| {
            (0..cells).filter(|&i| !grid.blocked_mask()[i]).map(|i| grid.pos(i)).min_by(|a, b| {
                let da = (a.x as f64 - cx).powi(2) + (a.y as f64 - cy).powi(2);
                let db = (b.x as f64 - cx).powi(2) + (b.y as f64 - cy).powi(2);
                da.total_cmp(&db).then(a.cmp(b))
            })
        };
        let far = (size - 1) as f64;
        let (Some(start), Some(goal)) = (nearest(0.0, 0.0), nearest(far, far)) else { continue };
        if start.x.abs_diff(goal.x).max(start.y.abs_diff(goal.y)) < (size / 2) as u32 {
            continue;
        }
        if let Some(optimal) = astar.search(&grid, start, goal, false).length {
            return Ok(Generated { grid, start, goal, optimal, attempt });
        }
    }
    Err(MapError::Invalid(format!(
        "no connected start/goal pair in 1000 attempts at coverage {coverage} on a {size}x{size} map; lower the coverage"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_maps_have_the_coverage_and_a_connected_far_pair() {
        for (size, cov, seed) in [(10, 0.1, 1), (20, 0.3, 7), (32, 0.2, 3)] {
            let g = generate(size, cov, seed).unwrap();
            let want = (cov * (size * size) as f64).round() as usize;
            assert_eq!(size * size - g.grid.free_cells(), want);
            assert!(g.grid.is_free(g.start) && g.grid.is_free(g.goal));
            assert!(g.start.x.abs_diff(g.goal.x).max(g.start.y.abs_diff(g.goal.y)) >= (size / 2) as u32);
            let again = generate(size, cov, seed).unwrap();
            assert_eq!(again.grid, g.grid, "same seed, same map");
            assert!(g.optimal >= crate::plan::octile(g.start, g.goal) - 1e-9);
        }
        assert!(generate(1, 0.1, 0).is_err());
        assert!(generate(10, 0.95, 0).unwrap_err().to_string().contains("--coverage"));
    }
}
