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
            // Two half-cycles: in one the knee bends further to lift the foot (the swing), and
            // `hip_lift_ratio` of that bend is taken at the hip (0.5 lifts the foot about
            // straight up); the hip sweeps by ±hip_amplitude_rad over the cycle.
            let lift = g.knee_lift_rad * (-ph.cos()).max(0.0) as f32;
            // Which way the knee bends (its neutral angle's sign): the same program then walks
            // forwards on a robot with knees bent forwards or backwards.
            let bend = joints[2 * leg + 1].to_angle(0.0).signum();
            let neutral = joints[i].to_angle(0.0);
            let q = if is_knee {
                neutral + bend * lift
            } else {
                neutral - bend * (g.hip_amplitude_rad * ph.sin() as f32 + g.hip_lift_ratio * lift)
            };
            joints[i].to_normalized(q).clamp(-1.0, 1.0)
        })
    }
}
