//! A run's folder: every file and checkpoint a run writes, each named in one place.

use std::path::{Path, PathBuf};

/// A run's folder (`runs/default-seed0/`, README "Set up and run" lists what is in it).
#[derive(Clone, Debug)]
pub struct RunDir(PathBuf);

impl RunDir {
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self(path.into())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    /// The resolved configuration the run trains with.
    pub fn config(&self) -> PathBuf {
        self.0.join("config.toml")
    }

    /// One row per episode, training and test.
    pub fn episodes(&self) -> PathBuf {
        self.0.join("episodes.csv")
    }

    /// One row per gradient update.
    pub fn updates(&self) -> PathBuf {
        self.0.join("updates.csv")
    }

    /// One row per test round: the learning curve.
    pub fn tests(&self) -> PathBuf {
        self.0.join("tests.csv")
    }

    /// The curve drawn: this stem with `.svg` and `.png`.
    pub fn learning_curve(&self) -> PathBuf {
        self.0.join("learning_curve")
    }

    /// How the run ended (or why it stopped).
    pub fn summary(&self) -> PathBuf {
        self.0.join("summary.json")
    }

    /// The candidates' new test figures and which was selected.
    pub fn selection(&self) -> PathBuf {
        self.0.join("selection.csv")
    }

    /// Every transition stored, in order (`crate::replay`).
    pub fn replay_log(&self) -> PathBuf {
        self.0.join("replay.log")
    }

    /// The best test round's checkpoint.
    pub fn best(&self) -> PathBuf {
        self.0.join("checkpoints/best")
    }

    /// The latest checkpoint (each test round, and every `run.checkpoint_every_steps`).
    pub fn latest(&self) -> PathBuf {
        self.0.join("checkpoints/latest")
    }

    /// Everything needed to go on (`quaid train --resume`).
    pub fn resume(&self) -> PathBuf {
        self.0.join("checkpoints/resume")
    }

    /// The candidate chosen when the run ended.
    pub fn selected(&self) -> PathBuf {
        self.0.join("checkpoints/selected")
    }

    /// The networks of a run whose environment cannot be saved, where it stopped.
    pub fn interrupted(&self) -> PathBuf {
        self.0.join("checkpoints/interrupted")
    }

    /// The checkpoints of the best test rounds, `step-<N>` each.
    pub fn candidates(&self) -> PathBuf {
        self.0.join("checkpoints/candidates")
    }

    /// The candidate checkpoint of the test round after step `step`.
    pub fn candidate(&self, step: u64) -> PathBuf {
        self.candidates().join(format!("step-{step}"))
    }
}
