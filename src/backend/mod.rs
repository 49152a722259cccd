//! Compute backends behind one step API. The CPU path in f64 ([`crate::step::Simulator`]) is
//! the reference; the GPU path ([`gpu`], feature `gpu`) runs the same step in f32 compute
//! kernels through wgpu. [`Runner`] picks one at run time and falls back to the CPU, with a
//! message, when no GPU adapter can be opened.

#[cfg(feature = "gpu")]
pub mod gpu;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::model::Model;
use crate::step::{Simulator, State, StepError, StepReport};

/// Which backend runs the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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
}

/// A GPU context to run on (the type exists without the `gpu` feature, so callers need no
/// feature gates; it then cannot be constructed).
#[cfg(feature = "gpu")]
pub type GpuDevice = gpu::GpuContext;
/// A GPU context to run on (none can exist without the `gpu` feature).
#[cfg(not(feature = "gpu"))]
pub enum GpuDevice {}

/// A scene running on one backend.
pub enum Runner {
    /// On the CPU, with its state.
    Cpu {
        /// The simulator.
        sim: Box<Simulator>,
        /// Its state.
        state: State,
    },
    /// On the GPU (state on the device).
    #[cfg(feature = "gpu")]
    Gpu(Box<gpu::GpuSimulator>),
}

impl Runner {
    /// Runs `sim` on `kind`. When the GPU is asked for but cannot be used, runs on the CPU and
    /// returns the reason as the second value.
    pub fn new(sim: Simulator, kind: BackendKind) -> (Runner, Option<String>) {
        Self::new_on(sim, kind, None)
    }

    /// As [`Runner::new`], on a GPU context the caller opened (the editor shares its renderer's
    /// device); `None` opens the default adapter.
    pub fn new_on(sim: Simulator, kind: BackendKind, ctx: Option<GpuDevice>) -> (Runner, Option<String>) {
        let cpu = |sim: Simulator| {
            let state = sim.rest_state();
            Runner::Cpu { sim: Box::new(sim), state }
        };
        match kind {
            BackendKind::Cpu => (cpu(sim), None),
            #[cfg(feature = "gpu")]
            BackendKind::Gpu => match ctx
                .map_or_else(gpu::GpuContext::new, Ok)
                .and_then(|ctx| gpu::GpuSimulator::new(ctx, sim.model.clone(), sim.groups.clone(), sim.settings))
            {
                Ok(g) => (Runner::Gpu(Box::new(g)), None),
                Err(e) => (cpu(sim), Some(format!("GPU backend unavailable, running on the CPU: {e}"))),
            },
            #[cfg(not(feature = "gpu"))]
            BackendKind::Gpu => (cpu(sim), {
                let _ = ctx;
                Some("built without the `gpu` feature, running on the CPU".into())
            }),
        }
    }

    /// Advances one step.
    pub fn step(&mut self) -> Result<StepReport, BackendError> {
        match self {
            Runner::Cpu { sim, state } => Ok(sim.step(state)?),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => Ok(g.step()?),
        }
    }

    /// Current positions, metres, flat: borrowed on the CPU, downloaded from the GPU.
    pub fn positions_view(&self) -> Result<std::borrow::Cow<'_, [f64]>, BackendError> {
        match self {
            Runner::Cpu { state, .. } => Ok(std::borrow::Cow::Borrowed(&state.x)),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => Ok(std::borrow::Cow::Owned(g.positions()?)),
        }
    }

    /// Current positions, metres, flat (downloaded from the GPU there).
    pub fn positions(&self) -> Result<Vec<f64>, BackendError> {
        match self {
            Runner::Cpu { state, .. } => Ok(state.x.clone()),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => Ok(g.positions()?),
        }
    }

    /// The scene's model.
    pub fn model(&self) -> &Model {
        match self {
            Runner::Cpu { sim, .. } => &sim.model,
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => &g.model,
        }
    }

    /// Which backend runs, in words ("cpu (2 threads)", "gpu: llvmpipe (Vulkan, Cpu)").
    pub fn describe(&self) -> String {
        match self {
            Runner::Cpu { .. } => format!("cpu ({} threads)", rayon::current_num_threads()),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => format!("gpu: {}", g.adapter()),
        }
    }

    /// Replaces the boundary-condition groups (takes effect at the next step).
    pub fn set_groups(&mut self, groups: Vec<crate::constraints::ConstraintGroup>) {
        match self {
            Runner::Cpu { sim, .. } => sim.groups = groups,
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => g.groups = groups,
        }
    }

    /// Force the tissue exerted on the support at `node` in the last step.
    pub fn constraint_force(&self, node: u32) -> [f64; 3] {
        match self {
            Runner::Cpu { sim, .. } => sim.constraint_force(node),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => g.constraint_force(node),
        }
    }

    /// Sets the element mask (only it goes to the GPU).
    pub fn set_active(&mut self, active: &[f64]) -> Result<(), BackendError> {
        match self {
            Runner::Cpu { sim, .. } => sim.active.copy_from_slice(active),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => g.set_active(active),
        }
        Ok(())
    }

    /// Elements whose fracture criterion `max |s_i| / s_max > 1` holds at the stresses of the
    /// last step (active elements only), ascending: on the CPU from its element records, on the
    /// GPU by its fracture kernel.
    pub fn fracture_candidates(&self, active: &[f64]) -> Result<Vec<u32>, BackendError> {
        match self {
            Runner::Cpu { sim, .. } => Ok(crate::fracture::detect(&sim.model, sim.element_states(), active)),
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => Ok(g.fracture_candidates()?.unwrap_or_default()),
        }
    }

    /// The kind that actually runs.
    pub fn kind(&self) -> BackendKind {
        match self {
            Runner::Cpu { .. } => BackendKind::Cpu,
            #[cfg(feature = "gpu")]
            Runner::Gpu(_) => BackendKind::Gpu,
        }
    }
}
