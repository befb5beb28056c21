//! A fleet through the `quaid` binary: in-process twins, and `quaid twin` processes through
//! Mosquitto — every robot's transitions tagged and none lost, one killed and rejoining, the
//! run stopped and resumed.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{KillOnDrop, read_in_background, signal, spawn_twins};
use quaid_tests::broker::{Broker, password};
use quaid_tests::exit_within;

const SMALL: &str = "[run]\nepisode_steps = 100\nwarmup_steps = 300\ntest_every = 4\ncheckpoint_every_steps = 1000\nselection_rounds = 0\n[td3]\nhidden = [32, 32]\nbatch_size = 32\n[encoder]\nhidden = 8\n";

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

/// Training episodes' steps per robot in `episodes.csv` (the `robot` column is the 20th).
fn episodes_by_robot(run: &Path) -> std::collections::BTreeMap<String, (usize, u64)> {
    let text = std::fs::read_to_string(run.join("episodes.csv")).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let [robot, source, steps] = ["robot", "source", "steps"].map(|c| header.iter().position(|h| *h == c).unwrap_or(usize::MAX));
    let mut by = std::collections::BTreeMap::new();
    for f in lines.map(|l| l.split(',').collect::<Vec<_>>()).filter(|f| f.len() == header.len() && f[0] == "train") {
        assert_eq!(f[source], "twin", "{f:?}");
        let e: &mut (usize, u64) = by.entry(f[robot].to_string()).or_default();
        (e.0, e.1) = (e.0 + 1, e.1 + f[steps].parse::<u64>().unwrap());
    }
    by
}

/// Every transition the learner received, per robot, adds up to the run's steps and its replay.
fn none_lost(run: &Path, robots: &[&str]) -> Vec<u64> {
    let s = summary(run);
    let by: Vec<(String, u64)> = serde_json::from_value(s["transitions_by_robot"].clone()).unwrap();
    assert_eq!(by.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), robots, "{s}");
    let sum: u64 = by.iter().map(|(_, n)| n).sum();
    assert_eq!(sum, s["steps"].as_u64().unwrap(), "{s}");
    assert_eq!(sum, s["transitions"].as_u64().unwrap(), "{s}");
    // An episode's row counts a last step cut short by an intervention, which is not learned;
    // an episode cut by a stop or an outage has no row (here: at most two per robot).
    let rows = episodes_by_robot(run);
    for (name, n) in &by {
        let (episodes, steps) = rows[name];
        assert!(*n > 0 && steps + 200 >= *n && steps <= *n + episodes as u64, "robot {name}: {n} transitions, {steps} steps in {episodes} episodes");
    }
    by.into_iter().map(|(_, n)| n).collect()
}

#[test]
fn in_process_twins_train_one_policy_and_the_fleet_run_resumes() {
    let dir = std::env::temp_dir().join(format!("quaid-fleet-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    // --robots replaces the file's robot.
    std::fs::write(dir.join("fleet.toml"), format!("{SMALL}[link]\nrobot = \"solo\"\n")).unwrap();
    let run = dir.join("run");
    let quaid = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_quaid")).args(args).output().unwrap();
    let out = quaid(&["train", "--quiet", "--config", dir.join("fleet.toml").to_str().unwrap(), "--robots", "left,right", "--steps", "2000", "--out", run.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("robot `left`:") && stdout.contains("robot `right`:"), "{stdout}");
    let first = none_lost(&run, &["left", "right"]);
    assert!(run.join("fleet_curve.png").is_file() && run.join("learning_curve.png").is_file());
    // The learner kept to one update per step after the warm-up: twins wait for it.
    let s = summary(&run);
    let (steps, updates) = (s["steps"].as_u64().unwrap(), s["updates"].as_u64().unwrap());
    assert!(updates + 64 + 2 >= steps - 300, "{updates} updates for {steps} steps");
    // Test rounds share their heading offsets among the robots.
    let text = std::fs::read_to_string(run.join("episodes.csv")).unwrap();
    assert!(text.lines().any(|l| l.starts_with("test,") && l.ends_with(",left,twin")) && text.lines().any(|l| l.starts_with("test,") && l.ends_with(",right,twin")));

    // Going on to a new total: each robot from where it stood, the counts carried on.
    let out = quaid(&["train", "--quiet", "--resume", run.to_str().unwrap(), "--steps", "3000"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let second = none_lost(&run, &["left", "right"]);
    assert!(second.iter().zip(&first).all(|(b, a)| b > a), "{first:?} → {second:?}");
    // A robot listed twice is refused by name.
    let out = quaid(&["train", "--quiet", "--config", dir.join("fleet.toml").to_str().unwrap(), "--robots", "left,left", "--steps", "100", "--out", dir.join("bad").to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("`left` is listed twice"), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(dir).ok();
}

/// Two `quaid twin` processes (one serving two robots) and one learner through Mosquitto: all
/// three robots' transitions arrive, tagged, none lost; SIGKILLing one process parks its robot
/// while the others train on, and restarting it rejoins it; Ctrl-C and `--resume` carry on.
#[test]
fn twin_processes_train_one_policy_through_mosquitto_and_a_killed_one_rejoins() {
    let broker = Broker::start();
    let dir = std::env::temp_dir().join(format!("quaid-fleet-mqtt-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let mut pair = KillOnDrop(spawn_twins(&broker, "pair", 2));
    let mut lone = KillOnDrop(spawn_twins(&broker, "lone", 1));
    let robots = ["pair-1", "pair-2", "lone"];
    let link = format!(
        "[link]\nkind = \"mqtt\"\nbroker = \"{}\"\nrobots = {robots:?}\nsimulated = {robots:?}\nusername = \"trainer\"\npassword_env = \"QUAID_TEST_PW\"\ntelemetry_timeout_ms = 500\noutage_limit_s = 60\n",
        broker.url()
    );
    std::fs::write(dir.join("fleet.toml"), format!("{SMALL}{link}")).unwrap();
    let run = dir.join("run");
    let mut trainer = KillOnDrop(Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["train", "--quiet", "--steps", "1000000", "--config"])
        .arg(dir.join("fleet.toml"))
        .arg("--out")
        .arg(&run)
        .env("QUAID_TEST_PW", password("trainer"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap());
    let stderr = read_in_background(trainer.stderr.take().unwrap());
    let episodes = |robot: &str| episodes_by_robot(&run).get(robot).map_or(0, |e| e.0);
    let wait_for = |what: &str, until: &dyn Fn() -> bool| {
        let deadline = Instant::now() + Duration::from_secs(90);
        while !until() {
            assert!(Instant::now() < deadline, "{what} within 90 s; the trainer said:\n{}", stderr.lock().unwrap());
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    wait_for("every robot's first episodes", &|| robots.iter().all(|r| episodes(r) >= 3));

    lone.kill().unwrap();
    lone.wait().unwrap();
    wait_for("`lone` parked", &|| stderr.lock().unwrap().contains("robot `lone` parked"));
    let (parked_at, pair_at) = (episodes("lone"), episodes("pair-1"));
    wait_for("the others training on", &|| episodes("pair-1") >= pair_at + 3 && episodes("pair-2") >= 3);
    assert_eq!(episodes("lone"), parked_at, "a killed robot ran episodes");

    let mut lone = KillOnDrop(spawn_twins(&broker, "lone", 1));
    wait_for("`lone` rejoining", &|| stderr.lock().unwrap().contains("robot `lone` rejoined") && episodes("lone") >= parked_at + 2);
    signal(&trainer, "INT");
    assert!(exit_within(&mut trainer, Duration::from_secs(20)).code() != Some(0));
    assert!(summary(&run)["error"].as_str().unwrap().contains("stopped on request"));
    let stopped = none_lost(&run, &robots);

    // Resumed to a little more: every robot from where it stood.
    let steps = summary(&run)["steps"].as_u64().unwrap() + 600;
    let out = Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["train", "--quiet", "--resume", run.to_str().unwrap(), "--steps", &steps.to_string()])
        .env("QUAID_TEST_PW", password("trainer"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let resumed = none_lost(&run, &robots);
    assert!(resumed.iter().zip(&stopped).all(|(b, a)| b > a), "{stopped:?} → {resumed:?}");
    for twin in [&mut pair, &mut lone] {
        signal(twin, "TERM");
        exit_within(twin, Duration::from_secs(5));
    }
    std::fs::remove_dir_all(dir).ok();
}
