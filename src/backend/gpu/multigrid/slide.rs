//! The sliding nodes' correction around the GPU's multigrid cycle (`shaders/mg_slide.wgsl`,
//! `precond_kind` 4): the CPU's `SlidePatch` (`backend/cpu/precond.rs`). A sliding node's
//! normal spring is `SLIDE_PENALTY` times stiffer than the tissue and is new at the step it
//! slides from, so a hierarchy refreshed a few steps ago does not know it, and a growing
//! contact patch stalls the solve (the hemisphere press: 7 of 250 steps at the 500-iteration
//! cap without it). Block Jacobi with the step's own diagonal blocks on the sliding rows,
//! before and after the cycle, gives the cycle a residual with those rows resolved.
//!
//! The nodes whose spring the hierarchy's matrix carried (they slid at the step its refresh
//! was asked from) and that slide no more are corrected too, with the step's diagonal, until
//! the next refresh lands: the cycle holds them a thousand times too stiff otherwise (the
//! CPU's rule; there they took 29-52 iterations a step where a fresh hierarchy takes 10-19).
//!
//! Made at the first step that has nodes to correct (a scene without sliding nodes has none of
//! its buffers); the node list is uploaded when it changes.

use super::super::buffers::{Buffers, zeros};
use super::super::kernels::{Kernel, Pass, Pipelines, Threads};

/// The correction's buffers and its passes before and after the cycle.
pub(super) struct SlideCorrection {
    /// The sliding nodes as last uploaded.
    nodes: Vec<u32>,
    /// Room for every node (sliding nodes are distinct).
    node_buf: wgpu::Buffer,
    /// The cycle's input `P (r - A zs)`, per DOF.
    pub(super) r1: wgpu::Buffer,
    /// `S r` and `S (r - A z)` on the sliding nodes, per DOF (`zs` zero elsewhere).
    _zs: wgpu::Buffer,
    _dz: wgpu::Buffer,
    /// `mgs_pre`, `mgs_residual`.
    before: [Pass; 2],
    /// `mgs_mid`, `mgs_post`, `mgs_finish`.
    after: [Pass; 3],
}

impl SlideCorrection {
    /// The buffers for `b`'s scene of `n` nodes, with `held` the hierarchy's finest mask.
    pub(super) fn new(dev: &wgpu::Device, k: &Pipelines, b: &Buffers, held: &wgpu::Buffer, n: usize) -> Self {
        let node_buf = zeros(dev, "mg slide nodes", 4 * n);
        let r1 = zeros(dev, "mg slide r1", 12 * n);
        let zs = zeros(dev, "mg slide zs", 12 * n);
        let dz = zeros(dev, "mg slide dz", 12 * n);
        // Binding numbers follow `mg_slide.wgsl`.
        let (p, ptr, cols, vals, mask, diag) = (&b.params, &b.row_ptr, &b.cols, &b.values, &b.dof_mask, &b.diag_pos);
        let (nodes, res, z, sc) = (&node_buf, &b.res, &b.z, &b.scalars);
        let pass = |kernel, threads, entries: &[(u32, &wgpu::Buffer)]| k.pass(dev, kernel, threads, entries);
        let before = [
            pass(
                Kernel::MgsPre,
                Threads::Corrected,
                &[(0, p), (3, vals), (5, diag), (6, nodes), (7, res), (10, &zs), (13, sc)],
            ),
            pass(
                Kernel::MgsResidual,
                Threads::Nodes,
                &[(0, p), (1, ptr), (2, cols), (3, vals), (4, mask), (7, res), (8, &r1), (10, &zs), (13, sc)],
            ),
        ];
        let after = [
            pass(
                Kernel::MgsMid,
                Threads::Nodes,
                &[(0, p), (3, vals), (4, mask), (5, diag), (8, &r1), (9, z), (10, &zs), (12, held), (13, sc)],
            ),
            pass(
                Kernel::MgsPost,
                Threads::Corrected,
                &[(0, p), (1, ptr), (2, cols), (3, vals), (5, diag), (6, nodes), (7, res), (9, z), (11, &dz), (13, sc)],
            ),
            pass(Kernel::MgsFinish, Threads::Corrected, &[(0, p), (6, nodes), (9, z), (10, &zs), (11, &dz), (13, sc)]),
        ];
        Self { nodes: Vec::new(), node_buf, r1, _zs: zs, _dz: dz, before, after }
    }

    /// Uploads `nodes` (this step's sliding nodes) through `upload` when they changed.
    pub(super) fn set(&mut self, nodes: impl Iterator<Item = u32> + Clone, upload: impl Fn(&wgpu::Buffer, &[u8])) {
        if !self.nodes.iter().copied().eq(nodes.clone()) {
            self.nodes.clear();
            self.nodes.extend(nodes);
            upload(&self.node_buf, bytemuck::cast_slice(&self.nodes));
        }
    }

    /// The nodes as last uploaded.
    pub(super) fn nodes(&self) -> &[u32] {
        &self.nodes
    }

    /// The passes before the cycle: `zs = S r`, the cycle's input `r1 = P (r - A zs)`.
    pub(super) fn before(&self) -> impl Iterator<Item = &Pass> {
        self.before.iter()
    }

    /// The passes after it: `z = P V r1 + zs` (released DOFs given their diagonal), then
    /// `z_s += S (r - A z)_s` and `zs = 0` again.
    pub(super) fn after(&self) -> impl Iterator<Item = &Pass> {
        self.after.iter()
    }
}
