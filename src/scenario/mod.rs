//! Scenario sources: the human-editable TOML a curriculum designer writes (and the editor's
//! document), compiled into a [`SceneSpec`] and from there into a package. Lengths in the file
//! are in the unit it declares (`units = "mm"` or `"m"`); the core works in SI.
//!
//! This build compiles generated meshes (`[mesh] kind = "box"`) tagged by selectors; surface
//! import and meshing come with the `preprocess` crate and feed the same compile.

use serde::Deserialize;
use thiserror::Error;

use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use crate::material::Material;
use crate::mesh::generate::box_grid;
use crate::model::Model;
use crate::scenes::SceneSpec;
use crate::solve::{CgSettings, PreconditionerKind};
use crate::step::{BoundaryPath, StepSettings};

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
}

/// Length unit of a source file.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub enum LengthUnit {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl LengthUnit {
    fn scale(self) -> f64 {
        match self {
            LengthUnit::Mm => 1e-3,
            LengthUnit::M => 1.0,
        }
    }
}

/// A region of space: selects tetrahedra by centroid, nodes by position.
#[derive(Clone, Debug, Deserialize, PartialEq)]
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

impl Selector {
    /// Whether `p` (in the file's unit) is selected.
    pub fn contains(&self, p: [f64; 3]) -> bool {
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
            // Index lists are resolved by `selects`; a list never matches a bare point.
            Selector::List(_) => false,
            Selector::Not(s) => !s.contains(p),
        }
    }

    /// Whether the item with `index` at position `p` (file unit) is selected.
    pub fn selects(&self, index: usize, p: [f64; 3]) -> bool {
        match self {
            Selector::List(ids) => ids.contains(&(index as u32)),
            Selector::Not(s) => !s.selects(index, p),
            other => other.contains(p),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Source {
    schema: u32,
    name: String,
    units: LengthUnit,
    mesh: MeshSource,
    materials: Vec<MaterialSource>,
    #[serde(default)]
    regions: Vec<RegionRule>,
    #[serde(default)]
    carve: Vec<Selector>,
    #[serde(default)]
    groups: Vec<GroupSource>,
    #[serde(default)]
    instruments: Vec<InstrumentSource>,
    #[serde(default)]
    solver: SolverSource,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
enum MeshSource {
    Box { nodes: [usize; 3], size: [f64; 3] },
    Surface { path: String, target_nodes: Option<usize>, spacing: Option<f64> },
}

/// What a scenario asks the surface mesher for (`[mesh] kind = "surface"`).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceRequest {
    /// The surface file, resolved against the scenario file's folder.
    pub path: std::path::PathBuf,
    /// About this many nodes.
    pub target_nodes: Option<usize>,
    /// Or this lattice spacing, in the file's unit.
    pub spacing: Option<f64>,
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
pub type SurfaceMesher<'a> = &'a dyn Fn(&SurfaceRequest) -> Result<MeshedSurface, String>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialSource {
    name: String,
    young_modulus_pa: f64,
    poisson_ratio: f64,
    density_kg_per_m3: f64,
    fracture_threshold_pa: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RegionRule {
    material: String,
    select: Selector,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GroupSource {
    name: String,
    select: Selector,
    #[serde(default = "all_axes")]
    axes: [bool; 3],
    #[serde(default)]
    velocity_per_s: Option<[f64; 3]>,
}

fn all_axes() -> [bool; 3] {
    [true; 3]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseSource {
    position: [f64; 3],
    length_axis: [f64; 3],
    thickness_axis: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
enum MotionSource {
    Velocity { start: PoseSource, velocity_per_s: [f64; 3] },
    Keyframes(Vec<KeyframeSource>),
    Pivot { start: PoseSource, pivot: [f64; 3], axis: [f64; 3], rate_rad_per_s: f64 },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct KeyframeSource {
    time_s: f64,
    pose: PoseSource,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct InstrumentSource {
    name: String,
    length: f64,
    width: f64,
    thickness: f64,
    motion: MotionSource,
}

#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct SolverSource {
    dt_ms: f64,
    rel_tol: f64,
    max_iter: usize,
    preconditioner: PreconditionerKind,
    rayleigh_mass: f64,
    rayleigh_stiffness: f64,
    gravity_m_per_s2: Option<[f64; 3]>,
}

impl Default for SolverSource {
    fn default() -> Self {
        let s = StepSettings::default();
        Self {
            dt_ms: s.dt_s * 1e3,
            rel_tol: s.cg.rel_tol,
            max_iter: s.cg.max_iter,
            preconditioner: s.preconditioner,
            rayleigh_mass: s.rayleigh_mass,
            rayleigh_stiffness: s.rayleigh_stiffness,
            gravity_m_per_s2: None,
        }
    }
}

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
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
    let base = path.parent().map(std::path::Path::to_path_buf).unwrap_or_default();
    compile_in(&text, &path.display().to_string(), &base, mesher)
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
    let src: Source =
        toml::from_str(text).map_err(|e| ScenarioError::Parse { path: path.into(), message: e.to_string() })?;
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    if src.schema != 1 {
        return Err(invalid("schema", format!("{} is not supported (this build reads schema 1)", src.schema)));
    }
    let u = src.units.scale();
    let mut mesh_report = None;
    let grid = match &src.mesh {
        MeshSource::Box { nodes, size } => {
            if nodes.iter().any(|&n| n < 2) || size.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
                return Err(invalid("mesh", format!("nodes {nodes:?} (each >= 2) and size {size:?} (each > 0)")));
            }
            box_grid(*nodes, size.map(|s| s * u))
        }
        MeshSource::Surface { path: file, target_nodes, spacing } => {
            let Some(mesher) = mesher else {
                return Err(invalid(
                    "mesh",
                    "a surface mesh needs the preprocess mesher (use the fissure command line)".into(),
                ));
            };
            if target_nodes.is_none() == spacing.is_none() {
                return Err(invalid("mesh", "give exactly one of target_nodes and spacing".into()));
            }
            let req = SurfaceRequest { path: base.join(file), target_nodes: *target_nodes, spacing: *spacing };
            let m = mesher(&req).map_err(|e| invalid("mesh.path", e))?;
            mesh_report = Some(m.report);
            let mut t = crate::mesh::TetMesh::new(m.nodes.iter().map(|p| p.map(|x| x * u)).collect(), m.tets);
            t.fix_orientation();
            t
        }
    };
    let in_file = |p: [f64; 3]| p.map(|x| x / u);
    let centroid = |nodes: &[u32; 4]| {
        let mut c = [0.0; 3];
        for &n in nodes {
            for k in 0..3 {
                c[k] += 0.25 * grid.rest[n as usize][k];
            }
        }
        in_file(c)
    };
    let material_index = |name: &str| src.materials.iter().position(|m| m.name == name);
    let mut region = vec![0u16; grid.num_tets()];
    for (i, rule) in src.regions.iter().enumerate() {
        let m = material_index(&rule.material).ok_or_else(|| {
            invalid(&format!("regions[{i}].material"), format!("'{}' is not among the materials", rule.material))
        })?;
        for (t, nodes) in grid.tets.iter().enumerate() {
            if rule.select.selects(t, centroid(nodes)) {
                region[t] = m as u16;
            }
        }
    }
    let keep: Vec<bool> =
        grid.tets.iter().enumerate().map(|(i, t)| !src.carve.iter().any(|s| s.selects(i, centroid(t)))).collect();
    let mut tagged = grid.clone();
    tagged.region = region;
    let mesh = crate::scenes::compact(&tagged, &keep);
    if mesh.tets.is_empty() {
        return Err(invalid("carve", "removes every tetrahedron".into()));
    }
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
    let model = Model::new(mesh, materials).map_err(|source| ScenarioError::Model { path: path.into(), source })?;
    let mut groups = Vec::new();
    for (i, g) in src.groups.iter().enumerate() {
        let nodes: Vec<u32> = (0..model.num_nodes() as u32)
            .filter(|&n| g.select.selects(n as usize, in_file(model.mesh.rest[n as usize])))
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
    let pose = |p: &PoseSource| InstrumentPose::aligned(p.position.map(|x| x * u), p.length_axis, p.thickness_axis);
    let instruments = src
        .instruments
        .iter()
        .map(|s| Instrument {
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
        })
        .collect();
    let s = &src.solver;
    if !(s.dt_ms > 0.0 && s.rel_tol > 0.0) {
        return Err(invalid("solver", format!("dt_ms {} and rel_tol {} must be > 0", s.dt_ms, s.rel_tol)));
    }
    let settings = StepSettings {
        dt_s: s.dt_ms * 1e-3,
        rayleigh_mass: s.rayleigh_mass,
        rayleigh_stiffness: s.rayleigh_stiffness,
        gravity_m_per_s2: s.gravity_m_per_s2,
        cg: CgSettings { rel_tol: s.rel_tol, max_iter: s.max_iter },
        preconditioner: s.preconditioner,
        boundary: BoundaryPath::Projected,
        ..StepSettings::default()
    };
    Ok((SceneSpec { name: src.name, model, groups, instruments, settings }, mesh_report))
}
