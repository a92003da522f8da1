//! What a run trains on ([`TrainTask`]) and how the run folder records it: `task.json` (where
//! the task came from, every map's start/goal pairs with their optimal lengths, the evaluation
//! query) and `task/map-<i>.map` (a copy of each map), so that `train --resume` continues on
//! exactly the task the run started with, whatever the flags or the files on disk say later.
//!
//! With generated maps (`generate.count > 0`) the training maps are a pure function of the
//! config: generation g ([`Generation::new`]) is `count` maps from the `train` seed stream of
//! (run seed, g), and the validation queries ([`Validation::new`]) come from the `eval` stream,
//! which training never draws from. task.json then records the generate block and pair settings
//! ([`GenerateRecord`]) and, as its one map, the first validation map with its query.

use super::config::{GenerateConfig, TrainConfig};
use super::eval::{greedy_rollouts, EvalResult, Query, Reference, Scores};
use super::AgentError;
use crate::env::{MapBank, PairRec};
use crate::map::generate::{generate_in, stream_seed, SeedStream};
use crate::map::pairs::{Pair, PairTable};
use crate::map::{self, Grid, Movers, Pos};
use crate::nn::NetSpec;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What to train on: one or more maps with their start/goal tables, and the query the greedy
/// evaluation scores (map index, start, goal).
pub struct TrainTask {
    pub maps: TaskMaps,
    pub eval_map: usize,
    pub eval_start: Pos,
    pub eval_goal: Pos,
    /// The moving obstacles of each map (`<map>.movers`), in map order; empty when no map has
    /// any (else one set per map, an empty set for a map without movers).
    pub movers: Vec<Movers>,
}

impl TrainTask {
    /// The task over `maps` (each with the pairs it was given: scenario rows or random pairs),
    /// evaluated on the first pair of the first map; with exploring starts, a map whose table has
    /// one goal trains from every cell that reaches it (weighted toward the goal, see
    /// [`PairTable::all_starts`]).
    pub fn new(mut maps: TaskMaps, cfg: &TrainConfig) -> Result<TrainTask, AgentError> {
        let first = maps
            .first()
            .and_then(|m| m.2.pairs.first().copied())
            .ok_or_else(|| AgentError::BadInput("the task has no map with a start/goal pair".into()))?;
        if cfg.exploring_starts {
            for (_, grid, table) in maps.iter_mut() {
                let goals: std::collections::BTreeSet<Pos> = table.pairs.iter().map(|p| p.goal).collect();
                if let (1, Some(goal)) = (goals.len(), goals.first()) {
                    *table = PairTable::all_starts(grid, *goal)?;
                }
            }
        }
        Ok(TrainTask { maps, eval_map: 0, eval_start: first.start, eval_goal: first.goal, movers: Vec::new() })
    }

    /// Whether a run on this task (not on generated maps) ranks its nets by validation queries on
    /// its maps ([`Validation::on_task`]): several maps, none with movers.
    pub fn has_validation(&self) -> bool {
        self.maps.len() > 1 && self.movers.is_empty()
    }

    /// [`TrainTask::new`] with each map's movers (`movers[i]` for map i; all empty: none). On a
    /// map with movers a pair trains only where the env can play it: its start is no mover's
    /// cell at step 0 (every episode starts at step 0) and space-time A* reaches its goal within
    /// the step limit ([`fits_movers`]); the others are dropped (after exploring starts expand a
    /// table). Errors: a movers list of another length, the eval query (the first pair of the
    /// first map) not fitting, a map left without pairs.
    pub fn with_movers(maps: TaskMaps, movers: Vec<Movers>, cfg: &TrainConfig) -> Result<TrainTask, AgentError> {
        if movers.len() != maps.len() {
            return Err(AgentError::Invalid(format!("{} mover sets for {} maps", movers.len(), maps.len())));
        }
        if let Some(((name, _, _), m)) = maps.iter().zip(&movers).find(|((_, _, t), m)| t.pairs.is_empty() && !m.is_empty()) {
            return Err(AgentError::BadInput(format!("{name}: no start/goal pair fits its {} movers", m.len())));
        }
        if let Some((name, grid, table)) = maps.first() {
            if let (Some(p), false) = (table.pairs.first(), movers[0].is_empty()) {
                fits_movers(grid, &movers[0], p.start, p.goal, cfg)
                    .map_err(|e| AgentError::BadInput(format!("{name}: the evaluation query {} -> {}: {e}", p.start, p.goal)))?;
            }
        }
        let mut task = TrainTask::new(maps, cfg)?;
        if movers.iter().all(|m| m.is_empty()) {
            return Ok(task);
        }
        for ((name, grid, table), m) in task.maps.iter_mut().zip(&movers) {
            if m.is_empty() {
                continue;
            }
            let before = table.pairs.len();
            table.pairs.retain(|p| fits_movers(grid, m, p.start, p.goal, cfg).is_ok());
            if table.pairs.is_empty() {
                return Err(AgentError::BadInput(format!(
                    "{name}: none of its {before} start/goal pairs fits its {} movers (each start is a mover's cell at step 0, \
                     or space-time A* does not reach the goal within the step limit)",
                    m.len()
                )));
            }
        }
        task.movers = movers;
        Ok(task)
    }

    /// The movers of map `i` (an empty set when it has none).
    pub fn movers_of(&self, i: usize) -> Option<&Movers> {
        self.movers.get(i).filter(|m| !m.is_empty())
    }

    /// The task of generation `generation` of the run's generated maps (exploring starts do not
    /// apply: every table keeps `pairs_per_map` pairs, so later generations fit the same bank).
    /// The eval fields name the first pair of map 0; the training loop scores the validation
    /// queries instead.
    pub fn generated(cfg: &TrainConfig, generation: u64) -> Result<TrainTask, AgentError> {
        let g = Generation::new(cfg, generation)?;
        let first = g.maps[0].2.pairs[0];
        Ok(TrainTask { maps: g.maps, eval_map: 0, eval_start: first.start, eval_goal: first.goal, movers: Vec::new() })
    }
}

/// Ok when the env can play `start` -> `goal` on `grid` among `movers` under `cfg`: the start is
/// no mover's cell at step 0 and space-time A* (the 8 moves, no wait) reaches the goal within
/// the run's step limit; else what is wrong.
pub fn fits_movers(grid: &Grid, movers: &Movers, start: Pos, goal: Pos, cfg: &TrainConfig) -> Result<(), String> {
    let limit = super::eval::step_limit_on(cfg.step_limit, grid);
    crate::plan::spacetime::search(grid, movers, start, goal, &crate::plan::spacetime::SpaceTimeConfig::new(limit))
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// The seed of a pair table on the map with seed `map_seed`.
fn pair_seed(map_seed: u64) -> u64 {
    map_seed.rotate_left(29) ^ 0x7061_6972_7461_626c
}

/// One generation of generated training maps with their ranged pair tables and each pair's
/// optimal (cardinal, diagonal) move counts.
pub struct Generation {
    pub maps: TaskMaps,
    /// `moves[m][i]`: the counts of pair i of map m.
    pub moves: Vec<Vec<(u32, u32)>>,
}

impl Generation {
    /// Generation `generation`: map i has the seed `stream_seed(seed, Train, generation, i)`, a
    /// side and coverage drawn in the generate ranges (map 0 at size_max, so every generation pads
    /// to the same bank) and `pairs_per_map` pairs in the generation's distance range
    /// ([`TrainConfig::pair_range_of_generation`]). Maps are made in
    /// parallel; the result depends only on the config and `generation`.
    pub fn new(cfg: &TrainConfig, generation: u64) -> Result<Generation, AgentError> {
        let range = cfg.map_range();
        let made: Vec<Result<_, AgentError>> = (0..cfg.generate.count as u64)
            .into_par_iter()
            .map(|i| {
                let seed = stream_seed(cfg.seed, SeedStream::Train, generation, i);
                let grid = generate_in(&range, (i == 0).then_some(range.size_max), seed)?;
                let (table, moves) = PairTable::in_range(&grid, cfg.pair_range_of_generation(generation), pair_seed(seed))
                    .map_err(|e| AgentError::BadInput(format!("generated map {i} of generation {generation}: {e}")))?;
                Ok(((format!("generated-{generation}-{i}"), grid, table), moves))
            })
            .collect();
        let (mut maps, mut moves) = (Vec::with_capacity(made.len()), Vec::with_capacity(made.len()));
        for m in made {
            let (map, mv) = m?;
            maps.push(map);
            moves.push(mv);
        }
        Ok(Generation { maps, moves })
    }

    /// The env bank of this generation (the move counts given, no A*; padded to map 0's
    /// size_max, as the bank of [`MapBank::new`] over the same maps).
    pub fn bank(&self, env: &crate::env::EnvConfig) -> Result<MapBank, AgentError> {
        let recs: Vec<Vec<PairRec>> = self
            .maps
            .iter()
            .zip(&self.moves)
            .map(|((_, _, table), moves)| {
                let rec = |(p, m): (&Pair, &(u32, u32))| PairRec {
                    sx: p.start.x,
                    sy: p.start.y,
                    gx: p.goal.x,
                    gy: p.goal.y,
                    opt_cardinal: m.0,
                    opt_diagonal: m.1,
                };
                table.pairs.iter().zip(moves).map(rec).collect()
            })
            .collect();
        let refs: Vec<(&Grid, &[PairRec])> = self.maps.iter().zip(&recs).map(|((_, g, _), r)| (g, r.as_slice())).collect();
        Ok(MapBank::with_optima(&refs, env)?)
    }
}

/// The held-out validation set of a run, with each query's references (A* and value iteration):
/// on generated maps, `validation_queries` maps from the `eval` seed stream (map i:
/// `stream_seed(seed, Eval, 0, i)`, the generate ranges), one query each in the pair distance
/// range ([`Validation::new`]); on a task of several static maps, queries on the task's own
/// maps ([`Validation::on_task`]). The first query is the run's eval query.
pub struct Validation {
    /// (name, map, query) per validation query.
    pub maps: Vec<(String, Grid, Pair)>,
    pub references: Vec<Reference>,
}

/// What the validation rollouts of one net score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidationScore {
    /// Share of the queries whose greedy rollout reaches the goal.
    pub success_rate: f64,
    /// Mean over the successful rollouts of path length / A* length (NaN with no success).
    pub length_ratio: f64,
}

impl ValidationScore {
    /// The two figures of [`Scores`] that rank nets (0 and NaN where Scores has none).
    pub fn of(results: &[EvalResult]) -> ValidationScore {
        let s = Scores::of(results);
        ValidationScore { success_rate: s.success_rate.unwrap_or(0.0), length_ratio: s.length_ratio.unwrap_or(f64::NAN) }
    }

    /// At least as good as `other`: a higher success rate, or the same with a length ratio no
    /// larger (a score without successes ties with another without).
    pub fn at_least(&self, other: &ValidationScore) -> bool {
        if self.success_rate != other.success_rate {
            return self.success_rate > other.success_rate;
        }
        self.length_ratio.is_nan() || other.length_ratio.is_nan() || self.length_ratio <= other.length_ratio
    }
}

impl Validation {
    /// Validation query `i` of `cfg`: (name, map, query).
    pub fn query(cfg: &TrainConfig, i: u64) -> Result<(String, Grid, Pair), AgentError> {
        let seed = stream_seed(cfg.seed, SeedStream::Eval, 0, i);
        let grid = generate_in(&cfg.map_range(), None, seed)?;
        let pairs = crate::map::pairs::PairRange { count: 1, ..cfg.pair_range() };
        let (table, _) =
            PairTable::in_range(&grid, pairs, pair_seed(seed)).map_err(|e| AgentError::BadInput(format!("validation map {i}: {e}")))?;
        Ok((format!("validation-{i}"), grid, table.pairs[0]))
    }

    /// The validation set of `cfg` (maps and references made in parallel).
    pub fn new(cfg: &TrainConfig) -> Result<Validation, AgentError> {
        Self::with_references((0..cfg.validation_queries as u64).into_par_iter().map(|i| Self::query(cfg, i)), cfg)
    }

    /// The validation set of a run on `task` under `cfg`, if it has one: [`Validation::new`] on
    /// generated maps, [`Validation::on_task`] on a task of several maps without movers
    /// ([`TrainTask::has_validation`]), else None (the run ranks its nets by the eval query).
    pub fn of_run(cfg: &TrainConfig, task: &TrainTask) -> Result<Option<Validation>, AgentError> {
        if cfg.generated() {
            Ok(Some(Self::new(cfg)?))
        } else if task.has_validation() {
            Ok(Some(Self::on_task(task, cfg)?))
        } else {
            Ok(None)
        }
    }

    /// Validation query `i` of a run on `task` under `cfg`, without its references (None: the
    /// run has no validation queries; [`Validation::of_run`]): drawing it is what can fail.
    pub fn run_query(cfg: &TrainConfig, task: &TrainTask, i: u64) -> Option<Result<(String, Grid, Pair), AgentError>> {
        if cfg.generated() {
            Some(Self::query(cfg, i))
        } else if task.has_validation() {
            Some(Self::task_query(task, cfg, i))
        } else {
            None
        }
    }

    /// The validation set of a task of several maps without movers: its eval query, then
    /// `validation_queries - 1` queries on its maps in turn (query i on map i mod M), each one
    /// pair in the pair distance range drawn from the `eval` seed stream (pair seed
    /// `stream_seed(seed, Eval, 0, i)`), so that the nets are ranked on more than one query.
    /// These pairs are new draws, not held out from training: on a map with few free cells
    /// some are training pairs.
    pub fn on_task(task: &TrainTask, cfg: &TrainConfig) -> Result<Validation, AgentError> {
        Self::with_references((0..cfg.validation_queries as u64).into_par_iter().map(|i| Self::task_query(task, cfg, i)), cfg)
    }

    /// Validation query `i` of `task` ([`Validation::on_task`]): (name, map, query).
    pub fn task_query(task: &TrainTask, cfg: &TrainConfig, i: u64) -> Result<(String, Grid, Pair), AgentError> {
        if i == 0 {
            let (name, grid, _) = &task.maps[task.eval_map];
            let (start, goal) = (task.eval_start, task.eval_goal);
            let optimal = crate::plan::AStar::new()
                .search(grid, start, goal, false)
                .length
                .ok_or_else(|| AgentError::BadInput(format!("the eval query {start} -> {goal} on {name} is unreachable")))?;
            return Ok((name.clone(), grid.clone(), Pair { start, goal, optimal: optimal as f32 }));
        }
        let (name, grid, _) = &task.maps[i as usize % task.maps.len()];
        let pairs = crate::map::pairs::PairRange { count: 1, ..cfg.pair_range() };
        let seed = stream_seed(cfg.seed, SeedStream::Eval, 0, i);
        let (table, _) =
            PairTable::in_range(grid, pairs, seed).map_err(|e| AgentError::BadInput(format!("validation query {i} on {name}: {e}")))?;
        Ok((format!("{name}#validation-{i}"), grid.clone(), table.pairs[0]))
    }

    /// The validation set of `queries` (name, map, query), with their references.
    fn with_references(
        queries: impl ParallelIterator<Item = Result<(String, Grid, Pair), AgentError>>,
        cfg: &TrainConfig,
    ) -> Result<Validation, AgentError> {
        let made: Vec<Result<_, AgentError>> = queries
            .map(|q| {
                let (name, grid, pair) = q?;
                let reference = Reference::new(&Query::new(&grid, pair.start, pair.goal, cfg))?;
                Ok(((name, grid, pair), reference))
            })
            .collect();
        let (mut maps, mut references) = (Vec::new(), Vec::new());
        for m in made {
            let (map, r) = m?;
            maps.push(map);
            references.push(r);
        }
        Ok(Validation { maps, references })
    }

    /// Greedy rollouts of the net `params` on every query, in lockstep (one CPU forward of all
    /// running rollouts per step), in query order.
    pub fn rollouts(&self, spec: &NetSpec, params: &[f32], cfg: &TrainConfig) -> Result<Vec<EvalResult>, AgentError> {
        let queries: Vec<(Query, &Reference)> =
            self.maps.iter().zip(&self.references).map(|((_, g, p), r)| (Query::new(g, p.start, p.goal, cfg), r)).collect();
        let mut forward = |windows: &[f32]| Ok(crate::nn::cpu::forward(spec, params, windows, None));
        greedy_rollouts(spec, &mut forward, &queries, false)
    }
}

/// The part of a run's config that defines its generated task, recorded in task.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerateRecord {
    pub seed: u64,
    pub generate: GenerateConfig,
    pub pairs_per_map: usize,
    pub pair_distance_min: f32,
    pub pair_distance_max: f32,
    pub validation_queries: usize,
}

impl GenerateRecord {
    pub fn of(cfg: &TrainConfig) -> GenerateRecord {
        GenerateRecord {
            seed: cfg.seed,
            generate: cfg.generate.clone(),
            pairs_per_map: cfg.pairs_per_map,
            pair_distance_min: cfg.pair_distance_min,
            pair_distance_max: cfg.pair_distance_max,
            validation_queries: cfg.validation_queries,
        }
    }

    /// The fields where `cfg` differs from this record, as `field = recorded (config: value)`.
    pub fn differences(&self, cfg: &TrainConfig) -> Vec<String> {
        let flat = |r: &GenerateRecord| {
            let mut out = Vec::new();
            let v = serde_json::to_value(r).expect("a record serialises");
            for (k, v) in v.as_object().expect("an object") {
                match v.as_object() {
                    Some(inner) => out.extend(inner.iter().map(|(k2, v2)| (format!("{k}.{k2}"), v2.clone()))),
                    None => out.push((k.clone(), v.clone())),
                }
            }
            out
        };
        let (a, b) = (flat(self), flat(&GenerateRecord::of(cfg)));
        a.iter().zip(&b).filter(|(x, y)| x.1 != y.1).map(|(x, y)| format!("{} = {} (config: {})", x.0, x.1, y.1)).collect()
    }
}

/// task.json: the task as given, before exploring starts expand it (that expansion is a pure
/// function of the pairs and the config, so it is redone on resume).
#[derive(Debug, Serialize, Deserialize)]
pub struct TaskRecord {
    /// How the task was given, in the command line's words (e.g. `--map m.map --scen m.map.scen
    /// --row 0`, or `the default map`), for messages.
    pub source: String,
    pub maps: Vec<MapRecord>,
    /// With generated training maps: what regenerates them (`maps` then holds the first
    /// validation map and its query).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generate: Option<GenerateRecord>,
}

/// One map of the task: its name as given, the copy in the run folder and its pairs.
#[derive(Debug, Serialize, Deserialize)]
pub struct MapRecord {
    pub name: String,
    /// The copy of the map, relative to the run folder.
    pub file: String,
    pub width: usize,
    pub height: usize,
    pub pairs: Vec<PairRecord>,
    /// The copy of the map's movers sidecar (`task/map-<i>.map.movers`), relative to the run
    /// folder; absent when the map has no movers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub movers: Option<String>,
    /// How many movers and their joint period (for readers; the copy is what counts).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mover_count: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mover_period: Option<u32>,
}

/// A start/goal pair and its exact optimal length.
#[derive(Debug, Serialize, Deserialize)]
pub struct PairRecord {
    pub start: [u32; 2],
    pub goal: [u32; 2],
    pub optimal: f32,
}

/// The maps of a task, each with its name and its start/goal pairs.
pub type TaskMaps = Vec<(String, Grid, PairTable)>;

/// The file name of the task record in a run folder.
pub const TASK_FILE: &str = "task.json";

impl TaskRecord {
    /// Write task.json and the map copies into `dir` (each file atomically; task.json last).
    pub fn write(dir: &Path, source: &str, maps: &[(String, Grid, PairTable)]) -> Result<(), AgentError> {
        Self::write_with(dir, source, maps, &[], None)
    }

    /// [`TaskRecord::write`] with each map's movers (`movers` empty: none): a map with movers
    /// gets a copy of them, `task/map-<i>.map.movers`, named in its record.
    pub fn write_with_movers(dir: &Path, source: &str, maps: &[(String, Grid, PairTable)], movers: &[Movers]) -> Result<(), AgentError> {
        Self::write_with(dir, source, maps, movers, None)
    }

    /// Write the task.json of a run on generated maps: `generate` and, as its map, the first
    /// validation map with its query `eval`.
    pub fn write_generated(dir: &Path, source: &str, generate: GenerateRecord, eval: &(String, Grid, Pair)) -> Result<(), AgentError> {
        let (name, grid, pair) = eval;
        Self::write_with(dir, source, &[(name.clone(), grid.clone(), PairTable { pairs: vec![*pair] })], &[], Some(generate))
    }

    fn write_with(
        dir: &Path,
        source: &str,
        maps: &[(String, Grid, PairTable)],
        movers: &[Movers],
        generate: Option<GenerateRecord>,
    ) -> Result<(), AgentError> {
        std::fs::create_dir_all(dir.join("task")).map_err(|e| AgentError::Io { file: dir.join("task").display().to_string(), error: e })?;
        let mut records = Vec::new();
        for (i, (name, grid, table)) in maps.iter().enumerate() {
            let file = format!("task/map-{i}.map");
            map::write_map(&dir.join(&file), grid)?;
            let pairs = table
                .pairs
                .iter()
                .map(|p| PairRecord { start: [p.start.x, p.start.y], goal: [p.goal.x, p.goal.y], optimal: p.optimal })
                .collect();
            let set = movers.get(i).filter(|m| !m.is_empty());
            let movers_file = match set {
                Some(m) => {
                    let f = format!("{file}.movers");
                    map::write_movers(&dir.join(&f), m)?;
                    Some(f)
                }
                None => None,
            };
            records.push(MapRecord {
                name: name.clone(),
                file,
                width: grid.width(),
                height: grid.height(),
                pairs,
                movers: movers_file,
                mover_count: set.map(|m| m.len()),
                mover_period: set.map(|m| m.period()),
            });
        }
        let record = TaskRecord { source: source.to_string(), maps: records, generate };
        let text = serde_json::to_string_pretty(&record).expect("task record serialises");
        map::movingai::write_atomic(&dir.join(TASK_FILE), text.as_bytes())?;
        Ok(())
    }

    /// Read the task of the run in `dir`: its source and maps with their pairs, checked
    /// (a map copy that is missing, changed size, or blocks a recorded pair is an error).
    pub fn read(dir: &Path) -> Result<(String, TaskMaps), AgentError> {
        Self::read_all(dir).map(|(source, maps, _)| (source, maps))
    }

    /// [`TaskRecord::read`] and the generate record, if the run trains on generated maps.
    pub fn read_all(dir: &Path) -> Result<(String, TaskMaps, Option<GenerateRecord>), AgentError> {
        Self::read_with_movers(dir).map(|(source, maps, generate, _)| (source, maps, generate))
    }

    /// [`TaskRecord::read_all`] and each map's movers, read from their copies in the run folder
    /// (empty when no map has movers, else one set per map).
    pub fn read_with_movers(dir: &Path) -> Result<(String, TaskMaps, Option<GenerateRecord>, Vec<Movers>), AgentError> {
        let path = dir.join(TASK_FILE);
        let file = path.display().to_string();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(AgentError::BadInput(format!(
                    "{}: the run folder has no {TASK_FILE} (it was made by an older gridnav or is not a run folder), so its task is unknown: start a new run",
                    dir.display()
                )))
            }
            Err(e) => return Err(AgentError::Io { file, error: e }),
        };
        let record: TaskRecord =
            serde_json::from_str(&text).map_err(|e| AgentError::BadInput(format!("{file}: not a task record: {e}")))?;
        let mut maps = Vec::new();
        let mut movers = Vec::new();
        for m in &record.maps {
            let grid = map::read_map(&dir.join(&m.file))?;
            movers.push(match &m.movers {
                Some(f) => map::read_movers(&dir.join(f), &grid)?,
                None => Movers::default(),
            });
            if (grid.width(), grid.height()) != (m.width, m.height) {
                return Err(AgentError::BadInput(format!(
                    "{file}: {} is {}x{} but the record says {}x{}",
                    m.file,
                    grid.width(),
                    grid.height(),
                    m.width,
                    m.height
                )));
            }
            let mut pairs = Vec::with_capacity(m.pairs.len());
            for p in &m.pairs {
                let (start, goal) = (Pos::new(p.start[0], p.start[1]), Pos::new(p.goal[0], p.goal[1]));
                crate::plan::check_query(&grid, start, goal).map_err(|e| AgentError::BadInput(format!("{file}: map {}: {e}", m.name)))?;
                pairs.push(Pair { start, goal, optimal: p.optimal });
            }
            if pairs.is_empty() {
                return Err(AgentError::BadInput(format!("{file}: map {} has no start/goal pair", m.name)));
            }
            maps.push((m.name.clone(), grid, PairTable { pairs }));
        }
        if maps.is_empty() {
            return Err(AgentError::BadInput(format!("{file}: the task has no map")));
        }
        if movers.iter().all(|m| m.is_empty()) {
            movers.clear();
        }
        Ok((record.source, maps, record.generate, movers))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_scores_rank_success_then_length_ratio() {
        let score = |success_rate: f64, length_ratio: f64| ValidationScore { success_rate, length_ratio };
        assert!(score(0.5, 1.3).at_least(&score(0.25, 1.0)));
        assert!(!score(0.25, 1.0).at_least(&score(0.5, 1.3)));
        assert!(score(0.5, 1.1).at_least(&score(0.5, 1.2)));
        assert!(!score(0.5, 1.2).at_least(&score(0.5, 1.1)));
        assert!(score(0.5, 1.1).at_least(&score(0.5, 1.1)), "ties: the later log wins");
        assert!(score(0.0, f64::NAN).at_least(&score(0.0, f64::NAN)));
        assert!(!score(0.0, f64::NAN).at_least(&score(0.1, 1.5)));
        let r = |success: bool, ratio: f64| EvalResult {
            success,
            collided: !success,
            timed_out: false,
            looped: false,
            path: Vec::new(),
            steps: 1,
            length: 1.0,
            optimal_length: 1.0,
            length_ratio: if success { ratio } else { f64::NAN },
            ret: 0.0,
            optimal_return: 0.0,
            return_regret: 0.0,
            optimum_reaches_goal: true,
            trace: Vec::new(),
        };
        let s = ValidationScore::of(&[r(true, 1.0), r(false, 0.0), r(true, 1.5), r(false, 0.0)]);
        assert_eq!((s.success_rate, s.length_ratio), (0.5, 1.25));
        assert!(ValidationScore::of(&[r(false, 0.0)]).length_ratio.is_nan());
    }

    #[test]
    fn validation_on_a_task_of_several_maps_starts_with_its_eval_query_and_takes_the_maps_in_turn() {
        let cfg = TrainConfig { validation_queries: 7, pair_distance_min: 3.0, pair_distance_max: 6.0, ..TrainConfig::default() };
        let range = crate::map::generate::MapRange { size_min: 12, size_max: 12, coverage_min: 0.2, coverage_max: 0.2 };
        let maps: TaskMaps = (0..2)
            .map(|i| {
                let grid = generate_in(&range, None, 40 + i).unwrap();
                let table = PairTable::in_range(&grid, cfg.pair_range(), i).unwrap().0;
                (format!("map-{i}"), grid, table)
            })
            .collect();
        let task = TrainTask::new(maps, &TrainConfig { exploring_starts: false, ..cfg.clone() }).unwrap();
        let v = Validation::on_task(&task, &cfg).unwrap();
        assert_eq!((v.maps.len(), v.references.len()), (7, 7));
        let (name, grid, pair) = &v.maps[0];
        assert_eq!((name.as_str(), grid, pair.start, pair.goal), ("map-0", &task.maps[0].1, task.eval_start, task.eval_goal));
        for (i, ((name, grid, pair), r)) in v.maps.iter().zip(&v.references).enumerate() {
            assert!((r.optimal_length - pair.optimal as f64).abs() < 1e-4, "query {i}: A* {} against {pair:?}", r.optimal_length);
            if i > 0 {
                assert_eq!((name.clone(), grid), (format!("map-{}#validation-{i}", i % 2), &task.maps[i % 2].1));
                assert!((3.0..=6.0).contains(&pair.optimal), "query {i}: {pair:?}");
            }
        }
        let goals: std::collections::BTreeSet<_> = v.maps.iter().map(|q| (q.2.start, q.2.goal)).collect();
        assert!(goals.len() >= 6, "the queries are distinct draws: {goals:?}");
    }

    #[test]
    fn generations_draw_their_pairs_within_the_curriculum_limit() {
        let mut cfg = TrainConfig { pairs_per_map: 32, pair_distance_min: 2.0, ..TrainConfig::default() };
        cfg.generate = GenerateConfig { count: 6, size_min: 16, size_max: 20, refresh: 100, ..GenerateConfig::default() };
        (cfg.generate.curriculum_distance, cfg.generate.curriculum_iterations) = (5.0, 300);
        cfg.validate().unwrap();
        let optima = |cfg: &TrainConfig, generation: u64| -> Vec<f64> {
            let g = Generation::new(cfg, generation).unwrap();
            g.maps.iter().flat_map(|(_, _, table)| table.pairs.iter().map(|p| p.optimal as f64)).collect()
        };
        // generation 0: every pair within [2, 5]; generation 2: within 5 + 2/3 (19 sqrt 2 - 5)
        let first = optima(&cfg, 0);
        assert_eq!(first.len(), 6 * 32);
        assert!(first.iter().all(|&d| (2.0..=5.0 + 1e-9).contains(&d)), "{first:?}");
        let limit = 5.0 + 2.0 / 3.0 * (19.0 * std::f64::consts::SQRT_2 - 5.0);
        let second = optima(&cfg, 2);
        assert!(second.iter().all(|&d| d >= 2.0 && d <= limit + 1e-9));
        assert!(second.iter().any(|&d| d > 10.0), "the limit widened: longest {:?}", second.iter().cloned().fold(0.0, f64::max));
        // after the ramp the pairs are those of the full range, as without a curriculum
        let after = optima(&cfg, 3);
        cfg.generate.curriculum_distance = 0.0;
        assert_eq!(after, optima(&cfg, 3));
    }
}
