//! Wavefront OBJ, through tobj, with a line-by-line pass that names the line when tobj refuses a
//! file.

use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid, syntax, with_line};
use super::text::Lines;
use crate::Surface;

pub(super) fn read_obj(path: &Path, data: &[u8]) -> Result<Surface> {
    // The update is needed when another crate in the build turns on tobj's `merging` or
    // `reordering` features, which add fields.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        // Polygons come back whole (`face_arities`) and are split by ear clipping here: tobj's
        // fan folds a concave polygon over its outside.
        triangulate: false,
        ignore_points: true,
        ignore_lines: true,
        single_index: false,
        ..Default::default()
    };
    // tobj turns a polyline of three or more points into a face even with `ignore_lines`: blank
    // the line and point records first (kept as empty lines, so line numbers stay right).
    let filtered = without_lines_and_points(data);
    let data = filtered.as_deref().unwrap_or(data);
    let mut cursor = std::io::Cursor::new(data);
    let (models, _materials) = tobj::load_obj_buf(&mut cursor, &options, |_| Err(tobj::LoadError::OpenFileFailed))
        .map_err(|e| diagnose_obj(path, data).unwrap_or(ImportError::Obj { path: path.to_owned(), source: e }))?;
    let mut surface = Surface::default();
    // tobj gives each group (`g`, `o`) its own copy of the vertices it uses: a vertex that two
    // groups share is one vertex of the file, so the copies are joined again (by their exact
    // coordinates, which the copies keep) instead of cutting the surface along the groups.
    let mut seen: std::collections::HashMap<[u64; 3], u32> = std::collections::HashMap::new();
    for model in &models {
        let mesh = &model.mesh;
        if surface.vertices.len() + mesh.positions.len() / 3 > u32::MAX as usize {
            return Err(invalid(path, "vertices", format!("more than {} vertices", u32::MAX)));
        }
        let ids: Vec<u32> = mesh
            .positions
            .chunks_exact(3)
            .map(|p| {
                let p = [p[0], p[1], p[2]];
                if models.len() == 1 {
                    surface.vertices.push(p);
                    return surface.vertices.len() as u32 - 1;
                }
                *seen.entry(p.map(f64::to_bits)).or_insert_with(|| {
                    surface.vertices.push(p);
                    surface.vertices.len() as u32 - 1
                })
            })
            .collect();
        if mesh.face_arities.is_empty() {
            surface.triangles.extend(mesh.indices.chunks_exact(3).map(|t| [0, 1, 2].map(|k| ids[t[k] as usize])));
        } else {
            let mut start = 0usize;
            for (f, &arity) in mesh.face_arities.iter().enumerate() {
                let face: Vec<u32> =
                    mesh.indices[start..start + arity as usize].iter().map(|&i| ids[i as usize]).collect();
                start += arity as usize;
                let triangles = super::polygon::triangulate(&surface.vertices, &face).map_err(|what| {
                    let group =
                        if model.name.is_empty() { String::new() } else { format!(" of group '{}'", model.name) };
                    invalid(path, "face", format!("face {f}{group} ({arity} corners): {what}"))
                })?;
                surface.triangles.extend(triangles);
            }
        }
    }
    // tobj drops a face of one or two corners without a word: fewer faces than face lines means
    // one was dropped, and the line pass names it.
    let faces_read: usize = models
        .iter()
        .map(|m| if m.mesh.face_arities.is_empty() { m.mesh.indices.len() / 3 } else { m.mesh.face_arities.len() })
        .sum();
    if faces_read != face_lines(data)
        && let Some(e) = diagnose_obj(path, data)
    {
        return Err(e);
    }
    if surface.vertices.iter().any(|p| p.iter().any(|c| !c.is_finite())) {
        // tobj renumbers vertices: find the offending one in file order for the message.
        if let Some(e) = diagnose_obj(path, data) {
            return Err(e);
        }
    }
    Ok(surface)
}

/// The records that start with `f` (faces).
fn face_lines(data: &[u8]) -> usize {
    data.split(|&b| b == b'\n')
        .filter(|l| {
            let start = l.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(l.len());
            matches!(&l[start..], [b'f', w, ..] if w.is_ascii_whitespace())
        })
        .count()
}

/// Whether a record is a line (`l`) or point (`p`) element.
pub(super) fn is_line_or_point(line: &[u8]) -> Option<u8> {
    let start = line.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(line.len());
    let rest = &line[start..];
    match rest {
        [c @ (b'l' | b'p'), w, ..] if w.is_ascii_whitespace() => Some(*c),
        _ => None,
    }
}

/// The file with its line and point records blanked (`None`: it has none).
fn without_lines_and_points(data: &[u8]) -> Option<Vec<u8>> {
    if !data.split(|&b| b == b'\n').any(|l| is_line_or_point(l).is_some()) {
        return None;
    }
    let mut out = Vec::with_capacity(data.len());
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        if i > 0 {
            out.push(b'\n');
        }
        if is_line_or_point(line).is_none() {
            out.extend_from_slice(line);
        }
    }
    Some(out)
}

/// A line-by-line pass over an OBJ file that tobj refused (or that holds a non-finite vertex),
/// to name the line: vertex lines must hold three numbers, face indices must exist.
fn diagnose_obj(path: &Path, data: &[u8]) -> Option<ImportError> {
    let mut vertex_count: i64 = 0;
    let mut lines = Lines::new(data);
    while let Some((_, raw)) = lines.next_raw() {
        let start = raw.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(raw.len());
        if raw[start..].starts_with(b"v ") || raw[start..].starts_with(b"v\t") {
            vertex_count += 1;
        }
    }
    let mut lines = Lines::new(data);
    let mut vertex: i64 = 0;
    let mut face: usize = 0;
    loop {
        let record = match lines.next_record(path, Some(b'#')) {
            Ok(Some(r)) => r,
            Ok(None) => return None,
            Err(e) => return Some(e),
        };
        let mut r = record;
        match r.word() {
            Some("v") => {
                let at = format!("vertex {vertex}");
                vertex += 1;
                match r.point("three numbers x y z") {
                    Err(e) => return Some(e),
                    Ok(p) => {
                        if let Err(e) = check_finite(path, p, || with_line(at, Some(r.line))) {
                            return Some(e);
                        }
                    }
                }
                // After x y z: a weight w, a colour r g b, or both (numbers all).
                let expected = "x y z, optionally a weight w, a colour r g b, or w r g b (numbers)";
                let mut extra = 0;
                while let Some(w) = r.word() {
                    extra += 1;
                    if w.parse::<f64>().is_err() || extra > 4 {
                        return Some(syntax(path, r.line, expected, format!("{w:?}")));
                    }
                }
                if extra == 2 {
                    return Some(syntax(path, r.line, expected, "5 numbers".to_string()));
                }
            }
            Some("f") => {
                let mut corners = 0;
                while let Some(w) = r.word() {
                    corners += 1;
                    let first = w.split('/').next().unwrap_or_default();
                    // v, v/vt, v//vn or v/vt/vn: each index given a number.
                    let parts: Vec<&str> = w.split('/').collect();
                    let well_formed = parts.len() <= 3
                        && parts
                            .iter()
                            .enumerate()
                            .all(|(k, p)| p.parse::<i64>().is_ok() || (k == 1 && p.is_empty() && parts.len() == 3));
                    let Ok(i) =
                        first.parse::<i64>().map_err(|_| ()).and_then(|i| if well_formed { Ok(i) } else { Err(()) })
                    else {
                        return Some(syntax(
                            path,
                            r.line,
                            "a vertex index (v, v/vt, v//vn or v/vt/vn)",
                            format!("{w:?}"),
                        ));
                    };
                    let resolved = if i < 0 { vertex + i } else { i - 1 };
                    if i == 0 || resolved < 0 || resolved >= vertex_count {
                        return Some(ImportError::IndexOutOfRange {
                            path: path.to_owned(),
                            at: with_line(format!("face {face}"), Some(r.line)),
                            index: i,
                            expected: format!("a vertex index from 1 to {vertex_count} (or negative, relative)"),
                        });
                    }
                }
                if corners < 3 {
                    return Some(invalid(
                        path,
                        with_line(format!("face {face}"), Some(r.line)),
                        format!("{corners} corners; expected at least 3"),
                    ));
                }
                face += 1;
            }
            _ => {}
        }
    }
}
