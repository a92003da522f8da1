//! Windows over the replay ring (DESIGN section 5), shared by acting and learning.
//!
//! The env step writes step k of environment e to slot (k mod rows) * N + e, rows = capacity / N
//! ([`crate::env`]). A state is the window of the last n observations of one episode, zero
//! before the episode began:
//! - acting at iteration K: window[n-1] = the current observation, window[n-1-i] = o_t of slot
//!   (K - i) for 1 <= i <= t (t = the env's step-in-episode), zero for i > t;
//! - learning from slot k with step-in-episode t: s[n-1-i] = o_t of slot (k - i) for i <= t;
//!   s' is the window after the last transition the sample takes (below), slot a with
//!   step-in-episode t_a: s'[n-1] = the true o_{t_a+1} of slot a and s'[n-1-i] = o_t of slot
//!   (a - i + 1) for 1 <= i <= t_a + 1.
//!
//! n-step targets (`n_step` = m_max): a sample drawn at step k of env e takes the transitions
//! k, k + 1, ..., k + m - 1 of that env, m <= m_max, stopping early after the first one that is
//! terminal or truncated, or before one that does not continue the episode (its step-in-episode
//! is not one more than the previous one's: an auto-reset). Its target fields are
//! - r = R * reward_scale with R = r_k + g_k r_{k+1} + g_k g_{k+1} r_{k+2} + ..., summed in
//!   this order: R = r_k, G = g_k, then for j = 1..m-1: R = R + G * r_{k+j}, G = G * g_{k+j}
//!   (each multiply and each add rounded on its own; the GPU kernel's multiply-adds round the
//!   same whether its compiler fuses them or not, shaders/replay_gather.wgsl);
//! - gamma = G = g_k ... g_{k+m-1} (each g the target cell's area discount, paper eq. 10);
//! - done = terminal of transition k + m - 1 (a truncation bootstraps: done = 0);
//! - s' = the window after transition k + m - 1 (slot a above).
//!
//! With m_max = 1 these are the one-step fields r_k * reward_scale, g_k, terminal_k and s' after
//! transition k. A step k can be drawn once k - (n - 1) is still in the ring and its m_max
//! transitions are written: K - rows + n - 1 <= k <= K - m_max after K steps. The GPU gather
//! kernel implements the same functions.
//!
//! Window rows: every observation in a window is one row of D = 11 + k^2 + v^2 floats
//! ([`Ring::row_len`]): its 11 floats, then with the occupancy patch on (side k = [`Ring::patch`])
//! the k^2 bits of its patch words (occupancy words 0..2) as 0.0 / 1.0 in bit order
//! ([`patch_floats`]), then with visit marks on (side v = [`Ring::visits`]) the v^2 bits of its
//! visit words (occupancy words 2..4) the same way; zero rows are all D floats 0. With k = v = 0
//! a row is the 11 floats.
//!
//! Hindsight relabelling (`her_fraction`, `her_horizon`; the "future" strategy): the host draws,
//! after the slots and from the same rng, which samples are relabelled and an offset j for each
//! ([`Ring::draw_relabel`]: j uniform in 0..=min(her_horizon - 1, K - 1 - k), so every
//! transition it may reach is written). For a relabelled sample at step k of env e:
//! - the goal g' is an achieved position later in its episode ([`Ring::hindsight_goal`]): walk
//!   the transitions k, k + 1, ..., k + j of env e while each continues the episode of the one
//!   before (as the n-step walk: the previous one neither terminal nor truncated, its
//!   step-in-episode one more); g' = next_pos of the last one walked that moved (next_pos !=
//!   pos: a collision stays in place and there is no wait action). If none moved (the sample
//!   collided and so did every later one walked) the sample is not relabelled;
//! - every transition its n-step walk takes is recomputed for g' ([`GoalRule::fields`]): one that
//!   moved onto g' reaches it: reward r_goal + the move's penalty, discount gamma_goal, terminal
//!   (what the env's `outcome` gives for the goal cell), so the n-step walk ends there; every other
//!   one keeps its stored reward, discount and terminal flag, which do not depend on the goal (a
//!   free cell's reward and area discount, or a collision's). A transition that reached the
//!   episode's own goal ended the episode, so the walks take it only when g' is that goal: its
//!   stored fields are the relabelled ones;
//! - the goal features obs[8..11] of every observation in s and s' (not the zero padding) are
//!   recomputed for g' from that observation's cell (`pos`, or `next_pos` for the true o_{t+1}
//!   ending s'), as the env computes them over `goal_scale` ([`crate::env::scaled_goal_features`];
//!   relabelling needs goal_scale > 0, so no map size is needed: the bank may have changed since).
//!
//! The rays, the patch and visit marks (they do not depend on the goal), the action and the
//! windows' rows are those of the unrelabelled sample.

use crate::env::route::route_floats;
use crate::env::{
    scaled_goal_features, unpack_pos, Occupancy, StepParams, Transition, OBS_DIM, PATCH_WORDS, ROUTE_FLOATS, ROUTE_WORD, TRANSITION_WORDS,
};
use crate::map::NUM_ACTIONS;
use crate::nn::Batch;
use rand::RngExt;

/// Most transitions of one n-step target.
pub const MAX_N_STEP: usize = 16;

/// The relabel word of a sample that keeps its episode's goal ([`Ring::draw_relabel`]).
pub const NO_RELABEL: u32 = u32::MAX;

/// Offset of the goal features in an observation: obs[GOAL_OBS..GOAL_OBS + 3].
pub const GOAL_OBS: usize = NUM_ACTIONS;

/// The reward rule a relabelled transition is recomputed with: the env's goal reward, move
/// penalties and goal discount, and the scale of the goal features (the env's f32 values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalRule {
    pub r_goal: f32,
    pub pen_cardinal: f32,
    pub pen_diagonal: f32,
    pub gamma_goal: f32,
    /// 1 / goal_scale: relabelling needs goal features over a scale (> 0), not over the map's size.
    pub goal_inv_scale: f32,
}

impl GoalRule {
    /// The rule of the env with step parameters `p`.
    pub fn new(p: &StepParams) -> Self {
        GoalRule {
            r_goal: p.r_goal,
            pen_cardinal: p.pen_cardinal,
            pen_diagonal: p.pen_diagonal,
            gamma_goal: p.gamma_goal,
            goal_inv_scale: p.goal_inv_scale,
        }
    }

    /// The rule of the env config `cfg` (its step parameters do not depend on the bank).
    pub fn of(cfg: &crate::env::EnvConfig) -> Self {
        Self::new(&StepParams::new(cfg, 0, 1))
    }

    /// Reward, discount and terminal flag of transition `tr` with the goal at the packed cell
    /// `goal` (module doc): a move onto the goal reaches it, everything else keeps its fields.
    pub fn fields(&self, tr: &Transition, goal: u32) -> (f32, f32, u32) {
        if tr.next_pos != tr.pos && tr.next_pos == goal {
            let pen = if tr.action as usize >= 4 { self.pen_diagonal } else { self.pen_cardinal };
            (self.r_goal + pen, self.gamma_goal, 1)
        } else {
            (tr.reward, tr.gamma, tr.terminal)
        }
    }

    /// The goal features obs[8..11] at the packed cell `pos` with the goal at `goal`.
    pub fn goal_features(&self, pos: u32, goal: u32) -> [f32; 3] {
        let ((x, y), (gx, gy)) = (unpack_pos(pos), unpack_pos(goal));
        scaled_goal_features(x, y, gx, gy, self.goal_inv_scale)
    }
}

/// Geometry of a replay ring: N environments, `rows` steps per environment, and how far a
/// learning sample reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ring {
    pub envs: usize,
    pub rows: usize,
    /// Window length n.
    pub window: usize,
    /// Most transitions of one learning sample's n-step target (1 = one-step targets).
    pub n_step: usize,
    /// Side k of the occupancy patch the window rows expand (0 = off).
    pub patch: usize,
    /// Side v of the window of visit marks the window rows expand after the patch (0 = off).
    pub visits: usize,
    /// The window rows end with the route's 8 floats ([`crate::env::route`]).
    pub route: bool,
}

/// The k^2 patch floats of occupancy words `occupancy` into `out` (`out.len()` = k^2): float c
/// is bit c (word c / 32, bit c % 32), 1.0 when that cell is blocked, else 0.0.
pub fn patch_floats(occupancy: &[u32], out: &mut [f32]) {
    for (c, v) in out.iter_mut().enumerate() {
        *v = ((occupancy[c / 32] >> (c % 32)) & 1) as f32;
    }
}

/// The n-step target of one sample, before the reward scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NStep {
    /// Ring slot of the last transition taken (its true next observation ends s').
    pub last: usize,
    /// Transitions taken, 1..=n_step.
    pub taken: usize,
    /// Discounted return R (unscaled).
    pub ret: f32,
    /// Discount product G.
    pub gamma: f32,
    /// Terminal flag of the last transition taken.
    pub terminal: u32,
}

impl Ring {
    /// Floats per window row D: 11 + k^2 + v^2, + 8 with the route ([`crate::env::input_dim`]).
    pub fn row_len(&self) -> usize {
        crate::env::input_dim(self.patch as u32, self.visits as u32, self.route)
    }

    /// Where a window row's route floats begin: 11 + k^2 + v^2.
    fn route_at(&self) -> usize {
        OBS_DIM + self.patch * self.patch + self.visits * self.visits
    }

    /// The route word ([`crate::env::route`]) of an observation with occupancy words `occupancy`
    /// at the packed cell `pos` with the goal at the packed cell `goal` (for a relabelled goal:
    /// the patch does not depend on the goal, the route does).
    pub fn route_word(&self, occupancy: &Occupancy, pos: u32, goal: u32) -> u32 {
        let ((x, y), (gx, gy)) = (unpack_pos(pos), unpack_pos(goal));
        crate::env::route::route_word(&occupancy[..PATCH_WORDS], self.patch as u32, gx as i32 - x as i32, gy as i32 - y as i32)
    }

    /// Window row `out` [D] of an observation: its 11 floats `obs`, then its patch floats (from
    /// occupancy words 0..PATCH_WORDS), then its visit floats (from the VISIT_WORDS after them),
    /// then with the route its route floats (from the route word).
    fn put_row(&self, out: &mut [f32], obs: &[f32], occupancy: Occupancy) {
        let (p, r) = (OBS_DIM + self.patch * self.patch, self.route_at());
        out[..OBS_DIM].copy_from_slice(obs);
        patch_floats(&occupancy[..PATCH_WORDS], &mut out[OBS_DIM..p]);
        patch_floats(&occupancy[PATCH_WORDS..ROUTE_WORD], &mut out[p..r]);
        route_floats(occupancy[ROUTE_WORD], &mut out[r..]);
    }

    /// Slot of step `k` of env `e`.
    pub fn slot(&self, k: u64, e: usize) -> usize {
        (k % self.rows as u64) as usize * self.envs + e
    }

    /// The slot `i` steps earlier of the same env as `slot`, wrapping.
    fn back(&self, slot: usize, i: usize) -> usize {
        let cap = self.rows * self.envs;
        (slot + cap - (i % self.rows) * self.envs) % cap
    }

    /// The slot `j` steps later of the same env as `slot`, wrapping.
    fn ahead(&self, slot: usize, j: usize) -> usize {
        (slot + (j % self.rows) * self.envs) % (self.rows * self.envs)
    }

    /// The steps that may be drawn after `steps` iterations: `Some((lo, hi))` inclusive.
    pub fn valid_steps(&self, steps: u64) -> Option<(u64, u64)> {
        let hi = steps.checked_sub(self.n_step as u64)?;
        let lo = (steps + self.window as u64 - 1).saturating_sub(self.rows as u64);
        (lo <= hi).then_some((lo, hi))
    }

    /// Number of transitions that may be drawn after `steps` iterations.
    pub fn valid_count(&self, steps: u64) -> u64 {
        self.valid_steps(steps).map_or(0, |(lo, hi)| (hi - lo + 1) * self.envs as u64)
    }

    /// `b` uniformly drawn (step, env) pairs, as ring slots. Panics if nothing is valid (the
    /// trainer starts learning only after `learning_starts` >= max(n, n_step) steps, with
    /// rows >= n + n_step).
    pub fn draw(&self, rng: &mut impl rand::Rng, steps: u64, b: usize) -> Vec<u32> {
        let (lo, hi) = self.valid_steps(steps).expect("no valid replay step yet");
        (0..b)
            .map(|_| {
                let k = rng.random_range(lo..=hi);
                let e = rng.random_range(0..self.envs);
                self.slot(k, e) as u32
            })
            .collect()
    }

    /// The acting window `[n, D]` of env `e` at iteration `k_now` with step-in-episode `t` and
    /// current observation `obs` (11 floats) with occupancy words `occupancy` (patch, visit marks).
    #[allow(clippy::too_many_arguments)]
    pub fn act_window(&self, ring: &[Transition], k_now: u64, e: usize, t: u32, obs: &[f32], occupancy: Occupancy, out: &mut [f32]) {
        let (n, d) = (self.window, self.row_len());
        out.fill(0.0);
        self.put_row(&mut out[(n - 1) * d..], obs, occupancy);
        for i in 1..n.min(t as usize + 1) {
            let tr = &ring[self.slot(k_now - i as u64, e)];
            self.put_row(&mut out[(n - 1 - i) * d..(n - i) * d], &tr.obs, tr.occupancy);
        }
    }

    /// The n-step target of ring slot `slot` (module doc): the transitions it takes, walking
    /// forward in its env, and their return, discount product and last terminal flag.
    pub fn n_step_target(&self, ring: &[Transition], slot: usize) -> NStep {
        self.n_step_target_for(ring, slot, None)
    }

    /// [`Ring::n_step_target`] with the goal at the packed cell `goal.0` under the rule `goal.1`
    /// (a relabelled sample: each transition's fields from [`GoalRule::fields`]), or the
    /// episode's goal (None: the stored fields).
    pub fn n_step_target_for(&self, ring: &[Transition], slot: usize, goal: Option<(u32, &GoalRule)>) -> NStep {
        let fields = |tr: &Transition| match goal {
            Some((g, rule)) => rule.fields(tr, g),
            None => (tr.reward, tr.gamma, tr.terminal),
        };
        let (ret, gamma, terminal) = fields(&ring[slot]);
        let mut out = NStep { last: slot, taken: 1, ret, gamma, terminal };
        for j in 1..self.n_step {
            let (prev, next) = (&ring[out.last], &ring[self.ahead(slot, j)]);
            if out.terminal != 0 || prev.truncated != 0 || next.step != prev.step.wrapping_add(1) {
                break;
            }
            let (r, g, d) = fields(next);
            out.ret += out.gamma * r;
            out.gamma *= g;
            out.terminal = d;
            out.last = self.ahead(slot, j);
            out.taken = j + 1;
        }
        out
    }

    /// The step the ring slot `slot` holds after `steps` >= 1 iterations: the latest k < steps
    /// in its row (the slot must hold a written step, as every drawn slot does).
    pub fn step_of(&self, slot: usize, steps: u64) -> u64 {
        let (rows, last) = (self.rows as u64, steps - 1);
        last - (last % rows + rows - (slot / self.envs) as u64 % rows) % rows
    }

    /// The relabel words [B] of the drawn `slots` after `steps` iterations, drawn from `rng`
    /// after the slots: a sample is relabelled with probability `fraction` and then holds its
    /// offset j, uniform in 0..=min(horizon - 1, steps - 1 - k) (k = its step), else
    /// [`NO_RELABEL`]. Empty, drawing nothing, when `fraction` is 0.
    pub fn draw_relabel(&self, rng: &mut impl rand::Rng, steps: u64, slots: &[u32], fraction: f32, horizon: u32) -> Vec<u32> {
        if fraction <= 0.0 {
            return Vec::new();
        }
        slots
            .iter()
            .map(|&slot| {
                if rng.random::<f32>() >= fraction {
                    return NO_RELABEL;
                }
                let future = steps - 1 - self.step_of(slot as usize, steps);
                rng.random_range(0..=future.min(horizon.max(1) as u64 - 1)) as u32
            })
            .collect()
    }

    /// Check the relabel words `words` of a batch of `batch` samples under `rule`: empty (no
    /// relabelling) or one per sample, each [`NO_RELABEL`] or an offset below the ring's rows,
    /// and relabelling only with goal features over a scale.
    pub fn check_relabel(&self, words: &[u32], batch: usize, rule: &GoalRule) -> Result<(), String> {
        if words.is_empty() {
            return Ok(());
        }
        if words.len() != batch {
            return Err(format!("{} relabel words for a batch of {batch}", words.len()));
        }
        if let Some(w) = words.iter().find(|&&w| w != NO_RELABEL && w as usize >= self.rows) {
            return Err(format!("relabel offset {w} reaches past the ring's {} steps per env", self.rows));
        }
        if rule.goal_inv_scale <= 0.0 && words.iter().any(|&w| w != NO_RELABEL) {
            return Err("hindsight relabelling needs goal features over a scale: set goal_scale > 0".into());
        }
        Ok(())
    }

    /// The hindsight goal of the sample at `slot` with relabel offset `offset` (module doc): the
    /// next_pos of the last transition among `slot` and the next `offset` of its episode that
    /// moved, None if none did. The offset is at most steps - 1 - k ([`Ring::draw_relabel`]).
    pub fn hindsight_goal(&self, ring: &[Transition], slot: usize, offset: u32) -> Option<u32> {
        let (mut goal, mut at) = (None, slot);
        for j in 0..=(offset as usize).min(self.rows - 1) {
            if j > 0 {
                let (prev, next) = (&ring[at], &ring[self.ahead(slot, j)]);
                if prev.terminal != 0 || prev.truncated != 0 || next.step != prev.step.wrapping_add(1) {
                    break;
                }
                at = self.ahead(slot, j);
            }
            if ring[at].next_pos != ring[at].pos {
                goal = Some(ring[at].next_pos);
            }
        }
        goal
    }

    /// The target of the sample at `slot` with relabel word `relabel.0` under the rule
    /// `relabel.1` (None: not relabelled): its n-step target and its hindsight goal, if any.
    pub fn sample_target(&self, ring: &[Transition], slot: usize, relabel: Option<(u32, &GoalRule)>) -> (NStep, Option<u32>) {
        let goal = match relabel {
            Some((word, rule)) if word != NO_RELABEL => self.hindsight_goal(ring, slot, word).map(|g| (g, rule)),
            _ => None,
        };
        (self.n_step_target_for(ring, slot, goal), goal.map(|(g, _)| g))
    }

    /// Recompute the goal features of the windows s and s' [n, D] of the sample at `slot` whose
    /// n-step target ends at `last` for the goal `goal` (packed cell): every row that holds an
    /// observation, from that observation's cell; with the route, its route floats too (planned
    /// once per observation: the rows s' shares with s copy them from s). The zero padding stays
    /// zero.
    #[allow(clippy::too_many_arguments)]
    pub fn relabel_windows(
        &self,
        ring: &[Transition],
        slot: usize,
        last: usize,
        goal: u32,
        rule: &GoalRule,
        s: &mut [f32],
        s2: &mut [f32],
    ) {
        let (n, d, r) = (self.window, self.row_len(), self.route_at());
        let set_goal = |w: &mut [f32], row: usize, pos: u32| {
            w[row * d + GOAL_OBS..row * d + GOAL_OBS + 3].copy_from_slice(&rule.goal_features(pos, goal));
        };
        let set_route = |w: &mut [f32], row: usize, pos: u32, occupancy: &Occupancy| {
            if self.route {
                route_floats(self.route_word(occupancy, pos, goal), &mut w[row * d + r..(row + 1) * d]);
            }
        };
        let t = ring[slot].step as usize;
        for i in 0..n.min(t + 1) {
            let tr = &ring[self.back(slot, i)];
            set_goal(s, n - 1 - i, tr.pos);
            set_route(s, n - 1 - i, tr.pos, &tr.occupancy);
        }
        let ta = ring[last].step as usize;
        // s' row n - 1 - i (i >= 1) holds the o_t of `last` i - 1 steps back, which is the o_t of
        // `slot` i - 1 - (ta - t) steps back: s row n - 1 - (i - 1 - (ta - t)) once i > ta - t
        let walked = ta - t;
        set_goal(s2, n - 1, ring[last].next_pos);
        set_route(s2, n - 1, ring[last].next_pos, &ring[last].next_occupancy);
        for i in 1..n.min(ta + 2) {
            let tr = &ring[self.back(last, i - 1)];
            set_goal(s2, n - 1 - i, tr.pos);
            if self.route && i > walked {
                let from = (n - i + walked) * d + r;
                s2[(n - 1 - i) * d + r..(n - i) * d].copy_from_slice(&s[from..from + ROUTE_FLOATS]);
            } else {
                set_route(s2, n - 1 - i, tr.pos, &tr.occupancy);
            }
        }
    }

    /// The window `[n, D]` before transition `slot`: its o_t and the episode's earlier ones.
    pub fn state_window(&self, ring: &[Transition], slot: usize, s: &mut [f32]) {
        let (n, d) = (self.window, self.row_len());
        let t = ring[slot].step as usize;
        s.fill(0.0);
        for i in 0..n.min(t + 1) {
            let tr = &ring[self.back(slot, i)];
            self.put_row(&mut s[(n - 1 - i) * d..(n - i) * d], &tr.obs, tr.occupancy);
        }
    }

    /// The window `[n, D]` after transition `slot`: its true o_{t+1} and the episode's o_t
    /// before it.
    pub fn next_window(&self, ring: &[Transition], slot: usize, s2: &mut [f32]) {
        let (n, d) = (self.window, self.row_len());
        let t = ring[slot].step as usize;
        s2.fill(0.0);
        self.put_row(&mut s2[(n - 1) * d..], &ring[slot].next_obs, ring[slot].next_occupancy);
        for i in 1..n.min(t + 2) {
            let tr = &ring[self.back(slot, i - 1)];
            self.put_row(&mut s2[(n - 1 - i) * d..(n - i) * d], &tr.obs, tr.occupancy);
        }
    }

    /// Read one word of every cache line of the transitions the sample at `slot` may touch
    /// (its window back from the slot, and ahead of it the n-step walk and, with relabel word
    /// `relabel`, the hindsight walk), so that a batch's random ring reads are issued together
    /// before the windows are built from them (the ring is far larger than the caches: built
    /// one sample at a time, every row waits for memory). Returns the words' xor, for the caller
    /// to keep the reads from being optimised away.
    pub fn touch_sample(&self, ring: &[Transition], slot: usize, relabel: u32) -> u32 {
        // a 176-byte transition spans at most 4 lines of 64 bytes: words 0, 16, 32 and 43 hit each
        const LINE_WORDS: [usize; 4] = [0, 16, 32, TRANSITION_WORDS - 1];
        let words: &[u32] = bytemuck::cast_slice(ring);
        let tw = std::mem::size_of::<Transition>() / 4;
        let ahead = (self.n_step - 1).max(if relabel == NO_RELABEL { 0 } else { relabel as usize }).min(self.rows - 1);
        let rows = (0..self.window.min(self.rows)).map(|i| self.back(slot, i)).chain((1..=ahead).map(|j| self.ahead(slot, j)));
        rows.fold(0, |acc, t| LINE_WORDS.iter().fold(acc, |a, &w| a ^ words[t * tw + w]))
    }

    /// Windows s and s' `[n, D]` of the sample at ring slot `slot` (the step it holds and its
    /// env follow from the slot; steps of the same env are `envs` slots apart, wrapping): s
    /// before its transition, s' after the last transition of its n-step target.
    pub fn sample_windows(&self, ring: &[Transition], slot: usize, s: &mut [f32], s2: &mut [f32]) {
        self.state_window(ring, slot, s);
        self.next_window(ring, self.n_step_target(ring, slot).last, s2);
    }

    /// The learning batch of `slots` [B]: s, s' [B, n, D], actions, n-step returns times
    /// `reward_scale`, discount products and done flags [B] (module doc).
    pub fn gather(&self, ring: &[Transition], slots: &[u32], reward_scale: f32) -> Batch {
        self.gather_relabelled(ring, slots, None, reward_scale)
    }

    /// [`Ring::gather`] with hindsight relabelling: `relabel` = the relabel words [B] of the
    /// samples ([`Ring::draw_relabel`]) and the rule (None or no words: none relabelled).
    pub fn gather_relabelled(&self, ring: &[Transition], slots: &[u32], relabel: Option<(&[u32], &GoalRule)>, reward_scale: f32) -> Batch {
        let wl = self.window * self.row_len();
        let b = slots.len();
        let mut batch = Batch {
            s: vec![0.0; b * wl],
            a: Vec::with_capacity(b),
            r: Vec::with_capacity(b),
            gamma: Vec::with_capacity(b),
            done: Vec::with_capacity(b),
            s2: vec![0.0; b * wl],
            weight: Vec::new(),
        };
        for (i, &slot) in slots.iter().enumerate() {
            let slot = slot as usize;
            let word = relabel.filter(|(w, _)| !w.is_empty()).map(|(w, rule)| (w[i], rule));
            let (target, goal) = self.sample_target(ring, slot, word);
            let (s, s2) = (&mut batch.s[i * wl..(i + 1) * wl], &mut batch.s2[i * wl..(i + 1) * wl]);
            self.state_window(ring, slot, s);
            self.next_window(ring, target.last, s2);
            if let (Some(g), Some((_, rule))) = (goal, word) {
                self.relabel_windows(ring, slot, target.last, g, rule, s, s2);
            }
            batch.a.push(ring[slot].action);
            batch.r.push(target.ret * reward_scale);
            batch.gamma.push(target.gamma);
            batch.done.push(target.terminal as f32);
        }
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ring of 2 envs x 5 rows where o_t of step k, env e is filled with 10 k + e, next_obs
    /// with 10 k + e + 0.5; env 0's episode began at step 3, env 1's at step 0.
    fn ring_after(steps: u64) -> (Ring, Vec<Transition>) {
        let r = Ring { envs: 2, rows: 5, window: 3, n_step: 1, patch: 0, visits: 0, route: false };
        let mut ring = vec![Transition::default(); 10];
        for k in 0..steps {
            for e in 0..2 {
                let v = (10 * k + e as u64) as f32;
                let start = if e == 0 { 3 } else { 0 };
                ring[r.slot(k, e)] = Transition {
                    obs: [v; OBS_DIM],
                    next_obs: [v + 0.5; OBS_DIM],
                    step: k.saturating_sub(start) as u32,
                    ..Default::default()
                };
            }
        }
        (r, ring)
    }

    fn firsts(w: &[f32]) -> Vec<f32> {
        w.chunks(OBS_DIM).map(|c| c[0]).collect()
    }

    #[test]
    fn windows_follow_the_episode_and_the_ring() {
        let (r, ring) = ring_after(7);
        // steps 2..=6 are in the ring; drawable: k >= 7 + 3 - 1 - 5 = 4
        assert_eq!(r.valid_steps(7), Some((4, 6)));
        let (mut s, mut s2) = (vec![0.0; 3 * OBS_DIM], vec![0.0; 3 * OBS_DIM]);
        // env 1, step 6 (t = 6): s = o4 o5 o6, s' = o5 o6 o6'
        r.sample_windows(&ring, r.slot(6, 1), &mut s, &mut s2);
        assert_eq!(firsts(&s), vec![41.0, 51.0, 61.0]);
        assert_eq!(firsts(&s2), vec![51.0, 61.0, 61.5]);
        // env 0, step 4 (t = 1, the episode began at step 3): s = 0 o3 o4, s' = o3 o4 o4'
        r.sample_windows(&ring, r.slot(4, 0), &mut s, &mut s2);
        assert_eq!(firsts(&s), vec![0.0, 30.0, 40.0]);
        assert_eq!(firsts(&s2), vec![30.0, 40.0, 40.5]);
        // env 0, step 3 (t = 0): s = 0 0 o3, s' = 0 o3 o3'
        r.sample_windows(&ring, r.slot(3, 0), &mut s, &mut s2);
        assert_eq!(firsts(&s), vec![0.0, 0.0, 30.0]);
        assert_eq!(firsts(&s2), vec![0.0, 30.0, 30.5]);
        // acting at K = 7 for env 0 (t = 4): o5 o6 then the current observation
        let mut w = vec![0.0; 3 * OBS_DIM];
        r.act_window(&ring, 7, 0, 4, &[99.0; OBS_DIM], [0; 7], &mut w);
        assert_eq!(firsts(&w), vec![50.0, 60.0, 99.0]);
        r.act_window(&ring, 7, 0, 0, &[99.0; OBS_DIM], [0; 7], &mut w);
        assert_eq!(firsts(&w), vec![0.0, 0.0, 99.0]);
    }

    /// With a 3x3 patch every row is 11 + 9 floats: the observation, then the bits of its
    /// occupancy words (here the ring's o_t of step k, env e has word 0 = k + 16 e, o_{t+1}
    /// word 0 = 1 << 8 | k, and the current observation 0b101); zero rows stay zero.
    #[test]
    fn window_rows_append_the_patch_bits() {
        let (r, mut ring) = ring_after(7);
        for (i, t) in ring.iter_mut().enumerate() {
            let (k, e) = (t.obs[0] as u32 / 10, i as u32 % 2);
            t.occupancy = [k + 16 * e, 0, 0, 0, 0, 0, 0];
            t.next_occupancy = [1 << 8 | k, 0, 0, 0, 0, 0, 0];
        }
        let r = Ring { patch: 3, ..r };
        assert_eq!(r.row_len(), 20);
        let bits = |w: &[f32], row: usize| -> Vec<f32> { w[row * 20 + 11..(row + 1) * 20].to_vec() };
        let of = |v: u32| -> Vec<f32> { (0..9).map(|c| ((v >> c) & 1) as f32).collect() };
        let (mut s, mut s2) = (vec![0.0; 60], vec![0.0; 60]);
        // env 1, step 6: s = o4 o5 o6 (words 20, 21, 22), s' = o5 o6 o6' (21, 22, 256 + 6)
        r.sample_windows(&ring, r.slot(6, 1), &mut s, &mut s2);
        assert_eq!(s.chunks(20).map(|c| c[0]).collect::<Vec<_>>(), vec![41.0, 51.0, 61.0]);
        assert_eq!((bits(&s, 0), bits(&s, 1), bits(&s, 2)), (of(20), of(21), of(22)));
        assert_eq!((bits(&s2, 0), bits(&s2, 1), bits(&s2, 2)), (of(21), of(22), of(262)));
        assert_eq!(bits(&s2, 2), vec![0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        // env 0, step 3 (t = 0): two zero rows of 20 floats
        r.sample_windows(&ring, r.slot(3, 0), &mut s, &mut s2);
        assert!(s[..40].iter().all(|v| *v == 0.0) && s2[..20].iter().all(|v| *v == 0.0));
        assert_eq!((bits(&s, 2), bits(&s2, 1), bits(&s2, 2)), (of(3), of(3), of(259)));
        let mut w = vec![1.0; 60];
        r.act_window(&ring, 7, 0, 4, &[99.0; OBS_DIM], [0b101, 0, 0, 0, 0, 0, 0], &mut w);
        assert_eq!((bits(&w, 0), bits(&w, 1), bits(&w, 2)), (of(5), of(6), of(5)));
        assert_eq!(w[40..51], [99.0; 11]);
        let b = r.gather(&ring, &[r.slot(6, 1) as u32], 1.0);
        assert_eq!((b.s.len(), &b.s2[51..60]), (60, &of(262)[..]));
        // a word-1 bit: float 32 + c of a 7x7 patch; word 3 bit 24: float 120 of an 11x11 patch
        let mut f = vec![0.0; 49];
        patch_floats(&[1 << 31, 1 << 16, 0, 0], &mut f);
        assert_eq!((f[31], f[48], f.iter().sum::<f32>()), (1.0, 1.0, 2.0));
        let mut f = vec![0.0; 121];
        patch_floats(&[1, 1 << 31, 1 << 5, 1 << 24], &mut f);
        assert_eq!((f[0], f[63], f[69], f[120], f.iter().sum::<f32>()), (1.0, 1.0, 1.0, 1.0, 4.0));
        // visit marks of side 5 after the 3x3 patch: rows of 11 + 9 + 25 floats, the visit bits
        // from occupancy words 4..6 (here o_t word 4 = k, word 5 = 1 << 24 (float 56); the current
        // observation 0b110)
        for (i, t) in ring.iter_mut().enumerate() {
            let k = t.obs[0] as u32 / 10;
            t.occupancy[4..6].copy_from_slice(&[k, 1 << 24]);
            t.next_occupancy[4..6].copy_from_slice(&[1 << 3 | k, i as u32 % 2]);
        }
        let r = Ring { visits: 5, ..r };
        assert_eq!(r.row_len(), 45);
        let of5 = |w0: u32, w1: u32| -> Vec<f32> {
            (0..25).map(|c| if c < 32 { ((w0 >> c) & 1) as f32 } else { ((w1 >> (c - 32)) & 1) as f32 }).collect()
        };
        let visit = |w: &[f32], row: usize| -> Vec<f32> { w[row * 45 + 20..(row + 1) * 45].to_vec() };
        let (mut s, mut s2) = (vec![0.0; 135], vec![0.0; 135]);
        r.sample_windows(&ring, r.slot(6, 1), &mut s, &mut s2);
        assert_eq!((visit(&s, 0), visit(&s, 2), visit(&s2, 2)), (of5(4, 0), of5(6, 0), of5(14, 0)));
        assert_eq!(s[2 * 45 + 11..2 * 45 + 20], of(22)[..], "the patch floats stay before the visit floats");
        let mut w = vec![1.0; 135];
        r.act_window(&ring, 7, 0, 4, &[99.0; OBS_DIM], [0b101, 0, 0, 0, 0b110, 0, 0], &mut w);
        assert_eq!((visit(&w, 0), visit(&w, 2)), (of5(5, 0), of5(6, 0)));
        assert_eq!(w[90 + 11..90 + 20], of(5)[..]);
        // the route's 8 floats after the visit floats: nibble a of occupancy word 6, over 15
        for t in ring.iter_mut() {
            let k = t.obs[0] as u32 / 10;
            (t.occupancy[6], t.next_occupancy[6]) = (0xF000_0000 | k, 0x0E00_0000 | k << 4);
        }
        let r = Ring { route: true, ..r };
        assert_eq!(r.row_len(), 53);
        let nibbles = |w: u32| -> Vec<f32> { (0..8).map(|a| ((w >> (4 * a)) & 15) as f32 * (1.0 / 15.0)).collect() };
        let route = |w: &[f32], row: usize| -> Vec<f32> { w[row * 53 + 45..(row + 1) * 53].to_vec() };
        let (mut s, mut s2) = (vec![0.0; 159], vec![0.0; 159]);
        r.sample_windows(&ring, r.slot(6, 1), &mut s, &mut s2);
        assert_eq!((route(&s, 0), route(&s, 2)), (nibbles(0xF000_0004), nibbles(0xF000_0006)));
        assert_eq!(route(&s2, 2), nibbles(0x0E00_0060), "s' ends with the true o_t+1's route");
        assert_eq!(visit(&s, 2).len(), 25);
        let mut w = vec![1.0; 159];
        r.act_window(&ring, 7, 0, 4, &[99.0; OBS_DIM], [0b101, 0, 0, 0, 0b110, 0, 0x1234_5678], &mut w);
        assert_eq!((route(&w, 2), route(&w, 1)), (nibbles(0x1234_5678), nibbles(0xF000_0006)));
    }

    #[test]
    fn draws_stay_in_the_valid_steps() {
        let r = Ring { envs: 4, rows: 10, window: 8, n_step: 1, patch: 0, visits: 0, route: false };
        assert_eq!(r.valid_steps(0), None);
        assert_eq!(r.valid_steps(3), Some((0, 2)));
        assert_eq!(r.valid_steps(100), Some((97, 99)));
        assert_eq!(r.valid_count(100), 12);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        for slot in r.draw(&mut rng, 100, 1000) {
            let row = slot as usize / 4;
            assert!([7, 8, 9].contains(&row), "row {row}");
        }
        // n-step samples also need their n_step transitions written: hi = K - n_step
        let r = Ring { n_step: 3, ..r };
        assert_eq!((r.valid_steps(2), r.valid_steps(3)), (None, Some((0, 0))));
        assert_eq!(r.valid_steps(100), Some((97, 97)));
        assert_eq!(Ring { n_step: 4, ..r }.valid_steps(100), None);
        for slot in r.draw(&mut rng, 100, 100) {
            assert_eq!(slot as usize / 4, 7);
        }
    }
    use rand::SeedableRng;
}
