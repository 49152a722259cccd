//! PLY, ASCII or binary (little- or big-endian): the header's elements and properties, then the
//! `vertex` positions and the `face` index lists (split into triangles by ear clipping). [`PlyType`] also
//! decodes GIfTI's binary arrays.

use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid, syntax, with_line};
use super::limits::check_count;
use super::text::{Lines, Record};
use crate::Surface;

/// A PLY scalar type (GIfTI's array types are among them; VTU's 64-bit integers are read with
/// it too, though PLY has none).
#[derive(Clone, Copy, Debug)]
pub(super) enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl PlyType {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    pub(super) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

    /// The value at the start of `b`, big-endian if `big`.
    pub(super) fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }
            }};
        }
        match self {
            Self::I8 => f64::from(b[0] as i8),
            Self::U8 => f64::from(b[0]),
            Self::I16 => f64::from(get!(i16, 2)),
            Self::U16 => f64::from(get!(u16, 2)),
            Self::I32 => f64::from(get!(i32, 4)),
            Self::U32 => f64::from(get!(u32, 4)),
            // Exact below 2^53: indices and region ids, not the full 64-bit range.
            Self::I64 => get!(i64, 8) as f64,
            Self::U64 => get!(u64, 8) as f64,
            Self::F32 => f64::from(get!(f32, 4)),
            Self::F64 => get!(f64, 8),
        }
    }

    /// The values an integer type holds (`None` for the float types).
    fn integer_range(self) -> Option<(f64, f64)> {
        Some(match self {
            Self::I8 => (f64::from(i8::MIN), f64::from(i8::MAX)),
            Self::U8 => (0.0, f64::from(u8::MAX)),
            Self::I16 => (f64::from(i16::MIN), f64::from(i16::MAX)),
            Self::U16 => (0.0, f64::from(u16::MAX)),
            Self::I32 => (f64::from(i32::MIN), f64::from(i32::MAX)),
            Self::U32 => (0.0, f64::from(u32::MAX)),
            Self::I64 => (i64::MIN as f64, i64::MAX as f64),
            Self::U64 => (0.0, u64::MAX as f64),
            Self::F32 | Self::F64 => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::I64 => "int64",
            Self::U64 => "uint64",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum PlyProperty {
    Scalar(PlyType),
    List(PlyType, PlyType),
}

struct PlyElement {
    name: String,
    count: u64,
    properties: Vec<(String, PlyProperty)>,
    /// The header line of the element and of each property.
    line: usize,
    property_lines: Vec<usize>,
}

#[derive(Clone, Copy, PartialEq)]
enum PlyFormat {
    Ascii,
    Binary { big: bool },
}

/// Where PLY values come from: words of the ASCII body, or bytes of the binary one.
enum PlyBody<'a> {
    Ascii { lines: Lines<'a>, record: Option<Record<'a>>, line_offset: usize },
    Binary { data: &'a [u8], pos: usize, big: bool, header_len: usize },
}

impl<'a> PlyBody<'a> {
    /// The next value, of type `ty`. An ASCII value the reader uses (`used`: a coordinate, an
    /// index or a list's length) must be one `ty` holds, as a binary file's could only be: `300`
    /// for a `uchar` is a header that does not describe its body.
    fn value(&mut self, path: &'a Path, ty: PlyType, used: bool, what: &dyn Fn() -> String) -> Result<f64> {
        match self {
            PlyBody::Ascii { lines, record, line_offset } => loop {
                if let Some(r) = record
                    && let Some(w) = r.word()
                {
                    let line = r.line + *line_offset;
                    let v = w
                        .parse::<f64>()
                        .map_err(|_| syntax(path, line, format!("a number for {}", what()), format!("{w:?}")))?;
                    if used
                        && let Some((lo, hi)) = ty.integer_range()
                        && !(v.fract() == 0.0 && (lo..=hi).contains(&v))
                    {
                        return Err(syntax(
                            path,
                            line,
                            format!(
                                "a whole number from {lo} to {hi} for {} (the header declares it {})",
                                what(),
                                ty.name()
                            ),
                            format!("{w:?}"),
                        ));
                    }
                    return Ok(v);
                }
                *record = lines.next_record(path, None)?;
                if record.is_none() {
                    return Err(syntax(
                        path,
                        lines.line + *line_offset + 1,
                        format!("a number for {}", what()),
                        "the end of the file",
                    ));
                }
            },
            PlyBody::Binary { data, pos, big, header_len } => {
                let size = ty.size();
                if *pos + size > data.len() {
                    return Err(ImportError::Truncated {
                        path: path.to_owned(),
                        what: what(),
                        needed: (*header_len + *pos + size) as u64,
                        available: (*header_len + data.len()) as u64,
                    });
                }
                let v = ty.decode(&data[*pos..], *big);
                *pos += size;
                Ok(v)
            }
        }
    }

    fn line(&self) -> Option<usize> {
        match self {
            PlyBody::Ascii { record: Some(r), line_offset, .. } => Some(r.line + line_offset),
            _ => None,
        }
    }

    /// Before reading `n` values of `ty`: are there that many bytes (binary)?
    fn check_room(&self, path: &Path, n: u64, ty: PlyType, what: &dyn Fn() -> String) -> Result<()> {
        if let PlyBody::Binary { data, pos, header_len, .. } = self {
            let needed = n.saturating_mul(ty.size() as u64);
            let left = (data.len() - *pos) as u64;
            if needed > left {
                return Err(ImportError::Truncated {
                    path: path.to_owned(),
                    what: what(),
                    needed: (*header_len + *pos) as u64 + needed,
                    available: (*header_len + data.len()) as u64,
                });
            }
        }
        Ok(())
    }
}

pub(super) fn read_ply(path: &Path, data: &[u8], notes: &mut Vec<String>) -> Result<Surface> {
    let mut lines = Lines::new(data);
    let first = lines.expect_record(path, None, "\"ply\"")?;
    let mut first_words = first.tokens;
    if first_words.next() != Some("ply") || first_words.next().is_some() {
        return Err(syntax(path, first.line, "\"ply\"", "something else"));
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    loop {
        let mut r = lines.expect_record(path, None, "\"end_header\"")?;
        let line = r.line;
        match r.expect_word("a header keyword")? {
            "format" => {
                format = Some(match r.expect_word("ascii, binary_little_endian or binary_big_endian")? {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::Binary { big: false },
                    "binary_big_endian" => PlyFormat::Binary { big: true },
                    other => {
                        return Err(syntax(
                            path,
                            line,
                            "ascii, binary_little_endian or binary_big_endian",
                            format!("{other:?}"),
                        ));
                    }
                });
            }
            "comment" | "obj_info" => {}
            "element" => {
                let name = r.expect_word("an element name")?.to_owned();
                let count = r.u64("an element count")?;
                // A second vertex element would replace the first's positions, a second face
                // element index into which of them? Neither has one reading.
                if let Some(first) = elements.iter().find(|e| e.name == name && (name == "vertex" || name == "face")) {
                    return Err(syntax(
                        path,
                        line,
                        format!("one \"{name}\" element (the first is on line {})", first.line),
                        format!("a second \"element {name}\""),
                    ));
                }
                elements.push(PlyElement { name, count, properties: Vec::new(), line, property_lines: Vec::new() });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(syntax(path, line, "\"element\" before \"property\"", "\"property\""));
                };
                let ty_word = r.expect_word("a property type")?;
                let ty = |w: &str| {
                    PlyType::parse(w).ok_or_else(|| {
                        syntax(
                            path,
                            line,
                            "a PLY type (char, uchar, short, ushort, int, uint, float, double)",
                            format!("{w:?}"),
                        )
                    })
                };
                let property = if ty_word == "list" {
                    let count_ty = ty(r.expect_word("a list count type")?)?;
                    let item_ty = ty(r.expect_word("a list item type")?)?;
                    PlyProperty::List(count_ty, item_ty)
                } else {
                    PlyProperty::Scalar(ty(ty_word)?)
                };
                let name = r.expect_word("a property name")?;
                // Two `x` properties of a vertex: which is the coordinate? (A name the reader
                // does not use may repeat: some point-cloud tools write several `scalar_*`.)
                let used = |n: &str| match element.name.as_str() {
                    "vertex" => matches!(n, "x" | "y" | "z"),
                    "face" => matches!(n, "vertex_indices" | "vertex_index"),
                    _ => false,
                };
                let face_list = |n: &str| element.name == "face" && matches!(n, "vertex_indices" | "vertex_index");
                if used(name)
                    && let Some(k) =
                        element.properties.iter().position(|(n, _)| n == name || (face_list(n) && face_list(name)))
                {
                    return Err(syntax(
                        path,
                        line,
                        format!(
                            "one \"{}\" property of element \"{}\" (the first is on line {})",
                            element.properties[k].0, element.name, element.property_lines[k]
                        ),
                        format!("\"{name}\" as well"),
                    ));
                }
                element.properties.push((name.to_owned(), property));
                element.property_lines.push(line);
            }
            "end_header" => break,
            other => {
                return Err(syntax(
                    path,
                    line,
                    "format, comment, element, property or end_header",
                    format!("{other:?}"),
                ));
            }
        }
    }
    let header_lines = lines.line;
    let header_len = lines.pos;
    let body_data = &data[header_len..];
    let Some(format) = format else {
        return Err(invalid(path, "header", "no \"format\" line; expected one"));
    };
    // Check every count against the size of the body before allocating anything.
    let mut min_total: u64 = 0;
    for e in &elements {
        let min_each: u64 = match format {
            PlyFormat::Ascii => 2 * e.properties.len() as u64,
            PlyFormat::Binary { .. } => e
                .properties
                .iter()
                .map(|(_, p)| match p {
                    PlyProperty::Scalar(t) | PlyProperty::List(t, _) => t.size() as u64,
                })
                .sum(),
        };
        let available = (body_data.len() as u64).saturating_sub(min_total);
        check_count(path, || format!("element {:?}", e.name), e.count, min_each, available)?;
        min_total = min_total.saturating_add(e.count.saturating_mul(min_each.max(1)));
    }
    let mut body = match format {
        PlyFormat::Ascii => PlyBody::Ascii { lines: Lines::new(body_data), record: None, line_offset: header_lines },
        PlyFormat::Binary { big } => PlyBody::Binary { data: body_data, pos: 0, big, header_len },
    };
    let mut vertices: Option<Vec<[f64; 3]>> = None;
    // Faces as read: their corners (flat) and corner counts, split after the vertices are known.
    let mut corners: Vec<u32> = Vec::new();
    let mut arities: Vec<u32> = Vec::new();
    let mut face_ids: Vec<u64> = Vec::new();
    let mut saw_faces = false;
    let mut list: Vec<f64> = Vec::new();
    for e in &elements {
        let find = |n: &str| e.properties.iter().position(|(name, p)| name == n && matches!(p, PlyProperty::Scalar(_)));
        let xyz = if e.name == "vertex" {
            match (find("x"), find("y"), find("z")) {
                (Some(x), Some(y), Some(z)) => Some([x, y, z]),
                _ => return Err(invalid(path, "element \"vertex\"", "no x, y and z properties; expected all three")),
            }
        } else {
            None
        };
        let face_list = if e.name == "face" {
            let l = e.properties.iter().position(|(name, p)| {
                (name == "vertex_indices" || name == "vertex_index") && matches!(p, PlyProperty::List(..))
            });
            if l.is_none() {
                return Err(invalid(path, "element \"face\"", "no list property vertex_indices; expected one"));
            }
            saw_faces = true;
            l
        } else {
            None
        };
        let mut verts = Vec::with_capacity(if xyz.is_some() { e.count as usize } else { 0 });
        for item in 0..e.count {
            let mut p = [0.0; 3];
            let mut item_line = None;
            for (k, (name, property)) in e.properties.iter().enumerate() {
                let what = || format!("property {name:?} of {} {item}", e.name);
                match *property {
                    PlyProperty::Scalar(ty) => {
                        let axis = xyz.and_then(|xyz| xyz.iter().position(|&a| a == k));
                        let v = body.value(path, ty, axis.is_some(), &what)?;
                        item_line = item_line.or(body.line());
                        if let Some(axis) = axis {
                            p[axis] = v;
                        }
                    }
                    PlyProperty::List(count_ty, item_ty) => {
                        let n = body.value(path, count_ty, true, &what)?;
                        item_line = item_line.or(body.line());
                        if !(n >= 0.0 && n.fract() == 0.0) {
                            return Err(invalid(
                                path,
                                with_line(what(), body.line()),
                                format!("list length {n}; expected a count"),
                            ));
                        }
                        let n = n as u64;
                        body.check_room(path, n, item_ty, &what)?;
                        let keep = face_list == Some(k);
                        list.clear();
                        for _ in 0..n {
                            let v = body.value(path, item_ty, keep, &what)?;
                            if keep {
                                list.push(v);
                            }
                        }
                        if keep {
                            let at = || with_line(format!("face {item}"), item_line);
                            if list.len() < 3 {
                                return Err(invalid(
                                    path,
                                    at(),
                                    format!("{} corners; expected at least 3", list.len()),
                                ));
                            }
                            let nv = vertices.as_ref().map(Vec::len);
                            let to_index = |v: f64| -> Result<u32> {
                                let ok = v.fract() == 0.0
                                    && v >= 0.0
                                    && nv.map_or(v <= f64::from(u32::MAX), |nv| v < nv as f64);
                                if ok {
                                    Ok(v as u32)
                                } else {
                                    Err(ImportError::IndexOutOfRange {
                                        path: path.to_owned(),
                                        at: at(),
                                        index: v as i64,
                                        expected: match nv {
                                            Some(nv) => format!("a vertex index from 0 to {}", nv as i64 - 1),
                                            None => "a vertex index".into(),
                                        },
                                    })
                                }
                            };
                            for &v in &list {
                                corners.push(to_index(v)?);
                            }
                            arities.push(list.len() as u32);
                            face_ids.push(item);
                        }
                    }
                }
            }
            if xyz.is_some() {
                check_finite(path, p, || with_line(format!("vertex {item}"), item_line))?;
                verts.push(p);
            }
        }
        if xyz.is_some() {
            vertices = Some(verts);
        }
    }
    // Data after the last element: the header's counts may be short of what the file holds
    // (faces left out), or a writer padded it. Either way, said.
    let last = elements.last().map_or("header".to_owned(), |e| format!("element {:?}", e.name));
    // NUL padding, a DOS end-of-file mark and white space are not data.
    let padding = |b: &u8| b.is_ascii_whitespace() || matches!(b, 0 | 0x1A);
    match &mut body {
        PlyBody::Binary { data, pos, .. } if data[*pos..].iter().any(|b| !padding(b)) => notes.push(format!(
            "{}: {} bytes after the last item of the {last} left unread: do the header's element counts cover the file?",
            path.display(),
            data.len() - *pos
        )),
        PlyBody::Ascii { lines, record, line_offset } => {
            // Read as bytes: what follows need not be text.
            let mut next = record.as_mut().and_then(|r| r.word().map(|_| r.line));
            while next.is_none()
                && let Some((line, raw)) = lines.next_raw()
            {
                next = raw.iter().any(|b| !padding(b)).then_some(line);
            }
            if let Some(line) = next {
                notes.push(format!(
                    "{}: line {}: values after the last item of the {last} left unread: do the header's element counts cover the file?",
                    path.display(),
                    line + *line_offset
                ));
            }
        }
        PlyBody::Binary { .. } => {}
    }
    let Some(vertices) = vertices else {
        return Err(invalid(path, "header", "no \"vertex\" element; expected one"));
    };
    if !saw_faces {
        return Err(invalid(path, "header", "no \"face\" element; expected one"));
    }
    // Faces read before the vertices could not be checked as they were read.
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(arities.len());
    let mut start = 0usize;
    for (&arity, &face) in arities.iter().zip(&face_ids) {
        let poly = &corners[start..start + arity as usize];
        start += arity as usize;
        if let Some(&i) = poly.iter().find(|&&i| i as usize >= vertices.len()) {
            return Err(ImportError::IndexOutOfRange {
                path: path.to_owned(),
                at: format!("face {face}"),
                index: i64::from(i),
                expected: format!("a vertex index from 0 to {}", vertices.len() as i64 - 1),
            });
        }
        let t = super::polygon::triangulate(&vertices, poly)
            .map_err(|what| invalid(path, format!("face {face}"), format!("{arity} corners: {what}")))?;
        triangles.extend(t);
    }
    Ok(Surface { vertices, triangles })
}
