//! The glue between scenario compilation in the core ([`fissure::scenario`]) and this crate:
//! the one place that reads, checks and meshes the surface a scenario names
//! ([`mesh_request`]), and reads the surfaces of its `inside-surface` selectors
//! ([`inside_test`]). The command line (with progress bars), the editor (in the background, with
//! progress and cancel) and the tests all call these, so the same request gives the same mesh
//! everywhere; [`tools`] hands both to the core's `compile_with` / `load_with_tools` where no
//! progress is shown.

use std::path::{Path, PathBuf};

use fissure::scenario::{self, MeshResolution, MeshedSurface, SurfaceRequest, ToolError, Tools};

use crate::check::SurfaceReport;
use crate::import::{ImportError, read_surface};
use crate::progress::{NoProgress, Progress};
use crate::stuffing::{self, MeshReport, Resolution, StuffingError, TetMeshOut};

impl From<MeshResolution> for Resolution {
    fn from(r: MeshResolution) -> Self {
        match r {
            MeshResolution::TargetNodes(n) => Resolution::TargetNodes(n),
            MeshResolution::Spacing(h) => Resolution::Spacing(h),
        }
    }
}

/// Why a surface request could not be meshed; every variant names the surface file.
#[derive(Debug, thiserror::Error)]
pub enum MeshRequestError {
    /// The surface file did not read (the importer's error names the file, and the line where
    /// the format has lines).
    #[error(transparent)]
    Read(#[from] ImportError),
    /// The surface read but could not be meshed.
    #[error("{}: {source}", path.display())]
    Mesh {
        /// The surface file.
        path: PathBuf,
        /// The mesher's error.
        #[source]
        source: StuffingError,
    },
    /// The caller asked to stop ([`Progress::cancelled`]).
    #[error("{}: meshing was cancelled", path.display())]
    Cancelled {
        /// The surface file.
        path: PathBuf,
    },
}

/// A meshed surface request: the tetrahedra and everything shown about them.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshedRequest {
    /// What was meshed.
    pub request: SurfaceRequest,
    /// Nodes (in the surface's unit, which is the scenario file's) and positively oriented
    /// tetrahedra.
    pub mesh: TetMeshOut,
    /// The surface check.
    pub check: SurfaceReport,
    /// Quality and fidelity of the mesh: dihedral range, radius-ratio histogram, distances.
    pub report: MeshReport,
    /// The text report: the surface file, the check and the mesh report, one after the other.
    pub text: String,
}

impl From<MeshedRequest> for MeshedSurface {
    fn from(m: MeshedRequest) -> Self {
        MeshedSurface { nodes: m.mesh.nodes, tets: m.mesh.tets, report: m.text }
    }
}

/// Reads the surface `req` names, checks it and meshes its inside by isosurface stuffing
/// ([`stuffing::mesh_with`]) at the requested resolution, reporting each step to `progress`;
/// stops with [`MeshRequestError::Cancelled`] between steps, or within meshing, when
/// `progress` asks.
pub fn mesh_request(req: &SurfaceRequest, progress: &dyn Progress) -> Result<MeshedRequest, MeshRequestError> {
    let path = &req.path;
    let cancelled = || MeshRequestError::Cancelled { path: path.clone() };
    let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
    progress.begin(&format!("reading {name}"));
    let surface = read_surface(path)?;
    if progress.cancelled() {
        return Err(cancelled());
    }
    progress.begin("checking the surface");
    let check = crate::check::check(&surface);
    if progress.cancelled() {
        return Err(cancelled());
    }
    let (mesh, report) = stuffing::mesh_with(&surface, req.resolution.into(), progress).map_err(|e| match e {
        StuffingError::Cancelled => cancelled(),
        source => MeshRequestError::Mesh { path: path.clone(), source },
    })?;
    let text = format!("{}\n{check}\n{report}", path.display());
    Ok(MeshedRequest { request: req.clone(), mesh, check, report, text })
}

/// The point-in-surface test of an `inside-surface` selector: reads the surface file and tests
/// points by its winding number ([`crate::inside::InsideTest`]).
pub fn inside_test(path: &Path) -> Result<scenario::InsideTest, ImportError> {
    let surface = read_surface(path)?;
    let test = crate::inside::InsideTest::new(&surface);
    Ok(Box::new(move |p| test.contains(p)))
}

/// [`mesh_request`] without progress, as the core's [`scenario::SurfaceMesher`] takes it.
pub fn mesher(req: &SurfaceRequest) -> Result<MeshedSurface, ToolError> {
    Ok(mesh_request(req, &NoProgress)?.into())
}

/// [`inside_test`] as the core's [`scenario::InsideLoader`] takes it.
pub fn inside_loader(path: &Path) -> Result<scenario::InsideTest, ToolError> {
    Ok(inside_test(path)?)
}

/// Both tools for scenario compilation, without progress: [`mesher`] and [`inside_loader`].
pub fn tools() -> Tools<'static> {
    Tools { mesher: Some(&mesher), inside: Some(&inside_loader) }
}
