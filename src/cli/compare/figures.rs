//! paths-<map>.png (every algorithm's path over the map, with a legend; among movers with the
//! movers' paths), convergence-<map>.png (greedy path length over training, DDQN vs GRU-DDQN)
//! and, on a map with movers, the paper's Figs. 11-13: q-<map>.png, reward-<map>.png and
//! loss-<map>.png (mean Q, training return and loss per iteration, mean +- std over seeds).

use super::results::{mean, std, Algo, LogPoint, MapResults};
use anyhow::Result;
use gridnav::render::plot::{LinePlot, Series};
use gridnav::render::{self, Style, StyledPath};
use std::path::Path;

/// The order the paths are drawn in: the reward optimum (VI) last. It is dashed, so drawn on
/// top it leaves the paths under it visible in its gaps, while drawn first it disappears under
/// any solid path that follows it (a learner that found the optimum has exactly its cells).
const DRAW_ORDER: [Algo; 5] = [Algo::Astar, Algo::Aco, Algo::Ddqn, Algo::GruDdqn, Algo::ValueIteration];

/// [`DRAW_ORDER`] among movers: the blind A* path first (under the others), the reward
/// optimum last.
const DRAW_ORDER_DYNAMIC: [Algo; 7] =
    [Algo::BlindAstar, Algo::ReplanAco, Algo::ReplanAstar, Algo::SpaceTimeAstar, Algo::Ddqn, Algo::GruDdqn, Algo::SpaceTimeValueIteration];

pub fn write_map_figures(out: &Path, res: &MapResults) -> Result<()> {
    let order: &[Algo] = if res.movers.is_some() { &DRAW_ORDER_DYNAMIC } else { &DRAW_ORDER };
    let mut paths = Vec::new();
    for &algo in order {
        if let Some(p) = &res.get(algo).path {
            let (color, style) = algo.style();
            paths.push(StyledPath { cells: p.clone(), color, style });
        }
    }
    // the legend in table order
    let mut legend: Vec<_> = res
        .algos()
        .iter()
        .filter(|a| res.get(**a).path.is_some())
        .map(|a| {
            let (color, style) = a.style();
            (a.label().to_string(), color, style)
        })
        .collect();
    let grid = &res.grid;
    let scale = (480 / grid.width().max(grid.height()) as u32).max(8);
    let img = match &res.movers {
        Some(m) => {
            legend.extend(render::anim::mover_legend(m));
            render::anim::render_with_movers(grid, m, Some(res.start), Some(res.goal), &paths, scale)
        }
        None => render::render(grid, Some(res.start), Some(res.goal), &paths, scale),
    };
    let img = render::with_legend_below(&img, &legend);
    render::save_png(&img, &out.join(format!("paths-{}.png", res.name)))?;

    let mut plot = LinePlot::new(res.name.clone(), "environment steps", "greedy path length");
    for algo in [Algo::Ddqn, Algo::GruDdqn] {
        if let Some(series) = mean_curve(algo, &res.get(algo).curves) {
            plot = plot.with_series(series);
        }
    }
    let optimum = if res.movers.is_some() { Algo::SpaceTimeAstar } else { Algo::Astar };
    let astar = res.get(optimum).length.first().copied().unwrap_or(f64::NAN);
    let curves = |a: Algo| res.get(a).curves.first();
    if let Some(first) = curves(Algo::GruDdqn).or(curves(Algo::Ddqn)) {
        if let (Some(a), Some(b)) = (first.first(), first.last()) {
            let (color, _) = optimum.style();
            let name = format!("{} optimum", optimum.label());
            plot = plot.with_series(Series::new(name, color, vec![(a.0, astar), (b.0, astar)]).dashed());
        }
    }
    render::save_png(&plot.draw(640, 420), &out.join(format!("convergence-{}.png", res.name)))?;
    Ok(())
}

/// A training figure: its file prefix, title, y label and the measure of a log row.
type Training = (&'static str, &'static str, &'static str, fn(&LogPoint) -> f64);

/// The paper's Figs. 11-13.
const TRAINING: [Training; 3] = [
    ("q", "mean Q (Fig. 11)", "mean Q of the batch", |l| l.mean_q),
    ("reward", "training return (Fig. 12)", "mean return of the training episodes", |l| l.mean_return),
    ("loss", "loss (Fig. 13)", "loss", |l| l.loss),
];

/// q-<map>.png, reward-<map>.png and loss-<map>.png: per learner the mean over seeds of the
/// measure at every logged iteration with a +-1 std band (metrics.csv of each run). The file
/// names written.
pub fn write_training_figures(out: &Path, res: &MapResults) -> Result<Vec<String>> {
    let mut written = Vec::new();
    for (prefix, title, y_label, measure) in TRAINING {
        let mut plot = LinePlot::new(format!("{}: {title}", res.name), "training iteration", y_label);
        for algo in [Algo::Ddqn, Algo::GruDdqn] {
            let curves: Vec<Vec<(f64, f64)>> =
                res.get(algo).logs.iter().map(|log| log.iter().map(|l| (l.iteration, measure(l))).collect()).collect();
            if let Some(series) = mean_curve(algo, &curves) {
                plot = plot.with_series(series);
            }
        }
        let name = format!("{prefix}-{}.png", res.name);
        render::save_png(&plot.draw(640, 420), &out.join(&name))?;
        written.push(name);
    }
    Ok(written)
}

/// The mean over seeds of a learner's curves (x, y per log; greedy length or a training measure)
/// with a +-1 std band (a gap where no seed has a finite value, e.g. no greedy path reached the
/// goal); `None` without curves.
fn mean_curve(algo: Algo, curves: &[Vec<(f64, f64)>]) -> Option<Series> {
    let first = curves.first()?;
    let mut pts = Vec::new();
    let mut band = Vec::new();
    for (j, (x, _)) in first.iter().enumerate() {
        let vals: Vec<f64> = curves.iter().filter_map(|c| c.get(j).map(|p| p.1)).collect();
        match (mean(&vals), std(&vals)) {
            (Some(m), Some(s)) => {
                pts.push((*x, m));
                band.push((*x, m - s, m + s));
            }
            _ => pts.push((*x, f64::NAN)),
        }
    }
    let (color, style) = algo.style();
    let series = Series::new(algo.label(), color, pts).with_band(band);
    Some(if style == Style::Dashed { series.dashed() } else { series })
}
