//! The e-stop and the command streams' epochs through a real Mosquitto: a retained e-stop, a
//! release below a higher engage refused, an old trainer's release or commands replayed and
//! refused, a new trainer taking over, an operator's hand-typed e-stop. Each test starts its own
//! broker, with a password file and an ACL (see `quaid_tests::broker`); Mosquitto must be
//! installed.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::{Endpoint, MqttLink, QoS, Topics};
use quaid_robot::wire::{MAX_COUNTER, WireMessage};
use quaid_robot::{EStop, EpochCommand, Link, LinkError, RobotState};
use quaid_sim::device::Clock;
use quaid_tests::broker::{Broker, password};
use quaid_tests::{DeviceThread, WAIT, command, twin_config};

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
