//! What the training loop asks of a learner, wherever it runs: in the loop
//! ([`crate::rtd3::SyncLearner`]) or on its own thread ([`crate::learner`]).

use std::path::Path;

use anyhow::Result;
use quaid_models::GruEncoder;
use rand_chacha::ChaCha8Rng;

use crate::record::TestRound;
use crate::replay::LogMark;

/// The replay buffer and the networks, as the loop sees them.
pub(crate) trait Learner {
    /// The deterministic action of the current policy.
    fn act(&mut self, state: &[f32]) -> Vec<f32>;
    /// Takes a collected step's transition (`step`: steps so far); it may run updates.
    fn observe(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool, step: u64) -> Result<()>;
    /// Takes a transition that is no step of its own (a mirror image): stored, no updates.
    fn store(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()>;
    /// Saves the policy (with `encoder`) as a checkpoint into `dir`.
    fn save(&mut self, dir: &Path, encoder: &GruEncoder, step: u64, round: Option<&TestRound>) -> Result<()>;
    /// Writes what a resumed run needs of the learner into `dir` (a checkpoint being made).
    fn save_training(&mut self, dir: &Path) -> Result<LearnerState>;
    /// Stops; returns (updates made, transitions in the replay buffer).
    fn finish(self: Box<Self>) -> Result<(u64, u64)>;
}

/// Where a learner stands beside its networks, for resuming ([`Learner::save_training`]).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct LearnerState {
    pub(crate) rng: ChaCha8Rng,
    pub(crate) credit: f64,
    pub(crate) received: u64,
    /// Updates made: also the rows of `updates.csv` the checkpoint covers.
    pub(crate) updates: u64,
    pub(crate) replay: Option<LogMark>,
}

/// Collected transitions the learner received, per robot tag (a fleet's).
#[derive(Clone, Debug, Default)]
pub struct Tally {
    pub live: Vec<u64>,
}
