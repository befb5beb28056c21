//! The calibration map (robot/PROTOCOL.md, "Servo command"): a normalized target u ∈ [-1, 1]
//! to the joint angle `neutral_rad + direction × half_range_rad × u + trim_rad` (what the twin
//! drives), and that angle to a servo pulse width (what the firmware writes).

/// One servo's joint calibration, as in the robot configuration's `[[joints]]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joint {
    /// Joint angle at u = 0 (the standing pose), radians.
    pub neutral_rad: f32,
    /// Travel either side of neutral at |u| = 1, radians.
    pub half_range_rad: f32,
    /// +1, or -1 where the servo is mounted mirrored (its positive turn is the joint's negative).
    pub direction: i8,
    /// Horn misalignment found at calibration, added to every angle, radians.
    pub trim_rad: f32,
}

impl Joint {
    /// Joint angle for a normalized command (clamped to [-1, 1]). The same expression, in the
    /// same order, as `quaid_robot::JointCalibration::to_angle` (bit-identical; tested).
    pub fn angle(&self, u: f32) -> f32 {
        self.neutral_rad + f32::from(self.direction) * self.half_range_rad * u.clamp(-1.0, 1.0) + self.trim_rad
    }

    /// Normalized command for a joint angle (not clamped: a reading may lie outside [-1, 1]).
    pub fn normalized(&self, q: f32) -> f32 {
        (q - self.trim_rad - self.neutral_rad) / (f32::from(self.direction) * self.half_range_rad)
    }
}

/// How a servo's pulse width maps to its turn: the pulse at the joint's neutral angle (found at
/// calibration: the horn mounted, or `center_us` adjusted, so that u = 0 stands), its slope, and
/// the servo's pulse limits (its datasheet's travel).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pulse {
    /// Pulse width at the joint's neutral angle, microseconds.
    pub center_us: f32,
    /// Pulse change per radian of the servo's positive turn (negative: the servo turns the
    /// other way for a longer pulse), microseconds per radian.
    pub us_per_rad: f32,
    /// The servo's shortest and longest pulse, microseconds: never written outside.
    pub min_us: u16,
    pub max_us: u16,
}

/// A servo's whole map: joint calibration and pulse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Servo {
    pub joint: Joint,
    pub pulse: Pulse,
}

impl Servo {
    /// The pulse width for a normalized target, microseconds: the servo turns by `direction ×
    /// (angle − neutral_rad)` from where it stands at u = 0, clamped to its limits. A target
    /// outside [-1, 1] never gets here (the decoder refuses it); it would be clamped too.
    pub fn pulse_us(&self, u: f32) -> u16 {
        let turn = f32::from(self.joint.direction) * (self.joint.angle(u) - self.joint.neutral_rad);
        let us = self.pulse.center_us + turn * self.pulse.us_per_rad;
        let (lo, hi) = (f32::from(self.pulse.min_us), f32::from(self.pulse.max_us));
        // `as` saturates (and maps NaN to 0, which the clamp below lifts to the minimum).
        let us = if us.is_nan() { self.pulse.center_us } else { us };
        (us.clamp(lo, hi) + 0.5) as u16
    }

    /// The normalized position for a servo turn read back as a pulse-equivalent width (a servo
    /// with a feedback line), the inverse of [`Servo::pulse_us`] within the limits.
    pub fn normalized_from_pulse(&self, us: f32) -> f32 {
        let turn = (us - self.pulse.center_us) / self.pulse.us_per_rad;
        self.joint.normalized(self.joint.neutral_rad + f32::from(self.joint.direction) * turn)
    }
}

#[cfg(test)]
mod tests {
    //! Named after the rule of PROTOCOL.md ("Servo command") each checks.
    use super::*;

    fn servo(direction: i8, trim_rad: f32) -> Servo {
        Servo {
            joint: Joint { neutral_rad: -0.9, half_range_rad: 0.7, direction, trim_rad },
            // A D85MG: 870-2320 µs over 202°.
            pulse: Pulse { center_us: 1595.0, us_per_rad: 1450.0 / 202f32.to_radians(), min_us: 870, max_us: 2320 },
        }
    }

    #[test]
    fn calibration_u_0_is_the_standing_pose_and_its_pulse_the_servos_centre() {
        for direction in [1, -1] {
            let s = servo(direction, 0.0);
            assert_eq!(s.joint.angle(0.0), -0.9);
            assert_eq!(s.pulse_us(0.0), 1595);
        }
    }

    #[test]
    fn calibration_angle_is_neutral_plus_direction_times_half_range_times_u_plus_trim() {
        let s = servo(-1, 0.05);
        for u in [-1.0f32, -0.5, 0.0, 0.25, 1.0] {
            assert_eq!(s.joint.angle(u), -0.9 + -0.7 * u + 0.05);
            assert!((s.joint.normalized(s.joint.angle(u)) - u).abs() < 1e-6);
        }
    }

    #[test]
    fn calibration_pulse_moves_by_half_range_per_unit_of_u_whatever_the_mounting() {
        let (a, b) = (servo(1, 0.0), servo(-1, 0.0));
        // 0.7 rad × 410.9 µs/rad ≈ 288 µs either side of the centre, the same way for a mirrored
        // servo (its mounting turns the joint the other way).
        for s in [a, b] {
            assert_eq!(s.pulse_us(1.0), 1883);
            assert_eq!(s.pulse_us(-1.0), 1307);
            assert!((s.normalized_from_pulse(f32::from(s.pulse_us(0.5))) - 0.5).abs() < 0.01);
        }
        // A trim moves the pulse the joint's way: a mirrored servo turns the other way for it.
        assert!(servo(1, 0.1).pulse_us(0.0) > 1595 && servo(-1, 0.1).pulse_us(0.0) < 1595);
    }

    #[test]
    fn calibration_a_pulse_never_leaves_the_servos_limits() {
        let mut s = servo(1, 0.0);
        s.pulse.us_per_rad = 5000.0;
        assert_eq!((s.pulse_us(1.0), s.pulse_us(-1.0)), (2320, 870));
        assert_eq!(s.pulse_us(f32::NAN), 1595);
        assert_eq!(s.pulse_us(f32::INFINITY), 2320);
    }
}
