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

use quaid_robot::mqtt::{BrokerConfig, Endpoint, EndpointStats, QoS, Received, Topics, check_robot_id, count_reject};
use quaid_robot::wire::{self, WireMessage};
use quaid_robot::{EStop, EpochCommand, LinkError, RobotState, Status, WatchdogState};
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

/// How many bound epochs the robot remembers (a firmware-sized ring): an epoch bound before is
/// never bound again while it is among the last this many.
pub const EPOCH_MEMORY: usize = 16;

/// The stream rules of robot/PROTOCOL.md ("Streams"): which trainer stream (epoch) the robot is
/// bound to, and the `seq`s seen in it, so that nothing of an earlier stream is ever applied.
#[derive(Default)]
struct Streams {
    /// Epochs bound since boot, the bound one last.
    bound: VecDeque<u64>,
    /// `seq` of the last applied command of the bound epoch (0: none yet).
    last_cmd: u64,
    /// Highest e-stop `seq` seen in the bound epoch, engages included.
    last_estop: u64,
    /// Highest engage `seq` per epoch never bound (its first release must be above it).
    engaged_unbound: VecDeque<(u64, u64)>,
}

/// Why a command is not applied.
#[derive(Debug, PartialEq)]
enum Refusal {
    WrongEpoch,
    OutOfOrder,
}

impl Streams {
    fn current(&self) -> Option<u64> {
        self.bound.back().copied()
    }

    fn bind(&mut self, epoch: u64) {
        if self.bound.len() == EPOCH_MEMORY {
            self.bound.pop_front();
        }
        self.bound.push_back(epoch);
        self.last_cmd = 0;
        self.last_estop = self.take_engaged(epoch);
    }

    fn take_engaged(&mut self, epoch: u64) -> u64 {
        let at = self.engaged_unbound.iter().position(|(e, _)| *e == epoch);
        at.and_then(|i| self.engaged_unbound.remove(i)).map_or(0, |(_, seq)| seq)
    }

    /// Whether a command may be applied; `Ok(true)`: it started a new stream (bound its epoch).
    /// The caller reports an applied one with [`Streams::applied`].
    fn admit(&mut self, epoch: u64, seq: u64) -> Result<bool, Refusal> {
        let new = self.current() != Some(epoch);
        if new {
            if self.bound.contains(&epoch) {
                return Err(Refusal::WrongEpoch);
            }
            self.bind(epoch);
        }
        // Behind the last applied one, or implausibly far ahead of it (a corrupt counter must
        // not push `last_cmd` past every later command).
        if seq <= self.last_cmd || (self.last_cmd > 0 && seq - self.last_cmd > MAX_SEQ_JUMP) {
            return Err(Refusal::OutOfOrder);
        }
        Ok(new)
    }

    fn applied(&mut self, seq: u64) {
        self.last_cmd = seq;
    }

    /// Whether an e-stop is applied: an engage always, a release only with the bound epoch (or
    /// one never bound, which it binds) and a `seq` above every e-stop `seq` seen in it.
    fn estop(&mut self, e: &EStop) -> bool {
        let Some(epoch) = e.epoch else { return e.engaged };
        if self.current() == Some(epoch) {
            let fresh = e.seq > self.last_estop;
            self.last_estop = self.last_estop.max(e.seq);
            return e.engaged || fresh;
        }
        if self.bound.contains(&epoch) {
            return e.engaged;
        }
        let engaged_at = self.take_engaged(epoch);
        if e.engaged || e.seq <= engaged_at {
            if self.engaged_unbound.len() == EPOCH_MEMORY {
                self.engaged_unbound.pop_front();
            }
            self.engaged_unbound.push_back((epoch, engaged_at.max(e.seq)));
            return e.engaged;
        }
        self.bind(epoch);
        self.last_estop = e.seq;
        true
    }
}

/// What the device has done, returned when it stops (with the twin, for tests and reports).
pub struct DeviceReport {
    pub status: Status,
    pub twin: Twin,
    /// Its broker connection's counters (publishes the broker refused among them).
    pub endpoint: EndpointStats,
    /// The warnings it printed about publishes the broker refused, one per topic.
    pub refused: Vec<String>,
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
    streams: Streams,
    /// The arrival time of the last applied command.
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
    let subs = [(topics.cmd.as_str(), QoS::AtMostOnce), (topics.estop.as_str(), QoS::AtLeastOnce)];
    let endpoint = Endpoint::connect(broker, &format!("quaid-{robot}-robot"), &subs, Some((&topics.status, wire::last_will())))?;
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
        streams: Streams::default(),
        last_command_at: None,
        min_delay_us: None,
        estop: false,
        net,
        inbox: VecDeque::new(),
        outbox: VecDeque::new(),
    };
    device.serve(stop);
    let (endpoint, refused) = (device.endpoint.stats(), device.endpoint.refusals());
    Ok(DeviceReport { status: device.status, twin: device.twin, endpoint, refused })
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
            match EpochCommand::decode(&m.payload) {
                Ok(cmd) => self.command(cmd),
                Err(e) => self.rejected(e),
            }
        } else if m.topic == self.topics.estop {
            match EStop::decode(&m.payload) {
                Ok(e) if self.streams.estop(&e) => self.set_estop(e.engaged),
                Ok(_) => {
                    self.status.commands.releases_refused += 1;
                    self.status_dirty = true;
                }
                Err(e) => self.rejected(e),
            }
        }
    }

    fn rejected(&mut self, e: quaid_robot::wire::Rejected) {
        count_reject(&mut self.status.rejected, e.kind, &e.to_string());
        self.status_dirty = true;
    }

    /// A command that passed the codec: applied only if not e-stopped, of the bound stream (or a
    /// new one), in order and fresh.
    fn command(&mut self, EpochCommand { epoch, command: cmd }: EpochCommand) {
        self.status_dirty = true;
        if self.estop {
            self.status.commands.estopped += 1;
            return;
        }
        match self.streams.admit(epoch, cmd.seq) {
            // A new trainer stream: its clock is another one.
            Ok(true) => self.min_delay_us = None,
            Ok(false) => {}
            Err(Refusal::WrongEpoch) => {
                self.status.commands.wrong_epoch += 1;
                return;
            }
            Err(Refusal::OutOfOrder) => {
                self.status.commands.out_of_order += 1;
                return;
            }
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
        self.streams.applied(cmd.seq);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn estop(epoch: Option<u64>, seq: u64, engaged: bool) -> EStop {
        EStop { epoch, seq, t_us: 0, engaged }
    }

    #[test]
    fn a_release_after_a_higher_seq_engage_is_refused() {
        let mut s = Streams::default();
        assert_eq!(s.admit(7, 1), Ok(true));
        assert!(s.estop(&estop(Some(7), wire::MAX_COUNTER, true)));
        assert!(!s.estop(&estop(Some(7), 2, false)));
        // The same before the epoch is bound: the engage is remembered for its epoch.
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(8), wire::MAX_COUNTER, true)));
        assert!(!s.estop(&estop(Some(8), 2, false)));
        assert!(!s.estop(&estop(Some(8), 1, false)));
    }

    #[test]
    fn a_replayed_old_release_is_refused() {
        let mut s = Streams::default();
        assert_eq!(s.admit(1, 1), Ok(true));
        assert!(s.estop(&estop(Some(1), 1, true)));
        assert!(s.estop(&estop(Some(1), 2, false)));
        // Replayed in its own epoch: not above the e-stops seen.
        assert!(!s.estop(&estop(Some(1), 2, false)));
        // A new trainer takes over; the old one's release, replayed with a higher seq, is refused.
        assert_eq!(s.admit(2, 1), Ok(true));
        assert!(s.estop(&estop(Some(2), 1, true)));
        assert!(!s.estop(&estop(Some(1), 3, false)));
        assert!(s.estop(&estop(Some(2), 2, false)));
    }

    #[test]
    fn a_replayed_old_stream_from_seq_1_is_refused() {
        let mut s = Streams::default();
        for seq in 1..=5 {
            assert!(s.admit(1, seq).is_ok());
            s.applied(seq);
        }
        assert_eq!(s.admit(2, 1), Ok(true));
        s.applied(1);
        for seq in 1..=5 {
            assert_eq!(s.admit(1, seq), Err(Refusal::WrongEpoch));
        }
        // In the bound epoch, a replayed seq 1 is only out of order.
        assert_eq!(s.admit(2, 1), Err(Refusal::OutOfOrder));
        assert_eq!(s.admit(2, 2), Ok(false));
    }

    #[test]
    fn a_new_epoch_binds_at_any_seq_and_the_ring_remembers_sixteen() {
        let mut s = Streams::default();
        // A resumed trainer, or a trainer going on after the robot rebooted: its seq is not 1.
        assert_eq!(s.admit(100, 5001), Ok(true));
        s.applied(5001);
        assert_eq!(s.admit(100, 5001 + MAX_SEQ_JUMP + 1), Err(Refusal::OutOfOrder));
        for epoch in 1..EPOCH_MEMORY as u64 {
            assert_eq!(s.admit(epoch, 1), Ok(true));
        }
        assert_eq!(s.admit(100, 5002), Err(Refusal::WrongEpoch));
        // Sixteen epochs later the first is forgotten (PROTOCOL.md says so).
        assert_eq!(s.admit(16, 1), Ok(true));
        assert_eq!(s.admit(100, 5002), Ok(true));
    }

    #[test]
    fn an_epoch_less_engage_is_applied_and_an_epoch_less_release_is_not() {
        let mut s = Streams::default();
        assert!(s.estop(&estop(None, 1, true)));
        assert!(!s.estop(&estop(None, 2, false)));
        // An engage of an earlier epoch is applied too (fail-safe); its release is not.
        assert_eq!(s.admit(1, 1), Ok(true));
        assert_eq!(s.admit(2, 1), Ok(true));
        assert!(s.estop(&estop(Some(1), 9, true)));
        assert!(!s.estop(&estop(Some(1), 10, false)));
    }

    #[test]
    fn a_trainer_may_release_before_its_first_command() {
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(3), 1, true)));
        assert!(s.estop(&estop(Some(3), 2, false)));
        assert_eq!(s.current(), Some(3));
        assert_eq!(s.admit(3, 1), Ok(false));
        // The release bound the epoch: nobody binds it again.
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(4), 1, false)));
        assert_eq!(s.admit(5, 1), Ok(true));
        assert_eq!(s.admit(4, 1), Err(Refusal::WrongEpoch));
    }
}
