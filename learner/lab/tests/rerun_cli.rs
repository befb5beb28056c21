//! `--rerun FILE.rrd` on `quaid validate`, `eval` and `sim`: the recording is read back with
//! Rerun's own decoder (the version the SDK wrote it with) and holds the robot's links as
//! transforms with their geometry, the path, heading and course, and the time series on the
//! robot's clock.
#![cfg(feature = "rerun")]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use re_chunk::Chunk;
use re_log_types::LogMsg;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
const POLICY: &str = "learner/results/policies/gait-normal";

/// What one entity holds over the whole recording.
#[derive(Debug, Default)]
struct Entity {
    /// Rows logged on the `robot_time` timeline, and their times (ns).
    temporal_rows: usize,
    times_ns: Vec<i64>,
    /// Rows logged as static.
    static_rows: usize,
    /// Component names (`Transform3D:translation`, `Scalars:scalars`, …).
    components: Vec<String>,
}

fn read(file: &Path) -> BTreeMap<String, Entity> {
    let reader = std::io::BufReader::new(std::fs::File::open(file).unwrap_or_else(|e| panic!("{}: {e}", file.display())));
    let mut entities: BTreeMap<String, Entity> = BTreeMap::new();
    for msg in re_log_encoding::DecoderApp::decode_eager(reader).expect("an .rrd file") {
        let LogMsg::ArrowMsg(_, arrow) = msg.expect("a message that decodes") else { continue };
        let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
        let e = entities.entry(chunk.entity_path().to_string().trim_start_matches('/').to_string()).or_default();
        if chunk.is_static() {
            e.static_rows += chunk.num_rows();
        } else {
            let time = chunk.timelines().iter().find(|(name, _)| name.as_str() == "robot_time").map(|(_, t)| t).unwrap_or_else(|| panic!("{} is logged off the robot_time timeline", chunk.entity_path()));
            e.temporal_rows += chunk.num_rows();
            e.times_ns.extend(time.times_raw().iter().copied());
        }
        for d in chunk.component_descriptors() {
            let name = d.display_name().to_string();
            if !e.components.contains(&name) {
                e.components.push(name);
            }
        }
    }
    entities
}

fn quaid(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_quaid")).args(args).current_dir(ROOT).output().unwrap();
    assert!(out.status.success(), "`quaid {}` failed:\n{}", args.join(" "), String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn has(entities: &BTreeMap<String, Entity>, path: &str, component: &str) -> usize {
    let e = entities.get(path).unwrap_or_else(|| panic!("no entity {path} in the recording; it has {:?}", entities.keys().collect::<Vec<_>>()));
    assert!(e.components.iter().any(|c| c.contains(component)), "{path} has no {component}: {:?}", e.components);
    e.temporal_rows
}

#[test]
fn a_validation_recording_holds_the_robot_its_course_and_the_time_series() {
    let dir = std::env::temp_dir().join(format!("quaid-rerun-validate-{}", std::process::id()));
    let file = dir.join("line.rrd");
    std::fs::create_dir_all(&dir).unwrap();
    let out = quaid(&["validate", "--checkpoint", POLICY, "--course", "line", "--max-time-s", "10", "--out", dir.to_str().unwrap(), "--rerun", file.to_str().unwrap()]);
    assert!(out.contains("recorded:"), "{out}");
    let rows = quaid_lab::validate::read_trajectory(&dir.join("trajectory.csv")).unwrap();
    let e = read(&file);
    // Every link of the URDF: its geometry once, its transform every control step.
    let twin = quaid_sim::Twin::from_config(quaid_sim::TwinConfig::default()).unwrap();
    let links: Vec<String> = twin.link_poses().into_iter().map(|(name, ..)| name).collect();
    assert_eq!(links.len(), 9, "the body and two links per leg: {links:?}");
    for link in &links {
        let path = format!("world/robot/{link}");
        assert_eq!(has(&e, &path, "Transform3D"), rows.len(), "{path}: one transform per row of trajectory.csv");
        assert!(e[&path].static_rows >= 1 && e[&path].components.iter().any(|c| c.contains("Mesh3D")), "{path}: {:?}", e[&path]);
    }
    for (path, component) in [("world/heading", "Arrows3D"), ("world/path", "LineStrips3D")] {
        assert!(has(&e, path, component) > 0, "{path}");
    }
    for path in ["world/course", "world/course/waypoints", "world/platform"] {
        assert!(e.get(path).is_some_and(|x| x.static_rows > 0), "{path}: {:?}", e.get(path));
    }
    // The time series: one value per control step after the reset, on the robot's clock.
    let steps = rows.len() - 1;
    for name in quaid_lab::recording::servo_names() {
        for series in ["target", "position", "current_a"] {
            assert_eq!(has(&e, &format!("servos/{series}/{name}"), "Scalars"), rows.len(), "servos/{series}/{name}");
        }
    }
    for term in ["distance", "yaw_change", "yaw", "roll", "current", "fall", "total"] {
        assert_eq!(has(&e, &format!("reward/{term}"), "Scalars"), steps, "reward/{term}");
    }
    assert_eq!(has(&e, "metrics/yaw_error_abs_rad", "Scalars"), steps);
    let times = &e["reward/total"].times_ns;
    assert!(times.windows(2).all(|w| w[1] > w[0]), "the robot's clock goes forward");
    let span_s = (times[times.len() - 1] - times[0]) as f64 / 1e9;
    let last_t = rows.last().unwrap().t_s;
    assert!((span_s - last_t).abs() < 0.2, "the series span {span_s} s; the trajectory {last_t} s");
    assert!(has(&e, "events", "TextLog") >= 1, "the heading events");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_and_sim_write_recordings_too_and_a_bad_path_is_refused_before_anything_runs() {
    let dir = std::env::temp_dir().join(format!("quaid-rerun-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("eval.rrd");
    quaid(&["eval", "--checkpoint", POLICY, "--heading-offsets", "0,45", "--rerun", file.to_str().unwrap()]);
    let e = read(&file);
    // Two test episodes of the run's length, each a reset and its steps.
    let steps = has(&e, "reward/total", "Scalars");
    assert!(steps >= 2 * 100, "{steps} steps recorded");
    assert_eq!(has(&e, "world/robot/base", "Transform3D"), steps + 2);
    assert_eq!(has(&e, "events", "TextLog"), 2, "one event per test episode");

    let file = dir.join("sim.rrd");
    quaid(&["sim", "--duration", "2", "--rerun", file.to_str().unwrap()]);
    let e = read(&file);
    assert_eq!(has(&e, "world/robot/base", "Transform3D"), 40, "2 s at 20 Hz");
    assert_eq!(has(&e, "servos/current_a/rr_knee", "Scalars"), 40);

    let out = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["sim", "--rerun", "/nonexistent-folder/x.rrd"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent-folder") && err.contains("does not exist"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
