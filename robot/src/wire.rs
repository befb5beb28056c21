//! The wire encoding of the messages (see `PROTOCOL.md`): versioned JSON, small enough for an
//! ESP32, checked on the way in so that nothing malformed can reach a servo.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{EStop, EpochCommand, Intervention, MocapPose, RejectCounts, RobotState, SCHEMA_VERSION, ServoCommand, Status, Telemetry};

/// Largest payload any quaid message may have, bytes (the ESP32 firmware's receive buffer).
pub const MAX_PAYLOAD_BYTES: usize = 1024;

/// Largest `seq` and `t_us` a message may carry: 2^53 − 1, the integers every JSON parser holds
/// exactly. A bigger counter is refused (`out_of_range`), so that one corrupt or hostile message
/// cannot push the receiver's "last seen" past every later one.
pub const MAX_COUNTER: u64 = (1 << 53) - 1;

/// Why a payload was refused. Each kind is counted and logged once by the receiver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectKind {
    TooLarge,
    Malformed,
    WrongVersion,
    WrongLength,
    NonFinite,
    OutOfRange,
}

/// A refused payload: what kind of problem, and the details.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{kind:?}: {detail}")]
pub struct Rejected {
    pub kind: RejectKind,
    pub detail: String,
}

impl RejectCounts {
    /// Counts one refusal of `kind`.
    pub fn count(&mut self, kind: RejectKind) {
        *match kind {
            RejectKind::TooLarge => &mut self.too_large,
            RejectKind::Malformed => &mut self.malformed,
            RejectKind::WrongVersion => &mut self.wrong_version,
            RejectKind::WrongLength => &mut self.wrong_length,
            RejectKind::NonFinite => &mut self.non_finite,
            RejectKind::OutOfRange => &mut self.out_of_range,
        } += 1;
    }
}

fn reject(kind: RejectKind, detail: impl Into<String>) -> Rejected {
    Rejected { kind, detail: detail.into() }
}

#[derive(Serialize)]
struct Out<'a, T> {
    v: u32,
    #[serde(flatten)]
    msg: &'a T,
}

/// The fields every message has (and `epoch`, which commands and e-stops have), read before its
/// own type.
#[derive(Deserialize)]
struct Header {
    v: Option<serde_json::Value>,
    seq: Option<serde_json::Value>,
    t_us: Option<serde_json::Value>,
    epoch: Option<serde_json::Value>,
}

/// The robot's last will on `status` (PROTOCOL.md, "Status"): `{"v":2,"seq":0,"t_us":0,"state":"offline"}`.
pub fn last_will() -> Vec<u8> {
    #[derive(Serialize)]
    struct Will {
        seq: u64,
        t_us: u64,
        state: RobotState,
    }
    serde_json::to_vec(&Out { v: SCHEMA_VERSION, msg: &Will { seq: 0, t_us: 0, state: RobotState::Offline } }).expect("the will serializes")
}

/// Whether the payload's first key is `"v"` (whitespace allowed around the tokens).
fn version_first(payload: &[u8]) -> bool {
    let mut rest = payload.iter().copied().filter(|b| !b.is_ascii_whitespace());
    rest.next() == Some(b'{') && rest.next() == Some(b'"') && rest.next() == Some(b'v') && rest.next() == Some(b'"') && rest.next() == Some(b':')
}

/// A message that travels over the link.
pub trait WireMessage: Serialize + DeserializeOwned {
    /// Checks the values once parsed (finite numbers, ranges).
    fn check(&self) -> Result<(), Rejected>;

    /// The JSON payload, `{"v": 1, ...}`.
    fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(&Out { v: SCHEMA_VERSION, msg: self }).expect("messages always serialize")
    }

    /// Parses and checks a payload.
    fn decode(payload: &[u8]) -> Result<Self, Rejected> {
        if payload.len() > MAX_PAYLOAD_BYTES {
            return Err(reject(RejectKind::TooLarge, format!("{} bytes, limit {MAX_PAYLOAD_BYTES}", payload.len())));
        }
        // serde_json skips an unknown field's string without checking its UTF-8 or its escapes (a
        // lone surrogate `\ud800` is no character): check the bytes, then parse every string.
        std::str::from_utf8(payload).map_err(|e| reject(RejectKind::Malformed, format!("not UTF-8: {e}")))?;
        let all: serde_json::Value = serde_json::from_slice(payload).map_err(|e| reject(RejectKind::Malformed, e.to_string()))?;
        let header = Header::deserialize(all).map_err(|e| reject(RejectKind::Malformed, e.to_string()))?;
        match header.v {
            Some(serde_json::Value::Number(n)) if n.as_u64() == Some(u64::from(SCHEMA_VERSION)) => {}
            other => {
                return Err(reject(RejectKind::WrongVersion, format!("schema version {other:?}, this build speaks {SCHEMA_VERSION}")));
            }
        }
        if !version_first(payload) {
            return Err(reject(RejectKind::Malformed, "`v` must be the first field"));
        }
        for (name, value) in [("seq", &header.seq), ("t_us", &header.t_us), ("epoch", &header.epoch)] {
            if let Some(serde_json::Value::Number(n)) = value
                && n.as_u64().is_some_and(|n| n > MAX_COUNTER)
            {
                return Err(reject(RejectKind::OutOfRange, format!("{name} {n} is over {MAX_COUNTER}")));
            }
        }
        let msg: Self = serde_json::from_slice(payload).map_err(|e| {
            let text = e.to_string();
            // serde reports a wrong-sized array as "invalid length N, expected ...".
            let kind = if text.contains("invalid length") {
                RejectKind::WrongLength
            } else {
                RejectKind::Malformed
            };
            reject(kind, text)
        })?;
        msg.check()?;
        Ok(msg)
    }
}

fn all_finite(name: &str, xs: &[f32]) -> Result<(), Rejected> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(reject(RejectKind::NonFinite, format!("{name}[{i}] is {}", xs[i]))),
        None => Ok(()),
    }
}

impl ServoCommand {
    /// The robot's checks of the targets (finite, in [-1, 1]); on the wire a command is an
    /// [`EpochCommand`].
    pub fn check(&self) -> Result<(), Rejected> {
        all_finite("targets", &self.targets)?;
        if let Some(i) = self.targets.iter().position(|u| u.abs() > 1.0) {
            return Err(reject(RejectKind::OutOfRange, format!("targets[{i}] = {} is outside [-1, 1]", self.targets[i])));
        }
        Ok(())
    }
}

/// An epoch is 1..=2^53 − 1 (the upper bound is checked with the counters).
fn check_epoch(epoch: u64) -> Result<(), Rejected> {
    if epoch == 0 { Err(reject(RejectKind::OutOfRange, "epoch 0: an epoch is 1..=2^53 - 1")) } else { Ok(()) }
}

impl WireMessage for EpochCommand {
    fn check(&self) -> Result<(), Rejected> {
        check_epoch(self.epoch)?;
        self.command.check()
    }
}

impl WireMessage for Telemetry {
    fn check(&self) -> Result<(), Rejected> {
        all_finite("positions", &self.positions)?;
        all_finite("current_a", &self.current_a)?;
        if let Some(imu) = &self.imu {
            all_finite("imu.quat_wxyz", &imu.quat_wxyz)?;
            all_finite("imu.gyro_rad_s", &imu.gyro_rad_s)?;
        }
        if let Some(d) = self.range.and_then(|r| r.distance_m) {
            all_finite("range.distance_m", &[d])?;
        }
        Ok(())
    }
}

impl WireMessage for MocapPose {
    fn check(&self) -> Result<(), Rejected> {
        all_finite("position_m", &self.position_m)?;
        all_finite("quat_wxyz", &self.quat_wxyz)?;
        let norm = self.quat_wxyz.iter().map(|x| x * x).sum::<f32>().sqrt();
        if (norm - 1.0).abs() > 0.01 {
            return Err(reject(RejectKind::OutOfRange, format!("quat_wxyz has norm {norm}, expected 1")));
        }
        Ok(())
    }
}

impl WireMessage for Intervention {
    fn check(&self) -> Result<(), Rejected> {
        all_finite("position_m", &self.position_m)?;
        all_finite("placed_at_m", &self.placed_at_m)
    }
}

impl WireMessage for EStop {
    fn check(&self) -> Result<(), Rejected> {
        self.epoch.map_or(Ok(()), check_epoch)
    }
}

impl WireMessage for Status {
    fn check(&self) -> Result<(), Rejected> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command() -> EpochCommand {
        EpochCommand { epoch: 7, command: ServoCommand { seq: 42, t_us: 1_000_000, targets: [0.0, 0.5, -0.5, 1.0, -1.0, 0.25, 0.0, 0.1] } }
    }

    #[test]
    fn round_trips_and_fits_an_esp32_buffer() {
        let bytes = command().encode();
        assert!(bytes.len() < 200, "{} bytes", bytes.len());
        assert!(bytes.starts_with(br#"{"v":2,"epoch":7,"seq":42,"#), "{}", String::from_utf8_lossy(&bytes));
        assert_eq!(EpochCommand::decode(&bytes).unwrap(), command());
    }

    #[test]
    fn each_bad_payload_is_refused_with_its_kind() {
        let cases: [(&[u8], RejectKind); 20] = [
            (b"{not json", RejectKind::Malformed),
            (b"", RejectKind::Malformed),
            (b"\x00\xff\x13\x37 binary", RejectKind::Malformed),
            // Invalid UTF-8 inside a field nobody reads.
            (b"{\"v\":2,\"epoch\":1,\"seq\":1,\"t_us\":0,\"targets\":[0,0,0,0,0,0,0,0],\"x\":\"\xc3\x28\"}", RejectKind::Malformed),
            (br#"{"seq":1,"v":2,"epoch":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::Malformed),
            (br#"{"v":2,"epoch":1,"seq":18446744073709551615,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::OutOfRange),
            (br#"{"v":2,"epoch":1,"seq":9007199254740992,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::OutOfRange),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":18446744073709551615,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::OutOfRange),
            (br#"{"v":1,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::WrongVersion),
            (br#"{"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::WrongVersion),
            (br#"{"v":"2","seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::WrongVersion),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0]}"#, RejectKind::WrongLength),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0,0]}"#, RejectKind::WrongLength),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,NaN,0,0,0,0]}"#, RejectKind::Malformed),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,1e39,0,0,0,0]}"#, RejectKind::NonFinite),
            (br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,1.5,0,0,0,0]}"#, RejectKind::OutOfRange),
            // The epoch: required, 1..=2^53 - 1.
            (br#"{"v":2,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::Malformed),
            (br#"{"v":2,"epoch":0,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::OutOfRange),
            (br#"{"v":2,"epoch":9007199254740992,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::OutOfRange),
            (br#"{"v":2,"epoch":"1","seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0]}"#, RejectKind::Malformed),
        ];
        for (payload, kind) in cases {
            let err = EpochCommand::decode(payload).unwrap_err();
            assert_eq!(err.kind, kind, "{}: {err}", String::from_utf8_lossy(payload));
        }
        let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
        assert_eq!(EpochCommand::decode(&big).unwrap_err().kind, RejectKind::TooLarge);
        // The largest counter is fine, and so is whitespace before `v`.
        assert!(EpochCommand::decode(br#" { "v" : 2,"epoch":9007199254740991,"seq":9007199254740991,"t_us":9007199254740991,"targets":[0,0,0,0,0,0,0,0]}"#).is_ok());
    }

    #[test]
    fn a_lone_surrogate_escape_is_malformed_even_in_a_field_nobody_reads() {
        let with = |x: &str| format!(r#"{{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"x":"{x}"}}"#);
        for lone in [r"\ud800", r"\udc00", r"a\ud800b", r"\ud800\u0041", r"\udbff"] {
            let err = EpochCommand::decode(with(lone).as_bytes()).unwrap_err();
            assert_eq!(err.kind, RejectKind::Malformed, "{lone}: {err}");
        }
        // In a key too.
        assert_eq!(EpochCommand::decode(br#"{"v":2,"epoch":1,"seq":1,"t_us":0,"targets":[0,0,0,0,0,0,0,0],"\ud800":1}"#).unwrap_err().kind, RejectKind::Malformed);
        // A proper pair (U+1F600) and an escaped backslash before `ud800` are text.
        for fine in [r"\ud83d\ude00", r"\\ud800", "\u{1F600}"] {
            assert!(EpochCommand::decode(with(fine).as_bytes()).is_ok(), "{fine}");
        }
    }

    #[test]
    fn e_stops_need_no_epoch_but_a_given_one_is_checked() {
        let engage = EStop::decode(br#"{"v":2,"seq":1,"t_us":0,"engaged":true}"#).unwrap();
        assert_eq!((engage.epoch, engage.engaged), (None, true));
        let release = EStop { epoch: Some(5), seq: 2, t_us: 3, engaged: false };
        assert_eq!(release.encode(), br#"{"v":2,"epoch":5,"seq":2,"t_us":3,"engaged":false}"#);
        assert_eq!(EStop::decode(&release.encode()).unwrap(), release);
        for bad in [&br#"{"v":2,"epoch":0,"seq":1,"t_us":0,"engaged":true}"#[..], br#"{"v":2,"epoch":9007199254740992,"seq":1,"t_us":0,"engaged":true}"#] {
            assert_eq!(EStop::decode(bad).unwrap_err().kind, RejectKind::OutOfRange);
        }
    }

    #[test]
    fn the_last_will_is_the_documented_payload() {
        assert_eq!(last_will(), br#"{"v":2,"seq":0,"t_us":0,"state":"offline"}"#);
        let will = Status::decode(&last_will()).unwrap();
        assert_eq!(will, Status { state: RobotState::Offline, ..Status::default() });
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_never_yield_an_out_of_range_target() {
        // A deterministic mutation fuzz: random byte edits of valid payloads, and random bytes.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let valid = command().encode();
        let mut accepted = 0;
        for round in 0..50_000 {
            let mut payload = if round % 4 == 0 {
                (0..(next() % 300)).map(|_| next() as u8).collect::<Vec<u8>>()
            } else {
                valid.clone()
            };
            for _ in 0..(1 + next() % 4) {
                if payload.is_empty() {
                    break;
                }
                let i = (next() as usize) % payload.len();
                match next() % 3 {
                    0 => payload[i] = next() as u8,
                    1 => {
                        payload.remove(i);
                    }
                    _ => payload.insert(i, b"0123456789.-e,[]{}\"NaInf"[(next() % 24) as usize]),
                }
            }
            if let Ok(cmd) = EpochCommand::decode(&payload) {
                accepted += 1;
                assert!(cmd.command.targets.iter().all(|u| u.is_finite() && u.abs() <= 1.0), "{cmd:?}");
            }
        }
        // Some single-digit edits stay valid: the fuzz reaches the checks, not only the parser.
        assert!(accepted > 100, "only {accepted} mutated payloads parsed");
    }
}
