//! A recording as a fitting problem: its checks, its prediction windows (one per segment of the
//! script, each starting in the rest at its beginning, its pose measured from there: multiple
//! shooting, so drift cannot pile up), and a prediction of them (`fit::predict`) compared
//! window by window, signal by signal, with what was measured.

use quaid_robot::recording::Recording;
use quaid_robot::{InterventionKind, NUM_SERVOS};

use crate::{RobotModel, SimError, TwinConfig};

/// Control periods of rest averaged for a window's starting joint angles.
const START_AVERAGE: usize = 5;
/// How far a window predicts from its start, seconds: the rest of a segment is left out. The
/// trot's contacts make a longer prediction chaotic — measured on a perturbed twin's 5 s gait
/// bouts: the objective at the true parameters 4.3, not monotone around them, and dominated
/// by the bouts; with 2 s, 2.2 and the no-load speed recovered within 7 % (README "Bringing up
/// your robot").
pub const HORIZON_S: f64 = 2.5;
/// Control periods at a window's start left out of its errors: the twin put down at the first
/// window's measured pose settles onto its servos (dropped 1 mm, rigid joints let go), a
/// transient the robot at rest did not have (left out of every window alike).
pub const SETTLE_STEPS: usize = 8;
/// A recording shorter than this cannot be fitted, seconds.
pub const MIN_RECORDING_S: f64 = 20.0;

/// The signals compared, and the scale each error is counted in: about the error a twin with
/// the right parameters still made when these were set (measured, smoothed, each window put
/// down afresh: 0.0044 rad, 0.021 A, 0.0030 m, 0.016 rad, mostly the jitter's and the gait's
/// contacts' doing), so that each signal weighs about alike. With the twin carried from window
/// to window and currents compared about their mean the errors at the truth are 0.0038 rad,
/// 0.014 A, 0.0007 m and 0.005 rad (the body's pose now weighs less than the servos'). The
/// supply voltage (where telemetry reports it) is compared about each window's mean like the
/// currents: its variations are the supply resistance times the current's (measured at the
/// truth of `fit_recovery --seeds 1,3`: 0.5 and 0.9 mV; the nominal twin 11 and 9 mV).
pub const SIGNALS: [(&str, &str, f64); NUM_SIGNALS] = [
    ("joint position", "rad", 0.005),
    ("servo current", "A", 0.02),
    ("body position", "m", 0.003),
    ("body orientation", "rad", 0.015),
    ("supply voltage", "V", 0.01),
];
pub const NUM_SIGNALS: usize = 5;

/// What was measured in one control period, in the units the errors are counted in.
#[derive(Clone, Debug)]
pub struct Measured {
    pub targets: [f32; NUM_SERVOS],
    /// Joint angles, radians.
    pub joints_rad: [f32; NUM_SERVOS],
    pub current_a: [f32; NUM_SERVOS],
    /// The servos' supply voltage, volts; none where telemetry does not report it.
    pub supply_v: Option<f32>,
    /// Body position and orientation (roll, pitch, yaw) relative to the window's start; none
    /// when mocap lost every frame of the period.
    pub pose: Option<[f32; 6]>,
}

/// One prediction window: where it starts (measured) and what was measured after.
#[derive(Clone, Debug)]
pub struct Window {
    pub segment: String,
    /// Index of its first row in the recording.
    pub first_row: usize,
    pub start_xy_yaw: [f32; 3],
    pub start_joints_rad: [f32; NUM_SERVOS],
    pub start_targets: [f32; NUM_SERVOS],
    pub rows: Vec<Measured>,
    pub held_out: bool,
    /// Per signal, how far the twin's own draws of the command timing spread in this window:
    /// half the mean square by which two draws differ (`fit::predict::measure_spread`; 0 until
    /// measured).
    pub spread: [f64; NUM_SIGNALS],
}

/// Squared errors summed per signal, with their counts; and weighted by each window's spread
/// ([`weight`]), what the objective counts.
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrorSums {
    pub sum_sq: [f64; NUM_SIGNALS],
    pub weighted_sq: [f64; NUM_SIGNALS],
    pub count: [usize; NUM_SIGNALS],
}

impl ErrorSums {
    /// Root mean square per signal, in its unit.
    pub fn rms(&self) -> [f64; NUM_SIGNALS] {
        std::array::from_fn(|s| if self.count[s] > 0 { (self.sum_sq[s] / self.count[s] as f64).sqrt() } else { 0.0 })
    }

    /// The objective: the sum over signals of their weighted mean squares over scale².
    pub fn objective(&self) -> f64 {
        (0..NUM_SIGNALS).filter(|&s| self.count[s] > 0).map(|s| self.weighted_sq[s] / self.count[s] as f64 / SIGNALS[s].2.powi(2)).sum()
    }

    /// Adds `other`'s sums to these.
    pub fn add(&mut self, other: &ErrorSums) {
        for s in 0..NUM_SIGNALS {
            self.sum_sq[s] += other.sum_sq[s];
            self.weighted_sq[s] += other.weighted_sq[s];
            self.count[s] += other.count[s];
        }
    }
}

/// Control periods each signal is averaged over (centred) before it is compared: the command
/// timing's jitter moves each transient by up to a PWM frame, an error no twin predicts and
/// that averaging removes, while what the parameters change (levels, sag, slew, phase) stays.
/// Measured (20 Hz, the twin with its 20 ms jitter against its mean-timing predictor): the
/// error floor of joint positions falls 0.0081 → 0.0044 rad and of currents 0.057 → 0.021 A from
/// 1 to 5 periods, the errors of a nominal twin against a perturbed one less (0.022 → 0.015 rad).
pub const SMOOTHING: usize = 5;

/// Centred moving averages of every signal over `m` periods (poses over the frames present).
pub(super) fn smooth(rows: &mut [Measured], m: usize) {
    if m <= 1 {
        return;
    }
    let copy = rows.to_vec();
    let h = m / 2;
    for (k, row) in rows.iter_mut().enumerate() {
        let near = &copy[k.saturating_sub(h)..(k + h + 1).min(copy.len())];
        let n = near.len() as f32;
        row.joints_rad = std::array::from_fn(|i| near.iter().map(|r| r.joints_rad[i]).sum::<f32>() / n);
        row.current_a = std::array::from_fn(|i| near.iter().map(|r| r.current_a[i]).sum::<f32>() / n);
        if row.supply_v.is_some() {
            let (sum, n) = near.iter().filter_map(|r| r.supply_v).fold((0.0, 0.0), |(s, n), v| (s + v, n + 1.0));
            row.supply_v = Some(sum / n);
        }
        let poses: Vec<[f32; 6]> = near.iter().filter_map(|r| r.pose).collect();
        if row.pose.is_some() && !poses.is_empty() {
            row.pose = Some(std::array::from_fn(|i| poses.iter().map(|p| p[i]).sum::<f32>() / poses.len() as f32));
        }
    }
}

/// Body position and orientation (roll, pitch, yaw) of a mocap frame.
pub(super) fn pose6(position: [f32; 3], q: [f32; 4]) -> [f32; 6] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [position[0], position[1], position[2], roll, pitch, yaw]
}

pub(super) fn relative(p: [f32; 6], start: [f32; 6]) -> [f32; 6] {
    let wrap = |a: f32| (a + std::f32::consts::PI).rem_euclid(2.0 * std::f32::consts::PI) - std::f32::consts::PI;
    std::array::from_fn(|i| if i < 3 { p[i] - start[i] } else { wrap(p[i] - start[i]) })
}

/// Cuts a recording into windows, after checking that it can be fitted with this robot: the
/// same joints, the twin's control period, long enough, without gaps, falls or interventions.
/// Every `holdout_every`-th window (counting from the second) is held out of the fit.
pub fn windows(rec: &Recording, config: &TwinConfig, model: &RobotModel, holdout_every: usize) -> Result<Vec<Window>, SimError> {
    let bad = |message: String| SimError::Parse { origin: "the recording".into(), message };
    let h = &rec.header;
    let joints: Vec<&str> = model.config.joints.iter().map(|j| j.name.as_str()).collect();
    if h.joints != joints {
        return Err(bad(format!(
            "it was recorded from robot `{}` with joints [{}]; the twin's robot `{}` has [{}]: the wrong robot description",
            h.robot,
            h.joints.join(", "),
            model.config.name,
            joints.join(", ")
        )));
    }
    let period = f64::from(config.physics.control_period_s);
    if (h.control_period_s - period).abs() > 1e-6 {
        return Err(bad(format!("its control period is {} s, the twin's {period} s (physics.control_period_s)", h.control_period_s)));
    }
    let seconds = rec.rows.len() as f64 * period;
    if seconds < MIN_RECORDING_S {
        return Err(bad(format!("too short: {seconds:.1} s ({} control periods); a fit needs at least {MIN_RECORDING_S} s", rec.rows.len())));
    }
    let fall_tilt_deg = config.platform.fall_tilt_deg;
    for (k, pair) in rec.rows.windows(2).enumerate() {
        let (a, b) = (&pair[0].telemetry, &pair[1].telemetry);
        let dt = b.t_us as f64 * 1e-6 - a.t_us as f64 * 1e-6;
        if b.seq != a.seq + 1 || dt > 2.5 * period || dt <= 0.0 {
            return Err(bad(format!(
                "a gap after row {} (t = {:.2} s): telemetry {} → {} over {:.0} ms (control period {:.0} ms)",
                k + 1,
                a.t_us as f64 * 1e-6,
                a.seq,
                b.seq,
                dt * 1e3,
                period * 1e3
            )));
        }
    }
    for (k, row) in rec.rows.iter().enumerate() {
        let t = row.telemetry.t_us as f64 * 1e-6;
        if let Some(e) = row.events.first() {
            let what = if e.kind == InterventionKind::Fell { "the robot fell" } else { "the robot was picked up and put back" };
            return Err(bad(format!("{what} at row {} (t = {t:.2} s, {:?}): re-record without it", k + 1, e.kind)));
        }
        if let Some(tilt) = row.mocap.as_ref().map(quaid_robot::record::tilt_deg).filter(|&d| d > fall_tilt_deg) {
            return Err(bad(format!("the robot fell at row {} (t = {t:.2} s): tilted {tilt:.0}°", k + 1)));
        }
    }
    let calib = &model.config.joints;
    let angles = |u: &[f32; NUM_SERVOS]| -> [f32; NUM_SERVOS] { std::array::from_fn(|i| crate::protocol::joint(&calib[i]).angle(u[i])) };
    let mut out = Vec::new();
    let mut start = 0;
    while start < rec.rows.len() {
        let segment = rec.rows[start].segment;
        let end = start + rec.rows[start..].iter().take_while(|r| r.segment == segment).count();
        let rest = h.segments[segment].rest_steps;
        let first = start + rest / 2;
        if first < START_AVERAGE || first >= end || rest / 2 < 1 {
            start = end;
            continue;
        }
        let before = &rec.rows[first - START_AVERAGE..first];
        let mean = |f: &dyn Fn(&quaid_robot::recording::Row) -> [f32; NUM_SERVOS]| -> [f32; NUM_SERVOS] {
            std::array::from_fn(|i| before.iter().map(|r| f(r)[i]).sum::<f32>() / START_AVERAGE as f32)
        };
        // The mean of the rest's last frames (their noise would otherwise offset the window).
        let frames: Vec<[f32; 6]> = before.iter().filter_map(|r| r.mocap.map(|m| pose6(m.position_m, m.quat_wxyz))).collect();
        if frames.is_empty() {
            start = end;
            continue;
        }
        let start_pose: [f32; 6] = std::array::from_fn(|i| {
            let n = frames.len() as f32;
            if i < 3 { frames.iter().map(|f| f[i]).sum::<f32>() / n } else { frames.iter().map(|f| f[i].sin()).sum::<f32>().atan2(frames.iter().map(|f| f[i].cos()).sum::<f32>()) }
        });
        let last = end.min(first + (HORIZON_S / period).round() as usize);
        let mut rows: Vec<Measured> = rec.rows[first..last]
            .iter()
            .map(|r| Measured {
                targets: r.cmd.targets,
                joints_rad: angles(&r.telemetry.positions),
                current_a: r.telemetry.current_a,
                supply_v: r.telemetry.supply_v,
                pose: r.mocap.map(|m| relative(pose6(m.position_m, m.quat_wxyz), start_pose)),
            })
            .collect();
        smooth(&mut rows, SMOOTHING);
        let index = out.len();
        out.push(Window {
            segment: h.segments[segment].name.clone(),
            first_row: first,
            start_xy_yaw: [start_pose[0], start_pose[1], start_pose[5]],
            start_joints_rad: mean(&|r| angles(&r.telemetry.positions)),
            start_targets: before[START_AVERAGE - 1].cmd.targets,
            rows,
            held_out: holdout_every > 0 && index % holdout_every == 1,
            spread: [0.0; NUM_SIGNALS],
        });
        start = end;
    }
    if out.iter().filter(|w| !w.held_out).count() < 2 || out.iter().all(|w| !w.held_out) {
        return Err(bad(format!("only {} window(s) start from rest: a fit needs segments that begin standing still (the excitation script's rest_s)", out.len())));
    }
    Ok(out)
}

/// Each servo's mean current error over a window's scored rows: currents are compared about
/// it. How a standing robot's weight rests on its four feet is statically indeterminate
/// (friction holds whatever the legs did before): the same servo's current at rest ranged
/// 0.03–0.40 A from window to window in one recording, and a twin replaying it carries that
/// level only roughly. Measured on a perturbed twin (the fit of 1,200 replays, noise and
/// jitter on): without the offsets body mass came back −17 %, gear friction −19 %, supply
/// resistance +78 %; with them −12 %, −4 %, −8 %.
fn current_offsets(window: &Window, predicted: &[Measured]) -> [f64; NUM_SERVOS] {
    let pairs: Vec<_> = window.rows.iter().zip(predicted).skip(SETTLE_STEPS).collect();
    let n = pairs.len().max(1) as f64;
    std::array::from_fn(|i| pairs.iter().map(|(m, p)| f64::from(p.current_a[i] - m.current_a[i])).sum::<f64>() / n)
}

/// The mean supply-voltage error over a window's scored rows where both report it: voltages
/// are compared about it (their level is the supply's no-load voltage less the resistance
/// times a standing current, which is as indeterminate as the currents').
fn voltage_offset(window: &Window, predicted: &[Measured]) -> f64 {
    let pairs = window.rows.iter().zip(predicted).skip(SETTLE_STEPS).filter_map(|(m, p)| Some((m.supply_v?, p.supply_v?)));
    let (sum, n) = pairs.fold((0.0, 0usize), |(s, n), (m, p)| (s + f64::from(p - m), n + 1));
    sum / n.max(1) as f64
}

/// How much a window's errors of signal `s` count: 1 where the twin's timing draws agree,
/// less where they spread ([`Window::spread`]): scale² / (scale² + spread). A twin's prediction
/// of the mean cannot follow one draw there, and fitting to it would fit the draw. Measured
/// (seed 1 of `fit_recovery --seeds`, at the true parameters): the body's position in a gait
/// bout 4–11 mm off the recording where every other window's is 0.3–0.9 mm off, further than the
/// nominal twin's (1.2–4.8 mm), and a mean over four random-timing replays is as far (the
/// objective 3.58 against 3.64): that recording's gait is chaotic in its timing.
pub fn weight(window: &Window, s: usize) -> f64 {
    let scale_sq = SIGNALS[s].2.powi(2);
    scale_sq / (scale_sq + window.spread[s])
}

/// The errors of a prediction against what was measured, per signal.
pub fn errors(window: &Window, predicted: &[Measured]) -> ErrorSums {
    let mut e = ErrorSums::default();
    let offset = current_offsets(window, predicted);
    let v_offset = voltage_offset(window, predicted);
    for (m, p) in window.rows.iter().zip(predicted).skip(SETTLE_STEPS) {
        if let (Some(mv), Some(pv)) = (m.supply_v, p.supply_v) {
            e.sum_sq[4] += (f64::from(pv - mv) - v_offset).powi(2);
            e.count[4] += 1;
        }
        for i in 0..NUM_SERVOS {
            e.sum_sq[0] += f64::from(p.joints_rad[i] - m.joints_rad[i]).powi(2);
            e.sum_sq[1] += (f64::from(p.current_a[i] - m.current_a[i]) - offset[i]).powi(2);
        }
        e.count[0] += NUM_SERVOS;
        e.count[1] += NUM_SERVOS;
        if let (Some(mp), Some(pp)) = (m.pose, p.pose) {
            for j in 0..3 {
                e.sum_sq[2] += f64::from(pp[j] - mp[j]).powi(2);
                e.sum_sq[3] += f64::from(pp[j + 3] - mp[j + 3]).powi(2);
            }
            e.count[2] += 3;
            e.count[3] += 3;
        }
    }
    e.weighted_sq = std::array::from_fn(|s| e.sum_sq[s] * weight(window, s));
    e
}

/// Residuals per control period in [`residuals`]: position and current of each servo, the
/// pose's six, then the supply voltage.
pub const RESIDUALS_PER_ROW: usize = 2 * NUM_SERVOS + 6 + 1;

/// Residuals normalized so that their squares sum to [`ErrorSums::objective`] over the same
/// windows (for the fit's uncertainty), in a fixed order.
pub fn residuals(windows: &[&Window], predicted: &[Vec<Measured>], total: &ErrorSums) -> Vec<f64> {
    let weight: [f64; NUM_SIGNALS] = std::array::from_fn(|s| 1.0 / (SIGNALS[s].2 * (total.count[s].max(1) as f64).sqrt()));
    let mut r = Vec::new();
    for (w, pred) in windows.iter().zip(predicted) {
        let offset = current_offsets(w, pred);
        let v_offset = voltage_offset(w, pred);
        let weight: [f64; NUM_SIGNALS] = std::array::from_fn(|s| weight[s] * self::weight(w, s).sqrt());
        for (m, p) in w.rows.iter().zip(pred).skip(SETTLE_STEPS) {
            for i in 0..NUM_SERVOS {
                r.push(f64::from(p.joints_rad[i] - m.joints_rad[i]) * weight[0]);
                r.push((f64::from(p.current_a[i] - m.current_a[i]) - offset[i]) * weight[1]);
            }
            if let (Some(mp), Some(pp)) = (m.pose, p.pose) {
                for j in 0..3 {
                    r.push(f64::from(pp[j] - mp[j]) * weight[2]);
                    r.push(f64::from(pp[j + 3] - mp[j + 3]) * weight[3]);
                }
            } else {
                r.extend([0.0; 6]);
            }
            r.push(match (m.supply_v, p.supply_v) {
                (Some(mv), Some(pv)) => (f64::from(pv - mv) - v_offset) * weight[4],
                _ => 0.0,
            });
        }
    }
    r
}

/// Sums of errors over `windows` for one candidate.
pub fn total(windows: &[&Window], predicted: &[Vec<Measured>]) -> ErrorSums {
    let mut t = ErrorSums::default();
    for (w, p) in windows.iter().zip(predicted) {
        t.add(&errors(w, p));
    }
    t
}
