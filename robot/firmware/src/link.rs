//! The robot's network side: the WiFi station (reconnecting, power saving off: modem sleep adds
//! ≈ 250 ms of latency), the IP stack, and the MQTT 5 session of robot/PROTOCOL.md ("Parties
//! and topics"): client id `quaid-{id}-robot`, login = the robot id, a persistent session
//! (`clean_start = false`, expiry "never"), keep-alive 5 s, the last will on `status`
//! (retained, QoS 1, no delay), `cmd` at QoS 0 and `estop` at QoS 1 subscribed again whenever
//! the broker reports no session. Every message goes to the handler (quaid-core).

use core::num::NonZero;

use embassy_futures::select::{Either3, select3};
use embassy_net::tcp::TcpSocket;
use embassy_net::{Runner, Stack};
use embassy_time::{Duration, Instant, Ticker, Timer};
use esp_println::println;
use esp_radio::wifi::{Interface, WifiController};
use rust_mqtt::Bytes;
use rust_mqtt::buffer::AllocBuffer;
use rust_mqtt::client::Client;
use rust_mqtt::client::event::Event;
use rust_mqtt::client::options::{ConnectOptions, PublicationOptions, SubscriptionOptions, TopicReference, WillOptions};
use rust_mqtt::config::{KeepAlive, SessionExpiryInterval};
use rust_mqtt::types::{MqttBinary, MqttString, TopicFilter, TopicName};

use crate::handler::Handled;
use crate::{Shared, now_us};

/// Keeps the station connected: on a drop, waits and connects again, forever.
#[embassy_executor::task]
pub async fn wifi(mut controller: WifiController<'static>) {
    loop {
        match controller.connect_async().await {
            Ok(_) => {
                println!("quaid: WiFi connected");
                let _ = controller.wait_for_disconnect_async().await;
                println!("quaid: WiFi lost; reconnecting");
            }
            Err(e) => println!("quaid: WiFi connection failed ({e:?}); retrying"),
        }
        Timer::after(Duration::from_secs(2)).await;
    }
}

#[embassy_executor::task]
pub async fn net(mut runner: Runner<'static, Interface>) {
    runner.run().await
}

/// The build-time broker settings.
pub struct Broker {
    pub host: &'static str,
    pub port: u16,
    pub robot: &'static str,
    pub password: &'static str,
}

/// The topics of this robot, `quaid/{id}/…`.
struct Topics {
    cmd: &'static str,
    estop: &'static str,
    telemetry: &'static str,
    status: &'static str,
}

fn leak(s: alloc::string::String) -> &'static str {
    alloc::boxed::Box::leak(s.into_boxed_str())
}

/// At most 2 subscriptions, 4 incoming and 4 outgoing QoS > 0 messages in flight; no
/// subscription identifiers, user properties or topic aliases.
type Mqtt<'a, 'c, 's> = Client<'a, 'c, TcpSocket<'s>, AllocBuffer, 2, 4, 4, 0, 0, 0, 0>;

/// Without traffic from the broker for this long the connection is taken as dead.
const SILENCE: Duration = Duration::from_secs(12);
const PING_EVERY: Duration = Duration::from_secs(2);

/// Connects, serves, and reconnects after any failure, forever.
#[embassy_executor::task]
pub async fn mqtt(stack: Stack<'static>, broker: Broker, shared: &'static Shared, period: Duration) {
    let id = broker.robot;
    let topics = Topics {
        cmd: leak(alloc::format!("quaid/{id}/cmd")),
        estop: leak(alloc::format!("quaid/{id}/estop")),
        telemetry: leak(alloc::format!("quaid/{id}/telemetry")),
        status: leak(alloc::format!("quaid/{id}/status")),
    };
    let client_id = leak(alloc::format!("quaid-{id}-robot"));
    let mut rx = alloc::vec![0u8; 4096];
    let mut tx = alloc::vec![0u8; 4096];
    loop {
        stack.wait_config_up().await;
        let Some(address) = resolve(stack, broker.host).await else {
            Timer::after(Duration::from_secs(2)).await;
            continue;
        };
        let mut socket = TcpSocket::new(stack, &mut rx, &mut tx);
        socket.set_timeout(Some(Duration::from_secs(10)));
        if let Err(e) = socket.connect((address, broker.port)).await {
            println!("quaid: cannot reach the broker at {}:{} ({e:?})", broker.host, broker.port);
            Timer::after(Duration::from_secs(2)).await;
            continue;
        }
        let mut buffer = AllocBuffer;
        let mut client: Mqtt<'_, '_, '_> = Client::new(&mut buffer);
        match session(&mut client, socket, &broker, &topics, client_id, shared, period).await {
            Ok(()) => {}
            Err(why) => println!("quaid: MQTT connection ended: {why}"),
        }
        let _ = client.abort().await;
        Timer::after(Duration::from_secs(1)).await;
    }
}

async fn resolve(stack: Stack<'static>, host: &str) -> Option<embassy_net::IpAddress> {
    if let Ok(ip) = host.parse::<core::net::Ipv4Addr>() {
        return Some(embassy_net::IpAddress::Ipv4(ip));
    }
    match stack.dns_query(host, embassy_net::dns::DnsQueryType::A).await {
        Ok(addrs) => addrs.first().copied(),
        Err(e) => {
            println!("quaid: cannot resolve {host} ({e:?})");
            None
        }
    }
}

fn name(topic: &'static str) -> Result<TopicName<'static>, &'static str> {
    TopicName::new(MqttString::from_str(topic).map_err(|_| "topic too long")?).ok_or("bad topic")
}

async fn session<'a, 'c, 's>(
    client: &mut Mqtt<'a, 'c, 's>,
    socket: TcpSocket<'s>,
    broker: &Broker,
    topics: &Topics,
    client_id: &'static str,
    shared: &'static Shared,
    period: Duration,
) -> Result<(), &'static str> {
    let will = WillOptions::new(name(topics.status)?, MqttBinary::from_slice(quaid_core::LAST_WILL).map_err(|_| "will")?).at_least_once().retain();
    let options = ConnectOptions::new()
        .keep_alive(KeepAlive::Seconds(NonZero::new(5).ok_or("keep-alive")?))
        .session_expiry_interval(SessionExpiryInterval::NeverEnd)
        // The broker drops anything bigger for us (PROTOCOL.md: payloads are at most 1 KiB;
        // over that and up to this, the core counts it as too_large).
        .maximum_packet_size(NonZero::new(2048).ok_or("packet size")?)
        .user_name(MqttString::from_str(broker.robot).map_err(|_| "user name")?)
        .password(MqttBinary::from_slice(broker.password.as_bytes()).map_err(|_| "password")?)
        .will(will);
    let connected = client.connect(socket, &options, Some(MqttString::from_str(client_id).map_err(|_| "client id")?)).await.map_err(|e| {
        println!("quaid: the broker refused the connection: {e:?} (a bad login is reason 0x86 or 0x87)");
        "refused"
    })?;
    println!("quaid: connected to the broker (session present: {})", connected.session_present);
    if !connected.session_present {
        let cmd = TopicFilter::new(MqttString::from_str(topics.cmd).map_err(|_| "topic")?).ok_or("topic")?;
        client.subscribe(cmd, &SubscriptionOptions::new()).await.map_err(|_| "subscribe cmd")?;
        let estop = TopicFilter::new(MqttString::from_str(topics.estop).map_err(|_| "topic")?).ok_or("topic")?;
        client.subscribe(estop, &SubscriptionOptions::new().at_least_once()).await.map_err(|_| "subscribe estop")?;
    }
    let (status, telemetry) = (name(topics.status)?, name(topics.telemetry)?);
    let mut ticker = Ticker::every(period);
    let (mut last_rx, mut last_ping) = (Instant::now(), Instant::now());
    let mut buf = [0u8; quaid_core::encode::MAX_ENCODED_BYTES];
    loop {
        match select3(client.poll_header(), ticker.next(), shared.status_now.wait()).await {
            Either3::First(header) => {
                let header = header.map_err(|_| "receive")?;
                last_rx = Instant::now();
                match client.poll_body(header).await.map_err(|_| "receive")? {
                    Event::Publish(p) => {
                        let topic = p.topic.name().map(|n| n.as_ref().as_str()).unwrap_or("");
                        let handled = shared.lock(|s| {
                            let h = s.handler.on_message(topic, &p.message, now_us());
                            if let Handled::Refused(r) = &h
                                && let quaid_core::Refusal::Rejected(why) = r
                                && s.handler.first_of_its_kind(r)
                            {
                                println!("quaid: refused a payload ({why}); further refusals of this kind are only counted");
                            }
                            h
                        });
                        if matches!(handled, Handled::Command(_) | Handled::Estop(_)) {
                            shared.changed.signal(());
                        }
                    }
                    Event::PublishRejected(_) => println!("quaid: the broker refused a publish (its ACL?)"),
                    _ => {}
                }
            }
            Either3::Second(()) => {
                let payload = shared.lock(|s| {
                    let (current, volts) = (s.supply_current_a, s.supply_v);
                    s.handler.telemetry(now_us(), current, volts, &mut buf).map(|b| b.len())
                });
                if let Ok(n) = payload {
                    client.publish(&PublicationOptions::new(TopicReference::Name(telemetry.as_borrowed())), Bytes::from(&buf[..n])).await.map_err(|_| "publish telemetry")?;
                }
            }
            Either3::Third(()) => shared.lock(|s| s.force_status = true),
        }
        let now = Instant::now();
        let status_len = shared.lock(|s| {
            let due = core::mem::take(&mut s.force_status) || s.handler.status_due(now_us());
            // The client has no input queue: messages are handled as they arrive (none dropped).
            due.then(|| s.handler.status(now_us(), 0, &mut buf).map(|b| b.len()).ok()).flatten()
        });
        if let Some(n) = status_len {
            // A refused quota (too many unacknowledged) skips this one; the next is due soon.
            let _ = client.publish(&PublicationOptions::new(TopicReference::Name(status.as_borrowed())).at_least_once().retain(), Bytes::from(&buf[..n])).await;
        }
        if now - last_ping >= PING_EVERY {
            client.ping().await.map_err(|_| "ping")?;
            last_ping = now;
        }
        if now - last_rx > SILENCE {
            return Err("the broker went silent");
        }
    }
}
