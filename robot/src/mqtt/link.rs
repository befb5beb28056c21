//! The trainer's side of a robot (hardware or `quaid twin`) over MQTT: commands out, telemetry,
//! mocap, events and status in, stale and repeated input dropped and counted.

use std::time::{Duration, Instant};

use super::{BrokerConfig, Endpoint, EndpointStats, QoS, Received, Topics, check_robot_id, count_reject, draw_epoch};
use crate::wire::WireMessage;
use crate::{EStop, EpochCommand, Inbound, Intervention, Link, LinkError, MocapPose, RejectCounts, RobotState, ServoCommand, Status, Telemetry};

/// What the trainer's link counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub commands_sent: u64,
    /// Telemetry samples dropped because their `seq` or `t_us` did not advance.
    pub stale_telemetry: u64,
    /// Mocap frames dropped because their frame number did not advance.
    pub stale_mocap: u64,
    /// Inbound payloads the codec refused, per kind.
    pub rejected: RejectCounts,
    pub endpoint: EndpointStats,
}

/// The trainer's side of a robot (hardware or `quaid twin`) over MQTT.
pub struct MqttLink {
    endpoint: Endpoint,
    topics: Topics,
    robot: String,
    last_telemetry: Option<(u64, u64)>,
    last_mocap_seq: u64,
    last_event_seq: u64,
    last_acked: u64,
    mocap: Vec<MocapPose>,
    events: Vec<Intervention>,
    /// A fresh sample read by `wait_status`, returned by the next `next`.
    pending: Option<Telemetry>,
    status: Option<Status>,
    estop_seq: u64,
    /// This link's command stream (PROTOCOL.md, "Streams"): in every command and e-stop.
    epoch: u64,
    /// The broker connection (`EndpointStats::connects`) whose first command went out as QoS 1,
    /// a probe of our right to publish commands: the broker answers a refused one.
    probed: u64,
    clock: Instant,
    stats: LinkStats,
    /// The login, to name it when the robot answers none of our commands.
    username: Option<String>,
}

impl MqttLink {
    /// Connects as `quaid-{robot}-trainer` and subscribes to the robot's streams.
    pub fn connect(broker: &BrokerConfig, robot: &str) -> Result<Self, LinkError> {
        check_robot_id(robot).map_err(|message| LinkError::Config { origin: "the robot id".into(), message })?;
        let topics = Topics::new(robot);
        let subs = [
            (topics.telemetry.as_str(), QoS::AtMostOnce),
            (topics.mocap.as_str(), QoS::AtMostOnce),
            (topics.status.as_str(), QoS::AtLeastOnce),
            (topics.event.as_str(), QoS::AtLeastOnce),
        ];
        let endpoint = Endpoint::connect(broker, &format!("quaid-{robot}-trainer"), &subs, None)?;
        Ok(Self {
            endpoint,
            topics,
            robot: robot.to_string(),
            last_telemetry: None,
            last_mocap_seq: 0,
            last_event_seq: 0,
            last_acked: 0,
            mocap: Vec::new(),
            events: Vec::new(),
            pending: None,
            status: None,
            estop_seq: 0,
            epoch: draw_epoch()?,
            probed: 0,
            clock: Instant::now(),
            stats: LinkStats::default(),
            username: broker.username.clone(),
        })
    }

    /// `seq` of the last command the robot reported applied (telemetry's `last_cmd_seq`).
    pub fn last_acked(&self) -> u64 {
        self.last_acked
    }

    /// Waits until telemetry acknowledges command `seq` (or a later one); returns that sample
    /// with the mocap frames and events gathered on the way.
    pub fn wait_ack(&mut self, seq: u64, timeout: Duration) -> Result<Inbound, LinkError> {
        let deadline = Instant::now() + timeout;
        let (mut mocap, mut events) = (Vec::new(), Vec::new());
        loop {
            let mut inbound = self.next(deadline.saturating_duration_since(Instant::now()))?;
            mocap.append(&mut inbound.mocap);
            events.append(&mut inbound.events);
            if inbound.telemetry.last_cmd_seq >= seq {
                return Ok(Inbound { telemetry: inbound.telemetry, mocap, events });
            }
        }
    }

    /// The robot's last retained status seen (its counters, watchdog, online or offline).
    pub fn robot_status(&self) -> Option<Status> {
        self.status
    }

    /// Reads what arrives for up to `timeout` until the robot's status satisfies `until`;
    /// returns the last status seen. Telemetry read meanwhile is kept for `next` (the newest).
    pub fn wait_status(&mut self, timeout: Duration, until: impl Fn(&Status) -> bool) -> Option<Status> {
        let deadline = Instant::now() + timeout;
        while !self.status.as_ref().is_some_and(&until) {
            let m = self.endpoint.recv_timeout(deadline.saturating_duration_since(Instant::now()))?;
            if let Some(telemetry) = self.handle(m) {
                self.pending = Some(telemetry);
            }
        }
        self.status
    }

    /// Engages or releases the robot's e-stop (retained, QoS 1).
    pub fn set_estop(&mut self, engaged: bool) -> Result<(), LinkError> {
        self.estop_seq += 1;
        let msg = EStop { epoch: Some(self.epoch), seq: self.estop_seq, t_us: self.clock.elapsed().as_micros() as u64, engaged };
        self.endpoint.publish(&self.topics.estop, QoS::AtLeastOnce, true, msg.encode())?;
        Ok(())
    }

    pub fn stats(&self) -> LinkStats {
        LinkStats { endpoint: self.endpoint.stats(), ..self.stats }
    }

    /// The broker's refusals of our publishes, one per topic (PROTOCOL.md, "Access").
    pub fn refusals(&self) -> Vec<String> {
        self.endpoint.refusals()
    }

    /// The epoch this link's commands and e-stops carry.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// Files one message; returns a telemetry sample that is new.
    fn handle(&mut self, m: Received) -> Option<Telemetry> {
        let t = &self.topics;
        if m.topic == t.telemetry {
            let tel = self.decode::<Telemetry>(&m.payload)?;
            let restarted = tel.seq == 1 && self.last_telemetry.is_some_and(|(s, _)| s != 1);
            if let Some((seq, t_us)) = self.last_telemetry
                && !restarted
                && (tel.seq <= seq || tel.t_us < t_us)
            {
                self.stats.stale_telemetry += 1;
                return None;
            }
            self.last_telemetry = Some((tel.seq, tel.t_us));
            self.last_acked = tel.last_cmd_seq;
            return Some(tel);
        } else if m.topic == t.mocap {
            let pose = self.decode::<MocapPose>(&m.payload)?;
            if pose.seq <= self.last_mocap_seq {
                self.stats.stale_mocap += 1;
            } else {
                self.last_mocap_seq = pose.seq;
                self.mocap.push(pose);
            }
        } else if m.topic == t.event {
            let event = self.decode::<Intervention>(&m.payload)?;
            // QoS 1 may deliver twice.
            if event.seq > self.last_event_seq {
                self.last_event_seq = event.seq;
                self.events.push(event);
            }
        } else if m.topic == t.status {
            self.status = Some(self.decode::<Status>(&m.payload)?);
        }
        None
    }

    fn decode<T: WireMessage>(&mut self, payload: &[u8]) -> Option<T> {
        T::decode(payload).map_err(|e| count_reject(&mut self.stats.rejected, e.kind, &e.to_string())).ok()
    }
}

impl Link for MqttLink {
    /// Publishes the command in this link's epoch: QoS 0, but the first after each connection
    /// QoS 1 (a broker answers a refused QoS 1 publish; a duplicate is dropped by its `seq`). A
    /// command that would fail the robot's checks is refused here; a command lost on the way
    /// shows as a missing acknowledgement.
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), LinkError> {
        cmd.check().map_err(|e| LinkError::Refused(e.to_string()))?;
        let connects = self.endpoint.stats().connects;
        let qos = if connects == self.probed { QoS::AtMostOnce } else { QoS::AtLeastOnce };
        let msg = EpochCommand { epoch: self.epoch, command: cmd.clone() };
        if self.endpoint.publish(&self.topics.cmd, qos, false, msg.encode())? {
            self.probed = connects;
        }
        self.stats.commands_sent += 1;
        Ok(())
    }

    /// The next fresh telemetry sample, with the mocap frames and events that arrived before it.
    fn next(&mut self, timeout: Duration) -> Result<Inbound, LinkError> {
        let deadline = Instant::now() + timeout;
        if let Some(telemetry) = self.pending.take() {
            return Ok(Inbound { telemetry, mocap: std::mem::take(&mut self.mocap), events: std::mem::take(&mut self.events) });
        }
        let offline = |robot: &str| LinkError::Down(format!("robot `{robot}` is offline (its status is its last will)"));
        loop {
            self.endpoint.check_alive()?;
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(m) = self.endpoint.recv_timeout(left) else {
                return Err(match self.endpoint.connection() {
                    (false, Some(e)) => LinkError::Down(format!("not connected to the broker: {e}")),
                    _ if self.status.is_some_and(|s| s.state == RobotState::Offline) => offline(&self.robot),
                    // Online, commanded, and never a word back: most likely the broker drops our
                    // commands (it says so to the QoS 1 probe; a QoS 0 command is dropped silently).
                    _ if self.last_telemetry.is_none() && self.stats.commands_sent > 0 && self.status.is_some_and(|s| s.state == RobotState::Online) => {
                        let login = self.username.as_deref().unwrap_or("(anonymous)");
                        let why = match self.endpoint.refusal(&self.topics.cmd) {
                            Some(refused) => format!("{refused} (login `{login}`)"),
                            None => format!("may login `{login}` publish to {}? A broker drops what its ACL forbids, and tells only a QoS 1 publisher", self.topics.cmd),
                        };
                        LinkError::Refused(format!("robot `{}` is online but answered none of {} command(s): {why}", self.robot, self.stats.commands_sent))
                    }
                    _ => LinkError::Timeout(timeout),
                });
            };
            let is_status = m.topic == self.topics.status;
            if let Some(telemetry) = self.handle(m) {
                return Ok(Inbound { telemetry, mocap: std::mem::take(&mut self.mocap), events: std::mem::take(&mut self.events) });
            }
            if is_status && self.status.is_some_and(|s| s.state == RobotState::Offline) {
                return Err(offline(&self.robot));
            }
        }
    }
}
