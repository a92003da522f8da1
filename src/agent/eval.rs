//! Greedy evaluation: roll out the learned policy (epsilon = 0, the main net in eval mode) from
//! a start to a goal with the env's own step function, and score it twice (DESIGN section 3):
//! `length_ratio` = path length / A* optimum and `return_regret` = (V*(start) - G) /
//! max(|V*(start)|, 1), with G the discounted return of the rollout and V* from value iteration.

use super::replay::Ring;
use super::AgentError;
use crate::env::{Collision, EnvConfig, EnvCpu, MapBank, OBS_DIM};
use crate::map::pairs::PairTable;
use crate::map::{Grid, Move, Pos, Preset};
use crate::nn::{cpu, NetSpec};
use crate::plan::value_iteration::{self, Model};
use crate::plan::AStar;
use serde::Serialize;

/// One step of a greedy rollout, as `gridnav eval --trace` writes it.
#[derive(Clone, Debug, Serialize)]
pub struct TraceStep {
    pub x: u32,
    pub y: u32,
    /// The n x 11 observation window fed to the net.
    pub window: Vec<Vec<f32>>,
    /// The net's 8 Q-values (reward units times the run's `reward_scale`).
    pub q: Vec<f32>,
    /// The exact optimal Q*(cell, a) of value iteration for the 8 actions, in reward units:
    /// the learned values should be `reward_scale` times these.
    pub q_star: Vec<f64>,
    pub action: u32,
    pub reward: f32,
    pub gamma: f32,
}

/// The result of one greedy rollout, scored.
#[derive(Clone, Debug, Serialize)]
pub struct EvalResult {
    pub success: bool,
    pub collided: bool,
    /// Cells visited from the start (the goal last on success).
    pub path: Vec<Pos>,
    pub steps: u32,
    /// Path length (1 per straight move, sqrt 2 per diagonal).
    pub length: f64,
    /// A* shortest length.
    pub optimal_length: f64,
    /// length / optimal_length (only meaningful on success).
    pub length_ratio: f64,
    /// Discounted return sum_t (prod_{k<t} gamma_k) r_t of the rollout.
    #[serde(rename = "return")]
    pub ret: f64,
    /// V*(start) of value iteration for the same reward.
    pub optimal_return: f64,
    /// (V* - G) / max(|V*|, 1).
    pub return_regret: f64,
    /// Whether the value-iteration optimum itself reaches the goal.
    pub optimum_reaches_goal: bool,
    #[serde(skip)]
    pub trace: Vec<TraceStep>,
}

/// One evaluation query: a map, a start and a goal, under a reward preset, a collision rule,
/// an episode step limit (0 = 4 (W + H), as the env) and the goal features' scale.
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    pub grid: &'a Grid,
    pub start: Pos,
    pub goal: Pos,
    pub preset: Preset,
    pub collision: Collision,
    pub step_limit: u32,
    /// Scale of the goal features (cells; 0 = over the map's size), as the run trained with.
    pub goal_scale: f32,
}

impl<'a> Query<'a> {
    /// The query from `start` to `goal` on `grid` under a run's config.
    pub fn new(grid: &'a Grid, start: Pos, goal: Pos, cfg: &super::TrainConfig) -> Self {
        Query { grid, start, goal, preset: cfg.preset, collision: cfg.collision, step_limit: cfg.step_limit, goal_scale: cfg.goal_scale }
    }

    /// The step limit the env applies on this map.
    pub fn effective_limit(&self) -> u32 {
        step_limit_on(self.step_limit, self.grid)
    }
}

/// The episode step limit on `grid`: `step_limit`, or 4 (W + H) when it is 0 (as the env).
pub fn step_limit_on(step_limit: u32, grid: &Grid) -> u32 {
    if step_limit > 0 {
        step_limit
    } else {
        4 * (grid.width() + grid.height()) as u32
    }
}

/// The reference numbers of one (map, start, goal, reward): A* length and V*(start).
#[derive(Clone, Debug)]
pub struct Reference {
    pub optimal_length: f64,
    pub optimal_return: f64,
    pub optimum_reaches_goal: bool,
    /// The path of the value-iteration optimum's greedy rollout (start first; it ends at the
    /// goal only when `optimum_reaches_goal`) and its length (sum of move costs).
    pub optimum_path: Vec<Pos>,
    pub optimum_length: f64,
    pub astar_path: Vec<Pos>,
    /// V* of every cell `[H * W]` (row-major), for Q* in traces.
    pub v_star: Vec<f64>,
}

impl Reference {
    /// A* and value iteration for `q` (the reward optimum's rollout runs to the step limit).
    pub fn new(q: &Query) -> Result<Self, AgentError> {
        let (grid, start, goal, preset, collision, step_limit) = (q.grid, q.start, q.goal, q.preset, q.collision, q.effective_limit());
        let astar = AStar::new().search(grid, start, goal, false);
        let (Some(len), Some(path)) = (astar.length, astar.path) else {
            return Err(AgentError::Invalid(format!("goal {goal} is unreachable from start {start}")));
        };
        let model = Model::new(grid, goal, preset.params(), collision == Collision::End);
        let table = value_iteration::solve(&model);
        let opt = table.rollout(&model, start, step_limit as usize);
        Ok(Reference {
            optimal_length: len,
            optimal_return: table.value(start),
            optimum_reaches_goal: opt.reached_goal,
            optimum_path: opt.path,
            optimum_length: opt.length,
            astar_path: path,
            v_star: table.v,
        })
    }
}

/// Greedy rollout of the net `spec` with `params` on the query `q` with the env's step function
/// (at most the step limit), scored against `reference` (of the same query); `trace` records
/// every step. The forward runs on the CPU (see [`greedy_rollouts`] for another device).
pub fn greedy_rollout(spec: &NetSpec, params: &[f32], q: &Query, reference: &Reference, trace: bool) -> Result<EvalResult, AgentError> {
    let mut forward = |windows: &[f32]| Ok(cpu::forward(spec, params, windows, None));
    let mut out = greedy_rollouts(spec, &mut forward, &[(*q, reference)], trace)?;
    Ok(out.remove(0))
}

/// A net's eval-mode forward on some device: windows `[B, n, D]` -> Q `[B, A]`.
pub type Forward<'f> = dyn FnMut(&[f32]) -> Result<Vec<f32>, AgentError> + 'f;

/// Greedy rollouts of several queries in lockstep: at every step the windows of all rollouts
/// still running go through one call of `forward` (windows `[B, n, D]` -> Q `[B, A]`, on
/// whatever device it runs), so a GPU evaluates them as one batch. `trace` records the first
/// query's steps. Each result is scored against its query's reference.
pub fn greedy_rollouts(
    spec: &NetSpec,
    forward: &mut Forward,
    queries: &[(Query, &Reference)],
    trace: bool,
) -> Result<Vec<EvalResult>, AgentError> {
    let mut rollouts =
        queries.iter().enumerate().map(|(i, (q, r))| Rollout::new(spec, q, r, trace && i == 0)).collect::<Result<Vec<_>, _>>()?;
    let (wlen, actions) = (spec.window * OBS_DIM, spec.actions);
    let mut windows = Vec::new();
    loop {
        let running: Vec<usize> = (0..rollouts.len()).filter(|&i| !rollouts[i].done).collect();
        if running.is_empty() {
            break;
        }
        windows.clear();
        for &i in &running {
            windows.extend_from_slice(rollouts[i].window());
        }
        let q = forward(&windows)?;
        if q.len() != running.len() * actions {
            return Err(AgentError::Invalid(format!("the forward returned {} Q-values for {} windows", q.len(), running.len())));
        }
        for (k, &i) in running.iter().enumerate() {
            debug_assert_eq!(rollouts[i].window.len(), wlen);
            rollouts[i].apply(&q[k * actions..(k + 1) * actions]);
        }
    }
    Ok(rollouts.into_iter().map(Rollout::finish).collect())
}

/// One greedy rollout in progress: a single environment on the CPU stepping one query; the
/// caller supplies the Q-values of its current window.
struct Rollout<'a> {
    grid: &'a Grid,
    reference: &'a Reference,
    env: EnvCpu,
    ring: Ring,
    /// The current observation window `[n, D]`.
    window: Vec<f32>,
    /// The value-iteration model, for Q* in the trace only.
    vi_model: Option<Model<'a>>,
    discount: f64,
    steps_left: u32,
    done: bool,
    r: EvalResult,
}

impl<'a> Rollout<'a> {
    fn new(spec: &NetSpec, q: &Query<'a>, reference: &'a Reference, trace: bool) -> Result<Self, AgentError> {
        let table = PairTable::fixed(q.grid, q.start, q.goal)?;
        let mut cfg = EnvConfig::new(1, q.preset);
        cfg.collision = q.collision;
        cfg.step_limit = (q.step_limit > 0).then_some(q.step_limit);
        cfg.goal_scale = q.goal_scale;
        cfg.capacity = spec.window.max(1);
        let bank = MapBank::new(&[(q.grid, &table)], &cfg)?;
        let steps_left = bank.maps[0].step_limit;
        let mut env = EnvCpu::new(bank, &cfg)?;
        env.set_epsilon(0.0);
        let r = EvalResult {
            success: false,
            collided: false,
            path: vec![q.start],
            steps: 0,
            length: 0.0,
            optimal_length: reference.optimal_length,
            length_ratio: f64::NAN,
            ret: 0.0,
            optimal_return: reference.optimal_return,
            return_regret: f64::NAN,
            optimum_reaches_goal: reference.optimum_reaches_goal,
            trace: Vec::new(),
        };
        Ok(Rollout {
            grid: q.grid,
            reference,
            env,
            ring: Ring { envs: 1, rows: cfg.capacity, window: spec.window },
            window: vec![0.0; spec.window * OBS_DIM],
            vi_model: trace.then(|| Model::new(q.grid, q.goal, q.preset.params(), q.collision == Collision::End)),
            discount: 1.0,
            steps_left,
            done: steps_left == 0,
            r,
        })
    }

    /// The observation window the next action is chosen from.
    fn window(&mut self) -> &[f32] {
        let s = self.env.state[0];
        self.ring.act_window(&self.env.ring, s.iteration as u64, 0, s.step, &self.env.obs[..OBS_DIM], &mut self.window);
        &self.window
    }

    /// Act greedily on `q` (the net's Q for [`Rollout::window`]), step, and score the step.
    fn apply(&mut self, q: &[f32]) {
        let s = self.env.state[0];
        self.env.q.copy_from_slice(q);
        self.env.act();
        let action = self.env.actions[0];
        let k = s.iteration as u64;
        self.env.step();
        let tr = self.env.ring[self.ring.slot(k, 0)];
        let r = &mut self.r;
        if let Some(vi_model) = &self.vi_model {
            r.trace.push(TraceStep {
                x: s.x,
                y: s.y,
                window: self.window.chunks(OBS_DIM).map(|c| c.to_vec()).collect(),
                q: q.to_vec(),
                q_star: (0..q.len()).map(|a| value_iteration::q_value(vi_model, &self.reference.v_star, Pos::new(s.x, s.y), a)).collect(),
                action,
                reward: tr.reward,
                gamma: tr.gamma,
            });
        }
        r.steps += 1;
        r.ret += self.discount * tr.reward as f64;
        self.discount *= tr.gamma as f64;
        let hit = match self.grid.apply(Pos::new(s.x, s.y), action as usize, false) {
            Move::Collision => true,
            Move::To(next) => {
                r.length += if action >= 4 { std::f64::consts::SQRT_2 } else { 1.0 };
                r.path.push(next);
                false
            }
        };
        r.collided |= hit;
        self.steps_left -= 1;
        if tr.terminal != 0 {
            r.success = !hit;
        }
        self.done = tr.terminal != 0 || tr.truncated != 0 || self.steps_left == 0;
    }

    fn finish(mut self) -> EvalResult {
        let r = &mut self.r;
        if r.success {
            r.length_ratio = r.length / r.optimal_length.max(1e-12);
        }
        r.return_regret = (r.optimal_return - r.ret) / r.optimal_return.abs().max(1.0);
        self.r
    }
}
