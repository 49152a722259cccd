//! FreeSurfer's binary triangle surface (`lh.pial`, `lh.white`, `rh.smoothwm`, ...), the format
//! `mris_convert` reads and writes:
//!
//! ```text
//! 3 bytes    magic FF FF FE (triangle file)
//! ...        a comment ("created by ... on ...") ended by two newlines
//! 4 + 4      vertex count, face count: int32, big-endian
//! 12 n       vertices: 3 float32 each, big-endian, millimetres in FreeSurfer's surface RAS
//!            ("tkregister" coordinates)
//! 12 f       faces: 3 int32 each, big-endian, indices from 0
//! ...        optional tags: the volume geometry (tag 20, then `valid = 1`, ..., `cras = x y z`)
//! ```
//!
//! Coordinates are millimetres in scanner RAS where the file has its volume geometry (the tag
//! after the faces, whose `cras` is added to the stored surface RAS, so that the surface lines up
//! with the volume's own affine, `aseg.mgz`'s), else as stored in surface RAS; a note says which.
//! The older quadrangle format (magic FF FF FF) is refused with a message saying how to convert
//! it.

use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid};
use super::limits::check_count;
use crate::Surface;

/// A triangle file's magic number.
pub(super) const MAGIC: [u8; 3] = [0xFF, 0xFF, 0xFE];
/// The quadrangle format's magic number.
const QUAD_MAGIC: [u8; 3] = [0xFF, 0xFF, 0xFF];

/// Whether `data` starts like a FreeSurfer surface (either format).
pub(super) fn looks_like(data: &[u8]) -> bool {
    data.starts_with(&MAGIC) || data.starts_with(&QUAD_MAGIC)
}

pub(super) fn read_freesurfer(path: &Path, data: &[u8], notes: &mut Vec<String>) -> Result<Surface> {
    if data.starts_with(&QUAD_MAGIC) {
        return Err(ImportError::Unsupported {
            path: path.to_owned(),
            what: "FreeSurfer's quadrangle surface format (magic FF FF FF)".into(),
            instead: "expected the triangle format (magic FF FF FE): convert with `mris_convert in out`".into(),
        });
    }
    if !data.starts_with(&MAGIC) {
        return Err(invalid(path, "magic number", "expected FF FF FE (a FreeSurfer triangle surface)"));
    }
    let comment_end = data[3..]
        .windows(2)
        .position(|w| w == b"\n\n")
        .map(|i| 3 + i + 2)
        .ok_or_else(|| invalid(path, "header", "no end of the creation comment (two newlines); expected one"))?;
    let at = |what: &str, start: usize, len: usize| -> Result<&[u8]> {
        data.get(start..start + len).ok_or_else(|| ImportError::Truncated {
            what: what.into(),
            needed: (start + len) as u64,
            available: data.len() as u64,
            path: path.to_owned(),
        })
    };
    let count = |bytes: &[u8], what: &str| -> Result<u64> {
        let v = i32::from_be_bytes(bytes.try_into().expect("4 bytes"));
        u64::try_from(v).map_err(|_| invalid(path, what, format!("{v}; expected a count >= 0")))
    };
    let nv = count(at("the vertex count", comment_end, 4)?, "vertex count")?;
    let nf = count(at("the face count", comment_end + 4, 4)?, "face count")?;
    if nv == 0 {
        return Err(ImportError::Empty { path: path.to_owned(), what: "vertices" });
    }
    let body = comment_end + 8;
    let rest = (data.len() - body.min(data.len())) as u64;
    check_count(path, || "the vertex count".into(), nv, 12, rest)?;
    check_count(path, || "the face count".into(), nf, 12, rest.saturating_sub(12 * nv))?;
    let verts = at("the vertices", body, 12 * nv as usize)?;
    let faces = at("the faces", body + 12 * nv as usize, 12 * nf as usize)?;
    let f32_at = |b: &[u8], k: usize| f32::from_be_bytes(b[4 * k..4 * k + 4].try_into().expect("4 bytes"));
    let mut vertices = Vec::with_capacity(nv as usize);
    for (i, v) in verts.chunks_exact(12).enumerate() {
        let p = [f64::from(f32_at(v, 0)), f64::from(f32_at(v, 1)), f64::from(f32_at(v, 2))];
        check_finite(path, p, || format!("vertex {i}"))?;
        vertices.push(p);
    }
    let mut triangles = Vec::with_capacity(nf as usize);
    for (f, t) in faces.chunks_exact(12).enumerate() {
        let mut tri = [0u32; 3];
        for (k, slot) in tri.iter_mut().enumerate() {
            let i = i32::from_be_bytes(t[4 * k..4 * k + 4].try_into().expect("4 bytes"));
            *slot = u32::try_from(i).ok().filter(|&i| (i as u64) < nv).ok_or_else(|| ImportError::IndexOutOfRange {
                path: path.to_owned(),
                at: format!("face {f}"),
                index: i64::from(i),
                expected: format!("a vertex index from 0 to {}", nv as i64 - 1),
            })?;
        }
        triangles.push(tri);
    }
    // The volume geometry after the faces: its centre (c_ras) moves surface RAS to scanner RAS.
    let tail = data.get(body + 12 * (nv + nf) as usize..).unwrap_or_default();
    match volume_centre(tail) {
        Some(c) => {
            if c != [0.0; 3] {
                for p in &mut vertices {
                    for k in 0..3 {
                        p[k] += c[k];
                    }
                }
            }
            notes.push(format!(
                "{}: the volume geometry's c_ras {c:?} was added: coordinates are scanner RAS (as the volume's affine, aseg.mgz's, gives them), not FreeSurfer's surface RAS",
                path.display()
            ));
        }
        None => notes.push(format!(
            "{}: no volume geometry after the faces: coordinates are FreeSurfer's surface RAS (tkregister), offset from scanner RAS (aseg.mgz's) by the volume's c_ras, which the file does not give",
            path.display()
        )),
    }
    Ok(Surface { vertices, triangles })
}

/// The `cras` of the volume-geometry tag FreeSurfer writes after the faces (tag 20, alone or as
/// `2 0 20`, then `key = value` lines), when it is marked valid and holds three finite numbers.
fn volume_centre(tail: &[u8]) -> Option<[f64; 3]> {
    let text = if tail.starts_with(&[0, 0, 0, 20]) {
        &tail[4..]
    } else if tail.starts_with(&[0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 20]) {
        &tail[12..]
    } else {
        return None;
    };
    let text = String::from_utf8_lossy(&text[..text.len().min(4096)]);
    let mut valid = false;
    let mut cras = None;
    for line in text.lines() {
        let Some((key, value)) = line.split_once('=') else { continue };
        let value = value.split('#').next().unwrap_or_default().trim();
        match key.trim() {
            "valid" => valid = value == "1",
            "cras" => {
                let v: Vec<f64> = value.split_whitespace().filter_map(|w| w.parse().ok()).collect();
                cras = (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]]);
            }
            _ => {}
        }
    }
    cras.filter(|_| valid)
}
