//! Where a picture is taken from: straight down (orthographic) or a perspective view, as the
//! world-to-clip matrix the renderer applies on the CPU, and where a world point lands.

use nalgebra::{Matrix4, Orthographic3, Perspective3, Point3, Vector3, Vector4};

/// Where the picture is taken from.
#[derive(Clone, Copy, Debug)]
pub enum Camera {
    /// Straight down, orthographic, showing at least `half_extent` metres around `centre`.
    TopDown { centre: [f32; 2], half_extent: [f32; 2] },
    /// A perspective view from `eye` toward `target`, z up.
    Look { eye: [f32; 3], target: [f32; 3], fov_y_deg: f32 },
}

impl Camera {
    /// A view of the robot at `position` from behind-left and above, `distance` metres away.
    pub fn follow(position: [f32; 3], distance: f32) -> Self {
        let [x, y, _] = position;
        Camera::Look { eye: [x - 0.55 * distance, y - 0.65 * distance, 0.5 * distance], target: [x, y, 0.05], fov_y_deg: 40.0 }
    }

    /// World → clip space (depth in [0, 1], as wgpu has it).
    pub fn view_proj(&self, aspect: f32) -> Matrix4<f32> {
        let (view, proj) = match *self {
            Camera::TopDown { centre: [cx, cy], half_extent: [hx, hy] } => {
                let (hx, hy) = if hx / hy > aspect { (hx, hx / aspect) } else { (hy * aspect, hy) };
                let view = Matrix4::look_at_rh(&Point3::new(cx, cy, 10.0), &Point3::new(cx, cy, 0.0), &Vector3::y());
                (view, Orthographic3::new(-hx, hx, -hy, hy, 1.0, 20.0).to_homogeneous())
            }
            Camera::Look { eye, target, fov_y_deg } => {
                let view = Matrix4::look_at_rh(&Point3::from(eye), &Point3::from(target), &Vector3::z());
                (view, Perspective3::new(aspect, fov_y_deg.to_radians(), 0.02, 50.0).to_homogeneous())
            }
        };
        // OpenGL's depth range [−1, 1] → [0, 1].
        let depth = Matrix4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 0.0, 1.0);
        depth * proj * view
    }

    /// The pixel (x right, y down) where world point `p` lands in a `width` × `height` picture,
    /// or None behind the camera.
    pub fn project(&self, p: [f32; 3], width: u32, height: u32) -> Option<[f32; 2]> {
        let c = self.view_proj(width as f32 / height as f32) * Vector4::new(p[0], p[1], p[2], 1.0);
        (c.w > 0.0).then(|| [(c.x / c.w + 1.0) / 2.0 * width as f32, (1.0 - c.y / c.w) / 2.0 * height as f32])
    }
}
