//! The memory a run will need, estimated from its config and task before anything is
//! allocated, and checked against what the machine (cpu) or the adapter (gpu, software) has, so
//! that a too-large config is refused with the estimate instead of aborting mid-allocation.

use super::config::TrainConfig;
use super::task::TrainTask;
use super::AgentError;
use crate::env::cpu::TRANSITION_WORDS;
use crate::gpu::nn::UpdatePlan;
use crate::gpu::Selected;

/// Bytes per part of a run (upper estimates of the big allocations; small ones are ignored).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// The replay ring: `ring_rows() * envs` transitions of `TRANSITION_WORDS` words (on a
    /// wgpu device split over as many storage bindings as it needs).
    pub ring: u64,
    /// Main and target nets, gradient and the two Adam moments: 5 x P floats.
    pub nets: u64,
    /// One update's activations: on the cpu the train forward of the batch on both nets and the
    /// BPTT tape; on a wgpu device the batch windows, the tapes of one tile per workgroup and
    /// the workgroups' partial gradients ([`UpdatePlan`]: bounded whatever the batch).
    pub update: u64,
    /// The acting windows of the N environments and their Q-values.
    pub acting: u64,
    /// The map bank (cells and pair tables of every map).
    pub bank: u64,
}

impl MemoryEstimate {
    /// The estimate for `cfg` on `task`; `gpu` adds what the GPU-resident backend keeps.
    pub fn new(cfg: &TrainConfig, task: &TrainTask, gpu: bool) -> MemoryEstimate {
        let f = 4u64; // bytes per f32 or u32
        let spec = cfg.net_spec();
        let p = spec.num_params() as u64;
        let (b, n, envs) = (cfg.batch as u64, cfg.window as u64, cfg.envs as u64);
        let ring = cfg.ring_rows() as u64 * envs * TRANSITION_WORDS as u64 * f;
        let update = if gpu {
            // the plan on an adapter with WebGPU's default limits (128 MiB storage bindings);
            // a plan that cannot be made is refused by `check`
            match UpdatePlan::new(&spec, cfg.batch, &wgpu::Limits::default(), None, None) {
                Ok(plan) => plan.buffer_bytes(&spec, cfg.batch) - 7 * p * f,
                Err(_) => 0,
            }
        } else {
            // per sample and time step: the input, and per GRU layer h, r, z, n and two pre-activations
            let per_sample = n * (spec.obs as u64 + 6 * (spec.layers * spec.hidden) as u64) + 4 * spec.fc as u64;
            3 * b * per_sample * f
        };
        // with visit marks on, every env's visited-cells bitset over the padded bank (1 bit a cell)
        let padded = task.maps.iter().map(|(_, g, _)| g.width() as u64).max().unwrap_or(0)
            * task.maps.iter().map(|(_, g, _)| g.height() as u64).max().unwrap_or(0);
        let visited = if cfg.visits > 0 { envs * padded.div_ceil(32) * f } else { 0 };
        let acting = envs * (2 * n * spec.obs as u64 + 8) * f + visited;
        // cells of 3 words, and PATCH_WORDS occupancy words per cell with the patch on
        let cell_words = if cfg.patch > 0 { 3 + crate::env::PATCH_WORDS as u64 } else { 3 };
        let bank = task.maps.iter().map(|(_, g, t)| g.len() as u64 * cell_words * f + t.pairs.len() as u64 * 6 * f).sum();
        MemoryEstimate { ring, nets: 5 * p * f, update, acting, bank }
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
    /// wgpu device, a replay ring needing more storage bindings than a kernel may have, or an
    /// update whose buffers cannot be laid out within the adapter's binding limit.
    pub fn check(&self, device: &Selected, cfg: &TrainConfig) -> Result<(), AgentError> {
        let hint = format!(
            "lower --replay-size ({}) or --replay-steps ({}), --envs ({}), --batch ({}) or the net size",
            cfg.replay_size, cfg.replay_steps, cfg.envs, cfg.batch
        );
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
                let limits = &ctx.limits;
                let part = crate::gpu::split::part_len(limits, TRANSITION_WORDS * 4, None) as u64 * TRANSITION_WORDS as u64 * 4;
                let parts = self.ring.div_ceil(part);
                let allowed = limits.max_storage_buffers_per_shader_stage.saturating_sub(crate::gpu::env::STEP_STORAGE_BINDINGS) as u64;
                if parts > allowed {
                    return Err(AgentError::BadInput(format!(
                        "the replay ring ({} transitions) needs {} in {parts} storage bindings of at most {}, but the adapter {} gives a kernel {allowed} for it (run total about {}): {hint}",
                        cfg.ring_rows() * cfg.envs,
                        bytes(self.ring),
                        bytes(part),
                        ctx.info.name,
                        bytes(self.total())
                    )));
                }
                let spec = cfg.net_spec();
                if let Err(e) = UpdatePlan::new(&spec, cfg.batch, limits, crate::gpu::nn::loop_budget(ctx), None) {
                    return Err(AgentError::BadInput(format!("the update does not fit the adapter {}: {e}: {hint}", ctx.info.name)));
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
        TrainTask {
            maps: vec![("m".into(), grid, table)],
            eval_map: 0,
            eval_start: Pos::new(0, 0),
            eval_goal: Pos::new(9, 9),
            movers: Vec::new(),
        }
    }

    #[test]
    fn ring_and_nets_are_counted_exactly() {
        let cfg = TrainConfig { envs: 64, replay_steps: 1000, ..Default::default() };
        let e = MemoryEstimate::new(&cfg, &task(), false);
        assert_eq!(e.ring, 64 * 1000 * TRANSITION_WORDS as u64 * 4);
        assert_eq!(e.nets, 5 * cfg.net_spec().num_params() as u64 * 4);
        assert!(e.total() > e.ring + e.nets);
        let sized = TrainConfig { envs: 4096, ..Default::default() };
        assert_eq!(MemoryEstimate::new(&sized, &task(), false).ring, 15 * 4096 * TRANSITION_WORDS as u64 * 4);
    }

    /// On a wgpu device the update's memory is the plan's (tapes of one tile per workgroup and
    /// the partial gradients), not batch x parameters: H = 64 at B = 4096 needs well under 256 MiB.
    #[test]
    fn gpu_update_memory_follows_the_plan() {
        let cfg = TrainConfig { hidden: 64, batch: 4096, ..Default::default() };
        let e = MemoryEstimate::new(&cfg, &task(), true);
        let spec = cfg.net_spec();
        let plan = UpdatePlan::new(&spec, 4096, &wgpu::Limits::default(), None, None).unwrap();
        assert_eq!(e.update, plan.state_bytes + plan.tape_bytes + plan.partial_bytes + 2 * 4096 * spec.window_len() as u64 * 4 + 4096 * 28);
        assert!(e.update + e.nets < 256 << 20, "{}", e.describe());
        assert!(e.update < 4096 * spec.num_params() as u64 * 4 / 8, "{}", e.describe());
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
