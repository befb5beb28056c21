//! The PCA9685's PWM frames on the robot's clock, and which frame carries a command to the
//! servos: the command's `frame_wait_us` in telemetry (robot/PROTOCOL.md), what `quaid fit`
//! replays each command with. No hardware here (tests/tests/firmware.rs runs it on the host).
//!
//! The PCA9685 runs its 50 Hz frames from its own oscillator, which the ESP32 cannot read: its
//! channel 15 marks each frame's start (on at count 0, a 1 ms pulse) into a GPIO, and the
//! firmware timestamps the rising edges ([`Frames::edge`]). Every channel's pulse starts at
//! count 0 and ends by [`WRITE_FROM_US`]. A write can change a pulse within the frame it lands
//! in (the datasheet's update examples, figs. 10 and 11 of rev. 3: new values act from the I²C
//! STOP on); one made after every pulse of a frame has ended and finished before the next frame
//! starts takes effect at that next frame, all eight servos alike — so the firmware writes only
//! there ([`Frames::slot`]), and a command's wait is the
//! next frame's start less its arrival: uniform over one frame from 2.5 ms, as the twin
//! draws it from 0 (its `servo_link.jitter_s`; the 2.5 ms go into the fitted latency).

/// The marker channel's pulse, PCA9685 counts (≈ 1 ms of the 4096 in a frame).
pub const MARKER_COUNTS: u16 = 205;

/// A frame's writes start this long after it begins, µs: after the longest servo pulse
/// (the D85MG's 2,320 µs, firmware.toml `[pulse] max_us`) has ended.
pub const WRITE_FROM_US: u64 = 2_500;

/// A write must start this long before the next frame, µs: the 16 channels in one I²C
/// transaction (66 bytes at 400 kHz ≈ 1.5 ms) with a margin for the interrupt's latency.
pub const WRITE_LEAD_US: u64 = 2_500;

/// A write that finished less than this before the frame it was meant for may have missed it,
/// µs: its command's wait is then unknown (telemetry says `null`).
pub const LATE_MARGIN_US: u64 = 200;

/// Without a marker edge for this many frames the frames are not seen (the marker is not wired,
/// or /OE is high: the robot limp): writes go out at once, waits unknown.
const STALE_FRAMES: f32 = 3.0;
/// Frames measured before the firmware times writes by them (the oscillator's ±few % would
/// put an unmeasured frame's end hundreds of µs off).
const MEASURED_FRAMES: u32 = 4;

/// The PWM frames as the marker's edges tell them.
#[derive(Clone, Debug)]
pub struct Frames {
    nominal_us: f32,
    period_us: f32,
    last_edge_us: Option<u64>,
    /// Frames measured so far (the first ten averaged alike, then a running average).
    measured: u32,
    /// Edges ignored: closer to the last one than half a frame, or not near a whole number of
    /// frames after it (noise on the wire).
    pub glitches: u32,
}

/// Where a write goes: when to start it, and when the frame it takes effect at begins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slot {
    pub write_at_us: u64,
    pub frame_us: u64,
}

impl Frames {
    /// Frames of `nominal_us` (the prescale's; the oscillator's own ±few % are measured).
    pub const fn new(nominal_us: f32) -> Self {
        Frames { nominal_us, period_us: nominal_us, last_edge_us: None, measured: 0, glitches: 0 }
    }

    /// The measured frame, µs.
    pub fn period_us(&self) -> f32 {
        self.period_us
    }

    /// A rising edge of the marker at `t_us`. The frame is measured from edges a whole number
    /// of frames apart (a missed edge is fine), averaged over the last ten or so.
    pub fn edge(&mut self, t_us: u64) {
        if let Some(last) = self.last_edge_us {
            let dt = t_us.saturating_sub(last) as f32;
            // Rounded (no `f32::round` without std; `dt` is not negative).
            let n = ((dt / self.period_us + 0.5) as u64) as f32;
            let per_frame = if n >= 1.0 { dt / n } else { 0.0 };
            if n < 1.0 || (per_frame - self.nominal_us).abs() > 0.1 * self.nominal_us || (dt - n * self.period_us).abs() > 0.05 * self.period_us {
                // A glitch, unless the frames were lost long enough for any phase to be new.
                if dt <= STALE_FRAMES * self.period_us {
                    self.glitches += 1;
                    return;
                }
            } else if n <= STALE_FRAMES {
                self.measured += 1;
                self.period_us += (per_frame - self.period_us) / self.measured.min(10) as f32;
            }
        }
        self.last_edge_us = Some(t_us);
    }

    /// Where a write wanted at `now_us` goes: at once if the frame has room for it, else at
    /// [`WRITE_FROM_US`] into the frame that has; none while the frames are not seen (or not
    /// yet measured).
    pub fn slot(&self, now_us: u64) -> Option<Slot> {
        let last = self.last_edge_us.filter(|_| self.measured >= MEASURED_FRAMES)?;
        let since = now_us.checked_sub(last)?;
        if since as f32 > STALE_FRAMES * self.period_us {
            return None;
        }
        let start = |k: u64| last + (k as f32 * self.period_us + 0.5) as u64;
        let mut k = (since as f32 / self.period_us) as u64;
        // `since` is at most a few frames: the f32 arithmetic is exact to well under a µs.
        while start(k + 1) <= now_us {
            k += 1;
        }
        let (frame, next) = (start(k), start(k + 1));
        if now_us < frame + WRITE_FROM_US {
            Some(Slot { write_at_us: frame + WRITE_FROM_US, frame_us: next })
        } else if now_us + WRITE_LEAD_US <= next {
            Some(Slot { write_at_us: now_us, frame_us: next })
        } else {
            Some(Slot { write_at_us: next + WRITE_FROM_US, frame_us: start(k + 2) })
        }
    }
}
