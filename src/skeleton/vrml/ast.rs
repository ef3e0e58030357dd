//! The syntax tree the parser builds: nodes (each once, however often it is USEd) with their
//! fields and values, and the PROTO declarations, all in one arena ([`Ast`]) indexed by id.

use super::lexer::Num;
use super::proto::Proto;
use crate::skeleton::model::SourcePos;

/// What a node type means to the loader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Humanoid,
    Joint,
    Segment,
    Site,
    Transform,
    Group,
    Other,
}

impl Kind {
    pub(super) fn of(type_name: &str) -> Self {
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
pub(super) struct Node<'t> {
    pub(super) type_name: &'t str,
    /// The node statement's start: its `DEF`, else its type name.
    pub(super) pos: SourcePos,
    pub(super) def: Option<&'t str>,
    pub(super) proto: Option<usize>,
    pub(super) fields: Vec<Field<'t>>,
    /// A joint is this node or somewhere below it (through any node field).
    pub(super) has_joint: bool,
    pub(super) has_humanoid: bool,
    /// Likewise a segment, and a `Shape`.
    pub(super) has_segment: bool,
    pub(super) has_shape: bool,
}

#[derive(Debug)]
pub(super) struct Field<'t> {
    pub(super) name: &'t str,
    pub(super) pos: SourcePos,
    pub(super) value: Value,
}

/// One placement of a node: where the node (or the USE of it) stands.
#[derive(Debug, Clone, Copy)]
pub(super) struct NodeRef {
    pub(super) id: usize,
    pub(super) pos: SourcePos,
}

#[derive(Debug)]
pub(super) enum Value {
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
    pub(super) fn describe(&self) -> String {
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

#[derive(Debug, Default)]
pub(super) struct Ast<'t> {
    pub(super) nodes: Vec<Node<'t>>,
    pub(super) protos: Vec<Proto<'t>>,
}

impl<'t> Ast<'t> {
    /// The node's field `name`, or the PROTO's default for it.
    pub(super) fn field<'s>(&'s self, node: &'s Node<'t>, name: &str) -> Option<&'s Field<'t>> {
        node.fields.iter().find(|f| f.name == name).or_else(|| {
            let proto = &self.protos[node.proto?];
            proto.fields.iter().find(|f| f.name == name)?.default.as_ref()
        })
    }

    pub(super) fn string_field<'s>(&'s self, node: &'s Node<'t>, name: &str) -> Option<&'s str> {
        match &self.field(node, name)?.value {
            Value::Strings(v) => v.first().map(String::as_str),
            _ => None,
        }
    }
}
