//! What compiling a source asks of the tools the caller hands in (the `preprocess` crate
//! provides them): surface meshing requests and results, point-in-surface loaders.

use super::{InsideLoader, MeshSource, ScenarioError, ToolError};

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
    /// How finely to mesh it (the coarse lattice, where a region is refined).
    pub resolution: MeshResolution,
    /// A region meshed on a finer lattice, checked ([`super::Refine::check`]).
    pub refine: Option<super::Refine>,
}

impl MeshSource {
    /// The request a `[mesh] kind = "surface"` makes of the mesher, its file resolved against
    /// `base` (`None` for a generated mesh). Refuses a source that gives both or neither of
    /// `target_nodes` and `spacing` (`path` names the scenario file in the error). What
    /// compiling meshes, and what the editor meshes.
    pub fn surface_request(&self, path: &str, base: &std::path::Path) -> Result<Option<SurfaceRequest>, ScenarioError> {
        match self {
            MeshSource::Box { .. } | MeshSource::Volume { .. } | MeshSource::Labels { .. } => Ok(None),
            MeshSource::Surface { path: file, target_nodes, spacing, refine, .. } => {
                surface_request(file, *target_nodes, *spacing, refine.as_ref(), path, base).map(Some)
            }
        }
    }
}

/// The request of a surface mesh source's keys; see [`MeshSource::surface_request`].
pub(super) fn surface_request(
    file: &str,
    target_nodes: Option<usize>,
    spacing: Option<f64>,
    refine: Option<&super::Refine>,
    path: &str,
    base: &std::path::Path,
) -> Result<SurfaceRequest, ScenarioError> {
    let resolution = MeshResolution::from_keys(target_nodes, spacing).ok_or_else(|| ScenarioError::Invalid {
        path: path.into(),
        field: "mesh".into(),
        what: "give exactly one of target_nodes and spacing".into(),
    })?;
    if let Some(Err(what)) = refine.map(super::Refine::check) {
        return Err(ScenarioError::Invalid { path: path.into(), field: "mesh.refine".into(), what });
    }
    Ok(SurfaceRequest { path: base.join(file), resolution, refine: refine.cloned() })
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
    /// Per node, how far the boundary and the surface are apart there (file unit, both ways:
    /// the node's distance to the surface, and that of the surface vertices nearest it); NaN
    /// off the boundary. Empty when the mesher did not measure it.
    pub boundary_distance: Vec<f32>,
}

/// Turns a surface request into tetrahedra (the `preprocess` crate provides one; the core
/// does not mesh surfaces itself).
pub type SurfaceMesher<'a> = &'a dyn Fn(&SurfaceRequest) -> Result<MeshedSurface, ToolError>;

/// A tetrahedral mesh read from a file and checked, in the file's unit, with the file's region
/// ids and a report to show.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadedVolume {
    /// Node positions (file unit); every node belongs to a tetrahedron.
    pub nodes: Vec<[f64; 3]>,
    /// Positively oriented tetrahedra, in file order.
    pub tets: Vec<[u32; 4]>,
    /// The file's region id of each tetrahedron, where it gives them.
    pub regions: Option<Vec<i64>>,
    /// The length unit the file records, in metres (`None`: the file records none, and the
    /// scenario's `units` are taken).
    pub metres_per_unit: Option<f64>,
    /// A human-readable report: what was read, repaired and measured, then the warnings.
    pub report: String,
}

/// Reads and checks a volume mesh file (the `preprocess` crate provides one).
pub type VolumeLoader<'a> = &'a dyn Fn(&std::path::Path) -> Result<LoadedVolume, ToolError>;

/// How a label volume's mesh follows the interfaces between its labels (`[mesh] interfaces`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LabelInterfaces {
    /// The lattice cut by the interfaces (the default): the regions conform to the label map.
    /// A label thinner than the lattice spacing between two lattice points is missed, so its
    /// volume can come out low (the mesher's report gives each label's volume both ways).
    #[default]
    Cut,
    /// Each tetrahedron takes the label at its centroid: a staircase of whole tetrahedra within
    /// about one tetrahedron of the interface, whose volumes follow thin labels on average.
    Centroid,
}

impl LabelInterfaces {
    /// The mode a source's `[mesh]` asks for: its `interfaces`, or, where it has none, `Cut`,
    /// except for a source whose painted lists are pinned to a tetrahedron count
    /// (`expect_tets`): one saved before cutting existed, whose lists were painted on the
    /// centroid-labelled mesh, keeps that mesh. (The editor writes the mode when it pins.)
    pub fn resolve(interfaces: Option<LabelInterfaces>, expect_tets: Option<usize>) -> LabelInterfaces {
        match (interfaces, expect_tets) {
            (Some(mode), _) => mode,
            (None, Some(_)) => LabelInterfaces::Centroid,
            (None, None) => LabelInterfaces::Cut,
        }
    }
}

/// What a scenario asks the label-map mesher for (`[mesh] kind = "labels"`).
#[derive(Clone, Debug, PartialEq)]
pub struct LabelRequest {
    /// The label volume, resolved against the scenario file's folder.
    pub path: std::path::PathBuf,
    /// How finely to mesh it.
    pub resolution: MeshResolution,
    /// The labels that make the tissue (empty: every label but 0).
    pub include: Vec<i64>,
    /// A region meshed on a finer lattice, checked ([`super::Refine::check`]).
    pub refine: Option<super::Refine>,
    /// How the regions follow the label interfaces.
    pub interfaces: LabelInterfaces,
}

/// Meshes a label volume: the tetrahedra in millimetres with each one's label as its region id
/// (the `preprocess` crate provides one).
pub type LabelMesher<'a> = &'a dyn Fn(&LabelRequest) -> Result<LoadedVolume, ToolError>;

/// What compiling a source may need beyond the core: a surface mesher, a volume mesh reader and
/// point-in-surface tests (all from the `preprocess` crate; the core does none of them).
#[derive(Clone, Copy, Default)]
pub struct Tools<'a> {
    /// Meshes `[mesh] kind = "surface"`.
    pub mesher: Option<SurfaceMesher<'a>>,
    /// Reads `[mesh] kind = "volume"`.
    pub volume: Option<VolumeLoader<'a>>,
    /// Meshes `[mesh] kind = "labels"`.
    pub labels: Option<LabelMesher<'a>>,
    /// Loads the surfaces of `inside-surface` selectors.
    pub inside: Option<InsideLoader<'a>>,
}
