//! The robot's left-right mirror image (`run.mirror`): the quadruped, its URDF and its gaits are
//! symmetric about the body's sagittal plane, so every transition has a mirror twin that is just
//! as real — the legs of one side swapped with the other's, yaw error and roll negated, the gait
//! half a cycle on (a trot's or crawl's mirror is the same gait, shifted by 0.5). Stored beside
//! the real one, it shows the learner every turn both ways.

use quaid_robot::{NUM_SERVOS, RobotConfig};

use std::ops::Range;


/// How a part maps onto the robot's left-right mirror image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reflect {
    /// Unchanged (a distance, a current, a time).
    Same,
    /// Negated (an angle about the vertical or the forward axis).
    Negated,
    /// Each servo becomes the other side's of the same leg position.
    Servos,
    /// As the action is mirrored.
    Actions,
    /// Half a cycle on: (sin, cos) of 2π(φ + 0.5), both negated.
    HalfCycle,
}

/// `out[i] = scale[i] · in[src[i]] + offset[i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Affine {
    src: Vec<usize>,
    scale: Vec<f32>,
    offset: Vec<f32>,
}

impl Affine {
    pub fn new(src: Vec<usize>, scale: Vec<f32>, offset: Vec<f32>) -> Self {
        assert!(src.len() == scale.len() && src.len() == offset.len() && src.iter().all(|&j| j < src.len()));
        Self { src, scale, offset }
    }

    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        debug_assert_eq!(x.len(), self.src.len());
        self.src.iter().zip(&self.scale).zip(&self.offset).map(|((&j, &s), &o)| s * x[j] + o).collect()
    }

    fn push(&mut self, src: usize, scale: f32, offset: f32) {
        self.src.push(src);
        self.scale.push(scale);
        self.offset.push(offset);
    }
}

/// The mirror map of observations and actions.
#[derive(Clone, Debug, PartialEq)]
pub struct Mirror {
    pub obs: Affine,
    /// Actions in [-1, 1]; the image is clamped there.
    pub action: Affine,
}

impl Mirror {
    /// The map for `robot`'s calibration, an observation of these parts (where each lies, how
    /// it reflects) and actions of eight servo targets — with `stride` (gait mode) residuals
    /// on the gait, its left and right stride actions at these indices; else (direct mode)
    /// the targets themselves.
    pub(super) fn new(robot: &RobotConfig, parts: impl Iterator<Item = (Range<usize>, Reflect)>, stride: Option<[usize; 2]>) -> Self {
        // Servo i's mirror is the other side's servo of the same leg position (command order fl,
        // fr, rl, rr): its angle q is i's, pitch keeping its sense in the mirror. In normalized
        // units u = (q − neutral − trim) / (direction · half range), an affine map.
        let servo = |i: usize| -> (usize, f32, f32) {
            let m = i ^ 2;
            let (ci, cm) = (&robot.joints[i], &robot.joints[m]);
            let at = |u: f32| ci.to_normalized(cm.to_angle(u));
            let offset = at(0.0);
            (m, at(1.0) - offset, offset)
        };
        // Servo targets as actions: direct, u = ā; gait, a residual on the gait (whose
        // own targets the map carries over, see the test), so without the offset.
        let servo_action = |i: usize| -> (usize, f32, f32) {
            let (m, s, o) = servo(i);
            match stride {
                None => (m, s, o),
                Some(_) => (m, s, 0.0),
            }
        };
        let mut action = Affine::new(Vec::new(), Vec::new(), Vec::new());
        for i in 0..NUM_SERVOS {
            let (m, s, o) = servo_action(i);
            action.push(m, s, o);
        }
        if let Some([left, right]) = stride {
            // The left and right stride scales swap.
            action.push(right, 1.0, 0.0);
            action.push(left, 1.0, 0.0);
        }

        let mut map = Affine::new(Vec::new(), Vec::new(), Vec::new());
        for (range, reflect) in parts {
            let base = range.start;
            match reflect {
                Reflect::Same => map.push(base, 1.0, 0.0),
                Reflect::Negated => map.push(base, -1.0, 0.0),
                Reflect::Servos => (0..NUM_SERVOS).map(servo).for_each(|(m, s, o)| map.push(base + m, s, o)),
                Reflect::Actions => (0..action.src.len()).for_each(|i| map.push(base + action.src[i], action.scale[i], action.offset[i])),
                Reflect::HalfCycle => range.for_each(|i| map.push(i, -1.0, 0.0)),
            }
        }
        Self { obs: map, action }
    }

    pub fn action(&self, a: &[f32]) -> Vec<f32> {
        self.action.apply(a).into_iter().map(|v| v.clamp(-1.0, 1.0)).collect()
    }
}

#[cfg(test)]
mod tests {
    use quaid_robot::{Gait, GaitPattern, GaitParams};

    use super::*;
    use crate::config::{ActionMode, TrainConfig};
    use crate::env::Layout;

    #[test]
    fn the_mirror_of_a_gait_is_the_gait_half_a_cycle_on_with_its_sides_swapped() {
        let robot = RobotConfig::builtin();
        let config = TrainConfig::default();
        // Direct mode: the action map is the servo map itself.
        let layout = Layout::new(&config.observation, ActionMode::Direct).with_mirror(&robot);
        let m = layout.mirror().unwrap();
        for pattern in [GaitPattern::Trot, GaitPattern::Crawl] {
            let gait = Gait::new(GaitParams { pattern, frequency_hz: 1.5, stride_m: Some(0.1), lift_m: Some(0.03), duty: 0.5, height_m: Some(0.0) }, &robot).unwrap();
            for k in 0..20 {
                let phase = k as f64 / 20.0;
                let (left, right) = (0.4 + 0.05 * k as f64, 1.3 - 0.04 * k as f64);
                let mirrored = m.action.apply(&gait.targets(phase, [left, right]));
                let expected = gait.targets(phase + 0.5, [right, left]);
                for (a, b) in mirrored.iter().zip(&expected) {
                    assert!((a - b).abs() < 1e-5, "{pattern:?} at phase {phase}: {mirrored:?} vs {expected:?}");
                }
            }
        }
        // The map is its own inverse, observations and actions, in both modes.
        for mode in [ActionMode::Direct, ActionMode::Gait] {
            let layout = Layout::new(&config.observation, mode).with_mirror(&robot);
            let m = layout.mirror().unwrap();
            let n = m.obs.src.len();
            let x: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
            let back = m.obs.apply(&m.obs.apply(&x));
            assert!(x.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-6), "{mode:?}");
            let a: Vec<f32> = (0..m.action.src.len()).map(|i| (i as f32 * 0.61).cos()).collect();
            assert!(a.iter().zip(&m.action(&m.action(&a))).all(|(a, b)| (a - b).abs() < 1e-6), "{mode:?}");
        }
    }
}
