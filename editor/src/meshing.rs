//! Surface import and meshing in the background, with progress and cancel, for the meshing
//! panel. The job runs the preprocess glue ([`fissure_preprocess::scenario::mesh_request`]),
//! the same read, check and stuffing `fissure compile` runs, so a saved scenario compiles to the
//! mesh the editor showed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};

use anyhow::{Result, anyhow};
use fissure::scenario::SurfaceRequest;
pub use fissure_preprocess::scenario::MeshedRequest;
use fissure_preprocess::scenario::mesh_request;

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
    rx: Receiver<Result<MeshedRequest>>,
}

impl MeshJob {
    /// Starts meshing what `request` asks for.
    pub fn start(request: SurfaceRequest) -> Self {
        use fissure_preprocess::progress::Progress;
        let shared = Arc::new(Shared::default());
        let (tx, rx) = mpsc::channel();
        let s = shared.clone();
        std::thread::spawn(move || {
            let result = mesh_request(&request, &*s);
            if result.is_ok() {
                s.update("done", 1.0);
            }
            let _ = tx.send(result.map_err(anyhow::Error::from));
        });
        Self { shared, rx }
    }

    /// A job that has already finished with `rx`'s result.
    pub(crate) fn finished(rx: Receiver<Result<MeshedRequest>>) -> Self {
        Self { shared: Arc::new(Shared::default()), rx }
    }

    /// Stage and fraction done.
    pub fn progress(&self) -> (String, f64) {
        self.shared.stage.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Asks the job to stop (it returns an error saying it was cancelled).
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// The result, once done.
    pub fn poll(&self) -> Option<Result<MeshedRequest>> {
        self.rx.try_recv().ok()
    }

    /// Waits for the result (tests and batch use).
    pub fn wait(self) -> Result<MeshedRequest> {
        self.rx.recv().unwrap_or_else(|_| Err(anyhow!("the meshing thread ended without a result")))
    }
}
