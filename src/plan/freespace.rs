//! The free-space replanner: the classical baseline for navigation on a map the robot has not
//! seen (planning with the free-space assumption, the setting of D* and D* Lite). It shows what
//! path length the learned planner's local view allows, on the same unseen-map queries.
//!
//! The robot starts knowing nothing of the map but its size. At every step it senses from its
//! cell ([`sense`]) what the learned planner's observation covers, remembers every cell it has
//! ever sensed, plans octile A* from its cell to the goal on its belief (the cells it has
//! sensed as obstacles are blocked, every other cell counts as free) and takes the plan's first
//! move. It stops at the goal or at the step limit. With [`Memory::None`] it forgets between
//! steps (each plan sees only that step's sensing): the reactive planner the same sensor allows
//! without a map memory, which cycles where a query needs one.
//!
//! The sensing, for a patch side k and a ray range R ([`Sensing`]):
//! - the k x k cells around the robot (the occupancy patch of the observation);
//! - along each of the 8 rays (the scan of the observation: repeat an action from the robot's
//!   cell at most R times, stopping before a blocked cell, the map border or a cut corner), the
//!   cells the ray passed, and, where it stopped inside its range, the cells that stopped it:
//!   the blocked target cell and, on a diagonal, the two corner cells it would pass.
//!
//! The second half senses a little more than the net is given (the net's ray length says that a
//! diagonal step is blocked, not which of its three cells blocks it), and the memory is perfect
//! where the net's is an observation window and visit marks. So the replanner is an optimistic
//! classical reference for the same sensor, not a bound: a learned policy can beat it where it
//! has learned what unseen parts of such maps look like.
//!
//! The first move is always legal: the rays from the robot's cell reveal every cell that could
//! make one of its moves illegal. The belief only ever marks true obstacles, so a reachable goal
//! stays reachable on it and the replanner reaches every reachable goal, given steps enough.

use super::{check_query, path_length, AStar, PlanError};
use crate::env::RAY_RANGE;
use crate::map::{action_between, Grid, Move, Pos, ACTIONS};

/// What the robot senses at each step (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sensing {
    /// Side k of the sensed square around the robot: 0 (none) or odd.
    pub patch: u32,
    /// Ray range R in cells.
    pub ray_range: u32,
}

/// Largest side of the sensed patch a command line may ask for (`eval --freespace-patch`): a
/// 31 x 31 square already covers most of a 32 x 32 map from its middle.
pub const MAX_SENSED_PATCH: u32 = 31;

impl Sensing {
    /// The sensing of a net's observation: its occupancy patch side (0 = none) and the
    /// environment's rays of range [`RAY_RANGE`].
    pub fn of_observation(patch: u32) -> Self {
        Sensing { patch, ray_range: RAY_RANGE }
    }
}

/// What the robot remembers between steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Memory {
    /// Every obstacle it has ever sensed (the replanner of the module docs).
    Perfect,
    /// Nothing: each plan sees only this step's sensing (a reactive planner, which can cycle
    /// between two views and then runs to the step limit).
    None,
}

/// One rollout of the replanner.
#[derive(Clone, Debug, PartialEq)]
pub struct FreespaceResult {
    /// Reached the goal within the step limit.
    pub success: bool,
    /// Cells visited from the start (the goal last on success).
    pub path: Vec<Pos>,
}

impl FreespaceResult {
    /// Path length (1 per straight move, sqrt 2 per diagonal).
    pub fn length(&self) -> f64 {
        path_length(&self.path)
    }

    /// Moves made.
    pub fn steps(&self) -> u32 {
        self.path.len() as u32 - 1
    }
}

/// Mark in `belief` every obstacle that the robot at `p` senses on `grid` (module docs). The
/// belief is a grid of the same size whose blocked cells are the obstacles sensed so far; the
/// patch side is 0 or odd ([`navigate`] checks it).
pub fn sense(grid: &Grid, belief: &mut Grid, p: Pos, sensing: Sensing) {
    let mut mark = |x: i64, y: i64| {
        if grid.in_bounds(x, y) && grid.is_blocked_xy(x, y) {
            belief.set_blocked(Pos::new(x as u32, y as u32), true);
        }
    };
    let r = sensing.patch as i64 / 2;
    for dy in -r..=r {
        for dx in -r..=r {
            mark(p.x as i64 + dx, p.y as i64 + dy);
        }
    }
    for (a, &(dx, dy)) in ACTIONS.iter().enumerate() {
        let mut q = p;
        for _ in 0..sensing.ray_range {
            match grid.apply(q, a, false) {
                Move::To(next) => q = next,
                Move::Collision => {
                    let (x, y) = (q.x as i64, q.y as i64);
                    mark(x + dx as i64, y + dy as i64);
                    if dx != 0 && dy != 0 {
                        mark(x + dx as i64, y);
                        mark(x, y + dy as i64);
                    }
                    break;
                }
            }
        }
    }
}

/// Navigate from `start` to `goal` on `grid`, unseen, for at most `step_limit` moves, with the
/// memory `memory` (module docs). Errors on a start or goal that is off the map or on an
/// obstacle, and on a goal that is unreachable on the true map.
pub fn navigate(
    grid: &Grid,
    start: Pos,
    goal: Pos,
    sensing: Sensing,
    memory: Memory,
    step_limit: u32,
) -> Result<FreespaceResult, PlanError> {
    check_query(grid, start, goal)?;
    if sensing.patch.is_multiple_of(2) && sensing.patch != 0 {
        return Err(PlanError::BadParam(format!("patch = {}: the sensed square needs an odd side (or 0)", sensing.patch)));
    }
    let mut astar = AStar::new();
    if astar.search(grid, start, goal, false).path.is_none() {
        return Err(PlanError::Unreachable { start, goal });
    }
    let mut belief = Grid::new(grid.width(), grid.height());
    let mut path = vec![start];
    let mut p = start;
    while p != goal && path.len() <= step_limit as usize {
        if memory == Memory::None {
            belief = Grid::new(grid.width(), grid.height());
        }
        sense(grid, &mut belief, p, sensing);
        let plan = astar.search(&belief, p, goal, false).path.expect("the belief blocks only true obstacles, so the goal stays reachable");
        let next = plan[1];
        let a = action_between(p, next).expect("consecutive plan cells are one move apart");
        assert_eq!(grid.apply(p, a, false), Move::To(next), "the rays from the robot's cell reveal every blocked move");
        p = next;
        path.push(p);
    }
    Ok(FreespaceResult { success: p == goal, path })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::generate::generate;
    use crate::map::NUM_ACTIONS;
    use crate::plan::octile;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    fn grid(rows: &[&str]) -> Grid {
        let blocked = rows.iter().flat_map(|r| r.chars().map(|c| c == '@')).collect();
        Grid::from_blocked(rows[0].len(), rows.len(), blocked)
    }

    /// The cells `sense` must mark, read off the grid by brute force: every obstacle of the
    /// square, and for each ray the cell(s) that stop it within range, found by testing the
    /// move rule by hand rather than through `Grid::apply`.
    fn sensed_by_hand(g: &Grid, p: Pos, s: Sensing) -> Vec<Pos> {
        let mut out = Vec::new();
        let r = s.patch as i64 / 2;
        for y in 0..g.height() as i64 {
            for x in 0..g.width() as i64 {
                let in_square = (x - p.x as i64).abs() <= r && (y - p.y as i64).abs() <= r && s.patch > 0;
                if g.is_blocked_xy(x, y) && in_square {
                    out.push(Pos::new(x as u32, y as u32));
                }
            }
        }
        for &(dx, dy) in &ACTIONS {
            let (mut x, mut y) = (p.x as i64, p.y as i64);
            for _ in 0..s.ray_range {
                let (nx, ny) = (x + dx as i64, y + dy as i64);
                let corners = if dx != 0 && dy != 0 { vec![(nx, y), (x, ny)] } else { vec![] };
                let stops = g.is_blocked_xy(nx, ny) || corners.iter().any(|&(cx, cy)| g.is_blocked_xy(cx, cy));
                if stops {
                    for (cx, cy) in std::iter::once((nx, ny)).chain(corners) {
                        if g.in_bounds(cx, cy) && g.is_blocked_xy(cx, cy) {
                            out.push(Pos::new(cx as u32, cy as u32));
                        }
                    }
                    break;
                }
                (x, y) = (nx, ny);
            }
        }
        out.sort();
        out.dedup();
        out
    }

    #[test]
    fn sense_marks_the_square_and_what_stops_each_ray() {
        let mut rng = StdRng::seed_from_u64(7);
        for (i, patch) in [0u32, 3, 5, 7].into_iter().cycle().take(40).enumerate() {
            let g = generate(24, 0.25, i as u64).unwrap().grid;
            let free: Vec<Pos> = (0..g.len()).map(|c| g.pos(c)).filter(|&c| g.is_free(c)).collect();
            let p = free[rng.random_range(0..free.len())];
            let s = Sensing { patch, ray_range: rng.random_range(1..=8) };
            let mut belief = Grid::new(g.width(), g.height());
            sense(&g, &mut belief, p, s);
            let mut marked: Vec<Pos> = (0..g.len()).filter(|&c| belief.blocked_mask()[c]).map(|c| belief.pos(c)).collect();
            marked.sort();
            assert_eq!(marked, sensed_by_hand(&g, p, s), "map {i}, cell {p}, {s:?}");
        }
    }

    #[test]
    fn on_an_empty_map_the_path_is_the_octile_optimum() {
        let g = Grid::new(16, 9);
        let r = navigate(&g, Pos::new(1, 7), Pos::new(14, 2), Sensing::of_observation(5), Memory::Perfect, 100).unwrap();
        assert!(r.success);
        assert_eq!(r.steps(), 13);
        assert!((r.length() - octile(Pos::new(1, 7), Pos::new(14, 2))).abs() < 1e-12);
    }

    #[test]
    fn a_dead_end_out_of_sight_costs_a_detour_that_full_sensing_avoids() {
        // The straight line from S to G runs into a pocket open towards S, 7 cells deep, whose
        // back wall is 10 cells from S: out of ray range. The robot walks in, finds the back
        // wall and its corners closed, and must come back out.
        let rows = [
            "................",
            "....@@@@@@@@....",
            "...........@....",
            ".S.........@..G.",
            "...........@....",
            "....@@@@@@@@....",
            "................",
        ];
        let g = grid(&rows);
        let (s, t) = (Pos::new(1, 3), Pos::new(14, 3));
        let optimal = AStar::new().search(&g, s, t, false).length.unwrap();
        let rays_only = navigate(&g, s, t, Sensing { patch: 0, ray_range: 8 }, Memory::Perfect, 200).unwrap();
        assert!(rays_only.success);
        assert!(rays_only.length() > optimal + 6.0, "rays only: {} against optimal {optimal}", rays_only.length());
        // a sensed square that covers the whole map from the start: the first plan is the optimum
        let full = navigate(&g, s, t, Sensing { patch: 31, ray_range: 8 }, Memory::Perfect, 200).unwrap();
        assert!((full.length() - optimal).abs() < 1e-9, "full sensing {} against optimal {optimal}", full.length());
        // without memory the robot forgets the back wall once it is out of range again and
        // walks back in: it cycles and never arrives
        let forgetful = navigate(&g, s, t, Sensing { patch: 0, ray_range: 8 }, Memory::None, 200).unwrap();
        assert!(!forgetful.success && forgetful.steps() == 200, "{:?}", forgetful.path);
        let cycle = &forgetful.path[100..];
        assert!(cycle.iter().any(|p| cycle.iter().filter(|q| *q == p).count() >= 3), "a cell visited again and again");
        // on an empty map memory changes nothing
        let g = Grid::new(16, 9);
        let (a, b) = (Pos::new(1, 7), Pos::new(14, 2));
        let with = navigate(&g, a, b, Sensing::of_observation(5), Memory::Perfect, 100).unwrap();
        assert_eq!(navigate(&g, a, b, Sensing::of_observation(5), Memory::None, 100).unwrap(), with);
    }

    #[test]
    fn reaches_every_reachable_goal_with_legal_moves_and_no_shorter_than_astar() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut astar = AStar::new();
        for i in 0..30u64 {
            let g = generate(32, 0.3, 100 + i).unwrap().grid;
            let free: Vec<Pos> = (0..g.len()).map(|c| g.pos(c)).filter(|&c| g.is_free(c)).collect();
            let (s, t) = (free[rng.random_range(0..free.len())], free[rng.random_range(0..free.len())]);
            let Some(optimal) = astar.search(&g, s, t, false).length else {
                assert_eq!(
                    navigate(&g, s, t, Sensing::of_observation(5), Memory::Perfect, 256),
                    Err(PlanError::Unreachable { start: s, goal: t })
                );
                continue;
            };
            let r = navigate(&g, s, t, Sensing::of_observation(5), Memory::Perfect, 10_000).unwrap();
            assert!(r.success, "map {i}: {s} -> {t}");
            assert!(r.path.windows(2).all(|w| (0..NUM_ACTIONS).any(|a| g.apply(w[0], a, false) == Move::To(w[1]))));
            assert!(r.length() >= optimal - 1e-9, "map {i}: {} < A* {optimal}", r.length());
        }
    }

    #[test]
    fn bad_queries_are_errors() {
        let g = grid(&["..@", "...", "@.."]);
        let s = Sensing::of_observation(3);
        assert_eq!(
            navigate(&g, Pos::new(2, 0), Pos::new(0, 1), s, Memory::Perfect, 9),
            Err(PlanError::OnObstacle { what: "start", pos: Pos::new(2, 0) })
        );
        assert!(matches!(
            navigate(&g, Pos::new(0, 0), Pos::new(5, 1), s, Memory::None, 9),
            Err(PlanError::OutOfBounds { what: "goal", .. })
        ));
        let bad = Sensing { patch: 4, ray_range: 8 };
        assert!(
            matches!(navigate(&g, Pos::new(0, 0), Pos::new(1, 1), bad, Memory::Perfect, 9), Err(PlanError::BadParam(m)) if m.contains("patch = 4"))
        );
    }
}
