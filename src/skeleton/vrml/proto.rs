//! PROTO and EXTERNPROTO declarations: their interfaces (field types and defaults), how a
//! field value is checked against its declared type, the types of the built-in Transform and
//! Group fields, and the parser's statements that declare them (a PROTO body is parsed in its
//! own DEF scope and then ignored).

use super::MAX_DEPTH;
use super::ast::{Field, Value};
use super::lexer::{NumKind, Tok, clip};
use super::parser::{Parsed, Parser, Scope};
use crate::skeleton::model::ModelError;

#[derive(Debug)]
pub(super) struct Proto<'t> {
    pub(super) fields: Vec<ProtoField<'t>>,
}

#[derive(Debug)]
pub(super) struct ProtoField<'t> {
    pub(super) name: &'t str,
    pub(super) ty: FieldType,
    /// The declared default (`field`/`exposedField` of a PROTO; none for events and EXTERNPROTOs).
    pub(super) default: Option<Field<'t>>,
}

/// A VRML97 field type (plus the X3D classic-encoding additions), e.g. `SFVec3f`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct FieldType {
    pub(super) multiple: bool,
    pub(super) base: Base,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Base {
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
    pub(super) fn parse(name: &str) -> Option<Self> {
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
    pub(super) fn check(self, value: &Value) -> Result<(), String> {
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

    pub(super) fn expected(self) -> String {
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
pub(super) fn builtin_field_type(type_name: &str, field: &str) -> Option<FieldType> {
    let ty = FieldType::parse;
    match (type_name, field) {
        ("Transform" | "Group", "children" | "addChildren" | "removeChildren") => ty("MFNode"),
        ("Transform" | "Group", "bboxCenter" | "bboxSize") => ty("SFVec3f"),
        ("Transform", "translation" | "scale" | "center") => ty("SFVec3f"),
        ("Transform", "rotation" | "scaleOrientation") => ty("SFRotation"),
        _ => None,
    }
}

impl<'t> Parser<'_, 't> {
    /// `PROTO Name [ declarations ] { body }`. The body is parsed (in its own DEF scope) and then
    /// ignored: instances are read through their fields, by type name.
    pub(super) fn proto(&mut self, depth: usize) -> Parsed<()> {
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
    pub(super) fn externproto(&mut self) -> Parsed<()> {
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
    pub(super) fn interface_decl(&mut self, depth: usize, with_values: bool) -> Parsed<ProtoField<'t>> {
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
}
