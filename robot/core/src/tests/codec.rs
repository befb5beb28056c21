//! Decoding and checking (PROTOCOL.md, "Payloads", "Servo command", "E-stop", "Robot-side safety").

use crate::decode::{self, RejectKind};
use crate::{MAX_PAYLOAD_BYTES, NUM_SERVOS};

fn kind(payload: &[u8]) -> RejectKind {
    match decode::command(payload) {
        Ok(c) => panic!("{} was accepted: {c:?}", String::from_utf8_lossy(payload)),
        Err(e) => e.kind,
    }
}

fn cmd(rest: &str) -> String {
    format!(r#"{{"v":2,"epoch":1,"seq":1,"t_us":0,{rest}}}"#)
}

const ZEROS: &str = r#""targets":[0,0,0,0,0,0,0,0]"#;

#[test]
fn servo_command_a_valid_command_decodes_with_its_epoch_seq_t_us_and_targets() {
    let c = decode::command(br#"{"v":2,"epoch":4113837204127593,"seq":42,"t_us":2100000,"targets":[0.0,0.5,-0.5,1.0,-1.0,0.25,0.0,0.1]}"#).unwrap();
    assert_eq!((c.epoch, c.seq, c.t_us), (4113837204127593, 42, 2100000));
    assert_eq!(c.targets, [0.0, 0.5, -0.5, 1.0, -1.0, 0.25, 0.0, 0.1]);
}

#[test]
fn payloads_over_1024_bytes_are_too_large() {
    let mut big = cmd(ZEROS).into_bytes();
    big.truncate(big.len() - 1);
    big.extend_from_slice(br#","pad":""#);
    big.resize(MAX_PAYLOAD_BYTES - 2, b'x');
    big.extend_from_slice(b"\"}");
    assert_eq!(big.len(), MAX_PAYLOAD_BYTES);
    assert!(decode::command(&big).is_ok(), "1024 bytes is within the limit");
    big.insert(big.len() - 2, b'x');
    assert_eq!(kind(&big), RejectKind::TooLarge);
}

#[test]
fn payloads_not_json_are_malformed() {
    for bad in [&b"{not json"[..], b"", b"\x00\xff\x13\x37 binary", b"null", b"[]", b"{\"v\":2,}", b"{\"v\":2} x", b"{\"v\":02}"] {
        assert_eq!(kind(bad), RejectKind::Malformed, "{}", String::from_utf8_lossy(bad));
    }
    // NaN and Infinity are not JSON.
    assert_eq!(kind(cmd(r#""targets":[0,0,0,NaN,0,0,0,0]"#).as_bytes()), RejectKind::Malformed);
    assert_eq!(kind(cmd(r#""targets":[0,0,0,Infinity,0,0,0,0]"#).as_bytes()), RejectKind::Malformed);
    // A number no f64 holds, even in a field nobody reads.
    assert_eq!(kind(cmd(&format!("{ZEROS},\"x\":1e400")).as_bytes()), RejectKind::Malformed);
    // Nested deeper than serde_json's limit (128), even in a field nobody reads.
    let deep = |n: usize| cmd(&format!("{ZEROS},\"x\":{}{}", "[".repeat(n), "]".repeat(n)));
    assert!(decode::command(deep(126).as_bytes()).is_ok());
    assert_eq!(kind(deep(127).as_bytes()), RejectKind::Malformed);
}

#[test]
fn payloads_every_payload_has_v_2_first_else_wrong_version_or_malformed() {
    assert_eq!(kind(br#"{"v":1,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::WrongVersion);
    assert_eq!(kind(br#"{"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::WrongVersion);
    assert_eq!(kind(br#"{"v":"2","seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::WrongVersion);
    assert_eq!(kind(br#"{"v":2.0,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::WrongVersion);
    assert_eq!(kind(br#"{"seq":1,"v":2,"epoch":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::Malformed);
    // A version 1 trainer's command (no epoch) is wrong_version, not a puzzling malformed.
    assert_eq!(kind(br#"{"v":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::WrongVersion);
    // Whitespace around the tokens is fine.
    assert!(decode::command(b" { \"v\" : 2,\"epoch\":1,\"seq\":1,\"t_us\":0,\"targets\":[0,0,0,0,0,0,0,0]}").is_ok());
}

#[test]
fn payloads_unknown_extra_fields_are_ignored() {
    let c = decode::command(cmd(&format!(r#"{ZEROS},"extra":{{"a":[1,2,{{"b":null}}],"s":"\u00e9\ud83d\ude00"}},"more":true"#)).as_bytes()).unwrap();
    assert_eq!(c.targets, [0.0; NUM_SERVOS]);
}

#[test]
fn payloads_a_missing_or_mistyped_field_is_malformed() {
    for bad in [
        r#"{"v":2,"epoch":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":1,"targets":[0,0,0,0,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0}"#,
        r#"{"v":2,"epoch":1,"seq":"1","t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":-1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":1.0,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":"none"}"#,
        r#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,null,0,0,0,0]}"#,
        r#"{"v":2,"epoch":1,"seq":1,"seq":2,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#,
    ] {
        assert_eq!(kind(bad.as_bytes()), RejectKind::Malformed, "{bad}");
    }
}

#[test]
fn servo_command_targets_must_have_exactly_8_entries_else_wrong_length() {
    assert_eq!(kind(cmd(r#""targets":[0,0,0,0,0,0,0]"#).as_bytes()), RejectKind::WrongLength);
    assert_eq!(kind(cmd(r#""targets":[0,0,0,0,0,0,0,0,0]"#).as_bytes()), RejectKind::WrongLength);
    assert_eq!(kind(cmd(r#""targets":[]"#).as_bytes()), RejectKind::WrongLength);
    // The first problem in document order decides, as in the trainer's decoder.
    assert_eq!(kind(br#"{"v":2,"epoch":1,"targets":[0],"seq":"x","t_us":0}"#), RejectKind::WrongLength);
    assert_eq!(kind(br#"{"v":2,"epoch":1,"seq":"x","targets":[0],"t_us":0}"#), RejectKind::Malformed);
}

#[test]
fn servo_command_a_target_not_finite_is_non_finite_and_outside_minus_1_to_1_out_of_range() {
    // 1e39 is no f32: it becomes infinite.
    assert_eq!(kind(cmd(r#""targets":[0,0,0,1e39,0,0,0,0]"#).as_bytes()), RejectKind::NonFinite);
    assert_eq!(kind(cmd(r#""targets":[0,0,0,1.5,0,0,0,0]"#).as_bytes()), RejectKind::OutOfRange);
    assert_eq!(kind(cmd(r#""targets":[0,0,0,-1.0000001,0,0,0,0]"#).as_bytes()), RejectKind::OutOfRange);
    let e = decode::command(cmd(r#""targets":[0,0,0,0,0,0,0,-2]"#).as_bytes()).unwrap_err();
    assert_eq!(e.to_string(), "OutOfRange: targets[7] = -2 is outside [-1, 1]");
    assert!(decode::command(cmd(r#""targets":[1,-1,1.0,-1.0,-0,0e0,1e-50,0.99999994]"#).as_bytes()).is_ok());
}

#[test]
fn servo_command_a_missing_epoch_is_malformed_and_epoch_0_or_over_2_53_out_of_range() {
    assert_eq!(kind(br#"{"v":2,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::Malformed);
    assert_eq!(kind(br#"{"v":2,"epoch":"1","seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::Malformed);
    assert_eq!(kind(br#"{"v":2,"epoch":0,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::OutOfRange);
    assert_eq!(kind(br#"{"v":2,"epoch":9007199254740992,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#), RejectKind::OutOfRange);
}

#[test]
fn counters_seq_t_us_and_epoch_above_2_53_minus_1_are_out_of_range() {
    for (f, n) in [("seq", "9007199254740992"), ("seq", "18446744073709551615"), ("t_us", "18446744073709551615"), ("epoch", "9007199254740992")] {
        let p = format!(r#"{{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"{f}":{n}}}"#);
        // A duplicate is caught as such after the counter check, which reads the last value.
        assert_eq!(kind(p.as_bytes()), RejectKind::OutOfRange, "{p}");
    }
    assert!(decode::command(br#"{"v":2,"epoch":9007199254740991,"seq":9007199254740991,"t_us":9007199254740991,"targets":[0,0,0,0,0,0,0,0]}"#).is_ok());
}

#[test]
fn encoding_a_payload_must_be_utf_8_throughout_and_a_lone_surrogate_is_malformed() {
    let mut bad = cmd(&format!("{ZEROS},\"x\":\"")).into_bytes();
    bad.truncate(bad.len() - 1);
    bad.extend_from_slice(b"\xc3\x28\"}");
    assert_eq!(kind(&bad), RejectKind::Malformed);
    for lone in [r"\ud800", r"\udc00", r"a\ud800b", r"\ud800\u0041", r"\udbff"] {
        assert_eq!(kind(cmd(&format!("{ZEROS},\"x\":\"{lone}\"")).as_bytes()), RejectKind::Malformed, "{lone}");
    }
    assert_eq!(kind(cmd(&format!("{ZEROS},\"\\ud800\":1")).as_bytes()), RejectKind::Malformed);
    for fine in [r"\ud83d\ude00", r"\\ud800", "\u{1F600}"] {
        assert!(decode::command(cmd(&format!("{ZEROS},\"x\":\"{fine}\"")).as_bytes()).is_ok(), "{fine}");
    }
    // A raw control character in a string is not JSON.
    assert_eq!(kind(cmd(&format!("{ZEROS},\"x\":\"\t\"")).as_bytes()), RejectKind::Malformed);
}

#[test]
fn e_stop_an_engage_may_come_without_an_epoch_and_a_given_epoch_is_checked() {
    let e = decode::estop(br#"{"v":2,"seq":1,"t_us":0,"engaged":true}"#).unwrap();
    assert_eq!((e.epoch, e.seq, e.engaged), (None, 1, true));
    let e = decode::estop(br#"{"v":2,"epoch":5,"seq":2,"t_us":3,"engaged":false}"#).unwrap();
    assert_eq!((e.epoch, e.seq, e.t_us, e.engaged), (Some(5), 2, 3, false));
    assert_eq!(decode::estop(br#"{"v":2,"epoch":null,"seq":1,"t_us":0,"engaged":true}"#).unwrap().epoch, None);
    for (bad, k) in [
        (&br#"{"v":2,"epoch":0,"seq":1,"t_us":0,"engaged":true}"#[..], RejectKind::OutOfRange),
        (br#"{"v":2,"epoch":9007199254740992,"seq":1,"t_us":0,"engaged":true}"#, RejectKind::OutOfRange),
        (br#"{"v":2,"seq":1,"t_us":0,"engaged":1}"#, RejectKind::Malformed),
        (br#"{"v":2,"seq":1,"t_us":0}"#, RejectKind::Malformed),
        (br#"{"v":1,"seq":1,"t_us":0,"engaged":true}"#, RejectKind::WrongVersion),
    ] {
        assert_eq!(decode::estop(bad).unwrap_err().kind, k, "{}", String::from_utf8_lossy(bad));
    }
}

#[test]
fn robot_side_safety_arbitrary_bytes_never_panic_and_never_yield_an_out_of_range_target() {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let valid = cmd(r#""targets":[0.0,0.5,-0.5,1.0,-1.0,0.25,0.0,0.1]"#).into_bytes();
    let mut accepted = 0;
    for round in 0..50_000 {
        let mut p = if round % 4 == 0 { (0..(next() % 300)).map(|_| next() as u8).collect::<Vec<u8>>() } else { valid.clone() };
        for _ in 0..(1 + next() % 4) {
            if p.is_empty() {
                break;
            }
            let i = (next() as usize) % p.len();
            match next() % 3 {
                0 => p[i] = next() as u8,
                1 => {
                    p.remove(i);
                }
                _ => p.insert(i, b"0123456789.-e,[]{}\"NaInf"[(next() % 24) as usize]),
            }
        }
        let _ = decode::estop(&p);
        if let Ok(c) = decode::command(&p) {
            accepted += 1;
            assert!(c.targets.iter().all(|u| u.is_finite() && u.abs() <= 1.0), "{c:?}");
        }
    }
    assert!(accepted > 100, "only {accepted} mutated payloads parsed");
}
