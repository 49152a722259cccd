//! Authoring on the anatomy: what the pointer is over, placing a spatula on the surface by its
//! normal, the selected instrument's keyframe at the timeline time ("here, now"), the gizmo that
//! moves and turns it, how deep each keyframe puts a blade into the tissue, the ruler, the lasso
//! and the connected-piece fill.

use eframe::egui::{self, Color32, Pos2, Rect, Stroke};
use fissure::scenario::{self, InstrumentSource, KeyframeSource, MotionSource, PoseSource};

use crate::geometry::{self, Hit, cross, dot, normalize, sub};

use super::EditorApp;
use super::tools::{GizmoDrag, Handle, LassoTarget, Tool, WidthAlong};

/// Gap left between a placed blade's tip and the surface, as a share of its length: contact
/// captures the surface nodes inside the blade, so the placed pose does not start in the tissue.
const TIP_GAP: f64 = 0.02;

/// Gizmo handles are grabbed within this many points of the pointer.
const HANDLE_GRAB_PT: f32 = 9.0;

/// A keyframe's time and how deep its blade lies in the tissue (none: not inside), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyDepth {
    /// Keyframe time, seconds (0 for a start pose).
    pub time_s: f64,
    /// The deepest point of the blade below the tissue's surface, metres.
    pub depth_m: Option<f64>,
}

/// The blade axes of a pose: length, width (thickness x length) and thickness, unit vectors.
pub fn pose_axes(p: &PoseSource) -> [[f64; 3]; 3] {
    let l = normalize(p.length_axis);
    let t = normalize(p.thickness_axis);
    [l, cross(t, l), t]
}

/// The pose (file units) of a blade whose tip touches the surface at `point` (file units) with
/// outward unit `normal`: its length along the normal, its width along `width_hint` projected
/// onto the tangent plane (another axis when the hint is along the normal).
pub fn pose_on_surface(point: [f64; 3], normal: [f64; 3], width_hint: [f64; 3], length: f64) -> PoseSource {
    let n = normalize(normal);
    let project = |h: [f64; 3]| {
        let d = dot(h, n);
        sub(h, n.map(|x| x * d))
    };
    let mut w = project(width_hint);
    if dot(w, w) < 1e-6 * dot(width_hint, width_hint).max(1e-300) {
        // The axis least aligned with the normal.
        let k = (0..3).min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(0);
        let mut e = [0.0; 3];
        e[k] = 1.0;
        w = project(e);
    }
    let w = normalize(w);
    let reach = 0.5 * length * (1.0 + 2.0 * TIP_GAP);
    PoseSource {
        position: [0, 1, 2].map(|k| point[k] + reach * n[k]),
        length_axis: n,
        // Width = thickness x length, so thickness = length x width.
        thickness_axis: cross(n, w),
    }
}

/// `v` turned by `angle` radians about the unit `axis` (Rodrigues).
fn rotate(v: [f64; 3], axis: [f64; 3], angle: f64) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    let kxv = cross(axis, v);
    let kdv = dot(axis, v);
    [0, 1, 2].map(|i| v[i] * c + kxv[i] * s + axis[i] * kdv * (1.0 - c))
}

/// The pose of `inst` at `t_s` in the file's units (`u` metres per unit), as the simulation
/// interpolates it.
pub fn pose_at(src: &scenario::ScenarioSource, inst: &InstrumentSource, t_s: f64) -> PoseSource {
    let u = src.units.scale();
    let p = scenario::instrument(src, inst).motion.pose(t_s);
    let [w, x, y, z] = p.orientation;
    // Rotates by the unit quaternion: v + 2w (q x v) + 2 q x (q x v).
    let q = [x, y, z];
    let turn = |v: [f64; 3]| {
        let a = cross(q, v);
        let b = cross(q, a);
        [0, 1, 2].map(|k| v[k] + 2.0 * (w * a[k] + b[k]))
    };
    PoseSource {
        position: p.position_m.map(|c| c / u),
        length_axis: turn([1.0, 0.0, 0.0]),
        thickness_axis: turn([0.0, 0.0, 1.0]),
    }
}

/// Sets `inst`'s pose at `t_s`: the keyframe at that time (within a millisecond) moves, or a new
/// one is inserted in order; a velocity or pivot motion's start pose moves.
pub fn set_pose_at(inst: &mut InstrumentSource, t_s: f64, pose: PoseSource) {
    match &mut inst.motion {
        MotionSource::Keyframes(keys) => match keys.iter_mut().find(|k| (k.time_s - t_s).abs() < 1e-3) {
            Some(k) => k.pose = pose,
            None => {
                keys.push(KeyframeSource { time_s: t_s, pose });
                keys.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
            }
        },
        MotionSource::Velocity { start, .. } | MotionSource::Pivot { start, .. } => *start = pose,
    }
}

/// Times of the poses a motion is given by: its keyframes', or 0 for a start pose.
pub fn key_times(inst: &InstrumentSource) -> Vec<f64> {
    match &inst.motion {
        MotionSource::Keyframes(keys) => keys.iter().map(|k| k.time_s).collect(),
        _ => vec![0.0],
    }
}

/// The gizmo as drawn: the blade centre and axes in the world and on screen.
pub(crate) struct GizmoFrame {
    axes: [[f64; 3]; 3],
    centre_px: Pos2,
    /// Ends of the translate arms, then the rotate handles (about each axis), on screen.
    ends_px: [Pos2; 3],
    rot_px: [Pos2; 3],
}

/// Axis colours: length red, width green, thickness blue.
const AXIS_COLOURS: [Color32; 3] =
    [Color32::from_rgb(235, 80, 70), Color32::from_rgb(90, 200, 90), Color32::from_rgb(90, 140, 245)];

impl EditorApp {
    /// The surface under viewport pixel `at` (a `size` view): the point and its smooth normal.
    pub fn pick_at(&self, at: Pos2, size: egui::Vec2) -> Option<Hit> {
        let x = self.positions()?;
        let (o, d) = self.view.camera.ray(at.x, at.y, size.x, size.y);
        geometry::pick_hit(&x, &self.view.faces, Some(&self.view.normals), o, d)
    }

    /// Where the timeline stands: the preview's time while it runs, else the scrubbed time.
    pub fn timeline_time(&self) -> f64 {
        match (&self.preview.run, &self.preview.last_step) {
            (Some(_), Some(s)) => s.time_s,
            _ => self.tools.timeline_s,
        }
    }

    /// The width direction a placed blade follows, before projection onto the tangent plane.
    fn width_hint(&self) -> [f64; 3] {
        match self.tools.width_along {
            WidthAlong::View => self.view.camera.basis().0,
            WidthAlong::Axis(k) => {
                let mut e = [0.0; 3];
                e[k.min(2)] = 1.0;
                e
            }
        }
    }

    /// The place tool's click on `hit`: with an instrument selected, its pose at the timeline
    /// time moves there; else a new spatula is added touching the surface there, pressing in
    /// along the normal by its second keyframe, and becomes the selected one.
    pub fn place_at(&mut self, hit: Hit) {
        let u = self.doc.source.units.scale();
        let point = hit.point.map(|c| c / u);
        let hint = self.width_hint();
        let t_s = self.tools.timeline_s;
        match self.tools.selected_instrument.filter(|&i| i < self.doc.source.instruments.len()) {
            Some(i) => {
                let length = self.doc.source.instruments[i].length;
                let pose = pose_on_surface(point, hit.normal, hint, length);
                self.commit(|s| set_pose_at(&mut s.instruments[i], t_s, pose));
                let name = self.doc.source.instruments[i].name.clone();
                self.message(format!("'{name}' at {t_s:.2} s placed on the surface"));
            }
            None => {
                let (length, width, thickness) = self.spatula_size();
                let start = pose_on_surface(point, hit.normal, hint, length);
                let press = self.tools.press.unwrap_or(length / 3.0);
                let n = normalize(hit.normal);
                let pressed = PoseSource { position: [0, 1, 2].map(|k| start.position[k] - press * n[k]), ..start };
                let name = format!("spatula-{}", self.doc.source.instruments.len() + 1);
                self.commit(|s| {
                    s.instruments.push(InstrumentSource {
                        name: name.clone(),
                        length,
                        width,
                        thickness,
                        motion: MotionSource::Keyframes(vec![
                            KeyframeSource { time_s: 0.0, pose: start },
                            KeyframeSource { time_s: 1.0, pose: pressed },
                        ]),
                        friction: Default::default(),
                    })
                });
                self.tools.selected_instrument = Some(self.doc.source.instruments.len() - 1);
                self.message(format!("placed '{name}' on the surface, pressing in {press:.3} by 1 s"));
            }
        }
    }

    /// The gizmo of the selected instrument at the timeline time, projected into `rect`.
    pub(crate) fn gizmo_frame(&self, rect: Rect) -> Option<GizmoFrame> {
        let i = self.tools.selected_instrument?;
        let inst = self.doc.source.instruments.get(i)?;
        let u = self.doc.source.units.scale();
        // The pose the gizmo edits: the one at the timeline's own time.
        let pose = pose_at(&self.doc.source, inst, self.tools.timeline_s);
        let axes = pose_axes(&pose);
        let centre = pose.position.map(|c| c * u);
        let reach = 0.75 * inst.length.max(inst.width) * u;
        let cam = &self.view.camera;
        let px = |p: [f64; 3]| cam.project(p, rect.width(), rect.height()).map(|[x, y]| rect.min + egui::vec2(x, y));
        let at = |d: [f64; 3], r: f64| [0, 1, 2].map(|k| centre[k] + r * d[k]);
        let centre_px = px(centre)?;
        let ends_px = [px(at(axes[0], reach))?, px(at(axes[1], reach))?, px(at(axes[2], reach))?];
        let rot = |a: usize| {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            px(at(normalize([0, 1, 2].map(|k| axes[b][k] + axes[c][k])), 0.55 * reach))
        };
        Some(GizmoFrame { axes, centre_px, ends_px, rot_px: [rot(0)?, rot(1)?, rot(2)?] })
    }

    /// The gizmo's handles on screen (the viewport as last drawn): each translate arm's end and
    /// each rotate handle.
    pub fn gizmo_handles(&self) -> Vec<(Handle, Pos2)> {
        let Some(g) = self.view.rect.and_then(|r| self.gizmo_frame(r)) else { return Vec::new() };
        (0..3).flat_map(|a| [(Handle::Translate(a), g.ends_px[a]), (Handle::Rotate(a), g.rot_px[a])]).collect()
    }

    /// The gizmo handle within reach of `pointer`, if any.
    fn gizmo_handle_at(&self, rect: Rect, pointer: Pos2) -> Option<Handle> {
        let g = self.gizmo_frame(rect)?;
        let mut best: Option<(f32, Handle)> = None;
        for a in 0..3 {
            for (p, h) in [(g.ends_px[a], Handle::Translate(a)), (g.rot_px[a], Handle::Rotate(a))] {
                let d = p.distance(pointer);
                if d <= HANDLE_GRAB_PT && best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, h));
                }
            }
        }
        best.map(|(_, h)| h)
    }

    /// A primary press at `pointer`: grabs a gizmo handle when one is there. Returns whether it
    /// did (the click is the gizmo's, not a placement).
    pub(crate) fn gizmo_press(&mut self, rect: Rect, pointer: Pos2) -> bool {
        let Some(handle) = self.gizmo_handle_at(rect, pointer) else { return false };
        let Some(i) = self.tools.selected_instrument else { return false };
        let Some(inst) = self.doc.source.instruments.get(i) else { return false };
        let start = pose_at(&self.doc.source, inst, self.tools.timeline_s);
        self.tools.gizmo =
            Some(GizmoDrag { handle, start, before: self.doc.source.clone(), from: [pointer.x, pointer.y] });
        true
    }

    /// The gizmo drag moved the pointer to `pointer`: the selected instrument's keyframe at the
    /// timeline time is the start pose moved along, or turned about, the handle's axis.
    pub(crate) fn gizmo_drag(&mut self, rect: Rect, pointer: Pos2) {
        let Some(drag) = self.tools.gizmo.clone() else { return };
        let Some(i) = self.tools.selected_instrument else { return };
        let Some(g) = self.gizmo_frame(rect) else { return };
        let Some(inst) = self.doc.source.instruments.get(i) else { return };
        let reach = 0.75 * inst.length.max(inst.width);
        let axes = pose_axes(&drag.start);
        let from = Pos2::new(drag.from[0], drag.from[1]);
        let pose = match drag.handle {
            Handle::Translate(a) => {
                // The arm's screen direction is `reach` file units along the axis.
                let s = g.ends_px[a] - g.centre_px;
                let along = (pointer - from).dot(s) / s.length_sq().max(1e-6);
                let d = f64::from(along) * reach;
                PoseSource { position: [0, 1, 2].map(|k| drag.start.position[k] + d * axes[a][k]), ..drag.start }
            }
            Handle::Rotate(a) => {
                let (v0, v1) = (from - g.centre_px, pointer - g.centre_px);
                // Screen y points down: a visually counter-clockwise turn has a negative atan2
                // change, and is a positive turn about an axis pointing at the viewer.
                let swept = f64::from(v1.y.atan2(v1.x) - v0.y.atan2(v0.x));
                let swept = (swept + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                let facing = dot(g.axes[a], self.view.camera.basis().2) < 0.0;
                let angle = if facing { -swept } else { swept };
                PoseSource {
                    position: drag.start.position,
                    length_axis: rotate(axes[0], axes[a], angle),
                    thickness_axis: rotate(axes[2], axes[a], angle),
                }
            }
        };
        let t_s = self.tools.timeline_s;
        self.doc.source = drag.before.clone();
        set_pose_at(&mut self.doc.source.instruments[i], t_s, pose);
        self.view.geometry_dirty = true;
    }

    /// The gizmo drag ended: one undo step.
    pub(crate) fn gizmo_release(&mut self) {
        if let Some(drag) = self.tools.gizmo.take() {
            let now = std::mem::replace(&mut self.doc.source, drag.before.clone());
            self.commit(|s| *s = now);
        }
    }

    /// Draws the gizmo of the selected instrument.
    pub(crate) fn gizmo_ui(&self, painter: &egui::Painter, rect: Rect) {
        let Some(g) = self.gizmo_frame(rect) else { return };
        let active = self.tools.gizmo.as_ref().map(|d| d.handle);
        for a in 0..3 {
            let c = AXIS_COLOURS[a];
            let width = if active == Some(Handle::Translate(a)) { 3.5 } else { 2.0 };
            painter.line_segment([g.centre_px, g.ends_px[a]], Stroke::new(width, c));
            painter.circle_filled(g.ends_px[a], 6.0, c);
            let r = if active == Some(Handle::Rotate(a)) { 7.0 } else { 5.0 };
            painter.rect_stroke(
                Rect::from_center_size(g.rot_px[a], egui::vec2(2.0 * r, 2.0 * r)),
                2.0,
                Stroke::new(2.0, c),
                egui::StrokeKind::Middle,
            );
        }
    }

    /// How deep each keyframe of each instrument puts its blade into the tissue (at rest):
    /// the deepest of points spread over the blade (5 along, 3 across, both faces) below the
    /// mesh boundary. Computed again only when the instruments or the mesh change.
    pub fn keyframe_depths(&mut self) -> Vec<Vec<KeyDepth>> {
        // The mesh by its grid's identity (a re-mesh to the same size is another mesh).
        let key =
            (self.doc.source.instruments.clone(), self.mesh.grid.as_ref().map(|g| std::sync::Arc::as_ptr(g) as usize));
        if let Some((k, d)) = &self.tools.depths
            && *k == key
        {
            return d.clone();
        }
        let depths = self.compute_depths();
        self.tools.depths = Some((key, depths.clone()));
        depths
    }

    fn compute_depths(&self) -> Vec<Vec<KeyDepth>> {
        let src = &self.doc.source;
        let mut out: Vec<Vec<KeyDepth>> = src
            .instruments
            .iter()
            .map(|i| key_times(i).into_iter().map(|time_s| KeyDepth { time_s, depth_m: None }).collect())
            .collect();
        let Some(t) = &self.mesh.tagged else { return out };
        let x: Vec<f64> = t.mesh.rest.iter().flatten().copied().collect();
        let faces = fissure::mesh::boundary_faces(&t.mesh.tets, |_| true);
        // Sample points of every keyframe's blade, and which are inside the tissue.
        let mut samples: Vec<(usize, usize, [f64; 3])> = Vec::new();
        for (i, inst) in src.instruments.iter().enumerate() {
            let si = scenario::instrument(src, inst);
            for (k, &time) in key_times(inst).iter().enumerate() {
                let c = si.corners(time);
                for a in 0..5 {
                    for b in 0..3 {
                        for z in 0..2 {
                            let f = [a as f64 / 4.0, b as f64 / 2.0, z as f64];
                            let w = |j: usize| {
                                let pick = |bit: usize, s: f64| if j & bit == 0 { 1.0 - s } else { s };
                                pick(1, f[0]) * pick(2, f[1]) * pick(4, f[2])
                            };
                            let p = [0, 1, 2].map(|d| (0..8).map(|j| w(j) * c[j][d]).sum::<f64>());
                            samples.push((i, k, p));
                        }
                    }
                }
            }
        }
        let inside: Vec<bool> =
            samples.iter().map(|s| geometry::inside_tets(&x, &t.mesh.tets, |_| true, s.2)).collect();
        let points: Vec<[f64; 3]> = samples.iter().zip(&inside).filter(|(_, i)| **i).map(|(s, _)| s.2).collect();
        let boundary = fissure_preprocess::Surface {
            vertices: t.mesh.rest.clone(),
            triangles: faces.iter().map(|f| f.nodes).collect(),
        };
        let dist = if points.is_empty() { Vec::new() } else { boundary.distances(&points) };
        let mut d = dist.into_iter();
        for (s, _) in samples.iter().zip(&inside).filter(|(_, i)| **i) {
            let depth = d.next().unwrap_or(0.0);
            let e = &mut out[s.0][s.1].depth_m;
            *e = Some(e.map_or(depth, |v: f64| v.max(depth)));
        }
        out
    }

    /// The ruler's click on `hit`: the first or second point (a third starts again).
    pub fn ruler_click(&mut self, hit: Hit) {
        if self.tools.ruler.len() >= 2 {
            self.tools.ruler.clear();
        }
        self.tools.ruler.push(hit.point);
        if let Some(d) = self.ruler_distance() {
            let u = self.doc.source.units.scale();
            self.message(format!("distance {:.3} {}", d / u, self.unit_name()));
        }
    }

    /// The ruler's distance, metres, once it has two points.
    pub fn ruler_distance(&self) -> Option<f64> {
        match self.tools.ruler.as_slice() {
            [a, b] => Some(dot(sub(*a, *b), sub(*a, *b)).sqrt()),
            _ => None,
        }
    }

    /// The file's length unit, as written.
    pub(crate) fn unit_name(&self) -> String {
        format!("{:?}", self.doc.source.units).to_lowercase()
    }

    /// The finer-ball tool's click on `hit`: the mesh panel's ball is centred there and turned
    /// on, for the next re-mesh (a surface's or a label volume's; a scenario meshed otherwise
    /// has no graded lattice, and is told so).
    pub fn centre_ball_at(&mut self, hit: Hit) {
        if !matches!(self.doc.source.mesh, scenario::MeshSource::Surface { .. } | scenario::MeshSource::Labels { .. }) {
            self.message(
                "the finer ball grades a surface's or a label volume's re-mesh; this scenario's mesh is neither",
            );
            return;
        }
        let u = self.doc.source.units.scale();
        let d = &mut self.mesh.refine;
        d.centre = hit.point.map(|c| c / u);
        d.on = true;
        let [x, y, z] = d.centre;
        let r = d.radius;
        let unit = self.unit_name();
        self.message(format!("finer ball at ({x:.1}, {y:.1}, {z:.1}) {unit}, radius {r:.1} {unit}: re-mesh to apply"));
    }

    /// Draws the mesh panel's finer ball where it is on: its outline as seen (a circle of its
    /// radius at its centre's depth) and its centre.
    pub(crate) fn ball_ui(&self, painter: &egui::Painter, rect: Rect) {
        let d = &self.mesh.refine;
        let graded =
            matches!(self.doc.source.mesh, scenario::MeshSource::Surface { .. } | scenario::MeshSource::Labels { .. });
        if !d.on || !graded {
            return;
        }
        let (cam, u) = (&self.view.camera, self.doc.source.units.scale());
        let centre = d.centre.map(|c| c * u);
        let right = cam.basis().0;
        let edge: [f64; 3] = std::array::from_fn(|k| centre[k] + d.radius * u * right[k]);
        let at = |p| cam.project(p, rect.width(), rect.height()).map(|[x, y]| rect.min + egui::vec2(x, y));
        let (Some(c), Some(e)) = (at(centre), at(edge)) else { return };
        let colour = Color32::from_rgb(120, 220, 255);
        painter.circle_stroke(c, c.distance(e), Stroke::new(1.5, colour));
        painter.circle_filled(c, 3.0, colour);
    }

    /// Draws the ruler (points, line, distance).
    pub(crate) fn ruler_ui(&self, painter: &egui::Painter, rect: Rect) {
        let cam = &self.view.camera;
        let px: Vec<Pos2> = self
            .tools
            .ruler
            .iter()
            .filter_map(|&p| cam.project(p, rect.width(), rect.height()).map(|[x, y]| rect.min + egui::vec2(x, y)))
            .collect();
        let c = Color32::from_rgb(255, 220, 60);
        for p in &px {
            painter.circle_filled(*p, 4.0, c);
        }
        if let ([a, b], Some(d)) = (px.as_slice(), self.ruler_distance()) {
            painter.line_segment([*a, *b], Stroke::new(2.0, c));
            let u = self.doc.source.units.scale();
            painter.text(
                a.lerp(*b, 0.5) + egui::vec2(6.0, -6.0),
                egui::Align2::LEFT_BOTTOM,
                format!("{:.2} {}", d / u, self.unit_name()),
                egui::FontId::proportional(14.0),
                c,
            );
        }
    }

    /// What a finished lasso (viewport pixels, in a `size` view) selects: surface nodes facing
    /// the view (all nodes of the shown tetrahedra with `lasso_through`), or tetrahedra whose
    /// centroid falls inside, through the whole mesh.
    pub fn lasso_selection(&self, poly: &[[f32; 2]], size: egui::Vec2) -> Vec<u32> {
        let Some(x) = self.positions() else { return Vec::new() };
        let Some(t) = &self.mesh.tagged else { return Vec::new() };
        let cam = &self.view.camera;
        let inside = |p: [f64; 3]| cam.project(p, size.x, size.y).is_some_and(|q| geometry::inside_polygon(q, poly));
        let at = |n: u32| [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]];
        match self.tools.lasso_target {
            LassoTarget::RegionTets => (0..t.mesh.num_tets() as u32)
                .filter(|&i| self.view.shown[i as usize] && inside(geometry::centroid(&x, t.mesh.tets[i as usize])))
                .collect(),
            LassoTarget::FixedNodes => {
                let mut pick = vec![false; t.mesh.num_nodes()];
                if self.tools.lasso_through {
                    for (i, tet) in t.mesh.tets.iter().enumerate() {
                        if self.view.shown[i] {
                            tet.iter().for_each(|&n| pick[n as usize] = true);
                        }
                    }
                } else {
                    // A node faces the view when one of its shown faces does.
                    let eye = cam.eye();
                    for f in &self.view.faces {
                        let [a, b, c] = f.nodes.map(at);
                        if dot(cross(sub(b, a), sub(c, a)), sub(eye, a)) > 0.0 {
                            f.nodes.iter().for_each(|&n| pick[n as usize] = true);
                        }
                    }
                }
                (0..pick.len() as u32).filter(|&n| pick[n as usize] && inside(at(n))).collect()
            }
        }
    }

    /// Applies a finished lasso: its selection becomes fixed nodes or takes the selected
    /// material (one undo step).
    pub fn apply_lasso(&mut self, poly: &[[f32; 2]], size: egui::Vec2) {
        let picked = self.lasso_selection(poly, size);
        let target = self.tools.lasso_target;
        self.apply_selection(target, picked);
    }

    /// The fill tool's click on `hit`: the connected piece of the hit tetrahedron's region
    /// (through shared faces, among the shown tetrahedra) takes the selected material.
    pub fn fill_at(&mut self, hit: Hit) {
        let Some(t) = &self.mesh.tagged else { return };
        let Some(face) = self.view.faces.get(hit.face) else { return };
        let seed = face.tet;
        let region = t.mesh.region[seed as usize];
        let shown = &self.view.shown;
        let piece = geometry::connected_tets(&t.mesh.tets, seed, |i| shown[i] && t.mesh.region[i] == region);
        self.apply_selection(LassoTarget::RegionTets, piece);
    }

    /// The viewport's primary click or drag for the authoring tools. Returns whether it was
    /// taken.
    pub(crate) fn authoring_input(&mut self, response: &egui::Response, rect: Rect) -> bool {
        let pointer = response.interact_pointer_pos();
        let tool = self.tools.tool;
        if tool == Tool::Place {
            // The handle under where the press began (a drag starts a few points later).
            if response.drag_started_by(egui::PointerButton::Primary)
                && let Some(p) = response.ctx.input(|i| i.pointer.press_origin()).or(pointer)
                && self.gizmo_press(rect, p)
            {
                return true;
            }
            if self.tools.gizmo.is_some() {
                if let Some(p) = pointer {
                    self.gizmo_drag(rect, p);
                }
                if response.drag_stopped() {
                    self.gizmo_release();
                }
                return true;
            }
        }
        if tool == Tool::Lasso {
            if response.drag_started_by(egui::PointerButton::Primary) {
                self.tools.lasso.clear();
                if let Some(o) = response.ctx.input(|i| i.pointer.press_origin()) {
                    self.tools.lasso.push([o.x - rect.min.x, o.y - rect.min.y]);
                }
            }
            if let Some(p) = pointer.filter(|_| response.dragged_by(egui::PointerButton::Primary)) {
                let q = [p.x - rect.min.x, p.y - rect.min.y];
                if self.tools.lasso.last().is_none_or(|l| (l[0] - q[0]).hypot(l[1] - q[1]) > 2.0) {
                    self.tools.lasso.push(q);
                }
            }
            if response.drag_stopped() {
                let mut poly = std::mem::take(&mut self.tools.lasso);
                if self.tools.lasso_rect
                    && let (Some(a), Some(b)) = (poly.first().copied(), poly.last().copied())
                {
                    poly = vec![a, [b[0], a[1]], b, [a[0], b[1]]];
                }
                if poly.len() >= 3 {
                    self.apply_lasso(&poly, rect.size());
                }
            }
            return true;
        }
        // A drag with the click tools orbits.
        if !response.clicked() || !matches!(tool, Tool::Place | Tool::Ruler | Tool::Fill | Tool::BallCentre) {
            return false;
        }
        let Some(p) = pointer else { return true };
        let Some(hit) = self.pick_at((p - rect.min).to_pos2(), rect.size()) else { return true };
        match tool {
            Tool::Place => self.place_at(hit),
            Tool::Ruler => self.ruler_click(hit),
            Tool::Fill => self.fill_at(hit),
            Tool::BallCentre => self.centre_ball_at(hit),
            _ => return false,
        }
        true
    }

    /// Draws the lasso being dragged.
    pub(crate) fn lasso_ui(&self, painter: &egui::Painter, rect: Rect) {
        let l = &self.tools.lasso;
        if l.len() < 2 {
            return;
        }
        let pts: Vec<Pos2> = if self.tools.lasso_rect {
            let (a, b) = (l[0], l[l.len() - 1]);
            vec![[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]], [a[0], a[1]]]
        } else {
            let mut v = l.clone();
            v.push(l[0]);
            v
        }
        .into_iter()
        .map(|q| rect.min + egui::vec2(q[0], q[1]))
        .collect();
        painter.add(egui::Shape::line(pts, Stroke::new(1.5, Color32::from_rgb(255, 220, 60))));
    }
}
