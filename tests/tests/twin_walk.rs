//! The twin's robot on its platform, end to end through its in-process API: standing without
//! drift, the reference gait walking and steering, legs that collide, every link's pose, the
//! person's interventions (the robot leaves the platform, is stuck), the same run from the same
//! seed, and snapshots that go on exactly.

use quaid_robot::RobotConfig;
use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{InterventionKind, Twin};
use quaid_tests::{step, twin_config};

#[test]
fn stands_for_ten_seconds_at_nominal_height_without_drift() {
    let mut twin = Twin::from_config(twin_config("")).unwrap();
    let start = twin.truth().position_m;
    let nominal = twin.nominal_height_m();
    let summary = run_script(&mut twin, &Script::Stand, 10.0, |s| {
        let t = s.truth;
        assert!((t.position_m[2] - nominal).abs() < 0.01, "height {} vs nominal {nominal} at {} s", t.position_m[2], t.time_s);
    });
    let end = twin.truth().position_m;
    let drift = (end[0] - start[0]).hypot(end[1] - start[1]);
    assert!(drift < 0.01, "drifted {drift} m");
    assert!(summary.max_tilt_deg < 2.0, "tilted {}°", summary.max_tilt_deg);
    assert_eq!(summary.interventions, 0);
    // Nominal height is the rigid-servo geometry: quaid-lite's is about 0.097 m (it stands low,
    // at its trot's height), the 1.17 kg robot's about 0.144 m.
    assert!((0.09..0.11).contains(&nominal), "{nominal}");
}

#[test]
fn leaving_the_platform_triggers_exactly_one_intervention() {
    // Put the robot down 6 cm from the +x edge, facing it, and trot.
    let mut twin = Twin::from_config(twin_config("[platform]\nstart_m = [1.69, 0.0]")).unwrap();
    let cfg = twin.config().clone();
    let mut events = Vec::new();
    let script = Script::walk(&cfg.gait, &twin.robot().config).unwrap();
    // 10 s: it crosses the edge within a second, then walks ≈ 1.5 m from the centre.
    for k in 0..200 {
        let t = twin.truth().time_s;
        let out = step(&mut twin, k + 1, script.targets(t));
        events.extend(out.interventions);
    }
    assert_eq!(events.len(), 1, "{events:?}");
    let e = &events[0];
    assert_eq!(e.kind, InterventionKind::LeftPlatform);
    assert!(e.position_m[0] > 1.75 && e.position_m[0] < 1.80, "left at {:?}", e.position_m);
    assert!(e.time_s() > 0.5 && e.time_s() < 60.0);
    assert_eq!(e.placed_at_m, [0.0, 0.0]); // reset = "center" puts it back in the middle
    assert_eq!(twin.interventions(), &events[..]);
    assert_eq!(twin.stats().interventions, 1);
}

#[test]
fn the_reference_gait_walks_forward_and_steers() {
    // The inverse-kinematics trot and crawl, open loop, 8 s from the platform's centre (quaid-lite's
    // trot 1.44-1.67 m over seeds 0-2; the 1.17 kg robot's crawl at 1 Hz 0.21-0.22 m; README "The
    // twin"). quaid-lite's open-loop crawl does not walk (0.03-0.13 m at 0.5-1 Hz): it rocks
    // towards the lifted leg on its narrow stance.
    for (robot, pattern, duty, hz, min_forward) in [("builtin", "trot", 0.5, 1.5, 1.2), ("builtin:quaid", "crawl", 0.75, 1.0, 0.15)] {
        for seed in 0..2 {
            let cfg = format!("seed = {seed}\n[robot]\nconfig = \"{robot}\"\n[gait]\npattern = \"{pattern}\"\nduty = {duty}\nfrequency_hz = {hz}");
            let mut twin = Twin::from_config(twin_config(&cfg)).unwrap();
            let gait = twin.config().gait.clone();
            let script = Script::walk(&gait, &twin.robot().config).unwrap();
            let walked = run_script(&mut twin, &script, 8.0, |_| {});
            assert!(walked.forward_m > min_forward, "{pattern} seed {seed}: moved {} m", walked.forward_m);
            assert!(walked.max_tilt_deg < 30.0, "{pattern} seed {seed}: tilted {}°", walked.max_tilt_deg);
            assert_eq!(walked.interventions, 0, "{pattern} seed {seed}");
        }
    }
    // ...and one side stepping back while the other strides out turns the 1.17 kg robot on the
    // spot: left back → counter-clockwise (1.32 rad in 10 s; right back: −0.73 rad). quaid-lite
    // does not turn so (measured, 10 s: turn ±0.5, ±1, ±1.5, ±2 give −2.0 … +2.6 rad, half of
    // them the wrong way, and ±1.5 tips it over): README "The twin".
    for turn in [1.5f64, -1.5] {
        let mut twin = Twin::from_config(twin_config(&format!("[robot]\nconfig = \"builtin:quaid\"\n[gait]\nturn = {turn}"))).unwrap();
        let gait = twin.config().gait.clone();
        let script = Script::walk(&gait, &twin.robot().config).unwrap();
        run_script(&mut twin, &script, 10.0, |_| {});
        let yaw = f64::from(twin.truth().yaw_rad);
        assert!(yaw * turn.signum() > 0.4, "turn {turn}: yaw {yaw} rad after 10 s");
    }
    let mut stand = Twin::from_config(twin_config("")).unwrap();
    let stood = run_script(&mut stand, &Script::Stand, 60.0, |_| {});
    assert!(stood.distance_m < 0.01);
}

#[test]
fn legs_collide_with_each_other_but_not_when_standing() {
    // Standing and trotting, no two links of the robot touch (the shanks pass the body 4.5 mm
    // outside its sides: rapier reports the pair, never a penetration)...
    for walk in [false, true] {
        let mut twin = Twin::from_config(twin_config("")).unwrap();
        let script = if walk { Script::walk(&twin.config().gait.clone(), &twin.robot().config).unwrap() } else { Script::Stand };
        for k in 0..160 {
            let t = twin.truth().time_s;
            step(&mut twin, k + 1, script.targets(t));
            for (a, b, d) in twin.touching_links() {
                assert!(d > 0.0, "walk {walk}: {a} and {b} penetrate by {} mm at step {k}", -d * 1e3);
            }
        }
    }
    // ...but a front leg swung back meets the hind leg swung forward, unless self-collisions
    // are off (then the two feet pass through each other): on the 1.17 kg robot, whose legs reach.
    let foot = |twin: &Twin, leg: &str| {
        let (_, p, [w, x, y, z]) = twin.link_poses().into_iter().find(|(n, ..)| n == &format!("{leg}_shank")).unwrap();
        // The foot sphere's centre, 0.085 m down the shank: R · (0, 0, −0.085).
        let r = [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)];
        std::array::from_fn::<f32, 3, _>(|i| p[i] - 0.085 * r[i])
    };
    let closest = |cfg: &str| {
        let mut twin = Twin::from_config(twin_config(&format!("[robot]\nconfig = \"builtin:quaid\"\n[platform]\nbody_fixed_at_m = 0.3\n{cfg}"))).unwrap();
        let mut closest = f32::INFINITY;
        for k in 0..40 {
            step(&mut twin, k + 1, [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0]);
            let (a, b) = (foot(&twin, "fl"), foot(&twin, "rl"));
            closest = closest.min(((a[0] - b[0]).powi(2) + (a[2] - b[2]).powi(2)).sqrt());
        }
        closest
    };
    // Two 12 mm foot spheres: 23.3 mm apart at the closest with collisions, 7.6 mm without.
    let (on, off) = (closest(""), closest("[physics]\nself_collisions = false"));
    assert!(on > 0.022, "the feet came {} mm close with self-collisions on", on * 1e3);
    assert!(off < 0.015, "the feet stayed {} mm apart with self-collisions off", off * 1e3);
}

#[test]
fn the_twin_gives_every_links_pose() {
    let mut twin = Twin::from_config(twin_config("")).unwrap();
    let poses = twin.link_poses();
    assert_eq!(poses.len(), 9, "body + 4 × (thigh, shank)");
    let base = poses.iter().find(|(n, ..)| n == "base").unwrap().1;
    assert_eq!(base, twin.truth().position_m);
    let shank = |t: &Twin| t.link_poses().into_iter().find(|(n, ..)| n == "fl_shank").unwrap().1;
    let before = shank(&twin);
    // The front-left knee bends: its shank moves.
    for k in 0..10 {
        step(&mut twin, k + 1, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }
    let after = shank(&twin);
    let moved = ((after[0] - before[0]).powi(2) + (after[2] - before[2]).powi(2)).sqrt();
    assert!(moved > 0.005, "the shank moved {moved} m");
}

/// Front legs folded under, rear legs stretched: the robot kneels nose-down without falling.
const KNEEL: [f32; 8] = [1.0, 1.0, -1.0, 1.0, 0.5, -1.0, -0.5, -1.0];

#[test]
fn a_kneeling_robot_is_stuck_and_set_back_on_its_feet() {
    // Kneeling tilts it ≈ 20-25°, below the fall angle (60°): with the stuck detector at 15° the
    // person steps in after stuck_duration_s and stands it up again.
    let mut twin = Twin::from_config(twin_config("[platform]\nstuck_tilt_deg = 15.0\nstuck_duration_s = 1.0")).unwrap();
    let mut events = Vec::new();
    let mut max_tilt = 0f32;
    for k in 0..60 {
        let out = step(&mut twin, k + 1, KNEEL);
        max_tilt = max_tilt.max(twin.truth().tilt_rad.to_degrees());
        if !out.interventions.is_empty() {
            events.extend(out.interventions);
            break;
        }
    }
    assert!(max_tilt > 15.0 && max_tilt < 60.0, "kneeling tilted {max_tilt}°");
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].kind, InterventionKind::Stuck);
    assert_eq!(events[0].placed_at_m, [0.0, 0.0]);
    // Put back upright in the standing pose: it stands there.
    for k in 0..20 {
        step(&mut twin, 100 + k, [0.0; 8]);
    }
    assert!(twin.truth().tilt_rad.to_degrees() < 3.0, "tilt {}° after re-placement", twin.truth().tilt_rad.to_degrees());
}

#[test]
fn a_robot_sunk_onto_its_belly_is_stuck() {
    // Every knee folded fully: the body comes down towards the floor; below half the standing
    // height for stuck_duration_s is "stuck".
    let low = [-1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0];
    let mut twin = Twin::from_config(twin_config("[platform]\nstuck_tilt_deg = 90.0\nstuck_height_frac = 0.75")).unwrap();
    let nominal = twin.nominal_height_m();
    let mut got = None;
    for k in 0..80 {
        let out = step(&mut twin, k + 1, low);
        if let Some(e) = out.interventions.first() {
            got = Some((e.kind, twin.truth().time_s));
            break;
        }
        if k == 30 {
            assert!(twin.truth().position_m[2] < 0.75 * nominal, "height {} of {nominal}", twin.truth().position_m[2]);
        }
    }
    assert_eq!(got.map(|g| g.0), Some(InterventionKind::Stuck), "{got:?}");
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let run = |seed: u64| {
        let mut twin = Twin::from_config(twin_config(&format!("seed = {seed}\n[domain_rand]\nenabled = true"))).unwrap();
        let script = Script::walk(&twin.config().gait, &twin.robot().config).unwrap();
        let mut log = Vec::new();
        for k in 0..200 {
            let t = twin.truth().time_s;
            let out = step(&mut twin, k + 1, script.targets(t));
            log.push(format!("{:?}{:?}", out.telemetry, out.mocap));
        }
        log
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn a_restored_snapshot_goes_on_exactly_as_the_twin_it_was_taken_from() {
    // Domain randomization, noisy mocap with dropouts, IMU and range on; put down near the edge
    // so that the run includes a re-placement (a rebuilt world) before and after the snapshots.
    let text = "seed = 11\n[domain_rand]\nenabled = true\n[imu]\nenabled = true\n[range]\nenabled = true\n[mocap]\ndropout_probability = 0.1\n[platform]\nstart_m = [1.69, 0.0]";
    let script = Script::walk(&twin_config(text).gait, &RobotConfig::builtin()).unwrap();
    let step_log = |twin: &mut Twin, k: u64| {
        let t = twin.truth().time_s;
        let out = step(twin, k + 1, script.targets(t));
        format!("{:?}{:?}{:?}{:?}{:?}", out.telemetry, out.mocap, out.interventions, twin.truth(), twin.stats())
    };
    let mut twin = Twin::from_config(twin_config(text)).unwrap();
    let (mut log, mut snapshots) = (Vec::new(), Vec::new());
    for k in 0..300 {
        if k == 10 || k == 150 {
            snapshots.push((k, twin.snapshot()));
        }
        log.push(step_log(&mut twin, k));
    }
    assert!(twin.stats().interventions >= 1, "the run should leave the platform");
    let left_at = log.iter().position(|l| l.contains("LeftPlatform")).unwrap();
    assert!((10..150).contains(&left_at), "left the platform at control step {left_at}");
    for (at, bytes) in &snapshots {
        let mut resumed = Twin::from_config(twin_config(text)).unwrap();
        // A twin that has run differently before is restored just the same.
        for k in 0..7 {
            step_log(&mut resumed, k);
        }
        resumed.restore(bytes).unwrap();
        for k in *at..300 {
            assert_eq!(step_log(&mut resumed, k), log[k as usize], "restored at step {at}: step {k} differs");
        }
    }
    // Another twin's state, or damaged bytes: refused, with the reason; the twin is unchanged.
    let mut other = Twin::from_config(twin_config(&text.replace("seed = 11", "seed = 12"))).unwrap();
    let before = format!("{:?}", other.truth());
    let err = other.restore(&snapshots[0].1).unwrap_err().to_string();
    assert!(err.contains("another configuration"), "{err}");
    let mut cut = snapshots[1].1.clone();
    cut.truncate(cut.len() / 2);
    let err = other.restore(&cut).unwrap_err().to_string();
    assert!(err.contains("does not decode"), "{err}");
    assert_eq!(format!("{:?}", other.truth()), before);
}
