//! Reading a file's bytes, decompressing a trailing `.gz` (within [`MAX_DECOMPRESSED_BYTES`]).

use std::io::Read;
use std::path::Path;

use super::error::{ImportError, Result, invalid};
use super::limits::MAX_DECOMPRESSED_BYTES;

/// The bytes of `path`, gunzipped first when `gz`. Only a regular file (through symlinks) is
/// read: a named pipe would block for a writer and a device such as `/dev/zero` never ends.
pub(super) fn read_bytes(path: &Path, gz: bool) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|source| ImportError::Io { path: path.to_owned(), source })?;
    if !meta.is_file() {
        let kind = if meta.is_dir() { "a directory" } else { "a pipe, socket or device" };
        return Err(invalid(path, "file", format!("is not a regular file ({kind}); expected a surface or mesh file")));
    }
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
