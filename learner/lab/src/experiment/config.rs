//! An experiment file (`learner/configs/experiment.toml` is the paper's): the strategies, seeds,
//! courses and validation settings, and each run's training configuration.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use quaid_learner::TrainConfig;
use serde::{Deserialize, Serialize};

use crate::course::{Course, FollowConfig};
use crate::twin::twin_config;

/// An experiment file (`learner/configs/experiment.toml` is the paper's).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    pub name: String,
    pub seeds: Vec<u64>,
    pub courses: Vec<String>,
    /// Runs trained at once (one per core).
    pub jobs: usize,
    pub validation: ValidationConfig,
    #[serde(rename = "strategy")]
    pub strategies: Vec<Strategy>,
    /// What `--quick` changes: fewer seeds, a shorter validation, and `train` merged over every
    /// strategy's configuration.
    pub quick: Quick,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// Each course is followed once per heading period, seconds (the paper: 5; a faster robot
    /// covers more ground between headings, so shorter ones compare like with like).
    pub periods_s: Vec<f64>,
    /// Give up on a course after this long, seconds.
    pub max_time_s: f64,
    /// The twin's seed for validations (not a training seed).
    pub seed: u64,
}

/// One strategy: a training configuration file (relative to the experiment file), and/or a
/// table merged over it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Strategy {
    pub name: String,
    pub config: Option<PathBuf>,
    #[serde(default)]
    pub train: toml::Table,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quick {
    pub seeds: Vec<u64>,
    pub max_time_s: f64,
    pub train: toml::Table,
}

impl ExperimentConfig {
    pub fn load(path: &Path) -> Result<(Self, PathBuf)> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read the experiment file {}", path.display()))?;
        let config: Self = toml::from_str(&text).with_context(|| format!("experiment file {}", path.display()))?;
        config.validate().with_context(|| format!("experiment file {}", path.display()))?;
        Ok((config, path.parent().map(Path::to_path_buf).unwrap_or_default()))
    }

    fn validate(&self) -> Result<()> {
        ensure!(!self.seeds.is_empty() && !self.quick.seeds.is_empty(), "seeds and quick.seeds need at least one seed each");
        ensure!(!self.strategies.is_empty(), "no [[strategy]]: nothing to train");
        ensure!((1..=64).contains(&self.jobs), "jobs must be 1…64, got {}", self.jobs);
        for (i, s) in self.strategies.iter().enumerate() {
            ensure!(!s.name.is_empty() && s.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_".contains(c)), "strategy {i}: name {:?} must be letters, digits, - or _ (it names a folder)", s.name);
            ensure!(self.strategies[..i].iter().all(|o| o.name != s.name), "strategy `{}` is listed twice", s.name);
        }
        for c in &self.courses {
            Course::load(c)?;
        }
        ensure!(!self.validation.periods_s.is_empty(), "validation.periods_s needs at least one period");
        for &p in &self.validation.periods_s {
            FollowConfig { period_s: p, ..Default::default() }.validate()?;
        }
        for t in [self.validation.max_time_s, self.quick.max_time_s] {
            ensure!(t.is_finite() && t > 0.0, "validation times must be positive seconds, got {t}");
        }
        Ok(())
    }

    /// Every validation of a run: the course, its heading period and its folder under
    /// `validate/` (`<course>-<period>s`), courses in order, then periods.
    pub fn validations(&self) -> Result<Vec<(Course, f64, String)>> {
        let mut out = Vec::new();
        for c in &self.courses {
            let course = Course::load(c)?;
            for &p in &self.validation.periods_s {
                let dir = format!("{}-{p}s", course.name);
                out.push((course.clone(), p, dir));
            }
        }
        Ok(out)
    }

    /// The training configuration of `strategy` for `seed` (quick: with `quick.train` merged).
    pub fn train_config(&self, base_dir: &Path, strategy: &Strategy, seed: u64, quick: bool) -> Result<TrainConfig> {
        let mut table = toml::Table::new();
        let mut origin = format!("strategy `{}`", strategy.name);
        if let Some(file) = &strategy.config {
            let path = base_dir.join(file);
            let text = std::fs::read_to_string(&path).with_context(|| format!("strategy `{}`: cannot read {}", strategy.name, path.display()))?;
            table = text.parse().with_context(|| format!("strategy `{}`: {} is not valid TOML", strategy.name, path.display()))?;
            origin = format!("{origin} ({})", path.display());
        }
        quaid_learner::config::merge_config(&mut table, strategy.train.clone());
        if quick {
            quaid_learner::config::merge_config(&mut table, self.quick.train.clone());
        }
        table.insert("seed".into(), toml::Value::Integer(seed as i64));
        let mut config = TrainConfig::from_toml_str(&toml::to_string(&table)?, &origin)?;
        // Runs trained side by side share the cores: each fused update on one thread (the
        // same numbers as on two: the batch's halves are summed in the same fixed order).
        if self.jobs > 1 {
            config.td3.threads = 1;
        }
        // The run saves the twin's resolved settings, not just the file's overrides.
        let twin = twin_config(&config)?;
        config.twin = toml::Table::try_from(&twin).context("re-encoding the twin configuration")?;
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_experiments_load_and_every_strategy_makes_a_training_configuration() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for (file, mode) in [("experiment.toml", quaid_learner::config::ActionMode::Direct), ("gait-experiment.toml", quaid_learner::config::ActionMode::Gait)] {
            let (config, base) = ExperimentConfig::load(&dir.join(file)).unwrap();
            for s in &config.strategies {
                let train = config.train_config(&base, s, 0, false).unwrap();
                assert_eq!(train.action.mode, mode, "{file}: {}", s.name);
            }
        }
    }
}
