//! The twin's side of quaid-core, the robot's behaviour the firmware runs too: the conversions
//! between the contract's types (`quaid_robot`) and the core's, so that the twin's device loop
//! (`device`) delegates every rule of robot/PROTOCOL.md to the core, and the twin's servos map
//! targets to angles (and readings back) through the core's calibration.

use quaid_robot::{CommandCounts, JointCalibration, RejectCounts, RobotState, Status, Telemetry, WatchdogState};

use crate::{DeviceConfig, SafeMode};

/// A joint's calibration as the core holds it.
pub fn joint(j: &JointCalibration) -> quaid_core::Joint {
    quaid_core::Joint { neutral_rad: j.neutral_rad, half_range_rad: j.half_range_rad, direction: j.direction, trim_rad: j.trim_rad }
}

fn safe_mode(m: SafeMode) -> quaid_core::SafeMode {
    match m {
        SafeMode::Hold => quaid_core::SafeMode::Hold,
        SafeMode::Limp => quaid_core::SafeMode::Limp,
    }
}

/// The core's settings from the twin's `[device]` (`lockstep`: the lockstep clock).
pub fn device_config(d: &DeviceConfig, lockstep: bool) -> quaid_core::Config {
    quaid_core::Config {
        watchdog_ms: d.watchdog_ms,
        watchdog: safe_mode(d.watchdog),
        estop: safe_mode(d.estop),
        stale_ms: d.stale_ms,
        status_period_ms: d.status_period_ms,
        lockstep,
    }
}

/// A telemetry sample as the core encodes it.
pub fn core_telemetry(t: &Telemetry) -> quaid_core::Telemetry {
    quaid_core::Telemetry {
        seq: t.seq,
        t_us: t.t_us,
        positions: t.positions,
        current_a: t.current_a,
        last_cmd_seq: t.last_cmd_seq,
        frame_wait_us: t.frame_wait_us,
        supply_v: t.supply_v,
        imu: t.imu.map(|i| quaid_core::Imu { quat_wxyz: i.quat_wxyz, gyro_rad_s: i.gyro_rad_s }),
        range: t.range.map(|r| quaid_core::Range { distance_m: r.distance_m }),
    }
}

/// The core's status as the contract's type (what `DeviceReport` and the trainer read).
pub fn robot_status(s: &quaid_core::Status) -> Status {
    let (r, c) = (&s.rejected, &s.commands);
    Status {
        seq: s.seq,
        t_us: s.t_us,
        state: match s.state {
            quaid_core::RobotState::Online => RobotState::Online,
            quaid_core::RobotState::Estopped => RobotState::Estopped,
            quaid_core::RobotState::Offline => RobotState::Offline,
        },
        watchdog: match s.watchdog {
            quaid_core::WatchdogState::Ok => WatchdogState::Ok,
            quaid_core::WatchdogState::Hold => WatchdogState::Hold,
            quaid_core::WatchdogState::Limp => WatchdogState::Limp,
        },
        rejected: RejectCounts {
            malformed: r.malformed,
            wrong_version: r.wrong_version,
            wrong_length: r.wrong_length,
            non_finite: r.non_finite,
            out_of_range: r.out_of_range,
            too_large: r.too_large,
        },
        commands: CommandCounts {
            applied: c.applied,
            stale: c.stale,
            out_of_order: c.out_of_order,
            wrong_epoch: c.wrong_epoch,
            releases_refused: c.releases_refused,
            estopped: c.estopped,
            watchdog_trips: c.watchdog_trips,
            queue_dropped: c.queue_dropped,
        },
        last_command_us: s.last_command_us,
        watchdog_tripped_us: s.watchdog_tripped_us,
    }
}

/// The contract's status as the core's (the inverse of [`robot_status`]).
pub fn core_status(s: &Status) -> quaid_core::Status {
    let (r, c) = (&s.rejected, &s.commands);
    quaid_core::Status {
        seq: s.seq,
        t_us: s.t_us,
        state: match s.state {
            RobotState::Online => quaid_core::RobotState::Online,
            RobotState::Estopped => quaid_core::RobotState::Estopped,
            RobotState::Offline => quaid_core::RobotState::Offline,
        },
        watchdog: match s.watchdog {
            WatchdogState::Ok => quaid_core::WatchdogState::Ok,
            WatchdogState::Hold => quaid_core::WatchdogState::Hold,
            WatchdogState::Limp => quaid_core::WatchdogState::Limp,
        },
        rejected: quaid_core::RejectCounts {
            malformed: r.malformed,
            wrong_version: r.wrong_version,
            wrong_length: r.wrong_length,
            non_finite: r.non_finite,
            out_of_range: r.out_of_range,
            too_large: r.too_large,
        },
        commands: quaid_core::CommandCounts {
            applied: c.applied,
            stale: c.stale,
            out_of_order: c.out_of_order,
            wrong_epoch: c.wrong_epoch,
            releases_refused: c.releases_refused,
            estopped: c.estopped,
            watchdog_trips: c.watchdog_trips,
            queue_dropped: c.queue_dropped,
        },
        last_command_us: s.last_command_us,
        watchdog_tripped_us: s.watchdog_tripped_us,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_survives_the_round_trip_through_the_core() {
        let s = Status { seq: 3, t_us: 4, state: RobotState::Estopped, watchdog: WatchdogState::Limp, last_command_us: 5, watchdog_tripped_us: 6, ..Status::default() };
        assert_eq!(robot_status(&core_status(&s)), s);
    }
}
