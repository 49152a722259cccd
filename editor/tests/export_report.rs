//! The export dialog's report, driven through egui_kittest on wgpu (lavapipe here and in CI):
//! the quick report runs in the background with progress and cancel, the dialog shows its
//! summary and recommendation, the exported package records the summary, and an edit makes the
//! report stale (the next export records none). Without a wgpu adapter the test prints why and
//! returns, unless `CI` is set, where a missing adapter is a failure.

mod common;

use std::path::Path;

use egui_kittest::kittest::Queryable;
use fissure::scenario::ScenarioSource;
use fissure_editor::document::Document;

/// The project's small scenario (an 8 mm cube pressed by a spatula).
fn small() -> ScenarioSource {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small-press.toml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    ScenarioSource::parse(&text, "small-press.toml").expect("source")
}

#[test]
fn the_export_dialog_runs_the_quick_report_and_the_package_records_its_summary() {
    if !common::adapter_available("editor export-report test") {
        return;
    }
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut h = common::harness(&tmp.path().join("state"));
    h.state_mut().set_document(Document::from_source(small(), None));
    h.state_mut().report.options.steps = 8;
    let pkg = tmp.path().join("small.fsp");
    h.state_mut().open_export_dialog(pkg.clone());
    h.step();
    h.step();
    h.get_by_label("No report yet: the package will be exported without one.");

    // Run it from the dialog: a long one shows progress and a cancel button, and cancelling
    // ends it with "cancelled".
    h.state_mut().report.options.steps = 5000;
    h.get_by_label("Run the quick report").click();
    h.step();
    assert!(h.state().report.job.is_some(), "{:?}", h.state().dialogs.messages);
    h.step();
    h.get_by_label("Cancel report").click();
    h.step();
    assert!(!h.state_mut().wait_report());
    assert_eq!(h.state().report.error.as_deref(), Some("cancelled"));
    h.step();
    h.get_by_label("report: cancelled");

    // A short one runs to its summary.
    h.state_mut().report.options.steps = 8;
    h.get_by_label("Run the quick report").click();
    h.step();
    assert!(h.state_mut().wait_report(), "{:?}", h.state().report.error);
    h.step();
    h.step();
    h.get_by_label("Recorded in the package:");
    // The dialog as a picture, for the documentation (docs/editor-report.png).
    if let Some(dir) = std::env::var_os("FISSURE_SCREENSHOT_DIR") {
        let image = h.render().expect("the dialog renders");
        image.save(Path::new(&dir).join("editor-report.png")).expect("write the screenshot");
    }
    let summary = h.state().report_summary().expect("a summary at the document's settings");
    assert_eq!(summary.settings, h.state().doc.source.solver);
    assert_eq!(summary.stability.len(), 12);
    assert!(h.state().current_report().and_then(|d| d.report.recommended_run()).is_some(), "a recommendation");

    // Export from the dialog: the package records the summary.
    h.get_by_label("Export package").click();
    h.step();
    assert!(h.state().dialogs.export_prompt.is_none(), "the dialog closed");
    let bytes = std::fs::read(&pkg).expect("exported");
    let m = fissure::package::manifest(&bytes, "small.fsp").expect("manifest");
    assert_eq!(m.report.as_ref(), Some(&summary), "{:?}", h.state().dialogs.messages);

    // Choosing the recommendation keeps the report current (it measured that setting too); an
    // edit of the tissue makes it stale, and the next export records no summary.
    h.state_mut().use_recommended();
    let rec = h.state().report_summary().expect("the recommended setting was measured");
    assert_eq!(rec.settings, h.state().doc.source.solver);
    // Its stability verdicts were taken at the document's former settings: not recorded.
    assert!(rec.stability.is_empty() || rec.settings == summary.settings);
    h.state_mut().commit(|s| s.materials[0].young_modulus_pa *= 2.0);
    assert!(h.state().current_report().is_none(), "an edit makes the report stale");
    h.state_mut().open_export_dialog(pkg.clone());
    h.step();
    h.step();
    h.get_by_label("Run the quick report again");
    assert!(h.state_mut().export(&pkg));
    let m = fissure::package::manifest(&std::fs::read(&pkg).expect("read"), "small.fsp").expect("manifest");
    assert!(m.report.is_none());
}
