//! The command line's names for core settings: clap value enums mapped onto the core's types
//! (the core library parses no arguments).

use clap::ValueEnum;

use fissure::backend::BackendKind;
use fissure::solve::PreconditionerKind;
use fissure::step::BoundaryPath;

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

/// `--preconditioner(s)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preconditioner {
    /// Plain CG.
    None,
    /// Diagonal.
    Jacobi,
    /// 3x3 block diagonal.
    BlockJacobi,
}

impl From<Preconditioner> for PreconditionerKind {
    fn from(p: Preconditioner) -> Self {
        match p {
            Preconditioner::None => PreconditionerKind::None,
            Preconditioner::Jacobi => PreconditionerKind::Jacobi,
            Preconditioner::BlockJacobi => PreconditionerKind::BlockJacobi,
        }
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
