//! MQTT transport (feature `mqtt`): what both sides share (broker settings, URLs, topics,
//! refusal counting), the broker connection ([`endpoint`], used by the trainer and by the twin
//! as a device), the trainer's [`Link`](crate::Link) over it ([`link`]) and the `[link]`
//! section that picks a link ([`config`]).
//!
//! What rumqttc leaves to us, and how it is done here:
//! - One thread owns the rumqttc `Connection` and only moves packets: incoming publishes go into a
//!   bounded queue (`try_send`; a full queue drops and counts), nothing it calls can block.
//! - MQTT 5 (rumqttc's `v5`): a broker answers a refused QoS 1 publish with a reason code, which
//!   the thread counts and reports once per topic (rumqttc only logs it).
//! - Persistent session (`clean_start = false` and a session expiry interval) with the protocol's
//!   fixed client id; rumqttc does not resubscribe, so the thread subscribes whenever a ConnAck
//!   says no session present.
//! - No per-message delivery confirmation (and QoS 1 queues are dropped on a clean reconnect):
//!   commands are acknowledged end to end by `telemetry.last_cmd_seq` ([`MqttLink::wait_ack`]).
//! - Stale input: telemetry and mocap whose `seq` (or telemetry `t_us`) does not advance are
//!   dropped and counted.

use std::path::PathBuf;
use std::time::Duration;

pub use rumqttc::v5::mqttbytes::QoS;
use serde::{Deserialize, Serialize};

use crate::RejectCounts;
use crate::wire::{MAX_COUNTER, RejectKind};

pub mod config;
pub mod endpoint;
pub mod link;

pub use config::{LinkConfig, LinkKind};
pub use endpoint::{Endpoint, EndpointStats, Received};
pub use link::{LinkStats, MqttLink};

/// Keep-alive of every quaid client (PROTOCOL.md): a dead peer is noticed within 1.5 × this.
pub const KEEP_ALIVE: Duration = Duration::from_secs(5);

/// The largest MQTT packet either side accepts from the broker, bytes (2 MiB). Anything up to it
/// reaches the codec, which refuses a payload over the protocol's 1 KiB
/// (`wire::MAX_PAYLOAD_BYTES`) and counts it as `too_large`; the connection stays up. A bigger
/// packet would make rumqttc drop the connection (and a QoS 1 one would come back on every
/// reconnection), so the broker must refuse it first: Mosquitto's `max_packet_size 2097152`
/// (robot/PROTOCOL.md, "Broker").
pub const MAX_PACKET_BYTES: usize = 2 * 1024 * 1024;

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
/// certificate and key (mutual TLS). Also the `[link.tls]` section.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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

/// The address a connection tries, for errors: `mqtt://host:port`, saying so when the port is
/// the scheme's default because the URL gave none.
pub fn describe_address(url: &str, parsed: &BrokerUrl) -> String {
    let scheme = if parsed.tls { "mqtts" } else { "mqtt" };
    let given = url.trim_end_matches('/').rsplit_once(':').is_some_and(|(host, _)| host.contains("//"));
    let note = if given { "" } else { " (the URL gives no port: this is mqtt's default)" };
    format!("{scheme}://{}:{}{note}", parsed.host, parsed.port)
}

/// Checks a robot id against PROTOCOL.md: `[a-z0-9_-]{1,32}`, and not one of the shipped ACL's
/// other logins (`observer`, `mocap`, `trainer…`): a robot's login is its id, and the ACL
/// denies those logins their own `quaid/{login}/…` topics.
pub fn check_robot_id(id: &str) -> Result<(), String> {
    let ok = (1..=32).contains(&id.len()) && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if !ok {
        return Err(format!("robot id `{id}` must be 1 to 32 characters of a-z, 0-9, _ and -"));
    }
    if id == "observer" || id == "mocap" || id.starts_with("trainer") {
        return Err(format!("robot id `{id}` is reserved: `observer`, `mocap` and `trainer…` are the broker's other logins (robot/mosquitto/acl)"));
    }
    Ok(())
}

/// A new command stream's epoch (PROTOCOL.md, "Streams"): 1..=2^53 − 1 from the OS's random
/// source (through ring, which the TLS stack already has).
pub fn draw_epoch() -> Result<u64, crate::LinkError> {
    let mut bytes = [0u8; 8];
    // Deprecated only for lacking post-quantum key exchange (see `endpoint::tls_configuration`).
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    provider
        .secure_random
        .fill(&mut bytes)
        .map_err(|_| crate::LinkError::Down("cannot draw a command epoch: the OS random source failed".into()))?;
    Ok(u64::from_le_bytes(bytes) % MAX_COUNTER + 1)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reserved_logins_are_no_robot_ids() {
        for id in ["observer", "mocap", "trainer", "trainer-twin-0"] {
            assert!(check_robot_id(id).unwrap_err().contains("reserved"), "{id}");
        }
        for id in ["twin-0", "quaid1", "a-trainer", "observers", "mocap2"] {
            assert_eq!(check_robot_id(id), Ok(()), "{id}");
        }
    }

    #[test]
    fn epochs_are_drawn_in_range_and_differ() {
        let epochs: Vec<u64> = (0..100).map(|_| draw_epoch().unwrap()).collect();
        assert!(epochs.iter().all(|e| (1..=MAX_COUNTER).contains(e)));
        let mut unique = epochs.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), epochs.len());
    }

    #[test]
    fn an_address_names_its_port_and_whether_it_was_defaulted() {
        let plain = "mqtt://127.0.0.1";
        assert_eq!(describe_address(plain, &parse_url(plain).unwrap()), "mqtt://127.0.0.1:1883 (the URL gives no port: this is mqtt's default)");
        let tls = "mqtts://broker.lab:8884/";
        assert_eq!(describe_address(tls, &parse_url(tls).unwrap()), "mqtts://broker.lab:8884");
    }
}
