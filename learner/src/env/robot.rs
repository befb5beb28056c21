//! The quadruped over a link (in-process twin, twin over MQTT, or hardware) as an
//! [`Environment`]: observations from telemetry and mocap, actions through the exponential
//! filter to the servos, the reward's terms, heading resets at each episode start.
//!
//! Like the paper's setup, an episode reset moves nothing physically: it only resets the step
//! count and sets a new target heading from the current yaw. The robot keeps walking on the
//! platform until someone (or the twin) has to intervene; an intervention ends the episode.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, ensure};
use quaid_robot::{Gait, InterventionKind, Link, NUM_SERVOS, RobotConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::environment::{Agg, EpisodeKind, Environment, Step};
use super::layout::Layout;
use super::pose::{Sample, along, wrap};
use super::reward::{Motion, ROBOT_METRICS, RewardTerms, StepMeasures, current_above_threshold, current_penalised, metric_row};
use crate::LearnerError;
use crate::config::{ActionConfig, ActionMode, ObservationConfig, RewardWeights, TrainConfig};
use crate::heading::HeadingReset;

/// The control period assumed until the robot's clock has shown one (the paper's 20 Hz loop).
const NOMINAL_PERIOD_S: f64 = 0.05;

/// The quadruped over a link (in-process twin, twin over MQTT, or hardware).
pub struct RobotEnv {
    pub(super) link: Box<dyn Link + Send>,
    pub(super) obs_cfg: ObservationConfig,
    pub(super) weights: RewardWeights,
    pub(super) action_cfg: ActionConfig,
    /// The reference gait (gait mode only).
    pub(super) gait: Option<Gait>,
    pub(super) heading_reset: HeadingReset,
    pub(super) timeout: Duration,
    /// What the observation and the action hold.
    pub(super) layout: Layout,
    /// Everything that changes as it runs, saved and loaded whole ([`Environment::save_state`]).
    pub(super) state: EnvState,
    /// How long an outage is ridden out (`link.outage_limit_s`).
    pub(super) outage_limit: Duration,
    /// Who is waited for in an outage (`link.robot`), for the progress lines.
    pub(super) robot_name: String,
    /// Set to stop (Ctrl-C): the next step, reset or outage attempt ends with [`LearnerError::Stopped`].
    pub(super) stop: Option<Arc<AtomicBool>>,
    pub(super) clock: Instant,
    /// The clock's frequency, Hz: the reference gait's (`[gait] frequency_hz`), free-running in
    /// direct mode (the observation's `clock`).
    pub(super) clock_hz: f64,
    /// What the servos reported in the last telemetry sample (for recordings; not saved).
    pub(super) readback: Option<Readback>,
}

/// The servos at the last exchange: the targets sent, and what the robot reported back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Servos {
    /// Normalised targets in [-1, 1], as sent.
    pub targets: [f32; NUM_SERVOS],
    /// The servos' positions read back, normalised like the targets.
    pub positions: [f32; NUM_SERVOS],
    /// Each servo's current, amperes.
    pub current_a: [f32; NUM_SERVOS],
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Readback {
    pub(super) positions: [f32; NUM_SERVOS],
    pub(super) current_a: [f32; NUM_SERVOS],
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





/// What of a [`RobotEnv`] changes as it runs.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub(super) struct EnvState {
    /// Gait (or clock) phase, cycles in [0, 1).
    pub(super) phase: f64,
    /// The running episode is a training one.
    pub(super) training: bool,
    pub(super) rng: ChaCha8Rng,
    /// The last reset rode out an outage: marked in its episode's first step.
    pub(super) outage_at_reset: bool,
    /// The robot clock's last control period, seconds (the gait clock's step).
    pub(super) last_dt_s: f64,
    pub(super) seq: u64,
    /// The filtered policy action ā (act_dim values).
    pub(super) filtered: Vec<f32>,
    /// The servo targets last sent.
    pub(super) targets: [f32; NUM_SERVOS],
    pub(super) heading: f64,
    /// The offset from the yaw that the last reset drew, radians.
    pub(super) heading_offset: f64,
    pub(super) last: Option<Sample>,
    pub(super) counters: EnvCounters,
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
    pub fn new(link: Box<dyn Link + Send>, config: &TrainConfig, robot: &RobotConfig, timeout: Duration) -> Result<Self> {
        let gait = match config.action.mode {
            ActionMode::Direct => None,
            ActionMode::Gait => Some(Gait::new(config.gait.clone(), robot)?),
        };
        let layout = Layout::new(&config.observation, config.action.mode).with_mirror(robot);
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
            layout,
            outage_limit: config.link.outage_limit(),
            robot_name: if config.link.robot.is_empty() { "the robot".into() } else { format!("robot `{}`", config.link.robot) },
            stop: None,
            clock: Instant::now(),
            clock_hz: config.gait.frequency_hz,
            readback: None,
        })
    }

    /// Stops at the next step, reset or attempt to reach a silent robot once `flag` is set (the
    /// flag Ctrl-C sets), with [`LearnerError::Stopped`]: within a control period, or a telemetry
    /// timeout while the robot is silent.
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    pub(super) fn check_stop(&self) -> Result<()> {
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

    /// Sets a new target heading mid-episode (trajectory following: a heading controller sets
    /// atan2(waypoint − position) every few seconds).
    pub fn set_heading(&mut self, heading_rad: f64) -> Result<()> {
        ensure!(heading_rad.is_finite(), "the heading {heading_rad} is not finite");
        self.state.heading = wrap(heading_rad);
        Ok(())
    }

    /// Where the robot is by the last sample: position (x, y) in metres, yaw in radians, and the
    /// robot's clock in seconds.
    pub fn pose_now(&self) -> Option<([f64; 2], f64, f64)> {
        self.state.last.map(|s| (s.xy, s.yaw, s.t_us as f64 / 1e6))
    }

    /// The servos at the last exchange (none before the first).
    pub fn servos(&self) -> Option<Servos> {
        self.readback.map(|r| Servos { targets: self.state.targets, positions: r.positions, current_a: r.current_a })
    }

    /// The robot's body as meshes where the link knows it (the in-process twin), for renders.
    pub fn body(&self) -> Option<Vec<quaid_robot::BodyMesh>> {
        self.link.body()
    }

    /// Every link's name and pose where the link knows the body ([`quaid_robot::Link::link_poses`]).
    pub fn link_poses(&self) -> Option<Vec<(String, [f32; 3], [f32; 4])>> {
        self.link.link_poses()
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

    fn layout(&self) -> Option<&Layout> {
        Some(&self.layout)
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
        let current = current_above_threshold(self.obs_cfg.current_threshold_a, &inbound.telemetry.current_a);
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
        let hz = self.clock_hz;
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
        let current = current_above_threshold(self.obs_cfg.current_threshold_a, &inbound.telemetry.current_a);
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
        let motion = Motion { d_m, prev_err: wrap(prev.yaw - heading).abs(), err: wrap(now.yaw - heading).abs(), roll: now.roll, current_a: current_penalised(&self.weights, self.obs_cfg.current_threshold_a, current_a) };
        (RewardTerms::of(&self.weights, &motion), d_m)
    }
}
