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
    /// Smoothed-aggregation algebraic multigrid ([`amg::Amg`], one V-cycle per application; on
    /// the GPU the host's hierarchy in f32 with the cycle in WGSL, the Jacobi and Chebyshev
    /// smoothers only).
    Amg,
    /// Chosen per backend and scene ([`PreconditionerKind::for_cpu`]: multigrid on the CPU where
    /// the tissue can break, block Jacobi elsewhere; [`PreconditionerKind::for_gpu`]).
    Auto,
}

impl PreconditionerKind {
    /// The preconditioner the CPU backend runs for `auto` on a mesh of `nodes` nodes whose
    /// scene can (`fracture`) or cannot fracture (other kinds are themselves): multigrid where
    /// the tissue breaks, block Jacobi elsewhere, from `fissure report` on the shipped scenes
    /// (CPU, 2 threads, against the tol-1e-12 reference; the meshes without pinches):
    /// - blunt dissection (4,725 nodes, 300 steps), at the scene's tol 1e-6: block Jacobi 12.6
    ///   ms per step with the instrument force 5.2% and the displacement 11% off (other
    ///   elements break, at other steps), multigrid 14.0 ms with 0.06% and 0.04%; block Jacobi
    ///   needs tol 1e-8 (23.0 ms) for that (paired runs, `farm-bench`: the whole 300-step run
    ///   with multigrid at 1e-6 takes 0.81 of block Jacobi's at 1e-8, and 1.26 of its at 1e-6);
    ///   at scale 0.8 (2,652 nodes) both are within 0.02% at 1e-6, in about the same time
    ///   (6.6 and 6.2 ms in one report, 7.0 and 9.4 in another);
    /// - without fracture the errors at a tolerance are alike and block Jacobi is as fast or
    ///   faster: brain retraction (7,893 nodes, 250 steps) at 1e-6 10.5 against 11.7 ms median
    ///   (13.4 against 15.7 mean: the refreshes); on the hemisphere press (9,263 nodes, 250
    ///   steps) 27.2 against 23.7 ms median but 28.4 against 29.9 mean (a V-cycle costs about 7
    ///   products with the matrix there).
    ///
    /// The size does not enter the choice so far (the scenes measured are 2,652-9,263 nodes).
    pub fn for_cpu(self, _nodes: usize, fracture: bool) -> PreconditionerKind {
        match self {
            PreconditionerKind::Auto if fracture => PreconditionerKind::Amg,
            PreconditionerKind::Auto => PreconditionerKind::BlockJacobi,
            k => k,
        }
    }

    /// The preconditioner the GPU backend runs for `auto`: block Jacobi. Its multigrid runs
    /// when named: it takes a fifth to a third of the iterations on lavapipe (mean per step,
    /// against block Jacobi's: blunt dissection 7.0 and 34.1, hemisphere press 8.3 and 38.2,
    /// brain retraction 4.4 and 12.6), but an iteration of it runs a few kernels per level
    /// where block Jacobi's runs one, and what each costs on a real GPU has not been measured
    /// yet.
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
