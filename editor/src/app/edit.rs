//! Edits of the document: [`EditorApp::commit`], the side panel's in-place widget edits (one
//! undo step per gesture), undo and redo, and what an edit invalidates (tags, preview, warnings).

use fissure::scenario::ScenarioSource;

use super::EditorApp;

impl EditorApp {
    /// Applies an edit as one undo step.
    pub fn commit(&mut self, edit: impl FnOnce(&mut ScenarioSource)) {
        let before = self.doc.source.clone();
        edit(&mut self.doc.source);
        if self.edited(&before) {
            self.history.push(before);
        }
    }

    /// Records what widgets changed in place since `before` (the source before this frame's
    /// widgets ran): one undo step per gesture (a drag, a typing burst), closed when the
    /// pointer is released and no text field has focus (`gesture_continues` false).
    pub(crate) fn widget_edits(&mut self, before: ScenarioSource, gesture_continues: bool) {
        if self.edited(&before) {
            // Continuing a gesture: its start is already on the undo stack.
            self.history.push_coalesced(before, gesture_continues);
        } else {
            self.history.no_edit(gesture_continues);
        }
    }

    /// Reacts to a change of the source from `before`: marks the document dirty, drops the
    /// preview and the warnings, re-tags when tags may have changed (else redraws). Returns
    /// whether the source changed at all.
    fn edited(&mut self, before: &ScenarioSource) -> bool {
        let now = &self.doc.source;
        if before == now {
            return false;
        }
        let retag = before.mesh != now.mesh
            || before.materials != now.materials
            || before.regions != now.regions
            || before.groups != now.groups
            || before.carve != now.carve
            || before.units != now.units;
        self.doc.dirty = true;
        self.warnings_cache = None;
        self.reset_preview();
        if retag {
            self.retag();
        } else {
            self.view.geometry_dirty = true;
        }
        true
    }

    /// Undoes the last edit.
    pub fn undo(&mut self) {
        if self.history.undo(&mut self.doc.source) {
            self.after_undo_or_redo();
        }
    }

    /// Redoes the last undone edit.
    pub fn redo(&mut self) {
        if self.history.redo(&mut self.doc.source) {
            self.after_undo_or_redo();
        }
    }

    fn after_undo_or_redo(&mut self) {
        self.doc.dirty = true;
        self.reset_preview();
        self.retag();
    }
}
