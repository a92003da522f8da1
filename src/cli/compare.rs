//! `gridnav compare`: A*, ACO, DDQN (mlp) and GRU-DDQN on every map with K seeds, the
//! value-iteration optimum of the preset's reward as the reference row; writes results.md,
//! results.csv, paths-<map>.png and convergence-<map>.png (the paper's Tables 1-4, Figs. 6-9).

use super::input::{glob_maps, BadInput};
use super::train::{finish_task, make_backend};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use gridnav::agent::eval::Reference;
use gridnav::agent::{self, TrainConfig};
use gridnav::gpu::DeviceKind;
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Pos, Preset};
use gridnav::nn::Model;
use gridnav::plan::aco::{self, AcoParams};
use gridnav::plan::value_iteration::{self, Model as VIModel};
use gridnav::plan::AStar;
use gridnav::render::plot::{LinePlot, Series};
use gridnav::render::{self, Style, StyledPath};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct CompareArgs {
    /// Reward preset the learners train on and the regret is measured against.
    #[arg(long, default_value = "clearance")]
    pub preset: Preset,
    /// Maps (glob in the file name; default: the shipped paper maps maps/paper-*.map). Each
    /// needs its `<map>.scen`; row 0 is the query.
    #[arg(long, default_value = "maps/paper-*.map")]
    pub maps: String,
    /// Seeds per learner and for ACO.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Smoke run: 1 seed and small training budgets (under 3 minutes on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Training iterations per learner run (default: 20000, or 1500 with --quick).
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Device for the learners.
    #[arg(long, value_enum, env = "GRIDNAV_DEVICE", default_value = "auto")]
    pub device: DeviceKind,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object per (map, algorithm).
    #[arg(long)]
    pub json: bool,
}

/// One algorithm's runs on one map.
#[derive(Default, Clone)]
struct Runs {
    length: Vec<f64>,
    ratio: Vec<f64>,
    regret: Vec<f64>,
    time_s: Vec<f64>,
    /// Learners: seconds and episodes until the greedy path was first reward-optimal.
    to_optimal_s: Vec<f64>,
    episodes_to_optimal: Vec<f64>,
    success: Vec<f64>,
    /// Per seed: (env steps, greedy path length or NaN) at every log.
    curves: Vec<Vec<(f64, f64)>>,
    path: Option<Vec<Pos>>,
}

fn mean(v: &[f64]) -> f64 {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if f.is_empty() { f64::NAN } else { f.iter().sum::<f64>() / f.len() as f64 }
}
fn std(v: &[f64]) -> f64 {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if f.len() < 2 {
        return if f.is_empty() { f64::NAN } else { 0.0 };
    }
    let m = mean(&f);
    (f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (f.len() - 1) as f64).sqrt()
}
fn opt(x: f64) -> serde_json::Value {
    if x.is_finite() { serde_json::json!(x) } else { serde_json::Value::Null }
}
fn cell(m: f64, s: f64, digits: usize) -> String {
    if !m.is_finite() {
        return "-".into();
    }
    if s.is_finite() && s > 0.0 { format!("{m:.digits$} ± {s:.digits$}") } else { format!("{m:.digits$}") }
}

const ALGOS: [&str; 5] = ["value-iteration", "astar", "aco", "ddqn", "gru-ddqn"];

pub fn run(args: CompareArgs) -> Result<()> {
    let paths = glob_maps(&args.maps)?;
    let seeds = if args.quick { 1 } else { args.seeds.max(1) };
    let iterations = args.iterations.unwrap_or(if args.quick { 1500 } else { 20000 });
    std::fs::create_dir_all(&args.out).map_err(|e| anyhow!("{}: {e}", args.out.display()))?;
    let t_all = Instant::now();
    let mut csv = String::from("map,algo,seeds,length_mean,length_std,length_ratio_mean,length_ratio_std,return_regret_mean,return_regret_std,time_s_mean,time_s_std,time_to_optimal_s_mean,episodes_to_optimal_mean,success_rate\n");
    let mut md = format!(
        "# gridnav compare: preset `{}`, {seeds} seed(s), {iterations} training iterations per learner run\n\n",
        args.preset
    );
    let mut verdict_lines = Vec::new();
    for path in &paths {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let grid = map::read_map(path)?;
        let scen = PathBuf::from(format!("{}.scen", path.display()));
        if !scen.exists() {
            bail!(anyhow!(BadInput(format!("{}: needs {} for its start and goal", path.display(), scen.display()))));
        }
        let row = map::read_scen(&scen)?.into_iter().next().ok_or_else(|| anyhow!(BadInput(format!("{}: no rows", scen.display()))))?;
        let (start, goal) = (row.start, row.goal);
        gridnav::plan::check_query(&grid, start, goal)?;
        let mut runs: Vec<Runs> = vec![Runs::default(); ALGOS.len()];
        let base = TrainConfig { preset: args.preset, iterations, ..Default::default() };
        let limit = agent::train::effective_limit(&base, &grid);

        // value iteration: the reward optimum (reference row)
        let t = Instant::now();
        let reference = Reference::new(&grid, start, goal, args.preset, base.collision, limit)?;
        let vi_time = t.elapsed().as_secs_f64();
        let model = VIModel::new(&grid, goal, args.preset.params(), true);
        let table = value_iteration::solve(&model);
        let vi = table.rollout(&model, start, limit as usize);
        let r = &mut runs[0];
        r.length.push(if vi.reached_goal { vi.length } else { f64::NAN });
        r.ratio.push(if vi.reached_goal { vi.length / reference.optimal_length } else { f64::NAN });
        r.regret.push(0.0);
        r.time_s.push(vi_time);
        r.success.push(vi.reached_goal as u8 as f64);
        r.path = Some(vi.path.clone());

        // A*
        let t = Instant::now();
        let a = AStar::new().search(&grid, start, goal, false);
        let r = &mut runs[1];
        r.time_s.push(t.elapsed().as_secs_f64());
        r.length.push(a.length.unwrap());
        r.ratio.push(1.0);
        r.regret.push(f64::NAN);
        r.success.push(1.0);
        r.path = a.path;

        // ACO, one run per seed
        for seed in 0..seeds {
            let t = Instant::now();
            let res = aco::plan(&grid, start, goal, &AcoParams::default(), seed)?;
            let r = &mut runs[2];
            r.time_s.push(t.elapsed().as_secs_f64());
            r.length.push(res.length.unwrap_or(f64::NAN));
            r.ratio.push(res.length.map_or(f64::NAN, |l| l / reference.optimal_length));
            r.regret.push(f64::NAN);
            r.success.push(res.length.is_some() as u8 as f64);
            if seed == 0 {
                r.path = res.path;
            }
        }

        // the learners
        for (k, model) in [(3usize, Model::Mlp), (4, Model::Gru)] {
            for seed in 0..seeds {
                let cfg = TrainConfig { model, seed, ..base.clone() };
                let table = PairTable::fixed(&grid, start, goal)?;
                let task = finish_task(vec![(path.display().to_string(), grid.clone(), table)], &cfg)?;
                let mut backend = make_backend(args.device, &cfg, &task)?;
                let s = agent::train(&cfg, &task, backend.as_mut(), None, None, &mut |_| {})?;
                let r = &mut runs[k];
                r.length.push(s.mean_length);
                r.ratio.push(s.length_ratio);
                r.regret.push(s.return_regret);
                r.time_s.push(s.wall_s);
                r.to_optimal_s.push(s.time_to_optimal_s.unwrap_or(f64::NAN));
                r.episodes_to_optimal.push(s.episodes_to_optimal.map_or(f64::NAN, |e| e as f64));
                r.success.push(s.success_rate);
                r.curves.push(s.history.iter().map(|h| (h.env_steps as f64, h.greedy_length)).collect());
                if seed == 0 {
                    r.path = s.greedy.as_ref().map(|g| g.path.clone());
                }
                if !args.json {
                    eprintln!(
                        "{name}: {} seed {seed}: success {}, length {:.3}, regret {:.4}, {:.1} s",
                        if model == Model::Gru { "gru-ddqn" } else { "ddqn" },
                        s.success_rate,
                        s.mean_length,
                        s.return_regret,
                        s.wall_s
                    );
                }
            }
        }

        // table, csv, json
        md.push_str(&format!(
            "## {name} ({}x{}, start ({}, {}), goal ({}, {}), A* {:.4}, V*(start) {:.4}{})\n\n",
            grid.width(),
            grid.height(),
            start.x,
            start.y,
            goal.x,
            goal.y,
            reference.optimal_length,
            reference.optimal_return,
            if reference.optimum_reaches_goal { "" } else { "; the reward optimum does not reach the goal" }
        ));
        md.push_str("| algorithm | runs | path length | length ratio | return regret | time (s) | time to optimal (s) | episodes to optimal | success |\n|---|---|---|---|---|---|---|---|---|\n");
        for (i, algo) in ALGOS.iter().enumerate() {
            let r = &runs[i];
            let n = r.length.len();
            md.push_str(&format!(
                "| {algo} | {n} | {} | {} | {} | {} | {} | {} | {:.2} |\n",
                cell(mean(&r.length), std(&r.length), 3),
                cell(mean(&r.ratio), std(&r.ratio), 3),
                cell(mean(&r.regret), std(&r.regret), 4),
                cell(mean(&r.time_s), std(&r.time_s), 4),
                cell(mean(&r.to_optimal_s), std(&r.to_optimal_s), 2),
                cell(mean(&r.episodes_to_optimal), std(&r.episodes_to_optimal), 0),
                mean(&r.success),
            ));
            csv.push_str(&format!(
                "{name},{algo},{n},{},{},{},{},{},{},{},{},{},{},{}\n",
                mean(&r.length),
                std(&r.length),
                mean(&r.ratio),
                std(&r.ratio),
                mean(&r.regret),
                std(&r.regret),
                mean(&r.time_s),
                std(&r.time_s),
                mean(&r.to_optimal_s),
                mean(&r.episodes_to_optimal),
                mean(&r.success)
            ));
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "map": name, "algo": algo, "seeds": n, "preset": args.preset.name(),
                        "length_mean": opt(mean(&r.length)), "length_std": opt(std(&r.length)),
                        "length_ratio_mean": opt(mean(&r.ratio)), "return_regret_mean": opt(mean(&r.regret)),
                        "success_rate": mean(&r.success), "time_s_mean": opt(mean(&r.time_s)),
                        "time_to_optimal_s_mean": opt(mean(&r.to_optimal_s)),
                    })
                );
            }
        }
        md.push('\n');
        verdict_lines.push((name.clone(), runs.clone()));
        write_map_figures(&args.out, &name, &grid, start, goal, &runs)?;
    }
    md.push_str(&verdict(&verdict_lines, args.preset));
    md.push_str(&format!("\nTotal wall time {:.1} s.\n", t_all.elapsed().as_secs_f64()));
    map::movingai::write_atomic(&args.out.join("results.md"), md.as_bytes())?;
    map::movingai::write_atomic(&args.out.join("results.csv"), csv.as_bytes())?;
    if !args.json {
        println!("{md}");
        println!("wrote {}/results.md, results.csv, paths-*.png, convergence-*.png", args.out.display());
    }
    Ok(())
}

/// The verdict paragraph: what the numbers say about the paper's claim (GRU-DDQN 3-8% shorter
/// paths and 5-8% less time than the other methods).
fn verdict(maps: &[(String, Vec<Runs>)], preset: Preset) -> String {
    let mut out = String::from("## Verdict\n\n");
    // per map: how much shorter (+) or longer (-) GRU-DDQN's path is than another's, in %
    let pct = |other: f64, gru: f64| 100.0 * (other - gru) / other;
    let (mut vs_ddqn, mut vs_aco, mut time_vs_ddqn) = (Vec::new(), Vec::new(), Vec::new());
    let (mut gru_opt, mut ddqn_opt, mut gru_fail) = (0, 0, 0);
    for (_, runs) in maps {
        let (gru, ddqn, aco) = (mean(&runs[4].length), mean(&runs[3].length), mean(&runs[2].length));
        if gru.is_finite() && ddqn.is_finite() {
            vs_ddqn.push(pct(ddqn, gru));
        }
        if gru.is_finite() && aco.is_finite() {
            vs_aco.push(pct(aco, gru));
        }
        time_vs_ddqn.push(pct(mean(&runs[3].time_s), mean(&runs[4].time_s)));
        gru_opt += (mean(&runs[4].regret) <= agent::train::OPTIMAL_REGRET) as usize;
        ddqn_opt += (mean(&runs[3].regret) <= agent::train::OPTIMAL_REGRET) as usize;
        gru_fail += (mean(&runs[4].success) < 1.0) as usize;
    }
    let n = maps.len();
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:+.1}%")).collect::<Vec<_>>().join(", ");
    let words = |x: f64| if x >= 0.0 { format!("{x:.1}% shorter") } else { format!("{:.1}% longer", -x) };
    out.push_str(&format!(
        "Reward `{preset}`, {n} map(s). GRU-DDQN's greedy path was reward-optimal (mean return regret <= {}) on {gru_opt} map(s), \
         DDQN's on {ddqn_opt}; GRU-DDQN failed to reach the goal in some run on {gru_fail}. ",
        agent::train::OPTIMAL_REGRET
    ));
    if !vs_ddqn.is_empty() {
        out.push_str(&format!(
            "Where both reached the goal, GRU-DDQN's path was on average {} than DDQN's (per map: {}) ",
            words(mean(&vs_ddqn)),
            list(&vs_ddqn)
        ));
    }
    if !vs_aco.is_empty() {
        out.push_str(&format!("and {} than ACO's. ", words(mean(&vs_aco))));
    }
    out.push_str(&format!(
        "Its training took on average {} than DDQN's (per map: {}). ",
        words(mean(&time_vs_ddqn)).replace("shorter", "less time").replace("longer", "more time"),
        list(&time_vs_ddqn)
    ));
    let holds = mean(&vs_ddqn) >= 3.0 && mean(&vs_aco) >= 3.0 && mean(&time_vs_ddqn) >= 5.0;
    out.push_str(if holds {
        "On these maps the data agree with the paper's claim of 3-8% shorter paths and 5-8% less time. "
    } else {
        "On these maps the data do not support the paper's claim of 3-8% shorter paths and 5-8% less time than the other methods. "
    });
    out.push_str(
        "A* is the exact shortest path and nothing can be shorter; a length ratio above 1 for the value-iteration row is the \
         clearance the reward buys, so a learner matching that row is optimal for its reward even when longer than A*. ",
    );
    if preset == Preset::Paper2d {
        out.push_str("Under the literal `paper-2d` reward the value-iteration optimum usually avoids the goal (DESIGN section 3), so success rates, not lengths, are the finding for this preset. ");
    }
    out.push_str("Training times are wall time on this machine; planner times are per query.\n");
    out
}

fn write_map_figures(out: &Path, name: &str, grid: &Grid, start: Pos, goal: Pos, runs: &[Runs]) -> Result<()> {
    let styles = [
        ("reward optimum (VI)", render::TEAL, Style::Dashed),
        ("A*", render::ORANGE, Style::Solid),
        ("ACO", render::PURPLE, Style::Solid),
        ("DDQN", render::YELLOW, Style::Dashed),
        ("GRU-DDQN", render::BLUE, Style::Solid),
    ];
    let mut paths = Vec::new();
    let mut legend = Vec::new();
    for (i, (label, color, style)) in styles.iter().enumerate() {
        if let Some(p) = &runs[i].path {
            paths.push(StyledPath { cells: p.clone(), color: *color, style: *style });
            legend.push((label.to_string(), *color, *style));
        }
    }
    let scale = (480 / grid.width().max(grid.height()) as u32).max(8);
    let img = render::render(grid, Some(start), Some(goal), &paths, scale);
    let img = render::with_legend_below(&img, &legend);
    render::save_png(&img, &out.join(format!("paths-{name}.png")))?;

    let mut plot = LinePlot::new(name.to_string(), "environment steps", "greedy path length");
    for (i, label, color, dashed) in [(3usize, "DDQN", render::YELLOW, true), (4, "GRU-DDQN", render::BLUE, false)] {
        let curves = &runs[i].curves;
        let Some(first) = curves.first() else { continue };
        let mut pts = Vec::new();
        let mut band = Vec::new();
        for (j, (x, _)) in first.iter().enumerate() {
            let vals: Vec<f64> = curves.iter().filter_map(|c| c.get(j).map(|p| p.1)).collect();
            let (m, s) = (mean(&vals), std(&vals));
            pts.push((*x, m));
            if m.is_finite() {
                band.push((*x, m - s, m + s));
            }
        }
        let mut series = Series::new(label, color, pts).with_band(band);
        if dashed {
            series = series.dashed();
        }
        plot = plot.with_series(series);
    }
    let astar = runs[1].length[0];
    if let Some(first) = runs[4].curves.first().or(runs[3].curves.first()) {
        if let (Some(a), Some(b)) = (first.first(), first.last()) {
            plot = plot.with_series(Series::new("A* optimum", render::ORANGE, vec![(a.0, astar), (b.0, astar)]).dashed());
        }
    }
    render::save_png(&plot.draw(640, 420), &out.join(format!("convergence-{name}.png")))?;
    Ok(())
}
