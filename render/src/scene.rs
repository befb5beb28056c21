//! The scene: coloured triangles in the world frame, and the shapes the renders are made of
//! (meshes, the robot's body, flat markings on the ground, the platform with its grid).

use quaid_robot::BodyMesh;

use crate::{BODY, Colour, GRID, LEG, PLATFORM};

/// Coloured triangles in the world frame (metres, z up).
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub(crate) triangles: Vec<([[f32; 3]; 3], Colour, bool)>,
}

impl Scene {
    pub fn new() -> Self {
        Self::default()
    }

    /// One triangle; `lit`: shaded by its angle to the light (solids), else its flat colour
    /// (markings on the ground).
    pub fn triangle(&mut self, v: [[f32; 3]; 3], colour: Colour, lit: bool) {
        self.triangles.push((v, colour, lit));
    }

    pub fn mesh(&mut self, vertices: &[[f32; 3]], triangles: &[[u32; 3]], colour: Colour) {
        for t in triangles {
            self.triangle(t.map(|i| vertices[i as usize]), colour, true);
        }
    }

    /// The robot: the body (`base`) in orange, the legs in grey.
    pub fn body(&mut self, links: &[BodyMesh]) {
        for l in links {
            self.mesh(&l.world_vertices(), &l.triangles, if l.link == "base" { BODY } else { LEG });
        }
    }

    /// A flat rectangle at height `z`.
    pub fn rect(&mut self, min: [f32; 2], max: [f32; 2], z: f32, colour: Colour) {
        let [a, b, c, d] = [[min[0], min[1], z], [max[0], min[1], z], [max[0], max[1], z], [min[0], max[1], z]];
        self.triangle([a, b, c], colour, false);
        self.triangle([a, c, d], colour, false);
    }

    /// A flat line `width` wide through `points` at height `z`.
    pub fn polyline(&mut self, points: &[[f32; 2]], width: f32, z: f32, colour: Colour) {
        for w in points.windows(2) {
            let ([x0, y0], [x1, y1]) = (w[0], w[1]);
            let len = (x1 - x0).hypot(y1 - y0);
            if len < 1e-6 {
                continue;
            }
            let (nx, ny) = (-(y1 - y0) / len * width / 2.0, (x1 - x0) / len * width / 2.0);
            let [a, b, c, d] = [[x0 + nx, y0 + ny, z], [x0 - nx, y0 - ny, z], [x1 - nx, y1 - ny, z], [x1 + nx, y1 + ny, z]];
            self.triangle([a, b, c], colour, false);
            self.triangle([a, c, d], colour, false);
        }
        for &p in points {
            self.disc(p, width / 2.0, z, colour);
        }
    }

    /// A flat disc at height `z`.
    pub fn disc(&mut self, centre: [f32; 2], radius: f32, z: f32, colour: Colour) {
        let n = 16;
        let at = |k: usize| {
            let a = std::f32::consts::TAU * k as f32 / n as f32;
            [centre[0] + radius * a.cos(), centre[1] + radius * a.sin(), z]
        };
        for k in 0..n {
            self.triangle([[centre[0], centre[1], z], at(k), at(k + 1)], colour, false);
        }
    }

    /// The platform: a plate of `size` metres centred on the origin, a grid every 0.5 m.
    pub fn platform(&mut self, size: [f32; 2]) {
        let [hx, hy] = size.map(|s| s / 2.0);
        self.rect([-hx, -hy], [hx, hy], 0.0, PLATFORM);
        let mut x = -(hx / 0.5).floor() * 0.5;
        while x <= hx {
            self.rect([x - 0.004, -hy], [x + 0.004, hy], 0.0005, GRID);
            x += 0.5;
        }
        let mut y = -(hy / 0.5).floor() * 0.5;
        while y <= hy {
            self.rect([-hx, y - 0.004], [hx, y + 0.004], 0.0005, GRID);
            y += 0.5;
        }
    }

    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }
}
