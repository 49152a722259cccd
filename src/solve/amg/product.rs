//! Sparse products of 3x3-block CSR matrices for the Galerkin hierarchy, split into a symbolic
//! phase (the pattern, once per setup) and a numeric phase (the values into that pattern, at
//! every refresh):
//!
//! ```text
//! C = A B:   C_ij = sum_k A_ik B_kj      (3x3 blocks, row-major)
//! R = P^T:   R_ji = (P_ij)^T
//! ```
//!
//! The numeric phases run rows in parallel and write each row of `C` in place; the result does
//! not depend on the thread count (each row is summed in the order of `A`'s row and `B`'s rows).

use rayon::prelude::*;

use crate::sparse::{Block, BlockCsr};

/// Rows per parallel task of the numeric phases.
const ROWS_PER_TASK: usize = 64;

/// `acc += a b` for row-major 3x3 blocks.
#[inline]
pub(super) fn mul_add(acc: &mut Block, a: &Block, b: &Block) {
    for r in 0..3 {
        for c in 0..3 {
            acc[3 * r + c] += a[3 * r] * b[c] + a[3 * r + 1] * b[3 + c] + a[3 * r + 2] * b[6 + c];
        }
    }
}

/// `a b` for row-major 3x3 blocks.
#[inline]
pub(super) fn mul(a: &Block, b: &Block) -> Block {
    let mut o = [0.0; 9];
    mul_add(&mut o, a, b);
    o
}

/// The pattern of `A B` (values zero), columns sorted in each row.
pub(super) fn symbolic(a: &BlockCsr, b: &BlockCsr) -> BlockCsr {
    assert_eq!(a.ncols, b.nrows, "inner dimensions of a block product");
    let mut mark = vec![u32::MAX; b.ncols];
    let mut row_ptr = Vec::with_capacity(a.nrows + 1);
    row_ptr.push(0u32);
    let mut cols = Vec::new();
    let mut row = Vec::new();
    for i in 0..a.nrows {
        row.clear();
        for p in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
            let k = a.cols[p] as usize;
            for q in b.row_ptr[k] as usize..b.row_ptr[k + 1] as usize {
                let j = b.cols[q];
                if mark[j as usize] != i as u32 {
                    mark[j as usize] = i as u32;
                    row.push(j);
                }
            }
        }
        row.sort_unstable();
        cols.extend_from_slice(&row);
        row_ptr.push(u32::try_from(cols.len()).expect("block product fits u32 indices"));
    }
    let nnz = cols.len();
    BlockCsr { nrows: a.nrows, ncols: b.ncols, row_ptr, cols, values: vec![[0.0; 9]; nnz] }
}

/// Splits `values` of a block CSR matrix into tasks of whole rows: `(first row, last row + 1,
/// the rows' values)`.
pub(super) fn row_tasks<'a>(row_ptr: &[u32], values: &'a mut [Block]) -> Vec<(usize, usize, &'a mut [Block])> {
    let nrows = row_ptr.len() - 1;
    let mut tasks = Vec::with_capacity(nrows.div_ceil(ROWS_PER_TASK));
    let mut rest = values;
    let mut start = 0;
    while start < nrows {
        let end = (start + ROWS_PER_TASK).min(nrows);
        let len = (row_ptr[end] - row_ptr[start]) as usize;
        let (head, tail) = rest.split_at_mut(len);
        tasks.push((start, end, head));
        rest = tail;
        start = end;
    }
    tasks
}

/// `C = A B` into the pattern `c` from [`symbolic`].
pub(super) fn numeric(a: &BlockCsr, b: &BlockCsr, c: &mut BlockCsr) {
    debug_assert_eq!((c.nrows, c.ncols), (a.nrows, b.ncols));
    let BlockCsr { row_ptr, cols, values, .. } = c;
    let (row_ptr, cols) = (&*row_ptr, &*cols);
    let ncols = b.ncols;
    row_tasks(row_ptr, values).into_par_iter().for_each_init(
        || vec![u32::MAX; ncols],
        |pos, (start, end, vals)| {
            let base = row_ptr[start] as usize;
            for i in start..end {
                let (s, e) = (row_ptr[i] as usize, row_ptr[i + 1] as usize);
                for (slot, &j) in (s..e).zip(&cols[s..e]) {
                    pos[j as usize] = (slot - base) as u32;
                    vals[slot - base] = [0.0; 9];
                }
                for p in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
                    let k = a.cols[p] as usize;
                    let aik = &a.values[p];
                    for q in b.row_ptr[k] as usize..b.row_ptr[k + 1] as usize {
                        let slot = pos[b.cols[q] as usize] as usize;
                        mul_add(&mut vals[slot], aik, &b.values[q]);
                    }
                }
            }
        },
    );
}

/// The pattern of `P^T` and, for each of its stored blocks, the index of the block of `P` it
/// transposes.
pub(super) fn transpose_pattern(p: &BlockCsr) -> (BlockCsr, Vec<u32>) {
    let mut count = vec![0u32; p.ncols + 1];
    for &j in &p.cols {
        count[j as usize + 1] += 1;
    }
    for j in 0..p.ncols {
        count[j + 1] += count[j];
    }
    let row_ptr = count.clone();
    let mut next = count;
    let nnz = p.nnz();
    let mut cols = vec![0u32; nnz];
    let mut map = vec![0u32; nnz];
    for i in 0..p.nrows {
        for k in p.row_ptr[i] as usize..p.row_ptr[i + 1] as usize {
            let j = p.cols[k] as usize;
            let slot = next[j] as usize;
            next[j] += 1;
            cols[slot] = i as u32;
            map[slot] = k as u32;
        }
    }
    let r = BlockCsr { nrows: p.ncols, ncols: p.nrows, row_ptr, cols, values: vec![[0.0; 9]; nnz] };
    (r, map)
}

/// `R = P^T` into the pattern and map from [`transpose_pattern`].
pub(super) fn transpose_values(p: &BlockCsr, map: &[u32], r: &mut BlockCsr) {
    r.values.par_iter_mut().zip(map.par_iter()).with_min_len(1024).for_each(|(v, &k)| {
        let b = &p.values[k as usize];
        *v = [b[0], b[3], b[6], b[1], b[4], b[7], b[2], b[5], b[8]];
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random-ish rectangular block matrix with some empty rows.
    fn sample(nrows: usize, ncols: usize, seed: u64) -> BlockCsr {
        let mut rng = crate::mesh::generate::SplitMix64(seed);
        let mut row_ptr = vec![0u32];
        let mut cols = Vec::new();
        let mut values = Vec::new();
        for _ in 0..nrows {
            for j in 0..ncols {
                if rng.next_f64() < 0.3 {
                    cols.push(j as u32);
                    values.push(std::array::from_fn(|_| rng.next_f64() - 0.5));
                }
            }
            row_ptr.push(cols.len() as u32);
        }
        BlockCsr { nrows, ncols, row_ptr, cols, values }
    }

    fn dense_mul(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let m = b[0].len();
        a.iter().map(|row| (0..m).map(|j| row.iter().zip(b).map(|(x, bk)| x * bk[j]).sum()).collect()).collect()
    }

    #[test]
    fn product_and_transpose_match_dense() {
        let a = sample(7, 5, 1);
        let b = sample(5, 6, 2);
        let mut c = symbolic(&a, &b);
        numeric(&a, &b, &mut c);
        let want = dense_mul(&a.to_dense(), &b.to_dense());
        for (rc, rw) in c.to_dense().iter().zip(&want) {
            for (x, y) in rc.iter().zip(rw) {
                assert!((x - y).abs() < 1e-14, "{x} vs {y}");
            }
        }
        // A second numeric pass into the same pattern gives the same values.
        let before = c.values.clone();
        numeric(&a, &b, &mut c);
        assert_eq!(before, c.values);
        let (mut t, map) = transpose_pattern(&a);
        transpose_values(&a, &map, &mut t);
        let d = a.to_dense();
        let td = t.to_dense();
        for i in 0..d.len() {
            for j in 0..d[0].len() {
                assert_eq!(d[i][j], td[j][i]);
            }
        }
        for i in 0..t.nrows {
            let row = &t.cols[t.row_ptr[i] as usize..t.row_ptr[i + 1] as usize];
            assert!(row.windows(2).all(|w| w[0] < w[1]), "columns ascend in row {i}");
        }
    }
}
