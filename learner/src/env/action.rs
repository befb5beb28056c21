//! Actions: the filtered policy action ā becomes servo targets — directly (`range × ā` around
//! the standing pose) or on the reference gait (its targets at the gait phase, plus a bounded
//! residual, the stride of each side scaled).

use quaid_robot::NUM_SERVOS;

use super::layout::STRIDE_ACTIONS;
use super::robot::RobotEnv;

impl RobotEnv {
    /// The servo targets for ā at the current gait phase.
    pub(super) fn targets_from_filtered(&self) -> [f32; NUM_SERVOS] {
        let a = &self.action_cfg;
        let f = &self.state.filtered;
        match &self.gait {
            None => std::array::from_fn(|i| f[i].clamp(-1.0, 1.0)),
            Some(gait) => {
                let m = a.stride_modulation;
                let base = gait.targets(self.state.phase, STRIDE_ACTIONS.map(|i| 1.0 + m * f64::from(f[i])));
                std::array::from_fn(|i| (base[i] + a.residual as f32 * f[i]).clamp(-1.0, 1.0))
            }
        }
    }
}
