//! The editor application: [`EditorApp`] and the sub-states it holds, one per concern.
//!
//! The document is a scenario source; every edit goes through [`EditorApp::commit`] (which keeps
//! the undo stack and re-tags), so what is saved, exported and shown are the same thing. Painted
//! tags are index lists in the source: a region stroke appends a rule (later rules win), a fixed
//! stroke extends the group [`PAINTED_FIXED`].
//!
//! The document ([`Document`], a serialisable [`ScenarioSource`] with its path, dirty flag and
//! autosave clock) is kept apart from the GPU resources ([`view::ViewState`]'s renderer, the
//! wgpu device) and the transient UI state (the other sub-states), as in egui's `wrap_app.rs`.
//! The modules here hold the sub-states and what acts on them; the panels that draw them are in
//! `crate::panels`.

pub mod authoring;
pub mod edit;
pub mod export;
pub mod files;
pub mod instruments;
pub mod meshing;
pub mod playback;
pub mod report;
pub mod scan;
pub mod shortcuts;
pub mod summary;
pub mod tagging;
pub mod tools;
pub mod undo;
pub mod view;

use std::path::PathBuf;
use std::time::Instant;

use eframe::egui;
use eframe::egui_wgpu;
use fissure::scenario::ScenarioSource;

use crate::document::{Document, Recovery, StateDir};

pub use export::{Warning, export_warnings};
pub use files::Files;
pub use meshing::MeshState;
pub use playback::PreviewState;
pub use shortcuts::SHORTCUTS;
pub use tagging::PAINTED_FIXED;
pub use tools::{Handle, LassoTarget, Tool, ToolState, WidthAlong};
pub use undo::UndoStack;
pub use view::{ColourMode, ViewState};

/// Open dialogs, prompts and messages.
#[derive(Debug, Default)]
pub struct DialogState {
    /// Messages shown in the status bar and log (newest last).
    pub messages: Vec<String>,
    /// The keyboard-shortcut window is open.
    pub show_help: bool,
    /// The "unsaved changes" prompt is open (a close was requested on a dirty document).
    pub quit_prompt: bool,
    /// The export dialog: the chosen path and the warnings (with the report beside them).
    pub export_prompt: Option<(PathBuf, Vec<String>)>,
    /// The recovery copy on offer ("recover unsaved work?").
    pub recovery: Option<Recovery>,
}

/// How many messages the log keeps.
const MESSAGES_MAX: usize = 200;

/// How many UI frame times are kept for the median.
const FRAME_TIMES_MAX: usize = 600;

/// The UI's recent frame times.
#[derive(Debug, Default)]
struct FrameTimes {
    ms: Vec<f32>,
    last: Option<Instant>,
}

impl FrameTimes {
    /// Records a frame starting now.
    fn tick(&mut self) {
        let now = Instant::now();
        if let Some(t) = self.last.replace(now) {
            self.ms.push(t.elapsed().as_secs_f32() * 1e3);
            if self.ms.len() > FRAME_TIMES_MAX {
                self.ms.remove(0);
            }
        }
    }

    /// (median ms, frames measured).
    fn median_ms(&self) -> Option<(f32, usize)> {
        let mut v = self.ms.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        Some((v[v.len() / 2], v.len()))
    }
}

/// The editor.
pub struct EditorApp {
    /// The document: the scenario source, its path, dirty flag and autosave.
    pub doc: Document,
    /// Undo and redo of the document's source.
    pub history: UndoStack<ScenarioSource>,
    /// The state folder and the recent files.
    pub files: Files,
    /// The mesh: meshing job and report, grid, tagged mesh.
    pub mesh: MeshState,
    /// The viewport: camera, display options, geometry shown, renderer.
    pub view: ViewState,
    /// The current tool and the brush.
    pub tools: ToolState,
    /// The simulation preview and its traces.
    pub preview: PreviewState,
    /// Dialogs, prompts and messages.
    pub dialogs: DialogState,
    /// The export dialog's report (a quick report in the background, its last result).
    pub report: report::ReportState,
    /// Warnings of the current document (recomputed after an edit, not every frame).
    warnings_cache: Option<Vec<String>>,
    /// The case summary (computed again once an edit has settled).
    summary: summary::SummaryCache,
    frame_times: FrameTimes,
    /// The window title last sent.
    title_sent: Option<String>,
    /// A background result is awaited: ask for another frame shortly.
    pub(crate) repaint_soon: bool,
    /// The wgpu device the viewport (and a GPU preview) use.
    gpu: Option<egui_wgpu::RenderState>,
}

impl EditorApp {
    /// An editor on the built-in blunt-dissection case, with recent files and recovery from
    /// `state_dir`, drawing with `gpu` (none: no viewport, for headless logic tests).
    pub fn new(state_dir: StateDir, gpu: Option<egui_wgpu::RenderState>) -> Self {
        let recent = state_dir.recent();
        let recovery = state_dir.recovery();
        let mut app = Self {
            doc: Document::built_in(),
            history: UndoStack::new(),
            files: Files { state_dir, recent },
            mesh: MeshState::default(),
            view: ViewState::default(),
            tools: ToolState::default(),
            preview: PreviewState::default(),
            dialogs: DialogState { recovery, ..Default::default() },
            report: report::ReportState::default(),
            warnings_cache: None,
            summary: Default::default(),
            frame_times: FrameTimes::default(),
            title_sent: None,
            repaint_soon: false,
            gpu,
        };
        app.tools.paint_material = app.doc.source.materials.len().saturating_sub(1);
        app.retag();
        app.frame_all();
        app
    }

    /// Adds a message to the log (shown in the status bar).
    pub(crate) fn message(&mut self, m: impl Into<String>) {
        let m = m.into();
        self.dialogs.messages.push(m);
        if self.dialogs.messages.len() > MESSAGES_MAX {
            self.dialogs.messages.remove(0);
        }
    }

    /// The export warnings, computed once per edit (the side panel shows them every frame).
    pub(crate) fn cached_warnings(&mut self) -> Vec<String> {
        self.warnings_cache.get_or_insert_with(Vec::new).clone()
    }

    /// Frame time statistics of the UI: (median ms, frames measured).
    pub fn frame_time_median_ms(&self) -> Option<(f32, usize)> {
        self.frame_times.median_ms()
    }

    /// One UI pass (what eframe calls every frame).
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.frame_times.tick();
        let dropped: Vec<PathBuf> = ctx.input(|i| i.raw.dropped_files.iter().map(|f| f.path().to_path_buf()).collect());
        for p in dropped {
            self.drop_file(&p);
        }
        if ctx.input(|i| i.viewport().close_requested()) {
            if self.doc.dirty {
                ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
                self.dialogs.quit_prompt = true;
            } else {
                self.files.state_dir.clear_recovery();
            }
        }
        self.poll_meshing();
        self.poll_preview();
        self.poll_report();
        if self.warnings_cache.is_none() {
            self.warnings_cache = Some(self.warnings());
        }
        self.shortcuts(&ctx);
        if self.doc.autosave_due()
            && let Err(e) = self.doc.autosave(&self.files.state_dir)
        {
            self.message(format!("autosave failed: {e:#}"));
        }
        // Sent only when it changes: a viewport command asks for another frame, and one every
        // frame kept an idle editor repainting.
        let title = self.doc.title();
        if self.title_sent.as_ref() != Some(&title) {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.title_sent = Some(title);
        }
        egui::Panel::top("menu").show(ui, |ui| self.menu_bar_ui(ui));
        egui::Panel::bottom("status").show(ui, |ui| self.status_bar_ui(ui));
        egui::Panel::left("side").default_size(330.0).show(ui, |ui| self.side_panel_ui(ui));
        egui::Panel::bottom("preview").show(ui, |ui| {
            self.preview_bar_ui(ui);
            crate::panels::plots::plots_ui(ui, &self.preview);
        });
        egui::CentralPanel::default().show(ui, |ui| self.viewport_ui(ui));
        self.show_dialogs(&ctx);
        if self.preview.playing || self.mesh.job.is_some() || self.report.job.is_some() {
            ctx.request_repaint();
        }
        if std::mem::take(&mut self.repaint_soon) {
            ctx.request_repaint_after(std::time::Duration::from_millis(50));
        }
    }
}

impl eframe::App for EditorApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}
