//! The GPU-resident training backend (software adapter) against the CPU reference:
//! (a) the replay kernels (acting windows, batch gather) equal `Ring::act_window` /
//!     `Ring::sample_windows` / `Ring::gather` bit for bit on a ring filled by real env steps;
//! (b) end to end, 200 iterations from one seed (N = 64, B = 64, window 8, the paper's net,
//!     181 updates): the learner state (main, target, Adam m and v, step count) and the logged
//!     counters of both backends are compared: in lockstep (the Backend calls of `agent::train`
//!     in its order, both backends side by side), through `agent::train` itself, and after a
//!     resume.
//!
//! Tolerance of (b), and why. With epsilon = 1 every action comes from the counter hash, so
//! both backends step the same trajectories, fill the same ring and (the host draws the slots
//! from one seeded generator) learn from the same batches; the envs and the gather are exact
//! copies. What differs is the float summation order inside the forward, the BPTT backward
//! and the gradient reduction (about 1e-7 relative per update), carried through the Adam
//! updates. Adam divides by sqrt(v), so a gradient entry near zero can turn a rounding
//! difference into a visibly different step for that entry; `assert_close` judges entries
//! against max(|want|, 0.1 max|want|) of their tensor for that reason. The bound is 1e-4;
//! measured on lavapipe (printed with --nocapture): 1e-7 to 4e-6 on the parameters, below 6e-6
//! on the Adam moments.
//!
//! Two argmaxes are discrete and can legitimately differ when two Q-values are closer than the
//! devices' rounding difference: the greedy action (epsilon < 1) and a* = argmax Q_main(s') of
//! the double-DQN target. One flip of the latter changes that sample's target by
//! |Q_target(s', a1) - Q_target(s', a2)| and the Adam moments visibly (seen with this seed at
//! update 135, relative top-2 margin 6e-8: Adam m then differed by 4e-3 relative at the end).
//! The lockstep tests catch every flip: a differing action or TD target must come with a
//! near-tie (relative margin < 1e-4) in the CPU's Q, else the test fails; the GPU then takes
//! the CPU's action or learner state and the comparison goes on. The flips are printed and
//! at most 5 are accepted.

mod common;
use common::{bits, shipped_map, software, test_adapter};

use common::assert_close;
use gridnav::agent::gpu_backend::{GpuBackend, Layout};
use gridnav::agent::priority::Priorities;
use gridnav::agent::replay::Ring;
use gridnav::agent::train::ResumePoint;
use gridnav::agent::{self, make_backend, Backend, LearnerState, TrainConfig, TrainTask};
use gridnav::env::{EnvState, MapBank, Occupancy, Transition, OBS_DIM, PATCH_WORDS, ROUTE_WORD, VISIT_WORDS};
use gridnav::gpu::{kernel::read_back, DeviceKind, Selected};
use gridnav::map::pairs::PairTable;
use rand::SeedableRng;

/// (a) N = 320 envs, window 8, a ring of 12 steps per env stepped 41 times (it wraps 3 times),
/// collisions end episodes (no safe exploration), so episodes start all over the ring. The ring
/// is split over 7 bindings of 568 slots (100000 / 176 bytes), as a ring larger than one storage
/// binding is.
#[test]
fn act_window_and_gather_kernels_equal_the_ring_functions() {
    act_window_and_gather(0, 0, false);
}

/// (a) with an 11x11 occupancy patch and the route over it (rows of 11 + 121 + 8 floats, all four
/// patch words in use).
#[test]
fn act_window_and_gather_kernels_equal_the_ring_functions_with_the_occupancy_patch() {
    act_window_and_gather(11, 0, true);
}

/// (a) with a 3x3 occupancy patch and 7x7 visit marks (rows of 11 + 9 + 49 floats, both visit
/// words in use).
#[test]
fn act_window_and_gather_kernels_equal_the_ring_functions_with_visit_marks() {
    act_window_and_gather(3, 7, false);
}

fn act_window_and_gather(patch: u32, visits: u32, route: bool) {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 64, 3, 7).unwrap();
    let cfg = TrainConfig {
        envs: 320,
        replay_steps: 12,
        batch: 1024,
        safe_exploration: false,
        seed: 3,
        patch,
        visits,
        route,
        ..TrainConfig::default()
    };
    let env_cfg = cfg.env_config();
    let bank = MapBank::new(&[(&grid, &table)], &env_cfg).unwrap();
    let layout = Layout { ring_part_bytes: Some(100_000), ..Layout::default() };
    let mut b = GpuBackend::with_layout(software(), &bank, &cfg, &layout).unwrap();
    let ring: Ring = b.ring();
    assert_eq!((ring.envs, ring.rows, ring.window), (320, 12, 8));
    assert_eq!((b.env.ring.parts.len(), b.env.ring.layout.part_len), (7, 568));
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
    let occupancy = b.env.read_occupancy(ctx).unwrap();
    let tr: Vec<Transition> = b.env.read_ring(ctx).unwrap();
    let got = b.replay.read_windows(ctx).unwrap();
    let p = OBS_DIM + (patch * patch) as usize;
    let v = p + (visits * visits) as usize;
    let d = v + if route { 8 } else { 0 };
    assert_eq!((ring.patch, ring.visits, ring.route, ring.row_len(), b.spec().obs), (patch as usize, visits as usize, route, d, d));
    let wl = ring.window * d;
    let row_bits = |w: &[f32], floats: std::ops::Range<usize>| w.chunks(d).map(|r| r[floats.clone()].iter().sum::<f32>()).sum::<f32>();
    if patch == 11 {
        // the patch floats see obstacles and borders, in all four patch words
        let set = row_bits(&got, OBS_DIM..p);
        assert!(set > (ring.envs * ring.window) as f32, "acting windows: {set} patch floats set");
        assert!(tr.iter().filter(|t| t.occupancy[3] != 0 && t.next_occupancy[1] != 0).count() > 500, "few occupancy words set");
    }
    if visits > 0 {
        // every observation marks its own cell, and the walk more, in both visit words
        let set = row_bits(&got, p..v);
        assert!(set > 1.5 * (ring.envs * ring.window) as f32, "acting windows: {set} visit floats set");
        assert!(tr.iter().filter(|t| t.occupancy[5] != 0 && t.next_occupancy[4] != 0).count() > 100, "few visit words set");
    }
    if route {
        // every observation's route has a move on a cheapest route (0) and, near walls, blocked ones (1.0)
        let zeros = got.chunks(d).filter(|r| r[v..].contains(&0.0) && r.iter().any(|&x| x != 0.0)).count();
        let blocked = row_bits(&got, v..d);
        assert!(zeros > 1000 && blocked > 1000.0, "acting windows: {zeros} rows with a route, {blocked} route floats");
    }
    // patch words only with the patch on, visit words only with visit marks on, the route only with the route on
    let allowed = |o: &Occupancy| {
        (patch > 0 || o[..PATCH_WORDS] == [0; PATCH_WORDS])
            && (visits > 0 || o[PATCH_WORDS..ROUTE_WORD] == [0; VISIT_WORDS])
            && (route || o[ROUTE_WORD] == 0)
    };
    assert!(occupancy.iter().chain(tr.iter().map(|t| &t.occupancy)).all(allowed));
    let mut want = vec![0.0f32; ring.envs * wl];
    for e in 0..ring.envs {
        let s = &state[e];
        assert_eq!(s.iteration as u64, steps);
        let o = &obs[e * OBS_DIM..(e + 1) * OBS_DIM];
        ring.act_window(&tr, s.iteration as u64, e, s.step, o, occupancy[e], &mut want[e * wl..(e + 1) * wl]);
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

    // bad slots are errors, not panics or out-of-bounds reads on the device
    let e = b.learn(&slots[..3], &[], &[]).unwrap_err().to_string();
    assert!(e.contains("3 slots for a batch of 1024"), "{e}");
    let mut bad = slots.clone();
    bad[7] = (ring.rows * ring.envs) as u32;
    let e = b.learn(&bad, &[], &[]).unwrap_err().to_string();
    assert!(e.contains("ring slot 3840 is outside the ring of 3840 slots"), "{e}");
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
        // the defaults before 2026-12-17 (one-step targets, the learning rate decaying to 10%),
        // pinned so that a change of the defaults does not move these trajectories. With lr_end
        // 0.02 the 4-step run jumps apart at update ~70 in fc1.weight row 10 only (parameters
        // 1451-1452, a rarely active ReLU unit: Adam v ~5e-9), whose gradient differs by 9% in
        // that update and ends 1e-2 apart (all else within 3e-6): most likely one sample's
        // pre-activation of that unit at 0, active on one device only, a near-tie the test does
        // not detect (it detects those of the argmaxes).
        n_step: 1,
        lr_end: 0.1,
        ..TrainConfig::default()
    }
}

fn task() -> TrainTask {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 128, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-20x20-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal, movers: Vec::new() }
}

struct Run {
    state: LearnerState,
    history: Vec<agent::MetricsRow>,
    device: (String, String),
}

fn run(device: Selected, cfg: &TrainConfig) -> Run {
    run_from(device, cfg, None)
}

fn run_from(device: Selected, cfg: &TrainConfig, resume: Option<ResumePoint>) -> Run {
    let task = task();
    let mut b = make_backend(device, cfg, &task).unwrap();
    let s = agent::train(cfg, &task, b.as_mut(), None, resume, &mut |_| {}).unwrap();
    Run { state: b.learner_state().unwrap(), history: s.history, device: b.device() }
}

fn compare(name: &str, cfg: &TrainConfig) {
    let t0 = std::time::Instant::now();
    let g = run(Selected::Wgpu(Box::new(software())), cfg);
    let t1 = std::time::Instant::now();
    let c = run(Selected::Cpu, cfg);
    eprintln!("{name}: software {:.2} s, cpu {:.2} s", (t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64());
    assert_eq!(g.device.0, if test_adapter() == DeviceKind::Gpu { "gpu" } else { "software" });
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
        assert_close(
            &format!("{name}: episode statistics at {}", rg.iteration),
            &[rg.success_rate, rg.mean_length, rg.mean_return],
            &[rc.success_rate, rc.mean_length, rc.mean_return],
            1e-5,
        );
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

/// (b) through `agent::train` and `make_backend` (the real loop): Polyak averaging (tau = 0.05
/// after every update), MSE loss, advantage learning (action_gap 0.5), dropout 0.1, epsilon 1.
/// Deterministic; should a future change
/// of summation order make a TD-target argmax near-tie flip here, the lockstep tests below say
/// whether that is what happened.
#[test]
fn training_with_polyak_and_dropout_reproduces_the_cpu_backend() {
    let cfg = TrainConfig { tau: 0.05, dropout: 0.1, loss: gridnav::nn::LossKind::Mse, action_gap: 0.5, ..small(1.0) };
    compare("epsilon 1, polyak, advantage learning, dropout", &cfg);
}

/// Resume: the CPU backend's learner state after 100 of 200 iterations (Adam moments and step
/// count 81 included) loaded into both backends, which then train the second half from fresh
/// envs; the GPU backend's load and read-back are bit-exact, and both continue alike.
#[test]
fn resuming_from_a_cpu_state_continues_alike_on_both_backends() {
    let half = TrainConfig { iterations: 100, ..small(1.0) };
    let first = run(Selected::Cpu, &half);
    assert_eq!(first.state.opt_steps, 81);
    let point = |s: &LearnerState| ResumePoint { learner: s.clone(), iteration: 100, updates: 81, episodes: 0, wall_s: 0.0 };

    // load + read back, no training in between
    let task = task();
    let mut b = make_backend(Selected::Wgpu(Box::new(software())), &small(1.0), &task).unwrap();
    b.load_learner_state(&first.state).unwrap();
    let back = b.learner_state().unwrap();
    assert_eq!(back.opt_steps, first.state.opt_steps);
    for (what, g, w) in [
        ("main", &back.main, &first.state.main),
        ("target", &back.target, &first.state.target),
        ("m", &back.adam_m, &first.state.adam_m),
        ("v", &back.adam_v, &first.state.adam_v),
    ] {
        assert_eq!(bits(g), bits(w), "{what} after load");
    }
    drop(b);

    let cfg = small(1.0);
    let g = run_from(Selected::Wgpu(Box::new(software())), &cfg, Some(point(&first.state)));
    let c = run_from(Selected::Cpu, &cfg, Some(point(&first.state)));
    // the ring starts empty again: learning resumes after learning_starts, 81 + 81 updates
    assert_eq!((g.state.opt_steps, c.state.opt_steps), (162, 162));
    assert_eq!(g.history.iter().map(|r| r.episodes).collect::<Vec<_>>(), c.history.iter().map(|r| r.episodes).collect::<Vec<_>>());
    assert_close("resumed: main parameters", &g.state.main, &c.state.main, 1e-4);
    assert_close("resumed: Adam v", &g.state.adam_v, &c.state.adam_v, 1e-4);
}

/// What the lockstep run saw.
#[derive(Debug, Default)]
struct Lockstep {
    /// (iteration, env, relative top-2 margin of the CPU's Q) of acting argmax flips.
    act_flips: Vec<(u64, usize, f32)>,
    /// (update, sample, relative top-2 margin of the CPU's Q_main(s')) of TD-target flips.
    td_flips: Vec<(u64, usize, f32)>,
    /// Prioritised replay: the smallest importance weight given and the priority updates made.
    min_weight: f32,
    priority_updates: u64,
}

/// Relative margin between the best and the second best of `q`.
fn margin(q: &[f32]) -> f32 {
    let mut v = q.to_vec();
    v.sort_by(|a, b| b.total_cmp(a));
    (v[0] - v[1]) / v[0].abs().max(1e-3)
}

/// Below this relative top-2 margin an argmax may legitimately differ between devices.
const NEAR_TIE: f32 = 1e-4;

/// (b) the Backend calls of `agent::train` in its order (act, step, set_lr, draw + learn, sync),
/// on both backends at once, with every argmax flip caught and explained:
/// - acting: after each act the GPU's actions are read back; an env whose action differs must
///   have a near-tie in the CPU's Q (else the test fails), and gets the CPU's action;
/// - learning: after each update the GPU's TD targets are read back and compared with the CPU's;
///   a sample whose target differs beyond rounding must have a near-tie in Q_main(s') (else the
///   test fails); the GPU learner then takes the CPU's state (main, target, Adam) and goes on.
///
/// At the end everything is compared with the 1e-4 tolerance; the flips are printed.
fn lockstep(name: &str, cfg: &TrainConfig) -> Lockstep {
    use gridnav::agent::CpuBackend;
    use gridnav::env::EnvCpu;
    use gridnav::nn::{cpu, loss, CpuUpdater};
    let task = task();
    let (_, grid, table) = &task.maps[0];
    let env_cfg = cfg.env_config();
    let bank = MapBank::new(&[(grid, table)], &env_cfg).unwrap();
    let spec = cfg.net_spec();
    let mut g = GpuBackend::new(software(), &bank, cfg).unwrap();
    let mut c = CpuBackend::new(
        EnvCpu::new(bank, &env_cfg).unwrap(),
        CpuUpdater::new(&spec, cfg.update_config(), cfg.seed),
        cfg.reward_scale,
        cfg.n_step,
    );
    if cfg.priority_alpha > 0.0 {
        c = c.keep_losses();
    }
    let ring = g.ring();
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let mut out = Lockstep { min_weight: f32::INFINITY, ..Lockstep::default() };
    // prioritised replay: one set of priorities for both, from the CPU's per-sample losses
    // (which the GPU's must equal); the slots of the last update and whether it flipped
    let mut prio = (cfg.priority_alpha > 0.0).then(|| Priorities::new(ring.rows * ring.envs, cfg.priority_alpha, cfg.priority_eps));
    let mut previous: Option<(Vec<u32>, bool)> = None;
    let (mut updates, a) = (0u64, spec.actions);
    for it in 1..=cfg.iterations {
        let eps = cfg.epsilon(it - 1);
        g.act(eps).unwrap();
        c.act(eps).unwrap();
        if eps < 1.0 {
            g.flush();
            let ga = g.env.read_actions(&g.ctx).unwrap();
            if ga != c.env.actions {
                for e in (0..ga.len()).filter(|&e| ga[e] != c.env.actions[e]) {
                    let m = margin(&c.env.q[e * a..(e + 1) * a]);
                    assert!(
                        m < NEAR_TIE,
                        "{name}: iteration {it}, env {e}: gpu action {} cpu action {} with a clear Q margin {m:.2e}",
                        ga[e],
                        c.env.actions[e]
                    );
                    out.act_flips.push((it, e, m));
                }
                g.env.write_actions(&g.ctx, &c.env.actions).unwrap();
            }
        }
        g.step().unwrap();
        c.step().unwrap();
        if let Some(p) = prio.as_mut() {
            p.advance(&ring, it);
        }
        if it >= cfg.learning_starts && it % cfg.train_every == 0 {
            g.set_lr(cfg.lr_at(it));
            c.set_lr(cfg.lr_at(it));
            for _ in 0..cfg.updates {
                let (slots, weight) = match prio.as_ref() {
                    Some(p) => p.draw_weighted(&mut rng, cfg.batch, ring.valid_count(it), cfg.priority_beta_at(it)).unwrap(),
                    None => (ring.draw(&mut rng, it, cfg.batch), Vec::new()),
                };
                out.min_weight = weight.iter().cloned().fold(out.min_weight, f32::min);
                let batch = c.ring.gather(&c.env.ring, &slots, cfg.reward_scale);
                let l = &c.learner;
                let y = loss::td_target(&spec, &l.main, &l.target, &batch.s2, &batch.r, &batch.gamma, &batch.done);
                let q2 = cpu::forward(&spec, &l.main, &batch.s2, None);
                g.learn(&slots, &[], &weight).unwrap();
                c.learn(&slots, &[], &weight).unwrap();
                updates += 1;
                g.flush();
                let gy = g.learner.targets(&g.ctx).unwrap();
                let scale = y.iter().map(|v| v.abs()).fold(0.0f32, f32::max).max(1e-3);
                let mut flipped = false;
                for (i, (gv, cv)) in gy.iter().zip(&y).enumerate() {
                    if (gv - cv).abs() > 1e-5 * scale {
                        let m = margin(&q2[i * a..(i + 1) * a]);
                        assert!(
                            m < NEAR_TIE,
                            "{name}: update {updates}, sample {i}: TD target gpu {gv} cpu {cv} with a clear argmax margin {m:.2e}"
                        );
                        out.td_flips.push((updates, i, m));
                        flipped = true;
                    }
                }
                if flipped {
                    g.load_learner_state(&c.learner_state().unwrap()).unwrap();
                }
                if let Some(p) = prio.as_mut() {
                    let (gl, cl) = (g.previous_losses().unwrap(), c.previous_losses().unwrap());
                    match (gl, cl, previous.take()) {
                        (Some(gl), Some(cl), Some((drawn, was_flipped))) => {
                            if !was_flipped {
                                assert_close(&format!("{name}: per-sample losses of update {}", updates - 1), &gl, &cl, 1e-4);
                            }
                            p.update(&drawn, &cl, cfg.update_config().loss);
                            out.priority_updates += 1;
                        }
                        (None, None, prev) => assert!(prev.is_none(), "{name}: no losses of the update before {updates}"),
                        (gl, cl, _) => {
                            panic!("{name}: update {updates}: losses on one device only ({:?} / {:?})", gl.is_some(), cl.is_some())
                        }
                    }
                    previous = Some((slots, flipped));
                }
                if cfg.tau > 0.0 {
                    g.sync_target(Some(cfg.tau)).unwrap();
                    c.sync_target(Some(cfg.tau)).unwrap();
                } else if updates % cfg.target_sync == 0 {
                    g.sync_target(None).unwrap();
                    c.sync_target(None).unwrap();
                }
            }
        }
        if it % cfg.log_every == 0 {
            let (lg, lc) = (g.read_log().unwrap(), c.read_log().unwrap());
            assert_eq!((lg.episodes.episodes, lg.updates), (lc.episodes.episodes, lc.updates), "{name}: log at {it}");
            assert_close(&format!("{name}: loss, mean Q at {it}"), &[lg.loss, lg.mean_q], &[lc.loss, lc.mean_q], 1e-4);
        }
    }
    let (gs, cs) = (g.learner_state().unwrap(), c.learner_state().unwrap());
    eprintln!(
        "{name}: {updates} updates; acting flips {:?}; TD-target flips (update, sample, margin) {:?}; worst relative error: main {:.2e}, target {:.2e}, Adam m {:.2e}, v {:.2e}",
        out.act_flips,
        out.td_flips,
        worst(&gs.main, &cs.main),
        worst(&gs.target, &cs.target),
        worst(&gs.adam_m, &cs.adam_m),
        worst(&gs.adam_v, &cs.adam_v)
    );
    assert_eq!(gs.opt_steps, cs.opt_steps);
    assert_close(&format!("{name}: main parameters"), &gs.main, &cs.main, 1e-4);
    assert_close(&format!("{name}: target parameters"), &gs.target, &cs.target, 1e-4);
    assert_close(&format!("{name}: Adam m"), &gs.adam_m, &cs.adam_m, 1e-4);
    assert_close(&format!("{name}: Adam v"), &gs.adam_v, &cs.adam_v, 1e-4);
    // flips are rare events, not the rule: more would mean the devices drift apart
    assert!(out.act_flips.len() + out.td_flips.len() <= 5, "{name}: {out:?}");
    out
}

/// (b) lockstep, hard target sync every 50 updates, Huber loss, Adam with the lr schedule,
/// epsilon decaying from 1 to 0.1 over the first 100 iterations (greedy actions after that).
#[test]
fn lockstep_training_with_hard_sync_and_greedy_actions_matches_the_cpu_backend() {
    lockstep("lockstep, hard sync, epsilon 1 -> 0.1", &small(0.1));
}

/// (b) lockstep with 4-step targets (n-step returns over episode ends, truncations and new
/// episodes in the ring), otherwise as the hard-sync test above.
#[test]
fn lockstep_training_with_four_step_targets_matches_the_cpu_backend() {
    lockstep("lockstep, n_step 4", &TrainConfig { n_step: 4, ..small(0.1) });
}

/// (b) lockstep with prioritised replay (alpha 0.6, beta 0.4 rising to 1, 3-step targets):
/// both backends learn from the same prioritised draws with importance weights, and the GPU's
/// per-sample losses, read one update late, equal the CPU's.
#[test]
fn lockstep_training_with_prioritised_replay_matches_the_cpu_backend() {
    let out = lockstep("lockstep, prioritised replay", &TrainConfig { priority_alpha: 0.6, n_step: 3, ..small(0.1) });
    // 181 updates, the first one's losses come with the second
    assert_eq!(out.priority_updates, 180);
    assert!(out.min_weight < 0.5, "the importance weights stayed near 1 (smallest {})", out.min_weight);
}

/// (b) lockstep, epsilon 1, hard sync: the configuration in which a TD-target argmax near-tie
/// (relative margin 6e-8 at update 135) was seen to flip with this seed.
#[test]
fn lockstep_training_with_epsilon_one_matches_the_cpu_backend() {
    lockstep("lockstep, hard sync, epsilon 1", &small(1.0));
}
