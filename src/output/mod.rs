//! Simulation output: meshes for ParaView (VTK XML `.vtu` pieces gathered by a `.pvd` time
//! collection) and per-step tables (CSV for spreadsheets and plots, JSON for scripts).
//!
//! The formatters build the text in memory and know nothing of files; the `write_*` helpers
//! store it with [`write_atomic`] (from [`crate::io`]), so a viewer or a script polling the output directory never
//! reads a half-written file (the `.pvd` can be rewritten after every frame while ParaView has
//! it open).
//!
//! VTU arrays are inline binary (base64 of the little-endian values, exact). In CSV, numbers are
//! written in the shortest form that reads back to the same `f64` and non-finite values as `nan`,
//! `inf`, `-inf`; in JSON non-finite values are `null`.

use std::fmt::Write as _;
use std::path::Path;

use crate::io::{IoError, write_atomic};
use crate::step::StepReport;

/// Appends `v` in the shortest form that reads back to the same `f64`: plain decimals for
/// magnitudes in `[1e-4, 1e16)`, exponent form (`1.5e-7`) outside, `nan`, `inf`, `-inf`.
fn push_f64(out: &mut String, v: f64) {
    if v.is_nan() {
        out.push_str("nan");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else if v == 0.0 {
        out.push('0');
    } else if (1e-4..1e16).contains(&v.abs()) {
        let _ = write!(out, "{v}");
    } else {
        let _ = write!(out, "{v:e}");
    }
}

/// `s` with the five XML special characters escaped, for attribute values.
fn xml_attr(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The length unit a VTU file's positions and length-valued point arrays are written in
/// (recorded in the file as `metres_per_length_unit` field data and in a comment).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum VtuUnit {
    /// Metres (SI, as the core computes).
    #[default]
    Metres,
    /// Millimetres (3D Slicer's and most image viewers' unit).
    Millimetres,
}

impl VtuUnit {
    /// Output units per metre.
    pub fn per_metre(self) -> f64 {
        match self {
            VtuUnit::Metres => 1.0,
            VtuUnit::Millimetres => 1e3,
        }
    }

    /// The unit's symbol, appended to the names of length-valued arrays (`displacement_mm`).
    pub fn symbol(self) -> &'static str {
        match self {
            VtuUnit::Metres => "m",
            VtuUnit::Millimetres => "mm",
        }
    }
}

/// One cell (per element) array of a VTU file.
#[derive(Clone, Copy, Debug)]
pub enum CellValues<'a> {
    /// Floating-point values (`Float64`).
    F64(&'a [f64]),
    /// Integer values (`Int32`): region ids, element ids.
    I32(&'a [i32]),
}

impl CellValues<'_> {
    fn len(&self) -> usize {
        match self {
            CellValues::F64(v) => v.len(),
            CellValues::I32(v) => v.len(),
        }
    }
}

/// One point (per node) array of a VTU file.
#[derive(Clone, Copy, Debug)]
pub struct PointArray<'a> {
    /// Name; a length-valued array gets the unit's symbol appended (`displacement` ->
    /// `displacement_mm`).
    pub name: &'a str,
    /// `components` values per node, SI.
    pub values: &'a [f64],
    /// 1 scalar, 3 vector; 6 is shown by ParaView as a symmetric tensor in VTK's order
    /// `xx, yy, zz, xy, yz, xz` (not the `xx, yy, zz, xy, xz, yz` of
    /// [`ElementState::s`](crate::element::ElementState::s)).
    pub components: usize,
    /// A length (metres in `values`): written scaled to the file's unit.
    pub length: bool,
}

/// Appends one binary `DataArray`: the base64 of a little-endian u64 byte count followed by
/// the little-endian values (VTK XML's inline binary with `header_type="UInt64"`).
fn push_binary_array(
    out: &mut String,
    indent: &str,
    vtk_type: &str,
    name: Option<&str>,
    components: usize,
    raw: &[u8],
) {
    use base64::Engine as _;
    let _ = write!(out, "{indent}<DataArray type=\"{vtk_type}\"");
    if let Some(name) = name {
        let _ = write!(out, " Name=\"{}\"", xml_attr(name));
    }
    let _ = write!(out, " NumberOfComponents=\"{components}\" format=\"binary\">");
    let mut block = Vec::with_capacity(8 + raw.len());
    block.extend_from_slice(&(raw.len() as u64).to_le_bytes());
    block.extend_from_slice(raw);
    out.push_str(&base64::engine::general_purpose::STANDARD.encode(&block));
    out.push_str("</DataArray>\n");
}

fn f64_bytes(v: impl IntoIterator<Item = f64>) -> Vec<u8> {
    v.into_iter().flat_map(f64::to_le_bytes).collect()
}

/// A VTK XML UnstructuredGrid (`.vtu`) of linear tetrahedra (VTK cell type 10), every array in
/// inline binary (base64, little-endian; ParaView, VTK and 3D Slicer read it).
///
/// - `positions_m`: node positions, flat, 3 per node, metres (the current or the rest
///   configuration); written in `unit`.
/// - `tets`: four node indices per element.
/// - `active`: the element mask, one value per element; elements whose value is 0 are left out
///   of the cells (`None`: all are written). Nodes are always all written.
/// - `cells`: named arrays with one value per element of the mesh; only the values of the
///   written elements are kept, in element order.
/// - `points`: named per-node arrays ([`PointArray`]).
///
/// The unit is recorded as the field data `metres_per_length_unit` and in a comment; other
/// quantities are SI, their names giving the unit.
///
/// # Panics
/// If an array has the wrong length, `positions_m` is not a multiple of 3, or a tetrahedron
/// names a node that does not exist: these are bugs in the caller.
pub fn vtu(
    positions_m: &[f64],
    tets: &[[u32; 4]],
    active: Option<&[f64]>,
    cells: &[(&str, CellValues)],
    points: &[PointArray],
    unit: VtuUnit,
) -> String {
    assert!(positions_m.len().is_multiple_of(3), "vtu: {} position values is not 3 per node", positions_m.len());
    let nodes = positions_m.len() / 3;
    if let Some(mask) = active {
        assert_eq!(mask.len(), tets.len(), "vtu: element mask length (expected one value per element)");
    }
    for (name, values) in cells {
        assert_eq!(values.len(), tets.len(), "vtu: cell data '{name}' length (expected one value per element)");
    }
    for p in points {
        assert!(p.components > 0, "vtu: point data '{}' has zero components", p.name);
        assert_eq!(
            p.values.len(),
            nodes * p.components,
            "vtu: point data '{}' length ({} per node)",
            p.name,
            p.components
        );
    }
    if let Some((e, t)) = tets.iter().enumerate().find(|(_, t)| t.iter().any(|&n| n as usize >= nodes)) {
        panic!("vtu: tetrahedron {e} {t:?} names a node out of range (mesh has {nodes} nodes)");
    }
    let kept: Vec<usize> = match active {
        Some(mask) => (0..tets.len()).filter(|&e| mask[e] != 0.0).collect(),
        None => (0..tets.len()).collect(),
    };
    let scale = unit.per_metre();
    // Base64 of 8-byte values: about 11 characters a number.
    let numbers =
        positions_m.len() + kept.len() * (6 + cells.len()) + points.iter().map(|p| p.values.len()).sum::<usize>();
    let mut out = String::with_capacity(1024 + 11 * numbers);
    out.push_str("<?xml version=\"1.0\"?>\n");
    out.push_str(
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    let _ = writeln!(
        out,
        "  <!-- Fissure: positions and length arrays in {}, other quantities SI (their names give the unit) -->",
        unit.symbol()
    );
    out.push_str("  <UnstructuredGrid>\n");
    // The unit as data too (a reader may not keep comments): metres per length unit.
    out.push_str("    <FieldData>\n");
    push_binary_array(&mut out, "      ", "Float64", Some("metres_per_length_unit"), 1, &f64_bytes([1.0 / scale]));
    out.push_str("    </FieldData>\n");
    let _ = writeln!(out, "    <Piece NumberOfPoints=\"{nodes}\" NumberOfCells=\"{}\">", kept.len());

    out.push_str("      <PointData>\n");
    for p in points {
        let (name, factor) =
            if p.length { (format!("{}_{}", p.name, unit.symbol()), scale) } else { (p.name.to_string(), 1.0) };
        let raw = f64_bytes(p.values.iter().map(|v| v * factor));
        push_binary_array(&mut out, "        ", "Float64", Some(&name), p.components, &raw);
    }
    out.push_str("      </PointData>\n");

    out.push_str("      <CellData>\n");
    for (name, values) in cells {
        match values {
            CellValues::F64(v) => push_binary_array(
                &mut out,
                "        ",
                "Float64",
                Some(name),
                1,
                &f64_bytes(kept.iter().map(|&e| v[e])),
            ),
            CellValues::I32(v) => {
                let raw: Vec<u8> = kept.iter().flat_map(|&e| v[e].to_le_bytes()).collect();
                push_binary_array(&mut out, "        ", "Int32", Some(name), 1, &raw);
            }
        }
    }
    out.push_str("      </CellData>\n");

    out.push_str("      <Points>\n");
    push_binary_array(&mut out, "        ", "Float64", None, 3, &f64_bytes(positions_m.iter().map(|v| v * scale)));
    out.push_str("      </Points>\n");

    out.push_str("      <Cells>\n");
    let conn: Vec<u8> = kept.iter().flat_map(|&e| tets[e]).flat_map(|n| i64::from(n).to_le_bytes()).collect();
    push_binary_array(&mut out, "        ", "Int64", Some("connectivity"), 1, &conn);
    let offsets: Vec<u8> = (1..=kept.len() as i64).flat_map(|i| (4 * i).to_le_bytes()).collect();
    push_binary_array(&mut out, "        ", "Int64", Some("offsets"), 1, &offsets);
    push_binary_array(&mut out, "        ", "UInt8", Some("types"), 1, &vec![10u8; kept.len()]);
    out.push_str("      </Cells>\n");

    out.push_str("    </Piece>\n");
    out.push_str("  </UnstructuredGrid>\n");
    out.push_str("</VTKFile>\n");
    out
}

/// Writes [`vtu`] of the arguments to `path` with [`write_atomic`].
pub fn write_vtu(
    path: &Path,
    positions_m: &[f64],
    tets: &[[u32; 4]],
    active: Option<&[f64]>,
    cells: &[(&str, CellValues)],
    points: &[PointArray],
    unit: VtuUnit,
) -> Result<(), IoError> {
    write_atomic(path, vtu(positions_m, tets, active, cells, points, unit).as_bytes())
}

/// A ParaView time collection (`.pvd`): one `DataSet` per `(time in seconds, file name)` entry,
/// in the order given. File names are relative to the `.pvd`'s directory.
pub fn pvd(entries: &[(f64, &str)]) -> String {
    let mut out = String::with_capacity(128 + 64 * entries.len());
    out.push_str("<?xml version=\"1.0\"?>\n");
    out.push_str("<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n");
    out.push_str("  <Collection>\n");
    for &(time_s, file) in entries {
        out.push_str("    <DataSet timestep=\"");
        push_f64(&mut out, time_s);
        let _ = writeln!(out, "\" group=\"\" part=\"0\" file=\"{}\"/>", xml_attr(file));
    }
    out.push_str("  </Collection>\n");
    out.push_str("</VTKFile>\n");
    out
}

/// Writes [`pvd`] of `entries` to `path` with [`write_atomic`].
pub fn write_pvd(path: &Path, entries: &[(f64, &str)]) -> Result<(), IoError> {
    write_atomic(path, pvd(entries).as_bytes())
}

/// `s` as one CSV field: quoted (with `"` doubled) when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// Checks that every extra column has one value per report.
fn check_extra(reports: &[StepReport], extra: &[(&str, Vec<f64>)]) {
    for (name, values) in extra {
        assert_eq!(values.len(), reports.len(), "extra column '{name}': expected one value per report");
    }
}

/// A table of steps, one row per report after a header row. Columns: `step`, `time_s`, the
/// phase times (`element_ms`, `assembly_ms`, `boundary_ms`, `solve_ms`, `precond_setup_ms`,
/// `precond_apply_ms`, `rest_ms`, `total_ms`), `cg_iterations`, `rel_residual` (the true one),
/// `converged` (0/1), `max_displacement_m`, `inverted_elements`, `non_finite`,
/// `constrained_dofs`, `sliding_nodes`, `precond_rebuild` (0 kept, 1 refreshed, 2 set up, 3 updated); then, for each reaction group of the
/// first report, `<group>_fx_n`, `_fy_n`, `_fz_n` (force, newtons) and `<group>_tx_n_m`,
/// `_ty_n_m`, `_tz_n_m` (torque, N m), looked up by name in each report (an empty field where a
/// report lacks the group); then the `extra` columns (one value per report, such as
/// `contact_nodes`).
///
/// # Panics
/// If an extra column does not have one value per report.
pub fn steps_csv(reports: &[StepReport], extra: &[(&str, Vec<f64>)]) -> String {
    check_extra(reports, extra);
    let groups: Vec<&str> = reports.first().map_or(Vec::new(), |r| r.reactions.iter().map(|g| &*g.name).collect());
    let mut header: Vec<String> = [
        "step",
        "time_s",
        "element_ms",
        "assembly_ms",
        "boundary_ms",
        "solve_ms",
        "precond_setup_ms",
        "precond_apply_ms",
        "rest_ms",
        "total_ms",
        "cg_iterations",
        "rel_residual",
        "converged",
        "max_displacement_m",
        "inverted_elements",
        "non_finite",
        "constrained_dofs",
        "sliding_nodes",
        "precond_rebuild",
    ]
    .map(String::from)
    .into();
    for g in &groups {
        for suffix in ["fx_n", "fy_n", "fz_n", "tx_n_m", "ty_n_m", "tz_n_m"] {
            header.push(csv_field(&format!("{g}_{suffix}")));
        }
    }
    header.extend(extra.iter().map(|(name, _)| csv_field(name)));

    let mut out = String::with_capacity(header.len() * 20 * (reports.len() + 1));
    out.push_str(&header.join(","));
    out.push('\n');
    for (i, r) in reports.iter().enumerate() {
        let p = &r.phases;
        let _ = write!(out, "{},", r.step);
        for v in [
            r.time_s,
            p.element_ms,
            p.assembly_ms,
            p.boundary_ms,
            p.solve_ms,
            p.precond_setup_ms,
            p.precond_apply_ms,
            p.rest_ms,
            p.total_ms,
        ] {
            push_f64(&mut out, v);
            out.push(',');
        }
        let _ = write!(out, "{},", r.cg.iterations);
        push_f64(&mut out, r.cg.rel_residual);
        let _ = write!(out, ",{},", u8::from(r.cg.converged));
        push_f64(&mut out, r.max_displacement_m);
        let _ = write!(
            out,
            ",{},{},{},{},{}",
            r.inverted_elements,
            r.non_finite,
            r.constrained_dofs,
            r.sliding_nodes,
            r.precond_rebuild.code()
        );
        for (gi, g) in groups.iter().enumerate() {
            // Same order as the first report in the usual case; by name otherwise.
            let found = match r.reactions.get(gi) {
                Some(x) if x.name == *g => Some(x),
                _ => r.reactions.iter().find(|x| x.name == *g),
            };
            match found {
                Some(x) => {
                    for v in x.force_n.iter().chain(&x.torque_n_m) {
                        out.push(',');
                        push_f64(&mut out, *v);
                    }
                }
                None => out.push_str(",,,,,,"),
            }
        }
        for (_, values) in extra {
            out.push(',');
            push_f64(&mut out, values[i]);
        }
        out.push('\n');
    }
    out
}

/// Writes [`steps_csv`] to `path` with [`write_atomic`].
pub fn write_steps_csv(path: &Path, reports: &[StepReport], extra: &[(&str, Vec<f64>)]) -> Result<(), IoError> {
    write_atomic(path, steps_csv(reports, extra).as_bytes())
}

/// The reports as a JSON array (pretty-printed), one object per report: the [`StepReport`]
/// fields as serde writes them (`phases`, `cg` and `reactions` nested) plus one field per
/// `extra` column. Non-finite numbers become `null`.
///
/// # Panics
/// If an extra column does not have one value per report, or is named like a report field.
pub fn steps_json(reports: &[StepReport], extra: &[(&str, Vec<f64>)]) -> String {
    check_extra(reports, extra);
    let rows: Vec<serde_json::Value> = reports
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut v = serde_json::to_value(r).expect("a StepReport serialises to JSON");
            if let serde_json::Value::Object(map) = &mut v {
                for (name, values) in extra {
                    let old = map.insert((*name).to_string(), serde_json::Value::from(values[i]));
                    assert!(old.is_none(), "extra column '{name}' has the name of a StepReport field");
                }
            }
            v
        })
        .collect();
    let mut out = serde_json::to_string_pretty(&rows).expect("a JSON value serialises");
    out.push('\n');
    out
}

/// Writes [`steps_json`] to `path` with [`write_atomic`].
pub fn write_steps_json(path: &Path, reports: &[StepReport], extra: &[(&str, Vec<f64>)]) -> Result<(), IoError> {
    write_atomic(path, steps_json(reports, extra).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constraints::GroupReaction;
    use crate::mesh::generate::box_grid;
    use crate::solve::CgStats;
    use crate::step::PhaseTimes;

    /// Checks that the tags nest (a stand-in for an XML parser: our writers never put `<` or
    /// `>` in text or attribute values).
    fn assert_tags_nest(xml: &str) {
        let mut open: Vec<&str> = Vec::new();
        let mut rest = xml;
        while let Some(i) = rest.find('<') {
            let j = i + rest[i..].find('>').expect("unterminated tag");
            let tag = &rest[i + 1..j];
            rest = &rest[j + 1..];
            if tag.starts_with('?') || tag.starts_with('!') || tag.ends_with('/') {
                continue;
            }
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(open.pop(), Some(name), "closing tag </{name}> does not match");
            } else {
                open.push(tag.split_whitespace().next().expect("tag name"));
            }
        }
        assert!(open.is_empty(), "unclosed tags {open:?}");
        assert!(!rest.contains('>'), "stray '>'");
    }

    /// The value of the first attribute `name="..."` in `xml`.
    fn attr<'a>(xml: &'a str, name: &str) -> &'a str {
        let key = format!(" {name}=\"");
        let start = xml.find(&key).unwrap_or_else(|| panic!("no attribute {name}")) + key.len();
        let len = xml[start..].find('"').expect("closing quote");
        &xml[start..start + len]
    }

    /// The values of the binary `DataArray` whose opening tag contains `marker`, as f64, after
    /// checking the block's byte count against its length.
    fn array(xml: &str, marker: &str) -> Vec<f64> {
        use base64::Engine as _;
        let at = xml.find(marker).unwrap_or_else(|| panic!("no array {marker}"));
        let open = &xml[xml[..at + marker.len()].rfind("<DataArray").expect("the array's tag")..];
        let start = at + xml[at..].find('>').expect("end of tag") + 1;
        let len = xml[start..].find("</DataArray>").expect("end of array");
        assert_eq!(attr(open, "format"), "binary");
        let raw = base64::engine::general_purpose::STANDARD.decode(&xml[start..start + len]).expect("base64");
        let count = u64::from_le_bytes(raw[..8].try_into().expect("header")) as usize;
        let data = &raw[8..];
        assert_eq!(count, data.len(), "{marker}: the header's byte count");
        match attr(open, "type") {
            "Float64" => data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8"))).collect(),
            "Int64" => data.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8")) as f64).collect(),
            "Int32" => data.chunks_exact(4).map(|c| f64::from(i32::from_le_bytes(c.try_into().expect("4")))).collect(),
            "UInt8" => data.iter().map(|&b| f64::from(b)).collect(),
            other => panic!("type {other}"),
        }
    }

    #[test]
    fn vtu_counts_mask_units_and_binary_values() {
        let mesh = box_grid([2, 2, 2], [1.0, 2.0, 3.0]);
        let positions: Vec<f64> = mesh.rest.iter().flatten().copied().collect();
        let (nodes, tets) = (mesh.num_nodes(), mesh.num_tets());
        assert_eq!((nodes, tets), (8, 5));
        let mut active = vec![1.0; tets];
        active[1] = 0.0;
        let ratio: Vec<f64> = (0..tets).map(|e| e as f64 * 1.5).collect();
        let region: Vec<i32> = (0..tets as i32).map(|e| e % 2).collect();
        let disp: Vec<f64> = (0..3 * nodes).map(|i| i as f64 * 1e-7 + 1e-9 / 3.0).collect();
        let weights = vec![0.5; nodes];
        let points = [
            PointArray { name: "displacement", values: &disp, components: 3, length: true },
            PointArray { name: "a<&\"b", values: &weights, components: 1, length: false },
        ];
        let cells = [("ratio", CellValues::F64(&ratio)), ("region", CellValues::I32(&region))];
        let xml = vtu(&positions, &mesh.tets, Some(&active), &cells, &points, VtuUnit::Metres);
        assert!(xml.contains("positions and length arrays in m,"));
        assert_eq!(array(&xml, "Name=\"metres_per_length_unit\""), [1.0]);
        assert_tags_nest(&xml);
        assert_eq!(attr(&xml, "type"), "UnstructuredGrid");
        assert_eq!(attr(&xml, "NumberOfPoints"), "8");
        assert_eq!(attr(&xml, "NumberOfCells"), "4");
        assert!(xml.contains("Name=\"a&lt;&amp;&quot;b\""));

        let pts = &xml[xml.find("<Points>").expect("points")..];
        assert_eq!(array(pts, "<DataArray"), positions);
        let conn = array(&xml, "Name=\"connectivity\"");
        assert_eq!(conn.len(), 16);
        let expected: Vec<f64> = [0, 2, 3, 4].iter().flat_map(|&e| mesh.tets[e]).map(f64::from).collect::<Vec<_>>();
        assert_eq!(conn, expected, "the masked element is left out, the rest kept in order");
        assert_eq!(array(&xml, "Name=\"offsets\""), [4.0, 8.0, 12.0, 16.0]);
        assert_eq!(array(&xml, "Name=\"types\""), [10.0; 4]);
        assert_eq!(array(&xml, "Name=\"ratio\""), [0.0, 3.0, 4.5, 6.0]);
        assert!(xml.contains("type=\"Int32\" Name=\"region\""), "integer region ids");
        assert_eq!(array(&xml, "Name=\"region\""), [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(array(&xml, "Name=\"displacement_m\""), disp, "values read back exactly");

        // Millimetres: positions and length arrays scaled, the unit recorded; others kept.
        let mm = vtu(&positions, &mesh.tets, None, &cells, &points, VtuUnit::Millimetres);
        assert_tags_nest(&mm);
        assert_eq!(attr(&mm, "NumberOfCells"), "5");
        assert_eq!(array(&mm, "Name=\"metres_per_length_unit\""), [1e-3]);
        let pts = &mm[mm.find("<Points>").expect("points")..];
        assert_eq!(array(pts, "<DataArray"), positions.iter().map(|p| p * 1e3).collect::<Vec<_>>());
        assert_eq!(array(&mm, "Name=\"displacement_mm\""), disp.iter().map(|d| d * 1e3).collect::<Vec<_>>());
        assert_eq!(array(&mm, "Name=\"a&lt;&amp;&quot;b\""), weights, "not a length: unscaled");
        assert_eq!(array(&mm, "Name=\"connectivity\"").len(), 20);
    }

    #[test]
    fn pvd_lists_the_entries() {
        let xml = pvd(&[(0.0, "frame_0000.vtu"), (0.02, "frame_0001.vtu"), (1e-5, "a&b.vtu")]);
        assert_tags_nest(&xml);
        assert_eq!(attr(&xml, "type"), "Collection");
        assert_eq!(xml.matches("<DataSet ").count(), 3);
        let lines: Vec<&str> = xml.lines().filter(|l| l.contains("<DataSet ")).collect();
        assert_eq!(attr(lines[0], "file"), "frame_0000.vtu");
        assert_eq!(attr(lines[1], "file"), "frame_0001.vtu");
        assert_eq!(attr(lines[1], "timestep").parse::<f64>().ok(), Some(0.02));
        assert_eq!(attr(lines[2], "file"), "a&amp;b.vtu");
        assert_eq!(attr(lines[2], "timestep").parse::<f64>().ok(), Some(1e-5));
    }

    fn reports(n: usize) -> Vec<StepReport> {
        (1..=n)
            .map(|i| {
                let f = i as f64;
                let group = |name: &str, s: f64| GroupReaction {
                    name: name.to_string(),
                    force_n: [s * f, -s * f, 0.5],
                    torque_n_m: [0.0, s * 1e-9, f64::NAN],
                };
                StepReport {
                    step: i as u64,
                    time_s: 0.02 * f,
                    phases: PhaseTimes { total_ms: 3.0 * f, solve_ms: 2.0, ..Default::default() },
                    cg: CgStats { iterations: 10 + i, rel_residual: 1e-7, converged: i != 2, ..Default::default() },
                    max_displacement_m: 1e-3 * f,
                    reactions: vec![group("plate", 1.0), group("probe", 2.0)],
                    constrained_dofs: 12,
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn csv_has_a_header_and_one_row_per_step() {
        let mut rs = reports(3);
        rs[2].reactions.reverse(); // found by name, not position
        let extra = [("contact_nodes", vec![0.0, 4.0, 7.0]), ("removed_elements", vec![0.0, 0.0, 2.0])];
        let csv = steps_csv(&rs, &extra);
        let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 4);
        let header = &rows[0];
        assert_eq!(header.len(), 19 + 2 * 6 + 2);
        assert!(rows.iter().all(|r| r.len() == header.len()), "{csv}");
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
        for name in ["plate_fx_n", "plate_fy_n", "plate_fz_n", "plate_tx_n_m", "plate_ty_n_m", "plate_tz_n_m"] {
            col(name);
        }
        assert_eq!(rows[2][col("step")], "2");
        assert_eq!(rows[2][col("converged")], "0");
        assert_eq!(rows[3][col("converged")], "1");
        assert_eq!(rows[2][col("cg_iterations")], "12");
        assert_eq!(rows[3][col("plate_fx_n")], "3");
        assert_eq!(rows[3][col("probe_fx_n")], "6");
        assert_eq!(rows[3][col("probe_ty_n_m")], "2e-9");
        assert_eq!(rows[1][col("plate_tz_n_m")], "nan");
        assert_eq!(rows[3][col("contact_nodes")], "7");
        assert_eq!(rows[3][col("removed_elements")], "2");
        assert_eq!(rows[1][col("rel_residual")].parse::<f64>().ok(), Some(1e-7));

        // A group missing from a later report leaves its fields empty.
        rs[1].reactions.truncate(1);
        let csv = steps_csv(&rs, &[]);
        let row: Vec<&str> = csv.lines().nth(2).expect("row 2").split(',').collect();
        assert_eq!(row.len(), 19 + 12);
        assert!(row[25..].iter().all(|f| f.is_empty()));

        assert_eq!(steps_csv(&[], &[]).lines().count(), 1);
    }

    #[test]
    fn json_round_trips_with_the_extra_fields() {
        let rs = reports(3);
        let json = steps_json(&rs, &[("contact_nodes", vec![1.0, 2.0, 3.0])]);
        let v: serde_json::Value = serde_json::from_str(&json).expect("valid JSON");
        let rows = v.as_array().expect("an array");
        assert_eq!(rows.len(), 3);
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(row["step"], i as u64 + 1);
            assert_eq!(row["contact_nodes"], (i + 1) as f64);
            assert_eq!(row["cg"]["iterations"], 11 + i as u64);
            assert_eq!(row["reactions"][0]["name"], "plate");
            assert_eq!(row["reactions"][1]["force_n"][0], 2.0 * (i + 1) as f64);
            assert!(row["reactions"][0]["torque_n_m"][2].is_null(), "NaN is written as null");
        }
        assert_eq!(rows[1]["phases"]["total_ms"], 6.0);
    }
}
