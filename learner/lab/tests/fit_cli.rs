//! `quaid record` and `quaid fit`, the binary: a recording from the twin, a fit of it that writes
//! a twin `quaid sim` runs as it is, its JSON, and clear refusals.

use std::path::Path;
use std::process::{Command, Output};

fn quaid(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quaid")).args(args).current_dir(dir).env("RUST_BACKTRACE", "0").output().unwrap()
}

#[test]
fn record_then_fit_writes_a_twin_that_runs() {
    let dir = std::env::temp_dir().join(format!("quaid-fit-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("short.toml"), "[steps]\nhold_s = 0.4\n[chirp]\nduration_s = 2.0\n[shift]\ncycles = 1\n[gait]\nbouts = 2\nbout_s = 3.0\n").unwrap();
    let out = quaid(&dir, &["record", "--script", "short.toml", "--out", "robot.jsonl"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("recorded"));
    let again = quaid(&dir, &["record", "--out", "robot.jsonl"]);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("nothing was overwritten"));

    let out = quaid(&dir, &["fit", "--log", "robot.jsonl", "--evals", "12", "--only", "stall torque,latency", "--bootstrap", "2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["params"].as_array().unwrap().len(), 2);
    // The bootstrap's two refits: each parameter's largest distance from the fit, and a verdict
    // that holds it.
    assert_eq!(report["bootstrap_draws"], 2);
    for p in report["params"].as_array().unwrap() {
        let dev = p["bootstrap_max_dev"].as_f64().unwrap_or_else(|| panic!("no bootstrap figure: {p}"));
        assert!(dev.is_finite() && dev >= 0.0, "{p}");
    }
    assert!(report["before_error"]["objective"].as_f64().unwrap() > 0.0);
    assert!(report["after_error"]["objective"].as_f64().unwrap() > 0.0);
    for file in ["twin.toml", "robot.toml", "robot.urdf", "fit.md", "fit.json", "train.toml"] {
        assert!(dir.join("fit-robot").join(file).is_file(), "{file}");
    }
    assert!(std::fs::read_to_string(dir.join("fit-robot/fit.md")).unwrap().contains("each of 2 bootstrap refits"));
    let sim = quaid(&dir, &["sim", "--config", "fit-robot/twin.toml", "--duration", "1"]);
    assert!(sim.status.success(), "the fitted twin runs: {}", String::from_utf8_lossy(&sim.stderr));

    std::fs::write(dir.join("not.jsonl"), "{\"seq\": 1}\n").unwrap();
    let bad = quaid(&dir, &["fit", "--log", "not.jsonl"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("not.jsonl: not a quaid recording"), "{}", String::from_utf8_lossy(&bad.stderr));
    let light = quaid(&dir, &["fit", "--log", "robot.jsonl", "--weighed-kg", "0.1"]);
    assert!(!light.status.success() && String::from_utf8_lossy(&light.stderr).contains("weighed mass"), "{}", String::from_utf8_lossy(&light.stderr));
    let unknown = quaid(&dir, &["fit", "--log", "robot.jsonl", "--only", "wheel size"]);
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("`wheel size`"), "{}", String::from_utf8_lossy(&unknown.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}
