//! The recursive-descent parser of the VRML97 node syntax (ISO/IEC 14772-1 Annex A): node
//! statements with DEF/USE, field values and lists, checked against PROTO interfaces and the
//! built-in Transform and Group; ROUTEs are skipped. DEF and PROTO names are scoped per file
//! and per PROTO body. The PROTO statements themselves are in `proto.rs`.

use std::collections::HashMap;

use super::MAX_DEPTH;
use super::ast::{Ast, Field, Kind, Node, NodeRef, Value};
use super::lexer::{Tok, Token, clip, describe};
use super::proto::builtin_field_type;
use crate::skeleton::model::{ModelError, SourcePos};

/// DEF names and PROTO names visible at one level: the file, or one PROTO's body.
#[derive(Default)]
pub(super) struct Scope<'t> {
    pub(super) defs: HashMap<&'t str, usize>,
    pub(super) protos: HashMap<&'t str, usize>,
}

pub(super) struct Parser<'a, 't> {
    tokens: &'a [Token<'t>],
    pub(super) at: usize,
    pub(super) ast: Ast<'t>,
    pub(super) scopes: Vec<Scope<'t>>,
    /// How many PROTO bodies enclose the current token (IS is allowed only inside one).
    pub(super) in_body: usize,
}

pub(super) type Parsed<T> = Result<T, ModelError>;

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
    pub(super) fn new(tokens: &'a [Token<'t>]) -> Self {
        Self { tokens, at: 0, ast: Ast::default(), scopes: vec![Scope::default()], in_body: 0 }
    }

    pub(super) fn peek(&self) -> &'a Token<'t> {
        &self.tokens[self.at.min(self.tokens.len() - 1)]
    }

    fn peek_at(&self, ahead: usize) -> &'a Tok<'t> {
        &self.tokens[(self.at + ahead).min(self.tokens.len() - 1)].tok
    }

    pub(super) fn next(&mut self) -> &'a Token<'t> {
        let t = self.peek();
        if self.at < self.tokens.len() - 1 {
            self.at += 1;
        }
        t
    }

    pub(super) fn unexpected(&self, expected: &str) -> ModelError {
        let t = self.peek();
        ModelError::Syntax { pos: t.pos, message: format!("expected {expected}, found {}", describe(&t.tok)) }
    }

    pub(super) fn expect(&mut self, tok: &Tok, what: &str) -> Parsed<SourcePos> {
        if &self.peek().tok == tok { Ok(self.next().pos) } else { Err(self.unexpected(what)) }
    }

    pub(super) fn ident(&mut self, what: &str) -> Parsed<(&'t str, SourcePos)> {
        match self.peek().tok {
            Tok::Ident(s) => Ok((s, self.next().pos)),
            _ => Err(self.unexpected(what)),
        }
    }

    pub(super) fn scope(&mut self) -> &mut Scope<'t> {
        self.scopes.last_mut().expect("the file scope is never popped")
    }

    pub(super) fn too_deep(pos: SourcePos) -> ModelError {
        ModelError::Invalid { pos, message: format!("nesting deeper than {MAX_DEPTH} nodes") }
    }

    pub(super) fn parse_scene(&mut self) -> Parsed<Vec<NodeRef>> {
        let mut nodes = Vec::new();
        while self.peek().tok != Tok::Eof {
            if let Some(node) = self.statement(0)? {
                nodes.push(node);
            }
        }
        Ok(nodes)
    }

    /// A node, PROTO, EXTERNPROTO or ROUTE statement; `Some` for a node.
    pub(super) fn statement(&mut self, depth: usize) -> Parsed<Option<NodeRef>> {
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

    pub(super) fn field_value(&mut self, depth: usize) -> Parsed<Value> {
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
