//! A scenario made from a real brain surface in `../shared/meshes` (the MNI152 2009a template
//! brain; its licence asks for its notice to be kept, so the scenario is generated here rather
//! than shipped): import, check, mesh, tag, compile to a package, load it, and press a spatula
//! into it. Skips, saying why, where `../shared` is absent (a user's fresh clone). And the
//! hemisphere the project ships (`meshes/`, BSD-2) through `scenarios/hemisphere-press.toml`.

use std::path::{Path, PathBuf};

use fissure::backend::BackendKind;
use fissure::package;
use fissure::pipeline::ScenePipeline;
use fissure::scenario;

fn shared_mesh(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes").join(name);
    if p.exists() {
        Some(p)
    } else {
        let what = format!("{} not found (../shared exists in the team's sessions and CI only)", p.display());
        fissure::skip::missing(fissure::skip::Requirement::SharedData, name, &what);
        None
    }
}

#[test]
fn template_brain_scenario_compiles_loads_and_runs() {
    let Some(surface) = shared_mesh("mni152_2009a_brain_60k.obj") else { return };
    let source = format!(
        r#"
schema = 1
name = "mni152-press"
units = "mm"

[mesh]
kind = "surface"
path = "{}"
target_nodes = 10000

[[materials]]
name = "brain"
young_modulus_pa = 1000.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0

[[groups]]
name = "base"
select = {{ half-space = {{ point = [0.0, 0.0, -50.0], normal = [0.0, 0.0, 1.0] }} }}

[[instruments]]
name = "spatula"
length = 30.0
width = 20.0
thickness = 2.0
motion = {{ keyframes = [
  {{ time_s = 0.0, pose = {{ position = [0.0, -20.0, 84.0], length_axis = [1.0, 0.0, 0.0], thickness_axis = [0.0, 0.0, 1.0] }} }},
  {{ time_s = 0.6, pose = {{ position = [0.0, -20.0, 76.0], length_axis = [1.0, 0.0, 0.0], thickness_axis = [0.0, 0.0, 1.0] }} }},
] }}
"#,
        surface.display()
    );
    let t = std::time::Instant::now();
    let (spec, report) =
        scenario::compile_in(&source, "mni152-press.toml", Path::new("."), Some(&fissure_preprocess::scenario::mesher))
            .unwrap_or_else(|e| panic!("{e}"));
    println!("{}\ncompiled in {:.0} ms", report.unwrap_or_default(), t.elapsed().as_secs_f64() * 1e3);
    assert!((9_000..11_000).contains(&spec.model.num_nodes()), "{} nodes", spec.model.num_nodes());
    let bytes = package::to_bytes(&spec);
    let t = std::time::Instant::now();
    let loaded = package::from_bytes(&bytes, "mni152-press.fsp").unwrap_or_else(|e| panic!("{e}"));
    println!("package {:.2} MB, loaded in {:.1} ms", bytes.len() as f64 / 1e6, t.elapsed().as_secs_f64() * 1e3);
    let (mut scene, _) = ScenePipeline::new(loaded, BackendKind::Cpu).expect("pipeline");
    let mut last = None;
    for _ in 0..30 {
        let r = scene.step().expect("every step finite");
        assert_eq!(r.step.non_finite, 0);
        last = Some(r);
    }
    let r = last.expect("steps");
    let f = r.step.reactions.iter().find(|g| g.name == "spatula").expect("group").force_n;
    println!(
        "after 30 steps: {} contact nodes, spatula force {:?} N, {} CG iterations",
        r.contact.contact_nodes, f, r.step.cg.iterations
    );
    assert!(r.contact.contact_nodes > 0, "the spatula reaches the brain");
    // The blade moves straight down: the brain pushes it up, mostly along z.
    let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    assert!(f[2] >= 0.866 * norm, "the brain pushes the spatula up: {f:?}");
    // Order of magnitude: the blade (30 x 20 mm) about 5.9 mm into tissue of E = 1 kPa; a column
    // to the fixed plane (131 mm) gives 0.027 N, a flat punch 0.19 N. Within ten times either.
    assert!((2.7e-3..1.9).contains(&f[2]), "spatula force {} N", f[2]);
}

/// The shipped hemisphere (`meshes/S1_lh_white_100k.obj`, BSD-2, in the project) as
/// `scenarios/hemisphere-press.toml` meshes it: about 9,400 nodes, the medial strip fixed, two
/// spatulas reaching the lateral convexity within the first 80 steps and pushing on it.
#[test]
fn shipped_hemisphere_scenario_meshes_and_the_spatulas_press_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/hemisphere-press.toml");
    let (spec, _) = scenario::load_with_tools(&path, fissure_preprocess::scenario::tools())
        .unwrap_or_else(|e| panic!("the shipped scenario compiles: {e}"));
    let nodes = spec.model.num_nodes();
    assert!((8_500..=10_500).contains(&nodes), "{nodes} nodes");
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let mut last = None;
    for k in 0..80 {
        let r = pipeline.step().expect("step");
        // `auto` (the default) runs block Jacobi here too: no hierarchy is set up.
        if k == 0 {
            assert_eq!(r.step.precond_rebuild, fissure::step::PrecondRebuild::Kept);
        }
        assert!(r.step.cg.converged, "step {}: {:?}", r.step.step, r.step.cg);
        assert_eq!(r.step.inverted_elements, 0);
        last = Some(r);
    }
    let last = last.expect("steps");
    assert!(last.contact.contact_nodes > 0, "the blades reached the cortex");
    for g in last.step.reactions.iter().filter(|g| g.name.starts_with("spatula")) {
        let f = g.force_n;
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        // Each blade pushes in +x and the tissue pushes back along the blade's normal.
        assert!(-f[0] >= 0.707 * norm, "{} pushes in +x, the tissue pushes back: {f:?}", g.name);
        // At most ten times a flat punch of the whole face 4.7 mm deep (the deepest the face
        // gets into the convexity by step 80; E = 1 kPa, 30 x 20 mm): 0.155 N. No lower bound:
        // the posterior blade has only just reached the cortex at step 80.
        assert!(-f[0] < 1.55, "{}: {} N", g.name, f[0]);
    }
}

/// `scenarios/hemisphere-sylvian.toml`: two thin spatulas start in the lateral fissure of the
/// shipped hemisphere (no warning that a blade starts inside the tissue) and open it: within 70
/// steps (1.4 s, the blades 2.8 mm apart from where they started) the upper blade holds the
/// frontal operculum and is pushed down, the lower holds the temporal bank and is pushed up.
#[test]
fn shipped_sylvian_scenario_opens_the_lateral_fissure() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/hemisphere-sylvian.toml");
    let (spec, _) = scenario::load_with_tools(&path, fissure_preprocess::scenario::tools())
        .unwrap_or_else(|e| panic!("the shipped scenario compiles: {e}"));
    let warnings: Vec<String> = spec.warnings().iter().map(|w| w.to_string()).collect();
    assert!(warnings.iter().all(|w| !w.contains("inside the tissue")), "{warnings:?}");
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let mut last = None;
    for _ in 0..70 {
        let r = pipeline.step().expect("step");
        assert_eq!(r.step.inverted_elements, 0, "step {}", r.step.step);
        if r.step.step == 1 {
            assert_eq!(r.contact.contact_nodes, 0, "the blades start in the fissure's gap, touching nothing");
        }
        last = Some(r);
    }
    let last = last.expect("steps");
    for (name, sign) in [("spatula-upper", -1.0), ("spatula-lower", 1.0)] {
        let g = last.step.reactions.iter().find(|g| g.name == name).expect("a reaction per blade");
        let f = g.force_n;
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        assert!(sign * f[2] > 1e-4, "{name}: the bank it opens pushes it back: {f:?} N");
        assert!(sign * f[2] >= 0.9 * norm, "{name}: along the opening (z): {f:?} N");
    }
}
