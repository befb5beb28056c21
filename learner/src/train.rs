//! Training runs: a fresh one ([`train`]) or one going on from its resumable checkpoint
//! ([`resume`]) — the networks, the replay buffer, the learner and the run's plumbing
//! ([`crate::run`]) set up, then the algorithm ([`crate::rtd3`]), then the selection among the
//! best test rounds' checkpoints.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use indicatif::{ProgressBar, ProgressStyle};
use quaid_models::Td3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{Schedule, TrainConfig};
use crate::env::Environment;
use crate::eval::select;
use crate::fleet::Member;
use crate::learner::Concurrent;
use crate::learning::{Learner, LearnerState};
use crate::logs::{Covered, csv, csv_resumed};
use crate::replay::Replay;
use crate::rtd3::{self, SyncLearner};
use crate::run::{Progress, Run, RunSummary, TrainOptions, start_at};
use crate::run_dir::{RunDir, candidate_steps, prune_candidates};

const UPDATES_HEADER: &str = "update,step,critic_loss,actor_loss,q_mean";

/// Trains on `env` and writes the run into `out`: `config.toml`, `episodes.csv`, `updates.csv`,
/// `tests.csv`, `replay.log`, `checkpoints/{best,latest,resume,candidates,selected}/`,
/// `selection.csv`, `summary.json`.
pub fn train(config: &TrainConfig, env: &mut dyn Environment, out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    start(config, Robots::One(env), out, options)
}

/// Trains a fleet ([`crate::fleet`]): every robot on its own thread, one learner; the run as
/// [`train`] writes it, `episodes.csv` with `robot` and `source` columns, `summary.json` with
/// the transitions per robot. At least two robots.
pub fn train_fleet(config: &TrainConfig, members: &mut [Member], out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    ensure!(members.len() >= 2, "a fleet needs at least two robots ({} given)", members.len());
    start(config, Robots::Fleet(members), out, options)
}

fn start(config: &TrainConfig, robots: Robots, out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating the run directory {}", out.display()))?;
    std::fs::write(RunDir::new(out).config(), toml::to_string(&config.for_saving())?).context("saving the resolved configuration")?;
    run(config, robots, &RunDir::new(out), options, None)
}

/// Continues the run in `out` from its resumable checkpoint (`checkpoints/resume`, or the one
/// before it where that one is damaged): networks and targets, optimizers, replay, every random
/// stream, counters, heading strategy, the environment (on the in-process twin, the robot's
/// whole physical state too), logs cut back to the checkpoint and appended to. `config` is the
/// run's own (`out/config.toml`); `options.steps`, if given, is the new total. With the
/// in-process twin and the sync schedule the run goes on bit for bit as if never stopped.
/// A run stopped before its first resumable checkpoint starts over.
pub fn resume(config: &TrainConfig, env: &mut dyn Environment, out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    go_on(config, Robots::One(env), out, options)
}

/// Continues a fleet run as [`resume`] does one robot's: each robot from where it stood (a
/// robot new to the run starts fresh; one missing from the fleet sits it out).
pub fn resume_fleet(config: &TrainConfig, members: &mut [Member], out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    ensure!(members.len() >= 2, "a fleet needs at least two robots ({} given)", members.len());
    go_on(config, Robots::Fleet(members), out, options)
}

fn go_on(config: &TrainConfig, robots: Robots, out: &Path, options: &TrainOptions) -> Result<RunSummary> {
    let dir = RunDir::new(out);
    let resume_dir = dir.resume();
    if !resume_dir.exists() && !crate::checkpoint::previous(&resume_dir).exists() {
        eprintln!("{} stopped before its first resumable checkpoint: starting it over", out.display());
        return run(config, robots, &dir, options, None);
    }
    let from = crate::checkpoint::verified(&resume_dir).with_context(|| format!("{} cannot be resumed", out.display()))?;
    let path = from.join("trainer.bin");
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let progress: Progress = postcard::from_bytes(&bytes).with_context(|| format!("{} does not decode", path.display()))?;
    eprintln!("resuming {} at step {} (episode {}) from {}", out.display(), progress.step, progress.episode, from.display());
    run(config, robots, &dir, options, Some((from, progress)))
}

/// The robots a run trains on: one environment, or a fleet's (each on its own thread).
pub(crate) enum Robots<'a> {
    One(&'a mut dyn Environment),
    Fleet(&'a mut [Member]),
}

impl Robots<'_> {
    /// The first robot's environment (the shapes, the metrics, the selection at the end).
    fn first(&mut self) -> &mut dyn Environment {
        match self {
            Robots::One(env) => &mut **env,
            Robots::Fleet(members) => &mut *members[0].env,
        }
    }
}

pub(crate) fn run(config: &TrainConfig, mut robots: Robots, dir: &RunDir, options: &TrainOptions, resumed: Option<(PathBuf, Progress)>) -> Result<RunSummary> {
    let out = dir.path();
    let fleet = matches!(robots, Robots::Fleet(_));
    let env = robots.first();
    ensure!(!config.run.mirror || env.layout().and_then(|l| l.mirror()).is_some(), "run.mirror = true, but this environment has no left-right mirror map");
    let device = quaid_models::burn::prelude::Device::flex();
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    let encoder = config.encoder(obs_dim, &device);
    let state_dim = obs_dim + encoder.hidden();
    let mut td3 = Td3::new(config.td3.clone(), state_dim, act_dim, config.seed, &device);
    let mut replay = Replay::new(config.run.replay_capacity, state_dim, act_dim);
    let metric_names: Vec<&'static str> = env.metrics().iter().map(|(n, _)| *n).collect();
    let header = format!("kind,episode,start_step,steps,return,{},heading_offset_deg{}", metric_names.join(","), if fleet { ",robot,source" } else { "" });
    let tests_header = format!("after_step,mean_return,{}", metric_names.join(","));
    let (sync, episodes_csv, tests_csv, mut p, env_state) = match resumed {
        None => {
            replay.log_to(&dir.replay_log())?;
            let updates_csv = csv(&dir.updates(), UPDATES_HEADER)?;
            let rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5a_4d1e);
            let sync = SyncLearner { td3, replay, rng, credit: 0.0, received: 0, log: Box::new(updates_csv), config: config.clone() };
            let progress = Progress {
                total: config.total_steps(),
                step: 0,
                episode: 0,
                rng: ChaCha8Rng::seed_from_u64(config.seed ^ 0xe7_910e),
                best: None,
                last: None,
                curve: Vec::new(),
                interventions: 0.0,
                learner: LearnerState { rng: ChaCha8Rng::seed_from_u64(0), credit: 0.0, received: 0, updates: 0, replay: None },
                episodes_csv_bytes: 0,
                tests_csv_bytes: 0,
                wall_s: 0.0,
            };
            (sync, csv(&dir.episodes(), &header)?, csv(&dir.tests(), &tests_header)?, progress, None)
        }
        Some((checkpoint, progress)) => {
            let from = |what: &str| format!("resuming from {}: {what}", checkpoint.display());
            td3.load_training(&checkpoint).with_context(|| from("the networks"))?;
            let mark = progress.learner.replay.with_context(|| from("the checkpoint has no replay log mark"))?;
            replay.resume_log(&dir.replay_log(), mark).with_context(|| from("the replay buffer"))?;
            let env_path = checkpoint.join("env.bin");
            let env_state = std::fs::read(&env_path).with_context(|| format!("reading {}", env_path.display()))?;
            if let Robots::One(env) = &mut robots {
                env.load_state(&env_state).with_context(|| from("the environment"))?;
            }
            let updates_csv = csv_resumed(&dir.updates(), Covered::Lines(progress.learner.updates + 1))?;
            let l = &progress.learner;
            let sync = SyncLearner { td3, replay, rng: l.rng.clone(), credit: l.credit, received: l.received, log: Box::new(updates_csv), config: config.clone() };
            let episodes = csv_resumed(&dir.episodes(), Covered::Bytes(progress.episodes_csv_bytes))?;
            let tests = csv_resumed(&dir.tests(), Covered::Bytes(progress.tests_csv_bytes))?;
            // Candidates saved after the checkpoint are saved again, as they were.
            prune_candidates(dir, &candidate_steps(&progress.curve, config.run.candidates))?;
            (sync, episodes, tests, progress, Some(env_state))
        }
    };
    p.total = options.steps.unwrap_or(p.total);
    let bar = match &options.bar {
        Some(bar) => bar.clone(),
        None if options.progress => ProgressBar::new(p.total),
        None => ProgressBar::hidden(),
    };
    bar.set_length(p.total);
    start_at(&bar, p.step);
    bar.set_style(ProgressStyle::with_template("{prefix}{elapsed_precise} [{bar:30}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}").expect("template").progress_chars("=> "));
    let intervention_col = metric_names.iter().position(|n| *n == "interventions");
    let mut run = Run { config, dir, options, bar, episodes_csv, tests_csv, intervention_col, began: Instant::now(), first_step: p.step, fleet: None };
    let learner = match &mut robots {
        Robots::One(env) => {
            let mut learner: Box<dyn Learner> = match config.run.schedule {
                Schedule::Sync => Box::new(sync),
                Schedule::Concurrent => Box::new(Concurrent::new(sync)),
            };
            let outcome = rtd3::train_episodes(&mut run, &mut **env, &encoder, &mut *learner, &mut p);
            run.bar.finish_and_clear();
            if let Err(e) = outcome {
                let state = env.save_state();
                return Err(run.salvage(e, &p, learner, &encoder, state));
            }
            learner
        }
        Robots::Fleet(members) => crate::fleet::train(&mut run, members, &encoder, sync, &mut p, env_state.as_deref())?,
    };
    let (updates, transitions) = learner.finish()?;
    let mut summary = run.summary(&p, updates, transitions, None);
    if config.run.selection_rounds > 0 && !p.curve.is_empty() {
        prune_candidates(dir, &candidate_steps(&p.curve, config.run.candidates))?;
        let rounds = config.run.selection_rounds;
        if options.progress || options.bar.is_some() {
            eprintln!("{}selecting among the best {} test rounds' checkpoints: {rounds} new rounds each", options.bar.as_ref().map(|b| b.prefix()).unwrap_or_default(), config.run.candidates);
        }
        let (candidates, chosen) = select(config, robots.first(), dir, rounds, options.progress)
            .with_context(|| format!("training finished and is saved in {}, but selecting among its candidates failed (again: `quaid select {}`)", out.display(), out.display()))?;
        summary.selected = Some(candidates[chosen].retest.clone());
    }
    std::fs::write(dir.summary(), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}
