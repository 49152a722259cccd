//! The correction a kept multigrid cycle is wrapped in for the nodes whose rows it holds wrong
//! (see [`super::precond`]): nodes that slide this step (a stiff normal spring the hierarchy has
//! not seen), nodes that slid at its last refresh and slide no more (a spring it still holds),
//! and nodes with DOFs it holds constrained that are free now (released since: a captured node
//! that slides, or one the blade let go). With `S` the inverse diagonal blocks of this step's
//! matrix on those nodes (zero elsewhere, and on the DOFs constrained now),
//! `B = S + (I - S A) P V P (I - A S)`, where `P` zeroes the DOFs constrained now and those the
//! hierarchy holds constrained: symmetric positive definite on the free DOFs (a direction on
//! the patch's nodes has `x S x > 0`, one off them has `(I - A S) x = x`, on which `P V P` is
//! definite), and exact on a single node's block.

use crate::sparse::{Block, BlockCsr};

/// The patch's nodes: each node's inverse diagonal block and its row of blocks, and the DOFs
/// the cycle is kept off (held constrained by the hierarchy, free now).
#[derive(Clone, Debug, Default)]
pub(super) struct SlidePatch {
    nodes: Vec<u32>,
    inv: Vec<Block>,
    /// Per node: `row[ptr[k]..ptr[k + 1]]` are its `(column, block)` pairs.
    ptr: Vec<usize>,
    row: Vec<(u32, Block)>,
    /// DOFs the hierarchy holds constrained that are free this step.
    held: Vec<u32>,
    /// Scratch of `apply`: `r - A S r`, the two corrections and the dot product's partials.
    r1: Vec<f64>,
    z1: Vec<[f64; 3]>,
    dz: Vec<[f64; 3]>,
    partials: Vec<f64>,
}

impl SlidePatch {
    /// The patch for this step's matrix `a`: `nodes` (distinct), and `held`, the DOFs the
    /// hierarchy holds constrained that are free now (each one's node among `nodes`).
    pub(super) fn set(&mut self, a: &BlockCsr, nodes: impl Iterator<Item = u32>, held: &[u32]) {
        self.nodes.clear();
        self.nodes.extend(nodes);
        self.held.clear();
        self.held.extend_from_slice(held);
        self.inv.clear();
        self.ptr.clear();
        self.row.clear();
        self.ptr.push(0);
        for &n in &self.nodes {
            let i = n as usize;
            let d = a.find(i, i).map_or([0.0; 9], |k| a.values[k]);
            self.inv.push(crate::sparse::invert_block(&d).unwrap_or([0.0; 9]));
            for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
                self.row.push((a.cols[k], a.values[k]));
            }
            self.ptr.push(self.row.len());
        }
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
        // z1 = S r on the patch's nodes; r1 = P (r - A z1), A z1 through the patch's rows
        // transposed (A is symmetric).
        self.r1.clear();
        self.r1.extend_from_slice(r);
        let at = |v: &[f64], i: usize| [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
        // S is taken as P S P with this step's mask: a node held in the patch may be constrained
        // now (a released sliding node that friction holds), and z must vanish there.
        let free = |n: u32, v: [f64; 3]| -> [f64; 3] {
            std::array::from_fn(|c| if mask.get(3 * n as usize + c) == Some(&true) { 0.0 } else { v[c] })
        };
        self.z1.clear();
        self.z1.extend(self.nodes.iter().zip(&self.inv).map(|(&n, inv)| free(n, mul(inv, at(r, n as usize)))));
        for (k, zs) in self.z1.iter().enumerate() {
            for (j, blk) in &self.row[self.ptr[k]..self.ptr[k + 1]] {
                let d = mul_t(blk, *zs);
                for c in 0..3 {
                    self.r1[3 * *j as usize + c] -= d[c];
                }
            }
        }
        masked(&mut self.r1);
        cycle(&self.r1, z);
        masked(z);
        for (&n, zs) in self.nodes.iter().zip(&self.z1) {
            for c in 0..3 {
                z[3 * n as usize + c] += zs[c];
            }
        }
        // z_s += S (r - A z)_s, all the patch's nodes from the same z (the transpose of the
        // first correction, so that B stays symmetric).
        let (nodes, inv, ptr, row) = (&self.nodes, &self.inv, &self.ptr, &self.row);
        self.dz.clear();
        self.dz.extend((0..nodes.len()).map(|k| {
            let mut res = at(r, nodes[k] as usize);
            for (j, blk) in &row[ptr[k]..ptr[k + 1]] {
                let d = mul(blk, at(z, *j as usize));
                for c in 0..3 {
                    res[c] -= d[c];
                }
            }
            free(nodes[k], mul(&inv[k], res))
        }));
        for (&n, d) in self.nodes.iter().zip(&self.dz) {
            for c in 0..3 {
                z[3 * n as usize + c] += d[c];
            }
        }
        crate::solve::dot_with(r, z, &mut self.partials)
    }
}

fn mul(b: &Block, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| b[3 * r] * v[0] + b[3 * r + 1] * v[1] + b[3 * r + 2] * v[2])
}

fn mul_t(b: &Block, v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| b[c] * v[0] + b[3 + c] * v[1] + b[6 + c] * v[2])
}
