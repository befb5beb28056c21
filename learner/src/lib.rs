//! The trainer: R-TD3 over an environment built on any link (in-process twin, twin over MQTT,
//! hardware). Nothing here knows which link it has; only [`twin`] (feature `cli`, the binary's
//! part) knows the twin.

pub mod checkpoint;
pub mod config;
pub mod course;
pub mod env;
mod error;
pub mod episode;
pub mod eval;
#[cfg(feature = "cli")]
pub mod experiment;
pub mod heading;
pub mod learner;
pub mod logs;
pub mod plot;
#[cfg(feature = "render")]
pub mod render;
pub mod replay;
pub mod report;
pub mod run_dir;
pub mod train;
pub mod validate;
#[cfg(feature = "cli")]
pub mod twin;

pub use config::TrainConfig;
pub use error::LearnerError;
pub use env::{Environment, RobotEnv};
pub use episode::{EpisodeRecord, TestRound};
pub use eval::{Candidate, Evaluation, evaluate, select};
pub use run_dir::RunDir;
pub use learner::{LearnerService, PolicySnapshots, TransitionSender};
pub use train::{RunSummary, TrainOptions, resume, train};
