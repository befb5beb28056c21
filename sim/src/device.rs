//! The twin as a networked robot: the device side of robot/PROTOCOL.md over MQTT.
//!
//! It subscribes to `cmd` and `estop`, applies what passes every check, publishes telemetry,
//! mocap and interventions, keeps a retained `status` (last will: offline), runs the command
//! watchdog and honours the e-stop. Two clocks:
//! - **lockstep**: one control period per applied command, as fast as commands come;
//!   deterministic (the telemetry and mocap are those of the in-process twin, bit for bit).
//!   Time stands still between commands, so only `seq` decides staleness.
//! - **real time**: the twin advances with the wall clock and publishes at its control rate,
//!   through a WiFi-like delay line (latency, jitter, loss) in both directions.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use quaid_robot::mqtt::{BrokerConfig, Endpoint, QoS, Received, Topics, check_robot_id, count_reject};
use quaid_robot::wire::WireMessage;
use quaid_robot::{EStop, LinkError, RobotState, ServoCommand, Status, WatchdogState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{DeviceConfig, SafeMode, Twin};

/// How the device's time advances.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    Lockstep,
    Realtime,
}

/// The most a command's `seq` may run ahead of the last applied one (≈ 14 h of commands at
/// 20 Hz; robot/PROTOCOL.md, "Robot-side safety").
pub const MAX_SEQ_JUMP: u64 = 1 << 20;

/// What the device has done, returned when it stops (with the twin, for tests and reports).
pub struct DeviceReport {
    pub status: Status,
    pub twin: Twin,
}

/// A message waiting in the emulated network.
struct InFlight<T> {
    at: Instant,
    item: T,
}

struct Outgoing {
    topic: String,
    qos: QoS,
    payload: Vec<u8>,
}

struct Device {
    twin: Twin,
    endpoint: Endpoint,
    topics: Topics,
    cfg: DeviceConfig,
    clock: Clock,
    epoch: Instant,
    status: Status,
    status_dirty: bool,
    last_status_at: Option<Instant>,
    /// `seq` of the last applied command and the arrival time of the last fresh one.
    last_seq: u64,
    last_command_at: Option<Instant>,
    /// Smallest (arrival − t_us) of this session: the clock offset plus the quickest delivery.
    min_delay_us: Option<i64>,
    estop: bool,
    net: ChaCha8Rng,
    inbox: VecDeque<InFlight<Received>>,
    outbox: VecDeque<InFlight<Outgoing>>,
}

/// Runs the device until `stop` is set: connects as `quaid-{robot}-robot` with its last will,
/// then serves the protocol. Returns an error only if the broker cannot be reached at start.
pub fn run(twin: Twin, broker: &BrokerConfig, robot: &str, clock: Clock, stop: &AtomicBool) -> Result<DeviceReport, LinkError> {
    check_robot_id(robot).map_err(LinkError::Down)?;
    let topics = Topics::new(robot);
    let will = Status { state: RobotState::Offline, ..Status::default() };
    let subs = [(topics.cmd.as_str(), QoS::AtMostOnce), (topics.estop.as_str(), QoS::AtLeastOnce)];
    let endpoint = Endpoint::connect(broker, &format!("quaid-{robot}-robot"), &subs, Some((&topics.status, will.encode())))?;
    let mut net = ChaCha8Rng::seed_from_u64(twin.config().seed);
    net.set_stream(6);
    let mut device = Device {
        cfg: twin.config().device.clone(),
        twin,
        endpoint,
        topics,
        clock,
        epoch: Instant::now(),
        status: Status { state: RobotState::Online, ..Status::default() },
        status_dirty: true,
        last_status_at: None,
        last_seq: 0,
        last_command_at: None,
        min_delay_us: None,
        estop: false,
        net,
        inbox: VecDeque::new(),
        outbox: VecDeque::new(),
    };
    device.serve(stop);
    Ok(DeviceReport { status: device.status, twin: device.twin })
}

impl Device {
    fn serve(&mut self, stop: &AtomicBool) {
        let period = Duration::from_secs_f64(self.twin.control_period_s());
        let mut next_tick = Instant::now() + period;
        while !stop.load(Ordering::Relaxed) && self.endpoint.check_alive().is_ok() {
            let now = Instant::now();
            let mut wake = now + Duration::from_millis(20);
            if self.clock == Clock::Realtime {
                wake = wake.min(next_tick);
            }
            for at in [self.watchdog_deadline(), self.inbox.front().map(|m| m.at), self.outbox.front().map(|m| m.at)].into_iter().flatten() {
                wake = wake.min(at);
            }
            if let Some(m) = self.endpoint.recv_timeout(wake.saturating_duration_since(now)) {
                match self.clock {
                    Clock::Lockstep => self.handle(m),
                    Clock::Realtime => {
                        if let Some(at) = self.network_delay() {
                            self.inbox.push_back(InFlight { at, item: m });
                        }
                    }
                }
            }
            let now = Instant::now();
            while self.inbox.front().is_some_and(|m| m.at <= now) {
                let Some(m) = self.inbox.pop_front() else { break };
                self.handle(m.item);
            }
            if self.clock == Clock::Realtime && now >= next_tick {
                self.step();
                next_tick += period;
                // Fell behind by more than a period (a stall): skip ahead rather than burst.
                if next_tick + period < now {
                    next_tick = now + period;
                }
            }
            while self.outbox.front().is_some_and(|m| m.at <= now) {
                let Some(m) = self.outbox.pop_front() else { break };
                self.publish_now(m.item);
            }
            self.check_watchdog(now);
            self.publish_status(now, false);
        }
        // A clean stop says so itself (a crash leaves it to the last will).
        self.status.state = RobotState::Offline;
        self.publish_status(Instant::now(), true);
    }

    fn device_us(&self) -> u64 {
        self.epoch.elapsed().as_micros() as u64
    }

    /// When a message sent now arrives through the emulated WiFi (`None`: lost).
    fn network_delay(&mut self) -> Option<Instant> {
        let n = &self.cfg.network;
        if n.loss > 0.0 && self.net.random::<f32>() < n.loss {
            return None;
        }
        let ms = n.latency_ms + if n.jitter_ms > 0.0 { n.jitter_ms * self.net.random::<f32>() } else { 0.0 };
        Some(Instant::now() + Duration::from_secs_f32(ms / 1000.0))
    }

    fn handle(&mut self, m: Received) {
        if m.topic == self.topics.cmd {
            match ServoCommand::decode(&m.payload) {
                Ok(cmd) => self.command(cmd),
                Err(e) => self.rejected(e),
            }
        } else if m.topic == self.topics.estop {
            match EStop::decode(&m.payload) {
                Ok(e) => self.set_estop(e.engaged),
                Err(e) => self.rejected(e),
            }
        }
    }

    fn rejected(&mut self, e: quaid_robot::wire::Rejected) {
        count_reject(&mut self.status.rejected, e.kind, &e.to_string());
        self.status_dirty = true;
    }

    /// A command that passed the codec: applied only if fresh, in order and not e-stopped.
    fn command(&mut self, cmd: ServoCommand) {
        self.status_dirty = true;
        if self.estop {
            self.status.commands.estopped += 1;
            return;
        }
        if cmd.seq == 1 {
            // A (re)started trainer: a new session.
            self.last_seq = 0;
            self.min_delay_us = None;
        }
        // Behind the last applied one, or implausibly far ahead of it (a corrupt counter must not
        // push `last_seq` past every later command): not applied.
        if cmd.seq <= self.last_seq || (self.last_seq > 0 && cmd.seq - self.last_seq > MAX_SEQ_JUMP) {
            self.status.commands.out_of_order += 1;
            return;
        }
        // Staleness by `t_us` needs a clock that runs while commands are late: the real-time
        // one. In lockstep the twin stands still between commands, so a late one is not stale.
        if self.clock == Clock::Realtime {
            let delay = self.device_us() as i64 - cmd.t_us as i64;
            let min = *self.min_delay_us.get_or_insert(delay);
            if delay - min > i64::from(self.cfg.stale_ms) * 1000 {
                self.status.commands.stale += 1;
                return;
            }
            self.min_delay_us = Some(min.min(delay));
        }
        if self.twin.command(&cmd).is_err() {
            // The codec checks what the twin checks; kept for safety, counted as out of range.
            self.status.rejected.out_of_range += 1;
            return;
        }
        self.status.commands.applied += 1;
        self.last_seq = cmd.seq;
        self.last_command_at = Some(Instant::now());
        self.status.last_command_us = self.device_us();
        if self.status.watchdog != WatchdogState::Ok {
            self.status.watchdog = WatchdogState::Ok;
            self.update_limp();
        }
        if self.clock == Clock::Lockstep {
            self.step();
        }
    }

    fn set_estop(&mut self, engaged: bool) {
        self.estop = engaged;
        self.status.state = if engaged { RobotState::Estopped } else { RobotState::Online };
        self.status_dirty = true;
        self.update_limp();
    }

    fn update_limp(&mut self) {
        // In lockstep no time passes until the next command, which resumes: a limp watchdog
        // is reported but leaves the twin alone (so that lockstep stays deterministic).
        let watchdog_limp = self.status.watchdog == WatchdogState::Limp && self.clock == Clock::Realtime;
        self.twin.set_limp((self.estop && self.cfg.estop == SafeMode::Limp) || watchdog_limp);
    }

    /// The watchdog is armed by the first applied command of the run.
    fn watchdog_deadline(&self) -> Option<Instant> {
        if self.status.watchdog != WatchdogState::Ok {
            return None;
        }
        self.last_command_at.map(|t| t + Duration::from_millis(u64::from(self.cfg.watchdog_ms)))
    }

    fn check_watchdog(&mut self, now: Instant) {
        if self.watchdog_deadline().is_some_and(|d| now >= d) {
            self.status.watchdog = match self.cfg.watchdog {
                SafeMode::Hold => WatchdogState::Hold,
                SafeMode::Limp => WatchdogState::Limp,
            };
            self.status.commands.watchdog_trips += 1;
            self.status.watchdog_tripped_us = self.device_us();
            self.update_limp();
            self.publish_status(now, true);
        }
    }

    /// One control period: mocap frames and interventions first, then the telemetry sample.
    fn step(&mut self) {
        let out = self.twin.advance();
        for pose in &out.mocap {
            self.emit(self.topics.mocap.clone(), QoS::AtMostOnce, pose.encode());
        }
        for event in &out.interventions {
            self.emit(self.topics.event.clone(), QoS::AtLeastOnce, event.encode());
        }
        self.emit(self.topics.telemetry.clone(), QoS::AtMostOnce, out.telemetry.encode());
    }

    fn emit(&mut self, topic: String, qos: QoS, payload: Vec<u8>) {
        let item = Outgoing { topic, qos, payload };
        match self.clock {
            Clock::Lockstep => self.publish_now(item),
            Clock::Realtime => {
                if let Some(at) = self.network_delay() {
                    self.outbox.push_back(InFlight { at, item });
                }
            }
        }
    }

    fn publish_now(&mut self, m: Outgoing) {
        // A full queue is counted by the endpoint; a stopped event loop ends the run.
        let _ = self.endpoint.publish(&m.topic, m.qos, false, m.payload);
    }

    /// Publishes the retained status when it changed (at most every 20 ms), when forced, and
    /// every `status_period_ms`.
    fn publish_status(&mut self, now: Instant, force: bool) {
        let since = self.last_status_at.map(|t| now.duration_since(t));
        let due = force
            || since.is_none_or(|s| {
                (self.status_dirty && s >= Duration::from_millis(20)) || s >= Duration::from_millis(u64::from(self.cfg.status_period_ms))
            });
        if !due {
            return;
        }
        self.status.seq += 1;
        self.status.t_us = self.device_us();
        self.status.commands.queue_dropped = self.endpoint.stats().inbound_dropped;
        self.status_dirty = false;
        self.last_status_at = Some(now);
        let _ = self.endpoint.publish(&self.topics.status, QoS::AtLeastOnce, true, self.status.encode());
    }
}
