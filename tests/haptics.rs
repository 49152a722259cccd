//! Haptics: the condensed stiffness against a dense Schur complement and against the step
//! itself with the instrument moved, the local model's prediction of the next step on the
//! built-in scenes, and passivity over a closed path on real physics.

use fissure::backend::BackendKind;
use fissure::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use fissure::haptics::{
    DeviceLimits, RenderSettings, ScriptedDevice, SessionSettings, condensed_stiffness, condensed_wrench,
    point_stiffness, run_simulated,
};
use fissure::mesh::generate::box_grid;
use fissure::pipeline::ScenePipeline;
use fissure::scene::SceneSpec;
use fissure::scenes;
use fissure::step::StepSettings;
use fissure::{ConstraintGroup, Material, Model, Motion};
use nalgebra::{DMatrix, DVector};

const SIDE: f64 = 0.02;
const HEIGHT: f64 = 0.01;
const THICKNESS: f64 = 0.002;

/// The blade's pose `dz` below its start (its bottom face 0.1 mm above the block's top face),
/// tilted a little so that the three axes couple.
fn blade_pose(dz: f64) -> InstrumentPose {
    InstrumentPose::aligned(
        [SIDE / 2.0, SIDE / 2.0, HEIGHT + 0.0001 + THICKNESS / 2.0 - dz],
        [1.0, 0.0, 0.2],
        [-0.2, 0.0, 1.0],
    )
}

/// A block on a fixed base and a blade (narrower than the block) above its top face.
fn press(friction: Friction, rel_tol: f64, young_pa: f64) -> SceneSpec {
    let mesh = box_grid([6, 6, 4], [SIDE, SIDE, HEIGHT]);
    let model =
        Model::new(mesh, vec![Material { young_modulus_pa: young_pa, ..Material::SOFT_TISSUE }]).expect("model");
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let blade = Instrument {
        name: "spatula".into(),
        length_m: 0.012,
        width_m: 0.010,
        thickness_m: THICKNESS,
        motion: InstrumentMotion::Keyframes(vec![
            Keyframe { time_s: 0.0, pose: blade_pose(0.0) },
            Keyframe { time_s: 0.4, pose: blade_pose(0.0021) },
            Keyframe { time_s: 0.8, pose: blade_pose(0.0) },
        ]),
        friction,
    };
    SceneSpec {
        name: "press".into(),
        model,
        groups: vec![ConstraintGroup::new("base", base, Motion::Fixed)],
        instruments: vec![blade],
        settings: StepSettings { rel_tol, max_iter: 5000, ..StepSettings::default() },
        surface_nodes: None,
    }
}

/// Steps a press scene `steps` times, driving the blade along its scripted path; on the last
/// step the blade's end pose is moved by `extra` (metres).
fn step_press(scene: &mut ScenePipeline, steps: usize, extra: [f64; 3]) -> fissure::pipeline::SceneReport {
    step_press_turned(scene, steps, [extra[0], extra[1], extra[2], 0.0, 0.0, 0.0])
}

/// [`step_press`] with the last end pose also turned about the blade's centre by the rotation
/// vector `extra[3..]` (radians, world axes).
fn step_press_turned(scene: &mut ScenePipeline, steps: usize, extra: [f64; 6]) -> fissure::pipeline::SceneReport {
    let dt = scene.backend().settings().dt_s;
    let mut last = None;
    for k in 0..steps {
        let t0 = scene.time_s();
        let contact = scene.contact.as_mut().expect("contact stage");
        let motion = contact.instruments[0].motion.clone();
        let (start, mut end) = (motion.pose(t0), motion.pose(t0 + dt));
        if k + 1 == steps {
            for i in 0..3 {
                end.position_m[i] += extra[i];
            }
            end.orientation = turned(end.orientation, [extra[3], extra[4], extra[5]]);
        }
        // Keep the scripted motion for the next step's poses.
        contact.drive(0, t0, start, t0 + dt, end);
        last = Some(scene.step().expect("step"));
        scene.contact.as_mut().expect("contact").instruments[0].motion = motion;
    }
    last.expect("a step")
}

/// The orientation `q` (`[w, x, y, z]`) turned by the rotation vector `theta` (world axes).
fn turned(q: [f64; 4], theta: [f64; 3]) -> [f64; 4] {
    let angle = (theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2]).sqrt();
    if angle == 0.0 {
        return q;
    }
    let (s, c) = ((0.5 * angle).sin() / angle, (0.5 * angle).cos());
    let r = [c, s * theta[0], s * theta[1], s * theta[2]];
    [
        r[0] * q[0] - r[1] * q[1] - r[2] * q[2] - r[3] * q[3],
        r[0] * q[1] + r[1] * q[0] + r[2] * q[3] - r[3] * q[2],
        r[0] * q[2] - r[1] * q[3] + r[2] * q[0] + r[3] * q[1],
        r[0] * q[3] + r[1] * q[2] - r[2] * q[1] + r[3] * q[0],
    ]
}

fn spatula_force(r: &fissure::pipeline::SceneReport) -> [f64; 3] {
    r.step.reactions.iter().find(|g| g.name == "spatula").expect("group").force_n
}

fn group_of(scene: &ScenePipeline) -> usize {
    scene.backend().groups().iter().position(|g| g.name == "spatula").expect("spatula group")
}

/// `S = -T^T (A_dd - A_df A_ff^-1 A_fd) T / dt^2` from the dense matrix of the step (sticking
/// blade: every contact node held on all axes).
#[test]
fn condensed_stiffness_matches_a_dense_schur_complement() {
    let (mut scene, _) = ScenePipeline::new(press(Friction::Sticking, 1e-13, 3000.0), BackendKind::Cpu).expect("scene");
    step_press(&mut scene, 8, [0.0; 3]);
    let nodes = scene.contact.as_ref().expect("contact").num_contact_nodes(0);
    assert!(nodes >= 4, "the blade holds a patch: {nodes}");
    let g = group_of(&scene);
    let group = scene.backend().groups()[g].clone();
    let dt = scene.backend().settings().dt_s;
    let got = condensed_stiffness(scene.backend_mut(), g, None, None).expect("stiffness");
    let (a, mask) = scene.backend().system_matrix().expect("cpu matrix");
    let dense = a.to_dense();
    let free: Vec<usize> = (0..mask.len()).filter(|&d| !mask[d]).collect();
    let held: Vec<usize> = group.nodes.iter().flat_map(|&n| (0..3).map(move |k| 3 * n as usize + k)).collect();
    let sub = |rows: &[usize], cols: &[usize]| DMatrix::from_fn(rows.len(), cols.len(), |i, j| dense[rows[i]][cols[j]]);
    let (a_ff, a_fd, a_dd) = (sub(&free, &free), sub(&free, &held), sub(&held, &held));
    let schur = &a_dd - a_fd.transpose() * a_ff.lu().solve(&a_fd).expect("A_ff invertible");
    let t = DMatrix::from_fn(held.len(), 3, |i, j| if held[i] % 3 == j { 1.0 } else { 0.0 });
    let want = -(t.transpose() * schur * &t) / (dt * dt);
    let scale = want.amax();
    let mut err: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            err = err.max((got.stiffness_n_per_m[i][j] - want[(i, j)]).abs());
        }
    }
    println!(
        "condensed stiffness, {nodes} held nodes: |S| {scale:.4e} N/m, dense reference to {:.2e} relative",
        err / scale
    );
    assert!(scale > 0.0 && err <= 1e-9 * scale, "S {:?} vs dense {want}", got.stiffness_n_per_m);
    // Negative definite: the tissue pushes back along every direction.
    assert!(want.symmetric_eigen().eigenvalues.iter().all(|&l| l < 0.0));
}

/// `dF/dp` against the step itself: the same step run again with the blade's end pose moved
/// by 1 um along each axis (the step is linear in the blade's pose: rotations come from the
/// start positions), for held and for sliding contact nodes.
#[test]
fn condensed_stiffness_is_the_steps_response_to_moving_the_blade() {
    for friction in [Friction::Sticking, Friction::Frictionless] {
        let steps = 9;
        let spec = press(friction, 1e-13, 3000.0);
        let (mut base, _) = ScenePipeline::new(spec.clone(), BackendKind::Cpu).expect("scene");
        let f0 = spatula_force(&step_press(&mut base, steps, [0.0; 3]));
        let g = group_of(&base);
        let sliding = base.backend().groups()[g].sliding.len();
        let nodes = base.contact.as_ref().expect("contact").contact_nodes(0);
        let s = condensed_stiffness(base.backend_mut(), g, None, None).expect("stiffness").stiffness_n_per_m;
        let h = 1e-6;
        let mut err: f64 = 0.0;
        let mut scale: f64 = 0.0;
        for j in 0..3 {
            let (mut moved, _) = ScenePipeline::new(spec.clone(), BackendKind::Cpu).expect("scene");
            let mut e = [0.0; 3];
            e[j] = h;
            let f1 = spatula_force(&step_press(&mut moved, steps, e));
            assert_eq!(moved.contact.as_ref().expect("contact").contact_nodes(0), nodes, "the same contact nodes");
            for i in 0..3 {
                let fd = (f1[i] - f0[i]) / h;
                err = err.max((fd - s[i][j]).abs());
                scale = scale.max(s[i][j].abs());
            }
        }
        println!(
            "{friction:?}: {} contact nodes ({sliding} sliding), |S| {scale:.4e} N/m, step response to {:.2e} relative",
            nodes.len(),
            err / scale
        );
        assert!(!nodes.is_empty() && scale > 0.0);
        assert_eq!(sliding > 0, friction == Friction::Frictionless);
        assert!(err <= 1e-5 * scale, "{friction:?}: S {s:?}");
    }
}

/// `d(F, tau) / d(p, theta)` against the step itself: the same step run again with the
/// blade's end pose moved by 1 um along each axis and turned by 1e-4 rad about each axis
/// (central differences: the step is not linear in the rotation), held and sliding contact.
#[test]
fn condensed_wrench_is_the_steps_response_to_moving_and_turning_the_blade() {
    for friction in [Friction::Sticking, Friction::Frictionless] {
        let steps = 9;
        let spec = press(friction, 1e-13, 3000.0);
        let (mut base, _) = ScenePipeline::new(spec.clone(), BackendKind::Cpu).expect("scene");
        step_press(&mut base, steps, [0.0; 3]);
        let g = group_of(&base);
        let nodes = base.contact.as_ref().expect("contact").contact_nodes(0);
        let w = condensed_wrench(base.backend_mut(), g, None, None).expect("wrench").stiffness;
        let wrench = |r: &fissure::pipeline::SceneReport| {
            let g = r.step.reactions.iter().find(|g| g.name == "spatula").expect("group");
            [g.force_n[0], g.force_n[1], g.force_n[2], g.torque_n_m[0], g.torque_n_m[1], g.torque_n_m[2]]
        };
        // Errors per block, against each block's own scale (N/m, N, N m/m, N m).
        let (mut err, mut scale) = ([[0.0f64; 2]; 2], [[0.0f64; 2]; 2]);
        for j in 0..6 {
            let h = if j < 3 { 1e-6 } else { 1e-4 };
            let run = |sign: f64| {
                let (mut moved, _) = ScenePipeline::new(spec.clone(), BackendKind::Cpu).expect("scene");
                let mut e = [0.0; 6];
                e[j] = sign * h;
                let r = step_press_turned(&mut moved, steps, e);
                assert_eq!(moved.contact.as_ref().expect("contact").contact_nodes(0), nodes, "the same contact nodes");
                wrench(&r)
            };
            let (plus, minus) = (run(1.0), run(-1.0));
            for i in 0..6 {
                let fd = (plus[i] - minus[i]) / (2.0 * h);
                let b = [i / 3, j / 3];
                err[b[0]][b[1]] = err[b[0]][b[1]].max((fd - w[i][j]).abs());
                scale[b[0]][b[1]] = scale[b[0]][b[1]].max(fd.abs());
            }
        }
        let rel = |a: usize, b: usize| err[a][b] / scale[a][b];
        println!(
            "{friction:?}: {} contact nodes; step response to dF/dp {:.1e}, dF/dtheta {:.1e}, dtau/dp {:.1e}, dtau/dtheta {:.1e} relative (scales {:.3e} N/m, {:.3e} N, {:.3e} N, {:.3e} N m)",
            nodes.len(),
            rel(0, 0),
            rel(0, 1),
            rel(1, 0),
            rel(1, 1),
            scale[0][0],
            scale[0][1],
            scale[1][0],
            scale[1][1]
        );
        // Central differences of a smooth response: their error is h^2 times the third
        // derivative, 1e-8 of the scale for a response curving on the blade's size (1e-2 rad);
        // the solves are at 1e-13.
        for a in 0..2 {
            for b in 0..2 {
                assert!(scale[a][b] > 0.0 && rel(a, b) <= 1e-5, "{friction:?} block ({a}, {b}): {w:?}");
            }
        }
    }
}

/// The proxy's spring: the tissue's stiffness at one free node along a direction, against
/// `1 / (n^T (A_ff^-1) n) / dt^2` from the dense matrix.
#[test]
fn point_stiffness_matches_the_dense_compliance() {
    let (mut scene, _) = ScenePipeline::new(press(Friction::Sticking, 1e-13, 3000.0), BackendKind::Cpu).expect("scene");
    step_press(&mut scene, 1, [0.0; 3]);
    let node = scene.backend().model().mesh.nodes_on_plane(2, HEIGHT, 1e-9)[7];
    let n = [0.0, 0.6, 0.8];
    let dt = scene.backend().settings().dt_s;
    let (got, _) = point_stiffness(scene.backend_mut(), node, n, None).expect("solve").expect("a free node");
    let (a, mask) = scene.backend().system_matrix().expect("matrix");
    let dense = a.to_dense();
    let free: Vec<usize> = (0..mask.len()).filter(|&d| !mask[d]).collect();
    let a_ff = DMatrix::from_fn(free.len(), free.len(), |i, j| dense[free[i]][free[j]]);
    let mut rhs = DVector::zeros(free.len());
    for k in 0..3 {
        let at = free.iter().position(|&d| d == 3 * node as usize + k).expect("free");
        rhs[at] = n[k];
    }
    let x = a_ff.lu().solve(&rhs).expect("solve");
    let want = 1.0 / (rhs.dot(&x) * dt * dt);
    println!("point stiffness {got:.6e} N/m, dense {want:.6e}");
    assert!((got - want).abs() <= 1e-9 * want);
}

/// The local model of step k predicts step k+1's reaction at the pose of step k+1 on the two
/// built-in scenes (half size), driven by a scripted device along their own paths.
#[test]
fn the_local_model_predicts_the_next_steps_reaction_on_the_built_in_scenes() {
    for (name, spec) in [
        ("blunt dissection", scenes::blunt_dissection(0.5).expect("scene")),
        ("retraction", scenes::brain_retraction(0.5).expect("scene")),
    ] {
        let mut dev = ScriptedDevice::new(spec.instruments[0].motion.clone(), DeviceLimits::default());
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
        let settings = SessionSettings {
            instrument: 0,
            render: RenderSettings::default(),
            steps: 150,
            stiffness_rel_tol: Some(1e-4),
            stiffness_warm_start: true,
            wait_for_device_s: 1.0,
            rotation: false,
        };
        let run = run_simulated(&mut scene, &mut dev, &settings).expect("run");
        let (mut local, mut hold) = run.prediction_errors(0.05, None);
        local.sort_by(f64::total_cmp);
        hold.sort_by(f64::total_cmp);
        let q = |v: &[f64], p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        let within = local.iter().filter(|&&e| e <= 0.05).count() as f64 / local.len() as f64;
        println!(
            "{name}: {} step pairs, local model error p50 {:.3}% p90 {:.3}% max {:.1}% ({:.0}% within 5%), holding p50 {:.3}% p90 {:.3}% max {:.1}%",
            local.len(),
            100.0 * q(&local, 0.5),
            100.0 * q(&local, 0.9),
            100.0 * q(&local, 1.0),
            100.0 * within,
            100.0 * q(&hold, 0.5),
            100.0 * q(&hold, 0.9),
            100.0 * q(&hold, 1.0)
        );
        assert!(local.len() >= 80, "{name}: enough steps in contact: {}", local.len());
        assert!(within >= 0.9, "{name}: 90% of the predictions within 5%");
        assert!(q(&local, 0.5) < 0.2 * q(&hold, 0.5), "{name}: far better than holding the force");
    }
}

/// A closed path over a stiff contact (in 2.1 mm and out again) returns no net energy to the
/// device with the passivity controller, beyond one sample's worth; the contact is stiff
/// enough that the device's stiffness limit and the force limit act.
#[test]
fn a_closed_path_over_a_stiff_contact_returns_no_energy() {
    let run = |passivity: bool, local_model: bool| {
        let spec = press(Friction::Frictionless, 1e-8, 30_000.0);
        let mut dev = ScriptedDevice::new(
            spec.instruments[0].motion.clone(),
            DeviceLimits { max_force_n: 3.3, max_stiffness_n_per_m: 400.0, ..DeviceLimits::default() },
        );
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
        let settings = SessionSettings {
            instrument: 0,
            render: RenderSettings { passivity, local_model, ..RenderSettings::default() },
            steps: 45,
            stiffness_rel_tol: Some(1e-4),
            stiffness_warm_start: true,
            wait_for_device_s: 1.0,
            rotation: false,
        };
        let r = run_simulated(&mut scene, &mut dev, &settings).expect("run");
        let peak = r.samples.iter().map(|s| s.force_n[2].abs()).fold(0.0, f64::max);
        let (e, one) = r.absorbed_energy_j();
        let pc = r.samples.iter().filter(|s| s.passivity_force_n != [0.0; 3]).count();
        (e, one, peak, pc)
    };
    for local in [false, true] {
        let (raw, _, peak, _) = run(false, local);
        let (e, one, _, pc) = run(true, local);
        println!(
            "closed path, {}: energy absorbed {raw:.3e} J without the controller, {e:.3e} J with it ({pc} samples active, one sample {one:.2e} J); peak force {peak:.3} N",
            if local { "local model" } else { "held force" }
        );
        assert!(peak > 0.1, "a stiff contact");
        assert!(e >= -one, "no net energy returned: {e} J");
    }
}

/// The condensed stiffness on the GPU (its f32 matrix rows and f32 solves) against the CPU's
/// f64 one on the same press, held and sliding contact: the local model a training app gets
/// on either backend. Sliding contact also with the GPU's multigrid, whose solves then run the
/// cycle inside the sliding nodes' correction.
#[cfg(feature = "gpu")]
#[test]
fn condensed_stiffness_on_the_gpu_matches_the_cpu() {
    if let Err(e) = fissure::backend::gpu::GpuContext::new() {
        fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, "GPU condensed stiffness", &format!("{e}"));
        return;
    }
    use fissure::solve::PreconditionerKind::{Amg, Auto};
    for (friction, pre) in [(Friction::Sticking, Auto), (Friction::Frictionless, Auto), (Friction::Frictionless, Amg)] {
        let (mut cpu, _) = ScenePipeline::new(press(friction, 1e-12, 3000.0), BackendKind::Cpu).expect("cpu");
        let mut spec = press(friction, 1e-6, 3000.0);
        spec.settings.preconditioner = pre;
        let (mut gpu, fallback) = ScenePipeline::new(spec, BackendKind::Gpu).expect("gpu");
        assert!(fallback.is_none(), "{fallback:?}");
        step_press(&mut cpu, 8, [0.0; 3]);
        step_press(&mut gpu, 8, [0.0; 3]);
        let nodes = |s: &ScenePipeline| s.contact.as_ref().expect("contact").contact_nodes(0);
        assert_eq!(nodes(&cpu), nodes(&gpu), "{friction:?}: the same contact patch");
        let (gc, gg) = (group_of(&cpu), group_of(&gpu));
        let want = condensed_stiffness(cpu.backend_mut(), gc, Some(1e-12), None).expect("cpu");
        let got = condensed_stiffness(gpu.backend_mut(), gg, Some(1e-5), None).expect("gpu stiffness");
        let scale = want.stiffness_n_per_m.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = want
            .stiffness_n_per_m
            .iter()
            .flatten()
            .zip(got.stiffness_n_per_m.iter().flatten())
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let worst_res = got.solves.iter().map(|c| c.rel_residual).fold(0.0, f64::max);
        println!(
            "{friction:?}, GPU {pre:?}: {} contact nodes, |S| {scale:.4e} N/m, GPU against CPU {:.2e} relative; GPU solves {:?} iterations, worst true residual {worst_res:.1e}",
            nodes(&gpu).len(),
            err / scale,
            got.solves.map(|c| c.iterations)
        );
        // Asked for 1e-5: f32 CG restarted from its true residual (at most 3 times) ends within
        // 3e-5 (2.0e-5 measured on one of the six, whose press starts had the warm start
        // dropped for zero at steps 2 and 3; it reached 8.9e-6 from the steps without).
        let ok = |c: &fissure::solve::CgStats| !c.breakdown && c.rel_residual <= 3e-5;
        assert!(scale > 0.0 && got.solves.iter().all(ok), "{:?}", got.solves);
        // The GPU's solves stop at a relative residual of 1e-5 (or the worst reached, if
        // above); their error is that times the
        // condition of the preconditioned system, about 10 here ((39 iterations / ln(2e5))^2,
        // from CG's iteration bound), and the state the GPU stepped to (f32, at 1e-6) is
        // within that. A sliding node's spring is SLIDE_PENALTY times stiffer than the tissue
        // around it, and CG's error, small in the A-norm, is sqrt(SLIDE_PENALTY) times larger
        // relative in that stiff direction, which the spring's force reads.
        let penalty = if friction == Friction::Sticking { 1.0 } else { fissure::contact::SLIDE_PENALTY.sqrt() };
        let bound = 10.0 * worst_res.max(1e-5) * penalty;
        assert!(err <= bound * scale, "{friction:?}: GPU {:?} CPU {:?}", got.stiffness_n_per_m, want.stiffness_n_per_m);
    }
}

/// The press's blade at time `t`: down 2.1 mm until `press_t`, rocked about its width by
/// +-0.05 rad (period 0.4 s) until `out_t`, then back up over `press_t` (a closed path when
/// the rocking ends on a whole period).
fn rocking(t: f64, press_t: f64, out_t: f64) -> InstrumentPose {
    let depth = 0.0021 * (t / press_t).min(1.0).min(((out_t + press_t - t) / press_t).max(0.0));
    let rock = (t.min(out_t) - press_t).max(0.0);
    let angle = 0.05 * (2.0 * std::f64::consts::PI * rock / 0.4).sin();
    let mut p = blade_pose(depth);
    p.orientation = turned(p.orientation, [0.0, angle, 0.0]);
    p
}

/// Passivity with the rotation: a closed path (pressed in, rocked one period, out again)
/// with the 6-DOF model and the torque rendered returns no net energy to the device beyond
/// one sample's worth, counting the torque's work.
#[test]
fn a_closed_rocking_path_with_torque_returns_no_energy() {
    let (press_t, out_t) = (0.4, 0.8);
    let keys: Vec<Keyframe> = (0..=60)
        .map(|k| Keyframe { time_s: 0.02 * k as f64, pose: rocking(0.02 * k as f64, press_t, out_t) })
        .collect();
    let limits = DeviceLimits { max_torque_n_m: 0.2, ..DeviceLimits::default() };
    let run = |passivity: bool| {
        let mut spec = press(Friction::Sticking, 1e-10, 3000.0);
        spec.instruments[0].motion = InstrumentMotion::Keyframes(keys.clone());
        let mut dev = ScriptedDevice::new(spec.instruments[0].motion.clone(), limits);
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
        let settings = SessionSettings {
            instrument: 0,
            render: RenderSettings { passivity, ..RenderSettings::default() },
            steps: 60,
            stiffness_rel_tol: Some(1e-8),
            stiffness_warm_start: true,
            wait_for_device_s: 1.0,
            rotation: true,
        };
        run_simulated(&mut scene, &mut dev, &settings).expect("run")
    };
    let (free, controlled) = (run(false), run(true));
    let torque =
        controlled.samples.iter().map(|s| s.torque_n_m.iter().map(|t| t.abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    assert!(controlled.samples.iter().all(|s| s.torque_rendered) && torque > 0.0, "the torque is rendered");
    let ((e_free, _), (e, one)) = (free.absorbed_energy_j(), controlled.absorbed_energy_j());
    println!(
        "closed rocking path, torque rendered (largest {torque:.3e} N m): energy absorbed {e_free:.3e} J without the controller, {e:.3e} J with it (one sample {one:.2e} J)"
    );
    assert!(e >= -one, "the device got {:.3e} J back", -e);
    assert!(e_free >= -one, "the tissue's damping keeps this path passive without the controller too");
}

/// A blade pressed 2.1 mm into the block and then rocked about its width by +-0.05 rad
/// (period 0.4 s, 20 steps) while held there: the 6-DOF local model (six solves, the force
/// and torque following the rotation) predicts each next step's reaction and torque within
/// the issue's 5%; the translational one sees no motion (its drift follows the trend a step
/// late) and holds the torque.
#[test]
fn the_six_dof_model_predicts_the_next_step_of_a_rocking_blade() {
    let press_t = 0.4;
    let rocked = |t: f64| rocking(t, press_t, f64::INFINITY);
    let keys: Vec<Keyframe> =
        (0..=60).map(|k| Keyframe { time_s: 0.02 * k as f64, pose: rocked(0.02 * k as f64) }).collect();
    let run = |rotation: bool| {
        let mut spec = press(Friction::Sticking, 1e-10, 3000.0);
        spec.instruments[0].motion = InstrumentMotion::Keyframes(keys.clone());
        let mut dev = ScriptedDevice::new(spec.instruments[0].motion.clone(), DeviceLimits::default());
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
        let settings = SessionSettings {
            instrument: 0,
            render: RenderSettings::default(),
            steps: 60,
            stiffness_rel_tol: Some(1e-8),
            stiffness_warm_start: true,
            wait_for_device_s: 1.0,
            rotation,
        };
        let run = run_simulated(&mut scene, &mut dev, &settings).expect("run");
        // Over the rocking, steps without a contact event: the force's and the torque's
        // prediction error, each against its own peak over those steps.
        let norm = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let pairs: Vec<_> = run.physics.windows(2).filter(|w| w[1].time_s > press_t + 0.03 && !w[1].event).collect();
        let (fpk, tpk) = pairs
            .iter()
            .fold((0.0f64, 0.0f64), |m, w| (m.0.max(norm(w[1].model.force_n)), m.1.max(norm(w[1].model.torque_n_m))));
        let (mut ef, mut et) = (Vec::new(), Vec::new());
        for w in &pairs {
            let (a, b) = (&w[0].model, &w[1].model);
            let q = rocked(b.pose_time_s).orientation;
            let (f, t) = a.wrench_at(b.position_m, q, b.pose_time_s);
            ef.push(norm(std::array::from_fn(|k| f[k] - b.force_n[k])) / fpk);
            et.push(norm(std::array::from_fn(|k| t[k] - b.torque_n_m[k])) / tpk);
        }
        ef.sort_by(f64::total_cmp);
        et.sort_by(f64::total_cmp);
        (ef, et)
    };
    let ((f3, t3), (f6, t6)) = (run(false), run(true));
    let q = |v: &[f64], p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    println!(
        "rocking blade, {} step pairs, errors of the peak: force 3-DOF p50 {:.2}% p90 {:.2}%, 6-DOF p50 {:.3}% p90 {:.3}%; torque 3-DOF (held) p50 {:.1}% p90 {:.1}%, 6-DOF p50 {:.2}% p90 {:.2}%",
        f6.len(),
        100.0 * q(&f3, 0.5),
        100.0 * q(&f3, 0.9),
        100.0 * q(&f6, 0.5),
        100.0 * q(&f6, 0.9),
        100.0 * q(&t3, 0.5),
        100.0 * q(&t3, 0.9),
        100.0 * q(&t6, 0.5),
        100.0 * q(&t6, 0.9)
    );
    assert!(f6.len() >= 20, "enough rocking steps in contact: {}", f6.len());
    assert!(q(&f6, 0.9) <= 0.05 && q(&t6, 0.9) <= 0.05, "the 6-DOF model within 5% on 90% of the steps");
    assert!(q(&t6, 0.5) < 0.5 * q(&t3, 0.5), "the torque better than held by half at least");
    assert!(q(&f6, 0.5) < q(&f3, 0.5), "and the force better than the translational model's");
}
