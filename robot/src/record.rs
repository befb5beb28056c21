//! `quaid record`'s loop: the excitation plan sent over any link, one command per telemetry
//! sample, every exchange written to the recording as it happens. It stops early — the servos
//! sent back to the standing pose — when the body tilts beyond the limit, when the robot stops
//! applying commands (its e-stop), when the link fails, or when asked to.

use std::io::Write;
use std::time::{Duration, Instant};

use crate::excite::Segment;
use crate::recording::{Header, Row, Writer};
use crate::{Link, MocapPose, NUM_SERVOS, ServoCommand};

/// Consecutive samples acknowledging no recent command after which the robot is taken to
/// apply none (its e-stop is engaged, or it refuses this trainer's commands).
const UNACKNOWLEDGED_LIMIT: usize = 10;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordSummary {
    pub rows: usize,
    /// Why it stopped before the plan's end.
    pub stopped: Option<String>,
    /// Mocap frames that were not finite (dropped, counted).
    pub bad_mocap_frames: usize,
}

/// Body tilt of a mocap frame, degrees.
pub fn tilt_deg(pose: &MocapPose) -> f32 {
    let [_, x, y, _] = pose.quat_wxyz;
    (1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Runs `plan` over `link`, writing `header` and every row to `out`. `stop` is polled every
/// period; `progress` hears of each segment as it begins.
pub fn record<W: Write>(
    link: &mut dyn Link,
    plan: &[Segment],
    header: &Header,
    out: W,
    tilt_limit_deg: f32,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(usize, &str),
) -> std::io::Result<RecordSummary> {
    let mut writer = Writer::new(out, header)?;
    let mut summary = RecordSummary::default();
    let mut seq = 0u64;
    let mut unacknowledged = 0;
    let clock = Instant::now();
    let now_us = || clock.elapsed().as_micros() as u64;
    'plan: for (s, segment) in plan.iter().enumerate() {
        progress(s, &segment.name);
        for targets in &segment.targets {
            if stop() {
                summary.stopped = Some("stopped by the user".into());
                break 'plan;
            }
            seq += 1;
            let cmd = ServoCommand { seq, t_us: now_us(), targets: *targets };
            let inbound = match link.send(&cmd).and_then(|()| link.next(timeout)) {
                Ok(inbound) => inbound,
                Err(e) => {
                    summary.stopped = Some(format!("the link failed: {e}"));
                    break 'plan;
                }
            };
            let mut mocap = None;
            for frame in inbound.mocap.iter().rev() {
                if frame.position_m.iter().chain(&frame.quat_wxyz).all(|v| v.is_finite()) {
                    mocap = Some(*frame);
                    break;
                }
                summary.bad_mocap_frames += 1;
            }
            let t = &inbound.telemetry;
            let finite = t.positions.iter().chain(&t.current_a).all(|v| v.is_finite());
            if !finite {
                summary.stopped = Some(format!("telemetry {} is not finite: {:?} / {:?}", t.seq, t.positions, t.current_a));
                break 'plan;
            }
            let row = Row { segment: s, cmd, telemetry: inbound.telemetry.clone(), mocap, events: inbound.events.clone() };
            writer.row(&row)?;
            summary.rows += 1;
            if let Some(tilt) = mocap.as_ref().map(tilt_deg).filter(|&t| t > tilt_limit_deg) {
                summary.stopped = Some(format!("the body tilted {tilt:.0}° (tilt_limit_deg {tilt_limit_deg}) in segment `{}`", segment.name));
                break 'plan;
            }
            if let Some(e) = inbound.events.first() {
                summary.stopped = Some(format!("an intervention ({:?}) in segment `{}`", e.kind, segment.name));
                break 'plan;
            }
            unacknowledged = if row.telemetry.last_cmd_seq + 5 < seq { unacknowledged + 1 } else { 0 };
            if unacknowledged >= UNACKNOWLEDGED_LIMIT {
                summary.stopped = Some(format!("the robot applied no command for {UNACKNOWLEDGED_LIMIT} periods (its e-stop engaged?) in segment `{}`", segment.name));
                break 'plan;
            }
        }
    }
    if summary.stopped.is_some() {
        // Back to the standing pose, without waiting for an answer.
        let _ = link.send(&ServoCommand { seq: seq + 1, t_us: now_us(), targets: [0.0; NUM_SERVOS] });
    }
    writer.finish(summary.stopped.clone())?;
    Ok(summary)
}
