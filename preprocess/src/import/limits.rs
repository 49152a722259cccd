//! Limits on what a file can make the readers allocate: the decompressed size of `.gz` files and
//! compressed arrays, and header counts checked against the bytes that follow them.

use std::path::Path;

use super::error::{ImportError, Result};

/// Largest decompressed size accepted from a `.gz` file or from one compressed GIfTI array, by
/// default: [`max_decompressed_bytes`] is this unless the environment variable
/// `FISSURE_MAX_DECOMPRESSED_BYTES` (a byte count) sets another.
pub const MAX_DECOMPRESSED_BYTES: u64 = 1 << 30;

/// A `.gz` file whose header declares counts (binary STL, PLY) may decompress to at most this many
/// times the bytes those counts need, plus [`DECLARED_SLACK_BYTES`]: a PLY whose faces have four
/// or more corners needs more than the three-corner minimum, padding and comments a little more,
/// a bomb thousands of times more (it is refused as soon as the stream passes the cap).
pub const DECLARED_MULTIPLE: u64 = 8;

/// Slack over [`DECLARED_MULTIPLE`] times the declared size (headers, comments, line endings).
pub const DECLARED_SLACK_BYTES: u64 = 1 << 20;

/// The decompression cap in force: `FISSURE_MAX_DECOMPRESSED_BYTES` when set to a byte count,
/// else [`MAX_DECOMPRESSED_BYTES`].
pub fn max_decompressed_bytes() -> u64 {
    std::env::var("FISSURE_MAX_DECOMPRESSED_BYTES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(MAX_DECOMPRESSED_BYTES)
}

/// The fewest bytes the counts in the head of a decompressed file (`ext`: the format inside the
/// `.gz`) need: a binary STL's triangle count, a PLY header's elements (lists taken at three
/// items). `None` where the format declares no counts (OBJ, ASCII STL, GIfTI, meshes).
pub(super) fn declared_bytes(ext: &str, head: &[u8]) -> Option<u64> {
    match ext {
        "stl" => {
            let ascii = head.starts_with(b"solid") && head.iter().take(1024).all(|b| b.is_ascii());
            if ascii || head.len() < 84 {
                return None;
            }
            let n = u32::from_le_bytes(head[80..84].try_into().ok()?);
            Some(84 + 50 * u64::from(n))
        }
        "ply" => {
            let end = head.windows(10).position(|w| w == b"end_header")?;
            let text = std::str::from_utf8(&head[..end]).ok()?;
            let binary = text.lines().any(|l| l.starts_with("format binary"));
            let size = |t: &str| match t {
                "char" | "uchar" | "int8" | "uint8" => 1,
                "short" | "ushort" | "int16" | "uint16" => 2,
                "double" | "float64" => 8,
                _ => 4,
            };
            let (mut total, mut count, mut each) = (0u64, 0u64, 0u64);
            for line in text.lines() {
                let w: Vec<&str> = line.split_whitespace().collect();
                match w.as_slice() {
                    ["element", _, c] => {
                        total = total.saturating_add(count.saturating_mul(each));
                        count = c.parse().ok()?;
                        each = 0;
                    }
                    ["property", "list", ct, it, _] => {
                        each += if binary { size(ct) + 3 * size(it) } else { 2 * 4 };
                    }
                    ["property", t, _] => each += if binary { size(t) } else { 2 },
                    _ => {}
                }
            }
            Some(total.saturating_add(count.saturating_mul(each)).saturating_add(end as u64))
        }
        _ => None,
    }
}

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
