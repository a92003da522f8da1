//! Helpers the commands share: the bad-input error, cell parsing, map and scenario loading,
//! the scenario-row picker, map globbing and the default task's embedded map.

use anyhow::{anyhow, bail, Context, Result};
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

/// Read a scenario and check it belongs to a map of this size.
pub fn read_scen_for(path: &Path, grid: &Grid) -> Result<Vec<ScenRow>> {
    let rows = map::read_scen(path)?;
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
    let pick: Vec<_> = match row {
        Some(k) => vec![pick_row(rows, k, scen)?],
        None => rows,
    };
    let mut pairs = Vec::new();
    for r in pick {
        if r.start == r.goal {
            continue;
        }
        let t = PairTable::fixed(grid, r.start, r.goal).map_err(|e| bad(format!("{}: {e}", scen.display())))?;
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
