//! Reading surface and volume meshes from files.
//!
//! [`read_surface`] reads a triangle surface from Wavefront OBJ, STL (binary or ASCII), PLY
//! (ASCII or binary), GIfTI or FreeSurfer's binary triangle format (`lh.pial`); [`read_volume`]
//! reads a tetrahedral mesh with its region ids from TetGen `.node`/`.ele`, Gmsh `.msh`
//! (versions 2.2 and 4.1, ASCII) or VTU; [`read_labels`] reads a label volume (NIfTI-1, MGH/MGZ)
//! with its affine. The format is chosen by the
//! extension; a trailing `.gz` (`brain.obj.gz`) is decompressed first.
//!
//! Numbers are returned as they are in the file: no unit conversion, no rounding (OBJ is read in
//! f64; STL stores f32), except GIfTI's: its point set's first `CoordinateSystemTransformMatrix`
//! is applied (the format's rule: the matrix maps the stored coordinates into its
//! `TransformedSpace`), and FreeSurfer's: the volume geometry's `c_ras` is added (scanner RAS, as
//! the volume's affine), each with a note saying so. [`assumed_frame`] says, per format, what frame and
//! unit the numbers are taken in.
//! Polygons are split into triangles by ear clipping (a convex polygon into the fan from its first
//! corner), so that a concave face is covered by triangles inside it; a polygon that crosses
//! itself is refused, naming the face.
//!
//! Nothing here panics on bad input. Every problem is an [`ImportError`] that names the file,
//! where in it the problem is (a line, counting from 1, and/or a vertex, face or element,
//! counting from 0 in file order) and what was expected. Counts read from headers are checked
//! against the size of the file before anything is allocated from them.

mod error;
mod freesurfer;
mod gifti;
mod gmsh;
mod gz;
mod labels;
mod limits;
mod obj;
mod ply;
mod polygon;
mod stl;
mod tetgen;
mod text;
mod vtu;

use std::path::Path;

use crate::Surface;
pub use error::ImportError;
use error::{Result, check_finite, invalid};
pub use labels::{LabelVolume, MANY_LABELS, is_label_path, read_labels};
pub use limits::{DECLARED_MULTIPLE, DECLARED_SLACK_BYTES, MAX_DECOMPRESSED_BYTES, max_decompressed_bytes};
pub use vtu::REGION_ARRAYS;

/// A tetrahedral mesh read from a file (TetGen, Gmsh or VTU).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VolumeMesh {
    /// Node positions.
    pub nodes: Vec<[f64; 3]>,
    /// Tetrahedra: indices into `nodes` (the corner nodes only for 10-node tetrahedra), in the
    /// file's order and orientation.
    pub tets: Vec<[u32; 4]>,
    /// The region id of each tetrahedron, where the file gives one.
    pub regions: Option<FileRegions>,
    /// What the reader left out of the file or had to choose: sentences for the caller to show.
    pub notes: Vec<String>,
    /// The length unit the file records, in metres (fissure's VTU files record it); `None`
    /// where the format records none.
    pub metres_per_unit: Option<f64>,
}

/// Region ids read from a volume mesh file, one per tetrahedron.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileRegions {
    /// The id of each tetrahedron, in file order.
    pub ids: Vec<i64>,
    /// Where in the file they came from ("Gmsh physical groups", "cell data `CellEntityIds`", ...).
    pub source: String,
}

const SURFACE_FORMATS: &str =
    ".obj, .stl, .ply, .gii or a FreeSurfer surface (lh.pial, rh.white, ...; optionally followed by .gz)";

/// A surface format's reader: the file's path (for messages), its bytes, and notes to add to.
type SurfaceReader = fn(&Path, &[u8], &mut Vec<String>) -> Result<Surface>;

/// The names FreeSurfer gives its surfaces, after the hemisphere (`lh.pial`): read as its
/// binary triangle format.
const FREESURFER_NAMES: [&str; 8] = ["pial", "white", "orig", "smoothwm", "inflated", "sphere", "mid", "graymid"];
const VOLUME_FORMATS: &str = ".node, .ele, .msh or .vtu (optionally followed by .gz)";

/// Whether `path` names a volume mesh format [`read_volume`] reads (by its extension).
pub fn is_volume_path(path: &Path) -> bool {
    matches!(extension(path).0.as_str(), "node" | "ele" | "msh" | "vtu")
}

/// Reads a triangle surface, choosing the format by the extension: `.obj` (Wavefront, through
/// tobj), `.stl` (binary or ASCII, told apart by size and content; identical positions are
/// merged so that the mesh is indexed), `.ply` (ASCII, binary little- or big-endian) or `.gii`
/// (GIfTI: the first `NIFTI_INTENT_POINTSET` and `NIFTI_INTENT_TRIANGLE` arrays). A trailing
/// `.gz` is decompressed first.
///
/// OBJ note: tobj numbers vertices in the order faces first use them and leaves out vertices no
/// face uses; the other formats keep the file's vertex order and all its vertices.
pub fn read_surface(path: &Path) -> Result<Surface> {
    read_surface_noting(path).map(|(surface, _)| surface)
}

/// [`read_surface`], with notes on what the file holds that a surface does not use (an OBJ's
/// line and point elements, which are left out): sentences for the caller to show as warnings.
/// The file is read (and decompressed) once.
pub fn read_surface_noting(path: &Path) -> Result<(Surface, Vec<String>)> {
    let (ext, gz) = extension(path);
    let known: Option<SurfaceReader> = match ext.as_str() {
        "obj" => Some(|p, d, _| obj::read_obj(p, d)),
        "stl" => Some(stl::read_stl),
        "ply" => Some(ply::read_ply),
        "gii" => Some(gifti::read_gifti),
        e if FREESURFER_NAMES.contains(&e) => Some(freesurfer::read_freesurfer),
        _ => None,
    };
    // FreeSurfer's surfaces have no extension of their own (`lh.pial`, `rh.white`): any other
    // name is read as one when it starts with the format's magic number.
    let data = gz::read_bytes(path, gz, &ext)?;
    let reader = match known {
        Some(r) => r,
        None if freesurfer::looks_like(&data) => freesurfer::read_freesurfer,
        None => return Err(ImportError::UnknownFormat { path: path.to_owned(), expected: SURFACE_FORMATS }),
    };
    // A UTF-8 byte-order mark before a text format (not before a binary STL's free header).
    let text = ext != "stl" || data.get(3..8) == Some(&b"solid"[..]);
    let data = match data.strip_prefix(&[0xEF, 0xBB, 0xBF]) {
        Some(rest) if text => rest,
        _ => &data[..],
    };
    let mut notes = Vec::new();
    // A text file with old Mac line ends (CR alone, no LF): its CRs read as line ends (OBJ and
    // ASCII STL read it as one line: "color parse error", "no triangles").
    let lf;
    let text_lines = ext == "obj" || (ext == "stl" && stl::looks_ascii(data));
    let data = if text_lines && data.contains(&b'\r') && !data.contains(&b'\n') {
        lf = data.iter().map(|&b| if b == b'\r' { b'\n' } else { b }).collect::<Vec<u8>>();
        notes.push(format!("{}: lines end in CR alone (old Mac line ends): read as line ends", path.display()));
        &lf[..]
    } else {
        data
    };
    let surface = reader(path, data, &mut notes)?;
    validate_surface(path, &surface)?;
    if ext == "obj" {
        let (mut lines, mut points) = (0usize, 0usize);
        for line in data.split(|&b| b == b'\n') {
            match obj::is_line_or_point(line) {
                Some(b'l') => lines += 1,
                Some(_) => points += 1,
                None => {}
            }
        }
        if lines + points > 0 {
            notes.push(format!(
                "{}: {lines} line (l) and {points} point (p) elements left out: only faces make the surface",
                path.display()
            ));
        }
    }
    Ok((surface, notes))
}

/// Reads a tetrahedral mesh: TetGen (`.node` or `.ele`: the other file of the pair is found
/// beside it; numbering from 0 or 1 as the `.node` file's first point says) or Gmsh `.msh`
/// (format 2.2 or 4.1, ASCII; element types 4 and 11, the corners of 10-node tetrahedra; node
/// tags are mapped to indices in the order of the `$Nodes` section; regions from the physical
/// groups) or VTU (VTK's XML unstructured grid, any encoding VTK, meshio, ParaView or Slicer
/// write; regions from a cell array named as in [`REGION_ARRAYS`]). Other elements (points,
/// lines, triangles, ...) are skipped; the VTU reader notes how many. A trailing `.gz` is
/// decompressed first.
pub fn read_volume(path: &Path) -> Result<VolumeMesh> {
    let (ext, gz) = extension(path);
    let mesh = match ext.as_str() {
        "node" | "ele" => tetgen::read_pair(path, &ext, gz)?,
        "msh" => gmsh::read_gmsh(path, &gz::read_bytes(path, gz, "msh")?)?,
        "vtu" => vtu::read_vtu(path, &gz::read_bytes(path, gz, "vtu")?)?,
        _ => return Err(ImportError::UnknownFormat { path: path.to_owned(), expected: VOLUME_FORMATS }),
    };
    Ok(mesh)
}

/// Whether the surface format of `path` fixes its unit as millimetres (GIfTI, FreeSurfer, the
/// formats [`assumed_frame`] gives millimetres for), so that a size which is a brain's in metres
/// is wrong there.
pub fn surface_unit_is_mm(path: &Path) -> bool {
    let e = extension(path).0;
    !matches!(e.as_str(), "obj" | "stl" | "ply" | "node" | "ele" | "msh" | "vtu")
}

/// The coordinate frame and unit a file's numbers are taken in, by its format: the sentence the
/// mesh reports print, so that nobody has to guess what the importer assumed.
pub fn assumed_frame(path: &Path) -> &'static str {
    match extension(path).0.as_str() {
        "obj" | "stl" | "ply" => {
            "the file's own axes (the format records neither frame nor unit; brain surfaces are usually millimetres in scanner RAS)"
        }
        "gii" => {
            "GIfTI: the point set mapped by its first CoordinateSystemTransformMatrix into that matrix's TransformedSpace (usually scanner RAS); millimetres, as GIfTI specifies"
        }
        e if FREESURFER_NAMES.contains(&e) => {
            "FreeSurfer: scanner RAS (the stored surface RAS plus the volume geometry's c_ras, where the file has it), millimetres"
        }
        "node" | "ele" => "TetGen: the file's own axes (the format records no frame or unit)",
        "msh" => "Gmsh: the file's own axes (the format records no frame or unit)",
        "vtu" => "VTU: the file's own axes (fissure's VTU files record their unit; other writers record none)",
        _ => {
            "FreeSurfer (read by its magic number): scanner RAS where the file has its volume geometry, else surface RAS; millimetres"
        }
    }
}

/// Why the linear part `m` (rows) of a file's coordinate transform cannot place a mesh, if it
/// cannot: a value that is not finite, an axis of zero length, or axes in one plane (the
/// determinant at most 1e-9 of the product of the axes' lengths). `None` when it can.
fn unusable_axes(m: [[f64; 3]; 3]) -> Option<String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Some("holds a value that is not a finite number".into());
    }
    // Scaled by the largest entry first, so that no square overflows.
    let len = |c: usize| {
        let s = (0..3).fold(0.0f64, |a, r| a.max(m[r][c].abs()));
        if s == 0.0 { 0.0 } else { s * (0..3).map(|r| (m[r][c] / s).powi(2)).sum::<f64>().sqrt() }
    };
    if let Some(c) = (0..3).find(|&c| len(c) == 0.0) {
        return Some(format!("maps axis {c} to zero length (a voxel or unit size of 0)"));
    }
    // On the axes scaled to unit length, so that huge but valid scales do not overflow.
    let lens = [len(0), len(1), len(2)];
    let unit: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| m[r][c] / lens[c]));
    if determinant(unit).abs() <= 1e-9 {
        return Some(format!(
            "is singular (determinant {:e}): it flattens space onto a plane or a line",
            determinant(m)
        ));
    }
    None
}

/// The determinant of a 3 x 3 matrix given by rows.
fn determinant(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Standard base64 that accepts data with or without its padding (GIfTI and VTU writers differ).
fn base64_engine() -> base64::engine::GeneralPurpose {
    base64::engine::GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        base64::engine::GeneralPurposeConfig::new()
            .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent),
    )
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

/// Final checks shared by every surface reader: something there, finite, indices in range.
fn validate_surface(path: &Path, s: &Surface) -> Result<()> {
    if s.triangles.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "triangles" });
    }
    if s.vertices.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "vertices" });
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

#[cfg(test)]
mod tests {
    use super::unusable_axes;

    #[test]
    fn axes_are_judged_on_their_directions_whatever_their_scale() {
        let diag = |s: f64| [[s, 0.0, 0.0], [0.0, s, 0.0], [0.0, 0.0, s]];
        // Huge and tiny but independent axes: their lengths' product over- or underflows.
        for s in [1e-120, 1e-3, 1.0, 1e110, 1e200] {
            assert_eq!(unusable_axes(diag(s)), None, "scale {s:e}");
        }
        // Two axes along one line, at any scale, and an axis of no length.
        let flat = |s: f64| [[s, s, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, s]];
        for s in [1e-120, 1.0, 1e200] {
            assert!(unusable_axes(flat(s)).is_some_and(|w| w.contains("singular")), "scale {s:e}");
        }
        assert!(unusable_axes([[0.0; 3], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_some_and(|w| w.contains("axis 0")));
        assert!(unusable_axes([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_some());
    }
}
