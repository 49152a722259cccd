//! Strength of connection and standard aggregation (Vanek, Mandel and Brezina 1996; pyamg's
//! `symmetric_strength_of_connection` and `standard_aggregation`).
//!
//! A level's unknowns are grouped into *nodes* of `b` block rows (`b = 1` on the finest level:
//! a mesh node, 3 DOFs; `b = 2` on coarser levels: an aggregate's 6 coarse DOFs). The coupling
//! of nodes `k != l` is the Frobenius norm of their `3b x 3b` block,
//! `s_kl = |A_kl|_F`, and the connection is strong when
//!
//! ```text
//! s_kl > 0   and   s_kl >= theta sqrt(s_kk s_ll)
//! ```
//!
//! (`theta = 0`: every stored, non-zero coupling; a block that element removal zeroed is not a
//! connection). Aggregation, on the strong graph `N(i)`:
//! 1. each node `i` none of whose strong neighbours is aggregated starts the aggregate
//!    `{i} + N(i)`;
//! 2. each node left joins the aggregate of a neighbour aggregated in pass 1;
//! 3. each node still left starts an aggregate with its unaggregated neighbours.
//!
//! Nodes with no strong neighbour stay unaggregated (a zero row of the prolongator: the
//! smoother alone treats them).

use crate::sparse::BlockCsr;

/// No aggregate.
pub(super) const NONE: u32 = u32::MAX;

/// The strong-connection graph of the nodes of `a` (`b` block rows per node), as adjacency
/// lists in CSR form `(ptr, adj)`, neighbours ascending, the node itself excluded.
pub(super) fn strength_graph(a: &BlockCsr, b: usize, theta: f64) -> (Vec<u32>, Vec<u32>) {
    assert!(b >= 1 && a.nrows.is_multiple_of(b), "block rows per node divide the rows");
    let n = a.nrows / b;
    let frob2 = |blk: &crate::sparse::Block| blk.iter().map(|v| v * v).sum::<f64>();
    // Squared norm of each node's own block.
    let mut diag = vec![0.0; n];
    for k in 0..n {
        for br in k * b..(k + 1) * b {
            for p in a.row_ptr[br] as usize..a.row_ptr[br + 1] as usize {
                if a.cols[p] as usize / b == k {
                    diag[k] += frob2(&a.values[p]);
                }
            }
        }
    }
    // Squared norms of the couplings, one node row at a time (`mark` stamps the touched nodes).
    let theta4 = theta.powi(4);
    let mut acc = vec![0.0; n];
    let mut mark = vec![NONE; n];
    let mut touched: Vec<u32> = Vec::new();
    let mut ptr = Vec::with_capacity(n + 1);
    ptr.push(0u32);
    let mut adj = Vec::new();
    for k in 0..n {
        touched.clear();
        for br in k * b..(k + 1) * b {
            for p in a.row_ptr[br] as usize..a.row_ptr[br + 1] as usize {
                let l = a.cols[p] as usize / b;
                if l != k {
                    if mark[l] != k as u32 {
                        mark[l] = k as u32;
                        acc[l] = 0.0;
                        touched.push(l as u32);
                    }
                    acc[l] += frob2(&a.values[p]);
                }
            }
        }
        touched.sort_unstable();
        for &l in &touched {
            let s2 = acc[l as usize];
            // s_kl >= theta sqrt(s_kk s_ll), squared twice (s2 are squared norms).
            if s2 > 0.0 && s2 * s2 >= theta4 * diag[k] * diag[l as usize] {
                adj.push(l);
            }
        }
        ptr.push(u32::try_from(adj.len()).expect("strength graph fits u32 indices"));
    }
    (ptr, adj)
}

/// The distance-2 graph of `(ptr, adj)`: `N2(i) = N(i) + N(N(i)) - {i}` (aggressive
/// coarsening: aggregates of radius 2).
pub(super) fn square(ptr: &[u32], adj: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let n = ptr.len() - 1;
    let nbrs = |i: usize| &adj[ptr[i] as usize..ptr[i + 1] as usize];
    let mut mark = vec![NONE; n];
    let mut out_ptr = Vec::with_capacity(n + 1);
    out_ptr.push(0u32);
    let mut out = Vec::new();
    let mut row = Vec::new();
    for i in 0..n {
        row.clear();
        mark[i] = i as u32;
        for &j in nbrs(i) {
            for &k in std::iter::once(&j).chain(nbrs(j as usize)) {
                if mark[k as usize] != i as u32 {
                    mark[k as usize] = i as u32;
                    row.push(k);
                }
            }
        }
        row.sort_unstable();
        out.extend_from_slice(&row);
        out_ptr.push(u32::try_from(out.len()).expect("distance-2 graph fits u32 indices"));
    }
    (out_ptr, out)
}

/// Standard aggregation of the graph `(ptr, adj)`: the aggregate of each node ([`NONE`] for an
/// isolated node) and the number of aggregates.
pub(super) fn standard_aggregation(ptr: &[u32], adj: &[u32]) -> (Vec<u32>, usize) {
    let n = ptr.len() - 1;
    let nbrs = |i: usize| &adj[ptr[i] as usize..ptr[i + 1] as usize];
    let mut agg = vec![NONE; n];
    let mut count = 0u32;
    // Pass 1: a node with no aggregated neighbour seeds an aggregate of itself and them.
    for i in 0..n {
        if agg[i] != NONE || nbrs(i).is_empty() {
            continue;
        }
        if nbrs(i).iter().all(|&j| agg[j as usize] == NONE) {
            agg[i] = count;
            for &j in nbrs(i) {
                agg[j as usize] = count;
            }
            count += 1;
        }
    }
    // Pass 2: join a neighbour's aggregate from pass 1 (not one joined in this pass).
    let first = agg.clone();
    for i in 0..n {
        if agg[i] == NONE
            && let Some(&j) = nbrs(i).iter().find(|&&j| first[j as usize] != NONE)
        {
            agg[i] = first[j as usize];
        }
    }
    // Pass 3: what is left starts aggregates with its unaggregated neighbours.
    for i in 0..n {
        if agg[i] != NONE || nbrs(i).is_empty() {
            continue;
        }
        agg[i] = count;
        for &j in nbrs(i) {
            if agg[j as usize] == NONE {
                agg[j as usize] = count;
            }
        }
        count += 1;
    }
    (agg, count as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path graph 0 - 1 - ... - (n-1) plus an isolated node n.
    fn path(n: usize) -> (Vec<u32>, Vec<u32>) {
        let mut ptr = vec![0u32];
        let mut adj = Vec::new();
        for i in 0..n {
            if i > 0 {
                adj.push(i as u32 - 1);
            }
            if i + 1 < n {
                adj.push(i as u32 + 1);
            }
            ptr.push(adj.len() as u32);
        }
        ptr.push(adj.len() as u32);
        (ptr, adj)
    }

    #[test]
    fn aggregates_cover_connected_nodes_and_are_connected() {
        let (ptr, adj) = path(10);
        let (agg, count) = standard_aggregation(&ptr, &adj);
        assert_eq!(agg[10], NONE, "the isolated node stays out");
        assert!(agg[..10].iter().all(|&a| (a as usize) < count));
        // On a path every aggregate is a run of consecutive nodes of 2 to 3 nodes... or 4 when
        // pass 2 grows one.
        for a in 0..count as u32 {
            let members: Vec<usize> = (0..10).filter(|&i| agg[i] == a).collect();
            assert!(members.windows(2).all(|w| w[1] == w[0] + 1), "aggregate {a}: {members:?}");
            assert!((1..=4).contains(&members.len()));
        }
    }

    #[test]
    fn the_distance_2_graph_reaches_two_hops() {
        let (ptr, adj) = path(5);
        let (p2, a2) = square(&ptr, &adj);
        let row = |i: usize| &a2[p2[i] as usize..p2[i + 1] as usize];
        assert_eq!(row(0), [1, 2]);
        assert_eq!(row(2), [0, 1, 3, 4]);
        assert!(row(5).is_empty());
        let (agg, count) = standard_aggregation(&p2, &a2);
        assert_eq!((count, &agg[..5]), (1, &[0, 0, 0, 0, 0][..]), "one aggregate of radius 2");
    }

    #[test]
    fn strength_drops_zero_blocks_and_weak_couplings() {
        // Three nodes in a row: 0-1 strong, 1-2 weak (1e-3 of the diagonal), 0-2 stored zero.
        let d = [4.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 4.0];
        let s = [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0];
        let w = s.map(|v| 1e-3 * v);
        let z = [0.0; 9];
        let a = BlockCsr {
            nrows: 3,
            ncols: 3,
            row_ptr: vec![0, 3, 6, 9],
            cols: vec![0, 1, 2, 0, 1, 2, 0, 1, 2],
            values: vec![d, s, z, s, d, w, z, w, d],
        };
        let (ptr, adj) = strength_graph(&a, 1, 0.0);
        assert_eq!((ptr, adj), (vec![0, 1, 3, 4], vec![1, 0, 2, 1]));
        let (ptr, adj) = strength_graph(&a, 1, 0.01);
        assert_eq!((ptr, adj), (vec![0, 1, 2, 2], vec![1, 0]));
    }
}
