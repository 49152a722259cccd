//! Import of every supported format, bad input, checks and repair on crafted surfaces, and the
//! real brain and head surfaces in `shared/meshes`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use base64::Engine as _;
use fissure_preprocess::Surface;
use fissure_preprocess::check::{Orientation, check, repair, self_intersecting_pairs};
use fissure_preprocess::import::{ImportError, VolumeMesh, read_surface, read_volume};

// ---------------------------------------------------------------------------------------------
// A box with coordinates exact in f32, so that every format (STL stores f32) gives the same mesh.

const BOX_VERTICES: [[f64; 3]; 8] = [
    [-1.0, 0.0, 0.25],
    [1.5, 0.0, 0.25],
    [1.5, 2.0, 0.25],
    [-1.0, 2.0, 0.25],
    [-1.0, 0.0, 3.0],
    [1.5, 0.0, 3.0],
    [1.5, 2.0, 3.0],
    [-1.0, 2.0, 3.0],
];
const BOX_VOLUME: f64 = 2.5 * 2.0 * 2.75;
/// Quads, counter-clockwise seen from outside.
const BOX_QUADS: [[u32; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [0, 4, 7, 3], [1, 2, 6, 5]];
/// Five tetrahedra filling the box.
const BOX_TETS: [[u32; 4]; 5] = [[0, 1, 3, 4], [1, 2, 3, 6], [1, 4, 5, 6], [3, 4, 6, 7], [1, 3, 4, 6]];

fn box_triangles() -> Vec<[u32; 3]> {
    BOX_QUADS.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect()
}

fn unit_box() -> Surface {
    Surface { vertices: BOX_VERTICES.to_vec(), triangles: box_triangles() }
}

fn translated(s: &Surface, d: [f64; 3]) -> Surface {
    Surface {
        vertices: s.vertices.iter().map(|p| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]).collect(),
        triangles: s.triangles.clone(),
    }
}

fn union(a: &Surface, b: &Surface) -> Surface {
    let offset = a.vertices.len() as u32;
    let mut s = a.clone();
    s.vertices.extend(&b.vertices);
    s.triangles.extend(b.triangles.iter().map(|t| t.map(|i| i + offset)));
    s
}

/// Triangles as position triples, each rotated to start at its smallest corner (keeping the
/// winding), sorted: equal for meshes that differ only in vertex numbering.
fn canonical(s: &Surface) -> Vec<[[u64; 3]; 3]> {
    let mut tris: Vec<[[u64; 3]; 3]> = s
        .triangles
        .iter()
        .map(|t| {
            let p = t.map(|i| s.vertices[i as usize].map(f64::to_bits));
            let k = (0..3).min_by_key(|&k| p[k]).unwrap_or(0);
            [p[k], p[(k + 1) % 3], p[(k + 2) % 3]]
        })
        .collect();
    tris.sort();
    tris
}

// ---------------------------------------------------------------------------------------------
// Writers

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write test file");
    path
}

fn obj_text() -> String {
    let mut s = String::from("# a box\no box\n");
    for p in BOX_VERTICES {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for q in BOX_QUADS {
        s += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
    }
    s
}

fn stl_binary(tris: &[[u32; 3]], vertices: &[[f64; 3]]) -> Vec<u8> {
    // A header that starts with "solid", as some exporters write: must still read as binary.
    let mut b = b"solid written by a careless exporter".to_vec();
    b.resize(80, b' ');
    b.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        b.extend([0u8; 12]);
        for &i in t {
            for c in vertices[i as usize] {
                b.extend((c as f32).to_le_bytes());
            }
        }
        b.extend([0u8; 2]);
    }
    b
}

fn stl_ascii() -> String {
    let mut s = String::from("solid box\n");
    for t in box_triangles() {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for i in t {
            let p = BOX_VERTICES[i as usize];
            s += &format!("      vertex {:e} {} {}\n", p[0], p[1], p[2]);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid box\n"
}

fn ply_ascii() -> String {
    let mut s = String::from(
        "ply\nformat ascii 1.0\ncomment a box\nelement vertex 8\nproperty float x\nproperty float y\n\
         property float z\nproperty uchar red\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for p in BOX_VERTICES {
        s += &format!("{} {} {} 255\n", p[0], p[1], p[2]);
    }
    for q in BOX_QUADS {
        s += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    s
}

fn ply_binary(face_count_override: Option<u64>) -> Vec<u8> {
    let tris = box_triangles();
    let faces = face_count_override.unwrap_or(tris.len() as u64);
    let mut b = format!(
        "ply\r\nformat binary_little_endian 1.0\r\nelement vertex 8\r\nproperty double x\r\nproperty double y\r\n\
         property double z\r\nproperty float confidence\r\nelement face {faces}\r\n\
         property list uchar uint vertex_indices\r\nproperty short flags\r\nelement edge 1\r\nproperty int vertex1\r\n\
         property int vertex2\r\nend_header\r\n"
    )
    .into_bytes();
    for p in BOX_VERTICES {
        for c in p {
            b.extend(c.to_le_bytes());
        }
        b.extend(0.5f32.to_le_bytes());
    }
    for t in &tris {
        b.push(3);
        for &i in t {
            b.extend(i.to_le_bytes());
        }
        b.extend(7i16.to_le_bytes());
    }
    b.extend(0i32.to_le_bytes());
    b.extend(1i32.to_le_bytes());
    b
}

fn ply_header_len() -> usize {
    let b = ply_binary(None);
    b.windows(12).position(|w| w == b"end_header\r\n").expect("header") + 12
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Base64,
    GzipBase64,
}

fn gifti_data(bytes: &[u8], encoding: Encoding) -> String {
    match encoding {
        Encoding::Ascii => unreachable!("ASCII arrays are written as numbers"),
        Encoding::Base64 => base64::engine::general_purpose::STANDARD.encode(bytes),
        Encoding::GzipBase64 => {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(bytes).expect("compress");
            base64::engine::general_purpose::STANDARD.encode(z.finish().expect("compress"))
        }
    }
}

/// A GIfTI file; `column_major` writes both arrays in ColumnMajorOrder.
fn gifti(encoding: Encoding, column_major: bool, endian: &str, vertex_count: Option<usize>) -> String {
    let n = vertex_count.unwrap_or(8);
    let tris = box_triangles();
    let order = if column_major { "ColumnMajorOrder" } else { "RowMajorOrder" };
    let (enc_name, coords, faces) = match encoding {
        Encoding::Ascii => {
            let layout = |rows: usize, get: &dyn Fn(usize, usize) -> String| {
                let mut s = String::new();
                if column_major {
                    for c in 0..3 {
                        for r in 0..rows {
                            s += &format!("{} ", get(r, c));
                        }
                        s += "\n";
                    }
                } else {
                    for r in 0..rows {
                        s += &format!("{} {} {}\n", get(r, 0), get(r, 1), get(r, 2));
                    }
                }
                s
            };
            let coords = layout(8, &|r, c| BOX_VERTICES[r][c].to_string());
            let faces = layout(tris.len(), &|r, c| tris[r][c].to_string());
            ("ASCII", coords, faces)
        }
        _ => {
            let (mut cb, mut fb) = (Vec::new(), Vec::new());
            if column_major {
                for c in 0..3 {
                    for p in BOX_VERTICES {
                        cb.extend((p[c] as f32).to_le_bytes());
                    }
                    for t in &tris {
                        fb.extend((t[c] as i32).to_le_bytes());
                    }
                }
            } else {
                for p in BOX_VERTICES {
                    for c in p {
                        cb.extend((c as f32).to_le_bytes());
                    }
                }
                for t in &tris {
                    for &i in t {
                        fb.extend((i as i32).to_le_bytes());
                    }
                }
            }
            let name = if encoding == Encoding::Base64 { "Base64Binary" } else { "GZipBase64Binary" };
            (name, gifti_data(&cb, encoding), gifti_data(&fb, encoding))
        }
    };
    let coord_type = if encoding == Encoding::Ascii { "NIFTI_TYPE_FLOAT64" } else { "NIFTI_TYPE_FLOAT32" };
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE GIFTI SYSTEM "http://www.nitrc.org/frs/download.php/115/gifti.dtd">
<GIFTI Version="1.0" NumberOfDataArrays="2">
  <MetaData><MD><Name><![CDATA[date]]></Name><Value><![CDATA[today]]></Value></MD></MetaData>
  <LabelTable/>
  <DataArray Intent="NIFTI_INTENT_POINTSET" DataType="{coord_type}" ArrayIndexingOrder="{order}"
             Dimensionality="2" Dim0="{n}" Dim1="3" Encoding="{enc_name}" Endian="{endian}"
             ExternalFileName="" ExternalFileOffset="">
    <MetaData/>
    <CoordinateSystemTransformMatrix>
      <DataSpace><![CDATA[NIFTI_XFORM_UNKNOWN]]></DataSpace>
      <TransformedSpace><![CDATA[NIFTI_XFORM_UNKNOWN]]></TransformedSpace>
      <MatrixData>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</MatrixData>
    </CoordinateSystemTransformMatrix>
    <Data>{coords}</Data>
  </DataArray>
  <DataArray Intent="NIFTI_INTENT_TRIANGLE" DataType="NIFTI_TYPE_INT32" ArrayIndexingOrder="{order}"
             Dimensionality="2" Dim0="{}" Dim1="3" Encoding="{enc_name}" Endian="{endian}"
             ExternalFileName="" ExternalFileOffset="">
    <MetaData/>
    <Data>{faces}</Data>
  </DataArray>
</GIFTI>
"#,
        tris.len()
    )
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(bytes).expect("compress");
    z.finish().expect("compress")
}

fn tetgen(base: u32) -> (String, String) {
    let mut node = format!("# box nodes\n{} 3 1 1\n", BOX_VERTICES.len());
    for (i, p) in BOX_VERTICES.iter().enumerate() {
        node += &format!("  {} {} {} {}  0.5 1  # point\n", i as u32 + base, p[0], p[1], p[2]);
    }
    let mut ele = format!("{} 4 1\n", BOX_TETS.len());
    for (t, tet) in BOX_TETS.iter().enumerate() {
        ele +=
            &format!("{} {} {} {} {} 7\n", t as u32 + base, tet[0] + base, tet[1] + base, tet[2] + base, tet[3] + base);
    }
    (node, ele)
}

/// Node tags 10, 20, ...: not contiguous, not from 1.
fn tag(i: u32) -> u32 {
    10 * (i + 1)
}

fn gmsh22() -> String {
    let mut s = String::from(
        "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$PhysicalNames\n1\n3 1 \"brain\"\n$EndPhysicalNames\n$Nodes\n8\n",
    );
    for (i, p) in BOX_VERTICES.iter().enumerate() {
        s += &format!("{} {} {} {}\n", tag(i as u32), p[0], p[1], p[2]);
    }
    s += &format!("$EndNodes\n$Elements\n{}\n", BOX_TETS.len() + 2);
    s += &format!("1 15 2 0 1 {}\n", tag(0));
    s += &format!("2 2 2 0 1 {} {} {}\n", tag(0), tag(1), tag(2));
    for (t, tet) in BOX_TETS.iter().enumerate() {
        s += &format!("{} 4 2 1 1 {} {} {} {}\n", t + 3, tag(tet[0]), tag(tet[1]), tag(tet[2]), tag(tet[3]));
    }
    s + "$EndElements\n$NodeData\n1\n\"t\"\n$EndNodeData\n"
}

fn gmsh41() -> String {
    let mut s = String::from(
        "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n0 0 0 1\n1 -1 0 0.25 1.5 2 3 0 0\n$EndEntities\n",
    );
    s += &format!("$Nodes\n2 8 {} {}\n", tag(0), tag(7));
    for (block, range) in [(1, 0..3u32), (2, 3..8u32)] {
        s += &format!("3 {block} 0 {}\n", range.len());
        for i in range.clone() {
            s += &format!("{}\n", tag(i));
        }
        for i in range {
            let p = BOX_VERTICES[i as usize];
            s += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
    }
    s += &format!("$EndNodes\n$Elements\n2 {} 1 {}\n", BOX_TETS.len() + 1, BOX_TETS.len() + 1);
    s += &format!("2 1 2 1\n1 {} {} {}\n", tag(0), tag(1), tag(2));
    s += &format!("3 1 4 {}\n", BOX_TETS.len());
    for (t, tet) in BOX_TETS.iter().enumerate() {
        s += &format!("{} {} {} {} {}\n", t + 2, tag(tet[0]), tag(tet[1]), tag(tet[2]), tag(tet[3]));
    }
    s + "$EndElements\n"
}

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
    ];
    for path in &files {
        let s = read_surface(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(s.vertices.len(), 8, "{}: vertices", path.display());
        assert_eq!(s.triangles.len(), 12, "{}: triangles", path.display());
        assert_eq!(canonical(&s), expected, "{}: not the same box", path.display());
        assert!((s.signed_volume() - BOX_VOLUME).abs() < 1e-12, "{}: volume", path.display());
    }
    // Formats that keep the file's vertex order give exactly the box.
    for name in ["box_binary.ply", "box_ascii.gii", "box_base64_columns.gii", "box_gzip.gii"] {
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
    let expected = VolumeMesh { nodes: BOX_VERTICES.to_vec(), tets: BOX_TETS.to_vec() };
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
        assert_eq!(m, expected, "{}", path.display());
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
        ("big_endian.gii", gifti(Encoding::Base64, false, "BigEndian", None).into_bytes(), unsupported),
        ("big_endian_gzip.gii", gifti(Encoding::GzipBase64, false, "BigEndian", None).into_bytes(), unsupported),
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
        (
            "missing_tag.msh",
            gmsh22().replacen("3 4 2 1 1 10 20 40 50", "3 4 2 1 1 10 20 40 55", 1).into_bytes(),
            None,
            out_of_range,
        ),
        ("huge.msh", gmsh22().replacen("$Nodes\n8\n", "$Nodes\n1000000000\n", 1).into_bytes(), None, too_large),
        ("huge41.msh", gmsh41().replacen("$Nodes\n2 8", "$Nodes\n2 1000000000", 1).into_bytes(), None, too_large),
        ("inf.msh", gmsh41().replacen("\n-1 0 0.25\n", "\n-1 inf 0.25\n", 1).into_bytes(), None, |e| {
            matches!(e, ImportError::NonFinite { .. })
        }),
        ("binary.msh", gmsh22().replacen("2.2 0 8", "2.2 1 8", 1).into_bytes(), None, unsupported),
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
        println!("skipping: {} is missing (the shared test meshes are not checked out here)", dir.display());
        return;
    };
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
        println!("skipping: {} is missing", path.display());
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
        println!("skipping: {} is missing", path.display());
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
