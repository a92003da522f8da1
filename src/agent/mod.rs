//! The DDQN trainer (DESIGN section 5): configuration ([`config`]), replay windows
//! ([`replay`]) and their prioritised draws ([`priority`]), the device abstraction ([`backend`]), the training loop ([`train`]), greedy
//! evaluation ([`eval`]) and checkpoints ([`checkpoint`]).

pub mod backend;
pub mod checkpoint;
pub mod config;
pub mod eval;
pub mod gpu_backend;
pub mod memory;
pub mod priority;
pub mod replay;
pub mod task;
pub mod train;

pub use backend::{make_backend, Backend, CpuBackend, ExactTargets, LearnerState, LogCounters};
pub use config::{ConfigError, TrainConfig};
pub use gpu_backend::GpuBackend;
pub use task::{TaskRecord, TrainTask};
pub use train::{train, MetricsRow, RunDir, Summary};

/// Errors of training and evaluation; each says what went wrong and, where it applies, what
/// was kept.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    #[error(transparent)]
    Map(#[from] crate::map::MapError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// The OS error is part of the message, not a `source()`, so `{e:#}` prints it once.
    #[error("{file}: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("training diverged at iteration {iteration}: {what}{kept}")]
    Diverged { iteration: u64, what: String, kept: String },
    #[error("{0}")]
    Invalid(String),
    /// Bad input to a run: a run folder in use or holding another run, a task record that
    /// does not fit, nothing to resume (exit code 2 at the CLI).
    #[error("{0}")]
    BadInput(String),
}
