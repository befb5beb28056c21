//! Training through Mosquitto to the twin as a device (`quaid twin`'s loop in a thread): the
//! same run as in-process, broker restarts and a frozen broker ridden out, a broker gone for good
//! stopping the run. Each test starts its own broker; Mosquitto must be installed.

use std::time::Duration;

use quaid_learner::{TrainConfig, TrainOptions, train};
use quaid_robot::mqtt::{LinkConfig, LinkKind};
use quaid_sim::device::Clock;
use quaid_tests::broker::{Broker, password};
use quaid_tests::train::{TWIN_SHORT, config, out_dir, seeded_twin, twin_run};
use quaid_lab::twin::open_env;
use quaid_tests::DeviceThread;

#[test]
fn training_through_mosquitto_to_the_twin_is_the_in_process_run() {
    let config = config(TWIN_SHORT);
    let (local, _) = twin_run(&config, "link-local");
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "train-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "train-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), ..LinkConfig::default() };
    let remote_config = TrainConfig { link, ..config.clone() };
    let (remote, summary) = twin_run(&remote_config, "link-mqtt");
    let report = device.stop();
    assert!(report.status.commands.applied >= summary.steps, "{:?}", report.status.commands);
    for file in ["episodes.csv", "updates.csv", "tests.csv"] {
        assert_eq!(std::fs::read_to_string(local.join(file)).unwrap(), std::fs::read_to_string(remote.join(file)).unwrap(), "{file} differs between the in-process and the MQTT link");
    }
    let saved = std::fs::read_to_string(remote.join("config.toml")).unwrap();
    // The learning curve reads back from tests.csv and draws the same SVG the run wrote.
    let rounds = quaid_learner::logs::read_tests(&remote.join("tests.csv")).unwrap();
    let redrawn = out_dir("curve-redrawn");
    std::fs::create_dir_all(&redrawn).unwrap();
    quaid_lab::plot::learning_curve(&quaid_learner::RunDir::new(&redrawn).learning_curve(), &rounds).unwrap();
    for f in ["learning_curve.svg", "learning_curve.png"] {
        assert_eq!(std::fs::read(redrawn.join(f)).unwrap(), std::fs::read(remote.join(f)).unwrap(), "{f}");
    }
    std::fs::remove_dir_all(redrawn).ok();
    assert!(!saved.contains(&password("trainer")), "the broker password is not saved with the run");
    for d in [local, remote] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A robot on one broker and its trainer on another, the two Mosquittos joined by a bridge
/// (how a site's broker joins a lab's): the same run as in-process.
#[test]
fn training_through_two_bridged_brokers_is_the_in_process_run() {
    let config = config(TWIN_SHORT);
    let (local, _) = twin_run(&config, "link-local-bridged");
    let (robots, trainers) = Broker::start_bridged();
    let device = DeviceThread::start(&robots, "bridged-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: trainers.url(), robot: "bridged-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), ..LinkConfig::default() };
    let (remote, summary) = twin_run(&TrainConfig { link, ..config.clone() }, "link-bridged");
    let report = device.stop();
    assert!(report.status.commands.applied >= summary.steps, "{:?}", report.status.commands);
    for file in ["episodes.csv", "updates.csv", "tests.csv"] {
        assert_eq!(std::fs::read_to_string(local.join(file)).unwrap(), std::fs::read_to_string(remote.join(file)).unwrap(), "{file} differs between the in-process run and the bridged one");
    }
    for d in [local, remote] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// The trainer rides out broker outages: Mosquitto SIGKILLed and restarted 5 times, then frozen
/// (SIGSTOP) for 6 s, during a 20k-step run through `quaid twin`'s device loop. The run
/// completes; each outage ends its episode (marked in episodes.csv) and nothing across a gap is
/// learned; every step's transition is stored once.
#[test]
fn training_through_mosquitto_rides_out_broker_restarts_and_a_frozen_broker() {
    let text = TWIN_SHORT.replace("episodes = 4", "episodes = 40").replace("episode_steps = 50", "episode_steps = 500").replace("replay_capacity = 1000", "replay_capacity = 30000").replace("test_every = 2", "test_every = 20");
    let config = config(&text);
    let mut broker = Broker::start();
    let device = DeviceThread::start(&broker, "outage-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "outage-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), outage_limit_s: 30.0, ..LinkConfig::default() };
    let remote = TrainConfig { link: link.clone(), ..config.clone() };
    let out = out_dir("outage");
    let run_out = out.clone();
    let trainer = std::thread::spawn(move || {
        let mut env = open_env(&remote, seeded_twin(&remote)).unwrap();
        let summary = train(&remote, &mut env, &run_out, &TrainOptions::default());
        (summary, env.counters())
    });
    let episodes = |out: &std::path::Path| std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count().saturating_sub(1));
    let wait_for = |n: usize| {
        let deadline = std::time::Instant::now() + Duration::from_secs(120);
        while episodes(&out) < n {
            assert!(std::time::Instant::now() < deadline, "the run is stuck at {} episodes", episodes(&out));
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    for k in 1..=5 {
        wait_for(5 * k);
        broker.restart_after(Duration::from_millis(300 * k as u64));
    }
    wait_for(30);
    broker.freeze_for(Duration::from_secs(6));
    let (summary, counters) = trainer.join().unwrap();
    let summary = summary.unwrap_or_else(|e| panic!("the run did not ride out the outages: {e:#}"));
    drop(device.stop());
    assert_eq!(summary.steps, 20_000);
    assert_eq!(summary.transitions, summary.steps, "every step's transition stored once");
    // Each restart or freeze costs one outage, unless it fell between two exchanges.
    assert!(counters.outages >= 4, "{counters:?}");
    assert!(counters.outage_max_s < 10.0, "{counters:?}");
    eprintln!("{} outages, {:.1} s in all, the longest {:.1} s", counters.outages, counters.outage_s, counters.outage_max_s);
    // Each outage ended its episode, marked in the log.
    let log = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "outages").unwrap();
    let marked: f64 = log.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<f64>().unwrap()).sum();
    assert_eq!(marked as u64, counters.outages, "{counters:?}");
    std::fs::remove_dir_all(out).ok();
}

/// A broker that does not come back: the run gives up after `link.outage_limit_s`, with an
/// error that says so, and keeps its networks.
#[test]
fn a_broker_gone_for_good_stops_the_run_after_the_outage_limit_with_the_networks_saved() {
    let config = config(&TWIN_SHORT.replace("episodes = 4", "episodes = 40"));
    let mut broker = Broker::start();
    let device = DeviceThread::start(&broker, "gone-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "gone-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), outage_limit_s: 2.0, ..LinkConfig::default() };
    let remote = TrainConfig { link, ..config.clone() };
    let out = out_dir("gone");
    let run_out = out.clone();
    let trainer = std::thread::spawn(move || {
        let mut env = open_env(&remote, seeded_twin(&remote)).unwrap();
        train(&remote, &mut env, &run_out, &TrainOptions::default()).map(|_| ())
    });
    while std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count()) < 3 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let killed = std::time::Instant::now();
    broker.kill();
    let err = format!("{:#}", trainer.join().unwrap().unwrap_err());
    let waited = killed.elapsed();
    assert!(err.contains("stayed down") && err.contains("outage_limit_s"), "{err}");
    assert!(waited >= Duration::from_secs(2) && waited < Duration::from_secs(10), "gave up after {waited:?}");
    assert!(out.join("checkpoints/resume/actor.bpk").is_file() && out.join("checkpoints/resume/env.bin").is_file());
    drop(device);
    std::fs::remove_dir_all(out).ok();
}
