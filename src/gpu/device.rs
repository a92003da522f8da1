//! "Get a device": adapter discovery and the `--device auto|gpu|software|cpu` choice
//! (DESIGN section 6). Everything that runs kernels takes a [`GpuContext`] from here, so the
//! CLI and the tests share one code path.

use super::GpuError;
use serde::Serialize;

/// The device a user asks for (`--device`, or the `GRIDNAV_DEVICE` environment variable).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// A hardware GPU if there is one, else the native CPU backend.
    #[default]
    Auto,
    /// The WGSL kernels on a hardware GPU (error if there is none).
    Gpu,
    /// The same WGSL kernels on a software adapter (Mesa lavapipe or llvmpipe).
    Software,
    /// The native CPU backend (plain Rust; also the reference).
    Cpu,
}

impl DeviceKind {
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Auto => "auto",
            DeviceKind::Gpu => "gpu",
            DeviceKind::Software => "software",
            DeviceKind::Cpu => "cpu",
        }
    }
}

/// What one wgpu adapter is, as `gridnav info` prints it.
#[derive(Clone, Debug, Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    /// True for a hardware GPU (discrete, integrated or virtual), false for a software rasteriser.
    pub hardware: bool,
}

impl AdapterSummary {
    pub fn from_info(info: &wgpu::AdapterInfo) -> Self {
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend).to_lowercase(),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            hardware: is_hardware(info),
        }
    }
}

fn is_hardware(info: &wgpu::AdapterInfo) -> bool {
    matches!(info.device_type, wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu | wgpu::DeviceType::VirtualGpu)
}

fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

fn instance() -> wgpu::Instance {
    // with_env: honour WGPU_BACKEND=vulkan|gl and friends
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle().with_env())
}

/// Every adapter wgpu can see, Vulkan first.
pub fn enumerate_adapters() -> Vec<wgpu::Adapter> {
    let mut adapters = pollster::block_on(instance().enumerate_adapters(wgpu::Backends::all()));
    adapters.sort_by_key(|a| backend_rank(a.get_info().backend));
    adapters
}

fn backend_rank(b: wgpu::Backend) -> u8 {
    match b {
        wgpu::Backend::Vulkan => 0,
        wgpu::Backend::Metal => 0,
        wgpu::Backend::Dx12 => 1,
        wgpu::Backend::Gl => 2,
        _ => 3,
    }
}

/// A device to run kernels on: the adapter, its device and queue, and what it is.
pub struct GpuContext {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with (the adapter's own).
    pub limits: wgpu::Limits,
    /// The optional features the device was created with: [`wgpu::Features::SUBGROUP`] where
    /// the adapter has it, nothing else.
    pub features: wgpu::Features,
}

impl GpuContext {
    /// Open a device on `adapter`, asking for all of the adapter's limits and, of the optional
    /// features, subgroup operations where the adapter has them (kernels check
    /// [`GpuContext::features`] and fall back without).
    pub fn from_adapter(adapter: wgpu::Adapter) -> Result<Self, GpuError> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let features = adapter.features() & wgpu::Features::SUBGROUP;
        let desc = wgpu::DeviceDescriptor {
            label: Some("gridnav"),
            required_limits: limits.clone(),
            required_features: features,
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| GpuError::RequestDevice { adapter: info.name.clone(), msg: e.to_string() })?;
        Ok(GpuContext { adapter, device, queue, info, limits, features })
    }

    /// A short description: "llvmpipe (LLVM 15.0.6, 256 bits) (vulkan, Cpu)".
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }

    pub fn summary(&self) -> AdapterSummary {
        AdapterSummary::from_info(&self.info)
    }
}

/// Open the WGSL device of the given kind: `Gpu` wants a hardware adapter, `Software` a
/// software one. `Auto` takes a hardware GPU if there is one, else a software adapter (callers
/// that also have the CPU backend use [`resolve`] instead). `Cpu` is not a wgpu device.
pub fn open(kind: DeviceKind) -> Result<GpuContext, GpuError> {
    let adapters = enumerate_adapters();
    let pick = |want_hw: bool| {
        adapters.iter().position(|a| {
            let i = a.get_info();
            if want_hw {
                is_hardware(&i)
            } else {
                is_software(&i)
            }
        })
    };
    let idx = match kind {
        DeviceKind::Gpu => pick(true),
        DeviceKind::Software => pick(false),
        DeviceKind::Auto => pick(true).or_else(|| pick(false)),
        DeviceKind::Cpu => return Err(GpuError::NotAGpuDevice),
    };
    let Some(idx) = idx else {
        let found: Vec<String> = adapters.iter().map(|a| AdapterSummary::from_info(&a.get_info()).name).collect();
        return Err(GpuError::NoAdapter { wanted: kind.name(), found });
    };
    let adapter = adapters.into_iter().nth(idx).unwrap();
    GpuContext::from_adapter(adapter)
}

/// The device a run uses after `auto` is resolved.
pub enum Selected {
    /// WGSL kernels on a wgpu device (hardware GPU or software adapter).
    Wgpu(Box<GpuContext>),
    /// The native CPU backend.
    Cpu,
}

/// What `auto` would choose without opening anything: "gpu" or "cpu".
pub fn auto_choice(adapters: &[wgpu::Adapter]) -> DeviceKind {
    if adapters.iter().any(|a| is_hardware(&a.get_info())) {
        DeviceKind::Gpu
    } else {
        DeviceKind::Cpu
    }
}

/// Resolve a device request. `auto` picks a hardware GPU if there is one, else the native CPU
/// backend, and says so on stderr in one line (the software adapter is for testing the GPU
/// path, not for speed: DESIGN section 6).
pub fn resolve(kind: DeviceKind) -> Result<Selected, GpuError> {
    match kind {
        DeviceKind::Cpu => Ok(Selected::Cpu),
        DeviceKind::Gpu | DeviceKind::Software => Ok(Selected::Wgpu(Box::new(open(kind)?))),
        DeviceKind::Auto => match open(DeviceKind::Gpu) {
            Ok(ctx) => {
                eprintln!("device auto: using the GPU {}", ctx.describe());
                Ok(Selected::Wgpu(Box::new(ctx)))
            }
            Err(_) => {
                eprintln!("device auto: no hardware GPU found, using the native CPU backend");
                Ok(Selected::Cpu)
            }
        },
    }
}
