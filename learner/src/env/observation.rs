//! The observation: the paper's parts (each switchable) from telemetry and mocap, and ours (the
//! filtered action, the gait clock), in a fixed order.

use std::f64::consts::PI;

use quaid_robot::NUM_SERVOS;

use super::reward::CM_PER_M;
use super::{RobotEnv, Sample, along, wrap};

impl RobotEnv {
    /// How many numbers the observation has with this configuration.
    pub(super) fn observation_len(&self) -> usize {
        let o = &self.obs_cfg;
        [o.time_since_action, o.distance, o.current, o.yaw_error, o.yaw_change, o.roll].iter().filter(|&&on| on).count()
            + if o.servo_positions { NUM_SERVOS } else { 0 }
            + if o.filtered_action { self.state.filtered.len() } else { 0 }
            + if o.clock { 2 } else { 0 }
    }

    /// The observation toward `heading`.
    pub(super) fn observe(&self, heading: f64, now: &Sample, prev: &Sample, positions: &[f32; NUM_SERVOS], current: f64) -> Vec<f32> {
        let o = &self.obs_cfg;
        let mut obs = Vec::with_capacity(6 + NUM_SERVOS);
        let err = wrap(now.yaw - heading);
        let prev_err = wrap(prev.yaw - heading);
        if o.time_since_action {
            obs.push((now.t_us.saturating_sub(prev.t_us)) as f32 / 1e6);
        }
        if o.distance {
            obs.push((along(now, prev, heading) * CM_PER_M) as f32);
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
        if o.filtered_action {
            obs.extend_from_slice(&self.state.filtered);
        }
        if o.clock {
            let angle = 2.0 * PI * self.state.phase;
            obs.extend([angle.sin() as f32, angle.cos() as f32]);
        }
        obs
    }
}
