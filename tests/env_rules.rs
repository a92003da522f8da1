//! The environment rules on hand-made maps (DESIGN section 2 and 3). Each scenario runs on the
//! CPU reference and on the software adapter with the same scripted actions; both must give
//! the same transitions, and the transitions must follow the rules.

use gridnav::env::{Collision, EnvConfig, EnvCpu, EnvError, EnvState, EpisodeSummary, MapBank, Transition};
use gridnav::gpu::{self, env::EnvGpu, DeviceKind};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Grid, Pos, Preset, ACTIONS};
use gridnav::plan::AStar;

const N_ACT: [&str; 8] = ["N", "S", "W", "E", "NW", "NE", "SW", "SE"];

fn act(name: &str) -> u32 {
    N_ACT.iter().position(|a| *a == name).unwrap() as u32
}

struct Run {
    ring: Vec<Transition>,
    state: EnvState,
    stats: EpisodeSummary,
}

/// Run `actions` from `start` to `goal` on `grid` (one environment) on the CPU and on the
/// software adapter; assert both agree and return the CPU's transitions.
fn run(grid: &Grid, start: Pos, goal: Pos, cfg: &EnvConfig, actions: &[u32]) -> Run {
    let table = PairTable::fixed(grid, start, goal).unwrap();
    let bank = MapBank::new(&[(grid, &table)], cfg).unwrap();
    let mut cpu = EnvCpu::new(bank.clone(), cfg).unwrap();
    let ctx = gpu::open(DeviceKind::Software).expect("software adapter (run scripts/setup.sh)");
    let g = EnvGpu::new(&ctx, &bank, cfg).unwrap();
    for &a in actions {
        cpu.actions[0] = a;
        cpu.step();
        g.write_actions(&ctx, &[a]).unwrap();
        g.run(&ctx, 1, false);
    }
    let ring: Vec<Transition> = cpu.ring[..actions.len()].to_vec();
    let gring = g.read_ring(&ctx).unwrap();
    for (i, (c, gt)) in ring.iter().zip(&gring).enumerate() {
        assert_eq!((c.action, c.terminal, c.truncated, c.step), (gt.action, gt.terminal, gt.truncated, gt.step), "step {i}");
        assert!((c.reward - gt.reward).abs() < 1e-6 && (c.gamma - gt.gamma).abs() < 1e-6, "step {i}: {c:?} vs {gt:?}");
        for k in 0..11 {
            assert!((c.obs[k] - gt.obs[k]).abs() < 1e-6 && (c.next_obs[k] - gt.next_obs[k]).abs() < 1e-6, "step {i} obs {k}");
        }
    }
    assert_eq!(g.read_state(&ctx).unwrap()[0], cpu.state[0]);
    let gs = g.stats(&ctx).unwrap();
    let stats = cpu.stats();
    assert_eq!(
        (gs.episodes, gs.successes, gs.collisions, gs.truncations),
        (stats.episodes, stats.successes, stats.collisions, stats.truncations)
    );
    assert!((gs.total.ratio_sum - stats.total.ratio_sum).abs() < 1e-6);
    Run { ring, state: cpu.state[0], stats }
}

fn cfg(preset: Preset) -> EnvConfig {
    let mut c = EnvConfig::new(1, preset);
    c.capacity = 64;
    c
}

#[test]
fn diagonal_between_two_blocked_cells_is_a_collision() {
    let mut g = Grid::new(4, 4);
    g.set_blocked(Pos::new(1, 0), true);
    g.set_blocked(Pos::new(0, 1), true);
    let c = cfg(Preset::Paper2d);
    let r = run(&g, Pos::new(1, 1), Pos::new(3, 3), &c, &[act("NW")]);
    let t = r.ring[0];
    assert_eq!((t.reward, t.gamma, t.terminal), (-100.0, 0.9, 1));
    assert_eq!(t.obs[4], 0.0, "the NW ray is 0: the move is illegal");
    assert_eq!(t.next_obs, t.obs, "a collision does not move the robot");
    assert_eq!(r.stats.collisions, 1);
    // one blocked corner is enough
    let mut g1 = Grid::new(4, 4);
    g1.set_blocked(Pos::new(1, 0), true);
    let r1 = run(&g1, Pos::new(1, 1), Pos::new(3, 3), &c, &[act("NW"), act("SE")]);
    assert_eq!(r1.ring[0].terminal, 1);
    assert_eq!(r1.ring[0].reward, -100.0);
}

#[test]
fn the_border_is_a_collision_in_every_direction() {
    let g = Grid::new(3, 3);
    let c = cfg(Preset::Clearance);
    for (start, a) in
        [((1, 0), "N"), ((1, 2), "S"), ((0, 1), "W"), ((2, 1), "E"), ((0, 0), "NW"), ((2, 0), "NE"), ((0, 2), "SW"), ((2, 2), "SE")]
    {
        let start = Pos::new(start.0, start.1);
        let goal = if start == Pos::new(1, 1) { Pos::new(0, 0) } else { Pos::new(1, 1) };
        let r = run(&g, start, goal, &c, &[act(a)]);
        assert_eq!((r.ring[0].reward, r.ring[0].terminal), (-100.0, 1), "{start} {a}");
        assert_eq!(r.ring[0].gamma, c.reward.gamma_obstacle);
    }
}

#[test]
fn collision_end_resets_and_collision_stay_keeps_the_robot() {
    let g = Grid::new(5, 5);
    let (start, goal) = (Pos::new(0, 2), Pos::new(4, 2));
    let mut c = cfg(Preset::Clearance);
    // end: terminal, then the env starts again at the start
    let r = run(&g, start, goal, &c, &[act("E"), act("W"), act("W")]);
    assert_eq!((r.ring[2].terminal, r.ring[2].reward, r.ring[2].step), (1, -100.0, 2));
    assert_eq!((r.state.x, r.state.y, r.state.step), (0, 2, 0));
    assert_eq!((r.stats.episodes, r.stats.collisions, r.stats.successes), (1, 1, 0));
    assert_eq!(r.stats.mean_length, 3.0);
    // stay: not terminal, the robot stays, the episode goes on
    c.collision = Collision::Stay;
    let r = run(&g, start, goal, &c, &[act("W"), act("W"), act("E")]);
    for t in &r.ring[..2] {
        assert_eq!((t.terminal, t.truncated, t.reward, t.gamma), (0, 0, -100.0, 0.99));
        assert_eq!(t.next_obs, t.obs);
    }
    assert_eq!((r.ring[1].step, r.ring[2].step), (1, 2));
    assert_eq!((r.state.x, r.state.y, r.state.step), (1, 2, 3));
    assert_eq!((r.stats.episodes, r.stats.collisions), (0, 2));
    assert_eq!(r.state.ret, -200.0);
}

#[test]
fn goal_gives_its_reward_and_ends_the_episode() {
    let g = Grid::new(6, 6);
    let c = cfg(Preset::Paper2d);
    let r = run(&g, Pos::new(2, 2), Pos::new(3, 3), &c, &[act("SE")]);
    let t = r.ring[0];
    assert_eq!((t.reward, t.gamma, t.terminal, t.truncated), (100.0, 0.9, 1, 0));
    // o_{t+1} is the true final observation: at the goal, relative goal position 0
    assert_eq!((t.next_obs[8], t.next_obs[9], t.next_obs[10]), (0.0, 0.0, 0.0));
    assert_eq!((r.stats.episodes, r.stats.successes, r.stats.mean_optimality_ratio), (1, 1, 1.0));
    // with a step cost the goal reward includes the cost of the move
    let s = cfg(Preset::Shortest);
    let r = run(&g, Pos::new(2, 2), Pos::new(3, 3), &s, &[act("SE")]);
    assert_eq!(r.ring[0].reward, 100.0 - std::f32::consts::SQRT_2);
}

#[test]
fn critical_rewards_and_gamma_by_area_type() {
    // paper-2d: obstacle at (3,3) of a 9x9 map
    let mut g = Grid::new(9, 9);
    g.set_blocked(Pos::new(3, 3), true);
    let c = cfg(Preset::Paper2d);
    // (5,3) -W-> (4,3): next to the obstacle; (4,3) -SE-> (5,4); (5,4) -S-> (5,5)
    let r = run(&g, Pos::new(5, 3), Pos::new(8, 8), &c, &[act("W"), act("SE"), act("S")]);
    assert!((r.ring[0].reward - -60.653066).abs() < 1e-3, "{}", r.ring[0].reward);
    assert_eq!(r.ring[0].gamma, 0.8);
    // (5,5) -NW-> (4,4): diagonal to the obstacle
    let r2 = run(&g, Pos::new(5, 5), Pos::new(8, 8), &c, &[act("NW")]);
    assert!((r2.ring[0].reward - -36.787944).abs() < 1e-3, "{}", r2.ring[0].reward);
    assert_eq!(r2.ring[0].gamma, 0.8);
    // (7,7) -E-> (8,7): otherwise (Chebyshev distance 5 from the obstacle)
    let r3 = run(&g, Pos::new(7, 7), Pos::new(8, 8), &c, &[act("E"), act("S")]);
    assert_eq!((r3.ring[0].reward, r3.ring[0].gamma), (0.0, 0.75));
    assert_eq!((r3.ring[1].reward, r3.ring[1].gamma, r3.ring[1].terminal), (100.0, 0.9, 1));
    // obstacle: (4,3) -W-> (3,3)
    let r4 = run(&g, Pos::new(4, 3), Pos::new(8, 8), &c, &[act("W")]);
    assert_eq!((r4.ring[0].reward, r4.ring[0].gamma, r4.ring[0].terminal), (-100.0, 0.9, 1));
}

#[test]
fn truncation_at_the_step_limit_is_not_terminal() {
    let g = Grid::new(6, 6);
    let mut c = cfg(Preset::Clearance);
    c.step_limit = Some(3);
    let r = run(&g, Pos::new(0, 0), Pos::new(5, 5), &c, &[act("E"), act("W"), act("E"), act("E")]);
    assert_eq!((r.ring[1].terminal, r.ring[1].truncated), (0, 0));
    assert_eq!((r.ring[2].terminal, r.ring[2].truncated, r.ring[2].step), (0, 1, 2));
    assert_eq!(r.ring[3].step, 0, "the next step begins a new episode");
    assert_eq!((r.stats.episodes, r.stats.truncations, r.stats.successes), (1, 1, 0));
    // the default step limit is 4 * (W + H)
    let bank = MapBank::new(&[(&g, &PairTable::fixed(&g, Pos::new(0, 0), Pos::new(5, 5)).unwrap())], &cfg(Preset::Clearance)).unwrap();
    assert_eq!(bank.maps[0].step_limit, 48);
}

#[test]
fn optimality_ratio_of_an_optimal_path_is_exactly_one() {
    // obstacles force a mix of straight and diagonal moves
    let mut g = Grid::new(8, 6);
    for y in 0..4 {
        g.set_blocked(Pos::new(3, y), true);
    }
    g.set_blocked(Pos::new(5, 3), true);
    let (start, goal) = (Pos::new(0, 0), Pos::new(7, 0));
    let path = AStar::new().search(&g, start, goal, false).path.unwrap();
    let actions: Vec<u32> = path
        .windows(2)
        .map(|w| {
            let d = (w[1].x as i32 - w[0].x as i32, w[1].y as i32 - w[0].y as i32);
            ACTIONS.iter().position(|a| *a == d).unwrap() as u32
        })
        .collect();
    let c = cfg(Preset::Clearance);
    let r = run(&g, start, goal, &c, &actions);
    assert_eq!(r.stats.successes, 1);
    assert_eq!(r.stats.total.ratio_sum, 1.0);
    assert_eq!(r.stats.mean_optimality_ratio, 1.0);
    // a detour (one step back and forth first) scores above 1
    let mut detour = vec![act("S"), act("N")];
    detour.extend(&actions);
    let r = run(&g, start, goal, &c, &detour);
    assert_eq!(r.stats.successes, 1);
    assert!(r.stats.mean_optimality_ratio > 1.0);
}

#[test]
fn start_goal_draws_only_give_reachable_pairs() {
    // two free regions separated by a wall: pairs must stay within one region
    let mut g = Grid::new(10, 6);
    for y in 0..6 {
        g.set_blocked(Pos::new(4, y), true);
    }
    let table = PairTable::random(&g, 40, 2, 3).unwrap();
    let mut c = EnvConfig::new(500, Preset::Clearance);
    c.seed = 77;
    let bank = MapBank::new(&[(&g, &table)], &c).unwrap();
    let mut env = EnvCpu::new(bank.clone(), &c).unwrap();
    env.set_epsilon(1.0);
    let mut astar = AStar::new();
    let mut seen = std::collections::HashSet::new();
    for _ in 0..60 {
        for s in &env.state {
            if s.step == 0 {
                let (a, b) = (Pos::new(s.x, s.y), Pos::new(s.gx, s.gy));
                assert_ne!(a, b);
                assert!(astar.search(&g, a, b, false).length.is_some(), "{a} -> {b} unreachable");
                seen.insert((a, b));
            }
        }
        env.run(1, true);
    }
    assert!(seen.len() > 10, "draws cover the table: {}", seen.len());
    // a hand-made table with an unreachable pair is refused
    let bad = PairTable { pairs: vec![gridnav::map::pairs::Pair { start: Pos::new(0, 0), goal: Pos::new(9, 0), optimal: 9.0 }] };
    let err = MapBank::new(&[(&g, &bad)], &c).unwrap_err();
    assert!(matches!(err, EnvError::Pairs { .. }) && err.to_string().contains("unreachable"), "{err}");
}

#[test]
fn goal_features_over_a_scale_do_not_depend_on_the_map_size() {
    // offset (-3, 4), distance 5, on a 10x10 and on a 40x30 map: over the map's size the
    // features differ, over a scale of 8 cells they are -3/8, 4/8, 5/8 on both
    let (small, large) = (Grid::new(10, 10), Grid::new(40, 30));
    let (start, goal) = (Pos::new(5, 2), Pos::new(2, 6));
    let mut c = cfg(Preset::Clearance);
    let by_size = [&small, &large].map(|g| run(g, start, goal, &c, &[act("N")]).ring[0].obs);
    assert_eq!((by_size[0][8], by_size[0][9], by_size[0][10]), (-0.3, 0.4, 5.0 / 200f32.sqrt()));
    assert_eq!((by_size[1][8], by_size[1][9], by_size[1][10]), (-0.075, 4.0 / 30.0, 0.1));
    c.goal_scale = 8.0;
    for g in [&small, &large] {
        let r = run(g, start, goal, &c, &[act("N")]);
        let (o, o1) = (r.ring[0].obs, r.ring[0].next_obs);
        assert_eq!((o[8], o[9], o[10]), (-0.375, 0.5, 0.625), "{}x{}", g.width(), g.height());
        // one step north: offset (-3, 5)
        assert_eq!((o1[8], o1[9], o1[10]), (-0.375, 0.625, 34f32.sqrt() / 8.0));
    }
    // beyond the scale the offsets clip to +-1 and the distance to 1
    let r = run(&large, Pos::new(1, 1), Pos::new(30, 4), &c, &[act("E")]);
    let o = r.ring[0].obs;
    assert_eq!((o[8], o[9], o[10]), (1.0, 0.375, 1.0));
    let r = run(&large, Pos::new(30, 20), Pos::new(1, 3), &c, &[act("E")]);
    let o = r.ring[0].obs;
    assert_eq!((o[8], o[9], o[10]), (-1.0, -1.0, 1.0));
}

#[test]
fn goal_scale_and_draw_maps_are_checked() {
    let g = Grid::new(5, 5);
    let t = PairTable::fixed(&g, Pos::new(0, 0), Pos::new(4, 4)).unwrap();
    let mut c = EnvConfig::new(4, Preset::Clearance);
    let bank = MapBank::new(&[(&g, &t), (&g, &t)], &c).unwrap();
    for bad in [-1.0, f32::NAN, f32::INFINITY, 1e-40] {
        c.goal_scale = bad;
        let e = EnvCpu::new(bank.clone(), &c).err().unwrap().to_string();
        assert!(e.contains(&format!("goal_scale = {bad} must be 0 (off) or a finite number of cells > 0")), "{e}");
    }
    c.goal_scale = 0.0;
    c.draw_maps = true;
    c.map_of = Some(vec![0, 1, 1, 0]);
    let e = EnvCpu::new(bank.clone(), &c).err().unwrap().to_string();
    assert!(e.contains("draw_maps draws every episode's map: it cannot be combined with map_of"), "{e}");
    let ctx = gpu::open(DeviceKind::Software).unwrap();
    assert_eq!(EnvGpu::new(&ctx, &bank, &c).err().unwrap().to_string(), e);
}
