//! `gridnav bench env`: env-steps/s of one full env iteration (epsilon-greedy from a Q buffer,
//! step, observation, replay write) on a 20x20 map, for N = 1024 .. 65536, on each device.

use super::{EnvConfig, EnvCpu, EnvError, MapBank};
use crate::gpu::{self, DeviceKind, GpuContext};
use crate::map::pairs::PairTable;
use crate::map::{Grid, Pos, Preset};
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

/// Sizes measured.
pub const SIZES: [usize; 4] = [1024, 4096, 16384, 65536];

/// The bench setup for `n` environments: one 20x20 map at 20% coverage, 256 random pairs,
/// the default preset, a ring of 8 steps per env, epsilon 0.1 over random Q values.
pub fn setup(n: usize) -> Result<(MapBank, EnvConfig, Vec<f32>), EnvError> {
    let grid = random_grid(20, 20, 0.2, 7);
    let table = PairTable::random(&grid, 256, 3, 7)?;
    let cfg = EnvConfig::new(n, Preset::Clearance);
    let bank = MapBank::new(&[(&grid, &table)], &cfg)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let q: Vec<f32> = (0..n * 8).map(|_| rng.random::<f32>()).collect();
    Ok((bank, cfg, q))
}

/// Median of `repeats` timings of `steps` iterations, as env-steps/s.
fn measure(n: usize, repeats: usize, mut once: impl FnMut() -> (usize, f64)) -> (f64, usize) {
    let mut rates: Vec<f64> = Vec::new();
    let mut steps = 0;
    for _ in 0..repeats {
        let (s, secs) = once();
        steps = s;
        rates.push((s * n) as f64 / secs);
    }
    rates.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (rates[rates.len() / 2], steps)
}

/// Iterations per timed repeat so that one repeat takes about `target_s` at `rate` env-steps/s.
fn steps_for(n: usize, rate: f64, target_s: f64) -> usize {
    ((rate * target_s / n as f64) as usize).clamp(16, 100_000).div_ceil(16) * 16
}

fn bench_cpu(sizes: &[usize], quick: bool) -> Result<Vec<Value>, EnvError> {
    let mut out = Vec::new();
    let target = if quick { 0.1 } else { 0.5 };
    for &n in sizes {
        let (bank, cfg, q) = setup(n)?;
        let mut env = EnvCpu::new(bank, &cfg)?;
        env.q.copy_from_slice(&q);
        env.set_epsilon(0.1);
        let t = Instant::now();
        env.run(16, true);
        let rate = (16 * n) as f64 / t.elapsed().as_secs_f64();
        let steps = steps_for(n, rate, target);
        let (rate, steps) = measure(n, if quick { 3 } else { 5 }, || {
            let t = Instant::now();
            env.run(steps, true);
            (steps, t.elapsed().as_secs_f64())
        });
        let threads = rayon::current_num_threads();
        out.push(json!({
            "what": "env", "device": "cpu", "adapter": format!("native (rayon, {threads} threads)"),
            "N": n, "env_steps_per_s": rate, "steps_per_repeat": steps, "map": "20x20, 20% obstacles",
            "includes": "epsilon-greedy + step + observation + replay write",
        }));
    }
    Ok(out)
}

fn bench_wgpu(ctx: &GpuContext, kind: DeviceKind, sizes: &[usize], quick: bool) -> Result<Vec<Value>, EnvError> {
    let mut out = Vec::new();
    let target = if quick { 0.2 } else { 1.0 };
    for &n in sizes {
        let (bank, cfg, q) = setup(n)?;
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
        let (rate, steps) = measure(n, 3, || {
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
            "N": n, "env_steps_per_s": rate, "steps_per_repeat": steps, "map": "20x20, 20% obstacles",
            "includes": "epsilon-greedy + step + observation + replay write",
            "iterations_per_submit": gpu::env::ITERATIONS_PER_SUBMIT,
        }));
    }
    Ok(out)
}

/// One JSON object per (device, N) for N in [`SIZES`]: "what", "device", "adapter", "N",
/// "env_steps_per_s". `Auto` measures every device available (cpu, and gpu and/or software
/// when present).
pub fn run(devices: &[DeviceKind], quick: bool) -> Result<Vec<Value>, EnvError> {
    run_sizes(devices, &SIZES, quick)
}

/// [`run`] for the given numbers of environments.
pub fn run_sizes(devices: &[DeviceKind], sizes: &[usize], quick: bool) -> Result<Vec<Value>, EnvError> {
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
            DeviceKind::Cpu => out.extend(bench_cpu(sizes, quick)?),
            _ => {
                let ctx = gpu::open(k)?;
                out.extend(bench_wgpu(&ctx, k, sizes, quick)?);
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
        let r = run_sizes(&[DeviceKind::Cpu], &[64], true).unwrap();
        assert_eq!(r.len(), 1);
        for k in ["what", "device", "adapter", "N", "env_steps_per_s"] {
            assert!(r[0].get(k).is_some(), "{k} missing in {}", r[0]);
        }
        assert!(r[0]["env_steps_per_s"].as_f64().unwrap() > 0.0);
    }
}
