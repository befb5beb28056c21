//! Cost of the MQTT link: command → telemetry round trip through Mosquitto on loopback to the
//! lockstep twin device (in a thread of this process), and the time per control step through
//! MQTT against the in-process link, in the same run. Starts its own mosquitto.
//!
//!     cargo bench -p quaid-tests --bench mqtt
//!
//! A training step is taken as 1/180 s: one TD3 update per control step runs ≈ 180/s in burn on
//! one core (BENCHMARKS.md), and the update, not the link, sets the pace of training.

use std::time::{Duration, Instant};

use quaid_robot::mqtt::MqttLink;
use quaid_robot::{Link, ServoCommand};
use quaid_sim::Twin;
use quaid_sim::device::Clock;
use quaid_tests::broker::Broker;
use quaid_tests::{DeviceThread, trot_commands, twin_config};

const STEPS: usize = 2000;
const WARMUP: usize = 200;
const TRAINING_STEP_S: f64 = 1.0 / 180.0;

/// Per-step round-trip times (send, then wait for the acknowledging telemetry), seconds.
fn run(link: &mut dyn Link, commands: &[ServoCommand]) -> Vec<f64> {
    let mut times = Vec::with_capacity(commands.len());
    for cmd in commands {
        let t0 = Instant::now();
        link.send(cmd).expect("send");
        let inbound = link.next(Duration::from_secs(5)).expect("telemetry");
        times.push(t0.elapsed().as_secs_f64());
        assert_eq!(inbound.telemetry.last_cmd_seq, cmd.seq);
    }
    times.drain(..WARMUP);
    times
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
    let mut over_mqtt = run(&mut mqtt, &commands);
    let mut in_process = run(&mut Twin::from_config(config).expect("twin"), &commands);
    drop(mqtt);
    device.stop();

    over_mqtt.sort_by(f64::total_cmp);
    in_process.sort_by(f64::total_cmp);
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
    let us = |s: f64| s * 1e6;
    println!("| link | steps | mean µs | p50 µs | p99 µs | max µs |");
    println!("|---|---|---|---|---|---|");
    for (name, xs) in [("in-process twin", &in_process), ("MQTT → lockstep twin device", &over_mqtt)] {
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
    println!();
    println!("MQTT overhead per control step: {:.0} µs (mean MQTT step − mean in-process step)", us(overhead));
    println!("MQTT step / in-process step: {:.2}", mean(&over_mqtt) / mean(&in_process));
    println!(
        "overhead / training step (1/180 s = {:.0} µs): {:.1} %",
        us(TRAINING_STEP_S),
        100.0 * overhead / TRAINING_STEP_S
    );
}
