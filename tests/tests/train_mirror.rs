//! Symmetry and steering in training on the twin: the twin driven by mirrored commands walks
//! the mirror image; `run.mirror` stores each step twice; `turn_noise` steers exploration.

use std::path::PathBuf;

use quaid_learner::env::layout::Part;
use quaid_learner::env::{EpisodeKind, Environment};
use quaid_lab::twin::open_env;
use quaid_tests::train::{TWIN_SHORT, config, seeded_twin, twin_run};

/// The twin without noise or jitter, direct actions unfiltered: an action is the
/// servo targets. On the 1.17 kg robot at 200 Hz: quaid-lite, light and bouncy, stands rolled by
/// 0.0025 rad (its mirrored servos quantize and settle each in its own direction) and its turning
/// trot leaves its mirror image within the second (Σ|r − r'| 29 % of Σ|r|, measured).
const TWIN_EXACT: &str = r#"
[twin.robot]
config = "builtin:quaid"
[twin.physics]
physics_hz = 200.0
[run]
turn_noise = 0.0
[action]
mode = "direct"
filter = 0.0
[twin.servo_link]
jitter_s = 0.0
readback_noise_rad = 0.0
[twin.mocap]
position_noise_m = 0.0
orientation_noise_rad = 0.0
dropout_probability = 0.0
"#;

#[test]
fn the_twin_driven_by_mirrored_commands_walks_the_mirror_image() {
    let config = config(TWIN_EXACT);
    let robot = quaid_lab::twin::robot_config(&config).unwrap();
    let env = || open_env(&config, seeded_twin(&config)).unwrap();
    let (mut a, mut b) = (env(), env());
    let layout = a.layout().unwrap().clone();
    let m = layout.mirror().unwrap();
    // A trot turning left (left stride short), and its mirror image: a trot turning right.
    let gait = quaid_robot::Gait::new(config.gait.clone(), &robot).unwrap();
    let (obs_a, obs_b) = (a.reset(EpisodeKind::Test { offset_rad: 0.0 }).unwrap(), b.reset(EpisodeKind::Test { offset_rad: 0.0 }).unwrap());
    // The default observation ends with the clock (sin, cos): a time signal, the same in both.
    let physical = 0..layout.find(Part::Clock).unwrap().start;
    let image = m.obs.apply(&obs_a);
    assert!(physical.clone().all(|i| (image[i] - obs_b[i]).abs() < 1e-3), "standing, the robot is its own mirror image: {image:?} vs {obs_b:?}");
    let (yaw_error, roll) = (layout.find(Part::YawError).unwrap().start, layout.find(Part::Roll).unwrap().start);
    let (mut worst, mut size) = (vec![0f32; obs_a.len()], vec![0f32; obs_a.len()]);
    let mut returns = (0f32, 0f32);
    // One second: contact dynamics are chaotic (rapier's solver order and rounding are not
    // mirror-symmetric), and the two runs drift apart beyond it.
    for k in 0..20 {
        let targets = gait.targets(k as f64 * 0.05 * config.gait.frequency_hz, [0.4, 1.4]);
        let (sa, sb) = (a.step(&targets).unwrap(), b.step(&m.action(&targets)).unwrap());
        assert!(!(sa.truncated || sa.terminal || sb.truncated || sb.terminal), "step {k}: the turning trot fell or was stopped");
        // (Σ|r|, Σ|r − r'|)
        returns.0 += sa.reward.abs();
        returns.1 += (sa.reward - sb.reward).abs();
        let image = m.obs.apply(&sa.obs);
        for i in physical.clone() {
            worst[i] = worst[i].max((image[i] - sb.obs[i]).abs());
            size[i] = size[i].max((image[i] - sa.obs[i]).abs());
        }
    }
    let turned = m.obs.apply(&a.step(&[0.0; 8]).unwrap().obs)[yaw_error];
    eprintln!("returns {returns:?}, turned {:.1}°; per part, |mirror(a) − b| {worst:?}, |mirror(a) − a| {size:?}", turned.to_degrees());
    assert!(turned.abs() > 3f32.to_radians(), "the trot turned only {:.1}°", turned.to_degrees());
    assert!(returns.1 < 0.15 * returns.0, "Σ|r| and Σ|r − r'| {returns:?}: the reward is symmetric");
    assert!(worst[yaw_error] < 0.6f32.to_radians() && worst[roll] < 0.6f32.to_radians(), "{worst:?}");
    // Every part the mirror changes is explained by it: the mirrored run is ten times closer to
    // the image than to the run itself.
    for i in physical.filter(|&i| size[i] > 1e-3) {
        assert!(worst[i] < 0.1 * size[i], "part {i}: {} from the image, {} between image and original", worst[i], size[i]);
    }
}

#[test]
fn with_run_mirror_each_step_is_stored_twice_and_earns_one_update() {
    let (plain, plain_summary) = twin_run(&config(TWIN_SHORT), "mirror-off");
    let mirrored = config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nmirror = true"));
    let (a, summary) = twin_run(&mirrored, "mirror-a");
    let (b, _) = twin_run(&mirrored, "mirror-b");
    assert_eq!(summary.updates, plain_summary.updates, "updates per collected step, not per stored transition");
    assert_eq!(summary.transitions, 2 * plain_summary.transitions);
    assert_eq!(train_rows(&plain)[..2], train_rows(&a)[..2], "the warm-up's episodes are what the robot did");
    assert_ne!(read(&plain, "updates.csv"), read(&a, "updates.csv"), "the learner saw the mirror images");
    same_runs_then_remove(plain, a, b);
}

#[test]
fn turn_noise_steers_exploration_and_repeats_exactly() {
    let (plain, _) = twin_run(&config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nturn_noise = 0.0")), "turn-off");
    let turning = config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nturn_noise = 0.5"));
    let (a, _) = twin_run(&turning, "turn-a");
    let (b, _) = twin_run(&turning, "turn-b");
    let (rows_plain, rows_a) = (train_rows(&plain), train_rows(&a));
    assert_eq!(rows_plain[..2], rows_a[..2], "the warm-up (random actions) has no turn noise");
    assert_ne!(rows_plain[2..], rows_a[2..], "after it, the robot is steered");
    same_runs_then_remove(plain, a, b);
}

fn read(dir: &std::path::Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap()
}

/// The training episodes' rows of a run's episodes.csv.
fn train_rows(dir: &std::path::Path) -> Vec<String> {
    read(dir, "episodes.csv").lines().filter(|l| l.starts_with("train")).map(String::from).collect()
}

/// Runs `a` and `b` (the same seed and configuration) logged the same; all three are removed.
fn same_runs_then_remove(other: PathBuf, a: PathBuf, b: PathBuf) {
    for f in ["updates.csv", "episodes.csv", "tests.csv"] {
        assert_eq!(read(&a, f), read(&b, f), "{f}: the same seed gives the same run");
    }
    for d in [other, a, b] {
        std::fs::remove_dir_all(d).ok();
    }
}
