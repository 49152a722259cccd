//! The scan against the mesh: the imported surface (what a surface scenario was meshed from)
//! drawn as a translucent overlay or as its outline on the clipping plane, and the distance from
//! each node of the mesh boundary to it, for the distance colour map.

use crate::geometry::{ClipPlane, dot};
use crate::render::Vertex;

use super::EditorApp;

/// The overlay's colour: one colour and alpha for every triangle, so blending needs no sorting.
const OVERLAY_COLOUR: [f32; 4] = [0.85, 0.9, 1.0, 0.28];
/// The scan's outline on the clipping plane.
const OUTLINE_COLOUR: [f32; 4] = [1.0, 0.95, 0.2, 1.0];

/// How far the mesh boundary and the scan are apart, per boundary node, for the mesh they were
/// computed for ([`fissure_preprocess::distance::boundary_distances`], both ways).
#[derive(Clone, Debug, Default)]
pub struct ScanDistances {
    /// Node count of the tagged mesh measured.
    pub(crate) nodes: usize,
    /// Per node, the larger of the two, metres; NaN for a node not on the boundary.
    pub per_node_m: Vec<f32>,
    /// Largest over the boundary nodes, metres.
    pub max_m: f64,
    /// Largest distance from a boundary node to the scan, metres.
    pub boundary_to_scan_max_m: f64,
    /// Largest distance from a scan vertex to the boundary, metres.
    pub scan_to_boundary_max_m: f64,
    /// Mean distance from a scan vertex to the boundary, metres.
    pub scan_to_boundary_mean_m: f64,
}

impl EditorApp {
    /// The scan in metres, when the document's mesh was meshed from a surface.
    pub fn scan(&self) -> Option<fissure_preprocess::Surface> {
        let r = self.mesh.result.as_ref()?;
        let u = self.doc.source.units.scale();
        let vertices = r.surface.vertices.iter().map(|p| p.map(|c| c * u)).collect();
        Some(fissure_preprocess::Surface { vertices, triangles: r.surface.triangles.clone() })
    }

    /// The distances from the mesh boundary to the scan, computed once per mesh.
    pub fn scan_distances(&mut self) -> Option<&ScanDistances> {
        let nodes = self.mesh.tagged.as_ref()?.mesh.num_nodes();
        if self.mesh.scan_distances.as_ref().is_none_or(|d| d.nodes != nodes) {
            let scan = self.scan()?;
            let t = self.mesh.tagged.as_ref()?;
            let d = fissure_preprocess::distance::boundary_distances(&scan, &t.mesh.rest, &t.mesh.tets);
            self.mesh.scan_distances = Some(ScanDistances {
                nodes,
                max_m: d.boundary_to_surface_max.max(d.surface_to_boundary_max),
                boundary_to_scan_max_m: d.boundary_to_surface_max,
                scan_to_boundary_max_m: d.surface_to_boundary_max,
                scan_to_boundary_mean_m: d.surface_to_boundary_mean,
                per_node_m: d.per_node,
            });
        }
        self.mesh.scan_distances.as_ref()
    }

    /// Per material (by index): the largest and mean distance map value over the boundary nodes
    /// of its tetrahedra, metres (none for a material with no boundary node). What the mesh
    /// misses in the fissure band shows apart from the rest of the hemisphere.
    pub fn scan_distances_by_region(&mut self) -> Option<Vec<Option<(f64, f64)>>> {
        let materials = self.doc.source.materials.len();
        let d = self.scan_distances()?.per_node_m.clone();
        let t = self.mesh.tagged.as_ref()?;
        let per = fissure::mesh::node_field_by_region(&d, &t.mesh.tets, &t.mesh.region, materials);
        Some(per.into_iter().map(|r| r.map(|(max, mean, _)| (max, mean))).collect())
    }

    /// The scan's triangles (on the kept side of the clipping plane) for the overlay.
    pub(crate) fn scan_overlay(&self) -> Vec<Vertex> {
        let Some(scan) = self.scan() else { return Vec::new() };
        let (v, tris) = (&scan.vertices, &scan.triangles);
        let clip = self.clip_plane();
        let kept = |p: [f64; 3]| clip.is_none_or(|c| dot(c.normal, p) <= c.offset);
        let mut out = Vec::with_capacity(3 * tris.len());
        for t in tris {
            let Some(c) = corners(v, *t) else { continue };
            let centroid = [0, 1, 2].map(|k| (c[0][k] + c[1][k] + c[2][k]) / 3.0);
            if kept(centroid) {
                out.extend(c.iter().map(|&p| Vertex::at(p, OVERLAY_COLOUR)));
            }
        }
        out
    }

    /// The scan's outline on the clipping plane: where its triangles cross the plane.
    pub(crate) fn scan_outline(&self) -> Vec<Vertex> {
        let (Some(scan), Some(plane)) = (self.scan(), self.clip_plane()) else { return Vec::new() };
        let (v, tris) = (&scan.vertices, &scan.triangles);
        let mut out = Vec::new();
        for t in tris {
            let Some(c) = corners(v, *t) else { continue };
            if let Some([a, b]) = plane_cut(&plane, c) {
                out.push(Vertex::at(a, OUTLINE_COLOUR));
                out.push(Vertex::at(b, OUTLINE_COLOUR));
            }
        }
        out
    }
}

/// A triangle's corners, when its indices are in range and its corners finite.
fn corners(v: &[[f64; 3]], t: [u32; 3]) -> Option<[[f64; 3]; 3]> {
    let c = [v.get(t[0] as usize)?, v.get(t[1] as usize)?, v.get(t[2] as usize)?].map(|p| *p);
    c.iter().flatten().all(|x| x.is_finite()).then_some(c)
}

/// The segment where a triangle crosses the plane, if it does.
pub fn plane_cut(plane: &ClipPlane, c: [[f64; 3]; 3]) -> Option<[[f64; 3]; 2]> {
    let s = c.map(|p| dot(plane.normal, p) - plane.offset);
    let mut pts = Vec::with_capacity(2);
    for i in 0..3 {
        let j = (i + 1) % 3;
        if (s[i] < 0.0) != (s[j] < 0.0) {
            let w = s[i] / (s[i] - s[j]);
            pts.push([0, 1, 2].map(|k| c[i][k] + w * (c[j][k] - c[i][k])));
        }
    }
    (pts.len() == 2).then(|| [pts[0], pts[1]])
}
