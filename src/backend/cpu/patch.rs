//! The correction a kept multigrid cycle is wrapped in for the nodes whose rows it holds wrong
//! (see [`super::precond`]): nodes that slide this step (a stiff normal spring the hierarchy has
//! not seen), nodes that slid at its last refresh and slide no more (a spring it still holds),
//! and nodes with DOFs it holds constrained that are free now (released since: a captured node
//! that slides, or one the blade let go).
//!
//! On the patch's nodes, in their order, `M = D + L` is the forward block Gauss-Seidel of this
//! step's matrix `A` restricted to their free DOFs (`D` its diagonal blocks, each inverted on
//! the node's free DOFs alone, `L` the blocks between patch nodes below the diagonal). With `V`
//! the kept cycle and `P` zeroing the DOFs constrained now and those the hierarchy holds
//! constrained, one application is a forward sweep `z1 = M^-1 r`, the cycle on what is left,
//! `z = z1 + P V P (r - A z1)`, and a backward sweep `z += M^-T (r - A z)`:
//!
//! `B = M^-T D M^-1 + (I - M^-T A) P V P (I - A M^-1)`,
//!
//! symmetric, and positive definite on the free DOFs for any symmetric positive definite `A`
//! (`M + M^T - A = D` on the patch): a direction with a component on the patch's free DOFs
//! has `M^-1 x != 0`, one without has `(I - A M^-1) x = x`, on which `P V P` is definite (every
//! DOF it zeroes but this step's constrained ones is on a patch node). On a node with no patch
//! neighbour and no DOF constrained the sweeps are its inverse diagonal block, to the bit as
//! the block-Jacobi correction this replaces (a partly constrained node's block is now
//! inverted on its free DOFs, see [`free_inverse`]).

use crate::sparse::{Block, BlockCsr};

/// The patch's nodes: each node's inverse diagonal block on its free DOFs, its row of blocks
/// and its place in the patch, and the DOFs the cycle is kept off (held constrained by the
/// hierarchy, free now).
#[derive(Clone, Debug, Default)]
pub(super) struct SlidePatch {
    nodes: Vec<u32>,
    inv: Vec<Block>,
    /// Per node: `row[ptr[k]..ptr[k + 1]]` are its `(column, block)` pairs.
    ptr: Vec<usize>,
    row: Vec<(u32, Block)>,
    /// Per node of the matrix: its place among `nodes` (`u32::MAX`: not in the patch).
    slot: Vec<u32>,
    /// DOFs the hierarchy holds constrained that are free this step.
    held: Vec<u32>,
    /// Scratch of `apply`: `r - A z1`, the forward sweep and the dot product's partials.
    r1: Vec<f64>,
    z1: Vec<[f64; 3]>,
    partials: Vec<f64>,
}

impl SlidePatch {
    /// The patch for this step's matrix `a` and constraint mask `mask` (empty: none): `nodes`
    /// (distinct), and `held`, the DOFs the hierarchy holds constrained that are free now (each
    /// one's node among `nodes`).
    pub(super) fn set(&mut self, a: &BlockCsr, mask: &[bool], nodes: &[u32], held: &[u32]) {
        for &n in &self.nodes {
            self.slot[n as usize] = u32::MAX;
        }
        self.slot.resize(a.nrows, u32::MAX);
        self.nodes.clear();
        self.nodes.extend_from_slice(nodes);
        self.held.clear();
        self.held.extend_from_slice(held);
        self.inv.clear();
        self.ptr.clear();
        self.row.clear();
        self.ptr.push(0);
        for (k, &n) in self.nodes.iter().enumerate() {
            let i = n as usize;
            debug_assert_eq!(self.slot[i], u32::MAX, "node {n} twice in the patch");
            self.slot[i] = k as u32;
            let d = a.find(i, i).map_or([0.0; 9], |k| a.values[k]);
            let fixed: [bool; 3] = std::array::from_fn(|c| mask.get(3 * i + c) == Some(&true));
            self.inv.push(free_inverse(&d, fixed));
            for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
                self.row.push((a.cols[k], a.values[k]));
            }
            self.ptr.push(self.row.len());
        }
        debug_assert!(held.iter().all(|&d| self.slot[d as usize / 3] != u32::MAX), "a held DOF off the patch");
    }

    /// The patch's nodes.
    pub(super) fn nodes(&self) -> &[u32] {
        &self.nodes
    }

    /// `z = B r` with `cycle` the kept cycle `V` (`z = V r`), `mask` this step's constrained
    /// DOFs (`r` vanishes there); returns `r . z`.
    pub(super) fn apply(
        &mut self,
        mask: &[bool],
        r: &[f64],
        z: &mut [f64],
        cycle: impl FnOnce(&[f64], &mut [f64]),
    ) -> f64 {
        let held = &self.held;
        let masked = |v: &mut [f64]| {
            for (v, &m) in v.iter_mut().zip(mask) {
                if m {
                    *v = 0.0;
                }
            }
            for &d in held {
                v[d as usize] = 0.0;
            }
        };
        let at = |v: &[f64], i: usize| [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
        let (nodes, inv, ptr, row, slot) = (&self.nodes, &self.inv, &self.ptr, &self.row, &self.slot);
        // Forward sweep: z1_k = D_k^-1 (r - A z1)_k over the patch's earlier nodes.
        self.z1.clear();
        for k in 0..nodes.len() {
            let mut res = at(r, nodes[k] as usize);
            for (j, blk) in &row[ptr[k]..ptr[k + 1]] {
                let s = slot[*j as usize];
                if (s as usize) < k {
                    let d = mul(blk, self.z1[s as usize]);
                    for c in 0..3 {
                        res[c] -= d[c];
                    }
                }
            }
            self.z1.push(mul(&inv[k], res));
        }
        // r1 = P (r - A z1), A z1 through the patch's rows transposed (A is symmetric).
        self.r1.clear();
        self.r1.extend_from_slice(r);
        for (k, zs) in self.z1.iter().enumerate() {
            for (j, blk) in &row[ptr[k]..ptr[k + 1]] {
                let d = mul_t(blk, *zs);
                for c in 0..3 {
                    self.r1[3 * *j as usize + c] -= d[c];
                }
            }
        }
        masked(&mut self.r1);
        cycle(&self.r1, z);
        masked(z);
        for (&n, zs) in nodes.iter().zip(&self.z1) {
            for c in 0..3 {
                z[3 * n as usize + c] += zs[c];
            }
        }
        // Backward sweep: z_k += D_k^-1 (r - A z)_k, from the last node to the first, each
        // from the z its later neighbours have updated (the transpose of the forward sweep,
        // so that B stays symmetric).
        for k in (0..nodes.len()).rev() {
            let mut res = at(r, nodes[k] as usize);
            for (j, blk) in &row[ptr[k]..ptr[k + 1]] {
                let d = mul(blk, at(z, *j as usize));
                for c in 0..3 {
                    res[c] -= d[c];
                }
            }
            let dz = mul(&inv[k], res);
            for c in 0..3 {
                z[3 * nodes[k] as usize + c] += dz[c];
            }
        }
        crate::solve::dot_with(r, z, &mut self.partials)
    }
}

/// The inverse of a diagonal block on the node's free DOFs (`fixed` the constrained ones): the
/// constrained rows and columns taken out before inverting and left zero after, so that the
/// sweeps solve the free DOFs' own block. A node with none constrained gets the block's inverse
/// as it is; a singular block, zero.
fn free_inverse(d: &Block, fixed: [bool; 3]) -> Block {
    if !fixed.contains(&true) {
        return crate::sparse::invert_block(d).unwrap_or([0.0; 9]);
    }
    let on = |r: usize, c: usize| !fixed[r] && !fixed[c];
    let cut: Block = std::array::from_fn(|k| {
        let (r, c) = (k / 3, k % 3);
        if on(r, c) {
            d[k]
        } else if r == c {
            1.0
        } else {
            0.0
        }
    });
    let inv = crate::sparse::invert_block(&cut).unwrap_or([0.0; 9]);
    std::array::from_fn(|k| if on(k / 3, k % 3) { inv[k] } else { 0.0 })
}

fn mul(b: &Block, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| b[3 * r] * v[0] + b[3 * r + 1] * v[1] + b[3 * r + 2] * v[2])
}

fn mul_t(b: &Block, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| b[c] * v[0] + b[3 + c] * v[1] + b[6 + c] * v[2])
}
