//! `gridnav compare --quick` as the CI smoke test of the comparison: every shipped paper map,
//! every algorithm, the tables, the JSON lines and the figures; its learner runs are a sweep run
//! two at a time, and a second compare into the same folder reuses them.

mod common;

const MAPS: [&str; 6] = ["paper-10x10-10", "paper-10x10-20", "paper-10x10-30", "paper-20x20-10", "paper-20x20-20", "paper-20x20-30"];
const ALGOS: [&str; 5] = ["value-iteration", "astar", "aco", "ddqn", "gru-ddqn"];

#[test]
fn compare_quick_writes_tables_and_figures() {
    let out = common::scratch("compare");
    let o = out.display().to_string();
    // `auto` (a hardware GPU if there is one, else the CPU backend) is resolved once for the
    // 12 learner runs
    let (code, stdout, err) = common::gridnav(&["compare", "--quick", "--device", "auto", "--out", &o, "--json", "--jobs", "2"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("12 task(s) to run, 0 finished; 2 at a time"), "{err}");
    let device_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("device ")).collect();
    assert_eq!(device_lines.len(), 1, "one device line on stderr, got: {err}");
    assert!(device_lines[0].starts_with("device auto: "), "{err}");

    let rows: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), MAPS.len() * ALGOS.len(), "6 maps x 5 rows");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["map"], MAPS[i / ALGOS.len()], "{r}");
        assert_eq!(r["algo"], ALGOS[i % ALGOS.len()], "{r}");
        assert_eq!(r["preset"], "clearance", "{r}");
        for key in ["seeds", "length_mean", "length_ratio_mean", "return_regret_mean", "success_rate", "time_s_mean"] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        assert_eq!(r["seeds"], 1, "--quick: one run of everything: {r}");
        assert!(r["time_s_mean"].as_f64().unwrap() >= 0.0, "{r}");
        match r["algo"].as_str().unwrap() {
            // A* is the optimum of its own measure, and the planners ignore the reward
            "astar" => {
                assert_eq!(r["length_ratio_mean"], 1.0);
                assert!(r["return_regret_mean"].is_null());
                assert_eq!(r["success_rate"], 1.0);
            }
            "aco" => {
                assert!(r["length_ratio_mean"].as_f64().unwrap() >= 1.0 - 1e-9);
                assert!(r["return_regret_mean"].is_null());
            }
            // the clearance optimum reaches the goal on every paper map, never shorter than A*
            "value-iteration" => {
                assert_eq!(r["return_regret_mean"], 0.0);
                assert_eq!(r["success_rate"], 1.0);
                assert!(r["length_ratio_mean"].as_f64().unwrap() >= 1.0 - 1e-9, "{r}");
            }
            "ddqn" | "gru-ddqn" => assert!(r["return_regret_mean"].as_f64().is_some()),
            other => panic!("unexpected algo {other}"),
        }
    }

    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("## Verdict") && md.contains("| gru-ddqn |"), "{md}");
    let header = "| algorithm | runs | path length | length ratio | return regret | time (s) | time to optimal (s) | episodes to optimal | success |";
    assert_eq!(md.matches(header).count(), MAPS.len(), "{md}");
    for m in MAPS {
        assert!(md.contains(&format!("## {m} (")), "{m} section missing: {md}");
    }
    assert!(md.contains("positive = GRU-DDQN's path shorter"), "the verdict states its sign convention: {md}");
    assert!(!md.contains("NaN") && !md.contains("-0.0000"), "no NaN and no negative zero in results.md: {md}");

    // one row type: the CSV columns are the JSON keys, in order
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + rows.len());
    let keys: Vec<&str> = rows[0].as_object().unwrap().keys().map(|k| k.as_str()).collect();
    assert_eq!(csv.lines().next().unwrap().split(',').collect::<Vec<_>>(), keys);
    assert!(!csv.contains("NaN"), "{csv}");
    for (line, r) in csv.lines().skip(1).zip(&rows) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), keys.len(), "{line}");
        for (cell, key) in cells.iter().zip(&keys) {
            match &r[key] {
                serde_json::Value::Null => assert_eq!(*cell, "", "{key} in {line}"),
                serde_json::Value::String(s) => assert_eq!(cell, s, "{key} in {line}"),
                // the same number (serde_json's default parser may round the last bit differently)
                v => {
                    let (c, j) = (cell.parse::<f64>().unwrap(), v.as_f64().unwrap());
                    assert!((c - j).abs() <= 4.0 * f64::EPSILON * j.abs(), "{key} in {line}: {c} vs {j}");
                }
            }
        }
    }

    for m in MAPS {
        for f in [format!("paths-{m}.png"), format!("convergence-{m}.png")] {
            let img = image::open(out.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}")).to_rgb8();
            assert!(img.width() >= 200, "{f}");
            if f.starts_with("paths") {
                // the reward optimum's teal dashes stay visible on the map (the top 40% of
                // the image, above the legend; the path runs from corner to corner)
                let teal = [0u8, 150, 140];
                let rows = img.height() * 2 / 5;
                let near = |p: &image::Rgb<u8>| p.0.iter().zip(teal).all(|(a, b)| a.abs_diff(b) <= 30);
                let n = (0..rows).flat_map(|y| (0..img.width()).map(move |x| (x, y))).filter(|&(x, y)| near(img.get_pixel(x, y))).count();
                assert!(n > 20, "{f}: only {n} teal pixels on the map");
            }
        }
    }

    // the same comparison again: every learner run is finished, so none is trained again, and
    // the table is the same up to the planners' times
    let (code, stdout2, err) = common::gridnav(&["compare", "--quick", "--device", "auto", "--out", &o, "--json"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("0 task(s) to run, 12 finished"), "{err}");
    let rows2: Vec<serde_json::Value> = stdout2.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows2.len(), rows.len());
    for (a, b) in rows.iter().zip(&rows2) {
        for (key, v) in a.as_object().unwrap() {
            let planner_time = key.starts_with("time_s") && !matches!(a["algo"].as_str(), Some("ddqn" | "gru-ddqn"));
            if !planner_time {
                assert_eq!(&b[key], v, "{key} of {a}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}
