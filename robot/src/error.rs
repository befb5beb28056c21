use std::path::PathBuf;

/// Everything that can be wrong with a robot description.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read {what} at {path}: {source}")]
    Io { what: &'static str, path: PathBuf, source: std::io::Error },
    #[error("robot configuration {origin} is not valid TOML for this schema: {message}")]
    Parse { origin: String, message: String },
    #[error("robot configuration: `{field}` = {value} is out of range: {expected}")]
    OutOfRange { field: String, value: String, expected: String },
    #[error("robot configuration: {0}")]
    Invalid(String),
}
