//! When a kept multigrid hierarchy is refreshed: the rules both backends follow (the CPU's
//! `StepPreconditioner`, the GPU's `GpuMultigrid`), measured on the contact scenes. A stalled
//! solve's refresh ([`STALL_FACTOR`], [`STALL_MIN_ITERATIONS`]), the excess rule that
//! refreshes a hierarchy once it has cost a refresh's worth of iterations ([`Excess`]), and the
//! CPU's capture and release rules ([`CAPTURED_FRACTION`], [`BURST_FRACTION`],
//! [`RELEASED_FRACTION`]).

/// A step's solve with a kept hierarchy that has run this many times its baseline (the first
/// solve's iterations after its last setup or refresh; after a stalled solve's refresh, a
/// quarter of that whole solve's), and at least
/// [`STALL_MIN_ITERATIONS`], refreshes it from the step's matrix and goes on from where it is
/// (see the CPU's `StepPreconditioner::stall_budget`; the GPU's `GpuMultigrid::due`).
pub(crate) const STALL_FACTOR: usize = 4;

/// The least budget of a solve with a kept hierarchy before it counts as stalled.
pub(crate) const STALL_MIN_ITERATIONS: usize = 20;

/// The CPU's rule: a kept hierarchy is refreshed (on the worker, where there is a lag) once
/// more than this fraction of the DOFs were captured (constrained) or released (see
/// [`RELEASED_FRACTION`]) since it was built: `P V P` stays valid, but its coarse spaces still
/// span the captured DOFs. On the measured scenes fracture and the excess rule refresh more
/// often than this.
pub(crate) const CAPTURED_FRACTION: f64 = 0.01;

/// The CPU's rule: a kept hierarchy is refreshed at once, before the step's solve and whatever
/// the refresh lag, where more than this fraction of the DOFs were captured in that one step (a
/// blade that closes on the tissue: the brain retraction's spatulas capture 54 nodes, 0.7% of
/// the DOFs, at step 16). On the kept hierarchy that solve stalled at its budget of 20
/// iterations and refreshed then (22 in all); refreshed first, it takes 13 (CG iterations over
/// the run 444 -> 435, the force error the same). A capture spread over steps (the blunt
/// dissection, the hemisphere scenes) is [`CAPTURED_FRACTION`]'s, on the worker: their
/// iterations and refreshes are unchanged by this.
pub(crate) const BURST_FRACTION: f64 = 0.005;

/// The CPU's rule: DOFs a kept hierarchy holds constrained that are free now (a captured node
/// that slides, a node the blade let go), up to this fraction of the DOFs, are left to the
/// correction around its cycle (the cycle kept off them, their diagonal blocks inverted; see
/// `backend/cpu/patch.rs`), and count with the captured ones towards [`CAPTURED_FRACTION`];
/// more refresh the hierarchy at once, as all of them did before. The brain retraction's
/// spatulas release 162 DOFs (0.7%) at step 17, as their 54 captured nodes start to slide.
pub(crate) const RELEASED_FRACTION: f64 = 0.02;

/// A kept hierarchy is refreshed once the solves since it was installed (set up, refreshed or
/// landed) have run this many iterations more, summed, than the fewest any of them took: about
/// what a refresh costs in the solve's own currency (a refresh is 12-23 times a PCG
/// iteration's time, V-cycle and product, on the contact scenes; `examples/amg_levels.rs`).
/// See [`Excess`].
pub(crate) const EXCESS_ITERATIONS: usize = 16;

/// The refresh rule of [`EXCESS_ITERATIONS`], on both backends where a scene sets no schedule
/// (`amg_refresh_every` 0, the default; a schedule is followed as set): the iterations a kept
/// hierarchy has cost above the fewest it needed, summed over the steps since it was installed.
/// A refresh is due once they reach a refresh's worth and the last solve was a quiet one (at
/// most twice the fewest, plus one): a step that needs many iterations is a transient (a blade
/// that stopped, tissue that broke) more often than a stale hierarchy, and a refresh asked for
/// then runs beside the transient's next heavy steps (on two cores, at a third of their speed
/// or worse); without that condition the brain retraction's worst step went from 64-79 ms to
/// 81-107 (the rule fired as the spatulas stopped). After a fracture the quiet step is not
/// waited for ([`Excess::note_fracture`]). In place of the fixed schedule of 10 steps that was
/// the default, measured on the CPU (tol 1e-7, paired runs, scene-step medians): the brain
/// retraction 7.01-7.18 ms against 7.84-7.92 (0.90; 11 refreshes in 250 steps against 26, 666
/// CG iterations against 671), the hemisphere press 0.99 (13 refreshes against 25), the blunt
/// dissection 0.94 (0.90-1.06; 16 refreshes against 29, 2611 iterations against 2587, its
/// worst step worse, 34-35 ms against 25-29); the force errors within 1.2e-4 of the peak
/// (4.5e-5, 4.3e-5, 6.7e-5 against 4.4e-5, 4.1e-5, 4.9e-5) and the same elements removed.
///
/// A long heavy stretch does not wait for its quiet step: at four refreshes' worth of excess a
/// refresh is due whatever the last solve (the hemisphere press holds its spatulas for 3 s at
/// 15-28 iterations a step, against the 3 its hierarchy needed when it was made, and went on
/// with it for 200 steps: with this, 1760 -> 1543 CG iterations over the run and 9 -> 11
/// refreshes; the Sylvian retraction 1096 -> 1033; the brain retraction, whose transients are
/// shorter, and the blunt dissection, which fractures, the same).
///
/// A solve of no iterations (nothing to solve: a step without load) is not recorded, so that
/// it does not make every later solve look heavy. A stalled solve's continuation after its
/// refresh is not recorded either (see `step_pcg`): it starts from a partly converged iterate.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Excess {
    /// The fewest iterations of a solve since the hierarchy was installed.
    fewest: Option<usize>,
    /// The iterations above `fewest` summed (against the fewest at each step).
    sum: usize,
    /// The last solve's iterations.
    last: usize,
    /// Elements were removed since the hierarchy was installed.
    fractured: bool,
}

impl Excess {
    /// Records a step's solve (one of no iterations is left out).
    pub(crate) fn record(&mut self, iterations: usize) {
        if iterations == 0 {
            return;
        }
        let fewest = self.fewest.map_or(iterations, |f| f.min(iterations));
        self.fewest = Some(fewest);
        self.sum += iterations - fewest;
        self.last = iterations;
    }

    /// Notes that elements were removed since the hierarchy was installed (the CPU's, which
    /// takes them out of itself but keeps its prolongators): a refresh is then due on the sum
    /// alone, without waiting for a quiet step. Measured on the blunt dissection (tol 1e-7,
    /// 300 steps, 3 paired runs), the quiet step alone left its fracture transients with 9
    /// refreshes in the run: 2807 CG iterations against the schedule of 10 steps' 2587, its
    /// scene-step median 1.05-1.12 of the schedule's.
    pub(crate) fn note_fracture(&mut self) {
        self.fractured = true;
    }

    /// Whether a refresh is due by this rule: a refresh's worth of excess and a quiet last
    /// solve (or a fracture), or four refreshes' worth whatever the last solve.
    pub(crate) fn due(&self) -> bool {
        self.sum >= 4 * EXCESS_ITERATIONS
            || (self.sum >= EXCESS_ITERATIONS
                && (self.fractured || self.fewest.is_some_and(|f| self.last <= 2 * f + 1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_heavy_stretch_refreshes_without_its_quiet_step() {
        // Fewest 3, then solves of 9: never quiet (at most 7), due once the excess reaches
        // four refreshes' worth (6 a step: after 11 of them, 66 >= 64), not before.
        let mut e = Excess::default();
        e.record(3);
        let first_due = (1..=20).find(|_| {
            e.record(9);
            e.due()
        });
        assert_eq!(first_due, Some(11));
        // A quiet last solve at a refresh's worth is due as before.
        let mut e = Excess::default();
        for i in [3, 9, 9, 3] {
            e.record(i);
        }
        assert!(!e.due());
        e.record(7);
        assert!(e.due());
    }
}
