//! Environments: many robots on a bank of grid maps, stepped together (DESIGN section 3).
//!
//! This module is the CPU backend's env and the reference the WGSL kernels
//! (`shaders/env.wgsl`, host side [`crate::gpu::env::EnvGpu`]) are checked against. Both use the
//! same functions with the same shapes:
//!
//! - [`act_one`] / kernel `act`: epsilon-greedy action from the Q buffer `[N, 8]`.
//! - [`step_one`] / kernel `step`: move rules, reward, discount, terminal / truncated flags, the
//!   next observation, the replay ring write, statistics, auto-reset in the same step.
//! - [`stats::reduce`] / kernels `stats_partial` + `stats_total`: fixed-order reduction.
//!
//! Semantics, decided here:
//! - Actions in the paper's order [N, S, W, E, NW, NE, SW, SE]; an action index above 7 is taken
//!   modulo 8. No corner cutting; leaving the map is a collision.
//! - Reward for entering a free cell: its static reward (critical Gaussian or 0), or r_goal for
//!   the goal, plus the step cost times the move length. A collision gives r_obstacle (no step
//!   cost: the robot did not move) and gamma_obstacle; with `collision = end` it is terminal,
//!   with `stay` the robot keeps its cell. Reaching the goal is terminal with gamma_goal.
//! - The step counter t counts the steps of the current episode; after the step that makes it
//!   reach the map's step limit the episode is truncated: not terminal (the transition
//!   bootstraps). A transition is never both terminal and truncated.
//! - Observation (11 floats, [`OBS_DIM`]): the 8 ray lengths of [`bank::ray`] divided by R = 8,
//!   then (gx - x) / W, (gy - y) / H and sqrt(dx^2 + dy^2) / sqrt(W^2 + H^2) with the map's own
//!   W and H, or with [`EnvConfig::goal_scale`] S > 0 features that do not depend on the map's
//!   size: clamp(dx / S, -1, 1), clamp(dy / S, -1, 1), min(dist / S, 1) (1/S rounded once on the
//!   host, then multiplied). The rays are a static property of a cell and are precomputed into
//!   the map bank.
//! - Occupancy patch ([`EnvConfig::patch`] = k, odd 3 ..= 11; 0 = off): every observation also
//!   has [`PATCH_WORDS`] = 4 patch words, with r = (k - 1) / 2 bit (j k + i) = 1 when the cell
//!   (x - r + i, y - r + j) is blocked (an obstacle or outside the map), i, j in 0..k; bit c is
//!   bit c % 32 of word c / 32, up to bit 120 ([`bank::patch_bits`], precomputed per free cell
//!   into the bank). The robot's own cell is free. The env keeps them beside the 11 floats (`obs`
//!   [N, 11] and `occupancy` [N], the ring's `occupancy` / `next_occupancy`); the network
//!   windows expand them to k^2 floats 0.0 / 1.0 after the 11 (`agent::replay`). Off: both
//!   words are 0 and the network sees 11 floats.
//! - Visit marks ([`EnvConfig::visits`] = v, odd 3 ..= 7; 0 = off; issue 11, against loops):
//!   every env keeps a bitset of the cells of its map it has been on in the current episode
//!   (`visited` [N, words], bit y * stride + x, [`visit_words`]): cleared at every episode start
//!   (the initial ones, an auto-reset, a bank replacement) and the start cell marked; after every
//!   step the robot's cell is marked (a collision marks nothing new). Every observation carries
//!   two visit words after its patch words (occupancy words 4..6 of `occupancy` [N] and of the
//!   ring's `occupancy` / `next_occupancy`): with r = (v - 1) / 2, bit (j v + i) = 1 when cell
//!   (x - r + i, y - r + j) is inside the map and visited ([`visit_marks`]; the own cell always
//!   is). The true o_{t+1} of a transition includes the cell it moved to. The network windows
//!   expand them to v^2 floats after the patch's. Off: the visit words are 0, no bitset is kept.
//! - The window route ([`EnvConfig::route`], needs the patch; issue 11): occupancy word 6 of
//!   every observation ([`ROUTE_WORD`], of `occupancy` [N] and of the ring's `occupancy` /
//!   `next_occupancy`) holds, per action, the extra cost of the way to the goal through that move
//!   as a free-space planner over the occupancy patch sees it ([`route`]'s module docs: the patch
//!   as sensed, every cell outside it free); 0 when off. The network windows expand it to 8
//!   floats after the visit marks' (nibble / 15). A relabelled goal gets its own route, from the
//!   stored patch words ([`crate::agent::replay`]).
//! - Moving obstacles (issue 14; a map's movers are part of the bank, [`bank`]'s module docs):
//!   the step t of the episode (`EnvState::step`) is their clock. The rays of o_t stop at the
//!   first cell a mover occupies at t, as at a wall, and the occupancy patch marks the movers'
//!   cells at t as blocked (the robot's own cell stays free). A move is a collision under the
//!   rule of [`crate::plan::spacetime::apply`] (the static rules, a mover's cell at t+1, a swap
//!   with a mover); entering a free cell at t+1 gives the reward field at t+1: static part +
//!   movers' part ([`crate::map::movers::MoverCritical`], the numbers the space-time value
//!   iteration uses), so that iteration's V* is the env's own optimum. Maps without movers give
//!   today's numbers bit for bit.
//! - Randomness: `hash4(seed, iteration, env, purpose)` with the env's own iteration counter k
//!   (all envs advance together). Epsilon-greedy at iteration k: u = unit(hash(.., EPSILON)),
//!   random action hash(.., RANDOM_ACTION) mod 8 when u < epsilon (with `safe_exploration`:
//!   among the moves that are no collision under the step's rule, [`free_moves`]: without
//!   movers the moves whose ray is not 0; see [`act_one`]), else the first argmax of Q. An
//!   episode that begins at iteration k draws pair hash(seed, k, e, START_GOAL) mod P of its
//!   map's table (the initial episodes: k = 0; after an auto-reset at step k: k + 1). Its map
//!   is the env's own (`map_of`, or e mod M), or with [`EnvConfig::draw_maps`]
//!   hash(seed, k, e, MAP) mod M.
//! - Replacing the map bank (same buffer sizes, the movers' table included, [`BankSize`]): the
//!   new bank's movers replace the old ones, and every env begins a new episode
//!   at its current iteration k on the new bank, drawn as an episode beginning at k; the
//!   unfinished one is dropped (not counted in the statistics), the ring is kept.
//! - Replay ring: step k of env e is stored at slot (k mod (capacity / N)) * N + e, which equals
//!   (k * N + e) mod capacity because capacity is a multiple of N. See [`Transition`] for the
//!   record. The window of the last n observations of env e (for acting) is the `obs` of its
//!   last min(t, n - 1) ring slots followed by its current observation, t = its state's `step`.

pub mod bank;
pub mod bench;
pub mod cpu;
pub mod params;
pub mod route;
pub mod stats;

pub use bank::{patch_bits, path_cost, BankShape, BankSize, Cell, MapBank, MapInfo, MoverRec, PairRec};
pub use cpu::{
    act_one, episode_map, free_moves, initial_state, initial_visits, mark_visited, observe, occupancy_of, occupancy_words, pack_pos,
    reset_env, restart_env, route_of, scaled_goal_features, start_visits, step_one, unpack_pos, visit_marks, visit_words, EnvCpu, EnvState,
    Transition, TRANSITION_WORDS,
};
pub use params::{
    check_patch, check_route, check_visits, input_dim, ActParams, Collision, EnvConfig, Occupancy, PatchWords, StepParams, VisitWords,
    MAX_ENVS, MAX_PATCH, MAX_VISITS, OBS_DIM, OCC_WORDS, PATCH_WORDS, RAY_RANGE, ROUTE_FLOATS, ROUTE_WORD, VISIT_WORDS,
};
pub use stats::{EnvStats, EpisodeSummary};

use crate::gpu::GpuError;
use crate::map::MapError;

/// Errors of building or running environments; each says what was asked and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("the number of environments must be between 1 and {max}, got {n}")]
    BadCount { n: usize, max: usize },
    #[error("replay capacity {capacity} must be a positive multiple of the number of environments {n} (step k of env e is stored at slot (k * N + e) mod capacity)")]
    BadCapacity { capacity: usize, n: usize },
    #[error("map bank: {0}")]
    Bank(String),
    #[error("map {map}: {msg}")]
    Pairs { map: usize, msg: String },
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}
