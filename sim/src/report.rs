//! Running a scripted program on the twin and summarising what the body did.

use std::time::Instant;

use quaid_robot::ServoCommand;
use serde::Serialize;

use crate::scripted::Script;
use crate::{StepOutput, Truth, Twin, TwinStats};

/// What a scripted run did, from simulator truth.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub simulated_s: f64,
    pub control_steps: u64,
    /// Straight-line distance from the start to the end position in the ground plane, m.
    pub distance_m: f32,
    /// Displacement along the start heading, m (positive = forward).
    pub forward_m: f32,
    pub mean_height_m: f32,
    pub min_height_m: f32,
    pub nominal_height_m: f32,
    pub max_tilt_deg: f32,
    pub interventions: usize,
    pub wall_s: f64,
    pub control_steps_per_s: f64,
    pub real_time_factor: f64,
    pub stats: TwinStats,
}

/// One control period of a scripted run, as [`run_script`] hands it on.
pub struct ScriptStep<'a> {
    pub twin: &'a Twin,
    /// The command sent at its start.
    pub command: &'a ServoCommand,
    /// What the twin gave back (telemetry, mocap, interventions).
    pub output: &'a StepOutput,
    /// Simulator truth at its end.
    pub truth: &'a Truth,
}

/// Runs `script` for `duration_s`, calling `on_step` after every control period.
pub fn run_script(twin: &mut Twin, script: &Script, duration_s: f64, mut on_step: impl FnMut(&ScriptStep)) -> Summary {
    let period = twin.control_period_s();
    let steps = (duration_s / period).round() as u64;
    let start = twin.truth();
    let (mut height_sum, mut min_height, mut max_tilt) = (0.0f64, f32::INFINITY, 0.0f32);
    let began = Instant::now();
    for k in 0..steps {
        let t = twin.truth().time_s;
        let cmd = ServoCommand { seq: k + 1, t_us: (t * 1e6) as u64, targets: script.targets(t) };
        twin.command(&cmd).expect("scripted targets are clamped to [-1, 1]");
        let output = twin.advance();
        let truth = twin.truth();
        height_sum += f64::from(truth.position_m[2]);
        min_height = min_height.min(truth.position_m[2]);
        max_tilt = max_tilt.max(truth.tilt_rad);
        on_step(&ScriptStep { twin, command: &cmd, output: &output, truth: &truth });
    }
    let wall_s = began.elapsed().as_secs_f64();
    let end = twin.truth();
    let (dx, dy) = (end.position_m[0] - start.position_m[0], end.position_m[1] - start.position_m[1]);
    let simulated_s = steps as f64 * period;
    Summary {
        simulated_s,
        control_steps: steps,
        distance_m: dx.hypot(dy),
        forward_m: dx * start.yaw_rad.cos() + dy * start.yaw_rad.sin(),
        mean_height_m: (height_sum / steps.max(1) as f64) as f32,
        min_height_m: min_height,
        nominal_height_m: twin.nominal_height_m(),
        max_tilt_deg: max_tilt.to_degrees(),
        interventions: twin.interventions().len(),
        wall_s,
        control_steps_per_s: steps as f64 / wall_s,
        real_time_factor: simulated_s / wall_s,
        stats: twin.stats(),
    }
}
