//! The GPU path: device selection ([`device`]), pipelines and buffers ([`kernel`]), the WGSL
//! source of every kernel ([`shader`]), and one module per kernel family.

pub mod device;
pub mod env;
pub mod kernel;
pub mod nn;
pub mod replay;
pub mod shader;
pub mod smoke;
pub mod split;

pub use device::{open, resolve, AdapterSummary, DeviceKind, GpuContext, Selected};
pub use kernel::{Binding, Kernel};

/// Errors of the GPU path: each says what was asked and what the adapter allows.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no {wanted} adapter found (adapters seen: {found:?}); run scripts/setup.sh to install Mesa's Vulkan software driver, or use --device cpu")]
    NoAdapter { wanted: &'static str, found: Vec<String> },
    #[error("device `cpu` is the native backend, not a wgpu adapter")]
    NotAGpuDevice,
    #[error("could not open a device on adapter {adapter}: {msg}")]
    RequestDevice { adapter: String, msg: String },
    #[error("{what} needs {bytes} bytes but the adapter's {limit_name} is {limit}")]
    BufferTooLarge { what: String, bytes: u64, limit: u64, limit_name: &'static str },
    #[error("kernel {kernel}: shader or pipeline validation failed: {msg}")]
    Shader { kernel: &'static str, msg: String },
    #[error("device error: {0}")]
    Device(String),
    #[error("{0}")]
    Invalid(String),
}
