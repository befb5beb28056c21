//! The fit's prediction of a recording: its commands replayed in the twin, carried from window
//! to window, with the robot's own command timing where its telemetry reports it (else as the
//! mean over the timing's jitter); and how far the twin's own timing draws spread in each window.

use quaid_robot::NUM_SERVOS;
use quaid_robot::recording::Recording;

use super::problem::{ErrorSums, Measured, SMOOTHING, Window, errors, pose6, relative, smooth};
use crate::{RobotModel, SimError, Twin, TwinConfig};

/// The twin a fit predicts with: `config` with the measurement noise off and no domain
/// randomization (a prediction is of the mean; its commands' timing too: [`predict`]).
pub fn predictor_config(config: &TwinConfig, seed: u64) -> TwinConfig {
    let mut c = config.clone();
    c.seed = seed;
    c.domain_rand.enabled = false;
    c.servo_link.readback_noise_rad = 0.0;
    c.mocap.position_noise_m = 0.0;
    c.mocap.orientation_noise_rad = 0.0;
    c.mocap.dropout_probability = 0.0;
    c.imu.enabled = false;
    c.range.enabled = false;
    c
}

/// How a replay times its commands.
#[derive(Clone, Copy)]
enum Timing<'a> {
    /// The twin's own draws of its jitter.
    Drawn,
    /// Every command acted on this long after it arrives, seconds.
    Delay(f64),
    /// Each command's timing as the recording's telemetry reports it ([`Logged`]).
    Logged(&'a [Logged]),
}

/// When a recorded command reached the servos, as its telemetry tells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Logged {
    /// Its wait for the PWM frame after the link's latency, seconds (`frame_wait_us`).
    Wait(f64),
    /// Applied, and superseded, within the control period that began this many periods after
    /// it was sent (no telemetry names it): replayed as that period begins, the earliest the
    /// telemetry allows (where every command waits less than a period, when it was applied).
    Superseded(usize),
    /// Never acknowledged (the recording ended first): the jitter's mean.
    Unknown,
}

/// Replays a recording's `commands` (one per row) in one twin of `config` and `model`, from the
/// first window's start (put down there, as measured) to the end of the last: each window's
/// prediction, in the order and units of [`Measured`], its pose relative to where the twin was
/// at the window's start. The twin goes on from window to window, as the robot did: how a
/// standing robot's weight rests on its four feet depends on how it got there (friction holds
/// what the legs did before), which a twin put down afresh at each window does not know
/// (measured on a twin's recording at the true parameters, noise and jitter off, with the
/// twin's own timing: the objective 0.85 put down per window, 0.03 carried on).
///
/// Where the recording's telemetry reports each command's wait for its PWM frame (`waits`, one
/// per command), one replay with those waits after the candidate's latency: the robot's own
/// timing. Measured on seeds 1, 2, 3 of `fit_recovery --seeds`: the objective at the true
/// parameters 1.75, 1.41, 0.61 with the mean timing below, 0.09, 0.28, 0.10 with the robot's
/// (measurement noise off: 0.006, 0.24, 0.012; seed 2's is one chaotic gait bout); seed 1's
/// superseded commands replayed at the mean wait instead of [`Logged::Superseded`]: 1.09.
///
/// Without them, the prediction is of the mean over the command timing's jitter: the weighted
/// mean of one replay per delay of [`delay_steps`] (every command acted on after it), continuous
/// in the latency (the weights are). Measured against the twin's own timing law applied at the
/// mean delay within a physics step (the predictor before): the objective at the truth, at four
/// latencies 2.5 ms apart, 1.1–2.6 and lowest at the truth, where that law's was 2.0–6.2 and
/// lowest wherever the mean delay fell on a step (a saturated servo loop turns a command half a
/// step in into most of a step's full torque); the twin's physics step split at the mean
/// delay was worse still (3–8: rapier's contacts do not take a step of another length quietly).
/// Every command on one delay is not quite the robot, whose commands each draw their own: on
/// seed 2 of `fit_recovery --seeds` the truth's objective 1.41 and the fit's 0.88, a bias that
/// moves gear friction −13 % and body mass −11 %; two random-timing replays averaged were too
/// noisy a mean for a fit of ten parameters, and more draws cost more than the fit's time allows.
pub fn predict(windows: &[Window], commands: &[[f32; NUM_SERVOS]], waits: Option<&[Logged]>, config: &TwinConfig, model: &RobotModel) -> Result<Vec<Vec<Measured>>, SimError> {
    let timings: Vec<(Timing, f64)> = match waits {
        Some(waits) => vec![(Timing::Logged(waits), 1.0)],
        None => delay_steps(config).into_iter().map(|(delay_s, w)| (Timing::Delay(delay_s), w)).collect(),
    };
    let mut mean: Option<Vec<Vec<Measured>>> = None;
    let mut weight_so_far = 0.0;
    for (timing, w) in timings {
        let replayed = replay(windows, commands, config, model, timing)?;
        weight_so_far += w;
        let Some(mean) = &mut mean else {
            mean = Some(replayed);
            continue;
        };
        // A running mean: the weight of what is in it against this replay's.
        let f = (w / weight_so_far) as f32;
        for (m, r) in mean.iter_mut().flatten().zip(replayed.iter().flatten()) {
            let mix = |a: &mut f32, b: f32| *a += f * (b - *a);
            for i in 0..NUM_SERVOS {
                mix(&mut m.joints_rad[i], r.joints_rad[i]);
                mix(&mut m.current_a[i], r.current_a[i]);
            }
            if let (Some(a), Some(b)) = (&mut m.supply_v, r.supply_v) {
                mix(a, b);
            }
            match (&mut m.pose, r.pose) {
                (Some(a), Some(b)) => a.iter_mut().zip(b).for_each(|(a, b)| mix(a, b)),
                (a @ None, b) => *a = b,
                _ => {}
            }
        }
    }
    let mut out = mean.unwrap_or_else(|| windows.iter().map(|_| Vec::new()).collect());
    for rows in &mut out {
        smooth(rows, SMOOTHING);
    }
    Ok(out)
}

/// The command delays the prediction averages over (seconds after a command's arrival, each a
/// whole number of physics steps) and their weights. The twin acts on a command at the first
/// physics step after its latency plus a uniform jitter, so the delay is one of the steps the
/// jitter spans, with mean `latency + jitter/2 + dt/2` (commands arrive on a step); the two
/// steps either side of that mean, weighted so that their mean is it, predict as well as the
/// whole spread (measured, the objective at the truth at four latencies, 20 ms jitter: 1.08,
/// 2.58, 2.02, 1.62 against 1.08, 2.58, 2.00, 1.61 over the three steps it spans) at two replays
/// instead of three, one where the mean falls on a step. Without jitter, the one step.
pub fn delay_steps(config: &TwinConfig) -> Vec<(f64, f64)> {
    let dt = f64::from(config.physics.dt_s());
    let (lat, jit) = (f64::from(config.servo_link.latency_s), f64::from(config.servo_link.jitter_s));
    if jit <= 0.0 {
        return vec![((lat / dt - 1e-9).ceil().max(0.0) * dt, 1.0)];
    }
    let mean = (lat + jit / 2.0 + dt / 2.0) / dt;
    let (lo, w) = (mean.floor(), mean.fract());
    [(lo * dt, 1.0 - w), ((lo + 1.0) * dt, w)].into_iter().filter(|(_, w)| *w > 1e-9).collect()
}

/// One replay of the recording (see [`predict`]) with its commands timed by `timing`; not yet
/// smoothed.
fn replay(windows: &[Window], commands: &[[f32; NUM_SERVOS]], config: &TwinConfig, model: &RobotModel, timing: Timing) -> Result<Vec<Vec<Measured>>, SimError> {
    let mut out: Vec<Vec<Measured>> = windows.iter().map(|w| Vec::with_capacity(w.rows.len())).collect();
    let Some(first) = windows.first() else { return Ok(out) };
    let mut twin = Twin::new(config.clone(), model.clone())?;
    let latency_s = f64::from(config.servo_link.latency_s);
    let mean_wait_s = f64::from(config.servo_link.jitter_s) / 2.0;
    let period_s = f64::from(config.physics.control_period_s);
    if let Timing::Delay(d) = timing {
        twin.set_frame_wait(Some(d - latency_s));
    }
    let [x, y, yaw] = first.start_xy_yaw;
    twin.put_down(x, y, yaw, first.start_joints_rad, first.start_targets)?;
    let calib = &model.config.joints;
    let end = windows.iter().map(|w| w.first_row + w.rows.len()).max().unwrap_or(0).min(commands.len());
    let mut current = 0;
    let (mut start, mut last_pose) = ([0.0; 6], None);
    for (k, targets) in commands.iter().enumerate().take(end).skip(first.first_row) {
        if windows.get(current + 1).is_some_and(|w| w.first_row <= k) {
            current += 1;
        }
        let w = &windows[current];
        if k == w.first_row {
            // The twin's own mocap is noiseless: its pose relative to its first frame here.
            let t = twin.truth();
            (start, last_pose) = (pose6(t.position_m, t.quat_wxyz), None);
        }
        if let Timing::Logged(waits) = timing {
            twin.set_frame_wait(Some(match waits.get(k).copied().unwrap_or(Logged::Unknown) {
                Logged::Wait(w) => w,
                Logged::Superseded(n) => n as f64 * period_s - latency_s,
                Logged::Unknown => mean_wait_s,
            }));
        }
        twin.command(&quaid_robot::ServoCommand { seq: k as u64 + 1, t_us: 0, targets: *targets })?;
        let step = twin.advance();
        if k < w.first_row + w.rows.len() {
            if let Some(m) = step.mocap.last() {
                last_pose = Some(relative(pose6(m.position_m, m.quat_wxyz), start));
            }
            out[current].push(Measured {
                targets: *targets,
                joints_rad: std::array::from_fn(|i| crate::protocol::joint(&calib[i]).angle(step.telemetry.positions[i])),
                current_a: step.telemetry.current_a,
                supply_v: step.telemetry.supply_v,
                pose: last_pose,
            });
        }
    }
    Ok(out)
}

/// Each row's command's timing ([`Logged`]) from the first telemetry that
/// acknowledges it (`last_cmd_seq` at or past its `seq`), with that telemetry's `frame_wait_us`
/// where it names the command; none at all if no telemetry reports a wait.
pub(super) fn frame_waits(rec: &Recording) -> Option<Vec<Logged>> {
    if !rec.rows.iter().any(|r| r.telemetry.frame_wait_us.is_some()) {
        return None;
    }
    let mut r = 0;
    let timing = rec.rows.iter().enumerate().map(|(k, row)| {
        r = r.max(k);
        while rec.rows.get(r).is_some_and(|t| t.telemetry.last_cmd_seq < row.cmd.seq) {
            r += 1;
        }
        match rec.rows.get(r).map(|t| &t.telemetry) {
            Some(t) if t.last_cmd_seq == row.cmd.seq => match t.frame_wait_us {
                Some(us) if us.is_finite() && us >= 0.0 => Logged::Wait(f64::from(us) * 1e-6),
                _ => Logged::Unknown,
            },
            Some(_) => Logged::Superseded(r - k),
            None => Logged::Unknown,
        }
    });
    Some(timing.collect())
}

/// Measures each window's [`Window::spread`]: `draws` replays of the recording in a twin of
/// `config` and `model` with its own random command timing, one seed each, compared pairwise.
pub fn measure_spread(windows: &mut [Window], commands: &[[f32; NUM_SERVOS]], config: &TwinConfig, model: &RobotModel, draws: usize) -> Result<(), SimError> {
    let seeds: Vec<u64> = (0..draws as u64).map(|j| config.seed.wrapping_add(1 + j)).collect();
    let shared: &[Window] = windows;
    let drawn = |seed: &u64| replay(shared, commands, &TwinConfig { seed: *seed, ..config.clone() }, model, Timing::Drawn);
    let mut replays = super::in_parallel(&seeds, drawn).into_iter().collect::<Result<Vec<_>, _>>()?;
    for r in replays.iter_mut().flatten() {
        smooth(r, SMOOTHING);
    }
    for (k, w) in windows.iter_mut().enumerate() {
        let mut sums = ErrorSums::default();
        for a in 0..replays.len() {
            for b in a + 1..replays.len() {
                let drawn = Window { rows: replays[a][k].clone(), spread: [0.0; super::problem::NUM_SIGNALS], ..w.clone() };
                sums.add(&errors(&drawn, &replays[b][k]));
            }
        }
        w.spread = std::array::from_fn(|s| if sums.count[s] > 0 { sums.sum_sq[s] / sums.count[s] as f64 / 2.0 } else { 0.0 });
    }
    Ok(())
}
