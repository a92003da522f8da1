//! The CPU backend's env step, and the reference of `shaders/env.wgsl`: the per-environment
//! functions the kernels implement ([`act_one`], [`step_one`], [`reset_env`], [`observe`]),
//! plain and readable. [`EnvCpu`] runs the same rules in parallel over environments with rayon,
//! through a faster form of those functions (`act_env`, `step_env`) that gives the same bits
//! (tested below against the plain ones) and does less per environment:
//!
//! - o_t is copied from the env's current observation (which the previous step computed)
//!   instead of being observed again;
//! - the 8 ray floats of every bank cell are decoded once, into a per-cell table (on a map with
//!   movers the rays, patch and reward of a cell are computed per step instead,
//!   [`MapBank::cell_at_step`], as the plain functions do);
//! - the first two of the hash's four rounds depend only on (env, purpose) and are computed
//!   once per env ([`crate::hash::hash4`] = pcg(seed ^ pcg(k ^ pre)), pre = pcg(e ^ pcg(purpose)));
//! - the argmax is branch-free;
//! - [`EnvCpu::run`] acts and steps every env in one pass over the buffers;
//! - the loops are compiled for AVX2 as well and pick it at run time.

use super::bank::{path_cost, Cell, MapBank, MapInfo};
use super::params::{
    check_patch, check_route, check_visits, ActParams, EnvConfig, Occupancy, PatchWords, StepParams, VisitWords, MAX_ENVS, OBS_DIM,
    OCC_WORDS, PATCH_WORDS, RAY_RANGE, ROUTE_WORD, VISIT_WORDS,
};
use super::stats::{self, EnvStats, EpisodeSummary};
use super::EnvError;
use crate::hash::{hash4, pcg, purpose, unit_f32};
use crate::map::{AreaType, ACTIONS, NUM_ACTIONS};
use rayon::prelude::*;

/// State of one environment (WGSL `EnvState`, 12 words).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EnvState {
    pub x: u32,
    pub y: u32,
    pub gx: u32,
    pub gy: u32,
    /// Map index in the bank.
    pub map: u32,
    /// Steps taken in the current episode (the step-in-episode of the next transition).
    pub step: u32,
    /// Iteration counter k of this env (the hash counter; all envs advance together).
    pub iteration: u32,
    /// Straight and diagonal moves made in this episode (path cost = c + d sqrt 2).
    pub cardinal: u32,
    pub diagonal: u32,
    /// Move counts of the optimal path of this episode's start/goal pair.
    pub opt_cardinal: u32,
    pub opt_diagonal: u32,
    /// Undiscounted return of this episode so far.
    pub ret: f32,
}

/// One replay ring slot (WGSL `Transition`, 44 words = 176 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Transition {
    /// o_t.
    pub obs: [f32; OBS_DIM],
    /// The true o_{t+1} (before any auto-reset).
    pub next_obs: [f32; OBS_DIM],
    pub action: u32,
    pub reward: f32,
    /// Discount of the target cell's area type (paper eq. 10); use (1 - terminal) to bootstrap.
    pub gamma: f32,
    /// 1 when the episode ended at the goal or by a collision (`collision = end`), else 0.
    pub terminal: u32,
    /// 1 when the episode was cut at the step limit (not terminal), else 0.
    pub truncated: u32,
    /// Step-in-episode t of o_t (0 for the first step of an episode).
    pub step: u32,
    /// The robot's cell at o_t, packed: x | y << 16 ([`pack_pos`]).
    pub pos: u32,
    /// The robot's cell at the true o_{t+1}, packed like `pos`.
    pub next_pos: u32,
    /// The occupancy words of o_t: words 0..4 the local occupancy patch as bits (k x k, k <= 11;
    /// 0 when the patch is off), words 4..6 the visit marks ([`visit_marks`]; 0 when off), word 6
    /// the route ([`super::route`]; 0 when off).
    pub occupancy: Occupancy,
    /// The occupancy words of the true o_{t+1}, like `occupancy`.
    pub next_occupancy: Occupancy,
}

/// A cell packed into one word, x | y << 16 (maps are at most 65535 cells a side).
#[inline(always)]
pub fn pack_pos(x: u32, y: u32) -> u32 {
    x | (y << 16)
}

/// The cell (x, y) of a word packed by [`pack_pos`].
#[inline(always)]
pub fn unpack_pos(p: u32) -> (u32, u32) {
    (p & 0xFFFF, p >> 16)
}

/// Words (4 bytes) per [`Transition`]: obs at 0..11, next_obs at 11..22, then action 22,
/// reward 23, gamma 24, terminal 25, truncated 26, step 27, pos 28, next_pos 29, occupancy 30..37
/// (patch 30..34, visit marks 34..36, route 36), next_occupancy 37..44 (patch 37..41, visit marks
/// 41..43, route 43); a gather kernel may read the ring as `array<u32>` with this stride.
pub const TRANSITION_WORDS: usize = 44;

/// The [`OCC_WORDS`] occupancy words of an observation at (x, y) with goal (gx, gy): its patch
/// words `patch`, then its visit marks `visits`, then its route word (from the patch,
/// [`route_of`]).
#[inline(always)]
pub fn occupancy_words(p: &StepParams, patch: PatchWords, visits: VisitWords, x: u32, y: u32, gx: u32, gy: u32) -> Occupancy {
    let mut words = [0; OCC_WORDS];
    words[..PATCH_WORDS].copy_from_slice(&patch);
    words[PATCH_WORDS..ROUTE_WORD].copy_from_slice(&visits);
    words[ROUTE_WORD] = route_of(p, &patch, x, y, gx, gy);
    words
}

/// The route word of an observation at (x, y) with goal (gx, gy) and patch words `patch`
/// ([`super::route::route_word`] over the patch of side [`StepParams::patch`]), 0 when the
/// route is off.
#[inline(always)]
pub fn route_of(p: &StepParams, patch: &PatchWords, x: u32, y: u32, gx: u32, gy: u32) -> u32 {
    if p.route == 0 {
        return 0;
    }
    super::route::route_word(patch, p.patch, gx as i32 - x as i32, gy as i32 - y as i32)
}

/// Words per env of the visited-cells bitset of envs on `bank`: one bit per padded cell, bit
/// y * stride + x for cell (x, y) of the env's current map.
pub fn visit_words(bank: &MapBank) -> usize {
    (bank.stride as usize * bank.max_height as usize).div_ceil(32)
}

/// Mark cell (x, y) visited in one env's bitset `visited` (row stride `stride`).
#[inline(always)]
pub fn mark_visited(visited: &mut [u32], stride: u32, x: u32, y: u32) {
    let b = (y * stride + x) as usize;
    visited[b / 32] |= 1 << (b % 32);
}

/// Begin the visits of the episode of state `s`: clear the env's bitset `visited`, then mark
/// its start cell.
#[inline(always)]
pub fn start_visits(visited: &mut [u32], stride: u32, s: &EnvState) {
    visited.fill(0);
    mark_visited(visited, stride, s.x, s.y);
}

/// The visit marks of a robot at (x, y) of map `m` with a k x k window (odd k <= 7, 0 = off:
/// 0s), from the env's bitset `visited`: with r = (k - 1) / 2, bit (j * k + i) is 1 when
/// the cell (x - r + i, y - r + j) is inside the map and visited in this episode, for i, j in
/// 0..k (the bit order of [`super::bank::patch_bits`]; the robot's own cell, bit r * k + r, is
/// always visited). Word 0 holds bits 0..32, word 1 bits 32..49.
#[inline(always)]
pub fn visit_marks(bank: &MapBank, visited: &[u32], m: u32, x: u32, y: u32, k: u32) -> VisitWords {
    if k == 0 {
        return [0; VISIT_WORDS];
    }
    let info = &bank.maps[m as usize];
    let (w, h) = (info.width as i64, info.height as i64);
    super::bank::window_bits(x, y, k, |cx, cy| {
        let b = (cy * bank.stride as i64 + cx) as usize;
        cx >= 0 && cy >= 0 && cx < w && cy < h && (visited[b / 32] >> (b % 32)) & 1 == 1
    })
}

/// The goal features obs[8..11] at (x, y) with goal (gx, gy) on map `m`: with `goal_inv_scale`
/// = 0, (gx - x) / W, (gy - y) / H, dist / diagonal; with `goal_inv_scale` = 1/S > 0,
/// clamp(dx / S, -1, 1), clamp(dy / S, -1, 1), min(dist / S, 1) ([`EnvConfig::goal_scale`]).
/// Shared by [`observe`] and the fast step, so the two cannot drift apart.
#[inline(always)]
fn goal_features(x: u32, y: u32, gx: u32, gy: u32, m: &MapInfo, goal_inv_scale: f32) -> [f32; 3] {
    if goal_inv_scale > 0.0 {
        return scaled_goal_features(x, y, gx, gy, goal_inv_scale);
    }
    let dx = (gx as i32 - x as i32) as f32;
    let dy = (gy as i32 - y as i32) as f32;
    let dist = (dx * dx + dy * dy).sqrt();
    [dx / m.width as f32, dy / m.height as f32, dist / m.diagonal]
}

/// The goal features at (x, y) with goal (gx, gy) over a scale, `goal_inv_scale` = 1/S > 0:
/// clamp(dx / S, -1, 1), clamp(dy / S, -1, 1), min(dist / S, 1), independent of the map (the
/// replay gather recomputes them for a relabelled goal, [`crate::agent::replay`]).
#[inline(always)]
pub fn scaled_goal_features(x: u32, y: u32, gx: u32, gy: u32, goal_inv_scale: f32) -> [f32; 3] {
    let dx = (gx as i32 - x as i32) as f32;
    let dy = (gy as i32 - y as i32) as f32;
    let dist = (dx * dx + dy * dy).sqrt();
    [(dx * goal_inv_scale).clamp(-1.0, 1.0), (dy * goal_inv_scale).clamp(-1.0, 1.0), (dist * goal_inv_scale).min(1.0)]
}

/// Observation at (x, y) with goal (gx, gy) on map `m`, where `cell` is the cell at (x, y) as
/// the robot senses it ([`MapBank::cell_at_step`]: its rays see the movers) and
/// `goal_inv_scale` is [`StepParams::goal_inv_scale`] (0: goal features over the map's size).
pub fn observe(cell: &Cell, x: u32, y: u32, gx: u32, gy: u32, m: &MapInfo, goal_inv_scale: f32) -> [f32; OBS_DIM] {
    let mut o = [0.0f32; OBS_DIM];
    for (a, v) in o.iter_mut().take(NUM_ACTIONS).enumerate() {
        *v = ((cell.rays >> (4 * a)) & 15) as f32 * (1.0 / RAY_RANGE as f32);
    }
    o[NUM_ACTIONS..].copy_from_slice(&goal_features(x, y, gx, gy, m, goal_inv_scale));
    o
}

/// The map of the episode env `e` begins at iteration `iteration`, when its map so far is
/// `map`: hash(seed, iteration, e, MAP) mod M with [`EnvConfig::draw_maps`], else `map`.
pub fn episode_map(p: &StepParams, e: u32, iteration: u32, map: u32) -> u32 {
    if p.draw_maps != 0 {
        hash4(p.seed, iteration, e, purpose::MAP) % p.num_maps
    } else {
        map
    }
}

/// The state of env `e` beginning an episode at iteration `iteration` on map `map`: its pair is
/// hash(seed, iteration, e, START_GOAL) mod (pairs of the map).
pub fn reset_env(bank: &MapBank, seed: u32, e: u32, iteration: u32, map: u32) -> EnvState {
    let m = &bank.maps[map as usize];
    let h = hash4(seed, iteration, e, purpose::START_GOAL);
    let p = bank.pairs[(m.pair_base + h % m.pair_count) as usize];
    EnvState {
        x: p.sx,
        y: p.sy,
        gx: p.gx,
        gy: p.gy,
        map,
        step: 0,
        iteration,
        cardinal: 0,
        diagonal: 0,
        opt_cardinal: p.opt_cardinal,
        opt_diagonal: p.opt_diagonal,
        ret: 0.0,
    }
}
/// The moves of env state `s` that are no collision, as bits (bit a: action a), at its step:
/// [`MapBank::free_moves`]. Without movers these are the moves whose ray in the observation is
/// not 0; with movers the collision rule of the step decides (a mover's cell at t+1, a swap).
pub fn free_moves(bank: &MapBank, s: &EnvState) -> u32 {
    bank.free_moves(s.map, s.x, s.y, s.step)
}

/// Epsilon-greedy action of env `e` at iteration `iteration` from its Q values `q` (8 floats)
/// and its free moves `free` ([`free_moves`], 8 bits). With probability epsilon the action is
/// random: hash(.., RANDOM_ACTION) mod 8, or with `safe` the (hash mod c)-th of the c free
/// moves (in action order); else the first argmax of `q`.
pub fn act_one(p: &ActParams, e: u32, iteration: u32, q: &[f32], free: u32) -> u32 {
    let u = unit_f32(hash4(p.seed, iteration, e, purpose::EPSILON));
    if u < p.epsilon {
        let h = hash4(p.seed, iteration, e, purpose::RANDOM_ACTION);
        let count = (free & 0xFF).count_ones();
        if p.safe == 0 || count == 0 {
            return h % NUM_ACTIONS as u32;
        }
        let mut pick = h % count;
        for a in 0..NUM_ACTIONS {
            if free >> a & 1 != 0 {
                if pick == 0 {
                    return a as u32;
                }
                pick -= 1;
            }
        }
    }
    let mut best = 0;
    let mut best_q = q[0];
    for (a, &v) in q.iter().enumerate().take(NUM_ACTIONS).skip(1) {
        if v > best_q {
            best = a as u32;
            best_q = v;
        }
    }
    best
}

/// What one move does under the reward rule (paper eqs. 9-10, DESIGN section 3): shared by
/// [`step_one`] and the fast step, so the two cannot drift apart.
struct Outcome {
    diag: bool,
    reached: bool,
    reward: f32,
    gamma: f32,
    terminal: bool,
}

/// The outcome of action `a` (legal or a collision) landing on (`nx`, `ny`) = cell `next`, with
/// the goal at (`gx`, `gy`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn outcome(p: &StepParams, a: usize, legal: bool, nx: u32, ny: u32, gx: u32, gy: u32, next: &Cell) -> Outcome {
    let diag = a >= 4;
    let reached = legal && nx == gx && ny == gy;
    let pen = if diag { p.pen_diagonal } else { p.pen_cardinal };
    let reward = if legal { (if reached { p.r_goal } else { next.reward }) + pen } else { p.r_obstacle };
    let gamma_free = if next.area == AreaType::Critical as u32 { p.gamma_critical } else { p.gamma_otherwise };
    let gamma = if !legal {
        p.gamma_obstacle
    } else if reached {
        p.gamma_goal
    } else {
        gamma_free
    };
    let terminal = if legal { reached } else { p.collision_end != 0 };
    Outcome { diag, reached, reward, gamma, terminal }
}

/// Add a finished episode (`t1` steps, truncated or terminal, reached the goal or not) to `st`.
#[inline(always)]
fn record_episode(st: &mut EnvStats, s: &EnvState, t1: u32, truncated: bool, reached: bool) {
    st.episodes += 1;
    st.length_sum += t1;
    st.return_sum += s.ret;
    st.truncations += truncated as u32;
    if reached {
        st.successes += 1;
        let same = s.cardinal == s.opt_cardinal && s.diagonal == s.opt_diagonal;
        let ratio = path_cost(s.cardinal, s.diagonal) / path_cost(s.opt_cardinal, s.opt_diagonal);
        st.ratio_sum += if same { 1.0 } else { ratio };
    }
}

/// One step of env `e` with `action`: updates its state `s`, statistics `st` and visited-cells
/// bitset `visited` ([`visit_words`] words; empty when visits are off), writes its current
/// observation into `obs` and its occupancy words into `occupancy` (after an auto-reset: the
/// new episode's first one) and the transition into `tr`, its ring slot for this step. The
/// robot's new cell is marked visited; an episode that begins clears the bitset and marks its
/// start ([`start_visits`]).
#[allow(clippy::too_many_arguments)]
pub fn step_one(
    bank: &MapBank,
    p: &StepParams,
    e: u32,
    s: &mut EnvState,
    st: &mut EnvStats,
    action: u32,
    obs: &mut [f32],
    occupancy: &mut Occupancy,
    visited: &mut [u32],
    tr: &mut Transition,
) {
    let a = (action % NUM_ACTIONS as u32) as usize;
    let m = &bank.maps[s.map as usize];
    let marks_t = visit_marks(bank, visited, s.map, s.x, s.y, p.visits);
    // the episode step t is the movers' clock: o_t sees them at t, the move and o_{t+1} at t+1
    let t = s.step;
    let o_t = observe(&bank.cell_at_step(s.map, s.x, s.y, t), s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale);
    let static_legal = (bank.cell(s.map, s.x, s.y).rays >> (4 * a)) & 15 != 0;
    let (tx, ty) = ((s.x as i32 + ACTIONS[a].0) as u32, (s.y as i32 + ACTIONS[a].1) as u32);
    let legal = static_legal && !bank.hits_mover(s.map, pack_pos(s.x, s.y), pack_pos(tx, ty), t);
    // a collision "moves" by (0, 0): the target cell is the current one (as in env.wgsl)
    let (dx, dy) = if legal { ACTIONS[a] } else { (0, 0) };
    let (x0, y0) = (s.x, s.y);
    let nx = (s.x as i32 + dx) as u32;
    let ny = (s.y as i32 + dy) as u32;
    let next = bank.cell_at_step(s.map, nx, ny, t + 1);
    let Outcome { diag, reached, reward, gamma, terminal } = outcome(p, a, legal, nx, ny, s.gx, s.gy, &next);
    s.diagonal += (legal && diag) as u32;
    s.cardinal += (legal && !diag) as u32;
    if !legal {
        st.collisions += 1;
    }
    let t1 = s.step + 1;
    let truncated = !terminal && t1 >= m.step_limit;
    s.x = nx;
    s.y = ny;
    s.ret += reward;
    let o_next = observe(&next, nx, ny, s.gx, s.gy, m, p.goal_inv_scale);
    if p.visits > 0 {
        mark_visited(visited, bank.stride, nx, ny);
    }
    let marks_next = visit_marks(bank, visited, s.map, nx, ny, p.visits);
    *tr = Transition {
        obs: o_t,
        next_obs: o_next,
        action: a as u32,
        reward,
        gamma,
        terminal: terminal as u32,
        truncated: truncated as u32,
        step: s.step,
        pos: pack_pos(x0, y0),
        next_pos: pack_pos(nx, ny),
        occupancy: occupancy_words(p, bank.occupancy_at_step(s.map, x0, y0, t), marks_t, x0, y0, s.gx, s.gy),
        next_occupancy: occupancy_words(p, bank.occupancy_at_step(s.map, nx, ny, t1), marks_next, nx, ny, s.gx, s.gy),
    };
    let k1 = s.iteration.wrapping_add(1);
    let mut o_now = o_next;
    if terminal || truncated {
        record_episode(st, s, t1, truncated, reached);
        *s = reset_env(bank, p.seed, e, k1, episode_map(p, e, k1, s.map));
        o_now = observe(&bank.cell_at_step(s.map, s.x, s.y, 0), s.x, s.y, s.gx, s.gy, &bank.maps[s.map as usize], p.goal_inv_scale);
        if p.visits > 0 {
            start_visits(visited, bank.stride, s);
        }
    } else {
        s.step = t1;
        s.iteration = k1;
    }
    obs.copy_from_slice(&o_now);
    let marks = visit_marks(bank, visited, s.map, s.x, s.y, p.visits);
    *occupancy = occupancy_words(p, bank.occupancy_at_step(s.map, s.x, s.y, s.step), marks, s.x, s.y, s.gx, s.gy);
}

/// Env `e` with state `s` begins a new episode at its current iteration k (as if it had
/// auto-reset at step k - 1): the map of [`episode_map`], a pair drawn as in [`reset_env`].
/// Returns the new state and its observation. Used when the map bank is replaced
/// ([`EnvCpu::replace_bank`]); statistics and the ring are not touched, the env's visits begin
/// anew with [`start_visits`] (the caller's part).
pub fn restart_env(bank: &MapBank, p: &StepParams, e: u32, s: &EnvState) -> (EnvState, [f32; OBS_DIM]) {
    let k = s.iteration;
    let s = reset_env(bank, p.seed, e, k, episode_map(p, e, k, s.map));
    let o = observe(&bank.cell_at_step(s.map, s.x, s.y, 0), s.x, s.y, s.gx, s.gy, &bank.maps[s.map as usize], p.goal_inv_scale);
    (s, o)
}

/// What [`EnvCpu`] precomputes for its step.
struct Tables {
    /// The 8 ray floats (count / R) of every bank cell, in action order.
    rays: Vec<[f32; NUM_ACTIONS]>,
    /// Per env: pcg(e ^ pcg(purpose)) for EPSILON, RANDOM_ACTION, START_GOAL and MAP.
    pre: Vec<[u32; 4]>,
}

impl Tables {
    fn new(bank: &MapBank, n: usize) -> Self {
        let rays =
            bank.cells.iter().map(|c| std::array::from_fn(|a| ((c.rays >> (4 * a)) & 15) as f32 * (1.0 / RAY_RANGE as f32))).collect();
        let pre = (0..n as u32)
            .map(|e| [purpose::EPSILON, purpose::RANDOM_ACTION, purpose::START_GOAL, purpose::MAP].map(|p| pcg(e ^ pcg(p))))
            .collect();
        Tables { rays, pre }
    }
}

/// [`hash4`] from its precomputed inner rounds `pre` (see [`Tables::pre`]).
#[inline(always)]
fn hash_pre(seed: u32, iteration: u32, pre: u32) -> u32 {
    pcg(seed ^ pcg(iteration ^ pre))
}

/// [`observe`] from the cell's ray floats.
#[inline(always)]
fn observe_fast(rays: &[f32; NUM_ACTIONS], x: u32, y: u32, gx: u32, gy: u32, m: &MapInfo, goal_inv_scale: f32) -> [f32; OBS_DIM] {
    let mut o = [0.0f32; OBS_DIM];
    o[..NUM_ACTIONS].copy_from_slice(rays);
    o[NUM_ACTIONS..].copy_from_slice(&goal_features(x, y, gx, gy, m, goal_inv_scale));
    o
}

/// [`act_one`] of env `e` in state `s` with its precomputed hash rounds `pre`: on a map without
/// movers the free moves are the rays of its current observation `obs` that are not 0.
#[inline(always)]
fn act_env(p: &ActParams, bank: &MapBank, pre: &[u32; 4], s: &EnvState, q: &[f32], obs: &[f32]) -> u32 {
    let iteration = s.iteration;
    let u = unit_f32(hash_pre(p.seed, iteration, pre[0]));
    if u < p.epsilon {
        let h = hash_pre(p.seed, iteration, pre[1]);
        let free = if p.safe == 0 {
            0
        } else if bank.mover_ranges[s.map as usize][1] == 0 {
            obs[..NUM_ACTIONS].iter().enumerate().fold(0, |f, (a, r)| f | ((*r > 0.0) as u32) << a)
        } else {
            free_moves(bank, s)
        };
        let count = free.count_ones();
        if p.safe == 0 || count == 0 {
            return h % NUM_ACTIONS as u32;
        }
        let mut pick = h % count;
        for a in 0..NUM_ACTIONS {
            if free >> a & 1 != 0 {
                if pick == 0 {
                    return a as u32;
                }
                pick -= 1;
            }
        }
    }
    // the first maximum, without branches
    let q = &q[..NUM_ACTIONS];
    let (mut best, mut best_q) = (0u32, q[0]);
    for (a, &v) in q.iter().enumerate().skip(1) {
        let better = v > best_q;
        best = if better { a as u32 } else { best };
        best_q = if better { v } else { best_q };
    }
    best
}

/// [`step_one`] of env `e` whose current observation `obs` and occupancy words `occupancy` hold
/// (as [`EnvCpu`] keeps them), with the precomputed tables; `visited` is its bitset.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step_env(
    bank: &MapBank,
    tables: &Tables,
    p: &StepParams,
    e: usize,
    s: &mut EnvState,
    st: &mut EnvStats,
    action: u32,
    obs: &mut [f32],
    occupancy: &mut Occupancy,
    visited: &mut [u32],
    tr: &mut Transition,
) {
    let a = (action % NUM_ACTIONS as u32) as usize;
    let m = &bank.maps[s.map as usize];
    let movers = bank.mover_ranges[s.map as usize][1] != 0;
    let at = (m.cell_base + s.y * bank.stride + s.x) as usize;
    let mut legal = (bank.cells[at].rays >> (4 * a)) & 15 != 0;
    if movers && legal {
        let (tx, ty) = ((s.x as i32 + ACTIONS[a].0) as u32, (s.y as i32 + ACTIONS[a].1) as u32);
        legal = !bank.hits_mover(s.map, pack_pos(s.x, s.y), pack_pos(tx, ty), s.step);
    }
    let (dx, dy) = if legal { ACTIONS[a] } else { (0, 0) };
    let (x0, y0) = (s.x, s.y);
    let nx = (s.x as i32 + dx) as u32;
    let ny = (s.y as i32 + dy) as u32;
    let next_at = (m.cell_base + ny * bank.stride + nx) as usize;
    let sensed;
    let next = if movers {
        sensed = bank.cell_at_step(s.map, nx, ny, s.step + 1);
        &sensed
    } else {
        &bank.cells[next_at]
    };
    let Outcome { diag, reached, reward, gamma, terminal } = outcome(p, a, legal, nx, ny, s.gx, s.gy, next);
    s.diagonal += (legal && diag) as u32;
    s.cardinal += (legal && !diag) as u32;
    st.collisions += !legal as u32;
    let t1 = s.step + 1;
    let truncated = !terminal && t1 >= m.step_limit;
    s.x = nx;
    s.y = ny;
    s.ret += reward;
    let o_next = if movers {
        observe(next, nx, ny, s.gx, s.gy, m, p.goal_inv_scale)
    } else {
        observe_fast(&tables.rays[next_at], nx, ny, s.gx, s.gy, m, p.goal_inv_scale)
    };
    tr.obs.copy_from_slice(&obs[..OBS_DIM]);
    tr.next_obs = o_next;
    tr.action = a as u32;
    tr.reward = reward;
    tr.gamma = gamma;
    tr.terminal = terminal as u32;
    tr.truncated = truncated as u32;
    tr.step = s.step;
    tr.pos = pack_pos(x0, y0);
    tr.next_pos = pack_pos(nx, ny);
    let patch = p.patch != 0;
    let next_patch = match (patch, movers) {
        (false, _) => [0; PATCH_WORDS],
        (true, false) => bank.occupancy[next_at],
        (true, true) => bank.occupancy_at_step(s.map, nx, ny, t1),
    };
    let visits = p.visits != 0;
    let next_marks = if visits {
        mark_visited(visited, bank.stride, nx, ny);
        visit_marks(bank, visited, s.map, nx, ny, p.visits)
    } else {
        [0; VISIT_WORDS]
    };
    let next_occupancy = occupancy_words(p, next_patch, next_marks, nx, ny, s.gx, s.gy);
    tr.occupancy = *occupancy;
    tr.next_occupancy = next_occupancy;
    let k1 = s.iteration.wrapping_add(1);
    if terminal || truncated {
        record_episode(st, s, t1, truncated, reached);
        // episode_map and reset_env with the precomputed hash rounds
        let map = if p.draw_maps != 0 { hash_pre(p.seed, k1, tables.pre[e][3]) % p.num_maps } else { s.map };
        let m = &bank.maps[map as usize];
        let h = hash_pre(p.seed, k1, tables.pre[e][2]);
        let pr = bank.pairs[(m.pair_base + h % m.pair_count) as usize];
        *s = EnvState {
            x: pr.sx,
            y: pr.sy,
            gx: pr.gx,
            gy: pr.gy,
            map,
            step: 0,
            iteration: k1,
            cardinal: 0,
            diagonal: 0,
            opt_cardinal: pr.opt_cardinal,
            opt_diagonal: pr.opt_diagonal,
            ret: 0.0,
        };
        let start = (m.cell_base + s.y * bank.stride + s.x) as usize;
        let start_patch = if bank.mover_ranges[map as usize][1] == 0 {
            obs.copy_from_slice(&observe_fast(&tables.rays[start], s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale));
            if patch {
                bank.occupancy[start]
            } else {
                [0; PATCH_WORDS]
            }
        } else {
            obs.copy_from_slice(&observe(&bank.cell_at_step(map, s.x, s.y, 0), s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale));
            bank.occupancy_at_step(map, s.x, s.y, 0)
        };
        let start_marks = if visits {
            start_visits(visited, bank.stride, s);
            visit_marks(bank, visited, map, s.x, s.y, p.visits)
        } else {
            [0; VISIT_WORDS]
        };
        *occupancy = occupancy_words(p, start_patch, start_marks, s.x, s.y, s.gx, s.gy);
    } else {
        s.step = t1;
        s.iteration = k1;
        obs.copy_from_slice(&o_next);
        *occupancy = next_occupancy;
    }
}

/// Check `cfg` against `bank` and return each environment's map index.
pub fn check_config(bank: &MapBank, cfg: &EnvConfig) -> Result<Vec<u32>, EnvError> {
    let n = cfg.n;
    if n == 0 || n > MAX_ENVS {
        return Err(EnvError::BadCount { n, max: MAX_ENVS });
    }
    if cfg.capacity == 0 || !cfg.capacity.is_multiple_of(n) || cfg.capacity / n > u32::MAX as usize {
        return Err(EnvError::BadCapacity { capacity: cfg.capacity, n });
    }
    let g = cfg.goal_scale;
    if !(g == 0.0 || (g > 0.0 && g.is_finite() && (1.0 / g).is_finite())) {
        return Err(EnvError::Invalid(format!("goal_scale = {} must be 0 (off) or a finite number of cells > 0", cfg.goal_scale)));
    }
    check_patch(cfg.patch).map_err(EnvError::Invalid)?;
    check_visits(cfg.visits).map_err(EnvError::Invalid)?;
    check_route(cfg.route, cfg.patch).map_err(EnvError::Invalid)?;
    if bank.patch != cfg.patch {
        return Err(EnvError::Invalid(format!(
            "the map bank was built with patch = {}, the env config asks for patch = {}: build the bank under the same config",
            bank.patch, cfg.patch
        )));
    }
    if cfg.draw_maps && cfg.map_of.is_some() {
        return Err(EnvError::Invalid("draw_maps draws every episode's map: it cannot be combined with map_of".into()));
    }
    let maps = bank.num_maps() as u32;
    let map_of = match &cfg.map_of {
        None => (0..n as u32).map(|e| e % maps).collect(),
        Some(v) => {
            if v.len() != n {
                return Err(EnvError::Invalid(format!("map_of has {} entries for {n} environments", v.len())));
            }
            if let Some((e, m)) = v.iter().enumerate().find(|(_, m)| **m >= maps) {
                return Err(EnvError::Invalid(format!("environment {e} uses map {m} but the bank has {maps} maps")));
            }
            v.clone()
        }
    };
    Ok(map_of)
}

/// Initial states (every env begins an episode at iteration 0, on map [`episode_map`] of its
/// map in `map_of` or e mod M) and observations `[N, 11]`.
pub fn initial_state(bank: &MapBank, cfg: &EnvConfig) -> Result<(Vec<EnvState>, Vec<f32>), EnvError> {
    let map_of = check_config(bank, cfg)?;
    let p = StepParams::new(cfg, bank.stride, bank.num_maps() as u32);
    let state: Vec<EnvState> =
        map_of.iter().enumerate().map(|(e, &m)| reset_env(bank, cfg.seed, e as u32, 0, episode_map(&p, e as u32, 0, m))).collect();
    let mut obs = vec![0.0; cfg.n * OBS_DIM];
    for (s, o) in state.iter().zip(obs.chunks_mut(OBS_DIM)) {
        let m = &bank.maps[s.map as usize];
        o.copy_from_slice(&observe(&bank.cell_at_step(s.map, s.x, s.y, s.step), s.x, s.y, s.gx, s.gy, m, p.goal_inv_scale));
    }
    Ok((state, obs))
}

/// The visited-cells bitsets `[N, p.visit_words]` of the envs in `state` at the start of their
/// episodes: each its start cell ([`start_visits`]; empty when visits are off).
pub fn initial_visits(bank: &MapBank, p: &StepParams, state: &[EnvState]) -> Vec<u32> {
    let w = p.visit_words as usize;
    let mut visited = vec![0u32; state.len() * w];
    if w > 0 {
        for (s, v) in state.iter().zip(visited.chunks_mut(w)) {
            start_visits(v, bank.stride, s);
        }
    }
    visited
}

/// The occupancy words `[N]` of the envs in `state` at their current cells and steps: the patch
/// ([`MapBank::occupancy_at_step`]) and the visit marks of their bitsets `visited`
/// `[N, p.visit_words]` ([`visit_marks`]).
pub fn occupancy_of(bank: &MapBank, p: &StepParams, state: &[EnvState], visited: &[u32]) -> Vec<Occupancy> {
    let w = p.visit_words as usize;
    state
        .iter()
        .enumerate()
        .map(|(e, s)| {
            let v = &visited[e * w..(e + 1) * w];
            let marks = visit_marks(bank, v, s.map, s.x, s.y, p.visits);
            occupancy_words(p, bank.occupancy_at_step(s.map, s.x, s.y, s.step), marks, s.x, s.y, s.gx, s.gy)
        })
        .collect()
}

/// N environments on the CPU. Buffers (row-major, as on the GPU): `state [N]`, `stats [N]`,
/// `obs [N, 11]`, `occupancy [N]` (4 words each), `visited [N, params.visit_words]`, `q [N, 8]`,
/// `actions [N]`, `ring [capacity]`. `obs` and `occupancy` hold the observation of every env's
/// current state (the step reads o_t from them), `visited` the cells of its episode so far and
/// `bank` the maps the step tables were built from: change them only through [`EnvCpu::new`],
/// the step and [`EnvCpu::replace_bank`].
pub struct EnvCpu {
    pub cfg: EnvConfig,
    pub bank: MapBank,
    pub params: StepParams,
    pub act_params: ActParams,
    pub state: Vec<EnvState>,
    pub stats: Vec<EnvStats>,
    pub obs: Vec<f32>,
    /// The occupancy words of every env's current observation: the patch
    /// ([`MapBank::occupancy_at`]; 0 when the patch is off), then the visit marks
    /// ([`visit_marks`]; 0 when visits are off).
    pub occupancy: Vec<Occupancy>,
    /// `[N, params.visit_words]` every env's visited cells in its episode (empty when visits are
    /// off).
    pub visited: Vec<u32>,
    pub q: Vec<f32>,
    pub actions: Vec<u32>,
    pub ring: Vec<Transition>,
    tables: Tables,
}

/// Environments per rayon task.
const MIN_TASK: usize = 512;

/// One task's share of the env buffers: envs `e0 .. e0 + state.len()`.
struct Block<'a> {
    e0: usize,
    state: &'a mut [EnvState],
    stats: &'a mut [EnvStats],
    obs: &'a mut [f32],
    occupancy: &'a mut [Occupancy],
    /// The blocks' visited-cells bitsets (empty when visits are off).
    visited: &'a mut [u32],
    actions: &'a mut [u32],
    q: &'a [f32],
    ring: &'a mut [Transition],
}

/// Act (with `act` = Some) and step every env of block `b`, in env order.
fn run_block(bank: &MapBank, tables: &Tables, p: &StepParams, act: Option<&ActParams>, b: Block<'_>) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn avx2(bank: &MapBank, tables: &Tables, p: &StepParams, act: Option<&ActParams>, b: Block<'_>) {
            run_block_impl(bank, tables, p, act, b)
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { avx2(bank, tables, p, act, b) };
        }
    }
    run_block_impl(bank, tables, p, act, b)
}

#[inline(always)]
fn run_block_impl(bank: &MapBank, tables: &Tables, p: &StepParams, act: Option<&ActParams>, b: Block<'_>) {
    for (i, s) in b.state.iter_mut().enumerate() {
        let e = b.e0 + i;
        let obs = &mut b.obs[i * OBS_DIM..(i + 1) * OBS_DIM];
        if let Some(ap) = act {
            b.actions[i] = act_env(ap, bank, &tables.pre[e], s, &b.q[i * NUM_ACTIONS..(i + 1) * NUM_ACTIONS], obs);
        }
        let w = p.visit_words as usize;
        let visited = &mut b.visited[i * w..(i + 1) * w];
        step_env(bank, tables, p, e, s, &mut b.stats[i], b.actions[i], obs, &mut b.occupancy[i], visited, &mut b.ring[i]);
    }
}

impl EnvCpu {
    pub fn new(bank: MapBank, cfg: &EnvConfig) -> Result<EnvCpu, EnvError> {
        let (state, obs) = initial_state(&bank, cfg)?;
        let n = cfg.n;
        let params = StepParams::of_bank(cfg, &bank);
        let visited = initial_visits(&bank, &params, &state);
        let occupancy = occupancy_of(&bank, &params, &state, &visited);
        Ok(EnvCpu {
            cfg: cfg.clone(),
            params,
            act_params: ActParams { n: n as u32, seed: cfg.seed, epsilon: 1.0, safe: cfg.safe_exploration as u32 },
            tables: Tables::new(&bank, n),
            bank,
            state,
            stats: vec![EnvStats::default(); n],
            obs,
            occupancy,
            visited,
            q: vec![0.0; n * NUM_ACTIONS],
            actions: vec![0; n],
            ring: vec![Transition::default(); cfg.capacity],
        })
    }

    pub fn n(&self) -> usize {
        self.cfg.n
    }

    /// Replace the map bank by `bank` of the same size ([`super::BankSize::check_replacement`]):
    /// the per-cell tables are rebuilt and every env begins a new episode at its current
    /// iteration on the new bank ([`restart_env`], its visits anew). Its unfinished episode is not recorded in
    /// the statistics; the replay ring is kept (windows never reach back past an episode start,
    /// and every env's step-in-episode is 0 again). `bank` must have been built under this
    /// env's reward constants and step limit.
    pub fn replace_bank(&mut self, bank: MapBank) -> Result<(), EnvError> {
        self.bank.size().check_replacement(&bank.size())?;
        self.bank = bank;
        self.tables = Tables::new(&self.bank, self.cfg.n);
        let (bank, p) = (&self.bank, &self.params);
        self.state.par_iter_mut().zip(self.obs.par_chunks_mut(OBS_DIM)).enumerate().with_min_len(MIN_TASK).for_each(|(e, (s, o))| {
            let (s1, o1) = restart_env(bank, p, e as u32, s);
            *s = s1;
            o.copy_from_slice(&o1);
        });
        let w = p.visit_words as usize;
        if w > 0 {
            for (s, v) in self.state.iter().zip(self.visited.chunks_mut(w)) {
                start_visits(v, bank.stride, s);
            }
        }
        self.occupancy = occupancy_of(&self.bank, &self.params, &self.state, &self.visited);
        Ok(())
    }

    /// Probability of a random action in [`EnvCpu::act`].
    pub fn set_epsilon(&mut self, epsilon: f32) {
        self.act_params.epsilon = epsilon;
    }

    /// Epsilon-greedy actions from `q` into `actions` ([`act_one`] of every env).
    pub fn act(&mut self) {
        let p = self.act_params;
        let (state, obs, tables, bank) = (&self.state, &self.obs, &self.tables, &self.bank);
        self.actions.par_chunks_mut(MIN_TASK).zip(self.q.par_chunks(MIN_TASK * NUM_ACTIONS)).enumerate().for_each(|(c, (a, q))| {
            for (i, a) in a.iter_mut().enumerate() {
                let e = c * MIN_TASK + i;
                *a = act_env(
                    &p,
                    bank,
                    &tables.pre[e],
                    &state[e],
                    &q[i * NUM_ACTIONS..(i + 1) * NUM_ACTIONS],
                    &obs[e * OBS_DIM..(e + 1) * OBS_DIM],
                );
            }
        });
    }

    /// One step of every environment with `actions` ([`step_one`] of every env).
    pub fn step(&mut self) {
        self.pass(false);
    }

    /// `steps` iterations: epsilon-greedy from `q` then a step when `act` (both in one pass over
    /// the envs), else steps with the current `actions`.
    pub fn run(&mut self, steps: usize, act: bool) {
        for _ in 0..steps {
            self.pass(act);
        }
    }

    /// One iteration of every env in blocks of [`MIN_TASK`] in parallel: act first with `act`,
    /// then step.
    fn pass(&mut self, act: bool) {
        let n = self.cfg.n;
        let row = (self.state[0].iteration % self.params.ring_rows) as usize;
        let ring = &mut self.ring[row * n..(row + 1) * n];
        let (bank, tables, p, ap) = (&self.bank, &self.tables, &self.params, self.act_params);
        let ap = act.then_some(&ap);
        // every block's share of the visited bitsets (empty slices when visits are off)
        let w = p.visit_words as usize;
        let mut rest = &mut self.visited[..];
        let visited: Vec<&mut [u32]> = (0..n.div_ceil(MIN_TASK))
            .map(|c| {
                let (block, tail) = std::mem::take(&mut rest).split_at_mut(MIN_TASK.min(n - c * MIN_TASK) * w);
                rest = tail;
                block
            })
            .collect();
        self.state
            .par_chunks_mut(MIN_TASK)
            .zip(self.stats.par_chunks_mut(MIN_TASK))
            .zip(self.obs.par_chunks_mut(MIN_TASK * OBS_DIM))
            .zip(self.occupancy.par_chunks_mut(MIN_TASK))
            .zip(self.actions.par_chunks_mut(MIN_TASK))
            .zip(self.q.par_chunks(MIN_TASK * NUM_ACTIONS))
            .zip(ring.par_chunks_mut(MIN_TASK))
            .zip(visited.into_par_iter())
            .enumerate()
            .for_each(|(c, (((((((state, stats), obs), occupancy), actions), q), ring), visited))| {
                run_block(bank, tables, p, ap, Block { e0: c * MIN_TASK, state, stats, obs, occupancy, visited, actions, q, ring })
            });
    }

    /// The fixed-order reduction of the statistics since the last clear.
    pub fn stats(&self) -> EpisodeSummary {
        EpisodeSummary::from_total(stats::reduce(&self.stats))
    }

    pub fn clear_stats(&mut self) {
        self.stats.iter_mut().for_each(|s| *s = EnvStats::default());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Cell, EnvStats, MapInfo, PairRec};
    #[test]
    fn buffer_structs_have_the_wgsl_sizes() {
        use std::mem::size_of;
        assert_eq!(size_of::<Transition>(), TRANSITION_WORDS * 4);
        assert_eq!(std::mem::offset_of!(Transition, occupancy), 30 * 4);
        assert_eq!(std::mem::offset_of!(Transition, next_occupancy), 37 * 4);
        assert_eq!(size_of::<EnvState>(), 48);
        assert_eq!(size_of::<EnvStats>(), 32);
        assert_eq!(size_of::<MapInfo>(), 32);
        assert_eq!(size_of::<Cell>(), 12);
        assert_eq!(size_of::<PairRec>(), 24);
        assert_eq!(std::mem::offset_of!(Transition, action), 22 * 4);
        assert_eq!(std::mem::offset_of!(Transition, step), 27 * 4);
    }

    /// The plain per-env functions, stepped one env at a time: what [`EnvCpu`] must reproduce.
    struct Plain {
        state: Vec<EnvState>,
        stats: Vec<EnvStats>,
        obs: Vec<f32>,
        occupancy: Vec<Occupancy>,
        visited: Vec<u32>,
        actions: Vec<u32>,
        ring: Vec<Transition>,
    }

    impl Plain {
        fn iterate(&mut self, env: &EnvCpu, act: bool) {
            let n = env.n();
            let row = (self.state[0].iteration % env.params.ring_rows) as usize;
            for e in 0..n {
                let o = &mut self.obs[e * OBS_DIM..(e + 1) * OBS_DIM];
                if act {
                    let free = free_moves(&env.bank, &self.state[e]);
                    self.actions[e] = act_one(&env.act_params, e as u32, self.state[e].iteration, &env.q[e * 8..(e + 1) * 8], free);
                }
                let tr = &mut self.ring[row * n + e];
                let occ = &mut self.occupancy[e];
                let w = env.params.visit_words as usize;
                let v = &mut self.visited[e * w..(e + 1) * w];
                step_one(&env.bank, &env.params, e as u32, &mut self.state[e], &mut self.stats[e], self.actions[e], o, occ, v, tr);
            }
        }
    }

    /// The visits of env `e` in state `s` begin anew (after a bank replacement) in the bitsets
    /// `visited`; its occupancy words.
    fn restart_visits(env: &EnvCpu, visited: &mut [u32], e: usize, s: &EnvState) -> Occupancy {
        let w = env.params.visit_words as usize;
        let v = &mut visited[e * w..(e + 1) * w];
        if w > 0 {
            start_visits(v, env.bank.stride, s);
        }
        let marks = visit_marks(&env.bank, v, s.map, s.x, s.y, env.params.visits);
        occupancy_words(&env.params, env.bank.occupancy_at_step(s.map, s.x, s.y, 0), marks, s.x, s.y, s.gx, s.gy)
    }

    /// The visit marks of a k x k window at (x, y) on a `w` x `h` map whose visited cells in the
    /// episode are `seen`, by definition: bit j k + i for the cell (x - r + i, y - r + j) in `seen`.
    fn marks_by_definition(seen: &std::collections::HashSet<(i64, i64)>, x: u32, y: u32, k: u32) -> VisitWords {
        let r = (k as i64 - 1) / 2;
        let mut words = [0u32; VISIT_WORDS];
        for j in 0..k as i64 {
            for i in 0..k as i64 {
                if seen.contains(&(x as i64 - r + i, y as i64 - r + j)) {
                    let c = (j * k as i64 + i) as usize;
                    words[c / 32] |= 1 << (c % 32);
                }
            }
        }
        words
    }

    /// Visited cells of every env's episode, recomputed from the trajectory of its states (a
    /// state at step 0 begins an episode), and the visit marks checked against them: the current
    /// observations' and, for the ring slots of one iteration, o_t's (the cells before the step)
    /// and the true o_{t+1}'s (those and the cell it moved to, before any reset).
    struct Trajectories {
        seen: Vec<std::collections::HashSet<(i64, i64)>>,
    }

    impl Trajectories {
        fn new(env: &EnvCpu) -> Self {
            Trajectories { seen: env.state.iter().map(|s| [(s.x as i64, s.y as i64)].into()).collect() }
        }

        /// After a bank replacement every episode begins anew.
        fn restart(&mut self, env: &EnvCpu) {
            *self = Trajectories::new(env);
        }

        /// After the step of iteration `row`'s ring slots: check that step's transitions and the
        /// current observations, and count the marks set.
        fn check_step(&mut self, env: &EnvCpu, row: usize, what: &str) -> u64 {
            let (k, mut set) = (env.cfg.visits, 0u64);
            for (e, s) in env.state.iter().enumerate() {
                let tr = &env.ring[row * env.n() + e];
                let ((x0, y0), (x1, y1)) = (unpack_pos(tr.pos), unpack_pos(tr.next_pos));
                let seen = &mut self.seen[e];
                let want_t = if k == 0 { [0; VISIT_WORDS] } else { marks_by_definition(seen, x0, y0, k) };
                assert_eq!(tr.occupancy[PATCH_WORDS..ROUTE_WORD], want_t, "{what}: visit marks of o_t of env {e} at ({x0}, {y0})");
                seen.insert((x1 as i64, y1 as i64));
                let want_next = if k == 0 { [0; VISIT_WORDS] } else { marks_by_definition(seen, x1, y1, k) };
                assert_eq!(
                    tr.next_occupancy[PATCH_WORDS..ROUTE_WORD],
                    want_next,
                    "{what}: visit marks of o_t+1 of env {e} at ({x1}, {y1})"
                );
                if s.step == 0 {
                    *seen = [(s.x as i64, s.y as i64)].into();
                }
                let want = if k == 0 { [0; VISIT_WORDS] } else { marks_by_definition(seen, s.x, s.y, k) };
                assert_eq!(env.occupancy[e][PATCH_WORDS..ROUTE_WORD], want, "{what}: visit marks of env {e} at ({}, {})", s.x, s.y);
                set += (want[0].count_ones() + want[1].count_ones()) as u64;
            }
            set
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The goal features of state `s` on `bank` as [`EnvConfig::goal_scale`] defines them, for
    /// scale 0 and for a power-of-two scale (where dx / S is exact).
    fn goal_features_by_definition(bank: &MapBank, s: &EnvState, scale: f32) -> [f32; 3] {
        let m = &bank.maps[s.map as usize];
        let (dx, dy) = (s.gx as f32 - s.x as f32, s.gy as f32 - s.y as f32);
        let dist = (dx * dx + dy * dy).sqrt();
        if scale == 0.0 {
            let diagonal = ((m.width * m.width + m.height * m.height) as f32).sqrt();
            [dx / m.width as f32, dy / m.height as f32, dist / diagonal]
        } else {
            [(dx / scale).clamp(-1.0, 1.0), (dy / scale).clamp(-1.0, 1.0), (dist / scale).min(1.0)]
        }
    }

    /// The occupancy words of a robot at (x, y) of `grid` with a k x k patch, read from a copy of
    /// the grid padded by r = (k - 1) / 2 blocked cells on every side: the k x k block whose
    /// top-left corner is (x, y) in the padded copy, row by row, bit j * k + i.
    fn patch_by_reading(grid: &crate::map::Grid, x: u32, y: u32, k: u32) -> PatchWords {
        let r = ((k - 1) / 2) as usize;
        let (w, h) = (grid.width(), grid.height());
        let mut padded = vec![vec![true; w + 2 * r]; h + 2 * r];
        for (py, row) in padded.iter_mut().enumerate().skip(r).take(h) {
            for (px, c) in row.iter_mut().enumerate().skip(r).take(w) {
                *c = grid.is_blocked(crate::map::Pos::new((px - r) as u32, (py - r) as u32));
            }
        }
        let cells: Vec<bool> = (0..k as usize).flat_map(|j| padded[y as usize + j][x as usize..x as usize + k as usize].to_vec()).collect();
        let mut words = [0u32; PATCH_WORDS];
        for (c, b) in cells.iter().enumerate() {
            if *b {
                words[c / 32] |= 1 << (c % 32);
            }
        }
        words
    }

    /// Every env's state is the start of one of its map's pairs in `bank`, at step 0.
    fn at_pair_starts(bank: &MapBank, state: &[EnvState]) -> bool {
        state.iter().all(|s| {
            let m = &bank.maps[s.map as usize];
            let table = &bank.pairs[m.pair_base as usize..(m.pair_base + m.pair_count) as usize];
            s.step == 0
                && s.cardinal == 0
                && s.diagonal == 0
                && table.iter().any(|p| {
                    (p.sx, p.sy, p.gx, p.gy, p.opt_cardinal, p.opt_diagonal) == (s.x, s.y, s.gx, s.gy, s.opt_cardinal, s.opt_diagonal)
                })
        })
    }

    /// EnvCpu (tables, precomputed hash rounds, o_t from obs, one pass for act and step, in
    /// parallel) gives the bits of act_one / step_one run env by env: 3 maps of different
    /// sizes, N = 777 (a partial last block), both collision rules, safe and plain exploration,
    /// goal features over the map's size and over a scale (6: not a power of two, 8),
    /// fixed and drawn maps, epsilon-greedy over random Q and host-set actions above 7, 600
    /// iterations (many episodes end and reset), the map bank replaced by 3 other maps at
    /// iteration 301 (restart_env env by env). The goal features follow their definition. Five
    /// more cases with the occupancy patch on (k = 3, 5, 7, 9, 11): the occupancy words of the current
    /// observations and of the ring follow too, and equal a brute-force reading of the grids.
    /// With visit marks on (k = 3, 5, 7, with and without the patch) the marks of the current
    /// observations and of the ring equal the visited cells recomputed from every env's
    /// trajectory ([`Trajectories`]), across auto-resets and the bank replacement.
    #[test]
    fn env_cpu_steps_as_the_plain_functions() {
        use super::super::{BankShape, Collision};
        use crate::env::bench::random_shaped_bank;
        use rand::{RngExt, SeedableRng};
        let shape = BankShape { stride: 32, max_height: 20, pairs_per_map: 64 };
        let maps_a = [(20, 20, 0.2, 1u64), (13, 9, 0.25, 2), (32, 16, 0.15, 3)];
        let maps_b = [(31, 20, 0.1, 11u64), (10, 10, 0.3, 12), (25, 17, 0.2, 13)];
        for (collision, safe, goal_scale, draw_maps, patch, visits, route) in [
            (Collision::End, true, 0.0, false, 0, 0, false),
            (Collision::Stay, false, 6.0, true, 0, 3, false),
            (Collision::End, false, 8.0, true, 0, 0, false),
            (Collision::End, true, 0.0, false, 3, 5, true),
            (Collision::Stay, false, 6.0, true, 5, 0, true),
            (Collision::End, false, 8.0, true, 7, 7, false),
            (Collision::Stay, true, 8.0, true, 9, 0, false),
            (Collision::End, true, 8.0, true, 11, 5, true),
        ] {
            let mut cfg = EnvConfig::new(777, crate::map::Preset::Clearance);
            cfg.patch = patch;
            cfg.visits = visits;
            cfg.route = route;
            cfg.collision = collision;
            cfg.safe_exploration = safe;
            cfg.capacity = 777 * 4;
            cfg.seed = 99;
            cfg.goal_scale = goal_scale;
            cfg.draw_maps = draw_maps;
            let bank = random_shaped_bank(&maps_a, shape, &cfg).unwrap();
            let bank_b = random_shaped_bank(&maps_b, shape, &cfg).unwrap();
            let mut env = EnvCpu::new(bank, &cfg).unwrap();
            let mut plain = Plain {
                state: env.state.clone(),
                stats: env.stats.clone(),
                obs: env.obs.clone(),
                occupancy: env.occupancy.clone(),
                visited: env.visited.clone(),
                actions: env.actions.clone(),
                ring: env.ring.clone(),
            };
            let grids = |maps: &[(usize, usize, f64, u64)]| -> Vec<crate::map::Grid> {
                maps.iter().map(|&(w, h, c, seed)| crate::env::bench::random_grid(w, h, c, seed)).collect()
            };
            let (grids_a, grids_b) = (grids(&maps_a), grids(&maps_b));
            let (mut patch_bits_set, mut route_nibbles) = (0u64, [0u64; 16]);
            let (mut walks, mut marks_set) = (Trajectories::new(&env), 0u64);
            assert_eq!(env.visited.len(), if visits > 0 { 777 * 20 } else { 0 }, "32 x 20 cells: 20 words per env");
            let mut rng = rand::rngs::StdRng::seed_from_u64(5);
            let mut maps_seen = vec![std::collections::BTreeSet::new(); 777];
            let mut starts = [0usize; 3];
            env.set_epsilon(0.3);
            for it in 0..600 {
                let what = format!(
                    "{collision:?} safe {safe} goal_scale {goal_scale} draw_maps {draw_maps} patch {patch} visits {visits} route {route} iteration {it}"
                );
                if it == 301 {
                    let episodes = env.stats();
                    env.replace_bank(bank_b.clone()).unwrap();
                    for (e, (s, o)) in plain.state.iter_mut().zip(plain.obs.chunks_mut(OBS_DIM)).enumerate() {
                        let (s1, o1) = restart_env(&env.bank, &env.params, e as u32, s);
                        *s = s1;
                        o.copy_from_slice(&o1);
                        plain.occupancy[e] = restart_visits(&env, &mut plain.visited, e, s);
                    }
                    assert_eq!(env.occupancy, plain.occupancy, "{what}: occupancy after the bank replacement");
                    assert_eq!(env.visited, plain.visited, "{what}: visited cells after the bank replacement");
                    walks.restart(&env);
                    assert_eq!(env.state, plain.state, "{what}: states after the bank replacement");
                    assert_eq!(bits(&env.obs), bits(&plain.obs), "{what}: observations after the bank replacement");
                    assert!(at_pair_starts(&bank_b, &env.state), "{what}: an env is not at a start of the new bank");
                    assert_eq!(env.stats(), episodes, "{what}: the replacement changed the statistics");
                }
                let act = it % 5 != 4;
                if act {
                    env.q = (0..777 * 8).map(|_| rng.random_range(-1.0..1.0)).collect();
                } else {
                    env.actions = (0..777).map(|_| rng.random_range(0..20)).collect();
                    plain.actions = env.actions.clone();
                }
                let row = (env.state[0].iteration % env.params.ring_rows) as usize;
                plain.iterate(&env, act);
                if it % 3 == 0 {
                    env.run(1, act);
                } else {
                    // the separate passes the backends call
                    if act {
                        env.act();
                    }
                    env.step();
                }
                assert_eq!(env.state, plain.state, "{what}: states");
                assert_eq!(env.actions, plain.actions, "{what}: actions");
                assert_eq!(bits(&env.obs), bits(&plain.obs), "{what}: observations");
                assert_eq!(env.occupancy, plain.occupancy, "{what}: occupancy words");
                assert_eq!(env.visited, plain.visited, "{what}: visited cells");
                marks_set += walks.check_step(&env, row, &what);
                let grids = if it >= 301 { &grids_b } else { &grids_a };
                for (e, s) in env.state.iter().enumerate() {
                    let want = if patch == 0 { [0; PATCH_WORDS] } else { patch_by_reading(&grids[s.map as usize], s.x, s.y, patch) };
                    assert_eq!(env.occupancy[e][..PATCH_WORDS], want, "{what}: occupancy of env {e} at ({}, {})", s.x, s.y);
                    patch_bits_set += want.iter().map(|w| w.count_ones()).sum::<u32>() as u64;
                    // the route of the current observation: over the patch read from the grid, to its goal
                    let (dx, dy) = (s.gx as i32 - s.x as i32, s.gy as i32 - s.y as i32);
                    let route_want = if route { crate::env::route::route_word(&want, patch, dx, dy) } else { 0 };
                    assert_eq!(env.occupancy[e][ROUTE_WORD], route_want, "{what}: route of env {e} at ({}, {})", s.x, s.y);
                    (0..8).for_each(|a| route_nibbles[(route_want >> (4 * a) & 15) as usize] += route as u64);
                }
                for t in &env.ring {
                    assert!(
                        patch > 0
                            || (t.occupancy[..PATCH_WORDS] == [0; PATCH_WORDS] && t.next_occupancy[..PATCH_WORDS] == [0; PATCH_WORDS]),
                        "{what}: occupancy words with the patch off"
                    );
                }
                assert!(env.stats == plain.stats, "{what}: statistics");
                assert!(env.ring.iter().zip(&plain.ring).all(|(a, b)| bytemuck::bytes_of(a) == bytemuck::bytes_of(b)), "{what}: ring");
                if goal_scale != 6.0 {
                    for (e, s) in env.state.iter().enumerate() {
                        let want = goal_features_by_definition(&env.bank, s, goal_scale);
                        assert_eq!(bits(&env.obs[e * OBS_DIM + 8..(e + 1) * OBS_DIM]), bits(&want), "{what}: goal features of env {e}");
                    }
                }
                for (e, s) in env.state.iter().enumerate() {
                    maps_seen[e].insert(s.map);
                    starts[s.map as usize] += (s.step == 0) as usize;
                    if !draw_maps {
                        assert_eq!(s.map, e as u32 % 3, "{what}: env {e} left its map");
                    }
                }
            }
            assert!(env.stats.iter().map(|s| s.episodes).sum::<u32>() > 1000, "too few episodes ended");
            // a k x k patch sees obstacles and borders: about 20% of its cells and more
            let per_obs = patch_bits_set as f64 / (600.0 * 777.0);
            assert!(patch == 0 || per_obs > 0.15 * (patch * patch) as f64, "patch {patch}: {per_obs} blocked cells per observation");
            // the own cell and, along the walk, several more of the window are marked
            let marks_per_obs = marks_set as f64 / (600.0 * 777.0);
            // with the route: moves on a cheapest route, blocked moves and most extra costs between
            let extra_costs = (1..15).filter(|&n| route_nibbles[n] > 0).count();
            assert!(
                !route || (route_nibbles[0] > 0 && route_nibbles[15] > 0 && extra_costs >= 10),
                "patch {patch}: route nibbles {route_nibbles:?}"
            );
            assert!(visits == 0 || marks_per_obs > 2.0, "visits {visits}: {marks_per_obs} cells marked per observation");
            if draw_maps {
                // fixed maps: each env plays one map; drawn: most play several, each map begins about a
                // third of the episodes
                let all = maps_seen.iter().filter(|m| m.len() == 3).count();
                let total: usize = starts.iter().sum();
                let even = starts.iter().all(|&c| c.abs_diff(total / 3) < total / 30);
                assert!(all > 300 && even, "{all} envs played all 3 maps; episodes begun per map {starts:?}");
            }
            if goal_scale > 0.0 {
                let clipped = env.obs.chunks(OBS_DIM).filter(|o| o[8].abs() == 1.0 || o[9].abs() == 1.0).count();
                let inside = env.obs.chunks(OBS_DIM).filter(|o| o[8].abs() < 1.0 && o[9].abs() < 1.0).count();
                assert!(clipped > 50 && inside > 50, "goal offsets: {clipped} clipped, {inside} inside the scale");
            }
        }
    }

    /// With movers (8 on each of 3 maps of different sizes, N = 777): EnvCpu gives the bits of
    /// act_one / step_one env by env, in both collision modes, with safe and plain exploration,
    /// the occupancy patch on and off, epsilon-greedy from random Q and host-set actions, 400
    /// iterations, the bank replaced at 201 by the same maps with the movers' phases shifted (the
    /// movers travel with the bank). The movers matter: some rays are shorter than the static
    /// ones, some statically legal moves collide, some rewards come from the movers' part, and
    /// with safe exploration and epsilon 1 nothing collides.
    #[test]
    fn env_cpu_steps_as_the_plain_functions_with_movers() {
        use super::super::Collision;
        use crate::env::bench::{random_mover_bank, shifted_mover_bank};
        use rand::{RngExt, SeedableRng};
        let maps = [(20, 20, 0.15, 1u64), (13, 9, 0.2, 2), (24, 16, 0.1, 3)];
        for (collision, safe, patch, visits) in
            [(Collision::End, true, 5, 3), (Collision::Stay, false, 0, 0), (Collision::Stay, true, 7, 7)]
        {
            let mut cfg = EnvConfig::new(777, crate::map::Preset::Clearance);
            (cfg.collision, cfg.safe_exploration, cfg.patch, cfg.capacity, cfg.seed) = (collision, safe, patch, 777 * 4, 17);
            cfg.visits = visits;
            let (bank, _, _) = random_mover_bank(&maps, 8, &cfg).unwrap();
            let bank_b = shifted_mover_bank(&maps, 8, 5, &cfg).unwrap().expect("pairs among the shifted movers");
            assert!(bank.movers.len() == 24 && bank.size() == bank_b.size() && bank.movers != bank_b.movers);
            let mut env = EnvCpu::new(bank, &cfg).unwrap();
            let mut plain = Plain {
                state: env.state.clone(),
                stats: env.stats.clone(),
                obs: env.obs.clone(),
                occupancy: env.occupancy.clone(),
                visited: env.visited.clone(),
                actions: env.actions.clone(),
                ring: env.ring.clone(),
            };
            let mut rng = rand::rngs::StdRng::seed_from_u64(8);
            let (mut cut_rays, mut mover_hits, mut mover_rewards) = (0usize, 0usize, 0usize);
            for it in 0..400 {
                let what = format!("{collision:?} safe {safe} patch {patch} visits {visits} iteration {it}");
                if it == 201 {
                    env.replace_bank(bank_b.clone()).unwrap();
                    for (e, (s, o)) in plain.state.iter_mut().zip(plain.obs.chunks_mut(OBS_DIM)).enumerate() {
                        let (s1, o1) = restart_env(&env.bank, &env.params, e as u32, s);
                        *s = s1;
                        o.copy_from_slice(&o1);
                        plain.occupancy[e] = restart_visits(&env, &mut plain.visited, e, s);
                    }
                    assert_eq!(env.bank.movers, bank_b.movers);
                }
                // epsilon 1 for the first 50 iterations: with safe exploration nothing collides
                env.set_epsilon(if it < 50 { 1.0 } else { 0.3 });
                let act = it % 5 != 4;
                if act {
                    env.q = (0..777 * 8).map(|_| rng.random_range(-1.0..1.0)).collect();
                } else {
                    env.actions = (0..777).map(|_| rng.random_range(0..20)).collect();
                    plain.actions = env.actions.clone();
                }
                let before = env.state.clone();
                plain.iterate(&env, act);
                if it % 2 == 0 {
                    env.run(1, act);
                } else {
                    if act {
                        env.act();
                    }
                    env.step();
                }
                assert_eq!(env.state, plain.state, "{what}: states");
                assert_eq!(env.actions, plain.actions, "{what}: actions");
                assert_eq!(bits(&env.obs), bits(&plain.obs), "{what}: observations");
                assert_eq!(env.occupancy, plain.occupancy, "{what}: occupancy words");
                assert_eq!(env.visited, plain.visited, "{what}: visited cells");
                assert!(env.stats == plain.stats, "{what}: statistics");
                assert!(env.ring.iter().zip(&plain.ring).all(|(a, b)| bytemuck::bytes_of(a) == bytemuck::bytes_of(b)), "{what}: ring");
                let row = (before[0].iteration % env.params.ring_rows) as usize * 777;
                for (e, s) in before.iter().enumerate() {
                    let tr = &env.ring[row + e];
                    let cell = env.bank.cell(s.map, s.x, s.y);
                    let a = tr.action as usize;
                    cut_rays += (cell.rays != env.bank.cell_at_step(s.map, s.x, s.y, s.step).rays) as usize;
                    let static_legal = (cell.rays >> (4 * a)) & 15 != 0;
                    let hit = static_legal && tr.next_pos == tr.pos;
                    mover_hits += hit as usize;
                    if it < 50 && safe && act {
                        assert!(tr.next_pos != tr.pos, "{what}: env {e}: a safe random move collided");
                    }
                    if !hit && tr.next_pos != tr.pos && tr.terminal == 0 {
                        let (nx, ny) = unpack_pos(tr.next_pos);
                        mover_rewards +=
                            (env.bank.cell(s.map, nx, ny).reward != env.bank.cell_at_step(s.map, nx, ny, s.step + 1).reward) as usize;
                    }
                }
            }
            assert!(env.stats.iter().map(|s| s.episodes).sum::<u32>() > 500, "too few episodes ended");
            assert!(
                cut_rays > 1000 && mover_hits > 100 && mover_rewards > 1000,
                "rays cut {cut_rays}, mover hits {mover_hits}, mover rewards {mover_rewards}"
            );
        }
    }
}
