//! Every GPU kernel on its own (`fissure::backend::gpu::run`) against the CPU f64 reference,
//! computed here from the core's public functions, on small generated meshes: one parity test
//! per runner, each with its tolerance stated beside it and printing the worst error it saw.
//!
//! The inputs are rounded to f32 once and both sides read the same rounded values, so an error
//! measures the kernel's f32 arithmetic. Local kernels are compared value by value, relative to
//! the sum of the magnitudes of the terms that form the value (the scale its rounding errors
//! are bounded by: with f32's unit roundoff u = 6e-8 a sum of k terms is off by at most about
//! k u of that scale); reductions and products are scaled the same way, by the norms of what
//! they sum. Every test also checks the output's size, that it is finite and not all zero.
//!
//! One file (over 700 lines) on purpose: the tests share one deformed mesh, its f32-rounded
//! inputs and the comparison helpers, and read as one table of kernel against reference.
//!
//! Like `tests/gpu.rs`: without an adapter these tests say on standard error that they skip,
//! except with `FISSURE_REQUIRE_GPU=1` (`.ci/run`), where a missing adapter is a failure.
#![cfg(feature = "gpu")]
#![allow(clippy::unwrap_used)]

mod common;

use fissure::backend::gpu::GpuContext;
use fissure::backend::gpu::run::{self, RECORD_LEN, SystemInput};
use fissure::element::{ElementState, element_record, node_force, pair_index, rotated_block, stiffness_block};
use fissure::mesh::generate::{SplitMix64, box_grid};
use fissure::solve::{BlockDiagonal, CgSettings, CgWorkspace, Preconditioner, PreconditionerKind, Projected, pcg};
use fissure::sparse::{Block, BlockCsr, block_rows};
use fissure::step::StepSettings;
use fissure::{Material, Model};

fn context() -> Option<GpuContext> {
    common::gpu_context()
}

/// A 24 mm cube of 9^3 = 729 nodes (3 workgroups of the 256-wide reductions) and 2,560
/// tetrahedra of soft tissue.
fn cube_model() -> Model {
    Model::new(box_grid([9, 9, 9], [0.024; 3]), vec![Material::SOFT_TISSUE]).expect("model")
}

/// Grid spacing of [`cube_model`], metres.
const SPACING_M: f64 = 0.003;

/// Uniform in `[-1, 1)`.
fn sym(rng: &mut SplitMix64) -> f64 {
    2.0 * rng.next_f64() - 1.0
}

/// A random f32 vector of `len` values in `[-scale, scale)`.
fn random(rng: &mut SplitMix64, len: usize, scale: f64) -> Vec<f32> {
    (0..len).map(|_| (scale * sym(rng)) as f32).collect()
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// A displacement with a large rotation (0.8 rad), 3-8 % stretches, a bend and noise; with
/// `invert`, two interior nodes pushed 1.5 spacings through their neighbours.
fn displacement(model: &Model, seed: u64, invert: bool) -> Vec<f32> {
    let mut rng = SplitMix64(seed);
    let (angle, axis) = (0.8f64, [1.0f64 / 14f64.sqrt(), 2.0 / 14f64.sqrt(), 3.0 / 14f64.sqrt()]);
    let (s, c) = angle.sin_cos();
    let k = |i: usize, j: usize| axis[i] * axis[j] * (1.0 - c);
    let r = [
        [c + k(0, 0), k(0, 1) - s * axis[2], k(0, 2) + s * axis[1]],
        [k(1, 0) + s * axis[2], c + k(1, 1), k(1, 2) - s * axis[0]],
        [k(2, 0) - s * axis[1], k(2, 1) + s * axis[0], c + k(2, 2)],
    ];
    let stretch = [1.08, 0.94, 1.03];
    let centre = 0.012;
    let mut u = Vec::with_capacity(3 * model.num_nodes());
    for p in &model.mesh.rest {
        let y = [0, 1, 2].map(|i| stretch[i] * (p[i] - centre));
        let bend = 0.002 * (std::f64::consts::PI * p[2] / 0.024).sin();
        for i in 0..3 {
            let x = centre + r[i][0] * y[0] + r[i][1] * y[1] + r[i][2] * y[2];
            let extra = if i == 0 { bend } else { 0.0 } + 0.04 * SPACING_M * sym(&mut rng);
            u.push((x + extra - p[i]) as f32);
        }
    }
    if invert {
        for q in [[0.012, 0.012, 0.012], [0.006, 0.015, 0.009]] {
            let n = model.mesh.nearest_node(q) as usize;
            u[3 * n + 2] += (1.5 * SPACING_M) as f32;
        }
    }
    u
}

/// The CPU element phase at displacement `u` (from identity frames), with the mask values
/// `mask`; also how many elements are inverted.
fn cpu_states(model: &Model, u: &[f32], mask: &[f64]) -> (Vec<ElementState>, usize) {
    let mut inverted = 0;
    let states = (0..model.num_tets())
        .map(|e| {
            let x = model.mesh.tets[e].map(|n| {
                let n = n as usize;
                [0, 1, 2].map(|k| model.mesh.rest[n][k] + f64::from(u[3 * n + k]))
            });
            let el = &model.elements;
            let (st, flags) = element_record(&x, &el.grads[e], &el.coef[e], mask[e], &mut [1.0, 0.0, 0.0, 0.0]);
            inverted += usize::from(flags.inverted);
            st
        })
        .collect();
    (states, inverted)
}

/// The records as the GPU lays them out ([`RECORD_LEN`] floats per element).
fn records_f32(states: &[ElementState]) -> Vec<f32> {
    states
        .iter()
        .flat_map(|st| {
            let mut r = [0.0f32; RECORD_LEN];
            for a in 0..4 {
                for k in 0..3 {
                    r[3 * a + k] = st.h[a][k] as f32;
                }
            }
            for k in 0..6 {
                r[12 + k] = st.s[k] as f32;
            }
            r[18] = st.w as f32;
            r
        })
        .collect()
}

/// The element states that f32 records hold.
fn states_of(records: &[f32]) -> Vec<ElementState> {
    records
        .chunks_exact(RECORD_LEN)
        .map(|r| {
            let v = |i: usize| f64::from(r[i]);
            ElementState {
                h: [0, 1, 2, 3].map(|a| [v(3 * a), v(3 * a + 1), v(3 * a + 2)]),
                s: [12, 13, 14, 15, 16, 17].map(v),
                w: v(18),
                pad: 0.0,
            }
        })
        .collect()
}

/// `A = c_k K + c_m M` by the CPU reduction lists; with `magnitudes`, the same sums of the
/// magnitudes of every term instead (the scale of each value's rounding error).
fn assemble(model: &Model, states: &[ElementState], c_k: f64, c_m: f64, magnitudes: bool) -> BlockCsr {
    let mut a = model.pattern.clone();
    let diag: Vec<f64> = model.mass.iter().map(|m| c_m * m).collect();
    model.lists.assemble_blocks(&mut a.values, Some(&diag), |slot| {
        let (e, ia, ib) = ((slot >> 4) as usize, ((slot >> 2) & 3) as usize, (slot & 3) as usize);
        let (st, k) = (&states[e], &model.elements.coef[e]);
        block_rows(&if magnitudes {
            let s = (c_k * st.w).abs();
            let abs = |h: [f64; 3]| h.map(f64::abs);
            let gab = (s * k.gg[pair_index(ia, ib)]).abs();
            stiffness_block(&abs(st.h[ia]), &abs(st.h[ib]), s * k.vl.abs(), s * k.vm.abs(), gab)
        } else {
            rotated_block(st, k, ia, ib, c_k)
        })
    });
    a
}

/// `|A| |x|` row by row.
fn abs_times(a: &BlockCsr, x: &[f64]) -> Vec<f64> {
    let abs = BlockCsr { values: a.values.iter().map(|b| b.map(f64::abs)).collect(), ..a.clone() };
    let xa: Vec<f64> = x.iter().map(|v| v.abs()).collect();
    let mut y = vec![0.0; x.len()];
    abs.spmv(&xa, &mut y);
    y
}

/// A deformed cube with removed elements, its f32 element records, the system matrix they
/// assemble to (rounded to f32: the input of the matrix kernels on both sides) and a
/// projection: the bottom face fixed on every axis and one top node on x only.
struct Fixture {
    model: Model,
    u: Vec<f32>,
    records: Vec<f32>,
    states: Vec<ElementState>,
    a: BlockCsr,
    values: Vec<f32>,
    constrained: Vec<bool>,
    dof_mask: Vec<u32>,
    fixed: Vec<u32>,
}

fn fixture() -> Fixture {
    let model = cube_model();
    let u = displacement(&model, 7, false);
    // Every 7th element removed.
    let mask: Vec<f64> = (0..model.num_tets()).map(|e| if e % 7 == 3 { 0.0 } else { 1.0 }).collect();
    let records = records_f32(&cpu_states(&model, &u, &mask).0);
    let states = states_of(&records);
    let c = StepSettings::default().system_coefficients();
    let mut a = assemble(&model, &states, c.stiffness, c.mass, false);
    for v in a.values.iter_mut().flatten() {
        *v = *v as f32 as f64;
    }
    let values: Vec<f32> = a.values.iter().flatten().map(|&v| v as f32).collect();
    let mut constrained = vec![false; 3 * model.num_nodes()];
    for n in model.mesh.nodes_on_plane(2, 0.0, 1e-9) {
        constrained[3 * n as usize..3 * n as usize + 3].fill(true);
    }
    constrained[3 * model.mesh.nearest_node([0.012, 0.012, 0.024]) as usize] = true;
    let dof_mask = constrained.iter().map(|&c| u32::from(c)).collect();
    let fixed = (0..constrained.len() as u32).filter(|&d| constrained[d as usize]).collect();
    Fixture { model, u, records, states, a, values, constrained, dof_mask, fixed }
}

impl Fixture {
    fn system(&self) -> SystemInput<'_> {
        SystemInput { model: &self.model, values: &self.values, dof_mask: &self.dof_mask }
    }

    fn n3(&self) -> usize {
        3 * self.model.num_nodes()
    }

    /// `P v` (zero on the constrained DOFs).
    fn project(&self, v: &mut [f32]) {
        for (x, &c) in v.iter_mut().zip(&self.constrained) {
            if c {
                *x = 0.0;
            }
        }
    }
}

/// `max_i |gpu_i - cpu_i| / scale(i)`, after checking the sizes, that the GPU values are finite
/// and that neither side is all zero. A zero scale demands exact equality.
fn worst(what: &str, gpu: &[f32], cpu: &[f64], scale: impl Fn(usize) -> f64) -> f64 {
    assert_eq!(gpu.len(), cpu.len(), "{what}: {} GPU values for {} CPU values", gpu.len(), cpu.len());
    assert!(cpu.iter().any(|&v| v != 0.0), "{what}: the reference is all zero (a test that cannot fail)");
    assert!(gpu.iter().any(|&v| v != 0.0), "{what}: the GPU output is all zero");
    let mut w = 0.0f64;
    for (i, (&g, &c)) in gpu.iter().zip(cpu).enumerate() {
        let g = f64::from(g);
        assert!(g.is_finite(), "{what}[{i}]: GPU value {g} (CPU {c})");
        let s = scale(i);
        let e = if s > 0.0 {
            (g - c).abs() / s
        } else if g == c {
            0.0
        } else {
            f64::INFINITY
        };
        w = w.max(e);
    }
    w
}

/// Prints the worst error against its tolerance and asserts it.
fn check(what: &str, err: f64, tol: f64) {
    println!("{what}: worst error {err:.2e} (tolerance {tol:.0e})");
    assert!(err <= tol, "{what}: error {err:.3e} exceeds the tolerance {tol:.0e}");
}

#[test]
fn element_kernel_matches_element_record_including_inverted_elements() {
    let Some(ctx) = context() else { return };
    let model = cube_model();
    let ne = model.num_tets();
    let mask: Vec<f64> = (0..ne).map(|e| if e % 5 == 1 { 0.0 } else { 1.0 }).collect();
    for (seed, invert) in [(1, false), (2, true)] {
        let u = displacement(&model, seed, invert);
        let (cpu, inverted) = cpu_states(&model, &u, &mask);
        let input = run::ElementInput { model: &model, displacement: &u, frames: None, mask: &f32s(&mask) };
        let out = run::run_element(&ctx.device, &ctx.queue, &input).unwrap();
        assert_eq!(out.records.len(), RECORD_LEN * ne);
        assert_eq!(out.frames.len(), 9 * ne);
        assert_eq!(out.inverted as usize, inverted, "seed {seed}: inverted elements");
        assert_eq!(out.non_finite, 0);
        assert!(!invert || inverted > 0, "the inverted case must contain inverted elements");
        let cpu_rec: Vec<f64> = cpu
            .iter()
            .flat_map(|st| st.h.iter().flatten().copied().chain(st.s).chain([st.w, 0.0]).collect::<Vec<_>>())
            .collect();
        // h_a = R g_a: each component relative to |g_a| = |h_a| (R is a rotation), 1e-5.
        // S = V R sigma R^T: each component relative to the element's largest |S_k|, 1e-4
        // (the strain sym(F R^T) - I is formed from F - R, whose f32 rounding is about u |F|
        // whatever the strain: relative to S it grows as the strain shrinks, to a few 1e-5 at
        // the 3-8 % strains here).
        // w is copied exactly.
        let scale = |i: usize| {
            let (e, k) = (i / RECORD_LEN, i % RECORD_LEN);
            let st = &cpu[e];
            match k {
                0..12 => st.h[k / 3].iter().map(|v| v * v).sum::<f64>().sqrt(),
                12..18 => st.s.iter().fold(0.0f64, |m, v| m.max(v.abs())),
                _ => 0.0,
            }
        };
        let h_err = worst("h", &out.records, &cpu_rec, |i| if i % RECORD_LEN < 12 { scale(i) } else { f64::INFINITY });
        let s_err = worst("S", &out.records, &cpu_rec, |i| {
            if (12..18).contains(&(i % RECORD_LEN)) { scale(i) } else { f64::INFINITY }
        });
        let w_err = worst("w", &out.records, &cpu_rec, |i| if i % RECORD_LEN >= 18 { 0.0 } else { f64::INFINITY });
        println!("seed {seed}: {inverted} inverted elements, {} removed", mask.iter().filter(|&&w| w == 0.0).count());
        check("element h_a (per vector)", h_err, 1e-5);
        check("element S (per element)", s_err, 1e-4);
        check("element w", w_err, 0.0);
        // Warm-started from the frames it wrote, the kernel gives the same records.
        let again = run::ElementInput { frames: Some(&out.frames), ..input };
        let out2 = run::run_element(&ctx.device, &ctx.queue, &again).unwrap();
        let h2 =
            worst("h warm", &out2.records, &cpu_rec, |i| if i % RECORD_LEN < 12 { scale(i) } else { f64::INFINITY });
        check("element h_a warm-started from its own frames", h2, 1e-5);
    }
}

#[test]
fn matrix_assembly_matches_reduction_lists_with_removed_elements() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let c = StepSettings::default().system_coefficients();
    let input = run::MatrixInput { model: &f.model, records: &f.records, c_k: c.stiffness as f32, c_m: c.mass as f32 };
    let gpu = run::run_assemble_matrix(&ctx.device, &ctx.queue, &input).unwrap();
    let flat = |a: &BlockCsr| a.values.iter().flatten().copied().collect::<Vec<f64>>();
    let cpu = flat(&assemble(&f.model, &f.states, c.stiffness, c.mass, false));
    let mag = flat(&assemble(&f.model, &f.states, c.stiffness, c.mass, true));
    // Per value, relative to the sum of the magnitudes of its terms (at most 3 per element
    // block and 24 blocks per node: about 70 u = 4e-6 in the worst case), 1e-5.
    check("assembled A (per value)", worst("A", &gpu, &cpu, |i| mag[i]), 1e-5);
    // The removed elements matter: the GPU matrix is far from the one without them.
    let all = vec![1.0; f.model.num_tets()];
    let unmasked = states_of(&records_f32(&cpu_states(&f.model, &f.u, &all).0));
    let full = flat(&assemble(&f.model, &unmasked, c.stiffness, c.mass, false));
    let full_mag = flat(&assemble(&f.model, &unmasked, c.stiffness, c.mass, true));
    let moved = worst("A unmasked", &gpu, &full, |i| full_mag[i]);
    println!("assembled A against the matrix without removed elements: {moved:.2e}");
    assert!(moved > 1e-2, "removing elements must change the matrix");
}

#[test]
fn rhs_assembly_matches_node_lists_with_removed_elements_and_gravity() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let n = f.model.num_nodes();
    // Velocities, external forces and a (strong) gravity of the size of the elastic forces,
    // so that each term of b weighs in the comparison.
    let mut rng = SplitMix64(21);
    let v = random(&mut rng, 3 * n, 2.0);
    let fext = random(&mut rng, 3 * n, 3e-3);
    let (dt, g) = (0.02f32, [40.0f32, -98.1, 15.0]);
    let input = run::RhsInput {
        model: &f.model,
        records: &f.records,
        velocity: &v,
        external_force: &fext,
        dt_s: dt,
        gravity_m_per_s2: Some(g),
    };
    let gpu = run::run_assemble_rhs(&ctx.device, &ctx.queue, &input).unwrap();
    let (dt, g) = (f64::from(dt), g.map(f64::from));
    let (v, fext) = (f64s(&v), f64s(&fext));
    let m = &f.model.mass;
    let mut cpu = vec![0.0; 3 * n];
    f.model.lists.assemble_nodes(
        &mut cpu,
        |slot| node_force(&f.states[(slot >> 2) as usize], (slot & 3) as usize),
        |i, fel| [0, 1, 2].map(|k| m[i] * v[3 * i + k] + dt * (fel[k] + fext[3 * i + k] + m[i] * g[k])),
    );
    let mut mag = vec![0.0; 3 * n];
    f.model.lists.assemble_nodes(
        &mut mag,
        |slot| {
            let st = &f.states[(slot >> 2) as usize];
            let abs = ElementState { h: st.h.map(|h| h.map(f64::abs)), s: st.s.map(f64::abs), w: st.w.abs(), pad: 0.0 };
            node_force(&abs, (slot & 3) as usize).map(f64::abs)
        },
        |i, fel| {
            [0, 1, 2].map(|k| (m[i] * v[3 * i + k]).abs() + dt * (fel[k] + fext[3 * i + k].abs() + (m[i] * g[k]).abs()))
        },
    );
    // Per value, relative to the sum of the magnitudes of its terms, 1e-5.
    check("assembled b (per value)", worst("b", &gpu, &cpu, |i| mag[i]), 1e-5);
}

#[test]
fn fracture_check_matches_cpu_criterion_and_skips_removed_elements() {
    let Some(ctx) = context() else { return };
    let mut mesh = box_grid([9, 9, 9], [0.024; 3]);
    // Odd elements in a second region that never fractures.
    for (t, r) in mesh.region.iter_mut().enumerate() {
        *r = (t % 2) as u16;
    }
    let mut model = Model::new(mesh, vec![Material::SOFT_TISSUE, Material::SOFT_TISSUE]).expect("model");
    let ne = model.num_tets();
    let u = displacement(&model, 11, true);
    let all = vec![1.0; ne];
    let mut states = states_of(&records_f32(&cpu_states(&model, &u, &all).0));
    // A threshold that about a fifth of the first region's elements exceed.
    let mut peaks: Vec<f64> = (0..ne)
        .step_by(2)
        .map(|e| {
            let p = fissure::element::principal_stresses(&states[e].s.map(|s| s / model.elements.volume[e]));
            p[0].abs().max(p[2].abs())
        })
        .collect();
    peaks.sort_by(f64::total_cmp);
    let threshold = peaks[peaks.len() * 4 / 5];
    model.materials[0].fracture_threshold_pa = Some(threshold);
    let cpu_ratios = fissure::fracture::stress_ratios(&model, &states);
    // Remove every third element above the threshold: they must not be candidates.
    let mut mask = all.clone();
    for (k, e) in (0..ne).filter(|&e| cpu_ratios[e] > 1.0 + 1e-3).enumerate() {
        if k % 3 == 0 {
            mask[e] = 0.0;
            states[e].w = 0.0;
        }
    }
    let removed = mask.iter().filter(|&&w| w == 0.0).count();
    let records = records_f32(&states);
    let out =
        run::run_fracture(&ctx.device, &ctx.queue, &run::FractureInput { model: &model, records: &records }).unwrap();
    // Per element, relative to its own ratio (the closed-form eigenvalues lose accuracy in f32
    // where acos is steep, near repeated eigenvalues), 1e-4; 0 exactly without a threshold.
    let err = worst("fracture ratio", &out.ratios, &cpu_ratios, |e| cpu_ratios[e]);
    check("fracture ratio (per element)", err, 1e-4);
    let detected = fissure::fracture::detect(&model, &states, &mask);
    // Within f32 of 1 either answer is right: take the GPU's there.
    let expected: Vec<u32> = (0..ne as u32)
        .filter(|&e| {
            let r = cpu_ratios[e as usize];
            if (r - 1.0).abs() <= 1e-4 && mask[e as usize] > 0.0 {
                out.candidates.contains(&e)
            } else {
                detected.contains(&e)
            }
        })
        .collect();
    println!("fracture: {} candidates, {removed} elements above the threshold removed", out.candidates.len());
    assert!(removed > 0 && !expected.is_empty(), "the test needs removed and breaking elements");
    assert_eq!(out.candidates, expected);
    assert!(out.candidates.iter().all(|&e| mask[e as usize] > 0.0));
}

#[test]
fn residual_matches_the_projected_residual() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(31);
    let x = random(&mut rng, f.n3(), 0.01);
    let b = random(&mut rng, f.n3(), 1e-5);
    let input = run::ResidualInput { system: f.system(), x: &x, b: &b };
    let gpu = run::run_residual(&ctx.device, &ctx.queue, &input).unwrap();
    let (x, b) = (f64s(&x), f64s(&b));
    let mut ax = vec![0.0; f.n3()];
    f.a.spmv(&x, &mut ax);
    let cpu: Vec<f64> = (0..f.n3()).map(|d| if f.constrained[d] { 0.0 } else { b[d] - ax[d] }).collect();
    let mag = abs_times(&f.a, &x);
    // Per value, relative to |b| + |A| |x| (at most 81 products per row: 5e-6 in the worst
    // case), 1e-5; constrained DOFs exactly 0.
    let err = worst("residual", &gpu, &cpu, |d| if f.constrained[d] { 0.0 } else { b[d].abs() + mag[d] });
    check("P (b - A x) (per value)", err, 1e-5);
}

#[test]
fn spmv_matches_the_projected_operator() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(41);
    let p = random(&mut rng, f.n3(), 1.0);
    let gpu = run::run_spmv(&ctx.device, &ctx.queue, &run::SpmvInput { system: f.system(), p: &p }).unwrap();
    let p = f64s(&p);
    let mut cpu = vec![0.0; f.n3()];
    fissure::solve::LinearOperator::apply(&Projected { a: &f.a, constrained: &f.constrained }, &p, &mut cpu);
    let mag = abs_times(&f.a, &p);
    // Per value, relative to (|A| |p|)_d, 1e-5; constrained DOFs exactly 0.
    let err = worst("spmv", &gpu, &cpu, |d| if f.constrained[d] { 0.0 } else { mag[d] });
    check("P A p (per value)", err, 1e-5);
}

#[test]
fn preconditioner_setup_matches_block_diagonal_for_each_kind() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    for kind in [PreconditionerKind::None, PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi] {
        let input = run::PrecondSetupInput { system: f.system(), kind };
        let gpu = run::run_precond_setup(&ctx.device, &ctx.queue, &input).unwrap();
        let mut pre = BlockDiagonal::default();
        pre.update(kind, f.a.diagonal_blocks().into_iter(), Some(&f.constrained));
        let cpu: Vec<f64> = pre.inv.iter().flatten().copied().collect();
        // Per value, relative to the largest entry of its node's inverse block (the 3x3
        // inverses of these diagonal blocks are well conditioned), 1e-5; zeros exactly.
        let block_max: Vec<f64> = pre.inv.iter().map(|b| b.iter().fold(0.0f64, |m, v| m.max(v.abs()))).collect();
        let err = worst("M^-1", &gpu, &cpu, |i| if cpu[i] == 0.0 { 0.0 } else { block_max[i / 9] });
        check(&format!("{kind:?} M^-1 (per block)"), err, 1e-5);
    }
}

#[test]
fn preconditioner_apply_and_its_reductions_match_block_diagonal_apply() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut pre = BlockDiagonal::default();
    pre.update(PreconditionerKind::BlockJacobi, f.a.diagonal_blocks().into_iter(), Some(&f.constrained));
    let minv: Vec<f32> = pre.inv.iter().flatten().map(|&v| v as f32).collect();
    pre.inv = minv.chunks_exact(9).map(|b| std::array::from_fn(|k| f64::from(b[k]))).collect::<Vec<Block>>();
    let mut rng = SplitMix64(51);
    let mut r = random(&mut rng, f.n3(), 1e-5);
    f.project(&mut r);
    let input = run::PrecondApplyInput { model: &f.model, minv: &minv, r: &r };
    let gpu = run::run_precond_apply(&ctx.device, &ctx.queue, &input).unwrap();
    let r = f64s(&r);
    let mut z = vec![0.0; f.n3()];
    let rz = pre.apply(&r, &mut z);
    let rr = fissure::solve::dot(&r, &r);
    let mut abs_m = BlockDiagonal::from_inverse_blocks(pre.inv.iter().map(|b| b.map(f64::abs)).collect());
    let mut mag = vec![0.0; f.n3()];
    abs_m.apply(&r.iter().map(|v| v.abs()).collect::<Vec<_>>(), &mut mag);
    let rz_mag: f64 = r.iter().zip(&mag).map(|(r, m)| r.abs() * m).sum();
    // z per value relative to (|M^-1| |r|)_d, 1e-5; the dot products (two-level tree sums of
    // 729 nodes: about 20 u in the worst case) relative to sum |r_d| (|M^-1| |r|)_d and to
    // r . r, 1e-5.
    check("z = M^-1 r (per value)", worst("z", &gpu.z, &z, |d| mag[d]), 1e-5);
    check("r . z (scaled by sum |r| |M^-1| |r|)", (f64::from(gpu.rz) - rz).abs() / rz_mag, 1e-5);
    check("r . r (relative)", (f64::from(gpu.rr) - rr).abs() / rr, 1e-5);
}

#[test]
fn dot_self_matches_the_sum_of_squares() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let v = random(&mut SplitMix64(61), f.n3(), 3.0);
    let gpu = run::run_dot_self(&ctx.device, &ctx.queue, &run::DotSelfInput { model: &f.model, v: &v }).unwrap();
    let cpu = fissure::solve::dot(&f64s(&v), &f64s(&v));
    // Relative (a sum of squares has no cancellation), 1e-5.
    assert!(gpu > 0.0);
    check("|v|^2 (relative)", (f64::from(gpu) - cpu).abs() / cpu, 1e-5);
}

#[test]
fn dot_pq_and_alpha_match_and_a_breakdown_is_flagged() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(71);
    let mut p = random(&mut rng, f.n3(), 1.0);
    f.project(&mut p);
    let mut q64 = vec![0.0; f.n3()];
    fissure::solve::LinearOperator::apply(&Projected { a: &f.a, constrained: &f.constrained }, &f64s(&p), &mut q64);
    let q = f32s(&q64);
    let rz = 0.37f32;
    let out = run::run_dot_pq(&ctx.device, &ctx.queue, &run::DotPqInput { model: &f.model, p: &p, q: &q, rz }).unwrap();
    let (p64, q64) = (f64s(&p), f64s(&q));
    let pq = fissure::solve::dot(&p64, &q64);
    let pq_mag: f64 = p64.iter().zip(&q64).map(|(a, b)| (a * b).abs()).sum();
    let alpha = f64::from(rz) / pq;
    // p . q relative to sum |p_d q_d|, 1e-5; alpha = rz / pq relative to alpha times the
    // same amplification sum |p q| / |p . q|, 1e-5.
    assert!(!out.breakdown && pq > 0.0);
    check("p . q (scaled by sum |p q|)", (f64::from(out.pq) - pq).abs() / pq_mag, 1e-5);
    check("alpha (scaled)", (f64::from(out.alpha) - alpha).abs() / (alpha * pq_mag / pq), 1e-5);
    // q = -p: p . q < 0, a breakdown: alpha is 0.
    let neg: Vec<f32> = p.iter().map(|v| -v).collect();
    let out =
        run::run_dot_pq(&ctx.device, &ctx.queue, &run::DotPqInput { model: &f.model, p: &p, q: &neg, rz }).unwrap();
    println!("p . (-p): pq {:.3e}, alpha {}, breakdown {}", out.pq, out.alpha, out.breakdown);
    assert!(out.breakdown && out.alpha == 0.0 && out.pq < 0.0);
}

#[test]
fn update_xr_matches_axpy() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(81);
    let [x, r, p, q] = [(); 4].map(|_| random(&mut rng, f.n3(), 1.0));
    let alpha = -0.731f32;
    let input = run::UpdateXrInput { model: &f.model, alpha, x: &x, r: &r, p: &p, q: &q };
    let out = run::run_update_xr(&ctx.device, &ctx.queue, &input).unwrap();
    let a = f64::from(alpha);
    let (x, r, p, q) = (f64s(&x), f64s(&r), f64s(&p), f64s(&q));
    let mut xc = x.clone();
    fissure::solve::axpy(a, &p, &mut xc);
    let mut rc = r.clone();
    fissure::solve::axpy(-a, &q, &mut rc);
    // Per value, relative to |x| + |alpha p| (two roundings: 1.2e-7), 1e-6.
    check("x + alpha p (per value)", worst("x", &out.x, &xc, |d| x[d].abs() + (a * p[d]).abs()), 1e-6);
    check("r - alpha q (per value)", worst("r", &out.r, &rc, |d| r[d].abs() + (a * q[d]).abs()), 1e-6);
}

#[test]
fn update_p_matches_z_plus_beta_p() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(91);
    let [z, p] = [(); 2].map(|_| random(&mut rng, f.n3(), 1.0));
    let beta = 0.613f32;
    let gpu =
        run::run_update_p(&ctx.device, &ctx.queue, &run::UpdatePInput { model: &f.model, beta, z: &z, p: &p }).unwrap();
    let b = f64::from(beta);
    let (z, p) = (f64s(&z), f64s(&p));
    let cpu: Vec<f64> = z.iter().zip(&p).map(|(z, p)| z + b * p).collect();
    // Per value, relative to |z| + |beta p|, 1e-6.
    check("z + beta p (per value)", worst("p", &gpu, &cpu, |d| z[d].abs() + (b * p[d]).abs()), 1e-6);
}

#[test]
fn pcg_matches_the_cpu_solve_capped_and_converged() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let op = Projected { a: &f.a, constrained: &f.constrained };
    // b = P A x_true for a smooth x_true; the initial guess is a perturbed x_true.
    let mut rng = SplitMix64(101);
    let x_true: Vec<f64> = (0..f.n3())
        .map(|d| {
            let p = f.model.mesh.rest[d / 3];
            1e-3 * (80.0 * p[(d + 1) % 3]).sin() + 1e-4 * sym(&mut rng)
        })
        .collect();
    let mut b64 = vec![0.0; f.n3()];
    fissure::solve::LinearOperator::apply(&op, &x_true, &mut b64);
    let b = f32s(&b64);
    let mut x0 = f32s(&x_true.iter().map(|x| 0.5 * x).collect::<Vec<_>>());
    f.project(&mut x0);
    let (b64, x064) = (f64s(&b), f64s(&x0));
    let bnorm = fissure::solve::norm(&b64);
    for kind in [PreconditionerKind::BlockJacobi, PreconditionerKind::Jacobi, PreconditionerKind::None] {
        let mut pre = BlockDiagonal::default();
        pre.update(kind, f.a.diagonal_blocks().into_iter(), Some(&f.constrained));
        let cpu_solve = |rel_tol: f64, max_iter: usize| {
            let mut x = x064.clone();
            let mut pre = pre.clone();
            let st =
                pcg(&op, &mut pre, &b64, &mut x, CgSettings { rel_tol, max_iter }, 0.0, &mut CgWorkspace::default());
            (x, st)
        };
        let gpu_solve = |rel_tol: f32, max_iter: u32, check_every: u32| {
            let input = run::PcgInput {
                system: f.system(),
                b: &b,
                x0: &x0,
                preconditioner: kind,
                rel_tol,
                abs_tol: 0.0,
                max_iter,
                check_every,
            };
            run::run_pcg(&ctx.device, &ctx.queue, &input).unwrap()
        };
        // Capped at 4 iterations, checked after each: the same iterate. Relative to max |x|,
        // 1e-5 (four iterations of f32 rounding amplified by the conditioning).
        let (xc, sc) = cpu_solve(1e-12, 4);
        let g = gpu_solve(1e-12, 4, 1);
        let xmax = xc.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert_eq!((sc.iterations, g.scalars.iterations, g.batches), (4, 4, 4), "{kind:?}");
        check(&format!("{kind:?} PCG x after 4 iterations (of max |x|)"), worst("x4", &g.x, &xc, |_| xmax), 1e-5);
        // |b|^2 and the first residual from the boundary phase.
        let b2_err = (f64::from(g.scalars.bnorm2) - bnorm * bnorm).abs() / (bnorm * bnorm);
        let rr0 = f64::from(g.scalars.rr0).sqrt() / bnorm;
        check(&format!("{kind:?} |b|^2 (relative)"), b2_err, 1e-5);
        check(&format!("{kind:?} |r0| / |b| (relative)"), (rr0 - sc.initial_rel_residual).abs() / rr0, 1e-4);
        // Converged to 1e-5, checked every 8 iterations as in the step: the GPU's true
        // residual meets the tolerance within f32 drift (2e-5), the solution agrees with the
        // CPU's to the tolerance times the conditioning (1e-4 of max |x|), and the iteration
        // counts within 10 % + 2.
        let tol = 1e-5;
        let (xc, sc) = cpu_solve(tol, 2000);
        let g = gpu_solve(tol as f32, 2000, 8);
        let mut r = vec![0.0; f.n3()];
        fissure::solve::LinearOperator::apply(&op, &f64s(&g.x), &mut r);
        let true_rel = r.iter().zip(&b64).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt() / bnorm;
        let xmax = xc.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let dx = worst("x", &g.x, &xc, |_| xmax);
        let it = g.scalars.iterations as usize;
        println!(
            "{kind:?}: CPU {} iterations, GPU {it} in {} batches (breakdown {}), GPU true residual {true_rel:.2e}",
            sc.iterations, g.batches, g.scalars.breakdown
        );
        assert!(sc.converged && g.scalars.done == 1 && g.scalars.breakdown == 0, "{kind:?}: {sc:?} {:?}", g.scalars);
        assert!(it.abs_diff(sc.iterations) <= sc.iterations / 10 + 2, "{kind:?}: iterations");
        assert!(g.x.iter().zip(&f.constrained).all(|(x, &c)| !c || *x == 0.0), "constrained DOFs stay 0");
        check(&format!("{kind:?} PCG true residual"), true_rel, 2e-5);
        check(&format!("{kind:?} PCG converged x (of max |x|)"), dx, 1e-4);
    }
}

#[test]
fn init_solve_matches_each_warm_start_rule() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(111);
    let [v, vp] = [(); 2].map(|_| random(&mut rng, f.n3(), 0.1));
    for warm_start in 0..3u32 {
        let input = run::InitSolveInput {
            model: &f.model,
            dof_mask: &f.dof_mask,
            velocity: &v,
            previous_velocity: &vp,
            warm_start,
        };
        let out = run::run_init_solve(&ctx.device, &ctx.queue, &input).unwrap();
        let cpu: Vec<f64> = (0..f.n3())
            .map(|d| match (f.constrained[d], warm_start) {
                (true, _) | (false, 0) => 0.0,
                (false, 1) => f64::from(v[d]),
                _ => 2.0 * f64::from(v[d]) - f64::from(vp[d]),
            })
            .collect();
        assert_eq!(out.vd.len(), f.n3());
        assert!(out.vd.iter().all(|&x| x == 0.0), "vd is zeroed");
        if warm_start == 0 {
            assert!(out.sol.len() == f.n3() && out.sol.iter().all(|&x| x == 0.0));
            println!("warm start 0: all zero");
            continue;
        }
        // Copies exactly (warm start 1); 2 v - v_prev per value relative to 2 |v| + |v_prev|
        // (one rounding), 1e-6; constrained DOFs exactly 0.
        let err = worst("sol", &out.sol, &cpu, |d| {
            if f.constrained[d] || warm_start == 1 { 0.0 } else { 2.0 * f64::from(v[d]).abs() + f64::from(vp[d]).abs() }
        });
        check(&format!("warm start {warm_start} (per value)"), err, 1e-6);
    }
}

#[test]
fn prescribe_matches_the_target_velocities() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(121);
    let rest = f.model.rest_flat();
    let targets: Vec<f32> = f
        .fixed
        .iter()
        .map(|&d| (rest[d as usize] + f64::from(f.u[d as usize]) + 2e-3 * sym(&mut rng)) as f32)
        .collect();
    let dt = 0.02f32;
    let input =
        run::PrescribeInput { model: &f.model, fixed_dofs: &f.fixed, targets: &targets, displacement: &f.u, dt_s: dt };
    let gpu = run::run_prescribe(&ctx.device, &ctx.queue, &input).unwrap();
    let dt = f64::from(dt);
    let mut cpu = vec![0.0; f.n3()];
    let mut scale = vec![0.0; f.n3()];
    for (&d, &t) in f.fixed.iter().zip(&targets) {
        let d = d as usize;
        let (t, x, u) = (f64::from(t), rest[d], f64::from(f.u[d]));
        cpu[d] = (t - (x + u)) / dt;
        scale[d] = (t.abs() + x.abs() + u.abs()) / dt;
    }
    // Per value, relative to (|target| + |X| + |u|) / dt (the subtraction cancels: its
    // rounding, with the rest position's rounding to f32, is a few u of that), 1e-6; every
    // unconstrained DOF exactly 0.
    check("prescribed velocity (per value)", worst("vd", &gpu, &cpu, |d| scale[d]), 1e-6);
}

#[test]
fn finish_matches_the_velocity_and_displacement_update() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(131);
    let [v, sol, vd] = [(); 3].map(|_| random(&mut rng, f.n3(), 0.1));
    let dt = 0.02f32;
    let input = run::FinishInput {
        model: &f.model,
        dof_mask: &f.dof_mask,
        velocity: &v,
        sol: &sol,
        vd: &vd,
        displacement: &f.u,
        dt_s: dt,
    };
    let out = run::run_finish(&ctx.device, &ctx.queue, &input).unwrap();
    let new_v: Vec<f64> = (0..f.n3()).map(|d| f64::from(if f.constrained[d] { vd[d] } else { sol[d] })).collect();
    let u: Vec<f64> = (0..f.n3()).map(|d| f64::from(f.u[d]) + f64::from(dt) * new_v[d]).collect();
    // v and v_prev are copies (exact); u + dt v per value relative to |u| + dt |v| (two
    // roundings), 1e-6.
    check("new velocity", worst("v", &out.velocity, &new_v, |_| 0.0), 0.0);
    check("previous velocity", worst("v_prev", &out.previous_velocity, &f64s(&v), |_| 0.0), 0.0);
    let err = worst("u", &out.displacement, &u, |d| f64::from(f.u[d]).abs() + f64::from(dt) * new_v[d].abs());
    check("u + dt v (per value)", err, 1e-6);
}

#[test]
fn reactions_match_the_constraint_rows() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let mut rng = SplitMix64(141);
    let v = random(&mut rng, f.n3(), 0.05);
    let rhs = random(&mut rng, f.n3(), 1e-5);
    let dt = 0.02f32;
    let input = run::ReactionsInput {
        model: &f.model,
        values: &f.values,
        fixed_dofs: &f.fixed,
        velocity: &v,
        rhs: &rhs,
        dt_s: dt,
    };
    let gpu = run::run_reactions(&ctx.device, &ctx.queue, &input).unwrap();
    let (v, rhs, dt) = (f64s(&v), f64s(&rhs), f64::from(dt));
    let mag = abs_times(&f.a, &v);
    let cpu: Vec<f64> = f
        .fixed
        .iter()
        .map(|&d| {
            let d = d as usize;
            (rhs[d] - f.a.row_times(d / 3, &v)[d % 3]) / dt
        })
        .collect();
    // Per constrained DOF, relative to (|b_d| + (|A| |v|)_d) / dt, 1e-5.
    let err = worst("reactions", &gpu, &cpu, |k| {
        let d = f.fixed[k] as usize;
        (rhs[d].abs() + mag[d]) / dt
    });
    check("reactions (per DOF)", err, 1e-5);
}

#[test]
fn disp_max_matches_per_workgroup_maxima() {
    let Some(ctx) = context() else { return };
    let f = fixture();
    let out =
        run::run_disp_max(&ctx.device, &ctx.queue, &run::DispMaxInput { model: &f.model, displacement: &f.u }).unwrap();
    let u = f64s(&f.u);
    let cpu: Vec<f64> = u
        .chunks(3 * 256)
        .map(|c| c.chunks_exact(3).map(|x| x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).fold(0.0, f64::max))
        .collect();
    assert_eq!(cpu.len(), 3, "729 nodes are three workgroups");
    // Relative (sums of squares), 1e-6.
    check("max |u|^2 per workgroup (relative)", worst("partials", &out.workgroup_max2, &cpu, |w| cpu[w]), 1e-6);
    let max = cpu.iter().fold(0.0f64, |m, &v| m.max(v)).sqrt();
    check("max |u| (relative)", (f64::from(out.max_displacement_m) - max).abs() / max, 1e-6);
}
