//! Positions in a TOML source: byte offsets to line/column, key paths to spans and back.

use std::fmt;
use std::ops::Range;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathSeg {
    /// A table key, as written (without quotes).
    Key(String),
    /// An index into an array (of tables), 0-based.
    Index(usize),
}

/// A dotted key path such as `servo[3].min_deg` (array indices are 0-based).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyPath(pub Vec<PathSeg>);

impl KeyPath {
    /// The empty path: the document's top level.
    #[must_use]
    pub fn root() -> KeyPath {
        KeyPath(Vec::new())
    }

    /// This path extended by a key.
    #[must_use]
    pub fn key(&self, k: &str) -> KeyPath {
        let mut p = self.clone();
        p.0.push(PathSeg::Key(k.to_owned()));
        p
    }

    /// This path extended by an array index.
    #[must_use]
    pub fn index(&self, i: usize) -> KeyPath {
        let mut p = self.clone();
        p.0.push(PathSeg::Index(i));
        p
    }

    /// This path followed by `rest`.
    #[must_use]
    pub fn join(&self, rest: &KeyPath) -> KeyPath {
        let mut p = self.clone();
        p.0.extend(rest.0.iter().cloned());
        p
    }

    /// Parses a path written as `a.b[2].c`.
    #[must_use]
    pub fn parse(text: &str) -> KeyPath {
        let mut segs = Vec::new();
        for part in text.split('.').filter(|p| !p.is_empty()) {
            let (key, rest) = part.split_once('[').map_or((part, ""), |(k, r)| (k, r));
            if !key.is_empty() {
                segs.push(PathSeg::Key(key.to_owned()));
            }
            for idx in rest.split('[') {
                if let Ok(i) = idx.trim_end_matches(']').parse() {
                    segs.push(PathSeg::Index(i));
                }
            }
        }
        KeyPath(segs)
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return f.write_str("(top level)");
        }
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                PathSeg::Key(k) if i == 0 => write!(f, "{k}")?,
                PathSeg::Key(k) => write!(f, ".{k}")?,
                PathSeg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// 1-based line and column (in characters) of a byte offset.
#[must_use]
pub fn line_col(text: &str, offset: usize) -> (u32, u32) {
    let offset = offset.min(text.len());
    let offset = (0..=offset).rev().find(|&o| text.is_char_boundary(o)).unwrap_or(0);
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (u32::try_from(line).unwrap_or(u32::MAX), u32::try_from(column).unwrap_or(u32::MAX))
}

/// A parsed TOML document kept for locating keys.
pub struct SourceMap<'a> {
    doc: Option<Spanned<DeTable<'a>>>,
}

impl<'a> SourceMap<'a> {
    /// Parses `text`; a document that does not parse maps nothing.
    #[must_use]
    pub fn new(text: &'a str) -> SourceMap<'a> {
        SourceMap { doc: DeTable::parse(text).ok() }
    }

    /// The span of the value at `path`, or of the deepest ancestor that exists.
    #[must_use]
    pub fn span_of(&self, path: &KeyPath) -> Option<Range<usize>> {
        let doc = self.doc.as_ref()?;
        let mut best = None;
        let mut table: Option<&DeTable<'a>> = Some(doc.get_ref());
        let mut array: Option<&[Spanned<DeValue<'a>>]> = None;
        for seg in &path.0 {
            let value: &Spanned<DeValue<'a>> = match (seg, table, array) {
                (PathSeg::Key(k), Some(t), _) => {
                    match t.iter().find(|(key, _)| key.get_ref().as_ref() == k.as_str()) {
                        Some((_, v)) => v,
                        None => break,
                    }
                }
                (PathSeg::Index(i), _, Some(a)) => match a.get(*i) {
                    Some(v) => v,
                    None => break,
                },
                _ => break,
            };
            best = Some(value.span());
            table = value.get_ref().as_table();
            array = value.get_ref().as_array().map(AsRef::as_ref);
        }
        best
    }

    /// The key path of the innermost key or value whose span contains `offset`.
    #[must_use]
    pub fn path_at(&self, offset: usize) -> KeyPath {
        let mut best = KeyPath::root();
        if let Some(doc) = &self.doc {
            let mut path = KeyPath::root();
            deepest_in_table(doc.get_ref(), offset, &mut path, &mut best);
        }
        best
    }
}

// Containers' spans do not always cover their entries (an array of tables spans its first
// header only), so every child is searched and the deepest match wins.
fn deepest_in_table(table: &DeTable<'_>, offset: usize, path: &mut KeyPath, best: &mut KeyPath) {
    for (k, v) in table.iter() {
        path.0.push(PathSeg::Key(k.get_ref().to_string()));
        deepest_in_value(v, k.span().contains(&offset), offset, path, best);
        path.0.pop();
    }
}

fn deepest_in_value(
    value: &Spanned<DeValue<'_>>,
    key_hit: bool,
    offset: usize,
    path: &mut KeyPath,
    best: &mut KeyPath,
) {
    if (key_hit || value.span().contains(&offset)) && path.0.len() > best.0.len() {
        *best = path.clone();
    }
    if let Some(t) = value.get_ref().as_table() {
        deepest_in_table(t, offset, path, best);
    } else if let Some(a) = value.get_ref().as_array() {
        for (i, v) in a.iter().enumerate() {
            path.0.push(PathSeg::Index(i));
            deepest_in_value(v, false, offset, path, best);
            path.0.pop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str =
        "name = \"p\"\n[bus]\nbaud_rate = 57600\n\n[[servo]]\nid = 1\n[[servo]]\nid = 2\nmin_deg = -30\n";

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col(DOC, 0), (1, 1));
        let at = DOC.find("57600").unwrap();
        assert_eq!(line_col(DOC, at), (3, 13));
        assert_eq!(line_col("é = 1", 3), (1, 3));
    }

    #[test]
    fn paths_map_to_spans_and_back() {
        let map = SourceMap::new(DOC);
        let p = KeyPath::parse("servo[1].min_deg");
        assert_eq!(p.to_string(), "servo[1].min_deg");
        let span = map.span_of(&p).unwrap();
        assert_eq!(&DOC[span.clone()], "-30");
        assert_eq!(map.path_at(span.start), p);
        let baud = map.span_of(&KeyPath::parse("bus.baud_rate")).unwrap();
        assert_eq!(&DOC[baud], "57600");
        // A missing key falls back to its deepest existing ancestor.
        // (A table in an array of tables spans its header.)
        let fallback = map.span_of(&KeyPath::parse("servo[0].axis")).unwrap();
        assert_eq!(line_col(DOC, fallback.start).0, 5, "{:?}", &DOC[fallback]);
    }
}
