//! Linear solvers on a linear-operator trait: preconditioned conjugate gradients with a reusable
//! workspace (no allocation per solve), generic over a [`Preconditioner`]: Jacobi / 3x3
//! block-Jacobi ([`BlockDiagonal`]) and smoothed-aggregation algebraic multigrid ([`amg::Amg`]).

pub mod amg;
mod cg;
mod vec;

pub use cg::{CgSettings, CgStats, CgWorkspace, pcg};
pub(crate) use vec::dot_with;
pub use vec::{axpy, dot, norm};

use serde::{Deserialize, Serialize};

use crate::sparse::{Block, BlockCsr};

/// A symmetric positive (semi-)definite linear operator on flat vectors.
pub trait LinearOperator: Sync {
    /// Vector length.
    fn dim(&self) -> usize;
    /// `y = A x`.
    fn apply(&self, x: &[f64], y: &mut [f64]);
}

impl LinearOperator for BlockCsr {
    fn dim(&self) -> usize {
        3 * self.nrows
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.spmv(x, y);
    }
}

/// `P A P` for a per-DOF mask `P` (true: the DOF is constrained and held at zero): the operator
/// of projected (filtered) CG.
pub struct Projected<'a> {
    /// The full operator.
    pub a: &'a BlockCsr,
    /// One flag per DOF.
    pub constrained: &'a [bool],
}

impl LinearOperator for Projected<'_> {
    fn dim(&self) -> usize {
        3 * self.a.nrows
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        use rayon::prelude::*;
        let a = self.a;
        y.par_chunks_mut(3).with_min_len(crate::sparse::PAR_MIN_LEN).enumerate().for_each(|(i, yi)| {
            let out = a.row_times(i, x);
            for k in 0..3 {
                yi[k] = if self.constrained[3 * i + k] { 0.0 } else { out[k] };
            }
        });
    }
}

/// A symmetric positive definite preconditioner `M^-1` for PCG.
///
/// `apply` takes `&mut self` so that a preconditioner keeps its own scratch (a multigrid cycle's
/// level vectors, a reduction's partial sums) and applies without allocating. For projected CG
/// the preconditioner must map a residual that vanishes on the constrained DOFs to a `z` that
/// vanishes there too.
pub trait Preconditioner {
    /// `z = M^-1 r`; returns `r . z`.
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64;
}

/// Which preconditioner PCG uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PreconditionerKind {
    /// None (plain CG).
    None,
    /// Inverse of the diagonal.
    Jacobi,
    /// Inverse of each node's 3x3 diagonal block.
    BlockJacobi,
    /// Smoothed-aggregation algebraic multigrid ([`amg::Amg`], one V-cycle per application;
    /// CPU only).
    Amg,
    /// Chosen per backend and size ([`PreconditionerKind::for_cpu`], [`PreconditionerKind::for_gpu`]).
    Auto,
}

impl PreconditionerKind {
    /// The preconditioner the CPU backend runs for `auto` on a mesh of `nodes` nodes (other
    /// kinds are themselves): block Jacobi at every size for now. Multigrid is the faster
    /// solve from about 9,000 nodes, but on the real 9,356-node hemisphere
    /// (`scenarios/hemisphere-press.toml`, 100 steps against block Jacobi at tol 1e-10) its
    /// default hierarchy, refreshed every 10 steps, converges the residual to 1e-6 while a few
    /// weakly attached pieces of the mesh are 8.8 mm off (83% of the largest displacement);
    /// block Jacobi at 1e-6 is 0.07 mm off and was 1.7x faster in the contact steps (70 against
    /// 122 ms). `amg` stays available by name.
    pub fn for_cpu(self, _nodes: usize) -> PreconditionerKind {
        match self {
            PreconditionerKind::Auto => PreconditionerKind::BlockJacobi,
            k => k,
        }
    }

    /// The preconditioner the GPU backend runs for `auto`: block Jacobi (it has no multigrid).
    pub fn for_gpu(self) -> PreconditionerKind {
        match self {
            PreconditionerKind::Auto => PreconditionerKind::BlockJacobi,
            k => k,
        }
    }
}

/// A block-diagonal preconditioner: one 3x3 inverse per node (Jacobi uses diagonal ones).
/// Constrained DOFs get an identity row and column, so the preconditioned residual stays zero
/// there.
#[derive(Clone, Debug, Default)]
pub struct BlockDiagonal {
    /// Inverse blocks, row-major.
    pub inv: Vec<Block>,
    /// Partial sums of `r . z` (scratch of [`Preconditioner::apply`]).
    partials: Vec<f64>,
}

impl BlockDiagonal {
    /// Rebuilds the inverse blocks from the diagonal blocks `diag` (one per node), for the given
    /// kind and optional per-DOF constraint mask. Reuses its storage.
    pub fn update(
        &mut self,
        kind: PreconditionerKind,
        diag: impl Iterator<Item = Block>,
        constrained: Option<&[bool]>,
    ) {
        let kind = kind.for_gpu(); // `auto` here means block Jacobi
        self.inv.clear();
        const I3: Block = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        for (i, mut b) in diag.enumerate() {
            let fixed = [0, 1, 2].map(|k| constrained.is_some_and(|c| c[3 * i + k]));
            // Constrained rows and columns become identity; Jacobi keeps only the diagonal.
            for r in 0..3 {
                for c in 0..3 {
                    let keep = !(fixed[r] || fixed[c]) && (kind == PreconditionerKind::BlockJacobi || r == c);
                    if !keep {
                        b[3 * r + c] = if r == c && fixed[r] { 1.0 } else { 0.0 };
                    }
                }
            }
            let mut inv = match kind {
                PreconditionerKind::None | PreconditionerKind::Amg => I3,
                PreconditionerKind::Jacobi => {
                    let d = |x: f64| {
                        if x > 0.0 && x.is_finite() { 1.0 / x } else { 1.0 }
                    };
                    [d(b[0]), 0.0, 0.0, 0.0, d(b[4]), 0.0, 0.0, 0.0, d(b[8])]
                }
                PreconditionerKind::BlockJacobi | PreconditionerKind::Auto => {
                    crate::sparse::invert_block(&b).unwrap_or(I3)
                }
            };
            // P M^-1 P: the constrained components of z stay zero.
            for r in 0..3 {
                for c in 0..3 {
                    if fixed[r] || fixed[c] {
                        inv[3 * r + c] = 0.0;
                    }
                }
            }
            self.inv.push(inv);
        }
    }

    /// A block-diagonal preconditioner with the given inverse blocks.
    pub fn from_inverse_blocks(inv: Vec<Block>) -> Self {
        Self { inv, partials: Vec::new() }
    }
}

impl Preconditioner for BlockDiagonal {
    /// `z_i = inv_i r_i` per node; `r . z` summed in fixed chunks (deterministic).
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        vec::block_diag_apply_with(&self.inv, r, z, &mut self.partials)
    }
}
