//! What crosses between the host and the GPU in a step (issue 11's "the GPU step stops paying
//! for the CPU in the loop"): the contact update's broad phase on the device, the first CG
//! check sized from the last solve, the fracture count read with the step's end. Checked
//! against the step as it was before (`gpu_legacy_transfers`: every position downloaded, a
//! check every `gpu_check_every` iterations) on whatever adapter wgpu finds (lavapipe in CI;
//! `FISSURE_REQUIRE_GPU=1` makes a missing adapter a failure).
#![cfg(feature = "gpu")]

mod common;

use fissure::Model;
use fissure::backend::BackendKind;
use fissure::backend::gpu::GpuContext;
use fissure::backend::gpu::run::{ContactBroadInput, run_contact_broad};
use fissure::contact::{BroadSphere, ContactQuery};
use fissure::mesh::generate::{SplitMix64, box_grid};
use fissure::pipeline::{ScenePipeline, SceneReport};
use parry3d_f64::math::{Pose, Rot3, Vec3};

fn context() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(c) => Some(c),
        Err(e) => {
            fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, "GPU test", &format!("no adapter ({e})"));
            None
        }
    }
}

/// The blunt-dissection scene (half size) on the GPU, as the step is now and as it was: the
/// same contact, fracture, iterations and forces at every step (to the bit: the gathered
/// positions are the downloaded ones, and CG stops at the same iteration however often the
/// host looks), with fewer host waits and a small part of the bytes.
#[test]
fn the_gpu_step_moves_less_and_decides_the_same() {
    let Some(ctx) = context() else { return };
    let make = |legacy: bool| {
        let mut spec = fissure::scenes::blunt_dissection(0.5).expect("scene");
        spec.settings.gpu_legacy_transfers = legacy;
        let (p, fallback) = ScenePipeline::new_on(spec, BackendKind::Gpu, Some(ctx.clone())).expect("pipeline");
        assert!(fallback.is_none(), "{fallback:?}");
        p
    };
    let (mut now, mut before) = (make(false), make(true));
    let n = now.backend().model().num_nodes() as u64;
    let staging = fissure::backend::gpu::staging_buffers_created();
    let (mut a, mut b): (Vec<SceneReport>, Vec<SceneReport>) = (Vec::new(), Vec::new());
    for _ in 0..100 {
        a.push(now.step().expect("step"));
        b.push(before.step().expect("legacy step"));
        let (ra, rb) = (a.last().expect("a"), b.last().expect("b"));
        let k = ra.step.step;
        assert_eq!(ra.contact, rb.contact, "step {k}: contact");
        assert_eq!((ra.removed_total, ra.orphan_nodes), (rb.removed_total, rb.orphan_nodes), "step {k}: fracture");
        assert_eq!(ra.step.cg.iterations, rb.step.cg.iterations, "step {k}: iterations");
        assert_eq!(ra.step.cg.rel_residual, rb.step.cg.rel_residual, "step {k}: residual");
        let forces = |r: &SceneReport| r.step.reactions.iter().map(|g| g.force_n).collect::<Vec<_>>();
        assert_eq!(forces(ra), forces(rb), "step {k}: forces");
    }
    assert_eq!(now.active(), before.active(), "the same elements removed");
    assert_eq!(now.positions().expect("x"), before.positions().expect("x"), "the same state");
    assert_eq!(fissure::backend::gpu::staging_buffers_created(), staging, "a step made a staging buffer");
    let removed = a.last().map_or(0, |r| r.removed_total);
    let touching: Vec<usize> = (0..a.len()).filter(|&i| a[i].contact.contact_nodes > 0).collect();
    assert!(removed > 0 && touching.len() > 50, "the scene cuts ({removed} removed) and touches ({})", touching.len());
    let total =
        |r: &[SceneReport], f: fn(&fissure::step::Transfers) -> u64| r.iter().map(|x| f(&x.transfers)).sum::<u64>();
    let (waits, waits_before) = (total(&a, |t| t.host_waits), total(&b, |t| t.host_waits));
    let (down, down_before) = (total(&a, |t| t.bytes_down), total(&b, |t| t.bytes_down));
    println!(
        "100 steps, {n} nodes: host waits {waits} (before {waits_before}), bytes down {down} (before {down_before}), submissions {} (before {})",
        total(&a, |t| t.submissions),
        total(&b, |t| t.submissions)
    );
    // Before, each step downloaded every position (12 bytes a node) for the contact update.
    for &i in &touching {
        let (t, tb) = (a[i].transfers, b[i].transfers);
        assert!(tb.bytes_down >= 12 * n, "step {}: the legacy step downloads every position", i + 1);
        assert!(t.bytes_down < 12 * n / 2, "step {}: {} bytes down for {n} nodes", i + 1, t.bytes_down);
        assert!(t.host_waits < tb.host_waits, "step {}: {} host waits, before {}", i + 1, t.host_waits, tb.host_waits);
    }
    assert!(waits < waits_before && down < down_before, "host waits {waits} against {waits_before}");
}

/// The broad-phase kernel keeps every surface node the host's test keeps (f64, the same
/// spheres), gives back the always-needed nodes, and is not "every node": on a box with
/// random displacements and blades at random poses, what it keeps beyond the host's test lies
/// within its rounding margin of a sphere.
#[test]
fn the_broad_phase_kernel_keeps_what_the_host_test_keeps() {
    let Some(ctx) = context() else { return };
    let mesh = box_grid([11, 9, 8], [0.05, 0.04, 0.035]);
    let model = Model::new(mesh, vec![common::material(3000.0, 0.45)]).expect("model");
    let n = model.num_nodes();
    let mut rng = SplitMix64(7);
    let mut noise = |scale: f64| (0..3 * n).map(|_| ((rng.next_f64() - 0.5) * scale) as f32).collect::<Vec<_>>();
    let (u, u_last) = (noise(0.004), noise(0.004));
    let surface: Vec<u32> = (0..n as u32).filter(|i| i % 3 != 1).collect();
    let always = vec![1, 4, 100, (n - 2) as u32];
    let pose = |c: [f64; 3], turn: f64| {
        Pose::from_parts(Vec3::from_array(c), Rot3::from_rotation_y(0.3) * Rot3::from_rotation_z(turn))
    };
    let spheres = vec![
        BroadSphere::new(0.006, &pose([0.01, 0.01, 0.01], 0.0), &pose([0.012, 0.01, 0.01], 0.2), None),
        BroadSphere::new(
            0.004,
            &pose([0.04, 0.03, 0.03], 0.1),
            &pose([0.04, 0.03, 0.028], 0.1),
            Some(&pose([0.039, 0.03, 0.03], 0.0)),
        ),
    ];
    let query = ContactQuery { surface: &surface, always: always.clone(), spheres: spheres.clone() };
    let input = ContactBroadInput { model: &model, displacement: &u, displacement_last: &u_last, query };
    let g = run_contact_broad(&ctx.device, &ctx.queue, &input).expect("kernel");
    let rest = &model.mesh.rest;
    let at = |v: &[f32], i: usize| std::array::from_fn::<f64, 3, _>(|c| rest[i][c] + f64::from(v[3 * i + c]));
    let host: Vec<u32> = surface
        .iter()
        .copied()
        .filter(|&i| spheres.iter().any(|s| s.may_reach(at(&u, i as usize), at(&u_last, i as usize))))
        .collect();
    assert!(
        host.len() > 20 && host.len() < surface.len() / 2,
        "the spheres hold {} of {} nodes",
        host.len(),
        surface.len()
    );
    for i in &host {
        assert!(g.candidates.binary_search(i).is_ok(), "node {i} passes the host's test but not the kernel's");
    }
    let widened = |s: &BroadSphere| BroadSphere {
        sweep_radius_m: s.sweep_radius_m * 1.0001 + 2e-6,
        path: s.path.map(|(b, f)| (b * 1.0001 + 2e-6, f * 1.0001)),
        ..*s
    };
    for &i in &g.candidates {
        assert!(surface.contains(&i), "candidate {i} is not a surface node");
        let x = (at(&u, i as usize), at(&u_last, i as usize));
        assert!(spheres.iter().any(|s| widened(s).may_reach(x.0, x.1)), "node {i} is kept far outside every sphere");
    }
    for i in host.iter().chain(&always) {
        let k = g.nodes.binary_search(i).unwrap_or_else(|_| panic!("node {i} not gathered"));
        assert_eq!(g.now[k], at(&u, *i as usize), "node {i}: position now");
        assert_eq!(g.last[k], at(&u_last, *i as usize), "node {i}: position at the last query");
    }
    assert!(g.nodes.windows(2).all(|w| w[0] < w[1]), "gathered nodes ascending, once each");
}
