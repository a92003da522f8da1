//! `gridnav render`: a map with paths from files to a PNG; a map with a `<map>.movers` sidecar
//! also gets its movers' paths, one colour per mover, each mover's cell at t = 0 marked.

use super::input::{bad, pick_row, read_scen_for};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use gridnav::map::{self, Grid, Pos};
use gridnav::render::{self, Style, StyledPath};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct RenderArgs {
    /// MovingAI .map file (its `<map>.movers` sidecar, if any, is drawn too).
    #[arg(long)]
    map: PathBuf,
    /// A path to draw: a JSON file with {"path": [[x,y],...]} (e.g. one line of `plan --json`)
    /// or a bare [[x,y],...] array. Repeat for several paths; colours follow the palette.
    #[arg(long = "path")]
    paths: Vec<PathBuf>,
    /// Line style per --path, in order (solid or dashed); missing entries are solid.
    #[arg(long = "style", value_enum)]
    styles: Vec<LineStyle>,
    /// Scenario whose row gives the start and goal markers.
    #[arg(long, requires = "row")]
    scen: Option<PathBuf>,
    /// Scenario row (0-based).
    #[arg(long, requires = "scen")]
    row: Option<usize>,
    /// Output PNG.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Pixels per cell.
    #[arg(long, default_value_t = 24)]
    scale: u32,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum LineStyle {
    Solid,
    Dashed,
}

/// Read a path file: {"path": [[x,y],...]} (the first JSON line that has one) or [[x,y],...].
fn read_path_file(path: &Path, grid: &Grid) -> Result<Vec<Pos>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v.is_array() || v.get("path").is_some_and(|p| p.is_array()))
        .or_else(|| serde_json::from_str(&text).ok())
        .ok_or_else(|| bad(format!("{}: no JSON path found (expected {{\"path\": [[x,y],...]}} or [[x,y],...])", path.display())))?;
    let arr = value.get("path").unwrap_or(&value);
    let cells: Vec<Pos> = serde_json::from_value::<Vec<[u32; 2]>>(arr.clone())
        .map_err(|e| bad(format!("{}: path is not a list of [x, y] cells: {e}", path.display())))?
        .into_iter()
        .map(|[x, y]| Pos::new(x, y))
        .collect();
    if let Some(c) = cells.iter().find(|c| !grid.contains(**c)) {
        bail!(bad(format!("{}: path cell {c} is outside the {}x{} map", path.display(), grid.width(), grid.height())));
    }
    Ok(cells)
}

pub fn run(args: RenderArgs) -> Result<()> {
    let (grid, movers) = map::movers_for(&args.map)?;
    let (start, goal) = match (&args.scen, args.row) {
        (Some(s), Some(k)) => {
            let r = pick_row(read_scen_for(s, &grid)?, k, s)?;
            (Some(r.start), Some(r.goal))
        }
        _ => (None, None),
    };
    let mut paths = Vec::new();
    for (i, p) in args.paths.iter().enumerate() {
        let cells = read_path_file(p, &grid)?;
        let style = match args.styles.get(i) {
            Some(LineStyle::Dashed) => Style::Dashed,
            _ => Style::Solid,
        };
        paths.push(StyledPath { cells, color: render::PALETTE[i % render::PALETTE.len()], style });
    }
    // without a scenario, mark the ends of the first path
    let start = start.or_else(|| paths.first().and_then(|p| p.cells.first().copied()));
    let goal = goal.or_else(|| paths.first().and_then(|p| p.cells.last().copied()));
    let labelled: Vec<(String, StyledPath)> = args
        .paths
        .iter()
        .zip(paths)
        .map(|(f, p)| (f.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), p))
        .collect();
    let img = match &movers {
        None => render::render_with_legend(&grid, start, goal, &labelled, args.scale),
        Some(m) => {
            let styled: Vec<StyledPath> = labelled.iter().map(|(_, p)| p.clone()).collect();
            let mut entries: Vec<(String, render::Color, Style)> =
                labelled.iter().filter(|(n, _)| !n.is_empty()).map(|(n, p)| (n.clone(), p.color, p.style)).collect();
            entries.extend(render::mover_legend(m));
            render::with_legend_below(&render::render_with_movers(&grid, m, start, goal, &styled, args.scale), &entries)
        }
    };
    render::save_png(&img, &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {} ({}x{} px)", args.out.display(), img.width(), img.height());
    Ok(())
}
