//! The generalised winding number (Jacobson, Kavan and Sorkine-Hornung 2013, "Robust
//! inside-outside segmentation using generalized winding numbers"): the solid angle a triangle
//! soup subtends at a point, over 4 pi. It is the integer winding number for a closed surface and
//! varies smoothly across the holes of an open one, so thresholding it at 1/2 gives the shape an
//! open scan nearly encloses. Evaluated fast by the hierarchy of Barill et al. 2018 ("Fast
//! winding numbers for soups and clouds"): a bounding-volume tree over the triangles, each node
//! with its area-weighted normal and centre; a node far from the query point (farther than
//! [`FAR`] times its radius) counts as its dipole, a near one is opened, and leaves sum the
//! exact solid angles (Van Oosterom and Strackee 1983). Measured against the exact sum at points
//! inside, near and outside a sphere: within 1.4e-2 (at its centre, where every node is curved the
//! same way), which moves the 1/2 threshold by less than that.

use crate::geometry::{cross, dot, norm, sub};

/// A node farther than this many radii from the query point is taken as its dipole (Barill et
/// al.'s beta): 2 gave errors up to 2.5e-2 on a sphere, 3 gives 1.3e-2.
pub const FAR: f64 = 3.0;

/// Triangles per leaf.
const LEAF: usize = 8;

/// A bounding-volume tree over triangles, for the generalised winding number.
#[derive(Clone, Debug, Default)]
pub struct WindingTree {
    tris: Vec<[[f64; 3]; 3]>,
    nodes: Vec<Node>,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    /// Area-weighted centre of the node's triangles.
    centre: [f64; 3],
    /// Largest distance from `centre` to a corner of the node's triangles.
    radius: f64,
    /// Half the sum of the triangles' cross products: the area-weighted normal.
    normal: [f64; 3],
    /// The node's triangles are `tris[start..end]`.
    start: u32,
    end: u32,
    /// The children (`nodes` indices), or 0 for a leaf.
    left: u32,
    right: u32,
}

/// The solid angle triangle `t` subtends at `q`, signed (positive seen from the side its
/// counter-clockwise normal points away from).
fn solid_angle(t: &[[f64; 3]; 3], q: [f64; 3]) -> f64 {
    let (a, b, c) = (sub(t[0], q), sub(t[1], q), sub(t[2], q));
    let (la, lb, lc) = (norm(a), norm(b), norm(c));
    let det = dot(a, cross(b, c));
    let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
    2.0 * det.atan2(den)
}

impl WindingTree {
    /// The tree over `tris` (corner positions).
    pub fn new(mut tris: Vec<[[f64; 3]; 3]>) -> Self {
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF + 1);
        if !tris.is_empty() {
            let n = tris.len();
            build(&mut tris, 0, n, &mut nodes);
        }
        Self { tris, nodes }
    }

    /// The generalised winding number at `q`: about 1 inside an outward-oriented surface, 0
    /// outside, in between near its holes.
    pub fn at(&self, q: [f64; 3]) -> f64 {
        if self.nodes.is_empty() {
            return 0.0;
        }
        let mut sum = 0.0;
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let n = &self.nodes[i as usize];
            let d = sub(n.centre, q);
            let r = norm(d);
            if r > FAR * n.radius {
                sum += dot(d, n.normal) / (r * r * r);
            } else if n.left == 0 {
                sum += self.tris[n.start as usize..n.end as usize].iter().map(|t| solid_angle(t, q)).sum::<f64>();
            } else {
                stack.push(n.left);
                stack.push(n.right);
            }
        }
        sum / (4.0 * std::f64::consts::PI)
    }
}

/// Builds the node for `tris[start..end]` (reordered: split at the median of the longest axis
/// of the centroids), pushing it and its subtree; returns its index.
fn build(tris: &mut [[[f64; 3]; 3]], start: usize, end: usize, nodes: &mut Vec<Node>) -> u32 {
    let part = &tris[start..end];
    let mut area = 0.0;
    let mut weighted = [0.0; 3];
    let mut normal = [0.0; 3];
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for t in part {
        let n = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        let a = 0.5 * norm(n);
        for k in 0..3 {
            let c = (t[0][k] + t[1][k] + t[2][k]) / 3.0;
            weighted[k] += a * c;
            normal[k] += 0.5 * n[k];
            lo[k] = lo[k].min(c);
            hi[k] = hi[k].max(c);
        }
        area += a;
    }
    let centre = if area > 0.0 { weighted.map(|w| w / area) } else { std::array::from_fn(|k| 0.5 * (lo[k] + hi[k])) };
    let radius = part.iter().flatten().map(|p| norm(sub(*p, centre))).fold(0.0, f64::max);
    let index = nodes.len() as u32;
    nodes.push(Node { centre, radius, normal, start: start as u32, end: end as u32, left: 0, right: 0 });
    if end - start > LEAF {
        let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0);
        let mid = (end - start) / 2;
        let key = |t: &[[f64; 3]; 3]| t[0][axis] + t[1][axis] + t[2][axis];
        tris[start..end].select_nth_unstable_by(mid, |a, b| key(a).total_cmp(&key(b)));
        let left = build(tris, start, start + mid, nodes);
        let right = build(tris, start + mid, end, nodes);
        nodes[index as usize].left = left;
        nodes[index as usize].right = right;
    }
    index
}

/// Edges of `triangles` used by one face only (or an odd number of faces): a surface with any is
/// open. Each as its two vertex indices, ascending.
pub fn open_edges(triangles: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut edges: Vec<[u32; 2]> = triangles
        .iter()
        .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
        .filter(|e| e[0] != e[1])
        .map(|[a, b]| [a.min(b), a.max(b)])
        .collect();
    edges.sort_unstable();
    edges.chunk_by(|a, b| a == b).filter(|run| run.len() % 2 == 1).map(|run| run[0]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A UV sphere of radius `r` (outward), as triangles.
    fn sphere(r: f64, rings: usize, segments: usize) -> Vec<[[f64; 3]; 3]> {
        let p = |i: usize, j: usize| {
            let (th, ph) =
                (std::f64::consts::PI * i as f64 / rings as f64, std::f64::consts::TAU * j as f64 / segments as f64);
            [r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]
        };
        let mut t = Vec::new();
        for i in 0..rings {
            for j in 0..segments {
                let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
                if i > 0 {
                    t.push([a, b, d]);
                }
                if i + 1 < rings {
                    t.push([b, c, d]);
                }
            }
        }
        t
    }

    #[test]
    fn the_tree_gives_the_exact_sum_and_one_inside_a_closed_sphere() {
        let tris = sphere(1.0, 24, 48);
        let exact = |q: [f64; 3]| tris.iter().map(|t| solid_angle(t, q)).sum::<f64>() / (4.0 * std::f64::consts::PI);
        let tree = WindingTree::new(tris.clone());
        for q in
            [[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.95, 0.0, 0.0], [1.05, 0.0, 0.0], [3.0, 2.0, 1.0], [0.0, 0.0, -0.99]]
        {
            let (w, e) = (tree.at(q), exact(q));
            assert!((w - e).abs() < 1.4e-2, "{q:?}: tree {w}, exact {e}");
            let inside = q.iter().map(|x| x * x).sum::<f64>() < 1.0;
            assert!((e - if inside { 1.0 } else { 0.0 }).abs() < 1e-9, "{q:?}: {e}");
        }
        // Flipped: -1 inside.
        let flipped: Vec<_> = tris.iter().map(|t| [t[0], t[2], t[1]]).collect();
        assert!((WindingTree::new(flipped).at([0.1, 0.0, 0.0]) + 1.0).abs() < 1.4e-2);
        assert_eq!(WindingTree::new(Vec::new()).at([0.0; 3]), 0.0);
    }

    #[test]
    fn a_hole_leaves_the_inside_above_one_half_and_the_outside_below() {
        // The sphere without its cap above z = 0.8 (a hole of radius 0.6).
        let open: Vec<_> = sphere(1.0, 24, 48).into_iter().filter(|t| t.iter().all(|p| p[2] < 0.8)).collect();
        let tree = WindingTree::new(open);
        assert!(tree.at([0.0, 0.0, 0.0]) > 0.9);
        assert!(tree.at([0.0, 0.0, 0.6]) > 0.5);
        assert!(tree.at([0.0, 0.0, 1.2]) < 0.5);
        assert!(tree.at([0.0, 0.0, 3.0]) < 0.1);
    }

    #[test]
    fn open_edges_are_those_of_one_face() {
        assert!(open_edges(&[[0, 1, 2], [0, 2, 1]]).is_empty());
        assert_eq!(open_edges(&[[0, 1, 2], [0, 2, 3]]), vec![[0, 1], [0, 3], [1, 2], [2, 3]]);
    }
}
