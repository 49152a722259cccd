//! The editor driven through egui_kittest: a whole case from a surface to a package, undo and
//! redo of a paint stroke, autosave recovery, bad dropped files, and a viewport snapshot on
//! wgpu (lavapipe here and in CI). Without a wgpu adapter the tests print why and return,
//! unless `CI` is set, where a missing adapter is a failure.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use eframe::egui::{self, Pos2, Vec2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use fissure::backend::BackendKind;
use fissure::pipeline::ScenePipeline;
use fissure_editor::EditorApp;
use fissure_editor::app::Tool;
use fissure_editor::document::StateDir;

/// Preview steps of the whole-case test (20 ms each).
const STEPS: usize = 20;

use common::{SIZE, harness};

fn adapter_available() -> bool {
    common::adapter_available("editor rendering test")
}

/// The viewport's rectangle on screen (the central panel), from the accessibility tree is not
/// available for a painted image, so it is found as what is left of the window.
fn viewport_centre(h: &Harness<'_, EditorApp>) -> Pos2 {
    let _ = h;
    // Left panel ~340 px, bottom panels ~190 px, menu ~25 px (see app::show).
    Pos2::new(340.0 + (SIZE.x - 340.0) / 2.0, 25.0 + (SIZE.y - 215.0) / 2.0)
}

fn stroke(h: &mut Harness<'_, EditorApp>, from: Pos2, to: Pos2) {
    h.hover_at(from);
    h.step();
    h.drag_at(from);
    h.step();
    for k in 1..=8 {
        let t = k as f32 / 8.0;
        h.hover_at(from + (to - from) * t);
        h.step();
    }
    h.drop_at(to);
    h.step();
    h.step();
}

#[derive(Debug)]
struct Dropped(PathBuf);

impl egui::DroppedFile for Dropped {
    fn path(&self) -> &Path {
        &self.0
    }
    fn bytes(&self) -> Result<Vec<u8>, String> {
        std::fs::read(&self.0).map_err(|e| e.to_string())
    }
}

fn drop_file(h: &mut Harness<'_, EditorApp>, path: &Path) {
    h.input_mut().dropped_files.push(Arc::new(Dropped(path.to_path_buf())));
    h.step();
}

/// A surface to import: the project's real white-matter surface (`meshes/`, shipped with the
/// project; clean, unlike the pial ones, which cross themselves).
fn test_surface() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../meshes/S1_lh_white_100k.obj")
}

#[test]
fn a_whole_case_from_surface_to_package_matches_the_runtime() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    // Opens on the built-in case.
    assert_eq!(h.state().doc.source.name, "blunt-dissection");

    let surface = test_surface();
    h.state_mut().mesh.target_nodes = 3_000;
    drop_file(&mut h, &surface);
    assert!(h.state().meshing(), "dropping a surface starts meshing: {:?}", h.state().dialogs.messages);
    h.state_mut().wait_meshing();
    h.run_ok();
    let tets = h.state().mesh.tagged.as_ref().map(|t| t.mesh.num_tets()).expect("meshed");
    println!("meshed {} into {tets} tetrahedra", surface.display());

    // A connective-tissue region, painted with the brush from the default view.
    h.get_by_label("Add region").click();
    h.run_ok();
    h.state_mut().tools.tool = Tool::PaintRegion;
    let c = viewport_centre(&h);
    stroke(&mut h, c - Vec2::new(60.0, 0.0), c + Vec2::new(60.0, 0.0));
    let new_region = h.state().doc.source.materials.len() - 1;
    assert_eq!(h.state().tools.paint_material, new_region, "a new region is the brush's");
    let painted = h.state().region_counts()[new_region];
    assert!(painted > 0, "the stroke painted nothing: {:?}", h.state().dialogs.messages);

    // A fixed base, painted from below.
    h.state_mut().view.camera.pitch = -1.5;
    h.state_mut().tools.tool = Tool::PaintFixed;
    stroke(&mut h, c - Vec2::new(40.0, 0.0), c + Vec2::new(40.0, 0.0));
    let fixed = h.state().fixed_nodes();
    assert!(!fixed.is_empty(), "no fixed node painted");
    let (lo, hi) = h.state().bounds().expect("bounds");
    let mid_z = 0.5 * (lo[2] + hi[2]);
    let t = h.state().mesh.tagged.clone().expect("tagged");
    assert!(fixed.iter().all(|&n| t.mesh.rest[n as usize][2] < mid_z), "fixed nodes painted from below lie below");

    // A spatula with a keyframed motion (the button is below the fold of the side panel).
    h.get_by_label("Add spatula").scroll_to_me();
    h.run_ok();
    h.get_by_label("Add spatula").click();
    h.run_ok();
    assert_eq!(h.state().doc.source.instruments.len(), 1);
    // The main body is held; a mesh may have specks (a lone tetrahedron in a thin gyrus) that
    // the editor warns about.
    let warnings = h.state().warnings();
    println!("warnings: {warnings:?}");
    assert!(!warnings.iter().any(|w| w.contains("starts inside")), "{warnings:?}");
    let nodes = t.mesh.num_nodes();
    assert!(
        !warnings.iter().any(|w| w.contains("has no fixed node")
            && w.split(['(', ' ']).filter_map(|x| x.parse::<usize>().ok()).nth(1).is_some_and(|k| k > nodes / 100)),
        "{warnings:?}"
    );

    // Preview steps on the CPU, until the spatula has pushed in (it touches after ~0.13 s).
    h.state_mut().preview.backend = BackendKind::Cpu;
    h.state_mut().step_preview(STEPS);
    assert!(h.state_mut().wait_steps(STEPS as u64, Duration::from_secs(120)), "{STEPS} steps did not arrive");
    h.run_ok();
    let shown = h.state().preview.displacements.clone().expect("CPU preview displacements");

    // Export, load with the runtime, run the same 10 steps: the same mesh, tags and motion.
    let pkg = tmp.path().join("case.fsp");
    assert!(h.state_mut().export(&pkg), "{:?}", h.state().dialogs.messages);
    let spec = fissure::package::read(&pkg).expect("the exported package loads");
    assert_eq!(spec.model.num_tets(), t.mesh.num_tets());
    assert_eq!(spec.model.mesh.region, t.mesh.region);
    let mut pkg_fixed: Vec<u32> = spec.groups.iter().flat_map(|g| g.nodes.iter().copied()).collect();
    pkg_fixed.sort_unstable();
    assert_eq!(pkg_fixed, fixed);
    assert_eq!(spec.instruments.len(), 1);
    let rest = spec.model.rest_flat();
    let (mut p, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("runtime scene");
    for _ in 0..STEPS {
        p.step().expect("runtime step");
    }
    let x = p.positions().expect("positions");
    let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let worst = x.iter().zip(&rest).zip(&shown).map(|((x, r), d)| ((x - r) - f64::from(*d)).abs()).fold(0.0, f64::max);
    let moved = shown.iter().map(|d| d.abs()).fold(0.0f32, f32::max);
    assert!(moved > 0.0, "the spatula never touched the tissue");
    println!(
        "after {STEPS} steps: largest displacement {moved:.3e} m, editor vs runtime {worst:.3e} m (size {size:.3e} m)"
    );
    // The editor shows f32 displacements of the same f64 run.
    assert!(worst <= 1e-6 * size + 1e-9, "editor and runtime differ by {worst:e} m");
}

#[test]
fn a_paint_stroke_undoes_and_redoes() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    let before = h.state().region_counts();
    h.state_mut().tools.paint_material = 1;
    h.key_press(egui::Key::Num2);
    h.run_ok();
    assert_eq!(h.state().tools.tool, Tool::PaintRegion);
    let c = viewport_centre(&h);
    stroke(&mut h, c - Vec2::new(80.0, 20.0), c + Vec2::new(80.0, 20.0));
    let after = h.state().region_counts();
    assert!(after[1] > before[1], "stroke painted nothing: {before:?} -> {after:?}");
    assert!(h.state().doc.dirty);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.run_ok();
    assert_eq!(h.state().region_counts(), before, "undo restores the regions");
    h.key_press_modifiers(egui::Modifiers::COMMAND | egui::Modifiers::SHIFT, egui::Key::Z);
    h.run_ok();
    assert_eq!(h.state().region_counts(), after, "redo re-applies the stroke");
}

#[test]
fn an_autosaved_scenario_is_recovered_after_a_crash() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let state = StateDir { dir: tmp.path().join("state") };
    let mut app = EditorApp::new(state.clone(), None);
    assert!(!app.recovery_offered());
    app.commit(|s| s.name = "unsaved work".into());
    app.doc.autosave(&state).expect("autosave");
    let edited = app.doc.source.clone();
    // The process dies here: no clean quit, the autosave stays.
    drop(app);
    let mut next = EditorApp::new(state.clone(), None);
    assert!(next.recovery_offered(), "a new session offers the autosave");
    next.recover();
    assert_eq!(next.doc.source, edited);
    assert!(next.doc.dirty, "recovered work is unsaved until saved");
    // Saving removes the recovery copy.
    let path = tmp.path().join("saved.toml");
    assert!(next.save_as(&path));
    assert!(state.recovery().is_none());
    let reopened = fissure::scenario::ScenarioSource::parse(&std::fs::read_to_string(&path).expect("read"), "saved")
        .expect("the saved scenario parses");
    assert_eq!(reopened, edited);
}

#[test]
fn bad_dropped_files_give_a_message_not_a_crash() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    let cases: [(&str, &[u8]); 6] = [
        ("empty.obj", b""),
        ("flat.msh", b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 1 1 0\n$EndNodes\n$Elements\n1\n1 4 0 1 2 3 4\n$EndElements\n"),
        ("garbage.stl", b"solid x\nfacet normal nan\n"),
        ("broken.toml", b"schema = 1\nname = [\n"),
        ("newer.toml", b"schema = 99\nname = \"x\"\nunits = \"mm\"\n[mesh]\nkind = \"box\"\nnodes = [2,2,2]\nsize = [1,1,1]\n[[materials]]\nname = \"a\"\nyoung_modulus_pa = 1.0\npoisson_ratio = 0.3\ndensity_kg_per_m3 = 1.0\n"),
        ("notes.txt", b"hello"),
    ];
    for (name, bytes) in cases {
        let p = tmp.path().join(name);
        std::fs::write(&p, bytes).expect("write");
        let doc_before = h.state().doc.source.clone();
        let n = h.state().dialogs.messages.len();
        drop_file(&mut h, &p);
        h.run_ok();
        let msg = h.state().dialogs.messages.get(n).cloned().unwrap_or_default();
        println!("{name}: {msg}");
        assert!(msg.contains(name), "{name}: the message names the file: {msg:?}");
        assert_eq!(h.state().doc.source, doc_before, "{name}: the document is unchanged");
        assert!(!h.state().meshing());
    }
}

/// A two-region volume mesh as Gmsh 2.2: a 4 x 4 x 7 node grid of 20 x 20 x 30 mm, physical
/// group 1 below z = 15 mm (by centroid), 2 above.
fn two_region_msh(path: &Path) -> usize {
    let grid = fissure::mesh::generate::box_grid([4, 4, 7], [20.0, 20.0, 30.0]);
    let mut s = format!("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{}\n", grid.rest.len());
    for (i, p) in grid.rest.iter().enumerate() {
        s += &format!("{} {} {} {}\n", i + 1, p[0], p[1], p[2]);
    }
    s += &format!("$EndNodes\n$Elements\n{}\n", grid.tets.len());
    let mut lower = 0;
    for (t, tet) in grid.tets.iter().enumerate() {
        let z = tet.iter().map(|&n| grid.rest[n as usize][2]).sum::<f64>() / 4.0;
        let g = if z < 15.0 { 1 } else { 2 };
        lower += usize::from(g == 1);
        s += &format!("{} 4 2 {g} 1 {} {} {} {}\n", t + 1, tet[0] + 1, tet[1] + 1, tet[2] + 1, tet[3] + 1);
    }
    std::fs::write(path, s + "$EndElements\n").expect("write the mesh");
    lower
}

#[test]
fn a_dropped_volume_mesh_is_shown_with_its_regions() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    let path = tmp.path().join("two.msh");
    let lower = two_region_msh(&path);
    drop_file(&mut h, &path);
    h.run_ok();
    assert!(!h.state().meshing(), "a volume mesh is read, not meshed");
    let t = h.state().mesh.tagged.clone().unwrap_or_else(|| panic!("not shown: {:?}", h.state().mesh.tag_error));
    assert_eq!(t.mesh.num_tets(), 270);
    let names: Vec<String> = h.state().doc.source.materials.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names[1..], ["region 1".to_string(), "region 2".to_string()], "{names:?}");
    let counts = h.state().region_counts();
    assert_eq!(counts[1..], [lower, 270 - lower], "each file region in its own material");
    // The reader's report is in the mesh panel.
    h.get_by_label("Volume mesh report");
    let report = h.state().mesh.volume_report.clone().unwrap_or_default();
    assert!(report.contains("regions (from Gmsh physical groups)") && report.contains("frame: Gmsh"), "{report}");
    // Saved and reopened: the same regions, read from the file again.
    let scenario = tmp.path().join("two.toml");
    assert!(h.state_mut().save_as(&scenario));
    h.state_mut().open(&scenario);
    h.run_ok();
    assert_eq!(h.state().region_counts()[1..], [lower, 270 - lower]);
}

/// A 16^3 NIfTI-1 label map of 1 mm voxels: label 2 within 4 mm of the centre, 3 out to 7 mm.
fn balls_nii(path: &Path) {
    let n = 16usize;
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (k, d) in [3i16, 16, 16, 16, 1, 1, 1, 1].into_iter().enumerate() {
        h[40 + 2 * k..42 + 2 * k].copy_from_slice(&d.to_le_bytes());
    }
    h[70..72].copy_from_slice(&4i16.to_le_bytes());
    for k in 0..4 {
        h[76 + 4 * k..80 + 4 * k].copy_from_slice(&1f32.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[123] = 2;
    h[344..348].copy_from_slice(b"n+1\0");
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = [i, j, k].map(|x| x as f64 - 7.5).iter().map(|x| x * x).sum::<f64>().sqrt();
                let l: i16 = if r < 4.0 {
                    2
                } else if r < 7.0 {
                    3
                } else {
                    0
                };
                h.extend(l.to_le_bytes());
            }
        }
    }
    std::fs::write(path, h).expect("write the label map");
}

#[test]
fn a_dropped_label_map_is_meshed_with_a_material_per_label() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    h.state_mut().mesh.target_nodes = 1500;
    let path = tmp.path().join("balls.nii");
    balls_nii(&path);
    drop_file(&mut h, &path);
    h.run_ok();
    let t = h.state().mesh.tagged.clone().unwrap_or_else(|| panic!("not shown: {:?}", h.state().mesh.tag_error));
    let names: Vec<String> = h.state().doc.source.materials.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names[1..], ["label 2".to_string(), "label 3".to_string()], "{names:?}");
    let counts = h.state().region_counts();
    assert!(counts[1] > 0 && counts[2] > counts[1], "{counts:?} of {}", t.mesh.num_tets());
    h.get_by_label("Volume mesh report");
    // Cut by the label interfaces by default; the staircase of centroid labels on a click, the
    // label volume meshed again uncut (fewer tetrahedra: no cut pieces).
    assert!(h.state().mesh.volume_report.as_deref().is_some_and(|r| r.contains("the lattice cut by them")));
    h.get_by_label("centroid (staircase)").click();
    h.run_ok();
    let staircase =
        h.state().mesh.tagged.clone().unwrap_or_else(|| panic!("not shown: {:?}", h.state().mesh.tag_error));
    assert!(
        matches!(
            h.state().doc.source.mesh,
            fissure::scenario::MeshSource::Labels {
                interfaces: Some(fissure::scenario::LabelInterfaces::Centroid),
                ..
            }
        ),
        "{:?}",
        h.state().doc.source.mesh
    );
    assert!(staircase.mesh.num_tets() < t.mesh.num_tets(), "{} vs {}", staircase.mesh.num_tets(), t.mesh.num_tets());
    assert!(h.state().mesh.volume_report.as_deref().is_some_and(|r| r.contains("label interfaces not cut")));
    // The finer region re-meshes the label volume on a graded lattice (the staircase mode kept).
    h.get_by_label("finer region (graded lattice)").click();
    h.run_ok();
    h.get_by_label("Re-mesh").click();
    h.run_ok();
    let graded = h.state().mesh.tagged.clone().unwrap_or_else(|| panic!("not shown: {:?}", h.state().mesh.tag_error));
    assert!(
        matches!(
            &h.state().doc.source.mesh,
            fissure::scenario::MeshSource::Labels {
                refine: Some(r),
                interfaces: Some(fissure::scenario::LabelInterfaces::Centroid),
                ..
            } if r.factor == 4
        ),
        "{:?}",
        h.state().doc.source.mesh
    );
    assert!(
        graded.mesh.num_tets() > staircase.mesh.num_tets(),
        "{} vs {}",
        graded.mesh.num_tets(),
        staircase.mesh.num_tets()
    );
    assert!(h.state().mesh.volume_report.as_deref().is_some_and(|r| r.contains("graded: 4x finer")));
}

#[test]
fn the_viewport_renders_the_built_in_case_like_its_snapshot() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    {
        let app = h.state_mut();
        app.view.camera = fissure_editor::camera::OrbitCamera {
            target: [0.024, 0.024, 0.024],
            yaw: -0.9,
            pitch: 0.45,
            distance: 0.11,
            fov_y: 0.8,
        };
        app.view.wireframe = true;
        app.view.clip = (true, 1, 0.5);
    }
    h.state_mut().commit(|_| {});
    h.run_ok();
    // Clipping changes geometry; run a few frames so it is uploaded and drawn.
    h.state_mut().retag();
    h.run_steps(3);
    let (w, hgt, px) = h.state().viewport_pixels().expect("a rendered viewport");
    common::snapshot("viewport-blunt-dissection.png", w, hgt, &px);
    // The image is not blank: the case is drawn in several colours.
    let distinct: std::collections::HashSet<[u8; 3]> =
        px.chunks(4).map(|p| [p[0] / 32, p[1] / 32, p[2] / 32]).collect();
    assert!(distinct.len() > 8, "only {} colours drawn", distinct.len());
}

/// File > Open example lists the project's scenarios, the real hemisphere's fissure retraction
/// first, and opens it.
#[test]
fn the_file_menu_opens_the_real_brain_example() {
    if !adapter_available() {
        return;
    }
    let examples = fissure_editor::document::examples();
    assert!(examples.len() >= 4, "{examples:?}");
    assert!(examples[0].1.ends_with("scenarios/hemisphere-sylvian.toml"), "{examples:?}");
    assert!(examples[1].1.ends_with("scenarios/hemisphere-press.toml"), "{examples:?}");
    for (_, p) in &examples {
        let text = std::fs::read_to_string(p).expect("readable");
        fissure::scenario::ScenarioSource::parse(&text, &p.display().to_string()).expect("every example parses");
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = harness(&tmp.path().join("state"));
    h.run_ok();
    h.get_by_label("File").click();
    h.run_ok();
    h.get_by_label("Open example").click();
    h.run_ok();
    h.get_by_label_contains("Sylvian").click();
    h.run_ok();
    assert_eq!(h.state().doc.source.name, "hemisphere-sylvian", "{:?}", h.state().dialogs.messages);
    assert!(h.state().doc.path.as_ref().is_some_and(|p| p.ends_with("hemisphere-sylvian.toml")));
}
