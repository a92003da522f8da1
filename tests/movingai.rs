//! Exactness of A* against outside ground truth: every row of every MovingAI scenario in
//! ../shared/movingai (when that folder exists) matches the published optimal length to 1e-3.
//! Also: A* length == Dijkstra distance field on those maps, and the paths are legal.

use gridnav::map::{read_map, read_scen, Grid, Move, Pos, NUM_ACTIONS};
use gridnav::plan::{distance_field, path_length, AStar};
use std::path::{Path, PathBuf};

/// ../shared/movingai, or None (the check is skipped, and says so) on a machine without
/// ../shared. Where ../shared exists (CI, the developers' machines) the data must be there: a
/// missing or empty movingai folder fails instead of passing with 0 checks.
fn shared_movingai() -> Option<PathBuf> {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    let dir = shared.join("movingai");
    if !shared.is_dir() {
        eprintln!("SKIPPED: {} not found: the MovingAI ground-truth check did not run", dir.display());
        return None;
    }
    let has_scen = std::fs::read_dir(&dir).map(|d| d.flatten().any(|e| e.path().extension().is_some_and(|x| x == "scen"))).unwrap_or(false);
    assert!(has_scen, "{} exists but {} has no .scen files: the ground truth is missing", shared.display(), dir.display());
    Some(dir)
}

/// A legal path: consecutive cells one legal move apart (no blocked cell, no cut corner).
pub fn assert_legal(grid: &Grid, path: &[Pos]) {
    for w in path.windows(2) {
        let ok = (0..NUM_ACTIONS).any(|a| grid.apply(w[0], a, false) == Move::To(w[1]));
        assert!(ok, "illegal move {} -> {}", w[0], w[1]);
    }
}

#[test]
fn astar_matches_every_movingai_scenario_row() {
    let Some(dir) = shared_movingai() else { return };
    let mut astar = AStar::new();
    let (mut rows, mut files) = (0, 0);
    let mut scens: Vec<PathBuf> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "scen")).collect();
    scens.sort();
    for scen in scens {
        let map_path = PathBuf::from(scen.to_string_lossy().trim_end_matches(".scen").to_string());
        let grid = read_map(&map_path).unwrap();
        files += 1;
        let queries = read_scen(&scen).unwrap();
        for (i, q) in queries.iter().enumerate() {
            assert_eq!((q.width, q.height), (grid.width(), grid.height()), "{}", scen.display());
            let r = astar.search(&grid, q.start, q.goal, false);
            let len = r.length.unwrap_or_else(|| panic!("{} row {i}: unreachable", scen.display()));
            assert!(
                (len - q.optimal).abs() <= 1e-3,
                "{} row {i}: {} -> {}: A* {len} vs published {}",
                scen.display(),
                q.start,
                q.goal,
                q.optimal
            );
            let path = r.path.unwrap();
            assert!((path_length(&path) - len).abs() < 1e-9);
            assert_eq!((path[0], *path.last().unwrap()), (q.start, q.goal));
            if i % 10 == 0 {
                assert_legal(&grid, &path);
                let d = distance_field(&grid, q.goal, false);
                assert!((d[grid.index(q.start)] - len).abs() < 1e-9);
            }
            rows += 1;
        }
    }
    assert!(files >= 10 && rows >= 1500, "checked only {rows} rows in {files} files");
}
