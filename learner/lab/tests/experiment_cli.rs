//! `quaid experiment --quick` and `quaid validate --walker` end to end, through the binary.

use std::path::{Path, PathBuf};
use std::process::Command;

fn quaid(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_quaid")).args(args).current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).env("RUST_BACKTRACE", "0").output().unwrap();
    assert!(out.status.success(), "quaid {args:?}: {}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    out
}

fn non_empty(path: &Path) {
    let len = std::fs::metadata(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).len();
    assert!(len > 0, "{} is empty", path.display());
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("quaid-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

#[test]
fn the_quick_experiment_writes_every_artefact_and_continues_where_it_stopped() {
    let out = tmp("experiment");
    let out_s = out.to_str().unwrap();
    quaid(&["experiment", "--quick", "--out", out_s]);
    let strategies = ["normal", "uniform", "yaw"];
    let courses = ["line-5s", "line-1s", "quasi_circle-5s", "quasi_circle-1s", "figure_eight-5s", "figure_eight-1s"];
    for f in ["summary.md", "results.csv", "experiment.toml", "learning_curves.svg", "learning_curves.png"] {
        non_empty(&out.join(f));
    }
    for c in courses {
        non_empty(&out.join(format!("trajectories-{c}.png")));
        non_empty(&out.join(format!("trajectories-{c}.svg")));
    }
    for s in strategies {
        let run = out.join("runs").join(s).join("seed0");
        for f in ["summary.json", "tests.csv", "learning_curve.png", "checkpoints/best/actor.bpk"] {
            non_empty(&run.join(f));
        }
        for c in courses {
            for f in ["validation.json", "trajectory.csv", "trajectory.png", "trajectory.svg"] {
                non_empty(&run.join("validate").join(c).join(f));
            }
        }
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let results = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(results.lines().count(), 1 + strategies.len() * courses.len(), "{results}");
    for s in strategies {
        assert!(summary.contains(&format!("| {s} | figure_eight, 1 s |")), "{summary}");
    }

    // Stopped here: one run cut off in training, one validation missing. The same command
    // trains only that run again and validates only what is missing; the rest is kept as it was.
    let kept = out.join("runs/yaw/seed0/summary.json");
    let kept_before = std::fs::read(&kept).unwrap();
    let kept_time = std::fs::metadata(&kept).unwrap().modified().unwrap();
    let cut = out.join("runs/normal/seed0");
    std::fs::remove_file(cut.join("summary.json")).unwrap();
    let normal_tests = std::fs::read_to_string(cut.join("tests.csv")).unwrap();
    std::fs::remove_file(out.join("runs/uniform/seed0/validate/line-5s/validation.json")).unwrap();
    let uniform_line = std::fs::read_to_string(out.join("runs/uniform/seed0/validate/line-5s/trajectory.csv")).unwrap();
    quaid(&["experiment", "--quick", "--out", out_s]);
    assert_eq!(std::fs::metadata(&kept).unwrap().modified().unwrap(), kept_time, "a finished run is not trained again");
    assert_eq!(std::fs::read(&kept).unwrap(), kept_before);
    // Retrained and revalidated from scratch, deterministically: the same results.
    assert_eq!(std::fs::read_to_string(cut.join("tests.csv")).unwrap(), normal_tests);
    assert_eq!(std::fs::read_to_string(out.join("runs/uniform/seed0/validate/line-5s/trajectory.csv")).unwrap(), uniform_line);
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), results);
    // --report redraws from what is there, training nothing: the same numbers.
    std::fs::remove_file(out.join("results.csv")).unwrap();
    let stdout = quaid(&["experiment", "--quick", "--report", "--out", out_s]).stdout;
    assert!(String::from_utf8_lossy(&stdout).contains("3 of 3 runs"), "{}", String::from_utf8_lossy(&stdout));
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), results);
    assert_eq!(std::fs::metadata(&kept).unwrap().modified().unwrap(), kept_time);

    // Across machines: `--list` prints one command per run; two shards into two folders, their
    // runs copied into one and reported, make the same report as the one unsharded run.
    let listed = String::from_utf8(quaid(&["experiment", "--quick", "--list", "--out", "OUT"]).stdout).unwrap();
    let commands: Vec<&str> = listed.lines().collect();
    assert_eq!(commands.len(), 3, "{listed}");
    assert!(commands[1].ends_with("--quick --out OUT --shard 2/3"), "{listed}");
    let (a, b) = (tmp("experiment-shard-a"), tmp("experiment-shard-b"));
    quaid(&["experiment", "--quick", "--shard", "1/2", "--out", a.to_str().unwrap()]);
    quaid(&["experiment", "--quick", "--shard", "2/2", "--out", b.to_str().unwrap()]);
    assert!(a.join("runs/normal/seed0").is_dir() && a.join("runs/yaw/seed0").is_dir() && !a.join("runs/uniform").exists());
    assert!(b.join("runs/uniform/seed0").is_dir() && !b.join("runs/normal").exists());
    let copied = std::process::Command::new("cp").args(["-r", b.join("runs/uniform").to_str().unwrap(), a.join("runs").to_str().unwrap()]).status().unwrap();
    assert!(copied.success());
    quaid(&["experiment", "--quick", "--report", "--out", a.to_str().unwrap()]);
    assert_eq!(std::fs::read_to_string(a.join("results.csv")).unwrap(), results, "the merged shards' report");
    let bad = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["experiment", "--quick", "--shard", "3/2"]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("is not a shard"));
    for dir in [out, a, b] {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn the_scripted_walker_validates_a_course_without_a_policy() {
    let out = tmp("walker");
    let stdout = quaid(&["validate", "--walker", "--course", "line", "--out", out.to_str().unwrap()]).stdout;
    let stdout = String::from_utf8_lossy(&stdout);
    assert!(stdout.contains("line: completed — 7/7 waypoints"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("validation.json")).unwrap()).unwrap();
    assert_eq!((v["completed"].as_bool(), v["interventions"].as_u64()), (Some(true), Some(0)), "{v}");
    for f in ["trajectory.csv", "trajectory.png", "trajectory.svg"] {
        non_empty(&out.join(f));
    }
    // A bad course and an impossible period are refused by name, nothing written.
    let bad = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["validate", "--walker", "--course", "nowhere", "--out", out.join("x").to_str().unwrap()]).env("RUST_BACKTRACE", "0").output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("course `nowhere`"), "{}", String::from_utf8_lossy(&bad.stderr));
    let bad = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["validate", "--walker", "--course", "line", "--period-s", "0"]).env("RUST_BACKTRACE", "0").output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("period_s"), "{}", String::from_utf8_lossy(&bad.stderr));
    assert!(!out.join("x").exists());
    // A validation already there is kept, unless it is to be replaced.
    let again = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["validate", "--walker", "--course", "line", "--out", out.to_str().unwrap()]).env("RUST_BACKTRACE", "0").output().unwrap();
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("--overwrite"), "{}", String::from_utf8_lossy(&again.stderr));
    quaid(&["validate", "--walker", "--course", "line", "--overwrite", "--out", out.to_str().unwrap()]);
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn a_validation_run_is_rendered_and_without_an_adapter_everything_else_is_still_written() {
    let out = tmp("render");
    let rendered = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["validate", "--walker", "--course", "line", "--render", "--out", out.to_str().unwrap()]).env_remove("XDG_RUNTIME_DIR").output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&rendered.stdout), String::from_utf8_lossy(&rendered.stderr));
    assert!(rendered.status.success() && stdout.contains("robot.gif"), "{stdout}\n{stderr}");
    // Headless (no session), nothing but what quaid says: no graphics stack's probing noise.
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
    for f in ["topdown.png", "robot.gif", "validation.json"] {
        non_empty(&out.join(f));
    }
    // The GIF has a frame per 0.1 s of the ≈ 26 s run.
    let gif = std::fs::read(out.join("robot.gif")).unwrap();
    let frames = gif.windows(2).filter(|w| w == &[0x21, 0xF9]).count();
    assert!((200..400).contains(&frames), "{frames} frames");
    // No adapter at all (Mesa's drivers hidden): a clear error, the rest written anyway.
    let bare = tmp("render-bare");
    let no = Command::new(env!("CARGO_BIN_EXE_quaid"))
        .args(["validate", "--walker", "--course", "line", "--render", "--out", bare.to_str().unwrap()])
        .env("RUST_BACKTRACE", "0")
        .env("VK_ICD_FILENAMES", "/nonexistent.json")
        .env("VK_DRIVER_FILES", "/nonexistent.json")
        .env("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent.json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&no.stderr);
    assert!(!no.status.success() && stderr.contains("no graphics adapter") && stderr.contains("mesa-vulkan-drivers"), "{stderr}");
    for f in ["validation.json", "trajectory.csv", "trajectory.png"] {
        non_empty(&bare.join(f));
    }
    assert!(!bare.join("topdown.png").exists());
    for d in [out, bare] {
        std::fs::remove_dir_all(d).ok();
    }
}
