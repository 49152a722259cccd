//! Preconditioned conjugate gradients.

use serde::Serialize;

use super::vec::{cg_update, dot_with, xpby};
use super::{LinearOperator, Preconditioner};

/// Stopping rule: `|b - A x| <= max(rel_tol |b|, abs_floor)` (the floor is an argument of
/// [`pcg`]), or `max_iter` iterations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgSettings {
    /// Relative residual tolerance.
    pub rel_tol: f64,
    /// Iteration cap.
    pub max_iter: usize,
}

/// What a solve did. Unconverged solves are not errors: the caller reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CgStats {
    /// Iterations run.
    pub iterations: usize,
    /// Final `|b - A x| / |b|`, recomputed from `x` at the end of the solve (0 when `b = 0`),
    /// on both backends.
    pub rel_residual: f64,
    /// Residual at the start, relative to `|b|` (shows what a warm start saved).
    pub initial_rel_residual: f64,
    /// Whether the tolerance was met (or the residual fell below the absolute floor, when the
    /// right-hand side itself is at rounding level, as for a scene at rest).
    pub converged: bool,
    /// Converged by the absolute floor alone: the relative residual is above the tolerance
    /// (the floor stopped the solve; reported so that it never passes unseen).
    pub floor_limited: bool,
    /// Restarts from the true residual after the recursive one had drifted below the target
    /// without it.
    pub restarts: usize,
    /// The operator was found not positive definite (`p . A p <= 0`) or a value was not finite;
    /// the iterate before it is returned.
    pub breakdown: bool,
}

/// Vectors PCG reuses from solve to solve.
#[derive(Clone, Debug, Default)]
pub struct CgWorkspace {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    partials: Vec<f64>,
}

impl CgWorkspace {
    fn resize(&mut self, n: usize) {
        for v in [&mut self.r, &mut self.z, &mut self.p, &mut self.q] {
            v.resize(n, 0.0);
        }
    }
}

/// Solves `A x = b` by PCG from the initial guess in `x` (a warm start, or zeros; zeros where
/// the guess is further from the solution in the energy norm), until
/// `|r| <= max(rel_tol |b|, abs_floor)`. The floor keeps CG from polishing rounding noise
/// when `b` is itself at rounding level; callers set it far below any error that matters.
///
/// Each iteration: `q = A p`, `alpha = (r.z)/(p.q)`, `x += alpha p`, `r -= alpha q`,
/// `z = M^-1 r`, `beta = (r.z)_new/(r.z)`, `p = z + beta p`. The loop checks the recursively
/// updated residual every iteration (its norm comes fused with the update, at no extra pass);
/// at the end the true residual `b - A x` is recomputed (one more product), reported, and
/// decides `converged`; if it is above the target while the recursive one was below, CG
/// restarts from it. `r . z` comes from the preconditioner ([`Preconditioner::apply`]).
pub fn pcg(
    a: &impl LinearOperator,
    pre: &mut impl Preconditioner,
    b: &[f64],
    x: &mut [f64],
    settings: CgSettings,
    abs_floor: f64,
    ws: &mut CgWorkspace,
) -> CgStats {
    let n = a.dim();
    assert_eq!(b.len(), n);
    assert_eq!(x.len(), n);
    ws.resize(n);
    let CgWorkspace { r, z, p, q, partials } = ws;
    let bnorm = dot_with(b, b, partials).sqrt();
    if bnorm == 0.0 {
        x.fill(0.0);
        return CgStats { converged: true, ..Default::default() };
    }
    if !bnorm.is_finite() {
        return CgStats { rel_residual: f64::NAN, breakdown: true, ..Default::default() };
    }
    a.apply(x, r);
    for (ri, bi) in r.iter_mut().zip(b) {
        *ri = bi - *ri;
    }
    // A start further from the solution than zero in the energy norm CG minimises
    // (`phi(x) = x.A x / 2 - b.x = -x.(b + r) / 2 > phi(0) = 0`, two dot products) is dropped
    // for zero: a warm start never makes a capped solve worse than a cold one.
    let phi = -0.5 * (dot_with(x, b, partials) + dot_with(x, r, partials));
    if phi > 0.0 {
        x.fill(0.0);
        r.copy_from_slice(b);
    }
    let mut rr = dot_with(r, r, partials);
    let initial = rr.sqrt() / bnorm;
    let target = (settings.rel_tol * bnorm).max(abs_floor);
    let mut stats = CgStats { initial_rel_residual: initial, ..Default::default() };
    if !initial.is_finite() {
        stats.rel_residual = initial;
        stats.breakdown = true;
        return stats;
    }
    let mut restarts = 0;
    while rr.sqrt() > target {
        let mut rz = pre.apply(r, z);
        p.copy_from_slice(z);
        while rr.sqrt() > target && stats.iterations < settings.max_iter {
            a.apply(p, q);
            let pq = dot_with(p, q, partials);
            if !(pq > 0.0) || !pq.is_finite() {
                stats.breakdown = true;
                break;
            }
            let alpha = rz / pq;
            rr = cg_update(alpha, p, q, x, r, partials);
            stats.iterations += 1;
            if !rr.is_finite() {
                stats.breakdown = true;
                break;
            }
            if rr.sqrt() <= target || stats.iterations >= settings.max_iter {
                break; // no preconditioner application for a direction that is not taken
            }
            let rz_new = pre.apply(r, z);
            if !rz_new.is_finite() {
                stats.breakdown = true;
                break;
            }
            xpby(z, rz_new / rz, p);
            rz = rz_new;
        }
        // The true residual, recomputed: what is reported and what decides convergence. Where
        // the recursive one drifted below the target without it, CG restarts from the true
        // residual (residual replacement), at most `MAX_RESTARTS` times.
        a.apply(x, q);
        for ((ri, bi), qi) in r.iter_mut().zip(b).zip(q.iter()) {
            *ri = bi - qi;
        }
        rr = dot_with(r, r, partials);
        let done = rr.sqrt() <= target || stats.breakdown || stats.iterations >= settings.max_iter;
        if done || restarts == MAX_RESTARTS || !rr.is_finite() {
            break;
        }
        restarts += 1;
        stats.restarts = restarts;
    }
    stats.rel_residual = rr.sqrt() / bnorm;
    stats.converged = rr.sqrt() <= target;
    stats.floor_limited = stats.converged && stats.rel_residual > settings.rel_tol;
    stats
}

/// Restarts from the true residual a solve may make (see [`pcg`]).
const MAX_RESTARTS: usize = 3;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{BlockDiagonal, PreconditionerKind};

    /// A Laplacian-like SPD block matrix on a mesh pattern.
    fn spd_on_cube() -> crate::sparse::BlockCsr {
        crate::sparse::on_cube_pattern(6, |_, i, j, deg| {
            if i == j {
                [deg + 1.0 + i as f64 * 0.01, 0.3, 0.0, 0.3, deg + 1.0, 0.1, 0.0, 0.1, deg + 2.0]
            } else {
                [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]
            }
        })
        .0
    }

    /// [`spd_on_cube`], a known solution and its right-hand side.
    fn problem() -> (crate::sparse::BlockCsr, Vec<f64>, Vec<f64>) {
        let a = spd_on_cube();
        let n = 3 * a.nrows;
        let x_true: Vec<f64> = (0..n).map(|i| ((i * 7) % 13) as f64 - 6.0).collect();
        let mut b = vec![0.0; n];
        a.spmv(&x_true, &mut b);
        (a, x_true, b)
    }

    #[test]
    fn converges_with_each_preconditioner_and_reports_residual() {
        let (a, x_true, b) = problem();
        let n = 3 * a.nrows;
        for kind in [PreconditionerKind::None, PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi] {
            let mut pre = BlockDiagonal::default();
            pre.update(kind, a.diagonal_blocks().into_iter(), None);
            let mut x = vec![0.0; n];
            let mut ws = CgWorkspace::default();
            let st = pcg(&a, &mut pre, &b, &mut x, CgSettings { rel_tol: 1e-10, max_iter: 500 }, 0.0, &mut ws);
            assert!(st.converged, "{kind:?} {st:?}");
            let mut r = vec![0.0; n];
            a.spmv(&x, &mut r);
            let res: f64 = r.iter().zip(&b).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
            assert!(res <= 2e-10 * crate::solve::norm(&b), "{kind:?} true residual {res}");
            // The reported residual is the recomputed one.
            let reported = st.rel_residual * crate::solve::norm(&b);
            assert!((reported - res).abs() <= 1e-6 * res, "{kind:?}: reported {reported:e}, true {res:e}");
            let err = x.iter().zip(&x_true).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-7, "{kind:?} error {err}");
        }
        // A cap below what is needed is reported, not hidden.
        let mut pre = BlockDiagonal::default();
        pre.update(PreconditionerKind::None, a.diagonal_blocks().into_iter(), None);
        let mut x = vec![0.0; n];
        let st =
            pcg(&a, &mut pre, &b, &mut x, CgSettings { rel_tol: 1e-12, max_iter: 3 }, 0.0, &mut CgWorkspace::default());
        assert!(!st.converged && st.iterations == 3 && st.rel_residual > 1e-12);
    }

    #[test]
    fn a_start_worse_than_zero_is_dropped_for_zero() {
        let (a, x_true, b) = problem();
        let n = 3 * a.nrows;
        let mut pre = BlockDiagonal::default();
        pre.update(PreconditionerKind::BlockJacobi, a.diagonal_blocks().into_iter(), None);
        // Energy error |x - x*|_A.
        let energy = |x: &[f64]| {
            let e: Vec<f64> = x.iter().zip(&x_true).map(|(p, q)| p - q).collect();
            let mut ae = vec![0.0; n];
            a.spmv(&e, &mut ae);
            crate::solve::dot(&e, &ae).sqrt()
        };
        let zero = energy(&vec![0.0; n]);
        let no_iteration = CgSettings { rel_tol: 1e-12, max_iter: 0 };
        // -x* (three times as far as zero) and 2.5 x* (1.5 times): dropped; 1.5 x* and a
        // wobble about x*: kept.
        let wobble: Vec<f64> = x_true.iter().enumerate().map(|(i, x)| x + ((i * 31) % 17) as f64 / 8.0 - 1.0).collect();
        for (scale, kept) in [(-1.0, false), (2.5, false), (1.5, true), (f64::NAN, true)] {
            let start: Vec<f64> =
                if scale.is_nan() { wobble.clone() } else { x_true.iter().map(|x| scale * x).collect() };
            let mut x = start.clone();
            let st = pcg(&a, &mut pre, &b, &mut x, no_iteration, 0.0, &mut CgWorkspace::default());
            assert_eq!(x == start, kept, "scale {scale}: start {} kept", if kept { "not" } else { "" });
            assert!(energy(&x) <= zero * (1.0 + 1e-12), "scale {scale}: {:e} against zero's {zero:e}", energy(&x));
            if !kept {
                assert!((st.initial_rel_residual - 1.0).abs() < 1e-12, "from zero: {st:?}");
            }
        }
    }
}
