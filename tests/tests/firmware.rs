//! One command stream, bad-input barrage included, fed to quaid-core as the twin's device loop
//! uses it (`quaid_sim::device::handle`, its `[device]` settings, its calibration) and as the
//! firmware's message handler uses it (robot/firmware/src/handler.rs and its build-time
//! calibration, compiled here on the host): identical outcomes, servo output, status bytes and
//! counters at every step. And the firmware's timing of its PWM frames (frames.rs) against a
//! PCA9685 of its own clock, and each command's wait for its frame in telemetry.

#[allow(dead_code)]
#[path = "../../robot/firmware/src/handler.rs"]
mod handler;

#[allow(dead_code)]
#[path = "../../robot/firmware/build/calibration.rs"]
mod calibration;

#[allow(dead_code)]
#[path = "../../robot/firmware/src/frames.rs"]
mod frames;

use std::path::Path;

use quaid_core::{Drive, MAX_PAYLOAD_BYTES};
use quaid_robot::RobotConfig;
use quaid_robot::mqtt::Topics;
use quaid_sim::device::{self, Clock, Handled};

const ROBOT: &str = "quaid1";
const MS: u64 = 1000;

/// What a message did, comparable across the two.
#[derive(Debug, PartialEq)]
enum Outcome {
    Command { seq: u64, t_us: u64, targets: [u32; 8] },
    Estop(bool),
    Refused(&'static str),
    Ignored,
}

fn twin_outcome(h: Handled) -> Outcome {
    match h {
        Handled::Command(c) => Outcome::Command { seq: c.seq, t_us: c.t_us, targets: c.targets.map(f32::to_bits) },
        Handled::Estop(e) => Outcome::Estop(e),
        Handled::Refused(r) => Outcome::Refused(r.counter()),
        Handled::Ignored => Outcome::Ignored,
    }
}

fn firmware_outcome(h: handler::Handled) -> Outcome {
    match h {
        handler::Handled::Command(c) => Outcome::Command { seq: c.seq, t_us: c.t_us, targets: c.targets.map(f32::to_bits) },
        handler::Handled::Estop(e) => Outcome::Estop(e),
        handler::Handled::Refused(r) => Outcome::Refused(r.counter()),
        handler::Handled::Ignored => Outcome::Ignored,
    }
}

fn cmd(epoch: u64, seq: u64, t_us: u64, targets: [f32; 8]) -> Vec<u8> {
    let t: Vec<String> = targets.iter().map(|u| format!("{u}")).collect();
    format!(r#"{{"v":2,"epoch":{epoch},"seq":{seq},"t_us":{t_us},"targets":[{}]}}"#, t.join(",")).into_bytes()
}

fn estop(epoch: Option<u64>, seq: u64, engaged: bool) -> Vec<u8> {
    match epoch {
        Some(e) => format!(r#"{{"v":2,"epoch":{e},"seq":{seq},"t_us":0,"engaged":{engaged}}}"#),
        None => format!(r#"{{"v":2,"seq":{seq},"t_us":0,"engaged":{engaged}}}"#),
    }
    .into_bytes()
}

fn gait(k: u64) -> [f32; 8] {
    std::array::from_fn(|i| (0.7 * ((k as f32) * 0.3 + i as f32).sin()).clamp(-1.0, 1.0))
}

/// The stream: (arrival time, topic, payload). Trainer clocks: epoch 11 runs 5 s ahead of the
/// robot, epoch 22 (a new trainer) 9 s ahead.
struct Stream {
    t: u64,
    items: Vec<(u64, String, Vec<u8>)>,
}

impl Stream {
    /// `p` on `topic`, `dt` after the previous message.
    fn push(&mut self, dt: u64, topic: &str, p: Vec<u8>) {
        self.t += dt;
        self.items.push((self.t, topic.to_string(), p));
    }
}

fn stream(topics: &Topics) -> Vec<(u64, String, Vec<u8>)> {
    let (c, e) = (topics.cmd.clone(), topics.estop.clone());
    let mut s = Stream { t: 100 * MS, items: Vec::new() };
    for k in 1..=20 {
        let at = s.t + 50 * MS;
        s.push(50 * MS, &c, cmd(11, k, at + 5_000 * MS, gait(k)));
    }
    let at = s.t;
    let z = [0.0f32; 8];
    let mut big = cmd(11, 21, at + 5_000 * MS, z);
    big.truncate(big.len() - 1);
    big.extend(format!(r#","pad":"{}"}}"#, "x".repeat(MAX_PAYLOAD_BYTES)).bytes());
    let barrage: Vec<Vec<u8>> = vec![
        b"{not json".to_vec(),
        b"\x00\xff\x13\x37 binary".to_vec(),
        br#"{"v":2,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,NaN,0,0,0,0]}"#.to_vec(),
        // 1e39 is no f32: it becomes infinite.
        br#"{"v":2,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,1e39,0,0,0,0]}"#.to_vec(),
        cmd(11, 21, at + 5_000 * MS, [0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0]),
        br#"{"v":2,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":2,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":1,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":2,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":2,"epoch":0,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":2,"epoch":11,"seq":9007199254740992,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.to_vec(),
        br#"{"v":2,"epoch":11,"seq":21,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"x":"\ud800"}"#.to_vec(),
        big,
        // Duplicated and reordered, and implausibly far ahead.
        cmd(11, 20, at + 5_000 * MS, z),
        cmd(11, 3, at + 5_000 * MS, z),
        cmd(11, 20 + (1 << 20) + 1, at + 5_000 * MS, z),
        // Stale: sent 300 ms before it arrives, against a quickest delivery of 0.
        cmd(11, 21, at + 5_000 * MS - 300 * MS, z),
    ];
    for p in barrage {
        s.push(MS, &c, p);
    }
    s.push(MS, &topics.telemetry, cmd(11, 21, 0, z));
    // The e-stop: an operator's engage, commands refused, a release without epoch refused, the
    // trainer's release applied.
    s.push(5 * MS, &e, estop(None, 1, true));
    let at = s.t;
    s.push(5 * MS, &c, cmd(11, 21, at + 5_005 * MS, z));
    s.push(5 * MS, &e, estop(None, 2, false));
    s.push(5 * MS, &e, b"{\"v\":2,\"seq\":3}".to_vec());
    s.push(5 * MS, &e, estop(Some(11), 4, false));
    // Silence past the watchdog (250 ms), then a command resumes.
    let at = s.t + 400 * MS;
    s.push(400 * MS, &c, cmd(11, 22, at + 5_000 * MS, gait(22)));
    // A new trainer takes over; the old stream replayed from seq 1 is refused.
    for k in 1..=5 {
        let at = s.t + 50 * MS;
        s.push(50 * MS, &c, cmd(22, k, at + 9_000 * MS, gait(100 + k)));
    }
    for k in 1..=3 {
        s.push(MS, &c, cmd(11, k, 0, gait(k)));
    }
    // Its release replayed too, and a trainer releasing before its first command.
    s.push(MS, &e, estop(Some(11), 9, false));
    s.push(MS, &e, estop(Some(33), 1, true));
    s.push(MS, &e, estop(Some(33), 2, false));
    let at = s.t + 50 * MS;
    s.push(50 * MS, &c, cmd(33, 7, at, gait(7)));
    s.items
}

/// The default robot (quaid-lite) and the shipped firmware.toml, as the firmware's build reads them.
fn shipped_configs() -> (RobotConfig, calibration::FirmwareConfig) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let robot = RobotConfig::load(&root.join("robot/quaid-lite.toml")).unwrap();
    let fw_text = std::fs::read_to_string(root.join("robot/firmware/firmware.toml")).unwrap();
    (robot, calibration::FirmwareConfig::from_toml_str(&fw_text, "firmware.toml").unwrap())
}

#[test]
fn the_twin_and_the_firmware_handler_answer_one_stream_identically() {
    let (robot, fw) = shipped_configs();
    let servos = calibration::servos(&robot, &fw).unwrap();
    let twin_config = quaid_tests::twin_config("");
    assert_eq!(twin_config.robot.config, "builtin", "the twin's default robot is the firmware's default, quaid-lite");

    // The settings agree: the firmware's defaults are the twin's [device].
    let twin_core = device::core_config(&twin_config.device, Clock::Realtime);
    assert_eq!(calibration::device(&fw).unwrap(), twin_core);
    let topics = Topics::new(ROBOT);
    let mut twin = quaid_core::Device::new(twin_core);
    let mut firmware = handler::Handler::new(ROBOT, calibration::device(&fw).unwrap(), servos);
    let twin_joints: Vec<quaid_core::Joint> = robot.joints.iter().map(quaid_sim::protocol::joint).collect();

    let mut outcomes = Vec::new();
    let (mut trips, mut buf_a, mut buf_b) = (0, [0u8; 1024], [0u8; 1024]);
    for (step, (now, topic, payload)) in stream(&topics).into_iter().enumerate() {
        // The watchdog, as time passed until this message.
        let (ta, tb) = (twin.poll(now), firmware.poll(now));
        assert_eq!(ta, tb, "step {step}: watchdog");
        trips += usize::from(ta);
        let before = twin.drive();
        let a = twin_outcome(device::handle(&mut twin, &topics, &topic, &payload, now));
        let b = firmware_outcome(firmware.on_message(&topic, &payload, now));
        assert_eq!(a, b, "step {step}: {}", String::from_utf8_lossy(&payload));
        if matches!(a, Outcome::Refused(_) | Outcome::Ignored) {
            assert_eq!(twin.drive(), before, "step {step}: a refused message moved the servos");
        }
        // The servo output: the twin's joint angles are the firmware's, its pulses within limits.
        match (twin.drive(), firmware.output()) {
            (Drive::Limp, handler::Output::Off) => {}
            (Drive::Targets(t), handler::Output::Pulses(p)) => {
                let angles: Vec<u32> = t.iter().zip(&twin_joints).map(|(u, j)| j.angle(*u).to_bits()).collect();
                assert_eq!(angles, firmware.angles().map(f32::to_bits), "step {step}");
                for (i, us) in p.iter().enumerate() {
                    assert_eq!(*us, servos[i].pulse_us(t[i]));
                    assert!((fw.pulse.min_us..=fw.pulse.max_us).contains(us), "step {step}: servo {i} at {us} µs");
                }
            }
            (a, b) => panic!("step {step}: the twin drives {a:?}, the firmware outputs {b:?}"),
        }
        let s = twin.next_status(now, 0).encode(&mut buf_a).unwrap().to_vec();
        assert_eq!(s, firmware.status(now, 0, &mut buf_b).unwrap(), "step {step}: status");
        outcomes.push(a);
    }
    assert_eq!(twin.status(), firmware.device().status());

    // The stream exercised every rule it claims to: each counter moved.
    let s = twin.status();
    let (r, c) = (s.rejected, s.commands);
    for (name, n) in [
        ("malformed", r.malformed),
        ("wrong_version", r.wrong_version),
        ("wrong_length", r.wrong_length),
        ("non_finite", r.non_finite),
        ("out_of_range", r.out_of_range),
        ("too_large", r.too_large),
        ("stale", c.stale),
        ("out_of_order", c.out_of_order),
        ("wrong_epoch", c.wrong_epoch),
        ("releases_refused", c.releases_refused),
        ("estopped", c.estopped),
        ("watchdog_trips", c.watchdog_trips),
    ] {
        assert!(n > 0, "{name} never counted: the stream does not test it");
    }
    assert_eq!((c.applied, trips as u64, c.watchdog_trips), (27, 1, 1));
    assert!(outcomes.contains(&Outcome::Ignored));
    assert_eq!(outcomes.iter().filter(|o| matches!(o, Outcome::Refused(_))).count() as u64, r.total() + c.stale + c.out_of_order + c.wrong_epoch + c.releases_refused + c.estopped);
}

/// A PCA9685 whose oscillator runs 1.5 % fast (frames of 19,690 µs, not the prescale's 19,988),
/// its marker's edges seen up to 40 µs late (the interrupt), one in seven missed, one glitch: a
/// write wanted at any moment starts then or later, after its frame's pulses have ended and at
/// least [`frames::WRITE_LEAD_US`] before the next frame, which is the frame it names (within
/// 150 µs), and no frame later than it needs.
#[test]
fn the_firmware_times_its_writes_to_the_pca9685s_frames() {
    let period = 19_690.0f64;
    let edge = |k: u64| (1e6 + k as f64 * period) as u64;
    let frame_of = |t: u64| ((t as f64 - 1e6) / period).floor() as u64;
    let mut frames = frames::Frames::new(19_988.48);
    assert_eq!(frames.slot(2_000_000), None, "no edge seen yet");
    let mut lcg = 12345u64;
    let mut late = || {
        lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (lcg >> 33) % 41
    };
    for k in 0..200 {
        let seen = edge(k) + late();
        if k % 7 != 3 {
            frames.edge(seen);
        }
        if k == 50 {
            frames.edge(seen + 3_000);
        }
        if k < 5 {
            // Measured first (edges 0-4: four frames).
            assert_eq!(frames.slot(seen + 10), None, "frame {k}: timed before the frame was measured");
            continue;
        }
        for j in 0..40 {
            let now = seen + 10 + j * 499;
            let slot = frames.slot(now).expect("frames seen");
            let f = frame_of(slot.write_at_us);
            let (phase, to_next) = (slot.write_at_us - edge(f), edge(f + 1) - slot.write_at_us);
            assert!(slot.write_at_us >= now, "frame {k}, {j}: {slot:?} before {now}");
            assert!(phase + 150 >= frames::WRITE_FROM_US && to_next + 150 >= frames::WRITE_LEAD_US, "frame {k}, {j}: {slot:?}, phase {phase} µs");
            assert!(slot.frame_us.abs_diff(edge(f + 1)) <= 150, "frame {k}, {j}: {slot:?} against {}", edge(f + 1));
            // The first frame that leaves room for the write (up to the margins' error).
            let soonest = if now - edge(frame_of(now)) + frames::WRITE_LEAD_US + 150 < period as u64 { frame_of(now) + 1 } else { frame_of(now) + 2 };
            assert!(f + 1 <= soonest, "frame {k}, {j}: {slot:?} waits a frame more than it needs");
        }
    }
    assert_eq!(frames.glitches, 1);
    assert!((frames.period_us() - period as f32).abs() < 20.0, "{}", frames.period_us());
    assert_eq!(frames.slot(edge(199) + 4 * period as u64), None, "the marker silent for four frames");
}

/// Each command's wait for the frame that carried it goes out in telemetry as `frame_wait_us`,
/// once, for the command `last_cmd_seq` names; a write too close to its frame to know, or no
/// frames seen, says `null` (the fit then predicts that command at the wait's mean).
#[test]
fn the_firmware_reports_each_commands_wait_for_its_frame() {
    let (robot, fw) = shipped_configs();
    let mut h = handler::Handler::new(ROBOT, calibration::device(&fw).unwrap(), calibration::servos(&robot, &fw).unwrap());
    let topic = Topics::new(ROBOT).cmd;
    let wait = |h: &mut handler::Handler, now: u64| {
        let mut buf = [0u8; 1024];
        let json: serde_json::Value = serde_json::from_slice(h.telemetry(now, 1.0, None, &mut buf).unwrap()).unwrap();
        (json["last_cmd_seq"].as_u64().unwrap(), json["frame_wait_us"].as_f64())
    };
    assert_eq!(wait(&mut h, 0), (0, None));
    assert!(matches!(h.on_message(&topic, &cmd(1, 1, 0, [0.1; 8]), 1_000_000), handler::Handled::Command(_)));
    h.carried(Some(1_012_000), 1_004_000);
    h.carried(Some(1_032_000), 1_020_000); // the same command's pulses again: its wait stays
    assert_eq!(wait(&mut h, 1_040_000), (1, Some(12_000.0)));
    h.on_message(&topic, &cmd(1, 2, 50_000, [0.2; 8]), 1_050_000);
    assert_eq!(wait(&mut h, 1_051_000), (2, None), "not written yet");
    h.carried(Some(1_070_000), 1_069_900);
    assert_eq!((wait(&mut h, 1_090_000), h.late_writes), ((2, None), 1), "written 100 µs before its frame");
    h.on_message(&topic, &cmd(1, 3, 100_000, [0.3; 8]), 1_100_000);
    h.carried(None, 1_101_000);
    assert_eq!(wait(&mut h, 1_140_000), (3, None), "no frames seen");
}
