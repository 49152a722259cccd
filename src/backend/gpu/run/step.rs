//! Runners of the step's boundary and update kernels (`step.wgsl`) and of the largest
//! displacement (`cg.wgsl` `disp_max_partial`).

use super::{Rig, expect_len};
use crate::backend::gpu::GpuError;
use crate::backend::gpu::buffers::slide_record;
use crate::backend::gpu::contact::{ContactGather, RECORD_WORDS, decode};
use crate::backend::gpu::layout::GpuParams;
use crate::contact::{ContactQuery, GatheredPositions};
use crate::model::Model;

/// Panics unless every DOF of `fixed` names a DOF of `n` nodes.
fn check_fixed(runner: &str, fixed: &[u32], n: usize) {
    if let Some(d) = fixed.iter().find(|&&d| d as usize >= 3 * n) {
        panic!("{runner}: constrained DOF {d} is out of range for {n} nodes");
    }
}

/// Input of [`run_init_solve`].
#[derive(Clone, Copy, Debug)]
pub struct InitSolveInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// Per DOF: 1 where constrained.
    pub dof_mask: &'a [u32],
    /// The last velocity `v`, 3 per node.
    pub velocity: &'a [f32],
    /// The velocity before it, `v_prev`, 3 per node.
    pub previous_velocity: &'a [f32],
    /// The warm start as in [`GpuParams::warm_start`]: 0 from zero, 1 from `v`, 2 extrapolated
    /// `2 v - v_prev`.
    pub warm_start: u32,
}

/// Output of [`run_init_solve`].
#[derive(Clone, Debug, PartialEq)]
pub struct InitSolveOutput {
    /// The initial guess: the warm start on free DOFs, 0 on constrained ones.
    pub sol: Vec<f32>,
    /// The prescribed velocities, all 0 (`prescribe` fills them next).
    pub vd: Vec<f32>,
}

/// The warm start of the solve (`step.wgsl` `init_solve`), one invocation per DOF.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_init_solve(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &InitSolveInput<'_>,
) -> Result<InitSolveOutput, GpuError> {
    const NAME: &str = "run_init_solve";
    let m = input.model;
    let n3 = 3 * m.num_nodes();
    expect_len(NAME, "dof_mask", input.dof_mask.len(), n3);
    expect_len(NAME, "velocity", input.velocity.len(), n3);
    expect_len(NAME, "previous_velocity", input.previous_velocity.len(), n3);
    let params = GpuParams { warm_start: input.warm_start, ..GpuParams::for_scene(m) };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.dof_mask, input.dof_mask);
    rig.upload(&b.vel, input.velocity);
    rig.upload(&b.vel_prev, input.previous_velocity);
    rig.poison(&b.sol, n3);
    rig.poison(&b.vd, n3);
    rig.dispatch(&[&rig.passes.init_solve]);
    Ok(InitSolveOutput { sol: rig.download(&b.sol, n3)?, vd: rig.download(&b.vd, n3)? })
}

/// Input of [`run_prescribe`].
#[derive(Clone, Copy, Debug)]
pub struct PrescribeInput<'a> {
    /// The scene (its rest positions).
    pub model: &'a Model,
    /// The constrained DOFs `d = 3 node + axis`.
    pub fixed_dofs: &'a [u32],
    /// Their target positions, metres, one per constrained DOF.
    pub targets: &'a [f32],
    /// Displacement from rest, metres, 3 per node.
    pub displacement: &'a [f32],
    /// Time step, s.
    pub dt_s: f32,
}

/// The prescribed velocities (`step.wgsl` `prescribe`), one invocation per constrained DOF:
/// `vd_d = (target_d - (X_d + u_d)) / dt`. Returns `vd`, 3 per node, 0 off the list (as
/// `init_solve` leaves it in the step).
///
/// # Panics
/// When an input's length does not fit the model or a DOF is out of range.
pub fn run_prescribe(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &PrescribeInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_prescribe";
    let m = input.model;
    let n = m.num_nodes();
    expect_len(NAME, "targets", input.targets.len(), input.fixed_dofs.len());
    expect_len(NAME, "displacement", input.displacement.len(), 3 * n);
    check_fixed(NAME, input.fixed_dofs, n);
    let params = GpuParams { n_fixed: input.fixed_dofs.len() as u32, dt: input.dt_s, ..GpuParams::for_scene(m) };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.fixed_dofs, input.fixed_dofs);
    rig.upload(&b.targets, input.targets);
    rig.upload(&b.disp, input.displacement);
    rig.dispatch(&[&rig.passes.prescribe]);
    rig.download(&b.vd, 3 * n)
}

/// Input of [`run_finish`].
#[derive(Clone, Copy, Debug)]
pub struct FinishInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// Per DOF: 1 where constrained.
    pub dof_mask: &'a [u32],
    /// The velocity before the step, 3 per node.
    pub velocity: &'a [f32],
    /// The solve's solution, 3 per node (used on free DOFs).
    pub sol: &'a [f32],
    /// The prescribed velocities, 3 per node (used on constrained DOFs).
    pub vd: &'a [f32],
    /// Displacement before the step, metres, 3 per node.
    pub displacement: &'a [f32],
    /// Time step, s.
    pub dt_s: f32,
}

/// Output of [`run_finish`].
#[derive(Clone, Debug, PartialEq)]
pub struct FinishOutput {
    /// The new velocity: `sol` on free DOFs, `vd` on constrained ones.
    pub velocity: Vec<f32>,
    /// The velocity before the step.
    pub previous_velocity: Vec<f32>,
    /// `u + dt v` with the new velocity.
    pub displacement: Vec<f32>,
}

/// The end of the step (`step.wgsl` `finish`), one invocation per DOF: `v_prev = v`,
/// `v = sol` (free) or `vd` (constrained), `u += dt v`.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_finish(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &FinishInput<'_>,
) -> Result<FinishOutput, GpuError> {
    const NAME: &str = "run_finish";
    let m = input.model;
    let n3 = 3 * m.num_nodes();
    for (what, len) in [
        ("dof_mask", input.dof_mask.len()),
        ("velocity", input.velocity.len()),
        ("sol", input.sol.len()),
        ("vd", input.vd.len()),
        ("displacement", input.displacement.len()),
    ] {
        expect_len(NAME, what, len, n3);
    }
    let params = GpuParams { dt: input.dt_s, ..GpuParams::for_scene(m) };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.dof_mask, input.dof_mask);
    rig.upload(&b.vel, input.velocity);
    rig.upload(&b.sol, input.sol);
    rig.upload(&b.vd, input.vd);
    rig.upload(&b.disp, input.displacement);
    rig.poison(&b.vel_prev, n3);
    rig.dispatch(&[&rig.passes.finish]);
    Ok(FinishOutput {
        velocity: rig.download(&b.vel, n3)?,
        previous_velocity: rig.download(&b.vel_prev, n3)?,
        displacement: rig.download(&b.disp, n3)?,
    })
}

/// Input of [`run_reactions`].
#[derive(Clone, Copy, Debug)]
pub struct ReactionsInput<'a> {
    /// The scene, whose pattern the matrix has.
    pub model: &'a Model,
    /// `A`, 9 values per stored block of `model.pattern` (row-major).
    pub values: &'a [f32],
    /// The constrained DOFs `d = 3 node + axis`.
    pub fixed_dofs: &'a [u32],
    /// The new velocity `v`, 3 per node.
    pub velocity: &'a [f32],
    /// The right-hand side `b`, 3 per node.
    pub rhs: &'a [f32],
    /// Time step, s.
    pub dt_s: f32,
}

/// The force the tissue exerts on each constrained DOF (`step.wgsl` `reactions`), one
/// invocation per constrained DOF: `(b - A v)_d / dt`. Returns one value per DOF of
/// `fixed_dofs`, newtons.
///
/// # Panics
/// When an input's length does not fit the model or a DOF is out of range.
pub fn run_reactions(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &ReactionsInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_reactions";
    let m = input.model;
    let n = m.num_nodes();
    let nf = input.fixed_dofs.len();
    expect_len(NAME, "values", input.values.len(), 9 * m.pattern.nnz());
    expect_len(NAME, "velocity", input.velocity.len(), 3 * n);
    expect_len(NAME, "rhs", input.rhs.len(), 3 * n);
    check_fixed(NAME, input.fixed_dofs, n);
    let params = GpuParams { n_fixed: nf as u32, dt: input.dt_s, ..GpuParams::for_scene(m) };
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.values, input.values);
    rig.upload(&b.fixed_dofs, input.fixed_dofs);
    rig.upload(&b.vel, input.velocity);
    rig.upload(&b.rhs, input.rhs);
    rig.poison(&b.react, nf);
    rig.dispatch(&[&rig.passes.reactions]);
    rig.download(&b.react, nf)
}

/// Input of [`run_slides`].
#[derive(Clone, Copy, Debug)]
pub struct SlidesInput<'a> {
    /// The scene, whose pattern the matrix has.
    pub model: &'a Model,
    /// `A`, 9 values per stored block of `model.pattern` (row-major).
    pub values: &'a [f32],
    /// The right-hand side `b`, 3 per node.
    pub rhs: &'a [f32],
    /// The displacement at the step's start (for the springs' right-hand side), 3 per node.
    pub displacement: &'a [f32],
    /// The displacement after the step (for the forces), 3 per node.
    pub displacement_after: &'a [f32],
    /// The sliding nodes (distinct nodes).
    pub slides: &'a [crate::constraints::SlidingNode],
    /// Time step, s.
    pub dt_s: f32,
}

/// Output of [`run_slides`].
#[derive(Clone, Debug, PartialEq)]
pub struct SlidesOutput {
    /// `A` with the springs added.
    pub values: Vec<f32>,
    /// `b` with the springs' terms added.
    pub rhs: Vec<f32>,
    /// The force each sliding node exerts on its instrument after the step, 3 per slide.
    pub forces: Vec<f32>,
}

/// The sliding contact nodes' springs (`slide.wgsl` `slide_add`, then `slide_force` on the
/// displacement after the step), one invocation per slide.
///
/// # Panics
/// When an input's length does not fit the model or a slide names a node out of range.
pub fn run_slides(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &SlidesInput<'_>,
) -> Result<SlidesOutput, GpuError> {
    const NAME: &str = "run_slides";
    let m = input.model;
    let n = m.num_nodes();
    expect_len(NAME, "values", input.values.len(), 9 * m.pattern.nnz());
    expect_len(NAME, "rhs", input.rhs.len(), 3 * n);
    expect_len(NAME, "displacement", input.displacement.len(), 3 * n);
    expect_len(NAME, "displacement_after", input.displacement_after.len(), 3 * n);
    if let Some(s) = input.slides.iter().find(|s| s.node as usize >= n) {
        panic!("{NAME}: sliding node {} is out of range for {n} nodes", s.node);
    }
    let ns = input.slides.len();
    let params = GpuParams { n_slides: ns as u32, dt: input.dt_s, ..GpuParams::for_scene(m) };
    let mut rig = Rig::new(NAME, device, queue, m, params);
    rig.bufs.grow_slides(device, ns);
    rig.passes.rebind_slides(device, &rig.pipelines, &rig.bufs);
    let b = &rig.bufs;
    let records: Vec<f32> = input.slides.iter().flat_map(|s| slide_record(s, m.mesh.rest[s.node as usize])).collect();
    rig.upload(&b.slides, &records);
    rig.upload(&b.values, input.values);
    rig.upload(&b.rhs, input.rhs);
    rig.upload(&b.disp, input.displacement);
    rig.dispatch(&[&rig.passes.slide_add]);
    let values = rig.download(&b.values, input.values.len())?;
    let rhs = rig.download(&b.rhs, 3 * n)?;
    rig.upload(&b.disp, input.displacement_after);
    rig.poison(&b.react, 3 * ns);
    rig.dispatch(&[&rig.passes.slide_force]);
    Ok(SlidesOutput { values, rhs, forces: rig.download(&b.react, 3 * ns)? })
}

/// Input of [`run_disp_max`].
#[derive(Clone, Copy, Debug)]
pub struct DispMaxInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// Displacement from rest, metres, 3 per node.
    pub displacement: &'a [f32],
}

/// Output of [`run_disp_max`].
#[derive(Clone, Debug, PartialEq)]
pub struct DispMaxOutput {
    /// `max_i |u_i|`, metres, as the step reports it (the largest partial, on the host).
    pub max_displacement_m: f32,
    /// `max |u_i|^2` over each workgroup's 256 nodes (nodes `256 w .. 256 w + 255`).
    pub workgroup_max2: Vec<f32>,
}

/// The largest displacement (`cg.wgsl` `disp_max_partial`): partial maxima of `|u_i|^2` per
/// 256 nodes on the GPU, their maximum on the host as in the step.
///
/// # Panics
/// When `displacement` does not have 3 values per node.
pub fn run_disp_max(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &DispMaxInput<'_>,
) -> Result<DispMaxOutput, GpuError> {
    const NAME: &str = "run_disp_max";
    let m = input.model;
    expect_len(NAME, "displacement", input.displacement.len(), 3 * m.num_nodes());
    let params = GpuParams::for_scene(m);
    let np = params.n_partials as usize;
    let rig = Rig::new(NAME, device, queue, m, params);
    let b = &rig.bufs;
    rig.upload(&b.disp, input.displacement);
    rig.poison(&b.partials, 2 * np);
    rig.dispatch(&[&rig.passes.disp_max]);
    let partials: Vec<f32> = rig.download(&b.partials, 2 * np)?;
    let workgroup_max2: Vec<f32> = partials.iter().step_by(2).copied().collect();
    let max2 = workgroup_max2.iter().fold(0.0f32, |m, &v| m.max(v));
    Ok(DispMaxOutput { max_displacement_m: max2.sqrt(), workgroup_max2 })
}

/// Input of [`run_contact_broad`].
#[derive(Clone, Debug)]
pub struct ContactBroadInput<'a> {
    /// The scene (its rest positions).
    pub model: &'a Model,
    /// Displacement from rest now, metres, 3 per node.
    pub displacement: &'a [f32],
    /// Displacement at the last query, 3 per node.
    pub displacement_last: &'a [f32],
    /// The query.
    pub query: ContactQuery<'a>,
}

/// The contact broad phase (`contact.wgsl` `contact_broad`): the records of the query's
/// always-needed nodes and of its surface nodes inside some sphere, decoded as the step does.
///
/// # Panics
/// When a displacement does not have 3 values per node, or the query has more instruments
/// than the broad phase binds.
pub fn run_contact_broad(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &ContactBroadInput<'_>,
) -> Result<GatheredPositions, GpuError> {
    const NAME: &str = "run_contact_broad";
    let m = input.model;
    let n = m.num_nodes();
    expect_len(NAME, "displacement", input.displacement.len(), 3 * n);
    expect_len(NAME, "displacement_last", input.displacement_last.len(), 3 * n);
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let mut gather = ContactGather::new(device, &rig.pipelines, &rig.bufs, n);
    rig.upload(&rig.bufs.disp, input.displacement);
    rig.upload(&gather.disp_last, input.displacement_last);
    let (uploads, threads) = gather.uploads(&input.query).expect("at most the instruments the broad phase binds");
    for (buffer, offset, bytes) in &uploads {
        queue.write_buffer(buffer, *offset, bytes);
    }
    drop(uploads);
    let mut enc = device.create_command_encoder(&Default::default());
    gather.record(&mut enc, &rig.pipelines, threads);
    queue.submit([enc.finish()]);
    let count = rig.download::<u32>(&gather.records, 1)?[0] as usize;
    let words: Vec<u32> = rig.download(&gather.records, 1 + RECORD_WORDS * count.min(gather.capacity))?;
    gather.expect = count;
    Ok(decode(&words[1..], &m.mesh.rest))
}
