//! `gridnav train`: argument handling, the run folder, progress and the summary. The loop
//! itself is [`gridnav::agent::train`].

use super::clock;
use super::input::{bad, glob_maps, model_name, pairs_from_scen, resolve_device, DEFAULT_MAP, DEFAULT_MAP_NAME, DEFAULT_SCEN};
use anyhow::{bail, Result};
use clap::{parser::ValueSource, ArgMatches, Args};
use gridnav::agent::eval::{Query, Reference};
use gridnav::agent::task::{GenerateRecord, TaskMaps, Validation};
use gridnav::agent::train::RunDir;
use gridnav::agent::{self, TaskRecord, TrainConfig, TrainTask};
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Movers, Pos};
use gridnav::render::{self, Style, StyledPath};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct TrainArgs {
    /// A TOML file with any of the config fields below (flags given here override it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Map to train on (default: the shipped maps/paper-20x20-20.map with its scenario).
    #[arg(long, conflicts_with = "maps")]
    pub map: Option<PathBuf>,
    /// Scenario with the start and goal (with --map; without it, random reachable pairs).
    #[arg(long, requires = "map")]
    pub scen: Option<PathBuf>,
    /// Scenario row (0-based).
    #[arg(long, default_value_t = 0)]
    pub row: usize,
    /// Train on several maps at once: a glob such as 'maps/paper-20x20-*.map' (`*` and `?` in
    /// the file name); each map's `<map>.scen` gives its pairs when present.
    #[arg(long)]
    pub maps: Option<String>,
    /// Device: auto (a hardware GPU if there is one, else cpu), gpu, software or cpu; a
    /// comma-separated list (gpu,cpu) takes the first that opens.
    #[arg(long, value_enum, value_delimiter = ',', env = "GRIDNAV_DEVICE", default_value = "auto")]
    pub device: Vec<DeviceKind>,
    /// Run folder (default: runs/<preset>-<model>-seed<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in this folder (its config.toml, task.json, resume.safetensors and
    /// metrics.csv); the task is the run's own, flags that would change it are errors.
    #[arg(long, conflicts_with_all = ["out", "overwrite"])]
    pub resume: Option<PathBuf>,
    /// Replace the run that --out holds (without it, a folder that holds a run is refused).
    #[arg(long, requires = "out")]
    pub overwrite: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub cfg: TrainConfig,
}

/// The config: defaults < --config file (or the resumed run's config.toml) < flags given.
fn resolve_config(args: &TrainArgs, matches: &ArgMatches) -> Result<TrainConfig> {
    let file = match (&args.resume, &args.config) {
        (Some(dir), _) => Some(dir.join("config.toml")),
        (None, Some(f)) => Some(f.clone()),
        _ => None,
    };
    let Some(file) = file else { return Ok(args.cfg.clone()) };
    let base = TrainConfig::from_toml(&file).map_err(|e| bad(e.to_string()))?;
    let mut table = toml::Value::try_from(&base)?;
    let flags = toml::Value::try_from(&args.cfg)?;
    let cmd = TrainConfig::augment_args(clap::Command::new("x"));
    for arg in cmd.get_arguments() {
        let id = arg.get_id().as_str();
        if matches!(matches.value_source(id), Some(ValueSource::CommandLine) | Some(ValueSource::EnvVariable)) {
            // `generate.count` is the key `count` of the table `generate`
            let (path, key) = id.rsplit_once('.').map_or((None, id), |(p, k)| (Some(p), k));
            let (into, from) = match path {
                None => (table.as_table_mut(), flags.as_table()),
                Some(p) => (table.get_mut(p).and_then(|t| t.as_table_mut()), flags.get(p).and_then(|t| t.as_table())),
            };
            if let (Some(t), Some(v)) = (into, from.and_then(|f| f.get(key))) {
                t.insert(key.to_string(), v.clone());
            }
        }
    }
    Ok(table.try_into()?)
}

/// The config fields that define a run's task (a resumed run cannot change them).
const TASK_FLAGS: [&str; 11] = [
    "generate.count",
    "generate.size_min",
    "generate.size_max",
    "generate.coverage_min",
    "generate.coverage_max",
    "generate.refresh",
    "generate.curriculum_distance",
    "generate.curriculum_iterations",
    "pairs_per_map",
    "pair_distance_min",
    "pair_distance_max",
];

/// How a run on generated maps is described in messages and task.json.
fn generated_source(cfg: &TrainConfig) -> String {
    let g = &cfg.generate;
    let refresh = if g.refresh > 0 { format!("new ones every {} iterations", g.refresh) } else { "one generation".to_string() };
    let curriculum = if g.curriculum_distance > 0.0 {
        format!(", pair lengths up to {} rising to the full range over {} iterations", g.curriculum_distance, g.curriculum_iterations)
    } else {
        String::new()
    };
    format!(
        "{} generated maps ({}..={} cells a side, coverage {}..{}, {refresh}, {} pairs each{curriculum})",
        g.count, g.size_min, g.size_max, g.coverage_min, g.coverage_max, cfg.pairs_per_map
    )
}

/// The task the flags ask for, before exploring starts: (its description, the maps with the
/// pairs they were given, each map's movers from its `<map>.movers` sidecar when there is one:
/// empty when no map has one).
fn task_from_flags(args: &TrainArgs, cfg: &TrainConfig) -> Result<(String, TaskMaps, Vec<Movers>)> {
    let mut maps = Vec::new();
    let mut movers = Vec::new();
    let source;
    if let Some(pattern) = &args.maps {
        source = format!("--maps {pattern}");
        for path in glob_maps(pattern)? {
            let (grid, set) = map::movers_for(&path)?;
            movers.push(set.unwrap_or_default());
            let scen = PathBuf::from(format!("{}.scen", path.display()));
            let table = if scen.exists() {
                pairs_from_scen(&grid, &scen, None)?
            } else {
                let seed = map::generate::stream_seed(cfg.seed, map::generate::SeedStream::Train, 0, maps.len() as u64);
                let table = PairTable::in_range(&grid, cfg.pair_range(), seed).map_err(|e| bad(format!("{}: {e}", path.display())))?.0;
                fitting(table, &grid, movers.last().expect("pushed above"), cfg)
            };
            maps.push((path.display().to_string(), grid, table));
        }
    } else if let Some(path) = &args.map {
        let (grid, set) = map::movers_for(path)?;
        movers.push(set.unwrap_or_default());
        let table = match &args.scen {
            Some(s) => {
                source = format!("--map {} --scen {} --row {}", path.display(), s.display(), args.row);
                pairs_from_scen(&grid, s, Some(args.row))?
            }
            None => {
                source = format!("--map {} (256 random pairs from seed {})", path.display(), cfg.seed);
                let table = PairTable::random(&grid, 256, ((grid.width().min(grid.height())) / 2) as u32, cfg.seed)?;
                fitting(table, &grid, movers.last().expect("pushed above"), cfg)
            }
        };
        maps.push((path.display().to_string(), grid, table));
    } else {
        source = format!("the default map {DEFAULT_MAP_NAME} and row 0 of its scenario");
        let grid = map::movingai::parse_map(DEFAULT_MAP_NAME, DEFAULT_MAP.as_bytes())?;
        let rows = map::movingai::parse_scen("maps/paper-20x20-20.map.scen", DEFAULT_SCEN.as_bytes())?;
        let table = PairTable::fixed(&grid, rows[0].start, rows[0].goal)?;
        maps.push((DEFAULT_MAP_NAME.to_string(), grid, table));
        movers.push(Movers::default());
    }
    if movers.iter().all(|m| m.is_empty()) {
        movers.clear();
    }
    Ok((source, maps, movers))
}

/// The random pairs of `table` the env can play among `movers` ([`agent::task::fits_movers`]),
/// so the first that fits becomes the evaluation query (scenario rows are kept as given: a row
/// that does not fit is an error).
fn fitting(mut table: PairTable, grid: &Grid, movers: &Movers, cfg: &TrainConfig) -> PairTable {
    if !movers.is_empty() {
        table.pairs.retain(|p| agent::task::fits_movers(grid, movers, p.start, p.goal, cfg).is_ok());
    }
    table
}

/// The task over `maps` (see [`TrainTask::new`]).
pub fn finish_task(maps: Vec<(String, Grid, PairTable)>, cfg: &TrainConfig) -> Result<TrainTask> {
    Ok(TrainTask::new(maps, cfg)?)
}

/// The task over `maps` among their `movers` (empty: none; see [`TrainTask::with_movers`]).
fn finish_task_with_movers(maps: Vec<(String, Grid, PairTable)>, movers: Vec<Movers>, cfg: &TrainConfig) -> Result<TrainTask> {
    if movers.is_empty() {
        return finish_task(maps, cfg);
    }
    Ok(TrainTask::with_movers(maps, movers, cfg)?)
}

/// A resumed run trains among the movers it recorded: a map of the run (named by the path it
/// was given) whose `<map>.movers` on disk now says otherwise (changed, added or removed) is an
/// error. Maps no longer on disk are not compared (the run's copies are what it trains on).
fn check_sidecars(dir: &Path, maps: &TaskMaps, recorded: &[Movers]) -> Result<()> {
    for (i, (name, grid, _)) in maps.iter().enumerate() {
        let path = Path::new(name);
        if !path.is_file() {
            continue;
        }
        let want = recorded.get(i).cloned().unwrap_or_default();
        let side = map::movers::sidecar_path(path);
        let now = if side.exists() { map::read_movers(&side, grid).map_err(|e| bad(e.to_string()))? } else { Movers::default() };
        if now != want {
            bail!(bad(format!(
                "--resume {}: the run trained on {name} with {} movers (recorded in its task folder), but {} now {}: \
                 a resumed run keeps its movers (restore the sidecar, or start a new run with --out)",
                dir.display(),
                want.len(),
                side.display(),
                if side.exists() { format!("holds {} other movers", now.len()) } else { "does not exist".to_string() }
            )));
        }
    }
    Ok(())
}

/// The folder of a new run, locked: `--out DIR` (refused if it holds a run, unless
/// `--overwrite`), else the first free one of `runs/<preset>-<model>-seed<S>`, `...-2`, `...-3`.
fn open_new_run(args: &TrainArgs, cfg: &TrainConfig) -> Result<RunDir> {
    if let Some(out) = &args.out {
        let run = RunDir::create(out)?;
        if let Some(file) = run.holds_run() {
            if !args.overwrite {
                bail!(bad(format!(
                    "{} holds a run (it has {file}): continue it with --resume {}, replace it with --overwrite, or choose another --out",
                    out.display(),
                    out.display()
                )));
            }
            run.clear()?;
        }
        return Ok(run);
    }
    let base = format!("runs/{}-{}-seed{}", cfg.preset, model_name(cfg.model), cfg.seed);
    for k in 1.. {
        let dir = if k == 1 { PathBuf::from(&base) } else { PathBuf::from(format!("{base}-{k}")) };
        if dir.exists() && std::fs::read_dir(&dir).map(|mut d| d.next().is_some()).unwrap_or(true) {
            continue; // holds something (a run, or a run being written)
        }
        let run = RunDir::create(&dir)?;
        if run.holds_run().is_none() {
            return Ok(run);
        }
    }
    unreachable!("an unbounded search finds a free folder name")
}

/// A one-line progress display: redrawn in place on a terminal, plain lines otherwise; elapsed
/// time and an ETA from the pace of this process (a resumed run starts at its checkpoint).
struct Progress {
    total: u64,
    tty: bool,
    started: std::time::Instant,
    /// The iteration this process started at (0, or the resumed checkpoint's).
    first: u64,
}

impl Progress {
    fn show(&mut self, r: &agent::MetricsRow) {
        let frac = r.iteration as f64 / self.total.max(1) as f64;
        let bar: String = (0..24).map(|i| if (i as f64) < frac * 24.0 { '#' } else { '.' }).collect();
        let elapsed = self.started.elapsed().as_secs_f64();
        let done = r.iteration.saturating_sub(self.first).max(1) as f64;
        let eta = elapsed / done * self.total.saturating_sub(r.iteration) as f64;
        let line = format!(
            "[{bar}] it {}/{} | {} elapsed, ETA {} | {:.0} env-steps/s | eps {:.2} | loss {:.4} | success {:.2} | ratio {} | greedy {}",
            r.iteration,
            self.total,
            clock(elapsed),
            clock(eta),
            r.env_steps_per_s,
            r.epsilon,
            r.loss,
            r.success_rate,
            if r.mean_optimality_ratio.is_nan() { "-".to_string() } else { format!("{:.3}", r.mean_optimality_ratio) },
            if r.greedy_success { format!("len {:.2} regret {:.4}", r.greedy_length, r.greedy_return_regret) } else { "fails".to_string() }
        );
        let line = match (r.validation_success_rate, r.validation_length_ratio) {
            (Some(rate), Some(ratio)) => format!("{line} | validation {:.0}% ratio {ratio:.3}", 100.0 * rate),
            _ => line,
        };
        if self.tty {
            eprint!("\r{line}\x1b[K");
        } else {
            eprintln!("{line}");
        }
    }
}

pub fn run(args: TrainArgs, matches: &ArgMatches) -> Result<()> {
    let cfg = resolve_config(&args, matches)?;
    cfg.validate().map_err(|e| bad(e.to_string()))?;
    if cfg.generated() {
        if let Some(flag) = ["map", "maps", "scen"].into_iter().find(|id| matches.value_source(id) == Some(ValueSource::CommandLine)) {
            bail!(bad(format!(
                "generate.count = {} trains on generated maps; --{flag} cannot be combined with it (set generate.count = 0 to train on files)",
                cfg.generate.count
            )));
        }
    }
    let (run, source, maps, movers, resume) = match &args.resume {
        Some(dir) => {
            // the run's own task: a flag that would change it is an error, not ignored
            let task_flags = ["map", "maps", "scen", "row"].into_iter().chain(TASK_FLAGS);
            let given = task_flags.into_iter().find(|id| matches.value_source(id) == Some(ValueSource::CommandLine));
            if let Some(flag) = given {
                bail!(bad(format!(
                    "--resume {} continues the task recorded in the run folder (task.json); --{} cannot change it (start a new run with --out instead)",
                    dir.display(),
                    flag.replace(['.', '_'], "-")
                )));
            }
            // the net's input is the run's: the occupancy patch, the visit marks and the route cannot change
            let recorded = TrainConfig::from_toml(&dir.join("config.toml")).map_err(|e| bad(e.to_string()))?;
            let input = |c: &TrainConfig| [c.patch.to_string(), c.visits.to_string(), c.route.to_string()];
            for ((name, now), then) in ["patch", "visits", "route"].into_iter().zip(input(&cfg)).zip(input(&recorded)) {
                if now != then {
                    bail!(bad(format!(
                        "--resume {} continues a net trained with {name} = {then} (its config.toml); --{name} {now} would change its input (start a new run with --out instead)",
                        dir.display(),
                    )));
                }
            }
            let run = RunDir::create(dir)?;
            let (source, maps, generated, movers) = TaskRecord::read_with_movers(dir)?;
            check_sidecars(dir, &maps, &movers)?;
            let differences = match &generated {
                Some(record) => record.differences(&cfg),
                None if cfg.generated() => vec![format!("generate.count = 0 (config: {})", cfg.generate.count)],
                None => Vec::new(),
            };
            if !differences.is_empty() {
                bail!(bad(format!(
                    "{}: the run's task.json records {}: its config.toml no longer matches the task (start a new run with --out instead)",
                    dir.display(),
                    differences.join(", ")
                )));
            }
            let resume = run.read_resume(&cfg.net_spec())?;
            (Some(run), source, maps, movers, Some(resume))
        }
        None if cfg.generated() => (None, generated_source(&cfg), Vec::new(), Vec::new(), None),
        None => {
            let (source, maps, movers) = task_from_flags(&args, &cfg)?;
            (None, source, maps, movers, None)
        }
    };
    let task = if cfg.generated() {
        // a resumed run continues on the generation of its checkpoint
        let at = resume.as_ref().map_or(0, |r| r.iteration);
        TrainTask::generated(&cfg, cfg.generation_at(at))?
    } else {
        finish_task_with_movers(maps.clone(), movers.clone(), &cfg)?
    };
    // the map path.png shows: the eval query's (with generated maps, the first validation query's)
    let eval_map = if cfg.generated() { Some(Validation::query(&cfg, 0)?) } else { None };
    // every validation query can be drawn (checked before a run folder is made)
    for i in 1..cfg.validation_queries as u64 {
        Validation::run_query(&cfg, &task, i).transpose()?;
    }
    // the backend (and its memory check) before a new run folder is created
    let device = resolve_device(&args.device)?;
    if cfg.exact_targets {
        agent::train::check_exact_targets(&task)?;
        if !matches!(device, gpu::Selected::Cpu) {
            return Err(agent::AgentError::BadInput(agent::backend::EXACT_TARGETS_CPU_ONLY.into()).into());
        }
    }
    let memory = agent::memory::MemoryEstimate::new(&cfg, &task, matches!(device, gpu::Selected::Wgpu(_)));
    memory.check(&device, &cfg)?;
    if memory.total() >= 1 << 30 {
        eprintln!("memory: this run needs about {}", memory.describe());
    }
    let mut backend = agent::backend::make_backend(device, &cfg, &task)?;
    let run = match run {
        Some(run) => run,
        None => {
            let run = open_new_run(&args, &cfg)?;
            match &eval_map {
                Some(eval) => TaskRecord::write_generated(&run.dir, &source, GenerateRecord::of(&cfg), eval)?,
                None => TaskRecord::write_with_movers(&run.dir, &source, &maps, &movers)?,
            }
            run
        }
    };
    map::movingai::write_atomic(&run.path("config.toml"), cfg.to_toml().as_bytes())?;
    let among = match task.movers.iter().map(|m| m.len()).sum::<usize>() {
        0 => String::new(),
        k => format!(" among {k} moving obstacles"),
    };
    eprintln!(
        "{} {} on {source}{among}: run folder {}",
        if resume.is_some() { "resuming" } else { "training" },
        model_name(cfg.model),
        run.dir.display()
    );
    let mut progress = Progress {
        total: cfg.iterations,
        tty: std::io::stderr().is_terminal(),
        started: std::time::Instant::now(),
        first: resume.as_ref().map_or(0, |r| r.iteration),
    };
    let result = agent::train(&cfg, &task, backend.as_mut(), Some(&run), resume, &mut |row| progress.show(row));
    if progress.tty {
        eprintln!();
    }
    let summary = result?;
    let grid = match &eval_map {
        Some((_, grid, _)) => grid,
        None => &task.maps[task.eval_map].1,
    };
    let eval_movers = if eval_map.is_some() { None } else { task.movers_of(task.eval_map) };
    write_pictures(&run, grid, eval_movers, &summary, &cfg)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_summary(&summary, &run.dir);
    }
    Ok(())
}

fn print_summary(s: &agent::Summary, dir: &Path) {
    let astar = if s.movers.is_some() { "space-time A*" } else { "A*" };
    let greedy = if s.success_rate > 0.0 {
        format!("reaches the goal: path length {:.3} vs {astar} {:.3} (ratio {:.3})", s.mean_length, s.optimal_length, s.length_ratio)
    } else {
        format!("does not reach the goal ({astar} length {:.3})", s.optimal_length)
    };
    if let Some(k) = s.movers {
        println!("among {k} moving obstacles: scored against space-time A* and the space-time value iteration V*(start, t = 0)");
    }
    let which = if s.result_iteration == s.iterations {
        String::new()
    } else {
        format!(" (best greedy return, the net of iteration {})", s.result_iteration)
    };
    if let (Some(rate), Some(ratio), Some(n)) = (s.validation_success_rate, s.validation_length_ratio, s.validation_queries) {
        println!("validation: {:.1}% of {n} validation queries reach the goal, mean length ratio {ratio:.3}{which}", 100.0 * rate);
        println!("first validation query ({}):", s.map);
    }
    println!("greedy policy{which} {greedy}");
    println!(
        "return {:.3} vs value-iteration optimum {:.3} (regret {:.4}){}",
        s.ret,
        s.optimal_return,
        s.return_regret,
        if s.optimum_reaches_goal { "" } else { "; note: the reward's optimum itself does not reach the goal" }
    );
    println!(
        "{:.1} s wall, {} env steps, {} updates, {} episodes, device {} ({}), model {}, preset {}{}",
        s.wall_s,
        s.env_steps,
        s.updates,
        s.episodes,
        s.device,
        s.adapter,
        s.model,
        s.preset,
        if s.stopped_early { ", stopped early: optimal at 3 consecutive logs" } else { "" }
    );
    println!("run folder: {}", dir.display());
}

/// path.png: map, critical shading, the learned greedy path (blue), the A* optimum (orange,
/// dashed) and the reward optimum of value iteration (teal, dashed).
/// Among movers (`movers`) the orange path is space-time A*'s (the movers are not drawn).
fn write_pictures(run: &RunDir, grid: &Grid, movers: Option<&Movers>, s: &agent::Summary, cfg: &TrainConfig) -> Result<()> {
    let start = Pos::new(s.start[0], s.start[1]);
    let goal = Pos::new(s.goal[0], s.goal[1]);
    let query = Query::new(grid, start, goal, cfg);
    let reference = Reference::new(&movers.map_or(query, |m| query.with_movers(m)))?;
    let mut paths = vec![
        StyledPath { cells: reference.astar_path.clone(), color: render::ORANGE, style: Style::Dashed },
        StyledPath { cells: reference.optimum_path.clone(), color: render::TEAL, style: Style::Dashed },
    ];
    if let Some(g) = &s.greedy {
        paths.push(StyledPath { cells: g.path.clone(), color: render::BLUE, style: Style::Solid });
    }
    let scale = (480 / grid.width().max(grid.height()) as u32).max(8);
    let img = render::render(grid, Some(start), Some(goal), &paths, scale);
    let legend = vec![
        ("GRU-DDQN (greedy)".replace("GRU-DDQN", if s.model == "mlp" { "DDQN" } else { "GRU-DDQN" }), render::BLUE, Style::Solid),
        (if movers.is_some() { "space-time A* shortest" } else { "A* shortest" }.to_string(), render::ORANGE, Style::Dashed),
        (format!("reward optimum ({})", s.preset), render::TEAL, Style::Dashed),
    ];
    let img = render::with_legend_below(&img, &legend);
    render::save_png(&img, &run.path("path.png"))?;
    render::save_png(&curves(s), &run.path("curves.png"))?;
    Ok(())
}

/// curves.png: path length per episode (the paper's Figs. 8/9), return, loss and mean Q
/// (Figs. 11-13), one point per log interval against the training episodes so far.
pub fn curves(s: &agent::Summary) -> image::RgbImage {
    use gridnav::render::plot::{grid_of, LinePlot, Series};
    let h = &s.history;
    let x = |r: &agent::MetricsRow| r.episodes_total as f64;
    let pts = |f: &dyn Fn(&agent::MetricsRow) -> f64| h.iter().map(|r| (x(r), f(r))).collect::<Vec<_>>();
    let span = |v: f64| h.first().zip(h.last()).map(|(a, b)| vec![(x(a), v), (x(b), v)]).unwrap_or_default();
    let length = LinePlot::new("Path length per episode", "episodes", "path length (steps / cells)")
        .with_series(Series::new("training episodes (mean steps)", render::PURPLE, pts(&|r| r.mean_length)))
        .with_series(Series::new("greedy path length", render::BLUE, pts(&|r| r.greedy_length)))
        .with_series(Series::new("A* optimum", render::ORANGE, span(s.optimal_length)).dashed());
    let ret = LinePlot::new("Return", "episodes", "return")
        .with_series(Series::new("training episodes (mean, undiscounted)", render::PURPLE, pts(&|r| r.mean_return)))
        .with_series(Series::new("greedy (discounted)", render::BLUE, pts(&|r| r.greedy_return)))
        .with_series(Series::new("value-iteration optimum", render::TEAL, span(s.optimal_return)).dashed());
    let loss = LinePlot::new("Loss", "episodes", "TD loss (scaled rewards)").with_series(Series::new(
        "mean loss",
        render::MAGENTA,
        pts(&|r| r.loss),
    ));
    let q = LinePlot::new("Mean Q", "episodes", "mean max Q (reward units)")
        .with_series(Series::new("mean max_a Q", render::BLUE, pts(&|r| r.mean_q)))
        .with_series(Series::new("V*(start)", render::TEAL, span(s.optimal_return)).dashed());
    grid_of(&[length, ret, loss, q], 2, 560, 400)
}
