//! The editor's document: a scenario source (with the tags the brush painted, as index lists)
//! plus where it lives, whether it changed, the recent-files list and crash recovery.
//!
//! Every write is atomic (temporary file, then rename). Autosave writes the source to the state
//! folder while the document is dirty; a clean quit or a save removes it, so finding one at start
//! means the last session did not end cleanly, and the editor offers to recover it.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use fissure::scenario::ScenarioSource;

/// The scenario the editor opens first (the paper's blunt-dissection scene).
pub const BUILT_IN_SOURCE: &str = include_str!("../../scenarios/blunt-dissection.toml");

/// The project's example scenarios (`scenarios/` beside the editor's crate, as in a clone of the
/// repository; none when the folder is not there): their titles and paths, the real brain first.
/// The File menu's "Open example" lists them.
pub fn examples() -> Vec<(String, PathBuf)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let Ok(entries) = std::fs::read_dir(&dir) else { return Vec::new() };
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    found.sort();
    let title = |p: &Path| {
        let stem = p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        match stem.as_str() {
            "hemisphere-sylvian" => "Real left hemisphere: opening the lateral (Sylvian) fissure".to_string(),
            "hemisphere-press" => "Real left hemisphere: two spatulas pressing the convexity".to_string(),
            "blunt-dissection" => "Blunt dissection (the paper's block)".to_string(),
            "brain-retraction" => "Brain retraction (the paper's two hemispheres)".to_string(),
            "small-press" => "Small press (an 8 mm cube)".to_string(),
            other => other.to_string(),
        }
    };
    // The real surface first, its fissure retraction leading: the case to start from on a fresh
    // clone.
    let rank = |p: &PathBuf| match p.file_stem().and_then(|s| s.to_str()) {
        Some("hemisphere-sylvian") => 0,
        Some("hemisphere-press") => 1,
        _ => 2,
    };
    found.sort_by_key(rank);
    found.into_iter().map(|p| (title(&p), p)).collect()
}

/// How many recent files are kept.
const RECENT_MAX: usize = 8;

/// How often a dirty document is autosaved.
pub const AUTOSAVE_EVERY: Duration = Duration::from_secs(20);

/// A scenario being edited.
pub struct Document {
    /// The source.
    pub source: ScenarioSource,
    /// Where it is saved (none: untitled).
    pub path: Option<PathBuf>,
    /// Changed since the last save.
    pub dirty: bool,
    last_autosave: Instant,
}

impl Document {
    /// The built-in blunt-dissection scenario, untitled.
    pub fn built_in() -> Self {
        // The built-in source is tested to parse (tests/editor.rs); fall back to an error-free
        // minimal scene would hide a broken build, so this is the one expect in the editor.
        let source = ScenarioSource::parse(BUILT_IN_SOURCE, "built-in blunt-dissection.toml")
            .unwrap_or_else(|e| panic!("the built-in scenario does not parse: {e}"));
        Self::from_source(source, None)
    }

    /// A document holding `source`.
    pub fn from_source(source: ScenarioSource, path: Option<PathBuf>) -> Self {
        Self { source, path, dirty: false, last_autosave: Instant::now() }
    }

    /// Opens a scenario file.
    pub fn open(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let source = ScenarioSource::parse(&text, &path.display().to_string())?;
        Ok(Self::from_source(source, Some(path.to_path_buf())))
    }

    /// Saves to `path` (atomically) and makes it the document's path.
    pub fn save_as(&mut self, path: &Path) -> Result<()> {
        fissure::io::write_atomic(path, self.source.to_toml().as_bytes())
            .with_context(|| format!("saving {}", path.display()))?;
        self.path = Some(path.to_path_buf());
        self.dirty = false;
        Ok(())
    }

    /// The folder relative paths in the source resolve against.
    pub fn base_dir(&self) -> PathBuf {
        match self.path.as_ref().and_then(|p| p.parent()) {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::env::current_dir().unwrap_or_default(),
        }
    }

    /// Title-bar text: name, file and a dirty marker.
    pub fn title(&self) -> String {
        let file = self.path.as_ref().map_or("untitled".to_string(), |p| p.display().to_string());
        format!("{}{} - {} - Fissure editor", if self.dirty { "* " } else { "" }, self.source.name, file)
    }

    /// Whether an autosave is due.
    pub fn autosave_due(&self) -> bool {
        self.dirty && self.last_autosave.elapsed() >= AUTOSAVE_EVERY
    }

    /// Writes the recovery copy now.
    pub fn autosave(&mut self, state: &StateDir) -> Result<()> {
        self.last_autosave = Instant::now();
        let meta = self.path.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
        fissure::io::write_atomic(&state.autosave_meta(), meta.as_bytes())?;
        fissure::io::write_atomic(&state.autosave_source(), self.source.to_toml().as_bytes())?;
        Ok(())
    }
}

/// A recovery copy found at start.
#[derive(Clone, Debug)]
pub struct Recovery {
    /// The source text.
    pub source: ScenarioSource,
    /// The file it was editing (none: untitled).
    pub original: Option<PathBuf>,
    /// When it was written.
    pub modified: Option<std::time::SystemTime>,
}

/// The editor's state folder: recent files and the autosave.
#[derive(Clone, Debug)]
pub struct StateDir {
    /// The folder.
    pub dir: PathBuf,
}

impl StateDir {
    /// `$FISSURE_EDITOR_STATE`, else `$XDG_STATE_HOME/fissure-editor`, else
    /// `~/.local/state/fissure-editor`.
    pub fn default_location() -> Self {
        let dir = std::env::var_os("FISSURE_EDITOR_STATE").map(PathBuf::from).unwrap_or_else(|| {
            std::env::var_os("XDG_STATE_HOME")
                .map(PathBuf::from)
                .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/state")))
                .unwrap_or_else(std::env::temp_dir)
                .join("fissure-editor")
        });
        Self { dir }
    }

    fn ensure(&self) -> Result<()> {
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating {}", self.dir.display()))
    }

    fn autosave_source(&self) -> PathBuf {
        // Created lazily: a session that never autosaves writes nothing.
        let _ = self.ensure();
        self.dir.join("autosave.toml")
    }

    fn autosave_meta(&self) -> PathBuf {
        let _ = self.ensure();
        self.dir.join("autosave.path")
    }

    /// The recovery copy a session that did not end cleanly left, if it parses.
    pub fn recovery(&self) -> Option<Recovery> {
        let path = self.dir.join("autosave.toml");
        let text = std::fs::read_to_string(&path).ok()?;
        let source = ScenarioSource::parse(&text, &path.display().to_string()).ok()?;
        let original =
            std::fs::read_to_string(self.dir.join("autosave.path")).ok().filter(|s| !s.is_empty()).map(PathBuf::from);
        let modified = std::fs::metadata(&path).and_then(|m| m.modified()).ok();
        Some(Recovery { source, original, modified })
    }

    /// Removes the recovery copy (after a save, a clean quit, or a declined recovery).
    pub fn clear_recovery(&self) {
        let _ = std::fs::remove_file(self.dir.join("autosave.toml"));
        let _ = std::fs::remove_file(self.dir.join("autosave.path"));
    }

    /// Recent files, newest first.
    pub fn recent(&self) -> Vec<PathBuf> {
        std::fs::read_to_string(self.dir.join("recent.txt"))
            .map(|s| s.lines().filter(|l| !l.is_empty()).map(PathBuf::from).collect())
            .unwrap_or_default()
    }

    /// Puts `path` first in the recent files.
    pub fn push_recent(&self, path: &Path) -> Result<()> {
        self.ensure()?;
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let mut list = self.recent();
        list.retain(|p| p != &path);
        list.insert(0, path);
        list.truncate(RECENT_MAX);
        let text: String = list.iter().map(|p| format!("{}\n", p.display())).collect();
        fissure::io::write_atomic(&self.dir.join("recent.txt"), text.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The document is its source, and the source is serialisable: what is saved reads back
    /// as the same document.
    #[test]
    fn the_built_in_document_round_trips_through_its_file_format() {
        let doc = Document::built_in();
        let back = ScenarioSource::parse(&doc.source.to_toml(), "round trip").expect("the saved source parses");
        assert_eq!(back, doc.source);
    }
}
