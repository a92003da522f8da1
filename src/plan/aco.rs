//! Ant colony optimisation on the grid (the paper's second classical baseline).
//!
//! Each iteration, `ants` ants walk from the start towards the goal under the same move rules
//! as everything else (8-connected, no corner cutting). At cell s an ant picks a legal,
//! not-yet-visited neighbour s' with probability proportional to tau(s, a)^alpha * eta(s')^beta,
//! where tau is the pheromone on the directed edge (s, a) and eta(s') = 1 / (1 + d(s', goal)),
//! d the Euclidean distance (the ant knows where the goal is, not the map). An ant at a dead end
//! (no unvisited legal neighbour) steps back along its own walk, leaving the dead cell marked
//! visited, so its finished walk is a simple path. After the iteration every edge evaporates,
//! tau <- (1 - rho) tau, each ant that reached the goal deposits q / L on the edges of its path
//! (L its length), and the best path found so far deposits `elite` * q / L_best (elitist
//! reinforcement). Pheromone stays within [tau_min, tau_max]. The result is the best path over
//! all iterations, so it is never worse than the first iteration's best.

use super::PlanError;
use crate::map::{Grid, Move, Pos, NUM_ACTIONS};
use rand::{RngExt, SeedableRng};

/// ACO parameters (defaults in brackets).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AcoParams {
    /// Ants per iteration [20].
    pub ants: usize,
    /// Iterations [60].
    pub iterations: usize,
    /// Pheromone exponent alpha [1].
    pub alpha: f64,
    /// Heuristic exponent beta [4].
    pub beta: f64,
    /// Evaporation rate rho in (0, 1] [0.1].
    pub rho: f64,
    /// Deposit constant q: an ant deposits q / L [1].
    pub q: f64,
    /// Weight of the best-so-far path's extra deposit [2].
    pub elite: f64,
    /// Initial pheromone on every edge [0.1].
    pub tau0: f64,
    /// Pheromone floor and ceiling [1e-4, 10].
    pub tau_min: f64,
    pub tau_max: f64,
    /// An ant gives up after this many moves (forward and back) [4 * free cells].
    pub max_moves: Option<usize>,
}

impl Default for AcoParams {
    fn default() -> Self {
        AcoParams {
            ants: 20,
            iterations: 60,
            alpha: 1.0,
            beta: 4.0,
            rho: 0.1,
            q: 1.0,
            elite: 2.0,
            tau0: 0.1,
            tau_min: 1e-4,
            tau_max: 10.0,
            max_moves: None,
        }
    }
}

impl AcoParams {
    /// Check every parameter's range.
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad = |what: &str, v: String| Err(PlanError::BadParam(format!("ACO {what} = {v} is out of range")));
        if self.ants == 0 {
            return bad("ants", "0".into());
        }
        if self.iterations == 0 {
            return bad("iterations", "0".into());
        }
        if !(self.rho > 0.0 && self.rho <= 1.0) {
            return bad("rho (0 < rho <= 1)", self.rho.to_string());
        }
        for (w, v) in [("alpha", self.alpha), ("beta", self.beta), ("q", self.q), ("elite", self.elite)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(w, v.to_string());
            }
        }
        if !(self.tau_min > 0.0 && self.tau_min <= self.tau0 && self.tau0 <= self.tau_max && self.tau_max.is_finite()) {
            return bad("tau (0 < tau_min <= tau0 <= tau_max)", format!("{}/{}/{}", self.tau_min, self.tau0, self.tau_max));
        }
        Ok(())
    }
}

/// What an ACO run found.
#[derive(Clone, Debug, PartialEq)]
pub struct AcoResult {
    /// The best path (start to goal), `None` if no ant ever reached the goal.
    pub path: Option<Vec<Pos>>,
    pub length: Option<f64>,
    /// Best length after each iteration (non-increasing; `None` until an ant arrives).
    pub best_per_iteration: Vec<Option<f64>>,
    /// Total ant moves made (forward and back), the work measure reported as "expanded".
    pub moves: usize,
}

/// Largest pheromone table (8 f64 per cell) ACO allocates.
pub const MAX_PHEROMONE_BYTES: u64 = 512 << 20;
/// Largest worst-case work of one ACO run: ants x iterations x moves per ant.
pub const MAX_ACO_MOVES: u64 = 10_000_000_000;

/// Refuse a map or a budget ACO cannot finish: the pheromone table over [`MAX_PHEROMONE_BYTES`],
/// or a worst case over [`MAX_ACO_MOVES`] moves.
fn check_size(grid: &Grid, params: &AcoParams) -> Result<(), PlanError> {
    let table = grid.len() as u64 * NUM_ACTIONS as u64 * 8;
    if table > MAX_PHEROMONE_BYTES {
        return Err(PlanError::BadParam(format!(
            "ACO on a {}x{} map needs {} MiB of pheromone (8 edges per cell), more than its limit of {} MiB: use A* for maps this large",
            grid.width(),
            grid.height(),
            table >> 20,
            MAX_PHEROMONE_BYTES >> 20
        )));
    }
    let per_ant = params.max_moves.unwrap_or(4 * grid.free_cells().max(1)) as u64;
    let worst = (params.ants as u64).saturating_mul(params.iterations as u64).saturating_mul(per_ant);
    if worst > MAX_ACO_MOVES {
        return Err(PlanError::BadParam(format!(
            "ACO with {} ants x {} iterations x {per_ant} moves per ant (4 x free cells) is up to {worst} moves, more than its limit of {MAX_ACO_MOVES}: lower --ants or --iterations, or use A* on a map this large",
            params.ants, params.iterations
        )));
    }
    Ok(())
}

/// Run ACO from `start` to `goal` with a seeded generator.
pub fn plan(grid: &Grid, start: Pos, goal: Pos, params: &AcoParams, seed: u64) -> Result<AcoResult, PlanError> {
    params.validate()?;
    super::check_query(grid, start, goal)?;
    check_size(grid, params)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let cells = grid.len();
    let max_moves = params.max_moves.unwrap_or(4 * grid.free_cells().max(1));
    let mut tau = vec![params.tau0; cells * NUM_ACTIONS];
    let eta: Vec<f64> = (0..cells)
        .map(|i| {
            let p = grid.pos(i);
            let d = ((p.x as f64 - goal.x as f64).powi(2) + (p.y as f64 - goal.y as f64).powi(2)).sqrt();
            (1.0 / (1.0 + d)).powf(params.beta)
        })
        .collect();
    let mut visited = vec![u32::MAX; cells]; // ant id stamp
    let mut best: Option<(Vec<Pos>, f64)> = None;
    let mut history = Vec::with_capacity(params.iterations);
    let mut moves = 0usize;
    let mut stamp = 0u32;
    let mut choice = Vec::with_capacity(NUM_ACTIONS);
    for _ in 0..params.iterations {
        let mut arrived: Vec<(Vec<Pos>, Vec<usize>, f64)> = Vec::new();
        for _ in 0..params.ants {
            stamp += 1;
            let mut walk = vec![start];
            let mut acts: Vec<usize> = Vec::new();
            visited[grid.index(start)] = stamp;
            let mut n = 0;
            while *walk.last().unwrap() != goal && n < max_moves {
                n += 1;
                let p = *walk.last().unwrap();
                choice.clear();
                let mut total = 0.0;
                for a in 0..NUM_ACTIONS {
                    if let Move::To(q) = grid.apply(p, a, false) {
                        if visited[grid.index(q)] != stamp {
                            let w = tau[grid.index(p) * NUM_ACTIONS + a].powf(params.alpha) * eta[grid.index(q)];
                            total += w;
                            choice.push((a, q, w));
                        }
                    }
                }
                if choice.is_empty() {
                    // dead end: step back (the dead cell stays marked visited)
                    walk.pop();
                    acts.pop();
                    if walk.is_empty() {
                        break;
                    }
                    continue;
                }
                let mut x = rng.random::<f64>() * total;
                let mut pick = choice[choice.len() - 1];
                for c in &choice {
                    if x < c.2 {
                        pick = *c;
                        break;
                    }
                    x -= c.2;
                }
                visited[grid.index(pick.1)] = stamp;
                walk.push(pick.1);
                acts.push(pick.0);
            }
            moves += n;
            if walk.last() == Some(&goal) {
                let len = super::path_length(&walk);
                arrived.push((walk, acts, len));
            }
        }
        for t in tau.iter_mut() {
            *t *= 1.0 - params.rho;
        }
        for (walk, acts, len) in &arrived {
            if best.as_ref().is_none_or(|b| *len < b.1 - 1e-12) {
                best = Some((walk.clone(), *len));
            }
            deposit(&mut tau, grid, walk, acts, params.q / len.max(1e-9));
        }
        if let Some((walk, len)) = &best {
            let acts = actions_of(grid, walk);
            deposit(&mut tau, grid, walk, &acts, params.elite * params.q / len.max(1e-9));
        }
        for t in tau.iter_mut() {
            *t = t.clamp(params.tau_min, params.tau_max);
        }
        history.push(best.as_ref().map(|b| b.1));
    }
    Ok(AcoResult { length: best.as_ref().map(|b| b.1), path: best.map(|b| b.0), best_per_iteration: history, moves })
}

fn deposit(tau: &mut [f64], grid: &Grid, walk: &[Pos], acts: &[usize], amount: f64) {
    for (p, a) in walk.iter().zip(acts) {
        tau[grid.index(*p) * NUM_ACTIONS + a] += amount;
    }
}

fn actions_of(grid: &Grid, walk: &[Pos]) -> Vec<usize> {
    walk.windows(2).map(|w| (0..NUM_ACTIONS).find(|&a| grid.apply(w[0], a, false) == Move::To(w[1])).expect("walk is legal")).collect()
}
