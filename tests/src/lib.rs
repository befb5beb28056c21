//! Shared helpers for the cross-crate tests in `tests/tests/`.

use quaid_robot::ServoCommand;
use quaid_sim::{StepOutput, Twin, TwinConfig};

/// The default twin configuration with `overrides` (TOML) merged over it.
pub fn twin_config(overrides: &str) -> TwinConfig {
    TwinConfig::from_toml_str(overrides, "<test>", ".".into()).expect("test configuration is valid")
}

/// Sends `targets` as command `seq` and advances one control period.
pub fn step(twin: &mut Twin, seq: u64, targets: [f32; 8]) -> StepOutput {
    let t_us = (twin.truth().time_s * 1e6) as u64;
    twin.command(&ServoCommand { seq, t_us, targets }).expect("valid command");
    twin.advance()
}

/// Mean and (population) standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}
