//! Logins and the broker's ACL through a real Mosquitto: a wrong password and a missing broker
//! give clear errors, the shipped deployment keeps each login to its own topics, and the
//! publishes the broker refuses are counted and named. Each test starts its own broker, with a
//! password file and an ACL (see `quaid_tests::broker`); Mosquitto must be installed.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::{BrokerConfig, Endpoint, MqttLink, QoS, Topics};
use quaid_robot::wire::WireMessage;
use quaid_robot::{EpochCommand, Link, LinkError, RobotState};
use quaid_sim::device::Clock;
use quaid_tests::broker::Broker;
use quaid_tests::{DeviceThread, WAIT, command, twin_config};

#[test]
fn wrong_password_is_refused_with_a_clear_error_and_the_acl_keeps_observers_off_the_servos() {
    let broker = Broker::start();
    let wrong = BrokerConfig::new(broker.url()).with_credentials("trainer", "guess");
    let err = MqttLink::connect(&wrong, "acl-0").err().expect("a wrong password is refused");
    assert!(matches!(err, LinkError::Down(_)), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("bad user name or password") || text.contains("not authorized"), "{text}");

    // No broker at all: a clear error within the connect timeout.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut nowhere = BrokerConfig::new(format!("mqtt://127.0.0.1:{port}"));
    nowhere.connect_timeout = Duration::from_millis(500);
    let text = MqttLink::connect(&nowhere, "acl-0").err().expect("nothing listens there").to_string();
    assert!(text.contains("cannot connect to the broker") && text.contains(&port.to_string()), "{text}");

    let device = DeviceThread::start(&broker, "acl-0", twin_config(""), Clock::Lockstep);
    {
        // `observer` may read the robot's topics but not write its commands.
        let mut intruder = MqttLink::connect(&broker.config("observer"), "acl-0").unwrap();
        let epoch = Instant::now();
        for seq in 1..=5 {
            intruder.send(&command(seq, epoch, [1.0; 8])).unwrap();
        }
        // Dropped by the broker; the link says the login may lack the right.
        assert!(matches!(intruder.next(Duration::from_millis(500)), Err(LinkError::Refused(why)) if why.contains("login `observer`")), "no command reached the twin");
        let status = intruder.robot_status().expect("the observer reads the retained status");
        assert_eq!(status.commands.applied, 0);
    }
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "acl-0").unwrap();
    trainer.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    assert_eq!(trainer.wait_ack(1, WAIT).unwrap().telemetry.last_cmd_seq, 1);
    let report = device.stop();
    assert_eq!(report.status.commands.applied, 1);
    assert_eq!(report.status.rejected.total(), 0);
}

/// The shipped deployment (robot/mosquitto: each robot's login is its id, pattern rules, every
/// client's id its login): a second robot cannot publish telemetry or a retained status for
/// another, nor kick it off by claiming its client id; its own topics work; the trainer drives
/// its robot and no other.
#[test]
fn the_shipped_acl_keeps_each_robot_to_its_own_topics_and_its_client_id_to_itself() {
    let broker = Broker::start_shipped(&["twin-0", "rob-b", "trainer-twin-0", "observer"]);
    let device = DeviceThread::start_as(&broker, "twin-0", "twin-0", twin_config(""), Clock::Lockstep);
    let watch = Endpoint::connect(&broker.config("observer"), "any", &[("quaid/#", QoS::AtLeastOnce)], None).unwrap();
    let mut trainer = MqttLink::connect(&broker.config("trainer-twin-0"), "twin-0").unwrap();
    let epoch = Instant::now();
    trainer.send(&command(1, epoch, [0.0; 8])).unwrap();
    trainer.wait_ack(1, WAIT).expect("the trainer drives its robot");

    // Robot b, logged in as itself: spoofs a's telemetry and a retained e-stopped status, drives
    // nothing of a's, and claims a's client id; then publishes on its own topic (allowed).
    let a = Topics::new("twin-0");
    let mut b = Endpoint::connect(&broker.config("rob-b"), "quaid-twin-0-robot", &[], None).unwrap();
    let spoof = quaid_robot::Status { seq: 999, state: RobotState::Estopped, ..quaid_robot::Status::default() };
    b.publish(&a.status, QoS::AtLeastOnce, true, spoof.encode()).unwrap();
    b.publish(&a.telemetry, QoS::AtMostOnce, false, b"{\"v\":2,\"seq\":999}".to_vec()).unwrap();
    // Even with the trainer's epoch.
    let spoofed = EpochCommand { epoch: trainer.epoch(), command: command(2, epoch, [0.5; 8]) };
    b.publish(&a.cmd, QoS::AtMostOnce, false, spoofed.encode()).unwrap();
    let own = quaid_robot::Status { seq: 7, state: RobotState::Online, ..quaid_robot::Status::default() };
    b.publish(&Topics::new("rob-b").status, QoS::AtLeastOnce, true, own.encode()).unwrap();
    // The trainer can command only its robot: its command to b is dropped by the broker.
    let mut to_b = Endpoint::connect(&broker.config("trainer-twin-0"), "ignored", &[], None);
    if let Ok(e) = to_b.as_mut() {
        let to_b = EpochCommand { epoch: 1, command: command(1, epoch, [0.5; 8]) };
        e.publish(&Topics::new("rob-b").cmd, QoS::AtMostOnce, false, to_b.encode()).unwrap();
    }

    // a still answers its trainer (who had to reconnect after `to_b` took its login's id).
    let mut trainer = MqttLink::connect(&broker.config("trainer-twin-0"), "twin-0").unwrap();
    trainer.send(&command(3, epoch, [0.0; 8])).unwrap();
    let t = trainer.wait_ack(3, WAIT).expect("robot a is still on the broker").telemetry;
    assert_eq!(t.last_cmd_seq, 3);
    let mut seen = Vec::new();
    while let Some(m) = watch.recv_timeout(Duration::from_millis(300)) {
        seen.push(m);
    }
    let on = |topic: &str| seen.iter().filter(|m| m.topic == topic).map(|m| m.payload.clone()).collect::<Vec<_>>();
    for p in on(&a.status) {
        let s = quaid_robot::Status::decode(&p).unwrap();
        assert!(s.seq != 999 && s.state == RobotState::Online, "a's status was spoofed or a went offline: {s:?}");
    }
    assert!(on(&a.telemetry).iter().all(|p| !p.ends_with(b"\"seq\":999}")), "b published a's telemetry");
    assert!(on(&Topics::new("rob-b").cmd).is_empty(), "the trainer reached robot b");
    assert_eq!(on(&Topics::new("rob-b").status).len(), 1, "b's own status got through");
    let report = device.stop();
    assert_eq!(report.status.commands.applied, 2, "only the trainer's two commands: {:?}", report.status.commands);
}

/// A trainer whose login may not publish commands or e-stops (the shipped ACL's `observer`):
/// the broker refuses its QoS 1 probe command and its e-stop, and the link says so.
#[test]
fn a_trainer_without_publish_rights_is_told_the_broker_refused_them() {
    let mut broker = Broker::start_shipped(&["ro-0", "observer"]);
    let device = DeviceThread::start_as(&broker, "ro-0", "ro-0", twin_config(""), Clock::Lockstep);
    let mut link = MqttLink::connect(&broker.config("observer"), "ro-0").unwrap();
    link.wait_status(WAIT, |s| s.state == RobotState::Online).expect("the robot's status");
    link.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    match link.next(Duration::from_millis(500)) {
        Err(LinkError::Refused(why)) => {
            assert!(why.contains("the broker refused my publish to quaid/ro-0/cmd: not authorized") && why.contains("login `observer`"), "{why}")
        }
        other => panic!("expected a refusal naming the topic and the login, got {other:?}"),
    }
    link.set_estop(true).unwrap();
    wait_for("the e-stop's refusal", || link.stats().endpoint.publishes_refused == 2);
    assert_eq!(link.refusals(), ["the broker refused my publish to quaid/ro-0/cmd: not authorized", "the broker refused my publish to quaid/ro-0/estop: not authorized"]);
    // Later commands are QoS 0 (not answered); the first after a reconnection is a probe again.
    link.send(&command(2, Instant::now(), [0.0; 8])).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(link.stats().endpoint.publishes_refused, 2);
    broker.restart();
    wait_for("the reconnection", || link.stats().endpoint.connects == 2);
    for seq in 3..=4 {
        link.send(&command(seq, Instant::now(), [0.0; 8])).unwrap();
    }
    wait_for("the probe's refusal", || link.stats().endpoint.publishes_refused == 3);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(link.stats().endpoint.publishes_refused, 3);
    let report = device.stop();
    assert_eq!((report.status.commands.applied, report.twin.stats().commands_applied), (0, 0));
}

/// Waits until `done` (panics naming `what` after `WAIT`).
fn wait_for(what: &str, done: impl Fn() -> bool) {
    let deadline = Instant::now() + WAIT;
    while !done() {
        assert!(Instant::now() < deadline, "{what}: not within {WAIT:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A twin logged in as a login whose ACL denies its robot's status (robot `twin-0` as `rob-b`):
/// the broker refuses every status, the twin counts them and warns once, naming the topic.
#[test]
fn a_twin_whose_status_the_broker_refuses_counts_it_and_names_the_topic() {
    let broker = Broker::start_shipped(&["twin-0", "rob-b"]);
    let device = DeviceThread::spawn_as(&broker, "rob-b", "twin-0", twin_config("[device]\nstatus_period_ms = 100"), Clock::Lockstep);
    // Its first status goes out at once, then one every 100 ms.
    std::thread::sleep(Duration::from_secs(1));
    let report = device.stop();
    assert!(report.endpoint.publishes_refused >= 3, "{:?}", report.endpoint);
    assert_eq!(report.refused, ["the broker refused my publish to quaid/twin-0/status: not authorized"]);
}

/// The shipped ACL's pattern rules apply to every login: its other logins deny themselves the
/// topics a robot of their name would have, and quaid refuses those names as robot ids.
#[test]
fn the_shipped_acl_lets_no_other_login_publish_as_a_robot_of_its_name() {
    let logins = ["observer", "mocap", "trainer-twin-0"];
    let broker = Broker::start_shipped(&logins);
    let fake = quaid_robot::Status { seq: 1, state: RobotState::Online, ..quaid_robot::Status::default() };
    for login in logins {
        let mut e = Endpoint::connect(&broker.config(login), login, &[], None).unwrap();
        let topics: Vec<String> = ["status", "telemetry", "mocap", "event"].iter().map(|t| format!("quaid/{login}/{t}")).collect();
        for topic in &topics {
            e.publish(topic, QoS::AtLeastOnce, true, fake.encode()).unwrap();
        }
        wait_for(login, || e.stats().publishes_refused == 4);
        for topic in &topics {
            assert_eq!(e.refusal(topic), Some(format!("the broker refused my publish to {topic}: not authorized")));
        }
        assert!(MqttLink::connect(&broker.config(login), login).err().expect("a reserved id").to_string().contains("reserved"));
    }
    // What they may write still goes through: the bridge's pose of a robot.
    let mut bridge = Endpoint::connect(&broker.config("mocap"), "mocap", &[], None).unwrap();
    bridge.publish("quaid/twin-0/mocap", QoS::AtLeastOnce, true, fake.encode()).unwrap();
    // Nothing of theirs was retained; the bridge's pose was.
    let watch = Endpoint::connect(&broker.config("observer"), "observer", &[("quaid/#", QoS::AtLeastOnce)], None).unwrap();
    let mut seen = Vec::new();
    while let Some(m) = watch.recv_timeout(Duration::from_millis(300)) {
        seen.push(m.topic);
    }
    assert_eq!(seen, ["quaid/twin-0/mocap"]);
    assert_eq!(bridge.stats().publishes_refused, 0);
}
