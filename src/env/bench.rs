//! `gridnav bench env`: env-steps/s of one full env iteration (epsilon-greedy from a Q buffer,
//! step, observation, replay write) on a 20x20 map, for N = 1024 .. 65536, on each device.

use super::{BankShape, EnvConfig, EnvCpu, EnvError, MapBank, PairRec};
use crate::gpu::{self, DeviceKind, GpuContext};
use crate::map::pairs::PairTable;
use crate::map::{Grid, Mode, Move, Mover, Movers, Pos, Preset};
use crate::plan::spacetime::{self, SpaceTimeConfig};
use rand::{RngExt, SeedableRng};
use serde_json::{json, Value};
use std::time::Instant;

/// A `w` x `h` grid with each cell blocked with probability `coverage`, from `seed` (no
/// connectivity guarantee: pair tables only hold reachable pairs).
pub fn random_grid(w: usize, h: usize, coverage: f64, seed: u64) -> Grid {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut g = Grid::new(w, h);
    for y in 0..h {
        for x in 0..w {
            if rng.random::<f64>() < coverage {
                g.set_blocked(Pos::new(x as u32, y as u32), true);
            }
        }
    }
    g
}

/// A bank of random maps (`(width, height, coverage, seed)` each) in the fixed `shape`: each
/// map's table holds `shape.pairs_per_map` random pairs at Chebyshev distance >= 3 with their A*
/// optima, repeated cyclically where the map has fewer distinct ones. Banks from this with one
/// shape and map count can replace each other in a running backend (tests, benchmarks).
pub fn random_shaped_bank(maps: &[(usize, usize, f64, u64)], shape: BankShape, cfg: &EnvConfig) -> Result<MapBank, EnvError> {
    let k = shape.pairs_per_map as usize;
    let grids: Vec<Grid> = maps.iter().map(|&(w, h, c, seed)| random_grid(w, h, c, seed)).collect();
    let mut tables: Vec<Vec<PairRec>> = Vec::with_capacity(maps.len());
    for (g, &(.., seed)) in grids.iter().zip(maps) {
        let t = PairTable::random(g, k, 3, seed)?;
        let recs = MapBank::new(&[(g, &t)], cfg)?.pairs;
        tables.push((0..k).map(|i| recs[i % recs.len()]).collect());
    }
    let refs: Vec<(&Grid, &[PairRec])> = grids.iter().zip(&tables).map(|(g, t)| (g, t.as_slice())).collect();
    MapBank::with_shape(&refs, shape, cfg)
}

/// `count` random movers on `grid` from `seed` (tests): with probability 3/4 a `bounce` along a
/// straight run of 1 ..= 6 cells in one of the 8 directions (each step a legal move), else a
/// `loop` round a free 2 x 2 square; the phase uniform over the period. Every period divides
/// 120, so the joint period does.
pub fn random_movers(grid: &Grid, count: usize, seed: u64) -> Movers {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x6d6f_7665_7273);
    let free: Vec<Pos> = (0..grid.len()).map(|i| grid.pos(i)).filter(|p| grid.is_free(*p)).collect();
    let mut movers = Vec::with_capacity(count);
    while movers.len() < count {
        let p = free[rng.random_range(0..free.len())];
        let (mode, path) = if rng.random::<f64>() < 0.25 {
            let square = [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(dx, dy)| (p.x as usize + dx, p.y as usize + dy));
            if square.iter().any(|&(x, y)| x >= grid.width() || y >= grid.height()) {
                continue;
            }
            (Mode::Loop, square.iter().map(|&(x, y)| Pos::new(x as u32, y as u32)).collect())
        } else {
            let (a, n) = (rng.random_range(0..8), rng.random_range(1..=6));
            let mut path = vec![p];
            while path.len() < n {
                match grid.apply(path[path.len() - 1], a, false) {
                    Move::To(q) => path.push(q),
                    Move::Collision => break,
                }
            }
            (Mode::Bounce, path)
        };
        if let Ok(m) = Mover::new(grid, mode, 0, path.clone()) {
            let phase = rng.random_range(0..m.period());
            movers.push(Mover::new(grid, mode, phase, path).expect("the same path with a phase below its period"));
        }
    }
    Movers::new(movers).expect("periods dividing 120")
}

/// `movers` with every phase advanced by `shift` (mod its period): the same table sizes, other
/// positions (a replacement bank for tests).
pub fn shifted_movers(grid: &Grid, movers: &Movers, shift: u32) -> Movers {
    let moved = movers
        .movers()
        .iter()
        .map(|m| Mover::new(grid, m.mode(), (m.phase() + shift) % m.period(), m.path().to_vec()).expect("a mover of this grid"));
    Movers::new(moved.collect()).expect("the same periods")
}

/// Up to `count` random pairs on `grid` at Chebyshev distance >= 3 that a bank with `movers`
/// takes: the start is no mover's cell at step 0 and space-time A* reaches the goal within
/// `step_limit`.
pub fn pairs_among_movers(grid: &Grid, movers: &Movers, count: usize, step_limit: u32, seed: u64) -> Result<PairTable, EnvError> {
    let mut table = PairTable::random(grid, count, 3, seed)?;
    table.pairs.retain(|p| spacetime::search(grid, movers, p.start, p.goal, &SpaceTimeConfig::new(step_limit)).is_ok());
    Ok(table)
}

/// A bank of random maps (`(width, height, coverage, seed)` each) with `movers` random movers
/// on each ([`random_movers`]) and up to 64 pairs that fit them ([`pairs_among_movers`]);
/// returns the grids and movers too.
pub fn random_mover_bank(
    maps: &[(usize, usize, f64, u64)],
    movers: usize,
    cfg: &EnvConfig,
) -> Result<(MapBank, Vec<Grid>, Vec<Movers>), EnvError> {
    let grids: Vec<Grid> = maps.iter().map(|&(w, h, c, seed)| random_grid(w, h, c, seed)).collect();
    let sets: Vec<Movers> = grids.iter().zip(maps).map(|(g, &(.., seed))| random_movers(g, movers, seed)).collect();
    let mut tables = Vec::with_capacity(grids.len());
    for ((g, m), &(.., seed)) in grids.iter().zip(&sets).zip(maps) {
        let limit = cfg.step_limit.unwrap_or(4 * (g.width() + g.height()) as u32);
        tables.push(pairs_among_movers(g, m, 64, limit, seed)?);
    }
    let refs: Vec<(&Grid, &PairTable, &Movers)> = grids.iter().zip(&tables).zip(&sets).map(|((g, t), m)| (g, t, m)).collect();
    let bank = MapBank::with_movers(&refs, cfg)?;
    Ok((bank, grids, sets))
}

/// [`random_mover_bank`]'s maps and pairs with each map's movers shifted by `shift`
/// ([`shifted_movers`]); the pairs whose start a shifted mover takes at step 0, or that the
/// shifted movers make unreachable, are replaced by copies of the first pair that fits, so the
/// bank keeps its size. Returns `None` when no pair of some map fits.
pub fn shifted_mover_bank(
    maps: &[(usize, usize, f64, u64)],
    movers: usize,
    shift: u32,
    cfg: &EnvConfig,
) -> Result<Option<MapBank>, EnvError> {
    let (bank, grids, sets) = random_mover_bank(maps, movers, cfg)?;
    let shifted: Vec<Movers> = grids.iter().zip(&sets).map(|(g, m)| shifted_movers(g, m, shift)).collect();
    let mut tables = Vec::with_capacity(grids.len());
    for (i, (g, m)) in grids.iter().zip(&shifted).enumerate() {
        let info = &bank.maps[i];
        let limit = info.step_limit;
        let fits = |p: &PairRec| spacetime::search(g, m, Pos::new(p.sx, p.sy), Pos::new(p.gx, p.gy), &SpaceTimeConfig::new(limit)).is_ok();
        let recs = &bank.pairs[info.pair_base as usize..(info.pair_base + info.pair_count) as usize];
        let Some(good) = recs.iter().find(|p| fits(p)) else { return Ok(None) };
        let pairs = recs
            .iter()
            .map(|p| {
                let p = if fits(p) { p } else { good };
                crate::map::pairs::Pair { start: Pos::new(p.sx, p.sy), goal: Pos::new(p.gx, p.gy), optimal: 0.0 }
            })
            .collect();
        tables.push(PairTable { pairs });
    }
    let refs: Vec<(&Grid, &PairTable, &Movers)> = grids.iter().zip(&tables).zip(&shifted).map(|((g, t), m)| (g, t, m)).collect();
    Ok(Some(MapBank::with_movers(&refs, cfg)?))
}

/// Sizes measured.
pub const SIZES: [usize; 4] = [1024, 4096, 16384, 65536];

/// The observation a bench case steps: the 11 floats, or those with an 11x11 occupancy patch and
/// the window route (issue 11's configs: the route plans a way to the goal per env and step).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchObs {
    Rays,
    Route,
}

impl BenchObs {
    pub fn name(self) -> &'static str {
        match self {
            BenchObs::Rays => "rays",
            BenchObs::Route => "rays + 11x11 patch + route",
        }
    }
}

/// The cases [`run`] measures: every size of [`SIZES`] with the plain observation, then the
/// route at N = 4096 (and at 65536 without `quick`).
pub fn cases(quick: bool) -> Vec<(usize, BenchObs)> {
    let mut c: Vec<(usize, BenchObs)> = SIZES.iter().map(|&n| (n, BenchObs::Rays)).collect();
    c.push((4096, BenchObs::Route));
    if !quick {
        c.push((65536, BenchObs::Route));
    }
    c
}

/// The bench setup for `n` environments: one 20x20 map at 20% coverage, 256 random pairs,
/// the default preset, a ring of 8 steps per env, epsilon 0.1 over random Q values.
pub fn setup(n: usize) -> Result<(MapBank, EnvConfig, Vec<f32>), EnvError> {
    setup_obs(n, BenchObs::Rays)
}

/// [`setup`] with the observation `obs`.
pub fn setup_obs(n: usize, obs: BenchObs) -> Result<(MapBank, EnvConfig, Vec<f32>), EnvError> {
    let grid = random_grid(20, 20, 0.2, 7);
    let table = PairTable::random(&grid, 256, 3, 7)?;
    let mut cfg = EnvConfig::new(n, Preset::Clearance);
    if obs == BenchObs::Route {
        (cfg.patch, cfg.route) = (11, true);
    }
    let bank = MapBank::new(&[(&grid, &table)], &cfg)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let q: Vec<f32> = (0..n * 8).map(|_| rng.random::<f32>()).collect();
    Ok((bank, cfg, q))
}

/// Busy CPU seconds of the whole machine and of this process (all threads, the software
/// adapter's worker threads included), from /proc (Linux, 100 ticks/s); None elsewhere.
fn cpu_seconds() -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<f64> = stat.lines().next()?.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    if v.len() < 8 {
        return None;
    }
    let busy = v[..8].iter().sum::<f64>() - v[3] - v[4];
    let me = std::fs::read_to_string("/proc/self/stat").ok()?;
    // fields after the command: state, ppid, ..., utime (index 11), stime (12)
    let f: Vec<&str> = me.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some((busy / 100.0, ticks / 100.0))
}

/// Cores used by other processes over `dt` seconds since `t0` (0 where /proc is missing).
fn foreign_cores(t0: Option<(f64, f64)>, dt: f64) -> f64 {
    match (t0, cpu_seconds()) {
        (Some((b0, s0)), Some((b1, s1))) => (((b1 - b0) - (s1 - s0)) / dt).max(0.0),
        _ => 0.0,
    }
}

/// Wait (up to `max_s`) until other processes use less than [`FOREIGN_MAX`] cores.
fn wait_quiet(max_s: f64) {
    let end = Instant::now();
    while end.elapsed().as_secs_f64() < max_s {
        let t0 = cpu_seconds();
        std::thread::sleep(std::time::Duration::from_millis(500));
        if foreign_cores(t0, 0.5) < FOREIGN_MAX {
            return;
        }
    }
}

/// Foreign load (cores) above which a timed repeat is discarded: this 2-core machine is shared.
const FOREIGN_MAX: f64 = 0.15;

/// A measurement: median env-steps/s over clean repeats, steps per repeat, repeats rejected
/// for foreign load, and the largest foreign load among the kept repeats.
struct Measured {
    rate: f64,
    steps: usize,
    rejected: usize,
    foreign: f64,
}

/// Median of `repeats` timed repeats (`once` returns steps done and seconds) as env-steps/s;
/// repeats disturbed by other processes are discarded and retried (at most 4x as many tries).
fn measure(n: usize, repeats: usize, quick: bool, mut once: impl FnMut() -> (usize, f64)) -> Measured {
    let mut rates: Vec<(f64, f64)> = Vec::new();
    let (mut steps, mut rejected, mut tries) = (0, 0, 0);
    while rates.len() < repeats {
        tries += 1;
        let t0 = cpu_seconds();
        let (s, secs) = once();
        steps = s;
        let foreign = foreign_cores(t0, secs);
        if foreign > FOREIGN_MAX && secs >= 0.05 && tries < 4 * repeats {
            rejected += 1;
            wait_quiet(if quick { 2.0 } else { 10.0 });
            continue;
        }
        rates.push(((s * n) as f64 / secs, foreign));
    }
    rates.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    let foreign = rates.iter().map(|r| r.1).fold(0.0, f64::max);
    Measured { rate: rates[rates.len() / 2].0, steps, rejected, foreign }
}

/// Iterations per timed repeat so that one repeat takes about `target_s` at `rate` env-steps/s.
fn steps_for(n: usize, rate: f64, target_s: f64) -> usize {
    ((rate * target_s / n as f64) as usize).clamp(16, 100_000).div_ceil(16) * 16
}

fn bench_cpu(cases: &[(usize, BenchObs)], quick: bool) -> Result<Vec<Value>, EnvError> {
    let mut out = Vec::new();
    let target = if quick { 0.1 } else { 0.5 };
    for &(n, obs) in cases {
        let (bank, cfg, q) = setup_obs(n, obs)?;
        let mut env = EnvCpu::new(bank, &cfg)?;
        env.q.copy_from_slice(&q);
        env.set_epsilon(0.1);
        let t = Instant::now();
        env.run(16, true);
        let rate = (16 * n) as f64 / t.elapsed().as_secs_f64();
        let steps = steps_for(n, rate, target);
        let m = measure(n, if quick { 3 } else { 5 }, quick, || {
            let t = Instant::now();
            env.run(steps, true);
            (steps, t.elapsed().as_secs_f64())
        });
        let threads = rayon::current_num_threads();
        out.push(json!({
            "what": "env", "device": "cpu", "adapter": format!("native (rayon, {threads} threads)"),
            "N": n, "observation": obs.name(), "env_steps_per_s": m.rate, "steps_per_repeat": m.steps,
            "rejected_repeats": m.rejected, "max_foreign_cores": m.foreign, "map": "20x20, 20% obstacles",
            "includes": "epsilon-greedy + step + observation + replay write",
        }));
    }
    Ok(out)
}

fn bench_wgpu(ctx: &GpuContext, kind: DeviceKind, cases: &[(usize, BenchObs)], quick: bool) -> Result<Vec<Value>, EnvError> {
    let mut out = Vec::new();
    let target = if quick { 0.2 } else { 1.0 };
    for &(n, obs) in cases {
        let (bank, cfg, q) = setup_obs(n, obs)?;
        let mut env = gpu::env::EnvGpu::new(ctx, &bank, &cfg)?;
        env.write_q(ctx, &q)?;
        env.set_epsilon(ctx, 0.1);
        // warm-up (the first dispatch compiles the shader on lavapipe)
        env.run(ctx, 16, true);
        gpu::kernel::wait_idle(ctx)?;
        let t = Instant::now();
        env.run(ctx, 32, true);
        gpu::kernel::wait_idle(ctx)?;
        let rate = (32 * n) as f64 / t.elapsed().as_secs_f64();
        let steps = steps_for(n, rate, target);
        let mut err = None;
        let m = measure(n, if quick { 3 } else { 5 }, quick, || {
            let t = Instant::now();
            env.run(ctx, steps, true);
            if let Err(e) = gpu::kernel::wait_idle(ctx) {
                err = Some(e);
            }
            (steps, t.elapsed().as_secs_f64())
        });
        if let Some(e) = err {
            return Err(e.into());
        }
        out.push(json!({
            "what": "env", "device": kind.name(), "adapter": ctx.describe(),
            "N": n, "observation": obs.name(), "env_steps_per_s": m.rate, "steps_per_repeat": m.steps,
            "rejected_repeats": m.rejected, "max_foreign_cores": m.foreign, "map": "20x20, 20% obstacles",
            "includes": "epsilon-greedy + step + observation + replay write",
            "iterations_per_submit": gpu::env::ITERATIONS_PER_SUBMIT,
        }));
    }
    Ok(out)
}

/// One JSON object per device and case of [`cases`]: "what", "device", "adapter", "N",
/// "observation", "env_steps_per_s". `Auto` measures every device available (cpu, and gpu
/// and/or software when present).
pub fn run(devices: &[DeviceKind], quick: bool) -> Result<Vec<Value>, EnvError> {
    run_cases(devices, &cases(quick), quick)
}

/// [`run`] for the given (number of environments, observation) cases.
pub fn run_cases(devices: &[DeviceKind], cases: &[(usize, BenchObs)], quick: bool) -> Result<Vec<Value>, EnvError> {
    let mut kinds: Vec<DeviceKind> = Vec::new();
    for d in devices {
        match d {
            DeviceKind::Auto => {
                kinds.push(DeviceKind::Cpu);
                for k in [DeviceKind::Gpu, DeviceKind::Software] {
                    if gpu::open(k).is_ok() {
                        kinds.push(k);
                    }
                }
            }
            k => kinds.push(*k),
        }
    }
    kinds.dedup();
    let mut out = Vec::new();
    for k in kinds {
        match k {
            DeviceKind::Cpu => out.extend(bench_cpu(cases, quick)?),
            _ => {
                let ctx = gpu::open(k)?;
                out.extend(bench_wgpu(&ctx, k, cases, quick)?);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn records_carry_the_required_keys() {
        let r = run_cases(&[DeviceKind::Cpu], &[(64, BenchObs::Rays), (64, BenchObs::Route)], true).unwrap();
        assert_eq!(r.len(), 2);
        for (rec, obs) in r.iter().zip(["rays", "rays + 11x11 patch + route"]) {
            for k in ["what", "device", "adapter", "N", "observation", "env_steps_per_s"] {
                assert!(rec.get(k).is_some(), "{k} missing in {rec}");
            }
            assert_eq!(rec["observation"], obs);
            assert!(rec["env_steps_per_s"].as_f64().unwrap() > 0.0);
        }
    }
}
