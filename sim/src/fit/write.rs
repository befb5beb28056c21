//! A fitted twin on disk: its robot (configuration and URDF) and its twin configuration, which
//! `quaid sim`, `quaid twin` and a training file's `[twin]` section take as they are.

use std::path::{Path, PathBuf};

use crate::{RobotModel, SimError, TwinConfig};

/// Writes `robot.urdf`, `robot.toml` and `twin.toml` into `dir`. The body's mass budget parts
/// are scaled by the fitted mass over `nominal`'s, each saying so in its source. Returns the
/// twin configuration's path.
pub fn write_fitted(dir: &Path, config: &TwinConfig, model: &RobotModel, nominal: &RobotModel, recording: &str) -> Result<PathBuf, SimError> {
    let io = |what: &'static str, path: PathBuf| move |source| SimError::Io { what, path, source };
    std::fs::create_dir_all(dir).map_err(io("fit output folder", dir.to_path_buf()))?;
    let urdf_path = dir.join("robot.urdf");
    std::fs::write(&urdf_path, model.urdf_text()?).map_err(io("fitted URDF", urdf_path.clone()))?;

    let mut robot = model.config.clone();
    robot.urdf = "robot.urdf".into();
    let ratio = model.body_inertial().0 / nominal.body_inertial().0;
    for part in &mut robot.mass_budget {
        if part.links == [robot.body_link.clone()] {
            part.grams *= ratio as f32;
            part.source = format!("{}; × {ratio:.3}: the body's mass as `quaid fit` found it from {recording}", part.source);
        }
    }
    let text = toml::to_string(&robot).map_err(|e| SimError::Parse { origin: "the fitted robot".into(), message: e.to_string() })?;
    let robot_path = dir.join("robot.toml");
    let header = format!("# The robot as `quaid fit` found it from {recording} (see fit.md beside this file).\n");
    std::fs::write(&robot_path, header.clone() + &text).map_err(io("fitted robot configuration", robot_path.clone()))?;

    let mut twin = config.clone();
    twin.robot.config = "robot.toml".into();
    let text = toml::to_string(&twin).map_err(|e| SimError::Parse { origin: "the fitted twin".into(), message: e.to_string() })?;
    let twin_path = dir.join("twin.toml");
    std::fs::write(&twin_path, header + &text).map_err(io("fitted twin configuration", twin_path.clone()))?;
    // What was written must load as it is.
    TwinConfig::load(&twin_path)?.robot_model()?;
    Ok(twin_path)
}
