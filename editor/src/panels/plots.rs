//! The plots under the viewport: each instrument's reaction force, and the time per step; with
//! an instrument driven by the mouse, the haptic loop's force at 1 kHz too.

use eframe::egui;
use egui_plot::{Legend, Line, Plot};

use crate::app::PreviewState;

/// The force and step-time plots of the preview.
pub(crate) fn plots_ui(ui: &mut egui::Ui, preview: &PreviewState) {
    ui.columns(2, |cols| {
        Plot::new("forces").height(110.0).legend(Legend::default()).x_axis_label("s").y_axis_label("N").show(
            &mut cols[0],
            |p| {
                for f in &preview.forces {
                    p.line(Line::new(f.name.clone(), f.points.clone()));
                }
            },
        );
        Plot::new("ms").height(110.0).x_axis_label("s").y_axis_label("ms / step").show(&mut cols[1], |p| {
            p.line(Line::new("step time", preview.ms_trace.clone()));
        });
    });
    if !preview.haptic.is_empty() {
        Plot::new("haptic")
            .height(90.0)
            .legend(Legend::default())
            .x_axis_label("loop time, s")
            .y_axis_label("N")
            .show(ui, |p| p.line(Line::new("haptic loop force (1 kHz, driven instrument)", preview.haptic.clone())));
    }
}
