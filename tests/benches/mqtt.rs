//! Cost of the MQTT link: command → telemetry round trip through Mosquitto on loopback to the
//! lockstep twin device (in a thread of this process), and the time per control step through
//! MQTT against the in-process link, in the same run. Starts its own mosquitto.
//!
//!     cargo bench -p quaid-tests --bench mqtt
//!
//! A training step is taken as 1/180 s: one TD3 update per control step runs ≈ 180/s in burn on
//! one core (BENCHMARKS.md), and the update, not the link, sets the pace of training.

use std::time::{Duration, Instant};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use quaid_robot::mqtt::{Endpoint, MqttLink, QoS, Topics};
use quaid_robot::wire::WireMessage;
use quaid_robot::{EpochCommand, Link, ServoCommand, Telemetry};
use quaid_sim::Twin;
use quaid_sim::device::Clock;
use quaid_tests::broker::Broker;
use quaid_tests::{DeviceThread, trot_commands, twin_config};

const STEPS: usize = 2000;
const WARMUP: usize = 200;
const TRAINING_STEP_S: f64 = 1.0 / 180.0;

/// One round trip: send, then wait for the telemetry that acknowledges it; seconds.
fn round_trip(link: &mut dyn Link, cmd: &ServoCommand) -> f64 {
    let t0 = Instant::now();
    link.send(cmd).expect("send");
    let inbound = link.next(Duration::from_secs(5)).expect("telemetry");
    let dt = t0.elapsed().as_secs_f64();
    assert_eq!(inbound.telemetry.last_cmd_seq, cmd.seq);
    dt
}

/// A robot that answers each command at once with a telemetry sample acking it: the link's
/// own round trip (trainer → broker → robot → broker → trainer), without the physics.
fn echo_robot(broker: &Broker, robot: &str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let topics = Topics::new(robot);
    let mut endpoint =
        Endpoint::connect(&broker.config("robot"), &format!("quaid-{robot}-robot"), &[(topics.cmd.as_str(), QoS::AtMostOnce)], None)
            .expect("echo robot connects");
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Some(m) = endpoint.recv_timeout(Duration::from_millis(20)) else { continue };
            let cmd = EpochCommand::decode(&m.payload).expect("valid command").command;
            let t = Telemetry {
                seq: cmd.seq,
                t_us: cmd.t_us,
                positions: cmd.targets,
                current_a: [0.2; 8],
                last_cmd_seq: cmd.seq,
                frame_wait_us: None,
                supply_v: None,
                imu: None,
                range: None,
            };
            endpoint.publish(&topics.telemetry, QoS::AtMostOnce, false, t.encode()).expect("publish");
        }
    })
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let config = twin_config("");
    let commands = trot_commands(&config, STEPS + WARMUP);
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "bench-0", config.clone(), Clock::Lockstep);
    let mut mqtt = MqttLink::connect(&broker.config("trainer"), "bench-0").expect("connect");
    let stop = Arc::new(AtomicBool::new(false));
    let echo = echo_robot(&broker, "echo-0", stop.clone());
    let mut echo_link = MqttLink::connect(&broker.config("trainer"), "echo-0").expect("connect");
    let mut twin = Twin::from_config(config).expect("twin");
    // Interleaved step by step, so that all three see the same machine load.
    let (mut in_process, mut over_mqtt, mut link_only) = (Vec::new(), Vec::new(), Vec::new());
    for (k, cmd) in commands.iter().enumerate() {
        let times = [round_trip(&mut twin, cmd), round_trip(&mut mqtt, cmd), round_trip(&mut echo_link, cmd)];
        if k >= WARMUP {
            in_process.push(times[0]);
            over_mqtt.push(times[1]);
            link_only.push(times[2]);
        }
    }
    stop.store(true, Ordering::Relaxed);
    echo.join().expect("echo robot");
    drop(mqtt);
    device.stop();

    over_mqtt.sort_by(f64::total_cmp);
    in_process.sort_by(f64::total_cmp);
    link_only.sort_by(f64::total_cmp);
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
    let us = |s: f64| s * 1e6;
    println!("| link | steps | mean µs | p50 µs | p99 µs | max µs |");
    println!("|---|---|---|---|---|---|");
    for (name, xs) in [
        ("in-process twin (one control step)", &in_process),
        ("MQTT → lockstep twin device (round trip incl. the step)", &over_mqtt),
        ("MQTT → echo robot (round trip, link only)", &link_only),
    ] {
        println!(
            "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} |",
            xs.len(),
            us(mean(xs)),
            us(percentile(xs, 0.5)),
            us(percentile(xs, 0.99)),
            us(xs[xs.len() - 1])
        );
    }
    let overhead = mean(&over_mqtt) - mean(&in_process);
    let overhead_p50 = percentile(&over_mqtt, 0.5) - percentile(&in_process, 0.5);
    println!();
    println!("MQTT overhead per control step: {:.0} µs mean, {:.0} µs p50 (MQTT step − in-process step)", us(overhead), us(overhead_p50));
    println!("MQTT step / in-process step: {:.2} (mean), {:.2} (p50)", mean(&over_mqtt) / mean(&in_process), percentile(&over_mqtt, 0.5) / percentile(&in_process, 0.5));
    println!(
        "overhead / training step (1/180 s = {:.0} µs): {:.1} % (mean), {:.1} % (p50)",
        us(TRAINING_STEP_S),
        100.0 * overhead / TRAINING_STEP_S,
        100.0 * overhead_p50 / TRAINING_STEP_S
    );
}
