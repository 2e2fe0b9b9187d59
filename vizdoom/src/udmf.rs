//! UDMF, the text format of a map's `TEXTMAP` lump: blocks such as `vertex { x = 48.000;
//! y = 48.000; }` in the order vertices, linedefs, sidedefs, sectors, things, each block's
//! index its number. ZDoom builds the nodes of a UDMF map itself when the WAD holds none.
//!
//! [`write`] turns a [`Map`] into text; [`parse`] reads any UDMF text back into blocks of
//! key/value pairs (what the tests use to check an export, and enough to read another map's
//! things).

use std::fmt::Write;

use thiserror::Error;

/// A map vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    /// x, map units.
    pub x: f64,
    /// y, map units.
    pub y: f64,
}

/// A one-sided wall from `v1` to `v2`; its front side, on the right of `v1 → v2`, faces the
/// sector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linedef {
    /// Start vertex index.
    pub v1: usize,
    /// End vertex index.
    pub v2: usize,
    /// Its front sidedef.
    pub side: usize,
}

/// The face of a wall.
#[derive(Debug, Clone, PartialEq)]
pub struct Sidedef {
    /// The sector it faces.
    pub sector: usize,
    /// Its wall texture.
    pub texture: String,
}

/// A sector: floor, ceiling and light.
#[derive(Debug, Clone, PartialEq)]
pub struct Sector {
    /// Floor height.
    pub floor: i32,
    /// Ceiling height.
    pub ceiling: i32,
    /// Floor flat.
    pub floor_flat: String,
    /// Ceiling flat.
    pub ceiling_flat: String,
    /// Light level, 0 to 255.
    pub light: u8,
}

/// A thing: the player start or an item.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thing {
    /// Its editor number (1: player 1's start).
    pub kind: u32,
    /// Its thing id, for scripts (0: none).
    pub tid: u32,
    /// x, map units.
    pub x: f64,
    /// y, map units.
    pub y: f64,
    /// Facing, whole degrees (UDMF's angle is an integer).
    pub angle: i32,
}

/// A whole map.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Map {
    /// Vertices.
    pub vertices: Vec<Vertex>,
    /// Walls.
    pub linedefs: Vec<Linedef>,
    /// Wall faces.
    pub sidedefs: Vec<Sidedef>,
    /// Sectors.
    pub sectors: Vec<Sector>,
    /// Things.
    pub things: Vec<Thing>,
}

/// The map as UDMF text, namespace `zdoom`.
pub fn write(map: &Map) -> String {
    let mut out = String::from("namespace = \"zdoom\";\n");
    for v in &map.vertices {
        writeln!(out, "vertex {{ x = {:.3}; y = {:.3}; }}", v.x, v.y).unwrap();
    }
    for l in &map.linedefs {
        writeln!(
            out,
            "linedef {{ v1 = {}; v2 = {}; sidefront = {}; blocking = true; }}",
            l.v1, l.v2, l.side
        )
        .unwrap();
    }
    for s in &map.sidedefs {
        writeln!(
            out,
            "sidedef {{ sector = {}; texturemiddle = \"{}\"; }}",
            s.sector, s.texture
        )
        .unwrap();
    }
    for s in &map.sectors {
        writeln!(
            out,
            "sector {{ heightfloor = {}; heightceiling = {}; texturefloor = \"{}\"; \
             textureceiling = \"{}\"; lightlevel = {}; }}",
            s.floor, s.ceiling, s.floor_flat, s.ceiling_flat, s.light
        )
        .unwrap();
    }
    for t in &map.things {
        write!(
            out,
            "thing {{ type = {}; x = {:.3}; y = {:.3}; angle = {}; ",
            t.kind, t.x, t.y, t.angle
        )
        .unwrap();
        if t.tid != 0 {
            write!(out, "id = {}; ", t.tid).unwrap();
        }
        out.push_str(
            "skill1 = true; skill2 = true; skill3 = true; skill4 = true; skill5 = true; \
             single = true; coop = true; dm = true; }\n",
        );
    }
    out
}

/// One parsed block: its kind (`vertex`, `thing`, …) and its fields in order, values as
/// written (strings without their quotes).
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// The block's keyword.
    pub kind: String,
    /// `key = value` pairs.
    pub fields: Vec<(String, String)>,
}

impl Block {
    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }

    /// The value of `key` as a number.
    pub fn number(&self, key: &str) -> Result<f64, UdmfError> {
        let raw = self
            .get(key)
            .ok_or_else(|| UdmfError(format!("a {} block has no {key}", self.kind)))?;
        raw.parse()
            .map_err(|_| UdmfError(format!("{} {key} = {raw:?} is not a number", self.kind)))
    }
}

/// Text that is not UDMF, with what was expected.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("bad TEXTMAP: {0}")]
pub struct UdmfError(pub String);

/// The text's namespace and blocks. Comments (`//`, `/* */`) are skipped.
pub fn parse(text: &str) -> Result<(String, Vec<Block>), UdmfError> {
    let mut tokens = tokenize(text)?.into_iter().peekable();
    let mut namespace = None;
    let mut blocks = Vec::new();
    while let Some(word) = tokens.next() {
        match tokens.next().as_deref() {
            Some("=") => {
                let value = tokens
                    .next()
                    .ok_or_else(|| UdmfError(format!("{word} = …?")))?;
                expect(&mut tokens, ";")?;
                if word.eq_ignore_ascii_case("namespace") {
                    namespace = Some(unquote(&value));
                }
            }
            Some("{") => {
                let mut fields = Vec::new();
                loop {
                    let key = tokens
                        .next()
                        .ok_or_else(|| UdmfError(format!("{word} block not closed")))?;
                    if key == "}" {
                        break;
                    }
                    expect(&mut tokens, "=")?;
                    let value = tokens
                        .next()
                        .ok_or_else(|| UdmfError(format!("{word} {key} has no value")))?;
                    expect(&mut tokens, ";")?;
                    fields.push((key, unquote(&value)));
                }
                blocks.push(Block { kind: word, fields });
            }
            other => {
                return Err(UdmfError(format!(
                    "expected `=` or `{{` after {word:?}, found {other:?}"
                )));
            }
        }
    }
    let namespace = namespace.ok_or_else(|| UdmfError("no namespace".into()))?;
    Ok((namespace, blocks))
}

fn expect(tokens: &mut impl Iterator<Item = String>, want: &str) -> Result<(), UdmfError> {
    match tokens.next() {
        Some(t) if t == want => Ok(()),
        other => Err(UdmfError(format!("expected `{want}`, found {other:?}"))),
    }
}

fn unquote(value: &str) -> String {
    value
        .strip_prefix('"')
        .and_then(|v| v.strip_suffix('"'))
        .unwrap_or(value)
        .to_string()
}

fn tokenize(text: &str) -> Result<Vec<String>, UdmfError> {
    let mut tokens = Vec::new();
    let mut chars = text.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c == '/' {
            chars.next();
            match chars.next() {
                Some('/') => {
                    for c in chars.by_ref() {
                        if c == '\n' {
                            break;
                        }
                    }
                }
                Some('*') => {
                    let mut last = ' ';
                    loop {
                        match chars.next() {
                            Some('/') if last == '*' => break,
                            Some(c) => last = c,
                            None => return Err(UdmfError("comment not closed".into())),
                        }
                    }
                }
                _ => return Err(UdmfError("stray `/`".into())),
            }
        } else if "{}=;".contains(c) {
            tokens.push(c.to_string());
            chars.next();
        } else if c == '"' {
            let mut s = String::from('"');
            chars.next();
            loop {
                match chars.next() {
                    Some('"') => break,
                    Some('\\') => s.extend(chars.next()),
                    Some(c) => s.push(c),
                    None => return Err(UdmfError("string not closed".into())),
                }
            }
            s.push('"');
            tokens.push(s);
        } else {
            let mut s = String::new();
            while let Some(&c) = chars.peek() {
                if c.is_whitespace() || "{}=;\"/".contains(c) {
                    break;
                }
                s.push(c);
                chars.next();
            }
            tokens.push(s);
        }
    }
    Ok(tokens)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_text_parses_back_field_by_field() {
        let map = Map {
            vertices: vec![Vertex { x: 48.0, y: 0.5 }],
            linedefs: vec![Linedef {
                v1: 0,
                v2: 0,
                side: 0,
            }],
            sidedefs: vec![Sidedef {
                sector: 0,
                texture: "STARTAN2".into(),
            }],
            sectors: vec![Sector {
                floor: 0,
                ceiling: 128,
                floor_flat: "FLOOR0_1".into(),
                ceiling_flat: "CEIL1_1".into(),
                light: 192,
            }],
            things: vec![Thing {
                kind: 1,
                tid: 0,
                x: 420.0,
                y: 420.0,
                angle: 259,
            }],
        };
        let (namespace, blocks) = parse(&write(&map)).unwrap();
        assert_eq!(namespace, "zdoom");
        let kinds: Vec<&str> = blocks.iter().map(|b| b.kind.as_str()).collect();
        assert_eq!(kinds, ["vertex", "linedef", "sidedef", "sector", "thing"]);
        assert_eq!(blocks[0].number("y").unwrap(), 0.5);
        assert_eq!(blocks[2].get("texturemiddle"), Some("STARTAN2"));
        assert_eq!(blocks[3].number("heightceiling").unwrap(), 128.0);
        assert_eq!(blocks[4].number("angle").unwrap(), 259.0);
        assert_eq!(blocks[4].get("id"), None, "tid 0 is not written");
    }

    #[test]
    fn comments_and_bad_text() {
        let (_, blocks) =
            parse("namespace=\"zdoom\"; // a map\n/* things */ thing { x = 1; type = 2; }")
                .unwrap();
        assert_eq!(blocks[0].number("type").unwrap(), 2.0);
        assert_eq!(
            parse("thing { x = 1 }").unwrap_err(),
            UdmfError("expected `;`, found Some(\"}\")".into())
        );
        assert_eq!(
            parse("thing { }").unwrap_err(),
            UdmfError("no namespace".into())
        );
        let (_, blocks) = parse("namespace = \"zdoom\"; vertex { x = a; }").unwrap();
        assert_eq!(
            blocks[0].number("x").unwrap_err(),
            UdmfError("vertex x = \"a\" is not a number".into())
        );
    }
}
