//! `gridnav sweep`: a tiny sweep (one 10x10 map, DDQN and GRU-DDQN, 2 seeds, 400 iterations)
//! planned, run with `--jobs 2`, collected; the same table as with `--jobs 1` (up to the
//! timing columns); the resume rules (finished runs skipped, a half-written run redone); the
//! Slurm job script and its resubmission by index.

mod common;
use common::{fresh_dir, gridnav};
use std::path::{Path, PathBuf};

const MAP: &str = "maps/paper-10x10-10.map";

/// The sweep file of 4 runs (mlp/gru x seeds 0, 1); the map path absolute.
fn write_sweep(dir: &Path) -> PathBuf {
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join(MAP);
    let text = format!(
        "device = \"cpu\"\n[config]\niterations = 400\nlog_every = 100\nenvs = 8\nbatch = 16\nstop_after_optimal = 0\n\
         [axes]\nmaps = [\"{}\"]\nmodel = [\"mlp\", \"gru\"]\nseeds = 2\n",
        map.display()
    );
    let p = dir.join("tiny.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn ok(args: &[&str]) -> (String, String) {
    let (code, out, err) = gridnav(args);
    assert_eq!(code, 0, "gridnav {}: {err}", args.join(" "));
    (out, err)
}

/// results.csv as rows of (column, value), without the timing columns (wall times differ run to run).
fn table_without_times(dir: &Path) -> Vec<Vec<(String, String)>> {
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines.map(|l| header.iter().cloned().zip(l.split(',').map(String::from)).filter(|(k, _)| !k.starts_with("time_")).collect()).collect()
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn two_jobs_give_the_table_of_one_and_finished_runs_are_skipped() {
    let root = fresh_dir("sweep-run");
    let sweep = write_sweep(&root).display().to_string();
    let (a, b) = (root.join("a"), root.join("b"));
    let (a_s, b_s) = (a.display().to_string(), b.display().to_string());

    let (out, _) = ok(&["sweep", "plan", &sweep, "--out", &a_s]);
    assert!(out.contains("planned 4 task(s)") && out.contains("4 to run"), "{out}");
    let tasks = std::fs::read_to_string(a.join("tasks.jsonl")).unwrap();
    let names: Vec<String> =
        tasks.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["name"].as_str().unwrap().to_string()).collect();
    assert_eq!(names, ["paper-10x10-10-mlp-seed0", "paper-10x10-10-mlp-seed1", "paper-10x10-10-gru-seed0", "paper-10x10-10-gru-seed1"]);

    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let threads = (cores / 2).max(1);
    let (_, err) = ok(&["sweep", "run", &a_s, "--jobs", "2"]);
    assert!(err.contains(&format!("4 task(s) to run, 0 finished; 2 at a time with {threads} thread(s) each")), "{err}");
    assert!(err.contains("sweep: 4/4 done (0 skipped as finished), 0 running, 0 failed, 0 waiting"), "{err}");
    // every task process ran with its share of the cores
    for (i, name) in names.iter().enumerate() {
        let log = std::fs::read_to_string(a.join(format!("logs/task-{i}.log"))).unwrap();
        assert!(log.contains(&format!("task {i} ({name}) on {threads} thread(s): train")), "{log}");
    }
    let (out, _) = ok(&["sweep", "collect", &a_s]);
    assert!(out.contains("| ddqn | 2 |") && out.contains("| gru-ddqn | 2 |"), "{out}");
    let table = table_without_times(&a);
    assert_eq!(table.len(), 2);
    assert_eq!(
        table[0][..4],
        [("map", "paper-10x10-10"), ("algo", "ddqn"), ("preset", "clearance"), ("seeds", "2")].map(|(k, v)| (k.to_string(), v.to_string()))
    );

    // the same sweep one run at a time, each with all the cores: the same numbers
    ok(&["sweep", "plan", &sweep, "--out", &b_s]);
    ok(&["sweep", "run", &b_s, "--jobs", "1"]);
    ok(&["sweep", "collect", &b_s]);
    assert_eq!(table_without_times(&b), table, "--jobs 2 and --jobs 1 disagree");
    // and the table is the mean of the runs' own summaries
    let regrets: Vec<f64> = (0..2).map(|i| summary(&a.join("runs").join(&names[i]))["return_regret"].as_f64().unwrap()).collect();
    let mean: f64 = table[0].iter().find(|(k, _)| k == "return_regret_mean").unwrap().1.parse().unwrap();
    assert!((mean - (regrets[0] + regrets[1]) / 2.0).abs() < 1e-12, "{mean} vs {regrets:?}");

    // resume: planning and running again skips the finished runs
    let run1 = a.join("runs").join(&names[1]);
    let before = summary(&run1);
    let (out, _) = ok(&["sweep", "plan", &sweep, "--out", &a_s]);
    assert!(out.contains("4 finished (skipped)") && out.contains("0 to run"), "{out}");
    let (_, err) = ok(&["sweep", "run", &a_s, "--jobs", "2"]);
    assert!(err.contains("0 task(s) to run, 4 finished"), "{err}");
    let (_, err) = ok(&["sweep", "task", &a_s, "1"]);
    assert!(err.contains("task 1 (paper-10x10-10-mlp-seed1): finished, skipped"), "{err}");
    // a half-written run (killed before its summary) is trained again from scratch, alone
    std::fs::remove_file(run1.join("summary.json")).unwrap();
    std::fs::write(run1.join("path.png"), b"half").unwrap();
    let (out, _) = ok(&["sweep", "plan", &sweep, "--out", &a_s]);
    assert!(out.contains("3 finished (skipped), 1 half-written (run again)"), "{out}");
    let (_, err) = ok(&["sweep", "run", &a_s, "--jobs", "2"]);
    assert!(err.contains("1 task(s) to run, 3 finished") && err.contains("task 1 paper-10x10-10-mlp-seed1: success"), "{err}");
    let after = summary(&run1);
    for key in ["return_regret", "success_rate", "episodes", "updates", "result_iteration"] {
        assert_eq!(after[key], before[key], "{key}");
    }
    let log = std::fs::read_to_string(a.join("logs/task-1.log")).unwrap();
    assert!(log.contains("--overwrite"), "{log}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn collect_names_the_missing_runs_and_a_changed_sweep_is_refused() {
    let root = fresh_dir("sweep-missing");
    let sweep = write_sweep(&root);
    let d = root.join("s").display().to_string();
    ok(&["sweep", "plan", &sweep.display().to_string(), "--out", &d]);
    ok(&["sweep", "run", &d, "--tasks", "0,2"]);
    let (code, _, err) = gridnav(&["sweep", "collect", &d]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("2 of 4 run(s) are not finished (tasks 1,3)") && err.contains(&format!("gridnav sweep run {d} --tasks 1,3")),
        "{err}"
    );
    let (_, err) = ok(&["sweep", "collect", &d, "--allow-missing"]);
    assert!(err.contains("warning: 2 of 4 run(s) are not finished"), "{err}");
    let csv = std::fs::read_to_string(root.join("s/results.csv")).unwrap();
    assert_eq!(csv.lines().filter(|l| l.contains(",clearance,1,")).count(), 2, "one run per model: {csv}");
    // the same folder, planned with another iteration count: the finished runs are not its own
    let text = std::fs::read_to_string(&sweep).unwrap().replace("iterations = 400", "iterations = 500");
    std::fs::write(&sweep, text).unwrap();
    let (code, _, err) = gridnav(&["sweep", "plan", &sweep.display().to_string(), "--out", &d]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("holds a finished run that is not task 0's (its config differs in iterations (400 vs 500))"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn slurm_writes_a_job_array_and_resubmits_by_index() {
    let root = fresh_dir("sweep-slurm");
    let sweep = write_sweep(&root);
    let d = root.join("s");
    let ds = d.display().to_string();
    ok(&["sweep", "plan", &sweep.display().to_string(), "--out", &ds]);
    let (out, _) = ok(&["sweep", "slurm", &ds, "--partition", "short", "--time", "10", "--cpus-per-task", "2"]);
    let script_path = d.join("sweep.sbatch");
    assert!(out.contains(&format!("\nsbatch {}\n", script_path.display())), "{out}");
    let script = std::fs::read_to_string(&script_path).unwrap();
    for line in ["#SBATCH --array=0-3", "#SBATCH --partition=short", "#SBATCH --time=10", "#SBATCH --cpus-per-task=2"] {
        assert!(script.lines().any(|l| l == line), "{line} missing:\n{script}");
    }
    let exe = std::fs::canonicalize(env!("CARGO_BIN_EXE_gridnav")).unwrap();
    let task_line = script.lines().last().unwrap();
    assert!(task_line.contains("sweep task") && task_line.ends_with("\"$SLURM_ARRAY_TASK_ID\""), "{task_line}");
    assert!(task_line.starts_with(&format!("exec '{}' sweep task '", exe.display())), "{task_line}");
    // resubmitting failed tasks by index overrides the script's array
    let (out, _) = ok(&["sweep", "slurm", &ds, "--tasks", "1,3"]);
    assert!(out.contains(&format!("sbatch --array=1,3 {}", script_path.display())), "{out}");
    ok(&["sweep", "task", &ds, "2"]);
    let (out, _) = ok(&["sweep", "slurm", &ds, "--unfinished"]);
    assert!(out.contains(&format!("sbatch --array=0-1,3 {}", script_path.display())), "{out}");
    let (code, _, err) = gridnav(&["sweep", "task", &ds, "4"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("task 4 is out of range"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}
