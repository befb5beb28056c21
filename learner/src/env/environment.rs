//! The environment as the trainer sees it: a continuous-control task with named per-step
//! metrics, and what one step gives back.

use anyhow::{Result, bail};

use super::layout::Layout;

/// How an episode aggregates a per-step metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Agg {
    Sum,
    Mean,
}

/// How the next episode's heading is chosen.
#[derive(Clone, Copy, Debug)]
pub enum EpisodeKind {
    /// A training episode: the heading strategy draws the offset.
    Train { steps: u64 },
    /// A non-exploration test episode at a fixed offset from the current yaw, radians.
    Test { offset_rad: f64 },
}

#[derive(Debug)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f32,
    /// The state is terminal: no bootstrapping from it.
    pub terminal: bool,
    /// The episode cannot go on (e.g. an intervention moved the robot); the transition that led
    /// here must not be learned from.
    pub truncated: bool,
    /// One value per `Environment::metrics` entry.
    pub metrics: Vec<f64>,
}

/// A continuous-control task as the trainer sees it.
pub trait Environment {
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Names of the per-step metrics and how an episode aggregates them.
    fn metrics(&self) -> &'static [(&'static str, Agg)];
    /// Starts an episode; returns its first observation.
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>>;
    /// Applies an action in [-1, 1]^act_dim.
    fn step(&mut self, action: &[f32]) -> Result<Step>;
    /// The heading offset from the yaw that the last reset drew, radians (logged per episode).
    fn heading_offset_rad(&self) -> Option<f64> {
        None
    }
    /// What the observation and the action hold, part by part, where the environment is the
    /// robot's: the stride actions that `run.turn_noise` steers through and the left-right
    /// mirror map of `run.mirror` come from it. Elsewhere neither applies.
    fn layout(&self) -> Option<&Layout> {
        None
    }
    /// Everything of the environment that changes as it runs, as bytes, for resumable
    /// checkpoints (between episodes): restored into an environment made from the same
    /// configuration, it goes on as this one would. `None`: this environment cannot be saved
    /// (its runs keep networks-only checkpoints and cannot be resumed).
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(None)
    }
    /// Puts the environment into the state [`Environment::save_state`] gave.
    fn load_state(&mut self, _state: &[u8]) -> Result<()> {
        bail!("this environment cannot be resumed")
    }
}
