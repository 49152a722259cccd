//! The compute kernels: one [`Kernel`] enum naming each entry point with its WGSL file and
//! workgroup size, their compiled pipelines, and a [`Pass`] (a kernel bound to its buffers with
//! the thread count it runs over).

use super::layout::GpuParams;
use super::shaders;

/// A compute entry point of the WGSL kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// `element.wgsl` `element_main`: F, R, h_a, V R sigma R^T per element.
    Element,
    /// `assemble.wgsl` `assemble_matrix`: the system matrix by reduction lists.
    Matrix,
    /// `rhs.wgsl` `assemble_rhs`: the right-hand side by node lists.
    Rhs,
    /// `cg.wgsl` `residual_masked`: `out = P (b - A x)`.
    Residual,
    /// `cg.wgsl` `spmv_p`: `q = P A p`.
    Spmv,
    /// `cg.wgsl` `precond_setup`: (block-)Jacobi inverse.
    PrecondSetup,
    /// `cg.wgsl` `precond_apply`: `z = M^-1 r` (after a multigrid cycle: `z` masked), partial
    /// `r . z`.
    PrecondApply,
    /// `cg.wgsl` `dot_pq`: partial `p . q`.
    DotPq,
    /// `cg.wgsl` `dot_self`: partial `v . v`.
    DotSelf,
    /// `cg.wgsl` `reduce_bnorm`: `|b|^2`.
    ReduceBnorm,
    /// `cg.wgsl` `reduce_init`: the first `r . z`.
    ReduceInit,
    /// `cg.wgsl` `reduce_alpha`: `alpha = rz / pq`.
    ReduceAlpha,
    /// `cg.wgsl` `reduce_beta`: `beta`, convergence test.
    ReduceBeta,
    /// `cg.wgsl` `update_xr`: `x += alpha p`, `r -= alpha q`.
    UpdateXr,
    /// `cg.wgsl` `update_p`: `p = z + beta p`.
    UpdateP,
    /// `step.wgsl` `init_solve`: the warm start.
    InitSolve,
    /// `step.wgsl` `prescribe`: prescribed velocities from the targets.
    Prescribe,
    /// `step.wgsl` `finish`: velocities and displacements.
    Finish,
    /// `step.wgsl` `reactions`: `(b - A v)_d / dt`.
    Reactions,
    /// `cg.wgsl` `disp_max_partial`: partial largest displacement.
    DispMax,
    /// `fracture.wgsl` `fracture_check`: the criterion and the candidate list.
    Fracture,
    /// `slide.wgsl` `slide_add`: the sliding nodes' springs into the matrix and right-hand side.
    SlideAdd,
    /// `slide.wgsl` `slide_force`: the sliding nodes' forces on their instruments.
    SlideForce,
    /// `contact.wgsl` `contact_broad`: the contact update's broad phase and gather.
    ContactBroad,
    /// `cg.wgsl` `dot_start`: partial `x . (b + r)` of the warm start.
    DotStart,
    /// `cg.wgsl` `reduce_start`: whether the warm start is dropped.
    ReduceStart,
    /// `cg.wgsl` `drop_start`: `x = 0`, `r = b` for a dropped warm start.
    DropStart,
    /// `multigrid.wgsl` `mg_product`: a level's products (residual, restriction,
    /// prolongation, `r -= A d`).
    MgProduct,
    /// `multigrid.wgsl` `mg_update`: a smoother's update of `d` and `x`.
    MgUpdate,
    /// `multigrid.wgsl` `mg_coarse`: the coarsest level's dense inverse.
    MgCoarse,
    /// `mg_slide.wgsl` `mgs_pre`: `zs = S r` on the sliding nodes.
    MgsPre,
    /// `mg_slide.wgsl` `mgs_residual`: the cycle's input `P (r - A zs)`.
    MgsResidual,
    /// `mg_slide.wgsl` `mgs_mid`: the cycle's output masked, plus `zs`.
    MgsMid,
    /// `mg_slide.wgsl` `mgs_post`: `dz = S (r - A z)` on the sliding nodes.
    MgsPost,
    /// `mg_slide.wgsl` `mgs_finish`: `z += dz`, `zs = 0` on the sliding nodes.
    MgsFinish,
}

impl Kernel {
    /// Every kernel, in pipeline order.
    pub(crate) const ALL: [Kernel; 35] = [
        Kernel::Element,
        Kernel::Matrix,
        Kernel::Rhs,
        Kernel::Residual,
        Kernel::Spmv,
        Kernel::PrecondSetup,
        Kernel::PrecondApply,
        Kernel::DotPq,
        Kernel::DotSelf,
        Kernel::ReduceBnorm,
        Kernel::ReduceInit,
        Kernel::ReduceAlpha,
        Kernel::ReduceBeta,
        Kernel::UpdateXr,
        Kernel::UpdateP,
        Kernel::InitSolve,
        Kernel::Prescribe,
        Kernel::Finish,
        Kernel::Reactions,
        Kernel::DispMax,
        Kernel::Fracture,
        Kernel::SlideAdd,
        Kernel::SlideForce,
        Kernel::ContactBroad,
        Kernel::DotStart,
        Kernel::ReduceStart,
        Kernel::DropStart,
        Kernel::MgProduct,
        Kernel::MgUpdate,
        Kernel::MgCoarse,
        Kernel::MgsPre,
        Kernel::MgsResidual,
        Kernel::MgsMid,
        Kernel::MgsPost,
        Kernel::MgsFinish,
    ];

    /// The kernel file (in `shaders/`, without `.wgsl`), the entry point and the workgroup size.
    pub(crate) const fn spec(self) -> (&'static str, &'static str, u32) {
        match self {
            Kernel::Element => ("element", "element_main", 64),
            Kernel::Matrix => ("assemble", "assemble_matrix", 64),
            Kernel::Rhs => ("rhs", "assemble_rhs", 64),
            Kernel::Residual => ("cg", "residual_masked", 64),
            Kernel::Spmv => ("cg", "spmv_p", 64),
            Kernel::PrecondSetup => ("cg", "precond_setup", 64),
            Kernel::PrecondApply => ("cg", "precond_apply", 256),
            Kernel::DotPq => ("cg", "dot_pq", 256),
            Kernel::DotSelf => ("cg", "dot_self", 256),
            Kernel::ReduceBnorm => ("cg", "reduce_bnorm", 256),
            Kernel::ReduceInit => ("cg", "reduce_init", 256),
            Kernel::ReduceAlpha => ("cg", "reduce_alpha", 256),
            Kernel::ReduceBeta => ("cg", "reduce_beta", 256),
            Kernel::UpdateXr => ("cg", "update_xr", 64),
            Kernel::UpdateP => ("cg", "update_p", 64),
            Kernel::InitSolve => ("step", "init_solve", 64),
            Kernel::Prescribe => ("step", "prescribe", 64),
            Kernel::Finish => ("step", "finish", 64),
            Kernel::Reactions => ("step", "reactions", 64),
            Kernel::DispMax => ("cg", "disp_max_partial", 256),
            Kernel::Fracture => ("fracture", "fracture_check", 64),
            Kernel::SlideAdd => ("slide", "slide_add", 64),
            Kernel::SlideForce => ("slide", "slide_force", 64),
            Kernel::ContactBroad => ("contact", "contact_broad", 64),
            Kernel::DotStart => ("cg", "dot_start", 256),
            Kernel::ReduceStart => ("cg", "reduce_start", 256),
            Kernel::DropStart => ("cg", "drop_start", 64),
            Kernel::MgProduct => ("multigrid", "mg_product", 64),
            Kernel::MgUpdate => ("multigrid", "mg_update", 64),
            Kernel::MgCoarse => ("multigrid", "mg_coarse", 64),
            Kernel::MgsPre => ("mg_slide", "mgs_pre", 64),
            Kernel::MgsResidual => ("mg_slide", "mgs_residual", 64),
            Kernel::MgsMid => ("mg_slide", "mgs_mid", 64),
            Kernel::MgsPost => ("mg_slide", "mgs_post", 64),
            Kernel::MgsFinish => ("mg_slide", "mgs_finish", 64),
        }
    }
}

/// What a pass's threads run over.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Threads {
    Nodes,
    Dofs,
    Elems,
    Upper,
    Fixed,
    Slides,
    /// The multigrid cycle's corrected nodes.
    Corrected,
    One,
    /// A fixed count (a multigrid level's rows).
    Count(u32),
}

impl Threads {
    /// How many threads this is for the sizes in `p`.
    pub(crate) fn count(self, p: &GpuParams) -> u32 {
        match self {
            Threads::Nodes => p.n_nodes,
            Threads::Dofs => p.n_dofs,
            Threads::Elems => p.n_elems,
            Threads::Upper => p.n_upper,
            Threads::Fixed => p.n_fixed,
            Threads::Slides => p.n_slides,
            Threads::Corrected => p.n_corrected,
            Threads::One => 1,
            Threads::Count(n) => n,
        }
    }
}

/// A kernel bound to its buffers.
pub(crate) struct Pass {
    pub(crate) kernel: Kernel,
    pub(crate) bind: wgpu::BindGroup,
    pub(crate) threads: Threads,
}

/// The compiled pipeline of every kernel.
pub(crate) struct Pipelines {
    pipelines: Vec<wgpu::ComputePipeline>,
}

impl Pipelines {
    /// Compiles every kernel file once and makes a pipeline per entry point.
    pub(crate) fn new(dev: &wgpu::Device) -> Self {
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
        let pipelines = Kernel::ALL
            .iter()
            .map(|k| {
                let (file, entry, _) = k.spec();
                let module = &modules.iter().find(|(n, _)| *n == file).expect("kernel file").1;
                dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: None,
                    module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        Self { pipelines }
    }

    /// The pipeline of `k`.
    pub(crate) fn get(&self, k: Kernel) -> &wgpu::ComputePipeline {
        &self.pipelines[k as usize]
    }

    /// Binds `entries` (binding number, buffer) to kernel `k`'s group 0.
    pub(crate) fn pass(
        &self,
        dev: &wgpu::Device,
        k: Kernel,
        threads: Threads,
        entries: &[(u32, &wgpu::Buffer)],
    ) -> Pass {
        let layout = self.get(k).get_bind_group_layout(0);
        let e: Vec<wgpu::BindGroupEntry> = entries
            .iter()
            .map(|(i, buf)| wgpu::BindGroupEntry { binding: *i, resource: buf.as_entire_binding() })
            .collect();
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &e });
        Pass { kernel: k, bind, threads }
    }

    /// Records `pass` over `threads` threads (nothing when 0), in at most 65,535 workgroups per
    /// dimension.
    pub(crate) fn record(&self, cpass: &mut wgpu::ComputePass<'_>, pass: &Pass, threads: u32) {
        if threads == 0 {
            return;
        }
        let wg = pass.kernel.spec().2;
        let groups = threads.div_ceil(wg);
        let (x, y) = if groups <= 65535 { (groups, 1) } else { (65535, groups.div_ceil(65535)) };
        cpass.set_pipeline(self.get(pass.kernel));
        cpass.set_bind_group(0, &pass.bind, &[]);
        cpass.dispatch_workgroups(x, y, 1);
    }
}

/// `base` followed by `extra`.
pub(crate) fn with<'a>(
    base: &[(u32, &'a wgpu::Buffer)],
    extra: &[(u32, &'a wgpu::Buffer)],
) -> Vec<(u32, &'a wgpu::Buffer)> {
    base.iter().chain(extra).copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_names_an_entry_point_of_its_file() {
        for k in Kernel::ALL {
            let (file, entry, wg) = k.spec();
            let src = shaders::source(file);
            let module = naga::front::wgsl::parse_str(&src).expect("parses");
            let ep = module.entry_points.iter().find(|e| e.name == entry);
            let ep = ep.unwrap_or_else(|| panic!("{k:?}: no entry point {entry} in {file}.wgsl"));
            assert_eq!(ep.workgroup_size[0], wg, "{k:?}: workgroup size");
        }
        for (i, k) in Kernel::ALL.iter().enumerate() {
            assert_eq!(*k as usize, i, "ALL is in declaration order");
        }
    }
}
