//! The excitation script of `quaid record`: per-joint steps, chirps, weight shifts and bouts of
//! the reference gait, each segment starting from rest, every target bounded by `limit`.
//!
//! The script is configuration ([`DEFAULT_EXCITATION`], `robot/excite.toml`); [`Excitation::plan`]
//! turns it into the command of every control period, before anything moves.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::{Gait, GaitParams, GaitPattern, NUM_SERVOS, RobotConfig, RobotError, merge_toml};

/// The embedded default script.
pub const DEFAULT_EXCITATION: &str = include_str!("../excite.toml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    /// No target further than this from the standing pose (normalized).
    pub limit: f32,
    /// The recording stops when the body tilts beyond this, degrees.
    pub tilt_limit_deg: f32,
    /// Standing still at the start of every segment, seconds.
    pub rest_s: f64,
    pub steps: Steps,
    pub chirp: Chirp,
    pub shift: Shift,
    pub gait: GaitBouts,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Steps {
    pub amplitude: f32,
    pub hold_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chirp {
    pub amplitude: f32,
    pub from_hz: f64,
    pub to_hz: f64,
    pub duration_s: f64,
    /// The sweep cut into this many segments (each from rest), its band shared out.
    pub parts: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shift {
    pub amplitude: f32,
    pub frequency_hz: f64,
    pub cycles: u32,
    /// Segments of each pattern.
    pub repeats: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitBouts {
    pub bouts: u32,
    pub bout_s: f64,
    pub frequency_hz: f64,
    pub stride_scale: f64,
}

/// One segment of the plan: its name and the targets of each control period (the first
/// `rest_steps` of them the standing pose).
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub name: String,
    pub rest_steps: usize,
    pub targets: Vec<[f32; NUM_SERVOS]>,
}

impl ExcitationConfig {
    /// The embedded default with `text` (a user's script, possibly partial) merged over it.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let parse = |t: &str| t.parse::<toml::Table>().map_err(|e| RobotError::Parse { origin: origin.to_string(), message: e.to_string() });
        let mut table = parse(DEFAULT_EXCITATION)?;
        merge_toml(&mut table, parse(text)?);
        let config: Self = table.try_into().map_err(|e: toml::de::Error| RobotError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        config.validate()?;
        Ok(config)
    }

    pub fn validate(&self) -> Result<(), RobotError> {
        let bad = |field: &str, value: f64, expected: &str| RobotError::OutOfRange { field: format!("excitation {field}"), value: value.to_string(), expected: expected.to_string() };
        let limit = f64::from(self.limit);
        if !(limit > 0.0 && limit <= 1.0) {
            return Err(bad("limit", limit, "in (0, 1]"));
        }
        for (field, a) in [("steps.amplitude", self.steps.amplitude), ("chirp.amplitude", self.chirp.amplitude), ("shift.amplitude", self.shift.amplitude)] {
            if !(a.is_finite() && a >= 0.0 && a <= self.limit) {
                return Err(bad(field, a.into(), &format!("in [0, limit = {}]", self.limit)));
            }
        }
        let positive = [
            ("tilt_limit_deg", f64::from(self.tilt_limit_deg)),
            ("steps.hold_s", self.steps.hold_s),
            ("chirp.from_hz", self.chirp.from_hz),
            ("chirp.to_hz", self.chirp.to_hz),
            ("chirp.duration_s", self.chirp.duration_s),
            ("shift.frequency_hz", self.shift.frequency_hz),
            ("gait.bout_s", self.gait.bout_s),
            ("gait.frequency_hz", self.gait.frequency_hz),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, v, "a positive number"));
            }
        }
        if !(self.rest_s.is_finite() && self.rest_s >= 0.25) {
            return Err(bad("rest_s", self.rest_s, "at least 0.25 s (the fit starts its windows from the rest)"));
        }
        if !(self.gait.stride_scale.is_finite() && (0.0..=1.0).contains(&self.gait.stride_scale)) {
            return Err(bad("gait.stride_scale", self.gait.stride_scale, "in [0, 1]"));
        }
        Ok(())
    }

    /// Every segment's command per control period of `period_s`, for `robot` (whose legs the
    /// gait bouts need; without them the bouts are left out).
    pub fn plan(&self, robot: &RobotConfig, period_s: f64) -> Result<Vec<Segment>, RobotError> {
        let steps = |s: f64| (s / period_s).round() as usize;
        let rest = steps(self.rest_s);
        let mut out = Vec::new();
        let mut segment = |name: String, n: usize, f: &dyn Fn(f64) -> [f32; NUM_SERVOS]| {
            let mut targets = vec![[0.0; NUM_SERVOS]; rest];
            targets.extend((0..n).map(|k| f(k as f64 * period_s).map(|u| u.clamp(-self.limit, self.limit))));
            out.push(Segment { name, rest_steps: rest, targets });
        };
        let names: Vec<&str> = robot.joints.iter().map(|j| j.name.as_str()).collect();
        let (a, hold) = (self.steps.amplitude, self.steps.hold_s);
        for (i, name) in names.iter().enumerate() {
            segment(format!("step {name}"), steps(3.0 * hold), &|t| {
                let mut u = [0.0; NUM_SERVOS];
                u[i] = if t < hold { a } else if t < 2.0 * hold { -a } else { 0.0 };
                u
            });
        }
        let c = &self.chirp;
        let parts = c.parts.max(1);
        let part_s = c.duration_s / f64::from(parts);
        for leg in 0..4 {
            for p in 0..parts {
                let band = |k: u32| c.from_hz + (c.to_hz - c.from_hz) * f64::from(k) / f64::from(parts);
                let (f0, f1) = (band(p), band(p + 1));
                let name = if parts > 1 { format!("chirp {} {}/{parts}", crate::LEG_NAMES[leg], p + 1) } else { format!("chirp {}", crate::LEG_NAMES[leg]) };
                segment(name, steps(part_s), &|t| {
                    // Phase of a linear chirp: 2π (f0 t + (f1 − f0) t² / 2T).
                    let phase = 2.0 * PI * (f0 * t + (f1 - f0) * t * t / (2.0 * part_s));
                    let mut u = [0.0; NUM_SERVOS];
                    u[2 * leg] = c.amplitude * phase.sin() as f32;
                    u[2 * leg + 1] = c.amplitude * (phase - PI / 2.0).sin() as f32;
                    u
                });
            }
        }
        let s = &self.shift;
        let patterns: [(&str, [f32; 4]); 3] = [("crouch", [1.0; 4]), ("pitch", [1.0, 1.0, -1.0, -1.0]), ("roll", [1.0, -1.0, 1.0, -1.0])];
        for (name, sign) in patterns.iter().flat_map(|p| std::iter::repeat_n(*p, s.repeats.max(1) as usize)) {
            segment(format!("shift {name}"), steps(f64::from(s.cycles) / s.frequency_hz), &|t| {
                let w = s.amplitude * (2.0 * PI * s.frequency_hz * t).sin() as f32;
                let mut u = [0.0; NUM_SERVOS];
                for leg in 0..4 {
                    u[2 * leg + 1] = sign[leg] * w;
                    u[2 * leg] = -sign[leg] * w / 2.0;
                }
                u
            });
        }
        if robot.legs.is_some() && self.gait.bouts > 0 {
            let g = &self.gait;
            let params = GaitParams { pattern: GaitPattern::Trot, frequency_hz: g.frequency_hz, stride_m: None, lift_m: None, duty: 0.5, height_m: None };
            let gait = Gait::new(params, robot)?;
            for bout in 0..g.bouts {
                // Forwards and back again, bout by bout, so the robot stays where it began.
                let direction = if bout % 2 == 0 { 1.0 } else { -1.0 };
                // The stride and the lift come in over the first quarter of the bout.
                let ramp = |t: f64| (4.0 * t / g.bout_s).min(1.0);
                segment(format!("gait {}", bout + 1), steps(g.bout_s), &|t| {
                    let scale = direction * g.stride_scale * ramp(t);
                    let blend = ramp(t) as f32;
                    gait.targets(t * g.frequency_hz, [scale, scale]).map(|u| u * blend)
                });
            }
        }
        Ok(out)
    }
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        Self::from_toml_str("", "<builtin excitation script>").unwrap_or_else(|e| panic!("the embedded excitation script is invalid: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_plan_is_bounded_and_starts_every_segment_at_rest() {
        let config = ExcitationConfig::default();
        let plan = config.plan(&RobotConfig::builtin(), 0.05).unwrap();
        assert_eq!(plan.len(), 8 + 4 * 4 + 3 * 2 + 10);
        let total: usize = plan.iter().map(|s| s.targets.len()).sum();
        assert!((100.0..140.0).contains(&(total as f64 * 0.05)), "{total} steps");
        for s in &plan {
            assert!(s.targets[..s.rest_steps].iter().all(|u| u.iter().all(|&x| x == 0.0)), "{}", s.name);
            assert!(s.targets.iter().flatten().all(|x| x.abs() <= config.limit), "{}", s.name);
            assert!(s.targets[s.rest_steps..].iter().flatten().any(|x| x.abs() > 0.01), "{} does not move", s.name);
        }
    }

    #[test]
    fn impossible_values_are_named() {
        let e = ExcitationConfig::from_toml_str("limit = 1.5", "test").unwrap_err().to_string();
        assert!(e.contains("limit"), "{e}");
        let e = ExcitationConfig::from_toml_str("[steps]\namplitude = 0.6", "test").unwrap_err().to_string();
        assert!(e.contains("steps.amplitude"), "{e}");
        let e = ExcitationConfig::from_toml_str("[chirp]\nspeed = 1", "test").unwrap_err().to_string();
        assert!(e.contains("speed"), "{e}");
    }
}
