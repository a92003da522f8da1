//! n-step double-DQN targets from the replay ring (issue 11, item 2):
//! (a) a hand-built ring (known rewards, gammas, terminal and truncated flags, episode starts
//!     before the ring, auto-resets, one reset without a flag) against a brute-force
//!     recomputation from the full history, for every drawable sample and n_step in 1..=16;
//! (b) n_step = 1 is today's one-step gather bit for bit (the function as it was before n-step
//!     targets, frozen below) on rings filled by real env steps;
//! (c) the GPU gather kernel (software adapter) equals `Ring::gather` bit for bit for n_step = 1,
//!     3 and 8, with collisions ending episodes and with collisions staying, many terminations
//!     and truncations, B = 1024 samples (more than one workgroup);
//! (d) a short training run with n_step = 4 on the default map, on the cpu and software devices.

mod common;
use common::{assert_same_batch, bits, ring_of, shipped_map, software, window_of};

use gridnav::agent::gpu_backend::{GpuBackend, Layout};
use gridnav::agent::replay::Ring;
use gridnav::agent::{self, make_backend, Backend, TrainConfig, TrainTask};
use gridnav::env::{Collision, EnvConfig, EnvCpu, MapBank, Transition, OBS_DIM};
use gridnav::gpu::{kernel::read_back, replay::ReplayGpu, Selected};
use gridnav::map::pairs::PairTable;
use gridnav::map::Preset;
use gridnav::nn::Batch;
use rand::{RngExt, SeedableRng};

// ---------------------------------------------------------------------------------------------
// (a) the hand-built ring

const ENVS: usize = 4;
const ROWS: usize = 24;
const WINDOW: usize = 3;
/// Steps written: the ring of 24 rows wraps twice, so its slots hold steps 36..=59.
const K: usize = 60;

#[derive(Clone, Copy, PartialEq)]
enum End {
    Terminal,
    Truncated,
}

/// The script of one env: the step-in-episode at k = 0, the ends (the transition at step k ends
/// its episode; the env auto-resets after it), and new episodes that begin without the previous
/// transition being flagged (a reset from outside the episode, e.g. a new map).
struct Script {
    t0: u32,
    ends: &'static [(usize, End)],
    resets: &'static [usize],
}

const SCRIPTS: [Script; ENVS] = [
    // a 1-step episode at 42, truncations at 47 and 55, the last written transition terminal
    Script {
        t0: 0,
        ends: &[
            (29, End::Terminal),
            (41, End::Terminal),
            (42, End::Terminal),
            (47, End::Truncated),
            (55, End::Truncated),
            (59, End::Terminal),
        ],
        resets: &[],
    },
    // one long episode that began before the ring: never cut
    Script { t0: 40, ends: &[], resets: &[] },
    // a truncation, a reset without a flag, three 1-step episodes in a row, a late truncation
    Script {
        t0: 7,
        ends: &[(39, End::Truncated), (50, End::Terminal), (51, End::Terminal), (52, End::Terminal), (57, End::Truncated)],
        resets: &[44],
    },
    // an episode that begins inside the ring (after a truncation at 35) and is truncated at 53
    Script { t0: 3, ends: &[(35, End::Truncated), (53, End::Truncated)], resets: &[] },
];

/// One transition of the history, with the episode it belongs to.
struct Step {
    tr: Transition,
    episode: usize,
}

/// The full history [env][k] of the scripts (the ring keeps only the last ROWS steps of it):
/// distinct observations, next observations, rewards, gammas and actions per (k, e).
fn history() -> Vec<Vec<Step>> {
    SCRIPTS
        .iter()
        .enumerate()
        .map(|(e, script)| {
            let (mut t, mut episode) = (script.t0, 0usize);
            let mut out: Vec<Step> = Vec::with_capacity(K);
            for k in 0..K {
                if script.resets.contains(&k) {
                    (t, episode) = (0, episode + 1);
                }
                let end = script.ends.iter().find(|(at, _)| *at == k).map(|(_, end)| *end);
                let base = (1000 * e + 10 * k) as f32;
                let tr = Transition {
                    obs: std::array::from_fn(|c| base + c as f32 / 16.0),
                    next_obs: std::array::from_fn(|c| -(base + c as f32 / 16.0) - 0.5),
                    action: ((k + e) % 8) as u32,
                    reward: ((k * 7 + e * 3) % 11) as f32 * 0.37 - 1.5,
                    gamma: [0.99, 0.9, 0.5, 0.975][(k + e) % 4],
                    terminal: (end == Some(End::Terminal)) as u32,
                    truncated: (end == Some(End::Truncated)) as u32,
                    step: t,
                    ..Default::default()
                };
                out.push(Step { tr, episode });
                if end.is_some() {
                    (t, episode) = (0, episode + 1);
                } else {
                    t += 1;
                }
            }
            out
        })
        .collect()
}

/// What a sample should hold, recomputed from the history by walking forward one step at a
/// time: (R * scale, G, done, s, s', transitions taken, how the walk stopped).
struct Expected {
    r: f32,
    gamma: f32,
    done: f32,
    action: u32,
    s: Vec<f32>,
    s2: Vec<f32>,
    taken: usize,
    stop: Stop,
}

#[derive(Debug, PartialEq)]
enum Stop {
    Full,
    Terminal,
    Truncated,
    NewEpisode,
}

fn expected(hist: &[Step], k: usize, n_step: usize, scale: f32) -> Expected {
    let episode = hist[k].episode;
    let (mut ret, mut disc, mut last, mut stop) = (0.0f32, 1.0f32, k, Stop::Full);
    for (j, step) in hist[k..k + n_step].iter().enumerate() {
        if step.episode != hist[last].episode {
            stop = Stop::NewEpisode;
            break;
        }
        ret += disc * step.tr.reward;
        disc *= step.tr.gamma;
        last = k + j;
        if step.tr.terminal == 1 {
            stop = Stop::Terminal;
            break;
        }
        if step.tr.truncated == 1 {
            stop = Stop::Truncated;
            break;
        }
    }
    // the observations of an episode up to a step: o_t of its steps from the episode's start
    let obs_until = |at: usize| -> Vec<[f32; OBS_DIM]> {
        let ep = hist[at].episode;
        let first = (0..=at).rev().take_while(|&i| hist[i].episode == ep).last().unwrap();
        hist[first..=at].iter().map(|s| s.tr.obs).collect()
    };
    let mut after = obs_until(last);
    after.push(hist[last].tr.next_obs);
    assert_eq!(hist[last].episode, episode);
    Expected {
        r: ret * scale,
        gamma: disc,
        done: hist[last].tr.terminal as f32,
        action: hist[k].tr.action,
        s: window_of(&obs_until(k), WINDOW),
        s2: window_of(&after, WINDOW),
        taken: last - k + 1,
        stop,
    }
}

/// (a) every drawable sample of the hand-built ring, for every n_step the ring allows.
#[test]
fn n_step_targets_equal_a_brute_force_walk_over_the_history() {
    let hist = history();
    let tr = ring_of(&hist, ROWS, |s| s.tr);
    let scale = 0.01;
    let mut seen = std::collections::HashMap::new();
    for n_step in 1..=16 {
        let ring = Ring { envs: ENVS, rows: ROWS, window: WINDOW, n_step, patch: 0, visits: 0, route: false };
        // drawable: the window of s still in the ring (k - (WINDOW - 1) >= K - ROWS) and the
        // n_step transitions from k written (k + n_step - 1 <= K - 1)
        let (lo, hi) = (K + WINDOW - 1 - ROWS, K - n_step);
        assert_eq!(ring.valid_steps(K as u64), Some((lo as u64, hi as u64)), "n_step {n_step}");
        let samples: Vec<(usize, usize)> = (lo..=hi).flat_map(|k| (0..ENVS).map(move |e| (k, e))).collect();
        let slots: Vec<u32> = samples.iter().map(|&(k, e)| ring.slot(k as u64, e) as u32).collect();
        let batch = ring.gather(&tr, &slots, scale);
        let wl = WINDOW * OBS_DIM;
        for (i, &(k, e)) in samples.iter().enumerate() {
            let want = expected(&hist[e], k, n_step, scale);
            let what = format!("n_step {n_step}, env {e}, step {k} ({:?} after {} of {n_step})", want.stop, want.taken);
            assert_eq!(batch.r[i].to_bits(), want.r.to_bits(), "{what}: R * scale {} vs {}", batch.r[i], want.r);
            assert_eq!(batch.gamma[i].to_bits(), want.gamma.to_bits(), "{what}: G {} vs {}", batch.gamma[i], want.gamma);
            assert_eq!(batch.done[i], want.done, "{what}: done");
            assert_eq!(batch.a[i], want.action, "{what}: action");
            assert_eq!(bits(&batch.s[i * wl..(i + 1) * wl]), bits(&want.s), "{what}: s");
            assert_eq!(bits(&batch.s2[i * wl..(i + 1) * wl]), bits(&want.s2), "{what}: s'");
            assert_eq!(ring.n_step_target(&tr, slots[i] as usize).taken, want.taken, "{what}: transitions taken");
            *seen.entry((n_step, format!("{:?}", want.stop))).or_insert(0usize) += 1;
        }
    }
    // the script reaches every way a walk stops, at small and large n
    for n_step in [3, 8] {
        for stop in ["Full", "Terminal", "Truncated", "NewEpisode"] {
            assert!(seen.get(&(n_step, stop.to_string())).copied().unwrap_or(0) > 0, "n_step {n_step}: no walk stopped by {stop}");
        }
    }

    // a few by hand, n_step = 3, scale 0.01 (rewards r(k, e) = ((7 k + 3 e) mod 11) 0.37 - 1.5,
    // gammas g(k, e) = [0.99, 0.9, 0.5, 0.975][(k + e) mod 4])
    let ring = Ring { envs: ENVS, rows: ROWS, window: WINDOW, n_step: 3, patch: 0, visits: 0, route: false };
    let r = |k: usize, e: usize| ((k * 7 + e * 3) % 11) as f32 * 0.37 - 1.5;
    let g = |k: usize, e: usize| [0.99f32, 0.9, 0.5, 0.975][(k + e) % 4];
    let one = |k: usize, e: usize| ring.gather(&tr, &[ring.slot(k as u64, e) as u32], scale);
    // env 0 step 46: 46, then 47 (truncated): bootstraps from o_48 of the cut episode
    let b = one(46, 0);
    assert_eq!((b.r[0], b.gamma[0], b.done[0]), ((r(46, 0) + g(46, 0) * r(47, 0)) * scale, g(46, 0) * g(47, 0), 0.0));
    assert_eq!(&b.s2[2 * OBS_DIM..], &hist[0][47].tr.next_obs[..]);
    // env 0 step 40: 40, 41 (terminal): no bootstrap
    let b = one(40, 0);
    assert_eq!((b.r[0], b.gamma[0], b.done[0]), ((r(40, 0) + g(40, 0) * r(41, 0)) * scale, g(40, 0) * g(41, 0), 1.0));
    // env 0 step 42: a 1-step episode, terminal at once; s = 0 0 o_42, s' = 0 o_42 o'_42
    let b = one(42, 0);
    assert_eq!((b.r[0], b.gamma[0], b.done[0]), (r(42, 0) * scale, g(42, 0), 1.0));
    assert_eq!(&b.s[..2 * OBS_DIM], &[0.0; 2 * OBS_DIM][..]);
    assert_eq!(&b.s2[..OBS_DIM], &[0.0; OBS_DIM][..]);
    // env 1 step 50: three full steps of the long episode
    let b = one(50, 1);
    let want = (r(50, 1) + g(50, 1) * r(51, 1)) + (g(50, 1) * g(51, 1)) * r(52, 1);
    assert_eq!((b.r[0], b.gamma[0], b.done[0]), (want * scale, g(50, 1) * g(51, 1) * g(52, 1), 0.0));
    assert_eq!(b.s2, [hist[1][51].tr.obs, hist[1][52].tr.obs, hist[1][52].tr.next_obs].concat());
    // env 2 step 43: the new episode at 44 begins without a flag: one step, bootstrapped
    let b = one(43, 2);
    assert_eq!((b.r[0], b.gamma[0], b.done[0]), (r(43, 2) * scale, g(43, 2), 0.0));
}

// ---------------------------------------------------------------------------------------------
// (b) n_step = 1 against today's one-step gather

/// The one-step learning batch exactly as `Ring::gather` computed it before n-step targets
/// (kept here unchanged as the reference): s before the transition, s' after it, r * scale,
/// gamma and terminal of the transition itself.
fn one_step_gather_before_n_step(ring: &Ring, tr: &[Transition], slots: &[u32], reward_scale: f32) -> Batch {
    let n = ring.window;
    let wl = n * OBS_DIM;
    let cap = ring.rows * ring.envs;
    let mut batch = Batch {
        s: vec![0.0; slots.len() * wl],
        a: vec![],
        r: vec![],
        gamma: vec![],
        done: vec![],
        s2: vec![0.0; slots.len() * wl],
        weight: vec![],
    };
    for (b, &slot) in slots.iter().enumerate() {
        let slot = slot as usize;
        let back = |i: usize| (slot + cap - (i % ring.rows) * ring.envs) % cap;
        let t = tr[slot].step as usize;
        let (s, s2) = (&mut batch.s[b * wl..(b + 1) * wl], &mut batch.s2[b * wl..(b + 1) * wl]);
        for i in 0..n.min(t + 1) {
            s[(n - 1 - i) * OBS_DIM..(n - i) * OBS_DIM].copy_from_slice(&tr[back(i)].obs);
        }
        s2[(n - 1) * OBS_DIM..].copy_from_slice(&tr[slot].next_obs);
        for i in 1..n.min(t + 2) {
            s2[(n - 1 - i) * OBS_DIM..(n - i) * OBS_DIM].copy_from_slice(&tr[back(i - 1)].obs);
        }
        batch.a.push(tr[slot].action);
        batch.r.push(tr[slot].reward * reward_scale);
        batch.gamma.push(tr[slot].gamma);
        batch.done.push(tr[slot].terminal as f32);
    }
    batch
}

/// (b) 256 envs x 20 rows stepped 47 times with half-random actions (no safe exploration, step
/// limit 6: many terminations and truncations), both collision rules, every slot of the ring drawn.
#[test]
fn one_step_targets_are_todays_batches_bit_for_bit() {
    for collision in [Collision::End, Collision::Stay] {
        let grid = gridnav::env::bench::random_grid(20, 20, 0.2, 7);
        let table = PairTable::random(&grid, 256, 3, 7).unwrap();
        let mut cfg = EnvConfig::new(256, Preset::Clearance);
        (cfg.capacity, cfg.step_limit, cfg.collision, cfg.safe_exploration) = (256 * 20, Some(6), collision, false);
        let bank = MapBank::new(&[(&grid, &table)], &cfg).unwrap();
        let mut env = EnvCpu::new(bank, &cfg).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        env.q = (0..256 * 8).map(|_| rng.random::<f32>()).collect();
        env.set_epsilon(0.5);
        env.run(47, true);
        let (terminal, truncated) =
            (env.ring.iter().filter(|t| t.terminal == 1).count(), env.ring.iter().filter(|t| t.truncated == 1).count());
        // a collision that stays leaves the observation as it was and goes on
        let stayed = env.ring.iter().filter(|t| t.obs == t.next_obs && t.terminal == 0).count();
        let what = format!("{collision:?}: {terminal} terminal, {truncated} truncated, {stayed} stayed transitions");
        eprintln!("{what}");
        match collision {
            Collision::End => assert!(terminal > 100 && truncated > 100, "{what}"),
            Collision::Stay => assert!(truncated > 100 && stayed > 100, "{what}"),
        }
        let ring = Ring { envs: 256, rows: 20, window: 8, n_step: 1, patch: 0, visits: 0, route: false };
        let slots: Vec<u32> = (0..(256 * 20) as u32).collect();
        for scale in [0.01, 1.0, 0.37] {
            let what = format!("{collision:?}, reward scale {scale}");
            assert_same_batch(
                &what,
                &ring.gather(&env.ring, &slots, scale),
                &one_step_gather_before_n_step(&ring, &env.ring, &slots, scale),
            );
        }
    }
    // and on the hand-built ring
    let tr = ring_of(&history(), ROWS, |s| s.tr);
    let ring = Ring { envs: ENVS, rows: ROWS, window: WINDOW, n_step: 1, patch: 0, visits: 0, route: false };
    let slots: Vec<u32> = (0..(ENVS * ROWS) as u32).collect();
    assert_same_batch("hand-built ring", &ring.gather(&tr, &slots, 0.01), &one_step_gather_before_n_step(&ring, &tr, &slots, 0.01));
}

// ---------------------------------------------------------------------------------------------
// (c) the GPU gather kernel

/// (c) N = 320 envs, window 8, a ring of 24 steps per env stepped 61 times (it wraps), split over
/// 5 bindings; random actions without safe exploration and a step limit of 12, so episodes end
/// all over the ring by collisions (collision = end), the goal and truncation. For n_step = 1, 3
/// and 8: up to 256 samples whose walk ends terminal, up to 256 whose walk ends truncated, then
/// uniform draws.
#[test]
fn gpu_gather_equals_the_ring_gather_for_n_step_targets() {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 64, 3, 7).unwrap();
    for collision in [Collision::End, Collision::Stay] {
        let cfg = TrainConfig {
            envs: 320,
            replay_steps: 24,
            batch: 1024,
            safe_exploration: false,
            step_limit: 12,
            collision,
            seed: 3,
            ..TrainConfig::default()
        };
        let bank = MapBank::new(&[(&grid, &table)], &cfg.env_config()).unwrap();
        let layout = Layout { ring_part_bytes: Some(200_000), ..Layout::default() };
        let mut b = GpuBackend::with_layout(software(), &bank, &cfg, &layout).unwrap();
        assert!(b.env.ring.parts.len() > 1, "the ring is split");
        let steps = 61u64;
        for _ in 0..steps {
            b.act(1.0).unwrap();
            b.step().unwrap();
        }
        b.flush();
        let tr: Vec<Transition> = b.env.read_ring(&b.ctx).unwrap();
        for n_step in [1, 3, 8] {
            let what = format!("{collision:?}, n_step {n_step}");
            let replay = ReplayGpu::new(&b.ctx, &b.env, &b.learner, cfg.reward_scale, n_step).unwrap();
            let ring = replay.ring;
            assert_eq!((ring.envs, ring.rows, ring.window, ring.n_step), (320, 24, 8, n_step));
            let (lo, hi) = ring.valid_steps(steps).unwrap();
            let all: Vec<u32> = (lo..=hi).flat_map(|k| (0..ring.envs).map(move |e| ring.slot(k, e) as u32)).collect();
            let target = |s: u32| ring.n_step_target(&tr, s as usize);
            let mut slots: Vec<u32> = all.iter().copied().filter(|&s| target(s).terminal == 1).take(256).collect();
            slots.extend(all.iter().copied().filter(|&s| tr[target(s).last].truncated == 1).take(256));
            let mut rng = rand::rngs::StdRng::seed_from_u64(11 + n_step as u64);
            slots.extend(ring.draw(&mut rng, steps, cfg.batch - slots.len()));
            let targets: Vec<_> = slots.iter().map(|&s| target(s)).collect();
            let count =
                |f: &dyn Fn(usize, &gridnav::agent::replay::NStep) -> bool| targets.iter().enumerate().filter(|(i, t)| f(*i, t)).count();
            // walks through a collision that stays (the observation stays as it was)
            let stays = |i: usize, t: &gridnav::agent::replay::NStep| {
                (0..t.taken).any(|j| {
                    let x = &tr[(slots[i] as usize + j * ring.envs) % tr.len()];
                    x.obs == x.next_obs && x.terminal == 0
                })
            };
            let (ended, cut, full, stayed) = (
                count(&|_, t| t.terminal == 1),
                count(&|_, t| tr[t.last].truncated == 1),
                count(&|_, t| t.taken == n_step),
                count(&|i, t| t.taken > 1 && stays(i, t)),
            );
            let what = format!("{what}: {ended} samples end terminal, {cut} truncated, {full} take all {n_step} transitions, {stayed} stay in a collision and go on");
            eprintln!("{what}");
            assert!(cut > 50 && full > 20, "{what}");
            match collision {
                Collision::End => assert!(ended > 50, "{what}"),
                Collision::Stay => assert!(n_step == 1 || stayed > 50, "{what}"),
            }
            assert!(slots.iter().any(|&s| (s as usize) < ring.envs * (ring.window - 1)), "{what}: no window wraps around row 0");
            if n_step > 1 {
                assert!(slots.iter().zip(&targets).any(|(&s, t)| t.last < s as usize), "{what}: no walk wraps around row 0");
            }

            replay.run_gather(&b.ctx, &slots).unwrap();
            let want = ring.gather(&tr, &slots, cfg.reward_scale);
            let [s, s2, a, rgd] = b.learner.batch_buffers();
            let (ctx, n, wl) = (&b.ctx, cfg.batch, ring.window * OBS_DIM);
            let rgd: Vec<[f32; 4]> = read_back(ctx, rgd, n).unwrap();
            let got = Batch {
                s: read_back(ctx, s, n * wl).unwrap(),
                s2: read_back(ctx, s2, n * wl).unwrap(),
                a: read_back(ctx, a, n).unwrap(),
                r: rgd.iter().map(|v| v[0]).collect(),
                gamma: rgd.iter().map(|v| v[1]).collect(),
                done: rgd.iter().map(|v| v[2]).collect(),
                weight: Vec::new(),
            };
            assert!(rgd.iter().all(|v| v[3] == 0.0), "{what}: rgd[3]");
            assert_same_batch(&what, &got, &want);
        }
    }
}

/// (c) a ring too short for the window and n_step, or n_step out of range: refused.
#[test]
fn replay_kernels_refuse_a_ring_too_short_for_the_n_step() {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 16, 3, 7).unwrap();
    let cfg = TrainConfig { envs: 64, replay_steps: 12, batch: 64, ..TrainConfig::default() };
    let bank = MapBank::new(&[(&grid, &table)], &cfg.env_config()).unwrap();
    let b = GpuBackend::new(software(), &bank, &cfg).unwrap();
    // window 8: 12 rows allow n_step <= 5
    assert!(ReplayGpu::new(&b.ctx, &b.env, &b.learner, 0.01, 5).is_ok());
    for (n_step, needle) in [(6, "holds 12 steps per env, fewer than window + n_step - 1 = 13"), (0, "n_step = 0 is outside 1..=16")] {
        let e = ReplayGpu::new(&b.ctx, &b.env, &b.learner, 0.01, n_step).err().expect("refused").to_string();
        assert!(e.contains(needle), "{e}");
    }
}

// ---------------------------------------------------------------------------------------------
// (d) training with n-step targets

fn default_map_task() -> TrainTask {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 128, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-20x20-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal, movers: Vec::new() }
}

/// (d) 300 iterations of the default config with n_step = 4 on both devices: the run completes
/// with 201 updates and finite losses, and with epsilon = 1 (actions from the counter hash) both
/// devices step the same episodes, learn from the same batches (the host draws the slots, the
/// gathers agree bit for bit) and end with the same parameters up to the float drift of the
/// forward and backward passes (the tolerance and its reasons: tests/train_parity.rs).
#[test]
fn training_with_four_step_targets_runs_on_cpu_and_software() {
    let cfg = TrainConfig { n_step: 4, iterations: 300, log_every: 100, epsilon_end: 1.0, stop_after_optimal: 0, ..TrainConfig::default() };
    let task = default_map_task();
    let mut runs = Vec::new();
    for device in [Selected::Cpu, Selected::Wgpu(Box::new(software()))] {
        let mut b = make_backend(device, &cfg, &task).unwrap();
        let s = agent::train(&cfg, &task, b.as_mut(), None, None, &mut |_| {}).unwrap();
        let name = b.device().0;
        assert_eq!((s.iterations, s.updates), (300, 201), "{name}");
        assert!(s.history.iter().skip(1).all(|r| r.loss.is_finite() && r.loss > 0.0), "{name}: losses");
        let moved =
            b.learner_state().unwrap().main.iter().zip(&cfg.net_spec().init(cfg.seed)).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(moved > 1e-2, "{name}: the parameters barely moved ({moved})");
        let state = b.learner_state().unwrap();
        runs.push((s.history.iter().map(|r| (r.iteration, r.updates, r.episodes)).collect::<Vec<_>>(), state));
    }
    assert_eq!(runs[0].0, runs[1].0, "cpu and software stepped different episodes");
    let ((_, c), (_, g)) = (&runs[0], &runs[1]);
    assert_eq!(c.opt_steps, g.opt_steps);
    common::assert_close("main parameters", &g.main, &c.main, 1e-4);
    common::assert_close("target parameters", &g.target, &c.target, 1e-4);
    common::assert_close("Adam m", &g.adam_m, &c.adam_m, 1e-4);
    common::assert_close("Adam v", &g.adam_v, &c.adam_v, 1e-4);
}
