//! `gridnav sweep collect DIR`: the finished runs merged into results.csv and results.md (one
//! row per setting: mean and std over its seeds, the columns of `compare` plus the setting's
//! axis values) and a figure per axis (`axis-<name>.png`: length ratio and return regret against
//! the axis value, one line with a +-1 std band per model). A sweep planned with `compare = true`
//! gets compare's own tables, figures and verdict instead of the plain tables.

use super::spec::{value_text, Task};
use super::{format_indices, load, state, SweepMeta};
use crate::cli::compare::{self, results};
use anyhow::{bail, Result};
use gridnav::map::movingai::write_atomic;
use gridnav::render;
use gridnav::render::plot::{grid_of, LinePlot, Series};
use gridnav::render::Style;
use results::{Algo, ResultRow, Samples};
use serde::Deserialize;
use std::path::Path;

pub struct Options {
    /// Write the tables from the finished runs when some are missing (else that is an error).
    pub allow_missing: bool,
    /// Print one JSON object per row on stdout (instead of the markdown).
    pub json: bool,
    /// The wall time of the whole comparison, when the caller measured it.
    pub total_wall_s: Option<f64>,
}

/// What collect reads from a run's summary.json (NaN is written as null there).
#[derive(Debug, Deserialize)]
pub struct RunSummary {
    pub success_rate: f64,
    pub mean_length: Option<f64>,
    pub length_ratio: Option<f64>,
    pub return_regret: Option<f64>,
    pub wall_s: f64,
    pub time_to_optimal_s: Option<f64>,
    pub episodes_to_optimal: Option<u64>,
}

/// A finished run: its task, summary and greedy-length curve (env steps, greedy length or NaN
/// at every log, from metrics.csv).
pub struct Finished<'a> {
    pub task: &'a Task,
    pub summary: RunSummary,
    pub curve: Vec<(f64, f64)>,
}

fn read_run<'a>(dir: &Path, task: &'a Task) -> Result<Finished<'a>> {
    let run = task.run_dir(dir);
    let p = run.join("summary.json");
    let text = std::fs::read_to_string(&p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    let summary: RunSummary = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not a run summary: {e}", p.display()))?;
    Ok(Finished { task, summary, curve: read_curve(&run.join("metrics.csv"))? })
}

/// (env_steps, greedy_length) of every metrics.csv row.
fn read_curve(p: &Path) -> Result<Vec<(f64, f64)>> {
    Ok(read_columns(p, &["env_steps", "greedy_length"])?.into_iter().map(|r| (r[0], r[1])).collect())
}

/// The training curves of a run's metrics.csv (`iteration`, `mean_q`, `mean_return`, `loss` of
/// every row), for the figures of `compare` among movers.
pub fn read_logs(run: &Path) -> Result<Vec<results::LogPoint>> {
    let rows = read_columns(&run.join("metrics.csv"), &["iteration", "mean_q", "mean_return", "loss"])?;
    Ok(rows.into_iter().map(|r| results::LogPoint { iteration: r[0], mean_q: r[1], mean_return: r[2], loss: r[3] }).collect())
}

/// The columns `names` of every row of a metrics.csv (by header name; NaN parses as NaN).
fn read_columns(p: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").trim_end().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or_else(|| anyhow::anyhow!("{}: no column `{name}`", p.display()));
    let cols = names.iter().map(|n| col(n)).collect::<Result<Vec<usize>>>()?;
    let mut out = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let f: Vec<&str> = line.trim_end().split(',').collect();
        let get = |c: usize| {
            f.get(c).and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| anyhow::anyhow!("{}:{}: not a metrics row", p.display(), i + 2))
        };
        out.push(cols.iter().map(|&c| get(c)).collect::<Result<Vec<f64>>>()?);
    }
    Ok(out)
}

/// The samples of a setting's runs, one entry per run in every measure (as `compare` records a
/// learner's runs).
pub fn samples(runs: &[&Finished]) -> Samples {
    let mut s = Samples::default();
    for r in runs {
        let m = &r.summary;
        s.length.push(m.mean_length.unwrap_or(f64::NAN));
        s.ratio.push(m.length_ratio.unwrap_or(f64::NAN));
        s.regret.push(m.return_regret.unwrap_or(f64::NAN));
        s.time_s.push(m.wall_s);
        s.to_optimal_s.push(m.time_to_optimal_s.unwrap_or(f64::NAN));
        s.episodes_to_optimal.push(m.episodes_to_optimal.map_or(f64::NAN, |e| e as f64));
        s.success.push(m.success_rate);
        s.curves.push(r.curve.clone());
    }
    s
}

/// Merge the finished runs of the sweep in `dir` into its tables and figures.
pub fn collect(dir: &Path, opts: &Options) -> Result<()> {
    let (meta, tasks) = load(dir)?;
    let mut runs = Vec::new();
    let mut missing = Vec::new();
    for t in &tasks {
        match state::run_state(&t.run_dir(dir))? {
            state::RunState::Finished => runs.push(read_run(dir, t)?),
            _ => missing.push(t.index),
        }
    }
    if !missing.is_empty() {
        let list = format_indices(&missing);
        let what = format!("{} of {} run(s) are not finished (tasks {list})", missing.len(), tasks.len());
        if !opts.allow_missing || runs.is_empty() {
            bail!(
                "{}: {what}: run them with `gridnav sweep run {} --tasks {list}` or `gridnav sweep slurm {} --tasks {list} --submit`{}",
                dir.display(),
                dir.display(),
                dir.display(),
                if runs.is_empty() { "" } else { ", or collect the finished ones with --allow-missing" }
            );
        }
        eprintln!("warning: {what}; the tables hold the finished runs only (see the `runs` column)");
    }
    if meta.compare {
        compare::write_sweep_results(dir, &tasks, &runs, opts)?;
    } else {
        write_tables(dir, &meta, &runs, opts)?;
    }
    let figures = write_axis_figures(dir, &meta, &runs)?;
    if !opts.json && !figures.is_empty() {
        println!("figures: {}", figures.join(", "));
    }
    Ok(())
}

/// A setting's axis values (every axis but the seed), as [`Task::group_key`] gives them.
type Setting = Vec<(String, String)>;

/// The runs grouped by setting (every axis but the seed), groups in order of first appearance.
pub fn groups<'r, 'a>(runs: &'r [Finished<'a>]) -> Vec<Vec<&'r Finished<'a>>> {
    let mut out: Vec<(Setting, Vec<&Finished>)> = Vec::new();
    for r in runs {
        let key = r.task.group_key();
        match out.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => out.push((key, vec![r])),
        }
    }
    out.into_iter().map(|(_, v)| v).collect()
}

/// The axes that become table columns: all but map (a section per map), model (the algorithm
/// column) and seed (averaged over).
fn column_axes(meta: &SweepMeta) -> Vec<String> {
    meta.axes.iter().map(|a| a.name.clone()).filter(|n| !["map", "model", "seed"].contains(&n.as_str())).collect()
}

fn write_tables(dir: &Path, meta: &SweepMeta, runs: &[Finished], opts: &Options) -> Result<()> {
    let cols = column_axes(meta);
    let groups = groups(runs);
    let axes: Vec<String> = meta.axes.iter().map(|a| format!("{} ({})", a.name, a.values.len())).collect();
    let mut md = format!(
        "# gridnav sweep `{}`: {} finished run(s) of {}\n\nAxes: {}. Each row is one setting: the mean ± standard deviation over its seeds (`runs`).\n\n",
        meta.source,
        runs.len(),
        meta.tasks,
        if axes.is_empty() { "none".to_string() } else { axes.join(", ") }
    );
    let mut all_rows = Vec::new();
    let mut all_extra: Vec<Vec<String>> = vec![Vec::new(); cols.len()];
    let mut maps: Vec<&str> = Vec::new();
    for g in &groups {
        if !maps.contains(&g[0].task.map_name.as_str()) {
            maps.push(&g[0].task.map_name);
        }
    }
    for map in maps {
        let mut rows = Vec::new();
        let mut extra: Vec<Vec<String>> = vec![Vec::new(); cols.len()];
        for g in groups.iter().filter(|g| g[0].task.map_name == map) {
            let t = g[0].task;
            let row = ResultRow::new(map, Algo::of_model(t.config.model), t.config.preset.name(), &samples(g));
            let values: Vec<String> = cols.iter().map(|c| t.setting.get(c).map(value_text).unwrap_or_default()).collect();
            if opts.json {
                let kv: Vec<(String, serde_json::Value)> = cols.iter().map(|c| (c.clone(), t.setting[c].clone())).collect();
                println!("{}", row.json_with(&kv));
            }
            for (e, v) in extra.iter_mut().zip(values) {
                e.push(v);
            }
            rows.push(row);
        }
        let ex: Vec<results::Extra> = cols.iter().cloned().zip(extra.iter().cloned()).collect();
        md.push_str(&format!("## {map}\n\n{}\n", results::markdown_table_with(&rows, &ex)));
        for (a, e) in all_extra.iter_mut().zip(extra) {
            a.extend(e);
        }
        all_rows.extend(rows);
    }
    let train_s: f64 = runs.iter().map(|r| r.summary.wall_s).sum();
    md.push_str(&format!("Training wall time summed over the {} run(s): {train_s:.1} s.\n", runs.len()));
    let ex: Vec<results::Extra> = cols.into_iter().zip(all_extra).collect();
    write_atomic(&dir.join("results.md"), md.as_bytes())?;
    write_atomic(&dir.join("results.csv"), results::csv_with(&all_rows, &ex).as_bytes())?;
    if !opts.json {
        println!("{md}");
        println!("wrote {}/results.md, results.csv", dir.display());
    }
    Ok(())
}

/// x positions of an axis's values: the numbers themselves (their log10 when all are positive
/// and span a factor of 100 or more), else 0, 1, 2, ... with the names in the axis label.
fn axis_positions(name: &str, values: &[serde_json::Value]) -> (Vec<f64>, String) {
    let nums: Option<Vec<f64>> = values.iter().map(|v| v.as_f64()).collect();
    match nums {
        Some(x) => {
            let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
            if lo > 0.0 && hi / lo >= 100.0 {
                (x.iter().map(|v| v.log10()).collect(), format!("log10({name})"))
            } else {
                (x, name.to_string())
            }
        }
        None => {
            let names: Vec<String> = values.iter().enumerate().map(|(i, v)| format!("{i} = {}", value_text(v))).collect();
            ((0..values.len()).map(|i| i as f64).collect(), format!("{name}: {}", names.join(", ")))
        }
    }
}

/// A measure of a run drawn in the axis figures: its title and how a summary gives it.
type Metric = (&'static str, fn(&RunSummary) -> f64);

/// axis-<name>.png for every axis with two or more values but model and seed; the file names.
fn write_axis_figures(dir: &Path, meta: &SweepMeta, runs: &[Finished]) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let mut models: Vec<gridnav::nn::Model> = Vec::new();
    for r in runs {
        if !models.contains(&r.task.config.model) {
            models.push(r.task.config.model);
        }
    }
    for axis in meta.axes.iter().filter(|a| a.values.len() >= 2 && a.name != "model" && a.name != "seed") {
        let (xs, x_label) = axis_positions(&axis.name, &axis.values);
        let metrics: [Metric; 2] = [
            ("length ratio (greedy / A*)", |s| s.length_ratio.unwrap_or(f64::NAN)),
            ("return regret", |s| s.return_regret.unwrap_or(f64::NAN)),
        ];
        let mut plots = Vec::new();
        for (title, metric) in metrics {
            let mut plot = LinePlot::new(format!("{title} vs {}", axis.name), x_label.clone(), title);
            for &m in &models {
                let algo = Algo::of_model(m);
                let (mut pts, mut band) = (Vec::new(), Vec::new());
                for (x, value) in xs.iter().zip(&axis.values) {
                    let vals: Vec<f64> = runs
                        .iter()
                        .filter(|r| r.task.config.model == m && r.task.setting.get(&axis.name) == Some(value))
                        .map(|r| metric(&r.summary))
                        .collect();
                    match (results::mean(&vals), results::std(&vals)) {
                        (Some(mu), Some(sd)) => {
                            pts.push((*x, mu));
                            band.push((*x, mu - sd, mu + sd));
                        }
                        _ => pts.push((*x, f64::NAN)),
                    }
                }
                let (color, style) = algo.style();
                let s = Series::new(algo.label(), color, pts).with_band(band);
                plot = plot.with_series(if style == Style::Dashed { s.dashed() } else { s });
            }
            plots.push(plot);
        }
        // wide enough for a long category list in the axis label (about 7.5 px a character)
        let width = 900.max((7.5 * x_label.chars().count() as f64) as u32 + 120);
        let name = format!("axis-{}.png", axis.name);
        render::save_png(&grid_of(&plots, 1, width, 380), &dir.join(&name))?;
        written.push(name);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn axis_positions_are_numbers_logs_or_indices() {
        assert_eq!(axis_positions("batch", &[json!(32), json!(64)]), (vec![32.0, 64.0], "batch".to_string()));
        let (x, label) = axis_positions("lr", &[json!(0.0001), json!(0.01)]);
        assert_eq!(label, "log10(lr)");
        assert!((x[0] + 4.0).abs() < 1e-12 && (x[1] + 2.0).abs() < 1e-12, "{x:?}");
        assert_eq!(axis_positions("loss", &[json!("mse"), json!("huber")]), (vec![0.0, 1.0], "loss: 0 = mse, 1 = huber".to_string()));
    }

    #[test]
    fn a_metrics_curve_reads_by_column_name() {
        let p = std::env::temp_dir().join(format!("gridnav-sweep-curve-{}.csv", std::process::id()));
        std::fs::write(&p, "iteration,env_steps,greedy_length\n100,800,NaN\n200,1600,14.3137\n").unwrap();
        let c = read_curve(&p).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c[1], (1600.0, 14.3137));
        assert!(c[0].1.is_nan());
        let _ = std::fs::remove_file(&p);
    }
}
