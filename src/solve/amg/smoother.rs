//! Smoothers of the V-cycle and the spectral bound they need, on a level matrix `A` with 3x3
//! diagonal blocks `D_i` (`D^-1` is the block-Jacobi inverse):
//!
//! - damped block Jacobi: `x <- x + (omega / lambda) D^-1 (b - A x)`;
//! - Chebyshev (first kind, Saad, *Iterative methods*, alg. 12.1) in `D^-1 A` on
//!   `[lo, hi] = [lower lambda, upper lambda]`: with `theta = (hi + lo) / 2`,
//!   `delta = (hi - lo) / 2`, `sigma = theta / delta`, `rho_0 = 1 / sigma`,
//!   `d_0 = D^-1 r / theta`, then `x += d_k`, `r -= A d_k`,
//!   `rho_{k+1} = 1 / (2 sigma - rho_k)`, `d_{k+1} = rho_{k+1} rho_k d_k + (2 rho_{k+1} / delta) D^-1 r`.
//!   One sweep is `x += p(D^-1 A) D^-1 (b - A x)` for a fixed polynomial `p`, a symmetric
//!   operator, so the same sweep before and after the coarse correction keeps the V-cycle
//!   symmetric;
//! - block Gauss-Seidel: forward `x_i <- D_i^-1 (b_i - sum_{j != i} A_ij x_j)` for
//!   `i = 0..n`, backward for `i = n..0` (the adjoint of the forward sweep).
//!
//! `lambda` estimates `lambda_max(D^-1 A)` by Lanczos: `k` steps of block-Jacobi PCG from a
//! fixed pseudo-random right-hand side give the tridiagonal
//! `T_jj = 1/alpha_j + beta_{j-1}/alpha_{j-1}`, `T_{j,j+1} = sqrt(beta_j)/alpha_j`, whose
//! largest eigenvalue approaches `lambda_max` from below (callers add a margin).

use rayon::prelude::*;

use crate::sparse::{Block, BlockCsr};

const I3: Block = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// The inverse of each diagonal block of `a` (identity for a zero or singular block).
pub(super) fn block_inverses(a: &BlockCsr, out: &mut Vec<Block>) {
    out.clear();
    out.par_extend((0..a.nrows).into_par_iter().with_min_len(NODE_TASK).map(|i| {
        let b = a.find(i, i).map_or([0.0; 9], |k| a.values[k]);
        crate::sparse::invert_block(&b).unwrap_or(I3)
    }));
}

/// The scalar a V-cycle runs in: f64, or f32 for half the memory traffic (the hierarchy is
/// always computed in f64; an f32 cycle applies a rounded copy of it).
pub(super) trait Real:
    Copy
    + Send
    + Sync
    + Default
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + 'static
{
    /// `v` rounded to this type.
    fn of(v: f64) -> Self;
    /// This value in f64.
    fn to_f64(self) -> f64;
}

impl Real for f64 {
    fn of(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    fn of(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

/// A node's three components as a cycle stores them: `[f64; 3]` in the f64 cycle, and
/// `[f32; 4]` in the f32 cycle (the fourth lane zero), so that a block product is three
/// 4-lane multiply-adds there.
pub(super) trait Node: Copy + Send + Sync + 'static {
    /// The scalar.
    type T: Real;
    /// Zero.
    fn zero() -> Self;
    /// Lane-wise `f(self, o)`.
    fn zip(self, o: Self, f: impl Fn(Self::T, Self::T) -> Self::T) -> Self;
    /// The three components in f64.
    fn get(self) -> [f64; 3];
    /// The node of three f64 components, rounded.
    fn of(v: [f64; 3]) -> Self;
}

impl<T: Real, const W: usize> Node for [T; W] {
    type T = T;
    #[inline]
    fn zero() -> Self {
        [T::default(); W]
    }
    #[inline]
    fn zip(self, o: Self, f: impl Fn(T, T) -> T) -> Self {
        std::array::from_fn(|l| f(self[l], o[l]))
    }
    #[inline]
    fn get(self) -> [f64; 3] {
        [self[0].to_f64(), self[1].to_f64(), self[2].to_f64()]
    }
    #[inline]
    fn of(v: [f64; 3]) -> Self {
        std::array::from_fn(|l| if l < 3 { T::of(v[l]) } else { T::default() })
    }
}

/// A 3x3 block as a cycle stores it, applied to its node type: row-major `[f64; 9]` in the
/// f64 cycle (the hierarchy's own blocks), and by columns padded to the node's lanes,
/// `[[f32; 4]; 3]`, in the f32 cycle.
pub(super) trait BlockOf<N: Node>: Copy + Send + Sync + 'static {
    /// `m x`.
    fn mul(&self, x: &N) -> N;
}

impl BlockOf<[f64; 3]> for Block {
    #[inline]
    fn mul(&self, x: &[f64; 3]) -> [f64; 3] {
        block_apply(self, x)
    }
}

impl<T: Real, const W: usize> BlockOf<[T; W]> for [[T; W]; 3] {
    #[inline]
    fn mul(&self, x: &[T; W]) -> [T; W] {
        std::array::from_fn(|l| self[0][l] * x[0] + self[1][l] * x[1] + self[2][l] * x[2])
    }
}

/// The block `b` (row-major) by columns padded to `W` lanes, rounded.
pub(super) fn columns<T: Real, const W: usize>(b: &Block) -> [[T; W]; 3] {
    std::array::from_fn(|c| std::array::from_fn(|r| if r < 3 { T::of(b[3 * r + c]) } else { T::default() }))
}

/// A block matrix's pattern with values of block type `B` (the pattern of a [`BlockCsr`],
/// shared by its f32 copy).
pub(super) struct MatRef<'a, B> {
    /// Row starts, `nrows + 1`.
    pub row_ptr: &'a [u32],
    /// Block columns.
    pub cols: &'a [u32],
    /// Blocks.
    pub values: &'a [B],
}

impl<B> Clone for MatRef<'_, B> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<B> Copy for MatRef<'_, B> {}

impl<'a> From<&'a BlockCsr> for MatRef<'a, Block> {
    fn from(a: &'a BlockCsr) -> Self {
        Self { row_ptr: &a.row_ptr, cols: &a.cols, values: &a.values }
    }
}

impl<B> MatRef<'_, B> {
    fn nrows(&self) -> usize {
        self.row_ptr.len() - 1
    }

    /// `(A x)_i`.
    #[inline]
    fn row_times<N: Node>(&self, i: usize, x: &[N]) -> N
    where
        B: BlockOf<N>,
    {
        let (s, e) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
        let mut acc = N::zero();
        for (b, &j) in self.values[s..e].iter().zip(&self.cols[s..e]) {
            acc = acc.zip(b.mul(&x[j as usize]), |a, b| a + b);
        }
        acc
    }
}

/// `z_i = m r_i` (row-major).
#[inline]
fn block_apply(m: &Block, r: &[f64]) -> [f64; 3] {
    [
        m[0] * r[0] + m[1] * r[1] + m[2] * r[2],
        m[3] * r[0] + m[4] * r[1] + m[5] * r[2],
        m[6] * r[0] + m[7] * r[1] + m[8] * r[2],
    ]
}

/// Nodes per parallel task of a pass over the nodes alone.
const NODE_TASK: usize = 1024;

/// Entries per parallel task of the spectral estimate's vector updates.
const VECTOR_TASK: usize = 4096;

/// `f(i, y_i)` for each node of `y`, in parallel.
fn nodes_apply<N: Node>(y: &mut [N], f: impl Fn(usize, &mut N) + Sync) {
    y.par_iter_mut().enumerate().with_min_len(NODE_TASK).for_each(|(i, yi)| f(i, yi));
}

/// `z = s D^-1 r`.
pub(super) fn scaled_dinv<N: Node, B: BlockOf<N>>(dinv: &[B], s: N::T, r: &[N], z: &mut [N]) {
    nodes_apply(z, |i, z| *z = dinv[i].mul(&r[i]).zip(N::zero(), |v, _| s * v));
}

/// `f(i, (A x)_i, y_i)` for each block row `i`, rows in parallel in tasks of about 2048 stored
/// blocks (coarse levels have few, long rows: a fixed number of rows per task would leave
/// them serial).
fn rows_apply<N: Node, B: BlockOf<N>>(a: MatRef<'_, B>, x: &[N], y: &mut [N], f: impl Fn(usize, N, &mut N) + Sync) {
    let rows = task_rows(a);
    y.par_chunks_mut(rows).enumerate().for_each(|(c, chunk)| {
        for (k, yi) in chunk.iter_mut().enumerate() {
            let i = c * rows + k;
            f(i, a.row_times(i, x), yi);
        }
    });
}

/// Rows per parallel task of a pass over the rows of `a`: about 2048 stored blocks.
fn task_rows<B>(a: MatRef<'_, B>) -> usize {
    (2048 * a.nrows() / a.values.len().max(1)).max(1)
}

/// `y = A x`.
pub(super) fn spmv<N: Node, B: BlockOf<N>>(a: MatRef<'_, B>, x: &[N], y: &mut [N]) {
    rows_apply(a, x, y, |_, ax, y| *y = ax);
}

/// `y += A x`.
pub(super) fn spmv_add<N: Node, B: BlockOf<N>>(a: MatRef<'_, B>, x: &[N], y: &mut [N]) {
    rows_apply(a, x, y, |_, ax, y| *y = y.zip(ax, |a, b| a + b));
}

/// `r = b - A x`.
pub(super) fn residual<N: Node, B: BlockOf<N>>(a: MatRef<'_, B>, b: &[N], x: &[N], r: &mut [N]) {
    rows_apply(a, x, r, |i, ax, r| *r = b[i].zip(ax, |b, a| b - a));
}

/// The f64 `y = A x` on flat vectors (the setup's spectral estimate).
fn spmv_flat(a: &BlockCsr, x: &[f64], y: &mut [f64]) {
    spmv(MatRef::from(a), x.as_chunks::<3>().0, y.as_chunks_mut::<3>().0);
}

/// Largest eigenvalue of `D^-1 A` (on the DOFs outside `mask`), by `steps` Lanczos steps.
pub(super) fn lambda_max(a: &BlockCsr, dinv: &[Block], mask: &[bool], steps: usize) -> f64 {
    let n = 3 * a.nrows;
    let mut rng = crate::mesh::generate::SplitMix64(0x5eed);
    let mut r: Vec<f64> = (0..n).map(|d| if mask[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect();
    let mut z = vec![0.0; n];
    let mut q = vec![0.0; n];
    scaled_dinv(dinv, 1.0, r.as_chunks::<3>().0, z.as_chunks_mut::<3>().0);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    if !(rz > 0.0) {
        return 1.0;
    }
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    for _ in 0..steps.max(1) {
        spmv_flat(a, &p, &mut q);
        let pq = dot(&p, &q);
        if !(pq > 0.0) {
            break;
        }
        let alpha = rz / pq;
        alphas.push(alpha);
        r.par_chunks_mut(VECTOR_TASK).zip(q.par_chunks(VECTOR_TASK)).for_each(|(r, q)| {
            for (ri, qi) in r.iter_mut().zip(q) {
                *ri -= alpha * qi;
            }
        });
        scaled_dinv(dinv, 1.0, r.as_chunks::<3>().0, z.as_chunks_mut::<3>().0);
        let rz_new = dot(&r, &z);
        // Converged (an invariant subspace): the Ritz values are exact.
        if !(rz_new > 1e-30 * rz) {
            break;
        }
        let beta = rz_new / rz;
        betas.push(beta);
        p.par_chunks_mut(VECTOR_TASK).zip(z.par_chunks(VECTOR_TASK)).for_each(|(p, z)| {
            for (pi, zi) in p.iter_mut().zip(z) {
                *pi = zi + beta * *pi;
            }
        });
        rz = rz_new;
    }
    let k = alphas.len();
    if k == 0 {
        return 1.0;
    }
    let mut t = nalgebra::DMatrix::<f64>::zeros(k, k);
    for j in 0..k {
        t[(j, j)] = 1.0 / alphas[j] + if j > 0 { betas[j - 1] / alphas[j - 1] } else { 0.0 };
        if j + 1 < k {
            let off = betas[j].sqrt() / alphas[j];
            t[(j, j + 1)] = off;
            t[(j + 1, j)] = off;
        }
    }
    nalgebra::SymmetricEigen::new(t).eigenvalues.iter().copied().fold(0.0, f64::max)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    crate::solve::dot(a, b)
}

/// A level's matrix and its block-Jacobi inverse.
pub(super) struct LevelOp<'a, B> {
    /// The level matrix.
    pub a: MatRef<'a, B>,
    /// Its diagonal blocks' inverses.
    pub dinv: &'a [B],
}

impl<B> Clone for LevelOp<'_, B> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<B> Copy for LevelOp<'_, B> {}

/// Scratch of the polynomial smoothers.
pub(super) struct Scratch<'a, N> {
    /// Residual.
    pub r: &'a mut [N],
    /// Update (Chebyshev).
    pub d: &'a mut [N],
    /// The next update (Chebyshev of degree 2 or more).
    pub e: &'a mut [N],
}

/// `sweeps` damped block-Jacobi sweeps `x += w D^-1 (b - A x)`; `zero` says `x` is zero on
/// entry (the first sweep then needs no product).
pub(super) fn jacobi<N: Node, B: BlockOf<N>>(
    op: LevelOp<'_, B>,
    w: f64,
    sweeps: usize,
    b: &[N],
    x: &mut [N],
    zero: bool,
    s: Scratch<'_, N>,
) {
    let LevelOp { a, dinv } = op;
    let w = N::T::of(w);
    for k in 0..sweeps {
        if k == 0 && zero {
            scaled_dinv(dinv, w, b, x);
            continue;
        }
        residual(a, b, x, s.r);
        let r = &*s.r;
        nodes_apply(x, |i, x| *x = x.zip(dinv[i].mul(&r[i]), |x, v| x + w * v));
    }
}

/// One Chebyshev sweep of `degree` on `[lo, hi]` (see the module doc), in as few passes as
/// the recurrence allows: a product with `A` and the updates that follow it are one pass over
/// the rows (`r -= A d`, the next update `e` from `r`, `x += e`), with the updates double
/// buffered (`d`, `e`) since the product reads `d` on every row. A degree-2 sweep is one pass
/// over the nodes and one over the rows from `x = 0`, two passes over the rows otherwise.
pub(super) fn chebyshev<N: Node, B: BlockOf<N>>(
    op: LevelOp<'_, B>,
    (lo, hi): (f64, f64),
    degree: usize,
    b: &[N],
    x: &mut [N],
    zero: bool,
    s: Scratch<'_, N>,
) {
    let LevelOp { a, dinv } = op;
    let (first, next) = chebyshev_coefficients((lo, hi), degree);
    let first = N::T::of(first);
    let Scratch { r, mut d, mut e } = s;
    let add = |u: N, v: N| u.zip(v, |u, v| u + v);
    // d = first D^-1 r with r = b - A x; x += d now from x = 0, else with the next pass.
    if zero {
        x.par_iter_mut().zip(d.par_iter_mut()).enumerate().with_min_len(NODE_TASK).for_each(|(i, (x, d))| {
            *d = dinv[i].mul(&b[i]).zip(N::zero(), |v, _| first * v);
            *x = *d;
        });
    } else {
        let rows = task_rows(a);
        let xr = &*x;
        r.par_chunks_mut(rows).zip(d.par_chunks_mut(rows)).enumerate().for_each(|(c, (r, d))| {
            for (k, (r, d)) in r.iter_mut().zip(d).enumerate() {
                let i = c * rows + k;
                *r = b[i].zip(a.row_times(i, xr), |b, a| b - a);
                *d = dinv[i].mul(r).zip(N::zero(), |v, _| first * v);
            }
        });
    }
    let mut pending = !zero;
    let rows = task_rows(a);
    for (k, (c1, c2)) in next.enumerate() {
        let (c1, c2) = (N::T::of(c1), N::T::of(c2));
        // The first pass from x = 0 has r = b: it reads b instead of a copy.
        let from_b = k == 0 && zero;
        let dr = &*d;
        r.par_chunks_mut(rows).zip(e.par_chunks_mut(rows)).zip(x.par_chunks_mut(rows)).enumerate().for_each(
            |(c, ((r, e), x))| {
                for (k, ((r, e), x)) in r.iter_mut().zip(e).zip(x).enumerate() {
                    let i = c * rows + k;
                    let ri = if from_b { b[i] } else { *r };
                    *r = ri.zip(a.row_times(i, dr), |r, a| r - a);
                    *e = dr[i].zip(dinv[i].mul(r), |d, v| c1 * d + c2 * v);
                    *x = add(*x, if pending { add(dr[i], *e) } else { *e });
                }
            },
        );
        pending = false;
        std::mem::swap(&mut d, &mut e);
    }
    if pending {
        let d = &*d;
        nodes_apply(x, |i, x| *x = add(*x, d[i]));
    }
}

/// The coefficients of a Chebyshev sweep of `degree` on `[lo, hi]` (see the module doc): the
/// first update's scale `1 / theta` (`d_0 = D^-1 r / theta`) and, for each later update `k`,
/// `(rho_k rho_(k-1), 2 rho_k / delta)` (`d_k = c1 d_(k-1) + c2 D^-1 r`). The CPU sweep and
/// the GPU's (`shaders/multigrid.wgsl`) both take them from here.
pub(super) fn chebyshev_coefficients((lo, hi): (f64, f64), degree: usize) -> (f64, impl Iterator<Item = (f64, f64)>) {
    let (theta, delta) = ((hi + lo) / 2.0, (hi - lo) / 2.0);
    let sigma = theta / delta;
    let mut rho = 1.0 / sigma;
    // An iterator, not a list: the cycle asks for them at every sweep.
    let next = (1..degree.max(1)).map(move |_| {
        let rho_new = 1.0 / (2.0 * sigma - rho);
        let c = (rho_new * rho, 2.0 * rho_new / delta);
        rho = rho_new;
        c
    });
    (1.0 / theta, next)
}

/// One block Gauss-Seidel sweep, forward (`i = 0..n`) or backward (the adjoint).
pub(super) fn gauss_seidel<N: Node, B: BlockOf<N>>(a: MatRef<'_, B>, dinv: &[B], b: &[N], x: &mut [N], forward: bool) {
    let n = a.nrows();
    let mut row = |i: usize| {
        let (s, e) = (a.row_ptr[i] as usize, a.row_ptr[i + 1] as usize);
        let mut acc = b[i];
        for k in s..e {
            let j = a.cols[k] as usize;
            if j == i {
                continue;
            }
            acc = acc.zip(a.values[k].mul(&x[j]), |a, v| a - v);
        }
        x[i] = dinv[i].mul(&acc);
    };
    if forward {
        (0..n).for_each(&mut row);
    } else {
        (0..n).rev().for_each(&mut row);
    }
}
