//! Tagging: applying the source's regions and groups to the grid, the brush (dabs collect a
//! stroke, a finished stroke is one edit), assigning a box, pinning painted lists to the mesh,
//! and what the tags give (tetrahedra per material, fixed nodes).

use std::sync::Arc;

use eframe::egui::{Pos2, Vec2};
use fissure::scenario::{self, GroupSource, MeshSource, RegionRule, Selector, SurfaceTests, Tagged};
use fissure_preprocess::scenario::{inside_loader, label_mesher, volume_loader};

use crate::geometry;
use crate::meshing::MeshJob;

use super::EditorApp;
use super::meshing::mesh_key;
use super::tools::{LassoTarget, Tool};

/// Name of the group fixed-node strokes extend.
pub const PAINTED_FIXED: &str = "painted-fixed";

/// Tetrahedra of `tagged` with each of `materials` materials (by material index).
pub fn region_counts(materials: usize, tagged: Option<&Tagged>) -> Vec<usize> {
    let mut c = vec![0; materials];
    if let Some(t) = tagged {
        for &r in &t.mesh.region {
            if let Some(x) = c.get_mut(r as usize) {
                *x += 1;
            }
        }
    }
    c
}

/// Nodes of `tagged` in any group, sorted, without repeats.
pub fn fixed_nodes(tagged: Option<&Tagged>) -> Vec<u32> {
    let mut v: Vec<u32> =
        tagged.map(|t| t.groups.iter().flat_map(|g| g.nodes.iter().copied()).collect()).unwrap_or_default();
    v.sort_unstable();
    v.dedup();
    v
}

impl EditorApp {
    /// Re-applies regions and groups (and builds the grid of a box scenario).
    pub fn retag(&mut self) {
        self.view.geometry_dirty = true;
        self.warnings_cache = None;
        let key = mesh_key(&self.doc.source);
        let mesh = &mut self.mesh;
        if mesh.grid_key.as_ref() != Some(&key) {
            mesh.grid = None;
            mesh.grid_key = None;
            match &key {
                MeshSource::Box { .. } | MeshSource::Volume { .. } | MeshSource::Labels { .. } => {
                    // A box is generated, a volume mesh read (fast: no meshing), here and now; a
                    // label volume is meshed here too (seconds: not yet in the background).
                    let tools = scenario::Tools {
                        volume: Some(&volume_loader),
                        labels: Some(&label_mesher),
                        ..Default::default()
                    };
                    mesh.volume_report = None;
                    // A surface's meshing result (its report and scan) is not this mesh's.
                    mesh.result = None;
                    mesh.scan_distances = None;
                    match scenario::build_grid(&self.doc.source, "scenario", &self.doc.base_dir(), &tools) {
                        Ok((g, report)) => {
                            mesh.grid = Some(Arc::new(g));
                            mesh.grid_key = Some(key);
                            mesh.volume_report = report;
                        }
                        Err(e) => {
                            mesh.tagged = None;
                            mesh.tag_error = Some(e.to_string());
                            return;
                        }
                    }
                }
                MeshSource::Surface { .. } => {
                    // Meshed in the background, what compiling the source would mesh; shown when
                    // done.
                    mesh.tagged = None;
                    match key.surface_request("scenario", &self.doc.base_dir()) {
                        Ok(Some(request)) => {
                            if mesh.job.is_none() {
                                mesh.job = Some(MeshJob::start(request));
                            }
                            mesh.tag_error = Some("meshing...".into());
                        }
                        Ok(None) => {}
                        Err(e) => mesh.tag_error = Some(e.to_string()),
                    }
                    return;
                }
            }
        }
        let Some(grid) = &mesh.grid else { return };
        let surfaces =
            match SurfaceTests::load(&self.doc.source, "scenario", &self.doc.base_dir(), Some(&inside_loader)) {
                Ok(s) => s,
                Err(e) => {
                    mesh.tag_error = Some(e.to_string());
                    mesh.tagged = None;
                    return;
                }
            };
        match scenario::tag(&self.doc.source, grid, "scenario", &surfaces) {
            Ok(t) => {
                mesh.tagged = Some(t);
                mesh.tag_error = None;
            }
            Err(e) => {
                mesh.tag_error = Some(e.to_string());
                mesh.tagged = None;
            }
        }
    }

    /// Tetrahedra painted with each material (counts, by material index).
    pub fn region_counts(&self) -> Vec<usize> {
        region_counts(self.doc.source.materials.len(), self.mesh.tagged.as_ref())
    }

    /// Nodes in any group.
    pub fn fixed_nodes(&self) -> Vec<u32> {
        fixed_nodes(self.mesh.tagged.as_ref())
    }

    /// One brush dab at viewport pixel `at` (in a `size` view): adds what the brush reaches
    /// to the open stroke. Returns whether the surface was hit.
    pub fn dab(&mut self, at: Pos2, size: Vec2) -> bool {
        let Some(x) = self.positions() else { return false };
        let Some(t) = &self.mesh.tagged else { return false };
        let (o, d) = self.view.camera.ray(at.x, at.y, size.x, size.y);
        let Some((_, dist)) = geometry::pick(&x, &self.view.faces, o, d) else { return false };
        let hit = [0, 1, 2].map(|k| o[k] + dist * d[k]);
        let tools = &mut self.tools;
        let picked = match tools.tool {
            Tool::PaintRegion => tools.brush.tets(&x, &t.mesh.tets, &self.view.shown, hit, d),
            Tool::PaintFixed => tools.brush.nodes(&x, &t.mesh.tets, &self.view.shown, hit, d),
            _ => return false,
        };
        tools.stroke.extend(picked);
        tools.stroke.sort_unstable();
        tools.stroke.dedup();
        self.view.geometry_dirty = true;
        true
    }

    /// Ends the open stroke: one undo step.
    pub fn end_stroke(&mut self) {
        if self.tools.stroke.is_empty() {
            return;
        }
        let stroke = std::mem::take(&mut self.tools.stroke);
        let target = match self.tools.tool {
            Tool::PaintRegion => LassoTarget::RegionTets,
            Tool::PaintFixed => LassoTarget::FixedNodes,
            _ => return,
        };
        self.apply_selection(target, stroke);
    }

    /// Applies a selection of the tagged mesh (a brush stroke, a lasso, a filled piece) as one
    /// undo step: tetrahedra take the selected material (a rule listing them), or nodes join
    /// the painted fixed group.
    pub fn apply_selection(&mut self, target: LassoTarget, selection: Vec<u32>) {
        if selection.is_empty() {
            return;
        }
        let Some(t) = &self.mesh.tagged else { return };
        match target {
            LassoTarget::RegionTets => {
                let Some(m) = self.doc.source.materials.get(self.tools.paint_material).map(|m| m.name.clone()) else {
                    return;
                };
                let grid: Vec<u32> = selection.iter().map(|&i| t.grid_tet[i as usize]).collect();
                let n = grid.len();
                self.commit(|s| s.regions.push(RegionRule { material: m.clone(), select: Selector::List(grid) }));
                self.pin_mesh();
                self.message(format!("painted {n} tetrahedra {m}"));
            }
            LassoTarget::FixedNodes => {
                let n = selection.len();
                self.commit(|s| match s.groups.iter_mut().find(|g| g.name == PAINTED_FIXED) {
                    Some(GroupSource { select: Selector::List(ids), .. }) => {
                        ids.extend(selection);
                        ids.sort_unstable();
                        ids.dedup();
                    }
                    _ => s.groups.push(GroupSource {
                        name: PAINTED_FIXED.into(),
                        select: Selector::List(selection),
                        axes: [true; 3],
                        velocity_per_s: None,
                    }),
                });
                self.pin_mesh();
                self.message(format!("fixed {n} nodes"));
            }
        }
    }

    /// Records the tetrahedron count painted lists refer to (compiling checks it).
    fn pin_mesh(&mut self) {
        let Some(n) = self.mesh.grid.as_ref().map(|g| g.num_tets()) else { return };
        if let MeshSource::Labels { interfaces, expect_tets, .. } = &mut self.doc.source.mesh {
            // The mode the mesh shown was made with, written out: pinned lists without it
            // would read as a file from before cutting existed.
            *interfaces = Some(fissure::scenario::LabelInterfaces::resolve(*interfaces, *expect_tets));
        }
        if let MeshSource::Surface { expect_tets, .. }
        | MeshSource::Volume { expect_tets, .. }
        | MeshSource::Labels { expect_tets, .. } = &mut self.doc.source.mesh
        {
            *expect_tets = Some(n);
        }
    }

    /// Assigns the selected material to every tetrahedron whose centroid is in the box (file
    /// units), as a rule.
    pub fn assign_box(&mut self, lo: [f64; 3], hi: [f64; 3]) {
        let Some(m) = self.doc.source.materials.get(self.tools.paint_material).map(|m| m.name.clone()) else {
            return;
        };
        self.commit(|s| s.regions.push(RegionRule { material: m, select: Selector::Box { min: lo, max: hi } }));
    }

    /// Assigns the selected material beyond the clipping plane (the hidden side), as a
    /// half-space rule. Nothing happens with no plane or no material.
    pub fn assign_beyond_clip(&mut self) {
        let u = self.doc.source.units.scale();
        if let (Some(p), Some(m)) =
            (self.clip_plane(), self.doc.source.materials.get(self.tools.paint_material).map(|m| m.name.clone()))
        {
            let point = p.normal.map(|n| n * p.offset / u);
            // Beyond the plane = the hidden side: the half-space whose outward normal is -n.
            let normal = p.normal.map(|n| -n);
            self.commit(|s| s.regions.push(RegionRule { material: m, select: Selector::HalfSpace { point, normal } }));
        }
    }
}
