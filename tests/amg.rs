//! Smoothed-aggregation AMG ([`fissure::solve::amg`]) as the preconditioner of projected CG, on
//! system matrices taken from running scenes: the V-cycle is symmetric and positive, PCG with it
//! reaches the tolerance in the true residual, keeps the constrained DOFs at zero and agrees
//! with the block-Jacobi solution, and a numeric refresh gives the hierarchy a full setup
//! would (same aggregates, same values).

use fissure::backend::BackendKind;
use fissure::mesh::generate::SplitMix64;
use fissure::pipeline::ScenePipeline;
use fissure::scenes::CubeProblem;
use fissure::solve::amg::{Amg, AmgSettings, Smoother};
use fissure::solve::{
    BlockDiagonal, CgSettings, CgWorkspace, LinearOperator, Preconditioner, PreconditionerKind, Projected, dot, norm,
    pcg,
};
use fissure::sparse::BlockCsr;
use fissure::step::StepSettings;

const SMOOTHERS: [Smoother; 3] = [Smoother::JACOBI, Smoother::CHEBYSHEV, Smoother::GAUSS_SEIDEL];

/// A system matrix, its constraint mask and the rest positions of its nodes.
struct System {
    a: BlockCsr,
    mask: Vec<bool>,
    rest: Vec<[f64; 3]>,
}

/// The cube benchmark (9^3 nodes, base fixed, top pushed) after `steps` steps.
fn cube(steps: usize) -> System {
    let problem = CubeProblem { nodes: [9; 3], ..Default::default() };
    let mut sim = problem.build(StepSettings::default()).expect("cube builds");
    let mut state = sim.rest_state();
    for _ in 0..steps {
        sim.step(&mut state).expect("step");
    }
    System { a: sim.matrix().clone(), mask: sim.constrained_dofs().to_vec(), rest: sim.model.mesh.rest.clone() }
}

/// The blunt-dissection scene (4,725 nodes, spatulas in contact) after `steps` steps.
fn blunt_dissection(steps: usize) -> System {
    let mut spec = fissure::scenes::blunt_dissection(1.0).expect("scene builds");
    // Sticking blades: their contact nodes are constrained DOFs (the projected system).
    for i in &mut spec.instruments {
        i.friction = fissure::contact::Friction::Sticking;
    }
    let rest = spec.model.mesh.rest.clone();
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    for _ in 0..steps {
        pipeline.step().expect("step");
    }
    let (a, mask) = pipeline.backend().system_matrix().expect("the CPU keeps its matrix");
    System { a: a.clone(), mask: mask.to_vec(), rest }
}

fn random(n: usize, mask: &[bool], seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64(seed);
    (0..n).map(|d| if mask[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect()
}

/// `|b - P A P x| / |b|`, recomputed.
fn true_residual(s: &System, b: &[f64], x: &[f64]) -> f64 {
    let mut ax = vec![0.0; b.len()];
    Projected { a: &s.a, constrained: &s.mask }.apply(x, &mut ax);
    let r: Vec<f64> = b.iter().zip(&ax).map(|(b, ax)| b - ax).collect();
    norm(&r) / norm(b)
}

/// PCG from zero to `tol` with `pre`; returns the solution and the iterations.
fn solve(s: &System, pre: &mut impl Preconditioner, b: &[f64], tol: f64) -> (Vec<f64>, usize) {
    let op = Projected { a: &s.a, constrained: &s.mask };
    let mut x = vec![0.0; b.len()];
    let st = pcg(&op, pre, b, &mut x, CgSettings { rel_tol: tol, max_iter: 2000 }, 0.0, &mut CgWorkspace::default());
    assert!(st.converged && !st.breakdown, "{st:?}");
    (x, st.iterations)
}

fn block_jacobi(s: &System) -> BlockDiagonal {
    let mut pre = BlockDiagonal::default();
    pre.update(PreconditionerKind::BlockJacobi, s.a.diagonal_blocks().into_iter(), Some(&s.mask));
    pre
}

/// Checks PCG with AMG against the tolerance and block Jacobi on `s`.
fn check_pcg(s: &System, settings: AmgSettings) {
    let n = 3 * s.a.nrows;
    let b = random(n, &s.mask, 7);
    let tol = 1e-8;
    let (x_bj, it_bj) = solve(s, &mut block_jacobi(s), &b, tol);
    for smoother in SMOOTHERS {
        let mut amg = Amg::new(&s.a, &s.rest, Some(&s.mask), AmgSettings { smoother, ..settings });
        let (x, it) = solve(s, &mut amg, &b, tol);
        let res = true_residual(s, &b, &x);
        assert!(res <= tol * (1.0 + 1e-6), "{smoother:?}: true residual {res:e}");
        assert!(s.mask.iter().zip(&x).all(|(&m, &v)| !m || v == 0.0), "{smoother:?}: constrained DOFs stay zero");
        // Both solutions are within cond(A) tol of the exact one.
        let diff: Vec<f64> = x.iter().zip(&x_bj).map(|(a, b)| a - b).collect();
        let rel = norm(&diff) / norm(&x_bj);
        assert!(rel < 1e-5, "{smoother:?}: differs from block Jacobi by {rel:e}");
        assert!(it < it_bj, "{smoother:?}: {it} AMG iterations, {it_bj} block-Jacobi");
    }
}

#[test]
fn vcycle_is_symmetric_and_positive_for_each_smoother() {
    let s = cube(2);
    let n = 3 * s.a.nrows;
    // A small coarsest level, so that the cycle has three levels.
    let settings = AmgSettings { max_coarse_dofs: 60, ..Default::default() };
    for (mask, name) in [(Some(&s.mask[..]), "projected"), (None, "unconstrained")] {
        let free = mask.map_or_else(|| vec![false; n], <[bool]>::to_vec);
        for smoother in SMOOTHERS {
            let mut amg = Amg::new(&s.a, &s.rest, mask, AmgSettings { smoother, ..settings });
            assert!(amg.levels().len() >= 3, "{:?}", amg.levels());
            assert!(amg.coarse_is_cholesky());
            for seed in 0..4 {
                let (u, v) = (random(n, &free, 2 * seed), random(n, &free, 2 * seed + 1));
                let (mut mu, mut mv) = (vec![0.0; n], vec![0.0; n]);
                amg.vcycle(&u, &mut mu);
                amg.vcycle(&v, &mut mv);
                let (a, b) = (dot(&mu, &v), dot(&u, &mv));
                assert!((a - b).abs() <= 1e-12 * norm(&mu) * norm(&v), "{name} {smoother:?}: {a:e} vs {b:e}");
                let uu = dot(&mu, &u);
                assert!(uu > 0.0, "{name} {smoother:?}: <M^-1 u, u> = {uu:e}");
                assert!(free.iter().zip(&mu).all(|(&m, &z)| !m || z == 0.0), "{name}: z vanishes on constrained DOFs");
            }
        }
    }
}

#[test]
fn pcg_with_amg_converges_on_the_cube() {
    let s = cube(2);
    check_pcg(&s, AmgSettings { max_coarse_dofs: 60, ..Default::default() });
    // Aggressive coarsening of the finest level: two levels, still convergent.
    check_pcg(&s, AmgSettings { aggressive_levels: 1, ..Default::default() });
    // The cycle in f32: PCG in f64 still reaches the tolerance in the true residual.
    check_pcg(&s, AmgSettings { max_coarse_dofs: 60, single_precision: true, ..Default::default() });
}

#[test]
fn pcg_with_amg_converges_on_the_blunt_dissection_matrix() {
    // At step 20 the spatulas hold tissue: base (675 DOFs) and contact nodes constrained.
    let s = blunt_dissection(20);
    assert!(s.mask.iter().filter(|&&m| m).count() > 3 * 225, "base and contact constrained");
    check_pcg(&s, AmgSettings::default());
    check_pcg(&s, AmgSettings { aggressive_levels: 1, single_precision: true, ..Default::default() });
}

#[test]
fn refresh_gives_the_hierarchy_of_a_full_setup() {
    let (s1, s4) = (cube(1), cube(4));
    assert_ne!(s1.a.values, s4.a.values);
    let n = 3 * s1.a.nrows;
    let settings = AmgSettings { max_coarse_dofs: 60, smoother: Smoother::CHEBYSHEV, ..Default::default() };
    // Another mask: the top face's DOFs free, a few interior nodes fixed.
    let mut other = s4.mask.clone();
    for (d, m) in other.iter_mut().enumerate() {
        let z = s4.rest[d / 3][2];
        if z > 0.047 {
            *m = false;
        }
        if (d / 3) % 97 == 5 {
            *m = true;
        }
    }
    for mask in [&s4.mask, &other] {
        let mut kept = Amg::new(&s1.a, &s1.rest, Some(&s1.mask), settings);
        kept.refresh(&s4.a, Some(mask));
        let mut fresh = Amg::new(&s4.a, &s4.rest, Some(mask), settings);
        assert_eq!(kept.levels(), fresh.levels());
        let u = random(n, mask, 3);
        let (mut zk, mut zf) = (vec![0.0; n], vec![0.0; n]);
        kept.vcycle(&u, &mut zk);
        fresh.vcycle(&u, &mut zf);
        assert_eq!(zk, zf, "a refresh reproduces the full setup");
    }
}
