//! The small 3-vector helpers, signed volumes and exact orientation predicates shared by the
//! checks, the spatial grid, meshing and [`crate::Surface`].
//!
//! Each function keeps the exact floating-point operation order of the copy it replaced, so
//! results are bit-for-bit what they were. Where two former copies computed the same quantity
//! in a different order (the volume of a tetrahedron as a dot of a cross product in meshing,
//! [`tet_signed_volume`], or as an expanded determinant in the checks and
//! [`crate::Surface::signed_volume`], [`det3`]), both are kept: they can disagree in the sign of
//! a zero result, and callers sum them.

/// `a - b`.
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a + s d`.
pub(crate) fn axpy(a: [f64; 3], s: f64, d: [f64; 3]) -> [f64; 3] {
    [a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]]
}

/// The point a fraction `t` of the way from `a` to `b`: `a + t (b - a)`.
pub(crate) fn lerp(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [0, 1, 2].map(|k| a[k] + t * (b[k] - a[k]))
}

/// `a x b`.
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `a . b`.
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `|a|^2` (the same operations as `dot(a, a)`).
pub(crate) fn norm2(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

/// `|a|`.
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// The determinant of the rows `a`, `b`, `c`, expanded along `a`:
/// `a0 (b1 c2 - b2 c1) - a1 (b0 c2 - b2 c0) + a2 (b0 c1 - b1 c0)`.
pub(crate) fn det3(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
}

/// Signed volume of the tetrahedron `p`: `(p1 - p0) . ((p2 - p0) x (p3 - p0)) / 6`, positive
/// when `p3` lies on the side of the plane `p0 p1 p2` from which those three turn
/// counter-clockwise (meshing's form of the product).
pub(crate) fn tet_signed_volume(p: [[f64; 3]; 4]) -> f64 {
    dot(sub(p[1], p[0]), cross(sub(p[2], p[0]), sub(p[3], p[0]))) / 6.0
}

/// Signed volume of the tetrahedron from `o` to the triangle `p`: `det(a - o, b - o, c - o) / 6`
/// ([`det3`]; the surface checks' convention, which sums to the enclosed volume over a closed
/// outward surface).
pub(crate) fn cone_signed_volume(p: &[[f64; 3]; 3], o: [f64; 3]) -> f64 {
    let [a, b, c] = p.map(|q| sub(q, o));
    det3(a, b, c) / 6.0
}

/// Signed volume enclosed by the triangles `tris` of `vertices`, measured from the origin:
/// the sum of `det(a, b, c) / 6` (positive for an outward-oriented closed surface).
pub(crate) fn enclosed_signed_volume(vertices: &[[f64; 3]], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            det3(a, b, c) / 6.0
        })
        .sum()
}

/// Signed volume measured from the centre of the triangles' bounding box (the same as from the
/// origin for a closed surface, with less cancellation far from it).
pub(crate) fn enclosed_signed_volume_about_centre(vertices: &[[f64; 3]], tris: &[[u32; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in tris.iter().flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(vertices[i as usize][k]);
            hi[k] = hi[k].max(vertices[i as usize][k]);
        }
    }
    let o = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    tris.iter().map(|t| cone_signed_volume(&t.map(|i| vertices[i as usize]), o)).sum()
}

/// Exact orientation of `d` against the plane through `a`, `b`, `c` (the `robust` crate's
/// adaptive predicate): positive when `d` lies below it, seen with `a`, `b`, `c`
/// counter-clockwise from above; zero when coplanar.
pub(crate) fn orient3d(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let p = |q: [f64; 3]| robust::Coord3D { x: q[0], y: q[1], z: q[2] };
    robust::orient3d(p(a), p(b), p(c), p(d))
}

/// Exact orientation of the 2D points `a`, `b`, `c`: positive when they turn counter-clockwise,
/// zero when collinear.
pub(crate) fn orient2d(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let p = |q: [f64; 2]| robust::Coord { x: q[0], y: q[1] };
    robust::orient2d(p(a), p(b), p(c))
}

/// Axis-aligned bounds `(min, max)` of `points` (infinite for none).
pub(crate) fn bounds(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}
