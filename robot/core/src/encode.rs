//! What the robot publishes: telemetry, its retained status and its last will (robot/PROTOCOL.md,
//! "Telemetry", "Status"), as the same JSON bytes as the trainer's codec (`quaid_robot::wire`)
//! writes for the same message: `v` first, fields in the same order, integers by `itoa` and
//! `f32`s by `zmij` (serde_json's own formatters: `2.5e+21`), non-finite numbers `null`.
//!
//! Why not serde-json-core's serializer: it formats floats with ryu (`2.5e21`), serde_json
//! with zmij, and the bytes must be the same (`tests/tests/core_parity.rs`). The messages have a
//! fixed shape, so a small writer into the caller's buffer does it.

use crate::{NUM_SERVOS, SCHEMA_VERSION};

/// The robot's state in its status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RobotState {
    Online,
    Estopped,
    /// The last will's.
    #[default]
    Offline,
}

/// What the command watchdog is doing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum WatchdogState {
    #[default]
    Ok,
    Hold,
    Limp,
}

/// Payloads refused on `cmd` and `estop`, per kind, since boot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RejectCounts {
    pub malformed: u64,
    pub wrong_version: u64,
    pub wrong_length: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    pub too_large: u64,
}

impl RejectCounts {
    /// All refusals, every kind.
    pub fn total(&self) -> u64 {
        self.malformed + self.wrong_version + self.wrong_length + self.non_finite + self.out_of_range + self.too_large
    }
}

/// What happened to the commands that parsed, and the e-stop releases refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CommandCounts {
    pub applied: u64,
    pub stale: u64,
    pub out_of_order: u64,
    pub wrong_epoch: u64,
    pub releases_refused: u64,
    pub estopped: u64,
    pub watchdog_trips: u64,
    pub queue_dropped: u64,
}

/// The robot's retained status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Status {
    pub seq: u64,
    pub t_us: u64,
    pub state: RobotState,
    pub watchdog: WatchdogState,
    pub rejected: RejectCounts,
    pub commands: CommandCounts,
    pub last_command_us: u64,
    pub watchdog_tripped_us: u64,
}

/// On-board IMU: orientation (w, x, y, z) body to world, angular rate in the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Imu {
    pub quat_wxyz: [f32; 4],
    pub gyro_rad_s: [f32; 3],
}

/// Forward range sensor: `None` when nothing is in range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub distance_m: Option<f32>,
}

/// One telemetry sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    pub seq: u64,
    pub t_us: u64,
    pub positions: [f32; NUM_SERVOS],
    pub current_a: [f32; NUM_SERVOS],
    pub last_cmd_seq: u64,
    /// How long that command waited for the PWM frame that carried it, µs (PROTOCOL.md).
    pub frame_wait_us: Option<f32>,
    /// The servos' supply voltage, volts (PROTOCOL.md).
    pub supply_v: Option<f32>,
    pub imu: Option<Imu>,
    pub range: Option<Range>,
}

/// The robot's last will on `status`: exactly these bytes (PROTOCOL.md, "Status").
pub const LAST_WILL: &[u8] = br#"{"v":2,"seq":0,"t_us":0,"state":"offline"}"#;

/// Largest status or telemetry payload this encoder writes (its worst case, every counter at
/// 2^64 − 1 and every number the longest `f32`, is under it; tested).
pub const MAX_ENCODED_BYTES: usize = 1024;

/// The buffer given was too small for the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferTooSmall;

impl RobotState {
    /// The name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            RobotState::Online => "online",
            RobotState::Estopped => "estopped",
            RobotState::Offline => "offline",
        }
    }
}

impl WatchdogState {
    /// The name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            WatchdogState::Ok => "ok",
            WatchdogState::Hold => "hold",
            WatchdogState::Limp => "limp",
        }
    }
}

/// Appends JSON text to a buffer; any overflow is remembered and reported at the end.
struct Writer<'b> {
    buf: &'b mut [u8],
    len: usize,
    full: bool,
}

impl<'b> Writer<'b> {
    fn new(buf: &'b mut [u8]) -> Self {
        Writer { buf, len: 0, full: false }
    }

    fn raw(&mut self, s: &str) -> &mut Self {
        match self.buf.get_mut(self.len..self.len + s.len()) {
            Some(dst) => {
                dst.copy_from_slice(s.as_bytes());
                self.len += s.len();
            }
            None => self.full = true,
        }
        self
    }

    /// `"name":` (after a comma unless it opens the object).
    fn key(&mut self, name: &str) -> &mut Self {
        let first = self.len > 0 && self.buf[self.len - 1] == b'{';
        if !first {
            self.raw(",");
        }
        self.raw("\"").raw(name).raw("\":")
    }

    fn u64(&mut self, name: &str, n: u64) -> &mut Self {
        self.key(name).raw(itoa::Buffer::new().format(n))
    }

    fn str(&mut self, name: &str, s: &str) -> &mut Self {
        self.key(name).raw("\"").raw(s).raw("\"")
    }

    fn f32_value(&mut self, x: f32) -> &mut Self {
        if x.is_finite() { self.raw(zmij::Buffer::new().format_finite(x)) } else { self.raw("null") }
    }

    fn f32s(&mut self, name: &str, xs: &[f32]) -> &mut Self {
        self.key(name).raw("[");
        for (i, &x) in xs.iter().enumerate() {
            if i > 0 {
                self.raw(",");
            }
            self.f32_value(x);
        }
        self.raw("]")
    }

    fn finish(self) -> Result<&'b [u8], BufferTooSmall> {
        if self.full { Err(BufferTooSmall) } else { Ok(&self.buf[..self.len]) }
    }
}

fn header<'w, 'b>(w: &'w mut Writer<'b>, seq: u64, t_us: u64) -> &'w mut Writer<'b> {
    w.raw("{").u64("v", u64::from(SCHEMA_VERSION)).u64("seq", seq).u64("t_us", t_us)
}

impl Status {
    /// The status payload.
    pub fn encode<'b>(&self, buf: &'b mut [u8]) -> Result<&'b [u8], BufferTooSmall> {
        let (r, c) = (&self.rejected, &self.commands);
        let mut w = Writer::new(buf);
        header(&mut w, self.seq, self.t_us).str("state", self.state.name()).str("watchdog", self.watchdog.name());
        w.key("rejected").raw("{");
        w.u64("malformed", r.malformed).u64("wrong_version", r.wrong_version).u64("wrong_length", r.wrong_length);
        w.u64("non_finite", r.non_finite).u64("out_of_range", r.out_of_range).u64("too_large", r.too_large).raw("}");
        w.key("commands").raw("{");
        w.u64("applied", c.applied).u64("stale", c.stale).u64("out_of_order", c.out_of_order).u64("wrong_epoch", c.wrong_epoch);
        w.u64("releases_refused", c.releases_refused).u64("estopped", c.estopped).u64("watchdog_trips", c.watchdog_trips);
        w.u64("queue_dropped", c.queue_dropped).raw("}");
        w.u64("last_command_us", self.last_command_us).u64("watchdog_tripped_us", self.watchdog_tripped_us).raw("}");
        w.finish()
    }
}

impl Telemetry {
    /// The telemetry payload.
    pub fn encode<'b>(&self, buf: &'b mut [u8]) -> Result<&'b [u8], BufferTooSmall> {
        let mut w = Writer::new(buf);
        header(&mut w, self.seq, self.t_us).f32s("positions", &self.positions).f32s("current_a", &self.current_a);
        w.u64("last_cmd_seq", self.last_cmd_seq);
        match self.frame_wait_us {
            Some(us) => w.key("frame_wait_us").f32_value(us),
            None => w.key("frame_wait_us").raw("null"),
        };
        match self.supply_v {
            Some(v) => w.key("supply_v").f32_value(v),
            None => w.key("supply_v").raw("null"),
        };
        match &self.imu {
            Some(imu) => w.key("imu").raw("{").f32s("quat_wxyz", &imu.quat_wxyz).f32s("gyro_rad_s", &imu.gyro_rad_s).raw("}"),
            None => w.key("imu").raw("null"),
        };
        match &self.range {
            Some(Range { distance_m: Some(d) }) => w.key("range").raw("{").key("distance_m").f32_value(*d).raw("}"),
            Some(Range { distance_m: None }) => w.key("range").raw("{").key("distance_m").raw("null").raw("}"),
            None => w.key("range").raw("null"),
        };
        w.raw("}");
        w.finish()
    }
}

/// The last will as the encoder writes it (equal to [`LAST_WILL`]; tested).
pub fn last_will(buf: &mut [u8]) -> Result<&[u8], BufferTooSmall> {
    let mut w = Writer::new(buf);
    header(&mut w, 0, 0).str("state", RobotState::Offline.name()).raw("}");
    w.finish()
}

#[cfg(test)]
mod tests {
    //! Each test is named after the rule of PROTOCOL.md it checks.
    use super::*;

    #[test]
    fn status_the_last_will_is_exactly_the_documented_bytes() {
        let mut buf = [0u8; 64];
        assert_eq!(last_will(&mut buf).unwrap(), LAST_WILL);
    }

    #[test]
    fn status_has_v_first_and_every_counter_named_as_documented() {
        let s = Status { seq: 3, t_us: 5_000_000, state: RobotState::Online, ..Status::default() };
        let mut buf = [0u8; MAX_ENCODED_BYTES];
        let text = core::str::from_utf8(s.encode(&mut buf).unwrap()).unwrap();
        assert_eq!(
            text,
            r#"{"v":2,"seq":3,"t_us":5000000,"state":"online","watchdog":"ok","rejected":{"malformed":0,"wrong_version":0,"wrong_length":0,"non_finite":0,"out_of_range":0,"too_large":0},"commands":{"applied":0,"stale":0,"out_of_order":0,"wrong_epoch":0,"releases_refused":0,"estopped":0,"watchdog_trips":0,"queue_dropped":0},"last_command_us":0,"watchdog_tripped_us":0}"#
        );
    }

    #[test]
    fn payloads_the_largest_status_and_telemetry_fit_the_1024_byte_limit() {
        let c = u64::MAX;
        let s = Status {
            seq: c,
            t_us: c,
            state: RobotState::Estopped,
            watchdog: WatchdogState::Hold,
            rejected: RejectCounts { malformed: c, wrong_version: c, wrong_length: c, non_finite: c, out_of_range: c, too_large: c },
            commands: CommandCounts { applied: c, stale: c, out_of_order: c, wrong_epoch: c, releases_refused: c, estopped: c, watchdog_trips: c, queue_dropped: c },
            last_command_us: c,
            watchdog_tripped_us: c,
        };
        let mut buf = [0u8; MAX_ENCODED_BYTES];
        assert!(s.encode(&mut buf).unwrap().len() <= crate::MAX_PAYLOAD_BYTES);
        // The longest f32 text ryu writes: a negative subnormal with nine digits.
        let x = -1.1754942e-38f32;
        let t = Telemetry {
            seq: c,
            t_us: c,
            positions: [x; NUM_SERVOS],
            current_a: [x; NUM_SERVOS],
            last_cmd_seq: c,
            frame_wait_us: Some(x),
            supply_v: Some(x),
            imu: Some(Imu { quat_wxyz: [x; 4], gyro_rad_s: [x; 3] }),
            range: Some(Range { distance_m: Some(x) }),
        };
        assert!(t.encode(&mut buf).unwrap().len() <= crate::MAX_PAYLOAD_BYTES);
    }

    #[test]
    fn telemetry_writes_non_finite_numbers_as_null_and_absent_sensors_as_null() {
        let t = Telemetry {
            seq: 7,
            t_us: 350_000,
            positions: [0.01, -0.02, 0.0, 0.0, f32::NAN, 0.0, 0.0, 1.0],
            current_a: [0.21; NUM_SERVOS],
            last_cmd_seq: 42,
            frame_wait_us: None,
            supply_v: Some(6.012),
            imu: None,
            range: Some(Range { distance_m: None }),
        };
        let mut buf = [0u8; MAX_ENCODED_BYTES];
        let text = core::str::from_utf8(t.encode(&mut buf).unwrap()).unwrap();
        assert_eq!(
            text,
            r#"{"v":2,"seq":7,"t_us":350000,"positions":[0.01,-0.02,0.0,0.0,null,0.0,0.0,1.0],"current_a":[0.21,0.21,0.21,0.21,0.21,0.21,0.21,0.21],"last_cmd_seq":42,"frame_wait_us":null,"supply_v":6.012,"imu":null,"range":{"distance_m":null}}"#
        );
    }
}
