//! `gridnav compare`: A*, ACO, DDQN (mlp) and GRU-DDQN on every map with K seeds, the
//! value-iteration optimum of the preset's reward as the reference row; writes results.md,
//! results.csv, paths-<map>.png and convergence-<map>.png (the paper's Tables 1-4, Figs. 6-9).
//!
//! A map with moving obstacles (a `<map>.movers` sidecar; the learners train among them) gets
//! the rows of the paper's second experiment instead ([`run_dynamic_planners`]): space-time
//! value iteration (the reward optimum, reference of the regret), space-time A* (the shortest
//! collision-free path, reference of the length ratio), A* and ACO replanning every step on what
//! the scan sees, and the static A* path executed ignoring the movers; the tables get a
//! `collisions` column, and q-<map>.png, reward-<map>.png, loss-<map>.png draw the learners'
//! training curves (the paper's Figs. 11-13). A map without movers gives what it gave before.
//!
//! The learner runs are a sweep (DIR/sweep.toml: maps x {mlp, gru} x seeds, `compare = true`),
//! planned into DIR, run here `--jobs` at a time or as a Slurm job array (`--slurm`), and
//! collected by [`write_sweep_results`]: per map the planners ([`run_planners`]: value
//! iteration, A*, ACO), the learners' runs, the table ([`results`]) and the figures
//! ([`figures`]); the [`verdict`] at the end.

mod figures;
pub mod results;
mod verdict;

use super::input::glob_maps;
use super::sweep::collect::{self, Finished, Options};
use super::sweep::spec::{compare_query, scen_of, Sweep, Task};
use super::sweep::SlurmArgs;
use anyhow::{anyhow, bail, Result};
use clap::Args;
use gridnav::agent::checkpoint;
use gridnav::agent::eval::{greedy_rollout, EvalResult, Query, Reference};
use gridnav::agent::task::fits_movers;
use gridnav::env::Collision;
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::{self, Move, Pos, Preset};
use gridnav::plan::aco::{self, AcoParams};
use gridnav::plan::replan::{self, Planner, ReplanConfig};
use gridnav::plan::spacetime::{self, SpaceTimeConfig, SpaceTimeModel};
use gridnav::plan::AStar;
use results::{num, Algo, MapResults, ResultRow};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct CompareArgs {
    /// Reward preset the learners train on and the regret is measured against.
    #[arg(long, default_value = "clearance")]
    pub preset: gridnav::map::Preset,
    /// Maps (glob in the file name; default: the shipped paper maps maps/paper-*.map, or with
    /// --preset dynamic or paper-3d the shipped rooms with movers maps/dynamic-room-*.map). Each
    /// needs its `<map>.scen`; row 0 is the query. A map's `<map>.movers` sidecar, when it has
    /// one, puts its movers in the learners' env and the rows of the moving-obstacle comparison
    /// in its table.
    #[arg(long)]
    pub maps: Option<String>,
    /// Seeds per learner and for ACO.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Smoke run: 1 seed and small training budgets (under 3 minutes on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Training iterations per learner run (default: 20000, or 1500 with --quick; over --config's).
    #[arg(long)]
    pub iterations: Option<u64>,
    /// A TOML config both learners start from (the sweep's `base`, e.g. configs/acceptance-gru.toml:
    /// its GRU fields shape GRU-DDQN, the mlp ignores them); the preset, model, iterations and
    /// seeds are the comparison's own. Default: the `gridnav train` defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Device for the learners (a comma-separated list takes the first that opens).
    #[arg(long, value_enum, value_delimiter = ',', env = "GRIDNAV_DEVICE", default_value = "auto")]
    pub device: Vec<DeviceKind>,
    /// Output folder: the sweep folder of the learner runs and the tables. Runs finished there
    /// by an earlier compare of the same settings are kept, not trained again.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object per (map, algorithm).
    #[arg(long)]
    pub json: bool,
    /// Learner runs at the same time on this machine (each with cores / jobs threads).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub jobs: u32,
    /// Threads per learner run (default: the cores divided by --jobs, at least 1).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Do not train here: write DIR/sweep.sbatch, a Slurm job array of the learner runs (with
    /// the Slurm flags below), print or --submit it; `gridnav sweep collect DIR` writes the tables.
    #[arg(long)]
    pub slurm: bool,
    #[command(flatten)]
    pub slurm_args: SlurmArgs,
}

pub fn run(args: CompareArgs) -> Result<()> {
    let t_all = Instant::now();
    let paths = glob_maps(args.maps.as_deref().unwrap_or(default_maps(args.preset)))?;
    let seeds = if args.quick { 1 } else { args.seeds.max(1) };
    let iterations = args.iterations.unwrap_or(if args.quick { 1500 } else { 20000 });
    if !args.slurm && args.slurm_args != SlurmArgs::default() {
        bail!(super::input::bad("the Slurm flags (--partition, --time, --cpus-per-task, ...) need --slurm"));
    }
    std::fs::create_dir_all(&args.out).map_err(|e| anyhow!("{}: {e}", args.out.display()))?;
    // on Slurm the compute nodes open their own device; here it is resolved once for all runs
    let device = if args.slurm {
        args.device.iter().map(|d| d.name()).collect::<Vec<_>>().join(",")
    } else {
        resolve_device(&args.device, 2 * seeds as usize * paths.len())?.name().to_string()
    };
    let mut maps = Vec::new();
    for p in &paths {
        let abs = std::path::absolute(p).map_err(|e| anyhow!("{}: {e}", p.display()))?;
        maps.push(toml::Value::String(abs.display().to_string()));
    }
    let base = match &args.config {
        Some(c) => {
            let abs = std::path::absolute(c).map_err(|e| anyhow!("{}: {e}", c.display()))?;
            format!("base = {}\n", toml::Value::String(abs.display().to_string()))
        }
        None => String::new(),
    };
    let sweep_file = format!(
        "# written by `gridnav compare`: its learner runs as a sweep\ncompare = true\ndevice = \"{device}\"\nrow = 0\n{base}\n[config]\npreset = \"{}\"\niterations = {iterations}\n\n[axes]\nmaps = {}\nmodel = [\"mlp\", \"gru\"]\nseeds = {seeds}\n",
        args.preset,
        toml::Value::Array(maps)
    );
    let sweep_path = args.out.join("sweep.toml");
    map::movingai::write_atomic(&sweep_path, sweep_file.as_bytes())?;
    let sweep = Sweep::from_file(&sweep_path)?;
    check_movers(&sweep.expand()?)?;
    let tasks = super::sweep::plan(&sweep, &args.out)?;
    if args.slurm {
        return super::sweep::slurm_submit(&args.out, &args.slurm_args);
    }
    let threads = args.threads.map_or_else(|| super::sweep::threads_per_task(args.jobs as usize), |t| t as usize);
    super::sweep::run_tasks(&args.out, &tasks, None, args.jobs as usize, threads)?;
    collect::collect(&args.out, &Options { allow_missing: false, json: args.json, total_wall_s: Some(t_all.elapsed().as_secs_f64()) })
}

/// The maps compared without `--maps`: the rooms with movers for the presets of the moving-obstacle
/// experiment, else the paper's static maps.
fn default_maps(preset: Preset) -> &'static str {
    match preset {
        Preset::Dynamic | Preset::Paper3d => "maps/dynamic-room-*.map",
        _ => "maps/paper-*.map",
    }
}

/// Refuse, before any training, a map whose query the env cannot play among its movers (a mover
/// on the start at step 0, or no collision-free path within the step limit).
fn check_movers(tasks: &[Task]) -> Result<()> {
    let mut checked: Vec<&str> = Vec::new();
    for t in tasks {
        let Some(path) = t.map.as_deref() else { continue };
        if checked.contains(&path) {
            continue;
        }
        checked.push(path);
        let (grid, start, goal) = compare_query(Path::new(path), t.row)?;
        if let (_, Some(movers)) = map::movers_for(Path::new(path))? {
            fits_movers(&grid, &movers, start, goal, &t.config).map_err(|e| {
                anyhow!(super::input::bad(format!(
                    "{path}: the query {start} -> {goal} (row {} of its .scen) among its {} movers: {e}",
                    t.row,
                    movers.len()
                )))
            })?;
        }
    }
    Ok(())
}

/// Resolve `--device` once for all `runs` learner runs and say the choice once on stderr
/// (`auto` says it in `gpu::resolve`); the runs then open the resolved kind, which prints nothing.
fn resolve_device(devices: &[DeviceKind], runs: usize) -> Result<DeviceKind> {
    let selected = super::input::resolve_device(devices)?;
    let kind = match &selected {
        gpu::Selected::Cpu => DeviceKind::Cpu,
        gpu::Selected::Wgpu(ctx) if ctx.summary().hardware => DeviceKind::Gpu,
        gpu::Selected::Wgpu(_) => DeviceKind::Software,
    };
    if devices != [DeviceKind::Auto] {
        let what = match &selected {
            gpu::Selected::Cpu => "the native CPU backend".to_string(),
            gpu::Selected::Wgpu(ctx) => ctx.describe(),
        };
        eprintln!("device {}: {what} for all {runs} learner runs", kind.name());
    }
    Ok(kind)
}

/// The comparison's results.md, results.csv and figures from the finished learner runs of its
/// sweep in `dir`: per map (in task order) the reference and planner rows, computed here, and
/// the learners' rows from their runs (seeds in task order).
pub fn write_sweep_results(dir: &Path, tasks: &[Task], runs: &[Finished], opts: &Options) -> Result<()> {
    let first = tasks.first().ok_or_else(|| anyhow!("{}: the sweep has no task", dir.display()))?;
    let (preset, iterations) = (first.config.preset, first.config.iterations);
    let mut seeds: Vec<u64> = Vec::new();
    let mut maps: Vec<&Task> = Vec::new();
    for t in tasks {
        if !seeds.contains(&t.config.seed) {
            seeds.push(t.config.seed);
        }
        if !maps.iter().any(|m| m.map_name == t.map_name) {
            maps.push(t);
        }
    }
    let gru = tasks.iter().find(|t| t.config.model == gridnav::nn::Model::Gru).map_or(&first.config, |t| &t.config);
    let mut md = format!(
        "# gridnav compare: preset `{preset}`, {} seed(s), {iterations} training iterations per learner run (GRU-DDQN: {} x {} GRU over n = {}; batch {})\n\n",
        seeds.len(),
        gru.layers,
        gru.hidden,
        gru.window,
        gru.batch
    );
    let mut all_rows: Vec<Vec<ResultRow>> = Vec::new();
    let (mut static_rows, mut dynamic_rows): (Vec<Vec<ResultRow>>, Vec<Vec<ResultRow>>) = (Vec::new(), Vec::new());
    for t in maps {
        let path = PathBuf::from(t.map.as_deref().ok_or_else(|| anyhow!("task {}: a compare sweep names its maps", t.index))?);
        let (grid, start, goal) = compare_query(&path, t.row)?;
        let (_, movers) = map::movers_for(&path)?;
        let movers = movers.filter(|m| !m.is_empty());
        // value iteration, solved once here for the config's collision rule: the reward optimum
        // is both the reference row and the yardstick of the learners' regret (among movers the
        // space-time references, as the runs themselves were scored)
        let time = Instant::now();
        let query = Query::new(&grid, start, goal, &t.config);
        let reference = match &movers {
            Some(m) => Reference::new(&query.with_movers(m))?,
            None => Reference::new(&query)?,
        };
        let vi_time = time.elapsed().as_secs_f64();
        let limit = query.effective_limit();
        let mut res = MapResults::new(t.map_name.clone(), grid, movers, start, goal, reference);
        let mut note = String::new();
        if res.movers.is_some() {
            let collided = spacetime_optimum_collides(&res, &t.config, limit)?;
            record_value_iteration(&mut res, Algo::SpaceTimeValueIteration, vi_time, Some(collided));
            run_dynamic_planners(&mut res, &seeds, limit)?;
            note = blind_note(&res, &path, t.row)?;
        } else {
            record_value_iteration(&mut res, Algo::ValueIteration, vi_time, None);
            run_planners(&mut res, &seeds)?;
        }
        for algo in [Algo::Ddqn, Algo::GruDdqn] {
            let mine: Vec<&Finished> =
                runs.iter().filter(|r| r.task.map_name == t.map_name && Algo::of_model(r.task.config.model) == algo).collect();
            let mut s = collect::samples(&mine);
            if res.movers.is_some() {
                // per seed: its greedy path's collision and its training curves
                for (i, r) in mine.iter().enumerate() {
                    let run = r.task.run_dir(dir);
                    let rollout = greedy(&run, &r.task.config, &res)?;
                    if let (Some(e), Some(want)) = (&rollout, r.summary.return_regret) {
                        // the rollout here should be the one the run scored (same net, map and
                        // movers; the forward here runs on the CPU, a GPU run's may break a tie
                        // of Q-values the other way)
                        if (e.return_regret - want).abs() > 1e-6 * want.abs().max(1.0) {
                            eprintln!(
                                "warning: {}: its result net's greedy rollout scores return regret {} here but {} in its \
                                 summary.json; the collisions column uses the rollout here (did the map or its movers change?)",
                                run.display(),
                                e.return_regret,
                                want
                            );
                        }
                    }
                    s.collision.push(rollout.as_ref().map_or(f64::NAN, |e| e.collided as u8 as f64));
                    if i == 0 {
                        s.path = rollout.map(|e| e.path);
                    }
                    s.logs.push(collect::read_logs(&run)?);
                }
            } else if let Some(r) = mine.first() {
                s.path = greedy(&r.task.run_dir(dir), &r.task.config, &res)?.map(|e| e.path);
            }
            *res.get_mut(algo) = s;
        }
        let rows = res.rows(preset.name());
        md.push_str(&map_section(&res, &rows));
        md.push_str(&note);
        if opts.json {
            for r in &rows {
                println!("{}", r.json());
            }
        }
        figures::write_map_figures(dir, &res)?;
        if res.movers.is_some() {
            figures::write_training_figures(dir, &res)?;
            dynamic_rows.push(rows.clone());
        } else {
            static_rows.push(rows.clone());
        }
        all_rows.push(rows);
    }
    if !static_rows.is_empty() {
        md.push_str(&verdict::verdict(&static_rows, preset));
    }
    if !dynamic_rows.is_empty() {
        md.push_str(&verdict::dynamic_verdict(&dynamic_rows, preset, !static_rows.is_empty()));
    }
    match opts.total_wall_s {
        Some(t) => md.push_str(&format!("\nTotal wall time {t:.1} s.\n")),
        None => md.push_str(&format!(
            "\nTraining wall time summed over the {} learner run(s): {:.1} s.\n",
            runs.len(),
            runs.iter().map(|r| r.summary.wall_s).sum::<f64>()
        )),
    }
    let csv = results::csv(&all_rows.concat());
    map::movingai::write_atomic(&dir.join("results.md"), md.as_bytes())?;
    map::movingai::write_atomic(&dir.join("results.csv"), csv.as_bytes())?;
    if !opts.json {
        println!("{md}");
        let training = if all_rows.iter().any(|r| r.iter().any(|r| r.collision_rate.is_some())) {
            ", q-*.png, reward-*.png, loss-*.png (maps with movers)"
        } else {
            ""
        };
        println!("wrote {}/results.md, results.csv, paths-*.png, convergence-*.png{training}", dir.display());
    }
    Ok(())
}

/// The greedy rollout of the run's result net (checkpoint.safetensors) on the map's query (among
/// its movers, if any), as the run itself scored it; `None` without a checkpoint.
fn greedy(run: &Path, cfg: &gridnav::agent::TrainConfig, res: &MapResults) -> Result<Option<EvalResult>> {
    let p = run.join("checkpoint.safetensors");
    if !p.exists() {
        return Ok(None);
    }
    let spec = cfg.net_spec();
    let (tensors, _) = checkpoint::read(&p)?;
    let params = checkpoint::flat(&spec, &tensors, "", &p.display().to_string())?;
    let q = Query::new(&res.grid, res.start, res.goal, cfg);
    let q = match &res.movers {
        Some(m) => q.with_movers(m),
        None => q,
    };
    Ok(Some(greedy_rollout(&spec, &params, &q, &res.reference, false)?))
}

/// The reference row (`algo`: value iteration, or the space-time one among movers): the reward
/// optimum's rollout, regret 0 by definition.
/// `collided`: among movers, whether the optimum's rollout collides.
fn record_value_iteration(res: &mut MapResults, algo: Algo, time_s: f64, collided: Option<bool>) {
    let r = &res.reference;
    let (reached, length, ratio) = (r.optimum_reaches_goal, r.optimum_length, r.optimum_length / r.optimal_length);
    let path = r.optimum_path.clone();
    let s = res.get_mut(algo);
    s.length.push(if reached { length } else { f64::NAN });
    s.ratio.push(if reached { ratio } else { f64::NAN });
    s.regret.push(0.0);
    s.time_s.push(time_s);
    s.success.push(reached as u8 as f64);
    if let Some(hit) = collided {
        s.collision.push(hit as u8 as f64);
    }
    s.path = Some(path);
}

/// Whether the space-time reward optimum's greedy rollout (the reference's, solved again here
/// for its collision flag, which the reference does not keep) collides.
fn spacetime_optimum_collides(res: &MapResults, cfg: &gridnav::agent::TrainConfig, limit: u32) -> Result<bool> {
    let movers = res.movers.as_ref().expect("a map with movers");
    let model = SpaceTimeModel::new(&res.grid, movers, res.goal, cfg.preset.params(), cfg.collision == Collision::End, false);
    let values = spacetime::solve(&model)?;
    Ok(values.rollout(&model, res.start, limit as usize).collided)
}

/// A* (once: it is deterministic) and ACO (one run per seed).
fn run_planners(res: &mut MapResults, seeds: &[u64]) -> Result<()> {
    let (grid, start, goal, optimal) = (res.grid.clone(), res.start, res.goal, res.reference.optimal_length);
    let t = Instant::now();
    let a = AStar::new().search(&grid, start, goal, false);
    let s = res.get_mut(Algo::Astar);
    s.time_s.push(t.elapsed().as_secs_f64());
    s.length.push(a.length.unwrap_or(f64::NAN));
    s.ratio.push(a.length.map_or(f64::NAN, |l| l / optimal));
    s.success.push(a.length.is_some() as u8 as f64);
    s.path = a.path;

    for (i, &seed) in seeds.iter().enumerate() {
        let t = Instant::now();
        let r = aco::plan(&grid, start, goal, &AcoParams::default(), seed)?;
        let s = res.get_mut(Algo::Aco);
        s.time_s.push(t.elapsed().as_secs_f64());
        s.length.push(r.length.unwrap_or(f64::NAN));
        s.ratio.push(r.length.map_or(f64::NAN, |l| l / optimal));
        s.success.push(r.length.is_some() as u8 as f64);
        if i == 0 {
            s.path = r.path;
        }
    }
    Ok(())
}

/// One map's results.md section: a heading with the query and reference numbers, the table.
fn map_section(res: &MapResults, rows: &[ResultRow]) -> String {
    let r = &res.reference;
    let (movers, astar, v) = match &res.movers {
        Some(m) => (format!(", {} movers of joint period {}", m.len(), m.period()), "space-time A*", "V*(start, t = 0)"),
        None => (String::new(), "A*", "V*(start)"),
    };
    format!(
        "## {} ({}x{}{movers}, start ({}, {}), goal ({}, {}), {astar} {}, {v} {}{})\n\n{}\n",
        res.name,
        res.grid.width(),
        res.grid.height(),
        res.start.x,
        res.start.y,
        res.goal.x,
        res.goal.y,
        num(Some(r.optimal_length), 4),
        num(Some(r.optimal_return), 4),
        if r.optimum_reaches_goal { "" } else { "; the reward optimum does not reach the goal" },
        results::markdown_table(rows)
    )
}

/// Among movers, run once (deterministic) or per seed (ACO), each from `res.start` at step 0
/// with the env's step limit `limit`: space-time A* (the reference of the length ratio),
/// replanning A* and ACO (`plan::replan`, 8 moves, no wait), and the static A* path executed
/// blindly ([`blind_run`]). Lengths and ratios only for runs that reached the goal.
fn run_dynamic_planners(res: &mut MapResults, seeds: &[u64], limit: u32) -> Result<()> {
    let (grid, start, goal, optimal) = (res.grid.clone(), res.start, res.goal, res.reference.optimal_length);
    let movers = res.movers.clone().expect("a map with movers");
    let t = Instant::now();
    let st = spacetime::search(&grid, &movers, start, goal, &SpaceTimeConfig::new(limit))?;
    let s = res.get_mut(Algo::SpaceTimeAstar);
    s.time_s.push(t.elapsed().as_secs_f64());
    s.length.push(st.length);
    s.ratio.push(st.length / optimal);
    s.success.push(1.0);
    s.collision.push(0.0);
    s.path = Some(st.cells);

    let cfg = ReplanConfig::new(limit);
    let mut planners = vec![(Algo::ReplanAstar, Planner::AStar)];
    planners.extend(seeds.iter().map(|&seed| (Algo::ReplanAco, Planner::Aco { params: AcoParams::default(), seed })));
    for (algo, planner) in planners {
        let t = Instant::now();
        let r = replan::replan(&grid, &movers, start, goal, &planner, &cfg)?;
        let s = res.get_mut(algo);
        s.time_s.push(t.elapsed().as_secs_f64());
        s.length.push(if r.success { r.length } else { f64::NAN });
        s.ratio.push(if r.success { r.length / optimal } else { f64::NAN });
        s.success.push(r.success as u8 as f64);
        s.collision.push(r.collided as u8 as f64);
        if s.path.is_none() {
            s.path = Some(r.cells);
        }
    }

    let t = Instant::now();
    let b = blind_run(&grid, &movers, start, goal)?;
    let s = res.get_mut(Algo::BlindAstar);
    s.time_s.push(t.elapsed().as_secs_f64());
    s.length.push(if b.success { b.length } else { f64::NAN });
    s.ratio.push(if b.success { b.length / optimal } else { f64::NAN });
    s.success.push(b.success as u8 as f64);
    s.collision.push(b.collided as u8 as f64);
    s.path = Some(b.cells);
    Ok(())
}

/// The static A* path executed among the movers without looking at them.
pub struct BlindRun {
    /// Reached the goal without a collision.
    pub success: bool,
    pub collided: bool,
    /// The robot's cells up to the goal or the last cell before the collision.
    pub cells: Vec<Pos>,
    /// Length of the moves made.
    pub length: f64,
}

/// Plan A* on the static map (no corner cutting), then take its moves one per step from step 0,
/// each judged by the collision rule of `plan::spacetime::apply`; the first collision ends the
/// run. Errors: a bad query or an unreachable goal.
pub fn blind_run(grid: &map::Grid, movers: &map::Movers, start: Pos, goal: Pos) -> Result<BlindRun> {
    gridnav::plan::check_query(grid, start, goal)?;
    let path =
        AStar::new().search(grid, start, goal, false).path.ok_or_else(|| anyhow!("goal {goal} is unreachable from start {start}"))?;
    let traj = movers.trajectories();
    let mut run = BlindRun { success: start == goal, collided: false, cells: vec![start], length: 0.0 };
    for (t, w) in path.windows(2).enumerate() {
        let a = (0..map::NUM_ACTIONS)
            .find(|&a| grid.apply(w[0], a, false) == Move::To(w[1]))
            .expect("consecutive A* cells are one legal move apart");
        match spacetime::apply(grid, &traj, w[0], a, t as u32, false) {
            Move::Collision => {
                run.collided = true;
                break;
            }
            Move::To(q) => {
                run.length += map::ACTION_COST[a] as f64;
                run.cells.push(q);
                run.success = q == goal;
            }
        }
    }
    Ok(run)
}

/// How often the blind A* path collides over every row of the map's .scen that the env can play
/// (start free of movers at step 0): a sentence under the table.
fn blind_note(res: &MapResults, map_path: &Path, row: usize) -> Result<String> {
    let movers = res.movers.as_ref().expect("a map with movers");
    let rows = map::read_scen(&scen_of(map_path))?;
    let (mut played, mut hits) = (0, 0);
    for r in &rows {
        if gridnav::plan::check_query(&res.grid, r.start, r.goal).is_err() || movers.occupied(r.start, 0) {
            continue;
        }
        let Ok(b) = blind_run(&res.grid, movers, r.start, r.goal) else { continue };
        played += 1;
        hits += b.collided as usize;
    }
    Ok(format!(
        "The static A* path, executed ignoring the movers, collides on {hits} of the {played} queries of {} (the table's query is row {}).\n\n",
        scen_of(map_path).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
        row
    ))
}
