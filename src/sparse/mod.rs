//! The global sparse layer: 3x3 block matrices, their fixed sparsity pattern, the reduction
//! lists that assemble them without atomics (METHOD 2), and the paper's COO rearrangement
//! (METHOD 6). Nothing here knows what an element is beyond "a list of source slots".

pub mod matrix;
pub mod rearrange;
pub mod reduction;

pub(crate) use matrix::invert_block;
pub use matrix::{Block, BlockCsr, BlockRows, block_rows};
pub use rearrange::Rearrangement;
pub use reduction::ReductionLists;

/// Rows of at least this many blocks are split across threads in parallel loops; below it the
/// rayon overhead is larger than the work.
pub(crate) const PAR_MIN_LEN: usize = 512;

/// A raw pointer that several threads write through at provably disjoint indices.
#[derive(Clone, Copy)]
pub(crate) struct DisjointWrites<T>(pub *mut T);
// SAFETY: users write each index from exactly one task (checked where the indices are built).
unsafe impl<T> Sync for DisjointWrites<T> {}
unsafe impl<T> Send for DisjointWrites<T> {}

impl<T> DisjointWrites<T> {
    /// Writes `value` at `index`.
    ///
    /// # Safety
    /// `index` is in bounds and no other thread reads or writes it concurrently.
    #[inline]
    pub(crate) unsafe fn write(&self, index: usize, value: T) {
        unsafe { self.0.add(index).write(value) }
    }
}

/// A test matrix: the block pattern of an `n`^3 node cube mesh (side 1 m) with block
/// `(i, j)` set to `block(rest, i, j, degree of row i)`, and the mesh's rest positions.
#[cfg(test)]
pub(crate) fn on_cube_pattern(
    n: usize,
    block: impl Fn(&[[f64; 3]], usize, usize, f64) -> Block,
) -> (BlockCsr, Vec<[f64; 3]>) {
    let m = crate::mesh::generate::cube(n, 1.0);
    let (mut a, _) = ReductionLists::build(m.num_nodes(), &m.tets);
    for i in 0..a.nrows {
        let (s, e) = (a.row_ptr[i] as usize, a.row_ptr[i + 1] as usize);
        let deg = (e - s) as f64;
        for k in s..e {
            a.values[k] = block(&m.rest, i, a.cols[k] as usize, deg);
        }
    }
    (a, m.rest)
}
