//! The hierarchy as another device applies it: each level's operator, block inverses and
//! transfers, its smoother as a list of vector steps, and the coarsest level's dense inverse.
//! The GPU's V-cycle (`shaders/multigrid.wgsl`) runs exactly these steps on an f32 copy, so
//! that it is the CPU's [`Amg::vcycle`] up to rounding.

use super::{Amg, Smoother, smoother};
use crate::sparse::{Block, BlockCsr};

/// One step of a smoother sweep on a level's `A x = b`, with the level's scratch vectors `r`
/// and `d` (`D^-1`: the block inverses).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SweepStep {
    /// `d = scale D^-1 b`, `x = d` (the first step from `x = 0`).
    FromRhs {
        /// Scale.
        scale: f64,
    },
    /// `r = b - A x`.
    Residual,
    /// `d = scale D^-1 r`, `x += d`.
    Correct {
        /// Scale.
        scale: f64,
    },
    /// `r -= A d`.
    SubtractAd,
    /// `d = c1 d + c2 D^-1 r`, `x += d` (a later Chebyshev update).
    Next {
        /// Weight of the last update.
        c1: f64,
        /// Weight of the scaled residual.
        c2: f64,
    },
}

/// One level of the hierarchy as the cycle applies it.
#[derive(Clone, Debug)]
pub struct LevelData<'a> {
    /// The level operator (on the finest level, the system matrix at the last setup or refresh
    /// with the constrained DOFs as identity rows and columns).
    pub a: &'a BlockCsr,
    /// Inverses of its diagonal blocks.
    pub dinv: &'a [Block],
    /// The restriction `R = P^T` and the prolongation `P` to the next level; `None` on the
    /// coarsest, which is solved with [`Amg::coarse_inverse`].
    pub down: Option<(&'a BlockCsr, &'a BlockCsr)>,
    /// The smoother before the coarse correction (from `x = 0`).
    pub pre: Vec<SweepStep>,
    /// The smoother after it (the adjoint of `pre`).
    pub post: Vec<SweepStep>,
}

/// The sweeps of `sm` on a level whose spectral estimate is `lambda`, before (`pre`, from
/// `x = 0`) or after the coarse correction; `None` for Gauss-Seidel (sequential, not a
/// polynomial in `D^-1 A`).
pub fn sweep_steps(sm: &Smoother, lambda: f64, pre: bool) -> Option<Vec<SweepStep>> {
    let mut out = Vec::new();
    match *sm {
        Smoother::Jacobi { omega, sweeps } => {
            let scale = omega / lambda;
            for k in 0..sweeps.max(1) {
                if k == 0 && pre {
                    out.push(SweepStep::FromRhs { scale });
                } else {
                    out.extend([SweepStep::Residual, SweepStep::Correct { scale }]);
                }
            }
        }
        Smoother::Chebyshev { degree, lower, upper } => {
            let hi = upper * lambda;
            let (first, next) = smoother::chebyshev_coefficients((lower * hi, hi), degree);
            if pre {
                out.push(SweepStep::FromRhs { scale: first });
            } else {
                out.extend([SweepStep::Residual, SweepStep::Correct { scale: first }]);
            }
            for (k, (c1, c2)) in next.enumerate() {
                // From zero, `r` was never formed: `b - A d` is `b - A x` after the first update.
                out.push(if k == 0 && pre { SweepStep::Residual } else { SweepStep::SubtractAd });
                out.push(SweepStep::Next { c1, c2 });
            }
        }
        Smoother::SymmetricGaussSeidel { .. } => return None,
    }
    Some(out)
}

impl Amg {
    /// The levels, finest first, with the smoother's steps on each; `None` when the smoother
    /// is not a polynomial one (Gauss-Seidel).
    pub fn level_data(&self) -> Option<Vec<LevelData<'_>>> {
        let sm = &self.settings.smoother;
        self.levels
            .iter()
            .map(|l| {
                Some(LevelData {
                    a: &l.a,
                    dinv: &l.dinv,
                    down: l.down.as_ref().map(|t| (&t.r, &t.p)),
                    pre: sweep_steps(sm, l.lambda, true)?,
                    post: sweep_steps(sm, l.lambda, false)?,
                })
            })
            .collect()
    }

    /// Per DOF, whether the hierarchy holds it constrained (the mask of its last setup or
    /// refresh: identity rows and columns of the finest operator).
    pub fn constrained(&self) -> &[bool] {
        &self.levels[0].mask
    }

    /// The coarsest level's inverse (or pseudo-inverse, where its Cholesky factor does not
    /// exist), dense and row-major, with its order (`3 nrows` of that level).
    pub fn coarse_inverse(&self) -> (usize, Vec<f64>) {
        self.coarse.dense_inverse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The steps are the CPU sweep's: applied in f64 with the level's data, the cycle they
    /// describe is [`Amg::vcycle`] to rounding, for each polynomial smoother, and the f32
    /// cycle (its blocks stored by padded columns) is it to f32 rounding.
    #[test]
    fn the_steps_replay_the_cpu_cycle() {
        let (a, rest) = crate::sparse::on_cube_pattern(7, |_, i, j, deg| {
            let d = if i == j { deg - 1.0 + 0.02 } else { -1.0 };
            [d, 0.1 * d, 0.0, 0.1 * d, d, 0.0, 0.0, 0.0, 1.5 * d]
        });
        let n = 3 * a.nrows;
        let mask: Vec<bool> = (0..n).map(|d| rest[d / 3][2] == 0.0 && d % 3 != 1).collect();
        let sms = [
            Smoother::JACOBI,
            Smoother::Jacobi { omega: 1.0, sweeps: 2 },
            Smoother::Chebyshev { degree: 1, lower: 0.1, upper: 1.1 },
            Smoother::CHEBYSHEV,
            Smoother::Chebyshev { degree: 3, lower: 0.2, upper: 1.2 },
        ];
        for sm in sms {
            for single in [false, true] {
                let settings = super::super::AmgSettings {
                    max_coarse_dofs: 60,
                    smoother: sm,
                    single_precision: single,
                    ..Default::default()
                };
                let mut amg = Amg::new(&a, &rest, Some(&mask), settings);
                assert!(amg.levels().len() >= 3);
                let mut rng = crate::mesh::generate::SplitMix64(7);
                let r: Vec<f64> = (0..n).map(|d| if mask[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect();
                let mut got = vec![0.0; n];
                amg.vcycle(&r, &mut got);
                let want = replay(&amg, &r);
                let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let err = want.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                let tol = if single { 1e-5 } else { 1e-12 };
                assert!(err <= tol * scale, "{sm:?}, f32 {single}: {err:e} of {scale:e}");
            }
        }
        let gs = Amg::new(
            &a,
            &rest,
            None,
            super::super::AmgSettings { smoother: Smoother::GAUSS_SEIDEL, ..Default::default() },
        );
        assert!(gs.level_data().is_none(), "Gauss-Seidel has no polynomial steps");
    }

    /// The V-cycle from [`Amg::level_data`] and [`Amg::coarse_inverse`], step by step.
    fn replay(amg: &Amg, r: &[f64]) -> Vec<f64> {
        let levels = amg.level_data().expect("a polynomial smoother");
        let (nc, inv) = amg.coarse_inverse();
        fn level(levels: &[LevelData<'_>], l: usize, nc: usize, inv: &[f64], b: &[f64]) -> Vec<f64> {
            let lev = &levels[l];
            let n = b.len();
            let Some((restrict, prolong)) = lev.down else {
                assert_eq!(n, nc);
                return (0..n).map(|i| (0..n).map(|j| inv[i * n + j] * b[j]).sum()).collect();
            };
            let mut x = vec![0.0; n];
            sweep(lev, &lev.pre, b, &mut x);
            let mut res = vec![0.0; n];
            lev.a.spmv(&x, &mut res);
            res.iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
            let mut bc = vec![0.0; 3 * restrict.nrows];
            restrict.spmv(&res, &mut bc);
            let xc = level(levels, l + 1, nc, inv, &bc);
            let mut px = vec![0.0; n];
            prolong.spmv(&xc, &mut px);
            x.iter_mut().zip(&px).for_each(|(x, p)| *x += p);
            sweep(lev, &lev.post, b, &mut x);
            x
        }
        fn sweep(lev: &LevelData<'_>, steps: &[SweepStep], b: &[f64], x: &mut [f64]) {
            let n = b.len();
            let (mut r, mut d, mut t) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            let dinv = |v: &[f64], out: &mut [f64]| {
                for i in 0..n / 3 {
                    let m = &lev.dinv[i];
                    for c in 0..3 {
                        out[3 * i + c] = (0..3).map(|k| m[3 * c + k] * v[3 * i + k]).sum();
                    }
                }
            };
            for s in steps {
                match *s {
                    SweepStep::FromRhs { scale } => {
                        dinv(b, &mut d);
                        d.iter_mut().for_each(|v| *v *= scale);
                        x.copy_from_slice(&d);
                    }
                    SweepStep::Residual => {
                        lev.a.spmv(x, &mut t);
                        r.iter_mut().zip(b.iter().zip(&t)).for_each(|(r, (b, t))| *r = b - t);
                    }
                    SweepStep::Correct { scale } => {
                        dinv(&r, &mut d);
                        d.iter_mut().for_each(|v| *v *= scale);
                        x.iter_mut().zip(&d).for_each(|(x, d)| *x += d);
                    }
                    SweepStep::SubtractAd => {
                        lev.a.spmv(&d, &mut t);
                        r.iter_mut().zip(&t).for_each(|(r, t)| *r -= t);
                    }
                    SweepStep::Next { c1, c2 } => {
                        dinv(&r, &mut t);
                        d.iter_mut().zip(&t).for_each(|(d, t)| *d = c1 * *d + c2 * t);
                        x.iter_mut().zip(&d).for_each(|(x, d)| *x += d);
                    }
                }
            }
        }
        level(&levels, 0, nc, &inv, r)
    }
}
