//! Block compressed-sparse-row matrices with 3x3 blocks (`f64`, row-major inside a block).

use rayon::prelude::*;

use super::PAR_MIN_LEN;

/// One 3x3 block, row-major.
pub type Block = [f64; 9];

/// A 3x3 block as three rows of four, the fourth entry of each row padding (a row fills whole
/// SIMD registers): what assembly sums.
pub type BlockRows = [[f64; 4]; 3];

/// A row-major block as [`BlockRows`] (padding zero).
pub fn block_rows(b: &Block) -> BlockRows {
    [[b[0], b[1], b[2], 0.0], [b[3], b[4], b[5], 0.0], [b[6], b[7], b[8], 0.0]]
}

/// The inverse of a 3x3 block (row-major), `None` when it is singular or not finite.
pub(crate) fn invert_block(b: &Block) -> Option<Block> {
    let m = nalgebra::Matrix3::from_row_slice(b).try_inverse()?;
    // Column-major storage of M^T is row-major M.
    m.iter().all(|x| x.is_finite()).then(|| std::array::from_fn(|k| m.transpose().as_slice()[k]))
}

/// A block CSR matrix: `nrows x ncols` blocks, columns sorted within each row.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BlockCsr {
    /// Block rows.
    pub nrows: usize,
    /// Block columns.
    pub ncols: usize,
    /// Start of each row in `cols` / `values`; `nrows + 1` entries.
    pub row_ptr: Vec<u32>,
    /// Block column of each stored block.
    pub cols: Vec<u32>,
    /// Stored blocks.
    pub values: Vec<Block>,
}

impl BlockCsr {
    /// Stored blocks.
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    /// Position of block `(i, j)` in `values`, if stored.
    pub fn find(&self, i: usize, j: usize) -> Option<usize> {
        let (s, e) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
        self.cols[s..e].binary_search(&(j as u32)).ok().map(|k| s + k)
    }

    /// Bytes the stored values and column indices occupy.
    pub fn bytes(&self) -> usize {
        self.nnz() * (std::mem::size_of::<Block>() + 4) + self.row_ptr.len() * 4
    }

    /// `y = A x` (both flat, 3 entries per block row/column), rows in parallel.
    pub fn spmv(&self, x: &[f64], y: &mut [f64]) {
        debug_assert_eq!(x.len(), 3 * self.ncols);
        debug_assert_eq!(y.len(), 3 * self.nrows);
        y.par_chunks_mut(3).with_min_len(PAR_MIN_LEN).enumerate().for_each(|(i, yi)| {
            let out = self.row_times(i, x);
            yi.copy_from_slice(&out);
        });
    }

    /// `y += A x`, rows in parallel.
    pub fn spmv_add(&self, x: &[f64], y: &mut [f64]) {
        y.par_chunks_mut(3).with_min_len(PAR_MIN_LEN).enumerate().for_each(|(i, yi)| {
            let out = self.row_times(i, x);
            yi[0] += out[0];
            yi[1] += out[1];
            yi[2] += out[2];
        });
    }

    /// Block row `i` times `x`.
    #[inline]
    pub fn row_times(&self, i: usize, x: &[f64]) -> [f64; 3] {
        let (s, e) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
        let mut acc = [0.0; 3];
        for (b, &j) in self.values[s..e].iter().zip(&self.cols[s..e]) {
            let j = j as usize;
            let xj = &x[3 * j..3 * j + 3];
            acc[0] += b[0] * xj[0] + b[1] * xj[1] + b[2] * xj[2];
            acc[1] += b[3] * xj[0] + b[4] * xj[1] + b[5] * xj[2];
            acc[2] += b[6] * xj[0] + b[7] * xj[1] + b[8] * xj[2];
        }
        acc
    }

    /// The block rows `nodes` of this matrix, in that order, as a matrix of `nodes.len()` rows
    /// (row `k` is row `nodes[k]`, the columns unchanged), with their values (none when this is
    /// a pattern without values).
    pub fn rows_of(&self, nodes: &[usize]) -> BlockCsr {
        let mut rows = BlockCsr {
            nrows: nodes.len(),
            ncols: self.ncols,
            row_ptr: Vec::with_capacity(nodes.len() + 1),
            ..Default::default()
        };
        rows.row_ptr.push(0);
        for &i in nodes {
            let (lo, hi) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
            rows.cols.extend_from_slice(&self.cols[lo..hi]);
            if self.values.len() == self.cols.len() {
                rows.values.extend_from_slice(&self.values[lo..hi]);
            }
            rows.row_ptr.push(rows.cols.len() as u32);
        }
        rows
    }

    /// The diagonal blocks (zero where a row stores none).
    pub fn diagonal_blocks(&self) -> Vec<Block> {
        (0..self.nrows).map(|i| self.find(i, i).map_or([0.0; 9], |k| self.values[k])).collect()
    }

    /// Dense copy (tests and small debugging only).
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; 3 * self.ncols]; 3 * self.nrows];
        for i in 0..self.nrows {
            for k in self.row_ptr[i] as usize..self.row_ptr[i + 1] as usize {
                let j = self.cols[k] as usize;
                for a in 0..3 {
                    for b in 0..3 {
                        d[3 * i + a][3 * j + b] = self.values[k][3 * a + b];
                    }
                }
            }
        }
        d
    }
}
