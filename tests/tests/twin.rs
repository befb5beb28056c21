//! The digital twin's behaviour, end to end through its in-process API.

use quaid_robot::{QUAID_ROBOT_CONFIG, QUAID_URDF, RobotConfig};

/// The 1.17 kg robot first shipped (robot/quaid.toml): the tests that edit a robot's URDF or
/// configuration as text edit this one.
fn quaid() -> RobotConfig {
    RobotConfig::from_toml_str(QUAID_ROBOT_CONFIG, "<quaid>").unwrap()
}
use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{InterventionKind, RobotModel, SimError, Twin};
use quaid_tests::{mean_std, step, twin_config};

#[test]
fn stands_for_ten_seconds_at_nominal_height_without_drift() {
    let mut twin = Twin::from_config(twin_config("")).unwrap();
    let start = twin.truth().position_m;
    let nominal = twin.nominal_height_m();
    let summary = run_script(&mut twin, &Script::Stand, 10.0, |t| {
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

/// A config with the body clamped in the air and one physics step per control period, so that
/// the servo's motion is sampled every 5 ms; no link latency, so a command acts at once.
const BENCH: &str = "
[physics]
physics_hz = 200.0
control_period_s = 0.005
[servo_link]
latency_s = 0.0
jitter_s = 0.0
[platform]
body_fixed_at_m = 0.5
";

#[test]
fn sixty_degree_step_takes_the_rated_time_unloaded() {
    // The rectangular envelope (full torque up to the no-load speed) makes the datasheet's
    // transit time; the DC motor's torque falls to nothing at the no-load speed, so its 60° step
    // takes longer: 0.170 s (measured) for the quoted 0.14 s. The twin reads the datasheet's
    // figure as the no-load speed; if it is the transit time, the motor's ω0 is ≈ 20 % higher
    // (to be fitted to a robot's log, not assumed).
    for (robot, ratio) in [("builtin:quaid", 0.9..=1.1), ("builtin", 1.1..=1.3)] {
        let mut twin = Twin::from_config(twin_config(&format!("[robot]\nconfig = \"{robot}\"\n{BENCH}"))).unwrap();
        let calib = twin.robot().config.joints[0].clone(); // fl hip
        let rated_s = twin.robot().config.servo.rated_speed_s_per_60deg as f64;
        let half = 30f32.to_radians();
        let (from, to) = (calib.to_angle(0.0) - half, calib.to_angle(0.0) + half);
        let u_from = calib.to_normalized(from);
        let u_to = calib.to_normalized(to);
        let mut targets = [0.0f32; 8];
        targets[0] = u_from;
        for k in 0..200 {
            step(&mut twin, k + 1, targets);
        }
        assert!((twin.truth().joints_rad[0] - from).abs() < 2f32.to_radians());
        targets[0] = u_to;
        let t0 = twin.truth().time_s;
        let mut reached = None;
        for k in 0..200 {
            step(&mut twin, 1000 + k, targets);
            // "Reached": within 1° of the target (the dead band and readback are far finer).
            if reached.is_none() && (twin.truth().joints_rad[0] - to).abs() < 1f32.to_radians() {
                reached = Some(twin.truth().time_s - t0);
            }
        }
        let reached = reached.expect("the servo never reached its target");
        assert!(ratio.contains(&(reached / rated_s)), "{robot}: 60° step took {reached:.3} s, rated {rated_s} s");
    }
}

#[test]
fn torque_limit_holds_under_load() {
    // The shipped leg with a 1 kg shank (a heavy payload at the foot): gravity alone needs
    // more than the stall torque at the commanded pose, so the servos must give way.
    let heavy_urdf = QUAID_URDF.replace(r#"<mass value="0.025"/>"#, r#"<mass value="1.0"/>"#);
    let config = quaid();
    let spec = config.servo.clone();
    let model = RobotModel::new(config, &heavy_urdf, "<heavy>", std::path::Path::new(".")).unwrap();
    let mut twin = Twin::new(twin_config(BENCH), model).unwrap();
    // fl hip at neutral (-0.6 rad), fl knee at u = +1 (shank swung out towards horizontal).
    let mut targets = [0.0f32; 8];
    targets[1] = 1.0;
    for k in 0..600 {
        step(&mut twin, k + 1, targets);
    }
    let q = twin.truth().joints_rad;
    let (hip, knee) = (q[0], q[1]);
    // Static torques gravity puts on each joint (planar 2-link; masses and centres from the URDF).
    let g = 9.81;
    let (m_thigh, c_thigh, l_thigh, m_shank, c_shank) = (0.055, 0.045, 0.075, 1.0, 0.05);
    let tau_knee = m_shank * g * c_shank * (hip + knee).sin();
    let tau_hip = g * (m_thigh * c_thigh * hip.sin() + m_shank * (l_thigh * hip.sin() + c_shank * (hip + knee).sin()));
    let limit = spec.stall_torque_nm + spec.friction_nm;
    // 3 % allowance for the dynamics not quite at rest and the solver's tolerance.
    for (name, tau) in [("hip", tau_hip), ("knee", tau_knee)] {
        assert!(tau.abs() <= limit * 1.03, "{name} holds {tau:.3} N·m, above the stall torque {limit}");
    }
    let commanded_knee = twin.robot().config.joints[1].to_angle(1.0);
    assert!(
        tau_knee.abs().max(tau_hip.abs()) >= (spec.stall_torque_nm - spec.friction_nm) * 0.97,
        "no joint is at its torque limit (hip {tau_hip:.3}, knee {tau_knee:.3}): the load test did not load"
    );
    assert!((knee - commanded_knee).abs() > 0.1, "the knee held its target under an impossible load");
    // And the light, shipped leg holds the same pose.
    let mut light = Twin::from_config(twin_config(&format!("[robot]\nconfig = \"builtin:quaid\"\n{BENCH}"))).unwrap();
    for k in 0..600 {
        step(&mut light, k + 1, targets);
    }
    assert!((light.truth().joints_rad[1] - commanded_knee).abs() < 0.03);
}

#[test]
fn mocap_noise_latency_rate_and_dropouts_match_configuration() {
    let cfg = "
[physics]
physics_hz = 200.0
control_period_s = 0.005
[mocap]
rate_hz = 100.0
latency_s = 0.02
position_noise_m = 0.002
orientation_noise_rad = 0.01
dropout_probability = 0.2
[platform]
body_fixed_at_m = 0.5
";
    let mut twin = Twin::from_config(twin_config(cfg)).unwrap();
    let truth = twin.truth();
    let (mut frames, mut last_seq, mut gaps) = (Vec::new(), 0u64, 0u64);
    let steps = 40_000; // 200 s
    for k in 0..steps {
        let out = step(&mut twin, k + 1, [0.0; 8]);
        let now_us = (twin.truth().time_s * 1e6).round() as i64;
        for f in &out.mocap {
            // Latency: a frame is published `latency` after its exposure, never earlier, and
            // no later than one physics step after (the twin's time resolution).
            let age_us = now_us - f.t_us as i64;
            assert!((20_000..=25_000).contains(&age_us), "frame {} aged {age_us} µs at delivery", f.seq);
            gaps += f.seq - last_seq - 1;
            last_seq = f.seq;
            frames.push(*f);
        }
    }
    // Rate: frame numbers advance at rate_hz of mocap clock.
    let span_s = (frames.last().unwrap().t_us - frames[0].t_us) as f64 / 1e6;
    let rate = (frames.last().unwrap().seq - frames[0].seq) as f64 / span_s;
    assert!((rate / 100.0 - 1.0).abs() < 0.01, "rate {rate}");
    // Dropouts: 20 000 frames at p = 0.2 gives a standard error of 0.0028; allow 0.01.
    let dropped = gaps as f64 / last_seq as f64;
    assert!((dropped - 0.2).abs() < 0.01, "dropped {dropped}");
    // Noise: the body is clamped, so truth is constant. 16 000 samples: the standard error of a
    // standard deviation is 0.6 %; allow 5 %.
    for axis in 0..3 {
        let err: Vec<f64> = frames.iter().map(|f| f64::from(f.position_m[axis] - truth.position_m[axis])).collect();
        let (mean, std) = mean_std(&err);
        assert!(mean.abs() < 1e-4, "axis {axis} biased by {mean}");
        assert!((std / 0.002 - 1.0).abs() < 0.05, "axis {axis} noise {std}");
    }
    // Orientation noise: the angle of q_truth⁻¹ q_measured is the norm of a 3-D N(0, σ²) vector,
    // whose RMS is σ√3.
    let [w0, x0, y0, z0] = truth.quat_wxyz;
    let angles: Vec<f64> = frames
        .iter()
        .map(|f| {
            let [w, x, y, z] = f.quat_wxyz;
            let dot = (w0 * w + x0 * x + y0 * y + z0 * z).abs().min(1.0);
            2.0 * f64::from(dot).acos()
        })
        .collect();
    let rms = (angles.iter().map(|a| a * a).sum::<f64>() / angles.len() as f64).sqrt();
    assert!((rms / (0.01 * 3f64.sqrt()) - 1.0).abs() < 0.05, "orientation rms {rms}");
}

#[test]
fn command_latency_and_jitter_match_configuration() {
    let cfg = "
[physics]
physics_hz = 200.0
control_period_s = 0.005
[servo_link]
latency_s = 0.02
jitter_s = 0.02
readback_noise_rad = 0.004
[platform]
body_fixed_at_m = 0.5
";
    let mut twin = Twin::from_config(twin_config(cfg)).unwrap();
    // One command every 100 ms; measure how long until telemetry reports it applied.
    let (mut delays, mut readback_err) = (Vec::new(), Vec::new());
    let mut seq = 0;
    for _ in 0..2000 {
        seq += 1;
        let sent = twin.truth().time_s;
        let mut out = step(&mut twin, seq, [0.0; 8]);
        let mut steps = 1;
        while out.telemetry.last_cmd_seq != seq {
            out = twin.advance();
            steps += 1;
            assert!(steps < 100, "command {seq} never applied");
        }
        // The command is applied at the start of the physics step that reports it: subtract
        // that step (the telemetry's resolution).
        delays.push(twin.truth().time_s - sent - 0.005);
        for _ in steps..20 {
            out = twin.advance();
        }
        let calib = &twin.robot().config.joints;
        let t2 = twin.truth().joints_rad;
        for i in 0..8 {
            readback_err.push(f64::from(calib[i].to_angle(out.telemetry.positions[i]) - t2[i]));
        }
    }
    let (mean, _) = mean_std(&delays);
    let max = delays.iter().cloned().fold(0.0, f64::max);
    let min = delays.iter().cloned().fold(1.0, f64::min);
    // Delay = latency + U(0, jitter), seen at 5 ms resolution: mean 30 ms ± 2.5 ms (quantization),
    // and never below the latency or above latency + jitter + one step.
    assert!((mean - 0.030).abs() < 0.0025, "mean delay {mean}");
    assert!(min >= 0.020 - 0.0051 && max <= 0.040 + 0.0051, "delays in [{min}, {max}]");
    // Readback: N(0, 0.004²) plus quantization to 0.0017 rad (variance step²/12). 16 000 samples;
    // allow 5 % on the standard deviation.
    let (bias, std) = mean_std(&readback_err);
    let expected = (0.004f64.powi(2) + 0.0017f64.powi(2) / 12.0).sqrt();
    assert!(bias.abs() < 3e-4, "readback biased {bias}");
    assert!((std / expected - 1.0).abs() < 0.05, "readback noise {std} vs {expected}");
}

#[test]
fn imu_yaw_drifts_at_its_configured_rate_and_range_sees_the_wall() {
    let cfg = "
[imu]
enabled = true
yaw_drift_rad_s = 0.01
orientation_noise_rad = 0.0
[range]
enabled = true
noise_m = 0.01
";
    let mut twin = Twin::from_config(twin_config(cfg)).unwrap();
    let (mut ranges, mut last) = (Vec::new(), None);
    for k in 0..400 {
        let out = step(&mut twin, k + 1, [0.0; 8]);
        ranges.push(f64::from(out.telemetry.range.unwrap().distance_m.unwrap()));
        last = out.telemetry.imu;
    }
    // After 20 s standing still, the IMU's yaw has drifted 0.2 rad while the true yaw has not.
    let [w, x, y, z] = last.unwrap().quat_wxyz;
    let imu_yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let drift = imu_yaw - twin.truth().yaw_rad;
    assert!((drift - 0.2).abs() < 0.005, "yaw drift {drift}");
    // Range: the robot stands at the centre facing +x; the wall is 1.75 m away, the sensor is
    // mounted 0.10 m ahead of the body centre. It is noisy around the true distance.
    let truth = f64::from(twin.true_range_m().unwrap());
    assert!((truth - 1.65).abs() < 0.01, "true range {truth}");
    let (mean, std) = mean_std(&ranges);
    assert!((mean - truth).abs() < 0.003, "mean range {mean}");
    assert!((std / 0.01 - 1.0).abs() < 0.15, "range noise {std}"); // 400 samples: SE 3.5 %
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

#[test]
fn the_stall_current_term_charges_a_stall_more_than_walking() {
    // The learner's default current term: each servo's current above 1 A, summed, per step.
    let penalty = |c: &[f32; 8]| c.iter().map(|c| (c - 1.0).max(0.0)).sum::<f32>();
    // The reference trot (past its first second) against a robot pinned below its standing
    // height, its legs pushing into the floor (every knee stalls).
    let mut twin = Twin::from_config(twin_config("")).unwrap();
    let script = Script::walk(&twin.config().gait.clone(), &twin.robot().config).unwrap();
    let (mut trot, mut total_a, mut n) = (0.0f32, 0.0f32, 0.0f32);
    for k in 0..120 {
        let t = twin.truth().time_s;
        let out = step(&mut twin, k + 1, script.targets(t));
        if k >= 20 {
            trot += penalty(&out.telemetry.current_a);
            total_a += out.telemetry.current_a.iter().sum::<f32>();
            n += 1.0;
        }
    }
    let mut pinned = Twin::from_config(twin_config("[platform]\nbody_fixed_at_m = 0.07")).unwrap();
    let mut stall = 0.0f32;
    for k in 0..40 {
        let out = step(&mut pinned, k + 1, [0.0; 8]);
        if k >= 20 {
            stall += penalty(&out.telemetry.current_a) / 20.0;
        }
    }
    let (trot, total_a) = (trot / n, total_a / n);
    eprintln!("stall term per step: trot {trot:.3} (it draws {total_a:.2} A in all), pinned {stall:.3}");
    // Measured on quaid-lite: trot 0.000 (3.28 A in all), pinned 0.33 — its trot never stalls a
    // servo (on the 1.17 kg robot: trot 0.43, pinned 0.80, the trot saturating its servos often).
    assert!(stall > 0.2 && stall > 20.0 * trot, "trot {trot}, pinned {stall}");
    // The paper's term (total above 6 A) charges nothing of quaid-lite's trot (the 1.17 kg
    // robot's drew 6.6 A).
    assert!(total_a < 6.0, "{total_a}");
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
    // Off, it kneels on.
    let mut off = Twin::from_config(twin_config("[platform]\nstuck_enabled = false\nstuck_tilt_deg = 15.0")).unwrap();
    for k in 0..100 {
        assert!(step(&mut off, k + 1, KNEEL).interventions.is_empty());
    }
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
fn bad_commands_are_rejected_counted_and_never_applied() {
    let mut twin = Twin::from_config(twin_config(BENCH)).unwrap();
    for k in 0..50 {
        step(&mut twin, k + 1, [0.0; 8]);
    }
    let before = twin.truth().joints_rad;
    for bad in [f32::NAN, f32::INFINITY, 1.5, -7.0] {
        let mut targets = [0.5f32; 8];
        targets[3] = bad;
        let cmd = quaid_robot::ServoCommand { seq: 999, t_us: 0, targets };
        let err = twin.command(&cmd).unwrap_err().to_string();
        assert!(err.contains("fr_knee"), "{err}");
    }
    for _ in 0..50 {
        let out = twin.advance();
        assert_eq!(out.telemetry.last_cmd_seq, 50);
    }
    let after = twin.truth().joints_rad;
    for i in 0..8 {
        assert!((after[i] - before[i]).abs() < 0.01, "servo {i} moved");
    }
    assert_eq!(twin.stats().commands_rejected, 4);
}

#[test]
fn everything_the_twin_publishes_survives_the_wire_encoding() {
    use quaid_robot::wire::WireMessage;
    use quaid_robot::{MocapPose, Telemetry};
    let cfg = "[imu]\nenabled = true\n[range]\nenabled = true";
    let mut twin = Twin::from_config(twin_config(cfg)).unwrap();
    let script = Script::walk(&twin.config().gait, &twin.robot().config).unwrap();
    let mut frames = 0;
    for k in 0..200 {
        let t = twin.truth().time_s;
        let out = step(&mut twin, k + 1, script.targets(t));
        let bytes = out.telemetry.encode();
        assert!(bytes.len() <= quaid_robot::wire::MAX_PAYLOAD_BYTES, "{} bytes", bytes.len());
        assert_eq!(Telemetry::decode(&bytes).unwrap(), out.telemetry);
        for f in out.mocap {
            assert_eq!(MocapPose::decode(&f.encode()).unwrap(), f);
            frames += 1;
        }
    }
    assert!(frames > 1000, "{frames}");
}

#[test]
fn the_twin_as_a_link_gives_the_same_streams_as_its_direct_api() {
    use quaid_robot::{Link, ServoCommand};
    let targets = |k: u64| std::array::from_fn(|i| (k as f32 * 0.1 + i as f32).sin() * 0.5);
    let mut direct = Twin::from_config(twin_config("")).unwrap();
    let mut linked = Twin::from_config(twin_config("")).unwrap();
    let link: &mut dyn Link = &mut linked;
    for k in 1..200u64 {
        let a = step(&mut direct, k, targets(k));
        link.send(&ServoCommand { seq: k, t_us: 0, targets: targets(k) }).unwrap();
        let b = link.next(std::time::Duration::from_secs(1)).unwrap();
        assert_eq!((a.telemetry, a.mocap, a.interventions), (b.telemetry, b.mocap, b.events));
    }
    let mut bad = [0.0f32; 8];
    bad[0] = f32::NAN;
    assert!(matches!(link.send(&ServoCommand { seq: 200, t_us: 0, targets: bad }), Err(quaid_robot::LinkError::Refused(_))));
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

/// The shipped robot's configuration with the DC-motor envelope (its [supply] as shipped).
fn dc_motor(mut config: RobotConfig) -> RobotConfig {
    config.servo.envelope = quaid_robot::Envelope::DcMotor;
    config
}

/// The knees' (speed, torque) samples of a load sweep, the body clamped in the air: each
/// shank carries another mass (`masses`, kg, fl fr rl rr), the thighs hang straight down (and
/// cannot be swung by their knee: their inertia is made huge), and the knees swing between
/// their calibrated ends, up against gravity and down with it. The torque is what the joint's
/// motion says it was — J·α + m·g·c·sin θ + friction — not what the servo model meant to apply.
/// Each sample: (leg, joint rate rad/s, torque N·m, supply voltage V).
fn knee_load_sweep(envelope: quaid_robot::Envelope, masses: [f64; 4]) -> (RobotConfig, Vec<(usize, f32, f32, f32)>) {
    let mut parts = QUAID_URDF.split(r#"<mass value="0.025"/>"#);
    let mut urdf = parts.next().unwrap().to_string();
    for (m, rest) in masses.iter().zip(parts) {
        urdf += &format!(r#"<mass value="{m}"/>"#);
        urdf += rest;
    }
    let urdf = urdf.replace(r#"iyy="2.78e-5""#, r#"iyy="50""#);
    let mut config = quaid();
    config.servo.envelope = envelope;
    let spec = config.servo.clone();
    let model = RobotModel::new(config.clone(), &urdf, "<sweep>", std::path::Path::new(".")).unwrap();
    let mut twin = Twin::new(twin_config(&BENCH.replace("[physics]\n", "[physics]\nself_collisions = false\n")), model).unwrap();
    let calib = config.joints.clone();
    let (dt, g, c) = (0.005f32, 9.81f32, 0.05f32);
    let mut log: Vec<([f32; 8], [f32; 8], f32)> = Vec::new();
    for k in 0..840u64 {
        // 0.7 s at the knees' low end, 0.7 s at the high end, three times.
        let knee = if (k / 140) % 2 == 0 { 0.4 } else { 2.0 };
        let targets = std::array::from_fn(|i| calib[i].to_normalized(if i % 2 == 0 { 0.0 } else { knee }).clamp(-1.0, 1.0));
        step(&mut twin, k + 1, targets);
        let truth = twin.truth();
        log.push((truth.joints_rad, truth.joint_rates_rad_s, twin.supply_voltage_v()));
    }
    let mut samples = Vec::new();
    for n in 1..log.len() - 1 {
        for leg in 0..4 {
            let (q, qd, v) = (log[n].0, log[n].1[2 * leg + 1], log[n].2);
            let alpha = (log[n + 1].1[2 * leg + 1] - log[n - 1].1[2 * leg + 1]) / (2.0 * dt);
            let m = masses[leg] as f32;
            let inertia = 1.55e-5 + m * c * c + spec.armature_kg_m2;
            let friction = if qd.abs() > 0.3 { spec.friction_nm * qd.signum() } else { 0.0 };
            let torque = inertia * alpha + m * g * c * (q[2 * leg] + q[2 * leg + 1]).sin() + friction;
            samples.push((leg, qd, torque, v));
        }
    }
    (config, samples)
}

/// How far a sample lies beyond the envelope of a DC motor at the sample's supply voltage,
/// N·m (≤ 0: on or inside it): the torque–speed line τs·(1 − ω/ω0), extended through ω = 0 to
/// braking (the H-bridge reversed: up to τs·(1 + |ω|/ω0)).
fn beyond_motor_line(spec: &quaid_robot::ServoSpec, rate: f32, torque: f32, volts: f32) -> f32 {
    let scale = volts / spec.supply_voltage_v;
    let (stall, no_load) = (spec.stall_torque_nm * scale, spec.rated_speed_rad_s() * scale);
    let along = if torque * rate > 0.0 { rate.abs() } else { -rate.abs() };
    torque.abs() - stall * (1.0 - along / no_load).max(0.0)
}

#[test]
fn a_dc_motor_servo_stays_on_or_inside_its_line_under_a_load_sweep() {
    use quaid_robot::Envelope;
    // Four loads from light to near stall at the knee (m·g·c = 0.05-0.29 N·m of 0.343).
    let masses = [0.1, 0.25, 0.4, 0.6];
    let (config, samples) = knee_load_sweep(Envelope::DcMotor, masses);
    let spec = &config.servo;
    // Samples in motion (|ω| > 0.3 rad/s, where the friction's sign is known); the torque is
    // inferred from finite differences at 5 ms: 0.01 N·m of noise and the step's lag, allowed.
    let moving: Vec<_> = samples.iter().filter(|s| s.1.abs() > 0.3).collect();
    let worst = moving.iter().map(|&&(leg, w, t, v)| (beyond_motor_line(spec, w, t, v), leg, w, t, v)).fold((f32::MIN, 0, 0.0, 0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
    let min_v = samples.iter().map(|s| s.3).fold(f32::INFINITY, f32::min);
    eprintln!("{} samples in motion; the worst {:+.4} N·m beyond the line (leg {}, {:.2} rad/s, {:.3} N·m at {:.2} V); supply down to {min_v:.2} V", moving.len(), worst.0, worst.1, worst.2, worst.3, worst.4);
    assert!(worst.0 <= 0.015, "a sample lies {:.4} N·m outside the motor's line: {worst:?}", worst.0);
    // The sweep loads the servos: samples lie near the line (within 0.03 N·m) at a third of the
    // stall torque and more, and the supply sags below its 6.0 V while they do.
    let on_line = moving.iter().filter(|s| s.2.abs() > spec.stall_torque_nm / 3.0 && beyond_motor_line(spec, s.1, s.2, s.3) > -0.03).count();
    assert!(on_line > 20, "only {on_line} samples near the line at load: the sweep did not load the servos");
    assert!(min_v < 5.95, "the supply never sagged ({min_v} V)");
    // The same sweep with today's rectangular envelope leaves the line far behind: the
    // measurement sees an envelope the motor cannot give.
    let (_, rect) = knee_load_sweep(Envelope::Rectangular, masses);
    let excess = rect.iter().filter(|s| s.1.abs() > 0.3).map(|&(_, w, t, _)| beyond_motor_line(spec, w, t, spec.supply_voltage_v)).fold(f32::MIN, f32::max);
    eprintln!("rectangular envelope: up to {excess:.3} N·m beyond the line");
    assert!(excess > 0.05, "{excess}");
}

/// The lighter, shorter-legged robot (robot/quaid-lite.toml, DC-motor servos) as a twin config.
fn lite(overrides: &str) -> quaid_sim::TwinConfig {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot");
    quaid_sim::TwinConfig::from_toml_str(&format!("[robot]\nconfig = \"quaid-lite.toml\"\n{overrides}"), "<lite>", dir).unwrap()
}

#[test]
fn the_lite_robot_keeps_its_servos_at_or_below_sixty_percent_of_stall() {
    use quaid_sim::margin::{MARGIN_LIMIT, stand_and_gait, table};
    // Its URDF's masses are its mass budget's (checked at load), and its statics stand well
    // inside the margin: no warning.
    let model = RobotModel::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot/quaid-lite.toml")).unwrap();
    assert_eq!(model.config.servo.envelope, quaid_robot::Envelope::DcMotor);
    let total: f32 = model.config.budget_by_link().iter().map(|(_, g)| g).sum();
    assert!((total - 407.2).abs() < 0.1, "{total} g");
    assert!(model.standing_warning().is_none(), "{:?}", model.standing_warning());
    eprintln!("statics standing, N·m: quaid-lite {:.3?}, quaid {:.3?}", model.standing_torque_nm, RobotModel::builtin_named("quaid").unwrap().standing_torque_nm);
    // Measured (seed 0): standing 7-17 %, the trot's peak 1 s mean 33-45 % (a knee), 1.68 m in
    // 8 s; the shipped robot with the same envelope: 89 % (a knee), 0.31 m (README, "The twin").
    let [stand, gait] = stand_and_gait(&lite(""), &model).unwrap();
    eprint!("quaid-lite, dc_motor:\n{}", table(&stand, &gait));
    for m in [&stand, &gait] {
        let (joint, peak) = m.worst();
        assert!(peak <= MARGIN_LIMIT, "{}: {joint} works at {:.0} % of stall", m.scenario, peak * 100.0);
        assert_eq!(m.interventions, 0, "{}", m.scenario);
    }
    assert!(gait.forward_m > 1.2, "the trot made {} m in 8 s", gait.forward_m);
    let shipped = RobotModel::new(dc_motor(quaid()), QUAID_URDF, "<shipped>", std::path::Path::new(".")).unwrap();
    let [s, g] = stand_and_gait(&twin_config(""), &shipped).unwrap();
    eprint!("quaid (shipped), dc_motor:\n{}", table(&s, &g));
    assert!(g.worst().1 > MARGIN_LIMIT && g.forward_m < gait.forward_m / 2.0, "{:?}, {} m", g.worst(), g.forward_m);
}

#[test]
fn the_reference_gaits_joint_power_stays_within_what_the_motor_can_give() {
    // Every servo in every control period of the lite robot's trot: its highest driving power
    // at most τs(V)·ω0(V)/4 at that step's supply voltage, and the trot does load the motors
    // (some servo above 80 % of it). Same seed, same run.
    let run = || {
        let mut twin = Twin::from_config(lite("")).unwrap();
        let script = Script::walk(&twin.config().gait.clone(), &twin.robot().config).unwrap();
        let (mut highest, mut log) = (0.0f32, Vec::new());
        for k in 0..180 {
            let t = twin.truth().time_s;
            let out = step(&mut twin, k + 1, script.targets(t));
            for (i, l) in twin.servo_loads().iter().enumerate() {
                assert!(l.peak_power_w <= l.available_power_w * 1.001, "servo {i} at step {k}: {} W of {} W", l.peak_power_w, l.available_power_w);
                assert!(l.beyond_line_frac == 0.0, "servo {i} at step {k} beyond the motor's line");
                highest = highest.max(l.peak_power_w / l.available_power_w);
            }
            log.push(format!("{:?}", out.telemetry));
        }
        (highest, log)
    };
    let (highest, log) = run();
    assert!(highest > 0.8, "the trot never loaded a motor: {highest}");
    assert_eq!(log, run().1);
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
