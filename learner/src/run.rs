//! A training run's plumbing around the algorithm ([`crate::rtd3`]): its logs, progress bar,
//! checkpoints and summary, where it stands for resuming, and what it keeps when the link, the
//! robot or the networks fail.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use quaid_models::GruEncoder;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{write_checkpoint, write_meta};
use crate::config::TrainConfig;
use crate::env::Environment;
use crate::learning::{Learner, LearnerState};
use crate::logs::{write_episode, write_row};
use crate::record::{EpisodeRecord, TestRound};
use crate::run_dir::{RunDir, candidate_steps, prune_candidates};

/// Draws a learning curve: a stem (`.svg` and `.png` to add) and the test rounds so far.
pub type DrawCurve = fn(&Path, &[TestRound]) -> Result<()>;

/// Overrides from the command line.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Training steps (default: episodes × episode_steps).
    pub steps: Option<u64>,
    /// Draw a progress bar (also prints one line per test round).
    pub progress: bool,
    /// Draw progress on this bar instead (one of several, e.g. in `quaid experiment`); its
    /// prefix names the run. Test rounds are printed only where bars are not drawn (a log).
    pub bar: Option<ProgressBar>,
    /// Set (by a signal handler) to stop at the next step: the run ends as after a link
    /// failure — a resumable checkpoint in `checkpoints/resume/`, `summary.json` written —
    /// with [`crate::LearnerError::Stopped`].
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Draws the learning curve after each test round: called with [`RunDir::learning_curve`]
    /// (a stem, `.svg` and `.png` to add) and the test rounds so far. The library draws no
    /// pictures itself; `quaid train` passes `quaid_lab::plot::draw_curve`.
    pub draw_curve: Option<DrawCurve>,
}

/// `summary.json`: how a run ended.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSummary {
    pub steps: u64,
    pub episodes: usize,
    pub updates: u64,
    pub wall_s: f64,
    pub steps_per_s: f64,
    pub best: Option<TestRound>,
    pub last: Option<TestRound>,
    /// The candidate chosen at the end (`checkpoints/selected`): its mean over the new rounds,
    /// `after_step` the step it was saved at.
    pub selected: Option<TestRound>,
    /// Transitions in the replay buffer at the end: = steps while it has room (a step is
    /// counted when its transition is stored; one cut short by an outage is neither).
    pub transitions: u64,
    pub out: PathBuf,
    /// Why the run stopped early (the link or the robot failed), if it did.
    pub error: Option<String>,
    /// A fleet run's collected transitions as the learner received them, per robot (their sum
    /// is `steps`: none lost).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transitions_by_robot: Option<Vec<(String, u64)>>,
}

impl RunSummary {
    /// Reads a run's `summary.json`.
    pub fn read(dir: &RunDir) -> Result<Self> {
        let path = dir.summary();
        let text = std::fs::read_to_string(&path).with_context(|| format!("{} has no summary.json: is it a finished run?", dir.path().display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a run's summary.json", path.display()))
    }
}

/// Where a run stands between two episodes: `trainer.bin` of its resumable checkpoint (postcard:
/// every float exactly as it was; JSON's text floats need not read back to the same bits).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Progress {
    /// Steps to train to.
    pub(crate) total: u64,
    pub(crate) step: u64,
    pub(crate) episode: usize,
    /// The exploration stream (warm-up actions and noise).
    pub(crate) rng: ChaCha8Rng,
    pub(crate) best: Option<TestRound>,
    pub(crate) last: Option<TestRound>,
    pub(crate) curve: Vec<TestRound>,
    pub(crate) interventions: f64,
    pub(crate) learner: LearnerState,
    /// Bytes of `episodes.csv` and `tests.csv` the checkpoint covers (`updates.csv`: one row
    /// per update).
    pub(crate) episodes_csv_bytes: u64,
    pub(crate) tests_csv_bytes: u64,
    /// Wall time of the run before, seconds.
    pub(crate) wall_s: f64,
}

/// A run's plumbing around the algorithm ([`rtd3::train_episodes`]): its logs, progress,
/// checkpoints and summary.
pub(crate) struct Run<'a> {
    pub(crate) config: &'a TrainConfig,
    pub(crate) dir: &'a RunDir,
    pub(crate) options: &'a TrainOptions,
    pub(crate) bar: ProgressBar,
    pub(crate) episodes_csv: BufWriter<File>,
    pub(crate) tests_csv: BufWriter<File>,
    pub(crate) intervention_col: Option<usize>,
    pub(crate) began: Instant,
    pub(crate) first_step: u64,
    /// A fleet's robots and the learner's count of their transitions (for the summary).
    pub(crate) fleet: Option<(Vec<String>, std::sync::Arc<std::sync::Mutex<crate::learning::Tally>>)>,
}

impl Run<'_> {
    /// Set (by a signal handler) to stop at the next step.
    pub(crate) fn stop(&self) -> Option<&std::sync::atomic::AtomicBool> {
        self.options.stop.as_deref()
    }

    /// `episodes.csv`, which test episodes are logged to as well.
    pub(crate) fn episodes_csv(&mut self) -> &mut BufWriter<File> {
        &mut self.episodes_csv
    }

    /// A training episode that began at `start_step` has ended: its row, the progress bar.
    pub(crate) fn trained(&mut self, p: &mut Progress, start_step: u64, record: &EpisodeRecord) -> Result<()> {
        write_episode(&mut self.episodes_csv, record)?;
        if let Some(i) = self.intervention_col {
            p.interventions += record.metrics[i];
        }
        self.bar.set_position(p.step);
        // The warm-up runs without updates, several times faster than what follows: estimate
        // the time left from the steps after it.
        let warmup = self.config.run.warmup_steps as u64;
        if start_step < warmup && p.step >= warmup {
            self.bar.reset_eta();
        }
        self.bar.set_message(format!("episode {} return {:.1} interventions {}", p.episode + 1, record.ret, p.interventions));
        Ok(())
    }

    /// A test round: its row, the curve, the `latest`, `best` and candidate checkpoints, a line.
    pub(crate) fn tested(&mut self, p: &mut Progress, learner: &mut dyn Learner, encoder: &GruEncoder, round: TestRound) -> Result<()> {
        let (dir, step) = (self.dir, p.step);
        write_row(&mut self.tests_csv, step, &round)?;
        p.curve.push(round.clone());
        if let Some(draw) = self.options.draw_curve {
            draw(&dir.learning_curve(), &p.curve)?;
        }
        learner.save(&dir.latest(), encoder, step, Some(&round))?;
        let improved = p.best.as_ref().is_none_or(|b| round.mean_return > b.mean_return);
        if improved {
            learner.save(&dir.best(), encoder, step, Some(&round))?;
            p.best = Some(round.clone());
        }
        if candidate_steps(&p.curve, self.config.run.candidates).contains(&step) {
            learner.save(&dir.candidate(step), encoder, step, Some(&round))?;
        }
        let line = format!(
            "step {step:>7}  test return {:>8.2}{}  {}",
            round.mean_return,
            if improved { " (best)" } else { "       " },
            round.metrics.iter().filter(|(n, _)| !n.starts_with("r_")).map(|(n, v)| format!("{n} {v:.3}")).collect::<Vec<_>>().join("  ")
        );
        // Without a terminal (output piped into a log) the bar is hidden: print the line.
        match (&self.options.bar, self.bar.is_hidden()) {
            // Several runs' bars (not drawn into a log): the line names its run.
            (Some(b), true) => eprintln!("{}{line}", b.prefix()),
            (Some(_), false) => {}
            (None, true) if self.options.progress => eprintln!("{line}"),
            (None, _) => self.bar.println(line),
        }
        p.last = Some(round);
        Ok(())
    }

    /// Every `run.checkpoint_every_steps` (and at the end): `latest`, and the resumable one.
    pub(crate) fn checkpoint(&mut self, p: &Progress, start_step: u64, learner: &mut dyn Learner, encoder: &GruEncoder, env: &dyn Environment) -> Result<()> {
        let (every, step) = (self.config.run.checkpoint_every_steps, p.step);
        let crossed = every > 0 && step / every > start_step / every;
        if crossed {
            learner.save(&self.dir.latest(), encoder, step, p.last.as_ref())?;
        }
        if crossed || step >= p.total {
            self.save_resumable(p, learner, encoder, env.save_state()?)?;
        }
        Ok(())
    }

    /// Saves where the run stands into `checkpoints/resume` (between episodes, or where it
    /// stopped), `env_state` the environment's ([`Environment::save_state`]); false where the
    /// environment cannot be saved.
    pub(crate) fn save_resumable(&mut self, p: &Progress, learner: &mut dyn Learner, encoder: &GruEncoder, env_state: Option<Vec<u8>>) -> Result<bool> {
        let Some(env_state) = env_state else { return Ok(false) };
        let mut logs = Vec::new();
        for w in [&mut self.episodes_csv, &mut self.tests_csv] {
            w.flush()?;
            w.get_ref().sync_data()?;
            logs.push(w.get_ref().metadata()?.len());
        }
        let wall_s = p.wall_s + self.began.elapsed().as_secs_f64();
        write_checkpoint(&self.dir.resume(), |tmp| {
            let learner_state = learner.save_training(tmp)?;
            encoder.save(&tmp.join("encoder.bpk"))?;
            std::fs::write(tmp.join("env.bin"), &env_state)?;
            let updates = learner_state.updates;
            let progress = Progress { learner: learner_state, episodes_csv_bytes: logs[0], tests_csv_bytes: logs[1], wall_s, ..p.clone() };
            std::fs::write(tmp.join("trainer.bin"), postcard::to_allocvec(&progress)?)?;
            write_meta(tmp, p.step, updates, encoder.hidden(), p.last.as_ref())
        })
        .context("saving the resumable checkpoint")?;
        // Candidates that left the best few go only once a checkpoint no longer lists them.
        prune_candidates(self.dir, &candidate_steps(&p.curve, self.config.run.candidates))?;
        Ok(true)
    }

    pub(crate) fn summary(&self, p: &Progress, updates: u64, transitions: u64, error: Option<String>) -> RunSummary {
        let elapsed = self.began.elapsed().as_secs_f64();
        let (wall_s, steps_per_s) = (p.wall_s + elapsed, (p.step - self.first_step) as f64 / elapsed);
        let transitions_by_robot = self.fleet.as_ref().map(|(names, tally)| {
            let live = tally.lock().map(|t| t.live.clone()).unwrap_or_else(|p| p.into_inner().live.clone());
            names.iter().enumerate().map(|(i, n)| (n.clone(), live.get(i).copied().unwrap_or(0))).collect()
        });
        RunSummary { steps: p.step, episodes: p.episode, updates, wall_s, steps_per_s, best: p.best.clone(), last: p.last.clone(), selected: None, transitions, out: self.dir.path().to_path_buf(), error, transitions_by_robot }
    }

    /// The robot or the link failed, or a stop was asked for: keeps everything, says where.
    /// `env_state`: the environment's state where it stopped ([`Environment::save_state`]).
    pub(crate) fn salvage(&mut self, e: anyhow::Error, p: &Progress, mut learner: Box<dyn Learner>, encoder: &GruEncoder, env_state: Result<Option<Vec<u8>>>) -> anyhow::Error {
        let (dir, out) = (self.dir, self.dir.path());
        // Diverged networks (a non-finite loss, or a non-finite action from the policy) are not
        // worth keeping: the checkpoints of before are.
        let diverged = matches!(e.downcast_ref::<crate::LearnerError>(), Some(crate::LearnerError::Diverged { .. } | crate::LearnerError::BadAction(_)));
        let interrupted = dir.interrupted();
        let saved = match diverged {
            true => Err(anyhow::anyhow!("diverged")),
            false => env_state.and_then(|state| self.save_resumable(p, &mut *learner, encoder, state)).and_then(|resumable| match resumable {
                true => Ok(format!("everything is saved in {}: go on with `quaid train --resume {}`", dir.resume().display(), out.display())),
                // An environment that cannot be saved: the networks at least.
                false => learner.save(&interrupted, encoder, p.step, None).map(|()| format!("the networks are saved in {}", interrupted.display())),
            }),
        };
        let (updates, transitions) = learner.finish().unwrap_or((0, 0));
        let summary = self.summary(p, updates, transitions, Some(format!("{e:#}")));
        let written = serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from).and_then(|s| Ok(std::fs::write(dir.summary(), s)?));
        let kept = match (saved, diverged) {
            (Ok(saved), _) => saved,
            (Err(_), true) => "the diverged networks were not saved (checkpoints/best, latest and resume are from before)".into(),
            (Err(s), false) => format!("saving what was learned failed too: {s:#}"),
        };
        let kept = match written {
            Ok(()) => kept,
            Err(w) => format!("{kept}; writing {} failed: {w:#}", dir.summary().display()),
        };
        let stopped = matches!(e.downcast_ref::<crate::LearnerError>(), Some(crate::LearnerError::Stopped));
        let what = if stopped { "stopped on request" } else { "training stopped" };
        e.context(format!("{what} at step {} (episode {}); {kept}", p.step, p.episode))
    }
}

/// Puts `bar` at `step` with its rate and ETA counted from here: a resumed run's steps before
/// were not taken by this process (counted, they made the rate look 5× what it is).
pub(crate) fn start_at(bar: &ProgressBar, step: u64) {
    bar.set_position(step);
    // The estimator takes the position in only when it ticks; then its rate starts over.
    bar.tick();
    bar.reset_eta();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resumed_bar_counts_its_rate_from_the_steps_of_this_process_only() {
        let bar = ProgressBar::hidden();
        bar.set_length(1_000_000);
        start_at(&bar, 500_000);
        // 1000 steps/s from here on: 50 steps every 50 ms.
        for i in 1..=10 {
            std::thread::sleep(std::time::Duration::from_millis(50));
            bar.set_position(500_000 + 50 * i);
            bar.tick();
        }
        let rate = bar.per_sec();
        assert!((300.0..3000.0).contains(&rate), "{rate} steps/s, not ≈ 1000");
    }
}
