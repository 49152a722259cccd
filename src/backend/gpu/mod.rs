//! The GPU backend: the whole implicit step in WGSL compute kernels through wgpu (Vulkan,
//! Metal, DX12), f32, projected PCG with its scalars kept on the GPU.
//!
//! Everything the scene needs is uploaded once ([`GpuSimulator::new`]): topology, reduction
//! lists, element constants, masses, the matrix pattern. Per step only the prescribed targets
//! (and, when the constrained set changes, its DOF mask and list) go up, and only the CG
//! scalars (every `StepSettings::gpu_check_every` iterations), the reactions, the counters and one partial-max
//! array come back. No buffer is created inside the step.
//!
//! Files: [`context`] (device and queue), [`layout`] (the Rust mirrors of the WGSL structs and
//! how the settings fill them), `kernels` (the kernel table and pipelines), `buffers`, `passes`
//! (the bind wiring), `readback` (read-back and timestamps), `simulator` (the step),
//! [`shaders`] (the WGSL sources), [`run`] (every kernel on its own, `run_x(device, queue,
//! input)`, for the parity tests against the CPU reference in `tests/gpu_kernels.rs`).

mod buffers;
mod contact;
pub mod context;
mod kernels;
pub mod layout;
mod multigrid;
mod passes;
mod readback;
pub mod run;
pub mod shaders;
mod simulator;

use std::borrow::Cow;

use thiserror::Error;

pub use context::GpuContext;
pub use layout::{GpuCgScalars, GpuParams};
pub use readback::staging_buffers_created;
pub use simulator::{GpuSimulator, LastSolve};

use super::{Backend, BackendError, BackendKind, SolveResult};
use crate::constraints::{ConstraintGroup, GroupNodeError, check_group_nodes};
use crate::model::Model;
use crate::sparse::BlockCsr;
use crate::step::{Clock, StepReport, StepSettings};

/// Why the GPU backend could not start or run.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter (no GPU and no software driver such as lavapipe).
    #[error(
        "no GPU adapter found ({0}); install a Vulkan driver (for a software one: apt-get install mesa-vulkan-drivers) or use --backend cpu"
    )]
    NoAdapter(String),
    /// The adapter refused the device.
    #[error("the GPU adapter refused a device: {0}")]
    Device(String),
    /// The scene asks for something this backend does not do.
    #[error("the GPU backend does not support {0}")]
    Unsupported(&'static str),
    /// A constraint group names a node that does not exist.
    #[error(transparent)]
    BadGroupNode(#[from] GroupNodeError),
    /// Reading results back failed.
    #[error("reading back from the GPU failed: {0}")]
    Readback(String),
    /// A buffer the scene needs is larger than the device allows (checked before any is
    /// created).
    #[error(
        "the scene needs a {buffer} buffer of {bytes} bytes, over the GPU's {limit_name} of {limit} bytes (a smaller mesh, or --backend cpu)"
    )]
    TooLarge {
        /// Which buffer.
        buffer: &'static str,
        /// Its size.
        bytes: u64,
        /// The device limit it exceeds.
        limit_name: &'static str,
        /// That limit.
        limit: u64,
    },
    /// Creating the scene's buffers or pipelines failed on the device (out of memory, or a
    /// validation error caught by an error scope).
    #[error("creating the scene on the GPU failed: {0}")]
    Creation(String),
    /// A node slides against two planes in one step (two groups, or one twice): the GPU's
    /// sliding kernels write each node's rows once. Nothing of the step ran.
    #[error(
        "step {step}: node {node} slides in group '{first}' and again in group '{second}'; the GPU backend holds a sliding node against one plane (give each node one group, or use --backend cpu)"
    )]
    RepeatedSlide {
        /// Step number.
        step: u64,
        /// The node.
        node: u32,
        /// The groups that name it.
        first: String,
        /// See `first`.
        second: String,
    },
    /// The step produced non-finite values; the GPU state (positions, velocities, clock) is
    /// left as it was before the step.
    #[error("step {step}: {count} non-finite values on the GPU")]
    NonFinite {
        /// Step number.
        step: u64,
        /// How many were counted.
        count: u32,
    },
}

impl Backend for GpuSimulator {
    fn kind(&self) -> BackendKind {
        BackendKind::Gpu
    }

    fn describe(&self) -> String {
        format!("gpu: {}", self.adapter())
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn settings(&self) -> &StepSettings {
        &self.settings
    }

    fn clock(&self) -> Clock {
        self.clock
    }

    fn step(&mut self) -> Result<StepReport, BackendError> {
        Ok(GpuSimulator::step(self)?)
    }

    fn prepare_first_step(&mut self, refreshes: bool) -> Result<Option<f64>, BackendError> {
        Ok(GpuSimulator::prepare_first_step(self, refreshes)?)
    }

    fn positions(&self) -> Result<Cow<'_, [f64]>, BackendError> {
        Ok(Cow::Owned(GpuSimulator::positions(self)?))
    }

    fn groups(&self) -> &[ConstraintGroup] {
        &self.groups
    }

    fn set_groups(&mut self, groups: Vec<ConstraintGroup>) -> Result<(), BackendError> {
        check_group_nodes(&groups, self.model.num_nodes()).map_err(GpuError::from)?;
        self.reserve_slides(groups.iter().map(|g| g.sliding.len()).sum());
        self.groups = groups;
        Ok(())
    }

    fn set_active(&mut self, active: &[f64]) -> Result<(), BackendError> {
        GpuSimulator::set_active(self, active);
        Ok(())
    }

    fn keep_undo(&mut self, on: bool) {
        GpuSimulator::keep_undo(self, on);
    }

    fn undo_step(&mut self) -> Result<(), BackendError> {
        if GpuSimulator::undo_step(self) {
            Ok(())
        } else {
            Err(BackendError::Unsupported { backend: "gpu", what: "undo without a kept step" })
        }
    }

    fn constraint_force(&self, node: u32) -> [f64; 3] {
        GpuSimulator::constraint_force(self, node)
    }

    fn fracture_candidates(&self, _active: &[f64]) -> Result<Vec<u32>, BackendError> {
        // The kernel reads the mask the GPU holds (set by `set_active`).
        Ok(GpuSimulator::fracture_candidates(self)?.unwrap_or_default())
    }

    fn stress_ratios(&self) -> Result<Option<Vec<f64>>, BackendError> {
        Ok(self.fracture_ratios()?.map(|r| r.into_iter().map(f64::from).collect()))
    }

    fn solve_many(
        &mut self,
        rhs: &[Vec<f64>],
        rel_tol: Option<f64>,
        guess: Option<&[Vec<f64>]>,
    ) -> Result<Vec<SolveResult>, BackendError> {
        Ok(GpuSimulator::solve_many(self, rhs, rel_tol, guess)?
            .into_iter()
            .map(|(x, cg)| SolveResult { x, cg })
            .collect())
    }

    fn system_rows(&self, nodes: &[usize]) -> Result<Option<(BlockCsr, Vec<bool>)>, BackendError> {
        Ok(Some((GpuSimulator::system_rows(self, nodes)?, self.constrained_mask())))
    }

    fn gpu_displacement(&self) -> Option<&wgpu::Buffer> {
        Some(self.displacement_buffer())
    }

    fn gather_positions(
        &mut self,
        query: &crate::contact::ContactQuery<'_>,
    ) -> Result<Option<crate::contact::GatheredPositions>, BackendError> {
        Ok(GpuSimulator::gather_positions(self, query)?)
    }

    fn transfers(&self) -> crate::step::Transfers {
        GpuSimulator::transfers(self)
    }
}
