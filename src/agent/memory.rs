//! The memory a run will need, estimated from its config and task before anything is
//! allocated, and checked against what the machine (cpu) or the adapter (gpu, software) has, so
//! that a too-large config is refused with the estimate instead of aborting mid-allocation.

use super::config::TrainConfig;
use super::task::TrainTask;
use super::AgentError;
use crate::env::cpu::TRANSITION_WORDS;
use crate::env::OBS_DIM;
use crate::gpu::Selected;

/// Bytes per part of a run (upper estimates of the big allocations; small ones are ignored).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// The replay ring: `replay_steps * envs` transitions of `TRANSITION_WORDS` words.
    pub ring: u64,
    /// Main and target nets, gradient and the two Adam moments: 5 x P floats.
    pub nets: u64,
    /// One update's activations (train forward of the batch on both nets, BPTT tape) and, on a
    /// wgpu device, the per-sample gradient records (B x P floats).
    pub update: u64,
    /// The acting windows of the N environments and their Q-values.
    pub acting: u64,
    /// The map bank (cells and pair tables of every map).
    pub bank: u64,
    /// The largest single buffer on a wgpu device and what it is.
    pub largest: (u64, &'static str),
}

impl MemoryEstimate {
    /// The estimate for `cfg` on `task`; `gpu` adds what the GPU-resident backend keeps.
    pub fn new(cfg: &TrainConfig, task: &TrainTask, gpu: bool) -> MemoryEstimate {
        let f = 4u64; // bytes per f32 or u32
        let spec = cfg.net_spec();
        let p = spec.num_params() as u64;
        let (b, n, envs) = (cfg.batch as u64, cfg.window as u64, cfg.envs as u64);
        let ring = cfg.replay_steps as u64 * envs * TRANSITION_WORDS as u64 * f;
        // per sample and time step: the input, and per GRU layer h, r, z, n and two pre-activations
        let per_sample = n * (OBS_DIM as u64 + 6 * (spec.layers * spec.hidden) as u64) + 4 * spec.fc as u64;
        let records = if gpu { b * p * f } else { 0 };
        let update = 3 * b * per_sample * f + records;
        let acting = envs * (2 * n * OBS_DIM as u64 + 8) * f;
        let bank = task.maps.iter().map(|(_, g, t)| g.len() as u64 * 3 * f + t.pairs.len() as u64 * 6 * f).sum();
        let largest = if records > ring {
            (records, "the per-sample gradient records (batch x parameters)")
        } else {
            (ring, "the replay ring (replay_steps x envs transitions)")
        };
        MemoryEstimate { ring, nets: 5 * p * f, update, acting, bank, largest }
    }

    pub fn total(&self) -> u64 {
        self.ring + self.nets + self.update + self.acting + self.bank
    }

    /// "2.41 GiB (replay ring 2.40 GiB, nets 7.0 KiB, update 1.2 MiB, acting 90.0 KiB, map bank 5.0 KiB)".
    pub fn describe(&self) -> String {
        format!(
            "{} (replay ring {}, nets {}, update {}, acting {}, map bank {})",
            bytes(self.total()),
            bytes(self.ring),
            bytes(self.nets),
            bytes(self.update),
            bytes(self.acting),
            bytes(self.bank)
        )
    }

    /// Refuse a run that cannot fit: on the cpu, more than the machine's available memory; on a
    /// wgpu device, a buffer larger than the adapter's storage binding or buffer limit.
    pub fn check(&self, device: &Selected, cfg: &TrainConfig) -> Result<(), AgentError> {
        let hint = format!("lower --replay-steps ({}), --envs ({}), --batch ({}) or the net size", cfg.replay_steps, cfg.envs, cfg.batch);
        match device {
            Selected::Cpu => {
                if let Some(avail) = available_memory() {
                    if self.total() > avail {
                        return Err(AgentError::BadInput(format!(
                            "the run needs about {} but the machine has {} available: {hint}",
                            self.describe(),
                            bytes(avail)
                        )));
                    }
                }
            }
            Selected::Wgpu(ctx) => {
                let limit = ctx.limits.max_storage_buffer_binding_size.min(ctx.limits.max_buffer_size);
                if self.largest.0 > limit {
                    return Err(AgentError::BadInput(format!(
                        "{} needs {} but the adapter {} binds at most {} per buffer (run total about {}): {hint}",
                        self.largest.1,
                        bytes(self.largest.0),
                        ctx.info.name,
                        bytes(limit),
                        bytes(self.total())
                    )));
                }
            }
        }
        Ok(())
    }
}

/// `MemAvailable` of /proc/meminfo in bytes, where there is one.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// A byte count with a binary unit: "512 B", "7.0 KiB", "2.41 GiB".
pub fn bytes(n: u64) -> String {
    const UNITS: [&str; 4] = ["KiB", "MiB", "GiB", "TiB"];
    if n < 1024 {
        return format!("{n} B");
    }
    let mut v = n as f64 / 1024.0;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    format!("{v:.2} {}", UNITS[u])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::pairs::PairTable;
    use crate::map::{Grid, Pos};

    fn task() -> TrainTask {
        let grid = Grid::new(10, 10);
        let table = PairTable::fixed(&grid, Pos::new(0, 0), Pos::new(9, 9)).unwrap();
        TrainTask { maps: vec![("m".into(), grid, table)], eval_map: 0, eval_start: Pos::new(0, 0), eval_goal: Pos::new(9, 9) }
    }

    #[test]
    fn ring_and_nets_are_counted_exactly() {
        let cfg = TrainConfig { envs: 64, replay_steps: 1000, ..Default::default() };
        let e = MemoryEstimate::new(&cfg, &task(), false);
        assert_eq!(e.ring, 64 * 1000 * TRANSITION_WORDS as u64 * 4);
        assert_eq!(e.nets, 5 * cfg.net_spec().num_params() as u64 * 4);
        assert_eq!(e.largest.0, e.ring);
        assert!(e.total() > e.ring + e.nets);
    }

    #[test]
    fn a_ring_larger_than_the_machine_is_refused_with_the_estimate() {
        let avail = available_memory().expect("/proc/meminfo on Linux");
        // enough replay rows to need more than the machine has
        let rows = (avail / (65536 * TRANSITION_WORDS as u64 * 4) + 1) as usize;
        let cfg = TrainConfig { envs: 65536, replay_steps: rows, ..Default::default() };
        let e = MemoryEstimate::new(&cfg, &task(), false);
        let msg = e.check(&Selected::Cpu, &cfg).unwrap_err().to_string();
        assert!(msg.contains("the machine has") && msg.contains("replay ring") && msg.contains("--replay-steps"), "{msg}");
        let small = TrainConfig::default();
        MemoryEstimate::new(&small, &task(), false).check(&Selected::Cpu, &small).unwrap();
    }

    #[test]
    fn byte_counts_read_naturally() {
        assert_eq!(bytes(512), "512 B");
        assert_eq!(bytes(7 * 1024), "7.00 KiB");
        assert_eq!(bytes(3 << 30), "3.00 GiB");
    }
}
