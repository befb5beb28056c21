//! The offscreen wgpu renderer: one pipeline without bindings (a pass-through vertex shader,
//! a flat-colour fragment shader, a depth buffer), the scene's triangles shaded and projected
//! on the CPU, and the picture read back from the GPU.

use nalgebra::Vector3;
use wgpu::util::DeviceExt;

use crate::{BACKGROUND, Camera, Image, RenderError, Scene};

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
