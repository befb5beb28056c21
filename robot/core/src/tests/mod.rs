//! The core's host tests, each named after the rule of robot/PROTOCOL.md it checks (section,
//! then the rule). The streams' own are in `streams.rs`, the calibration's in `calib.rs`, the
//! encoding's in `encode.rs`; the comparison with the trainer's codec in
//! `tests/tests/core_parity.rs`.

mod behaviour;
mod codec;
