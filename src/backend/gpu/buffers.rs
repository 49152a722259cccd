//! The GPU buffers of one scene: everything uploaded once (topology, reduction lists, element
//! constants, masses, the matrix pattern) and the per-step vectors, all created up front so that
//! no buffer is made inside a step.

use wgpu::util::DeviceExt;

use super::GpuError;
use super::layout::{GpuCgScalars, GpuParams};
use crate::model::Model;

/// GPU buffers of one scene.
pub(crate) struct Buffers {
    pub(crate) params: wgpu::Buffer,
    pub(crate) tets: wgpu::Buffer,
    pub(crate) grads: wgpu::Buffer,
    pub(crate) coef: wgpu::Buffer,
    pub(crate) mass: wgpu::Buffer,
    pub(crate) rest: wgpu::Buffer,
    pub(crate) disp: wgpu::Buffer,
    pub(crate) vel: wgpu::Buffer,
    pub(crate) vel_prev: wgpu::Buffer,
    pub(crate) fext: wgpu::Buffer,
    pub(crate) frames: wgpu::Buffer,
    pub(crate) mask: wgpu::Buffer,
    pub(crate) elem_out: wgpu::Buffer,
    pub(crate) counters: wgpu::Buffer,
    pub(crate) upper_ptr: wgpu::Buffer,
    pub(crate) upper_src: wgpu::Buffer,
    pub(crate) upper_dst: wgpu::Buffer,
    pub(crate) upper_row: wgpu::Buffer,
    pub(crate) node_ptr: wgpu::Buffer,
    pub(crate) node_src: wgpu::Buffer,
    pub(crate) row_ptr: wgpu::Buffer,
    pub(crate) cols: wgpu::Buffer,
    pub(crate) values: wgpu::Buffer,
    pub(crate) diag_pos: wgpu::Buffer,
    pub(crate) minv: wgpu::Buffer,
    pub(crate) rhs: wgpu::Buffer,
    pub(crate) b_red: wgpu::Buffer,
    pub(crate) sol: wgpu::Buffer,
    pub(crate) vd: wgpu::Buffer,
    pub(crate) res: wgpu::Buffer,
    pub(crate) z: wgpu::Buffer,
    pub(crate) p: wgpu::Buffer,
    pub(crate) q: wgpu::Buffer,
    pub(crate) scalars: wgpu::Buffer,
    pub(crate) partials: wgpu::Buffer,
    pub(crate) dof_mask: wgpu::Buffer,
    /// Sliding contact nodes, [`SLIDE_LEN`] f32 each; one record until a scene has slides
    /// ([`Buffers::grow_slides`]).
    pub(crate) slides: wgpu::Buffer,
    pub(crate) fixed_dofs: wgpu::Buffer,
    pub(crate) targets: wgpu::Buffer,
    pub(crate) react: wgpu::Buffer,
    pub(crate) readback: wgpu::Buffer,
}

/// The values as f32.
pub(crate) fn f32s(v: impl IntoIterator<Item = f64>) -> Vec<f32> {
    v.into_iter().map(|x| x as f32).collect()
}

/// The usage of every storage buffer: bound in kernels, written from and read back to the host.
pub(crate) const STORAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

/// A storage buffer holding `bytes` (wgpu rejects zero-sized bindings: at least 16 bytes).
pub(crate) fn init(dev: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    let mut data = bytes.to_vec();
    data.resize(data.len().max(16).next_multiple_of(4), 0);
    dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: &data, usage: STORAGE })
}

/// A zeroed storage buffer of at least `bytes` bytes (at least 16, a multiple of 16).
pub(crate) fn zeros(dev: &wgpu::Device, label: &str, bytes: usize) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16) as u64,
        usage: STORAGE,
        mapped_at_creation: false,
    })
}

/// f32 per sliding-node record (`slide.wgsl`).
pub(crate) const SLIDE_LEN: usize = 12;

/// The `slide.wgsl` record of a sliding node whose rest position is `rest`: the node's bits,
/// the stiffness, the normal, the anchor relative to the rest position (small numbers in f32),
/// the friction force and padding.
pub(crate) fn slide_record(s: &crate::constraints::SlidingNode, rest: [f64; 3]) -> [f32; SLIDE_LEN] {
    let a = [s.anchor_m[0] - rest[0], s.anchor_m[1] - rest[1], s.anchor_m[2] - rest[2]];
    let mut r = [0.0f32; SLIDE_LEN];
    r[0] = f32::from_bits(s.node);
    r[1] = s.stiffness_n_per_m as f32;
    for (k, v) in s.normal.iter().chain(&a).chain(&s.friction_n).enumerate() {
        r[2 + k] = *v as f32;
    }
    r
}

/// Checks, before anything is created, that every buffer `model` needs fits the device's
/// limits (its largest buffer and largest storage binding), naming the first that does not.
pub(crate) fn check_limits(model: &Model, n_partials: u32, limits: &wgpu::Limits) -> Result<(), GpuError> {
    let (n, ne, nnz) = (model.num_nodes() as u64, model.num_tets() as u64, model.pattern.nnz() as u64);
    let lists = &model.lists;
    let sizes: [(&'static str, u64); 8] = [
        ("matrix values", 36 * nnz),
        ("element records", 80 * ne),
        ("element frames", 36 * ne),
        ("element gradients", 48 * ne),
        ("matrix reduction lists", lists.matrix_list_bytes() as u64),
        ("node reduction lists", lists.node_list_bytes() as u64),
        ("block inverses", 36 * n),
        ("read-back", (std::mem::size_of::<GpuCgScalars>() as u64 + 16 + 12 * n + 8 * u64::from(n_partials) + 128)),
    ];
    for (buffer, bytes) in sizes {
        if bytes > limits.max_buffer_size {
            return Err(GpuError::TooLarge {
                buffer,
                bytes,
                limit_name: "max_buffer_size",
                limit: limits.max_buffer_size,
            });
        }
        let binding = limits.max_storage_buffer_binding_size;
        if buffer != "read-back" && bytes > binding {
            return Err(GpuError::TooLarge {
                buffer,
                bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: binding,
            });
        }
    }
    Ok(())
}

impl Buffers {
    /// Uploads `model` and creates the per-step buffers; `n_partials` is the number of
    /// 256-wide reduction workgroups.
    pub(crate) fn new(dev: &wgpu::Device, model: &Model, n_partials: u32) -> Self {
        let n = model.num_nodes();
        let ne = model.num_tets();
        let init = |label: &str, bytes: &[u8]| init(dev, label, bytes);
        let zeros = |label: &str, bytes: usize| zeros(dev, label, bytes);
        let el = &model.elements;
        let grads: Vec<f32> = f32s(el.grads.iter().flat_map(|g| g.iter().flatten().copied()));
        let coef: Vec<f32> = f32s(el.coef.iter().flat_map(|c| std::iter::once(c.vl).chain([c.vm]).chain(c.gg)));
        let frames: Vec<f32> = (0..ne).flat_map(|_| [1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
        let lists = &model.lists;
        let pat = &model.pattern;
        let diag_pos: Vec<u32> =
            (0..n).map(|i| pat.find(i, i).expect("every node has a diagonal block") as u32).collect();
        let nnz = pat.nnz();
        Buffers {
            params: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("params"),
                size: std::mem::size_of::<GpuParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            tets: init("tets", bytemuck::cast_slice(&model.mesh.tets)),
            grads: init("grads", bytemuck::cast_slice(&grads)),
            coef: init("coef", bytemuck::cast_slice(&coef)),
            mass: init("mass", bytemuck::cast_slice(&f32s(model.mass.iter().copied()))),
            rest: init("rest", bytemuck::cast_slice(&f32s(model.rest_flat()))),
            disp: zeros("disp", 12 * n),
            vel: zeros("vel", 12 * n),
            vel_prev: zeros("vel_prev", 12 * n),
            fext: zeros("fext", 12 * n),
            frames: init("frames", bytemuck::cast_slice(&frames)),
            mask: init("mask", bytemuck::cast_slice(&vec![1.0f32; ne])),
            elem_out: zeros("elem_out", 80 * ne),
            counters: zeros("counters", 16),
            upper_ptr: init("upper_ptr", bytemuck::cast_slice(&lists.upper_ptr)),
            upper_src: init("upper_src", bytemuck::cast_slice(&lists.upper_src)),
            upper_dst: init("upper_dst", bytemuck::cast_slice(&lists.upper_dst)),
            upper_row: init("upper_row", bytemuck::cast_slice(&lists.upper_row)),
            node_ptr: init("node_ptr", bytemuck::cast_slice(&lists.node_ptr)),
            node_src: init("node_src", bytemuck::cast_slice(&lists.node_src)),
            row_ptr: init("row_ptr", bytemuck::cast_slice(&pat.row_ptr)),
            cols: init("cols", bytemuck::cast_slice(&pat.cols)),
            values: zeros("values", 36 * nnz),
            diag_pos: init("diag_pos", bytemuck::cast_slice(&diag_pos)),
            minv: zeros("minv", 36 * n),
            rhs: zeros("rhs", 12 * n),
            b_red: zeros("b_red", 12 * n),
            sol: zeros("sol", 12 * n),
            vd: zeros("vd", 12 * n),
            res: zeros("r", 12 * n),
            z: zeros("z", 12 * n),
            p: zeros("p", 12 * n),
            q: zeros("q", 12 * n),
            scalars: zeros("scalars", std::mem::size_of::<GpuCgScalars>()),
            partials: zeros("partials", 8 * n_partials as usize),
            dof_mask: zeros("dof_mask", 12 * n),
            slides: zeros("slides", 4 * SLIDE_LEN),
            fixed_dofs: zeros("fixed_dofs", 12 * n),
            targets: zeros("targets", 12 * n),
            react: zeros("react", 12 * n),
            readback: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                // The end of a step: CG scalars, counters, reactions (at most 3 per node), the
                // partials and the timestamps.
                size: (std::mem::size_of::<GpuCgScalars>() + 16 + 12 * n + 8 * n_partials as usize + 8 * 16)
                    .next_multiple_of(16) as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        }
    }

    /// Makes room for `count` sliding-node records (a new, larger buffer; the passes that
    /// read it must be bound again). Whether it grew.
    pub(crate) fn grow_slides(&mut self, dev: &wgpu::Device, count: usize) -> bool {
        if (4 * SLIDE_LEN * count) as u64 <= self.slides.size() {
            return false;
        }
        self.slides = zeros(dev, "slides", 4 * SLIDE_LEN * count);
        true
    }
}
