//! Authoring on the anatomy, driven through egui_kittest on wgpu (lavapipe here and in CI):
//! placing a spatula by clicking the surface (of the built-in case and of a generated
//! ellipsoid, against the analytic normal), moving and turning it with the gizmo, keyframe
//! depths, the ruler against a known distance, the lasso against a known set, the connected
//! piece fill, the finer ball centred by a click, framing, smooth shading against flat, the
//! scan's distance map against the mesh report, and snapshots of smooth shading and of the scan
//! overlay.

mod common;

use std::path::{Path, PathBuf};

use eframe::egui::{Pos2, Vec2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use fissure::scenario::MotionSource;
use fissure_editor::EditorApp;
use fissure_editor::app::{Handle, LassoTarget, Tool};
use fissure_editor::camera::OrbitCamera;

use common::harness;

fn adapter_available() -> bool {
    common::adapter_available("editor authoring test")
}

/// Semi-axes of the generated ellipsoid, mm.
const AXES: [f64; 3] = [40.0, 25.0, 30.0];

/// An ellipsoid surface (a subdivided icosahedron pushed onto it) written as OBJ.
fn ellipsoid_obj(path: &Path) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..5 {
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::new();
        for tri in &f {
            let mut m = [0usize; 3];
            for k in 0..3 {
                let (a, b) = (tri[k].min(tri[(k + 1) % 3]), tri[k].max(tri[(k + 1) % 3]));
                m[k] = *mid.entry((a, b)).or_insert_with(|| {
                    v.push([0, 1, 2].map(|j| 0.5 * (v[a][j] + v[b][j])));
                    v.len() - 1
                });
            }
            next.extend([[tri[0], m[0], m[2]], [tri[1], m[1], m[0]], [tri[2], m[2], m[1]], [m[0], m[1], m[2]]]);
        }
        f = next;
    }
    let mut text = String::new();
    for p in &v {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        text.push_str(&format!("v {} {} {}\n", AXES[0] * p[0] / l, AXES[1] * p[1] / l, AXES[2] * p[2] / l));
    }
    for tri in &f {
        text.push_str(&format!("f {} {} {}\n", tri[0] + 1, tri[1] + 1, tri[2] + 1));
    }
    std::fs::write(path, text).expect("write the ellipsoid");
}

/// The outward unit normal of the ellipsoid at (or nearest) `p`, mm.
fn ellipsoid_normal(p: [f64; 3]) -> [f64; 3] {
    let g = [0, 1, 2].map(|k| p[k] / (AXES[k] * AXES[k]));
    let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    g.map(|x| x / l)
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let la = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let lb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (d / (la * lb)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// A harness on the built-in case, run until the viewport has been drawn.
fn built_in(tmp: &Path) -> Harness<'static, EditorApp> {
    let mut h = harness(&tmp.join("state"));
    h.run_ok();
    h
}

/// A harness with the generated ellipsoid imported and meshed.
fn ellipsoid(tmp: &Path) -> (Harness<'static, EditorApp>, PathBuf) {
    let path = tmp.join("ellipsoid.obj");
    ellipsoid_obj(&path);
    let mut h = built_in(tmp);
    h.state_mut().mesh.target_nodes = 6_000;
    h.state_mut().import_surface(&path);
    h.state_mut().wait_meshing();
    h.run_ok();
    assert!(h.state().mesh.tagged.is_some(), "{:?}", h.state().dialogs.messages);
    (h, path)
}

/// Screen point of world point `p` (metres) in the viewport as last drawn.
fn screen_of(h: &Harness<'_, EditorApp>, p: [f64; 3]) -> Pos2 {
    let r = h.state().viewport_rect().expect("viewport drawn");
    let [x, y] = h.state().view.camera.project(p, r.width(), r.height()).expect("in front");
    r.min + Vec2::new(x, y)
}

/// A press and release at `at`, the pointer staying there.
fn click(h: &mut Harness<'_, EditorApp>, at: Pos2) {
    h.hover_at(at);
    h.step();
    h.drag_at(at);
    h.step();
    h.event(eframe::egui::Event::PointerButton {
        pos: at,
        button: eframe::egui::PointerButton::Primary,
        pressed: false,
        modifiers: eframe::egui::Modifiers::NONE,
    });
    h.step();
    h.step();
}

fn drag(h: &mut Harness<'_, EditorApp>, path: &[Pos2]) {
    h.hover_at(path[0]);
    h.step();
    h.drag_at(path[0]);
    h.step();
    for w in path.windows(2) {
        for k in 1..=6 {
            h.hover_at(w[0] + (w[1] - w[0]) * (k as f32 / 6.0));
            h.step();
        }
    }
    h.drop_at(path[path.len() - 1]);
    h.step();
    h.step();
}

/// The built-in block's top face seen from above: camera and the face's height (metres).
fn look_at_top(h: &mut Harness<'_, EditorApp>) -> ([f64; 3], [f64; 3]) {
    let (lo, hi) = h.state().bounds().expect("bounds");
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]];
    h.state_mut().view.camera = OrbitCamera { target: centre, yaw: -1.2, pitch: 1.2, distance: 0.12, fov_y: 0.8 };
    h.state_mut().retag();
    h.run_ok();
    (lo, hi)
}

#[test]
fn a_click_on_the_built_in_case_places_a_spatula_on_its_surface() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    let (_, hi) = look_at_top(&mut h);
    let before = h.state().doc.source.instruments.len();
    h.state_mut().tools.tool = Tool::Place;
    let target = h.state().view.camera.target;
    let at = screen_of(&h, [target[0] + 0.004, target[1] - 0.003, hi[2]]);
    click(&mut h, at);
    let src = h.state().doc.source.clone();
    assert_eq!(src.instruments.len(), before + 1, "{:?}", h.state().dialogs.messages);
    let inst = &src.instruments[before];
    let MotionSource::Keyframes(keys) = &inst.motion else { panic!("keyframes") };
    assert_eq!(keys.len(), 2);
    let u = src.units.scale();
    let p = keys[0].pose;
    // The blade stands on the top face along its normal (+z), tip on the surface.
    assert!(angle_deg(p.length_axis, [0.0, 0.0, 1.0]).min(angle_deg(p.length_axis, [0.0, 0.0, -1.0])) < 1e-6);
    let tip = p.position[2] - 0.5 * inst.length * 1.04;
    assert!((tip - hi[2] / u).abs() < 1e-6, "tip at {tip}, surface at {}", hi[2] / u);
    // Where it was clicked.
    assert!((p.position[0] - (target[0] + 0.004) / u).abs() < 0.05, "{:?}", p.position);
    assert!((p.position[1] - (target[1] - 0.003) / u).abs() < 0.05, "{:?}", p.position);
    // The width follows the view's horizontal, in the tangent plane.
    let width = fissure_editor::app::authoring::pose_axes(&p)[1];
    assert!(width[2].abs() < 1e-9, "{width:?}");
    // The second keyframe presses in along the normal; its depth is reported.
    let press = keys[0].pose.position[2] - keys[1].pose.position[2];
    assert!(press > 0.0);
    let depths = h.state_mut().keyframe_depths();
    let d = &depths[before];
    assert_eq!(d[0].depth_m, None, "the first pose touches without entering: {d:?}");
    let want = press - 0.02 * inst.length;
    let got = d[1].depth_m.expect("the pressed pose is inside") / u;
    assert!((got - want).abs() < 1e-6 * want.max(1.0), "depth {got} for {want}");
    // One undo step removes it.
    h.state_mut().undo();
    assert_eq!(h.state().doc.source.instruments.len(), before);
}

#[test]
fn a_click_on_an_ellipsoid_orients_the_blade_by_its_normal_within_a_degree() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    h.state_mut().tools.tool = Tool::Place;
    let r = h.state().viewport_rect().expect("viewport drawn");
    let mut worst: f64 = 0.0;
    let mut placed = 0;
    for (yaw, pitch, dx, dy) in
        [(-0.9, 0.45, 0.0, 0.0), (0.4, -0.3, 40.0, -30.0), (2.2, 0.9, -60.0, 20.0), (-2.5, 0.1, 25.0, 45.0)]
    {
        {
            let cam = &mut h.state_mut().view.camera;
            cam.yaw = yaw;
            cam.pitch = pitch;
        }
        h.state_mut().tools.selected_instrument = None;
        h.run_ok();
        let at = r.center() + Vec2::new(dx, dy);
        let n = h.state().doc.source.instruments.len();
        click(&mut h, at);
        assert_eq!(h.state().doc.source.instruments.len(), n + 1, "{:?}", h.state().dialogs.messages);
        let inst = &h.state().doc.source.instruments[n];
        let MotionSource::Keyframes(keys) = &inst.motion else { panic!("keyframes") };
        let p = keys[0].pose;
        let tip = [0, 1, 2].map(|k| p.position[k] - 0.5 * inst.length * 1.04 * p.length_axis[k]);
        // The tip is on the ellipsoid (the mesh boundary is within its fidelity of it).
        let level = (0..3).map(|k| (tip[k] / AXES[k]).powi(2)).sum::<f64>().sqrt();
        assert!((level - 1.0).abs() < 0.03, "tip {tip:?} at level {level}");
        let err = angle_deg(p.length_axis, ellipsoid_normal(tip));
        println!("yaw {yaw}, pitch {pitch}: tip {tip:?} mm, normal off by {err:.3} degrees");
        worst = worst.max(err);
        placed += 1;
    }
    assert_eq!(placed, 4);
    assert!(worst < 1.0, "placed normal off the analytic one by {worst} degrees");
}

#[test]
fn the_gizmo_moves_along_and_turns_about_the_blade_axes() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    look_at_top(&mut h);
    h.state_mut().tools.tool = Tool::Place;
    let r = h.state().viewport_rect().expect("drawn");
    click(&mut h, r.center());
    let i = h.state().tools.selected_instrument.expect("the placed spatula is selected");
    h.run_ok();
    let pose0 =
        fissure_editor::app::authoring::pose_at(&h.state().doc.source, &h.state().doc.source.instruments[i], 0.0);
    let axes0 = fissure_editor::app::authoring::pose_axes(&pose0);
    let handles = h.state().gizmo_handles();
    assert_eq!(handles.len(), 6, "{handles:?}");
    // Translate along the width axis: drag the arm's end outward along its screen direction.
    let (centre_px, end_px) = {
        let end = handles.iter().find(|(k, _)| *k == Handle::Translate(1)).expect("width arm").1;
        (screen_of(&h, pose0.position.map(|c| c * h.state().doc.source.units.scale())), end)
    };
    let dir = (end_px - centre_px).normalized();
    let undo_before = h.state().history.depth();
    drag(&mut h, &[end_px, end_px + dir * 40.0]);
    let inst = &h.state().doc.source.instruments[i];
    let pose1 = fissure_editor::app::authoring::pose_at(&h.state().doc.source, inst, 0.0);
    let moved = [0, 1, 2].map(|k| pose1.position[k] - pose0.position[k]);
    let along: f64 = (0..3).map(|k| moved[k] * axes0[1][k]).sum();
    let off: f64 = (0..3).map(|k| (moved[k] - along * axes0[1][k]).powi(2)).sum::<f64>().sqrt();
    println!("gizmo translate: {along:.4} along the width axis, {off:.2e} off it");
    assert!(along > 0.5, "moved {along} along the width axis");
    assert!(off < 1e-9 * along.abs().max(1.0), "moved {off} off the axis");
    assert!(angle_deg(pose1.length_axis, pose0.length_axis) < 1e-6, "a translation does not turn the blade");
    assert_eq!(h.state().history.depth(), undo_before + 1, "one undo step per drag");
    // Turn about the length axis (pointing at the viewer from above): the length axis stays,
    // the others turn.
    h.run_ok();
    let handles = h.state().gizmo_handles();
    let rot = handles.iter().find(|(k, _)| *k == Handle::Rotate(0)).expect("rotate handle").1;
    let centre = screen_of(&h, pose1.position.map(|c| c * h.state().doc.source.units.scale()));
    let v = rot - centre;
    let turned = centre + Vec2::new(-v.y, v.x);
    drag(&mut h, &[rot, centre + (v + Vec2::new(-v.y, v.x)) * 0.7, turned]);
    let inst = &h.state().doc.source.instruments[i];
    let pose2 = fissure_editor::app::authoring::pose_at(&h.state().doc.source, inst, 0.0);
    let axes2 = fissure_editor::app::authoring::pose_axes(&pose2);
    let turn = angle_deg(axes2[1], fissure_editor::app::authoring::pose_axes(&pose1)[1]);
    println!("gizmo rotate: width axis turned {turn:.1} degrees");
    assert!(angle_deg(axes2[0], axes0[0]) < 1e-6, "the length axis moved");
    assert!(turn > 30.0, "turned only {turn} degrees");
    assert_eq!(pose2.position, pose1.position);
    h.state_mut().undo();
    let back =
        fissure_editor::app::authoring::pose_at(&h.state().doc.source, &h.state().doc.source.instruments[i], 0.0);
    assert_eq!(back, pose1, "undo restores the pose before the turn");
}

#[test]
fn the_ruler_measures_a_known_distance() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    let (_, hi) = look_at_top(&mut h);
    h.state_mut().tools.tool = Tool::Ruler;
    let c = h.state().view.camera.target;
    let (a, b) = ([c[0] - 0.012, c[1] - 0.005, hi[2]], [c[0] + 0.009, c[1] + 0.011, hi[2]]);
    let want = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let (pa, pb) = (screen_of(&h, a), screen_of(&h, b));
    click(&mut h, pa);
    click(&mut h, pb);
    let got = h.state().ruler_distance().expect("two points");
    println!("ruler: {got:.6e} m for {want:.6e} m");
    // The clicks land within a hundredth of a point of the projected points.
    assert!((got - want).abs() < 1e-4 * want, "ruler {got} for {want}");
    assert!(h.state().dialogs.messages.last().is_some_and(|m| m.starts_with("distance ")));
}

#[test]
fn a_lasso_selects_the_nodes_it_encloses_on_the_facing_surface() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    let (lo, hi) = look_at_top(&mut h);
    let fixed_before = h.state().fixed_nodes();
    let t = h.state().mesh.tagged.clone().expect("tagged");
    // A world rectangle on the top face with its sides halfway between grid nodes.
    let xs: Vec<f64> = {
        let mut v: Vec<f64> = t.mesh.rest.iter().map(|p| p[0]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        v
    };
    let step = xs[1] - xs[0];
    let c = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let (x0, x1) = (c[0] - 2.5 * step, c[0] + 1.5 * step);
    let (y0, y1) = (c[1] - 1.5 * step, c[1] + 2.5 * step);
    let mut want: Vec<u32> = (0..t.mesh.num_nodes() as u32)
        .filter(|&n| {
            let p = t.mesh.rest[n as usize];
            (p[2] - hi[2]).abs() < 1e-9 && p[0] > x0 && p[0] < x1 && p[1] > y0 && p[1] < y1
        })
        .collect();
    want.extend(fixed_before.iter().copied());
    want.sort_unstable();
    want.dedup();
    assert!(want.len() >= 12, "{want:?}");
    h.state_mut().tools.tool = Tool::Lasso;
    h.state_mut().tools.lasso_target = LassoTarget::FixedNodes;
    let corners = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|[x, y]| screen_of(&h, [x, y, hi[2]]));
    drag(&mut h, &corners);
    let got = h.state().fixed_nodes();
    assert_eq!(got, want, "the lasso selected {} nodes for {}", got.len(), want.len());
}

#[test]
fn fill_paints_the_connected_piece_of_a_region() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    look_at_top(&mut h);
    // A new material, filled into the piece under the centre (the block's one body region).
    h.get_by_label("Add region").click();
    h.run_ok();
    let m = h.state().doc.source.materials.len() - 1;
    let t = h.state().mesh.tagged.clone().expect("tagged");
    let r = h.state().viewport_rect().expect("drawn");
    assert!(h.state().pick_at((r.center() - r.min).to_pos2(), r.size()).is_some(), "the centre hits the block");
    h.state_mut().tools.tool = Tool::Fill;
    click(&mut h, r.center());
    let counts = h.state().region_counts();
    // The piece: every tetrahedron connected to the clicked one through its region.
    let seed = {
        let shown = vec![true; t.mesh.num_tets()];
        let faces = fissure_editor::geometry::boundary_faces(&t.mesh.tets, &shown);
        let x: Vec<f64> = t.mesh.rest.iter().flatten().copied().collect();
        let (o, d) = h.state().view.camera.ray(r.width() / 2.0, r.height() / 2.0, r.width(), r.height());
        let (f, _) = fissure_editor::geometry::pick(&x, &faces, o, d).expect("hit");
        faces[f].tet
    };
    let region = t.mesh.region[seed as usize];
    let piece = fissure_editor::geometry::connected_tets(&t.mesh.tets, seed, |i| t.mesh.region[i] == region);
    println!("fill: {} tetrahedra of region {region} (of {})", piece.len(), t.mesh.num_tets());
    assert!(!piece.is_empty());
    assert_eq!(counts[m], piece.len(), "{counts:?}");
}

#[test]
fn framing_faces_the_largest_extent_and_fills_the_view() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    h.state_mut().view.camera.yaw = 1.0;
    h.run_ok();
    h.key_press(eframe::egui::Key::F);
    h.run_ok();
    let cam = h.state().view.camera;
    let (_, _, f) = cam.basis();
    // The ellipsoid's shortest axis is y: the view looks along it, a little off.
    let off = angle_deg(f, [0.0, 1.0, 0.0]).min(angle_deg(f, [0.0, -1.0, 0.0]));
    assert!(off < 25.0, "view {off} degrees off the shortest axis");
    let (lo, hi) = h.state().bounds().expect("bounds");
    let r = h.state().viewport_rect().expect("drawn");
    let (mut min, mut max) = ([f32::MAX; 2], [f32::MIN; 2]);
    for i in 0..8 {
        let c = [0, 1, 2].map(|j| if i & (1 << j) == 0 { lo[j] } else { hi[j] });
        let [x, y] = cam.project(c, r.width(), r.height()).expect("in front");
        assert!(x >= -0.5 && x <= r.width() + 0.5 && y >= -0.5 && y <= r.height() + 0.5, "corner off screen: {x}, {y}");
        min = [min[0].min(x), min[1].min(y)];
        max = [max[0].max(x), max[1].max(y)];
    }
    let fill = ((max[0] - min[0]) / r.width()).max((max[1] - min[1]) / r.height());
    println!("viewport {r:?}, camera {cam:?}, box {lo:?}..{hi:?}, projected {min:?}..{max:?}");
    println!("framed: view {off:.1} degrees off the shortest axis; the box fills {:.0}% of the view", 100.0 * fill);
    assert!(fill > 0.85, "the box fills only {fill} of the view");
}

/// Mean absolute second difference of luminance along rows, over pixels where three in a row
/// show the model (not the background): a lighting gradient has little, a facet edge a lot.
fn roughness(w: u32, h: u32, px: &[u8]) -> f64 {
    let lum = |i: usize| 0.3 * f64::from(px[4 * i]) + 0.59 * f64::from(px[4 * i + 1]) + 0.11 * f64::from(px[4 * i + 2]);
    let background = lum(0);
    let (mut sum, mut n) = (0.0, 0usize);
    for y in 0..h as usize {
        for x in 1..w as usize - 1 {
            let i = y * w as usize + x;
            let (a, b, c) = (lum(i - 1), lum(i), lum(i + 1));
            if [a, b, c].iter().all(|v| (v - background).abs() > 6.0) {
                sum += (a - 2.0 * b + c).abs();
                n += 1;
            }
        }
    }
    sum / n.max(1) as f64
}

fn pixels(h: &mut Harness<'_, EditorApp>) -> (u32, u32, Vec<u8>) {
    h.state_mut().retag();
    h.run_steps(3);
    h.state().viewport_pixels().expect("a rendered viewport")
}

#[test]
fn smooth_shading_is_smoother_than_flat_and_matches_its_snapshot() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    h.state_mut().view.camera = OrbitCamera { target: [0.0; 3], yaw: -0.9, pitch: 0.45, distance: 0.16, fov_y: 0.8 };
    // The surface alone (the box's lines would count as edges).
    h.state_mut().view.bounds_and_scale = false;
    let (w, ht, smooth) = pixels(&mut h);
    h.state_mut().view.smooth = false;
    let (_, _, flat) = pixels(&mut h);
    let (rs, rf) = (roughness(w, ht, &smooth), roughness(w, ht, &flat));
    println!("luminance step between neighbours: smooth {rs:.3}, flat {rf:.3} (of 255)");
    assert!(rs < 0.6 * rf, "smooth shading is not smoother: {rs} against flat {rf}");
    if std::env::var_os("FISSURE_WRITE_FLAT").is_some() {
        image::RgbaImage::from_raw(w, ht, flat.clone()).expect("image").save("/tmp/flat.png").expect("write");
    }
    common::snapshot("viewport-ellipsoid-smooth.png", w, ht, &smooth);
}

#[test]
fn the_scan_distance_map_agrees_with_the_mesh_report() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    let u = h.state().doc.source.units.scale();
    let report = h.state().mesh.result.as_ref().expect("meshed from the surface").report.clone();
    let d = h.state_mut().scan_distances().expect("a scan").clone();
    println!(
        "mesh to scan max {:.4e}; scan to mesh max {:.4e}, mean {:.4e} (report: {:.4e}; {:.4e}, {:.4e})",
        d.boundary_to_scan_max_m / u,
        d.scan_to_boundary_max_m / u,
        d.scan_to_boundary_mean_m / u,
        report.boundary_to_surface_max,
        report.surface_to_boundary_max,
        report.surface_to_boundary_mean
    );
    // The same figures the mesh report gives, measured the same way on the scaled mesh.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1e-9);
    assert!(close(d.scan_to_boundary_max_m / u, report.surface_to_boundary_max));
    assert!(close(d.scan_to_boundary_mean_m / u, report.surface_to_boundary_mean));
    assert!((d.boundary_to_scan_max_m / u - report.boundary_to_surface_max).abs() < 1e-9);
    // The map's red is the larger of the two, and some node carries it.
    assert!(close(d.max_m, d.scan_to_boundary_max_m.max(d.boundary_to_scan_max_m)));
    assert!(
        d.per_node_m.iter().any(|&v| close(f64::from(v), d.max_m) || (f64::from(v) - d.max_m).abs() < 1e-7 * d.max_m)
    );
    // Per region: the one region's figures are the map's.
    let by_region = h.state_mut().scan_distances_by_region().expect("a scan");
    let (max, _) = by_region[0].expect("the body's boundary");
    assert!(close(max, d.max_m), "{max} against {}", d.max_m);
    assert!(by_region[1..].iter().all(Option::is_none), "{by_region:?}");
    // Interior nodes have none.
    let finite = d.per_node_m.iter().filter(|v| v.is_finite()).count();
    assert!(finite > 0 && finite < d.per_node_m.len());
}

#[test]
fn the_scan_overlay_and_outline_show_on_a_clipped_ellipsoid_like_their_snapshot() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    // The overlay, seen from outside: tints the surface where the scan lies on or before it.
    h.state_mut().view.camera = OrbitCamera { target: [0.0; 3], yaw: -0.6, pitch: 0.35, distance: 0.15, fov_y: 0.8 };
    h.state_mut().view.scan_outline = false;
    let (w, ht, plain) = pixels(&mut h);
    h.state_mut().view.scan_overlay = true;
    let (_, _, tinted) = pixels(&mut h);
    let changed = plain.chunks(4).zip(tinted.chunks(4)).filter(|(a, b)| a[..3] != b[..3]).count();
    let share = changed as f64 / (w * ht) as f64;
    println!("the overlay changes {:.1}% of the pixels", 100.0 * share);
    assert!(share > 0.05, "the overlay changed only {share} of the pixels");
    // The outline, on the clipping plane seen face on: yellow on the cut's rim.
    h.state_mut().view.camera = OrbitCamera { target: [0.0; 3], yaw: 1.2, pitch: 0.35, distance: 0.15, fov_y: 0.8 };
    h.state_mut().view.clip = (true, 1, 0.5);
    h.state_mut().view.scan_outline = true;
    let (w, ht, over) = pixels(&mut h);
    let yellow = over.chunks(4).filter(|p| p[0] > 230 && p[1] > 220 && p[2] < 90).count();
    println!("{yellow} outline pixels");
    assert!(yellow > 50, "{yellow} outline pixels");
    common::snapshot("viewport-ellipsoid-scan-overlay.png", w, ht, &over);
}

/// An idle editor settles: no frame asks for another, so a window that nothing happens in is not
/// painted again (a repaint requested every frame kept the software rasteriser busy at 100 ms a
/// frame).
#[test]
fn an_idle_editor_stops_repainting() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    let _ = h.try_run();
    let steps = h.try_run().map_err(|e| e.to_string());
    println!("an idle frame settles after {steps:?} steps");
    assert!(steps.as_ref().is_ok_and(|&s| s <= 3), "the idle editor keeps repainting: {steps:?}");
}

/// The summary of the built-in case against what its source says: a 48 mm block of 15 x 15 x 21
/// nodes, its base fixed, two spatulas, every stage; the package size what compiling writes.
/// Headless (no GPU needed).
#[test]
fn the_summary_gives_the_built_in_case_at_a_glance() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut app = EditorApp::new(fissure_editor::document::StateDir { dir: tmp.path().join("state") }, None);
    let s = app.compute_summary().expect("a summary");
    assert_eq!((s.nodes, s.tets), (4725, 19600));
    assert!(s.size.iter().all(|&x| (x - 48.0).abs() < 1e-9), "{:?}", s.size);
    let volume: f64 = s.regions.iter().map(|r| r.volume).sum();
    assert!((volume - 48.0f64.powi(3)).abs() < 1e-6 * volume, "{volume}");
    assert!(s.regions.iter().all(|r| r.breaks));
    assert_eq!(s.fixed_nodes, 15 * 15, "the base plane");
    assert_eq!(s.instruments.len(), 2);
    assert!(s.instruments.iter().all(|i| i.motion.starts_with("constant velocity") && i.until_s.is_none()));
    let p = s.package.clone().expect("compiles");
    assert_eq!(p.stages, ["dynamics", "contact", "fracture"]);
    let spec = app.compile().expect("compiles");
    assert_eq!(p.bytes, fissure::package::to_bytes(&spec).len());
    // The panel's summary: counts at once, the package from the background.
    let first = app.case_summary().expect("a summary");
    assert_eq!(first.nodes, 4725);
    let started = std::time::Instant::now();
    let package = loop {
        let s = app.case_summary().expect("a summary");
        if s.package.as_ref().err().is_none_or(|e| e != fissure_editor::app::summary::MEASURING) {
            break s.package;
        }
        assert!(started.elapsed().as_secs() < 60, "the package was not measured");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(package, Ok(p));
    // Keyframe travel: a spatula placed by numbers moving 10 then 5 units.
    app.commit(|s| {
        s.instruments[0].motion = fissure::scenario::MotionSource::Keyframes(
            [(0.0, 0.0), (1.0, 10.0), (3.0, 15.0)]
                .map(|(t, x)| fissure::scenario::KeyframeSource {
                    time_s: t,
                    pose: fissure::scenario::PoseSource {
                        position: [20.0 + x, 24.0, 60.0],
                        length_axis: [0.0, 0.0, 1.0],
                        thickness_axis: [1.0, 0.0, 0.0],
                    },
                })
                .to_vec(),
        )
    });
    let s = app.compute_summary().expect("a summary");
    assert!(
        (s.instruments[0].travel - 15.0).abs() < 1e-12 && s.instruments[0].until_s == Some(3.0),
        "{:?}",
        s.instruments[0]
    );
}

/// The mesh panel's finer region: ticked, it fills in a ball around the mesh's middle; a re-mesh
/// writes it as the source's `refine` and meshes a graded lattice (more tetrahedra, the report's
/// region figures); unticked, a re-mesh meshes the uniform lattice again.
#[test]
fn the_mesh_panel_re_meshes_a_ball_finer() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    let uniform = h.state().mesh.tagged.as_ref().map(|t| t.mesh.num_tets()).expect("meshed");
    h.get_by_label("finer region (graded lattice)").click();
    h.run_ok();
    let d = h.state().mesh.refine.clone();
    assert!(d.on && d.factor == 4 && d.radius > 0.0, "{d:?}");
    h.get_by_label("Re-mesh").click();
    h.run_ok();
    h.state_mut().wait_meshing();
    h.run_ok();
    match &h.state().doc.source.mesh {
        fissure::scenario::MeshSource::Surface { refine: Some(r), .. } => {
            assert_eq!(r.factor, 4);
            assert!(
                matches!(r.select, fissure::scenario::Selector::Sphere { centre, radius } if centre == d.centre && radius == d.radius),
                "{r:?}"
            );
        }
        m => panic!("no refine: {m:?}"),
    }
    let graded = h.state().mesh.tagged.as_ref().map(|t| t.mesh.num_tets()).expect("meshed again");
    let report = &h.state().mesh.result.as_ref().expect("a mesh result").report;
    let g = report.graded.as_ref().expect("graded figures");
    println!("{uniform} tetrahedra uniform, {graded} graded\n{report}");
    assert!(graded > uniform && g.factor == 4 && g.region_tets > 0 && g.region_volume > 0.0, "{report}");
    // Off again: the uniform lattice.
    h.get_by_label("finer region (graded lattice)").click();
    h.run_ok();
    h.get_by_label("Re-mesh").click();
    h.run_ok();
    h.state_mut().wait_meshing();
    h.run_ok();
    assert!(matches!(h.state().doc.source.mesh, fissure::scenario::MeshSource::Surface { refine: None, .. }));
    assert_eq!(h.state().mesh.tagged.as_ref().map(|t| t.mesh.num_tets()), Some(uniform));
}

/// A scenario's own finer region of another shape (the Sylvian box) survives re-meshes: one
/// asked before the panel was filled from the source (its mesh not shown yet), and one after,
/// with the panel showing it as kept.
#[test]
fn a_scenario_s_box_refinement_is_kept_by_a_re_mesh() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = built_in(tmp.path());
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/hemisphere-sylvian-graded.toml");
    h.state_mut().open(&path);
    let boxed = |h: &Harness<'_, EditorApp>| match &h.state().doc.source.mesh {
        fissure::scenario::MeshSource::Surface { refine: Some(r), .. } => {
            r.factor == 4 && matches!(r.select, fissure::scenario::Selector::Box { .. })
        }
        _ => false,
    };
    assert!(boxed(&h), "{:?}", h.state().doc.source.mesh);
    h.state_mut().remesh();
    assert!(boxed(&h), "a re-mesh before the panel was filled: {:?}", h.state().doc.source.mesh);
    h.state_mut().wait_meshing();
    h.run_ok();
    assert!(h.state().mesh.refine.kept.is_some(), "{:?}", h.state().mesh.refine);
    h.get_by_label("finer region from the scenario: 4x finer, kept by a re-mesh");
    h.get_by_label("Re-mesh").click();
    h.run_ok();
    assert!(boxed(&h), "a re-mesh after: {:?}", h.state().doc.source.mesh);
}

/// The finer-ball tool: the mesh panel's button picks it, a click on the ellipsoid centres the
/// ball on its surface under the pointer (within the mesh's fidelity of the analytic surface,
/// and projecting back onto the clicked pixel) and keeps it on, the ball is drawn there, and
/// the re-mesh grades around that point.
#[test]
fn a_click_centres_the_finer_ball_on_the_surface() {
    if !adapter_available() {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let (mut h, _) = ellipsoid(tmp.path());
    h.get_by_label("finer region (graded lattice)").click();
    h.run_ok();
    h.get_by_label("Place on the surface").click();
    h.run_ok();
    assert_eq!(h.state().tools.tool, Tool::BallCentre);
    let before = h.state().mesh.refine.centre;
    let r = h.state().viewport_rect().expect("viewport drawn");
    let at = r.center() + Vec2::new(30.0, -20.0);
    click(&mut h, at);
    let d = h.state().mesh.refine.clone();
    assert!(d.on && d.centre != before, "{d:?}");
    // The ellipsoid's scenario is in millimetres, like AXES.
    let level = (0..3).map(|k| (d.centre[k] / AXES[k]).powi(2)).sum::<f64>().sqrt();
    let back = screen_of(&h, d.centre.map(|c| c * 1e-3));
    println!("ball centred at {:?} mm (level {level:.4}), {:.3} px from the click", d.centre, (back - at).length());
    assert!((level - 1.0).abs() < 0.03, "centre {:?} off the surface (level {level})", d.centre);
    assert!((back - at).length() < 0.5, "the centre projects to {back:?}, the click was at {at:?}");
    assert!(h.state().dialogs.messages.last().is_some_and(|m| m.starts_with("finer ball at")));
    h.get_by_label("Re-mesh").click();
    h.run_ok();
    h.state_mut().wait_meshing();
    h.run_ok();
    match &h.state().doc.source.mesh {
        fissure::scenario::MeshSource::Surface { refine: Some(r), .. } => assert!(
            matches!(r.select, fissure::scenario::Selector::Sphere { centre, .. } if centre == d.centre),
            "{r:?}"
        ),
        m => panic!("no refine: {m:?}"),
    }
    let report = &h.state().mesh.result.as_ref().expect("a mesh result").report;
    assert!(report.graded.as_ref().is_some_and(|g| g.region_tets > 0), "{report}");
}
