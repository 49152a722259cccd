//! Reading a file's bytes, decompressing a trailing `.gz` (within [`MAX_DECOMPRESSED_BYTES`]).

use std::io::Read;
use std::path::Path;

use super::error::{ImportError, Result, invalid};
use super::limits::MAX_DECOMPRESSED_BYTES;

/// The bytes of `path`, gunzipped first when `gz`.
pub(super) fn read_bytes(path: &Path, gz: bool) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).map_err(|source| ImportError::Io { path: path.to_owned(), source })?;
    if !gz {
        return Ok(raw);
    }
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(raw.as_slice())
        .take(MAX_DECOMPRESSED_BYTES + 1)
        .read_to_end(&mut out)
        .map_err(|e| invalid(path, "gzip stream", format!("cannot decompress ({e}); expected a gzip file")))?;
    if out.len() as u64 > MAX_DECOMPRESSED_BYTES {
        return Err(invalid(
            path,
            "gzip stream",
            format!("decompresses to more than {MAX_DECOMPRESSED_BYTES} bytes; expected less"),
        ));
    }
    Ok(out)
}
