//! The observation, part by part in the layout's order ([`super::layout`]): the paper's parts
//! from telemetry and mocap, and ours (the filtered action, the gait clock).

use std::f64::consts::PI;

use quaid_robot::NUM_SERVOS;

use super::layout::Part;
use super::reward::CM_PER_M;
use super::pose::{Sample, along, wrap};
use super::robot::RobotEnv;

impl RobotEnv {
    /// The observation toward `heading`.
    pub(super) fn observe(&self, heading: f64, now: &Sample, prev: &Sample, positions: &[f32; NUM_SERVOS], current: f64) -> Vec<f32> {
        let mut obs = Vec::with_capacity(self.layout.obs_dim());
        let err = wrap(now.yaw - heading);
        for (part, ..) in self.layout.parts() {
            match part {
                Part::TimeSinceAction => obs.push((now.t_us.saturating_sub(prev.t_us)) as f32 / 1e6),
                Part::Distance => obs.push((along(now, prev, heading) * CM_PER_M) as f32),
                Part::Current => obs.push(current as f32),
                Part::YawError => obs.push(err as f32),
                Part::YawChange => obs.push((wrap(prev.yaw - heading).abs() - err.abs()) as f32),
                Part::Roll => obs.push(now.roll as f32),
                Part::ServoPositions => obs.extend_from_slice(positions),
                Part::FilteredAction => obs.extend_from_slice(&self.state.filtered),
                Part::Clock => {
                    let angle = 2.0 * PI * self.state.phase;
                    obs.extend([angle.sin() as f32, angle.cos() as f32]);
                }
            }
        }
        obs
    }
}
