//! The dialogs: recovering an autosave, unsaved changes on quit, exporting (the warnings and
//! the report), the keyboard shortcuts.

use eframe::egui;

use crate::app::{EditorApp, SHORTCUTS};

impl EditorApp {
    /// Shows the open dialogs (windows over the whole context).
    pub(crate) fn show_dialogs(&mut self, ctx: &egui::Context) {
        self.recovery_dialog(ctx);
        self.quit_dialog(ctx);
        self.export_dialog(ctx);
        if self.dialogs.show_help {
            egui::Window::new("Keyboard shortcuts").open(&mut self.dialogs.show_help).show(ctx, shortcuts_ui);
        }
    }

    /// "Recover unsaved work?", while a recovery copy is on offer.
    fn recovery_dialog(&mut self, ctx: &egui::Context) {
        let Some(r) = &self.dialogs.recovery else { return };
        let when = r
            .modified
            .and_then(|m| m.elapsed().ok())
            .map_or(String::new(), |d| format!(" from {} min ago", d.as_secs() / 60));
        let mut choice = None;
        egui::Window::new("Recover unsaved work?").collapsible(false).show(ctx, |ui| {
            ui.label(format!("The last session ended without saving '{}'{when}.", r.source.name));
            ui.horizontal(|ui| {
                if ui.button("Recover").clicked() {
                    choice = Some(true);
                }
                if ui.button("Discard").clicked() {
                    choice = Some(false);
                }
            });
        });
        match choice {
            Some(true) => self.recover(),
            Some(false) => self.discard_recovery(),
            None => {}
        }
    }

    /// "Unsaved changes": save and quit, quit without saving, cancel.
    fn quit_dialog(&mut self, ctx: &egui::Context) {
        if !self.dialogs.quit_prompt {
            return;
        }
        egui::Window::new("Unsaved changes").collapsible(false).show(ctx, |ui| {
            ui.label(format!("'{}' has unsaved changes.", self.doc.source.name));
            ui.horizontal(|ui| {
                if ui.button("Save and quit").clicked() && self.save() {
                    self.dialogs.quit_prompt = false;
                    self.doc.dirty = false;
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
                if ui.button("Quit without saving").clicked() {
                    self.dialogs.quit_prompt = false;
                    self.doc.dirty = false;
                    self.files.state_dir.clear_recovery();
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
                if ui.button("Cancel").clicked() {
                    self.dialogs.quit_prompt = false;
                }
            });
        });
    }

    /// The export dialog: the warnings, the report (run it in the background, its summary and
    /// plots; the summary goes into the package), export or cancel.
    fn export_dialog(&mut self, ctx: &egui::Context) {
        let Some((path, warnings)) = self.dialogs.export_prompt.clone() else { return };
        let (mut export, mut close) = (false, false);
        let title = if warnings.is_empty() { "Export" } else { "Export with warnings?" };
        egui::Window::new(title).collapsible(false).default_width(720.0).show(ctx, |ui| {
            ui.label(format!("Package: {}", path.display()));
            if warnings.is_empty() {
                ui.label("No warnings.");
            } else {
                for w in &warnings {
                    ui.label(w);
                }
            }
            ui.separator();
            self.report_ui(ui);
            ui.separator();
            ui.horizontal(|ui| {
                let running = self.report.job.is_some();
                let text = if warnings.is_empty() { "Export package" } else { "Export anyway" };
                if ui.add_enabled(!running, egui::Button::new(text)).clicked() {
                    export = true;
                }
                if ui.button("Cancel").clicked() {
                    close = true;
                }
            });
        });
        if export {
            self.export(&path);
            close = true;
        }
        if close {
            self.dialogs.export_prompt = None;
        }
    }
}

/// The shortcut table.
fn shortcuts_ui(ui: &mut egui::Ui) {
    egui::Grid::new("shortcuts").striped(true).show(ui, |ui| {
        for (k, what) in SHORTCUTS {
            ui.monospace(*k);
            ui.label(*what);
            ui.end_row();
        }
    });
}
