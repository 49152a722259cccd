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
/// computed for. Both ways: a boundary node's own distance to the scan, and the distance of each
/// scan vertex to the boundary, given to the nearest corner of the boundary face nearest it. The
/// second is what shows a feature the mesh misses (a sulcus bridged, a thin gyrus cut), where the
/// boundary's own vertices all lie on the scan.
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
            let faces = fissure::mesh::boundary_faces(&t.mesh.tets, |_| true);
            let boundary = fissure_preprocess::Surface {
                vertices: t.mesh.rest.clone(),
                triangles: faces.iter().map(|f| f.nodes).collect(),
            };
            let mut on_boundary = vec![false; nodes];
            faces.iter().flat_map(|f| f.nodes).for_each(|n| on_boundary[n as usize] = true);
            let boundary_nodes: Vec<u32> = (0..nodes as u32).filter(|&n| on_boundary[n as usize]).collect();
            let points: Vec<[f64; 3]> = boundary_nodes.iter().map(|&n| t.mesh.rest[n as usize]).collect();
            let own = scan.distances(&points);
            let mut per_node = vec![f64::NAN; nodes];
            for (&n, &d) in boundary_nodes.iter().zip(&own) {
                per_node[n as usize] = d;
            }
            // Scan vertices used by a triangle, to the boundary; each given to the nearest corner
            // of its nearest face.
            let mut used = vec![false; scan.vertices.len()];
            scan.triangles.iter().flatten().for_each(|&i| {
                if let Some(u) = used.get_mut(i as usize) {
                    *u = true;
                }
            });
            let scan_points: Vec<[f64; 3]> = scan
                .vertices
                .iter()
                .zip(&used)
                .filter(|(p, u)| **u && p.iter().all(|x| x.is_finite()))
                .map(|(p, _)| *p)
                .collect();
            let back = boundary.closest(&scan_points);
            let (mut back_max, mut back_sum) = (0.0f64, 0.0);
            for (p, &(d, f)) in scan_points.iter().zip(&back) {
                let Some(face) = faces.get(f as usize) else { continue };
                back_max = back_max.max(d);
                back_sum += d;
                let near = face.nodes.into_iter().min_by(|&a, &b| {
                    let da: f64 = (0..3).map(|k| (t.mesh.rest[a as usize][k] - p[k]).powi(2)).sum();
                    let db: f64 = (0..3).map(|k| (t.mesh.rest[b as usize][k] - p[k]).powi(2)).sum();
                    da.total_cmp(&db)
                });
                if let Some(n) = near {
                    let e = &mut per_node[n as usize];
                    *e = e.max(d);
                }
            }
            let own_max = own.iter().copied().fold(0.0, f64::max);
            self.mesh.scan_distances = Some(ScanDistances {
                nodes,
                per_node_m: per_node.iter().map(|&d| d as f32).collect(),
                max_m: own_max.max(back_max),
                boundary_to_scan_max_m: own_max,
                scan_to_boundary_max_m: back_max,
                scan_to_boundary_mean_m: back_sum / back.len().max(1) as f64,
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
        let mut seen = vec![Vec::new(); materials];
        for (k, tet) in t.mesh.tets.iter().enumerate() {
            if let Some(s) = seen.get_mut(t.mesh.region[k] as usize) {
                s.extend(tet.iter().copied().filter(|&n| d.get(n as usize).is_some_and(|v| v.is_finite())));
            }
        }
        Some(
            seen.into_iter()
                .map(|mut nodes| {
                    nodes.sort_unstable();
                    nodes.dedup();
                    (!nodes.is_empty()).then(|| {
                        let v: Vec<f64> = nodes.iter().map(|&n| f64::from(d[n as usize])).collect();
                        (v.iter().copied().fold(0.0, f64::max), v.iter().sum::<f64>() / v.len() as f64)
                    })
                })
                .collect(),
        )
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
