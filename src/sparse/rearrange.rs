//! The paper's matrix rearrangement (METHOD 6), on 3x3 blocks ("3-block compression": the three
//! DOFs of a node move together, so one index per block is sorted instead of nine scalars).
//!
//! From the boundary condition a permutation puts free nodes first (`0..nf`) and
//! displacement-known nodes after. Each stored block's row and column go through it; the blocks
//! are stably sorted by column and split at `nf` into `A_f | A_d`, then each part is stably
//! sorted by row and split at `nf` again, giving `A_ff, A_df` and `A_fd, A_dd`. The sorts are
//! counting sorts (stable, linear). They are redone when the boundary condition changes; every
//! step the values are gathered through the recorded source positions.

use super::matrix::BlockCsr;

/// The four blocks of a rearranged matrix and how to refill them.
#[derive(Clone, Debug, Default)]
pub struct Rearrangement {
    /// Number of free nodes.
    pub num_free: usize,
    /// New index of each node (free nodes `0..num_free`, then constrained ones).
    pub new_index: Vec<u32>,
    /// Old index of each new index.
    pub old_index: Vec<u32>,
    /// Free-free block: the system CG solves.
    pub ff: BlockCsr,
    /// Free rows, constrained columns.
    pub fd: BlockCsr,
    /// Constrained rows, free columns.
    pub df: BlockCsr,
    /// Constrained-constrained block.
    pub dd: BlockCsr,
    /// Position in the full matrix's values of each block of `ff, fd, df, dd`.
    src: [Vec<u32>; 4],
}

/// A stored block in flight: new row, new column, position in the full matrix.
#[derive(Clone, Copy, Debug)]
struct Entry {
    row: u32,
    col: u32,
    src: u32,
}

/// Stable counting sort of `input` by `key`, keys in `0..n`.
fn counting_sort(input: &[Entry], n: usize, key: impl Fn(&Entry) -> u32) -> Vec<Entry> {
    let mut start = vec![0u32; n + 1];
    for e in input {
        start[key(e) as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut out = vec![Entry { row: 0, col: 0, src: 0 }; input.len()];
    for e in input {
        let k = key(e) as usize;
        out[start[k] as usize] = *e;
        start[k] += 1;
    }
    out
}

/// CSR of entries already sorted by row then column.
fn to_csr(entries: &[Entry], nrows: usize, ncols: usize) -> (BlockCsr, Vec<u32>) {
    let mut row_ptr = vec![0u32; nrows + 1];
    for e in entries {
        row_ptr[e.row as usize + 1] += 1;
    }
    for i in 0..nrows {
        row_ptr[i + 1] += row_ptr[i];
    }
    let cols = entries.iter().map(|e| e.col).collect();
    let src = entries.iter().map(|e| e.src).collect();
    (BlockCsr { nrows, ncols, row_ptr, cols, values: vec![[0.0; 9]; entries.len()] }, src)
}

impl Rearrangement {
    /// Builds the permutation and the four blocks' structure for the nodes marked
    /// `constrained` (all three DOFs known), for a square matrix with the pattern of `full`.
    pub fn build(full: &BlockCsr, constrained: &[bool]) -> Self {
        let n = full.nrows;
        assert_eq!(constrained.len(), n);
        // Permutation list: free nodes first, then displacement-known nodes, order kept.
        let mut new_index = vec![0u32; n];
        let mut old_index = Vec::with_capacity(n);
        for (i, &c) in constrained.iter().enumerate() {
            if !c {
                new_index[i] = old_index.len() as u32;
                old_index.push(i as u32);
            }
        }
        let nf = old_index.len();
        for (i, &c) in constrained.iter().enumerate() {
            if c {
                new_index[i] = old_index.len() as u32;
                old_index.push(i as u32);
            }
        }
        // Remap every stored block (COO).
        let mut coo = Vec::with_capacity(full.nnz());
        for i in 0..n {
            for k in full.row_ptr[i] as usize..full.row_ptr[i + 1] as usize {
                coo.push(Entry { row: new_index[i], col: new_index[full.cols[k] as usize], src: k as u32 });
            }
        }
        // Stable sort by column, split at nf into A_f | A_d (d columns shifted by nf).
        let by_col = counting_sort(&coo, n, |e| e.col);
        let split = by_col.partition_point(|e| (e.col as usize) < nf);
        let (a_f, a_d) = by_col.split_at(split);
        let a_d: Vec<Entry> = a_d.iter().map(|e| Entry { col: e.col - nf as u32, ..*e }).collect();
        // Stable sort of each part by row, split at nf again.
        let parts = |part: &[Entry], ncols: usize| {
            let by_row = counting_sort(part, n, |e| e.row);
            let split = by_row.partition_point(|e| (e.row as usize) < nf);
            let (top, bottom) = by_row.split_at(split);
            let bottom: Vec<Entry> = bottom.iter().map(|e| Entry { row: e.row - nf as u32, ..*e }).collect();
            (to_csr(top, nf, ncols), to_csr(&bottom, n - nf, ncols))
        };
        let ((ff, s_ff), (df, s_df)) = parts(a_f, nf);
        let ((fd, s_fd), (dd, s_dd)) = parts(&a_d, n - nf);
        Self { num_free: nf, new_index, old_index, ff, fd, df, dd, src: [s_ff, s_fd, s_df, s_dd] }
    }

    /// Copies the values of `full` into the four blocks.
    pub fn gather(&mut self, full: &BlockCsr) {
        for (m, src) in [&mut self.ff, &mut self.fd, &mut self.df, &mut self.dd].into_iter().zip(&self.src) {
            for (v, &s) in m.values.iter_mut().zip(src) {
                *v = full.values[s as usize];
            }
        }
    }

    /// Bytes one gather moves (values read and written, plus the source indices).
    pub fn gather_bytes(&self) -> usize {
        self.src.iter().map(|s| s.len() * (2 * 72 + 4)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::cube;
    use crate::sparse::ReductionLists;

    #[test]
    fn blocks_reassemble_the_permuted_matrix() {
        let m = cube(4, 1.0);
        let (mut full, _) = ReductionLists::build(m.num_nodes(), &m.tets);
        for (k, v) in full.values.iter_mut().enumerate() {
            *v = [k as f64; 9];
            v[1] += 0.5;
        }
        let constrained: Vec<bool> = (0..m.num_nodes()).map(|i| i % 3 == 0 || i < 5).collect();
        let mut r = Rearrangement::build(&full, &constrained);
        r.gather(&full);
        let nf = r.num_free;
        assert_eq!(nf, constrained.iter().filter(|c| !**c).count());
        assert_eq!(r.ff.nnz() + r.fd.nnz() + r.df.nnz() + r.dd.nnz(), full.nnz());
        for (blk, row_off, col_off) in [(&r.ff, 0, 0), (&r.fd, 0, nf), (&r.df, nf, 0), (&r.dd, nf, nf)] {
            for i in 0..blk.nrows {
                let cols = &blk.cols[blk.row_ptr[i] as usize..blk.row_ptr[i + 1] as usize];
                assert!(cols.windows(2).all(|w| w[0] < w[1]), "columns sorted");
                for (k, &j) in cols.iter().enumerate() {
                    let oi = r.old_index[i + row_off] as usize;
                    let oj = r.old_index[j as usize + col_off] as usize;
                    let pos = full.find(oi, oj).expect("stored");
                    assert_eq!(blk.values[blk.row_ptr[i] as usize + k], full.values[pos]);
                }
            }
        }
    }
}
