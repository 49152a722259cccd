//! The undo stack: document states before each edit, and the states undone since.
//!
//! The editor keeps whole scenario sources (they are small next to the mesh, which is derived
//! from them). A widget gesture - a drag on a value, a burst of typing - edits the source on
//! every frame; [`UndoStack::push_coalesced`] makes the whole gesture one step.

/// How many steps are kept; the oldest is dropped past this.
pub const UNDO_MAX: usize = 200;

/// Undo and redo of whole document states.
#[derive(Clone, Debug)]
pub struct UndoStack<T> {
    undo: Vec<T>,
    redo: Vec<T>,
    /// A gesture is open: its start is already on the stack.
    gesture_open: bool,
}

impl<T> Default for UndoStack<T> {
    fn default() -> Self {
        Self { undo: Vec::new(), redo: Vec::new(), gesture_open: false }
    }
}

impl<T> UndoStack<T> {
    /// An empty stack.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a new step: `before` is the state the edit changed. Clears the redo steps.
    pub fn push(&mut self, before: T) {
        self.undo.push(before);
        if self.undo.len() > UNDO_MAX {
            self.undo.remove(0);
        }
        self.redo.clear();
    }

    /// Records an edit made during a widget gesture: the first edit of a gesture pushes
    /// `before` (as [`push`](Self::push)); later ones, while the gesture goes on, are part of
    /// the same step and push nothing. `gesture_continues`: the pointer is still down or a text
    /// field has focus. Returns whether a step was pushed.
    pub fn push_coalesced(&mut self, before: T, gesture_continues: bool) -> bool {
        let pushed = !self.gesture_open;
        if pushed {
            self.push(before);
        }
        self.gesture_open = gesture_continues;
        pushed
    }

    /// A frame with no edit: a gesture that has ended closes, so the next edit is a new step.
    pub fn no_edit(&mut self, gesture_continues: bool) {
        if !gesture_continues {
            self.gesture_open = false;
        }
    }

    /// Undoes one step: `current` becomes the state before the last edit, and what it was goes
    /// on the redo stack. Returns whether there was a step to undo.
    pub fn undo(&mut self, current: &mut T) -> bool {
        let Some(prev) = self.undo.pop() else { return false };
        self.redo.push(std::mem::replace(current, prev));
        true
    }

    /// Redoes one undone step (the reverse of [`undo`](Self::undo)). Returns whether there was
    /// one.
    pub fn redo(&mut self, current: &mut T) -> bool {
        let Some(next) = self.redo.pop() else { return false };
        self.undo.push(std::mem::replace(current, next));
        true
    }

    /// Forgets every step (a new document). An open gesture stays open.
    pub fn clear(&mut self) {
        self.undo.clear();
        self.redo.clear();
    }

    /// Steps that can be undone.
    pub fn depth(&self) -> usize {
        self.undo.len()
    }

    /// Steps that can be redone.
    pub fn redo_depth(&self) -> usize {
        self.redo.len()
    }

    /// Whether a step can be undone.
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    /// Whether a step can be redone.
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Applies `edit` to `doc` as one step.
    fn edit(stack: &mut UndoStack<String>, doc: &mut String, text: &str) {
        let before = doc.clone();
        doc.push_str(text);
        stack.push(before);
    }

    #[test]
    fn push_then_undo_restores_the_state_before() {
        let (mut s, mut doc) = (UndoStack::new(), String::new());
        edit(&mut s, &mut doc, "a");
        edit(&mut s, &mut doc, "b");
        assert_eq!(s.depth(), 2);
        assert!(s.undo(&mut doc));
        assert_eq!(doc, "a");
        assert!(s.undo(&mut doc));
        assert_eq!(doc, "");
        assert!(!s.undo(&mut doc), "nothing left to undo");
        assert_eq!(doc, "");
        assert_eq!((s.depth(), s.redo_depth()), (0, 2));
    }

    #[test]
    fn redo_reapplies_what_undo_took_back() {
        let (mut s, mut doc) = (UndoStack::new(), String::new());
        edit(&mut s, &mut doc, "a");
        edit(&mut s, &mut doc, "b");
        s.undo(&mut doc);
        s.undo(&mut doc);
        assert!(s.can_redo());
        assert!(s.redo(&mut doc));
        assert_eq!(doc, "a");
        assert!(s.redo(&mut doc));
        assert_eq!(doc, "ab");
        assert!(!s.redo(&mut doc), "nothing left to redo");
        assert_eq!(doc, "ab");
        assert_eq!(s.depth(), 2);
    }

    #[test]
    fn a_new_edit_clears_redo() {
        let (mut s, mut doc) = (UndoStack::new(), String::new());
        edit(&mut s, &mut doc, "a");
        edit(&mut s, &mut doc, "b");
        s.undo(&mut doc);
        assert_eq!(s.redo_depth(), 1);
        edit(&mut s, &mut doc, "c");
        assert_eq!(doc, "ac");
        assert!(!s.can_redo(), "an edit after an undo starts a new branch");
        assert!(!s.redo(&mut doc));
        assert_eq!(doc, "ac");
    }

    #[test]
    fn depth_is_capped_dropping_the_oldest() {
        let (mut s, mut doc) = (UndoStack::new(), String::new());
        for _ in 0..UNDO_MAX + 5 {
            edit(&mut s, &mut doc, "x");
        }
        assert_eq!(s.depth(), UNDO_MAX);
        while s.undo(&mut doc) {}
        assert_eq!(doc.len(), 5, "the 5 oldest states were dropped");
    }

    #[test]
    fn a_gesture_is_one_step() {
        let (mut s, mut doc) = (UndoStack::new(), String::from("0"));
        // A drag: three frames with the pointer down, each editing.
        for k in 1..=3 {
            let before = doc.clone();
            doc = k.to_string();
            let pushed = s.push_coalesced(before, true);
            assert_eq!(pushed, k == 1, "only the gesture's first edit pushes");
        }
        // Released on a frame with no edit: the gesture closes.
        s.no_edit(false);
        assert_eq!(s.depth(), 1);
        // The next drag is a new step.
        let before = doc.clone();
        doc = "9".into();
        assert!(s.push_coalesced(before, true));
        assert_eq!(s.depth(), 2);
        s.undo(&mut doc);
        assert_eq!(doc, "3");
        s.undo(&mut doc);
        assert_eq!(doc, "0", "the whole first gesture undoes at once");
    }

    #[test]
    fn a_gesture_released_on_an_editing_frame_closes_and_a_pause_keeps_it_open() {
        let (mut s, mut doc) = (UndoStack::new(), 0);
        assert!(s.push_coalesced(doc, true));
        doc = 1;
        // Pointer still down, nothing changed this frame: still the same gesture.
        s.no_edit(true);
        assert!(!s.push_coalesced(doc, false), "the last edit of the gesture, released");
        doc = 2;
        assert!(s.push_coalesced(doc, false), "a new gesture after the release");
        assert_eq!(s.depth(), 2);
    }

    #[test]
    fn clear_forgets_both_stacks() {
        let (mut s, mut doc) = (UndoStack::new(), String::new());
        edit(&mut s, &mut doc, "a");
        edit(&mut s, &mut doc, "b");
        s.undo(&mut doc);
        s.clear();
        assert_eq!((s.depth(), s.redo_depth()), (0, 0));
        assert!(!s.can_undo() && !s.can_redo());
    }
}
