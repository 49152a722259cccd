//! The glue between scenario compilation in the core ([`fissure::scenario`]) and this crate:
//! the one place that reads, checks and meshes the surface a scenario names
//! ([`mesh_request`]), and reads the surfaces of its `inside-surface` selectors
//! ([`inside_test`]). The command line (with progress bars), the editor (in the background, with
//! progress and cancel) and the tests all call these, so the same request gives the same mesh
//! everywhere; [`tools`] hands both to the core's `compile_with` / `load_with_tools` where no
//! progress is shown.

use std::path::{Path, PathBuf};

use fissure::scenario::{
    self, LabelRequest, LoadedVolume, MeshResolution, MeshedSurface, SurfaceRequest, ToolError, Tools,
};

use crate::check::SurfaceReport;
use crate::import::{ImportError, read_surface};
use crate::progress::{NoProgress, Progress};
use crate::stuffing::{self, MeshReport, Resolution, StuffingError, TetMeshOut};
use crate::volume::CheckedVolume;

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
    /// The text report: the surface file, the check and the mesh report, one after the other,
    /// then the warnings (each on a line starting `warning: `).
    pub text: String,
    /// What is probably wrong with the surface or the mesh ([`surface_warnings`], and what the
    /// reader left out of the file).
    pub warnings: Vec<String>,
    /// The surface as read (the file's unit): what the editor overlays on the mesh.
    pub surface: crate::Surface,
}

/// A size outside what a brain or a piece of one is in millimetres, for a format whose unit is
/// millimetres ([`crate::import::surface_unit_is_mm`]): 0.17 across is a brain in metres, not
/// in these files.
pub fn extent_warning_mm(diagonal: f64) -> Option<String> {
    (!(1.0..=1000.0).contains(&diagonal)).then(|| {
        format!(
            "the surface is {diagonal:.3e} mm across, and its format stores millimetres: a brain is about 170 mm (were the coordinates written in another unit, or scaled?)"
        )
    })
}

/// A surface whose bounding-box diagonal (in the file's unit, which the file does not say) is
/// neither a brain's size in millimetres (1 to 1,000) nor in metres (0.001 to 1): the warning says
/// what it would be in each.
pub fn extent_warning(diagonal: f64) -> Option<String> {
    let as_mm = (1.0..=1000.0).contains(&diagonal);
    let as_m = (1e-3..=1.0).contains(&diagonal);
    (!(as_mm || as_m)).then(|| {
        format!(
            "the surface is {diagonal:.3e} file units across: {:.3e} m if they are millimetres, {diagonal:.3e} m if metres; a brain is about 0.17 m (check the file's unit and the scenario's `units`)",
            diagonal * 1e-3
        )
    })
}

/// A meshed volume further than this from the volume the surface encloses (relative) is
/// warned about: the mesh's boundary follows a closed surface to within a few per cent at the
/// resolutions used (the shipped hemisphere: -9% at 9,400 nodes), an open surface or a fin is off
/// by far more (+34% to +68% in the cases this was measured on).
pub const VOLUME_MISMATCH_WARN: f64 = 0.15;

/// What is probably wrong with a surface that was meshed anyway (holes are [`open_warning`]'s):
/// fins and other non-manifold edges,
/// neighbours wound against each other, faces wound inward, self-intersections, and a meshed
/// volume far from the surface's.
pub fn surface_warnings(check: &SurfaceReport, report: &MeshReport) -> Vec<String> {
    let mut w = Vec::new();
    if check.non_manifold_edges > 0 || check.non_manifold_vertices > 0 {
        w.push(format!(
            "the surface is not manifold: {} edges with more than two faces (fins, T-junctions) and {} vertices joining separate fans",
            check.non_manifold_edges, check.non_manifold_vertices
        ));
    }
    if check.inconsistent_edges > 0 {
        w.push(format!(
            "{} edges join faces wound against each other (flipped faces): the enclosed volume and the inside test are unreliable there",
            check.inconsistent_edges
        ));
    }
    if check.orientation == crate::check::Orientation::Inward && check.is_consistently_oriented() {
        w.push("every face is wound inward (negative enclosed volume); the mesh is the same, but the file's normals point into the tissue".into());
    }
    if check.self_intersections + check.folded_pairs > 0 {
        w.push(format!(
            "the surface intersects itself: {} triangles in {}{} intersecting pairs",
            check.self_intersecting_triangles,
            check.self_intersections + check.folded_pairs,
            if check.self_intersections_capped { "+ (search stopped)" } else { "" }
        ));
    }
    // An open surface's own signed volume means nothing: the open warning compares with the
    // surface with its holes filled instead.
    if report.surface_volume > 0.0 && check.boundary_edges == 0 {
        let mismatch = report.volume / report.surface_volume - 1.0;
        if mismatch.abs() > VOLUME_MISMATCH_WARN {
            w.push(format!(
                "the mesh's volume {:.4e} is {:+.1}% off the {:.4e} the surface encloses (warned above {:.0}%): an open or non-manifold surface, or a spacing too coarse for thin parts",
                report.volume,
                100.0 * mismatch,
                report.surface_volume,
                100.0 * VOLUME_MISMATCH_WARN
            ));
        }
    }
    w
}

/// The warning for an open surface: its holes, the length of their boundary, and how far the
/// mesh's volume (inside by the generalised winding number, which closes the holes smoothly) is
/// from that of the surface with its holes filled by [`crate::check::repair_with`] (a fan per
/// hole): what the designer should compare before trusting the mesh near a hole.
pub fn open_warning(surface: &crate::Surface, check: &SurfaceReport, report: &MeshReport) -> String {
    let v = &surface.vertices;
    let length: f64 = crate::winding::open_edges(&surface.triangles)
        .iter()
        .filter(|e| e.iter().all(|&i| (i as usize) < v.len()))
        .map(|e| (0..3).map(|k| (v[e[1] as usize][k] - v[e[0] as usize][k]).powi(2)).sum::<f64>().sqrt())
        .sum();
    let options = crate::check::RepairOptions { max_hole_edges: usize::MAX, ..Default::default() };
    let filled = crate::check::repair_with(surface, &options).0.signed_volume().abs();
    let against = if filled > 0.0 {
        format!(
            "the mesh's volume {:.4e} is {:+.2}% off the {filled:.4e} the surface encloses with its holes filled",
            report.volume,
            100.0 * (report.volume / filled - 1.0)
        )
    } else {
        "the surface encloses no volume even with its holes filled".into()
    };
    format!(
        "the surface is open: {} boundary edges in {} holes, {length:.4e} file units of boundary; inside is decided by the generalised winding number (at 1/2), which closes the holes smoothly: {against} (close the holes in the editor's repair or in the source if that matters)",
        check.boundary_edges, check.holes
    )
}

impl From<MeshedRequest> for MeshedSurface {
    /// The mesh and its report, with each boundary node's distance to the surface (both ways:
    /// [`MeshReport::boundary_distance`]) for the compile report's figures per material.
    fn from(m: MeshedRequest) -> Self {
        MeshedSurface {
            nodes: m.mesh.nodes,
            tets: m.mesh.tets,
            report: m.text,
            boundary_distance: m.report.boundary_distance,
        }
    }
}

/// Reads the surface `req` names, checks it and meshes its inside by isosurface stuffing
/// ([`stuffing::mesh_with`], or [`stuffing::mesh_graded`] where it asks for a finer region) at
/// the requested resolution, reporting each step to `progress`;
/// stops with [`MeshRequestError::Cancelled`] between steps, or within meshing, when
/// `progress` asks.
pub fn mesh_request(req: &SurfaceRequest, progress: &dyn Progress) -> Result<MeshedRequest, MeshRequestError> {
    let path = &req.path;
    let cancelled = || MeshRequestError::Cancelled { path: path.clone() };
    let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
    progress.begin(&format!("reading {name}"));
    let (surface, mut warnings) = crate::import::read_surface_noting(path)?;
    if progress.cancelled() {
        return Err(cancelled());
    }
    progress.begin("checking the surface");
    let check = crate::check::check(&surface);
    if progress.cancelled() {
        return Err(cancelled());
    }
    let meshed = match &req.refine {
        None => stuffing::mesh_with(&surface, req.resolution.into(), progress),
        Some(refine) => {
            let none = fissure::scenario::SurfaceTests::default();
            let region = |p: [f64; 3]| refine.select.selects(0, p, &none);
            let grading = stuffing::Grading { factor: refine.factor, region: &region };
            stuffing::mesh_graded(&surface, req.resolution.into(), &grading, progress)
        }
    };
    let (mesh, report) = meshed.map_err(|e| match e {
        StuffingError::Cancelled => cancelled(),
        source => MeshRequestError::Mesh { path: path.clone(), source },
    })?;
    if check.boundary_edges > 0 {
        warnings.push(open_warning(&surface, &check, &report));
    }
    warnings.extend(surface_warnings(&check, &report));
    let (lo, hi) = surface.bounds();
    let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    let extent = if crate::import::surface_unit_is_mm(path) { extent_warning_mm } else { extent_warning };
    if let Some(w) = extent(diagonal) {
        warnings.push(w);
    }
    let mut text = format!(
        "{}\nframe: {}\nbounding box {lo:?} to {hi:?} in the file's unit (diagonal {diagonal:.6e})\n{check}\n{report}",
        path.display(),
        crate::import::assumed_frame(path)
    );
    for w in &warnings {
        text.push_str(&format!("\nwarning: {w}"));
    }
    Ok(MeshedRequest { request: req.clone(), mesh, check, report, text, warnings, surface })
}

/// A volume mesh file read and checked ([`crate::volume::check_volume`]), with its text report:
/// the file, the figures, then the warnings (each on a line starting `warning: `), including the
/// extent warning the surface path gives.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadVolume {
    /// The checked mesh.
    pub volume: CheckedVolume,
    /// The text report.
    pub text: String,
}

/// Reads the volume mesh at `path` and checks it; see [`ReadVolume`].
pub fn read_volume(path: &Path) -> Result<ReadVolume, ImportError> {
    let mut volume = crate::volume::check_volume(path, crate::import::read_volume(path)?)?;
    let (lo, hi) = volume.report.bounds;
    let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    if let Some(w) = extent_warning(diagonal) {
        volume.warnings.push(w.replace("the surface is", "the mesh is"));
    }
    let unit = match volume.metres_per_unit {
        Some(m) => format!("the file records its unit: {m} m"),
        None => "the file records no unit: the scenario's `units` say what it is".into(),
    };
    let mut text =
        format!("{}\nframe: {}; {unit}\n{}", path.display(), crate::import::assumed_frame(path), volume.report);
    for w in &volume.warnings {
        text.push_str(&format!("\nwarning: {w}"));
    }
    Ok(ReadVolume { volume, text })
}

/// Meshes the label volume `req` names ([`crate::labelmesh::mesh_labels`]), with the text
/// report: the file, its frame, the labels, the mesh report, the voxel against the meshed volume
/// of each label, then the reader's notes as warnings.
pub fn label_request(
    req: &LabelRequest,
    progress: &dyn Progress,
) -> Result<(crate::labelmesh::LabelMesh, String), MeshRequestError> {
    let path = &req.path;
    progress.begin("reading the label volume");
    let v = crate::import::read_labels(path)?;
    let none = fissure::scenario::SurfaceTests::default();
    let region = |p: [f64; 3]| req.refine.as_ref().is_some_and(|r| r.select.selects(0, p, &none));
    let grading = req.refine.as_ref().map(|r| stuffing::Grading { factor: r.factor, region: &region });
    let m = crate::labelmesh::mesh_labels(
        &v,
        &req.include,
        req.resolution.into(),
        grading.as_ref(),
        req.interfaces,
        progress,
    )
    .map_err(|e| match e {
        StuffingError::Cancelled => MeshRequestError::Cancelled { path: path.clone() },
        source => MeshRequestError::Mesh { path: path.clone(), source },
    })?;
    let mut text = format!("{}\n{}\n{}\n{}", path.display(), v.report(), m.report, m.volume_lines());
    for n in &v.notes {
        text.push_str(&format!("\nwarning: {n}"));
    }
    Ok((m, text))
}

/// [`label_request`] without progress, as the core's [`scenario::LabelMesher`] takes it: region
/// ids are the labels; lengths are millimetres.
pub fn label_mesher(req: &LabelRequest) -> Result<LoadedVolume, ToolError> {
    label_mesher_with(req, &NoProgress)
}

/// [`label_mesher`], reporting to `progress` (the command line's bars).
pub fn label_mesher_with(req: &LabelRequest, progress: &dyn Progress) -> Result<LoadedVolume, ToolError> {
    let (m, report) = label_request(req, progress)?;
    Ok(LoadedVolume {
        nodes: m.mesh.nodes,
        tets: m.mesh.tets,
        regions: Some(m.labels),
        metres_per_unit: Some(1e-3),
        report,
    })
}

/// [`read_volume`] as the core's [`scenario::VolumeLoader`] takes it.
pub fn volume_loader(path: &Path) -> Result<LoadedVolume, ToolError> {
    let r = read_volume(path)?;
    Ok(LoadedVolume {
        nodes: r.volume.mesh.nodes,
        tets: r.volume.mesh.tets,
        regions: r.volume.regions,
        metres_per_unit: r.volume.metres_per_unit,
        report: r.text,
    })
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

/// The tools for scenario compilation, without progress: [`mesher`], [`volume_loader`],
/// [`label_mesher`] and [`inside_loader`].
pub fn tools() -> Tools<'static> {
    Tools {
        mesher: Some(&mesher),
        volume: Some(&volume_loader),
        labels: Some(&label_mesher),
        inside: Some(&inside_loader),
    }
}
