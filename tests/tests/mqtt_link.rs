//! The MQTT link through a real Mosquitto: lockstep runs over the broker match the in-process
//! twin, a bash client written from the protocol drives it, sessions persist (and one lost with
//! a broker restart is restored), mqtts:// checks the broker's CA, a slow lossy network, stale
//! telemetry and mocap dropped, the last will as documented. Each test starts its own broker,
//! with a password file and an ACL (see `quaid_tests::broker`); Mosquitto must be installed.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::{Endpoint, LinkConfig, LinkKind, MqttLink, QoS, Topics};
use quaid_robot::wire::WireMessage;
use quaid_robot::{Inbound, Link, LinkError, RobotState, ServoCommand};
use quaid_sim::device::Clock;
use quaid_tests::broker::{Broker, password};
use quaid_lab::twin::open_link;
use quaid_tests::{DeviceThread, Observer, WAIT, command, trot_commands, twin_config};

fn mqtt_link_config(broker: &Broker, robot: &str, user: &str) -> LinkConfig {
    LinkConfig {
        kind: LinkKind::Mqtt,
        broker: broker.url(),
        robot: robot.into(),
        username: Some(user.into()),
        password: Some(password(user)),
        ..LinkConfig::default()
    }
}

fn episode(link: &mut dyn Link, commands: &[ServoCommand]) -> Vec<Inbound> {
    commands
        .iter()
        .map(|cmd| {
            link.send(cmd).expect("send");
            let inbound = link.next(WAIT).expect("telemetry");
            assert_eq!(inbound.telemetry.last_cmd_seq, cmd.seq, "lockstep: each sample acknowledges its command");
            inbound
        })
        .collect()
}

#[test]
fn lockstep_over_mosquitto_matches_the_in_process_twin() {
    let broker = Broker::start();
    // Noise, latency and mocap dropouts on: the streams must still match bit for bit.
    let config = twin_config("seed = 7\n[mocap]\ndropout_probability = 0.2\n[servo_link]\njitter_s = 0.01");
    let commands = trot_commands(&config, 100);
    let in_process = episode(&mut *open_link(&LinkConfig::default(), config.clone()).unwrap(), &commands);
    let device = DeviceThread::start(&broker, "twin-0", config.clone(), Clock::Lockstep);
    let over_mqtt = episode(&mut *open_link(&mqtt_link_config(&broker, "twin-0", "trainer"), config).unwrap(), &commands);
    let report = device.stop();
    assert_eq!(report.status.commands.applied, 100);
    let mocap_frames: usize = in_process.iter().map(|i| i.mocap.len()).sum();
    assert!(mocap_frames > 400, "{mocap_frames} mocap frames in 5 s at 120 Hz with 20 % dropped");
    for (k, (a, b)) in in_process.iter().zip(&over_mqtt).enumerate() {
        assert_eq!(a.telemetry, b.telemetry, "telemetry of step {k}");
        assert_eq!(a.mocap, b.mocap, "mocap of step {k}");
        assert_eq!(a.events, b.events, "events of step {k}");
    }
    assert_eq!(in_process.len(), over_mqtt.len());
}

#[test]
fn a_bash_client_written_from_the_protocol_drives_the_twin() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "bash-0", twin_config(""), Clock::Lockstep);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/drive_twin.sh");
    let out = std::process::Command::new("bash")
        .arg(script)
        .args(["127.0.0.1", &broker.port.to_string(), "bash-0", "trainer", &password("trainer")])
        .output()
        .expect("bash runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "drive_twin.sh failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("acked 3"), "{stdout}");
    let report = device.stop();
    assert_eq!(report.status.commands.applied, 3);
}

#[test]
fn sessions_persist_and_a_lost_session_is_restored_by_resubscribing() {
    let mut broker = Broker::start();
    let device = DeviceThread::start(&broker, "rs-0", twin_config(""), Clock::Lockstep);
    let epoch = Instant::now();
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "rs-0").unwrap();
    assert!(!trainer.stats().endpoint.session_present, "a new client id has no session yet");
    trainer.send(&command(1, epoch, [0.0; 8])).unwrap();
    trainer.wait_ack(1, WAIT).unwrap();
    drop(trainer);
    // The same client id finds its session (clean_session = false).
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "rs-0").unwrap();
    assert!(trainer.stats().endpoint.session_present, "the broker kept the session");
    trainer.send(&command(2, epoch, [0.0; 8])).unwrap();
    assert_eq!(trainer.wait_ack(2, WAIT).unwrap().telemetry.last_cmd_seq, 2);

    // A broker restart loses every session: both sides reconnect and subscribe again.
    broker.restart();
    let deadline = Instant::now() + WAIT;
    while trainer.stats().endpoint.connects < 2 {
        assert!(Instant::now() < deadline, "the trainer did not reconnect: {:?}", trainer.stats());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(trainer.stats().endpoint.resubscribes, 1, "{:?}", trainer.stats());
    assert!(!trainer.stats().endpoint.session_present);
    // The device republishes its status (lost with the broker) once it is back, subscribed.
    Observer::connect(&broker.config("observer"), "rs-0", "test-back").status_until(WAIT, |s| s.state == RobotState::Online);
    trainer.send(&command(3, epoch, [0.0; 8])).unwrap();
    assert_eq!(trainer.wait_ack(3, WAIT).unwrap().telemetry.last_cmd_seq, 3);
    let report = device.stop();
    assert_eq!(report.status.commands.applied, 3);
}

#[test]
fn mqtts_with_the_broker_ca_works_and_an_unknown_issuer_is_refused() {
    let broker = Broker::start_tls();
    let device = DeviceThread::start(&broker, "tls-0", twin_config(""), Clock::Lockstep);
    let link_config = LinkConfig {
        tls: quaid_robot::mqtt::TlsFiles { ca: broker.ca.clone(), ..Default::default() },
        ..mqtt_link_config(&broker, "tls-0", "trainer")
    };
    let mut link = open_link(&link_config, twin_config("")).unwrap();
    let epoch = Instant::now();
    for seq in 1..=3 {
        link.send(&command(seq, epoch, [0.0; 8])).unwrap();
        assert_eq!(link.next(WAIT).unwrap().telemetry.last_cmd_seq, seq);
    }
    drop(link);
    // The system roots do not know the test CA.
    let mut untrusting = broker.config("trainer");
    untrusting.tls.ca = None;
    untrusting.connect_timeout = Duration::from_secs(1);
    let err = MqttLink::connect(&untrusting, "tls-0").err().expect("an unknown issuer is refused").to_string();
    assert!(err.contains("TLS") && err.contains("UnknownIssuer"), "{err}");
    assert_eq!(device.stop().status.commands.applied, 3);
}

#[test]
fn the_real_time_twin_publishes_at_its_control_rate_through_a_lossy_slow_network() {
    let broker = Broker::start();
    let config = twin_config("[device.network]\nlatency_ms = 40.0\njitter_ms = 10.0\nloss = 0.3");
    let device = DeviceThread::start(&broker, "rt-0", config, Clock::Realtime);
    let mut observer = Observer::connect(&broker.config("observer"), "rt-0", "test-rt");
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "rt-0").unwrap();
    let epoch = Instant::now();
    trainer.send(&command(1, epoch, [0.0; 8])).unwrap();
    let mut seq = 1;
    // Lost commands are sent again until one is acknowledged: the end-to-end ack at work.
    let acked = loop {
        match trainer.wait_ack(seq, Duration::from_millis(300)) {
            Ok(_) => break epoch.elapsed(),
            Err(LinkError::Timeout(_)) => {
                seq += 1;
                trainer.send(&command(seq, epoch, [0.0; 8])).unwrap();
            }
            Err(e) => panic!("{e}"),
        }
    };
    // Command and telemetry each cross the 40 ms (+ up to 10 ms) link, plus the servo latency.
    assert!(acked >= Duration::from_millis(80), "acknowledged after {acked:?}");
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        observer.read(Duration::from_millis(20));
    }
    // 20 Hz for 2 s is 40 samples; 30 % are lost on the way.
    let n = observer.telemetry.len();
    assert!((18..=36).contains(&n), "{n} telemetry samples in 2 s");
    let report = device.stop();
    assert!(report.status.commands.applied >= 1);
}

#[test]
fn the_trainer_drops_and_counts_telemetry_and_mocap_that_do_not_advance() {
    let broker = Broker::start();
    let topics = Topics::new("old-0");
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "old-0").unwrap();
    let mut robot = Endpoint::connect(&broker.config("robot"), "quaid-old-0-robot", &[], None).unwrap();
    let sample = |seq: u64, t_us: u64| quaid_robot::Telemetry {
        seq,
        t_us,
        positions: [0.0; 8],
        current_a: [0.2; 8],
        last_cmd_seq: seq,
        frame_wait_us: None,
        supply_v: None,
        imu: None,
        range: None,
    };
    let pose = |seq: u64| quaid_robot::MocapPose { seq, t_us: seq * 8333, position_m: [0.0; 3], quat_wxyz: [1.0, 0.0, 0.0, 0.0] };
    let mut send = |topic: &str, payload: Vec<u8>| robot.publish(topic, QoS::AtMostOnce, false, payload).unwrap();
    send(&topics.mocap, pose(10).encode());
    send(&topics.telemetry, sample(5, 500).encode());
    send(&topics.mocap, pose(9).encode()); // reordered frame
    send(&topics.mocap, pose(12).encode()); // 11 was dropped by the mocap system: fine
    send(&topics.telemetry, sample(3, 300).encode()); // older seq
    send(&topics.telemetry, sample(6, 400).encode()); // newer seq but older t_us
    send(&topics.telemetry, sample(7, 700).encode());
    let first = trainer.next(WAIT).unwrap();
    assert_eq!((first.telemetry.seq, first.mocap.iter().map(|p| p.seq).collect::<Vec<_>>()), (5, vec![10]));
    let second = trainer.next(WAIT).unwrap();
    assert_eq!((second.telemetry.seq, second.mocap.iter().map(|p| p.seq).collect::<Vec<_>>()), (7, vec![12]));
    assert_eq!(trainer.last_acked(), 7);
    let stats = trainer.stats();
    assert_eq!((stats.stale_telemetry, stats.stale_mocap), (2, 1));
}

/// The broker publishes the robot's last will when it loses the robot's connection (here: a
/// client with a clean start takes its client id for a second): exactly PROTOCOL.md's payload.
#[test]
fn the_last_will_is_the_documented_payload_byte_for_byte() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "will-0", twin_config(""), Clock::Lockstep);
    let status = Topics::new("will-0").status;
    let watch = Endpoint::connect(&broker.config("observer"), "test-will", &[(status.as_str(), QoS::AtLeastOnce)], None).unwrap();
    let mut thief = std::process::Command::new("mosquitto_sub")
        .args(["-h", "127.0.0.1", "-p", &broker.port.to_string(), "-u", "robot", "-P", &password("robot"), "-V", "mqttv5"])
        .args(["-i", "quaid-will-0-robot", "-t", "quaid/will-0/cmd", "-W", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("mosquitto_sub runs");
    let deadline = Instant::now() + WAIT;
    let will = loop {
        let m = watch.recv_timeout(deadline.saturating_duration_since(Instant::now())).expect("the last will");
        if quaid_robot::Status::decode(&m.payload).is_ok_and(|s| s.state == RobotState::Offline) {
            break m.payload;
        }
    };
    let _ = thief.wait();
    assert_eq!(String::from_utf8_lossy(&will), r#"{"v":2,"seq":0,"t_us":0,"state":"offline"}"#);
    // The robot reconnects by itself.
    Observer::connect(&broker.config("observer"), "will-0", "test-back").status_until(WAIT, |s| s.state == RobotState::Online);
    drop(device.stop());
}
