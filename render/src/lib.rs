//! Headless renders with wgpu: the platform from above with a course and the paths on it, and
//! the robot's body in 3D (every link where the twin says it is), as PNG images and animated
//! GIFs. No window and no GPU needed: Mesa's software adapters (lavapipe for Vulkan, llvmpipe
//! through EGL) work; with no adapter at all [`Renderer::new`] says what to install.
//!
//! The scene is a list of coloured triangles, transformed by the camera on the CPU (a few
//! thousand per frame), so the GPU side is one pipeline without bindings: a pass-through
//! vertex shader, a flat-colour fragment shader, a depth buffer.

use std::path::Path;

use nalgebra::{Matrix4, Orthographic3, Perspective3, Point3, Vector3, Vector4};
use quaid_robot::BodyMesh;
use wgpu::util::DeviceExt;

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

/// Coloured triangles in the world frame (metres, z up).
#[derive(Clone, Debug, Default)]
pub struct Scene {
    triangles: Vec<([[f32; 3]; 3], Colour, bool)>,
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
            self.mesh(&l.vertices, &l.triangles, if l.link == "base" { BODY } else { LEG });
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

/// A rendered picture: RGBA, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 4 * (y * self.width + x) as usize;
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]]
    }

    /// The pixels of exactly `colour` (as 8-bit).
    pub fn find(&self, colour: Colour) -> Vec<[u32; 2]> {
        let c = rgb8(colour);
        (0..self.height).flat_map(|y| (0..self.width).map(move |x| [x, y])).filter(|&[x, y]| self.pixel(x, y) == c).collect()
    }

    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let err = |e: &dyn std::fmt::Display| RenderError::Write { path: path.display().to_string(), message: e.to_string() };
        let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(&e))?);
        let mut enc = png::Encoder::new(file, self.width, self.height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().and_then(|mut w| w.write_image_data(&self.rgba)).map_err(|e| err(&e))
    }
}

/// 8-bit RGB of a colour, as the renderer writes it.
pub fn rgb8(c: Colour) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// An animated GIF of `frames` (all one size), `delay_cs` hundredths of a second each, looping.
pub fn save_gif(path: &Path, frames: &[Image], delay_cs: u16) -> Result<(), RenderError> {
    let err = |e: &dyn std::fmt::Display| RenderError::Write { path: path.display().to_string(), message: e.to_string() };
    let Some(first) = frames.first() else { return Err(err(&"no frames")) };
    let (w, h) = (first.width as u16, first.height as u16);
    let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(&e))?);
    let mut enc = gif::Encoder::new(file, w, h, &[]).map_err(|e| err(&e))?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(|e| err(&e))?;
    for f in frames {
        let mut rgba = f.rgba.clone();
        let mut frame = gif::Frame::from_rgba_speed(w, h, &mut rgba, 10);
        frame.delay = delay_cs;
        enc.write_frame(&frame).map_err(|e| err(&e))?;
    }
    Ok(())
}

const SHADER: &str = r"
struct Out { @builtin(position) pos: vec4<f32>, @location(0) colour: vec4<f32> };
@vertex fn vs(@location(0) pos: vec4<f32>, @location(1) colour: vec4<f32>) -> Out {
    var o: Out;
    o.pos = pos;
    o.colour = colour;
    return o;
}
@fragment fn fs(i: Out) -> @location(0) vec4<f32> { return i.colour; }
";

const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// An offscreen renderer of one picture size.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    target: wgpu::Texture,
    depth: wgpu::Texture,
    width: u32,
    height: u32,
    adapter: String,
}

impl Renderer {
    /// Finds an adapter (a GPU or Mesa's software one) and sets up `width` × `height` pictures.
    pub fn new(width: u32, height: u32) -> Result<Self, RenderError> {
        // Vulkan first (a GPU or lavapipe); GL through EGL only without it (probing EGL is noisy).
        let adapter_on = |backends| {
            let instance = wgpu::Instance::new(wgpu::InstanceDescriptor { backends, ..wgpu::InstanceDescriptor::new_without_display_handle() });
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        };
        let adapter = adapter_on(wgpu::Backends::VULKAN).or_else(|_| adapter_on(wgpu::Backends::GL)).map_err(|e| RenderError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor { label: Some("quaid-render"), required_limits: adapter.limits(), ..Default::default() }))
            .map_err(|e| RenderError::Device(e.to_string()))?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(SHADER.into()) });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor { label: None, bind_group_layouts: &[], immediate_size: 0 });
        let attributes = wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32x4];
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("flat"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout { array_stride: 32, step_mode: wgpu::VertexStepMode::Vertex, attributes: &attributes })],
            },
            primitive: wgpu::PrimitiveState { cull_mode: None, ..Default::default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH,
                depth_write_enabled: Some(true),
                // Later markings at the same depth draw over earlier ones.
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState { module: &module, entry_point: Some("fs"), compilation_options: Default::default(), targets: &[Some(FORMAT.into())] }),
            multiview_mask: None,
            cache: None,
        });
        let texture = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let target = texture(FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC);
        let depth = texture(DEPTH, wgpu::TextureUsages::RENDER_ATTACHMENT);
        Ok(Self { device, queue, pipeline, target, depth, width, height, adapter: format!("{} ({:?})", info.name, info.backend) })
    }

    /// The adapter in use, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    pub fn render(&self, scene: &Scene, camera: &Camera) -> Result<Image, RenderError> {
        let vp = camera.view_proj(self.width as f32 / self.height as f32);
        let light = Vector3::new(0.3f32, -0.5, 0.8).normalize();
        let mut bytes = Vec::with_capacity(scene.triangles.len() * 3 * 32);
        for (v, colour, lit) in &scene.triangles {
            let [a, b, c] = v.map(Vector3::from);
            let shade = if *lit { 0.45 + 0.55 * (b - a).cross(&(c - a)).try_normalize(1e-12).map_or(0.0, |n| n.dot(&light).abs()) } else { 1.0 };
            for p in [a, b, c] {
                let clip = vp * p.push(1.0);
                for f in [clip.x, clip.y, clip.z, clip.w, colour[0] * shade, colour[1] * shade, colour[2] * shade, 1.0] {
                    bytes.extend_from_slice(&f.to_le_bytes());
                }
            }
        }
        let vertices = (!bytes.is_empty()).then(|| self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: &bytes, usage: wgpu::BufferUsages::VERTEX }));
        let row = (4 * self.width).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor { label: None, size: u64::from(row * self.height), usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ, mapped_at_creation: false });
        let target_view = self.target.create_view(&Default::default());
        let depth_view = self.depth.create_view(&Default::default());
        let mut encoder = self.device.create_command_encoder(&Default::default());
        {
            let [r, g, b] = BACKGROUND.map(f64::from);
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: None,
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }), store: wgpu::StoreOp::Store },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let Some(vertices) = &vertices {
                pass.set_pipeline(&self.pipeline);
                pass.set_vertex_buffer(0, vertices.slice(..));
                pass.draw(0..(scene.triangles.len() * 3) as u32, 0..1);
            }
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo { texture: &self.target, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
            wgpu::TexelCopyBufferInfo { buffer: &readback, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(self.height) } },
            wgpu::Extent3d { width: self.width, height: self.height, depth_or_array_layers: 1 },
        );
        self.queue.submit([encoder.finish()]);
        let slice = readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| RenderError::Device(e.to_string()))?;
        rx.recv().map_err(|e| RenderError::Device(e.to_string()))?.map_err(|e| RenderError::Device(e.to_string()))?;
        let data = slice.get_mapped_range().map_err(|e| RenderError::Device(e.to_string()))?;
        let mut rgba = Vec::with_capacity((4 * self.width * self.height) as usize);
        for y in 0..self.height {
            let start = (y * row) as usize;
            rgba.extend_from_slice(&data[start..start + 4 * self.width as usize]);
        }
        drop(data);
        readback.unmap();
        Ok(Image { width: self.width, height: self.height, rgba })
    }
}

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
