//! MQTT transport (feature `mqtt`): a broker connection whose event loop runs on its own thread,
//! and the trainer's [`Link`] over it ([`MqttLink`]). The robot side (the twin as a device) uses
//! the same [`Endpoint`].
//!
//! What rumqttc leaves to us, and how it is done here:
//! - One thread owns the rumqttc `Connection` and only moves packets: incoming publishes go into a
//!   bounded queue (`try_send`; a full queue drops and counts), nothing it calls can block.
//! - Persistent session (`clean_session = false`) with the protocol's fixed client id; rumqttc
//!   does not resubscribe, so the thread subscribes whenever a ConnAck says no session present.
//! - No per-message delivery confirmation (and QoS 1 queues are dropped on a clean reconnect):
//!   commands are acknowledged end to end by `telemetry.last_cmd_seq` ([`MqttLink::wait_ack`]).
//! - Stale input: telemetry and mocap whose `seq` (or telemetry `t_us`) does not advance are
//!   dropped and counted.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use rumqttc::QoS;
use rumqttc::{
    Client, ConnectReturnCode, ConnectionError, Event, LastWill, MqttOptions, NetworkOptions, Outgoing, Packet, SubscribeFilter,
    TlsConfiguration, Transport,
};

use crate::wire::{RejectKind, WireMessage};
use crate::{EStop, Inbound, Intervention, Link, LinkError, MocapPose, RejectCounts, RobotState, ServoCommand, Status, Telemetry};

/// Keep-alive of every quaid client (PROTOCOL.md): a dead peer is noticed within 1.5 × this.
pub const KEEP_ALIVE: Duration = Duration::from_secs(5);
/// Largest incoming MQTT packet accepted from the broker. Bigger than the protocol's 1 KiB limit
/// so that an oversized payload reaches the codec and is counted as `too_large`.
const MAX_INCOMING_PACKET: usize = 64 * 1024;

/// Where the broker is and how to log in.
#[derive(Clone, Debug)]
pub struct BrokerConfig {
    /// `mqtt://host:port` (TCP) or `mqtts://host:port` (TLS).
    pub url: String,
    pub username: Option<String>,
    pub password: Option<String>,
    /// TLS files (mqtts:// only). Without a CA file the system roots are used.
    pub tls: TlsFiles,
    /// How long `connect` waits for the broker's ConnAck.
    pub connect_timeout: Duration,
    /// Capacity of the inbound queue and of rumqttc's request queue, messages.
    pub queue: usize,
}

impl BrokerConfig {
    /// A broker at `url` with no credentials, the default timeouts and queue.
    pub fn new(url: impl Into<String>) -> Self {
        Self {
            url: url.into(),
            username: None,
            password: None,
            tls: TlsFiles::default(),
            connect_timeout: Duration::from_secs(5),
            queue: 1024,
        }
    }

    pub fn with_credentials(mut self, username: &str, password: &str) -> Self {
        self.username = Some(username.into());
        self.password = Some(password.into());
        self
    }
}

/// PEM files for TLS: the CA that signed the broker's certificate, and an optional client
/// certificate and key (mutual TLS).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TlsFiles {
    pub ca: Option<PathBuf>,
    pub cert: Option<PathBuf>,
    pub key: Option<PathBuf>,
}

/// A parsed broker URL.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BrokerUrl {
    pub tls: bool,
    pub host: String,
    pub port: u16,
}

/// Parses `mqtt://host[:port]` (default 1883) or `mqtts://host[:port]` (default 8883).
pub fn parse_url(url: &str) -> Result<BrokerUrl, String> {
    let (tls, rest) = if let Some(rest) = url.strip_prefix("mqtt://") {
        (false, rest)
    } else if let Some(rest) = url.strip_prefix("mqtts://") {
        (true, rest)
    } else {
        return Err(format!("broker URL `{url}` must start with mqtt:// or mqtts://"));
    };
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    let (host, port) = match rest.rsplit_once(':') {
        Some((host, port)) => {
            let port = port.parse::<u16>().ok().filter(|p| *p > 0);
            (host, port.ok_or_else(|| format!("broker URL `{url}`: the port must be a number in 1..=65535"))?)
        }
        None => (rest, if tls { 8883 } else { 1883 }),
    };
    if host.is_empty() || host.contains(['/', '@', '?', '#', ' ']) {
        return Err(format!("broker URL `{url}`: expected mqtt://host:port (no path, user or query)"));
    }
    Ok(BrokerUrl { tls, host: host.to_string(), port })
}

/// Checks a robot id against PROTOCOL.md: `[a-z0-9_-]{1,32}`.
pub fn check_robot_id(id: &str) -> Result<(), String> {
    let ok = (1..=32).contains(&id.len()) && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if ok { Ok(()) } else { Err(format!("robot id `{id}` must be 1 to 32 characters of a-z, 0-9, _ and -")) }
}

/// The topics of one robot (PROTOCOL.md).
#[derive(Clone, Debug)]
pub struct Topics {
    pub cmd: String,
    pub telemetry: String,
    pub mocap: String,
    pub status: String,
    pub estop: String,
    pub event: String,
}

impl Topics {
    pub fn new(robot: &str) -> Self {
        let t = |name: &str| format!("quaid/{robot}/{name}");
        Self { cmd: t("cmd"), telemetry: t("telemetry"), mocap: t("mocap"), status: t("status"), estop: t("estop"), event: t("event") }
    }
}

/// One message from the broker.
#[derive(Clone, Debug)]
pub struct Received {
    pub topic: String,
    pub payload: Vec<u8>,
}

/// Counters of one connection.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EndpointStats {
    /// Successful ConnAcks (1 + reconnections).
    pub connects: u64,
    /// Reconnections whose ConnAck had no session, after which the subscriptions were sent again.
    pub resubscribes: u64,
    /// Whether the last ConnAck found the persistent session.
    pub session_present: bool,
    /// Incoming messages dropped because the inbound queue was full.
    pub inbound_dropped: u64,
    /// Outgoing messages dropped because rumqttc's request queue was full.
    pub outbound_dropped: u64,
}

#[derive(Default)]
struct ConnState {
    connected: bool,
    /// The broker acknowledged the subscriptions (or there are none).
    subscribed: bool,
    /// The broker refused the login: final, the event loop has stopped.
    refused: Option<String>,
    last_error: Option<String>,
    finished: bool,
    stats: EndpointStats,
}

struct Shared {
    state: Mutex<ConnState>,
    changed: Condvar,
    stop: AtomicBool,
    inbound_dropped: AtomicU64,
}

impl Shared {
    fn update(&self, f: impl FnOnce(&mut ConnState)) {
        f(&mut self.state.lock().unwrap_or_else(|e| e.into_inner()));
        self.changed.notify_all();
    }
}

/// A connection to the broker: publish without blocking, receive from a bounded queue.
pub struct Endpoint {
    client: Client,
    inbox: Receiver<Received>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    url: String,
    outbound_dropped: u64,
}

impl Endpoint {
    /// Connects as `client_id` with a persistent session, subscribes to `subscriptions` (again
    /// after any reconnection that lost the session) and waits for the broker's ConnAck and
    /// SubAck: once this returns, nothing published to those topics is missed.
    pub fn connect(
        config: &BrokerConfig,
        client_id: &str,
        subscriptions: &[(&str, QoS)],
        last_will: Option<(&str, Vec<u8>)>,
    ) -> Result<Self, LinkError> {
        let url = parse_url(&config.url).map_err(LinkError::Down)?;
        let mut options = MqttOptions::new(client_id, url.host.clone(), url.port);
        options
            .set_clean_session(false)
            .set_keep_alive(KEEP_ALIVE)
            .set_max_packet_size(MAX_INCOMING_PACKET, MAX_INCOMING_PACKET)
            .set_request_channel_capacity(config.queue.max(1))
            .set_inflight(100);
        if let Some(user) = &config.username {
            options.set_credentials(user.clone(), config.password.clone().unwrap_or_default());
        }
        if let Some((topic, payload)) = last_will {
            options.set_last_will(LastWill::new(topic, payload, QoS::AtLeastOnce, true));
        }
        if url.tls {
            options.set_transport(Transport::tls_with_config(tls_configuration(&config.tls)?));
        }
        let (client, mut connection) = Client::new(options, config.queue.max(1));
        let mut network = NetworkOptions::new();
        network.set_tcp_nodelay(true);
        network.set_connection_timeout(config.connect_timeout.as_secs().max(1));
        connection.eventloop.set_network_options(network);

        let (tx, inbox) = sync_channel(config.queue.max(1));
        let shared = Arc::new(Shared {
            state: Mutex::new(ConnState::default()),
            changed: Condvar::new(),
            stop: AtomicBool::new(false),
            inbound_dropped: AtomicU64::new(0),
        });
        let subs: Vec<SubscribeFilter> = subscriptions.iter().map(|(t, q)| SubscribeFilter::new(t.to_string(), *q)).collect();
        let thread = {
            let (client, shared) = (client.clone(), shared.clone());
            std::thread::Builder::new()
                .name(format!("mqtt {client_id}"))
                .spawn(move || event_loop(connection, client, subs, tx, shared))
                .map_err(|e| LinkError::Down(format!("cannot start the MQTT thread: {e}")))?
        };
        let endpoint = Self { client, inbox, shared, thread: Some(thread), url: config.url.clone(), outbound_dropped: 0 };
        endpoint.wait_connected(config.connect_timeout)?;
        Ok(endpoint)
    }

    fn wait_connected(&self, timeout: Duration) -> Result<(), LinkError> {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        let (state, _) = self
            .shared
            .changed
            .wait_timeout_while(state, timeout, |s| !(s.connected && s.subscribed) && s.refused.is_none())
            .unwrap_or_else(|e| e.into_inner());
        if let Some(why) = &state.refused {
            return Err(LinkError::Down(why.clone()));
        }
        if !(state.connected && state.subscribed) {
            let last = state.last_error.as_deref().unwrap_or("no answer");
            return Err(LinkError::Down(format!("cannot connect to the broker at {} within {timeout:?}: {last}", self.url)));
        }
        Ok(())
    }

    /// Queues a publish; never blocks. A full queue drops the message, counts it and returns false.
    pub fn publish(&mut self, topic: &str, qos: QoS, retain: bool, payload: Vec<u8>) -> Result<bool, LinkError> {
        match self.client.try_publish(topic, qos, retain, payload) {
            Ok(()) => Ok(true),
            Err(_) => {
                self.check_alive()?;
                self.outbound_dropped += 1;
                Ok(false)
            }
        }
    }

    /// The next message, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received> {
        self.inbox.recv_timeout(timeout).ok()
    }

    /// `Down` once the event loop has stopped (login refused), else `Ok`.
    pub fn check_alive(&self) -> Result<(), LinkError> {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        match (&state.refused, state.finished) {
            (Some(why), _) => Err(LinkError::Down(why.clone())),
            (None, true) => Err(LinkError::Down(format!("the connection to {} has ended", self.url))),
            _ => Ok(()),
        }
    }

    /// Whether the broker connection is up now, and the last connection error if not.
    pub fn connection(&self) -> (bool, Option<String>) {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        (state.connected, state.last_error.clone())
    }

    pub fn stats(&self) -> EndpointStats {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        EndpointStats {
            inbound_dropped: self.shared.inbound_dropped.load(Ordering::Relaxed),
            outbound_dropped: self.outbound_dropped,
            ..state.stats
        }
    }
}

impl Drop for Endpoint {
    /// Disconnects cleanly (so the broker does not publish the last will) and joins the thread.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        let _ = self.client.try_disconnect();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn event_loop(mut connection: rumqttc::Connection, client: Client, subs: Vec<SubscribeFilter>, tx: SyncSender<Received>, shared: Arc<Shared>) {
    let mut first = true;
    for event in connection.iter() {
        match event {
            Ok(Event::Incoming(Packet::ConnAck(ack))) => {
                // rumqttc does not restore subscriptions: a broker without our session needs them
                // again. The first time, subscribe anyway: a stored session may hold another
                // program's subscriptions under this client id.
                if (first || !ack.session_present) && !subs.is_empty() {
                    let _ = client.try_subscribe_many(subs.clone());
                }
                let resubscribed = !first && !ack.session_present;
                first = false;
                let subscribed = subs.is_empty();
                shared.update(|s| {
                    s.connected = true;
                    s.subscribed |= subscribed;
                    s.stats.connects += 1;
                    s.stats.resubscribes += u64::from(resubscribed);
                    s.stats.session_present = ack.session_present;
                });
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                let message = Received { topic: p.topic, payload: p.payload.to_vec() };
                match tx.try_send(message) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => {
                        shared.inbound_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(TrySendError::Disconnected(_)) => break,
                }
            }
            Ok(Event::Incoming(Packet::SubAck(_))) => shared.update(|s| s.subscribed = true),
            Ok(Event::Outgoing(Outgoing::Disconnect)) => break,
            Ok(_) => {}
            Err(e) => {
                if let ConnectionError::ConnectionRefused(code @ (ConnectReturnCode::BadUserNamePassword | ConnectReturnCode::NotAuthorized)) = e {
                    let why = match code {
                        ConnectReturnCode::BadUserNamePassword => "bad user name or password",
                        _ => "not authorized",
                    };
                    shared.update(|s| {
                        s.connected = false;
                        s.refused = Some(format!("the broker refused the login: {why} (ConnAck {code:?})"));
                    });
                    break;
                }
                shared.update(|s| {
                    s.connected = false;
                    s.last_error = Some(e.to_string());
                });
                if shared.stop.load(Ordering::Relaxed) {
                    break;
                }
                // rumqttc reconnects on the next poll; pace the attempts.
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
    shared.update(|s| {
        s.connected = false;
        s.finished = true;
    });
}

fn tls_configuration(files: &TlsFiles) -> Result<TlsConfiguration, LinkError> {
    // rumqttc is built without a default crypto provider (aws-lc-rs, a long C build); use ring,
    // which rustls deprecates only for lacking post-quantum key exchange.
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
    let read = |what: &str, path: &PathBuf| {
        std::fs::read(path).map_err(|e| LinkError::Down(format!("cannot read the TLS {what} {}: {e}", path.display())))
    };
    let ca = read("CA file", files.ca.as_ref().unwrap_or(&PathBuf::from("/etc/ssl/certs/ca-certificates.crt")))?;
    let client_auth = match (&files.cert, &files.key) {
        (Some(cert), Some(key)) => Some((read("client certificate", cert)?, read("client key", key)?)),
        (None, None) => None,
        _ => return Err(LinkError::Down("TLS client authentication needs both a certificate and a key".into())),
    };
    Ok(TlsConfiguration::Simple { ca, alpn: None, client_auth })
}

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
    epoch: Instant,
    stats: LinkStats,
}

impl MqttLink {
    /// Connects as `quaid-{robot}-trainer` and subscribes to the robot's streams.
    pub fn connect(broker: &BrokerConfig, robot: &str) -> Result<Self, LinkError> {
        check_robot_id(robot).map_err(LinkError::Down)?;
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
            epoch: Instant::now(),
            stats: LinkStats::default(),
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
        let msg = EStop { seq: self.estop_seq, t_us: self.epoch.elapsed().as_micros() as u64, engaged };
        self.endpoint.publish(&self.topics.estop, QoS::AtLeastOnce, true, msg.encode())?;
        Ok(())
    }

    pub fn stats(&self) -> LinkStats {
        LinkStats { endpoint: self.endpoint.stats(), ..self.stats }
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

/// Counts a refusal and logs the first of each kind (later ones are only counted).
pub fn count_reject(counts: &mut RejectCounts, kind: RejectKind, detail: &str) {
    let before = *counts;
    counts.count(kind);
    let first = match kind {
        RejectKind::TooLarge => before.too_large,
        RejectKind::Malformed => before.malformed,
        RejectKind::WrongVersion => before.wrong_version,
        RejectKind::WrongLength => before.wrong_length,
        RejectKind::NonFinite => before.non_finite,
        RejectKind::OutOfRange => before.out_of_range,
    } == 0;
    if first {
        eprintln!("quaid: refused a payload ({detail}); further refusals of this kind are only counted");
    }
}

impl Link for MqttLink {
    /// Publishes the command (QoS 0). A command that would fail the robot's checks is refused
    /// here; a command lost on the way shows as a missing acknowledgement.
    fn send(&mut self, cmd: &ServoCommand) -> Result<(), LinkError> {
        cmd.check().map_err(|e| LinkError::Refused(e.to_string()))?;
        self.endpoint.publish(&self.topics.cmd, QoS::AtMostOnce, false, cmd.encode())?;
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
