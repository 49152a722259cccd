//! Inside/outside of arbitrary points against a closed triangle surface, by winding number.
//!
//! The winding number at a point is the signed count of the surface's crossings below it on the
//! vertical line through it (a ray cast straight down): +1 for a crossing whose triangle faces
//! down (where the line, going up, enters the volume), -1 for one facing up. Points with a
//! non-zero winding number are inside: self-touching and self-overlapping surfaces give the
//! union of what they enclose, and an inward-oriented surface the same as an outward one.
//!
//! Triangles are binned in an xy grid, so a query tests only the few triangles over its column.
//! Two tricks make the count exact in practice: every query is moved by a fixed offset of a few
//! 1e-9 of the surface's size (so that lattice points and axis-aligned surfaces, which share
//! coordinates, never meet exactly), and the edge functions are evaluated with each triangle's
//! corners in increasing vertex order, so that an edge shared by two triangles gives exactly
//! opposite signs in both: a point is never counted twice, nor lost, on a shared edge.
//! [`crate::stuffing`] classifies its lattice with this same code, column by column.
//!
//! An open surface (an edge used by one face: a scan with holes) has no integer winding number
//! worth the name: a column through a hole counts one crossing too few, and everything above or
//! below it would be inside. For such a surface every query is answered by the generalised
//! winding number instead ([`crate::winding`]), thresholded at 1/2 in magnitude: the shape the
//! surface nearly encloses, its holes closed smoothly.

use crate::Surface;
use crate::winding::{WindingTree, open_edges};

/// Winding-number inside test for points against one surface; see the [module](self) docs.
#[derive(Clone, Debug)]
pub struct InsideTest {
    lo: [f64; 2],
    bin: f64,
    dims: [usize; 2],
    /// Bin `b` holds `items[start[b]..start[b + 1]]`, by increasing lowest height.
    start: Vec<u32>,
    items: Vec<Item>,
    tris: Vec<Projected>,
    jitter: [f64; 3],
    /// For an open surface: the generalised winding number, which answers every query.
    open: Option<WindingTree>,
}

/// A triangle in a bin, with its bounds (rounded outward) to reject it without reading it.
#[derive(Clone, Copy, Debug)]
struct Item {
    /// x min, x max, y min, y max.
    bounds: [f32; 4],
    /// Lowest corner height.
    z_min: f32,
    /// Index into `tris`.
    tri: u32,
}

/// A triangle with a non-degenerate xy projection.
#[derive(Clone, Copy, Debug)]
struct Projected {
    /// Corners in increasing vertex index.
    p: [[f64; 3]; 3],
    /// Twice the signed xy area of the sorted corners.
    d: f64,
    /// Winding number change across it going up: +1 where its normal points down.
    step: i32,
}

fn orient(a: [f64; 3], b: [f64; 3], x: f64, y: f64) -> f64 {
    (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
}

impl Projected {
    /// Height of the triangle over `(x, y)`, if `(x, y)` is strictly inside its projection.
    #[inline]
    fn height(&self, x: f64, y: f64) -> Option<f64> {
        let [p0, p1, p2] = self.p;
        let (e01, e12, e20) = (orient(p0, p1, x, y), orient(p1, p2, x, y), -orient(p0, p2, x, y));
        let inside =
            if self.d > 0.0 { e01 > 0.0 && e12 > 0.0 && e20 > 0.0 } else { e01 < 0.0 && e12 < 0.0 && e20 < 0.0 };
        inside.then(|| (e12 * p0[2] + e20 * p1[2] + e01 * p2[2]) / self.d)
    }
}

impl InsideTest {
    /// Bins the triangles of `surface`. Triangles that name a vertex out of range or have a
    /// non-finite corner are left out, as are vertical ones (which no vertical line crosses).
    pub fn new(surface: &Surface) -> Self {
        let v = &surface.vertices;
        let mut tris = Vec::with_capacity(surface.triangles.len());
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        let mut extent = 0.0;
        for t in &surface.triangles {
            if t.iter().any(|&i| i as usize >= v.len()) {
                continue;
            }
            let mut s = *t;
            // Sort the corners by vertex index, counting swaps for the orientation.
            let mut flips = 0;
            for (a, b) in [(0, 1), (1, 2), (0, 1)] {
                if s[a] > s[b] {
                    s.swap(a, b);
                    flips += 1;
                }
            }
            let p = s.map(|i| v[i as usize]);
            if p.iter().flatten().any(|c| !c.is_finite()) {
                continue;
            }
            let d = orient(p[0], p[1], p[2][0], p[2][1]);
            if d == 0.0 {
                continue;
            }
            let up = (d > 0.0) == (flips % 2 == 0);
            for q in &p {
                for k in 0..3 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
            let ex = p.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max)
                - p.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min);
            let ey = p.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max)
                - p.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
            extent += ex.max(ey);
            tris.push(Projected { p, d, step: if up { -1 } else { 1 } });
        }
        if tris.is_empty() {
            return Self {
                lo: [0.0; 2],
                bin: 1.0,
                dims: [1, 1],
                start: vec![0, 0],
                items: Vec::new(),
                tris,
                jitter: [0.0; 3],
                open: None,
            };
        }
        let size = [hi[0] - lo[0], hi[1] - lo[1]];
        let diag = (size[0].powi(2) + size[1].powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
        // Bins about as wide as a triangle, and at most 4M of them.
        let mut bin = (extent / tris.len() as f64).max((size[0] * size[1] / 4.0e6).sqrt()).max(diag * 1e-6);
        if !bin.is_finite() || bin <= 0.0 {
            bin = 1.0;
        }
        let dims = [(size[0] / bin) as usize + 1, (size[1] / bin) as usize + 1];
        let cell = |x: f64, n: usize, l: f64| (((x - l) / bin).max(0.0) as usize).min(n - 1);
        let range = |t: &Projected, k: usize| {
            let (a, b) = t.p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| (a.min(q[k]), b.max(q[k])));
            (cell(a, dims[k], lo[k]), cell(b, dims[k], lo[k]))
        };
        let mut count = vec![0u32; dims[0] * dims[1] + 1];
        for t in &tris {
            let ((x0, x1), (y0, y1)) = (range(t, 0), range(t, 1));
            for j in y0..=y1 {
                for i in x0..=x1 {
                    count[i + dims[0] * j + 1] += 1;
                }
            }
        }
        for b in 1..count.len() {
            count[b] += count[b - 1];
        }
        let start = count;
        let mut fill = start.clone();
        let mut items = vec![Item { bounds: [0.0; 4], z_min: 0.0, tri: 0 }; start[start.len() - 1] as usize];
        for (n, t) in tris.iter().enumerate() {
            let ((x0, x1), (y0, y1)) = (range(t, 0), range(t, 1));
            let low = |k: usize| (t.p.iter().map(|q| q[k]).fold(f64::INFINITY, f64::min) as f32).next_down();
            let high = |k: usize| (t.p.iter().map(|q| q[k]).fold(f64::NEG_INFINITY, f64::max) as f32).next_up();
            let item = Item { bounds: [low(0), high(0), low(1), high(1)], z_min: low(2), tri: n as u32 };
            for j in y0..=y1 {
                for i in x0..=x1 {
                    let b = i + dims[0] * j;
                    items[fill[b] as usize] = item;
                    fill[b] += 1;
                }
            }
        }
        for b in 0..dims[0] * dims[1] {
            items[start[b] as usize..start[b + 1] as usize].sort_unstable_by(|a, b| a.z_min.total_cmp(&b.z_min));
        }
        let jitter = [diag * 3.141_592_653e-9, diag * 2.718_281_828e-9, diag * 1.414_213_562e-9];
        let open = (!open_edges(&surface.triangles).is_empty()).then(|| {
            WindingTree::new(
                surface
                    .triangles
                    .iter()
                    .filter(|t| t.iter().all(|&i| (i as usize) < v.len()))
                    .map(|t| t.map(|i| v[i as usize]))
                    .filter(|p| p.iter().flatten().all(|c| c.is_finite()))
                    .collect(),
            )
        });
        Self { lo: [lo[0], lo[1]], bin, dims, start, items, tris, jitter, open }
    }

    /// Whether the surface is open, so that queries use the generalised winding number.
    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// The generalised winding number of an open surface at `p` (offset as every query is),
    /// rounded to -1, 0 or 1 at the threshold 1/2.
    fn open_winding(tree: &WindingTree, p: [f64; 3]) -> i32 {
        let w = tree.at(p);
        if w >= 0.5 {
            1
        } else if w <= -0.5 {
            -1
        } else {
            0
        }
    }

    /// Whether `p` is inside (non-zero winding number).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        self.winding(p) != 0
    }

    /// Winding number of the surface at `p` (the signed count of crossings below it; for an open
    /// surface the generalised winding number rounded at 1/2).
    pub fn winding(&self, p: [f64; 3]) -> i32 {
        let (x, y, z) = (p[0] + self.jitter[0], p[1] + self.jitter[1], p[2] + self.jitter[2]);
        if let Some(tree) = &self.open {
            return Self::open_winding(tree, [x, y, z]);
        }
        let mut w = 0;
        for item in self.bin(x, y) {
            if item.z_min as f64 > z {
                // The rest of the bin lies above.
                break;
            }
            if let Some(t) = self.over(item, x, y)
                && t.height(x, y).is_some_and(|h| h < z)
            {
                w += t.step;
            }
        }
        w
    }

    /// The fixed offset added to every query point.
    pub(crate) fn jitter(&self) -> [f64; 3] {
        self.jitter
    }

    /// Winding numbers at the heights `zs` (ascending) on the vertical line through `(x, y)`,
    /// into `out` (as long as `zs`): the same numbers [`Self::winding`] gives at those points.
    pub(crate) fn column(&self, x: f64, y: f64, zs: &[f64], out: &mut [i32], crossings: &mut Vec<(f64, i32)>) {
        let (x, y) = (x + self.jitter[0], y + self.jitter[1]);
        if let Some(tree) = &self.open {
            for (o, &z) in out.iter_mut().zip(zs) {
                *o = Self::open_winding(tree, [x, y, z + self.jitter[2]]);
            }
            return;
        }
        crossings.clear();
        crossings.extend(
            self.bin(x, y)
                .iter()
                .filter_map(|item| self.over(item, x, y))
                .filter_map(|t| t.height(x, y).map(|h| (h, t.step))),
        );
        crossings.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let (mut w, mut k) = (0, 0);
        for (o, &z) in out.iter_mut().zip(zs) {
            let z = z + self.jitter[2];
            while k < crossings.len() && crossings[k].0 < z {
                w += crossings[k].1;
                k += 1;
            }
            *o = w;
        }
    }

    /// Where the vertical line through `(x, y)` is inside, between heights `z0` and `z1`, as
    /// intervals: between the surface's crossings (exact) for a closed surface, cells `h` high
    /// (the generalised winding number at their middles) for an open one.
    ///
    /// A line through a shared edge can lose a crossing (a point exactly on the edge is inside
    /// neither triangle); a closed surface's crossings then do not balance, and the line is moved
    /// a thousandth of `h` and measured again.
    fn inside_intervals(&self, x: f64, y: f64, z0: f64, z1: f64, h: f64, out: &mut Vec<(f64, f64)>) {
        out.clear();
        if self.open.is_some() {
            let n = ((z1 - z0) / h).ceil().max(0.0) as usize;
            let zs: Vec<f64> = (0..n).map(|k| z0 + (k as f64 + 0.5) * h).collect();
            let mut w = vec![0; n];
            self.column(x, y, &zs, &mut w, &mut Vec::new());
            out.extend(zs.iter().zip(&w).filter(|(_, w)| **w != 0).map(|(&z, _)| (z - 0.5 * h, z + 0.5 * h)));
            return;
        }
        for attempt in 0..4 {
            let nudge = attempt as f64 * 1e-3 * h;
            let (xj, yj) = (x + self.jitter[0] + nudge, y + self.jitter[1] + 0.618 * nudge);
            let mut crossings: Vec<(f64, i32)> = self
                .bin(xj, yj)
                .iter()
                .filter_map(|item| self.over(item, xj, yj))
                .filter_map(|t| t.height(xj, yj).map(|z| (z, t.step)))
                .collect();
            crossings.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            out.clear();
            let mut w = 0;
            let mut start = None;
            for (z, step) in crossings {
                let was = w != 0;
                w += step;
                match (was, w != 0) {
                    (false, true) => start = Some(z),
                    (true, false) => {
                        if let Some(s) = start.take() {
                            out.push((s.max(z0), z.min(z1)));
                        }
                    }
                    _ => {}
                }
            }
            if w == 0 {
                return;
            }
        }
    }

    /// The triangle of `item` if its bounds hold `(x, y)`.
    #[inline]
    fn over(&self, item: &Item, x: f64, y: f64) -> Option<&Projected> {
        let [x0, x1, y0, y1] = item.bounds.map(f64::from);
        (x >= x0 && x <= x1 && y >= y0 && y <= y1).then(|| &self.tris[item.tri as usize])
    }

    fn bin(&self, x: f64, y: f64) -> &[Item] {
        let (i, j) = ((x - self.lo[0]) / self.bin, (y - self.lo[1]) / self.bin);
        let b = if i >= 0.0 && j >= 0.0 && (i as usize) < self.dims[0] && (j as usize) < self.dims[1] {
            i as usize + self.dims[0] * j as usize
        } else {
            // An empty range.
            self.start.len() - 1
        };
        let (s, e) = (self.start[b] as usize, *self.start.get(b + 1).unwrap_or(&self.start[b]) as usize);
        &self.items[s..e]
    }
}

/// Per-thread scratch of [`volume_difference`]: the two columns' intervals and their ends.
type Scratch = (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(f64, usize, i32)>);

/// The volume inside `a` but not `b`, and inside `b` but not `a`, over the box `lo..hi`: by
/// vertical columns `h` apart (one per cell, across them), each measured exactly between the
/// surfaces' crossings (an open surface is sampled every `h` along the column). The two tell apart
/// what a net volume difference hides: a mesh whose boundary bridges a sulcus (volume outside
/// the surface) and cuts a thin gyrus (tissue missing) can have the surface's volume.
pub fn volume_difference(a: &InsideTest, b: &InsideTest, lo: [f64; 3], hi: [f64; 3], h: f64) -> (f64, f64) {
    let v = volume_difference_within(a, b, lo, hi, h, None);
    (v.a_only, v.b_only)
}

/// The volumes [`volume_difference_within`] measures.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VolumeDifference {
    /// Inside `a`, not `b`.
    pub a_only: f64,
    /// Inside `b`, not `a`.
    pub b_only: f64,
    /// Within the region: inside `a` not `b`, inside `b` not `a`, and inside `b` (zeros without
    /// a region).
    pub in_region: [f64; 3],
}

/// [`volume_difference`], and the same within `region` (tested at points `h` apart along each
/// column, so to the columns' sampling) with the volume of `b` there: what a graded mesh's finer
/// region adds to and misses of the surface, against the surface's own volume there.
pub fn volume_difference_within(
    a: &InsideTest,
    b: &InsideTest,
    lo: [f64; 3],
    hi: [f64; 3],
    h: f64,
    region: Option<&(dyn Fn([f64; 3]) -> bool + Sync)>,
) -> VolumeDifference {
    use rayon::prelude::*;
    let h = h.max(f64::MIN_POSITIVE);
    let n = [0, 1].map(|k| ((hi[k] - lo[k]) / h).ceil().max(1.0) as usize);
    (0..n[0] * n[1])
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(ia, ib, events): &mut Scratch, c| {
                // Off the cells' centres by fixed irrational shares, so that the columns do not
                // run along a lattice's planes or diagonals.
                let (x, y) = (
                    lo[0] + ((c % n[0]) as f64 + (std::f64::consts::SQRT_2 - 1.0)) * h,
                    lo[1] + ((c / n[0]) as f64 + std::f64::consts::FRAC_1_PI) * h,
                );
                a.inside_intervals(x, y, lo[2], hi[2], h, ia);
                b.inside_intervals(x, y, lo[2], hi[2], h, ib);
                events.clear();
                for (which, iv) in [(0usize, &*ia), (1, &*ib)] {
                    for &(s, e) in iv.iter().filter(|(s, e)| e > s) {
                        events.push((s, which, 1));
                        events.push((e, which, -1));
                    }
                }
                events.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
                let (mut depth, mut only, mut within) = ([0i32; 2], [0.0f64; 2], [0.0f64; 3]);
                let mut last = f64::NEG_INFINITY;
                for &(z, which, d) in events.iter() {
                    let class = if depth[0] > 0 && depth[1] == 0 {
                        Some(0)
                    } else if depth[1] > 0 && depth[0] == 0 {
                        Some(1)
                    } else {
                        None
                    };
                    if let Some(k) = class {
                        only[k] += z - last;
                    }
                    if let Some(inside) = region.filter(|_| class.is_some() || depth[1] > 0) {
                        // The segment in steps of about h, each taken whole where its middle is
                        // in the region.
                        let steps = ((z - last) / h).ceil().max(1.0);
                        let dz = (z - last) / steps;
                        for s in 0..steps as usize {
                            if inside([x, y, last + (s as f64 + 0.5) * dz]) {
                                if let Some(k) = class {
                                    within[k] += dz;
                                }
                                if depth[1] > 0 {
                                    within[2] += dz;
                                }
                            }
                        }
                    }
                    depth[which] += d;
                    last = z;
                }
                let area = h * h;
                VolumeDifference { a_only: only[0] * area, b_only: only[1] * area, in_region: within.map(|v| v * area) }
            },
        )
        .reduce(VolumeDifference::default, |p, q| VolumeDifference {
            a_only: p.a_only + q.a_only,
            b_only: p.b_only + q.b_only,
            in_region: std::array::from_fn(|k| p.in_region[k] + q.in_region[k]),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_offset_cubes_differ_by_the_slabs_between_them() {
        let a = InsideTest::new(&cube(0.0, 1.0));
        let shifted = {
            let mut c = cube(0.0, 1.0);
            c.vertices.iter_mut().for_each(|p| p[0] += 0.25);
            c
        };
        let b = InsideTest::new(&shifted);
        let (a_only, b_only) = volume_difference(&a, &b, [-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 0.05);
        assert!((a_only - 0.25).abs() < 1e-9 && (b_only - 0.25).abs() < 1e-9, "{a_only}, {b_only}");
        // Against itself: nothing.
        let (x, y) = volume_difference(&a, &a, [-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 0.05);
        assert!(x.abs() < 1e-12 && y.abs() < 1e-12, "{x}, {y}");
        // Within x < 0.5: the slab a adds (x in 0..0.25), none of the one b adds (x in
        // 1..1.25), and b's quarter there (x in 0.25..0.5); within z < 0.5 (tested along the
        // columns): half of each slab and half of b.
        let lo_x = |p: [f64; 3]| p[0] < 0.5;
        let v = volume_difference_within(&a, &b, [-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 0.05, Some(&lo_x));
        assert!((v.a_only - 0.25).abs() < 1e-9 && (v.b_only - 0.25).abs() < 1e-9, "{v:?}");
        let [ra, rb, rv] = v.in_region;
        assert!((ra - 0.25).abs() < 1e-9 && rb.abs() < 1e-12 && (rv - 0.25).abs() < 1e-9, "{v:?}");
        let lo_z = |p: [f64; 3]| p[2] < 0.5;
        let v = volume_difference_within(&a, &b, [-0.5, -0.5, -0.5], [1.5, 1.5, 1.5], 0.05, Some(&lo_z));
        let [ra, rb, rv] = v.in_region;
        assert!((ra - 0.125).abs() < 1e-3 && (rb - 0.125).abs() < 1e-3 && (rv - 0.5).abs() < 2e-3, "{v:?}");
        assert_eq!(volume_difference_within(&a, &b, [-0.5; 3], [1.5; 3], 0.05, None).in_region, [0.0; 3]);
    }

    fn cube(lo: f64, hi: f64) -> Surface {
        let vertices = (0..8)
            .map(|i| {
                [if i & 1 == 0 { lo } else { hi }, if i & 2 == 0 { lo } else { hi }, if i & 4 == 0 { lo } else { hi }]
            })
            .collect();
        // Outward quads as pairs of triangles.
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Surface { vertices, triangles }
    }

    #[test]
    fn cube_points_on_its_edges_and_grid_lines_classify_consistently() {
        let s = cube(0.0, 1.0);
        assert!(s.signed_volume() > 0.0);
        let t = InsideTest::new(&s);
        // Points through the diagonal edges of the faces' triangulation, and the cube's own edges.
        for i in 0..=20 {
            for j in 0..=20 {
                let (x, y) = (i as f64 / 20.0, j as f64 / 20.0);
                let expect = |z: f64| (0.0..1.0).contains(&x) && (0.0..1.0).contains(&y) && z > 0.0 && z < 1.0;
                for z in [-0.5, 0.25, 0.5, 0.999, 1.5] {
                    // Points exactly on the boundary are either; strictly inside and outside must match.
                    let on = x == 0.0 || x == 1.0 || y == 0.0 || y == 1.0;
                    if !on {
                        assert_eq!(t.contains([x, y, z]), expect(z), "({x}, {y}, {z})");
                    }
                }
            }
        }
        let mut flipped = s.clone();
        for tri in &mut flipped.triangles {
            tri.swap(1, 2);
        }
        let f = InsideTest::new(&flipped);
        assert_eq!(t.winding([0.5, 0.5, 0.5]), 1);
        assert_eq!(f.winding([0.5, 0.5, 0.5]), -1);
        assert!(f.contains([0.3, 0.6, 0.7]) && !f.contains([1.3, 0.6, 0.7]));
        // Nested cubes with the same orientation: winding 2 in the inner one, still inside.
        let mut two = s.clone();
        let inner = cube(0.25, 0.75);
        let off = two.vertices.len() as u32;
        two.vertices.extend(inner.vertices);
        two.triangles.extend(inner.triangles.iter().map(|t| t.map(|v| v + off)));
        let n = InsideTest::new(&two);
        assert_eq!(n.winding([0.5, 0.5, 0.5]), 2);
        assert_eq!(n.winding([0.1, 0.5, 0.5]), 1);
        assert!(!n.contains([0.5, 0.5, 1.2]));
    }

    #[test]
    fn empty_and_degenerate_surfaces_contain_nothing() {
        let t = InsideTest::new(&Surface::default());
        assert!(!t.contains([0.0, 0.0, 0.0]));
        let bad = Surface { vertices: vec![[0.0; 3], [f64::NAN, 0.0, 0.0]], triangles: vec![[0, 1, 5], [0, 1, 1]] };
        assert!(!InsideTest::new(&bad).contains([0.0, 0.0, 1.0]));
    }
}
