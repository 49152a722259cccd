//! [`ImportError`], what every reader returns when a file does not read, and the small helpers
//! that build its variants with the file's path and the line or element.

use std::path::{Path, PathBuf};

/// Why a mesh file could not be read.
///
/// Every variant carries the path of the file. Lines count from 1; vertices, faces, triangles
/// and elements count from 0 in the order of the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The extension names no format this module reads.
    #[error("{}: unknown mesh format; expected {expected}", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The extensions that are read.
        expected: &'static str,
    },
    /// A line does not read as the format says it should.
    #[error("{}: line {line}: expected {expected}, found {found}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What the format requires there.
        expected: String,
        /// What is there.
        found: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("{}: {at} has coordinates {value:?}; expected finite numbers", path.display())]
    NonFinite {
        /// The vertex, with its line where the format has lines.
        at: String,
        /// The coordinates read.
        value: [f64; 3],
        /// The file.
        path: PathBuf,
    },
    /// A face or element refers to a vertex or node that does not exist.
    #[error("{}: {at} refers to {index}; expected {expected}", path.display())]
    IndexOutOfRange {
        /// The face or element, with its line where the format has lines.
        at: String,
        /// The index or tag as written in the file.
        index: i64,
        /// The valid range (or set).
        expected: String,
        /// The file.
        path: PathBuf,
    },
    /// The file ends before the data its header announces.
    #[error("{}: the file ends early: reading {what} takes {needed} bytes, but there are {available}", path.display())]
    Truncated {
        /// What was being read.
        what: String,
        /// Bytes needed.
        needed: u64,
        /// Bytes there.
        available: u64,
        /// The file.
        path: PathBuf,
    },
    /// A header announces more items than the file could possibly hold.
    #[error(
        "{}: {what} announces {count} items, more than the {available} bytes that follow can hold",
        path.display()
    )]
    CountTooLarge {
        /// The header or count.
        what: String,
        /// The count announced.
        count: u64,
        /// Bytes left in the file (or array).
        available: u64,
        /// The file.
        path: PathBuf,
    },
    /// The file uses a feature of its format that is not read here.
    #[error("{}: {what} is not supported; {instead}", path.display())]
    Unsupported {
        /// The feature.
        what: String,
        /// What is read instead.
        instead: String,
        /// The file.
        path: PathBuf,
    },
    /// The file breaks its format's rules in a way other than syntax.
    #[error("{}: {at}: {problem}", path.display())]
    Invalid {
        /// Where.
        at: String,
        /// What is wrong and what was expected.
        problem: String,
        /// The file.
        path: PathBuf,
    },
    /// The file holds no triangles (or no tetrahedra, or no vertices).
    #[error("{}: no {what} in the file; expected at least one", path.display())]
    Empty {
        /// Triangles, tetrahedra or vertices.
        what: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// The OBJ parser (tobj) failed where the line-by-line diagnosis found nothing more precise.
    #[error("{}: OBJ: {source}", path.display())]
    Obj {
        /// The parser's error.
        #[source]
        source: tobj::LoadError,
        /// The file.
        path: PathBuf,
    },
}

pub(super) type Result<T> = std::result::Result<T, ImportError>;

pub(super) fn invalid(path: &Path, at: impl Into<String>, problem: impl Into<String>) -> ImportError {
    ImportError::Invalid { path: path.to_owned(), at: at.into(), problem: problem.into() }
}

pub(super) fn syntax(path: &Path, line: usize, expected: impl Into<String>, found: impl Into<String>) -> ImportError {
    ImportError::Syntax { path: path.to_owned(), line, expected: expected.into(), found: found.into() }
}

pub(super) fn with_line(what: String, line: Option<usize>) -> String {
    match line {
        Some(l) => format!("{what} (line {l})"),
        None => what,
    }
}

pub(super) fn check_finite(path: &Path, p: [f64; 3], at: impl FnOnce() -> String) -> Result<()> {
    if p.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(ImportError::NonFinite { path: path.to_owned(), at: at(), value: p })
    }
}
