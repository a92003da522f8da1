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
    path.windows(2).map(|w| if w[0].x != w[1].x && w[0].y != w[1].y { SQRT2 } else { 1.0 }).sum()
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
    /// Per padded cell: best g, parent, and a stamp saying whether this search has seen or
    /// closed it (one 16-byte record, one cache line per neighbour test).
    nodes: Vec<Node>,
    /// Stamps of this search: `open_stamp` = seen, `open_stamp + 1` = closed.
    open_stamp: u32,
    open: BinaryHeap<Reverse<(u64, u32)>>,
    /// Nodes whose f equals the f being expanded: taken before the heap (no node in the heap
    /// has a smaller f, and these are the deepest among equals), skipping two heap operations.
    same_f: Vec<(u64, u32)>,
}

#[derive(Clone, Copy, Default)]
struct Node {
    g: f64,
    parent: u32,
    stamp: u32,
}

/// Order key for the open list, one u64 so the heap compares one word: f ascending in the top
/// 44 bits, then g descending (deeper first among ties) in the low 20 bits. f is quantised to
/// 1e-5, so lengths equal in exact arithmetic (sums of 1 and sqrt 2 in different orders) tie
/// and the g tie-break applies; nodes whose f differ by less than 1e-5 may be taken in either
/// order, which bounds any suboptimality far below the 1e-3 the MovingAI files print.
/// 44 bits hold f up to 1.7e8, beyond any path on a 4096 x 4096 map.
fn key(f: f64, g: f64) -> u64 {
    const TIE: u64 = (1 << 20) - 1;
    let fq = (f * 1.0e5 + 0.5) as i64 as u64;
    let gq = ((g * 16.0) as i64 as u64).min(TIE);
    (fq << 20) | (TIE - gq)
}

impl AStar {
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, cells: usize) {
        if self.nodes.len() != cells {
            self.nodes = vec![Node::default(); cells];
            self.open_stamp = 0;
        }
        self.open_stamp = self.open_stamp.wrapping_add(2);
        if self.open_stamp == 0 {
            self.nodes.iter_mut().for_each(|n| n.stamp = 0);
            self.open_stamp = 2;
        }
        self.open.clear();
        self.same_f.clear();
    }

    /// Shortest path from `start` to `goal`. Both must be free cells of `grid` (see
    /// [`super::check_query`]); the result is exact (octile is consistent). Works on the
    /// grid's padded mask, so neighbour tests need no bounds checks.
    pub fn search(&mut self, grid: &Grid, start: Pos, goal: Pos, corner_cutting: bool) -> SearchResult {
        let pw = grid.width() + 2;
        let pad = grid.padded_mask();
        self.prepare(pad.len());
        let (seen, closed) = (self.open_stamp, self.open_stamp + 1);
        let id = |p: Pos| (p.y as usize + 1) * pw + p.x as usize + 1;
        let (s, t) = (id(start), id(goal));
        let (gx, gy) = (goal.x as f64 + 1.0, goal.y as f64 + 1.0);
        let h = |x: f64, y: f64| {
            let dx = (x - gx).abs();
            let dy = (y - gy).abs();
            dx.max(dy) + (SQRT2 - 1.0) * dx.min(dy)
        };
        // neighbour offsets in action order [N, S, W, E, NW, NE, SW, SE]; a diagonal's two
        // cardinal neighbours are the moves (vertical, horizontal) that make it up
        let (n, so, w, e) = (-(pw as isize), pw as isize, -1isize, 1isize);
        let offsets = [n, so, w, e, n + w, n + e, so + w, so + e];
        let deltas: [(f64, f64); 8] = [(0., -1.), (0., 1.), (-1., 0.), (1., 0.), (-1., -1.), (1., -1.), (-1., 1.), (1., 1.)];
        let parts: [(isize, isize); 4] = [(n, w), (n, e), (so, w), (so, e)];
        self.nodes[s] = Node { g: 0.0, parent: u32::MAX, stamp: seen };
        self.open.push(Reverse((key(h(start.x as f64 + 1.0, start.y as f64 + 1.0), 0.0), s as u32)));
        let mut expanded = 0;
        loop {
            let (ku, u) = match self.same_f.pop() {
                Some(e) => e,
                None => match self.open.pop() {
                    Some(Reverse(e)) => e,
                    None => break,
                },
            };
            let f_u = ku >> 20;
            let u = u as usize;
            if self.nodes[u].stamp == closed {
                continue;
            }
            self.nodes[u].stamp = closed;
            if u == t {
                let cell = |v: usize| Pos::new((v % pw - 1) as u32, (v / pw - 1) as u32);
                let mut path = vec![goal];
                let mut c = u;
                while self.nodes[c].parent != u32::MAX {
                    c = self.nodes[c].parent as usize;
                    path.push(cell(c));
                }
                path.reverse();
                return SearchResult { path: Some(path), length: Some(self.nodes[u].g), expanded };
            }
            expanded += 1;
            let gu = self.nodes[u].g;
            let (ux, uy) = ((u as u32 % pw as u32) as f64, (u as u32 / pw as u32) as f64);
            for (a, off) in offsets.iter().enumerate() {
                let v = (u as isize + off) as usize;
                let node = self.nodes[v];
                if pad[v] || node.stamp == closed {
                    continue;
                }
                let cost = if a < 4 {
                    1.0
                } else {
                    let (dv, dh) = parts[a - 4];
                    if !corner_cutting && (pad[(u as isize + dv) as usize] || pad[(u as isize + dh) as usize]) {
                        continue;
                    }
                    SQRT2
                };
                let gv = gu + cost;
                if node.stamp != seen || gv < node.g {
                    self.nodes[v] = Node { g: gv, parent: u as u32, stamp: seen };
                    let kv = key(gv + h(ux + deltas[a].0, uy + deltas[a].1), gv);
                    if kv >> 20 == f_u {
                        self.same_f.push((kv, v as u32));
                    } else {
                        self.open.push(Reverse((kv, v as u32)));
                    }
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
