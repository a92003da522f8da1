//! Helpers the commands share: the bad-input error, cell parsing, map and scenario loading,
//! the scenario-row picker, map globbing and the default task's embedded map.

use anyhow::{anyhow, bail, Context, Result};
use gridnav::gpu::{self, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid, Pos, ScenRow};
use std::path::{Path, PathBuf};

/// The default task: the shipped 20x20 map at 20% coverage and its scenario, embedded so that
/// `gridnav train` works from any folder.
pub const DEFAULT_MAP: &str = include_str!("../../maps/paper-20x20-20.map");
pub const DEFAULT_SCEN: &str = include_str!("../../maps/paper-20x20-20.map.scen");
pub const DEFAULT_MAP_NAME: &str = "maps/paper-20x20-20.map";

/// A bad-input error: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// A [`BadInput`] as an `anyhow::Error`.
pub fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow!(BadInput(msg.into()))
}

pub fn parse_pos(s: &str) -> std::result::Result<Pos, String> {
    let err = || format!("malformed cell `{s}`: expected X,Y with non-negative integers, e.g. 3,7");
    let (x, y) = s.split_once(',').ok_or_else(err)?;
    let x: u32 = x.trim().parse().map_err(|_| err())?;
    let y: u32 = y.trim().parse().map_err(|_| err())?;
    Ok(Pos::new(x, y))
}

/// Read a scenario and check it: at least one row, every row for a map of this size.
pub fn read_scen_for(path: &Path, grid: &Grid) -> Result<Vec<ScenRow>> {
    let rows = map::read_scen(path)?;
    if rows.is_empty() {
        bail!(bad(format!("{}: the scenario has no rows (after its `version` line)", path.display())));
    }
    for (i, r) in rows.iter().enumerate() {
        if (r.width, r.height) != (grid.width(), grid.height()) {
            bail!(bad(format!(
                "{}: row {i} is for a {}x{} map but the map is {}x{}",
                path.display(),
                r.width,
                r.height,
                grid.width(),
                grid.height()
            )));
        }
    }
    Ok(rows)
}

/// Warn on stderr when a scenario row's optimal length disagrees with A* on the map (the
/// scenario belongs to another map version, or was written with another move rule); the A*
/// length is what gridnav scores against.
pub fn warn_if_optimal_differs(scen: &Path, index: usize, row: &ScenRow, astar: f64) {
    if row.optimal > 0.0 && (row.optimal - astar).abs() > 1e-3 * astar.max(1.0) {
        eprintln!(
            "warning: {}: row {index} says the optimal length is {:.4} but A* finds {astar:.4} on this map (8-connected, no corner cutting); gridnav scores against A*",
            scen.display(),
            row.optimal
        );
    }
}

/// Row `row` (0-based) of a scenario's rows.
pub fn pick_row(rows: Vec<ScenRow>, row: usize, path: &Path) -> Result<ScenRow> {
    let n = rows.len();
    rows.into_iter()
        .nth(row)
        .ok_or_else(|| bad(format!("{}: --row {row} is out of range (the file has {n} rows, 0-based)", path.display())))
}

/// The pair table of a map from its scenario rows (all rows, or one), checked.
pub fn pairs_from_scen(grid: &Grid, scen: &Path, row: Option<usize>) -> Result<PairTable> {
    let rows = read_scen_for(scen, grid)?;
    let pick: Vec<(usize, ScenRow)> = match row {
        Some(k) => vec![(k, pick_row(rows, k, scen)?)],
        None => rows.into_iter().enumerate().collect(),
    };
    let mut pairs = Vec::new();
    for (i, r) in pick {
        if r.start == r.goal {
            continue;
        }
        let t = PairTable::fixed(grid, r.start, r.goal).map_err(|e| bad(format!("{}: row {i}: {e}", scen.display())))?;
        warn_if_optimal_differs(scen, i, &r, t.pairs[0].optimal as f64);
        pairs.extend(t.pairs);
    }
    if pairs.is_empty() {
        bail!(bad(format!("{}: no usable start/goal row (all have start = goal)", scen.display())));
    }
    Ok(PairTable { pairs })
}

/// Match a file name against a pattern with `*` and `?`.
fn wildcard(pat: &[u8], name: &[u8]) -> bool {
    match (pat.first(), name.first()) {
        (None, None) => true,
        (Some(b'*'), _) => wildcard(&pat[1..], name) || (!name.is_empty() && wildcard(pat, &name[1..])),
        (Some(b'?'), Some(_)) => wildcard(&pat[1..], &name[1..]),
        (Some(p), Some(n)) if p == n => wildcard(&pat[1..], &name[1..]),
        _ => false,
    }
}

/// The files matching `pattern` (wildcards in the file name only), sorted.
pub fn glob_maps(pattern: &str) -> Result<Vec<PathBuf>> {
    let p = Path::new(pattern);
    let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = p.file_name().and_then(|n| n.to_str()).ok_or_else(|| bad(format!("--maps `{pattern}` has no file pattern")))?;
    if dir.to_string_lossy().contains(['*', '?']) {
        bail!(bad(format!("--maps `{pattern}`: wildcards are supported in the file name only")));
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--maps `{pattern}`: reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| f.file_name().and_then(|n| n.to_str()).is_some_and(|n| wildcard(name.as_bytes(), n.as_bytes())))
        .collect();
    out.sort();
    if out.is_empty() {
        bail!(bad(format!("--maps `{pattern}` matches no file")));
    }
    Ok(out)
}

/// The model's name in configs and results: `gru` or `mlp`.
pub fn model_name(m: gridnav::nn::Model) -> &'static str {
    match m {
        gridnav::nn::Model::Gru => "gru",
        gridnav::nn::Model::Mlp => "mlp",
    }
}

/// The model's name in the paper's words: GRU-DDQN or DDQN.
pub fn paper_name(m: gridnav::nn::Model) -> &'static str {
    match m {
        gridnav::nn::Model::Gru => "GRU-DDQN",
        gridnav::nn::Model::Mlp => "DDQN",
    }
}

/// `--device` of every command takes one device or a comma-separated list (`gpu,cpu`); a
/// command that runs on one device uses the first in the list that opens (the error of the
/// last one when none does).
pub fn resolve_device(list: &[DeviceKind]) -> Result<gpu::Selected> {
    let mut last = None;
    for kind in list {
        match gpu::resolve(*kind) {
            Ok(sel) => return Ok(sel),
            Err(e) => last = Some(e),
        }
    }
    Err(last.map(anyhow::Error::from).unwrap_or_else(|| bad("--device: no device given")))
}
