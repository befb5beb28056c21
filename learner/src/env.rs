//! The environment over any link: the observation assembled from telemetry and mocap per the
//! config toggles, the reward from named, weighted terms, actions through the exponential
//! filter, heading resets at each episode start.
//!
//! Like the paper's setup, an episode reset moves nothing physically: it only resets the step
//! count and sets a new target heading from the current yaw. The robot keeps walking on the
//! platform until someone (or the twin) has to intervene; an intervention ends the episode.

use std::f64::consts::PI;
use std::time::{Duration, Instant};

use anyhow::{Result, bail, ensure};
use quaid_robot::{Inbound, InterventionKind, Link, MocapPose, NUM_SERVOS, ServoCommand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ObservationConfig, RewardWeights, TrainConfig};
use crate::heading::HeadingReset;

/// How an episode aggregates a per-step metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Agg {
    Sum,
    Mean,
}

/// How the next episode's heading is chosen.
#[derive(Clone, Copy, Debug)]
pub enum EpisodeKind {
    /// A training episode: the heading strategy draws the offset.
    Train { steps: u64 },
    /// A non-exploration test episode at a fixed offset from the current yaw, radians.
    Test { offset_rad: f64 },
}

#[derive(Debug)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f32,
    /// The state is terminal: no bootstrapping from it.
    pub terminal: bool,
    /// The episode cannot go on (e.g. an intervention moved the robot); the transition that led
    /// here must not be learned from.
    pub truncated: bool,
    /// One value per `Environment::metrics` entry.
    pub metrics: Vec<f64>,
}

/// A continuous-control task as the trainer sees it.
pub trait Environment {
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Names of the per-step metrics and how an episode aggregates them.
    fn metrics(&self) -> &'static [(&'static str, Agg)];
    /// Starts an episode; returns its first observation.
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>>;
    /// Applies an action in [-1, 1]^act_dim.
    fn step(&mut self, action: &[f32]) -> Result<Step>;
}

/// The quadruped over a link (in-process twin, twin over MQTT, or hardware).
pub struct RobotEnv {
    link: Box<dyn Link>,
    obs_cfg: ObservationConfig,
    weights: RewardWeights,
    filter: f64,
    heading_reset: HeadingReset,
    rng: ChaCha8Rng,
    timeout: Duration,
    clock: Instant,
    seq: u64,
    filtered: [f32; NUM_SERVOS],
    heading: f64,
    last: Option<Sample>,
    counters: EnvCounters,
}

/// Link health counted over the whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EnvCounters {
    /// Telemetry samples with no new usable mocap frame (the previous pose was used).
    pub mocap_missing: u64,
    /// Mocap frames refused because a value was not finite.
    pub mocap_rejected: u64,
    /// Telemetry samples whose `last_cmd_seq` did not acknowledge the command just sent.
    pub unacknowledged: u64,
    pub interventions: u64,
}

/// What the last telemetry + mocap said.
#[derive(Clone, Copy, Debug)]
struct Sample {
    t_us: u64,
    xy: [f64; 2],
    yaw: f64,
    roll: f64,
}

pub const ROBOT_METRICS: &[(&str, Agg)] = &[
    ("r_distance", Agg::Sum),
    ("r_yaw_change", Agg::Sum),
    ("r_yaw", Agg::Sum),
    ("r_roll", Agg::Sum),
    ("r_current", Agg::Sum),
    ("r_fall", Agg::Sum),
    ("distance_m", Agg::Sum),
    ("yaw_error_abs_rad", Agg::Mean),
    ("interventions", Agg::Sum),
];

impl RobotEnv {
    pub fn new(link: Box<dyn Link>, config: &TrainConfig, timeout: Duration) -> Self {
        Self {
            link,
            obs_cfg: config.observation.clone(),
            weights: config.reward.clone(),
            filter: config.action.filter,
            heading_reset: HeadingReset::new(config.heading.clone()),
            rng: ChaCha8Rng::seed_from_u64(config.seed ^ 0x4ead_1e55),
            timeout,
            clock: Instant::now(),
            seq: 0,
            filtered: [0.0; NUM_SERVOS],
            heading: 0.0,
            last: None,
            counters: EnvCounters::default(),
        }
    }

    pub fn counters(&self) -> EnvCounters {
        self.counters
    }

    /// The current target heading, radians.
    pub fn heading(&self) -> f64 {
        self.heading
    }

    /// Sets the target heading mid-episode (trajectory following).
    pub fn set_heading(&mut self, heading: f64) {
        self.heading = heading;
    }

    /// Body position (x, y) and yaw from the last sample.
    pub fn pose(&self) -> Option<([f64; 2], f64)> {
        self.last.map(|s| (s.xy, s.yaw))
    }

    /// Sends the filtered targets and waits for the telemetry that answers them.
    fn exchange(&mut self) -> Result<Inbound> {
        self.seq += 1;
        let cmd = ServoCommand { seq: self.seq, t_us: self.clock.elapsed().as_micros() as u64, targets: self.filtered };
        self.link.send(&cmd)?;
        let inbound = self.link.next(self.timeout)?;
        if inbound.telemetry.last_cmd_seq != self.seq {
            self.counters.unacknowledged += 1;
        }
        Ok(inbound)
    }

    fn sample(&mut self, inbound: &Inbound) -> Result<Sample> {
        // The newest usable frame; a non-finite one is counted and never used.
        let mut fresh = None;
        for frame in inbound.mocap.iter().rev() {
            match pose(frame) {
                Ok(p) => {
                    fresh = Some(p);
                    break;
                }
                Err(_) => self.counters.mocap_rejected += 1,
            }
        }
        let pose = fresh.or_else(|| {
            self.counters.mocap_missing += 1;
            self.last.map(|s| (s.xy, s.yaw, s.roll))
        });
        let Some((xy, yaw, roll)) = pose else { bail!("no motion-capture pose has arrived yet: is the mocap stream running?") };
        Ok(Sample { t_us: inbound.telemetry.t_us, xy, yaw, roll })
    }

    fn observe(&self, now: &Sample, prev: &Sample, positions: &[f32; NUM_SERVOS], current: f64) -> Vec<f32> {
        let o = &self.obs_cfg;
        let mut obs = Vec::with_capacity(6 + NUM_SERVOS);
        let err = wrap(now.yaw - self.heading);
        let prev_err = wrap(prev.yaw - self.heading);
        if o.time_since_action {
            obs.push((now.t_us.saturating_sub(prev.t_us)) as f32 / 1e6);
        }
        if o.distance {
            obs.push(along(now, prev, self.heading) as f32 * 100.0);
        }
        if o.current {
            obs.push(current as f32);
        }
        if o.yaw_error {
            obs.push(err as f32);
        }
        if o.yaw_change {
            obs.push((prev_err.abs() - err.abs()) as f32);
        }
        if o.roll {
            obs.push(now.roll as f32);
        }
        if o.servo_positions {
            obs.extend_from_slice(positions);
        }
        obs
    }

    fn current_above_threshold(&self, current_a: &[f32; NUM_SERVOS]) -> f64 {
        (current_a.iter().map(|c| c.abs() as f64).sum::<f64>() - self.obs_cfg.current_threshold_a).max(0.0)
    }
}

impl Environment for RobotEnv {
    fn obs_dim(&self) -> usize {
        let o = &self.obs_cfg;
        [o.time_since_action, o.distance, o.current, o.yaw_error, o.yaw_change, o.roll].iter().filter(|&&on| on).count() + if o.servo_positions { NUM_SERVOS } else { 0 }
    }

    fn act_dim(&self) -> usize {
        NUM_SERVOS
    }

    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        ROBOT_METRICS
    }

    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        // One exchange gives the current pose (and keeps the servos where they are).
        let inbound = self.exchange()?;
        let now = self.sample(&inbound)?;
        self.heading = wrap(
            now.yaw
                + match kind {
                    EpisodeKind::Train { steps } => self.heading_reset.draw(steps, &mut self.rng),
                    EpisodeKind::Test { offset_rad } => offset_rad,
                },
        );
        let prev = self.last.unwrap_or(now);
        self.last = Some(now);
        let current = self.current_above_threshold(&inbound.telemetry.current_a);
        // Δd and Δyaw are measured within the episode: they start at zero.
        let obs = self.observe(&now, &Sample { t_us: prev.t_us, ..now }, &inbound.telemetry.positions, current);
        Ok(obs)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        ensure!(action.len() == NUM_SERVOS, "the policy gave {} actions for {NUM_SERVOS} servos", action.len());
        ensure!(action.iter().all(|a| a.is_finite()), "the policy gave a non-finite action {action:?}; nothing was sent");
        let c = self.filter as f32;
        for (f, &u) in self.filtered.iter_mut().zip(action) {
            *f = c * *f + (1.0 - c) * u.clamp(-1.0, 1.0);
        }
        let inbound = self.exchange()?;
        let now = self.sample(&inbound)?;
        let prev = self.last.replace(now).expect("reset before step");
        let current = self.current_above_threshold(&inbound.telemetry.current_a);
        let obs = self.observe(&now, &prev, &inbound.telemetry.positions, current);
        if !inbound.events.is_empty() {
            // The robot was picked up and put back: nothing of this step's motion is real. A fall
            // ends the episode as a terminal state with the fall penalty; leaving the platform
            // (what a good walker does) only cuts the episode short.
            self.counters.interventions += inbound.events.len() as u64;
            let fell = inbound.events.iter().any(|e| e.kind == InterventionKind::Fell);
            let reward = if fell { -self.weights.fall } else { 0.0 };
            let mut metrics = vec![0.0; ROBOT_METRICS.len()];
            metrics[5] = reward;
            metrics[7] = wrap(now.yaw - self.heading).abs();
            metrics[8] = inbound.events.len() as f64;
            return Ok(Step { obs, reward: reward as f32, terminal: fell, truncated: !fell, metrics });
        }
        let w = &self.weights;
        let d = along(&now, &prev, self.heading);
        let err = wrap(now.yaw - self.heading).abs();
        let dyaw = wrap(prev.yaw - self.heading).abs() - err;
        let terms = [w.distance * d * 100.0, w.yaw_change * dyaw, -w.yaw * err, -w.roll * now.roll.abs(), -w.current * current, 0.0];
        let reward = terms.iter().sum::<f64>() as f32;
        let mut metrics = terms.to_vec();
        metrics.extend([d, err, 0.0]);
        Ok(Step { obs, reward, terminal: false, truncated: false, metrics })
    }
}

/// Displacement from `prev` to `now` along the heading, metres.
fn along(now: &Sample, prev: &Sample, heading: f64) -> f64 {
    (now.xy[0] - prev.xy[0]) * heading.cos() + (now.xy[1] - prev.xy[1]) * heading.sin()
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI { PI } else { w }
}

/// Position (x, y), yaw and roll of a mocap pose; a non-finite pose is an error, never used.
fn pose(p: &MocapPose) -> Result<([f64; 2], f64, f64)> {
    let [w, x, y, z] = p.quat_wxyz.map(f64::from);
    ensure!(p.position_m.iter().chain(&p.quat_wxyz).all(|v| v.is_finite()), "mocap frame {} is not finite: {p:?}", p.seq);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    Ok(([p.position_m[0] as f64, p.position_m[1] as f64], yaw, roll))
}

#[cfg(test)]
mod tests {
    use quaid_robot::{LinkError, Telemetry};

    use super::*;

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
            let telemetry = Telemetry { seq, t_us: seq * 50_000, positions: [0.0; 8], current_a: [self.current; 8], last_cmd_seq: seq, imu: None, range: None };
            let mut frame = MocapPose { seq, t_us: seq * 50_000, position_m: [self.x, 0.0, 0.14], quat_wxyz: [1.0, 0.0, 0.0, 0.0] };
            if self.poison_at == Some(k) {
                frame.position_m[0] = f32::NAN;
            }
            Ok(Inbound { telemetry, mocap: vec![frame], events: vec![] })
        }
    }

    fn env(link: FakeLink) -> RobotEnv {
        let mut config = TrainConfig::default();
        config.heading.strategy = crate::config::HeadingStrategy::Yaw;
        RobotEnv::new(Box::new(link), &config, Duration::from_secs(1))
    }

    #[test]
    fn reward_terms_filter_and_refusals() {
        let mut e = env(FakeLink { sent: vec![], x: 0.0, dx: 0.01, current: 1.0, poison_at: Some(3) });
        let obs = e.reset(EpisodeKind::Train { steps: 0 }).unwrap();
        assert_eq!(obs.len(), e.obs_dim());
        assert_eq!(e.obs_dim(), 14);
        // 1 cm forward along the heading: r_distance = 1; 8 A drawn, 2 A above the 6 A threshold.
        let s = e.step(&[1.0; 8]).unwrap();
        assert!((s.metrics[0] - 1.0).abs() < 1e-4, "{:?}", s.metrics);
        assert!((s.metrics[4] + 2.0).abs() < 1e-4, "{:?}", s.metrics);
        assert!((s.reward as f64 - s.metrics[..5].iter().sum::<f64>()).abs() < 1e-5);
        assert!((s.obs[1] - 1.0).abs() < 1e-4 && (s.obs[2] - 2.0).abs() < 1e-4, "Δd (cm) and current above threshold: {:?}", s.obs);
        e.step(&[1.0; 8]).unwrap();
        // The poisoned frame (the third command) is refused and counted; the previous pose is used.
        assert_eq!(e.counters().mocap_rejected, 1);
        assert_eq!(e.counters().mocap_missing, 1);
        // A non-finite action is refused before anything is sent.
        let before = e.seq;
        assert!(e.step(&[f32::NAN; 8]).unwrap_err().to_string().contains("non-finite"));
        assert_eq!(e.seq, before);
    }

    #[test]
    fn the_exponential_filter_smooths_the_commands() {
        let mut e = env(FakeLink { sent: vec![], x: 0.0, dx: 0.0, current: 0.0, poison_at: None });
        e.reset(EpisodeKind::Train { steps: 0 }).unwrap();
        for _ in 0..3 {
            e.step(&[1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        }
        assert_eq!(e.filtered[0], 0.875);
        assert_eq!(e.filtered[1], -0.875);
    }

    #[test]
    fn angles_wrap_into_minus_pi_pi() {
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap(-PI), PI);
        assert!((wrap(0.1 - 4.0 * PI) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn yaw_and_roll_from_a_quaternion() {
        let (yaw, roll) = (0.7f64, -0.2f64);
        // q = yaw about z, then roll about x.
        let (cy, sy, cr, sr) = ((yaw / 2.0).cos(), (yaw / 2.0).sin(), (roll / 2.0).cos(), (roll / 2.0).sin());
        let q = [cy * cr, cy * sr, sy * sr, sy * cr].map(|v| v as f32);
        let p = MocapPose { seq: 1, t_us: 0, position_m: [1.0, 2.0, 0.1], quat_wxyz: q };
        let (xy, y, r) = pose(&p).unwrap();
        assert_eq!(xy, [1.0, 2.0]);
        assert!((y - yaw).abs() < 1e-5 && (r - roll).abs() < 1e-5, "{y} {r}");
        let bad = MocapPose { position_m: [f32::NAN, 0.0, 0.0], ..p };
        assert!(pose(&bad).unwrap_err().to_string().contains("not finite"));
    }
}
