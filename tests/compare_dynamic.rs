//! `gridnav compare --preset dynamic` on a shipped room with moving obstacles: the planner rows
//! against `plan::spacetime` and `plan::replan` called here, the learners' rows against their
//! runs, the preset recorded in every row, the collisions column and the training figures
//! (Figs. 11-13); the default maps of the preset; a query the env cannot play among the movers is
//! refused before any training.

mod common;

use gridnav::agent::eval::step_limit_on;
use gridnav::agent::TrainConfig;
use gridnav::map::{self, Move, Preset, NUM_ACTIONS};
use gridnav::plan::aco::AcoParams;
use gridnav::plan::replan::{self, Planner, ReplanConfig};
use gridnav::plan::spacetime::{self, SpaceTimeConfig, SpaceTimeModel};
use gridnav::plan::AStar;
use serde_json::Value;
use std::path::PathBuf;

const ALGOS: [&str; 7] = ["spacetime-value-iteration", "spacetime-astar", "replan-astar", "replan-aco", "blind-astar", "ddqn", "gru-ddqn"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{what}: {a} vs {b}");
}

/// Mean of the values where `keep`; `None` for none (the table's rule for lengths of runs that
/// missed the goal).
fn mean_where(v: &[(bool, f64)]) -> Option<f64> {
    let kept: Vec<f64> = v.iter().filter(|(k, _)| *k).map(|(_, x)| *x).collect();
    (!kept.is_empty()).then(|| kept.iter().sum::<f64>() / kept.len() as f64)
}

fn assert_opt(row: &Value, key: &str, want: Option<f64>) {
    match want {
        Some(w) => close(f(&row[key]), w, &format!("{key} of {row}")),
        None => assert!(row[key].is_null(), "{key} of {row} should be null"),
    }
}

#[test]
fn compare_dynamic_room_matches_the_library() {
    let out = common::scratch("compare-dynamic");
    let o = out.display().to_string();
    let map_path = root().join("maps/dynamic-room-a.map");
    let m = map_path.display().to_string();
    let args = ["compare", "--preset", "dynamic", "--maps", &m, "--seeds", "2", "--iterations", "400", "--device", "cpu", "--out", &o];
    let (code, stdout, err) = common::gridnav(&[&args[..], &["--json", "--jobs", "2"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("4 task(s) to run, 0 finished"), "{err}");
    // every learner's greedy rollout here scores what its run recorded
    assert!(!err.contains("warning:"), "{err}");
    let rows: Vec<Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.iter().map(|r| r["algo"].as_str().unwrap()).collect::<Vec<_>>(), ALGOS);
    let row = |a: &str| rows.iter().find(|r| r["algo"] == a).unwrap();
    for r in &rows {
        assert_eq!(r["map"], "dynamic-room-a", "{r}");
        assert_eq!(r["preset"], "dynamic", "{r}");
        let c = f(&r["collision_rate"]);
        assert!((0.0..=1.0).contains(&c), "{r}");
    }

    // the library, called here on the same query and step limit
    let (grid, movers) = map::movers_for(&map_path).unwrap();
    let movers = movers.expect("the shipped room has movers");
    let scen = map::read_scen(&root().join("maps/dynamic-room-a.map.scen")).unwrap();
    let (start, goal) = (scen[0].start, scen[0].goal);
    let cfg = TrainConfig { preset: Preset::Dynamic, ..Default::default() };
    let limit = step_limit_on(cfg.step_limit, &grid);

    let st = spacetime::search(&grid, &movers, start, goal, &SpaceTimeConfig::new(limit)).unwrap();
    let r = row("spacetime-astar");
    close(f(&r["length_mean"]), st.length, "space-time A* length");
    assert_eq!((f(&r["length_ratio_mean"]), f(&r["success_rate"]), f(&r["collision_rate"]), f(&r["seeds"])), (1.0, 1.0, 0.0, 1.0));
    assert!(r["return_regret_mean"].is_null(), "{r}");

    let model = SpaceTimeModel::new(&grid, &movers, goal, Preset::Dynamic.params(), true, false);
    let values = spacetime::solve(&model).unwrap();
    let opt = values.rollout(&model, start, limit as usize);
    let r = row("spacetime-value-iteration");
    assert_eq!(f(&r["return_regret_mean"]), 0.0);
    assert_eq!(f(&r["success_rate"]), opt.reached_goal as u8 as f64);
    assert_eq!(f(&r["collision_rate"]), opt.collided as u8 as f64);
    assert_opt(r, "length_mean", opt.reached_goal.then_some(opt.length));
    assert_opt(r, "length_ratio_mean", opt.reached_goal.then_some(opt.length / st.length));

    let rc = ReplanConfig::new(limit);
    let ra = replan::replan(&grid, &movers, start, goal, &Planner::AStar, &rc).unwrap();
    let r = row("replan-astar");
    assert_eq!((f(&r["success_rate"]), f(&r["collision_rate"])), (ra.success as u8 as f64, ra.collided as u8 as f64));
    assert_opt(r, "length_mean", ra.success.then_some(ra.length));
    assert_opt(r, "length_ratio_mean", ra.success.then(|| ra.length / st.length));

    // ACO: one replanning run per seed of the learners (0 and 1)
    let aco: Vec<_> = (0..2)
        .map(|seed| replan::replan(&grid, &movers, start, goal, &Planner::Aco { params: AcoParams::default(), seed }, &rc).unwrap())
        .collect();
    let r = row("replan-aco");
    assert_eq!(f(&r["seeds"]), 2.0);
    close(f(&r["success_rate"]), aco.iter().map(|a| a.success as u8 as f64).sum::<f64>() / 2.0, "replan-aco success");
    close(f(&r["collision_rate"]), aco.iter().map(|a| a.collided as u8 as f64).sum::<f64>() / 2.0, "replan-aco collisions");
    assert_opt(r, "length_mean", mean_where(&aco.iter().map(|a| (a.success, a.length)).collect::<Vec<_>>()));

    // the static A* path walked blindly under the collision rule
    let path = AStar::new().search(&grid, start, goal, false).path.unwrap();
    let traj = movers.trajectories();
    let mut hit = None;
    for (t, w) in path.windows(2).enumerate() {
        let a = (0..NUM_ACTIONS).find(|&a| grid.apply(w[0], a, false) == Move::To(w[1])).unwrap();
        if spacetime::apply(&grid, &traj, w[0], a, t as u32, false) == Move::Collision {
            hit = Some(t);
            break;
        }
    }
    let r = row("blind-astar");
    assert_eq!(f(&r["collision_rate"]), hit.is_some() as u8 as f64, "{r}");
    assert_eq!(f(&r["success_rate"]), hit.is_none() as u8 as f64, "{r}");
    assert!(hit.is_some(), "the shipped room's row 0: the movers cross the static A* path");

    // the learners: their runs' summaries, and a collision flag per seed
    for (algo, model) in [("ddqn", "mlp"), ("gru-ddqn", "gru")] {
        let summaries: Vec<Value> = (0..2)
            .map(|s| {
                let p = out.join(format!("runs/dynamic-room-a-{model}-seed{s}/summary.json"));
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
            })
            .collect();
        let r = row(algo);
        assert_eq!(f(&r["seeds"]), 2.0);
        for s in &summaries {
            assert_eq!(s["movers"], 5, "the runs trained among the movers: {s}");
            assert_eq!(s["preset"], "dynamic", "{s}");
            close(f(&s["optimal_length"]), st.length, "the runs' length reference is space-time A*");
        }
        let regrets: Vec<f64> = summaries.iter().map(|s| f(&s["return_regret"])).collect();
        close(f(&r["return_regret_mean"]), (regrets[0] + regrets[1]) / 2.0, "learner regret");
        close(f(&r["success_rate"]), summaries.iter().map(|s| f(&s["success_rate"])).sum::<f64>() / 2.0, "learner success");
        // a run that reached the goal did not collide
        assert!(f(&r["collision_rate"]) <= 1.0 - f(&r["success_rate"]) + 1e-12, "{r}");
    }

    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.starts_with("# gridnav compare: preset `dynamic`, 2 seed(s), 400 training iterations"), "{md}");
    assert!(md.contains("## dynamic-room-a (20x20, 5 movers of joint period 24, start (0, 0), goal (19, 19), space-time A* "), "{md}");
    assert!(md.contains("| success | collisions |\n"), "{md}");
    assert!(md.contains("| blind-astar | 1 |"), "{md}");
    assert!(md.contains("collides on ") && md.contains(" queries of dynamic-room-a.map.scen"), "{md}");
    assert!(md.contains("## Verdict\n\nMoving obstacles, reward `dynamic`, 1 map(s), 2 seed(s) per learner."), "{md}");
    assert!(md.contains("On these maps") && !md.contains("NaN") && !md.contains("-0.0000"), "{md}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",success_rate,collision_rate"), "{csv}");
    assert_eq!(csv.lines().count(), 1 + ALGOS.len());
    assert!(csv.lines().skip(1).all(|l| l.starts_with("dynamic-room-a,") && l.contains(",dynamic,")), "{csv}");

    for name in ["paths", "convergence", "q", "reward", "loss"] {
        let file = out.join(format!("{name}-dynamic-room-a.png"));
        let img = image::open(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display())).to_rgb8();
        assert!(img.width() >= 400 && img.height() >= 300, "{}", file.display());
    }
    // the curves are the learners': GRU-DDQN's blue line is drawn in the training figures
    let q = image::open(out.join("q-dynamic-room-a.png")).unwrap().to_rgb8();
    let blue = q.pixels().filter(|p| p.0 == gridnav::render::BLUE).count();
    assert!(blue > 50, "q figure: only {blue} pixels of GRU-DDQN's colour");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn dynamic_preset_defaults_to_the_rooms_with_movers() {
    let out = common::scratch("compare-dynamic-default");
    // --slurm without --submit plans the sweep and writes the job script, training nothing
    let (code, _, err) = common::gridnav(&["compare", "--preset", "dynamic", "--slurm", "--out", &out.display().to_string()]);
    assert_eq!(code, 0, "{err}");
    let sweep = std::fs::read_to_string(out.join("sweep.toml")).unwrap();
    assert!(sweep.contains("preset = \"dynamic\""), "{sweep}");
    assert!(sweep.contains("dynamic-room-a.map") && sweep.contains("dynamic-room-b.map"), "{sweep}");
    assert!(!sweep.contains("paper-"), "{sweep}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_query_a_mover_blocks_is_refused_before_training() {
    let dir = common::fresh_dir("compare-dynamic-bad");
    let m = dir.join("box.map");
    std::fs::write(&m, "type octile\nheight 5\nwidth 5\nmap\n.....\n.....\n.....\n.....\n.....\n").unwrap();
    // the mover stands on the start (0, 0) at step 0
    std::fs::write(dir.join("box.map.movers"), "bounce phase=0 0,0 1,0 2,0\n").unwrap();
    std::fs::write(dir.join("box.map.scen"), "version 1\n0\tbox.map\t5\t5\t0\t0\t4\t4\t5.65685425\n").unwrap();
    let out = dir.join("out");
    let (code, _, err) =
        common::gridnav(&["compare", "--maps", &m.display().to_string(), "--device", "cpu", "--out", &out.display().to_string()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("box.map: the query (0, 0) -> (4, 4) (row 0 of its .scen) among its 1 movers"), "{err}");
    assert!(err.contains("occupied by a moving obstacle at step 0"), "{err}");
    assert!(!out.join("runs").exists(), "nothing trained");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--config FILE` is the learners' base: with configs/acceptance-gru.toml every GRU-DDQN run
/// has its 1 x 32 GRU over n = 4, both learners its batch 512 and learning-rate decay, and the
/// comparison keeps its own preset, iterations and seeds.
#[test]
fn a_config_file_is_the_learners_base() {
    let out = common::scratch("compare-dynamic-config");
    let args = ["compare", "--preset", "dynamic", "--config", "configs/acceptance-gru.toml", "--iterations", "3000", "--seeds", "2"];
    let (code, _, err) = common::gridnav(&[&args[..], &["--slurm", "--out", &out.display().to_string()]].concat());
    assert_eq!(code, 0, "{err}");
    let sweep = std::fs::read_to_string(out.join("sweep.toml")).unwrap();
    assert!(sweep.contains("base = ") && sweep.contains("acceptance-gru.toml"), "{sweep}");
    let mut models = Vec::new();
    for line in std::fs::read_to_string(out.join("tasks.jsonl")).unwrap().lines() {
        let task: Value = serde_json::from_str(line).unwrap();
        let c: TrainConfig = serde_json::from_value(task["config"].clone()).unwrap();
        assert_eq!((c.preset, c.iterations, c.batch, c.lr_end), (Preset::Dynamic, 3000, 512, 0.02));
        if c.model == gridnav::nn::Model::Gru {
            assert_eq!((c.layers, c.hidden, c.window), (1, 32, 4));
        }
        models.push((c.model, c.seed));
    }
    assert_eq!(models.len(), 2 * 2 * 2, "2 maps x 2 learners x 2 seeds: {models:?}");
    let _ = std::fs::remove_dir_all(&out);
}
