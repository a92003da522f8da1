//! `gridnav eval --maps GLOB`: the evaluation suite. Every query of every map is one greedy
//! rollout; all of them step in lockstep (one batched forward per step). Writes one JSON line
//! per query and a summary (all queries, each map, each MovingAI bucket), each figure a
//! [`Scores`] field.

use super::{clean_zero, rollouts, EvalArgs, Net};
use crate::cli::input::{bad, glob_maps, model_name, paper_name, read_scen_for, warn_if_optimal_differs};
use anyhow::{bail, Context, Result};
use gridnav::agent::eval::{score_walk, EvalResult, Query, Reference, Scores};
use gridnav::agent::task::fits_movers;
use gridnav::agent::TrainConfig;
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Movers, Pos};
use gridnav::plan::freespace::{self, Memory, Sensing, MAX_SENSED_PATCH};
use gridnav::plan::AStar;
use gridnav::render::{self, Style, StyledPath};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the queries of each map come from.
enum Source {
    /// The rows of `<map>.scen`.
    Scen,
    /// K random reachable queries, map i drawn with seed + i.
    Random { k: usize, seed: u64 },
}

/// One map of the suite and its queries.
struct SuiteMap {
    name: String,
    grid: Grid,
    /// The map's `<map>.movers` (empty without a sidecar): its queries are rolled out among them.
    movers: Movers,
    queries: Vec<SuiteQuery>,
}

#[derive(Clone, Copy)]
struct SuiteQuery {
    start: Pos,
    goal: Pos,
    /// The MovingAI scenario bucket (None for random queries).
    bucket: Option<u32>,
    /// A* length.
    optimal: f64,
}

/// One line of queries.jsonl.
#[derive(Serialize)]
struct QueryLine<'a> {
    map: &'a str,
    start: Pos,
    goal: Pos,
    bucket: Option<u32>,
    success: bool,
    /// Greedy path length.
    length: f64,
    /// A* length.
    optimal: f64,
    /// length / optimal, on success only.
    ratio: Option<f64>,
    /// The return regret (V*(start) - G) / max(|V*(start)|, 1).
    regret: f64,
    steps: u32,
    collided: bool,
    timed_out: bool,
    /// Timed out in a cycle (see `EvalResult::looped`).
    looped: bool,
    /// With --freespace: whether the free-space replanner reached the goal, and its path length.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_success: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_length: Option<f64>,
    /// With --freespace: whether the replanner without memory reached the goal.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_memoryless_success: Option<bool>,
}

/// The scores of one map.
#[derive(Serialize)]
struct MapRow {
    map: String,
    #[serde(flatten)]
    scores: Scores,
    /// With --freespace: the free-space replanner's scores on the same queries.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace: Option<Scores>,
}

/// The scores of one MovingAI bucket (all maps).
#[derive(Serialize)]
struct BucketRow {
    bucket: u32,
    #[serde(flatten)]
    scores: Scores,
    /// With --freespace: the free-space replanner's scores on the same queries.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace: Option<Scores>,
}

/// summary.json: the scores of all queries, then per map and per bucket.
#[derive(Serialize)]
struct Summary {
    #[serde(flatten)]
    scores: Scores,
    model: String,
    preset: String,
    checkpoint: String,
    maps_glob: String,
    /// `scen` (each map's `<map>.scen`) or `random` (--queries).
    source: &'static str,
    /// --queries K and --seed, for random queries.
    queries_per_map: Option<usize>,
    seed: Option<u64>,
    max_optimal: Option<f64>,
    maps: Vec<MapRow>,
    /// Only scenario queries have a bucket: empty for random queries.
    buckets: Vec<BucketRow>,
    /// With --freespace: the free-space replanner ([`freespace`]) on the same queries with the
    /// net's sensing (its rays and occupancy patch), scored like the net's rollouts.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace: Option<Scores>,
    /// The replanner's sensed square side (the run's `patch`) and ray range.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_sensing: Option<SensingLine>,
    /// With --freespace: the replanner without memory (each plan sees only that step's
    /// sensing), which cycles where a query needs a memory of the map.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_memoryless: Option<Scores>,
    /// With --freespace: the queries split by whether the memoryless replanner solves them.
    #[serde(skip_serializing_if = "Option::is_none")]
    freespace_split: Option<Split>,
}

/// The net's and the replanner's (with memory) scores on two parts of the queries.
#[derive(Serialize)]
struct Split {
    /// The queries the memoryless replanner solves: they need no memory of the map.
    reactive: SplitPart,
    /// The others.
    memory: SplitPart,
}

#[derive(Serialize)]
struct SplitPart {
    net: Scores,
    freespace: Scores,
}

#[derive(Serialize)]
struct SensingLine {
    patch: u32,
    ray_range: u32,
}

pub fn run(args: &EvalArgs, net: &Net, pattern: &str) -> Result<()> {
    let source = match (&args.scen, args.queries) {
        (Some(Some(f)), _) => bail!(bad(format!(
            "--scen {}: with --maps, --scen takes no file (each map's queries are the rows of its <map>.scen)",
            f.display()
        ))),
        (Some(None), Some(_)) => bail!(bad("--scen and --queries cannot be used together: give one")),
        (Some(None), None) => Source::Scen,
        (None, Some(k)) => Source::Random { k: k as usize, seed: args.seed.unwrap_or(0) },
        (None, None) => {
            bail!(bad("--maps needs the queries: --scen (each map's <map>.scen) or --queries K (random reachable queries per map)"))
        }
    };
    if let Some(l) = args.max_optimal {
        if !(l.is_finite() && l > 0.0) {
            bail!(bad(format!("--max-optimal {l}: must be a positive length")));
        }
    }
    if let Some(k) = args.freespace_patch.filter(|&k| k > MAX_SENSED_PATCH || (k != 0 && k % 2 == 0)) {
        bail!(bad(format!("--freespace-patch {k}: the sensed square needs an odd side up to {MAX_SENSED_PATCH}, or 0 (rays only)")));
    }
    let cfg = &net.cfg;
    let maps = load_maps(pattern, &source, args.max_optimal, cfg)?;
    if let Some(m) = maps.iter().find(|m| args.freespace && !m.movers.is_empty()) {
        bail!(bad(format!("--freespace: {} has moving obstacles; the free-space replanner plans among static obstacles only", m.name)));
    }

    // references (A* and value iteration) of every query, in parallel; then all rollouts at once
    let queries: Vec<(usize, SuiteQuery)> = maps.iter().enumerate().flat_map(|(m, sm)| sm.queries.iter().map(move |q| (m, *q))).collect();
    let qs: Vec<Query> =
        queries.iter().map(|(m, q)| Query::new(&maps[*m].grid, q.start, q.goal, cfg).with_movers(&maps[*m].movers)).collect();
    let references = qs.par_iter().map(Reference::new).collect::<Result<Vec<_>, _>>()?;
    let pairs: Vec<(Query, &Reference)> = qs.iter().copied().zip(references.iter()).collect();
    let results = rollouts(&args.device, net, &pairs, false)?;
    let sensing = Sensing::of_observation(args.freespace_patch.unwrap_or(cfg.patch));
    let walk_all = |memory: Memory| {
        pairs
            .par_iter()
            .map(|(q, r)| {
                let walk = freespace::navigate(q.grid, q.start, q.goal, sensing, memory, q.effective_limit())?;
                Ok(score_walk(q, r, &walk.path, walk.success)?)
            })
            .collect::<Result<Vec<_>>>()
    };
    let walks: Option<Vec<EvalResult>> = args.freespace.then(|| walk_all(Memory::Perfect)).transpose()?;
    let forgetful: Option<Vec<EvalResult>> = args.freespace.then(|| walk_all(Memory::None)).transpose()?;

    let lines: Vec<QueryLine> = queries
        .iter()
        .zip(&results)
        .enumerate()
        .map(|(i, ((m, q), r))| QueryLine {
            map: &maps[*m].name,
            start: q.start,
            goal: q.goal,
            bucket: q.bucket,
            success: r.success,
            length: r.length,
            optimal: r.optimal_length,
            ratio: r.success.then_some(r.length_ratio),
            regret: r.return_regret,
            steps: r.steps,
            collided: r.collided,
            timed_out: r.timed_out,
            looped: r.looped,
            freespace_success: walks.as_ref().map(|w| w[i].success),
            freespace_length: walks.as_ref().map(|w| w[i].length),
            freespace_memoryless_success: forgetful.as_ref().map(|w| w[i].success),
        })
        .collect();
    // the scores of the net and of the replanner over the queries with indices `of`
    let scores = |of: &[usize]| Scores::of(of.iter().map(|&i| &results[i]));
    let freespace_scores = |of: &[usize]| walks.as_ref().map(|w| Scores::of(of.iter().map(|&i| &w[i])));
    let of_map = |m: usize| (0..queries.len()).filter(|&i| queries[i].0 == m).collect::<Vec<_>>();
    let mut by_bucket: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, (_, q)) in queries.iter().enumerate() {
        if let Some(b) = q.bucket {
            by_bucket.entry(b).or_default().push(i);
        }
    }
    let all: Vec<usize> = (0..queries.len()).collect();
    let summary = Summary {
        scores: scores(&all),
        model: model_name(cfg.model).to_string(),
        preset: cfg.preset.name().to_string(),
        checkpoint: net.checkpoint.display().to_string(),
        maps_glob: pattern.to_string(),
        source: match source {
            Source::Scen => "scen",
            Source::Random { .. } => "random",
        },
        queries_per_map: match source {
            Source::Random { k, .. } => Some(k),
            Source::Scen => None,
        },
        seed: match source {
            Source::Random { seed, .. } => Some(seed),
            Source::Scen => None,
        },
        max_optimal: args.max_optimal,
        maps: maps
            .iter()
            .enumerate()
            .map(|(m, sm)| {
                let of = of_map(m);
                MapRow { map: sm.name.clone(), scores: scores(&of), freespace: freespace_scores(&of) }
            })
            .collect(),
        buckets: by_bucket
            .into_iter()
            .map(|(bucket, of)| BucketRow { bucket, scores: scores(&of), freespace: freespace_scores(&of) })
            .collect(),
        freespace: freespace_scores(&all),
        freespace_sensing: walks.is_some().then_some(SensingLine { patch: sensing.patch, ray_range: sensing.ray_range }),
        freespace_memoryless: forgetful.as_ref().map(|w| Scores::of(w.iter())),
        freespace_split: forgetful.as_ref().zip(walks.as_ref()).map(|(forgetful, walks)| {
            let part = |reactive: bool| {
                let of: Vec<usize> = all.iter().copied().filter(|&i| forgetful[i].success == reactive).collect();
                SplitPart { net: scores(&of), freespace: Scores::of(of.iter().map(|&i| &walks[i])) }
            };
            Split { reactive: part(true), memory: part(false) }
        }),
    };

    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}: creating the folder", dir.display()))?;
        let text: String = lines.iter().map(|l| serde_json::to_string(l).expect("a query line serialises") + "\n").collect();
        map::movingai::write_atomic(&dir.join("queries.jsonl"), text.as_bytes())?;
        map::movingai::write_atomic(&dir.join("summary.json"), (serde_json::to_string_pretty(&summary)? + "\n").as_bytes())?;
    }
    if let Some(dir) = &args.png_dir {
        let k = args.png_per_map.unwrap_or(4) as usize;
        let rollouts = Rollouts { net: &results, freespace: walks.as_deref() };
        draw_maps(dir, &maps, &queries, rollouts, &references, net, k)?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print(&summary, paper_name(cfg.model), args.out.as_deref());
    }
    Ok(())
}

/// The maps of `pattern` with their movers (a `<map>.movers` sidecar) and their queries (static A*
/// length at most `max_optimal`), checked; on a map with movers the queries the env cannot play
/// among them (a mover on the start at step 0, no collision-free arrival within the step limit of
/// `cfg`) are skipped with a note.
fn load_maps(pattern: &str, source: &Source, max_optimal: Option<f64>, cfg: &TrainConfig) -> Result<Vec<SuiteMap>> {
    let files = glob_maps(pattern)?;
    let mut maps = Vec::with_capacity(files.len());
    let mut dropped = 0usize;
    let mut emptied = Vec::new();
    for (i, file) in files.iter().enumerate() {
        let (grid, movers) = map::movers_for(file)?;
        let movers = movers.unwrap_or_default();
        let queries = match source {
            Source::Scen => scen_queries(&grid, file)?,
            Source::Random { k, seed } => PairTable::random(&grid, *k, 1, seed.wrapping_add(i as u64))
                .map_err(|e| bad(format!("{}: {e}", file.display())))?
                .pairs
                .iter()
                .map(|p| SuiteQuery { start: p.start, goal: p.goal, bucket: None, optimal: astar_length(&grid, p.start, p.goal) })
                .collect(),
        };
        let before = queries.len();
        let queries: Vec<SuiteQuery> = queries.into_iter().filter(|q| max_optimal.is_none_or(|l| q.optimal <= l)).collect();
        dropped += before - queries.len();
        let (queries, unfit): (Vec<SuiteQuery>, Vec<SuiteQuery>) =
            queries.into_iter().partition(|q| movers.is_empty() || fits_movers(&grid, &movers, q.start, q.goal, cfg).is_ok());
        if !unfit.is_empty() {
            eprintln!(
                "note: {}: {} of its queries do not fit its {} movers (a mover on the start at step 0, or no collision-free arrival within the step limit); skipped",
                file.display(),
                unfit.len(),
                movers.len()
            );
        }
        if queries.is_empty() {
            emptied.push(file.display().to_string());
        }
        maps.push(SuiteMap { name: file.display().to_string(), grid, movers, queries });
    }
    let total: usize = maps.iter().map(|m| m.queries.len()).sum();
    if total == 0 {
        bail!(bad(format!(
            "--max-optimal {}: none of the {dropped} queries on the {} map{} of `{pattern}` has an A* length within it",
            max_optimal.unwrap_or(f64::INFINITY),
            maps.len(),
            if maps.len() == 1 { "" } else { "s" }
        )));
    }
    for name in emptied {
        eprintln!("note: {name}: no query is left after --max-optimal (its row in the summary has 0 queries)");
    }
    Ok(maps)
}

/// The rows of the map's `<map>.scen` (start = goal rows skipped), checked against the map.
fn scen_queries(grid: &Grid, file: &Path) -> Result<Vec<SuiteQuery>> {
    let mut scen = file.as_os_str().to_owned();
    scen.push(".scen");
    let scen = PathBuf::from(scen);
    if !scen.exists() {
        bail!(bad(format!("{}: no scenario {} beside it (--scen reads each map's <map>.scen)", file.display(), scen.display())));
    }
    let mut out = Vec::new();
    for (i, row) in read_scen_for(&scen, grid)?.into_iter().enumerate() {
        if row.start == row.goal {
            continue;
        }
        PairTable::fixed(grid, row.start, row.goal).map_err(|e| bad(format!("{}: row {i}: {e}", scen.display())))?;
        let optimal = astar_length(grid, row.start, row.goal);
        warn_if_optimal_differs(&scen, i, &row, optimal);
        out.push(SuiteQuery { start: row.start, goal: row.goal, bucket: Some(row.bucket), optimal });
    }
    if out.is_empty() {
        bail!(bad(format!("{}: no usable start/goal row (all have start = goal)", scen.display())));
    }
    Ok(out)
}

/// The A* length of a reachable query.
fn astar_length(grid: &Grid, start: Pos, goal: Pos) -> f64 {
    AStar::new().search(grid, start, goal, false).length.expect("the query was checked reachable")
}

/// The scored walks of every query: the net's greedy rollouts and, with --freespace, the
/// replanner's.
#[derive(Clone, Copy)]
struct Rollouts<'a> {
    net: &'a [EvalResult],
    freespace: Option<&'a [EvalResult]>,
}

/// One PNG per map: its first `k` queries side by side, each with the greedy and the A* path
/// (and the replanner's walk with --freespace).
fn draw_maps(
    dir: &Path,
    maps: &[SuiteMap],
    queries: &[(usize, SuiteQuery)],
    rollouts: Rollouts,
    references: &[Reference],
    net: &Net,
    k: usize,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("--png-dir {}: creating the folder", dir.display()))?;
    for (m, sm) in maps.iter().enumerate() {
        let picked: Vec<usize> = (0..queries.len()).filter(|&i| queries[i].0 == m).take(k).collect();
        if picked.is_empty() {
            continue;
        }
        let scale = (480 / sm.grid.width().max(sm.grid.height()) as u32).clamp(4, 24);
        let panels: Vec<image::RgbImage> = picked
            .iter()
            .map(|&i| {
                let (q, r, reference) = (&queries[i].1, &rollouts.net[i], &references[i]);
                let outcome = if r.success {
                    format!("reached, {:.1}", r.length)
                } else if r.looped {
                    format!("loop, {} steps", r.steps)
                } else if r.timed_out {
                    format!("timed out, {} steps", r.steps)
                } else {
                    format!("collided at step {}", r.steps)
                };
                let mut paths = vec![(
                    format!("A* {:.1}", reference.optimal_length),
                    StyledPath { cells: reference.astar_path.clone(), color: render::ORANGE, style: Style::Dashed },
                )];
                if let Some(w) = rollouts.freespace.map(|w| &w[i]) {
                    let label = format!("free-space replanner {:.1}", w.length);
                    paths.push((label, StyledPath { cells: w.path.clone(), color: render::TEAL, style: Style::Dashed }));
                }
                paths.push((
                    format!("{}: {outcome}", paper_name(net.cfg.model)),
                    StyledPath { cells: r.path.clone(), color: render::BLUE, style: Style::Solid },
                ));
                render::render_with_legend(&sm.grid, Some(q.start), Some(q.goal), &paths, scale)
            })
            .collect();
        let gap = 2 * scale;
        let width = panels.iter().map(|p| p.width()).sum::<u32>() + gap * (panels.len() as u32 - 1);
        let height = panels.iter().map(|p| p.height()).max().unwrap_or(1);
        let mut img = image::RgbImage::from_pixel(width, height, image::Rgb([255, 255, 255]));
        let mut x = 0;
        for p in &panels {
            image::imageops::overlay(&mut img, p, x as i64, 0);
            x += p.width() + gap;
        }
        let stem = Path::new(&sm.name).file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| format!("map-{m}"));
        render::save_png(&img, &dir.join(format!("{stem}.png")))?;
    }
    Ok(())
}

/// A figure, or `-` when it is undefined (an empty set).
fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".to_string(), |v| format!("{:.digits$}", clean_zero(v)))
}

/// The summary as text: all queries, then a table per map and per bucket.
fn print(s: &Summary, model: &str, out: Option<&Path>) {
    let a = &s.scores;
    println!(
        "{} queries on {} maps ({}, {} `{}`): success rate {}, length ratio {} (p50 {}, p95 {}; over the {} successful), return regret {}",
        a.queries,
        s.maps.len(),
        s.source,
        model,
        s.maps_glob,
        opt(a.success_rate, 3),
        opt(a.length_ratio, 3),
        opt(a.ratio_p50, 3),
        opt(a.ratio_p95, 3),
        a.successes,
        opt(a.return_regret, 4)
    );
    println!(
        "failures: collided {}, timed out {} (of which in a loop {}) of the queries",
        opt(a.collision_share, 3),
        opt(a.timeout_share, 3),
        opt(a.loop_share, 3)
    );
    if let (Some(f), Some(sensing)) = (&s.freespace, &s.freespace_sensing) {
        println!(
            "free-space replanner with the same sensing ({}x{} patch, rays of {}; perfect memory): success rate {}, length ratio {} (p50 {}, p95 {})",
            sensing.patch,
            sensing.patch,
            sensing.ray_range,
            opt(f.success_rate, 3),
            opt(f.length_ratio, 3),
            opt(f.ratio_p50, 3),
            opt(f.ratio_p95, 3)
        );
    }
    if let (Some(m), Some(split)) = (&s.freespace_memoryless, &s.freespace_split) {
        println!(
            "without memory: success rate {}, length ratio {}; on the {} queries it solves the net {} at {}, with memory {}; on the other {} the net {} at {}, with memory {}",
            opt(m.success_rate, 3),
            opt(m.length_ratio, 3),
            split.reactive.net.queries,
            opt(split.reactive.net.success_rate, 3),
            opt(split.reactive.net.length_ratio, 3),
            opt(split.reactive.freespace.length_ratio, 3),
            split.memory.net.queries,
            opt(split.memory.net.success_rate, 3),
            opt(split.memory.net.length_ratio, 3),
            opt(split.memory.freespace.length_ratio, 3)
        );
    }
    let header = |first: &str| {
        println!(
            "{first:<40} {:>7} {:>8} {:>7} {:>7} {:>7} {:>9} {:>8} {:>6}",
            "queries", "success", "ratio", "p50", "p95", "collided", "timeout", "loop"
        )
    };
    let row = |name: &str, c: &Scores| {
        println!(
            "{name:<40} {:>7} {:>8} {:>7} {:>7} {:>7} {:>9} {:>8} {:>6}",
            c.queries,
            opt(c.success_rate, 3),
            opt(c.length_ratio, 3),
            opt(c.ratio_p50, 3),
            opt(c.ratio_p95, 3),
            opt(c.collision_share, 3),
            opt(c.timeout_share, 3),
            opt(c.loop_share, 3)
        )
    };
    header("map");
    for m in &s.maps {
        row(&m.map, &m.scores);
    }
    if !s.buckets.is_empty() {
        header("bucket (A* length / 4)");
        for b in &s.buckets {
            row(&b.bucket.to_string(), &b.scores);
        }
    }
    if let Some(dir) = out {
        println!("wrote {} and {}", dir.join("queries.jsonl").display(), dir.join("summary.json").display());
    }
}
