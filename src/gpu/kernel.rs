//! "Run on this device": compute pipelines with explicit bind-group layouts, buffer
//! creation checked against the adapter's limits, dispatch splitting and readback.
//!
//! Every kernel family owns a small host struct holding [`Kernel`]s built once (see the kernel
//! registries of the `gpu` submodules); nothing here builds a pipeline per dispatch.

use super::shader::WORKGROUP_SIZE;
use super::{GpuContext, GpuError};
use wgpu::util::DeviceExt;

/// The kind of one binding, in binding-index order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    ReadOnly,
    /// `var<storage, read_write>`.
    ReadWrite,
    /// `texture_2d<f32>` of unfilterable floats, read with `textureLoad`.
    Texture,
}

/// One compute pipeline with its explicit bind-group layout (group 0).
pub struct Kernel {
    pub label: &'static str,
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
    pub bindings: Vec<Binding>,
    /// Invocations per workgroup (`const WG` of its source).
    pub workgroup_size: u32,
}

impl Kernel {
    /// Compile `entry` of `wgsl` (a source from [`super::shader::compose`]) with group 0 laid
    /// out as `bindings`. Shader or layout validation errors come back as [`GpuError::Shader`],
    /// not as a panic.
    pub fn new(ctx: &GpuContext, label: &'static str, wgsl: &str, entry: &str, bindings: &[Binding]) -> Result<Kernel, GpuError> {
        Self::sized(ctx, label, wgsl, entry, bindings, WORKGROUP_SIZE)
    }

    /// [`Kernel::new`] for a source composed with workgroup size `workgroup_size`
    /// ([`super::shader::compose_with`]).
    pub fn sized(
        ctx: &GpuContext,
        label: &'static str,
        wgsl: &str,
        entry: &str,
        bindings: &[Binding],
        workgroup_size: u32,
    ) -> Result<Kernel, GpuError> {
        let device = &ctx.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module =
            device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(wgsl.into()) });
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match b {
                    Binding::Texture => wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    buffer => wgpu::BindingType::Buffer {
                        ty: match buffer {
                            Binding::Uniform => wgpu::BufferBindingType::Uniform,
                            Binding::ReadOnly => wgpu::BufferBindingType::Storage { read_only: true },
                            _ => wgpu::BufferBindingType::Storage { read_only: false },
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                },
                count: None,
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries: &entries });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader { kernel: label, msg: err.to_string() });
        }
        Ok(Kernel { label, pipeline, layout, bindings: bindings.to_vec(), workgroup_size })
    }

    /// A bind group over `buffers`, one per binding in order (whole buffers).
    pub fn bind(&self, ctx: &GpuContext, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        self.bind_resources(ctx, buffers.iter().map(|b| b.as_entire_binding()).collect())
    }

    /// A bind group over `resources` (whole buffers, texture views), one per binding in order.
    pub fn bind_resources(&self, ctx: &GpuContext, resources: Vec<wgpu::BindingResource<'_>>) -> wgpu::BindGroup {
        assert_eq!(resources.len(), self.bindings.len(), "kernel {}: wrong number of resources", self.label);
        let entries: Vec<wgpu::BindGroupEntry> =
            resources.into_iter().enumerate().map(|(i, resource)| wgpu::BindGroupEntry { binding: i as u32, resource }).collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(self.label), layout: &self.layout, entries: &entries })
    }

    /// Record a dispatch covering `invocations` invocations of `@workgroup_size(WG)`. Above
    /// 65535 workgroups the grid is split over y; the shader linearises with `linear_id`
    /// (common.wgsl: `gid.x + gid.y * num_workgroups.x * WG`) and bounds-checks.
    pub fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>, group: &wgpu::BindGroup, invocations: u32) {
        let (x, y) = grid(invocations, self.workgroup_size);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Record a dispatch of exactly `groups` workgroups (at most 65535; kernels that index by
    /// `workgroup_id`).
    pub fn dispatch_workgroups(&self, pass: &mut wgpu::ComputePass<'_>, group: &wgpu::BindGroup, groups: u32) {
        assert!((1..=65535).contains(&groups), "kernel {}: {groups} workgroups", self.label);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(groups, 1, 1);
    }
}

/// Workgroup grid (x, y) for `invocations` invocations in workgroups of [`WORKGROUP_SIZE`],
/// with x <= 65535.
pub fn dispatch_grid(invocations: u32) -> (u32, u32) {
    grid(invocations, WORKGROUP_SIZE)
}

fn grid(invocations: u32, wg: u32) -> (u32, u32) {
    let groups = invocations.div_ceil(wg).max(1);
    if groups <= 65535 {
        (groups, 1)
    } else {
        let y = groups.div_ceil(65535);
        (groups.div_ceil(y), y)
    }
}

/// Check a buffer of `bytes` against the device's limits; `storage` also checks the largest
/// storage binding.
pub fn check_size(ctx: &GpuContext, what: &str, bytes: u64, storage: bool) -> Result<(), GpuError> {
    let max_buffer = ctx.limits.max_buffer_size;
    if bytes > max_buffer {
        return Err(GpuError::BufferTooLarge { what: what.to_string(), bytes, limit: max_buffer, limit_name: "max_buffer_size" });
    }
    let max_binding = ctx.limits.max_storage_buffer_binding_size;
    if storage && bytes > max_binding {
        return Err(GpuError::BufferTooLarge {
            what: what.to_string(),
            bytes,
            limit: max_binding,
            limit_name: "max_storage_buffer_binding_size",
        });
    }
    Ok(())
}

/// Usage of a storage buffer that can also be filled, copied and read back.
pub const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

/// A storage buffer initialised from `data` (at least 4 bytes, so empty inputs still bind).
pub fn storage_from<T: bytemuck::Pod>(ctx: &GpuContext, label: &str, data: &[T]) -> Result<wgpu::Buffer, GpuError> {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    check_size(ctx, label, bytes.len() as u64, true)?;
    let contents: Vec<u8> = if bytes.is_empty() { vec![0; 4] } else { bytes.to_vec() };
    Ok(ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: &contents, usage: STORAGE }))
}

/// A zeroed storage buffer of `bytes` bytes (rounded up to 4).
pub fn storage_zeroed(ctx: &GpuContext, label: &str, bytes: u64) -> Result<wgpu::Buffer, GpuError> {
    let bytes = bytes.max(4).div_ceil(4) * 4;
    check_size(ctx, label, bytes, true)?;
    Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: bytes, usage: STORAGE, mapped_at_creation: false }))
}

/// A uniform buffer initialised from `data` (checked against max_uniform_buffer_binding_size).
pub fn uniform_from<T: bytemuck::Pod>(ctx: &GpuContext, label: &str, data: &[T]) -> Result<wgpu::Buffer, GpuError> {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    let limit = ctx.limits.max_uniform_buffer_binding_size;
    if bytes.len() as u64 > limit {
        return Err(GpuError::BufferTooLarge {
            what: label.to_string(),
            bytes: bytes.len() as u64,
            limit,
            limit_name: "max_uniform_buffer_binding_size",
        });
    }
    let mut contents = bytes.to_vec();
    contents.resize(contents.len().max(16).div_ceil(16) * 16, 0);
    Ok(ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &contents,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    }))
}

/// A host-mappable buffer of `bytes` bytes that copies land in.
fn staging_buffer(ctx: &GpuContext, label: &str, bytes: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Map the first `bytes` bytes of the staging buffer `staging` once submission `idx` (which
/// copies into it) has finished, read them and unmap.
fn map_read<T: bytemuck::Pod>(
    ctx: &GpuContext,
    staging: &wgpu::Buffer,
    bytes: u64,
    idx: wgpu::SubmissionIndex,
) -> Result<Vec<T>, GpuError> {
    let slice = staging.slice(..bytes);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(idx), timeout: None }).map_err(|e| GpuError::Device(e.to_string()))?;
    rx.recv().map_err(|e| GpuError::Device(e.to_string()))?.map_err(|e| GpuError::Device(e.to_string()))?;
    let data = slice.get_mapped_range().map_err(|e| GpuError::Device(e.to_string()))?;
    let out = bytemuck::cast_slice::<u8, T>(&data).to_vec();
    drop(data);
    staging.unmap();
    Ok(out)
}

/// A readback one step behind: each [`LaggedReadback::push`] copies a buffer into the next of
/// two staging buffers in a submit of its own, and [`LaggedReadback::take_previous`] maps the
/// copy pushed before the last, which the device has usually finished while it still runs the
/// work submitted after it. So the host never waits for its newest submit.
pub struct LaggedReadback {
    staging: [wgpu::Buffer; 2],
    submitted: [Option<wgpu::SubmissionIndex>; 2],
    next: usize,
    bytes: u64,
}

impl LaggedReadback {
    /// Staging for copies of `bytes` bytes.
    pub fn new(ctx: &GpuContext, label: &str, bytes: u64) -> Self {
        let staging = [staging_buffer(ctx, label, bytes.max(4)), staging_buffer(ctx, label, bytes.max(4))];
        LaggedReadback { staging, submitted: [None, None], next: 0, bytes }
    }

    /// Copy the first bytes of `src` into the next staging buffer (submitted now, after
    /// everything submitted before).
    pub fn push(&mut self, ctx: &GpuContext, src: &wgpu::Buffer) {
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("lagged readback") });
        enc.copy_buffer_to_buffer(src, 0, &self.staging[self.next], 0, self.bytes);
        self.submitted[self.next] = Some(ctx.queue.submit([enc.finish()]));
        self.next = 1 - self.next;
    }

    /// The copy pushed before the last one, once (None if there is none), waiting for it only.
    pub fn take_previous<T: bytemuck::Pod>(&mut self, ctx: &GpuContext) -> Result<Option<Vec<T>>, GpuError> {
        // the older copy is in the buffer the next push will use
        let Some(idx) = self.submitted[self.next].take() else { return Ok(None) };
        Ok(Some(map_read(ctx, &self.staging[self.next], self.bytes, idx)?))
    }
}

/// Copy the first `count` values of `buffer` back to the host and wait. For tests, benchmarks
/// and log intervals only: never inside a step loop ([`LaggedReadback`] is the one that runs
/// per update, one update behind).
pub fn read_back<T: bytemuck::Pod>(ctx: &GpuContext, buffer: &wgpu::Buffer, count: usize) -> Result<Vec<T>, GpuError> {
    let bytes = (count * std::mem::size_of::<T>()) as u64;
    if bytes == 0 {
        return Ok(Vec::new());
    }
    let staging = staging_buffer(ctx, "readback", bytes);
    let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
    enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, bytes);
    let idx = ctx.queue.submit([enc.finish()]);
    map_read(ctx, &staging, bytes, idx)
}

/// Submit nothing new and wait until the queue is idle.
pub fn wait_idle(ctx: &GpuContext) -> Result<(), GpuError> {
    ctx.device.poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(|e| GpuError::Device(e.to_string()))
}
