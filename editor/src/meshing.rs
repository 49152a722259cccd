//! Surface import and meshing in the background, with progress and cancel, for the meshing
//! panel. The steps are the command line's (`fissure compile`): read the surface, check it,
//! stuff its inside with tetrahedra; so a saved scenario compiles to the mesh the editor showed.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};

use fissure::scenario::{MeshedSurface, SurfaceRequest};
use fissure_preprocess::stuffing::{self, Resolution};

/// A meshed surface with its figures for the panel.
#[derive(Clone, Debug)]
pub struct MeshResult {
    /// What was meshed.
    pub request: SurfaceRequest,
    /// Nodes (surface unit) and tetrahedra, with the text report.
    pub meshed: MeshedSurface,
    /// Surface check report (text).
    pub check: String,
    /// Radius-ratio histogram, 10 bins over 0..1.
    pub radius_ratio_histogram: [usize; 10],
    /// Smallest and largest dihedral angle, degrees.
    pub dihedral_deg: [f64; 2],
}

/// Progress shared with the UI.
#[derive(Default)]
struct Shared {
    stage: Mutex<(String, f64)>,
    cancel: AtomicBool,
}

impl fissure_preprocess::progress::Progress for Shared {
    fn update(&self, stage: &str, fraction: f64) {
        if let Ok(mut s) = self.stage.lock() {
            *s = (stage.to_string(), fraction);
        }
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// A meshing job running on its own thread.
pub struct MeshJob {
    shared: Arc<Shared>,
    rx: Receiver<Result<MeshResult, String>>,
}

impl MeshJob {
    /// Starts meshing `path` (a surface file) to about `target_nodes` nodes or at `spacing`.
    pub fn start(path: PathBuf, target_nodes: Option<usize>, spacing: Option<f64>) -> Self {
        let shared = Arc::new(Shared::default());
        let (tx, rx) = mpsc::channel();
        let s = shared.clone();
        let request = SurfaceRequest { path, target_nodes, spacing };
        std::thread::spawn(move || {
            let _ = tx.send(run(&request, &s));
        });
        Self { shared, rx }
    }

    /// A job that has already finished with `rx`'s result.
    pub(crate) fn finished(rx: Receiver<Result<MeshResult, String>>) -> Self {
        Self { shared: Arc::new(Shared::default()), rx }
    }

    /// Stage and fraction done.
    pub fn progress(&self) -> (String, f64) {
        self.shared.stage.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Asks the job to stop (it returns an error "cancelled").
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// The result, once done.
    pub fn poll(&self) -> Option<Result<MeshResult, String>> {
        self.rx.try_recv().ok()
    }

    /// Waits for the result (tests and batch use).
    pub fn wait(self) -> Result<MeshResult, String> {
        self.rx.recv().unwrap_or_else(|_| Err("the meshing thread ended without a result".into()))
    }
}

/// Meshes synchronously (what the job runs; also the mesher the editor hands to compilation).
pub fn mesh_now(request: &SurfaceRequest) -> Result<MeshResult, String> {
    run(request, &Shared::default())
}

fn run(request: &SurfaceRequest, progress: &Shared) -> Result<MeshResult, String> {
    use fissure_preprocess::progress::Progress;
    let name = |p: &Path| p.display().to_string();
    progress.update("reading the surface", 0.0);
    let surface = fissure_preprocess::import::read_surface(&request.path).map_err(|e| e.to_string())?;
    if progress.cancelled() {
        return Err("cancelled".into());
    }
    progress.update("checking the surface", 0.0);
    let check = fissure_preprocess::check::check(&surface).to_string();
    if progress.cancelled() {
        return Err("cancelled".into());
    }
    let resolution = match (request.target_nodes, request.spacing) {
        (_, Some(h)) => Resolution::Spacing(h),
        (Some(n), None) => Resolution::TargetNodes(n),
        (None, None) => Resolution::TargetNodes(10_000),
    };
    let (m, report) = stuffing::mesh_with(&surface, resolution, progress).map_err(|e| {
        if matches!(e, stuffing::StuffingError::Cancelled) {
            "cancelled".to_string()
        } else {
            format!("{}: {e}", name(&request.path))
        }
    })?;
    progress.update("done", 1.0);
    Ok(MeshResult {
        request: request.clone(),
        radius_ratio_histogram: report.radius_ratio_histogram,
        dihedral_deg: [report.min_dihedral_deg, report.max_dihedral_deg],
        meshed: MeshedSurface {
            nodes: m.nodes,
            tets: m.tets,
            report: format!("{}\n{check}\n{report}", name(&request.path)),
        },
        check,
    })
}
