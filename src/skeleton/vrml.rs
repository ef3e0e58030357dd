//! VRML97 loader: the first H-Anim humanoid of a `.wrl` file and the tree of its joints.
//!
//! No VRML crate is well kept, so this is a small hand-written tokenizer and recursive-descent
//! parser for the VRML97 node syntax (ISO/IEC 14772-1 §5, Annex A).
//!
//! H-Anim 1.1 and 200x files declare their node types as PROTOs. A node is a humanoid, joint,
//! segment or site by its type name (`Humanoid`/`HAnimHumanoid`, `Joint`/`HAnimJoint`,
//! `Segment`/`HAnimSegment`, `Site`/`HAnimSite`), whether or not a PROTO declares it. The
//! humanoid's joints come from its `humanoidBody` (H-Anim 1.1) and `skeleton` (200x) fields.
//! Humanoids, joints, sites and `Transform`s transform their children as a VRML Transform does;
//! a field left out takes the PROTO's declared default, else the Transform default.
//!
//! Only the first humanoid (in pre-order) is read. Its flat `joints`/`segments`/`sites` lists
//! are parsed, so a USE there must name an earlier DEF, but they do not shape the tree. PROTO
//! bodies are parsed in their own DEF scope and then ignored. A joint's position is that of its
//! node statement: the `DEF` keyword if it has one, else its type name.
//!
//! Each segment below a joint contributes the triangle geometry of the `Shape`s in its
//! `children` (see `geometry.rs` for the node types), through nested `Transform`, `Group`,
//! `Anchor`, `Billboard`, `Collision`, `Switch` (its `whichChoice`) and `LOD` (its first level),
//! whether placed directly or by USE. Joints, segments and sites nested in a segment are not its
//! geometry (the first two are read on their own).

use std::collections::HashMap;

use glam::{DAffine3, DQuat, DVec3};

use super::geometry::{Collected, GeometryKind, MAX_GEOMETRY_WORK, NODE_WORK, too_much_geometry, triangles};
use super::model::{GeometryError, Model, ModelError, ModelFormat, ModelJoint, ModelSegment, SourcePos};
use super::transform::{TransformFields, parse_float, rotation_from_axis_angle};

/// Deepest node nesting the parser and the skeleton walk follow.
const MAX_DEPTH: usize = 256;

/// Parses VRML97 text and returns its first humanoid.
pub fn parse_vrml(text: &str) -> Result<Model, ModelError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text); // a UTF-8 byte-order mark
    if text.starts_with("#VRML V1.0") {
        return Err(ModelError::Syntax {
            pos: SourcePos { line: 1, column: 1 },
            message: "VRML 1.0 is not supported (only VRML97, `#VRML V2.0 utf8`)".into(),
        });
    }
    let tokens = tokenize(text)?;
    let mut parser = Parser::new(&tokens);
    let scene = parser.parse_scene()?;
    let ast = parser.ast;

    let mut walk = Walk {
        ast: &ast,
        tokens: &tokens,
        joints: Vec::new(),
        segments: Vec::new(),
        geometry_error: None,
        placed: HashMap::new(),
        names: HashMap::new(),
        work: 0,
    };
    let Some((humanoid, world)) = walk.find_humanoid(&scene, DAffine3::IDENTITY, 0)? else {
        return Err(ModelError::NoHumanoid {
            pos: SourcePos { line: 1, column: 1 },
            message: "no Humanoid or HAnimHumanoid node in the scene".into(),
        });
    };
    let node = &ast.nodes[humanoid];
    for field in &node.fields {
        if let ("humanoidBody" | "skeleton", Value::Nodes(roots)) = (field.name, &field.value) {
            for root in roots {
                walk.visit(*root, world, None, 0)?;
            }
        }
    }
    if walk.joints.is_empty() {
        return Err(ModelError::NoHumanoid {
            pos: node.pos,
            message: format!("the {} has no skeleton joints", node.type_name),
        });
    }
    Ok(Model {
        name: ast.string_field(node, "name").unwrap_or_default().to_string(),
        format: ModelFormat::Vrml97,
        joints: walk.joints,
        segments: if walk.geometry_error.is_some() { Vec::new() } else { walk.segments },
        geometry_error: walk.geometry_error,
    })
}

// ---------------------------------------------------------------------------------------------
// Tokens

#[derive(Debug, Clone, PartialEq)]
enum Tok<'t> {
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
struct Num {
    value: f64,
    kind: NumKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NumKind {
    Int,
    Hex,
    Float,
}

#[derive(Debug, Clone)]
struct Token<'t> {
    tok: Tok<'t>,
    pos: SourcePos,
}

fn describe(tok: &Tok) -> String {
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
fn clip(text: &str) -> String {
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
    text: &'t str,
    at: usize,
    line: u32,
    column: u32,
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

fn tokenize(text: &str) -> Result<Vec<Token<'_>>, ModelError> {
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

// ---------------------------------------------------------------------------------------------
// Syntax tree

/// What a node type means to the loader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Humanoid,
    Joint,
    Segment,
    Site,
    Transform,
    Group,
    Other,
}

impl Kind {
    fn of(type_name: &str) -> Self {
        match type_name {
            "Humanoid" | "HAnimHumanoid" => Self::Humanoid,
            "Joint" | "HAnimJoint" => Self::Joint,
            "Segment" | "HAnimSegment" => Self::Segment,
            "Site" | "HAnimSite" => Self::Site,
            "Transform" => Self::Transform,
            "Group" => Self::Group,
            _ => Self::Other,
        }
    }
}

/// A parsed node; USE references share it.
#[derive(Debug)]
struct Node<'t> {
    type_name: &'t str,
    /// The node statement's start: its `DEF`, else its type name.
    pos: SourcePos,
    def: Option<&'t str>,
    proto: Option<usize>,
    fields: Vec<Field<'t>>,
    /// A joint is this node or somewhere below it (through any node field).
    has_joint: bool,
    has_humanoid: bool,
    /// Likewise a segment, and a `Shape`.
    has_segment: bool,
    has_shape: bool,
}

#[derive(Debug)]
struct Field<'t> {
    name: &'t str,
    pos: SourcePos,
    value: Value,
}

/// One placement of a node: where the node (or the USE of it) stands.
#[derive(Debug, Clone, Copy)]
struct NodeRef {
    id: usize,
    pos: SourcePos,
}

#[derive(Debug)]
enum Value {
    /// `[ ]`
    Empty,
    Numbers(Vec<Num>),
    Strings(Vec<String>),
    Bools(Vec<bool>),
    /// SFNode `NULL`.
    Null,
    Nodes(Vec<NodeRef>),
    /// `IS name` inside a PROTO body.
    Is,
}

impl Value {
    fn describe(&self) -> String {
        match self {
            Self::Empty => "an empty list".into(),
            Self::Numbers(v) => {
                format!("{} number{}", v.len(), if v.len() == 1 { "" } else { "s" })
            }
            Self::Strings(v) => {
                format!("{} string{}", v.len(), if v.len() == 1 { "" } else { "s" })
            }
            Self::Bools(_) => "TRUE/FALSE".into(),
            Self::Null => "NULL".into(),
            Self::Nodes(v) => format!("{} node{}", v.len(), if v.len() == 1 { "" } else { "s" }),
            Self::Is => "IS".into(),
        }
    }
}

#[derive(Debug)]
struct Proto<'t> {
    fields: Vec<ProtoField<'t>>,
}

#[derive(Debug)]
struct ProtoField<'t> {
    name: &'t str,
    ty: FieldType,
    /// The declared default (`field`/`exposedField` of a PROTO; none for events and EXTERNPROTOs).
    default: Option<Field<'t>>,
}

/// A VRML97 field type (plus the X3D classic-encoding additions), e.g. `SFVec3f`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FieldType {
    multiple: bool,
    base: Base,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Base {
    Bool,
    String,
    Node,
    Image,
    /// `n` floats per value (SFFloat 1, SFVec3f 3, SFRotation 4, SFMatrix4f 16…).
    Floats(usize),
    /// `n` integers per value.
    Ints(usize),
}

impl FieldType {
    fn parse(name: &str) -> Option<Self> {
        let (multiple, rest) =
            if let Some(r) = name.strip_prefix("MF") { (true, r) } else { (false, name.strip_prefix("SF")?) };
        let base = match rest {
            "Bool" => Base::Bool,
            "String" => Base::String,
            "Node" => Base::Node,
            "Image" => Base::Image,
            "Int32" => Base::Ints(1),
            "Float" | "Double" | "Time" => Base::Floats(1),
            "Vec2f" | "Vec2d" => Base::Floats(2),
            "Vec3f" | "Vec3d" | "Color" => Base::Floats(3),
            "Vec4f" | "Vec4d" | "Rotation" | "ColorRGBA" => Base::Floats(4),
            "Matrix3f" | "Matrix3d" => Base::Floats(9),
            "Matrix4f" | "Matrix4d" => Base::Floats(16),
            _ => return None,
        };
        Some(Self { multiple, base })
    }

    /// Whether `value` is a valid value of this type (`Err` says why not).
    fn check(self, value: &Value) -> Result<(), String> {
        let ok = match (self.base, value) {
            (_, Value::Is) => true,
            (_, Value::Empty) => self.multiple,
            (Base::Bool, Value::Bools(v)) => self.multiple || v.len() == 1,
            (Base::String, Value::Strings(v)) => self.multiple || v.len() == 1,
            (Base::Node, Value::Nodes(v)) => self.multiple || v.len() == 1,
            (Base::Node, Value::Null) => !self.multiple,
            (Base::Image, Value::Numbers(v)) => {
                !self.multiple && v.len() >= 3 && v.iter().all(|n| n.kind != NumKind::Float)
            }
            (Base::Floats(n), Value::Numbers(v)) => {
                if let Some(hex) = v.iter().find(|x| x.kind == NumKind::Hex) {
                    return Err(format!("hex integer {} where a float is expected", hex.value));
                }
                if self.multiple { v.len() % n == 0 } else { v.len() == n }
            }
            (Base::Ints(n), Value::Numbers(v)) => {
                if v.iter().any(|x| x.kind == NumKind::Float) {
                    return Err("a float where an integer is expected".into());
                }
                if self.multiple { v.len() % n == 0 } else { v.len() == n }
            }
            _ => false,
        };
        if ok { Ok(()) } else { Err(format!("expected {}, found {}", self.expected(), value.describe())) }
    }

    fn expected(self) -> String {
        let what = match self.base {
            Base::Bool => "TRUE or FALSE".to_string(),
            Base::String => "a string".to_string(),
            Base::Node => "a node".to_string(),
            Base::Image => "an image (width height components pixels…)".to_string(),
            Base::Floats(1) => "a number".to_string(),
            Base::Floats(n) | Base::Ints(n) => format!("{n} numbers"),
        };
        if self.multiple { format!("a list of {what}") } else { what }
    }
}

/// Types of the built-in Transform and Group fields the loader reads.
fn builtin_field_type(type_name: &str, field: &str) -> Option<FieldType> {
    let ty = FieldType::parse;
    match (type_name, field) {
        ("Transform" | "Group", "children" | "addChildren" | "removeChildren") => ty("MFNode"),
        ("Transform" | "Group", "bboxCenter" | "bboxSize") => ty("SFVec3f"),
        ("Transform", "translation" | "scale" | "center") => ty("SFVec3f"),
        ("Transform", "rotation" | "scaleOrientation") => ty("SFRotation"),
        _ => None,
    }
}

#[derive(Debug, Default)]
struct Ast<'t> {
    nodes: Vec<Node<'t>>,
    protos: Vec<Proto<'t>>,
}

impl<'t> Ast<'t> {
    /// The node's field `name`, or the PROTO's default for it.
    fn field<'s>(&'s self, node: &'s Node<'t>, name: &str) -> Option<&'s Field<'t>> {
        node.fields.iter().find(|f| f.name == name).or_else(|| {
            let proto = &self.protos[node.proto?];
            proto.fields.iter().find(|f| f.name == name)?.default.as_ref()
        })
    }

    fn string_field<'s>(&'s self, node: &'s Node<'t>, name: &str) -> Option<&'s str> {
        match &self.field(node, name)?.value {
            Value::Strings(v) => v.first().map(String::as_str),
            _ => None,
        }
    }
}

/// DEF names and PROTO names visible at one level: the file, or one PROTO's body.
#[derive(Default)]
struct Scope<'t> {
    defs: HashMap<&'t str, usize>,
    protos: HashMap<&'t str, usize>,
}

struct Parser<'a, 't> {
    tokens: &'a [Token<'t>],
    at: usize,
    ast: Ast<'t>,
    scopes: Vec<Scope<'t>>,
    /// How many PROTO bodies enclose the current token (IS is allowed only inside one).
    in_body: usize,
}

type Parsed<T> = Result<T, ModelError>;

/// A node's `Type {`, read before its fields.
struct NodeHead<'t> {
    type_name: &'t str,
    type_pos: SourcePos,
    open: SourcePos,
    proto: Option<usize>,
}

/// Words that begin a statement, not a field, inside a node body.
fn is_body_keyword(word: &str) -> bool {
    matches!(
        word,
        "ROUTE"
            | "PROTO"
            | "EXTERNPROTO"
            | "eventIn"
            | "eventOut"
            | "field"
            | "exposedField"
            | "inputOnly"
            | "outputOnly"
            | "initializeOnly"
            | "inputOutput"
    )
}

/// Words that are values (or DEF/USE), never node types.
fn is_value_keyword(word: &str) -> bool {
    matches!(word, "TRUE" | "FALSE" | "NULL" | "IS" | "DEF" | "USE")
}

/// Appends a list item to the items so far; they must be of one kind.
fn merge(list: Value, item: Value, pos: SourcePos) -> Parsed<Value> {
    Ok(match (list, item) {
        (Value::Empty, item) => item,
        (Value::Numbers(mut a), Value::Numbers(b)) => {
            a.extend(b);
            Value::Numbers(a)
        }
        (Value::Strings(mut a), Value::Strings(b)) => {
            a.extend(b);
            Value::Strings(a)
        }
        (Value::Bools(mut a), Value::Bools(b)) => {
            a.extend(b);
            Value::Bools(a)
        }
        (Value::Nodes(mut a), Value::Nodes(b)) => {
            a.extend(b);
            Value::Nodes(a)
        }
        (a, b) => {
            return Err(ModelError::Syntax {
                pos,
                message: format!("a list cannot mix {} with {}", a.describe(), b.describe()),
            });
        }
    })
}

impl<'a, 't> Parser<'a, 't> {
    fn new(tokens: &'a [Token<'t>]) -> Self {
        Self { tokens, at: 0, ast: Ast::default(), scopes: vec![Scope::default()], in_body: 0 }
    }

    fn peek(&self) -> &'a Token<'t> {
        &self.tokens[self.at.min(self.tokens.len() - 1)]
    }

    fn peek_at(&self, ahead: usize) -> &'a Tok<'t> {
        &self.tokens[(self.at + ahead).min(self.tokens.len() - 1)].tok
    }

    fn next(&mut self) -> &'a Token<'t> {
        let t = self.peek();
        if self.at < self.tokens.len() - 1 {
            self.at += 1;
        }
        t
    }

    fn unexpected(&self, expected: &str) -> ModelError {
        let t = self.peek();
        ModelError::Syntax { pos: t.pos, message: format!("expected {expected}, found {}", describe(&t.tok)) }
    }

    fn expect(&mut self, tok: &Tok, what: &str) -> Parsed<SourcePos> {
        if &self.peek().tok == tok { Ok(self.next().pos) } else { Err(self.unexpected(what)) }
    }

    fn ident(&mut self, what: &str) -> Parsed<(&'t str, SourcePos)> {
        match self.peek().tok {
            Tok::Ident(s) => Ok((s, self.next().pos)),
            _ => Err(self.unexpected(what)),
        }
    }

    fn scope(&mut self) -> &mut Scope<'t> {
        self.scopes.last_mut().expect("the file scope is never popped")
    }

    fn too_deep(pos: SourcePos) -> ModelError {
        ModelError::Invalid { pos, message: format!("nesting deeper than {MAX_DEPTH} nodes") }
    }

    fn parse_scene(&mut self) -> Parsed<Vec<NodeRef>> {
        let mut nodes = Vec::new();
        while self.peek().tok != Tok::Eof {
            if let Some(node) = self.statement(0)? {
                nodes.push(node);
            }
        }
        Ok(nodes)
    }

    /// A node, PROTO, EXTERNPROTO or ROUTE statement; `Some` for a node.
    fn statement(&mut self, depth: usize) -> Parsed<Option<NodeRef>> {
        match self.peek().tok {
            Tok::Ident("PROTO") => self.proto(depth).map(|()| None),
            Tok::Ident("EXTERNPROTO") => self.externproto().map(|()| None),
            Tok::Ident("ROUTE") => self.route().map(|()| None),
            _ => self.node_statement(depth).map(Some),
        }
    }

    // The recursion goes node_statement → node → field_value | list → node_statement. Debug
    // builds give every local its own stack slot, so these four stay lean and leave the work
    // that does not recurse (field checks, errors, scalars) to helpers.

    /// `DEF name Type { … }`, `USE name` or `Type { … }`.
    fn node_statement(&mut self, depth: usize) -> Parsed<NodeRef> {
        let start = self.peek().pos;
        let def = match self.peek().tok {
            Tok::Ident("USE") => return self.use_statement(),
            Tok::Ident("DEF") => Some(self.def_name()?),
            Tok::Ident(_) => None,
            _ => return Err(self.unexpected("a node")),
        };
        let id = self.node(depth, start, def)?;
        if let Some(name) = def {
            // Registered after the node is complete, so a node can never contain itself.
            self.scope().defs.insert(name, id);
        }
        Ok(NodeRef { id, pos: start })
    }

    fn node(&mut self, depth: usize, start: SourcePos, def: Option<&'t str>) -> Parsed<usize> {
        if depth >= MAX_DEPTH {
            return Err(Self::too_deep(start));
        }
        let head = self.node_head()?;
        let mut fields: Vec<Field<'t>> = Vec::new();
        loop {
            match self.peek().tok {
                Tok::RBrace => break,
                Tok::Ident(name) if !is_body_keyword(name) => {
                    let pos = self.next().pos;
                    let value = self.field_value(depth)?;
                    self.add_field(&head, &mut fields, name, pos, value)?;
                }
                _ => self.body_statement(depth, &head, &mut fields)?,
            }
        }
        self.next();
        Ok(self.finish_node(&head, start, def, fields))
    }

    fn field_value(&mut self, depth: usize) -> Parsed<Value> {
        match self.peek().tok {
            Tok::LBracket => self.list(depth),
            Tok::Ident("DEF" | "USE") => Ok(Value::Nodes(vec![self.node_statement(depth + 1)?])),
            Tok::Ident(s) if !is_value_keyword(s) && *self.peek_at(1) == Tok::LBrace => {
                Ok(Value::Nodes(vec![self.node_statement(depth + 1)?]))
            }
            _ => self.scalar_value(),
        }
    }

    /// `[ item* ]`, all items of one kind.
    fn list(&mut self, depth: usize) -> Parsed<Value> {
        let open = self.next().pos;
        let mut value = Value::Empty;
        loop {
            let pos = self.peek().pos;
            let item = match self.peek().tok {
                Tok::RBracket => break,
                Tok::Ident(s) if !matches!(s, "TRUE" | "FALSE") => {
                    Value::Nodes(vec![self.node_statement(depth + 1)?])
                }
                _ => self.list_scalar(open)?,
            };
            value = merge(value, item, pos)?;
        }
        self.next();
        Ok(value)
    }

    fn use_statement(&mut self) -> Parsed<NodeRef> {
        let pos = self.next().pos;
        let (name, _) = self.ident("a DEF name after USE")?;
        match self.scopes.last().and_then(|s| s.defs.get(name)) {
            Some(&id) => Ok(NodeRef { id, pos }),
            None => Err(ModelError::Invalid {
                pos,
                message: format!("USE '{}' refers to no DEF before it", clip(name)),
            }),
        }
    }

    fn def_name(&mut self) -> Parsed<&'t str> {
        self.next();
        Ok(self.ident("a name after DEF")?.0)
    }

    /// `Type {`, with the PROTO that declares `Type`, if any.
    fn node_head(&mut self) -> Parsed<NodeHead<'t>> {
        let (type_name, type_pos) = self.ident("a node type")?;
        if is_value_keyword(type_name) || is_body_keyword(type_name) {
            return Err(ModelError::Syntax {
                pos: type_pos,
                message: format!("expected a node type, found '{type_name}'"),
            });
        }
        if self.peek().tok != Tok::LBrace {
            return Err(self.unexpected(&format!("'{{' after node type '{}'", clip(type_name))));
        }
        let open = self.next().pos;
        let proto = self.scopes.iter().rev().find_map(|s| s.protos.get(type_name)).copied();
        Ok(NodeHead { type_name, type_pos, open, proto })
    }

    /// Checks a field against the node's PROTO interface (or the built-in Transform and Group)
    /// and adds it.
    fn add_field(
        &self,
        head: &NodeHead<'t>,
        fields: &mut Vec<Field<'t>>,
        name: &'t str,
        pos: SourcePos,
        value: Value,
    ) -> Parsed<()> {
        let type_name = head.type_name;
        let ty = match head.proto {
            Some(p) => match self.ast.protos[p].fields.iter().find(|f| f.name == name) {
                Some(f) => Some(f.ty),
                None => {
                    return Err(ModelError::Invalid {
                        pos,
                        message: format!("PROTO {type_name} declares no field '{}'", clip(name)),
                    });
                }
            },
            None => builtin_field_type(type_name, name),
        };
        if let Some(ty) = ty {
            ty.check(&value)
                .map_err(|m| ModelError::Invalid { pos, message: format!("{name} of {type_name}: {m}") })?;
        }
        if let Some(first) = fields.iter().find(|f| f.name == name) {
            return Err(ModelError::Invalid {
                pos,
                message: format!("field '{name}' of {type_name} is given twice (first at {})", first.pos),
            });
        }
        fields.push(Field { name, pos, value });
        Ok(())
    }

    /// Anything in a node body but `field value` and `}`: ROUTE, PROTO, EXTERNPROTO, a Script's
    /// interface declaration, or an error.
    fn body_statement(
        &mut self,
        depth: usize,
        head: &NodeHead<'t>,
        fields: &mut Vec<Field<'t>>,
    ) -> Parsed<()> {
        match self.peek().tok {
            Tok::Ident("ROUTE") => self.route(),
            Tok::Ident("PROTO") => self.proto(depth + 1),
            Tok::Ident("EXTERNPROTO") => self.externproto(),
            Tok::Ident(
                "eventIn" | "eventOut" | "field" | "exposedField" | "inputOnly" | "outputOnly"
                | "initializeOnly" | "inputOutput",
            ) => {
                // A Script's own interface: `field SFFloat x 1`, `eventIn SFTime t [IS t]`.
                if let Some(field) = self.interface_decl(depth, true)?.default {
                    fields.push(field);
                }
                Ok(())
            }
            Tok::Eof => Err(self.unexpected(&format!(
                "'}}' to close {} opened at {}",
                clip(head.type_name),
                head.open
            ))),
            _ => Err(self.unexpected(&format!("a field name or '}}' in {}", clip(head.type_name)))),
        }
    }

    fn finish_node(
        &mut self,
        head: &NodeHead<'t>,
        start: SourcePos,
        def: Option<&'t str>,
        fields: Vec<Field<'t>>,
    ) -> usize {
        let kind = Kind::of(head.type_name);
        let nodes = &self.ast.nodes;
        let below = |flag: fn(&Node) -> bool| {
            fields.iter().any(|f| match &f.value {
                Value::Nodes(v) => v.iter().any(|r| flag(&nodes[r.id])),
                _ => false,
            })
        };
        let has_joint = kind == Kind::Joint || below(|n| n.has_joint);
        let has_humanoid = kind == Kind::Humanoid || below(|n| n.has_humanoid);
        let has_segment = kind == Kind::Segment || below(|n| n.has_segment);
        let has_shape = head.type_name == "Shape" || below(|n| n.has_shape);
        self.ast.nodes.push(Node {
            type_name: head.type_name,
            pos: if def.is_some() { start } else { head.type_pos },
            def,
            proto: head.proto,
            fields,
            has_joint,
            has_humanoid,
            has_segment,
            has_shape,
        });
        self.ast.nodes.len() - 1
    }

    /// A field value that is not a node or a list.
    fn scalar_value(&mut self) -> Parsed<Value> {
        let token = self.peek();
        let value = match &token.tok {
            Tok::Ident("IS") => {
                self.next();
                self.ident("a PROTO field name after IS")?;
                if self.in_body == 0 {
                    return Err(ModelError::Invalid {
                        pos: token.pos,
                        message: "IS outside a PROTO body".into(),
                    });
                }
                return Ok(Value::Is);
            }
            Tok::Ident(b @ ("TRUE" | "FALSE")) => Value::Bools(vec![*b == "TRUE"]),
            Tok::Ident("NULL") => Value::Null,
            Tok::Str(s) => Value::Strings(vec![s.clone()]),
            Tok::Num(_) => {
                let mut numbers = Vec::new();
                while let Tok::Num(n) = self.peek().tok {
                    self.next();
                    numbers.push(n);
                }
                return Ok(Value::Numbers(numbers));
            }
            _ => return Err(self.unexpected("a field value")),
        };
        self.next();
        Ok(value)
    }

    /// A list item that is not a node.
    fn list_scalar(&mut self, open: SourcePos) -> Parsed<Value> {
        let value = match &self.peek().tok {
            Tok::Num(n) => Value::Numbers(vec![*n]),
            Tok::Str(s) => Value::Strings(vec![s.clone()]),
            Tok::Ident(b @ ("TRUE" | "FALSE")) => Value::Bools(vec![*b == "TRUE"]),
            Tok::Eof => {
                return Err(self.unexpected(&format!("']' to close the list opened at {open}")));
            }
            _ => return Err(self.unexpected("a list item or ']'")),
        };
        self.next();
        Ok(value)
    }

    /// `PROTO Name [ declarations ] { body }`. The body is parsed (in its own DEF scope) and then
    /// ignored: instances are read through their fields, by type name.
    fn proto(&mut self, depth: usize) -> Parsed<()> {
        let start = self.next().pos;
        if depth >= MAX_DEPTH {
            return Err(Self::too_deep(start));
        }
        let (name, _) = self.ident("a PROTO name")?;
        self.scopes.push(Scope::default());
        let result = self.proto_rest(depth);
        self.scopes.pop();
        let fields = result?;
        self.ast.protos.push(Proto { fields });
        let id = self.ast.protos.len() - 1;
        self.scope().protos.insert(name, id);
        Ok(())
    }

    fn proto_rest(&mut self, depth: usize) -> Parsed<Vec<ProtoField<'t>>> {
        let fields = self.interface(depth, true)?;
        let open = self.expect(&Tok::LBrace, "'{' to open the PROTO body")?;
        self.in_body += 1;
        let result = (|| {
            while self.peek().tok != Tok::RBrace {
                if self.peek().tok == Tok::Eof {
                    return Err(self.unexpected(&format!("'}}' to close the PROTO body opened at {open}")));
                }
                self.statement(depth + 1)?;
            }
            self.next();
            Ok(())
        })();
        self.in_body -= 1;
        result.map(|()| fields)
    }

    /// `EXTERNPROTO Name [ declarations without values ] "url" | [ "url" … ]`.
    fn externproto(&mut self) -> Parsed<()> {
        self.next();
        let (name, _) = self.ident("an EXTERNPROTO name")?;
        let fields = self.interface(0, false)?;
        match self.field_value(0)? {
            Value::Strings(_) | Value::Empty => {}
            _ => return Err(self.unexpected("the EXTERNPROTO's URL strings")),
        }
        self.ast.protos.push(Proto { fields });
        let id = self.ast.protos.len() - 1;
        self.scope().protos.insert(name, id);
        Ok(())
    }

    fn interface(&mut self, depth: usize, with_values: bool) -> Parsed<Vec<ProtoField<'t>>> {
        let open = self.expect(&Tok::LBracket, "'[' to open the interface declarations")?;
        let mut fields = Vec::new();
        loop {
            match self.peek().tok {
                Tok::RBracket => {
                    self.next();
                    return Ok(fields);
                }
                Tok::Eof => {
                    return Err(self.unexpected(&format!("']' to close the declarations opened at {open}")));
                }
                _ => fields.push(self.interface_decl(depth, with_values)?),
            }
        }
    }

    /// `eventIn|eventOut|field|exposedField Type name [value]` (and the X3D spellings).
    fn interface_decl(&mut self, depth: usize, with_values: bool) -> Parsed<ProtoField<'t>> {
        let (keyword, _) = self.ident("a field declaration")?;
        let has_value = match keyword {
            "field" | "exposedField" | "initializeOnly" | "inputOutput" => with_values,
            "eventIn" | "eventOut" | "inputOnly" | "outputOnly" => false,
            _ => {
                self.at -= 1;
                return Err(self.unexpected("eventIn, eventOut, field or exposedField"));
            }
        };
        let (ty_name, ty_pos) = self.ident("a field type")?;
        let ty = FieldType::parse(ty_name).ok_or_else(|| ModelError::Syntax {
            pos: ty_pos,
            message: format!("unknown field type '{}'", clip(ty_name)),
        })?;
        let (name, pos) = self.ident("a field name")?;
        let mut default = None;
        if self.peek().tok == Tok::Ident("IS") && self.in_body > 0 {
            // A Script inside a PROTO body: `eventIn SFTime t IS t`.
            self.field_value(depth)?;
        } else if has_value {
            let value = self.field_value(depth)?;
            ty.check(&value)
                .map_err(|m| ModelError::Invalid { pos, message: format!("default of {name}: {m}") })?;
            default = Some(Field { name, pos, value });
        }
        Ok(ProtoField { name, ty, default })
    }

    /// `ROUTE node.field TO node.field`, skipped.
    fn route(&mut self) -> Parsed<()> {
        self.next();
        for half in 0..2 {
            self.ident("a node name")?;
            self.expect(&Tok::Period, "'.' between node and field")?;
            self.ident("a field name")?;
            if half == 0 {
                self.expect(&Tok::Ident("TO"), "TO")?;
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// The humanoid and its skeleton

struct Walk<'a, 't> {
    ast: &'a Ast<'t>,
    /// The tokens, to find a value's position inside a field.
    tokens: &'a [Token<'t>],
    joints: Vec<ModelJoint>,
    segments: Vec<ModelSegment>,
    /// The first fault in a segment's geometry (the rest of the geometry is then not read).
    geometry_error: Option<GeometryError>,
    /// Vertices and geometry nodes collected so far (bounded by `MAX_GEOMETRY_WORK`).
    work: usize,
    /// Joint node → where it was placed in the skeleton.
    placed: HashMap<usize, SourcePos>,
    /// Joint name → the joint's position.
    names: HashMap<String, SourcePos>,
}

impl<'a, 't> Walk<'a, 't> {
    /// The first humanoid in pre-order below `nodes`, with its world matrix (its own included).
    fn find_humanoid(
        &self,
        nodes: &[NodeRef],
        world: DAffine3,
        depth: usize,
    ) -> Parsed<Option<(usize, DAffine3)>> {
        for r in nodes {
            let node = &self.ast.nodes[r.id];
            if !node.has_humanoid {
                continue;
            }
            if depth >= MAX_DEPTH {
                return Err(Parser::too_deep(r.pos));
            }
            let kind = Kind::of(node.type_name);
            let world = self.frame(node, kind, world)?;
            if kind == Kind::Humanoid {
                return Ok(Some((r.id, world)));
            }
            for field in &node.fields {
                if let Value::Nodes(children) = &field.value
                    && let Some(found) = self.find_humanoid(children, world, depth + 1)?
                {
                    return Ok(Some(found));
                }
            }
        }
        Ok(None)
    }

    /// Walks one node of the skeleton; `parent` is the nearest joint above it.
    fn visit(&mut self, r: NodeRef, world: DAffine3, parent: Option<usize>, depth: usize) -> Parsed<()> {
        let ast = self.ast;
        let node = &ast.nodes[r.id];
        if !node.has_joint && !node.has_segment {
            return Ok(());
        }
        if depth >= MAX_DEPTH {
            return Err(Parser::too_deep(r.pos));
        }
        let kind = Kind::of(node.type_name);
        let Some((world, parent)) = self.enter(r, kind, world, parent)? else {
            return Ok(());
        };
        if kind == Kind::Segment
            && self.geometry_error.is_none()
            && let Err(e) = self.segment(r, world, parent, depth)
        {
            // Kept for whoever asks for the meshes; the skeleton does not need them.
            self.geometry_error = Some(e.into());
        }
        for field in &node.fields {
            // Known grouping nodes hold their joints in `children`; others anywhere.
            if (kind == Kind::Other || field.name == "children")
                && let Value::Nodes(children) = &field.value
            {
                for child in children {
                    self.visit(*child, world, parent, depth + 1)?;
                }
            }
        }
        Ok(())
    }

    /// The matrix for the children of a node of `kind` below `world`.
    fn frame(&self, node: &Node<'t>, kind: Kind, world: DAffine3) -> Parsed<DAffine3> {
        Ok(match kind {
            Kind::Humanoid | Kind::Transform | Kind::Joint | Kind::Site => {
                world * self.transform_fields(node)?.matrix()
            }
            Kind::Segment | Kind::Group | Kind::Other => world,
        })
    }

    /// The matrix and nearest joint for the children of a skeleton node (adding it if it is a
    /// joint); `None` for a nested humanoid, which is not walked.
    fn enter(
        &mut self,
        r: NodeRef,
        kind: Kind,
        world: DAffine3,
        parent: Option<usize>,
    ) -> Parsed<Option<(DAffine3, Option<usize>)>> {
        Ok(Some(match kind {
            Kind::Joint => self.joint(r, world, parent)?,
            Kind::Humanoid => return Ok(None),
            _ => (self.frame(&self.ast.nodes[r.id], kind, world)?, parent),
        }))
    }

    /// Adds a joint; returns the matrix and parent index for its children.
    fn joint(
        &mut self,
        r: NodeRef,
        world: DAffine3,
        parent: Option<usize>,
    ) -> Parsed<(DAffine3, Option<usize>)> {
        let ast = self.ast;
        let node = &ast.nodes[r.id];
        let named = match self.ast.field(node, "name") {
            Some(Field { value: Value::Strings(v), .. }) if v.len() == 1 => Some(v[0].as_str()),
            Some(field) => {
                return Err(ModelError::Invalid {
                    pos: field.pos,
                    message: format!(
                        "name of {}: expected a string, found {}",
                        node.type_name,
                        field.value.describe()
                    ),
                });
            }
            None => None,
        };
        let name = match (named, node.def) {
            (Some(name), _) if !name.is_empty() => name.to_string(),
            (_, Some(def)) => def.strip_prefix("hanim_").unwrap_or(def).to_string(),
            _ => {
                return Err(ModelError::Invalid {
                    pos: node.pos,
                    message: format!("{} has neither a name nor a DEF", node.type_name),
                });
            }
        };
        if let Some(first) = self.placed.get(&r.id) {
            return Err(ModelError::Invalid {
                pos: r.pos,
                message: format!(
                    "joint '{name}' (DEF at {}) is placed twice in the skeleton, first at {first}",
                    node.pos
                ),
            });
        }
        self.placed.insert(r.id, r.pos);
        if let Some(other) = self.names.get(&name) {
            return Err(ModelError::Invalid {
                pos: node.pos,
                message: format!("two joints are named '{name}', the other at {other}"),
            });
        }
        self.names.insert(name.clone(), node.pos);

        let fields = self.transform_fields(node)?;
        let center = world.transform_point3(fields.joint_center());
        if !center.is_finite() {
            return Err(ModelError::Invalid {
                pos: node.pos,
                message: format!("the centre of joint '{name}' is not finite: {center}"),
            });
        }
        self.joints.push(ModelJoint { name, parent, center, pos: node.pos });
        Ok((world * fields.matrix(), Some(self.joints.len() - 1)))
    }

    /// Collects the triangle geometry of a segment attached to joint `parent` (a segment above
    /// every joint belongs to none and is skipped).
    fn segment(&mut self, r: NodeRef, world: DAffine3, parent: Option<usize>, depth: usize) -> Parsed<()> {
        let Some(joint) = parent else {
            return Ok(());
        };
        let ast = self.ast;
        let node = &ast.nodes[r.id];
        let name = match (ast.string_field(node, "name"), node.def) {
            (Some(name), _) if !name.is_empty() => name.to_string(),
            (_, Some(def)) => def.strip_prefix("hanim_").unwrap_or(def).to_string(),
            _ => String::new(),
        };
        let mut out = Collected::default();
        if let Some(Field { value: Value::Nodes(children), .. }) = ast.field(node, "children") {
            for child in children {
                self.geometry_node(*child, world, &name, &mut out, depth + 1)?;
            }
        }
        if !out.triangles.is_empty() {
            self.segments.push(ModelSegment {
                name,
                joint,
                joint_name: self.joints[joint].name.clone(),
                vertices: out.vertices,
                triangles: out.triangles,
                pos: node.pos,
            });
        }
        Ok(())
    }

    /// One node inside a segment: a shape, a group of shapes, or something else (skipped).
    fn geometry_node(
        &mut self,
        r: NodeRef,
        world: DAffine3,
        segment: &str,
        out: &mut Collected,
        depth: usize,
    ) -> Parsed<()> {
        let ast = self.ast;
        let node = &ast.nodes[r.id];
        if !node.has_shape {
            return Ok(());
        }
        if depth >= MAX_DEPTH {
            return Err(Parser::too_deep(r.pos));
        }
        let nodes = |name: &str| match ast.field(node, name) {
            Some(Field { value: Value::Nodes(v), .. }) => v.as_slice(),
            _ => &[],
        };
        let (world, children): (DAffine3, &[NodeRef]) = match node.type_name {
            "Shape" => return self.shape(node, world, segment, out),
            "Transform" => (world * self.transform_fields(node)?.matrix(), nodes("children")),
            "Group" | "StaticGroup" | "Anchor" | "Billboard" | "Collision" => (world, nodes("children")),
            "Switch" => {
                let choice = match self.integers(node, "whichChoice")? {
                    Some((v, _)) => v.first().copied().unwrap_or(-1),
                    None => -1,
                };
                let choices =
                    if ast.field(node, "choice").is_some() { nodes("choice") } else { nodes("children") };
                let chosen = usize::try_from(choice).ok().and_then(|k| choices.get(k..=k)).unwrap_or(&[]);
                (world, chosen)
            }
            "LOD" => {
                let levels =
                    if ast.field(node, "level").is_some() { nodes("level") } else { nodes("children") };
                (world, levels.get(..1).unwrap_or(&[]))
            }
            _ => return Ok(()),
        };
        for child in children {
            self.geometry_node(*child, world, segment, out, depth + 1)?;
        }
        Ok(())
    }

    /// A shape's triangle geometry, if it has some of a kind that is read.
    fn shape(&mut self, shape: &Node<'t>, world: DAffine3, segment: &str, out: &mut Collected) -> Parsed<()> {
        let ast = self.ast;
        let Some(Field { value: Value::Nodes(geometry), .. }) = ast.field(shape, "geometry") else {
            return Ok(());
        };
        for g in geometry {
            let node = &ast.nodes[g.id];
            if let Some(kind) = GeometryKind::of(node.type_name) {
                self.geometry(node, kind, world, segment, out)?;
            }
        }
        Ok(())
    }

    /// One geometry node: its coordinates through `world` and its triangles, into `out`.
    fn geometry(
        &mut self,
        node: &Node<'t>,
        kind: GeometryKind,
        world: DAffine3,
        segment: &str,
        out: &mut Collected,
    ) -> Parsed<()> {
        let ast = self.ast;
        let type_name = node.type_name;
        let coord = match ast.field(node, "coord") {
            Some(Field { value: Value::Nodes(v), .. }) => v.first().map(|c| &ast.nodes[c.id]),
            _ => None,
        };
        let Some(coord) = coord.filter(|c| matches!(c.type_name, "Coordinate" | "CoordinateDouble")) else {
            return Ok(()); // no coordinates, nothing drawn
        };
        let points = self.points(coord)?;
        self.work = self.work.saturating_add(NODE_WORK + points.len());
        if self.work > MAX_GEOMETRY_WORK {
            return Err(ModelError::Invalid { pos: node.pos, message: too_much_geometry() });
        }
        let list = |field: Option<&str>| match field {
            Some(name) => self.integers(node, name),
            None => Ok(None),
        };
        let (index, index_field) =
            list(kind.index_field())?.map_or((Vec::new(), None), |(v, f)| (v, Some(f)));
        let (counts, counts_field) =
            list(kind.count_field())?.map_or((Vec::new(), None), |(v, f)| (v, Some(f)));
        let ccw = match ast.field(node, "ccw") {
            None => true,
            Some(Field { value: Value::Bools(v), .. }) if v.len() == 1 => v[0],
            Some(field) => {
                return Err(ModelError::Invalid {
                    pos: field.pos,
                    message: format!(
                        "ccw of {type_name}: expected TRUE or FALSE, found {}",
                        field.value.describe()
                    ),
                });
            }
        };
        let tris = triangles(kind, &index, &counts, points.len()).map_err(|e| {
            let (field, at) = e.at();
            let holder = match field {
                "point" => ast.field(coord, "point"),
                "fanCount" | "stripCount" => counts_field,
                _ => index_field,
            };
            ModelError::Invalid {
                pos: holder.map_or(node.pos, |f| self.number_pos(f, at)),
                message: format!("segment '{segment}', {type_name}: {}", e.message()),
            }
        })?;
        out.add(world, &points, &tris, ccw).map_err(|m| ModelError::Invalid {
            pos: node.pos,
            message: format!("segment '{segment}', {type_name}: {m}"),
        })
    }

    /// A `Coordinate`'s `point` list.
    fn points(&self, coord: &Node<'t>) -> Parsed<Vec<DVec3>> {
        let Some(field) = self.ast.field(coord, "point") else {
            return Ok(Vec::new());
        };
        let err = |message: String| ModelError::Invalid {
            pos: field.pos,
            message: format!("point of {}: {message}", coord.type_name),
        };
        match &field.value {
            Value::Empty => Ok(Vec::new()),
            Value::Numbers(v) => {
                if let Some(k) = v.iter().position(|n| n.kind == NumKind::Hex) {
                    return Err(ModelError::Invalid {
                        pos: self.number_pos(field, Some(k)),
                        message: format!(
                            "point of {}: hex integer {} where a float is expected",
                            coord.type_name, v[k].value
                        ),
                    });
                }
                if v.len() % 3 != 0 {
                    return Err(err(format!("{} numbers, not a multiple of 3", v.len())));
                }
                Ok(v.chunks_exact(3).map(|p| DVec3::new(p[0].value, p[1].value, p[2].value)).collect())
            }
            other => Err(err(format!("expected a list of 3 numbers, found {}", other.describe()))),
        }
    }

    /// An MFInt32 field with the field itself (for positions); `None` when absent.
    fn integers<'s>(&'s self, node: &'s Node<'t>, name: &str) -> Parsed<Option<(Vec<i64>, &'s Field<'t>)>> {
        let Some(field) = self.ast.field(node, name) else {
            return Ok(None);
        };
        let err = |pos, message: String| ModelError::Invalid {
            pos,
            message: format!("{name} of {}: {message}", node.type_name),
        };
        match &field.value {
            Value::Empty => Ok(Some((Vec::new(), field))),
            Value::Numbers(v) => {
                let mut out = Vec::with_capacity(v.len());
                for (k, n) in v.iter().enumerate() {
                    if n.kind == NumKind::Float
                        || !(f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&n.value)
                    {
                        return Err(err(
                            self.number_pos(field, Some(k)),
                            format!("{} is not a 32-bit integer", n.value),
                        ));
                    }
                    out.push(n.value as i64);
                }
                Ok(Some((out, field)))
            }
            other => Err(err(field.pos, format!("expected a list of integers, found {}", other.describe()))),
        }
    }

    /// Where number `k` of a field's value is in the file (the field name when `k` is `None`).
    fn number_pos(&self, field: &Field<'t>, k: Option<usize>) -> SourcePos {
        let Some(k) = k else {
            return field.pos;
        };
        let key = |p: SourcePos| (p.line, p.column);
        let start = self.tokens.partition_point(|t| key(t.pos) < key(field.pos));
        self.tokens[start..]
            .iter()
            .filter(|t| matches!(t.tok, Tok::Num(_)))
            .nth(k)
            .map_or(field.pos, |t| t.pos)
    }

    fn transform_fields(&self, node: &Node<'t>) -> Parsed<TransformFields> {
        let mut t = TransformFields::IDENTITY;
        if let Some(v) = self.numbers::<3>(node, "translation")? {
            t.translation = DVec3::from(v);
        }
        if let Some(v) = self.rotation(node, "rotation")? {
            t.rotation = v;
        }
        if let Some(v) = self.numbers::<3>(node, "scale")? {
            t.scale = DVec3::from(v);
        }
        if let Some(v) = self.rotation(node, "scaleOrientation")? {
            t.scale_orientation = v;
        }
        if let Some(v) = self.numbers::<3>(node, "center")? {
            t.center = DVec3::from(v);
        }
        Ok(t)
    }

    fn rotation(&self, node: &Node<'t>, name: &str) -> Parsed<Option<DQuat>> {
        let Some(v) = self.numbers::<4>(node, name)? else {
            return Ok(None);
        };
        match rotation_from_axis_angle(v) {
            Some(q) => Ok(Some(q)),
            None => Err(ModelError::Invalid {
                pos: self.ast.field(node, name).map_or(node.pos, |f| f.pos),
                message: format!(
                    "{name} of {}: the rotation axis is zero but the angle is {}",
                    node.type_name, v[3]
                ),
            }),
        }
    }

    /// The node's field (or PROTO default) `name` as exactly `N` floats.
    fn numbers<const N: usize>(&self, node: &Node<'t>, name: &str) -> Parsed<Option<[f64; N]>> {
        let Some(field) = self.ast.field(node, name) else {
            return Ok(None);
        };
        let ty = FieldType { multiple: false, base: Base::Floats(N) };
        let err = |message: String| ModelError::Invalid {
            pos: field.pos,
            message: format!("{name} of {}: {message}", node.type_name),
        };
        match &field.value {
            Value::Numbers(v) if v.len() == N && v.iter().all(|n| n.kind != NumKind::Hex) => {
                let mut out = [0.0; N];
                for (o, n) in out.iter_mut().zip(v) {
                    *o = n.value;
                }
                Ok(Some(out))
            }
            Value::Is => Err(err("IS outside a PROTO body".into())),
            other => Err(err(ty.check(other).err().unwrap_or_else(|| ty.expected()))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::transform::test_support::{
        Expected, assert_joints, every_prefix, geometry_fault, lines_with, mutations,
    };
    use super::*;

    const DIAMOND_MAN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/hanim/DiamondManLOA-0.wrl");

    fn read(path: &str) -> String {
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    fn at(line: u32, column: u32) -> SourcePos {
        SourcePos { line, column }
    }

    /// The error's variant name, position and message.
    /// A fault in segment geometry: the skeleton loads, without meshes, the fault kept.
    fn fault(text: &str) -> (&'static str, SourcePos, String) {
        geometry_fault(parse_vrml(text))
    }

    fn error(text: &str) -> (&'static str, SourcePos, String) {
        match parse_vrml(text) {
            Ok(m) => panic!("expected an error, got {} joints", m.joints.len()),
            Err(ModelError::Syntax { pos, message }) => ("Syntax", pos, message),
            Err(ModelError::Invalid { pos, message }) => ("Invalid", pos, message),
            Err(ModelError::NoHumanoid { pos, message }) => ("NoHumanoid", pos, message),
            Err(e @ ModelError::File(_)) => panic!("unexpected {e}"),
        }
    }

    /// PROTO-less H-Anim nodes around a skeleton `body` that starts on line 3.
    fn doc(body: &str) -> String {
        format!("#VRML V2.0 utf8\nHAnimHumanoid {{ name \"h\" skeleton [\n{body}\n] }}\n")
    }

    /// Computed independently of this crate by `tests/data/models/independent_centres.py` (a
    /// regex tokenizer with brace matching + 4×4 matrices from Rodrigues' formula). No joint has
    /// a translation or a non-identity rotation (r_ankle's `rotation 0 0 1 0` is the identity),
    /// and the rotated `*_adjust` Transforms in the segments hold no joints, so these are the
    /// files' `center` values; the order and parents check the whole tree.
    const DIAMOND_MAN_JOINTS: &[Expected] = &[
        ("HumanoidRoot", None, [0.0, 0.824, 0.0277]),
        ("sacroiliac", Some("HumanoidRoot"), [0.0, 0.9149, 0.0016]),
        ("l_hip", Some("sacroiliac"), [0.0961, 0.9124, -0.0001]),
        ("l_knee", Some("l_hip"), [0.104, 0.4867, 0.0308]),
        ("l_ankle", Some("l_knee"), [0.1101, 0.0656, -0.0736]),
        ("r_hip", Some("sacroiliac"), [-0.095, 0.9171, 0.0029]),
        ("r_knee", Some("r_hip"), [-0.0867, 0.4913, 0.0318]),
        ("r_ankle", Some("r_knee"), [-0.0801, 0.0712, -0.0766]),
        ("vl1", Some("HumanoidRoot"), [-0.00405, 1.07, -0.0275]),
        ("l_shoulder", Some("vl1"), [0.2029, 1.4376, -0.0387]),
        ("l_elbow", Some("l_shoulder"), [0.2014, 1.1357, -0.0682]),
        ("l_wrist", Some("l_elbow"), [0.1984, 0.8663, -0.0583]),
        ("r_shoulder", Some("vl1"), [-0.1907, 1.4407, -0.0325]),
        ("r_elbow", Some("r_shoulder"), [-0.1949, 1.1388, -0.062]),
        ("r_wrist", Some("r_elbow"), [-0.1959, 0.8694, -0.0521]),
        ("vc4", Some("vl1"), [0.0, 1.43, -0.0458]),
        ("skullbase", Some("vc4"), [0.0044, 1.6209, 0.0236]),
    ];

    #[test]
    fn diamond_man_loads() {
        let model = parse_vrml(&read(DIAMOND_MAN)).unwrap();
        assert_eq!(model.name, "humanoid");
        assert_eq!(model.format, ModelFormat::Vrml97);
        assert_eq!(model.joints.len(), 17);
        assert_joints(&model, DIAMOND_MAN_JOINTS);
        let parent = |name: &str| {
            let j = model.joints.iter().find(|j| j.name == name).unwrap();
            model.joints[j.parent.unwrap()].name.as_str()
        };
        assert_eq!(parent("l_shoulder"), "vl1");
        assert_eq!(parent("skullbase"), "vc4");
        assert_eq!(parent("vl1"), "HumanoidRoot");
        // Positions are the DEF keywords; tabs count as one column.
        assert_eq!(model.joints[0].pos, at(203, 5));
        assert_eq!(model.joints[9].pos, at(296, 6));
        assert_eq!(model.joints[16].pos, at(438, 3));
    }

    #[test]
    fn tokens() {
        let text = "a.b -1.5e3 0x1F \"q\\\"\\\\\\n\" , # c\n[ { } ] +.5 7";
        let toks: Vec<_> = tokenize(text).unwrap().into_iter().map(|t| (t.tok, t.pos)).collect();
        let num = |value, kind| Tok::Num(Num { value, kind });
        assert_eq!(
            toks,
            [
                (Tok::Ident("a"), at(1, 1)),
                (Tok::Period, at(1, 2)),
                (Tok::Ident("b"), at(1, 3)),
                (num(-1500.0, NumKind::Float), at(1, 5)),
                (num(31.0, NumKind::Hex), at(1, 12)),
                (Tok::Str("q\"\\\\n".into()), at(1, 17)),
                (Tok::LBracket, at(2, 1)),
                (Tok::LBrace, at(2, 3)),
                (Tok::RBrace, at(2, 5)),
                (Tok::RBracket, at(2, 7)),
                (num(0.5, NumKind::Float), at(2, 9)),
                (num(7.0, NumKind::Int), at(2, 13)),
                (Tok::Eof, at(2, 14)),
            ]
        );
    }

    #[test]
    fn proto_defaults_transforms_and_h_anim_1_1_fields() {
        // H-Anim 1.1 style: a `Humanoid` PROTO with `humanoidBody`, a `Joint` PROTO whose default
        // translation is (0 0 1). Humanoid: rotation ½ turn about Y, so (x y z) ↦ (−x y −z).
        // root: default translation (0 0 1) + centre (0 1 0) → (0 1 −1) in the world.
        // Between root and child a Transform (1 0 0) rotated a quarter about +Z, then a
        // `Segment`. child: translation 0 0 0 given, centre (1 0 0) → Transform: (1 0 0) +
        // Rz(90°)(1 0 0) = (1 1 0) → root (translation (0 0 1), no rotation): (1 1 1) →
        // humanoid: (−1 1 −1).
        let text = "#VRML V2.0 utf8\n\
            PROTO Humanoid [ exposedField SFString name \"\" exposedField SFRotation rotation 0 0 1 0\n\
              exposedField MFNode humanoidBody [] ] { Group { children IS humanoidBody } }\n\
            PROTO Joint [ exposedField SFString name \"\" exposedField SFVec3f translation 0 0 1\n\
              exposedField SFVec3f center 0 0 0 exposedField MFNode children [] ] { Group { } }\n\
            EXTERNPROTO Segment [ exposedField MFNode children field SFString name ] \"seg.wrl#Segment\"\n\
            DEF H Humanoid { name \"old\" rotation 0 1 0 3.141592653589793 humanoidBody [\n\
              DEF hanim_root Joint { center 0 1 0 children [\n\
                Transform { translation 1 0 0 rotation 0 0 1 1.5707963267948966 children [\n\
                  Segment { children [ Joint { name \"child\" translation 0 0 0 center 1 0 0 } ] }\n\
                ] }\n\
              ] }\n\
            ] }\n\
            ROUTE H.name TO H.name\n";
        let model = parse_vrml(text).unwrap();
        assert_eq!(model.name, "old");
        assert_joints(
            &model,
            &[("root", None, [0.0, 1.0, -1.0]), ("child", Some("root"), [-1.0, 1.0, -1.0])],
        );
    }

    #[test]
    fn scale_with_centre_on_a_site_and_a_parent_joint() {
        // Parent: centre (1 0 0), scale 2 about it. A Site below it (translation (0 1 0)) holds
        // the child at centre (2 0 0): site (2 1 0) → parent: (1 0 0) + 2·(1 1 0) = (3 2 0).
        let text = doc("HAnimJoint { name \"p\" center 1 0 0 scale 2 2 2 children [\n\
             HAnimSite { translation 0 1 0 children HAnimJoint { name \"c\" center 2 0 0 } } ] }");
        let model = parse_vrml(&text).unwrap();
        assert_joints(&model, &[("p", None, [1.0, 0.0, 0.0]), ("c", Some("p"), [3.0, 2.0, 0.0])]);
    }

    #[test]
    fn script_interfaces_and_comments_are_skipped() {
        let text = doc("DEF S Script { eventIn SFTime t field SFFloat k 1 url \"x.js\" } # note\n\
             HAnimJoint { name \"r\" }, Group { children [ USE S ] }");
        let model = parse_vrml(&text).unwrap();
        assert_eq!(model.joints.len(), 1);
    }

    #[test]
    fn byte_order_mark_is_skipped() {
        let model =
            parse_vrml("\u{feff}#VRML V2.0 utf8\nHAnimHumanoid { skeleton HAnimJoint { name \"r\" } }")
                .unwrap();
        assert_eq!(model.joints[0].pos, at(2, 26));
    }

    #[test]
    fn unbalanced_braces() {
        assert_eq!(
            error("#VRML V2.0 utf8\nGroup { children [\n  Transform { }\n]\n"),
            (
                "Syntax",
                at(5, 1),
                "expected '}' to close Group opened at 2:7, found the end of the file".into()
            )
        );
        assert_eq!(
            error("#VRML V2.0 utf8\nGroup { }\n  }\n"),
            ("Syntax", at(3, 3), "expected a node, found '}'".into())
        );
        assert_eq!(
            error("Group { children [ Group { } }"),
            ("Syntax", at(1, 30), "expected a list item or ']', found '}'".into())
        );
    }

    #[test]
    fn unterminated_string() {
        assert_eq!(
            error("#VRML V2.0 utf8\nWorldInfo {\n  title \"DiamondMan }\n"),
            ("Syntax", at(3, 9), "unterminated string".into())
        );
    }

    #[test]
    fn unknown_proto_less_node_with_a_bad_field() {
        // Unknown node types are read generically, but a field still needs a value…
        assert_eq!(
            error("Widget {\n  size 1 2 3\n  color\n}"),
            ("Syntax", at(4, 1), "expected a field value, found '}'".into())
        );
        // …its values must be well-formed numbers…
        assert_eq!(error("Widget { size 1 2 3x }"), ("Syntax", at(1, 19), "'3x' is not a number".into()));
        // …and a number is not a field name.
        assert_eq!(
            error("Widget { 5 }"),
            ("Syntax", at(1, 10), "expected a field name or '}' in Widget, found a number".into())
        );
    }

    #[test]
    fn non_number_in_center() {
        // `abc` ends the number run, so `center` has one number; the PROTO-less joint reports it
        // when its centre is read.
        assert_eq!(
            error(&doc("HAnimJoint { name \"r\"\n  center 0 abc 0 }")),
            ("Invalid", at(4, 3), "center of HAnimJoint: expected 3 numbers, found 1 number".into())
        );
        assert_eq!(
            error(&doc("HAnimJoint { name \"r\" center 0 0x10 0 }")),
            ("Invalid", at(3, 23), "center of HAnimJoint: hex integer 16 where a float is expected".into())
        );
    }

    #[test]
    fn two_element_center_against_a_proto_interface() {
        // With a PROTO the type is known while parsing.
        let text = "PROTO HAnimJoint [ exposedField SFVec3f center 0 0 0 ] { Group {} }\n\
                    HAnimHumanoid { skeleton HAnimJoint {\n   center 0 1 } }";
        assert_eq!(
            error(text),
            ("Invalid", at(3, 4), "center of HAnimJoint: expected 3 numbers, found 2 numbers".into())
        );
        let text = "PROTO HAnimJoint [ exposedField SFVec3f center 0 0 0 ] { Group {} }\n\
                    HAnimJoint { centre 0 1 0 }";
        assert_eq!(error(text), ("Invalid", at(2, 14), "PROTO HAnimJoint declares no field 'centre'".into()));
    }

    #[test]
    fn use_of_undefined_def() {
        assert_eq!(
            error(&doc("DEF hanim_r HAnimJoint { name \"r\" }\n] joints [ USE hanim_r\n  USE hanim_x")),
            ("Invalid", at(5, 3), "USE 'hanim_x' refers to no DEF before it".into())
        );
        // A PROTO body has its own DEF names.
        let (kind, pos, _) = error("DEF a Group {}\nPROTO P [] { Group { children USE a } }");
        assert_eq!((kind, pos), ("Invalid", at(2, 31)));
    }

    #[test]
    fn duplicate_joint_name_and_double_placement() {
        assert_eq!(
            error(&doc(
                "HAnimJoint { name \"r\" children [\n  HAnimJoint { name \"a\" }\n  HAnimJoint { name \"a\" } ] }"
            )),
            ("Invalid", at(5, 3), "two joints are named 'a', the other at 4:3".into())
        );
        assert_eq!(
            error(&doc(
                "HAnimJoint { name \"r\" children [\n  DEF A HAnimJoint { name \"a\" }\n  Group { children USE A } ] }"
            )),
            (
                "Invalid",
                at(5, 20),
                "joint 'a' (DEF at 4:3) is placed twice in the skeleton, first at 4:3".into()
            )
        );
    }

    #[test]
    fn odd_values() {
        let (kind, pos, message) = error(&doc("HAnimJoint { name \"r\" children [ 1 \"s\" ] }"));
        assert_eq!((kind, pos), ("Syntax", at(3, 36)), "{message}");
        assert_eq!(
            error("Group { children IS kids }"),
            ("Invalid", at(1, 18), "IS outside a PROTO body".into())
        );
        assert_eq!(error("#VRML V1.0 ascii\n").0, "Syntax");
        assert_eq!(
            error("PROTO P [ field SFWhat x 1 ] { Group {} }"),
            ("Syntax", at(1, 17), "unknown field type 'SFWhat'".into())
        );
        let (kind, pos, _) = error(&doc("HAnimJoint { name \"r\" rotation 0 0 0 2 }"));
        assert_eq!((kind, pos), ("Invalid", at(3, 23)));
        assert_eq!(
            error(&doc("DEF hanim_r HAnimJoint { name 5 }")),
            ("Invalid", at(3, 26), "name of HAnimJoint: expected a string, found 1 number".into())
        );
    }

    #[test]
    fn no_humanoid_or_no_joints() {
        let (kind, pos, _) = error("#VRML V2.0 utf8\nGroup { }\n");
        assert_eq!((kind, pos), ("NoHumanoid", at(1, 1)));
        let (kind, pos, _) = error("#VRML V2.0 utf8\nTransform { children HAnimHumanoid { } }\n");
        assert_eq!((kind, pos), ("NoHumanoid", at(2, 22)));
    }

    #[test]
    fn deep_nesting_is_reported_not_overflowed() {
        let text = format!("{}{}", "Group { children [ ".repeat(300), "] } ".repeat(300));
        let (kind, pos, message) = error(&text);
        assert_eq!((kind, message.as_str()), ("Invalid", "nesting deeper than 256 nodes"));
        assert_eq!(pos, at(1, 1 + 256 * 19));
        // A chain of USEs is deep without deep text; the skeleton walk bounds it too.
        let mut text = String::from("DEF g0 Group { children HAnimJoint { name \"j\" } }\n");
        for i in 1..300 {
            text.push_str(&format!("DEF g{i} Group {{ children USE g{} }}\n", i - 1));
        }
        text.push_str("HAnimHumanoid { skeleton USE g299 }");
        let (kind, _, message) = error(&text);
        assert_eq!((kind, message.as_str()), ("Invalid", "nesting deeper than 256 nodes"));
    }

    #[test]
    fn exponential_use_fan_out_stays_cheap() {
        let mut body = String::from("DEF g0 Group { }\n");
        for i in 1..=60 {
            body.push_str(&format!("DEF g{i} Group {{ children [ USE g{0} USE g{0} ] }}\n", i - 1));
        }
        let text = doc(&format!("HAnimJoint {{ name \"r\" children [ {body} ] }}"));
        assert_eq!(parse_vrml(&text).unwrap().joints.len(), 1);
    }

    #[test]
    fn no_panic_on_any_prefix() {
        every_prefix(&read(DIAMOND_MAN), parse_vrml);
    }

    #[test]
    fn no_panic_on_random_mutations() {
        let text = read(DIAMOND_MAN);
        let hot = lines_with(&text, "HAnim");
        let loaded = mutations(&text, &hot, 0x2545_F491_4F6C_DD1D, 3000, parse_vrml);
        eprintln!("{loaded} of 3000 mutants loaded");
        assert!(loaded > 300, "only {loaded} of 3000 mutants loaded");
    }

    #[test]
    fn diamond_man_has_one_diamond_on_the_pelvis() {
        let text = read(DIAMOND_MAN);
        let model = parse_vrml(&text).unwrap();
        // 17 segments, one with a Shape: the pelvis's diamond (DEF keyword at 211:6, after tabs).
        assert_eq!(model.segments.len(), 1);
        let s = &model.segments[0];
        assert_eq!((s.name.as_str(), s.joint_name.as_str(), s.pos), ("pelvis", "sacroiliac", at(211, 6)));
        assert_eq!(model.joints[s.joint].name, "sacroiliac");
        // The sacroiliac has only a centre, so the diamond stays where its points are: around
        // the humanoid's origin, 1 cm each way.
        let points = [
            [0.0, 0.01, 0.0],
            [-0.01, 0.0, 0.0],
            [0.0, 0.0, 0.01],
            [0.01, 0.0, 0.0],
            [0.0, 0.0, -0.01],
            [0.0, -0.01, 0.0],
        ];
        assert_eq!(s.vertices, points.map(DVec3::from));
        // Eight triangles: the `-1`s of its coordIndex, counted in the text.
        let index = &text[text.find("coordIndex [").unwrap()..];
        let index = &index[..index.find(']').unwrap()];
        assert_eq!(index.matches("-1").count(), 8);
        assert_eq!(s.triangles.len(), 8);
        assert_eq!(s.triangles[..2], [[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn segment_geometry_through_nested_transforms_and_use() {
        // The X3D loader's test of the same name, in VRML: humanoid scale 2, root turned a
        // quarter about +Y about (0 1 0); the same expected points, worked out there.
        let text = "#VRML V2.0 utf8\n\
            HAnimHumanoid { name \"h\" scale 2 2 2 skeleton [\n\
            HAnimJoint { name \"r\" center 0 1 0 rotation 0 1 0 1.5707963267948966 children [\n\
              HAnimSegment { name \"s\" children [\n\
                Transform { translation 1 0 0 rotation 0 0 1 1.5707963267948966 children Group { children [\n\
                  DEF quad Shape { appearance Appearance { } geometry IndexedFaceSet { coordIndex [ 0 1 2 3 -1 0 2 4 ]\n\
                    coord DEF pts Coordinate { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0, 0 0 1 ] } } }\n\
                ] } }\n\
                Transform { translation 0 0 5 children USE quad }\n\
                Shape { geometry IndexedTriangleSet { index [ 0 1 2 ] ccw FALSE coord USE pts } }\n\
                Transform { rotation 0 0 0 1 }\n\
                Shape { geometry Box { } }\n\
              ] }\n\
              HAnimJoint { name \"c\" center 0 2 0 children DEF hanim_c_seg HAnimSegment { children\n\
                Shape { geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } } } } }\n\
            ] }\n\
            ] }\n";
        let model = parse_vrml(text).unwrap();
        assert_eq!(model.segments.len(), 2);
        let s = &model.segments[0];
        assert_eq!((s.name.as_str(), s.joint, s.joint_name.as_str(), s.pos), ("s", 0, "r", at(4, 1)));
        assert_eq!(s.vertices.len(), 15);
        let near = |a: DVec3, b: [f64; 3]| (a - DVec3::from(b)).length() < 1e-12;
        assert!(near(s.vertices[0], [0.0, 0.0, -2.0]), "{}", s.vertices[0]);
        assert!(near(s.vertices[1], [0.0, 2.0, -2.0]), "{}", s.vertices[1]);
        assert!(near(s.vertices[5], [10.0, 0.0, 0.0]), "{}", s.vertices[5]);
        assert!(near(s.vertices[10], [0.0, 0.0, 0.0]), "{}", s.vertices[10]);
        assert_eq!(
            s.triangles,
            [[0, 1, 2], [0, 2, 3], [0, 2, 4], [5, 6, 7], [5, 7, 8], [5, 7, 9], [10, 12, 11]]
        );
        let c = &model.segments[1];
        assert_eq!(
            (c.name.as_str(), c.joint_name.as_str(), c.triangles.as_slice()),
            ("c_seg", "c", &[[0, 1, 2]][..])
        );
        assert!(near(c.vertices[1], [0.0, 0.0, -2.0]), "{}", c.vertices[1]);
    }

    #[test]
    fn malformed_segment_geometry_is_reported_where_it_is() {
        let shape = |geometry: &str| {
            doc(&format!(
                "HAnimJoint {{ name \"r\" children HAnimSegment {{ name \"s\" children Shape {{\n{geometry} }} }} }}"
            ))
        };
        // An index past the three points: at the `7` (line 4), naming the segment.
        assert_eq!(
            fault(&shape(
                "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] }\n  coordIndex [ 0 1 2 -1,\n 0 7 1 ] }"
            )),
            (
                "Invalid",
                at(6, 4),
                "segment 's', IndexedFaceSet: coordIndex[5] = 7 is out of range: there are 3 points".into()
            )
        );
        assert_eq!(
            fault(&shape(
                "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } coordIndex [ 0 1 2.5 ] }"
            )),
            ("Invalid", at(4, 93), "coordIndex of IndexedFaceSet: 2.5 is not a 32-bit integer".into())
        );
        assert_eq!(
            fault(&shape(
                "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 ] } coordIndex [ 0 1 2 ] }"
            )),
            ("Invalid", at(4, 46), "point of Coordinate: 8 numbers, not a multiple of 3".into())
        );
        let (kind, pos, message) = fault(&shape(
            "geometry IndexedTriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } index [ 0 1 2 1 ] }",
        ));
        assert_eq!((kind, pos), ("Invalid", at(4, 80)), "{message}");
        assert!(message.contains("index has 4 values, not a multiple of 3"), "{message}");
        assert_eq!(
            fault(&shape("geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } ccw 1 }")),
            ("Invalid", at(4, 73), "ccw of TriangleSet: expected TRUE or FALSE, found 1 number".into())
        );
    }

    #[test]
    fn exponential_use_fan_out_of_shapes_is_bounded() {
        let mut body = String::from(
            "DEF g0 Group { children Shape { geometry TriangleSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } } } }\n",
        );
        for i in 1..=40 {
            body.push_str(&format!("DEF g{i} Group {{ children [ USE g{0} USE g{0} ] }}\n", i - 1));
        }
        let text =
            doc(&format!("HAnimJoint {{ name \"r\" children HAnimSegment {{ children [ {body} ] }} }}"));
        let (kind, _, message) = fault(&text);
        assert_eq!(kind, "Invalid");
        assert!(message.starts_with("segment geometry exceeds"), "{message}");
    }
}
