//! One exchange with the robot (a command out, the telemetry that answers it in), riding out
//! outages of the link, and the sample it gives: the newest usable mocap frame with the
//! telemetry's time.

use std::time::{Duration, Instant};

use anyhow::Result;
use quaid_robot::{Inbound, LinkError, ServoCommand};

use super::pose::{Sample, pose};
use super::robot::{Readback, RobotEnv};
use crate::LearnerError;

/// How often a wait for a silent robot says so.
const WAIT_REPORT_EVERY: Duration = Duration::from_secs(5);

impl RobotEnv {
    /// Sends the filtered targets and waits for the telemetry that answers them.
    /// One exchange; while the link is down or silent (broker restarting, WiFi gone, robot
    /// offline), it keeps trying — a command per attempt, each waiting the telemetry timeout —
    /// until the robot answers again or `link.outage_limit_s` has passed. Returns whether an
    /// outage was ridden out.
    pub(super) fn exchange_through_outages(&mut self) -> Result<(Inbound, bool)> {
        let is_outage = |e: &anyhow::Error| matches!(e.downcast_ref::<LearnerError>(), Some(LearnerError::Link(LinkError::Down(_) | LinkError::Timeout(_))));
        let silent_since = Instant::now();
        let first = match self.exchange() {
            Ok(inbound) => return Ok((inbound, false)),
            Err(e) if self.outage_limit.is_zero() || !is_outage(&e) => return Err(e),
            Err(e) => e,
        };
        let began = Instant::now();
        let mut reported: Option<Instant> = None;
        loop {
            self.check_stop()?;
            // Say at once, then every few seconds, what is waited for and for how long it will be.
            if reported.is_none_or(|r| r.elapsed() >= WAIT_REPORT_EVERY) {
                reported = Some(Instant::now());
                eprintln!(
                    "waiting for {}: no telemetry for {:.0} s (outage limit {:.0} s; Ctrl-C stops and saves)",
                    self.robot_name,
                    silent_since.elapsed().as_secs_f64(),
                    self.outage_limit.as_secs_f64()
                );
            }
            let attempt = Instant::now();
            match self.exchange() {
                Ok(mut inbound) => {
                    // Commands sent into the outage may be answered late, one sample each: read
                    // up to the one that answers the newest, so that nothing lags behind.
                    while inbound.telemetry.last_cmd_seq < self.state.seq {
                        match self.link.next(self.timeout) {
                            Ok(newer) => inbound = newer,
                            Err(_) => break,
                        }
                    }
                    self.state.counters.outages += 1;
                    self.state.counters.outage_s += began.elapsed().as_secs_f64();
                    self.state.counters.outage_max_s = self.state.counters.outage_max_s.max(began.elapsed().as_secs_f64());
                    return Ok((inbound, true));
                }
                Err(e) if !is_outage(&e) => return Err(e),
                Err(e) if began.elapsed() >= self.outage_limit => {
                    return Err(e.context(format!("the link stayed down for {:.0} s (link.outage_limit_s; first: {first:#})", began.elapsed().as_secs_f64())));
                }
                // A link that fails at once (not connected) is asked again at most 5× a second.
                Err(_) => std::thread::sleep(Duration::from_millis(200).saturating_sub(attempt.elapsed())),
            }
        }
    }

    fn exchange(&mut self) -> Result<Inbound> {
        self.state.seq += 1;
        let cmd = ServoCommand { seq: self.state.seq, t_us: self.clock.elapsed().as_micros() as u64, targets: self.state.targets };
        self.link.send(&cmd).map_err(LearnerError::Link)?;
        let inbound = self.link.next(self.timeout).map_err(LearnerError::Link)?;
        if inbound.telemetry.last_cmd_seq != self.state.seq {
            self.state.counters.unacknowledged += 1;
        }
        Ok(inbound)
    }

    pub(super) fn sample(&mut self, inbound: &Inbound) -> Result<Sample> {
        self.readback = Some(Readback { positions: inbound.telemetry.positions, current_a: inbound.telemetry.current_a });
        // The newest usable frame; a non-finite one is counted and never used.
        let mut fresh = None;
        for frame in inbound.mocap.iter().rev() {
            match pose(frame) {
                Ok(p) => {
                    fresh = Some(p);
                    break;
                }
                Err(_) => self.state.counters.mocap_rejected += 1,
            }
        }
        let pose = fresh.or_else(|| {
            self.state.counters.mocap_missing += 1;
            self.state.last.map(|s| (s.xy, s.yaw, s.roll))
        });
        let Some((xy, yaw, roll)) = pose else { return Err(LearnerError::NoMocap.into()) };
        Ok(Sample { t_us: inbound.telemetry.t_us, xy, yaw, roll })
    }
}
