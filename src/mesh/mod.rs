//! Tetrahedral mesh: rest positions (metres, f64), linear tetrahedra (`u32 x 4`), a region id per
//! tetrahedron, and the checks that make a mesh safe to simulate.

mod compact;
pub mod generate;

pub use compact::compact;

use thiserror::Error;

/// A node index into [`TetMesh::rest`].
pub type NodeId = u32;

/// A linear tetrahedral mesh in its rest configuration.
///
/// Node coordinates are in metres (SI inside the core). Each tetrahedron lists its four nodes
/// with positive orientation: `det [x1-x0, x2-x0, x3-x0] > 0`.
#[derive(Clone, Debug, PartialEq)]
pub struct TetMesh {
    /// Rest position of every node, metres.
    pub rest: Vec<[f64; 3]>,
    /// Four node indices per tetrahedron.
    pub tets: Vec<[NodeId; 4]>,
    /// Region id per tetrahedron; indexes the scene's material table.
    pub region: Vec<u16>,
}

/// What is wrong with a mesh, naming the element and what was expected.
#[derive(Debug, Error, PartialEq)]
pub enum MeshError {
    /// The mesh has no nodes or no tetrahedra.
    #[error("mesh is empty: {nodes} nodes, {tets} tetrahedra (expected at least 4 nodes and 1 tetrahedron)")]
    Empty {
        /// Node count.
        nodes: usize,
        /// Tetrahedron count.
        tets: usize,
    },
    /// `region` does not have one entry per tetrahedron.
    #[error("region ids: {got} entries for {tets} tetrahedra (expected one per tetrahedron)")]
    RegionCount {
        /// Entries in `region`.
        got: usize,
        /// Tetrahedron count.
        tets: usize,
    },
    /// A node coordinate is NaN or infinite.
    #[error("node {node}: coordinate {value} is not finite")]
    NonFiniteNode {
        /// The node.
        node: usize,
        /// The offending value.
        value: f64,
    },
    /// A tetrahedron refers to a node that does not exist.
    #[error("tetrahedron {tet}: node index {index} out of range (mesh has {nodes} nodes)")]
    IndexOutOfRange {
        /// The tetrahedron.
        tet: usize,
        /// The bad index.
        index: NodeId,
        /// Node count.
        nodes: usize,
    },
    /// A tetrahedron uses the same node twice.
    #[error("tetrahedron {tet}: node {node} appears twice in {nodes:?} (expected four distinct nodes)")]
    RepeatedNode {
        /// The tetrahedron.
        tet: usize,
        /// The repeated node.
        node: NodeId,
        /// The tetrahedron's nodes.
        nodes: [NodeId; 4],
    },
    /// A tetrahedron has zero (or, relative to its size, negligible) rest volume.
    #[error("tetrahedron {tet}: rest volume {volume:e} m^3 is degenerate (expected > {min:e} m^3)")]
    Degenerate {
        /// The tetrahedron.
        tet: usize,
        /// Its signed rest volume.
        volume: f64,
        /// The smallest volume accepted for its edge lengths.
        min: f64,
    },
    /// A tetrahedron is negatively oriented; [`TetMesh::fix_orientation`] repairs this.
    #[error(
        "tetrahedron {tet}: negative rest volume {volume:e} m^3 (inverted node order; call fix_orientation to swap two nodes)"
    )]
    Inverted {
        /// The tetrahedron.
        tet: usize,
        /// Its signed rest volume.
        volume: f64,
    },
}

/// Signed volume of the tetrahedron `(a, b, c, d)`: `det [b-a, c-a, d-a] / 6`.
pub fn signed_volume(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let e3 = sub(d, a);
    dot(e1, cross(e2, e3)) / 6.0
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

impl TetMesh {
    /// A mesh with every tetrahedron in region 0.
    pub fn new(rest: Vec<[f64; 3]>, tets: Vec<[NodeId; 4]>) -> Self {
        let region = vec![0; tets.len()];
        Self { rest, tets, region }
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.rest.len()
    }

    /// Number of tetrahedra.
    pub fn num_tets(&self) -> usize {
        self.tets.len()
    }

    /// Signed rest volume of tetrahedron `t`.
    pub fn tet_volume(&self, t: usize) -> f64 {
        let [a, b, c, d] = self.tets[t].map(|n| self.rest[n as usize]);
        signed_volume(a, b, c, d)
    }

    /// Checks the mesh: finite coordinates, indices in range, four distinct nodes per
    /// tetrahedron, positive rest volume (a volume below `1e-12 * l^3`, with `l` the longest
    /// edge, counts as degenerate). Returns the first problem found.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.rest.len() < 4 || self.tets.is_empty() {
            return Err(MeshError::Empty { nodes: self.rest.len(), tets: self.tets.len() });
        }
        if self.region.len() != self.tets.len() {
            return Err(MeshError::RegionCount { got: self.region.len(), tets: self.tets.len() });
        }
        for (node, p) in self.rest.iter().enumerate() {
            if let Some(&value) = p.iter().find(|v| !v.is_finite()) {
                return Err(MeshError::NonFiniteNode { node, value });
            }
        }
        let n = self.rest.len();
        for (tet, nodes) in self.tets.iter().enumerate() {
            for &index in nodes {
                if index as usize >= n {
                    return Err(MeshError::IndexOutOfRange { tet, index, nodes: n });
                }
            }
            for i in 0..4 {
                for j in i + 1..4 {
                    if nodes[i] == nodes[j] {
                        return Err(MeshError::RepeatedNode { tet, node: nodes[i], nodes: *nodes });
                    }
                }
            }
            let volume = self.tet_volume(tet);
            let p = nodes.map(|k| self.rest[k as usize]);
            let mut l2: f64 = 0.0;
            for i in 0..4 {
                for j in i + 1..4 {
                    let e = sub(p[i], p[j]);
                    l2 = l2.max(dot(e, e));
                }
            }
            let min = 1e-12 * l2 * l2.sqrt();
            if volume.abs() <= min {
                return Err(MeshError::Degenerate { tet, volume, min });
            }
            if volume < 0.0 {
                return Err(MeshError::Inverted { tet, volume });
            }
        }
        Ok(())
    }

    /// Swaps nodes 2 and 3 of every negatively oriented tetrahedron; returns how many were fixed.
    pub fn fix_orientation(&mut self) -> usize {
        let mut fixed = 0;
        for t in 0..self.tets.len() {
            if self.tet_volume(t) < 0.0 {
                self.tets[t].swap(2, 3);
                fixed += 1;
            }
        }
        fixed
    }

    /// Axis-aligned bounding box of the rest positions: `(min, max)`.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.rest {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }

    /// Nodes whose rest coordinate on `axis` is within `tol` of `value` (a face of a box).
    pub fn nodes_on_plane(&self, axis: usize, value: f64, tol: f64) -> Vec<NodeId> {
        (0..self.rest.len() as NodeId).filter(|&n| (self.rest[n as usize][axis] - value).abs() <= tol).collect()
    }

    /// The node nearest to `p` in the rest configuration.
    pub fn nearest_node(&self, p: [f64; 3]) -> NodeId {
        let mut best = (f64::INFINITY, 0);
        for (i, q) in self.rest.iter().enumerate() {
            let d = sub(*q, p);
            let d2 = dot(d, d);
            if d2 < best.0 {
                best = (d2, i);
            }
        }
        best.1 as NodeId
    }
}

/// A face on the boundary of a set of tetrahedra.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoundaryFace {
    /// The tetrahedron it belongs to.
    pub tet: u32,
    /// Its nodes, counter-clockwise seen from outside: the right-hand normal
    /// `(x1 - x0) x (x2 - x0)` points out of the tetrahedron (which is positively oriented).
    pub nodes: [u32; 3],
}

/// The faces used by exactly one of the tetrahedra `keep` selects (by index), outward, sorted by
/// (tetrahedron, nodes) so the order does not depend on hashing. After fracture removes
/// elements, the boundary of the active ones is this with `keep` = active: a removed element's
/// faces that it shared with active ones appear, and its own boundary faces go.
pub fn boundary_faces(tets: &[[NodeId; 4]], keep: impl Fn(usize) -> bool) -> Vec<BoundaryFace> {
    let mut seen: std::collections::HashMap<[u32; 3], (u32, [u32; 3], u32)> =
        std::collections::HashMap::with_capacity(tets.len() * 2);
    for (t, nodes) in tets.iter().enumerate().filter(|(t, _)| keep(*t)) {
        let [a, b, c, d] = *nodes;
        // Opposite a, b, c, d in turn, each wound so its normal points away from that node.
        for f in [[b, c, d], [a, d, c], [a, b, d], [a, c, b]] {
            let mut key = f;
            key.sort_unstable();
            seen.entry(key).and_modify(|e| e.2 += 1).or_insert((t as u32, f, 1));
        }
    }
    let mut faces: Vec<BoundaryFace> =
        seen.into_values().filter(|e| e.2 == 1).map(|(tet, nodes, _)| BoundaryFace { tet, nodes }).collect();
    faces.sort_unstable_by_key(|f| (f.tet, f.nodes));
    faces
}

/// Per region `0..regions` (the region of each tetrahedron in `region`), the largest and the
/// mean of a per-node field over the nodes of its tetrahedra where the field is finite, and
/// their count; `None` for a region with no such node. (The distance to the scanned surface,
/// which is NaN off the boundary, by material.)
pub fn node_field_by_region(
    field: &[f32],
    tets: &[[NodeId; 4]],
    region: &[u16],
    regions: usize,
) -> Vec<Option<(f64, f64, usize)>> {
    let mut seen = vec![Vec::new(); regions];
    for (tet, &r) in tets.iter().zip(region) {
        if let Some(s) = seen.get_mut(usize::from(r)) {
            s.extend(tet.iter().copied().filter(|&n| field.get(n as usize).is_some_and(|v| v.is_finite())));
        }
    }
    seen.into_iter()
        .map(|mut nodes| {
            nodes.sort_unstable();
            nodes.dedup();
            (!nodes.is_empty()).then(|| {
                let v = nodes.iter().map(|&n| f64::from(field[n as usize]));
                let max = v.clone().fold(0.0, f64::max);
                (max, v.sum::<f64>() / nodes.len() as f64, nodes.len())
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_tet() -> TetMesh {
        TetMesh::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], vec![[0, 1, 2, 3]])
    }

    /// The boundary of a box grid: outward faces covering the box's six sides, a closed surface;
    /// removing an interior element opens a cavity of its four faces, facing into it.
    #[test]
    fn boundary_faces_are_outward_and_follow_removal() {
        let m = generate::box_grid([4, 4, 4], [3.0, 3.0, 3.0]);
        let p = |n: u32| m.rest[n as usize];
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        };
        let check = |faces: &[BoundaryFace]| {
            let mut area_vector = [0.0; 3];
            for f in faces {
                let [a, b, c] = f.nodes.map(p);
                let normal = cross(sub(b, a), sub(c, a));
                let t = m.tets[f.tet as usize];
                let centre: [f64; 3] = std::array::from_fn(|k| t.iter().map(|&n| p(n)[k]).sum::<f64>() / 4.0);
                let out = sub(a, centre);
                assert!(normal.iter().zip(&out).map(|(x, y)| x * y).sum::<f64>() > 0.0, "face {f:?} points inwards");
                for k in 0..3 {
                    area_vector[k] += 0.5 * normal[k];
                }
            }
            // Closed: the area vectors sum to zero.
            assert!(area_vector.iter().all(|v| v.abs() < 1e-12), "{area_vector:?}");
        };
        let all = boundary_faces(&m.tets, |_| true);
        check(&all);
        let area: f64 = all
            .iter()
            .map(|f| {
                let [a, b, c] = f.nodes.map(p);
                let n = cross(sub(b, a), sub(c, a));
                0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
            })
            .sum();
        assert!((area - 6.0 * 9.0).abs() < 1e-9, "boundary area {area}, expected the box's 54");
        // An element with no boundary face (all four of its faces are shared).
        let inner = (0..m.num_tets()).find(|&t| all.iter().all(|f| f.tet as usize != t)).expect("an interior element");
        let cut = boundary_faces(&m.tets, |t| t != inner);
        assert_eq!(cut.len(), all.len() + 4);
        check(&cut);
    }

    #[test]
    fn validation_names_the_element() {
        assert_eq!(unit_tet().validate(), Ok(()));
        let mut m = unit_tet();
        m.tets[0] = [0, 1, 2, 7];
        assert!(matches!(m.validate(), Err(MeshError::IndexOutOfRange { tet: 0, index: 7, .. })));
        let mut m = unit_tet();
        m.tets[0] = [0, 1, 1, 3];
        assert!(matches!(m.validate(), Err(MeshError::RepeatedNode { tet: 0, node: 1, .. })));
        let mut m = unit_tet();
        m.rest[3] = [0.5, 0.5, 0.0];
        assert!(matches!(m.validate(), Err(MeshError::Degenerate { tet: 0, .. })));
        let mut m = unit_tet();
        m.tets[0] = [0, 2, 1, 3];
        let err = m.validate().expect_err("invalid mesh");
        assert!(err.to_string().contains("tetrahedron 0"), "{err}");
        assert_eq!(m.fix_orientation(), 1);
        assert_eq!(m.validate(), Ok(()));
        let mut m = unit_tet();
        m.rest[2][1] = f64::NAN;
        assert!(matches!(m.validate(), Err(MeshError::NonFiniteNode { node: 2, .. })));
    }
}
