//! A run's folder: every file and checkpoint a run writes, each named in one place, and which
//! candidate checkpoints it keeps.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::record::TestRound;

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

/// The steps of the best `k` rounds of `curve` by mean return (the earlier of equal ones).
pub(crate) fn candidate_steps(curve: &[TestRound], k: usize) -> Vec<u64> {
    let mut order: Vec<&TestRound> = curve.iter().collect();
    order.sort_by(|a, b| b.mean_return.total_cmp(&a.mean_return));
    order.iter().take(k).map(|r| r.after_step).collect()
}

/// Removes every candidate checkpoint of `run` (with its `.prev`, `.tmp`) whose step is not in
/// `keep`. Candidates are only removed here, so a resumable checkpoint's list is always on disk.
pub(crate) fn prune_candidates(run: &RunDir, keep: &[u64]) -> Result<()> {
    let dir = run.candidates();
    let Ok(entries) = std::fs::read_dir(&dir) else { return Ok(()) };
    for entry in entries {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let step = name.strip_prefix("step-").and_then(|s| s.split('.').next()).and_then(|s| s.parse::<u64>().ok());
        if step.is_none_or(|s| !keep.contains(&s)) {
            let path = entry.path();
            let removed = if entry.file_type()?.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
            removed.with_context(|| format!("removing {}", path.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round(after_step: u64, mean_return: f64) -> TestRound {
        TestRound { after_step, mean_return, metrics: Vec::new() }
    }

    #[test]
    fn the_candidates_are_the_best_rounds_and_only_others_are_pruned() {
        let curve = [round(10, 1.0), round(20, 3.0), round(30, 2.0), round(40, 3.0), round(50, -1.0)];
        assert_eq!(candidate_steps(&curve, 3), vec![20, 40, 30], "equal returns: the earlier first");
        assert_eq!(candidate_steps(&curve, 9).len(), 5);
        assert!(candidate_steps(&curve, 0).is_empty());
        let run = RunDir::new(std::env::temp_dir().join(format!("quaid-prune-{}", std::process::id())));
        for name in ["step-20", "step-30", "step-30.prev", "step-50", "step-50.tmp", "junk"] {
            std::fs::create_dir_all(run.candidates().join(name)).unwrap();
        }
        std::fs::write(run.candidates().join("step-50.encoder.bpk"), b"").unwrap();
        prune_candidates(&run, &[20, 30]).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(run.candidates()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        left.sort();
        assert_eq!(left, ["step-20", "step-30", "step-30.prev"]);
        std::fs::remove_dir_all(run.path()).unwrap();
        prune_candidates(&RunDir::new(std::env::temp_dir().join("quaid-no-such-run")), &[]).unwrap();
    }
}
