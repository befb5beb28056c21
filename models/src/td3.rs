//! TD3 (Fujimoto et al., 2018): twin critics, clipped target-policy smoothing, a delayed actor
//! and Polyak-averaged targets.
//!
//! The online networks live on the autodiff device; the targets and the acting policy are plain
//! snapshots (`valid()`), so no graph is ever recorded through them. The whole TD target is
//! computed on the plain device and lifted into the critic's graph as a constant.

use std::path::Path;

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::fused::{self, FusedNets};
use crate::polyak::polyak;
use crate::{Actor, ActorConfig, Critic, CriticConfig, ModelError, host, matrix, seeded};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td3Config {
    /// Hidden layer sizes of the actor and of each critic.
    pub hidden: Vec<usize>,
    pub batch_size: usize,
    /// Discount factor γ.
    pub gamma: f64,
    /// Polyak coefficient τ of the target updates.
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Standard deviation of the target-policy smoothing noise.
    pub policy_noise: f64,
    /// The smoothing noise is clipped to ±noise_clip.
    pub noise_clip: f64,
    /// The actor and the targets are updated once every `policy_delay` critic updates.
    pub policy_delay: usize,
    /// Adam's ε (PyTorch's default 1e-8; burn's is 1e-5).
    pub adam_epsilon: f32,
    /// "fused": the hand-fused update (`crate::fused`); "burn": burn's autodiff and optimizer on
    /// one core (the reference; the fused one computes the same within 1e-5).
    #[serde(default)]
    pub update: UpdatePath,
    /// Threads of the fused update: 1 or 2 (it splits each batch in two fixed halves, so both
    /// give the same numbers; 2 uses the second core).
    #[serde(default = "two")]
    pub threads: usize,
}

fn two() -> usize {
    2
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdatePath {
    Burn,
    #[default]
    Fused,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            hidden: vec![128, 128],
            batch_size: 256,
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            adam_epsilon: 1e-8,
            update: UpdatePath::Fused,
            threads: 2,
        }
    }
}

impl Td3Config {
    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("td3.{name} must be a positive number, got {v}")) };
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(format!("td3.hidden must list one or more non-zero layer sizes, got {:?}", self.hidden));
        }
        if self.batch_size == 0 {
            return Err("td3.batch_size must be at least 1".into());
        }
        if !(1..=2).contains(&self.threads) {
            return Err(format!("td3.threads must be 1 or 2 (the fused update splits each batch in two halves), got {}", self.threads));
        }
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return Err(format!("td3.gamma must be in [0, 1), got {}", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(format!("td3.tau must be in (0, 1], got {}", self.tau));
        }
        positive("actor_lr", self.actor_lr)?;
        positive("critic_lr", self.critic_lr)?;
        positive("adam_epsilon", self.adam_epsilon as f64)?;
        if !(self.policy_noise >= 0.0 && self.noise_clip >= 0.0) {
            return Err(format!("td3.policy_noise and td3.noise_clip must be ≥ 0, got {} and {}", self.policy_noise, self.noise_clip));
        }
        if self.policy_delay == 0 {
            return Err("td3.policy_delay must be at least 1".into());
        }
        Ok(())
    }
}

/// A minibatch on the host, row-major.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    pub len: usize,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub rew: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// 1.0 where the episode terminated (no bootstrapping), else 0.0.
    pub done: Vec<f32>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f32,
    /// Set on the updates that also updated the actor.
    pub actor_loss: Option<f32>,
    pub q_mean: f32,
}

struct Nets {
    actor: Actor,
    critic: Critic,
    actor_target: Actor,
    critic_target: Critic,
}

/// What continuing a training needs beyond the networks ([`Td3::save_training`]).
#[derive(Serialize, Deserialize)]
struct TrainingState {
    updates: u64,
    /// The target-policy smoothing noise stream.
    rng: ChaCha8Rng,
    /// The fused update's Adam states (actor, critic); burn's are in their own files.
    fused_adam: Option<(fused::Adam, fused::Adam)>,
}

const TRAINING_STATE: &str = "td3_state.bin";

pub struct Td3 {
    config: Td3Config,
    obs_dim: usize,
    act_dim: usize,
    nets: Option<Nets>,
    policy: Actor,
    actor_opt: ModuleOptimizer,
    critic_opt: ModuleOptimizer,
    device: Device,
    rng: ChaCha8Rng,
    updates: u64,
    /// The fused update's networks, the source of truth when set (`nets` is then refreshed
    /// from them only when read).
    fused: Option<FusedNets>,
}

impl Td3 {
    /// Networks initialised from `seed` on `device` (a plain device; training uses its autodiff
    /// twin).
    pub fn new(config: Td3Config, obs_dim: usize, act_dim: usize, seed: u64, device: &Device) -> Self {
        let ad = device.clone().autodiff();
        let (actor, critic) = seeded(
            device,
            seed,
            || (ActorConfig { obs_dim, act_dim, hidden: config.hidden.clone() }.init(&ad), CriticConfig { obs_dim, act_dim, hidden: config.hidden.clone() }.init(&ad)),
            |(a, c)| {
                crate::touch(a);
                crate::touch(c);
            },
        );
        let adam = AdamConfig::new().with_epsilon(config.adam_epsilon);
        let nets = Nets { actor_target: actor.valid(), critic_target: critic.valid(), actor, critic };
        let fused = (config.update != UpdatePath::Burn).then(|| fused_from(&nets, obs_dim, act_dim, &config.hidden));
        Self {
            fused,
            policy: nets.actor.valid(),
            nets: Some(nets),
            actor_opt: adam.init(),
            critic_opt: adam.init(),
            device: device.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7d3_5eed),
            obs_dim,
            act_dim,
            config,
            updates: 0,
        }
    }

    pub fn config(&self) -> &Td3Config {
        &self.config
    }

    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// A plain snapshot of the current actor, for acting (it can move to another thread).
    pub fn policy(&self) -> Actor {
        self.policy.clone()
    }

    /// The deterministic action for one observation.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        act(&self.policy, obs, &self.device)
    }

    /// The networks as burn modules (made from the fused update's buffers when it runs).
    fn nets(&self) -> Nets {
        let nets = self.nets.as_ref().expect("networks present between updates");
        match &self.fused {
            None => Nets { actor: nets.actor.clone(), critic: nets.critic.clone(), actor_target: nets.actor_target.clone(), critic_target: nets.critic_target.clone() },
            // Plain modules: parameters made on the autodiff device register with its graph, and
            // a graph that never runs backward keeps them (≈ 20 kB per checkpoint, found by a
            // soak). The fused update does not train these; they are for reading and saving.
            Some(f) => Nets {
                actor: fused::actor_into(nets.actor.valid(), &f.actor),
                critic: fused::critic_into(nets.critic.valid(), &f.q1, &f.q2),
                actor_target: fused::actor_into(nets.actor_target.clone(), &f.actor_target),
                critic_target: fused::critic_into(nets.critic_target.clone(), &f.q1_target, &f.q2_target),
            },
        }
    }

    pub fn actor(&self) -> Actor {
        self.nets().actor
    }
    pub fn critic(&self) -> Critic {
        self.nets().critic
    }
    pub fn actor_target(&self) -> Actor {
        self.nets().actor_target
    }
    pub fn critic_target(&self) -> Critic {
        self.nets().critic_target
    }

    /// One TD3 update on a minibatch.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        if self.fused.is_some() {
            return self.update_fused(b);
        }
        let (n, dev) = (b.len, &self.device);
        let Nets { mut actor, mut critic, mut actor_target, mut critic_target } = self.nets.take().expect("networks present");
        let obs = matrix(b.obs.clone(), n, self.obs_dim, dev);
        let act = matrix(b.act.clone(), n, self.act_dim, dev);
        let next_obs = matrix(b.next_obs.clone(), n, self.obs_dim, dev);

        // The TD target, on the plain device: no graph is recorded.
        let noise = Normal::new(0.0, self.config.policy_noise.max(1e-12)).expect("finite σ");
        let noise: Vec<f32> = (0..n * self.act_dim).map(|_| if self.config.policy_noise > 0.0 { noise.sample(&mut self.rng) as f32 } else { 0.0 }).collect();
        let next_act = smoothed_action(actor_target.forward(next_obs.clone()), matrix(noise, n, self.act_dim, dev), self.config.noise_clip);
        let (tq1, tq2) = critic_target.forward(next_obs, next_act);
        let y = td_target(matrix(b.rew.clone(), n, 1, dev), matrix(b.done.clone(), n, 1, dev), tq1, tq2, self.config.gamma);

        // Critic: both Q networks regress on the same target; one backward pass.
        let (obs_ad, act_ad, y_ad) = (obs.autodiff(), act.autodiff(), y.autodiff());
        let (q1, q2) = critic.forward(obs_ad.clone(), act_ad);
        let q_mean = host(q1.clone().without_autodiff().mean().reshape([1, 1]))[0];
        let critic_loss = (q1 - y_ad.clone()).square().mean() + (q2 - y_ad).square().mean();
        let critic_loss_value = host(critic_loss.clone().without_autodiff().reshape([1, 1]))[0];
        let grads = GradientsParams::from_grads(critic_loss.backward(), &critic);
        critic = self.critic_opt.step(self.config.critic_lr, critic, grads);

        // Delayed actor, then all targets move towards the online networks.
        let mut actor_loss_value = None;
        if self.updates.is_multiple_of(self.config.policy_delay as u64) {
            // Through a plain snapshot of the critic: the gradient reaches the action only.
            let actor_loss = critic.valid().q1(obs_ad.clone(), actor.forward(obs_ad)).mean().neg();
            actor_loss_value = Some(host(actor_loss.clone().without_autodiff().reshape([1, 1]))[0]);
            let grads = GradientsParams::from_grads(actor_loss.backward(), &actor);
            actor = self.actor_opt.step(self.config.actor_lr, actor, grads);
            actor_target = polyak(actor_target, &actor, self.config.tau);
            critic_target = polyak(critic_target, &critic, self.config.tau);
            self.policy = actor.valid();
        }
        self.nets = Some(Nets { actor, critic, actor_target, critic_target });
        self.updates += 1;
        UpdateStats { critic_loss: critic_loss_value, actor_loss: actor_loss_value, q_mean }
    }

    fn update_fused(&mut self, b: &Batch) -> UpdateStats {
        let c = &self.config;
        // The same noise stream as the burn path, drawn in the same order.
        let normal = Normal::new(0.0, c.policy_noise.max(1e-12)).expect("finite σ");
        let noise: Vec<f32> = (0..b.len * self.act_dim).map(|_| if c.policy_noise > 0.0 { normal.sample(&mut self.rng) as f32 } else { 0.0 }).collect();
        let hyper = fused::Hyper { gamma: c.gamma as f32, noise_clip: c.noise_clip as f32, batch: b.len };
        let actor_step = self.updates.is_multiple_of(c.policy_delay as u64);
        let nets = self.fused.as_mut().expect("fused networks");
        let (critic_loss, q_mean, actor_loss) = fused::update(
            nets,
            b,
            &noise,
            self.obs_dim,
            self.act_dim,
            &hyper,
            (c.actor_lr as f32, c.critic_lr as f32),
            c.adam_epsilon,
            c.tau as f32,
            actor_step,
            c.threads == 2,
        );
        if actor_step {
            self.policy = fused::actor_into(self.policy.clone(), &nets.actor);
        }
        self.updates += 1;
        UpdateStats { critic_loss, actor_loss, q_mean }
    }

    /// Writes the actor, the critics and both targets as burnpack files into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        fn save<M: burn::module::Module>(module: &M, dir: &Path, name: &str) -> Result<(), ModelError> {
            let path = dir.join(name);
            module.clone().save_file(&path).map_err(|e| ModelError::Record { path: path.display().to_string(), msg: e.to_string() })
        }
        let nets = self.nets();
        save(&nets.actor, dir, "actor.bpk")?;
        save(&nets.critic, dir, "critic.bpk")?;
        save(&nets.actor_target, dir, "actor_target.bpk")?;
        save(&nets.critic_target, dir, "critic_target.bpk")
    }

    /// Loads what [`Td3::save`] wrote into networks of the same shape; on error nothing changes.
    pub fn load(&mut self, dir: &Path) -> Result<(), ModelError> {
        fn load<M: burn::module::Module>(module: &M, dir: &Path, name: &str) -> Result<M, ModelError> {
            let path = dir.join(name);
            module.clone().try_load_file(&path).map_err(|e| ModelError::Record { path: path.display().to_string(), msg: e.to_string() })
        }
        let nets = self.nets();
        let loaded = Nets {
            actor: load(&nets.actor, dir, "actor.bpk")?,
            critic: load(&nets.critic, dir, "critic.bpk")?,
            actor_target: load(&nets.actor_target, dir, "actor_target.bpk")?,
            critic_target: load(&nets.critic_target, dir, "critic_target.bpk")?,
        };
        self.policy = loaded.actor.valid();
        if self.fused.is_some() {
            // (The optimizers' moments are not in these files: they start afresh, as burn's do.)
            self.fused = Some(fused_from(&loaded, self.obs_dim, self.act_dim, &self.config.hidden));
        }
        self.nets = Some(loaded);
        Ok(())
    }
}

impl Td3 {
    /// Saves what [`Td3::save`] does and what continuing the training needs: both optimizers'
    /// moments (`actor_optimizer.bpk`, `critic_optimizer.bpk`; in `td3_state.bin` for the fused
    /// update), the smoothing-noise stream and the update count. [`Td3::load_training`] into a
    /// `Td3` of the same configuration continues exactly as this one would.
    pub fn save_training(&self, dir: &Path) -> Result<(), ModelError> {
        self.save(dir)?;
        let error = |path: &Path, e: &dyn std::fmt::Display| ModelError::Record { path: path.display().to_string(), msg: e.to_string() };
        if self.fused.is_none() {
            for (opt, name) in [(&self.actor_opt, "actor_optimizer.bpk"), (&self.critic_opt, "critic_optimizer.bpk")] {
                let path = dir.join(name);
                opt.to_record().save(&path).map_err(|e| error(&path, &e))?;
            }
        }
        let state = TrainingState { updates: self.updates, rng: self.rng.clone(), fused_adam: self.fused.as_ref().map(|f| (f.actor_adam.clone(), f.critic_adam.clone())) };
        let path = dir.join(TRAINING_STATE);
        let bytes = postcard::to_allocvec(&state).map_err(|e| error(&path, &e))?;
        std::fs::write(&path, bytes).map_err(|e| error(&path, &e))
    }

    /// Loads what [`Td3::save_training`] wrote; on error nothing changes.
    pub fn load_training(&mut self, dir: &Path) -> Result<(), ModelError> {
        let error = |path: &Path, e: &dyn std::fmt::Display| ModelError::Record { path: path.display().to_string(), msg: e.to_string() };
        let path = dir.join(TRAINING_STATE);
        let bytes = std::fs::read(&path).map_err(|e| error(&path, &e))?;
        let state: TrainingState = postcard::from_bytes(&bytes).map_err(|e| error(&path, &format!("does not decode ({e})")))?;
        if state.fused_adam.is_some() != self.fused.is_some() {
            return Err(error(&path, &format!("was saved by another update path than this run's `td3.update = {:?}`", self.config.update)));
        }
        let records = match self.fused {
            Some(_) => None,
            None => {
                let load = |name: &str| {
                    let path = dir.join(name);
                    burn::optim::record::OptimizerRecord::load(&path).map_err(|e| error(&path, &e))
                };
                Some((load("actor_optimizer.bpk")?, load("critic_optimizer.bpk")?))
            }
        };
        self.load(dir)?;
        if let Some((actor, critic)) = records {
            let adam = || AdamConfig::new().with_epsilon(self.config.adam_epsilon).init();
            self.actor_opt = std::mem::replace(&mut self.actor_opt, adam()).load_record(actor);
            self.critic_opt = std::mem::replace(&mut self.critic_opt, adam()).load_record(critic);
        }
        if let (Some(f), Some((actor_adam, critic_adam))) = (self.fused.as_mut(), state.fused_adam) {
            f.actor_adam = actor_adam;
            f.critic_adam = critic_adam;
        }
        self.rng = state.rng;
        self.updates = state.updates;
        Ok(())
    }
}

fn fused_from(nets: &Nets, obs_dim: usize, act_dim: usize, hidden: &[usize]) -> FusedNets {
    let dims = |d_in: usize, d_out: usize| [&[d_in][..], hidden, &[d_out]].concat();
    let (q1, q2) = fused::critic_from(&nets.critic, dims(obs_dim + act_dim, 1));
    let (q1_target, q2_target) = fused::critic_from(&nets.critic_target, dims(obs_dim + act_dim, 1));
    let actor = fused::actor_from(&nets.actor, dims(obs_dim, act_dim));
    FusedNets {
        actor_adam: fused::Adam::new(actor.params.len()),
        critic_adam: fused::Adam::new(q1.params.len() + q2.params.len()),
        actor,
        q1,
        q2,
        actor_target: fused::actor_from(&nets.actor_target, dims(obs_dim, act_dim)),
        q1_target,
        q2_target,
    }
}

/// Loads only the actor a [`Td3::save`] wrote (what running a policy needs: a shipped policy
/// is its actor and encoder, without critics or targets).
pub fn load_actor(config: &Td3Config, obs_dim: usize, act_dim: usize, dir: &Path, device: &Device) -> Result<Actor, ModelError> {
    let path = dir.join("actor.bpk");
    let actor = ActorConfig { obs_dim, act_dim, hidden: config.hidden.clone() }.init(device);
    actor.try_load_file(&path).map_err(|e| ModelError::Record { path: path.display().to_string(), msg: e.to_string() })
}

/// The deterministic action of `actor` for one observation.
pub fn act(actor: &Actor, obs: &[f32], device: &Device) -> Vec<f32> {
    host(actor.forward(matrix(obs.to_vec(), 1, obs.len(), device)))
}

/// Target-policy smoothing: the target action plus noise clipped to ±clip, then clipped to the
/// action range [-1, 1].
pub fn smoothed_action(target_action: Tensor<2>, noise: Tensor<2>, clip: f64) -> Tensor<2> {
    (target_action + noise.clamp(-clip, clip)).clamp(-1.0, 1.0)
}

/// y = r + γ·(1 − done)·min(Q1', Q2').
pub fn td_target(rew: Tensor<2>, done: Tensor<2>, q1: Tensor<2>, q2: Tensor<2>, gamma: f64) -> Tensor<2> {
    rew + done.neg().add_scalar(1.0).mul(q1.min_pair(q2)).mul_scalar(gamma)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::polyak::{any_grad, flat_params};

    const OBS: usize = 6;
    const ACT: usize = 2;

    fn small() -> Td3Config {
        Td3Config { hidden: vec![32, 32], batch_size: 16, update: UpdatePath::Burn, ..Td3Config::default() }
    }

    fn batch(n: usize, salt: f32) -> Batch {
        let f = |k: usize, d: usize| (0..k * d).map(|i| ((i as f32 + salt) * 0.731).sin()).collect::<Vec<f32>>();
        Batch { len: n, obs: f(n, OBS), act: f(n, ACT), rew: f(n, 1), next_obs: f(n, OBS).iter().map(|v| v * 0.5).collect(), done: (0..n).map(|i| (i % 7 == 0) as u8 as f32).collect() }
    }

    fn t(v: &[f32], rows: usize) -> Tensor<2> {
        matrix(v.to_vec(), rows, v.len() / rows, &Device::flex())
    }

    #[test]
    fn smoothing_noise_is_clipped_and_the_action_stays_in_range() {
        let a = t(&[0.0, 0.9, -0.9, 0.2], 1);
        let noise = t(&[3.0, 0.3, -0.3, -0.1], 1);
        let s = host(smoothed_action(a, noise, 0.5));
        assert_eq!(s, vec![0.5, 1.0, -1.0, 0.1]);
    }

    #[test]
    fn the_target_takes_the_smaller_twin_and_stops_at_terminals() {
        let y = host(td_target(t(&[1.0, 1.0, 0.0], 3), t(&[0.0, 1.0, 0.0], 3), t(&[2.0, 5.0, -1.0], 3), t(&[3.0, 4.0, -2.0], 3), 0.5));
        assert_eq!(y, vec![1.0 + 0.5 * 2.0, 1.0, 0.5 * -2.0]);
    }

    #[test]
    fn the_actor_and_the_targets_move_only_every_policy_delay_updates() {
        let mut td3 = Td3::new(Td3Config { policy_delay: 3, ..small() }, OBS, ACT, 1, &Device::flex());
        for k in 0..7u64 {
            let (actor, critic, at, ct) = (flat_params(&td3.actor()), flat_params(&td3.critic()), flat_params(&td3.actor_target()), flat_params(&td3.critic_target()));
            let stats = td3.update(&batch(16, k as f32));
            let delayed = k % 3 == 0;
            assert_ne!(critic, flat_params(&td3.critic()), "update {k}: the critic learns every update");
            assert_eq!(delayed, actor != flat_params(&td3.actor()), "update {k}: the actor learns every 3rd update only");
            assert_eq!(delayed, at != flat_params(&td3.actor_target()), "update {k}: actor target");
            assert_eq!(delayed, ct != flat_params(&td3.critic_target()), "update {k}: critic target");
            assert_eq!(delayed, stats.actor_loss.is_some());
            assert!(stats.critic_loss.is_finite());
        }
    }

    #[test]
    fn polyak_blends_by_tau_and_targets_never_get_gradients() {
        let tau = 0.25;
        let mut td3 = Td3::new(Td3Config { tau, ..small() }, OBS, ACT, 2, &Device::flex());
        let (before, online_before) = (flat_params(&td3.critic_target()), flat_params(&td3.critic()));
        assert_eq!(before, online_before, "targets start as copies");
        td3.update(&batch(16, 0.0));
        let (after, online) = (flat_params(&td3.critic_target()), flat_params(&td3.critic()));
        for ((b, a), o) in before.iter().zip(&after).zip(&online) {
            let want = (1.0 - tau as f32) * b + tau as f32 * o;
            assert!((a - want).abs() < 1e-6, "target {a} != (1-τ)·{b} + τ·{o}");
        }
        assert!(!any_grad(&td3.actor_target()) && !any_grad(&td3.critic_target()), "targets are plain modules");
        assert!(!any_grad(&td3.policy()), "the acting policy is plain");
        assert!(any_grad(&td3.actor()) && any_grad(&td3.critic()), "online networks train");
    }

    #[test]
    fn same_seed_same_updates() {
        let run = |seed| {
            let mut td3 = Td3::new(small(), OBS, ACT, seed, &Device::flex());
            let losses: Vec<f32> = (0..5).map(|k| td3.update(&batch(16, k as f32)).critic_loss).collect();
            (losses, td3.act(&[0.1; OBS]))
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5).1, run(6).1);
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn the_fused_update_computes_what_the_burn_update_does() {
        // A fixed batch, 4 updates (two with the actor step), every network compared. Adam's ε is
        // raised from 1e-8: with it, a gradient that rounds to ±1e-9 on either path moves its
        // weight by ±lr, which is the optimizer's arithmetic, not the update's.
        for path in [2, 1] {
            let config = Td3Config { hidden: vec![64, 48], batch_size: 64, adam_epsilon: 1e-4, update: UpdatePath::Burn, ..Td3Config::default() };
            let mut reference = Td3::new(config.clone(), OBS, ACT, 9, &Device::flex());
            let mut fused = Td3::new(Td3Config { update: UpdatePath::Fused, threads: path, ..config }, OBS, ACT, 9, &Device::flex());
            assert_eq!(flat_params(&reference.critic()), flat_params(&fused.critic()), "{path:?}: the same networks to start with");
            for k in 0..4 {
                let b = batch(64, k as f32);
                let (r, f) = (reference.update(&b), fused.update(&b));
                assert!((r.critic_loss - f.critic_loss).abs() <= 1e-5 * r.critic_loss.abs().max(1.0), "{path:?} update {k}: critic loss {r:?} vs {f:?}");
                assert!((r.q_mean - f.q_mean).abs() <= 1e-5, "{path:?} update {k}: {r:?} vs {f:?}");
                assert_eq!(r.actor_loss.is_some(), f.actor_loss.is_some());
                if let (Some(a), Some(b)) = (r.actor_loss, f.actor_loss) {
                    assert!((a - b).abs() <= 1e-5, "{path:?} update {k}: actor loss {a} vs {b}");
                }
                for (name, x, y) in [
                    ("actor", flat_params(&reference.actor()), flat_params(&fused.actor())),
                    ("critic", flat_params(&reference.critic()), flat_params(&fused.critic())),
                    ("actor target", flat_params(&reference.actor_target()), flat_params(&fused.actor_target())),
                    ("critic target", flat_params(&reference.critic_target()), flat_params(&fused.critic_target())),
                ] {
                    let d = max_diff(&x, &y);
                    assert!(d <= 1e-5, "{path:?} update {k}: {name} differs by {d:e}");
                }
                assert!(max_diff(&reference.act(&[0.2; OBS]), &fused.act(&[0.2; OBS])) <= 1e-5);
            }
        }
    }

    #[test]
    fn the_fused_update_repeats_exactly_and_saves_like_burns() {
        let config = Td3Config { update: UpdatePath::Fused, ..small() };
        let run = || {
            let mut td3 = Td3::new(config.clone(), OBS, ACT, 5, &Device::flex());
            let losses: Vec<f32> = (0..6).map(|k| td3.update(&batch(16, k as f32)).critic_loss).collect();
            (losses, flat_params(&td3.critic()), td3)
        };
        let (a, b) = (run(), run());
        assert_eq!((&a.0, &a.1), (&b.0, &b.1), "bit for bit");
        let dir = std::env::temp_dir().join(format!("quaid-fused-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        a.2.save(&dir).unwrap();
        let mut loaded = Td3::new(config.clone(), OBS, ACT, 77, &Device::flex());
        loaded.load(&dir).unwrap();
        assert_eq!(flat_params(&loaded.critic_target()), flat_params(&a.2.critic_target()));
        assert_eq!(loaded.act(&[0.3; OBS]), a.2.act(&[0.3; OBS]));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_checkpoint_round_trips() {
        let dir = std::env::temp_dir().join(format!("quaid-td3-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut a = Td3::new(small(), OBS, ACT, 3, &Device::flex());
        a.update(&batch(16, 1.0));
        a.save(&dir).unwrap();
        let mut b = Td3::new(small(), OBS, ACT, 4, &Device::flex());
        b.load(&dir).unwrap();
        assert_eq!(a.act(&[0.3; OBS]), b.act(&[0.3; OBS]));
        assert_eq!(flat_params(&a.critic_target()), flat_params(&b.critic_target()));
        let err = b.load(&dir.join("missing")).unwrap_err().to_string();
        assert!(err.contains("missing") && err.contains("actor.bpk"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_saved_training_goes_on_exactly_as_the_one_it_was_saved_from() {
        for update in [UpdatePath::Burn, UpdatePath::Fused] {
            let config = Td3Config { update, ..small() };
            let dir = std::env::temp_dir().join(format!("quaid-td3-training-{update:?}-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let mut a = Td3::new(config.clone(), OBS, ACT, 3, &Device::flex());
            for k in 0..5 {
                a.update(&batch(16, k as f32));
            }
            a.save_training(&dir).unwrap();
            // Another seed: everything that matters comes from the files.
            let mut b = Td3::new(config.clone(), OBS, ACT, 4, &Device::flex());
            b.load_training(&dir).unwrap();
            assert_eq!(b.updates(), 5);
            for k in 5..11 {
                let (sa, sb) = (a.update(&batch(16, k as f32)), b.update(&batch(16, k as f32)));
                assert_eq!(sa, sb, "{update:?}: update {k}");
            }
            for (what, x, y) in [
                ("actor", flat_params(&a.actor()), flat_params(&b.actor())),
                ("critic", flat_params(&a.critic()), flat_params(&b.critic())),
                ("actor target", flat_params(&a.actor_target()), flat_params(&b.actor_target())),
                ("critic target", flat_params(&a.critic_target()), flat_params(&b.critic_target())),
            ] {
                assert_eq!(x, y, "{update:?}: the {what} differs after resuming");
            }
            // Saved by the other update path: refused by name.
            let other = Td3Config { update: if update == UpdatePath::Burn { UpdatePath::Fused } else { UpdatePath::Burn }, ..small() };
            let err = Td3::new(other, OBS, ACT, 3, &Device::flex()).load_training(&dir).unwrap_err().to_string();
            assert!(err.contains("another update path"), "{err}");
            std::fs::remove_dir_all(dir).ok();
        }
    }
}
