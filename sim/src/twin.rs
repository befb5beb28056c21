//! The twin: one simulated robot on its platform, driven exactly as the real one is.
//!
//! The in-process API is the robot's and the motion-capture system's: apply a servo command,
//! advance one control period, read the telemetry and mocap frames that arrived. The only
//! other output is what the person at the platform records (interventions). Ground truth
//! exists for tests and reports only (`Twin::truth`), never for the learner.
//!
//! The parts: building a twin from its configuration with its domain-randomization draws
//! ([`build`]), one control period of the servos and the physics ([`step`]), the person at the
//! platform ([`platform`]) and the running state as bytes ([`snapshot`]).

use std::collections::VecDeque;

use quaid_robot::{Intervention, MocapPose, NUM_SERVOS, ServoCommand, Telemetry};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Pose, Vec3};
use serde::{Deserialize, Serialize};

use crate::TwinConfig;
use crate::mocap::{Mocap, quat_wxyz};
use crate::sensors::{Imu, RangeSensor};
use crate::servo::Servo;
use crate::world::{BuildParams, RobotModel, World};

mod build;
mod platform;
mod snapshot;
mod step;

/// What one control period produced: the robot's telemetry sample, the motion-capture frames
/// published during the period (oldest first; may be empty), and any interventions.
#[derive(Clone, Debug)]
pub struct StepOutput {
    pub telemetry: Telemetry,
    pub mocap: Vec<MocapPose>,
    pub interventions: Vec<Intervention>,
}

/// Simulator truth, for tests and reports only.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    pub time_s: f64,
    pub position_m: [f32; 3],
    pub quat_wxyz: [f32; 4],
    /// Angle between the body's up axis and the world's, radians.
    pub tilt_rad: f32,
    /// Heading of the body's x axis in the ground plane, radians.
    pub yaw_rad: f32,
    pub joints_rad: [f32; NUM_SERVOS],
    pub joint_rates_rad_s: [f32; NUM_SERVOS],
}

/// What one servo did over the last control period, from the twin's servo model: for reports
/// and tests (the margin report), never the learner.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ServoLoad {
    /// Mean |torque| of the position loop (the motor's torque, bounded by the envelope), N·m.
    pub mean_abs_torque_nm: f32,
    /// Rated stall torque (at the servo's rated voltage, after domain randomization), N·m.
    pub stall_torque_nm: f32,
    /// Highest driving power over the period (torque × joint rate where both agree), W.
    pub peak_power_w: f32,
    /// The motor's peak power τs(V)·ω0(V)/4 at the supply voltage of that step, W.
    pub available_power_w: f32,
    /// Fraction of physics steps with the loop's drive at its bound (the stall torque at the
    /// supply's voltage: the motor at full voltage).
    pub saturated_frac: f32,
    /// Fraction of physics steps outside the DC motor's torque–speed line (driving faster than
    /// it could at that torque: what the rectangular envelope allows).
    pub beyond_line_frac: f32,
}

/// Counters a report or a health check wants.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TwinStats {
    pub physics_steps: u64,
    pub control_steps: u64,
    pub commands_applied: u64,
    pub commands_rejected: u64,
    pub mocap_frames_dropped: u64,
    pub interventions: u64,
}

#[derive(Clone, Serialize, Deserialize)]
struct PendingCommand {
    apply_at_s: f64,
    seq: u64,
    targets: [f32; NUM_SERVOS],
    /// How long it waits for its PWM frame (the jitter's draw), seconds: what telemetry reports.
    #[serde(default)]
    frame_wait_s: f64,
}

/// Independent random streams, so that switching one model on does not change another's draws.
#[derive(Clone, Serialize, Deserialize)]
struct Streams {
    command: ChaCha8Rng,
    readback: ChaCha8Rng,
    mocap: ChaCha8Rng,
    imu: ChaCha8Rng,
    range: ChaCha8Rng,
}

pub struct Twin {
    config: TwinConfig,
    model: RobotModel,
    build: BuildParams,
    world: World,
    /// Everything else that changes as it runs (with `world.physics`, what a snapshot holds).
    state: TwinState,
    /// Per-servo trim error (the horn's true offset from the nominal calibration), radians.
    trim_error_rad: [f32; NUM_SERVOS],
    command_latency_s: f64,
    /// The fit's predictor's frame wait for every command ([`Twin::set_frame_wait`]): not
    /// configuration, never in a snapshot.
    frame_wait_s: Option<f64>,
    imu: Option<Imu>,
    range: Option<RangeSensor>,
    stand_rad: [f32; NUM_SERVOS],
    nominal_height_m: f32,
    /// The last control period's servo loads and lowest supply voltage (for reports).
    loads: [ServoLoad; NUM_SERVOS],
    supply_v: f32,
}

/// The servo and mocap models, the command queue, every random stream and counter.
#[derive(Serialize, Deserialize)]
struct TwinState {
    servos: [Servo; NUM_SERVOS],
    pending: VecDeque<PendingCommand>,
    last_scheduled_s: f64,
    last_cmd_seq: u64,
    /// The last applied command's frame wait, seconds (none before the first).
    #[serde(default)]
    last_frame_wait_s: Option<f64>,
    mocap: Mocap,
    streams: Streams,
    time_s: f64,
    telemetry_seq: u64,
    fallen_for_s: f64,
    stuck_for_s: f64,
    interventions: Vec<Intervention>,
    stats: TwinStats,
    /// Servo pulses off: the motors apply no torque (e-stop or watchdog).
    limp: bool,
    /// The servos' summed current in the last physics step, amperes: the supply's voltage in
    /// this one follows from it (the `dc_motor` envelope).
    supply_current_a: f32,
}

impl Twin {
    pub fn config(&self) -> &TwinConfig {
        &self.config
    }

    pub fn robot(&self) -> &RobotModel {
        &self.model
    }

    /// The commands from now on wait `wait_s` for their PWM frame after the link's latency
    /// (none: a draw of its jitter each). What `quaid fit` predicts with, a recording's own
    /// waits where its telemetry reports them ([`crate::fit::predict::predict`]).
    pub fn set_frame_wait(&mut self, wait_s: Option<f64>) {
        self.frame_wait_s = wait_s;
    }

    /// Body height of the robot standing in its neutral pose with rigid servos, metres.
    pub fn nominal_height_m(&self) -> f32 {
        self.nominal_height_m
    }

    pub fn control_period_s(&self) -> f64 {
        self.config.physics.substeps() as f64 / f64::from(self.config.physics.physics_hz)
    }

    pub fn stats(&self) -> TwinStats {
        TwinStats { mocap_frames_dropped: self.state.mocap.dropped, interventions: self.state.interventions.len() as u64, ..self.state.stats.clone() }
    }

    pub fn interventions(&self) -> &[Intervention] {
        &self.state.interventions
    }

    /// What each servo did over the last control period (for reports and tests only).
    pub fn servo_loads(&self) -> &[ServoLoad; NUM_SERVOS] {
        &self.loads
    }

    /// The servos' supply voltage, the lowest of the last control period (the rated voltage
    /// where the envelope is rectangular: its supply is ideal), volts.
    pub fn supply_voltage_v(&self) -> f32 {
        self.supply_v
    }

    /// Simulator truth, for tests and reports only: the learner never sees this.
    pub fn truth(&self) -> Truth {
        let pose: Pose = self.world.body_pose();
        let up = pose.rotation * Vec3::Z;
        let forward = pose.rotation * Vec3::X;
        let states = self.world.joint_states();
        Truth {
            time_s: self.state.time_s,
            position_m: pose.translation.to_array(),
            quat_wxyz: quat_wxyz(pose.rotation),
            tilt_rad: up.z.clamp(-1.0, 1.0).acos(),
            yaw_rad: forward.y.atan2(forward.x),
            joints_rad: states.map(|s| s.0),
            joint_rates_rad_s: states.map(|s| s.1),
        }
    }

    /// Every link's name, position and orientation (w, x, y, z): simulator truth, for renders of
    /// the whole robot.
    pub fn link_poses(&self) -> Vec<(String, [f32; 3], [f32; 4])> {
        self.world.link_poses().into_iter().map(|(name, p)| (name, p.translation.to_array(), quat_wxyz(p.rotation))).collect()
    }

    /// The pairs of the robot's links in contact after the last physics step, with the deepest
    /// point's distance in metres (negative: penetrating). Empty with `self_collisions = false`.
    pub fn touching_links(&self) -> Vec<(String, String, f32)> {
        self.world.touching_links().into_iter().map(|(a, b, d)| (a.to_owned(), b.to_owned(), d)).collect()
    }

    /// The range sensor's noiseless distance, for tests.
    pub fn true_range_m(&self) -> Option<f32> {
        self.range.as_ref().and_then(|r| r.true_distance(&self.world.body_pose()))
    }
}

/// The twin as a link: the trainer's side of an in-process robot, in lockstep (one control
/// period per telemetry sample). The same trait is implemented over MQTT.
impl quaid_robot::Link for Twin {
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), quaid_robot::LinkError> {
        self.command(cmd).map_err(|e| quaid_robot::LinkError::Refused(e.to_string()))
    }

    fn next(&mut self, _timeout: std::time::Duration) -> Result<quaid_robot::Inbound, quaid_robot::LinkError> {
        let out = self.advance();
        Ok(quaid_robot::Inbound { telemetry: out.telemetry, mocap: out.mocap, events: out.interventions })
    }

    fn body(&self) -> Option<Vec<quaid_robot::BodyMesh>> {
        Some(self.world.body_meshes())
    }

    fn link_poses(&self) -> Option<Vec<(String, [f32; 3], [f32; 4])>> {
        Some(Twin::link_poses(self))
    }

    fn snapshot(&self) -> Option<Vec<u8>> {
        Some(Twin::snapshot(self))
    }

    fn restore(&mut self, state: &[u8]) -> Result<bool, quaid_robot::LinkError> {
        Twin::restore(self, state).map_err(|e| quaid_robot::LinkError::Refused(e.to_string()))?;
        Ok(true)
    }
}
