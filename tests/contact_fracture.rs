//! Instruments, contact and fracture: contact reactions against plain boundary conditions,
//! release without chatter, and the two built-in scenes run for 300 steps.

mod common;

use fissure::Simulator;
use fissure::backend::BackendKind;
use fissure::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use fissure::mesh::generate::box_grid;
use fissure::pipeline::ScenePipeline;
use fissure::scene::SceneSpec;
use fissure::scenes;
use fissure::step::StepSettings;
use fissure::{ConstraintGroup, Material, Model, Motion};

const SIDE: f64 = 0.03;
const HEIGHT: f64 = 0.012;

/// A block on a fixed base with a wide blade lying flat above its top face, pressed down by
/// `depth`, held, then pulled back up.
fn press_scene(depth: f64) -> SceneSpec {
    let mesh = box_grid([7, 7, 5], [SIDE, SIDE, HEIGHT]);
    let model = Model::new(mesh, vec![Material::SOFT_TISSUE]).expect("model");
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let thickness = 0.002;
    // The blade's bottom face starts 0.1 mm above the top face.
    let pose = |dz: f64| {
        InstrumentPose::aligned(
            [SIDE / 2.0, SIDE / 2.0, HEIGHT + 0.0001 + thickness / 2.0 + dz],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
        )
    };
    let blade = Instrument {
        name: "spatula".into(),
        length_m: 2.0 * SIDE,
        width_m: 2.0 * SIDE,
        thickness_m: thickness,
        motion: InstrumentMotion::Keyframes(vec![
            Keyframe { time_s: 0.0, pose: pose(0.0) },
            Keyframe { time_s: 2.0, pose: pose(-0.0001 - depth) },
            Keyframe { time_s: 10.0, pose: pose(-0.0001 - depth) },
            Keyframe { time_s: 14.0, pose: pose(0.003) },
        ]),
        // Sticking: the reaction is compared with the same nodes held as a plain condition.
        friction: Friction::Sticking,
    };
    SceneSpec {
        name: "press".into(),
        model,
        groups: vec![ConstraintGroup::new("base", base, Motion::Fixed)],
        instruments: vec![blade],
        // Long steps: implicit Euler then sits close to static equilibrium.
        settings: StepSettings { dt_s: 0.5, rel_tol: 1e-10, max_iter: 2000, ..StepSettings::default() },
        surface_nodes: None,
    }
}

#[test]
fn flat_spatula_reaction_matches_plain_boundary_condition_and_releases() {
    let depth = 0.0006; // 5% of the height
    let spec = press_scene(depth);
    let model = spec.model.clone();
    let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
    let top = model.mesh.nodes_on_plane(2, HEIGHT, 1e-9);
    // Press and hold until t = 10 s.
    let mut last = None;
    for _ in 0..20 {
        last = Some(scene.step().expect("step"));
    }
    let held = last.expect("steps ran");
    let contact = scene.contact.as_ref().expect("contact stage");
    let nodes = contact.contact_nodes(0);
    assert_eq!(nodes.len(), top.len(), "every top node is in contact");
    let f_contact = held.step.reactions.iter().find(|g| g.name == "spatula").expect("group").force_n;
    // The same displacement as a plain boundary condition, solved statically.
    let x = scene.positions().expect("positions");
    let mut plain = ConstraintGroup::new("top", nodes.clone(), Motion::Fixed);
    plain.targets_m =
        nodes.iter().map(|&n| [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]]).collect();
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let mut sim = Simulator::new(
        model.clone(),
        vec![ConstraintGroup::new("base", base, Motion::Fixed), plain],
        StepSettings { rel_tol: 1e-12, max_iter: 5000, ..StepSettings::default() },
    )
    .expect("sim");
    let mut state = sim.rest_state();
    let r = sim.solve_static(&mut state, 20, 1e-12).expect("static");
    let f_plain = r.reactions[1].force_n;
    let rel = (f_contact[2] - f_plain[2]).abs() / f_plain[2].abs();
    println!(
        "pressed by {:.2} mm: spatula force {:+.6e} N, plain BC static reaction {:+.6e} N, difference {:.2e}",
        depth * 1e3,
        f_contact[2],
        f_plain[2],
        rel
    );
    assert!(f_plain[2] > 0.0, "the compressed block pushes the plate up");
    assert!(rel < 0.01, "contact reaction differs from the plain boundary condition by {rel}");
    // Pull back: the blade's bottom face passes the undeformed top face at
    // t = 10 + 4 depth / (3.1 mm + depth) s.
    let mut released_at = None;
    let mut recaptured = 0;
    let mut history = Vec::new();
    for _ in 0..8 {
        let r = scene.step().expect("step");
        history.push((r.step.time_s, r.contact.contact_nodes, r.contact.captured, r.contact.released));
        if released_at.is_some() {
            recaptured += r.contact.captured;
        }
        if r.contact.contact_nodes == 0 && released_at.is_none() {
            released_at = Some(r.step.time_s);
        }
    }
    println!("pull back (time, contact nodes, captured, released): {history:?}");
    let t_clear = 10.0 + 4.0 * depth / (0.0031 + depth);
    let t = released_at.expect("every contact node is released");
    assert!(t <= t_clear + 2.0 * 0.5 + 1e-9, "released at {t} s, blade clear of the rest surface at {t_clear:.2} s");
    assert_eq!(recaptured, 0, "no node is captured again while the blade moves away (no chatter)");
}

/// A block pressed by a flat blade (as in [`press_scene`]) that then slides 3 mm along x while
/// pressed; the reaction on the blade at the last step and the one before, and the sliding
/// nodes at the last step.
fn press_and_drag(friction: Friction) -> ([f64; 3], [f64; 3], usize) {
    let mut spec = press_scene(0.0006);
    let blade = &mut spec.instruments[0];
    blade.friction = friction;
    if let InstrumentMotion::Keyframes(k) = &mut blade.motion {
        let mut moved = k[1];
        moved.time_s = 6.0;
        moved.pose.position_m[0] += 0.003;
        k.truncate(2);
        k.push(moved);
    }
    let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
    let force = |r: &fissure::pipeline::SceneReport| {
        r.step.reactions.iter().find(|g| g.name == "spatula").expect("group").force_n
    };
    let reports: Vec<_> = (0..14).map(|_| scene.step().expect("step")).collect();
    let (before, last) = (&reports[12], &reports[13]);
    (force(last), force(before), last.step.sliding_nodes)
}

/// Friction modes on a blade dragged along the tissue: sticking drags the top along (a large
/// force along the blade), frictionless holds only the normal force (none along the blade,
/// exactly: every contact node's spring is along the face normal z), Coulomb caps the
/// force along the blade at mu times the normal force (of the step before: the kinetic
/// friction of a step is set from the normal force the last step left).
#[test]
fn a_dragged_blade_pulls_the_tissue_only_as_its_friction_allows() {
    let ratio = |f: [f64; 3]| f[0].hypot(f[1]) / f[2].abs();
    let (stick, _, s_sliding) = press_and_drag(Friction::Sticking);
    let (free, _, f_sliding) = press_and_drag(Friction::Frictionless);
    let (coulomb, coulomb_before, c_sliding) = press_and_drag(Friction::Coulomb(0.2));
    let lagged = coulomb[0].hypot(coulomb[1]) / coulomb_before[2];
    println!(
        "dragged blade, force along / normal: sticking {:.3e} ({s_sliding} sliding), frictionless {:.3e} ({f_sliding}), coulomb 0.2 {:.3e} ({c_sliding}); normal forces {:.4e} {:.4e} {:.4e} N",
        ratio(stick),
        ratio(free),
        ratio(coulomb),
        stick[2],
        free[2],
        coulomb[2]
    );
    assert!(stick[2] > 0.0 && free[2] > 0.0 && coulomb[2] > 0.0, "the block pushes the blade up");
    assert_eq!(s_sliding, 0, "a sticking blade has no sliding nodes");
    assert!(ratio(stick) > 0.2, "a sticking blade drags the tissue: {stick:?}");
    assert!(f_sliding > 0 && ratio(free) < 1e-12, "frictionless holds no force along the blade: {free:?}");
    assert!(c_sliding > 0, "the Coulomb blade's nodes slide once the drag exceeds the limit");
    assert!(lagged <= 0.2 * (1.0 + 1e-9), "Coulomb caps the drag at mu: {coulomb:?} after {coulomb_before:?}");
    assert!(ratio(coulomb) > 0.1, "and sliding nodes carry kinetic friction: {coulomb:?}");
}

#[test]
fn blunt_dissection_breaks_connective_tissue_not_body_for_300_steps() {
    let spec = scenes::blunt_dissection(1.0).expect("scene");
    let regions = spec.model.mesh.region.clone();
    let (nodes, tets) = (spec.model.num_nodes(), spec.model.num_tets());
    let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let mut unconverged = 0;
    let mut first = None;
    let mut peak = (0, 0);
    let mut ms = Vec::new();
    let (mut timed_removals, mut resolved, mut unattributed, mut whole) = (0, 0, 0.0, 0.0);
    for _ in 0..300 {
        let r = scene.step().expect("every step finite");
        assert_eq!(r.step.non_finite, 0);
        // The scene step's time holds the implicit step's and the stages' around it.
        let p = r.phases;
        let parts = r.step.phases.total_ms + p.contact_ms + p.resolve_ms + p.fracture_ms;
        assert!(p.contact_ms > 0.0 && p.fracture_ms > 0.0, "step {}: {p:?}", r.step.step);
        assert!(parts <= p.total_ms * (1.0 + 1e-9), "step {}: {p:?} around {:?}", r.step.step, r.step.phases);
        (unattributed, whole) = (unattributed + p.total_ms - parts, whole + p.total_ms);
        // A step solved again counts the solve it discarded (about half of it).
        if r.contact.resolves > 0 {
            resolved += 1;
            assert!(p.total_ms - parts <= 0.25 * p.total_ms, "step {}: {p:?} around {:?}", r.step.step, r.step.phases);
        }
        timed_removals += usize::from(r.removed_elements > 0);
        unconverged += usize::from(!r.step.cg.converged);
        if r.removed_elements > 0 && first.is_none() {
            first = Some(r.step.step);
        }
        if r.removed_elements > peak.0 {
            peak = (r.removed_elements, r.step.step);
        }
        ms.push(p.total_ms);
    }
    assert!(timed_removals > 0 && resolved > 0, "{timed_removals} steps with removals, {resolved} solved again");
    // Little of the scene step is outside its parts (set-up of the report, transfers).
    assert!(unattributed <= 0.05 * whole, "{unattributed:.1} ms of {whole:.1} ms in no part");
    let active = scene.active();
    let removed_ct = (0..tets).filter(|&e| active[e] == 0.0 && regions[e] == 1).count();
    let removed_body = (0..tets).filter(|&e| active[e] == 0.0 && regions[e] == 0).count();
    ms.sort_by(f64::total_cmp);
    println!(
        "blunt dissection {nodes} nodes {tets} tets: first removal at step {first:?}, peak {} at step {}, removed connective {removed_ct}, body {removed_body}, {unconverged} unconverged, median {:.1} ms max {:.1} ms",
        peak.0, peak.1, ms[150], ms[299]
    );
    assert!(removed_ct > 0, "the connective tissue breaks");
    assert!(removed_body <= removed_ct / 10, "the body does not break ({removed_body} body elements removed)");
    assert_eq!(unconverged, 0, "every step meets the CG tolerance");
}

#[test]
fn brain_retraction_runs_300_steps_with_forces_on_both_spatulas() {
    let spec = scenes::brain_retraction(1.0).expect("scene");
    assert!(!spec.has_fracture());
    let (nodes, tets) = (spec.model.num_nodes(), spec.model.num_tets());
    let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    assert!(!scene.has_fracture(), "no fracture stage in this scene");
    let mut unconverged = 0;
    let mut peak = [0.0f64; 2];
    let mut last = None;
    for k in 0..300 {
        let r = scene.step().expect("every step finite");
        unconverged += usize::from(!r.step.cg.converged);
        for (i, name) in ["spatula-left", "spatula-right"].iter().enumerate() {
            let f = r.step.reactions.iter().find(|g| g.name == *name).expect("group").force_n;
            peak[i] = peak[i].max(f[0].abs());
        }
        if k % 50 == 49 {
            println!(
                "step {}: contact nodes {}, forces {:?}",
                k + 1,
                r.contact.contact_nodes,
                r.step.reactions.iter().skip(1).map(|g| g.force_n[0]).collect::<Vec<_>>()
            );
        }
        last = Some(r);
    }
    println!(
        "brain retraction {nodes} nodes {tets} tets: peak |Fx| left {:.3e} N, right {:.3e} N, {unconverged} unconverged",
        peak[0], peak[1]
    );
    assert_eq!(unconverged, 0, "every step meets the CG tolerance");
    // Held apart since t = 4 s: the left blade pushes its bank to -x and the tissue pushes it
    // back (+x), the right one mirrors it, both mostly along x (the blades' normal), equal
    // within 20% (the mesh is mirror-symmetric about the fissure up to its tetrahedra's split).
    let last = last.expect("steps");
    let force = |name: &str| last.step.reactions.iter().find(|g| g.name == name).expect("group").force_n;
    let (l, r) = (force("spatula-left"), force("spatula-right"));
    let norm = |f: [f64; 3]| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    println!("held: left {l:?} N, right {r:?} N");
    assert!(l[0] > 0.0 && r[0] < 0.0, "the banks push the blades back towards the fissure");
    assert!(l[0] >= 0.9 * norm(l) && -r[0] >= 0.9 * norm(r), "mostly along the blades' normal");
    assert!((l[0] + r[0]).abs() <= 0.2 * l[0].max(-r[0]), "mirror forces");
    // Order of magnitude: a column of tissue E A delta / L with E = 1 kPa, A = 20 mm x 11.8 mm
    // (blade width x insertion), delta = 7.4 mm (8 mm less the gap to the wall), L = 14.4 mm
    // (wall to the convexity): 0.12 N; a shear estimate gives 0.065 N. Within ten times either.
    assert!((0.0065..1.2).contains(&l[0]), "left force {} N", l[0]);
}

/// Removed elements take their mass with them: a 20 mm block on a fixed base under gravity,
/// every fifth element removed (every node keeps an element), solved statically. The base
/// holds the weight of the active elements, `rho g sum V_active` from the mesh's own volumes,
/// not of all of them (as it did while removed elements kept their mass).
#[test]
fn removed_elements_carry_no_weight() {
    let model = Model::new(box_grid([5, 5, 5], [0.02; 3]), vec![Material::SOFT_TISSUE]).expect("model");
    let ne = model.num_tets();
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let g = 9.81;
    let settings = StepSettings {
        gravity_m_per_s2: Some([0.0, 0.0, -g]),
        rel_tol: 1e-12,
        max_iter: 5000,
        ..StepSettings::default()
    };
    let mut sim =
        Simulator::new(model.clone(), vec![ConstraintGroup::new("base", base, Motion::Fixed)], settings).expect("sim");
    let active: Vec<f64> = (0..ne).map(|e| if e % 5 == 0 { 0.0 } else { 1.0 }).collect();
    let mut kept = vec![false; model.num_nodes()];
    for (_, t) in model.mesh.tets.iter().enumerate().filter(|(e, _)| active[*e] == 1.0) {
        for &n in t {
            kept[n as usize] = true;
        }
    }
    assert!(kept.iter().all(|&k| k), "every node keeps an element");
    sim.set_active(&active);
    let mut state = sim.rest_state();
    let r = sim.solve_static(&mut state, 30, 1e-12).expect("static");
    let rho = model.materials[0].density_kg_per_m3;
    let v_active: f64 = (0..ne).filter(|&e| active[e] == 1.0).map(|e| model.mesh.tet_volume(e)).sum();
    let weight = rho * g * v_active;
    let f = r.reactions[0].force_n[2];
    println!("base holds {f:+.6e} N; active weight {weight:.6e} N, all elements {:.6e} N", rho * g * 0.02f64.powi(3));
    assert!(f < 0.0, "the block presses the base down");
    assert!((f.abs() - weight).abs() <= 1e-6 * weight, "base reaction {f} against the active weight {weight}");
}

/// The release tug: a blade pressed 1 mm into the block at 5 mm/s and pulled back out at the
/// same speed (real-time steps). A contact node that would pull the blade is let go in the
/// step where it would (the step is solved again without it), so the tissue's force on the
/// blade never points into the tissue beyond the solver's noise, for sticking and sliding
/// contact alike; the re-solves are counted.
#[test]
fn pulling_the_blade_back_never_pulls_the_tissue() {
    for friction in [Friction::Sticking, Friction::Frictionless] {
        let spec = common::tug_scene(friction);
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
        let (peak, worst, resolves, released) = common::run_tug(&mut scene);
        println!(
            "{friction:?}: peak push {peak:.4e} N, strongest pull {:.3e} N ({:.2e} of the peak), {released} released, {resolves} steps solved again",
            -worst,
            -worst / peak
        );
        assert!(peak > 1e-3, "the blade pressed the tissue");
        assert!(released > 0, "every node is let go on the way out");
        assert!(-worst <= 1e-6 * peak, "{friction:?}: the tissue pulls the blade by {:.3e} N", -worst);
    }
}
