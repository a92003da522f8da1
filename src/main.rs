//! The `gridnav` command line. Every subcommand calls into the library; errors end here as
//! one clear line on stderr and a non-zero exit (2 for bad input, 1 otherwise).

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, CommandFactory, Parser, Subcommand, ValueEnum};
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::{self, Grid, Pos, ScenRow};
use gridnav::map::Preset;
use gridnav::plan::aco::AcoParams;
use gridnav::plan::value_iteration::{self, Model};
use gridnav::plan::{self, AStar};
use gridnav::render::{self, Style, StyledPath};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "gridnav", version, about = "GRU-DDQN path planners on 2-D grid maps, trained with WGSL compute shaders")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the wgpu adapters, the device `auto` would choose, and its limits and features.
    Info {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Also open this device and run a trivial kernel on it (auto: a hardware GPU if
        /// there is one, else the native CPU backend).
        #[arg(long, value_enum, env = "GRIDNAV_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// Plan paths on a map (exact A*), from a scenario file or a given start and goal.
    Plan(PlanArgs),
    /// Generate and check maps.
    Maps {
        #[command(subcommand)]
        what: MapsCommand,
    },
    /// Draw a map with paths to a PNG.
    Render(RenderArgs),
    /// Train a GRU-DDQN (or DDQN) planner; writes a run folder (the main job).
    #[command(allow_negative_numbers = true)]
    Train(Box<cli_train::TrainArgs>),
    /// Greedy rollouts of a trained planner, scored against A* and the reward optimum.
    Eval(cli_train::EvalArgs),
    /// A*, ACO, DDQN and GRU-DDQN on every map with K seeds: tables and figures.
    Compare(cli_compare::CompareArgs),
    /// Benchmarks (speed is measured here, never in tests; each prints a table, or one JSON object per measurement with --json).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// One double-DQN update (paper net and H = 64; B = 256, 4096, 16384) on every device.
    Nn {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Devices to run on (repeat or comma-separate); `auto` = every device present.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "auto")]
        device: Vec<DeviceKind>,
        /// Fewer cases, shorter timing.
        #[arg(long)]
        quick: bool,
    },
    /// A* searches/s on 20x20 and 100x100 random maps with 20% obstacles (single thread).
    Astar {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Fewer, shorter repeats.
        #[arg(long)]
        quick: bool,
    },
    /// Env-steps/s (epsilon-greedy + step + observation + replay write) on a 20x20 map for
    /// N = 1024, 4096, 16384, 65536 environments; `auto`: every device available.
    Env {
        /// Print one JSON object per measurement.
        #[arg(long)]
        json: bool,
        /// Devices to measure (repeatable).
        #[arg(long, value_enum, default_value = "auto")]
        device: Vec<DeviceKind>,
        /// Fewer, shorter repeats.
        #[arg(long)]
        quick: bool,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum Algo {
    /// Exact A*, octile heuristic: the shortest path.
    Astar,
    /// Ant colony optimisation (seeded; see --ants, --iterations).
    Aco,
    /// Exact optimum of the preset's reward by value iteration: the reward-optimal path.
    ValueIteration,
}

impl Algo {
    fn name(self) -> &'static str {
        match self {
            Algo::Astar => "astar",
            Algo::Aco => "aco",
            Algo::ValueIteration => "value-iteration",
        }
    }
}

/// Where the query comes from: a scenario file (all rows, or one) or --start/--goal.
#[derive(Args)]
struct QueryArgs {
    /// MovingAI .scen file with the queries.
    #[arg(long, conflicts_with_all = ["start", "goal"])]
    scen: Option<PathBuf>,
    /// Scenario row (0-based, after the `version` line); default: every row.
    #[arg(long, requires = "scen")]
    row: Option<usize>,
    /// Start cell X,Y (x = column, y = row, 0-based from the top-left).
    #[arg(long, value_parser = parse_pos, requires = "goal", allow_hyphen_values = true)]
    start: Option<Pos>,
    /// Goal cell X,Y.
    #[arg(long, value_parser = parse_pos, requires = "start", allow_hyphen_values = true)]
    goal: Option<Pos>,
}

#[derive(Args)]
struct PlanArgs {
    /// MovingAI .map file.
    #[arg(long)]
    map: PathBuf,
    #[command(flatten)]
    query: QueryArgs,
    /// Planner.
    #[arg(long, value_enum, default_value = "astar")]
    algo: Algo,
    /// Allow a diagonal move past a blocked corner (A* only; off by default: the MovingAI rule).
    #[arg(long)]
    corner_cutting: bool,
    /// Random seed (aco).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Ants per iteration (aco).
    #[arg(long, default_value_t = AcoParams::default().ants)]
    ants: usize,
    /// Iterations (aco).
    #[arg(long, default_value_t = AcoParams::default().iterations)]
    iterations: usize,
    /// Reward preset whose optimum value-iteration finds: clearance, shortest, paper-2d, paper-3d.
    #[arg(long, default_value = "clearance")]
    preset: Preset,
    /// Collisions let the robot stay instead of ending the episode (value-iteration).
    #[arg(long)]
    collision_stay: bool,
    /// Draw the map and the path(s) to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Pixels per cell in the PNG.
    #[arg(long, default_value_t = 24)]
    scale: u32,
    /// Print one JSON object per query (JSON Lines).
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum MapsCommand {
    /// Random obstacles at a coverage, with a connected far-apart start and goal.
    Generate {
        /// Side length N of the N x N map.
        #[arg(long)]
        size: usize,
        /// Fraction of cells that are obstacles (0 to 0.6).
        #[arg(long)]
        coverage: f64,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output .map file.
        #[arg(long)]
        out: PathBuf,
        /// Also write a .scen with the start, goal and optimal length.
        #[arg(long)]
        scen: Option<PathBuf>,
    },
    /// Validate a .map file and print its size, coverage, free cells and connected components.
    Check {
        file: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Args)]
struct RenderArgs {
    /// MovingAI .map file.
    #[arg(long)]
    map: PathBuf,
    /// A path to draw: a JSON file with {"path": [[x,y],...]} (e.g. one line of `plan --json`)
    /// or a bare [[x,y],...] array. Repeat for several paths; colours follow the palette.
    #[arg(long = "path")]
    paths: Vec<PathBuf>,
    /// Line style per --path, in order (solid or dashed); missing entries are solid.
    #[arg(long = "style", value_enum)]
    styles: Vec<LineStyle>,
    /// Scenario whose row gives the start and goal markers.
    #[arg(long, requires = "row")]
    scen: Option<PathBuf>,
    /// Scenario row (0-based).
    #[arg(long, requires = "scen")]
    row: Option<usize>,
    /// Output PNG.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Pixels per cell.
    #[arg(long, default_value_t = 24)]
    scale: u32,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum LineStyle {
    Solid,
    Dashed,
}

/// A bad-input error: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow!(BadInput(msg.into()))
}

fn parse_pos(s: &str) -> std::result::Result<Pos, String> {
    let err = || format!("malformed cell `{s}`: expected X,Y with non-negative integers, e.g. 3,7");
    let (x, y) = s.split_once(',').ok_or_else(err)?;
    let x: u32 = x.trim().parse().map_err(|_| err())?;
    let y: u32 = y.trim().parse().map_err(|_| err())?;
    Ok(Pos::new(x, y))
}

mod cli_compare;
mod cli_train;

fn main() {
    use clap::FromArgMatches;
    // Mesa's software drivers print "XDG_RUNTIME_DIR is invalid or not set" on every device
    // open without it; point it at the temp folder (before any thread starts).
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let matches = match Cli::command().try_get_matches() {
        Ok(m) => m,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            // clap's message, on one line: "error: invalid value ... for '--start <START>': ..."
            let text = e.to_string();
            let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("error: bad arguments");
            eprintln!("{first}");
            std::process::exit(2);
        }
    };
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(cli, &matches) {
        eprintln!("error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

/// 2 for bad input (maps, scenarios, queries, arguments), 1 for everything else.
fn exit_code(e: &anyhow::Error) -> i32 {
    let input = e.chain().any(|c| {
        c.downcast_ref::<map::MapError>().is_some()
            || c.downcast_ref::<plan::PlanError>().is_some()
            || c.downcast_ref::<BadInput>().is_some()
            || c.downcast_ref::<cli_train::BadInput>().is_some()
            || c.downcast_ref::<gridnav::agent::ConfigError>().is_some()
    });
    if input {
        2
    } else {
        1
    }
}

fn run(cli: Cli, matches: &clap::ArgMatches) -> Result<()> {
    match cli.command {
        Command::Train(args) => cli_train::train_cmd(*args, matches.subcommand_matches("train").expect("train matches")),
        Command::Eval(args) => cli_train::eval_cmd(args),
        Command::Compare(args) => cli_compare::compare_cmd(args),
        Command::Info { json, device } => info(json, device),
        Command::Plan(args) => plan_cmd(args),
        Command::Maps { what } => match what {
            MapsCommand::Generate { size, coverage, seed, out, scen } => maps_generate(size, coverage, seed, &out, scen.as_deref()),
            MapsCommand::Check { file, json } => maps_check(&file, json),
        },
        Command::Render(args) => render_cmd(args),
        Command::Bench { what } => match what {
            BenchWhat::Astar { json, quick } => print_records(&plan::bench::run(quick), json),
            BenchWhat::Env { json, device, quick } => bench_env(&device, quick, json),
            BenchWhat::Nn { json, device, quick } => bench_nn(json, &device, quick),
        },
    }
}

/// `gridnav bench env`: see [`gridnav::env::bench`].
fn bench_env(devices: &[DeviceKind], quick: bool, json: bool) -> Result<()> {
    let records = gridnav::env::bench::run(devices, quick)?;
    print_records(&records, json)
}

/// Print benchmark records as JSON Lines or as an aligned table.
fn print_records(records: &[serde_json::Value], json: bool) -> Result<()> {
    if json {
        for r in records {
            println!("{r}");
        }
        return Ok(());
    }
    let Some(first) = records.first().and_then(|r| r.as_object()) else { return Ok(()) };
    let keys: Vec<&String> = first.keys().collect();
    let cell = |v: &serde_json::Value| match v {
        serde_json::Value::Number(n) if n.is_f64() => {
            let f = n.as_f64().unwrap();
            if f.abs() >= 100.0 { format!("{f:.0}") } else { format!("{f:.3}") }
        }
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let rows: Vec<Vec<String>> = records.iter().map(|r| keys.iter().map(|k| cell(&r[k.as_str()])).collect()).collect();
    let widths: Vec<usize> = keys.iter().enumerate().map(|(i, k)| rows.iter().map(|r| r[i].len()).max().unwrap_or(0).max(k.len())).collect();
    let line = |cells: Vec<String>| cells.iter().zip(&widths).map(|(c, w)| format!("{c:>w$}")).collect::<Vec<_>>().join("  ");
    println!("{}", line(keys.iter().map(|k| k.to_string()).collect()));
    for r in rows {
        println!("{}", line(r));
    }
    Ok(())
}

/// Read a scenario and check it belongs to a map of this size.
fn read_scen_for(path: &Path, grid: &Grid) -> Result<Vec<ScenRow>> {
    let rows = map::read_scen(path)?;
    for (i, r) in rows.iter().enumerate() {
        if (r.width, r.height) != (grid.width(), grid.height()) {
            bail!(bad(format!(
                "{}: row {i} is for a {}x{} map but the map is {}x{}",
                path.display(),
                r.width,
                r.height,
                grid.width(),
                grid.height()
            )));
        }
    }
    Ok(rows)
}

fn pick_row(rows: Vec<ScenRow>, row: usize, path: &Path) -> Result<ScenRow> {
    let n = rows.len();
    rows.into_iter()
        .nth(row)
        .ok_or_else(|| bad(format!("{}: --row {row} is out of range (the file has {n} rows, 0-based)", path.display())))
}

fn plan_cmd(args: PlanArgs) -> Result<()> {
    let grid = map::read_map(&args.map)?;
    let queries: Vec<(Pos, Pos)> = match (&args.query.scen, args.query.start, args.query.goal) {
        (Some(scen), _, _) => {
            let rows = read_scen_for(scen, &grid)?;
            let rows = match args.query.row {
                Some(k) => vec![pick_row(rows, k, scen)?],
                None => rows,
            };
            rows.into_iter().map(|r| (r.start, r.goal)).collect()
        }
        (None, Some(s), Some(g)) => vec![(s, g)],
        _ => bail!(bad("give a query: --scen FILE [--row K], or --start X,Y --goal X,Y")),
    };
    if args.corner_cutting && args.algo != Algo::Astar {
        bail!(bad("--corner-cutting applies to --algo astar only (the other planners use the environment's move rule)"));
    }
    let aco_params = AcoParams { ants: args.ants, iterations: args.iterations, ..Default::default() };
    aco_params.validate()?;
    let mut astar = AStar::new();
    let mut styled = Vec::new();
    let mut unreachable = None;
    for (i, (start, goal)) in queries.iter().copied().enumerate() {
        plan::check_query(&grid, start, goal)?;
        let t0 = std::time::Instant::now();
        // every planner gives a path (or none), its length, and a work count
        let mut extra = serde_json::Map::new();
        let (path, length, expanded) = match args.algo {
            Algo::Astar => {
                let r = astar.search(&grid, start, goal, args.corner_cutting);
                (r.path, r.length, r.expanded)
            }
            Algo::Aco => {
                let r = plan::aco::plan(&grid, start, goal, &aco_params, args.seed)?;
                extra.insert("seed".into(), args.seed.into());
                extra.insert("params".into(), serde_json::to_value(aco_params).unwrap());
                (r.path, r.length, r.moves)
            }
            Algo::ValueIteration => {
                let model = Model::new(&grid, goal, args.preset.params(), !args.collision_stay);
                let table = value_iteration::solve(&model);
                let r = table.rollout(&model, start, 4 * (grid.width() + grid.height()));
                extra.insert("preset".into(), args.preset.name().into());
                extra.insert("optimal_return".into(), table.value(start).into());
                extra.insert("return".into(), r.ret.into());
                extra.insert("reached_goal".into(), r.reached_goal.into());
                extra.insert("collided".into(), r.collided.into());
                extra.insert("sweeps".into(), table.sweeps.into());
                let length = r.reached_goal.then_some(r.length);
                (Some(r.path), length, table.sweeps * grid.free_cells())
            }
        };
        let micros = t0.elapsed().as_secs_f64() * 1e6;
        let steps = path.as_ref().map(|p| p.len() - 1);
        let name = args.algo.name();
        if args.json {
            let mut obj = serde_json::json!({
                "algo": name,
                "map": args.map.display().to_string(),
                "start": [start.x, start.y],
                "goal": [goal.x, goal.y],
                "length": length,
                "steps": steps,
                "expanded": expanded,
                "micros": micros,
                "corner_cutting": args.corner_cutting,
                "path": path.as_ref().map(|p| p.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>()),
            });
            obj.as_object_mut().unwrap().extend(extra.clone());
            println!("{obj}");
        } else {
            match length {
                Some(len) => print!("{name} {start} -> {goal}: length {len:.4}, {} steps, {expanded} expanded, {micros:.1} us", steps.unwrap()),
                None => print!("{name} {start} -> {goal}: no path to the goal, {expanded} expanded, {micros:.1} us"),
            }
            if args.algo == Algo::ValueIteration {
                print!(
                    " (preset {}: V*(start) {:.4}, rollout return {:.4}{})",
                    args.preset,
                    extra["optimal_return"].as_f64().unwrap(),
                    extra["return"].as_f64().unwrap(),
                    if extra["reached_goal"] == true { "" } else { ", the reward-optimal policy does not reach the goal" }
                );
            }
            println!();
        }
        match (path, length) {
            (Some(cells), _) => styled.push(StyledPath { cells, color: render::PALETTE[i % render::PALETTE.len()], style: Style::Solid }),
            (None, _) => {}
        }
        // an unreachable goal is bad input; a reward optimum that avoids the goal is a result
        if length.is_none() && args.algo != Algo::ValueIteration {
            let reachable = astar.search(&grid, start, goal, args.corner_cutting).length.is_some();
            if !reachable {
                unreachable = unreachable.or(Some(anyhow!(plan::PlanError::Unreachable { start, goal })));
            } else {
                // the planner failed on a solvable query: not bad input, exit 1
                unreachable = unreachable.or(Some(anyhow!(
                    "{name} found no path from {start} to {goal} (one exists); try more --iterations or --ants"
                )));
            }
        }
    }
    if let Some(png) = &args.png {
        let (start, goal) = if queries.len() == 1 { (Some(queries[0].0), Some(queries[0].1)) } else { (None, None) };
        let img = render::render(&grid, start, goal, &styled, args.scale);
        render::save_png(&img, png).with_context(|| format!("writing {}", png.display()))?;
        if !args.json {
            println!("wrote {}", png.display());
        }
    }
    match unreachable {
        Some(e) => Err(e.context(args.map.display().to_string())),
        None => Ok(()),
    }
}

fn maps_generate(size: usize, coverage: f64, seed: u64, out: &Path, scen: Option<&Path>) -> Result<()> {
    let g = map::generate::generate(size, coverage, seed)?;
    map::write_map(out, &g.grid)?;
    println!(
        "wrote {} ({size}x{size}, {} obstacles, coverage {:.3}); start {} goal {} optimal {:.4}",
        out.display(),
        g.grid.len() - g.grid.free_cells(),
        g.grid.coverage(),
        g.start,
        g.goal,
        g.optimal
    );
    if let Some(scen_path) = scen {
        let name = out.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let row = ScenRow {
            bucket: (g.optimal / 4.0) as u32,
            map: name,
            width: size,
            height: size,
            start: g.start,
            goal: g.goal,
            optimal: g.optimal,
        };
        map::movingai::write_atomic(scen_path, map::movingai::scen_to_string(&[row]).as_bytes())?;
        println!("wrote {}", scen_path.display());
    }
    Ok(())
}

fn maps_check(file: &Path, json: bool) -> Result<()> {
    let grid = map::read_map(file)?;
    let (_, components) = grid.components(false);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "file": file.display().to_string(),
                "width": grid.width(),
                "height": grid.height(),
                "cells": grid.len(),
                "free_cells": grid.free_cells(),
                "coverage": grid.coverage(),
                "components": components,
            })
        );
    } else {
        println!(
            "{}: ok, {}x{} (width x height), {} free of {} cells, coverage {:.3}, {} connected component{} (8-connected, no corner cutting)",
            file.display(),
            grid.width(),
            grid.height(),
            grid.free_cells(),
            grid.len(),
            grid.coverage(),
            components,
            if components == 1 { "" } else { "s" }
        );
    }
    Ok(())
}

/// Read a path file: {"path": [[x,y],...]} (the first JSON line that has one) or [[x,y],...].
fn read_path_file(path: &Path, grid: &Grid) -> Result<Vec<Pos>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v.is_array() || v.get("path").is_some_and(|p| p.is_array()))
        .or_else(|| serde_json::from_str(&text).ok())
        .ok_or_else(|| bad(format!("{}: no JSON path found (expected {{\"path\": [[x,y],...]}} or [[x,y],...])", path.display())))?;
    let arr = value.get("path").unwrap_or(&value);
    let cells: Vec<Pos> = serde_json::from_value::<Vec<[u32; 2]>>(arr.clone())
        .map_err(|e| bad(format!("{}: path is not a list of [x, y] cells: {e}", path.display())))?
        .into_iter()
        .map(|[x, y]| Pos::new(x, y))
        .collect();
    if let Some(c) = cells.iter().find(|c| !grid.contains(**c)) {
        bail!(bad(format!("{}: path cell {c} is outside the {}x{} map", path.display(), grid.width(), grid.height())));
    }
    Ok(cells)
}

fn render_cmd(args: RenderArgs) -> Result<()> {
    let grid = map::read_map(&args.map)?;
    let (start, goal) = match (&args.scen, args.row) {
        (Some(s), Some(k)) => {
            let r = pick_row(read_scen_for(s, &grid)?, k, s)?;
            (Some(r.start), Some(r.goal))
        }
        _ => (None, None),
    };
    let mut paths = Vec::new();
    for (i, p) in args.paths.iter().enumerate() {
        let cells = read_path_file(p, &grid)?;
        let style = match args.styles.get(i) {
            Some(LineStyle::Dashed) => Style::Dashed,
            _ => Style::Solid,
        };
        paths.push(StyledPath { cells, color: render::PALETTE[i % render::PALETTE.len()], style });
    }
    // without a scenario, mark the ends of the first path
    let start = start.or_else(|| paths.first().and_then(|p| p.cells.first().copied()));
    let goal = goal.or_else(|| paths.first().and_then(|p| p.cells.last().copied()));
    let img = render::render(&grid, start, goal, &paths, args.scale);
    render::save_png(&img, &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {} ({}x{} px)", args.out.display(), img.width(), img.height());
    Ok(())
}

fn bench_nn(json: bool, devices: &[DeviceKind], quick: bool) -> Result<()> {
    if !json {
        println!(
            "{:<6} {:<9} {:<34} {:>5} {:>3} {:>3} {:>6} {:>10} {:>12} {:>10}",
            "net", "device", "adapter", "H", "L", "n", "B", "updates/s", "samples/s", "dispatches"
        );
    }
    gridnav::nn::bench::run(devices, quick, |v| {
        if json {
            println!("{v}");
        } else {
            let s = |k: &str| v[k].as_str().unwrap_or("").to_string();
            let u = |k: &str| v[k].as_u64().map(|x| x.to_string()).unwrap_or_else(|| "-".into());
            println!(
                "{:<6} {:<9} {:<34} {:>5} {:>3} {:>3} {:>6} {:>10.1} {:>12.0} {:>10}",
                s("net"),
                s("device"),
                s("adapter"),
                u("H"),
                u("L"),
                u("n"),
                u("B"),
                v["updates_per_s"].as_f64().unwrap_or(0.0),
                v["samples_per_s"].as_f64().unwrap_or(0.0),
                u("dispatches_per_update")
            );
        }
    })?;
    Ok(())
}

/// Resolve `device` and prove it runs: the smoke kernel on a wgpu device, nothing for `cpu`.
fn check_device(device: DeviceKind) -> Result<(String, String)> {
    match gpu::resolve(device)? {
        gpu::Selected::Cpu => Ok(("cpu".into(), "native".into())),
        gpu::Selected::Wgpu(ctx) => {
            let y = gpu::smoke::Smoke::new(&ctx)?.run(&ctx, &[1.0, 2.0, 3.0])?;
            if y != [3.0, 5.0, 7.0] {
                bail!("smoke kernel on {} returned {y:?}, expected [3, 5, 7]", ctx.describe());
            }
            let kind = if ctx.summary().hardware { "gpu" } else { "software" };
            Ok((kind.into(), ctx.info.name.clone()))
        }
    }
}

fn info(json: bool, device: DeviceKind) -> Result<()> {
    let (resolved, resolved_adapter) = check_device(device)?;
    let adapters = gpu::device::enumerate_adapters();
    let summaries: Vec<_> = adapters.iter().map(|a| gpu::AdapterSummary::from_info(&a.get_info())).collect();
    let auto = gpu::device::auto_choice(&adapters);
    // the adapter whose limits we report: the hardware GPU `auto` would use, else the
    // software adapter `--device software` would open
    let chosen = adapters
        .iter()
        .find(|a| gpu::AdapterSummary::from_info(&a.get_info()).hardware)
        .or_else(|| adapters.first());
    let limits = chosen.map(|a| a.limits());
    let features = chosen.map(|a| a.features());
    if json {
        let obj = serde_json::json!({
            "adapters": summaries,
            "auto": auto.name(),
            "chosen_adapter": chosen.map(|a| a.get_info().name),
            "limits": limits.as_ref().map(|l| serde_json::json!({
                "max_buffer_size": l.max_buffer_size,
                "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
                "max_uniform_buffer_binding_size": l.max_uniform_buffer_binding_size,
                "max_storage_buffers_per_shader_stage": l.max_storage_buffers_per_shader_stage,
                "max_compute_workgroup_size_x": l.max_compute_workgroup_size_x,
                "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
                "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
                "max_compute_workgroups_per_dimension": l.max_compute_workgroups_per_dimension,
                "max_bind_groups": l.max_bind_groups,
            })),
            "features": features.map(|f| format!("{f:?}")),
            "device": device.name(),
            "device_resolved": resolved,
            "device_adapter": resolved_adapter,
        });
        println!("{obj}");
        return Ok(());
    }
    println!("adapters:");
    if summaries.is_empty() {
        println!("  (none: run scripts/setup.sh for Mesa's Vulkan software driver; --device cpu works without one)");
    }
    for s in &summaries {
        println!("  {} | backend {} | type {} | driver {} {}", s.name, s.backend, s.device_type, s.driver, s.driver_info);
    }
    println!(
        "auto would choose: {}",
        match auto {
            DeviceKind::Gpu => "gpu (the hardware adapter above)",
            _ => "cpu (the native backend; no hardware GPU found)",
        }
    );
    if let (Some(a), Some(l), Some(f)) = (chosen, limits, features) {
        println!("limits of {}:", a.get_info().name);
        println!("  max_buffer_size {}", l.max_buffer_size);
        println!("  max_storage_buffer_binding_size {}", l.max_storage_buffer_binding_size);
        println!("  max_uniform_buffer_binding_size {}", l.max_uniform_buffer_binding_size);
        println!("  max_storage_buffers_per_shader_stage {}", l.max_storage_buffers_per_shader_stage);
        println!("  max_compute_invocations_per_workgroup {}", l.max_compute_invocations_per_workgroup);
        println!("  max_compute_workgroup_storage_size {}", l.max_compute_workgroup_storage_size);
        println!("  max_compute_workgroups_per_dimension {}", l.max_compute_workgroups_per_dimension);
        println!("features: {f:?}");
    }
    println!("device {}: {resolved} ({resolved_adapter}), kernel check ok", device.name());
    Ok(())
}
