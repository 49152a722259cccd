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
use fissure::contact::{BroadSphere, ContactQuery, InstrumentMotion, NodePositions};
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

/// The blunt-dissection scene at half size (792 nodes).
fn blunt() -> fissure::scene::SceneSpec {
    fissure::scenes::blunt_dissection(0.5).expect("scene")
}

/// `spec` on the GPU (no fallback to the CPU).
fn on_gpu(spec: fissure::scene::SceneSpec, ctx: &GpuContext) -> ScenePipeline {
    let (p, fallback) = ScenePipeline::new_on(spec, BackendKind::Gpu, Some(ctx.clone())).expect("pipeline");
    assert!(fallback.is_none(), "{fallback:?}");
    p
}

/// The blunt-dissection scene (half size, the blades turning as they open) on the GPU, as the
/// step is now and as it was: the
/// same contact, fracture, iterations and forces at every step (to the bit: the gathered
/// positions are the downloaded ones, and CG stops at the same iteration however often the
/// host looks), with fewer host waits and a small part of the bytes.
#[test]
fn the_gpu_step_moves_less_and_decides_the_same() {
    let Some(ctx) = context() else { return };
    let make = |legacy: bool| {
        let mut spec = blunt();
        spec.settings.gpu_legacy_transfers = legacy;
        // The blades turn apart as they open, so that the spheres' turn term is in play.
        for (inst, sign) in spec.instruments.iter_mut().zip([-1.0, 1.0]) {
            if let InstrumentMotion::Velocity { angular_velocity_rad_per_s, .. } = &mut inst.motion {
                *angular_velocity_rad_per_s = [0.0, sign * 0.2, 0.0];
            }
        }
        on_gpu(spec, &ctx)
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
    let query = ContactQuery { surface: &surface, always: always.clone(), spheres: spheres.clone(), advance: true };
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

/// A solve for other right-hand sides between two steps (the haptics' condensed stiffness)
/// leaves the next step as it would have been: the CG's `done` flag, its iterations and the
/// first check's size start again from the step's own solve.
#[test]
fn a_solve_between_steps_leaves_the_next_step_as_it_was() {
    let Some(ctx) = context() else { return };
    let (mut with, mut without) = (on_gpu(blunt(), &ctx), on_gpu(blunt(), &ctx));
    let n3 = 3 * with.backend().model().num_nodes();
    let mut rng = SplitMix64(11);
    let mut solved = 0;
    for k in 0..30 {
        let (a, b) = (with.step().expect("step"), without.step().expect("step"));
        assert_eq!(a.step.cg.iterations, b.step.cg.iterations, "step {}: iterations", k + 1);
        assert_eq!(a.step.cg.rel_residual, b.step.cg.rel_residual, "step {}: residual", k + 1);
        assert_eq!(a.contact, b.contact, "step {}: contact", k + 1);
        if k % 3 == 0 {
            let rhs: Vec<Vec<f64>> = (0..2).map(|_| (0..n3).map(|_| rng.next_f64() - 0.5).collect()).collect();
            let out = with.backend_mut().solve_many(&rhs, Some(1e-4), None).expect("solve_many");
            assert!(
                out.iter().all(|o| o.cg.converged && o.cg.iterations > 0),
                "{:?}",
                out.iter().map(|o| &o.cg).collect::<Vec<_>>()
            );
            solved += out.len();
        }
    }
    assert!(solved >= 10);
    assert_eq!(with.positions().expect("x"), without.positions().expect("x"), "the same state");
    // The same right-hand sides again: the first check comes after as many iterations as they
    // took, so each is read twice (the check that finds it done, and the solution).
    let rhs: Vec<Vec<f64>> = (0..3).map(|_| (0..n3).map(|_| rng.next_f64() - 0.5).collect()).collect();
    let first = with.backend_mut().solve_many(&rhs, Some(1e-4), None).expect("solve_many");
    let before = with.backend().transfers();
    let again = with.backend_mut().solve_many(&rhs, Some(1e-4), None).expect("solve_many");
    let waits = with.backend().transfers().since(before).host_waits;
    for (a, b) in first.iter().zip(&again) {
        assert_eq!(a.cg.iterations, b.cg.iterations, "the same solve");
        assert_eq!(a.x, b.x, "the same solution");
    }
    assert!(again.iter().all(|o| o.cg.restarts == 0 && o.cg.converged), "no restart at 1e-4");
    assert_eq!(waits, 2 * rhs.len() as u64, "host waits for {} right-hand sides", rhs.len());
}

/// The gathered positions are the downloaded ones however many come back: fewer than the last
/// query's (one read-back), more (a second read), more than the read-back buffer holds (in
/// pieces); a query with more instruments than the device's sphere buffer gets `None` (the
/// pipeline then downloads every position).
#[test]
fn gathering_reads_every_candidate_whatever_their_number() {
    let Some(ctx) = context() else { return };
    let mut p = on_gpu(blunt(), &ctx);
    for _ in 0..5 {
        p.step().expect("step");
    }
    let x = p.positions().expect("x").into_owned();
    let n = x.len() / 3;
    let all: Vec<u32> = (0..n as u32).collect();
    let everywhere = BroadSphere { centre_m: [0.0; 3], sweep_radius_m: f64::INFINITY, path: None };
    let nowhere = BroadSphere { centre_m: [1e3; 3], sweep_radius_m: 1e-3, path: None };
    for (surface, always, spheres) in [
        (&all[..8], vec![20, 30], vec![everywhere]),
        (&all[..n / 8], vec![], vec![everywhere, nowhere]),
        (&all[..], vec![], vec![everywhere]),
        (&all[..], vec![7], vec![nowhere]),
    ] {
        let query = ContactQuery { surface, always: always.clone(), spheres, advance: false };
        let g = p.backend_mut().gather_positions(&query).expect("gather").expect("gathered on the GPU");
        let kept = query.spheres.iter().any(|s| s.sweep_radius_m.is_infinite());
        assert_eq!(g.candidates, if kept { surface.to_vec() } else { vec![] }, "candidates of {} nodes", surface.len());
        let mut want: Vec<u32> = g.candidates.iter().chain(&always).copied().collect();
        want.sort_unstable();
        want.dedup();
        assert_eq!(g.nodes, want, "nodes gathered for {} surface nodes", surface.len());
        for (k, &i) in g.nodes.iter().enumerate() {
            let i = i as usize;
            assert_eq!(g.now[k], [x[3 * i], x[3 * i + 1], x[3 * i + 2]], "node {i} of {}", g.nodes.len());
        }
    }
    let many = ContactQuery { surface: &all, always: vec![], spheres: vec![everywhere; 17], advance: false };
    assert!(p.backend_mut().gather_positions(&many).expect("gather").is_none(), "17 instruments gathered");
}

/// The haptics proxy's nearest surface node, from the positions the broad phase gathers near
/// the blade, is the one from every position, for a small part of the bytes; and the look
/// leaves the contact updates after it as they would have been.
#[test]
fn the_proxy_reads_only_the_nodes_near_the_blade() {
    let Some(ctx) = context() else { return };
    let (mut looked, mut plain) = (on_gpu(blunt(), &ctx), on_gpu(blunt(), &ctx));
    let n = looked.backend().model().num_nodes() as u64;
    let range = fissure::haptics::session::PROXY_RANGE_M;
    let mut found = 0;
    let mut x_start = Vec::new();
    let mut touching = 0;
    for k in 0..60 {
        x_start = looked.positions().expect("x").into_owned();
        let (a, b) = (looked.step().expect("step"), plain.step().expect("step"));
        assert_eq!(a.contact, b.contact, "step {}: contact", k + 1);
        assert_eq!(a.step.cg.iterations, b.step.cg.iterations, "step {}: iterations", k + 1);
        touching += usize::from(a.contact.contact_nodes > 0);
        let t = looked.time_s();
        for (i, lift) in [(0, 0.0), (1, 0.003), (0, 0.008), (1, 0.05)] {
            let contact = looked.contact.as_ref().expect("contact stage");
            let mut pose = contact.instruments[i].motion.pose(t);
            pose.position_m[2] += lift;
            let before = looked.backend().transfers();
            let got = looked.nearest_surface(i, pose, range).expect("nearest");
            let moved = looked.backend().transfers().since(before);
            let x = looked.positions().expect("x").into_owned();
            let contact = looked.contact.as_ref().expect("contact stage");
            let want = contact.nearest_surface(i, pose, NodePositions::All(&x), range);
            assert_eq!(got, want, "step {}, instrument {i}, lifted {lift} m", k + 1);
            assert!(moved.bytes_down < 12 * n / 4, "{} bytes down for {n} nodes", moved.bytes_down);
            found += usize::from(got.is_some());
        }
    }
    assert!(found > 40 && touching > 10, "a surface node near the blade in {found} looks, {touching} steps touch");
    assert_eq!(looked.positions().expect("x"), plain.positions().expect("x"), "the same state");
    // The looks left the last update's positions as the next update's "last": where the nodes
    // were when the last step's contact update ran, not where they are now.
    let all: Vec<u32> = (0..n as u32).collect();
    let everywhere = BroadSphere { centre_m: [0.0; 3], sweep_radius_m: f64::INFINITY, path: None };
    let query = ContactQuery { surface: &all, always: vec![], spheres: vec![everywhere], advance: true };
    let g = looked.backend_mut().gather_positions(&query).expect("gather").expect("gathered on the GPU");
    assert_eq!(g.nodes, all);
    let moved = (0..n as usize).filter(|&i| g.now[i] != g.last[i]).count();
    assert!(moved > 0, "the last step moved no node");
    for (i, last) in g.last.iter().enumerate() {
        assert_eq!(*last, [x_start[3 * i], x_start[3 * i + 1], x_start[3 * i + 2]], "node {i}: last position");
    }
}
