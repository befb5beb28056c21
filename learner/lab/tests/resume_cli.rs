//! `quaid train`, the binary, killed mid-episode again and again and resumed each time with
//! `--resume`: the run ends as if it never stopped, file for file.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use quaid_tests::exit_within;

/// A file's bytes with the values of burnpack's `param_id` fields zeroed: burn draws parameter
/// ids at random in each process (every weight and every other byte is compared).
fn without_param_ids(path: &std::path::Path) -> Vec<u8> {
    let mut bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let key = b"hparam_id\x1b";
    let at: Vec<usize> = bytes.windows(key.len()).enumerate().filter(|(_, w)| *w == key).map(|(i, _)| i + key.len()).collect();
    assert_eq!(at.is_empty(), path.extension().is_none_or(|e| e != "bpk"), "{}: param ids found {} times", path.display(), at.len());
    for i in at {
        bytes[i..i + 8].fill(0);
    }
    bytes
}

/// The resumable-run test's configuration: small networks, a replay ring that wraps (15k of
/// 20k steps), a resumable checkpoint every 1000 steps.
const KILLED_RUN: &str = r#"seed = 5
[run]
episode_steps = 100
warmup_steps = 1000
test_every = 10
test_heading_offsets_deg = [0.0, 90.0]
replay_capacity = 15000
checkpoint_every_steps = 1000
selection_rounds = 3
[encoder]
hidden = 8
[td3]
hidden = [32, 32]
batch_size = 32
"#;

#[test]
fn a_run_killed_ten_times_and_resumed_each_time_ends_as_if_it_never_stopped() {
    let dir = std::env::temp_dir().join(format!("quaid-killed-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("run.toml");
    std::fs::write(&config, KILLED_RUN).unwrap();
    let spawn = |args: &[&std::ffi::OsStr], log: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_quaid"))
            .args(["train", "--quiet", "--steps", "20000"])
            .args(args)
            .env("RUST_BACKTRACE", "0")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap()
    };
    let (whole, killed) = (dir.join("whole"), dir.join("killed"));
    let arg = std::ffi::OsStr::new;
    // The run that is never stopped, beside the one that is.
    let mut uninterrupted = spawn(&[arg("--config"), config.as_os_str(), arg("--out"), whole.as_os_str()], &dir.join("whole.log"));
    let mut child = spawn(&[arg("--config"), config.as_os_str(), arg("--out"), killed.as_os_str()], &dir.join("killed-0.log"));
    // Ten kill points from a fixed xorshift stream, in training steps (as episodes.csv shows
    // them, an episode at a time), each kill 0–200 ms after the point is passed: mid-episode.
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut points: Vec<u64> = (0..10).map(|_| 300 + (next() * 19_000.0) as u64).collect();
    points.sort();
    let progress = || {
        let text = std::fs::read_to_string(killed.join("episodes.csv")).unwrap_or_default();
        let steps = |l: &str| -> Option<u64> {
            let v: Vec<&str> = l.split(',').collect();
            Some(v.get(2)?.parse::<u64>().ok()? + v.get(3)?.parse::<u64>().ok()?)
        };
        text.lines().filter(|l| l.starts_with("train")).filter_map(steps).max().unwrap_or(0)
    };
    let mut kills = 0;
    for point in &points {
        let deadline = Instant::now() + Duration::from_secs(300);
        while progress() < *point {
            assert!(child.try_wait().unwrap().is_none(), "the run ended before step {point}");
            assert!(Instant::now() < deadline, "no progress to step {point} in 300 s");
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_secs_f64(next() * 0.2));
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        child = spawn(&[arg("--resume"), killed.as_os_str()], &dir.join(format!("killed-{kills}.log")));
    }
    let status = exit_within(&mut child, Duration::from_secs(600));
    let log = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert!(status.success(), "the last resumed run failed: {}", log(&format!("killed-{kills}.log")));
    let status = exit_within(&mut uninterrupted, Duration::from_secs(600));
    assert!(status.success(), "the uninterrupted run failed: {}", log("whole.log"));
    // Every restart after the first checkpoint went on from one.
    let resumed = (1..=kills).filter(|k| log(&format!("killed-{k}.log")).contains("at step")).count();
    assert!(resumed >= points.iter().filter(|p| **p > 1100).count(), "only {resumed} of 10 restarts went on from a checkpoint (kill points {points:?})");
    let mut files = vec!["episodes.csv".to_string(), "updates.csv".into(), "tests.csv".into(), "replay.log".into()];
    for ck in ["best", "latest", "resume"] {
        for f in ["actor.bpk", "critic.bpk", "actor_target.bpk", "critic_target.bpk", "encoder.bpk"] {
            files.push(format!("checkpoints/{ck}/{f}"));
        }
    }
    // (The optimizers' files name their moments by burn's parameter ids, random per process: their
    // equality shows in every update after a resume, i.e. in updates.csv and the networks.)
    for f in ["td3_state.bin", "env.bin"] {
        files.push(format!("checkpoints/resume/{f}"));
    }
    // The same test rounds' checkpoints are the candidates (those written after a checkpoint and
    // those that left the best five since are gone), and the same one is selected.
    let candidates = |run: &std::path::Path| {
        let mut names: Vec<String> = std::fs::read_dir(run.join("checkpoints/candidates")).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        names
    };
    assert_eq!(candidates(&whole).len(), 5, "{:?}", candidates(&whole));
    assert_eq!(candidates(&whole), candidates(&killed));
    for name in candidates(&whole) {
        files.push(format!("checkpoints/candidates/{name}/actor.bpk"));
    }
    files.extend(["checkpoints/selected/actor.bpk".into(), "selection.csv".into()]);
    for f in &files {
        let (a, b) = (without_param_ids(&whole.join(f)), without_param_ids(&killed.join(f)));
        assert!(a == b, "{f} differs between the uninterrupted run ({} bytes) and the killed one ({} bytes)", a.len(), b.len());
    }
    let summary: serde_json::Value = serde_json::from_str(&log("killed/summary.json")).unwrap();
    assert_eq!((summary["steps"].as_u64(), summary["transitions"].as_u64()), (Some(20000), Some(15000)), "{summary}");
    std::fs::remove_dir_all(dir).ok();
}
