//! A uniform 3D grid of triangles: segment crossings (for the cut points of isosurface
//! stuffing) and point-to-surface distances (for the boundary report).

use crate::geometry::{axpy, dot, orient3d, sub};

type Tri = [[f64; 3]; 3];

/// The point of triangle `t` closest to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(p: [f64; 3], t: &Tri) -> [f64; 3] {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return axpy(a, d1 / (d1 - d3), ab);
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return axpy(a, d2 / (d2 - d6), ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return axpy(b, (d4 - d3) / ((d4 - d3) + (d5 - d6)), sub(c, b));
    }
    let s = 1.0 / (va + vb + vc);
    axpy(axpy(a, vb * s, ab), vc * s, ac)
}

/// Triangles binned in cubic cells of one size.
pub(crate) struct TriangleGrid {
    lo: [f64; 3],
    bin: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
    tris: Vec<Tri>,
    /// A bounding sphere (centroid, radius) of each triangle, to skip far ones cheaply.
    spheres: Vec<([f64; 3], f64)>,
}

/// At most this many cells, and at most [`CELLS_PER_TRIANGLE`] per triangle (plus a few); the
/// cell size grows to fit.
const MAX_GRID_CELLS: f64 = 16.0e6;

/// A grid's cells per triangle at most: without it a few triangles spread over a large box took
/// the box's cells at the asked size, and a label volume of random labels (32,000 label pairs,
/// one grid each, over a 48^3 volume of 110 KB) ran out of memory past 5.8 GB.
const CELLS_PER_TRIANGLE: f64 = 32.0;

impl TriangleGrid {
    /// Bins `tris` (finite corners) in cells of about `bin`.
    pub fn new(tris: Vec<Tri>, bin: f64) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in tris.iter().flatten() {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if tris.is_empty() {
            return Self {
                lo: [0.0; 3],
                bin: 1.0,
                dims: [1; 3],
                start: vec![0, 0],
                items: Vec::new(),
                tris,
                spheres: Vec::new(),
            };
        }
        let size = [0, 1, 2].map(|k| hi[k] - lo[k]);
        let mut bin = bin.max(1e-9 * size.iter().fold(0.0f64, |m, &s| m.max(s)));
        if !bin.is_finite() || bin <= 0.0 {
            bin = 1.0;
        }
        let cells = |b: f64| size.iter().map(|&s| (s / b).floor() + 1.0).product::<f64>();
        let max_cells = MAX_GRID_CELLS.min(64.0 + CELLS_PER_TRIANGLE * tris.len() as f64);
        while cells(bin) > max_cells {
            bin *= 1.25;
        }
        let dims = size.map(|s| (s / bin) as usize + 1);
        let spheres = tris
            .iter()
            .map(|t| {
                let c = [0, 1, 2].map(|k| (t[0][k] + t[1][k] + t[2][k]) / 3.0);
                (c, t.iter().map(|&p| dot(sub(p, c), sub(p, c))).fold(0.0, f64::max).sqrt())
            })
            .collect();
        let mut grid = Self { lo, bin, dims, start: Vec::new(), items: Vec::new(), tris, spheres };
        let mut count = vec![0u32; dims[0] * dims[1] * dims[2] + 1];
        for t in &grid.tris {
            let (a, b) = grid.cell_range(t);
            grid.for_cells(a, b, |c| count[c + 1] += 1);
        }
        for c in 1..count.len() {
            count[c] += count[c - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; count[count.len() - 1] as usize];
        for (n, t) in grid.tris.iter().enumerate() {
            let (a, b) = grid.cell_range(t);
            grid.for_cells(a, b, |c| {
                items[fill[c] as usize] = n as u32;
                fill[c] += 1;
            });
        }
        grid.start = count;
        grid.items = items;
        grid
    }

    fn cell(&self, p: [f64; 3]) -> [usize; 3] {
        [0, 1, 2].map(|k| (((p[k] - self.lo[k]) / self.bin).max(0.0) as usize).min(self.dims[k] - 1))
    }

    fn cell_range(&self, t: &Tri) -> ([usize; 3], [usize; 3]) {
        let lo = [0, 1, 2].map(|k| t[0][k].min(t[1][k]).min(t[2][k]));
        let hi = [0, 1, 2].map(|k| t[0][k].max(t[1][k]).max(t[2][k]));
        (self.cell(lo), self.cell(hi))
    }

    fn for_cells(&self, a: [usize; 3], b: [usize; 3], mut f: impl FnMut(usize)) {
        for k in a[2]..=b[2] {
            for j in a[1]..=b[1] {
                for i in a[0]..=b[0] {
                    f(i + self.dims[0] * (j + self.dims[1] * k));
                }
            }
        }
    }

    fn cell_items(&self, c: usize) -> &[u32] {
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }

    /// The crossings of the segment `a`-`b` with the triangles, as (parameter along the
    /// segment, winding number change going from `a` to `b`: +1 through a triangle facing `a`),
    /// sorted by parameter. Exact orientation tests decide what crosses, so a segment next to an
    /// edge shared by two triangles crosses exactly one of them (one exactly through an edge
    /// crosses neither: callers offset their queries so that this does not happen).
    pub fn crossings(&self, a: [f64; 3], b: [f64; 3], out: &mut Vec<(f64, i32, u32)>) {
        out.clear();
        let lo = [0, 1, 2].map(|k| a[k].min(b[k]));
        let hi = [0, 1, 2].map(|k| a[k].max(b[k]));
        self.for_cells(self.cell(lo), self.cell(hi), |c| {
            for &n in self.cell_items(c) {
                let t = &self.tris[n as usize];
                if (0..3).any(|k| t.iter().all(|p| p[k] < lo[k]) || t.iter().all(|p| p[k] > hi[k])) {
                    continue;
                }
                let (oa, ob) = (orient3d(t[0], t[1], t[2], a), orient3d(t[0], t[1], t[2], b));
                if oa == 0.0 || ob == 0.0 || (oa > 0.0) == (ob > 0.0) {
                    continue;
                }
                let e = [orient3d(a, b, t[0], t[1]), orient3d(a, b, t[1], t[2]), orient3d(a, b, t[2], t[0])];
                if e.iter().all(|&x| x > 0.0) || e.iter().all(|&x| x < 0.0) {
                    // orient3d > 0: `a` is behind the triangle (inside, for an outward surface).
                    out.push((oa / (oa - ob), if oa > 0.0 { -1 } else { 1 }, n));
                }
            }
        });
        // A triangle that spans several cells is found once per cell.
        out.sort_unstable_by_key(|c| c.2);
        out.dedup_by_key(|c| c.2);
        out.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
    }

    /// Distance from `p` to the nearest triangle (infinite when there are none).
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        self.closest(p).0
    }

    /// Distance from `p` to the nearest triangle and that triangle's index (infinite and
    /// `u32::MAX` when there are none).
    pub fn closest(&self, p: [f64; 3]) -> (f64, u32) {
        if self.tris.is_empty() {
            return (f64::INFINITY, u32::MAX);
        }
        let c = self.cell(p).map(|x| x as i64);
        let dims = self.dims.map(|x| x as i64);
        let mut best = (f64::INFINITY, u32::MAX);
        let visit = |i: i64, j: i64, k: i64, best: &mut (f64, u32)| {
            if i < 0 || j < 0 || k < 0 || i >= dims[0] || j >= dims[1] || k >= dims[2] {
                return;
            }
            for &n in self.cell_items((i + dims[0] * (j + dims[1] * k)) as usize) {
                let (c, r) = self.spheres[n as usize];
                let to_centre = dot(sub(p, c), sub(p, c)).sqrt();
                if to_centre > r && (to_centre - r).powi(2) >= best.0 {
                    continue;
                }
                let q = closest_on_triangle(p, &self.tris[n as usize]);
                let d2 = dot(sub(p, q), sub(p, q));
                if d2 < best.0 {
                    *best = (d2, n);
                }
            }
        };
        let rings = dims.iter().copied().max().unwrap_or(1);
        for r in 0..=rings {
            // The cells at Chebyshev distance exactly r from p's cell.
            for i in c[0] - r..=c[0] + r {
                for j in c[1] - r..=c[1] + r {
                    if (i - c[0]).abs() == r || (j - c[1]).abs() == r {
                        for k in c[2] - r..=c[2] + r {
                            visit(i, j, k, &mut best);
                        }
                    } else {
                        visit(i, j, c[2] - r, &mut best);
                        if r > 0 {
                            visit(i, j, c[2] + r, &mut best);
                        }
                    }
                }
            }
            // Cells further out lie beyond the faces of the cube of cells visited so far.
            let slack = (0..3)
                .map(|k| {
                    let low = self.lo[k] + (c[k] - r) as f64 * self.bin;
                    let high = self.lo[k] + (c[k] + r + 1) as f64 * self.bin;
                    (p[k] - low).min(high - p[k])
                })
                .fold(f64::INFINITY, f64::min);
            if best.0.sqrt() <= slack.max(0.0) || (0..3).all(|k| c[k] - r <= 0 && c[k] + r >= dims[k] - 1) {
                break;
            }
        }
        (best.0.sqrt(), best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_points_and_distances() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let q = closest_on_triangle([0.2, 0.2, 3.0], &t);
        assert!((q[0] - 0.2).abs() < 1e-15 && (q[1] - 0.2).abs() < 1e-15 && q[2] == 0.0);
        assert_eq!(closest_on_triangle([-1.0, -1.0, 0.0], &t), [0.0, 0.0, 0.0]);
        assert_eq!(closest_on_triangle([2.0, -1.0, 0.0], &t), [1.0, 0.0, 0.0]);
        let q = closest_on_triangle([1.0, 1.0, 0.0], &t);
        assert!((q[0] - 0.5).abs() < 1e-15 && (q[1] - 0.5).abs() < 1e-15);
        // A far point: the ring search must reach it.
        let far = [[10.0, 10.0, 10.0], [11.0, 10.0, 10.0], [10.0, 11.0, 10.0]];
        let g = TriangleGrid::new(vec![t, far], 0.1);
        // Two triangles get a few cells, not the box's 1.2 million at the size asked for.
        let cells = g.dims.iter().product::<usize>() as f64;
        assert!(cells <= 64.0 + 2.0 * CELLS_PER_TRIANGLE, "{:?}", g.dims);
        assert!((g.distance([0.2, 0.2, 0.5]) - 0.5).abs() < 1e-12);
        assert!((g.distance([10.2, 10.2, 9.0]) - 1.0).abs() < 1e-12);
        assert!((g.distance([5.0, 5.0, -4.0]) - 56.5f64.sqrt()).abs() < 1e-12);
        let mut x = Vec::new();
        // Up through the triangle (normal +z): leaving, -1.
        g.crossings([0.2, 0.2, -1.0], [0.2, 0.2, 1.0], &mut x);
        assert_eq!(x.len(), 1);
        assert!((x[0].0 - 0.5).abs() < 1e-15 && x[0].1 == -1);
        // Next to the shared edge of two triangles, on either side: one crossing, found once
        // although the triangles span several cells.
        let u = [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let g = TriangleGrid::new(vec![t, u], 0.3);
        for d in [1e-15, -1e-15] {
            g.crossings([0.5 + d, 0.5, 1.0], [0.5 + d, 0.5, -2.0], &mut x);
            assert_eq!(x.len(), 1);
            assert_eq!(x[0].1, 1);
        }
    }
}
