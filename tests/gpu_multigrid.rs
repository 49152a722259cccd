//! The GPU's multigrid (`shaders/multigrid.wgsl`) against the CPU's, on whatever adapter wgpu
//! finds (lavapipe in CI). Without an adapter these tests print why they skip, except with
//! `FISSURE_REQUIRE_GPU=1` (`.ci/run`), where a missing adapter is a failure.
#![cfg(feature = "gpu")]

mod common;

use fissure::Simulator;
use fissure::backend::gpu::{GpuContext, GpuSimulator};
use fissure::mesh::generate::SplitMix64;
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::step::{PrecondRebuild, StepSettings};

fn context() -> Option<GpuContext> {
    common::gpu_context()
}

fn cube(nodes: [usize; 3], settings: StepSettings) -> Simulator {
    CubeProblem { nodes, ..CubeProblem::default() }.build(settings).expect("scene")
}

fn multigrid(rel_tol: f64) -> StepSettings {
    StepSettings { preconditioner: PreconditionerKind::Amg, rel_tol, max_iter: 500, ..StepSettings::default() }
}

/// The device's V-cycle is the host hierarchy's [`Amg::vcycle`](fissure::solve::amg::Amg::vcycle)
/// in f32: on a hierarchy of at least three levels, a random residual (zero on the constrained
/// DOFs) gives the same `z` within 1e-5 of its largest entry, and `z` is zero on the
/// constrained DOFs. The cycle is a few dozen products and updates, each rounding to f32's
/// 6e-8 of its terms (measured: 1.6e-7 to 2.6e-7 on lavapipe); a wrong step (a smoother
/// coefficient, a transfer) moves `z` by far more than 1e-5.
#[test]
fn the_device_cycle_is_the_host_hierarchys() {
    let Some(ctx) = context() else { return };
    // Standard aggregation on the benchmark cube: three levels. Refreshed every step and landed
    // at the next, so that the cycle compared is one that landed from the worker (the third
    // step's, from the second step's matrix), not only the setup's.
    let settings = StepSettings { amg_aggressive: false, amg_refresh_every: 1, amg_refresh_lag: 1, ..multigrid(1e-6) };
    let cpu = cube([15, 15, 21], settings);
    let mut gpu = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), cpu.settings).expect("gpu scene");
    assert!(gpu.multigrid().is_none(), "the hierarchy comes with the first step's matrix");
    for step in 0..3 {
        let r = gpu.step().expect("gpu step");
        assert!(r.cg.converged);
        let want = if step == 0 { PrecondRebuild::Setup } else { PrecondRebuild::Refreshed };
        assert_eq!(r.precond_rebuild, want);
    }
    let mut amg = gpu.multigrid().expect("a hierarchy after a step").clone();
    let levels = amg.levels();
    println!("levels (dofs): {:?}", levels.iter().map(|l| l.dofs).collect::<Vec<_>>());
    assert!(levels.len() >= 3, "{levels:?}");
    let mask = gpu.constrained_mask();
    assert!(mask.iter().any(|&m| m));
    let mut rng = SplitMix64(11);
    for trial in 0..3 {
        let r: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect();
        let mut want = vec![0.0; r.len()];
        amg.vcycle(&r, &mut want);
        let got = gpu.apply_preconditioner(&r).expect("cycle");
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = want.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        println!("trial {trial}: max |z_gpu - z_cpu| = {:.2e} of max |z| {scale:.3e}", err / scale);
        assert!(scale > 0.0);
        assert!(err <= 1e-5 * scale, "the cycles differ by {:e} of max |z|", err / scale);
        assert!(got.iter().zip(&mask).all(|(z, &m)| !m || *z == 0.0), "z is zero where constrained");
    }
}

/// Steps with the GPU's multigrid follow the CPU's multigrid steps as closely as the
/// block-Jacobi steps follow theirs (`tests/gpu.rs`: 1e-4 of the displacement scale over 20
/// steps at 1e-6), take fewer iterations than the GPU's block Jacobi, and set the hierarchy up
/// at the first step and refresh it on the schedule (every 10 steps by default, on a worker).
#[test]
fn multigrid_steps_match_the_cpu_and_take_fewer_iterations() {
    let Some(ctx) = context() else { return };
    let settings = multigrid(1e-6);
    let mut cpu = cube([6, 6, 7], settings);
    let mut gpu = GpuSimulator::new(ctx.clone(), cpu.model.clone(), cpu.groups.clone(), settings).expect("gpu");
    let bj = StepSettings { preconditioner: PreconditionerKind::BlockJacobi, ..settings };
    let mut gpu_bj = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), bj).expect("gpu");
    let mut state = cpu.rest_state();
    let (mut worst, mut its_mg, mut its_bj, mut short) = (0.0f64, 0, 0, 0);
    let mut rebuilds = Vec::new();
    for step in 0..20 {
        let rc = cpu.step(&mut state).expect("cpu step");
        let rg = gpu.step().expect("gpu step");
        let rb = gpu_bj.step().expect("gpu block-Jacobi step");
        // The f32 CG stops on its recursive residual; the true one, recomputed after, may end
        // a little above the tolerance (f32 drift: 1.02e-6 at one step here).
        assert!(!rg.cg.breakdown && rg.cg.rel_residual <= 1.5e-6, "step {}: {:?}", step + 1, rg.cg);
        short += usize::from(!rg.cg.converged);
        let xg = gpu.positions().expect("positions");
        let dx = state.x.iter().zip(&xg).fold(0.0f64, |m, (c, g)| m.max((c - g).abs()));
        worst = worst.max(dx / rc.max_displacement_m);
        its_mg += rg.cg.iterations;
        its_bj += rb.cg.iterations;
        rebuilds.push(rg.precond_rebuild);
        println!(
            "step {:>2}: CPU multigrid {:>2} it, GPU multigrid {:>2} it ({:?}, {:.2} ms), GPU block Jacobi {:>2} it; positions {:.2e}",
            step + 1,
            rc.cg.iterations,
            rg.cg.iterations,
            rg.precond_rebuild,
            rg.phases.precond_setup_ms,
            rb.cg.iterations,
            dx / rc.max_displacement_m
        );
    }
    println!(
        "20 steps: GPU multigrid {its_mg} iterations ({short} short of the tolerance), block Jacobi {its_bj}; positions within {worst:.2e}"
    );
    assert!(short <= 2, "{short} steps short of the tolerance");
    assert!(worst <= 1e-4, "positions differ by {worst:e} of the displacement scale");
    assert!(2 * its_mg <= its_bj, "multigrid {its_mg} iterations against block Jacobi's {its_bj}");
    // Set up at the first step; the refresh asked for after step 10 (10 steps after the setup)
    // lands at step 12, 2 steps later (`amg_refresh_lag`), and the next is asked for after
    // step 20.
    assert_eq!(rebuilds[0], PrecondRebuild::Setup);
    let refreshed: Vec<usize> = (0..20).filter(|&k| rebuilds[k] == PrecondRebuild::Refreshed).collect();
    assert_eq!(refreshed, [11], "{rebuilds:?}");
}

/// DOFs released since the hierarchy was built (it holds them as decoupled identity rows) get
/// their diagonal's inverse, `z_d = r_d / A_dd` with the step's matrix, and the others the
/// hierarchy's cycle as before: the top's nodes are let go after three steps and the fourth
/// step's preconditioner compared with both.
#[test]
fn released_dofs_get_their_diagonal_and_the_rest_the_cycle() {
    let Some(ctx) = context() else { return };
    let cpu = cube([9, 9, 12], multigrid(1e-6));
    let mut gpu = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), cpu.settings).expect("gpu scene");
    for _ in 0..3 {
        gpu.step().expect("gpu step");
    }
    let held = gpu.multigrid().expect("a hierarchy").constrained().to_vec();
    let top = std::mem::take(&mut gpu.groups[1].nodes);
    assert!(!top.is_empty());
    let r4 = gpu.step().expect("the step after the release");
    assert_eq!(r4.precond_rebuild, PrecondRebuild::Kept);
    let mut amg = gpu.multigrid().expect("a hierarchy").clone();
    assert_eq!(amg.constrained(), &held[..], "the hierarchy is the one built before the release");
    let mask = gpu.constrained_mask();
    let released: Vec<usize> = (0..mask.len()).filter(|&d| held[d] && !mask[d]).collect();
    assert_eq!(released.len(), 3 * top.len());
    let mut rng = SplitMix64(3);
    let r: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect();
    let got = gpu.apply_preconditioner(&r).expect("cycle");
    let values = gpu.matrix_values().expect("matrix");
    let pattern = &gpu.model.pattern;
    let (mut worst_diag, mut scale_diag) = (0.0f64, 0.0f64);
    for &d in &released {
        let i = d / 3;
        let k = pattern.find(i, i).expect("a diagonal block");
        let want = r[d] / f64::from(values[9 * k + 4 * (d % 3)]);
        worst_diag = worst_diag.max((got[d] - want).abs());
        scale_diag = scale_diag.max(want.abs());
    }
    let mut want = vec![0.0; r.len()];
    amg.vcycle(&r, &mut want);
    let (mut worst, mut scale) = (0.0f64, 0.0f64);
    for d in (0..r.len()).filter(|&d| !held[d]) {
        worst = worst.max((got[d] - want[d]).abs());
        scale = scale.max(want[d].abs());
    }
    println!(
        "{} released DOFs: z within {:.2e} of r_d / A_dd; the others within {:.2e} of the cycle",
        released.len(),
        worst_diag / scale_diag,
        worst / scale
    );
    assert!(worst_diag <= 1e-6 * scale_diag && worst <= 1e-5 * scale);
}
