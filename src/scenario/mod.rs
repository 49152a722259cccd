//! Scenario sources: the human-editable TOML a curriculum designer writes (and the editor's
//! document), compiled into a [`SceneSpec`] and from there into a package. Lengths in the file
//! are in the unit it declares (`units = "mm"` or `"m"`); the core works in SI.
//!
//! This build compiles generated meshes (`[mesh] kind = "box"`) tagged by selectors. Surface
//! import and meshing (`[mesh] kind = "surface"`, `inside-surface` selectors) are [`Tools`] the
//! caller hands in: the `preprocess` crate provides them (its `scenario` module, which depends on
//! this one) and they feed the same compile. Their errors come back as [`ToolError`]s, the
//! [`source`](std::error::Error::source) of a [`ScenarioError::Tool`].

use std::collections::HashMap;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use crate::material::Material;
use crate::mesh::generate::box_grid;
use crate::model::Model;
use crate::scene::SceneSpec;
use crate::step::StepSettings;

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

/// Length unit of a source file.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub enum LengthUnit {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn scale(self) -> f64 {
        match self {
            LengthUnit::Mm => 1e-3,
            LengthUnit::M => 1.0,
        }
    }
}

/// A region of space: selects tetrahedra by centroid, nodes by position.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Selector {
    /// Everything.
    All,
    /// An axis-aligned box.
    Box {
        /// Corner.
        min: [f64; 3],
        /// Corner.
        max: [f64; 3],
    },
    /// A ball.
    Sphere {
        /// Centre.
        centre: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// An axis-aligned ellipsoid.
    Ellipsoid {
        /// Centre.
        centre: [f64; 3],
        /// Semi-axes.
        radii: [f64; 3],
    },
    /// The side of a plane the normal points away from: `(p - point) . normal <= 0`.
    HalfSpace {
        /// A point on the plane.
        point: [f64; 3],
        /// Outward normal.
        normal: [f64; 3],
    },
    /// Points within `tolerance` of the plane `axis = value` (a face of a box).
    Plane {
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// Coordinate.
        value: f64,
        /// Tolerance (default 1e-6 in the file's unit).
        #[serde(default = "default_plane_tol")]
        tolerance: f64,
    },
    /// Points within `radius` of a polyline (a band along a fissure).
    Band {
        /// Polyline vertices.
        polyline: Vec<[f64; 3]>,
        /// Half-thickness of the band.
        radius: f64,
    },
    /// Inside a second closed surface (a file, relative to the scenario), by winding number.
    InsideSurface {
        /// The surface file.
        path: String,
    },
    /// Explicit indices (what the editor's brush writes): tetrahedra for regions and carving,
    /// nodes for groups, in the order of the compiled mesh.
    List(Vec<u32>),
    /// Everything the inner selector does not select.
    Not(Box<Selector>),
}

/// Squared distance from `p` to the segment `a b`.
fn segment_distance2(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (0..3).map(|k| (ap[k] - t * ab[k]).powi(2)).sum()
}

fn default_plane_tol() -> f64 {
    1e-6
}

/// Point-in-surface tests for the `inside-surface` selectors of a source, by path.
#[derive(Default)]
pub struct SurfaceTests {
    tests: HashMap<String, InsideTest>,
}

/// Whether a point (file unit) is inside a surface.
pub type InsideTest = Box<dyn Fn([f64; 3]) -> bool + Send + Sync>;

/// Loads the inside test of a surface file (the `preprocess` crate provides one).
pub type InsideLoader<'a> = &'a dyn Fn(&std::path::Path) -> Result<InsideTest, ToolError>;

impl SurfaceTests {
    /// Loads a test for every surface `src` names, resolving paths against `base`.
    pub fn load(
        src: &ScenarioSource,
        path: &str,
        base: &std::path::Path,
        loader: Option<InsideLoader>,
    ) -> Result<Self, ScenarioError> {
        let mut tests = HashMap::new();
        for file in src.selector_surfaces() {
            let field = format!("inside-surface '{file}'");
            let Some(loader) = loader else {
                return Err(ScenarioError::Invalid {
                    path: path.into(),
                    field,
                    what: "needs the preprocess surface reader (use the fissure command line)".into(),
                });
            };
            let test =
                loader(&base.join(&file)).map_err(|source| ScenarioError::Tool { path: path.into(), field, source })?;
            tests.insert(file, test);
        }
        Ok(Self { tests })
    }
}

impl Selector {
    /// Whether the item with `index` at position `p` (file unit) is selected. Index lists
    /// match by index; `inside-surface` uses the loaded test (no test loaded: not selected).
    pub fn selects(&self, index: usize, p: [f64; 3], surfaces: &SurfaceTests) -> bool {
        match self {
            Selector::All => true,
            Selector::Box { min, max } => (0..3).all(|k| p[k] >= min[k] && p[k] <= max[k]),
            Selector::Sphere { centre, radius } => {
                (0..3).map(|k| (p[k] - centre[k]).powi(2)).sum::<f64>() <= radius * radius
            }
            Selector::Ellipsoid { centre, radii } => {
                (0..3).map(|k| ((p[k] - centre[k]) / radii[k]).powi(2)).sum::<f64>() <= 1.0
            }
            Selector::HalfSpace { point, normal } => (0..3).map(|k| (p[k] - point[k]) * normal[k]).sum::<f64>() <= 0.0,
            Selector::Plane { axis, value, tolerance } => (p[*axis] - value).abs() <= *tolerance,
            Selector::Band { polyline, radius } => {
                polyline.windows(2).any(|w| segment_distance2(p, w[0], w[1]) <= radius * radius)
                    || (polyline.len() == 1 && segment_distance2(p, polyline[0], polyline[0]) <= radius * radius)
            }
            Selector::InsideSurface { path } => surfaces.tests.get(path).is_some_and(|t| t(p)),
            Selector::List(ids) => ids.contains(&(index as u32)),
            Selector::Not(s) => !s.selects(index, p, surfaces),
        }
    }

    /// [`Selector::selects`] for every item at once (item `i` at `positions[i]`): index lists
    /// mark their indices directly, so a painted list costs its length, not items x length.
    pub fn mask(&self, positions: &[[f64; 3]], surfaces: &SurfaceTests) -> Vec<bool> {
        match self {
            Selector::List(ids) => {
                let mut m = vec![false; positions.len()];
                for &i in ids {
                    if let Some(x) = m.get_mut(i as usize) {
                        *x = true;
                    }
                }
                m
            }
            Selector::Not(s) => s.mask(positions, surfaces).into_iter().map(|x| !x).collect(),
            other => positions.iter().enumerate().map(|(i, &p)| other.selects(i, p, surfaces)).collect(),
        }
    }
}

/// A scenario source as written in the file: what the editor edits and saves. Lengths are in
/// [`ScenarioSource::units`].
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSource {
    /// Schema version (this build reads 1).
    pub schema: u32,
    /// Scene name.
    pub name: String,
    /// Length unit of every length in the file.
    pub units: LengthUnit,
    /// Where the tetrahedra come from.
    pub mesh: MeshSource,
    /// Materials, by name; the first is the default region's.
    pub materials: Vec<MaterialSource>,
    /// Region rules, applied in order (later rules win).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<RegionRule>,
    /// Tetrahedra removed before anything else.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub carve: Vec<Selector>,
    /// Node groups with a prescribed motion (fixed base...).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<GroupSource>,
    /// Instruments (none: the scene has no contact stage).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub instruments: Vec<InstrumentSource>,
    /// Time step and solver: the step settings themselves, SI names (`dt_s`, `rel_tol`, ...);
    /// `dt_ms` (milliseconds) is read too, for sources written before schema 1 had `dt_s`.
    #[serde(default)]
    pub solver: StepSettings,
}

/// Where a scenario's tetrahedra come from.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MeshSource {
    /// A box of `nodes` lattice nodes per axis, 5 tetrahedra per hexahedron, corner at 0.
    Box {
        /// Nodes per axis (each >= 2).
        nodes: [usize; 3],
        /// Edge lengths.
        size: [f64; 3],
    },
    /// A closed surface meshed by the preprocess mesher.
    Surface {
        /// The surface file, relative to the scenario file.
        path: String,
        /// About this many nodes...
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target_nodes: Option<usize>,
        /// ...or this lattice spacing.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        spacing: Option<f64>,
        /// The tetrahedron count the index lists below were painted on; compiling checks it, so
        /// a changed mesher or surface cannot silently shift painted tags.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        expect_tets: Option<usize>,
    },
}

/// A material as written in the file.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSource {
    /// Name regions refer to.
    pub name: String,
    /// Young's modulus, Pa.
    pub young_modulus_pa: f64,
    /// Poisson's ratio.
    pub poisson_ratio: f64,
    /// Density, kg/m^3.
    pub density_kg_per_m3: f64,
    /// Maximum principal stress before an element breaks, Pa (none: never breaks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fracture_threshold_pa: Option<f64>,
    /// Display colour in the editor (sRGB); compiling ignores it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<[u8; 3]>,
}

/// Tetrahedra the selector picks (by centroid) get the material.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RegionRule {
    /// Material name.
    pub material: String,
    /// Which tetrahedra.
    pub select: Selector,
}

/// A node group with a prescribed motion.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroupSource {
    /// Name (shown in reports).
    pub name: String,
    /// Which nodes.
    pub select: Selector,
    /// Constrained axes (default all three).
    #[serde(default = "all_axes")]
    pub axes: [bool; 3],
    /// Prescribed velocity (file unit per second); none: fixed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_per_s: Option<[f64; 3]>,
}

fn all_axes() -> [bool; 3] {
    [true; 3]
}

/// An instrument pose in the file: position and two orthogonal axes of the blade.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseSource {
    /// Blade centre.
    pub position: [f64; 3],
    /// Along the blade's length.
    pub length_axis: [f64; 3],
    /// Along its thickness (the blade's normal).
    pub thickness_axis: [f64; 3],
}

/// An instrument's motion.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum MotionSource {
    /// Constant velocity from a start pose.
    Velocity {
        /// Pose at t = 0.
        start: PoseSource,
        /// File unit per second.
        velocity_per_s: [f64; 3],
    },
    /// Poses at times, interpolated.
    Keyframes(Vec<KeyframeSource>),
    /// Rotation about an axis through a pivot.
    Pivot {
        /// Pose at t = 0.
        start: PoseSource,
        /// Pivot point.
        pivot: [f64; 3],
        /// Rotation axis.
        axis: [f64; 3],
        /// Rate, rad/s.
        rate_rad_per_s: f64,
    },
}

/// One keyframe.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct KeyframeSource {
    /// Time, s.
    pub time_s: f64,
    /// Pose then.
    pub pose: PoseSource,
}

/// A spatula: a rounded blade.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InstrumentSource {
    /// Name.
    pub name: String,
    /// Blade length.
    pub length: f64,
    /// Blade width.
    pub width: f64,
    /// Blade thickness.
    pub thickness: f64,
    /// Motion.
    pub motion: MotionSource,
}

impl ScenarioSource {
    /// Parses source text (`path` names it in errors) and checks the schema version.
    pub fn parse(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let parse_error = |e: toml::de::Error| ScenarioError::Parse { path: path.into(), message: e.to_string() };
        let src: Self = match legacy_dt_ms(text, path)? {
            // Deserialising from the rewritten table loses line numbers, only in this case.
            Some(table) => toml::Value::Table(table).try_into().map_err(parse_error)?,
            None => toml::from_str(text).map_err(parse_error)?,
        };
        if src.schema != 1 {
            return Err(ScenarioError::Invalid {
                path: path.into(),
                field: "schema".into(),
                what: format!("{} is not supported (this build reads schema 1)", src.schema),
            });
        }
        Ok(src)
    }

    /// The source as TOML text (what `parse` reads back to an equal value).
    pub fn to_toml(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }

    /// Paths of the surfaces `inside-surface` selectors name (regions, carve and groups).
    pub fn selector_surfaces(&self) -> Vec<String> {
        fn walk(s: &Selector, out: &mut Vec<String>) {
            match s {
                Selector::InsideSurface { path } if !out.contains(path) => out.push(path.clone()),
                Selector::Not(inner) => walk(inner, out),
                _ => {}
            }
        }
        let mut out = Vec::new();
        self.regions.iter().for_each(|r| walk(&r.select, &mut out));
        self.carve.iter().for_each(|s| walk(s, &mut out));
        self.groups.iter().for_each(|g| walk(&g.select, &mut out));
        out
    }
}

/// A source whose `[solver]` gives the time step as `dt_ms`: the table with it rewritten to
/// `dt_s` (seconds); `None` for any other source (or text that does not parse: the caller
/// reports that with line numbers).
fn legacy_dt_ms(text: &str, path: &str) -> Result<Option<toml::Table>, ScenarioError> {
    let Ok(mut table) = text.parse::<toml::Table>() else { return Ok(None) };
    let Some(solver) = table.get_mut("solver").and_then(toml::Value::as_table_mut) else { return Ok(None) };
    let Some(ms) = solver.remove("dt_ms") else { return Ok(None) };
    let invalid = |what: String| ScenarioError::Invalid { path: path.into(), field: "solver.dt_ms".into(), what };
    if solver.contains_key("dt_s") {
        return Err(invalid("give the time step once, as dt_s (seconds) or dt_ms".into()));
    }
    let ms = ms.as_float().or_else(|| ms.as_integer().map(|i| i as f64));
    let ms = ms.ok_or_else(|| invalid("expected a number of milliseconds".into()))?;
    solver.insert("dt_s".into(), toml::Value::Float(ms * 1e-3));
    Ok(Some(table))
}

/// How finely the surface mesher is asked to mesh: a source's `target_nodes` or `spacing` key
/// (the `preprocess` crate maps it onto its own resolution type).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MeshResolution {
    /// About this many nodes.
    TargetNodes(usize),
    /// This lattice spacing, in the scenario file's unit.
    Spacing(f64),
}

impl MeshResolution {
    /// The resolution a source's keys give: exactly one of `target_nodes` and `spacing`, or
    /// `None` when it gives both or neither.
    pub fn from_keys(target_nodes: Option<usize>, spacing: Option<f64>) -> Option<Self> {
        match (target_nodes, spacing) {
            (Some(n), None) => Some(MeshResolution::TargetNodes(n)),
            (None, Some(h)) => Some(MeshResolution::Spacing(h)),
            _ => None,
        }
    }
}

/// What a scenario asks the surface mesher for (`[mesh] kind = "surface"`).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceRequest {
    /// The surface file, resolved against the scenario file's folder.
    pub path: std::path::PathBuf,
    /// How finely to mesh it.
    pub resolution: MeshResolution,
}

impl MeshSource {
    /// The request a `[mesh] kind = "surface"` makes of the mesher, its file resolved against
    /// `base` (`None` for a generated mesh). Refuses a source that gives both or neither of
    /// `target_nodes` and `spacing` (`path` names the scenario file in the error). What
    /// compiling meshes, and what the editor meshes.
    pub fn surface_request(&self, path: &str, base: &std::path::Path) -> Result<Option<SurfaceRequest>, ScenarioError> {
        match self {
            MeshSource::Box { .. } => Ok(None),
            MeshSource::Surface { path: file, target_nodes, spacing, .. } => {
                surface_request(file, *target_nodes, *spacing, path, base).map(Some)
            }
        }
    }
}

/// The request of a surface mesh source's keys; see [`MeshSource::surface_request`].
fn surface_request(
    file: &str,
    target_nodes: Option<usize>,
    spacing: Option<f64>,
    path: &str,
    base: &std::path::Path,
) -> Result<SurfaceRequest, ScenarioError> {
    let resolution = MeshResolution::from_keys(target_nodes, spacing).ok_or_else(|| ScenarioError::Invalid {
        path: path.into(),
        field: "mesh".into(),
        what: "give exactly one of target_nodes and spacing".into(),
    })?;
    Ok(SurfaceRequest { path: base.join(file), resolution })
}

/// A tetrahedral mesh from a surface mesher, in the scenario file's unit, with a report to show.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshedSurface {
    /// Node positions (file unit).
    pub nodes: Vec<[f64; 3]>,
    /// Tetrahedra.
    pub tets: Vec<[u32; 4]>,
    /// A human-readable quality report.
    pub report: String,
}

/// Turns a surface request into tetrahedra (the `preprocess` crate provides one; the core
/// does not mesh surfaces itself).
pub type SurfaceMesher<'a> = &'a dyn Fn(&SurfaceRequest) -> Result<MeshedSurface, ToolError>;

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
    load_with_tools(path, Tools { mesher, inside: None })
}

/// What compiling a source may need beyond the core: a surface mesher and point-in-surface
/// tests (both from the `preprocess` crate; the core does neither).
#[derive(Clone, Copy, Default)]
pub struct Tools<'a> {
    /// Meshes `[mesh] kind = "surface"`.
    pub mesher: Option<SurfaceMesher<'a>>,
    /// Loads the surfaces of `inside-surface` selectors.
    pub inside: Option<InsideLoader<'a>>,
}

/// Reads and compiles a scenario source file with `tools`.
pub fn load_with_tools(path: &std::path::Path, tools: Tools) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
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
    compile_with(text, path, base, Tools { mesher, inside: None })
}

/// Compiles scenario source text with `tools`, resolving files against `base`.
pub fn compile_with(
    text: &str,
    path: &str,
    base: &std::path::Path,
    tools: Tools,
) -> Result<(SceneSpec, Option<String>), ScenarioError> {
    let src = ScenarioSource::parse(text, path)?;
    let (grid, report) = build_grid(&src, path, base, tools.mesher)?;
    let surfaces = SurfaceTests::load(&src, path, base, tools.inside)?;
    let tagged = tag(&src, &grid, path, &surfaces)?;
    Ok((finish(&src, tagged, path)?, report))
}

/// The untagged tetrahedra of the source's `[mesh]` (SI units), with the mesher's report.
pub fn build_grid(
    src: &ScenarioSource,
    path: &str,
    base: &std::path::Path,
    mesher: Option<SurfaceMesher>,
) -> Result<(crate::mesh::TetMesh, Option<String>), ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    let u = src.units.scale();
    match &src.mesh {
        MeshSource::Box { nodes, size } => {
            if nodes.iter().any(|&n| n < 2) || size.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
                return Err(invalid("mesh", format!("nodes {nodes:?} (each >= 2) and size {size:?} (each > 0)")));
            }
            Ok((box_grid(*nodes, size.map(|s| s * u)), None))
        }
        MeshSource::Surface { path: file, target_nodes, spacing, expect_tets } => {
            let Some(mesher) = mesher else {
                return Err(invalid(
                    "mesh",
                    "a surface mesh needs the preprocess mesher (use the fissure command line)".into(),
                ));
            };
            let req = surface_request(file, *target_nodes, *spacing, path, base)?;
            let m = mesher(&req).map_err(|source| ScenarioError::Tool {
                path: path.into(),
                field: "mesh.path".into(),
                source,
            })?;
            if let Some(n) = expect_tets.filter(|&n| n != m.tets.len()) {
                return Err(invalid(
                    "mesh.expect_tets",
                    format!(
                        "the tags were painted on {n} tetrahedra but meshing gave {}: re-mesh and re-paint in the editor",
                        m.tets.len()
                    ),
                ));
            }
            let mut t = crate::mesh::TetMesh::new(m.nodes.iter().map(|p| p.map(|x| x * u)).collect(), m.tets);
            t.fix_orientation();
            Ok((t, Some(m.report)))
        }
    }
}

/// A source's mesh after regions and carving, with its node groups: everything the editor
/// shows, without the model's precompute.
#[derive(Clone, Debug)]
pub struct Tagged {
    /// Compacted mesh, SI units, region per tetrahedron (index into the source's materials).
    pub mesh: crate::mesh::TetMesh,
    /// Node groups on the compacted mesh.
    pub groups: Vec<ConstraintGroup>,
    /// For each tetrahedron of the compacted mesh, its index in the grid (what region lists and
    /// the editor's brush refer to).
    pub grid_tet: Vec<u32>,
}

/// Applies the source's regions, carving and groups to `grid` (from [`build_grid`]).
pub fn tag(
    src: &ScenarioSource,
    grid: &crate::mesh::TetMesh,
    path: &str,
    surfaces: &SurfaceTests,
) -> Result<Tagged, ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    if src.materials.is_empty() {
        return Err(invalid("materials", "at least one material is needed".into()));
    }
    let u = src.units.scale();
    let in_file = |p: [f64; 3]| p.map(|x| x / u);
    let centroids: Vec<[f64; 3]> = grid
        .tets
        .iter()
        .map(|nodes| {
            let mut c = [0.0; 3];
            for &n in nodes {
                for k in 0..3 {
                    c[k] += 0.25 * grid.rest[n as usize][k];
                }
            }
            in_file(c)
        })
        .collect();
    let material_index = |name: &str| src.materials.iter().position(|m| m.name == name);
    let mut region = vec![0u16; grid.num_tets()];
    for (i, rule) in src.regions.iter().enumerate() {
        let m = material_index(&rule.material).ok_or_else(|| {
            invalid(&format!("regions[{i}].material"), format!("'{}' is not among the materials", rule.material))
        })?;
        if let Selector::List(ids) = &rule.select
            && let Some(bad) = ids.iter().find(|&&t| t as usize >= grid.num_tets())
        {
            return Err(invalid(
                &format!("regions[{i}].select"),
                format!("tetrahedron {bad} is out of range (the mesh has {})", grid.num_tets()),
            ));
        }
        for (t, hit) in rule.select.mask(&centroids, surfaces).into_iter().enumerate() {
            if hit {
                region[t] = m as u16;
            }
        }
    }
    let mut keep = vec![true; grid.num_tets()];
    for s in &src.carve {
        keep.iter_mut().zip(s.mask(&centroids, surfaces)).for_each(|(k, hit)| *k &= !hit);
    }
    let mut tagged = grid.clone();
    tagged.region = region;
    let mesh = crate::mesh::compact(&tagged, &keep);
    if mesh.tets.is_empty() {
        return Err(invalid("carve", "removes every tetrahedron".into()));
    }
    let grid_tet = (0..grid.num_tets() as u32).filter(|&t| keep[t as usize]).collect();
    let mut groups = Vec::new();
    let node_positions: Vec<[f64; 3]> = mesh.rest.iter().map(|&p| in_file(p)).collect();
    for (i, g) in src.groups.iter().enumerate() {
        let nodes: Vec<u32> = g
            .select
            .mask(&node_positions, surfaces)
            .into_iter()
            .enumerate()
            .filter_map(|(n, hit)| hit.then_some(n as u32))
            .collect();
        if nodes.is_empty() {
            return Err(invalid(&format!("groups[{i}] '{}'", g.name), "selects no node".into()));
        }
        let motion = match g.velocity_per_s {
            Some(v) => Motion::Translate { velocity_m_per_s: v.map(|x| x * u) },
            None => Motion::Fixed,
        };
        groups.push(ConstraintGroup::new(g.name.clone(), nodes, motion).with_axes(g.axes));
    }
    Ok(Tagged { mesh, groups, grid_tet })
}

/// An instrument of the source in SI units.
pub fn instrument(src: &ScenarioSource, s: &InstrumentSource) -> Instrument {
    let u = src.units.scale();
    let pose = |p: &PoseSource| InstrumentPose::aligned(p.position.map(|x| x * u), p.length_axis, p.thickness_axis);
    Instrument {
        name: s.name.clone(),
        length_m: s.length * u,
        width_m: s.width * u,
        thickness_m: s.thickness * u,
        motion: match &s.motion {
            MotionSource::Velocity { start, velocity_per_s } => InstrumentMotion::Velocity {
                start: pose(start),
                velocity_m_per_s: velocity_per_s.map(|x| x * u),
                angular_velocity_rad_per_s: [0.0; 3],
            },
            MotionSource::Keyframes(k) => InstrumentMotion::Keyframes(
                k.iter().map(|k| Keyframe { time_s: k.time_s, pose: pose(&k.pose) }).collect(),
            ),
            MotionSource::Pivot { start, pivot, axis, rate_rad_per_s } => InstrumentMotion::Pivot {
                start: pose(start),
                pivot_m: pivot.map(|x| x * u),
                axis: *axis,
                rate_rad_per_s: *rate_rad_per_s,
            },
        },
    }
}

/// The scene: the model's precompute, instruments and solver settings on a tagged mesh.
pub fn finish(src: &ScenarioSource, tagged: Tagged, path: &str) -> Result<SceneSpec, ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    let materials: Vec<Material> = src
        .materials
        .iter()
        .map(|m| Material {
            young_modulus_pa: m.young_modulus_pa,
            poisson_ratio: m.poisson_ratio,
            density_kg_per_m3: m.density_kg_per_m3,
            fracture_threshold_pa: m.fracture_threshold_pa,
        })
        .collect();
    let model =
        Model::new(tagged.mesh, materials).map_err(|source| ScenarioError::Model { path: path.into(), source })?;
    let instruments = src.instruments.iter().map(|s| instrument(src, s)).collect();
    let settings = src.solver;
    settings.validate().map_err(|e| invalid(&format!("solver.{}", e.field), e.to_string()))?;
    Ok(SceneSpec { name: src.name.clone(), model, groups: tagged.groups, instruments, settings, surface_nodes: None })
}
