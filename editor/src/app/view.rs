//! The view sub-state and the viewport: camera and display options, the faces shown (after
//! clipping and removed elements), the colours and lines drawn, the renderer and its texture,
//! and the viewport's mouse input.

use eframe::egui::{self, Color32, Pos2, Rect, Sense};
use fissure::scenario::MaterialSource;

use crate::camera::OrbitCamera;
use crate::geometry::{self, Brush, ClipPlane, Face};
use crate::render::{Displacements, Vertex, ViewRenderer};

use super::EditorApp;
use super::tools::Tool;

/// How the surface is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColourMode {
    /// By region (material).
    Region,
    /// Max principal stress / threshold (fracture scenes).
    Stress,
    /// Displacement magnitude.
    Displacement,
    /// Distance from the mesh boundary to the scan it was meshed from (red at the largest).
    ScanDistance,
}

/// A running viewport renderer and the egui texture that shows it.
pub(crate) struct ViewTarget {
    pub(crate) renderer: ViewRenderer,
    texture: Option<egui::TextureId>,
    /// Node count the renderer's buffers were made for.
    pub(crate) nodes_for: Option<usize>,
}

/// What the viewport shows and how.
pub struct ViewState {
    /// Camera.
    pub camera: OrbitCamera,
    /// Wireframe overlay.
    pub wireframe: bool,
    /// Clipping plane: on, axis, position as a fraction of the bounds.
    pub clip: (bool, usize, f32),
    /// Colouring.
    pub colour_mode: ColourMode,
    /// Boundary faces of the shown tetrahedra.
    pub(crate) faces: Vec<Face>,
    /// Their corner normals (smooth shading, picking).
    pub(crate) normals: Vec<[[f32; 3]; 3]>,
    /// Draw the scan as a translucent overlay.
    pub scan_overlay: bool,
    /// Draw the scan's outline on the clipping plane.
    pub scan_outline: bool,
    /// Width / height of the viewport last drawn (framing fits the model to it).
    pub(crate) aspect: f32,
    /// Where the viewport was last drawn, screen points.
    pub(crate) rect: Option<Rect>,
    /// Smooth shading (vertex normals); off: flat faces.
    pub smooth: bool,
    /// Draw the mesh's bounding box (with its size) and a scale bar.
    pub bounds_and_scale: bool,
    /// The surface point under the pointer, for the pointer, camera and scene it was picked at.
    pub(crate) hover_hit: Option<(Pos2, OrbitCamera, u64, Option<geometry::Hit>)>,
    /// Which tetrahedra are shown (not clipped, not removed).
    pub(crate) shown: Vec<bool>,
    /// The faces, colours or lines must be rebuilt.
    pub(crate) geometry_dirty: bool,
    /// The pointer over the viewport (relative to its corner).
    pub(crate) hover: Option<Pos2>,
    /// The GPU side (none until the first geometry upload, or without a GPU).
    pub(crate) target: Option<ViewTarget>,
    /// What the last viewport image showed; an unchanged view is not rendered again.
    drawn: Option<(OrbitCamera, [u32; 2], u64)>,
    /// Bumped whenever what the viewport shows changes (geometry, positions, colours).
    scene_version: u64,
    /// The preview step the instrument lines were last built for.
    lines_for_step: u64,
}

impl Default for ViewState {
    fn default() -> Self {
        Self {
            camera: OrbitCamera::default(),
            wireframe: false,
            clip: (false, 0, 0.5),
            colour_mode: ColourMode::Region,
            faces: Vec::new(),
            normals: Vec::new(),
            scan_overlay: false,
            scan_outline: true,
            aspect: 1.5,
            rect: None,
            smooth: true,
            bounds_and_scale: true,
            hover_hit: None,
            shown: Vec::new(),
            geometry_dirty: true,
            hover: None,
            target: None,
            drawn: None,
            scene_version: 0,
            lines_for_step: 0,
        }
    }
}

/// The display colour of material `i`: its own, else one of a palette.
pub(crate) fn colour_of(i: usize, m: &MaterialSource) -> [f32; 4] {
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

/// The scale bar for `px_per_unit` points per file unit: the round length (1, 2 or 5 times a
/// power of ten) nearest below `target_px` points, and its length in points.
pub fn scale_bar(px_per_unit: f64, target_px: f64) -> (f64, f64) {
    let raw = target_px / px_per_unit.max(1e-300);
    let decade = 10f64.powf(raw.log10().floor());
    let length = [5.0, 2.0, 1.0].into_iter().map(|m| m * decade).find(|&l| l <= raw).unwrap_or(decade);
    (length, length * px_per_unit)
}

/// A length as written on the scale bar (no trailing zeros).
fn fmt_length(l: f64) -> String {
    let s = format!("{l:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The 12 edges of a box whose 8 corners are numbered by bits (x 1, y 2, z 4), as
/// [`fissure::contact::Instrument::corners`] numbers a blade's.
const BOX_EDGES: [(usize, usize); 12] =
    [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)];

/// Faces meeting at more than this angle keep a sharp edge in the smooth shading.
const CREASE_DEG: f64 = 80.0;

/// Blue - green - red for `t` in 0..1.
fn colour_map(t: f32) -> [f32; 4] {
    let s = t.clamp(0.0, 1.0) * 4.0;
    let r = (s - 2.0).clamp(0.0, 1.0);
    let g = s.clamp(0.0, 1.0) - (s - 3.0).clamp(0.0, 1.0);
    let b = 1.0 - (s - 1.0).clamp(0.0, 1.0);
    [r, g, b, 1.0]
}

impl EditorApp {
    /// Node positions shown (rest plus the preview's displacements), flat, metres.
    pub(crate) fn positions(&self) -> Option<Vec<f64>> {
        let t = self.mesh.tagged.as_ref()?;
        let mut x: Vec<f64> = t.mesh.rest.iter().flatten().copied().collect();
        if let Some(d) = &self.preview.displacements
            && d.len() == x.len()
        {
            x.iter_mut().zip(d).for_each(|(x, d)| *x += f64::from(*d));
        }
        Some(x)
    }

    /// Bounds of the tagged mesh, metres.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let t = self.mesh.tagged.as_ref()?;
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

    /// Frames the mesh: the camera faces its largest extent, from the side away from its
    /// centroid, with the model filling the view.
    pub fn frame_all(&mut self) {
        if let Some((lo, hi)) = self.bounds() {
            let centroid = self.mesh.tagged.as_ref().map_or([0.0; 3], |t| {
                let n = t.mesh.num_nodes().max(1) as f64;
                [0, 1, 2].map(|k| t.mesh.rest.iter().map(|p| p[k]).sum::<f64>() / n)
            });
            self.view.camera.frame_facing(lo, hi, centroid, self.view.aspect);
            let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
            let brush = &mut self.tools.brush;
            if brush.radius_m <= 0.0 || brush.radius_m > size {
                *brush = Brush { radius_m: size / 12.0, depth_m: size / 12.0 };
            }
        }
    }

    /// The clipping plane in metres, when it is on.
    pub(crate) fn clip_plane(&self) -> Option<ClipPlane> {
        let (on, axis, f) = self.view.clip;
        let (lo, hi) = self.bounds()?;
        on.then(|| {
            let mut normal = [0.0; 3];
            normal[axis] = 1.0;
            ClipPlane { normal, offset: lo[axis] + f64::from(f) * (hi[axis] - lo[axis]) }
        })
    }

    fn rebuild_geometry(&mut self) {
        self.view.geometry_dirty = false;
        let Some(t) = &self.mesh.tagged else {
            self.view.faces.clear();
            self.view.shown.clear();
            return;
        };
        let active = self.preview.active.clone().unwrap_or_default();
        self.view.shown = geometry::shown_tets(&t.mesh, &active, self.clip_plane());
        self.view.faces = geometry::boundary_faces(&t.mesh.tets, &self.view.shown);
        let x = self.positions().unwrap_or_default();
        self.view.normals = geometry::corner_normals(&x, &self.view.faces, CREASE_DEG);
        self.view.hover_hit = None;
        if self.view.colour_mode == ColourMode::ScanDistance {
            self.scan_distances();
        }
    }

    fn face_colour(&self, f: &Face) -> [f32; 4] {
        let Some(t) = &self.mesh.tagged else { return [0.7; 4] };
        if self.tools.stroke.binary_search(&f.tet).is_ok() && self.tools.tool == Tool::PaintRegion {
            return [1.0, 0.95, 0.3, 1.0];
        }
        if self.view.colour_mode == ColourMode::Stress
            && let Some(s) = &self.preview.stress
        {
            return colour_map(s.get(f.tet as usize).copied().unwrap_or(0.0));
        }
        let r = t.mesh.region[f.tet as usize] as usize;
        self.doc.source.materials.get(r).map_or([0.7; 4], |m| colour_of(r, m))
    }

    /// Triangles of the shown faces, coloured (by node in the distance map), with their
    /// smooth-shading normals.
    pub fn triangles(&self) -> Vec<Vertex> {
        let mut tri = Vec::with_capacity(self.view.faces.len() * 3);
        let distance = (self.view.colour_mode == ColourMode::ScanDistance)
            .then_some(self.mesh.scan_distances.as_ref())
            .flatten()
            .filter(|d| self.mesh.tagged.as_ref().is_some_and(|t| t.mesh.num_nodes() == d.nodes));
        for (i, f) in self.view.faces.iter().enumerate() {
            let c = self.face_colour(f);
            let normals = self.view.normals.get(i).copied().filter(|_| self.view.smooth).unwrap_or_default();
            for (k, &n) in f.nodes.iter().enumerate() {
                let c = match distance {
                    // A node off the boundary (a clipped face's inside) is drawn grey.
                    Some(d) => d
                        .per_node_m
                        .get(n as usize)
                        .filter(|v| v.is_finite())
                        .map_or([0.6, 0.6, 0.6, 1.0], |&v| colour_map(v / (d.max_m as f32).max(1e-12))),
                    None => c,
                };
                tri.push(Vertex::at_node_shaded(n, c, normals[k]));
            }
        }
        tri
    }

    /// Lines: wireframe, fixed-node crosses, instruments and their force arrows.
    pub fn lines(&self) -> Vec<Vertex> {
        let mut lines = Vec::new();
        if self.view.wireframe {
            let c = [0.1, 0.1, 0.1, 1.0];
            for f in &self.view.faces {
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
                lines.push(Vertex { node: n, offset: o, colour: c, normal: [0.0; 3] });
                o[k] = -arm;
                lines.push(Vertex { node: n, offset: o, colour: c, normal: [0.0; 3] });
            }
        };
        // Only those of drawn tetrahedra (a clipped half hides its crosses too).
        let tagged = self.mesh.tagged.as_ref();
        let mut drawn = vec![false; tagged.map_or(0, |t| t.mesh.num_nodes())];
        if let Some(t) = tagged {
            for (nodes, _) in t.mesh.tets.iter().zip(&self.view.shown).filter(|(_, s)| **s) {
                nodes.iter().for_each(|&n| drawn[n as usize] = true);
            }
        }
        let fixed = self.fixed_nodes();
        for &n in fixed.iter().filter(|&&n| drawn.get(n as usize).copied().unwrap_or(false)).take(50_000) {
            cross(n, [0.2, 0.4, 1.0, 1.0]);
        }
        if self.tools.tool == Tool::PaintFixed {
            for &n in &self.tools.stroke {
                cross(n, [1.0, 0.95, 0.3, 1.0]);
            }
        }
        lines.extend(self.instrument_lines());
        if self.view.bounds_and_scale
            && let Some((lo, hi)) = self.bounds()
        {
            let c: Vec<[f64; 3]> =
                (0..8).map(|i| [0, 1, 2].map(|k| if i & (1 << k) == 0 { lo[k] } else { hi[k] })).collect();
            for (a, b) in BOX_EDGES {
                lines.push(Vertex::at(c[a], [0.35, 0.38, 0.42, 1.0]));
                lines.push(Vertex::at(c[b], [0.35, 0.38, 0.42, 1.0]));
            }
        }
        if self.view.scan_outline {
            lines.extend(self.scan_outline());
        }
        lines
    }

    fn instrument_lines(&self) -> Vec<Vertex> {
        let mut lines = Vec::new();
        let preview = &self.preview;
        let t_s = self.timeline_time();
        // Each keyframe's pose as a ghost blade, and the path between them.
        for (i, (inst, src)) in self.instruments_si().into_iter().zip(&self.doc.source.instruments).enumerate() {
            let times = super::authoring::key_times(src);
            let selected = self.tools.selected_instrument == Some(i);
            let ghost = if selected { [0.55, 0.5, 0.3, 1.0] } else { [0.4, 0.42, 0.5, 1.0] };
            let mut path: Vec<[f64; 3]> = Vec::new();
            for &t in &times {
                let c = inst.corners(t);
                for (a, b) in BOX_EDGES {
                    lines.push(Vertex::at(c[a], ghost));
                    lines.push(Vertex::at(c[b], ghost));
                }
                path.push([0, 1, 2].map(|k| (0..8).map(|j| c[j][k]).sum::<f64>() / 8.0));
            }
            for w in path.windows(2) {
                lines.push(Vertex::at(w[0], [0.3, 0.85, 0.9, 1.0]));
                lines.push(Vertex::at(w[1], [0.3, 0.85, 0.9, 1.0]));
            }
        }
        let poses = preview.last_step.as_ref().map(|s| s.instrument_poses.clone()).unwrap_or_default();
        for (i, mut inst) in self.instruments_si().into_iter().enumerate() {
            if let Some(p) = poses.get(i).copied().or(if preview.live == Some(i) { preview.live_pose } else { None }) {
                inst.motion = fissure::contact::InstrumentMotion::Live(p);
            }
            let c = inst.corners(t_s);
            let colour = if preview.live == Some(i) {
                [1.0, 0.5, 0.1, 1.0]
            } else if self.tools.selected_instrument == Some(i) {
                [1.0, 0.85, 0.3, 1.0]
            } else {
                [0.9, 0.9, 0.95, 1.0]
            };
            for (a, b) in BOX_EDGES {
                lines.push(Vertex::at(c[a], colour));
                lines.push(Vertex::at(c[b], colour));
            }
            // The reaction force (what the haptic device renders) as an arrow from the blade: the
            // haptic loop's newest force for the driven instrument, the step's for the others.
            let haptic = if preview.live == Some(i) { preview.haptic_force_n.as_ref() } else { None };
            if let Some(f) = haptic.or_else(|| preview.last_step.as_ref().and_then(|s| s.instrument_force_n.get(i))) {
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

    /// The viewport: takes the mouse, rebuilds what changed, renders when the view changed and
    /// shows the image (and the brush outline).
    pub(crate) fn viewport_ui(&mut self, ui: &mut egui::Ui) {
        let avail = ui.available_size();
        let (rect, response) = ui.allocate_exact_size(avail, Sense::click_and_drag());
        let ppp = ui.ctx().pixels_per_point();
        self.view.aspect = rect.width() / rect.height().max(1.0);
        self.view.rect = Some(rect);
        let size_px = [(rect.width() * ppp).round().max(1.0) as u32, (rect.height() * ppp).round().max(1.0) as u32];
        self.handle_viewport_input(ui, &response, rect);
        if self.view.geometry_dirty {
            self.rebuild_geometry();
            self.upload_geometry();
            self.view.scene_version += 1;
        } else if self.preview.run.is_some() && self.preview.steps_seen != self.view.lines_for_step {
            self.view.lines_for_step = self.preview.steps_seen;
            self.view.scene_version += 1;
            // Instruments and arrows move every step; the triangles stay.
            let lines = self.lines();
            if let (Some(v), Some(g)) = (&mut self.view.target, &self.gpu) {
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
        let view = &mut self.view;
        let Some(v) = &mut view.target else { return };
        // Only a changed view is uploaded and drawn again (camera, geometry, a new step).
        let key = (view.camera, size_px, view.scene_version);
        let recreated = if view.drawn != Some(key) || v.texture.is_none() {
            view.drawn = Some(key);
            let preview = &self.preview;
            if let Some(d) = &preview.displacements {
                v.renderer.write_displacements(&g.queue, d);
            }
            let colour_disp = (view.colour_mode == ColourMode::Displacement).then(|| {
                preview.displacements.as_ref().filter(|_| preview.last_step.is_some()).map_or(1e-3, |d| {
                    d.chunks(3).map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()).fold(1e-6, f32::max)
                })
            });
            let vp = view.camera.view_proj(rect.width() / rect.height().max(1.0));
            // A head light: from behind the viewer's right shoulder.
            let (r, u, f) = view.camera.basis();
            let light = [0, 1, 2].map(|k| (-f[k] + 0.45 * u[k] + 0.3 * r[k]) as f32);
            v.renderer.render(&g.device, &g.queue, size_px, vp, light, 1.0, colour_disp)
        } else {
            false
        };
        if let Some(colour) = v.renderer.colour_view() {
            let mut r = g.renderer.write();
            match v.texture {
                None => {
                    v.texture = Some(r.register_native_texture(&g.device, colour, eframe::wgpu::FilterMode::Linear))
                }
                Some(id) if recreated => {
                    r.update_egui_texture_from_wgpu_texture(&g.device, colour, eframe::wgpu::FilterMode::Linear, id)
                }
                Some(_) => {}
            }
        }
        if let Some(id) = v.texture {
            ui.painter().image(id, rect, Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
        }
        // Brush outline.
        if matches!(self.tools.tool, Tool::PaintRegion | Tool::PaintFixed)
            && let Some(h) = view.hover
        {
            let camera = &view.camera;
            let px_per_m = rect.height() as f64 / (2.0 * camera.distance * (camera.fov_y / 2.0).tan());
            ui.painter().circle_stroke(
                rect.min + h.to_vec2(),
                (self.tools.brush.radius_m * px_per_m) as f32,
                egui::Stroke::new(1.5, Color32::YELLOW),
            );
        }
        let painter = ui.painter_at(rect);
        if self.view.bounds_and_scale {
            self.scale_bar_ui(&painter, rect);
        }
        self.ruler_ui(&painter, rect);
        self.ball_ui(&painter, rect);
        self.lasso_ui(&painter, rect);
        if self.tools.tool == Tool::Place {
            self.gizmo_ui(&painter, rect);
        }
    }

    fn upload_geometry(&mut self) {
        let Some(g) = self.gpu.clone() else { return };
        if self.view.target.is_none() {
            self.view.target =
                Some(ViewTarget { renderer: ViewRenderer::new(&g.device), texture: None, nodes_for: None });
        }
        let tagged = self.mesh.tagged.as_ref();
        let n = tagged.map(|t| t.mesh.num_nodes());
        let (tri, lines) = (self.triangles(), self.lines());
        let overlay = if self.view.scan_overlay { self.scan_overlay() } else { Vec::new() };
        let shared = self.preview.run.as_ref().and_then(|p| p.gpu_displacements.clone());
        let Some(v) = &mut self.view.target else { return };
        if v.nodes_for != n {
            let rest: Vec<f64> = tagged.map(|t| t.mesh.rest.iter().flatten().copied().collect()).unwrap_or_default();
            v.renderer.set_nodes(&g.device, &rest);
            if let Some(b) = shared {
                v.renderer.set_displacement_source(&g.device, Displacements::Shared(b));
            }
            v.nodes_for = n;
        }
        v.renderer.set_geometry(&g.device, &g.queue, &tri, &lines);
        v.renderer.set_overlay(&g.device, &g.queue, &overlay);
    }

    /// The surface point under the pointer (picked again only when the pointer, the camera or
    /// the scene changed).
    pub fn hover_point(&mut self, size: egui::Vec2) -> Option<geometry::Hit> {
        let h = self.view.hover?;
        let key = (h, self.view.camera, self.view.scene_version);
        if let Some((p, c, v, hit)) = self.view.hover_hit
            && (p, c, v) == key
        {
            return hit;
        }
        let hit = self.pick_at(h, size);
        self.view.hover_hit = Some((key.0, key.1, key.2, hit));
        hit
    }

    /// The scale bar (a round length in the file's unit at the depth of the orbit target) and
    /// the bounding box's size, in the viewport's lower left corner.
    fn scale_bar_ui(&self, painter: &egui::Painter, rect: Rect) {
        let Some((lo, hi)) = self.bounds() else { return };
        let u = self.doc.source.units.scale();
        let cam = &self.view.camera;
        let px_per_m = f64::from(rect.height()) / (2.0 * cam.distance * (cam.fov_y / 2.0).tan());
        let (length, px) = scale_bar(px_per_m * u, 120.0);
        let unit = self.unit_name();
        let c = Color32::from_gray(210);
        let a = rect.left_bottom() + egui::vec2(14.0, -16.0);
        let b = a + egui::vec2(px as f32, 0.0);
        painter.line_segment([a, b], egui::Stroke::new(2.0, c));
        for p in [a, b] {
            painter.line_segment([p - egui::vec2(0.0, 4.0), p + egui::vec2(0.0, 4.0)], egui::Stroke::new(2.0, c));
        }
        let size = [0, 1, 2].map(|k| (hi[k] - lo[k]) / u);
        painter.text(
            a + egui::vec2(0.0, -8.0),
            egui::Align2::LEFT_BOTTOM,
            format!(
                "{} {unit} (at the orbit centre); box {:.1} x {:.1} x {:.1} {unit}",
                fmt_length(length),
                size[0],
                size[1],
                size[2]
            ),
            egui::FontId::proportional(13.0),
            c,
        );
    }

    /// Where the viewport was last drawn (screen points), once it has been.
    pub fn viewport_rect(&self) -> Option<Rect> {
        self.view.rect
    }

    /// The viewport image as RGBA8 (tests, snapshots): width, height, pixels.
    pub fn viewport_pixels(&self) -> Option<(u32, u32, Vec<u8>)> {
        let g = self.gpu.as_ref()?;
        self.view.target.as_ref()?.renderer.read_pixels(&g.device, &g.queue)
    }

    fn handle_viewport_input(&mut self, ui: &egui::Ui, response: &egui::Response, rect: Rect) {
        self.view.hover = response.hover_pos().map(|p| (p - rect.min).to_pos2());
        let shift = ui.input(|i| i.modifiers.shift);
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if response.hovered() && scroll != 0.0 {
            self.view.camera.zoom(scroll / 50.0);
        }
        let delta = response.drag_delta();
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (response.dragged_by(egui::PointerButton::Primary) && shift)
        {
            self.view.camera.pan(delta.x, delta.y, rect.height());
            return;
        }
        let primary = response.dragged_by(egui::PointerButton::Primary) || response.clicked();
        if response.hovered() {
            self.hover_point(rect.size());
        }
        if self.authoring_input(response, rect) {
            return;
        }
        match self.tools.tool {
            Tool::Orbit | Tool::Place | Tool::Ruler | Tool::Fill | Tool::BallCentre => {
                if response.dragged_by(egui::PointerButton::Primary) {
                    self.view.camera.orbit(delta.x, delta.y);
                }
            }
            Tool::PaintRegion | Tool::PaintFixed => {
                if primary && let Some(h) = self.view.hover {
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
            Tool::Lasso => {}
        }
    }
}
