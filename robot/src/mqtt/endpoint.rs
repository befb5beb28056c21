//! One MQTT 5 connection to the broker: publish without blocking, receive from a bounded queue;
//! its event loop runs on its own thread.
//!
//! Here: the connection as the rest of quaid uses it (connect, publish, receive, counters) and
//! its TLS set-up. The thread that owns rumqttc's event loop is in [`event_loop`].

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::path::PathBuf;
use std::time::Duration;

use rumqttc::v5::mqttbytes::v5::{Filter, LastWill};
use rumqttc::v5::{Client, MqttOptions};
use rumqttc::{NetworkOptions, TlsConfiguration, Transport};

use super::{BrokerConfig, KEEP_ALIVE, MAX_PACKET_BYTES, QoS, TlsFiles, describe_address, parse_url};
use crate::LinkError;

mod event_loop;

use event_loop::event_loop;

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
    /// QoS 1 publishes the broker acknowledged with a failure reason (an ACL's "not authorized").
    pub publishes_refused: u64,
}

/// A persistent session outlives any disconnection (MQTT 5's "never expires", as MQTT 3.1.1's
/// `clean_session = false`).
const SESSION_NEVER_EXPIRES: u32 = u32::MAX;
/// The most QoS 1 publishes in flight (unacknowledged) at once.
const INFLIGHT: u16 = 100;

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
    /// Per topic, the first refusal of a publish to it (as warned).
    refusals: Vec<(String, String)>,
}

struct Shared {
    state: Mutex<ConnState>,
    changed: Condvar,
    stop: AtomicBool,
    inbound_dropped: AtomicU64,
    /// Topics of the QoS 1 publishes queued and not yet sent, in order: rumqttc reports a sent
    /// publish by its packet id only.
    queued: Mutex<VecDeque<String>>,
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
        let mut network = NetworkOptions::new();
        network.set_tcp_nodelay(true);
        options
            .set_clean_start(false)
            .set_session_expiry_interval(Some(SESSION_NEVER_EXPIRES))
            .set_keep_alive(KEEP_ALIVE)
            .set_max_packet_size(Some(MAX_PACKET_BYTES as u32))
            .set_request_channel_capacity(config.queue.max(1))
            .set_outgoing_inflight_upper_limit(INFLIGHT)
            .set_connection_timeout(config.connect_timeout.as_secs().max(1))
            .set_network_options(network);
        if let Some(user) = &config.username {
            options.set_credentials(user.clone(), config.password.clone().unwrap_or_default());
        }
        if let Some((topic, payload)) = last_will {
            options.set_last_will(LastWill::new(topic, payload, QoS::AtLeastOnce, true, None));
        }
        if url.tls {
            options.set_transport(Transport::tls_with_config(tls_configuration(&config.tls)?));
        }
        let (client, connection) = Client::new(options, config.queue.max(1));

        let (tx, inbox) = sync_channel(config.queue.max(1));
        let shared = Arc::new(Shared {
            state: Mutex::new(ConnState::default()),
            changed: Condvar::new(),
            stop: AtomicBool::new(false),
            inbound_dropped: AtomicU64::new(0),
            queued: Mutex::new(VecDeque::new()),
        });
        let subs: Vec<Filter> = subscriptions.iter().map(|(t, q)| Filter::new(t.to_string(), *q)).collect();
        let thread = {
            let (client, shared) = (client.clone(), shared.clone());
            std::thread::Builder::new()
                .name(format!("mqtt {client_id}"))
                .spawn(move || event_loop(connection, client, subs, tx, shared))
                .map_err(|e| LinkError::Down(format!("cannot start the MQTT thread: {e}")))?
        };
        let endpoint = Self { client, inbox, shared, thread: Some(thread), url: describe_address(&config.url, &url), outbound_dropped: 0 };
        endpoint.wait_connected(config.connect_timeout)?;
        Ok(endpoint)
    }

    fn wait_connected(&self, timeout: Duration) -> Result<(), LinkError> {
        // Nothing listening at the address (TCP refused) for a second: say so now, not after the
        // whole timeout. A broker that is slow to answer still gets the timeout.
        const REFUSED_FOR: Duration = Duration::from_secs(1);
        let started = std::time::Instant::now();
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        let (state, _) = self
            .shared
            .changed
            .wait_timeout_while(state, timeout, |s| {
                let nobody_there = s.last_error.as_deref().is_some_and(|e| e.contains("refused")) && started.elapsed() >= REFUSED_FOR;
                !(s.connected && s.subscribed) && s.refused.is_none() && !nobody_there
            })
            .unwrap_or_else(|e| e.into_inner());
        if let Some(why) = &state.refused {
            return Err(LinkError::Down(why.clone()));
        }
        if !(state.connected && state.subscribed) {
            let last = state.last_error.as_deref().unwrap_or("no answer");
            let waited = started.elapsed().min(timeout);
            return Err(LinkError::Down(format!("cannot connect to the broker at {} (waited {:.1} s): {last}", self.url, waited.as_secs_f64())));
        }
        Ok(())
    }

    /// Queues a publish; never blocks. A full queue drops the message, counts it and returns false.
    pub fn publish(&mut self, topic: &str, qos: QoS, retain: bool, payload: Vec<u8>) -> Result<bool, LinkError> {
        // Queued first: the event loop may send it before `try_publish` returns.
        let tracked = qos != QoS::AtMostOnce;
        if tracked {
            self.shared.queued.lock().unwrap_or_else(|e| e.into_inner()).push_back(topic.to_string());
        }
        match self.client.try_publish(topic, qos, retain, payload) {
            Ok(()) => Ok(true),
            Err(_) => {
                if tracked {
                    self.shared.queued.lock().unwrap_or_else(|e| e.into_inner()).pop_back();
                }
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

    /// The broker's refusal of our publishes to `topic`, as warned (`None`: none seen).
    pub fn refusal(&self, topic: &str) -> Option<String> {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        state.refusals.iter().find(|(t, _)| t == topic).map(|(_, why)| why.clone())
    }

    /// Every refusal warned, one per topic.
    pub fn refusals(&self) -> Vec<String> {
        let state = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        state.refusals.iter().map(|(_, why)| why.clone()).collect()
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
