//! Import of every supported surface and volume format, and bad input: errors that name the
//! file, the line and the element, never panics.

use fissure_preprocess::check::check;
use fissure_preprocess::import::{ImportError, read_surface, read_volume};

mod common;
use common::*;

// ---------------------------------------------------------------------------------------------
// Import

#[test]
fn every_surface_format_imports_to_the_same_box() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let expected = canonical(&unit_box());
    let files = vec![
        write(d, "box.obj", obj_text().as_bytes()),
        write(d, "box.obj.gz", &gzip(obj_text().as_bytes())),
        write(d, "box_binary.stl", &stl_binary(&box_triangles(), &BOX_VERTICES)),
        write(d, "box_ascii.STL", stl_ascii().as_bytes()),
        write(d, "box_ascii.ply", ply_ascii().as_bytes()),
        write(d, "box_binary.ply", &ply_binary(None)),
        write(d, "box_binary.ply.gz", &gzip(&ply_binary(None))),
        write(d, "box_ascii.gii", gifti(Encoding::Ascii, false, "LittleEndian", None).as_bytes()),
        write(d, "box_ascii_columns.gii", gifti(Encoding::Ascii, true, "LittleEndian", None).as_bytes()),
        write(d, "box_base64.gii", gifti(Encoding::Base64, false, "LittleEndian", None).as_bytes()),
        write(d, "box_base64_columns.gii", gifti(Encoding::Base64, true, "LittleEndian", None).as_bytes()),
        write(d, "box_gzip.gii", gifti(Encoding::GzipBase64, false, "LittleEndian", None).as_bytes()),
        // In ASCII, the byte order does not matter.
        write(d, "box_ascii_big.gii", gifti(Encoding::Ascii, false, "BigEndian", None).as_bytes()),
        // Big-endian binary arrays are valid GIfTI: byte-swapped on reading.
        write(d, "box_base64_big.gii", gifti(Encoding::Base64, false, "BigEndian", None).as_bytes()),
        write(d, "box_gzip_big_columns.gii", gifti(Encoding::GzipBase64, true, "BigEndian", None).as_bytes()),
        // FreeSurfer's binary surfaces: by their names, and by the magic number under any other.
        write(d, "lh.pial", &freesurfer_surface()),
        write(d, "rh.white.gz", &gzip(&freesurfer_surface())),
        write(d, "box.fs-surface", &freesurfer_surface()),
        // Old Mac line ends (CR alone): read as line ends, with a note.
        write(d, "box_cr.obj", obj_text().replace('\n', "\r").as_bytes()),
        write(d, "box_cr.stl", stl_ascii().replace('\n', "\r").as_bytes()),
    ];
    for path in &files {
        let s = read_surface(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(s.vertices.len(), 8, "{}: vertices", path.display());
        assert_eq!(s.triangles.len(), 12, "{}: triangles", path.display());
        assert_eq!(canonical(&s), expected, "{}: not the same box", path.display());
        assert!((s.signed_volume() - BOX_VOLUME).abs() < 1e-12, "{}: volume", path.display());
    }
    // Formats that keep the file's vertex order give exactly the box.
    for name in ["box_binary.ply", "box_ascii.gii", "box_base64_columns.gii", "box_gzip.gii", "lh.pial"] {
        assert_eq!(read_surface(&d.join(name)).expect("read"), unit_box(), "{name}");
    }
}

#[test]
fn stl_corners_are_merged_into_an_indexed_mesh() {
    let dir = tempfile::tempdir().expect("temp dir");
    let s = read_surface(&write(dir.path(), "b.stl", &stl_binary(&box_triangles(), &BOX_VERTICES))).expect("read");
    let report = check(&s);
    assert_eq!(report.duplicate_vertices, 0);
    assert!(report.is_clean(), "{report}");
}

#[test]
fn tetgen_and_gmsh_import_to_the_same_tetrahedra() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let expected = (BOX_VERTICES.to_vec(), BOX_TETS.to_vec());
    let (node1, ele1) = tetgen(1);
    let (node0, ele0) = tetgen(0);
    let node_one = write(d, "one.node", node1.as_bytes());
    write(d, "one.ele", ele1.as_bytes());
    write(d, "zero.node", node0.as_bytes());
    let ele_zero = write(d, "zero.ele", ele0.as_bytes());
    write(d, "zipped.node.gz", &gzip(node1.as_bytes()));
    let ele_zipped = write(d, "zipped.ele", ele1.as_bytes());
    let msh22 = write(d, "box22.msh", gmsh22().as_bytes());
    let msh41 = write(d, "box41.msh", gmsh41().as_bytes());
    for path in [node_one, ele_zero, ele_zipped, msh22, msh41] {
        let m = read_volume(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!((m.nodes, m.tets), expected, "{}", path.display());
        // Regions: the TetGen attribute (7), the 2.2 file's physical group (1), the 4.1 file's
        // volume entity (1: it has no physical groups).
        let regions = m.regions.unwrap_or_else(|| panic!("{}: no regions", path.display()));
        let want = if path.extension().is_some_and(|e| e == "msh") { 1 } else { 7 };
        assert_eq!(regions.ids, vec![want; BOX_TETS.len()], "{}: {}", path.display(), regions.source);
    }
}

// ---------------------------------------------------------------------------------------------
// Bad input: errors, never panics

#[test]
fn bad_input_gives_errors_not_panics() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let obj = obj_text();
    let stl = stl_binary(&box_triangles(), &BOX_VERTICES);
    let mut stl_huge = stl[..84 + 50 * 3].to_vec();
    stl_huge[80..84].copy_from_slice(&1_000_000_000u32.to_le_bytes());
    let (node, ele) = tetgen(1);
    let gii_b64 = gifti(Encoding::Base64, false, "LittleEndian", None);
    type Check = fn(&ImportError) -> bool;
    let any: Check = |_| true;
    let non_finite: Check = |e| matches!(e, ImportError::NonFinite { .. }) && e.to_string().contains("vertex");
    let out_of_range: Check = |e| matches!(e, ImportError::IndexOutOfRange { .. });
    let too_large: Check = |e| matches!(e, ImportError::CountTooLarge { .. } | ImportError::Truncated { .. });
    let truncated: Check = |e| matches!(e, ImportError::Truncated { .. });
    let unsupported: Check = |e| matches!(e, ImportError::Unsupported { .. });
    let leftover: Check = |e| {
        matches!(e, ImportError::Syntax { .. }) && e.to_string().contains("the 4 node tags of a type-4 tetrahedron")
    };
    let empty: Check =
        |e| matches!(e, ImportError::Empty { .. } | ImportError::Syntax { .. } | ImportError::Invalid { .. });

    let surfaces: Vec<(&str, Vec<u8>, Check)> = vec![
        ("empty.obj", vec![], empty),
        ("empty.stl", vec![], truncated),
        ("empty.ply", vec![], empty),
        ("empty.gii", vec![], empty),
        ("comments_only.obj", b"# nothing\n\n".to_vec(), empty),
        ("nan.obj", obj.replacen("v -1 0 0.25", "v -1 NaN 0.25", 1).into_bytes(), non_finite),
        ("inf.obj", obj.replacen("v 1.5 2 3", "v 1.5 inf 3", 1).into_bytes(), non_finite),
        ("nan_ascii.stl", stl_ascii().replacen("vertex -1e0 0 0.25", "vertex nan 0 0.25", 1).into_bytes(), non_finite),
        ("nan.ply", ply_ascii().replacen("1.5 2 3 255", "1.5 nan 3 255", 1).into_bytes(), non_finite),
        (
            "nan.gii",
            gifti(Encoding::Ascii, false, "LittleEndian", None).replacen("-1 2 3", "-1 NaN 3", 1).into_bytes(),
            non_finite,
        ),
        ("index.obj", obj.replacen("f 1 4 3 2", "f 1 4 3 9", 1).into_bytes(), out_of_range),
        // A face of two corners (tobj dropped it without a word), an index part that is not a
        // number, a vertex line with a word after its numbers: each named by its line.
        ("two_corners.obj", obj.replacen("f 1 4 3 2", "f 1 4", 1).into_bytes(), |e| {
            e.to_string().contains("2 corners; expected at least 3") && e.to_string().contains("(line ")
        }),
        ("slash.obj", obj.replacen("f 1 4 3 2", "f 1/a/b 4 3 2", 1).into_bytes(), |e| {
            matches!(e, ImportError::Syntax { .. }) && e.to_string().contains("\"1/a/b\"")
        }),
        ("vertex_word.obj", obj.replacen("v 1.5 2 3", "v 1.5 2 3 abc", 1).into_bytes(), |e| {
            matches!(e, ImportError::Syntax { .. }) && e.to_string().contains("\"abc\"")
        }),
        ("index_zero.obj", obj.replacen("f 1 4 3 2", "f 0 4 3 2", 1).into_bytes(), out_of_range),
        ("index.ply", ply_ascii().replacen("4 0 3 2 1", "4 0 3 2 8", 1).into_bytes(), out_of_range),
        (
            "index.gii",
            gifti(Encoding::Ascii, false, "LittleEndian", Some(7)).replacen("-1 2 3\n", "", 1).into_bytes(),
            out_of_range,
        ),
        ("truncated.stl", stl[..84 + 50 * 5 + 17].to_vec(), truncated),
        ("short_header.stl", b"\x00\x01binary header".to_vec(), truncated),
        ("huge.stl", stl_huge, too_large),
        ("huge.ply", ply_binary(Some(1_000_000_000)), too_large),
        ("truncated_vertices.ply", ply_binary(None)[..400].to_vec(), too_large),
        ("truncated_faces.ply", ply_binary(None)[..ply_header_len() + 300].to_vec(), truncated),
        ("huge.gii", gii_b64.replacen("Dim0=\"8\"", "Dim0=\"1000000000\"", 1).into_bytes(), too_large),
        ("middle_endian.gii", gifti(Encoding::Base64, false, "MiddleEndian", None).into_bytes(), any),
        (
            "lh.white",
            {
                let mut b = freesurfer_surface();
                b[2] = 0xFF; // the quadrangle format
                b
            },
            unsupported,
        ),
        ("rh.pial", b"not a surface at all".to_vec(), any),
        (
            "rh.orig",
            {
                // No vertices, the faces still announced.
                let b = freesurfer_surface();
                let at = b.windows(2).position(|w| w == b"\n\n").expect("comment end") + 2;
                [&b[..at], &0i32.to_be_bytes(), &b[at + 4..at + 8]].concat()
            },
            |e| matches!(e, ImportError::Empty { what: "vertices", .. }),
        ),
        ("lh.orig", freesurfer_surface()[..60].to_vec(), too_large),
        (
            "lh.smoothwm",
            {
                let mut b = freesurfer_surface();
                let n = b.len();
                // The last face's last index: 8 (one past the last vertex).
                b[n - 44 - 4..n - 44].copy_from_slice(&8i32.to_be_bytes());
                b
            },
            out_of_range,
        ),
        (
            "lh.inflated",
            {
                let mut b = freesurfer_surface();
                let at = b.windows(2).position(|w| w == b"\n\n").expect("comment end") + 2;
                b[at..at + 4].copy_from_slice(&1_000_000_000i32.to_be_bytes());
                b
            },
            too_large,
        ),
        ("external.gii", gii_b64.replace("Base64Binary", "ExternalFileBinary").into_bytes(), unsupported),
        ("bad_base64.gii", gii_b64.replacen("<Data>", "<Data>!!", 1).into_bytes(), any),
        ("not_xml.gii", b"<GIFTI><DataArray>".to_vec(), any),
        ("not_gzip.obj.gz", obj.clone().into_bytes(), any),
        ("garbage.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n2\n".to_vec(), any),
        ("garbage.stl", b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 1 2\n".to_vec(), any),
        ("binary.obj", stl.clone(), any),
        ("unknown.xyz", obj.clone().into_bytes(), |e| matches!(e, ImportError::UnknownFormat { .. })),
    ];
    type VolumeCase<'a> = (&'a str, Vec<u8>, Option<(&'a str, Vec<u8>)>, Check);
    let volumes: Vec<VolumeCase> = vec![
        ("empty.node", vec![], Some(("empty.ele", vec![])), empty),
        ("empty.msh", vec![], None, empty),
        (
            "nan.node",
            node.replacen("1 -1 0 0.25", "1 -1 nan 0.25", 1).into_bytes(),
            Some(("nan.ele", ele.clone().into_bytes())),
            |e| matches!(e, ImportError::NonFinite { .. }),
        ),
        (
            "index.node",
            node.clone().into_bytes(),
            Some(("index.ele", ele.replacen("1 1 2 4 5", "1 1 2 4 9", 1).into_bytes())),
            out_of_range,
        ),
        (
            "huge.node",
            node.replacen("8 3 1 1", "1000000000 3 1 1", 1).into_bytes(),
            Some(("huge.ele", ele.clone().into_bytes())),
            too_large,
        ),
        ("lonely.node", node.clone().into_bytes(), None, |e| matches!(e, ImportError::Io { .. })),
        // Point numbers from i64::MAX: the next one would wrap (a panic in a debug build).
        (
            "wrap.node",
            "2 3 0 0\n9223372036854775807 0 0 0\n-9223372036854775808 1 0 0\n".as_bytes().to_vec(),
            Some(("wrap.ele", b"1 4 0\n1 1 2 3 4\n".to_vec())),
            |e| matches!(e, ImportError::Syntax { .. }) && e.to_string().contains("point number 9223372036854775808"),
        ),
        // A 10-node tetrahedron's edge nodes are points of the file too.
        (
            "edge.node",
            node.clone().into_bytes(),
            Some(("edge.ele", b"1 10 0\n1 1 2 4 5 2 3 4 5 6 99\n".to_vec())),
            out_of_range,
        ),
        (
            "missing_tag.msh",
            gmsh22().replacen("3 4 2 1 1 10 20 40 50", "3 4 2 1 1 10 20 40 55", 1).into_bytes(),
            None,
            out_of_range,
        ),
        // A tag count one short: the last node tag is left over (read as it was, every corner
        // would have shifted by one).
        (
            "ntags.msh",
            gmsh22().replacen("3 4 2 1 1 10 20 40 50", "3 4 1 1 1 10 20 40 50", 1).into_bytes(),
            None,
            leftover,
        ),
        ("extra41.msh", gmsh41().replacen("\n2 10 20 40 50\n", "\n2 10 20 40 50 60\n", 1).into_bytes(), None, leftover),
        ("huge.msh", gmsh22().replacen("$Nodes\n8\n", "$Nodes\n1000000000\n", 1).into_bytes(), None, too_large),
        ("huge41.msh", gmsh41().replacen("$Nodes\n2 8", "$Nodes\n2 1000000000", 1).into_bytes(), None, too_large),
        ("inf.msh", gmsh41().replacen("\n-1 0 0.25\n", "\n-1 inf 0.25\n", 1).into_bytes(), None, |e| {
            matches!(e, ImportError::NonFinite { .. })
        }),
        ("binary.msh", gmsh22().replacen("2.2 0 8", "2.2 1 8", 1).into_bytes(), None, unsupported),
        // As Gmsh writes one: its binary check number (the int 1) before $EndMeshFormat.
        (
            "binary41.msh",
            [&b"$MeshFormat\n4.1 1 8\n"[..], &1i32.to_le_bytes(), b"\n$EndMeshFormat\n$Nodes\n"].concat(),
            None,
            unsupported,
        ),
        ("v40.msh", gmsh41().replacen("4.1 0 8", "4 0 8", 1).into_bytes(), None, unsupported),
        ("cut.msh", gmsh22().as_bytes()[..200].to_vec(), None, any),
    ];

    let mut failures = Vec::new();
    for (name, bytes, ok) in &surfaces {
        let path = write(d, name, bytes);
        match std::panic::catch_unwind(|| read_surface(&path)) {
            Err(_) => failures.push(format!("{name}: panicked")),
            Ok(Ok(_)) => failures.push(format!("{name}: read without an error")),
            Ok(Err(e)) => {
                println!("{name}: {e}");
                if !ok(&e) {
                    failures.push(format!("{name}: unexpected error {e:?}"));
                }
                assert!(e.to_string().contains(name), "{name}: the message does not name the file: {e}");
            }
        }
    }
    for (name, bytes, sibling, ok) in &volumes {
        let path = write(d, name, bytes);
        if let Some((sibling_name, sibling_bytes)) = sibling {
            write(d, sibling_name, sibling_bytes);
        }
        match std::panic::catch_unwind(|| read_volume(&path)) {
            Err(_) => failures.push(format!("{name}: panicked")),
            Ok(Ok(_)) => failures.push(format!("{name}: read without an error")),
            Ok(Err(e)) => {
                println!("{name}: {e}");
                if !ok(&e) {
                    failures.push(format!("{name}: unexpected error {e:?}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn errors_name_the_line_and_the_element() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let obj = obj_text();
    let e = read_surface(&write(d, "nan.obj", obj.replacen("v 1.5 2 3", "v 1.5 nan 3", 1).as_bytes()))
        .expect_err("bad input");
    let message = e.to_string();
    assert!(message.contains("vertex 6") && message.contains("line 9"), "{message}");
    let e = read_surface(&write(d, "index.obj", obj.replacen("f 3 4 8 7", "f 3 4 8 70", 1).as_bytes()))
        .expect_err("bad input");
    let message = e.to_string();
    assert!(message.contains("face 3") && message.contains("line 14") && message.contains("70"), "{message}");
    let e = read_surface(&write(d, "index.ply", ply_ascii().replacen("4 2 3 7 6", "4 2 3 7 60", 1).as_bytes()))
        .expect_err("bad input");
    let message = e.to_string();
    assert!(message.contains("face 3") && message.contains("line 23"), "{message}");
    let e = read_surface(&write(d, "words.stl", stl_ascii().replacen("outer loop", "outer space", 1).as_bytes()))
        .expect_err("bad input");
    assert!(matches!(e, ImportError::Syntax { line: 3, .. }), "{e}");
}

/// A UTF-8 byte-order mark before a text file (an editor on Windows writes one) is skipped: the
/// first vertex is kept (before, OBJ lost it and PLY refused the header), in every text format.
#[test]
fn a_byte_order_mark_before_a_text_file_is_skipped() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let expected = canonical(&unit_box());
    let bom = |text: &str| [&[0xEF, 0xBB, 0xBF][..], text.as_bytes()].concat();
    for (name, text) in [
        ("box.obj", obj_text()),
        ("box.stl", stl_ascii()),
        ("box.ply", ply_ascii()),
        ("box.gii", gifti(Encoding::Ascii, false, "LittleEndian", None)),
    ] {
        let path = write(d, name, &bom(&text));
        let s = read_surface(&path).unwrap_or_else(|e| panic!("{name} with a byte-order mark: {e}"));
        assert_eq!((s.vertices.len(), s.triangles.len()), (8, 12), "{name}");
        assert_eq!(canonical(&s), expected, "{name}: not the same box");
    }
}

/// A path that is not a regular file (a named pipe, a device behind a symlink) is refused at
/// once, naming it: reading one would block for a writer or never end (before, `/dev/zero`
/// read until memory ran out and a pipe hung).
#[cfg(unix)]
#[test]
fn a_path_that_is_not_a_regular_file_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let link = dir.path().join("zero.obj");
    std::os::unix::fs::symlink("/dev/zero", &link).expect("symlink");
    let fifo = dir.path().join("pipe.stl");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo").success();
    assert!(made, "mkfifo");
    for path in [&link, &fifo] {
        let err = read_surface(path).expect_err("not a regular file");
        let msg = err.to_string();
        assert!(msg.contains(&path.display().to_string()) && msg.contains("not a regular file"), "{msg}");
    }
    let err = read_volume(&dir.path().join("pipe.msh")).expect_err("missing");
    assert!(!err.to_string().is_empty());
}

/// An OBJ whose faces are in several groups (`g`) is one surface: the vertices the groups share
/// stay shared (before, each group got its own copies and the box read as 6 open pieces).
#[test]
fn obj_groups_share_their_vertices() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut text = String::from("# a box in two groups\n");
    for p in BOX_VERTICES {
        text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for (k, q) in BOX_QUADS.iter().enumerate() {
        if k % 3 == 0 {
            text += &format!("g side{k}\n");
        }
        text += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
    }
    let s = read_surface(&write(dir.path(), "groups.obj", text.as_bytes())).expect("read");
    assert_eq!((s.vertices.len(), s.triangles.len()), (8, 12));
    assert_eq!(canonical(&s), canonical(&unit_box()));
    let report = check(&s);
    assert!(report.is_clean(), "{report}");
}

/// Bytes that are not UTF-8 in a name (an ASCII STL's `solid` name in Latin-1, as older
/// exporters write it) do not refuse the file (before: "expected text, found bytes that are
/// not UTF-8"); elsewhere they still do, naming the line.
#[test]
fn a_latin1_name_does_not_refuse_an_ascii_stl() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = stl_ascii();
    let (first, rest) = text.split_once('\n').expect("lines");
    assert!(first.starts_with("solid"), "{first}");
    let named = [&b"solid caf\xe9\n"[..], rest.as_bytes()].concat();
    let s = read_surface(&write(dir.path(), "latin.stl", &named)).expect("a Latin-1 name");
    assert_eq!(canonical(&s), canonical(&unit_box()));
    let mut bad = text.into_bytes();
    let at = bad.windows(6).position(|w| w == b"vertex").expect("a vertex line") + 7;
    bad.insert(at, 0xE9);
    let err = read_surface(&write(dir.path(), "bad.stl", &bad)).expect_err("a number in Latin-1");
    assert!(err.to_string().contains("not UTF-8"), "{err}");
}

#[test]
fn gifti_applies_its_transform_and_says_so() {
    let dir = tempfile::tempdir().expect("temp dir");
    let identity = "<MatrixData>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</MatrixData>";
    // Surface RAS to scanner RAS: a shift and a swap of y and z (as an oblique scanner frame).
    let shifted = "<MatrixData>1 0 0 10 0 0 1 -20 0 1 0 5 0 0 0 1</MatrixData>";
    let text = gifti(Encoding::GzipBase64, false, "BigEndian", None)
        .replace(identity, shifted)
        .replacen("NIFTI_XFORM_UNKNOWN", "NIFTI_XFORM_UNKNOWN_SURFACE_RAS", 1)
        .replacen("NIFTI_XFORM_UNKNOWN]", "NIFTI_XFORM_SCANNER_ANAT]", 1);
    let path = write(dir.path(), "moved.gii", text.as_bytes());
    let (s, notes) = fissure_preprocess::import::read_surface_noting(&path).expect("read");
    for (p, q) in s.vertices.iter().zip(&BOX_VERTICES) {
        assert_eq!(*p, [q[0] + 10.0, q[2] - 20.0, q[1] + 5.0]);
    }
    assert!(
        notes
            .iter()
            .any(|n| n.contains("(from NIFTI_XFORM_UNKNOWN_SURFACE_RAS to NIFTI_XFORM_SCANNER_ANAT) was applied")),
        "{notes:?}"
    );
    // The swap of y and z mirrors space: the triangles are wound the other way with it, so the
    // box still encloses its volume with outward faces (it came out inside out).
    assert!((s.signed_volume() - BOX_VOLUME).abs() < 1e-9, "{}", s.signed_volume());
    assert!(notes.iter().any(|n| n.contains("moved.gii: the transform mirrors space")), "{notes:?}");
    let turned = "<MatrixData>0 -1 0 10 1 0 0 -20 0 0 1 5 0 0 0 1</MatrixData>";
    let path = write(
        dir.path(),
        "turned.gii",
        gifti(Encoding::Ascii, false, "LittleEndian", None).replace(identity, turned).as_bytes(),
    );
    let (s, notes) = fissure_preprocess::import::read_surface_noting(&path).expect("read");
    assert!((s.signed_volume() - BOX_VOLUME).abs() < 1e-9, "a rotation keeps the winding: {}", s.signed_volume());
    assert!(!notes.iter().any(|n| n.contains("mirrors")), "{notes:?}");
    // The identity: nothing applied, nothing said.
    let path = write(dir.path(), "plain.gii", gifti(Encoding::Ascii, false, "LittleEndian", None).as_bytes());
    let (s, notes) = fissure_preprocess::import::read_surface_noting(&path).expect("read");
    assert_eq!(s.vertices, BOX_VERTICES.to_vec());
    assert!(notes.is_empty(), "{notes:?}");
    // Not an affine 4 x 4: refused, naming the array.
    for (name, bad, want) in [
        ("short.gii", "<MatrixData>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0</MatrixData>", "15 values in <MatrixData>"),
        ("projective.gii", "<MatrixData>1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1</MatrixData>", "expected 0 0 0 1"),
        ("flat.gii", "<MatrixData>1 0 1 0 0 1 1 0 1 1 2 0 0 0 0 1</MatrixData>", "is singular (determinant 0"),
        ("zero.gii", "<MatrixData>1 0 0 0 0 0 0 0 0 0 1 0 0 0 0 1</MatrixData>", "maps axis 1 to zero length"),
    ] {
        let path = write(
            dir.path(),
            name,
            gifti(Encoding::Ascii, false, "LittleEndian", None).replace(identity, bad).as_bytes(),
        );
        let err = read_surface(&path).expect_err(name).to_string();
        assert!(err.contains(name) && err.contains("DataArray 0") && err.contains(want), "{err}");
    }
}

#[test]
fn every_format_says_what_frame_and_unit_it_assumes() {
    use fissure_preprocess::import::assumed_frame;
    for name in ["a.obj", "a.stl.gz", "a.ply", "a.gii", "lh.pial", "a.node", "a.ele", "a.msh", "a.vtu", "lh.something"]
    {
        let s = assumed_frame(std::path::Path::new(name));
        assert!(s.contains("axes") || s.contains("RAS"), "{name}: {s}");
    }
    assert!(assumed_frame(std::path::Path::new("rh.white")).contains("FreeSurfer: scanner RAS"));
}

#[test]
fn freesurfer_surfaces_move_to_scanner_ras_by_their_volume_geometry() {
    let dir = tempfile::tempdir().expect("temp dir");
    // The full tag mris_convert writes, with a centre.
    let mut b = freesurfer_surface();
    b.extend_from_slice(
        b"filename = ../mri/filled-pretess255.mgz\nvolume = 256 256 256\nvoxelsize = 1.0 1.0 1.0\nxras = -1 0 0\nyras = 0 0 -1\nzras = 0 1 0\ncras = 1.5 -2.0 3.25\n",
    );
    let (s, notes) = fissure_preprocess::import::read_surface_noting(&write(dir.path(), "lh.white", &b)).expect("read");
    for (p, q) in s.vertices.iter().zip(&BOX_VERTICES) {
        assert_eq!(*p, [q[0] + 1.5, q[1] - 2.0, q[2] + 3.25]);
    }
    assert!(
        notes.iter().any(|n| n.contains("c_ras [1.5, -2.0, 3.25] was added: coordinates are scanner RAS")),
        "{notes:?}"
    );
    // The short form of the tag (20 alone), marked invalid: nothing added, and it says so.
    let mut short = freesurfer_surface();
    let cut = short.len() - b"valid = 1  # volume info valid\n".len() - 12;
    short.truncate(cut);
    short.extend_from_slice(&[0, 0, 0, 20]);
    short.extend_from_slice(b"valid = 0\ncras = 9 9 9\n");
    let (s, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "rh.pial", &short)).expect("read");
    assert_eq!(s.vertices, BOX_VERTICES.to_vec());
    assert!(notes.iter().any(|n| n.contains("no volume geometry") && n.contains("surface RAS")), "{notes:?}");
}

/// Bytes after the triangles a binary STL's header announces are left out and said: a count
/// written short leaves triangles unread (they were dropped without a word); two triangle
/// records more are named as such.
#[test]
fn a_binary_stl_with_bytes_past_its_count_says_so() {
    let dir = tempfile::tempdir().expect("temp dir");
    let stl = stl_binary(&box_triangles(), &BOX_VERTICES);
    for (extra, want) in [
        (7usize, "7 bytes after the 12 triangles"),
        (
            100,
            "100 bytes after the 12 triangles the binary STL header announces were left out: 2 more triangle records?",
        ),
    ] {
        let mut bytes = stl.clone();
        bytes.extend(std::iter::repeat_n(1u8, extra));
        let path = write(dir.path(), "extra.stl", &bytes);
        let (s, notes) = fissure_preprocess::import::read_surface_noting(&path).expect("read");
        assert_eq!(s.triangles.len(), 12);
        assert!(notes.iter().any(|n| n.contains("extra.stl") && n.contains(want)), "{notes:?}");
    }
    let (_, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "exact.stl", &stl)).expect("read");
    assert!(!notes.iter().any(|n| n.contains("left out")), "{notes:?}");
}

/// A PLY header that does not describe its body has no one reading: refused, naming the line.
#[test]
fn ply_headers_with_two_readings_are_refused_naming_the_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases: Vec<(&str, String, &str)> = vec![
        // Two `x` properties: which is the coordinate?
        (
            "two_x.ply",
            ply_ascii().replacen("property float y\n", "property float x\n", 1),
            "line 6: expected one \"x\" property of element \"vertex\" (the first is on line 5), found \"x\" as well",
        ),
        // Two face lists: which are the faces?
        (
            "two_lists.ply",
            ply_ascii().replacen("end_header", "property list uchar int vertex_index\nend_header", 1),
            "expected one \"vertex_indices\" property of element \"face\" (the first is on line 10), found \"vertex_index\" as well",
        ),
        // A second vertex element would replace the first's positions.
        (
            "two_vertex.ply",
            ply_ascii().replacen("element face 6\n", "element vertex 0\nelement face 6\n", 1),
            "expected one \"vertex\" element (the first is on line 4), found a second \"element vertex\"",
        ),
        // 300 corners for a uchar count: a binary file could not say it.
        (
            "count_range.ply",
            ply_ascii().replacen("4 0 3 2 1", "300 0 3 2 1", 1),
            "a whole number from 0 to 255 for property \"vertex_indices\" of face 0 (the header declares it uchar)",
        ),
        (
            "index_fraction.ply",
            ply_ascii().replacen("4 0 3 2 1", "4 0 3 2 1.5", 1),
            "a whole number from -2147483648 to 2147483647 for property \"vertex_indices\" of face 0",
        ),
    ];
    for (name, text, want) in cases {
        let e = read_surface(&write(dir.path(), name, text.as_bytes())).expect_err(name).to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}\n(wanted {want:?})");
    }
    // A property the reader does not use may repeat (point-cloud tools write several
    // `scalar_*`).
    let scalars = ply_ascii()
        .replacen("property uchar red\n", "property uchar red\nproperty uchar red\n", 1)
        .replace(" 255\n", " 255 255\n");
    read_surface(&write(dir.path(), "scalars.ply", scalars.as_bytes())).expect("an unused name may repeat");
    // A value the reader does not use is not held to its type (a colour of 300).
    let colour = ply_ascii().replacen(" 255\n", " 300\n", 1);
    read_surface(&write(dir.path(), "colour.ply", colour.as_bytes())).expect("an unused value is not checked");
}

#[test]
fn data_after_a_ply_files_last_element_is_noted() {
    let dir = tempfile::tempdir().expect("temp dir");
    let expected = canonical(&unit_box());
    let ascii = ply_ascii() + "3 0 1 2\n";
    let (s, notes) = fissure_preprocess::import::read_surface_noting(&write(dir.path(), "more.ply", ascii.as_bytes()))
        .expect("reads");
    assert_eq!(canonical(&s), expected);
    let line = ascii.lines().count();
    assert_eq!(
        notes,
        vec![format!(
            "{}: line {line}: values after the last item of the element \"face\" left unread: do the header's element counts cover the file?",
            dir.path().join("more.ply").display()
        )]
    );
    // Trailing blank lines, NUL padding and a DOS end-of-file mark are not data.
    let blank = ply_ascii() + "\n\n\0\0\x1a";
    let (_, notes) = fissure_preprocess::import::read_surface_noting(&write(dir.path(), "blank.ply", blank.as_bytes()))
        .expect("reads");
    assert!(notes.is_empty(), "{notes:?}");
    // Bytes that are not text after an ASCII body: noted, not refused.
    let latin1 = [ply_ascii().into_bytes(), b"caf\xe9\n".to_vec()].concat();
    let (_, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "latin1.ply", &latin1)).expect("reads");
    assert_eq!(notes.len(), 1, "{notes:?}");
    let mut padded = ply_binary(None);
    padded.extend([0u8, 0, b'\n']);
    let (_, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "padded.ply", &padded)).expect("reads");
    assert!(notes.is_empty(), "{notes:?}");
    let mut binary = ply_binary(None);
    binary.extend([7u8; 7]);
    let (s, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "more_binary.ply", &binary)).expect("reads");
    assert_eq!(canonical(&s), expected);
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(notes[0].contains("7 bytes after the last item of the element \"edge\" left unread"), "{notes:?}");
    let (_, notes) =
        fissure_preprocess::import::read_surface_noting(&write(dir.path(), "exact.ply", &ply_binary(None)))
            .expect("reads");
    assert!(notes.is_empty(), "{notes:?}");
}
