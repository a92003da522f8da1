//! The occupancy grid, the 8 moves of the paper and the move rules (DESIGN section 2).

use serde::{Deserialize, Serialize};

/// A cell coordinate: x = column, y = row, (0, 0) top-left, as in MovingAI.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Pos {
    pub x: u32,
    pub y: u32,
}

impl Pos {
    pub const fn new(x: u32, y: u32) -> Self {
        Pos { x, y }
    }
}

impl std::fmt::Display for Pos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// Number of actions.
pub const NUM_ACTIONS: usize = 8;

/// The paper's action order A = [front, back, left, right, leftfront, rightfront, leftrear,
/// rightrear] = [N, S, W, E, NW, NE, SW, SE], as (dx, dy) with N = y - 1.
pub const ACTIONS: [(i32, i32); NUM_ACTIONS] = [(0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (1, -1), (-1, 1), (1, 1)];

/// Short names of the actions, in [`ACTIONS`] order.
pub const ACTION_NAMES: [&str; NUM_ACTIONS] = ["N", "S", "W", "E", "NW", "NE", "SW", "SE"];

/// The action that moves the robot from `p` to `q`, when `q` is one of its 8 neighbours (whether
/// the move is legal on a map is [`Grid::apply`]'s question).
pub fn action_between(p: Pos, q: Pos) -> Option<usize> {
    let d = (q.x as i64 - p.x as i64, q.y as i64 - p.y as i64);
    ACTIONS.iter().position(|&(dx, dy)| (dx as i64, dy as i64) == d)
}

/// Path cost of each action: 1 cardinal, sqrt(2) diagonal.
pub const ACTION_COST: [f32; NUM_ACTIONS] =
    [1.0, 1.0, 1.0, 1.0, std::f32::consts::SQRT_2, std::f32::consts::SQRT_2, std::f32::consts::SQRT_2, std::f32::consts::SQRT_2];

/// Largest width or height accepted anywhere (maps, generator): 4096 cells.
pub const MAX_SIDE: usize = 4096;

/// What happens when the robot tries an action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Move {
    /// The robot enters this cell.
    To(Pos),
    /// The target cell is blocked, off the map, or the diagonal cuts a blocked corner.
    Collision,
}

/// A 2-D occupancy grid, row-major (`index = y * width + x`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grid {
    width: usize,
    height: usize,
    blocked: Vec<bool>,
    /// The same mask with a one-cell blocked border, `[(height + 2) * (width + 2)]`, so that
    /// planners check neighbours without bounds tests.
    padded: Vec<bool>,
}

impl Grid {
    /// An all-free grid. Panics only on a zero or oversized side (a programming error);
    /// file input is validated by the reader before it gets here.
    pub fn new(width: usize, height: usize) -> Self {
        Self::from_blocked(width, height, vec![false; width * height])
    }

    /// A grid from a row-major blocked mask of `width * height` cells.
    pub fn from_blocked(width: usize, height: usize, blocked: Vec<bool>) -> Self {
        assert_eq!(blocked.len(), width * height);
        assert!(width > 0 && height > 0 && width <= MAX_SIDE && height <= MAX_SIDE);
        let pw = width + 2;
        let mut padded = vec![true; pw * (height + 2)];
        for y in 0..height {
            padded[(y + 1) * pw + 1..(y + 1) * pw + 1 + width].copy_from_slice(&blocked[y * width..(y + 1) * width]);
        }
        Grid { width, height, blocked, padded }
    }

    /// The blocked mask with a one-cell blocked border, `[(height + 2) * (width + 2)]`; cell
    /// (x, y) is at `(y + 1) * (width + 2) + x + 1`.
    pub fn padded_mask(&self) -> &[bool] {
        &self.padded
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn len(&self) -> usize {
        self.blocked.len()
    }
    pub fn is_empty(&self) -> bool {
        self.blocked.is_empty()
    }

    /// Row-major blocked mask, `[height * width]`.
    pub fn blocked_mask(&self) -> &[bool] {
        &self.blocked
    }

    pub fn index(&self, p: Pos) -> usize {
        p.y as usize * self.width + p.x as usize
    }
    pub fn pos(&self, index: usize) -> Pos {
        Pos::new((index % self.width) as u32, (index / self.width) as u32)
    }
    pub fn in_bounds(&self, x: i64, y: i64) -> bool {
        x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height
    }
    pub fn contains(&self, p: Pos) -> bool {
        (p.x as usize) < self.width && (p.y as usize) < self.height
    }

    /// True for an obstacle cell; cells off the map count as blocked.
    pub fn is_blocked_xy(&self, x: i64, y: i64) -> bool {
        !self.in_bounds(x, y) || self.blocked[y as usize * self.width + x as usize]
    }
    pub fn is_blocked(&self, p: Pos) -> bool {
        self.is_blocked_xy(p.x as i64, p.y as i64)
    }
    pub fn is_free(&self, p: Pos) -> bool {
        !self.is_blocked(p)
    }
    pub fn set_blocked(&mut self, p: Pos, blocked: bool) {
        let i = self.index(p);
        self.blocked[i] = blocked;
        self.padded[(p.y as usize + 1) * (self.width + 2) + p.x as usize + 1] = blocked;
    }

    pub fn free_cells(&self) -> usize {
        self.blocked.iter().filter(|b| !**b).count()
    }
    /// Fraction of cells that are obstacles.
    pub fn coverage(&self) -> f64 {
        1.0 - self.free_cells() as f64 / self.len() as f64
    }

    /// Apply action `a` (index into [`ACTIONS`]) at `p`. With `corner_cutting` false (the
    /// MovingAI rule, our default) a diagonal move also needs both cardinal cells it passes free.
    pub fn apply(&self, p: Pos, a: usize, corner_cutting: bool) -> Move {
        let (dx, dy) = ACTIONS[a];
        let (x, y) = (p.x as i64, p.y as i64);
        let (nx, ny) = (x + dx as i64, y + dy as i64);
        if self.is_blocked_xy(nx, ny) {
            return Move::Collision;
        }
        if dx != 0 && dy != 0 && !corner_cutting && (self.is_blocked_xy(nx, y) || self.is_blocked_xy(x, ny)) {
            return Move::Collision;
        }
        Move::To(Pos::new(nx as u32, ny as u32))
    }

    /// Connected components of free cells under the 8-connected move rule
    /// (`corner_cutting` as in [`Grid::apply`]). Returns (label per cell, `u32::MAX` for
    /// obstacles; number of components).
    pub fn components(&self, corner_cutting: bool) -> (Vec<u32>, usize) {
        let mut label = vec![u32::MAX; self.len()];
        let mut count = 0u32;
        let mut stack = Vec::new();
        for start in 0..self.len() {
            if self.blocked[start] || label[start] != u32::MAX {
                continue;
            }
            label[start] = count;
            stack.push(start);
            while let Some(i) = stack.pop() {
                let p = self.pos(i);
                for a in 0..NUM_ACTIONS {
                    if let Move::To(q) = self.apply(p, a, corner_cutting) {
                        let j = self.index(q);
                        if label[j] == u32::MAX {
                            label[j] = count;
                            stack.push(j);
                        }
                    }
                }
            }
            count += 1;
        }
        (label, count as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_between_names_each_neighbour_and_nothing_else() {
        let p = Pos::new(5, 5);
        for (a, &(dx, dy)) in ACTIONS.iter().enumerate() {
            assert_eq!(action_between(p, Pos::new((5 + dx) as u32, (5 + dy) as u32)), Some(a));
        }
        for q in [p, Pos::new(7, 5), Pos::new(5, 3), Pos::new(3, 7)] {
            assert_eq!(action_between(p, q), None, "{q}");
        }
    }

    #[test]
    fn diagonal_between_two_blocked_cells_is_refused() {
        let mut g = Grid::new(3, 3);
        g.set_blocked(Pos::new(1, 0), true);
        g.set_blocked(Pos::new(0, 1), true);
        // NW from (1,1) passes (1,0) and (0,1): refused without corner cutting.
        assert_eq!(g.apply(Pos::new(1, 1), 4, false), Move::Collision);
        assert_eq!(g.apply(Pos::new(1, 1), 4, true), Move::To(Pos::new(0, 0)));
        // one blocked corner is enough to refuse
        g.set_blocked(Pos::new(0, 1), false);
        assert_eq!(g.apply(Pos::new(1, 1), 4, false), Move::Collision);
    }

    #[test]
    fn border_is_collision_and_action_order_is_the_papers() {
        let g = Grid::new(4, 4);
        assert_eq!(g.apply(Pos::new(0, 0), 0, false), Move::Collision); // N off the top
        assert_eq!(g.apply(Pos::new(0, 0), 2, false), Move::Collision); // W off the left
        assert_eq!(g.apply(Pos::new(3, 3), 7, false), Move::Collision); // SE off the corner
        assert_eq!(g.apply(Pos::new(1, 1), 0, false), Move::To(Pos::new(1, 0)));
        assert_eq!(g.apply(Pos::new(1, 1), 1, false), Move::To(Pos::new(1, 2)));
        assert_eq!(g.apply(Pos::new(1, 1), 2, false), Move::To(Pos::new(0, 1)));
        assert_eq!(g.apply(Pos::new(1, 1), 3, false), Move::To(Pos::new(2, 1)));
        assert_eq!(g.apply(Pos::new(1, 1), 5, false), Move::To(Pos::new(2, 0)));
        assert_eq!(g.apply(Pos::new(1, 1), 6, false), Move::To(Pos::new(0, 2)));
    }

    #[test]
    fn components_respect_corner_rule() {
        // two free cells touching only diagonally between two obstacles
        let mut g = Grid::new(2, 2);
        g.set_blocked(Pos::new(1, 0), true);
        g.set_blocked(Pos::new(0, 1), true);
        assert_eq!(g.components(false).1, 2);
        assert_eq!(g.components(true).1, 1);
    }
}
