//! Progress reporting and cancelling of long steps, shared by meshing and its callers (the
//! command line's progress bars, the editor's background jobs).

use std::sync::atomic::{AtomicUsize, Ordering};

/// Receives the progress of a long step; implementations must be cheap (called often).
pub trait Progress: Sync {
    /// `stage` names the step ("winding numbers", "stencils", ...), `fraction` in [0, 1].
    fn update(&self, stage: &str, fraction: f64);
    /// A step that reports no fraction (reading a file, checking a surface) begins; it ends when
    /// the next stage is reported. By default, `update(stage, 0.0)`.
    fn begin(&self, stage: &str) {
        self.update(stage, 0.0);
    }
    /// Whether the caller asked to stop; a long step checks it and returns `StuffingError::Cancelled`.
    fn cancelled(&self) -> bool {
        false
    }
}

/// No progress reporting.
pub struct NoProgress;

impl Progress for NoProgress {
    fn update(&self, _: &str, _: f64) {}
}

/// Forwards to another [`Progress`] with a suffix on every stage name (" (sizing pass)").
pub(crate) struct Suffixed<'a> {
    pub inner: &'a dyn Progress,
    pub suffix: &'static str,
}

impl Progress for Suffixed<'_> {
    fn update(&self, stage: &str, fraction: f64) {
        self.inner.update(&format!("{stage}{}", self.suffix), fraction);
    }
    fn begin(&self, stage: &str) {
        self.inner.begin(&format!("{stage}{}", self.suffix));
    }
    fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
}

/// One stage of `total` work items, ticked from any thread; reports about every 1%.
pub(crate) struct Stage<'a> {
    progress: &'a dyn Progress,
    name: &'static str,
    total: usize,
    done: AtomicUsize,
}

impl<'a> Stage<'a> {
    pub fn new(progress: &'a dyn Progress, name: &'static str, total: usize) -> Self {
        progress.update(name, 0.0);
        Self { progress, name, total: total.max(1), done: AtomicUsize::new(0) }
    }

    /// Counts `k` more items done; `false` when the caller asked to stop.
    pub fn tick(&self, k: usize) -> bool {
        let before = self.done.fetch_add(k, Ordering::Relaxed);
        let step = (self.total / 100).max(1);
        if (before + k) / step != before / step {
            self.progress.update(self.name, ((before + k) as f64 / self.total as f64).min(1.0));
        }
        !self.progress.cancelled()
    }

    /// Reports the stage complete; `false` when the caller asked to stop.
    pub fn finish(&self) -> bool {
        self.progress.update(self.name, 1.0);
        !self.progress.cancelled()
    }
}
