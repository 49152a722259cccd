//! The editor application: menus, panels, the viewport and its tools, the preview.
//!
//! The document is a scenario source; every edit goes through [`EditorApp::commit`] (which keeps
//! the undo stack and re-tags), so what is saved, exported and shown are the same thing. Painted
//! tags are index lists in the source: a region stroke appends a rule (later rules win), a fixed
//! stroke extends the group "painted-fixed".

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use eframe::egui::{self, Color32, Key, KeyboardShortcut, Modifiers, Pos2, Rect, Sense, Vec2};
use eframe::egui_wgpu;
use egui_plot::{Bar, BarChart, Legend, Line, Plot};
use fissure::TetMesh;
use fissure::backend::BackendKind;
use fissure::contact::InstrumentPose;
use fissure::scenario::{
    self, GroupSource, InstrumentSource, KeyframeSource, MaterialSource, MeshSource, MotionSource, PoseSource,
    RegionRule, ScenarioSource, Selector, SurfaceTests, Tagged,
};

use crate::camera::OrbitCamera;
use crate::document::{Document, Recovery, StateDir};
use crate::geometry::{self, Brush, ClipPlane, Face};
use crate::meshing::{MeshJob, MeshResult};
use crate::preview::{Command, Frame, Preview, StepInfo};
use crate::render::{Displacements, Vertex, ViewRenderer};

/// Name of the group fixed-node strokes extend.
pub const PAINTED_FIXED: &str = "painted-fixed";

/// What a left drag in the viewport does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tool {
    /// Orbit the camera.
    Orbit,
    /// Paint the selected region's material onto tetrahedra.
    PaintRegion,
    /// Paint nodes into the fixed group.
    PaintFixed,
    /// Drive the live instrument with the mouse (stands in for the haptic device).
    Drive,
}

/// How the surface is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColourMode {
    /// By region (material).
    Region,
    /// Max principal stress / threshold (fracture scenes).
    Stress,
    /// Displacement magnitude.
    Displacement,
}

/// The shortcuts, listed in the help panel.
pub const SHORTCUTS: &[(&str, &str)] = &[
    ("Ctrl+N", "new scenario (the built-in case)"),
    ("Ctrl+O", "open a scenario"),
    ("Ctrl+S / Ctrl+Shift+S", "save / save as"),
    ("Ctrl+I", "import a surface"),
    ("Ctrl+E", "export a package"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo"),
    ("Space", "play / pause the preview"),
    ("Period", "one preview step"),
    ("R", "reset the preview"),
    ("F", "frame all"),
    ("W", "wireframe on / off"),
    ("C", "clipping plane on / off"),
    ("1 / 2 / 3 / 4", "tool: orbit / paint region / paint fixed / drive"),
    ("Escape", "cancel meshing, leave the tool"),
    ("F1", "this help"),
    ("mouse", "left drag: tool (orbit); right or Shift+left drag: pan; wheel: zoom"),
];

/// A running viewport renderer and the egui texture that shows it.
struct Viewport {
    renderer: ViewRenderer,
    texture: Option<egui::TextureId>,
    /// Node count the renderer's buffers were made for.
    nodes_for: Option<usize>,
}

/// Reaction force history of one instrument.
#[derive(Clone, Debug, Default)]
struct ForceTrace {
    name: String,
    points: Vec<[f64; 2]>,
}

/// The editor.
pub struct EditorApp {
    /// The document.
    pub doc: Document,
    state_dir: StateDir,
    recent: Vec<PathBuf>,
    recovery: Option<Recovery>,
    undo: Vec<ScenarioSource>,
    redo: Vec<ScenarioSource>,
    /// Source before this frame's widgets ran (edits are detected by comparison).
    edit_open: bool,

    grid_key: Option<MeshSource>,
    grid: Option<Arc<TetMesh>>,
    /// The mesh result of a surface scenario (report and quality).
    pub mesh_result: Option<MeshResult>,
    mesh_job: Option<MeshJob>,
    /// Target node count for meshing.
    pub mesh_target_nodes: usize,
    /// The tagged mesh shown (regions and groups applied).
    pub tagged: Option<Tagged>,
    /// Why tagging failed.
    pub tag_error: Option<String>,

    /// Camera.
    pub camera: OrbitCamera,
    /// Wireframe overlay.
    pub wireframe: bool,
    /// Clipping plane: on, axis, position as a fraction of the bounds.
    pub clip: (bool, usize, f32),
    /// Colouring.
    pub colour_mode: ColourMode,
    /// Current tool.
    pub tool: Tool,
    /// Brush size.
    pub brush: Brush,
    /// Material the region brush paints (index).
    pub paint_material: usize,
    stroke: Vec<u32>,
    stroke_ray_dir: [f64; 3],
    faces: Vec<Face>,
    shown: Vec<bool>,
    geometry_dirty: bool,
    viewport: Option<Viewport>,
    viewport_size: [u32; 2],
    hover: Option<Pos2>,
    /// What the last viewport image showed; an unchanged view is not rendered again.
    drawn: Option<(OrbitCamera, [u32; 2], u64)>,
    /// Bumped whenever what the viewport shows changes (geometry, positions, colours).
    scene_version: u64,
    /// The preview step the instrument lines were last built for.
    lines_for_step: u64,

    preview: Option<Preview>,
    /// Backend the preview runs on.
    pub backend: BackendKind,
    /// Simulated seconds per wall second.
    pub speed: f64,
    playing: bool,
    /// Last step's readout.
    pub last_step: Option<StepInfo>,
    /// Steps received since the preview started.
    pub steps_seen: u64,
    /// Displacements of the last frame (CPU backend), metres.
    pub displacements: Option<Vec<f32>>,
    active: Option<Vec<f64>>,
    stress: Option<Vec<f32>>,
    forces: Vec<ForceTrace>,
    ms_trace: Vec<[f64; 2]>,
    /// Instrument driven live (index), if any.
    pub live: Option<usize>,
    live_pose: Option<InstrumentPose>,

    /// Messages shown in the status bar and log (newest last).
    pub messages: Vec<String>,
    show_help: bool,
    quit_prompt: bool,
    export_prompt: Option<(PathBuf, Vec<String>)>,
    frame_ms: Vec<f32>,
    last_frame: Option<Instant>,
    /// Warnings of the current document (recomputed after an edit, not every frame).
    warnings_cache: Option<Vec<String>>,
    /// The wgpu device the viewport (and a GPU preview) use.
    gpu: Option<egui_wgpu::RenderState>,
}

fn colour_of(i: usize, m: &MaterialSource) -> [f32; 4] {
    const PALETTE: [[u8; 3]; 8] = [
        [214, 160, 150],
        [120, 170, 220],
        [240, 200, 90],
        [140, 200, 130],
        [200, 130, 200],
        [110, 200, 200],
        [230, 140, 80],
        [170, 170, 170],
    ];
    let c = m.colour.unwrap_or(PALETTE[i % PALETTE.len()]);
    [f32::from(c[0]) / 255.0, f32::from(c[1]) / 255.0, f32::from(c[2]) / 255.0, 1.0]
}

fn colour_map(t: f32) -> [f32; 4] {
    let s = t.clamp(0.0, 1.0) * 4.0;
    let r = (s - 2.0).clamp(0.0, 1.0);
    let g = s.clamp(0.0, 1.0) - (s - 3.0).clamp(0.0, 1.0);
    let b = 1.0 - (s - 1.0).clamp(0.0, 1.0);
    [r, g, b, 1.0]
}

impl EditorApp {
    /// An editor on the built-in blunt-dissection case, with recent files and recovery from
    /// `state_dir`, drawing with `gpu` (none: no viewport, for headless logic tests).
    pub fn new(state_dir: StateDir, gpu: Option<egui_wgpu::RenderState>) -> Self {
        let recent = state_dir.recent();
        let recovery = state_dir.recovery();
        let mut app = Self {
            doc: Document::built_in(),
            state_dir,
            recent,
            recovery,
            undo: Vec::new(),
            redo: Vec::new(),
            edit_open: false,
            grid_key: None,
            grid: None,
            mesh_result: None,
            mesh_job: None,
            mesh_target_nodes: 10_000,
            tagged: None,
            tag_error: None,
            camera: OrbitCamera::default(),
            wireframe: false,
            clip: (false, 0, 0.5),
            colour_mode: ColourMode::Region,
            tool: Tool::Orbit,
            brush: Brush { radius_m: 4e-3, depth_m: 4e-3 },
            paint_material: 0,
            stroke: Vec::new(),
            stroke_ray_dir: [0.0, 0.0, -1.0],
            faces: Vec::new(),
            shown: Vec::new(),
            geometry_dirty: true,
            viewport: None,
            viewport_size: [0, 0],
            hover: None,
            drawn: None,
            scene_version: 0,
            lines_for_step: 0,
            preview: None,
            backend: BackendKind::Cpu,
            speed: 1.0,
            playing: false,
            last_step: None,
            steps_seen: 0,
            displacements: None,
            active: None,
            stress: None,
            forces: Vec::new(),
            ms_trace: Vec::new(),
            live: None,
            live_pose: None,
            messages: Vec::new(),
            show_help: false,
            quit_prompt: false,
            export_prompt: None,
            frame_ms: Vec::new(),
            last_frame: None,
            warnings_cache: None,
            gpu,
        };
        app.paint_material = app.doc.source.materials.len().saturating_sub(1);
        app.retag();
        app.frame_all();
        app
    }

    // ----- documents -------------------------------------------------------------------------

    fn message(&mut self, m: impl Into<String>) {
        let m = m.into();
        self.messages.push(m);
        if self.messages.len() > 200 {
            self.messages.remove(0);
        }
    }

    /// Replaces the document (after open, new, recovery).
    pub fn set_document(&mut self, doc: Document) {
        self.doc = doc;
        self.undo.clear();
        self.redo.clear();
        self.reset_preview();
        self.paint_material = self.doc.source.materials.len().saturating_sub(1);
        self.retag();
        self.frame_all();
    }

    /// Opens a scenario file; errors go to the message log.
    pub fn open(&mut self, path: &Path) {
        match Document::open(path) {
            Ok(d) => {
                self.set_document(d);
                let _ = self.state_dir.push_recent(path);
                self.recent = self.state_dir.recent();
                self.message(format!("opened {}", path.display()));
            }
            Err(e) => self.message(format!("could not open {}: {e:#}", path.display())),
        }
    }

    /// Saves to `path`.
    pub fn save_as(&mut self, path: &Path) -> bool {
        match self.doc.save_as(path) {
            Ok(()) => {
                self.state_dir.clear_recovery();
                let _ = self.state_dir.push_recent(path);
                self.recent = self.state_dir.recent();
                self.message(format!("saved {}", path.display()));
                true
            }
            Err(e) => {
                self.message(format!("could not save: {e:#}"));
                false
            }
        }
    }

    fn save(&mut self) -> bool {
        match self.doc.path.clone() {
            Some(p) => self.save_as(&p),
            None => match rfd::FileDialog::new().add_filter("scenario", &["toml"]).save_file() {
                Some(p) => self.save_as(&p),
                None => false,
            },
        }
    }

    /// Accepts the recovery copy.
    pub fn recover(&mut self) {
        if let Some(r) = self.recovery.take() {
            let mut d = Document::from_source(r.source, r.original);
            d.dirty = true;
            self.set_document(d);
            self.message("recovered the autosaved scenario");
        }
    }

    /// Whether a recovery copy is on offer.
    pub fn recovery_offered(&self) -> bool {
        self.recovery.is_some()
    }

    /// Applies an edit as one undo step.
    pub fn commit(&mut self, edit: impl FnOnce(&mut ScenarioSource)) {
        let before = self.doc.source.clone();
        edit(&mut self.doc.source);
        self.after_edit(before);
    }

    fn after_edit(&mut self, before: ScenarioSource) {
        self.after_edit_with(before, true);
    }

    fn after_edit_with(&mut self, before: ScenarioSource, push_undo: bool) {
        if before == self.doc.source {
            return;
        }
        let retag = before.mesh != self.doc.source.mesh
            || before.materials != self.doc.source.materials
            || before.regions != self.doc.source.regions
            || before.groups != self.doc.source.groups
            || before.carve != self.doc.source.carve
            || before.units != self.doc.source.units;
        if push_undo {
            self.undo.push(before);
            if self.undo.len() > 200 {
                self.undo.remove(0);
            }
            self.redo.clear();
        }
        self.doc.dirty = true;
        self.warnings_cache = None;
        self.reset_preview();
        if retag {
            self.retag();
        } else {
            self.geometry_dirty = true;
        }
    }

    /// Undoes the last edit.
    pub fn undo(&mut self) {
        if let Some(prev) = self.undo.pop() {
            self.redo.push(std::mem::replace(&mut self.doc.source, prev));
            self.doc.dirty = true;
            self.reset_preview();
            self.retag();
        }
    }

    /// Redoes the last undone edit.
    pub fn redo(&mut self) {
        if let Some(next) = self.redo.pop() {
            self.undo.push(std::mem::replace(&mut self.doc.source, next));
            self.doc.dirty = true;
            self.reset_preview();
            self.retag();
        }
    }

    /// Undo steps available.
    pub fn undo_depth(&self) -> usize {
        self.undo.len()
    }

    // ----- mesh and tags ---------------------------------------------------------------------

    fn mesh_key(src: &ScenarioSource) -> MeshSource {
        let mut m = src.mesh.clone();
        if let MeshSource::Surface { expect_tets, .. } = &mut m {
            *expect_tets = None;
        }
        m
    }

    /// Re-applies regions and groups (and builds the grid of a box scenario).
    pub fn retag(&mut self) {
        self.geometry_dirty = true;
        self.warnings_cache = None;
        let key = Self::mesh_key(&self.doc.source);
        if self.grid_key.as_ref() != Some(&key) {
            self.grid = None;
            self.grid_key = None;
            match &key {
                MeshSource::Box { .. } => {
                    match scenario::build_grid(&self.doc.source, "scenario", Path::new("."), None) {
                        Ok((g, _)) => {
                            self.grid = Some(Arc::new(g));
                            self.grid_key = Some(key);
                        }
                        Err(e) => {
                            self.tagged = None;
                            self.tag_error = Some(e.to_string());
                            return;
                        }
                    }
                }
                MeshSource::Surface { path, target_nodes, spacing, .. } => {
                    // Meshed in the background; shown when done.
                    let full = self.doc.base_dir().join(path);
                    if self.mesh_job.is_none() {
                        self.mesh_job = Some(MeshJob::start(full, *target_nodes, *spacing));
                    }
                    self.tagged = None;
                    self.tag_error = Some("meshing...".into());
                    return;
                }
            }
        }
        let Some(grid) = &self.grid else { return };
        let surfaces =
            match SurfaceTests::load(&self.doc.source, "scenario", &self.doc.base_dir(), Some(&crate::inside_loader)) {
                Ok(s) => s,
                Err(e) => {
                    self.tag_error = Some(e.to_string());
                    self.tagged = None;
                    return;
                }
            };
        match scenario::tag(&self.doc.source, grid, "scenario", &surfaces) {
            Ok(t) => {
                self.tagged = Some(t);
                self.tag_error = None;
            }
            Err(e) => {
                self.tag_error = Some(e.to_string());
                self.tagged = None;
            }
        }
    }

    fn poll_meshing(&mut self) {
        let Some(job) = &self.mesh_job else { return };
        let Some(result) = job.poll() else { return };
        self.mesh_job = None;
        match result {
            Ok(r) => {
                let u = self.doc.source.units.scale();
                let mut t =
                    TetMesh::new(r.meshed.nodes.iter().map(|p| p.map(|x| x * u)).collect(), r.meshed.tets.clone());
                t.fix_orientation();
                self.message(format!("meshed: {} nodes, {} tetrahedra", t.num_nodes(), t.num_tets()));
                self.grid = Some(Arc::new(t));
                self.grid_key = Some(Self::mesh_key(&self.doc.source));
                self.mesh_result = Some(r);
                self.retag();
                self.frame_all();
            }
            Err(e) => {
                self.tag_error = Some(format!("meshing failed: {e}"));
                self.message(format!("meshing failed: {e}"));
            }
        }
    }

    /// Whether a meshing job runs.
    pub fn meshing(&self) -> bool {
        self.mesh_job.is_some()
    }

    /// Waits for a running meshing job (tests, batch use).
    pub fn wait_meshing(&mut self) {
        if let Some(job) = self.mesh_job.take() {
            let r = job.wait();
            let (tx, rx) = std::sync::mpsc::channel();
            let _ = tx.send(r);
            self.mesh_job = Some(MeshJob::finished(rx));
            self.poll_meshing();
        }
    }

    /// Imports a surface file as the scenario's mesh and starts meshing it.
    pub fn import_surface(&mut self, path: &Path) {
        // Check the file reads before changing the document: a bad file leaves it as it was.
        if let Err(e) = fissure_preprocess::import::read_surface(path) {
            self.message(format!("could not import {}: {e}", path.display()));
            return;
        }
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let target = self.mesh_target_nodes;
        self.commit(|s| {
            s.mesh = MeshSource::Surface {
                path: path.display().to_string(),
                target_nodes: Some(target),
                spacing: None,
                expect_tets: None,
            };
            // Tags painted on another mesh mean nothing on this one.
            s.regions.clear();
            s.groups.clear();
            s.carve.clear();
            s.instruments.clear();
            s.name = path.file_stem().map_or("surface".into(), |n| n.to_string_lossy().into_owned());
        });
        self.message(format!("importing {}", path.display()));
    }

    /// Re-meshes the current surface at `mesh_target_nodes`.
    pub fn remesh(&mut self) {
        let target = self.mesh_target_nodes;
        if let MeshSource::Surface { .. } = self.doc.source.mesh {
            self.mesh_job = None;
            self.commit(|s| {
                if let MeshSource::Surface { target_nodes, spacing, expect_tets, .. } = &mut s.mesh {
                    *target_nodes = Some(target);
                    *spacing = None;
                    *expect_tets = None;
                }
                // Lists refer to the old mesh.
                s.regions.retain(|r| !matches!(r.select, Selector::List(_)));
                s.groups.retain(|g| !matches!(g.select, Selector::List(_)));
            });
        }
    }

    fn positions(&self) -> Option<Vec<f64>> {
        let t = self.tagged.as_ref()?;
        let mut x: Vec<f64> = t.mesh.rest.iter().flatten().copied().collect();
        if let Some(d) = &self.displacements
            && d.len() == x.len()
        {
            x.iter_mut().zip(d).for_each(|(x, d)| *x += f64::from(*d));
        }
        Some(x)
    }

    /// Bounds of the tagged mesh, metres.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let t = self.tagged.as_ref()?;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &t.mesh.rest {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Some((lo, hi))
    }

    /// Frames the mesh.
    pub fn frame_all(&mut self) {
        if let Some((lo, hi)) = self.bounds() {
            self.camera.frame(lo, hi);
            let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
            if self.brush.radius_m <= 0.0 || self.brush.radius_m > size {
                self.brush = Brush { radius_m: size / 12.0, depth_m: size / 12.0 };
            }
        }
    }

    fn clip_plane(&self) -> Option<ClipPlane> {
        let (on, axis, f) = self.clip;
        let (lo, hi) = self.bounds()?;
        on.then(|| {
            let mut normal = [0.0; 3];
            normal[axis] = 1.0;
            ClipPlane { normal, offset: lo[axis] + f64::from(f) * (hi[axis] - lo[axis]) }
        })
    }

    /// Tetrahedra painted with each material (counts, by material index).
    pub fn region_counts(&self) -> Vec<usize> {
        let mut c = vec![0; self.doc.source.materials.len()];
        if let Some(t) = &self.tagged {
            for &r in &t.mesh.region {
                if let Some(x) = c.get_mut(r as usize) {
                    *x += 1;
                }
            }
        }
        c
    }

    /// Nodes in any group.
    pub fn fixed_nodes(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .tagged
            .as_ref()
            .map(|t| t.groups.iter().flat_map(|g| g.nodes.iter().copied()).collect())
            .unwrap_or_default();
        v.sort_unstable();
        v.dedup();
        v
    }

    // ----- painting --------------------------------------------------------------------------

    /// One brush dab at viewport pixel `at` (in a `size` view): adds what the brush reaches
    /// to the open stroke. Returns whether the surface was hit.
    pub fn dab(&mut self, at: Pos2, size: Vec2) -> bool {
        let Some(x) = self.positions() else { return false };
        let Some(t) = &self.tagged else { return false };
        let (o, d) = self.camera.ray(at.x, at.y, size.x, size.y);
        let Some((_, dist)) = geometry::pick(&x, &self.faces, o, d) else { return false };
        let hit = [0, 1, 2].map(|k| o[k] + dist * d[k]);
        let picked = match self.tool {
            Tool::PaintRegion => self.brush.tets(&x, &t.mesh.tets, &self.shown, hit, d),
            Tool::PaintFixed => self.brush.nodes(&x, &t.mesh.tets, &self.shown, hit, d),
            _ => return false,
        };
        self.stroke_ray_dir = d;
        self.stroke.extend(picked);
        self.stroke.sort_unstable();
        self.stroke.dedup();
        self.geometry_dirty = true;
        true
    }

    /// Ends the open stroke: one undo step.
    pub fn end_stroke(&mut self) {
        if self.stroke.is_empty() {
            return;
        }
        let stroke = std::mem::take(&mut self.stroke);
        let Some(t) = &self.tagged else { return };
        match self.tool {
            Tool::PaintRegion => {
                let Some(m) = self.doc.source.materials.get(self.paint_material).map(|m| m.name.clone()) else {
                    return;
                };
                let grid: Vec<u32> = stroke.iter().map(|&i| t.grid_tet[i as usize]).collect();
                let n = grid.len();
                self.commit(|s| s.regions.push(RegionRule { material: m.clone(), select: Selector::List(grid) }));
                self.pin_mesh();
                self.message(format!("painted {n} tetrahedra {m}"));
            }
            Tool::PaintFixed => {
                let n = stroke.len();
                self.commit(|s| match s.groups.iter_mut().find(|g| g.name == PAINTED_FIXED) {
                    Some(GroupSource { select: Selector::List(ids), .. }) => {
                        ids.extend(stroke);
                        ids.sort_unstable();
                        ids.dedup();
                    }
                    _ => s.groups.push(GroupSource {
                        name: PAINTED_FIXED.into(),
                        select: Selector::List(stroke),
                        axes: [true; 3],
                        velocity_per_s: None,
                    }),
                });
                self.pin_mesh();
                self.message(format!("fixed {n} nodes"));
            }
            _ => {}
        }
    }

    /// Records the tetrahedron count painted lists refer to (compiling checks it).
    fn pin_mesh(&mut self) {
        let Some(n) = self.grid.as_ref().map(|g| g.num_tets()) else { return };
        if let MeshSource::Surface { expect_tets, .. } = &mut self.doc.source.mesh {
            *expect_tets = Some(n);
        }
    }

    /// Assigns the selected material to every tetrahedron whose centroid is in the box (file
    /// units), as a rule.
    pub fn assign_box(&mut self, lo: [f64; 3], hi: [f64; 3]) {
        let Some(m) = self.doc.source.materials.get(self.paint_material).map(|m| m.name.clone()) else { return };
        self.commit(|s| s.regions.push(RegionRule { material: m, select: Selector::Box { min: lo, max: hi } }));
    }

    // ----- instruments -----------------------------------------------------------------------

    /// Adds a spatula above the mesh, pointing down.
    pub fn add_spatula(&mut self) {
        let u = self.doc.source.units.scale();
        let (lo, hi) = self.bounds().unwrap_or(([0.0; 3], [0.05; 3]));
        let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]) / u);
        let size = (0..3).map(|k| (hi[k] - lo[k]) / u).fold(0.0, f64::max);
        // A brain spatula's proportions (30 x 10 x 1.5 mm on a 150 mm hemisphere), but never
        // thinner or narrower than the mesh spacing: contact captures surface nodes inside the
        // blade, and a blade thinner than the node spacing slips between them.
        let spacing = self.tagged.as_ref().map_or(0.0, |t| mean_edge_length(&t.mesh)) / u;
        let length = (size * 0.2).max(1e-3).max(2.0 * spacing);
        let width = (length * 0.35).max(2.0 * spacing);
        let thickness = (length * 0.05).max(spacing).max(1e-4);
        // Above the highest surface node (contact captures surface nodes; nothing starts
        // inside the blade, and the first node it meets is on its axis).
        let apex = self.tagged.as_ref().and_then(|t| {
            fissure::contact::surface_nodes(t.mesh.num_nodes(), &t.mesh.tets, &vec![1.0; t.mesh.num_tets()])
                .into_iter()
                .map(|n| t.mesh.rest[n as usize])
                .max_by(|a, b| a[2].total_cmp(&b[2]))
        });
        let (c, top) = match apex {
            Some(p) => ([p[0] / u, p[1] / u, p[2] / u], p[2] / u),
            None => (c, hi[2] / u),
        };
        let n = self.doc.source.instruments.len() + 1;
        let start = PoseSource {
            position: [c[0], c[1], top + 0.5 * length + 0.02 * size],
            length_axis: [0.0, 0.0, 1.0],
            thickness_axis: [1.0, 0.0, 0.0],
        };
        self.commit(|s| {
            s.instruments.push(InstrumentSource {
                name: format!("spatula-{n}"),
                length,
                width,
                thickness,
                motion: MotionSource::Keyframes(vec![
                    KeyframeSource { time_s: 0.0, pose: start },
                    // Down by 15% of the model's size in a second: touches after about 0.13 s.
                    KeyframeSource {
                        time_s: 1.0,
                        pose: PoseSource {
                            position: [start.position[0], start.position[1], start.position[2] - 0.15 * size],
                            ..start
                        },
                    },
                ]),
            })
        });
    }

    fn instruments_si(&self) -> Vec<fissure::contact::Instrument> {
        self.doc.source.instruments.iter().map(|i| scenario::instrument(&self.doc.source, i)).collect()
    }

    // ----- warnings and export ---------------------------------------------------------------

    /// What is wrong or suspicious before export.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let src = &self.doc.source;
        if let Some(e) = &self.tag_error {
            w.push(format!("the scenario does not compile: {e}"));
        }
        for (i, m) in src.materials.iter().enumerate() {
            let t = fissure::Material {
                young_modulus_pa: m.young_modulus_pa,
                poisson_ratio: m.poisson_ratio,
                density_kg_per_m3: m.density_kg_per_m3,
                fracture_threshold_pa: m.fracture_threshold_pa,
            };
            if let Err(e) = t.validate(i) {
                w.push(format!("material {i} '{}': {e}", m.name));
            }
        }
        for r in &src.regions {
            if !src.materials.iter().any(|m| m.name == r.material) {
                w.push(format!("a region rule names '{}', which has no material", r.material));
            }
        }
        let Some(t) = &self.tagged else { return w };
        let counts = self.region_counts();
        for (i, m) in src.materials.iter().enumerate() {
            if counts[i] == 0 && i > 0 {
                w.push(format!("material '{}' has no tetrahedra", m.name));
            }
        }
        // Bodies (connected components) with no prescribed node drift under any load.
        let comps = components(&t.mesh);
        let fixed = self.fixed_nodes();
        let mut has_fixed = vec![false; comps.count];
        for &n in &fixed {
            has_fixed[comps.of_node[n as usize] as usize] = true;
        }
        for (c, ok) in has_fixed.iter().enumerate() {
            if !ok {
                let size = comps.of_node.iter().filter(|&&k| k as usize == c).count();
                w.push(format!("body {} ({size} nodes) has no fixed node: it will move freely", c + 1));
            }
        }
        let surface = fissure::contact::surface_nodes(t.mesh.num_nodes(), &t.mesh.tets, &vec![1.0; t.mesh.num_tets()]);
        for inst in self.instruments_si() {
            let inside = surface.iter().filter(|&&n| inst.contains(0.0, t.mesh.rest[n as usize])).count();
            if inside > 0 {
                w.push(format!(
                    "instrument '{}' starts inside the tissue ({inside} surface nodes inside it)",
                    inst.name
                ));
            }
        }
        if src.instruments.is_empty() {
            w.push("no instrument: the package has no contact stage".into());
        }
        w
    }

    /// Compiles the document into the scene the package and the preview run.
    pub fn compile(&self) -> Result<fissure::scene::SceneSpec, String> {
        let t = self.tagged.clone().ok_or_else(|| self.tag_error.clone().unwrap_or_else(|| "no mesh yet".into()))?;
        scenario::finish(&self.doc.source, t, &self.doc.source.name).map_err(|e| e.to_string())
    }

    /// Writes the package.
    pub fn export(&mut self, path: &Path) -> bool {
        let result = self.compile().and_then(|spec| fissure::package::write(&spec, path).map_err(|e| e.to_string()));
        match result {
            Ok(()) => {
                self.message(format!("exported {}", path.display()));
                true
            }
            Err(e) => {
                self.message(format!("export failed: {e}"));
                false
            }
        }
    }

    fn ask_export(&mut self) {
        if let Some(p) = rfd::FileDialog::new().add_filter("Fissure package", &["fsp"]).save_file() {
            let w = self.warnings();
            if w.is_empty() {
                self.export(&p);
            } else {
                self.export_prompt = Some((p, w));
            }
        }
    }

    // ----- preview ---------------------------------------------------------------------------

    /// Stops and forgets the preview.
    pub fn reset_preview(&mut self) {
        self.preview = None;
        self.playing = false;
        self.last_step = None;
        self.steps_seen = 0;
        self.displacements = None;
        self.active = None;
        self.stress = None;
        self.forces.clear();
        self.ms_trace.clear();
        self.live_pose = None;
        self.geometry_dirty = true;
        if let Some(v) = &mut self.viewport
            && let Some(g) = &self.gpu
        {
            v.renderer.set_displacement_source(&g.device, Displacements::Own);
            v.renderer.write_displacements(&g.queue, &vec![0.0; 3 * v.nodes_for.unwrap_or(0)]);
        }
    }

    fn ensure_preview(&mut self) -> bool {
        if self.preview.is_some() {
            return true;
        }
        let mut spec = match self.compile() {
            Ok(s) => s,
            Err(e) => {
                self.message(format!("cannot preview: {e}"));
                return false;
            }
        };
        if let Some(i) = self.live
            && let Some(inst) = spec.instruments.get_mut(i)
        {
            let p = inst.motion.pose(0.0);
            inst.motion = fissure::contact::InstrumentMotion::Live(p);
            self.live_pose = Some(p);
        }
        let gpu = match (self.backend, &self.gpu) {
            (BackendKind::Gpu, Some(g)) => Some(fissure::backend::gpu::GpuContext::from_device(
                g.device.clone(),
                g.queue.clone(),
                g.adapter.get_info(),
            )),
            _ => None,
        };
        match Preview::start(spec, self.backend, gpu) {
            Ok(p) => {
                self.message(format!("preview on {}", p.backend));
                self.forces =
                    p.instruments.iter().map(|n| ForceTrace { name: n.clone(), points: Vec::new() }).collect();
                if let (Some(buf), Some(v), Some(g)) = (&p.gpu_displacements, &mut self.viewport, &self.gpu) {
                    v.renderer.set_displacement_source(&g.device, Displacements::Shared(buf.clone()));
                }
                self.preview = Some(p);
                true
            }
            Err(e) => {
                self.message(format!("cannot preview: {e}"));
                false
            }
        }
    }

    /// Starts or pauses the preview.
    pub fn toggle_play(&mut self) {
        if self.playing {
            if let Some(p) = &self.preview {
                p.send(Command::Pause);
            }
            self.playing = false;
        } else if self.ensure_preview() {
            if let Some(p) = &self.preview {
                p.send(Command::Speed(self.speed));
                p.send(Command::WantStress(self.colour_mode == ColourMode::Stress));
                p.send(Command::Play);
            }
            self.playing = true;
        }
    }

    /// Runs `n` preview steps.
    pub fn step_preview(&mut self, n: usize) {
        if self.ensure_preview()
            && let Some(p) = &self.preview
        {
            p.send(Command::WantStress(self.colour_mode == ColourMode::Stress));
            p.send(Command::Step(n));
        }
    }

    /// Takes the frames the preview sent.
    pub fn poll_preview(&mut self) {
        let Some(p) = &self.preview else { return };
        let frames: Vec<Frame> = p.frames();
        for f in frames {
            self.apply_frame(f);
        }
    }

    /// Waits until `steps` steps have arrived (tests).
    pub fn wait_steps(&mut self, steps: u64, timeout: std::time::Duration) -> bool {
        let start = Instant::now();
        while self.steps_seen < steps && start.elapsed() < timeout {
            let Some(p) = &self.preview else { return false };
            if let Some(f) = p.wait_frame(std::time::Duration::from_millis(100)) {
                self.apply_frame(f);
            }
        }
        self.steps_seen >= steps
    }

    fn apply_frame(&mut self, f: Frame) {
        if let Some(e) = f.error {
            self.message(e);
            self.playing = false;
            return;
        }
        self.steps_seen += 1;
        let t = f.info.time_s;
        for (trace, force) in self.forces.iter_mut().zip(&f.info.instrument_force_n) {
            trace.points.push([t, force.iter().map(|x| x * x).sum::<f64>().sqrt()]);
        }
        self.ms_trace.push([t, f.info.ms]);
        if f.displacements.is_some() {
            self.displacements = f.displacements;
        }
        if f.active.is_some() {
            self.active = f.active;
            self.geometry_dirty = true;
        }
        if f.stress.is_some() {
            self.stress = f.stress;
            self.geometry_dirty = true;
        }
        self.last_step = Some(f.info);
    }

    // ----- viewport --------------------------------------------------------------------------

    fn rebuild_geometry(&mut self) {
        self.geometry_dirty = false;
        let Some(t) = &self.tagged else {
            self.faces.clear();
            self.shown.clear();
            return;
        };
        let active = self.active.clone().unwrap_or_default();
        self.shown = geometry::shown_tets(&t.mesh, &active, self.clip_plane());
        self.faces = geometry::boundary_faces(&t.mesh.tets, &self.shown);
    }

    fn face_colour(&self, f: &Face) -> [f32; 4] {
        let Some(t) = &self.tagged else { return [0.7; 4] };
        if self.stroke.binary_search(&f.tet).is_ok() && self.tool == Tool::PaintRegion {
            return [1.0, 0.95, 0.3, 1.0];
        }
        if self.colour_mode == ColourMode::Stress
            && let Some(s) = &self.stress
        {
            return colour_map(s.get(f.tet as usize).copied().unwrap_or(0.0));
        }
        let r = t.mesh.region[f.tet as usize] as usize;
        self.doc.source.materials.get(r).map_or([0.7; 4], |m| colour_of(r, m))
    }

    /// Triangles of the shown faces, coloured.
    pub fn triangles(&self) -> Vec<Vertex> {
        let mut tri = Vec::with_capacity(self.faces.len() * 3);
        for f in &self.faces {
            let c = self.face_colour(f);
            tri.extend(f.nodes.iter().map(|&n| Vertex::at_node(n, c)));
        }
        tri
    }

    /// Lines: wireframe, fixed-node crosses, instruments and their force arrows.
    pub fn lines(&self) -> Vec<Vertex> {
        let mut lines = Vec::new();
        if self.wireframe {
            let c = [0.1, 0.1, 0.1, 1.0];
            for f in &self.faces {
                for k in 0..3 {
                    let (a, b) = (f.nodes[k], f.nodes[(k + 1) % 3]);
                    if a < b {
                        lines.push(Vertex::at_node(a, c));
                        lines.push(Vertex::at_node(b, c));
                    }
                }
            }
        }
        // Fixed nodes (and a fixed stroke in progress): small crosses.
        let size = self.bounds().map_or(1e-3, |(lo, hi)| (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max)) as f32;
        let arm = size * 0.006;
        let mut cross = |n: u32, c: [f32; 4]| {
            for k in 0..3 {
                let mut o = [0.0f32; 3];
                o[k] = arm;
                lines.push(Vertex { node: n, offset: o, colour: c });
                o[k] = -arm;
                lines.push(Vertex { node: n, offset: o, colour: c });
            }
        };
        // Only those of drawn tetrahedra (a clipped half hides its crosses too).
        let mut drawn = vec![false; self.tagged.as_ref().map_or(0, |t| t.mesh.num_nodes())];
        if let Some(t) = &self.tagged {
            for (nodes, _) in t.mesh.tets.iter().zip(&self.shown).filter(|(_, s)| **s) {
                nodes.iter().for_each(|&n| drawn[n as usize] = true);
            }
        }
        let fixed = self.fixed_nodes();
        for &n in fixed.iter().filter(|&&n| drawn.get(n as usize).copied().unwrap_or(false)).take(50_000) {
            cross(n, [0.2, 0.4, 1.0, 1.0]);
        }
        if self.tool == Tool::PaintFixed {
            for &n in &self.stroke {
                cross(n, [1.0, 0.95, 0.3, 1.0]);
            }
        }
        lines.extend(self.instrument_lines());
        lines
    }

    fn instrument_lines(&self) -> Vec<Vertex> {
        let mut lines = Vec::new();
        let t_s = self.last_step.as_ref().map_or(0.0, |s| s.time_s);
        let poses = self.last_step.as_ref().map(|s| s.instrument_poses.clone()).unwrap_or_default();
        for (i, mut inst) in self.instruments_si().into_iter().enumerate() {
            if let Some(p) = poses.get(i).copied().or(if self.live == Some(i) { self.live_pose } else { None }) {
                inst.motion = fissure::contact::InstrumentMotion::Live(p);
            }
            let c = inst.corners(t_s);
            let colour = if self.live == Some(i) { [1.0, 0.5, 0.1, 1.0] } else { [0.9, 0.9, 0.95, 1.0] };
            for (a, b) in
                [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
            {
                lines.push(Vertex::at(c[a], colour));
                lines.push(Vertex::at(c[b], colour));
            }
            // The reaction force (what the haptic device renders) as an arrow from the blade.
            if let Some(f) = self.last_step.as_ref().and_then(|s| s.instrument_force_n.get(i)) {
                let centre = [0, 1, 2].map(|k| (0..8).map(|j| c[j][k]).sum::<f64>() / 8.0);
                let scale = inst.length_m / 0.2; // 0.2 N per blade length
                let tip = [0, 1, 2].map(|k| centre[k] + f[k] * scale);
                let red = [1.0, 0.2, 0.2, 1.0];
                lines.push(Vertex::at(centre, red));
                lines.push(Vertex::at(tip, red));
            }
        }
        lines
    }

    fn draw_viewport(&mut self, ui: &mut egui::Ui) {
        let avail = ui.available_size();
        let (rect, response) = ui.allocate_exact_size(avail, Sense::click_and_drag());
        let ppp = ui.ctx().pixels_per_point();
        let size_px = [(rect.width() * ppp).round().max(1.0) as u32, (rect.height() * ppp).round().max(1.0) as u32];
        self.viewport_size = size_px;
        self.handle_viewport_input(ui, &response, rect);
        if self.geometry_dirty {
            self.rebuild_geometry();
            self.upload_geometry();
            self.scene_version += 1;
        } else if self.preview.is_some() && self.steps_seen != self.lines_for_step {
            self.lines_for_step = self.steps_seen;
            self.scene_version += 1;
            // Instruments and arrows move every step; the triangles stay.
            let lines = self.lines();
            if let (Some(v), Some(g)) = (&mut self.viewport, &self.gpu) {
                v.renderer.set_lines(&g.device, &g.queue, &lines);
            }
        }
        let Some(g) = self.gpu.clone() else {
            ui.painter().rect_filled(rect, 0.0, Color32::from_gray(30));
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "no GPU adapter: no viewport",
                egui::FontId::default(),
                Color32::WHITE,
            );
            return;
        };
        let Some(v) = &mut self.viewport else { return };
        // Only a changed view is uploaded and drawn again (camera, geometry, a new step).
        let key = (self.camera, size_px, self.scene_version);
        let recreated = if self.drawn != Some(key) || v.texture.is_none() {
            self.drawn = Some(key);
            if let Some(d) = &self.displacements {
                v.renderer.write_displacements(&g.queue, d);
            }
            let colour_disp = (self.colour_mode == ColourMode::Displacement).then(|| {
                self.displacements.as_ref().filter(|_| self.last_step.is_some()).map_or(1e-3, |d| {
                    d.chunks(3).map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()).fold(1e-6, f32::max)
                })
            });
            let vp = self.camera.view_proj(rect.width() / rect.height().max(1.0));
            v.renderer.render(&g.device, &g.queue, size_px, vp, 1.0, colour_disp)
        } else {
            false
        };
        if let Some(view) = v.renderer.colour_view() {
            let mut r = g.renderer.write();
            match v.texture {
                None => v.texture = Some(r.register_native_texture(&g.device, view, eframe::wgpu::FilterMode::Linear)),
                Some(id) if recreated => {
                    r.update_egui_texture_from_wgpu_texture(&g.device, view, eframe::wgpu::FilterMode::Linear, id)
                }
                Some(_) => {}
            }
        }
        if let Some(id) = v.texture {
            ui.painter().image(id, rect, Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
        }
        // Brush outline.
        if matches!(self.tool, Tool::PaintRegion | Tool::PaintFixed)
            && let Some(h) = self.hover
        {
            let px_per_m = rect.height() as f64 / (2.0 * self.camera.distance * (self.camera.fov_y / 2.0).tan());
            ui.painter().circle_stroke(
                rect.min + h.to_vec2(),
                (self.brush.radius_m * px_per_m) as f32,
                egui::Stroke::new(1.5, Color32::YELLOW),
            );
        }
    }

    fn upload_geometry(&mut self) {
        let Some(g) = self.gpu.clone() else { return };
        if self.viewport.is_none() {
            self.viewport = Some(Viewport { renderer: ViewRenderer::new(&g.device), texture: None, nodes_for: None });
        }
        let n = self.tagged.as_ref().map(|t| t.mesh.num_nodes());
        let (tri, lines) = (self.triangles(), self.lines());
        let shared = self.preview.as_ref().and_then(|p| p.gpu_displacements.clone());
        let Some(v) = &mut self.viewport else { return };
        if v.nodes_for != n {
            let rest: Vec<f64> =
                self.tagged.as_ref().map(|t| t.mesh.rest.iter().flatten().copied().collect()).unwrap_or_default();
            v.renderer.set_nodes(&g.device, &rest);
            if let Some(b) = shared {
                v.renderer.set_displacement_source(&g.device, Displacements::Shared(b));
            }
            v.nodes_for = n;
        }
        v.renderer.set_geometry(&g.device, &g.queue, &tri, &lines);
    }

    /// The viewport image as RGBA8 (tests, snapshots): width, height, pixels.
    pub fn viewport_pixels(&self) -> Option<(u32, u32, Vec<u8>)> {
        let g = self.gpu.as_ref()?;
        self.viewport.as_ref()?.renderer.read_pixels(&g.device, &g.queue)
    }

    fn handle_viewport_input(&mut self, ui: &egui::Ui, response: &egui::Response, rect: Rect) {
        self.hover = response.hover_pos().map(|p| (p - rect.min).to_pos2());
        let shift = ui.input(|i| i.modifiers.shift);
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if response.hovered() && scroll != 0.0 {
            self.camera.zoom(scroll / 50.0);
        }
        let delta = response.drag_delta();
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (response.dragged_by(egui::PointerButton::Primary) && shift)
        {
            self.camera.pan(delta.x, delta.y, rect.height());
            return;
        }
        let primary = response.dragged_by(egui::PointerButton::Primary) || response.clicked();
        match self.tool {
            Tool::Orbit => {
                if response.dragged_by(egui::PointerButton::Primary) {
                    self.camera.orbit(delta.x, delta.y);
                }
            }
            Tool::PaintRegion | Tool::PaintFixed => {
                if primary && let Some(h) = self.hover {
                    self.dab(h, rect.size());
                }
                if response.drag_stopped() || response.clicked() {
                    self.end_stroke();
                }
            }
            Tool::Drive => {
                if response.dragged_by(egui::PointerButton::Primary) {
                    self.drive(delta, rect.height());
                }
            }
        }
    }

    /// Moves the live instrument by a drag in the view plane.
    pub fn drive(&mut self, delta: Vec2, height: f32) {
        let Some(i) = self.live else { return };
        if self.preview.is_none() {
            return;
        }
        let Some(mut pose) = self.live_pose else { return };
        let (r, u, _) = self.camera.basis();
        let per_px = 2.0 * self.camera.distance * (self.camera.fov_y / 2.0).tan() / f64::from(height.max(1.0));
        for k in 0..3 {
            pose.position_m[k] += (f64::from(delta.x) * r[k] - f64::from(delta.y) * u[k]) * per_px;
        }
        self.live_pose = Some(pose);
        if let Some(p) = &self.preview {
            p.send(Command::LivePose(i, pose));
        }
    }

    // ----- UI --------------------------------------------------------------------------------

    fn shortcuts(&mut self, ctx: &egui::Context) {
        let cmd = Modifiers::COMMAND;
        let sc = |m, k| KeyboardShortcut::new(m, k);
        let consume = |s: KeyboardShortcut| ctx.input_mut(|i| i.consume_shortcut(&s));
        if consume(sc(cmd | Modifiers::SHIFT, Key::Z)) {
            self.redo();
        }
        if consume(sc(cmd, Key::Z)) {
            self.undo();
        }
        if consume(sc(cmd | Modifiers::SHIFT, Key::S)) {
            if let Some(p) = rfd::FileDialog::new().add_filter("scenario", &["toml"]).save_file() {
                self.save_as(&p);
            }
        }
        if consume(sc(cmd, Key::S)) {
            self.save();
        }
        if consume(sc(cmd, Key::N)) {
            self.set_document(Document::built_in());
        }
        if consume(sc(cmd, Key::O)) {
            if let Some(p) = rfd::FileDialog::new().add_filter("scenario", &["toml"]).pick_file() {
                self.open(&p);
            }
        }
        if consume(sc(cmd, Key::I)) {
            self.pick_surface();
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
            self.wireframe = !self.wireframe;
            self.geometry_dirty = true;
        }
        if plain(Key::C) {
            self.clip.0 = !self.clip.0;
            self.geometry_dirty = true;
        }
        for (k, t) in [
            (Key::Num1, Tool::Orbit),
            (Key::Num2, Tool::PaintRegion),
            (Key::Num3, Tool::PaintFixed),
            (Key::Num4, Tool::Drive),
        ] {
            if plain(k) {
                self.tool = t;
            }
        }
        if plain(Key::Escape) {
            if let Some(j) = &self.mesh_job {
                j.cancel();
            }
            self.tool = Tool::Orbit;
        }
        if plain(Key::F1) {
            self.show_help = !self.show_help;
        }
    }

    fn pick_surface(&mut self) {
        if let Some(p) = rfd::FileDialog::new().add_filter("surface", &["obj", "stl", "ply", "gii", "gz"]).pick_file() {
            self.import_surface(&p);
        }
    }

    /// Handles files dropped on the window: scenarios open, surfaces import, others are
    /// refused with a message.
    pub fn drop_file(&mut self, path: &Path) {
        let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        if name.ends_with(".toml") {
            self.open(path);
        } else if [".obj", ".stl", ".ply", ".gii", ".gz"].iter().any(|e| name.ends_with(e)) {
            self.import_surface(path);
        } else {
            self.message(format!(
                "cannot use {}: drop a scenario (.toml) or a surface (.obj, .stl, .ply, .gii, optionally .gz)",
                path.display()
            ));
        }
    }

    fn menu_bar(&mut self, ui: &mut egui::Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.button("New (built-in case)    Ctrl+N").clicked() {
                    self.set_document(Document::built_in());
                }
                if ui.button("Open...    Ctrl+O").clicked()
                    && let Some(p) = rfd::FileDialog::new().add_filter("scenario", &["toml"]).pick_file()
                {
                    self.open(&p);
                }
                ui.menu_button("Open recent", |ui| {
                    for p in self.recent.clone() {
                        if ui.button(p.display().to_string()).clicked() {
                            self.open(&p);
                        }
                    }
                });
                if ui.button("Save    Ctrl+S").clicked() {
                    self.save();
                }
                if ui.button("Save as...    Ctrl+Shift+S").clicked()
                    && let Some(p) = rfd::FileDialog::new().add_filter("scenario", &["toml"]).save_file()
                {
                    self.save_as(&p);
                }
                ui.separator();
                if ui.button("Import surface...    Ctrl+I").clicked() {
                    self.pick_surface();
                }
                if ui.button("Export package...    Ctrl+E").clicked() {
                    self.ask_export();
                }
                ui.separator();
                if ui.button("Quit").clicked() {
                    ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
            ui.menu_button("Edit", |ui| {
                if ui.add_enabled(!self.undo.is_empty(), egui::Button::new("Undo    Ctrl+Z")).clicked() {
                    self.undo();
                }
                if ui.add_enabled(!self.redo.is_empty(), egui::Button::new("Redo    Ctrl+Shift+Z")).clicked() {
                    self.redo();
                }
            });
            ui.menu_button("View", |ui| {
                if ui.button("Frame all    F").clicked() {
                    self.frame_all();
                }
                if ui.checkbox(&mut self.wireframe, "Wireframe    W").changed() {
                    self.geometry_dirty = true;
                }
            });
            if ui.button("Help    F1").clicked() {
                self.show_help = !self.show_help;
            }
        });
    }

    fn side_panel(&mut self, ui: &mut egui::Ui) {
        egui::ScrollArea::vertical().show(ui, |ui| {
            let before = self.doc.source.clone();
            ui.heading("Scenario");
            ui.horizontal(|ui| {
                ui.label("Name");
                ui.text_edit_singleline(&mut self.doc.source.name);
            });
            ui.label(format!("Units: {:?} (lengths in the file)", self.doc.source.units).to_lowercase());
            egui::CollapsingHeader::new("Mesh").default_open(true).show(ui, |ui| self.mesh_panel(ui));
            egui::CollapsingHeader::new("Regions and materials")
                .default_open(true)
                .show(ui, |ui| self.regions_panel(ui));
            egui::CollapsingHeader::new("Tools").default_open(true).show(ui, |ui| self.tools_panel(ui));
            egui::CollapsingHeader::new("Instruments").default_open(true).show(ui, |ui| self.instruments_panel(ui));
            egui::CollapsingHeader::new("Solver").show(ui, |ui| {
                let s = &mut self.doc.source.solver;
                // Shown in ms; stored in seconds (the step settings' own field).
                let dt_ms = egui::DragValue::from_get_set(|v| {
                    if let Some(ms) = v {
                        s.dt_s = ms * 1e-3;
                    }
                    s.dt_s * 1e3
                });
                ui.add(dt_ms.range(0.1..=100.0).prefix("dt ").suffix(" ms"));
                ui.add(egui::DragValue::new(&mut s.rel_tol).range(1e-12..=1e-1).speed(1e-7).prefix("CG tolerance "));
                ui.add(egui::DragValue::new(&mut s.max_iter).range(1..=10_000).prefix("CG cap "));
            });
            egui::CollapsingHeader::new("Warnings").default_open(true).show(ui, |ui| {
                let w = self.warnings_cache.get_or_insert_with(Vec::new).clone();
                if w.is_empty() {
                    ui.label("none");
                }
                for w in w {
                    ui.colored_label(Color32::from_rgb(240, 190, 80), w);
                }
            });
            // Widgets edit the source in place; one undo step per gesture (a drag, a typing
            // burst), closed when the pointer is released and no text field has focus.
            let gesture = ui.input(|i| i.pointer.any_down()) || ui.ctx().egui_wants_keyboard_input();
            if before != self.doc.source {
                // Continuing a gesture: its start is already on the undo stack.
                self.after_edit_with(before, !self.edit_open);
                self.edit_open = gesture;
            } else if !gesture {
                self.edit_open = false;
            }
        });
    }

    fn mesh_panel(&mut self, ui: &mut egui::Ui) {
        match &self.doc.source.mesh {
            MeshSource::Box { nodes, size } => {
                ui.label(format!("generated box: {nodes:?} nodes, {size:?}"));
            }
            MeshSource::Surface { path, .. } => {
                ui.label(format!("surface: {path}"));
            }
        }
        if let Some(t) = &self.tagged {
            ui.label(format!("{} nodes, {} tetrahedra", t.mesh.num_nodes(), t.mesh.num_tets()));
        }
        ui.horizontal(|ui| {
            if ui.button("Import surface...").clicked() {
                self.pick_surface();
            }
            ui.add(egui::DragValue::new(&mut self.mesh_target_nodes).range(100..=500_000).prefix("target nodes "));
        });
        if matches!(self.doc.source.mesh, MeshSource::Surface { .. }) && ui.button("Re-mesh").clicked() {
            self.remesh();
        }
        if let Some(job) = &self.mesh_job {
            let (stage, f) = job.progress();
            ui.horizontal(|ui| {
                ui.add(egui::ProgressBar::new(f as f32).text(stage).desired_width(180.0));
                if ui.button("Cancel").clicked() {
                    job.cancel();
                }
            });
            ui.ctx().request_repaint();
        }
        if let Some(r) = &self.mesh_result {
            ui.label(format!("dihedral angles {:.1} - {:.1} deg", r.dihedral_deg[0], r.dihedral_deg[1]));
            let bars: Vec<Bar> = r
                .radius_ratio_histogram
                .iter()
                .enumerate()
                .map(|(i, &c)| Bar::new(0.05 + 0.1 * i as f64, c as f64).width(0.09))
                .collect();
            Plot::new("quality")
                .height(90.0)
                .show_axes([true, false])
                .allow_drag(false)
                .allow_zoom(false)
                .show(ui, |p| p.bar_chart(BarChart::new("radius ratio", bars)));
            egui::CollapsingHeader::new("Surface check and mesh report").show(ui, |ui| {
                ui.monospace(&r.meshed.report);
            });
        }
        if let Some(e) = &self.tag_error {
            ui.colored_label(Color32::from_rgb(240, 120, 100), e);
        }
    }

    fn regions_panel(&mut self, ui: &mut egui::Ui) {
        let counts = self.region_counts();
        let mut rename: Option<(String, String)> = None;
        let mut remove = None;
        let n = self.doc.source.materials.len();
        for (i, m) in self.doc.source.materials.iter_mut().enumerate() {
            ui.push_id(i, |ui| {
                ui.horizontal(|ui| {
                    ui.radio_value(&mut self.paint_material, i, "");
                    let mut c = m.colour.unwrap_or_else(|| {
                        let f = colour_of(i, m);
                        [(f[0] * 255.0) as u8, (f[1] * 255.0) as u8, (f[2] * 255.0) as u8]
                    });
                    if ui.color_edit_button_srgb(&mut c).changed() {
                        m.colour = Some(c);
                    }
                    let old = m.name.clone();
                    if ui.add(egui::TextEdit::singleline(&mut m.name).desired_width(90.0)).changed() {
                        rename = Some((old, m.name.clone()));
                    }
                    ui.label(format!("{} tets", counts.get(i).copied().unwrap_or(0)));
                    if n > 1 && i > 0 && ui.small_button("x").on_hover_text("remove").clicked() {
                        remove = Some(i);
                    }
                });
                ui.horizontal(|ui| {
                    ui.add(egui::DragValue::new(&mut m.young_modulus_pa).range(1.0..=1e9).prefix("E ").suffix(" Pa"));
                    ui.add(egui::DragValue::new(&mut m.poisson_ratio).range(0.0..=0.499).speed(0.005).prefix("nu "));
                });
                ui.horizontal(|ui| {
                    ui.add(
                        egui::DragValue::new(&mut m.density_kg_per_m3).range(1.0..=1e5).prefix("rho ").suffix(" kg/m3"),
                    );
                    let mut breaks = m.fracture_threshold_pa.is_some();
                    if ui.checkbox(&mut breaks, "breaks at").changed() {
                        m.fracture_threshold_pa = breaks.then_some(m.young_modulus_pa);
                    }
                    if let Some(t) = &mut m.fracture_threshold_pa {
                        ui.add(egui::DragValue::new(t).range(1.0..=1e9).suffix(" Pa"));
                    }
                });
            });
        }
        if let Some((old, new)) = rename {
            for r in &mut self.doc.source.regions {
                if r.material == old {
                    r.material = new.clone();
                }
            }
        }
        if let Some(i) = remove {
            let name = self.doc.source.materials.remove(i).name;
            self.doc.source.regions.retain(|r| r.material != name);
            self.paint_material = self.paint_material.min(self.doc.source.materials.len() - 1);
        }
        if ui.button("Add region").clicked() {
            let k = self.doc.source.materials.len();
            self.doc.source.materials.push(MaterialSource {
                name: format!("region-{k}"),
                young_modulus_pa: 1000.0,
                poisson_ratio: 0.4,
                density_kg_per_m3: 1000.0,
                fracture_threshold_pa: None,
                colour: None,
            });
            self.paint_material = k;
        }
    }

    fn tools_panel(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            ui.selectable_value(&mut self.tool, Tool::Orbit, "Orbit (1)");
            ui.selectable_value(&mut self.tool, Tool::PaintRegion, "Paint region (2)");
            ui.selectable_value(&mut self.tool, Tool::PaintFixed, "Paint fixed (3)");
            ui.selectable_value(&mut self.tool, Tool::Drive, "Drive (4)");
        });
        let u = self.doc.source.units.scale();
        let mut r = self.brush.radius_m / u;
        let mut d = self.brush.depth_m / u;
        ui.horizontal(|ui| {
            ui.add(egui::DragValue::new(&mut r).range(0.0..=1e3).speed(0.1).prefix("brush radius "));
            ui.add(egui::DragValue::new(&mut d).range(0.0..=1e3).speed(0.1).prefix("depth "));
        });
        self.brush = Brush { radius_m: r * u, depth_m: d * u };
        ui.horizontal(|ui| {
            let mut changed = ui.checkbox(&mut self.clip.0, "Clip (C)").changed();
            changed |= egui::ComboBox::from_id_salt("clip axis")
                .selected_text(["x", "y", "z"][self.clip.1])
                .show_ui(ui, |ui| {
                    (0..3)
                        .map(|k| ui.selectable_value(&mut self.clip.1, k, ["x", "y", "z"][k]).changed())
                        .fold(false, |a, b| a | b)
                })
                .inner
                .unwrap_or(false);
            changed |= ui.add(egui::Slider::new(&mut self.clip.2, 0.0..=1.0).show_value(false)).changed();
            if changed {
                self.geometry_dirty = true;
            }
        });
        if self.clip.0 && ui.button("Assign region beyond the plane").clicked() {
            if let (Some(p), Some(m)) =
                (self.clip_plane(), self.doc.source.materials.get(self.paint_material).map(|m| m.name.clone()))
            {
                let point = p.normal.map(|n| n * p.offset / u);
                // Beyond the plane = the hidden side: the half-space whose outward normal is -n.
                let normal = p.normal.map(|n| -n);
                self.commit(|s| {
                    s.regions.push(RegionRule { material: m, select: Selector::HalfSpace { point, normal } })
                });
            }
        }
        ui.horizontal(|ui| {
            ui.label("Colour");
            let mut changed = ui.selectable_value(&mut self.colour_mode, ColourMode::Region, "regions").changed();
            changed |= ui.selectable_value(&mut self.colour_mode, ColourMode::Stress, "stress").changed();
            changed |= ui.selectable_value(&mut self.colour_mode, ColourMode::Displacement, "displacement").changed();
            if changed {
                self.geometry_dirty = true;
                if let Some(p) = &self.preview {
                    p.send(Command::WantStress(self.colour_mode == ColourMode::Stress));
                }
            }
        });
    }

    fn instruments_panel(&mut self, ui: &mut egui::Ui) {
        let mut remove = None;
        for (i, inst) in self.doc.source.instruments.iter_mut().enumerate() {
            ui.push_id(("instrument", i), |ui| {
                ui.horizontal(|ui| {
                    ui.text_edit_singleline(&mut inst.name);
                    if ui.small_button("x").on_hover_text("remove").clicked() {
                        remove = Some(i);
                    }
                });
                ui.horizontal(|ui| {
                    ui.add(egui::DragValue::new(&mut inst.length).range(0.01..=1e3).speed(0.1).prefix("L "));
                    ui.add(egui::DragValue::new(&mut inst.width).range(0.01..=1e3).speed(0.1).prefix("W "));
                    ui.add(egui::DragValue::new(&mut inst.thickness).range(0.01..=1e3).speed(0.05).prefix("T "));
                });
                match &mut inst.motion {
                    MotionSource::Velocity { start, velocity_per_s } => {
                        pose_ui(ui, "start", start);
                        vec_ui(ui, "velocity /s", velocity_per_s);
                    }
                    MotionSource::Pivot { start, .. } => pose_ui(ui, "start", start),
                    MotionSource::Keyframes(keys) => {
                        let mut drop_key = None;
                        for (k, key) in keys.iter_mut().enumerate() {
                            ui.push_id(k, |ui| {
                                ui.horizontal(|ui| {
                                    ui.add(
                                        egui::DragValue::new(&mut key.time_s)
                                            .range(0.0..=1e4)
                                            .speed(0.05)
                                            .prefix("t ")
                                            .suffix(" s"),
                                    );
                                    if ui.small_button("x").clicked() {
                                        drop_key = Some(k);
                                    }
                                });
                                pose_ui(ui, "at", &mut key.pose);
                            });
                        }
                        if let Some(k) = drop_key.filter(|_| keys.len() > 1) {
                            keys.remove(k);
                        }
                        if ui.button("Add keyframe").clicked()
                            && let Some(last) = keys.last().copied()
                        {
                            keys.push(KeyframeSource { time_s: last.time_s + 1.0, pose: last.pose });
                        }
                    }
                }
                let mut live = self.live == Some(i);
                if ui.checkbox(&mut live, "drive live with the mouse (tool 4)").changed() {
                    self.live = live.then_some(i);
                    self.preview = None;
                    if live {
                        self.tool = Tool::Drive;
                    }
                }
            });
            ui.separator();
        }
        if let Some(i) = remove {
            self.doc.source.instruments.remove(i);
            self.live = None;
        }
        if ui.button("Add spatula").clicked() {
            self.add_spatula();
        }
    }

    fn preview_bar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if ui.button(if self.playing { "Pause (Space)" } else { "Play (Space)" }).clicked() {
                self.toggle_play();
            }
            if ui.button("Step (.)").clicked() {
                self.step_preview(1);
            }
            if ui.button("Reset (R)").clicked() {
                self.reset_preview();
            }
            ui.label("speed");
            let mut s = self.speed;
            egui::ComboBox::from_id_salt("speed").selected_text(format!("{s}x")).show_ui(ui, |ui| {
                for v in [0.1, 0.25, 0.5, 1.0, 2.0, 4.0] {
                    ui.selectable_value(&mut s, v, format!("{v}x"));
                }
            });
            if s != self.speed {
                self.speed = s;
                if let Some(p) = &self.preview {
                    p.send(Command::Speed(s));
                }
            }
            ui.separator();
            let before = self.backend;
            ui.selectable_value(&mut self.backend, BackendKind::Cpu, "CPU");
            ui.selectable_value(&mut self.backend, BackendKind::Gpu, "GPU");
            if before != self.backend {
                self.reset_preview();
            }
            ui.separator();
            match &self.last_step {
                Some(s) => ui.label(format!(
                    "t {:.2} s | {:.1} ms/step | CG {} it, residual {:.1e}{} | removed {} | contact {}{}",
                    s.time_s,
                    s.ms,
                    s.iterations,
                    s.residual,
                    if s.converged { "" } else { " NOT CONVERGED" },
                    s.removed_total,
                    s.contact_nodes,
                    if s.inverted > 0 { format!(" | {} inverted", s.inverted) } else { String::new() },
                )),
                None => ui.label("preview stopped"),
            };
        });
    }

    fn plots(&self, ui: &mut egui::Ui) {
        ui.columns(2, |cols| {
            Plot::new("forces").height(110.0).legend(Legend::default()).x_axis_label("s").y_axis_label("N").show(
                &mut cols[0],
                |p| {
                    for f in &self.forces {
                        p.line(Line::new(f.name.clone(), f.points.clone()));
                    }
                },
            );
            Plot::new("ms").height(110.0).x_axis_label("s").y_axis_label("ms / step").show(&mut cols[1], |p| {
                p.line(Line::new("step time", self.ms_trace.clone()));
            });
        });
    }

    fn dialogs(&mut self, ctx: &egui::Context) {
        if let Some(r) = &self.recovery {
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
                Some(false) => {
                    self.recovery = None;
                    self.state_dir.clear_recovery();
                }
                None => {}
            }
        }
        if self.quit_prompt {
            egui::Window::new("Unsaved changes").collapsible(false).show(ctx, |ui| {
                ui.label(format!("'{}' has unsaved changes.", self.doc.source.name));
                ui.horizontal(|ui| {
                    if ui.button("Save and quit").clicked() && self.save() {
                        self.quit_prompt = false;
                        self.doc.dirty = false;
                        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    }
                    if ui.button("Quit without saving").clicked() {
                        self.quit_prompt = false;
                        self.doc.dirty = false;
                        self.state_dir.clear_recovery();
                        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    }
                    if ui.button("Cancel").clicked() {
                        self.quit_prompt = false;
                    }
                });
            });
        }
        if let Some((path, warnings)) = self.export_prompt.clone() {
            egui::Window::new("Export with warnings?").collapsible(false).show(ctx, |ui| {
                for w in &warnings {
                    ui.label(w);
                }
                ui.horizontal(|ui| {
                    if ui.button("Export anyway").clicked() {
                        self.export(&path);
                        self.export_prompt = None;
                    }
                    if ui.button("Cancel").clicked() {
                        self.export_prompt = None;
                    }
                });
            });
        }
        if self.show_help {
            egui::Window::new("Keyboard shortcuts").open(&mut self.show_help).show(ctx, |ui| {
                egui::Grid::new("shortcuts").striped(true).show(ui, |ui| {
                    for (k, what) in SHORTCUTS {
                        ui.monospace(*k);
                        ui.label(*what);
                        ui.end_row();
                    }
                });
            });
        }
    }

    /// Frame time statistics of the UI: (median ms, frames measured).
    pub fn frame_time_median_ms(&self) -> Option<(f32, usize)> {
        let mut v = self.frame_ms.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        Some((v[v.len() / 2], v.len()))
    }

    /// One UI pass (what eframe calls every frame).
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        let now = Instant::now();
        if let Some(t) = self.last_frame.replace(now) {
            self.frame_ms.push(t.elapsed().as_secs_f32() * 1e3);
            if self.frame_ms.len() > 600 {
                self.frame_ms.remove(0);
            }
        }
        let dropped: Vec<PathBuf> = ctx.input(|i| i.raw.dropped_files.iter().map(|f| f.path().to_path_buf()).collect());
        for p in dropped {
            self.drop_file(&p);
        }
        if ctx.input(|i| i.viewport().close_requested()) {
            if self.doc.dirty {
                ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
                self.quit_prompt = true;
            } else {
                self.state_dir.clear_recovery();
            }
        }
        self.poll_meshing();
        self.poll_preview();
        if self.warnings_cache.is_none() {
            self.warnings_cache = Some(self.warnings());
        }
        self.shortcuts(&ctx);
        if self.doc.autosave_due() {
            if let Err(e) = self.doc.autosave(&self.state_dir) {
                self.message(format!("autosave failed: {e:#}"));
            }
        }
        ctx.send_viewport_cmd(egui::ViewportCommand::Title(self.doc.title()));
        egui::Panel::top("menu").show(ui, |ui| self.menu_bar(ui));
        egui::Panel::bottom("status").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.label(self.messages.last().cloned().unwrap_or_default());
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    if let Some((ms, _)) = self.frame_time_median_ms() {
                        ui.label(format!("UI {ms:.1} ms/frame"));
                    }
                    if self.doc.dirty {
                        ui.label("modified");
                    }
                });
            });
        });
        egui::Panel::left("side").default_size(330.0).show(ui, |ui| self.side_panel(ui));
        egui::Panel::bottom("preview").show(ui, |ui| {
            self.preview_bar(ui);
            self.plots(ui);
        });
        egui::CentralPanel::default().show(ui, |ui| self.draw_viewport(ui));
        self.dialogs(&ctx);
        if self.playing || self.mesh_job.is_some() {
            ctx.request_repaint();
        }
    }
}

impl eframe::App for EditorApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

fn vec_ui(ui: &mut egui::Ui, label: &str, v: &mut [f64; 3]) {
    ui.horizontal(|ui| {
        ui.label(label);
        for x in v.iter_mut() {
            ui.add(egui::DragValue::new(x).speed(0.1));
        }
    });
}

fn pose_ui(ui: &mut egui::Ui, label: &str, p: &mut PoseSource) {
    vec_ui(ui, label, &mut p.position);
}

/// Mean edge length of a mesh's tetrahedra (each tetrahedron's six edges), metres.
fn mean_edge_length(mesh: &TetMesh) -> f64 {
    let d = |a: u32, b: u32| {
        let (p, q) = (mesh.rest[a as usize], mesh.rest[b as usize]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let sum: f64 = mesh
        .tets
        .iter()
        .map(|t| d(t[0], t[1]) + d(t[0], t[2]) + d(t[0], t[3]) + d(t[1], t[2]) + d(t[1], t[3]) + d(t[2], t[3]))
        .sum();
    sum / (6 * mesh.tets.len()).max(1) as f64
}

/// Connected components of a mesh (nodes sharing a tetrahedron).
struct Components {
    of_node: Vec<u32>,
    count: usize,
}

fn components(mesh: &TetMesh) -> Components {
    let n = mesh.num_nodes();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in &mesh.tets {
        for k in 1..4 {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
            if a != b {
                parent[a as usize] = b;
            }
        }
    }
    let used: Vec<bool> = {
        let mut u = vec![false; n];
        mesh.tets.iter().flatten().for_each(|&i| u[i as usize] = true);
        u
    };
    let mut label = vec![u32::MAX; n];
    let mut count = 0;
    let mut of_node = vec![0; n];
    for i in 0..n {
        let r = find(&mut parent, i as u32) as usize;
        if used[i] {
            if label[r] == u32::MAX {
                label[r] = count;
                count += 1;
            }
            of_node[i] = label[r];
        }
    }
    Components { of_node, count: count as usize }
}
