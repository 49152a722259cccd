//! Scenario sources: the human-editable TOML a curriculum designer writes (and the editor's
//! document), compiled into a [`SceneSpec`] and from there into a package. Lengths in the file
//! are in the unit it declares (`units = "mm"` or `"m"`); the core works in SI.
//!
//! This build compiles generated meshes (`[mesh] kind = "box"`) tagged by selectors. Surface
//! import and meshing (`[mesh] kind = "surface"`, `inside-surface` selectors) are [`Tools`] the
//! caller hands in: the `preprocess` crate provides them (its `scenario` module, which depends on
//! this one) and they feed the same compile. Their errors come back as [`ToolError`]s, the
//! [`source`](std::error::Error::source) of a [`ScenarioError::Tool`].

use thiserror::Error;

use crate::scene::SceneSpec;

/// What is wrong with a scenario source, naming the file and the field.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// TOML syntax or a field of the wrong type (the message names line and field).
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A value out of range or inconsistent.
    #[error("{path}: {field}: {what}")]
    Invalid {
        /// File.
        path: String,
        /// Field.
        field: String,
        /// What was expected.
        what: String,
    },
    /// The resulting model is invalid.
    #[error("{path}: {source}")]
    Model {
        /// File.
        path: String,
        /// The model error.
        source: crate::model::ModelError,
    },
    /// A tool (the surface mesher, a point-in-surface loader) failed on a file the source names;
    /// the tool's own error (which names that file, and the line where it has one) is the source.
    #[error("{path}: {field}: {source}")]
    Tool {
        /// The scenario file.
        path: String,
        /// The field naming the surface (`mesh.path`, `inside-surface 'ball.obj'`).
        field: String,
        /// The tool's error.
        source: ToolError,
    },
}

/// The error a [`Tools`] function returns: any error, kept whole so that the importer's or the
/// mesher's own message and causes reach the caller (as the source of a [`ScenarioError::Tool`]).
pub type ToolError = Box<dyn std::error::Error + Send + Sync>;

mod compile;
mod selector;
mod source;
mod tools;

pub use compile::*;
pub use selector::*;
pub use source::*;
pub use tools::*;

/// The largest scenario source read, in bytes: a painted 1M-element list is about 8 MB; a
/// larger source is a mistake or an attack, and parsing it takes gigabytes.
pub const MAX_SOURCE_BYTES: usize = 32 << 20;

/// The most region, carve and group rules a source may have together (each is a pass over the
/// mesh's elements or nodes).
pub const MAX_RULES: usize = 10_000;

/// The most nodes a generated `box` mesh may have (a box of 2M nodes is 10M tetrahedra, over a
/// gigabyte of model): the count is checked, overflow included, before anything is allocated.
pub const MAX_BOX_NODES: u64 = 2_000_000;

/// Reads and compiles a scenario source file (generated meshes only).
pub fn load(path: &std::path::Path) -> Result<SceneSpec, ScenarioError> {
    load_with(path, None).map(|(s, _)| s)
}

/// Reads and compiles a scenario source file, meshing surfaces with `mesher`; returns the
/// mesher's report too.
pub fn load_with(
    path: &std::path::Path,
    mesher: Option<SurfaceMesher>,
) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    load_with_tools(path, Tools { mesher, ..Tools::default() })
}

/// Reads and compiles a scenario source file with `tools`.
pub fn load_with_tools(path: &std::path::Path, tools: Tools) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    let io = |source| ScenarioError::Io { path: path.display().to_string(), source };
    let bytes = crate::io::read_regular(path, Some(MAX_SOURCE_BYTES as u64)).map_err(io)?;
    let text = String::from_utf8(bytes)
        .map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8 text ({e})"))))?;
    let base = path.parent().map(std::path::Path::to_path_buf).unwrap_or_default();
    compile_with(&text, &path.display().to_string(), &base, tools)
}

/// Compiles scenario source text (`path` names it in errors; generated meshes only).
pub fn compile(text: &str, path: &str) -> Result<SceneSpec, ScenarioError> {
    compile_in(text, path, std::path::Path::new("."), None).map(|(s, _)| s)
}

/// Compiles scenario source text, resolving surface paths against `base` and meshing them with
/// `mesher`.
pub fn compile_in(
    text: &str,
    path: &str,
    base: &std::path::Path,
    mesher: Option<SurfaceMesher>,
) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    compile_with(text, path, base, Tools { mesher, ..Tools::default() })
}

/// Compiles scenario source text with `tools`, resolving files against `base`.
pub fn compile_with(
    text: &str,
    path: &str,
    base: &std::path::Path,
    tools: Tools,
) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    if text.len() > MAX_SOURCE_BYTES {
        return Err(ScenarioError::Invalid {
            path: path.into(),
            field: "file".into(),
            what: format!("{} bytes of source: at most {MAX_SOURCE_BYTES}", text.len()),
        });
    }
    let src = ScenarioSource::parse(text, path)?;
    let (grid, report, distance) = build_grid_measured(&src, path, base, &tools)?;
    let surfaces = SurfaceTests::load(&src, path, base, tools.inside)?;
    let tagged = tag(&src, &grid, path, &surfaces)?;
    let report = match report {
        Some(r) if !distance.is_empty() => {
            Some(format!("{r}\n{}", distances_by_material(&src, &grid, &tagged, &distance)))
        }
        r => r,
    };
    Ok((finish(&src, tagged, path)?, report))
}

/// The compile report's line of the distances between the surface and the mesh boundary by
/// material: the largest and mean over the boundary nodes (of the mesh as meshed) of each
/// material's tetrahedra, millimetres. A feature the mesh misses in the fissure band shows
/// there apart from the rest of the hemisphere.
fn distances_by_material(
    src: &ScenarioSource,
    grid: &crate::mesh::TetMesh,
    tagged: &Tagged,
    distance_m: &[f32],
) -> String {
    let tets: Vec<[u32; 4]> = tagged.grid_tet.iter().map(|&g| grid.tets[g as usize]).collect();
    let per = crate::mesh::node_field_by_region(distance_m, &tets, &tagged.mesh.region, src.materials.len());
    let parts: Vec<String> = src
        .materials
        .iter()
        .zip(per)
        .filter_map(|(m, d)| {
            d.map(|(max, mean, n)| format!("{} max {:.3} mean {:.3} ({n} nodes)", m.name, 1e3 * max, 1e3 * mean))
        })
        .collect();
    format!(
        "surface and boundary apart, by material (mm, both ways, at the boundary nodes of its tetrahedra): {}",
        if parts.is_empty() { "no material has a boundary node".to_string() } else { parts.join("; ") }
    )
}
