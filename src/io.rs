//! Writing files so that a reader sees either the old file or the whole new one
//! ([`write_atomic`]): used for simulation output, packages and the editor's documents.

use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use thiserror::Error;

/// Why a file could not be written. Each variant names the target, the temporary file
/// where one was involved, the operation that failed and the operating system's reason. The
/// target is left as it was and the temporary file is removed.
#[derive(Debug, Error)]
pub enum IoError {
    /// The target path does not end in a file name (`/`, `..`, empty).
    #[error("{}: not a file path (expected a path ending in a file name)", .path.display())]
    NoFileName {
        /// The target.
        path: PathBuf,
    },
    /// The target exists and is not a regular file (after following links): a directory, a
    /// device, a named pipe or a socket, which the rename would replace.
    #[error("{}: exists and is {kind}, not a regular file: expected the path of a file to write (or replace)", .path.display())]
    NotAFile {
        /// The target.
        path: PathBuf,
        /// What it is ("a directory", "a device", ...).
        kind: &'static str,
    },
    /// The temporary file could not be created (for example, the directory does not exist).
    #[error("{}: cannot create temporary file {}: {io}", .path.display(), .tmp.display())]
    CreateTemp {
        /// The target.
        path: PathBuf,
        /// The temporary file.
        tmp: PathBuf,
        /// The operating system's reason.
        io: io::Error,
    },
    /// Writing the temporary file failed (for example, the disk is full).
    #[error("{}: cannot write temporary file {}: {io}", .path.display(), .tmp.display())]
    Write {
        /// The target.
        path: PathBuf,
        /// The temporary file.
        tmp: PathBuf,
        /// The operating system's reason.
        io: io::Error,
    },
    /// Flushing the temporary file to disk failed.
    #[error("{}: cannot sync temporary file {} to disk: {io}", .path.display(), .tmp.display())]
    Sync {
        /// The target.
        path: PathBuf,
        /// The temporary file.
        tmp: PathBuf,
        /// The operating system's reason.
        io: io::Error,
    },
    /// Renaming the temporary file over the target failed (for example, the target is a
    /// directory).
    #[error("{}: cannot replace it with temporary file {}: {io}", .path.display(), .tmp.display())]
    Rename {
        /// The target.
        path: PathBuf,
        /// The temporary file.
        tmp: PathBuf,
        /// The operating system's reason.
        io: io::Error,
    },
}

impl IoError {
    /// The target file.
    pub fn path(&self) -> &Path {
        match self {
            Self::NoFileName { path }
            | Self::NotAFile { path, .. }
            | Self::CreateTemp { path, .. }
            | Self::Write { path, .. }
            | Self::Sync { path, .. }
            | Self::Rename { path, .. } => path,
        }
    }

    /// The operating system's error, where there is one.
    pub fn io_error(&self) -> Option<&io::Error> {
        match self {
            Self::NoFileName { .. } | Self::NotAFile { .. } => None,
            Self::CreateTemp { io, .. } | Self::Write { io, .. } | Self::Sync { io, .. } | Self::Rename { io, .. } => {
                Some(io)
            }
        }
    }
}

/// Distinguishes the temporary files of concurrent writes from one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Reads a whole file that is a regular file (after following links) of at most `max_bytes`
/// bytes: a directory, a named pipe, a socket or a device (`/dev/zero` behind a link) is refused
/// before reading, instead of blocking or reading until memory runs out. The error says which.
pub fn read_regular(path: &Path, max_bytes: Option<u64>) -> io::Result<Vec<u8>> {
    let meta = fs::metadata(path)?;
    if !meta.is_file() {
        let kind = if meta.is_dir() { "a directory" } else { "a pipe, socket or device" };
        return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("is not a regular file ({kind})")));
    }
    if let Some(max) = max_bytes
        && meta.len() > max
    {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("is {} bytes, over the limit of {max} bytes for this kind of file", meta.len()),
        ));
    }
    fs::read(path)
}

/// Writes `bytes` to `path` so that readers see either the old file or the whole new one.
///
/// The bytes go to a temporary file in the same directory (`.<name>.tmp-<pid>-<n>`, hidden on
/// Unix), which is flushed and synced to disk and then renamed over the target (a rename within
/// one file system is atomic). On any error the temporary file is removed and the target is left
/// untouched. On Unix the directory is synced after the rename as well, so the new name survives
/// a power cut; a failure of that last sync is ignored (the file is in place). A target that
/// exists and is not a regular file (a directory, or `/dev/null` named as an output) is refused
/// before anything is written: the rename would put a file in its place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let name = path.file_name().ok_or_else(|| IoError::NoFileName { path: path.to_path_buf() })?;
    if let Ok(meta) = fs::metadata(path)
        && !meta.is_file()
    {
        return Err(IoError::NotAFile { path: path.to_path_buf(), kind: file_kind(&meta) });
    }
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp-{}-{n}", std::process::id()));
    let dir = path.parent().unwrap_or(Path::new(""));
    let tmp = dir.join(tmp_name);
    let mut file = match fs::File::create(&tmp) {
        Ok(f) => f,
        Err(io) => return Err(IoError::CreateTemp { path: path.to_path_buf(), tmp, io }),
    };
    let err = |make: fn(PathBuf, PathBuf, io::Error) -> IoError, io: io::Error| {
        let _ = fs::remove_file(&tmp);
        make(path.to_path_buf(), tmp.clone(), io)
    };
    if let Err(io) = file.write_all(bytes).and_then(|()| file.flush()) {
        drop(file);
        return Err(err(|path, tmp, io| IoError::Write { path, tmp, io }, io));
    }
    if let Err(io) = file.sync_all() {
        drop(file);
        return Err(err(|path, tmp, io| IoError::Sync { path, tmp, io }, io));
    }
    drop(file);
    if let Err(io) = fs::rename(&tmp, path) {
        return Err(err(|path, tmp, io| IoError::Rename { path, tmp, io }, io));
    }
    #[cfg(unix)]
    {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        if let Ok(d) = fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// What a file that is not a regular one is, for messages.
fn file_kind(meta: &fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        let t = meta.file_type();
        if t.is_block_device() || t.is_char_device() {
            return "a device";
        }
        if t.is_fifo() {
            return "a named pipe";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.is_dir() { "a directory" } else { "not a regular file" }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temporary directory, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            let dir = std::env::temp_dir().join(format!("fissure-io-{tag}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).expect("create test directory");
            Self(dir)
        }

        fn names(&self) -> Vec<String> {
            let mut names: Vec<String> = fs::read_dir(&self.0)
                .expect("list test directory")
                .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            names
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn write_atomic_replaces_and_leaves_no_temporary() {
        let dir = TempDir::new("ok");
        let path = dir.0.join("frame.vtu");
        write_atomic(&path, b"first").expect("write");
        write_atomic(&path, b"second").expect("overwrite");
        assert_eq!(fs::read(&path).expect("read back"), b"second");
        assert_eq!(dir.names(), ["frame.vtu"]);

        write_atomic(&dir.0.join("run.pvd"), b"<VTKFile/>").expect("write a second file");
        assert_eq!(dir.names(), ["frame.vtu", "run.pvd"]);
    }

    #[test]
    fn write_atomic_failure_names_the_path_and_leaves_nothing() {
        let dir = TempDir::new("fail");
        // The directory does not exist: the temporary file cannot be created.
        let path = dir.0.join("missing").join("steps.csv");
        let err = write_atomic(&path, b"x").expect_err("no such directory");
        assert!(matches!(err, IoError::CreateTemp { .. }), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        assert_eq!(err.path(), path);
        assert_eq!(err.io_error().map(io::Error::kind), Some(io::ErrorKind::NotFound));
        assert!(dir.names().is_empty());

        // The target is a directory: refused before a temporary file is written.
        let path = dir.0.join("taken");
        fs::create_dir(&path).expect("create directory");
        let err = write_atomic(&path, b"x").expect_err("target is a directory");
        assert!(matches!(err, IoError::NotAFile { kind: "a directory", .. }), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        assert_eq!(dir.names(), ["taken"]);

        // A device (here `/dev/null`) and a named pipe stay what they are (the rename would have
        // replaced them with a regular file).
        #[cfg(unix)]
        {
            let err = write_atomic(Path::new("/dev/null"), b"x").expect_err("a device");
            assert!(matches!(err, IoError::NotAFile { kind: "a device", .. }), "{err:?}");
            let fifo = dir.0.join("pipe");
            let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo runs");
            assert!(made.success(), "mkfifo: {made}");
            let err = write_atomic(&fifo, b"x").expect_err("a named pipe");
            assert!(matches!(err, IoError::NotAFile { kind: "a named pipe", .. }), "{err:?}");
            use std::os::unix::fs::FileTypeExt as _;
            assert!(fs::metadata(&fifo).expect("still there").file_type().is_fifo());
            assert_eq!(dir.names(), ["pipe", "taken"]);
        }

        let err = write_atomic(Path::new("/"), b"x").expect_err("no file name");
        assert!(matches!(err, IoError::NoFileName { .. }), "{err:?}");
    }
}
