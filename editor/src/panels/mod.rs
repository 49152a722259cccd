//! The editor's panels, one file each: the menu bar, the status bar, the side panel and its
//! sections (mesh, regions, tools, instruments), the preview bar, the plots and the dialogs.
//!
//! Each is a `*_ui` function drawing into the `egui::Ui` it is given (the dialogs draw windows
//! on the context). They edit the document in place or call the editor's actions; the side
//! panel turns its in-place edits into undo steps.

pub mod dialogs;
pub mod instruments;
pub mod menu;
pub mod mesh;
pub mod plots;
pub mod preview_bar;
pub mod regions;
pub mod report;
pub mod side;
pub mod status;
pub mod summary;
pub mod tools;
