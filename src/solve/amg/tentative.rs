//! The near-null space and the tentative prolongator (Vanek, Mandel and Brezina 1996; pyamg's
//! `fit_candidates`).
//!
//! On the finest level the near-null space `B` (one row per DOF, 6 columns) holds the rigid-body
//! modes of the rest shape: the translations `e_x, e_y, e_z` and the rotations
//! `e_k x (p - c)` about the centroid `c`. Rows of constrained DOFs are zeroed: a prescribed DOF
//! is held by the boundary condition, so the coarse space must not move it. For the same reason
//! a node whose diagonal block carries a stiff spring along one direction (a sliding contact
//! node: 1000 times its own stiffness on the blade's normal) has its rows projected onto the
//! plane normal to it ([`stiff_projected`], found from the matrix itself at each setup and
//! refresh). Measured with the multigrid on the CPU (default refresh policy, CG iterations over
//! the run): brain retraction at tol 1e-7 666 -> 445, the steps after the spatulas stop 22 ->
//! 15; blunt dissection at its tol 1e-6 1706 -> 1512; the Sylvian retraction on the real
//! hemisphere 1150 -> 1096; the hemisphere press 1612 -> 1760, where the better hierarchy's
//! fewer iterations kept the excess rule's quiet step from coming (9 refreshes against 13;
//! with a refresh at every step, 1495 -> 1390; with the rule's long-stretch refresh that came
//! with this, `backend/refresh.rs`, 1543, and the Sylvian retraction 1033). The force errors
//! against a tol-1e-10 run went down in all four (retraction 4.5e-5 -> 1.3e-5 of the peak).
//!
//! For each aggregate `a` with DOF rows `B_a` (its nodes' rows, masked), a QR by modified
//! Gram-Schmidt (twice, for orthogonality) gives `B_a = Q_a R_a` with orthonormal columns; the
//! tentative prolongator is the block-diagonal `T = diag(Q_a)` (6 coarse DOFs per aggregate,
//! coarse block rows `2a` and `2a + 1`) and the coarse near-null space is `B_c = diag(R_a)`,
//! so that `T B_c = B` on the aggregated DOFs. A column that is (numerically) a combination of
//! the previous ones, `|v_j| <= 1e-8 |b_j|` after orthogonalisation (a one-node aggregate has
//! rank 3, one of two nodes rank 5, a partly constrained one less), is dropped: `q_j = 0`,
//! `R_a` row `j` zero, and the coarse DOF is *dead* (an identity row and column of the coarse
//! operator, which no fine vector reaches).

use rayon::prelude::*;

use crate::sparse::BlockCsr;

use super::aggregate::NONE;

/// Near-null-space vectors: 6 values per DOF.
pub(super) type Modes = [f64; 6];

/// Relative size under which an orthogonalised column is dropped.
const DROP: f64 = 1e-8;

/// The six rigid-body modes at the points `rest` (one row per DOF).
pub(super) fn rigid_body_modes(rest: &[[f64; 3]]) -> Vec<Modes> {
    let n = rest.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in rest {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    let mut b = Vec::with_capacity(3 * rest.len());
    for p in rest {
        let (x, y, z) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
        // Columns: translations x, y, z; rotations about x, y, z (omega x d).
        b.push([1.0, 0.0, 0.0, 0.0, z, -y]);
        b.push([0.0, 1.0, 0.0, -z, 0.0, x]);
        b.push([0.0, 0.0, 1.0, y, -x, 0.0]);
    }
    b
}

/// A node's diagonal block is taken as carrying a stiff spring along one direction when its
/// largest eigenvalue is over this many times the sum of the other two, and at least
/// [`GROUNDED`] of it stays in the block row's sum.
const STIFF_RATIO: f64 = 50.0;

/// The share of a stiff direction's eigenvalue that the block row's sum must keep along it for
/// a spring to the ground: elastic coupling cancels in the row's sum (a translation strains
/// nothing), so a node of a nearly incompressible material (Poisson ratio over 0.495, whose
/// diagonal block in a single element passes the ratio) is not taken for one.
const GROUNDED: f64 = 0.5;

/// The finest level's near-null space for the matrix `a`: the rigid-body modes `rigid`, with
/// the rows of each node whose diagonal block carries a stiff spring along one direction `n`
/// (a sliding contact node's normal spring, [`STIFF_RATIO`], [`GROUNDED`]) projected onto the
/// plane normal to it, `(I - n n^T) B_node`: a rigid motion moves such a node against its
/// spring, which the coarse spaces would otherwise carry as a near-null mode. Nodes with a
/// `mask`ed DOF are left as they are (their masked rows are zeroed by [`fit`], and a direction
/// taken over all three DOFs would not be the free DOFs' own).
pub(super) fn stiff_projected(rigid: &[Modes], a: &BlockCsr, mask: &[bool]) -> Vec<Modes> {
    let mut out = rigid.to_vec();
    // Each node's rows alone, so the nodes run in parallel (the same values as in turn).
    out.par_chunks_mut(3).with_min_len(512).enumerate().for_each(|(i, rows)| {
        if mask[3 * i..3 * i + 3].iter().any(|&m| m) {
            return;
        }
        let Some(k) = a.find(i, i) else { return };
        let Some((n, lambda)) = stiff_direction(&a.values[k]) else { return };
        let mut sum = [0.0; 9];
        for b in &a.values[a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize] {
            for (s, v) in sum.iter_mut().zip(b) {
                *s += v;
            }
        }
        let kept: f64 = (0..3).map(|r| n[r] * (0..3).map(|c| sum[3 * r + c] * n[c]).sum::<f64>()).sum();
        if !(kept >= GROUNDED * lambda) {
            return;
        }
        for c in 0..6 {
            let along = n[0] * rows[0][c] + n[1] * rows[1][c] + n[2] * rows[2][c];
            for r in 0..3 {
                rows[r][c] -= along * n[r];
            }
        }
    });
    out
}

/// The unit direction of a symmetric block's largest eigenvalue, and the eigenvalue, where it is
/// over [`STIFF_RATIO`] times the sum of the other two (power iteration from its largest
/// column).
fn stiff_direction(d: &[f64; 9]) -> Option<([f64; 3], f64)> {
    let tr = d[0] + d[4] + d[8];
    if !(tr > 0.0 && tr.is_finite()) {
        return None;
    }
    let j = (0..3).max_by(|&x, &y| d[4 * x].total_cmp(&d[4 * y])).unwrap_or(0);
    let mut v = [d[j], d[3 + j], d[6 + j]];
    let mut lambda = 0.0;
    for _ in 0..8 {
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if !(len > 0.0) {
            return None;
        }
        v = v.map(|x| x / len);
        let w = [0, 1, 2].map(|r| d[3 * r] * v[0] + d[3 * r + 1] * v[1] + d[3 * r + 2] * v[2]);
        lambda = v[0] * w[0] + v[1] * w[1] + v[2] * w[2];
        v = w;
    }
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (lambda > STIFF_RATIO * (tr - lambda) && len > 0.0 && len.is_finite()).then(|| (v.map(|x| x / len), lambda))
}

/// The pattern of the tentative prolongator of a level with `b` block rows per node: the block
/// rows of each aggregated node hold blocks at coarse block columns `2a` and `2a + 1`.
pub(super) fn pattern(agg: &[u32], b: usize, num_aggregates: usize) -> BlockCsr {
    let mut row_ptr = vec![0u32];
    let mut cols = Vec::new();
    for &a in agg {
        for _ in 0..b {
            if a != NONE {
                cols.extend([2 * a, 2 * a + 1]);
            }
            row_ptr.push(cols.len() as u32);
        }
    }
    let nnz = cols.len();
    BlockCsr { nrows: agg.len() * b, ncols: 2 * num_aggregates, row_ptr, cols, values: vec![[0.0; 9]; nnz] }
}

/// Fills `t` (from [`pattern`]) with `diag(Q_a)` for the near-null space `modes` with the rows
/// of `mask`ed DOFs zeroed; returns the coarse near-null space `diag(R_a)` (6 rows per
/// aggregate) and the coarse dead mask.
pub(super) fn fit(
    agg: &[u32],
    b: usize,
    num_aggregates: usize,
    modes: &[Modes],
    mask: &[bool],
    t: &mut BlockCsr,
) -> (Vec<Modes>, Vec<bool>) {
    let dofs_per_node = 3 * b;
    // The DOFs of each aggregate, in node order.
    let mut start = vec![0usize; num_aggregates + 1];
    for &a in agg {
        if a != NONE {
            start[a as usize + 1] += dofs_per_node;
        }
    }
    for a in 0..num_aggregates {
        start[a + 1] += start[a];
    }
    let mut next = start.clone();
    let mut dofs = vec![0usize; start[num_aggregates]];
    for (node, &a) in agg.iter().enumerate() {
        if a != NONE {
            for d in node * dofs_per_node..(node + 1) * dofs_per_node {
                dofs[next[a as usize]] = d;
                next[a as usize] += 1;
            }
        }
    }
    let mut coarse = vec![[0.0; 6]; 6 * num_aggregates];
    let mut dead = vec![false; 6 * num_aggregates];
    // Each aggregate's Q in its own part of `q` (its DOFs' rows, in `dofs` order), the
    // aggregates in parallel: each is orthonormalised alone, so the values are those of a loop.
    let mut q: Vec<Modes> = dofs.iter().map(|&d| if mask[d] { [0.0; 6] } else { modes[d] }).collect();
    let mut parts = Vec::with_capacity(num_aggregates);
    let mut rest = &mut q[..];
    for a in 0..num_aggregates {
        let (head, tail) = rest.split_at_mut(start[a + 1] - start[a]);
        parts.push(head);
        rest = tail;
    }
    parts.into_par_iter().zip(coarse.par_chunks_mut(6)).zip(dead.par_chunks_mut(6)).with_min_len(64).for_each(
        |((q, coarse), dead)| {
            let mut r = [[0.0; 6]; 6];
            for j in 0..6 {
                let norm0 = q.iter().map(|v| v[j] * v[j]).sum::<f64>().sqrt();
                for _pass in 0..2 {
                    for k in 0..j {
                        let c: f64 = q.iter().map(|v| v[k] * v[j]).sum();
                        r[k][j] += c;
                        for v in q.iter_mut() {
                            v[j] -= c * v[k];
                        }
                    }
                }
                let norm = q.iter().map(|v| v[j] * v[j]).sum::<f64>().sqrt();
                if norm > DROP * norm0 && norm > 0.0 {
                    r[j][j] = norm;
                    for v in q.iter_mut() {
                        v[j] /= norm;
                    }
                } else {
                    // Dependent column: dropped, and its row of R with it (R_jk = q_j . b_k = 0).
                    for v in q.iter_mut() {
                        v[j] = 0.0;
                    }
                    dead[j] = true;
                }
            }
            for j in 0..6 {
                if dead[j] {
                    r[j] = [0.0; 6];
                }
                coarse[j] = r[j];
            }
        },
    );
    // Row d of Q goes to block row d / 3, row d % 3 of blocks (2a: columns 0..3, 2a+1: 3..6).
    for a in 0..num_aggregates {
        let rows = &dofs[start[a]..start[a + 1]];
        for (&d, v) in rows.iter().zip(&q[start[a]..start[a + 1]]) {
            let (br, k) = (d / 3, d % 3);
            let s = t.row_ptr[br] as usize;
            debug_assert_eq!(t.cols[s], 2 * a as u32);
            for c in 0..3 {
                t.values[s][3 * k + c] = v[c];
                t.values[s + 1][3 * k + c] = v[3 + c];
            }
        }
    }
    (coarse, dead)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::box_grid;

    #[test]
    fn tentative_columns_are_orthonormal_and_reproduce_the_masked_modes() {
        let mesh = box_grid([4, 3, 3], [0.03, 0.02, 0.02]);
        let n = mesh.rest.len();
        let modes = rigid_body_modes(&mesh.rest);
        // Aggregates: nodes in groups of 5 (the last smaller), node 0 alone, node 7 isolated.
        let mut agg: Vec<u32> = (0..n as u32).map(|i| if i == 0 { 0 } else { 1 + (i - 1) / 5 }).collect();
        agg[7] = NONE;
        let count = *agg.iter().filter(|&&a| a != NONE).max().expect("aggregates") as usize + 1;
        // Constrain the x DOF of every node with x = 0, and all DOFs of node 12.
        let mut mask: Vec<bool> = (0..3 * n).map(|d| d % 3 == 0 && mesh.rest[d / 3][0] == 0.0).collect();
        mask[36..39].fill(true);
        let mut t = pattern(&agg, 1, count);
        let (coarse, dead) = fit(&agg, 1, count, &modes, &mask, &mut t);
        let td = t.to_dense();
        // Q^T Q = I on live columns, 0 on dead ones.
        for i in 0..6 * count {
            for j in 0..6 * count {
                let g: f64 = td.iter().map(|row| row[i] * row[j]).sum();
                let want = if i == j && !dead[i] { 1.0 } else { 0.0 };
                assert!((g - want).abs() < 1e-12, "({i}, {j}): {g}");
            }
        }
        // T B_c = B (masked) on aggregated DOFs, 0 elsewhere.
        for d in 0..3 * n {
            for c in 0..6 {
                let tb: f64 = (0..6 * count).map(|k| td[d][k] * coarse[k][c]).sum();
                let want = if mask[d] || agg[d / 3] == NONE { 0.0 } else { modes[d][c] };
                assert!((tb - want).abs() < 1e-12, "DOF {d}, mode {c}: {tb} vs {want}");
            }
        }
        // The one-node aggregate keeps 3 columns (its x DOF is constrained: 2).
        assert_eq!(dead[..6].iter().filter(|&&d| !d).count(), 2);
    }

    #[test]
    fn modes_at_a_node_with_a_stiff_spring_lose_its_direction_and_no_others_change() {
        let mesh = box_grid([3, 3, 3], [0.02, 0.02, 0.02]);
        let n = mesh.rest.len();
        let rigid = rigid_body_modes(&mesh.rest);
        // A block-diagonal matrix (each row's sum its diagonal block, as for springs to the
        // ground) of isotropic and mildly anisotropic blocks, one node with a
        // spring 1000 times its stiffness along a unit normal, one with one 20 times (below
        // the ratio), one with a zero block.
        let normal = [0.6, 0.0, 0.8];
        let mut a = BlockCsr {
            nrows: n,
            ncols: n,
            row_ptr: (0..=n as u32).collect(),
            cols: (0..n as u32).collect(),
            values: (0..n).map(|i| [2.0, 0.1, 0.0, 0.1, 1.5 + 0.1 * i as f64, 0.0, 0.0, 0.0, 1.0]).collect(),
        };
        let spring = |b: &mut [f64; 9], k: f64| {
            for r in 0..3 {
                for c in 0..3 {
                    b[3 * r + c] += k * normal[r] * normal[c];
                }
            }
        };
        spring(&mut a.values[4], 1000.0 * 4.5);
        spring(&mut a.values[5], 20.0 * 4.5);
        a.values[6] = [0.0; 9];
        let b = stiff_projected(&rigid, &a, &vec![false; 3 * n]);
        for i in 0..n {
            let (got, want) = (&b[3 * i..3 * i + 3], &rigid[3 * i..3 * i + 3]);
            if i == 4 {
                // The direction is the block's top eigenvector: the spring's normal to about
                // 1/1000 (the rest of the block), exactly to the power iteration's accuracy.
                let eig = nalgebra::Matrix3::from_row_slice(&a.values[4]).symmetric_eigen();
                let top = eig.eigenvalues.imax();
                let v = eig.eigenvectors.column(top);
                let dir = [v[0], v[1], v[2]];
                assert!((0..3).map(|r| dir[r] * normal[r]).sum::<f64>().abs() > 0.999);
                for c in 0..6 {
                    // No mode moves the node along it; the rest of each mode is the rigid one.
                    let along: f64 = (0..3).map(|r| dir[r] * got[r][c]).sum();
                    assert!(along.abs() < 1e-9, "mode {c}: {along}");
                    let rigid_along: f64 = (0..3).map(|r| dir[r] * want[r][c]).sum();
                    for r in 0..3 {
                        assert!((got[r][c] - (want[r][c] - rigid_along * dir[r])).abs() < 1e-9);
                    }
                }
                assert!(got != want, "the stiff node's modes are projected");
            } else {
                assert_eq!(got, want, "node {i}: no stiff spring, modes unchanged");
            }
        }
        // Held in one DOF, the stiff node keeps its modes (`fit` zeroes the held rows).
        let mut held = vec![false; 3 * n];
        held[13] = true;
        assert_eq!(stiff_projected(&rigid, &a, &held)[12..15], rigid[12..15]);
        // The QR reproduces the projected modes on the stiff node.
        let agg: Vec<u32> = (0..n as u32).map(|i| i / 9).collect();
        let count = n.div_ceil(9);
        let mut t = pattern(&agg, 1, count);
        let (coarse, _) = fit(&agg, 1, count, &b, &vec![false; 3 * n], &mut t);
        let td = t.to_dense();
        for d in 12..15 {
            for c in 0..6 {
                let tb: f64 = (0..6 * count).map(|k| td[d][k] * coarse[k][c]).sum();
                assert!((tb - b[d][c]).abs() < 1e-12, "DOF {d}, mode {c}");
            }
        }
    }

    #[test]
    fn stiff_coupling_between_nodes_is_not_taken_for_a_spring() {
        // Two nodes joined along n by a stiff bar (as a nearly incompressible element couples
        // its nodes), each with a weak spring of its own: the diagonal blocks pass the ratio,
        // but the bar cancels in the rows' sums, and a rigid motion does not strain it.
        let rest = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let rigid = rigid_body_modes(&rest);
        let n = [0.0, 0.6, 0.8];
        let bar: [f64; 9] = std::array::from_fn(|k| 1e4 * n[k / 3] * n[k % 3]);
        let soft = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let diag: [f64; 9] = std::array::from_fn(|k| soft[k] + bar[k]);
        let a = BlockCsr {
            nrows: 2,
            ncols: 2,
            row_ptr: vec![0, 2, 4],
            cols: vec![0, 1, 0, 1],
            values: vec![diag, bar.map(|v| -v), bar.map(|v| -v), diag],
        };
        assert!(stiff_direction(&diag).is_some(), "the diagonal block alone passes the ratio");
        assert_eq!(stiff_projected(&rigid, &a, &[false; 6]), rigid);
    }
}
