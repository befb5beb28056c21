//! Headless renders with wgpu: the platform from above with a course and the paths on it, and
//! the robot's body in 3D (every link where the twin says it is), as PNG images and animated
//! GIFs. No window and no GPU needed: Mesa's software adapters (lavapipe for Vulkan, llvmpipe
//! through EGL) work; with no adapter at all [`Renderer::new`] says what to install.
//!
//! The scene is a list of coloured triangles, transformed by the camera on the CPU (a few
//! thousand per frame), so the GPU side is one pipeline without bindings: a pass-through
//! vertex shader, a flat-colour fragment shader, a depth buffer.
//!
//! The parts: the scene ([`Scene`]), the camera ([`Camera`]), pictures and their files
//! ([`Image`], [`save_gif`]) and the GPU side ([`Renderer`]).

mod camera;
mod image;
mod renderer;
mod scene;

pub use camera::Camera;
pub use image::{Image, rgb8, save_gif};
pub use renderer::Renderer;
pub use scene::Scene;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no graphics adapter ({0}): renders need one. Without a GPU, Mesa's software drivers work \
         (Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1 libegl1 libegl-mesa0 libgl1-mesa-dri)"
    )]
    NoAdapter(String),
    #[error("the graphics device failed: {0}")]
    Device(String),
    #[error("writing {path}: {message}")]
    Write { path: String, message: String },
}

/// An RGB colour, components in [0, 1].
pub type Colour = [f32; 3];

/// A colour from 8-bit components (unlit, it renders as exactly these).
pub const fn rgb(r: u8, g: u8, b: u8) -> Colour {
    [r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0]
}

pub const PLATFORM: Colour = rgb(204, 204, 199);
pub const GRID: Colour = rgb(178, 178, 173);
pub const COURSE: Colour = rgb(110, 110, 110);
pub const PATH: Colour = rgb(31, 119, 180);
pub const STALL: Colour = rgb(214, 39, 40);
pub const BODY: Colour = rgb(255, 128, 14);
pub const LEG: Colour = rgb(77, 84, 97);
pub const BACKGROUND: Colour = rgb(255, 255, 255);

#[cfg(test)]
mod tests {
    use super::*;

    fn renderer() -> Renderer {
        // Under CI an adapter must be there (.ci/run installs Mesa's): a missing one fails.
        Renderer::new(320, 240).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_path_is_drawn_where_it_lies() {
        let r = renderer();
        let camera = Camera::TopDown { centre: [0.0, 0.0], half_extent: [1.85, 1.35] };
        let mut scene = Scene::new();
        scene.platform([3.5, 2.5]);
        scene.polyline(&[[-1.0, 0.5], [1.0, 0.5]], 0.03, 0.002, PATH);
        let img = r.render(&scene, &camera).unwrap();
        let path = img.find(PATH);
        assert!(path.len() > 100, "{} path pixels", path.len());
        // Every path pixel is within a pixel or two of where the camera puts the line.
        let [x0, y] = camera.project([-1.0, 0.5, 0.0], 320, 240).unwrap();
        let [x1, _] = camera.project([1.0, 0.5, 0.0], 320, 240).unwrap();
        for [px, py] in path {
            assert!((px as f32 - (x0 - 3.0)) >= 0.0 && (px as f32) <= x1 + 3.0 && (py as f32 - y).abs() <= 3.0, "({px}, {py}) off the line y = {y}");
        }
        // The platform fills the picture's middle, the background is outside it.
        assert_eq!(img.pixel(160, 120), rgb8(PLATFORM));
        assert_eq!(img.pixel(1, 1), rgb8(BACKGROUND));
    }

    #[test]
    fn an_empty_scene_is_the_background() {
        let img = renderer().render(&Scene::new(), &Camera::TopDown { centre: [0.0, 0.0], half_extent: [1.0, 1.0] }).unwrap();
        assert!(img.rgba.chunks(4).all(|p| p[..3] == rgb8(BACKGROUND)));
    }
}
