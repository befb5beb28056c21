//! Decoding and checking what arrives on `cmd` and `estop` (robot/PROTOCOL.md, "Payloads",
//! "Servo command", "E-stop", "Robot-side safety"): the trainer's codec's rules, kind for kind.

use core::fmt;

use crate::json::{self, Member};
use crate::number::Num;
use crate::{MAX_COUNTER, MAX_PAYLOAD_BYTES, NUM_SERVOS, SCHEMA_VERSION};

/// Why a payload was refused; each kind has its counter in the status (`rejected`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectKind {
    TooLarge,
    Malformed,
    WrongVersion,
    WrongLength,
    NonFinite,
    OutOfRange,
}

impl RejectKind {
    /// The counter's name in the status, as on the wire.
    pub fn name(self) -> &'static str {
        match self {
            RejectKind::TooLarge => "too_large",
            RejectKind::Malformed => "malformed",
            RejectKind::WrongVersion => "wrong_version",
            RejectKind::WrongLength => "wrong_length",
            RejectKind::NonFinite => "non_finite",
            RejectKind::OutOfRange => "out_of_range",
        }
    }
}

/// What exactly was wrong (for the log line; the kind is what is counted).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Detail {
    TooLarge { bytes: usize },
    NotUtf8 { at: usize },
    Syntax(json::SyntaxError),
    NotAnObject,
    /// `v` absent or not the integer 2.
    Version,
    VersionNotFirst,
    CounterOver { field: &'static str },
    Missing { field: &'static str },
    Type { field: &'static str, expected: &'static str },
    Duplicate { field: &'static str },
    Length { field: &'static str, len: usize },
    NotFinite { field: &'static str, index: usize, value: f32 },
    OutsideRange { field: &'static str, index: usize, value: f32 },
    EpochZero,
}

/// A refused payload.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejected {
    pub kind: RejectKind,
    pub detail: Detail,
}

impl fmt::Display for Rejected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // The kind as the trainer's codec writes it (`TooLarge: …`): the twin's log reads the same.
        write!(f, "{:?}: ", self.kind)?;
        match self.detail {
            Detail::TooLarge { bytes } => write!(f, "{bytes} bytes, limit {MAX_PAYLOAD_BYTES}"),
            Detail::NotUtf8 { at } => write!(f, "not UTF-8 at byte {at}"),
            Detail::Syntax(e) => write!(f, "not JSON: {} at byte {}", e.what, e.at),
            Detail::NotAnObject => write!(f, "not a JSON object"),
            Detail::Version => write!(f, "`v` is not {SCHEMA_VERSION}, the schema version this build speaks"),
            Detail::VersionNotFirst => write!(f, "`v` must be the first field"),
            Detail::CounterOver { field } => write!(f, "{field} is over {MAX_COUNTER}"),
            Detail::Missing { field } => write!(f, "missing field `{field}`"),
            Detail::Type { field, expected } => write!(f, "`{field}` must be {expected}"),
            Detail::Duplicate { field } => write!(f, "duplicate field `{field}`"),
            Detail::Length { field, len } => write!(f, "`{field}` has {len} entries, expected one per servo ({NUM_SERVOS})"),
            Detail::NotFinite { field, index, value } => write!(f, "{field}[{index}] is {value}"),
            Detail::OutsideRange { field, index, value } => write!(f, "{field}[{index}] = {value} is outside [-1, 1]"),
            Detail::EpochZero => write!(f, "epoch 0: an epoch is 1..=2^53 - 1"),
        }
    }
}

fn reject<T>(kind: RejectKind, detail: Detail) -> Result<T, Rejected> {
    Err(Rejected { kind, detail })
}

fn malformed<T>(detail: Detail) -> Result<T, Rejected> {
    reject(RejectKind::Malformed, detail)
}

/// A servo command as it arrives on `cmd`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub epoch: u64,
    pub seq: u64,
    pub t_us: u64,
    pub targets: [f32; NUM_SERVOS],
}

/// An e-stop as it arrives on `estop` (an engage may come without an epoch).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EStop {
    pub epoch: Option<u64>,
    pub seq: u64,
    pub t_us: u64,
    pub engaged: bool,
}

const FIELDS: [&str; 6] = ["v", "epoch", "seq", "t_us", "targets", "engaged"];
const V: usize = 0;
const EPOCH: usize = 1;
const SEQ: usize = 2;
const T_US: usize = 3;
const TARGETS: usize = 4;
const ENGAGED: usize = 5;

/// Where a known field occurs: its first value (with its member index), the index of a second
/// occurrence (a duplicate) and its last value (what a map keeps).
#[derive(Clone, Copy, Default)]
struct Slot<'a> {
    first: Option<(usize, &'a [u8])>,
    second: Option<usize>,
    last: Option<&'a [u8]>,
}

/// The checks every payload goes through before its type's: size, UTF-8, JSON, `v` (= 2 and
/// first), counters within 2^53 − 1. Returns where each known field is.
fn header(payload: &[u8]) -> Result<[Slot<'_>; 6], Rejected> {
    if payload.len() > MAX_PAYLOAD_BYTES {
        return reject(RejectKind::TooLarge, Detail::TooLarge { bytes: payload.len() });
    }
    if let Err(e) = core::str::from_utf8(payload) {
        return malformed(Detail::NotUtf8 { at: e.valid_up_to() });
    }
    json::check(payload).or_else(|e| malformed(Detail::Syntax(e)))?;
    let mut slots = [Slot::default(); 6];
    let Some(members) = json::members(payload) else {
        // serde_json reads a 4-element array as the header struct (`v`, `seq`, `t_us`, `epoch`
        // by position): its first element is then the version. Anything else is malformed.
        let mut n = 0;
        let mut first_is_version = false;
        if let Some(items) = json::elements(payload.trim_ascii_start()) {
            for (i, item) in items.enumerate() {
                n += 1;
                first_is_version |= i == 0 && json::as_number(item) == Some(Num::U64(u64::from(SCHEMA_VERSION)));
            }
        }
        return if n == 4 && !first_is_version { reject(RejectKind::WrongVersion, Detail::Version) } else { malformed(Detail::NotAnObject) };
    };
    for (index, m) in members.enumerate() {
        let m: Member<'_> = m;
        if let Some(k) = FIELDS.iter().position(|f| m.key_is(f)) {
            let s = &mut slots[k];
            match s.first {
                None => s.first = Some((index, m.value)),
                Some(_) if s.second.is_none() => s.second = Some(index),
                Some(_) => {}
            }
            s.last = Some(m.value);
        }
    }
    if slots[V].last.and_then(json::as_number) != Some(Num::U64(u64::from(SCHEMA_VERSION))) {
        return reject(RejectKind::WrongVersion, Detail::Version);
    }
    let mut head = payload.iter().copied().filter(|b| !b.is_ascii_whitespace());
    if !head.by_ref().take(5).eq(*b"{\"v\":") {
        return malformed(Detail::VersionNotFirst);
    }
    for k in [SEQ, T_US, EPOCH] {
        if let Some(Num::U64(n)) = slots[k].last.and_then(json::as_number)
            && n > MAX_COUNTER
        {
            return reject(RejectKind::OutOfRange, Detail::CounterOver { field: FIELDS[k] });
        }
    }
    Ok(slots)
}

fn as_u64(field: &'static str, v: &[u8]) -> Result<u64, Rejected> {
    match json::as_number(v) {
        Some(Num::U64(n)) => Ok(n),
        _ => malformed(Detail::Type { field, expected: "an unsigned integer" }),
    }
}

fn as_targets(v: &[u8]) -> Result<[f32; NUM_SERVOS], Rejected> {
    let field = FIELDS[TARGETS];
    let Some(items) = json::elements(v) else { return malformed(Detail::Type { field, expected: "an array of numbers" }) };
    let mut targets = [0.0f32; NUM_SERVOS];
    let mut len = 0;
    for item in items {
        let Some(n) = json::as_number(item) else { return malformed(Detail::Type { field, expected: "an array of numbers" }) };
        if let Some(t) = targets.get_mut(len) {
            *t = n.as_f32();
        }
        len += 1;
    }
    if len != NUM_SERVOS {
        return reject(RejectKind::WrongLength, Detail::Length { field, len });
    }
    Ok(targets)
}

/// Reads `fields` in document order, as serde reads a struct: the first bad value or the second
/// occurrence of a field (a duplicate) is the error.
fn in_order<'a>(slots: &[Slot<'a>; 6], fields: &[usize], mut read: impl FnMut(usize, &'a [u8]) -> Result<(), Rejected>) -> Result<(), Rejected> {
    let mut events: [(usize, usize, bool); 8] = [(usize::MAX, 0, false); 8];
    for (n, &k) in fields.iter().enumerate() {
        if let Some((i, _)) = slots[k].first {
            events[2 * n] = (i, k, false);
        }
        if let Some(i) = slots[k].second {
            events[2 * n + 1] = (i, k, true);
        }
    }
    events.sort_unstable_by_key(|e| e.0);
    for (i, k, duplicate) in events {
        if i == usize::MAX {
            break;
        }
        if duplicate {
            return malformed(Detail::Duplicate { field: FIELDS[k] });
        }
        read(k, slots[k].first.map_or(&[][..], |(_, v)| v))?;
    }
    Ok(())
}

fn required<T>(k: usize, v: Option<T>) -> Result<T, Rejected> {
    v.map_or_else(|| malformed(Detail::Missing { field: FIELDS[k] }), Ok)
}

/// Decodes and checks a servo command: refused whole if anything is wrong.
pub fn command(payload: &[u8]) -> Result<Command, Rejected> {
    let slots = header(payload)?;
    // On the trainer's side the command is `epoch` with the rest flattened: `epoch` is read
    // first, then `seq`, `t_us` and `targets` in document order.
    let mut epoch = None;
    in_order(&slots, &[EPOCH], |_, v| {
        epoch = Some(as_u64("epoch", v)?);
        Ok(())
    })?;
    let epoch = required(EPOCH, epoch)?;
    let (mut seq, mut t_us, mut targets) = (None, None, None);
    in_order(&slots, &[SEQ, T_US, TARGETS], |k, v| {
        match k {
            SEQ => seq = Some(as_u64("seq", v)?),
            T_US => t_us = Some(as_u64("t_us", v)?),
            _ => targets = Some(as_targets(v)?),
        }
        Ok(())
    })?;
    let cmd = Command { epoch, seq: required(SEQ, seq)?, t_us: required(T_US, t_us)?, targets: required(TARGETS, targets)? };
    if cmd.epoch == 0 {
        return reject(RejectKind::OutOfRange, Detail::EpochZero);
    }
    let field = FIELDS[TARGETS];
    if let Some((index, &value)) = cmd.targets.iter().enumerate().find(|(_, u)| !u.is_finite()) {
        return reject(RejectKind::NonFinite, Detail::NotFinite { field, index, value });
    }
    if let Some((index, &value)) = cmd.targets.iter().enumerate().find(|(_, u)| u.abs() > 1.0) {
        return reject(RejectKind::OutOfRange, Detail::OutsideRange { field, index, value });
    }
    Ok(cmd)
}

/// Decodes and checks an e-stop.
pub fn estop(payload: &[u8]) -> Result<EStop, Rejected> {
    let slots = header(payload)?;
    let (mut epoch, mut seq, mut t_us, mut engaged) = (None, None, None, None);
    in_order(&slots, &[EPOCH, SEQ, T_US, ENGAGED], |k, v| {
        match k {
            EPOCH if v == b"null" => epoch = Some(None),
            EPOCH => epoch = Some(Some(as_u64("epoch", v)?)),
            SEQ => seq = Some(as_u64("seq", v)?),
            T_US => t_us = Some(as_u64("t_us", v)?),
            _ => {
                engaged = Some(match v {
                    b"true" => true,
                    b"false" => false,
                    _ => return malformed(Detail::Type { field: "engaged", expected: "true or false" }),
                })
            }
        }
        Ok(())
    })?;
    let e = EStop { epoch: epoch.flatten(), seq: required(SEQ, seq)?, t_us: required(T_US, t_us)?, engaged: required(ENGAGED, engaged)? };
    if e.epoch == Some(0) {
        return reject(RejectKind::OutOfRange, Detail::EpochZero);
    }
    Ok(e)
}
