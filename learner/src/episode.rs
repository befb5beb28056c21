//! Episodes and test rounds: who acts (an [`Agent`]), one episode, and a round of
//! non-exploration test episodes, one per heading offset (their records: [`crate::record`]).

use std::fs::File;
use std::io::BufWriter;

use anyhow::Result;
use quaid_models::GruEncoder;

use crate::config::TrainConfig;
use crate::env::{Agg, EpisodeKind, Environment};
use crate::learner::Learner;
use crate::logs::write_episode;
use crate::record::{EpisodeRecord, TestRound, mean_round};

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
}

/// Test episodes: the deterministic policy, nothing learned.
pub(crate) struct Tester<'a>(pub(crate) &'a mut Learner);

impl Agent for Tester<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        self.0.act(state)
    }
    fn learn(&mut self, _: &[f32], _: &[f32], _: f32, _: &[f32], _: bool) -> Result<()> {
        Ok(())
    }
}

/// One episode.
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
    let mirror = if agent.mirrors() { Some(env.mirror().ok_or_else(|| anyhow::anyhow!("run.mirror: this environment has no mirror map"))?.clone()) } else { None };
    let mut mirrored = mirror.as_ref().map(|m| {
        let o = m.obs.apply(&obs);
        let h = encoder.step(&o, &encoder.reset());
        let state = [o.as_slice(), &h].concat();
        (h, state)
    });
    let heading_offset_deg = env.heading_offset_rad().map_or(f64::NAN, f64::to_degrees);
    let kind_name = if matches!(kind, EpisodeKind::Test { .. }) { "test" } else { "train" };
    let mut record = EpisodeRecord { kind: kind_name, episode, start_step, steps: 0, ret: 0.0, metrics: vec![0.0; aggs.len()], heading_offset_deg };
    for _ in 0..limit {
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

#[allow(clippy::too_many_arguments)]
pub(crate) fn test_round(config: &TrainConfig, env: &mut dyn Environment, encoder: &GruEncoder, learner: &mut Learner, episode: usize, step: u64, log: &mut BufWriter<File>, names: &[&str]) -> Result<TestRound> {
    let mut records = Vec::new();
    for &offset in &config.run.test_heading_offsets_deg {
        let kind = EpisodeKind::Test { offset_rad: offset.to_radians() };
        let r = run_episode(env, encoder, kind, config.run.episode_steps, episode, step, &mut Tester(learner))?;
        write_episode(log, &r)?;
        records.push(r);
    }
    Ok(mean_round(step, &records, names))
}
