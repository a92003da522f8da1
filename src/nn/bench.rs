//! `gridnav bench nn`: the speed of one double-DQN update (forward main(s) in train mode,
//! main(s') and target(s'), TD target, backward, clipping, Adam step) on random replay data
//! already on the device, for the paper network (D = 11, n = 8, L = 3, H = 8) and for H = 64,
//! at B = 256, 4096 and 16384, on each requested device.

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

/// The cases: paper net and H = 64 at B = 256, 4096, 16384 (`quick`: B = 256 and 4096 for the
/// paper net, B = 256 for H = 64).
pub fn cases(quick: bool) -> Vec<Case> {
    let paper = NetSpec::paper();
    let h64 = NetSpec::gru(11, 8, 3, 64);
    let mut v = Vec::new();
    for b in [256, 4096, 16384] {
        if !quick || b <= 4096 {
            v.push(Case { name: "paper", spec: paper.clone(), batch: b });
        }
    }
    for b in [256, 4096, 16384] {
        if !quick || b <= 256 {
            v.push(Case { name: "h64", spec: h64.clone(), batch: b });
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

/// Time `step` (which runs `per` updates and returns when they are done): a warm-up call, then
/// calls until `min_s` seconds have passed (at least 2 calls); returns (updates, seconds).
fn time_updates(min_s: f64, per: usize, mut step: impl FnMut() -> Result<(), GpuError>) -> Result<(usize, f64), GpuError> {
    step()?;
    let t0 = Instant::now();
    let mut n = 0;
    while n < 2 || t0.elapsed().as_secs_f64() < min_s {
        step()?;
        n += per;
    }
    Ok((n, t0.elapsed().as_secs_f64()))
}

fn record(case: &Case, device: &str, adapter: &str, updates: usize, secs: f64, dispatches: Option<usize>) -> Value {
    let s = &case.spec;
    let ups = updates as f64 / secs;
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
        "updates": updates,
        "seconds": secs,
        "updates_per_s": ups,
        "samples_per_s": ups * case.batch as f64,
        "dispatches_per_update": dispatches,
        "threads": rayon::current_num_threads(),
    })
}

/// Run every case on every device in `devices` (`Auto` = [`available_devices`]); one JSON object
/// per measurement (see the module doc). `quick` runs fewer cases for a shorter time.
pub fn run(devices: &[DeviceKind], quick: bool, mut progress: impl FnMut(&Value)) -> Result<Vec<Value>, GpuError> {
    let mut list: Vec<DeviceKind> = Vec::new();
    for d in devices {
        let expand = if *d == DeviceKind::Auto { available_devices() } else { vec![*d] };
        for e in expand {
            if !list.contains(&e) {
                list.push(e);
            }
        }
    }
    let min_s = if quick { 0.3 } else { 1.0 };
    let cfg = UpdateConfig::default();
    let mut out = Vec::new();
    for dev in list {
        let ctx = match dev {
            DeviceKind::Cpu => None,
            other => Some(gpu::open(other)?),
        };
        for case in cases(quick) {
            let batches = [Batch::random(&case.spec, case.batch, 1), Batch::random(&case.spec, case.batch, 2)];
            let v = match &ctx {
                None => {
                    let mut u = CpuUpdater::new(&case.spec, cfg, 7);
                    let mut i = 0;
                    let (n, secs) = time_updates(min_s, 1, || {
                        u.update(&batches[i % 2]);
                        i += 1;
                        Ok(())
                    })?;
                    record(&case, "cpu", "native", n, secs, None)
                }
                Some(ctx) => {
                    let mut u = GpuUpdater::new(ctx, &case.spec, cfg, case.batch, &case.spec.init(7))?;
                    u.upload_batch(ctx, &batches[0])?;
                    // several updates per wait, as a training loop submits them
                    let per = 4;
                    let (n, secs) = time_updates(min_s, per, || {
                        for _ in 0..per {
                            u.update(ctx);
                        }
                        kernel::wait_idle(ctx)
                    })?;
                    let mut v = record(&case, dev.name(), &ctx.info.name, n, secs, Some(u.dispatches_per_update()));
                    let stages = u.time_stages(ctx, 2)?;
                    v["stage_ms"] = stages.iter().map(|(k, t)| (k.to_string(), json!(t * 1e3))).collect::<serde_json::Map<_, _>>().into();
                    v
                }
            };
            progress(&v);
            out.push(v);
        }
    }
    Ok(out)
}
