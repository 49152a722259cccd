//! Reduction-list assembly (METHOD 2).
//!
//! The pattern of the global matrix is fixed by the mesh, so it is built once. For every stored
//! upper-triangular block `K_ij` (`i <= j`) a reduction list names the source slots whose blocks
//! sum into it, `K_ij = sum_s block(s)`, and the one list fills both `K_ij` and its mirror
//! `K_ji = K_ij^T`. For every node a second list names the slots of a nodal vector (`f0` or the
//! elastic force). One task per output entry: no atomics, no locks, and the summation order is
//! fixed, so serial and parallel runs give the same bits.
//!
//! A source slot of the matrix list is `16 e + 4 a + b`: the block `(a, b)` of element `e`, with
//! `node(a) <= node(b)` so that the block lands in the upper triangle untransposed. A slot of
//! the node list is `4 e + a`. The caller evaluates slots; this module never sees element data.

use rayon::prelude::*;

use super::matrix::{Block, BlockCsr, BlockRows};
use super::{DisjointWrites, PAR_MIN_LEN};

/// Reduction lists of a tetrahedral mesh (see the module documentation).
#[derive(Clone, Debug, Default)]
pub struct ReductionLists {
    /// Start of each upper block's list in `upper_src`; one entry per upper block, plus one.
    pub upper_ptr: Vec<u32>,
    /// Source slots `16 e + 4 a + b`.
    pub upper_src: Vec<u32>,
    /// Destination of each upper block in the full matrix, and of its mirror (equal on the
    /// diagonal). Crate-private: the parallel assembly writes through these positions without
    /// locks, which is sound only because every position appears exactly once (true by
    /// construction in [`ReductionLists::build`] and checked by the package reader).
    pub(crate) upper_dst: Vec<[u32; 2]>,
    /// Block row of each upper block.
    pub upper_row: Vec<u32>,
    /// Stored blocks of the full matrix these lists fill (crate-private for the same reason).
    pub(crate) nnz: usize,
    /// Start of each node's list in `node_src`; one entry per node, plus one.
    pub node_ptr: Vec<u32>,
    /// Source slots `4 e + a`.
    pub node_src: Vec<u32>,
}

impl ReductionLists {
    /// Builds the full symmetric block pattern of a mesh (values zeroed) and its lists.
    pub fn build(num_nodes: usize, tets: &[[u32; 4]]) -> (BlockCsr, ReductionLists) {
        // Rows of the pattern: the node and its neighbours.
        let mut counts = vec![0u32; num_nodes];
        for t in tets {
            for &a in t {
                counts[a as usize] += 4;
            }
        }
        let mut rows: Vec<Vec<u32>> = counts.iter().map(|&c| Vec::with_capacity(c as usize)).collect();
        for t in tets {
            for &a in t {
                rows[a as usize].extend_from_slice(t);
            }
        }
        let mut row_ptr = Vec::with_capacity(num_nodes + 1);
        row_ptr.push(0u32);
        let mut cols = Vec::new();
        for (i, r) in rows.iter_mut().enumerate() {
            r.push(i as u32); // isolated nodes still get a diagonal block
            r.sort_unstable();
            r.dedup();
            cols.extend_from_slice(r);
            row_ptr.push(cols.len() as u32);
        }
        drop(rows);
        let nnz = cols.len();
        let pattern = BlockCsr { nrows: num_nodes, ncols: num_nodes, row_ptr, cols, values: vec![[0.0; 9]; nnz] };

        // Upper blocks, their destinations and a map from full position to upper index.
        let mut pos_to_upper = vec![u32::MAX; nnz];
        let mut upper_dst = Vec::with_capacity(nnz / 2 + num_nodes);
        let mut upper_row = Vec::with_capacity(nnz / 2 + num_nodes);
        for i in 0..num_nodes {
            for k in pattern.row_ptr[i] as usize..pattern.row_ptr[i + 1] as usize {
                let j = pattern.cols[k] as usize;
                if j >= i {
                    let mirror = pattern.find(j, i).expect("pattern is symmetric");
                    pos_to_upper[k] = upper_dst.len() as u32;
                    upper_dst.push([k as u32, mirror as u32]);
                    upper_row.push(i as u32);
                }
            }
        }
        let n_upper = upper_dst.len();

        // Matrix lists, by counting sort of (upper block, slot).
        let mut target = Vec::with_capacity(tets.len() * 10);
        let mut upper_count = vec![0u32; n_upper + 1];
        for (e, t) in tets.iter().enumerate() {
            for &(a, b) in &crate::element::PAIRS {
                let (a, b) = if t[a] <= t[b] { (a, b) } else { (b, a) };
                let k = pattern.find(t[a] as usize, t[b] as usize).expect("pair is in the pattern");
                let u = pos_to_upper[k];
                upper_count[u as usize + 1] += 1;
                target.push((u, (16 * e + 4 * a + b) as u32));
            }
        }
        let mut upper_ptr = upper_count;
        for u in 0..n_upper {
            upper_ptr[u + 1] += upper_ptr[u];
        }
        let mut fill = upper_ptr.clone();
        let mut upper_src = vec![0u32; target.len()];
        for (u, slot) in target {
            upper_src[fill[u as usize] as usize] = slot;
            fill[u as usize] += 1;
        }

        // Node lists.
        let mut node_ptr = vec![0u32; num_nodes + 1];
        for t in tets {
            for &a in t {
                node_ptr[a as usize + 1] += 1;
            }
        }
        for i in 0..num_nodes {
            node_ptr[i + 1] += node_ptr[i];
        }
        let mut fill = node_ptr.clone();
        let mut node_src = vec![0u32; 4 * tets.len()];
        for (e, t) in tets.iter().enumerate() {
            for (a, &n) in t.iter().enumerate() {
                node_src[fill[n as usize] as usize] = (4 * e + a) as u32;
                fill[n as usize] += 1;
            }
        }
        (pattern, ReductionLists { upper_ptr, upper_src, upper_dst, upper_row, nnz, node_ptr, node_src })
    }

    /// Checks that the lists mean what [`ReductionLists::build`] gives for `tets`, whoever wrote
    /// them (a package): every row of `pattern` strictly sorted with its diagonal; each upper
    /// block's destination in its own row, its mirror at the transposed position; each matrix
    /// slot `16 e + 4 a + b` under the block of its element's nodes `(a, b)`, every slot of every
    /// element listed once; each node slot `4 e + a` under its own node, every one once. Index
    /// ranges and the once-only destinations are the caller's (the package reader names them).
    /// The error names the array (as the package does) and the first entry that is wrong.
    pub fn check(&self, pattern: &BlockCsr, tets: &[[u32; 4]]) -> Result<(), (&'static str, String)> {
        let n = pattern.nrows;
        let ptr = &pattern.row_ptr;
        let nnz = pattern.cols.len();
        let monotone = |p: &[u32], len: usize, total: usize| {
            p.len() == len + 1 && p[0] == 0 && p[len] as usize == total && p.windows(2).all(|w| w[0] <= w[1])
        };
        // The ranges the package reader checks and names, for a caller that built the parts
        // itself: what follows indexes by them.
        let ranges = [
            ("pattern.row_ptr", monotone(ptr, n, nnz)),
            ("pattern.cols", pattern.cols.iter().all(|&c| (c as usize) < n)),
            ("lists.upper_row", self.upper_row.len() == self.upper_dst.len()),
            ("lists.upper_row", self.upper_row.iter().all(|&r| (r as usize) < n)),
            ("lists.upper_ptr", monotone(&self.upper_ptr, self.upper_dst.len(), self.upper_src.len())),
            ("lists.upper_dst", self.upper_dst.iter().flatten().all(|&d| (d as usize) < nnz)),
            ("lists.upper_src", self.upper_src.iter().all(|&s| ((s >> 4) as usize) < tets.len())),
            ("lists.node_ptr", monotone(&self.node_ptr, n, self.node_src.len())),
            ("lists.node_src", self.node_src.iter().all(|&s| (s as usize) < 4 * tets.len())),
            ("tets", tets.iter().flatten().all(|&v| (v as usize) < n)),
        ];
        if let Some((array, _)) = ranges.iter().find(|(_, ok)| !ok) {
            return Err((array, "sizes or index ranges do not fit the mesh".into()));
        }
        for i in 0..n {
            let row = &pattern.cols[ptr[i] as usize..ptr[i + 1] as usize];
            if let Some(k) = row.windows(2).position(|w| w[0] >= w[1]) {
                return Err(("pattern.cols", format!("row {i} is not strictly increasing at column {}", row[k + 1])));
            }
            if row.binary_search(&(i as u32)).is_err() {
                return Err(("pattern.cols", format!("row {i} has no diagonal block")));
            }
        }
        let row_of = |k: usize| ptr.partition_point(|&p| p as usize <= k) - 1;
        let mut slot_seen = vec![false; 16 * tets.len()];
        for (u, &[d0, d1]) in self.upper_dst.iter().enumerate() {
            let (d0, d1) = (d0 as usize, d1 as usize);
            let r = self.upper_row[u] as usize;
            let c = pattern.cols[d0] as usize;
            if row_of(d0) != r || c < r {
                return Err((
                    "lists.upper_dst",
                    format!(
                        "upper block {u} of row {r} writes block {d0}, which is not in row {r} at or right of the diagonal"
                    ),
                ));
            }
            if row_of(d1) != c || pattern.cols[d1] as usize != r || (c == r && d0 != d1) {
                return Err((
                    "lists.upper_dst",
                    format!("upper block {u} ({r}, {c}) has its mirror at block {d1}, not at ({c}, {r})"),
                ));
            }
            for &s in &self.upper_src[self.upper_ptr[u] as usize..self.upper_ptr[u + 1] as usize] {
                let (e, a, b) = ((s >> 4) as usize, ((s >> 2) & 3) as usize, (s & 3) as usize);
                if tets[e][a] as usize != r || tets[e][b] as usize != c {
                    return Err((
                        "lists.upper_src",
                        format!(
                            "slot {s} (element {e}, nodes {} and {}) is listed under block ({r}, {c})",
                            tets[e][a], tets[e][b]
                        ),
                    ));
                }
                if std::mem::replace(&mut slot_seen[s as usize], true) {
                    return Err(("lists.upper_src", format!("slot {s} is listed twice")));
                }
            }
        }
        if self.upper_src.len() != 10 * tets.len() {
            return Err((
                "lists.upper_src",
                format!("{} slots, expected 10 per element ({})", self.upper_src.len(), 10 * tets.len()),
            ));
        }
        let mut node_seen = vec![false; 4 * tets.len()];
        for i in 0..n {
            for &s in &self.node_src[self.node_ptr[i] as usize..self.node_ptr[i + 1] as usize] {
                if tets[s as usize / 4][s as usize % 4] as usize != i {
                    return Err((
                        "lists.node_src",
                        format!(
                            "slot {s} (element {}, node {}) is listed under node {i}",
                            s / 4,
                            tets[s as usize / 4][s as usize % 4]
                        ),
                    ));
                }
                if std::mem::replace(&mut node_seen[s as usize], true) {
                    return Err(("lists.node_src", format!("slot {s} is listed twice")));
                }
            }
        }
        if self.node_src.len() != 4 * tets.len() {
            return Err((
                "lists.node_src",
                format!("{} slots, expected 4 per element ({})", self.node_src.len(), 4 * tets.len()),
            ));
        }
        Ok(())
    }

    /// Destination of each upper block and of its mirror in the full matrix.
    pub fn upper_dst(&self) -> &[[u32; 2]] {
        &self.upper_dst
    }

    /// Stored blocks of the matrix these lists fill.
    pub fn nnz(&self) -> usize {
        self.nnz
    }

    /// Number of upper blocks (matrix reduction lists).
    pub fn num_upper(&self) -> usize {
        self.upper_dst.len()
    }

    /// Bytes of the matrix lists (what one assembly pass reads besides the element data).
    pub fn matrix_list_bytes(&self) -> usize {
        4 * (self.upper_ptr.len() + self.upper_src.len() + self.upper_row.len()) + 8 * self.upper_dst.len()
    }

    /// Bytes of the node lists.
    pub fn node_list_bytes(&self) -> usize {
        4 * (self.node_ptr.len() + self.node_src.len())
    }

    /// Fills every stored block: `A_ij = sum_s eval(s)` over the list of `(i, j)`, plus
    /// `diag[i] I` on diagonal blocks when `diag` is given (the mass term of the implicit step),
    /// and the mirror with the transpose. `eval` gives a block as three rows of four, whose
    /// fourth entries are ignored (the compiler sums a row of four in whole SIMD registers,
    /// where nine entries leave scalar remainders). One task per upper block; fixed summation
    /// order.
    pub fn assemble_blocks<F>(&self, values: &mut [Block], diag: Option<&[f64]>, eval: F)
    where
        F: Fn(u32) -> BlockRows + Sync,
    {
        assert_eq!(values.len(), self.nnz, "value array does not match the pattern");
        let out = DisjointWrites(values.as_mut_ptr());
        (0..self.num_upper()).into_par_iter().with_min_len(PAR_MIN_LEN).for_each(|u| {
            let mut sum = [[0.0; 4]; 3];
            for &slot in &self.upper_src[self.upper_ptr[u] as usize..self.upper_ptr[u + 1] as usize] {
                let b = eval(slot);
                for i in 0..3 {
                    for j in 0..4 {
                        sum[i][j] += b[i][j];
                    }
                }
            }
            let [up, mirror] = self.upper_dst[u];
            if let (true, Some(d)) = (up == mirror, diag) {
                let m = d[self.upper_row[u] as usize];
                sum[0][0] += m;
                sum[1][1] += m;
                sum[2][2] += m;
            }
            let [r0, r1, r2] = sum;
            // SAFETY: every full position appears once among all upper blocks' destinations
            // (the upper position of its own block or the mirror of exactly one other).
            unsafe { out.write(up as usize, [r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2]]) };
            if up != mirror {
                // SAFETY: as above.
                unsafe { out.write(mirror as usize, [r0[0], r1[0], r2[0], r0[1], r1[1], r2[1], r0[2], r1[2], r2[2]]) };
            }
        });
    }

    /// Fills a nodal vector (3 entries per node): `out_i = finish(i, sum_s eval(s))` over the
    /// node list of `i`. One task per node; fixed summation order.
    pub fn assemble_nodes<F, G>(&self, out: &mut [f64], eval: F, finish: G)
    where
        F: Fn(u32) -> [f64; 3] + Sync,
        G: Fn(usize, [f64; 3]) -> [f64; 3] + Sync,
    {
        out.par_chunks_mut(3).with_min_len(PAR_MIN_LEN).enumerate().for_each(|(i, oi)| {
            let mut sum = [0.0; 3];
            for &slot in &self.node_src[self.node_ptr[i] as usize..self.node_ptr[i + 1] as usize] {
                let f = eval(slot);
                sum[0] += f[0];
                sum[1] += f[1];
                sum[2] += f[2];
            }
            oi.copy_from_slice(&finish(i, sum));
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::cube;

    #[test]
    fn destinations_cover_every_block_once_and_lists_every_slot() {
        let m = cube(4, 1.0);
        let (pattern, lists) = ReductionLists::build(m.num_nodes(), &m.tets);
        let mut seen = vec![0u8; pattern.nnz()];
        for d in &lists.upper_dst {
            seen[d[0] as usize] += 1;
            if d[1] != d[0] {
                seen[d[1] as usize] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
        assert_eq!(lists.upper_src.len(), 10 * m.num_tets());
        assert_eq!(lists.node_src.len(), 4 * m.num_tets());
        let mut slots = lists.upper_src.clone();
        slots.sort_unstable();
        slots.dedup();
        assert_eq!(slots.len(), 10 * m.num_tets());
    }
}
