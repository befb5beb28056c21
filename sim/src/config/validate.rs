//! `TwinConfig::validate`: every value of the twin's configuration against its physical range,
//! the error naming the field (`physics.control_period_s`, `domain_rand.link_mass_scale`, …).

use super::TwinConfig;
use crate::SimError;

impl TwinConfig {
    /// Checks every value against its physical range; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let p = &self.physics;
        check("physics.physics_hz", p.physics_hz, 30.0, 10_000.0)?;
        check("physics.control_period_s", p.control_period_s, 0.001, 10.0)?;
        let steps = p.control_period_s * p.physics_hz;
        if (steps - steps.round()).abs() > 1e-3 || steps.round() < 1.0 {
            return Err(SimError::OutOfRange {
                field: "physics.control_period_s".into(),
                value: p.control_period_s.to_string(),
                expected: format!("a whole number (>= 1) of physics steps of 1/{} s", p.physics_hz),
            });
        }
        if !(1..=64).contains(&p.solver_iterations) {
            return Err(SimError::OutOfRange {
                field: "physics.solver_iterations".into(),
                value: p.solver_iterations.to_string(),
                expected: "1 to 64".into(),
            });
        }
        check("physics.ground_friction", p.ground_friction, 0.0, 5.0)?;
        let s = &self.servo_link;
        check("servo_link.latency_s", s.latency_s, 0.0, 1.0)?;
        check("servo_link.jitter_s", s.jitter_s, 0.0, 1.0)?;
        check("servo_link.readback_noise_rad", s.readback_noise_rad, 0.0, 1.0)?;
        let m = &self.mocap;
        check("mocap.rate_hz", m.rate_hz, 1.0, 2000.0)?;
        check("mocap.latency_s", m.latency_s, 0.0, 1.0)?;
        check("mocap.position_noise_m", m.position_noise_m, 0.0, 1.0)?;
        check("mocap.orientation_noise_rad", m.orientation_noise_rad, 0.0, 1.0)?;
        check("mocap.dropout_probability", m.dropout_probability, 0.0, 1.0)?;
        let i = &self.imu;
        check("imu.orientation_noise_rad", i.orientation_noise_rad, 0.0, 1.0)?;
        check("imu.yaw_drift_rad_s", i.yaw_drift_rad_s, -1.0, 1.0)?;
        check("imu.gyro_noise_rad_s", i.gyro_noise_rad_s, 0.0, 10.0)?;
        let r = &self.range;
        check("range.max_range_m", r.max_range_m, 0.01, 100.0)?;
        check("range.noise_m", r.noise_m, 0.0, 1.0)?;
        for (k, v) in r.mount_m.iter().enumerate() {
            check(&format!("range.mount_m[{k}]"), *v, -1.0, 1.0)?;
        }
        let pl = &self.platform;
        check("platform.size_x_m", pl.size_x_m, 0.2, 1000.0)?;
        check("platform.size_y_m", pl.size_y_m, 0.2, 1000.0)?;
        check("platform.start_yaw_rad", pl.start_yaw_rad, -10.0, 10.0)?;
        check("platform.fall_tilt_deg", pl.fall_tilt_deg, 1.0, 180.0)?;
        check("platform.fall_duration_s", pl.fall_duration_s, 0.0, 60.0)?;
        check("platform.stuck_tilt_deg", pl.stuck_tilt_deg, 1.0, 180.0)?;
        check("platform.stuck_height_frac", pl.stuck_height_frac, 0.0, 1.0)?;
        check("platform.stuck_joint_excess_rad", pl.stuck_joint_excess_rad, 0.0, 10.0)?;
        check("platform.stuck_duration_s", pl.stuck_duration_s, 0.0, 600.0)?;
        check("platform.body_fixed_at_m", pl.body_fixed_at_m, 0.0, 10.0)?;
        if !pl.contains(pl.start_m[0], pl.start_m[1]) {
            return Err(SimError::OutOfRange {
                field: "platform.start_m".into(),
                value: format!("{:?}", pl.start_m),
                expected: format!("a point on the {} × {} m platform", pl.size_x_m, pl.size_y_m),
            });
        }
        let d = &self.domain_rand;
        let ranges = [
            ("domain_rand.ground_friction", d.ground_friction, 0.0, 5.0),
            ("domain_rand.link_mass_scale", d.link_mass_scale, 0.1, 10.0),
            ("domain_rand.servo_speed_scale", d.servo_speed_scale, 0.1, 10.0),
            ("domain_rand.servo_torque_scale", d.servo_torque_scale, 0.1, 10.0),
            ("domain_rand.servo_latency_s", d.servo_latency_s, 0.0, 1.0),
            ("domain_rand.servo_trim_rad", d.servo_trim_rad, -0.5, 0.5),
            ("domain_rand.mocap_latency_s", d.mocap_latency_s, 0.0, 1.0),
        ];
        for (field, [lo, hi], min, max) in ranges {
            check(field, lo, min, max)?;
            check(field, hi, min, max)?;
            if lo > hi {
                return Err(SimError::OutOfRange {
                    field: field.into(),
                    value: format!("[{lo}, {hi}]"),
                    expected: "[low, high] with low <= high".into(),
                });
            }
        }
        let g = &self.gait;
        g.params().validate("gait")?;
        check("gait.turn", g.turn as f32, -2.0, 2.0)?;
        let dv = &self.device;
        check("device.watchdog_ms", dv.watchdog_ms as f32, 10.0, 60_000.0)?;
        check("device.stale_ms", dv.stale_ms as f32, 1.0, 60_000.0)?;
        check("device.status_period_ms", dv.status_period_ms as f32, 10.0, 60_000.0)?;
        check("device.network.latency_ms", dv.network.latency_ms, 0.0, 10_000.0)?;
        check("device.network.jitter_ms", dv.network.jitter_ms, 0.0, 10_000.0)?;
        check("device.network.loss", dv.network.loss, 0.0, 1.0)?;
        Ok(())
    }
}

fn check(field: &str, value: f32, min: f32, max: f32) -> Result<(), SimError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(SimError::OutOfRange { field: field.into(), value: value.to_string(), expected: format!("in [{min}, {max}]") })
    }
}
