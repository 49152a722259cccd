//! The CPU step's preconditioner: block inverses formed every step, or a multigrid hierarchy
//! kept from step to step and refreshed by a policy (METHOD 6; the solver issue's numbers in
//! `examples/amg_iterations.rs`).
//!
//! A hierarchy is set up once for the matrix pattern (again when the pattern changes: a new
//! rearrangement) and refreshed numerically from the current matrix when
//! - elements were removed since the last refresh (their blocks went to zero),
//! - a DOF the hierarchy holds as constrained is free now (a released contact node: the
//!   hierarchy's identity row there would mis-scale it),
//! - more than [`CAPTURED_FRACTION`] of the DOFs were captured since (constrained now, free in
//!   the hierarchy), or
//! - `amg_refresh_every` steps have passed (0: never on a schedule).
//!
//! Otherwise the last hierarchy is applied as `P V P` with the mask of this step (`P` zeroes
//! the DOFs constrained now): `V` is symmetric positive definite on all DOFs, so `P V P` is on
//! the free ones, whatever the hierarchy's own mask (a subset of this step's).

use std::time::Instant;

use crate::solve::amg::{Amg, AmgSettings};
use crate::solve::{BlockDiagonal, Preconditioner, PreconditionerKind};
use crate::sparse::{Block, BlockCsr};
use crate::step::PrecondRebuild;

/// A kept hierarchy is refreshed once more than this fraction of the DOFs were captured
/// (constrained) since it was built: `P V P` stays valid, but its coarse spaces still span
/// them. A safeguard for a blade that captures a large patch at once: on the measured scenes
/// (blunt dissection, the hemisphere press) it never triggers; the schedule and fracture do.
const CAPTURED_FRACTION: f64 = 0.01;

/// What the policy needs to know of this step.
#[derive(Clone, Copy, Debug)]
pub(super) struct PrecondRequest<'a> {
    pub kind: PreconditionerKind,
    pub amg: AmgSettings,
    pub refresh_every: u32,
    /// Elements removed so far (a change triggers a refresh).
    pub removed_elements: usize,
    /// The matrix pattern is new (a rebuilt rearrangement): set up afresh.
    pub new_pattern: bool,
    /// Rest positions of the matrix's nodes, in its order (the rigid-body modes).
    pub rest: &'a [[f64; 3]],
}

/// A kept hierarchy and what it was built for.
#[derive(Clone, Debug)]
struct Kept {
    amg: Amg,
    settings: AmgSettings,
    /// The constraint mask the hierarchy holds.
    mask: Vec<bool>,
    removed: usize,
    age: u32,
}

/// Block inverses or a multigrid hierarchy, and the mask of this step's solve.
#[derive(Clone, Debug, Default)]
pub(super) struct StepPreconditioner {
    block: BlockDiagonal,
    multigrid: Option<Kept>,
    use_multigrid: bool,
    /// This step's constraint mask (empty: none), for `P V P`.
    mask: Vec<bool>,
    /// Time spent in `apply` since the last [`Self::prepare`], ms.
    apply_ms: f64,
}

impl StepPreconditioner {
    /// Prepares the preconditioner for this step's matrix `a` and mask (`None`: nothing
    /// constrained). Returns what was done and its time, ms.
    pub(super) fn prepare(
        &mut self,
        a: &BlockCsr,
        constrained: Option<&[bool]>,
        req: PrecondRequest<'_>,
    ) -> (PrecondRebuild, f64) {
        let t0 = Instant::now();
        self.apply_ms = 0.0;
        self.use_multigrid = req.kind == PreconditionerKind::Amg;
        if !self.use_multigrid {
            self.multigrid = None;
            self.block.update(req.kind, diagonal_blocks(a), constrained);
            return (PrecondRebuild::Kept, ms(t0));
        }
        self.mask.clear();
        self.mask.extend_from_slice(constrained.unwrap_or(&[]));
        let rebuild = match &mut self.multigrid {
            Some(k) if !req.new_pattern && k.settings == req.amg => {
                // DOFs the hierarchy holds constrained that are free now (released), and free
                // in it that are constrained now (captured since).
                let (mut released, mut captured) = (false, 0usize);
                match constrained {
                    Some(c) => {
                        for (&held, &now) in k.mask.iter().zip(c) {
                            released |= held && !now;
                            captured += usize::from(now && !held);
                        }
                    }
                    None => released = k.mask.iter().any(|&m| m),
                }
                k.age += 1;
                let scheduled = req.refresh_every > 0 && k.age >= req.refresh_every;
                let stale = captured as f64 > CAPTURED_FRACTION * k.mask.len() as f64;
                if released || stale || scheduled || k.removed != req.removed_elements {
                    k.amg.refresh(a, constrained);
                    k.mask.clear();
                    k.mask.extend_from_slice(constrained.unwrap_or(&[]));
                    k.mask.resize(3 * a.nrows, false);
                    k.removed = req.removed_elements;
                    k.age = 0;
                    PrecondRebuild::Refreshed
                } else {
                    PrecondRebuild::Kept
                }
            }
            _ => {
                let mut mask = constrained.map_or_else(Vec::new, <[bool]>::to_vec);
                mask.resize(3 * a.nrows, false);
                self.multigrid = Some(Kept {
                    amg: Amg::new(a, req.rest, constrained, req.amg),
                    settings: req.amg,
                    mask,
                    removed: req.removed_elements,
                    age: 0,
                });
                PrecondRebuild::Setup
            }
        };
        (rebuild, ms(t0))
    }

    /// Time spent applying since the last [`Self::prepare`], ms.
    pub(super) fn apply_ms(&self) -> f64 {
        self.apply_ms
    }
}

impl Preconditioner for StepPreconditioner {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        let t0 = Instant::now();
        let rz = match (&mut self.multigrid, self.use_multigrid) {
            (Some(k), true) => {
                // r vanishes on this step's constrained DOFs, so zeroing z there leaves r . z.
                let rz = k.amg.apply(r, z);
                for (z, &m) in z.iter_mut().zip(&self.mask) {
                    if m {
                        *z = 0.0;
                    }
                }
                rz
            }
            _ => self.block.apply(r, z),
        };
        self.apply_ms += ms(t0);
        rz
    }
}

fn diagonal_blocks(a: &BlockCsr) -> impl Iterator<Item = Block> + '_ {
    (0..a.nrows).map(move |i| a.find(i, i).map_or([0.0; 9], |k| a.values[k]))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
