//! Limits on what a file can make the readers allocate: the decompressed size of `.gz` files and
//! compressed arrays, and header counts checked against the bytes that follow them.

use std::path::Path;

use super::error::{ImportError, Result};

/// Largest decompressed size accepted from a `.gz` file or from one compressed GIfTI array.
pub const MAX_DECOMPRESSED_BYTES: u64 = 4 << 30;

/// Rejects a count from a header that the rest of the file cannot hold, before allocating.
pub(super) fn check_count(
    path: &Path,
    what: impl FnOnce() -> String,
    count: u64,
    min_bytes_each: u64,
    available: u64,
) -> Result<()> {
    if count.saturating_mul(min_bytes_each.max(1)) > available.saturating_add(1) {
        Err(ImportError::CountTooLarge { path: path.to_owned(), what: what(), count, available })
    } else {
        Ok(())
    }
}
