//! TetGen `.node` / `.ele` pairs: finding the other file of the pair, and reading both.

use std::path::{Path, PathBuf};

use super::error::{ImportError, Result, check_finite, invalid, syntax, with_line};
use super::gz::read_bytes;
use super::limits::check_count;
use super::text::Lines;
use super::{FileRegions, VolumeMesh, extension};

/// Reads the TetGen pair that `path` (with extension `ext`, `node` or `ele`, and `.gz` or not)
/// belongs to: the other file is found beside it by [`tetgen_sibling`].
pub(super) fn read_pair(path: &Path, ext: &str, gz: bool) -> Result<VolumeMesh> {
    let other = if ext == "node" { "ele" } else { "node" };
    let sibling = tetgen_sibling(path, other, gz);
    let (node_path, ele_path) = if ext == "node" { (path, sibling.as_path()) } else { (sibling.as_path(), path) };
    let node_gz = extension(node_path).1;
    let ele_gz = extension(ele_path).1;
    let node_data = read_bytes(node_path, node_gz, "node")?;
    let ele_data = read_bytes(ele_path, ele_gz, "ele")?;
    read_tetgen(node_path, &node_data, ele_path, &ele_data)
}

/// `mesh.node` -> `mesh.ele` (keeping `.gz` when that file exists, else trying without).
fn tetgen_sibling(path: &Path, other_ext: &str, gz: bool) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem_gz = if gz { &name[..name.len() - 3] } else { name.as_str() };
    let stem = stem_gz.rsplit_once('.').map_or(stem_gz, |(s, _)| s);
    let plain = path.with_file_name(format!("{stem}.{other_ext}"));
    let zipped = path.with_file_name(format!("{stem}.{other_ext}.gz"));
    let (first, second) = if gz { (zipped, plain) } else { (plain, zipped) };
    if !first.exists() && second.exists() { second } else { first }
}

fn read_tetgen(node_path: &Path, node_data: &[u8], ele_path: &Path, ele_data: &[u8]) -> Result<VolumeMesh> {
    let mut lines = Lines::new(node_data);
    let mut h = lines.expect_record(node_path, Some(b'#'), "the header: points, dimension, attributes, markers")?;
    let n = h.u64("the number of points")?;
    let dim = h.u64("the dimension")?;
    let attributes = h
        .word()
        .map_or(Ok(0), |w| w.parse::<u64>())
        .map_err(|_| syntax(node_path, h.line, "the number of attributes", "not a count"))?;
    let markers = h
        .word()
        .map_or(Ok(0), |w| w.parse::<u64>())
        .map_err(|_| syntax(node_path, h.line, "0 or 1 boundary markers", "not a count"))?;
    if dim != 3 {
        return Err(invalid(node_path, format!("line {}", h.line), format!("dimension {dim}; expected 3")));
    }
    // Each point line holds at least 4 + attributes + markers words and their separators.
    check_count(
        node_path,
        || "the .node header".into(),
        n,
        2 * (4 + attributes.min(1 << 20) + markers.min(1)),
        lines.remaining(),
    )?;
    let mut nodes = Vec::with_capacity(n as usize);
    let mut base = 0i64;
    for i in 0..n {
        let mut r = lines.expect_record(node_path, Some(b'#'), "a point line")?;
        let id = r.i64("a point number")?;
        // In i128: a base near i64::MAX must not wrap (or panic in a debug build).
        let want = i128::from(base) + i128::from(i);
        if i == 0 {
            base = id;
        } else if i128::from(id) != want {
            return Err(syntax(node_path, r.line, format!("point number {want}"), id.to_string()));
        }
        let p = r.point("three coordinates x y z")?;
        check_finite(node_path, p, || with_line(format!("point {id}"), Some(r.line)))?;
        nodes.push(p);
    }
    let mut lines = Lines::new(ele_data);
    let mut h =
        lines.expect_record(ele_path, Some(b'#'), "the header: tetrahedra, nodes per tetrahedron, attributes")?;
    let m = h.u64("the number of tetrahedra")?;
    let per = h
        .word()
        .map_or(Ok(4), |w| w.parse::<u64>())
        .map_err(|_| syntax(ele_path, h.line, "4 or 10 nodes per tetrahedron", "not a count"))?;
    let ele_attributes = h
        .word()
        .map_or(Ok(0), |w| w.parse::<u64>())
        .map_err(|_| syntax(ele_path, h.line, "the number of region attributes", "not a count"))?;
    if per != 4 && per != 10 {
        return Err(invalid(
            ele_path,
            format!("line {}", h.line),
            format!("{per} nodes per tetrahedron; expected 4 or 10"),
        ));
    }
    check_count(ele_path, || "the .ele header".into(), m, 2 * (1 + per), lines.remaining())?;
    let mut tets = Vec::with_capacity(m as usize);
    let mut regions = Vec::with_capacity(if ele_attributes > 0 { m as usize } else { 0 });
    for _ in 0..m {
        let mut r = lines.expect_record(ele_path, Some(b'#'), "a tetrahedron line")?;
        let id = r.i64("a tetrahedron number")?;
        let mut tet = [0u32; 4];
        let line = r.line;
        let node = |k: i64| -> Result<u32> {
            let i = i128::from(k) - i128::from(base);
            if i < 0 || i >= nodes.len() as i128 {
                return Err(ImportError::IndexOutOfRange {
                    path: ele_path.to_owned(),
                    at: with_line(format!("tetrahedron {id}"), Some(line)),
                    index: k,
                    expected: format!("a point number from {base} to {}", i128::from(base) + nodes.len() as i128 - 1),
                });
            }
            Ok(i as u32)
        };
        for slot in &mut tet {
            *slot = node(r.i64("a point number")?)?;
        }
        // The corners of a 10-node tetrahedron come first; its 6 edge nodes are not used, but
        // must be points of the file too.
        for _ in 4..per {
            node(r.i64("a point number")?)?;
        }
        if ele_attributes > 0 {
            // TetGen's region attribute (`-A`) is a number; regions are whole numbers.
            let a = r.f64("a region attribute")?;
            if !(a.is_finite() && a.fract() == 0.0 && a.abs() < 2f64.powi(53)) {
                return Err(invalid(
                    ele_path,
                    with_line(format!("tetrahedron {id}"), Some(r.line)),
                    format!("region attribute {a}; expected a whole number"),
                ));
            }
            regions.push(a as i64);
        }
        tets.push(tet);
    }
    if tets.is_empty() {
        return Err(ImportError::Empty { path: ele_path.to_owned(), what: "tetrahedra" });
    }
    let regions =
        (ele_attributes > 0).then(|| FileRegions { ids: regions, source: "the .ele file's first attribute".into() });
    Ok(VolumeMesh { nodes, tets, regions, notes: Vec::new(), metres_per_unit: None })
}
