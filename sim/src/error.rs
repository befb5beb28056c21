use std::path::PathBuf;

/// Everything that can go wrong building or driving the twin.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Robot(#[from] quaid_robot::RobotError),
    #[error("cannot read {what} at {path}: {source}")]
    Io { what: &'static str, path: PathBuf, source: std::io::Error },
    #[error("twin configuration {origin} is not valid: {message}")]
    Parse { origin: String, message: String },
    #[error("twin configuration: `{field}` = {value} is out of range: {expected}")]
    OutOfRange { field: String, value: String, expected: String },
    #[error("URDF {origin} could not be read: {message}")]
    Urdf { origin: String, message: String },
    #[error("URDF {origin} does not match the robot configuration: {message}")]
    Mismatch { origin: String, message: String },
    #[error(transparent)]
    Link(#[from] quaid_robot::LinkError),
    #[error("servo command rejected: {0}")]
    BadCommand(String),
    #[error("twin snapshot: {0}")]
    Snapshot(String),
    #[error("fit: {0}")]
    Fit(String),
}
