//! How far a tetrahedral mesh's boundary and the surface it was meshed from are apart, per
//! boundary node: what the editor's distance colour map shows and what the compile report gives
//! per material (issue 17: a feature the mesh misses in the fissure band shows apart from the
//! rest of the hemisphere).

use crate::Surface;

/// The distances between a mesh boundary and a surface, in the surface's unit.
///
/// Both ways: a boundary node's own distance to the surface, and the distance of each surface
/// vertex to the boundary, given to the nearest corner of the boundary face nearest it. The
/// second is what shows a feature the mesh misses (a sulcus bridged, a thin gyrus cut), where
/// the boundary's own vertices all lie on the surface.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoundaryDistances {
    /// Per mesh node, the larger of the two; NaN for a node not on the boundary.
    pub per_node: Vec<f32>,
    /// Largest distance from a boundary node to the surface.
    pub boundary_to_surface_max: f64,
    /// Mean distance from a boundary node to the surface.
    pub boundary_to_surface_mean: f64,
    /// Largest distance from a surface vertex (one a triangle uses) to the boundary.
    pub surface_to_boundary_max: f64,
    /// Mean distance from a surface vertex to the boundary.
    pub surface_to_boundary_mean: f64,
}

/// The distances between the boundary of the tetrahedra `tets` (on `nodes`) and `surface`.
/// Surface vertices that no triangle uses, or that are not finite, are left out.
pub fn boundary_distances(surface: &Surface, nodes: &[[f64; 3]], tets: &[[u32; 4]]) -> BoundaryDistances {
    let faces = fissure::mesh::boundary_faces(tets, |_| true);
    let boundary = Surface { vertices: nodes.to_vec(), triangles: faces.iter().map(|f| f.nodes).collect() };
    let mut on_boundary = vec![false; nodes.len()];
    faces.iter().flat_map(|f| f.nodes).for_each(|n| on_boundary[n as usize] = true);
    let boundary_nodes: Vec<u32> = (0..nodes.len() as u32).filter(|&n| on_boundary[n as usize]).collect();
    let points: Vec<[f64; 3]> = boundary_nodes.iter().map(|&n| nodes[n as usize]).collect();
    let own = surface.distances(&points);
    let mut per_node = vec![f32::NAN; nodes.len()];
    for (&n, &d) in boundary_nodes.iter().zip(&own) {
        per_node[n as usize] = d as f32;
    }
    let mut used = vec![false; surface.vertices.len()];
    surface.triangles.iter().flatten().for_each(|&i| {
        if let Some(u) = used.get_mut(i as usize) {
            *u = true;
        }
    });
    let surface_points: Vec<[f64; 3]> = surface
        .vertices
        .iter()
        .zip(&used)
        .filter(|(p, u)| **u && p.iter().all(|x| x.is_finite()))
        .map(|(p, _)| *p)
        .collect();
    let back = boundary.closest(&surface_points);
    let (mut back_max, mut back_sum) = (0.0f64, 0.0);
    for (p, &(d, f)) in surface_points.iter().zip(&back) {
        let Some(face) = faces.get(f as usize) else { continue };
        back_max = back_max.max(d);
        back_sum += d;
        let near = face.nodes.into_iter().min_by(|&a, &b| {
            let da: f64 = (0..3).map(|k| (nodes[a as usize][k] - p[k]).powi(2)).sum();
            let db: f64 = (0..3).map(|k| (nodes[b as usize][k] - p[k]).powi(2)).sum();
            da.total_cmp(&db)
        });
        if let Some(n) = near {
            let e = &mut per_node[n as usize];
            *e = e.max(d as f32);
        }
    }
    BoundaryDistances {
        per_node,
        boundary_to_surface_max: own.iter().copied().fold(0.0, f64::max),
        boundary_to_surface_mean: own.iter().sum::<f64>() / own.len().max(1) as f64,
        surface_to_boundary_max: back_max,
        surface_to_boundary_mean: back_sum / back.len().max(1) as f64,
    }
}
