//! quaid-core: the robot's side of robot/PROTOCOL.md, without I/O, without a clock and without
//! allocation (`no_std`): decoding and checking commands and e-stops (bounded, every refusal
//! counted by kind), the stream rules (epoch and `seq`), staleness, the e-stop latch, the
//! command watchdog (hold, then limp), the calibration from normalized targets to joint angles
//! and pulse widths, and the telemetry, status and last-will encoding.
//!
//! One implementation of the robot's behaviour: the twin's device loop (`sim/src/device.rs`)
//! and the ESP32 firmware (`robot/firmware`) both run it, so every protocol test of the twin
//! tests the firmware's logic. It depends on no crate of ours.

#![cfg_attr(not(test), no_std)]

pub mod calib;
pub mod decode;
pub mod device;
pub mod encode;
mod json;
mod number;
mod pow10;
mod syntax;
pub mod streams;

#[cfg(test)]
mod tests;

pub use calib::{Joint, Pulse, Servo};
pub use decode::{Command, Detail, EStop, RejectKind, Rejected};
pub use device::{Config, Device, Drive, Refusal, SafeMode};
pub use encode::{CommandCounts, Imu, LAST_WILL, Range, RejectCounts, RobotState, Status, Telemetry, WatchdogState};
pub use json::SyntaxError;

/// Version of the message schema (`"v"`).
pub const SCHEMA_VERSION: u32 = 2;
/// Number of servos: fl hip, fl knee, fr hip, fr knee, rl hip, rl knee, rr hip, rr knee.
pub const NUM_SERVOS: usize = 8;
/// Largest payload any quaid message may have, bytes.
pub const MAX_PAYLOAD_BYTES: usize = 1024;
/// Largest `seq`, `t_us` and `epoch`: 2^53 − 1, the integers every JSON parser holds exactly.
pub const MAX_COUNTER: u64 = (1 << 53) - 1;
/// The most a command's `seq` may run ahead of the last applied one (≈ 14 h at 20 Hz).
pub const MAX_SEQ_JUMP: u64 = 1 << 20;
/// How many bound epochs the robot remembers (and engages of epochs not bound yet).
pub const EPOCH_MEMORY: usize = 16;
