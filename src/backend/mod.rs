//! Compute backends behind one step contract ([`Backend`]): the CPU path in f64
//! ([`cpu::CpuBackend`], the reference) and the GPU path ([`gpu`], feature `gpu`) running the
//! same step in f32 compute kernels through wgpu. [`open`] picks one at run time and falls back
//! to the CPU, with a message, when no GPU adapter can be opened. Callers (the scene pipeline,
//! the editor, the command line) hold a `Box<dyn Backend>` and never ask which one runs.

pub mod cpu;
#[cfg(feature = "gpu")]
pub mod gpu;
mod refresh;

use std::borrow::Cow;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::constraints::ConstraintGroup;
use crate::contact::{ContactQuery, GatheredPositions};
use crate::model::Model;
use crate::solve::CgStats;
use crate::sparse::BlockCsr;
use crate::step::{Clock, StepError, StepReport, StepSettings, Transfers};

pub use cpu::{CpuBackend, Simulator};

/// Which backend runs the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// CPU, f64, rayon (the reference).
    Cpu,
    /// GPU through wgpu, f32.
    Gpu,
}

/// A step that failed on either backend.
#[derive(Debug, Error)]
pub enum BackendError {
    /// CPU step error.
    #[error(transparent)]
    Step(#[from] StepError),
    /// GPU error.
    #[cfg(feature = "gpu")]
    #[error(transparent)]
    Gpu(#[from] gpu::GpuError),
    /// The backend does not offer this operation.
    #[error("the {backend} backend does not support {what}")]
    Unsupported {
        /// The backend.
        backend: &'static str,
        /// The operation.
        what: &'static str,
    },
}

/// One solution of [`Backend::solve_many`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SolveResult {
    /// The solution (flat, 3 per node; zero on the prescribed DOFs).
    pub x: Vec<f64>,
    /// The solve.
    pub cg: CgStats,
}

/// A GPU context to run on (the type exists without the `gpu` feature, so callers need no
/// feature gates; it then cannot be constructed).
#[cfg(feature = "gpu")]
pub type GpuDevice = gpu::GpuContext;
/// A GPU context to run on (none can exist without the `gpu` feature).
#[cfg(not(feature = "gpu"))]
pub enum GpuDevice {}

/// The step contract: a scene's model, boundary conditions and state on one backend.
///
/// The backend owns the simulation's one clock ([`Backend::clock`]); the step advances it.
/// Boundary conditions are groups of prescribed DOFs ([`ConstraintGroup`]), replaced before a
/// step; fracture is a mask of active elements.
pub trait Backend: Send {
    /// Which backend this is.
    fn kind(&self) -> BackendKind;
    /// Which backend runs, in words ("cpu (2 threads)", "gpu: llvmpipe (Vulkan, Cpu)").
    fn describe(&self) -> String;
    /// The scene's model.
    fn model(&self) -> &Model;
    /// The step settings.
    fn settings(&self) -> &StepSettings;
    /// Simulated time and steps taken.
    fn clock(&self) -> Clock;
    /// Advances one implicit Euler step.
    fn step(&mut self) -> Result<StepReport, BackendError>;
    /// Sets up now, before the first step, what that step would set up inside itself (the
    /// multigrid hierarchy, on both backends), so that the first step costs what the others
    /// do; with `refreshes` (a scene whose hierarchy will be refreshed: contact, fracture) the
    /// refresh worker's copies are made now too. The time it took, ms; `None` where nothing
    /// was set up (the default).
    fn prepare_first_step(&mut self, refreshes: bool) -> Result<Option<f64>, BackendError> {
        let _ = refreshes;
        Ok(None)
    }
    /// Current positions, metres, flat: borrowed on the CPU, downloaded from the GPU.
    fn positions(&self) -> Result<Cow<'_, [f64]>, BackendError>;
    /// The boundary-condition groups.
    fn groups(&self) -> &[ConstraintGroup];
    /// Replaces the boundary-condition groups (takes effect at the next step); refuses a group
    /// that names a node the mesh does not have.
    fn set_groups(&mut self, groups: Vec<ConstraintGroup>) -> Result<(), BackendError>;
    /// Keeps a copy of the state from before each step (or stops keeping it), for
    /// [`Backend::undo_step`]; off by default (a scene without contact never undoes).
    fn keep_undo(&mut self, on: bool);
    /// Puts the state (positions, velocities, warm start, clock) back to what it was before the
    /// last step, so that the step can be solved again with other boundary conditions.
    /// [`BackendError::Unsupported`] unless [`Backend::keep_undo`] is on and a step ran.
    fn undo_step(&mut self) -> Result<(), BackendError>;
    /// Sets the element mask (1 active, 0 removed).
    fn set_active(&mut self, active: &[f64]) -> Result<(), BackendError>;
    /// Force the tissue exerted on the support at `node` in the last step, newtons (zero on
    /// axes that were not prescribed).
    fn constraint_force(&self, node: u32) -> [f64; 3];
    /// Elements whose fracture criterion `max |s_i| / s_max > 1` holds at the stresses of the
    /// last step (active elements only), ascending.
    fn fracture_candidates(&self, active: &[f64]) -> Result<Vec<u32>, BackendError>;
    /// `max |s_i| / s_max` per element at the last step's stresses (0 where a region has no
    /// threshold); `None` when this backend computed no stresses to rate (the GPU without a
    /// fracture stage).
    fn stress_ratios(&self) -> Result<Option<Vec<f64>>, BackendError>;
    /// Solves the last step's system `A x = b` for several right-hand sides, the prescribed
    /// DOFs held at zero (the hook for condensed stiffnesses at the instruments), to the
    /// relative tolerance `rel_tol` (`None`: the step's), from `guess` (one start per
    /// right-hand side, its held DOFs ignored; `None`: from zero).
    fn solve_many(
        &mut self,
        rhs: &[Vec<f64>],
        rel_tol: Option<f64>,
        guess: Option<&[Vec<f64>]>,
    ) -> Result<Vec<SolveResult>, BackendError>;
    /// The last step's assembled system matrix and its per-DOF constraint mask (true:
    /// prescribed), where the backend keeps them in f64 (the CPU); `None` otherwise.
    fn system_matrix(&self) -> Option<(&BlockCsr, &[bool])> {
        None
    }
    /// The last step's system matrix on the block rows of `nodes` (row `k` is node
    /// `nodes[k]`'s) and the per-DOF constraint mask: what a condensed stiffness needs of the
    /// matrix (the contact patch's rows). From [`Backend::system_matrix`] where there is one;
    /// the GPU downloads those rows (f32 values in f64). `None`: this backend cannot.
    fn system_rows(&self, nodes: &[usize]) -> Result<Option<(BlockCsr, Vec<bool>)>, BackendError> {
        Ok(self.system_matrix().map(|(a, mask)| (a.rows_of(nodes), mask.to_vec())))
    }
    /// The GPU displacement buffer (f32, 3 per node, metres), for drawing without a copy;
    /// `None` on the CPU.
    #[cfg(feature = "gpu")]
    fn gpu_displacement(&self) -> Option<&wgpu::Buffer> {
        None
    }
    /// The positions a contact update needs ([`ContactQuery`]), gathered where they live;
    /// `None` where every position is at hand without a copy (the CPU: read
    /// [`Backend::positions`]). The answer holds at least the nodes the query names (see
    /// [`crate::contact::BroadSphere`]).
    fn gather_positions(&mut self, query: &ContactQuery<'_>) -> Result<Option<GatheredPositions>, BackendError> {
        let _ = query;
        Ok(None)
    }
    /// What the host and the device have exchanged so far (cumulative; zero on the CPU).
    fn transfers(&self) -> Transfers {
        Transfers::default()
    }
}

/// Runs a CPU simulator someone built (the cube benchmark) on `kind`: as it is on the CPU; on
/// the GPU from its model, groups and settings, falling back to it with the reason when no GPU
/// can be used.
pub fn from_simulator(sim: Simulator, kind: BackendKind, ctx: Option<GpuDevice>) -> (Box<dyn Backend>, Option<String>) {
    let fallback = match kind {
        BackendKind::Cpu => None,
        #[cfg(feature = "gpu")]
        BackendKind::Gpu => match ctx
            .map_or_else(gpu::GpuContext::new, Ok)
            .and_then(|ctx| gpu::GpuSimulator::new(ctx, sim.model.clone(), sim.groups.clone(), sim.settings))
        {
            Ok(g) => return (Box::new(g), None),
            Err(e) => Some(format!("GPU backend unavailable, running on the CPU: {e}")),
        },
        #[cfg(not(feature = "gpu"))]
        BackendKind::Gpu => {
            let _ = ctx;
            Some("built without the `gpu` feature, running on the CPU".into())
        }
    };
    (Box::new(CpuBackend::new(sim)), fallback)
}

/// Opens `kind` for a scene. When the GPU is asked for but cannot be used, runs on the CPU and
/// returns the reason as the second value. `ctx` is a GPU context the caller opened (the editor
/// shares its renderer's device); `None` opens the default adapter.
pub fn open(
    model: Model,
    groups: Vec<ConstraintGroup>,
    settings: StepSettings,
    kind: BackendKind,
    ctx: Option<GpuDevice>,
) -> Result<(Box<dyn Backend>, Option<String>), StepError> {
    crate::constraints::check_group_nodes(&groups, model.num_nodes())?;
    let fallback = match kind {
        BackendKind::Cpu => None,
        #[cfg(feature = "gpu")]
        BackendKind::Gpu => match ctx
            .map_or_else(gpu::GpuContext::new, Ok)
            .and_then(|ctx| gpu::GpuSimulator::new(ctx, model.clone(), groups.clone(), settings))
        {
            Ok(g) => return Ok((Box::new(g), None)),
            Err(e) => Some(format!("GPU backend unavailable, running on the CPU: {e}")),
        },
        #[cfg(not(feature = "gpu"))]
        BackendKind::Gpu => {
            let _ = ctx;
            Some("built without the `gpu` feature, running on the CPU".into())
        }
    };
    let sim = Simulator::new(model, groups, settings)?;
    Ok((Box::new(CpuBackend::new(sim)), fallback))
}
