//! `gridnav sweep plan | run | task | slurm | collect`: many `gridnav train` runs from one sweep
//! file (seeds x config values x maps x models), run on this machine's cores ([`local`]) or as a
//! Slurm job array ([`slurm`]), merged into one table ([`collect`]).
//!
//! The sweep folder: `sweep.json` (the sweep's axes), `tasks.jsonl` (one line per run: its index,
//! name, map, device and resolved config), `configs/<name>.toml` (the config each run trains
//! with), `runs/<name>/` (each run's folder, as `gridnav train --out` writes it), `logs/` (each
//! task's output), `sweep.sbatch`, and what `collect` writes (results.md, results.csv, figures).
//! The resume rules live in [`state`].

pub mod collect;
mod local;
mod slurm;
pub mod spec;
mod state;

use super::input::bad;
use anyhow::{anyhow, Result};
use clap::Subcommand;
use gridnav::map::movingai::write_atomic;
use serde::{Deserialize, Serialize};
use spec::{Axis, Sweep, Task};
use std::path::{Path, PathBuf};

pub use local::{run_tasks, RunArgs};
pub use slurm::SlurmArgs;

/// Threads per task for `jobs` tasks at a time on this machine's cores.
pub fn threads_per_task(jobs: usize) -> usize {
    local::threads_per_task(local::cores(), jobs)
}

/// `gridnav sweep slurm DIR` with these flags.
pub fn slurm_submit(dir: &Path, args: &SlurmArgs) -> Result<()> {
    slurm::run(dir, args)
}

#[derive(Subcommand)]
pub enum SweepCommand {
    /// Expand a sweep file into DIR/tasks.jsonl (finished runs in DIR are kept and skipped).
    Plan {
        /// The sweep file (TOML: base, device, row, compare, [config], [axes]).
        sweep: PathBuf,
        /// The sweep folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the unfinished tasks on this machine, K at a time.
    Run {
        /// The sweep folder (of `sweep plan`).
        dir: PathBuf,
        #[command(flatten)]
        args: RunArgs,
    },
    /// Run one task (what `sweep run` and the Slurm array start): skipped if its run is finished.
    Task {
        /// The sweep folder.
        dir: PathBuf,
        /// The task's index (0-based, its line in tasks.jsonl).
        index: usize,
    },
    /// Write DIR/sweep.sbatch, a Slurm job array of the tasks, and print (or run) the sbatch command.
    Slurm {
        /// The sweep folder (of `sweep plan`).
        dir: PathBuf,
        #[command(flatten)]
        args: SlurmArgs,
    },
    /// Merge the finished runs into results.csv, results.md and a figure per axis.
    Collect {
        /// The sweep folder.
        dir: PathBuf,
        /// Write the tables from the finished runs even when some runs are missing.
        #[arg(long)]
        allow_missing: bool,
        /// Print one JSON object per table row.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: SweepCommand) -> Result<()> {
    match cmd {
        SweepCommand::Plan { sweep, out } => {
            let sweep = Sweep::from_file(&sweep)?;
            let tasks = plan(&sweep, &out)?;
            print_plan(&out, &tasks)
        }
        SweepCommand::Run { dir, args } => local::run(&dir, &args),
        SweepCommand::Task { dir, index } => run_task(&dir, index),
        SweepCommand::Slurm { dir, args } => slurm::run(&dir, &args),
        SweepCommand::Collect { dir, allow_missing, json } => {
            collect::collect(&dir, &collect::Options { allow_missing, json, total_wall_s: None })?;
            Ok(())
        }
    }
}

/// sweep.json: what the task list does not repeat per line.
#[derive(Debug, Serialize, Deserialize)]
pub struct SweepMeta {
    /// The sweep file it was planned from.
    pub source: String,
    /// Whether collect adds the planners' rows, compare's figures and its verdict.
    pub compare: bool,
    /// The axes in expansion order (`map` first, `seed` last).
    pub axes: Vec<Axis>,
    pub tasks: usize,
}

const TASKS_FILE: &str = "tasks.jsonl";
const META_FILE: &str = "sweep.json";

/// Expand `sweep` into `dir`: tasks.jsonl and sweep.json. A finished run in `dir` that is not
/// its task's (another config or map) is an error before anything is written.
pub fn plan(sweep: &Sweep, dir: &Path) -> Result<Vec<Task>> {
    let tasks = sweep.expand()?;
    for t in &tasks {
        match state::decide(t, dir) {
            Ok(_) => {}
            // running elsewhere is a state, not an error, when planning
            Err(_) if state::run_state(&t.run_dir(dir))? == state::RunState::Running => {}
            Err(e) => return Err(e),
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let lines: String = tasks.iter().map(|t| serde_json::to_string(t).expect("a task serialises") + "\n").collect();
    write_atomic(&dir.join(TASKS_FILE), lines.as_bytes())?;
    let meta = SweepMeta { source: sweep.source.clone(), compare: sweep.compare, axes: sweep.axis_list(), tasks: tasks.len() };
    write_atomic(&dir.join(META_FILE), serde_json::to_string_pretty(&meta).expect("serialises").as_bytes())?;
    Ok(tasks)
}

/// How many tasks are finished, half-written, running and not started.
#[derive(Default, Debug)]
pub struct Counts {
    pub finished: usize,
    pub half_written: usize,
    pub running: usize,
    pub fresh: usize,
}

pub fn count_states(dir: &Path, tasks: &[Task]) -> Result<Counts> {
    let mut c = Counts::default();
    for t in tasks {
        match state::run_state(&t.run_dir(dir))? {
            state::RunState::Finished => c.finished += 1,
            state::RunState::HalfWritten(_) => c.half_written += 1,
            state::RunState::Running => c.running += 1,
            state::RunState::Empty => c.fresh += 1,
        }
    }
    Ok(c)
}

fn print_plan(dir: &Path, tasks: &[Task]) -> Result<()> {
    let c = count_states(dir, tasks)?;
    println!(
        "planned {} task(s) in {}: {} finished (skipped), {} half-written (run again), {} running elsewhere, {} to run",
        tasks.len(),
        dir.join(TASKS_FILE).display(),
        c.finished,
        c.half_written,
        c.running,
        c.fresh
    );
    println!("run them here with `gridnav sweep run {0} --jobs K`, or on Slurm with `gridnav sweep slurm {0}`", dir.display());
    Ok(())
}

/// The sweep's metadata and tasks.
pub fn load(dir: &Path) -> Result<(SweepMeta, Vec<Task>)> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                bad(format!(
                    "{}: not a sweep folder (no {name}; make one with `gridnav sweep plan SWEEP.toml --out {}`)",
                    dir.display(),
                    dir.display()
                ))
            } else {
                anyhow!("{}: {e}", p.display())
            }
        })
    };
    let meta: SweepMeta = serde_json::from_str(&read(META_FILE)?).map_err(|e| bad(format!("{}: {e}", dir.join(META_FILE).display())))?;
    let mut tasks = Vec::new();
    for (i, line) in read(TASKS_FILE)?.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let t: Task = serde_json::from_str(line).map_err(|e| bad(format!("{}:{}: {e}", dir.join(TASKS_FILE).display(), i + 1)))?;
        if t.index != tasks.len() {
            return Err(bad(format!("{}:{}: task index {} out of order", dir.join(TASKS_FILE).display(), i + 1, t.index)));
        }
        tasks.push(t);
    }
    if tasks.len() != meta.tasks {
        return Err(bad(format!(
            "{}: {} tasks but sweep.json says {} (plan the sweep again)",
            dir.join(TASKS_FILE).display(),
            tasks.len(),
            meta.tasks
        )));
    }
    Ok((meta, tasks))
}

/// `gridnav sweep task DIR I`: train task I (skipped if finished, a half-written run replaced)
/// through `gridnav train`, in this process.
pub fn run_task(dir: &Path, index: usize) -> Result<()> {
    let (_, tasks) = load(dir)?;
    let task = tasks
        .get(index)
        .ok_or_else(|| bad(format!("task {index} is out of range: {} has tasks 0..={}", dir.display(), tasks.len().saturating_sub(1))))?;
    let overwrite = match state::decide(task, dir)? {
        state::Action::Skip => {
            eprintln!("task {index} ({}): finished, skipped", task.name);
            return Ok(());
        }
        state::Action::Train { overwrite } => overwrite,
    };
    let cfg_file = dir.join("configs").join(format!("{}.toml", task.name));
    std::fs::create_dir_all(dir.join("configs")).map_err(|e| anyhow!("{}: {e}", dir.join("configs").display()))?;
    write_atomic(&cfg_file, task.config.to_toml().as_bytes())?;
    let run_dir = task.run_dir(dir);
    let mut argv: Vec<String> = ["gridnav", "train", "--config"].map(String::from).into();
    argv.push(cfg_file.display().to_string());
    argv.extend(["--out".to_string(), run_dir.display().to_string(), "--device".into(), task.device.clone()]);
    if let Some(m) = &task.map {
        argv.extend(["--map".to_string(), m.clone()]);
        if let Some(s) = &task.scen {
            argv.extend(["--scen".to_string(), s.clone(), "--row".into(), task.row.to_string()]);
        }
    }
    if overwrite {
        argv.push("--overwrite".into());
    }
    use clap::{CommandFactory, FromArgMatches};
    let matches = super::Cli::command().try_get_matches_from(&argv).map_err(|e| bad(format!("task {index}: {e}")))?;
    let cli = super::Cli::from_arg_matches(&matches).map_err(|e| bad(format!("task {index}: {e}")))?;
    // the run on a worker of its own pool (RAYON_NUM_THREADS threads, as the global pool would
    // have): the CPU backend's parallel loops then start on a pool thread instead of being
    // handed over from the main thread for every loop, and with one thread they run in place
    let pool = rayon::ThreadPoolBuilder::new()
        .stack_size(8 << 20)
        .thread_name(|i| format!("gridnav-task-{i}"))
        .build()
        .map_err(|e| anyhow!("task {index}: the thread pool: {e}"))?;
    eprintln!("task {index} ({}) on {} thread(s): {}", task.name, pool.current_num_threads(), argv[1..].join(" "));
    pool.install(|| super::run(cli, &matches))
}

/// The index list `3,7,10-12` as indices, each below `n`.
pub fn parse_indices(s: &str, n: usize) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |x: &str| x.trim().parse::<usize>().map_err(|_| bad(format!("--tasks `{s}`: `{part}` is not an index or a range A-B")));
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(part)?, num(part)?),
        };
        if a > b || b >= n {
            return Err(bad(format!("--tasks `{s}`: `{part}` is outside the tasks 0..={}", n.saturating_sub(1))));
        }
        out.extend(a..=b);
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Indices as a compact list: `0-3,7,9-11`.
pub fn format_indices(v: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        parts.push(if j == i { v[i].to_string() } else { format!("{}-{}", v[i], v[j]) });
        i = j + 1;
    }
    parts.join(",")
}

/// The tasks whose runs are not finished.
pub fn unfinished(dir: &Path, tasks: &[Task]) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for t in tasks {
        if state::run_state(&t.run_dir(dir))? != state::RunState::Finished {
            out.push(t.index);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_lists_round_trip() {
        assert_eq!(parse_indices("3,7,10-12", 20).unwrap(), [3, 7, 10, 11, 12]);
        assert_eq!(parse_indices("1-2,2,0", 3).unwrap(), [0, 1, 2]);
        assert_eq!(format_indices(&[0, 1, 2, 3, 7, 9, 10, 11]), "0-3,7,9-11");
        assert_eq!(format_indices(&[5]), "5");
        assert!(parse_indices("4", 4).unwrap_err().to_string().contains("outside the tasks 0..=3"));
        assert!(parse_indices("x", 4).unwrap_err().to_string().contains("`x` is not an index"));
        assert!(parse_indices("3-1", 4).is_err());
    }

    #[test]
    fn plan_writes_one_line_per_task_and_loads_back() {
        let dir = std::env::temp_dir().join(format!("gridnav-sweep-plan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let sweep = Sweep::parse_text("[axes]\nmaps = \"maps/paper-10x10-*.map\"\nmodel = [\"mlp\", \"gru\"]\nseeds = 3\n", &root).unwrap();
        let tasks = plan(&sweep, &dir).unwrap();
        assert_eq!(tasks.len(), 3 * 2 * 3);
        let text = std::fs::read_to_string(dir.join(TASKS_FILE)).unwrap();
        assert_eq!(text.lines().count(), 18);
        let (meta, back) = load(&dir).unwrap();
        assert_eq!(back, tasks);
        assert_eq!(meta.axes.iter().map(|a| a.name.as_str()).collect::<Vec<_>>(), ["map", "model", "seed"]);
        assert_eq!(meta.axes[0].values.len(), 3);
        // planning again gives the same file
        plan(&sweep, &dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join(TASKS_FILE)).unwrap(), text);
        assert_eq!(unfinished(&dir, &tasks).unwrap(), (0..18).collect::<Vec<_>>());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
