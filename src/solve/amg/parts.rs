//! The numeric refresh ([`Amg::refresh`]) as a sequence of parts, so that a caller can spread
//! one refresh over several steps on its own threads ([`RefreshParts`]): the same operations in
//! the same order, so the same hierarchy to the bit whether it runs at once or in parts.
//!
//! The parts, in order: the finest operator's copy with the mask (and the near-null space for
//! its stiff springs); then, per level, its smoother data (block inverses and the Lanczos
//! estimate) and, above the coarsest, its smoothed prolongator (the tentative refitted where
//! the mask or the springs changed, `A T`, the smoothing and `P^T`), `A P`, and the Galerkin
//! product `R (A P)`; last, the coarsest level's factor. Each part's weight is its count of
//! block products (from the patterns, so a split depends on nothing but the hierarchy): on
//! the blunt dissection's hierarchy (14,175 and 2,112 DOFs) the finest level's Galerkin product
//! is about a third of the whole.

use std::time::Instant;

use super::coarse::CoarseSolve;
use super::{Amg, SetupTimes, apply_mask, copy_masked, ms, product, smooth_prolongator, tentative};
use crate::sparse::BlockCsr;

/// One part of a refresh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Part {
    /// The finest operator from the new matrix, with the mask.
    Copy,
    /// Block inverses and the spectral estimate of a level.
    Smoother(usize),
    /// The smoothed prolongator below a level and its transpose.
    Prolongator(usize),
    /// `A P` below a level.
    Product(usize),
    /// The Galerkin operator of the level below.
    Galerkin(usize),
    /// The coarsest level's factor and the cycle's precision.
    Coarse,
}

/// A refresh of one [`Amg`] in progress: the parts done and to do, with their weights.
#[derive(Clone, Debug)]
pub struct RefreshParts {
    pub(super) parts: Vec<(Part, u64)>,
    next: usize,
    done: u64,
    total: u64,
    /// Whether the level being refreshed must refit its tentative prolongator (the mask or
    /// the stiff springs changed its near-null space).
    refit: bool,
    times: SetupTimes,
}

/// Block products of `a b`: for each stored block of `a`, the blocks of `b`'s row it meets.
fn products(a: &BlockCsr, b: &BlockCsr) -> u64 {
    a.cols.iter().map(|&k| u64::from(b.row_ptr[k as usize + 1] - b.row_ptr[k as usize])).sum()
}

impl RefreshParts {
    /// Whether every part has run.
    pub fn finished(&self) -> bool {
        self.next == self.parts.len()
    }

    /// The fraction of the work done, by weight.
    pub fn fraction_done(&self) -> f64 {
        if self.total == 0 { 1.0 } else { self.done as f64 / self.total as f64 }
    }
}

impl Amg {
    /// The parts of a numeric refresh of this hierarchy (none run yet).
    pub fn refresh_parts(&self) -> RefreshParts {
        let steps = self.settings.lanczos_steps as u64 + 1;
        let mut parts = vec![(Part::Copy, self.levels[0].a.nnz() as u64)];
        for (l, level) in self.levels.iter().enumerate() {
            parts.push((Part::Smoother(l), steps * level.a.nnz() as u64 + level.a.nrows as u64));
            if let Some(tr) = &level.down {
                parts.push((Part::Prolongator(l), products(&level.a, &tr.t) + 2 * tr.p.nnz() as u64));
                parts.push((Part::Product(l), products(&level.a, &tr.p)));
                parts.push((Part::Galerkin(l), products(&tr.r, &tr.ap)));
            }
        }
        // The coarsest factor: n^3 / 3 multiply-adds, 27 to a block product.
        let n = 3 * self.levels.last().expect("a level").a.nrows as u64;
        parts.push((Part::Coarse, n * n * n / 81));
        let total = parts.iter().map(|p| p.1).sum();
        RefreshParts { parts, next: 0, done: 0, total, refit: false, times: SetupTimes::default() }
    }

    /// Runs the parts of `job` (from [`Self::refresh_parts`] of this hierarchy) in order until
    /// at least `upto` of its weight is done (1: all; a part is never split); returns whether
    /// the refresh is finished. `a` and `constrained` are those of [`Self::refresh`], the same
    /// at every call of one job (the first part reads them).
    pub fn refresh_some(
        &mut self,
        job: &mut RefreshParts,
        a: &BlockCsr,
        constrained: Option<&[bool]>,
        upto: f64,
    ) -> bool {
        while !job.finished() && (upto >= 1.0 || (job.done as f64) < upto * job.total as f64) {
            let (part, weight) = job.parts[job.next];
            self.run_part(job, part, a, constrained);
            job.next += 1;
            job.done += weight;
        }
        job.finished()
    }

    fn run_part(&mut self, job: &mut RefreshParts, part: Part, a: &BlockCsr, constrained: Option<&[bool]>) {
        let omega = self.settings.prolongation_omega;
        let t0 = Instant::now();
        match part {
            Part::Copy => {
                let fine = &mut self.levels[0];
                assert!(
                    a.row_ptr == fine.a.row_ptr && a.cols == fine.a.cols,
                    "a numeric refresh needs the matrix pattern of the setup"
                );
                job.refit = match constrained {
                    Some(c) => c != fine.mask.as_slice(),
                    None => fine.mask.iter().any(|&m| m),
                };
                if job.refit {
                    match constrained {
                        Some(c) => fine.mask.copy_from_slice(c),
                        None => fine.mask.fill(false),
                    }
                }
                // The near-null space for this matrix's stiff springs (sliding nodes come and go).
                let modes = tentative::stiff_projected(&self.rigid, a, &fine.mask);
                if modes != fine.modes {
                    fine.modes = modes;
                    job.refit = true;
                }
                copy_masked(a, &fine.mask, &mut fine.a);
                job.times.copy_ms += ms(t0);
            }
            Part::Smoother(l) => {
                self.levels[l].smoother_data(self.settings.lanczos_steps);
                job.times.smoother_ms += ms(t0);
            }
            Part::Prolongator(l) => {
                let (head, tail) = self.levels.split_at_mut(l + 1);
                let (fine, next) = (&mut head[l], &mut tail[0]);
                let tr = fine.down.as_mut().expect("a level above the coarsest");
                if job.refit {
                    let (modes, dead) = tentative::fit(&tr.agg, tr.b, tr.count, &fine.modes, &fine.mask, &mut tr.t);
                    job.refit = dead != next.mask || modes != next.modes;
                    next.modes = modes;
                    next.mask = dead;
                    job.times.tentative_ms += ms(t0);
                }
                let t1 = Instant::now();
                product::numeric(&fine.a, &tr.t, &mut tr.p);
                smooth_prolongator(&fine.dinv, omega / fine.lambda, tr);
                product::transpose_values(&tr.p, &tr.r_map, &mut tr.r);
                job.times.galerkin_ms += ms(t1);
            }
            Part::Product(l) => {
                let fine = &mut self.levels[l];
                let tr = fine.down.as_mut().expect("a level above the coarsest");
                product::numeric(&fine.a, &tr.p, &mut tr.ap);
                job.times.galerkin_ms += ms(t0);
            }
            Part::Galerkin(l) => {
                let (head, tail) = self.levels.split_at_mut(l + 1);
                let tr = head[l].down.as_ref().expect("a level above the coarsest");
                let coarse = &mut tail[0];
                product::numeric(&tr.r, &tr.ap, &mut coarse.a);
                let c = &mut coarse.a;
                apply_mask(0, c.nrows, &c.row_ptr, &c.cols, &coarse.mask, &mut c.values);
                job.times.galerkin_ms += ms(t0);
            }
            Part::Coarse => {
                self.coarse = CoarseSolve::new(&self.levels.last().expect("a level").a);
                job.times.coarse_ms += ms(t0);
                self.times = job.times;
                self.round();
            }
        }
    }
}
