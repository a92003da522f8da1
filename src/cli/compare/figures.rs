//! paths-<map>.png (every algorithm's path over the map, with a legend) and
//! convergence-<map>.png (greedy path length over training, DDQN vs GRU-DDQN).

use super::results::{mean, std, Algo, MapResults};
use anyhow::Result;
use gridnav::render::plot::{LinePlot, Series};
use gridnav::render::{self, Style, StyledPath};
use std::path::Path;

/// The order the paths are drawn in: the reward optimum (VI) last. It is dashed, so drawn on
/// top it leaves the paths under it visible in its gaps, while drawn first it disappears under
/// any solid path that follows it (a learner that found the optimum has exactly its cells).
const DRAW_ORDER: [Algo; 5] = [Algo::Astar, Algo::Aco, Algo::Ddqn, Algo::GruDdqn, Algo::ValueIteration];

pub fn write_map_figures(out: &Path, res: &MapResults) -> Result<()> {
    let mut paths = Vec::new();
    for algo in DRAW_ORDER {
        if let Some(p) = &res.get(algo).path {
            let (color, style) = algo.style();
            paths.push(StyledPath { cells: p.clone(), color, style });
        }
    }
    // the legend in table order
    let legend: Vec<_> = Algo::ALL
        .iter()
        .filter(|a| res.get(**a).path.is_some())
        .map(|a| {
            let (color, style) = a.style();
            (a.label().to_string(), color, style)
        })
        .collect();
    let grid = &res.grid;
    let scale = (480 / grid.width().max(grid.height()) as u32).max(8);
    let img = render::render(grid, Some(res.start), Some(res.goal), &paths, scale);
    let img = render::with_legend_below(&img, &legend);
    render::save_png(&img, &out.join(format!("paths-{}.png", res.name)))?;

    let mut plot = LinePlot::new(res.name.clone(), "environment steps", "greedy path length");
    for algo in [Algo::Ddqn, Algo::GruDdqn] {
        if let Some(series) = mean_curve(algo, &res.get(algo).curves) {
            plot = plot.with_series(series);
        }
    }
    let astar = res.get(Algo::Astar).length.first().copied().unwrap_or(f64::NAN);
    let curves = |a: Algo| res.get(a).curves.first();
    if let Some(first) = curves(Algo::GruDdqn).or(curves(Algo::Ddqn)) {
        if let (Some(a), Some(b)) = (first.first(), first.last()) {
            let (color, _) = Algo::Astar.style();
            plot = plot.with_series(Series::new("A* optimum", color, vec![(a.0, astar), (b.0, astar)]).dashed());
        }
    }
    render::save_png(&plot.draw(640, 420), &out.join(format!("convergence-{}.png", res.name)))?;
    Ok(())
}

/// The mean over seeds of a learner's greedy-length curves with a +-1 std band (a gap where
/// no seed's greedy path reached the goal); `None` without curves.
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
