//! The seeded map generator: square N x N maps at a given obstacle coverage, with a start and
//! a goal far apart that are connected (DESIGN section 2).

use super::movers::{path_step_ok, Mode, Mover, Movers, MAX_MOVERS};
use super::{Grid, MapError, Pos, ACTIONS, MAX_SIDE};
use crate::plan::spacetime::{self, SpaceTimeConfig};
use crate::plan::AStar;
use rand::{seq::SliceRandom, RngExt, SeedableRng};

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

/// Path lengths of generated bounce movers: their periods 2 (n - 1) = 2, 4, 6, 8, 12, 16, 24 all
/// divide 48.
const BOUNCE_CELLS: [usize; 7] = [2, 3, 4, 5, 7, 9, 13];
/// Sides of the squares generated loop movers go round: perimeters 4 (s - 1) = 4, 8, 12, 16, 24.
const LOOP_SIDES: [u32; 5] = [2, 3, 4, 5, 7];
/// Every generated period divides this, so a generated set's joint period does too.
pub const GENERATED_PERIOD: u32 = 48;

/// `count` movers for the generated map `g`, deterministic from `seed` (a stream of its own, so
/// the map does not depend on whether movers are drawn). Each is drawn at random: with
/// probability 3/4 a `bounce` along a straight run of 2-13 free cells in one of the 8 directions
/// (each step a legal move), else a `loop` round the border of a free square of side 2-7; its
/// phase uniform over its period. Paths never touch the start or the goal, and a mover is kept
/// only when space-time A* still reaches the goal from the start (8 moves, no wait) within the
/// environment's default step limit 4 (W + H) with it and the movers before it; otherwise it is
/// redrawn, up to 1000 draws per mover. Every period divides [`GENERATED_PERIOD`].
pub fn generate_movers(g: &Generated, count: usize, seed: u64) -> Result<Movers, MapError> {
    if count > MAX_MOVERS {
        return Err(MapError::Invalid(format!("--movers {count} is above the maximum of {MAX_MOVERS}")));
    }
    let grid = &g.grid;
    let (w, h) = (grid.width() as u32, grid.height() as u32);
    let mut rng = rand::rngs::StdRng::seed_from_u64(mix(seed ^ u64::from_le_bytes(*b"movers\0\0")));
    let free: Vec<Pos> = (0..grid.len()).map(|i| grid.pos(i)).filter(|&p| grid.is_free(p) && p != g.start && p != g.goal).collect();
    let usable = |p: Pos| grid.contains(p) && grid.is_free(p) && p != g.start && p != g.goal;
    let horizon = 4 * (w + h);
    let mut movers: Vec<Mover> = Vec::with_capacity(count);
    let mut draws = 0;
    while movers.len() < count && !free.is_empty() {
        draws += 1;
        if draws > 1000 * (movers.len() + 1) {
            break;
        }
        let (mode, path) = if rng.random_range(0..4) == 0 {
            let s = LOOP_SIDES[rng.random_range(0..LOOP_SIDES.len())];
            if s > w || s > h {
                continue;
            }
            let (x0, y0) = (rng.random_range(0..=w - s), rng.random_range(0..=h - s));
            let e = s - 1;
            let mut path: Vec<Pos> = (0..e).map(|i| Pos::new(x0 + i, y0)).collect();
            path.extend((0..e).map(|i| Pos::new(x0 + e, y0 + i)));
            path.extend((0..e).map(|i| Pos::new(x0 + e - i, y0 + e)));
            path.extend((0..e).map(|i| Pos::new(x0, y0 + e - i)));
            (Mode::Loop, path)
        } else {
            let n = BOUNCE_CELLS[rng.random_range(0..BOUNCE_CELLS.len())];
            let (dx, dy) = ACTIONS[rng.random_range(0..ACTIONS.len())];
            let mut path = vec![free[rng.random_range(0..free.len())]];
            for _ in 1..n {
                let last = path[path.len() - 1];
                let (x, y) = (last.x as i64 + dx as i64, last.y as i64 + dy as i64);
                if !grid.in_bounds(x, y) {
                    break;
                }
                path.push(Pos::new(x as u32, y as u32));
            }
            if path.len() < n {
                continue; // ran off the map: its period would not divide 48
            }
            (Mode::Bounce, path)
        };
        let legal = path.len() > 1
            && path.iter().all(|&p| usable(p))
            && path.windows(2).all(|s| path_step_ok(grid, s[0], s[1]).is_ok())
            && (mode == Mode::Bounce || path_step_ok(grid, path[path.len() - 1], path[0]).is_ok());
        if !legal {
            continue;
        }
        let period = match mode {
            Mode::Bounce => 2 * (path.len() as u32 - 1),
            Mode::Loop => path.len() as u32,
        };
        let phase = rng.random_range(0..period);
        let mover = Mover::new(grid, mode, phase, path).map_err(|e| MapError::Invalid(format!("generated mover: {e}")))?;
        movers.push(mover);
        let trial = Movers::new(movers.clone()).map_err(|e| MapError::Invalid(format!("generated movers: {e}")))?;
        if spacetime::search(grid, &trial, g.start, g.goal, &SpaceTimeConfig::new(horizon)).is_err() {
            movers.pop();
        } else {
            draws = 0;
        }
    }
    if movers.len() < count {
        return Err(MapError::Invalid(format!(
            "placed only {} of {count} movers on this {w}x{h} map (each redrawn up to 1000 times); use fewer movers or a lower coverage",
            movers.len()
        )));
    }
    Movers::new(movers).map_err(|e| MapError::Invalid(format!("generated movers: {e}")))
}

/// The seed stream a generated map belongs to. Training maps and held-out evaluation maps are
/// drawn from different streams of the same run seed, so no evaluation map is a training map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedStream {
    /// Maps a run trains on (generation g, map i).
    Train,
    /// Held-out maps (validation during training, evaluation suites).
    Eval,
}

/// SplitMix64 finaliser: a bijective mix of 64 bits.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of map `index` of `generation` in `stream` of the run seed `seed`: a hash chain of
/// (seed, stream tag, generation, index) whose lowest bit is the stream (0 = `train`, 1 =
/// `eval`), so a training seed never equals an evaluation seed. The same four numbers give the
/// same seed on every machine (a resumed run regenerates its maps exactly).
pub fn stream_seed(seed: u64, stream: SeedStream, generation: u64, index: u64) -> u64 {
    let (tag, bit) = match stream {
        SeedStream::Train => (u64::from_le_bytes(*b"train\0\0\0"), 0),
        SeedStream::Eval => (u64::from_le_bytes(*b"eval\0\0\0\0"), 1),
    };
    (mix(mix(mix(seed ^ tag) ^ generation) ^ index) << 1) | bit
}

/// Square maps with sides and obstacle coverages drawn uniformly in ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapRange {
    pub size_min: usize,
    pub size_max: usize,
    pub coverage_min: f64,
    pub coverage_max: f64,
}

/// A map of `range` from `seed`: the side uniform in size_min..=size_max (`size` forces it), the
/// coverage uniform in [coverage_min, coverage_max], both drawn from `seed`, then [`generate`]
/// with a seed drawn after them.
pub fn generate_in(range: &MapRange, size: Option<usize>, seed: u64) -> Result<Grid, MapError> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let side = rng.random_range(range.size_min..=range.size_max.max(range.size_min));
    let coverage = range.coverage_min + rng.random::<f64>() * (range.coverage_max - range.coverage_min).max(0.0);
    Ok(generate(size.unwrap_or(side), coverage, rng.random::<u64>())?.grid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_seeds_are_deterministic_and_the_streams_disjoint() {
        let a = stream_seed(7, SeedStream::Train, 3, 11);
        assert_eq!(a, stream_seed(7, SeedStream::Train, 3, 11));
        assert_eq!(a & 1, 0);
        assert_eq!(stream_seed(7, SeedStream::Eval, 3, 11) & 1, 1);
        let mut seen = std::collections::HashSet::new();
        for seed in 0..4 {
            for g in 0..8 {
                for i in 0..64 {
                    assert!(seen.insert(stream_seed(seed, SeedStream::Train, g, i)));
                    assert!(seen.insert(stream_seed(seed, SeedStream::Eval, g, i)));
                }
            }
        }
        let range = MapRange { size_min: 24, size_max: 32, coverage_min: 0.1, coverage_max: 0.3 };
        let mut sides = std::collections::BTreeSet::new();
        for i in 0..40 {
            let g = generate_in(&range, None, stream_seed(1, SeedStream::Train, 0, i)).unwrap();
            assert_eq!(g.width(), g.height());
            assert!((24..=32).contains(&g.width()));
            assert!(g.coverage() > 0.1 - 0.01 && g.coverage() < 0.3 + 0.01, "{}", g.coverage());
            sides.insert(g.width());
        }
        assert!(sides.len() >= 5, "sides drawn across the range: {sides:?}");
        assert_eq!(generate_in(&range, Some(32), 5).unwrap().width(), 32);
    }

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

    #[test]
    fn generated_movers_pass_the_sidecar_checks_and_leave_the_goal_reachable() {
        let mut modes = std::collections::HashSet::new();
        for (size, cov, seed, k) in [(16, 0.1, 1, 4), (24, 0.2, 7, 8), (20, 0.0, 3, 6)] {
            let g = generate(size, cov, seed).unwrap();
            let m = generate_movers(&g, k, seed).unwrap();
            assert_eq!(m.len(), k);
            assert_eq!(GENERATED_PERIOD % m.period(), 0, "joint period {}", m.period());
            // what the sidecar writer writes, the parser reads back with all its checks
            let text = super::super::movers::movers_to_string(&m);
            let back = super::super::movers::parse_movers("gen.movers", text.as_bytes(), &g.grid).unwrap();
            assert_eq!(back, m);
            for mv in m.movers() {
                assert!(!mv.path().contains(&g.start) && !mv.path().contains(&g.goal));
                assert!(mv.path().len() >= 2);
                modes.insert(mv.mode());
            }
            let cfg = SpaceTimeConfig::new(4 * 2 * size as u32);
            let found = spacetime::search(&g.grid, &m, g.start, g.goal, &cfg).unwrap();
            assert!(found.length >= g.optimal - 1e-9);
            assert_eq!(generate_movers(&g, k, seed).unwrap(), m, "same seed, same movers");
            // the map does not depend on the movers
            assert_eq!(generate(size, cov, seed).unwrap().grid, g.grid);
        }
        assert_eq!(modes.len(), 2, "both modes drawn: {modes:?}");
        // a 5x1 corridor: every mover on it cuts the start from the goal
        let corridor = Generated { grid: Grid::new(5, 1), start: Pos::new(0, 0), goal: Pos::new(4, 0), optimal: 4.0, attempt: 0 };
        assert_eq!(
            generate_movers(&corridor, 1, 0).unwrap_err().to_string(),
            "placed only 0 of 1 movers on this 5x1 map (each redrawn up to 1000 times); use fewer movers or a lower coverage"
        );
        assert!(generate_movers(&corridor, 0, 0).unwrap().is_empty());
        assert!(generate_movers(&corridor, 300, 0).unwrap_err().to_string().contains("above the maximum of 256"));
    }
}
