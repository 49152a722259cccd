//! What the viewport shows, built on the CPU from the tagged mesh: the boundary faces of the
//! tetrahedra on the kept side of the clipping plane (so a clipped view shows the inside, with
//! its regions), surface edges, marker crosses; ray picking and the brush's selection.

use fissure::TetMesh;

/// A plane that hides the tetrahedra whose centroid is on its positive side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipPlane {
    /// Unit normal.
    pub normal: [f64; 3],
    /// Offset: hidden when `normal . c > offset`.
    pub offset: f64,
}

/// A boundary face of the shown tetrahedra (the core's, outward).
pub type Face = fissure::mesh::BoundaryFace;

/// Centroid of a tetrahedron of `mesh` at positions `x` (flat, metres).
pub fn centroid(x: &[f64], t: [u32; 4]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for n in t {
        for k in 0..3 {
            c[k] += 0.25 * x[3 * n as usize + k];
        }
    }
    c
}

/// The faces that bound the shown tetrahedra: `shown[t]` says whether tet `t` is drawn.
pub fn boundary_faces(tets: &[[u32; 4]], shown: &[bool]) -> Vec<Face> {
    fissure::mesh::boundary_faces(tets, |t| shown[t])
}

/// Which tetrahedra are drawn: active and, with a plane, on its kept side.
pub fn shown_tets(mesh: &TetMesh, active: &[f64], clip: Option<ClipPlane>) -> Vec<bool> {
    let x: Vec<f64> = mesh.rest.iter().flatten().copied().collect();
    mesh.tets
        .iter()
        .enumerate()
        .map(|(t, &nodes)| {
            active.get(t).is_none_or(|&a| a > 0.5)
                && clip.is_none_or(|p| {
                    let c = centroid(&x, nodes);
                    p.normal[0] * c[0] + p.normal[1] * c[1] + p.normal[2] * c[2] <= p.offset
                })
        })
        .collect()
}

/// Nearest intersection of a ray with the faces at positions `x`: (face index, distance).
pub fn pick(x: &[f64], faces: &[Face], origin: [f64; 3], dir: [f64; 3]) -> Option<(usize, f64)> {
    let p = |n: u32| [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]];
    let mut best: Option<(usize, f64)> = None;
    for (i, f) in faces.iter().enumerate() {
        if let Some(t) = ray_triangle(origin, dir, p(f.nodes[0]), p(f.nodes[1]), p(f.nodes[2]))
            && best.is_none_or(|(_, b)| t < b)
        {
            best = Some((i, t));
        }
    }
    best
}

/// Moller-Trumbore: the ray parameter of the hit, if any.
fn ray_triangle(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<f64> {
    let sub = |u: [f64; 3], v: [f64; 3]| [u[0] - v[0], u[1] - v[1], u[2] - v[2]];
    let cross =
        |u: [f64; 3], v: [f64; 3]| [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let (e1, e2) = (sub(b, a), sub(c, a));
    let h = cross(d, e2);
    let det = dot(e1, h);
    if det.abs() < 1e-30 {
        return None;
    }
    let s = sub(o, a);
    let u = dot(s, h) / det;
    let q = cross(s, e1);
    let v = dot(d, q) / det;
    let t = dot(e2, q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some(t)
}

/// The brush: what a stroke at a picked point selects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Brush {
    /// Radius across the view ray, metres.
    pub radius_m: f64,
    /// How deep below the picked point, along the view ray, metres.
    pub depth_m: f64,
}

impl Brush {
    fn reaches(&self, p: [f64; 3], hit: [f64; 3], dir: [f64; 3]) -> bool {
        let v = [p[0] - hit[0], p[1] - hit[1], p[2] - hit[2]];
        let along = v[0] * dir[0] + v[1] * dir[1] + v[2] * dir[2];
        let across2 = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) - along * along;
        across2 <= self.radius_m * self.radius_m && along >= -self.radius_m && along <= self.depth_m
    }

    /// Tetrahedra (indices into `tets`, among `shown`) whose centroid the brush reaches.
    pub fn tets(&self, x: &[f64], tets: &[[u32; 4]], shown: &[bool], hit: [f64; 3], dir: [f64; 3]) -> Vec<u32> {
        (0..tets.len())
            .filter(|&t| shown[t] && self.reaches(centroid(x, tets[t]), hit, dir))
            .map(|t| t as u32)
            .collect()
    }

    /// Nodes (of shown tetrahedra) the brush reaches.
    pub fn nodes(&self, x: &[f64], tets: &[[u32; 4]], shown: &[bool], hit: [f64; 3], dir: [f64; 3]) -> Vec<u32> {
        let mut used = vec![false; x.len() / 3];
        for (_, nodes) in tets.iter().enumerate().filter(|(t, _)| shown[*t]) {
            for &n in nodes {
                used[n as usize] = true;
            }
        }
        (0..used.len())
            .filter(|&n| used[n] && self.reaches([x[3 * n], x[3 * n + 1], x[3 * n + 2]], hit, dir))
            .map(|n| n as u32)
            .collect()
    }
}

/// Tetrahedra whose centroid lies in the box `lo..hi` (box selection).
pub fn tets_in_box(x: &[f64], tets: &[[u32; 4]], shown: &[bool], lo: [f64; 3], hi: [f64; 3]) -> Vec<u32> {
    (0..tets.len())
        .filter(|&t| {
            shown[t] && {
                let c = centroid(x, tets[t]);
                (0..3).all(|k| c[k] >= lo[k] && c[k] <= hi[k])
            }
        })
        .map(|t| t as u32)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_grid_is_bounded_by_its_faces_and_a_ray_hits_the_near_one() {
        let m = fissure::mesh::generate::box_grid([3, 3, 3], [1.0, 1.0, 1.0]);
        let shown = vec![true; m.num_tets()];
        let faces = boundary_faces(&m.tets, &shown);
        // 6 faces of 2x2 quads, 2 triangles each.
        assert_eq!(faces.len(), 6 * 4 * 2);
        let x: Vec<f64> = m.rest.iter().flatten().copied().collect();
        let (_, t) = pick(&x, &faces, [0.3, 0.4, 5.0], [0.0, 0.0, -1.0]).expect("hits the top");
        assert!((t - 4.0).abs() < 1e-12);
        // Clipping half away shows the cut faces too.
        let clip = ClipPlane { normal: [1.0, 0.0, 0.0], offset: 0.5 };
        let half = shown_tets(&m, &[], Some(clip));
        assert!(half.iter().filter(|&&s| s).count() < m.num_tets());
        let cut = boundary_faces(&m.tets, &half);
        assert!(cut.iter().any(|f| f.nodes.iter().all(|&n| (m.rest[n as usize][0] - 0.5).abs() < 1e-12)));
    }
}
