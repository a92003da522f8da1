//! The GPU-resident training backend (software adapter) against the CPU reference:
//! (a) the replay kernels (acting windows, batch gather) equal `Ring::act_window` /
//!     `Ring::sample_windows` / `Ring::gather` bit for bit on a ring filled by real env steps;
//! (b) end to end: `agent::train` on both backends from one seed, then the learner state
//!     (main, target, Adam m and v, step count) and the logged counters are compared.
//!
//! Tolerance of (b), and why. With epsilon = 1 every action comes from the counter hash, so
//! both backends step the same trajectories, fill the same ring and (the host draws the slots
//! from one seeded generator) learn from the same batches; the envs and the gather are exact
//! copies. What differs is the float summation order inside the forward, the BPTT backward
//! and the gradient reduction (about 1e-7 relative per update), carried through ~180 Adam
//! updates. Adam divides by sqrt(v), so a gradient entry near zero can turn a rounding
//! difference into a visibly different step for that entry; `assert_close` judges entries
//! against max(|want|, 0.1 max|want|) of their tensor for that reason. Measured on lavapipe
//! (printed with --nocapture): worst relative error 1.5e-6 to 8.3e-6 on the parameters,
//! below 4e-6 on the Adam moments; the bound is 1e-4 (about 10x the worst seen).
//! With epsilon < 1 the greedy actions come from Q of the acting forward, computed in a
//! different order on each device: an argmax between two Q-values closer than rounding could
//! pick different actions and the runs would then diverge legitimately. The decaying-epsilon
//! case below checks that the trajectories stayed identical (same episode counts at every log)
//! before comparing parameters, and says so if they did not.

mod common;

use common::assert_close;
use gridnav::agent::gpu_backend::GpuBackend;
use gridnav::agent::replay::Ring;
use gridnav::agent::{self, make_backend, Backend, LearnerState, TrainConfig, TrainTask};
use gridnav::env::{EnvState, MapBank, Transition, OBS_DIM};
use gridnav::gpu::{self, kernel::read_back, DeviceKind, GpuContext, Selected};
use gridnav::map::pairs::PairTable;
use gridnav::map::{self, Grid};
use rand::SeedableRng;

fn software() -> GpuContext {
    gpu::open(DeviceKind::Software).expect("software adapter (run scripts/setup.sh)")
}

fn shipped_map() -> Grid {
    map::read_map(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/paper-20x20-20.map")).unwrap()
}

/// (a) N = 320 envs, window 8, a ring of 12 steps per env stepped 41 times (it wraps 3 times),
/// collisions end episodes (no safe exploration), so episodes start all over the ring.
#[test]
fn act_window_and_gather_kernels_equal_the_ring_functions() {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 64, 3, 7).unwrap();
    let cfg = TrainConfig { envs: 320, replay_steps: 12, batch: 1024, safe_exploration: false, seed: 3, ..TrainConfig::default() };
    let env_cfg = cfg.env_config();
    let bank = MapBank::new(&[(&grid, &table)], &env_cfg).unwrap();
    let spec = cfg.net_spec();
    let mut b = GpuBackend::new(software(), &bank, &env_cfg, &spec, cfg.update_config(), cfg.seed, cfg.batch, cfg.reward_scale).unwrap();
    let ring: Ring = b.ring();
    assert_eq!((ring.envs, ring.rows, ring.window), (320, 12, 8));
    let steps = 41u64;
    for _ in 0..steps {
        b.act(1.0).unwrap();
        b.step().unwrap();
    }
    // acting windows of iteration 41: act only writes windows, q and actions
    b.act(1.0).unwrap();
    b.flush();
    let ctx = &b.ctx;
    let state: Vec<EnvState> = b.env.read_state(ctx).unwrap();
    let obs = b.env.read_obs(ctx).unwrap();
    let tr: Vec<Transition> = b.env.read_ring(ctx).unwrap();
    let got = b.replay.read_windows(ctx).unwrap();
    let wl = ring.window * OBS_DIM;
    let mut want = vec![0.0f32; ring.envs * wl];
    for e in 0..ring.envs {
        let s = &state[e];
        assert_eq!(s.iteration as u64, steps);
        ring.act_window(&tr, s.iteration as u64, e, s.step, &obs[e * OBS_DIM..(e + 1) * OBS_DIM], &mut want[e * wl..(e + 1) * wl]);
    }
    assert_eq!(bits(&got), bits(&want), "acting windows differ");
    let starts = state.iter().filter(|s| s.step == 0).count();
    let partial = state.iter().filter(|s| s.step > 0 && (s.step as usize) < ring.window - 1).count();
    let full = state.iter().filter(|s| s.step as usize >= ring.window - 1).count();
    assert!(starts > 0 && partial > 0 && full > 0, "acting windows: {starts} fresh, {partial} partial, {full} full episodes");

    // gather: every drawable slot whose episode began within the window (masking), then
    // uniform draws (wrapping across the ring's row 0), B = 1024 in all
    let (lo, hi) = ring.valid_steps(steps).unwrap();
    let mut slots: Vec<u32> = (lo..=hi)
        .flat_map(|k| (0..ring.envs).map(move |e| (k, e)))
        .map(|(k, e)| ring.slot(k, e) as u32)
        .filter(|&s| (tr[s as usize].step as usize) < ring.window)
        .take(cfg.batch / 2)
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    slots.extend(ring.draw(&mut rng, steps, cfg.batch - slots.len()));
    let t_of = |s: &u32| tr[*s as usize].step;
    assert!(slots.iter().any(|s| t_of(s) == 0) && slots.iter().any(|s| t_of(s) as usize >= ring.window));
    assert!(slots.iter().any(|&s| tr[s as usize].terminal == 1), "no terminal transition drawn");
    assert!(slots.iter().any(|&s| (s as usize) < ring.envs * (ring.window - 1)), "no window wraps around row 0");
    b.replay.run_gather(&b.ctx, &slots).unwrap();
    let want = ring.gather(&tr, &slots, cfg.reward_scale);
    let [s, s2, a, rgd] = b.learner.batch_buffers();
    let ctx = &b.ctx;
    let n = cfg.batch;
    assert_eq!(bits(&read_back::<f32>(ctx, s, n * wl).unwrap()), bits(&want.s), "s differs");
    assert_eq!(bits(&read_back::<f32>(ctx, s2, n * wl).unwrap()), bits(&want.s2), "s' differs");
    assert_eq!(read_back::<u32>(ctx, a, n).unwrap(), want.a, "actions differ");
    let rgd: Vec<[f32; 4]> = read_back(ctx, rgd, n).unwrap();
    for (i, v) in rgd.iter().enumerate() {
        let w = [want.r[i], want.gamma[i], want.done[i], 0.0];
        assert_eq!(v.map(f32::to_bits), w.map(f32::to_bits), "sample {i} (slot {}): [r, gamma, done, 0]", slots[i]);
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The small config of (b): N = 64, B = 64, window 8, the paper's net (3 x GRU 8, FC 64),
/// 200 iterations, learning from iteration 20 (181 updates), the ring of 50 steps wraps.
fn small(epsilon_end: f32) -> TrainConfig {
    TrainConfig {
        envs: 64,
        batch: 64,
        iterations: 200,
        learning_starts: 20,
        replay_steps: 50,
        target_sync: 50,
        log_every: 100,
        epsilon_start: 1.0,
        epsilon_end,
        epsilon_decay: 0.5,
        stop_after_optimal: 0,
        seed: 5,
        ..TrainConfig::default()
    }
}

fn task() -> TrainTask {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 128, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-20x20-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal }
}

struct Run {
    state: LearnerState,
    history: Vec<agent::MetricsRow>,
    device: (String, String),
}

fn run(device: Selected, cfg: &TrainConfig) -> Run {
    let task = task();
    let mut b = make_backend(device, cfg, &task).unwrap();
    let s = agent::train(cfg, &task, b.as_mut(), None, None, &mut |_| {}).unwrap();
    Run { state: b.learner_state().unwrap(), history: s.history, device: b.device() }
}

fn compare(name: &str, cfg: &TrainConfig) {
    let t0 = std::time::Instant::now();
    let g = run(Selected::Wgpu(Box::new(software())), cfg);
    let t1 = std::time::Instant::now();
    let c = run(Selected::Cpu, cfg);
    eprintln!("{name}: software {:.2} s, cpu {:.2} s", (t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64());
    assert_eq!(g.device.0, "software");
    assert_eq!(g.history.len(), c.history.len());
    for (rg, rc) in g.history.iter().zip(&c.history) {
        assert_eq!(
            (rg.iteration, rg.updates, rg.episodes),
            (rc.iteration, rc.updates, rc.episodes),
            "{name}: the trajectories diverged by iteration {} (episodes finished: gpu {} cpu {}){}",
            rg.iteration,
            rg.episodes,
            rc.episodes,
            if cfg.epsilon_end < 1.0 { "; with epsilon < 1 an argmax near-tie in the acting forward can do this legitimately" } else { "" }
        );
        assert_close(&format!("{name}: episode statistics at {}", rg.iteration), &[rg.success_rate, rg.mean_length, rg.mean_return], &[rc.success_rate, rc.mean_length, rc.mean_return], 1e-5);
        assert_close(&format!("{name}: loss, mean Q at {}", rg.iteration), &[rg.loss, rg.mean_q], &[rc.loss, rc.mean_q], 1e-4);
    }
    let (gs, cs) = (&g.state, &c.state);
    assert_eq!(gs.opt_steps, cs.opt_steps, "{name}: optimiser steps");
    assert_eq!(gs.opt_steps, 181);
    eprintln!(
        "{name}: worst relative error (assert_close's measure): main {:.2e}, target {:.2e}, Adam m {:.2e}, v {:.2e}",
        worst(&gs.main, &cs.main),
        worst(&gs.target, &cs.target),
        worst(&gs.adam_m, &cs.adam_m),
        worst(&gs.adam_v, &cs.adam_v)
    );
    assert_close(&format!("{name}: main parameters"), &gs.main, &cs.main, 1e-4);
    assert_close(&format!("{name}: target parameters"), &gs.target, &cs.target, 1e-4);
    assert_close(&format!("{name}: Adam m"), &gs.adam_m, &cs.adam_m, 1e-4);
    assert_close(&format!("{name}: Adam v"), &gs.adam_v, &cs.adam_v, 1e-4);
    // the parameters moved: the comparison is not of two copies of the initialisation
    let init = cfg.net_spec().init(cfg.seed);
    let moved = cs.main.iter().zip(&init).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(moved > 1e-2, "{name}: the parameters barely moved ({moved})");
}

/// The measure of `assert_close` (for the log): max |g - w| / max(|w|, 0.1 max|w|).
fn worst(got: &[f32], want: &[f32]) -> f64 {
    let floor = 0.1 * want.iter().map(|w| w.abs() as f64).fold(0.0, f64::max);
    got.iter().zip(want).map(|(g, w)| (*g as f64 - *w as f64).abs() / (w.abs() as f64).max(floor).max(1e-30)).fold(0.0, f64::max)
}

/// (b) epsilon = 1 throughout, hard target sync every 50 updates, Huber loss, Adam.
#[test]
fn training_on_the_software_adapter_reproduces_the_cpu_backend() {
    compare("epsilon 1, hard sync", &small(1.0));
}

/// (b) Polyak averaging (tau = 0.05 after every update), MSE loss, dropout 0.1, epsilon 1.
#[test]
fn training_with_polyak_and_dropout_reproduces_the_cpu_backend() {
    let cfg = TrainConfig { tau: 0.05, dropout: 0.1, loss: gridnav::nn::LossKind::Mse, ..small(1.0) };
    compare("epsilon 1, polyak, dropout", &cfg);
}

/// (b) epsilon decaying from 1 to 0.1 over the first 100 iterations: the greedy actions come
/// from the acting forward of each device (see the module doc on near-ties).
#[test]
fn training_with_greedy_actions_stays_on_the_same_trajectory() {
    compare("epsilon 1 -> 0.1", &small(0.1));
}
