//! What the CLI tests share: `quaid twin` on a test broker, signals, a child's output.
#![allow(dead_code)] // each test file uses some of these

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use quaid_robot::RobotState;
use quaid_tests::Observer;
use quaid_tests::broker::{Broker, password};

pub const WAIT: Duration = Duration::from_secs(5);

/// Starts `quaid twin` (lockstep, seed 3) and waits for its retained status.
pub fn spawn_twin(broker: &Broker, robot: &str) -> Child {
    spawn_twins(broker, robot, 1)
}

/// Starts `quaid twin --robots n` (robots ROBOT-1 … ROBOT-n; ROBOT itself for one) and waits
/// for each one's retained status.
pub fn spawn_twins(broker: &Broker, robot: &str, n: u16) -> Child {
    let child = Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["twin", "--broker", &broker.url(), "--robot", robot, "--seed", "3", "--robots", &n.to_string()])
        .args(["--username", "robot", "--password-env", "QUAID_TEST_PW"])
        .env("QUAID_TEST_PW", password("robot"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("quaid twin starts");
    let ids: Vec<String> = if n == 1 { vec![robot.into()] } else { (1..=n).map(|i| format!("{robot}-{i}")).collect() };
    for id in ids {
        Observer::connect(&broker.config("observer"), &id, "test-up").status_until(WAIT, |s| s.state == RobotState::Online);
    }
    child
}

pub fn signal(child: &Child, name: &str) {
    assert!(Command::new("kill").args([&format!("-{name}"), &child.id().to_string()]).status().unwrap().success());
}


/// Everything `from` writes, gathered on a thread as it comes.
pub fn read_in_background(mut from: impl Read + Send + 'static) -> std::sync::Arc<std::sync::Mutex<String>> {
    let text = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let sink = text.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n @ 1..) = from.read(&mut buf) {
            sink.lock().unwrap().push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    });
    text
}

/// A child process killed when the test lets go of it (a failed assertion included), so that
/// no twin outlives its test.
pub struct KillOnDrop(pub Child);

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
