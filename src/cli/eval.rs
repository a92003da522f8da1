//! `gridnav eval`: greedy rollouts of a trained net on the CPU reference, scored against A*
//! and the reward optimum.

use super::input::{bad, pairs_from_scen};
use anyhow::{bail, Result};
use clap::Args;
use gridnav::agent::eval::{greedy_rollout, Reference};
use gridnav::agent::train::effective_limit;
use gridnav::agent::{self, TrainConfig};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Pos};
use gridnav::render::{self, Style, StyledPath};
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalArgs {
    /// A run folder (its config.toml and checkpoint.safetensors).
    #[arg(long, conflicts_with = "checkpoint")]
    pub run: Option<PathBuf>,
    /// A checkpoint file (the network shape is read from config.toml beside it, else the
    /// paper's defaults with --model).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Map to evaluate on.
    #[arg(long)]
    pub map: PathBuf,
    /// Scenario with the queries (default: its every row is evaluated unless --row).
    #[arg(long)]
    pub scen: Option<PathBuf>,
    /// Scenario row (0-based).
    #[arg(long, requires = "scen")]
    pub row: Option<usize>,
    /// Random reachable queries when no scenario is given.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Draw the map with the learned and A* paths (first query).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Write one JSON object per step of the first query: x, y, window, q, action.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let (cfg, ckpt) = match (&args.run, &args.checkpoint) {
        (Some(dir), _) => (TrainConfig::from_toml(&dir.join("config.toml")).map_err(|e| bad(e.to_string()))?, dir.join("checkpoint.safetensors")),
        (None, Some(f)) => {
            let beside = f.parent().map(|d| d.join("config.toml"));
            let cfg = match beside.filter(|p| p.exists()) {
                Some(p) => TrainConfig::from_toml(&p).map_err(|e| bad(e.to_string()))?,
                None => TrainConfig::default(),
            };
            (cfg, f.clone())
        }
        (None, None) => bail!(bad("give --run DIR or --checkpoint FILE")),
    };
    let spec = cfg.net_spec();
    let (tensors, _) = agent::checkpoint::read(&ckpt).map_err(|e| bad(e.to_string()))?;
    let params = agent::checkpoint::flat(&spec, &tensors, "", &ckpt.display().to_string()).map_err(|e| bad(e.to_string()))?;
    let grid = map::read_map(&args.map)?;
    let queries: Vec<(Pos, Pos)> = match &args.scen {
        Some(s) => pairs_from_scen(&grid, s, args.row)?.pairs.iter().map(|p| (p.start, p.goal)).collect(),
        None => PairTable::random(&grid, args.episodes.max(1), 1, cfg.seed)?.pairs.iter().map(|p| (p.start, p.goal)).collect(),
    };
    let limit = effective_limit(&cfg, &grid);
    let mut results = Vec::new();
    for (i, (start, goal)) in queries.iter().enumerate() {
        let reference = Reference::new(&grid, *start, *goal, cfg.preset, cfg.collision, limit)?;
        let want_trace = i == 0 && args.trace.is_some();
        let r = greedy_rollout(&spec, &params, &grid, *start, *goal, cfg.preset, cfg.collision, cfg.step_limit, &reference, want_trace)?;
        if i == 0 {
            if let Some(t) = &args.trace {
                let text: String = r.trace.iter().map(|s| serde_json::to_string(s).unwrap() + "\n").collect();
                map::movingai::write_atomic(t, text.as_bytes())?;
            }
            if let Some(png) = &args.png {
                let paths = vec![
                    StyledPath { cells: reference.astar_path.clone(), color: render::ORANGE, style: Style::Dashed },
                    StyledPath { cells: r.path.clone(), color: render::BLUE, style: Style::Solid },
                ];
                render::save_png(&render::render(&grid, Some(*start), Some(*goal), &paths, 24), png)?;
            }
        }
        results.push(r);
    }
    let n = results.len() as f64;
    let succ: Vec<_> = results.iter().filter(|r| r.success).collect();
    let mean = |f: &dyn Fn(&gridnav::agent::eval::EvalResult) -> f64, v: &[&gridnav::agent::eval::EvalResult]| {
        if v.is_empty() { f64::NAN } else { v.iter().map(|r| f(r)).sum::<f64>() / v.len() as f64 }
    };
    let all: Vec<_> = results.iter().collect();
    let obj = serde_json::json!({
        "episodes": results.len(),
        "success_rate": succ.len() as f64 / n,
        "mean_length": mean(&|r| r.length, &succ),
        "mean_optimal_length": mean(&|r| r.optimal_length, &all),
        "length_ratio": mean(&|r| r.length_ratio, &succ),
        "return": mean(&|r| r.ret, &all),
        "optimal_return": mean(&|r| r.optimal_return, &all),
        "return_regret": mean(&|r| r.return_regret, &all),
        "model": format!("{:?}", cfg.model).to_lowercase(),
        "preset": cfg.preset.name(),
        "checkpoint": ckpt.display().to_string(),
    });
    if args.json {
        println!("{obj}");
    } else {
        println!(
            "{} episode(s): success rate {:.3}, mean length {:.3} (A* {:.3}, ratio {:.3}), mean return regret {:.4}",
            results.len(),
            obj["success_rate"].as_f64().unwrap_or(f64::NAN),
            obj["mean_length"].as_f64().unwrap_or(f64::NAN),
            obj["mean_optimal_length"].as_f64().unwrap_or(f64::NAN),
            obj["length_ratio"].as_f64().unwrap_or(f64::NAN),
            obj["return_regret"].as_f64().unwrap_or(f64::NAN),
        );
    }
    Ok(())
}
