//! The GPU backend against the CPU f64 reference, on whatever adapter wgpu finds (lavapipe in
//! CI, where `.ci/run` installs `mesa-vulkan-drivers`). Without an adapter these tests print
//! why they skip on standard error, except with `FISSURE_REQUIRE_GPU=1` (`.ci/run`), where a
//! missing adapter is a failure (`fissure::skip`).
#![cfg(feature = "gpu")]

mod common;

use fissure::Simulator;
use fissure::backend::BackendKind;
use fissure::backend::gpu::{GpuContext, GpuSimulator};
use fissure::mesh::generate::{SplitMix64, box_grid};
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::step::{BoundaryPath, StepSettings};
use fissure::{ConstraintGroup, Material, Model, Motion};

fn context() -> Option<GpuContext> {
    common::gpu_context()
}

fn small_cube(settings: StepSettings) -> Simulator {
    CubeProblem { nodes: [6, 6, 7], ..CubeProblem::default() }.build(settings).expect("scene")
}

fn gpu_twin(ctx: GpuContext, cpu: &Simulator) -> GpuSimulator {
    GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), cpu.settings).expect("gpu scene")
}

/// A deformed state with large rotations, stretches and a few inverted elements.
fn deformed(model: &Model, seed: u64, invert: bool) -> Vec<f64> {
    let mut rng = SplitMix64(seed);
    let mut x = model.rest_flat();
    for (i, v) in x.iter_mut().enumerate() {
        let p = model.mesh.rest[i / 3];
        // A smooth bend plus noise.
        *v += 0.004 * (40.0 * p[(i + 1) % 3]).sin() + 0.0005 * (rng.next_f64() - 0.5);
    }
    if invert {
        // Push two interior nodes through their neighbours.
        for n in [model.mesh.nearest_node([0.024, 0.024, 0.024]), model.mesh.nearest_node([0.016, 0.032, 0.016])] {
            x[3 * n as usize + 2] += 0.02;
        }
    }
    x
}

#[test]
fn element_kernel_matches_cpu_including_inverted_elements() {
    let Some(ctx) = context() else { return };
    let mut cpu = small_cube(StepSettings::default());
    let mut gpu = gpu_twin(ctx, &cpu);
    for (seed, invert) in [(1, false), (2, true)] {
        let x = deformed(&cpu.model, seed, invert);
        cpu.elastic_forces(&x);
        let inverted = (0..cpu.model.num_tets())
            .filter(|&e| {
                let nodes =
                    cpu.model.mesh.tets[e].map(|n| [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]]);
                fissure::mesh::signed_volume(nodes[0], nodes[1], nodes[2], nodes[3]) <= 0.0
            })
            .count();
        gpu.set_state(&x, &vec![0.0; x.len()], 0.0);
        let g = gpu.element_data().expect("element data");
        let (mut h_scale, mut s_scale, mut h_err, mut s_err) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (e, c) in cpu.element_states().iter().enumerate() {
            let ge = &g[20 * e..20 * e + 20];
            for a in 0..4 {
                for k in 0..3 {
                    h_scale = h_scale.max(c.h[a][k].abs());
                    h_err = h_err.max((c.h[a][k] - ge[3 * a + k] as f64).abs());
                }
            }
            for k in 0..6 {
                s_scale = s_scale.max(c.s[k].abs());
                s_err = s_err.max((c.s[k] - ge[12 + k] as f64).abs());
            }
        }
        println!(
            "seed {seed}: {inverted} inverted elements; rotated gradients max error {:.2e} (relative), rotated stress {:.2e} (relative)",
            h_err / h_scale,
            s_err / s_scale
        );
        assert!(!invert || inverted > 0, "the inverted case must contain inverted elements");
        // Why these bounds (u = 6e-8, the f32 unit roundoff): the kernel's rotation comes from
        // Jacobi sweeps on F^T F run to rounding (off-diagonal <= 1e-13 of the diagonal), at
        // most 10 sweeps of 3 rotations of about 6 dependent operations each: 180 roundings,
        // 1.1e-5, on an entry of R and so of the rotated gradients h = R^T grad N. The stress is
        // C (R^T F - I): the strain subtracts the identity from R^T F, so its absolute error is
        // R's, relative to the largest strain of these states (the bend's 0.004 * 40 = 0.16):
        // 1.1e-5 / 0.16 = 7e-5 of the largest stress, 1e-4 with the product by C.
        assert!(h_err <= 1.1e-5 * h_scale, "h: {h_err} vs scale {h_scale}");
        assert!(s_err <= 1e-4 * s_scale, "stress: {s_err} vs scale {s_scale}");
    }
}

#[test]
fn assembled_matrix_and_dynamic_steps_match_cpu() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings { rel_tol: 1e-6, max_iter: 500, ..StepSettings::default() };
    let mut cpu = small_cube(settings);
    let mut gpu = gpu_twin(ctx, &cpu);
    let mut state = cpu.rest_state();
    let mut worst_x = 0.0f64;
    let mut worst_f = 0.0f64;
    let mut worst_ratio = 0.0f64;
    let mut xg_before = state.x.clone();
    let top = cpu.groups[1].nodes.clone();
    let dt = settings.dt_s;
    for step in 0..20 {
        let xc_before = state.x.clone();
        let rc = cpu.step(&mut state).expect("cpu step");
        let rg = gpu.step().expect("gpu step");
        if step == 0 {
            let a = cpu.matrix();
            let ga = gpu.matrix_values().expect("matrix");
            let scale = a.values.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = a.values.iter().flatten().zip(&ga).fold(0.0f64, |m, (c, g)| m.max((c - *g as f64).abs()));
            println!("assembled A: max error {:.2e} relative to max |A|", err / scale);
            // An entry of A is a sum of the element blocks R K_e R^T of the (up to 24)
            // elements at a node pair: R's 1.1e-5 (the element kernel test) times two, plus the
            // products' and the reduction's roundings (a few dozen u = 6e-8): 2.5e-5 of the
            // entry, at most that of max |A|.
            assert!(err <= 2.5e-5 * scale);
        }
        let xg = gpu.positions().expect("positions");
        let umax = rc.max_displacement_m;
        let dx = state.x.iter().zip(&xg).fold(0.0f64, |m, (c, g)| m.max((c - g).abs()));
        let fc = rc.reactions[1].force_n[2];
        let fg = rg.reactions[1].force_n[2];
        worst_x = worst_x.max(dx / umax);
        worst_f = worst_f.max((fc - fg).abs() / fc.abs());
        // The top force is a reaction, sum_d (b_d - (A v)_d) / dt over the top's z DOFs: a
        // difference of terms. How much they cancel, from the CPU's matrix and velocities
        // (`|b_d| <= |f_d dt| + |(A v)_d|`): a relative error of the velocities becomes this
        // many times larger in the force.
        let a = cpu.matrix();
        let (mut terms, mut sum) = (0.0f64, 0.0f64);
        for &n in &top {
            let i = n as usize;
            let mut av = 0.0;
            for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
                let j = a.cols[k] as usize;
                av += (0..3).map(|c| (a.values[k][6 + c] * state.v[3 * j + c]).abs()).sum::<f64>();
            }
            let f = cpu.constraint_force(n)[2] * dt;
            terms += f.abs() + 2.0 * av;
            sum += f;
        }
        let cancel = terms / sum.abs();
        // The velocities' relative difference, GPU against CPU, over this step.
        let (mut dv, mut vmax) = (0.0f64, 0.0f64);
        for k in 0..xg.len() {
            let (vc, vg) = ((state.x[k] - xc_before[k]) / dt, (xg[k] - xg_before[k]) / dt);
            dv = dv.max((vc - vg).abs());
            vmax = vmax.max(vc.abs());
        }
        xg_before.clone_from(&xg);
        let ratio = ((fc - fg).abs() / fc.abs()) / (cancel * dv / vmax + cancel * 1e-6);
        worst_ratio = worst_ratio.max(ratio);
        if step == 0 || step == 19 {
            println!(
                "step {:>2}: reaction terms cancel {cancel:.1}x; velocities {:.2e} apart (relative); force {:.2e} apart",
                step + 1,
                dv / vmax,
                (fc - fg).abs() / fc.abs()
            );
        }
        println!(
            "step {:>2}: CPU {:>3} it (res {:.1e}), GPU {:>3} it (res {:.1e}); positions {:.2e} of max displacement; top force CPU {:+.6e} GPU {:+.6e} N",
            step + 1,
            rc.cg.iterations,
            rc.cg.rel_residual,
            rg.cg.iterations,
            rg.cg.rel_residual,
            dx / umax,
            fc,
            fg
        );
        assert!(rg.cg.converged, "GPU step {} did not converge: {:?}", step + 1, rg.cg);
        assert_eq!(rg.constrained_dofs, rc.constrained_dofs);
        // The largest displacement is the prescribed top's, which both paths hold exactly up
        // to f32 storage of the displacement (20 steps of one rounding each): 20 u = 1.2e-6;
        // 1e-3 is loose on purpose (a wrong boundary path is off by the step's motion).
        assert!((rg.max_displacement_m - umax).abs() <= 1e-3 * umax);
    }
    println!(
        "worst over 20 steps: positions {worst_x:.2e} of the displacement scale, top force {worst_f:.2e} relative"
    );
    // Positions: each path stops CG at a relative residual of 1e-6 and the GPU solves with A
    // perturbed by 2.5e-5 (above); the solution moves by the condition number of the
    // preconditioned system times both. Its iterations (14-27 to 1e-6 with block Jacobi)
    // put that condition number near (27 / ln(2 / 1e-6))^2 = 3.5, so at most about
    // 3.5 * (2e-6 + 2.5e-5) = 1e-4 of the step's displacement, accumulated over 20 steps in
    // the worst case but damped by the implicit step: 1e-4 of the displacement scale.
    assert!(worst_x <= 1e-4, "positions differ by {worst_x} of the displacement scale");
    // The top force, each step: at most the velocities' relative difference times the
    // measured cancellation, plus the f32 evaluation of the reaction (a few dozen roundings
    // of u = 6e-8, 1e-6, times the same cancellation).
    println!("force difference over its bound: at most {worst_ratio:.3}");
    assert!(
        worst_ratio <= 1.0,
        "top force differs by {worst_f}, more than the velocities and the cancellation explain"
    );
}

#[test]
fn gpu_scene_with_gravity_jacobi_and_a_rotating_group_matches_cpu() {
    let Some(ctx) = context() else { return };
    let mesh = box_grid([5, 5, 8], [0.02, 0.02, 0.04]);
    let model = Model::new(mesh, vec![Material::SOFT_TISSUE]).expect("model");
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let top = model.mesh.nodes_on_plane(2, 0.04, 1e-9);
    let groups = vec![
        ConstraintGroup::new("base", base, Motion::Fixed),
        ConstraintGroup::new(
            "top",
            top,
            Motion::Rotate { centre_m: [0.01, 0.01, 0.04], axis: [0.0, 0.0, 1.0], rate_rad_per_s: 2.0 },
        ),
    ];
    let settings = StepSettings {
        gravity_m_per_s2: Some([0.0, -9.81, 0.0]),
        preconditioner: PreconditionerKind::Jacobi,
        boundary: BoundaryPath::Projected,
        rel_tol: 1e-6,
        max_iter: 1000,
        ..StepSettings::default()
    };
    let mut cpu = Simulator::new(model, groups, settings).expect("sim");
    let mut gpu = gpu_twin(ctx, &cpu);
    let mut state = cpu.rest_state();
    let mut worst = 0.0f64;
    for _ in 0..15 {
        let rc = cpu.step(&mut state).expect("cpu");
        let rg = gpu.step().expect("gpu");
        let xg = gpu.positions().expect("positions");
        let dx = state.x.iter().zip(&xg).fold(0.0f64, |m, (c, g)| m.max((c - g).abs()));
        worst = worst.max(dx / rc.max_displacement_m);
        let tc = rc.reactions[1].torque_n_m[2];
        let tg = rg.reactions[1].torque_n_m[2];
        // As the top force of the dynamic-steps test (2e-3, a reaction after cancellation),
        // plus the GPU's torque arm: the rest position on a partially held node's free axes
        // (documented on `targets_position`), here none, and the f32 targets: 5e-3.
        assert!((tc - tg).abs() <= 5e-3 * tc.abs(), "torque CPU {tc} GPU {tg}");
    }
    println!("twist with gravity, Jacobi: worst position difference {worst:.2e} of the displacement scale");
    // The dynamic-steps test's bound (1e-4, residual and f32 matrix through the condition).
    assert!(worst <= 1e-4);
}

#[test]
fn fracture_criterion_matches_cpu_and_is_absent_without_thresholds() {
    let Some(ctx) = context() else { return };
    let mut mat = Material::SOFT_TISSUE;
    mat.fracture_threshold_pa = Some(40.0);
    let mut mesh = box_grid([6, 6, 7], [0.048; 3]);
    // Half the elements in a second region that never fractures.
    for (t, r) in mesh.region.iter_mut().enumerate() {
        *r = (t % 2) as u16;
    }
    let model = Model::new(mesh, vec![mat, Material::SOFT_TISSUE]).expect("model");
    let mut cpu = Simulator::new(model, vec![], StepSettings::default()).expect("sim");
    let mut gpu = gpu_twin(ctx, &cpu);
    let x = deformed(&cpu.model, 3, true);
    cpu.elastic_forces(&x);
    gpu.set_state(&x, &vec![0.0; x.len()], 0.0);
    gpu.element_data().expect("element pass");
    let candidates = gpu.fracture_candidates().expect("check").expect("scene has a fracture stage");
    let ratios = gpu.fracture_ratios().expect("ratios").expect("stage");
    let mut expected = Vec::new();
    let mut worst = 0.0f64;
    let mut scale = 0.0f64;
    for (e, st) in cpu.element_states().iter().enumerate() {
        let v = cpu.model.elements.volume[e];
        let s = st.s.map(|x| x / v);
        let r = match cpu.model.materials[cpu.model.mesh.region[e] as usize].fracture_threshold_pa {
            Some(t) => fissure::element::fracture_ratio(&s, t),
            None => 0.0,
        };
        scale = scale.max(r);
        worst = worst.max((r - ratios[e] as f64).abs());
        if r > 1.0 + 1e-4 {
            expected.push(e as u32);
        } else if r > 1.0 - 1e-4 {
            // Borderline in f32: accept either answer.
            if candidates.contains(&(e as u32)) {
                expected.push(e as u32);
            }
        }
    }
    println!(
        "fracture ratio: max {scale:.3}, worst GPU-CPU difference {:.2e} (relative), {} candidates",
        worst / scale,
        candidates.len()
    );
    assert!(!expected.is_empty(), "the deformed state must break some elements");
    // The ratio is the largest principal stress over the threshold: the stress's 1e-4 (the
    // element kernel test) carried through a symmetric 3x3 eigenvalue of a few more roundings.
    assert!(worst <= 1e-4 * scale);
    assert_eq!(candidates, expected);
    // A scene without thresholds has no fracture stage at all.
    let Some(ctx) = context() else { return };
    let plain = small_cube(StepSettings::default());
    let g = gpu_twin(ctx, &plain);
    assert!(g.fracture_candidates().expect("no error").is_none());
}

#[test]
fn contact_and_fracture_scene_matches_cpu() {
    dissection_matches_cpu(PreconditionerKind::Auto);
}

/// As above with the GPU's multigrid (the CPU's `auto` there is multigrid too): the same
/// elements removed at every step, the forces within the same bound.
#[test]
fn contact_and_fracture_scene_with_gpu_multigrid_matches_cpu() {
    dissection_matches_cpu(PreconditionerKind::Amg);
}

/// The blunt dissection at scale 0.5 for 120 steps on both backends (the GPU with
/// `gpu_preconditioner`), against a tight CPU reference.
fn dissection_matches_cpu(gpu_preconditioner: PreconditionerKind) {
    let Some(ctx) = context() else { return };
    drop(ctx);
    use fissure::pipeline::ScenePipeline;
    let make = |kind, rel_tol: Option<f64>| {
        let mut spec = fissure::scenes::blunt_dissection(0.5).expect("scene");
        if let Some(t) = rel_tol {
            spec.settings.rel_tol = t;
        }
        if kind == BackendKind::Gpu {
            spec.settings.preconditioner = gpu_preconditioner;
        }
        let (p, fallback) = ScenePipeline::new(spec, kind).expect("pipeline");
        assert!(fallback.is_none(), "{fallback:?}");
        p
    };
    let tol = fissure::step::StepSettings::default().rel_tol;
    let (mut cpu, mut gpu) = (make(BackendKind::Cpu, None), make(BackendKind::Gpu, None));
    // The reference: the CPU solved far tighter; the loose CPU run's distance to it is what
    // stopping CG at the scene's tolerance costs.
    let mut tight = make(BackendKind::Cpu, Some(1e-10));
    let (mut its, mut rebuilds) = (0, [0usize; 4]);
    let (mut gpu_err, mut cpu_err, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    let (mut gpu_res, mut cpu_res) = (0.0f64, 0.0f64);
    let mut first = None;
    // The f32 evaluation of the spatulas' forces on the GPU: a sliding node's force is
    // k n (n . (u - a')), u its displacement and a' its anchor less its rest position (f32
    // each, slide.wgsl); the gap's f32 error is at most about 4 roundings of
    // sum_k |n_k| (|u_k| + |a'_k|) (the two operands and the three-term dot product), times
    // k. Summed over the nodes, from the tight CPU run's state: the worst step's, in newtons.
    let u32 = f64::from(f32::EPSILON) / 2.0;
    let mut f32_force: f64 = 0.0;
    // The run's stability check (`fissure run`'s) on both backends.
    use fissure::report::stability::{RunCheck, Verdict};
    let (mut cpu_check, mut gpu_check) = (RunCheck::new(&cpu, 10), RunCheck::new(&gpu, 10));
    for _ in 0..120 {
        let rc = cpu.step().expect("cpu");
        let rg = gpu.step().expect("gpu");
        let rt = tight.step().expect("tight cpu");
        its += rg.step.cg.iterations;
        rebuilds[usize::from(rg.step.precond_rebuild.code())] += 1;
        assert!(cpu_check.record(&cpu, &rc) && gpu_check.record(&gpu, &rg), "the checks rate every step");
        {
            let b = tight.backend();
            let (x, rest) = (b.positions().expect("positions"), &b.model().mesh.rest);
            let mut worst = 0.0;
            for g in b.groups().iter().filter(|g| g.name.starts_with("spatula")) {
                let mut e = 0.0;
                for s in &g.sliding {
                    let i = s.node as usize;
                    let size: f64 = (0..3)
                        .map(|k| {
                            s.normal[k].abs() * ((x[3 * i + k] - rest[i][k]).abs() + (s.anchor_m[k] - rest[i][k]).abs())
                        })
                        .sum();
                    e += s.stiffness_n_per_m * 4.0 * u32 * size;
                }
                worst = f64::max(worst, e);
            }
            f32_force = f32_force.max(worst);
        }
        // Steps CG solved (not those at rest, stopped by the floor at a relative residual of 1).
        if !rg.step.cg.floor_limited {
            gpu_res = gpu_res.max(rg.step.cg.rel_residual);
        }
        if !rc.step.cg.floor_limited {
            cpu_res = cpu_res.max(rc.step.cg.rel_residual);
        }
        assert_eq!(rc.contact.contact_nodes, rg.contact.contact_nodes, "step {}: contact nodes", rc.step.step);
        assert_eq!(rc.removed_total, rg.removed_total, "step {}: removed elements", rc.step.step);
        if rc.removed_elements > 0 && first.is_none() {
            first = Some(rc.step.step);
        }
        let spatulas = |r: &fissure::pipeline::SceneReport| {
            r.step.reactions.iter().filter(|g| g.name.starts_with("spatula")).map(|g| g.force_n).collect::<Vec<_>>()
        };
        for ((c, g), t) in spatulas(&rc).iter().zip(spatulas(&rg)).zip(spatulas(&rt)) {
            peak = peak.max(t.iter().map(|f| f.abs()).fold(0.0, f64::max));
            for k in 0..3 {
                gpu_err = gpu_err.max((g[k] - t[k]).abs());
                cpu_err = cpu_err.max((c[k] - t[k]).abs());
            }
        }
    }
    assert_eq!(cpu.active(), gpu.active(), "same removed set");
    // The energy of the GPU's f32 state against the CPU's, at the steps the check rates: the
    // forces' error bound below leaves the states about 1e-3 apart, so 1% of the energy.
    let (ce, ge) = (cpu_check.energies().to_vec(), gpu_check.energies().to_vec());
    assert_eq!(ce.len(), 12);
    // Steps before the blades load the tissue hold rounding (1e-32 J here), which no ratio
    // rates: the comparison starts where the energy is above 1e-9 of the run's largest.
    let largest = ce.iter().map(|c| c.1).fold(0.0, f64::max);
    let worst = ce
        .iter()
        .zip(&ge)
        .filter(|(c, _)| c.1 > 1e-9 * largest)
        .map(|(c, g)| {
            assert_eq!(c.0, g.0);
            f64::max((g.1 - c.1).abs() / c.1, (g.2 - c.2).abs() / c.2.abs().max(c.1))
        })
        .fold(0.0, f64::max);
    println!("stability check: GPU energy and work within {worst:.2e} of the CPU's over {} rated steps", ce.len());
    assert!(worst < 1e-2, "GPU energy or work {worst:e} off the CPU's");
    // Both within the work done; the f32 solves may leave a step short of the tolerance (a
    // warning, counted), which the force bound below accounts for.
    for (what, check) in [("CPU", cpu_check), ("GPU", gpu_check)] {
        let r = check.finish(what.into(), String::new(), 120);
        println!("{what}: {} {:?}, energy at most {:.3} of the work", r.verdict, r.reasons, r.max_energy_ratio);
        assert!(r.finite && r.energy_bounded && r.verdict != Verdict::Unstable, "{what}: {:?}", r.reasons);
    }
    let removed = cpu.active().iter().filter(|&&a| a == 0.0).count();
    println!(
        "GPU ({gpu_preconditioner:?}): {its} CG iterations over 120 steps; preconditioner kept / refreshed / set up / updated on {rebuilds:?} steps"
    );
    let (gpu_err, cpu_err) = (gpu_err / peak, cpu_err / peak);
    println!(
        "dissection at scale 0.5, 120 steps: {removed} elements removed on both (first at step {first:?}); spatula forces against a CPU run at 1e-10: GPU {gpu_err:.2e} (worst true residual {gpu_res:.2e}), CPU at the scene's tolerance {tol:e} {cpu_err:.2e} (worst {cpu_res:.2e}), of the peak force {peak:.3e} N"
    );
    assert!(removed > 0, "the scene must fracture within 120 steps");
    // A force's error from stopping CG scales with the residual left: the GPU's is its CPU
    // twin's error scaled by the ratio of their worst true residuals, with a factor of two for
    // the different paths f32 and f64 CG take, plus the f32 evaluation of the spatulas'
    // (sliding) forces, measured above.
    let f32_term = f32_force / peak;
    println!("f32 evaluation of the spatula forces: at most {f32_term:.2e} of the peak");
    let bound = 2.0 * cpu_err * (gpu_res / cpu_res).max(1.0) + f32_term;
    assert!(gpu_err <= bound, "GPU {gpu_err:e} against the bound {bound:e} (CPU {cpu_err:e})");
}

/// A warm start further from the solution than zero in the energy norm (velocities a thousand
/// times the step's, in random directions) is dropped for zero on the GPU as on the CPU: both
/// solves start from `r = b` (an initial relative residual of 1) and, capped at 5 iterations,
/// end where the CPU's does within 1e-3 of the step's displacement (from the wild start the
/// capped solve would leave the wild velocities in, thousands of times that). The last step's
/// velocity, a good start, is kept (an initial residual below 1).
#[test]
fn a_warm_start_worse_than_zero_is_dropped_on_the_gpu_as_on_the_cpu() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings { max_iter: 5, extrapolate: false, ..StepSettings::default() };
    let mut cpu = small_cube(settings);
    let mut gpu = gpu_twin(ctx, &cpu);
    let mut state = cpu.rest_state();
    for _ in 0..4 {
        let rc = cpu.step(&mut state).expect("cpu step");
        let rg = gpu.step().expect("gpu step");
        if state.clock.step > 1 {
            assert!(rc.cg.initial_rel_residual < 0.5 && rg.cg.initial_rel_residual < 0.5, "{rc:?} {rg:?}");
        }
    }
    let vmax = state.v.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(vmax > 0.0);
    let mut rng = SplitMix64(5);
    let wild: Vec<f64> = state.v.iter().map(|v| v + 1e3 * vmax * (rng.next_f64() - 0.5)).collect();
    state.v.clone_from(&wild);
    gpu.set_state(&state.x, &wild, state.clock.time_s);
    let before = state.x.clone();
    let rc = cpu.step(&mut state).expect("cpu step");
    let rg = gpu.step().expect("gpu step");
    println!(
        "wild start: initial residual CPU {:.6} GPU {:.6}",
        rc.cg.initial_rel_residual, rg.cg.initial_rel_residual
    );
    assert!((rc.cg.initial_rel_residual - 1.0).abs() <= 1e-12);
    assert!((rg.cg.initial_rel_residual - 1.0).abs() <= 1e-5);
    let xg = gpu.positions().expect("positions");
    let step = state.x.iter().zip(&before).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    let dx = state.x.iter().zip(&xg).fold(0.0f64, |m, (c, g)| m.max((c - g).abs()));
    println!("positions after the capped solve: {:.2e} of the step's displacement", dx / step);
    assert!(dx <= 1e-3 * step, "GPU and CPU differ by {dx:e} m, the step moved {step:e} m");
}

#[test]
fn gpu_refuses_the_gauss_seidel_multigrid_smoother_and_says_why() {
    let Some(ctx) = context() else { return };
    let settings = StepSettings {
        preconditioner: PreconditionerKind::Amg,
        amg_smoother: fissure::solve::amg::SmootherKind::GaussSeidel,
        ..Default::default()
    };
    let cpu = small_cube(settings);
    let err = GpuSimulator::new(ctx, cpu.model.clone(), cpu.groups.clone(), cpu.settings)
        .err()
        .expect("the GPU's cycle has no Gauss-Seidel");
    assert!(err.to_string().contains("Gauss-Seidel"), "{err}");
}

/// The sliding-node kernels (`slide.wgsl`, through `run::run_slides`) against the f64 formulas
/// on the same f32-rounded inputs: `A_ii += dt^2 k n n^T`, `b_i += dt (k n (n . (a - u_i)) + f)`
/// and the force `k n (n . (u'_i - a)) - f`. Each value is a sum of a few terms of f32 inputs,
/// so it agrees to a few units of f32 roundoff (6e-8) of the terms' magnitudes: 1e-6.
#[test]
fn sliding_node_kernels_match_the_spring_formulas() {
    let Some(ctx) = context() else { return };
    use fissure::backend::gpu::run;
    use fissure::constraints::SlidingNode;
    let model = Model::new(box_grid([6, 6, 6], [0.02; 3]), vec![Material::SOFT_TISSUE]).expect("model");
    let n = model.num_nodes();
    let mut rng = SplitMix64(11);
    let mut r = |s: f64| ((2.0 * rng.next_f64() - 1.0) * s) as f32;
    let values: Vec<f32> = (0..9 * model.pattern.nnz()).map(|_| r(10.0)).collect();
    let rhs: Vec<f32> = (0..3 * n).map(|_| r(1e-3)).collect();
    let u: Vec<f32> = (0..3 * n).map(|_| r(1e-3)).collect();
    let u_after: Vec<f32> = (0..3 * n).map(|_| r(1e-3)).collect();
    let top = model.mesh.nodes_on_plane(2, 0.02, 1e-9);
    let slides: Vec<SlidingNode> = top
        .iter()
        .map(|&node| {
            let v = [f64::from(r(1.0)), f64::from(r(1.0)), 1.0];
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            // Anchor offsets and normals that are f32 already, so both sides read the same.
            let a = [r(1e-3), r(1e-3), r(1e-3)].map(f64::from);
            let rest = model.mesh.rest[node as usize];
            SlidingNode {
                node,
                anchor_m: std::array::from_fn(|k| rest[k] + a[k]),
                normal: v.map(|c| f64::from((c / len) as f32)),
                stiffness_n_per_m: f64::from(r(1e3).abs() + 1.0),
                friction_n: [r(1e-3), r(1e-3), 0.0].map(f64::from),
            }
        })
        .collect();
    let dt = 0.02f32;
    let input = run::SlidesInput {
        model: &model,
        values: &values,
        rhs: &rhs,
        displacement: &u,
        displacement_after: &u_after,
        slides: &slides,
        dt_s: dt,
    };
    let out = run::run_slides(&ctx.device, &ctx.queue, &input).expect("run");
    let dt = f64::from(dt);
    let (mut want_values, mut want_rhs) = (values.iter().map(|&v| f64::from(v)).collect::<Vec<_>>(), Vec::new());
    want_rhs.extend(rhs.iter().map(|&v| f64::from(v)));
    let mut want_force = Vec::new();
    let mut scale_values = vec![0.0f64; values.len()];
    for s in &slides {
        let i = s.node as usize;
        let rest = model.mesh.rest[i];
        let a: [f64; 3] = std::array::from_fn(|k| f64::from((s.anchor_m[k] - rest[k]) as f32));
        let (nv, k) = (s.normal, f64::from(s.stiffness_n_per_m as f32));
        let pos = model.pattern.find(i, i).expect("diagonal block");
        for p in 0..3 {
            for q in 0..3 {
                want_values[9 * pos + 3 * p + q] += dt * dt * k * nv[p] * nv[q];
                scale_values[9 * pos + 3 * p + q] = dt * dt * k + f64::from(values[9 * pos + 3 * p + q]).abs();
            }
        }
        let gap: f64 = (0..3).map(|c| nv[c] * (a[c] - f64::from(u[3 * i + c]))).sum();
        let gap_after: f64 = (0..3).map(|c| nv[c] * (f64::from(u_after[3 * i + c]) - a[c])).sum();
        for c in 0..3 {
            want_rhs[3 * i + c] += dt * (k * gap * nv[c] + s.friction_n[c]);
            want_force.push(k * gap_after * nv[c] - s.friction_n[c]);
        }
    }
    let worst = |got: &[f32], want: &[f64], scale: &dyn Fn(usize) -> f64| {
        assert_eq!(got.len(), want.len());
        got.iter().zip(want).enumerate().map(|(i, (&g, &w))| (f64::from(g) - w).abs() / scale(i)).fold(0.0, f64::max)
    };
    let kmax = slides.iter().map(|s| s.stiffness_n_per_m).fold(0.0, f64::max);
    let e_values = worst(&out.values, &want_values, &|i| scale_values[i].max(f64::from(values[i]).abs()).max(1e-30));
    let e_rhs = worst(&out.rhs, &want_rhs, &|i| f64::from(rhs[i]).abs() + dt * (kmax * 4e-3 + 1e-3));
    let e_force = worst(&out.forces, &want_force, &|_| kmax * 4e-3 + 1e-3);
    println!("sliding kernels: worst relative error values {e_values:.2e}, rhs {e_rhs:.2e}, forces {e_force:.2e}");
    assert!(out.forces.iter().any(|&f| f != 0.0), "the forces are written");
    assert!(e_values <= 1e-6 && e_rhs <= 1e-6 && e_force <= 1e-6);
}

/// A device whose largest storage binding is 64 KiB: the cube's matrix (93 KB) does not fit. The simulator refuses it before creating anything, naming the buffer
/// and the limit, and `backend::open` falls back to the CPU with that message (without the
/// check, wgpu's default error handler panics on the first oversized buffer).
#[test]
fn a_scene_over_the_device_limits_falls_back_to_the_cpu_with_the_reason() {
    let Some(ctx) = context() else { return };
    drop(ctx);
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default())).expect("adapter");
    let limits = wgpu::Limits { max_storage_buffer_binding_size: 1 << 16, ..adapter.limits() };
    let (device, queue) = pollster::block_on(
        adapter.request_device(&wgpu::DeviceDescriptor { required_limits: limits, ..Default::default() }),
    )
    .expect("device with small limits");
    let cpu = small_cube(StepSettings::default());
    let values = 36 * cpu.model.pattern.nnz();
    assert!(values > 1 << 16, "the matrix ({values} bytes) must exceed the limit");
    let tiny = || GpuContext::from_device(device.clone(), queue.clone(), adapter.get_info());
    let err = GpuSimulator::new(tiny(), cpu.model.clone(), cpu.groups.clone(), cpu.settings).err().expect("refused");
    let msg = err.to_string();
    assert!(msg.contains("matrix values") && msg.contains("max_storage_buffer_binding_size"), "{msg}");
    let (backend, fallback) =
        fissure::backend::open(cpu.model.clone(), cpu.groups.clone(), cpu.settings, BackendKind::Gpu, Some(tiny()))
            .expect("opens on the CPU");
    assert_eq!(backend.kind(), BackendKind::Cpu);
    assert!(fallback.expect("a message").contains("matrix values"));
}

/// A step that produces a non-finite value (a NaN external force) fails with `NonFinite` and
/// leaves the GPU state as it was before the step: positions bit for bit, and the clock.
#[test]
fn a_non_finite_gpu_step_leaves_the_state_as_before() {
    let Some(ctx) = context() else { return };
    let cpu = small_cube(StepSettings::default());
    let mut g = gpu_twin(ctx, &cpu);
    for _ in 0..3 {
        g.step().expect("finite step");
    }
    let (before, clock) = (g.positions().expect("positions"), fissure::Backend::clock(&g));
    let mut f = vec![0.0; 3 * cpu.model.num_nodes()];
    f[3 * (cpu.model.num_nodes() / 2)] = f64::NAN;
    g.set_external_force(&f);
    let err = g.step().expect_err("a NaN force fails the step");
    assert!(matches!(err, fissure::backend::gpu::GpuError::NonFinite { .. }), "{err}");
    let after = g.positions().expect("positions");
    assert!(before.iter().zip(&after).all(|(a, b)| a.to_bits() == b.to_bits()), "positions changed");
    let now = fissure::Backend::clock(&g);
    assert_eq!((now.step, now.time_s), (clock.step, clock.time_s));
}

/// The fracture read-back reads the candidate count, then only the candidates: a step with
/// the criterion creates no staging buffer, on the full-size dissection mesh whose whole
/// candidate array (4 (ne + 1) bytes) is larger than the read-back buffer.
#[test]
fn gpu_steps_with_the_fracture_criterion_create_no_buffer() {
    let Some(ctx) = context() else { return };
    let spec = fissure::scenes::blunt_dissection(1.0).expect("scene");
    let ne = spec.model.num_tets();
    let mut g = GpuSimulator::new(ctx, spec.model, spec.groups, spec.settings).expect("gpu scene");
    g.step().expect("step");
    let before = fissure::backend::gpu::staging_buffers_created();
    for _ in 0..3 {
        g.step().expect("step");
        assert!(g.fracture_candidates().expect("read").is_some_and(|c| c.len() <= ne));
    }
    assert_eq!(fissure::backend::gpu::staging_buffers_created(), before, "a step created a staging buffer");
}

/// The GPU's absolute residual floor (an error of 1e-10 of the scene's size per DOF) stops a
/// solve whose right-hand side is that small before the relative tolerance is met; such a step
/// says so (`floor_limited`) instead of passing as met. A top face moved by 1 um per step
/// makes the relative tolerance (1e-6 of the right-hand side) smaller than the floor.
#[test]
fn a_gpu_solve_stopped_by_the_floor_above_the_tolerance_is_flagged() {
    let Some(ctx) = context() else { return };
    let model = Model::new(box_grid([5, 5, 5], [0.02; 3]), vec![Material::SOFT_TISSUE]).expect("model");
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let top = model.mesh.nodes_on_plane(2, 0.02, 1e-9);
    let groups = vec![
        ConstraintGroup::new("base", base, Motion::Fixed),
        ConstraintGroup::new("top", top, Motion::Translate { velocity_m_per_s: [0.0, 0.0, -1e-6 / 0.02] }),
    ];
    let settings = StepSettings { dt_s: 0.02, ..StepSettings::default() };
    let mut g = GpuSimulator::new(ctx, model, groups, settings).expect("gpu scene");
    let r = g.step().expect("step");
    println!("tiny motion on the GPU: {:?}", r.cg);
    assert!(r.cg.rel_residual > settings.rel_tol, "the floor stopped the solve above the tolerance");
    assert!(r.cg.floor_limited, "and the step says so");
}

/// The residual a GPU step reports is the true `|P (b - A x)| / |P b|` of the answer it
/// kept, not the CG's recursive one (which, in f32, runs below the true residual once that
/// stalls at f32 rounding): recomputed here in f64 from the f32 matrix, right-hand side and
/// answer the GPU holds, on a soft cube and on a stiff, nearly incompressible one (E = 1 MPa,
/// nu = 0.499: the f32 solve stalls there, and the recursive residual leaves the true one).
///
/// How close the f32 evaluation can be: the last subtraction `b_i - (A x)_i` is exact when
/// the two are within a factor 2 (Sterbenz), which they are near convergence, so the error is
/// the accumulation of `(A x)_i`, a few f32 roundings of `|b_i|` of random sign, against a
/// residual of 1e-6 to 1e-4 of `|b|`: a few percent of it at 1e-6, less above. The test allows
/// 10%, plus the two norms' tree sums (64 levels at most, `gamma_64` relative each). A
/// recursive residual misses the true one by a factor on a stalled solve.
#[test]
fn the_gpu_reports_the_true_residual_of_its_answer() {
    let Some(ctx) = context() else { return };
    let u = f64::from(f32::EPSILON) / 2.0;
    let gamma64 = 64.0 * u / (1.0 - 64.0 * u);
    let stiff = Material { young_modulus_pa: 1e6, poisson_ratio: 0.499, ..Material::SOFT_TISSUE };
    for (name, material) in [("soft", Material::SOFT_TISSUE), ("stiff", stiff)] {
        let settings = StepSettings { rel_tol: 1e-6, max_iter: 400, ..StepSettings::default() };
        let cpu = CubeProblem { nodes: [6, 6, 7], material, ..CubeProblem::default() }.build(settings).expect("scene");
        let pattern = cpu.model.pattern.clone();
        let mut gpu = gpu_twin(ctx.clone(), &cpu);
        for step in 0..8 {
            let r = gpu.step().expect("gpu step");
            let values = gpu.matrix_values().expect("matrix");
            let fissure::backend::gpu::LastSolve { rhs: b, solution: x, mask } = gpu.last_solve().expect("last solve");
            let (mut r2, mut b2) = (0.0f64, 0.0f64);
            for i in 0..pattern.nrows {
                for c in 0..3 {
                    let d = 3 * i + c;
                    if mask[d] != 0 {
                        continue;
                    }
                    let mut ax = 0.0f64;
                    // The kernel multiplies by x on every column (the held DOFs' too).
                    for k in pattern.row_ptr[i] as usize..pattern.row_ptr[i + 1] as usize {
                        for cc in 0..3 {
                            let j = 3 * pattern.cols[k] as usize + cc;
                            ax += f64::from(values[9 * k + 3 * c + cc]) * f64::from(x[j]);
                        }
                    }
                    r2 += (f64::from(b[d]) - ax).powi(2);
                    b2 += f64::from(b[d]).powi(2);
                }
            }
            let true_rel = (r2 / b2).sqrt();
            let allowed = (0.1 + 2.0 * gamma64) * true_rel;
            let gap = (r.cg.rel_residual - true_rel).abs();
            println!(
                "{name} cube step {}: {} it, reported {:.4e}, recomputed in f64 {true_rel:.4e} ({:.1}% apart), converged {}, floor {}",
                step + 1,
                r.cg.iterations,
                r.cg.rel_residual,
                100.0 * gap / true_rel,
                r.cg.converged,
                r.cg.floor_limited
            );
            assert!(gap <= allowed, "{name} step {}: reported {:e}, true {true_rel:e}", step + 1, r.cg.rel_residual);
        }
    }
}

/// The release tug on the GPU: contact nodes that would pull the retracting blade are let go
/// in the same step, which is solved again from the state before it (the undo copies the
/// state on the device); the tissue never pulls the blade by more than f32 noise, and a step
/// undone and solved again gives the step it undid.
#[test]
fn a_retracting_blade_on_the_gpu_never_pulls_the_tissue() {
    let Some(ctx) = context() else { return };
    for friction in [fissure::contact::Friction::Sticking, fissure::contact::Friction::Frictionless] {
        let spec = common::tug_scene(friction);
        let (mut scene, fallback) =
            fissure::pipeline::ScenePipeline::new_on(spec, BackendKind::Gpu, Some(ctx.clone())).expect("scene");
        assert!(fallback.is_none(), "{fallback:?}");
        let (peak, worst, resolves, _) = common::run_tug(&mut scene);
        println!(
            "gpu {friction:?}: peak push {peak:.4e} N, strongest pull {:.3e} N, {resolves} steps solved again",
            -worst
        );
        assert!(peak > 1e-3 && resolves > 0);
        assert!(-worst <= 1e-4 * peak, "{friction:?}: the tissue pulls the blade by {:.3e} N", -worst);
    }
    // Undo: the same step twice from the same state.
    let cpu = small_cube(StepSettings::default());
    let mut g = gpu_twin(ctx, &cpu);
    g.keep_undo(true);
    for _ in 0..3 {
        g.step().expect("step");
    }
    let once = g.positions().expect("positions");
    assert!(g.undo_step(), "a kept step can be undone");
    assert!(!g.undo_step(), "only once");
    g.step().expect("step");
    let again = g.positions().expect("positions");
    let scale = once.iter().zip(&cpu.model.rest_flat()).map(|(a, r)| (a - r).abs()).fold(0.0, f64::max);
    let diff = once.iter().zip(&again).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    println!("undo and solve again: {diff:.3e} m apart (motion {scale:.3e} m)");
    assert!(scale > 0.0 && diff <= 1e-5 * scale, "{diff} vs {scale}");
}

/// The GPU's extrapolated warm start under an iteration cap far below convergence: a compressed
/// block released, damped, at the scenes' time step, with CG capped at 1 and 2 iterations.
/// `2 v_i - v_(i-1)` after a capped solve carries its error forward, doubled along the last
/// change, and the steps feed on it (on the CPU the same loop blew the energy up to 1e147 of
/// the released energy at cap 1, and to a non-finite value by step 236 at cap 2): the GPU
/// extrapolates only from a step that converged. The block must stay within its released
/// displacement and relax towards rest.
#[test]
fn capped_gpu_solves_do_not_feed_back_through_the_extrapolated_start() {
    let Some(ctx) = context() else { return };
    let (w, h) = (0.02, 0.03);
    let mut cpu = common::pushed_box(
        [5, 5, 8],
        [w, w, h],
        common::material(1000.0, 0.45),
        Motion::Translate { velocity_m_per_s: [0.0, 0.0, -0.05 * h] },
        common::settings(20e-3, 1e-12, 5000),
    );
    let mut compressed = cpu.rest_state();
    compressed.clock.time_s = 1.0;
    cpu.solve_static(&mut compressed, 30, 1e-12).expect("static compression");
    cpu.groups.retain(|g| g.name != "top");
    let rest: Vec<f64> = cpu.model.mesh.rest.iter().flatten().copied().collect();
    // The largest node displacement (as the step report measures it).
    let largest = |x: &[f64]| {
        x.chunks_exact(3)
            .zip(rest.chunks_exact(3))
            .fold(0.0f64, |m, (p, q)| m.max(common::norm3([p[0] - q[0], p[1] - q[1], p[2] - q[2]])))
    };
    let released = largest(&compressed.x);
    for cap in [1, 2, 5] {
        let settings =
            StepSettings { preconditioner: PreconditionerKind::BlockJacobi, ..common::settings(20e-3, 1e-6, cap) };
        let mut g = GpuSimulator::new(ctx.clone(), cpu.model.clone(), cpu.groups.clone(), settings).expect("gpu scene");
        g.set_state(&compressed.x, &compressed.v, 0.0);
        let (mut worst, mut unconverged, steps) = (0.0f64, 0, 300);
        for i in 0..steps {
            let r = g.step().unwrap_or_else(|e| panic!("cap {cap} step {i}: {e}"));
            unconverged += usize::from(!r.cg.converged);
            worst = worst.max(r.max_displacement_m);
        }
        let last = largest(&g.positions().expect("positions"));
        println!(
            "GPU, cap {cap}: {unconverged}/{steps} unconverged, largest displacement {:.3} of the released, last {:.3e}",
            worst / released,
            last / released
        );
        assert!(worst <= 1.05 * released, "cap {cap}: displacement {worst:e} m, released from {released:e} m");
        // From the last velocity alone one iteration a step relaxes the block slowly (0.45 of
        // the released displacement left after 300 steps at cap 1, 7e-4 at cap 2, 3e-6 at cap 5
        // on lavapipe); it must not grow.
        assert!(last <= 0.5 * released, "cap {cap}: still {last:e} m off rest after {steps} steps");
    }
}
