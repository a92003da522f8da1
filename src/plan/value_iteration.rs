//! The exact optimum of the reward (DESIGN section 3): with a fixed goal the environment is a
//! deterministic MDP over cells, so value iteration
//!     V(s) = max_a r(s, a) + gamma(s, a) V(s')   (no bootstrap on terminal transitions)
//! gives the optimal discounted return from every cell and, by a greedy rollout, the
//! reward-optimal path. Learned policies are scored against it (`return_regret`).

use crate::map::{AreaType, Grid, Move, Pos, RewardField, RewardParams, ACTION_COST, NUM_ACTIONS};

/// One transition of the fixed-goal MDP from a non-terminal cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// The cell after the action (unchanged on a collision).
    pub next: Pos,
    pub reward: f64,
    pub gamma: f64,
    /// Goal reached, or a collision when collisions end the episode.
    pub terminal: bool,
    pub collision: bool,
}

/// The deterministic model: rewards and discounts of every (cell, action).
pub struct Model<'a> {
    pub grid: &'a Grid,
    pub field: RewardField,
    pub params: RewardParams,
    pub goal: Pos,
    /// true: a collision ends the episode (default); false: the robot stays and goes on.
    pub collision_ends: bool,
}

impl<'a> Model<'a> {
    pub fn new(grid: &'a Grid, goal: Pos, params: RewardParams, collision_ends: bool) -> Self {
        Model { grid, field: RewardField::new(grid, &params), params, goal, collision_ends }
    }

    /// The transition of action `a` from free cell `p` (not the goal). The step cost is paid
    /// per unit of path length actually moved (none on a collision).
    pub fn step(&self, p: Pos, a: usize) -> Transition {
        let pr = &self.params;
        match self.grid.apply(p, a, false) {
            Move::Collision => Transition {
                next: p,
                reward: pr.r_obstacle as f64,
                gamma: pr.gamma_obstacle as f64,
                terminal: self.collision_ends,
                collision: true,
            },
            Move::To(q) => {
                let area = self.field.area_at(q, self.goal);
                let reward = self.field.reward_at(q, self.goal, pr) as f64 + pr.step_cost as f64 * ACTION_COST[a] as f64;
                Transition { next: q, reward, gamma: pr.gamma(area) as f64, terminal: area == AreaType::Goal, collision: false }
            }
        }
    }
}

/// Optimal values of every cell for one goal.
pub struct ValueTable {
    pub width: usize,
    /// V*(s) per cell, `[height * width]`; 0 for the goal (terminal), obstacles and the cells
    /// that cannot reach the goal.
    pub v: Vec<f64>,
    /// Sweeps until the largest change fell below the tolerance.
    pub sweeps: usize,
}

/// A greedy rollout of the optimal policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    /// Cells visited, start first.
    pub path: Vec<Pos>,
    pub actions: Vec<usize>,
    /// Discounted return sum_t (prod_{k<t} gamma_k) r_t.
    pub ret: f64,
    pub reached_goal: bool,
    pub collided: bool,
    /// Path length (sum of move costs).
    pub length: f64,
}

/// Solve by Gauss-Seidel value iteration, sweeping cells in order of their distance to the goal
/// (forward and backward alternately), until no value changes by more than `1e-10 * max(1, |V|)`
/// or 100000 sweeps. Only the cells that reach the goal are swept: moves are symmetric, so no
/// move leaves the goal's component and the other cells cannot change its values (left to
/// themselves they converge only at the rate gamma, hundreds of sweeps where a pocket of free
/// cells lets the robot wander).
pub fn solve(model: &Model) -> ValueTable {
    let grid = model.grid;
    let dist = super::distance_field(grid, model.goal, false);
    let mut order: Vec<usize> = (0..grid.len()).filter(|&i| dist[i].is_finite() && grid.pos(i) != model.goal).collect();
    order.sort_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(a.cmp(&b)));
    let mut v = vec![0.0f64; grid.len()];
    let mut sweeps = 0;
    while sweeps < 100_000 {
        sweeps += 1;
        let mut change = 0.0f64;
        let forward = sweeps % 2 == 1;
        for k in 0..order.len() {
            let i = order[if forward { k } else { order.len() - 1 - k }];
            let p = grid.pos(i);
            let best = (0..NUM_ACTIONS).map(|a| q_value(model, &v, p, a)).fold(f64::NEG_INFINITY, f64::max);
            change = change.max((best - v[i]).abs() / v[i].abs().max(1.0));
            v[i] = best;
        }
        if change <= 1e-10 {
            break;
        }
    }
    ValueTable { width: grid.width(), v, sweeps }
}

/// Q(p, a) = r + gamma * V(next) (no bootstrap when terminal).
pub fn q_value(model: &Model, v: &[f64], p: Pos, a: usize) -> f64 {
    let t = model.step(p, a);
    if t.terminal {
        t.reward
    } else {
        t.reward + t.gamma * v[model.grid.index(t.next)]
    }
}

impl ValueTable {
    pub fn value(&self, p: Pos) -> f64 {
        self.v[p.y as usize * self.width + p.x as usize]
    }

    /// The greedy action at `p` (lowest index among exact ties, the paper's action order).
    pub fn greedy(&self, model: &Model, p: Pos) -> usize {
        super::greedy_action(NUM_ACTIONS, |a| q_value(model, &self.v, p, a))
    }

    /// Follow the greedy policy from `start` for at most `max_steps` steps, stopping at a
    /// terminal transition or when a cell repeats (a deterministic policy then loops forever).
    pub fn rollout(&self, model: &Model, start: Pos, max_steps: usize) -> Rollout {
        let mut r =
            Rollout { path: vec![start], actions: vec![], ret: 0.0, reached_goal: start == model.goal, collided: false, length: 0.0 };
        if r.reached_goal {
            return r;
        }
        let mut seen = std::collections::HashSet::from([start]);
        let mut discount = 1.0;
        let mut p = start;
        for _ in 0..max_steps {
            let a = self.greedy(model, p);
            let t = model.step(p, a);
            r.ret += discount * t.reward;
            discount *= t.gamma;
            r.actions.push(a);
            if t.collision {
                r.collided = true;
            } else {
                r.length += if a < 4 { 1.0 } else { std::f64::consts::SQRT_2 };
                r.path.push(t.next);
            }
            if t.terminal {
                r.reached_goal = !t.collision;
                break;
            }
            p = t.next;
            if !seen.insert(p) {
                break;
            }
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Preset;

    #[test]
    fn one_step_values_are_exact() {
        // 1x3 corridor, goal at the right end: V(middle) = r_goal, V(left) = 0 + gamma * r_goal
        let g = Grid::new(3, 1);
        let p = Preset::Shortest.params();
        let m = Model::new(&g, Pos::new(2, 0), p, true);
        let t = solve(&m);
        assert!((t.value(Pos::new(1, 0)) - (100.0 - 1.0)).abs() < 1e-9);
        assert!((t.value(Pos::new(0, 0)) - (-1.0 + 0.99 * 99.0)).abs() < 1e-6);
    }
}
