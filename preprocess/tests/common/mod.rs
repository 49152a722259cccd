//! Surfaces and files shared by the preprocess tests: a box with coordinates exact in f32 (so
//! that every format, STL's f32 included, gives the same mesh), copies of it moved and joined, a
//! numbering-independent form of a mesh, and writers of every supported file format.

#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use fissure_preprocess::Surface;

// A box with coordinates exact in f32, so that every format (STL stores f32) gives the same mesh.

pub const BOX_VERTICES: [[f64; 3]; 8] = [
    [-1.0, 0.0, 0.25],
    [1.5, 0.0, 0.25],
    [1.5, 2.0, 0.25],
    [-1.0, 2.0, 0.25],
    [-1.0, 0.0, 3.0],
    [1.5, 0.0, 3.0],
    [1.5, 2.0, 3.0],
    [-1.0, 2.0, 3.0],
];
pub const BOX_VOLUME: f64 = 2.5 * 2.0 * 2.75;
/// Quads, counter-clockwise seen from outside.
pub const BOX_QUADS: [[u32; 4]; 6] =
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [0, 4, 7, 3], [1, 2, 6, 5]];
/// Five tetrahedra filling the box.
pub const BOX_TETS: [[u32; 4]; 5] = [[0, 1, 3, 4], [1, 2, 3, 6], [1, 4, 5, 6], [3, 4, 6, 7], [1, 3, 4, 6]];

pub fn box_triangles() -> Vec<[u32; 3]> {
    BOX_QUADS.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect()
}

pub fn unit_box() -> Surface {
    Surface { vertices: BOX_VERTICES.to_vec(), triangles: box_triangles() }
}

pub fn translated(s: &Surface, d: [f64; 3]) -> Surface {
    Surface {
        vertices: s.vertices.iter().map(|p| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]).collect(),
        triangles: s.triangles.clone(),
    }
}

pub fn union(a: &Surface, b: &Surface) -> Surface {
    let offset = a.vertices.len() as u32;
    let mut s = a.clone();
    s.vertices.extend(&b.vertices);
    s.triangles.extend(b.triangles.iter().map(|t| t.map(|i| i + offset)));
    s
}

/// Triangles as position triples, each rotated to start at its smallest corner (keeping the
/// winding), sorted: equal for meshes that differ only in vertex numbering.
pub fn canonical(s: &Surface) -> Vec<[[u64; 3]; 3]> {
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

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write test file");
    path
}

pub fn obj_text() -> String {
    let mut s = String::from("# a box\no box\n");
    for p in BOX_VERTICES {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for q in BOX_QUADS {
        s += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
    }
    s
}

pub fn stl_binary(tris: &[[u32; 3]], vertices: &[[f64; 3]]) -> Vec<u8> {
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

pub fn stl_ascii() -> String {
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

pub fn ply_ascii() -> String {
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

pub fn ply_binary(face_count_override: Option<u64>) -> Vec<u8> {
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

pub fn ply_header_len() -> usize {
    let b = ply_binary(None);
    b.windows(12).position(|w| w == b"end_header\r\n").expect("header") + 12
}

#[derive(Clone, Copy, PartialEq)]
pub enum Encoding {
    Ascii,
    Base64,
    GzipBase64,
}

pub fn gifti_data(bytes: &[u8], encoding: Encoding) -> String {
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
pub fn gifti(encoding: Encoding, column_major: bool, endian: &str, vertex_count: Option<usize>) -> String {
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
            let be = endian == "BigEndian";
            let f = |x: f64| if be { (x as f32).to_be_bytes() } else { (x as f32).to_le_bytes() };
            let i = |x: u32| if be { (x as i32).to_be_bytes() } else { (x as i32).to_le_bytes() };
            let (mut cb, mut fb) = (Vec::new(), Vec::new());
            if column_major {
                for c in 0..3 {
                    for p in BOX_VERTICES {
                        cb.extend(f(p[c]));
                    }
                    for t in &tris {
                        fb.extend(i(t[c]));
                    }
                }
            } else {
                for p in BOX_VERTICES {
                    for c in p {
                        cb.extend(f(c));
                    }
                }
                for t in &tris {
                    for &k in t {
                        fb.extend(i(k));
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

pub fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(bytes).expect("compress");
    z.finish().expect("compress")
}

pub fn tetgen(base: u32) -> (String, String) {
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
pub fn tag(i: u32) -> u32 {
    10 * (i + 1)
}

pub fn gmsh22() -> String {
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

pub fn gmsh41() -> String {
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

/// The box in FreeSurfer's binary triangle format (big-endian, with the creation comment and a
/// trailing volume-geometry tag as `mris_convert` writes them).
pub fn freesurfer_surface() -> Vec<u8> {
    let mut b = vec![0xFF, 0xFF, 0xFE];
    b.extend_from_slice(b"created by fissure-tests on today\n\n");
    let tris = box_triangles();
    b.extend((BOX_VERTICES.len() as i32).to_be_bytes());
    b.extend((tris.len() as i32).to_be_bytes());
    for p in BOX_VERTICES {
        for c in p {
            b.extend((c as f32).to_be_bytes());
        }
    }
    for t in &tris {
        for &i in t {
            b.extend((i as i32).to_be_bytes());
        }
    }
    b.extend_from_slice(&[0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 20]);
    b.extend_from_slice(b"valid = 1  # volume info valid\n");
    b
}
