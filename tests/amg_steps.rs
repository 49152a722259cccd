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
fn blunt_dissection_with_multigrid_matches_block_jacobi_and_refreshes_on_fracture() {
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
    // Set up once, at the first step; refreshed after every step that removed elements.
    let setups: Vec<u64> =
        amg.iter().filter(|r| r.step.precond_rebuild == PrecondRebuild::Setup).map(|r| r.step.step).collect();
    assert_eq!(setups, [1]);
    for w in amg.windows(2) {
        if w[0].removed_elements > 0 {
            assert_ne!(
                w[1].step.precond_rebuild,
                PrecondRebuild::Kept,
                "step {}: refreshed after fracture",
                w[1].step.step
            );
        }
    }
    // Block Jacobi keeps nothing between steps.
    assert!(bj.iter().all(|r| r.step.precond_rebuild == PrecondRebuild::Kept));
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

/// `auto` is block Jacobi on every size and backend: multigrid's default hierarchy leaves weakly
/// attached pieces of the real hemisphere millimetres off at a converged residual
/// ([`PreconditionerKind::for_cpu`]'s measurement); `amg` by name is still multigrid.
#[test]
fn auto_picks_block_jacobi_and_multigrid_only_by_name() {
    let auto = PreconditionerKind::Auto;
    assert_eq!(StepSettings::default().preconditioner, auto, "auto is the default");
    for n in [1, 4_725, 9_356, 100_000] {
        assert_eq!(auto.for_cpu(n), PreconditionerKind::BlockJacobi, "{n} nodes");
    }
    assert_eq!(auto.for_gpu(), PreconditionerKind::BlockJacobi);
    for k in
        [PreconditionerKind::None, PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi, PreconditionerKind::Amg]
    {
        assert_eq!((k.for_cpu(100_000), k.for_cpu(1), k.for_gpu()), (k, k, k), "{k:?} is itself");
    }
    // The 4,725-node scene runs block Jacobi under auto: nothing kept between steps.
    let reports = blunt_dissection(auto, 1e-6, 3);
    assert!(reports.iter().all(|r| r.step.precond_rebuild == PrecondRebuild::Kept));
}
