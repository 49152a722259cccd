//! The constrained linear solve of the CPU step (METHOD 3, 5, 6): `A v = b` with the prescribed
//! DOFs at known values, by projected PCG on the full matrix or by the paper's COO rearrangement
//! and CG on `A_ff`; then the constraint force on each prescribed DOF, `(b - A v)_d`.

use std::time::Instant;

use super::precond::{ElementView, PrecondRequest, STALL_FACTOR, StepPreconditioner};
use crate::constraints::DofMarks;
use crate::solve::amg::AmgSettings;
use crate::solve::{CgSettings, CgStats, CgWorkspace, LinearOperator, PreconditionerKind, Projected, pcg};
use crate::sparse::{BlockCsr, Rearrangement};
use crate::step::{BoundaryPath, PrecondRebuild, RefreshRunner};

/// Buffers of the constrained solve, allocated once (the rearranged path's sizes follow the
/// constrained set).
#[derive(Clone, Debug, Default)]
pub(super) struct ConstrainedSolve {
    /// Reduced right-hand side (projected path), scratch on the rearranged path.
    b_red: Vec<f64>,
    /// Per-node constraint flag and the one the rearrangement was built for.
    node_fixed: Vec<bool>,
    rearranged_for: Vec<bool>,
    rearr: Option<Rearrangement>,
    /// Reduced vectors of the rearranged path.
    bf: Vec<f64>,
    xf: Vec<f64>,
    vd: Vec<f64>,
    yd: Vec<f64>,
    /// Rest positions in the rearranged order (multigrid on the rearranged path).
    rest_ff: Vec<[f64; 3]>,
    pre: StepPreconditioner,
    cg: CgWorkspace,
}

/// What a constrained solve did.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct SolveOutcome {
    pub cg: CgStats,
    /// Boundary phase (including the preconditioner's setup), ms.
    pub boundary_ms: f64,
    /// PCG, ms.
    pub solve_ms: f64,
    pub rebuild: PrecondRebuild,
    pub precond_setup_ms: f64,
    pub precond_apply_ms: f64,
}

/// What the solve needs from the step: which path, the preconditioner, the stopping rule.
#[derive(Clone, Copy, Debug)]
pub(super) struct SolveOptions<'a> {
    pub boundary: BoundaryPath,
    pub preconditioner: PreconditionerKind,
    pub amg: AmgSettings,
    pub amg_refresh_every: u32,
    pub amg_refresh_lag: u32,
    pub amg_refresh_runner: RefreshRunner,
    /// Elements removed so far.
    pub removed_elements: usize,
    /// Rest positions of the nodes (multigrid's rigid-body modes).
    pub rest: &'a [[f64; 3]],
    pub cg: CgSettings,
    pub rearrange_every_step: bool,
    /// Absolute residual floor.
    pub floor: f64,
    /// Nodes carrying a sliding contact spring (the multigrid correction around them).
    pub stiffened: &'a [u32],
    /// The matrix's elements, where a kept hierarchy takes removed elements out of itself
    /// (multigrid on a scene that can break; `None` elsewhere).
    pub elements: Option<ElementView<'a>>,
}

impl ConstrainedSolve {
    pub(super) fn new(num_nodes: usize) -> Self {
        Self { b_red: vec![0.0; 3 * num_nodes], node_fixed: vec![false; num_nodes], ..Default::default() }
    }

    /// Updates the per-node flags from `marks` (call after each marking; `previous` is the list
    /// the last marking had).
    pub(super) fn mark_nodes(&mut self, previous: &[u32], marks: &DofMarks) {
        for &d in previous {
            self.node_fixed[d as usize / 3] = false;
        }
        for &d in &marks.list {
            self.node_fixed[d as usize / 3] = true;
        }
    }

    /// Solves `A sol = b` with the prescribed DOFs of `marks` at `value`; the initial guess is
    /// in `sol` on entry.
    pub(super) fn solve(
        &mut self,
        a: &BlockCsr,
        b: &[f64],
        marks: &DofMarks,
        value: &[f64],
        sol: &mut [f64],
        opt: SolveOptions<'_>,
    ) -> SolveOutcome {
        let t0 = Instant::now();
        match opt.boundary {
            BoundaryPath::Projected => {
                // b_red = P (b - A_{:,d} v_d): column d of A is row d transposed.
                self.b_red.copy_from_slice(b);
                for &d in &marks.list {
                    let (node, k) = (d as usize / 3, d as usize % 3);
                    let vd = value[d as usize];
                    if vd == 0.0 {
                        continue;
                    }
                    for p in a.row_ptr[node] as usize..a.row_ptr[node + 1] as usize {
                        let i = a.cols[p] as usize;
                        let blk = &a.values[p];
                        for r in 0..3 {
                            self.b_red[3 * i + r] -= blk[3 * k + r] * vd;
                        }
                    }
                }
                for &d in &marks.list {
                    self.b_red[d as usize] = 0.0;
                    sol[d as usize] = 0.0;
                }
                let (rebuild, setup) = self.pre.prepare(a, Some(&marks.fixed), opt.request(opt.rest, false));
                let t_bc = ms(t0);
                let t1 = Instant::now();
                let op = Projected { a, constrained: &marks.fixed };
                let mask = Some(marks.fixed.as_slice());
                let (st, stall_ms) =
                    step_pcg(&mut self.pre, &mut self.cg, &op, a, mask, &self.b_red, sol, opt.cg, opt.floor);
                for &d in &marks.list {
                    sol[d as usize] = value[d as usize];
                }
                self.outcome(st, t_bc + stall_ms, ms(t1) - stall_ms, rebuild, setup + stall_ms)
            }
            BoundaryPath::Rearranged => {
                let new_pattern =
                    self.rearr.is_none() || opt.rearrange_every_step || self.rearranged_for != self.node_fixed;
                if new_pattern {
                    self.rearr = Some(Rearrangement::build(a, &self.node_fixed));
                    self.rearranged_for.clone_from(&self.node_fixed);
                }
                let r = self.rearr.as_mut().expect("built above");
                if new_pattern && opt.preconditioner == PreconditionerKind::Amg {
                    self.rest_ff.clear();
                    self.rest_ff.extend(r.old_index[..r.num_free].iter().map(|&old| opt.rest[old as usize]));
                }
                r.gather(a);
                let nf = r.num_free;
                let nd = a.nrows - nf;
                self.bf.resize(3 * nf, 0.0);
                self.xf.resize(3 * nf, 0.0);
                self.vd.resize(3 * nd, 0.0);
                self.yd.resize(3 * nd, 0.0);
                for (new, &old) in r.old_index.iter().enumerate() {
                    let old = old as usize;
                    for k in 0..3 {
                        if new < nf {
                            self.bf[3 * new + k] = b[3 * old + k];
                            self.xf[3 * new + k] = sol[3 * old + k];
                        } else {
                            self.vd[3 * (new - nf) + k] = value[3 * old + k];
                        }
                    }
                }
                // rhs = b_f - A_fd v_d (A_fd v_d into the b_red scratch).
                let tmp = &mut self.b_red[..3 * nf];
                r.fd.spmv(&self.vd, tmp);
                for (bi, ti) in self.bf.iter_mut().zip(tmp.iter()) {
                    *bi -= ti;
                }
                // The rearranged matrix numbers its nodes differently: no sliding-node correction there.
                let req = PrecondRequest { stiffened: &[], elements: None, ..opt.request(&self.rest_ff, new_pattern) };
                let (rebuild, setup) = self.pre.prepare(&r.ff, None, req);
                let t_bc = ms(t0);
                let t1 = Instant::now();
                let (st, stall_ms) = step_pcg(
                    &mut self.pre,
                    &mut self.cg,
                    &r.ff,
                    &r.ff,
                    None,
                    &self.bf,
                    &mut self.xf,
                    opt.cg,
                    opt.floor,
                );
                let t_solve = ms(t1) - stall_ms;
                for (new, &old) in r.old_index.iter().enumerate() {
                    let old = old as usize;
                    for k in 0..3 {
                        sol[3 * old + k] = if new < nf { self.xf[3 * new + k] } else { self.vd[3 * (new - nf) + k] };
                    }
                }
                // Constraint rows (METHOD 3): y_d = A_df x_f + A_dd x_d, kept for the reactions.
                r.df.spmv(&self.xf, &mut self.yd);
                r.dd.spmv_add(&self.vd, &mut self.yd);
                self.outcome(st, t_bc + stall_ms, t_solve, rebuild, setup + stall_ms)
            }
        }
    }

    /// Sets up the first step's preconditioner ahead of it from that step's matrix `a` and
    /// `marks` ([`StepPreconditioner::prepare_ahead`]); the projected path's multigrid only
    /// (the rearranged path sets its hierarchy up for the free block it rearranges). The time,
    /// ms; `None` where nothing was set up.
    pub(super) fn prepare_ahead(
        &mut self,
        a: &BlockCsr,
        marks: &DofMarks,
        opt: SolveOptions<'_>,
        spare: bool,
    ) -> Option<f64> {
        if opt.boundary != BoundaryPath::Projected {
            return None;
        }
        self.pre.prepare_ahead(a, Some(&marks.fixed), opt.request(opt.rest, false), spare)
    }

    /// Whether the preconditioner keeps a multigrid hierarchy.
    pub(super) fn has_hierarchy(&self) -> bool {
        self.pre.has_hierarchy()
    }

    /// `(A sol)_d` for prescribed DOF `d` after [`Self::solve`]: from the rearranged path's
    /// constraint rows, or a row of `A` on the projected path.
    pub(super) fn constraint_row(&self, a: &BlockCsr, sol: &[f64], boundary: BoundaryPath, d: usize) -> f64 {
        let (node, k) = (d / 3, d % 3);
        match boundary {
            BoundaryPath::Rearranged => {
                let r = self.rearr.as_ref().expect("rearranged path has a rearrangement");
                self.yd[3 * (r.new_index[node] as usize - r.num_free) + k]
            }
            BoundaryPath::Projected => a.row_times(node, sol)[k],
        }
    }

    /// Projected PCG on `A` with the DOFs of `marks` held at zero, from the start in `x` (its
    /// held DOFs set to zero): `x_f = A_ff^-1 b_f`, `x_d = 0` (the hook for several
    /// right-hand sides).
    pub(super) fn solve_free(
        &mut self,
        a: &BlockCsr,
        b: &[f64],
        marks: &DofMarks,
        x: &mut [f64],
        opt: SolveOptions<'_>,
    ) -> CgStats {
        self.b_red.copy_from_slice(b);
        for &d in &marks.list {
            self.b_red[d as usize] = 0.0;
        }
        for &d in &marks.list {
            x[d as usize] = 0.0;
        }
        // Another solve with this step's matrix: the step's hierarchy as it is, not aged.
        let req = PrecondRequest { advance: false, ..opt.request(opt.rest, false) };
        self.pre.prepare(a, Some(&marks.fixed), req);
        let op = Projected { a, constrained: &marks.fixed };
        pcg(&op, &mut self.pre, &self.b_red, x, opt.cg, opt.floor, &mut self.cg)
    }
}

impl ConstrainedSolve {
    fn outcome(
        &self,
        cg: CgStats,
        boundary_ms: f64,
        solve_ms: f64,
        rebuild: PrecondRebuild,
        setup: f64,
    ) -> SolveOutcome {
        SolveOutcome {
            cg,
            boundary_ms,
            solve_ms,
            // A stalled solve's refresh counts as this step's.
            rebuild: if rebuild == PrecondRebuild::Kept { self.pre.rebuild() } else { rebuild },
            precond_setup_ms: setup,
            precond_apply_ms: self.pre.apply_ms(),
        }
    }
}

impl<'a> SolveOptions<'a> {
    fn request<'b>(&self, rest: &'b [[f64; 3]], new_pattern: bool) -> PrecondRequest<'b>
    where
        'a: 'b,
    {
        PrecondRequest {
            kind: self.preconditioner,
            amg: self.amg,
            refresh_every: self.amg_refresh_every,
            refresh_lag: self.amg_refresh_lag,
            refresh_runner: self.amg_refresh_runner,
            removed_elements: self.removed_elements,
            new_pattern,
            rest,
            stiffened: self.stiffened,
            advance: true,
            elements: self.elements,
        }
    }
}

/// A step's PCG with the step's preconditioner: a solve with a kept multigrid hierarchy that
/// runs past its budget ([`StepPreconditioner::stall_budget`]) refreshes the hierarchy from
/// `a` (mask `constrained`) and goes on from its iterate with the rest of the cap. Returns
/// the statistics of the whole solve and the refresh's time, ms (0 without one).
#[allow(clippy::too_many_arguments)]
fn step_pcg(
    pre: &mut StepPreconditioner,
    ws: &mut CgWorkspace,
    op: &impl LinearOperator,
    a: &BlockCsr,
    constrained: Option<&[bool]>,
    b: &[f64],
    x: &mut [f64],
    cg: CgSettings,
    floor: f64,
) -> (CgStats, f64) {
    let Some(budget) = pre.stall_budget(cg.max_iter) else {
        let st = pcg(op, pre, b, x, cg, floor, ws);
        pre.record(st.iterations, false);
        return (st, 0.0);
    };
    let first = pcg(op, pre, b, x, CgSettings { max_iter: budget, ..cg }, floor, ws);
    if first.converged || first.breakdown || first.iterations < budget {
        pre.record(first.iterations, false);
        return (first, 0.0);
    }
    let refresh_ms = pre.refresh_stalled(a, constrained);
    let rest = pcg(op, pre, b, x, CgSettings { max_iter: cg.max_iter - first.iterations, ..cg }, floor, ws);
    // The refreshed hierarchy's baseline makes its next budget about this solve's count: the
    // continuation alone starts from a partly converged iterate, and its few iterations made
    // a budget that the next hard steps stalled on again, each with a refresh that did not
    // help (the hemisphere press: five refreshes at once in twelve steps of 19-27
    // iterations, which a fresh hierarchy takes too).
    let total = first.iterations + rest.iterations;
    pre.record(rest.iterations.max(total.div_ceil(STALL_FACTOR)), true);
    let st = CgStats {
        iterations: first.iterations + rest.iterations,
        initial_rel_residual: first.initial_rel_residual,
        restarts: first.restarts + rest.restarts,
        ..rest
    };
    (st, refresh_ms)
}

pub(super) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::super::precond::{RELEASED_FRACTION, STALL_MIN_ITERATIONS};
    use super::*;
    use crate::solve::Preconditioner;
    use crate::solve::amg::Amg;

    /// A Laplacian-like SPD block matrix on a cube mesh's pattern (blocks of nodes with
    /// `x > stiff_from` times `scale`), and the mesh's rest positions.
    fn system(scale: f64, stiff_from: f64) -> (BlockCsr, Vec<[f64; 3]>) {
        crate::sparse::on_cube_pattern(8, |rest, i, j, deg| {
            let f = if rest[i][0] > stiff_from && rest[j][0] > stiff_from { scale } else { 1.0 };
            let d = if i == j { f * deg + 0.01 } else { -f };
            [d, 0.0, 0.0, 0.0, d, 0.0, 0.0, 0.0, d]
        })
    }

    fn request(rest: &[[f64; 3]]) -> PrecondRequest<'_> {
        PrecondRequest {
            kind: PreconditionerKind::Amg,
            amg: AmgSettings::default(),
            refresh_every: 0,
            refresh_lag: 0,
            refresh_runner: RefreshRunner::Auto,
            removed_elements: 0,
            new_pattern: false,
            rest,
            stiffened: &[],
            advance: true,
            elements: None,
        }
    }

    /// `a` with a normal spring `k n n^T` (`n` the z axis, `k` a thousand times the largest
    /// diagonal entry) on the diagonal block of each of `nodes`: a sliding contact's spring.
    fn with_springs(a: &BlockCsr, nodes: &[u32]) -> BlockCsr {
        let mut a = a.clone();
        let k = 1e3 * a.values.iter().map(|b| b[0]).fold(0.0, f64::max);
        for &n in nodes {
            let d = a.find(n as usize, n as usize).expect("a diagonal block");
            a.values[d][8] += k;
        }
        a
    }

    /// Nodes released from sliding since the kept hierarchy's setup: its matrix carried their
    /// stiff springs, this step's does not. The correction takes them in with the step's own
    /// diagonal, so the kept hierarchy solves about as fast as a fresh one; the hierarchy
    /// alone (what the step did before: only the nodes sliding now were corrected) is several
    /// times slower. Then half of them slide again: the same holds with both kinds of node.
    #[test]
    fn nodes_released_from_sliding_are_corrected_around_the_kept_hierarchy() {
        let (a, rest) = system(1.0, 2.0);
        let top: Vec<u32> = (0..a.nrows as u32).filter(|&i| rest[i as usize][2] > 0.99).collect();
        assert!(top.len() >= 40, "{} top nodes", top.len());
        let b: Vec<f64> = (0..3 * a.nrows).map(|i| ((i * 7919) % 1000) as f64 / 1000.0 - 0.5).collect();
        let cg = CgSettings { rel_tol: 1e-8, max_iter: 500 };
        fn solve(pre: &mut impl Preconditioner, a: &BlockCsr, b: &[f64], cg: CgSettings) -> usize {
            let mut x = vec![0.0; b.len()];
            let st = pcg(a, pre, b, &mut x, cg, 0.0, &mut CgWorkspace::default());
            assert!(st.converged, "{st:?}");
            st.iterations
        }
        let sprung = with_springs(&a, &top);
        let mut pre = StepPreconditioner::default();
        let req = |stiffened| PrecondRequest { stiffened, ..request(&rest) };
        assert_eq!(pre.prepare(&sprung, None, req(&top)).0, PrecondRebuild::Setup);
        // The hierarchy alone, as it was set up (the springs in it), on the matrix without them.
        let mut alone = Amg::new(&sprung, &rest, None, AmgSettings::default());

        let half: Vec<u32> = top.iter().copied().step_by(2).collect();
        for (now, stiffened) in [(a.clone(), &[][..]), (with_springs(&a, &half), &half[..])] {
            assert_eq!(pre.prepare(&now, None, req(stiffened)).0, PrecondRebuild::Kept);
            let kept = solve(&mut pre, &now, &b, cg);
            let mut fresh = StepPreconditioner::default();
            fresh.prepare(&now, None, req(stiffened));
            let fresh = solve(&mut fresh, &now, &b, cg);
            let uncorrected = if stiffened.is_empty() { Some(solve(&mut alone, &now, &b, cg)) } else { None };
            println!(
                "{} of {} nodes sliding: kept {kept}, fresh {fresh}, the hierarchy alone {uncorrected:?} iterations",
                stiffened.len(),
                top.len()
            );
            assert!(kept <= fresh + fresh / 2 + 2, "kept {kept} against fresh {fresh}");
            if let Some(u) = uncorrected {
                assert!(u > 2 * kept, "the case is not hard: the hierarchy alone took {u}, kept {kept}");
            }
        }

        // Released nodes that are constrained now (friction holds them): on every axis for
        // some, along z for others. The preconditioner's output vanishes on every constrained
        // DOF, and projected PCG solves the free DOFs as with a fresh hierarchy.
        let mut mask = vec![false; 3 * a.nrows];
        // (Fewer than 0.5% of the DOFs: more in one step would refresh it as a burst.)
        for (k, &n) in top.iter().enumerate().take(3) {
            let axes = if k < 2 { 0..3 } else { 2..3 };
            axes.for_each(|c| mask[3 * n as usize + c] = true);
        }
        assert_eq!(pre.prepare(&a, Some(&mask), req(&[])).0, PrecondRebuild::Kept);
        let r: Vec<f64> = b.iter().zip(&mask).map(|(&v, &m)| if m { 0.0 } else { v }).collect();
        let mut z = vec![0.0; r.len()];
        pre.apply(&r, &mut z);
        let leak = z.iter().zip(&mask).filter(|&(_, &m)| m).fold(0.0f64, |s, (v, _)| s.max(v.abs()));
        assert_eq!(leak, 0.0, "the preconditioner writes {leak:e} on a constrained DOF");
        let op = Projected { a: &a, constrained: &mask };
        let solve_projected = |pre: &mut StepPreconditioner| {
            let mut x = vec![0.0; r.len()];
            let st = pcg(&op, pre, &r, &mut x, cg, 0.0, &mut CgWorkspace::default());
            assert!(st.converged && st.rel_residual <= cg.rel_tol, "{st:?}");
            (st.iterations, x)
        };
        let (kept, x) = solve_projected(&mut pre);
        let mut fresh = StepPreconditioner::default();
        fresh.prepare(&a, Some(&mask), req(&[]));
        let (fresh, y) = solve_projected(&mut fresh);
        let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = x.iter().zip(&y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        println!(
            "3 released nodes constrained: kept {kept}, fresh {fresh} iterations, answers {:.1e} apart",
            diff / scale
        );
        assert!(kept <= fresh + fresh / 2 + 2 && diff <= 1e-6 * scale, "kept {kept}, fresh {fresh}, {diff:e}");
    }

    /// DOFs a kept hierarchy holds constrained that are free now (captured nodes that slide,
    /// or that the blade let go): up to [`RELEASED_FRACTION`] of the DOFs the hierarchy is kept
    /// and the nodes are corrected around it, a symmetric preconditioner that solves as a fresh
    /// hierarchy does; past it, or with no lag for a refresh, the hierarchy is refreshed at
    /// once.
    #[test]
    fn released_dofs_are_corrected_around_the_kept_hierarchy_up_to_their_fraction() {
        let (a, rest) = system(1.0, 2.0);
        let n = 3 * a.nrows;
        let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 1000.0 - 0.5).collect();
        let cg = CgSettings { rel_tol: 1e-8, max_iter: 500 };
        let top: Vec<u32> = (0..a.nrows as u32).filter(|&i| rest[i as usize][2] > 0.99).collect();
        let held = |nodes: &[u32]| {
            let mut m = vec![false; n];
            nodes.iter().for_each(|&k| (0..3).for_each(|c| m[3 * k as usize + c] = true));
            m
        };
        let solve = |pre: &mut StepPreconditioner, a: &BlockCsr| {
            let mut x = vec![0.0; n];
            let st = pcg(a, pre, &b, &mut x, cg, 0.0, &mut CgWorkspace::default());
            assert!(st.converged && st.rel_residual <= cg.rel_tol, "{st:?}");
            (st.iterations, x)
        };
        let lagged = PrecondRequest { refresh_lag: 2, ..request(&rest) };
        let mut fresh = StepPreconditioner::default();
        fresh.prepare(&a, None, lagged);
        let (fresh, y) = solve(&mut fresh, &a);
        let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // Four nodes (12 DOFs, under RELEASED_FRACTION of 1536) held, then all free: kept.
        let few = &top[..4];
        assert!(12.0 <= RELEASED_FRACTION * n as f64, "the case is over the fraction");
        let mut pre = StepPreconditioner::default();
        assert_eq!(pre.prepare(&a, Some(&held(few)), lagged).0, PrecondRebuild::Setup);
        assert_eq!(pre.prepare(&a, None, lagged).0, PrecondRebuild::Kept);
        // Symmetric: r1 . B r2 = r2 . B r1.
        let r1: Vec<f64> = (0..n).map(|i| ((i * 104_729) % 997) as f64 / 997.0 - 0.5).collect();
        let (mut z1, mut z2) = (vec![0.0; n], vec![0.0; n]);
        pre.apply(&r1, &mut z1);
        pre.apply(&b, &mut z2);
        let (p, q) = (crate::solve::dot(&b, &z1), crate::solve::dot(&r1, &z2));
        assert!((p - q).abs() <= 1e-12 * p.abs().max(q.abs()), "{p} against {q}");
        // It solves as a fresh hierarchy does (9 iterations against 8; with the cycle's identity
        // rows left on the released DOFs, 11).
        let (kept, x) = solve(&mut pre, &a);
        let diff = x.iter().zip(&y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        println!("4 released nodes: kept {kept}, fresh {fresh} iterations, answers {:.1e} apart", diff / scale);
        assert!(kept <= fresh + 1 && diff <= 1e-6 * scale, "kept {kept}, fresh {fresh}, {diff:e}");
        // Seven nodes (21 DOFs, over CAPTURED_FRACTION, under RELEASED_FRACTION): kept, a
        // refresh asked for, and it lands after the lag.
        let seven = &top[..7];
        let mut pre = StepPreconditioner::default();
        pre.prepare(&a, Some(&held(seven)), lagged);
        assert_eq!(pre.prepare(&a, None, lagged).0, PrecondRebuild::Kept);
        assert_eq!(pre.prepare(&a, None, lagged).0, PrecondRebuild::Kept);
        assert_eq!(pre.prepare(&a, None, lagged).0, PrecondRebuild::Refreshed);
        // Without a lag (no refresh to ask for) they refresh at once, as past the fraction.
        let mut pre = StepPreconditioner::default();
        pre.prepare(&a, Some(&held(few)), request(&rest));
        assert_eq!(pre.prepare(&a, None, request(&rest)).0, PrecondRebuild::Refreshed);
        let many = &top[..20];
        assert!(60.0 > RELEASED_FRACTION * n as f64, "the case is under the fraction");
        let mut pre = StepPreconditioner::default();
        pre.prepare(&a, Some(&held(many)), lagged);
        assert_eq!(pre.prepare(&a, None, lagged).0, PrecondRebuild::Refreshed);
    }

    /// A released node that slides with a spring across an axis a roller holds now: the patch
    /// inverts its diagonal block on the free DOFs alone. (Inverted whole and masked after, its
    /// free DOF along the spring's plane got a five-hundredth of its stiffness, and `r . B r`
    /// went negative there.)
    #[test]
    fn a_released_node_partly_constrained_now_keeps_the_preconditioner_definite() {
        let (a, rest) = system(1.0, 2.0);
        let n = 3 * a.nrows;
        let i = (0..a.nrows).find(|&i| rest[i][2] > 0.99).expect("a top node");
        let mut sprung = a.clone();
        let k = 1e3 * a.values.iter().map(|b| b[0]).fold(0.0, f64::max);
        let d = sprung.find(i, i).expect("a diagonal block");
        // k n n^T with n = (1, 1, 0) / sqrt 2.
        for (r, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            sprung.values[d][3 * r + c] += 0.5 * k;
        }
        let mut held = vec![false; n];
        (0..3).for_each(|c| held[3 * i + c] = true);
        let mut now = vec![false; n];
        now[3 * i] = true;
        let sliding = [i as u32];
        let lagged = PrecondRequest { refresh_lag: 2, ..request(&rest) };
        let mut pre = StepPreconditioner::default();
        assert_eq!(pre.prepare(&a, Some(&held), lagged).0, PrecondRebuild::Setup);
        let req = PrecondRequest { stiffened: &sliding, ..lagged };
        assert_eq!(pre.prepare(&sprung, Some(&now), req).0, PrecondRebuild::Kept);
        let unit = |d: usize| (0..n).map(|e| if e == d { 1.0 } else { 0.0 }).collect::<Vec<f64>>();
        let noise: Vec<f64> =
            (0..n).map(|e| if now[e] { 0.0 } else { ((e * 7919) % 1000) as f64 / 1000.0 - 0.5 }).collect();
        for r in [unit(3 * i + 1), unit(3 * i + 2), noise.clone()] {
            let mut z = vec![0.0; n];
            let rz = pre.apply(&r, &mut z);
            assert!(rz > 0.0, "r . B r = {rz:e}");
            assert_eq!(z[3 * i], 0.0, "the preconditioner writes on the constrained DOF");
        }
        let op = Projected { a: &sprung, constrained: &now };
        let mut x = vec![0.0; n];
        let cg = CgSettings { rel_tol: 1e-8, max_iter: 500 };
        let st = pcg(&op, &mut pre, &noise, &mut x, cg, 0.0, &mut CgWorkspace::default());
        assert!(st.converged && st.rel_residual <= cg.rel_tol, "{st:?}");
    }

    /// A burst of captures (more than [`BURST_FRACTION`] of the DOFs constrained in one step)
    /// refreshes the kept hierarchy at once, though the refresh lag would put it on the
    /// worker; the same captures over two steps, each under it (and all under
    /// `CAPTURED_FRACTION`), keep it.
    #[test]
    fn a_burst_of_captures_refreshes_at_once_and_the_same_spread_over_steps_does_not() {
        use super::super::precond::BURST_FRACTION;
        let (a, rest) = system(1.0, 2.0);
        let n = 3 * a.nrows;
        let req = PrecondRequest { refresh_lag: 2, ..request(&rest) };
        // The first `k` DOFs constrained.
        let first = |k: usize| (0..n).map(|d| d < k).collect::<Vec<bool>>();
        let burst = (BURST_FRACTION * n as f64) as usize + 1;
        assert!((burst as f64) < 0.01 * n as f64, "{burst} of {n}: under the captured fraction");
        let mut pre = StepPreconditioner::default();
        assert_eq!(pre.prepare(&a, None, req).0, PrecondRebuild::Setup);
        assert_eq!(pre.prepare(&a, Some(&first(burst)), req).0, PrecondRebuild::Refreshed);
        let mut pre = StepPreconditioner::default();
        assert_eq!(pre.prepare(&a, None, req).0, PrecondRebuild::Setup);
        assert_eq!(pre.prepare(&a, Some(&first(burst / 2)), req).0, PrecondRebuild::Kept);
        assert_eq!(pre.prepare(&a, Some(&first(burst)), req).0, PrecondRebuild::Kept);
    }

    /// A refresh on the worker thread (or in parts) lands at the `lag`-th step after the one that asked for
    /// it, whatever the thread's timing, as the hierarchy that step's matrix refreshes to on
    /// this thread; until then the step goes on with the one it had, and a refresh in flight
    /// is not asked for again.
    #[test]
    fn a_refresh_on_the_worker_lands_after_its_lag_as_the_asking_steps_matrix_refreshes() {
        let rest = system(1.0, 2.0).1;
        let mats: Vec<BlockCsr> = [1.0, 30.0, 1e3, 3.0, 10.0, 100.0].iter().map(|&s| system(s, 0.5).0).collect();
        let r: Vec<f64> = (0..3 * mats[0].nrows).map(|i| ((i * 7919) % 1000) as f64 / 1000.0 - 0.5).collect();
        let apply = |pre: &mut dyn FnMut(&[f64], &mut [f64])| {
            let mut z = vec![0.0; r.len()];
            pre(&r, &mut z);
            z
        };
        let settings = AmgSettings::default();
        let of = |setup: &BlockCsr, refreshed: Option<&BlockCsr>| {
            let mut amg = Amg::new(setup, &rest, None, settings);
            if let Some(m) = refreshed {
                amg.refresh(m, None);
            }
            apply(&mut |r, z| {
                amg.apply(r, z);
            })
        };
        let req = PrecondRequest { refresh_every: 1, refresh_lag: 2, ..request(&rest) };
        // On the worker and in parts at each step: the same hierarchies to the bit.
        let run = |runner| {
            let mut pre = StepPreconditioner::default();
            let mut rebuilds = Vec::new();
            let mut z = Vec::new();
            for a in &mats {
                rebuilds.push(pre.prepare(a, None, PrecondRequest { refresh_runner: runner, ..req }).0);
                z.push(apply(&mut |r, z| {
                    pre.apply(r, z);
                }));
            }
            (rebuilds, z)
        };
        let (rebuilds, z) = run(RefreshRunner::Worker);
        assert!(run(RefreshRunner::InParts) == (rebuilds.clone(), z.clone()), "in parts as on the worker");
        use PrecondRebuild::{Kept, Refreshed, Setup};
        // Asked for at steps 2 and 4 (from their matrices), landed at steps 4 and 6.
        assert_eq!(rebuilds, [Setup, Kept, Kept, Refreshed, Kept, Refreshed]);
        let close = |x: &[f64], y: &[f64]| {
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            x.iter().zip(y).all(|(a, b)| (a - b).abs() <= 1e-12 * scale)
        };
        let setup = of(&mats[0], None);
        for (k, z) in z.iter().enumerate().take(3) {
            assert!(close(z, &setup), "step {}: the setup's hierarchy", k + 1);
        }
        let landed = of(&mats[0], Some(&mats[1]));
        assert!(close(&z[3], &landed) && close(&z[4], &landed), "steps 4 and 5: step 2's refresh");
        assert!(!close(&landed, &setup), "the refresh changes the cycle");
        // The second refresh ran on the hierarchy the first replaced: as a fresh copy's.
        assert!(close(&z[5], &of(&mats[0], Some(&mats[3]))), "step 6: step 4's refresh");
        // The same steps with the lag zero refresh at once.
        let mut now = StepPreconditioner::default();
        let at_once: Vec<_> =
            mats.iter().map(|a| now.prepare(a, None, PrecondRequest { refresh_lag: 0, ..req }).0).collect();
        assert_eq!(at_once, [Setup, Refreshed, Refreshed, Refreshed, Refreshed, Refreshed]);
    }

    /// A kept hierarchy that no longer fits the step's matrix (a region 1e4 times stiffer than
    /// when it was set up, nothing in the policy's triggers) stalls; past its budget the solve
    /// refreshes it and goes on, in fewer iterations than the kept one takes, to the same
    /// tolerance, and the step counts the refresh.
    #[test]
    fn a_solve_stalled_on_a_kept_hierarchy_refreshes_it_and_goes_on() {
        let (a1, rest) = system(1.0, 2.0);
        let (a2, _) = system(1e4, 0.5);
        let n = 3 * a1.nrows;
        let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 1000.0 - 0.5).collect();
        let cg = CgSettings { rel_tol: 1e-8, max_iter: 500 };
        let mut pre = StepPreconditioner::default();
        let mut ws = CgWorkspace::default();
        assert_eq!(pre.prepare(&a1, None, request(&rest)).0, PrecondRebuild::Setup);
        let mut x = vec![0.0; n];
        let (first, _) = step_pcg(&mut pre, &mut ws, &a1, &a1, None, &b, &mut x, cg, 0.0);
        assert!(first.converged, "{first:?}");
        let budget = (STALL_FACTOR * first.iterations).max(STALL_MIN_ITERATIONS);

        assert_eq!(pre.prepare(&a2, None, request(&rest)).0, PrecondRebuild::Kept);
        assert_eq!(pre.stall_budget(cg.max_iter), Some(budget));
        // The kept hierarchy as it is, without the budget.
        let mut kept = pre.clone();
        let mut x_kept = vec![0.0; n];
        let stale = pcg(&a2, &mut kept, &b, &mut x_kept, cg, 0.0, &mut CgWorkspace::default());
        assert!(stale.iterations > budget, "the stale hierarchy did not stall: {stale:?}, budget {budget}");

        let mut x = vec![0.0; n];
        let (st, refresh_ms) = step_pcg(&mut pre, &mut ws, &a2, &a2, None, &b, &mut x, cg, 0.0);
        println!(
            "first solve {} iterations; stale hierarchy {} iterations; with the stall refresh after {budget}: {} ({refresh_ms:.2} ms refresh)",
            first.iterations, stale.iterations, st.iterations
        );
        assert!(st.converged && st.rel_residual <= cg.rel_tol, "{st:?}");
        assert!(st.iterations < stale.iterations, "{} against {}", st.iterations, stale.iterations);
        assert_eq!(pre.rebuild(), PrecondRebuild::Refreshed);
        assert!(refresh_ms > 0.0);
        // The refreshed hierarchy's next solve has its own budget again.
        assert_eq!(pre.prepare(&a2, None, request(&rest)).0, PrecondRebuild::Kept);
        let mut x = vec![0.0; n];
        let (again, refresh_again) = step_pcg(&mut pre, &mut ws, &a2, &a2, None, &b, &mut x, cg, 0.0);
        assert!(again.converged && refresh_again == 0.0 && again.iterations <= budget, "{again:?}");
    }
}
