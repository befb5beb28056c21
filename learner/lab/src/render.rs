//! Renders of a validation run (`quaid validate --render`, feature `render`): the platform from
//! above with the course, the path and the robot where it ended, and an animated GIF of the
//! robot's body following it in 3D (every link from the twin's poses).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use quaid_render::{COURSE, Camera, PATH, Renderer, STALL, Scene};

use crate::course::PLATFORM_M;
use crate::validate::Validation;

/// Seconds of the robot's clock between the GIF's frames (what `follow` should record).
pub const FRAME_EVERY_S: f64 = 0.1;
/// At most this many GIF frames (a longer run is subsampled evenly).
const MAX_FRAMES: usize = 600;

fn ground(v: &Validation, upto_row: usize) -> Scene {
    let mut scene = Scene::new();
    scene.platform(PLATFORM_M.map(|s| s as f32));
    let course: Vec<[f32; 2]> = v.course.waypoints.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
    scene.polyline(&course, 0.012, 0.001, COURSE);
    for &p in &course {
        scene.disc(p, 0.03, 0.0012, COURSE);
    }
    let path: Vec<[f32; 2]> = v.trajectory[..upto_row.min(v.trajectory.len())].iter().map(|r| [r.x_m as f32, r.y_m as f32]).collect();
    scene.polyline(&path, 0.012, 0.002, PATH);
    for s in &v.stalls {
        scene.disc([s[0] as f32, s[1] as f32], 0.04, 0.003, STALL);
    }
    scene
}

/// Writes `topdown.png` and, if the run kept frames of the body, `robot.gif` into `dir`.
pub fn render_validation(v: &Validation, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let top = Renderer::new(740, 540)?;
    let mut scene = ground(v, v.trajectory.len());
    if let Some(last) = v.frames.last() {
        scene.body(&last.body);
    }
    let path = dir.join("topdown.png");
    top.render(&scene, &Camera::TopDown { centre: [0.0, 0.0], half_extent: [1.8, 1.3] })?.save_png(&path)?;
    written.push(path);
    if !v.frames.is_empty() {
        let r = Renderer::new(400, 300)?;
        let stride = v.frames.len().div_ceil(MAX_FRAMES);
        let mut images = Vec::new();
        for f in v.frames.iter().step_by(stride) {
            let mut scene = ground(v, f.row + 1);
            scene.body(&f.body);
            let base = f.body.iter().find(|l| l.link == "base").or(f.body.first()).context("a frame without links")?;
            images.push(r.render(&scene, &Camera::follow(base.centre(), 0.9))?);
        }
        let path = dir.join("robot.gif");
        // Hundredths of a second per frame: 2.5× the robot's clock.
        let delay = ((FRAME_EVERY_S * stride as f64 * 100.0 / 2.5).round() as u16).max(2);
        quaid_render::save_gif(&path, &images, delay)?;
        written.push(path);
    }
    Ok(written)
}
