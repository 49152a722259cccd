//! Smoothed-aggregation algebraic multigrid on 3x3 blocks (Vanek, Mandel and Brezina 1996), the
//! preconditioner of (projected) CG for `A = c_k K + c_m M`.
//!
//! Setup, level `l -> l + 1` (`A_0` is the system matrix with its constrained DOFs replaced by
//! identity rows and columns, `A~ = P A P + (I - P)`):
//! 1. strong connections (Frobenius norms of the blocks, threshold `theta`; on the finest level
//!    from the unconstrained matrix, so that aggregates do not depend on the mask) and
//!    standard aggregation (pass 1: a node with no aggregated neighbour and its neighbours;
//!    pass 2: join a neighbour's aggregate; pass 3: the rest), optionally on the distance-2
//!    graph (aggressive coarsening);
//! 2. the tentative prolongator `T` from the near-null space (six rigid-body modes on the finest
//!    level, masked on constrained DOFs and projected off the direction of a node's stiff
//!    spring, `tentative::stiff_projected`) by a QR per aggregate, `B_l = T B_{l+1}`;
//! 3. the smoothed prolongator `P = (I - omega / lambda D^-1 A_l) T` with
//!    `lambda ~ lambda_max(D^-1 A_l)` (Lanczos) and `omega = 4/3`;
//! 4. the Galerkin operator `A_{l+1} = P^T A_l P`, dead coarse DOFs (dropped QR columns) set to
//!    identity rows and columns;
//!
//! until a level has at most `max_coarse_dofs` unknowns, which is factored densely (Cholesky).
//!
//! The V-cycle (`z = V(A_0, r)`): `x = S_pre(b)` from zero, `r_l = b - A_l x`,
//! `x += P V(A_{l+1}, P^T r_l)`, `x = S_post(x, b)`, with `S_post` the adjoint of `S_pre`
//! (the same Jacobi or Chebyshev sweep; backward after forward Gauss-Seidel), so `M^-1 = V` is
//! symmetric, and positive definite when the smoother converges (`0 < eig(S A) < 2`).
//!
//! Constrained DOFs: `A~` decouples them with identity rows, the near-null space is zero on
//! them, so `T` and `P` have zero rows there and every smoother leaves a zero residual
//! component zero: on residuals that vanish on the constrained DOFs (all residuals of projected
//! CG) `z` vanishes there too, and `M^-1` is SPD on the free DOFs.
//!
//! Two refresh granularities: [`Amg::new`] (everything) and [`Amg::refresh`], which keeps the
//! aggregates and the tentative prolongators (refitted only if the constraint mask or the
//! stiff springs changed the near-null space) and
//! recomputes the smoother data, smoothed prolongators and Galerkin operators from a matrix of
//! the same pattern (new values, or elements removed: their blocks are zero).

mod aggregate;
mod coarse;
mod export;
mod parts;
mod product;
mod smoother;
mod tentative;

use std::collections::HashMap;
use std::time::Instant;

use rayon::prelude::*;

pub use self::export::{LevelData, SweepStep, sweep_steps};
pub use self::parts::RefreshParts;

use self::coarse::CoarseSolve;
use self::smoother::{BlockOf, LevelOp, MatRef, Node, Scratch};
use self::tentative::Modes;
use super::Preconditioner;
use super::vec::dot_with;
use crate::sparse::{Block, BlockCsr};

/// The smoother of each V-cycle level (one application before and its adjoint after the
/// coarse correction).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Smoother {
    /// `sweeps` damped block-Jacobi sweeps `x += (omega / lambda) D^-1 (b - A x)`.
    Jacobi {
        /// Damping relative to `1 / lambda_max(D^-1 A)` (below 2).
        omega: f64,
        /// Sweeps before and after.
        sweeps: usize,
    },
    /// A Chebyshev polynomial of `degree` in `D^-1 A` on `[lower hi, hi]`, `hi = upper lambda`
    /// (one product with `A` per degree).
    Chebyshev {
        /// Polynomial degree.
        degree: usize,
        /// Lower end of the damped interval, as a fraction of the upper end.
        lower: f64,
        /// Safety factor on the Lanczos estimate (an under-estimate would amplify the top).
        upper: f64,
    },
    /// `sweeps` forward block Gauss-Seidel sweeps before, as many backward after (sequential).
    SymmetricGaussSeidel {
        /// Sweeps before and after.
        sweeps: usize,
    },
}

impl Smoother {
    /// Damped block Jacobi, `omega = 4/3`, one sweep.
    pub const JACOBI: Smoother = Smoother::Jacobi { omega: 4.0 / 3.0, sweeps: 1 };
    /// Chebyshev of degree 2 on `[0.1 hi, hi]`, `hi = 1.1 lambda` (the default).
    pub const CHEBYSHEV: Smoother = Smoother::Chebyshev { degree: 2, lower: 0.1, upper: 1.1 };
    /// One symmetric block Gauss-Seidel sweep.
    pub const GAUSS_SEIDEL: Smoother = Smoother::SymmetricGaussSeidel { sweeps: 1 };

    /// Whether the sweep is sequential (Gauss-Seidel), not a polynomial in `D^-1 A`.
    pub fn is_sequential(&self) -> bool {
        matches!(self, Smoother::SymmetricGaussSeidel { .. })
    }
}

/// The smoother as a scene or the command line names it (the defaults of each kind).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherKind {
    /// [`Smoother::JACOBI`].
    Jacobi,
    /// [`Smoother::CHEBYSHEV`].
    Chebyshev,
    /// [`Smoother::GAUSS_SEIDEL`] (sequential).
    GaussSeidel,
}

impl SmootherKind {
    /// The smoother with this kind's default parameters.
    pub fn smoother(self) -> Smoother {
        match self {
            SmootherKind::Jacobi => Smoother::JACOBI,
            SmootherKind::Chebyshev => Smoother::CHEBYSHEV,
            SmootherKind::GaussSeidel => Smoother::GAUSS_SEIDEL,
        }
    }
}

/// Setup parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmgSettings {
    /// Strength threshold `theta` (0: every non-zero coupling is strong).
    pub strength_threshold: f64,
    /// A level with at most this many unknowns is the coarsest (dense Cholesky).
    pub max_coarse_dofs: usize,
    /// At most this many levels.
    pub max_levels: usize,
    /// The smoother.
    pub smoother: Smoother,
    /// Prolongator smoothing `omega` (relative to `1 / lambda_max(D^-1 A)`).
    pub prolongation_omega: f64,
    /// Lanczos steps of each spectral estimate.
    pub lanczos_steps: usize,
    /// How many of the finest levels aggregate on the distance-2 strong graph (aggressive
    /// coarsening: larger aggregates, a sparser hierarchy, weaker coarse spaces); 0: none.
    pub aggressive_levels: usize,
    /// Run the V-cycle in f32 on a rounded copy of the hierarchy (blocks of 48 bytes, by
    /// padded columns, against 72 in f64; the hierarchy is computed in f64 and PCG stays in
    /// f64).
    pub single_precision: bool,
}

impl Default for AmgSettings {
    /// `theta = 0`, standard aggregation, Chebyshev smoothing, coarsest level at most 500
    /// unknowns, `omega = 4/3`, 12 Lanczos steps.
    fn default() -> Self {
        Self {
            strength_threshold: 0.0,
            max_coarse_dofs: 500,
            max_levels: 10,
            smoother: Smoother::CHEBYSHEV,
            prolongation_omega: 4.0 / 3.0,
            lanczos_steps: 12,
            aggressive_levels: 0,
            single_precision: false,
        }
    }
}

/// One level of the hierarchy, for reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelInfo {
    /// Unknowns.
    pub dofs: usize,
    /// Stored 3x3 blocks of the operator.
    pub blocks: usize,
    /// Constrained (finest) or dead (coarser) DOFs, identity rows.
    pub masked_dofs: usize,
    /// The estimate of `lambda_max(D^-1 A)`.
    pub lambda_max: f64,
    /// Stored 3x3 blocks of the smoothed prolongator to the next level (0 on the coarsest).
    pub prolongator_blocks: usize,
}

/// Where the last setup or refresh spent its time, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SetupTimes {
    /// Copy of the finest matrix with the constraints applied.
    pub copy_ms: f64,
    /// Strength graphs and aggregation (full setup only).
    pub aggregation_ms: f64,
    /// Tentative prolongators (QR per aggregate; at a refresh only if the mask changed).
    pub tentative_ms: f64,
    /// Symbolic products (full setup only).
    pub symbolic_ms: f64,
    /// Block inverses and spectral estimates.
    pub smoother_ms: f64,
    /// Smoothed prolongators, their transposes and the Galerkin products.
    pub galerkin_ms: f64,
    /// Dense factorisation of the coarsest level.
    pub coarse_ms: f64,
    /// Rounding the hierarchy to f32 (single-precision cycle only).
    pub rounding_ms: f64,
}

impl SetupTimes {
    /// The sum of the phases.
    pub fn total_ms(&self) -> f64 {
        self.copy_ms
            + self.aggregation_ms
            + self.tentative_ms
            + self.symbolic_ms
            + self.smoother_ms
            + self.galerkin_ms
            + self.coarse_ms
            + self.rounding_ms
    }
}

/// The restriction to the next level and what a refresh keeps of it.
#[derive(Clone, Debug)]
struct Transfer {
    /// Block rows per aggregation node of this level (1 on the finest, 2 below).
    b: usize,
    /// Aggregate of each node.
    agg: Vec<u32>,
    /// Number of aggregates.
    count: usize,
    /// Tentative prolongator.
    t: BlockCsr,
    /// Where each block of `t` sits in `p`.
    t_slot: Vec<u32>,
    /// Smoothed prolongator.
    p: BlockCsr,
    /// `P^T`, and the block of `p` each of its blocks transposes.
    r: BlockCsr,
    r_map: Vec<u32>,
    /// `A_l P`.
    ap: BlockCsr,
}

/// One level: its operator, smoother data and cycle vectors.
#[derive(Clone, Debug)]
struct Level {
    a: BlockCsr,
    /// Identity rows (constrained on the finest level, dead below).
    mask: Vec<bool>,
    /// Near-null space (unmasked on the finest level).
    modes: Vec<Modes>,
    dinv: Vec<Block>,
    lambda: f64,
    /// The f64 cycle's vectors (empty with an f32 cycle).
    bufs: Bufs<[f64; 3]>,
    /// The f32 cycle's copy of the operators and its vectors (`None` with an f64 cycle).
    single: Option<Single>,
    down: Option<Transfer>,
}

/// A level's cycle vectors, one node each: right-hand side and iterate (empty on the finest
/// level, which uses the caller's), and the smoother's scratch.
#[derive(Clone, Debug, Default)]
struct Bufs<N> {
    b: Vec<N>,
    x: Vec<N>,
    r: Vec<N>,
    d: Vec<N>,
    e: Vec<N>,
}

impl<N: Node> Bufs<N> {
    fn new(nodes: usize, finest: bool) -> Self {
        let cycle = if finest { 0 } else { nodes };
        Self {
            b: vec![N::zero(); cycle],
            x: vec![N::zero(); cycle],
            r: vec![N::zero(); nodes],
            d: vec![N::zero(); nodes],
            e: vec![N::zero(); nodes],
        }
    }
}

/// An f32 block of the cycle: by columns, each padded to four lanes (a block product is three
/// 4-lane multiply-adds; measured on this 2-core machine, 25-30% faster than nine scalar ones
/// on the contact scenes' finest operators, for a third more bytes).
type Block32 = [[f32; 4]; 3];

/// A level's operators rounded to f32 (the patterns are the f64 ones'), and its vectors.
#[derive(Clone, Debug, Default)]
struct Single {
    a: Vec<Block32>,
    dinv: Vec<Block32>,
    p: Vec<Block32>,
    r: Vec<Block32>,
    bufs: Bufs<[f32; 4]>,
}

fn round_blocks(src: &[Block], dst: &mut Vec<Block32>) {
    dst.clear();
    dst.par_extend(src.par_iter().map(smoother::columns));
}

impl Level {
    /// A level without cycle storage ([`Amg::round`] makes it, in the cycle's precision).
    fn new(a: BlockCsr, mask: Vec<bool>, modes: Vec<Modes>) -> Self {
        Self { a, mask, modes, dinv: Vec::new(), lambda: 1.0, bufs: Bufs::default(), single: None, down: None }
    }

    /// Makes the cycle's storage for `single` precision (the f32 copy, or the f64 vectors).
    fn set_precision(&mut self, single: bool, finest: bool) {
        let n = self.a.nrows;
        if single {
            let s = self.single.get_or_insert_with(|| Single { bufs: Bufs::new(n, finest), ..Default::default() });
            round_blocks(&self.a.values, &mut s.a);
            round_blocks(&self.dinv, &mut s.dinv);
            if let Some(t) = &self.down {
                round_blocks(&t.p.values, &mut s.p);
                round_blocks(&t.r.values, &mut s.r);
            }
            self.bufs = Bufs::default();
        } else {
            self.single = None;
            if self.bufs.r.len() != n {
                self.bufs = Bufs::new(n, finest);
            }
        }
    }

    fn smoother_data(&mut self, steps: usize) {
        smoother::block_inverses(&self.a, &mut self.dinv);
        self.lambda = smoother::lambda_max(&self.a, &self.dinv, &self.mask, steps);
    }
}

/// A smoothed-aggregation hierarchy and the V-cycle's workspace (allocated at setup; applying
/// allocates nothing).
#[derive(Clone, Debug)]
pub struct Amg {
    settings: AmgSettings,
    levels: Vec<Level>,
    coarse: CoarseSolve,
    partials: Vec<f64>,
    times: SetupTimes,
    /// The f32 cycle's input and output on the finest level (empty with an f64 cycle).
    r32: Vec<[f32; 4]>,
    z32: Vec<[f32; 4]>,
    /// The rigid-body modes of the rest shape, from which each setup and refresh takes the
    /// finest level's near-null space for its matrix ([`tentative::stiff_projected`]).
    rigid: Vec<Modes>,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// `dst = A~` for `src = A`: the rows and columns of `mask`ed DOFs zeroed, their diagonal 1.
/// `dst` has the pattern of `src`.
fn copy_masked(src: &BlockCsr, mask: &[bool], dst: &mut BlockCsr) {
    let (row_ptr, cols) = (&src.row_ptr, &src.cols);
    product::row_tasks(row_ptr, &mut dst.values).into_par_iter().for_each(|(start, end, vals)| {
        vals.copy_from_slice(&src.values[row_ptr[start] as usize..row_ptr[end] as usize]);
        apply_mask(start, end, row_ptr, cols, mask, vals);
    });
}

/// Identity rows and columns for the `mask`ed DOFs of rows `start..end` (values `vals`).
fn apply_mask(start: usize, end: usize, row_ptr: &[u32], cols: &[u32], mask: &[bool], vals: &mut [Block]) {
    let base = row_ptr[start] as usize;
    for i in start..end {
        let row_masked = [0, 1, 2].map(|r| mask[3 * i + r]);
        for k in row_ptr[i] as usize..row_ptr[i + 1] as usize {
            let j = cols[k] as usize;
            let col_masked = [0, 1, 2].map(|c| mask[3 * j + c]);
            if !row_masked.iter().chain(&col_masked).any(|&m| m) {
                continue;
            }
            let v = &mut vals[k - base];
            for r in 0..3 {
                for c in 0..3 {
                    if row_masked[r] || col_masked[c] {
                        v[3 * r + c] = if i == j && r == c { 1.0 } else { 0.0 };
                    }
                }
            }
        }
    }
}

/// `b` with the rows of `mask`ed DOFs of node `i` and the columns of those of node `j` zeroed
/// (a change to an operator whose masked DOFs are identity rows and columns).
fn mask_block(b: &mut Block, mask: &[bool], i: usize, j: usize) {
    for r in 0..3 {
        for c in 0..3 {
            if mask[3 * i + r] || mask[3 * j + c] {
                b[3 * r + c] = 0.0;
            }
        }
    }
}

/// A diagonal block's eigenvalues under this fraction of the block's norm before a
/// [`Amg::subtract`] are taken as gone (what is left of stiffness removed, up to rounding).
const RETAINED: f64 = 1e-6;

/// The pseudo-inverse of the symmetric block `b` over its eigenvalues above `floor` (zero
/// elsewhere): positive semi-definite, whatever rounding left in the directions below.
fn pseudo_inverse(b: &Block, floor: f64) -> Block {
    let m = nalgebra::Matrix3::from_row_slice(b);
    let e = ((m + m.transpose()) * 0.5).symmetric_eigen();
    let mut out = nalgebra::Matrix3::zeros();
    for k in 0..3 {
        let mu = e.eigenvalues[k];
        if mu > floor {
            let v = e.eigenvectors.column(k);
            out += v * v.transpose() / mu;
        }
    }
    std::array::from_fn(|k| out[(k / 3, k % 3)])
}

fn norm(b: &Block) -> f64 {
    b.iter().map(|v| v * v).sum::<f64>().sqrt()
}

fn transpose(b: &Block) -> Block {
    [b[0], b[3], b[6], b[1], b[4], b[7], b[2], b[5], b[8]]
}

/// `P = (I - w D^-1 A) T` into `tr.p` (whose values hold `A T` on entry).
fn smooth_prolongator(dinv: &[Block], w: f64, tr: &mut Transfer) {
    let BlockCsr { row_ptr, values, .. } = &mut tr.p;
    let (row_ptr, t, t_slot) = (&*row_ptr, &tr.t, &tr.t_slot);
    product::row_tasks(row_ptr, values).into_par_iter().for_each(|(start, end, vals)| {
        let base = row_ptr[start] as usize;
        for i in start..end {
            let m = dinv[i].map(|v| -w * v);
            for k in row_ptr[i] as usize..row_ptr[i + 1] as usize {
                vals[k - base] = product::mul(&m, &vals[k - base]);
            }
            for q in t.row_ptr[i] as usize..t.row_ptr[i + 1] as usize {
                let v = &mut vals[t_slot[q] as usize - base];
                for (vi, ti) in v.iter_mut().zip(&t.values[q]) {
                    *vi += ti;
                }
            }
        }
    });
}

/// The numeric Galerkin step `l -> l + 1`: `P`, `R = P^T`, `A P`, `A_{l+1} = R A P` (dead DOFs
/// identity).
fn galerkin(fine: &Level, tr: &mut Transfer, coarse: &mut Level, omega: f64) {
    product::numeric(&fine.a, &tr.t, &mut tr.p);
    smooth_prolongator(&fine.dinv, omega / fine.lambda, tr);
    product::transpose_values(&tr.p, &tr.r_map, &mut tr.r);
    product::numeric(&fine.a, &tr.p, &mut tr.ap);
    product::numeric(&tr.r, &tr.ap, &mut coarse.a);
    let c = &mut coarse.a;
    apply_mask(0, c.nrows, &c.row_ptr, &c.cols, &coarse.mask, &mut c.values);
}

impl Amg {
    /// Full setup from the system matrix `a`, the rest positions of its nodes (for the
    /// rigid-body modes) and the per-DOF constraint mask (`None`: nothing constrained).
    pub fn new(a: &BlockCsr, rest: &[[f64; 3]], constrained: Option<&[bool]>, settings: AmgSettings) -> Self {
        assert_eq!(a.nrows, a.ncols, "a square system");
        assert_eq!(a.nrows, rest.len(), "one rest position per node");
        let n = 3 * a.nrows;
        let mask = constrained.map_or_else(|| vec![false; n], <[bool]>::to_vec);
        assert_eq!(mask.len(), n, "one constraint flag per DOF");
        let mut times = SetupTimes::default();
        let t0 = Instant::now();
        let mut a0 = a.clone();
        copy_masked(a, &mask, &mut a0);
        times.copy_ms = ms(t0);
        let rigid = tentative::rigid_body_modes(rest);
        let modes = tentative::stiff_projected(&rigid, a, &mask);
        let mut levels = vec![Level::new(a0, mask, modes)];
        loop {
            let fine = levels.last_mut().expect("a level");
            let t0 = Instant::now();
            fine.smoother_data(settings.lanczos_steps);
            times.smoother_ms += ms(t0);
            let dofs = 3 * fine.a.nrows;
            if dofs <= settings.max_coarse_dofs || levels.len() >= settings.max_levels {
                break;
            }
            let t0 = Instant::now();
            let finest = levels.len() == 1;
            let aggressive = levels.len() <= settings.aggressive_levels;
            let fine = levels.last_mut().expect("a level");
            // Strength on the finest level from the unconstrained matrix, so that the aggregates
            // do not depend on the constraint mask (a refresh may bring another one).
            let b = if finest { 1 } else { 2 };
            let (mut ptr, mut adj) =
                aggregate::strength_graph(if finest { a } else { &fine.a }, b, settings.strength_threshold);
            if aggressive {
                (ptr, adj) = aggregate::square(&ptr, &adj);
            }
            let (agg, count) = aggregate::standard_aggregation(&ptr, &adj);
            times.aggregation_ms += ms(t0);
            if count == 0 || 6 * count >= dofs {
                break; // coarsening stalled: this level is the coarsest
            }
            let t0 = Instant::now();
            let mut t = tentative::pattern(&agg, b, count);
            let (modes, dead) = tentative::fit(&agg, b, count, &fine.modes, &fine.mask, &mut t);
            times.tentative_ms += ms(t0);
            let t0 = Instant::now();
            let p = product::symbolic(&fine.a, &t);
            let t_slot = (0..t.nrows)
                .flat_map(|i| (t.row_ptr[i] as usize..t.row_ptr[i + 1] as usize).map(move |q| (i, q)))
                .map(|(i, q)| {
                    p.find(i, t.cols[q] as usize).expect("A T holds T's pattern (A stores its diagonal)") as u32
                })
                .collect();
            let (r, r_map) = product::transpose_pattern(&p);
            let ap = product::symbolic(&fine.a, &p);
            let ac = product::symbolic(&r, &ap);
            times.symbolic_ms += ms(t0);
            let mut tr = Transfer { b, agg, count, t, t_slot, p, r, r_map, ap };
            let mut next = Level::new(ac, dead, modes);
            let t0 = Instant::now();
            galerkin(fine, &mut tr, &mut next, settings.prolongation_omega);
            times.galerkin_ms += ms(t0);
            fine.down = Some(tr);
            levels.push(next);
        }
        let t0 = Instant::now();
        let coarse = CoarseSolve::new(&levels.last().expect("a level").a);
        times.coarse_ms = ms(t0);
        let mut amg =
            Self { settings, levels, coarse, partials: Vec::new(), times, r32: Vec::new(), z32: Vec::new(), rigid };
        amg.round();
        amg
    }

    /// Numeric refresh from `a`, a matrix of the pattern of the setup's (new values, removed
    /// elements' blocks zero), and the constraint mask now: keeps the aggregates and the
    /// tentative prolongators (refitted, at the cost of a QR per aggregate, only where the mask
    /// or the matrix's stiff springs changed the near-null space); recomputes the smoother
    /// data, smoothed prolongators, Galerkin operators and the coarse factor. The same as all
    /// of [`Self::refresh_parts`] run by [`Self::refresh_some`] (which can spread it over
    /// several calls).
    pub fn refresh(&mut self, a: &BlockCsr, constrained: Option<&[bool]>) {
        let mut job = self.refresh_parts();
        self.refresh_some(&mut job, a, constrained, 1.0);
    }

    /// Takes `delta` out of the hierarchy without a refresh: `delta` holds finest-level blocks
    /// `(row, column, block)` to subtract, symmetric as a whole (a removed element's
    /// contribution to `A`, each pair of nodes both ways, each diagonal block once; repeats are
    /// summed). The hierarchy's constraint mask applies to it. The change is carried down
    /// through the kept prolongators, `A_{l+1} -= P_l^T dA_l P_l`, so every coarse operator is
    /// still the Galerkin operator of the kept `P_l` (exact, and positive semi-definite where
    /// `A_0 - dA_0` is: a sum of the remaining elements' contributions). The block inverses of
    /// the rows whose diagonal changed are recomputed as pseudo-inverses over the eigenvalues
    /// above 1e-6 of the block's norm before: what rounding leaves of a direction whose
    /// stiffness was all removed (a node whose elements all broke, an aggregate of such nodes)
    /// is not inverted, so the smoother leaves it. (Inverted as it was, such a residue gave
    /// huge indefinite blocks, and PCG broke down on 13 of 100 steps of the blunt dissection
    /// with its fracture thresholds divided by 10.) The prolongators, spectral estimates and the
    /// coarsest level's factor are kept (its operator is updated; see the body for why the
    /// cycle stays positive definite with the old factor). Returns the coarse blocks changed on
    /// each level below the finest.
    pub fn subtract(&mut self, delta: &[(u32, u32, Block)]) -> Vec<usize> {
        let t0 = Instant::now();
        let mut changed = Vec::new();
        let mut d: HashMap<(u32, u32), Block> = HashMap::new();
        for &(i, j, b) in delta {
            let e = d.entry((i, j)).or_insert([0.0; 9]);
            for (e, b) in e.iter_mut().zip(&b) {
                *e += b;
            }
        }
        for (l, lev) in self.levels.iter_mut().enumerate() {
            let mut list: Vec<((u32, u32), Block)> = d.drain().collect();
            list.sort_unstable_by_key(|e| e.0);
            for ((i, j), b) in &mut list {
                mask_block(b, &lev.mask, *i as usize, *j as usize);
            }
            if l > 0 {
                changed.push(list.len());
            }
            for &((i, j), b) in &list {
                let k = lev.a.find(i as usize, j as usize).expect("a change within the operator's pattern");
                let before = (i == j).then(|| norm(&lev.a.values[k]));
                for (v, b) in lev.a.values[k].iter_mut().zip(&b) {
                    *v -= b;
                }
                if let Some(before) = before {
                    lev.dinv[i as usize] = pseudo_inverse(&lev.a.values[k], RETAINED * before);
                }
            }
            if let Some(s) = lev.single.as_mut() {
                for &((i, j), _) in &list {
                    let k = lev.a.find(i as usize, j as usize).expect("found above");
                    s.a[k] = smoother::columns(&lev.a.values[k]);
                    if i == j {
                        s.dinv[i as usize] = smoother::columns(&lev.dinv[i as usize]);
                    }
                }
            }
            let Some(tr) = lev.down.as_ref() else { break };
            let p = &tr.p;
            for &((i, j), b) in &list {
                let (i, j) = (i as usize, j as usize);
                for q in p.row_ptr[j] as usize..p.row_ptr[j + 1] as usize {
                    let bp = product::mul(&b, &p.values[q]);
                    for k in p.row_ptr[i] as usize..p.row_ptr[i + 1] as usize {
                        let pt = transpose(&p.values[k]);
                        let e = d.entry((p.cols[k], p.cols[q])).or_insert([0.0; 9]);
                        product::mul_add(e, &pt, &bp);
                    }
                }
            }
        }
        // The coarsest level keeps its factor: the removal only lowered the operator
        // (`A_c' = A_c - dA_c`, `dA_c` positive semi-definite), so the old inverse satisfies
        // `0 < eig(A_c^-1 A_c') <= 1`. The coarse correction then under-corrects and the cycle
        // stays symmetric positive definite; refactoring (a dense Cholesky, 4-6 ms at 396
        // unknowns) would cost the update about 20 times over.
        self.times = SetupTimes { galerkin_ms: ms(t0), ..SetupTimes::default() };
        changed
    }

    /// Prepares the cycle's storage for the precision of the settings (after a setup or a
    /// refresh).
    fn round(&mut self) {
        let t0 = Instant::now();
        let single = self.settings.single_precision;
        for (l, level) in self.levels.iter_mut().enumerate() {
            level.set_precision(single, l == 0);
        }
        let n = if single { self.levels[0].a.nrows } else { 0 };
        self.r32.resize(n, [0.0; 4]);
        self.z32.resize(n, [0.0; 4]);
        self.times.rounding_ms = ms(t0);
    }

    /// The settings of the setup.
    pub fn settings(&self) -> &AmgSettings {
        &self.settings
    }

    /// Changes the smoother (no setup needed: every smoother uses the same level data).
    pub fn set_smoother(&mut self, smoother: Smoother) {
        self.settings.smoother = smoother;
    }

    /// The levels, finest first.
    pub fn levels(&self) -> Vec<LevelInfo> {
        self.levels
            .iter()
            .map(|l| LevelInfo {
                dofs: 3 * l.a.nrows,
                blocks: l.a.nnz(),
                masked_dofs: l.mask.iter().filter(|&&m| m).count(),
                lambda_max: l.lambda,
                prolongator_blocks: l.down.as_ref().map_or(0, |t| t.p.nnz()),
            })
            .collect()
    }

    /// Operator complexity: stored blocks of all levels over those of the finest.
    pub fn operator_complexity(&self) -> f64 {
        let total: usize = self.levels.iter().map(|l| l.a.nnz()).sum();
        total as f64 / self.levels[0].a.nnz() as f64
    }

    /// Grid complexity: unknowns of all levels over those of the finest.
    pub fn grid_complexity(&self) -> f64 {
        let total: usize = self.levels.iter().map(|l| l.a.nrows).sum();
        total as f64 / self.levels[0].a.nrows as f64
    }

    /// Whether the coarsest level has a Cholesky factor (false: a pseudo-inverse).
    pub fn coarse_is_cholesky(&self) -> bool {
        self.coarse.is_cholesky()
    }

    /// The phases of the last setup or refresh.
    pub fn setup_times(&self) -> SetupTimes {
        self.times
    }

    /// One V-cycle `z = V r` (no dot product).
    pub fn vcycle(&mut self, r: &[f64], z: &mut [f64]) {
        assert_eq!(r.len(), 3 * self.levels[0].a.nrows);
        assert_eq!(z.len(), r.len());
        let sm = self.settings.smoother;
        let (r, z) = (r.as_chunks::<3>().0, z.as_chunks_mut::<3>().0);
        if self.settings.single_precision {
            self.r32.par_iter_mut().zip(r.par_iter()).with_min_len(1024).for_each(|(d, s)| *d = Node::of(*s));
            cycle::<SingleCycle>(&mut self.levels, &mut self.coarse, &sm, &self.r32, &mut self.z32);
            z.par_iter_mut().zip(self.z32.par_iter()).with_min_len(1024).for_each(|(d, s)| *d = s.get());
        } else {
            cycle::<DoubleCycle>(&mut self.levels, &mut self.coarse, &sm, r, z);
        }
    }
}

impl Preconditioner for Amg {
    /// One V-cycle; `r . z` summed in fixed chunks (deterministic).
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        self.vcycle(r, z);
        dot_with(r, z, &mut self.partials)
    }
}

/// A level as the cycle in one precision sees it: operators and vectors.
struct LevelView<'a, N, B> {
    a: MatRef<'a, B>,
    dinv: &'a [B],
    lambda: f64,
    /// Restriction `R = P^T` and prolongation `P` to the next level.
    down: Option<(MatRef<'a, B>, MatRef<'a, B>)>,
    bufs: &'a mut Bufs<N>,
}

/// The node and block types of a V-cycle and where a level keeps its operators in them.
trait CyclePrecision {
    type N: Node;
    type B: BlockOf<Self::N>;
    fn view(l: &mut Level) -> LevelView<'_, Self::N, Self::B>;
}

/// The V-cycle in f64 on the hierarchy itself.
struct DoubleCycle;
/// The V-cycle in f32 on the rounded copy.
struct SingleCycle;

impl CyclePrecision for DoubleCycle {
    type N = [f64; 3];
    type B = Block;
    fn view(l: &mut Level) -> LevelView<'_, [f64; 3], Block> {
        let Level { a, dinv, lambda, bufs, down, .. } = l;
        LevelView {
            a: MatRef::from(&*a),
            dinv,
            lambda: *lambda,
            down: down.as_ref().map(|t| (MatRef::from(&t.r), MatRef::from(&t.p))),
            bufs,
        }
    }
}

impl CyclePrecision for SingleCycle {
    type N = [f32; 4];
    type B = Block32;
    fn view(l: &mut Level) -> LevelView<'_, [f32; 4], Block32> {
        let Level { a, lambda, single, down, .. } = l;
        let Single { a: a32, dinv, p, r, bufs } = single.as_mut().expect("the f32 copy exists with an f32 cycle");
        fn with<'a>(m: &'a BlockCsr, values: &'a [Block32]) -> MatRef<'a, Block32> {
            MatRef { row_ptr: &m.row_ptr, cols: &m.cols, values }
        }
        LevelView {
            a: with(a, a32),
            dinv,
            lambda: *lambda,
            down: down.as_ref().map(|t| (with(&t.r, &r[..]), with(&t.p, &p[..]))),
            bufs,
        }
    }
}

/// The smoother on `lev` for `A x = b`: before the coarse correction (from `x = 0`) or after
/// it (the adjoint).
fn smooth<N: Node, B: BlockOf<N>>(lev: &mut LevelView<'_, N, B>, sm: &Smoother, b: &[N], x: &mut [N], pre: bool) {
    let s = Scratch { r: &mut lev.bufs.r, d: &mut lev.bufs.d, e: &mut lev.bufs.e };
    let op = LevelOp { a: lev.a, dinv: lev.dinv };
    match *sm {
        Smoother::Jacobi { omega, sweeps } => smoother::jacobi(op, omega / lev.lambda, sweeps, b, x, pre, s),
        Smoother::Chebyshev { degree, lower, upper } => {
            let hi = upper * lev.lambda;
            smoother::chebyshev(op, (lower * hi, hi), degree, b, x, pre, s);
        }
        Smoother::SymmetricGaussSeidel { sweeps } => {
            if pre {
                x.fill(N::zero());
            }
            for _ in 0..sweeps {
                smoother::gauss_seidel(lev.a, lev.dinv, b, x, pre);
            }
        }
    }
}

/// The V-cycle on `levels` (the first is the current one) for `A x = b`.
fn cycle<P: CyclePrecision>(levels: &mut [Level], coarse: &mut CoarseSolve, sm: &Smoother, b: &[P::N], x: &mut [P::N]) {
    let (cur, rest) = levels.split_first_mut().expect("a level");
    if cur.down.is_none() {
        coarse.solve(b, x);
        return;
    }
    let mut v = P::view(cur);
    smooth(&mut v, sm, b, x, true);
    smoother::residual(v.a, b, x, &mut v.bufs.r);
    let (restrict, prolong) = v.down.expect("checked above");
    let next = P::view(&mut rest[0]).bufs;
    let (mut nb, mut nx) = (std::mem::take(&mut next.b), std::mem::take(&mut next.x));
    smoother::spmv(restrict, &v.bufs.r, &mut nb);
    cycle::<P>(rest, coarse, sm, &nb, &mut nx);
    smoother::spmv_add(prolong, &nx, x);
    let next = P::view(&mut rest[0]).bufs;
    (next.b, next.x) = (nb, nx);
    smooth(&mut v, sm, b, x, false);
}

#[cfg(test)]
mod tests;
