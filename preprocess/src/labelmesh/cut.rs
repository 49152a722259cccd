//! The lattice cut by the label interfaces, in the manner of isosurface stuffing's cutting with
//! a label in place of the inside test:
//! 1. each node takes the label at it (the caller's label function: the smoothed label map);
//!    an edge whose two ends have different labels is cut where the label first changes along
//!    it (bisection, to 2^-30 of its length): on the interface of those two labels, or, where a
//!    third label lies between them, on that one's (a junction edge);
//! 2. a node with a cut on one of its edges closer than [`CUT_ALPHA`] of that edge's length
//!    warps onto such a cut, nearest first, where the warp keeps every tetrahedron around it
//!    positive and within its allowed angles, and a boundary node on its flat patch of the
//!    boundary (stuffing warps the lattice points its cuts crowd in the same way); where it
//!    cannot, it stays and the interface passes through it (less than `CUT_ALPHA` of an edge
//!    off).
//!    Either way its edges are no longer cut, so no cut is that close to a node;
//! 3. each face is triangulated along its cuts (the same rule from either side: a corner
//!    triangle and a quadrilateral split at its lowest node id); a tetrahedron whose labelled
//!    nodes carry two labels, all its cuts on their interface, is split along the cut polygon
//!    into the two sides, each side triangulated from its lowest node id (a pulling
//!    triangulation, consistent with the face rule); one with three or more labels, or a cut on
//!    a junction edge, is coned from its centroid over its face triangles, each piece labelled
//!    at its centroid (the one place the interfaces stay a staircase);
//! 4. a tetrahedron whose pieces would leave its allowed angles has the labelled node nearest
//!    one of its cuts taken onto the interface where it is (at most half an edge off it), and
//!    the pieces are made again, until none does.
//!
//! A tetrahedron's allowed angles are the mesher's bound, or its own range where the mesher
//! left it outside the bound: the cut mesh keeps the bound the mesher states. It conforms:
//! neighbours triangulate their shared face alike, every tetrahedron is split into pieces that
//! fill it (the volume is unchanged), and the faces between two labels away from junctions have
//! their nodes on those labels' interface, or within half an edge of it where a node stayed
//! (within `CUT_ALPHA` of one unless step 4 took it). A label thinner than the lattice between two nodes is not seen by either, and is
//! lost (the caller's report gives each label's volume before and after cutting).

use std::collections::HashMap;

use crate::geometry::{cross, dot, lerp, norm, sub, tet_signed_volume};
use crate::stuffing::{TetMeshOut, dihedral_angles};

/// A node warps onto a cut on one of its edges closer than this fraction of the edge's length.
pub const CUT_ALPHA: f64 = 0.3;

/// A cut within this fraction of an edge's length from a node is at the node.
const ON_NODE: f64 = 1e-6;

/// Bisection steps locating a cut (2^-30 of the edge).
const BISECTIONS: usize = 30;

/// A piece thinner than this fraction of its tetrahedron's volume means the split failed (a
/// cut polygon bent too far); the tetrahedron is coned from its centroid instead.
const MIN_PIECE_FRACTION: f64 = 1e-9;

/// What cutting did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CutCounts {
    /// Nodes warped onto a cut.
    pub warped: usize,
    /// Nodes that stay where they are with the interface through them: a cut at the node, a
    /// cut closer than [`CUT_ALPHA`] of its edge that the node could not warp onto (off the outer
    /// boundary's flat patch, a junction edge, or a warp outside the allowed angles), or the
    /// node nearest a cut of a tetrahedron whose pieces would have left its angles. The
    /// interface there is off the label map's by at most that cut's distance.
    pub in_place: usize,
    /// Cut points that became nodes.
    pub cut_points: usize,
    /// Tetrahedra split between two labels.
    pub split: usize,
    /// Tetrahedra coned from their centroid (three labels, or a junction edge).
    pub coned: usize,
    /// Tetrahedra after cutting.
    pub tets: usize,
}

/// A cut edge: where along it (from its lower node id) and whether the label beyond the cut is
/// the far end's (a cut on the two ends' interface) or a third one.
#[derive(Clone, Copy, Debug)]
struct EdgeCut {
    t: f64,
    pair: bool,
}

/// The mesh to cut and what it needs of the labels.
pub(super) struct CutInput<'a> {
    /// The mesh, as the mesher left it.
    pub mesh: &'a TetMeshOut,
    /// Each node's label (`label_at`'s, or a neighbouring one's where it lies outside).
    pub node_labels: &'a [i64],
    /// The label at a point (`None` outside the included voxels).
    pub label_at: &'a (dyn Fn([f64; 3]) -> Option<i64> + Sync),
    /// The label a piece takes from its centroid.
    pub centroid_label: &'a (dyn Fn([f64; 3]) -> i64 + Sync),
    /// The faces of the outer boundary (their nodes warp only within a flat patch of it, so
    /// that the boundary keeps its shape).
    pub boundary: &'a [[u32; 3]],
    /// The mesher's dihedral bound, degrees: every warp and every piece stays within it (a
    /// tetrahedron the mesher left outside it, within its own range).
    pub bound: (f64, f64),
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

fn length(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

const TET_EDGES: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
const TET_FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];

/// Splits a quadrilateral (cyclic order) at the diagonal through its lowest id.
fn split_quad(q: [u32; 4]) -> [[u32; 3]; 2] {
    let low = (0..4).min_by_key(|&i| q[i]).unwrap_or(0);
    if low % 2 == 0 { [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] } else { [[q[1], q[2], q[3]], [q[1], q[3], q[0]]] }
}

/// The mesh being cut: nodes (the originals, warped, then the cut points), the cuts, and the
/// labelled state of each original node.
struct Cutter<'a> {
    input: &'a CutInput<'a>,
    nodes: Vec<[f64; 3]>,
    /// Whether each original node is on an interface, warped there or taken as it is (it has no
    /// label of its own then).
    on_interface: Vec<bool>,
    cuts: HashMap<(u32, u32), EdgeCut>,
    /// Node id of each cut made into a node.
    cut_nodes: HashMap<(u32, u32), u32>,
}

impl Cutter<'_> {
    fn label(&self, v: u32) -> Option<i64> {
        (!self.on_interface[v as usize]).then(|| self.input.node_labels[v as usize])
    }

    /// The cut of edge (a, b), when both ends are labelled and differently.
    fn cut(&self, a: u32, b: u32) -> Option<EdgeCut> {
        match (self.label(a), self.label(b)) {
            (Some(la), Some(lb)) if la != lb => self.cuts.get(&key(a, b)).copied(),
            _ => None,
        }
    }

    /// The node of the cut on edge (a, b) (made on first use).
    fn cut_node(&mut self, a: u32, b: u32) -> u32 {
        let k = key(a, b);
        if let Some(&n) = self.cut_nodes.get(&k) {
            return n;
        }
        let t = self.cuts[&k].t;
        let p = lerp(self.nodes[k.0 as usize], self.nodes[k.1 as usize], t);
        self.nodes.push(p);
        let n = self.nodes.len() as u32 - 1;
        self.cut_nodes.insert(k, n);
        n
    }

    /// The triangles of face `f` along its cuts.
    fn face_triangles(&mut self, f: [u32; 3]) -> Vec<[u32; 3]> {
        let cut: Vec<usize> = (0..3).filter(|&i| self.cut(f[i], f[(i + 1) % 3]).is_some()).collect();
        match cut[..] {
            [] => vec![f],
            [i] => {
                let (a, b, c) = (f[i], f[(i + 1) % 3], f[(i + 2) % 3]);
                let m = self.cut_node(a, b);
                vec![[a, m, c], [m, b, c]]
            }
            [i, j] => {
                // The corner both cut edges share, and the other two.
                let corner = if (i + 1) % 3 == j { (i + 1) % 3 } else { i };
                let (a, b, c) = (f[corner], f[(corner + 1) % 3], f[(corner + 2) % 3]);
                let (mb, mc) = (self.cut_node(a, b), self.cut_node(a, c));
                let mut out = vec![[a, mb, mc]];
                out.extend(split_quad([mb, b, c, mc]));
                out
            }
            _ => {
                let (a, b, c) = (f[0], f[1], f[2]);
                let (ab, bc, ca) = (self.cut_node(a, b), self.cut_node(b, c), self.cut_node(c, a));
                vec![[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            }
        }
    }

    fn volume(&self, t: [u32; 4]) -> f64 {
        tet_signed_volume(t.map(|v| self.nodes[v as usize]))
    }

    /// `t` positively oriented, or `None` when thinner than `floor`.
    fn oriented(&self, t: [u32; 4], floor: f64) -> Option<[u32; 4]> {
        let v = self.volume(t);
        if v.abs() <= floor {
            return None;
        }
        Some(if v > 0.0 { t } else { [t[1], t[0], t[2], t[3]] })
    }

    /// Whether `pieces` fill tetrahedron `t` without overlap: their volumes sum to its own (a
    /// cut polygon bent far enough to fold a side fails this).
    fn fills(&self, t: [u32; 4], pieces: &[([u32; 4], i64)]) -> bool {
        let whole = self.volume(t).abs();
        let sum: f64 = pieces.iter().map(|(p, _)| self.volume(*p)).sum();
        (sum - whole).abs() <= 1e-9 * whole
    }

    /// Splits tetrahedron `t` between its two labels; `None` if a piece comes out too thin.
    fn split(&mut self, t: [u32; 4], floor: f64) -> Option<Vec<([u32; 4], i64)>> {
        // The faces' triangles, each on the side of its labelled corners.
        let mut sides: Vec<(i64, Vec<[u32; 3]>)> = Vec::new();
        let add =
            |sides: &mut Vec<(i64, Vec<[u32; 3]>)>, l: i64, tri: [u32; 3]| match sides.iter_mut().find(|s| s.0 == l) {
                Some(s) => s.1.push(tri),
                None => sides.push((l, vec![tri])),
            };
        for f in TET_FACES {
            for tri in self.face_triangles(f.map(|i| t[i])) {
                let l = tri
                    .iter()
                    .find_map(|&v| if (v as usize) < self.on_interface.len() { self.label(v) } else { None })?;
                add(&mut sides, l, tri);
            }
        }
        // The cut polygon: the cuts and the nodes on the interface, in cyclic order.
        let zeros: Vec<u32> = t.iter().copied().filter(|&v| self.label(v).is_none()).collect();
        let cut_edges: Vec<(usize, usize)> =
            TET_EDGES.iter().copied().filter(|&(a, b)| self.cut(t[a], t[b]).is_some()).collect();
        let polygon: Vec<u32> = match (cut_edges.len(), zeros.len()) {
            (4, 0) => {
                // Two labels on two nodes each: the cuts of a1-b1, a1-b2, a2-b2, a2-b1.
                let la = self.label(t[0])?;
                let (a, b): (Vec<u32>, Vec<u32>) = t.iter().partition(|&&v| self.label(v) == Some(la));
                if a.len() != 2 {
                    return None;
                }
                vec![
                    self.cut_node(a[0], b[0]),
                    self.cut_node(a[0], b[1]),
                    self.cut_node(a[1], b[1]),
                    self.cut_node(a[1], b[0]),
                ]
            }
            (m, z) if m + z == 3 => {
                let mut p: Vec<u32> = cut_edges.iter().map(|&(a, b)| self.cut_node(t[a], t[b])).collect();
                p.extend(zeros);
                p
            }
            _ => return None,
        };
        let cap: Vec<[u32; 3]> = match polygon[..] {
            [a, b, c] => vec![[a, b, c]],
            [a, b, c, d] => split_quad([a, b, c, d]).to_vec(),
            _ => return None,
        };
        let mut out = Vec::new();
        for (l, mut tris) in sides {
            tris.extend(cap.iter().copied());
            let apex = tris.iter().flatten().copied().min()?;
            for tri in tris.iter().filter(|tri| !tri.contains(&apex)) {
                out.push((self.oriented([apex, tri[0], tri[1], tri[2]], floor)?, l));
            }
        }
        self.fills(t, &out).then_some(out)
    }

    /// Cones tetrahedron `t` from its centroid over its faces' triangles.
    fn cone(&mut self, t: [u32; 4]) -> Vec<([u32; 4], i64)> {
        let p = t.map(|v| self.nodes[v as usize]);
        let c = std::array::from_fn(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k]));
        self.nodes.push(c);
        let apex = self.nodes.len() as u32 - 1;
        let mut out = Vec::new();
        for f in TET_FACES {
            for tri in self.face_triangles(f.map(|i| t[i])) {
                let piece = [apex, tri[0], tri[1], tri[2]];
                let Some(piece) = self.oriented(piece, 0.0) else { continue };
                let q = piece.map(|v| self.nodes[v as usize]);
                let centre = std::array::from_fn(|k| 0.25 * (q[0][k] + q[1][k] + q[2][k] + q[3][k]));
                out.push((piece, (self.input.centroid_label)(centre)));
            }
        }
        out
    }
}

/// Locates the cut of edge (a, b) from the lower id `a` (label `la`) toward `b` (label `lb`).
fn locate(input: &CutInput<'_>, a: u32, b: u32) -> EdgeCut {
    let (pa, pb) = (input.mesh.nodes[a as usize], input.mesh.nodes[b as usize]);
    let (la, lb) = (input.node_labels[a as usize], input.node_labels[b as usize]);
    let at = |t: f64| (input.label_at)(lerp(pa, pb, t)).unwrap_or(if t < 0.5 { la } else { lb });
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut beyond = lb;
    for _ in 0..BISECTIONS {
        let mid = 0.5 * (lo + hi);
        let l = at(mid);
        if l == la {
            lo = mid;
        } else {
            hi = mid;
            beyond = l;
        }
    }
    EdgeCut { t: 0.5 * (lo + hi), pair: beyond == lb }
}

/// Cuts `input.mesh` along the label interfaces (see the module): the cut mesh, each
/// tetrahedron's label, and the counts.
pub(super) fn cut(input: &CutInput<'_>) -> (TetMeshOut, Vec<i64>, CutCounts) {
    use rayon::prelude::*;
    let mesh = input.mesh;
    let labels = input.node_labels;
    let mut edges: Vec<(u32, u32)> = mesh
        .tets
        .iter()
        .flat_map(|t| TET_EDGES.map(|(a, b)| key(t[a], t[b])))
        .filter(|&(a, b)| labels[a as usize] != labels[b as usize])
        .collect();
    edges.sort_unstable();
    edges.dedup();
    let cuts: HashMap<(u32, u32), EdgeCut> = edges.par_iter().map(|&(a, b)| ((a, b), locate(input, a, b))).collect();
    let n = mesh.nodes.len();
    let mut cutter =
        Cutter { input, nodes: mesh.nodes.clone(), on_interface: vec![false; n], cuts, cut_nodes: HashMap::new() };
    let mut counts = CutCounts::default();
    // Warps: each inner node's nearest cut on an edge of its interface within CUT_ALPHA.
    let mut around: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (e, t) in mesh.tets.iter().enumerate() {
        for &v in t {
            around[v as usize].push(e as u32);
        }
    }
    let allowed: Vec<(f64, f64)> = mesh
        .tets
        .par_iter()
        .map(|t| {
            let (lo, hi) = angle_range(t.map(|v| mesh.nodes[v as usize]));
            (lo.min(input.bound.0), hi.max(input.bound.1))
        })
        .collect();
    // Per boundary node, the plane of its boundary faces where they are all in one (a flat
    // patch: a warp within it leaves the boundary as it was).
    let mut planes = vec![Patch::Inside; n];
    for f in input.boundary {
        let p = f.map(|v| mesh.nodes[v as usize]);
        let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let len = norm(c);
        let normal = c.map(|x| x / len);
        for &v in f {
            let slot = &mut planes[v as usize];
            *slot = match *slot {
                Patch::Inside => Patch::Flat(normal, dot(normal, mesh.nodes[v as usize])),
                Patch::Flat(m, d) if dot(m, normal).abs() >= 1.0 - 1e-9 => Patch::Flat(m, d),
                _ => Patch::Curved,
            };
        }
    }
    let stays_on_boundary = |v: u32, p: [f64; 3], len: f64| match planes[v as usize] {
        Patch::Inside => true,
        Patch::Flat(m, d) => (dot(m, p) - d).abs() <= 1e-6 * len,
        Patch::Curved => false,
    };
    let mut near: Vec<Crowding> = Vec::new();
    for (&(a, b), c) in &cutter.cuts {
        let (pa, pb) = (mesh.nodes[a as usize], mesh.nodes[b as usize]);
        let (len, at) = (length(pa, pb), lerp(pa, pb, c.t));
        for (node, frac) in [(a, c.t), (b, 1.0 - c.t)] {
            if frac < CUT_ALPHA {
                near.push(Crowding { distance: frac * len, node, at, edge: (a, b) });
            }
        }
    }
    // Nodes in the order of their nearest cut; each tries its cuts nearest first.
    near.sort_by(|x, y| x.node.cmp(&y.node).then(x.distance.total_cmp(&y.distance)).then(x.edge.cmp(&y.edge)));
    let mut order: Vec<&[Crowding]> = near.chunk_by(|x, y| x.node == y.node).collect();
    order.sort_by(|x, y| x[0].distance.total_cmp(&y[0].distance).then(x[0].node.cmp(&y[0].node)));
    for cands in order {
        let v = cands[0].node;
        let live: Vec<&Crowding> = cands
            .iter()
            .filter(|c| {
                let other = if v == c.edge.0 { c.edge.1 } else { c.edge.0 };
                !cutter.on_interface[other as usize]
            })
            .collect();
        if live.is_empty() {
            continue;
        }
        cutter.on_interface[v as usize] = true;
        let target = live.iter().find_map(|&&Crowding { distance: d, at: p, edge: (a, b), .. }| {
            let len = length(mesh.nodes[a as usize], mesh.nodes[b as usize]);
            if d <= ON_NODE * len {
                return Some(None);
            }
            let fits = cutter.cuts[&(a, b)].pair
                && stays_on_boundary(v, p, len)
                && around[v as usize].iter().all(|&e| {
                    let q = mesh.tets[e as usize].map(|w| if w == v { p } else { cutter.nodes[w as usize] });
                    let (lo, hi) = angle_range(q);
                    let (min, max) = allowed[e as usize];
                    tet_signed_volume(q) > 0.0 && lo >= min && hi <= max
                });
            fits.then_some(Some(p))
        });
        if let Some(Some(p)) = target {
            cutter.nodes[v as usize] = p;
            counts.warped += 1;
        } else {
            // At the node, or it cannot warp (off a flat patch of the outer boundary, the warp
            // would break the bound, a junction edge): the interface passes through it where it
            // is.
            counts.in_place += 1;
        }
    }
    // The cuts of warped nodes' edges are gone; a cut of two unwarped ends stays where it was
    // located (its ends did not move). A tetrahedron whose pieces would break its allowed
    // angles has its labelled node nearest a cut taken onto the interface where it is, and the
    // pieces are made again, until none does: each round takes at least one node, and a
    // tetrahedron with no labelled node left is not cut.
    loop {
        cutter.nodes.truncate(n);
        cutter.cut_nodes.clear();
        let made = pieces(&mut cutter, &allowed);
        let mut taken = 0;
        for &v in &made.crowded {
            if !cutter.on_interface[v as usize] {
                cutter.on_interface[v as usize] = true;
                taken += 1;
            }
        }
        counts.in_place += taken;
        // (A crowded node is always a labelled end of a cut: `taken` is 0 only when none is.)
        if taken == 0 {
            counts.split = made.split;
            counts.coned = made.coned;
            counts.cut_points = cutter.cut_nodes.len();
            counts.tets = made.tets.len();
            return (TetMeshOut { nodes: cutter.nodes, tets: made.tets }, made.labels, counts);
        }
    }
}

/// A cut closer than [`CUT_ALPHA`] of its edge to a node.
#[derive(Clone, Copy, Debug)]
struct Crowding {
    /// How far from the node.
    distance: f64,
    node: u32,
    /// The cut point.
    at: [f64; 3],
    edge: (u32, u32),
}

/// Where a node lies with respect to the outer boundary.
#[derive(Clone, Copy, Debug)]
enum Patch {
    /// Not on it.
    Inside,
    /// On it, its boundary faces in one plane (unit normal, offset).
    Flat([f64; 3], f64),
    /// On it, its faces not in one plane.
    Curved,
}

/// One pass of making the pieces.
struct Pieces {
    tets: Vec<[u32; 4]>,
    labels: Vec<i64>,
    split: usize,
    coned: usize,
    /// Nodes to take onto the interface where a tetrahedron's pieces break its allowed angles.
    crowded: Vec<u32>,
}

/// Every tetrahedron's pieces and labels ([`Pieces`]).
fn pieces(cutter: &mut Cutter<'_>, allowed: &[(f64, f64)]) -> Pieces {
    let input = cutter.input;
    let mesh = input.mesh;
    let (mut split, mut coned) = (0, 0);
    let mut crowded = Vec::new();
    let mut tets = Vec::with_capacity(mesh.tets.len());
    let mut out_labels = Vec::with_capacity(mesh.tets.len());
    for (e, &t) in mesh.tets.iter().enumerate() {
        let mut seen: Vec<i64> = t.iter().filter_map(|&v| cutter.label(v)).collect();
        seen.sort_unstable();
        seen.dedup();
        let any_cut = TET_EDGES.iter().any(|&(a, b)| cutter.cut(t[a], t[b]).is_some());
        if !any_cut {
            let l = match seen[..] {
                [l] => l,
                _ => {
                    let p = t.map(|v| cutter.nodes[v as usize]);
                    (input.centroid_label)(std::array::from_fn(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k])))
                }
            };
            tets.push(t);
            out_labels.push(l);
            continue;
        }
        let on_pair = TET_EDGES.iter().all(|&(a, b)| cutter.cut(t[a], t[b]).is_none_or(|c| c.pair));
        let floor = MIN_PIECE_FRACTION * tet_signed_volume(t.map(|v| cutter.nodes[v as usize])).abs();
        let made = if seen.len() == 2 && on_pair { cutter.split(t, floor) } else { None };
        let made = match made {
            Some(p) => {
                split += 1;
                p
            }
            None => {
                coned += 1;
                cutter.cone(t)
            }
        };
        let (min, max) = allowed[e];
        let within = made.iter().all(|(piece, _)| {
            let (lo, hi) = angle_range(piece.map(|v| cutter.nodes[v as usize]));
            lo >= min && hi <= max
        });
        if !within {
            // The labelled end nearest a cut of this tetrahedron.
            let nearest = TET_EDGES
                .iter()
                .filter_map(|&(a, b)| cutter.cut(t[a], t[b]).map(|c| (a, b, c.t)))
                .flat_map(|(a, b, ct)| {
                    let (lo, hi) = key(t[a], t[b]);
                    [(ct, lo), (1.0 - ct, hi)]
                })
                .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            if let Some((_, v)) = nearest {
                crowded.push(v);
            }
        }
        for (piece, l) in made {
            tets.push(piece);
            out_labels.push(l);
        }
    }
    crowded.sort_unstable();
    crowded.dedup();
    Pieces { tets, labels: out_labels, split, coned, crowded }
}

/// The smallest and largest dihedral angle of a tetrahedron, degrees.
fn angle_range(p: [[f64; 3]; 4]) -> (f64, f64) {
    dihedral_angles(p).iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)))
}
