//! The status bar: the last message, the UI frame time, whether the document is modified.

use eframe::egui;

use crate::app::EditorApp;

impl EditorApp {
    /// The status bar.
    pub(crate) fn status_bar_ui(&self, ui: &mut egui::Ui) {
        let u = self.doc.source.units.scale();
        let unit = self.unit_name();
        ui.horizontal(|ui| {
            ui.label(self.dialogs.messages.last().cloned().unwrap_or_default());
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                if let Some(d) = self.ruler_distance() {
                    ui.label(format!("ruler {:.3} {unit}", d / u));
                }
                if let Some((_, _, _, Some(h))) = self.view.hover_hit.filter(|_| self.view.hover.is_some()) {
                    let p = h.point.map(|c| c / u);
                    ui.label(format!("({:.2}, {:.2}, {:.2}) {unit}", p[0], p[1], p[2]));
                }
                if let Some((ms, _)) = self.frame_time_median_ms() {
                    ui.label(format!("UI {ms:.1} ms/frame"));
                }
                if self.doc.dirty {
                    ui.label("modified");
                }
            });
        });
    }
}
