//! What a step did ([`StepReport`], [`PhaseTimes`]) and why one could not be taken
//! ([`StepError`]): the same types on every backend.

use serde::Serialize;
use thiserror::Error;

use crate::constraints::{GroupNodeError, GroupReaction};
use crate::solve::CgStats;

/// Wall time of each phase of a step, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PhaseTimes {
    /// Deformation gradients, rotations, rotated gradients and stresses.
    pub element_ms: f64,
    /// Reduction-list assembly of the system matrix and right-hand side.
    pub assembly_ms: f64,
    /// Boundary conditions: prescribed values, reduced right-hand side, preconditioner, and the
    /// rearrangement on that path.
    pub boundary_ms: f64,
    /// PCG.
    pub solve_ms: f64,
    /// Of `boundary_ms`: the preconditioner's setup or refresh (block inverses; a multigrid
    /// hierarchy's setup or numeric refresh, 0 in a step that kept it). The GPU's multigrid:
    /// its setup, the upload of a refresh that lands, and the download of the matrix a refresh
    /// is asked for after the solve (that part is in `rest_ms`, not `boundary_ms`).
    pub precond_setup_ms: f64,
    /// Of `solve_ms`: applying the preconditioner (the V-cycles, or the block products). On
    /// the GPU, where it has timestamp queries: the step's first application (in
    /// `boundary_ms`), timed on the device on its own, times the solve's iterations, whose
    /// applications are the same passes; 0 without timestamps.
    pub precond_apply_ms: f64,
    /// Update, reactions, checks.
    pub rest_ms: f64,
    /// The whole step.
    pub total_ms: f64,
}

/// What a step did to a preconditioner kept between steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PrecondRebuild {
    /// Used as it was (or there is nothing to keep: block inverses are formed every step).
    #[default]
    Kept,
    /// Numeric refresh (a multigrid hierarchy's aggregates kept): from this step's matrix, or,
    /// landed from the worker thread, from the matrix of the step that asked for it,
    /// `amg_refresh_lag` steps earlier (the GPU's always; the CPU's when its worker made it).
    Refreshed,
    /// Full setup.
    Setup,
    /// A kept multigrid hierarchy with the contribution of the elements removed since its last
    /// refresh taken out (its prolongators kept, its coarse operators their Galerkin products).
    Updated,
}

impl PrecondRebuild {
    /// 0 kept, 1 refreshed, 2 set up, 3 updated (the CSV column).
    pub fn code(self) -> u8 {
        match self {
            PrecondRebuild::Kept => 0,
            PrecondRebuild::Refreshed => 1,
            PrecondRebuild::Setup => 2,
            PrecondRebuild::Updated => 3,
        }
    }
}

/// What the host and the device exchanged: counts since the backend was made (cumulative;
/// [`Transfers::since`] gives one step's share). Zero on the CPU, where nothing crosses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Transfers {
    /// Times the host blocked until the device had finished submitted work (a read-back, or a
    /// phase timed on the host).
    pub host_waits: u64,
    /// Command buffers submitted to the device's queue.
    pub submissions: u64,
    /// Bytes copied from the device to the host.
    pub bytes_down: u64,
    /// Bytes written from the host to the device's buffers.
    pub bytes_up: u64,
}

impl Transfers {
    /// Nothing was exchanged (a CPU step).
    pub fn is_zero(&self) -> bool {
        *self == Transfers::default()
    }

    /// What was exchanged between `earlier` and `self` (both cumulative).
    pub fn since(self, earlier: Transfers) -> Transfers {
        Transfers {
            host_waits: self.host_waits - earlier.host_waits,
            submissions: self.submissions - earlier.submissions,
            bytes_down: self.bytes_down - earlier.bytes_down,
            bytes_up: self.bytes_up - earlier.bytes_up,
        }
    }
}

/// What one step did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StepReport {
    /// Step number (1 for the first step).
    pub step: u64,
    /// Time at the end of the step, seconds.
    pub time_s: f64,
    /// Phase times.
    pub phases: PhaseTimes,
    /// The linear solve.
    pub cg: CgStats,
    /// Largest node displacement from rest, metres.
    pub max_displacement_m: f64,
    /// Reaction per constraint group.
    pub reactions: Vec<GroupReaction>,
    /// Elements with `det F <= 0` at the start of the step.
    pub inverted_elements: usize,
    /// Non-finite values met (the step is rejected when any is).
    pub non_finite: usize,
    /// Constrained DOFs.
    pub constrained_dofs: usize,
    /// Sliding contact nodes (held against an instrument's surface by a normal spring).
    pub sliding_nodes: usize,
    /// What this step did to the preconditioner (a multigrid hierarchy is kept between steps).
    pub precond_rebuild: PrecondRebuild,
    /// The phase times (not the total) are GPU timestamp-query spans (GPU backend on an adapter
    /// that has them); otherwise they are host wall-clock times.
    pub gpu_timestamps: bool,
}

/// A step that could not be taken. The state is left as it was before the step.
#[derive(Debug, Error)]
pub enum StepError {
    /// The solve produced NaN or infinite values.
    #[error("step {}: {} non-finite values (CG: {} iterations, residual {:e}); state left unchanged", .0.step, .0.non_finite, .0.cg.iterations, .0.cg.rel_residual)]
    NonFinite(Box<StepReport>),
    /// The rearranged path needs whole-node constraints.
    #[error("node {node}: only some axes are prescribed; the rearranged path needs all three (use the projected path)")]
    PartialConstraint {
        /// The node.
        node: usize,
    },
    /// A constraint group names a node that does not exist.
    #[error(transparent)]
    BadGroupNode(#[from] GroupNodeError),
}

/// Kinetic and elastic energy, joules.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Energy {
    /// `sum m v^2 / 2`.
    pub kinetic_j: f64,
    /// Corotational elastic energy.
    pub elastic_j: f64,
}
