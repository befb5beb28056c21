//! The MQTT link and the twin as a device, through a real Mosquitto (each test starts its own,
//! with a password file and an ACL; see `quaid_tests::broker`). Mosquitto must be installed.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::{BrokerConfig, Endpoint, MqttLink, QoS, Topics};
use quaid_robot::wire::{MAX_COUNTER, MAX_PAYLOAD_BYTES, RejectKind, WireMessage};
use quaid_robot::{EStop, EpochCommand, Inbound, Link, LinkError, RejectCounts, RobotState, ServoCommand, WatchdogState};
use quaid_sim::device::Clock;
use quaid_robot::mqtt::{LinkConfig, LinkKind};
use quaid_tests::open_link;
use quaid_tests::broker::{Broker, password};
use quaid_tests::{DeviceThread, Observer, trot_commands, twin_config};

const WAIT: Duration = Duration::from_secs(5);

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

/// Trainer-side clock for commands: microseconds since `epoch`.
fn command(seq: u64, epoch: Instant, targets: [f32; 8]) -> ServoCommand {
    ServoCommand { seq, t_us: epoch.elapsed().as_micros() as u64, targets }
}

#[test]
fn watchdog_holds_or_goes_limp_within_its_timeout_after_the_commander_dies() {
    let broker = Broker::start();
    for mode in ["hold", "limp"] {
        let robot = format!("wd-{mode}");
        let config = twin_config(&format!("[device]\nwatchdog = \"{mode}\"\nwatchdog_ms = 200"));
        let nominal = quaid_sim::Twin::from_config(config.clone()).unwrap().nominal_height_m();
        let device = DeviceThread::start(&broker, &robot, config, Clock::Realtime);
        let mut observer = Observer::connect(&broker.config("observer"), &robot, "test-watch");
        let epoch = Instant::now();
        let mut last_sent = epoch;
        {
            // The commander: stands for 1 s at 20 Hz, then dies (its link is dropped).
            let mut trainer = MqttLink::connect(&broker.config("trainer"), &robot).unwrap();
            for seq in 1..=20 {
                trainer.send(&command(seq, epoch, [0.0; 8])).unwrap();
                last_sent = Instant::now();
                std::thread::sleep(Duration::from_millis(50));
            }
            trainer.wait_ack(20, WAIT).expect("the real-time twin acknowledges the stand commands");
        }
        let expected = if mode == "hold" { WatchdogState::Hold } else { WatchdogState::Limp };
        let status = observer.status_until(WAIT, |s| s.watchdog != WatchdogState::Ok);
        assert_eq!(status.watchdog, expected);
        assert_eq!(status.commands.watchdog_trips, 1);
        // In the robot's own clock: from applying the last command to tripping (the broker and
        // a busy machine delay what the observer sees, not this).
        let latency = Duration::from_micros(status.watchdog_tripped_us - status.last_command_us);
        eprintln!("watchdog {mode}: tripped {latency:?} after the last command in the device's clock, seen {:?} after it was sent (timeout 200 ms)", last_sent.elapsed());
        assert!(latency >= Duration::from_millis(200) && latency <= Duration::from_millis(300), "{mode}: {latency:?}");
        // Let the body respond for a second, then look at it.
        std::thread::sleep(Duration::from_secs(1));
        let report = device.stop();
        let height = report.twin.truth().position_m[2];
        assert_eq!(report.twin.is_limp(), mode == "limp");
        if mode == "hold" {
            assert!((height - nominal).abs() < 0.01, "hold: height {height} vs nominal {nominal}");
        } else {
            assert!(height < nominal - 0.03, "limp: the body should sag, height {height} vs nominal {nominal}");
        }
    }
}

#[test]
fn stale_and_repeated_commands_are_never_applied() {
    let broker = Broker::start();
    // Real time: the device clock runs while a command is late.
    let device = DeviceThread::start(&broker, "stale-0", twin_config(""), Clock::Realtime);
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "stale-0").unwrap();
    let epoch = Instant::now();
    let mut acked = Vec::new();
    let mut read_until = |trainer: &mut MqttLink, seq: u64| loop {
        let t = trainer.next(WAIT).expect("telemetry").telemetry;
        acked.push(t.last_cmd_seq);
        if t.last_cmd_seq >= seq {
            break;
        }
    };
    for seq in 1..=5 {
        trainer.send(&command(seq, epoch, [0.1; 8])).unwrap();
        read_until(&mut trainer, seq);
    }
    std::thread::sleep(Duration::from_millis(400));
    // Stamped 300 ms ago by the trainer's clock (queued behind a stall): stale.
    let old = ServoCommand { seq: 6, t_us: epoch.elapsed().as_micros() as u64 - 300_000, targets: [0.9; 8] };
    trainer.send(&old).unwrap();
    // A fresh t_us but a repeated seq (a duplicate): dropped.
    trainer.send(&command(5, epoch, [-0.9; 8])).unwrap();
    // A counter far ahead (a corrupt seq) is not applied either, and does not lock out the next.
    let far = 5 + quaid_sim::device::MAX_SEQ_JUMP + 1;
    trainer.send(&command(far, epoch, [-0.9; 8])).unwrap();
    trainer.send(&command(7, epoch, [0.2; 8])).unwrap();
    read_until(&mut trainer, 7);
    assert!(!acked.contains(&6), "the stale command was applied: {acked:?}");
    assert!(!acked.contains(&far), "the far-ahead command was applied: {acked:?}");
    assert_eq!(acked.last(), Some(&7));
    let status = trainer.wait_status(WAIT, |s| s.commands.stale == 1 && s.commands.out_of_order == 2).unwrap();
    assert_eq!(status.commands.applied, 6);
    let report = device.stop();
    assert_eq!(report.twin.stats().commands_applied, 6);
}

/// Each kind of bad payload, as raw bytes (JSON cannot carry NaN: the token is malformed, and
/// 1e999 overflows f64 in the parser; 1e39 parses as f64 and becomes inf as f32).
fn bad_payloads() -> Vec<(Vec<u8>, RejectKind)> {
    let cmd = |targets: &str| format!(r#"{{"v":2,"epoch":1,"seq":99,"t_us":0,"targets":[{targets}]}}"#).into_bytes();
    vec![
        (b"{not json".to_vec(), RejectKind::Malformed),
        (cmd("0,0,0,NaN,0,0,0,0"), RejectKind::Malformed),
        (cmd("0,0,0,1e999,0,0,0,0"), RejectKind::Malformed),
        (br#"{"v":1,"seq":99,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(), RejectKind::WrongVersion),
        (cmd("0,0,0,0,0,0,0"), RejectKind::WrongLength),
        (cmd("0,0,0,1e39,0,0,0,0"), RejectKind::NonFinite),
        (cmd("0,0,0,1.5,0,0,0,0"), RejectKind::OutOfRange),
        (vec![b' '; MAX_PAYLOAD_BYTES + 1], RejectKind::TooLarge),
        (Vec::new(), RejectKind::Malformed),
        (vec![0xff, 0x00, 0x13, 0x37, 0x80], RejectKind::Malformed),
        (b"{\"v\":2,\"epoch\":1,\"seq\":99,\"t_us\":0,\"targets\":[0,0,0,0,0,0,0,0],\"note\":\"\xc3\x28\"}".to_vec(), RejectKind::Malformed),
        (br#"{"seq":99,"v":2,"epoch":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(), RejectKind::Malformed),
        (br#"{"v":2,"epoch":1,"seq":18446744073709551615,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(), RejectKind::OutOfRange),
    ]
}

#[test]
fn bad_commands_are_refused_counted_in_the_status_and_never_applied() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "bad-0", twin_config(""), Clock::Lockstep);
    let topics = Topics::new("bad-0");
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-raw", &[], None).unwrap();
    let mut expected = RejectCounts::default();
    for _ in 0..2 {
        for (payload, kind) in bad_payloads() {
            assert_eq!(EpochCommand::decode(&payload).unwrap_err().kind, kind, "{}", String::from_utf8_lossy(&payload));
            raw.publish(&topics.cmd, QoS::AtMostOnce, false, payload).unwrap();
            expected.count(kind);
        }
        // A bad e-stop payload is refused too (and does not release or engage anything).
        raw.publish(&topics.estop, QoS::AtLeastOnce, false, b"{\"v\":2,\"engaged\":1}".to_vec()).unwrap();
        expected.count(RejectKind::Malformed);
    }
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "bad-0").unwrap();
    let status = trainer.wait_status(WAIT, |s| s.rejected.total() == expected.total()).expect("status");
    assert_eq!(status.rejected, expected);
    assert_eq!(status.commands.applied, 0);
    assert_eq!(status.state, RobotState::Online);
    // Still alive and still applying good commands.
    trainer.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    assert_eq!(trainer.wait_ack(1, WAIT).unwrap().telemetry.last_cmd_seq, 1);
    let report = device.stop();
    assert_eq!(report.twin.stats().commands_applied, 1);
}

#[test]
fn fuzzed_payloads_through_the_broker_never_crash_and_are_all_accounted_for() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "fuzz-0", twin_config(""), Clock::Lockstep);
    let topics = Topics::new("fuzz-0");
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-fuzz", &[], None).unwrap();
    let mut observer = Observer::connect(&broker.config("observer"), "fuzz-0", "test-fuzz-obs");
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut expected, mut accepted) = (RejectCounts::default(), 0u64);
    for chunk in 0..8u64 {
        for i in 0..250u64 {
            let seq = chunk * 250 + i + 2;
            let command = ServoCommand { seq, t_us: 0, targets: std::array::from_fn(|k| ((seq + k as u64) % 21) as f32 / 10.0 - 1.0) };
            let valid = EpochCommand { epoch: 1, command };
            let mut payload = if next() % 5 == 0 { (0..next() % 1500).map(|_| next() as u8).collect() } else { valid.encode() };
            for _ in 0..(next() % 4) {
                if payload.is_empty() {
                    break;
                }
                let at = (next() as usize) % payload.len();
                match next() % 3 {
                    0 => payload[at] = next() as u8,
                    1 => {
                        payload.remove(at);
                    }
                    _ => payload.insert(at, b"0123456789.-e,[]{}\"NaInf"[(next() % 24) as usize]),
                }
            }
            match EpochCommand::decode(&payload) {
                Ok(_) => accepted += 1,
                Err(e) => expected.count(e.kind),
            }
            raw.publish(&topics.cmd, QoS::AtMostOnce, false, payload).unwrap();
        }
        // Every payload is accounted for: refused per kind, or applied / stale / out of order.
        let status = observer.status_until(WAIT, |s| {
            let c = s.commands;
            s.rejected.total() + c.applied + c.stale + c.out_of_order + c.wrong_epoch == expected.total() + accepted
        });
        assert_eq!(status.rejected, expected, "after chunk {chunk}");
    }
    assert!(accepted > 200 && expected.total() > 200, "accepted {accepted}, refused {expected:?}");
    assert_eq!(raw.stats().outbound_dropped, 0);
    let report = device.stop();
    assert_eq!(report.status.rejected, expected);
    assert_eq!(report.twin.stats().commands_applied, report.status.commands.applied);
}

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

#[test]
fn estop_is_retained_refuses_commands_and_goes_limp_until_released() {
    let broker = Broker::start();
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "es-0").unwrap();
    // Engaged before the robot is up: the retained e-stop greets it.
    trainer.set_estop(true).unwrap();
    let device = DeviceThread::start(&broker, "es-0", twin_config(""), Clock::Lockstep);
    let status = trainer.wait_status(WAIT, |s| s.state == RobotState::Estopped).expect("estopped");
    assert_eq!(status.state, RobotState::Estopped);
    let epoch = Instant::now();
    trainer.send(&command(1, epoch, [0.5; 8])).unwrap();
    assert!(matches!(trainer.next(Duration::from_millis(300)), Err(LinkError::Timeout(_))));
    let status = trainer.wait_status(WAIT, |s| s.commands.estopped == 1).unwrap();
    assert_eq!(status.commands.applied, 0);
    trainer.set_estop(false).unwrap();
    trainer.wait_status(WAIT, |s| s.state == RobotState::Online).unwrap();
    trainer.send(&command(2, epoch, [0.0; 8])).unwrap();
    assert_eq!(trainer.wait_ack(2, WAIT).unwrap().telemetry.last_cmd_seq, 2);
    let report = device.stop();
    assert!(!report.twin.is_limp());
    assert_eq!(report.status.commands.applied, 1);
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

/// Payloads far over the protocol's 1 KiB but within the 2 MiB packet limit, on every topic
/// each side subscribes to (an e-stop among them, QoS 1): refused and counted as `too_large`,
/// applied nowhere, and no connection drops — the robot never goes offline, the trainer keeps
/// its one connection. A packet over the broker's limit never reaches anyone.
#[test]
fn oversized_payloads_are_refused_and_counted_and_nobody_is_disconnected() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "big-0", twin_config(""), Clock::Lockstep);
    let topics = Topics::new("big-0");
    let mut observer = Observer::connect(&broker.config("observer"), "big-0", "test-big");
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "big-0").unwrap();
    let mut as_trainer = Endpoint::connect(&broker.config("trainer"), "test-big-trainer", &[], None).unwrap();
    let mut as_robot = Endpoint::connect(&broker.config("robot"), "test-big-robot", &[], None).unwrap();
    let sizes = [65 * 1024, 1024 * 1024];
    for &n in &sizes {
        as_trainer.publish(&topics.cmd, QoS::AtMostOnce, false, vec![b'{'; n]).unwrap();
        as_trainer.publish(&topics.estop, QoS::AtLeastOnce, false, vec![b' '; n]).unwrap();
        as_robot.publish(&topics.telemetry, QoS::AtMostOnce, false, vec![b'x'; n]).unwrap();
    }
    // Over the broker's max_packet_size: Mosquitto drops that publisher, nobody else sees it.
    let mut over = Endpoint::connect(&broker.config("trainer"), "test-big-over", &[], None).unwrap();
    let _ = over.publish(&topics.estop, QoS::AtLeastOnce, false, vec![b' '; 3 * 1024 * 1024]);
    let status = observer.status_until(WAIT, |s| s.rejected.too_large == 2 * sizes.len() as u64);
    assert_eq!((status.rejected.total(), status.commands.applied, status.state), (4, 0, RobotState::Online), "{status:?}");
    // The trainer's side: its telemetry stream had two oversized payloads, counted, and the
    // link still works on its first connection.
    trainer.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    let _ = trainer.wait_ack(1, WAIT).expect("the robot still applies commands");
    let stats = trainer.stats();
    assert_eq!((stats.rejected.too_large, stats.endpoint.connects), (2, 1), "{stats:?}");
    // Whatever came in meanwhile is read: the robot never went offline (its last will).
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        observer.read(Duration::from_millis(20));
    }
    assert_eq!(observer.offline_seen, 0, "the robot dropped off the broker");
    assert_eq!(observer.bad_telemetry, 2);
    let report = device.stop();
    assert_eq!(report.status.rejected.too_large, 4, "{:?}", report.status.rejected);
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

/// A flood: 10 000 bad commands as fast as the broker takes them. The robot stays connected
/// and online, applies none, and accounts for every one — refused as malformed, or dropped from
/// its bounded inbound queue (`queue_dropped`) — then goes on applying good commands.
#[test]
fn a_flood_of_ten_thousand_bad_commands_is_counted_and_the_robot_stays_up() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "flood-0", twin_config(""), Clock::Lockstep);
    let topics = Topics::new("flood-0");
    let mut observer = Observer::connect(&broker.config("observer"), "flood-0", "test-flood");
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-flood-raw", &[], None).unwrap();
    let started = Instant::now();
    let mut sent = 0u64;
    while sent < 10_000 {
        // rumqttc's request queue is bounded too: a full one is retried, not lost.
        if raw.publish(&topics.cmd, QoS::AtMostOnce, false, b"{flood".to_vec()).unwrap() {
            sent += 1;
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let status = observer.status_until(Duration::from_secs(30), |s| s.rejected.malformed + s.commands.queue_dropped == 10_000);
    eprintln!("10 000 bad commands in {:?}: {} refused as malformed, {} dropped from the queue", started.elapsed(), status.rejected.malformed, status.commands.queue_dropped);
    assert_eq!((status.commands.applied, status.state), (0, RobotState::Online));
    let mut trainer = MqttLink::connect(&broker.config("trainer"), "flood-0").unwrap();
    trainer.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    trainer.wait_ack(1, WAIT).expect("the robot still applies commands after the flood");
    assert_eq!(observer.offline_seen, 0);
    drop(device.stop());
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

/// An e-stop on the robot's topic, as any client with write rights may send it.
fn publish_estop(raw: &mut Endpoint, robot: &str, estop: EStop) {
    raw.publish(&Topics::new(robot).estop, QoS::AtLeastOnce, false, estop.encode()).unwrap();
}

fn trainer_at(broker: &Broker, robot: &str, seqs: std::ops::RangeInclusive<u64>) -> MqttLink {
    let mut trainer = MqttLink::connect(&broker.config("trainer"), robot).unwrap();
    let clock = Instant::now();
    for seq in seqs {
        trainer.send(&command(seq, clock, [0.0; 8])).unwrap();
        assert_eq!(trainer.wait_ack(seq, WAIT).expect("acknowledged").telemetry.last_cmd_seq, seq);
    }
    trainer
}

#[test]
fn a_release_after_a_higher_seq_engage_is_refused() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "hi-0", twin_config(""), Clock::Lockstep);
    let mut trainer = trainer_at(&broker, "hi-0", 1..=1);
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-raw", &[], None).unwrap();
    let epoch = Some(trainer.epoch());
    publish_estop(&mut raw, "hi-0", EStop { epoch, seq: MAX_COUNTER, t_us: 0, engaged: true });
    publish_estop(&mut raw, "hi-0", EStop { epoch, seq: 2, t_us: 0, engaged: false });
    let status = trainer.wait_status(WAIT, |s| s.commands.releases_refused == 1).expect("the release refused");
    assert_eq!(status.state, RobotState::Estopped);
    // The trainer's own next release (its e-stop seq 1) is below that engage too: fail-safe, the
    // robot stays stopped until a new trainer (a new epoch) releases it.
    trainer.set_estop(false).unwrap();
    assert_eq!(trainer.wait_status(WAIT, |s| s.commands.releases_refused == 2).unwrap().state, RobotState::Estopped);
    drop(trainer);
    let mut fresh = MqttLink::connect(&broker.config("trainer"), "hi-0").unwrap();
    fresh.set_estop(false).unwrap();
    fresh.wait_status(WAIT, |s| s.state == RobotState::Online).expect("released by a new epoch");
    fresh.send(&command(1, Instant::now(), [0.0; 8])).unwrap();
    fresh.wait_ack(1, WAIT).unwrap();
    assert_eq!(device.stop().status.commands.applied, 2);
}

#[test]
fn a_replayed_old_release_is_refused() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "rr-0", twin_config(""), Clock::Lockstep);
    let mut old = trainer_at(&broker, "rr-0", 1..=1);
    old.set_estop(true).unwrap();
    old.set_estop(false).unwrap();
    old.wait_status(WAIT, |s| s.state == RobotState::Online && s.commands.estopped == 0).unwrap();
    let epoch = Some(old.epoch());
    drop(old);
    let mut new = trainer_at(&broker, "rr-0", 1..=1);
    new.set_estop(true).unwrap();
    new.wait_status(WAIT, |s| s.state == RobotState::Estopped).unwrap();
    // The old trainer's release as it was sent, and one forged with a higher seq: its epoch is over.
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-raw", &[], None).unwrap();
    publish_estop(&mut raw, "rr-0", EStop { epoch, seq: 2, t_us: 0, engaged: false });
    publish_estop(&mut raw, "rr-0", EStop { epoch, seq: 1000, t_us: 0, engaged: false });
    let status = new.wait_status(WAIT, |s| s.commands.releases_refused == 2).expect("both refused");
    assert_eq!(status.state, RobotState::Estopped);
    new.set_estop(false).unwrap();
    new.wait_status(WAIT, |s| s.state == RobotState::Online).expect("the new trainer releases");
    drop(device.stop());
}

#[test]
fn a_replayed_old_command_stream_from_seq_1_is_refused_and_counted() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "rp-0", twin_config(""), Clock::Lockstep);
    let old = trainer_at(&broker, "rp-0", 1..=5);
    let epoch = old.epoch();
    drop(old);
    let mut new = trainer_at(&broker, "rp-0", 1..=3);
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-raw", &[], None).unwrap();
    let clock = Instant::now();
    for seq in 1..=5 {
        let replayed = EpochCommand { epoch, command: command(seq, clock, [0.9; 8]) };
        raw.publish(&Topics::new("rp-0").cmd, QoS::AtMostOnce, false, replayed.encode()).unwrap();
    }
    let status = new.wait_status(WAIT, |s| s.commands.wrong_epoch == 5).expect("the replay counted");
    assert_eq!((status.commands.applied, status.commands.out_of_order), (8, 0));
    // The bound stream goes on.
    new.send(&command(4, clock, [0.0; 8])).unwrap();
    assert_eq!(new.wait_ack(4, WAIT).unwrap().telemetry.last_cmd_seq, 4);
    let report = device.stop();
    assert_eq!(report.twin.stats().commands_applied, 9);
}

#[test]
fn a_new_trainer_with_a_new_epoch_takes_over_normally() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "to-0", twin_config(""), Clock::Lockstep);
    // One trainer at a time (they share the client id): each link is dropped before the next.
    let a = trainer_at(&broker, "to-0", 1..=5).epoch();
    let b = trainer_at(&broker, "to-0", 1..=3).epoch();
    // A resumed run: a new link, its seq going on from where the run was.
    let c = trainer_at(&broker, "to-0", 100..=102).epoch();
    assert!(a != b && b != c && a != c);
    let report = device.stop();
    let counts = report.status.commands;
    assert_eq!((counts.applied, counts.wrong_epoch, counts.out_of_order), (11, 0, 0), "{counts:?}");
}

/// An operator's hand-typed engage, without an epoch, from an MQTT 3.1.1 client (mosquitto_pub):
/// applied at once. Its hand-typed release is not (it names no stream); the trainer's is.
#[test]
fn an_epoch_less_engage_works_and_an_epoch_less_release_does_not() {
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "op-0", twin_config(""), Clock::Lockstep);
    let mut trainer = trainer_at(&broker, "op-0", 1..=1);
    let mosquitto_pub = |payload: &str| {
        let port = broker.port.to_string();
        let out = std::process::Command::new("mosquitto_pub")
            .args(["-h", "127.0.0.1", "-p", &port, "-u", "trainer", "-P", &password("trainer"), "-t", "quaid/op-0/estop", "-q", "1", "-r", "-m", payload])
            .output()
            .expect("mosquitto_pub runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    };
    mosquitto_pub(r#"{"v":2,"seq":1,"t_us":0,"engaged":true}"#);
    trainer.wait_status(WAIT, |s| s.state == RobotState::Estopped).expect("engaged");
    mosquitto_pub(r#"{"v":2,"seq":2,"t_us":0,"engaged":false}"#);
    let status = trainer.wait_status(WAIT, |s| s.commands.releases_refused == 1).expect("refused");
    assert_eq!(status.state, RobotState::Estopped);
    trainer.set_estop(false).unwrap();
    trainer.wait_status(WAIT, |s| s.state == RobotState::Online).expect("the trainer releases");
    trainer.send(&command(2, Instant::now(), [0.0; 8])).unwrap();
    trainer.wait_ack(2, WAIT).unwrap();
    assert_eq!(device.stop().status.commands.applied, 2);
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
