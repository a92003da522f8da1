//! `gridnav compare`: A*, ACO, DDQN (mlp) and GRU-DDQN on every map with K seeds, the
//! value-iteration optimum of the preset's reward as the reference row; writes results.md,
//! results.csv, paths-<map>.png and convergence-<map>.png (the paper's Tables 1-4, Figs. 6-9).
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
use super::sweep::spec::{compare_query, Sweep, Task};
use super::sweep::SlurmArgs;
use anyhow::{anyhow, bail, Result};
use clap::Args;
use gridnav::agent::checkpoint;
use gridnav::agent::eval::{greedy_rollout, Query, Reference};
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::{self, Pos};
use gridnav::plan::aco::{self, AcoParams};
use gridnav::plan::AStar;
use results::{num, Algo, MapResults, ResultRow};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct CompareArgs {
    /// Reward preset the learners train on and the regret is measured against.
    #[arg(long, default_value = "clearance")]
    pub preset: gridnav::map::Preset,
    /// Maps (glob in the file name; default: the shipped paper maps maps/paper-*.map). Each
    /// needs its `<map>.scen`; row 0 is the query.
    #[arg(long, default_value = "maps/paper-*.map")]
    pub maps: String,
    /// Seeds per learner and for ACO.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Smoke run: 1 seed and small training budgets (under 3 minutes on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Training iterations per learner run (default: 20000, or 1500 with --quick).
    #[arg(long)]
    pub iterations: Option<u64>,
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
    let paths = glob_maps(&args.maps)?;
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
    let sweep_file = format!(
        "# written by `gridnav compare`: its learner runs as a sweep\ncompare = true\ndevice = \"{device}\"\nrow = 0\n\n[config]\npreset = \"{}\"\niterations = {iterations}\n\n[axes]\nmaps = {}\nmodel = [\"mlp\", \"gru\"]\nseeds = {seeds}\n",
        args.preset,
        toml::Value::Array(maps)
    );
    let sweep_path = args.out.join("sweep.toml");
    map::movingai::write_atomic(&sweep_path, sweep_file.as_bytes())?;
    let sweep = Sweep::from_file(&sweep_path)?;
    let tasks = super::sweep::plan(&sweep, &args.out)?;
    if args.slurm {
        return super::sweep::slurm_submit(&args.out, &args.slurm_args);
    }
    let threads = args.threads.map_or_else(|| super::sweep::threads_per_task(args.jobs as usize), |t| t as usize);
    super::sweep::run_tasks(&args.out, &tasks, None, args.jobs as usize, threads)?;
    collect::collect(&args.out, &Options { allow_missing: false, json: args.json, total_wall_s: Some(t_all.elapsed().as_secs_f64()) })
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
    let mut md =
        format!("# gridnav compare: preset `{preset}`, {} seed(s), {iterations} training iterations per learner run\n\n", seeds.len());
    let mut all_rows: Vec<Vec<ResultRow>> = Vec::new();
    for t in maps {
        let path = PathBuf::from(t.map.as_deref().ok_or_else(|| anyhow!("task {}: a compare sweep names its maps", t.index))?);
        let (grid, start, goal) = compare_query(&path, t.row)?;
        // value iteration, solved once here for the config's collision rule: the reward optimum
        // is both the reference row and the yardstick of the learners' regret
        let time = Instant::now();
        let reference = Reference::new(&Query::new(&grid, start, goal, &t.config))?;
        let vi_time = time.elapsed().as_secs_f64();
        let mut res = MapResults::new(t.map_name.clone(), grid, start, goal, reference);
        record_value_iteration(&mut res, vi_time);
        run_planners(&mut res, &seeds)?;
        for algo in [Algo::Ddqn, Algo::GruDdqn] {
            let mine: Vec<&Finished> =
                runs.iter().filter(|r| r.task.map_name == t.map_name && Algo::of_model(r.task.config.model) == algo).collect();
            let mut s = collect::samples(&mine);
            if let Some(r) = mine.first() {
                s.path = greedy_path(&r.task.run_dir(dir), &r.task.config, &res)?;
            }
            *res.get_mut(algo) = s;
        }
        let rows = res.rows(preset.name());
        md.push_str(&map_section(&res, &rows));
        if opts.json {
            for r in &rows {
                println!("{}", r.json());
            }
        }
        figures::write_map_figures(dir, &res)?;
        all_rows.push(rows);
    }
    md.push_str(&verdict::verdict(&all_rows, preset));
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
        println!("wrote {}/results.md, results.csv, paths-*.png, convergence-*.png", dir.display());
    }
    Ok(())
}

/// The greedy path of the run's result net (checkpoint.safetensors), rolled out on the map's
/// query as the run itself scored it.
fn greedy_path(run: &Path, cfg: &gridnav::agent::TrainConfig, res: &MapResults) -> Result<Option<Vec<Pos>>> {
    let p = run.join("checkpoint.safetensors");
    if !p.exists() {
        return Ok(None);
    }
    let spec = cfg.net_spec();
    let (tensors, _) = checkpoint::read(&p)?;
    let params = checkpoint::flat(&spec, &tensors, "", &p.display().to_string())?;
    let q = Query::new(&res.grid, res.start, res.goal, cfg);
    Ok(Some(greedy_rollout(&spec, &params, &q, &res.reference, false)?.path))
}

/// The reference row: the value-iteration optimum's rollout, regret 0 by definition.
fn record_value_iteration(res: &mut MapResults, time_s: f64) {
    let r = &res.reference;
    let (reached, length, ratio) = (r.optimum_reaches_goal, r.optimum_length, r.optimum_length / r.optimal_length);
    let path = r.optimum_path.clone();
    let s = res.get_mut(Algo::ValueIteration);
    s.length.push(if reached { length } else { f64::NAN });
    s.ratio.push(if reached { ratio } else { f64::NAN });
    s.regret.push(0.0);
    s.time_s.push(time_s);
    s.success.push(reached as u8 as f64);
    s.path = Some(path);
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
    format!(
        "## {} ({}x{}, start ({}, {}), goal ({}, {}), A* {}, V*(start) {}{})\n\n{}\n",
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
