//! The exact references among moving obstacles (issue 14) against brute force: space-time A*
//! against a layered search over (cell, t) and an exhaustive search over action sequences, value
//! iteration over (cell, t mod P) against backward induction over the actual step t. The brute
//! forces restate the collision rule and the movers' reward part on their own (the movers at t as
//! blocked cells of a copy of the map), so they check the rule as well as the search.

use gridnav::map::generate::{generate, generate_movers};
use gridnav::map::pairs::optimal_moves;
use gridnav::map::{Grid, Mode, Mover, Movers, Pos, Preset, RewardField, RewardParams, ACTIONS};
use gridnav::plan::spacetime::{self, hits_mover, SpaceTimeConfig, SpaceTimeModel, WAIT};
use gridnav::plan::value_iteration::{self, Model};
use gridnav::plan::{AStar, PlanError};
use std::collections::HashMap;

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// A grid from rows of `.` (free) and `@` (blocked).
fn grid(rows: &[&str]) -> Grid {
    let (w, h) = (rows[0].len(), rows.len());
    Grid::from_blocked(w, h, rows.iter().flat_map(|r| r.chars().map(|c| c == '@')).collect())
}

fn mover(g: &Grid, mode: Mode, phase: u32, cells: &[(u32, u32)]) -> Mover {
    Mover::new(g, mode, phase, cells.iter().map(|&(x, y)| Pos::new(x, y)).collect()).unwrap()
}

/// The rule, restated: action `a` (8 = wait) from `p` at step t, or `None` on a collision.
/// `swap_rule` false drops the swap clause (to show a case depends on it).
fn brute_step(g: &Grid, m: &Movers, p: Pos, a: usize, t: u32, swap_rule: bool) -> Option<Pos> {
    let q = if a == 8 {
        p
    } else {
        let (dx, dy) = ACTIONS[a];
        let (x, y) = (p.x as i64, p.y as i64);
        let (nx, ny) = (x + dx as i64, y + dy as i64);
        if g.is_blocked_xy(nx, ny) || (dx != 0 && dy != 0 && (g.is_blocked_xy(nx, y) || g.is_blocked_xy(x, ny))) {
            return None;
        }
        Pos::new(nx as u32, ny as u32)
    };
    for mv in m.movers() {
        let (m0, m1) = (mv.position(t), mv.position(t + 1));
        if m1 == q || (swap_rule && m0 == q && m1 == p) {
            return None;
        }
    }
    Some(q)
}

fn move_cost(a: usize, wait: f64) -> f64 {
    match a {
        8 => wait,
        0..=3 => 1.0,
        _ => SQRT2,
    }
}

/// Cheapest arrival (cost, step) by a layered search over (cell, t), t = 0..=horizon.
fn layered(g: &Grid, m: &Movers, start: Pos, goal: Pos, horizon: u32, wait: Option<f64>, swap_rule: bool) -> Option<(f64, u32)> {
    let actions = if wait.is_some() { 9 } else { 8 };
    let mut layer: HashMap<Pos, f64> = HashMap::from([(start, 0.0)]);
    let mut best: Option<(f64, u32)> = None;
    for t in 0..=horizon {
        if let Some(&c) = layer.get(&goal) {
            if best.is_none_or(|(b, _)| c < b - 1e-9) {
                best = Some((c, t));
            }
        }
        let mut next: HashMap<Pos, f64> = HashMap::new();
        for (&p, &c) in &layer {
            if p == goal {
                continue;
            }
            for a in 0..actions {
                if let Some(q) = brute_step(g, m, p, a, t, swap_rule) {
                    let e = next.entry(q).or_insert(f64::INFINITY);
                    *e = e.min(c + move_cost(a, wait.unwrap_or(0.0)));
                }
            }
        }
        layer = next;
    }
    best
}

/// Cheapest cost over every action sequence of at most `depth` actions that reaches the goal.
fn exhaustive(g: &Grid, m: &Movers, start: Pos, goal: Pos, depth: u32, wait: Option<f64>) -> Option<f64> {
    struct Search<'a> {
        g: &'a Grid,
        m: &'a Movers,
        goal: Pos,
        depth: u32,
        wait: Option<f64>,
        best: Option<f64>,
    }
    impl Search<'_> {
        fn go(&mut self, p: Pos, t: u32, cost: f64) {
            if p == self.goal {
                self.best = Some(self.best.map_or(cost, |b| b.min(cost)));
                return;
            }
            if t == self.depth {
                return;
            }
            for a in 0..if self.wait.is_some() { 9 } else { 8 } {
                if let Some(q) = brute_step(self.g, self.m, p, a, t, true) {
                    self.go(q, t + 1, cost + move_cost(a, self.wait.unwrap_or(0.0)));
                }
            }
        }
    }
    let mut s = Search { g, m, goal, depth, wait, best: None };
    s.go(start, 0, 0.0);
    s.best
}

fn st(wait: Option<f64>, horizon: u32) -> SpaceTimeConfig {
    SpaceTimeConfig { wait_cost: wait, ..SpaceTimeConfig::new(horizon) }
}

#[test]
fn the_swap_rule_in_isolation() {
    let (a, b, c) = (Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0));
    assert!(hits_mover(a, b, &[b], &[a]), "swap");
    assert!(hits_mover(a, b, &[c], &[b]), "into the mover's next cell");
    assert!(hits_mover(a, a, &[b], &[a]), "waiting while a mover arrives");
    assert!(!hits_mover(a, b, &[b], &[c]), "into the cell a mover just left");
    // crossing diagonals are not a collision
    assert!(!hits_mover(Pos::new(0, 0), Pos::new(1, 1), &[Pos::new(1, 0)], &[Pos::new(0, 1)]));
    // two movers, one at b before and another at a after: no single mover swaps
    assert!(!hits_mover(a, b, &[b, c], &[c, a]));
}

#[test]
fn a_swap_collision_forces_the_diagonal_detour() {
    // robot (0,0) -> goal (2,0); the mover goes (1,0) -> (0,0) during the first step, so E is a swap
    let g = grid(&["...", "..."]);
    let m = Movers::new(vec![mover(&g, Mode::Bounce, 0, &[(1, 0), (0, 0)])]).unwrap();
    let (start, goal) = (Pos::new(0, 0), Pos::new(2, 0));
    let p = spacetime::search(&g, &m, start, goal, &st(None, 20)).unwrap();
    assert_eq!((p.cardinal, p.diagonal, p.waits), (0, 2, 0));
    assert_eq!(p.cells, vec![start, Pos::new(1, 1), goal]);
    assert_eq!(p.length, 2.0 * SQRT2);
    let brute = layered(&g, &m, start, goal, 20, None, true).unwrap();
    assert!((brute.0 - p.cost).abs() < 1e-9 && brute.1 == p.arrival());
    assert!((exhaustive(&g, &m, start, goal, 6, None).unwrap() - p.cost).abs() < 1e-9);
    // without the swap clause the straight line would pass: the case depends on the rule
    assert_eq!(layered(&g, &m, start, goal, 20, None, false).unwrap(), (2.0, 2));
    // in a one-row corridor the swap (or waiting for the mover to arrive) leaves no way
    let c = grid(&["..."]);
    let mc = Movers::new(vec![mover(&c, Mode::Bounce, 0, &[(1, 0), (0, 0)])]).unwrap();
    for wait in [None, Some(0.0)] {
        let e = spacetime::search(&c, &mc, start, goal, &st(wait, 30)).unwrap_err();
        assert_eq!(e.to_string(), "goal (2, 0) is unreachable from start (0, 0) within 30 steps (moving obstacles)");
        assert_eq!(layered(&c, &mc, start, goal, 30, wait, true), None);
    }
}

/// A corridor (row 1) with a mover stepping in and out of it from a niche at (3, 0); a detour
/// through row 2 costs 4 + 2 sqrt 2. The mover is in the corridor at odd steps, when a robot
/// going straight would be there.
fn corridor() -> (Grid, Movers, Pos, Pos) {
    let g = grid(&["@@@.@@@", ".......", "@.....@"]);
    let m = Movers::new(vec![mover(&g, Mode::Bounce, 1, &[(3, 1), (3, 0)])]).unwrap();
    (g, m, Pos::new(0, 1), Pos::new(6, 1))
}

#[test]
fn a_mover_in_a_corridor_makes_waiting_or_a_detour_optimal() {
    let (g, m, start, goal) = corridor();
    assert_eq!(m.positions(3), vec![Pos::new(3, 1)]);
    // no wait: the detour
    let p = spacetime::search(&g, &m, start, goal, &st(None, 40)).unwrap();
    assert_eq!((p.cardinal, p.diagonal, p.waits, p.arrival()), (4, 2, 0, 6));
    // waiting one step at cost w: straight (6 + w) when w < 2 sqrt 2 - 2 = 0.83, else the detour
    for (w, want_cost, want_waits) in [(0.0, 6.0, 1), (0.5, 6.5, 1), (1.0, 4.0 + 2.0 * SQRT2, 0)] {
        let p = spacetime::search(&g, &m, start, goal, &st(Some(w), 40)).unwrap();
        assert!((p.cost - want_cost).abs() < 1e-12, "wait {w}: cost {}", p.cost);
        assert_eq!(p.waits, want_waits, "wait {w}");
        let brute = layered(&g, &m, start, goal, 40, Some(w), true).unwrap();
        assert!((brute.0 - p.cost).abs() < 1e-9, "wait {w}: brute {brute:?} vs {}", p.cost);
        assert!((exhaustive(&g, &m, start, goal, 7, Some(w)).unwrap() - p.cost).abs() < 1e-9);
        // the path is collision-free step by step under the restated rule
        for (t, (w2, &a)) in p.cells.windows(2).zip(&p.actions).enumerate() {
            assert_eq!(brute_step(&g, &m, w2[0], a, t as u32, true), Some(w2[1]));
        }
    }
    assert!((exhaustive(&g, &m, start, goal, 6, None).unwrap() - p.cost).abs() < 1e-9);
    // the horizon caps the arrival
    let e = spacetime::search(&g, &m, start, goal, &st(None, 5)).unwrap_err();
    assert_eq!(e, PlanError::UnreachableWithin { start, goal, horizon: 5 });
    // a mover on the start at step 0 is a bad query
    let e = spacetime::search(&g, &m, Pos::new(3, 0), goal, &st(None, 40)).unwrap_err();
    assert_eq!(e.to_string(), "start (3, 0) is occupied by a moving obstacle at step 0");
    assert!(spacetime::search(&g, &m, start, goal, &st(Some(-1.0), 40)).is_err());
}

#[test]
fn space_time_astar_matches_the_layered_search_on_random_maps_with_movers() {
    let mut found = 0;
    for seed in 0..8u64 {
        let gen = generate(9, 0.15, seed).unwrap();
        let m = generate_movers(&gen, 3 + seed as usize % 3, seed).unwrap();
        let g = &gen.grid;
        let free: Vec<Pos> = (0..g.len()).map(|i| g.pos(i)).filter(|&p| g.is_free(p) && !m.occupied(p, 0)).collect();
        for k in 0..6 {
            let (start, goal) = (free[(k * 7 + seed as usize) % free.len()], free[(k * 13 + 5) % free.len()]);
            for wait in [None, Some(0.5)] {
                let horizon = 24;
                let brute = layered(g, &m, start, goal, horizon, wait, true);
                match spacetime::search(g, &m, start, goal, &st(wait, horizon)) {
                    Ok(p) => {
                        let (c, t) = brute.expect("brute force finds a path too");
                        assert!((c - p.cost).abs() < 1e-9, "seed {seed} {start}->{goal} wait {wait:?}: {c} vs {}", p.cost);
                        if wait.is_none() {
                            // without waits the cost c + d sqrt 2 fixes the counts, so the step
                            assert_eq!(t, p.arrival());
                        }
                        found += 1;
                    }
                    Err(PlanError::UnreachableWithin { .. }) => assert_eq!(brute, None),
                    Err(e) => panic!("{e}"),
                }
            }
        }
    }
    assert!(found >= 60, "{found} reachable queries");
}

#[test]
fn zero_movers_give_todays_astar_and_value_iteration_numbers_exactly() {
    let none = Movers::default();
    let mut astar = AStar::new();
    for (size, cov, seed) in [(12, 0.2, 1), (16, 0.3, 4), (20, 0.1, 9)] {
        let gen = generate(size, cov, seed).unwrap();
        let g = &gen.grid;
        let moves = optimal_moves(g, gen.goal);
        let free: Vec<Pos> = (0..g.len()).map(|i| g.pos(i)).filter(|&p| g.is_free(p)).collect();
        for k in 0..10 {
            let start = free[(k * 31 + 3) % free.len()];
            match spacetime::search(g, &none, start, gen.goal, &st(None, 4 * 2 * size as u32)) {
                Ok(p) => {
                    assert_eq!(Some((p.cardinal, p.diagonal)), moves[g.index(start)], "{start}");
                    let a = astar.search(g, start, gen.goal, false).length.unwrap();
                    assert!((p.length - a).abs() < 1e-9, "{start}: {} vs A* {a}", p.length);
                }
                Err(_) => assert_eq!(moves[g.index(start)], None),
            }
        }
        for preset in [Preset::Clearance, Preset::Shortest, Preset::Paper3d] {
            for collision_ends in [true, false] {
                let st_model = SpaceTimeModel::new(g, &none, gen.goal, preset.params(), collision_ends, false);
                let st_values = spacetime::solve(&st_model).unwrap();
                let model = Model::new(g, gen.goal, preset.params(), collision_ends);
                let values = value_iteration::solve(&model);
                assert_eq!(st_values.v, values.v, "{preset} collision_ends {collision_ends}");
                assert_eq!(st_values.sweeps, values.sweeps);
            }
        }
    }
}

/// Backward induction over the actual step t from t = h (V = 0) down to 0: `V[t][cell]`. The
/// reward field at t is the static field of the map with the movers' cells at t blocked.
fn backward(g: &Grid, m: &Movers, goal: Pos, params: &RewardParams, wait: bool, h: u32) -> Vec<Vec<f64>> {
    let fields: Vec<RewardField> = (0..m.period())
        .map(|t| {
            let mut gt = g.clone();
            for p in m.positions(t) {
                gt.set_blocked(p, true);
            }
            RewardField::new(&gt, params)
        })
        .collect();
    let reach = gridnav::plan::distance_field(g, goal, false);
    let mut v = vec![vec![0.0f64; g.len()]; h as usize + 1];
    for t in (0..h).rev() {
        let f = &fields[((t + 1) % m.period()) as usize];
        for i in 0..g.len() {
            let p = g.pos(i);
            if !reach[i].is_finite() || p == goal {
                continue;
            }
            let mut best = f64::NEG_INFINITY;
            for a in 0..if wait { 9 } else { 8 } {
                let step = if a == 8 { 0.0 } else { params.step_cost as f64 * move_cost(a, 0.0) as f32 as f64 };
                let q = match brute_step(g, m, p, a, t, true) {
                    None => params.r_obstacle as f64,
                    Some(q) if q == goal => params.r_goal as f64 + step,
                    Some(q) => {
                        let j = g.index(q);
                        f.reward[j] as f64 + step + params.gamma(f.area[j]) as f64 * v[t as usize + 1][j]
                    }
                };
                best = best.max(q);
            }
            v[t as usize][i] = best;
        }
    }
    v
}

fn check_against_backward(g: &Grid, m: &Movers, goal: Pos, preset: Preset, wait: bool) {
    let params = preset.params();
    let model = SpaceTimeModel::new(g, m, goal, params, true, wait);
    let values = spacetime::solve(&model).unwrap();
    // the tail beyond the horizon is below gamma_max^h * 600 / (1 - gamma_max): < 1e-12 here
    let h = if preset == Preset::Paper3d { 500 } else { 5000 } + m.period();
    let v = backward(g, m, goal, &params, wait, h);
    for tau in 0..m.period() {
        for (i, &b) in v[tau as usize].iter().enumerate() {
            let p = g.pos(i);
            if g.is_free(p) && !m.occupied(p, tau) {
                let a = values.value(p, tau);
                // value iteration stops at a relative change of 1e-10: within 1e-10 / (1 - 0.99) of V*
                assert!((a - b).abs() <= 1e-7 * b.abs().max(1.0), "{preset} wait {wait} {p} t {tau}: VI {a} vs brute {b}");
            }
        }
    }
}

#[test]
fn value_iteration_over_phases_matches_backward_induction() {
    let (g, m, start, goal) = corridor();
    for preset in [Preset::Paper3d, Preset::Dynamic, Preset::Shortest] {
        for wait in [false, true] {
            check_against_backward(&g, &m, goal, preset, wait);
        }
    }
    // the swap map, and a random map with generated movers (bounces and loops)
    let s = grid(&["...", "..."]);
    let sm = Movers::new(vec![mover(&s, Mode::Bounce, 0, &[(1, 0), (0, 0)])]).unwrap();
    check_against_backward(&s, &sm, Pos::new(2, 0), Preset::Dynamic, false);
    let gen = generate(7, 0.1, 2).unwrap();
    let gm = generate_movers(&gen, 3, 2).unwrap();
    assert!(gm.period() > 2);
    check_against_backward(&gen.grid, &gm, gen.goal, Preset::Dynamic, true);

    // in the corridor the `dynamic` optimum with a wait waits by the niche: its rollout reaches
    // the goal and earns V*(start, 0)
    let model = SpaceTimeModel::new(&g, &m, goal, Preset::Dynamic.params(), true, true);
    let values = spacetime::solve(&model).unwrap();
    let r = values.rollout(&model, start, 100);
    assert!(r.reached_goal && !r.collided);
    let v0 = values.value(start, 0);
    assert!((v0 - r.ret).abs() <= 1e-8 * v0.abs().max(1.0), "V* {v0} vs rollout return {}", r.ret);
    // the movers' critical part is felt: V*(start, 0) is below the static optimum of the same map
    let static_v = value_iteration::solve(&Model::new(&g, goal, Preset::Dynamic.params(), true)).value(start);
    assert!(values.value(start, 0) < static_v - 1e-6, "{} vs static {static_v}", values.value(start, 0));
    assert!(r.actions.contains(&WAIT) || r.length > 6.0 + 1e-9, "waits or detours: {:?}", r.actions);
}
