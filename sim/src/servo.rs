//! The hobby-servo model: what one Hitec-class positional servo does with a target angle.
//!
//! Per physics step: a new target closer than the dead band to the current one is ignored; the
//! internal setpoint slews towards the target at the rated speed; the position loop (a stiff
//! P-D law) drives the joint towards the setpoint with a torque bounded by the stall torque
//! (rapier's joint motor solves it implicitly, so stiff gains stay stable). The rectangular
//! envelope stops there: stall torque at any speed. A DC motor's drive is bounded by the stall
//! torque at the supply's present voltage, and its back-EMF damps the joint at τs/ω0 (rapier's
//! implicit joint damping): together, its torque–speed line. Readback is the true angle with
//! Gaussian noise, quantized to the feedback resolution. Current follows torque (I = I0 + τ/kt).

use quaid_robot::Envelope;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The figures one servo runs with (datasheet × domain randomization).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoParams {
    pub speed_rad_s: f32,
    pub stall_torque_nm: f32,
    pub deadband_rad: f32,
    pub command_resolution_rad: f32,
    pub readback_resolution_rad: f32,
    pub readback_noise_rad: f32,
    pub gain_nm_per_rad: f32,
    pub damping_nm_s_per_rad: f32,
    pub idle_current_a: f32,
    pub stall_current_a: f32,
    pub envelope: Envelope,
}

/// State of one servo.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Servo {
    pub params: ServoParams,
    /// The target the servo's controller is holding, radians.
    target_rad: f32,
    /// The slewed setpoint the position loop tracks, radians, and its rate, rad/s.
    setpoint_rad: f32,
    setpoint_vel: f32,
}

impl Servo {
    /// A servo holding angle `q0`.
    pub fn new(params: ServoParams, q0: f32) -> Self {
        Self { params, target_rad: q0, setpoint_rad: q0, setpoint_vel: 0.0 }
    }

    /// A new target from the PWM signal (the dead band and pulse resolution apply).
    pub fn set_target(&mut self, target_rad: f32) {
        let p = &self.params;
        let quantized = quantize(target_rad, p.command_resolution_rad);
        if (quantized - self.target_rad).abs() > p.deadband_rad {
            self.target_rad = quantized;
        }
    }

    /// Restart from rest at angle `q` (after the robot has been picked up and put down), still
    /// holding the last target.
    pub fn rest_at(&mut self, q: f32) {
        self.setpoint_rad = q;
        self.setpoint_vel = 0.0;
    }

    pub fn target_rad(&self) -> f32 {
        self.target_rad
    }

    /// Advance the setpoint by `dt_s` at the rated speed; returns (setpoint, setpoint rate) for
    /// the joint motor.
    pub fn advance(&mut self, dt_s: f32) -> (f32, f32) {
        self.advance_at(dt_s, 1.0)
    }

    /// [`Servo::advance`] with the no-load speed scaled by `supply_scale` (the supply's voltage
    /// over the rated one: a DC motor's no-load speed follows its voltage).
    pub fn advance_at(&mut self, dt_s: f32, supply_scale: f32) -> (f32, f32) {
        let speed = self.params.speed_rad_s * supply_scale;
        let error = self.target_rad - self.setpoint_rad;
        let max_step = speed * dt_s;
        if error.abs() <= max_step {
            self.setpoint_rad = self.target_rad;
            self.setpoint_vel = 0.0;
        } else {
            self.setpoint_rad += max_step * error.signum();
            self.setpoint_vel = speed * error.signum();
        }
        (self.setpoint_rad, self.setpoint_vel)
    }

    /// The position loop's torque at joint angle `q` and rate `qd`, bounded by the stall torque.
    pub fn torque_nm(&self, q: f32, qd: f32) -> f32 {
        self.torque_within_nm(q, qd, self.params.stall_torque_nm)
    }

    /// The position loop's torque bounded by `limit_nm` (what the motor applies).
    pub fn torque_within_nm(&self, q: f32, qd: f32, limit_nm: f32) -> f32 {
        let p = &self.params;
        let raw = p.gain_nm_per_rad * (self.setpoint_rad - q) + p.damping_nm_s_per_rad * (self.setpoint_vel - qd);
        raw.clamp(-limit_nm, limit_nm)
    }

    /// The bound on the loop's drive with the supply at `supply_scale` of the rated voltage: the
    /// stall torque, in proportion to the voltage for a DC motor (none for the rectangular
    /// envelope, whose supply is ideal).
    pub fn drive_limit_nm(&self, supply_scale: f32) -> f32 {
        let p = &self.params;
        match p.envelope {
            Envelope::Rectangular => p.stall_torque_nm,
            Envelope::DcMotor => p.stall_torque_nm * supply_scale,
        }
    }

    /// A DC motor's back-EMF as viscous damping at the output, τs/ω0, N·m·s/rad (0 for the
    /// rectangular envelope). It does not change with the voltage (τs and ω0 both follow it).
    /// With the drive bounded by the stall torque it is the motor's torque–speed line:
    /// driving, τ ≤ τs·(1 − ω/ω0); braking (the H-bridge reversed, back-EMF adding to the
    /// supply) up to τs·(1 + |ω|/ω0).
    pub fn back_emf_nm_s_per_rad(&self) -> f32 {
        let p = &self.params;
        match p.envelope {
            Envelope::Rectangular => 0.0,
            Envelope::DcMotor => p.stall_torque_nm / p.speed_rad_s,
        }
    }

    /// The motor's torque at joint angle `q` and rate `qd`: the loop's drive bounded by
    /// `limit_nm`, less the back-EMF.
    pub fn motor_torque_nm(&self, q: f32, qd: f32, limit_nm: f32) -> f32 {
        self.torque_within_nm(q, qd, limit_nm) - self.back_emf_nm_s_per_rad() * qd
    }

    /// Current drawn while producing `torque_nm`: the idle current plus τ/kt, kt from the rated
    /// stall torque and current (the motor's torque constant does not change with the voltage).
    pub fn current_a(&self, torque_nm: f32) -> f32 {
        let p = &self.params;
        p.idle_current_a + (p.stall_current_a - p.idle_current_a) * (torque_nm.abs() / p.stall_torque_nm)
    }

    /// The servo's own position readback for true angle `q`.
    pub fn readback(&self, q: f32, rng: &mut impl Rng) -> f32 {
        let noisy = q + gaussian(rng, self.params.readback_noise_rad);
        quantize(noisy, self.params.readback_resolution_rad)
    }
}

/// Rounds to the nearest multiple of `step` (no-op for a zero step).
pub fn quantize(x: f32, step: f32) -> f32 {
    if step > 0.0 { (x / step).round() * step } else { x }
}

/// A draw from N(0, sigma²); zero for sigma = 0 (and no random number consumed then).
pub fn gaussian(rng: &mut impl Rng, sigma: f32) -> f32 {
    if sigma > 0.0 { Normal::new(0.0, sigma).map(|n| n.sample(rng)).unwrap_or(0.0) } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn params() -> ServoParams {
        ServoParams {
            speed_rad_s: 7.48,
            stall_torque_nm: 0.343,
            deadband_rad: 0.0024,
            command_resolution_rad: 0.0024,
            readback_resolution_rad: 0.0017,
            readback_noise_rad: 0.003,
            gain_nm_per_rad: 6.0,
            damping_nm_s_per_rad: 0.08,
            idle_current_a: 0.01,
            stall_current_a: 1.2,
            envelope: Envelope::Rectangular,
        }
    }

    #[test]
    fn setpoint_slews_at_rated_speed() {
        let mut s = Servo::new(params(), 0.0);
        s.set_target(1.0);
        let dt = 1.0 / 240.0;
        let mut t = 0.0;
        while s.advance(dt).0 < 1.0 {
            t += dt;
        }
        // 1 rad at 7.48 rad/s = 0.1337 s; the last partial step rounds up to one physics step.
        assert!((t - 1.0 / 7.48).abs() <= dt, "{t}");
    }

    #[test]
    fn dead_band_ignores_small_changes() {
        let mut s = Servo::new(params(), 0.5);
        s.set_target(0.5 + 0.001);
        assert_eq!(s.target_rad(), 0.5);
        s.set_target(0.5 + 0.01);
        assert!((s.target_rad() - 0.51).abs() < 0.0024);
    }

    #[test]
    fn torque_is_bounded_by_stall_torque() {
        let mut s = Servo::new(params(), 0.0);
        s.set_target(1.0);
        s.advance(0.1);
        for q in [-3.0, -0.5, 0.0, 0.5, 3.0] {
            assert!(s.torque_nm(q, 0.0).abs() <= 0.343 + 1e-6);
        }
        assert!((s.current_a(0.343) - 1.2).abs() < 1e-6);
        assert!((s.current_a(0.0) - 0.01).abs() < 1e-6);
    }

    #[test]
    fn a_saturated_dc_motor_follows_its_line() {
        let s = Servo::new(ServoParams { envelope: Envelope::DcMotor, ..params() }, 0.0);
        let mut s2 = s.clone();
        s2.set_target(1.0);
        s2.advance(0.1);
        // Saturated forwards: half the stall torque at half the no-load speed, none at it, and
        // 1.5× reversing at half speed; at 90 % of the rated voltage the line's ends scale.
        let line = |qd: f32, scale: f32| s2.motor_torque_nm(0.0, qd, s2.drive_limit_nm(scale));
        assert!((line(3.74, 1.0) - 0.1715).abs() < 1e-6);
        assert!(line(7.48, 1.0).abs() < 1e-6);
        assert!((line(-3.74, 1.0) - 1.5 * 0.343).abs() < 1e-6);
        assert!((line(0.0, 0.9) - 0.9 * 0.343).abs() < 1e-6);
        assert!(line(0.9 * 7.48, 0.9).abs() < 1e-6);
        // The rectangular envelope: stall torque at any speed and voltage, no back-EMF.
        let r = Servo::new(params(), 0.0);
        assert_eq!((r.drive_limit_nm(0.5), r.back_emf_nm_s_per_rad()), (0.343, 0.0));
        assert_eq!(s.back_emf_nm_s_per_rad(), 0.343 / 7.48);
    }

    #[test]
    fn readback_noise_and_quantization_match_parameters() {
        let s = Servo::new(params(), 0.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let samples: Vec<f32> = (0..n).map(|_| s.readback(0.3, &mut rng)).collect();
        let mean = samples.iter().sum::<f32>() / n as f32;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        // Quantization adds step²/12 of variance to the noise's sigma².
        let expected = (0.003f32.powi(2) + 0.0017f32.powi(2) / 12.0).sqrt();
        // 20k samples: the standard error of a standard deviation is sigma/sqrt(2n) ≈ 0.5 %; allow 5 %.
        assert!((var.sqrt() / expected - 1.0).abs() < 0.05, "{} vs {expected}", var.sqrt());
        assert!((mean - 0.3).abs() < 1e-4);
        for x in samples {
            let k = x / 0.0017;
            assert!((k - k.round()).abs() < 1e-3, "not quantized: {x}");
        }
    }
}
