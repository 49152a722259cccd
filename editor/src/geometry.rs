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
    pick_hit(x, faces, None, origin, dir).map(|h| (h.face, h.t))
}

/// Where a ray meets the shown surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the face hit.
    pub face: usize,
    /// Ray parameter (distance along a unit direction).
    pub t: f64,
    /// The point hit, metres.
    pub point: [f64; 3],
    /// Outward unit normal there: the corner normals interpolated (smooth), else the face's.
    pub normal: [f64; 3],
}

fn node_point(x: &[f64], n: u32) -> [f64; 3] {
    [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]]
}

/// The nearest hit of a ray on the faces at positions `x`, with the normal there interpolated
/// from `normals` (a face's three corner normals, as [`corner_normals`] gives) when given.
pub fn pick_hit(
    x: &[f64],
    faces: &[Face],
    normals: Option<&[[[f32; 3]; 3]]>,
    origin: [f64; 3],
    dir: [f64; 3],
) -> Option<Hit> {
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for (i, f) in faces.iter().enumerate() {
        let [a, b, c] = f.nodes.map(|n| node_point(x, n));
        if let Some((t, u, v)) = ray_triangle(origin, dir, a, b, c)
            && best.is_none_or(|(_, b, _, _)| t < b)
        {
            best = Some((i, t, u, v));
        }
    }
    let (face, t, u, v) = best?;
    let [a, b, c] = faces[face].nodes.map(|n| node_point(x, n));
    let point = [0, 1, 2].map(|k| origin[k] + t * dir[k]);
    let flat = normalize(cross(sub(b, a), sub(c, a)));
    let normal = match normals.and_then(|n| n.get(face)) {
        Some(cn) => {
            let w = [1.0 - u - v, u, v];
            let s = [0, 1, 2].map(|k| (0..3).map(|j| w[j] * f64::from(cn[j][k])).sum::<f64>());
            if dot(s, s) > 1e-12 { normalize(s) } else { flat }
        }
        None => flat,
    };
    Some(Hit { face, t, point, normal })
}

pub(crate) fn sub(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [u[0] - v[0], u[1] - v[1], u[2] - v[2]]
}
pub(crate) fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
}
pub(crate) fn dot(u: [f64; 3], v: [f64; 3]) -> f64 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}
pub(crate) fn normalize(u: [f64; 3]) -> [f64; 3] {
    let l = dot(u, u).sqrt();
    if l > 0.0 { u.map(|x| x / l) } else { u }
}

/// Moller-Trumbore: the ray parameter and the barycentric (u, v) of `b` and `c` at the hit.
fn ray_triangle(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<(f64, f64, f64)> {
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
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some((t, u, v))
}

/// Smooth-shading normals: for each face, its three corners' unit normals, each the
/// area-weighted mean of the normals of the faces around that corner's node that turn less than
/// `crease_deg` from this face. Edges sharper than that (a box's, a clipping plane's cut
/// against the outer surface) stay sharp.
pub fn corner_normals(x: &[f64], faces: &[Face], crease_deg: f64) -> Vec<[[f32; 3]; 3]> {
    let crease_cos = crease_deg.to_radians().cos();
    // Area-weighted (unnormalised) and unit face normals.
    let weighted: Vec<[f64; 3]> = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.nodes.map(|n| node_point(x, n));
            cross(sub(b, a), sub(c, a))
        })
        .collect();
    let unit: Vec<[f64; 3]> = weighted.iter().map(|&n| normalize(n)).collect();
    // Faces around each node (compressed rows).
    let nodes = x.len() / 3;
    let mut start = vec![0u32; nodes + 1];
    for f in faces {
        for &n in &f.nodes {
            start[n as usize + 1] += 1;
        }
    }
    for i in 0..nodes {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut around = vec![0u32; start[nodes] as usize];
    for (i, f) in faces.iter().enumerate() {
        for &n in &f.nodes {
            around[fill[n as usize] as usize] = i as u32;
            fill[n as usize] += 1;
        }
    }
    faces
        .iter()
        .enumerate()
        .map(|(i, f)| {
            f.nodes.map(|n| {
                let mut s = [0.0; 3];
                for &g in &around[start[n as usize] as usize..start[n as usize + 1] as usize] {
                    if dot(unit[i], unit[g as usize]) >= crease_cos {
                        s = [0, 1, 2].map(|k| s[k] + weighted[g as usize][k]);
                    }
                }
                normalize(s).map(|v| v as f32)
            })
        })
        .collect()
}

/// Whether `p` lies in one of the tetrahedra at positions `x` (corners on the surface count).
pub fn inside_tets(x: &[f64], tets: &[[u32; 4]], keep: impl Fn(usize) -> bool, p: [f64; 3]) -> bool {
    tets.iter().enumerate().any(|(t, n)| {
        if !keep(t) {
            return false;
        }
        let [a, b, c, d] = n.map(|i| node_point(x, i));
        let lo = [0, 1, 2].map(|k| a[k].min(b[k]).min(c[k]).min(d[k]));
        let hi = [0, 1, 2].map(|k| a[k].max(b[k]).max(c[k]).max(d[k]));
        if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
            return false;
        }
        let vol = fissure::mesh::signed_volume;
        let v = vol(a, b, c, d);
        let eps = -1e-12 * v.abs();
        let s = [vol(p, b, c, d), vol(a, p, c, d), vol(a, b, p, d), vol(a, b, c, p)];
        s.iter().all(|&w| if v > 0.0 { w >= eps } else { w <= -eps })
    })
}

/// Whether the screen point `p` is inside the polygon `poly` (even-odd rule).
pub fn inside_polygon(p: [f32; 2], poly: &[[f32; 2]]) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// The tetrahedra joined to `seed` through shared faces, among those `keep` accepts (a region's
/// connected piece: `keep` is "shown and of the seed's region"). Sorted.
pub fn connected_tets(tets: &[[u32; 4]], seed: u32, keep: impl Fn(usize) -> bool) -> Vec<u32> {
    let mut by_face: std::collections::HashMap<[u32; 3], [u32; 2]> = std::collections::HashMap::new();
    for (t, n) in tets.iter().enumerate().filter(|(t, _)| keep(*t)) {
        let [a, b, c, d] = *n;
        for mut f in [[b, c, d], [a, c, d], [a, b, d], [a, b, c]] {
            f.sort_unstable();
            by_face.entry(f).and_modify(|e| e[1] = t as u32).or_insert([t as u32, u32::MAX]);
        }
    }
    let mut seen = vec![false; tets.len()];
    if !keep(seed as usize) {
        return Vec::new();
    }
    let mut stack = vec![seed];
    seen[seed as usize] = true;
    while let Some(t) = stack.pop() {
        let [a, b, c, d] = tets[t as usize];
        for mut f in [[b, c, d], [a, c, d], [a, b, d], [a, b, c]] {
            f.sort_unstable();
            if let Some(pair) = by_face.get(&f) {
                for &o in pair {
                    if o != u32::MAX && !seen[o as usize] {
                        seen[o as usize] = true;
                        stack.push(o);
                    }
                }
            }
        }
    }
    (0..tets.len() as u32).filter(|&t| seen[t as usize]).collect()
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
