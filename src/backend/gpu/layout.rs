//! Rust mirrors of the WGSL structs in `shaders/common/common.wgsl` (`#[repr(C)]`, bytemuck
//! `Pod`, explicit padding), how the step settings fill them, and the test that checks their
//! sizes and offsets against naga's layout of the WGSL.

use bytemuck::{Pod, Zeroable};

use crate::model::Model;
use crate::solve::PreconditionerKind;
use crate::step::StepSettings;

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
    /// CG relative tolerance of the loop: a step's is 0.9 times the settings' (`STEP_LOOP_MARGIN`).
    pub rel_tol: f32,
    /// DOFs (3 per node).
    pub n_dofs: u32,
    /// 0 none, 1 Jacobi, 2 block-Jacobi, 3 multigrid, 4 multigrid with the sliding nodes'
    /// correction.
    pub precond_kind: u32,
    /// 0: CG from zero, 1: from the last velocity, 2: extrapolated from the last two.
    pub warm_start: u32,
    /// Absolute residual floor.
    pub abs_tol: f32,
    /// Sliding contact nodes (`slide.wgsl`).
    pub n_slides: u32,
    /// Nodes of the multigrid cycle's sliding correction (`mg_slide.wgsl`): those sliding now
    /// and those whose spring the hierarchy's matrix carried.
    pub n_corrected: u32,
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
    /// 1 when the solve's warm start was dropped for zero (further from the solution than
    /// zero in the energy norm).
    pub zero_start: u32,
    /// Padding.
    pub pad: u32,
}
impl GpuParams {
    /// The scene's sizes; the step's fields are set by [`GpuParams::with_step`].
    pub fn for_scene(model: &Model) -> Self {
        let n = model.num_nodes();
        Self {
            n_nodes: n as u32,
            n_elems: model.num_tets() as u32,
            n_upper: model.lists.num_upper() as u32,
            n_dofs: 3 * n as u32,
            n_partials: n.div_ceil(256) as u32,
            ..Default::default()
        }
    }

    /// The step's fields from the settings: the system coefficients, gravity, the CG rule and
    /// preconditioner, the warm start (extrapolated only with `extrapolate_from`: a previous
    /// velocity exists and its solve converged) and the absolute residual floor; `n_fixed`
    /// constrained DOFs.
    pub fn with_step(self, s: &StepSettings, n_fixed: u32, extrapolate_from: bool, abs_floor: f64) -> Self {
        let g = s.gravity_m_per_s2.unwrap_or([0.0; 3]);
        let c = s.system_coefficients();
        Self {
            n_fixed,
            c_k: c.stiffness as f32,
            c_m: c.mass as f32,
            dt: s.dt_s as f32,
            use_gravity: u32::from(s.gravity_m_per_s2.is_some()),
            gravity_x: g[0] as f32,
            gravity_y: g[1] as f32,
            gravity_z: g[2] as f32,
            max_iter: s.max_iter as u32,
            rel_tol: (s.rel_tol * STEP_LOOP_MARGIN) as f32,
            precond_kind: preconditioner_code(s.preconditioner),
            warm_start: match (s.warm_start, s.extrapolate && extrapolate_from) {
                (false, _) => 0,
                (true, false) => 1,
                (true, true) => 2,
            },
            abs_tol: abs_floor as f32,
            ..self
        }
    }
}

/// A step's CG loop on the device stops when its recursive residual (updated in f32) is below
/// this times the tolerance; whether the step converged is decided afterwards on the true
/// residual against the tolerance itself. The step reads its residual back once, at its end,
/// so it cannot restart from the true residual as the CPU and `solve_many` do; the margin
/// covers the two residuals' drift instead. Measured on lavapipe, 150 steps of the blunt
/// dissection at tol 1e-6, with the loop at the tolerance itself / at 0.95 of it / at 0.9:
/// multigrid 4 steps unconverged (their true residual 1.002-1.021 times the tolerance) / none /
/// none, 5.14 / 5.19 / 5.37 iterations a step; block Jacobi (the GPU's `auto`) 15 steps
/// (1.005-1.081 times) / 3 / none, 25.7 / 26.0 / 26.6 iterations; the brain retraction under its
/// own settings (250 steps) 4 / - / none, 12.2 / - / 12.6. The same elements break. At tol
/// 1e-7 no margin helps: the true residual stays 1.0-3.4 times the tolerance on most steps of
/// the blunt dissection, what f32 arithmetic leaves, and those steps are reported unconverged.
pub(crate) const STEP_LOOP_MARGIN: f64 = 0.9;

/// `Params::precond_kind` of a multigrid solve: `precond_setup` does nothing (the hierarchy has
/// its own block inverses).
pub(crate) const PRECOND_MULTIGRID: u32 = 3;

/// `Params::precond_kind` of a multigrid solve with sliding nodes: the cycle wrapped in their
/// correction (`mg_slide.wgsl`), which leaves `precond_apply` only the mask and the dots.
pub(crate) const PRECOND_MULTIGRID_SLIDING: u32 = 4;

/// `Params::precond_kind` for `kind`: 0 none, 1 Jacobi, 2 block-Jacobi (`auto` on the GPU, and
/// multigrid in the single-kernel rigs of `run`, which have no hierarchy; the simulator sets
/// [`PRECOND_MULTIGRID`] or [`PRECOND_MULTIGRID_SLIDING`] itself).
pub(crate) fn preconditioner_code(kind: PreconditionerKind) -> u32 {
    match kind.for_gpu() {
        PreconditionerKind::None => 0,
        PreconditionerKind::Jacobi => 1,
        PreconditionerKind::BlockJacobi | PreconditionerKind::Amg | PreconditionerKind::Auto => 2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Offsets of the named members of WGSL struct `name` in kernel file `file`, with its size.
    fn wgsl_layout(file: &str, name: &str) -> (usize, Vec<(String, u32)>) {
        let module = naga::front::wgsl::parse_str(&super::super::shaders::source(file)).expect("parses");
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        for (_, ty) in module.types.iter() {
            if ty.name.as_deref() != Some(name) {
                continue;
            }
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                let offsets = members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect();
                return (*span as usize, offsets);
            }
        }
        panic!("no struct {name} in {file}.wgsl");
    }

    #[test]
    fn mirrored_structs_match_wgsl_sizes_and_offsets() {
        let (size, members) = wgsl_layout("cg", "Params");
        assert_eq!(size, std::mem::size_of::<GpuParams>());
        let off = |n: &str| members.iter().find(|(m, _)| m == n).map(|x| x.1 as usize);
        assert_eq!(off("c_k"), Some(std::mem::offset_of!(GpuParams, c_k)));
        assert_eq!(off("gravity_x"), Some(std::mem::offset_of!(GpuParams, gravity_x)));
        assert_eq!(off("max_iter"), Some(std::mem::offset_of!(GpuParams, max_iter)));
        assert_eq!(off("warm_start"), Some(std::mem::offset_of!(GpuParams, warm_start)));
        assert_eq!(off("abs_tol"), Some(std::mem::offset_of!(GpuParams, abs_tol)));
        assert_eq!(off("n_slides"), Some(std::mem::offset_of!(GpuParams, n_slides)));
        assert_eq!(off("n_corrected"), Some(std::mem::offset_of!(GpuParams, n_corrected)));
        assert_eq!(std::mem::size_of::<GpuParams>(), 80);
        assert_eq!(std::mem::offset_of!(GpuParams, c_k), 16);
        assert_eq!(std::mem::offset_of!(GpuParams, gravity_x), 32);
        assert_eq!(std::mem::offset_of!(GpuParams, max_iter), 48);
        assert_eq!(std::mem::offset_of!(GpuParams, warm_start), 64);
        let (size, members) = wgsl_layout("cg", "CgScalars");
        assert_eq!(size, std::mem::size_of::<GpuCgScalars>());
        let off = |n: &str| members.iter().find(|(m, _)| m == n).map(|x| x.1 as usize);
        assert_eq!(off("done"), Some(std::mem::offset_of!(GpuCgScalars, done)));
        assert_eq!(off("iterations"), Some(std::mem::offset_of!(GpuCgScalars, iterations)));
        assert_eq!(off("breakdown"), Some(std::mem::offset_of!(GpuCgScalars, breakdown)));
        assert_eq!(off("zero_start"), Some(std::mem::offset_of!(GpuCgScalars, zero_start)));
        assert_eq!(std::mem::size_of::<GpuCgScalars>(), 48);
        assert_eq!(std::mem::offset_of!(GpuCgScalars, done), 28);
        assert_eq!(std::mem::offset_of!(GpuCgScalars, iterations), 32);
    }

    #[test]
    fn step_fields_follow_the_settings() {
        let s = StepSettings { gravity_m_per_s2: Some([0.0, 0.0, -9.81]), ..StepSettings::default() };
        let c = s.system_coefficients();
        let p = GpuParams::default().with_step(&s, 12, false, 1e-9);
        assert_eq!((p.n_fixed, p.c_k, p.c_m), (12, c.stiffness as f32, c.mass as f32));
        assert_eq!((p.use_gravity, p.gravity_z, p.precond_kind, p.warm_start), (1, -9.81, 2, 1));
        assert_eq!(GpuParams::default().with_step(&s, 0, true, 0.0).warm_start, 2);
    }
}
