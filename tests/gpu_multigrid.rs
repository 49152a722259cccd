//! The GPU's multigrid (`shaders/multigrid.wgsl`) against the CPU's, on whatever adapter wgpu
//! finds (lavapipe in CI). Without an adapter these tests print why they skip, except with
//! `FISSURE_REQUIRE_GPU=1` (`.ci/run`), where a missing adapter is a failure.
#![cfg(feature = "gpu")]

mod common;

use fissure::Simulator;
use fissure::backend::gpu::{GpuContext, GpuSimulator};
use fissure::constraints::SlidingNode;
use fissure::mesh::generate::SplitMix64;
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::solve::amg::Amg;
use fissure::sparse::BlockCsr;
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
/// at the first step and refresh it on the schedule the scene sets (every 10 steps here, on a
/// worker; a scene that sets none gets the excess rule's refreshes instead); with timestamp
/// queries, the preconditioner's apply time is reported as a share of the solve.
#[test]
fn multigrid_steps_match_the_cpu_and_take_fewer_iterations() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings { amg_refresh_every: 10, ..multigrid(1e-6) };
    let mut cpu = cube([6, 6, 7], settings);
    let mut gpu = GpuSimulator::new(ctx.clone(), cpu.model.clone(), cpu.groups.clone(), settings).expect("gpu");
    let bj = StepSettings { preconditioner: PreconditionerKind::BlockJacobi, ..settings };
    let mut gpu_bj = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), bj).expect("gpu");
    let mut state = cpu.rest_state();
    let (mut worst, mut its_mg, mut its_bj, mut short) = (0.0f64, 0, 0, 0);
    let (mut rebuilds, mut applies) = (Vec::new(), Vec::new());
    for step in 0..20 {
        let rc = cpu.step(&mut state).expect("cpu step");
        let rg = gpu.step().expect("gpu step");
        let rb = gpu_bj.step().expect("gpu block-Jacobi step");
        // The f32 CG's loop stops on its recursive residual at 0.9 of the tolerance; the true
        // one, recomputed after, decides `converged` (with the loop at the tolerance itself one
        // step here ended at 1.02e-6).
        assert!(!rg.cg.breakdown && rg.cg.rel_residual <= 1e-6, "step {}: {:?}", step + 1, rg.cg);
        short += usize::from(!rg.cg.converged);
        let xg = gpu.positions().expect("positions");
        let dx = state.x.iter().zip(&xg).fold(0.0f64, |m, (c, g)| m.max((c - g).abs()));
        worst = worst.max(dx / rc.max_displacement_m);
        its_mg += rg.cg.iterations;
        its_bj += rb.cg.iterations;
        rebuilds.push(rg.precond_rebuild);
        for r in [&rg, &rb] {
            if r.gpu_timestamps && r.cg.iterations > 0 {
                applies.push(r.phases.precond_apply_ms / r.phases.solve_ms);
            }
        }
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
    assert_eq!(short, 0, "steps short of the tolerance");
    // Where the device times the phases, the preconditioner's applications are a share of the
    // solve (one application timed, times the iterations): the median share over both
    // simulators' steps, which a one-off delay in a timed application does not move.
    if !applies.is_empty() {
        applies.sort_by(f64::total_cmp);
        let share = applies[applies.len() / 2];
        println!("preconditioner apply / solve time, median over {} steps: {share:.2}", applies.len());
        assert!(share > 0.0 && share <= 1.0, "apply {share} of the solve");
    }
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
/// step's preconditioner compared with both. The release asks for a refresh, which lands as
/// any other.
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
    // The release asked for a refresh after step 4: it lands `amg_refresh_lag` (2) steps
    // later, at step 6, and holds the DOFs constrained now.
    let rebuilds: Vec<PrecondRebuild> = (0..2).map(|_| gpu.step().expect("gpu step").precond_rebuild).collect();
    assert_eq!(rebuilds, [PrecondRebuild::Kept, PrecondRebuild::Refreshed]);
    assert_eq!(gpu.multigrid().expect("a hierarchy").constrained(), &gpu.constrained_mask()[..]);
}

/// Sliding nodes whose springs the hierarchy has not seen: the top's nodes of the cube slide
/// seven more each step (a growing contact patch, as under a spatula), held against a plane
/// 0.3 mm below them by springs 1000 times the tissue's stiffness (the contact's
/// `SLIDE_PENALTY`), while the hierarchy is the setup's until its refresh lands at step 12.
fn sliding_cube(ctx: GpuContext, settings: StepSettings) -> (Simulator, GpuSimulator, Vec<Vec<SlidingNode>>) {
    let mut cpu = cube([9, 9, 12], settings);
    let top = std::mem::take(&mut cpu.groups[1].nodes);
    let rest = &cpu.model.mesh.rest;
    // E h for the cube's spacing, 6 mm: the tissue's stiffness at a node, about.
    let k = 1000.0 * 1000.0 * 0.006;
    let slide = |&node: &u32| SlidingNode {
        node,
        anchor_m: { std::array::from_fn(|c| rest[node as usize][c] - if c == 2 { 3e-4 } else { 0.0 }) },
        normal: [0.0, 0.0, 1.0],
        stiffness_n_per_m: k,
        friction_n: [0.0; 3],
    };
    let patches = (1..=12).map(|s| top[..(7 * s).min(top.len())].iter().map(slide).collect()).collect();
    let gpu = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), settings).expect("gpu scene");
    (cpu, gpu, patches)
}

/// The host's f64 form of the device's preconditioner with sliding nodes (the CPU's
/// `SlidePatch` around the cycle): `z1 = S r`, `r1 = P (r - A z1)`, `z = P V r1 + z1`,
/// `z_s += S (r - A z)_s`, with `S` the inverse diagonal blocks of `a` on `sliding`, and `V`
/// giving the DOFs it holds constrained that are free now `r1_d / A_dd`.
fn slide_corrected(amg: &mut Amg, a: &BlockCsr, mask: &[bool], sliding: &[u32], r: &[f64]) -> Vec<f64> {
    let inv = |i: usize| -> [f64; 9] {
        let m = &a.values[a.find(i, i).expect("diagonal")];
        let e = |r: usize, c: usize| m[3 * r + c];
        // The adjugate's entries (cofactors transposed), over the determinant.
        let cof = |r: usize, c: usize| {
            let (r0, r1, c0, c1) = ((r + 1) % 3, (r + 2) % 3, (c + 1) % 3, (c + 2) % 3);
            e(r0, c0) * e(r1, c1) - e(r0, c1) * e(r1, c0)
        };
        let det: f64 = (0..3).map(|c| e(0, c) * cof(0, c)).sum();
        std::array::from_fn(|k| cof(k % 3, k / 3) / det)
    };
    let mul =
        |b: &[f64; 9], v: &[f64]| -> [f64; 3] { std::array::from_fn(|k| (0..3).map(|c| b[3 * k + c] * v[c]).sum()) };
    let times = |x: &[f64], i: usize| -> [f64; 3] {
        let mut acc = [0.0; 3];
        for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
            let j = a.cols[k] as usize;
            let v = mul(&a.values[k], &x[3 * j..3 * j + 3]);
            (0..3).for_each(|c| acc[c] += v[c]);
        }
        acc
    };
    let mut z1 = vec![0.0; r.len()];
    for &s in sliding {
        let i = s as usize;
        z1[3 * i..3 * i + 3].copy_from_slice(&mul(&inv(i), &r[3 * i..3 * i + 3]));
    }
    let mut r1 = vec![0.0; r.len()];
    for i in 0..a.nrows {
        let az = times(&z1, i);
        for c in 0..3 {
            r1[3 * i + c] = if mask[3 * i + c] { 0.0 } else { r[3 * i + c] - az[c] };
        }
    }
    let mut z = vec![0.0; r.len()];
    amg.vcycle(&r1, &mut z);
    // DOFs the hierarchy holds constrained and free now: their diagonal, on the cycle's input.
    let held = amg.constrained().to_vec();
    for (d, zd) in z.iter_mut().enumerate() {
        if held[d] && !mask[d] {
            let i = d / 3;
            *zd = r1[d] / a.values[a.find(i, i).expect("diagonal")][4 * (d % 3)];
        }
        *zd = if mask[d] { 0.0 } else { *zd } + z1[d];
    }
    let dz: Vec<(usize, [f64; 3])> = sliding
        .iter()
        .map(|&s| {
            let i = s as usize;
            let az = times(&z, i);
            let res: [f64; 3] = std::array::from_fn(|c| r[3 * i + c] - az[c]);
            (i, mul(&inv(i), &res))
        })
        .collect();
    for (i, d) in dz {
        (0..3).for_each(|c| z[3 * i + c] += d[c]);
    }
    z.iter().zip(mask).map(|(&v, &m)| if m { 0.0 } else { v }).collect()
}

/// The device's preconditioner on a step with sliding nodes is the cycle inside their
/// correction ([`slide_corrected`]) in f32: within 1e-5 of its largest entry, where the cycle
/// alone is far from it; and with it the GPU's multigrid steps through a growing patch in
/// about the CPU multigrid's iterations (which has the same correction), both converged. A
/// step without sliding nodes goes back to the cycle alone, and a smaller, different patch
/// after it is corrected again.
#[test]
fn sliding_nodes_are_corrected_around_the_cycle() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings { amg_refresh_every: 10, ..multigrid(1e-6) };
    let (mut cpu, mut gpu, patches) = sliding_cube(ctx, settings);
    let mut state = cpu.rest_state();
    let (mut its_cpu, mut its_gpu) = (0, 0);
    for (step, patch) in patches.iter().enumerate() {
        cpu.groups[1].sliding.clone_from(patch);
        gpu.groups[1].sliding.clone_from(patch);
        let rc = cpu.step(&mut state).expect("cpu step");
        let rg = gpu.step().expect("gpu step");
        println!(
            "step {:>2}: {:>3} sliding nodes; CPU multigrid {:>2} it, GPU multigrid {:>2} it ({:?}), residual {:.2e}",
            step + 1,
            patch.len(),
            rc.cg.iterations,
            rg.cg.iterations,
            rg.precond_rebuild,
            rg.cg.rel_residual
        );
        // (The f32 CG's true residual may end a little above the tolerance; a step near rest
        // converges on the absolute floor and says so.)
        let reached = rg.cg.floor_limited || rg.cg.rel_residual <= 1.5e-6;
        assert!(rc.cg.converged && rg.cg.converged && reached, "step {}: {:?}", step + 1, rg.cg);
        its_cpu += rc.cg.iterations;
        its_gpu += rg.cg.iterations;
    }
    println!("12 steps: CPU multigrid {its_cpu} iterations, GPU multigrid {its_gpu}");
    assert!(its_gpu <= 2 * its_cpu + 12, "GPU {its_gpu} iterations against the CPU's {its_cpu}");

    let sliding = gpu.sliding_nodes();
    assert_eq!(sliding.len(), patches.last().expect("a patch").len());
    let mut amg = gpu.multigrid().expect("a hierarchy").clone();
    let mask = gpu.constrained_mask();
    assert_eq!(amg.constrained(), &mask[..], "nothing released: held is the mask");
    let mut a = gpu.model.pattern.clone();
    let values = gpu.matrix_values().expect("matrix");
    for (v, c) in a.values.iter_mut().zip(values.chunks_exact(9)) {
        *v = std::array::from_fn(|k| f64::from(c[k]));
    }
    let mut rng = SplitMix64(5);
    for trial in 0..3 {
        let r: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect();
        let want = slide_corrected(&mut amg, &a, &mask, &sliding, &r);
        let got = gpu.apply_preconditioner(&r).expect("preconditioner");
        let mut cycle = vec![0.0; r.len()];
        amg.vcycle(&r, &mut cycle);
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = |x: &[f64]| want.iter().zip(x).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
        let (err, plain) = (diff(&got), diff(&cycle));
        println!("trial {trial}: device within {err:.2e} of the corrected cycle; the cycle alone {plain:.2e} from it");
        assert!(err <= 1e-5, "the device's preconditioner differs by {err:e} of max |z|");
        assert!(plain >= 1e-2, "the correction changes z (by {plain:e} of max |z|)");
    }
    // A growing patch: the hierarchy's springs are among the nodes sliding now.
    assert_eq!(gpu.corrected_nodes(), sliding);
    // The patch let go, then a smaller, different one. The nodes whose spring the hierarchy's
    // matrix carried stay corrected (with the step's diagonal) until the next refresh.
    let mut held: Vec<u32> = Vec::new();
    for patch in [Vec::new(), patches[5][3..].to_vec()] {
        gpu.groups[1].sliding.clone_from(&patch);
        gpu.step().expect("gpu step");
        let now = gpu.sliding_nodes();
        assert_eq!(now.len(), patch.len());
        let sliding = gpu.corrected_nodes();
        assert_eq!(&sliding[..now.len()], &now[..], "the sliding nodes first");
        if patch.is_empty() {
            // Released from sliding: the springs of the step the hierarchy's refresh was asked
            // from (after step 10, on the schedule of 10; landed at step 12, two steps later),
            // not those of the step it landed at.
            held.clone_from(&sliding);
            held.sort_unstable();
            let mut asked: Vec<u32> = patches[9].iter().map(|s| s.node).collect();
            asked.sort_unstable();
            assert_eq!(held, asked, "the springs of step 10's matrix");
            assert!(patches[11].len() > asked.len(), "the patch grew after the request");
        } else {
            let rest = &sliding[now.len()..];
            assert!(rest.iter().all(|n| held.contains(n) && !now.contains(n)), "{rest:?}");
        }
        let mut amg = gpu.multigrid().expect("a hierarchy").clone();
        let values = gpu.matrix_values().expect("matrix");
        for (v, c) in a.values.iter_mut().zip(values.chunks_exact(9)) {
            *v = std::array::from_fn(|k| f64::from(c[k]));
        }
        let r: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect();
        let want = slide_corrected(&mut amg, &a, &mask, &sliding, &r);
        let got = gpu.apply_preconditioner(&r).expect("preconditioner");
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = want.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
        println!("{} corrected nodes ({} sliding): device within {err:.2e} of the host's", sliding.len(), now.len());
        assert!(err <= 1e-5, "{} sliding nodes: the preconditioners differ by {err:e}", sliding.len());
    }
}

/// A node held against two planes in one step (two groups naming it, as groups set by hand
/// may) is refused by the GPU's step with an error naming the node and both groups, before
/// anything of the step runs: the GPU's sliding kernels write each node's rows once. (The
/// contact stage gives a node one instrument.)
#[test]
fn a_node_sliding_in_two_groups_is_refused_by_name() {
    let Some(ctx) = context() else { return };
    let settings = multigrid(1e-6);
    let (cpu, mut gpu, patches) = sliding_cube(ctx, settings);
    drop(cpu);
    gpu.groups[1].sliding.clone_from(&patches[0]);
    gpu.step().expect("one group: a step");
    let x = gpu.positions().expect("positions");
    let mut twice =
        fissure::constraints::ConstraintGroup::new("second plane", Vec::new(), fissure::constraints::Motion::Fixed);
    twice.sliding = vec![patches[0][2]];
    gpu.groups.push(twice);
    let err = gpu.step().expect_err("a node in two groups");
    let msg = err.to_string();
    println!("{msg}");
    let node = patches[0][2].node;
    assert!(msg.contains(&format!("node {node}")) && msg.contains("'top'") && msg.contains("'second plane'"), "{msg}");
    assert_eq!(gpu.positions().expect("positions"), x, "the state is as before the refused step");
}

/// The press's case: nodes the hierarchy holds constrained (stuck to a blade) that slide now.
/// The top's prescribed nodes are let go after three steps and slide from the fourth on, the
/// hierarchy still the one built with them held: the device's preconditioner is the host's
/// corrected cycle with those DOFs given their diagonal inside it.
#[test]
fn held_nodes_that_slide_now_get_the_correction_and_their_diagonal() {
    let Some(ctx) = context() else { return };
    let settings = multigrid(1e-6);
    let (cpu, mut gpu, patches) = sliding_cube(ctx, settings);
    drop(cpu);
    let top: Vec<u32> = patches.last().expect("a patch").iter().map(|s| s.node).collect();
    gpu.groups[1].nodes.clone_from(&top);
    for _ in 0..3 {
        gpu.step().expect("gpu step");
    }
    let rest = gpu.model.mesh.rest.clone();
    gpu.groups[1].nodes.clear();
    gpu.groups[1].sliding = top
        .iter()
        .map(|&node| SlidingNode {
            node,
            anchor_m: std::array::from_fn(|c| rest[node as usize][c] - if c == 2 { 3e-4 } else { 0.0 }),
            normal: [0.0, 0.0, 1.0],
            stiffness_n_per_m: 6e3,
            friction_n: [0.0; 3],
        })
        .collect();
    let r4 = gpu.step().expect("the step after the release");
    assert_eq!(r4.precond_rebuild, PrecondRebuild::Kept);
    let mut amg = gpu.multigrid().expect("a hierarchy").clone();
    let mask = gpu.constrained_mask();
    let held = amg.constrained().to_vec();
    let released = (0..mask.len()).filter(|&d| held[d] && !mask[d]).count();
    assert_eq!(released, 3 * top.len(), "the top is held in the hierarchy, free now");
    let sliding = gpu.sliding_nodes();
    assert_eq!(sliding.len(), top.len());
    let mut a = gpu.model.pattern.clone();
    let values = gpu.matrix_values().expect("matrix");
    for (v, c) in a.values.iter_mut().zip(values.chunks_exact(9)) {
        *v = std::array::from_fn(|k| f64::from(c[k]));
    }
    let mut rng = SplitMix64(17);
    let r: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { rng.next_f64() - 0.5 }).collect();
    let want = slide_corrected(&mut amg, &a, &mask, &sliding, &r);
    let got = gpu.apply_preconditioner(&r).expect("preconditioner");
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = want.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
    println!("{released} released DOFs on {} sliding nodes: device within {err:.2e} of the host's", sliding.len());
    assert!(err <= 1e-5, "the preconditioners differ by {err:e} of max |z|");
}

/// The hierarchy set up before the first step ([`GpuSimulator::prepare_first_step`], at scene
/// load) gives the steps of one set up in the first step: the same iterations, rebuilds and
/// positions to the bit on this adapter, the first step reporting the setup, the worker's
/// refreshes (their copy made ahead) landing as before; so it does where the element mask is
/// set between the setup and the first step (that step then sets one up afresh).
#[test]
fn a_hierarchy_set_up_before_the_first_step_gives_the_same_steps() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings { amg_refresh_every: 2, amg_refresh_lag: 1, ..multigrid(1e-6) };
    let cpu = cube([6, 6, 7], settings);
    let run = |ahead: bool, masked: bool| {
        let mut gpu = GpuSimulator::new(ctx.clone(), cpu.model.clone(), cpu.groups.clone(), settings).expect("gpu");
        if ahead {
            assert!(gpu.prepare_first_step(true).expect("prepared").is_some());
            assert!(gpu.multigrid().is_some(), "set up before the first step");
            assert!(gpu.prepare_first_step(true).expect("once").is_none(), "nothing more to set up");
        }
        if masked {
            let mut active = vec![1.0; cpu.model.num_tets()];
            active[0] = 0.0;
            gpu.set_active(&active);
        }
        let reports: Vec<_> = (0..6).map(|_| gpu.step().expect("gpu step")).collect();
        (gpu.positions().expect("positions"), reports)
    };
    // The first entry where two position vectors differ in their bits (`None`: none).
    let first_difference = |a: &[f64], b: &[f64]| {
        (a.len() != b.len())
            .then_some(a.len().min(b.len()))
            .or_else(|| a.iter().zip(b).position(|(x, y)| x.to_bits() != y.to_bits()))
    };
    for masked in [false, true] {
        let (x_ahead, r_ahead) = run(true, masked);
        let (x_in, r_in) = run(false, masked);
        assert_eq!(r_ahead[0].precond_rebuild, PrecondRebuild::Setup, "masked {masked}");
        assert!(r_in.iter().any(|r| r.precond_rebuild == PrecondRebuild::Refreshed), "refreshes landed");
        assert_eq!(r_ahead.len(), r_in.len());
        for (a, b) in r_ahead.iter().zip(&r_in) {
            assert_eq!(a.precond_rebuild, b.precond_rebuild, "masked {masked}: step {}", a.step);
            assert_eq!(a.cg.iterations, b.cg.iterations, "masked {masked}: step {}", a.step);
        }
        assert_eq!(first_difference(&x_ahead, &x_in), None, "masked {masked}: the positions after 6 steps, to the bit");
    }
}
