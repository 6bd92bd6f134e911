//! The wgpu 3-D view: a ground grid, the world axes and one frustum per camera,
//! the overlay of the workflow's results, and the shaded skin.
//!
//! Lines are coloured segments (`LineList`); the skin is a triangle list with
//! a normal per vertex, lit by a fixed key light and a weak fill. Both share
//! one uniform, the clip-from-world matrix of the [`Orbit`] viewpoint, and a
//! depth buffer.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use solver::Camera;
use wgpu::util::DeviceExt as _;

use crate::orbit::Orbit;
use crate::skin_view::MeshVertex;

/// The depth buffer's format.
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;

/// Which browser graphics API the renderer runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// WebGPU.
    WebGpu,
    /// WebGL2 (wgpu's GL backend).
    WebGl2,
}

impl Backend {
    /// The name shown in the status line.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::WebGpu => "WebGPU",
            Self::WebGl2 => "WebGL2",
        }
    }
}

/// Which backends the page may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// WebGPU when the browser offers it, WebGL2 otherwise.
    Auto,
    /// WebGL2 only.
    WebGl2,
    /// WebGPU only.
    WebGpu,
}

/// Half the side of the ground grid, metres.
const GRID_HALF_EXTENT_M: f32 = 4.0;
/// Spacing of the grid lines, metres.
const GRID_SPACING_M: f32 = 0.5;
/// Depth at which a frustum's image rectangle is drawn, metres.
const FRUSTUM_DEPTH_M: f64 = 0.6;
/// Background colour of the 3-D view (linear RGB).
const CLEAR_COLOUR: wgpu::Color = wgpu::Color {
    r: 0.02,
    g: 0.025,
    b: 0.035,
    a: 1.0,
};
/// Frustum colours, by camera index.
const CAMERA_COLOURS: [[f32; 3]; 6] = [
    [1.0, 0.55, 0.1],
    [0.1, 0.8, 1.0],
    [0.95, 0.2, 0.85],
    [0.4, 1.0, 0.3],
    [1.0, 1.0, 0.2],
    [0.6, 0.5, 1.0],
];

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position_in_world: [f32; 3],
    colour: [f32; 3],
}

const SHADER: &str = r"
struct Uniforms { clip_from_world: mat4x4<f32> };
@group(0) @binding(0) var<uniform> uniforms: Uniforms;

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) colour: vec3<f32>,
};

@vertex
fn vs_main(@location(0) position_in_world: vec3<f32>, @location(1) colour: vec3<f32>) -> VertexOut {
    var out: VertexOut;
    out.position = uniforms.clip_from_world * vec4<f32>(position_in_world, 1.0);
    out.colour = colour;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.colour, 1.0);
}

struct MeshOut {
    @builtin(position) position: vec4<f32>,
    @location(0) normal: vec3<f32>,
};

@vertex
fn vs_mesh(@location(0) position_in_world: vec3<f32>, @location(1) normal: vec3<f32>) -> MeshOut {
    var out: MeshOut;
    out.position = uniforms.clip_from_world * vec4<f32>(position_in_world, 1.0);
    out.normal = normal;
    return out;
}

@fragment
fn fs_mesh(in: MeshOut) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let key = normalize(vec3<f32>(0.35, -0.6, 0.72));
    let diffuse = max(dot(n, key), 0.0);
    let fill = 0.3 * max(dot(n, -key), 0.0);
    let skin = vec3<f32>(0.84, 0.66, 0.55);
    return vec4<f32>(skin * (0.2 + 0.75 * diffuse + fill), 1.0);
}
";

/// The 3-D view.
pub struct Scene {
    backend: Backend,
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    config: wgpu::SurfaceConfiguration,
    pipeline: wgpu::RenderPipeline,
    uniforms: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    static_lines: wgpu::Buffer,
    static_vertex_count: u32,
    camera_lines: Option<(wgpu::Buffer, u32)>,
    overlay_lines: Option<(wgpu::Buffer, u32)>,
    mesh_pipeline: wgpu::RenderPipeline,
    depth: wgpu::TextureView,
    skin: Option<SkinBuffers>,
}

/// The skin's buffers: vertices rewritten per frame, indices once.
struct SkinBuffers {
    vertices: wgpu::Buffer,
    vertex_count: usize,
    indices: wgpu::Buffer,
    index_count: u32,
    shown: bool,
}

/// A coloured line segment of the overlay, world frame, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// One end.
    pub from: [f32; 3],
    /// The other end.
    pub to: [f32; 3],
    /// Linear RGB, 0–1.
    pub colour: [f32; 3],
}

/// Why the 3-D view could not start.
#[derive(Debug)]
pub struct SceneError(pub String);

impl std::fmt::Display for SceneError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl Scene {
    /// Creates the surface on `canvas`, then the adapter and device.
    pub async fn new(
        canvas: web_sys::HtmlCanvasElement,
        choice: BackendChoice,
    ) -> Result<Self, SceneError> {
        let backends = match choice {
            BackendChoice::Auto => wgpu::Backends::BROWSER_WEBGPU | wgpu::Backends::GL,
            BackendChoice::WebGl2 => wgpu::Backends::GL,
            BackendChoice::WebGpu => wgpu::Backends::BROWSER_WEBGPU,
        };
        let instance = wgpu::util::new_instance_with_webgpu_detection(wgpu::InstanceDescriptor {
            backends,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        })
        .await;
        let (width, height) = (canvas.width().max(1), canvas.height().max(1));
        let surface = instance
            .create_surface(wgpu::SurfaceTarget::Canvas(canvas))
            .map_err(|error| SceneError(format!("cannot draw on the 3-D canvas: {error}")))?;
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::default(),
                force_fallback_adapter: false,
                compatible_surface: Some(&surface),
                apply_limit_buckets: false,
            })
            .await
            .map_err(|error| SceneError(format!("no graphics adapter: {error}")))?;
        let backend = match adapter.get_info().backend {
            wgpu::Backend::Gl => Backend::WebGl2,
            _ => Backend::WebGpu,
        };
        let required_limits = match backend {
            Backend::WebGl2 => wgpu::Limits::downlevel_webgl2_defaults(),
            Backend::WebGpu => wgpu::Limits::downlevel_defaults(),
        }
        .using_resolution(adapter.limits());
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("bodycap"),
                required_limits,
                ..wgpu::DeviceDescriptor::default()
            })
            .await
            .map_err(|error| SceneError(format!("cannot open the graphics device: {error}")))?;
        device.on_uncaptured_error(Arc::new(|error| {
            web_sys::console::error_1(&format!("bodycap: graphics error: {error}").into());
        }));
        let mut config = surface
            .get_default_config(&adapter, width, height)
            .ok_or_else(|| SceneError("the canvas does not support this adapter".into()))?;
        // Prefer a non-sRGB view so the colours above are shown as written.
        let capabilities = surface.get_capabilities(&adapter);
        if let Some(format) = capabilities.formats.iter().find(|format| !format.is_srgb()) {
            config.format = *format;
        }
        surface.configure(&device, &config);

        let (pipelines, uniforms, bind_group) = pipelines(&device, config.format);
        let Pipelines {
            lines: pipeline,
            mesh: mesh_pipeline,
        } = pipelines;
        let depth = depth_view(&device, width, height);
        let static_vertices = grid_and_axes();
        let static_lines = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("grid"),
            contents: bytemuck::cast_slice(&static_vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        Ok(Self {
            backend,
            surface,
            device,
            queue,
            config,
            pipeline,
            uniforms,
            bind_group,
            static_lines,
            static_vertex_count: static_vertices.len() as u32,
            camera_lines: None,
            overlay_lines: None,
            mesh_pipeline,
            depth,
            skin: None,
        })
    }

    /// The backend in use.
    #[must_use]
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Replaces the camera frustums.
    pub fn set_cameras(&mut self, cameras: &[Camera]) {
        let vertices: Vec<Vertex> = cameras
            .iter()
            .enumerate()
            .flat_map(|(index, camera)| {
                frustum(camera, CAMERA_COLOURS[index % CAMERA_COLOURS.len()])
            })
            .collect();
        self.camera_lines = self.line_buffer("frustums", &vertices);
    }

    /// A vertex buffer of line-list `vertices` and their count; `None` when
    /// there are none.
    fn line_buffer(&self, label: &str, vertices: &[Vertex]) -> Option<(wgpu::Buffer, u32)> {
        (!vertices.is_empty()).then(|| {
            let buffer = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytemuck::cast_slice(vertices),
                    usage: wgpu::BufferUsages::VERTEX,
                });
            (buffer, vertices.len() as u32)
        })
    }

    /// Replaces the overlay: 3-D points, trajectories, the body.
    pub fn set_overlay(&mut self, segments: &[Segment]) {
        let vertices: Vec<Vertex> = segments
            .iter()
            .flat_map(|s| line(s.from, s.to, s.colour))
            .collect();
        self.overlay_lines = self.line_buffer("overlay", &vertices);
    }

    /// Replaces the skin's triangles (`indices`, three per triangle, into
    /// the vertices [`Self::set_skin_vertices`] gives each frame).
    pub fn set_skin_mesh(&mut self, vertex_count: usize, indices: &[u32]) {
        if vertex_count == 0 || indices.is_empty() {
            self.skin = None;
            return;
        }
        let vertices = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("skin vertices"),
            size: (vertex_count * size_of::<MeshVertex>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let index_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("skin triangles"),
                contents: bytemuck::cast_slice(indices),
                usage: wgpu::BufferUsages::INDEX,
            });
        self.skin = Some(SkinBuffers {
            vertices,
            vertex_count,
            indices: index_buffer,
            index_count: indices.len() as u32,
            shown: false,
        });
    }

    /// The skin's posed vertices for the next frames; `None` hides it.
    pub fn set_skin_vertices(&mut self, vertices: Option<&[MeshVertex]>) {
        let Some(skin) = &mut self.skin else { return };
        match vertices {
            Some(vertices) if vertices.len() == skin.vertex_count => {
                self.queue
                    .write_buffer(&skin.vertices, 0, bytemuck::cast_slice(vertices));
                skin.shown = true;
            }
            _ => skin.shown = false,
        }
    }

    /// Triangles of the skin drawn in the next frames (0 when hidden).
    #[must_use]
    pub fn skin_triangles_shown(&self) -> u32 {
        self.skin
            .as_ref()
            .filter(|skin| skin.shown)
            .map_or(0, |skin| skin.index_count / 3)
    }

    /// Matches the drawing buffer to `width × height` device pixels; zero sizes
    /// (a hidden canvas) are ignored.
    pub fn resize(&mut self, width: u32, height: u32) {
        if width == 0 || height == 0 || (width, height) == (self.config.width, self.config.height) {
            return;
        }
        self.config.width = width;
        self.config.height = height;
        self.surface.configure(&self.device, &self.config);
        self.depth = depth_view(&self.device, width, height);
    }

    /// Draws one frame seen from `orbit`.
    pub fn render(&mut self, orbit: &Orbit) -> Result<(), SceneError> {
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(frame)
            | wgpu::CurrentSurfaceTexture::Suboptimal(frame) => frame,
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded => {
                return Ok(());
            }
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(&self.device, &self.config);
                return Ok(());
            }
            other @ wgpu::CurrentSurfaceTexture::Validation => {
                return Err(SceneError(format!("cannot get a frame to draw: {other:?}")));
            }
        };
        let aspect = self.config.width as f32 / self.config.height as f32;
        let clip_from_world = orbit.clip_from_world(aspect).to_cols_array();
        self.queue
            .write_buffer(&self.uniforms, 0, bytemuck::cast_slice(&clip_from_world));
        let view = frame
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(CLEAR_COLOUR),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let Some(skin) = self.skin.as_ref().filter(|skin| skin.shown) {
                pass.set_pipeline(&self.mesh_pipeline);
                pass.set_bind_group(0, &self.bind_group, &[]);
                pass.set_vertex_buffer(0, skin.vertices.slice(..));
                pass.set_index_buffer(skin.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..skin.index_count, 0, 0..1);
            }
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_vertex_buffer(0, self.static_lines.slice(..));
            pass.draw(0..self.static_vertex_count, 0..1);
            for (buffer, count) in self.camera_lines.iter().chain(&self.overlay_lines) {
                pass.set_vertex_buffer(0, buffer.slice(..));
                pass.draw(0..*count, 0..1);
            }
        }
        self.queue.submit([encoder.finish()]);
        self.queue.present(frame);
        Ok(())
    }
}

/// The view's two pipelines.
struct Pipelines {
    /// Coloured line lists.
    lines: wgpu::RenderPipeline,
    /// The shaded skin (triangle list, back faces culled).
    mesh: wgpu::RenderPipeline,
}

/// The depth buffer for a drawing buffer of `width × height`.
fn depth_view(device: &wgpu::Device, width: u32, height: u32) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("depth"),
            size: wgpu::Extent3d {
                width: width.max(1),
                height: height.max(1),
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&wgpu::TextureViewDescriptor::default())
}

/// The pipelines, their uniform buffer (the clip-from-world matrix) and the
/// bind group that holds it.
fn pipelines(
    device: &wgpu::Device,
    format: wgpu::TextureFormat,
) -> (Pipelines, wgpu::Buffer, wgpu::BindGroup) {
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("scene"),
        source: wgpu::ShaderSource::Wgsl(SHADER.into()),
    });
    let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("clip_from_world"),
        size: size_of::<[f32; 16]>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("uniforms"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("uniforms"),
        layout: &bind_group_layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: uniforms.as_entire_binding(),
        }],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("scene"),
        bind_group_layouts: &[Some(&bind_group_layout)],
        immediate_size: 0,
    });
    let pipeline = |label: &str,
                    (vertex_entry, fragment_entry): (&str, &str),
                    stride: usize,
                    primitive: wgpu::PrimitiveState,
                    depth_compare: wgpu::CompareFunction| {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some(vertex_entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: stride as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
                })],
            },
            primitive,
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(depth_compare != wgpu::CompareFunction::Always),
                depth_compare: Some(depth_compare),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            }),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some(fragment_entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    let lines = pipeline(
        "lines",
        ("vs_main", "fs_main"),
        size_of::<Vertex>(),
        wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::LineList,
            ..wgpu::PrimitiveState::default()
        },
        // Lines are an overlay: the markers sit on the skin and the
        // skeleton inside it, and both stay visible.
        wgpu::CompareFunction::Always,
    );
    let mesh = pipeline(
        "skin",
        ("vs_mesh", "fs_mesh"),
        size_of::<MeshVertex>(),
        wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: Some(wgpu::Face::Back),
            ..wgpu::PrimitiveState::default()
        },
        wgpu::CompareFunction::LessEqual,
    );
    (Pipelines { lines, mesh }, uniforms, bind_group)
}

fn line(from: [f32; 3], to: [f32; 3], colour: [f32; 3]) -> [Vertex; 2] {
    [
        Vertex {
            position_in_world: from,
            colour,
        },
        Vertex {
            position_in_world: to,
            colour,
        },
    ]
}

/// The ground grid on `z = 0` and the world axes (x red, y green, z blue, 1 m).
fn grid_and_axes() -> Vec<Vertex> {
    let grey = [0.28, 0.3, 0.34];
    let steps = (2.0 * GRID_HALF_EXTENT_M / GRID_SPACING_M).round() as i32;
    let mut vertices = Vec::new();
    for step in 0..=steps {
        let offset = -GRID_HALF_EXTENT_M + step as f32 * GRID_SPACING_M;
        let (lo, hi) = (-GRID_HALF_EXTENT_M, GRID_HALF_EXTENT_M);
        vertices.extend(line([offset, lo, 0.0], [offset, hi, 0.0], grey));
        vertices.extend(line([lo, offset, 0.0], [hi, offset, 0.0], grey));
    }
    let origin = [0.0, 0.0, 0.001];
    vertices.extend(line(origin, [1.0, 0.0, 0.001], [1.0, 0.2, 0.2]));
    vertices.extend(line(origin, [0.0, 1.0, 0.001], [0.2, 1.0, 0.2]));
    vertices.extend(line(origin, [0.0, 0.0, 1.0], [0.3, 0.5, 1.0]));
    vertices
}

/// A camera's frustum: edges from the projection centre to the image corners
/// at [`FRUSTUM_DEPTH_M`], the image rectangle, and a tick marking image "up".
fn frustum(camera: &Camera, colour: [f32; 3]) -> Vec<Vertex> {
    let to_f32 = |p: solver::camera::Point3<f64>| [p.x as f32, p.y as f32, p.z as f32];
    let centre = to_f32(camera.world_from_camera.centre_in_world());
    let Some(corners) = camera.image_corners_in_world(FRUSTUM_DEPTH_M) else {
        web_sys::console::warn_1(
            &format!("camera {}: its distortion model cannot be inverted at the image corners; no frustum drawn", camera.name).into(),
        );
        return Vec::new();
    };
    let corners = corners.map(to_f32);
    let mut vertices = Vec::with_capacity(20);
    for (index, corner) in corners.iter().enumerate() {
        vertices.extend(line(centre, *corner, colour));
        vertices.extend(line(*corner, corners[(index + 1) % 4], colour));
    }
    // Image up: a triangle tip above the top edge.
    let [top_left, top_right, ..] = corners;
    let mid_top = std::array::from_fn::<f32, 3, _>(|i| f32::midpoint(top_left[i], top_right[i]));
    let centre_of_image =
        std::array::from_fn::<f32, 3, _>(|i| corners.iter().map(|c| c[i]).sum::<f32>() / 4.0);
    let tip =
        std::array::from_fn::<f32, 3, _>(|i| mid_top[i] + 0.35 * (mid_top[i] - centre_of_image[i]));
    vertices.extend(line(top_left, tip, colour));
    vertices.extend(line(tip, top_right, colour));
    vertices
}
