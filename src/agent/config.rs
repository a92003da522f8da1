//! The training configuration: every field has a one-line doc and a default, is settable in a
//! TOML file (`--config`) and as a `gridnav train` flag (flags win over the file, the file over
//! the defaults), and is checked before any work starts.

use crate::env::Collision;
use crate::map::Preset;
use crate::nn::{LossKind, Model, OptimKind};
use serde::{Deserialize, Serialize};

/// How a GRU-DDQN (or DDQN) agent is trained. Defaults: the paper's network with the
/// `clearance` preset; n_step, lr_end and iterations tuned for the paper's 3 x 8 GRU on the
/// shipped 20x20 map (about a minute on two CPU cores; README, "The bare `gridnav train`").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Reward preset: clearance, shortest, paper-2d or paper-3d.
    #[arg(long, default_value = "clearance")]
    pub preset: Preset,
    /// Q-network: gru (GRU-DDQN, the paper) or mlp (the DDQN baseline).
    #[arg(long, default_value = "gru", value_enum)]
    pub model: Model,
    /// Observation window length n (steps fed to the GRU).
    #[arg(long, default_value_t = 8)]
    pub window: usize,
    /// GRU layers L.
    #[arg(long, default_value_t = 3)]
    pub layers: usize,
    /// GRU hidden size H.
    #[arg(long, default_value_t = 8)]
    pub hidden: usize,
    /// Width of the fully connected layers after the GRU (gru: H -> fc -> 8) or of both hidden
    /// layers (mlp: obs -> fc -> fc -> 8); the paper's is 64.
    #[arg(long, default_value_t = 64)]
    pub fc: usize,
    /// Dropout rate between GRU layers and after the ReLU (train forward only).
    #[arg(long, default_value_t = 0.0)]
    pub dropout: f32,
    /// Parallel environments N.
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Seed of everything random (initialisation, replay draws, exploration, starts).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Iterations of the loop (each steps all N environments once; the default trains the
    /// paper's net on the shipped 20x20 map in about a minute on two CPU cores).
    #[arg(long, default_value_t = 80000)]
    pub iterations: u64,
    /// Replay ring capacity in transitions, shared by the N environments: each keeps its last
    /// replay_size / N steps (ignored when replay_steps > 0).
    #[arg(long, default_value_t = 64000)]
    pub replay_size: usize,
    /// Steps of each environment kept in the replay ring (0 = replay_size / N; capacity =
    /// replay_steps * N).
    #[arg(long, default_value_t = 0)]
    pub replay_steps: usize,
    /// Minibatch size B of one update.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Learn every this many iterations.
    #[arg(long, default_value_t = 1)]
    pub train_every: u64,
    /// Updates per learning iteration.
    #[arg(long, default_value_t = 1)]
    pub updates: u32,
    /// Iterations before the first update (at least the window length).
    #[arg(long, default_value_t = 100)]
    pub learning_starts: u64,
    /// Optimiser: adam or sgd.
    #[arg(long, default_value = "adam", value_enum)]
    pub optimizer: OptimKind,
    /// Learning rate (Adam's 1e-3 default learns the paper's small GRU too slowly here).
    #[arg(long, default_value_t = 3e-3)]
    pub lr: f32,
    /// Final learning rate as a fraction of lr: the rate decays linearly from lr to
    /// lr * lr_end over the iterations (1 = constant).
    #[arg(long, default_value_t = 0.02)]
    pub lr_end: f32,
    /// Global gradient-norm clip (0 = off).
    #[arg(long, default_value_t = 10.0)]
    pub clip: f32,
    /// Regression loss: mse (the paper) or huber.
    #[arg(long, default_value = "huber", value_enum)]
    pub loss: LossKind,
    /// Advantage learning: the target of (s, a) less action_gap x (max_b Q(s, b) - Q(s, a)) of
    /// the main net, which widens the gaps between the greedy and the other actions so that
    /// small Q errors do not flip the greedy choice (0 = plain double DQN; 0..1).
    #[arg(long, default_value_t = 0.0)]
    pub action_gap: f32,
    /// A diagnostic: regress Q(s, a) on the exact value-iteration Q*(cell, a) of the task's goal
    /// instead of the TD target, to see what the net can fit from the same experience (one map
    /// with one goal, no movers; cpu device).
    #[arg(long, default_value_t = false, action = clap::ArgAction::Set)]
    pub exact_targets: bool,
    /// Rewards are multiplied by this in the TD target, so Q-values stay near 1 (the greedy
    /// policy does not depend on it; logged Q-values are divided back).
    #[arg(long, default_value_t = 0.01)]
    pub reward_scale: f32,
    /// n-step double-DQN targets: the discounted return of up to this many transitions, cut at
    /// an episode end (truncation bootstraps), then the target net (1 = one-step, 1..=16).
    #[arg(long, default_value_t = 3)]
    pub n_step: usize,
    /// Hindsight relabelling: the fraction of sampled transitions whose goal is replaced by a
    /// position the episode reached later, rewards recomputed (0 = off; needs goal_scale > 0).
    #[arg(long, default_value_t = 0.0)]
    pub her_fraction: f32,
    /// Most transitions walked forward (from the sample itself) for a relabelled goal.
    #[arg(long, default_value_t = 32)]
    pub her_horizon: u32,
    /// Prioritised replay (Schaul et al. 2016, proportional): a transition is drawn with
    /// probability proportional to (|TD error| + priority_eps)^priority_alpha (0 = uniform, off; 0..1).
    #[arg(long, default_value_t = 0.0)]
    pub priority_alpha: f32,
    /// Importance-sampling exponent of prioritised replay at the first iteration, rising
    /// linearly to 1 at the last (0..1).
    #[arg(long, default_value_t = 0.4)]
    pub priority_beta: f32,
    /// Added to |TD error| (in scaled reward units) so that no drawn transition's priority is 0.
    #[arg(long, default_value_t = 0.01)]
    pub priority_eps: f32,
    /// Hard target sync every this many updates (ignored when tau > 0).
    #[arg(long, default_value_t = 50)]
    pub target_sync: u64,
    /// Polyak rate: target <- tau main + (1 - tau) target after every update (0 = hard sync).
    #[arg(long, default_value_t = 0.0)]
    pub tau: f32,
    /// Exploration epsilon at the first iteration.
    #[arg(long, default_value_t = 1.0)]
    pub epsilon_start: f32,
    /// Exploration epsilon after the decay.
    #[arg(long, default_value_t = 0.1)]
    pub epsilon_end: f32,
    /// Fraction of the iterations over which epsilon decays linearly.
    #[arg(long, default_value_t = 0.8)]
    pub epsilon_decay: f32,
    /// What a collision does: end (the episode, the paper) or stay (the robot stays).
    #[arg(long, default_value = "end", value_enum)]
    pub collision: Collision,
    /// Episode step limit (0 = 4 * (W + H) of the map); reaching it truncates, not terminates.
    #[arg(long, default_value_t = 0)]
    pub step_limit: u32,
    /// Scale in cells of the goal features (offset and distance over it, clipped to 1: the same
    /// on every map size); 0 = over the map's width, height and diagonal.
    #[arg(long, default_value_t = 0.0)]
    pub goal_scale: f32,
    /// Side k of a local occupancy patch around the robot added to the observation (k x k
    /// blocked/free cells as k^2 more inputs; 0 = off, else odd 3 ..= 11).
    #[arg(long, default_value_t = 0)]
    pub patch: u32,
    /// Side k of a window of visit marks around the robot added to the observation (k x k cells,
    /// 1 where the robot has been in this episode, as k^2 more inputs after the patch; 0 = off,
    /// else odd 3 ..= 7).
    #[arg(long, default_value_t = 0)]
    pub visits: u32,
    /// Add the window route to the observation: per action, how much longer the way to the goal
    /// is through that move, planned over the occupancy patch with every cell outside it free (8
    /// more inputs after the visit marks; needs patch > 0; issue 11).
    #[arg(long, default_value_t = false, action = clap::ArgAction::Set)]
    pub route: bool,
    /// Log (metrics row, greedy evaluation, checkpoint) every this many iterations.
    #[arg(long, default_value_t = 250)]
    pub log_every: u64,
    /// Random exploration actions only among the moves the laser scan shows free (greedy
    /// actions can still collide, and do early on, so collisions are learned).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub safe_exploration: bool,
    /// Training episodes start from every free cell that reaches the goal (exploring starts),
    /// not only from the scenario's start; the greedy evaluation still starts there.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub exploring_starts: bool,
    /// Stop once the greedy path has been reward-optimal (return regret <= 0.01) at this many
    /// consecutive logs (0 = always run all iterations; not with generated maps).
    #[arg(long, default_value_t = 3)]
    pub stop_after_optimal: u32,
    /// The run's result (summary.json, checkpoint.safetensors, path.png) is the net whose greedy
    /// rollout had the highest discounted return at a log (with validation queries: the highest
    /// validation success rate, then the lowest length ratio), later logs winning ties; false:
    /// the net at the last log. resume.safetensors always holds the latest state.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub keep_best: bool,
    /// Start/goal pairs per map for generated maps and for `--maps` maps without a `.scen` (each
    /// with its exact optimum, optimal length within pair_distance_min..pair_distance_max).
    #[arg(long, default_value_t = 64)]
    pub pairs_per_map: usize,
    /// Shortest optimal length (cells, octile) of a drawn start/goal pair.
    #[arg(long, default_value_t = 1.0)]
    pub pair_distance_min: f32,
    /// Longest optimal length of a drawn start/goal pair (0 = no limit).
    #[arg(long, default_value_t = 0.0)]
    pub pair_distance_max: f32,
    /// Every training episode draws its map from the bank (else env e keeps map e mod M); always
    /// on with generated maps.
    #[arg(long, default_value_t = false, action = clap::ArgAction::Set)]
    pub draw_maps: bool,
    /// Validation queries scored by greedy rollouts at every log (metrics.csv's validation
    /// columns): with generated maps one per held-out map of the `eval` seed stream; with
    /// several maps without movers the eval query and new pairs on those maps in turn.
    #[arg(long, default_value_t = 64)]
    pub validation_queries: usize,
    /// Procedural training maps (the `[generate]` table; off while count = 0).
    #[command(flatten)]
    pub generate: GenerateConfig,
}

/// Procedural training maps, the `[generate]` table of a config file: with count > 0 the run
/// trains on `count` maps of the project's generator, replaced by a new generation every
/// `refresh` iterations. Map i of generation g has the seed
/// `map::generate::stream_seed(seed, Train, g, i)`; validation maps come from the `Eval` stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct GenerateConfig {
    /// Generated training maps per generation (0 = train on --map / --maps / the default map).
    #[arg(long = "generate-count", id = "generate.count", value_name = "N", default_value_t = 0)]
    pub count: usize,
    /// Smallest side of a generated (square) map; map 0 of every generation has size_max, so
    /// every generation pads to the same bank.
    #[arg(long = "generate-size-min", id = "generate.size_min", value_name = "N", default_value_t = 24)]
    pub size_min: usize,
    /// Largest side of a generated map.
    #[arg(long = "generate-size-max", id = "generate.size_max", value_name = "N", default_value_t = 32)]
    pub size_max: usize,
    /// Lowest obstacle coverage of a generated map (drawn uniformly up to coverage_max).
    #[arg(long = "generate-coverage-min", id = "generate.coverage_min", value_name = "F", default_value_t = 0.1)]
    pub coverage_min: f64,
    /// Highest obstacle coverage of a generated map.
    #[arg(long = "generate-coverage-max", id = "generate.coverage_max", value_name = "F", default_value_t = 0.3)]
    pub coverage_max: f64,
    /// A new generation of maps every this many iterations (0 = one generation for the run).
    #[arg(long = "generate-refresh", id = "generate.refresh", value_name = "N", default_value_t = 1000)]
    pub refresh: u64,
    /// Distance curriculum: the longest optimal pair length of generation 0 (0 = off). Each new
    /// generation's limit rises linearly to pair_distance_max (0 there: the longest octile line
    /// of a size_max map) over `curriculum_iterations`; validation always uses the full range.
    #[arg(long = "generate-curriculum-distance", id = "generate.curriculum_distance", value_name = "F", default_value_t = 0.0)]
    pub curriculum_distance: f32,
    /// Iterations over which the curriculum's limit reaches the full pair distance range.
    #[arg(long = "generate-curriculum-iterations", id = "generate.curriculum_iterations", value_name = "N", default_value_t = 0)]
    pub curriculum_iterations: u64,
}

impl Default for GenerateConfig {
    fn default() -> Self {
        TrainConfig::default().generate
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Defaults {
            #[command(flatten)]
            cfg: TrainConfig,
        }
        Defaults::parse_from(["defaults"]).cfg
    }
}

/// Largest observation window n.
pub const MAX_WINDOW: u64 = 256;
/// Largest GRU hidden size H.
pub const MAX_HIDDEN: u64 = 1024;
/// Largest fully connected width.
pub const MAX_FC: u64 = 4096;
/// Most GRU layers L.
pub const MAX_LAYERS: u64 = 16;
/// Most replay steps per environment.
pub const MAX_REPLAY_STEPS: u64 = 1 << 24;
/// Largest minibatch B.
pub const MAX_BATCH: u64 = 1 << 16;
/// Most updates per learning iteration.
pub const MAX_UPDATES: u64 = 256;
/// Largest episode step limit.
pub const MAX_STEP_LIMIT: u64 = 1 << 20;
/// Most transitions walked forward for a relabelled goal.
pub const MAX_HER_HORIZON: u64 = 1 << 16;
/// Largest goal feature scale (cells).
pub const MAX_GOAL_SCALE: f32 = 4096.0;
/// Most start/goal pairs per map of a ranged table.
pub const MAX_PAIRS_PER_MAP: u64 = 1 << 16;
/// Most validation queries.
pub const MAX_VALIDATION_QUERIES: u64 = 4096;
/// Largest side of a generated map.
pub const MAX_GENERATED_SIDE: u64 = 1024;

/// A config value out of range: names the field, the value and the allowed range.
#[derive(Debug, thiserror::Error)]
#[error("config: {0}")]
pub struct ConfigError(pub String);

impl TrainConfig {
    /// Check every field (and their combinations) before any work starts.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError(m));
        // upper bounds: sizes beyond these are typos, not experiments (memory is checked separately)
        let sizes: [(&str, u64, u64, u64); 12] = [
            ("window", self.window as u64, 1, MAX_WINDOW),
            ("n_step", self.n_step as u64, 1, crate::agent::replay::MAX_N_STEP as u64),
            ("hidden", self.hidden as u64, 0, MAX_HIDDEN),
            ("fc", self.fc as u64, 1, MAX_FC),
            ("layers", self.layers as u64, 0, MAX_LAYERS),
            ("replay_steps", self.replay_steps as u64, 0, MAX_REPLAY_STEPS),
            ("replay_size", self.replay_size as u64, 1, u32::MAX as u64),
            ("batch", self.batch as u64, 1, MAX_BATCH),
            ("updates", self.updates as u64, 1, MAX_UPDATES),
            ("step_limit", self.step_limit as u64, 0, MAX_STEP_LIMIT),
            ("seed", self.seed, 0, i64::MAX as u64),
            ("her_horizon", self.her_horizon as u64, 1, MAX_HER_HORIZON),
        ];
        for (name, v, lo, hi) in sizes {
            if v < lo || v > hi {
                return bad(format!("{name} = {v} is outside {lo}..={hi}"));
            }
        }
        if self.window == 0 {
            return bad("window = 0: the observation window needs at least 1 step".into());
        }
        if self.model == Model::Gru && (self.layers == 0 || self.hidden == 0) {
            return bad(format!("layers = {}, hidden = {}: a GRU needs at least 1 layer of at least 1 unit", self.layers, self.hidden));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout = {} is outside [0, 1)", self.dropout));
        }
        if self.envs == 0 || self.envs > crate::env::MAX_ENVS {
            return bad(format!("envs = {} is outside 1..={}", self.envs, crate::env::MAX_ENVS));
        }
        if self.iterations == 0 || self.iterations > u32::MAX as u64 / 2 {
            return bad(format!("iterations = {} is outside 1..={}", self.iterations, u32::MAX / 2));
        }
        let min_rows = self.window + self.n_step;
        if self.replay_steps > 0 && self.replay_steps < min_rows {
            return bad(format!("replay_steps = {} must be at least window + n_step = {min_rows}", self.replay_steps));
        }
        if self.replay_steps == 0 && self.ring_rows() < min_rows {
            return bad(format!(
                "replay_size = {} transitions gives {} steps per env for {} envs, fewer than window + n_step = {min_rows}: raise replay_size to at least {}",
                self.replay_size,
                self.ring_rows(),
                self.envs,
                min_rows * self.envs
            ));
        }
        if self.batch == 0 {
            return bad("batch = 0: a minibatch needs at least 1 sample".into());
        }
        let capacity = self.ring_rows() as u64 * self.envs as u64;
        if capacity > u32::MAX as u64 {
            return bad(format!(
                "replay_steps x envs = {} x {} = {capacity} transitions: the replay ring holds at most {}",
                self.ring_rows(),
                self.envs,
                u32::MAX
            ));
        }
        if self.batch as u64 > capacity {
            return bad(format!(
                "batch = {} is larger than the replay ring ({} steps x {} envs = {capacity})",
                self.batch,
                self.ring_rows(),
                self.envs
            ));
        }
        if self.train_every == 0 || self.log_every == 0 {
            return bad(format!("train_every = {} and log_every = {} must be positive", self.train_every, self.log_every));
        }
        if self.learning_starts < self.window as u64 {
            return bad(format!("learning_starts = {} must be at least the window length {}", self.learning_starts, self.window));
        }
        if self.learning_starts < self.n_step as u64 {
            return bad(format!("learning_starts = {} must be at least n_step = {}", self.learning_starts, self.n_step));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr = {} must be a positive number", self.lr));
        }
        if !(self.action_gap >= 0.0 && self.action_gap < 1.0) {
            return bad(format!("action_gap = {} is outside [0, 1)", self.action_gap));
        }
        if !(self.lr_end > 0.0 && self.lr_end <= 1.0) {
            return bad(format!("lr_end = {} is outside (0, 1]", self.lr_end));
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad(format!("reward_scale = {} must be a positive number", self.reward_scale));
        }
        if !(self.clip.is_finite() && self.clip >= 0.0) {
            return bad(format!("clip = {} must be >= 0", self.clip));
        }
        if !(0.0..=MAX_GOAL_SCALE).contains(&self.goal_scale) {
            return bad(format!("goal_scale = {} is outside 0..={MAX_GOAL_SCALE}", self.goal_scale));
        }
        crate::env::check_patch(self.patch).map_err(ConfigError)?;
        crate::env::check_visits(self.visits).map_err(ConfigError)?;
        crate::env::check_route(self.route, self.patch).map_err(ConfigError)?;
        for (name, v) in [("priority_alpha", self.priority_alpha), ("priority_beta", self.priority_beta)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} = {v} is outside [0, 1]"));
            }
        }
        if !(self.priority_eps.is_finite() && self.priority_eps > 0.0) {
            return bad(format!("priority_eps = {} must be a positive number", self.priority_eps));
        }
        if !(0.0..=1.0).contains(&self.her_fraction) {
            return bad(format!("her_fraction = {} is outside [0, 1]", self.her_fraction));
        }
        if self.her_fraction > 0.0 && self.goal_scale == 0.0 {
            return bad(format!(
                "her_fraction = {} needs goal_scale > 0: a relabelled goal's features are recomputed over the scale, not over the map's size",
                self.her_fraction
            ));
        }
        if self.exact_targets && (self.her_fraction > 0.0 || self.action_gap > 0.0 || self.generated()) {
            return bad(format!(
                "exact_targets = true regresses on Q* of the task's one goal as it is: it does not combine with her_fraction = {}, action_gap = {} or generated maps (generate.count = {})",
                self.her_fraction, self.action_gap, self.generate.count
            ));
        }
        if !(0.0..=1.0).contains(&self.tau) {
            return bad(format!("tau = {} is outside [0, 1]", self.tau));
        }
        if self.tau == 0.0 && self.target_sync == 0 {
            return bad("target_sync = 0 with tau = 0: the target net would never be updated".into());
        }
        for (name, v) in [("epsilon_start", self.epsilon_start), ("epsilon_end", self.epsilon_end), ("epsilon_decay", self.epsilon_decay)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} = {v} is outside [0, 1]"));
            }
        }
        self.validate_tasks()
    }

    /// The pair table, validation and `[generate]` fields.
    fn validate_tasks(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError(m));
        let g = &self.generate;
        let sizes: [(&str, u64, u64, u64); 5] = [
            ("pairs_per_map", self.pairs_per_map as u64, 1, MAX_PAIRS_PER_MAP),
            ("validation_queries", self.validation_queries as u64, 1, MAX_VALIDATION_QUERIES),
            ("generate.count", g.count as u64, 0, crate::env::bank::MAX_BANK_CELLS as u64),
            ("generate.size_min", g.size_min as u64, 2, MAX_GENERATED_SIDE),
            ("generate.size_max", g.size_max as u64, 2, MAX_GENERATED_SIDE),
        ];
        for (name, v, lo, hi) in sizes {
            if v < lo || v > hi {
                return bad(format!("{name} = {v} is outside {lo}..={hi}"));
            }
        }
        if !(self.pair_distance_min.is_finite() && self.pair_distance_min >= 0.0) {
            return bad(format!("pair_distance_min = {} must be >= 0", self.pair_distance_min));
        }
        if !(self.pair_distance_max.is_finite() && self.pair_distance_max >= 0.0) {
            return bad(format!("pair_distance_max = {} must be >= 0 (0 = no limit)", self.pair_distance_max));
        }
        if self.pair_distance_max > 0.0 && self.pair_distance_max < self.pair_distance_min {
            return bad(format!(
                "pair_distance_max = {} is below pair_distance_min = {}: no pair could be drawn",
                self.pair_distance_max, self.pair_distance_min
            ));
        }
        if g.size_min > g.size_max {
            return bad(format!("generate.size_min = {} is above generate.size_max = {}", g.size_min, g.size_max));
        }
        for (name, v) in [("generate.coverage_min", g.coverage_min), ("generate.coverage_max", g.coverage_max)] {
            if !(0.0..=0.6).contains(&v) {
                return bad(format!("{name} = {v} is outside [0, 0.6] (the generator's range)"));
            }
        }
        if g.coverage_min > g.coverage_max {
            return bad(format!("generate.coverage_min = {} is above generate.coverage_max = {}", g.coverage_min, g.coverage_max));
        }
        if g.curriculum_distance != 0.0 {
            let c = g.curriculum_distance;
            if !(c.is_finite() && c >= self.pair_distance_min.max(1.0)) {
                return bad(format!(
                    "generate.curriculum_distance = {c} must be 0 (off) or at least pair_distance_min = {} and 1",
                    self.pair_distance_min
                ));
            }
            if self.pair_distance_max > 0.0 && c > self.pair_distance_max {
                return bad(format!("generate.curriculum_distance = {c} is above pair_distance_max = {}", self.pair_distance_max));
            }
            if g.count == 0 || g.refresh == 0 || g.curriculum_iterations == 0 {
                return bad(format!(
                    "generate.curriculum_distance = {c} needs generated maps that are refreshed (generate.count and generate.refresh > 0) and generate.curriculum_iterations > 0"
                ));
            }
        }
        let cells = g.count as u128 * (g.size_max * g.size_max) as u128;
        if cells > crate::env::bank::MAX_BANK_CELLS as u128 {
            return bad(format!(
                "generate.count = {} maps of {}x{} need {cells} bank cells, more than the {} a bank holds",
                g.count,
                g.size_max,
                g.size_max,
                crate::env::bank::MAX_BANK_CELLS
            ));
        }
        Ok(())
    }

    /// Whether the run trains on generated maps (`generate.count > 0`).
    pub fn generated(&self) -> bool {
        self.generate.count > 0
    }

    /// The generation of generated maps that iterations from `it` on train on: it / refresh (0
    /// when the maps are never refreshed).
    pub fn generation_at(&self, it: u64) -> u64 {
        it.checked_div(self.generate.refresh).unwrap_or(0)
    }

    /// The pair tables' distance range with `pairs_per_map` pairs.
    pub fn pair_range(&self) -> crate::map::pairs::PairRange {
        let max = if self.pair_distance_max > 0.0 { self.pair_distance_max as f64 } else { f64::INFINITY };
        crate::map::pairs::PairRange { count: self.pairs_per_map, min: self.pair_distance_min as f64, max }
    }

    /// The pair distance range of generation `generation` of generated maps: [`Self::pair_range`]
    /// with the distance curriculum's limit (`[generate]` curriculum fields) while it lasts.
    pub fn pair_range_of_generation(&self, generation: u64) -> crate::map::pairs::PairRange {
        let (full, g) = (self.pair_range(), &self.generate);
        let at = generation.saturating_mul(g.refresh);
        if g.curriculum_distance <= 0.0 || at >= g.curriculum_iterations {
            return full;
        }
        let end = if full.max.is_finite() { full.max } else { (g.size_max as f64 - 1.0) * std::f64::consts::SQRT_2 };
        let start = g.curriculum_distance as f64;
        let max = start + (end - start).max(0.0) * at as f64 / g.curriculum_iterations as f64;
        crate::map::pairs::PairRange { max, ..full }
    }

    /// The generator's size and coverage ranges.
    pub fn map_range(&self) -> crate::map::generate::MapRange {
        let g = &self.generate;
        crate::map::generate::MapRange {
            size_min: g.size_min,
            size_max: g.size_max,
            coverage_min: g.coverage_min,
            coverage_max: g.coverage_max,
        }
    }

    /// Epsilon at iteration `it`: linear from epsilon_start to epsilon_end over the first
    /// epsilon_decay * iterations, then constant.
    pub fn epsilon(&self, it: u64) -> f32 {
        let span = (self.epsilon_decay as f64 * self.iterations as f64).max(1.0);
        let f = (it as f64 / span).min(1.0) as f32;
        self.epsilon_start + f * (self.epsilon_end - self.epsilon_start)
    }

    /// Learning rate at iteration `it`: linear from lr to lr * lr_end.
    pub fn lr_at(&self, it: u64) -> f32 {
        let f = (it as f64 / self.iterations.max(1) as f64).min(1.0) as f32;
        self.lr * (1.0 + f * (self.lr_end - 1.0))
    }

    /// Importance-sampling exponent of prioritised replay at iteration `it`: linear from
    /// priority_beta to 1.
    pub fn priority_beta_at(&self, it: u64) -> f32 {
        let f = (it as f64 / self.iterations.max(1) as f64).min(1.0) as f32;
        self.priority_beta + f * (1.0 - self.priority_beta)
    }

    /// Steps of each environment the replay ring keeps: replay_steps, or replay_size / envs
    /// (rounded down) when replay_steps is 0.
    pub fn ring_rows(&self) -> usize {
        if self.replay_steps > 0 {
            self.replay_steps
        } else {
            self.replay_size / self.envs.max(1)
        }
    }

    /// The network this config trains: 11 + patch^2 + visits^2 (+ 8 with the route) input floats
    /// per observation.
    pub fn net_spec(&self) -> crate::nn::NetSpec {
        let d = crate::env::input_dim(self.patch, self.visits, self.route);
        let spec = match self.model {
            Model::Gru => crate::nn::NetSpec::gru(d, self.window, self.layers, self.hidden),
            Model::Mlp => crate::nn::NetSpec::mlp(d, self.window),
        };
        crate::nn::NetSpec { fc: self.fc, ..spec }.with_dropout(self.dropout)
    }

    /// The environment configuration of this run (seeds derived from `seed`).
    pub fn env_config(&self) -> crate::env::EnvConfig {
        let mut e = crate::env::EnvConfig::new(self.envs, self.preset);
        e.capacity = self.ring_rows() * self.envs;
        e.seed = (self.seed as u32) ^ 0x9e37_79b9;
        e.collision = self.collision;
        e.step_limit = (self.step_limit > 0).then_some(self.step_limit);
        e.safe_exploration = self.safe_exploration;
        e.goal_scale = self.goal_scale;
        e.draw_maps = self.draw_maps || self.generated();
        e.patch = self.patch;
        e.visits = self.visits;
        e.route = self.route;
        e
    }

    /// The learner's update settings (dropout seed derived from `seed`).
    pub fn update_config(&self) -> crate::nn::UpdateConfig {
        crate::nn::UpdateConfig {
            loss: crate::nn::Loss { kind: self.loss, action_gap: self.action_gap },
            optim: crate::nn::OptimConfig { kind: self.optimizer, lr: self.lr, clip: self.clip, ..Default::default() },
            dropout_seed: self.seed as u32 ^ 0x5eed,
        }
    }

    /// Read a TOML config and check it; unknown keys and bad values are one-line errors naming
    /// the file, the line and column, and the key.
    pub fn from_toml(path: &std::path::Path) -> Result<TrainConfig, ConfigError> {
        let file = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError(format!("{file}: {e}")))?;
        let cfg: TrainConfig = toml::from_str(&text).map_err(|e| {
            let Some(span) = e.span() else { return ConfigError(format!("{file}: {}", e.message().trim())) };
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            let key = text.lines().nth(line - 1).and_then(|l| l.split_once('=')).map(|(k, _)| k.trim().to_string());
            let key = key.filter(|k| !k.is_empty()).map(|k| format!(" (key `{k}`)")).unwrap_or_default();
            ConfigError(format!("{file}:{line}:{col}: {}{key}", e.message().trim()))
        })?;
        cfg.validate().map_err(|e| ConfigError(format!("{file}: {}", e.0)))?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let c = TrainConfig::default();
        c.validate().unwrap();
        assert_eq!(c.window, 8);
        assert_eq!(c.preset, Preset::Clearance);
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        assert_eq!(c.epsilon(0), 1.0);
        assert!((c.epsilon(c.iterations) - 0.1).abs() < 1e-6);
    }

    #[test]
    fn out_of_range_values_are_named() {
        let check = |f: &dyn Fn(&mut TrainConfig), needle: &str| {
            let mut c = TrainConfig::default();
            f(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        };
        check(&|c| c.lr = -1e-3, "lr = -0.001");
        check(&|c| c.epsilon_start = 1.5, "epsilon_start = 1.5");
        check(&|c| c.window = 0, "window = 0");
        check(&|c| c.batch = 10_000_000, "batch = 10000000 is outside 1..=65536");
        check(
            &|c| {
                c.batch = 60_000;
                c.envs = 2;
                c.replay_steps = 100
            },
            "larger than the replay ring",
        );
        check(&|c| c.envs = 0, "envs = 0");
        check(&|c| c.dropout = 1.0, "dropout = 1");
        check(&|c| c.replay_steps = 3, "replay_steps = 3");
        check(&|c| c.hidden = 100_000, "hidden = 100000 is outside 0..=1024");
        check(&|c| c.layers = 1000, "layers = 1000 is outside 0..=16");
        check(&|c| c.replay_steps = 1_000_000_000, "replay_steps = 1000000000 is outside");
        check(&|c| c.seed = u64::MAX, "seed = 18446744073709551615 is outside");
        check(&|c| c.envs = 10_000, "replay_size = 64000 transitions gives 6 steps per env for 10000 envs");
        check(&|c| c.n_step = 0, "n_step = 0 is outside 1..=16");
        check(&|c| c.n_step = 17, "n_step = 17 is outside 1..=16");
        check(
            &|c| {
                c.n_step = 4;
                c.replay_steps = 11
            },
            "replay_steps = 11 must be at least window + n_step = 12",
        );
        check(
            &|c| {
                (c.window, c.n_step, c.learning_starts) = (2, 6, 5);
            },
            "learning_starts = 5 must be at least n_step = 6",
        );
        check(&|c| c.goal_scale = -1.0, "goal_scale = -1 is outside 0..=4096");
        check(&|c| c.goal_scale = f32::NAN, "goal_scale = NaN is outside");
        for bad in [1, 2, 4, 8, 13] {
            check(&|c| c.patch = bad, &format!("patch = {bad} must be 0 (off) or an odd side 3 ..= 11"));
        }
        for bad in [1, 2, 4, 8, 9] {
            check(
                &|c| c.visits = bad,
                &format!("visits = {bad} must be 0 (off) or an odd side 3 ..= 7 of the k x k window of visit marks"),
            );
        }
        check(&|c| (c.route, c.patch) = (true, 0), "route = true plans over the occupancy patch: it needs patch > 0");
        check(
            &|c| (c.exact_targets, c.action_gap) = (true, 0.5),
            "exact_targets = true regresses on Q* of the task's one goal as it is: it does not combine with her_fraction = 0, action_gap = 0.5",
        );
        check(&|c| (c.exact_targets, c.generate.count) = (true, 8), "or generated maps (generate.count = 8)");
        check(&|c| c.action_gap = 1.0, "action_gap = 1 is outside [0, 1)");
        check(&|c| c.action_gap = f32::NAN, "action_gap = NaN is outside [0, 1)");
        check(&|c| c.priority_alpha = 1.5, "priority_alpha = 1.5 is outside [0, 1]");
        check(&|c| c.priority_beta = f32::NAN, "priority_beta = NaN is outside [0, 1]");
        check(&|c| c.priority_eps = 0.0, "priority_eps = 0 must be a positive number");
        check(&|c| c.her_fraction = 1.5, "her_fraction = 1.5 is outside [0, 1]");
        check(&|c| c.her_fraction = f32::NAN, "her_fraction = NaN is outside [0, 1]");
        check(&|c| c.her_fraction = 0.5, "her_fraction = 0.5 needs goal_scale > 0");
        check(&|c| c.her_horizon = 0, "her_horizon = 0 is outside 1..=65536");
        check(&|c| c.pairs_per_map = 0, "pairs_per_map = 0 is outside 1..=65536");
        check(&|c| c.pair_distance_min = -1.0, "pair_distance_min = -1 must be >= 0");
        check(
            &|c| {
                c.pair_distance_min = 10.0;
                c.pair_distance_max = 5.0
            },
            "pair_distance_max = 5 is below pair_distance_min = 10",
        );
        check(&|c| c.validation_queries = 5000, "validation_queries = 5000 is outside 1..=4096");
        check(&|c| c.generate.size_min = 1, "generate.size_min = 1 is outside 2..=1024");
        check(&|c| c.generate.size_max = 2000, "generate.size_max = 2000 is outside 2..=1024");
        check(&|c| c.generate.size_min = 40, "generate.size_min = 40 is above generate.size_max = 32");
        check(&|c| c.generate.coverage_max = 0.7, "generate.coverage_max = 0.7 is outside [0, 0.6]");
        check(&|c| c.generate.coverage_min = 0.5, "generate.coverage_min = 0.5 is above generate.coverage_max = 0.3");
        check(&|c| c.generate.count = 40_000, "generate.count = 40000 maps of 32x32 need 40960000 bank cells");
        let curriculum = |d: f32, iterations: u64| {
            move |c: &mut TrainConfig| {
                (c.generate.count, c.generate.refresh) = (8, 100);
                (c.generate.curriculum_distance, c.generate.curriculum_iterations) = (d, iterations)
            }
        };
        check(&curriculum(0.5, 1000), "generate.curriculum_distance = 0.5 must be 0 (off) or at least pair_distance_min = 1 and 1");
        check(&curriculum(f32::NAN, 1000), "generate.curriculum_distance = NaN must be 0 (off)");
        check(&curriculum(8.0, 0), "generate.curriculum_distance = 8 needs generated maps that are refreshed");
        check(
            &|c| {
                curriculum(8.0, 1000)(c);
                c.generate.refresh = 0
            },
            "needs generated maps that are refreshed (generate.count and generate.refresh > 0)",
        );
        check(
            &|c| {
                curriculum(8.0, 1000)(c);
                c.pair_distance_max = 6.0
            },
            "generate.curriculum_distance = 8 is above pair_distance_max = 6",
        );
    }

    #[test]
    fn the_distance_curriculum_widens_the_pair_range_per_generation_to_the_full_range() {
        let mut c = TrainConfig { pair_distance_min: 2.0, ..TrainConfig::default() };
        (c.generate.count, c.generate.size_min, c.generate.size_max, c.generate.refresh) = (8, 16, 21, 100);
        (c.generate.curriculum_distance, c.generate.curriculum_iterations) = (8.0, 400);
        c.validate().unwrap();
        // no pair_distance_max: the limit rises from 8 to the 21x21 map's diagonal 20 sqrt 2
        let end = 20.0 * std::f64::consts::SQRT_2;
        for (generation, max) in [(0, 8.0), (1, 8.0 + (end - 8.0) / 4.0), (3, 8.0 + 3.0 * (end - 8.0) / 4.0)] {
            let r = c.pair_range_of_generation(generation);
            assert_eq!((r.count, r.min), (c.pairs_per_map, 2.0));
            assert!((r.max - max).abs() < 1e-9, "generation {generation}: max {} against {max}", r.max);
        }
        for generation in [4, 5, 1000] {
            assert_eq!(c.pair_range_of_generation(generation).max, f64::INFINITY);
        }
        // with pair_distance_max the limit ends there
        c.pair_distance_max = 16.0;
        assert!((c.pair_range_of_generation(2).max - 12.0).abs() < 1e-9);
        assert_eq!(c.pair_range_of_generation(4).max, 16.0);
        // off: every generation has the full range
        c.generate.curriculum_distance = 0.0;
        assert_eq!(c.pair_range_of_generation(0).max, 16.0);
    }

    #[test]
    fn the_generate_table_reads_from_toml_and_turns_map_draws_on() {
        let c: TrainConfig = toml::from_str("pairs_per_map = 8\n[generate]\ncount = 16\nsize_min = 10\nrefresh = 50\n").unwrap();
        assert_eq!((c.generate.count, c.generate.size_min, c.generate.size_max, c.generate.refresh), (16, 10, 32, 50));
        assert_eq!(c.pairs_per_map, 8);
        assert!(c.generated() && c.env_config().draw_maps);
        assert!(!TrainConfig::default().env_config().draw_maps);
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        let e = toml::from_str::<TrainConfig>("[generate]\ncuont = 3\n").unwrap_err().to_string();
        assert!(e.contains("cuont"), "{e}");
    }

    #[test]
    fn the_patch_widens_the_net_input_and_reaches_the_env() {
        let c: TrainConfig = toml::from_str("patch = 5\nmodel = \"mlp\"\n").unwrap();
        c.validate().unwrap();
        assert_eq!((c.patch, c.net_spec().obs, c.env_config().patch), (5, 36, 5));
        let g = TrainConfig { patch: 7, ..TrainConfig::default() };
        assert_eq!((g.net_spec().obs, g.net_spec().tensors()[0].shape.clone()), (60, vec![24, 60]));
        let off = TrainConfig::default();
        assert_eq!((off.patch, off.net_spec().obs, off.env_config().patch), (0, 11, 0));
        assert_eq!(toml::from_str::<TrainConfig>(&c.to_toml()).unwrap(), c);
        // visit marks add their k^2 floats after the patch's
        let v: TrainConfig = toml::from_str("patch = 5\nvisits = 3\n").unwrap();
        v.validate().unwrap();
        assert_eq!((v.visits, v.net_spec().obs, v.env_config().visits, off.visits, off.env_config().visits), (3, 45, 3, 0, 0));
        assert_eq!(TrainConfig { visits: 7, ..TrainConfig::default() }.net_spec().obs, 60);
        assert_eq!(toml::from_str::<TrainConfig>(&v.to_toml()).unwrap(), v);
    }

    #[test]
    fn the_ring_is_sized_in_transitions_unless_steps_per_env_are_given() {
        let c = TrainConfig::default();
        assert_eq!((c.ring_rows(), c.env_config().capacity), (2000, 64000));
        let many = TrainConfig { envs: 4096, ..TrainConfig::default() };
        many.validate().unwrap();
        assert_eq!((many.ring_rows(), many.env_config().capacity), (15, 15 * 4096));
        let steps = TrainConfig { envs: 4096, replay_steps: 100, ..TrainConfig::default() };
        assert_eq!(steps.env_config().capacity, 409_600);
    }
}
