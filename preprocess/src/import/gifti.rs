//! GIfTI (`.gii`): the first `NIFTI_INTENT_POINTSET` and `NIFTI_INTENT_TRIANGLE` arrays, in
//! ASCII, base64 or compressed base64 encoding.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid};
use super::limits::{check_count, max_decompressed_bytes};
use super::ply::PlyType;
use crate::Surface;

const INTENT_POINTSET: &str = "NIFTI_INTENT_POINTSET";
const INTENT_TRIANGLE: &str = "NIFTI_INTENT_TRIANGLE";

pub(super) fn read_gifti(path: &Path, data: &[u8], notes: &mut Vec<String>) -> Result<Surface> {
    let text = std::str::from_utf8(data)
        .map_err(|e| invalid(path, format!("byte {}", e.valid_up_to()), "not UTF-8 text; expected GIfTI XML"))?;
    let options = roxmltree::ParsingOptions { allow_dtd: true, ..Default::default() };
    let doc = roxmltree::Document::parse_with_options(text, options)
        .map_err(|e| invalid(path, format!("line {}", e.pos().row), format!("not well-formed XML ({e})")))?;
    let root = doc.root_element();
    if !root.has_tag_name("GIFTI") {
        return Err(invalid(path, "root element", format!("<{}>; expected <GIFTI>", root.tag_name().name())));
    }
    let mut coords = None;
    let mut tris = None;
    let mut transform = None;
    for (i, array) in root.children().filter(|n| n.has_tag_name("DataArray")).enumerate() {
        let at = format!("DataArray {i} (line {})", doc.text_pos_at(array.range().start).row);
        match array.attribute("Intent") {
            Some(INTENT_POINTSET) if coords.is_none() => {
                coords = Some(gifti_array(path, &at, array, false)?);
                transform = gifti_transform(path, &at, array)?;
            }
            Some(INTENT_TRIANGLE) if tris.is_none() => tris = Some(gifti_array(path, &at, array, true)?),
            _ => {}
        }
    }
    let Some((coords, coords_at)) = coords else {
        return Err(invalid(path, "GIFTI", format!("no DataArray with Intent {INTENT_POINTSET}; expected one")));
    };
    let Some((tris, tris_at)) = tris else {
        return Err(invalid(path, "GIFTI", format!("no DataArray with Intent {INTENT_TRIANGLE}; expected one")));
    };
    let mut vertices: Vec<[f64; 3]> = coords.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let transform_mirrors = transform.as_ref().is_some_and(|t| {
        super::determinant(std::array::from_fn(|r| [t.matrix[r][0], t.matrix[r][1], t.matrix[r][2]])) < 0.0
    });
    if let Some(t) = transform {
        for p in &mut vertices {
            let q = *p;
            *p = std::array::from_fn(|r| {
                t.matrix[r][0] * q[0] + t.matrix[r][1] * q[1] + t.matrix[r][2] * q[2] + t.matrix[r][3]
            });
        }
        notes.push(format!(
            "{}: the point set's CoordinateSystemTransformMatrix (from {} to {}) was applied: coordinates are in {}",
            path.display(),
            t.from,
            t.to,
            t.to
        ));
    }
    // A mirroring transform turns the surface inside out: the triangles are wound the other way
    // with it, so that faces the file wound outward stay outward.
    let mirrored = transform_mirrors;
    for (k, p) in vertices.iter().enumerate() {
        check_finite(path, *p, || format!("vertex {k} of {coords_at}"))?;
    }
    let n = vertices.len();
    if n == 0 {
        return Err(ImportError::Empty { path: path.to_owned(), what: "vertices" });
    }
    let mut triangles = Vec::with_capacity(tris.len() / 3);
    for (t, c) in tris.chunks_exact(3).enumerate() {
        let mut tri = [0u32; 3];
        for (slot, &v) in tri.iter_mut().zip(c) {
            if !(v >= 0.0 && v < n as f64) {
                return Err(ImportError::IndexOutOfRange {
                    path: path.to_owned(),
                    at: format!("triangle {t} of {tris_at}"),
                    index: v as i64,
                    expected: format!("a vertex index from 0 to {}", n as i64 - 1),
                });
            }
            *slot = v as u32;
        }
        if mirrored {
            tri.swap(1, 2);
        }
        triangles.push(tri);
    }
    if mirrored {
        notes.push(format!(
            "{}: the transform mirrors space (its determinant is negative): the triangles' winding was reversed with it",
            path.display()
        ));
    }
    Ok(Surface { vertices, triangles })
}

/// A point set's coordinate transform that is not the identity.
struct Transform {
    /// Row-major 4 x 4 (the last row 0 0 0 1).
    matrix: [[f64; 4]; 4],
    /// `DataSpace`.
    from: String,
    /// `TransformedSpace`.
    to: String,
}

/// The first `CoordinateSystemTransformMatrix` of `array`: `None` when there is none or it is
/// the identity; refused when it is not an affine 4 x 4 of finite numbers.
fn gifti_transform(path: &Path, at: &str, array: roxmltree::Node) -> Result<Option<Transform>> {
    let Some(m) = array.children().find(|n| n.has_tag_name("CoordinateSystemTransformMatrix")) else {
        return Ok(None);
    };
    let at = format!("{at}: CoordinateSystemTransformMatrix");
    let text_of = |name: &str| {
        m.children()
            .find(|n| n.has_tag_name(name))
            .map(|n| n.children().filter_map(|c| c.text()).collect::<String>().trim().to_owned())
    };
    let data = text_of("MatrixData").ok_or_else(|| invalid(path, &at, "no <MatrixData>; expected 16 numbers"))?;
    let values: Vec<f64> = data
        .split_ascii_whitespace()
        .map(|w| w.parse::<f64>().map_err(|_| invalid(path, &at, format!("{w:?} in <MatrixData>; expected a number"))))
        .collect::<Result<_>>()?;
    if values.len() != 16 || values.iter().any(|v| !v.is_finite()) {
        return Err(invalid(path, &at, format!("{} values in <MatrixData>; expected 16 finite numbers", values.len())));
    }
    let matrix: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|c| values[4 * r + c]));
    if matrix[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(invalid(path, &at, format!("last row {:?}; expected 0 0 0 1 (an affine transform)", matrix[3])));
    }
    if let Some(why) = super::unusable_axes(std::array::from_fn(|r| [matrix[r][0], matrix[r][1], matrix[r][2]])) {
        return Err(invalid(path, &at, format!("{:?} {why}; expected an invertible affine transform", &matrix[..3])));
    }
    let identity = (0..3).all(|r| (0..4).all(|c| matrix[r][c] == if r == c { 1.0 } else { 0.0 }));
    if identity {
        return Ok(None);
    }
    let from = text_of("DataSpace").filter(|s| !s.is_empty()).unwrap_or_else(|| "an unnamed space".into());
    let to = text_of("TransformedSpace").filter(|s| !s.is_empty()).unwrap_or_else(|| "an unnamed space".into());
    Ok(Some(Transform { matrix, from, to }))
}

/// One N x 3 GIfTI array as row-major f64 values, and its description for messages.
fn gifti_array(path: &Path, at: &str, array: roxmltree::Node, integer: bool) -> Result<(Vec<f64>, String)> {
    let attr = |name: &str| array.attribute(name);
    let bad = |problem: String| invalid(path, at, problem);
    let dims: usize = attr("Dimensionality")
        .unwrap_or("2")
        .trim()
        .parse()
        .map_err(|_| bad("Dimensionality is not a number; expected 2".into()))?;
    let dim = |k: usize| -> Result<u64> {
        let name = format!("Dim{k}");
        attr(&name)
            .ok_or_else(|| bad(format!("no {name} attribute; expected one")))?
            .trim()
            .parse()
            .map_err(|_| bad(format!("{name} is not a count")))
    };
    let rows = dim(0)?;
    let cols = if dims >= 2 { dim(1)? } else { 0 };
    if dims != 2 || cols != 3 {
        return Err(bad(format!("shape with Dimensionality {dims} and Dim1 {cols}; expected an N x 3 array")));
    }
    let (ty, size) = match attr("DataType").unwrap_or("") {
        "NIFTI_TYPE_FLOAT32" if !integer => (PlyType::F32, 4),
        "NIFTI_TYPE_FLOAT64" if !integer => (PlyType::F64, 8),
        "NIFTI_TYPE_INT32" => (PlyType::I32, 4),
        "NIFTI_TYPE_UINT32" => (PlyType::U32, 4),
        other => {
            let expected = if integer {
                "NIFTI_TYPE_INT32 or NIFTI_TYPE_UINT32"
            } else {
                "NIFTI_TYPE_FLOAT32, FLOAT64, INT32 or UINT32"
            };
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("{at}: DataType {other:?}"),
                instead: format!("expected {expected}"),
            });
        }
    };
    let column_major = match attr("ArrayIndexingOrder").unwrap_or("RowMajorOrder") {
        "RowMajorOrder" => false,
        "ColumnMajorOrder" => true,
        other => return Err(bad(format!("ArrayIndexingOrder {other:?}; expected RowMajorOrder or ColumnMajorOrder"))),
    };
    let count = rows.saturating_mul(3);
    let data_node = array
        .children()
        .find(|n| n.has_tag_name("Data"))
        .ok_or_else(|| bad("no <Data> element; expected one".into()))?;
    let text: Cow<str> = {
        let mut parts = data_node.children().filter_map(|n| n.text());
        match (parts.next(), parts.next()) {
            (None, _) => Cow::Borrowed(""),
            (Some(a), None) => Cow::Borrowed(a),
            (Some(a), Some(b)) => Cow::Owned(std::iter::once(a).chain(std::iter::once(b)).chain(parts).collect()),
        }
    };
    let encoding = attr("Encoding").unwrap_or("");
    let mut values = Vec::new();
    match encoding {
        "ASCII" => {
            check_count(path, || format!("{at}: Dim0 x Dim1"), count, 2, text.len() as u64)?;
            values.reserve(count as usize);
            for w in text.split_ascii_whitespace() {
                let v: f64 = w.parse().map_err(|_| bad(format!("{w:?} in <Data>; expected a number")))?;
                if values.len() as u64 >= count {
                    return Err(bad(format!(
                        "more than Dim0 x Dim1 = {count} values in <Data>; expected exactly that many"
                    )));
                }
                values.push(v);
            }
        }
        "Base64Binary" | "GZipBase64Binary" => {
            // Both byte orders are valid GIfTI; a missing attribute reads as little-endian (what
            // every writer seen uses).
            let big = match attr("Endian").unwrap_or("LittleEndian") {
                "LittleEndian" => false,
                "BigEndian" => true,
                other => return Err(bad(format!("Endian {other:?}; expected LittleEndian or BigEndian"))),
            };
            let compact: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
            let needed = count.saturating_mul(size);
            let decoded_max = compact.len() as u64 / 4 * 3 + 3;
            if encoding == "Base64Binary" {
                check_count(path, || format!("{at}: Dim0 x Dim1"), count, size, decoded_max)?;
            } else if needed > max_decompressed_bytes() {
                check_count(path, || format!("{at}: Dim0 x Dim1"), count, size, max_decompressed_bytes())?;
            }
            let engine = super::base64_engine();
            let raw =
                base64::Engine::decode(&engine, &compact).map_err(|e| bad(format!("<Data> is not base64 ({e})")))?;
            let bytes = if encoding == "GZipBase64Binary" {
                let mut out = Vec::new();
                let limited = needed.saturating_add(1);
                let result = if raw.starts_with(&[0x1f, 0x8b]) {
                    flate2::read::MultiGzDecoder::new(raw.as_slice()).take(limited).read_to_end(&mut out)
                } else {
                    flate2::read::ZlibDecoder::new(raw.as_slice()).take(limited).read_to_end(&mut out)
                };
                result.map_err(|e| bad(format!("<Data> does not decompress ({e}); expected zlib or gzip data")))?;
                out
            } else {
                raw
            };
            if bytes.len() as u64 != needed {
                return Err(bad(format!(
                    "<Data> holds {}{} bytes; expected Dim0 x 3 x {size} = {needed}",
                    bytes.len(),
                    if bytes.len() as u64 > needed { " or more" } else { "" }
                )));
            }
            values.reserve(count as usize);
            values.extend(bytes.chunks_exact(size as usize).map(|b| ty.decode(b, big)));
        }
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("{at}: Encoding {other:?}"),
                instead: "expected ASCII, Base64Binary or GZipBase64Binary".into(),
            });
        }
    }
    if values.len() as u64 != count {
        return Err(bad(format!("{} values in <Data>; expected Dim0 x Dim1 = {count}", values.len())));
    }
    if column_major {
        let n = rows as usize;
        let mut row_major = Vec::with_capacity(values.len());
        for i in 0..n {
            row_major.extend([values[i], values[n + i], values[2 * n + i]]);
        }
        values = row_major;
    }
    Ok((values, at.to_owned()))
}
