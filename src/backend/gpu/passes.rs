//! The step's passes: each kernel bound to the scene's buffers (binding numbers follow each
//! kernel file's declarations), and the fracture criterion's pass, present only when some region
//! has a fracture threshold.

use super::buffers::{Buffers, f32s, init, zeros};
use super::kernels::{Kernel, Pass, Pipelines, Threads, with};
use crate::model::Model;

/// Every pass of a step, built once per scene.
pub(crate) struct PassSet {
    pub(crate) element: Pass,
    pub(crate) matrix: Pass,
    pub(crate) rhs: Pass,
    pub(crate) init_solve: Pass,
    pub(crate) prescribe: Pass,
    pub(crate) b_red: Pass,
    pub(crate) bnorm: Pass,
    pub(crate) reduce_bnorm: Pass,
    pub(crate) precond_setup: Pass,
    pub(crate) r0: Pass,
    pub(crate) precond_apply: Pass,
    pub(crate) reduce_init: Pass,
    pub(crate) update_p: Pass,
    pub(crate) spmv: Pass,
    pub(crate) dot_pq: Pass,
    pub(crate) reduce_alpha: Pass,
    pub(crate) update_xr: Pass,
    pub(crate) reduce_beta: Pass,
    pub(crate) finish: Pass,
    pub(crate) reactions: Pass,
    pub(crate) disp_max: Pass,
    pub(crate) slide_add: Pass,
    pub(crate) slide_force: Pass,
    /// `|res|^2` partials (the true residual after the loop).
    pub(crate) true_rr: Pass,
    /// The warm start's energy test and its drop for zero (after `r0`).
    pub(crate) dot_start: Pass,
    pub(crate) reduce_start: Pass,
    pub(crate) drop_start: Pass,
}

/// The fracture criterion stage: present only when some region has a fracture threshold.
pub(crate) struct FractureStage {
    pub(crate) ratio: wgpu::Buffer,
    pub(crate) candidates: wgpu::Buffer,
    pub(crate) pass: Pass,
    // Kept alive for the bind group.
    _volume: wgpu::Buffer,
    _threshold: wgpu::Buffer,
}

impl PassSet {
    /// Binds every kernel of the step to `b`.
    pub(crate) fn new(dev: &wgpu::Device, k: &Pipelines, b: &Buffers) -> Self {
        let pass =
            |kernel: Kernel, threads: Threads, entries: &[(u32, &wgpu::Buffer)]| k.pass(dev, kernel, threads, entries);
        // Binding numbers follow each kernel file's declarations.
        let mat = [(0, &b.params), (1, &b.row_ptr), (2, &b.cols), (3, &b.values), (4, &b.dof_mask)];
        PassSet {
            element: pass(
                Kernel::Element,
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
                Kernel::Matrix,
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
                Kernel::Rhs,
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
                Kernel::InitSolve,
                Threads::Dofs,
                &[(0, &b.params), (1, &b.dof_mask), (2, &b.vel), (3, &b.sol), (4, &b.vd), (14, &b.vel_prev)],
            ),
            prescribe: pass(
                Kernel::Prescribe,
                Threads::Fixed,
                &[(0, &b.params), (4, &b.vd), (5, &b.fixed_dofs), (6, &b.targets), (7, &b.rest), (8, &b.disp)],
            ),
            b_red: pass(Kernel::Residual, Threads::Nodes, &with(&mat, &[(9, &b.vd), (10, &b.rhs), (11, &b.b_red)])),
            bnorm: pass(Kernel::DotSelf, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (9, &b.b_red)]),
            reduce_bnorm: pass(Kernel::ReduceBnorm, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            precond_setup: pass(
                Kernel::PrecondSetup,
                Threads::Nodes,
                &[(0, &b.params), (3, &b.values), (4, &b.dof_mask), (5, &b.diag_pos), (6, &b.minv)],
            ),
            r0: pass(Kernel::Residual, Threads::Nodes, &with(&mat, &[(9, &b.sol), (10, &b.b_red), (11, &b.res)])),
            precond_apply: pass(Kernel::PrecondApply, Threads::Nodes, &precond_apply_entries(b, &b.dof_mask)),
            reduce_init: pass(Kernel::ReduceInit, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            update_p: pass(Kernel::UpdateP, Threads::Dofs, &[(0, &b.params), (7, &b.scalars), (14, &b.z), (15, &b.p)]),
            spmv: pass(Kernel::Spmv, Threads::Nodes, &with(&mat, &[(7, &b.scalars), (15, &b.p), (16, &b.q)])),
            dot_pq: pass(
                Kernel::DotPq,
                Threads::Nodes,
                &[(0, &b.params), (7, &b.scalars), (8, &b.partials), (15, &b.p), (16, &b.q)],
            ),
            reduce_alpha: pass(Kernel::ReduceAlpha, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            update_xr: pass(
                Kernel::UpdateXr,
                Threads::Dofs,
                &[(0, &b.params), (7, &b.scalars), (12, &b.sol), (13, &b.res), (15, &b.p), (16, &b.q)],
            ),
            reduce_beta: pass(Kernel::ReduceBeta, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            finish: pass(
                Kernel::Finish,
                Threads::Dofs,
                &[
                    (0, &b.params),
                    (1, &b.dof_mask),
                    (2, &b.vel),
                    (3, &b.sol),
                    (4, &b.vd),
                    (8, &b.disp),
                    (14, &b.vel_prev),
                    (15, &b.counters),
                    (16, &b.scalars),
                ],
            ),
            reactions: pass(
                Kernel::Reactions,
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
            disp_max: pass(Kernel::DispMax, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (9, &b.disp)]),
            true_rr: pass(Kernel::DotSelf, Threads::Nodes, &[(0, &b.params), (8, &b.partials), (9, &b.res)]),
            dot_start: pass(
                Kernel::DotStart,
                Threads::Nodes,
                &[(0, &b.params), (8, &b.partials), (9, &b.b_red), (12, &b.sol), (13, &b.res)],
            ),
            reduce_start: pass(Kernel::ReduceStart, Threads::One, &[(0, &b.params), (7, &b.scalars), (8, &b.partials)]),
            drop_start: pass(
                Kernel::DropStart,
                Threads::Dofs,
                &[(0, &b.params), (7, &b.scalars), (9, &b.b_red), (12, &b.sol), (13, &b.res)],
            ),
            slide_add: slide_add(dev, k, b),
            slide_force: slide_force(dev, k, b),
        }
    }

    /// Binds the sliding-node passes again (after [`Buffers::grow_slides`]).
    pub(crate) fn rebind_slides(&mut self, dev: &wgpu::Device, k: &Pipelines, b: &Buffers) {
        self.slide_add = slide_add(dev, k, b);
        self.slide_force = slide_force(dev, k, b);
    }
}

/// `precond_apply`'s buffers, with `held` the multigrid hierarchy's finest mask (`dof_mask`
/// without one: then nothing is held that is free now).
pub(crate) fn precond_apply_entries<'a>(b: &'a Buffers, held: &'a wgpu::Buffer) -> [(u32, &'a wgpu::Buffer); 10] {
    [
        (0, &b.params),
        (3, &b.values),
        (4, &b.dof_mask),
        (5, &b.diag_pos),
        (6, &b.minv),
        (7, &b.scalars),
        (8, &b.partials),
        (13, &b.res),
        (14, &b.z),
        (17, held),
    ]
}

fn slide_add(dev: &wgpu::Device, k: &Pipelines, b: &Buffers) -> Pass {
    k.pass(
        dev,
        Kernel::SlideAdd,
        Threads::Slides,
        &[(0, &b.params), (1, &b.slides), (2, &b.diag_pos), (3, &b.values), (4, &b.rhs), (5, &b.disp)],
    )
}

fn slide_force(dev: &wgpu::Device, k: &Pipelines, b: &Buffers) -> Pass {
    k.pass(dev, Kernel::SlideForce, Threads::Slides, &[(0, &b.params), (1, &b.slides), (5, &b.disp), (6, &b.react)])
}

impl PassSet {
    /// The boundary phase of a step, in order: the warm start, the prescribed velocities, the
    /// reduced right-hand side and its norm, the block inverses, the first residual (the warm
    /// start dropped for zero where it is worse than zero: [`Self::start`]), the
    /// preconditioner `precond` (`z = M^-1 r` with the partials of `r . z`: `precond_apply`, or
    /// a multigrid cycle) and the first `r . z`, and the first search direction.
    pub(crate) fn boundary_phase<'a>(&'a self, precond: &[&'a Pass]) -> Vec<&'a Pass> {
        let (mut out, after) = self.boundary_parts();
        out.extend(precond);
        out.extend(after);
        out
    }

    /// The boundary phase without its preconditioner: what comes before it and after it (so
    /// that the step can time its first application on its own).
    pub(crate) fn boundary_parts(&self) -> (Vec<&Pass>, [&Pass; 2]) {
        let mut before =
            vec![&self.init_solve, &self.prescribe, &self.b_red, &self.bnorm, &self.reduce_bnorm, &self.precond_setup];
        before.extend(self.start());
        (before, [&self.reduce_init, &self.update_p])
    }

    /// The first residual `res = P (b - A x)` of the warm start `x`, and `x = 0`, `res = b`
    /// where that start is further from the solution than zero (`reduce_start`).
    pub(crate) fn start(&self) -> [&Pass; 4] {
        [&self.r0, &self.dot_start, &self.reduce_start, &self.drop_start]
    }

    /// One PCG iteration, in order (see `cg.wgsl`), with the preconditioner `precond`.
    pub(crate) fn cg_iteration<'a>(&'a self, precond: &[&'a Pass]) -> Vec<&'a Pass> {
        let mut out = vec![&self.spmv, &self.dot_pq, &self.reduce_alpha, &self.update_xr];
        out.extend(precond);
        out.extend([&self.reduce_beta, &self.update_p]);
        out
    }

    /// `check_every` (at least one) iterations, submitted between two reads of the scalars.
    pub(crate) fn cg_batch<'a>(&'a self, precond: &[&'a Pass], check_every: u32) -> Vec<&'a Pass> {
        let it = self.cg_iteration(precond);
        it.iter().cycle().take(it.len() * check_every.max(1) as usize).copied().collect()
    }

    /// The end of a step: the true residual `P (b - A x)` into `res` and its squared norm into
    /// the scalars' `bnorm2` (whose value the host has already read), then the velocities and
    /// displacements (`finish` reads that norm: nothing moves after a non-finite solve), the
    /// reactions (of the prescribed DOFs and the sliding nodes) and the largest displacement.
    pub(crate) fn finish_phase(&self) -> [&Pass; 7] {
        [&self.r0, &self.true_rr, &self.reduce_bnorm, &self.finish, &self.reactions, &self.slide_force, &self.disp_max]
    }
}

impl FractureStage {
    /// The stage for `model`, or `None` when no region has a fracture threshold (then nothing
    /// of it is computed or stored).
    pub(crate) fn new(dev: &wgpu::Device, k: &Pipelines, b: &Buffers, model: &Model) -> Option<Self> {
        let ne = model.num_tets();
        let el = &model.elements;
        let thresholds: Vec<f32> = model
            .mesh
            .region
            .iter()
            .map(|&r| model.materials[r as usize].fracture_threshold_pa.unwrap_or(0.0) as f32)
            .collect();
        thresholds.iter().any(|&t| t > 0.0).then(|| {
            let volume = init(dev, "volume", bytemuck::cast_slice(&f32s(el.volume.iter().copied())));
            let threshold = init(dev, "threshold", bytemuck::cast_slice(&thresholds));
            let ratio = zeros(dev, "ratio", 4 * ne);
            let candidates = zeros(dev, "candidates", 4 * (ne + 1));
            let pass = k.pass(
                dev,
                Kernel::Fracture,
                Threads::Elems,
                &[(0, &b.params), (1, &b.elem_out), (2, &volume), (3, &threshold), (4, &ratio), (5, &candidates)],
            );
            FractureStage { ratio, candidates, pass, _volume: volume, _threshold: threshold }
        })
    }
}
