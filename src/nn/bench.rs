//! `gridnav bench nn`: the speed of one double-DQN update (forward main(s) in train mode,
//! main(s') and target(s'), TD target, backward, clipping, Adam step) on random replay data
//! already on the device, for the paper network (D = 11, n = 8, L = 3, H = 8) and for H = 64,
//! on each requested device: B = 256 and 4096 by default, B = 16384 too with [`Sweep::Full`].

use super::{Batch, CpuUpdater, NetSpec, UpdateConfig};
use crate::gpu::{self, kernel, nn::GpuUpdater, DeviceKind, GpuError};
use serde_json::{json, Value};
use std::time::Instant;

/// One benchmark case.
#[derive(Clone, Debug)]
pub struct Case {
    /// "paper" or "h64".
    pub name: &'static str,
    pub spec: NetSpec,
    pub batch: usize,
}

/// How much to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sweep {
    /// Paper net at B = 256 and 4096, H = 64 at B = 256; 3 repeats of 0.3 s.
    Quick,
    /// Both nets at B = 256 and 4096; 3 repeats of 0.3 s (a few minutes at most on a 2-core
    /// machine with the software adapter).
    Default,
    /// Both nets at B = 256, 4096 and 16384; 5 repeats of 0.5 s.
    Full,
}

/// The cases of `sweep`.
pub fn cases(sweep: Sweep) -> Vec<Case> {
    let nets = [("paper", NetSpec::paper()), ("h64", NetSpec::gru(11, 8, 3, 64))];
    let mut v = Vec::new();
    for (name, spec) in nets {
        for b in [256, 4096, 16384] {
            let keep = match sweep {
                Sweep::Quick => b == 256 || (b == 4096 && name == "paper"),
                Sweep::Default => b <= 4096,
                Sweep::Full => true,
            };
            if keep {
                v.push(Case { name, spec: spec.clone(), batch: b });
            }
        }
    }
    v
}

/// The devices present here: a hardware GPU if there is one, the software adapter if there is
/// one, and the native CPU backend.
pub fn available_devices() -> Vec<DeviceKind> {
    let adapters = gpu::device::enumerate_adapters();
    let mut v = Vec::new();
    let summaries: Vec<_> = adapters.iter().map(|a| gpu::AdapterSummary::from_info(&a.get_info())).collect();
    if summaries.iter().any(|s| s.hardware) {
        v.push(DeviceKind::Gpu);
    }
    if adapters.iter().any(|a| a.get_info().device_type == wgpu::DeviceType::Cpu) {
        v.push(DeviceKind::Software);
    }
    v.push(DeviceKind::Cpu);
    v
}

/// CPU seconds used by the whole machine (busy jiffies of /proc/stat) and by this process
/// (utime + stime of /proc/self/stat), or None off Linux.
fn cpu_clocks() -> Option<(f64, f64)> {
    let tick = 100.0; // USER_HZ on Linux
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<f64> = stat.lines().next()?.split_whitespace().skip(1).take(8).filter_map(|x| x.parse().ok()).collect();
    if v.len() < 8 {
        return None;
    }
    let busy = (v.iter().sum::<f64>() - v[3] - v[4]) / tick;
    let me = std::fs::read_to_string("/proc/self/stat").ok()?;
    let f: Vec<&str> = me.rsplit_once(')')?.1.split_whitespace().collect();
    let own = (f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / tick;
    Some((busy, own))
}

/// Cores' worth of CPU that other processes used during `dt` seconds since `start`.
fn foreign_load(start: Option<(f64, f64)>, dt: f64) -> f64 {
    match (start, cpu_clocks()) {
        (Some((b0, o0)), Some((b1, o1))) if dt > 0.0 => (((b1 - b0) - (o1 - o0)) / dt).max(0.0),
        _ => 0.0,
    }
}

/// Other processes may use at most this many cores during a timed repeat (this 2-core machine
/// is shared with builds); busier repeats are discarded and retried after a pause.
const FOREIGN_MAX: f64 = 0.15;

/// What [`time_updates`] measured.
struct Timing {
    /// Median updates per second over the accepted repeats.
    updates_per_s: f64,
    repeats: usize,
    rejected: usize,
    /// Mean foreign load (cores) over the accepted repeats.
    foreign: f64,
}

/// Time `step` (which runs `per` updates and returns when they are done): a warm-up call, then
/// `repeats` timed repeats of at least `min_s` seconds each (at least one call each); repeats
/// during which other processes used more than [`FOREIGN_MAX`] cores are retried (at most 3x
/// as many tries, then the busy ones count too). Returns the median rate.
fn time_updates(min_s: f64, repeats: usize, per: usize, mut step: impl FnMut() -> Result<(), GpuError>) -> Result<Timing, GpuError> {
    step()?;
    // a slow case (one call longer than 4 repeats' worth): one timed call is the measurement
    let c0 = cpu_clocks();
    let t0 = Instant::now();
    step()?;
    let dt = t0.elapsed().as_secs_f64();
    if dt > 4.0 * min_s {
        return Ok(Timing { updates_per_s: per as f64 / dt, repeats: 1, rejected: 0, foreign: foreign_load(c0, dt) });
    }
    let (mut rates, mut foreign) = (Vec::new(), Vec::new());
    let mut rejected = 0;
    while rates.len() < repeats {
        let c0 = cpu_clocks();
        let t0 = Instant::now();
        let mut n = 0;
        while n < per || t0.elapsed().as_secs_f64() < min_s {
            step()?;
            n += per;
        }
        let dt = t0.elapsed().as_secs_f64();
        let f = foreign_load(c0, dt);
        if f > FOREIGN_MAX && rejected < 2 * repeats {
            rejected += 1;
            std::thread::sleep(std::time::Duration::from_millis(500));
            continue;
        }
        rates.push(n as f64 / dt);
        foreign.push(f);
    }
    rates.sort_by(|a, b| a.total_cmp(b));
    Ok(Timing {
        updates_per_s: rates[rates.len() / 2],
        repeats: rates.len(),
        rejected,
        foreign: foreign.iter().sum::<f64>() / foreign.len() as f64,
    })
}

fn record(case: &Case, device: &str, adapter: &str, t: &Timing, dispatches: Option<usize>) -> Value {
    let s = &case.spec;
    let ups = t.updates_per_s;
    json!({
        "what": "nn_update",
        "net": case.name,
        "device": device,
        "adapter": adapter,
        "model": s.model,
        "D": s.obs,
        "n": s.window,
        "L": s.layers,
        "H": s.hidden,
        "params": s.num_params(),
        "B": case.batch,
        "repeats": t.repeats,
        "rejected_busy_repeats": t.rejected,
        "foreign_load": t.foreign,
        "updates_per_s": ups,
        "samples_per_s": ups * case.batch as f64,
        "dispatches_per_update": dispatches,
        "threads": rayon::current_num_threads(),
    })
}

/// Run every case on every device in `devices` (`Auto` = [`available_devices`]); one JSON object
/// per measurement: "what", "net", "device", "adapter", "model", "D", "n", "L", "H", "params",
/// "B", "updates_per_s", "samples_per_s" (medians over repeats), "dispatches_per_update" (null
/// on the cpu), "repeats", "rejected_busy_repeats", "foreign_load", "threads", and for wgpu
/// devices "stage_ms" (time of each kernel stage alone). `progress` gets each record as soon as
/// its case is done.
pub fn run(devices: &[DeviceKind], sweep: Sweep, mut progress: impl FnMut(&Value)) -> Result<Vec<Value>, GpuError> {
    let mut list: Vec<DeviceKind> = Vec::new();
    for d in devices {
        let expand = if *d == DeviceKind::Auto { available_devices() } else { vec![*d] };
        for e in expand {
            if !list.contains(&e) {
                list.push(e);
            }
        }
    }
    let (min_s, repeats) = if sweep == Sweep::Full { (0.5, 5) } else { (0.3, 3) };
    let cfg = UpdateConfig::default();
    let mut out = Vec::new();
    for dev in list {
        let ctx = match dev {
            DeviceKind::Cpu => None,
            other => Some(gpu::open(other)?),
        };
        for case in cases(sweep) {
            let batches = [Batch::random(&case.spec, case.batch, 1), Batch::random(&case.spec, case.batch, 2)];
            let v = match &ctx {
                None => {
                    let mut u = CpuUpdater::new(&case.spec, cfg, 7);
                    let mut i = 0;
                    let t = time_updates(min_s, repeats, 1, || {
                        u.update(&batches[i % 2]);
                        i += 1;
                        Ok(())
                    })?;
                    record(&case, "cpu", "native", &t, None)
                }
                Some(ctx) => {
                    let mut u = GpuUpdater::new(ctx, &case.spec, cfg, case.batch, &case.spec.init(7))?;
                    u.upload_batch(ctx, &batches[0])?;
                    // several updates per wait, as a training loop submits them
                    let per = 4;
                    let t = time_updates(min_s, repeats, per, || {
                        for _ in 0..per {
                            u.update(ctx);
                        }
                        kernel::wait_idle(ctx)
                    })?;
                    let mut v = record(&case, dev.name(), &ctx.info.name, &t, Some(u.dispatches_per_update()));
                    // per-stage times, unless one update takes seconds
                    if t.updates_per_s > 0.5 {
                        let stages = u.time_stages(ctx, 2)?;
                        v["stage_ms"] =
                            stages.iter().map(|(k, t)| (k.to_string(), json!(t * 1e3))).collect::<serde_json::Map<_, _>>().into();
                    }
                    v
                }
            };
            progress(&v);
            out.push(v);
        }
    }
    Ok(out)
}
