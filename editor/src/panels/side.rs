//! The side panel: the scenario's name and units, then the mesh, regions, tools, instruments,
//! solver, warnings and summary sections. Widgets here edit the source in place; what they changed in a
//! frame becomes an undo step (one per gesture).

use eframe::egui::{self, Color32};

use crate::app::EditorApp;

impl EditorApp {
    /// The side panel.
    pub(crate) fn side_panel_ui(&mut self, ui: &mut egui::Ui) {
        egui::ScrollArea::vertical().show(ui, |ui| {
            let before = self.doc.source.clone();
            ui.heading("Scenario");
            ui.horizontal(|ui| {
                ui.label("Name");
                ui.add(egui::TextEdit::singleline(&mut self.doc.source.name).hint_text("scenario name"));
            });
            ui.label(format!("Units: {:?} (lengths in the file)", self.doc.source.units).to_lowercase());
            egui::CollapsingHeader::new("Mesh").default_open(true).show(ui, |ui| self.mesh_panel_ui(ui));
            egui::CollapsingHeader::new("Regions and materials").default_open(true).show(ui, |ui| {
                let counts = self.region_counts();
                crate::panels::regions::regions_ui(ui, &mut self.doc.source, &mut self.tools.paint_material, &counts);
            });
            egui::CollapsingHeader::new("Tools").default_open(true).show(ui, |ui| self.tools_panel_ui(ui));
            egui::CollapsingHeader::new("Instruments").default_open(true).show(ui, |ui| self.instruments_panel_ui(ui));
            egui::CollapsingHeader::new("Solver").show(ui, |ui| solver_ui(ui, &mut self.doc.source.solver));
            egui::CollapsingHeader::new("Warnings").default_open(true).show(ui, |ui| {
                warnings_ui(ui, &self.cached_warnings());
            });
            egui::CollapsingHeader::new("Summary").default_open(true).show(ui, |ui| self.summary_panel_ui(ui));
            // Widgets edit the source in place; one undo step per gesture (a drag, a typing
            // burst), closed when the pointer is released and no text field has focus.
            let gesture = ui.input(|i| i.pointer.any_down()) || ui.ctx().egui_wants_keyboard_input();
            self.widget_edits(before, gesture);
        });
    }
}

/// The solver settings: time step, CG tolerance and iteration cap.
fn solver_ui(ui: &mut egui::Ui, s: &mut fissure::StepSettings) {
    // Shown in ms; stored in seconds (the step settings' own field).
    let dt_ms = egui::DragValue::from_get_set(|v| {
        if let Some(ms) = v {
            s.dt_s = ms * 1e-3;
        }
        s.dt_s * 1e3
    });
    ui.add(dt_ms.range(0.1..=100.0).prefix("dt ").suffix(" ms"));
    ui.add(egui::DragValue::new(&mut s.rel_tol).range(1e-12..=1e-1).speed(1e-7).prefix("CG tolerance "));
    ui.add(egui::DragValue::new(&mut s.max_iter).range(1..=10_000).prefix("CG cap "));
}

/// The export warnings (or "none").
fn warnings_ui(ui: &mut egui::Ui, warnings: &[String]) {
    if warnings.is_empty() {
        ui.label("none");
    }
    for w in warnings {
        ui.colored_label(Color32::from_rgb(240, 190, 80), w);
    }
}
