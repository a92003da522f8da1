//! Hindsight goal relabelling in the replay gather (issue 11, item 2; src/agent/replay.rs,
//! module doc):
//! (a) a hand-built ring: 6 envs stepped 60 times by the env's own `step_one` on a 10 x 10 map
//!     with the `clearance` reward field, scripted actions (greedy towards the goal or fixed,
//!     colliding ones included), step limit 9, scripted resets without a flag, both collision
//!     rules. Every drawable sample with every offset, for n_step 1, 2, 3, 5 and 8, against a
//!     brute force: the goal g' found by walking the history's episodes, then every transition
//!     re-simulated by `step_one` from its recorded state with the goal moved to g' (rewards,
//!     discounts, terminal flags and observations as the env itself gives them for g'), and
//!     with 3x3 visit marks on: every row's visit floats those of the cells its episode had
//!     visited, recomputed from the history's positions (relabelling keeps them);
//! (b) the host draw: fraction and offsets, never past the ring head; fraction 0 draws nothing
//!     and the relabel-free gather is today's batch bit for bit;
//! (c) the GPU gather (software adapter) equals the CPU gather bit for bit with relabelling on,
//!     B = 1024 samples (more than one workgroup), n_step 1, 3, 8, both collision rules;
//! (d) short training runs with relabelling on, cpu and software devices; config errors.

mod common;
use common::{assert_same_batch, bits, ring_of, shipped_map, software, window_of};

use gridnav::agent::gpu_backend::{GpuBackend, Layout};
use gridnav::agent::replay::{GoalRule, Ring, GOAL_OBS, NO_RELABEL};
use gridnav::agent::{self, make_backend, Backend, TrainConfig, TrainTask};
use gridnav::env::route::route_floats;
use gridnav::env::{
    pack_pos, reset_env, start_visits, step_one, unpack_pos, visit_words, Collision, EnvConfig, EnvCpu, EnvState, EnvStats, MapBank,
    StepParams, Transition, OBS_DIM, ROUTE_WORD,
};
use gridnav::gpu::{kernel::read_back, replay::ReplayGpu, Selected};
use gridnav::map::pairs::PairTable;
use gridnav::map::{Preset, ACTIONS};
use gridnav::nn::Batch;
use rand::SeedableRng;

// ---------------------------------------------------------------------------------------------
// (a) the hand-built ring

const ENVS: usize = 6;
const ROWS: usize = 24;
const WINDOW: usize = 3;
/// Steps written: the ring wraps twice, its slots hold steps 36..=59.
const K: usize = 60;
/// Most transitions walked for a relabelled goal.
const HORIZON: u32 = 8;
const SCALE: f32 = 0.01;
/// Side of the visit marks the world's env keeps (rows of 11 + 9 floats in test (a)).
const VISITS: u32 = 3;
/// Floats per window row in test (a).
const ROW: usize = OBS_DIM + (VISITS * VISITS) as usize;
/// Steps at which env e restarts its episode from outside (no flag on the transition before).
const RESETS: [&[usize]; ENVS] = [&[], &[40], &[45, 52], &[], &[38, 50], &[55]];

/// One step of the history: the env's state before it, the transition it wrote, its episode.
struct Step {
    before: EnvState,
    tr: Transition,
    episode: usize,
}

struct World {
    bank: MapBank,
    p: StepParams,
    hist: Vec<Vec<Step>>,
}

/// The scripted action of env `e` at step `k` in state `s`: mostly the legal move that brings
/// the robot closest to its goal, every third step or so a fixed action that may collide.
fn scripted_action(bank: &MapBank, s: &EnvState, k: usize, e: usize) -> u32 {
    if (k * 31 + e * 17) % 10 < 3 {
        return ((k * 5 + e * 3) % 8) as u32;
    }
    let rays = bank.cell(s.map, s.x, s.y).rays;
    let dist = |a: usize| {
        let (dx, dy) = ACTIONS[a];
        let (nx, ny) = (s.x as i32 + dx - s.gx as i32, s.y as i32 + dy - s.gy as i32);
        nx * nx + ny * ny
    };
    (0..8).filter(|&a| (rays >> (4 * a)) & 15 != 0).min_by_key(|&a| dist(a)).unwrap_or(0) as u32
}

fn world(collision: Collision) -> World {
    let grid = gridnav::env::bench::random_grid(10, 10, 0.15, 5);
    let table = PairTable::random(&grid, 32, 2, 5).unwrap();
    let mut cfg = EnvConfig::new(ENVS, Preset::Clearance);
    (cfg.capacity, cfg.step_limit, cfg.collision, cfg.goal_scale, cfg.seed) = (ENVS * ROWS, Some(9), collision, 6.0, 17);
    cfg.visits = VISITS;
    let bank = MapBank::new(&[(&grid, &table)], &cfg).unwrap();
    let p = StepParams::of_bank(&cfg, &bank);
    let mut hist = Vec::new();
    for (e, resets) in RESETS.iter().enumerate() {
        let mut s = reset_env(&bank, cfg.seed, e as u32, 0, 0);
        let (mut st, mut obs, mut episode) = (EnvStats::default(), [0.0; OBS_DIM], 0);
        let mut visited = vec![0; visit_words(&bank)];
        start_visits(&mut visited, bank.stride, &s);
        let mut steps = Vec::with_capacity(K);
        for k in 0..K {
            if resets.contains(&k) {
                s = reset_env(&bank, cfg.seed ^ 99, e as u32, k as u32, 0);
                start_visits(&mut visited, bank.stride, &s);
                episode += 1;
            }
            let before = s;
            let mut tr = Transition::default();
            let a = scripted_action(&bank, &before, k, e);
            step_one(&bank, &p, e as u32, &mut s, &mut st, a, &mut obs, &mut [0; gridnav::env::OCC_WORDS], &mut visited, &mut tr);
            steps.push(Step { before, tr, episode });
            if tr.terminal == 1 || tr.truncated == 1 {
                episode += 1;
            }
        }
        hist.push(steps);
    }
    World { bank, p, hist }
}

/// What a relabelled sample should hold, from the history alone.
#[derive(Debug)]
struct Expected {
    goal: (u32, u32),
    /// Offset (from k) of the transition whose next cell is the goal.
    achieved_at: usize,
    r: f32,
    gamma: f32,
    done: f32,
    s: Vec<f32>,
    s2: Vec<f32>,
    taken: usize,
    /// Whether the n-step walk ended by reaching the relabelled goal.
    reached: bool,
}

/// The brute force for the sample at step k of env e's history with offset j: None when the
/// sample is not relabelled (nothing walked moved).
fn expected(w: &World, hist: &[Step], e: usize, k: usize, j: usize, n_step: usize) -> Option<Expected> {
    let ep = hist[k].episode;
    // the goal: the last cell reached by a move among steps k..=k+j of the episode
    let mut achieved = None;
    for (h, step) in hist.iter().enumerate().take((k + j).min(K - 1) + 1).skip(k) {
        if step.episode != ep {
            break;
        }
        let moved = (step.before.x, step.before.y) != (step.tr.next_pos & 0xFFFF, step.tr.next_pos >> 16);
        if moved {
            achieved = Some((h, unpack_pos(step.tr.next_pos)));
        }
    }
    let (at, (gx, gy)) = achieved?;
    // step h again from its recorded state with the goal at (gx, gy)
    let resim = |h: usize| -> Transition {
        let mut s = EnvState { gx, gy, ..hist[h].before };
        let (mut st, mut obs, mut tr) = (EnvStats::default(), [0.0; OBS_DIM], Transition::default());
        // a scratch bitset: the re-simulation's visit marks are not used (`row` below)
        let scratch = &mut vec![0; visit_words(&w.bank)];
        step_one(
            &w.bank,
            &w.p,
            e as u32,
            &mut s,
            &mut st,
            hist[h].tr.action,
            &mut obs,
            &mut [0; gridnav::env::OCC_WORDS],
            scratch,
            &mut tr,
        );
        assert_eq!((tr.pos, tr.next_pos), (hist[h].tr.pos, hist[h].tr.next_pos), "env {e} step {h}: the re-simulated move");
        tr
    };
    let (mut ret, mut disc, mut last, mut reached) = (0.0f32, 1.0f32, k, false);
    for (h, step) in hist.iter().enumerate().skip(k).take(n_step) {
        if step.episode != ep {
            break;
        }
        let t = resim(h);
        ret += disc * t.reward;
        disc *= t.gamma;
        last = h;
        reached = t.next_pos != t.pos && t.next_pos == pack_pos(gx, gy);
        if t.terminal == 1 || t.truncated == 1 {
            break;
        }
    }
    let first = |at: usize| (0..=at).rev().take_while(|&i| hist[i].episode == hist[at].episode).last().unwrap();
    // a window row: the observation, then the 3x3 visit floats at `pos` of the cells in `seen`
    let row = |obs: [f32; OBS_DIM], pos: (u32, u32), seen: &[(u32, u32)]| -> [f32; ROW] {
        let mut r = [0.0; ROW];
        r[..OBS_DIM].copy_from_slice(&obs);
        for c in 0..9 {
            let cell = ((pos.0 + c % 3) as i64 - 1, (pos.1 + c / 3) as i64 - 1);
            r[OBS_DIM + c as usize] = seen.iter().any(|&(x, y)| (x as i64, y as i64) == cell) as u32 as f32;
        }
        r
    };
    // the cells of the episode up to o_t of step h: where the robot stood before each step
    let seen_at = |h: usize| -> Vec<(u32, u32)> { (first(h)..=h).map(|i| (hist[i].before.x, hist[i].before.y)).collect() };
    let here = |h: usize| (hist[h].before.x, hist[h].before.y);
    let s: Vec<[f32; ROW]> = (first(k)..=k).map(|h| row(resim(h).obs, here(h), &seen_at(h))).collect();
    let mut after: Vec<[f32; ROW]> = (first(last)..=last).map(|h| row(resim(h).obs, here(h), &seen_at(h))).collect();
    let mut seen = seen_at(last);
    seen.push(unpack_pos(hist[last].tr.next_pos));
    after.push(row(resim(last).next_obs, unpack_pos(hist[last].tr.next_pos), &seen));
    let done = resim(last).terminal as f32;
    Some(Expected {
        goal: (gx, gy),
        achieved_at: at - k,
        r: ret * SCALE,
        gamma: disc,
        done,
        s: window_of(&s, WINDOW),
        s2: window_of(&after, WINDOW),
        taken: last - k + 1,
        reached,
    })
}

/// (a) every drawable sample of the hand-built ring with every offset, both collision rules.
#[test]
fn relabelled_samples_equal_a_brute_force_re_simulation() {
    for collision in [Collision::End, Collision::Stay] {
        let w = world(collision);
        let tr = ring_of(&w.hist, ROWS, |s| s.tr);
        let rule = GoalRule::new(&w.p);
        let (mut relabelled, mut skipped, mut later_goal, mut reached_early, mut full_walks) = (0, 0, 0, 0, 0);
        let mut stats = std::collections::BTreeMap::new();
        let steps: Vec<&Step> = w.hist.iter().flatten().filter(|s| s.tr.step > 0 || s.episode > 0).collect();
        let moved = |s: &&Step| s.tr.next_pos != s.tr.pos;
        let (at_goal, collided, truncated) = (
            steps.iter().filter(|s| moved(s) && s.tr.terminal == 1).count(),
            steps.iter().filter(|s| !moved(s)).count(),
            steps.iter().filter(|s| s.tr.truncated == 1).count(),
        );
        eprintln!("{collision:?}: the history has {at_goal} goals reached, {collided} collisions, {truncated} truncations");
        assert!(
            at_goal > 10 && collided > 10 && truncated > 5,
            "{collision:?}: {at_goal} goals, {collided} collisions, {truncated} truncations"
        );
        let mut own_goal = 0;
        for n_step in [1, 2, 3, 5, 8] {
            let ring = Ring { envs: ENVS, rows: ROWS, window: WINDOW, n_step, patch: 0, visits: VISITS as usize, route: false };
            let (lo, hi) = (K + WINDOW - 1 - ROWS, K - n_step);
            assert_eq!(ring.valid_steps(K as u64), Some((lo as u64, hi as u64)));
            // every (k, e) and every offset j <= min(HORIZON - 1, K - 1 - k), plus NO_RELABEL
            let mut samples: Vec<(usize, usize, Option<usize>)> = Vec::new();
            for k in lo..=hi {
                for e in 0..ENVS {
                    samples.push((k, e, None));
                    samples.extend((0..=(HORIZON as usize - 1).min(K - 1 - k)).map(|j| (k, e, Some(j))));
                }
            }
            let slots: Vec<u32> = samples.iter().map(|&(k, e, _)| ring.slot(k as u64, e) as u32).collect();
            let words: Vec<u32> = samples.iter().map(|&(_, _, j)| j.map_or(NO_RELABEL, |j| j as u32)).collect();
            ring.check_relabel(&words, slots.len(), &rule).unwrap();
            let batch = ring.gather_relabelled(&tr, &slots, Some((&words, &rule)), SCALE);
            let plain = ring.gather(&tr, &slots, SCALE);
            let wl = WINDOW * ROW;
            for (i, &(k, e, j)) in samples.iter().enumerate() {
                let what = format!("{collision:?}, n_step {n_step}, env {e}, step {k}, offset {j:?}");
                let got = |v: &[f32]| bits(&v[i * wl..(i + 1) * wl]);
                let want = j.and_then(|j| expected(&w, &w.hist[e], e, k, j, n_step));
                let goal = j.and_then(|j| ring.hindsight_goal(&tr, slots[i] as usize, j as u32));
                match want {
                    None => {
                        // not relabelled: the plain sample
                        assert_eq!(goal, None, "{what}: a goal where nothing moved");
                        assert_eq!(got(&batch.s), got(&plain.s), "{what}: s");
                        assert_eq!(got(&batch.s2), got(&plain.s2), "{what}: s'");
                        assert_eq!(
                            (batch.r[i].to_bits(), batch.gamma[i].to_bits(), batch.done[i]),
                            (plain.r[i].to_bits(), plain.gamma[i].to_bits(), plain.done[i]),
                            "{what}: target"
                        );
                        skipped += j.is_some() as usize;
                    }
                    Some(x) => {
                        let what = format!("{what} -> goal {:?} (achieved at +{}), {} taken", x.goal, x.achieved_at, x.taken);
                        assert_eq!(goal.map(unpack_pos), Some(x.goal), "{what}: goal");
                        assert_eq!(batch.r[i].to_bits(), x.r.to_bits(), "{what}: R * scale {} vs {}", batch.r[i], x.r);
                        assert_eq!(batch.gamma[i].to_bits(), x.gamma.to_bits(), "{what}: G {} vs {}", batch.gamma[i], x.gamma);
                        assert_eq!(batch.done[i], x.done, "{what}: done");
                        assert_eq!(batch.a[i], w.hist[e][k].tr.action, "{what}: action");
                        assert_eq!(got(&batch.s), bits(&x.s), "{what}: s");
                        assert_eq!(got(&batch.s2), bits(&x.s2), "{what}: s'");
                        let target = ring.sample_target(&tr, slots[i] as usize, Some((words[i], &rule))).0;
                        assert_eq!(target.taken, x.taken, "{what}: transitions taken");
                        relabelled += 1;
                        own_goal += (x.goal == (w.hist[e][k].before.gx, w.hist[e][k].before.gy)) as usize;
                        later_goal += (x.achieved_at > 0) as usize;
                        reached_early += (x.reached && x.taken < n_step && x.taken <= x.achieved_at) as usize;
                        // the walk ends at the goal at the latest: the goal lies in the episode
                        assert!(x.reached || x.taken == n_step, "{what}: the n-step walk ended before reaching the goal");
                        full_walks += (!x.reached) as usize;
                        *stats.entry((n_step, x.reached)).or_insert(0usize) += 1;
                    }
                }
            }
        }
        let what = format!(
            "{collision:?}: {relabelled} relabelled ({later_goal} to a later cell, {reached_early} reaching the goal before the \
             offset's step, {full_walks} taking all n_step transitions before the goal), {skipped} not (nothing moved); by (n_step, reached): {stats:?}"
        );
        eprintln!("{what}");
        assert!(own_goal > 50, "{what}: {own_goal} relabelled to the episode's own goal");
        assert!(relabelled > 1000 && later_goal > 500 && reached_early > 10 && full_walks > 100, "{what}");
        for n_step in [1, 3, 8] {
            assert!(stats.get(&(n_step, true)).copied().unwrap_or(0) > 50, "{what}: n_step {n_step}: none reached the goal");
        }
        if collision == Collision::Stay {
            assert!(skipped > 5, "{what}: no sample whose walk only collided");
        }
    }
}

/// (a) by hand: a move relabelled to its own next cell (offset 0) reaches the goal: r_goal plus
/// the move's penalty, the goal's discount, terminal; the goal features of o_t are the move's
/// offset over the scale, those of the true o_{t+1} zero; the zero padding stays zero.
#[test]
fn an_offset_of_zero_relabels_a_move_to_its_own_next_cell() {
    let w = world(Collision::End);
    let tr = ring_of(&w.hist, ROWS, |s| s.tr);
    let rule = GoalRule::new(&w.p);
    let ring = Ring { envs: ENVS, rows: ROWS, window: WINDOW, n_step: 3, patch: 0, visits: 0, route: false };
    let inv = 1.0f32 / 6.0;
    let mut checked = 0;
    for k in 40..=57 {
        for e in 0..ENVS {
            let h = &w.hist[e][k];
            if h.tr.next_pos == h.tr.pos || h.tr.terminal == 1 {
                continue;
            }
            let b = ring.gather_relabelled(&tr, &[ring.slot(k as u64, e) as u32], Some((&[0], &rule)), SCALE);
            let (dx, dy) = ACTIONS[h.tr.action as usize];
            let pen = if h.tr.action >= 4 { w.p.pen_diagonal } else { w.p.pen_cardinal };
            assert_eq!((b.r[0], b.gamma[0], b.done[0]), ((w.p.r_goal + pen) * SCALE, w.p.gamma_goal, 1.0), "env {e} step {k}");
            let o_t = &b.s[(WINDOW - 1) * OBS_DIM..];
            let d = ((dx * dx + dy * dy) as f32).sqrt();
            assert_eq!(&o_t[GOAL_OBS..GOAL_OBS + 3], &[dx as f32 * inv, dy as f32 * inv, d * inv], "env {e} step {k}");
            assert_eq!(&o_t[..GOAL_OBS], &h.tr.obs[..GOAL_OBS], "env {e} step {k}: rays");
            assert_eq!(&b.s2[(WINDOW - 1) * OBS_DIM + GOAL_OBS..], &[0.0, 0.0, 0.0], "env {e} step {k}");
            if h.tr.step == 0 {
                assert!(b.s[..(WINDOW - 1) * OBS_DIM].iter().all(|v| *v == 0.0), "env {e} step {k}: padding");
            }
            checked += 1;
        }
    }
    assert!(checked > 30, "{checked} moves checked");
}

// ---------------------------------------------------------------------------------------------
// (b) the host draw; relabelling off is today's batch

/// (b) the draw: the share relabelled follows the fraction, offsets are uniform in
/// 0..=min(horizon - 1, K - 1 - k) (never past the ring head), fraction 0 draws nothing.
#[test]
fn the_host_draws_fraction_and_offsets_within_the_written_steps() {
    let ring = Ring { envs: 16, rows: 40, window: 4, n_step: 2, patch: 0, visits: 0, route: false };
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let steps = 100u64;
    let slots = ring.draw(&mut rng, steps, 20000);
    for s in &slots {
        let k = ring.step_of(*s as usize, steps);
        assert!((63..=98).contains(&k) && ring.slot(k, *s as usize % 16) == *s as usize, "slot {s}: step {k}");
    }
    let words = ring.draw_relabel(&mut rng, steps, &slots, 0.3, 10);
    let relabelled: Vec<(u64, u32)> =
        slots.iter().zip(&words).filter(|(_, w)| **w != NO_RELABEL).map(|(s, w)| (ring.step_of(*s as usize, steps), *w)).collect();
    let share = relabelled.len() as f64 / slots.len() as f64;
    assert!((share - 0.3).abs() < 0.02, "share relabelled {share}");
    assert!(relabelled.iter().all(|&(k, j)| j < 10 && k + (j as u64) < steps), "an offset past the horizon or the head");
    // far from the head every offset 0..=9 is drawn about equally often; at step 98 only 0 and 1
    let far: Vec<u32> = relabelled.iter().filter(|(k, _)| *k <= 89).map(|(_, j)| *j).collect();
    for j in 0..10 {
        let n = far.iter().filter(|x| **x == j).count() as f64 / far.len() as f64;
        assert!((n - 0.1).abs() < 0.03, "offset {j}: share {n}");
    }
    assert!(relabelled.iter().filter(|(k, _)| *k == 98).all(|(_, j)| *j <= 1));
    assert!(relabelled.iter().any(|(k, j)| *k == 98 && *j == 1));
    assert!(ring.draw_relabel(&mut rng, steps, &slots, 1.0, 1).iter().all(|w| *w == 0), "fraction 1, horizon 1");
    // fraction 0: no words and the rng stream untouched
    let (mut a, mut b) = (rand::rngs::StdRng::seed_from_u64(9), rand::rngs::StdRng::seed_from_u64(9));
    assert!(ring.draw_relabel(&mut a, steps, &slots, 0.0, 10).is_empty());
    assert_eq!(ring.draw(&mut a, steps, 64), ring.draw(&mut b, steps, 64));
}

/// (b) relabelling off (no words, or every word NO_RELABEL) is `Ring::gather` bit for bit on a
/// ring filled by real env steps; bad words are refused.
#[test]
fn relabelling_off_is_todays_batch_bit_for_bit() {
    let grid = gridnav::env::bench::random_grid(20, 20, 0.2, 7);
    let table = PairTable::random(&grid, 256, 3, 7).unwrap();
    let mut cfg = EnvConfig::new(256, Preset::Clearance);
    (cfg.capacity, cfg.step_limit, cfg.goal_scale) = (256 * 20, Some(6), 8.0);
    let bank = MapBank::new(&[(&grid, &table)], &cfg).unwrap();
    let mut env = EnvCpu::new(bank, &cfg).unwrap();
    env.set_epsilon(1.0);
    env.run(47, true);
    let rule = GoalRule::new(&env.params);
    let slots: Vec<u32> = (0..(256 * 20) as u32).collect();
    for n_step in [1, 4] {
        let ring = Ring { envs: 256, rows: 20, window: 8, n_step, patch: 0, visits: 0, route: false };
        let want = ring.gather(&env.ring, &slots, 0.01);
        assert_same_batch("no words", &ring.gather_relabelled(&env.ring, &slots, Some((&[], &rule)), 0.01), &want);
        let none = vec![NO_RELABEL; slots.len()];
        assert_same_batch("NO_RELABEL", &ring.gather_relabelled(&env.ring, &slots, Some((&none, &rule)), 0.01), &want);
        let some: Vec<u32> = (0..slots.len() as u32).map(|i| if i % 2 == 0 { i % 5 } else { NO_RELABEL }).collect();
        assert_ne!(ring.gather_relabelled(&env.ring, &slots, Some((&some, &rule)), 0.01), want);
    }
    let ring = Ring { envs: 256, rows: 20, window: 8, n_step: 1, patch: 0, visits: 0, route: false };
    let e = ring.check_relabel(&[0, 1], 3, &rule).unwrap_err();
    assert!(e.contains("2 relabel words for a batch of 3"), "{e}");
    let e = ring.check_relabel(&[20], 1, &rule).unwrap_err();
    assert!(e.contains("relabel offset 20 reaches past the ring's 20 steps"), "{e}");
    let e = ring.check_relabel(&[3], 1, &GoalRule { goal_inv_scale: 0.0, ..rule }).unwrap_err();
    assert!(e.contains("needs goal features over a scale"), "{e}");
    assert!(ring.check_relabel(&[NO_RELABEL], 1, &GoalRule { goal_inv_scale: 0.0, ..rule }).is_ok());
}

// ---------------------------------------------------------------------------------------------
// (c) the GPU gather kernel

fn read_batch(b: &GpuBackend, n: usize, wl: usize) -> Batch {
    let [s, s2, a, rgd] = b.learner.batch_buffers();
    let rgd: Vec<[f32; 4]> = read_back(&b.ctx, rgd, n).unwrap();
    Batch {
        s: read_back(&b.ctx, s, n * wl).unwrap(),
        s2: read_back(&b.ctx, s2, n * wl).unwrap(),
        a: read_back(&b.ctx, a, n).unwrap(),
        r: rgd.iter().map(|v| v[0]).collect(),
        gamma: rgd.iter().map(|v| v[1]).collect(),
        done: rgd.iter().map(|v| v[2]).collect(),
        weight: Vec::new(),
    }
}

/// (c) N = 320 envs, a ring of 24 steps per env split over several bindings, stepped 61 times
/// with random actions (no safe exploration, step limit 12, goal scale 6); B = 1024 draws with
/// 70% relabelled over a horizon of 16, n_step 1, 3 and 8, both collision rules; then relabelling
/// off again (the device's words reset to NO_RELABEL): the plain gather. With `stay` the rows
/// carry a 5 x 5 occupancy patch, 3 x 3 visit marks and the route (recomputed over the patch for
/// a relabelled goal: the last row of s holds the route from the sample's own cell to its goal).
#[test]
fn gpu_gather_equals_the_ring_gather_with_relabelling() {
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
            goal_scale: 6.0,
            seed: 3,
            // rows of 11 + 25 + 9 floats: relabelling writes the goal features at the row stride
            patch: if collision == Collision::Stay { 5 } else { 0 },
            visits: if collision == Collision::Stay { 3 } else { 0 },
            route: collision == Collision::Stay,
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
        let rule = GoalRule::of(&cfg.env_config());
        for n_step in [1, 3, 8] {
            let replay = ReplayGpu::new(&b.ctx, &b.env, &b.learner, cfg.reward_scale, n_step).unwrap();
            assert_eq!(replay.rule, rule);
            let ring = replay.ring;
            let mut rng = rand::rngs::StdRng::seed_from_u64(5 + n_step as u64);
            let slots = ring.draw(&mut rng, steps, cfg.batch);
            let words = ring.draw_relabel(&mut rng, steps, &slots, 0.7, 16);
            let want = ring.gather_relabelled(&tr, &slots, Some((&words, &rule)), cfg.reward_scale);
            let plain = ring.gather(&tr, &slots, cfg.reward_scale);
            let goals: Vec<Option<u32>> =
                slots.iter().zip(&words).map(|(&s, &w)| ring.sample_target(&tr, s as usize, Some((w, &rule))).1).collect();
            let relabelled = goals.iter().filter(|g| g.is_some()).count();
            let skipped = words.iter().zip(&goals).filter(|(w, g)| **w != NO_RELABEL && g.is_none()).count();
            let reached = (0..slots.len()).filter(|&i| goals[i].is_some() && want.done[i] == 1.0 && plain.done[i] == 0.0).count();
            let what =
                format!("{collision:?}, n_step {n_step}: {relabelled} relabelled, {skipped} not (nothing moved), {reached} newly terminal");
            eprintln!("{what}");
            assert!(relabelled > 500 && reached > 100, "{what}");
            if collision == Collision::Stay {
                assert!(skipped > 0, "{what}");
            }
            replay.run_gather_relabelled(&b.ctx, &slots, &words).unwrap();
            let route_len = if cfg.route { 8 } else { 0 };
            assert_eq!(ring.row_len(), 11 + (cfg.patch * cfg.patch + cfg.visits * cfg.visits) as usize + route_len);
            let wl = ring.window * ring.row_len();
            if cfg.route {
                // the sample's own o_t (the last row of s): the stored route, or the one to the new goal
                let (d, mut changed) = (ring.row_len(), 0);
                for (i, &slot) in slots.iter().enumerate() {
                    let t = &tr[slot as usize];
                    let word = goals[i].map_or(t.occupancy[ROUTE_WORD], |g| ring.route_word(&t.occupancy, t.pos, g));
                    changed += (word != t.occupancy[ROUTE_WORD]) as usize;
                    let mut floats = [0.0; 8];
                    route_floats(word, &mut floats);
                    let row = (i + 1) * wl - d;
                    assert_eq!(want.s[row + d - 8..row + d], floats, "{what}: the route of sample {i}");
                }
                assert!(changed > 300, "{what}: {changed} relabelled routes differ from the episode's");
            }
            assert_same_batch(&what, &read_batch(&b, cfg.batch, wl), &want);
            replay.run_gather(&b.ctx, &slots).unwrap();
            assert_same_batch(&format!("{what}, relabelling off again"), &read_batch(&b, cfg.batch, wl), &plain);
            let e = replay.run_gather_relabelled(&b.ctx, &slots, &words[..10]).unwrap_err().to_string();
            assert!(e.contains("10 relabel words for a batch of 1024"), "{e}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// (d) training with relabelling; config errors

fn default_map_task() -> TrainTask {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 128, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-20x20-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal, movers: Vec::new() }
}

/// (d) 300 iterations with half the samples relabelled and 3-step targets on both devices: the
/// runs complete with 201 updates and finite losses; with epsilon = 1 both devices step the same
/// episodes and learn from the same batches (the host draws slots and relabel words), so they end
/// with the same parameters up to the float drift of the passes (tests/train_parity.rs); and the
/// relabelled run learns something else than the same run without relabelling.
#[test]
fn training_with_relabelling_runs_on_cpu_and_software() {
    let cfg = TrainConfig {
        her_fraction: 0.5,
        her_horizon: 8,
        goal_scale: 8.0,
        n_step: 3,
        iterations: 300,
        log_every: 100,
        epsilon_end: 1.0,
        stop_after_optimal: 0,
        ..TrainConfig::default()
    };
    let task = default_map_task();
    let mut runs = Vec::new();
    for device in [Selected::Cpu, Selected::Wgpu(Box::new(software()))] {
        let mut b = make_backend(device, &cfg, &task).unwrap();
        let s = agent::train(&cfg, &task, b.as_mut(), None, None, &mut |_| {}).unwrap();
        let name = b.device().0;
        assert_eq!((s.iterations, s.updates), (300, 201), "{name}");
        assert!(s.history.iter().skip(1).all(|r| r.loss.is_finite() && r.loss > 0.0), "{name}: losses");
        runs.push((s.history.iter().map(|r| (r.iteration, r.updates, r.episodes)).collect::<Vec<_>>(), b.learner_state().unwrap()));
    }
    assert_eq!(runs[0].0, runs[1].0, "cpu and software stepped different episodes");
    let ((_, c), (_, g)) = (&runs[0], &runs[1]);
    common::assert_close("main parameters", &g.main, &c.main, 1e-4);
    common::assert_close("Adam v", &g.adam_v, &c.adam_v, 1e-4);
    let off = TrainConfig { her_fraction: 0.0, ..cfg.clone() };
    let mut b = make_backend(Selected::Cpu, &off, &task).unwrap();
    agent::train(&off, &task, b.as_mut(), None, None, &mut |_| {}).unwrap();
    let plain = b.learner_state().unwrap();
    let diff = plain.main.iter().zip(&c.main).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(diff > 1e-3, "relabelling changed the parameters by at most {diff}");
}

/// (d) the config refuses relabelling without a goal scale and out-of-range values, on the
/// command line with a clear message and a non-zero exit.
#[test]
fn relabelling_config_errors_are_clear() {
    for (args, needle) in [
        (&["train", "--her-fraction", "0.5", "--iterations", "10"][..], "her_fraction = 0.5 needs goal_scale > 0"),
        (&["train", "--her-fraction", "1.5", "--goal-scale", "8"][..], "her_fraction = 1.5 is outside [0, 1]"),
        (&["train", "--her-fraction", "0.5", "--goal-scale", "8", "--her-horizon", "0"][..], "her_horizon = 0 is outside 1..=65536"),
    ] {
        let (code, _, err) = common::gridnav(args);
        assert!(code != 0 && err.contains(needle), "{args:?}: exit {code}, stderr {err}");
    }
    let c: TrainConfig = toml::from_str("her_fraction = 0.25\nher_horizon = 12\ngoal_scale = 16.0\n").unwrap();
    c.validate().unwrap();
    assert_eq!((c.her_fraction, c.her_horizon), (0.25, 12));
}
