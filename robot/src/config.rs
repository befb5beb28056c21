//! Robot configuration: which URDF, how each servo is calibrated, and the servo's physics.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{LEG_NAMES, NUM_SERVOS, RobotError};

/// A robot: its URDF, the servo it uses and the calibration of each of its eight servos.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Human-readable robot name.
    pub name: String,
    /// Path to the URDF, relative to the configuration file (ignored for the embedded default,
    /// which uses the embedded URDF).
    pub urdf: String,
    /// Name of the URDF link that is the body (the motion-capture rigid body is attached to it).
    pub body_link: String,
    /// The servo model shared by all joints.
    pub servo: ServoSpec,
    /// One calibration per servo, in command order: fl hip, fl knee, fr hip, ..., rr knee.
    pub joints: Vec<JointCalibration>,
    /// Sagittal leg lengths, for the reference gait's inverse kinematics (the twin checks them
    /// against the URDF). Optional: a robot without them cannot use the gait.
    #[serde(default)]
    pub legs: Option<crate::LegGeometry>,
    /// The one supply all eight servos share (used by the `dc_motor` envelope, which needs it).
    #[serde(default)]
    pub supply: Option<SupplySpec>,
    /// What the robot weighs, part by part, with each part's source; where given, the twin
    /// checks the URDF's link masses against it.
    #[serde(default)]
    pub mass_budget: Vec<MassPart>,
}

/// How the servo's torque is bounded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Envelope {
    /// Full stall torque at any speed up to the rated no-load speed (τs·ω0 = 2.57 W for a
    /// D85MG, four times what its motor can give); an ideal supply. The shipped policies were
    /// trained on it, so it stays the default until they are retrained.
    #[default]
    Rectangular,
    /// A DC motor behind the position loop: driving, τ ≤ τs·(1 − ω/ω0); braking, τ ≤ τs; τs and
    /// ω0 in proportion to the shared supply's voltage, which sags under the servos' current.
    DcMotor,
}

/// The one supply all servos share: a regulator whose output sags with the summed current and
/// folds back above its current limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplySpec {
    /// Output at no load, volts.
    pub voltage_v: f32,
    /// Output resistance (regulator droop, leads, connectors), ohms.
    pub resistance_ohm: f32,
    /// Above this summed current the output folds back (holding the current there), amperes.
    pub current_limit_a: f32,
}

impl SupplySpec {
    /// The output voltage while the servos draw `current_a` in all.
    pub fn voltage_at(&self, current_a: f32) -> f32 {
        let v = self.voltage_v - self.resistance_ohm * current_a.min(self.current_limit_a);
        // Beyond the limit the loads (whose current is in proportion to the voltage) are held
        // at it: the voltage falls by the same factor.
        let fold = if current_a > self.current_limit_a { self.current_limit_a / current_a } else { 1.0 };
        (v * fold).max(0.0)
    }
}

/// One part of the mass budget: `grams` on each of `links` (a servo on each thigh, say).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassPart {
    pub part: String,
    pub links: Vec<String>,
    /// Mass on each link named, grams.
    pub grams: f32,
    /// Where the figure comes from: "datasheet: ...", "measured: ..." or "estimate: ...".
    pub source: String,
}

/// A hobby servo's physics, from its datasheet where the datasheet says, estimated where not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSpec {
    /// Model name, for reports.
    pub model: String,
    /// Supply voltage the figures below hold at, volts.
    pub supply_voltage_v: f32,
    /// Rated no-load speed: seconds per 60 degrees of travel.
    pub rated_speed_s_per_60deg: f32,
    /// Stall torque, N·m.
    pub stall_torque_nm: f32,
    /// Dead band: a new target closer than this to the current one is ignored, radians.
    pub deadband_rad: f32,
    /// Command resolution (the pulse-width step the servo resolves), radians.
    pub command_resolution_rad: f32,
    /// Position readback resolution (the feedback potentiometer's ADC step), radians.
    pub readback_resolution_rad: f32,
    /// Position-loop gain: torque per radian of error before the stall-torque limit, N·m/rad.
    pub position_gain_nm_per_rad: f32,
    /// Velocity damping of the position loop, N·m·s/rad.
    pub damping_nm_s_per_rad: f32,
    /// Reflected rotor inertia seen at the output shaft, kg·m².
    pub armature_kg_m2: f32,
    /// Dry friction of the gear train at the output shaft, N·m.
    pub friction_nm: f32,
    /// Current drawn while holding without load, amperes.
    pub idle_current_a: f32,
    /// Current drawn at stall torque, amperes.
    pub stall_current_a: f32,
    /// How the torque is bounded: "rectangular" (the default) or "dc_motor".
    #[serde(default)]
    pub envelope: Envelope,
}

impl ServoSpec {
    /// Rated no-load speed in rad/s.
    pub fn rated_speed_rad_s(&self) -> f32 {
        60f32.to_radians() / self.rated_speed_s_per_60deg
    }
}

/// How one servo maps the normalized command u ∈ [-1, 1] to its URDF joint angle q:
/// `q = neutral_rad + direction * half_range_rad * u + trim_rad`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointCalibration {
    /// URDF joint name.
    pub name: String,
    /// Joint angle at u = 0 (the neutral, standing pose), radians.
    pub neutral_rad: f32,
    /// Joint travel either side of neutral at |u| = 1, radians.
    pub half_range_rad: f32,
    /// +1, or -1 where the servo is mounted mirrored so that its positive turn is the joint's
    /// negative one.
    pub direction: i8,
    /// Horn/spline misalignment measured at calibration, added to every angle, radians.
    #[serde(default)]
    pub trim_rad: f32,
}

impl JointCalibration {
    /// Joint angle for a normalized command (clamped to [-1, 1]).
    pub fn to_angle(&self, u: f32) -> f32 {
        self.neutral_rad + f32::from(self.direction) * self.half_range_rad * u.clamp(-1.0, 1.0) + self.trim_rad
    }

    /// Normalized command for a joint angle (not clamped: a reading may lie outside [-1, 1]).
    pub fn to_normalized(&self, q: f32) -> f32 {
        (q - self.trim_rad - self.neutral_rad) / (f32::from(self.direction) * self.half_range_rad)
    }

    /// The angles reached at u = -1 and u = +1, in increasing order.
    pub fn angle_range(&self) -> (f32, f32) {
        let (a, b) = (self.to_angle(-1.0), self.to_angle(1.0));
        (a.min(b), a.max(b))
    }
}

impl RobotConfig {
    /// The embedded default robot (quaid-lite: Hitec D85MG servos as DC motors).
    pub fn builtin() -> Self {
        Self::from_toml_str(crate::DEFAULT_ROBOT_CONFIG, "<builtin robot>")
            .unwrap_or_else(|e| panic!("the embedded robot configuration is invalid: {e}"))
    }

    /// Parses and validates a configuration; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let config: Self = toml::from_str(text)
            .map_err(|e| RobotError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            what: "robot configuration",
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every value against its physical range; the error names the field.
    pub fn validate(&self) -> Result<(), RobotError> {
        let s = &self.servo;
        let positive = [
            ("servo.supply_voltage_v", s.supply_voltage_v),
            ("servo.rated_speed_s_per_60deg", s.rated_speed_s_per_60deg),
            ("servo.stall_torque_nm", s.stall_torque_nm),
            ("servo.position_gain_nm_per_rad", s.position_gain_nm_per_rad),
            ("servo.stall_current_a", s.stall_current_a),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(out_of_range(field, value, "a finite number > 0"));
            }
        }
        let non_negative = [
            ("servo.deadband_rad", s.deadband_rad),
            ("servo.command_resolution_rad", s.command_resolution_rad),
            ("servo.readback_resolution_rad", s.readback_resolution_rad),
            ("servo.damping_nm_s_per_rad", s.damping_nm_s_per_rad),
            ("servo.armature_kg_m2", s.armature_kg_m2),
            ("servo.friction_nm", s.friction_nm),
            ("servo.idle_current_a", s.idle_current_a),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(out_of_range(field, value, "a finite number >= 0"));
            }
        }
        if s.idle_current_a > s.stall_current_a {
            return Err(out_of_range(
                "servo.idle_current_a",
                s.idle_current_a,
                "at most servo.stall_current_a",
            ));
        }
        if s.envelope == Envelope::DcMotor && self.supply.is_none() {
            return Err(RobotError::Invalid("servo.envelope = \"dc_motor\" needs a [supply] section (voltage_v, resistance_ohm, current_limit_a)".into()));
        }
        if let Some(p) = &self.supply {
            for (field, value) in [("supply.voltage_v", p.voltage_v), ("supply.resistance_ohm", p.resistance_ohm), ("supply.current_limit_a", p.current_limit_a)] {
                let ok = value.is_finite() && if field == "supply.resistance_ohm" { value >= 0.0 } else { value > 0.0 };
                if !ok {
                    return Err(out_of_range(field, value, if field == "supply.resistance_ohm" { "a finite number >= 0" } else { "a finite number > 0" }));
                }
            }
        }
        for (i, m) in self.mass_budget.iter().enumerate() {
            if !(m.grams.is_finite() && m.grams > 0.0) {
                return Err(out_of_range(&format!("mass_budget[{i}] ({}).grams", m.part), m.grams, "a finite number > 0"));
            }
            if m.links.is_empty() {
                return Err(RobotError::Invalid(format!("mass_budget[{i}] ({}) names no links", m.part)));
            }
            if !["datasheet", "measured", "estimate"].iter().any(|k| m.source.starts_with(k)) {
                return Err(RobotError::OutOfRange {
                    field: format!("mass_budget[{i}] ({}).source", m.part),
                    value: format!("{:?}", m.source),
                    expected: "\"datasheet: ...\", \"measured: ...\" or \"estimate: ...\"".into(),
                });
            }
        }
        if self.joints.len() != NUM_SERVOS {
            return Err(RobotError::Invalid(format!(
                "`joints` lists {} servos; the protocol carries exactly {NUM_SERVOS} (hip and knee of {})",
                self.joints.len(),
                LEG_NAMES.join(", ")
            )));
        }
        for (i, j) in self.joints.iter().enumerate() {
            let field = |f: &str| format!("joints[{i}] ({}).{f}", j.name);
            if j.direction != 1 && j.direction != -1 {
                return Err(RobotError::OutOfRange {
                    field: field("direction"),
                    value: j.direction.to_string(),
                    expected: "+1 or -1".into(),
                });
            }
            if !(j.half_range_rad.is_finite() && j.half_range_rad > 0.0 && j.half_range_rad <= std::f32::consts::PI) {
                return Err(out_of_range(&field("half_range_rad"), j.half_range_rad, "in (0, π]"));
            }
            for (f, v) in [("neutral_rad", j.neutral_rad), ("trim_rad", j.trim_rad)] {
                if !(v.is_finite() && v.abs() <= std::f32::consts::PI) {
                    return Err(out_of_range(&field(f), v, "in [-π, π]"));
                }
            }
            if let Some(k) = self.joints[..i].iter().position(|o| o.name == j.name) {
                return Err(RobotError::Invalid(format!(
                    "joint `{}` is listed twice (joints[{k}] and joints[{i}])",
                    j.name
                )));
            }
        }
        if let Some(l) = &self.legs {
            for (field, v) in [("legs.thigh_m", l.thigh_m), ("legs.shank_m", l.shank_m)] {
                if !(v.is_finite() && v > 0.0 && v < 2.0) {
                    return Err(out_of_range(field, v as f32, "in (0, 2) m"));
                }
            }
        }
        Ok(())
    }

    /// The mass budget's total per link, grams, in the order links first appear in it.
    pub fn budget_by_link(&self) -> Vec<(String, f32)> {
        let mut out: Vec<(String, f32)> = Vec::new();
        for part in &self.mass_budget {
            for link in &part.links {
                match out.iter_mut().find(|(l, _)| l == link) {
                    Some((_, g)) => *g += part.grams,
                    None => out.push((link.clone(), part.grams)),
                }
            }
        }
        out
    }

    /// The URDF path, resolved against the directory of the configuration file.
    pub fn urdf_path(&self, config_dir: &Path) -> PathBuf {
        resolve_relative(config_dir, &self.urdf)
    }
}

/// Deep-merges `over` into `base`: tables merge key by key, anything else replaces.
pub fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_toml(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// Resolves `path` against `base` unless it is absolute.
pub fn resolve_relative(base: &Path, path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() { p.to_path_buf() } else { base.join(p) }
}

fn out_of_range(field: &str, value: f32, expected: &str) -> RobotError {
    RobotError::OutOfRange { field: field.to_string(), value: value.to_string(), expected: expected.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_is_valid_and_calibration_round_trips() {
        let robot = RobotConfig::builtin();
        for j in &robot.joints {
            for u in [-1.0, -0.3, 0.0, 0.7, 1.0] {
                assert!((j.to_normalized(j.to_angle(u)) - u).abs() < 1e-5, "{}", j.name);
            }
        }
    }

    #[test]
    fn out_of_range_values_name_the_field() {
        let text = crate::QUAID_ROBOT_CONFIG.replace("stall_torque_nm = 0.343", "stall_torque_nm = -1.0");
        let err = RobotConfig::from_toml_str(&text, "test").unwrap_err().to_string();
        assert!(err.contains("servo.stall_torque_nm"), "{err}");
        let text = crate::QUAID_ROBOT_CONFIG.replacen("direction = 1", "direction = 2", 1);
        let err = RobotConfig::from_toml_str(&text, "test").unwrap_err().to_string();
        assert!(err.contains("direction") && err.contains("+1 or -1"), "{err}");
    }

    #[test]
    fn the_dc_motor_envelope_needs_a_sound_supply_and_budgets_name_their_sources() {
        let dc = crate::QUAID_ROBOT_CONFIG.replace("envelope = \"rectangular\"", "envelope = \"dc_motor\"");
        assert_eq!(RobotConfig::from_toml_str(&dc, "test").unwrap().servo.envelope, Envelope::DcMotor);
        let cut = dc.find("\n[supply]").unwrap()..dc.find("# Calibration").unwrap();
        let mut bare = dc.clone();
        bare.replace_range(cut, "");
        let err = RobotConfig::from_toml_str(&bare, "test").unwrap_err().to_string();
        assert!(err.contains("dc_motor") && err.contains("[supply]"), "{err}");
        let err = RobotConfig::from_toml_str(&dc.replace("resistance_ohm = 0.1", "resistance_ohm = -0.1"), "test").unwrap_err().to_string();
        assert!(err.contains("supply.resistance_ohm"), "{err}");
        let err = RobotConfig::from_toml_str(&dc.replace("envelope = \"dc_motor\"", "envelope = \"ideal\""), "test").unwrap_err().to_string();
        assert!(err.contains("ideal"), "{err}");
        let part = "\n[[mass_budget]]\npart = \"frame\"\nlinks = [\"base\"]\ngrams = 80.0\nsource = \"SOURCE\"\n";
        let with = |source: &str| crate::QUAID_ROBOT_CONFIG.replace("# Calibration", &format!("{}\n# Calibration", part.replace("SOURCE", source)));
        assert_eq!(RobotConfig::from_toml_str(&with("estimate: printed PLA"), "test").unwrap().budget_by_link(), vec![("base".to_string(), 80.0)]);
        let err = RobotConfig::from_toml_str(&with("a guess"), "test").unwrap_err().to_string();
        assert!(err.contains("mass_budget[0] (frame).source") && err.contains("estimate"), "{err}");
        // The supply sags with the current and folds back above its limit.
        let s = SupplySpec { voltage_v: 6.0, resistance_ohm: 0.1, current_limit_a: 10.0 };
        assert!((s.voltage_at(5.0) - 5.5).abs() < 1e-6 && (s.voltage_at(20.0) - 2.5).abs() < 1e-6);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text = crate::QUAID_ROBOT_CONFIG.replace("[servo]", "[servo]\nstal_torque = 3");
        let err = RobotConfig::from_toml_str(&text, "test").unwrap_err().to_string();
        assert!(err.contains("stal_torque"), "{err}");
    }
}
