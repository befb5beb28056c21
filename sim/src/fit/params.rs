//! The twin's parameters `quaid fit` fits: where each lives in the configuration, how the
//! optimiser's coordinate maps to it, and how close a fit must pin it to call it identifiable.

use crate::{RobotModel, TwinConfig};

/// How an optimiser coordinate `x` (0 = nominal) maps to a value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Map {
    /// value = nominal · exp(spread · x): positive, relative.
    Scale { spread: f64 },
    /// value = max(min, nominal + spread · x): absolute (a latency, an offset).
    Offset { spread: f64, min: f64 },
}

/// One fitted parameter.
#[derive(Clone, Copy, Debug)]
pub struct Param {
    pub name: &'static str,
    pub unit: &'static str,
    /// The configuration key it is written to.
    pub key: &'static str,
    pub map: Map,
    /// Identifiable when the fit pins it this closely (two standard errors): relative for a
    /// scale, absolute (in the unit) for an offset.
    pub resolution: f64,
    get: fn(&TwinConfig, &RobotModel) -> f64,
    set: fn(&mut TwinConfig, &mut RobotModel, f64),
}

fn speed_s_per_60(rad_s: f64) -> f32 {
    (std::f64::consts::FRAC_PI_3 / rad_s) as f32
}

/// Every parameter, in the optimiser's order. Command latency and the servo's dead time are one
/// delay in the twin (a command's arrival to the servo acting on it): `latency`.
pub const PARAMS: [Param; 10] = [
    Param {
        name: "stall torque",
        unit: "N·m",
        key: "robot: servo.stall_torque_nm",
        map: Map::Scale { spread: 0.3 },
        resolution: 0.10,
        get: |_, m| m.config.servo.stall_torque_nm.into(),
        set: |_, m, v| m.config.servo.stall_torque_nm = v as f32,
    },
    Param {
        name: "no-load speed",
        unit: "rad/s",
        key: "robot: servo.rated_speed_s_per_60deg",
        map: Map::Scale { spread: 0.3 },
        resolution: 0.10,
        get: |_, m| m.config.servo.rated_speed_rad_s().into(),
        set: |_, m, v| m.config.servo.rated_speed_s_per_60deg = speed_s_per_60(v),
    },
    Param {
        name: "loop gain",
        unit: "N·m/rad",
        key: "robot: servo.position_gain_nm_per_rad",
        map: Map::Scale { spread: 0.5 },
        resolution: 0.10,
        get: |_, m| m.config.servo.position_gain_nm_per_rad.into(),
        set: |_, m, v| m.config.servo.position_gain_nm_per_rad = v as f32,
    },
    Param {
        name: "latency",
        unit: "s",
        key: "twin: servo_link.latency_s",
        map: Map::Offset { spread: 0.02, min: 0.0 },
        resolution: 0.005,
        get: |c, _| c.servo_link.latency_s.into(),
        set: |c, _, v| c.servo_link.latency_s = v as f32,
    },
    Param {
        name: "gear friction",
        unit: "N·m",
        key: "robot: servo.friction_nm",
        map: Map::Scale { spread: 0.7 },
        resolution: 0.10,
        get: |_, m| m.config.servo.friction_nm.into(),
        set: |_, m, v| m.config.servo.friction_nm = v as f32,
    },
    Param {
        name: "dead band",
        unit: "rad",
        key: "robot: servo.deadband_rad",
        map: Map::Scale { spread: 0.7 },
        resolution: 0.10,
        get: |_, m| m.config.servo.deadband_rad.into(),
        set: |_, m, v| m.config.servo.deadband_rad = v as f32,
    },
    Param {
        name: "supply resistance",
        unit: "Ω",
        key: "robot: supply.resistance_ohm",
        map: Map::Scale { spread: 0.7 },
        resolution: 0.10,
        get: |_, m| m.config.supply.map_or(f64::NAN, |s| s.resistance_ohm.into()),
        set: |_, m, v| {
            if let Some(s) = &mut m.config.supply {
                s.resistance_ohm = v as f32;
            }
        },
    },
    Param {
        name: "body mass",
        unit: "kg",
        key: "URDF: the body link's <mass>",
        map: Map::Scale { spread: 0.3 },
        resolution: 0.10,
        get: |_, m| m.body_inertial().0,
        set: |_, m, v| {
            let com = m.body_inertial().1;
            *m = m.with_body_inertial(v, com);
        },
    },
    Param {
        name: "centre of mass, forward",
        unit: "m",
        key: "URDF: the body link's <inertial><origin> x",
        map: Map::Offset { spread: 0.01, min: f64::NEG_INFINITY },
        resolution: 0.005,
        get: |_, m| m.body_inertial().1[0],
        set: |_, m, v| {
            let (mass, [_, y, z]) = m.body_inertial();
            *m = m.with_body_inertial(mass, [v, y, z]);
        },
    },
    Param {
        name: "foot friction",
        unit: "",
        key: "twin: physics.ground_friction",
        map: Map::Scale { spread: 0.3 },
        resolution: 0.10,
        get: |c, _| c.physics.ground_friction.into(),
        set: |c, _, v| c.physics.ground_friction = v as f32,
    },
];

/// Parameters that trade along one valley while the body's mass is fitted: a servo's current is
/// its torque over its stall torque, so a robot with all four scaled alike sags, draws current
/// and accelerates alike, only its legs' own (unscaled) mass telling them apart. Measured on
/// drawn perturbations (README, "Bringing up your robot"): body mass came back −13 % and −15 %
/// with standard errors of 0.4–0.7 %; with the robot weighed, the other three within 5.5 %. While
/// body mass is fitted none of them is called identifiable.
pub const FORCE_SCALE: [&str; 4] = ["body mass", "stall torque", "loop gain", "gear friction"];

impl Param {
    pub fn get(&self, config: &TwinConfig, model: &RobotModel) -> f64 {
        (self.get)(config, model)
    }

    pub fn set(&self, config: &mut TwinConfig, model: &mut RobotModel, value: f64) {
        (self.set)(config, model, value)
    }

    /// The value at optimiser coordinate `x` around `nominal`.
    pub fn value(&self, nominal: f64, x: f64) -> f64 {
        match self.map {
            Map::Scale { spread } => nominal * (spread * x).exp(),
            Map::Offset { spread, min } => (nominal + spread * x).max(min),
        }
    }

    /// The coordinate of `value` (the inverse of [`Param::value`] where it is not clamped).
    pub fn coordinate(&self, nominal: f64, value: f64) -> f64 {
        match self.map {
            Map::Scale { spread } => (value / nominal).ln() / spread,
            Map::Offset { spread, .. } => (value - nominal) / spread,
        }
    }

    /// One standard error in `x` as one in the parameter's terms (relative for a scale,
    /// absolute for an offset), the thing `resolution` is compared with.
    pub fn error_of(&self, sigma_x: f64) -> f64 {
        match self.map {
            Map::Scale { spread } => (spread * sigma_x).exp() - 1.0,
            Map::Offset { spread, .. } => spread * sigma_x,
        }
    }

    /// Whether the robot has the part (no supply section: no supply resistance).
    pub fn applies(&self, config: &TwinConfig, model: &RobotModel) -> bool {
        let v = self.get(config, model);
        v.is_finite() && (matches!(self.map, Map::Offset { .. }) || v > 0.0)
    }
}
