//! Tokens of VRML97 text: identifiers, strings, numbers (float, decimal or `0x` hex integers)
//! and the punctuation `{ } [ ] .`, each with its source position. Comments, commas and white
//! space separate tokens and are dropped.

use crate::skeleton::model::{ModelError, SourcePos};
use crate::skeleton::transform::parse_float;

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Tok<'t> {
    Ident(&'t str),
    Str(String),
    Num(Num),
    LBrace,
    RBrace,
    LBracket,
    RBracket,
    Period,
    Eof,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Num {
    pub(super) value: f64,
    pub(super) kind: NumKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum NumKind {
    Int,
    Hex,
    Float,
}

#[derive(Debug, Clone)]
pub(super) struct Token<'t> {
    pub(super) tok: Tok<'t>,
    pub(super) pos: SourcePos,
}

pub(super) fn describe(tok: &Tok) -> String {
    match tok {
        Tok::Ident(s) => format!("'{}'", clip(s)),
        Tok::Str(_) => "a string".into(),
        Tok::Num(_) => "a number".into(),
        Tok::LBrace => "'{'".into(),
        Tok::RBrace => "'}'".into(),
        Tok::LBracket => "'['".into(),
        Tok::RBracket => "']'".into(),
        Tok::Period => "'.'".into(),
        Tok::Eof => "the end of the file".into(),
    }
}

/// At most 40 characters of `text`, for messages.
pub(super) fn clip(text: &str) -> String {
    match text.char_indices().nth(40) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text.to_string(),
    }
}

/// Characters that end an identifier or number (besides white space and control characters).
fn is_delimiter(c: char) -> bool {
    c.is_whitespace() || c.is_control() || matches!(c, ',' | '"' | '#' | '\'' | '\\' | '{' | '}' | '[' | ']')
}

struct Lexer<'t> {
    pub(super) text: &'t str,
    pub(super) at: usize,
    pub(super) line: u32,
    pub(super) column: u32,
}

impl<'t> Lexer<'t> {
    fn peek(&self) -> Option<char> {
        self.text[self.at..].chars().next()
    }

    fn peek2(&self) -> Option<char> {
        self.text[self.at..].chars().nth(1)
    }

    fn bump(&mut self) -> Option<char> {
        let c = self.peek()?;
        self.at += c.len_utf8();
        if c == '\n' {
            self.line = self.line.saturating_add(1);
            self.column = 1;
        } else {
            self.column = self.column.saturating_add(1);
        }
        Some(c)
    }

    fn pos(&self) -> SourcePos {
        SourcePos { line: self.line, column: self.column }
    }

    /// The run of non-delimiter characters from here, consumed; `stop_at_period` for identifiers.
    fn run(&mut self, stop_at_period: bool) -> &'t str {
        let start = self.at;
        while let Some(c) = self.peek() {
            if is_delimiter(c) || (stop_at_period && c == '.') {
                break;
            }
            self.bump();
        }
        &self.text[start..self.at]
    }
}

pub(super) fn tokenize(text: &str) -> Result<Vec<Token<'_>>, ModelError> {
    let mut lx = Lexer { text, at: 0, line: 1, column: 1 };
    let mut out = Vec::new();
    let syntax = |pos, message| ModelError::Syntax { pos, message };
    loop {
        let pos = lx.pos();
        let Some(c) = lx.peek() else {
            out.push(Token { tok: Tok::Eof, pos });
            return Ok(out);
        };
        let tok = match c {
            ' ' | '\t' | '\r' | '\n' | ',' => {
                lx.bump();
                continue;
            }
            '#' => {
                while lx.peek().is_some_and(|c| c != '\n') {
                    lx.bump();
                }
                continue;
            }
            '"' => {
                lx.bump();
                let mut s = String::new();
                loop {
                    match lx.bump() {
                        None => return Err(syntax(pos, "unterminated string".into())),
                        Some('"') => break,
                        // `\"` and `\\` are the escapes; a backslash before anything else is kept.
                        Some('\\') => match lx.peek() {
                            Some(e @ ('"' | '\\')) => {
                                lx.bump();
                                s.push(e);
                            }
                            _ => s.push('\\'),
                        },
                        Some(c) => s.push(c),
                    }
                }
                Tok::Str(s)
            }
            '{' | '}' | '[' | ']' => {
                lx.bump();
                match c {
                    '{' => Tok::LBrace,
                    '}' => Tok::RBrace,
                    '[' => Tok::LBracket,
                    _ => Tok::RBracket,
                }
            }
            '.' if !lx.peek2().is_some_and(|c| c.is_ascii_digit()) => {
                lx.bump();
                Tok::Period
            }
            '0'..='9' | '+' | '-' | '.' => {
                let word = lx.run(false);
                match parse_number(word) {
                    Some(n) => Tok::Num(n),
                    None => return Err(syntax(pos, format!("'{}' is not a number", clip(word)))),
                }
            }
            c if is_delimiter(c) => {
                return Err(syntax(pos, format!("unexpected character {c:?}")));
            }
            _ => Tok::Ident(lx.run(true)),
        };
        out.push(Token { tok, pos });
    }
}

/// A VRML number: a float (see [`parse_float`]), a decimal integer or a `0x` hex integer.
fn parse_number(word: &str) -> Option<Num> {
    let digits = word.strip_prefix(['+', '-']).unwrap_or(word);
    if let Some(hex) = digits.strip_prefix("0x").or_else(|| digits.strip_prefix("0X")) {
        if hex.is_empty() || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        let magnitude = u64::from_str_radix(hex, 16).ok()? as f64;
        let value = if word.starts_with('-') { -magnitude } else { magnitude };
        return Some(Num { value, kind: NumKind::Hex });
    }
    let value = parse_float(word)?;
    let kind = if digits.bytes().all(|b| b.is_ascii_digit()) { NumKind::Int } else { NumKind::Float };
    Some(Num { value, kind })
}
