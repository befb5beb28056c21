//! What the robot's observation and action hold, in order, in one table: the observer fills
//! the observation by it ([`super::observation`]), the left-right mirror map is built from it
//! ([`super::mirror`]: each part's [`Reflect`]), and tests and tools find a part by name instead
//! of by position.

use std::ops::Range;

use quaid_robot::{NUM_SERVOS, RobotConfig};

use super::mirror::{Mirror, Reflect};
use crate::config::{ActionMode, ObservationConfig};

/// A part of the observation. Each is switched on and off by the `[observation]` key of its name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Seconds since the last action, by the robot's clock.
    TimeSinceAction,
    /// Δd along the heading over the last step, cm.
    Distance,
    /// Total servo current above `current_threshold_a`, A.
    Current,
    /// Yaw − heading, wrapped, rad.
    YawError,
    /// Δ|yaw error| over the last step (positive: turning toward the heading), rad.
    YawChange,
    Roll,
    /// The eight servos' normalized positions (command order fl, fr, rl, rr; thigh, knee).
    ServoPositions,
    /// The previous filtered action ā (not in the paper).
    FilteredAction,
    /// sin, cos of 2π × the gait phase (not in the paper).
    Clock,
}

/// The table: every part in observation order, its key, its length (actions: `act_dim`) and
/// its mirror image.
const PARTS: [(Part, &str, Len, Reflect); 9] = [
    (Part::TimeSinceAction, "time_since_action", Len::One, Reflect::Same),
    (Part::Distance, "distance", Len::One, Reflect::Same),
    (Part::Current, "current", Len::One, Reflect::Same),
    (Part::YawError, "yaw_error", Len::One, Reflect::Negated),
    (Part::YawChange, "yaw_change", Len::One, Reflect::Same),
    (Part::Roll, "roll", Len::One, Reflect::Negated),
    (Part::ServoPositions, "servo_positions", Len::Servos, Reflect::Servos),
    (Part::FilteredAction, "filtered_action", Len::Actions, Reflect::Actions),
    (Part::Clock, "clock", Len::Two, Reflect::HalfCycle),
];

#[derive(Clone, Copy, Debug)]
enum Len {
    One,
    Two,
    Servos,
    Actions,
}

/// Gait mode's two actions after the eight servo residuals: the left and the right stride.
pub const STRIDE_ACTIONS: [usize; 2] = [NUM_SERVOS, NUM_SERVOS + 1];

/// The observation and action of one configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The parts switched on, in order, with where each lies in the observation.
    parts: Vec<(Part, Range<usize>)>,
    act_dim: usize,
    mode: ActionMode,
    /// The robot's left-right mirror image of observations and actions, where it is known.
    mirror: Option<Mirror>,
}

impl Layout {
    pub fn new(obs: &ObservationConfig, mode: ActionMode) -> Self {
        let act_dim = match mode {
            ActionMode::Direct => NUM_SERVOS,
            ActionMode::Gait => NUM_SERVOS + STRIDE_ACTIONS.len(),
        };
        let mut parts = Vec::new();
        let mut at = 0;
        for (part, _, len, _) in PARTS {
            if is_on(obs, part) {
                let n = match len {
                    Len::One => 1,
                    Len::Two => 2,
                    Len::Servos => NUM_SERVOS,
                    Len::Actions => act_dim,
                };
                parts.push((part, at..at + n));
                at += n;
            }
        }
        Self { parts, act_dim, mode, mirror: None }
    }

    /// With the mirror map for `robot`'s calibration.
    pub fn with_mirror(mut self, robot: &RobotConfig) -> Self {
        self.mirror = Some(Mirror::new(robot, self.parts().map(|(_, r, reflect)| (r, reflect)), self.stride_actions()));
        self
    }

    /// The mirror map (`run.mirror`), where the layout has one.
    pub fn mirror(&self) -> Option<&Mirror> {
        self.mirror.as_ref()
    }

    pub fn obs_dim(&self) -> usize {
        self.parts.last().map_or(0, |(_, r)| r.end)
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The left and right stride actions, in gait mode.
    pub fn stride_actions(&self) -> Option<[usize; 2]> {
        (self.mode == ActionMode::Gait).then_some(STRIDE_ACTIONS)
    }

    /// The parts switched on, in order, with their places and mirror images.
    pub fn parts(&self) -> impl Iterator<Item = (Part, Range<usize>, Reflect)> + '_ {
        self.parts.iter().map(|(p, r)| (*p, r.clone(), reflect(*p)))
    }

    /// Where `part` lies in the observation, if it is on.
    pub fn find(&self, part: Part) -> Option<Range<usize>> {
        self.parts.iter().find(|(p, _)| *p == part).map(|(_, r)| r.clone())
    }

    /// Where the part keyed `name` (`"roll"`, `"clock"`, …) lies, if it is on.
    pub fn find_named(&self, name: &str) -> Option<Range<usize>> {
        PARTS.iter().find(|(_, n, _, _)| *n == name).and_then(|(p, ..)| self.find(*p))
    }
}

impl Part {
    /// Its `[observation]` key.
    pub fn name(self) -> &'static str {
        PARTS.iter().find(|(p, ..)| *p == self).expect("every part is in the table").1
    }
}

fn reflect(part: Part) -> Reflect {
    PARTS.iter().find(|(p, ..)| *p == part).expect("every part is in the table").3
}

fn is_on(o: &ObservationConfig, part: Part) -> bool {
    match part {
        Part::TimeSinceAction => o.time_since_action,
        Part::Distance => o.distance,
        Part::Current => o.current,
        Part::YawError => o.yaw_error,
        Part::YawChange => o.yaw_change,
        Part::Roll => o.roll,
        Part::ServoPositions => o.servo_positions,
        Part::FilteredAction => o.filtered_action,
        Part::Clock => o.clock,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;

    #[test]
    fn the_layout_places_each_part_switched_on_after_the_ones_before() {
        let mut obs = TrainConfig::default().observation;
        let gait = Layout::new(&obs, ActionMode::Gait);
        assert_eq!((gait.obs_dim(), gait.act_dim(), gait.stride_actions()), (6 + 8 + 10 + 2, 10, Some([8, 9])));
        assert_eq!(gait.find(Part::FilteredAction), Some(14..24));
        assert_eq!(gait.find_named("clock"), Some(24..26));
        obs.current = false;
        obs.clock = false;
        let direct = Layout::new(&obs, ActionMode::Direct);
        assert_eq!((direct.obs_dim(), direct.act_dim(), direct.stride_actions()), (5 + 8 + 8, 8, None));
        assert_eq!(direct.find(Part::YawError), Some(2..3));
        assert_eq!((direct.find(Part::Current), direct.find_named("clock"), direct.find_named("nonsense")), (None, None, None));
        assert!(PARTS.iter().all(|(p, n, ..)| p.name() == *n));
    }
}
