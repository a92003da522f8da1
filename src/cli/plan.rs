//! `gridnav plan`: exact A*, ACO or value iteration on a map, from a scenario or a given query;
//! on a map with moving obstacles (a `<map>.movers` sidecar) space-time A* by default, and the
//! replanning baselines.

use super::input::{bad, parse_pos, pick_row, read_scen_for, warn_if_optimal_differs};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use gridnav::map::{self, Pos, Preset, ScenRow};
use gridnav::plan::aco::AcoParams;
use gridnav::plan::replan::{self, Planner, ReplanConfig};
use gridnav::plan::spacetime::{self, SpaceTimeConfig};
use gridnav::plan::value_iteration::{self, Model};
use gridnav::plan::{self, AStar, PlanError};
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
    /// Space-time A* among the map's movers (its `<map>.movers`): the shortest collision-free
    /// path, the default on a map with movers (see --wait-cost, --horizon).
    Spacetime,
    /// A* that knows the static map only and replans every step on what the scan sees of the
    /// movers (the issue 14 baseline; see --wait, --horizon).
    ReplanAstar,
    /// ACO likewise (seeded with --seed + step).
    ReplanAco,
}

impl Algo {
    fn name(self) -> &'static str {
        match self {
            Algo::Astar => "astar",
            Algo::Aco => "aco",
            Algo::ValueIteration => "value-iteration",
            Algo::Spacetime => "spacetime",
            Algo::ReplanAstar => "replan-astar",
            Algo::ReplanAco => "replan-aco",
        }
    }

    /// Plans with the movers in view (the others plan on the static map and ignore them).
    fn sees_movers(self) -> bool {
        matches!(self, Algo::Spacetime | Algo::ReplanAstar | Algo::ReplanAco)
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
    /// MovingAI .map file (with its `<map>.movers` sidecar, if any: the moving obstacles).
    #[arg(long)]
    map: PathBuf,
    #[command(flatten)]
    query: QueryArgs,
    /// Planner (default: spacetime on a map with a movers sidecar, else astar).
    #[arg(long, value_enum)]
    algo: Option<Algo>,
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
    /// Offer the wait action at this cost (>= 0) to space-time A* (spacetime; default: no wait).
    #[arg(long, value_name = "C")]
    wait_cost: Option<f64>,
    /// A replanning robot without a plan waits (the wait action) instead of being stuck; also
    /// lets the space-time optimum it is scored against wait, at no cost (replan-*).
    #[arg(long)]
    wait: bool,
    /// Latest arrival step of space-time A*, and the replanners' step limit (default 4 (W + H),
    /// the environment's episode limit).
    #[arg(long, value_name = "T", value_parser = clap::value_parser!(u32).range(1..))]
    horizon: Option<u32>,
    /// Draw the map and the path(s) to this PNG (with the movers' paths on a map with movers).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Animate the first query's path to this GIF, one frame per step, with the map's movers.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Pixels per cell in the PNG.
    #[arg(long, default_value_t = 24)]
    scale: u32,
    /// Print one JSON object per query (JSON Lines).
    #[arg(long)]
    json: bool,
}

pub fn run(args: PlanArgs) -> Result<()> {
    let (grid, sidecar) = map::movers_for(&args.map)?;
    let algo = args.algo.unwrap_or(if sidecar.is_some() { Algo::Spacetime } else { Algo::Astar });
    let movers = sidecar.clone().unwrap_or_default();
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
    if args.corner_cutting && algo != Algo::Astar {
        bail!(bad("--corner-cutting applies to --algo astar only (the other planners use the environment's move rule)"));
    }
    if args.wait_cost.is_some() && algo != Algo::Spacetime {
        bail!(bad("--wait-cost applies to --algo spacetime only (the replanners take --wait)"));
    }
    if args.wait && !matches!(algo, Algo::ReplanAstar | Algo::ReplanAco) {
        bail!(bad("--wait applies to --algo replan-astar and replan-aco only (space-time A* takes --wait-cost)"));
    }
    if args.horizon.is_some() && !algo.sees_movers() {
        bail!(bad("--horizon applies to --algo spacetime, replan-astar and replan-aco only"));
    }
    if let (Some(m), false) = (&sidecar, algo.sees_movers()) {
        eprintln!(
            "note: --algo {} plans on the static map and ignores the {} movers of {} (--algo spacetime plans among them)",
            algo.name(),
            m.len(),
            map::movers::sidecar_path(&args.map).display()
        );
    }
    let aco_params = AcoParams { ants: args.ants, iterations: args.iterations, ..Default::default() };
    aco_params.validate()?;
    let horizon = args.horizon.unwrap_or_else(|| replan::default_step_limit(&grid));
    let mut astar = AStar::new();
    let mut styled = Vec::new();
    let mut unreachable = None;
    let mut first_cells: Option<Vec<Pos>> = None;
    for (i, (start, goal)) in queries.iter().copied().enumerate() {
        plan::check_query(&grid, start, goal)?;
        let t0 = std::time::Instant::now();
        // every planner gives a path (or none), its length, and a work count
        let mut extra = serde_json::Map::new();
        let (path, length, expanded) = match algo {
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
            Algo::Spacetime => {
                let cfg = SpaceTimeConfig { wait_cost: args.wait_cost, horizon, corner_cutting: false };
                extra.insert("movers".into(), movers.len().into());
                extra.insert("horizon".into(), horizon.into());
                extra.insert("wait_cost".into(), args.wait_cost.into());
                match spacetime::search(&grid, &movers, start, goal, &cfg) {
                    Ok(p) => {
                        extra.insert("arrival".into(), p.arrival().into());
                        extra.insert("waits".into(), p.waits.into());
                        extra.insert("cost".into(), p.cost.into());
                        (Some(p.cells), Some(p.length), p.expanded)
                    }
                    Err(e @ PlanError::UnreachableWithin { .. }) => {
                        unreachable = unreachable.or(Some(anyhow!(e)));
                        (None, None, 0)
                    }
                    Err(e) => return Err(anyhow!(e).context(args.map.display().to_string())),
                }
            }
            Algo::ReplanAstar | Algo::ReplanAco => {
                let planner = match algo {
                    Algo::ReplanAstar => Planner::AStar,
                    _ => Planner::Aco { params: aco_params, seed: args.seed },
                };
                let cfg = ReplanConfig { max_steps: horizon, wait: args.wait };
                let r = replan::replan(&grid, &movers, start, goal, &planner, &cfg)
                    .map_err(|e| anyhow!(e).context(args.map.display().to_string()))?;
                for (k, v) in [
                    ("movers", movers.len().into()),
                    ("horizon", horizon.into()),
                    ("wait", args.wait.into()),
                    ("reached_goal", r.success.into()),
                    ("collided", r.collided.into()),
                    ("collision", r.collision.map(|c| vec![c.x, c.y]).into()),
                    ("waits", r.waits.into()),
                    ("stuck", r.stuck.into()),
                    ("saw_movers", r.saw_movers.into()),
                    ("optimal_length", r.optimal_length.into()),
                    ("length_ratio", r.length_ratio.into()),
                ] {
                    extra.insert(k.into(), v);
                }
                if algo == Algo::ReplanAco {
                    extra.insert("seed".into(), args.seed.into());
                }
                let length = r.success.then_some(r.length);
                (Some(r.cells), length, r.steps as usize)
            }
        };
        let micros = t0.elapsed().as_secs_f64() * 1e6;
        let steps = match algo {
            Algo::ReplanAstar | Algo::ReplanAco => Some(expanded),
            _ => path.as_ref().map(|p| p.len() - 1),
        };
        let name = algo.name();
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
            match (algo, length) {
                (Algo::ReplanAstar | Algo::ReplanAco, _) => print!("{name} {start} -> {goal}: {}", replan_text(&extra, length, expanded)),
                (_, Some(len)) => {
                    print!("{name} {start} -> {goal}: length {len:.4}, {} steps, {expanded} expanded, {micros:.1} us", steps.unwrap())
                }
                (_, None) => print!("{name} {start} -> {goal}: no path to the goal, {expanded} expanded, {micros:.1} us"),
            }
            if algo == Algo::Spacetime && length.is_some() {
                print!(" ({} movers, arrival at step {}, {} waits)", movers.len(), extra["arrival"], extra["waits"]);
            }
            if algo == Algo::ValueIteration {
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
        if i == 0 {
            first_cells = path.clone();
        }
        if let Some(cells) = path {
            let label = format!("{name} {start} -> {goal}");
            styled.push((label, StyledPath { cells, color: render::PALETTE[i % render::PALETTE.len()], style: Style::Solid }));
        }
        // an unreachable goal is bad input; a reward optimum that avoids the goal, or a
        // replanning robot that collides or runs out of steps, is a result
        if length.is_none() && matches!(algo, Algo::Astar | Algo::Aco) {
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
        let img = match &sidecar {
            None => render::render_with_legend(&grid, start, goal, &styled, args.scale),
            Some(m) => {
                let paths: Vec<StyledPath> = styled.iter().map(|(_, p)| p.clone()).collect();
                let mut entries: Vec<(String, render::Color, Style)> = styled.iter().map(|(n, p)| (n.clone(), p.color, p.style)).collect();
                entries.extend(render::mover_legend(m));
                render::with_legend_below(&render::render_with_movers(&grid, m, start, goal, &paths, args.scale), &entries)
            }
        };
        render::save_png(&img, png).with_context(|| format!("writing {}", png.display()))?;
        if !args.json {
            println!("wrote {}", png.display());
        }
    }
    if let Some(gif) = &args.gif {
        // the first query's path (its start alone when it has none)
        let cells = first_cells.clone().unwrap_or_else(|| vec![queries[0].0]);
        let frames = render::anim::frames(&grid, sidecar.as_ref(), &cells, Some(queries[0].1), args.scale);
        render::save_gif(&frames, render::anim::GIF_DELAY_MS, gif).with_context(|| format!("writing {}", gif.display()))?;
        if !args.json {
            println!("wrote {} ({} frames)", gif.display(), frames.len());
        }
    }
    match unreachable {
        Some(e) => Err(e.context(args.map.display().to_string())),
        None => Ok(()),
    }
}

/// The text line of a replanning rollout from its JSON fields.
fn replan_text(extra: &serde_json::Map<String, serde_json::Value>, length: Option<f64>, steps: usize) -> String {
    let stays = format!("{} waits, {} stuck, saw movers at {} steps", extra["waits"], extra["stuck"], extra["saw_movers"]);
    let optimum = match extra["optimal_length"].as_f64() {
        Some(o) => format!("space-time optimum {o:.4}"),
        None => "no space-time optimum within the step limit".to_string(),
    };
    match length {
        Some(len) => format!(
            "reached the goal in {steps} steps, length {len:.4} ({optimum}, length ratio {:.4}); {stays}",
            extra["length_ratio"].as_f64().unwrap_or(f64::NAN)
        ),
        None if extra["collided"] == true => {
            let c = &extra["collision"];
            format!("collided at step {steps} going to ({}, {}) ({optimum}); {stays}", c[0], c[1])
        }
        None => format!("did not reach the goal in {steps} steps ({optimum}); {stays}"),
    }
}
