//! Scripted command sources: open-loop programs that need no learner (stand, walk).

use quaid_robot::{Gait, NUM_SERVOS, RobotConfig};

use crate::{GaitConfig, SimError};

/// The scripted walker stands this long before its gait starts, s (lets the robot settle).
pub const RAMP_S: f64 = 0.5;

/// A scripted program of normalized servo targets.
#[derive(Clone, Debug)]
pub enum Script {
    /// Neutral commands: every servo at u = 0 (the standing pose).
    Stand,
    /// The reference gait (inverse kinematics of foot trajectories), after standing `ramp_s`.
    Walk(Walker),
}

/// An open-loop walker: the reference gait with a fixed or steered stride difference.
#[derive(Clone, Debug)]
pub struct Walker {
    pub gait: Gait,
    /// Left stride × (1 − turn), right × (1 + turn): > 0 turns left.
    pub turn: f64,
    pub ramp_s: f64,
}

impl Script {
    /// The walker `config` describes, for `robot`.
    pub fn walk(config: &GaitConfig, robot: &RobotConfig) -> Result<Self, SimError> {
        Ok(Script::Walk(Walker { gait: Gait::new(config.params(), robot)?, turn: config.turn, ramp_s: RAMP_S }))
    }

    /// Normalized targets at time `t_s`.
    pub fn targets(&self, t_s: f64) -> [f32; NUM_SERVOS] {
        match self {
            Script::Stand => [0.0; NUM_SERVOS],
            Script::Walk(w) => w.targets(t_s),
        }
    }
}

impl Walker {
    pub fn targets(&self, t_s: f64) -> [f32; NUM_SERVOS] {
        let t = t_s - self.ramp_s;
        if t < 0.0 {
            return self.gait.targets(0.0, [0.0, 0.0]);
        }
        self.gait.targets(self.gait.params.frequency_hz * t, [1.0 - self.turn, 1.0 + self.turn])
    }
}
