//! Carving a mesh: keeping a subset of its tetrahedra.

use super::TetMesh;

/// The tetrahedra marked `keep` (one flag per tetrahedron), with unused nodes dropped and the
/// rest renumbered in their order (carving a scene out of a grid).
pub fn compact(mesh: &TetMesh, keep: &[bool]) -> TetMesh {
    let mut new_index = vec![u32::MAX; mesh.num_nodes()];
    let mut rest = Vec::new();
    let mut tets = Vec::new();
    let mut region = Vec::new();
    for (t, nodes) in mesh.tets.iter().enumerate() {
        if keep[t] {
            tets.push(nodes.map(|n| n));
            region.push(mesh.region[t]);
        }
    }
    let mut used = vec![false; mesh.num_nodes()];
    for t in &tets {
        for &n in t {
            used[n as usize] = true;
        }
    }
    for (i, &u) in used.iter().enumerate() {
        if u {
            new_index[i] = rest.len() as u32;
            rest.push(mesh.rest[i]);
        }
    }
    for t in &mut tets {
        for n in t.iter_mut() {
            *n = new_index[*n as usize];
        }
    }
    TetMesh { rest, tets, region }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::box_grid;

    #[test]
    fn compact_keeps_the_marked_tets_and_only_their_nodes_in_order() {
        let m = box_grid([3, 2, 2], [2.0, 1.0, 1.0]);
        let keep: Vec<bool> = (0..m.num_tets()).map(|t| t < m.num_tets() / 2).collect();
        let c = compact(&m, &keep);
        assert_eq!(c.num_tets(), m.num_tets() / 2);
        assert!(c.num_nodes() < m.num_nodes());
        for (t, nodes) in c.tets.iter().enumerate() {
            for (a, &n) in nodes.iter().enumerate() {
                assert_eq!(c.rest[n as usize], m.rest[m.tets[t][a] as usize]);
            }
        }
        let all = compact(&m, &vec![true; m.num_tets()]);
        assert_eq!(all, m);
    }
}
