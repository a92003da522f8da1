//! Greedy evaluation: roll out the learned policy (epsilon = 0, the main net in eval mode) from
//! a start to a goal with the env's own step function, and score it twice (DESIGN section 3):
//! `length_ratio` = path length / A* optimum and `return_regret` = (V*(start) - G) /
//! max(|V*(start)|, 1), with G the discounted return of the rollout and V* from value iteration.
//! [`Scores`] defines every figure over a set of rollouts once.
//!
//! On a map with moving obstacles ([`Query::with_movers`]) the references are the space-time ones
//! of [`crate::plan::spacetime`]: the optimal length is space-time A*'s (the 8 moves, no wait,
//! arrival by the step limit) and V* is the space-time value iteration's V*(start, t = 0), the
//! exact optimum of the env among the movers; success is reaching the goal without a collision
//! under the same rule.

use super::backend::ExactTargets;
use super::replay::Ring;
use super::{AgentError, TrainConfig};
use crate::env::bank::MAX_BANK_CELLS;
use crate::env::{Collision, EnvCpu, EnvState, MapBank, MapInfo, Transition, MAX_ENVS, OBS_DIM};
use crate::map::movers::Trajectories;
use crate::map::pairs::{Pair, PairTable};
use crate::map::{action_between, Grid, Move, Movers, Pos, NUM_ACTIONS};
use crate::nn::{cpu, NetSpec};
use crate::plan::spacetime::{self, SpaceTimeConfig, SpaceTimeModel};
use crate::plan::value_iteration::{self, Model};
use crate::plan::{path_length, AStar};
use serde::Serialize;

/// One step of a greedy rollout, as `gridnav eval --trace` writes it.
#[derive(Clone, Debug, Serialize)]
pub struct TraceStep {
    pub x: u32,
    pub y: u32,
    /// The n x D observation window fed to the net (D = 11 + k^2 + v^2 with a k x k occupancy
    /// patch and a v x v window of visit marks).
    pub window: Vec<Vec<f32>>,
    /// The net's 8 Q-values (reward units times the run's `reward_scale`).
    pub q: Vec<f32>,
    /// The exact optimal Q*(cell, a) of value iteration for the 8 actions, in reward units:
    /// the learned values should be `reward_scale` times these (among movers Q*((cell, t), a)
    /// of the space-time value iteration).
    pub q_star: Vec<f64>,
    pub action: u32,
    pub reward: f32,
    pub gamma: f32,
}

/// The result of one greedy rollout, scored.
#[derive(Clone, Debug, Serialize)]
pub struct EvalResult {
    pub success: bool,
    /// At least one move of the rollout collided (with `collision = end` the collision ended it).
    pub collided: bool,
    /// The rollout reached the step limit without reaching the goal.
    pub timed_out: bool,
    /// Timed out in a cycle: the net's whole input (its last `window` observations, each a
    /// function of the cell, the goal and the movers' phase t mod P) repeated an earlier one, so
    /// the greedy policy would repeat the same moves forever. Implies `timed_out`.
    pub looped: bool,
    /// Cells visited from the start (the goal last on success).
    pub path: Vec<Pos>,
    pub steps: u32,
    /// Path length (1 per straight move, sqrt 2 per diagonal).
    pub length: f64,
    /// A* shortest length (among movers: space-time A*'s).
    pub optimal_length: f64,
    /// length / optimal_length (only meaningful on success).
    pub length_ratio: f64,
    /// Discounted return sum_t (prod_{k<t} gamma_k) r_t of the rollout.
    #[serde(rename = "return")]
    pub ret: f64,
    /// V*(start) of value iteration for the same reward (among movers: V*(start, t = 0)).
    pub optimal_return: f64,
    /// (V* - G) / max(|V*|, 1).
    pub return_regret: f64,
    /// Whether the value-iteration optimum itself reaches the goal.
    pub optimum_reaches_goal: bool,
    #[serde(skip)]
    pub trace: Vec<TraceStep>,
}

/// The scores of a set of greedy rollouts, each figure defined once (`gridnav eval` prints and
/// writes these keys, for one map, a whole suite, each map and each scenario bucket).
/// Averages and shares over an empty set are `None` (JSON null), never NaN.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scores {
    /// Number of queries.
    pub queries: usize,
    /// Queries whose greedy rollout reached the goal.
    pub successes: usize,
    /// successes / queries.
    pub success_rate: Option<f64>,
    /// Mean greedy path length over the successful queries.
    pub mean_length: Option<f64>,
    /// Mean A* length over the same successful queries.
    pub mean_astar_length: Option<f64>,
    /// Mean over the successful queries of (path length / that query's A* length).
    pub length_ratio: Option<f64>,
    /// Median of the same per-query ratios ([`percentile`]).
    pub ratio_p50: Option<f64>,
    /// 95th percentile of the same per-query ratios ([`percentile`]).
    pub ratio_p95: Option<f64>,
    /// Mean over all queries of the greedy rollout's discounted return G.
    #[serde(rename = "return")]
    pub ret: Option<f64>,
    /// Mean over all queries of V*(start), the value-iteration optimum of the same reward.
    pub optimal_return: Option<f64>,
    /// Mean over all queries of (V*(start) - G) / max(|V*(start)|, 1) (0 = reward-optimal).
    pub return_regret: Option<f64>,
    /// Share of the queries whose rollout collided at least once (`collided`).
    pub collision_share: Option<f64>,
    /// Share of the queries that reached the step limit without the goal (`timed_out`).
    pub timeout_share: Option<f64>,
    /// Share of the queries that timed out in a cycle (`looped`; part of `timeout_share`).
    pub loop_share: Option<f64>,
}

impl Scores {
    /// The scores of `results`.
    pub fn of<'r>(results: impl IntoIterator<Item = &'r EvalResult>) -> Scores {
        let all: Vec<&EvalResult> = results.into_iter().collect();
        let succ: Vec<&EvalResult> = all.iter().copied().filter(|r| r.success).collect();
        let mean = |v: &[&EvalResult], f: &dyn Fn(&EvalResult) -> f64| {
            (!v.is_empty()).then(|| v.iter().map(|r| f(r)).sum::<f64>() / v.len() as f64)
        };
        let share = |f: &dyn Fn(&EvalResult) -> bool| mean(&all, &|r| f(r) as u8 as f64);
        let mut ratios: Vec<f64> = succ.iter().map(|r| r.length_ratio).collect();
        ratios.sort_by(f64::total_cmp);
        Scores {
            queries: all.len(),
            successes: succ.len(),
            success_rate: share(&|r| r.success),
            mean_length: mean(&succ, &|r| r.length),
            mean_astar_length: mean(&succ, &|r| r.optimal_length),
            length_ratio: mean(&succ, &|r| r.length_ratio),
            ratio_p50: percentile(&ratios, 0.5),
            ratio_p95: percentile(&ratios, 0.95),
            ret: mean(&all, &|r| r.ret),
            optimal_return: mean(&all, &|r| r.optimal_return),
            return_regret: mean(&all, &|r| r.return_regret),
            collision_share: share(&|r| r.collided),
            timeout_share: share(&|r| r.timed_out),
            loop_share: share(&|r| r.looped),
        }
    }
}

/// The `p`-quantile (0 ..= 1) of ascending `sorted` values, interpolated linearly between the
/// two nearest order statistics at rank p (n - 1) (numpy's default); `None` when empty.
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let rank = p.clamp(0.0, 1.0) * last as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (rank - lo as f64))
}

/// One evaluation query: a map, a start and a goal under a run's config. The rollout's
/// environment is the run's own ([`TrainConfig::env_config`]: reward preset, collision rule,
/// step limit (0 = 4 (W + H), as the env), observation), with one environment per query.
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    pub grid: &'a Grid,
    pub start: Pos,
    pub goal: Pos,
    pub config: &'a TrainConfig,
    /// The map's moving obstacles (None: none; never an empty set).
    pub movers: Option<&'a Movers>,
}

impl<'a> Query<'a> {
    /// The query from `start` to `goal` on `grid` under a run's config.
    pub fn new(grid: &'a Grid, start: Pos, goal: Pos, cfg: &'a TrainConfig) -> Self {
        Query { grid, start, goal, config: cfg, movers: None }
    }

    /// The same query among `movers` (an empty set: none).
    pub fn with_movers(self, movers: &'a Movers) -> Self {
        Query { movers: (!movers.is_empty()).then_some(movers), ..self }
    }

    /// The movers' cells over one joint period (none: an empty table of period 1).
    fn trajectories(&self) -> Trajectories {
        self.movers.map_or_else(|| Movers::default().trajectories(), |m| m.trajectories())
    }

    /// The step limit the env applies on this map.
    pub fn effective_limit(&self) -> u32 {
        step_limit_on(self.config.step_limit, self.grid)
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
    /// V* of every cell `[H * W]` (row-major), for Q* in traces; among movers V*(cell, tau) of
    /// every phase, `[P * H * W]` (index tau * H * W + y * W + x, [`spacetime::SpaceTimeValues`]).
    pub v_star: Vec<f64>,
}

impl Reference {
    /// A* and value iteration for `q` (the reward optimum's rollout runs to the step limit);
    /// among movers space-time A* and the space-time value iteration.
    pub fn new(q: &Query) -> Result<Self, AgentError> {
        let (grid, start, goal, step_limit) = (q.grid, q.start, q.goal, q.effective_limit());
        if let Some(movers) = q.movers {
            let path = spacetime::search(grid, movers, start, goal, &SpaceTimeConfig::new(step_limit))
                .map_err(|e| AgentError::Invalid(format!("among the map's {} movers: {e}", movers.len())))?;
            let model = spacetime_model(q, movers);
            let table = spacetime::solve(&model).map_err(|e| AgentError::Invalid(e.to_string()))?;
            let opt = table.rollout(&model, start, step_limit as usize);
            return Ok(Reference {
                optimal_length: path.length,
                optimal_return: table.value(start, 0),
                optimum_reaches_goal: opt.reached_goal,
                optimum_path: opt.path,
                optimum_length: opt.length,
                astar_path: path.cells,
                v_star: table.v,
            });
        }
        let astar = AStar::new().search(grid, start, goal, false);
        let (Some(len), Some(path)) = (astar.length, astar.path) else {
            return Err(AgentError::Invalid(format!("goal {goal} is unreachable from start {start}")));
        };
        let model = vi_model(q);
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

/// A planner's walk on the static query `q` scored as a greedy rollout is, against `reference`,
/// so that planners and nets share one [`Scores`]: `path` is the cells from the start, one legal
/// move apart, `success` whether it ended on the goal (else it ran out of steps: `timed_out`).
/// Its return G uses the value-iteration model's rewards (the env's numbers, in f64).
pub fn score_walk(q: &Query, reference: &Reference, path: &[Pos], success: bool) -> Result<EvalResult, AgentError> {
    if q.movers.is_some() {
        return Err(AgentError::Invalid("score_walk scores walks on static maps only (this map has movers)".into()));
    }
    let model = vi_model(q);
    let (mut ret, mut discount) = (0.0, 1.0);
    for w in path.windows(2) {
        let t = action_between(w[0], w[1]).map(|a| model.step(w[0], a));
        let Some(t) = t.filter(|t| !t.collision && t.next == w[1]) else {
            return Err(AgentError::Invalid(format!("the walk's move {} -> {} is not a legal move", w[0], w[1])));
        };
        ret += discount * t.reward;
        discount *= t.gamma;
    }
    let length = path_length(path);
    Ok(EvalResult {
        success,
        collided: false,
        timed_out: !success,
        looped: false,
        path: path.to_vec(),
        steps: path.len().saturating_sub(1) as u32,
        length,
        optimal_length: reference.optimal_length,
        length_ratio: if success { length / reference.optimal_length.max(1e-12) } else { f64::NAN },
        ret,
        optimal_return: reference.optimal_return,
        return_regret: (reference.optimal_return - ret) / reference.optimal_return.abs().max(1.0),
        optimum_reaches_goal: reference.optimum_reaches_goal,
        trace: Vec::new(),
    })
}

/// Q*(cell, a) of the value-iteration optimum of a query's map and goal under its reward, for
/// every cell (`exact_targets`); `reference` is the query's ([`Reference::new`]).
pub fn exact_targets(q: &Query<'_>, reference: &Reference) -> ExactTargets {
    let model = vi_model(q);
    let blocked = q.grid.blocked_mask();
    let mut q_star = Vec::with_capacity(q.grid.len() * NUM_ACTIONS);
    for (i, &b) in blocked.iter().enumerate() {
        let p = q.grid.pos(i);
        q_star.extend((0..NUM_ACTIONS).map(|a| if b { 0.0 } else { value_iteration::q_value(&model, &reference.v_star, p, a) as f32 }));
    }
    ExactTargets { width: q.grid.width() as u32, q_star }
}

/// The value-iteration model of a query's reward.
fn vi_model<'a>(q: &Query<'a>) -> Model<'a> {
    Model::new(q.grid, q.goal, q.config.preset.params(), q.config.collision == Collision::End)
}

/// The space-time value-iteration model of a query's reward among `movers` (the env's 8 moves,
/// no wait).
fn spacetime_model<'a>(q: &Query<'a>, movers: &Movers) -> SpaceTimeModel<'a> {
    SpaceTimeModel::new(q.grid, movers, q.goal, q.config.preset.params(), q.config.collision == Collision::End, false)
}

/// The model Q* of a trace comes from.
enum QModel<'a> {
    Static(Model<'a>),
    SpaceTime(SpaceTimeModel<'a>),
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

/// Greedy rollouts of many queries, on any number of maps, in lockstep: every query is one
/// environment of a batched CPU env (queries under one config share one [`EnvCpu`] whose bank
/// holds all their maps), and at every step the windows of all rollouts still running go
/// through one call of `forward` (windows `[B, n, D]` -> Q `[B, A]`, on whatever device it
/// runs), so a GPU evaluates them as one batch. Each result equals that query's rollout alone.
/// `trace` records the first query's steps. Each result is scored against its reference.
pub fn greedy_rollouts(
    spec: &NetSpec,
    forward: &mut Forward,
    queries: &[(Query, &Reference)],
    trace: bool,
) -> Result<Vec<EvalResult>, AgentError> {
    let mut groups = lockstep_groups(spec, queries)?;
    let mut tracks: Vec<Track> = Vec::with_capacity(queries.len());
    for g in &groups {
        for (e, &i) in g.members.iter().enumerate() {
            let (q, reference) = queries[i];
            tracks.push(Track::new(&q, reference, g.env.bank.maps[e].step_limit, trace && i == 0));
        }
    }
    let (wlen, actions) = (spec.window * spec.obs, spec.actions);
    let mut windows: Vec<f32> = Vec::new();
    let mut running: Vec<(usize, usize)> = Vec::new(); // (group, env) of each window
    loop {
        windows.clear();
        running.clear();
        for (gi, g) in groups.iter().enumerate() {
            for (e, &i) in g.members.iter().enumerate() {
                if !tracks[i].done {
                    let at = windows.len();
                    windows.resize(at + wlen, 0.0);
                    g.window(e, &mut windows[at..]);
                    running.push((gi, e));
                }
            }
        }
        if running.is_empty() {
            break;
        }
        let q = forward(&windows)?;
        if q.len() != running.len() * actions {
            return Err(AgentError::Invalid(format!("the forward returned {} Q-values for {} windows", q.len(), running.len())));
        }
        // every env of a group with a running rollout steps (they share the iteration counter
        // the ring is indexed by); finished ones replay their query and are not recorded
        let mut before: Vec<EnvState> = Vec::with_capacity(running.len());
        for (k, &(gi, e)) in running.iter().enumerate() {
            let env = &mut groups[gi].env;
            env.q[e * actions..(e + 1) * actions].copy_from_slice(&q[k * actions..(k + 1) * actions]);
            before.push(env.state[e]);
        }
        let mut stepped = vec![false; groups.len()];
        for &(gi, _) in &running {
            if !stepped[gi] {
                groups[gi].env.act();
                groups[gi].env.step();
                stepped[gi] = true;
            }
        }
        for (k, &(gi, e)) in running.iter().enumerate() {
            let g = &groups[gi];
            let s = before[k];
            let tr = &g.env.ring[g.ring.slot(s.iteration as u64, e)];
            let window = &windows[k * wlen..(k + 1) * wlen];
            tracks[g.members[e]].apply(&s, g.env.actions[e], tr, &q[k * actions..(k + 1) * actions], window, spec.obs);
        }
    }
    // groups are consecutive runs of the queries, so track i is query i
    Ok(tracks.into_iter().map(|t| t.finish(spec.window)).collect())
}

/// Queries stepped as one [`EnvCpu`]: env e plays query `members[e]` in every episode (its map
/// entry views its grid's cells with a table of that one pair, so every (re)start is that pair).
struct Lockstep {
    env: EnvCpu,
    ring: Ring,
    members: Vec<usize>,
}

impl Lockstep {
    /// The queries `members` of `queries` (all under one config) as one env.
    fn new(spec: &NetSpec, queries: &[(Query, &Reference)], members: Vec<usize>) -> Result<Lockstep, AgentError> {
        let config = queries[members[0]].0.config;
        let none = Movers::default();
        let mut grids: Vec<(&Grid, &Movers)> = Vec::new();
        let mut tables: Vec<PairTable> = Vec::new();
        let mut which = Vec::with_capacity(members.len()); // (map, pair within its table)
        for &i in &members {
            let (q, reference) = &queries[i];
            let movers = q.movers.unwrap_or(&none);
            let m = grids.iter().position(|(g, m)| std::ptr::eq(*g, q.grid) && std::ptr::eq(*m, movers)).unwrap_or_else(|| {
                grids.push((q.grid, movers));
                tables.push(PairTable { pairs: Vec::new() });
                grids.len() - 1
            });
            which.push((m, tables[m].pairs.len() as u32));
            tables[m].pairs.push(Pair { start: q.start, goal: q.goal, optimal: reference.optimal_length as f32 });
        }
        let n = members.len();
        let (patch, visits, route) = (config.patch as usize, config.visits as usize, config.route);
        let d = crate::env::input_dim(config.patch, config.visits, route);
        if spec.obs != d {
            return Err(AgentError::Invalid(format!(
                "the net reads {} floats per observation, the run's observation with patch = {patch}, visits = {visits} and route = {route} has {d} (11 + patch^2 + visits^2, + 8 with the route)",
                spec.obs
            )));
        }
        let mut cfg = config.env_config();
        cfg.n = n;
        cfg.capacity = n * spec.window.max(1);
        // env e plays query e: its own bank entry, whatever map drawing the run trained with
        cfg.map_of = Some((0..n as u32).collect());
        cfg.draw_maps = false;
        let maps: Vec<(&Grid, &PairTable, &Movers)> = grids.iter().zip(tables.iter()).map(|(&(g, m), t)| (g, t, m)).collect();
        let mut bank = MapBank::with_movers(&maps, &cfg)?;
        bank.maps = which.iter().map(|&(m, j)| MapInfo { pair_base: bank.maps[m].pair_base + j, pair_count: 1, ..bank.maps[m] }).collect();
        bank.mover_ranges = which.iter().map(|&(m, _)| bank.mover_ranges[m]).collect();
        let mut env = EnvCpu::new(bank, &cfg)?;
        env.set_epsilon(0.0);
        Ok(Lockstep {
            env,
            ring: Ring { envs: n, rows: spec.window.max(1), window: spec.window, n_step: 1, patch, visits, route },
            members,
        })
    }

    /// The observation window `[n, D]` env `e` acts on next, into `out`.
    fn window(&self, e: usize, out: &mut [f32]) {
        let s = self.env.state[e];
        let obs = &self.env.obs[e * OBS_DIM..(e + 1) * OBS_DIM];
        self.ring.act_window(&self.env.ring, s.iteration as u64, e, s.step, obs, self.env.occupancy[e], out);
    }
}

/// The queries split into lockstep groups: consecutive queries under the same config, at most
/// [`MAX_ENVS`] per group and their distinct maps within one bank's [`MAX_BANK_CELLS`].
fn lockstep_groups(spec: &NetSpec, queries: &[(Query, &Reference)]) -> Result<Vec<Lockstep>, AgentError> {
    let mut groups = Vec::new();
    let mut start = 0;
    while start < queries.len() {
        let config = queries[start].0.config;
        let mut grids: Vec<&Grid> = Vec::new();
        let (mut w, mut h) = (0, 0);
        let mut end = start;
        while end < queries.len() && end - start < MAX_ENVS && queries[end].0.config == config {
            let g = queries[end].0.grid;
            if !grids.iter().any(|x| std::ptr::eq(*x, g)) {
                let (w2, h2) = (w.max(g.width()), h.max(g.height()));
                if !grids.is_empty() && (grids.len() + 1) * w2 * h2 > MAX_BANK_CELLS {
                    break;
                }
                grids.push(g);
                (w, h) = (w2, h2);
            }
            end += 1;
        }
        groups.push(Lockstep::new(spec, queries, (start..end).collect())?);
        start = end;
    }
    Ok(groups)
}

/// One greedy rollout in progress: what is recorded of one env's steps until its episode ends.
struct Track<'a> {
    grid: &'a Grid,
    reference: &'a Reference,
    /// The value-iteration model, for Q* in the trace only.
    vi_model: Option<QModel<'a>>,
    /// The movers' cells over their joint period (none: period 1), for the collision rule.
    traj: Trajectories,
    /// The cell and phase t mod P of every decision (for the loop test).
    cells: Vec<(Pos, u32)>,
    discount: f64,
    steps_left: u32,
    done: bool,
    r: EvalResult,
}

impl<'a> Track<'a> {
    fn new(q: &Query<'a>, reference: &'a Reference, step_limit: u32, trace: bool) -> Self {
        let r = EvalResult {
            success: false,
            collided: false,
            timed_out: false,
            looped: false,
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
        let vi_model = trace.then(|| match q.movers {
            None => QModel::Static(vi_model(q)),
            Some(m) => QModel::SpaceTime(spacetime_model(q, m)),
        });
        Track {
            grid: q.grid,
            reference,
            vi_model,
            traj: q.trajectories(),
            cells: Vec::new(),
            discount: 1.0,
            steps_left: step_limit,
            done: step_limit == 0,
            r,
        }
    }

    /// Score one step: from state `s` the env took `action` (greedy on the net's `q` for
    /// `window`, rows of `row` floats) and wrote `tr`.
    fn apply(&mut self, s: &EnvState, action: u32, tr: &Transition, q: &[f32], window: &[f32], row: usize) {
        let (grid, reference) = (self.grid, self.reference);
        let r = &mut self.r;
        let here = Pos::new(s.x, s.y);
        if let Some(vi_model) = &self.vi_model {
            r.trace.push(TraceStep {
                x: s.x,
                y: s.y,
                window: window.chunks(row).map(|c| c.to_vec()).collect(),
                q: q.to_vec(),
                q_star: (0..q.len())
                    .map(|a| match vi_model {
                        QModel::Static(m) => value_iteration::q_value(m, &reference.v_star, here, a),
                        QModel::SpaceTime(m) => m.q_value(&reference.v_star, here, a, s.step),
                    })
                    .collect(),
                action,
                reward: tr.reward,
                gamma: tr.gamma,
            });
        }
        self.cells.push((here, s.step % self.traj.period));
        r.steps += 1;
        r.ret += self.discount * tr.reward as f64;
        self.discount *= tr.gamma as f64;
        // the collision rule among the movers (without movers: the static rule of Grid::apply)
        let hit = match spacetime::apply(grid, &self.traj, here, action as usize, s.step, false) {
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
        r.timed_out = self.done && tr.terminal == 0;
    }

    /// The scored result; `window` is the net's window length n (for the loop test).
    fn finish(self, window: usize) -> EvalResult {
        let mut r = self.r;
        if r.success {
            r.length_ratio = r.length / r.optimal_length.max(1e-12);
        }
        r.return_regret = (r.optimal_return - r.ret) / r.optimal_return.abs().max(1.0);
        r.looped = r.timed_out && repeats_a_window(&self.cells, window.max(1));
        r
    }
}

/// Whether some full window of `n` consecutive (cell, phase) of `cells` occurs twice.
fn repeats_a_window(cells: &[(Pos, u32)], n: usize) -> bool {
    let mut seen = std::collections::HashSet::new();
    cells.windows(n).any(|w| !seen.insert(w))
}
