//! Training on generated maps (issue 11): the generations are a pure function of (run seed,
//! generation index) and differ from each other and from the held-out validation maps, the loop
//! swaps a new generation in every `refresh` iterations, metrics.csv gains the validation
//! columns, task.json records the generate block so `--resume` continues the same task, and bad
//! generate settings are refused before any work starts.

use gridnav::agent::task::{Generation, Validation};
use gridnav::agent::{self, TrainConfig, TrainTask};
use gridnav::env::MapBank;
use std::path::Path;

mod common;
use common::{gridnav, Recorder};

fn tmp(name: &str) -> String {
    common::scratch(&format!("generalise-{name}")).display().to_string()
}

/// A small generated-maps config: 6 maps of 8..12 cells a side, 16 pairs each.
fn small() -> TrainConfig {
    let mut c = TrainConfig {
        envs: 16,
        batch: 32,
        iterations: 200,
        log_every: 100,
        pairs_per_map: 16,
        validation_queries: 8,
        seed: 3,
        ..Default::default()
    };
    c.generate.count = 6;
    c.generate.size_min = 8;
    c.generate.size_max = 12;
    c.generate.refresh = 50;
    c
}

#[test]
fn generations_are_deterministic_distinct_and_disjoint_from_validation() {
    let cfg = small();
    let g0 = Generation::new(&cfg, 0).unwrap();
    let again = Generation::new(&cfg, 0).unwrap();
    let g1 = Generation::new(&cfg, 1).unwrap();
    assert_eq!(g0.maps.len(), 6);
    for (a, b) in g0.maps.iter().zip(&again.maps) {
        assert_eq!((&a.1, &a.2), (&b.1, &b.2), "same seed and generation, same map and pairs");
    }
    assert_eq!(g0.moves, again.moves);
    assert_eq!(g0.maps[0].1.width(), 12, "map 0 of a generation has size_max");
    for (_, grid, table) in g0.maps.iter().chain(&g1.maps) {
        assert!((8..=12).contains(&grid.width()) && grid.width() == grid.height());
        assert_eq!(table.pairs.len(), 16);
    }
    let differ = g0.maps.iter().zip(&g1.maps).filter(|(a, b)| a.1 != b.1).count();
    assert_eq!(differ, 6, "generation 1 replaces every map");
    let other_seed = Generation::new(&TrainConfig { seed: 4, ..cfg.clone() }, 0).unwrap();
    assert!(other_seed.maps.iter().zip(&g0.maps).all(|(a, b)| a.1 != b.1), "another run seed, other maps");
    let val = Validation::new(&cfg).unwrap();
    assert_eq!(val.maps.len(), 8);
    for (_, grid, _) in &val.maps {
        assert!(g0.maps.iter().chain(&g1.maps).all(|(_, g, _)| g != grid), "a validation map is a training map");
    }
    // the same bank shape for every generation (what replace_bank needs)
    let env = cfg.env_config();
    let (b0, b1) = (g0.bank(&env).unwrap(), g1.bank(&env).unwrap());
    assert_eq!((b0.num_maps(), b0.stride, b0.max_height, b0.pairs.len()), (b1.num_maps(), b1.stride, b1.max_height, b1.pairs.len()));
    // the given move counts are A*'s (the bank built with A* agrees)
    let refs: Vec<_> = g1.maps.iter().map(|(_, g, t)| (g, t)).collect();
    assert_eq!(MapBank::new(&refs, &env).unwrap(), b1);
}

#[test]
fn the_loop_swaps_in_generation_it_over_refresh_every_refresh_iterations() {
    let cfg = small();
    let task = TrainTask::generated(&cfg, 0).unwrap();
    let inner = agent::make_backend(gridnav::gpu::Selected::Cpu, &cfg, &task).unwrap();
    let mut b = Recorder::new(inner);
    let s = agent::train(&cfg, &task, &mut b, None, None, &mut |_| {}).unwrap();
    let at: Vec<u64> = b.swaps.iter().map(|(it, _)| *it).collect();
    assert_eq!(at, [50, 100, 150]);
    let env = cfg.env_config();
    for (it, bank) in &b.swaps {
        assert_eq!(*bank, Generation::new(&cfg, it / 50).unwrap().bank(&env).unwrap(), "iteration {it}");
    }
    assert_ne!(b.swaps[0].1.cells, b.swaps[1].1.cells);
    assert_eq!((s.refreshes, s.validation_queries), (Some(3), Some(8)));
    let rows: Vec<(f64, f64)> =
        s.history.iter().map(|r| (r.validation_success_rate.unwrap(), r.validation_length_ratio.unwrap())).collect();
    assert_eq!(rows.len(), 2);
    for (rate, ratio) in rows {
        assert!((0.0..=1.0).contains(&rate) && (rate * 8.0).fract() == 0.0, "{rate}");
        assert!(ratio.is_nan() == (rate == 0.0) && (ratio.is_nan() || ratio >= 1.0 - 1e-9), "{ratio}");
    }
}

fn csv_column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let c = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    lines.map(|l| l.split(',').nth(c).unwrap().parse().unwrap()).collect()
}

#[test]
fn generalise_config_smoke_run_writes_validation_columns_and_resume_continues() {
    let out = tmp("smoke");
    let small = [
        "--device",
        "cpu",
        "--envs",
        "64",
        "--batch",
        "64",
        "--replay-steps",
        "64",
        "--log-every",
        "100",
        "--generate-count",
        "16",
        "--generate-refresh",
        "100",
        "--validation-queries",
        "16",
    ];
    let mut args = vec!["train", "--config", "configs/generalise-mlp.toml", "--iterations", "300", "--out", &out, "--json"];
    args.extend(small);
    let (code, stdout, err) = gridnav(&args);
    assert_eq!(code, 0, "{err}");
    let s: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(s["validation_queries"], 16);
    assert_eq!(s["refreshes"], 2, "{s}");
    let rate = s["validation_success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    let dir = Path::new(&out);
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv_column(&csv, "iteration"), [100.0, 200.0, 300.0]);
    for (rate, ratio) in csv_column(&csv, "validation_success_rate").into_iter().zip(csv_column(&csv, "validation_length_ratio")) {
        assert!((0.0..=1.0).contains(&rate) && (rate * 16.0).fract().abs() < 1e-3, "{rate}");
        assert!(if rate == 0.0 { ratio.is_nan() } else { (1.0..3.0).contains(&ratio) }, "{rate} {ratio}");
    }
    let task: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("task.json")).unwrap()).unwrap();
    assert_eq!(task["generate"]["generate"]["count"], 16);
    assert_eq!(task["generate"]["pairs_per_map"], 64);
    assert_eq!(task["maps"][0]["name"], "validation-0");
    let cfg = TrainConfig::from_toml(&dir.join("config.toml")).unwrap();
    let shipped =
        TrainConfig::from_toml(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/generalise-mlp.toml"))).unwrap();
    assert!(shipped.goal_scale > 0.0, "the shipped config observes the goal in cells");
    assert_eq!((cfg.generate.count, cfg.goal_scale, cfg.model), (16, shipped.goal_scale, gridnav::nn::Model::Mlp));

    // resume to 500: rows 100..500, the task starts on generation 3 (no swap at 300), one refresh at 400
    let (code, stdout, err) = gridnav(&["train", "--resume", &out, "--iterations", "500", "--device", "cpu", "--json"]);
    assert_eq!(code, 0, "{err}");
    let s: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(s["refreshes"], 1, "{s}");
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv_column(&csv, "iteration"), [100.0, 200.0, 300.0, 400.0, 500.0]);
    // a flag that would change the task, and a config edited behind the run's back, are refused
    let (code, _, err) = gridnav(&["train", "--resume", &out, "--generate-count", "8", "--device", "cpu"]);
    assert_ne!(code, 0);
    assert!(err.contains("--generate-count cannot change it"), "{err}");
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap().replace("pairs_per_map = 64", "pairs_per_map = 32");
    std::fs::write(dir.join("config.toml"), toml).unwrap();
    let (code, _, err) = gridnav(&["train", "--resume", &out, "--iterations", "600", "--device", "cpu"]);
    assert_ne!(code, 0);
    assert!(err.contains("records pairs_per_map = 64 (config: 32)"), "{err}");
}

#[test]
fn bad_generate_and_validation_settings_are_refused_before_any_work() {
    let out = tmp("bad");
    for (flags, needle) in [
        (vec!["--generate-count", "4", "--generate-size-min", "40"], "generate.size_min = 40 is above generate.size_max = 32"),
        (vec!["--generate-count", "4", "--generate-coverage-max", "0.9"], "generate.coverage_max = 0.9 is outside [0, 0.6]"),
        (vec!["--generate-count", "4", "--pair-distance-min", "9", "--pair-distance-max", "3"], "pair_distance_max = 3 is below"),
        (vec!["--generate-count", "4", "--maps", "maps/paper-10x10-*.map"], "--maps cannot be combined with it"),
        (
            vec!["--generate-count", "4", "--generate-size-max", "4", "--generate-size-min", "4", "--pair-distance-min", "30"],
            "widen the pair distance range",
        ),
        // several maps with scenarios train on those, but their validation pairs must be in range
        (vec!["--maps", "maps/paper-10x10-*.map", "--pair-distance-min", "30"], "validation query 1 on maps/paper-10x10-"),
    ] {
        let mut args = vec!["train", "--device", "cpu", "--iterations", "10", "--out", &out];
        args.extend(flags);
        let (code, _, err) = gridnav(&args);
        assert_ne!(code, 0, "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!Path::new(&out).join("config.toml").exists(), "{args:?} wrote a run folder");
    }
}

#[test]
fn maps_without_a_scen_train_on_ranged_pair_tables() {
    let dir = tmp("maps");
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["paper-10x10-10.map", "paper-10x10-30.map"] {
        std::fs::copy(Path::new("maps").join(name), Path::new(&dir).join(name)).unwrap();
    }
    let out = tmp("maps-run");
    let pattern = format!("{dir}/*.map");
    let args = [
        "train",
        "--device",
        "cpu",
        "--maps",
        &pattern,
        "--iterations",
        "100",
        "--log-every",
        "100",
        "--envs",
        "8",
        "--batch",
        "16",
        "--pairs-per-map",
        "20",
        "--pair-distance-min",
        "3",
        "--pair-distance-max",
        "6",
        "--draw-maps",
        "true",
        "--out",
        &out,
    ];
    let (code, _, err) = gridnav(&args);
    assert_eq!(code, 0, "{err}");
    let task: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(Path::new(&out).join("task.json")).unwrap()).unwrap();
    let maps = task["maps"].as_array().unwrap();
    assert_eq!(maps.len(), 2);
    for m in maps {
        let pairs = m["pairs"].as_array().unwrap();
        assert_eq!(pairs.len(), 20);
        assert!(pairs.iter().all(|p| (3.0..=6.0).contains(&p["optimal"].as_f64().unwrap())), "{pairs:?}");
    }
    // two maps: validation queries on them rank the nets (the eval query first)
    let csv = std::fs::read_to_string(Path::new(&out).join("metrics.csv")).unwrap();
    let rates = csv_column(&csv, "validation_success_rate");
    assert_eq!(rates.len(), 1, "{csv}");
    assert!((0.0..=1.0).contains(&rates[0]), "{csv}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(Path::new(&out).join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["validation_queries"], 64);
    assert!(s["map"].as_str().unwrap().ends_with("paper-10x10-10.map"), "{}", s["map"]);
}
