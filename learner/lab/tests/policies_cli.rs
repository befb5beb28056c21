//! Every shipped policy (`learner/results/policies/*`) runs with the command its `FROM` file
//! gives, through the binary, and gives the figures committed beside it.

use std::path::Path;
use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// The mean return, distance along the heading (m) and |yaw error| (°) of an evaluation file.
fn figures(eval: &serde_json::Value) -> [f64; 3] {
    let mean = &eval["mean"];
    let metric = |n: &str| mean["metrics"][n].as_f64().unwrap_or_else(|| panic!("no {n} in {mean}"));
    [mean["mean_return"].as_f64().unwrap(), metric("distance_m"), metric("yaw_error_abs_rad").to_degrees()]
}

#[test]
fn every_shipped_policy_runs_with_the_command_in_its_from_file_and_gives_the_committed_figures() {
    let mut checked = Vec::new();
    let dirs = std::fs::read_dir(Path::new(ROOT).join("learner/results/policies")).unwrap();
    for dir in dirs.map(|d| d.unwrap().path()).filter(|d| d.is_dir()) {
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let from = std::fs::read_to_string(dir.join("FROM")).unwrap_or_else(|e| panic!("{name}: no FROM file ({e})"));
        // "… its curve and evaluation are learner/results/X/RUN-*." and "Reproduce its evaluation: quaid eval …"
        let committed = from.split_whitespace().find(|w| w.starts_with("learner/results/") && w.ends_with("-*.")).unwrap_or_else(|| panic!("{name}: FROM names no results"));
        let committed = Path::new(ROOT).join(committed.trim_end_matches("*.").to_string() + "eval.json");
        let command = from.lines().find_map(|l| l.strip_prefix("Reproduce its evaluation: quaid ")).unwrap_or_else(|| panic!("{name}: FROM gives no command"));
        let json = std::env::temp_dir().join(format!("quaid-policy-{name}-{}.json", std::process::id()));
        let out = Command::new(env!("CARGO_BIN_EXE_quaid")).args(command.split_whitespace()).arg("--json").arg(&json).current_dir(ROOT).env("RUST_BACKTRACE", "0").output().unwrap();
        assert!(out.status.success(), "{name}: `quaid {command}` failed:\n{}", String::from_utf8_lossy(&out.stderr));
        let got = figures(&serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap());
        let want = figures(&serde_json::from_str(&std::fs::read_to_string(&committed).unwrap_or_else(|e| panic!("{}: {e}", committed.display()))).unwrap());
        eprintln!("{name}: return {:.2} (committed {:.2}), {:.3} m ({:.3}), {:.1}° ({:.1}°)", got[0], want[0], got[1], want[1], got[2], want[2]);
        // Equal on the machine that shipped them; another CPU's SIMD kernels round differently,
        // and a walk amplifies the difference: within the spread of a policy over twin seeds.
        assert!((got[0] - want[0]).abs() <= 5.0 + 0.1 * want[0].abs(), "{name}: return {} against the committed {}", got[0], want[0]);
        assert!((got[1] - want[1]).abs() <= 0.1, "{name}: {} m against the committed {} m", got[1], want[1]);
        assert!((got[2] - want[2]).abs() <= 2.5, "{name}: {}° against the committed {}°", got[2], want[2]);
        std::fs::remove_file(json).ok();
        checked.push(name);
    }
    assert!(checked.len() >= 5, "only {checked:?}");
}

#[test]
fn eval_names_what_is_wrong_with_its_checkpoint_or_output_before_it_runs() {
    let run = std::env::temp_dir().join(format!("quaid-eval-errors-{}", std::process::id()));
    std::fs::create_dir_all(run.join("checkpoints/empty")).unwrap();
    std::fs::write(run.join("config.toml"), "seed = 1\n").unwrap();
    let fails = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_quaid")).args(args).current_dir(ROOT).env("RUST_BACKTRACE", "0").output().unwrap();
        assert!(!out.status.success() && !String::from_utf8_lossy(&out.stdout).contains("round 0"), "{args:?} ran");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let path = |p: &str| run.join(p).to_string_lossy().into_owned();
    // A run folder instead of one of its checkpoints: the checkpoint to pass.
    let err = fails(&["eval", "--checkpoint", &path("")]);
    assert!(err.contains("is a run, not a checkpoint") && err.contains("checkpoints/best"), "{err}");
    // A stopped run has no `selected`: said so, not that a config is missing.
    let err = fails(&["eval", "--checkpoint", &path("checkpoints/selected")]);
    assert!(err.contains("no checkpoint at") && err.contains("stopped run has") && !err.contains("config.toml"), "{err}");
    let err = fails(&["eval", "--checkpoint", &path("checkpoints/empty")]);
    assert!(err.contains("holds no checkpoint (no actor.bpk)"), "{err}");
    // An output nobody could write: refused before the evaluation, not after it.
    let err = fails(&["eval", "--checkpoint", "learner/results/policies/gait-normal", "--json", &path("no/such/folder/eval.json")]);
    assert!(err.contains("cannot write") && err.contains("does not exist"), "{err}");
    let err = fails(&["train", "--resume", &path("no-such-run")]);
    assert!(err.contains("--resume") && err.contains("does not exist"), "{err}");
    std::fs::remove_dir_all(run).ok();
}
