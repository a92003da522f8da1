//! Episode statistics: per-environment accumulators written by the step, and their reduction
//! in a fixed order (chunks of [`STATS_CHUNK`] environments in index order, then the chunks in
//! order), which the WGSL kernels `stats_partial` and `stats_total` repeat exactly. Counters are
//! u32 and wrap: clear them every log interval.

use super::params::STATS_CHUNK;
use serde::Serialize;

/// Accumulators of one environment since the last clear (WGSL `EnvStats`, 8 words).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EnvStats {
    /// Episodes finished (terminal or truncated).
    pub episodes: u32,
    /// Episodes that reached the goal.
    pub successes: u32,
    /// Collision events (with `collision = end` each ends an episode).
    pub collisions: u32,
    /// Episodes truncated at the step limit.
    pub truncations: u32,
    /// Sum of the lengths (steps) of the finished episodes.
    pub length_sum: u32,
    /// Sum of the undiscounted returns of the finished episodes.
    pub return_sum: f32,
    /// Sum over successful episodes of path cost / optimal path cost.
    pub ratio_sum: f32,
    pub _pad: u32,
}

impl EnvStats {
    /// `self += other`, the order-sensitive step of the reduction (same as WGSL `add_stats`).
    pub fn add(&mut self, o: &EnvStats) {
        self.episodes = self.episodes.wrapping_add(o.episodes);
        self.successes = self.successes.wrapping_add(o.successes);
        self.collisions = self.collisions.wrapping_add(o.collisions);
        self.truncations = self.truncations.wrapping_add(o.truncations);
        self.length_sum = self.length_sum.wrapping_add(o.length_sum);
        self.return_sum += o.return_sum;
        self.ratio_sum += o.ratio_sum;
    }
}

/// Partial sums over consecutive chunks of [`STATS_CHUNK`] environments: `[ceil(N / 256)]`.
pub fn partial_sums(per_env: &[EnvStats]) -> Vec<EnvStats> {
    per_env
        .chunks(STATS_CHUNK)
        .map(|c| {
            let mut acc = EnvStats::default();
            c.iter().for_each(|s| acc.add(s));
            acc
        })
        .collect()
}

/// The fixed-order total of per-environment statistics.
pub fn reduce(per_env: &[EnvStats]) -> EnvStats {
    let mut total = EnvStats::default();
    partial_sums(per_env).iter().for_each(|p| total.add(p));
    total
}

/// What a log line reports, derived from a reduced [`EnvStats`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpisodeSummary {
    pub episodes: u32,
    pub successes: u32,
    pub collisions: u32,
    pub truncations: u32,
    /// successes / episodes (0 without episodes).
    pub success_rate: f64,
    pub mean_length: f64,
    pub mean_return: f64,
    /// Mean path cost / optimal over successful episodes (NaN without successes).
    pub mean_optimality_ratio: f64,
    /// The reduced accumulators, for bit-level comparisons.
    #[serde(skip)]
    pub total: EnvStats,
}

impl EpisodeSummary {
    pub fn from_total(t: EnvStats) -> Self {
        let per = |x: f64, n: u32| if n == 0 { 0.0 } else { x / n as f64 };
        EpisodeSummary {
            episodes: t.episodes,
            successes: t.successes,
            collisions: t.collisions,
            truncations: t.truncations,
            success_rate: per(t.successes as f64, t.episodes),
            mean_length: per(t.length_sum as f64, t.episodes),
            mean_return: per(t.return_sum as f64, t.episodes),
            mean_optimality_ratio: if t.successes == 0 { f64::NAN } else { t.ratio_sum as f64 / t.successes as f64 },
            total: t,
        }
    }
}
