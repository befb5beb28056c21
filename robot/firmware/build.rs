//! Generates the firmware's calibration and settings from the robot configuration TOML (the one
//! the trainer and the twin read; `QUAID_ROBOT_CONFIG`, default `../quaid-lite.toml`) and
//! `firmware.toml` (`QUAID_FIRMWARE_CONFIG`), and checks the build-time credentials' shape.

#[path = "build/calibration.rs"]
mod calibration;

use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        // A clear build error rather than a panic's backtrace.
        println!("cargo::error=quaid-firmware: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").map_err(|e| e.to_string())?);
    for var in ["QUAID_ROBOT_CONFIG", "QUAID_FIRMWARE_CONFIG", "QUAID_ROBOT_ID", "QUAID_WIFI_SSID", "QUAID_WIFI_PASSWORD", "QUAID_MQTT_HOST", "QUAID_MQTT_PORT", "QUAID_MQTT_PASSWORD"] {
        println!("cargo::rerun-if-env-changed={var}");
    }
    println!("cargo::rerun-if-changed=build/calibration.rs");
    let path = |var: &str, default: &str| std::env::var(var).map(PathBuf::from).unwrap_or_else(|_| dir.join(default));
    let robot_path = path("QUAID_ROBOT_CONFIG", "../quaid-lite.toml");
    let fw_path = path("QUAID_FIRMWARE_CONFIG", "firmware.toml");
    println!("cargo::rerun-if-changed={}", robot_path.display());
    println!("cargo::rerun-if-changed={}", fw_path.display());
    let robot = quaid_robot::RobotConfig::load(&robot_path).map_err(|e| e.to_string())?;
    let fw_text = std::fs::read_to_string(&fw_path).map_err(|e| format!("{}: {e}", fw_path.display()))?;
    let fw = calibration::FirmwareConfig::from_toml_str(&fw_text, &fw_path.display().to_string())?;
    let source = calibration::rust_source(&robot, &fw, &robot_path.display().to_string())?;
    // The id is checked here; a missing credential is a compile error naming it (src/main.rs).
    if let Ok(id) = std::env::var("QUAID_ROBOT_ID") {
        calibration::check_robot_id(&id)?;
    }
    if let Ok(port) = std::env::var("QUAID_MQTT_PORT") {
        port.parse::<u16>().map_err(|_| format!("QUAID_MQTT_PORT = {port:?} is not a port number"))?;
    }
    let out = PathBuf::from(std::env::var("OUT_DIR").map_err(|e| e.to_string())?).join("calibration.rs");
    std::fs::write(&out, source).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(())
}
