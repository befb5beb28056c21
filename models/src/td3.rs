//! TD3 (Fujimoto et al., 2018): twin critics, clipped target-policy smoothing, a delayed actor
//! and Polyak-averaged targets.
//!
//! The online networks live on the autodiff device; the targets and the acting policy are plain
//! snapshots (`valid()`), so no graph is ever recorded through them. The whole TD target is
//! computed on the plain device and lifted into the critic's graph as a constant.
//!
//! Here: the configuration, the networks and acting. The update (burn's autodiff path and the
//! fused one) is in [`update`]; saving and loading the networks and a training's state in
//! [`checkpoint`].

use std::path::Path;

use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::fused::{self, FusedNets};
use crate::{Actor, ActorConfig, Critic, CriticConfig, ModelError, host, matrix, seeded};

mod checkpoint;
#[cfg(test)]
mod tests;
mod update;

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
    /// Adam's ε (PyTorch's default 1e-8; burn's is 1e-5). Not a configuration key: fixed at
    /// 1e-8 for training, other values for tests.
    #[serde(skip, default = "adam_epsilon")]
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

fn adam_epsilon() -> f32 {
    1e-8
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
