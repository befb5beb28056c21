//! The robot's environment over a scripted link: observations, reward terms, the filter, the
//! gait mode's actions, refusals.

use std::f64::consts::PI;
use std::time::Duration;

use quaid_robot::{Gait, Inbound, Link, LinkError, MocapPose, RobotConfig, ServoCommand, Telemetry};

use super::layout::Part;
use super::robot::RobotEnv;
use super::{Environment, EpisodeKind, ROBOT_METRICS, RewardTerms};
use crate::LearnerError;
use crate::config::{ActionMode, TrainConfig};

/// A robot that moves +x by `dx` m per command and reports the given current; frame k of
/// mocap may be poisoned.
struct FakeLink {
    sent: Vec<ServoCommand>,
    x: f32,
    dx: f32,
    current: f32,
    poison_at: Option<usize>,
}

impl Link for FakeLink {
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), LinkError> {
        self.sent.push(cmd.clone());
        Ok(())
    }
    fn next(&mut self, _: Duration) -> Result<Inbound, LinkError> {
        let k = self.sent.len();
        self.x += self.dx;
        let seq = k as u64;
        let telemetry = Telemetry { seq, t_us: seq * 50_000, positions: [0.0; 8], current_a: [self.current; 8], last_cmd_seq: seq, frame_wait_us: None, supply_v: None, imu: None, range: None };
        let mut frame = MocapPose { seq, t_us: seq * 50_000, position_m: [self.x, 0.0, 0.14], quat_wxyz: [1.0, 0.0, 0.0, 0.0] };
        if self.poison_at == Some(k) {
            frame.position_m[0] = f32::NAN;
        }
        Ok(Inbound { telemetry, mocap: vec![frame], events: vec![] })
    }
}

/// The paper's formulation: direct actions, its observation, its current term.
fn paper_config() -> TrainConfig {
    let mut config = TrainConfig::default();
    config.heading = crate::config::HeadingConfig::Yaw;
    config.action.mode = ActionMode::Direct;
    config.observation.filtered_action = false;
    config.observation.clock = false;
    config.reward.current_per_servo_a = 0.0;
    config
}

fn env_with(link: FakeLink, config: &TrainConfig) -> RobotEnv {
    RobotEnv::new(Box::new(link), config, &RobotConfig::builtin(), Duration::from_secs(1)).unwrap()
}

fn env(link: FakeLink) -> RobotEnv {
    env_with(link, &paper_config())
}

fn column(name: &str) -> usize {
    ROBOT_METRICS.iter().position(|(n, _)| *n == name).unwrap()
}

#[test]
fn reward_terms_filter_and_refusals() {
    let mut e = env(FakeLink { sent: vec![], x: 0.0, dx: 0.01, current: 1.0, poison_at: Some(3) });
    let obs = e.reset(EpisodeKind::Train { steps: 0 }).unwrap();
    assert_eq!(obs.len(), e.obs_dim());
    assert_eq!(e.obs_dim(), 14);
    // 1 cm forward along the heading: r_distance = 1; 8 A drawn, 2 A above the 6 A threshold.
    let s = e.step(&[1.0; 8]).unwrap();
    assert!((s.metrics[column("r_distance")] - 1.0).abs() < 1e-4, "{:?}", s.metrics);
    assert!((s.metrics[column("r_current")] + 2.0).abs() < 1e-4, "{:?}", s.metrics);
    assert!((s.reward as f64 - s.metrics[..RewardTerms::NAMES.len()].iter().sum::<f64>()).abs() < 1e-5);
    let (d, i) = (e.layout.find(Part::Distance).unwrap().start, e.layout.find(Part::Current).unwrap().start);
    assert!((s.obs[d] - 1.0).abs() < 1e-4 && (s.obs[i] - 2.0).abs() < 1e-4, "Δd (cm) and current above threshold: {:?}", s.obs);
    e.step(&[1.0; 8]).unwrap();
    // The poisoned frame (the third command) is refused and counted; the previous pose is used.
    assert_eq!(e.counters().mocap_rejected, 1);
    assert_eq!(e.counters().mocap_missing, 1);
    // A non-finite action is refused before anything is sent.
    let before = e.state.seq;
    let err = e.step(&[f32::NAN; 8]).unwrap_err();
    assert!(matches!(err.downcast_ref::<LearnerError>(), Some(LearnerError::BadAction(_))), "{err}");
    assert_eq!(e.state.seq, before);
}

#[test]
fn the_stall_current_term_spares_a_walking_gait() {
    let mut config = paper_config();
    config.reward.current_per_servo_a = 1.0;
    // 8 × 0.75 A, a fast trot's draw: the paper's total term (threshold 6 A) would charge 0
    // here and 2 at 1 A each; the stall term charges nothing below 1 A per servo...
    let mut walking = env_with(FakeLink { sent: vec![], x: 0.0, dx: 0.0, current: 0.75, poison_at: None }, &config);
    walking.reset(EpisodeKind::Train { steps: 0 }).unwrap();
    assert_eq!(walking.step(&[0.0; 8]).unwrap().metrics[column("r_current")], 0.0);
    // ...and 8 × 0.2 A for eight servos stalled at 1.2 A.
    let mut stalled = env_with(FakeLink { sent: vec![], x: 0.0, dx: 0.0, current: 1.2, poison_at: None }, &config);
    stalled.reset(EpisodeKind::Train { steps: 0 }).unwrap();
    assert!((stalled.step(&[0.0; 8]).unwrap().metrics[column("r_current")] + 1.6).abs() < 1e-5);
}

#[test]
fn gait_mode_takes_ten_actions_and_observes_the_filtered_action_and_clock() {
    let config = TrainConfig::default();
    assert_eq!(config.action.mode, ActionMode::Gait);
    let mut e = env_with(FakeLink { sent: vec![], x: 0.0, dx: 0.0, current: 0.0, poison_at: None }, &config);
    assert_eq!(e.act_dim(), 10);
    assert_eq!(e.obs_dim(), 14 + 10 + 2);
    e.reset(EpisodeKind::Train { steps: 0 }).unwrap();
    assert!(matches!(e.step(&[0.0; 8]).unwrap_err().downcast_ref::<LearnerError>(), Some(LearnerError::BadAction(_))));
    let s = e.step(&[1.0; 10]).unwrap();
    // ā after one step of u = 1 through c = 0.5, then the clock: one 50 ms period at 1.5 Hz.
    assert_eq!(&s.obs[e.layout.find(Part::FilteredAction).unwrap()], &[0.5; 10]);
    let angle = 2.0 * PI * 1.5 * 0.05;
    let clock = &s.obs[e.layout.find(Part::Clock).unwrap()];
    assert!((clock[0] - angle.sin() as f32).abs() < 1e-6 && (clock[1] - angle.cos() as f32).abs() < 1e-6, "{clock:?}");
    // The targets are the gait's at that phase plus the residual, both strides scaled.
    let gait = Gait::new(config.gait.clone(), &RobotConfig::builtin()).unwrap();
    let scale = 1.0 + config.action.stride_modulation * 0.5;
    let base = gait.targets(1.5 * 0.05, [scale, scale]);
    let sent = e.state.targets;
    for i in 0..8 {
        assert!((sent[i] - (base[i] + 0.125).clamp(-1.0, 1.0)).abs() < 1e-6, "servo {i}: {} vs {}", sent[i], base[i]);
    }
}

#[test]
fn the_exponential_filter_smooths_the_commands() {
    let mut e = env(FakeLink { sent: vec![], x: 0.0, dx: 0.0, current: 0.0, poison_at: None });
    e.reset(EpisodeKind::Train { steps: 0 }).unwrap();
    for _ in 0..3 {
        e.step(&[1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    }
    assert_eq!(e.state.filtered[0], 0.875);
    assert_eq!(e.state.filtered[1], -0.875);
}
