//! `gridnav train` / `eval` as a user runs them: a short training smoke run writes the whole
//! run folder, the checkpoint is valid safetensors with PyTorch's keys, `--resume` continues,
//! a diverging run stops with a clear message and keeps its last good checkpoint, and bad
//! config values are rejected before any work starts.

use std::path::Path;

mod common;
use common::gridnav;

fn tmp(name: &str) -> String {
    common::scratch(&format!("train-{name}")).display().to_string()
}

const MAP: &str = "maps/paper-10x10-20.map";
const SCEN: &str = "maps/paper-10x10-20.map.scen";

#[test]
fn train_smoke_writes_the_run_folder_and_resume_continues() {
    let out = tmp("smoke");
    let args = [
        "train",
        "--device",
        "cpu",
        "--map",
        MAP,
        "--scen",
        SCEN,
        "--iterations",
        "300",
        "--log-every",
        "100",
        "--envs",
        "16",
        "--batch",
        "32",
        "--out",
        &out,
        "--json",
    ];
    let (code, stdout, err) = gridnav(&args);
    assert_eq!(code, 0, "{err}");
    let s: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for key in [
        "success_rate",
        "mean_length",
        "optimal_length",
        "length_ratio",
        "return",
        "optimal_return",
        "return_regret",
        "wall_s",
        "env_steps",
        "updates",
        "device",
        "adapter",
        "model",
        "preset",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}: {s}");
    }
    assert_eq!(s["env_steps"], 300 * 16);
    assert_eq!(s["device"], "cpu");
    assert_eq!(s["model"], "gru");
    assert_eq!(s["preset"], "clearance");
    assert!((s["optimal_length"].as_f64().unwrap() - 15.24264069).abs() < 1e-6);
    let dir = Path::new(&out);
    for f in ["config.toml", "metrics.csv", "summary.json", "checkpoint.safetensors", "resume.safetensors", "path.png", "curves.png"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 3, "{metrics}");
    // the checkpoint holds the PyTorch state_dict keys and shapes of nn.GRU(11, 8, 3) + fc1/fc2
    let bytes = std::fs::read(dir.join("checkpoint.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["gru.weight_ih_l0"]["shape"], serde_json::json!([24, 11]));
    assert_eq!(header["gru.weight_hh_l2"]["shape"], serde_json::json!([24, 8]));
    assert_eq!(header["fc1.weight"]["shape"], serde_json::json!([64, 8]));
    assert_eq!(header["fc2.bias"]["shape"], serde_json::json!([8]));
    // eval reads the run back and writes a trace with one object per step
    let trace = format!("{out}/trace.jsonl");
    let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--map", MAP, "--scen", SCEN, "--trace", &trace, "--json"]);
    assert_eq!(code, 0, "{err}");
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert!(e["success_rate"].as_f64().is_some());
    let first: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&trace).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(first["window"].as_array().unwrap().len(), 8);
    assert_eq!(first["window"][7].as_array().unwrap().len(), 11);
    assert_eq!(first["q"].as_array().unwrap().len(), 8);
    // q_star: Q* of value iteration at the start, whose max is V*(start)
    let q_star: Vec<f64> = first["q_star"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(q_star.len(), 8);
    let v_start = e["optimal_return"].as_f64().unwrap();
    let max_q = q_star.iter().cloned().fold(f64::MIN, f64::max);
    assert!((max_q - v_start).abs() < 1e-9 * v_start.abs().max(1.0), "max Q* {max_q} vs V*(start) {v_start}");
    assert_eq!((first["x"].as_u64(), first["y"].as_u64()), (Some(0), Some(0)));
    // resume: continue the same run to 500 iterations
    let (code, stdout, err) = gridnav(&["train", "--device", "cpu", "--resume", &out, "--iterations", "500", "--json"]);
    assert_eq!(code, 0, "{err}");
    let s2: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(s2["iterations"], 500);
    assert!(s2["updates"].as_u64().unwrap() > s["updates"].as_u64().unwrap());
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let last_it: Vec<&str> = metrics.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(last_it, vec!["100", "200", "300", "400", "500"]);
    // keep_best (default): the result is the log with the highest greedy return, over the
    // resumed run too (later logs win ties)
    let greedy: Vec<(u64, f64)> = metrics
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[16].parse().unwrap())
        })
        .collect();
    let best = greedy.iter().cloned().fold((0, f64::MIN), |b, (i, g)| if g >= b.1 { (i, g) } else { b });
    assert_eq!(s2["result_iteration"].as_u64(), Some(best.0), "{greedy:?}");
    assert!((s2["return"].as_f64().unwrap() - best.1).abs() < 1e-3, "{} vs {greedy:?}", s2["return"]);
}

#[test]
fn divergence_stops_with_a_clear_message_and_keeps_the_last_checkpoint() {
    let out = tmp("nan");
    // an absurd learning rate with SGD blows the parameters up to Inf/NaN; learning starts
    // after the first log, so a healthy checkpoint exists before it diverges
    let (code, _, err) = gridnav(&[
        "train",
        "--device",
        "cpu",
        "--map",
        MAP,
        "--scen",
        SCEN,
        "--iterations",
        "2000",
        "--log-every",
        "20",
        "--learning-starts",
        "30",
        "--envs",
        "8",
        "--batch",
        "16",
        "--optimizer",
        "sgd",
        "--lr",
        "1e30",
        "--clip",
        "0",
        "--out",
        &out,
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("training diverged at iteration") && err.contains("the last good checkpoint (iteration 20) is kept"), "{err}");
    assert!(!err.contains("panicked"));
    // the kept checkpoint is finite
    let bytes = std::fs::read(format!("{out}/checkpoint.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let data = &bytes[8 + n..];
    assert!(data.chunks_exact(4).all(|c| f32::from_le_bytes(c.try_into().unwrap()).is_finite()));
}

#[test]
fn bad_config_values_are_rejected_before_work_starts() {
    for (args, needle) in [
        (vec!["--lr", "-0.001"], "lr = -0.001"),
        (vec!["--epsilon-start", "1.5"], "epsilon_start = 1.5"),
        (vec!["--window", "0"], "window = 0"),
        (vec!["--batch", "60000", "--envs", "2", "--replay-steps", "100"], "larger than the replay ring"),
        (vec!["--envs", "0"], "envs = 0"),
        (vec!["--exact-targets", "true", "--action-gap", "0.5"], "does not combine with her_fraction = 0, action_gap = 0.5"),
    ] {
        let mut a = vec!["train", "--device", "cpu", "--out", "/nonexistent/should-not-be-created"];
        a.extend(args);
        let (code, _, err) = gridnav(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(needle) && err.lines().count() == 1, "{a:?}: {err}");
    }
    // exact targets (one goal's Q*) on several maps, or on a wgpu device: refused before a run
    // folder is made
    let out = tmp("exact-refused");
    for (args, needle) in [
        (vec!["--device", "cpu", "--maps", "maps/paper-10x10-*.map"], "needs a task of one map with one goal and no movers"),
        (vec!["--device", "software"], "runs on the cpu device only"),
    ] {
        let mut a = vec!["train", "--exact-targets", "true", "--iterations", "200", "--out", &out];
        a.extend(args);
        let (code, _, err) = gridnav(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(needle) && err.lines().count() == 1, "{a:?}: {err}");
        assert!(!Path::new(&out).exists(), "{a:?} made {out}");
    }
    // an unknown key in a config file names the file
    let dir = tmp("cfg");
    std::fs::create_dir_all(&dir).unwrap();
    let f = format!("{dir}/c.toml");
    std::fs::write(&f, "lr = 0.01\nlearning_rat = 3\n").unwrap();
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--config", &f, "--out", &dir]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("c.toml") && err.contains("learning_rat"), "{err}");
}

/// `--exact-targets true` reaches the training loop through the command line: the run is
/// recorded with it, and from its first update on its losses are not those of the TD run of the
/// same seed (the targets are Q*, not r + gamma Q').
#[test]
fn exact_targets_train_through_the_cli() {
    let loss_column = |exact: &str| {
        let out = tmp(&format!("exact-{exact}"));
        let args = ["train", "--device", "cpu", "--map", MAP, "--scen", SCEN, "--iterations", "300", "--log-every", "100"];
        let more = ["--envs", "16", "--batch", "32", "--exact-targets", exact, "--out", &out];
        let (code, _, err) = gridnav(&[&args[..], &more].concat());
        assert_eq!(code, 0, "{err}");
        let config = std::fs::read_to_string(format!("{out}/config.toml")).unwrap();
        assert!(config.lines().any(|l| l == format!("exact_targets = {exact}")), "{config}");
        let csv = std::fs::read_to_string(format!("{out}/metrics.csv")).unwrap();
        let col = csv.lines().next().unwrap().split(',').position(|c| c == "loss").unwrap();
        csv.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<f64>().unwrap()).collect::<Vec<_>>()
    };
    let (td, exact) = (loss_column("false"), loss_column("true"));
    assert_eq!((td.len(), exact.len()), (3, 3));
    for (i, (t, e)) in td.iter().zip(&exact).enumerate() {
        assert!(t.is_finite() && e.is_finite() && t != e, "log {i}: TD loss {t}, exact-target loss {e}");
    }
}

/// `--fc` sets the width of the fully connected layers: the checkpoint's fc tensors have it, and a
/// bare checkpoint (no config.toml beside it) is evaluated with that width, giving the same
/// scores as its run folder.
#[test]
fn the_fc_width_is_trained_saved_and_read_back_by_eval() {
    for (model, fc) in [("mlp", "24"), ("gru", "16")] {
        let out = tmp(&format!("fc-{model}"));
        let args = ["train", "--device", "cpu", "--model", model, "--fc", fc, "--layers", "1", "--map", MAP, "--scen", SCEN];
        let (code, _, err) = gridnav(&[&args[..], &["--iterations", "300", "--log-every", "100", "--out", &out]].concat());
        assert_eq!(code, 0, "{err}");
        let bytes = std::fs::read(format!("{out}/checkpoint.safetensors")).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let fc: u64 = fc.parse().unwrap();
        assert_eq!(header["fc1.weight"]["shape"][0], fc, "{model}: {}", header["fc1.weight"]);
        assert_eq!(header["fc2.bias"]["shape"][0], if model == "mlp" { fc } else { 8 }, "{model}");
        let bare = tmp(&format!("fc-{model}-bare"));
        std::fs::create_dir_all(&bare).unwrap();
        std::fs::copy(format!("{out}/checkpoint.safetensors"), format!("{bare}/net.safetensors")).unwrap();
        let eval = |how: &[&str]| {
            let (code, stdout, err) = gridnav(&[&["eval"], how, &["--map", MAP, "--episodes", "20", "--json"]].concat());
            assert_eq!(code, 0, "{model} {how:?}: {err}");
            let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
            (v["success_rate"].clone(), v["return"].clone())
        };
        assert_eq!(eval(&["--run", &out]), eval(&["--checkpoint", &format!("{bare}/net.safetensors")]), "{model}");
    }
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--fc", "0", "--out", "/nonexistent/should-not-be-created"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("fc = 0"), "{err}");
}

/// `--patch 5` (a 5x5 occupancy patch) with both models on cpu and the GRU on the software
/// adapter: the net's first layer reads 11 + 25 = 36 floats, the checkpoint records patch = 5,
/// and eval runs it from its run folder and as a bare checkpoint (the patch read from the
/// tensors' width) with the same scores. The same with `--visits 3` (3x3 visit marks: 9 more
/// floats, recorded as visits = 3; the bare checkpoint's patch is its width less 11 + 9), the
/// mlp on cpu without a patch and the GRU on the software adapter with the 5x5 patch; and the GRU
/// on cpu with the patch, visit marks and the route (8 more floats, recorded as route = true).
/// Refused with one clear line: a resume with another patch, visits or route, a checkpoint beside
/// a config of another patch, visits or route, bad patch and visits values (flag and TOML).
#[test]
fn the_occupancy_patch_is_trained_saved_and_read_back_by_eval() {
    for (device, model, patch, visits, route) in [
        ("cpu", "gru", 5u32, 0u32, false),
        ("cpu", "mlp", 5, 0, false),
        ("software", "gru", 5, 0, false),
        ("cpu", "mlp", 0, 3, false),
        ("software", "gru", 5, 3, false),
        ("cpu", "gru", 5, 3, true),
    ] {
        let what = format!("{device} {model} patch {patch} visits {visits} route {route}");
        let out = tmp(&format!("patch-{device}-{model}-{patch}-{visits}-{route}"));
        let (p, v, r) = (patch.to_string(), visits.to_string(), route.to_string());
        let args = [
            "train", "--device", device, "--model", model, "--patch", &p, "--visits", &v, "--route", &r, "--map", MAP, "--scen", SCEN,
            "--envs", "16",
        ];
        let (code, _, err) = gridnav(&[&args[..], &["--batch", "32", "--iterations", "200", "--log-every", "100", "--out", &out]].concat());
        assert_eq!(code, 0, "{what}: {err}");
        let config = std::fs::read_to_string(format!("{out}/config.toml")).unwrap();
        assert!(config.lines().any(|l| l == format!("patch = {patch}")), "{what}: {config}");
        assert!(config.lines().any(|l| l == format!("visits = {visits}")), "{what}: {config}");
        assert!(config.lines().any(|l| l == format!("route = {route}")), "{what}: {config}");
        let width = 11 + patch * patch + visits * visits + if route { 8 } else { 0 };
        let bytes = std::fs::read(format!("{out}/checkpoint.safetensors")).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let first = if model == "gru" { "gru.weight_ih_l0" } else { "fc1.weight" };
        let rows = if model == "gru" { 24 } else { 64 };
        assert_eq!(header[first]["shape"], serde_json::json!([rows, width]), "{what}: {}", header[first]);
        assert_eq!(header["__metadata__"]["patch"], p.as_str(), "{what}");
        assert_eq!(header["__metadata__"]["visits"], v.as_str(), "{what}");
        assert_eq!(header["__metadata__"]["route"], r.as_str(), "{what}");
        let bare = tmp(&format!("patch-{device}-{model}-{patch}-{visits}-{route}-bare"));
        std::fs::create_dir_all(&bare).unwrap();
        std::fs::copy(format!("{out}/checkpoint.safetensors"), format!("{bare}/net.safetensors")).unwrap();
        let eval = |how: &[&str]| {
            let (code, stdout, err) = gridnav(&[&["eval"], how, &["--map", MAP, "--episodes", "20", "--json"]].concat());
            assert_eq!(code, 0, "{what} {how:?}: {err}");
            let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
            assert_eq!(v["queries"], 20, "{what}: {v}");
            (v["success_rate"].clone(), v["return"].clone())
        };
        assert_eq!(eval(&["--run", &out]), eval(&["--checkpoint", &format!("{bare}/net.safetensors")]), "{what}");
        // the same checkpoint beside a config whose input differs is refused, and so is a resume
        // that would change the input
        let refused = |name: &str, edit: (&str, &str), eval_err: &str, flag: [&str; 2], resume_err: &str| {
            let other = tmp(name);
            std::fs::create_dir_all(&other).unwrap();
            std::fs::copy(format!("{out}/checkpoint.safetensors"), format!("{other}/checkpoint.safetensors")).unwrap();
            std::fs::write(format!("{other}/config.toml"), config.replace(edit.0, edit.1)).unwrap();
            let (code, _, err) = gridnav(&["eval", "--checkpoint", &format!("{other}/checkpoint.safetensors"), "--map", MAP]);
            assert_eq!(code, 2, "{err}");
            assert!(err.contains(eval_err) && err.lines().count() == 1, "{err}");
            let (code, _, err) = gridnav(&["train", "--device", "cpu", "--resume", &out, flag[0], flag[1], "--iterations", "300"]);
            assert_eq!(code, 2, "{err}");
            assert!(err.contains(resume_err), "{err}");
        };
        if (device, model, visits) == ("cpu", "mlp", 3) {
            refused(
                "visits-other-config",
                ("visits = 3", "visits = 0"),
                "the net reads 20 observation floats (11 floats and 3x3 visit marks), but its config.toml has patch = 0, visits = 0 and route = false",
                ["--visits", "5"],
                "continues a net trained with visits = 3 (its config.toml); --visits 5 would change its input",
            );
        }
        if route {
            refused(
                "route-other-config",
                ("route = true", "route = false"),
                "the net reads 53 observation floats (11 floats and a 5x5 occupancy patch and 3x3 visit marks and the route (8 floats)), but its config.toml has patch = 5, visits = 3 and route = false",
                ["--route", "false"],
                "continues a net trained with route = true (its config.toml); --route false would change its input",
            );
        }
        if (device, model, visits) == ("cpu", "gru", 0) {
            refused(
                "patch-other-config",
                ("patch = 5", "patch = 3"),
                "the net reads 36 observation floats (11 floats and a 5x5 occupancy patch), but its config.toml has patch = 3",
                ["--patch", "3"],
                "continues a net trained with patch = 5 (its config.toml); --patch 3 would change its input",
            );
        }
    }
    for (field, bad, max) in
        [("patch", "1", 11), ("patch", "4", 11), ("patch", "13", 11), ("visits", "1", 7), ("visits", "4", 7), ("visits", "9", 7)]
    {
        let (code, _, err) =
            gridnav(&["train", "--device", "cpu", &format!("--{field}"), bad, "--out", "/nonexistent/should-not-be-created"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(&format!("{field} = {bad} must be 0 (off) or an odd side 3 ..= {max}")) && err.lines().count() == 1, "{err}");
    }
    let dir = tmp("patch-cfg");
    std::fs::create_dir_all(&dir).unwrap();
    let f = format!("{dir}/c.toml");
    for line in ["patch = 6", "visits = 6"] {
        std::fs::write(&f, format!("{line}\n")).unwrap();
        let (code, _, err) = gridnav(&["train", "--device", "cpu", "--config", &f, "--out", &dir]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("c.toml") && err.contains(&format!("{line} must be 0 (off) or an odd side 3 ..=")), "{err}");
    }
}
