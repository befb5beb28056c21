//! The robot's behaviour (robot/PROTOCOL.md, "Servo command", "Streams", "E-stop", "Status",
//! "Robot-side safety"): what to apply, what to refuse and count, the e-stop latch, the command
//! watchdog (hold, then limp), staleness and when to publish the status. Time is an argument
//! (the robot's clock, microseconds since boot): the twin drives it with its own clock, the
//! firmware with its hardware timer.

use crate::decode::{self, Command, RejectKind, Rejected};
use crate::encode::{RobotState, Status, Telemetry, WatchdogState};
use crate::streams::{StreamRefusal, Streams};
use crate::{Imu, NUM_SERVOS, Range};

/// What the servos do when commands stop (watchdog) or while the e-stop is engaged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafeMode {
    /// Keep holding the last targets.
    Hold,
    /// Servo pulses off.
    Limp,
}

/// The robot's `[device]` settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// No applied command for this long trips the watchdog, milliseconds (default 250).
    pub watchdog_ms: u32,
    pub watchdog: SafeMode,
    pub estop: SafeMode,
    /// A command later than the quickest one of its stream by more than this is stale (100).
    pub stale_ms: u32,
    /// The status goes out at least this often, milliseconds (1000).
    pub status_period_ms: u32,
    /// The twin in lockstep: its clock stands still between commands, so staleness is not
    /// checked and a limp watchdog is reported but leaves the servos alone (PROTOCOL.md).
    pub lockstep: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config { watchdog_ms: 250, watchdog: SafeMode::Hold, estop: SafeMode::Limp, stale_ms: 100, status_period_ms: 1000, lockstep: false }
    }
}

/// A changed status goes out at most this often (PROTOCOL.md, "Status"), microseconds.
pub const STATUS_MIN_INTERVAL_US: u64 = 20_000;

/// Why a message was not applied. Each is counted in the status.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Refusal {
    /// The codec refused it (`rejected.*`).
    Rejected(Rejected),
    /// A command while the e-stop is engaged (`commands.estopped`).
    Estopped,
    /// Of another stream (`commands.wrong_epoch`).
    WrongEpoch,
    /// Duplicated, reordered or too far ahead (`commands.out_of_order`).
    OutOfOrder,
    /// Late behind a stall (`commands.stale`).
    Stale,
    /// An e-stop release not allowed by the stream rules (`commands.releases_refused`).
    ReleaseRefused,
}

impl Refusal {
    /// The status counter it is counted in, as on the wire.
    pub fn counter(&self) -> &'static str {
        match self {
            Refusal::Rejected(r) => r.kind.name(),
            Refusal::Estopped => "estopped",
            Refusal::WrongEpoch => "wrong_epoch",
            Refusal::OutOfOrder => "out_of_order",
            Refusal::Stale => "stale",
            Refusal::ReleaseRefused => "releases_refused",
        }
    }
}

/// What the servos should do now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// Never commanded since boot: keep the standing pose (u = 0 everywhere).
    Stand,
    /// Drive to (or hold) these targets.
    Targets([f32; NUM_SERVOS]),
    /// Pulses off.
    Limp,
}

/// The robot's side of the protocol, without I/O.
#[derive(Clone, Debug)]
pub struct Device {
    cfg: Config,
    streams: Streams,
    estop: bool,
    status: Status,
    dirty: bool,
    last_status_us: Option<u64>,
    /// When the last command was applied: arms the watchdog.
    last_command_us: Option<u64>,
    /// Smallest (arrival − t_us) of this stream: the clock offset plus the quickest delivery.
    min_delay_us: Option<i64>,
    /// The epoch whose clock `min_delay_us` measures.
    delay_epoch: Option<u64>,
    targets: Option<[f32; NUM_SERVOS]>,
    /// `seq` of the last applied command (0 before the first): telemetry's acknowledgement.
    last_applied_seq: u64,
    telemetry_seq: u64,
}

impl Device {
    /// A robot just booted: online, never commanded, no stream bound.
    pub fn new(cfg: Config) -> Self {
        Device {
            cfg,
            streams: Streams::default(),
            estop: false,
            status: Status { state: RobotState::Online, ..Status::default() },
            dirty: true,
            last_status_us: None,
            last_command_us: None,
            min_delay_us: None,
            delay_epoch: None,
            targets: None,
            last_applied_seq: 0,
            telemetry_seq: 0,
        }
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The counters and states as they are (its `seq` and `t_us` are those of the last status
    /// taken with [`Device::next_status`]).
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// Whether this refusal is the first of its counter since boot (each kind is logged once;
    /// later ones are only counted).
    pub fn first_of_its_kind(&self, r: &Refusal) -> bool {
        let (rj, c) = (&self.status.rejected, &self.status.commands);
        1 == match r {
            Refusal::Rejected(r) => match r.kind {
                RejectKind::TooLarge => rj.too_large,
                RejectKind::Malformed => rj.malformed,
                RejectKind::WrongVersion => rj.wrong_version,
                RejectKind::WrongLength => rj.wrong_length,
                RejectKind::NonFinite => rj.non_finite,
                RejectKind::OutOfRange => rj.out_of_range,
            },
            Refusal::Estopped => c.estopped,
            Refusal::WrongEpoch => c.wrong_epoch,
            Refusal::OutOfOrder => c.out_of_order,
            Refusal::Stale => c.stale,
            Refusal::ReleaseRefused => c.releases_refused,
        }
    }

    fn count_rejected(&mut self, r: Rejected) -> Refusal {
        let c = &mut self.status.rejected;
        *match r.kind {
            RejectKind::TooLarge => &mut c.too_large,
            RejectKind::Malformed => &mut c.malformed,
            RejectKind::WrongVersion => &mut c.wrong_version,
            RejectKind::WrongLength => &mut c.wrong_length,
            RejectKind::NonFinite => &mut c.non_finite,
            RejectKind::OutOfRange => &mut c.out_of_range,
        } += 1;
        Refusal::Rejected(r)
    }

    /// A payload on `cmd`, arrived at `now_us`: the command to apply, or why not (counted).
    pub fn command(&mut self, payload: &[u8], now_us: u64) -> Result<Command, Refusal> {
        self.dirty = true;
        let cmd = decode::command(payload).map_err(|r| self.count_rejected(r))?;
        let c = &mut self.status.commands;
        if self.estop {
            c.estopped += 1;
            return Err(Refusal::Estopped);
        }
        match self.streams.admit(cmd.epoch, cmd.seq) {
            Ok(_) => {}
            Err(StreamRefusal::WrongEpoch) => {
                c.wrong_epoch += 1;
                return Err(Refusal::WrongEpoch);
            }
            Err(StreamRefusal::OutOfOrder) => {
                c.out_of_order += 1;
                return Err(Refusal::OutOfOrder);
            }
        }
        // A new trainer stream (bound by this command or by its release before it): its clock is
        // another one.
        if self.delay_epoch != Some(cmd.epoch) {
            self.delay_epoch = Some(cmd.epoch);
            self.min_delay_us = None;
        }
        // Staleness by `t_us` needs a clock that runs while commands are late.
        if !self.cfg.lockstep {
            let delay = now_us as i64 - cmd.t_us as i64;
            let min = *self.min_delay_us.get_or_insert(delay);
            if delay - min > i64::from(self.cfg.stale_ms) * 1000 {
                c.stale += 1;
                return Err(Refusal::Stale);
            }
            self.min_delay_us = Some(min.min(delay));
        }
        c.applied += 1;
        self.streams.applied(cmd.seq);
        self.last_command_us = Some(now_us);
        self.status.last_command_us = now_us;
        self.targets = Some(cmd.targets);
        self.last_applied_seq = cmd.seq;
        // The next applied command resumes from a tripped watchdog.
        self.status.watchdog = WatchdogState::Ok;
        Ok(cmd)
    }

    /// A payload on `estop`: `Ok(engaged)` when applied, or why not (counted).
    pub fn estop(&mut self, payload: &[u8]) -> Result<bool, Refusal> {
        self.dirty = true;
        let e = decode::estop(payload).map_err(|r| self.count_rejected(r))?;
        if !self.streams.estop(&e) {
            self.status.commands.releases_refused += 1;
            return Err(Refusal::ReleaseRefused);
        }
        self.estop = e.engaged;
        self.status.state = if e.engaged { RobotState::Estopped } else { RobotState::Online };
        Ok(e.engaged)
    }

    pub fn estopped(&self) -> bool {
        self.estop
    }

    /// When the watchdog trips if no command is applied before (armed by the first applied
    /// command since boot; `None` while tripped or never armed).
    pub fn watchdog_deadline_us(&self) -> Option<u64> {
        if self.status.watchdog != WatchdogState::Ok {
            return None;
        }
        self.last_command_us.map(|t| t.saturating_add(u64::from(self.cfg.watchdog_ms) * 1000))
    }

    /// Runs the watchdog at `now_us`; `true`: it tripped now (publish the status at once).
    pub fn poll(&mut self, now_us: u64) -> bool {
        if self.watchdog_deadline_us().is_none_or(|d| now_us < d) {
            return false;
        }
        self.status.watchdog = match self.cfg.watchdog {
            SafeMode::Hold => WatchdogState::Hold,
            SafeMode::Limp => WatchdogState::Limp,
        };
        self.status.commands.watchdog_trips += 1;
        self.status.watchdog_tripped_us = now_us;
        self.dirty = true;
        true
    }

    /// Whether the servo pulses are off: e-stopped with `estop = limp`, or a limp watchdog
    /// (not in lockstep, where it is only reported).
    pub fn limp(&self) -> bool {
        let watchdog_limp = self.status.watchdog == WatchdogState::Limp && !self.cfg.lockstep;
        (self.estop && self.cfg.estop == SafeMode::Limp) || watchdog_limp
    }

    /// What the servos should do now.
    pub fn drive(&self) -> Drive {
        if self.limp() {
            return Drive::Limp;
        }
        self.targets.map_or(Drive::Stand, Drive::Targets)
    }

    /// The last applied command's targets (`None` before the first).
    pub fn last_targets(&self) -> Option<[f32; NUM_SERVOS]> {
        self.targets
    }

    /// `seq` of the last applied command (0 before the first), as telemetry reports it.
    pub fn last_cmd_seq(&self) -> u64 {
        self.last_applied_seq
    }

    /// Whether the status is due at `now_us`: the first, a change (at most every 20 ms), and
    /// at least every `status_period_ms`. A watchdog trip and a clean stop force one.
    pub fn status_due(&self, now_us: u64) -> bool {
        self.last_status_us.is_none_or(|t| {
            let since = now_us.saturating_sub(t);
            (self.dirty && since >= STATUS_MIN_INTERVAL_US) || since >= u64::from(self.cfg.status_period_ms) * 1000
        })
    }

    /// The next status to publish, taken at `now_us` (its `seq` counts on); `queue_dropped`:
    /// the incoming messages the robot's input queue dropped unread so far.
    pub fn next_status(&mut self, now_us: u64, queue_dropped: u64) -> Status {
        self.status.seq += 1;
        self.status.t_us = now_us;
        self.status.commands.queue_dropped = queue_dropped;
        self.dirty = false;
        self.last_status_us = Some(now_us);
        self.status
    }

    /// A clean shutdown: the status says `offline` itself (publish it with `next_status`).
    pub fn shut_down(&mut self) {
        self.status.state = RobotState::Offline;
        self.dirty = true;
    }

    /// The next telemetry sample from what the robot measured (its `seq` counts from 1; it
    /// acknowledges the last applied command). Its `frame_wait_us` and `supply_v` are none: set
    /// them where the robot times its PWM frames and measures its supply (PROTOCOL.md, "Telemetry").
    pub fn next_telemetry(&mut self, now_us: u64, positions: [f32; NUM_SERVOS], current_a: [f32; NUM_SERVOS], imu: Option<Imu>, range: Option<Range>) -> Telemetry {
        self.telemetry_seq += 1;
        Telemetry { seq: self.telemetry_seq, t_us: now_us, positions, current_a, last_cmd_seq: self.last_cmd_seq(), frame_wait_us: None, supply_v: None, imu, range }
    }
}
