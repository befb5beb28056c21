//! `quaid twin`, the binary, as a robot on a real Mosquitto: the same streams as the in-process
//! twin, a last will that announces its death, and bad input logged once per kind.

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use quaid_robot::mqtt::{Endpoint, MqttLink, QoS, Topics};
use quaid_robot::{Link, LinkError, RobotState, ServoCommand};
use quaid_sim::Twin;
use quaid_tests::broker::{Broker, password};
use quaid_tests::{Observer, exit_within, trot_commands, twin_config};

mod common;
use common::{WAIT, read_in_background, signal, spawn_twin};

/// Starts `quaid train --quiet` with `run` (TOML) and an MQTT `[link]` to `robot` on `broker`,
/// its run into `dir/run`.
fn spawn_trainer(broker: &Broker, robot: &str, run: &str, dir: &std::path::Path) -> Child {
    let config = dir.join("train.toml");
    let link = format!("[link]\nkind = \"mqtt\"\nbroker = \"{}\"\nrobot = \"{robot}\"\nusername = \"trainer\"\npassword_env = \"QUAID_TEST_PW\"\n", broker.url());
    std::fs::write(&config, format!("{run}{link}")).unwrap();
    Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["train", "--quiet", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.join("run"))
        .env("QUAID_TEST_PW", password("trainer"))
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .expect("quaid train starts")
}

#[test]
fn the_twin_binary_streams_what_the_in_process_twin_does_and_its_last_will_says_offline() {
    let broker = Broker::start();
    let mut child = spawn_twin(&broker, "bin-0");
    let config = twin_config("seed = 3");
    let commands = trot_commands(&config, 100);
    let mut twin = Twin::from_config(config).unwrap();
    let mut link = MqttLink::connect(&broker.config("trainer"), "bin-0").unwrap();
    for cmd in &commands {
        twin.send(cmd).unwrap();
        let expected = twin.next(WAIT).unwrap();
        link.send(cmd).unwrap();
        let got = link.next(WAIT).unwrap();
        assert_eq!(got, expected, "step {}", cmd.seq);
    }

    // Killed without a goodbye: the broker publishes the last will, and the link says so.
    let mut observer = Observer::connect(&broker.config("observer"), "bin-0", "test-lwt");
    observer.status_until(WAIT, |s| s.state == RobotState::Online);
    let killed = Instant::now();
    child.kill().unwrap();
    child.wait().unwrap();
    let status = observer.status_until(WAIT, |s| s.state == RobotState::Offline);
    eprintln!("offline announced {:?} after the kill", killed.elapsed());
    assert_eq!(status.seq, 0, "the last will itself");
    // A client that subscribes later still sees it (retained).
    Observer::connect(&broker.config("observer"), "bin-0", "test-late").status_until(WAIT, |s| s.state == RobotState::Offline);
    match link.next(Duration::from_millis(500)) {
        Err(LinkError::Down(why)) => assert!(why.contains("offline"), "{why}"),
        other => panic!("expected the link to report the robot offline, got {other:?}"),
    }
}

#[test]
fn the_twin_binary_logs_each_kind_of_bad_input_once() {
    let broker = Broker::start();
    let mut child = spawn_twin(&broker, "log-0");
    let topics = Topics::new("log-0");
    let mut raw = Endpoint::connect(&broker.config("trainer"), "test-raw", &[], None).unwrap();
    let bad: [&[u8]; 6] = [
        b"{not json",
        br#"{"v":3,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
        br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0]}"#,
        br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,1e39,0,0,0,0]}"#,
        br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,-7,0,0,0,0]}"#,
        &[b'x'; 5000],
    ];
    for _ in 0..3 {
        for payload in bad {
            raw.publish(&topics.cmd, QoS::AtMostOnce, false, payload.to_vec()).unwrap();
        }
    }
    let mut observer = Observer::connect(&broker.config("observer"), "log-0", "test-log");
    let status = observer.status_until(WAIT, |s| s.rejected.total() == 18);
    for count in [status.rejected.malformed, status.rejected.wrong_version, status.rejected.wrong_length] {
        assert_eq!(count, 3);
    }
    assert_eq!((status.rejected.non_finite, status.rejected.out_of_range, status.rejected.too_large), (3, 3, 3));
    // Still serving.
    let mut link = MqttLink::connect(&broker.config("trainer"), "log-0").unwrap();
    link.send(&ServoCommand { seq: 1, t_us: 0, targets: [0.0; 8] }).unwrap();
    assert_eq!(link.wait_ack(1, WAIT).unwrap().telemetry.last_cmd_seq, 1);
    child.kill().unwrap();
    child.wait().unwrap();
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    let logged: Vec<&str> = stderr.lines().filter(|l| l.contains("refused a payload")).collect();
    assert_eq!(logged.len(), 6, "one line per kind:\n{stderr}");
    for kind in ["TooLarge", "Malformed", "WrongVersion", "WrongLength", "NonFinite", "OutOfRange"] {
        assert!(logged.iter().any(|l| l.contains(kind)), "{kind} not logged:\n{stderr}");
    }
}

#[test]
fn killing_the_training_process_trips_the_twins_watchdog_and_nothing_late_is_applied() {
    use quaid_robot::WatchdogState;
    use quaid_sim::device::Clock;
    use quaid_tests::DeviceThread;

    let broker = Broker::start();
    let robot = "kill-0";
    let device = DeviceThread::start(&broker, robot, twin_config("[device]\nwatchdog = \"limp\"\nwatchdog_ms = 200"), Clock::Realtime);
    let dir = std::env::temp_dir().join(format!("quaid-kill-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    // The real trainer, on the real-time twin through Mosquitto, as it would drive the hardware.
    let mut trainer = spawn_trainer(&broker, robot, "[run]\nepisode_steps = 100\n", &dir);
    let mut observer = Observer::connect(&broker.config("observer"), robot, "test-kill");
    let running = observer.status_until(Duration::from_secs(20), |s| s.commands.applied >= 20);
    assert_eq!(running.watchdog, WatchdogState::Ok);
    trainer.kill().unwrap();
    let killed = Instant::now();
    trainer.wait().unwrap();
    let tripped = observer.status_until(WAIT, |s| s.watchdog != WatchdogState::Ok);
    assert_eq!(tripped.watchdog, WatchdogState::Limp);
    // In the twin's own clock: from the last command it applied to tripping.
    let latency = Duration::from_micros(tripped.watchdog_tripped_us - tripped.last_command_us);
    eprintln!("the watchdog tripped {latency:?} after the last command (device clock), seen {:?} after the kill", killed.elapsed());
    assert!(latency >= Duration::from_millis(200) && latency <= Duration::from_millis(300), "the watchdog took {latency:?} (timeout 200 ms)");
    // Nothing arrives after the trainer's death, and nothing late is applied.
    std::thread::sleep(Duration::from_millis(500));
    let report = device.stop();
    assert_eq!(report.status.commands.applied, tripped.commands.applied, "{:?}", report.status.commands);
    assert!(report.twin.is_limp());
    eprintln!("watchdog tripped {latency:?} after the trainer was killed; {} commands applied", tripped.commands.applied);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn sigterm_stops_the_twin_binary_cleanly_with_its_own_offline_status() {
    let broker = Broker::start();
    let mut child = spawn_twin(&broker, "term-0");
    let mut observer = Observer::connect(&broker.config("observer"), "term-0", "test-term");
    observer.status_until(WAIT, |s| s.state == RobotState::Online);
    signal(&child, "TERM");
    let status = exit_within(&mut child, WAIT);
    assert!(status.success(), "{status:?}");
    let offline = observer.status_until(WAIT, |s| s.state == RobotState::Offline);
    assert!(offline.seq > 0, "the twin's own offline status, not the broker's last will: {offline:?}");
}

#[test]
fn ctrl_c_stops_training_cleanly_keeping_the_networks_the_summary_and_whole_log_lines() {
    let out = std::env::temp_dir().join(format!("quaid-sigint-{}", std::process::id()));
    std::fs::remove_dir_all(&out).ok();
    let mut child = Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["train", "--steps", "200000", "--quiet", "--out", out.to_str().unwrap()])
        .env("RUST_BACKTRACE", "0")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Into the warm-up's episodes (each ends with a line in episodes.csv).
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count()) < 4 {
        assert!(Instant::now() < deadline, "no episodes after 60 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&child, "INT");
    let status = exit_within(&mut child, Duration::from_secs(10));
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    assert!(!status.success() && stderr.contains("stopped on request") && stderr.contains("checkpoints/resume") && stderr.contains("--resume"), "{status:?}: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["error"].as_str().unwrap().contains("stopped on request"), "{summary}");
    let steps = summary["steps"].as_u64().unwrap();
    assert!(steps > 0 && steps < 200_000, "{summary}");
    for f in ["actor.bpk", "critic.bpk", "encoder.bpk", "meta.json", "trainer.bin", "env.bin", "td3_state.bin"] {
        assert!(out.join("checkpoints/resume").join(f).is_file(), "{f}");
    }
    // Every log line is whole: as many fields as the header.
    for file in ["episodes.csv", "updates.csv"] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        assert!(text.ends_with('\n') || text.is_empty(), "{file} ends mid-line");
        let mut lines = text.lines();
        let fields = lines.next().unwrap().split(',').count();
        assert!(lines.all(|l| l.split(',').count() == fields), "{file} has a cut-off line");
    }
    // And it goes on from there: 300 steps more.
    let more = (steps + 300).to_string();
    let resumed = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["train", "--quiet", "--steps", &more, "--resume", out.to_str().unwrap()]).env("RUST_BACKTRACE", "0").output().unwrap();
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success() && stderr.contains(&format!("at step {steps}")), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!((summary["steps"].as_u64(), summary["transitions"].as_u64(), &summary["error"]), (Some(steps + 300), Some(steps + 300), &serde_json::Value::Null), "{summary}");
    std::fs::remove_dir_all(out).ok();
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok()).expect("VmRSS")
}

/// A scaled soak: `quaid train` driving `quaid twin` through Mosquitto. Neither process's memory
/// floor grows by 10 % or more over the 30 s after the replay buffer is full and updates have begun.
/// `QUAID_SOAK_S=3600` soaks an hour instead, printing both RSS every minute (RELIABILITY.md).
#[test]
fn a_soak_through_mosquitto_holds_both_processes_memory_steady() {
    let broker = Broker::start();
    let robot = "soak-0";
    let mut twin = spawn_twin(&broker, robot);
    let dir = std::env::temp_dir().join(format!("quaid-soak-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let soak_s: u64 = std::env::var("QUAID_SOAK_S").map_or(30, |s| s.parse().expect("QUAID_SOAK_S: seconds"));
    let run = "[run]\nepisodes = 1000000\nepisode_steps = 200\nwarmup_steps = 500\nreplay_capacity = 2000\ntest_every = 10\n[td3]\nhidden = [32, 32]\nbatch_size = 32\n[encoder]\nhidden = 8\n";
    let mut trainer = spawn_trainer(&broker, robot, run, &dir);
    // Measured from when the replay buffer is full and updates, test rounds and a periodic
    // checkpoint (5000 steps) have all run once — 30 training episodes, 6000 steps — whatever
    // the machine's load.
    let rows = || std::fs::read_to_string(dir.join("run/episodes.csv")).map_or(0, |t| t.lines().filter(|l| l.starts_with("train")).count());
    let deadline = Instant::now() + Duration::from_secs(90);
    while rows() < 30 {
        assert!(Instant::now() < deadline, "the soak did not get going: {} episodes in 90 s", rows());
        std::thread::sleep(Duration::from_millis(100));
    }
    // RSS rises and falls by a few MB with each checkpoint and plot (measured: 31 → 35 → 31 MB
    // over two minutes): a leak raises the floor, so the floors of the first and the last 10 s
    // are compared, sampled 4× a second.
    let began = Instant::now();
    let (mut samples, mut reported) = (Vec::new(), 0);
    while began.elapsed() < Duration::from_secs(soak_s) {
        std::thread::sleep(Duration::from_millis(250));
        samples.push((began.elapsed().as_secs_f64(), rss_kib(trainer.id()), rss_kib(twin.id())));
        if soak_s > 60 && began.elapsed().as_secs() / 60 > reported {
            reported = began.elapsed().as_secs() / 60;
            eprintln!("soak {:>5.0} s: RSS trainer {} KiB, twin {} KiB, {} training episodes", began.elapsed().as_secs_f64(), rss_kib(trainer.id()), rss_kib(twin.id()), rows());
        }
    }
    let floor = |from: f64, to: f64| {
        let window = samples.iter().filter(|s| (from..to).contains(&s.0));
        window.fold((u64::MAX, u64::MAX), |(t, w), s| (t.min(s.1), w.min(s.2)))
    };
    let (early, late) = (floor(0.0, 10.0), floor(soak_s as f64 - 10.0, f64::INFINITY));
    let steps = std::fs::read_to_string(dir.join("run/episodes.csv")).unwrap().lines().count();
    signal(&trainer, "INT");
    exit_within(&mut trainer, Duration::from_secs(10));
    signal(&twin, "TERM");
    exit_within(&mut twin, WAIT);
    eprintln!("RSS floor trainer {} → {} KiB, twin {} → {} KiB over {soak_s} s ({steps} episode rows)", early.0, late.0, early.1, late.1);
    assert!(steps > 20, "the soak hardly ran: {steps} episodes");
    assert!((late.0 as f64) < 1.1 * early.0 as f64, "the trainer grew from {} to {} KiB", early.0, late.0);
    assert!((late.1 as f64) < 1.1 * early.1 as f64, "the twin grew from {} to {} KiB", early.1, late.1);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn ctrl_c_stops_a_trainer_waiting_for_a_silent_robot_within_a_second_and_says_how_to_go_on() {
    let broker = Broker::start();
    let dir = std::env::temp_dir().join(format!("quaid-silent-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    // The broker is up, no robot answers: the trainer rides out the outage (limit 300 s).
    let config = dir.join("train.toml");
    let link = format!("[link]\nkind = \"mqtt\"\nbroker = \"{}\"\nrobot = \"silent-0\"\nusername = \"trainer\"\npassword_env = \"QUAID_TEST_PW\"\n", broker.url());
    std::fs::write(&config, link).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["train", "--quiet", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.join("run"))
        .env("QUAID_TEST_PW", password("trainer"))
        .env("RUST_BACKTRACE", "1")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = read_in_background(child.stderr.take().unwrap());
    let deadline = Instant::now() + Duration::from_secs(30);
    while stderr.lock().unwrap().matches("waiting for robot `silent-0`: no telemetry for").count() < 2 {
        assert!(Instant::now() < deadline, "no progress lines while waiting:\n{}", stderr.lock().unwrap());
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&child, "INT");
    let status = exit_within(&mut child, Duration::from_secs(2));
    std::thread::sleep(Duration::from_millis(100));
    let stderr = stderr.lock().unwrap().clone();
    assert_eq!(status.code(), Some(130), "{stderr}");
    // A stop, not a failure: where it stopped and how to go on, no "Error:" and no backtrace.
    assert!(stderr.contains("stopped on request at step 0") && stderr.contains("--resume"), "{stderr}");
    assert!(!stderr.contains("Error") && !stderr.contains("backtrace"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("run/summary.json")).unwrap()).unwrap();
    assert!(summary["error"].as_str().unwrap().contains("stopped on request"), "{summary}");
    assert!(dir.join("run/checkpoints/resume/trainer.bin").is_file());
    std::fs::remove_dir_all(dir).ok();
}

