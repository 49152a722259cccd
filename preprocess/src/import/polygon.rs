//! Splitting a file's polygons into triangles by ear clipping, so that a concave face (an
//! L-shaped or notched polygon) gives triangles inside it. A fan from the first corner, which
//! the readers used before, covers the outside of a concave polygon and folds the surface.
//!
//! The polygon is projected onto the plane of its Newell normal (robust for non-planar and
//! nearly degenerate polygons), then ears are clipped in 2-D: a convex corner whose triangle
//! holds no other corner. A polygon that has no ear left before it is done crosses itself: an
//! error, the caller names the face. A polygon with no area (collinear corners) or a repeated
//! corner is split into the fan as before: its triangles are degenerate, and the surface check
//! counts and repairs them like any other degenerate triangle.

/// Triangles of the polygon `face` (indices into `vertices`, in the file's winding), wound as
/// the polygon is. Triangles and convex polygons come out as a fan from the first corner, the
/// same triangles as before. `Err` says why a polygon cannot be split.
pub fn triangulate(vertices: &[[f64; 3]], face: &[u32]) -> Result<Vec<[u32; 3]>, String> {
    let k = face.len();
    if k < 3 {
        return Err(format!("{k} corners: a face needs at least 3"));
    }
    if k == 3 {
        return Ok(vec![[face[0], face[1], face[2]]]);
    }
    let fan = || (1..k - 1).map(|i| [face[0], face[i], face[i + 1]]).collect::<Vec<_>>();
    if (1..k).any(|i| face[..i].contains(&face[i])) {
        return Ok(fan());
    }
    let p: Vec<[f64; 3]> = face.iter().map(|&i| vertices[i as usize]).collect();
    // Newell's normal: twice the vector area of the polygon.
    let mut n = [0.0; 3];
    for i in 0..k {
        let (a, b) = (p[i], p[(i + 1) % k]);
        n[0] += (a[1] - b[1]) * (a[2] + b[2]);
        n[1] += (a[2] - b[2]) * (a[0] + b[0]);
        n[2] += (a[0] - b[0]) * (a[1] + b[1]);
    }
    // Drop the normal's largest axis: the projection keeps the polygon's orientation when the
    // remaining axes are taken in cyclic order (x, y, z) -> the next two.
    let axis = (0..3).max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(2);
    let perimeter: f64 =
        (0..k).map(|i| (0..3).map(|c| (p[(i + 1) % k][c] - p[i][c]).powi(2)).sum::<f64>().sqrt()).sum();
    if !(n[axis].abs() > 1e-12 * perimeter * perimeter) {
        return Ok(fan());
    }
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let sign = n[axis].signum();
    // 2-D corners, counter-clockwise.
    let q: Vec<[f64; 2]> = p.iter().map(|x| [x[u], sign * x[v]]).collect();
    let cross = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    // Convex: every turn to the left, and once around (a star polygon turns left at every
    // corner too, but goes around twice).
    let turn = |i: usize| {
        let (a, b, c) = (q[i], q[(i + 1) % k], q[(i + 2) % k]);
        let (e, f) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
        (e[0] * f[1] - e[1] * f[0]).atan2(e[0] * f[0] + e[1] * f[1])
    };
    let turning: f64 = (0..k).map(turn).sum();
    let convex_fan = (0..k).all(|i| cross(q[i], q[(i + 1) % k], q[(i + 2) % k]) > 0.0)
        && (turning - std::f64::consts::TAU).abs() < 1e-6;
    if convex_fan {
        return Ok(fan());
    }
    // Two edges that are not neighbours crossing: no triangulation of the polygon's inside
    // exists (ear clipping would return triangles anyway).
    for i in 0..k {
        for j in i + 2..k {
            if i == 0 && j == k - 1 {
                continue;
            }
            let (a, b, c, d) = (q[i], q[(i + 1) % k], q[j], q[(j + 1) % k]);
            let (d1, d2) = (cross(a, b, c), cross(a, b, d));
            let (d3, d4) = (cross(c, d, a), cross(c, d, b));
            if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                return Err(format!("edges {i} and {j} cross: the polygon crosses itself"));
            }
        }
    }
    let mut left: Vec<usize> = (0..k).collect();
    let mut out = Vec::with_capacity(k - 2);
    let scale = q.iter().fold(0.0f64, |m, c| m.max(c[0].abs()).max(c[1].abs())).max(f64::MIN_POSITIVE);
    let eps = 1e-14 * scale * scale;
    while left.len() > 3 {
        let m = left.len();
        let ear = (0..m).find(|&i| {
            let (a, b, c) = (left[(i + m - 1) % m], left[i], left[(i + 1) % m]);
            if cross(q[a], q[b], q[c]) <= eps {
                return false; // reflex or flat corner
            }
            // No other remaining corner inside (or on) the candidate triangle.
            left.iter().all(|&j| {
                j == a
                    || j == b
                    || j == c
                    || !(cross(q[a], q[b], q[j]) >= -eps
                        && cross(q[b], q[c], q[j]) >= -eps
                        && cross(q[c], q[a], q[j]) >= -eps)
            })
        });
        let Some(i) = ear else {
            return Err(format!(
                "no corner can be cut off with {} of its {k} corners left: the polygon crosses itself",
                left.len()
            ));
        };
        let (a, b, c) = (left[(i + m - 1) % m], left[i], left[(i + 1) % m]);
        out.push([face[a], face[b], face[c]]);
        left.remove(i);
    }
    out.push([face[left[0]], face[left[1]], face[left[2]]]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Twice the signed area of a 2-D triangle in the z = 0 plane.
    fn area2(v: &[[f64; 3]], t: [u32; 3]) -> f64 {
        let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    }

    #[test]
    fn a_notched_pentagon_is_split_inside_itself() {
        // (0,10) (5,3) (10,10) (10,0) (0,0), clockwise seen from +z: the notch at (5,3) is
        // outside; a fan from the first corner would cover it.
        let v = [[0.0, 10.0, 0.0], [5.0, 3.0, 0.0], [10.0, 10.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let t = triangulate(&v, &[0, 1, 2, 3, 4]).expect("splits");
        assert_eq!(t.len(), 3);
        // Every triangle wound as the polygon (clockwise: negative area) and the areas add up to
        // the polygon's: 100 - the notch (10 x 7 / 2 = 35) = 65.
        assert!(t.iter().all(|&x| area2(&v, x) < 0.0), "{t:?}");
        let total: f64 = t.iter().map(|&x| -area2(&v, x) / 2.0).sum();
        assert!((total - 65.0).abs() < 1e-12, "{total}");
        // The fan's first triangle (0, 1, 2) is the notch itself: not among them.
        assert!(!t.contains(&[0, 1, 2]));
    }

    #[test]
    fn convex_polygons_keep_the_fan() {
        let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        assert_eq!(triangulate(&v, &[0, 1, 2, 3]).expect("quad"), vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn an_l_shape_in_a_tilted_plane_covers_its_area() {
        // An L of area 3 in the plane x = y, corners counter-clockwise seen along (1, -1, 0).
        let l2 = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let v: Vec<[f64; 3]> = l2.iter().map(|p| [s * p[0], s * p[0], p[1]]).collect();
        let face: Vec<u32> = (0..6).collect();
        let t = triangulate(&v, &face).expect("splits");
        assert_eq!(t.len(), 4);
        let area = |t: [u32; 3]| {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            let (e, f) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
            let x = [e[1] * f[2] - e[2] * f[1], e[2] * f[0] - e[0] * f[2], e[0] * f[1] - e[1] * f[0]];
            (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() / 2.0
        };
        let total: f64 = t.iter().map(|&x| area(x)).sum();
        assert!((total - 3.0).abs() < 1e-12, "{total}");
    }

    #[test]
    fn a_polygon_that_crosses_itself_is_refused_and_flat_ones_keep_the_fan() {
        // A pentagram's corners in star order: it has area, and no ear is free of other corners.
        let v: Vec<[f64; 3]> = (0..5)
            .map(|i| {
                let a = std::f64::consts::TAU * (2 * i) as f64 / 5.0;
                [a.cos(), a.sin(), 0.0]
            })
            .collect();
        let e = triangulate(&v, &[0, 1, 2, 3, 4]).expect_err("self-crossing");
        assert!(e.contains("crosses itself"), "{e}");
        // Collinear corners, a repeated corner: the fan (degenerate triangles, as before).
        let line = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]];
        assert_eq!(triangulate(&line, &[0, 1, 2, 3]).expect("fan"), vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(triangulate(&line, &[0, 1, 1, 2]).expect("fan"), vec![[0, 1, 1], [0, 1, 2]]);
    }
}
