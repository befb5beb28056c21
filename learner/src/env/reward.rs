//! The reward: named, weighted terms (their names are the log's columns), what else a step
//! measured, and the current terms.

use quaid_robot::NUM_SERVOS;

use super::environment::Agg;
use crate::config::RewardWeights;

/// Centimetres per metre: Δd enters the observation and the reward in cm (README, "Reward").
pub(super) const CM_PER_M: f64 = 100.0;

/// The reward's terms, each weighted, by name; the reward is their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardTerms {
    pub distance: f64,
    pub yaw_change: f64,
    pub yaw: f64,
    pub roll: f64,
    pub current: f64,
    pub fall: f64,
}

/// What a step's reward is computed from.
pub(super) struct Motion {
    /// Displacement along the heading, m.
    pub(super) d_m: f64,
    /// |yaw − heading| before and after the step, rad.
    pub(super) prev_err: f64,
    pub(super) err: f64,
    pub(super) roll: f64,
    /// What the current term charges ([`current_penalised`]), A.
    pub(super) current_a: f64,
}

/// Progress along the heading: Δd in centimetres.
fn distance(w: f64, m: &Motion) -> f64 {
    w * m.d_m * CM_PER_M
}

/// Turning toward the heading: the decrease of |yaw error|.
fn yaw_change(w: f64, m: &Motion) -> f64 {
    w * (m.prev_err - m.err)
}

/// Facing away from the heading: −|yaw error|.
fn yaw(w: f64, m: &Motion) -> f64 {
    -w * m.err
}

/// Rolling: −|roll|.
fn roll(w: f64, m: &Motion) -> f64 {
    -w * m.roll.abs()
}

/// Drawing current: −(the current charged).
fn current(w: f64, m: &Motion) -> f64 {
    -w * m.current_a
}

/// A fall (ours, not the paper's): a penalty, and the episode ends as a terminal state.
fn fall(w: f64) -> f64 {
    -w
}

impl RewardTerms {
    /// The terms of a step in which the robot moved by `m`, weighted by `w`.
    pub(super) fn of(w: &RewardWeights, m: &Motion) -> Self {
        Self { distance: distance(w.distance, m), yaw_change: yaw_change(w.yaw_change, m), yaw: yaw(w.yaw, m), roll: roll(w.roll, m), current: current(w.current, m), fall: 0.0 }
    }

    /// The terms of a step that ended in a fall: the fall's only (its motion was not the robot's).
    pub(super) fn fell(w: &RewardWeights) -> Self {
        Self { fall: fall(w.fall), ..Default::default() }
    }

    pub const NAMES: [&'static str; 6] = ["r_distance", "r_yaw_change", "r_yaw", "r_roll", "r_current", "r_fall"];

    pub fn values(&self) -> [f64; 6] {
        [self.distance, self.yaw_change, self.yaw, self.roll, self.current, self.fall]
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }
}

/// What one step measured besides the reward terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct StepMeasures {
    pub(super) distance_m: f64,
    pub(super) yaw_error_abs_rad: f64,
    pub(super) falls: f64,
    pub(super) stuck: f64,
    pub(super) exits: f64,
    /// The link went down (or silent) during this step; the episode ended there.
    pub(super) outages: f64,
}

impl StepMeasures {
    fn interventions(&self) -> f64 {
        self.falls + self.stuck + self.exits
    }
}

impl StepMeasures {
    const NAMES: [(&'static str, Agg); 7] = [
        ("distance_m", Agg::Sum),
        ("yaw_error_abs_rad", Agg::Mean),
        ("interventions", Agg::Sum),
        ("falls", Agg::Sum),
        ("stuck", Agg::Sum),
        ("exits", Agg::Sum),
        ("outages", Agg::Sum),
    ];

    fn values(&self) -> [f64; 7] {
        [self.distance_m, self.yaw_error_abs_rad, self.interventions(), self.falls, self.stuck, self.exits, self.outages]
    }
}

/// Column names of `episodes.csv` / `tests.csv` after the return, and how an episode aggregates
/// each: the reward terms (summed), then the measures (interventions by kind, as the paper
/// counts them). Both come from the structs' own name lists.
pub static ROBOT_METRICS: std::sync::LazyLock<Vec<(&'static str, Agg)>> =
    std::sync::LazyLock::new(|| RewardTerms::NAMES.iter().map(|n| (*n, Agg::Sum)).chain(StepMeasures::NAMES).collect());

pub(super) fn metric_row(terms: &RewardTerms, m: &StepMeasures) -> Vec<f64> {
    terms.values().into_iter().chain(m.values()).collect()
}

/// The total current above the observation's threshold (what the robot reports).
pub(super) fn current_above_threshold(threshold_a: f64, current_a: &[f32; NUM_SERVOS]) -> f64 {
    (current_a.iter().map(|c| c.abs() as f64).sum::<f64>() - threshold_a).max(0.0)
}

/// What the current term charges: the paper's total above its threshold, or the stalls.
pub(super) fn current_penalised(w: &RewardWeights, threshold_a: f64, current_a: &[f32; NUM_SERVOS]) -> f64 {
    let per_servo = w.current_per_servo_a;
    if per_servo > 0.0 { current_a.iter().map(|c| (c.abs() as f64 - per_servo).max(0.0)).sum() } else { current_above_threshold(threshold_a, current_a) }
}
