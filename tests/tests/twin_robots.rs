//! Robot descriptions in the twin: another quadruped loaded from files, legs measured from the
//! URDF and walked on, descriptions refused with the problem named, mass budgets checked
//! against the URDF, built-in robots by name.

use quaid_robot::{QUAID_ROBOT_CONFIG, QUAID_URDF, RobotConfig};
use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{RobotModel, SimError, Twin};
use quaid_tests::{quaid, twin_config};

#[test]
fn another_quadruped_loads_from_files_without_code_changes() {
    // Same joint structure, 30 % longer legs, heavier body, different joint names.
    let dir = std::env::temp_dir().join(format!("quaid-robot-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("urdf")).unwrap();
    let urdf = QUAID_URDF
        .replace(r#"xyz="0 0 -0.075""#, r#"xyz="0 0 -0.0975""#)
        .replace(r#"<mass value="0.85"/>"#, r#"<mass value="1.1"/>"#)
        .replace(r#"origin xyz="0 0 -0.085"/><geometry><sphere"#, r#"origin xyz="0 0 -0.11"/><geometry><sphere"#)
        .replace("_hip\"", "_hip_pitch\"");
    std::fs::write(dir.join("urdf/big.urdf"), urdf).unwrap();
    let config = QUAID_ROBOT_CONFIG.replace("urdf/quaid.urdf", "urdf/big.urdf").replace("_hip\"", "_hip_pitch\"");
    // The gait's leg lengths must follow the URDF: the old ones are refused, naming the field.
    std::fs::write(dir.join("big.toml"), &config).unwrap();
    std::fs::write(dir.join("twin.toml"), "[robot]\nconfig = \"big.toml\"\n").unwrap();
    let err = Twin::from_config(quaid_sim::TwinConfig::load(&dir.join("twin.toml")).unwrap()).err().unwrap().to_string();
    assert!(err.contains("legs.thigh_m = 0.075") && err.contains("0.0975"), "{err}");
    let config = config.replace("thigh_m = 0.075", "thigh_m = 0.0975").replace("shank_m = 0.085", "shank_m = 0.11");
    std::fs::write(dir.join("big.toml"), config).unwrap();
    let twin_toml = dir.join("twin.toml");
    std::fs::write(&twin_toml, "[robot]\nconfig = \"big.toml\"\n").unwrap();

    let mut twin = Twin::from_config(quaid_sim::TwinConfig::load(&twin_toml).unwrap()).unwrap();
    let default_height = Twin::from_config(twin_config("")).unwrap().nominal_height_m();
    assert!(twin.nominal_height_m() > default_height + 0.02, "{} vs {default_height}", twin.nominal_height_m());
    let nominal = twin.nominal_height_m();
    run_script(&mut twin, &Script::Stand, 5.0, |_| {});
    assert!((twin.truth().position_m[2] - nominal).abs() < 0.015);
    std::fs::remove_dir_all(dir).ok();
}

/// A differently built quadruped: a third longer legs whose shanks are bare cylinders (no foot
/// sphere), and no `[legs]` in its configuration. Its legs are measured from the URDF to the
/// cylinders' ends, the reference gait's lengths follow from them, and it walks untuned.
#[test]
fn a_robot_with_other_legs_walks_on_the_gait_derived_from_them() {
    let dir = std::env::temp_dir().join(format!("quaid-long-legs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = QUAID_URDF
        .replace(r#"<parent link="fl_thigh"/><child link="fl_shank"/><origin xyz="0 0 -0.075"/>"#, r#"<parent link="fl_thigh"/><child link="fl_shank"/><origin xyz="0 0 -0.10"/>"#)
        .replace(r#"<parent link="fr_thigh"/><child link="fr_shank"/><origin xyz="0 0 -0.075"/>"#, r#"<parent link="fr_thigh"/><child link="fr_shank"/><origin xyz="0 0 -0.10"/>"#)
        .replace(r#"<parent link="rl_thigh"/><child link="rl_shank"/><origin xyz="0 0 -0.075"/>"#, r#"<parent link="rl_thigh"/><child link="rl_shank"/><origin xyz="0 0 -0.10"/>"#)
        .replace(r#"<parent link="rr_thigh"/><child link="rr_shank"/><origin xyz="0 0 -0.075"/>"#, r#"<parent link="rr_thigh"/><child link="rr_shank"/><origin xyz="0 0 -0.10"/>"#)
        .replace(r#"<origin xyz="0 0 -0.0375"/><geometry><capsule radius="0.012" length="0.051"/>"#, r#"<origin xyz="0 0 -0.05"/><geometry><capsule radius="0.012" length="0.076"/>"#)
        .replace(
            "<collision><origin xyz=\"0 0 -0.0405\"/><geometry><capsule radius=\"0.008\" length=\"0.065\"/></geometry></collision>\n    <collision><origin xyz=\"0 0 -0.085\"/><geometry><sphere radius=\"0.012\"/></geometry></collision>",
            r#"<collision><origin xyz="0 0 -0.065"/><geometry><cylinder radius="0.008" length="0.13"/></geometry></collision>"#,
        );
    assert_eq!(urdf.matches("<cylinder").count(), 4, "the test's URDF edit missed");
    std::fs::write(dir.join("long.urdf"), urdf).unwrap();
    let mut config = QUAID_ROBOT_CONFIG.replace("urdf/quaid.urdf", "long.urdf");
    config.replace_range(config.find("[legs]").unwrap()..config.find("[servo]").unwrap(), "");
    std::fs::write(dir.join("long.toml"), &config).unwrap();
    let model = RobotModel::load(&dir.join("long.toml")).unwrap();
    let legs = model.config.legs.unwrap();
    assert!((legs.thigh_m - 0.10).abs() < 1e-9 && (legs.shank_m - 0.13).abs() < 1e-9, "{legs:?}");
    // Legs given wrongly are refused, saying how they are measured.
    std::fs::write(dir.join("wrong.toml"), config.replace("[servo]", "[legs]\nthigh_m = 0.10\nshank_m = 0.065\n\n[servo]")).unwrap();
    let err = RobotModel::load(&dir.join("wrong.toml")).unwrap_err().to_string();
    assert!(err.contains("legs.shank_m = 0.065") && err.contains("0.1300") && err.contains("leave [legs] out"), "{err}");

    // Measured (seeds 0-2, from the centre): the derived trot (stride 0.134 m, lift 0.043 m,
    // hips 0.144 m up) 0.68-0.83 m in 8 s at 34-39° of tilt, the 1 Hz crawl (0.098 m) 0.67-0.74 m
    // in 20 s at 33-34°; no intervention. Its knees carry 1.4× the shipped robot's lever on the
    // same servos: over 20 s its trot sags and falls (README, "The twin").
    for (pattern, duty, hz, seconds, min_forward) in [("trot", 0.5, 1.5, 8.0, 0.5), ("crawl", 0.75, 1.0, 20.0, 0.5)] {
        for seed in 0..3 {
            let text = format!("seed = {seed}\n[robot]\nconfig = \"long.toml\"\n[gait]\npattern = \"{pattern}\"\nduty = {duty}\nfrequency_hz = {hz}\n");
            let mut twin = Twin::from_config(quaid_sim::TwinConfig::from_toml_str(&text, "<test>", dir.clone()).unwrap()).unwrap();
            let script = Script::walk(&twin.config().gait.clone(), &twin.robot().config).unwrap();
            let Script::Walk(walker) = &script else { unreachable!() };
            let p = walker.gait.params.clone();
            let walked = run_script(&mut twin, &script, seconds, |_| {});
            eprintln!("{pattern} seed {seed}: stride {:?}: {:.3} m forward in {seconds} s, tilt {:.1}°, {} interventions", p.stride_m, walked.forward_m, walked.max_tilt_deg, walked.interventions);
            assert_eq!((p.lift_m, p.height_m), (Some(0.043), Some(0.144)), "{pattern}");
            assert_eq!(walked.interventions, 0, "{pattern} seed {seed}");
            assert!(walked.forward_m > min_forward, "{pattern} seed {seed}: {} m", walked.forward_m);
            assert!(walked.max_tilt_deg < 45.0, "{pattern} seed {seed}: tilted {}°", walked.max_tilt_deg);
        }
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_robot_descriptions_give_errors_that_name_the_problem() {
    let config = quaid();
    let dir = std::path::Path::new(".");
    // Malformed URDF.
    let err = RobotModel::new(config.clone(), "<robot name=\"x\"><link name=\"a\">", "broken.urdf", dir).unwrap_err();
    assert!(matches!(err, SimError::Urdf { .. }) && err.to_string().contains("broken.urdf"), "{err}");
    // Unknown joint name.
    let urdf = QUAID_URDF.replace("\"rl_knee\"", "\"rl_elbow\"");
    let err = RobotModel::new(config.clone(), &urdf, "renamed.urdf", dir).unwrap_err().to_string();
    assert!(err.contains("rl_knee") && err.contains("rl_elbow"), "{err}");
    // Calibration outside the URDF's joint limits.
    let urdf = QUAID_URDF.replace(r#"<limit lower="-1.6" upper="1.6""#, r#"<limit lower="-1.6" upper="0.05""#);
    let err = RobotModel::new(config, &urdf, "tight.urdf", dir).unwrap_err().to_string();
    assert!(err.contains("fl_hip") && err.contains("limits"), "{err}");
    // A hip and a knee entry swapped: refused before the robot falls.
    let mut swapped = quaid();
    swapped.joints.swap(2, 3);
    let err = RobotModel::new(swapped, QUAID_URDF, "swapped.toml", dir).unwrap_err().to_string();
    assert!(err.contains("servo 2") && err.contains("swapped"), "{err}");
    // A stance that kneels (the knee's neutral angle far off): refused, naming the leg.
    let mut kneeling = quaid();
    kneeling.joints[1].neutral_rad += 1.2;
    kneeling.joints[1].half_range_rad = 0.1;
    let err = RobotModel::new(kneeling, QUAID_URDF, "kneeling.toml", dir).unwrap_err().to_string();
    assert!(err.contains("stance of leg 0") && err.contains("neutral_rad"), "{err}");
    // Missing files, named.
    let err = RobotModel::load(std::path::Path::new("/nonexistent/robot.toml")).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/robot.toml"), "{err}");
    let err = quaid_sim::TwinConfig::load(std::path::Path::new("/nonexistent/twin.toml")).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/twin.toml"), "{err}");
    let cfg = twin_config("[robot]\nconfig = \"/nonexistent/r.toml\"");
    let err = Twin::from_config(cfg).err().unwrap().to_string();
    assert!(err.contains("/nonexistent/r.toml"), "{err}");
    // A URDF named by a robot config that does not exist.
    let d = std::env::temp_dir().join(format!("quaid-missing-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("r.toml"), QUAID_ROBOT_CONFIG.replace("urdf/quaid.urdf", "nope.urdf")).unwrap();
    let err = RobotModel::load(&d.join("r.toml")).unwrap_err().to_string();
    assert!(err.contains("nope.urdf") && err.contains("URDF"), "{err}");
    std::fs::remove_dir_all(d).ok();
}

#[test]
fn a_mass_budget_that_disagrees_with_the_urdf_is_refused_naming_the_link() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot");
    let config = RobotConfig::load(&dir.join("quaid-lite.toml")).unwrap();
    let urdf = std::fs::read_to_string(dir.join("urdf/quaid-lite.urdf")).unwrap();
    let heavier = urdf.replacen(r#"<mass value="0.008"/>"#, r#"<mass value="0.012"/>"#, 1);
    let err = RobotModel::new(config.clone(), &heavier, "heavier.urdf", &dir).unwrap_err().to_string();
    assert!(err.contains("link `fl_shank` weighs 12.0 g") && err.contains("8.0 g in the mass budget"), "{err}");
    // A budget naming a link the URDF lacks.
    let mut stray = config.clone();
    stray.mass_budget[0].links = vec!["tail".into()];
    let err = RobotModel::new(stray, &urdf, "lite.urdf", &dir).unwrap_err().to_string();
    assert!(err.contains("`tail`"), "{err}");
    // The statics at load warn where standing needs more than 60 % of stall, naming the joint.
    let heavy = QUAID_URDF.replace(r#"<mass value="0.85"/>"#, r#"<mass value="2.0"/>"#);
    let model = RobotModel::new(quaid(), &heavy, "<heavy>", std::path::Path::new(".")).unwrap();
    let warning = model.standing_warning().unwrap();
    assert!(warning.contains("_knee") && warning.contains("% of the stall torque"), "{warning}");
    assert!(RobotModel::builtin_named("quaid").unwrap().standing_warning().is_none());
}

#[test]
fn a_built_in_robot_by_name_is_the_file_it_was_built_from() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot");
    for name in ["quaid", "quaid-lite"] {
        let named = twin_config(&format!("[robot]\nconfig = \"builtin:{name}\"")).robot_model().unwrap();
        let file = RobotModel::load(&dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(named.config, file.config, "{name}");
        assert_eq!(named.standing_torque_nm, file.standing_torque_nm, "{name}");
    }
    let err = twin_config("[robot]\nconfig = \"builtin:quaid-max\"").robot_model().unwrap_err().to_string();
    assert!(err.contains("quaid-max") && err.contains("quaid-lite"), "{err}");
}
