//! The map bank: several maps padded to the largest, with their per-cell static fields and
//! their start/goal pair tables, in the flat layout the GPU buffers hold (DESIGN section 3).
//!
//! Cell `(x, y)` of map `m` is `cells[m.cell_base + y * stride + x]`, where `stride` is the
//! largest width and every map occupies `stride * max_height` cells; padding cells are blocked.
//! Pairs of map `m` are `pairs[m.pair_base .. m.pair_base + m.pair_count]`.

use super::params::{EnvConfig, RAY_RANGE};
use super::EnvError;
use crate::map::pairs::PairTable;
use crate::map::{AreaType, Grid, Move, Pos, RewardField, NUM_ACTIONS};
use crate::plan::AStar;

/// Largest number of (padded) cells a bank may hold: 2^25 (400 MB of cells).
pub const MAX_BANK_CELLS: usize = 1 << 25;

/// One map of the bank (WGSL `MapInfo`, 8 words).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MapInfo {
    pub width: u32,
    pub height: u32,
    /// Index of cell (0, 0) in the bank's cells.
    pub cell_base: u32,
    /// Index of the first pair in the bank's pairs.
    pub pair_base: u32,
    pub pair_count: u32,
    /// Steps after which an episode on this map is truncated.
    pub step_limit: u32,
    /// sqrt(W^2 + H^2) in f32, computed once on the host.
    pub diagonal: f32,
    pub _pad: u32,
}

/// One cell (WGSL `Cell`, 3 words).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Cell {
    /// The 8 ray lengths in action order, 4 bits each: bits 4a..4a+4 hold ray a (0 ..= R).
    /// Ray a > 0 exactly when action a is a legal move from this cell.
    pub rays: u32,
    /// Static [`AreaType`] as u32 (obstacle, critical or otherwise; the goal is per episode).
    pub area: u32,
    /// Reward for entering the cell when it is not the goal (r_obstacle, critical Gaussian or 0).
    pub reward: f32,
}

/// One reachable start/goal pair (WGSL `PairRec`, 6 words). The optimal path length is
/// `opt_cardinal + opt_diagonal * sqrt(2)`: a length of that form determines both counts, and
/// keeping the counts lets the optimality ratio of an optimal path be exactly 1.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PairRec {
    pub sx: u32,
    pub sy: u32,
    pub gx: u32,
    pub gy: u32,
    pub opt_cardinal: u32,
    pub opt_diagonal: u32,
}

/// Path cost of `cardinal` straight and `diagonal` diagonal moves, the same expression as the
/// WGSL `path_cost`.
pub fn path_cost(cardinal: u32, diagonal: u32) -> f32 {
    cardinal as f32 + diagonal as f32 * std::f32::consts::SQRT_2
}

/// Ray length of action `a` from free cell `p`: the number of times the robot could repeat
/// action `a` before a collision, capped at R = [`RAY_RANGE`]. A ray stops before the first
/// cell that is blocked or off the map; on a diagonal it also stops where the diagonal step
/// would cut a blocked corner (either of the two cardinal cells it passes is blocked), the same
/// rule as [`Grid::apply`] without corner cutting. So ray a > 0 exactly when action a is legal.
pub fn ray(grid: &Grid, p: Pos, a: usize) -> u32 {
    let mut q = p;
    let mut count = 0;
    while count < RAY_RANGE {
        match grid.apply(q, a, false) {
            Move::To(r) => {
                q = r;
                count += 1;
            }
            Move::Collision => break,
        }
    }
    count
}

/// The 8 rays of cell `p`, packed as in [`Cell::rays`].
pub fn packed_rays(grid: &Grid, p: Pos) -> u32 {
    (0..NUM_ACTIONS).map(|a| ray(grid, p, a) << (4 * a)).fold(0, |acc, r| acc | r)
}

/// Several maps with their static fields and pair tables, padded to the largest.
#[derive(Clone, Debug, PartialEq)]
pub struct MapBank {
    pub maps: Vec<MapInfo>,
    /// `[num_maps * stride * max_height]` cells.
    pub cells: Vec<Cell>,
    /// All pair tables, concatenated in map order.
    pub pairs: Vec<PairRec>,
    /// The largest width (row stride).
    pub stride: u32,
    /// The largest height.
    pub max_height: u32,
}

impl MapBank {
    /// Build the bank of `maps` (each with its table of start/goal pairs) under `cfg`'s reward
    /// constants and step limit. Errors: no map, a padded bank above [`MAX_BANK_CELLS`], an
    /// empty pair table, a pair on an obstacle, outside its map, with start = goal, or
    /// unreachable.
    pub fn new(maps: &[(&Grid, &PairTable)], cfg: &EnvConfig) -> Result<MapBank, EnvError> {
        if maps.is_empty() {
            return Err(EnvError::Bank("a map bank needs at least one map".into()));
        }
        let stride = maps.iter().map(|(g, _)| g.width()).max().unwrap();
        let max_height = maps.iter().map(|(g, _)| g.height()).max().unwrap();
        let per_map = stride * max_height;
        let total = per_map as u128 * maps.len() as u128;
        if total > MAX_BANK_CELLS as u128 {
            return Err(EnvError::Bank(format!(
                "{} maps padded to {stride}x{max_height} need {total} cells, more than the {MAX_BANK_CELLS} a bank holds; \
                 group maps of similar size into separate banks",
                maps.len()
            )));
        }
        let blocked = Cell { rays: 0, area: AreaType::Obstacle as u32, reward: cfg.reward.r_obstacle };
        let mut cells = vec![blocked; total as usize];
        let mut infos = Vec::with_capacity(maps.len());
        let mut pairs = Vec::new();
        let mut astar = AStar::new();
        for (m, (grid, table)) in maps.iter().enumerate() {
            let (w, h) = (grid.width(), grid.height());
            let base = m * per_map;
            let field = RewardField::new(grid, &cfg.reward);
            for y in 0..h {
                for x in 0..w {
                    let p = Pos::new(x as u32, y as u32);
                    let i = y * w + x;
                    cells[base + y * stride + x] = Cell {
                        rays: if grid.is_blocked(p) { 0 } else { packed_rays(grid, p) },
                        area: field.area[i] as u32,
                        reward: field.reward[i],
                    };
                }
            }
            if table.pairs.is_empty() {
                return Err(EnvError::Pairs { map: m, msg: "the start/goal pair table is empty (no reachable pair)".into() });
            }
            let pair_base = pairs.len();
            for pair in &table.pairs {
                let (s, g) = (pair.start, pair.goal);
                for (what, p) in [("start", s), ("goal", g)] {
                    if !grid.contains(p) {
                        return Err(EnvError::Pairs { map: m, msg: format!("{what} {p} is outside the {w}x{h} map") });
                    }
                    if grid.is_blocked(p) {
                        return Err(EnvError::Pairs { map: m, msg: format!("{what} {p} is on an obstacle") });
                    }
                }
                if s == g {
                    return Err(EnvError::Pairs { map: m, msg: format!("start and goal are the same cell {s}") });
                }
                let Some(path) = astar.search(grid, s, g, false).path else {
                    return Err(EnvError::Pairs { map: m, msg: format!("goal {g} is unreachable from start {s}") });
                };
                let diagonal = path.windows(2).filter(|w| w[0].x != w[1].x && w[0].y != w[1].y).count() as u32;
                let cardinal = (path.len() - 1) as u32 - diagonal;
                pairs.push(PairRec { sx: s.x, sy: s.y, gx: g.x, gy: g.y, opt_cardinal: cardinal, opt_diagonal: diagonal });
            }
            let step_limit = cfg.step_limit.unwrap_or(4 * (w + h) as u32).max(1);
            infos.push(MapInfo {
                width: w as u32,
                height: h as u32,
                cell_base: base as u32,
                pair_base: pair_base as u32,
                pair_count: table.pairs.len() as u32,
                step_limit,
                diagonal: ((w * w + h * h) as f32).sqrt(),
                _pad: 0,
            });
        }
        Ok(MapBank { maps: infos, cells, pairs, stride: stride as u32, max_height: max_height as u32 })
    }

    pub fn num_maps(&self) -> usize {
        self.maps.len()
    }

    /// The cell at (x, y) of map `m`.
    pub fn cell(&self, m: u32, x: u32, y: u32) -> &Cell {
        &self.cells[(self.maps[m as usize].cell_base + y * self.stride + x) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Preset;

    #[test]
    fn rays_count_legal_repeats_and_stop_at_cut_corners() {
        // 5x5 with one obstacle at (2,1)
        let mut g = Grid::new(5, 5);
        g.set_blocked(Pos::new(2, 1), true);
        let p = Pos::new(2, 3);
        assert_eq!(ray(&g, p, 0), 1); // N: (2,2) free, (2,1) blocked
        assert_eq!(ray(&g, p, 1), 1); // S: (2,4), then border
        assert_eq!(ray(&g, p, 2), 2); // W
        assert_eq!(ray(&g, p, 3), 2); // E
                                      // NE from (1,2) to (2,1) is blocked; NE from (1,3): (2,2) ok, then (3,1) passes (2,1): cut
        assert_eq!(ray(&g, Pos::new(1, 3), 5), 1);
        let open = Grid::new(20, 20);
        assert_eq!(ray(&open, Pos::new(0, 10), 3), RAY_RANGE); // capped
                                                               // packed rays agree with legality for every cell and action
        let cfg = EnvConfig::new(1, Preset::Clearance);
        let t = PairTable::fixed(&g, Pos::new(0, 0), Pos::new(4, 4)).unwrap();
        let bank = MapBank::new(&[(&g, &t)], &cfg).unwrap();
        for y in 0..5 {
            for x in 0..5 {
                let p = Pos::new(x, y);
                if g.is_blocked(p) {
                    continue;
                }
                let rays = bank.cell(0, x, y).rays;
                for a in 0..8 {
                    let legal = matches!(g.apply(p, a, false), Move::To(_));
                    assert_eq!((rays >> (4 * a)) & 15 > 0, legal, "{p} {a}");
                }
            }
        }
        // (0,0) -> (4,4): the straight diagonal cuts the corner at (2,1), so one detour
        let pr = bank.pairs[0];
        assert!((path_cost(pr.opt_cardinal, pr.opt_diagonal) - t.pairs[0].optimal).abs() < 1e-5);
        assert!(pr.opt_cardinal > 0);
    }
}
