//! Checks and repair on crafted surfaces, and on the real brain and head surfaces in
//! `shared/meshes` (compared with MeshLab's figures in `stats.json`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use fissure_preprocess::Surface;
use fissure_preprocess::check::{Orientation, check, repair, self_intersecting_pairs};
use fissure_preprocess::import::read_surface;

mod common;
use common::*;

// ---------------------------------------------------------------------------------------------
// Checks and repair on crafted surfaces

fn assert_clean_box(s: &Surface, volume: f64) {
    let r = check(s);
    assert!(r.is_clean(), "{r}");
    assert!((r.signed_volume - volume).abs() < 1e-9, "{r}");
}

#[test]
fn a_clean_box_is_clean() {
    let r = check(&unit_box());
    println!("{r}");
    assert!(r.is_clean());
    assert_eq!((r.vertices, r.triangles, r.edges, r.components, r.euler_characteristic), (8, 12, 18, 1, 2));
    assert_eq!(r.orientation, Orientation::Outward);
    let (fixed, log) = repair(&unit_box());
    assert!(log.is_empty(), "{log}");
    assert_eq!(fixed, unit_box());
}

#[test]
fn duplicated_vertex_is_found_and_merged() {
    let mut s = unit_box();
    s.vertices.push([-1.0, 0.0, 0.25 + 1e-12]); // vertex 0, within the tolerance
    for t in s.triangles.iter_mut().take(2) {
        for i in t.iter_mut() {
            if *i == 0 {
                *i = 8;
            }
        }
    }
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.duplicate_vertices, 1);
    assert!(!r.is_closed());
    let (fixed, log) = repair(&s);
    println!("{log}");
    assert_eq!(log.vertices_merged, 1);
    assert_eq!(fixed.vertices.len(), 8);
    assert_clean_box(&fixed, BOX_VOLUME);
}

#[test]
fn flipped_face_is_reported_and_flipped_back() {
    let mut s = unit_box();
    s.triangles[5].swap(0, 1);
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.inconsistent_edges, 3);
    assert!(r.is_closed() && !r.is_consistently_oriented());
    let (fixed, log) = repair(&s);
    assert_eq!(log.triangles_flipped_for_consistency, 1, "{log}");
    assert_clean_box(&fixed, BOX_VOLUME);
}

#[test]
fn inward_box_is_turned_outward() {
    let mut s = unit_box();
    for t in &mut s.triangles {
        t.swap(1, 2);
    }
    let r = check(&s);
    assert_eq!(r.orientation, Orientation::Inward);
    assert!(r.is_consistently_oriented() && !r.is_clean());
    let (fixed, log) = repair(&s);
    assert_eq!(log.components_flipped_outward, 1, "{log}");
    assert_clean_box(&fixed, BOX_VOLUME);
}

#[test]
fn missing_face_is_one_hole_and_repair_closes_it() {
    let mut s = unit_box();
    s.triangles.drain(2..4); // the top quad
    let r = check(&s);
    println!("{r}");
    assert_eq!((r.holes, r.boundary_edges), (1, 4));
    assert!(!r.is_closed());
    let (fixed, log) = repair(&s);
    println!("{log}");
    assert_eq!((log.holes_closed, log.holes_left_open, log.vertices_added, log.triangles_added), (1, 0, 1, 4));
    assert_clean_box(&fixed, BOX_VOLUME);

    // A single missing triangle is closed by one triangle.
    let mut s = unit_box();
    s.triangles.remove(7);
    let (fixed, log) = repair(&s);
    assert_eq!((log.holes_closed, log.triangles_added, log.vertices_added), (1, 1, 0));
    assert_clean_box(&fixed, BOX_VOLUME);
}

#[test]
fn large_holes_are_left_open() {
    // An open tube: two holes of 4 edges each, above a limit of 3.
    let mut s = unit_box();
    s.triangles.drain(0..4);
    let options = fissure_preprocess::check::RepairOptions { max_hole_edges: 3, ..Default::default() };
    let (_, log) = fissure_preprocess::check::repair_with(&s, &options);
    assert_eq!((log.holes_closed, log.holes_left_open), (0, 2));
    assert_eq!(check(&s).holes, 2);
}

#[test]
fn two_disjoint_boxes_are_two_components() {
    let s = union(&unit_box(), &translated(&unit_box(), [10.0, 0.0, 0.0]));
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.components, 2);
    assert_eq!(r.euler_characteristic, 4);
    assert!(r.is_clean());
    assert!((r.signed_volume - 2.0 * BOX_VOLUME).abs() < 1e-9);
}

#[test]
fn fin_on_an_edge_is_a_non_manifold_edge() {
    let mut s = unit_box();
    s.vertices.push([0.25, -1.0, -1.0]);
    s.triangles.push([0, 1, 8]);
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.non_manifold_edges, 1);
    assert_eq!(r.boundary_edges, 2);
    assert!(!r.is_manifold());
}

#[test]
fn boxes_sharing_a_corner_make_a_non_manifold_vertex() {
    let mut b = translated(&unit_box(), [2.5, 2.0, 2.75]); // its vertex 0 is the first box's vertex 6
    b.vertices[0] = BOX_VERTICES[6];
    let s = union(&unit_box(), &b);
    let (merged, log) = repair(&s);
    assert_eq!(log.vertices_merged, 1);
    let r = check(&merged);
    println!("{r}");
    assert_eq!(r.non_manifold_vertices, 1);
    assert_eq!(r.non_manifold_edges, 0);
    assert_eq!(r.components, 1);
    assert!(r.is_closed());
    assert_eq!(r.self_intersections, 0, "touching at a shared vertex is not an intersection");
}

#[test]
fn intersecting_boxes_report_self_intersections() {
    let s = union(&unit_box(), &translated(&unit_box(), [1.0, 1.0, 1.0]));
    let r = check(&s);
    println!("{r}");
    assert!(r.self_intersections > 0);
    assert!(!r.self_intersections_capped);
    assert_eq!(r.components, 2);
    assert!(r.is_closed() && r.is_manifold());
    let found = self_intersecting_pairs(&s, usize::MAX);
    assert!(!found.capped);
    assert_eq!(found.pairs.len(), r.self_intersections);
    assert!(found.folded.is_empty());
    assert!(found.pairs.iter().all(|&(a, b)| (a < 12) != (b < 12)), "only pairs across the two boxes");
    let capped = self_intersecting_pairs(&s, 3);
    assert!(capped.capped && capped.pairs.len() == 3);
}

#[test]
fn folded_neighbours_are_reported() {
    // A fan around vertex 0 in the plane z = 0, then the same with one triangle folded over.
    let vertices = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, -0.5, 0.5]];
    let flat = Surface { vertices, triangles: vec![[0, 1, 2], [0, 2, 3]] };
    assert_eq!(check(&flat).folded_pairs, 0);
    // Sharing the edge 0-2, lying on the same side of it: folded flat.
    let mut folded_flat = flat.clone();
    folded_flat.vertices[4] = [0.8, 0.2, 0.0];
    folded_flat.triangles.push([2, 0, 4]);
    let r = check(&folded_flat);
    assert_eq!((r.folded_pairs, r.self_intersections), (1, 0), "{r}");
    // Sharing only vertex 0, the second triangle passes through the first.
    let crossing = Surface {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.3, -1.0], [0.3, 0.3, 1.0]],
        triangles: vec![[0, 1, 2], [0, 3, 4]],
    };
    let r = check(&crossing);
    assert_eq!((r.folded_pairs, r.self_intersections, r.self_intersecting_triangles), (1, 0, 2), "{r}");
    // Sharing only vertex 0, side by side: no fold.
    let apart = Surface {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.5], [0.0, -1.0, 0.5]],
        triangles: vec![[0, 1, 2], [0, 3, 4]],
    };
    assert_eq!(check(&apart).folded_pairs, 0);
    // Coplanar, sharing vertex 0, one wedge inside the other.
    let nested = Surface {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.1, 0.0], [0.1, 0.5, 0.0]],
        triangles: vec![[0, 1, 2], [0, 3, 4]],
    };
    assert_eq!(check(&nested).folded_pairs, 1);
}

#[test]
fn degenerate_repeated_and_invalid_triangles() {
    let mut s = unit_box();
    s.triangles.push([0, 0, 1]); // repeated index
    s.vertices.push([0.25, 0.0, 0.25]); // on the edge 0-1
    s.triangles.push([0, 1, 8]); // zero area
    s.triangles.push(s.triangles[0]); // repeated
    let copy = s.triangles[1];
    s.triangles.push([copy[0], copy[2], copy[1]]); // repeated, other winding
    s.triangles.push([0, 1, 99]); // out of range
    s.vertices.push([f64::NAN, 0.0, 0.0]);
    s.triangles.push([0, 1, 9]); // non-finite corner
    let r = check(&s);
    println!("{r}");
    assert_eq!(r.invalid_triangles, 2);
    assert_eq!(r.degenerate_triangles, 2);
    assert_eq!(r.repeated_triangles, 2);
    let (fixed, log) = repair(&s);
    println!("{log}");
    assert_eq!(log.invalid_triangles_dropped, 2);
    assert_eq!(log.degenerate_triangles_dropped, 2);
    assert_eq!(log.repeated_triangles_dropped, 2);
    assert_eq!(log.unreferenced_vertices_dropped, 2);
    assert_clean_box(&fixed, BOX_VOLUME);
}

#[test]
fn a_box_far_from_the_origin_is_checked_like_one_near_it() {
    let far = translated(&unit_box(), [1e12, -3e12, 2e12]);
    let r = check(&far);
    println!("{r}");
    assert!(r.is_clean(), "{r}");
    assert!((r.signed_volume - BOX_VOLUME).abs() < 1e-9, "{r}");
    // Flipped, it is turned back.
    let mut inward = far.clone();
    inward.triangles.iter_mut().for_each(|t| t.swap(0, 1));
    let (fixed, log) = repair(&inward);
    assert_eq!(log.components_flipped_outward, 1);
    assert_eq!(canonical(&fixed), canonical(&far));
}

#[test]
fn empty_and_nonsense_surfaces_do_not_panic() {
    for s in [
        Surface::default(),
        Surface { vertices: vec![[0.0; 3]], triangles: vec![[0, 0, 0]] },
        Surface { vertices: vec![], triangles: vec![[0, 1, 2]] },
        Surface { vertices: vec![[f64::INFINITY; 3]; 3], triangles: vec![[0, 1, 2]] },
        Surface { vertices: vec![[1.0; 3]; 3], triangles: vec![[0, 1, 2], [2, 1, 0]] },
    ] {
        let r = check(&s);
        let (fixed, _) = repair(&s);
        let _ = format!("{r}");
        assert!(fixed.triangles.is_empty());
    }
}

// ---------------------------------------------------------------------------------------------
// The real meshes in shared/meshes

const MESHES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/meshes");

/// Figures from `stats.json` (written by the tool that made the meshes) for one file.
fn reference_stats(dir: &Path, file: &str) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("stats.json")).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    json["meshes"].as_array()?.iter().find(|m| m["file"] == file).cloned()
}

#[test]
fn real_meshes_import_and_check() {
    let dir = Path::new(MESHES);
    let Ok(entries) = std::fs::read_dir(dir) else {
        let what = format!("{} is missing (the shared test meshes are not checked out here)", dir.display());
        fissure::skip::missing(fissure::skip::Requirement::SharedData, "real_meshes_import_and_check", &what);
        return;
    };
    if !dir.join("stats.json").exists() {
        let what = format!("{} has no stats.json (the reference figures)", dir.display());
        fissure::skip::missing(fissure::skip::Requirement::SharedData, "real_meshes_import_and_check", &what);
        return;
    }
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
            let name = name.strip_suffix(".gz").unwrap_or(&name);
            [".obj", ".stl", ".ply", ".gii"].iter().any(|ext| name.ends_with(ext))
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no meshes in {}", dir.display());
    for path in &files {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let started = Instant::now();
        let s = read_surface(path).unwrap_or_else(|e| panic!("{e}"));
        let read_s = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let r = check(&s);
        let check_s = started.elapsed().as_secs_f64();
        println!("== {name} (read {read_s:.2} s, check {check_s:.2} s)\n{r}");

        if let Some(reference) = reference_stats(dir, &name) {
            let count = |key: &str| reference[key].as_u64().map(|v| v as usize);
            assert_eq!(Some(r.vertices), count("vertices"), "{name}: vertices");
            assert_eq!(Some(r.triangles), count("triangles"), "{name}: triangles");
            assert_eq!(Some(r.components), count("connected_components"), "{name}: components");
            assert_eq!(Some(r.boundary_edges), count("boundary_edges"), "{name}: boundary edges");
            assert_eq!(Some(r.non_manifold_edges), count("non_manifold_edges"), "{name}: non-manifold edges");
            assert_eq!(Some(r.non_manifold_vertices), count("non_manifold_vertices"), "{name}: non-manifold vertices");
            assert_eq!(reference["euler_characteristic"].as_i64(), Some(r.euler_characteristic), "{name}: Euler");
            if let Some(volume) = reference["volume_mm3"].as_f64() {
                assert!(
                    (r.signed_volume - volume).abs() < 1e-3 * volume,
                    "{name}: volume {} vs {volume}",
                    r.signed_volume
                );
            }
            let meshlab = reference["self_intersecting_faces(exact, all faces tested)"].as_u64();
            println!("  reference (stats.json): {meshlab:?} self-intersecting faces (MeshLab)");
            if !r.self_intersections_capped {
                assert_eq!(Some(r.self_intersecting_triangles as u64), meshlab, "{name}: self-intersecting triangles");
            }
        }

        assert_eq!(r.invalid_triangles, 0, "{name}");
        assert_eq!(r.orientation, Orientation::Outward, "{name}");
        if ["white", "inner_skull", "mni152", "head"].iter().any(|k| name.contains(k)) {
            assert!(r.is_closed(), "{name}: expected closed");
            assert_eq!(r.non_manifold_edges, 0, "{name}");
            assert!(r.is_consistently_oriented(), "{name}");
        }
        if name.contains("pial") {
            assert!(r.self_intersections > 0, "{name}: pial surfaces touch themselves");
        }

        // Nothing that repair handles is wrong with these files, so it must change nothing.
        let started = Instant::now();
        let (fixed, log) = repair(&s);
        println!("  {log} ({:.2} s)", started.elapsed().as_secs_f64());
        assert!(log.is_empty(), "{name}: {log}");
        assert_eq!(fixed, s, "{name}");
    }
}

#[test]
fn real_head_with_holes_punched_is_repaired() {
    let path = Path::new(MESHES).join("fsaverage_head.obj");
    if !path.exists() {
        let what = format!("{} is missing", path.display());
        fissure::skip::missing(
            fissure::skip::Requirement::SharedData,
            "real_head_with_holes_punched_is_repaired",
            &what,
        );
        return;
    }
    let original = read_surface(&path).expect("read");
    // Remove the fans around three far-apart vertices of valence 5 to 8: three holes.
    let mut valence = vec![0usize; original.vertices.len()];
    for t in &original.triangles {
        for &i in t {
            valence[i as usize] += 1;
        }
    }
    let picks: Vec<u32> = (0..original.vertices.len() as u32)
        .filter(|&v| (5..=8).contains(&valence[v as usize]))
        .step_by(500)
        .take(3)
        .collect();
    assert_eq!(picks.len(), 3);
    let mut holed = original.clone();
    holed.triangles.retain(|t| !t.iter().any(|v| picks.contains(v)));
    // And write it as binary STL: a triangle soup whose corners must be merged again.
    let dir = tempfile::tempdir().expect("temp dir");
    let stl = write(dir.path(), "head_holes.stl", &stl_binary(&holed.triangles, &holed.vertices));
    let soup = read_surface(&stl).expect("read STL");
    let r = check(&soup);
    println!("{r}");
    assert_eq!(r.holes, 3);
    assert_eq!(r.vertices, original.vertices.len() - 3);
    let (fixed, log) = repair(&soup);
    println!("{log}");
    assert_eq!((log.holes_closed, log.holes_left_open), (3, 0));
    let r = check(&fixed);
    println!("{r}");
    assert!(r.is_closed() && r.is_manifold() && r.is_consistently_oriented(), "{r}");
    assert_eq!(r.orientation, Orientation::Outward);
    let volume = original.signed_volume();
    assert!((r.signed_volume - volume).abs() < 1e-3 * volume, "{} vs {volume}", r.signed_volume);
}

/// `s` as GIfTI with zlib-compressed base64 arrays (FLOAT64 coordinates, as the files that
/// FreeSurfer tools write carry more than f32 when they are converted).
fn gifti_of(s: &Surface) -> String {
    let coords: Vec<u8> = s.vertices.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    let faces: Vec<u8> = s.triangles.iter().flatten().flat_map(|&i| (i as i32).to_le_bytes()).collect();
    let array = |intent: &str, ty: &str, rows: usize, bytes: &[u8]| {
        format!(
            "<DataArray Intent=\"{intent}\" DataType=\"{ty}\" ArrayIndexingOrder=\"RowMajorOrder\" Dimensionality=\"2\" \
             Dim0=\"{rows}\" Dim1=\"3\" Encoding=\"GZipBase64Binary\" Endian=\"LittleEndian\" ExternalFileName=\"\" \
             ExternalFileOffset=\"\">\n<MetaData/>\n<Data>{}</Data>\n</DataArray>\n",
            gifti_data(bytes, Encoding::GzipBase64)
        )
    };
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<GIFTI Version=\"1.0\" NumberOfDataArrays=\"2\">\n{}{}</GIFTI>\n",
        array("NIFTI_INTENT_POINTSET", "NIFTI_TYPE_FLOAT64", s.vertices.len(), &coords),
        array("NIFTI_INTENT_TRIANGLE", "NIFTI_TYPE_INT32", s.triangles.len(), &faces)
    )
}

/// `s` as binary little-endian PLY with double coordinates.
fn ply_of(s: &Surface) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty double x\nproperty double y\n\
         property double z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        s.vertices.len(),
        s.triangles.len()
    )
    .into_bytes();
    b.extend(s.vertices.iter().flatten().flat_map(|c| c.to_le_bytes()));
    for t in &s.triangles {
        b.push(3);
        b.extend(t.iter().flat_map(|&i| (i as i32).to_le_bytes()));
    }
    b
}

#[test]
fn real_pial_round_trips_through_gifti_and_ply() {
    let path = Path::new(MESHES).join("S1_lh_pial_full.obj.gz");
    if !path.exists() {
        let what = format!("{} is missing", path.display());
        fissure::skip::missing(
            fissure::skip::Requirement::SharedData,
            "real_pial_round_trips_through_gifti_and_ply",
            &what,
        );
        return;
    }
    let s = read_surface(&path).expect("read");
    let dir = tempfile::tempdir().expect("temp dir");
    for (name, bytes) in [("pial.gii", gifti_of(&s).into_bytes()), ("pial.ply", ply_of(&s))] {
        let file = write(dir.path(), name, &bytes);
        let started = Instant::now();
        let back = read_surface(&file).expect("read back");
        println!("{name}: {} bytes, read in {:.2} s", bytes.len(), started.elapsed().as_secs_f64());
        assert_eq!(back, s, "{name}");
    }
}
