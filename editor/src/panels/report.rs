//! The export dialog's report section: run the quick report with progress and cancel, its
//! summary (the error at the document's solver settings, the stability verdicts), the
//! recommendation, and two plots drawn from the same data as `fissure report`'s: the worst error
//! against ms per step with the Pareto front and the real-time budgets, and the instruments'
//! force over time for the reference, the document's setting and the recommended one.

use eframe::egui::{self, Color32, RichText};
use egui_plot::{HLine, Legend, Line, Plot, Points, VLine};
use fissure::report::stability::Verdict;
use fissure::report::{REAL_TIME_MS, Report, RunStatus};

use crate::app::EditorApp;

/// Errors below this are drawn at it (the error axis is log10).
const ERROR_FLOOR: f64 = 1e-9;

fn verdict_colour(v: Verdict) -> Color32 {
    match v {
        Verdict::Stable => Color32::from_rgb(40, 150, 40),
        Verdict::Warning => Color32::from_rgb(200, 140, 0),
        Verdict::Unstable => Color32::from_rgb(210, 40, 40),
        Verdict::NotApplicable => Color32::GRAY,
    }
}

impl EditorApp {
    /// The report section of the export dialog.
    pub(crate) fn report_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Accuracy and stability");
        if let Some(job) = &self.report.job {
            let (label, fraction) = job.progress();
            ui.add(egui::ProgressBar::new(fraction).text(format!("quick report: {label}")).animate(true));
            if ui.button("Cancel report").clicked() {
                self.cancel_report();
            }
            return;
        }
        let stale = self.report.done.is_some() && self.current_report().is_none();
        ui.horizontal(|ui| {
            let text = if stale { "Run the quick report again" } else { "Run the quick report" };
            if ui
                .button(text)
                .on_hover_text(
                    "the scene against an f64 reference over a sweep of solver settings, then the stiff and extreme \
                     variants (as `fissure report --quick --stability`)",
                )
                .clicked()
            {
                self.start_report();
            }
            if stale {
                ui.label(
                    RichText::new("the last report is out of date: the scenario changed")
                        .color(Color32::from_rgb(200, 140, 0)),
                );
            }
        });
        if let Some(e) = &self.report.error {
            ui.colored_label(Color32::from_rgb(210, 40, 40), format!("report: {e}"));
        }
        let Some(done) = self.current_report().cloned() else {
            if self.report.done.is_none() {
                ui.label("No report yet: the package will be exported without one.");
            }
            return;
        };
        match done.summary(&self.doc.source.solver) {
            Some(s) => {
                ui.label("Recorded in the package:");
                // The verdicts are shown once, coloured, below.
                for line in s.lines().into_iter().filter(|l| !l.starts_with("stability ")) {
                    let colour = if line.contains("UNSTABLE") || line.contains("OVER") {
                        Some(Color32::from_rgb(210, 40, 40))
                    } else {
                        None
                    };
                    match colour {
                        Some(c) => ui.colored_label(c, line),
                        None => ui.label(line),
                    };
                }
            }
            None => {
                ui.label(
                    "The document's solver settings are not among the measured ones: the package gets no summary.",
                );
            }
        }
        match done.report.recommended_run() {
            Some(r) => {
                let is_doc = r.config.settings == self.doc.source.solver;
                ui.horizontal(|ui| {
                    ui.label(format!(
                        "Recommended: {} ({:.2} ms per step, force error {:.3}%, displacement {:.3}%)",
                        r.config.label,
                        r.median_step_ms,
                        100.0 * r.force_error,
                        100.0 * r.displacement_error
                    ));
                    if !is_doc && ui.button("Use it").clicked() {
                        self.use_recommended();
                    }
                });
            }
            None => {
                ui.colored_label(Color32::from_rgb(210, 40, 40), "No measured setting is within the error budget.");
            }
        }
        ui.horizontal_wrapped(|ui| {
            for v in &done.stability {
                ui.label(RichText::new(format!("{}: {}", v.name, v.verdict)).color(verdict_colour(v.verdict)))
                    .on_hover_text(if v.reasons.is_empty() { v.change.clone() } else { v.reasons.join("; ") });
            }
        });
        ui.columns(2, |cols| {
            error_plot_ui(&mut cols[0], &done.report);
            force_plot_ui(&mut cols[1], &done.report);
        });
    }
}

/// Worst error (log10) against median ms per step, per knob, with the Pareto front.
fn error_plot_ui(ui: &mut egui::Ui, report: &Report) {
    let log = |e: f64| e.max(ERROR_FLOOR).log10();
    Plot::new("report-error")
        .height(260.0)
        .legend(Legend::default().position(egui_plot::Corner::RightBottom))
        .y_axis_min_width(44.0)
        .x_axis_label("median ms per step")
        .y_axis_label("worst error")
        .y_axis_formatter(|m, _| format!("{:.0e}", 10f64.powf(m.value)))
        .show(ui, |p| {
            let done: Vec<_> = report.runs.iter().filter(|r| r.status == RunStatus::Completed).collect();
            for knob in ["scene", "tolerance", "preconditioner", "warm start", "iteration cap", "time step", "backend"]
            {
                let pts: Vec<[f64; 2]> = done
                    .iter()
                    .filter(|r| r.config.knob == knob)
                    .map(|r| [r.median_step_ms, log(r.worst_error())])
                    .collect();
                if !pts.is_empty() {
                    p.points(Points::new(knob, pts).radius(4.0));
                }
            }
            let mut front: Vec<[f64; 2]> =
                done.iter().filter(|r| r.pareto).map(|r| [r.median_step_ms, log(r.worst_error())]).collect();
            front.sort_by(|a, b| a[0].total_cmp(&b[0]));
            p.line(Line::new("Pareto front", front));
            if let Some(r) = report.recommended_run() {
                p.points(
                    Points::new("recommended", vec![[r.median_step_ms, log(r.worst_error())]])
                        .radius(8.0)
                        .filled(false)
                        .color(Color32::RED),
                );
            }
            p.hline(HLine::new("budget", log(report.budget.force.min(report.budget.displacement))).color(Color32::RED));
            for (ms, name) in REAL_TIME_MS.iter().zip(["60 Hz", "30 Hz"]) {
                p.vline(VLine::new(name, *ms).color(Color32::GRAY));
            }
        });
}

/// Each instrument's force over time: the reference, the scene setting, the recommended one.
fn force_plot_ui(ui: &mut egui::Ui, report: &Report) {
    Plot::new("report-force")
        .height(260.0)
        .legend(Legend::default().position(egui_plot::Corner::LeftTop))
        .x_axis_label("s")
        .y_axis_label("|F|, N")
        .show(ui, |p| {
            let mut runs = vec![("reference", &report.reference), ("scene", report.scene_setting())];
            if let Some(r) = report.recommended_run() {
                runs.push(("recommended", r));
            }
            for (name, run) in runs {
                let per = (run.config.settings.dt_s / report.dt_s).round().max(1.0) as usize;
                for (g, group) in report.force_groups.iter().enumerate() {
                    let pts: Vec<[f64; 2]> = run
                        .force_n
                        .iter()
                        .enumerate()
                        .map(|(j, f)| [((j + 1) * per) as f64 * report.dt_s, f[g]])
                        .collect();
                    p.line(Line::new(format!("{name}: {group}"), pts));
                }
            }
        });
}
