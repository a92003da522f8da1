//! The training loop (DESIGN section 5), top to bottom in one function: act, step, store,
//! sample, learn, sync, log. It runs over a [`Backend`], so the GPU path (everything resident,
//! small counters read back at log intervals) and the native CPU path are the same loop.

use super::backend::{Backend, LearnerState};
use super::checkpoint::{self, CheckpointError, Tensor};
use super::config::TrainConfig;
use super::eval::{greedy_rollout, EvalResult, Query, Reference};
use super::priority::Priorities;
use super::replay::Ring;
pub use super::task::TrainTask;
use super::task::{Generation, Validation, ValidationScore};
use super::AgentError;
use crate::map::Grid;
use rand::SeedableRng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One row of metrics.csv (one per log interval).
#[derive(Clone, Debug, Serialize)]
pub struct MetricsRow {
    pub iteration: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub wall_s: f64,
    pub env_steps_per_s: f64,
    pub epsilon: f32,
    /// Training episodes finished in this interval and in total.
    pub episodes: u32,
    pub episodes_total: u64,
    pub success_rate: f64,
    pub mean_length: f64,
    pub mean_return: f64,
    pub mean_optimality_ratio: f64,
    pub loss: f64,
    pub mean_q: f64,
    /// The greedy policy's rollout on the evaluation query at this log.
    pub greedy_success: bool,
    pub greedy_length: f64,
    pub greedy_return: f64,
    pub greedy_return_regret: f64,
    /// With validation queries (generated maps, or several maps without movers; else absent,
    /// and metrics.csv has no such columns; [`Validation`]): their greedy rollouts at this log,
    /// the share reaching the goal and the mean length ratio (path / A*) over those that do (NaN
    /// with none).
    pub validation_success_rate: Option<f64>,
    pub validation_length_ratio: Option<f64>,
}

/// summary.json: the result of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Greedy evaluation at the end (one deterministic rollout: 0 or 1).
    pub success_rate: f64,
    pub mean_length: f64,
    pub optimal_length: f64,
    pub length_ratio: f64,
    #[serde(rename = "return")]
    pub ret: f64,
    pub optimal_return: f64,
    pub return_regret: f64,
    /// Whether the value-iteration optimum of this reward reaches the goal.
    pub optimum_reaches_goal: bool,
    pub wall_s: f64,
    pub env_steps: u64,
    pub updates: u64,
    pub iterations: u64,
    pub episodes: u64,
    /// First log at which the greedy path was reward-optimal (regret <= 0.01), if any (never
    /// with generated maps).
    pub time_to_optimal_s: Option<f64>,
    pub episodes_to_optimal: Option<u64>,
    pub env_steps_to_optimal: Option<u64>,
    pub stopped_early: bool,
    /// The log whose net the result above is (the best greedy return, or the best validation
    /// score with validation queries, with `keep_best`; else the last log).
    pub result_iteration: u64,
    pub device: String,
    pub adapter: String,
    pub model: String,
    pub preset: String,
    pub map: String,
    pub start: [u32; 2],
    pub goal: [u32; 2],
    pub seed: u64,
    /// With validation queries (else absent from summary.json): the validation score of the result
    /// net (success share, mean length ratio over successes) over `validation_queries` queries;
    /// the greedy fields above are its first query (the `map` named here).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_success_rate: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_length_ratio: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_queries: Option<usize>,
    /// The number of moving obstacles on the eval query's map (absent without): the greedy
    /// fields above are then scored against space-time A* and the space-time value iteration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub movers: Option<usize>,
    /// With generated maps: map generations swapped in by this process and the wall seconds those
    /// refreshes took (generation, pair tables, bank, upload).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refreshes: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refresh_s: Option<f64>,
    #[serde(skip)]
    pub greedy: Option<EvalResult>,
    #[serde(skip)]
    pub history: Vec<MetricsRow>,
}

/// The run folder: config.toml, task.json (and task/), metrics.csv, summary.json,
/// checkpoint.safetensors, resume.safetensors, path.png, curves.png. While a `RunDir` lives it
/// holds an exclusive lock on `.lock` in the folder, so two processes never write one run.
pub struct RunDir {
    pub dir: PathBuf,
    /// The locked `.lock` file (unlocked when this is dropped, see the `Drop` impl).
    lock: std::fs::File,
}

impl Drop for RunDir {
    /// Unlock explicitly rather than by closing: the lock belongs to the open file, which a
    /// child being spawned at that moment (the tests, a sweep) also holds between fork and exec,
    /// so closing our descriptor alone could leave the folder looking held for that moment.
    fn drop(&mut self) {
        let _ = self.lock.unlock();
    }
}

/// Where a resumed run picks up.
pub struct ResumePoint {
    pub learner: LearnerState,
    pub iteration: u64,
    pub updates: u64,
    pub episodes: u64,
    pub wall_s: f64,
}

/// Regret at or below which a greedy path counts as reward-optimal.
pub const OPTIMAL_REGRET: f64 = 0.01;

/// The files a run writes into its folder (what `--overwrite` removes).
pub const RUN_FILES: [&str; 9] = [
    "config.toml",
    "task.json",
    "metrics.csv",
    "summary.json",
    "checkpoint.safetensors",
    "resume.safetensors",
    "path.png",
    "curves.png",
    "task",
];

impl RunDir {
    /// Open the run folder `dir` (created if missing) and take its lock; a folder another
    /// process holds is [`AgentError::BadInput`] naming that process.
    pub fn create(dir: &Path) -> Result<RunDir, AgentError> {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let p = dir.join(".lock");
        let mut f = std::fs::OpenOptions::new().create(true).truncate(false).read(true).write(true).open(&p).map_err(|e| io_err(&p, e))?;
        match f.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&p).unwrap_or_default();
                let holder = holder.trim();
                return Err(AgentError::BadInput(format!(
                    "{} is in use by another gridnav process{}: wait for it to finish or choose another run folder",
                    dir.display(),
                    if holder.is_empty() { String::new() } else { format!(" ({holder})") }
                )));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io_err(&p, e)),
        }
        f.set_len(0).map_err(|e| io_err(&p, e))?;
        f.write_all(format!("pid {}", std::process::id()).as_bytes()).map_err(|e| io_err(&p, e))?;
        Ok(RunDir { dir: dir.to_path_buf(), lock: f })
    }

    /// The first run file the folder holds, if any (a folder with one holds a run).
    pub fn holds_run(&self) -> Option<&'static str> {
        RUN_FILES.into_iter().find(|f| self.path(f).exists())
    }

    /// Remove the files of the run the folder holds (for `--overwrite`); other files stay.
    pub fn clear(&self) -> Result<(), AgentError> {
        for f in RUN_FILES {
            let p = self.path(f);
            let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
            match r {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io_err(&p, e)),
                _ => {}
            }
        }
        Ok(())
    }

    /// The rows of metrics.csv up to and including iteration `upto` (a resumed run drops the
    /// rows logged after its checkpoint, which it will log again).
    /// `validation`: the run scores validation queries, so the file has those columns.
    pub fn read_metrics(&self, upto: u64, validation: bool) -> Result<Vec<MetricsRow>, AgentError> {
        let p = self.path("metrics.csv");
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_err(&p, e)),
        };
        let mut lines = text.lines();
        let header = lines.next().unwrap_or("");
        if header.trim_end() != csv_header(validation).trim_end() {
            return Err(AgentError::BadInput(format!("{}: the header is not the metrics header of this gridnav version", p.display())));
        }
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let row = parse_csv_row(line, validation)
                .ok_or_else(|| AgentError::BadInput(format!("{}:{}: not a metrics row", p.display(), i + 2)))?;
            if row.iteration <= upto {
                rows.push(row);
            }
        }
        Ok(rows)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Write checkpoint.safetensors: the main net `params` under PyTorch keys, atomically.
    pub fn write_net(&self, spec: &crate::nn::NetSpec, params: &[f32], meta: &BTreeMap<String, String>) -> Result<(), AgentError> {
        let mut m = meta.clone();
        m.insert("format".into(), "pt".into());
        checkpoint::write(&self.path("checkpoint.safetensors"), &checkpoint::named(spec, params, ""), &m)?;
        Ok(())
    }

    /// Write resume.safetensors (main and target nets, Adam moments, counters), atomically.
    pub fn write_resume(&self, spec: &crate::nn::NetSpec, s: &LearnerState, meta: &BTreeMap<String, String>) -> Result<(), AgentError> {
        let mut m = meta.clone();
        let mut all = checkpoint::named(spec, &s.main, "");
        all.extend(checkpoint::named(spec, &s.target, "target."));
        all.extend(checkpoint::named(spec, &s.adam_m, "adam_m."));
        all.extend(checkpoint::named(spec, &s.adam_v, "adam_v."));
        all.push(Tensor { name: "opt_steps".into(), shape: vec![1], data: vec![s.opt_steps as f32] });
        m.insert("opt_steps".into(), s.opt_steps.to_string());
        checkpoint::write(&self.path("resume.safetensors"), &all, &m)?;
        Ok(())
    }

    /// The net in checkpoint.safetensors and the iteration it was written at, if there is one.
    /// A corrupt file, or one holding NaN or Inf, is an error.
    pub fn read_net(&self, spec: &crate::nn::NetSpec) -> Result<Option<(Vec<f32>, u64)>, AgentError> {
        let p = self.path("checkpoint.safetensors");
        if !p.exists() {
            return Ok(None);
        }
        let (tensors, meta) = checkpoint::read(&p)?;
        let file = p.display().to_string();
        let it = metadata_number(&meta, "iteration", &file)?;
        Ok(Some((checkpoint::flat(spec, &tensors, "", &file)?, it as u64)))
    }

    /// Read resume.safetensors back. A run without one yet ([`CheckpointError::NoCheckpoint`]),
    /// a truncated or corrupt file and one holding NaN or Inf are errors.
    pub fn read_resume(&self, spec: &crate::nn::NetSpec) -> Result<ResumePoint, AgentError> {
        let p = self.path("resume.safetensors");
        let (tensors, meta) = match checkpoint::read(&p) {
            Err(CheckpointError::Io { error, .. }) if error.kind() == std::io::ErrorKind::NotFound => {
                return Err(CheckpointError::NoCheckpoint { dir: self.dir.display().to_string(), first_log: self.first_log() }.into());
            }
            other => other?,
        };
        let file = p.display().to_string();
        let num = |k: &str| metadata_number(&meta, k, &file);
        Ok(ResumePoint {
            learner: LearnerState {
                main: checkpoint::flat(spec, &tensors, "", &file)?,
                target: checkpoint::flat(spec, &tensors, "target.", &file)?,
                adam_m: checkpoint::flat(spec, &tensors, "adam_m.", &file)?,
                adam_v: checkpoint::flat(spec, &tensors, "adam_v.", &file)?,
                opt_steps: num("opt_steps")? as u32,
            },
            iteration: num("iteration")? as u64,
            updates: num("updates")? as u64,
            episodes: num("episodes")? as u64,
            wall_s: num("wall_s")?,
        })
    }

    /// The iteration of the first log of the run in this folder (from its config.toml), when
    /// the config can be read.
    fn first_log(&self) -> Option<u64> {
        let cfg = TrainConfig::from_toml(&self.path("config.toml")).ok()?;
        Some(cfg.log_every.min(cfg.iterations))
    }

    /// What a diverged run keeps: resume.safetensors when it loads back as a finite state
    /// written at `resume_at`, checkpoint.safetensors when it loads back as a finite net written
    /// at `net_at`; or that there is no good checkpoint.
    fn kept_after_divergence(&self, spec: &crate::nn::NetSpec, resume_at: Option<u64>, net_at: Option<u64>) -> String {
        let resume = resume_at.filter(|&at| matches!(self.read_resume(spec), Ok(r) if r.iteration == at));
        let net = net_at.filter(|&at| matches!(self.read_net(spec), Ok(Some((_, i))) if i == at));
        let (rp, np) = (self.path("resume.safetensors"), self.path("checkpoint.safetensors"));
        match (resume, net) {
            (Some(at), Some(r)) => {
                format!(
                    "; the last good checkpoint (iteration {at}) is kept in {}, the result net (iteration {r}) in {}",
                    rp.display(),
                    np.display()
                )
            }
            (Some(at), None) => format!("; the last good checkpoint (iteration {at}) is kept in {}", rp.display()),
            (None, Some(r)) => format!("; there is no good resume file, the result net (iteration {r}) is kept in {}", np.display()),
            (None, None) if resume_at.is_none() && net_at.is_none() => "; no checkpoint had been written yet".to_string(),
            (None, None) => "; there is no good checkpoint to go back to".to_string(),
        }
    }
}

/// A number in a checkpoint's metadata; a missing or malformed one is a mismatch.
fn metadata_number(meta: &BTreeMap<String, String>, key: &str, file: &str) -> Result<f64, AgentError> {
    let v = meta.get(key).and_then(|v| v.parse().ok());
    Ok(v.ok_or_else(|| CheckpointError::Mismatch { file: file.to_string(), msg: format!("metadata `{key}` is missing or not a number") })?)
}

fn io_err(p: &Path, e: std::io::Error) -> AgentError {
    AgentError::Io { file: p.display().to_string(), error: e }
}

/// The metrics.csv header; runs with validation queries add `validation_success_rate` and
/// `validation_length_ratio` (see [`MetricsRow`]).
fn csv_header(validation: bool) -> String {
    let base = "iteration,env_steps,updates,wall_s,env_steps_per_s,epsilon,episodes,episodes_total,success_rate,mean_length,mean_return,mean_optimality_ratio,loss,mean_q,greedy_success,greedy_length,greedy_return,greedy_return_regret";
    if validation {
        format!("{base},validation_success_rate,validation_length_ratio\n")
    } else {
        format!("{base}\n")
    }
}

/// A metrics.csv line back into its row (the inverse of [`csv_row`] up to its rounding).
fn parse_csv_row(line: &str, validation: bool) -> Option<MetricsRow> {
    let f: Vec<&str> = line.trim_end().split(',').collect();
    if f.len() != 18 + 2 * validation as usize {
        return None;
    }
    let num = |i: usize| f[i].parse::<f64>().ok();
    let int = |i: usize| f[i].parse::<u64>().ok();
    Some(MetricsRow {
        iteration: int(0)?,
        env_steps: int(1)?,
        updates: int(2)?,
        wall_s: num(3)?,
        env_steps_per_s: num(4)?,
        epsilon: num(5)? as f32,
        episodes: f[6].parse().ok()?,
        episodes_total: int(7)?,
        success_rate: num(8)?,
        mean_length: num(9)?,
        mean_return: num(10)?,
        mean_optimality_ratio: num(11)?,
        loss: num(12)?,
        mean_q: num(13)?,
        greedy_success: int(14)? == 1,
        greedy_length: num(15)?,
        greedy_return: num(16)?,
        greedy_return_regret: num(17)?,
        validation_success_rate: if validation { Some(num(18)?) } else { None },
        validation_length_ratio: if validation { Some(num(19)?) } else { None },
    })
}

fn csv_row(r: &MetricsRow) -> String {
    let validation = match (r.validation_success_rate, r.validation_length_ratio) {
        (Some(s), Some(l)) => format!(",{s:.4},{l:.5}"),
        _ => String::new(),
    };
    format!(
        "{},{},{},{:.3},{:.0},{:.4},{},{},{:.4},{:.3},{:.4},{:.5},{:.6},{:.4},{},{:.4},{:.4},{:.5}{validation}\n",
        r.iteration,
        r.env_steps,
        r.updates,
        r.wall_s,
        r.env_steps_per_s,
        r.epsilon,
        r.episodes,
        r.episodes_total,
        r.success_rate,
        r.mean_length,
        r.mean_return,
        r.mean_optimality_ratio,
        r.loss,
        r.mean_q,
        r.greedy_success as u8,
        r.greedy_length,
        r.greedy_return,
        r.greedy_return_regret
    )
}

/// Train `backend` under `cfg` on `task`. Writes the run folder when `run` is given (metrics and
/// a checkpoint at every log interval, the summary at the end) and calls `progress` with each
/// metrics row. NaN or Inf in the loss or the learner state stops training with
/// [`AgentError::Diverged`]; the checkpoint of the last healthy log stays on disk (a non-finite
/// net is never written) and the message names it only after reading it back.
pub fn train(
    cfg: &TrainConfig,
    task: &TrainTask,
    backend: &mut dyn Backend,
    run: Option<&RunDir>,
    resume: Option<ResumePoint>,
    progress: &mut dyn FnMut(&MetricsRow),
) -> Result<Summary, AgentError> {
    cfg.validate()?;
    let spec = cfg.net_spec();
    // validation queries, if the run has them, rank the nets (the first is the eval query)
    let validation = Validation::of_run(cfg, task)?;
    let (map_name, grid, start, goal) = match &validation {
        Some(v) => (&v.maps[0].0, &v.maps[0].1, v.maps[0].2.start, v.maps[0].2.goal),
        None => (&task.maps[task.eval_map].0, &task.maps[task.eval_map].1, task.eval_start, task.eval_goal),
    };
    let none = crate::map::Movers::default();
    let eval_movers = if validation.is_some() { &none } else { task.movers_of(task.eval_map).unwrap_or(&none) };
    let query = Query::new(grid, start, goal, cfg).with_movers(eval_movers);
    let reference = match &validation {
        Some(v) => v.references[0].clone(),
        None => Reference::new(&query)?,
    };
    if cfg.exact_targets {
        check_exact_targets(task)?;
        backend.set_exact_targets(super::eval::exact_targets(&query, &reference))?;
    }
    // the greedy rollout on the eval query and the validation score
    let evaluate = |params: &[f32]| -> Result<(EvalResult, Option<ValidationScore>), AgentError> {
        match &validation {
            None => Ok((greedy_rollout(&spec, params, &query, &reference, false)?, None)),
            Some(v) => {
                let mut results = v.rollouts(&spec, params, cfg)?;
                let score = ValidationScore::of(&results);
                Ok((results.swap_remove(0), Some(score)))
            }
        }
    };
    let ring = Ring {
        envs: cfg.envs,
        rows: cfg.ring_rows(),
        window: cfg.window,
        n_step: cfg.n_step,
        patch: cfg.patch as usize,
        visits: cfg.visits as usize,
        route: cfg.route,
    };
    let (device, adapter) = backend.device();

    let (mut first_it, mut updates, mut episodes_total, mut wall_before) = (0u64, 0u64, 0u64, 0.0f64);
    if let Some(r) = resume {
        if let Some(what) = non_finite(&r.learner) {
            return Err(AgentError::Invalid(format!("the resume point is not usable: {what}")));
        }
        backend.load_learner_state(&r.learner)?;
        (first_it, updates, episodes_total, wall_before) = (r.iteration, r.updates, r.episodes, r.wall_s);
    }
    // a resumed run keeps the rows up to its checkpoint (curves and counters see the whole run)
    let mut history = match run {
        Some(rd) if first_it > 0 => rd.read_metrics(first_it, validation.is_some())?,
        _ => Vec::new(),
    };
    let mut metrics = match run {
        Some(rd) => {
            let p = rd.path("metrics.csv");
            let text: String = std::iter::once(csv_header(validation.is_some())).chain(history.iter().map(csv_row)).collect();
            crate::map::movingai::write_atomic(&p, text.as_bytes())?;
            let f = std::fs::OpenOptions::new().append(true).open(&p).map_err(|e| io_err(&p, e))?;
            Some((p, f))
        }
        None => None,
    };
    // host-side replay draws: seeded from the run seed and the first iteration
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ first_it.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let t0 = Instant::now();
    let mut steps_this_run = 0u64; // ring steps since this (re)start: what the ring holds
    let (mut optimal_streak, mut first_optimal, mut stopped_early) = (0u32, None, false);
    for row in &history {
        if !cfg.generated() && row.greedy_return_regret <= OPTIMAL_REGRET {
            optimal_streak += 1;
            first_optimal.get_or_insert((row.wall_s, row.episodes_total, row.env_steps));
        } else {
            optimal_streak = 0;
        }
    }
    // the result: (greedy rollout, validation score, iteration) of the best net so far
    // (keep_best: the best greedy return, or with validation queries the best validation score) or
    // the last
    let mut result: Option<(EvalResult, Option<ValidationScore>, u64)> = None;
    if let (Some(rd), true) = (run, first_it > 0 && cfg.keep_best) {
        if let Some((params, at)) = rd.read_net(&spec)? {
            let (g, score) = evaluate(&params)?;
            result = Some((g, score, at));
        }
    }
    let mut last_checkpoint: Option<u64> = (first_it > 0).then_some(first_it);
    let env_cfg = cfg.env_config();
    // prioritised replay: the ring's priorities (a resumed run starts from an empty ring, so
    // from fresh ones) and the slots of the last update, whose losses come one update later
    let mut priorities = (cfg.priority_alpha > 0.0).then(|| Priorities::new(ring.rows * ring.envs, cfg.priority_alpha, cfg.priority_eps));
    let mut previous_slots: Option<Vec<u32>> = None;
    let (mut refreshes, mut refresh_s) = (0u64, 0.0f64);
    let mut it = first_it;
    while it < cfg.iterations {
        // 0. generated maps: generation it / refresh replaces the bank every `refresh` iterations
        // (a resumed run starts on the generation of its checkpoint)
        if cfg.generated() && cfg.generate.refresh > 0 && it > first_it && it % cfg.generate.refresh == 0 {
            let t = Instant::now();
            let generation = Generation::new(cfg, cfg.generation_at(it))?;
            backend.replace_bank(generation.bank(&env_cfg)?)?;
            refreshes += 1;
            refresh_s += t.elapsed().as_secs_f64();
        }
        // 1. act (main net, eval mode, epsilon-greedy)  2. step + store into the replay ring
        backend.act(cfg.epsilon(it))?;
        backend.step()?;
        steps_this_run += 1;
        it += 1;
        if let Some(p) = priorities.as_mut() {
            p.advance(&ring, steps_this_run);
        }

        // 3. learn: the host draws B valid ring slots (uniform, or by priority with importance
        // weights), the device gathers and updates; the priorities of the update before take
        // its per-sample losses
        if steps_this_run >= cfg.learning_starts && it % cfg.train_every == 0 {
            backend.set_lr(cfg.lr_at(it));
            for _ in 0..cfg.updates {
                let (slots, weight) = match priorities.as_ref() {
                    Some(p) => p
                        .draw_weighted(&mut rng, cfg.batch, ring.valid_count(steps_this_run), cfg.priority_beta_at(it))
                        .expect("drawable slots once learning starts"),
                    None => (ring.draw(&mut rng, steps_this_run, cfg.batch), Vec::new()),
                };
                let relabel = ring.draw_relabel(&mut rng, steps_this_run, &slots, cfg.her_fraction, cfg.her_horizon);
                backend.learn(&slots, &relabel, &weight)?;
                if let Some(p) = priorities.as_mut() {
                    if let (Some(losses), Some(drawn)) = (backend.previous_losses()?, previous_slots.take()) {
                        p.update(&drawn, &losses, cfg.update_config().loss);
                    }
                    previous_slots = Some(slots);
                }
                updates += 1;
                // 4. target sync (hard every K updates, or Polyak after every update)
                if cfg.tau > 0.0 {
                    backend.sync_target(Some(cfg.tau))?;
                } else if updates % cfg.target_sync == 0 {
                    backend.sync_target(None)?;
                }
            }
        }

        // 5. log: the only readbacks; greedy evaluation, metrics row, checkpoint
        if it % cfg.log_every == 0 || it == cfg.iterations {
            let counters = backend.read_log()?;
            let learner = backend.learner_state()?;
            if let Some(what) = unhealthy(counters.loss, counters.updates, &learner) {
                let kept = match run {
                    Some(rd) => rd.kept_after_divergence(&spec, last_checkpoint, result.as_ref().map(|r| r.2)),
                    None => String::new(),
                };
                return Err(AgentError::Diverged { iteration: it, what, kept });
            }
            let (greedy, score) = evaluate(&learner.main)?;
            episodes_total += counters.episodes.episodes as u64;
            let wall_s = wall_before + t0.elapsed().as_secs_f64();
            let row = MetricsRow {
                iteration: it,
                env_steps: it * cfg.envs as u64,
                updates,
                wall_s,
                env_steps_per_s: (steps_this_run * cfg.envs as u64) as f64 / t0.elapsed().as_secs_f64().max(1e-9),
                epsilon: cfg.epsilon(it),
                episodes: counters.episodes.episodes,
                episodes_total,
                success_rate: counters.episodes.success_rate,
                mean_length: counters.episodes.mean_length,
                mean_return: counters.episodes.mean_return,
                mean_optimality_ratio: counters.episodes.mean_optimality_ratio,
                loss: counters.loss,
                mean_q: counters.mean_q,
                greedy_success: greedy.success,
                greedy_length: if greedy.success { greedy.length } else { f64::NAN },
                greedy_return: greedy.ret,
                greedy_return_regret: greedy.return_regret,
                validation_success_rate: score.map(|s| s.success_rate),
                validation_length_ratio: score.map(|s| s.length_ratio),
            };
            // (the time to an optimal greedy path is a single-query measure)
            if !cfg.generated() && greedy.return_regret <= OPTIMAL_REGRET {
                optimal_streak += 1;
                first_optimal.get_or_insert((wall_s, episodes_total, it * cfg.envs as u64));
            } else {
                optimal_streak = 0;
            }
            let is_result = !cfg.keep_best
                || result.as_ref().is_none_or(|(best, best_score, _)| match (&score, best_score) {
                    (Some(s), Some(b)) => s.at_least(b),
                    _ => greedy.ret >= best.ret,
                });
            if let (Some(rd), Some((p, f))) = (run, metrics.as_mut()) {
                f.write_all(csv_row(&row).as_bytes()).map_err(|e| io_err(p, e))?;
                let meta = BTreeMap::from([
                    ("iteration".to_string(), it.to_string()),
                    ("updates".to_string(), updates.to_string()),
                    ("episodes".to_string(), episodes_total.to_string()),
                    ("wall_s".to_string(), wall_s.to_string()),
                    ("model".to_string(), format!("{:?}", cfg.model).to_lowercase()),
                    ("preset".to_string(), cfg.preset.name().to_string()),
                    ("window".to_string(), cfg.window.to_string()),
                    ("patch".to_string(), cfg.patch.to_string()),
                    ("visits".to_string(), cfg.visits.to_string()),
                    ("route".to_string(), cfg.route.to_string()),
                ]);
                rd.write_resume(&spec, &learner, &meta)?;
                if is_result {
                    rd.write_net(&spec, &learner.main, &meta)?;
                }
                last_checkpoint = Some(it);
            }
            progress(&row);
            history.push(row);
            if is_result {
                result = Some((greedy, score, it));
            }
            // early stop on the eval query (not with generated maps: it is one of many queries)
            if !cfg.generated() && cfg.stop_after_optimal > 0 && optimal_streak >= cfg.stop_after_optimal {
                stopped_early = it < cfg.iterations;
                break;
            }
        }
    }
    let (greedy, score, result_iteration) = result.ok_or_else(|| AgentError::Invalid("no log interval was reached".into()))?;
    let wall_s = wall_before + t0.elapsed().as_secs_f64();
    let summary = Summary {
        success_rate: greedy.success as u8 as f64,
        mean_length: if greedy.success { greedy.length } else { f64::NAN },
        optimal_length: reference.optimal_length,
        length_ratio: greedy.length_ratio,
        ret: greedy.ret,
        optimal_return: reference.optimal_return,
        return_regret: greedy.return_regret,
        optimum_reaches_goal: reference.optimum_reaches_goal,
        wall_s,
        env_steps: it * cfg.envs as u64,
        updates,
        iterations: it,
        episodes: episodes_total,
        time_to_optimal_s: first_optimal.map(|f| f.0),
        episodes_to_optimal: first_optimal.map(|f| f.1),
        env_steps_to_optimal: first_optimal.map(|f| f.2),
        stopped_early,
        result_iteration,
        device,
        adapter,
        model: format!("{:?}", cfg.model).to_lowercase(),
        preset: cfg.preset.name().to_string(),
        map: map_name.clone(),
        start: [start.x, start.y],
        goal: [goal.x, goal.y],
        seed: cfg.seed,
        validation_success_rate: score.map(|s| s.success_rate),
        validation_length_ratio: score.map(|s| s.length_ratio),
        validation_queries: validation.as_ref().map(|v| v.maps.len()),
        movers: query.movers.map(|m| m.len()),
        refreshes: cfg.generated().then_some(refreshes),
        refresh_s: cfg.generated().then_some(refresh_s),
        greedy: Some(greedy),
        history,
    };
    if let Some(rd) = run {
        let p = rd.path("summary.json");
        let text = serde_json::to_string_pretty(&summary).unwrap();
        crate::map::movingai::write_atomic(&p, text.as_bytes())?;
    }
    Ok(summary)
}

/// Whether `exact_targets` can train on `task`: one map with one goal and no movers (the exact
/// Q* is that goal's). The device is the backend's to check ([`Backend::set_exact_targets`]).
pub fn check_exact_targets(task: &TrainTask) -> Result<(), AgentError> {
    let goal = task.eval_goal;
    if task.maps.len() != 1 || task.movers.iter().any(|m| !m.is_empty()) || task.maps[0].2.pairs.iter().any(|p| p.goal != goal) {
        return Err(AgentError::BadInput(
            "exact_targets = true needs a task of one map with one goal and no movers (the exact Q* is that goal's)".into(),
        ));
    }
    Ok(())
}

/// The step limit the env uses on this map.
pub fn effective_limit(cfg: &TrainConfig, grid: &Grid) -> u32 {
    super::eval::step_limit_on(cfg.step_limit, grid)
}

/// Why a learner is unhealthy: NaN/Inf in the loss or in its state.
fn unhealthy(loss: f64, updates: u64, s: &LearnerState) -> Option<String> {
    if updates > 0 && !loss.is_finite() {
        return Some(format!("the loss is {loss}"));
    }
    non_finite(s)
}

/// The first NaN/Inf in a learner state (main and target nets, Adam moments), named.
fn non_finite(s: &LearnerState) -> Option<String> {
    let parts =
        [("parameter", &s.main), ("target-net parameter", &s.target), ("Adam first moment", &s.adam_m), ("Adam second moment", &s.adam_v)];
    parts.into_iter().find_map(|(what, v)| v.iter().position(|x| !x.is_finite()).map(|i| format!("{what} {i} is {}", v[i])))
}
