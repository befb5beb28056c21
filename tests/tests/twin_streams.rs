//! What the twin publishes and takes, end to end through its in-process API: the mocap's
//! noise, latency, rate and dropouts; the command link's latency and jitter and the readback's
//! noise; the IMU and the range sensor; bad commands refused; the wire encoding of everything
//! published; the twin as a `Link`.

use quaid_sim::scripted::Script;
use quaid_sim::Twin;
use quaid_tests::{BENCH, mean_std, step, twin_config};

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
