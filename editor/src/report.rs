//! The quick report ([`fissure::report`]) in the background, with progress and cancel, for the
//! export dialog: the sweep of solver settings against an f64 reference, then the stability
//! variants, on the CPU: the same functions `fissure report --quick --stability` runs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};

use fissure::BackendKind;
use fissure::report::stability::{self, VariantResult};
use fissure::report::{self, Progress, Report, ReportOptions, ReportSummary};
use fissure::scene::SceneSpec;

/// A finished report and what it was measured on.
#[derive(Clone, Debug)]
pub struct DoneReport {
    /// The sweep.
    pub report: Report,
    /// The stability variants, run at the scene's solver settings of the time.
    pub stability: Vec<VariantResult>,
    /// Those settings.
    pub stability_settings: fissure::StepSettings,
    /// The scenario source (as TOML) the report measured: a later edit makes it stale.
    pub source_toml: String,
}

impl DoneReport {
    /// The summary a package records at `settings` (`None`: the report has no run at them); the
    /// stability verdicts only when they were taken at `settings` too.
    pub fn summary(&self, settings: &fissure::StepSettings) -> Option<ReportSummary> {
        ReportSummary::of(&self.report, settings, Some((&self.stability_settings, &self.stability)))
    }
}

#[derive(Default)]
struct Shared {
    progress: Mutex<Option<Progress>>,
    cancel: AtomicBool,
}

/// A report running on its own thread.
pub struct ReportJob {
    shared: Arc<Shared>,
    rx: Receiver<Result<DoneReport, String>>,
}

impl ReportJob {
    /// Starts the quick report of `spec` (`source_toml`: the source it was compiled from).
    pub fn start(spec: SceneSpec, source_toml: String, options: ReportOptions) -> Self {
        let shared = Arc::new(Shared::default());
        let (tx, rx) = mpsc::channel();
        let s = shared.clone();
        std::thread::spawn(move || {
            let progress = |p: Progress| {
                if let Ok(mut slot) = s.progress.lock() {
                    *slot = Some(p);
                }
            };
            let result = report::run(&spec, &options, &progress, &s.cancel).and_then(|report| {
                let stability = stability::check(&spec, options.steps, BackendKind::Cpu, &progress, &s.cancel)?;
                Ok(DoneReport { report, stability, stability_settings: spec.settings, source_toml })
            });
            let _ = tx.send(result.map_err(|e| e.to_string()));
        });
        Self { shared, rx }
    }

    /// What runs now, and the fraction of the runs done (the sweep, then the stability
    /// variants).
    pub fn progress(&self) -> (String, f32) {
        match self.shared.progress.lock().ok().and_then(|p| p.clone()) {
            Some(p) => (p.label, p.done as f32 / p.total.max(1) as f32),
            None => ("starting".into(), 0.0),
        }
    }

    /// Asks the job to stop (it ends with the error "cancelled").
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// The result, once done.
    pub fn poll(&self) -> Option<Result<DoneReport, String>> {
        self.rx.try_recv().ok()
    }

    /// Waits for the result (tests and batch use).
    pub fn wait(self) -> Result<DoneReport, String> {
        self.rx.recv().unwrap_or_else(|_| Err("the report thread ended without a result".into()))
    }
}
