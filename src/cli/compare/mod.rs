//! `gridnav compare`: A*, ACO, DDQN (mlp) and GRU-DDQN on every map with K seeds, the
//! value-iteration optimum of the preset's reward as the reference row; writes results.md,
//! results.csv, paths-<map>.png and convergence-<map>.png (the paper's Tables 1-4, Figs. 6-9).
//!
//! Per map: [`run_planners`] (value iteration, A*, ACO), [`run_learners`] (DDQN, GRU-DDQN),
//! then the table ([`results`]) and the figures ([`figures`]); the [`verdict`] at the end.

mod figures;
mod results;
mod verdict;

use super::input::{bad, glob_maps};
use super::train::{finish_task, make_backend};
use anyhow::{anyhow, Result};
use clap::Args;
use gridnav::agent::eval::{Query, Reference};
use gridnav::agent::{self, TrainConfig};
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Preset};
use gridnav::plan::aco::{self, AcoParams};
use gridnav::plan::AStar;
use results::{num, Algo, MapResults, ResultRow};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct CompareArgs {
    /// Reward preset the learners train on and the regret is measured against.
    #[arg(long, default_value = "clearance")]
    pub preset: Preset,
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
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object per (map, algorithm).
    #[arg(long)]
    pub json: bool,
}

/// What every map's runs share.
struct Setup {
    seeds: u64,
    /// The learners' config (seed and model are set per run).
    base: TrainConfig,
    /// The device every learner run uses: `auto` already resolved to gpu, software or cpu.
    device: DeviceKind,
    json: bool,
}

pub fn run(args: CompareArgs) -> Result<()> {
    let paths = glob_maps(&args.maps)?;
    let seeds = if args.quick { 1 } else { args.seeds.max(1) };
    let iterations = args.iterations.unwrap_or(if args.quick { 1500 } else { 20000 });
    std::fs::create_dir_all(&args.out).map_err(|e| anyhow!("{}: {e}", args.out.display()))?;
    let t_all = Instant::now();
    let setup = Setup {
        seeds,
        base: TrainConfig { preset: args.preset, iterations, ..Default::default() },
        device: resolve_device(&args.device, 2 * seeds as usize * paths.len())?,
        json: args.json,
    };
    let mut md =
        format!("# gridnav compare: preset `{}`, {seeds} seed(s), {iterations} training iterations per learner run\n\n", args.preset);
    let mut all_rows: Vec<Vec<ResultRow>> = Vec::new();
    for path in &paths {
        let res = compare_map(path, &setup)?;
        let rows = res.rows(args.preset.name());
        md.push_str(&map_section(&res, &rows));
        if args.json {
            for r in &rows {
                println!("{}", r.json());
            }
        }
        figures::write_map_figures(&args.out, &res)?;
        all_rows.push(rows);
    }
    md.push_str(&verdict::verdict(&all_rows, args.preset));
    md.push_str(&format!("\nTotal wall time {:.1} s.\n", t_all.elapsed().as_secs_f64()));
    let csv = results::csv(&all_rows.concat());
    map::movingai::write_atomic(&args.out.join("results.md"), md.as_bytes())?;
    map::movingai::write_atomic(&args.out.join("results.csv"), csv.as_bytes())?;
    if !args.json {
        println!("{md}");
        println!("wrote {}/results.md, results.csv, paths-*.png, convergence-*.png", args.out.display());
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

/// Every algorithm on one map: its query is row 0 of `<map>.scen`.
fn compare_map(path: &Path, setup: &Setup) -> Result<MapResults> {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let grid = map::read_map(path)?;
    let scen = PathBuf::from(format!("{}.scen", path.display()));
    if !scen.exists() {
        return Err(bad(format!("{}: needs {} for its start and goal", path.display(), scen.display())));
    }
    let row = map::read_scen(&scen)?.into_iter().next().ok_or_else(|| bad(format!("{}: no rows", scen.display())))?;
    let (start, goal) = (row.start, row.goal);
    gridnav::plan::check_query(&grid, start, goal)?;
    // value iteration, solved once here for the config's collision rule: the reward optimum
    // is both the reference row and the yardstick of the learners' regret
    let t = Instant::now();
    let reference = Reference::new(&Query::new(&grid, start, goal, &setup.base))?;
    let vi_time = t.elapsed().as_secs_f64();
    let mut res = MapResults::new(name, grid, start, goal, reference);
    record_value_iteration(&mut res, vi_time);
    run_planners(&mut res, setup.seeds)?;
    run_learners(&mut res, path, setup)?;
    Ok(res)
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
fn run_planners(res: &mut MapResults, seeds: u64) -> Result<()> {
    let (grid, start, goal, optimal) = (res.grid.clone(), res.start, res.goal, res.reference.optimal_length);
    let t = Instant::now();
    let a = AStar::new().search(&grid, start, goal, false);
    let s = res.get_mut(Algo::Astar);
    s.time_s.push(t.elapsed().as_secs_f64());
    s.length.push(a.length.unwrap_or(f64::NAN));
    s.ratio.push(a.length.map_or(f64::NAN, |l| l / optimal));
    s.success.push(a.length.is_some() as u8 as f64);
    s.path = a.path;

    for seed in 0..seeds {
        let t = Instant::now();
        let r = aco::plan(&grid, start, goal, &AcoParams::default(), seed)?;
        let s = res.get_mut(Algo::Aco);
        s.time_s.push(t.elapsed().as_secs_f64());
        s.length.push(r.length.unwrap_or(f64::NAN));
        s.ratio.push(r.length.map_or(f64::NAN, |l| l / optimal));
        s.success.push(r.length.is_some() as u8 as f64);
        if seed == 0 {
            s.path = r.path;
        }
    }
    Ok(())
}

/// DDQN and GRU-DDQN, one training run per seed on the map's single query.
fn run_learners(res: &mut MapResults, path: &Path, setup: &Setup) -> Result<()> {
    for algo in [Algo::Ddqn, Algo::GruDdqn] {
        let model = algo.model().expect("a learner has a net");
        for seed in 0..setup.seeds {
            let cfg = TrainConfig { model, seed, ..setup.base.clone() };
            let table = PairTable::fixed(&res.grid, res.start, res.goal)?;
            let task = finish_task(vec![(path.display().to_string(), res.grid.clone(), table)], &cfg)?;
            let mut backend = make_backend(setup.device, &cfg, &task)?;
            let sum = agent::train(&cfg, &task, backend.as_mut(), None, None, &mut |_| {})?;
            let s = res.get_mut(algo);
            s.length.push(sum.mean_length);
            s.ratio.push(sum.length_ratio);
            s.regret.push(sum.return_regret);
            s.time_s.push(sum.wall_s);
            s.to_optimal_s.push(sum.time_to_optimal_s.unwrap_or(f64::NAN));
            s.episodes_to_optimal.push(sum.episodes_to_optimal.map_or(f64::NAN, |e| e as f64));
            s.success.push(sum.success_rate);
            s.curves.push(sum.history.iter().map(|h| (h.env_steps as f64, h.greedy_length)).collect());
            if seed == 0 {
                s.path = sum.greedy.as_ref().map(|g| g.path.clone());
            }
            if !setup.json {
                eprintln!(
                    "{}: {} seed {seed}: success {}, length {}, regret {}, {:.1} s",
                    res.name,
                    algo.name(),
                    sum.success_rate,
                    num(Some(sum.mean_length), 3),
                    num(Some(sum.return_regret), 4),
                    sum.wall_s
                );
            }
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
