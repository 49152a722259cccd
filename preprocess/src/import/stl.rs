//! STL, binary or ASCII (told apart by size and content), indexed by merging identical corners.

use std::collections::HashMap;
use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid, syntax, with_line};
use super::text::Lines;
use crate::Surface;

pub(super) fn read_stl(path: &Path, data: &[u8], notes: &mut Vec<String>) -> Result<Surface> {
    let binary_size_matches = data.len() >= 84 && {
        let n = u64::from(u32::from_le_bytes([data[80], data[81], data[82], data[83]]));
        84 + 50 * n == data.len() as u64
    };
    let soup = if binary_size_matches || !looks_ascii(data) {
        read_stl_binary(path, data, notes)?
    } else {
        read_stl_ascii(path, data)?
    };
    Ok(merge_identical(soup))
}

/// Whether `data` reads as ASCII STL: its first word is `solid` (any case) and it holds no NUL
/// byte (a binary STL's header may start with `solid` too; its numbers hold zero bytes).
pub(super) fn looks_ascii(data: &[u8]) -> bool {
    let first_word = data.iter().position(|b| !b.is_ascii_whitespace()).map(|i| &data[i..]).unwrap_or_default();
    first_word.len() >= 5 && first_word[..5].eq_ignore_ascii_case(b"solid") && !data.contains(&0)
}

/// Binary STL: 80-byte header, u32 triangle count, then per triangle a normal, three corners
/// (f32 little-endian) and a u16 attribute.
fn read_stl_binary(path: &Path, data: &[u8], notes: &mut Vec<String>) -> Result<Vec<[[f64; 3]; 3]>> {
    if data.len() < 84 {
        return Err(ImportError::Truncated {
            path: path.to_owned(),
            what: "a binary STL header (80 bytes and a triangle count)".into(),
            needed: 84,
            available: data.len() as u64,
        });
    }
    let n = u64::from(u32::from_le_bytes([data[80], data[81], data[82], data[83]]));
    let needed = 84 + 50 * n;
    if needed > data.len() as u64 {
        return Err(ImportError::Truncated {
            path: path.to_owned(),
            what: format!("the {n} triangles the binary STL header announces"),
            needed,
            available: data.len() as u64,
        });
    }
    // Bytes past the announced triangles are left out, and said (a count written short leaves
    // triangles unread; they were dropped without a word).
    let extra = data.len() as u64 - needed;
    if extra > 0 {
        let records =
            if extra.is_multiple_of(50) { format!(": {} more triangle records?", extra / 50) } else { String::new() };
        notes.push(format!(
            "{}: {extra} bytes after the {n} triangles the binary STL header announces were left out{records}",
            path.display()
        ));
    }
    let f = |b: &[u8], k: usize| f64::from(f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]]));
    let mut soup = Vec::with_capacity(n as usize);
    for (t, rec) in data[84..needed as usize].chunks_exact(50).enumerate() {
        let mut tri = [[0.0; 3]; 3];
        for (c, corner) in tri.iter_mut().enumerate() {
            *corner = [f(rec, 3 + 3 * c), f(rec, 4 + 3 * c), f(rec, 5 + 3 * c)];
            check_finite(path, *corner, || format!("vertex {c} of triangle {t}"))?;
        }
        soup.push(tri);
    }
    Ok(soup)
}

fn read_stl_ascii(path: &Path, data: &[u8]) -> Result<Vec<[[f64; 3]; 3]>> {
    let mut lines = Lines::new(data);
    let mut soup = Vec::new();
    let mut corners: Vec<[f64; 3]> = Vec::new();
    let (mut in_facet, mut in_loop) = (false, false);
    let mut facet = 0usize;
    while let Some(mut r) = lines.next_record(path, None)? {
        let Some(word) = r.word() else { continue };
        let keyword = word.to_ascii_lowercase();
        let misplaced = |expected: &str| syntax(path, r.line, expected, format!("{word:?}"));
        match keyword.as_str() {
            "solid" | "endsolid" if !in_facet => {}
            "facet" if !in_facet => in_facet = true,
            "outer" if in_facet && !in_loop => {
                r.expect_keyword("loop")?;
                in_loop = true;
                corners.clear();
            }
            "vertex" if in_loop => {
                let p = r.point("three numbers x y z")?;
                let c = corners.len();
                check_finite(path, p, || with_line(format!("vertex {c} of facet {facet}"), Some(r.line)))?;
                corners.push(p);
            }
            "endloop" if in_loop => {
                if corners.len() < 3 {
                    return Err(invalid(
                        path,
                        with_line(format!("facet {facet}"), Some(r.line)),
                        format!("{} corners; expected 3", corners.len()),
                    ));
                }
                for k in 1..corners.len() - 1 {
                    soup.push([corners[0], corners[k], corners[k + 1]]);
                }
                in_loop = false;
            }
            "endfacet" if in_facet && !in_loop => {
                in_facet = false;
                facet += 1;
            }
            _ if in_loop => return Err(misplaced("\"vertex\" or \"endloop\"")),
            _ if in_facet => return Err(misplaced("\"outer loop\" or \"endfacet\"")),
            _ => return Err(misplaced("\"solid\", \"facet\" or \"endsolid\"")),
        }
    }
    if in_facet {
        return Err(syntax(path, lines.line + 1, "\"endfacet\"", "the end of the file"));
    }
    Ok(soup)
}

/// Indexes a triangle soup, merging corners whose positions are bit-for-bit equal (after
/// treating -0 as 0).
fn merge_identical(soup: Vec<[[f64; 3]; 3]>) -> Surface {
    let mut index: HashMap<[u64; 3], u32> = HashMap::with_capacity(soup.len() / 2 + 1);
    let mut surface =
        Surface { vertices: Vec::with_capacity(soup.len() / 2 + 1), triangles: Vec::with_capacity(soup.len()) };
    for tri in soup {
        let t = tri.map(|p| {
            let key = p.map(|c| (c + 0.0).to_bits());
            *index.entry(key).or_insert_with(|| {
                surface.vertices.push(p.map(|c| c + 0.0));
                (surface.vertices.len() - 1) as u32
            })
        });
        surface.triangles.push(t);
    }
    surface
}
