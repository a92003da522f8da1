//! Environment parameters (DESIGN section 3) and the constants shared by the CPU reference and
//! the WGSL kernels (`shaders/env.wgsl`).

use crate::map::{Preset, RewardParams};

/// Floats per observation: 8 ray lengths in action order, then the 3 goal features (see
/// [`EnvConfig::goal_scale`]): (gx - x) / W, (gy - y) / H and the Euclidean distance to the goal
/// over the map diagonal, or the same offsets and distance over a fixed scale, clipped.
pub const OBS_DIM: usize = 11;

/// Ray range R: a ray counts at most this many cells; the observation holds count / R.
pub const RAY_RANGE: u32 = 8;

/// Largest side k of the local occupancy patch ([`EnvConfig::patch`]): k^2 <= 121 bits fit the
/// [`PATCH_WORDS`] patch words of an observation's occupancy words.
pub const MAX_PATCH: u32 = 11;

/// Largest side k of the window of visit marks ([`EnvConfig::visits`]): k^2 <= 49 bits fit the
/// [`VISIT_WORDS`] visit words of an observation's occupancy words.
pub const MAX_VISITS: u32 = 7;

/// Words of the occupancy patch's bits in an observation's occupancy words (bit c in word c / 32).
pub const PATCH_WORDS: usize = 4;

/// Words of the visit marks' bits in an observation's occupancy words, after the patch words.
pub const VISIT_WORDS: usize = 2;

/// Index of the route word in an observation's occupancy words, after the patch and visit words
/// ([`super::route`]; 0 when the route is off).
pub const ROUTE_WORD: usize = PATCH_WORDS + VISIT_WORDS;

/// Floats of the route in a network input row (one per action).
pub const ROUTE_FLOATS: usize = 8;

/// Occupancy words of one observation: [`PATCH_WORDS`] patch words, then [`VISIT_WORDS`] visit
/// words, then the route word (the env's `occupancy` [N] and a [`super::Transition`]'s
/// `occupancy` / `next_occupancy`).
pub const OCC_WORDS: usize = ROUTE_WORD + 1;

/// The bits of an occupancy patch (k x k, k <= [`MAX_PATCH`]).
pub type PatchWords = [u32; PATCH_WORDS];

/// The bits of a window of visit marks (k x k, k <= [`MAX_VISITS`]).
pub type VisitWords = [u32; VISIT_WORDS];

/// The occupancy words of one observation ([`OCC_WORDS`]).
pub type Occupancy = [u32; OCC_WORDS];

/// Ok when `k` is a side of the window `field` names (`what`: what the k x k window holds) that
/// the env supports: 0 (off) or odd 3 ..= `max`.
fn check_window_side(field: &str, what: &str, k: u32, max: u32) -> Result<(), String> {
    if k == 0 || (k % 2 == 1 && (3..=max).contains(&k)) {
        Ok(())
    } else {
        Err(format!("{field} = {k} must be 0 (off) or an odd side 3 ..= {max} of the k x k {what} around the robot"))
    }
}

/// Ok when `k` is a patch side the env supports: 0 (off) or odd 3 ..= [`MAX_PATCH`].
pub fn check_patch(k: u32) -> Result<(), String> {
    check_window_side("patch", "occupancy patch", k, MAX_PATCH)
}

/// Ok when `k` is a side of the window of visit marks the env supports: 0 (off) or odd 3 ..=
/// [`MAX_VISITS`].
pub fn check_visits(k: u32) -> Result<(), String> {
    check_window_side("visits", "window of visit marks", k, MAX_VISITS)
}

/// Network input floats per window row with a patch of side `patch`, visit marks of side
/// `visits` and the route on or off: the [`OBS_DIM`] observation floats, then the patch^2 patch
/// floats, then the visits^2 visit floats, then the [`ROUTE_FLOATS`] route floats (each 0 when
/// off).
pub fn input_dim(patch: u32, visits: u32, route: bool) -> usize {
    OBS_DIM + (patch * patch) as usize + (visits * visits) as usize + if route { ROUTE_FLOATS } else { 0 }
}

/// Ok when the route (`route`) can be computed with a patch of side `patch`: it plans over the
/// patch, so it needs one.
pub fn check_route(route: bool, patch: u32) -> Result<(), String> {
    if route && patch == 0 {
        Err("route = true plans over the occupancy patch: it needs patch > 0 (an odd side 3 ..= 11)".into())
    } else {
        Ok(())
    }
}

/// Largest number of environments stepped in one dispatch.
pub const MAX_ENVS: usize = 65536;

/// Environments per partial sum of the statistics reduction (CPU and GPU use the same order).
pub const STATS_CHUNK: usize = 256;

/// What a collision (obstacle cell, border, cut corner) does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Collision {
    /// The episode ends (terminal transition). The paper's rule and the default.
    #[default]
    End,
    /// The robot stays where it is and the episode goes on.
    Stay,
}

/// Everything that defines a set of environments. The same value drives the CPU reference
/// ([`super::EnvCpu`]) and the GPU kernels ([`crate::gpu::env::EnvGpu`]).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    /// Number of environments N (1 ..= [`MAX_ENVS`]).
    pub n: usize,
    /// Replay ring slots: a positive multiple of `n`. Step k of environment e is stored at slot
    /// (k * N + e) mod capacity, so the ring holds the last capacity / N steps of every env.
    pub capacity: usize,
    /// Seed of the counter-based hash (start/goal draws, epsilon, random actions).
    pub seed: u32,
    pub collision: Collision,
    /// Steps after which an episode is truncated (not terminal). `None`: 4 * (W + H) of the
    /// environment's map.
    pub step_limit: Option<u32>,
    /// Name of the reward preset, recorded with results.
    pub preset: Preset,
    /// The reward constants (`preset.params()` unless changed on purpose).
    pub reward: RewardParams,
    /// Map index of each environment (length `n`). `None`: environment e uses map e mod M.
    /// Must be `None` with `draw_maps`.
    pub map_of: Option<Vec<u32>>,
    /// Random actions only among free moves (see [`ActParams::safe`]).
    pub safe_exploration: bool,
    /// Scale S (in cells) of the goal features obs[8..11]. 0: the map's own size,
    /// (gx - x) / W, (gy - y) / H, dist / sqrt(W^2 + H^2). S > 0: independent of the map's size,
    /// clamp(dx * (1/S), -1, 1), clamp(dy * (1/S), -1, 1), min(dist * (1/S), 1), with 1/S
    /// rounded once on the host (so = dx / S exactly when S is a power of two).
    pub goal_scale: f32,
    /// Every episode (the initial ones and each after an auto-reset) draws its map: an episode
    /// of env e beginning at iteration k plays map hash4(seed, k, e, MAP) mod M, then its pair
    /// from that map's table as usual. false: env e keeps its map (`map_of`, or e mod M).
    /// Cannot be combined with `map_of`.
    pub draw_maps: bool,
    /// Side k of the local occupancy patch (0 = off, else odd 3 ..= [`MAX_PATCH`]): the
    /// occupancy words of every observation hold the k x k cells around the robot
    /// ([`super::bank::patch_bits`]); the bank must be built with the same k.
    pub patch: u32,
    /// Side k of the window of visit marks (0 = off, else odd 3 ..= [`MAX_VISITS`]): the visit
    /// words of every observation hold, for the k x k cells around the robot, whether the robot
    /// has been on that cell in this episode ([`super::cpu::visit_marks`]).
    pub visits: u32,
    /// The window route ([`super::route`]): every observation also holds, per action, what a
    /// free-space planner over its occupancy patch says of that move (needs `patch` > 0).
    pub route: bool,
}

impl EnvConfig {
    /// `n` environments with a ring of 8 steps each, seed 0, the preset's rewards, collision
    /// ends the episode, the default step limit, maps assigned round-robin, goal features over
    /// the map's size.
    pub fn new(n: usize, preset: Preset) -> Self {
        EnvConfig {
            n,
            capacity: n * 8,
            seed: 0,
            collision: Collision::End,
            step_limit: None,
            preset,
            reward: preset.params(),
            map_of: None,
            safe_exploration: false,
            goal_scale: 0.0,
            draw_maps: false,
            patch: 0,
            visits: 0,
            route: false,
        }
    }
}

/// The constants of one step, as the WGSL uniform `StepParams` holds them (4-byte scalars only,
/// 80 bytes). Step costs are premultiplied by the move length on the host so that a reward is
/// one addition on both backends (bit-identical).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct StepParams {
    /// Number of environments N.
    pub n: u32,
    /// Ring rows: capacity / N.
    pub ring_rows: u32,
    pub seed: u32,
    /// 1: a collision ends the episode; 0: the robot stays.
    pub collision_end: u32,
    pub r_goal: f32,
    pub r_obstacle: f32,
    /// step_cost * 1.
    pub pen_cardinal: f32,
    /// step_cost * sqrt(2).
    pub pen_diagonal: f32,
    pub gamma_goal: f32,
    pub gamma_obstacle: f32,
    pub gamma_critical: f32,
    pub gamma_otherwise: f32,
    /// Row stride of the padded map bank (the largest width).
    pub stride: u32,
    /// Number of maps in the bank.
    pub num_maps: u32,
    /// 1 / [`EnvConfig::goal_scale`] (rounded once here), or 0 for the goal features over the
    /// map's size.
    pub goal_inv_scale: f32,
    /// 1: every episode draws its map ([`EnvConfig::draw_maps`]); 0: an env keeps its map.
    pub draw_maps: u32,
    /// Side k of the occupancy patch ([`EnvConfig::patch`]; 0 = off: the occupancy words are 0).
    /// WGSL `patch_side` (`patch` is a reserved word there).
    pub patch: u32,
    /// Side k of the window of visit marks ([`EnvConfig::visits`]; 0 = off: the visit words are 0).
    pub visits: u32,
    /// Words per env of the visited-cells bitset ([`super::cpu::visit_words`]; 0 when visits are
    /// off). Set by [`StepParams::of_bank`].
    pub visit_words: u32,
    /// 1: the occupancy words' route word is computed ([`EnvConfig::route`]); 0: it is 0.
    pub route: u32,
}

impl StepParams {
    pub fn new(cfg: &EnvConfig, stride: u32, num_maps: u32) -> Self {
        let r = &cfg.reward;
        StepParams {
            n: cfg.n as u32,
            ring_rows: (cfg.capacity / cfg.n.max(1)) as u32,
            seed: cfg.seed,
            collision_end: (cfg.collision == Collision::End) as u32,
            r_goal: r.r_goal,
            r_obstacle: r.r_obstacle,
            pen_cardinal: r.step_cost,
            pen_diagonal: r.step_cost * std::f32::consts::SQRT_2,
            gamma_goal: r.gamma_goal,
            gamma_obstacle: r.gamma_obstacle,
            gamma_critical: r.gamma_critical,
            gamma_otherwise: r.gamma_otherwise,
            stride,
            num_maps,
            goal_inv_scale: if cfg.goal_scale > 0.0 { 1.0 / cfg.goal_scale } else { 0.0 },
            draw_maps: cfg.draw_maps as u32,
            patch: cfg.patch,
            visits: cfg.visits,
            visit_words: 0,
            route: cfg.route as u32,
        }
    }

    /// [`StepParams::new`] for `cfg` on `bank`, with the words of the visited-cells bitset.
    pub fn of_bank(cfg: &EnvConfig, bank: &super::MapBank) -> Self {
        let visit_words = if cfg.visits > 0 { super::cpu::visit_words(bank) as u32 } else { 0 };
        StepParams { visit_words, ..Self::new(cfg, bank.stride, bank.num_maps() as u32) }
    }
}

/// The uniform of the epsilon-greedy kernel (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ActParams {
    pub n: u32,
    pub seed: u32,
    /// Probability of a random action.
    pub epsilon: f32,
    /// 1: a random action is drawn among the moves the observation's rays show free (safe
    /// exploration; greedy actions can still collide); 0: among all 8 actions.
    pub safe: u32,
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn uniform_structs_have_the_wgsl_sizes() {
        assert_eq!(std::mem::size_of::<StepParams>(), 80);
        assert_eq!(std::mem::size_of::<ActParams>(), 16);
    }
}
