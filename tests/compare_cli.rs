//! `gridnav compare --quick` as the CI smoke test of the comparison: every shipped paper map,
//! every algorithm, the tables, the JSON lines and the figures.

use std::process::Command;

#[test]
fn compare_quick_writes_tables_and_figures() {
    let out = std::env::temp_dir().join(format!("gridnav-compare-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = out.display().to_string();
    let res = Command::new(env!("CARGO_BIN_EXE_gridnav"))
        .args(["compare", "--quick", "--device", "cpu", "--out", &o, "--json"])
        .env("XDG_RUNTIME_DIR", "/tmp")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "{err}");
    let rows: Vec<serde_json::Value> =
        String::from_utf8_lossy(&res.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 6 * 5, "6 maps x 5 rows");
    for r in &rows {
        for key in ["map", "algo", "seeds", "length_mean", "length_ratio_mean", "return_regret_mean", "success_rate", "time_s_mean"] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        match r["algo"].as_str().unwrap() {
            // A* is the optimum of its own measure, and the planners ignore the reward
            "astar" => {
                assert_eq!(r["length_ratio_mean"], 1.0);
                assert!(r["return_regret_mean"].is_null());
            }
            "aco" => {
                assert!(r["length_ratio_mean"].as_f64().unwrap() >= 1.0 - 1e-9);
                assert!(r["return_regret_mean"].is_null());
            }
            "value-iteration" => assert_eq!(r["return_regret_mean"], 0.0),
            "ddqn" | "gru-ddqn" => assert!(r["return_regret_mean"].as_f64().is_some()),
            other => panic!("unexpected algo {other}"),
        }
    }
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("## Verdict") && md.contains("| gru-ddqn |"), "{md}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 30);
    for m in ["paper-10x10-10", "paper-10x10-20", "paper-10x10-30", "paper-20x20-10", "paper-20x20-20", "paper-20x20-30"] {
        for f in [format!("paths-{m}.png"), format!("convergence-{m}.png")] {
            let img = image::open(out.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert!(img.width() >= 200, "{f}");
        }
    }
}
