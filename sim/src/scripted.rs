//! Scripted command sources: open-loop programs that need no learner (stand, trot).

use quaid_robot::{JointCalibration, NUM_SERVOS};

use crate::GaitConfig;

/// A scripted program of normalized servo targets.
#[derive(Clone, Debug)]
pub enum Script {
    /// Neutral commands: every servo at u = 0 (the standing pose).
    Stand,
    /// An open-loop diagonal trot on top of the standing pose.
    Trot(GaitConfig),
}

impl Script {
    /// Normalized targets at time `t_s` for a robot with calibration `joints`.
    pub fn targets(&self, t_s: f64, joints: &[JointCalibration]) -> [f32; NUM_SERVOS] {
        let Script::Trot(g) = self else { return [0.0; NUM_SERVOS] };
        let t = t_s - f64::from(g.ramp_s);
        if t < 0.0 {
            return [0.0; NUM_SERVOS];
        }
        std::array::from_fn(|i| {
            let (leg, is_knee) = (i / 2, i % 2 == 1);
            // Diagonal pairs move together: fl with rr, fr with rl.
            let phase = if leg == 0 || leg == 3 { 0.0 } else { std::f64::consts::PI };
            let ph = 2.0 * std::f64::consts::PI * f64::from(g.frequency_hz) * t + phase;
            // Stance while the hip angle grows (the foot sweeps backwards, the body forwards);
            // swing on the way back, with the knee bent further to lift the foot. Half the knee
            // bend is added at the hip so that the lift does not also move the foot fore-aft.
            let lift = g.knee_lift_rad * (-ph.cos()).max(0.0) as f32;
            let neutral = joints[i].to_angle(0.0);
            let q = if is_knee { neutral - lift } else { neutral + g.hip_amplitude_rad * ph.sin() as f32 + 0.5 * lift };
            joints[i].to_normalized(q).clamp(-1.0, 1.0)
        })
    }
}
