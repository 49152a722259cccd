//! The multigrid preconditioner in running scenes (`preconditioner = "amg"`): the same forces
//! and the same fracture as block Jacobi at a tight tolerance, far fewer iterations, the
//! hierarchy set up once and refreshed when elements break, its phases timed in the report,
//! on both boundary paths (the GPU's refusal is in `tests/gpu.rs`).

use fissure::backend::BackendKind;
use fissure::pipeline::{ScenePipeline, SceneReport};
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::step::{BoundaryPath, PrecondRebuild, StepSettings};

/// `steps` steps of the blunt-dissection scene at `rel_tol` with `pre`.
fn blunt_dissection(pre: PreconditionerKind, rel_tol: f64, steps: usize) -> Vec<SceneReport> {
    let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
    spec.settings.preconditioner = pre;
    spec.settings.rel_tol = rel_tol;
    let (mut pipeline, fallback) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    assert!(fallback.is_none());
    (0..steps).map(|_| pipeline.step().expect("step")).collect()
}

fn median(mut v: Vec<usize>) -> usize {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn blunt_dissection_with_multigrid_matches_block_jacobi_and_takes_fracture_into_the_hierarchy() {
    // 70 steps: the spatulas are in contact from about step 10, elements break from about 43.
    let steps = 70;
    // 1e-10: the blades' contact nodes slide, held by stiff normal springs (1000 times their own
    // stiffness), which multiply the system's condition number; at 1e-8 the two solves' forces
    // differ by more than 1e-5 of the peak.
    let bj = blunt_dissection(PreconditionerKind::BlockJacobi, 1e-10, steps);
    let amg = blunt_dissection(PreconditionerKind::Amg, 1e-10, steps);
    let peak = bj
        .iter()
        .flat_map(|r| r.step.reactions.iter().filter(|g| g.name.starts_with("spatula")))
        .map(|g| g.force_n.iter().map(|f| f * f).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(peak > 1e-3, "the spatulas push (peak {peak:e} N)");
    let mut removals = 0;
    for (a, b) in amg.iter().zip(&bj) {
        let k = a.step.step;
        assert!(a.step.cg.converged && b.step.cg.converged, "step {k}: {:?} {:?}", a.step.cg, b.step.cg);
        // (Steps at rest, or nearly, converge on the absolute floor, and say so.)
        assert!(
            a.step.cg.floor_limited || a.step.cg.rel_residual <= 1e-10,
            "step {k}: the reported residual is the true one, within tolerance: {:?}",
            a.step.cg
        );
        assert_eq!(a.removed_elements, b.removed_elements, "step {k}: the same elements break");
        removals += a.removed_elements;
        for (ga, gb) in a.step.reactions.iter().zip(&b.step.reactions) {
            for c in 0..3 {
                let d = (ga.force_n[c] - gb.force_n[c]).abs();
                assert!(d <= 1e-5 * peak, "step {k} {}: force {:e} vs {:e}", ga.name, ga.force_n[c], gb.force_n[c]);
            }
        }
    }
    assert!(removals > 0, "the run reaches fracture");
    let (it_amg, it_bj) = (
        median(amg.iter().map(|r| r.step.cg.iterations).collect()),
        median(bj.iter().map(|r| r.step.cg.iterations).collect()),
    );
    assert!(4 * it_amg < it_bj, "median iterations: multigrid {it_amg}, block Jacobi {it_bj}");
    // Set up once, at the first step; after every step that removed elements the hierarchy
    // takes them out (updated) or is refreshed (by the policy); updated only then.
    let setups: Vec<u64> =
        amg.iter().filter(|r| r.step.precond_rebuild == PrecondRebuild::Setup).map(|r| r.step.step).collect();
    assert_eq!(setups, [1]);
    let mut updates = 0;
    for w in amg.windows(2) {
        let rebuild = w[1].step.precond_rebuild;
        if w[0].removed_elements > 0 {
            assert_ne!(rebuild, PrecondRebuild::Kept, "step {}: the removal reaches the hierarchy", w[1].step.step);
        } else {
            assert_ne!(rebuild, PrecondRebuild::Updated, "step {}: updated with nothing removed", w[1].step.step);
        }
        updates += usize::from(rebuild == PrecondRebuild::Updated);
    }
    assert!(updates > 0, "removals between refreshes are taken out of the hierarchy");
    // Block Jacobi keeps nothing between steps.
    assert!(bj.iter().all(|r| r.step.precond_rebuild == PrecondRebuild::Kept));
}

/// Heavy fracture (the stability check's variant: every threshold divided by 10) removes
/// thousands of elements and orphans hundreds of nodes; the hierarchy that takes them out of
/// itself stays a positive definite preconditioner: every step converges. (Before the
/// pseudo-inverse of the diagonal blocks rounding left of removed stiffness, 13 of these 100
/// steps broke down.)
#[test]
fn multigrid_takes_heavy_fracture_out_of_its_hierarchy_and_every_step_converges() {
    let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
    for m in &mut spec.model.materials {
        m.fracture_threshold_pa = m.fracture_threshold_pa.map(|t| t / 10.0);
    }
    spec.settings.preconditioner = PreconditionerKind::Amg;
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let (mut updated, mut orphans, mut removed) = (0, 0, 0);
    for _ in 0..100 {
        let r = pipeline.step().expect("step");
        assert!(r.step.cg.converged && !r.step.cg.breakdown, "step {}: {:?}", r.step.step, r.step.cg);
        updated += usize::from(r.step.precond_rebuild == PrecondRebuild::Updated);
        orphans = r.orphan_nodes;
        removed = r.removed_total;
    }
    println!("heavy fracture: {removed} elements removed, {orphans} orphan nodes, {updated} updates");
    assert!(removed > 2000 && orphans > 100 && updated > 30, "{removed} removed, {orphans} orphans, {updated} updates");
}

#[test]
fn multigrid_on_the_rearranged_path_gives_the_projected_answer() {
    let problem = CubeProblem { nodes: [7; 3], ..Default::default() };
    let run = |boundary| {
        let settings = StepSettings {
            preconditioner: PreconditionerKind::Amg,
            boundary,
            rel_tol: 1e-10,
            amg_refresh_every: 2,
            // Refreshes at once, so that the schedule shows in the steps they are due.
            amg_refresh_lag: 0,
            ..Default::default()
        };
        let mut sim = problem.build(settings).expect("cube");
        let mut state = sim.rest_state();
        let reports: Vec<_> = (0..5).map(|_| sim.step(&mut state).expect("step")).collect();
        (state.x, reports)
    };
    let (xp, rp) = run(BoundaryPath::Projected);
    let (xr, rr) = run(BoundaryPath::Rearranged);
    let scale = xp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = xp.iter().zip(&xr).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(diff <= 1e-8 * scale, "positions differ by {diff:e}");
    for r in rp.iter().chain(&rr) {
        assert!(r.cg.converged && r.cg.iterations > 0 && r.cg.iterations < 20, "{:?}", r.cg);
    }
    // Refreshed on the schedule (every 2 steps), set up once.
    let rebuilds: Vec<PrecondRebuild> = rp.iter().map(|r| r.precond_rebuild).collect();
    use PrecondRebuild::{Kept, Refreshed, Setup};
    assert_eq!(rebuilds, [Setup, Kept, Refreshed, Kept, Refreshed]);
}

/// `auto` is multigrid on the CPU where the tissue can break (at the same tolerance block
/// Jacobi's error changes which elements break: [`PreconditionerKind::for_cpu`]'s measurement)
/// and block Jacobi elsewhere and on the GPU; a kind named is itself.
#[test]
fn auto_picks_multigrid_where_the_tissue_breaks_and_block_jacobi_elsewhere() {
    let auto = PreconditionerKind::Auto;
    assert_eq!(StepSettings::default().preconditioner, auto, "auto is the default");
    for n in [1, 4_725, 9_356, 100_000] {
        assert_eq!(auto.for_cpu(n, false), PreconditionerKind::BlockJacobi, "{n} nodes");
        assert_eq!(auto.for_cpu(n, true), PreconditionerKind::Amg, "{n} nodes, fracture");
    }
    assert_eq!(auto.for_gpu(), PreconditionerKind::BlockJacobi);
    for k in
        [PreconditionerKind::None, PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi, PreconditionerKind::Amg]
    {
        for fracture in [false, true] {
            assert_eq!((k.for_cpu(100_000, fracture), k.for_cpu(1, fracture), k.for_gpu()), (k, k, k), "{k:?}");
        }
    }
    // The blunt dissection (it breaks) runs multigrid under auto: set up once, then kept.
    let reports = blunt_dissection(auto, 1e-6, 3);
    let rebuilds: Vec<PrecondRebuild> = reports.iter().map(|r| r.step.precond_rebuild).collect();
    assert_eq!(rebuilds, [PrecondRebuild::Setup, PrecondRebuild::Kept, PrecondRebuild::Kept]);
    // The same block without fracture thresholds runs block Jacobi: nothing kept between steps.
    let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
    for m in &mut spec.model.materials {
        m.fracture_threshold_pa = None;
    }
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    for _ in 0..3 {
        assert_eq!(pipeline.step().expect("step").step.precond_rebuild, PrecondRebuild::Kept);
    }
}

/// Solves for other right-hand sides between steps (the haptics' condensed stiffness through
/// `solve_many`) leave the multigrid steps as they were, bit for bit: only a step's own solve
/// ages the kept hierarchy and refreshes it on the schedule or after a fracture. 60 steps of the
/// blunt dissection at a refresh every 4 steps, extra solves after every step from step 30.
#[test]
fn solves_between_steps_leave_the_multigrid_steps_as_they_were() {
    let build = || {
        let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
        spec.settings.preconditioner = PreconditionerKind::Amg;
        spec.settings.amg_refresh_every = 4;
        ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline").0
    };
    let (mut with, mut without) = (build(), build());
    let n3 = 3 * with.backend().model().num_nodes();
    let mut rng = fissure::mesh::generate::SplitMix64(5);
    let mut solved = 0;
    for k in 0..60 {
        let (a, b) = (with.step().expect("step"), without.step().expect("step"));
        assert_eq!(a.step.precond_rebuild, b.step.precond_rebuild, "step {}: rebuild", k + 1);
        assert_eq!(a.step.cg, b.step.cg, "step {}: solve", k + 1);
        if k >= 30 {
            let rhs: Vec<Vec<f64>> = (0..3).map(|_| (0..n3).map(|_| rng.next_f64() - 0.5).collect()).collect();
            let out = with.backend_mut().solve_many(&rhs, Some(1e-6), None).expect("solve_many");
            assert!(out.iter().all(|o| o.cg.converged), "{:?}", out.iter().map(|o| &o.cg).collect::<Vec<_>>());
            solved += out.len();
        }
    }
    assert_eq!(solved, 90);
    assert_eq!(with.positions().expect("x"), without.positions().expect("x"), "the same state");
}

/// The first step's hierarchy set up ahead of it (at scene load) gives that step and the ones
/// after it the results of a hierarchy set up in the step, to the bit, refreshes on the worker
/// included (their copy made ahead too); the first step reports the setup. So it does where
/// the groups, the element mask or the refreshes' lag differ, or a static solve comes first:
/// the first step then sets a hierarchy up afresh.
#[test]
fn a_hierarchy_set_up_at_load_gives_the_steps_of_one_set_up_in_the_first_step() {
    use fissure::constraints::{ConstraintGroup, Motion};
    let problem = CubeProblem { nodes: [7; 3], ..Default::default() };
    let base = StepSettings {
        preconditioner: PreconditionerKind::Amg,
        rel_tol: 1e-10,
        amg_refresh_every: 2,
        amg_refresh_lag: 1,
        ..Default::default()
    };
    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Before {
        Nothing,
        Group,
        Mask,
        Static,
    }
    let run = |ahead: bool, before: Before, settings: StepSettings| {
        let mut sim = problem.build(settings).expect("cube");
        let mut state = sim.rest_state();
        if ahead {
            let prepared = sim.prepare_first_step(&state, true).expect("prepared");
            assert!(prepared.is_some(), "multigrid on the projected path is set up ahead");
            assert!(sim.prepare_first_step(&state, true).expect("again").is_none(), "once");
        }
        match before {
            Before::Nothing => {}
            Before::Group => {
                // A side column held after the setup: DOFs the hierarchy holds free.
                let rest = &sim.model.mesh.rest;
                let side: Vec<u32> = (0..rest.len() as u32)
                    .filter(|&n| rest[n as usize][0] == 0.0 && rest[n as usize][1] == 0.0)
                    .collect();
                assert!(!side.is_empty());
                sim.groups.push(ConstraintGroup::new("side", side, Motion::Fixed));
            }
            Before::Mask => {
                let mut active = vec![1.0; sim.model.num_tets()];
                active[0] = 0.0;
                sim.set_active(&active);
            }
            Before::Static => {
                let mut at_rest = sim.rest_state();
                sim.solve_static(&mut at_rest, 1, 1e-8).expect("static");
            }
        }
        let reports: Vec<_> = (0..8).map(|_| sim.step(&mut state).expect("step")).collect();
        (state.x, reports)
    };
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    // The first entry where two position vectors differ in their bits (`None`: none).
    let first_difference = |a: &[f64], b: &[f64]| {
        (a.len() != b.len())
            .then_some(a.len().min(b.len()))
            .or_else(|| a.iter().zip(b).position(|(x, y)| x.to_bits() != y.to_bits()))
    };
    let lag0 = StepSettings { amg_refresh_lag: 0, ..base };
    for (before, settings) in [
        (Before::Nothing, base),
        (Before::Nothing, lag0),
        (Before::Group, base),
        (Before::Mask, base),
        (Before::Static, base),
    ] {
        let (x_ahead, r_ahead) = run(true, before, settings);
        let (x_in, r_in) = run(false, before, settings);
        let case = format!("{before:?}, lag {}", settings.amg_refresh_lag);
        if before != Before::Static {
            assert_eq!(r_ahead[0].precond_rebuild, PrecondRebuild::Setup, "{case}: the first step reports the setup");
        }
        assert!(r_in.iter().any(|r| r.precond_rebuild == PrecondRebuild::Refreshed), "{case}: refreshes ran");
        assert_eq!(first_difference(&x_ahead, &x_in), None, "{case}: the final positions, to the bit");
        assert_eq!(r_ahead.len(), r_in.len());
        for (a, b) in r_ahead.iter().zip(&r_in) {
            assert_eq!(a.precond_rebuild, b.precond_rebuild, "{case}: step {}", a.step);
            assert_eq!(a.cg.iterations, b.cg.iterations, "{case}: step {}", a.step);
            assert_eq!(a.cg.rel_residual.to_bits(), b.cg.rel_residual.to_bits(), "{case}: step {}", a.step);
            assert_eq!(a.reactions.len(), b.reactions.len());
            for (ga, gb) in a.reactions.iter().zip(&b.reactions) {
                assert_eq!(bits(&ga.force_n), bits(&gb.force_n), "{case}: step {} {}", a.step, ga.name);
            }
        }
    }
    // A scene's pipeline sets its multigrid up at load; with block inverses there is nothing to.
    for (pre, ahead) in [(PreconditionerKind::Amg, true), (PreconditionerKind::BlockJacobi, false)] {
        let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
        spec.settings.preconditioner = pre;
        let (pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
        assert_eq!(pipeline.prepared_ms().is_some(), ahead, "{pre:?}");
    }
}

/// A refresh with a lag runs on a worker thread or in parts on the step's threads (the default
/// where the step's pool has every core): the blunt dissection through its first fracture
/// and the refreshes after it gives the same steps to the bit either way, and refreshes land.
#[test]
fn refreshes_in_parts_give_the_steps_of_refreshes_on_the_worker() {
    use fissure::step::RefreshRunner;
    let run = |runner| {
        let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
        spec.settings.preconditioner = PreconditionerKind::Amg;
        spec.settings.amg_refresh_runner = runner;
        let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
        let reports: Vec<SceneReport> = (0..80).map(|_| pipeline.step().expect("step")).collect();
        (pipeline.positions().expect("positions").into_owned(), reports)
    };
    let (x_worker, worker) = run(RefreshRunner::Worker);
    let (x_parts, parts) = run(RefreshRunner::InParts);
    let landed = worker.iter().filter(|r| r.step.precond_rebuild == PrecondRebuild::Refreshed).count();
    assert!(landed >= 2, "refreshes landed: {landed}");
    assert!(worker.iter().any(|r| r.removed_elements > 0), "elements broke");
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert!(bits(&x_worker) == bits(&x_parts), "the final positions, to the bit");
    for (a, b) in worker.iter().zip(&parts) {
        let s = a.step.step;
        assert_eq!(a.step.precond_rebuild, b.step.precond_rebuild, "step {s}");
        assert_eq!(a.step.cg.iterations, b.step.cg.iterations, "step {s}");
        assert_eq!(a.step.cg.rel_residual.to_bits(), b.step.cg.rel_residual.to_bits(), "step {s}");
        assert_eq!(a.removed_elements, b.removed_elements, "step {s}");
    }
}
