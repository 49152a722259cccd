//! Every compute kernel on its own: `run_x(device, queue, input)` uploads `input` into a fresh
//! set of the scene's buffers, dispatches the kernel, reads the result back and returns plain
//! Rust data (f32 vectors, counts), so that each kernel can be checked against the CPU f64
//! reference (`tests/gpu_kernels.rs`), as wgpu's `hello_compute` example does.
//!
//! There is one binding table. A runner creates the simulator's own buffers for the scene (the
//! same `Buffers` as [`GpuSimulator`](super::GpuSimulator)) and binds them with the
//! simulator's pass set, then uploads its input into the buffers the kernel reads and dispatches
//! the simulator's pass: a kernel runs here exactly as it is bound in the step. The CG sequences
//! ([`run_pcg`]) are the simulator's own lists of passes too.
//!
//! Some entry points mean nothing alone; their runners dispatch the shortest sequence that does
//! (each runner's documentation names what it dispatches):
//!
//! | runner | entry points |
//! |---|---|
//! | [`run_element`] | `element_main` |
//! | [`run_assemble_matrix`] | `assemble_matrix` |
//! | [`run_assemble_rhs`] | `assemble_rhs` |
//! | [`run_fracture`] | `fracture_check` |
//! | [`run_residual`] | `residual_masked` |
//! | [`run_spmv`] | `spmv_p` |
//! | [`run_precond_setup`] | `precond_setup` |
//! | [`run_precond_apply`] | `precond_apply`, `reduce_init` (sums the partial `r . z`, `r . r`) |
//! | [`run_dot_self`] | `dot_self`, `reduce_bnorm` (sums the partials) |
//! | [`run_dot_pq`] | `dot_pq`, `reduce_alpha` (sums the partials, forms `alpha`) |
//! | [`run_update_xr`] | `update_xr` |
//! | [`run_update_p`] | `update_p` |
//! | [`run_pcg`] | the step's boundary phase and CG loop: `init_solve`, `prescribe`, `residual_masked`, `dot_self`, `reduce_bnorm`, `precond_setup`, `dot_start`, `reduce_start`, `drop_start`, `precond_apply`, `reduce_init`, `update_p`, `spmv_p`, `dot_pq`, `reduce_alpha`, `update_xr`, `reduce_beta` |
//! | [`run_init_solve`] | `init_solve` |
//! | [`run_prescribe`] | `prescribe` |
//! | [`run_finish`] | `finish` |
//! | [`run_reactions`] | `reactions` |
//! | [`run_disp_max`] | `disp_max_partial` |
//! | [`run_slides`] | `slide_add`, then `slide_force` |
//! | [`run_contact_broad`] | `contact_broad` |
//!
//! The multigrid cycle's kernels and its sliding nodes' correction's (`in_cycle`) have no
//! runner of their own: a level's step means nothing without the hierarchy's buffers, so they
//! are checked together, as the whole preconditioner against the host's ([`GpuSimulator::apply_preconditioner`](super::GpuSimulator::apply_preconditioner) in
//! `tests/gpu_multigrid.rs`).
//!
//! Inputs are f32, as on the GPU: 3 per node (or per DOF) for vectors, one per element for
//! masks, [`RECORD_LEN`] per element for element records, 9 per stored block of the model's
//! pattern (row-major, the order of `model.pattern`) for matrices, and 1 per constrained DOF
//! in DOF masks. An input of the wrong length is a bug of the caller and panics, naming it.
//! Outputs that a kernel must overwrite entirely are filled with NaN before the dispatch, so an
//! entry it misses shows up in the result instead of a zero that looks right.
//!
//! Each call compiles the pipelines and creates every buffer of the scene: runners are for
//! tests and diagnostics, not for a step loop.

mod element;
mod solve;
mod step;

pub use element::{
    ElementInput, ElementOutput, FractureInput, FractureOutput, MatrixInput, RECORD_LEN, RhsInput, run_assemble_matrix,
    run_assemble_rhs, run_element, run_fracture,
};
pub use solve::{
    DotPqInput, DotPqOutput, DotSelfInput, PcgInput, PcgOutput, PrecondApplyInput, PrecondApplyOutput,
    PrecondSetupInput, ResidualInput, SpmvInput, SystemInput, UpdatePInput, UpdateXrInput, UpdateXrOutput, run_dot_pq,
    run_dot_self, run_pcg, run_precond_apply, run_precond_setup, run_residual, run_spmv, run_update_p, run_update_xr,
};
pub use step::{
    ContactBroadInput, DispMaxInput, DispMaxOutput, FinishInput, FinishOutput, InitSolveInput, InitSolveOutput,
    PrescribeInput, ReactionsInput, SlidesInput, SlidesOutput, run_contact_broad, run_disp_max, run_finish,
    run_init_solve, run_prescribe, run_reactions, run_slides,
};

use bytemuck::Pod;

use super::GpuError;
use super::buffers::Buffers;
use super::kernels::{Kernel, Pass, Pipelines};
use super::layout::{GpuCgScalars, GpuParams};
use super::passes::PassSet;
use super::readback::{self, Traffic};
use crate::model::Model;

/// Each runner and the kernels it dispatches (the table of the module documentation). A runner
/// that dispatches a kernel its row does not name panics, so the table cannot fall behind the
/// code; a test checks that the rows together name every kernel.
pub(crate) const RUNNERS: [(&str, &[Kernel]); 20] = [
    ("run_element", &[Kernel::Element]),
    ("run_assemble_matrix", &[Kernel::Matrix]),
    ("run_assemble_rhs", &[Kernel::Rhs]),
    ("run_fracture", &[Kernel::Fracture]),
    ("run_residual", &[Kernel::Residual]),
    ("run_spmv", &[Kernel::Spmv]),
    ("run_precond_setup", &[Kernel::PrecondSetup]),
    ("run_precond_apply", &[Kernel::PrecondApply, Kernel::ReduceInit]),
    ("run_dot_self", &[Kernel::DotSelf, Kernel::ReduceBnorm]),
    ("run_dot_pq", &[Kernel::DotPq, Kernel::ReduceAlpha]),
    ("run_update_xr", &[Kernel::UpdateXr]),
    ("run_update_p", &[Kernel::UpdateP]),
    (
        "run_pcg",
        &[
            Kernel::InitSolve,
            Kernel::Prescribe,
            Kernel::Residual,
            Kernel::DotSelf,
            Kernel::ReduceBnorm,
            Kernel::PrecondSetup,
            Kernel::DotStart,
            Kernel::ReduceStart,
            Kernel::DropStart,
            Kernel::PrecondApply,
            Kernel::ReduceInit,
            Kernel::UpdateP,
            Kernel::Spmv,
            Kernel::DotPq,
            Kernel::ReduceAlpha,
            Kernel::UpdateXr,
            Kernel::ReduceBeta,
        ],
    ),
    ("run_init_solve", &[Kernel::InitSolve]),
    ("run_prescribe", &[Kernel::Prescribe]),
    ("run_finish", &[Kernel::Finish]),
    ("run_reactions", &[Kernel::Reactions]),
    ("run_disp_max", &[Kernel::DispMax]),
    ("run_slides", &[Kernel::SlideAdd, Kernel::SlideForce]),
    ("run_contact_broad", &[Kernel::ContactBroad]),
];

/// Whether `k` is a kernel of the multigrid cycle (`multigrid.wgsl`) or of its sliding nodes'
/// correction (`mg_slide.wgsl`), checked with the whole preconditioner instead of by a runner
/// (see the module doc).
#[cfg(test)]
fn in_cycle(k: Kernel) -> bool {
    use Kernel::{MgCoarse, MgProduct, MgUpdate, MgsFinish, MgsMid, MgsPost, MgsPre, MgsResidual};
    matches!(k, MgProduct | MgUpdate | MgCoarse | MgsPre | MgsResidual | MgsMid | MgsPost | MgsFinish)
}

/// Panics unless `got == want`: an input of the wrong length is the caller's bug.
fn expect_len(runner: &str, what: &str, got: usize, want: usize) {
    assert_eq!(got, want, "{runner}: `{what}` has {got} values, the scene needs {want}");
}

/// One runner's GPU state: the scene's buffers bound by the simulator's passes.
struct Rig<'a> {
    runner: &'static str,
    device: &'a wgpu::Device,
    queue: &'a wgpu::Queue,
    pipelines: Pipelines,
    bufs: Buffers,
    passes: PassSet,
    params: GpuParams,
}

impl<'a> Rig<'a> {
    /// Uploads `model` and `params` and binds every pass.
    fn new(
        runner: &'static str,
        device: &'a wgpu::Device,
        queue: &'a wgpu::Queue,
        model: &Model,
        params: GpuParams,
    ) -> Self {
        let bufs = Buffers::new(device, model, params.n_partials);
        let pipelines = Pipelines::new(device);
        let passes = PassSet::new(device, &pipelines, &bufs);
        queue.write_buffer(&bufs.params, 0, bytemuck::bytes_of(&params));
        Self { runner, device, queue, pipelines, bufs, passes, params }
    }

    /// Writes `data` at the start of `buf`.
    fn upload<T: Pod>(&self, buf: &wgpu::Buffer, data: &[T]) {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        assert!(
            bytes.len() as u64 <= buf.size(),
            "{}: {} bytes for a buffer of {}",
            self.runner,
            bytes.len(),
            buf.size()
        );
        if !bytes.is_empty() {
            self.queue.write_buffer(buf, 0, bytes);
        }
    }

    /// Fills the first `count` floats of `buf` with NaN (an output the kernel must overwrite).
    fn poison(&self, buf: &wgpu::Buffer, count: usize) {
        self.upload(buf, &vec![f32::NAN; count]);
    }

    /// Records `passes` in one compute pass and submits it.
    fn dispatch(&self, passes: &[&Pass]) {
        let listed = RUNNERS.iter().find(|(name, _)| *name == self.runner).map_or(&[][..], |r| r.1);
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut cp = enc.begin_compute_pass(&Default::default());
            for p in passes {
                assert!(
                    listed.contains(&p.kernel),
                    "{} dispatches {:?}, which RUNNERS does not list",
                    self.runner,
                    p.kernel
                );
                self.pipelines.record(&mut cp, p, p.threads.count(&self.params));
            }
        }
        self.queue.submit([enc.finish()]);
    }

    /// The first `count` values of `buf`.
    fn download<T: Pod>(&self, buf: &wgpu::Buffer, count: usize) -> Result<Vec<T>, GpuError> {
        let len = count * std::mem::size_of::<T>();
        let bytes =
            readback::read(self.device, self.queue, &Traffic::default(), &self.bufs.readback, &[(buf, len as u64)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..len]))
    }

    /// The CG scalars.
    fn scalars(&self) -> Result<GpuCgScalars, GpuError> {
        let len = std::mem::size_of::<GpuCgScalars>();
        let bytes = readback::read(
            self.device,
            self.queue,
            &Traffic::default(),
            &self.bufs.readback,
            &[(&self.bufs.scalars, len as u64)],
        )?;
        Ok(bytemuck::pod_read_unaligned(&bytes[..len]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runners_dispatch_every_kernel_and_name_real_functions() {
        for k in Kernel::ALL {
            let run = RUNNERS.iter().any(|(_, ks)| ks.contains(&k));
            assert!(run != in_cycle(k), "{k:?}: a runner, or checked with the cycle (not both)");
        }
        let sources = [include_str!("element.rs"), include_str!("solve.rs"), include_str!("step.rs")];
        for (name, _) in RUNNERS {
            let decl = format!("pub fn {name}(");
            assert_eq!(sources.iter().filter(|s| s.contains(&decl)).count(), 1, "{name} is not defined once");
            assert!(include_str!("mod.rs").contains(&format!("[`{name}`] |")), "{name} is not in the module table");
        }
    }
}
