//! The coarsest level's solve: the dense Cholesky factor `A_c = L L^T` (nalgebra) of the small
//! coarse operator, applied as `x = L^-T L^-1 b`. Should rounding leave the operator not
//! numerically positive definite, the symmetric eigen-decomposition `A_c = V diag(mu) V^T`
//! gives the pseudo-inverse `V diag(1/mu, mu > eps mu_max) V^T` instead (still symmetric and
//! positive semi-definite, so PCG stays valid).

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use rayon::prelude::*;

use super::smoother::Node;
use crate::sparse::BlockCsr;

/// A factored coarse operator with its solve buffer.
#[derive(Clone, Debug)]
pub(super) enum CoarseSolve {
    /// `L L^T`.
    Cholesky(Cholesky<f64, Dyn>, DVector<f64>),
    /// Pseudo-inverse, dense (with its product's buffer).
    PseudoInverse(DMatrix<f64>, DVector<f64>, DVector<f64>),
}

impl CoarseSolve {
    /// Factors `a` (dense, `3 nrows` unknowns).
    pub(super) fn new(a: &BlockCsr) -> Self {
        let n = 3 * a.nrows;
        let mut m = DMatrix::<f64>::zeros(n, n);
        for i in 0..a.nrows {
            for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
                let j = a.cols[k] as usize;
                for r in 0..3 {
                    for c in 0..3 {
                        m[(3 * i + r, 3 * j + c)] = a.values[k][3 * r + c];
                    }
                }
            }
        }
        // Exact symmetry (the Galerkin product is symmetric up to rounding).
        let m = (&m + m.transpose()) * 0.5;
        let buf = DVector::zeros(n);
        match Cholesky::new(m.clone()) {
            Some(l) => CoarseSolve::Cholesky(l, buf),
            None => {
                let e = nalgebra::SymmetricEigen::new(m);
                let mu_max = e.eigenvalues.iter().copied().fold(0.0, f64::max);
                let inv = e.eigenvalues.map(|mu| if mu > 1e-12 * mu_max { 1.0 / mu } else { 0.0 });
                let pinv = &e.eigenvectors * DMatrix::from_diagonal(&inv) * e.eigenvectors.transpose();
                CoarseSolve::PseudoInverse(pinv, buf.clone(), buf)
            }
        }
    }

    /// Whether the Cholesky factor exists (false: the pseudo-inverse is used).
    pub(super) fn is_cholesky(&self) -> bool {
        matches!(self, CoarseSolve::Cholesky(..))
    }

    /// The inverse (or the pseudo-inverse), dense and row-major, with its order.
    pub(super) fn dense_inverse(&self) -> (usize, Vec<f64>) {
        match self {
            CoarseSolve::Cholesky(l, buf) => {
                // Column k solves A x = e_k (in parallel: 23 ms serial at 396 unknowns, the
                // blunt dissection's coarsest level); the inverse is symmetric, so the columns
                // are its rows.
                let n = buf.len();
                let cols: Vec<DVector<f64>> = (0..n)
                    .into_par_iter()
                    .map(|k| {
                        let mut e = DVector::zeros(n);
                        e[k] = 1.0;
                        l.solve_mut(&mut e);
                        e
                    })
                    .collect();
                (n, cols.iter().flat_map(|c| c.iter().copied()).collect())
            }
            CoarseSolve::PseudoInverse(p, ..) => {
                let n = p.nrows();
                (n, (0..n * n).map(|k| p[(k / n, k % n)]).collect())
            }
        }
    }

    /// `x = A_c^-1 b`, in f64 whatever the cycle's scalar.
    pub(super) fn solve<N: Node>(&mut self, b: &[N], x: &mut [N]) {
        let fill = |buf: &mut DVector<f64>| {
            for (d, s) in buf.as_mut_slice().chunks_exact_mut(3).zip(b) {
                d.copy_from_slice(&s.get());
            }
        };
        let out = match self {
            CoarseSolve::Cholesky(l, buf) => {
                fill(buf);
                l.solve_mut(buf);
                buf
            }
            CoarseSolve::PseudoInverse(p, buf, y) => {
                fill(buf);
                y.gemv(1.0, p, buf, 0.0);
                y
            }
        };
        for (d, s) in x.iter_mut().zip(out.as_slice().chunks_exact(3)) {
            *d = N::of([s[0], s[1], s[2]]);
        }
    }
}
