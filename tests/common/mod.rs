//! Helpers shared by the integration tests: materials, box scenes, small vector utilities.

#![allow(dead_code)]

use fissure::mesh::TetMesh;
use fissure::solve::PreconditionerKind;
use fissure::{BoundaryPath, ConstraintGroup, Material, Model, Motion, Simulator, StepSettings};

/// An isotropic material with density 1000 kg/m^3 and no fracture.
pub fn material(young_modulus_pa: f64, poisson_ratio: f64) -> Material {
    Material { young_modulus_pa, poisson_ratio, density_kg_per_m3: 1000.0, fracture_threshold_pa: None }
}

/// Step settings with the given time step, CG tolerance and cap; defaults otherwise.
pub fn settings(dt_s: f64, rel_tol: f64, max_iter: usize) -> StepSettings {
    StepSettings { dt_s, rel_tol, max_iter, ..StepSettings::default() }
}

/// Same as [`settings`] with an explicit preconditioner and boundary path.
pub fn settings_with(
    dt_s: f64,
    rel_tol: f64,
    max_iter: usize,
    preconditioner: PreconditionerKind,
    boundary: BoundaryPath,
) -> StepSettings {
    StepSettings { preconditioner, boundary, ..settings(dt_s, rel_tol, max_iter) }
}

/// Nodes of `mesh` on the plane `X[axis] = value` (tolerance relative to the mesh size).
pub fn plane(mesh: &TetMesh, axis: usize, value: f64) -> Vec<u32> {
    let (lo, hi) = mesh.bounds();
    let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    mesh.nodes_on_plane(axis, value, 1e-9 * size)
}

/// A box `[0, size]` meshed with `nodes` grid nodes, base `z = 0` fixed and the top face
/// `z = size[2]` (group "top") moved by `top_motion` (all axes prescribed).
pub fn pushed_box(
    nodes: [usize; 3],
    size_m: [f64; 3],
    mat: Material,
    top_motion: Motion,
    settings: StepSettings,
) -> Simulator {
    let mesh = fissure::mesh::generate::box_grid(nodes, size_m);
    let model = Model::new(mesh, vec![mat]).expect("valid model");
    let base = plane(&model.mesh, 2, 0.0);
    let top = plane(&model.mesh, 2, size_m[2]);
    let groups = vec![ConstraintGroup::new("base", base, Motion::Fixed), ConstraintGroup::new("top", top, top_motion)];
    Simulator::new(model, groups, settings).expect("valid groups")
}

/// The reaction force of the named group in a report.
pub fn reaction(report: &fissure::StepReport, name: &str) -> [f64; 3] {
    report.reactions.iter().find(|g| g.name == name).unwrap_or_else(|| panic!("no reaction for group {name}")).force_n
}

/// Largest absolute entry.
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Largest absolute difference.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// Euclidean norm of a 3-vector.
pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Node `i`'s 3-vector of a flat array.
pub fn node3(v: &[f64], i: usize) -> [f64; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

/// The release-tug scene: a 20 x 20 x 10 mm block on a fixed base; a 16 x 12 x 2 mm blade
/// starting 1 mm above its top face is pressed 1 mm down at 5 mm/s and pulled back out at the
/// same speed (default, real-time steps).
pub fn tug_scene(friction: fissure::contact::Friction) -> fissure::scene::SceneSpec {
    use fissure::contact::{Instrument, InstrumentMotion, InstrumentPose, Keyframe};
    let (side, height) = (0.02, 0.01);
    let mesh = fissure::mesh::generate::box_grid([7, 7, 4], [side, side, height]);
    let model = Model::new(mesh, vec![Material::SOFT_TISSUE]).expect("model");
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let pose = |dz: f64| {
        InstrumentPose::aligned([side / 2.0, side / 2.0, height + 0.001 + dz], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    };
    let blade = Instrument {
        name: "spatula".into(),
        length_m: 0.016,
        width_m: 0.012,
        thickness_m: 0.002,
        motion: InstrumentMotion::Keyframes(vec![
            Keyframe { time_s: 0.0, pose: pose(0.0) },
            Keyframe { time_s: 0.2, pose: pose(-0.001) },
            Keyframe { time_s: 0.4, pose: pose(0.0) },
        ]),
        friction,
    };
    fissure::scene::SceneSpec {
        name: "tug".into(),
        model,
        groups: vec![ConstraintGroup::new("base", base, Motion::Fixed)],
        instruments: vec![blade],
        settings: StepSettings::default(),
        surface_nodes: None,
    }
}

/// Runs the tug scene's 25 steps (`tug_scene`) and returns the peak push of the tissue on the
/// blade (N, up), the strongest pull (N, <= 0: down), the re-solves and the releases.
pub fn run_tug(scene: &mut fissure::pipeline::ScenePipeline) -> (f64, f64, usize, usize) {
    let (mut peak, mut worst, mut resolves, mut released) = (0.0f64, 0.0f64, 0, 0);
    for _ in 0..25 {
        let r = scene.step().expect("step");
        let fz = r.step.reactions.iter().find(|g| g.name == "spatula").expect("group").force_n[2];
        peak = peak.max(fz);
        worst = worst.min(fz);
        resolves += r.contact.resolves;
        released += r.contact.released;
    }
    (peak, worst, resolves, released)
}

/// The default GPU adapter, or `None` with the reason on standard error (a failure with
/// `FISSURE_REQUIRE_GPU=1`, as in `.ci/run`: `fissure::skip`).
#[cfg(feature = "gpu")]
pub fn gpu_context() -> Option<fissure::backend::gpu::GpuContext> {
    match fissure::backend::gpu::GpuContext::new() {
        Ok(c) => {
            println!("GPU adapter: {}", c.describe());
            Some(c)
        }
        Err(e) => {
            fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, "GPU test", &format!("no adapter ({e})"));
            None
        }
    }
}
