//! Running a saved policy (what `quaid eval` does): its actor and frozen encoder, no exploration,
//! rounds of test episodes as a test round during training has them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use quaid_models::burn::prelude::Device;
use quaid_models::{Actor, GruEncoder, td3};
use serde::Serialize;

use crate::config::TrainConfig;
use crate::env::{EpisodeKind, Environment};
use crate::rtd3::{Agent, run_episode};
use crate::record::{TestRound, mean_round};
use crate::run_dir::RunDir;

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
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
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
    let device = Device::flex();
    let obs_dim = env.obs_dim();
    let encoder = config.encoder(obs_dim, &device);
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

/// One candidate of a selection: its training test round and its mean over the new rounds.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub test: TestRound,
    pub retest: TestRound,
}

/// Tests every candidate of `run` (`checkpoints/candidates/`) again for `rounds` rounds on
/// `env`, writes `run/selection.csv` and copies the one with the best mean return to
/// `checkpoints/selected`. Returns the candidates in step order and the index of the chosen.
pub fn select(config: &TrainConfig, env: &mut dyn Environment, run: &RunDir, rounds: usize, progress: bool) -> Result<(Vec<Candidate>, usize)> {
    let dir = run.candidates();
    let mut steps: Vec<u64> = std::fs::read_dir(&dir)
        .with_context(|| format!("{} has no candidate checkpoints (run.candidates = 0 when it trained?)", run.path().display()))?
        .filter_map(|e| e.ok()?.file_name().to_str()?.strip_prefix("step-")?.parse().ok())
        .collect();
    steps.sort_unstable();
    anyhow::ensure!(!steps.is_empty(), "{} holds no candidate checkpoints", dir.display());
    let offsets = &config.run.test_heading_offsets_deg;
    let mut candidates = Vec::new();
    for &step in &steps {
        let path = run.candidate(step);
        let test = crate::checkpoint::CheckpointMeta::read(&path)?.test.with_context(|| format!("{}/meta.json names no test round", path.display()))?;
        let mut retest = evaluate(config, env, &path, offsets, rounds)?.mean;
        retest.after_step = step;
        if progress {
            eprintln!("candidate after step {step:>7}: test return {:>7.2}, over {rounds} new rounds {:>7.2} ({})", test.mean_return, retest.mean_return, brief(&retest));
        }
        candidates.push(Candidate { test, retest });
    }
    let chosen = (0..candidates.len()).max_by(|&a, &b| candidates[a].retest.mean_return.total_cmp(&candidates[b].retest.mean_return).then(b.cmp(&a))).expect("candidates");
    let from = crate::checkpoint::verified(&run.candidate(steps[chosen]))?;
    crate::checkpoint::write_checkpoint(&run.selected(), |tmp| {
        for entry in std::fs::read_dir(&from)? {
            let entry = entry?;
            if entry.file_type()?.is_file() && entry.file_name() != "checksums.json" {
                std::fs::copy(entry.path(), tmp.join(entry.file_name()))?;
            }
        }
        Ok(())
    })
    .context("copying the selected candidate")?;
    let names: Vec<&str> = candidates[0].retest.metrics.iter().map(|(n, _)| n.as_str()).collect();
    let mut csv = format!("step,test_return,selected,mean_return,{}\n", names.join(","));
    for (i, c) in candidates.iter().enumerate() {
        let metrics: Vec<String> = c.retest.metrics.iter().map(|(_, v)| format!("{v:.6}")).collect();
        csv.push_str(&format!("{},{:.6},{},{:.6},{}\n", c.retest.after_step, c.test.mean_return, u8::from(i == chosen), c.retest.mean_return, metrics.join(",")));
    }
    std::fs::write(run.selection(), csv).context("writing selection.csv")?;
    Ok((candidates, chosen))
}

fn brief(r: &TestRound) -> String {
    use crate::record::metric;
    format!("{:.2} m, |yaw error| {:.1}°", metric(r, "distance_m"), metric(r, "yaw_error_abs_rad").to_degrees())
}
