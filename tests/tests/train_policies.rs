//! The shipped policies (learner/results/policies) on the twin: they still walk, and one follows
//! the line and the quasi-circle; the scripted steering walker follows every course.


use quaid_learner::TrainConfig;
use quaid_lab::twin::open_env;
use quaid_tests::train::out_dir;

/// The shipped best policies (learner/results/policies: actor + frozen encoder + config) still
/// walk on a twin of another seed: a regression test of the twin, the environment, the gait and
/// the policy format together (one round of the 0°/±45° test episodes each).
#[test]
fn the_shipped_policies_still_walk() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/results/policies");
    for strategy in ["gait-yaw", "gait-uniform", "gait-normal"] {
        let dir = root.join(strategy);
        let config = TrainConfig::load(&dir.join("config.toml")).unwrap();
        let mut twin = quaid_lab::twin::twin_config(&config).unwrap();
        twin.seed = 1000;
        let mut env = open_env(&config, twin).unwrap();
        let eval = quaid_learner::evaluate(&config, &mut env, &dir, &config.run.test_heading_offsets_deg, 1).unwrap();
        let distance = quaid_learner::record::metric(&eval.mean, "distance_m");
        assert!(distance >= 1.0, "{strategy}: {distance} m along the heading");
    }
}

#[test]
fn a_shipped_policy_follows_the_line_and_the_quasi_circle() {
    use quaid_lab::course::{Course, FollowConfig};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/results/policies/gait-normal");
    let config = TrainConfig::load(&dir.join("config.toml")).unwrap();
    // (course, heading period, most cross-track error allowed): measured (the policy shipped on
    // 2026-12-15) the line in 6.7 s, 0.09 m off it at most; the circle in 20.4 s, 0.29 m off at
    // most (the one before: 7.7 s, 0.21 m; 20.9 s, 0.28 m) (period 1 s: at 0.4 m/s
    // the paper's 5 s carries this robot off the platform between headings).
    for (name, period_s, max_xt) in [("line", 5.0, 0.35), ("quasi_circle", 1.0, 0.45)] {
        let course = Course::load(name).unwrap();
        let follow = FollowConfig { period_s, ..Default::default() };
        let v = quaid_lab::validate::validate_policy(&config, &dir, &course, &follow, 60.0, 1000, Default::default()).unwrap();
        assert!(v.completed, "{name}: {v:?}");
        assert_eq!((v.waypoints_reached, v.interventions), (course.waypoints.len() - 1, 0), "{name}");
        assert!(v.cross_track_max_m <= max_xt, "{name}: {} m off the course", v.cross_track_max_m);
        assert!(v.path_m >= 0.95 * 2.8 && v.trajectory.len() > 20, "{name}: path {} m", v.path_m);
        // The headings point at the waypoints: on the line, about straight ahead.
        if name == "line" {
            assert!(v.trajectory.iter().all(|r| r.heading_rad.abs() < 0.35), "{:?}", v.trajectory.iter().map(|r| r.heading_rad).collect::<Vec<_>>());
        }
        let out = out_dir(&format!("validate-{name}"));
        v.save(&out).unwrap();
        let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
        assert_eq!(csv.lines().count(), v.trajectory.len() + 1);
        assert!(std::fs::read_to_string(out.join("validation.json")).unwrap().contains("\"completed\": true"));
        std::fs::remove_dir_all(out).ok();
    }
}

/// Validation without a learned policy: the reference gait steered by its stride per side
/// (`SteeringWalker`) follows all three courses on the twin at the paper's 5 s heading period.
#[test]
fn a_scripted_steering_walker_follows_every_course() {
    use quaid_lab::course::{Course, FollowConfig};
    // On the 1.17 kg robot: quaid-lite does not turn by stride difference (tests/twin_walk.rs).
    let config = TrainConfig::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/configs/robot-quaid.toml")).unwrap();
    // Measured (seed 1000): line 25.8 s, 0.03 m off at most; quasi-circle 69.0 s, 0.09 m;
    // figure eight 125.0 s, 0.09 m; no interventions.
    for (name, max_s) in [("line", 40.0), ("quasi_circle", 100.0), ("figure_eight", 170.0)] {
        let course = Course::load(name).unwrap();
        let v = quaid_lab::validate::validate_walker(&config, &course, &FollowConfig::default(), 180.0, 1000, Default::default()).unwrap();
        assert!(v.completed, "{name}: {:?}", v.stopped);
        assert_eq!((v.waypoints_reached, v.interventions), (course.waypoints.len() - 1, 0), "{name}");
        assert!(v.cross_track_max_m <= 0.15, "{name}: {} m off the course", v.cross_track_max_m);
        assert!(v.time_s <= max_s, "{name}: {} s", v.time_s);
        let length: f64 = course.waypoints.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        assert!(v.path_m >= length - 0.4, "{name}: path {} m of a {length} m course", v.path_m);
        // The heading controller re-aims at least every 5 s and once per waypoint.
        let headings = v.trajectory.iter().filter(|r| r.event == "heading" || r.event == "reached").count();
        assert!(headings >= (v.time_s / 5.0) as usize && headings >= course.waypoints.len() - 1, "{name}: {headings} headings in {} s", v.time_s);
    }
    // A configuration it cannot steer is refused by name.
    let direct = TrainConfig::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/configs/paper-normal.toml")).unwrap();
    let err = quaid_lab::validate::SteeringWalker::new(&direct).err().unwrap().to_string();
    assert!(err.contains("action.mode"), "{err}");
}
