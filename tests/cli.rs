//! The command line as a user meets it: the README's commands work, and every kind of bad
//! input gets one clear line on stderr and exit code 2, never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::gridnav;

fn tmp_dir(name: &str) -> PathBuf {
    common::fresh_dir(&format!("cli-{name}"))
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

/// Exit code 2, exactly one stderr line, naming the problem.
fn assert_bad_input(args: &[&str], needle: &str) {
    let (code, _out, err) = gridnav(args);
    assert_eq!(code, 2, "{args:?}: exit {code}, stderr: {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: want one stderr line, got: {err}");
    assert!(lines[0].contains(needle), "{args:?}: stderr {:?} does not mention {needle:?}", lines[0]);
}

const MAP: &str = "maps/paper-20x20-20.map";
const SCEN: &str = "maps/paper-20x20-20.map.scen";

#[test]
fn plan_on_a_shipped_map_from_the_readme() {
    let dir = tmp_dir("plan");
    let png = dir.join("p.png").display().to_string();
    let (code, out, err) = gridnav(&["plan", "--map", MAP, "--scen", SCEN, "--png", &png]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("length 32.1421"), "{out}");
    let img = image::open(&png).unwrap();
    // the map at 24 px per cell, and a legend strip below it
    assert_eq!(img.width(), 20 * 24);
    assert!(img.height() > 20 * 24 && img.height() < 20 * 24 + 100, "{}", img.height());

    let (code, out, _) = gridnav(&["plan", "--map", MAP, "--start", "0,0", "--goal", "19,19", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["algo"], "astar");
    assert_eq!(v["start"], serde_json::json!([0, 0]));
    assert!((v["length"].as_f64().unwrap() - 32.14213562).abs() < 1e-6);
    let path = v["path"].as_array().unwrap();
    assert_eq!(v["steps"].as_u64().unwrap() as usize, path.len() - 1);
    assert!(v["expanded"].as_u64().unwrap() > 0 && v["micros"].as_f64().is_some());

    // render the JSON path back, dashed
    let pj = write(&dir, "p.json", out.as_bytes());
    let png2 = dir.join("r.png").display().to_string();
    let (code, _, err) =
        gridnav(&["render", "--map", MAP, "--path", &pj, "--style", "dashed", "--scen", SCEN, "--row", "0", "-o", &png2, "--scale", "10"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(image::open(&png2).unwrap().width(), 200);
}

#[test]
fn every_row_of_a_scenario_is_planned_as_json_lines() {
    let dir = tmp_dir("rows");
    let mut text = String::from("version 1\n");
    for (sx, sy, gx, gy) in [(0, 0, 19, 19), (0, 0, 1, 0), (0, 0, 0, 0)] {
        text.push_str(&format!("0\tpaper-20x20-20.map\t20\t20\t{sx}\t{sy}\t{gx}\t{gy}\t0\n"));
    }
    let scen = write(&dir, "three.scen", text.as_bytes());
    let (code, out, err) = gridnav(&["plan", "--map", MAP, "--scen", &scen, "--json"]);
    assert_eq!(code, 0, "{err}");
    let lens: Vec<f64> = out.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["length"].as_f64().unwrap()).collect();
    assert_eq!(lens.len(), 3);
    assert!((lens[0] - 32.14213562).abs() < 1e-6 && lens[1] == 1.0 && lens[2] == 0.0, "{lens:?}");
}

#[test]
fn generate_then_check() {
    let dir = tmp_dir("gen");
    let m = dir.join("g.map").display().to_string();
    let s = dir.join("g.scen").display().to_string();
    let (code, _, err) = gridnav(&["maps", "generate", "--size", "16", "--coverage", "0.25", "--seed", "5", "--out", &m, "--scen", &s]);
    assert_eq!(code, 0, "{err}");
    let (code, out, _) = gridnav(&["maps", "check", &m, "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["free_cells"], 192);
    assert_eq!(v["width"], 16);
    // the scenario's optimal length is what A* finds
    let (code, out, _) = gridnav(&["plan", "--map", &m, "--scen", &s, "--row", "0", "--json"]);
    assert_eq!(code, 0);
    let row = std::fs::read_to_string(&s).unwrap();
    let want: f64 = row.lines().nth(1).unwrap().split('\t').nth(8).unwrap().parse().unwrap();
    let got = serde_json::from_str::<serde_json::Value>(out.trim()).unwrap()["length"].as_f64().unwrap();
    assert!((want - got).abs() < 1e-6);
    assert_bad_input(&["maps", "generate", "--size", "16", "--coverage", "0.9", "--out", &m], "--coverage 0.9 is out of range");
}

#[test]
fn generate_with_movers_writes_a_sidecar_that_check_reads() {
    let dir = tmp_dir("genmovers");
    let m = dir.join("g.map").display().to_string();
    let plain = dir.join("plain.map").display().to_string();
    let (code, out, err) = gridnav(&["maps", "generate", "--size", "16", "--coverage", "0.2", "--seed", "2", "--out", &m, "--movers", "5"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("g.map.movers (5 movers, joint period"), "{out}");
    let side = format!("{m}.movers");
    assert_eq!(std::fs::read_to_string(&side).unwrap().lines().filter(|l| !l.starts_with('#')).count(), 5);
    // the movers have their own seed stream: the map is the one generated without them
    let (code, _, _) = gridnav(&["maps", "generate", "--size", "16", "--coverage", "0.2", "--seed", "2", "--out", &plain]);
    assert_eq!(code, 0);
    assert_eq!(std::fs::read(&m).unwrap(), std::fs::read(&plain).unwrap());
    assert!(!Path::new(&format!("{plain}.movers")).exists());
    let (code, out, _) = gridnav(&["maps", "check", &m, "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["movers"], 5);
    assert_eq!(48 % v["movers_period"].as_u64().unwrap(), 0);
    std::fs::write(&side, "# one mover\nloop phase=0 1,1 3,1\n").unwrap();
    assert_bad_input(&["maps", "check", &m], "g.map.movers:2:18: path jumps from (1, 1) to (3, 1)");
    assert_bad_input(
        &["maps", "generate", "--size", "8", "--coverage", "0", "--out", &m, "--movers", "300"],
        "--movers 300 is above the maximum of 256",
    );
}

#[test]
fn bad_maps_get_one_clear_line_and_exit_2() {
    let dir = tmp_dir("badmaps");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty.map", b"".to_vec(), "empty.map:1:1: empty file"),
        ("type.map", b"type hex\nheight 1\nwidth 1\nmap\n.\n".to_vec(), "type.map:1:6: map type `hex` is not supported"),
        ("nohdr.map", b"....\n....\n".to_vec(), "nohdr.map:1:1: expected header `type`"),
        (
            "rows.map",
            b"type octile\nheight 3\nwidth 2\nmap\n..\n..\n".to_vec(),
            "rows.map:7:1: the map has 2 rows but the header says height 3",
        ),
        (
            "cols.map",
            b"type octile\nheight 2\nwidth 3\nmap\n...\n..\n".to_vec(),
            "cols.map:6:3: row has 2 cells but the header says width 3",
        ),
        ("char.map", b"type octile\nheight 2\nwidth 2\nmap\n..\n.#\n".to_vec(), "char.map:6:2: unknown map character '#'"),
        ("bin.map", vec![0x7f, 0x45, 0x4c, 0x46, 0x02, 0x01, 0x00, 0x00, 0xff], "bin.map:1:7: binary data"),
        ("latin1.map", b"type octile\nheight 1\nwidth 2\nmap\n.\xe9\n".to_vec(), "latin1.map:5:2: not UTF-8"),
        ("nul.map", b"type octile\0\0\0".to_vec(), "nul.map:1:12: binary data"),
        ("big.map", b"type octile\nheight 5000\nwidth 5000\nmap\n".to_vec(), "height 5000 is above the maximum of 4096"),
    ];
    for (name, bytes, needle) in cases {
        let m = write(&dir, name, &bytes);
        assert_bad_input(&["plan", "--map", &m, "--start", "0,0", "--goal", "0,0"], needle);
        assert_bad_input(&["maps", "check", &m], needle);
    }
    assert_bad_input(&["maps", "check", "no/such/file.map"], "no/such/file.map: No such file");
}

#[test]
fn bad_queries_get_one_clear_line_and_exit_2() {
    let dir = tmp_dir("badq");
    assert_bad_input(&["plan", "--map", MAP, "--start", "20,0", "--goal", "1,1"], "start (20, 0) is outside the 20x20 map");
    assert_bad_input(&["plan", "--map", MAP, "--start", "0,0", "--goal", "0,99"], "goal (0, 99) is outside the 20x20 map");
    // (16,0) is '@' in paper-20x20-20.map
    assert_bad_input(&["plan", "--map", MAP, "--start", "16,0", "--goal", "1,1"], "start (16, 0) is on an obstacle");
    assert_bad_input(&["plan", "--map", MAP, "--start", "3;4", "--goal", "1,1"], "malformed cell `3;4`");
    assert_bad_input(&["plan", "--map", MAP, "--start", "-1,4", "--goal", "1,1"], "malformed cell `-1,4`");
    assert_bad_input(&["plan", "--map", MAP, "--scen", SCEN, "--row", "7"], "--row 7 is out of range (the file has 1 rows");
    // a walled-in goal: unreachable, reported with length null and exit 2
    let walled = write(&dir, "walled.map", b"type octile\nheight 3\nwidth 5\nmap\n...@.\n...@.\n...@.\n");
    let (code, out, err) = gridnav(&["plan", "--map", &walled, "--start", "0,0", "--goal", "4,2", "--json"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(serde_json::from_str::<serde_json::Value>(out.trim()).unwrap()["length"], serde_json::Value::Null);
    assert!(err.contains("goal (4, 2) is unreachable from start (0, 0)") && err.lines().count() == 1, "{err}");
    let scen = write(&dir, "other.scen", b"version 1\n0\tx.map\t10\t10\t0\t0\t1\t1\t1.41421356\n");
    assert_bad_input(&["plan", "--map", MAP, "--scen", &scen], "is for a 10x10 map but the map is 20x20");
    let bad_scen = write(&dir, "bad.scen", b"version 1\n0\tx.map\t20\t20\t0\tzero\t1\t1\t1\n");
    assert_bad_input(&["plan", "--map", MAP, "--scen", &bad_scen], "bad.scen:2:");
}

#[test]
fn info_lists_the_software_adapter() {
    let (code, out, err) = gridnav(&["info", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let adapters = v["adapters"].as_array().unwrap();
    assert!(adapters.iter().any(|a| a["device_type"] == "Cpu"), "{out}");
    assert!(v["limits"]["max_storage_buffer_binding_size"].as_u64().unwrap() > 0);
    // no hardware GPU here: auto chooses the native CPU backend
    if !adapters.iter().any(|a| a["hardware"] == true) {
        assert_eq!(v["auto"], "cpu");
        assert_eq!(v["device_resolved"], "cpu");
        // asking for a GPU where there is none is a clear error, not a panic
        let out = Command::new(env!("CARGO_BIN_EXE_gridnav"))
            .args(["info"])
            .env("GRIDNAV_DEVICE", "gpu")
            .env("XDG_RUNTIME_DIR", "/tmp")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1));
        assert!(err.contains("no gpu adapter found") && !err.contains("panicked"), "{err}");
    }
    // GRIDNAV_DEVICE picks the device; the software adapter runs the smoke kernel
    let out = Command::new(env!("CARGO_BIN_EXE_gridnav"))
        .args(["info", "--json"])
        .env("GRIDNAV_DEVICE", "software")
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["device_resolved"], "software");
    // the adapter it opened is one of the listed software (Cpu-type) adapters
    let opened = v["device_adapter"].as_str().unwrap();
    let listed = v["adapters"].as_array().unwrap();
    assert!(listed.iter().any(|a| a["name"] == opened && a["device_type"] == "Cpu"), "{opened} not among {listed:?}");
}

#[test]
fn plan_with_aco_and_value_iteration() {
    let (code, out, err) = gridnav(&["plan", "--map", MAP, "--scen", SCEN, "--algo", "aco", "--seed", "3", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["algo"], "aco");
    assert!(v["length"].as_f64().unwrap() >= 32.14213562 - 1e-9);
    assert_eq!(v["seed"], 3);

    let (code, out, err) = gridnav(&["plan", "--map", MAP, "--scen", SCEN, "--algo", "value-iteration", "--preset", "shortest", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["preset"], "shortest");
    assert_eq!(v["reached_goal"], true);
    assert!((v["optimal_return"].as_f64().unwrap() - v["return"].as_f64().unwrap()).abs() < 1e-6);
    assert!((v["length"].as_f64().unwrap() - 32.14213562).abs() < 0.01 * 32.2);

    // the literal paper reward: the optimum avoids the goal here; reported, not an error
    let (code, out, err) = gridnav(&["plan", "--map", MAP, "--scen", SCEN, "--algo", "value-iteration", "--preset", "paper-2d", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["reached_goal"], false);
    assert_eq!(v["length"], serde_json::Value::Null);

    assert_bad_input(&["plan", "--map", MAP, "--scen", SCEN, "--algo", "aco", "--ants", "0"], "ACO ants = 0 is out of range");
    assert_bad_input(&["plan", "--map", MAP, "--scen", SCEN, "--preset", "paper"], "unknown preset `paper`");
}
