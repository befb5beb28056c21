//! The robot's contract, shared untouched by the digital twin and the real robot.
//!
//! What lives here: the quadruped's URDF, its configuration (per-servo calibration from the
//! normalized command range to joint angles, the servo's datasheet physics) and the message types
//! that cross the link (servo command, telemetry, motion-capture pose).
//!
//! Dependencies: serde, serde_json and toml only (plus rumqttc and rustls behind the `mqtt`
//! feature, for the MQTT link in [`mqtt`]). This crate must not depend on any other crate of ours, nor
//! on a physics engine or a learning library: firmware authors read it without the rest.

mod config;
mod error;
pub mod excite;
pub mod gait;
mod link;
mod msg;
#[cfg(feature = "mqtt")]
pub mod mqtt;
pub mod record;
pub mod recording;
pub mod wire;

pub use config::{Envelope, JointCalibration, MassPart, RobotConfig, ServoSpec, SupplySpec, merge_toml, resolve_relative};
pub use error::RobotError;
pub use gait::{Gait, GaitParams, GaitPattern, LegGeometry};
pub use link::{BodyMesh, Inbound, Link, LinkError};
pub use msg::{
    CommandCounts, EStop, EpochCommand, ImuReading, Intervention, InterventionKind, LEG_NAMES, MocapPose, NUM_SERVOS, RangeReading,
    RejectCounts, RobotState, SCHEMA_VERSION, ServoCommand, Status, Telemetry, WatchdogState,
};

/// The default robot's URDF (quaid-lite: 0.41 kg, its servos at ≤ 60 % of stall), embedded so
/// that the default run needs no files on disk.
pub const DEFAULT_URDF: &str = include_str!("../urdf/quaid-lite.urdf");
/// The default robot's configuration (Hitec D85MG servos at 6.0 V as DC motors), embedded likewise.
pub const DEFAULT_ROBOT_CONFIG: &str = include_str!("../quaid-lite.toml");
/// The 1.17 kg robot first shipped (its knees at up to 98 % of stall trotting): its URDF.
pub const QUAID_URDF: &str = include_str!("../urdf/quaid.urdf");
/// ... and its configuration (the rectangular servo envelope).
pub const QUAID_ROBOT_CONFIG: &str = include_str!("../quaid.toml");

/// The robots built in, by name (`[robot] config = "builtin:<name>"`): configuration and URDF.
/// The first is the default (`"builtin"`).
pub const BUILTIN_ROBOTS: [(&str, &str, &str); 2] = [
    ("quaid-lite", DEFAULT_ROBOT_CONFIG, DEFAULT_URDF),
    ("quaid", QUAID_ROBOT_CONFIG, QUAID_URDF),
];

/// The built-in robot of that name: its configuration text and URDF.
pub fn builtin_robot(name: &str) -> Option<(&'static str, &'static str)> {
    BUILTIN_ROBOTS.iter().find(|(n, ..)| *n == name).map(|&(_, config, urdf)| (config, urdf))
}
