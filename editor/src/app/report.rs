//! The export dialog's report: the quick report of the document run in the background
//! ([`crate::report::ReportJob`]), kept with the source it measured so that an edit makes it
//! stale, and the summary an export records in the package.

use fissure::StepSettings;
use fissure::report::{ReportOptions, ReportSummary};
use fissure::scenario::ScenarioSource;

use super::EditorApp;
use crate::report::{DoneReport, ReportJob};

/// Steps of the editor's quick report (as `fissure report --quick`).
pub const QUICK_STEPS: usize = 40;

/// The report job and its last result.
pub struct ReportState {
    /// The running job.
    pub job: Option<ReportJob>,
    /// The last finished report.
    pub done: Option<DoneReport>,
    /// Why the last report failed (or "cancelled").
    pub error: Option<String>,
    /// What the quick report runs.
    pub options: ReportOptions,
}

impl Default for ReportState {
    fn default() -> Self {
        Self {
            job: None,
            done: None,
            error: None,
            options: ReportOptions { steps: QUICK_STEPS, quick: true, confirm_rounds: 1, ..ReportOptions::default() },
        }
    }
}

/// The source as the report sees it: everything but the solver settings (the report measures
/// several; choosing another of them keeps the report current).
fn measured_source(src: &ScenarioSource) -> String {
    ScenarioSource { solver: StepSettings::default(), ..src.clone() }.to_toml()
}

impl EditorApp {
    /// Starts the quick report of the document (the sweep, then the stability variants).
    pub fn start_report(&mut self) {
        if self.report.job.is_some() {
            return;
        }
        match self.compile() {
            Ok(spec) => {
                let options = self.report.options.clone();
                self.report.error = None;
                self.report.job = Some(ReportJob::start(spec, measured_source(&self.doc.source), options));
                self.message("report started");
            }
            Err(e) => {
                self.report.error = Some(format!("the scenario does not compile: {e}"));
            }
        }
    }

    /// Cancels the running report.
    pub fn cancel_report(&mut self) {
        if let Some(job) = &self.report.job {
            job.cancel();
        }
    }

    /// Takes the report's result when it has finished.
    pub(crate) fn poll_report(&mut self) {
        let Some(result) = self.report.job.as_ref().and_then(ReportJob::poll) else { return };
        self.report.job = None;
        match result {
            Ok(done) => {
                let recommended =
                    done.report.recommended_run().map_or("none within the budget".into(), |r| r.config.label.clone());
                self.message(format!("report done in {:.1} s: recommended {recommended}", done.report.wall_s));
                self.report.done = Some(done);
            }
            Err(e) => {
                self.message(format!("report: {e}"));
                self.report.error = Some(e);
            }
        }
    }

    /// Waits for the running report (tests and batch use); true when it finished with a report
    /// (false: none was running, or it failed or was cancelled, `report.error` says why).
    pub fn wait_report(&mut self) -> bool {
        let Some(job) = self.report.job.take() else { return false };
        match job.wait() {
            Ok(done) => {
                self.report.done = Some(done);
                true
            }
            Err(e) => {
                self.report.error = Some(e);
                false
            }
        }
    }

    /// The last report, when it measured the document as it is now.
    pub fn current_report(&self) -> Option<&DoneReport> {
        self.report.done.as_ref().filter(|d| d.source_toml == measured_source(&self.doc.source))
    }

    /// The summary the export records: the current report at the document's solver settings.
    pub fn report_summary(&self) -> Option<ReportSummary> {
        self.current_report()?.summary(&self.doc.source.solver)
    }

    /// Sets the document's solver settings to the report's recommendation (one undo step).
    pub fn use_recommended(&mut self) {
        let Some(settings) = self.current_report().and_then(|d| d.report.recommended_run()).map(|r| r.config.settings)
        else {
            return;
        };
        self.commit(|s| s.solver = settings);
        self.message("solver settings set to the report's recommendation");
    }
}
