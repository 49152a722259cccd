//! Surfaces that are wrong in the ways scans and exports are: each is either meshed with a
//! warning that names the problem (with its numbers) or refused with a message naming the cause,
//! never meshed silently. The classes: line and point elements, concave polygons, open surfaces,
//! fins, faces that enclose no volume.

mod common;

use common::*;
use fissure::scenario::{MeshResolution, SurfaceRequest};
use fissure_preprocess::check::check;
use fissure_preprocess::import::read_surface;
use fissure_preprocess::progress::NoProgress;
use fissure_preprocess::scenario::{MeshedRequest, mesh_request};

fn meshed(path: &std::path::Path) -> MeshedRequest {
    let req = SurfaceRequest { path: path.to_path_buf(), resolution: MeshResolution::TargetNodes(1500), refine: None };
    let m = mesh_request(&req, &NoProgress).unwrap_or_else(|e| panic!("{e}"));
    for w in &m.warnings {
        println!("{}: warning: {w}", path.display());
    }
    m
}

#[test]
fn a_clean_box_meshes_without_a_warning() {
    let dir = tempfile::tempdir().expect("dir");
    let m = meshed(&write(dir.path(), "box.obj", obj_text().as_bytes()));
    assert_eq!(m.warnings, Vec::<String>::new());
}

#[test]
fn line_and_point_elements_are_left_out_with_a_warning() {
    let dir = tempfile::tempdir().expect("dir");
    let text = obj_text() + "l 1 7\nl 2 3 4\np 5\n";
    let path = write(dir.path(), "lines.obj", text.as_bytes());
    let s = read_surface(&path).expect("reads");
    assert_eq!(s.triangles.len(), 12, "only the faces' triangles");
    let m = meshed(&path);
    assert!(m.warnings.iter().any(|w| w.contains("2 line (l) and 1 point (p) elements left out")), "{:?}", m.warnings);
    let rel = (m.report.volume / BOX_VOLUME - 1.0).abs();
    assert!(rel < 0.02, "the box's volume, not a fraction of it: {rel}");
}

/// A prism over a notched pentagon (0,10) (5,3) (10,10) (10,0) (0,0), 5 high: the notch at
/// (5,3) makes the caps concave. Area 100 - 35 = 65, volume 325.
fn notched_prism_obj() -> String {
    let base = [[0.0, 10.0], [5.0, 3.0], [10.0, 10.0], [10.0, 0.0], [0.0, 0.0]];
    let mut s = String::new();
    for z in [0.0, 5.0] {
        for p in base {
            s += &format!("v {} {} {z}\n", p[0], p[1]);
        }
    }
    // Bottom wound clockwise seen from above (outward is -z), top counter-clockwise.
    s += "f 1 2 3 4 5\nf 10 9 8 7 6\n";
    for i in 0..5 {
        let j = (i + 1) % 5;
        s += &format!("f {} {} {} {}\n", j + 1, i + 1, i + 6, j + 6);
    }
    s
}

#[test]
fn concave_polygons_are_split_inside_themselves() {
    let dir = tempfile::tempdir().expect("dir");
    let path = write(dir.path(), "notched.obj", notched_prism_obj().as_bytes());
    let s = read_surface(&path).expect("reads");
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.self_intersections + r.folded_pairs, 0, "a fan folds the caps over the notch");
    assert!(r.is_clean(), "{r}");
    assert!((s.signed_volume().abs() - 325.0).abs() < 1e-9, "{}", s.signed_volume());
    // The same polygons through PLY.
    let obj = notched_prism_obj();
    let verts: Vec<&str> = obj.lines().filter(|l| l.starts_with("v ")).map(|l| &l[2..]).collect();
    let faces: Vec<String> = obj
        .lines()
        .filter(|l| l.starts_with("f "))
        .map(|l| {
            let ids: Vec<u32> = l[2..].split_whitespace().map(|x| x.parse::<u32>().expect("index") - 1).collect();
            format!("{} {}", ids.len(), ids.iter().map(u32::to_string).collect::<Vec<_>>().join(" "))
        })
        .collect();
    let ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n{}\n{}\n",
        verts.len(),
        faces.len(),
        verts.join("\n"),
        faces.join("\n")
    );
    let s = read_surface(&write(dir.path(), "notched.ply", ply.as_bytes())).expect("reads");
    assert!(check(&s).is_clean(), "{}", check(&s));
}

#[test]
fn a_polygon_that_crosses_itself_is_refused_naming_the_face() {
    let dir = tempfile::tempdir().expect("dir");
    let mut text = String::new();
    for i in 0..5 {
        let a = std::f64::consts::TAU * (2 * i) as f64 / 5.0;
        text += &format!("v {} {} 0\n", a.cos(), a.sin());
    }
    text += "v 0 0 1\nf 1 2 3 4 5\nf 1 2 6\n";
    let err = read_surface(&write(dir.path(), "star.obj", text.as_bytes())).expect_err("refused").to_string();
    assert!(err.contains("star.obj") && err.contains("face 0") && err.contains("crosses itself"), "{err}");
}

#[test]
fn an_open_box_and_a_fin_mesh_with_warnings() {
    let dir = tempfile::tempdir().expect("dir");
    // The box without its top face.
    let open: String = obj_text().lines().filter(|l| *l != "f 5 6 7 8").map(|l| format!("{l}\n")).collect();
    assert_ne!(open, obj_text());
    let m = meshed(&write(dir.path(), "open.obj", open.as_bytes()));
    assert!(
        m.warnings.iter().any(|w| w.contains("the surface is open: 4 boundary edges in 1 holes")),
        "{:?}",
        m.warnings
    );
    // A fin: a triangle hanging off the box's edge 1-2 (vertices 0 and 1).
    let fin = obj_text() + "v 0.25 -1.5 0.25\nf 1 2 9\n";
    let m = meshed(&write(dir.path(), "fin.obj", fin.as_bytes()));
    assert!(
        m.warnings.iter().any(|w| w.contains("not manifold: 1 edges with more than two faces")),
        "{:?}",
        m.warnings
    );
}

#[test]
fn faces_that_enclose_nothing_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("dir");
    // A flat square: a sheet.
    let sheet = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
    let req = |name: &str, text: &str| SurfaceRequest {
        path: write(dir.path(), name, text.as_bytes()),
        resolution: MeshResolution::TargetNodes(500),
        refine: None,
    };
    let err = mesh_request(&req("sheet.obj", sheet), &NoProgress).expect_err("refused").to_string();
    assert!(err.contains("enclose no volume") && err.contains("4 edges are open"), "{err}");
    // A closed box with half its faces flipped so that the volume cancels: each quad of the
    // box, and the same quad again wound the other way.
    let mut both = String::new();
    for p in BOX_VERTICES {
        both += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for q in BOX_QUADS {
        both += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
        both += &format!("f {} {} {} {}\n", q[3] + 1, q[2] + 1, q[1] + 1, q[0] + 1);
    }
    let err = mesh_request(&req("cancel.obj", &both), &NoProgress).expect_err("refused").to_string();
    assert!(err.contains("enclose no volume") && err.contains("flipped faces"), "{err}");
}

#[test]
fn a_surface_of_no_plausible_size_gets_a_warning_with_its_extent() {
    let dir = tempfile::tempdir().expect("dir");
    let scaled = |f: f64| {
        let mut s = String::new();
        for p in BOX_VERTICES {
            s += &format!("v {} {} {}\n", p[0] * f, p[1] * f, p[2] * f);
        }
        for q in BOX_QUADS {
            s += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
        }
        s
    };
    // The box is about 4.2 units across: 10^5 times that, and 10^-4 times.
    for (name, f) in [("huge.obj", 1e5), ("tiny.obj", 1e-4)] {
        let m = meshed(&write(dir.path(), name, scaled(f).as_bytes()));
        assert!(m.text.contains("bounding box"), "{}", m.text);
        assert!(m.warnings.iter().any(|w| w.contains("file units across")), "{name}: {:?}", m.warnings);
    }
    let m = meshed(&write(dir.path(), "mm.obj", scaled(10.0).as_bytes()));
    assert!(!m.warnings.iter().any(|w| w.contains("file units across")), "{:?}", m.warnings);
    // 0.21 across: a brain-sized piece in metres in an OBJ, which records no unit, but not in a
    // FreeSurfer surface, which stores millimetres.
    let m = meshed(&write(dir.path(), "m.obj", scaled(0.05).as_bytes()));
    assert!(!m.warnings.iter().any(|w| w.contains("across")), "{:?}", m.warnings);
    let mut fs = freesurfer_surface();
    let at = fs.windows(2).position(|w| w == b"\n\n").expect("comment end") + 2 + 8;
    for c in fs[at..at + 4 * 3 * BOX_VERTICES.len()].chunks_exact_mut(4) {
        let v = f32::from_be_bytes(c.try_into().expect("4 bytes")) * 0.05;
        c.copy_from_slice(&v.to_be_bytes());
    }
    let m = meshed(&write(dir.path(), "lh.pial", &fs));
    assert!(m.warnings.iter().any(|w| w.contains("mm across, and its format stores millimetres")), "{:?}", m.warnings);
}

/// A UV sphere of radius 10 (32 rings, 64 segments, outward) as OBJ text, without the triangles
/// `drop` picks (by their corners).
fn sphere_obj(drop: impl Fn(&[[f64; 3]; 3]) -> bool) -> String {
    let (r, rings, segments) = (10.0f64, 32usize, 64usize);
    let mut points: Vec<[f64; 3]> = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut p = |i: usize, j: usize| -> usize {
        let key = if i == 0 || i == rings { (i, 0) } else { (i, j % segments) };
        *index.entry(key).or_insert_with(|| {
            let (th, ph) = (
                std::f64::consts::PI * key.0 as f64 / rings as f64,
                std::f64::consts::TAU * key.1 as f64 / segments as f64,
            );
            points.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
            points.len() - 1
        })
    };
    let mut tris = Vec::new();
    for i in 0..rings {
        for j in 0..segments {
            let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            if i > 0 {
                tris.push([a, b, d]);
            }
            if i + 1 < rings {
                tris.push([b, c, d]);
            }
        }
    }
    let mut s: String = points.iter().map(|q| format!("v {} {} {}\n", q[0], q[1], q[2])).collect();
    for t in tris.iter().filter(|t| !drop(&t.map(|v| points[v]))) {
        s += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

#[test]
fn an_open_scan_meshes_as_the_shape_it_nearly_encloses() {
    let dir = tempfile::tempdir().expect("dir");
    let closed = meshed(&write(dir.path(), "sphere.obj", sphere_obj(|_| false).as_bytes()));
    // A hole of radius 5.6 at the bottom (the cap below z = -8.3). Counting crossings below each
    // point, a column through the hole misses the bottom and the whole column reads as outside:
    // the landed code meshed this at 2,608 against 4,129 for the closed sphere (-37%).
    let holey = meshed(&write(dir.path(), "holey.obj", sphere_obj(|t| t.iter().any(|p| p[2] <= -8.5)).as_bytes()));
    let ratio = holey.report.volume / closed.report.volume;
    println!(
        "closed {:.1}, with a hole {:.1} ({:+.2}%)",
        closed.report.volume,
        holey.report.volume,
        100.0 * (ratio - 1.0)
    );
    // The cap itself is 2.0% of the sphere: the mesh may leave out at most a little more.
    assert!((0.96..=1.005).contains(&ratio), "{ratio}");
    let w = holey.warnings.join("\n");
    // 64 chords of the hole's rim: 64 x 2 x 5.556 sin(pi / 64) = 34.9.
    assert!(w.contains("the surface is open: 64 boundary edges in 1 holes, 3.489"), "{w}");
    assert!(w.contains("generalised winding number") && w.contains("with its holes filled"), "{w}");
    // Every tetrahedron still within the stuffing bound.
    assert!(holey.report.min_dihedral_deg >= fissure_preprocess::stuffing::MIN_DIHEDRAL_DEG, "{}", holey.report);
}
