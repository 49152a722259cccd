//! Fracture by element removal without topological singularities (METHOD 7).
//!
//! The stage runs after a step's element phase, in four calls:
//! 1. [`detect`] applies the stress criterion on the CPU and returns the candidates `T_rm` (the
//!    GPU backend's `fracture_candidates` returns the same list from the device);
//! 2. [`close_singularities`] grows `T_rm` until no vertex or edge of the remaining mesh is
//!    singular, removing the smaller side of every pinch;
//! 3. [`apply`] zeroes the mask of the removed elements: they stay in every list with zero
//!    contribution, so the cost of a step does not change as the tissue breaks;
//! 4. [`orphan_nodes`] lists the nodes left with no active element (the caller fixes or hides
//!    them: their rows of the system hold only mass).
//!
//! Definitions, on the *remaining* tetrahedra (active and not in `T_rm`):
//! - `T_v`, the tetrahedra around vertex `v`; two of them are adjacent when they share an edge,
//!   that is a second vertex besides `v`. `v` is **singular** when `T_v` is not connected: its
//!   pieces touch only at `v`.
//! - `T_e`, the tetrahedra around edge `e = (a, b)`; two of them are adjacent when they share a
//!   face, that is a third vertex besides `a` and `b`. `e` is **singular** when `T_e` is not
//!   connected: its pieces touch only along `e`.
//!
//! Removing an element changes `T_v` and `T_e` only for its own 4 vertices and 6 edges, so the
//! check visits the vertices and edges of the elements just removed and nothing else: the work
//! scales with the neighbourhoods touched, not with the mesh. The topology needed is the
//! node-to-tetrahedra [`Incidence`], built once per mesh.

use std::collections::HashSet;

use rayon::prelude::*;

use crate::element;
use crate::element::ElementState;
use crate::model::Model;

/// Node-to-tetrahedra incidence in CSR form: for node `n`, the tetrahedra that use it, in
/// ascending order.
///
/// Built once per mesh by a counting sort over the tetrahedra, `O(nodes + tets)` time and
/// `nodes + 1` offsets plus `4 tets` indices of memory; a lookup is a slice.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Incidence {
    /// `offsets[n]..offsets[n + 1]` indexes `tets` for node `n`.
    offsets: Vec<usize>,
    /// Tetrahedron indices, grouped by node, ascending within a node.
    tets: Vec<u32>,
}

impl Incidence {
    /// The incidence of `tets` over `num_nodes` nodes.
    ///
    /// Panics (a bug: meshes are validated when the model is built) if a tetrahedron names a
    /// node `>= num_nodes`.
    pub fn new(num_nodes: usize, tets: &[[u32; 4]]) -> Self {
        let mut offsets = vec![0usize; num_nodes + 1];
        for (t, nodes) in tets.iter().enumerate() {
            for &n in nodes {
                assert!((n as usize) < num_nodes, "tetrahedron {t}: node {n} out of range ({num_nodes} nodes)");
                offsets[n as usize + 1] += 1;
            }
        }
        for n in 0..num_nodes {
            offsets[n + 1] += offsets[n];
        }
        // Fill in tetrahedron order, so that each node's list comes out ascending.
        let mut cursor = offsets[..num_nodes].to_vec();
        let mut list = vec![0u32; offsets[num_nodes]];
        for (t, nodes) in tets.iter().enumerate() {
            for &n in nodes {
                let c = &mut cursor[n as usize];
                list[*c] = t as u32;
                *c += 1;
            }
        }
        Self { offsets, tets: list }
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of (node, tetrahedron) pairs: 4 per tetrahedron.
    pub fn num_incidences(&self) -> usize {
        self.tets.len()
    }

    /// The tetrahedra that use `node`, ascending.
    pub fn tets_of(&self, node: u32) -> &[u32] {
        let n = node as usize;
        &self.tets[self.offsets[n]..self.offsets[n + 1]]
    }
}

/// The elements a fracture step removes, from [`close_singularities`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Removal {
    /// All of `T_rm`: the active candidates and the elements added to avoid singularities,
    /// ascending, each once. Every one was active before the call.
    pub removed: Vec<u32>,
    /// How many of `removed` singularity avoidance added (not candidates).
    pub extra: usize,
    /// Of those, elements of regions that never break (no fracture threshold): avoidance took
    /// them because both sides of a pinch held such elements (else it takes the side without
    /// them).
    pub protected: usize,
    /// Passes of METHOD 7 steps 2-3: each checks the vertices and edges of the elements the pass
    /// before added (the first, those of the candidates). The last pass finds nothing; 0 when no
    /// candidate was active.
    pub iterations: usize,
}

/// `max |s_i| / s_max` per element (the paper's Fig. 14 colouring) from the element records of
/// the last element phase, with `sigma = s_e / V_e`; 0 for regions without a threshold.
pub fn stress_ratios(model: &Model, states: &[ElementState]) -> Vec<f64> {
    states
        .iter()
        .enumerate()
        .map(|(e, st)| match model.materials[model.mesh.region[e] as usize].fracture_threshold_pa {
            Some(t) => element::fracture_ratio(&st.s.map(|x| x / model.elements.volume[e]), t),
            None => 0.0,
        })
        .collect()
}

/// The fracture criterion (METHOD 7 step 1): the active elements `e` (mask `> 0`) of regions
/// with a threshold `s_max` whose stress `sigma = s_e / V_e` has `max |s_i| / s_max > 1`
/// ([`element::fracture_ratio`]), ascending. `states[e].s` is `V R sigma R^T` from the element
/// phase ([`crate::backend::Simulator::element_states`]); rotation does not change the eigenvalues.
///
/// Regions without a threshold never fracture; a scene with no threshold anywhere costs
/// nothing. An element whose stress is not finite is not a candidate (the step reports it as
/// non-finite). Elements with `||sigma||_F^2 < (1 - 1e-6) s_max^2` skip the eigen-solve, since
/// `max |s_i| <= ||sigma||_F`: the result is the same. Parallel over elements.
pub fn detect(model: &Model, states: &[ElementState], active: &[f64]) -> Vec<u32> {
    let ne = model.num_tets();
    assert_eq!(states.len(), ne, "one element state per tetrahedron");
    assert_eq!(active.len(), ne, "one mask value per tetrahedron");
    if model.materials.iter().all(|m| m.fracture_threshold_pa.is_none()) {
        return Vec::new();
    }
    let (region, materials, volume) = (&model.mesh.region, &model.materials, &model.elements.volume);
    (0..ne)
        .into_par_iter()
        .with_min_len(1024)
        .filter(|&e| {
            let live = active[e] > 0.0;
            if !live {
                return false;
            }
            let Some(s_max) = materials[region[e] as usize].fracture_threshold_pa else {
                return false;
            };
            let inv_v = 1.0 / volume[e];
            let sigma = states[e].s.map(|x| x * inv_v);
            let [xx, yy, zz, xy, xz, yz] = sigma;
            let frobenius2 = xx * xx + yy * yy + zz * zz + 2.0 * (xy * xy + xz * xz + yz * yz);
            if !frobenius2.is_finite() || frobenius2 < (1.0 - 1e-6) * s_max * s_max {
                return false;
            }
            element::fracture_ratio(&sigma, s_max) > 1.0
        })
        .map(|e| e as u32)
        .collect()
}

/// Singularity avoidance (METHOD 7 steps 2-4): the candidates plus the elements that must go
/// with them so that no vertex or edge of the remaining mesh is singular.
///
/// `T_rm` starts as the active `candidates` (inactive ones and repeats are ignored). Each pass
/// takes the elements added to `T_rm` by the pass before (the first: the candidates) and checks,
/// as if `T_rm` were gone, first each of their vertices, then each of their edges, in ascending
/// order:
/// - the remaining set around it (`T_v` or `T_e`, see the [module docs](self)) is split into the
///   component of its lowest-numbered tetrahedron, grown through shared edges (vertex) or
///   shared faces (edge), and the rest;
/// - if the rest is not empty the vertex or edge is singular: the smaller of the two sets (the
///   component on a tie) joins `T_rm`, and the same vertex or edge is checked again until it is
///   not singular (a set around it may fall into more than two pieces).
///
/// Passes repeat until one adds nothing. Only the vertices and edges of removed elements can
/// change, so a mesh without singularities before the call has none after it. Sizes are
/// compared by element count here; [`close_singularities_by`] compares volumes and spares
/// regions that never break. Work and memory scale with the elements removed and their
/// neighbourhoods, not with the mesh.
///
/// `incidence` must be built from `tets`; `active` is the mask (1 active, 0 removed).
pub fn close_singularities(tets: &[[u32; 4]], incidence: &Incidence, active: &[f64], candidates: &[u32]) -> Removal {
    close_singularities_by(tets, incidence, active, candidates, &SideRule::default())
}

/// Which side of a pinch singularity avoidance removes.
#[derive(Clone, Copy, Debug, Default)]
pub struct SideRule<'a> {
    /// Per element: rest volume. The smaller side by volume goes (METHOD 7); empty: by
    /// element count.
    pub volume: &'a [f64],
    /// Per element: never breaks (its region has no fracture threshold). A side without such
    /// elements goes in preference to one with them; when both have them the smaller goes and
    /// its protected elements are counted ([`Removal::protected`]). Empty: none is protected.
    pub protected: &'a [bool],
}

impl SideRule<'_> {
    fn size(&self, side: impl Iterator<Item = u32>) -> (f64, usize) {
        side.fold((0.0, 0), |(v, p), t| {
            let t = t as usize;
            let v = v + self.volume.get(t).copied().unwrap_or(1.0);
            (v, p + usize::from(self.protected.get(t).copied().unwrap_or(false)))
        })
    }
}

/// [`close_singularities`] with the side of each pinch chosen by `rule`: the side without
/// never-breaking elements if exactly one side is so, else the smaller by volume (the
/// component of the lowest-numbered tetrahedron on a tie).
pub fn close_singularities_by(
    tets: &[[u32; 4]],
    incidence: &Incidence,
    active: &[f64],
    candidates: &[u32],
    rule: &SideRule<'_>,
) -> Removal {
    assert_eq!(active.len(), tets.len(), "one mask value per tetrahedron");
    assert_eq!(incidence.num_incidences(), 4 * tets.len(), "incidence built for another mesh");
    let mut rm: HashSet<u32> = HashSet::with_capacity(2 * candidates.len());
    let frontier: Vec<u32> = candidates.iter().copied().filter(|&t| active[t as usize] > 0.0 && rm.insert(t)).collect();
    let initial = frontier.len();
    close_from(tets, incidence, active, rule, rm, frontier, initial, None)
}

/// The singularities a mesh has before anything is removed (a mesher's pinches: two parts of
/// the volume that touch at a vertex or along an edge only), closed by the rule of
/// [`close_singularities_by`]: every vertex and every edge of the active elements is checked
/// once, then the vertices and edges of what that removed, until a pass adds nothing.
/// [`Removal::extra`] is the number removed (there are no candidates). `O(nodes + tets)` work
/// for the first pass.
///
/// Fracture keeps a mesh free of singularities only if it starts free of them (see
/// [`close_singularities`]); a piece held by a vertex or an edge alone turns about it at no
/// elastic cost, a near-mechanism that only the mass term holds, which slows every solver and
/// lets an iterative one stop far from the answer.
pub fn close_mesh_singularities(
    tets: &[[u32; 4]],
    incidence: &Incidence,
    active: &[f64],
    rule: &SideRule<'_>,
) -> Removal {
    assert_eq!(active.len(), tets.len(), "one mask value per tetrahedron");
    assert_eq!(incidence.num_incidences(), 4 * tets.len(), "incidence built for another mesh");
    let live = || tets.iter().zip(active).filter(|(_, a)| **a > 0.0).map(|(t, _)| t);
    let mut verts: Vec<u32> = live().flatten().copied().collect();
    verts.sort_unstable();
    verts.dedup();
    let mut edges: Vec<(u32, u32)> = live().flat_map(tet_edges).collect();
    edges.par_sort_unstable();
    edges.dedup();
    close_from(tets, incidence, active, rule, HashSet::new(), Vec::new(), 0, Some(ToCheck { verts, edges }))
}

/// The six edges of a tetrahedron, each as (lower, higher) node.
fn tet_edges(n: &[u32; 4]) -> impl Iterator<Item = (u32, u32)> + '_ {
    (0..4).flat_map(move |i| (i + 1..4).map(move |j| (n[i].min(n[j]), n[i].max(n[j]))))
}

/// Vertices and edges (lower, higher node) a pass checks.
struct ToCheck {
    verts: Vec<u32>,
    edges: Vec<(u32, u32)>,
}

/// The passes of [`close_singularities_by`] from `T_rm = rm`: the first checks `first` (the
/// vertices and edges to check) or else those of `frontier`; each later pass those of the
/// elements the pass before added.
#[allow(clippy::too_many_arguments)]
fn close_from(
    tets: &[[u32; 4]],
    incidence: &Incidence,
    active: &[f64],
    rule: &SideRule<'_>,
    mut rm: HashSet<u32>,
    mut frontier: Vec<u32>,
    initial: usize,
    mut first: Option<ToCheck>,
) -> Removal {
    let mut iterations = 0;
    let mut scratch = Scratch::default();
    let mut verts: Vec<u32> = Vec::new();
    let mut edges: Vec<(u32, u32)> = Vec::new();
    let mut next: Vec<u32> = Vec::new();
    let mut protected = 0;
    while !frontier.is_empty() || first.is_some() {
        iterations += 1;
        if let Some(c) = first.take() {
            verts = c.verts;
            edges = c.edges;
        } else {
            verts.clear();
            edges.clear();
            for &t in &frontier {
                let n = &tets[t as usize];
                verts.extend_from_slice(n);
                edges.extend(tet_edges(n));
            }
            verts.sort_unstable();
            verts.dedup();
            edges.sort_unstable();
            edges.dedup();
        }
        next.clear();
        for &v in &verts {
            loop {
                scratch.ring.clear();
                let around = incidence.tets_of(v).iter().copied();
                scratch.ring.extend(around.filter(|&t| active[t as usize] > 0.0 && !rm.contains(&t)));
                if !scratch.smaller_side(tets, 2, rule) {
                    break;
                }
                for &t in &scratch.side {
                    protected += usize::from(rule.protected.get(t as usize).copied().unwrap_or(false));
                    rm.insert(t);
                    next.push(t);
                }
            }
        }
        for &(a, b) in &edges {
            loop {
                scratch.ring.clear();
                let around = incidence.tets_of(a).iter().copied();
                scratch.ring.extend(
                    around.filter(|&t| active[t as usize] > 0.0 && !rm.contains(&t) && tets[t as usize].contains(&b)),
                );
                if !scratch.smaller_side(tets, 3, rule) {
                    break;
                }
                for &t in &scratch.side {
                    protected += usize::from(rule.protected.get(t as usize).copied().unwrap_or(false));
                    rm.insert(t);
                    next.push(t);
                }
            }
        }
        std::mem::swap(&mut frontier, &mut next);
    }
    let mut removed: Vec<u32> = rm.into_iter().collect();
    removed.sort_unstable();
    Removal { extra: removed.len() - initial, removed, iterations, protected }
}

/// Buffers of one [`close_singularities`] call, sized by the largest neighbourhood visited.
#[derive(Default)]
struct Scratch {
    /// The remaining tetrahedra around the vertex or edge being checked, ascending.
    ring: Vec<u32>,
    /// Membership of `ring[i]` in the component of `ring[0]`.
    in_component: Vec<bool>,
    /// Depth-first stack of `ring` positions.
    stack: Vec<usize>,
    /// The smaller side, when the check finds a singularity.
    side: Vec<u32>,
}

impl Scratch {
    /// Grows the component of `ring[0]` through pairs that share at least `min_shared` nodes
    /// (2: an edge, around a vertex; 3: a face, around an edge). Returns whether it misses part
    /// of `ring` (a singularity), and then leaves the side to remove by `rule` (the component
    /// on a tie) in `side`.
    fn smaller_side(&mut self, tets: &[[u32; 4]], min_shared: usize, rule: &SideRule<'_>) -> bool {
        let ring = &self.ring;
        if ring.len() < 2 {
            return false;
        }
        self.in_component.clear();
        self.in_component.resize(ring.len(), false);
        self.in_component[0] = true;
        self.stack.clear();
        self.stack.push(0);
        let mut size = 1;
        while let Some(i) = self.stack.pop() {
            let a = &tets[ring[i] as usize];
            for j in 0..ring.len() {
                if !self.in_component[j] && shared_nodes(a, &tets[ring[j] as usize]) >= min_shared {
                    self.in_component[j] = true;
                    size += 1;
                    self.stack.push(j);
                }
            }
        }
        if size == ring.len() {
            return false;
        }
        let side_of = |c: bool| ring.iter().zip(&self.in_component).filter(move |&(_, &m)| m == c).map(|(&t, _)| t);
        let (inside, outside) = (rule.size(side_of(true)), rule.size(side_of(false)));
        let take_component = match (inside.1 == 0, outside.1 == 0) {
            (true, false) => true,
            (false, true) => false,
            _ => inside.0 <= outside.0,
        };
        self.side.clear();
        self.side.extend(ring.iter().zip(&self.in_component).filter(|&(_, &c)| c == take_component).map(|(&t, _)| t));
        true
    }
}

/// Number of nodes two tetrahedra have in common.
fn shared_nodes(a: &[u32; 4], b: &[u32; 4]) -> usize {
    a.iter().filter(|n| b.contains(n)).count()
}

/// Zeroes the mask of every element in `removal.removed` (METHOD 7: removed elements stay in the
/// lists with zero contribution).
pub fn apply(active: &mut [f64], removal: &Removal) {
    for &t in &removal.removed {
        active[t as usize] = 0.0;
    }
}

/// Nodes that no active element (mask `> 0`) uses, ascending; nodes no tetrahedron names count
/// too. One pass over the tetrahedra.
pub fn orphan_nodes(num_nodes: usize, tets: &[[u32; 4]], active: &[f64]) -> Vec<u32> {
    assert_eq!(active.len(), tets.len(), "one mask value per tetrahedron");
    let mut used = vec![false; num_nodes];
    for (nodes, &w) in tets.iter().zip(active) {
        if w > 0.0 {
            for &n in nodes {
                used[n as usize] = true;
            }
        }
    }
    (0..num_nodes as u32).filter(|&n| !used[n as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;
    use crate::mesh::TetMesh;
    use crate::mesh::generate::{SplitMix64, box_grid};

    /// Tetrahedra `(0, 1, 2 + j, 3 + j)` around the edge `(0, 1)`: `count` of them, consecutive
    /// ones sharing a face; `closed` wraps the last ring node back to the first.
    fn edge_fan(count: u32, closed: bool) -> (usize, Vec<[u32; 4]>) {
        let ring = if closed { count } else { count + 1 };
        let tets = (0..count).map(|j| [0, 1, 2 + j, 2 + (j + 1) % ring]).collect();
        (2 + ring as usize, tets)
    }

    fn remove(num_nodes: usize, tets: &[[u32; 4]], candidates: &[u32]) -> Removal {
        let inc = Incidence::new(num_nodes, tets);
        close_singularities(tets, &inc, &vec![1.0; tets.len()], candidates)
    }

    #[test]
    fn incidence_lists_each_nodes_tets_ascending() {
        let tets = [[0, 1, 2, 3], [1, 2, 3, 4], [0, 4, 5, 6], [2, 3, 4, 6]];
        let inc = Incidence::new(8, &tets);
        assert_eq!(inc.num_nodes(), 8);
        assert_eq!(inc.num_incidences(), 16);
        assert_eq!(inc.tets_of(0), &[0, 2]);
        assert_eq!(inc.tets_of(3), &[0, 1, 3]);
        assert_eq!(inc.tets_of(4), &[1, 2, 3]);
        assert_eq!(inc.tets_of(7), &[] as &[u32]);
        let mesh = box_grid([3, 4, 2], [1.0; 3]);
        let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
        for n in 0..mesh.num_nodes() as u32 {
            let brute: Vec<u32> = (0..mesh.num_tets() as u32).filter(|&t| mesh.tets[t as usize].contains(&n)).collect();
            assert_eq!(inc.tets_of(n), &brute[..], "node {n}");
        }
    }

    #[test]
    fn open_edge_fan_cut_in_two_loses_the_smaller_side() {
        // 5 tetrahedra around edge (0, 1); removing the second leaves {0} and {2, 3, 4}, which
        // touch only along the edge: {0} goes too.
        let (n, tets) = edge_fan(5, false);
        let r = remove(n, &tets, &[1]);
        assert_eq!(r, Removal { removed: vec![0, 1], extra: 1, iterations: 2, protected: 0 });
        // Removing the end of the fan leaves it connected.
        assert_eq!(remove(n, &tets, &[4]), Removal { removed: vec![4], extra: 0, iterations: 1, protected: 0 });
    }

    /// The side of a pinch by volume and protection (METHOD 7 asks for the smaller volume): the
    /// fan of five cut at its second element leaves {0} and {2, 3, 4}; with element 0 ten times
    /// the others' volume, {2, 3, 4} is the smaller side although it has more elements.
    #[test]
    fn avoidance_removes_the_smaller_volume_and_spares_regions_that_never_break() {
        let (n, tets) = edge_fan(5, false);
        let inc = Incidence::new(n, &tets);
        let all = vec![1.0; 5];
        let volume = [10.0, 1.0, 1.0, 1.0, 1.0];
        let by = |protected: &[bool]| {
            close_singularities_by(&tets, &inc, &all, &[1], &SideRule { volume: &volume, protected })
        };
        let r = by(&[]);
        assert_eq!((r.removed, r.protected), (vec![1, 2, 3, 4], 0), "the smaller volume, not the fewer elements");
        // {2, 3, 4} never breaks: the other side goes, larger as it is.
        let r = by(&[false, false, true, true, true]);
        assert_eq!((r.removed, r.protected), (vec![0, 1], 0));
        // Both sides never break: the smaller volume goes and its protected elements are counted.
        let r = by(&[true, false, true, true, true]);
        assert_eq!((r.removed, r.protected), (vec![1, 2, 3, 4], 3));
    }

    #[test]
    fn closed_edge_fan_cut_twice_loses_the_shorter_arc() {
        // 8 tetrahedra around an interior edge; one cut leaves an open fan, two cuts leave the
        // arcs {1, 2} and {4, 5, 6, 7}.
        let (n, tets) = edge_fan(8, true);
        assert_eq!(remove(n, &tets, &[3]).extra, 0);
        assert_eq!(
            remove(n, &tets, &[3, 0]),
            Removal { removed: vec![0, 1, 2, 3], extra: 2, iterations: 2, protected: 0 }
        );
        // A tie (arcs {1, 2, 3} and {5, 6, 7}): the component of the lowest-numbered one goes.
        assert_eq!(remove(n, &tets, &[0, 4]).removed, vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn candidates_already_removed_or_repeated_are_ignored() {
        let (n, tets) = edge_fan(5, false);
        let inc = Incidence::new(n, &tets);
        let mut active = vec![1.0; 5];
        active[1] = 0.0;
        // Element 1 is already gone; removing 3 as well leaves {0}, {2} and {4} around the edge.
        let r = close_singularities(&tets, &inc, &active, &[3, 1, 3]);
        assert_eq!(r.removed, vec![0, 2, 3]);
        assert_eq!(r.extra, 2);
        assert_eq!(close_singularities(&tets, &inc, &active, &[]), Removal::default());
        apply(&mut active, &r);
        assert_eq!(active, [0.0, 0.0, 0.0, 0.0, 1.0]);
        // Tetrahedron 4 = (0, 1, 6, 7) is all that is left.
        assert_eq!(orphan_nodes(n, &tets, &active), vec![2, 3, 4, 5]);
    }

    #[test]
    fn orphan_nodes_match_a_scan() {
        let mesh = box_grid([3, 3, 3], [1.0; 3]);
        let mut rng = SplitMix64(7);
        let active: Vec<f64> = (0..mesh.num_tets()).map(|_| if rng.next_f64() < 0.7 { 0.0 } else { 1.0 }).collect();
        let orphans = orphan_nodes(mesh.num_nodes(), &mesh.tets, &active);
        for n in 0..mesh.num_nodes() as u32 {
            let used = mesh.tets.iter().zip(&active).any(|(t, &w)| w > 0.0 && t.contains(&n));
            assert_eq!(orphans.contains(&n), !used, "node {n}");
        }
    }

    #[test]
    fn detect_matches_the_ratio_and_skips_regions_without_threshold() {
        let mut mesh: TetMesh = box_grid([3, 3, 3], [1.0; 3]);
        let ne = mesh.num_tets();
        mesh.region = (0..ne).map(|e| (e % 2) as u16).collect();
        let materials =
            vec![Material { fracture_threshold_pa: Some(100.0), ..Material::SOFT_TISSUE }, Material::SOFT_TISSUE];
        let model = Model::new(mesh, materials).expect("valid model");
        let mut rng = SplitMix64(11);
        let mut states = vec![ElementState::default(); ne];
        // Each stress is R diag(s1, s2, s3) R^T with a random rotation R and principal values
        // chosen here, so whether max |s_i| exceeds the threshold is known without an
        // eigen-solve (the criterion's own function is not the reference).
        let mut expected = Vec::new();
        for (e, st) in states.iter_mut().enumerate() {
            let principal = [(); 3].map(|_| 200.0 * (2.0 * rng.next_f64() - 1.0));
            let axis = nalgebra::Vector3::new(rng.next_f64() - 0.5, rng.next_f64() - 0.5, rng.next_f64() - 0.5);
            let rot = nalgebra::Rotation3::new(axis * 6.0).into_inner();
            let m = rot * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(principal)) * rot.transpose();
            let sigma = [m[(0, 0)], m[(1, 1)], m[(2, 2)], m[(0, 1)], m[(0, 2)], m[(1, 2)]];
            st.s = sigma.map(|x| x * model.elements.volume[e]);
            let above = principal.iter().map(|p| p.abs()).fold(0.0, f64::max) > 100.0;
            // Away from the threshold by more than rounding (the ulp-level cases are below).
            let margin = principal.iter().all(|p| (p.abs() - 100.0).abs() > 1e-6);
            expected.push(if margin { Some(above) } else { None });
        }
        // A uniaxial stress just above the threshold, whose norm is its only principal value.
        states[0].s = [100.0 * (1.0 + 1e-9) * model.elements.volume[0], 0.0, 0.0, 0.0, 0.0, 0.0];
        states[2].s = [100.0 * (1.0 - 1e-9) * model.elements.volume[2], 0.0, 0.0, 0.0, 0.0, 0.0];
        (expected[0], expected[2]) = (Some(true), Some(false));
        states[4].s = [f64::NAN; 6];
        let mut active = vec![1.0; ne];
        active[6] = 0.0;
        let found = detect(&model, &states, &active);
        let brute: Vec<u32> = (0..ne)
            .filter(|&e| e % 2 == 0 && e != 4 && active[e] > 0.0)
            .filter(|&e| expected[e].expect("no principal value within rounding of the threshold"))
            .map(|e| e as u32)
            .collect();
        assert_eq!(found, brute);
        assert!(found.contains(&0) && !found.contains(&2));
        assert!(found.len() > 5 && found.len() < ne / 2, "{} candidates", found.len());
        // No threshold anywhere: nothing is computed or found.
        let plain = Model::new(box_grid([2, 2, 2], [1.0; 3]), vec![Material::SOFT_TISSUE]).expect("valid model");
        let states = vec![ElementState { s: [1e9; 6], ..Default::default() }; plain.num_tets()];
        assert!(detect(&plain, &states, &vec![1.0; plain.num_tets()]).is_empty());
    }
}
