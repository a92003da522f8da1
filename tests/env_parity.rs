//! GPU (software adapter) vs CPU reference: same seed, 3 maps, N = 1000 environments, more than
//! 1000 steps with random actions (hash), epsilon-greedy from random Q and host-given actions.
//! The ring holds 16 steps per env and is compared in full every 16 steps, so every transition
//! of every env is checked; states, observations, actions and statistics are compared too. One
//! case splits the ring over 4 bindings (part boundaries in the middle of a ring row), as a
//! ring larger than one storage binding is. Another runs goal features over a fixed scale, a
//! map drawn for every episode and a bank replaced mid-run; the last does the replacement
//! through the two training backends (`Backend::replace_bank`).

mod common;
use common::test_adapter;
use gridnav::agent::{Backend, CpuBackend, GpuBackend, TrainConfig};
use gridnav::env::bench::{random_grid, random_shaped_bank};
use gridnav::env::{BankShape, Collision, EnvConfig, EnvCpu, EnvState, MapBank, Transition, OBS_DIM, ROUTE_WORD};
use gridnav::gpu::{self, env::EnvGpu, GpuContext};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Grid, Preset};
use rand::{RngExt, SeedableRng};

const ROWS: usize = 16;

fn close(what: &str, i: usize, a: f32, b: f32) {
    let tol = 1e-6 + 1e-6 * b.abs();
    assert!((a - b).abs() <= tol || (a.is_nan() && b.is_nan()), "{what} at {i}: gpu {a} vs cpu {b}");
}

fn maps() -> Vec<(Grid, PairTable)> {
    [(20, 20, 0.2, 1u64), (13, 9, 0.25, 2), (32, 16, 0.15, 3)]
        .iter()
        .map(|&(w, h, c, seed)| {
            let g = random_grid(w, h, c, seed);
            let t = PairTable::random(&g, 64, 3, seed).unwrap();
            (g, t)
        })
        .collect()
}

fn compare_state(step: usize, gpu: &[EnvState], cpu: &[EnvState]) {
    for (e, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let mut gi = *g;
        let mut ci = *c;
        close(&format!("step {step} return of env"), e, gi.ret, ci.ret);
        gi.ret = 0.0;
        ci.ret = 0.0;
        assert_eq!(gi, ci, "step {step}: state of env {e}");
    }
}

fn compare_ring(step: usize, gpu: &[Transition], cpu: &[Transition]) {
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let what = format!("step {step} ring slot");
        assert_eq!(
            (g.action, g.terminal, g.truncated, g.step),
            (c.action, c.terminal, c.truncated, c.step),
            "{what} {i}: action, terminal, truncated, step-in-episode"
        );
        assert!(!(c.terminal == 1 && c.truncated == 1), "slot {i} both terminal and truncated");
        close(&format!("{what} reward"), i, g.reward, c.reward);
        close(&format!("{what} gamma"), i, g.gamma, c.gamma);
        for k in 0..11 {
            close(&format!("{what} obs[{k}]"), i, g.obs[k], c.obs[k]);
            close(&format!("{what} next_obs[{k}]"), i, g.next_obs[k], c.next_obs[k]);
        }
    }
}

fn compare_all(step: usize, ctx: &GpuContext, g: &EnvGpu, c: &EnvCpu) {
    compare_state(step, &g.read_state(ctx).unwrap(), &c.state);
    compare_ring(step, &g.read_ring(ctx).unwrap(), &c.ring);
    for (i, (a, b)) in g.read_obs(ctx).unwrap().iter().zip(&c.obs).enumerate() {
        close(&format!("step {step} obs"), i, *a, *b);
    }
    assert_eq!(g.read_actions(ctx).unwrap(), c.actions, "step {step}: actions");
}

fn setup(collision: Collision, preset: Preset, step_limit: Option<u32>, ring_part_bytes: Option<u64>) -> (GpuContext, EnvGpu, EnvCpu) {
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    let maps = maps();
    let refs: Vec<(&Grid, &PairTable)> = maps.iter().map(|(g, t)| (g, t)).collect();
    let mut cfg = EnvConfig::new(1000, preset);
    cfg.capacity = cfg.n * ROWS;
    cfg.seed = 1234;
    cfg.collision = collision;
    cfg.step_limit = step_limit;
    let bank = MapBank::new(&refs, &cfg).unwrap();
    let gpu_env = EnvGpu::with_ring_parts(&ctx, &bank, &cfg, ring_part_bytes).unwrap();
    let cpu_env = EnvCpu::new(bank, &cfg).unwrap();
    (ctx, gpu_env, cpu_env)
}

fn compare_stats(ctx: &GpuContext, g: &EnvGpu, c: &EnvCpu) {
    let gs = g.stats(ctx).unwrap();
    let cs = c.stats();
    assert_eq!(
        (gs.episodes, gs.successes, gs.collisions, gs.truncations, gs.total.length_sum),
        (cs.episodes, cs.successes, cs.collisions, cs.truncations, cs.total.length_sum)
    );
    close("return sum", 0, gs.total.return_sum, cs.total.return_sum);
    let tol = 1e-5 * cs.total.ratio_sum.abs();
    assert!((gs.total.ratio_sum - cs.total.ratio_sum).abs() <= tol, "{gs:?} vs {cs:?}");
    assert!(cs.episodes > 0);
}

#[test]
fn gpu_env_matches_cpu_reference_collision_end() {
    let (ctx, mut g, mut c) = setup(Collision::End, Preset::Paper2d, None, None);
    assert_eq!(g.ring.parts.len(), 1);
    compare_all(0, &ctx, &g, &c);
    let mut step = 0;
    // random actions: epsilon 1
    g.set_epsilon(&ctx, 1.0);
    c.set_epsilon(1.0);
    for _ in 0..32 {
        g.run(&ctx, ROWS, true);
        c.run(ROWS, true);
        step += ROWS;
        compare_all(step, &ctx, &g, &c);
    }
    // epsilon-greedy from random Q, a new Q every 16 steps
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    g.set_epsilon(&ctx, 0.2);
    c.set_epsilon(0.2);
    for _ in 0..32 {
        let q: Vec<f32> = (0..c.n() * 8).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        g.write_q(&ctx, &q).unwrap();
        c.q.copy_from_slice(&q);
        g.run(&ctx, ROWS, true);
        c.run(ROWS, true);
        step += ROWS;
        compare_all(step, &ctx, &g, &c);
    }
    assert!(step >= 1000);
    compare_stats(&ctx, &g, &c);
    let s = c.stats();
    assert!(s.successes > 0 && s.collisions > 0, "{s:?}");
    // the statistics clear on both
    g.clear_stats(&ctx);
    c.clear_stats();
    assert_eq!(g.stats(&ctx).unwrap().episodes, 0);
}

#[test]
fn gpu_env_matches_cpu_reference_collision_stay_with_step_cost_given_actions_and_a_split_ring() {
    // 16000 transitions of 176 bytes in parts of 2840 (500000 / 176): 6 parts
    let (ctx, g, mut c) = setup(Collision::Stay, Preset::Shortest, Some(24), Some(500_000));
    assert_eq!((g.ring.parts.len(), g.ring.layout.part_len), (6, 2840));
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let mut step = 0;
    for _ in 0..8 {
        for _ in 0..ROWS {
            // actions above 7 are taken modulo 8 on both
            let a: Vec<u32> = (0..c.n()).map(|_| rng.random_range(0..12u32)).collect();
            g.write_actions(&ctx, &a).unwrap();
            c.actions.copy_from_slice(&a);
            g.run(&ctx, 1, false);
            c.run(1, false);
            step += 1;
        }
        compare_state(step, &g.read_state(&ctx).unwrap(), &c.state);
        compare_ring(step, &g.read_ring(&ctx).unwrap(), &c.ring);
    }
    compare_stats(&ctx, &g, &c);
    let s = c.stats();
    assert!(s.truncations > 0 && s.collisions > 0, "{s:?}");
}

#[test]
fn the_largest_n_steps_in_one_dispatch() {
    let ctx = gpu::open(test_adapter()).unwrap();
    let maps = maps();
    let refs: Vec<(&Grid, &PairTable)> = maps.iter().map(|(g, t)| (g, t)).collect();
    let mut cfg = EnvConfig::new(gridnav::env::MAX_ENVS, Preset::Clearance);
    cfg.capacity = cfg.n * 2;
    let bank = MapBank::new(&refs, &cfg).unwrap();
    let mut g = EnvGpu::new(&ctx, &bank, &cfg).unwrap();
    let mut c = EnvCpu::new(bank, &cfg).unwrap();
    g.set_epsilon(&ctx, 1.0);
    c.set_epsilon(1.0);
    g.run(&ctx, 8, true);
    c.run(8, true);
    compare_state(8, &g.read_state(&ctx).unwrap(), &c.state);
    compare_ring(8, &g.read_ring(&ctx).unwrap(), &c.ring);
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every env stands at the start of one of its map's pairs in `bank`, at step 0.
fn at_pair_starts(bank: &MapBank, state: &[EnvState]) {
    for (e, s) in state.iter().enumerate() {
        let m = &bank.maps[s.map as usize];
        let table = &bank.pairs[m.pair_base as usize..(m.pair_base + m.pair_count) as usize];
        let start = table
            .iter()
            .any(|p| (p.sx, p.sy, p.gx, p.gy, p.opt_cardinal, p.opt_diagonal) == (s.x, s.y, s.gx, s.gy, s.opt_cardinal, s.opt_diagonal));
        assert!(start && s.step == 0 && s.cardinal == 0 && s.diagonal == 0 && s.ret == 0.0, "env {e} is not at a pair start: {s:?}");
    }
}

/// The padded size both banks of the replacement tests share, and their maps (different sizes).
const SHAPE: BankShape = BankShape { stride: 32, max_height: 20, pairs_per_map: 64 };
const MAPS_A: [(usize, usize, f64, u64); 3] = [(20, 20, 0.2, 1), (13, 9, 0.25, 2), (32, 16, 0.15, 3)];
const MAPS_B: [(usize, usize, f64, u64); 3] = [(31, 20, 0.1, 11), (10, 10, 0.3, 12), (25, 17, 0.2, 13)];

/// Goal features over a scale of 6 cells (clipped on every map, not a power of two), every
/// episode drawing one of 3 maps of different sizes, epsilon-greedy from random Q, and the bank
/// replaced by 3 other maps at step 327 (inside a ring row): the GPU equals the CPU in every
/// state, observation (bit for bit), action, ring slot and statistic. The replacement leaves
/// the statistics as they were and puts every env at a start of the new bank's pairs; a bank
/// of another size is refused on both and changes nothing.
#[test]
fn gpu_env_matches_cpu_with_goal_scale_drawn_maps_and_a_replaced_bank() {
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    let mut cfg = EnvConfig::new(1000, Preset::Clearance);
    cfg.capacity = cfg.n * ROWS;
    cfg.seed = 77;
    cfg.goal_scale = 6.0;
    cfg.draw_maps = true;
    let bank_a = random_shaped_bank(&MAPS_A, SHAPE, &cfg).unwrap();
    let bank_b = random_shaped_bank(&MAPS_B, SHAPE, &cfg).unwrap();
    let mut g = EnvGpu::new(&ctx, &bank_a, &cfg).unwrap();
    let mut c = EnvCpu::new(bank_a, &cfg).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    g.set_epsilon(&ctx, 0.5);
    c.set_epsilon(0.5);
    let mut run = |g: &EnvGpu, c: &mut EnvCpu, steps: usize| run_both(&ctx, &mut rng, g, c, steps);
    let exact_obs = |step: usize, g: &EnvGpu, c: &EnvCpu| {
        assert_eq!(bits(&g.read_obs(&ctx).unwrap()), bits(&c.obs), "step {step}: observations differ in their bits");
    };
    let mut step = 0;
    for _ in 0..20 {
        run(&g, &mut c, ROWS);
        step += ROWS;
        compare_all(step, &ctx, &g, &c);
        exact_obs(step, &g, &c);
    }
    run(&g, &mut c, 7);
    step += 7;
    compare_all(step, &ctx, &g, &c);
    // a bank of another size: refused, nothing changes
    let other = random_shaped_bank(&MAPS_B, BankShape { pairs_per_map: 63, ..SHAPE }, &cfg).unwrap();
    let e = g.replace_bank(&ctx, &other).unwrap_err().to_string();
    assert!(
        e.contains("the replacement bank has 3 maps padded to 32x20 with 189 pairs, the running one 3 maps padded to 32x20 with 192 pairs"),
        "{e}"
    );
    assert_eq!(c.replace_bank(other).unwrap_err().to_string(), e);
    compare_all(step, &ctx, &g, &c);
    // the replacement
    let before = (g.stats(&ctx).unwrap(), c.stats());
    let ring_before = c.ring.clone();
    g.replace_bank(&ctx, &bank_b).unwrap();
    c.replace_bank(bank_b.clone()).unwrap();
    compare_all(step, &ctx, &g, &c);
    exact_obs(step, &g, &c);
    at_pair_starts(&bank_b, &g.read_state(&ctx).unwrap());
    assert_eq!((g.stats(&ctx).unwrap(), c.stats()), before, "the replacement changed the statistics");
    assert!(c.ring.iter().zip(&ring_before).all(|(a, b)| a == b), "the replacement changed the ring");
    run(&g, &mut c, ROWS - 7);
    step += ROWS - 7;
    compare_all(step, &ctx, &g, &c);
    for _ in 0..20 {
        run(&g, &mut c, ROWS);
        step += ROWS;
        compare_all(step, &ctx, &g, &c);
        exact_obs(step, &g, &c);
    }
    compare_stats(&ctx, &g, &c);
    // the goal offsets are clipped on some envs and inside the scale on others
    let clipped = c.obs.chunks(OBS_DIM).filter(|o| o[8].abs() == 1.0 || o[9].abs() == 1.0).count();
    let inside = c.obs.chunks(OBS_DIM).filter(|o| o[8].abs() < 1.0 && o[9].abs() < 1.0).count();
    assert!(clipped > 100 && inside > 100, "goal offsets: {clipped} clipped, {inside} inside the scale");
    let maps: Vec<usize> = (0..3).map(|m| c.state.iter().filter(|s| s.map == m).count()).collect();
    assert!(maps.iter().all(|&k| k > 100), "envs per map {maps:?}");
}

/// `Backend::replace_bank` on the two training backends (N = 256, the paper's GRU, window 8,
/// goal features over 6 cells, 3x3 visit marks, epsilon 1 so that actions come from the hash):
/// 40 iterations on bank A, the replacement, 40 on bank B. The env states, observations, ring and
/// acting windows (read at iteration 40, right after the replacement, and at 80) agree bit for bit.
#[test]
fn backends_replace_the_bank_alike() {
    let cfg = TrainConfig { envs: 256, replay_steps: 24, goal_scale: 6.0, seed: 5, visits: 3, ..TrainConfig::default() };
    cfg.validate().unwrap();
    let env_cfg = cfg.env_config();
    assert_eq!(env_cfg.goal_scale, 6.0);
    let bank_a = random_shaped_bank(&MAPS_A, SHAPE, &env_cfg).unwrap();
    let bank_b = random_shaped_bank(&MAPS_B, SHAPE, &env_cfg).unwrap();
    let mut gb = GpuBackend::new(gpu::open(test_adapter()).unwrap(), &bank_a, &cfg).unwrap();
    let learner = gridnav::nn::CpuUpdater::new(&cfg.net_spec(), cfg.update_config(), cfg.seed);
    let mut cb = CpuBackend::new(EnvCpu::new(bank_a, &env_cfg).unwrap(), learner, cfg.reward_scale, cfg.n_step);
    let compare = |what: &str, gb: &mut GpuBackend, cb: &CpuBackend| {
        gb.flush();
        let ctx = &gb.ctx;
        assert_eq!(gb.env.read_state(ctx).unwrap(), cb.env.state, "{what}: states");
        assert_eq!(bits(&gb.env.read_obs(ctx).unwrap()), bits(&cb.env.obs), "{what}: observations");
        let ring = gb.env.read_ring(ctx).unwrap();
        assert!(ring.iter().zip(&cb.env.ring).all(|(a, b)| bytemuck::bytes_of(a) == bytemuck::bytes_of(b)), "{what}: ring");
        // the acting windows of the last act
        let (r, wl) = (cb.ring, cb.ring.window * cb.ring.row_len());
        assert_eq!(r.row_len(), 20);
        let mut want = vec![0.0f32; r.envs * wl];
        for (e, w) in want.chunks_mut(wl).enumerate() {
            let s = &cb.env.state[e];
            r.act_window(&cb.env.ring, s.iteration as u64, e, s.step, &cb.env.obs[e * OBS_DIM..(e + 1) * OBS_DIM], cb.env.occupancy[e], w);
        }
        assert_eq!(bits(&gb.replay.read_windows(ctx).unwrap()), bits(&want), "{what}: acting windows");
    };
    let both = |gb: &mut GpuBackend, cb: &mut CpuBackend, steps: usize| {
        for _ in 0..steps {
            for b in [gb as &mut dyn Backend, cb as &mut dyn Backend] {
                b.step().unwrap();
                b.act(1.0).unwrap();
            }
        }
    };
    for b in [&mut gb as &mut dyn Backend, &mut cb as &mut dyn Backend] {
        b.act(1.0).unwrap();
    }
    both(&mut gb, &mut cb, 40);
    compare("iteration 40", &mut gb, &cb);
    assert!(cb.env.state.iter().any(|s| s.step as usize >= cb.ring.window), "no episode is longer than the window");
    gb.replace_bank(bank_b.clone()).unwrap();
    cb.replace_bank(bank_b.clone()).unwrap();
    at_pair_starts(&bank_b, &cb.env.state);
    for b in [&mut gb as &mut dyn Backend, &mut cb as &mut dyn Backend] {
        b.act(1.0).unwrap();
    }
    compare("after the replacement", &mut gb, &cb);
    both(&mut gb, &mut cb, 40);
    compare("iteration 80", &mut gb, &cb);
}

/// Both envs act epsilon-greedily from the same random Q [N, 8] and step `steps` times.
fn run_both(ctx: &GpuContext, rng: &mut impl rand::Rng, g: &EnvGpu, c: &mut EnvCpu, steps: usize) {
    let q: Vec<f32> = (0..c.n() * 8).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
    g.write_q(ctx, &q).unwrap();
    c.q.copy_from_slice(&q);
    g.run(ctx, steps, true);
    c.run(steps, true);
}

/// The schedule of the bank-replacement parity tests ([`run_both`] throughout): `blocks.0`
/// blocks of ROWS steps, 7 more, both banks replaced by `bank_b`, ROWS - 7 steps, then `blocks.1`
/// blocks; `check` compares the two after every block and right after the replacement.
/// Returns the steps taken.
fn around_a_replacement(
    ctx: &GpuContext,
    rng: &mut impl rand::Rng,
    g: &EnvGpu,
    c: &mut EnvCpu,
    bank_b: &MapBank,
    blocks: (usize, usize),
    check: &mut impl FnMut(usize, &EnvGpu, &EnvCpu),
) -> usize {
    let mut step = 0;
    for _ in 0..blocks.0 {
        run_both(ctx, rng, g, c, ROWS);
        step += ROWS;
        check(step, g, c);
    }
    run_both(ctx, rng, g, c, 7);
    step += 7;
    g.replace_bank(ctx, bank_b).unwrap();
    c.replace_bank(bank_b.clone()).unwrap();
    check(step, g, c);
    run_both(ctx, rng, g, c, ROWS - 7);
    step += ROWS - 7;
    check(step, g, c);
    for _ in 0..blocks.1 {
        run_both(ctx, rng, g, c, ROWS);
        step += ROWS;
        check(step, g, c);
    }
    step
}

/// The occupancy patch (k = 11: all four patch words in use, with the route over it; and k = 3
/// with 7x7 visit marks, both visit words in use) on N = 1000 envs, every episode drawing one of 3 maps of different sizes
/// in a padded bank, epsilon-greedy from random Q, and the bank replaced by 3 other maps at step
/// 519: the GPU equals the CPU in every state, observation, action and statistic, the current
/// occupancy words, the visited-cells bitsets and every ring slot bit for bit (the occupancy
/// words of o_t and the true o_{t+1} included), over 1040 steps.
#[test]
fn gpu_env_matches_cpu_with_the_occupancy_patch() {
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    for (patch, visits, route) in [(11u32, 0u32, true), (3, 7, false)] {
        let mut cfg = EnvConfig::new(1000, Preset::Clearance);
        cfg.capacity = cfg.n * ROWS;
        cfg.seed = 31;
        cfg.draw_maps = true;
        cfg.patch = patch;
        cfg.visits = visits;
        cfg.route = route;
        let bank_a = random_shaped_bank(&MAPS_A, SHAPE, &cfg).unwrap();
        let bank_b = random_shaped_bank(&MAPS_B, SHAPE, &cfg).unwrap();
        assert_eq!((bank_a.patch, bank_a.occupancy.len()), (patch, 3 * 32 * 20));
        let mut g = EnvGpu::new(&ctx, &bank_a, &cfg).unwrap();
        let mut c = EnvCpu::new(bank_a, &cfg).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(41);
        g.set_epsilon(&ctx, 0.5);
        c.set_epsilon(0.5);
        let (mut word3, mut blocked, mut visit_word1, mut routes) = (0usize, 0u64, 0usize, 0usize);
        let mut exact = |step: usize, g: &EnvGpu, c: &EnvCpu| {
            compare_all(step, &ctx, g, c);
            let what = format!("patch {patch} visits {visits} step {step}");
            assert_eq!(bits(&g.read_obs(&ctx).unwrap()), bits(&c.obs), "{what}: observations");
            assert_eq!(g.read_occupancy(&ctx).unwrap(), c.occupancy, "{what}: occupancy words");
            assert_eq!(g.read_visited(&ctx).unwrap(), c.visited, "{what}: visited cells");
            let ring = g.read_ring(&ctx).unwrap();
            for (i, (a, b)) in ring.iter().zip(&c.ring).enumerate() {
                assert_eq!(bytemuck::bytes_of(a), bytemuck::bytes_of(b), "{what}: ring slot {i}");
            }
            word3 += c.ring.iter().filter(|t| t.occupancy[3] != 0 || t.next_occupancy[3] != 0).count();
            visit_word1 += c.ring.iter().filter(|t| t.occupancy[5] != 0 || t.next_occupancy[5] != 0).count();
            routes += c.ring.iter().filter(|t| t.occupancy[ROUTE_WORD] != 0 && t.next_occupancy[ROUTE_WORD] != 0).count();
            blocked += c.occupancy.iter().map(|o| o[..4].iter().map(|w| w.count_ones() as u64).sum::<u64>()).sum::<u64>();
        };
        assert_eq!(around_a_replacement(&ctx, &mut rng, &g, &mut c, &bank_b, (32, 32), &mut exact), 1040);
        compare_stats(&ctx, &g, &c);
        // about a fifth of a patch is blocked (20% coverage and the borders); bits 96..121 are used
        let per_obs = blocked as f64 / (66.0 * 1000.0);
        assert!(per_obs > 0.15 * (patch * patch) as f64, "patch {patch}: {per_obs} blocked cells per observation");
        assert!((patch == 11) == (word3 > 1000), "patch {patch}: {word3} ring slots use occupancy word 3");
        assert!((visits == 7) == (visit_word1 > 1000), "visits {visits}: {visit_word1} ring slots use visit word 1");
        assert!(route == (routes > 1000), "route {route}: {routes} ring slots hold routes");
        assert_eq!(c.visited.len(), if visits > 0 { 1000 * 20 } else { 0 }, "32 x 20 padded cells: 20 words per env");
    }
}

/// Moving obstacles (8 on each of 3 maps of different sizes) on N = 1000 envs, in both
/// collision modes (with safe exploration, a 7x7 occupancy patch, the route and 5x5 visit marks in one,
/// plain exploration and neither in the other), epsilon-greedy from random Q, and the bank replaced at step 263
/// by the same maps with the movers' phases shifted: the GPU equals the CPU bit for bit in every
/// state, observation, occupancy word, action and ring slot, and in the statistics, over 512
/// steps (the movers' joint periods are 120 and less, so every phase is visited).
#[test]
fn gpu_env_matches_cpu_with_movers() {
    use gridnav::env::bench::{random_mover_bank, shifted_mover_bank};
    let ctx = gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)");
    let maps = [(20, 20, 0.15, 1u64), (13, 9, 0.2, 2), (24, 16, 0.1, 3)];
    for (collision, safe, patch, visits) in [(Collision::End, true, 7u32, 5u32), (Collision::Stay, false, 0, 0)] {
        let mut cfg = EnvConfig::new(1000, Preset::Clearance);
        (cfg.capacity, cfg.seed, cfg.collision, cfg.safe_exploration, cfg.patch) = (1000 * ROWS, 23, collision, safe, patch);
        cfg.visits = visits;
        // the route plans over the patch as sensed, the movers' cells at t included
        cfg.route = patch > 0;
        let (bank_a, _, _) = random_mover_bank(&maps, 8, &cfg).unwrap();
        let bank_b = shifted_mover_bank(&maps, 8, 7, &cfg).unwrap().expect("pairs among the shifted movers");
        let mut g = EnvGpu::new(&ctx, &bank_a, &cfg).unwrap();
        let mut c = EnvCpu::new(bank_a, &cfg).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(43);
        g.set_epsilon(&ctx, 0.4);
        c.set_epsilon(0.4);
        let what = format!("{collision:?} safe {safe} patch {patch} visits {visits}");
        let mut exact = |step: usize, g: &EnvGpu, c: &EnvCpu| {
            assert_eq!(g.read_state(&ctx).unwrap(), c.state, "{what} step {step}: states");
            assert_eq!(bits(&g.read_obs(&ctx).unwrap()), bits(&c.obs), "{what} step {step}: observations");
            assert_eq!(g.read_occupancy(&ctx).unwrap(), c.occupancy, "{what} step {step}: occupancy words");
            assert_eq!(g.read_visited(&ctx).unwrap(), c.visited, "{what} step {step}: visited cells");
            assert_eq!(g.read_actions(&ctx).unwrap(), c.actions, "{what} step {step}: actions");
            let ring = g.read_ring(&ctx).unwrap();
            for (i, (a, b)) in ring.iter().zip(&c.ring).enumerate() {
                assert_eq!(bytemuck::bytes_of(a), bytemuck::bytes_of(b), "{what} step {step}: ring slot {i}");
            }
        };
        assert_eq!(around_a_replacement(&ctx, &mut rng, &g, &mut c, &bank_b, (16, 15), &mut exact), 512);
        compare_stats(&ctx, &g, &c);
        let s = c.stats();
        assert!(s.successes > 100 && s.collisions > 100, "{what}: {s:?}");
    }
}
