//! Keyboard shortcuts: the list the help window shows, and handling them each frame.

use eframe::egui::{self, Key, KeyboardShortcut, Modifiers};

use crate::document::Document;

use super::EditorApp;
use super::tools::Tool;

/// The shortcuts, listed in the help panel.
pub const SHORTCUTS: &[(&str, &str)] = &[
    ("Ctrl+N", "new scenario (the built-in case)"),
    ("Ctrl+O", "open a scenario"),
    ("Ctrl+S / Ctrl+Shift+S", "save / save as"),
    ("Ctrl+I", "import a surface or volume mesh"),
    ("Ctrl+E", "export a package"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo"),
    ("Space", "play / pause the preview"),
    ("Period", "one preview step"),
    ("R", "reset the preview"),
    ("F", "frame all (facing the model's largest extent)"),
    ("W", "wireframe on / off"),
    ("C", "clipping plane on / off"),
    ("1 / 2 / 3 / 4", "tool: orbit / paint region / paint fixed / drive"),
    ("5 / 6 / 7 / 8", "tool: place an instrument / ruler / lasso / fill a connected piece"),
    ("9", "tool: centre the mesh panel's finer ball on the surface"),
    ("Escape", "cancel meshing, leave the tool"),
    ("F1", "this help"),
    ("mouse", "left drag: tool (orbit); right or Shift+left drag: pan; wheel: zoom"),
];

impl EditorApp {
    /// Consumes this frame's shortcuts and acts on them. The command shortcuts work
    /// everywhere; the single keys only while no text field has the keyboard.
    pub(crate) fn shortcuts(&mut self, ctx: &egui::Context) {
        let cmd = Modifiers::COMMAND;
        let sc = |m, k| KeyboardShortcut::new(m, k);
        let consume = |s: KeyboardShortcut| ctx.input_mut(|i| i.consume_shortcut(&s));
        // Shift+Z before Z: consuming Ctrl+Z would also match Ctrl+Shift+Z.
        if consume(sc(cmd | Modifiers::SHIFT, Key::Z)) {
            self.redo();
        }
        if consume(sc(cmd, Key::Z)) {
            self.undo();
        }
        if consume(sc(cmd | Modifiers::SHIFT, Key::S)) {
            self.ask_save_as();
        }
        if consume(sc(cmd, Key::S)) {
            self.save();
        }
        if consume(sc(cmd, Key::N)) {
            self.set_document(Document::built_in());
        }
        if consume(sc(cmd, Key::O)) {
            self.ask_open();
        }
        if consume(sc(cmd, Key::I)) {
            self.ask_import();
        }
        if consume(sc(cmd, Key::E)) {
            self.ask_export();
        }
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let plain = |k| ctx.input_mut(|i| i.consume_key(Modifiers::NONE, k));
        if plain(Key::Space) {
            self.toggle_play();
        }
        if plain(Key::Period) {
            self.step_preview(1);
        }
        if plain(Key::R) {
            self.reset_preview();
        }
        if plain(Key::F) {
            self.frame_all();
        }
        if plain(Key::W) {
            self.view.wireframe = !self.view.wireframe;
            self.view.geometry_dirty = true;
        }
        if plain(Key::C) {
            self.view.clip.0 = !self.view.clip.0;
            self.view.geometry_dirty = true;
        }
        for (k, t) in [
            (Key::Num1, Tool::Orbit),
            (Key::Num2, Tool::PaintRegion),
            (Key::Num3, Tool::PaintFixed),
            (Key::Num4, Tool::Drive),
            (Key::Num5, Tool::Place),
            (Key::Num6, Tool::Ruler),
            (Key::Num7, Tool::Lasso),
            (Key::Num8, Tool::Fill),
            (Key::Num9, Tool::BallCentre),
        ] {
            if plain(k) {
                self.tools.tool = t;
            }
        }
        if plain(Key::Escape) {
            self.cancel_meshing();
            self.tools.tool = Tool::Orbit;
        }
        if plain(Key::F1) {
            self.dialogs.show_help = !self.dialogs.show_help;
        }
    }
}
