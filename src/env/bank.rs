//! The map bank: several maps padded to the largest, with their per-cell static fields and
//! their start/goal pair tables, in the flat layout the GPU buffers hold (DESIGN section 3).
//!
//! Cell `(x, y)` of map `m` is `cells[m.cell_base + y * stride + x]`, where `stride` is the
//! largest width and every map occupies `stride * max_height` cells; padding cells are blocked.
//! Pairs of map `m` are `pairs[m.pair_base .. m.pair_base + m.pair_count]`. With the occupancy
//! patch on (side k > 0), `occupancy` holds the patch bits of every cell at the same index
//! ([`patch_bits`]).
//!
//! Moving obstacles (issue 14, [`crate::map::movers`]): the movers of map `m` are
//! `movers[r[0] .. r[0] + r[1]]` with `r = mover_ranges[m]` (none for a map without movers), each
//! a [`MoverRec`] whose path cells are a range of `mover_cells`. The episode step t
//! ([`super::EnvState::step`]) is their clock. What the robot senses and what a step does at t
//! ([`MapBank::cell_at_step`], [`MapBank::hits_mover`], [`MapBank::occupancy_at_step`]):
//! - the rays stop before the first cell a mover occupies at t, as before a wall (a mover on the
//!   robot's own cell is not seen; the corner rule of a diagonal looks at static obstacles only);
//! - the occupancy patch marks the movers' cells at t as blocked (the robot's own cell stays free);
//! - the collision rule is [`crate::plan::spacetime::apply`]'s: a move into a mover's cell at t+1,
//!   or a swap with a mover, is a collision, besides the static rules;
//! - the reward field at t is the static part and the movers' part at t combined
//!   ([`MoverCritical`], the same table the space-time value iteration uses).
//!
//! A map without movers gives the static numbers, bit for bit.

use super::cpu::pack_pos;
use super::params::{check_patch, EnvConfig, PatchWords, PATCH_WORDS, RAY_RANGE};
use super::EnvError;
use crate::map::movers::MoverCritical;
use crate::map::pairs::PairTable;
use crate::map::{AreaType, Grid, Move, Movers, Pos, RewardField, ACTIONS, NUM_ACTIONS};
use crate::plan::spacetime::{self, SpaceTimeConfig};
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

/// One moving obstacle of the bank (WGSL `MoverRec`, 4 words): its path is
/// `mover_cells[path_base .. path_base + path_len]`, and at step t it is on path index
/// k = (t mod period + phase) mod period when k < path_len, else period - k, as
/// [`crate::map::Mover::position`] (the mode is in the period: 2 (n - 1), or 1 for one cell, for
/// a bounce; n for a loop, where k < n always).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MoverRec {
    pub path_base: u32,
    pub path_len: u32,
    pub phase: u32,
    pub period: u32,
}

/// The action whose direction is (sx, sy) (signs, not both 0), 3 bits at 3 ((sx + 1) + 3 (sy + 1)):
/// NW N NE / W - E / SW S SE = 4 0 5 / 2 - 3 / 6 1 7 (WGSL `dir_action`).
pub const DIR_ACTIONS: u32 = 0x739_8544;

/// The action index of the direction (sx, sy), each of -1, 0, 1 and not both 0.
#[inline(always)]
pub fn dir_action(sx: i32, sy: i32) -> usize {
    ((DIR_ACTIONS >> (3 * ((sx + 1) + 3 * (sy + 1)))) & 7) as usize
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

/// The local occupancy patch of side `k` (odd, 3 ..= [`MAX_PATCH`]) at cell `p` = (x, y) of
/// `grid`, as [`PATCH_WORDS`] words: with r = (k - 1) / 2, bit (j * k + i) is 1 when the cell
/// (x - r + i, y - r + j) is blocked (an obstacle or outside the map), for i, j in 0..k; bit c
/// is bit c % 32 of word c / 32 (the bits from k^2 on are 0). The robot's own cell (bit r * k + r) is free wherever a robot
/// stands; the bank stores the bits of free cells only (0 for obstacles). The network sees bit c
/// as float c of the k^2 patch floats after the 11 observation floats (0.0 or 1.0).
pub fn patch_bits(grid: &Grid, p: Pos, k: u32) -> PatchWords {
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    window_bits(p.x, p.y, k, |x, y| x < 0 || y < 0 || x >= w || y >= h || grid.is_blocked(Pos::new(x as u32, y as u32)))
}

/// The bits of the k x k window (odd k, k^2 <= 32 W) around cell (x, y) as W words: with
/// r = (k - 1) / 2, bit (j * k + i) is `cell(x - r + i, y - r + j)` for i, j in 0..k (bit c in
/// bit c % 32 of word c / 32). The one bit order of the occupancy patch ([`patch_bits`]) and
/// the visit marks ([`super::cpu::visit_marks`]).
#[inline(always)]
pub fn window_bits<const W: usize>(x: u32, y: u32, k: u32, cell: impl Fn(i64, i64) -> bool) -> [u32; W] {
    let r = (k as i64 - 1) / 2;
    let mut words = [0u32; W];
    for j in 0..k as i64 {
        for i in 0..k as i64 {
            let bit = (j * k as i64 + i) as usize;
            words[bit / 32] |= (cell(x as i64 - r + i, y as i64 - r + j) as u32) << (bit % 32);
        }
    }
    words
}

/// The padded size of a bank built by [`MapBank::with_shape`]: banks of one shape and map
/// count have the same buffer sizes, so one can replace another in a running backend
/// (`Backend::replace_bank`) while the set of maps changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BankShape {
    /// Row stride: the padded width (every map's width must fit).
    pub stride: u32,
    /// The padded height (every map's height must fit).
    pub max_height: u32,
    /// Pairs in every map's table (each map is given exactly this many).
    pub pairs_per_map: u32,
}

/// The buffer sizes of a bank: what a replacement bank must keep
/// ([`BankSize::check_replacement`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BankSize {
    pub maps: usize,
    pub stride: u32,
    pub max_height: u32,
    /// Pairs of all maps together.
    pub pairs: usize,
    /// Side of the occupancy patch the bank holds (0 = none).
    pub patch: u32,
    /// Movers of all maps together, and their path cells (0 and 0 without movers).
    pub movers: usize,
    pub mover_cells: usize,
}

impl BankSize {
    /// Ok when `new` has the same number of maps, the same padded size and the same total pair
    /// count as `self` (the bank a backend was built with), so its buffers are rewritten in place.
    pub fn check_replacement(&self, new: &BankSize) -> Result<(), EnvError> {
        if self == new {
            return Ok(());
        }
        let show = |b: &BankSize| {
            let patch = if b.patch > 0 { format!(" and a {0}x{0} occupancy patch", b.patch) } else { String::new() };
            let movers = if b.movers > 0 { format!(" and {} movers on {} path cells", b.movers, b.mover_cells) } else { String::new() };
            format!("{} maps padded to {}x{} with {} pairs{patch}{movers}", b.maps, b.stride, b.max_height, b.pairs)
        };
        Err(EnvError::Bank(format!(
            "the replacement bank has {}, the running one {}: a replacement must keep all four \
             (build both with MapBank::with_shape and the same shape and map count), the patch and the sizes of the movers' table",
            show(new),
            show(self)
        )))
    }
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
    /// Side k of the occupancy patch ([`EnvConfig::patch`] of the config the bank was built
    /// under; 0 = off).
    pub patch: u32,
    /// `[num_maps * stride * max_height]` the [`patch_bits`] of every free cell (0 for blocked
    /// and padding cells), indexed like `cells`; empty when `patch` is 0.
    pub occupancy: Vec<PatchWords>,
    /// `[num_maps]` (first mover, count) of every map's movers in `movers` ((0, 0): none).
    pub mover_ranges: Vec<[u32; 2]>,
    /// `[total movers]` the movers of all maps, in map order and each map's file order.
    pub movers: Vec<MoverRec>,
    /// `[total path cells]` the movers' path cells, packed x | y << 16 ([`pack_pos`]).
    pub mover_cells: Vec<u32>,
    /// The movers' part of the reward field: [`MoverCritical::table`] of the bank's reward
    /// constants, `[(dy + 2) * 5 + dx + 2]` for a mover at offset (dx, dy) from the cell.
    pub mover_critical: [f32; 25],
}

/// Check that start `s` and goal `g` of a pair of map `m` are inside `grid`, free and distinct.
fn check_pair(grid: &Grid, m: usize, s: Pos, g: Pos) -> Result<(), EnvError> {
    let (w, h) = (grid.width(), grid.height());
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
    Ok(())
}

fn empty_table(m: usize) -> EnvError {
    EnvError::Pairs { map: m, msg: "the start/goal pair table is empty (no reachable pair)".into() }
}

/// Check that `count` maps padded to `stride x max_height` fit a bank.
fn check_cells(count: usize, stride: usize, max_height: usize) -> Result<usize, EnvError> {
    let total = (stride * max_height) as u128 * count as u128;
    if total > MAX_BANK_CELLS as u128 {
        return Err(EnvError::Bank(format!(
            "{count} maps padded to {stride}x{max_height} need {total} cells, more than the {MAX_BANK_CELLS} a bank holds; \
             group maps of similar size into separate banks"
        )));
    }
    Ok(total as usize)
}

impl MapBank {
    /// Build the bank of `maps` (each with its table of start/goal pairs) under `cfg`'s reward
    /// constants and step limit, padded to the largest map; the optimal move counts of every
    /// pair come from an A* search. Errors: no map, a padded bank above [`MAX_BANK_CELLS`], an
    /// empty pair table, a pair on an obstacle, outside its map, with start = goal, or
    /// unreachable.
    pub fn new(maps: &[(&Grid, &PairTable)], cfg: &EnvConfig) -> Result<MapBank, EnvError> {
        let none = Movers::default();
        let with: Vec<(&Grid, &PairTable, &Movers)> = maps.iter().map(|&(g, t)| (g, t, &none)).collect();
        Self::with_movers(&with, cfg)
    }

    /// [`MapBank::new`] with each map's movers (an empty set: none). On a map with movers the
    /// optimal move counts of every pair come from space-time A* among them
    /// ([`spacetime::search`]: the 8 moves, no wait, arrival by the map's step limit), so the
    /// env's optimality ratio is over the space-time optimum. Errors besides `new`'s: a mover
    /// cell outside its map or on an obstacle, a pair whose start is a mover's cell at step 0, a
    /// goal that space-time A* does not reach within the step limit.
    pub fn with_movers(maps: &[(&Grid, &PairTable, &Movers)], cfg: &EnvConfig) -> Result<MapBank, EnvError> {
        if maps.is_empty() {
            return Err(EnvError::Bank("a map bank needs at least one map".into()));
        }
        let stride = maps.iter().map(|(g, ..)| g.width()).max().unwrap();
        let max_height = maps.iter().map(|(g, ..)| g.height()).max().unwrap();
        check_cells(maps.len(), stride, max_height)?;
        let mut astar = AStar::new();
        let mut recs = Vec::with_capacity(maps.len());
        for (m, (grid, table, movers)) in maps.iter().enumerate() {
            if table.pairs.is_empty() {
                return Err(empty_table(m));
            }
            let limit = step_limit_of(cfg, grid);
            let mut v = Vec::with_capacity(table.pairs.len());
            for pair in &table.pairs {
                let (s, g) = (pair.start, pair.goal);
                check_pair(grid, m, s, g)?;
                let (cardinal, diagonal) = if movers.is_empty() {
                    let Some(path) = astar.search(grid, s, g, false).path else {
                        return Err(EnvError::Pairs { map: m, msg: format!("goal {g} is unreachable from start {s}") });
                    };
                    let diagonal = path.windows(2).filter(|w| w[0].x != w[1].x && w[0].y != w[1].y).count() as u32;
                    ((path.len() - 1) as u32 - diagonal, diagonal)
                } else {
                    let path = spacetime::search(grid, movers, s, g, &SpaceTimeConfig::new(limit)).map_err(|e| EnvError::Pairs {
                        map: m,
                        msg: format!("start {s}, goal {g} among the map's {} movers (step limit {limit}): {e}", movers.len()),
                    })?;
                    (path.cardinal, path.diagonal)
                };
                v.push(PairRec { sx: s.x, sy: s.y, gx: g.x, gy: g.y, opt_cardinal: cardinal, opt_diagonal: diagonal });
            }
            recs.push(v);
        }
        let with: Vec<(&Grid, &[PairRec])> = maps.iter().zip(&recs).map(|((g, ..), r)| (*g, r.as_slice())).collect();
        let movers: Vec<&Movers> = maps.iter().map(|(_, _, m)| *m).collect();
        Self::build(&with, &movers, stride, max_height, cfg)
    }

    /// [`MapBank::new`] from pairs whose optimal move counts (`opt_cardinal` straight and
    /// `opt_diagonal` diagonal moves; cost c + d sqrt 2) the caller computed, e.g. with one
    /// Dijkstra per goal; no search runs here. Padded to the largest map. Each pair is checked
    /// to be inside its map, on free cells, with start != goal, and its counts to be at least
    /// the obstacle-free lower bound (c + d >= max(|dx|, |dy|), c + 2d >= |dx| + |dy|); the
    /// counts are otherwise trusted (a wrong optimum gives wrong optimality ratios).
    pub fn with_optima(maps: &[(&Grid, &[PairRec])], cfg: &EnvConfig) -> Result<MapBank, EnvError> {
        if maps.is_empty() {
            return Err(EnvError::Bank("a map bank needs at least one map".into()));
        }
        let stride = maps.iter().map(|(g, _)| g.width()).max().unwrap();
        let max_height = maps.iter().map(|(g, _)| g.height()).max().unwrap();
        Self::build(maps, &[], stride, max_height, cfg)
    }

    /// [`MapBank::with_optima`] with a fixed `shape`: every map padded to `shape.stride x
    /// shape.max_height` and given exactly `shape.pairs_per_map` pairs (a caller with fewer
    /// distinct pairs for a map repeats some), so every bank of this shape and map count has the
    /// same buffer sizes and may replace another in a running backend. Errors: those of
    /// `with_optima`, a map larger than the shape, a pair table of another length.
    pub fn with_shape(maps: &[(&Grid, &[PairRec])], shape: BankShape, cfg: &EnvConfig) -> Result<MapBank, EnvError> {
        if maps.is_empty() {
            return Err(EnvError::Bank("a map bank needs at least one map".into()));
        }
        if shape.pairs_per_map == 0 {
            return Err(EnvError::Bank("a bank shape needs at least one pair per map".into()));
        }
        for (m, (grid, pairs)) in maps.iter().enumerate() {
            let (w, h) = (grid.width(), grid.height());
            if w > shape.stride as usize || h > shape.max_height as usize {
                return Err(EnvError::Pairs {
                    map: m,
                    msg: format!("the {w}x{h} map does not fit the bank's padded size {}x{}", shape.stride, shape.max_height),
                });
            }
            if pairs.len() != shape.pairs_per_map as usize {
                return Err(EnvError::Pairs {
                    map: m,
                    msg: format!("{} start/goal pairs given, the bank's shape has exactly {} per map", pairs.len(), shape.pairs_per_map),
                });
            }
        }
        Self::build(maps, &[], shape.stride as usize, shape.max_height as usize, cfg)
    }

    /// The bank of `maps` padded to `stride x max_height` (each map fits), with the pairs'
    /// optimal move counts given, and each map's movers (`movers` empty: none on any map).
    fn build(
        maps: &[(&Grid, &[PairRec])],
        movers: &[&Movers],
        stride: usize,
        max_height: usize,
        cfg: &EnvConfig,
    ) -> Result<MapBank, EnvError> {
        check_patch(cfg.patch).map_err(EnvError::Invalid)?;
        let (mut mover_ranges, mut mover_recs, mut mover_cells) = (Vec::with_capacity(maps.len()), Vec::new(), Vec::new());
        let per_map = stride * max_height;
        let total = check_cells(maps.len(), stride, max_height)?;
        let mut occupancy = vec![[0u32; PATCH_WORDS]; if cfg.patch > 0 { total } else { 0 }];
        let blocked = Cell { rays: 0, area: AreaType::Obstacle as u32, reward: cfg.reward.r_obstacle };
        let mut cells = vec![blocked; total];
        let mut infos = Vec::with_capacity(maps.len());
        let mut pairs = Vec::new();
        for (m, (grid, table)) in maps.iter().enumerate() {
            let (w, h) = (grid.width(), grid.height());
            let base = m * per_map;
            let field = RewardField::new(grid, &cfg.reward);
            for y in 0..h {
                for x in 0..w {
                    let p = Pos::new(x as u32, y as u32);
                    let i = y * w + x;
                    if cfg.patch > 0 && !grid.is_blocked(p) {
                        occupancy[base + y * stride + x] = patch_bits(grid, p, cfg.patch);
                    }
                    cells[base + y * stride + x] = Cell {
                        rays: if grid.is_blocked(p) { 0 } else { packed_rays(grid, p) },
                        area: field.area[i] as u32,
                        reward: field.reward[i],
                    };
                }
            }
            if table.is_empty() {
                return Err(empty_table(m));
            }
            for pr in table.iter() {
                let (s, g) = (Pos::new(pr.sx, pr.sy), Pos::new(pr.gx, pr.gy));
                check_pair(grid, m, s, g)?;
                let (dx, dy) = (s.x.abs_diff(g.x), s.y.abs_diff(g.y));
                let (c, d) = (pr.opt_cardinal as u64, pr.opt_diagonal as u64);
                if c + d < dx.max(dy) as u64 || c + 2 * d < (dx + dy) as u64 {
                    return Err(EnvError::Pairs {
                        map: m,
                        msg: format!(
                            "{c} straight and {d} diagonal moves cannot lead from {s} to {g} (at least max(|dx|, |dy|) = {} moves \
                             and c + 2d >= |dx| + |dy| = {} are needed): the optimal move counts are wrong",
                            dx.max(dy),
                            dx + dy
                        ),
                    });
                }
            }
            let set = movers.get(m).copied().filter(|s| !s.is_empty());
            mover_ranges.push([mover_recs.len() as u32, set.map_or(0, |s| s.len() as u32)]);
            for mv in set.map(|s| s.movers()).unwrap_or_default() {
                for &c in mv.path() {
                    if !grid.is_free(c) {
                        return Err(EnvError::Pairs { map: m, msg: format!("a mover's path cell {c} is not a free cell of the map") });
                    }
                }
                if let Some(pr) = table.iter().find(|pr| mv.position(0) == Pos::new(pr.sx, pr.sy)) {
                    return Err(EnvError::Pairs {
                        map: m,
                        msg: format!("start ({}, {}) is a mover's cell at step 0 (every episode starts at step 0)", pr.sx, pr.sy),
                    });
                }
                mover_recs.push(MoverRec {
                    path_base: mover_cells.len() as u32,
                    path_len: mv.path().len() as u32,
                    phase: mv.phase(),
                    period: mv.period(),
                });
                mover_cells.extend(mv.path().iter().map(|c| pack_pos(c.x, c.y)));
            }
            let pair_base = pairs.len();
            pairs.extend_from_slice(table);
            let step_limit = step_limit_of(cfg, grid);
            infos.push(MapInfo {
                width: w as u32,
                height: h as u32,
                cell_base: base as u32,
                pair_base: pair_base as u32,
                pair_count: table.len() as u32,
                step_limit,
                diagonal: ((w * w + h * h) as f32).sqrt(),
                _pad: 0,
            });
        }
        Ok(MapBank {
            maps: infos,
            cells,
            pairs,
            stride: stride as u32,
            max_height: max_height as u32,
            patch: cfg.patch,
            occupancy,
            mover_ranges,
            movers: mover_recs,
            mover_cells,
            mover_critical: MoverCritical::new(&cfg.reward).table,
        })
    }

    pub fn num_maps(&self) -> usize {
        self.maps.len()
    }

    /// The buffer sizes a replacement of this bank must keep.
    pub fn size(&self) -> BankSize {
        BankSize {
            maps: self.maps.len(),
            stride: self.stride,
            max_height: self.max_height,
            pairs: self.pairs.len(),
            patch: self.patch,
            movers: self.movers.len(),
            mover_cells: self.mover_cells.len(),
        }
    }

    /// The cell at (x, y) of map `m`.
    pub fn cell(&self, m: u32, x: u32, y: u32) -> &Cell {
        &self.cells[(self.maps[m as usize].cell_base + y * self.stride + x) as usize]
    }

    /// The patch words of a robot at (x, y) of map `m` ([`patch_bits`]; 0s when the patch is
    /// off).
    pub fn occupancy_at(&self, m: u32, x: u32, y: u32) -> PatchWords {
        if self.patch == 0 {
            return [0; PATCH_WORDS];
        }
        self.occupancy[(self.maps[m as usize].cell_base + y * self.stride + x) as usize]
    }

    /// Whether some map of the bank has movers.
    pub fn has_movers(&self) -> bool {
        !self.movers.is_empty()
    }

    /// The indices into `movers` of map `m`'s movers.
    #[inline(always)]
    pub fn movers_of(&self, m: u32) -> std::ops::Range<usize> {
        let [first, count] = self.mover_ranges[m as usize];
        first as usize..(first + count) as usize
    }

    /// The cell of mover `i` (an index into `movers`) at step t, packed ([`MoverRec`]).
    #[inline(always)]
    pub fn mover_at(&self, i: usize, t: u32) -> u32 {
        let mv = &self.movers[i];
        let k = (t % mv.period + mv.phase) % mv.period;
        self.mover_cells[(mv.path_base + if k < mv.path_len { k } else { mv.period - k }) as usize]
    }

    /// The movers' part of the collision rule ([`spacetime::hits_mover`]) on map `m`: the robot
    /// going from the packed cell `from` to `to` between steps t and t+1 collides when `to` is a
    /// mover's cell at t+1 or a mover goes `to` -> `from`.
    #[inline(always)]
    pub fn hits_mover(&self, m: u32, from: u32, to: u32, t: u32) -> bool {
        self.movers_of(m).any(|i| {
            let (m0, m1) = (self.mover_at(i, t), self.mover_at(i, t.wrapping_add(1)));
            m1 == to || (m0 == to && m1 == from)
        })
    }

    /// The moves of a robot at (x, y) of map `m` at step t that are no collision, as bits
    /// (bit a: action a): static rays not 0 ([`Cell::rays`]) and no mover hit
    /// ([`MapBank::hits_mover`]). Without movers: the bits of the rays that are not 0.
    pub fn free_moves(&self, m: u32, x: u32, y: u32, t: u32) -> u32 {
        let rays = self.cell(m, x, y).rays;
        let mut free = 0;
        for (a, &(dx, dy)) in ACTIONS.iter().enumerate() {
            if (rays >> (4 * a)) & 15 != 0 {
                let to = pack_pos((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                free |= (!self.hits_mover(m, pack_pos(x, y), to, t) as u32) << a;
            }
        }
        free
    }

    /// The cell (x, y) of map `m` as the robot senses it at step t: its rays cut before the first
    /// mover cell at t on each ray (a mover at distance d leaves at most d - 1), its area and
    /// reward the static part and the movers' part at t combined ([`MoverCritical::combine`] with
    /// the bank's `mover_critical`; obstacle cells keep theirs). Without movers: the cell itself.
    #[inline(always)]
    pub fn cell_at_step(&self, m: u32, x: u32, y: u32, t: u32) -> Cell {
        let mut c = *self.cell(m, x, y);
        let (mut part, r) = (None::<f32>, crate::map::field::CRITICAL_RADIUS as i32);
        for i in self.movers_of(m) {
            let q = self.mover_at(i, t);
            let (dx, dy) = ((q & 0xFFFF) as i32 - x as i32, (q >> 16) as i32 - y as i32);
            let (ax, ay) = (dx.abs(), dy.abs());
            if (dx, dy) == (0, 0) {
                continue;
            }
            if ax <= r && ay <= r {
                let v = self.mover_critical[((dy + r) * (2 * r + 1) + dx + r) as usize];
                part = Some(part.map_or(v, |b| b.min(v)));
            }
            if ax == 0 || ay == 0 || ax == ay {
                let a = dir_action(dx.signum(), dy.signum());
                let cut = (ax.max(ay) - 1) as u32;
                if cut < (c.rays >> (4 * a)) & 15 {
                    c.rays = (c.rays & !(15 << (4 * a))) | (cut << (4 * a));
                }
            }
        }
        if let (Some(v), false) = (part, c.area == AreaType::Obstacle as u32) {
            c.reward = if c.area == AreaType::Critical as u32 { c.reward.min(v) } else { v };
            c.area = AreaType::Critical as u32;
        }
        c
    }

    /// The occupancy words of a robot at (x, y) of map `m` at step t: [`MapBank::occupancy_at`]
    /// with the movers' cells at t inside the k x k patch set as blocked, the robot's own cell
    /// left free. 0s when the patch is off.
    #[inline(always)]
    pub fn occupancy_at_step(&self, m: u32, x: u32, y: u32, t: u32) -> PatchWords {
        let mut words = self.occupancy_at(m, x, y);
        if self.patch == 0 {
            return words;
        }
        let (k, r) = (self.patch as i32, (self.patch as i32 - 1) / 2);
        for i in self.movers_of(m) {
            let q = self.mover_at(i, t);
            let (i, j) = ((q & 0xFFFF) as i32 - x as i32 + r, (q >> 16) as i32 - y as i32 + r);
            if (0..k).contains(&i) && (0..k).contains(&j) && (i, j) != (r, r) {
                let bit = (j * k + i) as usize;
                words[bit / 32] |= 1 << (bit % 32);
            }
        }
        words
    }
}

/// The step limit of episodes on `grid` under `cfg`: `cfg.step_limit`, or 4 (W + H); at least 1.
fn step_limit_of(cfg: &EnvConfig, grid: &Grid) -> u32 {
    cfg.step_limit.unwrap_or(4 * (grid.width() + grid.height()) as u32).max(1)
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

#[cfg(test)]
mod mover_tests {
    use super::*;
    use crate::env::bench::{random_grid, random_movers};
    use crate::map::movers::MoverCritical;
    use crate::map::Preset;

    /// The packed direction table names the action of every direction.
    #[test]
    fn dir_action_names_each_direction() {
        for (a, &(dx, dy)) in ACTIONS.iter().enumerate() {
            assert_eq!(dir_action(dx, dy), a, "({dx}, {dy})");
        }
    }

    /// cell_at_step, occupancy_at_step, hits_mover and free_moves restated by brute force on a
    /// copy of the grid with the movers at t as obstacles (rays, patch; the robot's own cell
    /// free) and by the rule of plan::spacetime (collisions), for every free cell and 12 steps
    /// of a 16 x 12 map with 10 movers; the reward part is MoverCritical's.
    #[test]
    fn sensed_cells_equal_a_grid_with_the_movers_as_walls() {
        let mut cfg = EnvConfig::new(1, Preset::Clearance);
        cfg.patch = 5;
        let g = random_grid(16, 12, 0.15, 3);
        let m = random_movers(&g, 10, 3);
        let table = crate::env::bench::pairs_among_movers(&g, &m, 4, 4 * 28, 3).unwrap();
        let bank = MapBank::with_movers(&[(&g, &table, &m)], &cfg).unwrap();
        let mc = MoverCritical::new(&cfg.reward);
        let field = RewardField::new(&g, &cfg.reward);
        let traj = m.trajectories();
        let (mut cut, mut hits) = (0, 0);
        for t in 0..12u32 {
            let mut walls = g.clone();
            for q in m.positions(t) {
                walls.set_blocked(q, true);
            }
            for i in 0..g.len() {
                let p = g.pos(i);
                if !g.is_free(p) {
                    continue;
                }
                // a mover on p itself is not seen: the copy keeps p free
                let mut seen = walls.clone();
                seen.set_blocked(p, false);
                let c = bank.cell_at_step(0, p.x, p.y, t);
                for (a, &(dx, dy)) in ACTIONS.iter().enumerate() {
                    // the ray among the movers: the static ray, stopped before a mover cell
                    let want = (1..=ray(&g, p, a)).take_while(|&d| {
                        !seen.is_blocked(Pos::new((p.x as i32 + dx * d as i32) as u32, (p.y as i32 + dy * d as i32) as u32))
                    });
                    assert_eq!((c.rays >> (4 * a)) & 15, want.count() as u32, "t {t} {p} ray {a}");
                }
                cut += (c.rays != bank.cell(0, p.x, p.y).rays) as usize;
                let (area, reward) = MoverCritical::combine(field.area[i], field.reward[i], mc.part(p, traj.at(t)));
                assert_eq!((c.area, c.reward.to_bits()), (area as u32, reward.to_bits()), "t {t} {p}");
                assert_eq!(bank.occupancy_at_step(0, p.x, p.y, t), patch_bits(&seen, p, 5), "t {t} {p} patch");
                let free = bank.free_moves(0, p.x, p.y, t);
                for a in 0..NUM_ACTIONS {
                    let ok = matches!(spacetime::apply(&g, &traj, p, a, t, false), Move::To(_));
                    assert_eq!(free >> a & 1 == 1, ok, "t {t} {p} action {a}");
                    hits += (!ok && matches!(g.apply(p, a, false), Move::To(_))) as usize;
                }
            }
        }
        assert!(cut > 50 && hits > 50, "{cut} cells with cut rays, {hits} mover collisions");
    }
}

#[cfg(test)]
mod shape_tests {
    use super::*;
    use crate::env::bench::random_grid;
    use crate::map::Preset;

    fn err(r: Result<MapBank, EnvError>) -> String {
        r.unwrap_err().to_string()
    }

    /// with_optima given the A* optima of `new` builds the same bank; with_shape pads to the
    /// shape and checks the pair count; both reject bad pairs and impossible optima; banks of
    /// one shape and map count are replaceable, others are named in the error.
    #[test]
    fn banks_from_given_optima_and_fixed_shapes() {
        let cfg = EnvConfig::new(1, Preset::Clearance);
        let (g1, g2) = (random_grid(12, 7, 0.2, 1), random_grid(9, 10, 0.2, 2));
        let (t1, t2) = (PairTable::random(&g1, 20, 2, 1).unwrap(), PairTable::random(&g2, 20, 2, 2).unwrap());
        let by_astar = MapBank::new(&[(&g1, &t1), (&g2, &t2)], &cfg).unwrap();
        let m = &by_astar.maps;
        let p1 = by_astar.pairs[..m[0].pair_count as usize].to_vec();
        let p2 = by_astar.pairs[m[1].pair_base as usize..].to_vec();
        let given = MapBank::with_optima(&[(&g1, &p1), (&g2, &p2)], &cfg).unwrap();
        assert_eq!(given, by_astar);
        assert_eq!((given.stride, given.max_height), (12, 10));

        // fixed shape: 16x16, 8 pairs per map
        let shape = BankShape { stride: 16, max_height: 16, pairs_per_map: 8 };
        let a = MapBank::with_shape(&[(&g1, &p1[..8]), (&g2, &p2[..8])], shape, &cfg).unwrap();
        assert_eq!((a.stride, a.max_height, a.cells.len(), a.pairs.len()), (16, 16, 2 * 256, 16));
        assert_eq!((a.maps[1].cell_base, a.maps[1].pair_base, a.maps[1].width, a.maps[1].height), (256, 8, 9, 10));
        assert_eq!(*a.cell(1, 3, 4), *by_astar.cell(1, 3, 4));
        assert_eq!(a.cell(0, 12, 0).rays, 0, "padding is blocked");
        // the same shape with the maps swapped: replaceable
        let b = MapBank::with_shape(&[(&g2, &p2[8..16]), (&g1, &p1[8..16])], shape, &cfg).unwrap();
        a.size().check_replacement(&b.size()).unwrap();
        let e = a.size().check_replacement(&by_astar.size()).unwrap_err().to_string();
        assert!(
            e.contains("has 2 maps padded to 12x10 with ") && e.contains("the running one 2 maps padded to 16x16 with 16 pairs"),
            "{e}"
        );

        let e = err(MapBank::with_shape(&[(&g1, &p1[..7]), (&g2, &p2[..8])], shape, &cfg));
        assert!(e.contains("map 0: 7 start/goal pairs given, the bank's shape has exactly 8 per map"), "{e}");
        let small = BankShape { stride: 10, max_height: 16, pairs_per_map: 8 };
        let e = err(MapBank::with_shape(&[(&g1, &p1[..8])], small, &cfg));
        assert!(e.contains("map 0: the 12x7 map does not fit the bank's padded size 10x16"), "{e}");
        // pairs: blocked, outside, start = goal, counts below the obstacle-free bound
        let blocked = (0..g1.len()).map(|i| g1.pos(i)).find(|p| g1.is_blocked(*p)).unwrap();
        let mut bad = p1.clone();
        bad[3].gx = blocked.x;
        bad[3].gy = blocked.y;
        assert!(err(MapBank::with_optima(&[(&g1, &bad)], &cfg)).contains(&format!("map 0: goal {blocked} is on an obstacle")));
        let mut bad = p1.clone();
        bad[0].sx = 12;
        assert!(err(MapBank::with_optima(&[(&g1, &bad)], &cfg)).contains("is outside the 12x7 map"));
        let mut bad = p1.clone();
        (bad[0].gx, bad[0].gy) = (bad[0].sx, bad[0].sy);
        assert!(err(MapBank::with_optima(&[(&g1, &bad)], &cfg)).contains("start and goal are the same cell"));
        let mut bad = p2.clone();
        bad[1].opt_cardinal = 0;
        bad[1].opt_diagonal = 0;
        let e = err(MapBank::with_optima(&[(&g1, &p1), (&g2, &bad)], &cfg));
        assert!(
            e.contains("map 1: 0 straight and 0 diagonal moves cannot lead from") && e.contains("the optimal move counts are wrong"),
            "{e}"
        );
        assert!(err(MapBank::with_optima(&[(&g1, &p1[..0])], &cfg)).contains("the start/goal pair table is empty"));
        assert!(err(MapBank::with_optima(&[], &cfg)).contains("at least one map"));
    }

    /// The occupancy patch of every cell of a bank of 3 maps of different sizes padded to 16x16
    /// (k = 3, 5, 7, 9, 11) equals a reading of the grid through a padded copy (borders and the bank's
    /// padding are blocked); obstacle and padding cells hold 0; a hand-checked corner; the bank
    /// refuses a bad k and a replacement with another patch.
    #[test]
    fn patch_bits_read_the_grid_on_a_bank_of_mixed_sizes() {
        let grids = [random_grid(16, 16, 0.25, 4), random_grid(7, 12, 0.3, 5), random_grid(13, 5, 0.2, 6)];
        let tables: Vec<PairTable> = grids.iter().map(|g| PairTable::random(g, 8, 2, 1).unwrap()).collect();
        let maps: Vec<(&Grid, &PairTable)> = grids.iter().zip(&tables).collect();
        let mut cfg = EnvConfig::new(1, Preset::Clearance);
        let off = MapBank::new(&maps, &cfg).unwrap();
        assert!(off.patch == 0 && off.occupancy.is_empty() && off.occupancy_at(1, 3, 3) == [0; PATCH_WORDS]);
        for k in [3u32, 5, 7, 9, 11] {
            cfg.patch = k;
            let bank = MapBank::new(&maps, &cfg).unwrap();
            assert_eq!((bank.stride, bank.max_height, bank.occupancy.len()), (16, 16, 3 * 256));
            let r = ((k - 1) / 2) as i64;
            let mut blocked_bits = 0;
            for (m, g) in grids.iter().enumerate() {
                let (w, h) = (g.width() as i64, g.height() as i64);
                // the map with a border of r blocked cells, as rows of chars
                let rows: Vec<Vec<bool>> = (-r..h + r)
                    .map(|y| {
                        (-r..w + r).map(|x| x < 0 || y < 0 || x >= w || y >= h || g.is_blocked(Pos::new(x as u32, y as u32))).collect()
                    })
                    .collect();
                for y in 0..16u32 {
                    for x in 0..16u32 {
                        let got = bank.occupancy[(bank.maps[m].cell_base + y * 16 + x) as usize];
                        if (x as i64) >= w || (y as i64) >= h || g.is_blocked(Pos::new(x, y)) {
                            assert_eq!(got, [0; PATCH_WORDS], "map {m} k {k}: blocked or padding cell ({x}, {y})");
                            continue;
                        }
                        let mut want = [0u32; PATCH_WORDS];
                        for j in 0..k as usize {
                            for i in 0..k as usize {
                                if rows[y as usize + j][x as usize + i] {
                                    let c = j * k as usize + i;
                                    want[c / 32] |= 1 << (c % 32);
                                }
                            }
                        }
                        assert_eq!(got, want, "map {m} k {k}: cell ({x}, {y})");
                        assert_eq!(bank.occupancy_at(m as u32, x, y), want);
                        let own = (r * k as i64 + r) as usize;
                        assert_eq!(got[own / 32] >> (own % 32) & 1, 0, "the robot's own cell is free");
                        let bits = (k * k) as usize;
                        for (w, word) in got.iter().enumerate() {
                            let valid = bits.saturating_sub(32 * w).min(32);
                            let mask = if valid == 32 { u32::MAX } else { (1u32 << valid) - 1 };
                            assert_eq!(word & !mask, 0, "map {m} k {k}: bits beyond k^2 = {bits} in word {w}");
                        }
                        blocked_bits += got.iter().map(|w| w.count_ones()).sum::<u32>();
                    }
                }
            }
            assert!(blocked_bits > 100 * k, "k {k}: {blocked_bits} blocked bits");
        }
        // a 4x3 open map, k = 3: at (0, 0) the row above and the column left are off the map:
        // bits 0, 1, 2 (row j = 0), 3 (j = 1, i = 0), 6 (j = 2, i = 0)
        let open = Grid::new(4, 3);
        assert_eq!(patch_bits(&open, Pos::new(0, 0), 3), [0b100_1111, 0, 0, 0]);
        // at (3, 1): the column right of the map, bits 2, 5, 8
        assert_eq!(patch_bits(&open, Pos::new(3, 1), 3), [0b1_0010_0100, 0, 0, 0]);
        // k = 7 at (1, 1) of the 4x3 map: rows j = 0, 1 (y = -2, -1) and j = 5, 6 (y = 3, 4) are
        // off the map (28 bits), and in rows j = 2, 3, 4 the columns i = 0, 1 (x = -2, -1) and
        // i = 6 (x = 4): 3 x 3 more
        let w7 = patch_bits(&open, Pos::new(1, 1), 7);
        assert_eq!(w7[0].count_ones() + w7[1].count_ones(), 28 + 9);
        assert_eq!((w7[1] >> 17, w7[2], w7[3]), (0, 0, 0));
        // k = 11 at (1, 1): rows j = 0..4 (y = -4..=-1) and j = 7..11 (y = 3..=6) are off the map
        // (8 x 11 = 88 bits), and in rows j = 4..7 the columns i = 0..4 (x = -4..=-1) and
        // i = 8..11 (x = 4..=6): 3 x 7 more; bit 120 is cell (6, 6), word 3 bit 24
        let w11 = patch_bits(&open, Pos::new(1, 1), 11);
        assert_eq!(w11.iter().map(|w| w.count_ones()).sum::<u32>(), 88 + 21);
        assert_eq!((w11[3] >> 24, w11[3] >> 25), (1, 0));
        for bad in [1u32, 2, 4, 13] {
            cfg.patch = bad;
            let e = err(MapBank::new(&maps, &cfg));
            assert!(e.contains(&format!("patch = {bad} must be 0 (off) or an odd side 3 ..= 11")), "{e}");
        }
        cfg.patch = 5;
        let five = MapBank::new(&maps, &cfg).unwrap();
        let e = five.size().check_replacement(&off.size()).unwrap_err().to_string();
        assert!(e.contains("the running one 3 maps padded to 16x16 with 24 pairs and a 5x5 occupancy patch"), "{e}");
    }
}
