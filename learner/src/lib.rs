//! The trainer: R-TD3 over an environment built on any link (in-process twin, twin over MQTT,
//! hardware). Nothing here knows which link it has, nor draws a picture: the twin, the `quaid`
//! command line, plots, courses and experiments are the lab's (`quaid-lab`, in `learner/lab/`).

pub mod checkpoint;
pub mod config;
pub mod env;
mod error;
pub mod eval;
pub mod fleet;
pub mod heading;
pub mod learner;
mod learning;
pub mod logs;
pub mod record;
pub mod replay;
pub mod rtd3;
pub mod run;
pub mod run_dir;
pub mod train;

pub use config::TrainConfig;
pub use error::LearnerError;
pub use env::{Environment, RobotEnv};
pub use record::{EpisodeRecord, TestRound};
pub use eval::{Candidate, Evaluation, evaluate, select};
pub use run_dir::RunDir;
pub use learner::{LearnerService, PolicySnapshots, TransitionSender};
pub use run::{RunSummary, TrainOptions};
pub use fleet::Member;
pub use train::{resume, resume_fleet, train, train_fleet};
