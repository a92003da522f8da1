//! `gridnav bench astar`: A* searches per second on random 8-connected maps, set up like the
//! pure-Python peer in shared/peers/astar_bench.py (each cell an obstacle with p = 0.2; per
//! size 10 maps x 5 connected queries at Chebyshev distance >= n/2; 50 fixed queries).
//! Each size is measured twice: with corner cutting allowed (the peer's rule, so the numbers
//! compare) and without (gridnav's default, the MovingAI rule; about 3x the expansions on these
//! maps because blocked corners make the octile heuristic less informed).

use super::AStar;
use crate::map::{Grid, Pos};
use rand::{RngExt, SeedableRng};
use std::time::Instant;

/// The 50 fixed queries for an n x n map size, connected under the given move rule.
pub fn queries(n: usize, seed: u64, corner_cutting: bool) -> Vec<(Grid, Pos, Pos)> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed + n as u64);
    let mut astar = AStar::new();
    let mut out = Vec::new();
    while out.len() < 50 {
        let blocked: Vec<bool> = (0..n * n).map(|_| rng.random::<f64>() < 0.2).collect();
        let grid = Grid::from_blocked(n, n, blocked);
        let free: Vec<Pos> = (0..n * n).map(|i| grid.pos(i)).filter(|p| grid.is_free(*p)).collect();
        let mut got = Vec::new();
        for _ in 0..200 {
            if got.len() == 5 {
                break;
            }
            let s = free[rng.random_range(0..free.len())];
            let g = free[rng.random_range(0..free.len())];
            if s.x.abs_diff(g.x).max(s.y.abs_diff(g.y)) < (n / 2) as u32 {
                continue;
            }
            if astar.search(&grid, s, g, corner_cutting).length.is_some() {
                got.push((s, g));
            }
        }
        if got.len() == 5 {
            out.extend(got.into_iter().map(|(s, g)| (grid.clone(), s, g)));
        }
    }
    out
}

/// One JSON object per map size: searches/s (median of 7 repeats), mean expanded, mean path cells.
pub fn run(quick: bool) -> Vec<serde_json::Value> {
    let mut results = Vec::new();
    for (n, cc) in [(20usize, true), (20, false), (100, true), (100, false)] {
        let qs = queries(n, 0, cc);
        let mut astar = AStar::new();
        let (mut expanded, mut cells) = (0usize, 0usize);
        for (g, s, t) in &qs {
            let r = astar.search(g, *s, *t, cc);
            expanded += r.expanded;
            cells += r.path.map_or(0, |p| p.len());
        }
        // repeat the 50 queries until a repeat takes >= 0.2 s (0.05 s with --quick)
        let min_time = if quick { 0.05 } else { 0.2 };
        let mut rounds = 1usize;
        loop {
            let t0 = Instant::now();
            for _ in 0..rounds {
                for (g, s, t) in &qs {
                    std::hint::black_box(astar.search(g, *s, *t, cc));
                }
            }
            if t0.elapsed().as_secs_f64() >= min_time {
                break;
            }
            rounds *= 2;
        }
        let mut rates: Vec<f64> = (0..if quick { 3 } else { 7 })
            .map(|_| {
                let t0 = Instant::now();
                for _ in 0..rounds {
                    for (g, s, t) in &qs {
                        std::hint::black_box(astar.search(g, *s, *t, cc));
                    }
                }
                (rounds * qs.len()) as f64 / t0.elapsed().as_secs_f64()
            })
            .collect();
        rates.sort_by(f64::total_cmp);
        let median = rates[rates.len() / 2];
        results.push(serde_json::json!({
            "what": "astar",
            "grid": format!("{n}x{n}"),
            "corner_cutting": cc,
            "queries": qs.len(),
            "searches_per_s": median.round(),
            "us_per_search": 1e6 / median,
            "mean_expanded": expanded as f64 / qs.len() as f64,
            "mean_path_cells": cells as f64 / qs.len() as f64,
            "threads": 1,
        }));
    }
    results
}
