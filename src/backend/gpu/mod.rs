//! The GPU backend: the whole implicit step in WGSL compute kernels through wgpu (Vulkan,
//! Metal, DX12), f32, projected PCG with its scalars kept on the GPU.
//!
//! Everything the scene needs is uploaded once ([`GpuSimulator::new`]): topology, reduction
//! lists, element constants, masses, the matrix pattern. Per step only the prescribed targets
//! (and, when the constrained set changes, its DOF mask and list) go up, and only the CG
//! scalars (every `check_every` iterations), the reactions, the counters and one partial-max
//! array come back. No buffer is created inside the step.

pub mod shaders;

use std::time::Instant;

use bytemuck::{Pod, Zeroable};
use thiserror::Error;
use wgpu::util::DeviceExt;

use crate::constraints::{ConstraintGroup, GroupReaction};
use crate::model::Model;
use crate::solve::{CgStats, PreconditionerKind};
use crate::step::{BoundaryPath, StepReport, StepSettings};

/// Why the GPU backend could not start or run.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter (no GPU and no software driver such as lavapipe).
    #[error(
        "no GPU adapter found ({0}); install a Vulkan driver (for a software one: apt-get install mesa-vulkan-drivers) or use --backend cpu"
    )]
    NoAdapter(String),
    /// The adapter refused the device.
    #[error("the GPU adapter refused a device: {0}")]
    Device(String),
    /// The scene asks for something this backend does not do.
    #[error("the GPU backend does not support {0}")]
    Unsupported(&'static str),
    /// A constraint group names a node that does not exist.
    #[error("constraint group '{group}': node {node} out of range (mesh has {nodes} nodes)")]
    BadGroupNode {
        /// Group.
        group: String,
        /// Node.
        node: u32,
        /// Node count.
        nodes: usize,
    },
    /// Reading results back failed.
    #[error("reading back from the GPU failed: {0}")]
    Readback(String),
    /// The step produced non-finite values; the GPU state is left as it was after the step's
    /// solve and should be reset.
    #[error("step {step}: {count} non-finite values on the GPU")]
    NonFinite {
        /// Step number.
        step: u64,
        /// How many were counted.
        count: u32,
    },
}

/// Scene and step constants; mirrors `Params` in `shaders/common/common.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuParams {
    /// Nodes.
    pub n_nodes: u32,
    /// Elements.
    pub n_elems: u32,
    /// Upper blocks (matrix reduction lists).
    pub n_upper: u32,
    /// Constrained DOFs.
    pub n_fixed: u32,
    /// Stiffness coefficient of the system matrix.
    pub c_k: f32,
    /// Mass coefficient of the system matrix.
    pub c_m: f32,
    /// Time step, s.
    pub dt: f32,
    /// 1 when gravity is on.
    pub use_gravity: u32,
    /// Gravity x, m/s^2.
    pub gravity_x: f32,
    /// Gravity y.
    pub gravity_y: f32,
    /// Gravity z.
    pub gravity_z: f32,
    /// Workgroups of the 256-wide reductions.
    pub n_partials: u32,
    /// CG iteration cap.
    pub max_iter: u32,
    /// CG relative tolerance.
    pub rel_tol: f32,
    /// DOFs (3 per node).
    pub n_dofs: u32,
    /// 0 none, 1 Jacobi, 2 block-Jacobi.
    pub precond_kind: u32,
    /// 0: CG from zero, 1: from the last velocity, 2: extrapolated from the last two.
    pub warm_start: u32,
    /// Absolute residual floor.
    pub abs_tol: f32,
    /// Padding.
    pub pad: [u32; 2],
}

/// CG scalars kept on the GPU; mirrors `CgScalars` in `shaders/common/common.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCgScalars {
    /// r . z
    pub rz: f32,
    /// p . q
    pub pq: f32,
    /// alpha
    pub alpha: f32,
    /// beta
    pub beta: f32,
    /// r . r
    pub rr: f32,
    /// |b|^2
    pub bnorm2: f32,
    /// r . r at the start
    pub rr0: f32,
    /// 1 when converged, capped or broken down
    pub done: u32,
    /// Iterations run.
    pub iterations: u32,
    /// 1 after a breakdown.
    pub breakdown: u32,
    /// Padding.
    pub pad: [u32; 2],
}

/// A wgpu device and queue with a description of the adapter.
pub struct GpuContext {
    /// Device.
    pub device: wgpu::Device,
    /// Queue.
    pub queue: wgpu::Queue,
    /// Adapter description (name, backend, device type).
    pub info: wgpu::AdapterInfo,
}

impl GpuContext {
    /// Opens the default adapter (high performance) with its own limits.
    pub fn new() -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("fissure"),
            // Timestamp queries give per-phase GPU times where the adapter has them.
            required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        Ok(Self { device, queue, info })
    }

    /// Wraps a device someone else opened (the editor's renderer), so the simulator's buffers
    /// can be drawn directly. The device needs the adapter's limits (the kernels bind more
    /// storage buffers than wgpu's defaults allow); timestamps are used when it has them.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Self {
        Self { device, queue, info }
    }

    /// One line naming the adapter: "llvmpipe (Vulkan, Cpu)".
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }
}

struct Kernel {
    pipeline: wgpu::ComputePipeline,
    wg: u32,
}

struct Pass {
    kernel: usize,
    bind: wgpu::BindGroup,
    threads: Threads,
}

#[derive(Clone, Copy)]
enum Threads {
    Nodes,
    Dofs,
    Elems,
    Upper,
    Fixed,
    One,
}

/// Indices of the kernels in `GpuSimulator::kernels`.
#[derive(Clone, Copy)]
enum K {
    Element,
    Matrix,
    Rhs,
    Residual,
    Spmv,
    PrecondSetup,
    PrecondApply,
    DotPq,
    DotSelf,
    ReduceBnorm,
    ReduceInit,
    ReduceAlpha,
    ReduceBeta,
    UpdateXr,
    UpdateP,
    InitSolve,
    Prescribe,
    Finish,
    Reactions,
    DispMax,
    Fracture,
}

const KERNEL_TABLE: [(&str, &str, u32); 21] = [
    ("element", "element_main", 64),
    ("assemble", "assemble_matrix", 64),
    ("rhs", "assemble_rhs", 64),
    ("cg", "residual_masked", 64),
    ("cg", "spmv_p", 64),
    ("cg", "precond_setup", 64),
    ("cg", "precond_apply", 256),
    ("cg", "dot_pq", 256),
    ("cg", "dot_self", 256),
    ("cg", "reduce_bnorm", 256),
    ("cg", "reduce_init", 256),
    ("cg", "reduce_alpha", 256),
    ("cg", "reduce_beta", 256),
    ("cg", "update_xr", 64),
    ("cg", "update_p", 64),
    ("step", "init_solve", 64),
    ("step", "prescribe", 64),
    ("step", "finish", 64),
    ("step", "reactions", 64),
    ("cg", "disp_max_partial", 256),
    ("fracture", "fracture_check", 64),
];

/// The fracture criterion stage: present only when some region has a fracture threshold.
struct FractureStage {
    ratio: wgpu::Buffer,
    candidates: wgpu::Buffer,
    pass: Pass,
    // Kept alive for the bind group.
    _volume: wgpu::Buffer,
    _threshold: wgpu::Buffer,
}

/// GPU buffers of one scene.
struct Buffers {
    params: wgpu::Buffer,
    tets: wgpu::Buffer,
    grads: wgpu::Buffer,
    coef: wgpu::Buffer,
    mass: wgpu::Buffer,
    rest: wgpu::Buffer,
    disp: wgpu::Buffer,
    vel: wgpu::Buffer,
    vel_prev: wgpu::Buffer,
    fext: wgpu::Buffer,
    frames: wgpu::Buffer,
    mask: wgpu::Buffer,
    elem_out: wgpu::Buffer,
    counters: wgpu::Buffer,
    upper_ptr: wgpu::Buffer,
    upper_src: wgpu::Buffer,
    upper_dst: wgpu::Buffer,
    upper_row: wgpu::Buffer,
    node_ptr: wgpu::Buffer,
    node_src: wgpu::Buffer,
    row_ptr: wgpu::Buffer,
    cols: wgpu::Buffer,
    values: wgpu::Buffer,
    diag_pos: wgpu::Buffer,
    minv: wgpu::Buffer,
    rhs: wgpu::Buffer,
    b_red: wgpu::Buffer,
    sol: wgpu::Buffer,
    vd: wgpu::Buffer,
    res: wgpu::Buffer,
    z: wgpu::Buffer,
    p: wgpu::Buffer,
    q: wgpu::Buffer,
    scalars: wgpu::Buffer,
    partials: wgpu::Buffer,
    dof_mask: wgpu::Buffer,
    fixed_dofs: wgpu::Buffer,
    targets: wgpu::Buffer,
    react: wgpu::Buffer,
    readback: wgpu::Buffer,
}

/// The simulation of one scene on the GPU. Positions and velocities live on the GPU; the
/// host keeps only what it needs to set boundary conditions and to report.
pub struct GpuSimulator {
    ctx: GpuContext,
    /// Precomputed scene data (the same as the CPU path's).
    pub model: Model,
    /// Boundary-condition groups; a DOF named by several groups follows the last.
    pub groups: Vec<ConstraintGroup>,
    /// Settings (`boundary` must be projected; the rearrangement is CPU-only).
    pub settings: StepSettings,
    /// Check convergence every this many CG iterations (one read-back each).
    pub check_every: u32,
    kernels: Vec<Kernel>,
    bufs: Buffers,
    passes: PassSet,
    params: GpuParams,
    /// Constrained DOFs of the last step (uploaded), their owners.
    fixed: Vec<u32>,
    owner: Vec<u32>,
    targets: Vec<f32>,
    scratch: ConstraintScratch,
    fracture: Option<FractureStage>,
    timer: Option<Timer>,
    abs_floor: f64,
    time_s: f64,
    step: u64,
    n_partials: u32,
}

/// Timestamp queries: begin and end of the element, assembly, boundary, solve and finish
/// phases (indices 0..10).
struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    period_ns: f64,
}

const TIMESTAMPS: u32 = 10;

/// Host-side per-DOF buffers for marking constraints, allocated once.
struct ConstraintScratch {
    force: Vec<f64>,
    owner: Vec<u32>,
    target: Vec<f64>,
    mask: Vec<u32>,
    list: Vec<u32>,
}

struct PassSet {
    element: Pass,
    matrix: Pass,
    rhs: Pass,
    init_solve: Pass,
    prescribe: Pass,
    b_red: Pass,
    bnorm: Pass,
    reduce_bnorm: Pass,
    precond_setup: Pass,
    r0: Pass,
    precond_apply: Pass,
    reduce_init: Pass,
    update_p: Pass,
    spmv: Pass,
    dot_pq: Pass,
    reduce_alpha: Pass,
    update_xr: Pass,
    reduce_beta: Pass,
    finish: Pass,
    reactions: Pass,
    disp_max: Pass,
}

fn with<'a>(base: &[(u32, &'a wgpu::Buffer)], extra: &[(u32, &'a wgpu::Buffer)]) -> Vec<(u32, &'a wgpu::Buffer)> {
    base.iter().chain(extra).copied().collect()
}

fn f32s(v: impl IntoIterator<Item = f64>) -> Vec<f32> {
    v.into_iter().map(|x| x as f32).collect()
}

impl GpuSimulator {
    /// Uploads the scene. Fails for settings the GPU path does not support.
    pub fn new(
        ctx: GpuContext,
        model: Model,
        groups: Vec<ConstraintGroup>,
        settings: StepSettings,
    ) -> Result<Self, GpuError> {
        if settings.boundary != BoundaryPath::Projected {
            return Err(GpuError::Unsupported(
                "the rearranged boundary path (it is CPU-only; the GPU uses projection)",
            ));
        }
        let n = model.num_nodes();
        for g in &groups {
            if let Some(&node) = g.nodes.iter().find(|&&k| k as usize >= n) {
                return Err(GpuError::BadGroupNode { group: g.name.clone(), node, nodes: n });
            }
        }
        let ne = model.num_tets();
        let dev = &ctx.device;
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let init = |label: &str, bytes: &[u8]| {
            // wgpu rejects zero-sized bindings: keep at least 16 bytes.
            let mut data = bytes.to_vec();
            data.resize(data.len().max(16).next_multiple_of(4), 0);
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &data,
                usage: storage,
            })
        };
        let zeros = |label: &str, bytes: usize| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes.max(16).next_multiple_of(16) as u64,
                usage: storage,
                mapped_at_creation: false,
            })
        };
        let el = &model.elements;
        let grads: Vec<f32> = f32s(el.grads.iter().flat_map(|g| g.iter().flatten().copied()));
        let coef: Vec<f32> = f32s(el.coef.iter().flat_map(|c| std::iter::once(c.vl).chain([c.vm]).chain(c.gg)));
        let frames: Vec<f32> = (0..ne).flat_map(|_| [1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
        let lists = &model.lists;
        let pat = &model.pattern;
        let diag_pos: Vec<u32> =
            (0..n).map(|i| pat.find(i, i).expect("every node has a diagonal block") as u32).collect();
        let nnz = pat.nnz();
        let n_partials = n.div_ceil(256) as u32;
        let bufs = Buffers {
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
            fixed_dofs: zeros("fixed_dofs", 12 * n),
            targets: zeros("targets", 12 * n),
            react: zeros("react", 12 * n),
            readback: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: (64 + 12 * n + 8 * n_partials as usize).next_multiple_of(16) as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        };
        let modules: Vec<(&str, wgpu::ShaderModule)> = shaders::KERNELS
            .iter()
            .map(|(name, _)| {
                let m = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(shaders::source(name).into()),
                });
                (*name, m)
            })
            .collect();
        let kernels: Vec<Kernel> = KERNEL_TABLE
            .iter()
            .map(|(file, entry, wg)| {
                let module = &modules.iter().find(|(n, _)| n == file).expect("kernel file").1;
                let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: None,
                    module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                });
                Kernel { pipeline, wg: *wg }
            })
            .collect();
        let b = &bufs;
        let pass = |k: K, threads: Threads, entries: &[(u32, &wgpu::Buffer)]| {
            let layout = kernels[k as usize].pipeline.get_bind_group_layout(0);
            let e: Vec<wgpu::BindGroupEntry> = entries
                .iter()
                .map(|(i, buf)| wgpu::BindGroupEntry { binding: *i, resource: buf.as_entire_binding() })
                .collect();
            let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &e });
            Pass { kernel: k as usize, bind, threads }
        };
        // Binding numbers follow each kernel file's declarations.
        let mat = [(0, &b.params), (1, &b.row_ptr), (2, &b.cols), (3, &b.values), (4, &b.dof_mask)];
        let passes = PassSet {
            element: pass(
                K::Element,
                Threads::Elems,
                &[
                    (0, &b.params),
                    (1, &b.tets),
                    (2, &b.grads),
                    (3, &b.coef),
                    (4, &b.disp),
                    (5, &b.frames),
                    (6, &b.mask),
                    (7, &b.elem_out),
                    (8, &b.counters),
                ],
            ),
            matrix: pass(
                K::Matrix,
                Threads::Upper,
                &[
                    (0, &b.params),
                    (1, &b.upper_ptr),
                    (2, &b.upper_src),
                    (3, &b.elem_out),
                    (4, &b.mass),
                    (5, &b.coef),
                    (6, &b.upper_dst),
                    (7, &b.upper_row),
                    (8, &b.values),
                ],
            ),
            rhs: pass(
                K::Rhs,
                Threads::Nodes,
                &[
                    (0, &b.params),
                    (1, &b.node_ptr),
                    (2, &b.node_src),
                    (3, &b.elem_out),
                    (4, &b.mass),
                    (5, &b.vel),
                    (6, &b.fext),
                    (7, &b.rhs),
                ],
            ),
            init_solve: pass(
                K::InitSolve,
                Threads::Dofs,
                &[(0, &b.params), (1, &b.dof_mask), (2, &b.vel), (3, &b.sol), (4, &b.vd), (14, &b.vel_prev)],
            ),
            prescribe: pass(
                K::Prescribe,
                Threads::Fixed,
                &[(0, &b.params), (4, &b.vd), (5, &b.fixed_dofs), (6, &b.targets), (7, &b.rest), (8, &b.disp)],
            ),
            b_red: pass(K::Residual, Threads::Nodes, &with(&mat, &[(9, &b.vd), (10, &b.rhs), (11, &b.b_red)])),
            bnorm: pass(K::DotSelf, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (9, &b.b_red)]),
            reduce_bnorm: pass(K::ReduceBnorm, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            precond_setup: pass(
                K::PrecondSetup,
                Threads::Nodes,
                &[(0, &b.params), (3, &b.values), (4, &b.dof_mask), (5, &b.diag_pos), (6, &b.minv)],
            ),
            r0: pass(K::Residual, Threads::Nodes, &with(&mat, &[(9, &b.sol), (10, &b.b_red), (11, &b.res)])),
            precond_apply: pass(
                K::PrecondApply,
                Threads::Nodes,
                &[(0, &b.params), (6, &b.minv), (8, &b.partials), (13, &b.res), (14, &b.z)],
            ),
            reduce_init: pass(K::ReduceInit, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            update_p: pass(K::UpdateP, Threads::Dofs, &[(0, &b.params), (7, &b.scalars), (14, &b.z), (15, &b.p)]),
            spmv: pass(K::Spmv, Threads::Nodes, &with(&mat, &[(15, &b.p), (16, &b.q)])),
            dot_pq: pass(K::DotPq, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (15, &b.p), (16, &b.q)]),
            reduce_alpha: pass(K::ReduceAlpha, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            update_xr: pass(
                K::UpdateXr,
                Threads::Dofs,
                &[(0, &b.params), (7, &b.scalars), (12, &b.sol), (13, &b.res), (15, &b.p), (16, &b.q)],
            ),
            reduce_beta: pass(K::ReduceBeta, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            finish: pass(
                K::Finish,
                Threads::Dofs,
                &[
                    (0, &b.params),
                    (1, &b.dof_mask),
                    (2, &b.vel),
                    (3, &b.sol),
                    (4, &b.vd),
                    (8, &b.disp),
                    (14, &b.vel_prev),
                ],
            ),
            reactions: pass(
                K::Reactions,
                Threads::Fixed,
                &[
                    (0, &b.params),
                    (2, &b.vel),
                    (5, &b.fixed_dofs),
                    (9, &b.row_ptr),
                    (10, &b.cols),
                    (11, &b.values),
                    (12, &b.rhs),
                    (13, &b.react),
                ],
            ),
            disp_max: pass(K::DispMax, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (9, &b.disp)]),
        };
        let thresholds: Vec<f32> = model
            .mesh
            .region
            .iter()
            .map(|&r| model.materials[r as usize].fracture_threshold_pa.unwrap_or(0.0) as f32)
            .collect();
        let fracture = thresholds.iter().any(|&t| t > 0.0).then(|| {
            let volume = init("volume", bytemuck::cast_slice(&f32s(el.volume.iter().copied())));
            let threshold = init("threshold", bytemuck::cast_slice(&thresholds));
            let ratio = zeros("ratio", 4 * ne);
            let candidates = zeros("candidates", 4 * (ne + 1));
            let pass = pass(
                K::Fracture,
                Threads::Elems,
                &[(0, &b.params), (1, &b.elem_out), (2, &volume), (3, &threshold), (4, &ratio), (5, &candidates)],
            );
            FractureStage { ratio, candidates, pass, _volume: volume, _threshold: threshold }
        });
        let timer = dev.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| Timer {
            set: dev.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("phases"),
                ty: wgpu::QueryType::Timestamp,
                count: TIMESTAMPS,
            }),
            resolve: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 8 * TIMESTAMPS as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            period_ns: ctx.queue.get_timestamp_period() as f64,
        });
        let params = GpuParams {
            n_nodes: n as u32,
            n_elems: ne as u32,
            n_upper: lists.num_upper() as u32,
            n_dofs: 3 * n as u32,
            n_partials,
            ..Default::default()
        };
        Ok(Self {
            ctx,
            model,
            groups,
            settings,
            check_every: 8,
            kernels,
            bufs,
            passes,
            params,
            fixed: Vec::new(),
            owner: Vec::new(),
            targets: Vec::new(),
            fracture,
            timer,
            abs_floor: 0.0,
            scratch: ConstraintScratch {
                force: vec![0.0; 3 * n],
                owner: vec![u32::MAX; 3 * n],
                target: vec![0.0; 3 * n],
                mask: vec![0; 3 * n],
                list: Vec::new(),
            },
            time_s: 0.0,
            step: 0,
            n_partials,
        })
    }

    /// The adapter this runs on.
    pub fn adapter(&self) -> String {
        self.ctx.describe()
    }

    fn threads(&self, t: Threads) -> u32 {
        let p = &self.params;
        match t {
            Threads::Nodes => p.n_nodes,
            Threads::Dofs => p.n_dofs,
            Threads::Elems => p.n_elems,
            Threads::Upper => p.n_upper,
            Threads::Fixed => p.n_fixed,
            Threads::One => 1,
        }
    }

    fn record(&self, cpass: &mut wgpu::ComputePass<'_>, pass: &Pass) {
        let k = &self.kernels[pass.kernel];
        let threads = self.threads(pass.threads);
        if threads == 0 {
            return;
        }
        let groups = threads.div_ceil(k.wg);
        let (x, y) = if groups <= 65535 { (groups, 1) } else { (65535, groups.div_ceil(65535)) };
        cpass.set_pipeline(&k.pipeline);
        cpass.set_bind_group(0, &pass.bind, &[]);
        cpass.dispatch_workgroups(x, y, 1);
    }

    /// Records `passes` as one compute pass, writing timestamps `begin`/`end` when timed.
    fn encode(&self, enc: &mut wgpu::CommandEncoder, passes: &[&Pass], begin: Option<u32>, end: Option<u32>) {
        let timestamp_writes = self.timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
            query_set: &t.set,
            beginning_of_pass_write_index: begin,
            end_of_pass_write_index: end,
        });
        let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes });
        for p in passes {
            self.record(&mut cp, p);
        }
    }

    fn submit(&self, passes: &[&Pass]) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut cp = enc.begin_compute_pass(&Default::default());
            for p in passes {
                self.record(&mut cp, p);
            }
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    fn wait(&self) -> Result<(), GpuError> {
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Readback(e.to_string()))
    }

    /// Copies `len` bytes of each (buffer, offset) source into the read-back buffer, maps it and
    /// returns the bytes. Sources sit at 4-byte offsets and a `Vec<u8>` promises no alignment,
    /// so callers decode with `pod_collect_to_vec` / `pod_read_unaligned`, never `cast_slice`
    /// (an 8-byte timestamp at a 4-mod-8 offset panicked in the editor's contact scene).
    fn read(&self, sources: &[(&wgpu::Buffer, u64)]) -> Result<Vec<u8>, GpuError> {
        let total: u64 = sources.iter().map(|(_, len)| len.next_multiple_of(4)).sum();
        // The step's read-backs fit the buffer made for them; the diagnostic downloads
        // (positions, element data, matrix) get a staging buffer of their own.
        let staging;
        let target = if total <= self.bufs.readback.size() {
            &self.bufs.readback
        } else {
            staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("staging"),
                size: total.next_multiple_of(16),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            &staging
        };
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        let mut offset = 0;
        for (buf, len) in sources {
            if *len > 0 {
                enc.copy_buffer_to_buffer(buf, 0, target, offset, *len);
            }
            offset += len.next_multiple_of(4);
        }
        self.ctx.queue.submit([enc.finish()]);
        let slice = target.slice(..offset.max(4));
        slice.map_async(wgpu::MapMode::Read, |_| {});
        self.wait()?;
        let data = slice.get_mapped_range().map_err(|e| GpuError::Readback(e.to_string()))?.to_vec();
        target.unmap();
        Ok(data)
    }

    /// Marks the DOFs prescribed at `t_s` and their target positions; uploads the mask and
    /// list when the set changed.
    fn upload_constraints(&mut self, t_s: f64) {
        let c = &mut self.scratch;
        for &d in &c.list {
            c.owner[d as usize] = u32::MAX;
        }
        c.list.clear();
        for (gi, g) in self.groups.iter().enumerate() {
            for (j, &node) in g.nodes.iter().enumerate() {
                let p = g.target(j, self.model.mesh.rest[node as usize], t_s);
                for k in 0..3 {
                    if g.axes[k] {
                        let d = 3 * node as usize + k;
                        if c.owner[d] == u32::MAX {
                            c.list.push(d as u32);
                        }
                        c.owner[d] = gi as u32;
                        c.target[d] = p[k];
                    }
                }
            }
        }
        c.list.sort_unstable();
        let q = &self.ctx.queue;
        if c.list != self.fixed {
            for &d in &self.fixed {
                c.mask[d as usize] = 0;
            }
            for &d in &c.list {
                c.mask[d as usize] = 1;
            }
            q.write_buffer(&self.bufs.dof_mask, 0, bytemuck::cast_slice(&c.mask));
            if !c.list.is_empty() {
                q.write_buffer(&self.bufs.fixed_dofs, 0, bytemuck::cast_slice(&c.list));
            }
            self.fixed.clone_from(&c.list);
        }
        self.owner.clear();
        self.owner.extend(self.fixed.iter().map(|&d| c.owner[d as usize]));
        self.targets.clear();
        self.targets.extend(self.fixed.iter().map(|&d| c.target[d as usize] as f32));
        if !self.targets.is_empty() {
            q.write_buffer(&self.bufs.targets, 0, bytemuck::cast_slice(&self.targets));
        }
    }

    /// Advances one implicit Euler step on the GPU.
    pub fn step(&mut self) -> Result<StepReport, GpuError> {
        let t_start = Instant::now();
        let s = self.settings;
        let dt = s.dt_s;
        let mut report = StepReport { step: self.step + 1, time_s: self.time_s + dt, ..Default::default() };
        self.upload_constraints(self.time_s + dt);
        let g = s.gravity_m_per_s2.unwrap_or([0.0; 3]);
        let (c_k, c_m) = (s.rayleigh_stiffness * dt + dt * dt, 1.0 + s.rayleigh_mass * dt);
        // The GPU works on displacements, so a scene at rest has b = 0 exactly; the floor only
        // has to stay far below what f32 CG reaches (about 1e-7 of the motion).
        self.abs_floor = self.model.residual_floor(c_k, c_m, dt, 1e-10);
        self.params = GpuParams {
            n_fixed: self.fixed.len() as u32,
            c_k: c_k as f32,
            c_m: c_m as f32,
            dt: dt as f32,
            use_gravity: u32::from(s.gravity_m_per_s2.is_some()),
            gravity_x: g[0] as f32,
            gravity_y: g[1] as f32,
            gravity_z: g[2] as f32,
            max_iter: s.cg.max_iter as u32,
            rel_tol: s.cg.rel_tol as f32,
            precond_kind: match s.preconditioner {
                PreconditionerKind::None => 0,
                PreconditionerKind::Jacobi => 1,
                PreconditionerKind::BlockJacobi => 2,
            },
            warm_start: match (s.warm_start, s.extrapolate && self.step > 0) {
                (false, _) => 0,
                (true, false) => 1,
                (true, true) => 2,
            },
            abs_tol: self.abs_floor as f32,
            ..self.params
        };
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        q.write_buffer(&self.bufs.counters, 0, &[0u8; 16]);
        let p = &self.passes;

        // With timestamp queries the phases go in one submission and the GPU times them;
        // without, each phase is submitted and waited for, and timed on the host.
        let timed = self.timer.is_some();
        let dev = &self.ctx.device;
        let t = Instant::now();
        let mut enc = dev.create_command_encoder(&Default::default());
        self.encode(&mut enc, &[&p.element], Some(0), Some(1));
        if !timed {
            self.ctx.queue.submit([enc.finish()]);
            self.wait()?;
            report.phases.element_ms = ms(t);
            enc = dev.create_command_encoder(&Default::default());
        }
        let t = Instant::now();
        self.encode(&mut enc, &[&p.matrix, &p.rhs], Some(2), Some(3));
        if !timed {
            self.ctx.queue.submit([enc.finish()]);
            self.wait()?;
            report.phases.assembly_ms = ms(t);
            enc = dev.create_command_encoder(&Default::default());
        }
        let t = Instant::now();
        self.encode(
            &mut enc,
            &[
                &p.init_solve,
                &p.prescribe,
                &p.b_red,
                &p.bnorm,
                &p.reduce_bnorm,
                &p.precond_setup,
                &p.r0,
                &p.precond_apply,
                &p.reduce_init,
                &p.update_p,
            ],
            Some(4),
            Some(5),
        );
        self.ctx.queue.submit([enc.finish()]);
        let scalars_len = std::mem::size_of::<GpuCgScalars>() as u64;
        let mut sc: GpuCgScalars =
            bytemuck::pod_read_unaligned(&self.read(&[(&self.bufs.scalars, scalars_len)])?[..scalars_len as usize]);
        if !timed {
            report.phases.boundary_ms = ms(t);
        }

        let t = Instant::now();
        let iteration =
            [&p.spmv, &p.dot_pq, &p.reduce_alpha, &p.update_xr, &p.precond_apply, &p.reduce_beta, &p.update_p];
        let batch: Vec<&Pass> =
            iteration.iter().cycle().take(iteration.len() * self.check_every.max(1) as usize).copied().collect();
        let mut batches = 0;
        while sc.done == 0 && (sc.iterations as usize) < s.cg.max_iter {
            let mut enc = dev.create_command_encoder(&Default::default());
            self.encode(&mut enc, &batch, (batches == 0).then_some(6), Some(7));
            self.ctx.queue.submit([enc.finish()]);
            sc =
                bytemuck::pod_read_unaligned(&self.read(&[(&self.bufs.scalars, scalars_len)])?[..scalars_len as usize]);
            batches += 1;
            if batches > s.cg.max_iter + 1 {
                break;
            }
        }
        report.phases.solve_ms = ms(t);
        let bnorm = (sc.bnorm2 as f64).sqrt();
        let rel = |rr: f32| if bnorm > 0.0 { (rr as f64).sqrt() / bnorm } else { 0.0 };
        report.cg = CgStats {
            iterations: sc.iterations as usize,
            rel_residual: rel(sc.rr),
            initial_rel_residual: rel(sc.rr0),
            converged: sc.breakdown == 0 && (rel(sc.rr) <= s.cg.rel_tol || (sc.rr as f64).sqrt() <= self.abs_floor),
            breakdown: sc.breakdown != 0,
        };

        let t = Instant::now();
        let mut enc = dev.create_command_encoder(&Default::default());
        self.encode(&mut enc, &[&p.finish, &p.reactions, &p.disp_max], Some(8), Some(9));
        if let Some(timer) = &self.timer {
            enc.resolve_query_set(&timer.set, 0..TIMESTAMPS, &timer.resolve, 0);
        }
        self.ctx.queue.submit([enc.finish()]);
        let nf = self.fixed.len() as u64;
        let mut sources = vec![
            (&self.bufs.counters, 16),
            (&self.bufs.react, 4 * nf),
            (&self.bufs.partials, 8 * self.n_partials as u64),
        ];
        if let Some(timer) = &self.timer {
            sources.push((&timer.resolve, 8 * TIMESTAMPS as u64));
        }
        let bytes = self.read(&sources)?;
        if let Some(timer) = &self.timer {
            let off = bytes.len() - 8 * TIMESTAMPS as usize;
            let ts: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes[off..off + 8 * TIMESTAMPS as usize]);
            let span = |a: usize| ts[a + 1].saturating_sub(ts[a]) as f64 * timer.period_ns * 1e-6;
            report.phases.element_ms = span(0);
            report.phases.assembly_ms = span(2);
            report.phases.boundary_ms = span(4);
            report.phases.solve_ms = if batches > 0 { span(6) } else { 0.0 };
            report.phases.rest_ms = span(8);
            report.gpu_timestamps = true;
        }
        let counters: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes[..16]);
        let react: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[16..16 + 4 * nf as usize]);
        let partials: Vec<f32> = bytemuck::pod_collect_to_vec(
            &bytes[16 + 4 * nf as usize..16 + 4 * nf as usize + 8 * self.n_partials as usize],
        );
        report.inverted_elements = counters[0] as usize;
        let bad_react = react.iter().filter(|f| !f.is_finite()).count();
        report.non_finite = counters[1] as usize + bad_react + usize::from(!report.cg.rel_residual.is_finite());
        report.max_displacement_m = partials.iter().step_by(2).fold(0.0f64, |m, &v| m.max(v as f64)).sqrt();
        report.constrained_dofs = self.fixed.len();
        report.reactions =
            self.groups.iter().map(|g| GroupReaction { name: g.name.clone(), ..Default::default() }).collect();
        for ((&d, &o), &f) in self.fixed.iter().zip(&self.owner).zip(&react) {
            self.scratch.force[d as usize] = f as f64;
            let (node, k) = (d as usize / 3, d as usize % 3);
            let gr = &mut report.reactions[o as usize];
            gr.force_n[k] += f as f64;
            let pt = self.groups[o as usize].torque_point_m;
            let x = self.targets_position(node, d);
            let arm = [x[0] - pt[0], x[1] - pt[1], x[2] - pt[2]];
            let mut fv = [0.0; 3];
            fv[k] = f as f64;
            let tq = crate::mesh::cross(arm, fv);
            for j in 0..3 {
                gr.torque_n_m[j] += tq[j];
            }
        }
        if self.timer.is_none() {
            report.phases.rest_ms = ms(t);
        }
        report.phases.total_ms = ms(t_start);
        if report.non_finite > 0 {
            return Err(GpuError::NonFinite { step: report.step, count: report.non_finite as u32 });
        }
        self.time_s += dt;
        self.step += 1;
        Ok(report)
    }

    /// Position used as the torque arm of constrained DOF `d` of `node`: where the step put it
    /// (its targets on the constrained axes; the rest position on unconstrained axes of a
    /// partially constrained node, an approximation the CPU path does not make).
    fn targets_position(&self, node: usize, _d: u32) -> [f64; 3] {
        let mut x = self.model.mesh.rest[node];
        for (k, xk) in x.iter_mut().enumerate() {
            if let Ok(pos) = self.fixed.binary_search(&(3 * node as u32 + k as u32)) {
                *xk = self.targets[pos] as f64;
            }
        }
        x
    }

    /// Force the tissue exerted on the support at `node` in the last step, newtons (zero on
    /// axes that were not prescribed).
    pub fn constraint_force(&self, node: u32) -> [f64; 3] {
        let n = node as usize;
        [0, 1, 2].map(|k| if self.scratch.mask[3 * n + k] != 0 { self.scratch.force[3 * n + k] } else { 0.0 })
    }

    /// The displacement buffer (f32, 3 per node, metres; storage usage), for drawing the
    /// simulated positions without a copy to the CPU.
    pub fn displacement_buffer(&self) -> &wgpu::Buffer {
        &self.bufs.disp
    }

    /// Downloads the current positions (metres, flat).
    pub fn positions(&self) -> Result<Vec<f64>, GpuError> {
        let n = self.model.num_nodes();
        let bytes = self.read(&[(&self.bufs.disp, 12 * n as u64)])?;
        let u: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..12 * n]);
        Ok(self.model.rest_flat().iter().zip(&u).map(|(x, u)| x + f64::from(*u)).collect())
    }

    /// Sets external nodal forces (newtons, flat, 3 per node).
    pub fn set_external_force(&mut self, f: &[f64]) {
        self.ctx.queue.write_buffer(&self.bufs.fext, 0, bytemuck::cast_slice(&f32s(f.iter().copied())));
    }

    /// Sets the element mask (1 active, 0 removed); only it is uploaded.
    pub fn set_active(&mut self, active: &[f64]) {
        self.ctx.queue.write_buffer(&self.bufs.mask, 0, bytemuck::cast_slice(&f32s(active.iter().copied())));
    }

    /// Sets positions and velocities (flat, metres and m/s), e.g. to start from a CPU state.
    pub fn set_state(&mut self, x: &[f64], v: &[f64], time_s: f64) {
        let rest = self.model.rest_flat();
        let u: Vec<f32> = x.iter().zip(&rest).map(|(x, r)| (x - r) as f32).collect();
        self.ctx.queue.write_buffer(&self.bufs.disp, 0, bytemuck::cast_slice(&u));
        self.ctx.queue.write_buffer(&self.bufs.vel, 0, bytemuck::cast_slice(&f32s(v.iter().copied())));
        self.ctx.queue.write_buffer(&self.bufs.vel_prev, 0, bytemuck::cast_slice(&f32s(v.iter().copied())));
        self.time_s = time_s;
    }

    /// Runs only the element kernel at the current positions and returns, per element, the
    /// 20 floats it writes (`h_0..h_3`, `V R sigma R^T` as xx yy zz xy xz yz, mask, pad).
    pub fn element_data(&mut self) -> Result<Vec<f32>, GpuError> {
        self.params.n_elems = self.model.num_tets() as u32;
        self.ctx.queue.write_buffer(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        self.submit(&[&self.passes.element]);
        let ne = self.model.num_tets() as u64;
        let bytes = self.read(&[(&self.bufs.elem_out, 80 * ne)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..80 * ne as usize]))
    }

    /// Fracture criterion on the stresses of the last element phase: returns the active
    /// elements with `max |s_i| / s_max > 1` (ascending), or `None` when the scene has no
    /// fracture stage (then nothing is computed).
    pub fn fracture_candidates(&self) -> Result<Option<Vec<u32>>, GpuError> {
        let Some(f) = &self.fracture else { return Ok(None) };
        self.ctx.queue.write_buffer(&f.candidates, 0, &[0u8; 4]);
        self.submit(&[&f.pass]);
        let ne = self.model.num_tets() as u64;
        let bytes = self.read(&[(&f.candidates, 4 * (ne + 1))])?;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes[..4 * (ne as usize + 1)]);
        let count = words[0] as usize;
        let mut list = words[1..1 + count].to_vec();
        list.sort_unstable();
        Ok(Some(list))
    }

    /// `max |s_i| / s_max` per element from the last [`Self::fracture_candidates`] call (the
    /// stress colouring of the paper's Fig. 14); `None` without a fracture stage.
    pub fn fracture_ratios(&self) -> Result<Option<Vec<f32>>, GpuError> {
        let Some(f) = &self.fracture else { return Ok(None) };
        let ne = self.model.num_tets() as u64;
        let bytes = self.read(&[(&f.ratio, 4 * ne)])?;
        Ok(Some(bytemuck::pod_collect_to_vec(&bytes[..4 * ne as usize])))
    }

    /// The system matrix values of the last step (9 per stored block, the model's pattern).
    pub fn matrix_values(&self) -> Result<Vec<f32>, GpuError> {
        let nnz = self.model.pattern.nnz() as u64;
        let bytes = self.read(&[(&self.bufs.values, 36 * nnz)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..36 * nnz as usize]))
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirrored_structs_match_wgsl_sizes_and_offsets() {
        assert_eq!(std::mem::size_of::<GpuParams>(), 80);
        assert_eq!(std::mem::offset_of!(GpuParams, c_k), 16);
        assert_eq!(std::mem::offset_of!(GpuParams, gravity_x), 32);
        assert_eq!(std::mem::offset_of!(GpuParams, max_iter), 48);
        assert_eq!(std::mem::offset_of!(GpuParams, warm_start), 64);
        assert_eq!(std::mem::size_of::<GpuCgScalars>(), 48);
        assert_eq!(std::mem::offset_of!(GpuCgScalars, done), 28);
        assert_eq!(std::mem::offset_of!(GpuCgScalars, iterations), 32);
        // The WGSL side, through naga's layouter.
        let module = naga::front::wgsl::parse_str(&shaders::source("cg")).expect("cg.wgsl parses");
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        for (_, ty) in module.types.iter() {
            let Some(name) = ty.name.as_deref() else { continue };
            let (size, members) = match &ty.inner {
                naga::TypeInner::Struct { members, span } => (*span, members),
                _ => continue,
            };
            let offsets: Vec<(String, u32)> =
                members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect();
            let off = |n: &str| offsets.iter().find(|(m, _)| m == n).map(|x| x.1);
            match name {
                "Params" => {
                    assert_eq!(size as usize, std::mem::size_of::<GpuParams>());
                    assert_eq!(off("c_k"), Some(16));
                    assert_eq!(off("gravity_x"), Some(32));
                    assert_eq!(off("max_iter"), Some(48));
                    assert_eq!(off("warm_start"), Some(64));
                }
                "CgScalars" => {
                    assert_eq!(size as usize, std::mem::size_of::<GpuCgScalars>());
                    assert_eq!(off("done"), Some(28));
                    assert_eq!(off("iterations"), Some(32));
                }
                _ => {}
            }
        }
    }

    #[test]
    fn every_shader_validates_through_naga() {
        for (name, _) in shaders::KERNELS {
            let src = shaders::source(name);
            let module = naga::front::wgsl::parse_str(&src)
                .unwrap_or_else(|e| panic!("{name}.wgsl: {}", e.emit_to_string(&src)));
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
                .validate(&module)
                .unwrap_or_else(|e| panic!("{name}.wgsl: {e:?}"));
        }
    }
}
