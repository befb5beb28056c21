//! quaid-core (the robot's side: the twin's device loop and the firmware) against the trainer's
//! codec (`quaid_robot::wire`, serde_json): the same payloads are refused with the same kind, the
//! accepted ones give the same values bit for bit, and the robot's messages are the same bytes.

use quaid_core::decode;
use quaid_robot::wire::{self, RejectKind, WireMessage};
use quaid_robot::{
    CommandCounts, EStop, EpochCommand, ImuReading, RangeReading, RejectCounts, RobotConfig, RobotState, ServoCommand, Status, Telemetry,
    WatchdogState,
};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn f32_any(&mut self) -> f32 {
        f32::from_bits(self.next() as u32)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }
}

fn kind(k: RejectKind) -> quaid_core::RejectKind {
    match k {
        RejectKind::TooLarge => quaid_core::RejectKind::TooLarge,
        RejectKind::Malformed => quaid_core::RejectKind::Malformed,
        RejectKind::WrongVersion => quaid_core::RejectKind::WrongVersion,
        RejectKind::WrongLength => quaid_core::RejectKind::WrongLength,
        RejectKind::NonFinite => quaid_core::RejectKind::NonFinite,
        RejectKind::OutOfRange => quaid_core::RejectKind::OutOfRange,
    }
}

/// Both decoders agree on this payload (as a command and as an e-stop); returns whether it was
/// accepted as either.
fn agree(p: &[u8]) -> bool {
    let shown = || String::from_utf8_lossy(p).into_owned();
    let accepted = match (EpochCommand::decode(p), decode::command(p)) {
        (Ok(a), Ok(b)) => {
            assert_eq!((a.epoch, a.command.seq, a.command.t_us), (b.epoch, b.seq, b.t_us), "{}", shown());
            assert_eq!(a.command.targets.map(f32::to_bits), b.targets.map(f32::to_bits), "{}", shown());
            true
        }
        (Err(a), Err(b)) => {
            assert_eq!(kind(a.kind), b.kind, "{}: trainer says {a}, core says {b}", shown());
            false
        }
        (a, b) => panic!("{}: trainer {a:?}, core {b:?}", shown()),
    };
    accepted
        | match (EStop::decode(p), decode::estop(p)) {
            (Ok(a), Ok(b)) => {
                assert_eq!((a.epoch, a.seq, a.t_us, a.engaged), (b.epoch, b.seq, b.t_us, b.engaged), "{}", shown());
                true
            }
            (Err(a), Err(b)) => {
                assert_eq!(kind(a.kind), b.kind, "e-stop {}: trainer says {a}, core says {b}", shown());
                false
            }
            (a, b) => panic!("e-stop {}: trainer {a:?}, core {b:?}", shown()),
        }
}

fn cmd_with(rest: &str) -> String {
    format!(r#"{{"v":2,"epoch":1,"seq":1,"t_us":0,{rest}}}"#)
}

#[test]
fn the_core_refuses_what_the_trainers_codec_refuses_with_the_same_kind() {
    let z = r#""targets":[0,0,0,0,0,0,0,0]"#;
    let deep = |n: usize| cmd_with(&format!("{z},\"x\":{}{}", "[".repeat(n), "]".repeat(n)));
    let mut cases: Vec<String> = vec![
        "{not json".into(), "".into(), "null".into(), "[]".into(), "3".into(), "\"v\"".into(), "{}".into(),
        // serde_json reads a 4-element array as the header by position.
        "[1,1,1,1]".into(), "[2,1,0,1]".into(), "[null,1,1,1]".into(), "[1,1,1]".into(), "[1,1,1,1,1]".into(),
        r#"{"v":2,"v":3,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":3,"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":2,"epoch":1,"epoch":2,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"targets":[1]}"#.into(),
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0],"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":2,"epoch":1,"s\u0065q":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"\u0076":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":2,"epoch":1,"seq":1,"seq":99999999999999999,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#.into(),
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"engaged":true}"#.into(),
        r#"{"v":2,"epoch":null,"seq":1,"t_us":0,"engaged":true}"#.into(),
        r#"{"v":2,"epoch":null,"epoch":3,"seq":1,"t_us":0,"engaged":true}"#.into(),
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"engaged":false,"engaged":true}"#.into(),
        r#"{"v":2,"seq":1,"t_us":0,"engaged":"true"}"#.into(),
        deep(126), deep(127), deep(128),
        cmd_with(&format!("{z},\"x\":1e400")), cmd_with(&format!("{z},\"x\":-1e400")), cmd_with(&format!("{z},\"x\":1e-400")),
        cmd_with(&format!("{z},\"x\":1{}", "0".repeat(400))), cmd_with(&format!("{z},\"x\":0.{}1", "0".repeat(400))),
        cmd_with(&format!("{z},\"x\":123456789012345678901234567890e-10")),
        cmd_with(&format!("{z},\"x\":1e99999999999")), cmd_with(&format!("{z},\"x\":0e99999999999")), cmd_with(&format!("{z},\"x\":1e-99999999999")),
        cmd_with(r#""targets":[18446744073709551615,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[18446744073709551616,0,0,0,0,0,0,0]"#),
        cmd_with(r#""targets":[-9223372036854775808,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[-9223372036854775809,0,0,0,0,0,0,0]"#),
        cmd_with(r#""targets":[-0,-0.0,0e-5,1E0,1e+0,-1e-0,0.5e1,0,0]"#), cmd_with(r#""targets":[1.00000001,-1.00000001,0.999999999999,0,0,0,0,0]"#),
        cmd_with(r#""targets":[01,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[1.,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[.5,0,0,0,0,0,0,0]"#),
        cmd_with(r#""targets":[1e,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[+1,0,0,0,0,0,0,0]"#), cmd_with(r#""targets":[-,0,0,0,0,0,0,0]"#),
        cmd_with(r#""targets":[[0],0,0,0,0,0,0,0]"#), cmd_with(r#""targets":{"a":0}"#), cmd_with(r#""targets":[true,0,0,0,0,0,0,0]"#),
        format!("\u{feff}{}", cmd_with(z)), format!("{}\u{0c}", cmd_with(z)), format!(" \r\n\t{} \r\n\t", cmd_with(z)),
        cmd_with(&format!("{z},\"x\":\"\\ud83d\\ude00\\u00e9\\/\\b\\f\\n\\r\\t\\\"\\\\\"")), cmd_with(&format!("{z},\"x\":\"\\x\"")),
        cmd_with(&format!("{z},\"x\":\"\\u12\"")), cmd_with(&format!("{z},\"x\":\"\\uD800\\uDC00\"")), cmd_with(&format!("{z},\"x\":\"\\ud800\\n\"")),
    ];
    // The wire module's own bad cases.
    for (f, v) in [("seq", "18446744073709551615"), ("seq", "9007199254740992"), ("t_us", "18446744073709551615"), ("epoch", "0"), ("epoch", "\"1\"")] {
        cases.push(format!(r#"{{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"{f}":{v}}}"#));
    }
    for case in &cases {
        agree(case.as_bytes());
    }
    agree(&[b' '; wire::MAX_PAYLOAD_BYTES + 1]);
    agree(b"{\"v\":2,\"epoch\":1,\"seq\":1,\"t_us\":0,\"targets\":[0,0,0,0,0,0,0,0],\"x\":\"\xc3\x28\"}");
}

#[test]
fn mutated_and_random_payloads_get_the_same_verdict_from_both_decoders() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let valid = [
        EpochCommand { epoch: 7, command: ServoCommand { seq: 42, t_us: 1_000_000, targets: [0.0, 0.5, -0.5, 1.0, -1.0, 0.25, 0.0, 0.1] } }.encode(),
        EStop { epoch: Some(5), seq: 2, t_us: 3, engaged: false }.encode(),
        br#"{"v":2,"seq":1,"t_us":0,"engaged":true,"x":[{"a":"\u00e9"}]}"#.to_vec(),
    ];
    let mut accepted = 0;
    for round in 0..60_000 {
        let mut p = if round % 5 == 0 { (0..(rng.next() % 200)).map(|_| rng.next() as u8).collect() } else { valid[round % 3].clone() };
        for _ in 0..(1 + rng.next() % 4) {
            if p.is_empty() {
                break;
            }
            let i = (rng.next() as usize) % p.len();
            match rng.next() % 3 {
                0 => p[i] = rng.next() as u8,
                1 => {
                    p.remove(i);
                }
                _ => {
                    let alphabet = b"0123456789.-+eE,:[]{}\"\\unlNaIf tr";
                    p.insert(i, alphabet[(rng.next() as usize) % alphabet.len()]);
                }
            }
        }
        accepted += usize::from(agree(&p));
    }
    assert!(accepted > 1000, "only {accepted} mutated payloads were accepted: the fuzz must reach the checks");
}

#[test]
fn every_f32_the_trainer_writes_decodes_to_the_same_bits_and_long_decimals_alike() {
    let mut rng = Rng(12345);
    for i in 0..20_000 {
        let targets: [f32; 8] = std::array::from_fn(|k| if (i + k) % 3 == 0 { rng.f32_any() } else { rng.unit() });
        let cmd = EpochCommand { epoch: 1 + rng.next() % wire::MAX_COUNTER, command: ServoCommand { seq: rng.next() >> 11, t_us: rng.next() >> 11, targets } };
        agree(&cmd.encode());
        // Other spellings of the same numbers: long decimals, exponents (serde_json's float
        // parsing is not always correctly rounded; the core rounds the same way).
        let long = targets.map(|u| if i % 2 == 0 { format!("{:.40}", u64::from(u.to_bits() % 1000) as f64 * 1e-3 - 0.5) } else { format!("{:e}", f64::from(rng.unit()) * 0.999_999_999_7) });
        agree(cmd_with(&format!("\"targets\":[{}]", long.join(","))).as_bytes());
    }
}

#[test]
fn status_telemetry_and_the_last_will_are_the_same_bytes_as_the_trainers_codec_writes() {
    let mut buf = [0u8; quaid_core::encode::MAX_ENCODED_BYTES];
    assert_eq!(quaid_core::encode::last_will(&mut buf).unwrap(), wire::last_will().as_slice());
    assert_eq!(quaid_core::LAST_WILL, wire::last_will().as_slice());
    let mut rng = Rng(777);
    for i in 0..5_000u64 {
        let mut n = || if i % 7 == 0 { rng.next() } else { rng.next() % 1000 };
        let state = [RobotState::Online, RobotState::Estopped, RobotState::Offline][(i % 3) as usize];
        let watchdog = [WatchdogState::Ok, WatchdogState::Hold, WatchdogState::Limp][(i % 3) as usize];
        let rejected = RejectCounts { malformed: n(), wrong_version: n(), wrong_length: n(), non_finite: n(), out_of_range: n(), too_large: n() };
        let commands = CommandCounts { applied: n(), stale: n(), out_of_order: n(), wrong_epoch: n(), releases_refused: n(), estopped: n(), watchdog_trips: n(), queue_dropped: n() };
        let status = Status { seq: n(), t_us: n(), state, watchdog, rejected, commands, last_command_us: n(), watchdog_tripped_us: n() };
        let core = quaid_sim::protocol::core_status(&status);
        assert_eq!(core.encode(&mut buf).unwrap(), status.encode().as_slice());

        let f = |rng: &mut Rng| if i % 5 == 0 { rng.f32_any() } else { rng.unit() };
        let telemetry = Telemetry {
            seq: rng.next() >> 11,
            t_us: rng.next() >> 11,
            positions: std::array::from_fn(|_| f(&mut rng)),
            current_a: std::array::from_fn(|_| f(&mut rng)),
            last_cmd_seq: rng.next() >> 11,
            frame_wait_us: (i % 2 == 1).then(|| (rng.next() >> 40) as f32 / 7.0),
            supply_v: (i % 3 == 1).then(|| f(&mut rng)),
            imu: (i % 2 == 0).then(|| ImuReading { quat_wxyz: std::array::from_fn(|_| f(&mut rng)), gyro_rad_s: std::array::from_fn(|_| f(&mut rng)) }),
            range: (i % 3 != 0).then(|| RangeReading { distance_m: (i % 4 != 0).then(|| f(&mut rng)) }),
        };
        let core = quaid_sim::protocol::core_telemetry(&telemetry);
        assert_eq!(core.encode(&mut buf).unwrap(), telemetry.encode().as_slice(), "{telemetry:?}");
    }
}

#[test]
fn the_cores_calibration_gives_the_twins_joint_angles_bit_for_bit() {
    let mut rng = Rng(99);
    for (name, text, _) in quaid_robot::BUILTIN_ROBOTS {
        let config = RobotConfig::from_toml_str(text, name).unwrap();
        for (i, j) in config.joints.iter().enumerate() {
            let core = quaid_sim::protocol::joint(j);
            for k in 0..2_000 {
                let u = if k % 10 == 0 { rng.f32_any() } else { rng.unit() };
                assert_eq!(core.angle(u).to_bits(), j.to_angle(u).to_bits(), "{name} joint {i}, u = {u}");
                let q = j.to_angle(u) + rng.unit() * 0.1;
                assert_eq!(core.normalized(q).to_bits(), j.to_normalized(q).to_bits(), "{name} joint {i}, q = {q}");
            }
        }
    }
}
