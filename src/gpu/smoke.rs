//! A trivial kernel (y = 2x + 1) that proves WGSL runs on an adapter; `gridnav info` and the
//! device tests use it.

use super::kernel::{read_back, storage_from, storage_zeroed, Binding, Kernel};
use super::shader::{self, compose};
use super::{GpuContext, GpuError};

/// Host side of `shaders/smoke.wgsl`.
pub struct Smoke {
    kernel: Kernel,
}

impl Smoke {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        Ok(Smoke {
            kernel: Kernel::new(ctx, "smoke", &compose("smoke", &[shader::SMOKE], &[]), "main", &[Binding::ReadOnly, Binding::ReadWrite])?,
        })
    }

    /// y = 2x + 1 on the device. `x`: [N].
    pub fn run(&self, ctx: &GpuContext, x: &[f32]) -> Result<Vec<f32>, GpuError> {
        let xb = storage_from(ctx, "smoke.x", x)?;
        let yb = storage_zeroed(ctx, "smoke.y", (x.len() * 4) as u64)?;
        let group = self.kernel.bind(ctx, &[&xb, &yb]);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.kernel.dispatch(&mut pass, &group, x.len() as u32);
        }
        ctx.queue.submit([enc.finish()]);
        read_back(ctx, &yb, x.len())
    }
}
