//! The PQM learning core: planning quasi-metric, actor, aimers, the DQN+HER
//! baseline, HER replay and normalisation, and the training loop. Written on
//! candle; it knows nothing of ROS or MuJoCo, and drives any
//! [`pqm_envs::GoalEnv`].

// No function over 80 lines (clippy.toml); clippy -D warnings makes it an error.
#![warn(clippy::too_many_lines)]

pub mod agent;
pub mod checkpoint;
pub mod config;
pub mod continuous;
pub mod curve;
pub mod dense;
pub mod device;
pub mod discrete;
pub mod eval;
pub mod linear_op;
pub mod mlp;
pub mod normalizer;
pub mod optim;
pub mod replay;
pub mod run_folder;
pub mod train;

pub use agent::{Agent, ContinuousAlgo, DiscreteAlgo, GoalTest};
pub use config::{EnvSpec, TrainConfig};
pub use curve::EpochRecord;
pub use train::{AnyAgent, BitFlipTrainer, Trainer};

/// Errors of the learning core.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Env(#[from] pqm_envs::EnvError),
    #[error(transparent)]
    RunFolder(#[from] run_folder::RunFolderError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Result of the learning core.
pub type Result<T> = std::result::Result<T, CoreError>;
