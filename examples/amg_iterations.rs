//! PCG iterations and times with block Jacobi and with smoothed-aggregation AMG (each smoother)
//! on system matrices taken from the running scenes: blunt dissection (steps 20, 60, 150, 250),
//! brain retraction (steps 20, 150) and the 25^3 cube (step 1). PCG from zero, a fixed random
//! right-hand side, tolerances 1e-3 and 1e-6; "projected" is the step's system (constraint
//! mask applied), "full" the matrix without constraints (as the pyamg reference in METHOD 10).
//! Also: setup and refresh times, operator complexity, the same with aggressive coarsening of
//! the finest level, one V-cycle against one SpMV, and a hierarchy built at step 20 used later
//! as it is ("stale", applied as `P M^-1 P` for the mask now) or after a numeric refresh.
//!
//! Run with `cargo run --release -p fissure --example amg_iterations [reps]`; times are medians
//! of `reps` (default 5) interleaved repetitions.

use std::time::Instant;

use fissure::backend::BackendKind;
use fissure::mesh::generate::SplitMix64;
use fissure::pipeline::ScenePipeline;
use fissure::scenes::CubeProblem;
use fissure::solve::amg::{Amg, AmgSettings, Smoother};
use fissure::solve::{
    BlockDiagonal, CgSettings, CgWorkspace, LinearOperator, Preconditioner, PreconditionerKind, Projected, norm, pcg,
};
use fissure::sparse::BlockCsr;
use fissure::step::StepSettings;

/// A captured system.
struct System {
    name: String,
    a: BlockCsr,
    mask: Vec<bool>,
    rest: Vec<[f64; 3]>,
}

fn capture(scene: &str, steps: &[usize]) -> Vec<System> {
    let spec = fissure::scenes::built_in(scene, 1.0).expect("built-in").expect("scene builds");
    let rest = spec.model.mesh.rest.clone();
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let mut out = Vec::new();
    let mut removed = 0;
    for step in 1..=*steps.iter().max().expect("steps") {
        let rep = pipeline.step().expect("step");
        removed = rep.removed_total;
        if steps.contains(&step) {
            let (a, mask) = pipeline.backend().system_matrix().expect("CPU");
            let fixed = mask.iter().filter(|&&m| m).count();
            eprintln!(
                "{scene} step {step}: {} nodes, {fixed} constrained DOFs, {removed} elements removed, {} CG its",
                a.nrows, rep.step.cg.iterations
            );
            out.push(System { name: format!("{scene} {step}"), a: a.clone(), mask: mask.to_vec(), rest: rest.clone() });
        }
    }
    let _ = removed;
    out
}

fn cube() -> System {
    let p = CubeProblem::default();
    let mut sim = p.build(StepSettings::default()).expect("cube");
    let mut state = sim.rest_state();
    sim.step(&mut state).expect("step");
    System {
        name: "cube 25^3 1".into(),
        a: sim.matrix().clone(),
        mask: sim.constrained_dofs().to_vec(),
        rest: sim.model.mesh.rest.clone(),
    }
}

/// A hierarchy set up for another constraint mask, applied as `P M^-1 P` for the mask now
/// (`M^-1` is SPD on all DOFs, so this is SPD on the free ones).
struct Masked<'a> {
    amg: &'a mut Amg,
    mask: &'a [bool],
}

impl Preconditioner for Masked<'_> {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        self.amg.vcycle(r, z);
        for (z, &m) in z.iter_mut().zip(self.mask) {
            if m {
                *z = 0.0;
            }
        }
        fissure::solve::dot(r, z)
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Iterations to 1e-3 and 1e-6 (and the true residual at 1e-6), solve time to 1e-6 in ms.
fn solve(a: &BlockCsr, mask: &[bool], pre: &mut impl Preconditioner, b: &[f64]) -> ([usize; 2], f64, f64) {
    let op = Projected { a, constrained: mask };
    let mut its = [0; 2];
    let mut x = vec![0.0; b.len()];
    let mut time = 0.0;
    for (k, tol) in [1e-3, 1e-6].into_iter().enumerate() {
        x.fill(0.0);
        let t = Instant::now();
        let st =
            pcg(&op, pre, b, &mut x, CgSettings { rel_tol: tol, max_iter: 1000 }, 0.0, &mut CgWorkspace::default());
        time = t.elapsed().as_secs_f64() * 1e3;
        its[k] = if st.converged { st.iterations } else { usize::MAX };
    }
    let mut ax = vec![0.0; b.len()];
    op.apply(&x, &mut ax);
    let r: Vec<f64> = b.iter().zip(&ax).map(|(b, ax)| b - ax).collect();
    (its, norm(&r) / norm(b), time)
}

fn fmt_its(its: [usize; 2]) -> String {
    let f = |i: usize| if i == usize::MAX { "-".to_string() } else { i.to_string() };
    format!("{} / {}", f(its[0]), f(its[1]))
}

const SMOOTHERS: [(&str, Smoother); 6] = [
    ("jacobi", Smoother::JACOBI),
    ("cheb2/0.3", Smoother::Chebyshev { degree: 2, lower: 0.3, upper: 1.1 }),
    ("cheb2/0.1", Smoother::CHEBYSHEV),
    ("cheb3/0.1", Smoother::Chebyshev { degree: 3, lower: 0.1, upper: 1.1 }),
    ("sgs", Smoother::GAUSS_SEIDEL),
    ("sgs x2", Smoother::SymmetricGaussSeidel { sweeps: 2 }),
];

/// Times of `f` over `reps` calls, ms (one entry per call).
fn time(reps: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// The random right-hand side (zero on the masked DOFs).
fn rhs(mask: &[bool], seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64(seed);
    mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect()
}

/// One table of iterations for the hierarchies `settings` (one row per smoother) against block
/// Jacobi, on `s` with `mask`.
fn iterations_table(s: &System, kind: &str, mask: &[bool], settings: AmgSettings, reps: usize) {
    let b = rhs(mask, 42);
    let mut bj = BlockDiagonal::default();
    bj.update(PreconditionerKind::BlockJacobi, s.a.diagonal_blocks().into_iter(), Some(mask));
    let mut amg = Amg::new(&s.a, &s.rest, Some(mask), settings);
    let mut setup = Vec::new();
    let mut refresh = Vec::new();
    for _ in 0..reps {
        setup.extend(time(1, || amg = Amg::new(&s.a, &s.rest, Some(mask), settings)));
        refresh.extend(time(1, || amg.refresh(&s.a, Some(mask))));
    }
    let (setup, refresh) = (median(&mut setup), median(&mut refresh));
    let levels: Vec<String> = amg.levels().iter().map(|l| l.dofs.to_string()).collect();
    let cx = amg.operator_complexity();
    // Interleaved repetitions of every method.
    let mut times = vec![Vec::new(); 1 + SMOOTHERS.len()];
    let mut results = vec![([0; 2], 0.0); 1 + SMOOTHERS.len()];
    for _ in 0..reps.clamp(1, 3) {
        let (its, res, t) = solve(&s.a, mask, &mut bj, &b);
        times[0].push(t);
        results[0] = (its, res);
        for (k, (_, sm)) in SMOOTHERS.iter().enumerate() {
            amg.set_smoother(*sm);
            let (its, res, t) = solve(&s.a, mask, &mut amg, &b);
            times[k + 1].push(t);
            results[k + 1] = (its, res);
        }
    }
    let aggressive = if settings.aggressive_levels > 0 { " (aggr.)" } else { "" };
    for k in 0..=SMOOTHERS.len() {
        let (its, res) = results[k];
        let t = median(&mut times[k]);
        if k == 0 {
            if aggressive.is_empty() {
                println!("| {} | {kind} | block-Jacobi | {} | {res:.1e} | {t:.1} | | | | |", s.name, fmt_its(its));
            }
        } else {
            println!(
                "| {} | {kind} | {}{aggressive} | {} | {res:.1e} | {t:.1} | {} | {cx:.2} | {setup:.1} | {refresh:.1} |",
                s.name,
                SMOOTHERS[k - 1].0,
                fmt_its(its),
                levels.join(" > ")
            );
        }
    }
    if kind == "projected" {
        let st = amg.setup_times();
        let lambdas: Vec<String> = amg.levels().iter().map(|l| format!("{:.3}", l.lambda_max)).collect();
        eprintln!("{}{aggressive}: refresh phases {st:?}, lambda_max {}", s.name, lambdas.join(" "));
    }
}

fn main() {
    let reps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    eprintln!("{} threads", rayon::current_num_threads());
    let blunt = capture("blunt-dissection", &[20, 60, 150, 250]);
    let brain = capture("brain-retraction", &[20, 150]);
    let cube = cube();
    let systems: Vec<&System> = blunt.iter().chain(&brain).chain(std::iter::once(&cube)).collect();
    let standard = AmgSettings::default();
    let aggressive = AmgSettings { aggressive_levels: 1, ..standard };

    println!("\n## Iterations to 1e-3 / 1e-6 (true residual at 1e-6), solve time to 1e-6 (ms)\n");
    println!("| matrix | kind | method | its | true res | solve ms | levels (dofs) | op. cx | setup ms | refresh ms |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for s in &systems {
        let none = vec![false; 3 * s.a.nrows];
        iterations_table(s, "projected", &s.mask, standard, reps);
        iterations_table(s, "full", &none, standard, reps);
        iterations_table(s, "projected", &s.mask, aggressive, reps);
    }

    println!("\n## One V-cycle vs one SpMV (ms, median of {} interleaved)\n", 10 * reps);
    println!("| matrix | SpMV | block-Jacobi | V jacobi | V cheb2/0.1 | V cheb3/0.1 | V sgs | V cheb2/0.1 aggr. |");
    println!("|---|---|---|---|---|---|---|---|");
    for s in &systems {
        let n = 3 * s.a.nrows;
        let r = rhs(&s.mask, 1);
        let mut z = vec![0.0; n];
        let mut amg = Amg::new(&s.a, &s.rest, Some(&s.mask), standard);
        let mut aggr = Amg::new(&s.a, &s.rest, Some(&s.mask), aggressive);
        let mut bj = BlockDiagonal::default();
        bj.update(PreconditionerKind::BlockJacobi, s.a.diagonal_blocks().into_iter(), Some(&s.mask));
        let op = Projected { a: &s.a, constrained: &s.mask };
        let vs = [SMOOTHERS[0].1, SMOOTHERS[2].1, SMOOTHERS[3].1, SMOOTHERS[4].1];
        let mut t = vec![Vec::new(); 3 + vs.len()];
        for _ in 0..10 * reps {
            t[0].extend(time(1, || op.apply(&r, &mut z)));
            t[1].extend(time(1, || {
                bj.apply(&r, &mut z);
            }));
            for (k, sm) in vs.iter().enumerate() {
                amg.set_smoother(*sm);
                t[2 + k].extend(time(1, || amg.vcycle(&r, &mut z)));
            }
            t[2 + vs.len()].extend(time(1, || aggr.vcycle(&r, &mut z)));
        }
        let m: Vec<String> = t.iter_mut().map(|v| format!("{:.3}", median(v))).collect();
        println!("| {} | {} |", s.name, m.join(" | "));
    }

    println!("\n## A hierarchy built at step 20, later (iterations to 1e-3 / 1e-6)\n");
    println!("| matrix | kind | method | fresh setup | refresh (kept aggregates) | stale (none) |");
    println!("|---|---|---|---|---|---|");
    for group in [&blunt[..], &brain[..]] {
        let first = &group[0];
        for s in &group[1..] {
            let none = vec![false; 3 * s.a.nrows];
            for (kind, mask, mask20) in [("projected", &s.mask, &first.mask), ("full", &none, &none)] {
                let b = rhs(mask, 42);
                for (name, sm) in [SMOOTHERS[0], SMOOTHERS[2], SMOOTHERS[4]] {
                    let st = AmgSettings { smoother: sm, ..standard };
                    let mut fresh = Amg::new(&s.a, &s.rest, Some(mask), st);
                    let mut kept = Amg::new(&first.a, &first.rest, Some(mask20), st);
                    let mut stale = kept.clone();
                    kept.refresh(&s.a, Some(mask));
                    let f = solve(&s.a, mask, &mut fresh, &b).0;
                    let k = solve(&s.a, mask, &mut kept, &b).0;
                    let st = solve(&s.a, mask, &mut Masked { amg: &mut stale, mask }, &b).0;
                    println!("| {} | {kind} | {name} | {} | {} | {} |", s.name, fmt_its(f), fmt_its(k), fmt_its(st));
                }
            }
        }
    }
}
