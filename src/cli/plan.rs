//! `gridnav plan`: exact A*, ACO or value iteration on a map, from a scenario or a given query.

use super::input::{bad, parse_pos, pick_row, read_scen_for, warn_if_optimal_differs};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use gridnav::map::{self, Pos, Preset, ScenRow};
use gridnav::plan::aco::AcoParams;
use gridnav::plan::value_iteration::{self, Model};
use gridnav::plan::{self, AStar};
use gridnav::render::{self, Style, StyledPath};
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum Algo {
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
pub struct PlanArgs {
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
    /// Reward preset whose optimum value-iteration finds: clearance, shortest, paper-2d, paper-3d, dynamic.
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

pub fn run(args: PlanArgs) -> Result<()> {
    let grid = map::read_map(&args.map)?;
    let queries: Vec<(Pos, Pos)> = match (&args.query.scen, args.query.start, args.query.goal) {
        (Some(scen), _, _) => {
            let rows = read_scen_for(scen, &grid)?;
            let rows: Vec<(usize, ScenRow)> = match args.query.row {
                Some(k) => vec![(k, pick_row(rows, k, scen)?)],
                None => rows.into_iter().enumerate().collect(),
            };
            let mut check = AStar::new();
            for (i, r) in &rows {
                if let Some(len) = check.search(&grid, r.start, r.goal, false).length {
                    warn_if_optimal_differs(scen, *i, r, len);
                }
            }
            rows.into_iter().map(|(_, r)| (r.start, r.goal)).collect()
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
                Some(len) => {
                    print!("{name} {start} -> {goal}: length {len:.4}, {} steps, {expanded} expanded, {micros:.1} us", steps.unwrap())
                }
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
        if let Some(cells) = path {
            let label = format!("{name} {start} -> {goal}");
            styled.push((label, StyledPath { cells, color: render::PALETTE[i % render::PALETTE.len()], style: Style::Solid }));
        }
        // an unreachable goal is bad input; a reward optimum that avoids the goal is a result
        if length.is_none() && args.algo != Algo::ValueIteration {
            let reachable = astar.search(&grid, start, goal, args.corner_cutting).length.is_some();
            if !reachable {
                unreachable = unreachable.or(Some(anyhow!(plan::PlanError::Unreachable { start, goal })));
            } else {
                // the planner failed on a solvable query: not bad input, exit 1
                unreachable = unreachable
                    .or(Some(anyhow!("{name} found no path from {start} to {goal} (one exists); try more --iterations or --ants")));
            }
        }
    }
    if let Some(png) = &args.png {
        let (start, goal) = if queries.len() == 1 { (Some(queries[0].0), Some(queries[0].1)) } else { (None, None) };
        let img = render::render_with_legend(&grid, start, goal, &styled, args.scale);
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
