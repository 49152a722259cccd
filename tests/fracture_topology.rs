//! Fracture topology (METHOD 7): singularity avoidance on hand-built fans around a vertex and
//! around an edge, random removal batches on box meshes checked by an independent brute-force
//! singularity finder (proptest), and the criterion and removal on a stretched box.

mod common;

use std::collections::BTreeSet;

use fissure::fracture::{self, Incidence, Removal};
use fissure::mesh::TetMesh;
use fissure::mesh::generate::{SplitMix64, box_grid};
use fissure::{Material, Motion};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

// ---------------------------------------------------------------------------------------------
// Brute-force checker: shares no code with the module. It scans every tetrahedron for every
// vertex and every edge and joins pieces with a naive union-find.

/// Naive union-find over `0..n`.
struct Dsu(Vec<usize>);

impl Dsu {
    fn new(n: usize) -> Self {
        Dsu((0..n).collect())
    }
    fn find(&mut self, mut i: usize) -> usize {
        while self.0[i] != i {
            i = self.0[i];
        }
        i
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        self.0[ra] = rb;
    }
    fn pieces(&mut self) -> usize {
        (0..self.0.len()).filter(|&i| self.find(i) == i).count()
    }
}

/// Number of pieces of `group` (tetrahedron indices) when two tetrahedra are joined if they have
/// at least `common` nodes in common.
fn pieces(tets: &[[u32; 4]], group: &[usize], common: usize) -> usize {
    let mut dsu = Dsu::new(group.len());
    for i in 0..group.len() {
        for j in 0..group.len() {
            let n = tets[group[i]].iter().filter(|x| tets[group[j]].contains(x)).count();
            if i != j && n >= common {
                dsu.union(i, j);
            }
        }
    }
    dsu.pieces()
}

/// Singular vertices (the active tetrahedra around them, joined through shared edges, fall into
/// several pieces) and singular edges (joined through shared faces), over the whole mesh.
fn singularities(tets: &[[u32; 4]], active: &[f64]) -> (Vec<u32>, Vec<(u32, u32)>) {
    let alive: Vec<usize> = (0..tets.len()).filter(|&t| active[t] != 0.0).collect();
    let mut vertices = BTreeSet::new();
    let mut edges = BTreeSet::new();
    for &t in &alive {
        for a in 0..4 {
            vertices.insert(tets[t][a]);
            for b in 0..4 {
                if tets[t][a] < tets[t][b] {
                    edges.insert((tets[t][a], tets[t][b]));
                }
            }
        }
    }
    let singular_vertices = vertices
        .into_iter()
        .filter(|v| {
            let around: Vec<usize> = alive.iter().copied().filter(|&t| tets[t].contains(v)).collect();
            pieces(tets, &around, 2) > 1
        })
        .collect();
    let singular_edges = edges
        .into_iter()
        .filter(|(a, b)| {
            let around: Vec<usize> =
                alive.iter().copied().filter(|&t| tets[t].contains(a) && tets[t].contains(b)).collect();
            pieces(tets, &around, 3) > 1
        })
        .collect();
    (singular_vertices, singular_edges)
}

fn assert_no_singularity(tets: &[[u32; 4]], active: &[f64]) {
    let (v, e) = singularities(tets, active);
    assert!(v.is_empty() && e.is_empty(), "singular vertices {v:?}, singular edges {e:?}");
}

// ---------------------------------------------------------------------------------------------
// Hand-built meshes.

/// Cones from an apex (node 0) over a strip of `count` triangles `(q_i, q_i+1, q_i+2)` zigzagging
/// along a plane (nodes 1..): tetrahedron `i` is `(0, 1 + i, 2 + i, 3 + i)`. All tetrahedra meet
/// at the apex; tetrahedra `i` and `i + 3` or further apart share only the apex.
fn vertex_strip(count: u32) -> TetMesh {
    let mut rest = vec![[1.5, 0.5, 0.0]];
    rest.extend((0..count + 2).map(|i| [0.5 * i as f64, (i % 2) as f64, 1.0]));
    let tets = (0..count).map(|i| [0, 1 + i, 2 + i, 3 + i]).collect();
    valid(TetMesh::new(rest, tets))
}

/// `count` tetrahedra around the edge from node 0 `(0, 0, -1)` to node 1 `(0, 0, 1)`: tetrahedron
/// `j` is `(0, 1, r_j, r_j+1)` with ring nodes at angles `j pi / 4` in the plane `z = 0`.
/// `closed` (with `count = 8`) goes all the way round, making the edge interior.
fn edge_fan(count: u32, closed: bool) -> TetMesh {
    let ring = if closed { count } else { count + 1 };
    let mut rest = vec![[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]];
    rest.extend((0..ring).map(|j| {
        let a = j as f64 * std::f64::consts::FRAC_PI_4;
        [a.cos(), a.sin(), 0.0]
    }));
    let tets = (0..count).map(|j| [0, 1, 2 + j, 2 + (j + 1) % ring]).collect();
    valid(TetMesh::new(rest, tets))
}

/// Orients and validates a hand-built mesh, and checks it starts without singularities.
fn valid(mut mesh: TetMesh) -> TetMesh {
    mesh.fix_orientation();
    mesh.validate().expect("hand-built mesh is valid");
    assert_no_singularity(&mesh.tets, &vec![1.0; mesh.num_tets()]);
    mesh
}

/// Removes `candidates` from the whole of `mesh`, checks the result, returns what was removed.
fn remove_from(mesh: &TetMesh, candidates: &[u32]) -> Removal {
    let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
    let mut active = vec![1.0; mesh.num_tets()];
    let r = fracture::close_singularities(&mesh.tets, &inc, &active, candidates);
    fracture::apply(&mut active, &r);
    assert_no_singularity(&mesh.tets, &active);
    println!("remove {candidates:?}: removed {:?}, {} extra, {} passes", r.removed, r.extra, r.iterations);
    r
}

#[test]
fn parts_touching_at_a_vertex_lose_the_smaller_side() {
    // A single removal cannot pinch a vertex of a mesh without singularities (both sides would
    // have to share an edge with the removed element through the same vertex, so the pinch is
    // at an edge): two adjacent elements go. Strip of 5: {0, 1} and {4} touch only at the apex.
    let mesh = vertex_strip(5);
    let mut cut = vec![1.0; 5];
    cut[2] = 0.0;
    cut[3] = 0.0;
    assert_eq!(singularities(&mesh.tets, &cut), (vec![0], vec![]), "the apex is pinched, no edge is");
    assert_eq!(remove_from(&mesh, &[2, 3]), Removal { removed: vec![2, 3, 4], extra: 1, iterations: 2, protected: 0 });
    // Strip of 7: {0} against {3, 4, 5, 6}, then {0, 1, 2, 3} against {6}.
    let mesh = vertex_strip(7);
    assert_eq!(remove_from(&mesh, &[1, 2]), Removal { removed: vec![0, 1, 2], extra: 1, iterations: 2, protected: 0 });
    assert_eq!(remove_from(&mesh, &[4, 5]), Removal { removed: vec![4, 5, 6], extra: 1, iterations: 2, protected: 0 });
    // One element of the strip: the pinch is at the edge (apex, node 4) between 1 and 3, a tie,
    // so 1 goes; that pinches the apex between {0} and {3, 4} on the next pass, and 0 goes.
    let mesh = vertex_strip(5);
    let mut cut = vec![1.0; 5];
    cut[2] = 0.0;
    assert_eq!(singularities(&mesh.tets, &cut), (vec![], vec![(0, 4)]));
    assert_eq!(remove_from(&mesh, &[2]), Removal { removed: vec![0, 1, 2], extra: 2, iterations: 3, protected: 0 });
}

#[test]
fn parts_touching_along_an_edge_lose_the_smaller_side() {
    // Open fan of 6 around the edge (0, 1).
    let mesh = edge_fan(6, false);
    let mut cut = vec![1.0; 6];
    cut[1] = 0.0;
    assert_eq!(singularities(&mesh.tets, &cut), (vec![], vec![(0, 1)]), "only the axis is pinched");
    assert_eq!(remove_from(&mesh, &[1]), Removal { removed: vec![0, 1], extra: 1, iterations: 2, protected: 0 });
    assert_eq!(remove_from(&mesh, &[4]), Removal { removed: vec![4, 5], extra: 1, iterations: 2, protected: 0 });
    assert_eq!(remove_from(&mesh, &[5]), Removal { removed: vec![5], extra: 0, iterations: 1, protected: 0 });
    // Closed fan of 8: one cut opens it, two cut it into arcs {1, 2} and {4, 5, 6, 7}; on a tie
    // ({1, 2, 3} against {5, 6, 7}) the component of the lowest-numbered element goes.
    let mesh = edge_fan(8, true);
    assert_eq!(remove_from(&mesh, &[3]).extra, 0);
    assert_eq!(
        remove_from(&mesh, &[0, 3]),
        Removal { removed: vec![0, 1, 2, 3], extra: 2, iterations: 2, protected: 0 }
    );
    assert_eq!(remove_from(&mesh, &[4, 0]).removed, vec![0, 1, 2, 3, 4]);
    // Three cuts: arcs {1}, {3, 4}, {6, 7}; the axis is checked again until one arc is left.
    assert_eq!(
        remove_from(&mesh, &[0, 2, 5]),
        Removal { removed: vec![0, 1, 2, 3, 4, 5], extra: 3, iterations: 2, protected: 0 }
    );
}

// ---------------------------------------------------------------------------------------------
// Random batches on box meshes.

/// Applies `batches` one after another through `close_singularities` + `apply`, checking each
/// result against the brute-force finder and the bookkeeping of [`Removal`]. Returns, summed
/// over the batches, (active candidates, extra elements, largest pass count).
fn run_batches(mesh: &TetMesh, batches: &[Vec<u32>]) -> (usize, usize, usize) {
    let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
    let ne = mesh.num_tets();
    let mut active = vec![1.0; ne];
    assert_no_singularity(&mesh.tets, &active);
    let (mut candidates, mut extra, mut passes) = (0, 0, 0);
    for batch in batches {
        let batch: Vec<u32> = batch.iter().map(|&t| t % ne as u32).collect();
        let live: BTreeSet<u32> = batch.iter().copied().filter(|&t| active[t as usize] != 0.0).collect();
        let r = fracture::close_singularities(&mesh.tets, &inc, &active, &batch);
        let removed: BTreeSet<u32> = r.removed.iter().copied().collect();
        assert_eq!(removed.len(), r.removed.len(), "each element once");
        assert!(r.removed.windows(2).all(|w| w[0] < w[1]), "ascending");
        assert!(live.is_subset(&removed), "every active candidate is removed");
        assert!(r.removed.iter().all(|&t| active[t as usize] != 0.0), "only active elements are removed");
        assert_eq!(r.extra, removed.len() - live.len());
        assert_eq!(r.iterations == 0, live.is_empty());
        fracture::apply(&mut active, &r);
        let (v, e) = singularities(&mesh.tets, &active);
        assert!(v.is_empty() && e.is_empty(), "after {batch:?}: singular vertices {v:?}, edges {e:?}");
        let orphans = fracture::orphan_nodes(mesh.num_nodes(), &mesh.tets, &active);
        let brute: Vec<u32> = (0..mesh.num_nodes() as u32)
            .filter(|n| !mesh.tets.iter().zip(&active).any(|(t, &w)| w != 0.0 && t.contains(n)))
            .collect();
        assert_eq!(orphans, brute);
        // Nothing left to fix: an empty batch removes nothing.
        assert_eq!(fracture::close_singularities(&mesh.tets, &inc, &active, &[]), Removal::default());
        candidates += live.len();
        extra += r.extra;
        passes = passes.max(r.iterations);
    }
    (candidates, extra, passes)
}

proptest! {
    // Failures go to tests/fracture_topology.proptest-regressions (committed), replayed first.
    #![proptest_config(ProptestConfig {
        cases: 512,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    /// Any sequence of removal batches, on three box meshes (135, 120 and 120 tetrahedra), leaves
    /// no singular vertex or edge after each batch.
    #[test]
    fn random_batches_leave_no_singular_vertex_or_edge(
        nodes in prop_oneof![Just([4, 4, 4]), Just([5, 3, 4]), Just([3, 3, 7])],
        batches in prop::collection::vec(prop::collection::vec(0u32..10_000, 1..7), 1..12),
    ) {
        let mesh = box_grid(nodes, [1.0; 3]);
        run_batches(&mesh, &batches);
    }
}

/// A box mesh with a random subset of its tetrahedra taken out without singularity avoidance (a
/// mesher's output with pinches); `close_mesh_singularities` on what is left.
fn close_pinched(nodes: [usize; 3], taken: &[u32]) -> (TetMesh, Vec<f64>, Removal) {
    let mesh = box_grid(nodes, [1.0; 3]);
    let ne = mesh.num_tets();
    let mut active = vec![1.0; ne];
    for &t in taken {
        active[t as usize % ne] = 0.0;
    }
    let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
    let r = fracture::close_mesh_singularities(&mesh.tets, &inc, &active, &fracture::SideRule::default());
    (mesh, active, r)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    /// Whatever pinches a mesh starts with, closing them leaves no singular vertex or edge, takes
    /// only active tetrahedra, and removes nothing from a mesh that has none.
    #[test]
    fn closing_a_meshs_pinches_leaves_no_singular_vertex_or_edge(
        nodes in prop_oneof![Just([4, 4, 4]), Just([5, 3, 4])],
        taken in prop::collection::vec(0u32..10_000, 0..60),
    ) {
        let (mesh, mut active, r) = close_pinched(nodes, &taken);
        let (v, e) = singularities(&mesh.tets, &active);
        prop_assert!(r.removed.iter().all(|&t| active[t as usize] > 0.0));
        prop_assert_eq!(r.extra, r.removed.len());
        if v.is_empty() && e.is_empty() {
            prop_assert!(r.removed.is_empty(), "nothing to close, removed {:?}", r.removed);
        }
        fracture::apply(&mut active, &r);
        assert_no_singularity(&mesh.tets, &active);
        // Closed once, closed for good.
        let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
        let again = fracture::close_mesh_singularities(&mesh.tets, &inc, &active, &fracture::SideRule::default());
        prop_assert!(again.removed.is_empty());
    }
}

/// The pinches a hand-built strip of cones has once its middle goes (the two ends touch at the
/// apex only): the smaller side around the apex goes.
#[test]
fn a_mesh_whose_parts_touch_at_a_vertex_loses_the_smaller_side() {
    let mesh = vertex_strip(9);
    let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
    let mut active = vec![1.0; mesh.num_tets()];
    // Tetrahedra 0-1 and 5-8 remain: they share the apex only.
    for t in 2..5 {
        active[t] = 0.0;
    }
    let (v, _) = singularities(&mesh.tets, &active);
    assert_eq!(v, vec![0], "the apex is pinched");
    let r = fracture::close_mesh_singularities(&mesh.tets, &inc, &active, &fracture::SideRule::default());
    assert_eq!(r.removed, vec![0, 1], "the smaller side by count");
    fracture::apply(&mut active, &r);
    assert_no_singularity(&mesh.tets, &active);
}

/// Figures for the report: seeded random batches on a larger box, scattered and clustered (an
/// element and its face neighbours, like a crack front), all checked by the brute-force finder.
#[test]
fn seeded_batches_on_a_larger_box() {
    let mesh = box_grid([6, 6, 6], [1.0; 3]);
    let ne = mesh.num_tets() as u32;
    let inc = Incidence::new(mesh.num_nodes(), &mesh.tets);
    let mut rng = SplitMix64(2015);
    let mut below = |n: u32| (rng.next_u64() % n as u64) as u32;
    for clustered in [false, true] {
        let (mut candidates, mut extra, mut passes) = (0, 0, 0);
        for _ in 0..40 {
            let batches: Vec<Vec<u32>> = (0..8)
                .map(|_| {
                    let seed = below(ne);
                    if clustered {
                        // The seed and the elements sharing a face with it.
                        let s = mesh.tets[seed as usize];
                        let mut b: Vec<u32> = s
                            .iter()
                            .flat_map(|&n| inc.tets_of(n).iter().copied())
                            .filter(|&t| mesh.tets[t as usize].iter().filter(|n| s.contains(n)).count() >= 3)
                            .collect();
                        b.dedup();
                        b
                    } else {
                        (0..1 + below(4)).map(|_| below(ne)).collect()
                    }
                })
                .collect();
            let (c, e, p) = run_batches(&mesh, &batches);
            candidates += c;
            extra += e;
            passes = passes.max(p);
        }
        println!(
            "{} tets, {} batches: {candidates} candidates, {extra} extra removed by avoidance, at most {passes} passes",
            ne,
            if clustered { "clustered" } else { "scattered" }
        );
        assert!(candidates > 0);
    }
}

// ---------------------------------------------------------------------------------------------
// The criterion on a simulated box.

/// A 4 x 4 x 7 box stretched by its top face: the criterion picks the active elements whose
/// largest absolute principal stress exceeds the threshold (set between the stress levels found,
/// so that some but not all break), and the removal leaves no singularity; the next step runs.
#[test]
fn stretched_box_breaks_where_the_stress_exceeds_the_threshold() {
    let mat = Material { fracture_threshold_pa: None, ..common::material(1000.0, 0.4) };
    let top = Motion::Translate { velocity_m_per_s: [0.0, 0.0, 0.01] };
    let mut sim = common::pushed_box([4, 4, 7], [0.03, 0.03, 0.06], mat, top, common::settings(0.1, 1e-8, 500));
    let mut state = sim.rest_state();
    // The element phase runs at the start of a step: after the second step the states hold the
    // stresses of the stretched positions the first step left.
    for _ in 0..2 {
        sim.step(&mut state).expect("step");
    }
    let ne = sim.model.num_tets();
    // max |s_i| of a symmetric stress is its largest singular value: computed here by an SVD,
    // not by the criterion's own eigenvalue path.
    let stress = |sim: &fissure::Simulator, e: usize| {
        let v = sim.model.elements.volume[e];
        let [xx, yy, zz, xy, xz, yz] = sim.element_states()[e].s.map(|x| x / v);
        let m = nalgebra::Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
        m.singular_values().max()
    };
    let mut levels: Vec<f64> = (0..ne).map(|e| stress(&sim, e)).collect();
    levels.sort_by(f64::total_cmp);
    // The stresses are at the first step's positions: a 1 mm stretch of a 60 mm column (0.1 s
    // at 10 mm/s), E eps = 1000 / 60 Pa along the column, where most elements are (the
    // clamped ends, which hold the lateral contraction, raise it a little).
    let (median, uniaxial) = (levels[ne / 2], 1000.0 / 60.0);
    println!("stretched box: median element max |s_i| {median:.2} Pa, E eps {uniaxial:.2} Pa");
    assert!((0.8 * uniaxial..1.25 * uniaxial).contains(&median), "median stress {median} Pa");
    let threshold = levels[ne * 9 / 10];
    assert!(threshold > 1.0 && levels[ne - 1] > threshold, "stress levels up to {} Pa", levels[ne - 1]);
    // No threshold: nothing breaks.
    // The mask the fracture functions are tried on (the simulator keeps its own).
    let mut active = sim.active().to_vec();
    assert!(fracture::detect(&sim.model, sim.element_states(), &active).is_empty());
    sim.model.materials[0].fracture_threshold_pa = Some(threshold);
    active[0] = 0.0;
    let found = fracture::detect(&sim.model, sim.element_states(), &active);
    let expected: Vec<u32> = (0..ne).filter(|&e| e != 0 && stress(&sim, e) > threshold).map(|e| e as u32).collect();
    assert_eq!(found, expected);
    active[0] = 1.0;
    let found = fracture::detect(&sim.model, sim.element_states(), &active);
    let inc = Incidence::new(sim.model.num_nodes(), &sim.model.mesh.tets);
    let r = fracture::close_singularities(&sim.model.mesh.tets, &inc, &active, &found);
    fracture::apply(&mut active, &r);
    assert_no_singularity(&sim.model.mesh.tets, &active);
    let orphans = fracture::orphan_nodes(sim.model.num_nodes(), &sim.model.mesh.tets, &active);
    println!(
        "stretched box: {ne} tets, threshold {threshold:.3} Pa, {} candidates, {} removed ({} extra, {} passes), {} orphan nodes",
        found.len(),
        r.removed.len(),
        r.extra,
        r.iterations,
        orphans.len()
    );
    assert!(!found.is_empty() && found.len() < ne / 5);
    // Orphan nodes hold only mass; the next step still solves.
    sim.step(&mut state).expect("step after removal");
}
