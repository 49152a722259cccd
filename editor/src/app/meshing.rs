//! The mesh sub-state: the background meshing job and its report, the grid it gave (or the box
//! scenario's), the tagged mesh shown; importing a surface, re-meshing, collecting a finished job.

use std::path::Path;
use std::sync::Arc;

use fissure::TetMesh;
use fissure::scenario::{MeshSource, ScenarioSource, Selector, Tagged};

use crate::meshing::{MeshJob, MeshedRequest};

use super::EditorApp;

/// The document's mesh.
pub struct MeshState {
    /// The running meshing job, if any.
    pub(crate) job: Option<MeshJob>,
    /// The mesh result of a surface scenario (report and quality).
    pub result: Option<MeshedRequest>,
    /// The reader's report of a volume mesh scenario (what was read, repaired and measured).
    pub volume_report: Option<String>,
    /// Target node count for meshing.
    pub target_nodes: usize,
    /// What `grid` was built from (the source's mesh, without `expect_tets`).
    pub(crate) grid_key: Option<MeshSource>,
    /// The untagged tetrahedra, SI units.
    pub(crate) grid: Option<Arc<TetMesh>>,
    /// The tagged mesh shown (regions and groups applied).
    pub tagged: Option<Tagged>,
    /// Why tagging failed.
    pub tag_error: Option<String>,
    /// Distances from the mesh boundary to the scan (computed when first shown).
    pub(crate) scan_distances: Option<super::scan::ScanDistances>,
    /// The finer region the next re-mesh asks for (the mesh panel's fields).
    pub refine: RefineDraft,
}

/// The mesh panel's finer region: a ball meshed `factor` times finer on a graded lattice, in the
/// scenario's units. Applied by a re-mesh (as the source's `refine`). A scenario's own finer
/// region of another shape (a box, a band) is kept as it is unless a ball replaces it.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineDraft {
    /// Whether the re-mesh grades the lattice toward the ball.
    pub on: bool,
    /// 2, 4, 8 or 16.
    pub factor: u32,
    /// The ball's centre (scenario units).
    pub centre: [f64; 3],
    /// Its radius (scenario units).
    pub radius: f64,
    /// The surface the fields were set for, from its source's `refine` or around its mesh
    /// (once per surface: after that they are the user's).
    pub(crate) filled_for: Option<String>,
    /// The source's finer region where it is not a ball: kept by a re-mesh with `on` off.
    pub kept: Option<fissure::scenario::Refine>,
}

impl Default for RefineDraft {
    fn default() -> Self {
        Self { on: false, factor: 4, centre: [0.0; 3], radius: 10.0, filled_for: None, kept: None }
    }
}

impl RefineDraft {
    /// Sets the fields for the surface at `path` once: from `refine` where it is a ball, else
    /// off (another shape kept), around the middle of the mesh (`lo..hi`, scenario units) with a
    /// radius of a tenth of its diagonal.
    pub(crate) fn fill(&mut self, path: &str, refine: Option<&fissure::scenario::Refine>, lo: [f64; 3], hi: [f64; 3]) {
        if self.filled_for.as_deref() == Some(path) {
            return;
        }
        self.filled_for = Some(path.to_string());
        self.kept = None;
        if let Some(fissure::scenario::Refine { select: Selector::Sphere { centre, radius }, factor }) = refine {
            (self.on, self.factor, self.centre, self.radius) = (true, *factor, *centre, *radius);
            return;
        }
        self.on = false;
        self.kept = refine.cloned();
        self.centre = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
        self.radius = 0.1 * (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    }

    /// The source's `refine` this draft asks for.
    pub fn refine(&self) -> Option<fissure::scenario::Refine> {
        if !self.on {
            return self.kept.clone();
        }
        Some(fissure::scenario::Refine {
            select: Selector::Sphere { centre: self.centre, radius: self.radius },
            factor: self.factor,
        })
    }
}

impl Default for MeshState {
    fn default() -> Self {
        Self {
            job: None,
            result: None,
            volume_report: None,
            target_nodes: 10_000,
            grid_key: None,
            grid: None,
            tagged: None,
            tag_error: None,
            scan_distances: None,
            refine: RefineDraft::default(),
        }
    }
}

/// What decides the grid: the source's mesh, without the tetrahedron count painted lists pin.
pub(crate) fn mesh_key(src: &ScenarioSource) -> MeshSource {
    let mut m = src.mesh.clone();
    if let MeshSource::Surface { expect_tets, .. }
    | MeshSource::Volume { expect_tets, .. }
    | MeshSource::Labels { expect_tets, .. } = &mut m
    {
        *expect_tets = None;
    }
    m
}

/// After an import set the source's mesh: the regions, groups, carving and instruments painted
/// or placed on another mesh mean nothing on this one, and the scenario takes the file's `name`.
fn replace_mesh(s: &mut ScenarioSource, name: String) {
    s.regions.clear();
    s.groups.clear();
    s.carve.clear();
    s.instruments.clear();
    s.name = name;
}

/// Keeps the source's first material and adds a copy of it per file id, named `<prefix> <id>`:
/// the `mesh.regions` map from each id to its material.
fn material_per_id(
    s: &mut ScenarioSource,
    ids: impl Iterator<Item = i64>,
    prefix: &str,
) -> std::collections::BTreeMap<String, String> {
    let base = s.materials[0].clone();
    s.materials.truncate(1);
    let mut regions = std::collections::BTreeMap::new();
    for id in ids {
        let name = format!("{prefix} {id}");
        s.materials.push(fissure::scenario::MaterialSource { name: name.clone(), colour: None, ..base.clone() });
        regions.insert(id.to_string(), name);
    }
    regions
}

impl EditorApp {
    /// Collects a finished meshing job: the grid, then tags.
    pub(crate) fn poll_meshing(&mut self) {
        let Some(job) = &self.mesh.job else { return };
        let Some(result) = job.poll() else { return };
        self.mesh.job = None;
        match result {
            Ok(r) => {
                let u = self.doc.source.units.scale();
                let mut t = TetMesh::new(r.mesh.nodes.iter().map(|p| p.map(|x| x * u)).collect(), r.mesh.tets.clone());
                t.fix_orientation();
                self.message(format!("meshed: {} nodes, {} tetrahedra", t.num_nodes(), t.num_tets()));
                self.mesh.grid = Some(Arc::new(t));
                self.mesh.grid_key = Some(mesh_key(&self.doc.source));
                self.mesh.result = Some(r);
                self.mesh.scan_distances = None;
                self.retag();
                self.frame_all();
            }
            Err(e) => {
                self.mesh.tag_error = Some(format!("meshing failed: {e}"));
                self.message(format!("meshing failed: {e}"));
            }
        }
    }

    /// Whether a meshing job runs.
    pub fn meshing(&self) -> bool {
        self.mesh.job.is_some()
    }

    /// Waits for a running meshing job (tests, batch use).
    pub fn wait_meshing(&mut self) {
        if let Some(job) = self.mesh.job.take() {
            let r = job.wait();
            let (tx, rx) = std::sync::mpsc::channel();
            let _ = tx.send(r);
            self.mesh.job = Some(MeshJob::finished(rx));
            self.poll_meshing();
        }
    }

    /// Imports a surface file as the scenario's mesh and starts meshing it.
    pub fn import_surface(&mut self, path: &Path) {
        // Check the file reads before changing the document: a bad file leaves it as it was.
        if let Err(e) = fissure_preprocess::import::read_surface(path) {
            self.message(format!("could not import {}: {e}", path.display()));
            return;
        }
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let target = self.mesh.target_nodes;
        self.commit(|s| {
            s.mesh = MeshSource::Surface {
                path: path.display().to_string(),
                target_nodes: Some(target),
                spacing: None,
                refine: None,
                expect_tets: None,
            };
            replace_mesh(s, path.file_stem().map_or("surface".into(), |n| n.to_string_lossy().into_owned()));
        });
        self.message(format!("importing {}", path.display()));
    }

    /// Imports a surface (meshed in the background) or a volume mesh (read at once) as the
    /// scenario's mesh, by the file's extension.
    pub fn import_mesh_file(&mut self, path: &Path) {
        if fissure_preprocess::import::is_volume_path(path) {
            self.import_volume(path);
        } else if fissure_preprocess::import::is_label_path(path) {
            self.import_labels(path);
        } else {
            self.import_surface(path);
        }
    }

    /// Imports a volume mesh file (TetGen, Gmsh, VTU) as the scenario's mesh. A file with more
    /// than one region id gets a material per region (copies of the first material, named
    /// `region <id>`), mapped in `mesh.regions`, so that its regions show at once.
    pub fn import_volume(&mut self, path: &Path) {
        let read = match fissure_preprocess::scenario::read_volume(path) {
            Ok(r) => r,
            Err(e) => {
                self.message(format!("could not import {}: {e}", path.display()));
                return;
            }
        };
        let ids: std::collections::BTreeSet<i64> = read.volume.regions.iter().flatten().copied().collect();
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let warnings = read.volume.warnings.len();
        self.mesh.job = None;
        self.mesh.result = None;
        self.commit(|s| {
            let regions =
                if ids.len() > 1 { material_per_id(s, ids.iter().copied(), "region") } else { Default::default() };
            s.mesh = MeshSource::Volume { path: path.display().to_string(), regions, expect_tets: None };
            replace_mesh(s, path.file_stem().map_or("volume".into(), |n| n.to_string_lossy().into_owned()));
        });
        self.message(format!(
            "imported {}: {} nodes, {} tetrahedra, {} regions, {warnings} warnings",
            path.display(),
            read.volume.report.nodes,
            read.volume.report.tets,
            ids.len()
        ));
        self.frame_all();
    }

    /// Imports a label volume (NIfTI, MGH/MGZ) as the scenario's mesh, meshed at the target node
    /// count with every label but 0 as tissue and a material per label (copies of the first,
    /// named `label <id>`), mapped in `mesh.regions`.
    pub fn import_labels(&mut self, path: &Path) {
        let volume = match fissure_preprocess::import::read_labels(path) {
            Ok(v) => v,
            Err(e) => {
                self.message(format!("could not import {}: {e}", path.display()));
                return;
            }
        };
        let ids: Vec<i64> = volume.label_counts().into_iter().map(|(l, _)| l).collect();
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let target = self.mesh.target_nodes;
        self.mesh.job = None;
        self.mesh.result = None;
        self.commit(|s| {
            let regions = material_per_id(s, ids.iter().copied(), "label");
            s.units = fissure::scenario::LengthUnit::Mm;
            s.mesh = MeshSource::Labels {
                path: path.display().to_string(),
                target_nodes: Some(target),
                spacing: None,
                include: Vec::new(),
                refine: None,
                interfaces: Some(fissure::scenario::LabelInterfaces::Cut),
                regions,
                expect_tets: None,
            };
            replace_mesh(s, path.file_name().map_or("labels".into(), |n| n.to_string_lossy().into_owned()));
        });
        self.message(format!("imported {}: {} labels", path.display(), ids.len()));
        self.frame_all();
    }

    /// Re-meshes the current surface or label volume at the target node count, with the mesh
    /// panel's finer region (none when it is off). Painted lists refer to the old mesh and are
    /// dropped.
    pub fn remesh(&mut self) {
        let target = self.mesh.target_nodes;
        let (MeshSource::Surface { path, refine: current, .. } | MeshSource::Labels { path, refine: current, .. }) =
            &self.doc.source.mesh
        else {
            return;
        };
        // The panel's fields stand for this surface only once they were filled from it (its
        // mesh shown); before that the source's own finer region stays as it is.
        let graded = if self.mesh.refine.filled_for.as_deref() == Some(path.as_str()) {
            self.mesh.refine.refine()
        } else {
            current.clone()
        };
        if let Some(Err(why)) = graded.as_ref().map(fissure::scenario::Refine::check) {
            self.message(format!("cannot re-mesh with this finer region: {why}"));
            return;
        }
        self.mesh.job = None;
        self.commit(|s| {
            if let MeshSource::Labels { interfaces, expect_tets, .. } = &mut s.mesh {
                // The mode the mesh was made with, before the pin that decides it goes.
                *interfaces = Some(fissure::scenario::LabelInterfaces::resolve(*interfaces, *expect_tets));
            }
            if let MeshSource::Surface { target_nodes, spacing, expect_tets, refine, .. }
            | MeshSource::Labels { target_nodes, spacing, expect_tets, refine, .. } = &mut s.mesh
            {
                *target_nodes = Some(target);
                *spacing = None;
                *expect_tets = None;
                *refine = graded;
            }
            // Lists refer to the old mesh.
            s.regions.retain(|r| !matches!(r.select, Selector::List(_)));
            s.groups.retain(|g| !matches!(g.select, Selector::List(_)));
        });
    }

    /// Cancels a running meshing job (it reports "cancelled" when it stops).
    pub(crate) fn cancel_meshing(&self) {
        if let Some(j) = &self.mesh.job {
            j.cancel();
        }
    }
}
