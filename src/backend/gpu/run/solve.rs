//! Runners of the projected PCG kernels (`cg.wgsl`): the masked matrix products, the
//! preconditioner, the reductions with the scalars they form, the vector updates, and the whole
//! solve loop of the step.

use super::{Rig, expect_len};
use crate::backend::gpu::GpuError;
use crate::backend::gpu::layout::{GpuCgScalars, GpuParams, preconditioner_code};
use crate::model::Model;
use crate::solve::PreconditionerKind;

/// A system matrix with its projection: what the masked products and the preconditioner read.
#[derive(Clone, Copy, Debug)]
pub struct SystemInput<'a> {
    /// The scene, whose pattern the matrix has.
    pub model: &'a Model,
    /// 9 values per stored block of `model.pattern` (row-major).
    pub values: &'a [f32],
    /// Per DOF: 1 where constrained (the projection `P` zeroes it), 0 where free.
    pub dof_mask: &'a [u32],
}

impl SystemInput<'_> {
    fn check(&self, runner: &str) {
        let m = self.model;
        expect_len(runner, "values", self.values.len(), 9 * m.pattern.nnz());
        expect_len(runner, "dof_mask", self.dof_mask.len(), 3 * m.num_nodes());
    }

    fn upload(&self, rig: &Rig<'_>) {
        rig.upload(&rig.bufs.values, self.values);
        rig.upload(&rig.bufs.dof_mask, self.dof_mask);
    }
}

/// Input of [`run_residual`].
#[derive(Clone, Copy, Debug)]
pub struct ResidualInput<'a> {
    /// `A` and `P`.
    pub system: SystemInput<'a>,
    /// `x`, 3 per node.
    pub x: &'a [f32],
    /// `b`, 3 per node.
    pub b: &'a [f32],
}

/// `P (b - A x)` (`cg.wgsl` `residual_masked`), one invocation per block row; the step uses it
/// for the reduced right-hand side and the first residual.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_residual(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &ResidualInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_residual";
    let s = &input.system;
    s.check(NAME);
    let n3 = 3 * s.model.num_nodes();
    expect_len(NAME, "x", input.x.len(), n3);
    expect_len(NAME, "b", input.b.len(), n3);
    let rig = Rig::new(NAME, device, queue, s.model, GpuParams::for_scene(s.model));
    let b = &rig.bufs;
    s.upload(&rig);
    // The step's first residual: r = P (b_red - A sol).
    rig.upload(&b.sol, input.x);
    rig.upload(&b.b_red, input.b);
    rig.poison(&b.res, n3);
    rig.dispatch(&[&rig.passes.r0]);
    rig.download(&b.res, n3)
}

/// Input of [`run_spmv`].
#[derive(Clone, Copy, Debug)]
pub struct SpmvInput<'a> {
    /// `A` and `P`.
    pub system: SystemInput<'a>,
    /// `p`, 3 per node.
    pub p: &'a [f32],
}

/// `q = P A p` (`cg.wgsl` `spmv_p`), one invocation per block row.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_spmv(device: &wgpu::Device, queue: &wgpu::Queue, input: &SpmvInput<'_>) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_spmv";
    let s = &input.system;
    s.check(NAME);
    let n3 = 3 * s.model.num_nodes();
    expect_len(NAME, "p", input.p.len(), n3);
    let rig = Rig::new(NAME, device, queue, s.model, GpuParams::for_scene(s.model));
    let b = &rig.bufs;
    s.upload(&rig);
    rig.upload(&b.p, input.p);
    rig.poison(&b.q, n3);
    rig.dispatch(&[&rig.passes.spmv]);
    rig.download(&b.q, n3)
}

/// Input of [`run_precond_setup`].
#[derive(Clone, Copy, Debug)]
pub struct PrecondSetupInput<'a> {
    /// `A` (its diagonal blocks) and `P`.
    pub system: SystemInput<'a>,
    /// Which preconditioner.
    pub kind: PreconditionerKind,
}

/// The preconditioner (`cg.wgsl` `precond_setup`), one invocation per node: the inverse of the
/// node's diagonal block (of its diagonal for Jacobi, the identity for none) with constrained
/// rows and columns replaced by the identity, then zeroed there; 9 values per node
/// (row-major), the f32 mirror of [`BlockDiagonal::update`](crate::solve::BlockDiagonal::update).
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_precond_setup(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &PrecondSetupInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_precond_setup";
    let s = &input.system;
    s.check(NAME);
    let n = s.model.num_nodes();
    let params = GpuParams { precond_kind: preconditioner_code(input.kind), ..GpuParams::for_scene(s.model) };
    let rig = Rig::new(NAME, device, queue, s.model, params);
    s.upload(&rig);
    rig.poison(&rig.bufs.minv, 9 * n);
    rig.dispatch(&[&rig.passes.precond_setup]);
    rig.download(&rig.bufs.minv, 9 * n)
}

/// Input of [`run_precond_apply`].
#[derive(Clone, Copy, Debug)]
pub struct PrecondApplyInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// `M^-1`, 9 per node (row-major), as [`run_precond_setup`] makes it.
    pub minv: &'a [f32],
    /// `r`, 3 per node.
    pub r: &'a [f32],
}

/// Output of [`run_precond_apply`].
#[derive(Clone, Debug, PartialEq)]
pub struct PrecondApplyOutput {
    /// `z = M^-1 r`, 3 per node.
    pub z: Vec<f32>,
    /// `r . z`.
    pub rz: f32,
    /// `r . r`.
    pub rr: f32,
}

/// `z = M^-1 r` with the partial sums of `r . z` and `r . r` per 256 nodes (`cg.wgsl`
/// `precond_apply`), then `reduce_init`, which sums the partials into the CG scalars (alone,
/// `precond_apply` leaves only per-workgroup partials).
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_precond_apply(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &PrecondApplyInput<'_>,
) -> Result<PrecondApplyOutput, GpuError> {
    const NAME: &str = "run_precond_apply";
    let m = input.model;
    let n = m.num_nodes();
    expect_len(NAME, "minv", input.minv.len(), 9 * n);
    expect_len(NAME, "r", input.r.len(), 3 * n);
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let (b, p) = (&rig.bufs, &rig.passes);
    rig.upload(&b.minv, input.minv);
    rig.upload(&b.res, input.r);
    rig.poison(&b.z, 3 * n);
    rig.dispatch(&[&p.precond_apply, &p.reduce_init]);
    let sc = rig.scalars()?;
    Ok(PrecondApplyOutput { z: rig.download(&b.z, 3 * n)?, rz: sc.rz, rr: sc.rr })
}

/// Input of [`run_dot_self`].
#[derive(Clone, Copy, Debug)]
pub struct DotSelfInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// `v`, 3 per node.
    pub v: &'a [f32],
}

/// `|v|^2`: partial sums per 256 nodes (`cg.wgsl` `dot_self`), then `reduce_bnorm`, which sums
/// them (the step's `|b|^2`).
///
/// # Panics
/// When `v` does not have 3 values per node.
pub fn run_dot_self(device: &wgpu::Device, queue: &wgpu::Queue, input: &DotSelfInput<'_>) -> Result<f32, GpuError> {
    const NAME: &str = "run_dot_self";
    let m = input.model;
    expect_len(NAME, "v", input.v.len(), 3 * m.num_nodes());
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let p = &rig.passes;
    rig.upload(&rig.bufs.b_red, input.v);
    rig.dispatch(&[&p.bnorm, &p.reduce_bnorm]);
    Ok(rig.scalars()?.bnorm2)
}

/// Input of [`run_dot_pq`].
#[derive(Clone, Copy, Debug)]
pub struct DotPqInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// `p`, 3 per node.
    pub p: &'a [f32],
    /// `q`, 3 per node.
    pub q: &'a [f32],
    /// The current `r . z`.
    pub rz: f32,
}

/// Output of [`run_dot_pq`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DotPqOutput {
    /// `p . q`.
    pub pq: f32,
    /// `alpha = rz / pq`, 0 after a breakdown.
    pub alpha: f32,
    /// `p . q` was not positive or not finite (the operator is not positive definite).
    pub breakdown: bool,
}

/// `p . q`: partial sums per 256 nodes (`cg.wgsl` `dot_pq`), then `reduce_alpha`, which sums
/// them and forms `alpha = rz / pq`, or flags a breakdown.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_dot_pq(device: &wgpu::Device, queue: &wgpu::Queue, input: &DotPqInput<'_>) -> Result<DotPqOutput, GpuError> {
    const NAME: &str = "run_dot_pq";
    let m = input.model;
    let n3 = 3 * m.num_nodes();
    expect_len(NAME, "p", input.p.len(), n3);
    expect_len(NAME, "q", input.q.len(), n3);
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let (b, p) = (&rig.bufs, &rig.passes);
    rig.upload(&b.p, input.p);
    rig.upload(&b.q, input.q);
    rig.upload(&b.scalars, &[GpuCgScalars { rz: input.rz, ..Default::default() }]);
    rig.dispatch(&[&p.dot_pq, &p.reduce_alpha]);
    let sc = rig.scalars()?;
    Ok(DotPqOutput { pq: sc.pq, alpha: sc.alpha, breakdown: sc.breakdown != 0 })
}

/// Input of [`run_update_xr`].
#[derive(Clone, Copy, Debug)]
pub struct UpdateXrInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// The step length.
    pub alpha: f32,
    /// `x`, 3 per node.
    pub x: &'a [f32],
    /// `r`, 3 per node.
    pub r: &'a [f32],
    /// `p`, 3 per node.
    pub p: &'a [f32],
    /// `q = P A p`, 3 per node.
    pub q: &'a [f32],
}

/// Output of [`run_update_xr`].
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateXrOutput {
    /// `x + alpha p`.
    pub x: Vec<f32>,
    /// `r - alpha q`.
    pub r: Vec<f32>,
}

/// `x += alpha p`, `r -= alpha q` (`cg.wgsl` `update_xr`), one invocation per DOF, with
/// `alpha` written into the CG scalars where `reduce_alpha` leaves it.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_update_xr(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &UpdateXrInput<'_>,
) -> Result<UpdateXrOutput, GpuError> {
    const NAME: &str = "run_update_xr";
    let m = input.model;
    let n3 = 3 * m.num_nodes();
    for (what, v) in [("x", input.x), ("r", input.r), ("p", input.p), ("q", input.q)] {
        expect_len(NAME, what, v.len(), n3);
    }
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let b = &rig.bufs;
    rig.upload(&b.sol, input.x);
    rig.upload(&b.res, input.r);
    rig.upload(&b.p, input.p);
    rig.upload(&b.q, input.q);
    rig.upload(&b.scalars, &[GpuCgScalars { alpha: input.alpha, ..Default::default() }]);
    rig.dispatch(&[&rig.passes.update_xr]);
    Ok(UpdateXrOutput { x: rig.download(&b.sol, n3)?, r: rig.download(&b.res, n3)? })
}

/// Input of [`run_update_p`].
#[derive(Clone, Copy, Debug)]
pub struct UpdatePInput<'a> {
    /// The scene (its size).
    pub model: &'a Model,
    /// `beta = (r . z)_new / (r . z)`.
    pub beta: f32,
    /// `z = M^-1 r`, 3 per node.
    pub z: &'a [f32],
    /// `p`, 3 per node.
    pub p: &'a [f32],
}

/// `p = z + beta p` (`cg.wgsl` `update_p`), one invocation per DOF, with `beta` written into
/// the CG scalars where `reduce_beta` leaves it.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_update_p(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    input: &UpdatePInput<'_>,
) -> Result<Vec<f32>, GpuError> {
    const NAME: &str = "run_update_p";
    let m = input.model;
    let n3 = 3 * m.num_nodes();
    expect_len(NAME, "z", input.z.len(), n3);
    expect_len(NAME, "p", input.p.len(), n3);
    let rig = Rig::new(NAME, device, queue, m, GpuParams::for_scene(m));
    let b = &rig.bufs;
    rig.upload(&b.z, input.z);
    rig.upload(&b.p, input.p);
    rig.upload(&b.scalars, &[GpuCgScalars { beta: input.beta, ..Default::default() }]);
    rig.dispatch(&[&rig.passes.update_p]);
    rig.download(&b.p, n3)
}

/// Input of [`run_pcg`].
#[derive(Clone, Copy, Debug)]
pub struct PcgInput<'a> {
    /// `A` and `P`.
    pub system: SystemInput<'a>,
    /// The right-hand side, 3 per node (its constrained entries are projected out).
    pub b: &'a [f32],
    /// The initial guess, 3 per node (its constrained entries are taken as 0).
    pub x0: &'a [f32],
    /// The preconditioner.
    pub preconditioner: PreconditionerKind,
    /// Stop when `|r| <= max(rel_tol |b|, abs_tol)` ...
    pub rel_tol: f32,
    /// ... (the absolute floor) ...
    pub abs_tol: f32,
    /// ... or after this many iterations.
    pub max_iter: u32,
    /// Read the scalars back every this many iterations (the simulator's `check_every`).
    pub check_every: u32,
}

/// Output of [`run_pcg`].
#[derive(Clone, Debug, PartialEq)]
pub struct PcgOutput {
    /// The solution, 3 per node (0 on constrained DOFs).
    pub x: Vec<f32>,
    /// The CG scalars at the end: `iterations`, `rr` (the recursive residual's `|r|^2`), `rr0`,
    /// `bnorm2`, `done`, `breakdown`.
    pub scalars: GpuCgScalars,
    /// Batches of `check_every` iterations submitted.
    pub batches: u32,
}

/// Projected PCG on `P A P x = P b` as the step runs it, with no prescribed values: the
/// step's boundary phase (`init_solve` from the warm start `x0`, `prescribe` with no DOFs to
/// write, `residual_masked` for `P b`, `dot_self` and `reduce_bnorm` for `|b|^2`,
/// `precond_setup`, `residual_masked` for `r_0`, `precond_apply`, `reduce_init`, `update_p`),
/// then batches of iterations (`spmv_p`, `dot_pq`, `reduce_alpha`, `update_xr`,
/// `precond_apply`, `reduce_beta`, `update_p`) until the scalars say done. The f32 mirror of
/// [`pcg`](crate::solve::pcg) on [`Projected`](crate::solve::Projected) with a
/// [`BlockDiagonal`](crate::solve::BlockDiagonal) preconditioner.
///
/// # Panics
/// When an input's length does not fit the model.
pub fn run_pcg(device: &wgpu::Device, queue: &wgpu::Queue, input: &PcgInput<'_>) -> Result<PcgOutput, GpuError> {
    const NAME: &str = "run_pcg";
    let s = &input.system;
    s.check(NAME);
    let n3 = 3 * s.model.num_nodes();
    expect_len(NAME, "b", input.b.len(), n3);
    expect_len(NAME, "x0", input.x0.len(), n3);
    let params = GpuParams {
        precond_kind: preconditioner_code(input.preconditioner),
        // Warm start from the last velocity, which holds x0 here.
        warm_start: 1,
        rel_tol: input.rel_tol,
        abs_tol: input.abs_tol,
        max_iter: input.max_iter,
        ..GpuParams::for_scene(s.model)
    };
    let rig = Rig::new(NAME, device, queue, s.model, params);
    let (b, p) = (&rig.bufs, &rig.passes);
    s.upload(&rig);
    rig.upload(&b.rhs, input.b);
    rig.upload(&b.vel, input.x0);
    rig.dispatch(&p.boundary_phase(&[&p.precond_apply]));
    let mut sc = rig.scalars()?;
    // The simulator's loop (`GpuSimulator::step`).
    let batch = p.cg_batch(&[&p.precond_apply], input.check_every);
    let mut batches = 0;
    while sc.done == 0 && sc.iterations < input.max_iter {
        rig.dispatch(&batch);
        sc = rig.scalars()?;
        batches += 1;
        if batches > input.max_iter.saturating_add(1) {
            break;
        }
    }
    Ok(PcgOutput { x: rig.download(&b.sol, n3)?, scalars: sc, batches })
}
