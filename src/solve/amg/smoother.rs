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
    out.extend((0..a.nrows).map(|i| {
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

/// A block matrix's pattern with values of type `T` (the pattern of a [`BlockCsr`], shared
/// by its f32 copy).
#[derive(Clone, Copy)]
pub(super) struct MatRef<'a, T> {
    /// Row starts, `nrows + 1`.
    pub row_ptr: &'a [u32],
    /// Block columns.
    pub cols: &'a [u32],
    /// Blocks, row-major.
    pub values: &'a [[T; 9]],
}

impl<'a> From<&'a BlockCsr> for MatRef<'a, f64> {
    fn from(a: &'a BlockCsr) -> Self {
        Self { row_ptr: &a.row_ptr, cols: &a.cols, values: &a.values }
    }
}

impl<T: Real> MatRef<'_, T> {
    fn nrows(&self) -> usize {
        self.row_ptr.len() - 1
    }

    /// `(A x)_i`.
    #[inline]
    fn row_times(&self, i: usize, x: &[T]) -> [T; 3] {
        let (s, e) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
        let mut acc = [T::default(); 3];
        for k in s..e {
            let j = self.cols[k] as usize;
            let v = block_apply(&self.values[k], &x[3 * j..3 * j + 3]);
            for c in 0..3 {
                acc[c] += v[c];
            }
        }
        acc
    }
}

/// `z_i = m r_i`.
#[inline]
fn block_apply<T: Real>(m: &[T; 9], r: &[T]) -> [T; 3] {
    [
        m[0] * r[0] + m[1] * r[1] + m[2] * r[2],
        m[3] * r[0] + m[4] * r[1] + m[5] * r[2],
        m[6] * r[0] + m[7] * r[1] + m[8] * r[2],
    ]
}

/// `z = s D^-1 r`.
pub(super) fn scaled_dinv<T: Real>(dinv: &[[T; 9]], s: T, r: &[T], z: &mut [T]) {
    z.par_chunks_mut(3).zip(r.par_chunks(3)).zip(dinv.par_iter()).with_min_len(512).for_each(|((z, r), m)| {
        let v = block_apply(m, r);
        for k in 0..3 {
            z[k] = s * v[k];
        }
    });
}

/// `f(i, (A x)_i, y_i)` for each block row `i`, rows in parallel in tasks of about 2048 stored
/// blocks (coarse levels have few, long rows: a fixed number of rows per task would leave
/// them serial).
pub(super) fn rows_apply<T: Real>(a: MatRef<'_, T>, x: &[T], y: &mut [T], f: impl Fn(usize, [T; 3], &mut [T]) + Sync) {
    let rows = (2048 * a.nrows() / a.values.len().max(1)).max(1);
    y.par_chunks_mut(3 * rows).enumerate().for_each(|(c, chunk)| {
        for (k, yi) in chunk.chunks_exact_mut(3).enumerate() {
            let i = c * rows + k;
            f(i, a.row_times(i, x), yi);
        }
    });
}

/// `y = A x`.
pub(super) fn spmv<T: Real>(a: MatRef<'_, T>, x: &[T], y: &mut [T]) {
    rows_apply(a, x, y, |_, ax, y| y.copy_from_slice(&ax));
}

/// `y += A x`.
pub(super) fn spmv_add<T: Real>(a: MatRef<'_, T>, x: &[T], y: &mut [T]) {
    rows_apply(a, x, y, |_, ax, y| {
        for k in 0..3 {
            y[k] += ax[k];
        }
    });
}

/// `r = b - A x`.
pub(super) fn residual<T: Real>(a: MatRef<'_, T>, b: &[T], x: &[T], r: &mut [T]) {
    rows_apply(a, x, r, |i, ax, r| {
        for k in 0..3 {
            r[k] = b[3 * i + k] - ax[k];
        }
    });
}

/// Largest eigenvalue of `D^-1 A` (on the DOFs outside `mask`), by `steps` Lanczos steps.
pub(super) fn lambda_max(a: &BlockCsr, dinv: &[Block], mask: &[bool], steps: usize) -> f64 {
    let n = 3 * a.nrows;
    let mut rng = crate::mesh::generate::SplitMix64(0x5eed);
    let mut r: Vec<f64> = (0..n).map(|d| if mask[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect();
    let mut z = vec![0.0; n];
    let mut q = vec![0.0; n];
    scaled_dinv(dinv, 1.0, &r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    if !(rz > 0.0) {
        return 1.0;
    }
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    for _ in 0..steps.max(1) {
        spmv(MatRef::from(a), &p, &mut q);
        let pq = dot(&p, &q);
        if !(pq > 0.0) {
            break;
        }
        let alpha = rz / pq;
        alphas.push(alpha);
        for (ri, qi) in r.iter_mut().zip(&q) {
            *ri -= alpha * qi;
        }
        scaled_dinv(dinv, 1.0, &r, &mut z);
        let rz_new = dot(&r, &z);
        // Converged (an invariant subspace): the Ritz values are exact.
        if !(rz_new > 1e-30 * rz) {
            break;
        }
        let beta = rz_new / rz;
        betas.push(beta);
        for (pi, zi) in p.iter_mut().zip(&z) {
            *pi = zi + beta * *pi;
        }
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
#[derive(Clone, Copy)]
pub(super) struct LevelOp<'a, T> {
    /// The level matrix.
    pub a: MatRef<'a, T>,
    /// Its diagonal blocks' inverses.
    pub dinv: &'a [[T; 9]],
}

/// Scratch of the polynomial smoothers.
pub(super) struct Scratch<'a, T> {
    /// Residual.
    pub r: &'a mut [T],
    /// Update (Chebyshev).
    pub d: &'a mut [T],
}

/// `sweeps` damped block-Jacobi sweeps `x += w D^-1 (b - A x)`; `zero` says `x` is zero on
/// entry (the first sweep then needs no product).
pub(super) fn jacobi<T: Real>(
    op: LevelOp<'_, T>,
    w: f64,
    sweeps: usize,
    b: &[T],
    x: &mut [T],
    zero: bool,
    s: Scratch<'_, T>,
) {
    let LevelOp { a, dinv } = op;
    let w = T::of(w);
    for k in 0..sweeps {
        if k == 0 && zero {
            scaled_dinv(dinv, w, b, x);
            continue;
        }
        residual(a, b, x, s.r);
        x.par_chunks_mut(3).zip(s.r.par_chunks(3)).zip(dinv.par_iter()).with_min_len(512).for_each(|((x, r), m)| {
            let v = block_apply(m, r);
            for k in 0..3 {
                x[k] += w * v[k];
            }
        });
    }
}

/// One Chebyshev sweep of `degree` on `[lo, hi]` (see the module doc).
pub(super) fn chebyshev<T: Real>(
    op: LevelOp<'_, T>,
    (lo, hi): (f64, f64),
    degree: usize,
    b: &[T],
    x: &mut [T],
    zero: bool,
    s: Scratch<'_, T>,
) {
    let LevelOp { a, dinv } = op;
    let (first, next) = chebyshev_coefficients((lo, hi), degree);
    let Scratch { r, d } = s;
    if zero {
        r.copy_from_slice(b);
    } else {
        residual(a, b, x, r);
    }
    scaled_dinv(dinv, T::of(first), r, d);
    for k in 0..degree.max(1) {
        x.par_iter_mut().zip(d.par_iter()).with_min_len(4096).for_each(|(x, d)| *x += *d);
        if k + 1 == degree.max(1) {
            break;
        }
        // r -= A d
        rows_apply(a, d, r, |_, ad, ri| {
            for c in 0..3 {
                ri[c] -= ad[c];
            }
        });
        let (c1, c2) = (T::of(next[k].0), T::of(next[k].1));
        d.par_chunks_mut(3).zip(r.par_chunks(3)).zip(dinv.par_iter()).with_min_len(512).for_each(|((d, r), m)| {
            let v = block_apply(m, r);
            for c in 0..3 {
                d[c] = c1 * d[c] + c2 * v[c];
            }
        });
    }
}

/// The coefficients of a Chebyshev sweep of `degree` on `[lo, hi]` (see the module doc): the
/// first update's scale `1 / theta` (`d_0 = D^-1 r / theta`) and, for each later update `k`,
/// `(rho_k rho_(k-1), 2 rho_k / delta)` (`d_k = c1 d_(k-1) + c2 D^-1 r`). The CPU sweep and
/// the GPU's (`shaders/multigrid.wgsl`) both take them from here.
pub(super) fn chebyshev_coefficients((lo, hi): (f64, f64), degree: usize) -> (f64, Vec<(f64, f64)>) {
    let (theta, delta) = ((hi + lo) / 2.0, (hi - lo) / 2.0);
    let sigma = theta / delta;
    let mut rho = 1.0 / sigma;
    let next = (1..degree.max(1))
        .map(|_| {
            let rho_new = 1.0 / (2.0 * sigma - rho);
            let c = (rho_new * rho, 2.0 * rho_new / delta);
            rho = rho_new;
            c
        })
        .collect();
    (1.0 / theta, next)
}

/// One block Gauss-Seidel sweep, forward (`i = 0..n`) or backward (the adjoint).
pub(super) fn gauss_seidel<T: Real>(a: MatRef<'_, T>, dinv: &[[T; 9]], b: &[T], x: &mut [T], forward: bool) {
    let n = a.nrows();
    let mut row = |i: usize| {
        let (s, e) = (a.row_ptr[i] as usize, a.row_ptr[i + 1] as usize);
        let mut acc = [b[3 * i], b[3 * i + 1], b[3 * i + 2]];
        for k in s..e {
            let j = a.cols[k] as usize;
            if j == i {
                continue;
            }
            let m = &a.values[k];
            let v = block_apply(m, &x[3 * j..3 * j + 3]);
            for c in 0..3 {
                acc[c] -= v[c];
            }
        }
        let v = block_apply(&dinv[i], &acc);
        x[3 * i..3 * i + 3].copy_from_slice(&v);
    };
    if forward {
        (0..n).for_each(&mut row);
    } else {
        (0..n).rev().for_each(&mut row);
    }
}
