//! Commands to the twin as a device through a real Mosquitto, and what it does with them: the
//! watchdog when they stop, stale and repeated ones never applied, bad, fuzzed and oversized
//! payloads refused and counted, a flood survived. Each test starts its own broker, with a
//! password file and an ACL (see `quaid_tests::broker`); Mosquitto must be installed.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::{Endpoint, MqttLink, QoS, Topics};
use quaid_robot::wire::{MAX_PAYLOAD_BYTES, RejectKind, WireMessage};
use quaid_robot::{EpochCommand, Link, RejectCounts, RobotState, ServoCommand, WatchdogState};
use quaid_sim::device::Clock;
use quaid_tests::broker::Broker;
use quaid_tests::{DeviceThread, Observer, WAIT, command, twin_config};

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
