//! Reading surface and volume meshes from files.
//!
//! [`read_surface`] reads a triangle surface from Wavefront OBJ, STL (binary or ASCII), PLY
//! (ASCII or binary) or GIfTI; [`read_volume`] reads a tetrahedral mesh from TetGen
//! `.node`/`.ele` or Gmsh `.msh` (versions 2.2 and 4.1, ASCII). The format is chosen by the
//! extension; a trailing `.gz` (`brain.obj.gz`) is decompressed first.
//!
//! Numbers are returned as they are in the file: no unit conversion, no rounding (OBJ is read in
//! f64; STL stores f32), and GIfTI's `CoordinateSystemTransformMatrix` is not applied.
//! Polygons are split into triangle fans.
//!
//! Nothing here panics on bad input. Every problem is an [`ImportError`] that names the file,
//! where in it the problem is (a line, counting from 1, and/or a vertex, face or element,
//! counting from 0 in file order) and what was expected. Counts read from headers are checked
//! against the size of the file before anything is allocated from them.

use std::borrow::Cow;
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::Surface;

/// Largest decompressed size accepted from a `.gz` file or from one compressed GIfTI array.
pub const MAX_DECOMPRESSED_BYTES: u64 = 4 << 30;

/// A tetrahedral mesh read from a file (TetGen or Gmsh).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VolumeMesh {
    /// Node positions.
    pub nodes: Vec<[f64; 3]>,
    /// Tetrahedra: indices into `nodes` (the corner nodes only for 10-node tetrahedra), in the
    /// file's order and orientation.
    pub tets: Vec<[u32; 4]>,
}

/// Why a mesh file could not be read.
///
/// Every variant carries the path of the file. Lines count from 1; vertices, faces, triangles
/// and elements count from 0 in the order of the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The extension names no format this module reads.
    #[error("{}: unknown mesh format; expected {expected}", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The extensions that are read.
        expected: &'static str,
    },
    /// A line does not read as the format says it should.
    #[error("{}: line {line}: expected {expected}, found {found}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What the format requires there.
        expected: String,
        /// What is there.
        found: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("{}: {at} has coordinates {value:?}; expected finite numbers", path.display())]
    NonFinite {
        /// The vertex, with its line where the format has lines.
        at: String,
        /// The coordinates read.
        value: [f64; 3],
        /// The file.
        path: PathBuf,
    },
    /// A face or element refers to a vertex or node that does not exist.
    #[error("{}: {at} refers to {index}; expected {expected}", path.display())]
    IndexOutOfRange {
        /// The face or element, with its line where the format has lines.
        at: String,
        /// The index or tag as written in the file.
        index: i64,
        /// The valid range (or set).
        expected: String,
        /// The file.
        path: PathBuf,
    },
    /// The file ends before the data its header announces.
    #[error("{}: the file ends early: reading {what} takes {needed} bytes, but there are {available}", path.display())]
    Truncated {
        /// What was being read.
        what: String,
        /// Bytes needed.
        needed: u64,
        /// Bytes there.
        available: u64,
        /// The file.
        path: PathBuf,
    },
    /// A header announces more items than the file could possibly hold.
    #[error(
        "{}: {what} announces {count} items, more than the {available} bytes that follow can hold",
        path.display()
    )]
    CountTooLarge {
        /// The header or count.
        what: String,
        /// The count announced.
        count: u64,
        /// Bytes left in the file (or array).
        available: u64,
        /// The file.
        path: PathBuf,
    },
    /// The file uses a feature of its format that is not read here.
    #[error("{}: {what} is not supported; {instead}", path.display())]
    Unsupported {
        /// The feature.
        what: String,
        /// What is read instead.
        instead: String,
        /// The file.
        path: PathBuf,
    },
    /// The file breaks its format's rules in a way other than syntax.
    #[error("{}: {at}: {problem}", path.display())]
    Invalid {
        /// Where.
        at: String,
        /// What is wrong and what was expected.
        problem: String,
        /// The file.
        path: PathBuf,
    },
    /// The file holds no triangles (or no tetrahedra).
    #[error("{}: no {what} in the file; expected at least one", path.display())]
    Empty {
        /// Triangles or tetrahedra.
        what: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// The OBJ parser (tobj) failed where the line-by-line diagnosis found nothing more precise.
    #[error("{}: OBJ: {source}", path.display())]
    Obj {
        /// The parser's error.
        #[source]
        source: tobj::LoadError,
        /// The file.
        path: PathBuf,
    },
}

type Result<T> = std::result::Result<T, ImportError>;

const SURFACE_FORMATS: &str = ".obj, .stl, .ply or .gii (optionally followed by .gz)";
const VOLUME_FORMATS: &str = ".node, .ele or .msh (optionally followed by .gz)";

/// Reads a triangle surface, choosing the format by the extension: `.obj` (Wavefront, through
/// tobj), `.stl` (binary or ASCII, told apart by size and content; identical positions are
/// merged so that the mesh is indexed), `.ply` (ASCII, binary little- or big-endian) or `.gii`
/// (GIfTI: the first `NIFTI_INTENT_POINTSET` and `NIFTI_INTENT_TRIANGLE` arrays). A trailing
/// `.gz` is decompressed first.
///
/// OBJ note: tobj numbers vertices in the order faces first use them and leaves out vertices no
/// face uses; the other formats keep the file's vertex order and all its vertices.
pub fn read_surface(path: &Path) -> Result<Surface> {
    let (ext, gz) = extension(path);
    let reader: fn(&Path, &[u8]) -> Result<Surface> = match ext.as_str() {
        "obj" => read_obj,
        "stl" => read_stl,
        "ply" => read_ply,
        "gii" => read_gifti,
        _ => return Err(ImportError::UnknownFormat { path: path.to_owned(), expected: SURFACE_FORMATS }),
    };
    let data = read_bytes(path, gz)?;
    let surface = reader(path, &data)?;
    validate_surface(path, &surface)?;
    Ok(surface)
}

/// Reads a tetrahedral mesh: TetGen (`.node` or `.ele`: the other file of the pair is found
/// beside it; numbering from 0 or 1 as the `.node` file's first point says) or Gmsh `.msh`
/// (format 2.2 or 4.1, ASCII; element types 4 and 11, the corners of 10-node tetrahedra; node
/// tags are mapped to indices in the order of the `$Nodes` section). Other Gmsh elements
/// (points, lines, triangles, ...) are skipped. A trailing `.gz` is decompressed first.
pub fn read_volume(path: &Path) -> Result<VolumeMesh> {
    let (ext, gz) = extension(path);
    let mesh = match ext.as_str() {
        "node" | "ele" => {
            let other = if ext == "node" { "ele" } else { "node" };
            let sibling = tetgen_sibling(path, other, gz);
            let (node_path, ele_path) =
                if ext == "node" { (path, sibling.as_path()) } else { (sibling.as_path(), path) };
            let node_gz = extension(node_path).1;
            let ele_gz = extension(ele_path).1;
            let node_data = read_bytes(node_path, node_gz)?;
            let ele_data = read_bytes(ele_path, ele_gz)?;
            read_tetgen(node_path, &node_data, ele_path, &ele_data)?
        }
        "msh" => read_gmsh(path, &read_bytes(path, gz)?)?,
        _ => return Err(ImportError::UnknownFormat { path: path.to_owned(), expected: VOLUME_FORMATS }),
    };
    Ok(mesh)
}

/// The lower-case extension before an optional `.gz`, and whether `.gz` was there.
fn extension(path: &Path) -> (String, bool) {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let (name, gz) = match name.strip_suffix(".gz") {
        Some(stem) => (stem.to_owned(), true),
        None => (name, false),
    };
    let ext = name.rsplit_once('.').map(|(_, e)| e.to_owned()).unwrap_or_default();
    (ext, gz)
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

fn read_bytes(path: &Path, gz: bool) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).map_err(|source| ImportError::Io { path: path.to_owned(), source })?;
    if !gz {
        return Ok(raw);
    }
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(raw.as_slice())
        .take(MAX_DECOMPRESSED_BYTES + 1)
        .read_to_end(&mut out)
        .map_err(|e| invalid(path, "gzip stream", format!("cannot decompress ({e}); expected a gzip file")))?;
    if out.len() as u64 > MAX_DECOMPRESSED_BYTES {
        return Err(invalid(
            path,
            "gzip stream",
            format!("decompresses to more than {MAX_DECOMPRESSED_BYTES} bytes; expected less"),
        ));
    }
    Ok(out)
}

fn invalid(path: &Path, at: impl Into<String>, problem: impl Into<String>) -> ImportError {
    ImportError::Invalid { path: path.to_owned(), at: at.into(), problem: problem.into() }
}

fn syntax(path: &Path, line: usize, expected: impl Into<String>, found: impl Into<String>) -> ImportError {
    ImportError::Syntax { path: path.to_owned(), line, expected: expected.into(), found: found.into() }
}

fn with_line(what: String, line: Option<usize>) -> String {
    match line {
        Some(l) => format!("{what} (line {l})"),
        None => what,
    }
}

fn check_finite(path: &Path, p: [f64; 3], at: impl FnOnce() -> String) -> Result<()> {
    if p.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(ImportError::NonFinite { path: path.to_owned(), at: at(), value: p })
    }
}

/// Final checks shared by every surface reader: something there, finite, indices in range.
fn validate_surface(path: &Path, s: &Surface) -> Result<()> {
    if s.triangles.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "triangles" });
    }
    if s.vertices.len() > u32::MAX as usize {
        return Err(invalid(path, "vertices", format!("{} vertices; expected at most {}", s.vertices.len(), u32::MAX)));
    }
    for (i, p) in s.vertices.iter().enumerate() {
        check_finite(path, *p, || format!("vertex {i}"))?;
    }
    let n = s.vertices.len();
    for (t, tri) in s.triangles.iter().enumerate() {
        for &i in tri {
            if i as usize >= n {
                return Err(ImportError::IndexOutOfRange {
                    path: path.to_owned(),
                    at: format!("triangle {t}"),
                    index: i64::from(i),
                    expected: format!("a vertex index from 0 to {}", n as i64 - 1),
                });
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Text helpers

/// Lines of a byte buffer, numbered from 1, without their `\n` / `\r\n`.
struct Lines<'a> {
    data: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Lines<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0, line: 0 }
    }

    fn next_raw(&mut self) -> Option<(usize, &'a [u8])> {
        if self.pos >= self.data.len() {
            return None;
        }
        let rest = &self.data[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        self.pos += if end < rest.len() { end + 1 } else { end };
        let mut line = &rest[..end];
        if let [head @ .., b'\r'] = line {
            line = head;
        }
        self.line += 1;
        Some((self.line, line))
    }

    /// Bytes not yet read.
    fn remaining(&self) -> u64 {
        self.data.len().saturating_sub(self.pos) as u64
    }

    /// The next line that is not blank once a comment (from `comment` on) is removed.
    fn next_record(&mut self, path: &'a Path, comment: Option<u8>) -> Result<Option<Record<'a>>> {
        while let Some((line, raw)) = self.next_raw() {
            let raw = match comment.and_then(|c| raw.iter().position(|&b| b == c)) {
                Some(at) => &raw[..at],
                None => raw,
            };
            let text = std::str::from_utf8(raw).map_err(|_| syntax(path, line, "text", "bytes that are not UTF-8"))?;
            if text.trim().is_empty() {
                continue;
            }
            return Ok(Some(Record { path, line, tokens: text.split_ascii_whitespace() }));
        }
        Ok(None)
    }

    /// Like [`Lines::next_record`], but the end of the file is an error.
    fn expect_record(&mut self, path: &'a Path, comment: Option<u8>, expected: &str) -> Result<Record<'a>> {
        let last = self.line;
        self.next_record(path, comment)?.ok_or_else(|| syntax(path, last + 1, expected, "the end of the file"))
    }
}

/// The whitespace-separated words of one line.
struct Record<'a> {
    path: &'a Path,
    line: usize,
    tokens: std::str::SplitAsciiWhitespace<'a>,
}

impl<'a> Record<'a> {
    fn word(&mut self) -> Option<&'a str> {
        self.tokens.next()
    }

    fn expect_word(&mut self, expected: &str) -> Result<&'a str> {
        self.tokens.next().ok_or_else(|| syntax(self.path, self.line, expected, "the end of the line"))
    }

    fn parse<T: std::str::FromStr>(&mut self, expected: &str) -> Result<T> {
        let w = self.expect_word(expected)?;
        w.parse().map_err(|_| syntax(self.path, self.line, expected, format!("{w:?}")))
    }

    fn f64(&mut self, expected: &str) -> Result<f64> {
        self.parse(expected)
    }

    fn u64(&mut self, expected: &str) -> Result<u64> {
        self.parse(expected)
    }

    fn i64(&mut self, expected: &str) -> Result<i64> {
        self.parse(expected)
    }

    fn point(&mut self, expected: &str) -> Result<[f64; 3]> {
        Ok([self.f64(expected)?, self.f64(expected)?, self.f64(expected)?])
    }

    fn expect_keyword(&mut self, keyword: &str) -> Result<()> {
        let w = self.expect_word(keyword)?;
        if w.eq_ignore_ascii_case(keyword) {
            Ok(())
        } else {
            Err(syntax(self.path, self.line, format!("{keyword:?}"), format!("{w:?}")))
        }
    }
}

/// Rejects a count from a header that the rest of the file cannot hold, before allocating.
fn check_count(
    path: &Path,
    what: impl FnOnce() -> String,
    count: u64,
    min_bytes_each: u64,
    available: u64,
) -> Result<()> {
    if count.saturating_mul(min_bytes_each.max(1)) > available.saturating_add(1) {
        Err(ImportError::CountTooLarge { path: path.to_owned(), what: what(), count, available })
    } else {
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// OBJ

fn read_obj(path: &Path, data: &[u8]) -> Result<Surface> {
    // The update is needed when another crate in the build turns on tobj's `merging` or
    // `reordering` features, which add fields.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        single_index: false,
        ..Default::default()
    };
    let mut cursor = std::io::Cursor::new(data);
    let (models, _materials) = tobj::load_obj_buf(&mut cursor, &options, |_| Err(tobj::LoadError::OpenFileFailed))
        .map_err(|e| diagnose_obj(path, data).unwrap_or(ImportError::Obj { path: path.to_owned(), source: e }))?;
    let mut surface = Surface::default();
    for model in &models {
        let mesh = &model.mesh;
        let base = surface.vertices.len();
        if base + mesh.positions.len() / 3 > u32::MAX as usize {
            return Err(invalid(path, "vertices", format!("more than {} vertices", u32::MAX)));
        }
        surface.vertices.extend(mesh.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        let base = base as u32;
        surface.triangles.extend(mesh.indices.chunks_exact(3).map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
    if surface.vertices.iter().any(|p| p.iter().any(|c| !c.is_finite())) {
        // tobj renumbers vertices: find the offending one in file order for the message.
        if let Some(e) = diagnose_obj(path, data) {
            return Err(e);
        }
    }
    Ok(surface)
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
            }
            Some("f") => {
                let mut corners = 0;
                while let Some(w) = r.word() {
                    corners += 1;
                    let first = w.split('/').next().unwrap_or_default();
                    let Ok(i) = first.parse::<i64>() else {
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

// ---------------------------------------------------------------------------------------------
// STL

fn read_stl(path: &Path, data: &[u8]) -> Result<Surface> {
    let binary_size_matches = data.len() >= 84 && {
        let n = u64::from(u32::from_le_bytes([data[80], data[81], data[82], data[83]]));
        84 + 50 * n == data.len() as u64
    };
    let first_word = data.iter().position(|b| !b.is_ascii_whitespace()).map(|i| &data[i..]).unwrap_or_default();
    let looks_ascii = first_word.len() >= 5 && first_word[..5].eq_ignore_ascii_case(b"solid") && !data.contains(&0);
    let soup =
        if binary_size_matches || !looks_ascii { read_stl_binary(path, data)? } else { read_stl_ascii(path, data)? };
    Ok(merge_identical(soup))
}

/// Binary STL: 80-byte header, u32 triangle count, then per triangle a normal, three corners
/// (f32 little-endian) and a u16 attribute.
fn read_stl_binary(path: &Path, data: &[u8]) -> Result<Vec<[[f64; 3]; 3]>> {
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

// ---------------------------------------------------------------------------------------------
// PLY

#[derive(Clone, Copy, Debug)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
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

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn decode(self, b: &[u8], big: bool) -> f64 {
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
            Self::F32 => f64::from(get!(f32, 4)),
            Self::F64 => get!(f64, 8),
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
    fn value(&mut self, path: &'a Path, ty: PlyType, what: &dyn Fn() -> String) -> Result<f64> {
        match self {
            PlyBody::Ascii { lines, record, line_offset } => loop {
                if let Some(r) = record
                    && let Some(w) = r.word()
                {
                    let line = r.line + *line_offset;
                    return w
                        .parse::<f64>()
                        .map_err(|_| syntax(path, line, format!("a number for {}", what()), format!("{w:?}")));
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

fn read_ply(path: &Path, data: &[u8]) -> Result<Surface> {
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
                elements.push(PlyElement { name, count, properties: Vec::new() });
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
                element.properties.push((r.expect_word("a property name")?.to_owned(), property));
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
    let mut triangles: Vec<[u32; 3]> = Vec::new();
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
                        let v = body.value(path, ty, &what)?;
                        item_line = item_line.or(body.line());
                        if let Some(xyz) = xyz
                            && let Some(axis) = xyz.iter().position(|&a| a == k)
                        {
                            p[axis] = v;
                        }
                    }
                    PlyProperty::List(count_ty, item_ty) => {
                        let n = body.value(path, count_ty, &what)?;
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
                            let v = body.value(path, item_ty, &what)?;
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
                            let mut idx = [0u32; 3];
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
                            idx[0] = to_index(list[0])?;
                            for j in 1..list.len() - 1 {
                                idx[1] = to_index(list[j])?;
                                idx[2] = to_index(list[j + 1])?;
                                triangles.push(idx);
                                face_ids.push(item);
                            }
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
    let Some(vertices) = vertices else {
        return Err(invalid(path, "header", "no \"vertex\" element; expected one"));
    };
    if !saw_faces {
        return Err(invalid(path, "header", "no \"face\" element; expected one"));
    }
    // Faces read before the vertices could not be checked as they were read.
    for (t, &face) in triangles.iter().zip(&face_ids) {
        if let Some(&i) = t.iter().find(|&&i| i as usize >= vertices.len()) {
            return Err(ImportError::IndexOutOfRange {
                path: path.to_owned(),
                at: format!("face {face}"),
                index: i64::from(i),
                expected: format!("a vertex index from 0 to {}", vertices.len() as i64 - 1),
            });
        }
    }
    Ok(Surface { vertices, triangles })
}

// ---------------------------------------------------------------------------------------------
// GIfTI

const INTENT_POINTSET: &str = "NIFTI_INTENT_POINTSET";
const INTENT_TRIANGLE: &str = "NIFTI_INTENT_TRIANGLE";

fn read_gifti(path: &Path, data: &[u8]) -> Result<Surface> {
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
    for (i, array) in root.children().filter(|n| n.has_tag_name("DataArray")).enumerate() {
        let at = format!("DataArray {i} (line {})", doc.text_pos_at(array.range().start).row);
        match array.attribute("Intent") {
            Some(INTENT_POINTSET) if coords.is_none() => coords = Some(gifti_array(path, &at, array, false)?),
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
    let vertices: Vec<[f64; 3]> = coords.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    for (k, p) in vertices.iter().enumerate() {
        check_finite(path, *p, || format!("vertex {k} of {coords_at}"))?;
    }
    let n = vertices.len();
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
        triangles.push(tri);
    }
    Ok(Surface { vertices, triangles })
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
            if attr("Endian") == Some("BigEndian") {
                return Err(ImportError::Unsupported {
                    path: path.to_owned(),
                    what: format!("{at}: Endian=\"BigEndian\""),
                    instead: "expected LittleEndian (re-save the file, e.g. with nibabel, to get little-endian arrays)"
                        .into(),
                });
            }
            let compact: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
            let needed = count.saturating_mul(size);
            let decoded_max = compact.len() as u64 / 4 * 3 + 3;
            if encoding == "Base64Binary" {
                check_count(path, || format!("{at}: Dim0 x Dim1"), count, size, decoded_max)?;
            } else if needed > MAX_DECOMPRESSED_BYTES {
                check_count(path, || format!("{at}: Dim0 x Dim1"), count, size, MAX_DECOMPRESSED_BYTES)?;
            }
            let engine = base64::engine::GeneralPurpose::new(
                &base64::alphabet::STANDARD,
                base64::engine::GeneralPurposeConfig::new()
                    .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent),
            );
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
            values.extend(bytes.chunks_exact(size as usize).map(|b| ty.decode(b, false)));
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

// ---------------------------------------------------------------------------------------------
// TetGen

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
        if i == 0 {
            base = id;
        } else if id != base + i as i64 {
            return Err(syntax(node_path, r.line, format!("point number {}", base + i as i64), id.to_string()));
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
    if per != 4 && per != 10 {
        return Err(invalid(
            ele_path,
            format!("line {}", h.line),
            format!("{per} nodes per tetrahedron; expected 4 or 10"),
        ));
    }
    check_count(ele_path, || "the .ele header".into(), m, 2 * (1 + per), lines.remaining())?;
    let mut tets = Vec::with_capacity(m as usize);
    for _ in 0..m {
        let mut r = lines.expect_record(ele_path, Some(b'#'), "a tetrahedron line")?;
        let id = r.i64("a tetrahedron number")?;
        let mut tet = [0u32; 4];
        for slot in &mut tet {
            let k = r.i64("a point number")?;
            let i = k - base;
            if i < 0 || i >= nodes.len() as i64 {
                return Err(ImportError::IndexOutOfRange {
                    path: ele_path.to_owned(),
                    at: with_line(format!("tetrahedron {id}"), Some(r.line)),
                    index: k,
                    expected: format!("a point number from {base} to {}", base + nodes.len() as i64 - 1),
                });
            }
            *slot = i as u32;
        }
        tets.push(tet);
    }
    if tets.is_empty() {
        return Err(ImportError::Empty { path: ele_path.to_owned(), what: "tetrahedra" });
    }
    Ok(VolumeMesh { nodes, tets })
}

// ---------------------------------------------------------------------------------------------
// Gmsh

fn read_gmsh(path: &Path, data: &[u8]) -> Result<VolumeMesh> {
    let mut lines = Lines::new(data);
    let mut r = lines.expect_record(path, None, "$MeshFormat")?;
    if r.word() != Some("$MeshFormat") {
        return Err(syntax(path, r.line, "$MeshFormat", "something else"));
    }
    let mut r = lines.expect_record(path, None, "version file-type data-size")?;
    let version = r.expect_word("a version number")?;
    let file_type = r.u64("a file type (0 for ASCII)")?;
    let mut end = lines.expect_record(path, None, "$EndMeshFormat")?;
    if end.word() != Some("$EndMeshFormat") {
        return Err(syntax(path, end.line, "$EndMeshFormat", "more data"));
    }
    let v4 = match version {
        "2" | "2.0" | "2.1" | "2.2" => false,
        "4.1" => true,
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("Gmsh format version {other}"),
                instead: "expected 2.2 or 4.1".into(),
            });
        }
    };
    if file_type != 0 {
        return Err(ImportError::Unsupported {
            path: path.to_owned(),
            what: "binary Gmsh files".into(),
            instead: "expected ASCII (file-type 0)".into(),
        });
    }
    let mut tag_index: HashMap<u64, u32> = HashMap::new();
    let mut nodes: Vec<[f64; 3]> = Vec::new();
    let mut elements: Vec<(u64, usize, [u64; 4])> = Vec::new(); // element tag, line, node tags
    let mut saw_nodes = false;
    while let Some(mut r) = lines.next_record(path, None)? {
        let Some(word) = r.word() else { continue };
        match word {
            "$Nodes" => {
                saw_nodes = true;
                if v4 {
                    gmsh4_nodes(path, &mut lines, &mut tag_index, &mut nodes)?;
                } else {
                    gmsh2_nodes(path, &mut lines, &mut tag_index, &mut nodes)?;
                }
                let mut end = lines.expect_record(path, None, "$EndNodes")?;
                if end.word() != Some("$EndNodes") {
                    return Err(syntax(path, end.line, "$EndNodes", "more data"));
                }
            }
            "$Elements" => {
                if v4 {
                    gmsh4_elements(path, &mut lines, &mut elements)?;
                } else {
                    gmsh2_elements(path, &mut lines, &mut elements)?;
                }
                let mut end = lines.expect_record(path, None, "$EndElements")?;
                if end.word() != Some("$EndElements") {
                    return Err(syntax(path, end.line, "$EndElements", "more data"));
                }
            }
            section if section.starts_with('$') && !section.starts_with("$End") => {
                let end = format!("$End{}", &section[1..]);
                loop {
                    let mut r = lines.expect_record(path, None, &end)?;
                    if r.word() == Some(end.as_str()) {
                        break;
                    }
                }
            }
            other => return Err(syntax(path, r.line, "a section such as $Nodes or $Elements", format!("{other:?}"))),
        }
    }
    if !saw_nodes {
        return Err(invalid(path, "file", "no $Nodes section; expected one"));
    }
    let mut tets = Vec::with_capacity(elements.len());
    for (tag, line, corner_tags) in elements {
        let mut tet = [0u32; 4];
        for (slot, node_tag) in tet.iter_mut().zip(corner_tags) {
            *slot = *tag_index.get(&node_tag).ok_or_else(|| ImportError::IndexOutOfRange {
                path: path.to_owned(),
                at: with_line(format!("element {tag}"), Some(line)),
                index: node_tag as i64,
                expected: "the tag of a node in $Nodes".into(),
            })?;
        }
        tets.push(tet);
    }
    if tets.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "tetrahedra (element type 4 or 11)" });
    }
    Ok(VolumeMesh { nodes, tets })
}

fn gmsh_add_node(
    path: &Path,
    line: usize,
    tag: u64,
    p: [f64; 3],
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    check_finite(path, p, || with_line(format!("node {tag}"), Some(line)))?;
    if tags.insert(tag, nodes.len() as u32).is_some() {
        return Err(invalid(
            path,
            with_line(format!("node {tag}"), Some(line)),
            "its tag was used before; expected unique tags",
        ));
    }
    nodes.push(p);
    Ok(())
}

fn gmsh2_nodes<'a>(
    path: &'a Path,
    lines: &mut Lines<'a>,
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    let mut h = lines.expect_record(path, None, "the number of nodes")?;
    let n = h.u64("the number of nodes")?;
    check_count(path, || format!("$Nodes (line {})", h.line), n, 8, lines.remaining())?;
    nodes.reserve(n as usize);
    tags.reserve(n as usize);
    for _ in 0..n {
        let mut r = lines.expect_record(path, None, "a node line: tag x y z")?;
        let tag = r.u64("a node tag")?;
        let p = r.point("three coordinates x y z")?;
        gmsh_add_node(path, r.line, tag, p, tags, nodes)?;
    }
    Ok(())
}

fn gmsh4_nodes<'a>(
    path: &'a Path,
    lines: &mut Lines<'a>,
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    let mut h = lines.expect_record(path, None, "numEntityBlocks numNodes minNodeTag maxNodeTag")?;
    let blocks = h.u64("the number of entity blocks")?;
    let n = h.u64("the number of nodes")?;
    check_count(path, || format!("$Nodes (line {})", h.line), n, 8, lines.remaining())?;
    check_count(path, || format!("$Nodes (line {})", h.line), blocks, 8, lines.remaining())?;
    nodes.reserve(n as usize);
    tags.reserve(n as usize);
    let mut block_tags = Vec::new();
    for _ in 0..blocks {
        let mut b = lines.expect_record(path, None, "entityDim entityTag parametric numNodesInBlock")?;
        let _dim = b.u64("an entity dimension")?;
        let _entity = b.i64("an entity tag")?;
        // Parametric nodes have u, v, w after x, y, z on their lines; they are not needed.
        let _parametric = b.u64("0 or 1 (parametric)")?;
        let k = b.u64("the number of nodes in the block")?;
        check_count(path, || format!("node block (line {})", b.line), k, 8, lines.remaining())?;
        block_tags.clear();
        for _ in 0..k {
            let mut r = lines.expect_record(path, None, "a node tag")?;
            block_tags.push((r.u64("a node tag")?, r.line));
        }
        for &(tag, _) in &block_tags {
            let mut r = lines.expect_record(path, None, "node coordinates x y z")?;
            let p = r.point("three coordinates x y z")?;
            gmsh_add_node(path, r.line, tag, p, tags, nodes)?;
        }
    }
    Ok(())
}

fn gmsh_tet_type(ty: u64) -> bool {
    ty == 4 || ty == 11
}

fn gmsh2_elements<'a>(path: &'a Path, lines: &mut Lines<'a>, elements: &mut Vec<(u64, usize, [u64; 4])>) -> Result<()> {
    let mut h = lines.expect_record(path, None, "the number of elements")?;
    let m = h.u64("the number of elements")?;
    check_count(path, || format!("$Elements (line {})", h.line), m, 8, lines.remaining())?;
    for _ in 0..m {
        let mut r = lines.expect_record(path, None, "an element line: tag type ntags tags... nodes...")?;
        let tag = r.u64("an element tag")?;
        let ty = r.u64("an element type")?;
        if !gmsh_tet_type(ty) {
            continue;
        }
        let ntags = r.u64("the number of tags")?;
        for _ in 0..ntags {
            r.i64("a tag")?;
        }
        let corners = [r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?];
        elements.push((tag, r.line, corners));
    }
    Ok(())
}

fn gmsh4_elements<'a>(path: &'a Path, lines: &mut Lines<'a>, elements: &mut Vec<(u64, usize, [u64; 4])>) -> Result<()> {
    let mut h = lines.expect_record(path, None, "numEntityBlocks numElements minElementTag maxElementTag")?;
    let blocks = h.u64("the number of entity blocks")?;
    let m = h.u64("the number of elements")?;
    check_count(path, || format!("$Elements (line {})", h.line), m, 4, lines.remaining())?;
    check_count(path, || format!("$Elements (line {})", h.line), blocks, 8, lines.remaining())?;
    for _ in 0..blocks {
        let mut b = lines.expect_record(path, None, "entityDim entityTag elementType numElementsInBlock")?;
        let _dim = b.u64("an entity dimension")?;
        let _entity = b.i64("an entity tag")?;
        let ty = b.u64("an element type")?;
        let k = b.u64("the number of elements in the block")?;
        check_count(path, || format!("element block (line {})", b.line), k, 4, lines.remaining())?;
        for _ in 0..k {
            let mut r = lines.expect_record(path, None, "an element line: tag nodes...")?;
            if !gmsh_tet_type(ty) {
                continue;
            }
            let tag = r.u64("an element tag")?;
            let corners = [r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?];
            elements.push((tag, r.line, corners));
        }
    }
    Ok(())
}
