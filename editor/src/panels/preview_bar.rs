//! The preview bar: play, step, reset, speed, backend, and the last step's readout.

use eframe::egui;
use fissure::backend::BackendKind;

use crate::app::EditorApp;
use crate::preview::StepInfo;

impl EditorApp {
    /// The preview bar.
    pub(crate) fn preview_bar_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if ui.button(if self.preview.playing { "Pause (Space)" } else { "Play (Space)" }).clicked() {
                self.toggle_play();
            }
            if ui.button("Step (.)").clicked() {
                self.step_preview(1);
            }
            if ui.button("Reset (R)").clicked() {
                self.reset_preview();
            }
            let mut s = self.preview.speed;
            egui::ComboBox::new("speed", "speed").selected_text(format!("{s}x")).show_ui(ui, |ui| {
                for v in [0.1, 0.25, 0.5, 1.0, 2.0, 4.0] {
                    ui.selectable_value(&mut s, v, format!("{v}x"));
                }
            });
            if s != self.preview.speed {
                self.set_speed(s);
            }
            ui.separator();
            let before = self.preview.backend;
            ui.selectable_value(&mut self.preview.backend, BackendKind::Cpu, "CPU");
            ui.selectable_value(&mut self.preview.backend, BackendKind::Gpu, "GPU");
            if before != self.preview.backend {
                self.reset_preview();
            }
            ui.separator();
            match &self.preview.last_step {
                Some(s) => ui.label(step_readout(s)),
                None => ui.label("preview stopped"),
            };
        });
    }
}

/// One line on a step: time, cost, solver, removed elements, contact, inverted elements.
fn step_readout(s: &StepInfo) -> String {
    format!(
        "t {:.2} s | {:.1} ms/step | CG {} it, residual {:.1e}{} | removed {} | contact {}{}",
        s.time_s,
        s.ms,
        s.iterations,
        s.residual,
        if s.converged { "" } else { " NOT CONVERGED" },
        s.removed_total,
        s.contact_nodes,
        if s.inverted > 0 { format!(" | {} inverted", s.inverted) } else { String::new() },
    )
}
