//! The person at the platform: puts the robot back when it has left the platform, fallen, or
//! is stuck (tilted, sunk or with a joint forced outside its travel), and records each time.

use quaid_robot::{Intervention, InterventionKind, NUM_SERVOS};

use super::{Truth, Twin};
use crate::SimError;
use crate::servo::Servo;
use crate::world::Placement;

impl Twin {
    /// The person at the platform: puts the robot back when it has left the platform or fallen.
    pub(super) fn supervise(&mut self) -> Vec<Intervention> {
        let truth = self.truth();
        let [x, y, _] = truth.position_m;
        let platform = &self.config.platform;
        let period = self.control_period_s();
        let kind = if !platform.contains(x, y) {
            Some(InterventionKind::LeftPlatform)
        } else {
            if truth.tilt_rad > platform.fall_tilt_deg.to_radians() {
                self.state.fallen_for_s += period;
            } else {
                self.state.fallen_for_s = 0.0;
            }
            if self.trapped(&truth) {
                self.state.stuck_for_s += period;
            } else {
                self.state.stuck_for_s = 0.0;
            }
            if self.state.fallen_for_s >= f64::from(platform.fall_duration_s) {
                Some(InterventionKind::Fell)
            } else {
                (self.state.stuck_for_s >= f64::from(platform.stuck_duration_s)).then_some(InterventionKind::Stuck)
            }
        };
        let Some(kind) = kind else { return Vec::new() };
        // Carried back to the middle of the platform, facing as it was. (Put back inside the
        // edge it crossed, facing the centre or anywhere, was tried for training episodes that
        // went on after an exit and did not help: README "What did not close it".)
        let [px, py] = [0.0, 0.0];
        let yaw = truth.yaw_rad;
        let placement = Placement {
            x_m: px,
            y_m: py,
            yaw_rad: yaw,
            joints_rad: std::array::from_fn(|i| self.stand_rad[i] + self.trim_error_rad[i]),
        };
        match self.model.build(&self.config.physics, &self.build, &placement) {
            Ok(world) => self.world = world,
            // The same model and parameters built at start-up; failing now is a bug, not input.
            Err(e) => panic!("rebuilding the twin after an intervention failed: {e}"),
        }
        for (servo, q) in self.state.servos.iter_mut().zip(self.stand_rad) {
            servo.rest_at(q);
        }
        self.state.fallen_for_s = 0.0;
        self.state.stuck_for_s = 0.0;
        let event = Intervention {
            seq: self.state.interventions.len() as u64 + 1,
            t_us: (self.state.time_s * 1e6).round() as u64,
            kind,
            position_m: [x, y],
            placed_at_m: [px, py],
        };
        self.state.interventions.push(event.clone());
        vec![event]
    }

    /// Puts the robot down at (`x_m`, `y_m`) facing `yaw_rad`, at rest, its joints at `joints_rad`
    /// (servo angles, before any trim error), every servo's controller holding the normalized
    /// `targets`, nothing in flight: where `quaid fit` starts a prediction window, from what a
    /// recording measured there.
    pub fn put_down(&mut self, x_m: f32, y_m: f32, yaw_rad: f32, joints_rad: [f32; NUM_SERVOS], targets: [f32; NUM_SERVOS]) -> Result<(), SimError> {
        let placement = Placement { x_m, y_m, yaw_rad, joints_rad: std::array::from_fn(|i| joints_rad[i] + self.trim_error_rad[i]) };
        self.world = self.model.build(&self.config.physics, &self.build, &placement)?;
        for (i, servo) in self.state.servos.iter_mut().enumerate() {
            let target = crate::protocol::joint(&self.model.config.joints[i]).angle(targets[i]);
            *servo = Servo::new(servo.params.clone(), target);
        }
        self.state.pending.clear();
        self.state.last_scheduled_s = self.state.time_s;
        (self.state.fallen_for_s, self.state.stuck_for_s) = (0.0, 0.0);
        Ok(())
    }

    /// Tilted, sunk or with a joint forced far outside its calibrated travel (not yet fallen).
    fn trapped(&self, truth: &Truth) -> bool {
        let p = &self.config.platform;
        let excess = self.model.config.joints.iter().zip(truth.joints_rad).zip(self.trim_error_rad).any(|((calib, q), trim)| {
            let (lo, hi) = calib.angle_range();
            let q = q - trim;
            q < lo - p.stuck_joint_excess_rad || q > hi + p.stuck_joint_excess_rad
        });
        truth.tilt_rad > p.stuck_tilt_deg.to_radians() || truth.position_m[2] < p.stuck_height_frac * self.nominal_height_m || excess
    }
}
