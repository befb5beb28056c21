//! The twin's servos, end to end through its in-process API: a 60° step's transit time, the
//! torque limit under load, the current a stall draws, the DC-motor envelope under a load
//! sweep and the power it gives, and the lite robot's margin to stall.

use quaid_robot::{QUAID_URDF, RobotConfig};
use quaid_sim::scripted::Script;
use quaid_sim::{RobotModel, Twin};
use quaid_tests::{BENCH, quaid, step, twin_config};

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
