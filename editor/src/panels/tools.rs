//! The tools section: the tool, the brush size, the clipping plane (and assigning the region
//! beyond it), the colouring.

use eframe::egui;

use crate::app::{ColourMode, EditorApp, LassoTarget, Tool, WidthAlong};
use crate::geometry::Brush;

impl EditorApp {
    /// The tools section.
    pub(crate) fn tools_panel_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            let tool = &mut self.tools.tool;
            ui.selectable_value(tool, Tool::Orbit, "Orbit (1)");
            ui.selectable_value(tool, Tool::PaintRegion, "Paint region (2)");
            ui.selectable_value(tool, Tool::PaintFixed, "Paint fixed (3)");
            ui.selectable_value(tool, Tool::Drive, "Drive (4)");
            ui.selectable_value(tool, Tool::Place, "Place (5)")
                .on_hover_text("click the surface: a spatula there, along the normal; drag the gizmo to adjust");
            ui.selectable_value(tool, Tool::Ruler, "Ruler (6)");
            ui.selectable_value(tool, Tool::Lasso, "Lasso (7)");
            ui.selectable_value(tool, Tool::Fill, "Fill piece (8)").on_hover_text(
                "click: the connected piece of the region under the pointer takes the selected material",
            );
            ui.selectable_value(tool, Tool::BallCentre, "Finer ball (9)")
                .on_hover_text("click the surface: the mesh panel's finer ball is centred there (re-mesh to apply)");
        });
        let u = self.doc.source.units.scale();
        match self.tools.tool {
            Tool::PaintRegion | Tool::PaintFixed => brush_ui(ui, &mut self.tools.brush, u),
            Tool::Place => {
                ui.horizontal(|ui| {
                    ui.label("width along");
                    let w = &mut self.tools.width_along;
                    ui.selectable_value(w, WidthAlong::View, "view");
                    for (k, name) in ["x", "y", "z"].iter().enumerate() {
                        ui.selectable_value(w, WidthAlong::Axis(k), *name);
                    }
                });
                let (length, _, _) = self.spatula_size();
                let mut press = self.tools.press.unwrap_or(length / 3.0);
                if ui
                    .add(egui::DragValue::new(&mut press).range(0.0..=1e3).speed(0.1).prefix("press in by "))
                    .on_hover_text("how far a new spatula presses in along the normal by its second keyframe (1 s)")
                    .changed()
                {
                    self.tools.press = Some(press);
                }
            }
            Tool::Ruler => {
                let d = self
                    .ruler_distance()
                    .map_or("click two points".into(), |d| format!("{:.3} {}", d / u, self.unit_name()));
                ui.horizontal(|ui| {
                    ui.label(format!("distance: {d}"));
                    if ui.small_button("clear").clicked() {
                        self.tools.ruler.clear();
                    }
                });
            }
            Tool::Lasso => {
                ui.horizontal(|ui| {
                    let t = &mut self.tools.lasso_target;
                    ui.selectable_value(t, LassoTarget::FixedNodes, "fix nodes");
                    ui.selectable_value(t, LassoTarget::RegionTets, "paint tetrahedra");
                    ui.checkbox(&mut self.tools.lasso_rect, "rectangle");
                });
                if self.tools.lasso_target == LassoTarget::FixedNodes {
                    ui.checkbox(&mut self.tools.lasso_through, "through (hidden nodes too)");
                }
            }
            Tool::BallCentre => {
                let d = &self.mesh.refine;
                let [x, y, z] = d.centre;
                ui.label(if d.on {
                    format!(
                        "finer ball at ({x:.1}, {y:.1}, {z:.1}), radius {:.1}, {}x finer (mesh panel)",
                        d.radius, d.factor
                    )
                } else {
                    "click the surface: the finer ball is centred there (mesh panel)".to_string()
                });
            }
            _ => {}
        }
        if clip_ui(ui, &mut self.view.clip) {
            self.view.geometry_dirty = true;
        }
        if self.view.clip.0 && ui.button("Assign region beyond the plane").clicked() {
            self.assign_beyond_clip();
        }
        let has_scan = self.mesh.result.is_some();
        if colour_mode_ui(ui, &mut self.view.colour_mode, has_scan) {
            self.view.geometry_dirty = true;
            self.send_want_stress();
        }
        ui.horizontal(|ui| {
            let mut changed = ui.checkbox(&mut self.view.smooth, "smooth shading").changed();
            changed |= ui.checkbox(&mut self.view.bounds_and_scale, "bounding box and scale bar").changed();
            if changed {
                self.view.geometry_dirty = true;
            }
        });
        if has_scan {
            ui.horizontal(|ui| {
                let v = &mut self.view;
                let mut changed = ui.checkbox(&mut v.scan_overlay, "scan overlay").changed();
                changed |= ui.checkbox(&mut v.scan_outline, "scan outline on the clipping plane").changed();
                if changed {
                    v.geometry_dirty = true;
                }
            });
        }
        if self.view.colour_mode == ColourMode::ScanDistance {
            let unit = self.unit_name();
            match self.scan_distances() {
                Some(d) => {
                    ui.label(format!(
                        "red: {:.3} {unit} apart (the largest); scan to mesh: max {:.3}, mean {:.3}; mesh to scan: max {:.3}",
                        d.max_m / u,
                        d.scan_to_boundary_max_m / u,
                        d.scan_to_boundary_mean_m / u,
                        d.boundary_to_scan_max_m / u
                    ));
                }
                None => {
                    ui.label("no scan: the mesh was not meshed from a surface here");
                }
            }
            if let Some(by_region) = self.scan_distances_by_region().filter(|r| r.len() > 1) {
                for (m, fig) in self.doc.source.materials.iter().zip(by_region) {
                    if let Some((max, mean)) = fig {
                        ui.label(format!("  {}: max {:.3}, mean {:.3} {unit}", m.name, max / u, mean / u));
                    }
                }
            }
        }
    }
}

/// The brush's radius and depth, shown in the file's unit (`metres_per_unit`).
fn brush_ui(ui: &mut egui::Ui, brush: &mut Brush, metres_per_unit: f64) {
    let u = metres_per_unit;
    let mut r = brush.radius_m / u;
    let mut d = brush.depth_m / u;
    ui.horizontal(|ui| {
        ui.add(egui::DragValue::new(&mut r).range(0.0..=1e3).speed(0.1).prefix("brush radius "));
        ui.add(egui::DragValue::new(&mut d).range(0.0..=1e3).speed(0.1).prefix("depth "));
    });
    *brush = Brush { radius_m: r * u, depth_m: d * u };
}

/// The clipping plane: on, axis, position. Returns whether it changed.
fn clip_ui(ui: &mut egui::Ui, clip: &mut (bool, usize, f32)) -> bool {
    ui.horizontal(|ui| {
        let mut changed = ui.checkbox(&mut clip.0, "Clip (C)").changed();
        changed |= egui::ComboBox::new("clip axis", "axis")
            .selected_text(["x", "y", "z"][clip.1])
            .show_ui(ui, |ui| {
                (0..3)
                    .map(|k| ui.selectable_value(&mut clip.1, k, ["x", "y", "z"][k]).changed())
                    .fold(false, |a, b| a | b)
            })
            .inner
            .unwrap_or(false);
        changed |= ui
            .add(egui::Slider::new(&mut clip.2, 0.0..=1.0).show_value(false))
            .on_hover_text("where the plane cuts, across the mesh")
            .changed();
        changed
    })
    .inner
}

/// The colouring (the distance to the scan only with a scan). Returns whether it changed.
fn colour_mode_ui(ui: &mut egui::Ui, mode: &mut ColourMode, has_scan: bool) -> bool {
    ui.horizontal_wrapped(|ui| {
        ui.label("Colour");
        let mut changed = ui.selectable_value(mode, ColourMode::Region, "regions").changed();
        changed |= ui.selectable_value(mode, ColourMode::Stress, "stress").changed();
        changed |= ui.selectable_value(mode, ColourMode::Displacement, "displacement").changed();
        if has_scan {
            changed |= ui
                .selectable_value(mode, ColourMode::ScanDistance, "distance to scan")
                .on_hover_text("distance from each node of the mesh boundary to the scanned surface")
                .changed();
        }
        changed
    })
    .inner
}
