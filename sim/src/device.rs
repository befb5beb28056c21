//! The twin as a networked robot: the device side of robot/PROTOCOL.md over MQTT.
//!
//! It subscribes to `cmd` and `estop`, applies what passes every check, publishes telemetry,
//! mocap and interventions, keeps a retained `status` (last will: offline), runs the command
//! watchdog and honours the e-stop. Every rule of the protocol is quaid-core's
//! (`quaid_core::Device`, the robot's behaviour the firmware runs too): this loop keeps the
//! twin's physics, its clock and the broker I/O. Two clocks:
//! - **lockstep**: one control period per applied command, as fast as commands come;
//!   deterministic (the telemetry and mocap are those of the in-process twin, bit for bit).
//!   Time stands still between commands, so only `seq` decides staleness.
//! - **real time**: the twin advances with the wall clock and publishes at its control rate,
//!   through a WiFi-like delay line (latency, jitter, loss) in both directions.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use quaid_core::{Drive, Refusal};
use quaid_robot::mqtt::{BrokerConfig, Endpoint, EndpointStats, QoS, Received, Topics, check_robot_id};
use quaid_robot::wire::WireMessage;
use quaid_robot::{LinkError, ServoCommand, Status};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{DeviceConfig, Twin};

/// How the device's time advances.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    Lockstep,
    Realtime,
}

/// The stream limits of robot/PROTOCOL.md, the core's.
pub use quaid_core::{EPOCH_MEMORY, MAX_SEQ_JUMP};

/// What a message did to the robot (broker-free: the twin's loop, and the test that feeds the
/// same stream to the twin's and the firmware's use of the core, read it).
#[derive(Clone, Debug, PartialEq)]
pub enum Handled {
    /// A command to apply (its targets passed every check).
    Command(ServoCommand),
    /// An e-stop applied: engaged or released.
    Estop(bool),
    Refused(Refusal),
    /// Not on `cmd` or `estop`.
    Ignored,
}

/// The core's settings for the twin's `[device]` and clock.
pub fn core_config(cfg: &DeviceConfig, clock: Clock) -> quaid_core::Config {
    crate::protocol::device_config(cfg, clock == Clock::Lockstep)
}

/// Hands a message to the core at the robot's time `now_us`; logs the first refusal of each
/// codec kind (later ones are only counted, in the status).
pub fn handle(core: &mut quaid_core::Device, topics: &Topics, topic: &str, payload: &[u8], now_us: u64) -> Handled {
    let out = if topic == topics.cmd {
        match core.command(payload, now_us) {
            Ok(c) => Handled::Command(ServoCommand { seq: c.seq, t_us: c.t_us, targets: c.targets }),
            Err(r) => Handled::Refused(r),
        }
    } else if topic == topics.estop {
        match core.estop(payload) {
            Ok(engaged) => Handled::Estop(engaged),
            Err(r) => Handled::Refused(r),
        }
    } else {
        Handled::Ignored
    };
    if let Handled::Refused(r @ Refusal::Rejected(rejected)) = &out
        && core.first_of_its_kind(r)
    {
        eprintln!("quaid: refused a payload ({rejected}); further refusals of this kind are only counted");
    }
    out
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
    /// The robot's behaviour: every rule of the protocol.
    core: quaid_core::Device,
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
    let endpoint = Endpoint::connect(broker, &format!("quaid-{robot}-robot"), &subs, Some((&topics.status, quaid_core::LAST_WILL.to_vec())))?;
    let mut net = ChaCha8Rng::seed_from_u64(twin.config().seed);
    net.set_stream(6);
    let cfg = twin.config().device.clone();
    let mut device = Device {
        core: quaid_core::Device::new(core_config(&cfg, clock)),
        cfg,
        twin,
        endpoint,
        topics,
        clock,
        epoch: Instant::now(),
        net,
        inbox: VecDeque::new(),
        outbox: VecDeque::new(),
    };
    device.serve(stop);
    let (endpoint, refused) = (device.endpoint.stats(), device.endpoint.refusals());
    Ok(DeviceReport { status: crate::protocol::robot_status(device.core.status()), twin: device.twin, endpoint, refused })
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
            let watchdog = self.core.watchdog_deadline_us().map(|us| self.epoch + Duration::from_micros(us));
            for at in [watchdog, self.inbox.front().map(|m| m.at), self.outbox.front().map(|m| m.at)].into_iter().flatten() {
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
            if self.core.poll(self.device_us()) {
                // The watchdog tripped: hold or limp, and say so at once.
                self.twin.set_limp(self.core.limp());
                self.publish_status(true);
            }
            self.publish_status(false);
        }
        // A clean stop says so itself (a crash leaves it to the last will).
        self.core.shut_down();
        self.publish_status(true);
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
        let now_us = self.device_us();
        match handle(&mut self.core, &self.topics, &m.topic, &m.payload, now_us) {
            Handled::Command(cmd) => {
                if let Err(e) = self.twin.command(&cmd) {
                    // Unreachable: the core refuses whatever the twin would (tests/tests/core_parity.rs).
                    eprintln!("quaid twin: the core applied a command the twin refuses: {e}");
                }
                // An applied command resumes from a limp watchdog.
                self.twin.set_limp(self.core.limp());
                if self.clock == Clock::Lockstep {
                    self.step();
                }
            }
            Handled::Estop(_) => self.twin.set_limp(self.core.limp()),
            Handled::Refused(_) | Handled::Ignored => {}
        }
        debug_assert_eq!(self.core.drive() == Drive::Limp, self.twin.is_limp());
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
        let mut buf = [0u8; quaid_core::encode::MAX_ENCODED_BYTES];
        let telemetry = crate::protocol::core_telemetry(&out.telemetry);
        let payload = telemetry.encode(&mut buf).map(<[u8]>::to_vec).unwrap_or_else(|_| out.telemetry.encode());
        self.emit(self.topics.telemetry.clone(), QoS::AtMostOnce, payload);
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

    /// Publishes the retained status when the core says it is due, or when forced.
    fn publish_status(&mut self, force: bool) {
        let now_us = self.device_us();
        if !force && !self.core.status_due(now_us) {
            return;
        }
        let status = self.core.next_status(now_us, self.endpoint.stats().inbound_dropped);
        let mut buf = [0u8; quaid_core::encode::MAX_ENCODED_BYTES];
        let payload = status.encode(&mut buf).map(<[u8]>::to_vec).unwrap_or_else(|_| crate::protocol::robot_status(&status).encode());
        let _ = self.endpoint.publish(&self.topics.status, QoS::AtLeastOnce, true, payload);
    }
}

#[cfg(test)]
mod tests {
    //! The stream rules' own tests are the core's (robot/core/src/streams.rs); the protocol over
    //! a broker is tested in tests/tests/mqtt_*.rs. Here: how the twin hands messages to the core.
    use super::*;

    #[test]
    fn handle_routes_cmd_and_estop_to_the_core_and_ignores_other_topics() {
        let topics = Topics::new("twin-0");
        let mut core = quaid_core::Device::new(core_config(&crate::TwinConfig::from_toml_str("", "<test>", ".".into()).unwrap().device, Clock::Realtime));
        let cmd = br#"{"v":2,"epoch":3,"seq":1,"t_us":0,"targets":[0.5,0,0,0,0,0,0,0]}"#;
        assert_eq!(handle(&mut core, &topics, &topics.cmd, cmd, 0), Handled::Command(ServoCommand { seq: 1, t_us: 0, targets: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }));
        assert_eq!(handle(&mut core, &topics, &topics.telemetry, cmd, 0), Handled::Ignored);
        assert_eq!(handle(&mut core, &topics, &topics.estop, br#"{"v":2,"seq":1,"t_us":0,"engaged":true}"#, 0), Handled::Estop(true));
        assert_eq!(handle(&mut core, &topics, &topics.cmd, cmd, 0), Handled::Refused(Refusal::Estopped));
        assert!(matches!(handle(&mut core, &topics, &topics.cmd, b"{", 0), Handled::Refused(Refusal::Rejected(_))));
        assert_eq!(core.status().rejected.malformed, 1);
    }
}
