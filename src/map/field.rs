//! Area types and the per-cell reward and discount fields (paper eq. 9 and 10, DESIGN section 3).
//!
//! The fields are computed once on the host and uploaded as they are, so the CPU backend and the
//! GPU kernels use identical numbers. The goal is a per-episode property (it can be drawn per
//! episode), so the static field stores `obstacle`, `critical` and `otherwise`; [`area_type`]
//! adds `goal` for a given goal cell.

use super::grid::{Grid, Pos};
use serde::{Deserialize, Serialize};

/// Area type of a cell (paper Fig. 4). The `u32` values are what the GPU buffers hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u32)]
pub enum AreaType {
    Otherwise = 0,
    Critical = 1,
    Goal = 2,
    Obstacle = 3,
}

/// Chebyshev radius of the critical zone around an obstacle cell.
pub const CRITICAL_RADIUS: i64 = 2;

/// Reward and discount constants of one preset (DESIGN section 3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardParams {
    /// Reward for entering the goal (terminal).
    pub r_goal: f32,
    /// Reward for a collision: an obstacle cell, the border, or a cut corner.
    pub r_obstacle: f32,
    /// Peak critical penalty eps (< 0) of eps * exp(-(dx^2/(2 sx^2) + dy^2/(2 sy^2))).
    pub eps: f32,
    /// sx of the critical Gaussian, in cells.
    pub sigma_x: f32,
    /// sy of the critical Gaussian, in cells.
    pub sigma_y: f32,
    /// Reward per unit of path length moved (<= 0; -1 straight, -sqrt(2) diagonal at -1).
    pub step_cost: f32,
    /// Discount when the target cell is the goal.
    pub gamma_goal: f32,
    /// Discount on a collision.
    pub gamma_obstacle: f32,
    /// Discount when the target cell is critical.
    pub gamma_critical: f32,
    /// Discount when the target cell is otherwise.
    pub gamma_otherwise: f32,
}

/// The named reward presets; the name is recorded with every result. Its spelling
/// ([`Preset::name`]: `paper-2d`, ...) is the one of the CLI, TOML configs and JSON output alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(try_from = "String", into = "&'static str")]
pub enum Preset {
    /// The paper's reward shape retuned so that its optimum reaches the goal (default).
    #[default]
    Clearance,
    /// Step cost -1 per unit length, no critical penalty, constant gamma 0.99.
    Shortest,
    /// The paper's 2-D numbers, literally (its optimum rarely reaches the goal).
    Paper2d,
    /// The paper's 3-D numbers, literally (its moving-obstacle experiment, Figs. 10-14).
    Paper3d,
    /// The `clearance` constants, meant for maps with moving obstacles (issue 14); a separate
    /// name so results on maps with movers say so.
    Dynamic,
}

impl Preset {
    pub const ALL: [Preset; 5] = [Preset::Clearance, Preset::Shortest, Preset::Paper2d, Preset::Paper3d, Preset::Dynamic];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Clearance => "clearance",
            Preset::Shortest => "shortest",
            Preset::Paper2d => "paper-2d",
            Preset::Paper3d => "paper-3d",
            Preset::Dynamic => "dynamic",
        }
    }

    pub fn from_name(s: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == s)
    }

    pub fn params(self) -> RewardParams {
        let paper_gammas = (0.9, 0.9, 0.8, 0.75);
        let base = |r_goal, r_obstacle, eps, step_cost, (gg, go, gc, gz): (f32, f32, f32, f32)| RewardParams {
            r_goal,
            r_obstacle,
            eps,
            sigma_x: 1.0,
            sigma_y: 1.0,
            step_cost,
            gamma_goal: gg,
            gamma_obstacle: go,
            gamma_critical: gc,
            gamma_otherwise: gz,
        };
        match self {
            Preset::Paper2d => base(100.0, -100.0, -100.0, 0.0, paper_gammas),
            Preset::Paper3d => base(500.0, -500.0, -50.0, 0.0, paper_gammas),
            Preset::Clearance | Preset::Dynamic => base(100.0, -100.0, -2.0, 0.0, (0.99, 0.99, 0.98, 0.97)),
            Preset::Shortest => base(100.0, -100.0, 0.0, -1.0, (0.99, 0.99, 0.99, 0.99)),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl From<Preset> for &'static str {
    fn from(p: Preset) -> Self {
        p.name()
    }
}

impl TryFrom<String> for Preset {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::from_name(s).ok_or_else(|| {
            let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
            format!("unknown preset `{s}` (expected one of: {})", names.join(", "))
        })
    }
}

impl RewardParams {
    /// Discount for entering a cell of this area type (paper eq. 10).
    pub fn gamma(&self, area: AreaType) -> f32 {
        match area {
            AreaType::Goal => self.gamma_goal,
            AreaType::Obstacle => self.gamma_obstacle,
            AreaType::Critical => self.gamma_critical,
            AreaType::Otherwise => self.gamma_otherwise,
        }
    }
}

/// The critical reward of a free cell at offset (`dx`, `dy`) from one obstacle cell (static or a
/// mover), within Chebyshev distance [`CRITICAL_RADIUS`]: eps * exp(-(dx^2/(2 sx^2) + dy^2/(2
/// sy^2))), in f64 and then rounded to f32. With eps <= 0 (every preset) the cell's critical
/// reward is the smallest of these over its obstacle cells, the one with the largest penalty.
pub fn critical_reward(params: &RewardParams, dx: i64, dy: i64) -> f32 {
    let sx = params.sigma_x as f64;
    let sy = params.sigma_y as f64;
    let g = (-((dx * dx) as f64 / (2.0 * sx * sx) + (dy * dy) as f64 / (2.0 * sy * sy))).exp();
    (params.eps as f64 * g) as f32
}

/// Per-cell static area type and reward of a map, row-major `[height * width]`.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardField {
    pub width: usize,
    pub height: usize,
    /// Obstacle, critical or otherwise (never goal: see [`area_type`]).
    pub area: Vec<AreaType>,
    /// Reward for entering the cell when it is not the goal: r_obstacle, the critical
    /// Gaussian, or 0. The step cost is added per move, not stored here.
    pub reward: Vec<f32>,
}

impl RewardField {
    /// Compute the field of `grid` under `params`. A free cell is critical when an obstacle
    /// cell lies within Chebyshev distance 2 (the border is not an obstacle here); its reward is
    /// [`critical_reward`] of the obstacle cell with the largest penalty among those.
    pub fn new(grid: &Grid, params: &RewardParams) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let mut area = vec![AreaType::Otherwise; w * h];
        let mut reward = vec![0.0f32; w * h];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let i = y as usize * w + x as usize;
                if grid.is_blocked_xy(x, y) {
                    area[i] = AreaType::Obstacle;
                    reward[i] = params.r_obstacle;
                    continue;
                }
                // the largest penalty = the nearest obstacle in the Gaussian's metric
                let mut best: Option<f32> = None;
                for dy in -CRITICAL_RADIUS..=CRITICAL_RADIUS {
                    for dx in -CRITICAL_RADIUS..=CRITICAL_RADIUS {
                        let (ox, oy) = (x + dx, y + dy);
                        if (dx, dy) != (0, 0) && grid.in_bounds(ox, oy) && grid.is_blocked_xy(ox, oy) {
                            let r = critical_reward(params, dx, dy);
                            best = Some(best.map_or(r, |b: f32| b.min(r)));
                        }
                    }
                }
                if let Some(r) = best {
                    area[i] = AreaType::Critical;
                    reward[i] = r;
                }
            }
        }
        RewardField { width: w, height: h, area, reward }
    }

    /// Area type of cell `p` when the episode's goal is `goal`.
    pub fn area_at(&self, p: Pos, goal: Pos) -> AreaType {
        area_type(self.area[p.y as usize * self.width + p.x as usize], p, goal)
    }

    /// Reward for entering free cell `p` (goal or not), excluding the step cost.
    pub fn reward_at(&self, p: Pos, goal: Pos, params: &RewardParams) -> f32 {
        if p == goal {
            params.r_goal
        } else {
            self.reward[p.y as usize * self.width + p.x as usize]
        }
    }
}

/// The area type with the goal applied: the goal cell is `goal` whatever its static type.
pub fn area_type(static_area: AreaType, p: Pos, goal: Pos) -> AreaType {
    if p == goal {
        AreaType::Goal
    } else {
        static_area
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f64) -> bool {
        (a as f64 - b).abs() < 1e-4
    }

    #[test]
    fn critical_reward_numbers_of_the_paper_2d_preset() {
        let mut g = Grid::new(7, 7);
        g.set_blocked(Pos::new(3, 3), true);
        let p = Preset::Paper2d.params();
        let f = RewardField::new(&g, &p);
        let at = |x: u32, y: u32| f.reward[y as usize * 7 + x as usize];
        assert!(close(at(4, 3), -60.653066), "{}", at(4, 3)); // one cell: -100 exp(-0.5)
        assert!(close(at(4, 4), -36.787944), "{}", at(4, 4)); // diagonal: -100 exp(-1)
        assert!(close(at(5, 3), -13.533528), "{}", at(5, 3)); // two cells: -100 exp(-2)
        assert!(close(at(5, 4), -8.2085), "{}", at(5, 4)); // (2,1): -100 exp(-2.5)
        assert!(close(at(5, 5), -1.831564), "{}", at(5, 5)); // (2,2): -100 exp(-4)
        assert_eq!(at(6, 3), 0.0); // three cells: otherwise
        assert_eq!(f.area[3 * 7 + 6], AreaType::Otherwise);
        assert_eq!(f.area[3 * 7 + 5], AreaType::Critical);
        assert_eq!(f.area[3 * 7 + 3], AreaType::Obstacle);
        assert_eq!(at(3, 3), -100.0);
    }

    #[test]
    fn nearest_obstacle_gives_the_penalty_and_border_is_not_an_obstacle() {
        let mut g = Grid::new(5, 5);
        g.set_blocked(Pos::new(0, 2), true);
        g.set_blocked(Pos::new(3, 2), true);
        let p = Preset::Paper2d.params();
        let f = RewardField::new(&g, &p);
        // (2,2): obstacle (3,2) at distance 1 dominates (0,2) at distance 2
        assert!(close(f.reward[2 * 5 + 2], -60.653066));
        // a cell on the border far from obstacles is not critical
        let mut e = Grid::new(6, 6);
        e.set_blocked(Pos::new(5, 5), true);
        let fe = RewardField::new(&e, &p);
        assert_eq!(fe.area[0], AreaType::Otherwise);
    }

    #[test]
    fn gamma_by_area_type_and_goal_override() {
        let p = Preset::Paper2d.params();
        assert_eq!(p.gamma(AreaType::Goal), 0.9);
        assert_eq!(p.gamma(AreaType::Obstacle), 0.9);
        assert_eq!(p.gamma(AreaType::Critical), 0.8);
        assert_eq!(p.gamma(AreaType::Otherwise), 0.75);
        let c = Preset::Clearance.params();
        assert!(c.gamma_obstacle >= c.gamma_goal && c.gamma_goal >= c.gamma_critical && c.gamma_critical >= c.gamma_otherwise);
        assert_eq!(area_type(AreaType::Critical, Pos::new(1, 1), Pos::new(1, 1)), AreaType::Goal);
        assert_eq!("paper-2d".parse::<Preset>().unwrap(), Preset::Paper2d);
        assert!("paper".parse::<Preset>().is_err());
    }

    #[test]
    fn paper_3d_and_dynamic_presets_hold_their_constants() {
        let p3 = Preset::Paper3d.params();
        let consts = |p: RewardParams| {
            [
                p.r_goal,
                p.r_obstacle,
                p.eps,
                p.sigma_x,
                p.sigma_y,
                p.step_cost,
                p.gamma_goal,
                p.gamma_obstacle,
                p.gamma_critical,
                p.gamma_otherwise,
            ]
        };
        // the paper's section 4.2: r_goal 500, r_obstacle -500, eps -50, sx = sy = 1, gammas 0.9 0.9 0.8 0.75
        assert_eq!(consts(p3), [500.0, -500.0, -50.0, 1.0, 1.0, 0.0, 0.9, 0.9, 0.8, 0.75]);
        // `dynamic` = the `clearance` constants (DESIGN section 3)
        let d = Preset::Dynamic.params();
        assert_eq!(consts(d), [100.0, -100.0, -2.0, 1.0, 1.0, 0.0, 0.99, 0.99, 0.98, 0.97]);
        assert_eq!(d, Preset::Clearance.params());
        for (name, preset) in [("paper-3d", Preset::Paper3d), ("dynamic", Preset::Dynamic)] {
            assert_eq!(name.parse::<Preset>().unwrap(), preset);
            assert_eq!(preset.to_string(), name);
            assert_eq!(serde_json::to_string(&preset).unwrap(), format!("\"{name}\""));
        }
        let e = "dyn".parse::<Preset>().unwrap_err();
        assert_eq!(e, "unknown preset `dyn` (expected one of: clearance, shortest, paper-2d, paper-3d, dynamic)");
        // the critical Gaussian of paper-3d: -50 exp(-0.5) one cell away
        assert!(close(critical_reward(&p3, 1, 0), -30.326533), "{}", critical_reward(&p3, 1, 0));
    }
}
