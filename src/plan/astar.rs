//! Exact A* on the 8-connected grid (octile heuristic, cost 1 and sqrt(2), no corner cutting
//! unless asked) and the Dijkstra distance field to a goal.

use crate::map::{Grid, Move, Pos, NUM_ACTIONS};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Octile distance: the exact shortest length on an empty 8-connected grid.
pub fn octile(a: Pos, b: Pos) -> f64 {
    let dx = (a.x as f64 - b.x as f64).abs();
    let dy = (a.y as f64 - b.y as f64).abs();
    dx.max(dy) + (SQRT2 - 1.0) * dx.min(dy)
}

/// Length of a path: the sum of its move costs.
pub fn path_length(path: &[Pos]) -> f64 {
    path.windows(2)
        .map(|w| if w[0].x != w[1].x && w[0].y != w[1].y { SQRT2 } else { 1.0 })
        .sum()
}

/// The result of one search.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// Start to goal inclusive; `None` when the goal is unreachable.
    pub path: Option<Vec<Pos>>,
    /// Path cost; `None` when unreachable.
    pub length: Option<f64>,
    /// Nodes taken off the open list and expanded.
    pub expanded: usize,
}

/// Reusable A* workspace: search many queries on grids of the same size without
/// reallocating (per-cell arrays are invalidated by a generation stamp, not cleared).
#[derive(Default)]
pub struct AStar {
    g: Vec<f64>,
    parent: Vec<u32>,
    /// Generation at which `g`/`parent` were last written.
    seen: Vec<u32>,
    /// Generation at which the cell was closed.
    closed: Vec<u32>,
    generation: u32,
    open: BinaryHeap<Reverse<((u64, u64), u32)>>,
}

/// Order key for the open list: f ascending, then g descending (deeper first among ties).
/// Non-negative f64s order like their bit patterns.
fn key(f: f64, g: f64) -> (u64, u64) {
    (f.to_bits(), u64::MAX - g.to_bits())
}

impl AStar {
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, cells: usize) {
        if self.g.len() != cells {
            self.g = vec![0.0; cells];
            self.parent = vec![u32::MAX; cells];
            self.seen = vec![0; cells];
            self.closed = vec![0; cells];
            self.generation = 0;
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.seen.iter_mut().for_each(|s| *s = 0);
            self.closed.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
        self.open.clear();
    }

    /// Shortest path from `start` to `goal`. Both must be free cells of `grid` (see
    /// [`super::check_query`]); the result is exact (octile is consistent).
    pub fn search(&mut self, grid: &Grid, start: Pos, goal: Pos, corner_cutting: bool) -> SearchResult {
        self.prepare(grid.len());
        let gen = self.generation;
        let (s, t) = (grid.index(start), grid.index(goal));
        self.g[s] = 0.0;
        self.parent[s] = u32::MAX;
        self.seen[s] = gen;
        self.open.push(Reverse((key(octile(start, goal), 0.0), s as u32)));
        let mut expanded = 0;
        while let Some(Reverse((_, u))) = self.open.pop() {
            let u = u as usize;
            if self.closed[u] == gen {
                continue;
            }
            self.closed[u] = gen;
            if u == t {
                let mut path = vec![goal];
                let mut c = u;
                while self.parent[c] != u32::MAX {
                    c = self.parent[c] as usize;
                    path.push(grid.pos(c));
                }
                path.reverse();
                return SearchResult { path: Some(path), length: Some(self.g[u]), expanded };
            }
            expanded += 1;
            let p = grid.pos(u);
            let gu = self.g[u];
            for a in 0..NUM_ACTIONS {
                let Move::To(q) = grid.apply(p, a, corner_cutting) else { continue };
                let v = grid.index(q);
                if self.closed[v] == gen {
                    continue;
                }
                let gv = gu + if a < 4 { 1.0 } else { SQRT2 };
                if self.seen[v] != gen || gv < self.g[v] {
                    self.seen[v] = gen;
                    self.g[v] = gv;
                    self.parent[v] = u as u32;
                    self.open.push(Reverse((key(gv + octile(q, goal), gv), v as u32)));
                }
            }
        }
        SearchResult { path: None, length: None, expanded }
    }
}

/// Dijkstra distance field: the shortest path length from every cell to `goal`
/// (`f64::INFINITY` for obstacles and unreachable cells), `[height * width]` row-major.
/// Moves are symmetric under our rules, so distances to and from the goal agree.
pub fn distance_field(grid: &Grid, goal: Pos, corner_cutting: bool) -> Vec<f64> {
    let mut dist = vec![f64::INFINITY; grid.len()];
    if grid.is_blocked(goal) {
        return dist;
    }
    let mut heap = BinaryHeap::new();
    let t = grid.index(goal);
    dist[t] = 0.0;
    heap.push(Reverse((0.0f64.to_bits(), t as u32)));
    while let Some(Reverse((dk, u))) = heap.pop() {
        let u = u as usize;
        let du = dist[u];
        if du.to_bits() < dk {
            continue;
        }
        let p = grid.pos(u);
        for a in 0..NUM_ACTIONS {
            let Move::To(q) = grid.apply(p, a, corner_cutting) else { continue };
            let v = grid.index(q);
            let dv = du + if a < 4 { 1.0 } else { SQRT2 };
            if dv < dist[v] {
                dist[v] = dv;
                heap.push(Reverse((dv.to_bits(), v as u32)));
            }
        }
    }
    dist
}
