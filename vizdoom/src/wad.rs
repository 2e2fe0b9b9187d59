//! The WAD container: a `PWAD` header, the lumps' bytes, and a directory of (offset, size,
//! name) entries, all little-endian. A map is a marker lump (`MAP01`) followed by its lumps
//! (`TEXTMAP`, `BEHAVIOR`, …) and `ENDMAP`; lump names are at most 8 bytes, NUL-padded.

use thiserror::Error;

/// One lump: an 8-byte name and its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lump {
    /// The name, ASCII, at most 8 bytes.
    pub name: String,
    /// The contents.
    pub data: Vec<u8>,
}

/// What is wrong with bytes that should be a WAD.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum WadError {
    /// The first four bytes are not `PWAD` or `IWAD`.
    #[error("not a WAD: it starts with {0:?}, not \"PWAD\" or \"IWAD\"")]
    Magic([u8; 4]),
    /// The file ends before what the header or the directory promise.
    #[error("truncated WAD: {0}")]
    Truncated(String),
    /// A lump name longer than 8 bytes or not ASCII.
    #[error("lump name {0:?} is not 1 to 8 ASCII characters")]
    Name(String),
}

/// A PWAD: its lumps in directory order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Wad {
    /// The lumps, in order.
    pub lumps: Vec<Lump>,
}

const HEADER: usize = 12;
const ENTRY: usize = 16;

impl Wad {
    /// Appends a lump.
    pub fn push(&mut self, name: &str, data: Vec<u8>) -> Result<(), WadError> {
        if name.is_empty() || name.len() > 8 || !name.is_ascii() {
            return Err(WadError::Name(name.to_string()));
        }
        self.lumps.push(Lump {
            name: name.to_string(),
            data,
        });
        Ok(())
    }

    /// The first lump called `name`, after the lump called `after` if one is given (a map's
    /// lumps follow its marker).
    pub fn find(&self, name: &str, after: Option<&str>) -> Option<&Lump> {
        let start = match after {
            Some(marker) => self.lumps.iter().position(|l| l.name == marker)? + 1,
            None => 0,
        };
        self.lumps[start..].iter().find(|l| l.name == name)
    }

    /// The file's bytes: header, lump data in order, directory at the end.
    pub fn to_bytes(&self) -> Vec<u8> {
        let data_len: usize = self.lumps.iter().map(|l| l.data.len()).sum();
        let mut out = Vec::with_capacity(HEADER + data_len + ENTRY * self.lumps.len());
        out.extend_from_slice(b"PWAD");
        out.extend_from_slice(&(self.lumps.len() as u32).to_le_bytes());
        out.extend_from_slice(&((HEADER + data_len) as u32).to_le_bytes());
        for lump in &self.lumps {
            out.extend_from_slice(&lump.data);
        }
        let mut offset = HEADER;
        for lump in &self.lumps {
            out.extend_from_slice(&(offset as u32).to_le_bytes());
            out.extend_from_slice(&(lump.data.len() as u32).to_le_bytes());
            let mut name = [0u8; 8];
            name[..lump.name.len()].copy_from_slice(lump.name.as_bytes());
            out.extend_from_slice(&name);
            offset += lump.data.len();
        }
        out
    }

    /// Reads a WAD back (either kind).
    pub fn parse(bytes: &[u8]) -> Result<Wad, WadError> {
        let word = |at: usize, what: &str| -> Result<usize, WadError> {
            bytes
                .get(at..at + 4)
                .map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize)
                .ok_or_else(|| WadError::Truncated(format!("{what} at byte {at}")))
        };
        let magic: [u8; 4] = bytes
            .get(..4)
            .ok_or_else(|| WadError::Truncated("no header".into()))?
            .try_into()
            .unwrap();
        if &magic != b"PWAD" && &magic != b"IWAD" {
            return Err(WadError::Magic(magic));
        }
        let count = word(4, "the lump count")?;
        let directory = word(8, "the directory offset")?;
        let mut lumps = Vec::with_capacity(count.min(bytes.len() / ENTRY));
        for i in 0..count {
            let entry = directory + i * ENTRY;
            let (offset, size) = (
                word(entry, "a directory entry")?,
                word(entry + 4, "a size")?,
            );
            let raw = bytes
                .get(entry + 8..entry + 16)
                .ok_or_else(|| WadError::Truncated(format!("lump {i}'s name")))?;
            let name: String = raw
                .iter()
                .take_while(|&&b| b != 0)
                .map(|&b| b as char)
                .collect();
            let data = bytes
                .get(offset..offset + size)
                .ok_or_else(|| {
                    WadError::Truncated(format!("lump {name} ({size} bytes at {offset})"))
                })?
                .to_vec();
            lumps.push(Lump { name, data });
        }
        Ok(Wad { lumps })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wad_is_laid_out_as_the_format_says() {
        let mut wad = Wad::default();
        wad.push("MAP01", vec![]).unwrap();
        wad.push("TEXTMAP", b"abc".to_vec()).unwrap();
        let bytes = wad.to_bytes();
        // Worked by hand: 12-byte header, 3 bytes of data, then two 16-byte entries.
        assert_eq!(bytes.len(), 12 + 3 + 32);
        assert_eq!(&bytes[..4], b"PWAD");
        assert_eq!(&bytes[4..8], &2u32.to_le_bytes());
        assert_eq!(&bytes[8..12], &15u32.to_le_bytes());
        assert_eq!(&bytes[12..15], b"abc");
        // MAP01: offset 12, size 0; TEXTMAP: offset 12, size 3.
        assert_eq!(&bytes[15..23], &[12, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&bytes[23..31], b"MAP01\0\0\0");
        assert_eq!(&bytes[31..39], &[12, 0, 0, 0, 3, 0, 0, 0]);
        assert_eq!(&bytes[39..47], b"TEXTMAP\0");
        assert_eq!(Wad::parse(&bytes).unwrap(), wad);
        assert_eq!(wad.find("TEXTMAP", Some("MAP01")).unwrap().data, b"abc");
        assert!(wad.find("TEXTMAP", Some("MAP02")).is_none());
    }

    #[test]
    fn bad_bytes_and_names_are_named() {
        assert_eq!(
            Wad::parse(b"ZWAD\0\0\0\0\0\0\0\0"),
            Err(WadError::Magic(*b"ZWAD"))
        );
        let mut wad = Wad::default();
        wad.push("TEXTMAP", vec![1, 2, 3]).unwrap();
        let bytes = wad.to_bytes();
        let err = Wad::parse(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(err.to_string().starts_with("truncated WAD"), "{err}");
        assert_eq!(
            wad.push("TOOLONGNAME", vec![]),
            Err(WadError::Name("TOOLONGNAME".into()))
        );
    }
}
