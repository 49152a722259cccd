//! The status bar: the last message, the UI frame time, whether the document is modified.

use eframe::egui;

use crate::app::EditorApp;

impl EditorApp {
    /// The status bar.
    pub(crate) fn status_bar_ui(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            ui.label(self.dialogs.messages.last().cloned().unwrap_or_default());
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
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
