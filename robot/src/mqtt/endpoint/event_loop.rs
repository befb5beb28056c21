//! The thread that owns rumqttc's `Connection` and only moves packets: incoming publishes into
//! the bounded inbound queue (a full queue drops and counts), subscriptions sent again after a
//! ConnAck without our session, and each QoS 1 publish followed by its packet id to the
//! broker's acknowledgement, so that a refusal is counted and warned once per topic.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{SyncSender, TrySendError};
use std::time::Duration;

use rumqttc::Outgoing;
use rumqttc::v5::mqttbytes::v5::{ConnectReturnCode, Filter, Packet, PubAckReason, PubRecReason, SubscribeReasonCode};
use rumqttc::v5::{Client, ConnectionError, Event};

use super::{Received, Shared};

pub(super) fn event_loop(mut connection: rumqttc::v5::Connection, client: Client, subs: Vec<Filter>, tx: SyncSender<Received>, shared: Arc<Shared>) {
    let mut first = true;
    // Topic of each QoS 1 publish in flight, by packet id (one sent again keeps its id).
    let mut inflight: HashMap<u16, String> = HashMap::new();
    // A publish held back because its packet id was still in flight (rumqttc's "collision").
    let mut collided: Option<(u16, String)> = None;
    let next_queued = || shared.queued.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
    for event in connection.iter() {
        match event {
            Ok(Event::Incoming(Packet::ConnAck(ack))) => {
                // rumqttc does not restore subscriptions: a broker without our session needs them
                // again. The first time, subscribe anyway: a stored session may hold another
                // program's subscriptions under this client id.
                if (first || !ack.session_present) && !subs.is_empty() {
                    let _ = client.try_subscribe_many(subs.clone());
                }
                if !ack.session_present {
                    // rumqttc dropped what was in flight (and what was queued before the
                    // disconnection): what goes out next is what was queued since.
                    inflight.clear();
                    collided = None;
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
                let message = Received { topic: String::from_utf8_lossy(&p.topic).into_owned(), payload: p.payload.to_vec() };
                match tx.try_send(message) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => {
                        shared.inbound_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(TrySendError::Disconnected(_)) => break,
                }
            }
            Ok(Event::Incoming(Packet::SubAck(ack))) => {
                for (filter, code) in subs.iter().zip(&ack.return_codes) {
                    if !matches!(code, SubscribeReasonCode::Success(_)) {
                        eprintln!("quaid: the broker refused my subscription to {}: {code:?}", filter.path);
                    }
                }
                shared.update(|s| s.subscribed = true);
            }
            Ok(Event::Outgoing(Outgoing::Publish(pkid))) if pkid != 0 && !inflight.contains_key(&pkid) => {
                let topic = match collided.take() {
                    Some((id, topic)) if id == pkid => Some(topic),
                    other => {
                        collided = other;
                        next_queued()
                    }
                };
                inflight.insert(pkid, topic.unwrap_or_default());
            }
            Ok(Event::Outgoing(Outgoing::AwaitAck(pkid))) => collided = next_queued().map(|topic| (pkid, topic)),
            Ok(Event::Incoming(Packet::PubAck(ack))) => {
                let topic = inflight.remove(&ack.pkid);
                if let Some(why) = puback_failure(&ack.reason) {
                    refused(&shared, topic, why);
                }
            }
            Ok(Event::Incoming(Packet::PubRec(rec))) => {
                let topic = inflight.remove(&rec.pkid);
                if let Some(why) = pubrec_failure(&rec.reason) {
                    refused(&shared, topic, why);
                }
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => break,
            Ok(_) => {}
            Err(e) => {
                if let ConnectionError::ConnectionRefused(code) = &e
                    && let Some(why) = login_refusal(code)
                {
                    shared.update(|s| {
                        s.connected = false;
                        s.refused = Some(why);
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

/// A ConnAck that ends the connection for good, in words.
fn login_refusal(code: &ConnectReturnCode) -> Option<String> {
    Some(match code {
        ConnectReturnCode::BadUserNamePassword => "the broker refused the login: bad user name or password (ConnAck reason code 0x86)".into(),
        ConnectReturnCode::NotAuthorized => "the broker refused the login: not authorized (ConnAck reason code 0x87)".into(),
        ConnectReturnCode::UnsupportedProtocolVersion => {
            "the broker does not speak MQTT 5 (ConnAck reason code 0x84, unsupported protocol version): quaid needs an MQTT 5 broker, such as Mosquitto 2".into()
        }
        _ => return None,
    })
}

/// The failure a PubAck reports, in words (`None`: delivered, or nobody subscribed).
fn puback_failure(reason: &PubAckReason) -> Option<&'static str> {
    Some(match reason {
        PubAckReason::Success | PubAckReason::NoMatchingSubscribers => return None,
        PubAckReason::NotAuthorized => "not authorized",
        PubAckReason::TopicNameInvalid => "topic name invalid",
        PubAckReason::QuotaExceeded => "quota exceeded",
        PubAckReason::PayloadFormatInvalid => "payload format invalid",
        PubAckReason::PacketIdentifierInUse => "packet identifier in use",
        PubAckReason::UnspecifiedError | PubAckReason::ImplementationSpecificError => "unspecified error",
    })
}

fn pubrec_failure(reason: &PubRecReason) -> Option<&'static str> {
    Some(match reason {
        PubRecReason::Success | PubRecReason::NoMatchingSubscribers => return None,
        PubRecReason::NotAuthorized => "not authorized",
        PubRecReason::TopicNameInvalid => "topic name invalid",
        PubRecReason::QuotaExceeded => "quota exceeded",
        PubRecReason::PayloadFormatInvalid => "payload format invalid",
        PubRecReason::PacketIdentifierInUse => "packet identifier in use",
        PubRecReason::UnspecifiedError | PubRecReason::ImplementationSpecificError => "unspecified error",
    })
}

/// Counts a refused publish and warns once per topic.
fn refused(shared: &Shared, topic: Option<String>, why: &str) {
    let topic = topic.filter(|t| !t.is_empty()).unwrap_or_else(|| "a topic I lost track of across a reconnection".into());
    shared.update(|s| {
        s.stats.publishes_refused += 1;
        if !s.refusals.iter().any(|(t, _)| *t == topic) {
            let message = format!("the broker refused my publish to {topic}: {why}");
            eprintln!("quaid: {message}; further refusals on this topic are only counted");
            s.refusals.push((topic, message));
        }
    });
}
