//! A reference gait from the legs' kinematics: foot trajectories in each leg's sagittal plane,
//! turned into the eight normalized servo targets by inverse kinematics and the calibration.
//!
//! It is what the twin's scripted walker and the learner's gait-prior mode (a policy that adds a
//! bounded residual to this gait and modulates its stride per side, PMTG-style) both use, so it
//! lives with the robot's contract: it needs the calibration and the leg lengths, nothing else.
//!
//! Conventions (the URDF's): x forward, z up, a hip or knee angle of zero points the link
//! straight down, a positive angle turns it about +y (the foot moves backwards). The foot centre
//! of a leg with hip angle h and knee angle k is, from the hip axis,
//! `x = −L1·sin h − L2·sin(h + k)`, `z = −L1·cos h − L2·cos(h + k)`.

use serde::{Deserialize, Serialize};

use crate::{NUM_SERVOS, RobotConfig, RobotError};

/// Sagittal leg geometry, metres: hip axis → knee axis → foot centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegGeometry {
    pub thigh_m: f64,
    pub shank_m: f64,
}

/// Which legs swing together.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitPattern {
    /// Diagonal pairs (fl + rr, fr + rl) half a cycle apart.
    Trot,
    /// One leg at a time, a quarter cycle apart (fl, rr, fr, rl): three feet always down.
    Crawl,
}

/// The reference gait's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitParams {
    pub pattern: GaitPattern,
    /// Cycles per second.
    pub frequency_hz: f64,
    /// How far a foot travels backwards while it is down, metres (at stride scale 1).
    /// Absent: from the legs and the servo ([`GaitParams::for_robot`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stride_m: Option<f64>,
    /// How high a foot lifts in its swing, metres. Absent: from the legs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_m: Option<f64>,
    /// Fraction of the cycle a foot is on the ground.
    pub duty: f64,
    /// Hip axis above the foot centre while a foot is down, metres; 0: the standing pose's.
    /// A crouch costs the knees less torque than the standing pose. Absent: from the legs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
}

/// The lengths a gait takes from a robot's legs where its configuration leaves them out, as
/// fractions of the reach L = thigh + shank (the shipped robot's at L = 0.16 m): the hip 5/8 L
/// above the foot (0.100 m), a stride of 5/8 L (0.100 m, before the servo's speed limits it) and
/// a lift of 3/16 L (0.030 m). The same
/// proportions on longer or shorter legs bend the knees alike.
pub const DERIVED_HEIGHT_OF_REACH: f64 = 0.625;
pub const DERIVED_STRIDE_OF_REACH: f64 = 0.625;
pub const DERIVED_LIFT_OF_REACH: f64 = 0.1875;

impl GaitParams {
    /// Checks the values; the error names the field under `section`.
    pub fn validate(&self, section: &str) -> Result<(), RobotError> {
        let check = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(RobotError::OutOfRange { field: format!("{section}.{name}"), value: v.to_string(), expected: format!("in [{lo}, {hi}]") })
            }
        };
        check("frequency_hz", self.frequency_hz, 0.0, 10.0)?;
        for (name, v, hi) in [("stride_m", self.stride_m, 0.3), ("lift_m", self.lift_m, 0.1), ("height_m", self.height_m, 2.0)] {
            if let Some(v) = v {
                check(name, v, 0.0, hi)?;
            }
        }
        check("duty", self.duty, 0.05, 0.95)
    }

    /// These parameters with every length left out taken from `robot`'s legs, in whole
    /// millimetres ([`DERIVED_HEIGHT_OF_REACH`] and the others), the stride then shortened
    /// millimetre by millimetre until no joint has to turn faster than the servo's rated no-load
    /// speed at the gait's frequency ([`Gait::peak_joint_speed`]: the shipped robot's 1.5 Hz trot
    /// at 0.100 m needs 7.50 of its 7.48 rad/s, at 0.099 m 7.42). Lengths given stay as they are.
    pub fn for_robot(&self, robot: &RobotConfig) -> Result<Self, RobotError> {
        let legs = legs_of(robot)?;
        let reach_mm = |fraction: f64| (fraction * (legs.thigh_m + legs.shank_m) * 1000.0).round();
        let mut p = self.clone();
        p.height_m.get_or_insert(reach_mm(DERIVED_HEIGHT_OF_REACH) / 1000.0);
        p.lift_m.get_or_insert(reach_mm(DERIVED_LIFT_OF_REACH) / 1000.0);
        if p.stride_m.is_none() {
            let rated = f64::from(robot.servo.rated_speed_rad_s());
            let mut stride_mm = reach_mm(DERIVED_STRIDE_OF_REACH);
            loop {
                p.stride_m = Some(stride_mm / 1000.0);
                let peak = Gait::resolved(p.clone(), legs, robot).peak_joint_speed();
                if peak <= rated {
                    break;
                }
                if stride_mm <= 0.0 {
                    return Err(RobotError::Invalid(format!(
                        "a {} Hz gait lifting its feet {:.3} m asks {peak:.2} rad/s of the servos (rated {rated:.2} rad/s) even without a stride: lower gait.frequency_hz or gait.lift_m",
                        p.frequency_hz,
                        p.lift_m.unwrap_or(0.0)
                    )));
                }
                stride_mm -= 1.0;
            }
        }
        p.validate("gait")?;
        Ok(p)
    }
}

fn legs_of(robot: &RobotConfig) -> Result<LegGeometry, RobotError> {
    robot.legs.ok_or_else(|| RobotError::Invalid(format!("robot `{}` has no [legs] section (thigh_m, shank_m): the gait needs the leg lengths", robot.name)))
}

/// The gait for one robot: its geometry, calibration and neutral foot positions.
#[derive(Clone, Debug)]
pub struct Gait {
    /// Every length set ([`GaitParams::for_robot`]).
    pub params: GaitParams,
    stride_m: f64,
    lift_m: f64,
    legs: LegGeometry,
    robot: RobotConfig,
    /// Neutral (standing) foot centre per leg, (x, z) from the hip axis.
    neutral: [(f64, f64); 4],
}

/// Whether a leg is on the left (fl, rl) or the right (fr, rr).
pub const LEFT: [bool; 4] = [true, false, true, false];

impl Gait {
    /// The gait for `robot` (which must have a `[legs]` section); lengths `params` leaves out
    /// follow from the legs ([`GaitParams::for_robot`]).
    pub fn new(params: GaitParams, robot: &RobotConfig) -> Result<Self, RobotError> {
        params.validate("gait")?;
        let params = params.for_robot(robot)?;
        Ok(Self::resolved(params, legs_of(robot)?, robot))
    }

    /// The gait of `params` with every length set.
    fn resolved(params: GaitParams, legs: LegGeometry, robot: &RobotConfig) -> Self {
        let (stride_m, lift_m, height_m) = (params.stride_m.unwrap_or(0.0), params.lift_m.unwrap_or(0.0), params.height_m.unwrap_or(0.0));
        let neutral = std::array::from_fn(|leg| {
            let (h, k) = (robot.joints[2 * leg].to_angle(0.0), robot.joints[2 * leg + 1].to_angle(0.0));
            let (x, z) = forward_kinematics(&legs, f64::from(h), f64::from(k));
            (x, if height_m > 0.0 { -height_m } else { z })
        });
        Self { params, stride_m, lift_m, legs, robot: robot.clone(), neutral }
    }

    /// The fastest any joint turns over a cycle at stride scale 1, rad/s: the feet's
    /// trajectories through the inverse kinematics, 400 samples a cycle.
    pub fn peak_joint_speed(&self) -> f64 {
        const SAMPLES: usize = 400;
        let angles = |leg: usize, i: usize| {
            let (x, z) = self.foot(leg, i as f64 / SAMPLES as f64, 1.0);
            inverse_kinematics(&self.legs, x, z)
        };
        let mut peak: f64 = 0.0;
        for leg in 0..4 {
            for i in 0..SAMPLES {
                let ((h0, k0), (h1, k1)) = (angles(leg, i), angles(leg, i + 1));
                peak = peak.max((h1 - h0).abs().max((k1 - k0).abs()) * SAMPLES as f64 * self.params.frequency_hz);
            }
        }
        peak
    }

    /// Cycle offset of each leg (fl, fr, rl, rr).
    pub fn offsets(&self) -> [f64; 4] {
        match self.params.pattern {
            GaitPattern::Trot => [0.0, 0.5, 0.5, 0.0],
            GaitPattern::Crawl => [0.0, 0.5, 0.75, 0.25],
        }
    }

    /// Foot centre (x, z) from the hip of `leg` at gait phase `phase` (cycles; any real number)
    /// with its stride scaled by `stride_scale` (negative: that leg walks backwards).
    pub fn foot(&self, leg: usize, phase: f64, stride_scale: f64) -> (f64, f64) {
        let duty = self.params.duty;
        let (x0, z0) = self.neutral[leg];
        let s = self.stride_m * stride_scale;
        let c = (phase + self.offsets()[leg]).rem_euclid(1.0);
        if c < duty {
            // Stance: the foot slides back from +s/2 to −s/2 on the ground.
            (x0 + s * (0.5 - c / duty), z0)
        } else {
            // Swing: forward again along a smooth arc.
            let q = (c - duty) / (1.0 - duty);
            let blend = 0.5 - 0.5 * (std::f64::consts::PI * q).cos();
            (x0 + s * (blend - 0.5), z0 + self.lift_m * (std::f64::consts::PI * q).sin())
        }
    }

    /// Normalized targets for the eight servos at gait phase `phase`, the left and right sides'
    /// strides scaled by `stride_scale` (1 = the gait's stride; a smaller left stride turns left).
    pub fn targets(&self, phase: f64, stride_scale: [f64; 2]) -> [f32; NUM_SERVOS] {
        let mut out = [0.0f32; NUM_SERVOS];
        for leg in 0..4 {
            let scale = if LEFT[leg] { stride_scale[0] } else { stride_scale[1] };
            let (x, z) = self.foot(leg, phase, scale);
            let (h, k) = inverse_kinematics(&self.legs, x, z);
            out[2 * leg] = self.robot.joints[2 * leg].to_normalized(h as f32).clamp(-1.0, 1.0);
            out[2 * leg + 1] = self.robot.joints[2 * leg + 1].to_normalized(k as f32).clamp(-1.0, 1.0);
        }
        out
    }
}

/// Foot centre (x, z) from the hip for hip angle `hip` and knee angle `knee`, radians.
pub fn forward_kinematics(legs: &LegGeometry, hip: f64, knee: f64) -> (f64, f64) {
    (-legs.thigh_m * hip.sin() - legs.shank_m * (hip + knee).sin(), -legs.thigh_m * hip.cos() - legs.shank_m * (hip + knee).cos())
}

/// Hip and knee angles (knee bent forwards, k ≥ 0) that put the foot centre at (x, z); a point
/// out of reach is pulled onto the reachable annulus along its direction.
pub fn inverse_kinematics(legs: &LegGeometry, x: f64, z: f64) -> (f64, f64) {
    let (l1, l2) = (legs.thigh_m, legs.shank_m);
    let d = x.hypot(z).clamp((l1 - l2).abs() + 1e-6, l1 + l2 - 1e-6);
    let knee = ((d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0).acos();
    let alpha = (-x).atan2(-z);
    let beta = (l2 * knee.sin()).atan2(l1 + l2 * knee.cos());
    (alpha - beta, knee)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gait(pattern: GaitPattern) -> Gait {
        let params = GaitParams { pattern, frequency_hz: 1.5, stride_m: Some(0.1), lift_m: Some(0.03), duty: 0.5, height_m: Some(0.0) };
        Gait::new(params, &RobotConfig::builtin()).unwrap()
    }

    #[test]
    fn inverse_kinematics_inverts_forward_kinematics() {
        let legs = LegGeometry { thigh_m: 0.075, shank_m: 0.085 };
        for (h, k) in [(-0.6, 1.2), (0.0, 0.3), (-1.0, 2.0), (0.4, 0.9)] {
            let (x, z) = forward_kinematics(&legs, h, k);
            let (h2, k2) = inverse_kinematics(&legs, x, z);
            assert!((h - h2).abs() < 1e-9 && (k - k2).abs() < 1e-9, "({h}, {k}) → ({h2}, {k2})");
        }
    }

    #[test]
    fn a_zero_stride_stands_and_the_feet_follow_the_cycle() {
        let g = gait(GaitPattern::Trot);
        // Zero stride, at a phase where every foot is down: the standing pose (u = 0).
        for leg in 0..4 {
            let (x, z) = g.foot(leg, 0.0, 0.0);
            let (x0, z0) = g.neutral[leg];
            assert!((x - x0).abs() < 1e-12 && (z - z0).abs() < 1e-12 || z > z0);
        }
        let stand = g.targets(0.25, [0.0, 0.0]);
        for (i, u) in stand.iter().enumerate() {
            // Legs in stance sit at the neutral pose; legs in swing are lifted.
            if [0, 1, 6, 7].contains(&i) {
                assert!(u.abs() < 1e-4, "servo {i}: {u}");
            }
        }
        // In stance the foot moves backwards; diagonal pairs are in step, the others opposite.
        let (a, _) = g.foot(0, 0.1, 1.0);
        let (b, _) = g.foot(0, 0.2, 1.0);
        assert!(b < a);
        assert_eq!(g.foot(0, 0.3, 1.0), g.foot(3, 0.3, 1.0));
        assert!(g.foot(1, 0.3, 1.0).1 > g.foot(0, 0.3, 1.0).1, "fr swings while fl stands");
        // A crawl keeps three feet down.
        let c = gait(GaitPattern::Crawl);
        let c = Gait::new(GaitParams { duty: 0.75, ..c.params.clone() }, &RobotConfig::builtin()).unwrap();
        for k in 0..40 {
            let phase = k as f64 / 40.0;
            let down = (0..4).filter(|&leg| (c.foot(leg, phase, 1.0).1 - c.neutral[leg].1).abs() < 1e-12).count();
            assert!(down >= 3, "phase {phase}: {down} feet down");
        }
    }

    #[test]
    fn a_robot_without_legs_is_refused_by_name() {
        let mut robot = RobotConfig::builtin();
        robot.legs = None;
        let params = gait(GaitPattern::Trot).params;
        let err = Gait::new(params, &robot).unwrap_err().to_string();
        assert!(err.contains("[legs]"), "{err}");
    }

    #[test]
    fn lengths_left_out_follow_from_the_legs_within_the_servos_speed() {
        let bare = GaitParams { pattern: GaitPattern::Trot, frequency_hz: 1.5, stride_m: None, lift_m: None, duty: 0.5, height_m: None };
        // The default robot (quaid-lite, L = 0.14 m).
        let p = bare.for_robot(&RobotConfig::builtin()).unwrap();
        assert_eq!((p.stride_m, p.lift_m, p.height_m), (Some(0.087), Some(0.026), Some(0.088)));
        let robot = RobotConfig::from_toml_str(crate::QUAID_ROBOT_CONFIG, "<quaid>").unwrap();
        // The shipped robot's hand-set height and lift, exactly; its hand-set 0.100 m stride
        // asked 7.50 rad/s of the servo's 7.48: one millimetre less.
        let p = bare.for_robot(&robot).unwrap();
        assert_eq!((p.stride_m, p.lift_m, p.height_m), (Some(0.099), Some(0.03), Some(0.1)));
        let rated = f64::from(robot.servo.rated_speed_rad_s());
        let peak = Gait::new(bare.clone(), &robot).unwrap().peak_joint_speed();
        assert!(peak <= rated && peak > 0.9 * rated, "{peak} rad/s of {rated}");
        // A faster gait: the stride shortens until the servos keep up; given lengths stay.
        let fast = GaitParams { frequency_hz: 2.0, ..bare.clone() }.for_robot(&robot).unwrap();
        let stride = fast.stride_m.unwrap();
        assert!(stride < 0.09 && stride > 0.02, "{stride} m");
        assert!(Gait::new(fast, &robot).unwrap().peak_joint_speed() <= rated);
        let given = GaitParams { frequency_hz: 2.0, stride_m: Some(0.1), ..bare.clone() }.for_robot(&robot).unwrap();
        assert_eq!(given.stride_m, Some(0.1));
        // One the servos cannot follow at all is refused, saying what to change.
        let err = GaitParams { frequency_hz: 4.0, ..bare.clone() }.for_robot(&robot).unwrap_err().to_string();
        assert!(err.contains("gait.frequency_hz") && err.contains("rated 7.48"), "{err}");
        // Longer legs: proportionally more of everything.
        let mut long = robot.clone();
        long.legs = Some(LegGeometry { thigh_m: 0.1, shank_m: 0.13 });
        let p = GaitParams { frequency_hz: 1.0, ..bare }.for_robot(&long).unwrap();
        assert_eq!((p.stride_m, p.lift_m, p.height_m), (Some(0.144), Some(0.043), Some(0.144)));
    }
}
