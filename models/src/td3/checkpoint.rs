//! Saving and loading a `Td3`: the four networks as burnpack files and, for a training that
//! goes on, both optimizers' moments, the smoothing-noise stream and the update count.

use std::path::Path;

use burn::optim::AdamConfig;
use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Nets, Td3, fused_from};
use crate::ModelError;
use crate::fused;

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

impl Td3 {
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
