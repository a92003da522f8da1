//! The evaluation suite, `gridnav eval --maps GLOB`: lockstep rollouts over many maps give each
//! query's own rollout, one JSON line per query whose fields agree with each other, a summary
//! whose figures are those of the lines (overall, per map, per bucket), `--max-optimal`
//! filters, and bad input is one clear line with exit code 2.

mod common;
use common::{fresh_dir, gridnav};
use gridnav::agent::eval::{greedy_rollout, greedy_rollouts, percentile, score_walk, EvalResult, Query, Reference};
use gridnav::agent::TrainConfig;
use gridnav::env::bench::random_grid;
use gridnav::env::{Collision, OBS_DIM};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, ScenRow};
use gridnav::nn::{cpu, NetSpec};
use gridnav::plan::freespace::{Memory, Sensing};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Every field of two rollouts, bit for bit.
fn assert_same(what: &str, a: &EvalResult, b: &EvalResult) {
    assert_eq!(
        (a.success, a.collided, a.timed_out, a.looped, &a.path, a.steps),
        (b.success, b.collided, b.timed_out, b.looped, &b.path, b.steps),
        "{what}"
    );
    for (name, x, y) in [("length", a.length, b.length), ("return", a.ret, b.ret), ("regret", a.return_regret, b.return_regret)] {
        assert_eq!(x.to_bits(), y.to_bits(), "{what}: {name} {x} vs {y}");
    }
}

#[test]
fn lockstep_rollouts_over_many_maps_equal_each_query_alone() {
    // maps of different sizes share one padded bank; the queries of the maps are interleaved
    let grids: Vec<Grid> =
        [(12, 9), (16, 16), (20, 13), (7, 11)].iter().enumerate().map(|(i, &(w, h))| random_grid(w, h, 0.2, 100 + i as u64)).collect();
    let tables: Vec<PairTable> = grids.iter().enumerate().map(|(i, g)| PairTable::random(g, 25, 1, i as u64).unwrap()).collect();
    for (collision, spec) in [(Collision::Stay, NetSpec::gru(OBS_DIM, 4, 2, 16)), (Collision::End, NetSpec::mlp(OBS_DIM, 3))] {
        let cfg = TrainConfig { collision, model: spec.model, window: spec.window, ..TrainConfig::default() };
        let params = spec.init(7);
        let mut qs = Vec::new();
        for k in 0..25 {
            for (g, t) in grids.iter().zip(&tables) {
                if let Some(p) = t.pairs.get(k) {
                    qs.push(Query::new(g, p.start, p.goal, &cfg));
                }
            }
        }
        let refs: Vec<Reference> = qs.iter().map(|q| Reference::new(q).unwrap()).collect();
        let pairs: Vec<(Query, &Reference)> = qs.iter().copied().zip(refs.iter()).collect();
        let mut forward = |w: &[f32]| Ok(cpu::forward(&spec, &params, w, None));
        let together = greedy_rollouts(&spec, &mut forward, &pairs, false).unwrap();
        assert_eq!(together.len(), qs.len());
        for (i, (q, r)) in pairs.iter().enumerate() {
            let alone = greedy_rollout(&spec, &params, q, r, false).unwrap();
            assert_same(&format!("{collision:?} query {i} {} -> {}", q.start, q.goal), &together[i], &alone);
            let t = &together[i];
            assert!(!t.looped || t.timed_out, "query {i}: a loop is a timeout");
            assert!(!(t.success && t.timed_out), "query {i}");
        }
        if collision == Collision::Stay {
            // an untrained net walks into walls and stays: loops; a loop never ends, however
            // long the step limit
            let looped: Vec<usize> = (0..qs.len()).filter(|&i| together[i].looped).collect();
            assert!(looped.len() >= 5, "only {} of {} rollouts looped", looped.len(), qs.len());
            let long = TrainConfig { step_limit: 2000, ..cfg.clone() };
            for &i in &looped {
                let q = Query::new(qs[i].grid, qs[i].start, qs[i].goal, &long);
                let r = greedy_rollout(&spec, &params, &q, &refs[i], false).unwrap();
                assert!(r.timed_out && r.looped && r.steps == 2000, "query {i}: {} steps, timed out {}", r.steps, r.timed_out);
            }
        } else {
            assert!(together.iter().all(|r| !r.timed_out || !r.collided), "with collision = end a collision ends the episode");
        }
    }
}

#[test]
fn a_walk_is_scored_like_a_rollout_and_the_optimum_scores_v_star() {
    let grids: Vec<Grid> = [(14, 11), (18, 18)].iter().enumerate().map(|(i, &(w, h))| random_grid(w, h, 0.2, 300 + i as u64)).collect();
    for preset in [map::Preset::Shortest, map::Preset::Clearance] {
        let cfg = TrainConfig { preset, ..TrainConfig::default() };
        let (mut scored, mut walked) = (0, 0);
        for g in &grids {
            for p in PairTable::random(g, 20, 1, 9).unwrap().pairs {
                let q = Query::new(g, p.start, p.goal, &cfg);
                let r = Reference::new(&q).unwrap();
                // the value-iteration optimum's own path: its return is V*(start), regret 0
                let opt = score_walk(&q, &r, &r.optimum_path, r.optimum_reaches_goal).unwrap();
                assert!(
                    (opt.ret - r.optimal_return).abs() <= 1e-9 * r.optimal_return.abs().max(1.0),
                    "{} vs {}",
                    opt.ret,
                    r.optimal_return
                );
                assert!(opt.return_regret.abs() < 1e-9 && opt.success == r.optimum_reaches_goal);
                assert!((opt.length - r.optimum_length).abs() < 1e-9);
                // the free-space replanner's walk: scored like any walk, never better than V*
                let walk =
                    gridnav::plan::freespace::navigate(g, p.start, p.goal, Sensing::of_observation(3), Memory::Perfect, 400).unwrap();
                let w = score_walk(&q, &r, &walk.path, walk.success).unwrap();
                assert!(w.success && !w.timed_out && !w.collided, "{preset}: a walk that reached the goal");
                assert!(w.return_regret >= -1e-9, "{preset}: the walk's return {} beats V* {}", w.ret, r.optimal_return);
                assert!((w.length_ratio - walk.length() / r.optimal_length).abs() < 1e-12);
                walked += (w.length > r.optimal_length + 1e-6) as usize;
                scored += 1;
            }
        }
        assert!(walked >= 3 && scored == 40, "{preset}: {walked} of {scored} walks detour");
    }
    // a walk that jumps is an error, not a number
    let g = &grids[0];
    let p = PairTable::random(g, 1, 4, 9).unwrap().pairs[0];
    let cfg = TrainConfig::default();
    let q = Query::new(g, p.start, p.goal, &cfg);
    let r = Reference::new(&q).unwrap();
    let err = score_walk(&q, &r, &[p.start, p.goal], true).unwrap_err().to_string();
    assert!(err.contains("is not a legal move"), "{err}");
}

/// The exact targets (`exact_targets`) are the value-iteration Q* of the query's goal: at every
/// cell that reaches the goal the largest of its 8 entries is V*(cell) (on a map that is not
/// square, so rows and columns cannot be swapped unnoticed), and blocked cells hold zeros.
#[test]
fn exact_targets_are_q_star_of_every_cell() {
    let g = random_grid(14, 11, 0.2, 300);
    for preset in [map::Preset::Shortest, map::Preset::Clearance] {
        let cfg = TrainConfig { preset, ..TrainConfig::default() };
        let p = PairTable::random(&g, 1, 1, 9).unwrap().pairs[0];
        let q = Query::new(&g, p.start, p.goal, &cfg);
        let r = Reference::new(&q).unwrap();
        let t = gridnav::agent::eval::exact_targets(&q, &r);
        assert_eq!((t.width, t.q_star.len()), (14, 14 * 11 * 8));
        let dist = gridnav::plan::distance_field(&g, p.goal, false);
        let mut checked = 0;
        for (i, row) in t.q_star.chunks(8).enumerate() {
            if g.blocked_mask()[i] {
                assert!(row.iter().all(|v| *v == 0.0), "{preset}: blocked cell {} holds {row:?}", g.pos(i));
                continue;
            }
            if g.pos(i) == p.goal || !dist[i].is_finite() {
                continue;
            }
            let best = row.iter().fold(f32::NEG_INFINITY, |m, v| m.max(*v)) as f64;
            let v = r.v_star[i];
            assert!((best - v).abs() <= 1e-5 * v.abs().max(1.0), "{preset} cell {}: max Q* {best}, V* {v}", g.pos(i));
            checked += 1;
        }
        assert!(checked > 90, "{preset}: {checked} cells");
    }
}

#[test]
fn percentiles_interpolate_between_order_statistics() {
    assert_eq!(percentile(&[], 0.5), None);
    assert_eq!(percentile(&[3.0], 0.95), Some(3.0));
    assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.5));
    let p95 = percentile(&[1.0, 2.0, 3.0, 4.0], 0.95).unwrap();
    assert!((p95 - 3.85).abs() < 1e-12, "{p95}");
}

/// A tiny DDQN trained on three 10x10 maps (about a second): it reaches some goals on unseen
/// maps, collides on some and loops on others.
fn tiny_run(dir: &Path) -> String {
    for i in 0..3 {
        let out = dir.join(format!("train-{i}.map")).display().to_string();
        let (code, _, err) =
            gridnav(&["maps", "generate", "--size", "10", "--coverage", "0.2", "--seed", &(3 + i).to_string(), "--out", &out]);
        assert_eq!(code, 0, "{err}");
    }
    let run = dir.join("run").display().to_string();
    let glob = dir.join("train-*.map").display().to_string();
    let (code, _, err) = gridnav(&[
        "train",
        "--device",
        "cpu",
        "--maps",
        &glob,
        "--preset",
        "shortest",
        "--model",
        "mlp",
        "--out",
        &run,
        "--iterations",
        "3000",
        "--log-every",
        "1000",
        "--envs",
        "32",
        "--stop-after-optimal",
        "0",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    run
}

/// Three unseen 12x12 maps, each with a scenario of 12 random queries (bucket = A* length / 4).
fn suite_maps(dir: &Path) -> String {
    let maps = dir.join("suite");
    std::fs::create_dir_all(&maps).unwrap();
    for i in 0..3 {
        let file = maps.join(format!("m{i}.map"));
        let (code, _, err) = gridnav(&[
            "maps",
            "generate",
            "--size",
            "12",
            "--coverage",
            "0.2",
            "--seed",
            &(20 + i).to_string(),
            "--out",
            &file.display().to_string(),
        ]);
        assert_eq!(code, 0, "{err}");
        let grid = map::read_map(&file).unwrap();
        let rows: Vec<ScenRow> = PairTable::random(&grid, 12, 1, 50 + i)
            .unwrap()
            .pairs
            .iter()
            .map(|p| ScenRow {
                bucket: (p.optimal / 4.0) as u32,
                map: format!("m{i}.map"),
                width: 12,
                height: 12,
                start: p.start,
                goal: p.goal,
                optimal: p.optimal as f64,
            })
            .collect();
        std::fs::write(maps.join(format!("m{i}.map.scen")), map::movingai::scen_to_string(&rows)).unwrap();
    }
    maps.join("*.map").display().to_string()
}

fn eval(run: &str, glob: &str, out: &Path, extra: &[&str]) -> (Vec<Value>, Value) {
    let o = out.display().to_string();
    let mut a = vec!["eval", "--run", run, "--maps", glob, "--out", &o, "--json"];
    a.extend(extra);
    let (code, stdout, err) = gridnav(&a);
    assert_eq!(code, 0, "{a:?}: {err}");
    let printed: Value = serde_json::from_str(stdout.trim()).unwrap();
    let lines: Vec<Value> =
        std::fs::read_to_string(out.join("queries.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(printed, summary, "--json prints summary.json");
    (lines, summary)
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(1.0)
}

/// Check every line's fields against each other and every figure of `scores` against `lines`.
fn check_scores(what: &str, lines: &[&Value], scores: &Value) {
    assert_eq!(scores["queries"].as_u64(), Some(lines.len() as u64), "{what}: {scores}");
    let succ: Vec<&&Value> = lines.iter().filter(|l| l["success"] == true).collect();
    assert_eq!(scores["successes"].as_u64(), Some(succ.len() as u64), "{what}");
    if lines.is_empty() {
        assert!(scores["success_rate"].is_null(), "{what}: {scores}");
        return;
    }
    assert!(close(f(scores, "success_rate"), succ.len() as f64 / lines.len() as f64), "{what}: {scores}");
    for (key, field) in [("collision_share", "collided"), ("timeout_share", "timed_out"), ("loop_share", "looped")] {
        let n = lines.iter().filter(|l| l[field] == true).count();
        assert!(close(f(scores, key), n as f64 / lines.len() as f64), "{what}: {key} {scores}");
    }
    let regret = lines.iter().map(|l| f(l, "regret")).sum::<f64>() / lines.len() as f64;
    assert!(close(f(scores, "return_regret"), regret), "{what}: {scores}");
    if succ.is_empty() {
        assert!(scores["length_ratio"].is_null() && scores["ratio_p50"].is_null(), "{what}: {scores}");
    } else {
        let mut ratios: Vec<f64> = succ.iter().map(|l| f(l, "ratio")).collect();
        ratios.sort_by(f64::total_cmp);
        assert!(close(f(scores, "length_ratio"), ratios.iter().sum::<f64>() / ratios.len() as f64), "{what}: {scores}");
        assert!(close(f(scores, "ratio_p50"), percentile(&ratios, 0.5).unwrap()), "{what}: {scores}");
        assert!(f(scores, "ratio_p95") <= ratios[ratios.len() - 1] + 1e-12, "{what}: {scores}");
    }
}

/// The lines agree with themselves and the summary with the lines: overall, per map (the rows
/// sum to the total) and per bucket.
fn check_suite(lines: &[Value], summary: &Value, maps: usize) {
    for l in lines {
        let (length, optimal, steps) = (f(l, "length"), f(l, "optimal"), l["steps"].as_u64().unwrap());
        assert!(optimal > 0.0 && steps >= 1, "{l}");
        if l["success"] == true {
            let ratio = f(l, "ratio");
            assert!(ratio >= 1.0 - 1e-6 && length >= optimal - 1e-9, "{l}");
            assert!(close(ratio, length / optimal), "{l}");
            assert!(l["timed_out"] == false && l["looped"] == false, "{l}");
        } else {
            assert!(l["ratio"].is_null(), "{l}");
            assert!(l["collided"] == true || l["timed_out"] == true, "a failure collided or timed out: {l}");
        }
        assert!(l["looped"] == false || l["timed_out"] == true, "{l}");
    }
    let all: Vec<&Value> = lines.iter().collect();
    check_scores("all", &all, summary);
    let rows = summary["maps"].as_array().unwrap();
    assert_eq!(rows.len(), maps);
    let mut total = 0;
    for row in rows {
        let name = row["map"].as_str().unwrap();
        let mine: Vec<&Value> = lines.iter().filter(|l| l["map"] == name).collect();
        check_scores(name, &mine, row);
        total += row["queries"].as_u64().unwrap();
    }
    assert_eq!(total, lines.len() as u64, "the per-map rows sum to the total");
    let mut in_buckets = 0;
    for row in summary["buckets"].as_array().unwrap() {
        let mine: Vec<&Value> = lines.iter().filter(|l| l["bucket"] == row["bucket"]).collect();
        check_scores(&format!("bucket {}", row["bucket"]), &mine, row);
        in_buckets += mine.len();
    }
    let with_bucket = lines.iter().filter(|l| !l["bucket"].is_null()).count();
    assert_eq!(in_buckets, with_bucket, "every query with a bucket is in its bucket's row");
}

#[test]
fn the_suite_writes_a_line_per_query_and_a_summary_of_them() {
    let dir = fresh_dir("eval-suite");
    let run = tiny_run(&dir);
    let glob = suite_maps(&dir);

    // random queries: 10 per map, the same for the same seed
    let (lines, summary) = eval(&run, &glob, &dir.join("random"), &["--queries", "10", "--seed", "3"]);
    assert_eq!(lines.len(), 30);
    check_suite(&lines, &summary, 3);
    assert!(lines.iter().all(|l| l["bucket"].is_null()) && summary["buckets"].as_array().unwrap().is_empty());
    let succ = summary["successes"].as_u64().unwrap();
    assert!((1..30).contains(&succ), "the tiny net reaches some goals, not all: {summary}");
    let (again, _) = eval(&run, &glob, &dir.join("random-again"), &["--queries", "10", "--seed", "3"]);
    assert_eq!(lines, again, "the same seed draws the same queries and the same rollouts");
    // the net's forward on the software adapter (one batch of all running queries per step)
    let (soft, _) = eval(&run, &glob, &dir.join("software"), &["--queries", "10", "--seed", "3", "--device", "software"]);
    assert_eq!(lines, soft, "the same rollouts as the cpu reference");

    // --max-optimal keeps exactly the queries within it
    let limit = 6.0;
    let (kept, summary_kept) = eval(&run, &glob, &dir.join("short"), &["--queries", "10", "--seed", "3", "--max-optimal", "6"]);
    let want: Vec<&Value> = lines.iter().filter(|l| f(l, "optimal") <= limit).collect();
    assert!(!want.is_empty() && want.len() < lines.len(), "the limit splits the queries");
    assert_eq!(kept.iter().collect::<Vec<_>>(), want);
    check_suite(&kept, &summary_kept, 3);

    // the scenario of each map: one line per row, with its bucket
    let (lines, summary) = eval(&run, &glob, &dir.join("scen"), &["--scen"]);
    assert_eq!(lines.len(), 36);
    check_suite(&lines, &summary, 3);
    for (i, l) in lines.iter().enumerate() {
        let scen = std::fs::read_to_string(format!("{}.scen", l["map"].as_str().unwrap())).unwrap();
        let row = map::movingai::parse_scen("scen", scen.as_bytes()).unwrap().remove(i % 12);
        assert_eq!((l["start"]["x"].as_u64(), l["start"]["y"].as_u64()), (Some(row.start.x as u64), Some(row.start.y as u64)));
        assert_eq!(l["bucket"].as_u64(), Some(row.bucket as u64));
        assert!((f(l, "optimal") - row.optimal).abs() < 1e-5, "{l} vs row optimal {}", row.optimal);
    }
    assert!(!summary["buckets"].as_array().unwrap().is_empty());
    assert!(summary.get("freespace").is_none() && lines[0].get("freespace_length").is_none(), "only with --freespace");

    // --freespace: the same rollouts, and beside them the free-space replanner on every query
    let (fs_lines, fs_summary) = eval(&run, &glob, &dir.join("freespace"), &["--scen", "--freespace"]);
    assert_eq!(fs_lines.len(), lines.len());
    assert_eq!(fs_summary["freespace_sensing"], serde_json::json!({"patch": 0, "ray_range": 8}), "the run's sensing: rays, no patch");
    let (mut ratios, mut longer) = (Vec::new(), 0);
    for (l, net) in fs_lines.iter().zip(&lines) {
        let mut same = l.clone();
        same.as_object_mut().unwrap().retain(|k, _| !k.starts_with("freespace"));
        assert_eq!(&same, net, "the net's fields do not change");
        let grid = map::read_map(Path::new(l["map"].as_str().unwrap())).unwrap();
        let at = |p: &Value| map::Pos::new(p["x"].as_u64().unwrap() as u32, p["y"].as_u64().unwrap() as u32);
        let walk =
            gridnav::plan::freespace::navigate(&grid, at(&l["start"]), at(&l["goal"]), Sensing::of_observation(0), Memory::Perfect, 96)
                .unwrap();
        let forgetful =
            gridnav::plan::freespace::navigate(&grid, at(&l["start"]), at(&l["goal"]), Sensing::of_observation(0), Memory::None, 96)
                .unwrap();
        assert_eq!(l["freespace_memoryless_success"].as_bool(), Some(forgetful.success), "{l}");
        assert_eq!(l["freespace_success"].as_bool(), Some(true), "the replanner reaches every reachable goal: {l}");
        assert!(close(f(l, "freespace_length"), walk.length()), "{l}: library walk {}", walk.length());
        assert!(f(l, "freespace_length") >= f(l, "optimal") - 1e-9, "{l}");
        longer += (f(l, "freespace_length") > f(l, "optimal") + 1e-6) as usize;
        ratios.push(f(l, "freespace_length") / f(l, "optimal"));
    }
    assert!(longer > 0, "rays of 8 on 12x12 maps at 20% coverage: some walks detour");
    let fs = &fs_summary["freespace"];
    assert_eq!(fs["queries"].as_u64(), Some(36));
    assert!(close(f(fs, "success_rate"), 1.0) && close(f(fs, "length_ratio"), ratios.iter().sum::<f64>() / 36.0), "{fs}");
    for row in fs_summary["maps"].as_array().unwrap().iter().chain(fs_summary["buckets"].as_array().unwrap()) {
        assert_eq!(row["freespace"]["queries"], row["queries"], "{row}");
    }
    // the split by the memoryless replanner: each part's scores are those of its query lines
    let solved = |l: &&Value| l["freespace_memoryless_success"].as_bool().unwrap();
    let reactive: Vec<&Value> = fs_lines.iter().filter(solved).collect();
    assert_eq!(fs_summary["freespace_memoryless"]["successes"].as_u64(), Some(reactive.len() as u64));
    // (these maps and rays of 8: the memoryless replanner solves 32 of the 36)
    assert!(!reactive.is_empty() && reactive.len() < fs_lines.len(), "both parts have queries: {} of {}", reactive.len(), fs_lines.len());
    let split = &fs_summary["freespace_split"];
    for (part, want) in [("reactive", reactive.clone()), ("memory", fs_lines.iter().filter(|l| !solved(l)).collect())] {
        let (net, fs) = (&split[part]["net"], &split[part]["freespace"]);
        assert_eq!((net["queries"].as_u64(), fs["queries"].as_u64()), (Some(want.len() as u64), Some(want.len() as u64)), "{part}");
        let wins: Vec<f64> = want.iter().filter(|l| l["success"].as_bool().unwrap()).map(|l| f(l, "ratio")).collect();
        assert_eq!(net["successes"].as_u64(), Some(wins.len() as u64), "{part}");
        if !wins.is_empty() {
            assert!(close(f(net, "length_ratio"), wins.iter().sum::<f64>() / wins.len() as f64), "{part}: {net}");
        }
        let fs_mean = want.iter().map(|l| f(l, "freespace_length") / f(l, "optimal")).sum::<f64>() / want.len().max(1) as f64;
        assert!(want.is_empty() || close(f(fs, "length_ratio"), fs_mean), "{part}: {fs}");
    }

    // --freespace-patch 5: the replanner senses a 5x5 patch besides the rays (the net has none)
    let (p5_lines, p5_summary) = eval(&run, &glob, &dir.join("freespace-p5"), &["--scen", "--freespace", "--freespace-patch", "5"]);
    assert_eq!(p5_summary["freespace_sensing"], serde_json::json!({"patch": 5, "ray_range": 8}));
    for l in &p5_lines {
        let grid = map::read_map(Path::new(l["map"].as_str().unwrap())).unwrap();
        let at = |p: &Value| map::Pos::new(p["x"].as_u64().unwrap() as u32, p["y"].as_u64().unwrap() as u32);
        let walk =
            gridnav::plan::freespace::navigate(&grid, at(&l["start"]), at(&l["goal"]), Sensing::of_observation(5), Memory::Perfect, 96)
                .unwrap();
        assert!(close(f(l, "freespace_length"), walk.length()), "{l}: library walk {}", walk.length());
    }
    assert!(f(&p5_summary["freespace"], "length_ratio") <= f(fs, "length_ratio"), "a 5x5 patch sees more than the rays alone");
    for bad in ["4", "33"] {
        let a = ["eval", "--run", &run, "--maps", &glob, "--scen", "--freespace", "--freespace-patch", bad];
        let (code, _, err) = gridnav(&a);
        assert!(code == 2 && err.contains(&format!("--freespace-patch {bad}: the sensed square needs an odd side")), "{code} {err}");
    }

    // one PNG per map with its first 2 queries side by side
    let png = dir.join("png");
    let a = ["eval", "--run", &run, "--maps", &glob, "--queries", "3", "--png-dir", &png.display().to_string(), "--png-per-map", "2"];
    let (code, _, err) = gridnav(&a);
    assert_eq!(code, 0, "{err}");
    // a 12x12 map is drawn at 24 px a cell: two 288 px panels (and a gap) side by side
    for i in 0..3 {
        let img = image::open(png.join(format!("m{i}.png"))).unwrap();
        assert!(img.width() > 2 * 288 && img.width() < 3 * 288 && img.height() > 288, "m{i}: {}x{}", img.width(), img.height());
    }
    // with --freespace each panel also draws the replanner's walk, in teal
    let teal = |img: &image::RgbImage| img.pixels().filter(|p| p.0 == gridnav::render::TEAL).count();
    let png_fs = dir.join("png-freespace");
    let mut b = a.to_vec();
    let png_fs_arg = png_fs.display().to_string();
    let at = b.len() - 3;
    b[at] = &png_fs_arg;
    b.push("--freespace");
    let (code, _, err) = gridnav(&b);
    assert_eq!(code, 0, "{err}");
    for i in 0..3 {
        let plain = image::open(png.join(format!("m{i}.png"))).unwrap().to_rgb8();
        let with = image::open(png_fs.join(format!("m{i}.png"))).unwrap().to_rgb8();
        assert!(teal(&plain) == 0 && teal(&with) > 100, "m{i}: teal pixels {} without, {} with --freespace", teal(&plain), teal(&with));
    }
}

#[test]
fn bad_suite_input_is_one_line_and_exit_code_2() {
    let dir = fresh_dir("eval-suite-bad");
    let run = dir.join("run").display().to_string();
    // a tiny run on the shipped 10x10 map is enough: every case fails before any rollout
    let (code, _, err) = gridnav(&[
        "train",
        "--device",
        "cpu",
        "--map",
        "maps/paper-10x10-20.map",
        "--out",
        &run,
        "--iterations",
        "50",
        "--log-every",
        "50",
        "--envs",
        "4",
        "--batch",
        "8",
        "--stop-after-optimal",
        "0",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let good = dir.join("good");
    std::fs::create_dir_all(&good).unwrap();
    let (code, _, err) =
        gridnav(&["maps", "generate", "--size", "8", "--coverage", "0.1", "--out", &good.join("a.map").display().to_string()]);
    assert_eq!(code, 0, "{err}");
    let broken = dir.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("x.map"), "type octile\nheight 2\nwidth 2\nmap\n..\n").unwrap();
    let glob = |d: &PathBuf| d.join("*.map").display().to_string();
    let (good_glob, broken_glob) = (glob(&good), glob(&broken));
    let none = dir.join("*.nothing").display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--maps", &none, "--queries", "3"], "matches no file"),
        (vec!["--maps", &broken_glob, "--queries", "3"], "x.map"),
        (vec!["--maps", &good_glob, "--scen"], "a.map.scen"),
        (vec!["--maps", &good_glob, "--queries", "0"], "0 is not in 1.."),
        (vec!["--maps", &good_glob, "--queries", "3", "--max-optimal", "0.5"], "--max-optimal"),
        (vec!["--maps", &good_glob, "--queries", "3", "--max-optimal", "0"], "must be a positive length"),
        (vec!["--maps", &good_glob, "--queries", "3", "--scen"], "cannot be used with"),
        (vec!["--maps", &good_glob, "--scen", "maps/paper-10x10-20.map.scen"], "--scen takes no file"),
        (vec!["--maps", &good_glob], "--scen (each map's <map>.scen) or --queries K"),
        (vec!["--maps", &good_glob, "--queries", "3", "--map", "maps/paper-10x10-20.map"], "cannot be used with"),
        (vec!["--map", "maps/paper-10x10-20.map", "--queries", "3"], "--maps"),
        (vec!["--map", "maps/paper-10x10-20.map", "--scen"], "--scen needs a scenario file"),
    ];
    for (args, needle) in cases {
        let mut a = vec!["eval", "--run", &run];
        a.extend(&args);
        let (code, _, err) = gridnav(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(needle) && err.trim().lines().count() == 1, "{a:?}: want `{needle}` in: {err}");
    }
}

/// A map with a `<map>.movers` sidecar in the suite: its queries are rolled out among the movers
/// and scored against space-time A* (each line's `optimal` is the space-time length, longer than
/// the static A* length where the movers are in the way), exactly as the library's greedy rollout
/// among them; a static map beside it is scored as before.
#[test]
fn the_suite_rolls_out_among_a_maps_movers() {
    use gridnav::agent::checkpoint;
    use gridnav::plan::spacetime::{self, SpaceTimeConfig};
    let dir = fresh_dir("suite-movers");
    let suite = dir.join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    for f in ["dynamic-room-a.map", "dynamic-room-a.map.movers", "dynamic-room-a.map.scen", "paper-20x20-20.map", "paper-20x20-20.map.scen"]
    {
        std::fs::copy(Path::new("maps").join(f), suite.join(f)).unwrap();
    }
    let spec = NetSpec::mlp(OBS_DIM, 2);
    let params = spec.init(5);
    let ck = dir.join("net.safetensors");
    let meta = std::collections::BTreeMap::from([("model".to_string(), "mlp".to_string()), ("window".to_string(), "2".to_string())]);
    checkpoint::write(&ck, &checkpoint::named(&spec, &params, ""), &meta).unwrap();
    let out = dir.join("out");
    let glob = suite.join("*.map").display().to_string();
    let a = ["eval", "--checkpoint", &ck.display().to_string(), "--maps", &glob, "--scen", "--out", &out.display().to_string(), "--json"];
    let (code, _, err) = gridnav(&a);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<Value> =
        std::fs::read_to_string(out.join("queries.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let room = suite.join("dynamic-room-a.map");
    let (grid, movers) = map::movers_for(&room).unwrap();
    let movers = movers.unwrap();
    let rows = map::read_scen(&suite.join("dynamic-room-a.map.scen")).unwrap();
    let on_room: Vec<&Value> = lines.iter().filter(|l| l["map"].as_str().unwrap().ends_with("dynamic-room-a.map")).collect();
    assert_eq!(on_room.len(), rows.len());
    assert_eq!(lines.len() - on_room.len(), map::read_scen(&suite.join("paper-20x20-20.map.scen")).unwrap().len());
    let cfg = TrainConfig { model: spec.model, window: 2, ..TrainConfig::default() };
    let limit = gridnav::agent::eval::step_limit_on(0, &grid);
    let mut longer = 0;
    for (line, row) in on_room.iter().zip(&rows) {
        let st = spacetime::search(&grid, &movers, row.start, row.goal, &SpaceTimeConfig::new(limit)).unwrap();
        assert!((line["optimal"].as_f64().unwrap() - st.length).abs() < 1e-6, "{line}: space-time A* {}", st.length);
        longer += (st.length > row.optimal + 1e-6) as usize;
        let q = Query::new(&grid, row.start, row.goal, &cfg).with_movers(&movers);
        let want = greedy_rollout(&spec, &params, &q, &Reference::new(&q).unwrap(), false).unwrap();
        assert_eq!(line["success"].as_bool().unwrap(), want.success, "{line}");
        assert_eq!(line["steps"].as_u64().unwrap(), want.steps as u64, "{line}");
        assert_eq!(line["collided"].as_bool().unwrap(), want.collided, "{line}");
    }
    assert!(longer > 0, "the movers lengthen no query's optimum");
    // the free-space replanner plans among static obstacles: a suite with movers is refused
    let mut b = a.to_vec();
    b.push("--freespace");
    let (code, _, err) = gridnav(&b);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--freespace") && err.contains("dynamic-room-a.map has moving obstacles"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
