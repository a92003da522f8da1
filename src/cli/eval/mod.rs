//! `gridnav eval`: greedy rollouts of a trained net on the CPU env, scored against A* and the
//! reward optimum: on one map (`--map`, or the run's own task) or over a suite of maps
//! (`--maps GLOB`, [`suite`]). Every figure it prints is defined once, in
//! [`gridnav::agent::eval::Scores`].

mod suite;

use super::input::{bad, model_name, pairs_from_scen, paper_name, resolve_device, DEFAULT_MAP_NAME};
use anyhow::{bail, Result};
use clap::Args;
use gridnav::agent::checkpoint::{self, Tensor};
use gridnav::agent::eval::{greedy_rollouts, EvalResult, Query, Reference, Scores};
use gridnav::agent::{TaskRecord, TrainConfig};
use gridnav::env::{check_patch, input_dim, MAX_PATCH};
use gridnav::gpu::{self, nn::GpuUpdater, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Movers, Pos};
use gridnav::nn::UpdateConfig;
use gridnav::nn::{Model, NetSpec};
use gridnav::render::{self, Style, StyledPath};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct EvalArgs {
    /// A run folder: its config.toml, checkpoint.safetensors and task (without --map or --maps:
    /// the run's own map and evaluation query).
    #[arg(long, conflicts_with = "checkpoint", required_unless_present = "checkpoint")]
    pub run: Option<PathBuf>,
    /// A checkpoint file. The network shape comes from config.toml beside it, else from the
    /// checkpoint itself (its `model` and `window` metadata and tensor shapes).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Map to evaluate on (required with --checkpoint unless --maps is given; with --run,
    /// default: the run's map).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// The evaluation suite: every map matching GLOB (wildcards in the file name), with the
    /// queries of --scen or --queries; writes one JSON line per query and a summary to --out.
    #[arg(long, value_name = "GLOB", conflicts_with_all = ["map", "episodes", "row", "png", "trace", "gif"])]
    pub maps: Option<String>,
    /// With --map: the scenario file with the queries (every row, or --row). With --maps: no
    /// value; each map's queries are the rows of its `<map>.scen` beside it.
    #[arg(long, num_args = 0..=1, value_name = "FILE", conflicts_with = "episodes")]
    pub scen: Option<Option<PathBuf>>,
    /// Scenario row (0-based).
    #[arg(long, requires = "scen")]
    pub row: Option<usize>,
    /// Random reachable queries on --map when no scenario is given (at least 1).
    #[arg(long, requires = "map", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub episodes: Option<u32>,
    /// With --maps: K random reachable queries per map (start != goal), drawn from --seed.
    #[arg(long, value_name = "K", requires = "maps", conflicts_with = "scen", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub queries: Option<u32>,
    /// With --maps: seed of the --queries draws (map i of the sorted glob draws with seed + i).
    /// Default 0.
    #[arg(long, requires = "queries")]
    pub seed: Option<u64>,
    /// With --maps: keep only the queries whose A* length is at most L (an error when none is left).
    #[arg(long, value_name = "L", requires = "maps")]
    pub max_optimal: Option<f64>,
    /// With --maps: write DIR/queries.jsonl (one JSON object per query) and DIR/summary.json.
    #[arg(long, value_name = "DIR", requires = "maps")]
    pub out: Option<PathBuf>,
    /// With --maps: one PNG per map, DIR/<map name>.png: its first --png-per-map queries side by
    /// side, each with the greedy path and the A* path.
    #[arg(long, value_name = "DIR", requires = "maps")]
    pub png_dir: Option<PathBuf>,
    /// Queries drawn per map with --png-dir (default 4).
    #[arg(long, value_name = "K", requires = "png_dir", value_parser = clap::value_parser!(u32).range(1..=64))]
    pub png_per_map: Option<u32>,
    /// Draw the map with the learned and A* paths (first query).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Animate the first query's greedy rollout (its path cells, one frame per step) to this GIF,
    /// with the map's movers when it has a `<map>.movers` sidecar.
    #[arg(long)]
    pub gif: Option<PathBuf>,
    /// Write one JSON object per step of the first query: x, y, window, q, q_star, action, reward, gamma.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Device of the net's forward (all queries step in lockstep, one batch per step): cpu (the
    /// reference, default), gpu, software or auto; a comma-separated list takes the first that opens.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub device: Vec<DeviceKind>,
    /// With --maps: also walk every query with the free-space replanner (A* replanned each step
    /// on what the robot has sensed so far, unknown cells free) sensing what the net senses (its
    /// rays and occupancy patch): the classical reference for the same local view, in
    /// summary.json under `freespace` (all, per map, per bucket). Static maps only.
    #[arg(long, requires = "maps")]
    pub freespace: bool,
    /// With --freespace: the replanner senses a K x K patch (0 or odd, at most 31) besides the
    /// rays in place of the net's: what another view would allow on the same queries.
    #[arg(long, value_name = "K", requires = "freespace")]
    pub freespace_patch: Option<u32>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A trained net ready to evaluate: the run's config (its net fields set from the checkpoint's
/// net), the net and its parameters.
pub struct Net {
    pub cfg: TrainConfig,
    pub spec: NetSpec,
    pub params: Vec<f32>,
    pub checkpoint: PathBuf,
}

/// The scores of an evaluation on one map ([`Scores`]) and what was evaluated.
#[derive(Serialize)]
pub struct EvalReport {
    #[serde(flatten)]
    pub scores: Scores,
    pub model: String,
    pub preset: String,
    pub map: String,
    pub checkpoint: String,
}

impl EvalReport {
    fn new(results: &[EvalResult], cfg: &TrainConfig, map: &str, ckpt: &Path) -> EvalReport {
        EvalReport {
            scores: Scores::of(results),
            model: model_name(cfg.model).to_string(),
            preset: cfg.preset.name().to_string(),
            map: map.to_string(),
            checkpoint: ckpt.display().to_string(),
        }
    }

    fn print(&self) {
        let s = &self.scores;
        println!(
            "{} quer{} on {}: {} reached the goal (success rate {:.3})",
            s.queries,
            if s.queries == 1 { "y" } else { "ies" },
            self.map,
            s.successes,
            s.success_rate.unwrap_or(0.0)
        );
        match (s.mean_length, s.mean_astar_length, s.length_ratio) {
            (Some(l), Some(a), Some(r)) => println!(
                "over the {} successful: mean length {l:.3} vs mean A* length {a:.3}; length ratio {r:.3} (mean of each path's length / its A* length)",
                s.successes
            ),
            _ => println!("no query reached the goal: no length or length ratio"),
        }
        if let (Some(ret), Some(opt), Some(regret)) = (s.ret, s.optimal_return, s.return_regret) {
            println!(
                "over all {}: mean return {ret:.3} vs mean V*(start) {opt:.3}; mean return regret {:.4} ((V*(start) - return) / max(|V*(start)|, 1); 0 = reward-optimal, preset {})",
                s.queries,
                clean_zero(regret),
                self.preset
            );
        }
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
    if args.maps.is_none() {
        let suite_only = [
            (args.queries.is_some(), "--queries"),
            (args.seed.is_some(), "--seed"),
            (args.max_optimal.is_some(), "--max-optimal"),
            (args.out.is_some(), "--out"),
            (args.png_dir.is_some(), "--png-dir"),
        ];
        if let Some((_, flag)) = suite_only.iter().find(|(given, _)| *given) {
            bail!(bad(format!("{flag} belongs to the evaluation suite: give --maps GLOB (with --map, use --episodes or --scen FILE)")));
        }
    }
    let net = load_net(&args)?;
    if let Some(pattern) = &args.maps {
        return suite::run(&args, &net, pattern);
    }
    let Net { cfg, checkpoint: ckpt, .. } = &net;

    // the map and the queries: --map with --scen or random --episodes, else the run's own
    // a map's movers: its `<map>.movers` sidecar, or the run's recorded copy
    let (map_name, grid, movers, queries): (String, Grid, Movers, Vec<(Pos, Pos)>) = match (&args.map, &args.run) {
        (Some(path), _) => {
            let (grid, movers) = map::movers_for(path)?;
            let movers = movers.unwrap_or_default();
            let queries = match &args.scen {
                Some(Some(s)) => pairs_from_scen(&grid, s, args.row)?.pairs.iter().map(|p| (p.start, p.goal)).collect(),
                Some(None) => {
                    bail!(bad("--scen needs a scenario file with --map (without a file it means each map's <map>.scen, with --maps)"))
                }
                None => random_queries(&grid, &movers, args.episodes.unwrap_or(1) as usize, cfg)?,
            };
            (path.display().to_string(), grid, movers, queries)
        }
        (None, Some(dir)) => {
            if args.scen.is_some() {
                bail!(bad("--scen needs --map (the map its rows belong to), or --maps for each map's <map>.scen"));
            }
            let (_, maps, _, movers) = TaskRecord::read_with_movers(dir)?;
            let (name, grid, table) = maps.into_iter().next().expect("a task record has a map");
            let first = table.pairs[0];
            (name, grid, movers.into_iter().next().unwrap_or_default(), vec![(first.start, first.goal)])
        }
        (None, None) => bail!(bad(format!("--checkpoint needs --map (a map to evaluate on, e.g. {DEFAULT_MAP_NAME}) or --maps GLOB"))),
    };

    let qs: Vec<Query> = queries.iter().map(|(start, goal)| Query::new(&grid, *start, *goal, cfg).with_movers(&movers)).collect();
    let references = qs.iter().map(Reference::new).collect::<Result<Vec<_>, _>>()?;
    let pairs: Vec<(Query, &Reference)> = qs.iter().copied().zip(references.iter()).collect();
    let results = rollouts(&args.device, &net, &pairs, args.trace.is_some())?;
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
    if let Some(gif) = &args.gif {
        let side = map::movers::sidecar_path(Path::new(&map_name));
        let movers = if side.exists() { Some(map::read_movers(&side, &grid)?) } else { None };
        let frames = render::anim::frames(&grid, movers.as_ref(), &first.path, Some(queries[0].1), 24);
        render::save_gif(&frames, render::anim::GIF_DELAY_MS, gif)?;
    }
    let report = EvalReport::new(&results, cfg, &map_name, ckpt);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        report.print();
    }
    Ok(())
}

/// `count` random reachable queries on `grid` from the run's seed; among `movers` only those the
/// env can play (a start free at step 0, the goal reached by space-time A* within the step
/// limit; an error when none is).
fn random_queries(grid: &Grid, movers: &Movers, count: usize, cfg: &TrainConfig) -> Result<Vec<(Pos, Pos)>> {
    let draw = if movers.is_empty() { count } else { count * 4 };
    let mut pairs = PairTable::random(grid, draw, 1, cfg.seed)?.pairs;
    if !movers.is_empty() {
        pairs.retain(|p| gridnav::agent::task::fits_movers(grid, movers, p.start, p.goal, cfg).is_ok());
        if pairs.is_empty() {
            bail!(bad(format!("no random query on this map fits its {} movers", movers.len())));
        }
        pairs.truncate(count);
    }
    Ok(pairs.iter().map(|p| (p.start, p.goal)).collect())
}

/// The net of `--run` or `--checkpoint`, checked (finite parameters).
fn load_net(args: &EvalArgs) -> Result<Net> {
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
    let (spec, patch, visits, route) = match (&args.run, ckpt.parent().map(|d| d.join("config.toml")).filter(|p| p.exists())) {
        (None, None) => spec_from_checkpoint(&tensors, &meta, &file)?,
        _ => {
            // the config's observation must be the one the net was trained on
            if let Some(d) = input_width(&tensors) {
                let want = input_dim(cfg.patch, cfg.visits, cfg.route);
                if d != want {
                    bail!(bad(format!(
                        "{file}: the net reads {d} observation floats ({}), but its config.toml has patch = {}, visits = {} and route = {} (11 + patch^2 + visits^2, + 8 with the route = {want} floats)",
                        describe_width(d, meta_visits(&meta, &file)?, meta_route(&meta)),
                        cfg.patch,
                        cfg.visits,
                        cfg.route,
                    )));
                }
            }
            (cfg.net_spec(), cfg.patch, cfg.visits, cfg.route)
        }
    };
    let cfg = TrainConfig { model: spec.model, window: spec.window, layers: spec.layers, hidden: spec.hidden, patch, visits, route, ..cfg };
    let params = checkpoint::flat(&spec, &tensors, "", &file)?;
    if let Some(i) = params.iter().position(|v| !v.is_finite()) {
        bail!(bad(format!(
            "{file}: parameter {i} is {}: the net is not usable (it diverged before this checkpoint was written)",
            params[i]
        )));
    }
    Ok(Net { cfg, spec, params, checkpoint: ckpt })
}

/// Greedy rollouts of `queries` in lockstep with the net's forward on the first device of
/// `device` that opens; `trace` records the first query's steps.
fn rollouts(device: &[DeviceKind], net: &Net, queries: &[(Query, &Reference)], trace: bool) -> Result<Vec<EvalResult>> {
    let (spec, params) = (&net.spec, &net.params);
    Ok(match resolve_device(device)? {
        gpu::Selected::Cpu => {
            let mut forward = |w: &[f32]| Ok(gridnav::nn::cpu::forward(spec, params, w, None));
            greedy_rollouts(spec, &mut forward, queries, trace)?
        }
        gpu::Selected::Wgpu(ctx) => {
            let gpu_net = GpuUpdater::new(&ctx, spec, UpdateConfig::default(), 1, params)?;
            let mut forward = |w: &[f32]| Ok(gpu_net.forward(&ctx, w)?);
            greedy_rollouts(spec, &mut forward, queries, trace)?
        }
    })
}

/// The observation floats D the net's first layer reads (`gru.weight_ih_l0` or the mlp's
/// `fc1.weight`: `[rows, D]`), if the checkpoint has that tensor.
fn input_width(tensors: &[Tensor]) -> Option<usize> {
    let first = tensors.iter().find(|t| t.name == "gru.weight_ih_l0").or_else(|| tensors.iter().find(|t| t.name == "fc1.weight"))?;
    first.shape.get(1).copied()
}

/// The patch side k of an input of `d` = 11 + k^2 + v^2 (+ 8 with the route) floats with visit
/// marks of side `v`, when k is one the env supports (and the route has a patch).
fn patch_of_width(d: usize, visits: u32, route: bool) -> Option<u32> {
    (0..=MAX_PATCH).filter(|&k| check_patch(k).is_ok() && (k > 0 || !route)).find(|&k| input_dim(k, visits, route) == d)
}

/// Whether a checkpoint's metadata says its observation has the route (`route`; none: false,
/// the checkpoints written before the route existed).
fn meta_route(meta: &BTreeMap<String, String>) -> bool {
    meta.get("route").is_some_and(|r| r == "true")
}

/// The side of the visit marks a checkpoint's metadata records (`visits`; none: 0, the
/// checkpoints written before visit marks existed).
fn meta_visits(meta: &BTreeMap<String, String>, file: &str) -> Result<u32> {
    match meta.get("visits") {
        None => Ok(0),
        Some(m) => match m.parse::<u32>().ok().filter(|v| gridnav::env::check_visits(*v).is_ok()) {
            Some(v) => Ok(v),
            None => bail!(bad(format!(
                "{file}: the metadata says visits = {m}, which is not 0 or an odd side 3 ..= {}",
                gridnav::env::MAX_VISITS
            ))),
        },
    }
}

/// What an input width `d` means with visit marks of side `visits`: "11 floats, no occupancy
/// patch", "11 floats and a 5x5 occupancy patch", "11 floats and 3x3 visit marks", "11 floats
/// and a 5x5 occupancy patch and 3x3 visit marks", or that it is no supported patch.
fn describe_width(d: usize, visits: u32, route: bool) -> String {
    let mut marks = if visits > 0 { format!(" and {visits}x{visits} visit marks") } else { String::new() };
    if route {
        marks.push_str(" and the route (8 floats)");
    }
    match patch_of_width(d, visits, route) {
        Some(0) if visits == 0 => "11 floats, no occupancy patch".to_string(),
        Some(0) => format!("11 floats{marks}"),
        Some(k) => format!("11 floats and a {k}x{k} occupancy patch{marks}"),
        None if visits == 0 => format!("not 11 + k^2 for a patch side k of 0 or odd 3 ..= {MAX_PATCH}"),
        None => format!("not 11 + k^2 + {} for a patch side k of 0 or odd 3 ..= {MAX_PATCH} and visits = {visits}", visits * visits),
    }
}

/// The net of a bare checkpoint and its patch side: `model` from its metadata, the GRU's layers
/// and hidden size from the tensor shapes, the window from its metadata (the mlp's also from
/// fc1's input), the observation width D = 11 + k^2 from the first layer's input (and the
/// metadata `patch`, when there is one, must agree), less the visit marks' v^2 of the metadata
/// `visits` (none: 0). Returns the net, its patch side and its visit marks' side.
fn spec_from_checkpoint(tensors: &[Tensor], meta: &BTreeMap<String, String>, file: &str) -> Result<(NetSpec, u32, u32, bool)> {
    let shape = |name: &str| tensors.iter().find(|t| t.name == name).map(|t| t.shape.clone());
    let model = match meta.get("model").map(String::as_str) {
        Some("gru") => Model::Gru,
        Some("mlp") => Model::Mlp,
        Some(other) => bail!(bad(format!("{file}: metadata model `{other}` is not gru or mlp"))),
        None if shape("gru.weight_ih_l0").is_some() => Model::Gru,
        None => Model::Mlp,
    };
    let obs = input_width(tensors).ok_or_else(|| bad(format!("{file}: no gru.weight_ih_l0 or fc1.weight: not a gridnav net")))?;
    let (visits, route) = (meta_visits(meta, file)?, meta_route(meta));
    let Some(patch) = patch_of_width(obs, visits, route) else {
        bail!(bad(format!("{file}: the net reads {obs} observation floats, {}", describe_width(obs, visits, route))));
    };
    if let Some(m) = meta.get("patch") {
        if m.parse::<u32>().ok() != Some(patch) {
            bail!(bad(format!(
                "{file}: the metadata says patch = {m}, but the net reads {obs} observation floats ({})",
                describe_width(obs, visits, route)
            )));
        }
    }
    let window_meta = meta.get("window").and_then(|w| w.parse::<usize>().ok());
    // the fully connected width is fc1's output size (64 in the paper's nets)
    let fc =
        shape("fc1.weight").and_then(|s| s.first().copied()).ok_or_else(|| bad(format!("{file}: no fc1.weight: not a gridnav net")))?;
    let spec = match model {
        Model::Mlp => {
            let input = shape("fc1.weight")
                .and_then(|s| s.get(1).copied())
                .ok_or_else(|| bad(format!("{file}: no fc1.weight: not a gridnav net")))?;
            if input % obs != 0 {
                bail!(bad(format!("{file}: fc1.weight takes {input} inputs, not a multiple of the {obs} observation features")));
            }
            NetSpec::mlp(obs, window_meta.unwrap_or(input / obs))
        }
        Model::Gru => {
            let layers = (0..).take_while(|l| shape(&format!("gru.weight_ih_l{l}")).is_some()).count();
            let hidden = shape("gru.weight_hh_l0")
                .and_then(|s| s.get(1).copied())
                .ok_or_else(|| bad(format!("{file}: no gru.weight_hh_l0: not a gridnav GRU net")))?;
            let Some(window) = window_meta else {
                bail!(bad(format!("{file}: the checkpoint does not record its observation window; evaluate it with --run (its run folder) or put its config.toml beside it")));
            };
            NetSpec::gru(obs, window, layers, hidden)
        }
    };
    Ok((NetSpec { fc, ..spec }, patch, visits, route))
}
