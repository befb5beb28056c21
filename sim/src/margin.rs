//! The torque margin: how close each servo works to its stall torque, standing and in the
//! reference gait, and its driving power against what its motor can give. A builder keeps a
//! hobby servo at or below [`MARGIN_LIMIT`] of stall (peak of a 1 s moving mean): above it the
//! servo heats, its gears wear and a stumble has nothing left to recover with.

use std::fmt::Write;

use quaid_robot::NUM_SERVOS;
use serde::Serialize;

use crate::scripted::Script;
use crate::{RobotModel, SimError, Twin, TwinConfig};

/// The most of its stall torque a servo should work at, as a 1 s moving mean (estimate: the
/// rule of thumb of hobby-servo builders, about half to two thirds of stall continuously).
pub const MARGIN_LIMIT: f32 = 0.6;

/// Simulated time the stand is held before it is measured (the drop onto the feet settles).
const STAND_SETTLE_S: f64 = 1.0;
const STAND_S: f64 = 3.0;
/// Simulated time of the reference gait measured, from its start (after the ramp).
const GAIT_S: f64 = 8.0;

/// One joint's figures over one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct JointMargin {
    pub joint: String,
    /// Peak of the 1 s moving mean of |τ|/τs (τs: the rated stall torque).
    pub peak_frac: f32,
    /// Mean of |τ|/τs over the scenario.
    pub mean_frac: f32,
    /// Highest driving power (torque × joint rate where they agree), W.
    pub peak_power_w: f32,
    /// The motor's peak power τs·ω0/4 at the supply voltage of the peak's step, W.
    pub available_power_w: f32,
    /// Fraction of physics steps at the envelope's bound (stall current where the joint is still).
    pub saturated_frac: f32,
    /// Fraction of physics steps outside the DC motor's torque–speed line.
    pub beyond_line_frac: f32,
}

/// One scenario (standing, or the reference gait) of one robot.
#[derive(Clone, Debug, Serialize)]
pub struct Margin {
    pub scenario: String,
    pub joints: Vec<JointMargin>,
    pub min_supply_v: f32,
    /// Displacement along the start heading over the scenario, m.
    pub forward_m: f32,
    pub seconds: f64,
    pub interventions: usize,
}

impl Margin {
    /// The joint with the highest peak, and that peak.
    pub fn worst(&self) -> (&str, f32) {
        self.joints.iter().map(|j| (j.joint.as_str(), j.peak_frac)).fold(("", 0.0), |a, b| if b.1 > a.1 { b } else { a })
    }
}

/// Runs `script` on `twin` for `skip_s + seconds` and measures the last `seconds`.
pub fn measure(twin: &mut Twin, script: &Script, scenario: &str, skip_s: f64, seconds: f64) -> Margin {
    let period = twin.control_period_s();
    let (skip, steps) = ((skip_s / period).round() as usize, (seconds / period).round() as usize);
    let window = ((1.0 / period).round() as usize).clamp(1, steps.max(1));
    let mut fracs: Vec<[f32; NUM_SERVOS]> = Vec::with_capacity(steps);
    let mut j: Vec<JointMargin> = twin
        .robot()
        .config
        .joints
        .iter()
        .map(|c| JointMargin { joint: c.name.clone(), peak_frac: 0.0, mean_frac: 0.0, peak_power_w: 0.0, available_power_w: f32::INFINITY, saturated_frac: 0.0, beyond_line_frac: 0.0 })
        .collect();
    let (mut min_v, mut start) = (f32::INFINITY, twin.truth());
    let before = twin.interventions().len();
    for k in 0..skip + steps {
        let t = twin.truth().time_s;
        let cmd = quaid_robot::ServoCommand { seq: k as u64 + 1, t_us: (t * 1e6) as u64, targets: script.targets(t) };
        twin.command(&cmd).expect("scripted targets are clamped to [-1, 1]");
        twin.advance();
        if k + 1 == skip {
            start = twin.truth();
        }
        if k < skip {
            continue;
        }
        let loads = twin.servo_loads();
        fracs.push(std::array::from_fn(|i| loads[i].mean_abs_torque_nm / loads[i].stall_torque_nm));
        min_v = min_v.min(twin.supply_voltage_v());
        for (m, l) in j.iter_mut().zip(loads) {
            if l.peak_power_w > m.peak_power_w || m.available_power_w.is_infinite() {
                m.peak_power_w = m.peak_power_w.max(l.peak_power_w);
                m.available_power_w = l.available_power_w;
            }
            m.saturated_frac += l.saturated_frac / steps as f32;
            m.beyond_line_frac += l.beyond_line_frac / steps as f32;
        }
    }
    for (i, m) in j.iter_mut().enumerate() {
        let series: Vec<f32> = fracs.iter().map(|f| f[i]).collect();
        m.mean_frac = series.iter().sum::<f32>() / series.len().max(1) as f32;
        m.peak_frac = series.windows(window).map(|w| w.iter().sum::<f32>() / window as f32).fold(0.0, f32::max);
    }
    let end = twin.truth();
    let (dx, dy) = (end.position_m[0] - start.position_m[0], end.position_m[1] - start.position_m[1]);
    Margin {
        scenario: scenario.to_string(),
        joints: j,
        min_supply_v: min_v,
        forward_m: dx * start.yaw_rad.cos() + dy * start.yaw_rad.sin(),
        seconds,
        interventions: twin.interventions().len() - before,
    }
}

/// `model` on the twin of `config` standing (3 s, after 1 s of settling) and in its reference
/// gait (8 s from the gait's start), each on a fresh twin on a 100 m platform.
pub fn stand_and_gait(config: &TwinConfig, model: &RobotModel) -> Result<[Margin; 2], SimError> {
    // A platform the gait cannot leave in its 8 s: the figures are the robot's, not the edge's.
    let mut config = config.clone();
    (config.platform.size_x_m, config.platform.size_y_m) = (100.0, 100.0);
    let config = &config;
    let mut twin = Twin::new(config.clone(), model.clone())?;
    let stand = measure(&mut twin, &Script::Stand, "stand", STAND_SETTLE_S, STAND_S);
    let mut twin = Twin::new(config.clone(), model.clone())?;
    let script = Script::walk(&config.gait, &twin.robot().config)?;
    let gait = format!("{:?} at {} Hz", config.gait.pattern, config.gait.frequency_hz).to_lowercase();
    let walk = measure(&mut twin, &script, &gait, crate::scripted::RAMP_S, GAIT_S);
    Ok([stand, walk])
}

/// The two scenarios as a table, one row per joint.
pub fn table(stand: &Margin, gait: &Margin) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "torque margin    |τ|/τs: peak of the 1 s moving mean / mean (limit {:.0} %); driving power: peak / the motor's τs·ω0/4",
        MARGIN_LIMIT * 100.0
    );
    let _ = writeln!(out, "{:<10} | {:>15} | {:>15} | {:>8} | {:>11} | {:>17}", "joint", stand.scenario, gait.scenario, "at bound", "beyond line", "power (gait), W");
    for (s, g) in stand.joints.iter().zip(&gait.joints) {
        let flag = |f: f32| if f > MARGIN_LIMIT { "!" } else { " " };
        let _ = writeln!(
            out,
            "{:<10} | {:>4.0} % / {:>3.0} %{} | {:>4.0} % / {:>3.0} %{} | {:>6.0} % | {:>9.0} % | {:>7.2} / {:>5.2}{}",
            s.joint,
            s.peak_frac * 100.0,
            s.mean_frac * 100.0,
            flag(s.peak_frac),
            g.peak_frac * 100.0,
            g.mean_frac * 100.0,
            flag(g.peak_frac),
            g.saturated_frac * 100.0,
            g.beyond_line_frac * 100.0,
            g.peak_power_w,
            g.available_power_w,
            if g.peak_power_w > g.available_power_w { "!" } else { " " }
        );
    }
    let _ = writeln!(
        out,
        "supply           lowest {:.2} V standing, {:.2} V in the gait; the gait made {:+.3} m in {} s ({:.3} m/s), {} interventions",
        stand.min_supply_v,
        gait.min_supply_v,
        gait.forward_m,
        gait.seconds,
        gait.forward_m / gait.seconds as f32,
        gait.interventions
    );
    out
}
