//! Reading a file's bytes, decompressing a trailing `.gz` within a cap: a multiple of what the
//! counts in the file's header need where the format declares them (binary STL, PLY), else
//! [`super::max_decompressed_bytes`].

use std::io::Read;
use std::path::Path;

use super::error::{ImportError, Result, invalid};
use super::limits::{DECLARED_MULTIPLE, DECLARED_SLACK_BYTES, declared_bytes, max_decompressed_bytes};

/// How much of a `.gz` file is decompressed before its declared counts are read.
const HEAD_BYTES: u64 = 64 << 10;

/// The bytes of `path`, gunzipped first when `gz`. Only a regular file (through symlinks) is
/// read: a named pipe would block for a writer and a device such as `/dev/zero` never ends.
pub(super) fn read_bytes(path: &Path, gz: bool, inner: &str) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|source| ImportError::Io { path: path.to_owned(), source })?;
    if !meta.is_file() {
        let kind = if meta.is_dir() { "a directory" } else { "a pipe, socket or device" };
        return Err(invalid(path, "file", format!("is not a regular file ({kind}); expected a surface or mesh file")));
    }
    let raw = std::fs::read(path).map_err(|source| ImportError::Io { path: path.to_owned(), source })?;
    if !gz {
        return Ok(raw);
    }
    let limit = max_decompressed_bytes();
    let bad =
        |e: std::io::Error| invalid(path, "gzip stream", format!("cannot decompress ({e}); expected a gzip file"));
    let mut decoder = flate2::read::MultiGzDecoder::new(raw.as_slice());
    // The head first: where the format declares its counts, the rest may be a bounded multiple of
    // what they need, and a bomb stops there instead of at the global cap.
    let mut out = Vec::new();
    (&mut decoder).take(HEAD_BYTES).read_to_end(&mut out).map_err(bad)?;
    let declared = declared_bytes(inner, &out);
    let cap =
        declared.map_or(limit, |d| d.saturating_mul(DECLARED_MULTIPLE).saturating_add(DECLARED_SLACK_BYTES).min(limit));
    decoder.take(cap.saturating_add(1).saturating_sub(out.len() as u64)).read_to_end(&mut out).map_err(bad)?;
    if out.len() as u64 > cap {
        let why = match declared {
            Some(d) => format!(
                "more than {cap} bytes, over {DECLARED_MULTIPLE} times the {d} bytes the counts in its header need (plus {DECLARED_SLACK_BYTES}): padding or a decompression bomb"
            ),
            None => format!(
                "more than {cap} bytes (the limit; set FISSURE_MAX_DECOMPRESSED_BYTES to a byte count to raise it)"
            ),
        };
        return Err(invalid(path, "gzip stream", format!("decompresses to {why}")));
    }
    Ok(out)
}
