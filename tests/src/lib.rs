//! Shared helpers for the cross-crate tests in `tests/tests/`.

pub mod broker;
pub mod train;

use quaid_robot::{QUAID_ROBOT_CONFIG, RobotConfig, ServoCommand};
use quaid_sim::{StepOutput, Twin, TwinConfig};

/// The default twin configuration with `overrides` (TOML) merged over it.
pub fn twin_config(overrides: &str) -> TwinConfig {
    TwinConfig::from_toml_str(overrides, "<test>", ".".into()).expect("test configuration is valid")
}

/// Sends `targets` as command `seq` and advances one control period.
pub fn step(twin: &mut Twin, seq: u64, targets: [f32; 8]) -> StepOutput {
    let t_us = (twin.truth().time_s * 1e6) as u64;
    twin.command(&ServoCommand { seq, t_us, targets }).expect("valid command");
    twin.advance()
}

/// Mean and (population) standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The 1.17 kg robot first shipped (robot/quaid.toml): the tests that edit a robot's URDF or
/// configuration as text edit this one.
pub fn quaid() -> RobotConfig {
    RobotConfig::from_toml_str(QUAID_ROBOT_CONFIG, "<quaid>").unwrap()
}

/// A config with the body clamped in the air and one physics step per control period, so that
/// the servo's motion is sampled every 5 ms; no link latency, so a command acts at once.
pub const BENCH: &str = "
[physics]
physics_hz = 200.0
control_period_s = 0.005
[servo_link]
latency_s = 0.0
jitter_s = 0.0
[platform]
body_fixed_at_m = 0.5
";

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use quaid_robot::mqtt::{BrokerConfig, Endpoint, QoS, Topics};
use quaid_robot::wire::WireMessage;
use quaid_robot::{LinkError, Status, Telemetry};
use quaid_sim::device::{self, Clock, DeviceReport};
use quaid_sim::scripted::Script;

/// How long the MQTT tests wait for an answer that should come.
pub const WAIT: Duration = Duration::from_secs(5);

/// Trainer-side clock for commands: microseconds since `epoch`.
pub fn command(seq: u64, epoch: Instant, targets: [f32; 8]) -> ServoCommand {
    ServoCommand { seq, t_us: epoch.elapsed().as_micros() as u64, targets }
}

/// `quaid twin` in a thread of this process.
pub struct DeviceThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<DeviceReport, LinkError>>>,
}

impl DeviceThread {
    /// Starts the device for `robot` and waits until its retained status says it is up.
    pub fn start(broker: &broker::Broker, robot: &str, config: TwinConfig, clock: Clock) -> Self {
        Self::start_as(broker, "robot", robot, config, clock)
    }

    /// The same, logged in as `user`.
    pub fn start_as(broker: &broker::Broker, user: &str, robot: &str, config: TwinConfig, clock: Clock) -> Self {
        let device = Self::spawn_as(broker, user, robot, config, clock);
        let mut observer = Observer::connect(&broker.config("observer"), robot, "test-ready");
        observer.status_until(Duration::from_secs(10), |s| s.state != quaid_robot::RobotState::Offline);
        device
    }

    /// Starts the device without waiting for its status (which the broker may refuse).
    pub fn spawn_as(broker: &broker::Broker, user: &str, robot: &str, config: TwinConfig, clock: Clock) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (cfg, id, flag) = (broker.config(user), robot.to_string(), stop.clone());
        let handle = std::thread::spawn(move || {
            let twin = Twin::from_config(config).map_err(|e| LinkError::Down(e.to_string()))?;
            device::run(twin, &cfg, &id, clock, &flag)
        });
        Self { stop, handle: Some(handle) }
    }

    /// Stops the device and returns its report.
    pub fn stop(mut self) -> DeviceReport {
        self.stop.store(true, Ordering::Relaxed);
        let handle = self.handle.take().expect("running");
        handle.join().expect("the device thread does not panic").expect("the device ran")
    }
}

impl Drop for DeviceThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A read-only client of a robot's status and telemetry (its own client id).
pub struct Observer {
    pub endpoint: Endpoint,
    topics: Topics,
    pub status: Option<Status>,
    pub telemetry: Vec<(Instant, Telemetry)>,
    /// Statuses seen with the robot offline (its last will, or its clean exit).
    pub offline_seen: usize,
    /// Telemetry payloads that did not decode (someone else's garbage on the topic).
    pub bad_telemetry: usize,
}

impl Observer {
    pub fn connect(config: &BrokerConfig, robot: &str, client_id: &str) -> Self {
        let topics = Topics::new(robot);
        let subs = [(topics.status.as_str(), QoS::AtLeastOnce), (topics.telemetry.as_str(), QoS::AtMostOnce)];
        let endpoint = Endpoint::connect(config, &format!("{client_id}-{robot}"), &subs, None).expect("observer connects");
        Self { endpoint, topics, status: None, telemetry: Vec::new(), offline_seen: 0, bad_telemetry: 0 }
    }

    /// Reads until a status satisfies `until` (panics with the last one seen after `timeout`).
    pub fn status_until(&mut self, timeout: Duration, until: impl Fn(&Status) -> bool) -> Status {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.status.filter(|s| until(s)) {
                return s;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(!left.is_zero(), "no matching status within {timeout:?}; last seen: {:?}", self.status);
            self.read(left.min(Duration::from_millis(50)));
        }
    }

    /// Reads for up to `timeout`, filing status and telemetry.
    pub fn read(&mut self, timeout: Duration) {
        if let Some(m) = self.endpoint.recv_timeout(timeout) {
            if m.topic == self.topics.status {
                let status = Status::decode(&m.payload).expect("the robot's status decodes");
                self.offline_seen += usize::from(status.state == quaid_robot::RobotState::Offline);
                self.status = Some(status);
            } else if m.topic == self.topics.telemetry {
                match Telemetry::decode(&m.payload) {
                    Ok(t) => self.telemetry.push((Instant::now(), t)),
                    Err(_) => self.bad_telemetry += 1,
                }
            }
        }
    }
}

/// `n` commands of the configuration's scripted trot, one per control period (seq from 1,
/// `t_us` = the command's time on the twin's clock).
pub fn trot_commands(config: &TwinConfig, n: usize) -> Vec<ServoCommand> {
    let twin = Twin::from_config(config.clone()).expect("twin");
    let script = Script::walk(&config.gait, &twin.robot().config).expect("gait");
    let period = twin.control_period_s();
    (0..n)
        .map(|k| {
            let t = k as f64 * period;
            ServoCommand { seq: k as u64 + 1, t_us: (t * 1e6) as u64, targets: script.targets(t) }
        })
        .collect()
}

/// Waits at most `timeout` for `child` to exit.
pub fn exit_within(child: &mut std::process::Child, timeout: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(Instant::now() < deadline, "still running {timeout:?} after the signal");
        std::thread::sleep(Duration::from_millis(20));
    }
}
