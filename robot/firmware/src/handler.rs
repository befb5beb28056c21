//! The firmware's message handler: what arrives on the robot's topics goes to quaid-core (every
//! rule of robot/PROTOCOL.md), and what the core decides becomes servo pulse widths, telemetry
//! and status. No hardware, no clock and no network here: the tasks in `main.rs` and `link.rs`
//! call it with the hardware timer's time, and tests/tests/firmware.rs compiles this very file
//! on the host to feed it the command stream it feeds the twin.

use quaid_core::encode::BufferTooSmall;
use quaid_core::{Command, Config, Device, Drive, NUM_SERVOS, Refusal, Servo};

/// What a message did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Handled {
    /// A command the servos now follow.
    Command(Command),
    /// An e-stop applied (engaged or released).
    Estop(bool),
    /// Refused and counted (the core says why).
    Refused(Refusal),
    /// Not one of this robot's input topics.
    Ignored,
}

/// What the PWM driver must output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    /// One pulse width per servo, microseconds, 50 Hz.
    Pulses([u16; NUM_SERVOS]),
    /// All pulses off (limp).
    Off,
}

/// The robot's input topics: `quaid/{id}/cmd` and `quaid/{id}/estop`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Input {
    Cmd,
    Estop,
}

pub struct Handler {
    robot: &'static str,
    device: Device,
    servos: [Servo; NUM_SERVOS],
    /// The last command applied: its `seq` and when it arrived (the robot's clock, µs).
    arrived: Option<(u64, u64)>,
    /// The wait of command `seq` for the PWM frame that carried it, µs (none: unknown).
    frame_wait: Option<(u64, Option<f32>)>,
    /// Writes that finished too close to their frame to know whether it carried them.
    pub late_writes: u32,
}

impl Handler {
    /// A robot `robot` (its id) just booted, with the build's settings and calibration.
    pub fn new(robot: &'static str, config: Config, servos: [Servo; NUM_SERVOS]) -> Self {
        Handler { robot, device: Device::new(config), servos, arrived: None, frame_wait: None, late_writes: 0 }
    }

    fn input(&self, topic: &str) -> Option<Input> {
        let rest = topic.strip_prefix("quaid/")?.strip_prefix(self.robot)?;
        match rest {
            "/cmd" => Some(Input::Cmd),
            "/estop" => Some(Input::Estop),
            _ => None,
        }
    }

    /// A message arrived at `now_us` (the robot's clock).
    pub fn on_message(&mut self, topic: &str, payload: &[u8], now_us: u64) -> Handled {
        match self.input(topic) {
            Some(Input::Cmd) => match self.device.command(payload, now_us) {
                Ok(c) => {
                    self.arrived = Some((c.seq, now_us));
                    Handled::Command(c)
                }
                Err(r) => Handled::Refused(r),
            },
            Some(Input::Estop) => match self.device.estop(payload) {
                Ok(engaged) => Handled::Estop(engaged),
                Err(r) => Handled::Refused(r),
            },
            None => Handled::Ignored,
        }
    }

    /// Whether this refusal is the first of its kind (log it; later ones are only counted).
    pub fn first_of_its_kind(&self, r: &Refusal) -> bool {
        self.device.first_of_its_kind(r)
    }

    /// Runs the watchdog; `true`: it tripped now (publish the status at once).
    pub fn poll(&mut self, now_us: u64) -> bool {
        self.device.poll(now_us)
    }

    /// The targets the servos follow (or, limp, last followed): the last applied command's, or
    /// the standing pose (u = 0) before the first.
    pub fn targets(&self) -> [f32; NUM_SERVOS] {
        self.device.last_targets().unwrap_or([0.0; NUM_SERVOS])
    }

    /// The joint angles the servos are driven to (the twin's angles for the same targets).
    pub fn angles(&self) -> [f32; NUM_SERVOS] {
        let t = self.targets();
        core::array::from_fn(|i| self.servos[i].joint.angle(t[i]))
    }

    /// What the PWM driver outputs now.
    pub fn output(&self) -> Output {
        match self.device.drive() {
            Drive::Limp => Output::Off,
            Drive::Stand => Output::Pulses(core::array::from_fn(|i| self.servos[i].pulse_us(0.0))),
            Drive::Targets(t) => Output::Pulses(core::array::from_fn(|i| self.servos[i].pulse_us(t[i]))),
        }
    }

    /// The servos were written (or already had these pulses) at `done_us`, for the frame that
    /// begins at `frame_us` (none: the frames are not seen, `frames::Frames::slot`): the wait
    /// of the command they follow, if they follow one and its wait is not known yet, for
    /// telemetry's `frame_wait_us`. Returns whether this write was late (counted in
    /// `late_writes`).
    pub fn carried(&mut self, frame_us: Option<u64>, done_us: u64) -> bool {
        let Some((seq, arrived_us)) = self.arrived else { return false };
        let known = self.frame_wait.is_some_and(|(s, _)| s == seq);
        if known || !matches!(self.device.drive(), Drive::Targets(_)) || seq != self.device.last_cmd_seq() {
            return false;
        }
        let late = frame_us.is_some_and(|f| done_us + crate::frames::LATE_MARGIN_US > f);
        self.late_writes += u32::from(late);
        let wait = frame_us.filter(|_| !late).map(|f| f.saturating_sub(arrived_us) as f32);
        self.frame_wait = Some((seq, wait));
        late
    }

    /// Whether the status is due at `now_us`.
    pub fn status_due(&self, now_us: u64) -> bool {
        self.device.status_due(now_us)
    }

    /// The next status payload (taken at `now_us`; `queue_dropped`: messages the input queue
    /// dropped unread).
    pub fn status<'b>(&mut self, now_us: u64, queue_dropped: u64, buf: &'b mut [u8]) -> Result<&'b [u8], BufferTooSmall> {
        self.device.next_status(now_us, queue_dropped).encode(buf)
    }

    /// A clean shutdown: the next status says `offline`.
    pub fn shut_down(&mut self) {
        self.device.shut_down();
    }

    /// The next telemetry payload. The robot measures one current, the servos' shared supply:
    /// each servo's entry is an eighth of it. Its hobby servos have no position feedback:
    /// `positions` are the targets they are driven to (robot/firmware/README.md says so). The
    /// supply's voltage (`None`: not read) goes out as `supply_v`, and the last command's wait
    /// for its PWM frame ([`Handler::carried`]) as `frame_wait_us`.
    pub fn telemetry<'b>(&mut self, now_us: u64, supply_current_a: f32, supply_v: Option<f32>, buf: &'b mut [u8]) -> Result<&'b [u8], BufferTooSmall> {
        let per_servo = if supply_current_a.is_finite() { supply_current_a / NUM_SERVOS as f32 } else { 0.0 };
        let positions = self.targets();
        let mut telemetry = self.device.next_telemetry(now_us, positions, [per_servo; NUM_SERVOS], None, None);
        telemetry.supply_v = supply_v.filter(|v| v.is_finite());
        telemetry.frame_wait_us = self.frame_wait.and_then(|(seq, w)| w.filter(|_| seq == telemetry.last_cmd_seq));
        telemetry.encode(buf)
    }

    /// The core, for its counters.
    pub fn device(&self) -> &Device {
        &self.device
    }
}
