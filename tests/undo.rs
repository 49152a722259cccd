//! A step undone and solved again with other boundary conditions (a contact release): the CPU
//! backend reuses the undone step's element phase and assembly, taking its sliding springs off
//! the matrix and the right-hand side, and gives the step a fresh assembly gives.

mod common;

use fissure::constraints::SlidingNode;
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::{Backend, CpuBackend, StepReport, StepSettings};

/// The cube pushed from the top, its top nodes held instead by springs 1000 times the tissue's
/// stiffness against a plane 0.3 mm below them (as under a spatula), the first `n` of them.
fn pressed_cube() -> (CpuBackend, impl Fn(usize) -> Vec<fissure::ConstraintGroup>) {
    let settings = StepSettings {
        preconditioner: PreconditionerKind::Amg,
        rel_tol: 1e-9,
        max_iter: 500,
        ..StepSettings::default()
    };
    let mut sim = CubeProblem { nodes: [7, 7, 9], ..CubeProblem::default() }.build(settings).expect("scene");
    let top = std::mem::take(&mut sim.groups[1].nodes);
    let rest = sim.model.mesh.rest.clone();
    let groups = sim.groups.clone();
    let k = 1000.0 * 1000.0 * 0.006;
    let with = move |n: usize| {
        let mut g = groups.clone();
        g[1].sliding = top[..n]
            .iter()
            .map(|&node| SlidingNode {
                node,
                anchor_m: std::array::from_fn(|c| rest[node as usize][c] - if c == 2 { 3e-4 } else { 0.0 }),
                normal: [0.0, 0.0, 1.0],
                stiffness_n_per_m: k,
                friction_n: [0.0; 3],
            })
            .collect();
        g
    };
    (CpuBackend::new(sim), with)
}

/// Three steps with the groups `plan[0]`, the third undone and solved again with each of the
/// others in turn (undone again before each but the first); `fresh`: the mask set again after
/// each undo (what a changed mask does), so that each re-solve assembles afresh.
fn solved_again(fresh: bool, plan: &[Vec<fissure::ConstraintGroup>]) -> (CpuBackend, StepReport) {
    let (mut b, _) = pressed_cube();
    b.set_groups(plan[0].clone()).expect("groups");
    b.keep_undo(true);
    let mut report = StepReport::default();
    for _ in 0..3 {
        report = b.step().expect("step");
    }
    for groups in &plan[1..] {
        b.undo_step().expect("undo");
        if fresh {
            let ones = vec![1.0; b.model().num_tets()];
            b.set_active(&ones).expect("mask");
        }
        b.set_groups(groups.clone()).expect("groups");
        report = b.step().expect("step again");
    }
    (b, report)
}

/// The reused and the fresh re-solve agree, far inside the solve's tolerance.
fn assert_same(reused: &CpuBackend, fresh: &CpuBackend) -> f64 {
    let motion =
        common::max_abs(&fresh.state.x.iter().zip(fresh.sim.model.rest_flat()).map(|(x, r)| x - r).collect::<Vec<_>>());
    let dx = common::max_diff(&reused.state.x, &fresh.state.x);
    let dv = common::max_diff(&reused.state.v, &fresh.state.v);
    println!("max |x - rest| {motion:.3e} m; reused vs fresh: x {dx:.3e} m, v {dv:.3e} m/s");
    assert!(dx <= 1e-8 * motion, "{dx:e} of {motion:e}");
    assert!(dv <= 1e-8 * common::max_abs(&fresh.state.v), "{dv:e}");
    dx
}

#[test]
fn a_step_solved_again_reuses_its_assembly_and_gives_the_fresh_steps_answer() {
    let groups = pressed_cube().1;
    let plan = [groups(49), groups(20)];
    let ((reused, r), (fresh, f)) = (solved_again(false, &plan), solved_again(true, &plan));
    // The reused step ran no element phase; the fresh one did.
    assert_eq!(r.phases.element_ms, 0.0);
    assert!(f.phases.element_ms > 0.0);
    assert_eq!((r.sliding_nodes, f.sliding_nodes), (20, 20));
    assert_eq!(r.inverted_elements, f.inverted_elements);
    assert!(r.cg.converged && f.cg.converged);
    // The same answer: the fresh element phase starts from the rotations the first one left
    // (converged to 1e-13), so the two agree to about that, far inside the solve's 1e-9. With
    // the first solve's 49 springs left on the matrix, the 29 released nodes would stay on the
    // plane: the positions differ by about a third of the cube's motion then (measured).
    assert_same(&reused, &fresh);
    // And the reaction the released step reports is the fresh one's.
    let (fr, ff) = (common::reaction(&r, "top"), common::reaction(&f, "top"));
    assert!((0..3).all(|k| (fr[k] - ff[k]).abs() <= 1e-8 * common::norm3(ff)), "{fr:?} vs {ff:?}");
}

/// Solved again twice (releases in two rounds), the first solve with one node held by two
/// springs (groups set by hand may do so): each round takes off what the one before added.
#[test]
fn a_step_solved_again_twice_with_a_node_sliding_twice_takes_every_spring_off() {
    let groups = pressed_cube().1;
    let mut first = groups(49);
    let twice = first[1].sliding[0];
    first[1]
        .sliding
        .push(fissure::constraints::SlidingNode { stiffness_n_per_m: 3.0 * twice.stiffness_n_per_m, ..twice });
    let plan = [first, groups(30), groups(20)];
    let ((reused, r), (fresh, f)) = (solved_again(false, &plan), solved_again(true, &plan));
    assert_eq!((r.phases.element_ms, r.sliding_nodes), (0.0, 20));
    assert!(f.phases.element_ms > 0.0);
    assert_same(&reused, &fresh);
}

/// Without the undo, nothing is reused: two steps in a row from different states each run
/// their element phase.
#[test]
fn only_an_undone_step_is_reused() {
    let (mut b, groups) = pressed_cube();
    b.set_groups(groups(49)).expect("groups");
    b.keep_undo(true);
    for _ in 0..2 {
        assert!(b.step().expect("step").phases.element_ms > 0.0);
    }
}
