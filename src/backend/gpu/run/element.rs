//! Runners of the element-side kernels: the element phase, the two assemblies and the fracture
//! criterion.

use super::{Rig, expect_len};
use crate::backend::gpu::GpuError;
use crate::backend::gpu::layout::GpuParams;
use crate::backend::gpu::passes::FractureStage;
use crate::model::Model;

/// Floats per element record, the element kernel's output and the assemblies' input:
/// `h_0..h_3` (12, the rotated gradients `h_a = R g_a`), `V R sigma R^T` as xx, yy, zz, xy, xz,
/// yz (6), the mask value `w`, and a zero (the f32 image of
/// [`ElementState`](crate::element::ElementState)).
pub const RECORD_LEN: usize = 20;

/// Input of [`run_element`].
#[derive(Clone, Copy, Debug)]
pub struct ElementInput<'a> {
    /// The scene: topology, gradients `g_a`, `V lambda` and `V mu`.
    pub model: &'a Model,
    /// Displacement from rest, metres, 3 per node (`F = I + sum_a u_a g_a^T`).
    pub displacement: &'a [f32],
    /// Warm start of each element's eigenbasis `V` of `F^T F` (9 per element, column-major), as
    /// a previous element phase left it; `None` starts from the identity (a scene's first step).
    pub frames: Option<&'a [f32]>,
    /// Per element: 1 active, 0 removed (copied into each record's `w`; removed elements are
    /// computed all the same).
    pub mask: &'a [f32],
}

/// Output of [`run_element`].
#[derive(Clone, Debug, PartialEq)]
pub struct ElementOutput {
    /// [`RECORD_LEN`] floats per element.
    pub records: Vec<f32>,
    /// The updated eigenbases (9 per element, column-major): the next step's warm start.
    pub frames: Vec<f32>,
    /// Elements with `det F <= 0`.
    pub inverted: u32,
    /// Elements whose `det F` or stress is not finite.
    pub non_finite: u32,
}

/// The element phase (`element.wgsl` `element_main`), one invocation per element: `F`, the
/// rotation `R` from the SVD of `F` (inversion-safe, warm-started from `frames`), `h_a = R g_a`
/// and `V R sigma R^T = 2 V mu (sym(F R^T) - I) + V lambda (tr(R^T F) - 3) I`; the f32 mirror
/// of [`element_record`](crate::element::element_record).
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_element(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &ElementInput<'_>,
) -> Result<ElementOutput, GpuError> {
    const NAME: &str = "run_element";
    let m = input.model;
    let (n, ne) = (m.num_nodes(), m.num_tets());
    expect_len(NAME, "displacement", input.displacement.len(), 3 * n);
    expect_len(NAME, "mask", input.mask.len(), ne);
    if let Some(f) = input.frames {
        expect_len(NAME, "frames", f.len(), 9 * ne);
    }
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let b = &rig.bufs;
    rig.upload(&b.disp, input.displacement);
    rig.upload(&b.mask, input.mask);
    if let Some(f) = input.frames {
        rig.upload(&b.frames, f);
    }
    rig.poison(&b.elem_out, RECORD_LEN * ne);
    rig.dispatch(&[&rig.passes.element]);
    let counters: Vec<u32> = rig.download(&b.counters, 4)?;
    Ok(ElementOutput {
        records: rig.download(&b.elem_out, RECORD_LEN * ne)?,
        frames: rig.download(&b.frames, 9 * ne)?,
        inverted: counters[0],
        non_finite: counters[1],
    })
}

/// Input of [`run_assemble_matrix`].
#[derive(Clone, Copy, Debug)]
pub struct MatrixInput<'a> {
    /// The scene: reduction lists, masses, stiffness coefficients and the matrix pattern.
    pub model: &'a Model,
    /// [`RECORD_LEN`] floats per element (the element phase's output); each record's `w`
    /// scales its element's blocks (0: a removed element).
    pub records: &'a [f32],
    /// Stiffness coefficient `c_k` of `A = c_k K + c_m M`.
    pub c_k: f32,
    /// Mass coefficient `c_m`.
    pub c_m: f32,
}

/// The system matrix by reduction lists (`assemble.wgsl` `assemble_matrix`), one invocation per
/// upper block `(i, j)`: `A_ij = sum over its list of c_k w_e K_ab(e)` (plus `c_m m_i I` on
/// the diagonal) with `K_ab = V lambda h_a h_b^T + V mu (g_a . g_b) I + V mu h_b h_a^T`, written
/// to its position and, transposed, to its mirror's. Returns 9 values per stored block of
/// `model.pattern` (row-major), the f32 mirror of
/// [`ReductionLists::assemble_blocks`](crate::sparse::ReductionLists::assemble_blocks) with
/// [`rotated_block_rows`](crate::element::rotated_block_rows).
///
/// # Panics
/// When `records` does not have [`RECORD_LEN`] floats per element.
pub fn run_assemble_matrix(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &MatrixInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_assemble_matrix";
    let m = input.model;
    expect_len(NAME, "records", input.records.len(), RECORD_LEN * m.num_tets());
    let params = GpuParams { c_k: input.c_k, c_m: input.c_m, ..GpuParams::for_scene(m) };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    let nnz = m.pattern.nnz();
    rig.upload(&b.elem_out, input.records);
    rig.poison(&b.values, 9 * nnz);
    rig.dispatch(&[&rig.passes.matrix]);
    rig.download(&b.values, 9 * nnz)
}

/// Input of [`run_assemble_rhs`].
#[derive(Clone, Copy, Debug)]
pub struct RhsInput<'a> {
    /// The scene: node lists and masses.
    pub model: &'a Model,
    /// [`RECORD_LEN`] floats per element; `w` scales each element's forces.
    pub records: &'a [f32],
    /// Velocity, m/s, 3 per node.
    pub velocity: &'a [f32],
    /// External force, newtons, 3 per node.
    pub external_force: &'a [f32],
    /// Time step, s.
    pub dt_s: f32,
    /// Gravity, m/s^2, when it acts.
    pub gravity_m_per_s2: Option<[f32; 3]>,
}

/// The right-hand side of the implicit step by node lists (`rhs.wgsl` `assemble_rhs`), one
/// invocation per node: `b_i = m_i v_i + dt (f_el_i + f_ext_i + m_i g)` with
/// `f_el_i = - sum over its list of w_e S_e h_a` (the f32 mirror of
/// [`ReductionLists::assemble_nodes`](crate::sparse::ReductionLists::assemble_nodes) with
/// [`node_force`](crate::element::node_force)). Returns 3 values per node.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_assemble_rhs(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &RhsInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_assemble_rhs";
    let m = input.model;
    let n = m.num_nodes();
    expect_len(NAME, "records", input.records.len(), RECORD_LEN * m.num_tets());
    expect_len(NAME, "velocity", input.velocity.len(), 3 * n);
    expect_len(NAME, "external_force", input.external_force.len(), 3 * n);
    let g = input.gravity_m_per_s2.unwrap_or([0.0; 3]);
    let params = GpuParams {
        dt: input.dt_s,
        use_gravity: u32::from(input.gravity_m_per_s2.is_some()),
        gravity_x: g[0],
        gravity_y: g[1],
        gravity_z: g[2],
        ..GpuParams::for_scene(m)
    };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.elem_out, input.records);
    rig.upload(&b.vel, input.velocity);
    rig.upload(&b.fext, input.external_force);
    rig.poison(&b.rhs, 3 * n);
    rig.dispatch(&[&rig.passes.rhs]);
    rig.download(&b.rhs, 3 * n)
}

/// Input of [`run_fracture`].
#[derive(Clone, Copy, Debug)]
pub struct FractureInput<'a> {
    /// The scene: rest volumes, and the fracture threshold of each region's material.
    pub model: &'a Model,
    /// [`RECORD_LEN`] floats per element; only elements with `w > 0` can be candidates.
    pub records: &'a [f32],
}

/// Output of [`run_fracture`].
#[derive(Clone, Debug, PartialEq)]
pub struct FractureOutput {
    /// `max |s_i| / s_max` per element (0 in regions without a threshold).
    pub ratios: Vec<f32>,
    /// The active elements with a ratio above 1, ascending.
    pub candidates: Vec<u32>,
}

/// The fracture criterion (`fracture.wgsl` `fracture_check`), one invocation per element: the
/// principal stresses `s_i` of `sigma = (V R sigma R^T) / V` in closed form, the ratio
/// `max |s_i| / s_max`, and the active elements above 1 appended to a candidate list (returned
/// sorted); the f32 mirror of [`fracture::stress_ratios`](crate::fracture::stress_ratios) and
/// [`fracture::detect`](crate::fracture::detect). As in the simulator, a scene with no
/// threshold anywhere has no fracture stage: then nothing is dispatched and the ratios are 0.
///
/// # Panics
/// When `records` does not have [`RECORD_LEN`] floats per element.
pub fn run_fracture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &FractureInput<'_>,
) -> Result<FractureOutput, GpuError> {
    const NAME: &str = "run_fracture";
    let m = input.model;
    let ne = m.num_tets();
    expect_len(NAME, "records", input.records.len(), RECORD_LEN * ne);
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let Some(stage) = FractureStage::new(device, &rig.pipelines, &rig.bufs, m) else {
        return Ok(FractureOutput { ratios: vec![0.0; ne], candidates: Vec::new() });
    };
    rig.upload(&rig.bufs.elem_out, input.records);
    rig.poison(&stage.ratio, ne);
    rig.dispatch(&[&stage.pass]);
    let words: Vec<u32> = rig.download(&stage.candidates, ne + 1)?;
    let count = (words[0] as usize).min(ne);
    let mut candidates = words[1..1 + count].to_vec();
    candidates.sort_unstable();
    Ok(FractureOutput { ratios: rig.download(&stage.ratio, ne)?, candidates })
}
