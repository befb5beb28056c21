//! Where the robot is: a telemetry sample's time with the mocap pose, and the geometry the
//! observation and the reward measure it by.

use std::f64::consts::PI;

use anyhow::Result;
use quaid_robot::MocapPose;

use crate::LearnerError;

/// What the last telemetry + mocap said.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub(super) struct Sample {
    pub(super) t_us: u64,
    pub(super) xy: [f64; 2],
    pub(super) yaw: f64,
    pub(super) roll: f64,
}

/// Displacement from `prev` to `now` along the heading, metres.
pub(super) fn along(now: &Sample, prev: &Sample, heading: f64) -> f64 {
    (now.xy[0] - prev.xy[0]) * heading.cos() + (now.xy[1] - prev.xy[1]) * heading.sin()
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI { PI } else { w }
}

/// Position (x, y), yaw and roll of a mocap pose; a non-finite pose is an error, never used.
pub(super) fn pose(p: &MocapPose) -> Result<([f64; 2], f64, f64)> {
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
    use super::*;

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
