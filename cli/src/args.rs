//! The command line's names for core settings: clap value enums mapped onto the core's types
//! (the core library parses no arguments).

use clap::ValueEnum;

use fissure::backend::BackendKind;
use fissure::solve::PreconditionerKind;
use fissure::solve::amg::SmootherKind;
use fissure::step::{BoundaryPath, RefreshRunner, StepSettings};

/// `--backend`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// CPU, f64, rayon (the reference).
    Cpu,
    /// GPU through wgpu, f32 (falls back to the CPU, with a message, without an adapter).
    Gpu,
}

impl From<Backend> for BackendKind {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Cpu => BackendKind::Cpu,
            Backend::Gpu => BackendKind::Gpu,
        }
    }
}

/// `--vtu-units`: the length unit of written VTU files.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum VtuUnits {
    /// Metres (SI, ParaView).
    #[default]
    M,
    /// Millimetres (3D Slicer, image viewers).
    Mm,
}

impl From<VtuUnits> for fissure::output::VtuUnit {
    fn from(u: VtuUnits) -> Self {
        match u {
            VtuUnits::M => fissure::output::VtuUnit::Metres,
            VtuUnits::Mm => fissure::output::VtuUnit::Millimetres,
        }
    }
}

/// `--preconditioner(s)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preconditioner {
    /// Plain CG.
    None,
    /// Diagonal.
    Jacobi,
    /// 3x3 block diagonal.
    BlockJacobi,
    /// Smoothed-aggregation algebraic multigrid (CPU).
    Amg,
    /// Chosen by the backend: multigrid on the CPU where the tissue can break, block Jacobi
    /// elsewhere and on the GPU.
    Auto,
}

impl From<Preconditioner> for PreconditionerKind {
    fn from(p: Preconditioner) -> Self {
        match p {
            Preconditioner::None => PreconditionerKind::None,
            Preconditioner::Jacobi => PreconditionerKind::Jacobi,
            Preconditioner::BlockJacobi => PreconditionerKind::BlockJacobi,
            Preconditioner::Amg => PreconditionerKind::Amg,
            Preconditioner::Auto => PreconditionerKind::Auto,
        }
    }
}

/// `--amg-smoother`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AmgSmoother {
    /// Damped block Jacobi, one sweep.
    Jacobi,
    /// Chebyshev of degree 2 in `D^-1 A`.
    Chebyshev,
    /// Symmetric block Gauss-Seidel (sequential).
    GaussSeidel,
}

impl From<AmgSmoother> for SmootherKind {
    fn from(s: AmgSmoother) -> Self {
        match s {
            AmgSmoother::Jacobi => SmootherKind::Jacobi,
            AmgSmoother::Chebyshev => SmootherKind::Chebyshev,
            AmgSmoother::GaussSeidel => SmootherKind::GaussSeidel,
        }
    }
}

/// `--amg-refresh-runner`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AmgRefreshRunner {
    /// In parts where the step's threads have every core, else on a worker thread.
    Auto,
    /// On a worker thread beside the steps.
    Worker,
    /// In parts on the step's threads, a share at each step until it lands.
    InParts,
}

impl From<AmgRefreshRunner> for RefreshRunner {
    fn from(r: AmgRefreshRunner) -> Self {
        match r {
            AmgRefreshRunner::Auto => RefreshRunner::Auto,
            AmgRefreshRunner::Worker => RefreshRunner::Worker,
            AmgRefreshRunner::InParts => RefreshRunner::InParts,
        }
    }
}

/// The multigrid options `run` and `bench` share, applied over a scene's own `[solver]`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct AmgArgs {
    /// Multigrid smoother (default: the scene's).
    #[arg(long, value_enum)]
    pub amg_smoother: Option<AmgSmoother>,
    /// Multigrid: aggressive coarsening of the finest level (true/false; default: the scene's).
    #[arg(long)]
    pub amg_aggressive: Option<bool>,
    /// Multigrid: the V-cycle in f32 (true/false; default: the scene's).
    #[arg(long)]
    pub amg_single_precision: Option<bool>,
    /// Multigrid: refresh the hierarchy every this many steps besides the refreshes releases,
    /// stalled solves and (CPU) fracture ask for (0: no schedule, refreshed at a quiet step once
    /// the solves have run 16 iterations above the fewest since the last, or at any step once
    /// they have run 64; default: the scene's, 0 unless it says).
    #[arg(long)]
    pub amg_refresh_every: Option<u32>,
    /// Multigrid: a refresh lands this many steps after it was asked for (CPU: 0 refreshes at
    /// once; default: the scene's).
    #[arg(long)]
    pub amg_refresh_lag: Option<u32>,
    /// CPU multigrid: where a refresh with a lag runs (the same results either way; default
    /// auto).
    #[arg(long, value_enum)]
    pub amg_refresh_runner: Option<AmgRefreshRunner>,
}

impl AmgArgs {
    /// Writes the options given over `s`.
    pub fn apply(&self, s: &mut StepSettings) {
        if let Some(m) = self.amg_smoother {
            s.amg_smoother = m.into();
        }
        if let Some(a) = self.amg_aggressive {
            s.amg_aggressive = a;
        }
        if let Some(f) = self.amg_single_precision {
            s.amg_single_precision = f;
        }
        if let Some(k) = self.amg_refresh_every {
            s.amg_refresh_every = k;
        }
        if let Some(k) = self.amg_refresh_lag {
            s.amg_refresh_lag = k;
        }
        if let Some(r) = self.amg_refresh_runner {
            s.amg_refresh_runner = r.into();
        }
    }
}

/// The GPU backend's options `run`, `bench` and `haptics` share, applied over a scene's own
/// `[solver]`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct GpuArgs {
    /// GPU: check CG convergence at least this many iterations apart after the first check
    /// (every this many with `--gpu-legacy-transfers`; default: the scene's).
    #[arg(long)]
    pub gpu_check_every: Option<u32>,
    /// GPU: download every position for the contact update and check CG convergence every
    /// `gpu_check_every` iterations from the first: what the step did before the device-side
    /// broad phase and the predicted first batch (to measure them against).
    #[arg(long)]
    pub gpu_legacy_transfers: bool,
}

impl GpuArgs {
    /// Writes the options given over `s`.
    pub fn apply(&self, s: &mut StepSettings) {
        if let Some(k) = self.gpu_check_every {
            s.gpu_check_every = k;
        }
        s.gpu_legacy_transfers |= self.gpu_legacy_transfers;
    }
}

/// `--paths`: how constrained DOFs leave the solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Path {
    /// Projected PCG on the full matrix.
    Projected,
    /// The paper's COO rearrangement and CG on `A_ff`.
    Rearranged,
}

impl From<Path> for BoundaryPath {
    fn from(p: Path) -> Self {
        match p {
            Path::Projected => BoundaryPath::Projected,
            Path::Rearranged => BoundaryPath::Rearranged,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_names_are_the_core_serde_names() {
        // The command line and the scenario/package files spell a setting the same way.
        for p in Preconditioner::value_variants() {
            let name = p.to_possible_value().expect("visible").get_name().to_string();
            let core: PreconditionerKind = (*p).into();
            assert_eq!(serde_json::to_value(core).expect("serialises"), serde_json::Value::String(name));
        }
        for p in AmgSmoother::value_variants() {
            let name = p.to_possible_value().expect("visible").get_name().to_string();
            let core: SmootherKind = (*p).into();
            assert_eq!(serde_json::to_value(core).expect("serialises"), serde_json::Value::String(name));
        }
        for p in Path::value_variants() {
            let name = p.to_possible_value().expect("visible").get_name().to_string();
            let core: BoundaryPath = (*p).into();
            assert_eq!(serde_json::to_value(core).expect("serialises"), serde_json::Value::String(name));
        }
        for b in Backend::value_variants() {
            let name = b.to_possible_value().expect("visible").get_name().to_string();
            let core: BackendKind = (*b).into();
            assert_eq!(serde_json::to_value(core).expect("serialises"), serde_json::Value::String(name));
        }
    }
}
