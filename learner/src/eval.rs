//! Running a saved policy (what `quaid eval` does): its actor and frozen encoder, no exploration,
//! rounds of test episodes as a test round during training has them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use quaid_models::burn::prelude::Device;
use quaid_models::{Actor, GruEncoder, td3};
use serde::Serialize;

use crate::config::TrainConfig;
use crate::env::{EpisodeKind, Environment};
use crate::episode::{Agent, TestRound, mean_round, run_episode};

/// A saved policy, run without exploration.
pub struct Policy<'a>(pub &'a Actor, pub &'a Device);

impl Agent for Policy<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        td3::act(self.0, state, self.1)
    }
    fn learn(&mut self, _: &[f32], _: &[f32], _: f32, _: &[f32], _: bool) -> Result<()> {
        Ok(())
    }
}

/// What `quaid eval` measured: every episode, and the mean of each round as a test round has it.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    pub checkpoint: PathBuf,
    pub heading_offsets_deg: Vec<f64>,
    pub rounds: Vec<TestRound>,
    /// The mean over all rounds.
    pub mean: TestRound,
}

/// The frozen encoder and the actor of `checkpoint`, shaped by the run's `config` for `env`.
pub fn load_policy(config: &TrainConfig, env: &dyn Environment, checkpoint: &Path) -> Result<(GruEncoder, Actor, Device)> {
    // A damaged checkpoint is caught here; its previous one is used instead, if sound.
    let checkpoint = &crate::checkpoint::verified(checkpoint)?;
    let device = config.run.backend.device()?;
    let obs_dim = env.obs_dim();
    let encoder = config.encoder.init(obs_dim, config.seed ^ 0x6e7c_0de7, &device);
    let encoder = encoder.load(&checkpoint.join("encoder.bpk")).with_context(|| format!("loading the encoder of {}", checkpoint.display()))?;
    let actor = td3::load_actor(&config.td3, obs_dim + encoder.hidden(), env.act_dim(), checkpoint, &device)
        .with_context(|| format!("loading the actor of {} (does it match the run's config.toml?)", checkpoint.display()))?;
    Ok((encoder, actor, device))
}

/// Loads the policy of `checkpoint` (actor + frozen encoder: nothing else is needed, as a run saved them with the run's
/// `config`) and runs `rounds` rounds of non-exploration test episodes on `env`, one per heading
/// offset — what a test round during training does.
pub fn evaluate(config: &TrainConfig, env: &mut dyn Environment, checkpoint: &Path, offsets_deg: &[f64], rounds: usize) -> Result<Evaluation> {
    anyhow::ensure!(rounds > 0 && !offsets_deg.is_empty(), "evaluation needs at least one round and one heading offset");
    let (encoder, actor, device) = load_policy(config, env, checkpoint)?;
    let names: Vec<&str> = env.metrics().iter().map(|(n, _)| *n).collect();
    let mut all = Vec::new();
    for round in 0..rounds {
        let mut records = Vec::new();
        for &offset in offsets_deg {
            let kind = EpisodeKind::Test { offset_rad: offset.to_radians() };
            records.push(run_episode(env, &encoder, kind, config.run.episode_steps, round, 0, &mut Policy(&actor, &device))?);
        }
        all.push(mean_round(0, &records, &names));
    }
    let mean = TestRound {
        after_step: 0,
        mean_return: all.iter().map(|r| r.mean_return).sum::<f64>() / all.len() as f64,
        metrics: names.iter().enumerate().map(|(i, n)| (n.to_string(), all.iter().map(|r| r.metrics[i].1).sum::<f64>() / all.len() as f64)).collect(),
    };
    Ok(Evaluation { checkpoint: checkpoint.to_path_buf(), heading_offsets_deg: offsets_deg.to_vec(), rounds: all, mean })
}
