//! The twin's configuration: one TOML tree, sections by topic, units in the field names.
//!
//! The embedded `twin.toml` is the single source of the defaults: a user's file is merged over it
//! key by key, then the result is checked (`deny_unknown_fields` catches a misspelt key, and
//! `validate` names any value outside its physical range).
//!
//! The sections' types and the loading are here; the ranges `validate` checks are in
//! [`validate`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::SimError;

mod validate;

/// The embedded default configuration.
pub const DEFAULT_TWIN_CONFIG: &str = include_str!("../twin.toml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwinConfig {
    /// Seed for every random draw of the twin.
    pub seed: u64,
    pub robot: RobotSection,
    pub physics: PhysicsConfig,
    pub servo_link: ServoLinkConfig,
    pub mocap: MocapConfig,
    pub imu: ImuConfig,
    pub range: RangeConfig,
    pub platform: PlatformConfig,
    pub domain_rand: DomainRandConfig,
    pub gait: GaitConfig,
    pub device: DeviceConfig,
    /// Directory that relative paths in this configuration are resolved against.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// "builtin" (the default robot), "builtin:<name>" or a path to a robot configuration TOML.
    pub config: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    pub physics_hz: f32,
    pub control_period_s: f32,
    pub solver_iterations: usize,
    pub ground_friction: f32,
    /// The robot's links collide with each other (a leg with another leg or with the body), not
    /// only with the ground. Links joined by a joint never do.
    pub self_collisions: bool,
}

impl PhysicsConfig {
    pub fn dt_s(&self) -> f32 {
        1.0 / self.physics_hz
    }
    /// Physics steps per control period (validated to be a whole number).
    pub fn substeps(&self) -> usize {
        (self.control_period_s * self.physics_hz).round() as usize
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoLinkConfig {
    pub latency_s: f32,
    pub jitter_s: f32,
    pub readback_noise_rad: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapConfig {
    pub rate_hz: f32,
    pub latency_s: f32,
    pub position_noise_m: f32,
    pub orientation_noise_rad: f32,
    pub dropout_probability: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    pub enabled: bool,
    pub orientation_noise_rad: f32,
    pub yaw_drift_rad_s: f32,
    pub gyro_noise_rad_s: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeConfig {
    pub enabled: bool,
    pub max_range_m: f32,
    pub noise_m: f32,
    pub mount_m: [f32; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatformConfig {
    pub size_x_m: f32,
    pub size_y_m: f32,
    pub start_m: [f32; 2],
    pub start_yaw_rad: f32,
    pub fall_tilt_deg: f32,
    pub fall_duration_s: f32,
    /// A trapped robot (not fallen) is set back on its feet too: tilted beyond `stuck_tilt_deg`,
    /// or its body below `stuck_height_frac` of the standing height, or a joint more than
    /// `stuck_joint_excess_rad` outside its calibrated travel, for `stuck_duration_s`.
    pub stuck_tilt_deg: f32,
    pub stuck_height_frac: f32,
    pub stuck_joint_excess_rad: f32,
    pub stuck_duration_s: f32,
    /// Hold the body fixed this high above the platform, legs free: a servo bench test.
    /// 0 = off (the robot stands on the platform).
    pub body_fixed_at_m: f32,
}

impl PlatformConfig {
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x.abs() <= self.size_x_m / 2.0 && y.abs() <= self.size_y_m / 2.0
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainRandConfig {
    pub enabled: bool,
    pub ground_friction: [f32; 2],
    pub link_mass_scale: [f32; 2],
    pub servo_speed_scale: [f32; 2],
    pub servo_torque_scale: [f32; 2],
    pub servo_latency_s: [f32; 2],
    pub servo_trim_rad: [f32; 2],
    pub mocap_latency_s: [f32; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitConfig {
    pub pattern: quaid_robot::GaitPattern,
    pub frequency_hz: f64,
    /// Absent: from the robot's legs and servo (`quaid_robot::GaitParams::for_robot`), as are
    /// `lift_m` and `height_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stride_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_m: Option<f64>,
    pub duty: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
    /// Stride difference between the sides: left × (1 − turn), right × (1 + turn); > 0 turns left.
    pub turn: f64,
}

impl GaitConfig {
    /// The gait's shape, as the robot's reference gait takes it.
    pub fn params(&self) -> quaid_robot::GaitParams {
        quaid_robot::GaitParams { pattern: self.pattern, frequency_hz: self.frequency_hz, stride_m: self.stride_m, lift_m: self.lift_m, duty: self.duty, height_m: self.height_m }
    }
}

/// `quaid twin`: the twin as a networked robot (robot/PROTOCOL.md, "Robot-side safety").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    pub watchdog_ms: u32,
    pub watchdog: SafeMode,
    pub estop: SafeMode,
    pub stale_ms: u32,
    pub status_period_ms: u32,
    pub network: NetworkConfig,
}

/// What the servos do when commands stop (watchdog) or the e-stop is engaged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeMode {
    /// Keep holding the last targets.
    Hold,
    /// Servo pulses off.
    Limp,
}

/// WiFi-like delivery of the device's messages (real-time clock only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    pub latency_ms: f32,
    pub jitter_ms: f32,
    pub loss: f32,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self::from_toml_str("", "<builtin twin>", PathBuf::from("."))
            .unwrap_or_else(|e| panic!("the embedded twin configuration is invalid: {e}"))
    }
}

impl TwinConfig {
    /// Parses `text` merged over the embedded defaults, then validates it.
    pub fn from_toml_str(text: &str, origin: &str, base_dir: PathBuf) -> Result<Self, SimError> {
        let parse = |t: &str, o: &str| {
            t.parse::<toml::Table>().map_err(|e| SimError::Parse { origin: o.to_string(), message: e.to_string() })
        };
        let mut merged = parse(DEFAULT_TWIN_CONFIG, "<builtin twin>")?;
        quaid_robot::merge_toml(&mut merged, parse(text, origin)?);
        let mut config: Self = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        config.base_dir = base_dir;
        config.validate()?;
        Ok(config)
    }

    /// Reads a configuration file; relative paths in it resolve against its directory.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| SimError::Io { what: "twin configuration", path: path.to_path_buf(), source })?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::from_toml_str(&text, &path.display().to_string(), dir)
    }

    /// The robot configuration file, if not a built-in robot.
    pub fn robot_config_path(&self) -> Option<PathBuf> {
        let builtin = self.robot.config == "builtin" || self.robot.config.starts_with("builtin:");
        (!builtin).then(|| quaid_robot::resolve_relative(&self.base_dir, &self.robot.config))
    }

    /// The robot `[robot] config` names: "builtin" (the default robot), "builtin:<name>" (one of
    /// `quaid_robot::BUILTIN_ROBOTS`) or a configuration file with the URDF it names.
    pub fn robot_model(&self) -> Result<crate::RobotModel, SimError> {
        match (self.robot.config.strip_prefix("builtin:"), self.robot_config_path()) {
            (Some(name), _) => crate::RobotModel::builtin_named(name),
            (None, Some(path)) => crate::RobotModel::load(&path),
            (None, None) => Ok(crate::RobotModel::builtin()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_file_keeps_defaults() {
        let c = TwinConfig::from_toml_str("[mocap]\nrate_hz = 240.0\n", "t", ".".into()).unwrap();
        assert_eq!(c.mocap.rate_hz, 240.0);
        assert_eq!(c.mocap.latency_s, TwinConfig::default().mocap.latency_s);
    }

    #[test]
    fn bad_values_name_the_field() {
        for (text, field) in [
            ("[mocap]\ndropout_probability = 1.5", "mocap.dropout_probability"),
            ("[physics]\ncontrol_period_s = 0.051", "physics.control_period_s"),
            ("[platform]\nstart_m = [5.0, 0.0]", "platform.start_m"),
            ("[domain_rand]\nlink_mass_scale = [1.2, 0.9]", "domain_rand.link_mass_scale"),
            ("[servo_link]\nlatency_s = nan", "servo_link.latency_s"),
        ] {
            let err = TwinConfig::from_toml_str(text, "t", ".".into()).unwrap_err().to_string();
            assert!(err.contains(field), "{text}: {err}");
        }
    }

    #[test]
    fn misspelt_keys_are_refused() {
        let err = TwinConfig::from_toml_str("[mocap]\nrate = 100.0", "t", ".".into()).unwrap_err().to_string();
        assert!(err.contains("rate"), "{err}");
        let err = TwinConfig::from_toml_str("[platfrom]\nsize_x_m = 3.0", "t", ".".into()).unwrap_err().to_string();
        assert!(err.contains("platfrom"), "{err}");
    }
}
