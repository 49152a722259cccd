//! The menu bar: File, Edit, View, Help.

use eframe::egui;

use crate::app::EditorApp;
use crate::document::Document;

impl EditorApp {
    /// The menu bar.
    pub(crate) fn menu_bar_ui(&mut self, ui: &mut egui::Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| self.file_menu_ui(ui));
            ui.menu_button("Edit", |ui| {
                if ui.add_enabled(self.history.can_undo(), egui::Button::new("Undo    Ctrl+Z")).clicked() {
                    self.undo();
                }
                if ui.add_enabled(self.history.can_redo(), egui::Button::new("Redo    Ctrl+Shift+Z")).clicked() {
                    self.redo();
                }
            });
            ui.menu_button("View", |ui| {
                if ui.button("Frame all    F").clicked() {
                    self.frame_all();
                }
                if ui.checkbox(&mut self.view.wireframe, "Wireframe    W").changed() {
                    self.view.geometry_dirty = true;
                }
            });
            if ui.button("Help    F1").clicked() {
                self.dialogs.show_help = !self.dialogs.show_help;
            }
        });
    }

    fn file_menu_ui(&mut self, ui: &mut egui::Ui) {
        if ui.button("New (built-in case)    Ctrl+N").clicked() {
            self.set_document(Document::built_in());
        }
        if ui.button("Open...    Ctrl+O").clicked() {
            self.ask_open();
        }
        ui.menu_button("Open example", |ui| {
            let examples = crate::document::examples();
            if examples.is_empty() {
                ui.label("no scenarios/ folder beside the editor");
            }
            for (title, path) in examples {
                if ui.button(title).on_hover_text(path.display().to_string()).clicked() {
                    self.open(&path);
                }
            }
        });
        ui.menu_button("Open recent", |ui| {
            for p in self.files.recent.clone() {
                if ui.button(p.display().to_string()).clicked() {
                    self.open(&p);
                }
            }
        });
        if ui.button("Save    Ctrl+S").clicked() {
            self.save();
        }
        if ui.button("Save as...    Ctrl+Shift+S").clicked() {
            self.ask_save_as();
        }
        ui.separator();
        if ui.button("Import mesh...    Ctrl+I").clicked() {
            self.ask_import();
        }
        if ui.button("Export package...    Ctrl+E").clicked() {
            self.ask_export();
        }
        ui.separator();
        if ui.button("Quit").clicked() {
            ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }
}
