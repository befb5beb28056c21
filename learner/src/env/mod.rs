//! The environment over any link: the observation assembled from telemetry and mocap per the
//! config toggles ([`observation`]), the reward from named, weighted terms ([`reward`]),
//! actions through the exponential filter to the servos, directly or on the reference gait
//! ([`action`]), heading resets at each episode start (here).
//!
//! Like the paper's setup, an episode reset moves nothing physically: it only resets the step
//! count and sets a new target heading from the current yaw. The robot keeps walking on the
//! platform until someone (or the twin) has to intervene; an intervention ends the episode.

use std::f64::consts::PI;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail, ensure};
use quaid_robot::{Gait, Inbound, InterventionKind, Link, LinkError, MocapPose, NUM_SERVOS, RobotConfig, ServoCommand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod action;
pub mod layout;
mod mirror;
mod observation;
mod reward;

pub use layout::{Layout, STRIDE_ACTIONS};
pub use mirror::{Affine, Mirror};
use action::NOMINAL_PERIOD_S;
use reward::{Motion, StepMeasures, metric_row};
pub use reward::{ROBOT_METRICS, RewardTerms};

use crate::LearnerError;
use crate::config::{ActionConfig, ActionMode, ObservationConfig, RewardWeights, TrainConfig};
use crate::heading::HeadingReset;

/// How often a wait for a silent robot says so.
const WAIT_REPORT_EVERY: Duration = Duration::from_secs(5);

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
    /// The heading offset from the yaw that the last reset drew, radians (logged per episode).
    fn heading_offset_rad(&self) -> Option<f64> {
        None
    }
    /// The left-right mirror map of observations and actions, where the environment has one:
    /// with `run.mirror`, each training transition is also stored as its mirror image.
    fn mirror(&self) -> Option<&Mirror> {
        None
    }
    /// The left and right stride actions' indices, where the action has them (gait mode):
    /// `run.turn_noise` steers through them, and does nothing in an environment without.
    fn stride_actions(&self) -> Option<[usize; 2]> {
        None
    }
    /// Sets a new target heading mid-episode (trajectory following: a heading controller sets
    /// atan2(waypoint − position) every few seconds). Refused where there is no heading.
    fn set_heading(&mut self, _heading_rad: f64) -> Result<()> {
        bail!("this environment has no heading to set")
    }
    /// Where the robot is by the last sample: position (x, y) in metres, yaw in radians, and the
    /// robot's clock in seconds (None where the environment has no body).
    fn pose_now(&self) -> Option<([f64; 2], f64, f64)> {
        None
    }
    /// The robot's body as meshes where the link knows it (the in-process twin), for renders.
    fn body(&self) -> Option<Vec<quaid_robot::BodyMesh>> {
        None
    }
    /// Everything of the environment that changes as it runs, as bytes, for resumable
    /// checkpoints (between episodes): restored into an environment made from the same
    /// configuration, it goes on as this one would. `None`: this environment cannot be saved
    /// (its runs keep networks-only checkpoints and cannot be resumed).
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(None)
    }
    /// Puts the environment into the state [`Environment::save_state`] gave.
    fn load_state(&mut self, _state: &[u8]) -> Result<()> {
        bail!("this environment cannot be resumed")
    }
}

/// The quadruped over a link (in-process twin, twin over MQTT, or hardware).
pub struct RobotEnv {
    link: Box<dyn Link>,
    obs_cfg: ObservationConfig,
    weights: RewardWeights,
    action_cfg: ActionConfig,
    /// The reference gait (gait mode only).
    gait: Option<Gait>,
    heading_reset: HeadingReset,
    timeout: Duration,
    /// What the observation and the action hold.
    layout: Layout,
    /// Everything that changes as it runs, saved and loaded whole ([`Environment::save_state`]).
    state: EnvState,
    /// The left-right mirror map.
    mirror: Mirror,
    /// How long an outage is ridden out (`link.outage_limit_s`).
    outage_limit: Duration,
    /// Who is waited for in an outage (`link.robot`), for the progress lines.
    robot_name: String,
    /// Set to stop (Ctrl-C): the next step, reset or outage attempt ends with [`LearnerError::Stopped`].
    stop: Option<Arc<AtomicBool>>,
    clock: Instant,
}

/// Link health counted over the whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvCounters {
    /// Telemetry samples with no new usable mocap frame (the previous pose was used).
    pub mocap_missing: u64,
    /// Mocap frames refused because a value was not finite.
    pub mocap_rejected: u64,
    /// Telemetry samples whose `last_cmd_seq` did not acknowledge the command just sent.
    pub unacknowledged: u64,
    pub interventions: u64,
    /// Link outages ridden out (`link.outage_limit_s`), and their total length, seconds.
    pub outages: u64,
    pub outage_s: f64,
    /// The longest outage, seconds.
    pub outage_max_s: f64,
}

/// What the last telemetry + mocap said.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
struct Sample {
    t_us: u64,
    xy: [f64; 2],
    yaw: f64,
    roll: f64,
}




/// What of a [`RobotEnv`] changes as it runs.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct EnvState {
    /// Gait (or clock) phase, cycles in [0, 1).
    phase: f64,
    /// The running episode is a training one.
    training: bool,
    rng: ChaCha8Rng,
    /// The last reset rode out an outage: marked in its episode's first step.
    outage_at_reset: bool,
    /// The robot clock's last control period, seconds (the gait clock's step).
    last_dt_s: f64,
    seq: u64,
    /// The filtered policy action ā (act_dim values).
    filtered: Vec<f32>,
    /// The servo targets last sent.
    targets: [f32; NUM_SERVOS],
    heading: f64,
    /// The offset from the yaw that the last reset drew, radians.
    heading_offset: f64,
    last: Option<Sample>,
    counters: EnvCounters,
}

/// [`Environment::save_state`]'s bytes: the state, the heading strategy's episode count and the
/// robot's own state where the link holds it (the in-process twin).
#[derive(serde::Serialize, serde::Deserialize)]
struct Saved {
    state: EnvState,
    heading_episodes: u64,
    robot: Option<Vec<u8>>,
}

impl RobotEnv {
    /// The environment over `link` for the robot `robot` (its calibration and legs drive the
    /// reference gait in gait mode).
    pub fn new(link: Box<dyn Link>, config: &TrainConfig, robot: &RobotConfig, timeout: Duration) -> Result<Self> {
        let gait = match config.action.mode {
            ActionMode::Direct => None,
            ActionMode::Gait => Some(Gait::new(config.gait.clone(), robot)?),
        };
        let layout = Layout::new(&config.observation, config.action.mode);
        Ok(Self {
            link,
            obs_cfg: config.observation.clone(),
            weights: config.reward.clone(),
            action_cfg: config.action.clone(),
            gait,
            heading_reset: HeadingReset::new(config.heading.clone()),
            timeout,
            state: EnvState {
                phase: 0.0,
                training: false,
                rng: ChaCha8Rng::seed_from_u64(config.seed ^ 0x4ead_1e55),
                outage_at_reset: false,
                last_dt_s: NOMINAL_PERIOD_S,
                seq: 0,
                filtered: vec![0.0; layout.act_dim()],
                targets: [0.0; NUM_SERVOS],
                heading: 0.0,
                heading_offset: 0.0,
                last: None,
                counters: EnvCounters::default(),
            },
            mirror: Mirror::new(robot, &layout, config.action.range),
            layout,
            outage_limit: config.link.outage_limit(),
            robot_name: if config.link.robot.is_empty() { "the robot".into() } else { format!("robot `{}`", config.link.robot) },
            stop: None,
            clock: Instant::now(),
        })
    }

    /// Stops at the next step, reset or attempt to reach a silent robot once `flag` is set (the
    /// flag Ctrl-C sets), with [`LearnerError::Stopped`]: within a control period, or a telemetry
    /// timeout while the robot is silent.
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    fn check_stop(&self) -> Result<()> {
        match &self.stop {
            Some(flag) if flag.load(Ordering::Relaxed) => Err(LearnerError::Stopped.into()),
            _ => Ok(()),
        }
    }


    pub fn counters(&self) -> EnvCounters {
        self.state.counters
    }

    /// The current target heading, radians.
    pub fn heading(&self) -> f64 {
        self.state.heading
    }

    /// Body position (x, y) and yaw from the last sample.
    pub fn pose(&self) -> Option<([f64; 2], f64)> {
        self.state.last.map(|s| (s.xy, s.yaw))
    }

    /// Sends the filtered targets and waits for the telemetry that answers them.
    /// One exchange; while the link is down or silent (broker restarting, WiFi gone, robot
    /// offline), it keeps trying — a command per attempt, each waiting the telemetry timeout —
    /// until the robot answers again or `link.outage_limit_s` has passed. Returns whether an
    /// outage was ridden out.
    fn exchange_through_outages(&mut self) -> Result<(Inbound, bool)> {
        let is_outage = |e: &anyhow::Error| matches!(e.downcast_ref::<LearnerError>(), Some(LearnerError::Link(LinkError::Down(_) | LinkError::Timeout(_))));
        let silent_since = Instant::now();
        let first = match self.exchange() {
            Ok(inbound) => return Ok((inbound, false)),
            Err(e) if self.outage_limit.is_zero() || !is_outage(&e) => return Err(e),
            Err(e) => e,
        };
        let began = Instant::now();
        let mut reported: Option<Instant> = None;
        loop {
            self.check_stop()?;
            // Say at once, then every few seconds, what is waited for and for how long it will be.
            if reported.is_none_or(|r| r.elapsed() >= WAIT_REPORT_EVERY) {
                reported = Some(Instant::now());
                eprintln!(
                    "waiting for {}: no telemetry for {:.0} s (outage limit {:.0} s; Ctrl-C stops and saves)",
                    self.robot_name,
                    silent_since.elapsed().as_secs_f64(),
                    self.outage_limit.as_secs_f64()
                );
            }
            let attempt = Instant::now();
            match self.exchange() {
                Ok(mut inbound) => {
                    // Commands sent into the outage may be answered late, one sample each: read
                    // up to the one that answers the newest, so that nothing lags behind.
                    while inbound.telemetry.last_cmd_seq < self.state.seq {
                        match self.link.next(self.timeout) {
                            Ok(newer) => inbound = newer,
                            Err(_) => break,
                        }
                    }
                    self.state.counters.outages += 1;
                    self.state.counters.outage_s += began.elapsed().as_secs_f64();
                    self.state.counters.outage_max_s = self.state.counters.outage_max_s.max(began.elapsed().as_secs_f64());
                    return Ok((inbound, true));
                }
                Err(e) if !is_outage(&e) => return Err(e),
                Err(e) if began.elapsed() >= self.outage_limit => {
                    return Err(e.context(format!("the link stayed down for {:.0} s (link.outage_limit_s; first: {first:#})", began.elapsed().as_secs_f64())));
                }
                // A link that fails at once (not connected) is asked again at most 5× a second.
                Err(_) => std::thread::sleep(Duration::from_millis(200).saturating_sub(attempt.elapsed())),
            }
        }
    }

    fn exchange(&mut self) -> Result<Inbound> {
        self.state.seq += 1;
        let cmd = ServoCommand { seq: self.state.seq, t_us: self.clock.elapsed().as_micros() as u64, targets: self.state.targets };
        self.link.send(&cmd).map_err(LearnerError::Link)?;
        let inbound = self.link.next(self.timeout).map_err(LearnerError::Link)?;
        if inbound.telemetry.last_cmd_seq != self.state.seq {
            self.state.counters.unacknowledged += 1;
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
                Err(_) => self.state.counters.mocap_rejected += 1,
            }
        }
        let pose = fresh.or_else(|| {
            self.state.counters.mocap_missing += 1;
            self.state.last.map(|s| (s.xy, s.yaw, s.roll))
        });
        let Some((xy, yaw, roll)) = pose else { return Err(LearnerError::NoMocap.into()) };
        Ok(Sample { t_us: inbound.telemetry.t_us, xy, yaw, roll })
    }


}

impl Environment for RobotEnv {
    fn obs_dim(&self) -> usize {
        self.layout.obs_dim()
    }

    fn act_dim(&self) -> usize {
        self.layout.act_dim()
    }

    fn heading_offset_rad(&self) -> Option<f64> {
        Some(self.state.heading_offset)
    }

    fn mirror(&self) -> Option<&Mirror> {
        Some(&self.mirror)
    }

    fn stride_actions(&self) -> Option<[usize; 2]> {
        self.layout.stride_actions()
    }

    fn set_heading(&mut self, heading_rad: f64) -> Result<()> {
        ensure!(heading_rad.is_finite(), "the heading {heading_rad} is not finite");
        self.state.heading = wrap(heading_rad);
        Ok(())
    }

    fn pose_now(&self) -> Option<([f64; 2], f64, f64)> {
        self.state.last.map(|s| (s.xy, s.yaw, s.t_us as f64 / 1e6))
    }

    fn body(&self) -> Option<Vec<quaid_robot::BodyMesh>> {
        self.link.body()
    }

    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        &ROBOT_METRICS
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let state = Saved { state: self.state.clone(), heading_episodes: self.heading_reset.episodes(), robot: self.link.snapshot() };
        Ok(Some(postcard::to_allocvec(&state)?))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let s: Saved = postcard::from_bytes(bytes).map_err(|e| anyhow::anyhow!("the saved environment does not decode ({e})"))?;
        ensure!(s.state.filtered.len() == self.state.filtered.len(), "the saved environment has {} actions, this one {}", s.state.filtered.len(), self.state.filtered.len());
        if let Some(robot) = &s.robot
            && !self.link.restore(robot).map_err(LearnerError::Link)?
        {
            eprintln!("note: the checkpoint holds a simulated robot's state; this link's robot is a real one and stays where it is");
        }
        self.heading_reset.set_episodes(s.heading_episodes);
        self.state = s.state;
        Ok(())
    }

    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        self.check_stop()?;
        // One exchange gives the current pose (and keeps the servos where they are). An outage
        // here is marked in the episode it delayed.
        let (inbound, outage) = self.exchange_through_outages()?;
        self.state.outage_at_reset = outage;
        let now = self.sample(&inbound)?;
        self.state.training = matches!(kind, EpisodeKind::Train { .. });
        self.state.heading_offset = match kind {
            EpisodeKind::Train { steps } => self.heading_reset.draw(steps, &mut self.state.rng),
            EpisodeKind::Test { offset_rad } => offset_rad,
        };
        self.state.heading = wrap(now.yaw + self.state.heading_offset);
        let prev = self.state.last.unwrap_or(now);
        self.state.last = Some(now);
        let current = self.current_above_threshold(&inbound.telemetry.current_a);
        // Δd and Δyaw are measured within the episode: they start at zero.
        let start = Sample { t_us: prev.t_us, ..now };
        Ok(self.observe(self.state.heading, &now, &start, &inbound.telemetry.positions, current))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        // Every step, whoever acts (training, a test round, the selection at the end): a test
        // round on the robot is 1500 steps, 75 s.
        self.check_stop()?;
        let mut step = self.step_inner(action)?;
        if std::mem::take(&mut self.state.outage_at_reset) {
            let outages = ROBOT_METRICS.iter().position(|(n, _)| *n == "outages").expect("an outages metric");
            step.metrics[outages] += 1.0;
        }
        Ok(step)
    }
}

impl RobotEnv {
    fn step_inner(&mut self, action: &[f32]) -> Result<Step> {
        if action.len() != self.state.filtered.len() {
            return Err(LearnerError::BadAction(format!("the policy gave {} actions; this environment takes {}", action.len(), self.state.filtered.len())).into());
        }
        if !action.iter().all(|a| a.is_finite()) {
            return Err(LearnerError::BadAction(format!("the policy gave a non-finite action {action:?}")).into());
        }
        let c = self.action_cfg.filter as f32;
        for (f, &u) in self.state.filtered.iter_mut().zip(action) {
            *f = c * *f + (1.0 - c) * u.clamp(-1.0, 1.0);
        }
        // The clock advances by one control period of the robot's own clock (bounded, so that a
        // stall of the link does not jump the gait).
        let dt_s = self.state.last_dt_s.clamp(0.0, 0.2);
        let hz = self.gait.as_ref().map_or(self.obs_cfg.clock_hz, |g| g.params.frequency_hz);
        self.state.phase = (self.state.phase + hz * dt_s).rem_euclid(1.0);
        self.state.targets = self.targets_from_filtered();
        let (inbound, outage) = self.exchange_through_outages()?;
        let now = self.sample(&inbound)?;
        if outage {
            // The link was down: nothing across the gap is real. The episode ends here, the
            // transition into it is not learned from (its earlier ones were).
            self.state.last = Some(now);
            let obs = self.observe(self.state.heading, &now, &Sample { t_us: now.t_us, ..now }, &inbound.telemetry.positions, 0.0);
            let measures = StepMeasures { outages: 1.0, ..Default::default() };
            return Ok(Step { obs, reward: 0.0, terminal: false, truncated: true, metrics: metric_row(&RewardTerms::default(), &measures) });
        }
        let prev = self.state.last.replace(now).expect("reset before step");
        self.state.last_dt_s = now.t_us.saturating_sub(prev.t_us) as f64 / 1e6;
        let current = self.current_above_threshold(&inbound.telemetry.current_a);
        let obs = self.observe(self.state.heading, &now, &prev, &inbound.telemetry.positions, current);
        let err = wrap(now.yaw - self.state.heading).abs();
        if !inbound.events.is_empty() {
            // The robot was picked up and put back: nothing of this step's motion is real. A fall
            // ends the episode as a terminal state with the fall penalty; being stuck (set back on
            // its feet) or leaving the platform (what a good walker does) only cuts it short.
            self.state.counters.interventions += inbound.events.len() as u64;
            let count = |kind| inbound.events.iter().filter(|e| e.kind == kind).count() as f64;
            let measures = StepMeasures {
                yaw_error_abs_rad: err,
                falls: count(InterventionKind::Fell),
                stuck: count(InterventionKind::Stuck),
                exits: count(InterventionKind::LeftPlatform),
                ..Default::default()
            };
            let fell = measures.falls > 0.0;
            let terms = if fell { RewardTerms::fell(&self.weights) } else { RewardTerms::default() };
            return Ok(Step { obs, reward: terms.total() as f32, terminal: fell, truncated: !fell, metrics: metric_row(&terms, &measures) });
        }
        let (terms, d) = self.terms(self.state.heading, &now, &prev, &inbound.telemetry.current_a);
        let measures = StepMeasures { distance_m: d, yaw_error_abs_rad: err, ..Default::default() };
        Ok(Step { obs, reward: terms.total() as f32, terminal: false, truncated: false, metrics: metric_row(&terms, &measures) })
    }
}


impl RobotEnv {
    /// The reward terms of a step from `prev` to `now` toward `heading`, and Δd along it (m).
    fn terms(&self, heading: f64, now: &Sample, prev: &Sample, current_a: &[f32; NUM_SERVOS]) -> (RewardTerms, f64) {
        let d_m = along(now, prev, heading);
        let motion = Motion { d_m, prev_err: wrap(prev.yaw - heading).abs(), err: wrap(now.yaw - heading).abs(), roll: now.roll, current_a: self.current_penalised(current_a) };
        (RewardTerms::of(&self.weights, &motion), d_m)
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
    if !p.position_m.iter().chain(&p.quat_wxyz).all(|v| v.is_finite()) {
        return Err(LearnerError::NonFinite(format!("mocap frame {}: {p:?}", p.seq)).into());
    }
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    Ok(([p.position_m[0] as f64, p.position_m[1] as f64], yaw, roll))
}

#[cfg(test)]
mod tests {
    use quaid_robot::{LinkError, Telemetry};

    use super::layout::Part;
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
        assert!(matches!(pose(&bad).unwrap_err().downcast_ref::<LearnerError>(), Some(LearnerError::NonFinite(_))));
    }
}
