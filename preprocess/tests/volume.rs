//! Volume meshes from files: VTU in every encoding its writers use, Gmsh physical groups and
//! TetGen attributes as regions, and the check that repairs what it can (inverted elements,
//! unused nodes) and refuses what it cannot (flat elements), naming the element.

mod common;

use std::io::Write as _;

use base64::Engine as _;
use common::{BOX_TETS, BOX_VERTICES, BOX_VOLUME, gmsh41, write};
use fissure_preprocess::import::{ImportError, read_volume};
use fissure_preprocess::volume::check_volume;

/// How a test VTU stores its arrays.
#[derive(Clone, Copy, Debug)]
struct Enc {
    /// "ascii", "binary" or "appended".
    format: &'static str,
    zlib: bool,
    header64: bool,
    big: bool,
    /// Inline uncompressed binary: the header in its own base64 run (VTK) or with the data
    /// (meshio).
    apart: bool,
    /// Appended data in base64 rather than raw.
    appended_base64: bool,
}

const PLAIN: Enc =
    Enc { format: "ascii", zlib: false, header64: false, big: false, apart: false, appended_base64: false };

/// An array's values and VTK type.
enum Values<'a> {
    F64(&'a [f64]),
    I64(&'a [i64]),
    I32(&'a [i32]),
    U8(&'a [u8]),
}

impl Values<'_> {
    fn ty(&self) -> &'static str {
        match self {
            Values::F64(_) => "Float64",
            Values::I64(_) => "Int64",
            Values::I32(_) => "Int32",
            Values::U8(_) => "UInt8",
        }
    }
    fn bytes(&self, big: bool) -> Vec<u8> {
        macro_rules! enc {
            ($v:expr) => {
                $v.iter().flat_map(|x| if big { x.to_be_bytes().to_vec() } else { x.to_le_bytes().to_vec() }).collect()
            };
        }
        match self {
            Values::F64(v) => enc!(v),
            Values::I64(v) => enc!(v),
            Values::I32(v) => enc!(v),
            Values::U8(v) => v.to_vec(),
        }
    }
    fn ascii(&self) -> String {
        let s: Vec<String> = match self {
            Values::F64(v) => v.iter().map(|x| format!("{x:?}")).collect(),
            Values::I64(v) => v.iter().map(i64::to_string).collect(),
            Values::I32(v) => v.iter().map(i32::to_string).collect(),
            Values::U8(v) => v.iter().map(u8::to_string).collect(),
        };
        s.join(" ")
    }
}

fn header_int(enc: Enc, x: u64) -> Vec<u8> {
    match (enc.header64, enc.big) {
        (true, true) => x.to_be_bytes().to_vec(),
        (true, false) => x.to_le_bytes().to_vec(),
        (false, true) => (x as u32).to_be_bytes().to_vec(),
        (false, false) => (x as u32).to_le_bytes().to_vec(),
    }
}

/// The header and the data of one binary block (compressed in blocks of 40 bytes, so that
/// arrays span several).
fn block(enc: Enc, data: &[u8]) -> (Vec<u8>, Vec<u8>) {
    if !enc.zlib {
        return (header_int(enc, data.len() as u64), data.to_vec());
    }
    const BLOCK: usize = 40;
    let chunks: Vec<&[u8]> = data.chunks(BLOCK).collect();
    let compressed: Vec<Vec<u8>> = chunks
        .iter()
        .map(|c| {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(c).expect("compress");
            z.finish().expect("compress")
        })
        .collect();
    let last = chunks.last().map_or(0, |c| if c.len() == BLOCK { 0 } else { c.len() });
    let mut head = header_int(enc, chunks.len() as u64);
    head.extend(header_int(enc, BLOCK as u64));
    head.extend(header_int(enc, last as u64));
    for c in &compressed {
        head.extend(header_int(enc, c.len() as u64));
    }
    (head, compressed.concat())
}

fn b64(b: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(b)
}

/// A VTU file of `nodes` and `tets` (plus one triangle cell, which the reader leaves out), with
/// `regions` under the cell array name `region_name`.
fn vtu(enc: Enc, nodes: &[[f64; 3]], tets: &[[u32; 4]], regions: Option<(&str, &[i32])>) -> Vec<u8> {
    let points: Vec<f64> = nodes.iter().flatten().copied().collect();
    let mut connectivity: Vec<i64> = tets.iter().flatten().map(|&n| i64::from(n)).collect();
    connectivity.extend([0, 1, 2]);
    let offsets: Vec<i64> = (1..=tets.len() as i64).map(|i| 4 * i).chain([4 * tets.len() as i64 + 3]).collect();
    let types: Vec<u8> = std::iter::repeat_n(10u8, tets.len()).chain([5]).collect();
    let region_values: Option<Vec<i32>> = regions.map(|(_, r)| r.iter().copied().chain([99]).collect());
    let mut appended: Vec<u8> = Vec::new();
    let mut array = |name: &str, comps: usize, v: Values| -> String {
        let open = format!(
            "<DataArray type=\"{}\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"{}\"",
            v.ty(),
            enc.format
        );
        match enc.format {
            "ascii" => format!("{open}>{}</DataArray>\n", v.ascii()),
            "binary" => {
                let (head, data) = block(enc, &v.bytes(enc.big));
                let text = if enc.zlib || enc.apart { b64(&head) + &b64(&data) } else { b64(&[head, data].concat()) };
                format!("{open}>\n{text}\n</DataArray>\n")
            }
            _ => {
                let offset = appended.len();
                let (head, data) = block(enc, &v.bytes(enc.big));
                if enc.appended_base64 {
                    appended.extend((b64(&head) + &b64(&data)).bytes());
                } else {
                    appended.extend(head);
                    appended.extend(data);
                }
                format!("{open} offset=\"{offset}\"/>\n")
            }
        }
    };
    let mut body =
        format!("<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">\n<Points>\n", nodes.len(), tets.len() + 1);
    body += &array("Points", 3, Values::F64(&points));
    body += "</Points>\n<Cells>\n";
    body += &array("connectivity", 1, Values::I64(&connectivity));
    body += &array("offsets", 1, Values::I64(&offsets));
    body += &array("types", 1, Values::U8(&types));
    body += "</Cells>\n<CellData>\n";
    body += &array("quality", 1, Values::F64(&vec![0.5; tets.len() + 1]));
    if let (Some((name, _)), Some(r)) = (regions, &region_values) {
        body += &array(name, 1, Values::I32(r));
    }
    body += "</CellData>\n</Piece>\n";
    let mut file = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"{}\" header_type=\"{}\"{}>\n<UnstructuredGrid>\n{body}</UnstructuredGrid>\n",
        if enc.big { "BigEndian" } else { "LittleEndian" },
        if enc.header64 { "UInt64" } else { "UInt32" },
        if enc.zlib { " compressor=\"vtkZLibDataCompressor\"" } else { "" },
    )
    .into_bytes();
    if enc.format == "appended" {
        let encoding = if enc.appended_base64 { "base64" } else { "raw" };
        file.extend(format!("<AppendedData encoding=\"{encoding}\">\n   _").bytes());
        file.extend(appended);
        file.extend(b"\n</AppendedData>\n");
    }
    file.extend(b"</VTKFile>\n");
    file
}

fn encodings() -> Vec<Enc> {
    let mut all = vec![PLAIN];
    for header64 in [false, true] {
        for big in [false, true] {
            for zlib in [false, true] {
                for apart in [false, true] {
                    all.push(Enc { format: "binary", zlib, header64, big, apart, appended_base64: false });
                }
                for appended_base64 in [false, true] {
                    all.push(Enc { format: "appended", zlib, header64, big, apart: true, appended_base64 });
                }
            }
        }
    }
    all
}

#[test]
fn vtu_reads_in_every_encoding_its_writers_use() {
    let dir = tempfile::tempdir().expect("temp dir");
    let regions = [3, 3, 4, 4, 3];
    for (i, enc) in encodings().into_iter().enumerate() {
        let path = write(
            dir.path(),
            &format!("box{i}.vtu"),
            &vtu(enc, &BOX_VERTICES, &BOX_TETS, Some(("gmsh:physical", &regions))),
        );
        let m = read_volume(&path).unwrap_or_else(|e| panic!("{enc:?}: {e}"));
        assert_eq!(m.nodes, BOX_VERTICES.to_vec(), "{enc:?}");
        assert_eq!(m.tets, BOX_TETS.to_vec(), "{enc:?}");
        let r = m.regions.unwrap_or_else(|| panic!("{enc:?}: no regions"));
        assert_eq!(r.ids, regions.iter().map(|&x| i64::from(x)).collect::<Vec<_>>(), "{enc:?}");
        assert_eq!(r.source, "cell data `gmsh:physical`");
        assert!(m.notes.iter().any(|n| n.contains("1 cells left out (1 of VTK type 5)")), "{enc:?}: {:?}", m.notes);
    }
}

#[test]
fn what_fissure_writes_reads_back_with_its_regions() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("written.vtu");
    let x: Vec<f64> = BOX_VERTICES.iter().flatten().copied().collect();
    let region = [0, 1, 1, 0, 2];
    let cells = [("region", fissure::output::CellValues::I32(&region))];
    fissure::output::write_vtu(&path, &x, &BOX_TETS, None, &cells, &[], fissure::output::VtuUnit::Metres)
        .expect("write");
    let m = read_volume(&path).expect("read");
    assert_eq!(m.tets, BOX_TETS.to_vec());
    for (a, b) in m.nodes.iter().zip(&BOX_VERTICES) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() <= 1e-12 * b[k].abs().max(1.0)), "{a:?} vs {b:?}");
    }
    assert_eq!(m.regions.map(|r| r.ids), Some(vec![0, 1, 1, 0, 2]));
}

#[test]
fn vtu_without_a_region_array_says_which_arrays_it_has() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write(dir.path(), "plain.vtu", &vtu(PLAIN, &BOX_VERTICES, &BOX_TETS, Some(("thickness", &[1; 5]))));
    let m = read_volume(&path).expect("read");
    assert!(m.regions.is_none());
    assert!(m.notes.iter().any(|n| n.contains("no region ids (cell arrays: quality, thickness")), "{:?}", m.notes);
}

#[test]
fn bad_vtu_files_are_refused_naming_the_file_and_the_place() {
    let dir = tempfile::tempdir().expect("temp dir");
    let good = String::from_utf8(vtu(PLAIN, &BOX_VERTICES, &BOX_TETS, Some(("region", &[1; 5])))).expect("utf8");
    let binary =
        vtu(Enc { format: "binary", zlib: true, ..PLAIN }, &BOX_VERTICES, &BOX_TETS, Some(("region", &[1; 5])));
    // The Points array's block swapped for one whose header says `claimed` bytes: a zlib block
    // of 8 MiB of zeros (a small file that inflates far past what its 8 points take), and a raw
    // one a byte longer than they take. Both are refused on the header, before any inflating.
    let zlib = Enc { format: "binary", zlib: true, ..PLAIN };
    let raw = Enc { format: "binary", zlib: false, ..PLAIN };
    let swap_points = |enc: Enc, data: &[u8]| -> Vec<u8> {
        let file = String::from_utf8(vtu(enc, &BOX_VERTICES, &BOX_TETS, None)).expect("utf8");
        let at = file.find("Name=\"Points\"").expect("points");
        let start = at + file[at..].find(">\n").expect("open") + 2;
        let end = start + file[start..].find("\n</DataArray>").expect("close");
        let text = if enc.zlib {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(data).expect("compress");
            let c = z.finish().expect("compress");
            let mut head = header_int(enc, 1);
            head.extend(header_int(enc, data.len() as u64));
            head.extend(header_int(enc, 0));
            head.extend(header_int(enc, c.len() as u64));
            b64(&head) + &b64(&c)
        } else {
            b64(&[header_int(enc, data.len() as u64), data.to_vec()].concat())
        };
        format!("{}{text}{}", &file[..start], &file[end..]).into_bytes()
    };
    // Appended base64 data with the points' offset changed to `offset`.
    let appended = Enc { format: "appended", appended_base64: true, ..raw };
    let appended_at = |offset: &str| {
        let file = String::from_utf8(vtu(appended, &BOX_VERTICES, &BOX_TETS, None)).expect("base64 is text");
        file.replacen("offset=\"0\"", &format!("offset=\"{offset}\""), 1).into_bytes()
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "bomb.vtu",
            swap_points(zlib, &vec![0u8; 8 << 20]),
            "its header says 8388608 bytes of data; the array's values take 192",
        ),
        ("odd.vtu", swap_points(raw, &[0u8; 193]), "its header says 193 bytes of data; the array's values take 192"),
        ("polydata.vtu", good.replace("type=\"UnstructuredGrid\"", "type=\"PolyData\"").into_bytes(), "PolyData"),
        (
            "lz4.vtu",
            good.replace("header_type=\"UInt32\"", "compressor=\"vtkLZ4DataCompressor\"").into_bytes(),
            "vtkLZ4DataCompressor",
        ),
        ("index.vtu", good.replacen("0 1 3 4", "0 1 3 40", 1).into_bytes(), "cell 0"),
        ("offsets.vtu", good.replacen("4 8 12", "4 9 12", 1).into_bytes(), "tetrahedron (VTK type 10) with 5 nodes"),
        (
            "short.vtu",
            good.replacen("NumberOfPoints=\"8\"", "NumberOfPoints=\"9\"", 1).into_bytes(),
            "24 values; expected 27",
        ),
        ("nan.vtu", good.replacen("-1.0", "nan", 1).into_bytes(), "point 0"),
        // Offsets are where each cell ends: one below the previous is named as such.
        (
            "decreasing.vtu",
            good.replacen("4 8 12 16", "4 8 6 16", 1).into_bytes(),
            "cell 2: offset 6; expected a whole number from 8 (the previous cell's offset",
        ),
        // The connectivity's length is the last offset's: said where it does not match.
        (
            "last_offset.vtu",
            good.replacen("20 23<", "20 22<", 1).into_bytes(),
            "23 values; expected 22 (the last of <Cells> offsets)",
        ),
        ("past_appended.vtu", appended_at("99999"), "offset 99999 is past the end of the appended data ("),
        ("wrong_appended.vtu", appended_at("8"), "(appended data from offset 8 of "),
        (
            "noregion.vtu",
            good.replace("Name=\"region\" NumberOfComponents=\"1\"", "Name=\"region\" NumberOfComponents=\"2\"")
                .into_bytes(),
            "",
        ),
        ("cut.vtu", binary[..binary.len() * 2 / 3].to_vec(), ""),
        ("base64.vtu", good.replacen("format=\"ascii\">", "format=\"binary\">", 1).into_bytes(), "not base64"),
        (
            "empty.vtu",
            good.replace("<Piece", "<Nothing").replace("</Piece>", "</Nothing>").into_bytes(),
            "no tetrahedra",
        ),
    ];
    for (name, bytes, want) in cases {
        let path = write(dir.path(), name, &bytes);
        match read_volume(&path) {
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.contains(name), "{name}: {msg}");
                assert!(msg.contains(want), "{name}: {msg} (wanted {want:?})");
            }
            // A region array with two components is not a region array: read without one.
            Ok(m) if name == "noregion.vtu" => assert!(m.regions.is_none()),
            Ok(_) => panic!("{name}: read without an error"),
        }
    }
}

#[test]
fn gmsh_41_regions_come_from_the_volumes_physical_groups() {
    let dir = tempfile::tempdir().expect("temp dir");
    // The test box's volume entity 1 with physical group 12.
    let text = gmsh41().replacen("1 -1 0 0.25 1.5 2 3 0 0", "1 -1 0 0.25 1.5 2 3 1 12 0", 1);
    let path = write(dir.path(), "physical.msh", text.as_bytes());
    let r = read_volume(&path).expect("read").regions.expect("regions");
    assert_eq!(r.ids, vec![12; BOX_TETS.len()]);
    assert_eq!(r.source, "Gmsh physical groups");
}

#[test]
fn gmsh_41_node_tags_may_share_a_line_but_not_run_past_their_block() {
    let dir = tempfile::tempdir().expect("temp dir");
    let one = read_volume(&write(dir.path(), "one.msh", gmsh41().as_bytes())).expect("one tag a line");
    // The first block's three tags on one line, the second's split over two.
    let text = gmsh41().replacen("10\n20\n30\n", "10 20 30\n", 1).replacen("40\n50\n60\n", "40 50\n60\n", 1);
    let shared = read_volume(&write(dir.path(), "shared.msh", text.as_bytes())).expect("tags sharing lines");
    assert_eq!(shared, one);
    // A fourth tag on the first block's line: the block has three.
    let text = gmsh41().replacen("10\n20\n30\n", "10 20 30 40\n", 1);
    let e = read_volume(&write(dir.path(), "long.msh", text.as_bytes())).expect_err("a tag too many").to_string();
    assert!(e.contains("long.msh") && e.contains("the 3 node tags of the block on line 10 and nothing more"), "{e}");
    assert!(e.contains("\"40\" after them"), "{e}");
}

/// The test box in Gmsh 4.1 with volume 1 in physical group 12, its tetrahedra in two blocks:
/// the first three on volume 1, the last two on volume `second`.
fn gmsh41_two_blocks(second: i64) -> String {
    let text = gmsh41().replacen("1 -1 0 0.25 1.5 2 3 0 0", "1 -1 0 0.25 1.5 2 3 1 12 0", 1);
    let n = BOX_TETS.len();
    let text = text.replacen(
        &format!("$Elements\n2 {} 1 {}\n", n + 1, n + 1),
        &format!("$Elements\n3 {} 1 {}\n", n + 1, n + 1),
        1,
    );
    let text = text.replacen(&format!("3 1 4 {n}\n"), "3 1 4 3\n", 1);
    // Before the fourth tetrahedron (element tag 5).
    let at = text.find("\n5 ").expect("element 5") + 1;
    format!("{}3 {second} 4 {}\n{}", &text[..at], n - 3, &text[at..])
}

#[test]
fn gmsh_41_tetrahedra_on_a_volume_entities_does_not_list_are_read_with_a_note() {
    let dir = tempfile::tempdir().expect("temp dir");
    // meshio writes $Entities from the nodes' entities: volume 7 holds no node, so it is not
    // listed. Its tetrahedra are read, in no physical group, and noted.
    let m = read_volume(&write(dir.path(), "entity.msh", gmsh41_two_blocks(7).as_bytes())).expect("reads");
    assert_eq!(m.regions.as_ref().expect("regions").ids, vec![12, 12, 12, 0, 0]);
    let notes = m.notes.join("\n");
    assert!(
        notes.contains("entity.msh: 2 tetrahedra are in blocks on volume entities that $Entities does not list (7)"),
        "{notes}"
    );
    assert!(notes.contains("2 of 5 tetrahedra are in no physical group"), "{notes}");
    // Both blocks on listed volumes: no note.
    let m = read_volume(&write(dir.path(), "listed.msh", gmsh41_two_blocks(1).as_bytes())).expect("reads");
    assert_eq!((m.regions.expect("regions").ids, m.notes), (vec![12; 5], Vec::<String>::new()));
    // Without an $Entities section the entity tags are the regions.
    let bare = gmsh41_two_blocks(7).replacen("$Entities\n0 0 0 1\n1 -1 0 0.25 1.5 2 3 1 12 0\n$EndEntities\n", "", 1);
    let r = read_volume(&write(dir.path(), "bare.msh", bare.as_bytes())).expect("reads").regions.expect("regions");
    assert_eq!(r.ids, vec![1, 1, 1, 7, 7]);
}

#[test]
fn tetrahedra_in_no_physical_group_among_grouped_ones_are_noted() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Format 2.2: the first tetrahedron's physical tag 0 (Mesh.SaveAll), the others 1.
    let text = common::gmsh22().replacen("3 4 2 1 1 ", "3 4 2 0 1 ", 1);
    let m = read_volume(&write(dir.path(), "saveall.msh", text.as_bytes())).expect("reads");
    assert_eq!(m.regions.expect("regions").ids, vec![0, 1, 1, 1, 1]);
    let notes = m.notes.join("\n");
    assert!(notes.contains("1 of 5 tetrahedra are in no physical group"), "{notes}");
}

/// The box's nodes, and a second copy moved by `shift` (its nodes after the first's).
fn two_boxes(shift: [f64; 3]) -> fissure_preprocess::import::VolumeMesh {
    let mut nodes = BOX_VERTICES.to_vec();
    nodes.extend(BOX_VERTICES.iter().map(|p| [p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]]));
    let mut tets = BOX_TETS.to_vec();
    tets.extend(BOX_TETS.iter().map(|t| t.map(|n| n + 8)));
    fissure_preprocess::import::VolumeMesh { nodes, tets, ..Default::default() }
}

#[test]
fn interpenetrating_and_folded_tetrahedra_are_warned_with_their_counts() {
    let path = std::path::Path::new("tangle.vtu");
    let m = fissure_preprocess::import::VolumeMesh {
        nodes: BOX_VERTICES.to_vec(),
        tets: BOX_TETS.to_vec(),
        ..Default::default()
    };
    let clean = check_volume(path, m).expect("check");
    assert_eq!((clean.report.folded_faces, clean.report.boundary_crossings), (0, 0));
    // Two boxes apart: two pieces, nothing crossing.
    let apart = check_volume(path, two_boxes([10.0, 0.0, 0.0])).expect("check");
    assert_eq!((apart.report.pieces, apart.report.boundary_crossings), (2, 0));
    assert!(!apart.warnings.iter().any(|w| w.contains("cross")), "{:?}", apart.warnings);
    // The second box pushed half into the first: their boundaries cross.
    let into = check_volume(path, two_boxes([0.5, 0.4, 0.3])).expect("check");
    let n = into.report.boundary_crossings;
    assert!(n > 0, "{}", into.report);
    let text = into.warnings.join("\n");
    assert!(text.contains(&format!("tangle.vtu: {n} pairs of boundary faces cross")), "{text}");
    assert!(into.report.to_string().contains(&format!("boundary faces crossing each other: {n}")), "{}", into.report);
    // Two tetrahedra on one face, both on the same side of it: a fold.
    let nodes = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.2, 0.2, 0.5]];
    let folded =
        fissure_preprocess::import::VolumeMesh { nodes, tets: vec![[0, 1, 2, 3], [0, 1, 2, 4]], ..Default::default() };
    let c = check_volume(path, folded).expect("check");
    assert_eq!((c.report.inverted, c.report.folded_faces), (0, 1), "{}", c.report);
    let text = c.warnings.join("\n");
    assert!(text.contains("at 1 faces both tetrahedra lie on the same side of the face"), "{text}");
    // As a tangle usually comes: the second written inverted (flipped by the check), still a fold.
    let nodes = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.2, 0.2, 0.5]];
    let inverted =
        fissure_preprocess::import::VolumeMesh { nodes, tets: vec![[0, 1, 2, 3], [0, 2, 1, 4]], ..Default::default() };
    let c = check_volume(path, inverted).expect("check");
    assert_eq!((c.report.inverted, c.report.folded_faces), (1, 1), "{}", c.report);
    // The same two with the apexes on either side: no fold.
    let nodes = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.2, 0.2, -0.5]];
    let unfolded =
        fissure_preprocess::import::VolumeMesh { nodes, tets: vec![[0, 1, 2, 3], [0, 2, 1, 4]], ..Default::default() };
    assert_eq!(check_volume(path, unfolded).expect("check").report.folded_faces, 0);
}

/// The box and its mirror image across its face `x = 1.5`, meshed apart: the four nodes of
/// that face twice (coincident), its triangles the same on both sides.
fn mirrored_boxes() -> fissure_preprocess::import::VolumeMesh {
    let mut nodes = BOX_VERTICES.to_vec();
    nodes.extend(BOX_VERTICES.iter().map(|p| [3.0 - p[0], p[1], p[2]]));
    let mut tets = BOX_TETS.to_vec();
    // Mirrored, each tetrahedron's orientation flips: two corners swapped keep it positive.
    tets.extend(BOX_TETS.iter().map(|t| [t[1] + 8, t[0] + 8, t[2] + 8, t[3] + 8]));
    fissure_preprocess::import::VolumeMesh { nodes, tets, ..Default::default() }
}

#[test]
fn boundary_crossings_are_looked_for_across_coincident_nodes() {
    let path = std::path::Path::new("seam.vtu");
    // Two parts meshed apart, meeting on a face whose nodes are given twice: a seam, which
    // touches by design and is not a crossing.
    let seam = check_volume(path, mirrored_boxes()).expect("check");
    assert_eq!(seam.report.coincident_nodes, 4, "{}", seam.report);
    assert_eq!((seam.report.inverted, seam.report.pieces), (0, 2), "{}", seam.report);
    assert_eq!(seam.report.boundary_crossings, 0, "{}", seam.report);
    assert!(!seam.warnings.iter().any(|w| w.contains("cross")), "{:?}", seam.warnings);
    // A third box pushed into the two across the seam: their boundaries cross, and the search
    // still runs with the coincident nodes there.
    let mut m = mirrored_boxes();
    let base = m.nodes.len() as u32;
    m.nodes.extend(BOX_VERTICES.iter().map(|p| [p[0] + 1.7, p[1] + 0.6, p[2] + 0.5]));
    m.tets.extend(BOX_TETS.iter().map(|t| t.map(|n| n + base)));
    let into = check_volume(path, m).expect("check");
    assert_eq!(into.report.coincident_nodes, 4, "{}", into.report);
    let n = into.report.boundary_crossings;
    assert!(n > 0, "{}", into.report);
    let text = into.warnings.join("\n");
    assert!(text.contains(&format!("seam.vtu: {n} pairs of boundary faces cross")), "{text}");
}

#[test]
fn the_check_flips_inverted_drops_unused_and_refuses_flat_elements() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("mesh.vtu");
    // Two tetrahedra inverted, one unused node (8) at the end.
    let mut nodes = BOX_VERTICES.to_vec();
    nodes.push([9.0, 9.0, 9.0]);
    let mut tets = BOX_TETS.to_vec();
    tets[1].swap(0, 1);
    tets[3].swap(2, 3);
    let m = fissure_preprocess::import::VolumeMesh { nodes: nodes.clone(), tets: tets.clone(), ..Default::default() };
    let c = check_volume(&path, m).expect("check");
    assert_eq!(c.report.inverted, 2);
    assert_eq!(c.report.unused_nodes, 1);
    assert_eq!(c.mesh.nodes.len(), 8);
    assert_eq!(c.report.pieces, 1);
    assert_eq!(c.report.boundary_faces, 12);
    assert_eq!(c.report.overlapping_faces, 0);
    assert!((c.report.volume - BOX_VOLUME).abs() < 1e-12, "{}", c.report.volume);
    let text = c.warnings.join("\n");
    assert!(text.contains("2 of 5 tetrahedra were inverted"), "{text}");
    assert!(text.contains("1 nodes belong to no tetrahedron"), "{text}");
    // Every element positive after the check.
    for t in &c.mesh.tets {
        let p = t.map(|n| c.mesh.nodes[n as usize]);
        let d = |a: usize| [p[a][0] - p[0][0], p[a][1] - p[0][1], p[a][2] - p[0][2]];
        let (a, b, e) = (d(1), d(2), d(3));
        let det = a[0] * (b[1] * e[2] - b[2] * e[1]) - a[1] * (b[0] * e[2] - b[2] * e[0])
            + a[2] * (b[0] * e[1] - b[1] * e[0]);
        assert!(det > 0.0, "{t:?}");
    }
    // A second copy of the box beside the first: two pieces.
    let mut two = BOX_VERTICES.to_vec();
    two.extend(BOX_VERTICES.iter().map(|p| [p[0] + 10.0, p[1], p[2]]));
    let mut two_tets = BOX_TETS.to_vec();
    two_tets.extend(BOX_TETS.iter().map(|t| t.map(|n| n + 8)));
    let c = check_volume(
        &path,
        fissure_preprocess::import::VolumeMesh { nodes: two, tets: two_tets, ..Default::default() },
    )
    .expect("check");
    assert_eq!(c.report.pieces, 2);
    assert!(c.warnings.iter().any(|w| w.contains("2 separate pieces")), "{:?}", c.warnings);
    assert_eq!(c.report.coincident_nodes, 0);
    assert!(!c.warnings.iter().any(|w| w.contains("position of another node")), "{:?}", c.warnings);
    // Node 6 given twice, the second copy used by one tetrahedron: one piece still (the other
    // corners join it), but the faces at the copy are boundary faces, a cut inside the box.
    let mut seam = BOX_VERTICES.to_vec();
    seam.push(BOX_VERTICES[6]);
    let mut seam_tets = BOX_TETS.to_vec();
    seam_tets[1] = [1, 2, 3, 8];
    let c = check_volume(
        &path,
        fissure_preprocess::import::VolumeMesh { nodes: seam, tets: seam_tets, ..Default::default() },
    )
    .expect("check");
    assert_eq!(c.report.coincident_nodes, 1);
    assert!(c.report.boundary_faces > 12, "{}", c.report.boundary_faces);
    let text = c.warnings.join("\n");
    assert!(text.contains("mesh.vtu: 1 nodes lie at the position of another node"), "{text}");
    assert!(c.report.to_string().contains("1 nodes at another node's position"), "{}", c.report);
    // The cut's faces touch by design: its two sides cancel, and nothing crosses.
    assert_eq!(c.report.boundary_crossings, 0, "{}", c.report);
    // Repeated tetrahedra (as Gmsh writes an element in two physical groups): tetrahedron 1
    // again at the end in another corner order and another region, tetrahedron 3 twice more.
    // The repeats are dropped, the first copies and their regions kept, and all of it said.
    let mut rep_tets = BOX_TETS.to_vec();
    rep_tets.extend([[BOX_TETS[1][1], BOX_TETS[1][0], BOX_TETS[1][3], BOX_TETS[1][2]], BOX_TETS[3], BOX_TETS[3]]);
    let ids: Vec<i64> = vec![1, 2, 3, 4, 5, 7, 4, 4];
    let m = fissure_preprocess::import::VolumeMesh {
        nodes: BOX_VERTICES.to_vec(),
        tets: rep_tets,
        regions: Some(fissure_preprocess::import::FileRegions { ids, source: "test".into() }),
        ..Default::default()
    };
    let c = check_volume(&path, m).expect("check");
    assert_eq!(c.report.repeated, 3);
    assert_eq!(c.mesh.tets, BOX_TETS.to_vec());
    assert_eq!(c.regions.as_deref(), Some(&[1, 2, 3, 4, 5][..]));
    assert!((c.report.volume - BOX_VOLUME).abs() < 1e-12, "{}", c.report.volume);
    assert_eq!(c.report.boundary_faces, 12);
    let text = c.warnings.join("\n");
    assert!(
        text.contains("3 tetrahedra repeat the corners of an earlier one (the first: tetrahedron 5 repeats 1")
            && text.contains("1 of the repeats had another region id"),
        "{text}"
    );
    assert!(c.report.to_string().contains("3 repeated tetrahedra dropped"), "{}", c.report);
    // The box in units of 1e100 and 1e-100: refused for its extent, not called flat (the
    // volume and the longest edge cubed overflowed, or underflowed, before they were compared);
    // at 1e8 and 1e-8, inside the range, read with every tetrahedron kept.
    for scale in [1e100, 1e-100, 1e8, 1e-8] {
        let scaled: Vec<[f64; 3]> = BOX_VERTICES.iter().map(|p| p.map(|c| c * scale)).collect();
        let m = fissure_preprocess::import::VolumeMesh { nodes: scaled, tets: BOX_TETS.to_vec(), ..Default::default() };
        match check_volume(&path, m) {
            Ok(c) => {
                assert!((1e-9..=1e9).contains(&scale), "{scale:e} read");
                assert_eq!((c.report.tets, c.report.inverted), (BOX_TETS.len(), 0), "{scale:e}");
            }
            Err(e) => {
                assert!(!(1e-9..=1e9).contains(&scale), "{scale:e}: {e}");
                assert!(e.to_string().contains("the mesh spans") && e.to_string().contains("mesh.vtu"), "{e}");
            }
        }
    }
    // Flat: four coplanar corners; repeated: a corner twice. The first is named.
    let flat = [
        ([0, 1, 2, 3], "tetrahedron 2 (file order): its corners [0, 1, 2, 3] lie in one plane"),
        ([0, 0, 2, 3], "tetrahedron 2 (file order): its corners [0, 0, 2, 3] repeat a node"),
    ];
    for (bad, want) in flat {
        let mut t = BOX_TETS.to_vec();
        t[2] = bad;
        let err = check_volume(
            &path,
            fissure_preprocess::import::VolumeMesh { nodes: nodes.clone(), tets: t, ..Default::default() },
        )
        .expect_err("flat");
        assert!(matches!(err, ImportError::Invalid { .. }));
        let msg = err.to_string();
        assert!(msg.contains("mesh.vtu") && msg.contains(want) && msg.contains("1 such"), "{msg}");
    }
}

/// A 4 x 4 x 5 node box grid (3 x 3 x 4 mm) as Gmsh 2.2 text: physical group 1 below z = 2 mm
/// (by centroid), 2 above; with the file's tetrahedra and their groups.
fn two_region_gmsh() -> (String, Vec<[u32; 4]>, Vec<i64>) {
    let grid = fissure::mesh::generate::box_grid([4, 4, 5], [3.0, 3.0, 4.0]);
    let mut s = format!("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{}\n", grid.rest.len());
    for (i, p) in grid.rest.iter().enumerate() {
        s += &format!("{} {} {} {}\n", i + 1, p[0], p[1], p[2]);
    }
    let mut groups = Vec::new();
    s += &format!("$EndNodes\n$Elements\n{}\n", grid.tets.len());
    for (t, tet) in grid.tets.iter().enumerate() {
        let z = tet.iter().map(|&n| grid.rest[n as usize][2]).sum::<f64>() / 4.0;
        let g = if z < 2.0 { 1 } else { 2 };
        groups.push(g);
        s += &format!("{} 4 2 {g} 7 {} {} {} {}\n", t + 1, tet[0] + 1, tet[1] + 1, tet[2] + 1, tet[3] + 1);
    }
    (s + "$EndElements\n", grid.tets.clone(), groups)
}

fn volume_source(keys: &str) -> String {
    format!(
        r#"schema = 1
name = "two regions"
units = "mm"
[mesh]
kind = "volume"
path = "two.msh"
{keys}
[[materials]]
name = "brain"
young_modulus_pa = 3000.0
poisson_ratio = 0.45
density_kg_per_m3 = 1000.0
[[materials]]
name = "arachnoid"
young_modulus_pa = 500.0
poisson_ratio = 0.45
density_kg_per_m3 = 1000.0
fracture_threshold_pa = 50.0
[[groups]]
name = "base"
select = {{ plane = {{ axis = 2, value = 0.0 }} }}
"#
    )
}

#[test]
fn a_volume_mesh_scenario_takes_its_regions_from_the_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (text, tets, groups) = two_region_gmsh();
    write(dir.path(), "two.msh", text.as_bytes());
    let compile = |keys: &str| {
        fissure::scenario::compile_with(
            &volume_source(keys),
            "two.toml",
            dir.path(),
            fissure_preprocess::scenario::tools(),
        )
    };
    let (spec, report) = compile("regions = { 1 = \"brain\", 2 = \"arachnoid\" }").unwrap_or_else(|e| panic!("{e}"));
    let m = &spec.model.mesh;
    assert_eq!(m.tets, tets, "file order and orientation kept (the grid's tetrahedra are positive)");
    let want: Vec<u16> = groups.iter().map(|&g| (g - 1) as u16).collect();
    assert_eq!(m.region, want);
    assert!((m.rest[1][0] - 1e-3).abs() < 1e-15, "millimetres scaled to metres: {:?}", m.rest[1]);
    let report = report.expect("the reader's report");
    assert!(report.contains("regions (from Gmsh physical groups)") && report.contains("80 nodes"), "{report}");
    assert_eq!(spec.groups[0].nodes.len(), 16);
    // Without the map: every tetrahedron in the first material.
    let (spec, _) = compile("").unwrap_or_else(|e| panic!("{e}"));
    assert!(spec.model.mesh.region.iter().all(|&r| r == 0));
    // A region id with no material, an unknown material, a bad key, a changed file: errors that
    // name the field and say what to do.
    let cases = [
        ("regions = { 1 = \"brain\" }", "mesh.regions", "2 (90 tetrahedra)"),
        ("regions = { 1 = \"brain\", 2 = \"dura\" }", "mesh.regions.2", "'dura' is not among the materials"),
        ("regions = { one = \"brain\" }", "mesh.regions.one", "not a region id"),
        ("expect_tets = 7", "mesh.expect_tets", "painted on 7 tetrahedra but two.msh has 180"),
    ];
    for (keys, field, what) in cases {
        let err = compile(keys).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("two.toml") && err.contains(field) && err.contains(what), "{keys}: {err}");
    }
    // A file without region ids and a map: refused.
    let plain = text.replace(" 4 2 1 7 ", " 4 0 ").replace(" 4 2 2 7 ", " 4 0 ");
    write(dir.path(), "two.msh", plain.as_bytes());
    let err = compile("regions = { 1 = \"brain\" }").err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("two.msh gives no region ids"), "{err}");
    // A missing file: the reader's error, naming it.
    std::fs::remove_file(dir.path().join("two.msh")).expect("remove");
    let err = compile("").err().map(|e| format!("{e} {:?}", std::error::Error::source(&e))).unwrap_or_default();
    assert!(err.contains("mesh.path") && err.contains("two.msh"), "{err}");
}
