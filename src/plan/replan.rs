//! Replanning baselines among moving obstacles (issue 14): A* and ACO that know the static map
//! but not the movers' trajectories, and replan at every step on what the robot's scan sees.
//!
//! The scan, stated once ([`scan`]): at step t the robot at cell p casts the 8 rays of the
//! environment's observation, one per action in action order. A ray repeats its action from p,
//! at most R = [`RAY_RANGE`] times, and stops before the first cell that is blocked or off the
//! map, before a diagonal step that cuts a corner of static obstacles (the rule of
//! [`Grid::apply`] without corner cutting), and before the first cell that holds a mover at step
//! t. Its length is the number of cells it passed (0..=R); with no movers it is the env's static
//! ray ([`crate::env::bank::ray`]). A mover is *seen* when it is the cell that stopped a ray, so
//! a mover up to R cells away along one of the 8 lines is seen and one off those lines, or behind
//! a wall or another mover, is not. Movers on a diagonal's corner cells do not stop it (the
//! corner rule looks at static obstacles only, as in the collision rule).
//!
//! The replanning loop ([`replan`]), from the start at step 0 until the goal, a collision or the
//! step limit: at step t the robot scans, blocks the mover cells it sees (for this step's plan
//! only: the next step sees afresh), plans from its cell to the goal from scratch on the static
//! map plus those cells (octile A* of [`super::astar`], or ACO of [`super::aco`] seeded with
//! seed + t), and takes the plan's first move. The move is judged by the collision rule of
//! [`spacetime::apply`]: a collision ends the rollout as a failure. When the previous plan's rest
//! is still a legal path on this step's map and no longer than the fresh plan, the robot keeps it
//! (equal-length plans do not flip between ties, and with no movers A* gives its plain path
//! exactly).
//!
//! When no plan exists at a step (the seen movers cut the robot off, or one stands on the goal;
//! for ACO also when no ant arrives), the robot stays on its cell for that step and tries again
//! at the next. With [`ReplanConfig::wait`] that stay is the wait action and counts in
//! [`ReplanResult::waits`]; without it (the default, as the environment has only the 8 moves) it
//! counts in [`ReplanResult::stuck`], a pause the environment's agents cannot take. Either way the
//! stay is judged by the collision rule as a wait: a mover that arrives on the robot's cell is a
//! collision.

use super::aco::{self, AcoParams};
use super::spacetime::{self, SpaceTimeConfig, WAIT};
use super::{check_query, AStar, PlanError};
use crate::env::RAY_RANGE;
use crate::map::{action_between, Grid, Move, Movers, Pos, NUM_ACTIONS};

/// The default step limit on `grid`: 4 (W + H), the environment's default episode limit.
pub fn default_step_limit(grid: &Grid) -> u32 {
    4 * (grid.width() + grid.height()) as u32
}

/// What the scan at one cell and step shows (module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Scan {
    /// Ray lengths in action order, 0..=[`RAY_RANGE`] each, `[8]`.
    pub rays: [u32; NUM_ACTIONS],
    /// The mover cells that stopped a ray, in action order (one per ray at most), `[<= 8]`.
    pub seen: Vec<Pos>,
}

/// The scan from free cell `p` with the movers at `movers_at_t` (their cells at this step).
pub fn scan(grid: &Grid, movers_at_t: &[Pos], p: Pos) -> Scan {
    let mut rays = [0u32; NUM_ACTIONS];
    let mut seen = Vec::new();
    for (a, ray) in rays.iter_mut().enumerate() {
        let mut q = p;
        while *ray < RAY_RANGE {
            match grid.apply(q, a, false) {
                Move::To(r) if movers_at_t.contains(&r) => {
                    seen.push(r);
                    break;
                }
                Move::To(r) => {
                    q = r;
                    *ray += 1;
                }
                Move::Collision => break,
            }
        }
    }
    Scan { rays, seen }
}

/// The planner run at every step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Planner {
    /// Exact octile A* (no corner cutting).
    AStar,
    /// Ant colony optimisation with `params`; step t runs with seed `seed + t`.
    Aco { params: AcoParams, seed: u64 },
}

impl Planner {
    /// `replan-astar` or `replan-aco`, the name results carry.
    pub fn name(&self) -> &'static str {
        match self {
            Planner::AStar => "replan-astar",
            Planner::Aco { .. } => "replan-aco",
        }
    }
}

/// Options of a replanning rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplanConfig {
    /// Steps before the rollout gives up (>= 1); see [`default_step_limit`].
    pub max_steps: u32,
    /// A step without a plan is the wait action (true) or a stuck step (false, the default):
    /// the same stay, counted apart (module docs). Also sets whether the space-time optimum of
    /// [`ReplanResult::optimal_length`] may wait (at no cost).
    pub wait: bool,
}

impl ReplanConfig {
    /// `max_steps` steps, no wait action.
    pub fn new(max_steps: u32) -> Self {
        ReplanConfig { max_steps, wait: false }
    }
}

/// One replanning rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplanResult {
    /// Reached the goal without a collision within the step limit.
    pub success: bool,
    /// A move (or a stay) collided; that step ended the rollout.
    pub collided: bool,
    /// The cell the colliding move went for (the robot's own cell for a stay).
    pub collision: Option<Pos>,
    /// The robot's cell at every step t = 0..=steps that did not collide (a stay repeats the
    /// cell; a collision adds no cell), `[steps + 1]`, or `[steps]` after a collision.
    pub cells: Vec<Pos>,
    /// Steps taken (the colliding step included).
    pub steps: u32,
    /// Length of the moves made: 1 straight, sqrt 2 diagonal (stays move nothing); the path's
    /// cost.
    pub length: f64,
    /// Stays taken as the wait action ([`ReplanConfig::wait`]).
    pub waits: u32,
    /// Stays taken because no plan existed, without a wait action.
    pub stuck: u32,
    /// Steps at which the robot saw at least one mover.
    pub saw_movers: u32,
    /// Space-time A*'s optimal length for the query (the movers known, waits per
    /// [`ReplanConfig::wait`] at no cost, arrival within the step limit); `None` when it has no
    /// path within the limit.
    pub optimal_length: Option<f64>,
    /// length / optimal length, on success when the optimum exists. It can be below 1 only when
    /// the rollout had stuck steps (pauses the no-wait optimum does not get).
    pub length_ratio: Option<f64>,
}

/// The action that goes from `p` to the adjacent cell `q`.
fn action_to(p: Pos, q: Pos) -> usize {
    action_between(p, q).expect("consecutive plan cells are adjacent")
}

/// True when `path` (its first cell included) is a legal path on `grid`: free cells, each step
/// one of the 8 moves without corner cutting.
fn still_legal(grid: &Grid, path: &[Pos]) -> bool {
    grid.is_free(path[0]) && path.windows(2).all(|w| grid.apply(w[0], action_to(w[0], w[1]), false) == Move::To(w[1]))
}

/// Roll out the replanning `planner` from `start` at step 0 to `goal` among `movers` (module
/// docs), and score it against space-time A*.
///
/// Errors: a bad query ([`check_query`]), a mover on the start at step 0, a step limit of 0, bad
/// ACO parameters or a map too large for ACO.
pub fn replan(
    grid: &Grid,
    movers: &Movers,
    start: Pos,
    goal: Pos,
    planner: &Planner,
    cfg: &ReplanConfig,
) -> Result<ReplanResult, PlanError> {
    check_query(grid, start, goal)?;
    if cfg.max_steps == 0 {
        return Err(PlanError::BadParam("replanning step limit 0: give at least 1 step".into()));
    }
    if movers.occupied(start, 0) {
        return Err(PlanError::MoverAt { what: "start", pos: start, t: 0 });
    }
    if let Planner::Aco { params, .. } = planner {
        params.validate()?;
    }
    let traj = movers.trajectories();
    let mut astar = AStar::new();
    let mut r = ReplanResult {
        success: start == goal,
        collided: false,
        collision: None,
        cells: vec![start],
        steps: 0,
        length: 0.0,
        waits: 0,
        stuck: 0,
        saw_movers: 0,
        optimal_length: None,
        length_ratio: None,
    };
    // the plan being followed: its cells from the robot's cell to the goal
    let mut plan: Vec<Pos> = Vec::new();
    let mut p = start;
    let mut t = 0u32;
    while !r.success && t < cfg.max_steps {
        let seen = scan(grid, traj.at(t), p).seen;
        let mut map = grid.clone();
        for &c in &seen {
            map.set_blocked(c, true);
        }
        r.saw_movers += !seen.is_empty() as u32;
        let fresh: Option<Vec<Pos>> = if map.is_blocked(goal) {
            None
        } else {
            match planner {
                Planner::AStar => astar.search(&map, p, goal, false).path,
                Planner::Aco { params, seed } => aco::plan(&map, p, goal, params, seed.wrapping_add(t as u64))?.path,
            }
        };
        // keep the plan's rest when it is still legal and no longer than the fresh one
        let rest = plan.iter().position(|&c| c == p).map(|i| plan[i..].to_vec());
        plan = match (fresh, rest) {
            (Some(f), Some(old)) if still_legal(&map, &old) && super::path_length(&old) <= super::path_length(&f) + 1e-9 => old,
            (Some(f), _) => f,
            (None, _) => Vec::new(),
        };
        let a = match plan.get(1) {
            Some(&q) => action_to(p, q),
            None if cfg.wait => {
                r.waits += 1;
                WAIT
            }
            None => {
                r.stuck += 1;
                WAIT
            }
        };
        r.steps += 1;
        match spacetime::apply(grid, &traj, p, a, t, false) {
            Move::Collision => {
                r.collided = true;
                r.collision = Some(if a == WAIT { p } else { plan[1] });
                break;
            }
            Move::To(q) => {
                r.length += match a {
                    WAIT => 0.0,
                    0..4 => 1.0,
                    _ => std::f64::consts::SQRT_2,
                };
                p = q;
                r.cells.push(q);
                r.success = q == goal;
            }
        }
        t += 1;
    }
    let st = SpaceTimeConfig { wait_cost: cfg.wait.then_some(0.0), horizon: cfg.max_steps, corner_cutting: false };
    r.optimal_length = match spacetime::search(grid, movers, start, goal, &st) {
        Ok(path) => Some(path.length),
        Err(PlanError::UnreachableWithin { .. }) => None,
        Err(e) => return Err(e),
    };
    if r.success {
        r.length_ratio = r.optimal_length.map(|o| if o > 0.0 { r.length / o } else { 1.0 });
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> Grid {
        let (w, h) = (rows[0].len(), rows.len());
        Grid::from_blocked(w, h, rows.iter().flat_map(|r| r.chars().map(|c| c == '@')).collect())
    }

    #[test]
    fn scan_stops_at_walls_movers_and_the_range() {
        let g = grid(&[
            "............", //
            "....@.......",
            "............",
            "............",
            "............",
        ]);
        let p = Pos::new(2, 2);
        // no movers: the env's static rays
        let s = scan(&g, &[], p);
        for a in 0..NUM_ACTIONS {
            assert_eq!(s.rays[a], crate::env::bank::ray(&g, p, a), "action {a}");
        }
        assert!(s.seen.is_empty());
        // E ray (action 3): a mover 4 cells east at (6, 2) stops it after 3 cells and is seen;
        // one further east at (9, 2) behind it is not; one at (3, 0), off every ray, is not;
        // one at (2, 4) two cells south is seen by the S ray (action 1)
        let movers = [Pos::new(6, 2), Pos::new(9, 2), Pos::new(3, 0), Pos::new(2, 4)];
        let s = scan(&g, &movers, p);
        assert_eq!(s.rays[3], 3);
        assert_eq!(s.rays[1], 1);
        assert_eq!(s.seen, vec![Pos::new(2, 4), Pos::new(6, 2)]);
        // NE ray (action 5) from (2, 2): (3, 1) then (4, 0) would cut the corner (4, 1): 1 cell
        assert_eq!(s.rays[5], 1);
        // range R: a mover R + 1 cells away along a ray is not seen, one R cells away is
        let long = Grid::new(12, 1);
        let far = scan(&long, &[Pos::new(RAY_RANGE + 1, 0)], Pos::new(0, 0));
        assert_eq!((far.rays[3], far.seen.len()), (RAY_RANGE, 0));
        let near = scan(&long, &[Pos::new(RAY_RANGE, 0)], Pos::new(0, 0));
        assert_eq!((near.rays[3], near.seen), (RAY_RANGE - 1, vec![Pos::new(RAY_RANGE, 0)]));
        // a mover on a diagonal's corner cell does not stop it
        let open = Grid::new(5, 5);
        let d = scan(&open, &[Pos::new(1, 0)], Pos::new(0, 0));
        assert_eq!(d.rays[7], 4); // SE along the diagonal, not past (1, 0)
                                  // NW from (1, 1) past movers on both corner cells reaches (0, 0); the N and W rays see them
        let d = scan(&open, &[Pos::new(1, 0), Pos::new(0, 1)], Pos::new(1, 1));
        assert_eq!((d.rays[4], d.rays[0], d.rays[2]), (1, 0, 0));
        assert_eq!(d.seen, vec![Pos::new(1, 0), Pos::new(0, 1)]);
    }
}
