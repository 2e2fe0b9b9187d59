//! Reading a CSV file of a run as it grows: the rows appended since the last look, whole ones
//! only (a writer may be mid-row), from the file's start again when it shrank (an older file
//! rewritten with this version's columns). The live page streams these; the TensorBoard log
//! turns them into events.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// What one look found.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    /// Whether the rows start again from the file's first (the first look, or it shrank).
    pub reset: bool,
    /// The file's header.
    pub header: Vec<String>,
    /// The new complete rows.
    pub rows: Vec<Vec<String>>,
}

/// Where the tail of one file stands.
#[derive(Debug, Default)]
pub struct Tail {
    offset: u64,
    header: Vec<String>,
}

impl Tail {
    /// The complete rows appended to `path` since the last call, or all of them the first
    /// time and after the file shrank; `None` when there is nothing new.
    pub fn read(&mut self, path: &Path) -> Option<Chunk> {
        let mut file = std::fs::File::open(path).ok()?;
        let len = file.metadata().ok()?.len();
        let reset = len < self.offset || self.offset == 0;
        if len < self.offset {
            *self = Tail::default();
        }
        if len == self.offset {
            return None;
        }
        file.seek(SeekFrom::Start(self.offset)).ok()?;
        let mut bytes = Vec::new();
        file.take(len - self.offset).read_to_end(&mut bytes).ok()?;
        // Only complete lines: a writer may be mid-row.
        let end = bytes.iter().rposition(|&b| b == b'\n')? + 1;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(self.offset == 0)
            .flexible(true)
            .from_reader(&bytes[..end]);
        if self.offset == 0 {
            self.header = reader.headers().ok()?.iter().map(str::to_string).collect();
        }
        let width = self.header.len();
        let rows: Vec<Vec<String>> = reader
            .records()
            .map_while(Result::ok)
            .filter(|r| r.len() == width)
            .map(|r| r.iter().map(str::to_string).collect())
            .collect();
        self.offset += end as u64;
        Some(Chunk {
            reset,
            header: self.header.clone(),
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first read gives the header and every complete row; a half-written row waits for
    /// its newline; a file that shrinks is read again from the start.
    #[test]
    fn a_tail_gives_complete_rows_once() {
        let path = std::env::temp_dir().join(format!("report-tail-{}.csv", std::process::id()));
        std::fs::write(&path, "a,b\n1,2\n3,").unwrap();
        let mut tail = Tail::default();
        let Chunk {
            reset,
            header,
            rows,
        } = tail.read(&path).unwrap();
        assert!(reset);
        assert_eq!(header, ["a", "b"]);
        assert_eq!(rows, [["1", "2"]]);
        assert!(tail.read(&path).is_none(), "the half row waits");
        std::fs::write(&path, "a,b\n1,2\n3,4\n5,6\n").unwrap();
        let Chunk { reset, rows, .. } = tail.read(&path).unwrap();
        assert!(!reset);
        assert_eq!(rows, [["3", "4"], ["5", "6"]]);
        std::fs::write(&path, "a,b,c\n1,2,\n").unwrap();
        let Chunk {
            reset,
            header,
            rows,
        } = tail.read(&path).unwrap();
        assert!(reset, "a shorter file is new");
        assert_eq!(header, ["a", "b", "c"]);
        assert_eq!(rows, [["1", "2", ""]]);
        std::fs::remove_file(path).unwrap();
    }
}
