//! Runs a user can trust: the run folder records its task and `--resume` uses it, two
//! processes never share a folder, a finished run is never wiped silently, a resumed run keeps
//! its whole history, and bad input (sizes, spellings, scenarios, eval arguments, checkpoints
//! with NaN weights) is one clear line and exit code 2. Each test failed on the code before
//! these rules existed.

mod common;
use common::{fresh_dir, gridnav, gridnav_in};
use gridnav::agent::{self, RunDir, TrainConfig, TrainTask};
use gridnav::map::pairs::PairTable;
use std::path::Path;

const MAP: &str = "maps/paper-10x10-20.map";
const SCEN: &str = "maps/paper-10x10-20.map.scen";
/// A short run on the 10x10 map (its A* optimum is 15.2426).
const SHORT: [&str; 12] =
    ["--device", "cpu", "--iterations", "200", "--log-every", "100", "--envs", "8", "--batch", "16", "--stop-after-optimal", "0"];

fn train_short(out: &str, extra: &[&str]) -> (i32, String, String) {
    let mut a = vec!["train", "--map", MAP, "--scen", SCEN, "--out", out, "--json"];
    a.extend(SHORT);
    a.extend(extra);
    gridnav(&a)
}

fn summary(dir: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(Path::new(dir).join("summary.json")).unwrap()).unwrap()
}

#[test]
fn resume_continues_the_recorded_task_and_refuses_a_conflicting_map() {
    let out = fresh_dir("resume-task").display().to_string();
    let (code, _, err) = train_short(&out, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(Path::new(&out).join("task.json").exists());
    // resume without --map: the 10x10 task of the run, not the default 20x20 map
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--resume", &out, "--iterations", "300", "--json"]);
    assert_eq!(code, 0, "{err}");
    let s = summary(&out);
    assert_eq!(s["map"], MAP, "{s}");
    assert!((s["optimal_length"].as_f64().unwrap() - 15.24264069).abs() < 1e-6, "{s}");
    assert_eq!(s["iterations"], 300);
    // a flag that would change the task is an error, and the run is untouched
    let (code, _, err) =
        gridnav(&["train", "--device", "cpu", "--resume", &out, "--map", "maps/paper-20x20-20.map", "--iterations", "400"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--map cannot change it") && err.lines().count() == 1, "{err}");
    assert_eq!(summary(&out)["iterations"], 300);
}

#[test]
fn a_locked_run_folder_is_refused() {
    let dir = fresh_dir("locked");
    let lock = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(dir.join(".lock")).unwrap();
    lock.try_lock().unwrap();
    let out = dir.display().to_string();
    let (code, _, err) = train_short(&out, &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is in use by another gridnav process"), "{err}");
    assert!(!dir.join("metrics.csv").exists() && !dir.join("config.toml").exists(), "the second process wrote into the folder");
    drop(lock);
    let (code, _, err) = train_short(&out, &[]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_finished_run_is_not_overwritten_without_overwrite() {
    let out = fresh_dir("finished").display().to_string();
    assert_eq!(train_short(&out, &[]).0, 0);
    let before = std::fs::read(Path::new(&out).join("metrics.csv")).unwrap();
    let (code, _, err) = train_short(&out, &["--seed", "7"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("holds a run") && err.contains("--overwrite") && err.contains("--resume"), "{err}");
    assert_eq!(std::fs::read(Path::new(&out).join("metrics.csv")).unwrap(), before);
    let (code, _, err) = train_short(&out, &["--seed", "7", "--overwrite"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(summary(&out)["seed"], 7);
}

#[test]
fn the_default_run_folder_gets_a_new_name_instead_of_wiping_the_last() {
    let cwd = fresh_dir("default-name");
    let args = ["train", "--device", "cpu", "--iterations", "100", "--log-every", "100", "--envs", "4", "--batch", "8"];
    let (code, _, err) = gridnav_in(&cwd, &args);
    assert_eq!(code, 0, "{err}");
    let (code, stdout, err) = gridnav_in(&cwd, &args);
    assert_eq!(code, 0, "{err}");
    assert!(cwd.join("runs/clearance-gru-seed0/summary.json").exists());
    assert!(cwd.join("runs/clearance-gru-seed0-2/summary.json").exists());
    assert!(stdout.contains("run folder: runs/clearance-gru-seed0-2"), "{stdout}");
}

#[test]
fn a_resumed_run_keeps_the_whole_history() {
    let dir = fresh_dir("history");
    let grid = gridnav::map::read_map(&Path::new(env!("CARGO_MANIFEST_DIR")).join(MAP)).unwrap();
    let cfg = TrainConfig { iterations: 200, log_every: 50, envs: 8, batch: 16, stop_after_optimal: 0, ..Default::default() };
    let table = PairTable::fixed(&grid, gridnav::map::Pos::new(0, 0), gridnav::map::Pos::new(8, 9)).unwrap();
    let task = TrainTask::new(vec![(MAP.into(), grid, table)], &cfg).unwrap();
    let iterations = |s: &agent::Summary| s.history.iter().map(|r| r.iteration).collect::<Vec<_>>();
    {
        let run = RunDir::create(&dir).unwrap();
        let mut b = agent::make_backend(gridnav::gpu::Selected::Cpu, &cfg, &task).unwrap();
        let s = agent::train(&cfg, &task, b.as_mut(), Some(&run), None, &mut |_| {}).unwrap();
        assert_eq!(iterations(&s), [50, 100, 150, 200]);
    }
    // continue to 300: the summary (and curves.png, drawn from it) covers all six logs
    let more = TrainConfig { iterations: 300, ..cfg.clone() };
    let run = RunDir::create(&dir).unwrap();
    let resume = run.read_resume(&more.net_spec()).unwrap();
    let mut b = agent::make_backend(gridnav::gpu::Selected::Cpu, &more, &task).unwrap();
    let s = agent::train(&more, &task, b.as_mut(), Some(&run), Some(resume), &mut |_| {}).unwrap();
    assert_eq!(iterations(&s), [50, 100, 150, 200, 250, 300]);
    // resuming a finished run trains nothing and still has every row
    let resume = run.read_resume(&more.net_spec()).unwrap();
    let mut b = agent::make_backend(gridnav::gpu::Selected::Cpu, &more, &task).unwrap();
    let s = agent::train(&more, &task, b.as_mut(), Some(&run), Some(resume), &mut |_| {}).unwrap();
    assert_eq!(iterations(&s), [50, 100, 150, 200, 250, 300]);
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
}

#[test]
fn eval_refuses_a_net_with_nan_weights() {
    let out = fresh_dir("nan-eval").display().to_string();
    assert_eq!(train_short(&out, &[]).0, 0);
    let ckpt = Path::new(&out).join("checkpoint.safetensors");
    let mut bytes = std::fs::read(&ckpt).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    bytes[8 + n + 40..8 + n + 44].copy_from_slice(&f32::NAN.to_le_bytes());
    let bad = Path::new(&out).join("nan.safetensors");
    std::fs::write(&bad, &bytes).unwrap();
    let (code, _, err) = gridnav(&["eval", "--checkpoint", &bad.display().to_string(), "--map", MAP]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("NaN") && err.contains("nan.safetensors"), "{err}");
}

#[test]
fn eval_uses_the_run_folder_and_defines_its_figures() {
    let out = fresh_dir("eval-run").display().to_string();
    assert_eq!(train_short(&out, &[]).0, 0);
    // no --map: the run's own map and query
    let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--json"]);
    assert_eq!(code, 0, "{err}");
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!((e["map"].as_str(), e["queries"].as_u64()), (Some(MAP), Some(1)), "{e}");
    // a bare checkpoint (no config.toml beside it) is evaluated from its own metadata
    let bare = fresh_dir("eval-bare").join("net.safetensors");
    std::fs::copy(Path::new(&out).join("checkpoint.safetensors"), &bare).unwrap();
    let (code, stdout, err) = gridnav(&["eval", "--checkpoint", &bare.display().to_string(), "--map", MAP, "--scen", SCEN, "--json"]);
    assert_eq!(code, 0, "{err}");
    let b: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(b["return_regret"], e["return_regret"], "the same net on the same query");
    // over random queries: the ratio and the lengths are over the same successful queries
    let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--map", MAP, "--episodes", "20"]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("20 queries") && stdout.contains("return regret"), "{stdout}");
    assert!(!stdout.contains("NaN"), "{stdout}");
    for (args, needle) in [(vec!["--episodes", "0"], "0 is not in 1.."), (vec!["--episodes", "3", "--scen", SCEN], "cannot be used with")] {
        let mut a = vec!["eval", "--run", &out, "--map", MAP];
        a.extend(args);
        let (code, _, err) = gridnav(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(needle) && err.lines().count() == 1, "{a:?}: {err}");
    }
}

#[test]
fn sizes_are_bounded_and_memory_is_estimated_before_allocating() {
    let out = fresh_dir("sizes").join("run");
    let nowhere = out.display().to_string();
    for (args, needle) in [
        (vec!["--hidden", "100000"], "hidden = 100000 is outside"),
        (vec!["--layers", "1000"], "layers = 1000 is outside"),
        (vec!["--replay-steps", "1000000000"], "replay_steps = 1000000000 is outside"),
        (vec!["--envs", "65536", "--replay-steps", "60000"], "the machine has"),
    ] {
        let mut a = vec!["train", "--device", "cpu", "--out", &nowhere];
        a.extend(args);
        let (code, _, err) = gridnav(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(needle) && err.lines().count() == 1, "{a:?}: {err}");
        assert!(!out.exists(), "{a:?}: a refused run created its folder");
    }
}

#[test]
fn config_files_use_the_cli_spelling_and_name_the_key() {
    let dir = fresh_dir("toml");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let ok = write("ok.toml", "preset = \"paper-2d\"\niterations = 100\nlog_every = 100\nenvs = 4\nbatch = 8\n");
    let out = dir.join("run").display().to_string();
    let (code, stdout, err) = gridnav(&["train", "--device", "cpu", "--config", &ok, "--out", &out, "--json"]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("\"preset\":\"paper-2d\""), "{stdout}");
    assert!(std::fs::read_to_string(dir.join("run/config.toml")).unwrap().contains("preset = \"paper-2d\""));
    for (text, needle) in
        [("preset = \"paper2d\"\n", "(key `preset`)"), ("seed = 18446744073709551615\n", "seed = 18446744073709551615 is outside")]
    {
        let f = write("bad.toml", text);
        let (code, _, err) = gridnav(&["train", "--device", "cpu", "--config", &f, "--out", &out]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.contains("bad.toml") && err.contains(needle) && err.lines().count() == 1, "{text}: {err}");
    }
}

#[test]
fn scenarios_are_checked_against_the_map() {
    let dir = fresh_dir("scen");
    // a scenario for the 20x20 map given with the 10x10 map
    let (code, _, err) = gridnav(&[
        "train",
        "--device",
        "cpu",
        "--map",
        MAP,
        "--scen",
        "maps/paper-20x20-20.map.scen",
        "--out",
        &dir.join("a").display().to_string(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is for a 20x20 map but the map is 10x10"), "{err}");
    let (code, _, err) =
        gridnav(&["eval", "--checkpoint", "/nonexistent.safetensors", "--map", MAP, "--scen", "maps/paper-20x20-20.map.scen"]);
    assert_eq!(code, 2, "{err}");
    // a row whose optimal length disagrees with A*: a warning, the run goes on
    let scen = std::fs::read_to_string(SCEN).unwrap().replace("15.24264069", "14.00000000");
    assert!(scen.contains("14.00000000"), "the shipped scenario's optimum changed: {scen}");
    let wrong = dir.join("wrong.scen");
    std::fs::write(&wrong, scen).unwrap();
    let (code, _, err) = gridnav(&["plan", "--map", MAP, "--scen", &wrong.display().to_string()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("warning") && err.contains("says the optimal length is 14.0000 but A* finds 15.2426"), "{err}");
    // a scenario with no rows
    let empty = dir.join("empty.scen");
    std::fs::write(&empty, "version 1\n").unwrap();
    let (code, stdout, err) = gridnav(&["plan", "--map", MAP, "--scen", &empty.display().to_string()]);
    assert_eq!(code, 2, "{stdout} {err}");
    assert!(err.contains("has no rows"), "{err}");
}

#[test]
fn errors_are_one_line_and_name_what_is_missing() {
    let (code, _, err) = gridnav(&["plan", "--scen", SCEN]);
    assert_eq!(code, 2);
    assert!(err.contains("--map <MAP>") && err.lines().count() == 1, "{err}");
    let (code, _, err) = gridnav(&["plan", "--map", "/nonexistent/x.map", "--start", "0,0", "--goal", "1,1"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.matches("No such file").count(), 1, "doubled message: {err}");
}

#[test]
fn resume_without_a_usable_checkpoint_is_bad_input() {
    let out = fresh_dir("resume-early").display().to_string();
    assert_eq!(train_short(&out, &[]).0, 0);
    let resume = Path::new(&out).join("resume.safetensors");
    let bytes = std::fs::read(&resume).unwrap();
    // killed before the first log: the folder has its config and task, no checkpoint yet
    std::fs::remove_file(&resume).unwrap();
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--resume", &out]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("the run has no checkpoint yet") && err.lines().count() == 1, "{err}");
    assert!(!err.contains("os error"), "{err}");
    // a truncated resume file
    std::fs::write(&resume, &bytes[..bytes.len() / 2]).unwrap();
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--resume", &out]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("resume.safetensors") && err.contains("truncated") && err.lines().count() == 1, "{err}");
}

#[test]
fn eval_on_the_software_adapter_scores_like_the_cpu_reference() {
    let out = fresh_dir("eval-device").display().to_string();
    assert_eq!(train_short(&out, &[]).0, 0);
    let run = |device: &str| {
        let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--map", MAP, "--episodes", "40", "--device", device, "--json"]);
        assert_eq!(code, 0, "{device}: {err}");
        serde_json::from_str::<serde_json::Value>(stdout.trim()).unwrap()
    };
    let (cpu, gpu) = (run("cpu"), run("software"));
    assert_eq!(cpu["queries"], 40);
    for key in ["successes", "mean_length", "length_ratio"] {
        assert_eq!(cpu[key], gpu[key], "{key}: cpu {cpu} vs software {gpu}");
    }
    let (a, b) = (cpu["return_regret"].as_f64().unwrap(), gpu["return_regret"].as_f64().unwrap());
    assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "return regret cpu {a} vs software {b}");
}
