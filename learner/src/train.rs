//! R-TD3 training runs: the control loop, the two update schedules, test episodes, checkpoints,
//! CSV logs and a progress bar.
//!
//! The agent's state is `[observation ‖ GRU hidden]`: the frozen encoder is reset at every
//! episode start and stepped once per observation, and that state is what the replay buffer,
//! the actor and the critics see.


use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use quaid_models::Td3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::config::{Schedule, TrainConfig};
use crate::env::{EpisodeKind, Environment};
use crate::episode::{Agent, TestRound, run_episode, test_round};
use crate::learner::{Learner, SyncLearner};
use crate::logs::{csv, learning_curve, write_episode, write_row};
use crate::replay::Replay;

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
    /// failure — networks saved in `checkpoints/interrupted/`, `summary.json` written — with
    /// [`crate::LearnerError::Stopped`].
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub steps: u64,
    pub episodes: usize,
    pub updates: u64,
    pub wall_s: f64,
    pub steps_per_s: f64,
    pub best: Option<TestRound>,
    pub last: Option<TestRound>,
    /// Transitions in the replay buffer at the end: = steps while it has room (a step is
    /// counted when its transition is stored; one cut short by an outage is neither).
    pub transitions: u64,
    pub out: PathBuf,
    /// Why the run stopped early (the link or the robot failed), if it did.
    pub error: Option<String>,
}

/// Trains on `env` and writes the run into `out`: `config.toml`, `episodes.csv`, `updates.csv`,
/// `tests.csv`, `checkpoints/{best,latest}/`, `summary.json`.
pub fn train(config: &TrainConfig, env: &mut dyn Environment, out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating the run directory {}", out.display()))?;
    std::fs::write(out.join("config.toml"), toml::to_string(&config.for_saving())?).context("saving the resolved configuration")?;
    let device = config.run.backend.device()?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    let encoder = config.encoder.init(obs_dim, config.seed ^ 0x6e7c_0de7, &device);
    let state_dim = obs_dim + encoder.hidden();
    let td3 = Td3::new(config.td3.clone(), state_dim, act_dim, config.seed, &device);
    let updates_csv = csv(out, "updates.csv", "update,step,critic_loss,actor_loss,q_mean")?;
    let replay = Replay::new(config.run.replay_capacity, state_dim, act_dim);
    let sync = SyncLearner::new(td3, replay, ChaCha8Rng::seed_from_u64(config.seed ^ 0x5a_4d1e), Box::new(updates_csv), config.clone());
    let mut learner = match config.run.schedule {
        Schedule::Sync => Learner::Sync(sync),
        Schedule::Concurrent => Learner::concurrent(sync),
    };
    let metric_names: Vec<&str> = env.metrics().iter().map(|(n, _)| *n).collect();
    let header = format!("kind,episode,start_step,steps,return,{},heading_offset_deg", metric_names.join(","));
    let mut episodes_csv = csv(out, "episodes.csv", &header)?;
    let mut tests_csv = csv(out, "tests.csv", &format!("after_step,mean_return,{}", metric_names.join(",")))?;

    let total = options.steps.unwrap_or(config.total_steps());
    let bar = match &options.bar {
        Some(bar) => bar.clone(),
        None if options.progress => ProgressBar::new(total),
        None => ProgressBar::hidden(),
    };
    bar.set_length(total);
    bar.set_style(ProgressStyle::with_template("{prefix}{elapsed_precise} [{bar:30}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}").expect("template").progress_chars("=> "));
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0xe7_910e);
    let noise = Normal::new(0.0, config.run.exploration_noise.max(1e-12)).expect("finite σ");
    let began = Instant::now();
    let (mut step, mut episode) = (0u64, 0usize);
    let (mut best, mut last): (Option<TestRound>, Option<TestRound>) = (None, None);
    let mut interventions = 0.0;
    let intervention_col = metric_names.iter().position(|n| *n == "interventions");
    let mut curve: Vec<TestRound> = Vec::new();
    let mut run = || -> Result<()> {
        while step < total {
            let start_step = step;
            let limit = config.run.episode_steps.min((total - step) as usize);
            let mut agent = Explorer { learner: &mut learner, step: &mut step, rng: &mut rng, noise, act_dim, config, stop: options.stop.as_deref() };
            let record = run_episode(env, &encoder, EpisodeKind::Train { steps: start_step }, limit, episode, start_step, &mut agent)?;
            write_episode(&mut episodes_csv, &record)?;
            let every = config.run.checkpoint_every_steps;
            if every > 0 && step / every > start_step / every {
                learner.save(&out.join("checkpoints/latest"), &encoder, step, last.as_ref())?;
            }
            if let Some(i) = intervention_col {
                interventions += record.metrics[i];
            }
            bar.set_position(step);
            // The warm-up runs without updates, several times faster than what follows: estimate
            // the time left from the steps after it.
            if start_step < config.run.warmup_steps as u64 && step >= config.run.warmup_steps as u64 {
                bar.reset_eta();
            }
            bar.set_message(format!("episode {} return {:.1} interventions {interventions}", episode + 1, record.ret));
            episode += 1;
            if episode % config.run.test_every == 0 || step >= total {
                let round = test_round(config, env, &encoder, &mut learner, episode, step, &mut episodes_csv, &metric_names)?;
                write_row(&mut tests_csv, step, &round)?;
                curve.push(round.clone());
                learning_curve(out, &curve)?;
                learner.save(&out.join("checkpoints/latest"), &encoder, step, Some(&round))?;
                let improved = best.as_ref().is_none_or(|b| round.mean_return > b.mean_return);
                if improved {
                    learner.save(&out.join("checkpoints/best"), &encoder, step, Some(&round))?;
                    best = Some(round.clone());
                }
                let line = format!(
                    "step {step:>7}  test return {:>8.2}{}  {}",
                    round.mean_return,
                    if improved { " (best)" } else { "       " },
                    round.metrics.iter().filter(|(n, _)| !n.starts_with("r_")).map(|(n, v)| format!("{n} {v:.3}")).collect::<Vec<_>>().join("  ")
                );
                // Without a terminal (output piped into a log) the bar is hidden: print the line.
                match (&options.bar, bar.is_hidden()) {
                    // Several runs' bars (not drawn into a log): the line names its run.
                    (Some(b), true) => eprintln!("{}{line}", b.prefix()),
                    (Some(_), false) => {}
                    (None, true) if options.progress => eprintln!("{line}"),
                    (None, _) => bar.println(line),
                }
                last = Some(round);
            }
        }
        Ok(())
    };
    let outcome = run();
    if let Err(e) = outcome {
        // The robot or the link failed: keep what was learned, say where it is.
        bar.finish_and_clear();
        let dir = out.join("checkpoints/interrupted");
        // Diverged networks (a non-finite loss, or a non-finite action from the policy) are not
        // worth keeping: the checkpoints of the test rounds are.
        let diverged = matches!(e.downcast_ref::<crate::LearnerError>(), Some(crate::LearnerError::Diverged { .. } | crate::LearnerError::BadAction(_)));
        let saved = if diverged { Err(anyhow::anyhow!("diverged")) } else { learner.save(&dir, &encoder, step, None) };
        let (updates, transitions) = learner.finish().unwrap_or((0, 0));
        let wall_s = began.elapsed().as_secs_f64();
        let summary = RunSummary { steps: step, episodes: episode, updates, wall_s, steps_per_s: step as f64 / wall_s, best, last, transitions, out: out.to_path_buf(), error: Some(format!("{e:#}")) };
        std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
        let kept = match (saved, diverged) {
            (Ok(()), _) => format!("the networks are saved in {}", dir.display()),
            (Err(_), true) => "the diverged networks were not saved (checkpoints/best and latest are from before)".into(),
            (Err(s), false) => format!("saving the networks failed too: {s:#}"),
        };
        return Err(e.context(format!("training stopped at step {step} (episode {episode}); {kept}")));
    }
    bar.finish_and_clear();
    let (updates, transitions) = learner.finish()?;
    let wall_s = began.elapsed().as_secs_f64();
    let summary = RunSummary { steps: step, episodes: episode, updates, wall_s, steps_per_s: step as f64 / wall_s, best, last, transitions, out: out.to_path_buf(), error: None };
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}

/// Training: random actions during the warm-up, then the policy plus Gaussian exploration noise.
struct Explorer<'a> {
    learner: &'a mut Learner,
    step: &'a mut u64,
    rng: &'a mut ChaCha8Rng,
    noise: Normal<f64>,
    act_dim: usize,
    config: &'a TrainConfig,
    stop: Option<&'a std::sync::atomic::AtomicBool>,
}

impl Agent for Explorer<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        if *self.step < self.config.run.warmup_steps as u64 {
            return (0..self.act_dim).map(|_| self.rng.random_range(-1.0..=1.0)).collect();
        }
        let explore = self.config.run.exploration_noise > 0.0;
        let action = self.learner.act(state);
        action.into_iter().map(|a| (a + if explore { self.noise.sample(self.rng) as f32 } else { 0.0 }).clamp(-1.0, 1.0)).collect()
    }

    fn learn(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        if self.stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
            return Err(crate::LearnerError::Stopped.into());
        }
        *self.step += 1;
        self.learner.observe(s, a, r, s2, done, *self.step)
    }
}
