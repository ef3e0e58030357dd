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
//!
//! The loader's files, by concept: `lexer.rs` (text to tokens), `ast.rs` (the syntax tree:
//! nodes, fields, values), `parser.rs` (tokens to the tree, checking fields), `proto.rs` (PROTO
//! and EXTERNPROTO declarations and the field types they declare), `humanoid.rs` (the first
//! humanoid of the tree to a [`ModelFile`]: joints, centres, segment geometry). [`parse_vrml`], here,
//! runs them in turn.

mod ast;
mod humanoid;
mod lexer;
mod parser;
mod proto;
#[cfg(test)]
mod tests;

use std::collections::HashMap;

use glam::DAffine3;

use super::model::{ModelError, ModelFile, ModelFormat, SourcePos};
use ast::Value;
use humanoid::Walk;
use lexer::tokenize;
use parser::Parser;

/// Deepest node nesting the parser and the skeleton walk follow.
const MAX_DEPTH: usize = 256;

/// Parses VRML97 text and returns its first humanoid.
pub fn parse_vrml(text: &str) -> Result<ModelFile, ModelError> {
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
    Ok(ModelFile {
        name: ast.string_field(node, "name").unwrap_or_default().to_string(),
        format: ModelFormat::Vrml97,
        joints: walk.joints,
        segments: if walk.geometry_error.is_some() { Vec::new() } else { walk.segments },
        geometry_error: walk.geometry_error,
    })
}
