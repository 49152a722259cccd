//! Self-intersections: a bounding-volume hierarchy over the triangles, traversed against itself,
//! and an exact triangle-triangle test (adaptive orientation predicates) on the candidate pairs.
//! Pairs that share a vertex or an edge are tested for folds instead.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::tolerance::{RELATIVE_TOLERANCE, is_flat, tolerance};
use super::topology::repeats_index;
use crate::Surface;
use crate::geometry::{cross, norm2, orient2d, orient3d, sub};

/// Pairs of triangles that meet where they should not, as indices into `surface.triangles`
/// (each pair `(lower, higher)`, sorted).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SelfIntersections {
    /// Pairs that share no vertex and intersect or touch.
    pub pairs: Vec<(u32, u32)>,
    /// Pairs that share a vertex or an edge and also meet elsewhere (folded neighbours).
    pub folded: Vec<(u32, u32)>,
    /// Whether either search stopped at the cap (then each list holds `cap` pairs, and which
    /// ones depends on timing).
    pub capped: bool,
}

/// Finds self-intersections (at most `cap` of each kind); see [`SelfIntersections`]. Triangles
/// that are invalid or degenerate are skipped.
pub fn self_intersecting_pairs(surface: &Surface, cap: usize) -> SelfIntersections {
    let n = surface.vertices.len();
    let finite: Vec<bool> = surface.vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
    let tolerance = tolerance(&surface.vertices, &finite, RELATIVE_TOLERANCE);
    let ok = |t: &[u32; 3]| {
        t.iter().all(|&i| (i as usize) < n && finite[i as usize])
            && !repeats_index(t)
            && !is_flat(&t.map(|i| surface.vertices[i as usize]), tolerance)
    };
    let ids: Vec<u32> = (0..surface.triangles.len() as u32).filter(|&t| ok(&surface.triangles[t as usize])).collect();
    let tris: Vec<[u32; 3]> = ids.iter().map(|&t| surface.triangles[t as usize]).collect();
    let found = self_intersections(&surface.vertices, &tris, cap);
    let renumber = |list: Vec<(u32, u32)>| {
        let mut pairs: Vec<(u32, u32)> = list.into_iter().map(|(a, b)| (ids[a as usize], ids[b as usize])).collect();
        pairs.sort_unstable();
        pairs
    };
    SelfIntersections { pairs: renumber(found.pairs), folded: renumber(found.folded), capped: found.capped }
}

const LEAF_SIZE: usize = 4;
const PARALLEL_DEPTH: u32 = 10;

#[derive(Clone, Copy)]
struct BvhNode {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: range in `order`; inner: `start` is the left child, `end` the right child.
    start: u32,
    end: u32,
    leaf: bool,
}

struct Bvh {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
}

fn overlaps(alo: &[f64; 3], ahi: &[f64; 3], blo: &[f64; 3], bhi: &[f64; 3]) -> bool {
    (0..3).all(|k| alo[k] <= bhi[k] && blo[k] <= ahi[k])
}

impl Bvh {
    fn new(boxes: &[([f64; 3], [f64; 3])]) -> Self {
        let centre: Vec<[f64; 3]> = boxes.iter().map(|(lo, hi)| [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))).collect();
        let mut bvh = Self {
            nodes: Vec::with_capacity(2 * boxes.len() / LEAF_SIZE + 1),
            order: (0..boxes.len() as u32).collect(),
        };
        if !boxes.is_empty() {
            bvh.build(boxes, &centre, 0, boxes.len());
        }
        bvh
    }

    fn build(&mut self, boxes: &[([f64; 3], [f64; 3])], centre: &[[f64; 3]], start: usize, end: usize) -> u32 {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut clo = [f64::INFINITY; 3];
        let mut chi = [f64::NEG_INFINITY; 3];
        for &i in &self.order[start..end] {
            let (blo, bhi) = boxes[i as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(blo[k]);
                hi[k] = hi[k].max(bhi[k]);
                clo[k] = clo[k].min(centre[i as usize][k]);
                chi[k] = chi[k].max(centre[i as usize][k]);
            }
        }
        let id = self.nodes.len() as u32;
        self.nodes.push(BvhNode { lo, hi, start: start as u32, end: end as u32, leaf: true });
        if end - start <= LEAF_SIZE {
            return id;
        }
        let axis = (0..3).fold(0, |best, k| if chi[k] - clo[k] > chi[best] - clo[best] { k } else { best });
        let mid = (start + end) / 2;
        self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            centre[a as usize][axis].total_cmp(&centre[b as usize][axis])
        });
        let left = self.build(boxes, centre, start, mid);
        let right = self.build(boxes, centre, mid, end);
        self.nodes[id as usize] = BvhNode { lo, hi, start: left, end: right, leaf: false };
        id
    }
}

struct Search<'a> {
    vertices: &'a [[f64; 3]],
    tris: &'a [[u32; 3]],
    boxes: &'a [([f64; 3], [f64; 3])],
    bvh: &'a Bvh,
    found: Mutex<Vec<(u32, u32)>>,
    folded: Mutex<Vec<(u32, u32)>>,
    count: AtomicUsize,
    folded_count: AtomicUsize,
    cap: usize,
}

impl Search<'_> {
    fn full(&self) -> bool {
        self.count.load(Ordering::Relaxed) >= self.cap && self.folded_count.load(Ordering::Relaxed) >= self.cap
    }

    fn record(&self, list: &Mutex<Vec<(u32, u32)>>, count: &AtomicUsize, a: u32, b: u32) {
        if count.fetch_add(1, Ordering::Relaxed) < self.cap {
            list.lock().unwrap_or_else(|e| e.into_inner()).push((a.min(b), a.max(b)));
        }
    }

    fn test(&self, a: u32, b: u32) {
        let (ta, tb) = (self.tris[a as usize], self.tris[b as usize]);
        let shared = ta.iter().filter(|v| tb.contains(v)).count();
        if shared == 3 {
            return;
        }
        let (alo, ahi) = &self.boxes[a as usize];
        let (blo, bhi) = &self.boxes[b as usize];
        if !overlaps(alo, ahi, blo, bhi) {
            return;
        }
        if shared == 0 {
            let pa = ta.map(|i| self.vertices[i as usize]);
            let pb = tb.map(|i| self.vertices[i as usize]);
            if triangles_intersect(&pa, &pb) {
                self.record(&self.found, &self.count, a, b);
            }
        } else if neighbours_overlap(self.vertices, ta, tb) {
            self.record(&self.folded, &self.folded_count, a, b);
        }
    }

    fn leaf_items(&self, node: &BvhNode) -> &[u32] {
        &self.bvh.order[node.start as usize..node.end as usize]
    }

    fn within(&self, n: u32, depth: u32) {
        if self.full() {
            return;
        }
        let node = self.bvh.nodes[n as usize];
        if node.leaf {
            let items = self.leaf_items(&node);
            for (k, &a) in items.iter().enumerate() {
                for &b in &items[k + 1..] {
                    self.test(a, b);
                }
            }
            return;
        }
        if depth < PARALLEL_DEPTH {
            rayon::join(
                || rayon::join(|| self.within(node.start, depth + 1), || self.within(node.end, depth + 1)),
                || self.between(node.start, node.end, depth + 1),
            );
        } else {
            self.within(node.start, depth + 1);
            self.within(node.end, depth + 1);
            self.between(node.start, node.end, depth + 1);
        }
    }

    fn between(&self, a: u32, b: u32, depth: u32) {
        if self.full() {
            return;
        }
        let (na, nb) = (self.bvh.nodes[a as usize], self.bvh.nodes[b as usize]);
        if !overlaps(&na.lo, &na.hi, &nb.lo, &nb.hi) {
            return;
        }
        if na.leaf && nb.leaf {
            for &x in self.leaf_items(&na) {
                for &y in self.leaf_items(&nb) {
                    self.test(x, y);
                }
            }
            return;
        }
        let size = |n: &BvhNode| norm2(sub(n.hi, n.lo));
        let split_a = !na.leaf && (nb.leaf || size(&na) >= size(&nb));
        let ((a1, b1), (a2, b2)) = if split_a { ((na.start, b), (na.end, b)) } else { ((a, nb.start), (a, nb.end)) };
        if depth < PARALLEL_DEPTH {
            rayon::join(|| self.between(a1, b1, depth + 1), || self.between(a2, b2, depth + 1));
        } else {
            self.between(a1, b1, depth + 1);
            self.between(a2, b2, depth + 1);
        }
    }
}

/// Intersecting pairs among `tris` (all valid and non-degenerate), as indices into `tris`.
pub(super) fn self_intersections(vertices: &[[f64; 3]], tris: &[[u32; 3]], cap: usize) -> SelfIntersections {
    if cap == 0 || tris.len() < 2 {
        return SelfIntersections::default();
    }
    let boxes: Vec<([f64; 3], [f64; 3])> = tris
        .iter()
        .map(|t| {
            let p = t.map(|i| vertices[i as usize]);
            let lo = [0, 1, 2].map(|k| p[0][k].min(p[1][k]).min(p[2][k]));
            let hi = [0, 1, 2].map(|k| p[0][k].max(p[1][k]).max(p[2][k]));
            (lo, hi)
        })
        .collect();
    let bvh = Bvh::new(&boxes);
    let search = Search {
        vertices,
        tris,
        boxes: &boxes,
        bvh: &bvh,
        found: Mutex::new(Vec::new()),
        folded: Mutex::new(Vec::new()),
        count: AtomicUsize::new(0),
        folded_count: AtomicUsize::new(0),
        cap,
    };
    search.within(0, 0);
    let capped = search.count.load(Ordering::Relaxed) >= cap || search.folded_count.load(Ordering::Relaxed) >= cap;
    let take = |list: Mutex<Vec<(u32, u32)>>| {
        let mut pairs = list.into_inner().unwrap_or_else(|e| e.into_inner());
        pairs.sort_unstable();
        pairs
    };
    SelfIntersections { pairs: take(search.found), folded: take(search.folded), capped }
}

/// Two triangles that share one vertex or one edge meet somewhere else too: a fold. Sharing a
/// vertex v (not coplanar): the edge opposite v of one meets the other. Coplanar: the wedges at
/// v share a ray. Sharing an edge: they are coplanar and on the same side of it.
fn neighbours_overlap(vertices: &[[f64; 3]], ta: [u32; 3], tb: [u32; 3]) -> bool {
    let p = |i: u32| vertices[i as usize];
    let (pa, pb) = (ta.map(p), tb.map(p));
    let shared: Vec<u32> = ta.iter().copied().filter(|v| tb.contains(v)).collect();
    let others = |t: [u32; 3]| -> Vec<u32> { t.iter().copied().filter(|v| !shared.contains(v)).collect() };
    let (oa, ob) = (others(ta), others(tb));
    let drop_axis = |t: &[[f64; 3]; 3]| {
        let n = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        let k = (0..3).fold(0, |best, k| if n[k].abs() > n[best].abs() { k } else { best });
        move |q: [f64; 3]| match k {
            0 => [q[1], q[2]],
            1 => [q[0], q[2]],
            _ => [q[0], q[1]],
        }
    };
    match (shared.as_slice(), oa.as_slice(), ob.as_slice()) {
        (&[a, b], &[c1], &[c2]) => {
            if orient3d(p(a), p(b), p(c1), p(c2)) != 0.0 {
                return false;
            }
            let q = drop_axis(&pa);
            sign(orient2d(q(p(a)), q(p(b)), q(p(c1)))) == sign(orient2d(q(p(a)), q(p(b)), q(p(c2))))
        }
        (&[v], &[a1, a2], &[b1, b2]) => {
            let db = [b1, b2].map(|i| sign(orient3d(pa[0], pa[1], pa[2], p(i))));
            if db == [0, 0] {
                // Coplanar: does a boundary ray of one wedge lie in the other (closed) wedge?
                let q = drop_axis(&pa);
                let (v, a1, a2, b1, b2) = (q(p(v)), q(p(a1)), q(p(a2)), q(p(b1)), q(p(b2)));
                let in_wedge = |d: [f64; 2], w1: [f64; 2], w2: [f64; 2]| {
                    let turn = sign(orient2d(v, w1, w2));
                    let s1 = sign(orient2d(v, w1, d));
                    let s2 = sign(orient2d(v, d, w2));
                    // On the line of one side, the other test tells the ray from its opposite.
                    (s1 == turn || s1 == 0) && (s2 == turn || s2 == 0)
                };
                return in_wedge(b1, a1, a2) || in_wedge(b2, a1, a2) || in_wedge(a1, b1, b2) || in_wedge(a2, b1, b2);
            }
            let da = [a1, a2].map(|i| sign(orient3d(pb[0], pb[1], pb[2], p(i))));
            let crosses = |d: [i8; 2]| d[0] * d[1] <= 0 && d != [0, 0];
            (crosses(da) && segment_hits_triangle(p(a1), p(a2), &pb))
                || (crosses(db) && segment_hits_triangle(p(b1), p(b2), &pa))
        }
        _ => false,
    }
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Whether two non-degenerate triangles share at least one point (closed triangles), decided
/// exactly. Non-coplanar: some edge of one meets the other (an edge lying in the other's plane
/// can be skipped, the edges next to it find the contact). Coplanar: a 2D test in the
/// projection that drops the normal's largest axis.
pub(crate) fn triangles_intersect(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> bool {
    let db = [0, 1, 2].map(|i| sign(orient3d(a[0], a[1], a[2], b[i])));
    if db.iter().all(|&s| s > 0) || db.iter().all(|&s| s < 0) {
        return false;
    }
    let da = [0, 1, 2].map(|i| sign(orient3d(b[0], b[1], b[2], a[i])));
    if da.iter().all(|&s| s > 0) || da.iter().all(|&s| s < 0) {
        return false;
    }
    if db == [0, 0, 0] {
        return coplanar_intersect(a, b);
    }
    let edge_hits = |t: &[[f64; 3]; 3], d: &[i8; 3], other: &[[f64; 3]; 3]| {
        (0..3).any(|i| {
            let j = (i + 1) % 3;
            let (si, sj) = (d[i], d[j]);
            !(si == 0 && sj == 0) && si * sj <= 0 && segment_hits_triangle(t[i], t[j], other)
        })
    };
    edge_hits(a, &da, b) || edge_hits(b, &db, a)
}

/// The segment s-t, which touches or crosses the plane of `tri` (and does not lie in it), meets
/// the triangle: the line through it passes inside or on the triangle's boundary.
fn segment_hits_triangle(s: [f64; 3], t: [f64; 3], tri: &[[f64; 3]; 3]) -> bool {
    let o = [0, 1, 2].map(|i| sign(orient3d(s, t, tri[i], tri[(i + 1) % 3])));
    o.iter().all(|&x| x >= 0) || o.iter().all(|&x| x <= 0)
}

fn coplanar_intersect(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> bool {
    let n = cross(sub(a[1], a[0]), sub(a[2], a[0]));
    let drop = (0..3).fold(0, |best, k| if n[k].abs() > n[best].abs() { k } else { best });
    let (u, v) = match drop {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let pa = a.map(|p| [p[u], p[v]]);
    let pb = b.map(|p| [p[u], p[v]]);
    for i in 0..3 {
        for j in 0..3 {
            if segments_intersect_2d(pa[i], pa[(i + 1) % 3], pb[j], pb[(j + 1) % 3]) {
                return true;
            }
        }
    }
    point_in_triangle_2d(pa[0], &pb) || point_in_triangle_2d(pb[0], &pa)
}

fn segments_intersect_2d(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let d1 = sign(orient2d(q1, q2, p1));
    let d2 = sign(orient2d(q1, q2, p2));
    let d3 = sign(orient2d(p1, p2, q1));
    let d4 = sign(orient2d(p1, p2, q2));
    if d1 * d2 < 0 && d3 * d4 < 0 {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2]| {
        a[0].min(b[0]) <= p[0] && p[0] <= a[0].max(b[0]) && a[1].min(b[1]) <= p[1] && p[1] <= a[1].max(b[1])
    };
    (d1 == 0 && on(q1, q2, p1))
        || (d2 == 0 && on(q1, q2, p2))
        || (d3 == 0 && on(p1, p2, q1))
        || (d4 == 0 && on(p1, p2, q2))
}

fn point_in_triangle_2d(p: [f64; 2], t: &[[f64; 2]; 3]) -> bool {
    let s = [0, 1, 2].map(|i| sign(orient2d(t[i], t[(i + 1) % 3], p)));
    s.iter().all(|&x| x >= 0) || s.iter().all(|&x| x <= 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_pairs() {
        let a = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        // Crossing through the middle.
        assert!(triangles_intersect(&a, &[[0.2, 0.2, -1.0], [0.2, 0.2, 1.0], [0.3, 0.1, 1.0]]));
        // Above.
        assert!(!triangles_intersect(&a, &[[0.2, 0.2, 0.5], [0.2, 0.3, 1.0], [0.3, 0.1, 1.0]]));
        // Touching at a vertex lying inside a.
        assert!(triangles_intersect(&a, &[[0.2, 0.2, 0.0], [0.2, 0.3, 1.0], [0.3, 0.1, 1.0]]));
        // Passing beside the hypotenuse.
        assert!(!triangles_intersect(&a, &[[0.6, 0.6, -1.0], [0.6, 0.6, 1.0], [0.9, 0.9, 0.0]]));
        // Coplanar, overlapping and disjoint.
        assert!(triangles_intersect(&a, &[[0.5, 0.5, 0.0], [-0.5, 0.2, 0.0], [0.2, -0.5, 0.0]]));
        assert!(!triangles_intersect(&a, &[[0.6, 0.6, 0.0], [1.6, 0.6, 0.0], [0.6, 1.6, 0.0]]));
        // Coplanar, one inside the other.
        assert!(triangles_intersect(&a, &[[0.1, 0.1, 0.0], [0.2, 0.1, 0.0], [0.1, 0.2, 0.0]]));
        // An edge of b lying in a's plane and crossing a.
        assert!(triangles_intersect(&a, &[[-0.5, 0.25, 0.0], [1.5, 0.25, 0.0], [0.5, 0.25, 1.0]]));
        // An edge of b lying in a's plane, outside a.
        assert!(!triangles_intersect(&a, &[[-0.5, 1.25, 0.0], [1.5, 1.25, 0.0], [0.5, 1.25, 1.0]]));
    }
}
