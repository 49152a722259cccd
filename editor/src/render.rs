//! The viewport renderer: draws the scene into an offscreen colour + depth target that egui
//! shows as an image (egui's own pass has no depth buffer). Pipelines and the target are built
//! once (the target again only when the viewport is resized). Node positions are rest +
//! displacement read from storage buffers in the vertex shader; during a GPU preview the
//! displacement buffer is the simulator's own, so nothing is copied back to the CPU to draw.

use bytemuck::{Pod, Zeroable};
use eframe::wgpu;
use eframe::wgpu::util::DeviceExt;

/// Colour target format of the viewport image.
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// `node` value of a vertex with an absolute position.
pub const NO_NODE: u32 = u32::MAX;

/// One vertex: a node (plus an offset) or an absolute position, a colour and a shading normal.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct Vertex {
    /// Node index, or [`NO_NODE`].
    pub node: u32,
    /// Offset from the node (or the position), metres, f32.
    pub offset: [f32; 3],
    /// Linear RGBA in 0..1 (shown as is; alpha blends only in the overlay pipeline).
    pub colour: [f32; 4],
    /// Unit shading normal of a surface vertex; zero: the face's own (flat) normal.
    pub normal: [f32; 3],
}

/// The vertex buffer layout of [`Vertex`] (`VertexIn` in `shaders/editor/view.wgsl`).
const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 4] =
    wgpu::vertex_attr_array![0 => Uint32, 1 => Float32x3, 2 => Float32x4, 3 => Float32x3];

impl Vertex {
    /// A vertex at a node (flat shaded).
    pub fn at_node(node: u32, colour: [f32; 4]) -> Self {
        Self { node, offset: [0.0; 3], colour, normal: [0.0; 3] }
    }
    /// A vertex at a node with a smooth-shading normal.
    pub fn at_node_shaded(node: u32, colour: [f32; 4], normal: [f32; 3]) -> Self {
        Self { node, offset: [0.0; 3], colour, normal }
    }
    /// A vertex at an absolute position.
    pub fn at(p: [f64; 3], colour: [f32; 4]) -> Self {
        Self { node: NO_NODE, offset: p.map(|x| x as f32), colour, normal: [0.0; 3] }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ViewUniform {
    view_proj: [[f32; 4]; 4],
    light: [f32; 4],
    params: [f32; 4],
}

struct Target {
    size: [u32; 2],
    colour: wgpu::Texture,
    colour_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
}

/// A growable vertex buffer.
struct Vertices {
    buffer: wgpu::Buffer,
    count: u32,
}

impl Vertices {
    fn new(device: &wgpu::Device, label: &str) -> Self {
        Self { buffer: vertex_buffer(device, label, 1024), count: 0 }
    }
    fn set(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, label: &str, v: &[Vertex]) {
        let bytes: &[u8] = bytemuck::cast_slice(v);
        if bytes.len() as u64 > self.buffer.size() {
            self.buffer = vertex_buffer(device, label, (bytes.len() as u64).next_power_of_two());
        }
        queue.write_buffer(&self.buffer, 0, bytes);
        self.count = v.len() as u32;
    }
}

fn vertex_buffer(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(64),
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn storage(device: &wgpu::Device, label: &str, data: &[f32]) -> wgpu::Buffer {
    let mut bytes = bytemuck::cast_slice::<f32, u8>(data).to_vec();
    bytes.resize(bytes.len().max(16), 0);
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &bytes,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
    })
}

/// Where the displacements the viewport draws come from.
pub enum Displacements {
    /// The renderer's own buffer, written from the CPU (CPU preview, or at rest).
    Own,
    /// A GPU simulator's displacement buffer (f32, 3 per node).
    Shared(wgpu::Buffer),
}

/// The viewport's pipelines, buffers and target.
pub struct ViewRenderer {
    triangles: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    overlay: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
    rest: wgpu::Buffer,
    own_disp: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    tri: Vertices,
    line: Vertices,
    over: Vertices,
    target: Option<Target>,
    num_nodes: usize,
}

impl ViewRenderer {
    /// Builds the pipelines.
    pub fn new(device: &wgpu::Device) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("editor view"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/editor/view.wgsl").into()),
        });
        let entry = |binding, ty| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
            ty,
            count: None,
        };
        let storage_ty = wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only: true },
            has_dynamic_offset: false,
            min_binding_size: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("editor view"),
            entries: &[
                entry(
                    0,
                    wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                ),
                wgpu::BindGroupLayoutEntry { visibility: wgpu::ShaderStages::VERTEX, ..entry(1, storage_ty) },
                wgpu::BindGroupLayoutEntry { visibility: wgpu::ShaderStages::VERTEX, ..entry(2, storage_ty) },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("editor view"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let attributes = VERTEX_ATTRIBUTES;
        let pipeline = |topology, fragment: &str, bias: i32, blend: Option<wgpu::BlendState>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("editor view"),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Vertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &attributes,
                    })],
                },
                primitive: wgpu::PrimitiveState { topology, ..Default::default() },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    // The translucent overlay is tested against the tissue but hides nothing.
                    depth_write_enabled: Some(blend.is_none()),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    // Surfaces pushed back a little so lines on them stay visible.
                    bias: wgpu::DepthBiasState { constant: bias, slope_scale: bias as f32 * 0.5, clamp: 0.0 },
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let triangles = pipeline(wgpu::PrimitiveTopology::TriangleList, "fs_lit", 2, None);
        let lines = pipeline(wgpu::PrimitiveTopology::LineList, "fs_flat", 0, None);
        // One colour and alpha for every overlay fragment, so the blend needs no sorting.
        let overlay =
            pipeline(wgpu::PrimitiveTopology::TriangleList, "fs_flat", 0, Some(wgpu::BlendState::ALPHA_BLENDING));
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("editor view uniform"),
            size: std::mem::size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let rest = storage(device, "editor rest", &[]);
        let own_disp = storage(device, "editor displacements", &[]);
        let bind_group = Self::bind(device, &layout, &uniform, &rest, &own_disp);
        Self {
            triangles,
            lines,
            overlay,
            layout,
            uniform,
            rest,
            own_disp,
            bind_group,
            tri: Vertices::new(device, "editor triangles"),
            line: Vertices::new(device, "editor lines"),
            over: Vertices::new(device, "editor overlay"),
            target: None,
            num_nodes: 0,
        }
    }

    fn bind(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        uniform: &wgpu::Buffer,
        rest: &wgpu::Buffer,
        disp: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("editor view"),
            layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: rest.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 2, resource: disp.as_entire_binding() },
            ],
        })
    }

    /// Sets the rest positions (flat, metres) of a new mesh; displacements start at zero and
    /// come from the renderer's own buffer.
    pub fn set_nodes(&mut self, device: &wgpu::Device, rest_m: &[f64]) {
        let rest: Vec<f32> = rest_m.iter().map(|&x| x as f32).collect();
        self.rest = storage(device, "editor rest", &rest);
        self.own_disp = storage(device, "editor displacements", &vec![0.0; rest.len()]);
        self.num_nodes = rest.len() / 3;
        self.set_displacement_source(device, Displacements::Own);
    }

    /// Chooses where displacements are read from.
    pub fn set_displacement_source(&mut self, device: &wgpu::Device, source: Displacements) {
        let disp = match &source {
            Displacements::Own => &self.own_disp,
            Displacements::Shared(b) => b,
        };
        self.bind_group = Self::bind(device, &self.layout, &self.uniform, &self.rest, disp);
    }

    /// Writes displacements (flat, metres) into the renderer's own buffer.
    pub fn write_displacements(&self, queue: &wgpu::Queue, disp_m: &[f32]) {
        if disp_m.len() == 3 * self.num_nodes && !disp_m.is_empty() {
            queue.write_buffer(&self.own_disp, 0, bytemuck::cast_slice(disp_m));
        }
    }

    /// Replaces the triangles (3 vertices each) and lines (2 each).
    pub fn set_geometry(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, tri: &[Vertex], lines: &[Vertex]) {
        self.tri.set(device, queue, "editor triangles", tri);
        self.line.set(device, queue, "editor lines", lines);
    }

    /// Replaces the translucent overlay (triangles at absolute positions, one colour).
    pub fn set_overlay(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, tri: &[Vertex]) {
        self.over.set(device, queue, "editor overlay", tri);
    }

    /// Replaces only the lines (instruments and arrows move every frame).
    pub fn set_lines(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, lines: &[Vertex]) {
        self.line.set(device, queue, "editor lines", lines);
    }

    fn ensure_target(&mut self, device: &wgpu::Device, size: [u32; 2]) -> bool {
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return false;
        }
        let tex = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("editor viewport"),
                size: wgpu::Extent3d { width: size[0], height: size[1], depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = tex(
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = tex(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        self.target = Some(Target {
            size,
            colour_view: colour.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            colour,
        });
        true
    }

    /// Renders a frame of `size` pixels, lit from `light` (a world direction towards the
    /// light); `colour_by_displacement` colours the surface by displacement magnitude, red at
    /// the given metres. Returns true when the target was (re)created, so the caller
    /// re-registers [`Self::colour_view`] with egui.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        size: [u32; 2],
        view_proj: [[f32; 4]; 4],
        light: [f32; 3],
        displacement_scale: f32,
        colour_by_displacement: Option<f32>,
    ) -> bool {
        let size = [size[0].clamp(1, 8192), size[1].clamp(1, 8192)];
        let recreated = self.ensure_target(device, size);
        let u = ViewUniform {
            view_proj,
            light: [light[0], light[1], light[2], 0.0],
            params: [
                displacement_scale,
                colour_by_displacement.map_or(0.0, |_| 1.0),
                colour_by_displacement.unwrap_or(1.0),
                0.0,
            ],
        };
        queue.write_buffer(&self.uniform, 0, bytemuck::bytes_of(&u));
        let Some(target) = &self.target else { return recreated };
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("editor view") });
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("editor view"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target.colour_view,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.11, g: 0.12, b: 0.14, a: 1.0 }),
                        store: wgpu::StoreOp::Store,
                    },
                    depth_slice: None,
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &target.depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            if self.tri.count > 0 {
                pass.set_pipeline(&self.triangles);
                pass.set_vertex_buffer(0, self.tri.buffer.slice(..));
                pass.draw(0..self.tri.count, 0..1);
            }
            if self.line.count > 0 {
                pass.set_pipeline(&self.lines);
                pass.set_vertex_buffer(0, self.line.buffer.slice(..));
                pass.draw(0..self.line.count, 0..1);
            }
            if self.over.count > 0 {
                pass.set_pipeline(&self.overlay);
                pass.set_vertex_buffer(0, self.over.buffer.slice(..));
                pass.draw(0..self.over.count, 0..1);
            }
        }
        queue.submit([enc.finish()]);
        recreated
    }

    /// The colour target (for egui to show).
    pub fn colour_view(&self) -> Option<&wgpu::TextureView> {
        self.target.as_ref().map(|t| &t.colour_view)
    }

    /// Reads the last frame back as RGBA8 rows (tests and snapshots).
    pub fn read_pixels(&self, device: &wgpu::Device, queue: &wgpu::Queue) -> Option<(u32, u32, Vec<u8>)> {
        let t = self.target.as_ref()?;
        let [w, h] = t.size;
        let row = (4 * w).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("editor readback"),
            size: u64::from(row * h),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            t.colour.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buf,
                layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(h) },
            },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        queue.submit([enc.finish()]);
        let slice = buf.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        device.poll(wgpu::PollType::wait_indefinitely()).ok()?;
        let data = slice.get_mapped_range().ok()?;
        let mut out = Vec::with_capacity((4 * w * h) as usize);
        for y in 0..h {
            let start = (y * row) as usize;
            out.extend_from_slice(&data[start..start + 4 * w as usize]);
        }
        drop(data);
        buf.unmap();
        Some((w, h, out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Rust mirrors of `shaders/editor/view.wgsl` (the `View` uniform and the vertex
    /// attributes) against naga's layout of the WGSL: a drifted mirror fails here, without a GPU.
    #[test]
    fn view_uniform_and_vertex_match_the_wgsl() {
        let src = include_str!("../../shaders/editor/view.wgsl");
        let module = naga::front::wgsl::parse_str(src).expect("view.wgsl parses");
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let members = |name: &str| {
            module
                .types
                .iter()
                .find_map(|(_, ty)| match &ty.inner {
                    naga::TypeInner::Struct { members, span } if ty.name.as_deref() == Some(name) => Some((
                        *span as usize,
                        members
                            .iter()
                            .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
                            .collect::<Vec<_>>(),
                    )),
                    _ => None,
                })
                .unwrap_or_else(|| panic!("no struct {name} in view.wgsl"))
        };
        let (size, view) = members("View");
        assert_eq!(size, std::mem::size_of::<ViewUniform>());
        let want = [
            ("view_proj", std::mem::offset_of!(ViewUniform, view_proj)),
            ("light", std::mem::offset_of!(ViewUniform, light)),
            ("params", std::mem::offset_of!(ViewUniform, params)),
        ];
        for (name, offset) in want {
            assert!(view.contains(&(name.to_string(), offset)), "View.{name} at {offset}: {view:?}");
        }
        // Vertex inputs: the attribute offsets the pipeline declares are the Rust struct's.
        let offsets: Vec<u64> = VERTEX_ATTRIBUTES.iter().map(|a| a.offset).collect();
        assert_eq!(
            offsets,
            [
                std::mem::offset_of!(Vertex, node),
                std::mem::offset_of!(Vertex, offset),
                std::mem::offset_of!(Vertex, colour),
                std::mem::offset_of!(Vertex, normal)
            ]
            .map(|o| o as u64)
        );
        let (_, vin) = members("VertexIn");
        assert_eq!(vin.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["node", "offset", "colour", "normal"]);
    }
}
