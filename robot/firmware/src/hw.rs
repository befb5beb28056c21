//! The robot's I²C hardware: a PCA9685 for the eight servo pulses at 50 Hz (the C3 has six LEDC
//! channels, not eight) and an INA219 on the servos' supply, sharing one bus. The PCA9685's
//! /OE line is wired too: high turns every output off in hardware (at boot, until the driver is
//! configured, and whenever the robot goes limp). Its channel 15 marks each PWM frame's start
//! (frames.rs); every write sets all 16 channels in one I²C transaction, so that one frame
//! takes a command's eight pulses together.

use core::cell::RefCell;

use embedded_hal_bus::i2c::RefCellDevice;
use esp_hal::Blocking;
use esp_hal::gpio::Output as Pin;
use esp_hal::i2c::master::I2c;
use pwm_pca9685::{Address, ChannelOnOffControl, Pca9685};
use quaid_core::NUM_SERVOS;

use crate::frames::MARKER_COUNTS;
use crate::handler::Output;

pub type Bus = RefCell<I2c<'static, Blocking>>;
type Dev = RefCellDevice<'static, I2c<'static, Blocking>>;
type I2cError = esp_hal::i2c::master::Error;

/// The PCA9685's internal oscillator, Hz (its datasheet: 25 MHz, ±a few %: the calibration's
/// `center_us` absorbs the error).
const OSCILLATOR_HZ: f32 = 25_000_000.0;
/// Prescale for 50 Hz: round(25 MHz / (4096 × 50 Hz)) − 1 = 121, i.e. 50.03 Hz.
const PRESCALE: u8 = 121;

/// The PWM frame at that prescale, µs: 19,988 (the oscillator's own error is measured: frames.rs).
pub const FRAME_US: f32 = 1e6 * (PRESCALE as f32 + 1.0) * 4096.0 / OSCILLATOR_HZ;
/// The frame marker's channel (wired to the C3's GPIO3).
const MARKER: usize = 15;

/// The PCA9685 counts for a pulse of `us` microseconds (4096 counts per PWM period; one count is
/// ≈ 4.9 µs, so a pulse is set to within ≈ 2.4 µs, about 0.34° of a D85MG).
fn counts(us: u16) -> u16 {
    ((f32::from(us) * 4096.0 / FRAME_US) + 0.5).min(4095.0) as u16
}

/// All 16 channels: the servos' pulses (none: off), the marker, the rest off.
fn channels(pulses: Option<&[u16; NUM_SERVOS]>) -> [ChannelOnOffControl; 16] {
    let pulse = |off| ChannelOnOffControl { on: 0, off, full_on: false, full_off: false };
    core::array::from_fn(|c| match pulses {
        _ if c == MARKER => pulse(MARKER_COUNTS),
        Some(us) if c < NUM_SERVOS => pulse(counts(us[c])),
        _ => ChannelOnOffControl { full_off: true, ..pulse(0) },
    })
}

pub struct Servos {
    pwm: Pca9685<Dev>,
    /// /OE, active low.
    oe: Pin<'static>,
    last: Option<Output>,
}

impl Servos {
    /// Configures the PCA9685 (totem-pole outputs, 50 Hz) with every output off.
    pub fn new(bus: &'static Bus, mut oe: Pin<'static>) -> Result<Self, pwm_pca9685::Error<I2cError>> {
        oe.set_high();
        let mut pwm = Pca9685::new(RefCellDevice::new(bus), Address::default())?;
        pwm.set_prescale(PRESCALE)?;
        pwm.set_all_channels(&channels(None))?;
        pwm.enable()?;
        Ok(Servos { pwm, oe, last: None })
    }

    /// Writes `out` if it changed since the last write.
    pub fn write(&mut self, out: Output) -> Result<(), pwm_pca9685::Error<I2cError>> {
        if self.last == Some(out) {
            return Ok(());
        }
        match out {
            Output::Pulses(us) => {
                self.pwm.set_all_channels(&channels(Some(&us)))?;
                self.oe.set_low();
            }
            Output::Off => {
                self.oe.set_high();
                self.pwm.set_all_channels(&channels(None))?;
            }
        }
        self.last = Some(out);
        Ok(())
    }

    /// Whether writing `out` would change what is written.
    pub fn differs(&self, out: Output) -> bool {
        self.last != Some(out)
    }

    /// Forgets what was written (after a bus error: the next write writes everything again).
    pub fn invalidate(&mut self) {
        self.last = None;
    }
}

/// The servos' supply current from the INA219's shunt voltage, and their voltage from its bus
/// voltage (4 mV steps).
pub struct Supply {
    ina: ina219::SyncIna219<Dev, ina219::calibration::UnCalibrated>,
    shunt_ohm: f32,
}

impl Supply {
    pub fn new(bus: &'static Bus, address: u8, shunt_ohm: f32) -> Option<Self> {
        let address = ina219::address::Address::from_byte(address).ok()?;
        let ina = ina219::SyncIna219::new(RefCellDevice::new(bus), address).ok()?;
        Some(Supply { ina, shunt_ohm })
    }

    /// The current, amperes (`None`: the sensor did not answer).
    pub fn current_a(&mut self) -> Option<f32> {
        let uv = self.ina.shunt_voltage().ok()?.shunt_voltage_uv();
        Some(uv as f32 * 1e-6 / self.shunt_ohm)
    }

    /// The servos' supply voltage (the shunt's load side), volts (`None`: the sensor did not answer).
    pub fn voltage_v(&mut self) -> Option<f32> {
        Some(f32::from(self.ina.bus_voltage().ok()?.voltage_mv()) * 1e-3)
    }
}
