//! R-TD3, the paper's algorithm (Böhm, Chapman, Pounds, §III): TD3 whose state is the current
//! observation joined to the hidden vector of an untrained, frozen GRU unrolled from the start of
//! each episode, `s = [o ‖ h]`. That state is what the replay buffer, the actor and the critics
//! see. Read top to bottom:
//!
//! 1. [`train_episodes`]: episodes of exploration; a round of test episodes every
//!    `run.test_every`; checkpoints.
//! 2. [`run_episode`]: one episode — the encoder reset and stepped once per observation, an
//!    action, the environment's step, the transition handed on (and, with `run.mirror`, its
//!    left-right mirror image).
//! 3. [`Explorer`]: uniform random actions through the warm-up, then the policy plus Gaussian
//!    noise (and `run.turn_noise`, steering through the stride actions in gait mode).
//! 4. [`test_round`]: the deterministic policy, one episode per test heading offset.
//! 5. [`SyncLearner`]: the replay buffer and the update schedule — `run.updates_per_step` TD3
//!    updates per stored transition once the warm-up is over (the update itself is
//!    `quaid_models::Td3::update`; the same learner on its own thread: [`crate::learner`]).
//!
//! Where the run's files go, how it resumes and what it leaves when something fails:
//! [`crate::train`].

use std::fs::File;
use std::io::{BufWriter, Write};

use anyhow::Result;
use quaid_models::{GruEncoder, Td3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::TrainConfig;
use crate::env::{Agg, EpisodeKind, Environment};
use crate::checkpoint::save_checkpoint;
use crate::learning::{Learner, LearnerState};
use crate::logs::write_episode;
use crate::record::{EpisodeRecord, TestRound, mean_round};
use crate::replay::Replay;
use crate::run::{Progress, Run};

/// `run.turn_noise` holds each steering offset this many steps (2 s at 20 Hz: long enough to
/// turn the robot, where white noise per step averages out).
pub const TURN_NOISE_HOLD_STEPS: usize = 40;

/// Trains until `p.total` steps: the loop of a run, fresh or resumed (`p` says where it stands).
pub(crate) fn train_episodes(run: &mut Run, env: &mut dyn Environment, encoder: &GruEncoder, learner: &mut dyn Learner, p: &mut Progress) -> Result<()> {
    let config = run.config;
    while p.step < p.total {
        let start_step = p.step;
        let (limit, episode) = (config.run.episode_steps.min((p.total - p.step) as usize), p.episode);
        let mut explorer = Explorer::new(learner, p, config, env, run.stop());
        let record = run_episode(env, encoder, EpisodeKind::Train { steps: start_step }, limit, episode, start_step, &mut explorer)?;
        run.trained(p, start_step, &record)?;
        p.episode += 1;
        if p.episode.is_multiple_of(config.run.test_every) || p.step >= p.total {
            let round = test_round(config, env, encoder, learner, p.episode, p.step, run.episodes_csv())?;
            run.tested(p, learner, encoder, round)?;
        }
        run.checkpoint(p, start_step, learner, encoder, env)?;
    }
    Ok(())
}

/// Who acts in an episode, and what happens to the transitions.
pub trait Agent {
    fn act(&mut self, state: &[f32]) -> Vec<f32>;
    /// Receives every transition that may be learned from.
    fn learn(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()>;
    /// Whether it wants each transition's mirror image too (`run.mirror`).
    fn mirrors(&self) -> bool {
        false
    }
    /// Receives a transition's mirror image, after the transition itself: stored, not a step.
    fn learn_mirrored(&mut self, _s: &[f32], _a: &[f32], _r: f32, _s2: &[f32], _done: bool) -> Result<()> {
        Ok(())
    }
    /// Whether the episode is to end before its next step (a fleet's budget is spent).
    fn done(&self) -> bool {
        false
    }
}

/// One episode of at most `limit` steps.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_episode(
    env: &mut dyn Environment,
    encoder: &GruEncoder,
    kind: EpisodeKind,
    limit: usize,
    episode: usize,
    start_step: u64,
    agent: &mut dyn Agent,
) -> Result<EpisodeRecord> {
    let aggs: Vec<Agg> = env.metrics().iter().map(|(_, a)| *a).collect();
    let obs = env.reset(kind)?;
    let mut h = encoder.step(&obs, &encoder.reset());
    let mut state = [obs.as_slice(), &h].concat();
    // Mirror images (`run.mirror`) of what the learner is shown, the encoder run over them.
    let mirror = if agent.mirrors() { Some(env.layout().and_then(|l| l.mirror()).ok_or_else(|| anyhow::anyhow!("run.mirror: this environment has no mirror map"))?.clone()) } else { None };
    let mut mirrored = mirror.as_ref().map(|m| {
        let o = m.obs.apply(&obs);
        let h = encoder.step(&o, &encoder.reset());
        let state = [o.as_slice(), &h].concat();
        (h, state)
    });
    let heading_offset_deg = env.heading_offset_rad().map_or(f64::NAN, f64::to_degrees);
    let kind_name = if matches!(kind, EpisodeKind::Test { .. }) { "test" } else { "train" };
    let mut record = EpisodeRecord { kind: kind_name, episode, start_step, steps: 0, ret: 0.0, metrics: vec![0.0; aggs.len()], heading_offset_deg, robot: None };
    for _ in 0..limit {
        if agent.done() {
            break;
        }
        let action = agent.act(&state);
        let step = env.step(&action)?;
        record.steps += 1;
        record.ret += step.reward as f64;
        for (m, v) in record.metrics.iter_mut().zip(&step.metrics) {
            *m += v;
        }
        if step.truncated {
            break;
        }
        h = encoder.step(&step.obs, &h);
        let next = [step.obs.as_slice(), &h].concat();
        let mirror_view = match (mirror.as_ref(), mirrored.as_mut()) {
            (Some(m), Some((h_m, s_m))) => {
                let o = m.obs.apply(&step.obs);
                *h_m = encoder.step(&o, h_m);
                Some(std::mem::replace(s_m, [o.as_slice(), h_m.as_slice()].concat()))
            }
            _ => None,
        };
        agent.learn(&state, &action, step.reward, &next, step.terminal)?;
        // The reward's terms are all symmetric: the mirror image earns the same.
        if let (Some(m), Some(s), Some((_, s2))) = (&mirror, &mirror_view, &mirrored) {
            agent.learn_mirrored(s, &m.action(&action), step.reward, s2, step.terminal)?;
        }
        if step.terminal {
            break;
        }
        state = next;
    }
    for (m, agg) in record.metrics.iter_mut().zip(&aggs) {
        if *agg == Agg::Mean && record.steps > 0 {
            *m /= record.steps as f64;
        }
    }
    Ok(record)
}

/// Exploration's actions: uniform random through the warm-up, then the policy's plus Gaussian
/// noise (and `run.turn_noise`, steering through the stride actions in gait mode).
pub(crate) struct Exploration {
    noise: Normal<f64>,
    act_dim: usize,
    /// The environment's stride actions (left, right), which `run.turn_noise` steers through,
    /// the episode's steering offset and the policy actions taken so far.
    stride: Option<[usize; 2]>,
    turn: f32,
    acts: usize,
}

impl Exploration {
    /// For one episode on `env`.
    pub(crate) fn new(config: &TrainConfig, env: &dyn Environment) -> Self {
        let noise = Normal::new(0.0, config.run.exploration_noise.max(1e-12)).expect("finite σ");
        Self { noise, act_dim: env.act_dim(), stride: env.layout().and_then(|l| l.stride_actions()), turn: 0.0, acts: 0 }
    }

    /// The action at `step` (steps collected so far): random in the warm-up, else `policy`'s, noised.
    pub(crate) fn act(&mut self, config: &TrainConfig, step: u64, rng: &mut ChaCha8Rng, policy: impl FnOnce() -> Vec<f32>) -> Vec<f32> {
        let run = &config.run;
        if step < run.warmup_steps as u64 {
            return (0..self.act_dim).map(|_| rng.random_range(-1.0..=1.0)).collect();
        }
        let mut action = policy();
        let explore = run.exploration_noise > 0.0;
        if let Some([left, right]) = self.stride
            && run.turn_noise > 0.0
        {
            if self.acts.is_multiple_of(TURN_NOISE_HOLD_STEPS) {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                self.turn = (run.turn_noise * z) as f32;
            }
            action[left] += self.turn;
            action[right] -= self.turn;
        }
        self.acts += 1;
        action.into_iter().map(|a| (a + if explore { self.noise.sample(rng) as f32 } else { 0.0 }).clamp(-1.0, 1.0)).collect()
    }
}

/// A transition that may be stored: Ctrl-C not pressed, reward and observation finite (a custom
/// environment, or a bug, handing over NaN is caught before it is stored). `step`: the steps
/// stored before it.
pub(crate) fn admit(stop: Option<&std::sync::atomic::AtomicBool>, r: f32, s2: &[f32], step: u64) -> Result<()> {
    if stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
        return Err(crate::LearnerError::Stopped.into());
    }
    if !r.is_finite() || !s2.iter().all(|v| v.is_finite()) {
        return Err(crate::LearnerError::NonFinite(format!("the environment's step {} gave reward {r} and observation {s2:?}; nothing of it was stored", step + 1)).into());
    }
    Ok(())
}

/// Training's actor: [`Exploration`] with the learner's policy; every transition to the learner.
pub(crate) struct Explorer<'a> {
    learner: &'a mut dyn Learner,
    step: &'a mut u64,
    rng: &'a mut ChaCha8Rng,
    exploration: Exploration,
    config: &'a TrainConfig,
    stop: Option<&'a std::sync::atomic::AtomicBool>,
}

impl<'a> Explorer<'a> {
    fn new(learner: &'a mut dyn Learner, p: &'a mut Progress, config: &'a TrainConfig, env: &dyn Environment, stop: Option<&'a std::sync::atomic::AtomicBool>) -> Self {
        let (step, rng) = (&mut p.step, &mut p.rng);
        Self { learner, step, rng, exploration: Exploration::new(config, env), config, stop }
    }
}

impl Agent for Explorer<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        let learner = &mut *self.learner;
        self.exploration.act(self.config, *self.step, self.rng, || learner.act(state))
    }

    fn learn(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        admit(self.stop, r, s2, *self.step)?;
        *self.step += 1;
        self.learner.observe(s, a, r, s2, done, *self.step)
    }

    fn mirrors(&self) -> bool {
        self.config.run.mirror
    }

    fn learn_mirrored(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.learner.store(s, a, r, s2, done)
    }
}

/// Test episodes' actor: the deterministic policy, nothing learned.
struct Tester<'a>(&'a mut dyn Learner);

impl Agent for Tester<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        self.0.act(state)
    }
    fn learn(&mut self, _: &[f32], _: &[f32], _: f32, _: &[f32], _: bool) -> Result<()> {
        Ok(())
    }
}

/// A round of test episodes after `step`, one per `run.test_heading_offsets_deg`, each logged.
pub(crate) fn test_round(config: &TrainConfig, env: &mut dyn Environment, encoder: &GruEncoder, learner: &mut dyn Learner, episode: usize, step: u64, log: &mut BufWriter<File>) -> Result<TestRound> {
    let names: Vec<&str> = env.metrics().iter().map(|(n, _)| *n).collect();
    let mut records = Vec::new();
    for &offset in &config.run.test_heading_offsets_deg {
        let kind = EpisodeKind::Test { offset_rad: offset.to_radians() };
        let r = run_episode(env, encoder, kind, config.run.episode_steps, episode, step, &mut Tester(learner))?;
        write_episode(log, &r)?;
        records.push(r);
    }
    Ok(mean_round(step, &records, &names))
}

/// The replay buffer, the TD3 networks and the update schedule, run in the control loop.
pub(crate) struct SyncLearner {
    pub(crate) td3: Td3,
    pub(crate) replay: Replay,
    /// Draws the minibatches.
    pub(crate) rng: ChaCha8Rng,
    /// Updates earned and not yet made (`run.updates_per_step` per transition).
    pub(crate) credit: f64,
    /// Transitions received (the learner service's clock for warm-up and updates_per_step).
    pub(crate) received: u64,
    /// `updates.csv`.
    pub(crate) log: Box<dyn Write + Send>,
    pub(crate) config: TrainConfig,
}

impl Learner for SyncLearner {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        self.td3.act(state)
    }

    /// Stores a transition and runs the updates it has earned.
    fn observe(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool, step: u64) -> Result<()> {
        self.replay.push(s, a, r, s2, done);
        self.received += 1;
        if step < self.config.run.warmup_steps as u64 || self.replay.len() < self.config.td3.batch_size {
            return Ok(());
        }
        self.credit += self.config.run.updates_per_step;
        while self.credit >= 1.0 {
            self.update(step)?;
        }
        Ok(())
    }

    fn store(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.replay.push(s, a, r, s2, done);
        Ok(())
    }

    fn save(&mut self, dir: &std::path::Path, encoder: &GruEncoder, step: u64, round: Option<&TestRound>) -> Result<()> {
        save_checkpoint(&self.td3, encoder, dir, step, round, None)
    }

    /// Writes the networks, optimizers and update count into `dir`, syncs the replay log and
    /// `updates.csv`; returns the rest of where the learner stands.
    fn save_training(&mut self, dir: &std::path::Path) -> Result<LearnerState> {
        self.log.flush()?;
        self.td3.save_training(dir)?;
        let replay = self.replay.sync_log()?;
        Ok(LearnerState { rng: self.rng.clone(), credit: self.credit, received: self.received, updates: self.td3.updates(), replay })
    }

    fn finish(mut self: Box<Self>) -> Result<(u64, u64)> {
        self.log.flush()?;
        Ok((self.td3.updates(), self.replay.len() as u64))
    }
}

impl SyncLearner {
    /// One TD3 update on a fresh minibatch, logged; spends one unit of credit.
    pub(crate) fn update(&mut self, step: u64) -> Result<quaid_models::UpdateStats> {
        self.credit -= 1.0;
        let batch = self.replay.sample(self.config.td3.batch_size, &mut self.rng);
        let stats = self.td3.update(&batch);
        for (what, v) in [("the critic loss", Some(stats.critic_loss)), ("the actor loss", stats.actor_loss), ("the mean Q", Some(stats.q_mean))] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(crate::LearnerError::Diverged { update: self.td3.updates(), what: what.into() }.into());
            }
        }
        let actor = stats.actor_loss.map(|l| l.to_string()).unwrap_or_default();
        writeln!(self.log, "{},{step},{},{actor},{}", self.td3.updates(), stats.critic_loss, stats.q_mean)?;
        Ok(stats)
    }
}
