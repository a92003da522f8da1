//! `gridnav eval`: greedy rollouts of a trained net on the CPU reference, scored against A*
//! and the reward optimum. Every figure it prints is defined once, in [`EvalReport`].

use super::input::{bad, model_name, pairs_from_scen, paper_name, resolve_device, DEFAULT_MAP_NAME};
use anyhow::{bail, Result};
use clap::Args;
use gridnav::agent::checkpoint::{self, Tensor};
use gridnav::agent::eval::{greedy_rollouts, EvalResult, Query, Reference};
use gridnav::agent::{TaskRecord, TrainConfig};
use gridnav::gpu::{self, nn::GpuUpdater, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Pos};
use gridnav::nn::UpdateConfig;
use gridnav::nn::{Model, NetSpec};
use gridnav::render::{self, Style, StyledPath};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct EvalArgs {
    /// A run folder: its config.toml, checkpoint.safetensors and task (without --map: the run's
    /// own map and evaluation query).
    #[arg(long, conflicts_with = "checkpoint", required_unless_present = "checkpoint")]
    pub run: Option<PathBuf>,
    /// A checkpoint file. The network shape comes from config.toml beside it, else from the
    /// checkpoint itself (its `model` and `window` metadata and tensor shapes).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Map to evaluate on (required with --checkpoint; with --run, default: the run's map).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Scenario with the queries (every row, or --row).
    #[arg(long, requires = "map", conflicts_with = "episodes")]
    pub scen: Option<PathBuf>,
    /// Scenario row (0-based).
    #[arg(long, requires = "scen")]
    pub row: Option<usize>,
    /// Random reachable queries on --map when no scenario is given (at least 1).
    #[arg(long, requires = "map", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub episodes: Option<u32>,
    /// Draw the map with the learned and A* paths (first query).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Write one JSON object per step of the first query: x, y, window, q, q_star, action, reward, gamma.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Device of the net's forward (all queries step in lockstep, one batch per step): cpu (the
    /// reference, default), gpu, software or auto; a comma-separated list takes the first that opens.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub device: Vec<DeviceKind>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The scores of an evaluation, each defined once (the JSON keys; the text output prints the
/// same numbers with these definitions). Averages over an empty set are `None` (JSON null).
#[derive(Serialize)]
pub struct EvalReport {
    /// Number of queries.
    pub queries: usize,
    /// Queries whose greedy rollout reached the goal.
    pub successes: usize,
    /// successes / queries.
    pub success_rate: f64,
    /// Mean greedy path length over the successful queries.
    pub mean_length: Option<f64>,
    /// Mean A* length over the same successful queries.
    pub mean_astar_length: Option<f64>,
    /// Mean over the successful queries of (path length / that query's A* length).
    pub length_ratio: Option<f64>,
    /// Mean over all queries of the greedy rollout's discounted return G.
    #[serde(rename = "return")]
    pub ret: f64,
    /// Mean over all queries of V*(start), the value-iteration optimum of the same reward.
    pub optimal_return: f64,
    /// Mean over all queries of (V*(start) - G) / max(|V*(start)|, 1) (0 = reward-optimal).
    pub return_regret: f64,
    pub model: String,
    pub preset: String,
    pub map: String,
    pub checkpoint: String,
}

impl EvalReport {
    fn new(results: &[EvalResult], cfg: &TrainConfig, map: &str, ckpt: &Path) -> EvalReport {
        let succ: Vec<&EvalResult> = results.iter().filter(|r| r.success).collect();
        let mean_over = |v: &[&EvalResult], f: &dyn Fn(&EvalResult) -> f64| {
            (!v.is_empty()).then(|| v.iter().map(|r| f(r)).sum::<f64>() / v.len() as f64)
        };
        let all: Vec<&EvalResult> = results.iter().collect();
        EvalReport {
            queries: results.len(),
            successes: succ.len(),
            success_rate: succ.len() as f64 / results.len().max(1) as f64,
            mean_length: mean_over(&succ, &|r| r.length),
            mean_astar_length: mean_over(&succ, &|r| r.optimal_length),
            length_ratio: mean_over(&succ, &|r| r.length_ratio),
            ret: mean_over(&all, &|r| r.ret).unwrap_or(0.0),
            optimal_return: mean_over(&all, &|r| r.optimal_return).unwrap_or(0.0),
            return_regret: mean_over(&all, &|r| r.return_regret).unwrap_or(0.0),
            model: model_name(cfg.model).to_string(),
            preset: cfg.preset.name().to_string(),
            map: map.to_string(),
            checkpoint: ckpt.display().to_string(),
        }
    }

    fn print(&self) {
        println!(
            "{} quer{} on {}: {} reached the goal (success rate {:.3})",
            self.queries,
            if self.queries == 1 { "y" } else { "ies" },
            self.map,
            self.successes,
            self.success_rate
        );
        match (self.mean_length, self.mean_astar_length, self.length_ratio) {
            (Some(l), Some(a), Some(r)) => println!(
                "over the {} successful: mean length {l:.3} vs mean A* length {a:.3}; length ratio {r:.3} (mean of each path's length / its A* length)",
                self.successes
            ),
            _ => println!("no query reached the goal: no length or length ratio"),
        }
        println!(
            "over all {}: mean return {:.3} vs mean V*(start) {:.3}; mean return regret {:.4} ((V*(start) - return) / max(|V*(start)|, 1); 0 = reward-optimal, preset {})",
            self.queries,
            self.ret,
            self.optimal_return,
            clean_zero(self.return_regret),
            self.preset
        );
    }
}

/// -0.0 and rounding noise below the printed precision print as 0.
fn clean_zero(x: f64) -> f64 {
    if x.abs() < 5e-5 {
        0.0
    } else {
        x
    }
}

pub fn run(args: EvalArgs) -> Result<()> {
    let (cfg, ckpt) = match (&args.run, &args.checkpoint) {
        (Some(dir), _) => (TrainConfig::from_toml(&dir.join("config.toml"))?, dir.join("checkpoint.safetensors")),
        (None, Some(f)) => {
            let beside = f.parent().map(|d| d.join("config.toml")).filter(|p| p.exists());
            let cfg = match beside {
                Some(p) => TrainConfig::from_toml(&p)?,
                None => TrainConfig::default(),
            };
            (cfg, f.clone())
        }
        (None, None) => bail!(bad("give --run DIR or --checkpoint FILE")),
    };
    if !ckpt.exists() {
        bail!(bad(format!("{}: no such checkpoint (a run writes checkpoint.safetensors at its first log)", ckpt.display())));
    }
    let (tensors, meta) = checkpoint::read(&ckpt)?;
    let file = ckpt.display().to_string();
    let spec = match (&args.run, ckpt.parent().map(|d| d.join("config.toml")).filter(|p| p.exists())) {
        (None, None) => spec_from_checkpoint(&tensors, &meta, &file)?,
        _ => cfg.net_spec(),
    };
    let cfg = TrainConfig { model: spec.model, window: spec.window, layers: spec.layers, hidden: spec.hidden, ..cfg };
    let params = checkpoint::flat(&spec, &tensors, "", &file)?;
    if let Some(i) = params.iter().position(|v| !v.is_finite()) {
        bail!(bad(format!(
            "{file}: parameter {i} is {}: the net is not usable (it diverged before this checkpoint was written)",
            params[i]
        )));
    }

    // the map and the queries: --map with --scen or random --episodes, else the run's own
    let (map_name, grid, queries): (String, Grid, Vec<(Pos, Pos)>) = match (&args.map, &args.run) {
        (Some(path), _) => {
            let grid = map::read_map(path)?;
            let queries = match &args.scen {
                Some(s) => pairs_from_scen(&grid, s, args.row)?.pairs.iter().map(|p| (p.start, p.goal)).collect(),
                None => PairTable::random(&grid, args.episodes.unwrap_or(1) as usize, 1, cfg.seed)?
                    .pairs
                    .iter()
                    .map(|p| (p.start, p.goal))
                    .collect(),
            };
            (path.display().to_string(), grid, queries)
        }
        (None, Some(dir)) => {
            let (_, maps) = TaskRecord::read(dir)?;
            let (name, grid, table) = maps.into_iter().next().expect("a task record has a map");
            let first = table.pairs[0];
            (name, grid, vec![(first.start, first.goal)])
        }
        (None, None) => bail!(bad(format!("--checkpoint needs --map (a map to evaluate on, e.g. {DEFAULT_MAP_NAME})"))),
    };

    let qs: Vec<Query> = queries.iter().map(|(start, goal)| Query::new(&grid, *start, *goal, &cfg)).collect();
    let references = qs.iter().map(Reference::new).collect::<Result<Vec<_>, _>>()?;
    let pairs: Vec<(Query, &Reference)> = qs.iter().copied().zip(references.iter()).collect();
    let results = match resolve_device(&args.device)? {
        gpu::Selected::Cpu => {
            let mut forward = |w: &[f32]| Ok(gridnav::nn::cpu::forward(&spec, &params, w, None));
            greedy_rollouts(&spec, &mut forward, &pairs, args.trace.is_some())?
        }
        gpu::Selected::Wgpu(ctx) => {
            let net = GpuUpdater::new(&ctx, &spec, UpdateConfig::default(), 1, &params)?;
            let mut forward = |w: &[f32]| Ok(net.forward(&ctx, w)?);
            greedy_rollouts(&spec, &mut forward, &pairs, args.trace.is_some())?
        }
    };
    let (first, reference) = (&results[0], &references[0]);
    if let Some(t) = &args.trace {
        let text: String = first.trace.iter().map(|s| serde_json::to_string(s).expect("trace serialises") + "\n").collect();
        map::movingai::write_atomic(t, text.as_bytes())?;
    }
    if let Some(png) = &args.png {
        let (start, goal) = queries[0];
        let paths = vec![
            ("A* shortest".to_string(), StyledPath { cells: reference.astar_path.clone(), color: render::ORANGE, style: Style::Dashed }),
            (
                format!("{} (greedy)", paper_name(cfg.model)),
                StyledPath { cells: first.path.clone(), color: render::BLUE, style: Style::Solid },
            ),
        ];
        render::save_png(&render::render_with_legend(&grid, Some(start), Some(goal), &paths, 24), png)?;
    }
    let report = EvalReport::new(&results, &cfg, &map_name, &ckpt);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        report.print();
    }
    Ok(())
}

/// The net of a bare checkpoint: `model` from its metadata, the GRU's layers and hidden size
/// from the tensor shapes, the window from its metadata (the mlp's also from fc1's input).
fn spec_from_checkpoint(tensors: &[Tensor], meta: &BTreeMap<String, String>, file: &str) -> Result<NetSpec> {
    let shape = |name: &str| tensors.iter().find(|t| t.name == name).map(|t| t.shape.clone());
    let model = match meta.get("model").map(String::as_str) {
        Some("gru") => Model::Gru,
        Some("mlp") => Model::Mlp,
        Some(other) => bail!(bad(format!("{file}: metadata model `{other}` is not gru or mlp"))),
        None if shape("gru.weight_ih_l0").is_some() => Model::Gru,
        None => Model::Mlp,
    };
    let obs = gridnav::env::OBS_DIM;
    let window_meta = meta.get("window").and_then(|w| w.parse::<usize>().ok());
    match model {
        Model::Mlp => {
            let input = shape("fc1.weight")
                .and_then(|s| s.get(1).copied())
                .ok_or_else(|| bad(format!("{file}: no fc1.weight: not a gridnav net")))?;
            if input % obs != 0 {
                bail!(bad(format!("{file}: fc1.weight takes {input} inputs, not a multiple of the {obs} observation features")));
            }
            Ok(NetSpec::mlp(obs, window_meta.unwrap_or(input / obs)))
        }
        Model::Gru => {
            let layers = (0..).take_while(|l| shape(&format!("gru.weight_ih_l{l}")).is_some()).count();
            let hidden = shape("gru.weight_hh_l0")
                .and_then(|s| s.get(1).copied())
                .ok_or_else(|| bad(format!("{file}: no gru.weight_hh_l0: not a gridnav GRU net")))?;
            let Some(window) = window_meta else {
                bail!(bad(format!("{file}: the checkpoint does not record its observation window; evaluate it with --run (its run folder) or put its config.toml beside it")));
            };
            Ok(NetSpec::gru(obs, window, layers, hidden))
        }
    }
}
