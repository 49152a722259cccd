//! The two boundary-condition paths agree, serial and parallel runs agree bit for bit, and the
//! rearranged path refuses partially constrained nodes.

mod common;

use common::{material, max_abs, max_diff, norm3, plane, pushed_box, settings, settings_with};
use fissure::solve::PreconditionerKind;
use fissure::step::StepError;
use fissure::{BoundaryPath, ConstraintGroup, Model, Motion, Simulator, StepReport};

const PUSH: Motion = Motion::Translate { velocity_m_per_s: [0.0, 0.0, -0.005] };

/// Runs `steps` steps of the pushed cube; returns positions after each step and the reports.
fn run_cube(
    n: usize,
    boundary: BoundaryPath,
    pre: PreconditionerKind,
    steps: usize,
) -> (Vec<Vec<f64>>, Vec<StepReport>) {
    let side = 0.04;
    let s = settings_with(0.02, 1e-12, 20_000, pre, boundary);
    let mut sim = pushed_box([n; 3], [side; 3], material(1000.0, 0.4), PUSH, s);
    let mut state = sim.rest_state();
    let mut xs = Vec::new();
    let mut reports = Vec::new();
    for _ in 0..steps {
        let r = sim.step(&mut state).expect("step");
        assert!(r.cg.converged, "{boundary:?} {pre:?}: {:?}", r.cg);
        xs.push(state.x.clone());
        reports.push(r);
    }
    (xs, reports)
}

#[test]
fn projected_and_rearranged_paths_agree_for_each_preconditioner() {
    let n = 5;
    let steps = 10;
    let rest = fissure::mesh::generate::cube(n, 0.04).rest.iter().flatten().copied().collect::<Vec<_>>();
    for pre in [PreconditionerKind::None, PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi] {
        let (xp, rp) = run_cube(n, BoundaryPath::Projected, pre, steps);
        let (xr, rr) = run_cube(n, BoundaryPath::Rearranged, pre, steps);
        let mut worst_x: f64 = 0.0;
        let mut worst_f: f64 = 0.0;
        for s in 0..steps {
            let disp: Vec<f64> = xp[s].iter().zip(&rest).map(|(x, x0)| x - x0).collect();
            let scale = max_abs(&disp);
            assert!(scale > 0.0);
            worst_x = worst_x.max(max_diff(&xp[s], &xr[s]) / scale);
            assert_eq!(rp[s].reactions.len(), rr[s].reactions.len());
            for (gp, gr) in rp[s].reactions.iter().zip(&rr[s].reactions) {
                assert_eq!(gp.name, gr.name);
                let fscale = norm3(gp.force_n);
                assert!(fscale > 0.0, "group {} carries no force", gp.name);
                let d = norm3(std::array::from_fn(|k| gp.force_n[k] - gr.force_n[k]));
                worst_f = worst_f.max(d / fscale);
                let tscale = norm3(gp.torque_n_m).max(fscale * 0.04);
                let dt = norm3(std::array::from_fn(|k| gp.torque_n_m[k] - gr.torque_n_m[k]));
                assert!(dt <= 1e-8 * tscale, "{pre:?} step {s} {}: torque", gp.name);
            }
            assert_eq!(rp[s].constrained_dofs, rr[s].constrained_dofs);
        }
        let last = rp.last().expect("steps");
        println!(
            "{pre:?}: projected vs rearranged over {steps} steps: max position difference {worst_x:.3e} \
             (relative to max displacement), max reaction difference {worst_f:.3e} (relative); \
             final top reaction {:?} N, CG its projected {} / rearranged {}",
            common::reaction(last, "top"),
            last.cg.iterations,
            rr.last().expect("steps").cg.iterations
        );
        assert!(worst_x <= 1e-8, "{pre:?}: positions differ by {worst_x:e}");
        assert!(worst_f <= 1e-8, "{pre:?}: reactions differ by {worst_f:e}");
    }
}

/// Positions after each step, the final matrix values and the reports, in a pool of `threads`.
fn run_in_pool(threads: usize) -> (Vec<Vec<f64>>, Vec<[f64; 9]>, Vec<StepReport>) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    pool.install(|| {
        // 11^3 = 1,331 nodes and 5,000 tetrahedra: above the parallel split thresholds.
        let s = settings(0.02, 1e-8, 2000);
        let mut sim = pushed_box([11; 3], [0.04; 3], material(1000.0, 0.4), PUSH, s);
        let mut state = sim.rest_state();
        let mut xs = Vec::new();
        let mut reports = Vec::new();
        for _ in 0..4 {
            reports.push(sim.step(&mut state).expect("step"));
            xs.push(state.x.clone());
        }
        (xs, sim.matrix().values.clone(), reports)
    })
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn serial_and_parallel_runs_are_bitwise_identical() {
    let (x1, k1, r1) = run_in_pool(1);
    assert!(k1.iter().flatten().any(|&v| v != 0.0), "matrix is empty");
    for threads in [2, 3] {
        let (xk, kk, rk) = run_in_pool(threads);
        let k_same = k1.len() == kk.len() && k1.iter().zip(&kk).all(|(a, b)| bits(a.as_slice()) == bits(b.as_slice()));
        let x_same = x1.iter().zip(&xk).all(|(a, b)| bits(a) == bits(b));
        let r_same = r1.iter().zip(&rk).all(|(a, b)| {
            a.cg.iterations == b.cg.iterations
                && a.cg.rel_residual.to_bits() == b.cg.rel_residual.to_bits()
                && a.reactions.iter().zip(&b.reactions).all(|(g, h)| bits(&g.force_n) == bits(&h.force_n))
        });
        let dx = x1.iter().zip(&xk).map(|(a, b)| max_diff(a, b)).fold(0.0, f64::max);
        println!(
            "1 vs {threads} threads: {} matrix blocks identical: {k_same}; positions after {} steps \
             identical: {x_same} (max difference {dx:e}); CG iterations and reactions identical: {r_same} \
             (CG its per step {:?})",
            k1.len(),
            x1.len(),
            r1.iter().map(|r| r.cg.iterations).collect::<Vec<_>>()
        );
        assert!(k_same, "matrix differs between 1 and {threads} threads");
        assert!(x_same, "positions differ between 1 and {threads} threads");
        assert!(r_same, "reports differ between 1 and {threads} threads");
    }
}

#[test]
fn rearranged_path_rejects_partial_constraints() {
    let (side, n) = (0.04, 4);
    let build = |boundary: BoundaryPath| {
        let mesh = fissure::mesh::generate::cube(n, side);
        let model = Model::new(mesh, vec![material(1000.0, 0.4)]).expect("model");
        let roller = plane(&model.mesh, 2, 0.0);
        let top = plane(&model.mesh, 2, side);
        let groups = vec![
            ConstraintGroup::new("roller", roller.clone(), Motion::Fixed).with_axes([false, false, true]),
            ConstraintGroup::new("top", top, PUSH),
        ];
        let mut s = settings(0.02, 1e-8, 1000);
        s.boundary = boundary;
        (Simulator::new(model, groups, s).expect("simulator"), roller)
    };

    let (mut sim, roller) = build(BoundaryPath::Rearranged);
    let mut state = sim.rest_state();
    let before = state.clone();
    match sim.step(&mut state) {
        Err(StepError::PartialConstraint { node }) => {
            println!("rearranged step on a roller: PartialConstraint at node {node}");
            assert!(roller.contains(&(node as u32)), "node {node} is not a roller node");
        }
        other => panic!("expected PartialConstraint, got {other:?}"),
    }
    assert_eq!(state, before, "a refused step changed the state");
    match sim.solve_static(&mut state, 5, 1e-8) {
        Err(StepError::PartialConstraint { node }) => {
            println!("rearranged static solve on a roller: PartialConstraint at node {node}");
            assert!(roller.contains(&(node as u32)));
        }
        other => panic!("expected PartialConstraint from solve_static, got {other:?}"),
    }

    // The same scene is fine on the projected path.
    let (mut sim, _) = build(BoundaryPath::Projected);
    let mut state = sim.rest_state();
    let r = sim.step(&mut state).expect("projected path handles a roller");
    assert!(r.cg.converged);
    // Whole-node constraints are fine on the rearranged path.
    let mut sim = pushed_box(
        [n; 3],
        [side; 3],
        material(1000.0, 0.4),
        PUSH,
        settings_with(0.02, 1e-8, 1000, PreconditionerKind::BlockJacobi, BoundaryPath::Rearranged),
    );
    let mut state = sim.rest_state();
    sim.step(&mut state).expect("rearranged path with whole-node groups");
}
