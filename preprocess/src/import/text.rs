//! Line-oriented text reading shared by the text formats: numbered lines, comments, and the
//! whitespace-separated words of a line parsed with errors that name the line.

use std::path::Path;

use super::error::{Result, syntax};

/// Keywords whose line carries a free-text name the readers do not use (ASCII STL, OBJ, PLY):
/// bytes there need not be UTF-8.
const NAME_KEYWORDS: [&str; 8] = ["solid", "endsolid", "o", "g", "usemtl", "mtllib", "comment", "obj_info"];

/// Lines of a byte buffer, numbered from 1, without their `\n` / `\r\n`.
pub(super) struct Lines<'a> {
    data: &'a [u8],
    /// Bytes read so far.
    pub(super) pos: usize,
    /// The number of the last line read (0 before the first).
    pub(super) line: usize,
}

impl<'a> Lines<'a> {
    pub(super) fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0, line: 0 }
    }

    pub(super) fn next_raw(&mut self) -> Option<(usize, &'a [u8])> {
        if self.pos >= self.data.len() {
            return None;
        }
        let rest = &self.data[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        self.pos += if end < rest.len() { end + 1 } else { end };
        let mut line = &rest[..end];
        if let [head @ .., b'\r'] = line {
            line = head;
        }
        self.line += 1;
        Some((self.line, line))
    }

    /// Bytes not yet read.
    pub(super) fn remaining(&self) -> u64 {
        self.data.len().saturating_sub(self.pos) as u64
    }

    /// The next line that is not blank once a comment (from `comment` on) is removed.
    pub(super) fn next_record(&mut self, path: &'a Path, comment: Option<u8>) -> Result<Option<Record<'a>>> {
        while let Some((line, raw)) = self.next_raw() {
            let raw = match comment.and_then(|c| raw.iter().position(|&b| b == c)) {
                Some(at) => &raw[..at],
                None => raw,
            };
            let text = match std::str::from_utf8(raw) {
                Ok(t) => t,
                // A name after a keyword that introduces one (an ASCII STL's `solid café` in
                // Latin-1, an OBJ group) is free text the readers skip: read up to it.
                Err(e) => {
                    let valid = std::str::from_utf8(&raw[..e.valid_up_to()]).unwrap_or_default();
                    let first = valid.split_ascii_whitespace().next().unwrap_or_default();
                    // The keyword whole, the name after it.
                    let named = NAME_KEYWORDS.iter().any(|k| first.eq_ignore_ascii_case(k))
                        && valid.trim_start().len() > first.len();
                    if !named {
                        return Err(syntax(path, line, "text", "bytes that are not UTF-8"));
                    }
                    valid
                }
            };
            if text.trim().is_empty() {
                continue;
            }
            return Ok(Some(Record { path, line, tokens: text.split_ascii_whitespace() }));
        }
        Ok(None)
    }

    /// Like [`Lines::next_record`], but the end of the file is an error.
    pub(super) fn expect_record(&mut self, path: &'a Path, comment: Option<u8>, expected: &str) -> Result<Record<'a>> {
        let last = self.line;
        self.next_record(path, comment)?.ok_or_else(|| syntax(path, last + 1, expected, "the end of the file"))
    }
}

/// The whitespace-separated words of one line.
pub(super) struct Record<'a> {
    path: &'a Path,
    /// The line's number, from 1.
    pub(super) line: usize,
    /// The words not yet taken.
    pub(super) tokens: std::str::SplitAsciiWhitespace<'a>,
}

impl<'a> Record<'a> {
    pub(super) fn word(&mut self) -> Option<&'a str> {
        self.tokens.next()
    }

    pub(super) fn expect_word(&mut self, expected: &str) -> Result<&'a str> {
        self.tokens.next().ok_or_else(|| syntax(self.path, self.line, expected, "the end of the line"))
    }

    fn parse<T: std::str::FromStr>(&mut self, expected: &str) -> Result<T> {
        let w = self.expect_word(expected)?;
        w.parse().map_err(|_| syntax(self.path, self.line, expected, format!("{w:?}")))
    }

    pub(super) fn f64(&mut self, expected: &str) -> Result<f64> {
        self.parse(expected)
    }

    pub(super) fn u64(&mut self, expected: &str) -> Result<u64> {
        self.parse(expected)
    }

    pub(super) fn i64(&mut self, expected: &str) -> Result<i64> {
        self.parse(expected)
    }

    pub(super) fn point(&mut self, expected: &str) -> Result<[f64; 3]> {
        Ok([self.f64(expected)?, self.f64(expected)?, self.f64(expected)?])
    }

    /// Nothing more on the line: `after` says what the line held (a word there is a count that
    /// does not match the words, not something to skip).
    pub(super) fn expect_end(&mut self, after: &str) -> Result<()> {
        match self.tokens.next() {
            None => Ok(()),
            Some(w) => {
                Err(syntax(self.path, self.line, format!("the end of the line after {after}"), format!("{w:?}")))
            }
        }
    }

    pub(super) fn expect_keyword(&mut self, keyword: &str) -> Result<()> {
        let w = self.expect_word(keyword)?;
        if w.eq_ignore_ascii_case(keyword) {
            Ok(())
        } else {
            Err(syntax(self.path, self.line, format!("{keyword:?}"), format!("{w:?}")))
        }
    }
}
