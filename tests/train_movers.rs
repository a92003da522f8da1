//! `gridnav train` and `eval` on a map with moving obstacles (issue 14), as a user runs them:
//! the `<map>.movers` sidecar is loaded, recorded in the run folder, and the greedy evaluation is
//! scored against the space-time references (space-time A*'s length, the space-time value
//! iteration's V*(start, t = 0)); `eval --run` uses the recorded movers; `--resume` refuses a
//! changed sidecar and continues with the recorded one. On the CPU and on the software adapter.

mod common;
use common::{fresh_dir, gridnav};
use gridnav::map::{movers_for, Pos, Preset};
use gridnav::plan::spacetime::{self, SpaceTimeConfig, SpaceTimeModel};
use std::path::Path;

/// A 10 x 10 room cut by a wall at x = 5 with a gap at rows 8 and 9: a mover that stays put holds
/// the upper gap cell, another walks column 2 back and forth.
const MAP: &str = "type octile\nheight 10\nwidth 10\nmap\n\
                   .....@....\n.....@....\n.....@....\n.....@....\n.....@....\n\
                   .....@....\n.....@....\n.....@....\n..........\n..........\n";
const MOVERS: &str = "# the gap keeper and a walker\nbounce phase=0 5,8\nloop phase=3 2,2 2,3 2,4 2,5 2,6 2,7 3,7 3,6 3,5 3,4 3,3 3,2\n";
const SCEN: &str = "version 1\n0\troom.map\t10\t10\t0\t0\t9\t0\t17.0\n";

fn write_room(dir: &Path) -> String {
    let map = dir.join("room.map");
    std::fs::write(&map, MAP).unwrap();
    std::fs::write(dir.join("room.map.movers"), MOVERS).unwrap();
    std::fs::write(dir.join("room.map.scen"), SCEN).unwrap();
    map.display().to_string()
}

fn json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.trim().lines().last().unwrap()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// The space-time references of (0, 0) -> (9, 0) on the room under the clearance preset.
fn references(map: &str) -> (f64, f64) {
    let (grid, movers) = movers_for(Path::new(map)).unwrap();
    let movers = movers.unwrap();
    let (start, goal) = (Pos::new(0, 0), Pos::new(9, 0));
    let path = spacetime::search(&grid, &movers, start, goal, &SpaceTimeConfig::new(80)).unwrap();
    let fixed = gridnav::plan::AStar::new().search(&grid, start, goal, false).length.unwrap();
    assert!(path.length > fixed + 0.5, "space-time A* {} vs A* {fixed}: the movers make the robot detour", path.length);
    let model = SpaceTimeModel::new(&grid, &movers, goal, Preset::Clearance.params(), true, false);
    let v = spacetime::solve(&model).unwrap().value(start, 0);
    (path.length, v)
}

fn train_and_eval(device: &str, iterations: &str) {
    let dir = fresh_dir(&format!("train-movers-{device}"));
    let map = write_room(&dir);
    let scen = dir.join("room.map.scen").display().to_string();
    let out = dir.join("run").display().to_string();
    let (length, v_star) = references(&map);
    let args = [
        "train",
        "--device",
        device,
        "--map",
        &map,
        "--scen",
        &scen,
        "--iterations",
        iterations,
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
    assert!(err.contains("among 2 moving obstacles"), "{err}");
    let s = json(&stdout);
    assert_eq!(s["movers"], 2, "{s}");
    // the space-time optimum (longer than the static one, see `references`)
    assert!((s["optimal_length"].as_f64().unwrap() - length).abs() < 1e-9, "{s} vs space-time A* {length}");
    assert!((s["optimal_return"].as_f64().unwrap() - v_star).abs() < 1e-9, "{s} vs V*(start, 0) {v_star}");
    assert!(s["return_regret"].as_f64().unwrap().is_finite());
    // the run folder records the movers
    let task: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(Path::new(&out).join("task.json")).unwrap()).unwrap();
    assert_eq!((&task["maps"][0]["movers"], &task["maps"][0]["mover_count"]), (&"task/map-0.map.movers".into(), &2.into()), "{task}");
    let copy = gridnav::map::read_movers(&Path::new(&out).join("task/map-0.map.movers"), &gridnav::map::read_map(Path::new(&map)).unwrap());
    assert_eq!(copy.unwrap(), movers_for(Path::new(&map)).unwrap().1.unwrap());
    // eval of the run: its own query, among the recorded movers
    let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--json"]);
    assert_eq!(code, 0, "{err}");
    let e = json(&stdout);
    assert!((e["optimal_return"].as_f64().unwrap() - v_star).abs() < 1e-9, "{e}");
    assert_eq!(e["queries"], 1);
    // eval on the map: random queries among its movers
    let (code, stdout, err) = gridnav(&["eval", "--run", &out, "--map", &map, "--episodes", "5", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json(&stdout)["queries"], 5);
    // --resume refuses a changed sidecar, and continues once it is restored
    std::fs::write(dir.join("room.map.movers"), "bounce 5,8\n").unwrap();
    let (code, _, err) = gridnav(&["train", "--device", device, "--resume", &out, "--iterations", "300", "--json"]);
    assert_ne!(code, 0);
    assert!(err.contains("now holds 1 other movers") && err.contains("a resumed run keeps its movers"), "{err}");
    std::fs::write(dir.join("room.map.movers"), MOVERS).unwrap();
    let (code, stdout, err) = gridnav(&["train", "--device", device, "--resume", &out, "--iterations", "300", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json(&stdout)["movers"], 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_and_eval_among_movers_on_the_cpu() {
    train_and_eval("cpu", "200");
}

#[test]
fn train_and_eval_among_movers_on_the_software_adapter() {
    train_and_eval("software", "200");
}

/// A scenario whose start a mover holds at step 0 is refused with a clear message.
#[test]
fn a_start_on_a_mover_is_refused() {
    let dir = fresh_dir("train-movers-start");
    let map = write_room(&dir);
    std::fs::write(dir.join("room.map.movers"), "bounce 0,0 1,0\n").unwrap();
    let scen = dir.join("room.map.scen").display().to_string();
    let out = dir.join("run").display().to_string();
    let (code, _, err) = gridnav(&["train", "--device", "cpu", "--map", &map, "--scen", &scen, "--iterations", "10", "--out", &out]);
    assert_ne!(code, 0);
    assert!(err.contains("the evaluation query (0, 0) -> (9, 0)") && err.contains("start"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without a scenario: random pairs, those that fit the movers (the first of them is the
/// evaluation query, scored among the movers).
#[test]
fn random_pairs_among_movers_train() {
    let dir = fresh_dir("train-movers-random");
    let map = write_room(&dir);
    let out = dir.join("run").display().to_string();
    let args = [
        "train",
        "--device",
        "cpu",
        "--map",
        &map,
        "--iterations",
        "100",
        "--log-every",
        "50",
        "--envs",
        "8",
        "--batch",
        "16",
        "--out",
        &out,
        "--json",
    ];
    let (code, stdout, err) = gridnav(&args);
    assert_eq!(code, 0, "{err}");
    let s = json(&stdout);
    assert_eq!(s["movers"], 2, "{s}");
    let (grid, movers) = movers_for(Path::new(&map)).unwrap();
    let (start, goal) = (
        Pos::new(s["start"][0].as_u64().unwrap() as u32, s["start"][1].as_u64().unwrap() as u32),
        Pos::new(s["goal"][0].as_u64().unwrap() as u32, s["goal"][1].as_u64().unwrap() as u32),
    );
    let path = spacetime::search(&grid, &movers.unwrap(), start, goal, &SpaceTimeConfig::new(80)).unwrap();
    assert!((s["optimal_length"].as_f64().unwrap() - path.length).abs() < 1e-9, "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}
