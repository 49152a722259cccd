//! Files: new, open, save, recovery of an autosave, files dropped on the window; the editor's
//! state folder and its recent-files list.

use std::path::{Path, PathBuf};

use crate::document::{Document, StateDir};

use super::EditorApp;

/// The editor's own files.
#[derive(Clone, Debug)]
pub struct Files {
    /// The state folder: recent files and the autosave.
    pub state_dir: StateDir,
    /// Recent files, newest first (as last read from the state folder).
    pub recent: Vec<PathBuf>,
}

/// The file-dialog filter of scenario files.
const SCENARIO_EXTENSIONS: &[&str] = &["toml"];

/// Surface files the editor imports (the file dialog's filter; `.gz` is a gzipped one).
const SURFACE_EXTENSIONS: &[&str] = &["obj", "stl", "ply", "gii", "pial", "white", "gz"];

/// Volume mesh and label volume files the editor imports.
const VOLUME_EXTENSIONS: &[&str] = &["node", "ele", "msh", "vtu", "nii", "mgh", "mgz", "gz"];

impl EditorApp {
    /// Replaces the document (after open, new, recovery).
    pub fn set_document(&mut self, doc: Document) {
        self.doc = doc;
        // The finer region's fields are filled again from this document's source.
        self.mesh.refine = super::meshing::RefineDraft::default();
        self.history.clear();
        self.reset_preview();
        self.tools.paint_material = self.doc.source.materials.len().saturating_sub(1);
        self.retag();
        self.frame_all();
    }

    /// Opens a scenario file; errors go to the message log.
    pub fn open(&mut self, path: &Path) {
        match Document::open(path) {
            Ok(d) => {
                self.set_document(d);
                let _ = self.files.state_dir.push_recent(path);
                self.files.recent = self.files.state_dir.recent();
                self.message(format!("opened {}", path.display()));
            }
            Err(e) => self.message(format!("could not open {}: {e:#}", path.display())),
        }
    }

    /// Saves to `path`.
    pub fn save_as(&mut self, path: &Path) -> bool {
        match self.doc.save_as(path) {
            Ok(()) => {
                self.files.state_dir.clear_recovery();
                let _ = self.files.state_dir.push_recent(path);
                self.files.recent = self.files.state_dir.recent();
                self.message(format!("saved {}", path.display()));
                true
            }
            Err(e) => {
                self.message(format!("could not save: {e:#}"));
                false
            }
        }
    }

    /// Saves to the document's path, or asks for one.
    pub(crate) fn save(&mut self) -> bool {
        match self.doc.path.clone() {
            Some(p) => self.save_as(&p),
            None => match pick_scenario_to_save() {
                Some(p) => self.save_as(&p),
                None => false,
            },
        }
    }

    /// Asks for a path and saves there.
    pub(crate) fn ask_save_as(&mut self) {
        if let Some(p) = pick_scenario_to_save() {
            self.save_as(&p);
        }
    }

    /// Asks for a scenario file and opens it.
    pub(crate) fn ask_open(&mut self) {
        if let Some(p) = rfd::FileDialog::new().add_filter("scenario", SCENARIO_EXTENSIONS).pick_file() {
            self.open(&p);
        }
    }

    /// Asks for a surface or volume mesh file and imports it.
    pub(crate) fn ask_import(&mut self) {
        let all: Vec<&str> = SURFACE_EXTENSIONS.iter().chain(VOLUME_EXTENSIONS).copied().collect();
        if let Some(p) = rfd::FileDialog::new()
            .add_filter("surface or volume mesh", &all)
            .add_filter("surface", SURFACE_EXTENSIONS)
            .add_filter("volume mesh (TetGen, Gmsh, VTU) or label volume (NIfTI, MGZ)", VOLUME_EXTENSIONS)
            .pick_file()
        {
            self.import_mesh_file(&p);
        }
    }

    /// Accepts the recovery copy.
    pub fn recover(&mut self) {
        if let Some(r) = self.dialogs.recovery.take() {
            let mut d = Document::from_source(r.source, r.original);
            d.dirty = true;
            self.set_document(d);
            self.message("recovered the autosaved scenario");
        }
    }

    /// Declines the recovery copy: it is removed.
    pub(crate) fn discard_recovery(&mut self) {
        self.dialogs.recovery = None;
        self.files.state_dir.clear_recovery();
    }

    /// Whether a recovery copy is on offer.
    pub fn recovery_offered(&self) -> bool {
        self.dialogs.recovery.is_some()
    }

    /// Handles files dropped on the window: scenarios open, surfaces and volume meshes import,
    /// others are refused with a message.
    pub fn drop_file(&mut self, path: &Path) {
        let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        let name = name.strip_suffix(".gz").unwrap_or(&name);
        let ext = name.rsplit_once('.').map_or("", |(_, e)| e);
        if ext == "toml" {
            self.open(path);
        } else if SURFACE_EXTENSIONS.iter().chain(VOLUME_EXTENSIONS).any(|e| *e == ext && *e != "gz") {
            self.import_mesh_file(path);
        } else {
            self.message(format!(
                "cannot use {}: drop a scenario (.toml), a surface (.obj, .stl, .ply, .gii, lh.pial), a volume mesh (.node, .ele, .msh, .vtu) or a label volume (.nii, .mgz), optionally .gz",
                path.display()
            ));
        }
    }
}

/// The save dialog for a scenario.
fn pick_scenario_to_save() -> Option<PathBuf> {
    rfd::FileDialog::new().add_filter("scenario", SCENARIO_EXTENSIONS).save_file()
}
