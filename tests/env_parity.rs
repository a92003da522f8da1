//! GPU (software adapter) vs CPU reference: same seed, 3 maps, N = 1000 environments, more than
//! 1000 steps with random actions (hash), epsilon-greedy from random Q and host-given actions.
//! The ring holds 16 steps per env and is compared in full every 16 steps, so every transition
//! of every env is checked; states, observations, actions and statistics are compared too. One
//! case splits the ring over 4 bindings (part boundaries in the middle of a ring row), as a
//! ring larger than one storage binding is.

use gridnav::env::bench::random_grid;
use gridnav::env::{Collision, EnvConfig, EnvCpu, EnvState, MapBank, Transition};
use gridnav::gpu::{self, env::EnvGpu, DeviceKind, GpuContext};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Grid, Preset};
use rand::{RngExt, SeedableRng};

/// The adapter the GPU tests run on: the software one, or the hardware GPU when
/// `GRIDNAV_TEST_ADAPTER=gpu` (scripts/gpu-check.sh on a machine with one).
fn test_adapter() -> DeviceKind {
    match std::env::var("GRIDNAV_TEST_ADAPTER").as_deref() {
        Ok("gpu") => DeviceKind::Gpu,
        _ => DeviceKind::Software,
    }
}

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
    // 16000 transitions of 112 bytes in parts of 4464: 4 parts
    let (ctx, g, mut c) = setup(Collision::Stay, Preset::Shortest, Some(24), Some(500_000));
    assert_eq!((g.ring.parts.len(), g.ring.layout.part_len), (4, 4464));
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
