//! The mesh section: what the mesh is, importing and re-meshing, meshing progress, the mesh's
//! quality and report, the tagging error.

use eframe::egui::{self, Color32};
use egui_plot::{Bar, BarChart, Plot};
use fissure::scenario::{LabelInterfaces, MeshSource};

use crate::app::EditorApp;
use crate::meshing::MeshedRequest;

impl EditorApp {
    /// The mesh section.
    pub(crate) fn mesh_panel_ui(&mut self, ui: &mut egui::Ui) {
        match &self.doc.source.mesh {
            MeshSource::Box { nodes, size } => {
                ui.label(format!("generated box: {nodes:?} nodes, {size:?}"));
            }
            MeshSource::Surface { path, .. } => {
                ui.label(format!("surface: {path}"));
            }
            MeshSource::Volume { path, regions, .. } | MeshSource::Labels { path, regions, .. } => {
                let kind = if matches!(self.doc.source.mesh, MeshSource::Labels { .. }) {
                    "label volume"
                } else {
                    "volume mesh"
                };
                ui.label(format!("{kind}: {path}"));
                if !regions.is_empty() {
                    let map: Vec<String> = regions.iter().map(|(id, m)| format!("{id} -> {m}")).collect();
                    ui.label(format!("file regions: {}", map.join(", ")));
                }
            }
        }
        if let MeshSource::Labels { interfaces, .. } = &self.doc.source.mesh {
            // Re-meshes the label volume: painted lists (pinned to the tetrahedron count) are
            // refused by the compile until repainted, as after a re-mesh.
            let now = interfaces.unwrap_or_default();
            let mut chosen = now;
            ui.horizontal(|ui| {
                ui.label("label interfaces");
                ui.radio_value(&mut chosen, LabelInterfaces::Cut, "cut (conforming)").on_hover_text(
                    "the lattice cut by the interfaces between labels: the regions follow the label map",
                );
                ui.radio_value(&mut chosen, LabelInterfaces::Centroid, "centroid (staircase)").on_hover_text(
                    "each tetrahedron labelled at its centroid: keeps labels thinner than the lattice, as a staircase",
                );
            });
            if chosen != now {
                self.commit(|s| {
                    if let MeshSource::Labels { interfaces, .. } = &mut s.mesh {
                        *interfaces = Some(chosen);
                    }
                });
            }
        }
        if let Some(t) = &self.mesh.tagged {
            ui.label(format!("{} nodes, {} tetrahedra", t.mesh.num_nodes(), t.mesh.num_tets()));
        }
        ui.horizontal(|ui| {
            if ui.button("Import mesh...").clicked() {
                self.ask_import();
            }
            ui.add(egui::DragValue::new(&mut self.mesh.target_nodes).range(100..=500_000).prefix("target nodes "));
        });
        if let MeshSource::Surface { path, refine, .. } | MeshSource::Labels { path, refine, .. } =
            &self.doc.source.mesh
        {
            let scale = self.doc.source.units.scale();
            if let Some(grid) = &self.mesh.grid {
                let (lo, hi) = grid.bounds();
                let (lo, hi) = (lo.map(|x| x / scale), hi.map(|x| x / scale));
                self.mesh.refine.fill(path, refine.as_ref(), lo, hi);
            }
            if refine_ui(ui, &mut self.mesh.refine, &self.doc.source.units) {
                self.tools.tool = crate::app::Tool::BallCentre;
            }
            if ui.button("Re-mesh").on_hover_text("mesh the surface again (painted lists are dropped)").clicked() {
                self.remesh();
            }
        }
        if let Some(job) = &self.mesh.job {
            let (stage, f) = job.progress();
            ui.horizontal(|ui| {
                ui.add(egui::ProgressBar::new(f as f32).text(stage).desired_width(180.0));
                if ui.button("Cancel").clicked() {
                    job.cancel();
                }
            });
            ui.ctx().request_repaint();
        }
        if let Some(r) = &self.mesh.result {
            mesh_quality_ui(ui, r);
        }
        if let (MeshSource::Volume { .. } | MeshSource::Labels { .. }, Some(text)) =
            (&self.doc.source.mesh, &self.mesh.volume_report)
        {
            egui::CollapsingHeader::new("Volume mesh report").default_open(true).show(ui, |ui| {
                ui.monospace(text);
            });
        }
        if let Some(e) = &self.mesh.tag_error {
            ui.colored_label(Color32::from_rgb(240, 120, 100), e);
        }
    }
}

/// The finer region's fields: on or off, the factor, the ball (scenario units). Whether the
/// ball is to be placed by clicking the surface (the finer-ball tool).
fn refine_ui(
    ui: &mut egui::Ui,
    d: &mut crate::app::meshing::RefineDraft,
    units: &fissure::scenario::LengthUnit,
) -> bool {
    let unit = match units {
        fissure::scenario::LengthUnit::Mm => "mm",
        fissure::scenario::LengthUnit::M => "m",
    };
    if let Some(k) = &d.kept {
        ui.label(format!("finer region from the scenario: {}x finer, kept by a re-mesh", k.factor));
    }
    let what = if d.kept.is_some() { "replace it by a finer ball" } else { "finer region (graded lattice)" };
    ui.checkbox(&mut d.on, what)
        .on_hover_text("mesh a ball around the fissure or an instrument's path finer, the rest at the target count");
    if !d.on {
        return false;
    }
    ui.horizontal(|ui| {
        ui.label("factor");
        for f in [2, 4, 8, 16] {
            ui.radio_value(&mut d.factor, f, format!("{f}x"));
        }
    });
    ui.horizontal(|ui| {
        ui.label(format!("centre ({unit})"));
        for (c, axis) in d.centre.iter_mut().zip(["x ", "y ", "z "]) {
            ui.add(egui::DragValue::new(c).speed(0.5).prefix(axis));
        }
    });
    ui.add(egui::DragValue::new(&mut d.radius).speed(0.5).range(0.0..=f64::MAX).prefix(format!("radius ({unit}) ")));
    ui.button("Place on the surface")
        .on_hover_text("the finer-ball tool (9): click the surface to centre the ball there")
        .clicked()
}

/// The dihedral angles, the radius-ratio histogram and the mesher's report.
fn mesh_quality_ui(ui: &mut egui::Ui, r: &MeshedRequest) {
    ui.label(format!("dihedral angles {:.1} - {:.1} deg", r.report.min_dihedral_deg, r.report.max_dihedral_deg));
    let bars: Vec<Bar> = r
        .report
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
        ui.monospace(&r.text);
    });
}
