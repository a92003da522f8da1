//! `gridnav sweep run DIR --jobs K`: the unfinished tasks on this machine, K `gridnav sweep task`
//! processes at a time, each with `RAYON_NUM_THREADS` = cores / K (the CPU backend's thread
//! pool), so K runs together never ask for more threads than there are cores. Each task's output
//! goes to `DIR/logs/task-<i>.log`; one progress line says done / running / failed and an ETA.

use super::spec::Task;
use super::{format_indices, load, parse_indices, state};
use crate::cli::clock;
use crate::cli::compare::results::num;
use anyhow::{anyhow, bail, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// Tasks run at the same time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub jobs: u32,
    /// Threads per task (default: the cores divided by --jobs, at least 1).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Run only these tasks (`3,7,10-12`); default: every unfinished one.
    #[arg(long)]
    pub tasks: Option<String>,
}

/// The cores this process may use.
pub(super) fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// Threads per task for `jobs` tasks at a time on `cores` cores.
pub fn threads_per_task(cores: usize, jobs: usize) -> usize {
    (cores / jobs.max(1)).max(1)
}

struct Running {
    index: usize,
    child: Child,
    started: Instant,
}

/// The progress line.
struct Progress {
    tty: bool,
    started: Instant,
    total: usize,
    skipped: usize,
    done: usize,
    failed: Vec<usize>,
    jobs: usize,
}

impl Progress {
    fn line(&self, running: usize, pending: usize) -> String {
        let elapsed = self.started.elapsed().as_secs_f64();
        let finished_here = self.done + self.failed.len();
        // the pace so far: tasks finished per second with `jobs` at a time
        let eta = if finished_here > 0 { clock(elapsed / finished_here as f64 * (pending + running) as f64) } else { "-".into() };
        format!(
            "sweep: {}/{} done ({} skipped as finished), {running} running, {} failed, {pending} waiting | {} elapsed, ETA {eta}",
            self.done + self.skipped,
            self.total,
            self.skipped,
            self.failed.len(),
            clock(elapsed),
        )
    }

    fn show(&self, running: usize, pending: usize) {
        if self.tty {
            eprint!("\r{}\x1b[K", self.line(running, pending));
        } else {
            eprintln!("{}", self.line(running, pending));
        }
    }

    /// A line of its own above the progress line.
    fn say(&self, msg: &str) {
        if self.tty {
            eprint!("\r\x1b[K");
        }
        eprintln!("{msg}");
    }
}

pub fn run(dir: &Path, args: &RunArgs) -> Result<()> {
    let (_, tasks) = load(dir)?;
    let jobs = args.jobs as usize;
    let threads = args.threads.map_or_else(|| threads_per_task(cores(), jobs), |t| t as usize);
    run_tasks(dir, &tasks, args.tasks.as_deref(), jobs, threads)
}

/// Run `only` (or every task) that is not finished, `jobs` at a time with `threads` threads each.
pub fn run_tasks(dir: &Path, tasks: &[Task], only: Option<&str>, jobs: usize, threads: usize) -> Result<()> {
    let chosen: Vec<usize> = match only {
        Some(list) => parse_indices(list, tasks.len())?,
        None => (0..tasks.len()).collect(),
    };
    let mut to_run = Vec::new();
    let (mut skipped, mut elsewhere) = (0, Vec::new());
    for &i in &chosen {
        match state::decide(&tasks[i], dir) {
            Ok(state::Action::Skip) => skipped += 1,
            Ok(state::Action::Train { .. }) => to_run.push(i),
            // another process (a Slurm task, another sweep run) trains it now
            Err(_) if state::run_state(&tasks[i].run_dir(dir))? == state::RunState::Running => elsewhere.push(i),
            Err(e) => return Err(e),
        }
    }
    if !elsewhere.is_empty() {
        eprintln!("sweep: task(s) {} are running in another process; not started here", format_indices(&elsewhere));
    }
    let mut pending = longest_first(tasks, to_run);
    pending.reverse(); // popped from the back
    let exe = std::env::current_exe().map_err(|e| anyhow!("the gridnav executable: {e}"))?;
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| anyhow!("{}: {e}", logs.display()))?;
    let mut p = Progress {
        tty: std::io::stderr().is_terminal(),
        started: Instant::now(),
        total: chosen.len() - elsewhere.len(),
        skipped,
        done: 0,
        failed: Vec::new(),
        jobs,
    };
    p.say(&format!(
        "sweep {}: {} task(s) to run, {skipped} finished; {} at a time with {threads} thread(s) each (RAYON_NUM_THREADS), logs in {}",
        dir.display(),
        pending.len(),
        p.jobs,
        logs.display()
    ));
    let mut running: Vec<Running> = Vec::new();
    let mut last_draw = Instant::now();
    loop {
        let mut changed = false;
        let mut k = 0;
        while k < running.len() {
            match running[k].child.try_wait() {
                Ok(None) => k += 1,
                Ok(Some(status)) => {
                    let r = running.swap_remove(k);
                    let secs = r.started.elapsed().as_secs_f64();
                    let name = &tasks[r.index].name;
                    if status.success() {
                        p.done += 1;
                        p.say(&format!("task {} {name}: {} ({secs:.1} s)", r.index, outcome(&tasks[r.index].run_dir(dir))));
                    } else {
                        p.failed.push(r.index);
                        let log = log_path(&logs, r.index);
                        p.say(&format!("task {} {name}: FAILED ({status}) after {secs:.1} s: {}", r.index, last_line(&log)));
                    }
                    changed = true;
                }
                Err(e) => bail!("waiting for task {}: {e}", running[k].index),
            }
        }
        while running.len() < jobs {
            let Some(i) = pending.pop() else { break };
            running.push(Running { index: i, child: spawn(&exe, dir, i, threads, &log_path(&logs, i))?, started: Instant::now() });
        }
        if running.is_empty() {
            p.show(0, 0);
            break;
        }
        if changed || (p.tty && last_draw.elapsed() > Duration::from_secs(1)) {
            p.show(running.len(), pending.len());
            last_draw = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if p.tty {
        eprintln!();
    }
    if !p.failed.is_empty() {
        p.failed.sort_unstable();
        let list = format_indices(&p.failed);
        bail!(
            "{} of {} task(s) failed ({list}); their logs: {}/task-<i>.log; run them again with `gridnav sweep run {} --tasks {list}` (finished runs are skipped)",
            p.failed.len(),
            p.total,
            logs.display(),
            dir.display()
        );
    }
    Ok(())
}

/// A task's expected training time, up to a common factor (only the order matters): its
/// iterations, times 2 for the GRU (whose runs take several times as long as the MLP's at the
/// default sizes).
fn expected_cost(t: &Task) -> f64 {
    t.config.iterations as f64 * if t.config.model == gridnav::nn::Model::Gru { 2.0 } else { 1.0 }
}

/// The order to start `pending` in: the longest expected runs first, so that the last runs to
/// finish are short ones and no core idles long while one long run finishes alone; equal
/// estimates keep task order.
fn longest_first(tasks: &[Task], mut pending: Vec<usize>) -> Vec<usize> {
    pending.sort_by(|&a, &b| expected_cost(&tasks[b]).total_cmp(&expected_cost(&tasks[a])));
    pending
}

fn log_path(logs: &Path, i: usize) -> PathBuf {
    logs.join(format!("task-{i}.log"))
}

fn spawn(exe: &Path, dir: &Path, i: usize, threads: usize, log: &Path) -> Result<Child> {
    let out = std::fs::File::create(log).map_err(|e| anyhow!("{}: {e}", log.display()))?;
    let err = out.try_clone().map_err(|e| anyhow!("{}: {e}", log.display()))?;
    Command::new(exe)
        .args(["sweep", "task"])
        .arg(dir)
        .arg(i.to_string())
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| anyhow!("starting task {i} ({}): {e}", exe.display()))
}

/// A finished run's result in a few words (from its summary.json).
fn outcome(run: &Path) -> String {
    let text = std::fs::read_to_string(run.join("summary.json")).unwrap_or_default();
    let Ok(s) = serde_json::from_str::<serde_json::Value>(&text) else { return "done".into() };
    let f = |k: &str| s[k].as_f64();
    format!(
        "success {}, length {}, regret {}, trained {} s",
        num(f("success_rate"), 0),
        num(f("mean_length"), 3),
        num(f("return_regret"), 4),
        num(f("wall_s"), 1)
    )
}

/// The last non-empty line of a log (the error of a failed task).
fn last_line(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().map(str::trim).find(|l| !l.is_empty()).unwrap_or("(no output)").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threads_split_the_cores() {
        assert_eq!(threads_per_task(2, 1), 2);
        assert_eq!(threads_per_task(2, 2), 1);
        assert_eq!(threads_per_task(2, 4), 1);
        assert_eq!(threads_per_task(16, 3), 5);
    }

    #[test]
    fn long_runs_start_first() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let sweep =
            super::super::spec::Sweep::parse_text("[axes]\nmodel = [\"mlp\", \"gru\"]\niterations = [1000, 3000]\nseeds = 2\n", &root)
                .unwrap();
        let tasks = sweep.expand().unwrap();
        let names: Vec<&str> = longest_first(&tasks, (0..tasks.len()).collect()).into_iter().map(|i| tasks[i].name.as_str()).collect();
        // GRU x 3000 (cost 6000), MLP x 3000 (3000), GRU x 1000 (2000), MLP x 1000 (1000)
        assert_eq!(
            names,
            [
                "paper-20x20-20-gru-iterations=3000-seed0",
                "paper-20x20-20-gru-iterations=3000-seed1",
                "paper-20x20-20-mlp-iterations=3000-seed0",
                "paper-20x20-20-mlp-iterations=3000-seed1",
                "paper-20x20-20-gru-iterations=1000-seed0",
                "paper-20x20-20-gru-iterations=1000-seed1",
                "paper-20x20-20-mlp-iterations=1000-seed0",
                "paper-20x20-20-mlp-iterations=1000-seed1",
            ]
        );
    }

    #[test]
    fn eta_from_the_pace_so_far() {
        let p = Progress {
            tty: false,
            started: Instant::now() - Duration::from_secs(60),
            total: 10,
            skipped: 2,
            done: 3,
            failed: vec![],
            jobs: 2,
        };
        // 3 tasks in 60 s: 20 s per task; 4 waiting + 1 running = 100 s
        let line = p.line(1, 4);
        assert!(
            line.starts_with("sweep: 5/10 done (2 skipped as finished), 1 running, 0 failed, 4 waiting | 1:00 elapsed, ETA 1:40"),
            "{line}"
        );
        assert_eq!(clock(3725.0), "1:02:05");
    }
}
