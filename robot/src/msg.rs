//! The messages that cross the link between the trainer and a robot (real or twin).
//!
//! Every message carries a sequence number and a timestamp from its producer's clock, so that a
//! receiver can detect loss, reordering and staleness on its own. The wire encoding and topics
//! are specified in `PROTOCOL.md`; these are the in-memory forms.

use serde::{Deserialize, Serialize};

/// Number of servos: four legs of thigh (hip pitch) and knee.
pub const NUM_SERVOS: usize = 8;
/// Leg order used for every per-servo array: front-left, front-right, rear-left, rear-right.
/// Within a leg the hip servo comes first, then the knee: index = 2 * leg + {0: hip, 1: knee}.
pub const LEG_NAMES: [&str; 4] = ["fl", "fr", "rl", "rr"];
/// Version of the message schema; bumped on any incompatible change.
pub const SCHEMA_VERSION: u32 = 2;

/// Servo targets for all eight servos, in the normalized range [-1, 1].
///
/// The robot maps each target through its calibration (`RobotConfig::joints`) to a joint angle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServoCommand {
    /// Sender's sequence number, strictly increasing within a session.
    pub seq: u64,
    /// Sender's clock when the command was issued, in microseconds.
    pub t_us: u64,
    /// Normalized targets, one per servo in `LEG_NAMES` order (hip, knee per leg).
    #[serde(deserialize_with = "per_servo")]
    pub targets: [f32; NUM_SERVOS],
}

/// A servo command as it travels on `cmd`: with the trainer's `epoch`, the nonce of its command
/// stream, so that the robot applies nothing from an earlier stream (PROTOCOL.md, "Streams").
/// The epoch is the link's business: the trainer and the twin see only the [`ServoCommand`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochCommand {
    /// Drawn at random by the trainer's link when it connects, 1..=2^53 − 1.
    pub epoch: u64,
    #[serde(flatten)]
    pub command: ServoCommand,
}

/// What the robot reports about itself once per telemetry period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Robot's sequence number for telemetry.
    pub seq: u64,
    /// Robot clock (time since boot) when the sample was taken, in microseconds.
    pub t_us: u64,
    /// Measured servo positions, normalized like the command (the servo's own readback).
    #[serde(deserialize_with = "per_servo")]
    pub positions: [f32; NUM_SERVOS],
    /// Estimated current drawn by each servo, in amperes.
    #[serde(deserialize_with = "per_servo")]
    pub current_a: [f32; NUM_SERVOS],
    /// Sequence number of the last command the robot applied (0 before the first).
    pub last_cmd_seq: u64,
    /// How long that command waited on the robot for the PWM frame that carried its pulses,
    /// microseconds (a fraction where the clock resolves it); `None` (null or absent) when the robot does not time its PWM frames.
    pub frame_wait_us: Option<f32>,
    /// The servos' supply voltage over the period, volts (the reference firmware's INA219 bus
    /// voltage); `None` (null or absent) when the robot does not measure it.
    pub supply_v: Option<f32>,
    /// On-board IMU reading, when the robot has one.
    pub imu: Option<ImuReading>,
    /// Forward time-of-flight range reading, when the robot has one.
    pub range: Option<RangeReading>,
}

/// On-board IMU: fused orientation (its yaw drifts, as an IMU without magnetometer does).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuReading {
    /// Orientation quaternion (w, x, y, z), body to world, z up.
    pub quat_wxyz: [f32; 4],
    /// Angular rate in the body frame, rad/s.
    pub gyro_rad_s: [f32; 3],
}

/// Forward-looking time-of-flight range sensor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RangeReading {
    /// Measured distance in metres; `None` when nothing is within range.
    pub distance_m: Option<f32>,
}

/// Body pose from the motion-capture system, published independently of the robot's telemetry.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MocapPose {
    /// Motion-capture frame number.
    pub seq: u64,
    /// Motion-capture clock at the moment of exposure, in microseconds.
    pub t_us: u64,
    /// Body position in the platform frame (x along the platform's long side, z up), metres.
    pub position_m: [f32; 3],
    /// Body orientation quaternion (w, x, y, z), body to platform frame.
    pub quat_wxyz: [f32; 4],
}

/// Reads exactly one number per servo; any other count is an "invalid length" error.
fn per_servo<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f32; NUM_SERVOS], D::Error> {
    let values = Vec::<f32>::deserialize(d)?;
    values.try_into().map_err(|v: Vec<f32>| serde::de::Error::invalid_length(v.len(), &"one number per servo (8)"))
}

/// Why the person at the platform had to step in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InterventionKind {
    LeftPlatform,
    Fell,
    /// Trapped: tilted, sunk or with joints forced far past their travel for a while, but not
    /// fallen (kneeling nose-down, say). Put back on its feet; not the policy's fall.
    Stuck,
}

/// One manual reset, as the `event` topic carries it: why, where the robot was, where it was
/// put back. Interventions are a first-class metric: every report counts them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intervention {
    /// The publisher's event counter.
    pub seq: u64,
    /// Publisher's clock when the robot was picked up, microseconds.
    pub t_us: u64,
    pub kind: InterventionKind,
    /// Body position (x, y) in the platform frame when it was picked up, metres.
    pub position_m: [f32; 2],
    /// Where it was put down, metres.
    pub placed_at_m: [f32; 2],
}

impl Intervention {
    pub fn time_s(&self) -> f64 {
        self.t_us as f64 / 1e6
    }
}

/// Operator's emergency stop, retained on the `estop` topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EStop {
    /// The sender's command stream (`EpochCommand::epoch`). A release needs it; an engage may go
    /// without (an operator's hand-typed one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epoch: Option<u64>,
    pub seq: u64,
    pub t_us: u64,
    /// While true the robot applies no command and goes limp (or holds, as configured).
    pub engaged: bool,
}

/// The robot's state as its retained `status` message reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotState {
    Online,
    Estopped,
    /// Published by the broker as the robot's last will.
    #[default]
    Offline,
}

/// What the command watchdog is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WatchdogState {
    /// Commands arrive in time.
    #[default]
    Ok,
    /// No fresh command within the timeout: the servos hold their last targets.
    Hold,
    /// No fresh command within the timeout: the servo pulses are off.
    Limp,
}

/// Refused payloads on the command and e-stop topics, per kind (see `wire::RejectKind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct RejectCounts {
    pub malformed: u64,
    pub wrong_version: u64,
    pub wrong_length: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    pub too_large: u64,
}

/// What happened to the commands that passed the codec.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct CommandCounts {
    /// Applied (reached the servos).
    pub applied: u64,
    /// Older than `stale_ms` by their `t_us`: dropped.
    pub stale: u64,
    /// `seq` not above the last applied one (duplicated or reordered): dropped.
    pub out_of_order: u64,
    /// Of another epoch than the bound one (an earlier trainer's stream, a replay): dropped.
    pub wrong_epoch: u64,
    /// E-stop releases refused: no or an earlier epoch, or a `seq` not above every e-stop `seq`
    /// seen in its epoch.
    pub releases_refused: u64,
    /// Arrived while the e-stop was engaged: refused.
    pub estopped: u64,
    /// Times the watchdog tripped.
    pub watchdog_trips: u64,
    /// Incoming messages dropped unread because the robot's input queue was full.
    pub queue_dropped: u64,
}

/// The robot's retained status (its last will is the same message with `state: offline`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Status {
    pub seq: u64,
    pub t_us: u64,
    pub state: RobotState,
    #[serde(default)]
    pub watchdog: WatchdogState,
    #[serde(default)]
    pub rejected: RejectCounts,
    #[serde(default)]
    pub commands: CommandCounts,
    /// The robot's clock (as `t_us`) when it applied its last command (0: none yet).
    #[serde(default)]
    pub last_command_us: u64,
    /// The robot's clock when the watchdog last tripped (0: never), so that its latency can be
    /// read in the robot's own clock: `watchdog_tripped_us − last_command_us`.
    #[serde(default)]
    pub watchdog_tripped_us: u64,
}

impl RejectCounts {
    pub fn total(&self) -> u64 {
        self.malformed + self.wrong_version + self.wrong_length + self.non_finite + self.out_of_range + self.too_large
    }
}
