//! Moving obstacles (issue 14): cells that move along a fixed path, one cell per step, and the
//! `<map>.movers` sidecar file that describes them.
//!
//! A mover's position is a pure function of (mover, t) with u32 arithmetic and no state
//! ([`Mover::position`]), so the CPU reference and the GPU kernels agree and an episode is
//! reproducible from its step counter alone. t is the step of the episode (0 at its start).
//!
//! The step rule of a path, stated once ([`path_step_ok`]): every step of a mover, from one path
//! cell to the next (and, for a loop, from the last cell back to the first), is either a move the
//! robot could make under the static rules of [`Grid::apply`] without corner cutting (one of the
//! 8 moves: Chebyshev distance 1, a diagonal only when both cardinal cells it passes are free),
//! or a pause: the same cell repeated, so the mover stays put for one step. Every path cell is a
//! free cell of the map. Movers ignore each other (two may share a cell).
//!
//! Modes, for a path of n cells p\[0..n\]:
//! - `bounce`: back and forth, p0 p1 .. p(n-1) p(n-2) .. p1, then again; period 2 (n - 1) (1 when
//!   n = 1).
//! - `loop`: cyclic, p0 p1 .. p(n-1), then p0 again; period n; p(n-1) to p0 is a step like the
//!   others (so the ends are adjacent or equal).
//!
//! The phase (0 <= phase < period) shifts the start: at step t the mover is at entry
//! `k = (t mod period + phase) mod period` of the cycle, which is path index `k` when `k < n` and
//! `period - k` otherwise (only a bounce has `k >= n`). The joint period P of a set is the least
//! common multiple of its periods; the set's positions at t and t mod P are the same. Sets whose
//! P exceeds [`MAX_PERIOD`] are refused, so tables indexed by (cell, t mod P) stay small.
//!
//! Sidecar format (`<map>.movers`, e.g. `maps/room.map.movers` beside `maps/room.map`), text, one
//! mover per line:
//!
//! ```text
//! # anything after '#' is a comment; blank lines are skipped
//! bounce phase=0 3,4 3,5 3,6
//! loop phase=2 1,1 2,1 2,2 1,2
//! ```
//!
//! A line is the mode (`bounce` or `loop`), an optional `phase=N` (default 0), then the path as
//! `X,Y` cells (x = column, y = row, (0, 0) top-left, as in MovingAI), separated by spaces or
//! tabs. Errors name the file, line and column.

use super::field::{critical_reward, AreaType, RewardParams, CRITICAL_RADIUS};
use super::movingai::{decode, write_atomic};
use super::{Grid, MapError, Move, Pos, ACTIONS, NUM_ACTIONS};
use std::path::{Path, PathBuf};

/// Largest joint period (and so largest single period) a set of movers may have.
pub const MAX_PERIOD: u32 = 4096;

/// Largest number of movers in one set.
pub const MAX_MOVERS: usize = 256;

/// How a mover walks its path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Back and forth along the path.
    Bounce,
    /// Around the path and back to its first cell.
    Loop,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Bounce => "bounce",
            Mode::Loop => "loop",
        }
    }

    pub fn from_name(s: &str) -> Option<Mode> {
        [Mode::Bounce, Mode::Loop].into_iter().find(|m| m.name() == s)
    }
}

/// What is wrong with one mover or a set of movers. `index` is the 0-based path index of the
/// cell at fault (the parser turns it into a column).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MoverError {
    #[error("empty path: a mover needs at least one cell")]
    EmptyPath,
    #[error("path cell {pos} is outside the {width}x{height} map")]
    OffMap { index: usize, pos: Pos, width: usize, height: usize },
    #[error("path cell {pos} is on an obstacle")]
    OnObstacle { index: usize, pos: Pos },
    #[error("path jumps from {from} to {to}: a mover moves at most one cell per step")]
    Jump { index: usize, from: Pos, to: Pos },
    #[error("path step {from} -> {to} cuts a blocked corner")]
    CutsCorner { index: usize, from: Pos, to: Pos },
    #[error("loop does not close: its last cell {last} is not adjacent to its first cell {first}")]
    LoopOpen { index: usize, last: Pos, first: Pos },
    #[error("loop closing step {last} -> {first} cuts a blocked corner")]
    LoopCutsCorner { index: usize, last: Pos, first: Pos },
    #[error("phase {phase} is not below the period {period} of this mover")]
    Phase { phase: u32, period: u32 },
    #[error("period {period} is above the maximum of {MAX_PERIOD}")]
    Period { period: u64 },
    #[error("joint period (lcm of the movers' periods) {period} is above the maximum of {MAX_PERIOD}")]
    JointPeriod { period: u64 },
    #[error("more than {MAX_MOVERS} movers")]
    TooMany,
}

/// The path step rule (module docs): `from` -> `to` is a pause (`from == to`) or one of the 8
/// moves of [`Grid::apply`] without corner cutting. Both cells must be free cells of `grid`.
pub fn path_step_ok(grid: &Grid, from: Pos, to: Pos) -> Result<(), StepFault> {
    if from == to {
        return Ok(());
    }
    let (dx, dy) = (to.x as i64 - from.x as i64, to.y as i64 - from.y as i64);
    if dx.abs().max(dy.abs()) > 1 {
        return Err(StepFault::Jump);
    }
    let a = (0..NUM_ACTIONS).find(|&a| (ACTIONS[a].0 as i64, ACTIONS[a].1 as i64) == (dx, dy)).expect("a unit step is an action");
    match grid.apply(from, a, false) {
        Move::To(_) => Ok(()),
        Move::Collision => Err(StepFault::CutsCorner),
    }
}

/// Why a path step breaks the rule of [`path_step_ok`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepFault {
    /// More than one cell (Chebyshev distance above 1).
    Jump,
    /// A diagonal past a blocked cardinal cell.
    CutsCorner,
}

/// One moving obstacle: a checked path, its mode and phase.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mover {
    mode: Mode,
    phase: u32,
    path: Vec<Pos>,
    period: u32,
}

/// The period of a path of `n >= 1` cells in `mode`, in u64 (so a long path cannot overflow).
fn period_of(mode: Mode, n: usize) -> u64 {
    match mode {
        Mode::Bounce => (2 * (n as u64 - 1)).max(1),
        Mode::Loop => n as u64,
    }
}

impl Mover {
    /// A mover on `grid`, checked: a non-empty path of free cells inside the map whose steps
    /// follow [`path_step_ok`], a period <= [`MAX_PERIOD`] and `phase < period`.
    pub fn new(grid: &Grid, mode: Mode, phase: u32, path: Vec<Pos>) -> Result<Mover, MoverError> {
        if path.is_empty() {
            return Err(MoverError::EmptyPath);
        }
        for (index, &pos) in path.iter().enumerate() {
            if !grid.contains(pos) {
                return Err(MoverError::OffMap { index, pos, width: grid.width(), height: grid.height() });
            }
            if grid.is_blocked(pos) {
                return Err(MoverError::OnObstacle { index, pos });
            }
            if index > 0 {
                let from = path[index - 1];
                match path_step_ok(grid, from, pos) {
                    Ok(()) => {}
                    Err(StepFault::Jump) => return Err(MoverError::Jump { index, from, to: pos }),
                    Err(StepFault::CutsCorner) => return Err(MoverError::CutsCorner { index, from, to: pos }),
                }
            }
        }
        if mode == Mode::Loop {
            let (index, last, first) = (path.len() - 1, path[path.len() - 1], path[0]);
            match path_step_ok(grid, last, first) {
                Ok(()) => {}
                Err(StepFault::Jump) => return Err(MoverError::LoopOpen { index, last, first }),
                Err(StepFault::CutsCorner) => return Err(MoverError::LoopCutsCorner { index, last, first }),
            }
        }
        let period = period_of(mode, path.len());
        if period > MAX_PERIOD as u64 {
            return Err(MoverError::Period { period });
        }
        let period = period as u32;
        if phase >= period {
            return Err(MoverError::Phase { phase, period });
        }
        Ok(Mover { mode, phase, path, period })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }
    pub fn phase(&self) -> u32 {
        self.phase
    }
    pub fn path(&self) -> &[Pos] {
        &self.path
    }
    /// Steps until the mover is back where it was: 2 (n - 1) for a bounce (1 when n = 1), n for
    /// a loop.
    pub fn period(&self) -> u32 {
        self.period
    }

    /// Where the mover is at step t: the path index is `k = (t mod period + phase) mod period`
    /// when `k < n`, else `period - k` (u32 arithmetic, no overflow: phase < period).
    pub fn position(&self, t: u32) -> Pos {
        let k = (t % self.period + self.phase) % self.period;
        let n = self.path.len() as u32;
        self.path[if k < n { k } else { self.period - k } as usize]
    }
}

/// Least common multiple in u64 (a, b >= 1).
fn lcm(a: u64, b: u64) -> u64 {
    let (mut x, mut y) = (a, b);
    while y != 0 {
        (x, y) = (y, x % y);
    }
    a / x * b
}

/// A set of movers with its joint period.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Movers {
    movers: Vec<Mover>,
    period: u32,
}

impl Default for Movers {
    fn default() -> Self {
        Movers { movers: Vec::new(), period: 1 }
    }
}

impl Movers {
    /// The set of `movers`: at most [`MAX_MOVERS`], joint period <= [`MAX_PERIOD`].
    pub fn new(movers: Vec<Mover>) -> Result<Movers, MoverError> {
        if movers.len() > MAX_MOVERS {
            return Err(MoverError::TooMany);
        }
        let mut period = 1u64;
        for m in &movers {
            period = lcm(period, m.period as u64);
            if period > MAX_PERIOD as u64 {
                return Err(MoverError::JointPeriod { period });
            }
        }
        Ok(Movers { movers, period: period as u32 })
    }

    pub fn movers(&self) -> &[Mover] {
        &self.movers
    }
    pub fn len(&self) -> usize {
        self.movers.len()
    }
    pub fn is_empty(&self) -> bool {
        self.movers.is_empty()
    }
    /// Joint period P: the lcm of the movers' periods (1 for no movers).
    pub fn period(&self) -> u32 {
        self.period
    }

    /// The movers' cells at step t, in file order, `[len]`.
    pub fn positions(&self, t: u32) -> Vec<Pos> {
        self.movers.iter().map(|m| m.position(t)).collect()
    }

    /// True when some mover is on `p` at step t.
    pub fn occupied(&self, p: Pos, t: u32) -> bool {
        self.movers.iter().any(|m| m.position(t) == p)
    }

    /// Every mover's cell at every phase: see [`Trajectories`].
    pub fn trajectories(&self) -> Trajectories {
        let cells = (0..self.period).flat_map(|t| self.positions(t)).collect();
        Trajectories { period: self.period, count: self.movers.len(), cells }
    }
}

/// The movers' cells tabulated over one joint period: `cells[(t mod P) * count + m]` is mover m's
/// cell at step t, `[period * count]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Trajectories {
    pub period: u32,
    pub count: usize,
    pub cells: Vec<Pos>,
}

impl Trajectories {
    /// The movers' cells at step t, `[count]`.
    pub fn at(&self, t: u32) -> &[Pos] {
        let k = (t % self.period) as usize * self.count;
        &self.cells[k..k + self.count]
    }
}

/// The movers' part of the reward field (issue 14: reward field = static part + movers' part,
/// computed per step). A free cell within Chebyshev distance [`CRITICAL_RADIUS`] of a mover's
/// cell at t (the mover's own cell excluded: entering it is a collision) is critical at t, with
/// [`critical_reward`] of the mover at that offset, exactly as a static obstacle cell there would
/// make it. The cell's reward at t is the largest penalty of the two parts (the smaller reward,
/// every preset has eps <= 0), so a mover that never moves gives the same numbers as a wall.
///
/// The 25 values of the Gaussian are tabulated once (`table[(dy + 2) * 5 + dx + 2]`, f32), so a
/// kernel that uploads this table computes the same bits per step.
#[derive(Clone, Debug, PartialEq)]
pub struct MoverCritical {
    pub table: [f32; 25],
}

const SPAN: i64 = 2 * CRITICAL_RADIUS + 1;

impl MoverCritical {
    pub fn new(params: &RewardParams) -> Self {
        let mut table = [0.0f32; 25];
        for dy in -CRITICAL_RADIUS..=CRITICAL_RADIUS {
            for dx in -CRITICAL_RADIUS..=CRITICAL_RADIUS {
                table[((dy + CRITICAL_RADIUS) * SPAN + dx + CRITICAL_RADIUS) as usize] = critical_reward(params, dx, dy);
            }
        }
        MoverCritical { table }
    }

    /// The movers' part at cell `q` with the movers at `cells`: the largest penalty over the
    /// movers within the critical radius (not on `q`), `None` when there is none.
    pub fn part(&self, q: Pos, cells: &[Pos]) -> Option<f32> {
        let mut best: Option<f32> = None;
        for m in cells {
            let (dx, dy) = (m.x as i64 - q.x as i64, m.y as i64 - q.y as i64);
            if (dx, dy) != (0, 0) && dx.abs() <= CRITICAL_RADIUS && dy.abs() <= CRITICAL_RADIUS {
                let r = self.table[((dy + CRITICAL_RADIUS) * SPAN + dx + CRITICAL_RADIUS) as usize];
                best = Some(best.map_or(r, |b: f32| b.min(r)));
            }
        }
        best
    }

    /// Area type and reward of a non-goal free cell at t from its static field entries and the
    /// movers' part there: critical when either part is, the largest penalty of the two.
    pub fn combine(static_area: AreaType, static_reward: f32, part: Option<f32>) -> (AreaType, f32) {
        match part {
            None => (static_area, static_reward),
            Some(r) => (AreaType::Critical, if static_area == AreaType::Critical { static_reward.min(r) } else { r }),
        }
    }
}

fn parse_err(file: &str, line: usize, col: usize, msg: impl Into<String>) -> MapError {
    MapError::Parse { file: file.to_string(), line, col, msg: msg.into() }
}

/// Parse sidecar text for `grid`; `file` names the source in error messages.
pub fn parse_movers(file: &str, bytes: &[u8], grid: &Grid) -> Result<Movers, MapError> {
    let text = decode(file, bytes)?;
    let mut movers = Vec::new();
    let mut period = 1u64;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("");
        // tokens with their 1-based columns
        let mut tokens = Vec::new();
        let mut start = None;
        for (c, ch) in line.char_indices().chain([(line.len(), ' ')]) {
            match (ch.is_whitespace(), start) {
                (false, None) => start = Some(c),
                (true, Some(s)) => {
                    tokens.push((&line[s..c], line[..s].chars().count() + 1));
                    start = None;
                }
                _ => {}
            }
        }
        let Some(&(mode_tok, mode_col)) = tokens.first() else { continue };
        let mode = Mode::from_name(mode_tok)
            .ok_or_else(|| parse_err(file, line_no, mode_col, format!("unknown mode `{mode_tok}` (expected bounce or loop)")))?;
        let mut rest = &tokens[1..];
        let mut phase = 0u32;
        let mut phase_col = mode_col;
        if let Some(&(tok, col)) = rest.first() {
            if let Some(v) = tok.strip_prefix("phase=") {
                phase = v.parse().map_err(|_| parse_err(file, line_no, col, format!("phase `{v}` is not a non-negative integer")))?;
                phase_col = col;
                rest = &rest[1..];
            }
        }
        let mut path = Vec::with_capacity(rest.len());
        for &(tok, col) in rest {
            let cell = tok.split_once(',').and_then(|(x, y)| Some(Pos::new(x.parse().ok()?, y.parse().ok()?)));
            let Some(cell) = cell else {
                let hint = if tok.starts_with("phase=") { " (phase= comes right after the mode)" } else { "" };
                return Err(parse_err(file, line_no, col, format!("bad cell `{tok}`: expected X,Y with non-negative integers{hint}")));
            };
            path.push(cell);
        }
        let mover = Mover::new(grid, mode, phase, path).map_err(|e| {
            let col = match e {
                MoverError::OffMap { index, .. }
                | MoverError::OnObstacle { index, .. }
                | MoverError::Jump { index, .. }
                | MoverError::CutsCorner { index, .. }
                | MoverError::LoopOpen { index, .. }
                | MoverError::LoopCutsCorner { index, .. } => rest[index].1,
                MoverError::EmptyPath => line.trim_end().chars().count() + 1,
                MoverError::Phase { .. } => phase_col,
                _ => mode_col,
            };
            parse_err(file, line_no, col, e.to_string())
        })?;
        period = lcm(period, mover.period as u64);
        if period > MAX_PERIOD as u64 {
            return Err(parse_err(file, line_no, mode_col, MoverError::JointPeriod { period }.to_string()));
        }
        movers.push(mover);
        if movers.len() > MAX_MOVERS {
            return Err(parse_err(file, line_no, mode_col, MoverError::TooMany.to_string()));
        }
    }
    Ok(Movers { movers, period: period as u32 })
}

/// Sidecar text for a set of movers: a comment header, then one line per mover, phase always
/// written.
pub fn movers_to_string(movers: &Movers) -> String {
    let mut s = String::from("# gridnav movers: one per line, `bounce|loop phase=N X,Y X,Y ...` (README \"Moving obstacles\")\n");
    for m in movers.movers() {
        s.push_str(&format!("{} phase={}", m.mode.name(), m.phase));
        for p in &m.path {
            s.push_str(&format!(" {},{}", p.x, p.y));
        }
        s.push('\n');
    }
    s
}

/// The sidecar path of a map: the map path with `.movers` appended (`room.map` ->
/// `room.map.movers`).
pub fn sidecar_path(map_path: &Path) -> PathBuf {
    let mut s = map_path.as_os_str().to_owned();
    s.push(".movers");
    PathBuf::from(s)
}

/// Read a sidecar file for `grid`.
pub fn read_movers(path: &Path, grid: &Grid) -> Result<Movers, MapError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MapError::Io { file: file.clone(), error: e })?;
    parse_movers(&file, &bytes, grid)
}

/// Write a sidecar file atomically.
pub fn write_movers(path: &Path, movers: &Movers) -> Result<(), MapError> {
    write_atomic(path, movers_to_string(movers).as_bytes())
}

/// Read a map and its sidecar `<map>.movers` in one call: the movers are `None` when there is no
/// sidecar; any other problem (an unreadable or malformed sidecar) is an error.
pub fn movers_for(map_path: &Path) -> Result<(Grid, Option<Movers>), MapError> {
    let grid = super::read_map(map_path)?;
    let side = sidecar_path(map_path);
    match std::fs::metadata(&side) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok((grid, None)),
        _ => {
            let movers = read_movers(&side, &grid)?;
            Ok((grid, Some(movers)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{Preset, RewardField};

    fn grid_with(w: usize, h: usize, blocked: &[(u32, u32)]) -> Grid {
        let mut g = Grid::new(w, h);
        for &(x, y) in blocked {
            g.set_blocked(Pos::new(x, y), true);
        }
        g
    }

    fn cells(v: &[(u32, u32)]) -> Vec<Pos> {
        v.iter().map(|&(x, y)| Pos::new(x, y)).collect()
    }

    #[test]
    fn bounce_and_loop_positions_follow_their_cycles() {
        let g = Grid::new(6, 6);
        let b = Mover::new(&g, Mode::Bounce, 0, cells(&[(0, 0), (1, 0), (2, 0)])).unwrap();
        assert_eq!(b.period(), 4);
        let xs: Vec<u32> = (0..9).map(|t| b.position(t).x).collect();
        assert_eq!(xs, [0, 1, 2, 1, 0, 1, 2, 1, 0]);
        let b3 = Mover::new(&g, Mode::Bounce, 3, cells(&[(0, 0), (1, 0), (2, 0)])).unwrap();
        let xs: Vec<u32> = (0..5).map(|t| b3.position(t).x).collect();
        assert_eq!(xs, [1, 0, 1, 2, 1]);
        let l = Mover::new(&g, Mode::Loop, 1, cells(&[(1, 1), (2, 1), (2, 2), (1, 2)])).unwrap();
        assert_eq!(l.period(), 4);
        let ps: Vec<Pos> = (0..5).map(|t| l.position(t)).collect();
        assert_eq!(ps, cells(&[(2, 1), (2, 2), (1, 2), (1, 1), (2, 1)]));
        // one cell: period 1, stays; a pause repeats a cell
        let s = Mover::new(&g, Mode::Bounce, 0, cells(&[(4, 4)])).unwrap();
        assert_eq!((s.period(), s.position(12345)), (1, Pos::new(4, 4)));
        let p = Mover::new(&g, Mode::Loop, 0, cells(&[(3, 3), (3, 3), (4, 3)])).unwrap();
        assert_eq!((0..4).map(|t| p.position(t).x).collect::<Vec<_>>(), [3, 3, 4, 3]);
        // pure function of t, also near the top of u32
        assert_eq!(b.position(u32::MAX), b.position(u32::MAX % 4));
        let set = Movers::new(vec![b, l, p]).unwrap();
        assert_eq!(set.period(), 12);
        for t in 0..30 {
            assert_eq!(set.positions(t), set.positions(t % 12));
            assert_eq!(set.trajectories().at(t), set.positions(t).as_slice());
        }
        assert_eq!(Movers::default().period(), 1);
    }

    #[test]
    fn joint_period_above_the_cap_is_refused() {
        let g = Grid::new(40, 40);
        // loops of 32 and 31 cells... built as bounces: periods 2 (n - 1)
        let line = |y: u32, n: u32| Mover::new(&g, Mode::Bounce, 0, (0..n).map(|x| Pos::new(x, y)).collect()).unwrap();
        // periods 64 (n 33) and 66 (n 34): lcm 2112 <= 4096; adding 70 (n 36): lcm 73920
        let ok = Movers::new(vec![line(0, 33), line(1, 34)]).unwrap();
        assert_eq!(ok.period(), 2112);
        let e = Movers::new(vec![line(0, 33), line(1, 34), line(2, 36)]).unwrap_err();
        assert_eq!(e.to_string(), "joint period (lcm of the movers' periods) 73920 is above the maximum of 4096");
        let big = Grid::new(4096, 2);
        let long: Vec<Pos> = (0..2050).map(|x| Pos::new(x, 0)).collect();
        assert_eq!(Mover::new(&big, Mode::Bounce, 0, long).unwrap_err(), MoverError::Period { period: 4098 });
    }

    fn perr(text: &str, g: &Grid) -> String {
        parse_movers("m.movers", text.as_bytes(), g).unwrap_err().to_string()
    }

    #[test]
    fn sidecar_round_trip_and_comments() {
        let g = grid_with(8, 8, &[(5, 5)]);
        let text = "# two movers\n\nbounce phase=1 3,4 3,5 3,6   # down the column\n\tloop 1,1 2,1 2,2 1,2\n";
        let m = parse_movers("m.movers", text.as_bytes(), &g).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m.movers()[0].mode(), Mode::Bounce);
        assert_eq!(m.movers()[0].phase(), 1);
        assert_eq!(m.movers()[0].path(), cells(&[(3, 4), (3, 5), (3, 6)]).as_slice());
        assert_eq!((m.movers()[1].mode(), m.movers()[1].phase()), (Mode::Loop, 0));
        assert_eq!(m.period(), 4);
        let back = parse_movers("m.movers", movers_to_string(&m).as_bytes(), &g).unwrap();
        assert_eq!(back, m);
        assert!(parse_movers("m.movers", b"# nothing\n", &g).unwrap().is_empty());
    }

    #[test]
    fn sidecar_errors_name_file_line_and_column() {
        let g = grid_with(8, 8, &[(5, 5), (4, 1), (3, 2)]);
        assert_eq!(perr("bounce 1,1\nzigzag 1,1\n", &g), "m.movers:2:1: unknown mode `zigzag` (expected bounce or loop)");
        assert_eq!(perr("bounce\n", &g), "m.movers:1:7: empty path: a mover needs at least one cell");
        assert_eq!(perr("loop phase=1 # nothing\n", &g), "m.movers:1:13: empty path: a mover needs at least one cell");
        assert_eq!(perr("bounce 5,4 5,5\n", &g), "m.movers:1:12: path cell (5, 5) is on an obstacle");
        assert_eq!(perr("bounce 7,7 8,7\n", &g), "m.movers:1:12: path cell (8, 7) is outside the 8x8 map");
        assert_eq!(
            perr("bounce 1,6 3,6\n", &g),
            "m.movers:1:12: path jumps from (1, 6) to (3, 6): a mover moves at most one cell per step"
        );
        // (3,1) -> (4,2) passes (4,1) blocked and (3,2) blocked
        assert_eq!(perr("bounce 3,1 4,2\n", &g), "m.movers:1:12: path step (3, 1) -> (4, 2) cuts a blocked corner");
        assert_eq!(
            perr("loop 0,4 1,4 2,4\n", &g),
            "m.movers:1:14: loop does not close: its last cell (2, 4) is not adjacent to its first cell (0, 4)"
        );
        assert_eq!(perr("bounce phase=4 0,0 1,0 2,0\n", &g), "m.movers:1:8: phase 4 is not below the period 4 of this mover");
        assert_eq!(perr("bounce phase=-1 0,0\n", &g), "m.movers:1:8: phase `-1` is not a non-negative integer");
        assert_eq!(perr("bounce 0,0 1;0\n", &g), "m.movers:1:12: bad cell `1;0`: expected X,Y with non-negative integers");
        assert_eq!(perr("bounce 0,0 x,1\n", &g), "m.movers:1:12: bad cell `x,1`: expected X,Y with non-negative integers");
        assert!(perr("bounce 0,0 phase=1\n", &g).contains("(phase= comes right after the mode)"));
        let e = parse_movers("m.movers", b"bounce 0,0\n\xff\n", &g).unwrap_err().to_string();
        assert!(e.starts_with("m.movers:2:1: not UTF-8"), "{e}");
    }

    #[test]
    fn movers_for_reads_the_sidecar_or_none() {
        let dir = std::env::temp_dir().join(format!("gridnav-movers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let map = dir.join("room.map");
        let g = grid_with(6, 4, &[(2, 2)]);
        crate::map::write_map(&map, &g).unwrap();
        let (grid, none) = movers_for(&map).unwrap();
        assert_eq!((grid, none), (g.clone(), None));
        let set = Movers::new(vec![Mover::new(&g, Mode::Bounce, 2, cells(&[(0, 0), (1, 0), (2, 0)])).unwrap()]).unwrap();
        write_movers(&sidecar_path(&map), &set).unwrap();
        assert_eq!(sidecar_path(&map), dir.join("room.map.movers"));
        assert_eq!(movers_for(&map).unwrap().1, Some(set));
        std::fs::write(sidecar_path(&map), "bounce 2,2\n").unwrap();
        let e = movers_for(&map).unwrap_err().to_string();
        assert!(e.ends_with("room.map.movers:1:8: path cell (2, 2) is on an obstacle"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_mover_that_stays_put_is_critical_like_a_wall() {
        let p = Preset::Paper3d.params();
        let mc = MoverCritical::new(&p);
        let wall = grid_with(7, 7, &[(3, 3), (0, 6)]);
        let open = grid_with(7, 7, &[(0, 6)]);
        let fw = RewardField::new(&wall, &p);
        let fo = RewardField::new(&open, &p);
        for y in 0..7 {
            for x in 0..7 {
                let q = Pos::new(x, y);
                let i = open.index(q);
                if q == Pos::new(3, 3) || open.is_blocked(q) {
                    continue;
                }
                let (area, reward) = MoverCritical::combine(fo.area[i], fo.reward[i], mc.part(q, &[Pos::new(3, 3)]));
                assert_eq!((area, reward.to_bits()), (fw.area[i], fw.reward[i].to_bits()), "{q}");
            }
        }
        // (1, 5) is next to the static (0, 6) and two cells from the mover: the larger penalty wins
        let (_, r) = MoverCritical::combine(
            fo.area[open.index(Pos::new(1, 5))],
            fo.reward[open.index(Pos::new(1, 5))],
            mc.part(Pos::new(1, 5), &[Pos::new(3, 3)]),
        );
        assert_eq!(r, fo.reward[open.index(Pos::new(1, 5))]);
        assert_eq!(mc.part(Pos::new(6, 6), &[Pos::new(3, 3)]), None);
    }
}
