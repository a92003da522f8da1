//! Grids, MovingAI files, area types, reward and discount fields, the map generator and
//! reachable start/goal pair tables (DESIGN section 2 and 3), and moving obstacles with their
//! sidecar files ([`movers`], issue 14).

pub mod field;
pub mod generate;
pub mod grid;
pub mod movers;
pub mod movingai;
pub mod pairs;

pub use field::{area_type, AreaType, Preset, RewardField, RewardParams};
pub use grid::{action_between, Grid, Move, Pos, ACTIONS, ACTION_COST, ACTION_NAMES, MAX_SIDE, NUM_ACTIONS};
pub use movers::{movers_for, read_movers, write_movers, Mode, Mover, MoverError, Movers};
pub use movingai::{read_map, read_scen, write_map, ScenRow};

/// Errors from reading, validating or generating maps. Each names the file (and where it
/// applies the line and column) and the problem.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{file}:{line}:{col}: {msg}")]
    Parse { file: String, line: usize, col: usize, msg: String },
    /// The OS error is part of the message, not a `source()`, so a printed chain says it once.
    #[error("{file}: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{0}")]
    Invalid(String),
}
