//! Training runs that go wrong, and what each keeps: a lost robot, damaged checkpoints, a
//! diverging update, periodic checkpoints between test rounds, a finished run resumed (and a
//! damaged resume checkpoint), a non-finite reward or observation.

use std::time::Duration;

use anyhow::Result;
use quaid_learner::env::{Agg, EpisodeKind, Environment, Step};
use quaid_learner::{TrainOptions, train};
use quaid_lab::twin::open_env;
use quaid_tests::train::{Reach, SMALL, TWIN_SHORT, config, out_dir, seeded_twin, twin_run};

/// The reaching task, until the "robot" is lost after `fail_at` steps.
struct Failing {
    inner: Reach,
    steps: usize,
    fail_at: usize,
}

impl Environment for Failing {
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        self.inner.metrics()
    }
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        self.inner.reset(kind)
    }
    fn step(&mut self, a: &[f32]) -> Result<Step> {
        self.steps += 1;
        if self.steps >= self.fail_at {
            return Err(quaid_learner::LearnerError::Link(quaid_robot::LinkError::Timeout(Duration::from_secs(1))).into());
        }
        self.inner.step(a)
    }
}

#[test]
fn a_lost_robot_stops_the_run_with_a_clear_error_and_keeps_what_was_learned() {
    let config = config(SMALL);
    let out = out_dir("lost");
    let mut env = Failing { inner: Reach { x: [0.0; 2], rng: 9 }, steps: 0, fail_at: 700 };
    let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Link(quaid_robot::LinkError::Timeout(_)))), "{err:#}");
    let err = format!("{err:#}");
    assert!(err.contains("training stopped at step"), "{err}");
    for f in ["actor.bpk", "critic.bpk", "encoder.bpk", "meta.json"] {
        assert!(out.join("checkpoints/interrupted").join(f).is_file(), "{f}");
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["error"].as_str().unwrap().contains("no telemetry"));
    assert!(summary["steps"].as_u64().unwrap() >= 600, "{summary}");
    // Episodes finished before the failure are all in the log.
    assert!(std::fs::read_to_string(out.join("episodes.csv")).unwrap().lines().count() > 20);
    std::fs::remove_dir_all(out).ok();
}

/// Checkpoints carry a checksum per file and keep the one before: a corrupt or truncated file
/// is caught on load, which falls back to the previous checkpoint; with both damaged, the error
/// names the file.
#[test]
fn a_damaged_checkpoint_is_caught_on_load_and_the_previous_one_is_used() {
    use quaid_learner::checkpoint::{previous, verified, verify};
    let config = config(TWIN_SHORT);
    let (out, _) = twin_run(&config, "damaged");
    let latest = out.join("checkpoints/latest");
    let prev = previous(&latest);
    assert!(prev.join("actor.bpk").is_file(), "two test rounds: the previous latest is kept");
    verify(&latest).unwrap();
    verify(&prev).unwrap();
    assert_eq!(verified(&latest).unwrap(), latest);
    let policy = |dir: &std::path::Path| {
        let env = open_env(&config, seeded_twin(&config)).unwrap();
        quaid_learner::eval::load_policy(&config, &env, dir).map(|_| ())
    };
    // One flipped byte in the actor.
    let actor = latest.join("actor.bpk");
    let mut bytes = std::fs::read(&actor).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&actor, &bytes).unwrap();
    let err = format!("{:#}", verify(&latest).unwrap_err());
    assert!(err.contains("actor.bpk is damaged"), "{err}");
    assert_eq!(verified(&latest).unwrap(), prev);
    policy(&latest).expect("the previous checkpoint loads instead");
    // A truncated critic in the previous one too: nothing sound is left, and the error says why.
    let critic = prev.join("critic.bpk");
    let len = std::fs::metadata(&critic).unwrap().len();
    std::fs::File::options().write(true).open(&critic).unwrap().set_len(len / 3).unwrap();
    let err = format!("{:#}", policy(&latest).unwrap_err());
    assert!(err.contains("actor.bpk is damaged") && err.contains("critic.bpk is damaged"), "{err}");
    std::fs::remove_dir_all(out).ok();
}

/// A TD3 update that blows up (a learning rate of 1e30) stops the run in that update: the error
/// says so, and no checkpoint of the diverged networks is written.
#[test]
fn a_diverging_update_stops_the_run_before_anything_non_finite_is_saved() {
    let config = config(&format!("{SMALL}\n").replace("critic_lr = 1e-3", "critic_lr = 1e30").replace("actor_lr = 1e-3", "actor_lr = 1e30"));
    let out = out_dir("diverge");
    let mut env = Reach { x: [0.0; 2], rng: 5 };
    let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Diverged { .. })), "{err:#}");
    assert!(format!("{err:#}").contains("not saved"), "{err:#}");
    assert!(!out.join("checkpoints/interrupted").exists());
    std::fs::remove_dir_all(out).ok();
}

/// `run.checkpoint_every_steps`: `checkpoints/latest` is saved between test rounds too, so that
/// a crash loses at most that many steps.
#[test]
fn checkpoints_are_saved_every_n_steps_between_test_rounds() {
    let config = config(&SMALL.replace("warmup_steps = 300", "warmup_steps = 300\ncheckpoint_every_steps = 100"));
    let out = out_dir("every");
    let mut env = Failing { inner: Reach { x: [0.0; 2], rng: 9 }, steps: 0, fail_at: 1000 };
    train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    // 1000 environment steps are ≈ 880 training steps (a test round of 4 × 30 steps at 600):
    // the round saved it at 600, the periodic saves up to the first episode end after 800.
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("checkpoints/latest/meta.json")).unwrap()).unwrap();
    let step = meta["step"].as_u64().unwrap();
    assert!((800..880).contains(&step), "latest saved at step {step}");
    quaid_learner::checkpoint::verify(&out.join("checkpoints/latest")).unwrap();
    std::fs::remove_dir_all(out).ok();
}

/// `quaid train --resume` on a finished run trains it on to a new total, in both schedules; a
/// damaged resumable checkpoint falls back to the one before (and, in the sync schedule, the
/// run from there is the same run again); with both damaged the error names what is wrong.
#[test]
fn a_finished_run_goes_on_to_a_new_total_and_a_damaged_resume_checkpoint_falls_back() {
    use quaid_learner::config::Schedule;
    for schedule in [Schedule::Sync, Schedule::Concurrent] {
        let mut config = config(TWIN_SHORT);
        config.run.schedule = schedule;
        let (out, first) = twin_run(&config, &format!("more-{schedule:?}"));
        assert_eq!(first.steps, 200);
        let go_on = |steps: u64| {
            let mut env = open_env(&config, seeded_twin(&config)).unwrap();
            quaid_learner::resume(&config, &mut env, &out, &TrainOptions { steps: Some(steps), ..Default::default() })
        };
        let more = go_on(400).unwrap();
        assert_eq!((more.steps, more.transitions), (400, 400), "{schedule:?}");
        let updates = std::fs::read_to_string(out.join("updates.csv")).unwrap();
        assert_eq!(updates.lines().count() as u64, more.updates + 1, "{schedule:?}: one row per update, the header, nothing twice");
        let rows: Vec<u64> = updates.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
        assert_eq!(rows, (1..=more.updates).collect::<Vec<_>>(), "{schedule:?}: update numbers run on");
        let episodes = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
        // One flipped byte in the newest resumable checkpoint: the one before (at step 200) is used.
        let env_bin = out.join("checkpoints/resume/env.bin");
        let mut bytes = std::fs::read(&env_bin).unwrap();
        bytes[10] ^= 0x10;
        std::fs::write(&env_bin, &bytes).unwrap();
        let again = go_on(400).unwrap();
        assert_eq!(again.steps, 400);
        if schedule == Schedule::Sync {
            assert_eq!(std::fs::read_to_string(out.join("episodes.csv")).unwrap(), episodes, "from step 200 again: the same run");
            assert_eq!(std::fs::read_to_string(out.join("updates.csv")).unwrap(), updates);
        }
        // Both damaged (the newest was rewritten by the run just made; cut its trainer.bin,
        // and the one before's env.bin).
        let trainer = out.join("checkpoints/resume/trainer.bin");
        let len = std::fs::metadata(&trainer).unwrap().len();
        std::fs::File::options().write(true).open(&trainer).unwrap().set_len(len / 2).unwrap();
        let prev_env = out.join("checkpoints/resume.prev/env.bin");
        let mut bytes = std::fs::read(&prev_env).unwrap();
        bytes[20] ^= 0x10;
        std::fs::write(&prev_env, &bytes).unwrap();
        let err = format!("{:#}", go_on(600).unwrap_err());
        assert!(err.contains("cannot be resumed") && err.contains("trainer.bin is damaged") && err.contains("env.bin is damaged"), "{err}");
        std::fs::remove_dir_all(out).ok();
    }
}

/// An environment that hands over a NaN reward, then a NaN observation: the run stops in that
/// step with an error saying so, nothing of it is stored, and what was learned before is saved.
#[test]
fn a_non_finite_reward_or_observation_stops_the_run_before_it_is_stored() {
    for poison in ["reward", "observation"] {
        let config = config(SMALL);
        let out = out_dir(&format!("nan-{poison}"));
        struct Poisoned(Reach, usize, &'static str);
        impl Environment for Poisoned {
            fn obs_dim(&self) -> usize {
                2
            }
            fn act_dim(&self) -> usize {
                2
            }
            fn metrics(&self) -> &'static [(&'static str, Agg)] {
                self.0.metrics()
            }
            fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
                self.0.reset(kind)
            }
            fn step(&mut self, a: &[f32]) -> Result<Step> {
                self.1 += 1;
                let mut step = self.0.step(a)?;
                if self.1 == 500 {
                    match self.2 {
                        "reward" => step.reward = f32::NAN,
                        _ => step.obs[1] = f32::INFINITY,
                    }
                }
                Ok(step)
            }
        }
        let mut env = Poisoned(Reach { x: [0.0; 2], rng: 3 }, 0, poison);
        let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
        assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::NonFinite(_))), "{poison}: {err:#}");
        assert!(format!("{err:#}").contains("nothing of it was stored"), "{err:#}");
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["transitions"], summary["steps"], "{summary}");
        assert!(summary["steps"].as_u64().unwrap() < 500, "{summary}");
        let actor = quaid_models::td3::load_actor(&config.td3, 2 + 8, 2, &out.join("checkpoints/interrupted"), &quaid_models::burn::prelude::Device::flex()).unwrap();
        let action = quaid_models::td3::act(&actor, &[0.1; 10], &quaid_models::burn::prelude::Device::flex());
        assert!(action.iter().all(|a| a.is_finite()), "{action:?}");
        std::fs::remove_dir_all(out).ok();
    }
}
