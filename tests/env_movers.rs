//! The environment among moving obstacles (issue 14) against the space-time references of
//! `plan::spacetime`: hand-built cases on small open maps (a swap is a collision, entering the cell
//! a mover just left is not, moving into a mover's next cell is, crossing diagonals are not, a ray
//! stops at a mover, the patch sees it, the reward field has the movers' part at t+1), each run
//! on the CPU reference and on the software adapter with the same scripted actions; and whole
//! episodes: the space-time value iteration's greedy rollout and space-time A*'s path replayed in
//! the env, with the env's return equal to the reference's.

use gridnav::env::bench::random_grid;
use gridnav::env::{unpack_pos, Collision, EnvConfig, EnvCpu, EnvState, MapBank, PatchWords, Transition, OBS_DIM, PATCH_WORDS};
use gridnav::gpu::{self, env::EnvGpu, DeviceKind};
use gridnav::map::movers::MoverCritical;
use gridnav::map::pairs::{Pair, PairTable};
use gridnav::map::{Grid, Mode, Move, Mover, Movers, Pos, Preset, RewardField};
use gridnav::plan::spacetime::{self, SpaceTimeConfig, SpaceTimeModel};

const N_ACT: [&str; 8] = ["N", "S", "W", "E", "NW", "NE", "SW", "SE"];

fn act(name: &str) -> u32 {
    N_ACT.iter().position(|a| *a == name).unwrap() as u32
}

/// A mover as (mode, phase, path cells).
type Spec<'a> = (Mode, u32, &'a [(u32, u32)]);

fn movers(g: &Grid, list: &[Spec]) -> Movers {
    Movers::new(list.iter().map(|(m, ph, c)| Mover::new(g, *m, *ph, c.iter().map(|&(x, y)| Pos::new(x, y)).collect()).unwrap()).collect())
        .unwrap()
}

struct Run {
    ring: Vec<Transition>,
    /// The state before every step, and after the last.
    states: Vec<EnvState>,
    /// The observation before every step.
    obs: Vec<[f32; OBS_DIM]>,
    /// The patch words before every step.
    occupancy: Vec<PatchWords>,
}

/// One env from `start` to `goal` on `grid` among `movers`, stepped with `actions` on the CPU and
/// on the software adapter: both agree bit for bit (ring, states, observations, occupancy).
fn run(grid: &Grid, movers: &Movers, start: Pos, goal: Pos, cfg: &EnvConfig, actions: &[u32]) -> Run {
    let table = PairTable { pairs: vec![Pair { start, goal, optimal: 0.0 }] };
    let bank = MapBank::with_movers(&[(grid, &table, movers)], cfg).unwrap();
    let mut cpu = EnvCpu::new(bank.clone(), cfg).unwrap();
    let ctx = gpu::open(DeviceKind::Software).expect("software adapter (run scripts/setup.sh)");
    let g = EnvGpu::new(&ctx, &bank, cfg).unwrap();
    let mut out = Run { ring: Vec::new(), states: vec![cpu.state[0]], obs: Vec::new(), occupancy: Vec::new() };
    for &a in actions {
        out.obs.push(cpu.obs[..OBS_DIM].try_into().unwrap());
        out.occupancy.push(cpu.occupancy[0][..PATCH_WORDS].try_into().unwrap());
        cpu.actions[0] = a;
        cpu.step();
        g.write_actions(&ctx, &[a]).unwrap();
        g.run(&ctx, 1, false);
        out.states.push(cpu.state[0]);
        assert_eq!(g.read_state(&ctx).unwrap()[0], cpu.state[0]);
        assert_eq!(g.read_obs(&ctx).unwrap(), cpu.obs);
        assert_eq!(g.read_occupancy(&ctx).unwrap(), cpu.occupancy);
    }
    out.ring = cpu.ring[..actions.len()].to_vec();
    assert_eq!(g.read_ring(&ctx).unwrap()[..actions.len()], out.ring[..], "GPU ring");
    out
}

fn cfg(collision: Collision, patch: u32) -> EnvConfig {
    let mut c = EnvConfig::new(1, Preset::Clearance);
    (c.capacity, c.collision, c.patch) = (128, collision, patch);
    c
}

/// What the space-time rule says about action `a` from `p` at step t.
fn reference(grid: &Grid, m: &Movers, p: Pos, a: u32, t: u32) -> Move {
    spacetime::apply(grid, &m.trajectories(), p, a as usize, t, false)
}

#[test]
fn a_swap_with_a_mover_is_a_collision_and_entering_a_just_vacated_cell_is_not() {
    let g = Grid::new(8, 5);
    let (p, goal) = (Pos::new(2, 2), Pos::new(7, 4));
    // swap: the mover goes (3,2) -> (2,2) while the robot goes (2,2) -> (3,2)
    let swap = movers(&g, &[(Mode::Bounce, 0, &[(3, 2), (2, 2), (1, 2)])]);
    assert_eq!(reference(&g, &swap, p, act("E"), 0), Move::Collision);
    for collision in [Collision::End, Collision::Stay] {
        let r = run(&g, &swap, p, goal, &cfg(collision, 0), &[act("E")]);
        let t = r.ring[0];
        let pr = Preset::Clearance.params();
        assert_eq!(
            (t.reward, t.gamma, t.terminal),
            (pr.r_obstacle, pr.gamma_obstacle, (collision == Collision::End) as u32),
            "{collision:?}"
        );
        assert_eq!(t.next_pos, t.pos, "a collision does not move the robot");
        assert_eq!(t.obs[3], 0.0, "the E ray at t = 0 stops at the mover next door");
    }
    // just vacated: the mover goes (3,2) -> (4,2), the robot follows into (3,2)
    let ahead = movers(&g, &[(Mode::Bounce, 0, &[(3, 2), (4, 2), (5, 2)])]);
    assert_eq!(reference(&g, &ahead, p, act("E"), 0), Move::To(Pos::new(3, 2)));
    let r = run(&g, &ahead, p, goal, &cfg(Collision::End, 0), &[act("E")]);
    assert_eq!((r.ring[0].terminal, unpack_pos(r.ring[0].next_pos)), (0, (3, 2)));
    // into the mover's next cell: the mover goes (4,2) -> (3,2)
    let coming = movers(&g, &[(Mode::Bounce, 0, &[(4, 2), (3, 2)])]);
    assert_eq!(reference(&g, &coming, p, act("E"), 0), Move::Collision);
    let r = run(&g, &coming, p, goal, &cfg(Collision::End, 0), &[act("E")]);
    assert_eq!((r.ring[0].terminal, r.ring[0].reward), (1, Preset::Clearance.params().r_obstacle));
    // crossing diagonals: robot (0,0) -> (1,1) while a mover goes (1,0) -> (0,1): no collision
    let cross = movers(&g, &[(Mode::Bounce, 0, &[(1, 0), (0, 1)])]);
    assert_eq!(reference(&g, &cross, Pos::new(0, 0), act("SE"), 0), Move::To(Pos::new(1, 1)));
    let r = run(&g, &cross, Pos::new(0, 0), goal, &cfg(Collision::End, 0), &[act("SE")]);
    assert_eq!((r.ring[0].terminal, unpack_pos(r.ring[0].next_pos)), (0, (1, 1)));
    // the same moves a step later (t = 1) differ: every step of every scripted case agrees
    for m in [&swap, &ahead, &coming, &cross] {
        for start in [p, Pos::new(0, 0), Pos::new(4, 3)] {
            if m.occupied(start, 0) {
                continue;
            }
            let script: Vec<u32> = [3, 3, 1, 5, 2, 0, 7, 4, 3, 6].to_vec();
            let r = run(&g, m, start, goal, &cfg(Collision::Stay, 0), &script);
            for (k, tr) in r.ring.iter().enumerate() {
                let s = r.states[k];
                let want = reference(&g, m, Pos::new(s.x, s.y), tr.action, s.step);
                let got = if tr.next_pos == tr.pos {
                    Move::Collision
                } else {
                    Move::To(Pos::new(unpack_pos(tr.next_pos).0, unpack_pos(tr.next_pos).1))
                };
                assert_eq!(got, want, "start {start} step {k}");
            }
        }
    }
}

#[test]
fn rays_and_the_patch_see_the_movers_at_t() {
    let g = Grid::new(10, 5);
    let (p, goal) = (Pos::new(0, 2), Pos::new(9, 0));
    // a mover walking (5,2) (4,2) (3,2) ... while the robot bumps into the border (collision =
    // stay, so it keeps its cell): the E ray is 4, then 3, then 2; o_{t+1} of the ring sees t + 1
    let m = movers(&g, &[(Mode::Bounce, 0, &[(5, 2), (4, 2), (3, 2), (2, 2)])]);
    let r = run(&g, &m, p, goal, &cfg(Collision::Stay, 5), &[act("W"), act("W"), act("W")]);
    let east: Vec<f32> = r.obs.iter().map(|o| o[3] * 8.0).collect();
    assert_eq!(east, [4.0, 3.0, 2.0], "the E ray stops before the mover");
    let next: Vec<f32> = r.ring.iter().map(|t| t.next_obs[3] * 8.0).collect();
    assert_eq!(next, [3.0, 2.0, 1.0]);
    // the diagonal NE ray from (0, 2) meets a mover at (2, 0): 1 cell
    let diag = movers(&g, &[(Mode::Bounce, 0, &[(2, 0)])]);
    let r = run(&g, &diag, p, goal, &cfg(Collision::End, 5), &[act("S")]);
    assert_eq!((r.obs[0][5] * 8.0, r.obs[0][3] * 8.0), (1.0, 8.0));
    // the static ray without the mover: 2 (the top border), and 8 (capped) to the east
    let none = Movers::default();
    let r0 = run(&g, &none, p, goal, &cfg(Collision::End, 5), &[act("S")]);
    assert_eq!((r0.obs[0][5] * 8.0, r0.obs[0][3] * 8.0), (2.0, 8.0));
    // the 5x5 patch at (0, 2): the mover at (4, 2) is outside it at t = 0; a mover two cells
    // east, at (2, 2), is bit (2 * 5 + 4) = 14; the robot's own cell stays free
    let near = movers(&g, &[(Mode::Bounce, 0, &[(2, 2), (2, 3)])]);
    let r = run(&g, &near, p, goal, &cfg(Collision::End, 5), &[act("N")]);
    let base = gridnav::env::patch_bits(&g, p, 5);
    assert_eq!(r.occupancy[0], [base[0] | 1 << 14, base[1], base[2], base[3]]);
    assert_eq!(r.occupancy[0][0] >> 12 & 1, 0, "own cell");
}

#[test]
fn the_reward_field_has_the_movers_part_at_t_plus_1() {
    let g = Grid::new(9, 7);
    let params = Preset::Clearance.params();
    let (p, goal) = (Pos::new(1, 3), Pos::new(8, 6));
    // a mover at (4,3) at t = 1: the robot entering (2,3) at t + 1 = 1 is 2 cells from it
    let m = movers(&g, &[(Mode::Bounce, 0, &[(5, 3), (4, 3), (3, 3)])]);
    let model = SpaceTimeModel::new(&g, &m, goal, params, true, false);
    let r = run(&g, &m, p, goal, &cfg(Collision::End, 0), &[act("E"), act("N"), act("N")]);
    let part = MoverCritical::new(&params).part(Pos::new(2, 3), &[Pos::new(4, 3)]).unwrap();
    assert!(part < 0.0);
    assert_eq!(r.ring[0].reward, part + params.step_cost, "static part 0 on an open map, the movers' part at t = 1");
    assert_eq!(r.ring[0].gamma, params.gamma_critical);
    for (k, tr) in r.ring.iter().enumerate() {
        let s = r.states[k];
        let want = model.step(Pos::new(s.x, s.y), tr.action as usize, s.step);
        assert!((tr.reward as f64 - want.reward).abs() < 1e-6, "step {k}: {} vs {}", tr.reward, want.reward);
        assert_eq!((tr.gamma as f64, tr.terminal == 1), (want.gamma, want.terminal), "step {k}");
    }
    // a mover that never moves is a wall for the reward: the field equals the static one with
    // an obstacle there
    let still = movers(&g, &[(Mode::Bounce, 0, &[(4, 3)])]);
    let mut wall = g.clone();
    wall.set_blocked(Pos::new(4, 3), true);
    let field = RewardField::new(&wall, &params);
    let r = run(&g, &still, Pos::new(2, 1), goal, &cfg(Collision::End, 0), &[act("S")]);
    assert_eq!(r.ring[0].reward, field.reward[wall.index(Pos::new(2, 2))] + params.step_cost);
}

/// Replay `actions` in the env (CPU and GPU) and in the reference model: every transition's
/// reward, discount and terminal flag agree, and the discounted returns are equal.
fn replay(grid: &Grid, m: &Movers, start: Pos, goal: Pos, preset: Preset, collision: Collision, actions: &[usize]) -> (Run, f64) {
    let mut c = cfg(collision, 3);
    c.preset = preset;
    c.reward = preset.params();
    let model = SpaceTimeModel::new(grid, m, goal, c.reward, collision == Collision::End, false);
    let script: Vec<u32> = actions.iter().map(|&a| a as u32).collect();
    let r = run(grid, m, start, goal, &c, &script);
    let (mut ret, mut discount, mut p) = (0.0f64, 1.0f64, start);
    for (k, tr) in r.ring.iter().enumerate() {
        let want = model.step(p, actions[k], k as u32);
        assert!((tr.reward as f64 - want.reward).abs() < 1e-4, "step {k}: reward {} vs {}", tr.reward, want.reward);
        assert_eq!((tr.gamma as f64, tr.terminal == 1), (want.gamma, want.terminal), "step {k}");
        assert_eq!(unpack_pos(tr.next_pos), (want.next.x, want.next.y), "step {k}");
        ret += discount * tr.reward as f64;
        discount *= tr.gamma as f64;
        p = want.next;
    }
    (r, ret)
}

#[test]
fn an_episode_returns_what_the_space_time_references_say() {
    let grid = random_grid(14, 12, 0.15, 9);
    let m = gridnav::env::bench::random_movers(&grid, 6, 9);
    let table = gridnav::env::bench::pairs_among_movers(&grid, &m, 16, 4 * 26, 9).unwrap();
    let (mut checked, mut reached) = (0, 0);
    for pair in table.pairs.iter().take(6) {
        let (start, goal) = (pair.start, pair.goal);
        for preset in [Preset::Clearance, Preset::Paper3d] {
            // the value iteration's greedy rollout (the reward optimum) replayed in the env
            let params = preset.params();
            let model = SpaceTimeModel::new(&grid, &m, goal, params, true, false);
            let values = spacetime::solve(&model).unwrap();
            let opt = values.rollout(&model, start, 4 * 26);
            let (r, ret) = replay(&grid, &m, start, goal, preset, Collision::End, &opt.actions);
            assert!((ret - opt.ret).abs() <= 1e-4 * opt.ret.abs().max(1.0), "{start} -> {goal} {preset:?}: env {ret} vs VI {}", opt.ret);
            if opt.reached_goal {
                assert_eq!(r.ring.last().unwrap().terminal, 1);
                let v = values.value(start, 0);
                assert!((ret - v).abs() <= 1e-4 * v.abs().max(1.0), "{start} -> {goal} {preset:?}: env {ret} vs V*(start, 0) {v}");
                reached += 1;
            }
        }
        // space-time A*'s path: reaches the goal without a collision, at the optimum's counts
        let path = spacetime::search(&grid, &m, start, goal, &SpaceTimeConfig::new(4 * 26)).unwrap();
        let (r, _) = replay(&grid, &m, start, goal, Preset::Clearance, Collision::End, &path.actions);
        let first = r.states[0];
        assert_eq!((first.opt_cardinal, first.opt_diagonal), (path.cardinal, path.diagonal), "the bank's optimum is space-time A*'s");
        let end = r.ring.last().unwrap();
        assert_eq!((end.terminal, unpack_pos(end.next_pos)), (1, (goal.x, goal.y)), "space-time A* reaches the goal in the env");
        assert!(r.ring.iter().all(|t| t.next_pos != t.pos), "no collision on space-time A*'s path");
        checked += 1;
    }
    assert_eq!(checked, 6);
    assert!(reached >= 6, "{reached} reward optima reach the goal");
}

/// Greedy rollouts of an untrained net in lockstep over queries on a map with movers and on
/// one without (both collision rules) equal each query's rollout alone; among movers the
/// references are the space-time ones, and every rollout's path follows the space-time rule
/// (each move is one `spacetime::apply` allows at its step; with collision = end a collision
/// ends it right after the last cell of its path).
#[test]
fn greedy_rollouts_among_movers_follow_the_space_time_rule() {
    use gridnav::agent::eval::{greedy_rollout, greedy_rollouts, Query, Reference};
    use gridnav::agent::TrainConfig;
    use gridnav::map::ACTIONS;
    use gridnav::nn::{cpu, NetSpec};
    let grid = random_grid(14, 12, 0.15, 9);
    let m = gridnav::env::bench::random_movers(&grid, 6, 9);
    let plain = random_grid(11, 9, 0.2, 4);
    let with = gridnav::env::bench::pairs_among_movers(&grid, &m, 12, 4 * 26, 9).unwrap();
    let without = PairTable::random(&plain, 6, 1, 4).unwrap();
    let traj = m.trajectories();
    let mut collided = 0;
    for (collision, spec) in [(Collision::End, NetSpec::gru(OBS_DIM, 4, 2, 16)), (Collision::Stay, NetSpec::mlp(OBS_DIM, 3))] {
        let cfg = TrainConfig { collision, model: spec.model, window: spec.window, ..TrainConfig::default() };
        let params = spec.init(3);
        let mut qs: Vec<Query> = with.pairs.iter().map(|p| Query::new(&grid, p.start, p.goal, &cfg).with_movers(&m)).collect();
        qs.extend(without.pairs.iter().map(|p| Query::new(&plain, p.start, p.goal, &cfg)));
        let refs: Vec<Reference> = qs.iter().map(|q| Reference::new(q).unwrap()).collect();
        let pairs: Vec<(Query, &Reference)> = qs.iter().copied().zip(refs.iter()).collect();
        let mut forward = |w: &[f32]| Ok(cpu::forward(&spec, &params, w, None));
        let together = greedy_rollouts(&spec, &mut forward, &pairs, false).unwrap();
        for (i, (q, r)) in pairs.iter().enumerate() {
            let alone = greedy_rollout(&spec, &params, q, r, false).unwrap();
            let t = &together[i];
            assert_eq!(
                (t.success, t.collided, t.timed_out, &t.path, t.steps),
                (alone.success, alone.collided, alone.timed_out, &alone.path, alone.steps),
                "query {i}"
            );
            assert_eq!(t.ret.to_bits(), alone.ret.to_bits(), "query {i}");
            if q.movers.is_none() {
                continue;
            }
            let st = spacetime::search(&grid, &m, q.start, q.goal, &SpaceTimeConfig::new(4 * 26)).unwrap();
            assert_eq!((r.optimal_length, &r.astar_path), (st.length, &st.cells), "query {i}: space-time A*");
            if collision == Collision::End {
                for (k, w) in t.path.windows(2).enumerate() {
                    let d = (w[1].x as i32 - w[0].x as i32, w[1].y as i32 - w[0].y as i32);
                    let a = ACTIONS.iter().position(|&x| x == d).unwrap();
                    assert_eq!(spacetime::apply(&grid, &traj, w[0], a, k as u32, false), Move::To(w[1]), "query {i} step {k}");
                }
                collided += t.collided as usize;
                assert!(!t.collided || t.steps as usize == t.path.len(), "query {i}: the collision is the last step");
            }
        }
    }
    assert!(collided > 0, "an untrained net runs into something");
}
