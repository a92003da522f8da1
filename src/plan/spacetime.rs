//! Exact references with moving obstacles (issue 14): the collision rule, space-time A* over
//! (cell, t) and value iteration over (cell, t mod P).
//!
//! The collision rule, stated once ([`apply`]): the robot's action between steps t and t+1, from
//! cell a to cell b (b = a for the optional wait), is a collision when
//! - it breaks a static rule of [`Grid::apply`]: b is an obstacle or off the map, or a diagonal
//!   cuts a blocked corner (the corner rule looks at static obstacles only), or
//! - b is a mover's cell at t+1 (this includes waiting while a mover arrives), or
//! - the robot swaps cells with a mover: some mover goes b -> a between t and t+1
//!   ([`hits_mover`]).
//!
//! Nothing else is: the robot may enter the cell a mover has just left, and two diagonal moves
//! that cross (robot (0,0) -> (1,1) while a mover goes (1,0) -> (0,1)) do not collide. The goal is
//! terminal: once the robot is on it, movers no longer matter.

use super::value_iteration::{Rollout, Transition};
use super::{check_query, distance_field, PlanError};
use crate::map::movers::{MoverCritical, Trajectories};
use crate::map::{AreaType, Grid, Move, Movers, Pos, RewardField, RewardParams, ACTION_COST, NUM_ACTIONS};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Index of the optional wait action (stay one step), after the 8 moves.
pub const WAIT: usize = NUM_ACTIONS;

/// The movers' part of the collision rule: the robot going `from` -> `to` between t and t+1
/// collides when `to` is a mover's cell at t+1 or a mover goes `to` -> `from`. `before[m]` and
/// `after[m]` are mover m's cells at t and t+1, `[movers]` each.
pub fn hits_mover(from: Pos, to: Pos, before: &[Pos], after: &[Pos]) -> bool {
    before.iter().zip(after).any(|(&m0, &m1)| m1 == to || (m0 == to && m1 == from))
}

/// The whole collision rule (module docs): action `a` (an index into [`crate::map::ACTIONS`], or
/// [`WAIT`]) from `p` at step `t`, with the movers on `traj`.
pub fn apply(grid: &Grid, traj: &Trajectories, p: Pos, a: usize, t: u32, corner_cutting: bool) -> Move {
    let q = if a == WAIT {
        p
    } else {
        match grid.apply(p, a, corner_cutting) {
            Move::To(q) => q,
            Move::Collision => return Move::Collision,
        }
    };
    let tau = t % traj.period;
    if hits_mover(p, q, traj.at(tau), traj.at(tau + 1)) {
        Move::Collision
    } else {
        Move::To(q)
    }
}

/// Options of a space-time search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpaceTimeConfig {
    /// Cost of the wait action (>= 0); `None` (the default): no wait action, the robot moves at
    /// every step, as the environment's 8 actions do.
    pub wait_cost: Option<f64>,
    /// Latest arrival step searched: a goal not reached by then is unreachable.
    pub horizon: u32,
    /// Allow diagonals past blocked corners (off by default, as everywhere).
    pub corner_cutting: bool,
}

impl SpaceTimeConfig {
    /// 8 moves, no wait, no corner cutting, arrival by step `horizon`.
    pub fn new(horizon: u32) -> Self {
        SpaceTimeConfig { wait_cost: None, horizon, corner_cutting: false }
    }
}

/// A shortest collision-free path among the movers.
#[derive(Clone, Debug, PartialEq)]
pub struct SpaceTimePath {
    /// The robot's cell at every step t = 0..=arrival (a wait repeats the cell), `[arrival + 1]`.
    pub cells: Vec<Pos>,
    /// The action taken at every step, `[arrival]` ([`WAIT`] for a wait).
    pub actions: Vec<usize>,
    pub cardinal: u32,
    pub diagonal: u32,
    pub waits: u32,
    /// Path length: cardinal + diagonal * sqrt 2 (waits move nothing).
    pub length: f64,
    /// What the search minimised: length + waits * wait cost.
    pub cost: f64,
    /// Nodes (cell, t) taken off the open list and expanded.
    pub expanded: usize,
}

impl SpaceTimePath {
    /// The step at which the robot reaches the goal.
    pub fn arrival(&self) -> u32 {
        self.actions.len() as u32
    }
}

struct Rec {
    cell: u32,
    parent: u32,
    action: u8,
    counts: (u32, u32, u32),
}

/// Space-time A*: the cheapest collision-free path from `start` at step 0 to `goal` at any step
/// <= `cfg.horizon`, over the states (cell, t) with the octile heuristic (consistent, so the
/// result is exact). Costs are computed from the move counts (c + d sqrt 2 + w wait), never
/// accumulated, so equal counts give equal bits. Ties go to the earlier arrival. A state
/// (cell, t) is skipped when (cell, t') with t' <= t and t' = t mod P was closed before: from
/// there the same movers follow, with at least as much time left, at no more cost.
///
/// Errors: a bad query ([`check_query`]), a mover on the start at step 0, a wait cost that is
/// negative or not finite, and [`PlanError::UnreachableWithin`] when no path arrives in time.
pub fn search(grid: &Grid, movers: &Movers, start: Pos, goal: Pos, cfg: &SpaceTimeConfig) -> Result<SpaceTimePath, PlanError> {
    check_query(grid, start, goal)?;
    if let Some(w) = cfg.wait_cost {
        if !(w.is_finite() && w >= 0.0) {
            return Err(PlanError::BadParam(format!("wait cost {w} is not a finite number >= 0")));
        }
    }
    if movers.occupied(start, 0) {
        return Err(PlanError::MoverAt { what: "start", pos: start, t: 0 });
    }
    let traj = movers.trajectories();
    let period = traj.period;
    let wait = cfg.wait_cost.unwrap_or(0.0);
    let cost = |(c, d, w): (u32, u32, u32)| c as f64 + d as f64 * SQRT2 + w as f64 * wait;
    let h = |p: Pos| super::octile(p, goal);
    let n_actions = if cfg.wait_cost.is_some() { NUM_ACTIONS + 1 } else { NUM_ACTIONS };
    let mut recs = vec![Rec { cell: grid.index(start) as u32, parent: u32::MAX, action: 0, counts: (0, 0, 0) }];
    // best record of each (cell, t) pushed so far, and the earliest t closed per (cell, t mod P)
    let mut best: HashMap<(u32, u32), u32> = HashMap::from([((recs[0].cell, 0), 0)]);
    let mut closed: HashMap<(u32, u32), u32> = HashMap::new();
    let mut open = BinaryHeap::from([Reverse((h(start).to_bits(), 0u32, 0u32))]);
    let mut expanded = 0;
    while let Some(Reverse((_, t, r))) = open.pop() {
        let (cell, g_counts) = (recs[r as usize].cell, recs[r as usize].counts);
        if best.get(&(cell, t)) != Some(&r) {
            continue; // a cheaper record of (cell, t) came later
        }
        let key = (cell, t % period);
        if closed.get(&key).is_some_and(|&t0| t0 <= t) {
            continue;
        }
        closed.insert(key, t);
        let p = grid.pos(cell as usize);
        if p == goal {
            let (mut cells, mut actions) = (vec![], vec![]);
            let mut k = r;
            while k != u32::MAX {
                let rec = &recs[k as usize];
                cells.push(grid.pos(rec.cell as usize));
                if rec.parent != u32::MAX {
                    actions.push(rec.action as usize);
                }
                k = rec.parent;
            }
            cells.reverse();
            actions.reverse();
            let (c, d, w) = g_counts;
            return Ok(SpaceTimePath {
                cells,
                actions,
                cardinal: c,
                diagonal: d,
                waits: w,
                length: cost((c, d, 0)),
                cost: cost(g_counts),
                expanded,
            });
        }
        expanded += 1;
        if t >= cfg.horizon {
            continue;
        }
        for a in 0..n_actions {
            let Move::To(q) = apply(grid, &traj, p, a, t, cfg.corner_cutting) else { continue };
            let (c, d, w) = g_counts;
            let counts = if a == WAIT {
                (c, d, w + 1)
            } else if a < 4 {
                (c + 1, d, w)
            } else {
                (c, d + 1, w)
            };
            let (qi, t1) = (grid.index(q) as u32, t + 1);
            if closed.get(&(qi, t1 % period)).is_some_and(|&t0| t0 <= t1) {
                continue;
            }
            let g = cost(counts);
            if best.get(&(qi, t1)).is_some_and(|&k| cost(recs[k as usize].counts) <= g) {
                continue;
            }
            let k = recs.len() as u32;
            recs.push(Rec { cell: qi, parent: r, action: a as u8, counts });
            best.insert((qi, t1), k);
            open.push(Reverse(((g + h(q)).to_bits(), t1, k)));
        }
    }
    Err(PlanError::UnreachableWithin { start, goal, horizon: cfg.horizon })
}

/// Largest number of states (cell, t mod P) value iteration takes on.
pub const MAX_STATES: usize = 1 << 24;

/// The fixed-goal MDP among movers: its state is (cell, t mod P), so it is stationary and
/// value iteration solves it exactly. Rewards and discounts are today's (DESIGN section 3) on
/// the reward field at the step the robot arrives: static part + movers' part
/// ([`MoverCritical`]); a collision follows the rule of [`apply`].
pub struct SpaceTimeModel<'a> {
    pub grid: &'a Grid,
    pub field: RewardField,
    pub params: RewardParams,
    pub goal: Pos,
    /// true: a collision ends the episode (default); false: the robot stays and goes on.
    pub collision_ends: bool,
    /// Offer the wait action ([`WAIT`]): the robot stays, with the reward and discount of its
    /// cell at t+1 and no step cost (it moves no length).
    pub wait: bool,
    pub traj: Trajectories,
    pub critical: MoverCritical,
}

impl<'a> SpaceTimeModel<'a> {
    pub fn new(grid: &'a Grid, movers: &Movers, goal: Pos, params: RewardParams, collision_ends: bool, wait: bool) -> Self {
        SpaceTimeModel {
            grid,
            field: RewardField::new(grid, &params),
            params,
            goal,
            collision_ends,
            wait,
            traj: movers.trajectories(),
            critical: MoverCritical::new(&params),
        }
    }

    /// Number of actions: 8, or 9 with the wait.
    pub fn actions(&self) -> usize {
        NUM_ACTIONS + self.wait as usize
    }

    /// Joint period P of the movers.
    pub fn period(&self) -> u32 {
        self.traj.period
    }

    /// Area type and reward of free cell `q` (not the goal) at step t: static part + movers' part.
    pub fn area_reward(&self, q: Pos, t: u32) -> (AreaType, f32) {
        let i = self.grid.index(q);
        MoverCritical::combine(self.field.area[i], self.field.reward[i], self.critical.part(q, self.traj.at(t)))
    }

    /// The transition of action `a` from free cell `p` (not the goal) at step `t`. The step
    /// cost is paid per unit of path length actually moved (none on a collision or a wait).
    pub fn step(&self, p: Pos, a: usize, t: u32) -> Transition {
        let pr = &self.params;
        match apply(self.grid, &self.traj, p, a, t, false) {
            Move::Collision => Transition {
                next: p,
                reward: pr.r_obstacle as f64,
                gamma: pr.gamma_obstacle as f64,
                terminal: self.collision_ends,
                collision: true,
            },
            Move::To(q) => {
                let moved = if a == WAIT { 0.0 } else { pr.step_cost as f64 * ACTION_COST[a] as f64 };
                let (area, r) = if q == self.goal { (AreaType::Goal, pr.r_goal) } else { self.area_reward(q, t.wrapping_add(1)) };
                Transition {
                    next: q,
                    reward: r as f64 + moved,
                    gamma: pr.gamma(area) as f64,
                    terminal: area == AreaType::Goal,
                    collision: false,
                }
            }
        }
    }

    /// Q((p, t), a) = r + gamma * V(next, t + 1) (no bootstrap when terminal); `v` as in
    /// [`SpaceTimeValues::v`].
    pub fn q_value(&self, v: &[f64], p: Pos, a: usize, t: u32) -> f64 {
        let tr = self.step(p, a, t);
        if tr.terminal {
            tr.reward
        } else {
            let tau1 = (t % self.traj.period + 1) % self.traj.period;
            tr.reward + tr.gamma * v[tau1 as usize * self.grid.len() + self.grid.index(tr.next)]
        }
    }
}

/// Optimal values of every state (cell, t mod P) for one goal.
pub struct SpaceTimeValues {
    pub width: usize,
    /// Cells of the map, width * height.
    pub cells: usize,
    pub period: u32,
    /// V*(cell, tau), `[period * height * width]`, index `tau * cells + y * width + x`; 0 for the
    /// goal, obstacles and cells outside the goal's static component.
    pub v: Vec<f64>,
    pub sweeps: usize,
}

/// Solve by Gauss-Seidel value iteration, as [`super::value_iteration::solve`] does: the cells of
/// the goal's static component in order of their distance to the goal (forward and backward
/// alternately), and within a cell the phases tau = P-1 down to 0, until no value changes by
/// more than `1e-10 * max(1, |V|)` or 100000 sweeps. With no movers and no wait this is the same
/// computation as the static solver's, value for value.
pub fn solve(model: &SpaceTimeModel) -> Result<SpaceTimeValues, PlanError> {
    let grid = model.grid;
    let period = model.traj.period as usize;
    let states = grid.len().saturating_mul(period);
    if states > MAX_STATES {
        return Err(PlanError::BadParam(format!(
            "value iteration over (cell, t mod P): {} cells x period {period} = {states} states is above the limit of {MAX_STATES}",
            grid.len()
        )));
    }
    let dist = distance_field(grid, model.goal, false);
    let mut order: Vec<usize> = (0..grid.len()).filter(|&i| dist[i].is_finite() && grid.pos(i) != model.goal).collect();
    order.sort_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(a.cmp(&b)));
    let mut v = vec![0.0f64; states];
    let mut sweeps = 0;
    while sweeps < 100_000 {
        sweeps += 1;
        let mut change = 0.0f64;
        let forward = sweeps % 2 == 1;
        for k in 0..order.len() {
            let i = order[if forward { k } else { order.len() - 1 - k }];
            let p = grid.pos(i);
            for tau in (0..period).rev() {
                let best = (0..model.actions()).map(|a| model.q_value(&v, p, a, tau as u32)).fold(f64::NEG_INFINITY, f64::max);
                let j = tau * grid.len() + i;
                change = change.max((best - v[j]).abs() / v[j].abs().max(1.0));
                v[j] = best;
            }
        }
        if change <= 1e-10 {
            break;
        }
    }
    Ok(SpaceTimeValues { width: grid.width(), cells: grid.len(), period: model.traj.period, v, sweeps })
}

impl SpaceTimeValues {
    /// V*(p, t).
    pub fn value(&self, p: Pos, t: u32) -> f64 {
        self.v[(t % self.period) as usize * self.cells + p.y as usize * self.width + p.x as usize]
    }

    /// The greedy action at (p, t) (lowest index among exact ties, the paper's action order,
    /// then the wait).
    pub fn greedy(&self, model: &SpaceTimeModel, p: Pos, t: u32) -> usize {
        super::greedy_action(model.actions(), |a| model.q_value(&self.v, p, a, t))
    }

    /// Follow the greedy policy from `start` at step 0 for at most `max_steps` steps, stopping
    /// at a terminal transition or when a state (cell, t mod P) repeats. `path` gets the cell
    /// after every step that is not a collision (a wait repeats it); `length` counts moves only.
    pub fn rollout(&self, model: &SpaceTimeModel, start: Pos, max_steps: usize) -> Rollout {
        let mut r =
            Rollout { path: vec![start], actions: vec![], ret: 0.0, reached_goal: start == model.goal, collided: false, length: 0.0 };
        if r.reached_goal {
            return r;
        }
        let period = model.traj.period;
        let mut seen = std::collections::HashSet::from([(start, 0u32)]);
        let mut discount = 1.0;
        let mut p = start;
        for step in 0..max_steps as u32 {
            let t = step % period;
            let a = self.greedy(model, p, t);
            let tr = model.step(p, a, t);
            r.ret += discount * tr.reward;
            discount *= tr.gamma;
            r.actions.push(a);
            if tr.collision {
                r.collided = true;
            } else {
                r.length += if a == WAIT {
                    0.0
                } else if a < 4 {
                    1.0
                } else {
                    SQRT2
                };
                r.path.push(tr.next);
            }
            if tr.terminal {
                r.reached_goal = !tr.collision;
                break;
            }
            p = tr.next;
            if !seen.insert((p, (t + 1) % period)) {
                break;
            }
        }
        r
    }
}
