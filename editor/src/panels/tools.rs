//! The tools section: the tool, the brush size, the clipping plane (and assigning the region
//! beyond it), the colouring.

use eframe::egui;

use crate::app::{ColourMode, EditorApp, Tool};
use crate::geometry::Brush;

impl EditorApp {
    /// The tools section.
    pub(crate) fn tools_panel_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            let tool = &mut self.tools.tool;
            ui.selectable_value(tool, Tool::Orbit, "Orbit (1)");
            ui.selectable_value(tool, Tool::PaintRegion, "Paint region (2)");
            ui.selectable_value(tool, Tool::PaintFixed, "Paint fixed (3)");
            ui.selectable_value(tool, Tool::Drive, "Drive (4)");
        });
        brush_ui(ui, &mut self.tools.brush, self.doc.source.units.scale());
        if clip_ui(ui, &mut self.view.clip) {
            self.view.geometry_dirty = true;
        }
        if self.view.clip.0 && ui.button("Assign region beyond the plane").clicked() {
            self.assign_beyond_clip();
        }
        if colour_mode_ui(ui, &mut self.view.colour_mode) {
            self.view.geometry_dirty = true;
            self.send_want_stress();
        }
    }
}

/// The brush's radius and depth, shown in the file's unit (`metres_per_unit`).
fn brush_ui(ui: &mut egui::Ui, brush: &mut Brush, metres_per_unit: f64) {
    let u = metres_per_unit;
    let mut r = brush.radius_m / u;
    let mut d = brush.depth_m / u;
    ui.horizontal(|ui| {
        ui.add(egui::DragValue::new(&mut r).range(0.0..=1e3).speed(0.1).prefix("brush radius "));
        ui.add(egui::DragValue::new(&mut d).range(0.0..=1e3).speed(0.1).prefix("depth "));
    });
    *brush = Brush { radius_m: r * u, depth_m: d * u };
}

/// The clipping plane: on, axis, position. Returns whether it changed.
fn clip_ui(ui: &mut egui::Ui, clip: &mut (bool, usize, f32)) -> bool {
    ui.horizontal(|ui| {
        let mut changed = ui.checkbox(&mut clip.0, "Clip (C)").changed();
        changed |= egui::ComboBox::from_id_salt("clip axis")
            .selected_text(["x", "y", "z"][clip.1])
            .show_ui(ui, |ui| {
                (0..3)
                    .map(|k| ui.selectable_value(&mut clip.1, k, ["x", "y", "z"][k]).changed())
                    .fold(false, |a, b| a | b)
            })
            .inner
            .unwrap_or(false);
        changed |= ui.add(egui::Slider::new(&mut clip.2, 0.0..=1.0).show_value(false)).changed();
        changed
    })
    .inner
}

/// The colouring. Returns whether it changed.
fn colour_mode_ui(ui: &mut egui::Ui, mode: &mut ColourMode) -> bool {
    ui.horizontal(|ui| {
        ui.label("Colour");
        let mut changed = ui.selectable_value(mode, ColourMode::Region, "regions").changed();
        changed |= ui.selectable_value(mode, ColourMode::Stress, "stress").changed();
        changed |= ui.selectable_value(mode, ColourMode::Displacement, "displacement").changed();
        changed
    })
    .inner
}
