//! X3D XML loader: the first `HAnimHumanoid` of a document and the tree of its `HAnimJoint`s.
//!
//! Skeleton roots are the humanoid's `HAnimJoint` children in its `skeleton` field (or with no
//! `containerField`); the flat `joints` list of USE references is only checked, never used for
//! the tree. Below a joint, joints nested in `HAnimSegment`, `HAnimSite`, `Transform`, `Group`…
//! are its children, with the transforms in between applied. Transforms above the humanoid in
//! the scene are applied too. Prototype instances (`ProtoInstance name='Joint'`) are not expanded.
//!
//! Only the first humanoid in document order is read. A USE refers to the latest element before
//! it with that DEF (outside prototype bodies); a joint's position is its DEF element's `<`.
//!
//! Each `HAnimSegment` below a joint contributes the triangle geometry of its `Shape`s (see
//! `geometry.rs` for the node types), through nested `Transform`, `Group`, `StaticGroup`,
//! `Collision`, `Anchor`, `Billboard`, `Switch` (its `whichChoice`) and `LOD` (its first level)
//! and USEs of any of them, the shape, its geometry or its `Coordinate`. Joints, segments and
//! sites nested in a segment are not its geometry (the first two are read on their own).
//! Only the fields that place a joint or segment geometry are read, so a bad attribute on a
//! Transform or site that holds neither is not an error.

use std::collections::HashMap;
use std::rc::Rc;

use glam::{DAffine3, DQuat, DVec3};
use roxmltree::{Document, Node, NodeId, ParsingOptions};

use super::geometry::{Collected, GeometryKind, MAX_GEOMETRY_WORK, NODE_WORK, too_much_geometry, triangles};
use super::model::{GeometryError, ModelError, ModelFile, ModelFormat, ModelJoint, ModelSegment, SourcePos};
use super::transform::{TransformFields, parse_float, rotation_from_axis_angle};

/// Deepest element nesting (counting USE hops) followed below the humanoid.
const MAX_DEPTH: usize = 256;

/// Elements whose subtrees cannot hold skeleton joints, or that are not scene nodes.
const OPAQUE: &[&str] = &[
    "Shape",
    "ProtoDeclare",
    "ExternProtoDeclare",
    "ProtoInstance",
    "Script",
    "ROUTE",
    "IS",
    "field",
    "fieldValue",
    "HAnimHumanoid",
    "HAnimDisplacer",
];

/// Parses X3D XML text and returns its first humanoid.
pub fn parse_x3d(text: &str) -> Result<ModelFile, ModelError> {
    let lines = LineIndex::new(text);
    // X3D files normally carry a DOCTYPE; roxmltree reads its internal subset, never fetches it.
    let options = ParsingOptions { allow_dtd: true, ..ParsingOptions::default() };
    let doc = Document::parse_with_options(text, options).map_err(|e| syntax_error(&e, &lines))?;
    let mut loader = Loader::new(&doc, lines);

    let humanoid = loader.find_humanoid()?;
    let mut world = DAffine3::IDENTITY;
    for ancestor in humanoid.ancestors().skip(1).collect::<Vec<_>>().into_iter().rev() {
        if is_transform(ancestor) {
            world *= loader.transform_fields(ancestor)?.matrix();
        }
    }
    world *= loader.transform_fields(humanoid)?.matrix();

    for child in humanoid.children().filter(Node::is_element) {
        let field = child.attribute("containerField");
        let is_joint = child.tag_name().name() == "HAnimJoint";
        match field {
            Some("skeleton") => loader.visit(child, world, None, 0)?,
            None | Some("children") if is_joint => loader.visit(child, world, None, 0)?,
            // The flat lists (`joints`, `segments`, `sites`, `viewpoints`): check the references.
            _ if child.has_attribute("USE") => drop(loader.resolve(child)?),
            _ => {}
        }
    }
    if loader.joints.is_empty() {
        return Err(ModelError::NoHumanoid {
            pos: loader.pos(humanoid),
            message: "the HAnimHumanoid has no skeleton joints".into(),
        });
    }
    Ok(ModelFile {
        name: humanoid.attribute("name").unwrap_or_default().to_string(),
        format: ModelFormat::X3d,
        joints: loader.joints,
        segments: if loader.geometry_error.is_some() { Vec::new() } else { loader.segments },
        geometry_error: loader.geometry_error,
    })
}

/// Grouping nodes whose children (all, or the chosen one) are drawn as part of a segment.
const GEOMETRY_GROUPS: &[&str] =
    &["Transform", "Group", "StaticGroup", "Collision", "Anchor", "Billboard", "Switch", "LOD"];

struct Loader<'a, 'input> {
    doc: &'a Document<'input>,
    lines: LineIndex<'input>,
    /// DEF name → the elements defining it, in document order.
    defs: HashMap<&'a str, Vec<Node<'a, 'input>>>,
    /// Joint element → where it was placed in the skeleton.
    placed: HashMap<NodeId, SourcePos>,
    /// Joint name → the joint's position.
    names: HashMap<String, SourcePos>,
    /// Element → whether a joint or segment may be below it.
    contains_joint: HashMap<NodeId, bool>,
    /// Element → whether a `Shape` may be below it through geometry groups.
    contains_shape: HashMap<NodeId, bool>,
    joints: Vec<ModelJoint>,
    segments: Vec<ModelSegment>,
    /// The first fault in a segment's geometry (the rest of the geometry is then not read).
    geometry_error: Option<GeometryError>,
    /// Vertices and geometry nodes collected so far (bounded by `MAX_GEOMETRY_WORK`).
    work: usize,
    /// Geometry node → its points and triangles, read once however often it is USE'd.
    geometry: HashMap<NodeId, Rc<ReadGeometry>>,
}

/// A geometry node as read: its points in its own coordinates, triangles and winding.
struct ReadGeometry {
    points: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    ccw: bool,
}

impl<'a, 'input> Loader<'a, 'input> {
    fn new(doc: &'a Document<'input>, lines: LineIndex<'input>) -> Self {
        let mut defs: HashMap<&'a str, Vec<Node<'a, 'input>>> = HashMap::new();
        for node in doc.descendants().filter(Node::is_element) {
            if let Some(name) = node.attribute("DEF")
                && !node.has_attribute("USE")
                && !node.ancestors().any(|a| a.has_tag_name("ProtoBody"))
            {
                defs.entry(name).or_default().push(node);
            }
        }
        Self {
            doc,
            lines,
            defs,
            placed: HashMap::new(),
            names: HashMap::new(),
            contains_joint: HashMap::new(),
            contains_shape: HashMap::new(),
            joints: Vec::new(),
            segments: Vec::new(),
            geometry_error: None,
            work: 0,
            geometry: HashMap::new(),
        }
    }

    fn pos(&self, node: Node) -> SourcePos {
        self.lines.pos(node.range().start)
    }

    fn invalid(&self, node: Node, message: String) -> ModelError {
        ModelError::Invalid { pos: self.pos(node), message }
    }

    /// The first `HAnimHumanoid` of the document outside prototype declarations.
    fn find_humanoid(&self) -> Result<Node<'a, 'input>, ModelError> {
        let in_scene = |n: &Node| {
            !n.ancestors()
                .any(|a| matches!(a.tag_name().name(), "ProtoDeclare" | "ExternProtoDeclare" | "head"))
        };
        let found = self
            .doc
            .descendants()
            .find(|n| n.is_element() && n.tag_name().name() == "HAnimHumanoid" && in_scene(n));
        match found {
            Some(h) if h.has_attribute("USE") => self.resolve(h),
            Some(h) => Ok(h),
            None => {
                let proto = self.doc.descendants().find(|n| {
                    n.has_tag_name("ProtoInstance")
                        && n.attribute("name").is_some_and(|name| name.ends_with("Humanoid"))
                });
                let (pos, message) = match proto {
                    Some(p) => (
                        self.pos(p),
                        format!(
                            "no HAnimHumanoid element; prototype humanoids like this ProtoInstance \
                             '{}' are not supported",
                            p.attribute("name").unwrap_or_default()
                        ),
                    ),
                    None => (self.pos(self.doc.root_element()), "no HAnimHumanoid element".into()),
                };
                Err(ModelError::NoHumanoid { pos, message })
            }
        }
    }

    /// The element a `USE` refers to: the latest element before it with that DEF.
    fn resolve(&self, user: Node<'a, 'input>) -> Result<Node<'a, 'input>, ModelError> {
        let name = user.attribute("USE").unwrap_or_default();
        let start = user.range().start;
        let target = self
            .defs
            .get(name)
            .and_then(|defs| defs.iter().rev().find(|d| d.range().start < start))
            .copied()
            .ok_or_else(|| self.invalid(user, format!("USE '{name}' refers to no DEF before it")))?;
        if target.range().end > start {
            return Err(self.invalid(user, format!("USE '{name}' is inside its own DEF")));
        }
        let (used, defined) = (user.tag_name().name(), target.tag_name().name());
        if used != defined {
            return Err(self.invalid(
                user,
                format!("USE '{name}' on a {used} refers to a {defined} (DEF at {})", self.pos(target)),
            ));
        }
        Ok(target)
    }

    /// Walks one element below the humanoid; `parent` is the nearest joint above it.
    fn visit(
        &mut self,
        node: Node<'a, 'input>,
        world: DAffine3,
        parent: Option<usize>,
        depth: usize,
    ) -> Result<(), ModelError> {
        if depth > MAX_DEPTH {
            return Err(self.invalid(node, format!("nesting deeper than {MAX_DEPTH} elements")));
        }
        let target = if node.has_attribute("USE") { self.resolve(node)? } else { node };
        let tag = target.tag_name().name();
        if tag == "HAnimJoint" {
            return self.joint(node, target, world, parent, depth);
        }
        if tag == "HAnimSegment"
            && self.geometry_error.is_none()
            && let Err(e) = self.segment(target, world, parent, depth)
        {
            // Kept for whoever asks for the meshes; the skeleton does not need them.
            self.geometry_error = Some(e.into());
        }
        if OPAQUE.contains(&tag) || !self.contains_joint(target, depth)? {
            return Ok(());
        }
        let world =
            if is_transform(target) { world * self.transform_fields(target)?.matrix() } else { world };
        for child in target.children().filter(Node::is_element) {
            self.visit(child, world, parent, depth + 1)?;
        }
        Ok(())
    }

    /// Adds the joint `target`, placed in the skeleton by `node` (itself or a USE of it).
    fn joint(
        &mut self,
        node: Node<'a, 'input>,
        target: Node<'a, 'input>,
        world: DAffine3,
        parent: Option<usize>,
        depth: usize,
    ) -> Result<(), ModelError> {
        let pos = self.pos(target);
        let name = self.joint_name(target)?;
        if let Some(first) = self.placed.get(&target.id()) {
            return Err(self.invalid(
                node,
                format!("joint '{name}' (DEF at {pos}) is placed twice in the skeleton, first at {first}"),
            ));
        }
        self.placed.insert(target.id(), self.pos(node));
        if let Some(other) = self.names.get(&name) {
            return Err(ModelError::Invalid {
                pos,
                message: format!("two joints are named '{name}', the other at {other}"),
            });
        }
        self.names.insert(name.clone(), pos);

        let fields = self.transform_fields(target)?;
        let center = world.transform_point3(fields.joint_center());
        if !center.is_finite() {
            return Err(ModelError::Invalid {
                pos,
                message: format!("the centre of joint '{name}' is not finite: {center}"),
            });
        }
        let index = self.joints.len();
        self.joints.push(ModelJoint { name, parent, center, pos });
        let world = world * fields.matrix();
        for child in target.children().filter(Node::is_element) {
            self.visit(child, world, Some(index), depth + 1)?;
        }
        Ok(())
    }

    /// The joint's `name`, or failing that its DEF without the customary `hanim_` prefix.
    fn joint_name(&self, joint: Node) -> Result<String, ModelError> {
        match (joint.attribute("name"), joint.attribute("DEF")) {
            (Some(name), _) if !name.is_empty() => Ok(name.to_string()),
            (_, Some(def)) if !def.is_empty() => Ok(def.strip_prefix("hanim_").unwrap_or(def).to_string()),
            _ => Err(self.invalid(joint, "HAnimJoint has neither a name nor a DEF".into())),
        }
    }

    /// Whether a skeleton joint or segment may be below `node` (following USE references),
    /// memoised so that repeated USE of joint-free groups costs nothing.
    fn contains_joint(&mut self, node: Node<'a, 'input>, depth: usize) -> Result<bool, ModelError> {
        if let Some(&known) = self.contains_joint.get(&node.id()) {
            return Ok(known);
        }
        if depth > MAX_DEPTH {
            return Err(self.invalid(node, format!("nesting deeper than {MAX_DEPTH} elements")));
        }
        let mut found = false;
        for child in node.children().filter(Node::is_element) {
            let target = if child.has_attribute("USE") { self.resolve(child)? } else { child };
            let tag = target.tag_name().name();
            if matches!(tag, "HAnimJoint" | "HAnimSegment")
                || (!OPAQUE.contains(&tag) && self.contains_joint(target, depth + 1)?)
            {
                found = true;
                break;
            }
        }
        self.contains_joint.insert(node.id(), found);
        Ok(found)
    }

    /// Collects the triangle geometry of the segment `target`, attached to joint `parent` (a
    /// segment above every joint belongs to none and is skipped).
    fn segment(
        &mut self,
        target: Node<'a, 'input>,
        world: DAffine3,
        parent: Option<usize>,
        depth: usize,
    ) -> Result<(), ModelError> {
        let Some(joint) = parent else {
            return Ok(());
        };
        let name = match (target.attribute("name"), target.attribute("DEF")) {
            (Some(name), _) if !name.is_empty() => name.to_string(),
            (_, Some(def)) => def.strip_prefix("hanim_").unwrap_or(def).to_string(),
            _ => String::new(),
        };
        let mut out = Collected::default();
        for child in target.children().filter(Node::is_element) {
            self.geometry_node(child, world, &name, &mut out, depth + 1)?;
        }
        if !out.triangles.is_empty() {
            self.segments.push(ModelSegment {
                name,
                joint,
                joint_name: self.joints[joint].name.clone(),
                vertices: out.vertices,
                triangles: out.triangles,
                pos: self.pos(target),
            });
        }
        Ok(())
    }

    /// One element inside a segment: a shape, a group of shapes, or something else (skipped).
    fn geometry_node(
        &mut self,
        node: Node<'a, 'input>,
        world: DAffine3,
        segment: &str,
        out: &mut Collected,
        depth: usize,
    ) -> Result<(), ModelError> {
        if depth > MAX_DEPTH {
            return Err(self.invalid(node, format!("nesting deeper than {MAX_DEPTH} elements")));
        }
        let tag = node.tag_name().name();
        if tag != "Shape" && !GEOMETRY_GROUPS.contains(&tag) {
            return Ok(());
        }
        let target = if node.has_attribute("USE") { self.resolve(node)? } else { node };
        if tag == "Shape" {
            return self.shape(target, world, segment, out);
        }
        if !self.contains_shape(target, depth)? {
            return Ok(());
        }
        let world = if tag == "Transform" { world * self.transform_fields(target)?.matrix() } else { world };
        let children = target.children().filter(|c| {
            c.is_element()
                && !c.tag_name().name().starts_with("Metadata")
                && matches!(c.attribute("containerField"), None | Some("children" | "choice" | "level"))
        });
        let chosen: Vec<Node<'a, 'input>> = match tag {
            "Switch" => {
                let choice = self.integers(target, "whichChoice")?.first().copied().unwrap_or(-1);
                usize::try_from(choice).ok().and_then(|k| children.clone().nth(k)).into_iter().collect()
            }
            "LOD" => children.take(1).collect(),
            _ => children.collect(),
        };
        for child in chosen {
            self.geometry_node(child, world, segment, out, depth + 1)?;
        }
        Ok(())
    }

    /// Whether a `Shape` may be below `node` through geometry groups, memoised like
    /// [`Self::contains_joint`].
    fn contains_shape(&mut self, node: Node<'a, 'input>, depth: usize) -> Result<bool, ModelError> {
        if let Some(&known) = self.contains_shape.get(&node.id()) {
            return Ok(known);
        }
        if depth > MAX_DEPTH {
            return Err(self.invalid(node, format!("nesting deeper than {MAX_DEPTH} elements")));
        }
        let mut found = false;
        for child in node.children().filter(Node::is_element) {
            let tag = child.tag_name().name();
            if tag == "Shape" {
                found = true;
                break;
            }
            if GEOMETRY_GROUPS.contains(&tag) {
                let target = if child.has_attribute("USE") { self.resolve(child)? } else { child };
                if self.contains_shape(target, depth + 1)? {
                    found = true;
                    break;
                }
            }
        }
        self.contains_shape.insert(node.id(), found);
        Ok(found)
    }

    /// A shape's triangle geometry, if it has some of a kind that is read.
    fn shape(
        &mut self,
        shape: Node<'a, 'input>,
        world: DAffine3,
        segment: &str,
        out: &mut Collected,
    ) -> Result<(), ModelError> {
        for child in shape.children().filter(Node::is_element) {
            let Some(kind) = GeometryKind::of(child.tag_name().name()) else {
                continue;
            };
            let target = if child.has_attribute("USE") { self.resolve(child)? } else { child };
            self.geometry(target, kind, world, segment, out)?;
        }
        Ok(())
    }

    /// One geometry node: its coordinates through `world` and its triangles, into `out`.
    fn geometry(
        &mut self,
        node: Node<'a, 'input>,
        kind: GeometryKind,
        world: DAffine3,
        segment: &str,
        out: &mut Collected,
    ) -> Result<(), ModelError> {
        let tag = node.tag_name().name();
        let read = match self.geometry.get(&node.id()) {
            Some(read) => Rc::clone(read),
            None => {
                let read = Rc::new(self.read_geometry(node, kind, segment)?);
                self.geometry.insert(node.id(), Rc::clone(&read));
                read
            }
        };
        self.work = self.work.saturating_add(NODE_WORK + read.points.len());
        if self.work > MAX_GEOMETRY_WORK {
            return Err(self.invalid(node, too_much_geometry()));
        }
        out.add(world, &read.points, &read.triangles, read.ccw)
            .map_err(|m| self.invalid(node, format!("segment '{segment}', {tag}: {m}")))
    }

    /// A geometry node's points (none without a `Coordinate`), triangles and winding.
    fn read_geometry(
        &self,
        node: Node<'a, 'input>,
        kind: GeometryKind,
        segment: &str,
    ) -> Result<ReadGeometry, ModelError> {
        let tag = node.tag_name().name();
        let coord =
            node.children().find(|c| matches!(c.tag_name().name(), "Coordinate" | "CoordinateDouble"));
        let Some(coord) = coord else {
            // No coordinates, nothing drawn.
            return Ok(ReadGeometry { points: Vec::new(), triangles: Vec::new(), ccw: true });
        };
        let coord = if coord.has_attribute("USE") { self.resolve(coord)? } else { coord };
        let points = self.points(coord)?;
        let index = match kind.index_field() {
            Some(field) => self.integers(node, field)?,
            None => Vec::new(),
        };
        let counts = match kind.count_field() {
            Some(field) => self.integers(node, field)?,
            None => Vec::new(),
        };
        let ccw = match node.attribute("ccw").map(str::trim) {
            None | Some("true" | "TRUE") => true,
            Some("false" | "FALSE") => false,
            Some(v) => {
                return Err(self.attribute_error(node, "ccw", format!("'{}' is not true or false", clip(v))));
            }
        };
        let triangles = triangles(kind, &index, &counts, points.len()).map_err(|e| {
            let (field, at) = e.at();
            let holder = if field == "point" { coord } else { node };
            ModelError::Invalid {
                pos: self.value_pos(holder, field, at),
                message: format!("segment '{segment}', {tag}: {}", e.message()),
            }
        })?;
        Ok(ReadGeometry { points, triangles, ccw })
    }

    /// A `Coordinate`'s `point` list.
    fn points(&self, coord: Node) -> Result<Vec<DVec3>, ModelError> {
        let Some(text) = coord.attribute("point") else {
            return Ok(Vec::new());
        };
        let mut values = Vec::new();
        for (k, token) in tokens(text).enumerate() {
            let Some(v) = parse_float(token) else {
                return Err(ModelError::Invalid {
                    pos: self.value_pos(coord, "point", Some(k)),
                    message: format!(
                        "point of {}: '{}' is not a number",
                        coord.tag_name().name(),
                        clip(token)
                    ),
                });
            };
            values.push(v);
        }
        if values.len() % 3 != 0 {
            return Err(self.attribute_error(
                coord,
                "point",
                format!("{} numbers, not a multiple of 3", values.len()),
            ));
        }
        Ok(values.chunks_exact(3).map(|p| DVec3::new(p[0], p[1], p[2])).collect())
    }

    /// An MFInt32 attribute (decimal or `0x` hex), empty when absent.
    fn integers(&self, node: Node, name: &str) -> Result<Vec<i64>, ModelError> {
        let Some(text) = node.attribute(name) else {
            return Ok(Vec::new());
        };
        tokens(text)
            .enumerate()
            .map(|(k, token)| {
                parse_int(token).ok_or_else(|| ModelError::Invalid {
                    pos: self.value_pos(node, name, Some(k)),
                    message: format!(
                        "{name} of {}: '{}' is not a 32-bit integer",
                        node.tag_name().name(),
                        clip(token)
                    ),
                })
            })
            .collect()
    }

    /// Where value `k` of attribute `name` starts in the file (the attribute itself when `k` is
    /// `None` or the raw text does not show it, e.g. behind character references).
    fn value_pos(&self, node: Node, name: &str, k: Option<usize>) -> SourcePos {
        let Some(attr) = node.attributes().find(|a| a.name() == name) else {
            return self.pos(node);
        };
        let value = attr.range_value();
        let offset = k
            .and_then(|k| {
                let raw = self.lines.text.get(value.clone())?;
                let base = raw.as_ptr() as usize;
                tokens(raw).nth(k).map(|t| t.as_ptr() as usize - base)
            })
            .map_or(attr.range().start, |o| value.start + o);
        self.lines.pos(offset)
    }

    fn transform_fields(&self, node: Node) -> Result<TransformFields, ModelError> {
        let mut fields = TransformFields::IDENTITY;
        if let Some(v) = self.numbers::<3>(node, "translation")? {
            fields.translation = DVec3::from(v);
        }
        if let Some(v) = self.rotation(node, "rotation")? {
            fields.rotation = v;
        }
        if let Some(v) = self.numbers::<3>(node, "scale")? {
            fields.scale = DVec3::from(v);
        }
        if let Some(v) = self.rotation(node, "scaleOrientation")? {
            fields.scale_orientation = v;
        }
        if let Some(v) = self.numbers::<3>(node, "center")? {
            fields.center = DVec3::from(v);
        }
        Ok(fields)
    }

    fn rotation(&self, node: Node, name: &str) -> Result<Option<DQuat>, ModelError> {
        let Some(v) = self.numbers::<4>(node, name)? else {
            return Ok(None);
        };
        match rotation_from_axis_angle(v) {
            Some(q) => Ok(Some(q)),
            None => Err(self.attribute_error(
                node,
                name,
                format!("the rotation axis is zero but the angle is {}", v[3]),
            )),
        }
    }

    /// The attribute `name` as exactly `N` numbers (separated by white space or commas).
    fn numbers<const N: usize>(&self, node: Node, name: &str) -> Result<Option<[f64; N]>, ModelError> {
        let Some(text) = node.attribute(name) else {
            return Ok(None);
        };
        match parse_numbers::<N>(text) {
            Ok(v) => Ok(Some(v)),
            Err(message) => Err(self.attribute_error(node, name, message)),
        }
    }

    fn attribute_error(&self, node: Node, name: &str, message: String) -> ModelError {
        let start =
            node.attributes().find(|a| a.name() == name).map_or(node.range().start, |a| a.range().start);
        ModelError::Invalid {
            pos: self.lines.pos(start),
            message: format!("{name} of {}: {message}", node.tag_name().name()),
        }
    }
}

fn is_transform(node: Node) -> bool {
    matches!(node.tag_name().name(), "Transform" | "HAnimJoint" | "HAnimSite" | "HAnimHumanoid")
}

/// The values of a multiple-valued attribute: separated by white space or commas.
fn tokens(text: &str) -> impl Iterator<Item = &str> + Clone {
    text.split(|c: char| c == ',' || c.is_ascii_whitespace()).filter(|t| !t.is_empty())
}

/// An SFInt32 in decimal or `0x` hex, with an optional sign.
fn parse_int(token: &str) -> Option<i64> {
    let (negative, digits) = match token.as_bytes().first() {
        Some(b'-') => (true, &token[1..]),
        Some(b'+') => (false, &token[1..]),
        _ => (false, token),
    };
    let magnitude = match digits.strip_prefix("0x").or_else(|| digits.strip_prefix("0X")) {
        Some(hex) if !hex.is_empty() && hex.bytes().all(|b| b.is_ascii_hexdigit()) => {
            i64::from_str_radix(hex, 16).ok()?
        }
        Some(_) => return None,
        None if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) => digits.parse().ok()?,
        None => return None,
    };
    let value = if negative { -magnitude } else { magnitude };
    i32::try_from(value).is_ok().then_some(value)
}

/// Exactly `N` strict floats separated by white space or commas.
fn parse_numbers<const N: usize>(text: &str) -> Result<[f64; N], String> {
    let mut out = [0.0; N];
    let mut count = 0;
    for token in text.split(|c: char| c == ',' || c.is_ascii_whitespace()).filter(|t| !t.is_empty()) {
        let Some(value) = parse_float(token) else {
            return Err(format!("'{}' is not a number", clip(token)));
        };
        if count < N {
            out[count] = value;
        }
        count += 1;
    }
    if count == N { Ok(out) } else { Err(format!("expected {N} numbers, found {count}")) }
}

/// At most 40 characters of `text`, for messages.
fn clip(text: &str) -> String {
    match text.char_indices().nth(40) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text.to_string(),
    }
}

fn syntax_error(err: &roxmltree::Error, lines: &LineIndex) -> ModelError {
    let (pos, message) = match err {
        // roxmltree reports these at 1:1; the end of the text is where they happen.
        roxmltree::Error::UnclosedRootNode | roxmltree::Error::UnexpectedEndOfStream => {
            (lines.pos(lines.text.len()), "the text ends before the root element is closed".to_string())
        }
        _ => {
            let p = err.pos();
            let pos = SourcePos { line: p.row, column: p.col };
            let message = err.to_string();
            let message = message.strip_suffix(&format!(" at {p}")).unwrap_or(&message).to_string();
            (pos, message)
        }
    };
    ModelError::Syntax { pos, message }
}

/// Byte offset → 1-based line and column (in characters), as `roxmltree::Document::text_pos_at`
/// counts them but without rescanning the text from the start for every position.
struct LineIndex<'t> {
    text: &'t str,
    line_starts: Vec<usize>,
}

impl<'t> LineIndex<'t> {
    fn new(text: &'t str) -> Self {
        let line_starts = std::iter::once(0)
            .chain(text.bytes().enumerate().filter(|&(_, b)| b == b'\n').map(|(i, _)| i + 1))
            .collect();
        Self { text, line_starts }
    }

    fn pos(&self, offset: usize) -> SourcePos {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&s| s <= offset); // ≥ 1: starts[0] = 0
        let start = self.line_starts[line - 1];
        let column = self.text.get(start..offset).map_or(offset - start, |s| s.chars().count());
        SourcePos {
            line: u32::try_from(line).unwrap_or(u32::MAX),
            column: u32::try_from(column + 1).unwrap_or(u32::MAX),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::transform::test_support::{
        Expected, assert_joints, every_prefix, geometry_fault, lines_with, mutations,
    };
    use super::*;
    use crate::skeleton::{JOINT_COUNT, Joint};

    const JIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/hanim/KoreanCharacter01Jin.x3d");
    const LOA3: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/hanim/HAnimSpecificationLOA3Invisible.x3d");

    fn read(path: &str) -> String {
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    fn at(line: u32, column: u32) -> SourcePos {
        SourcePos { line, column }
    }

    /// The error's variant name, position and message.
    /// A fault in segment geometry: the skeleton loads, without meshes, the fault kept.
    fn fault(text: &str) -> (&'static str, SourcePos, String) {
        geometry_fault(parse_x3d(text))
    }

    fn error(text: &str) -> (&'static str, SourcePos, String) {
        match parse_x3d(text) {
            Ok(m) => panic!("expected an error, got {} joints", m.joints.len()),
            Err(ModelError::Syntax { pos, message }) => ("Syntax", pos, message),
            Err(ModelError::Invalid { pos, message }) => ("Invalid", pos, message),
            Err(ModelError::NoHumanoid { pos, message }) => ("NoHumanoid", pos, message),
            Err(e @ ModelError::File(_)) => panic!("unexpected {e}"),
        }
    }

    /// A humanoid document around `body` (which starts on line 3).
    fn doc(body: &str) -> String {
        format!("<X3D><Scene>\n<HAnimHumanoid name='h'>\n{body}\n</HAnimHumanoid>\n</Scene></X3D>\n")
    }

    /// Computed independently of this crate by `tests/data/models/independent_centres.py`
    /// (xml.etree + 4×4 matrices from Rodrigues' formula): the humanoid's `scale 0.0225` applied
    /// to each joint's `center` (no joint or Transform above a joint has a translation or
    /// rotation). E.g. humanoid_root: (0, 35.799999, −0.7076) × 0.0225.
    const JIN_JOINTS: &[Expected] = &[
        ("humanoid_root", None, [0.0, 0.8054999774999999, -0.015921]),
        ("l_hip", Some("humanoid_root"), [0.09465749999999999, 0.72045, -0.01834875]),
        ("l_knee", Some("l_hip"), [0.09260999999999998, 0.38835000000000003, -0.01943775]),
        ("l_talocrural", Some("l_knee"), [0.086715, 0.0886275, -0.0158355]),
        ("l_metatarsophalangeal_2", Some("l_talocrural"), [0.086715, 0.0819, 0.0166545]),
        ("r_hip", Some("humanoid_root"), [-0.09465749999999999, 0.72045, -0.01834875]),
        ("r_knee", Some("r_hip"), [-0.09260999999999998, 0.38835000000000003, -0.01943775]),
        ("r_talocrural", Some("r_knee"), [-0.086715, 0.0886275, -0.0158355]),
        ("r_metatarsophalangeal_2", Some("r_talocrural"), [-0.086715, 0.0819, 0.0166545]),
        ("sacroiliac", Some("humanoid_root"), [0.0, 0.6869250225, -0.015921]),
        ("l_shoulder", Some("sacroiliac"), [0.1344375, 1.17, -0.003267]),
        ("l_elbow", Some("l_shoulder"), [0.1820925, 0.9085500224999999, -0.005629499999999999]),
        ("l_radiocarpal", Some("l_elbow"), [0.17568, 0.7078499775, -0.001316025]),
        ("r_shoulder", Some("sacroiliac"), [-0.1344375, 1.17, -0.003267]),
        ("r_elbow", Some("r_shoulder"), [-0.1820925, 0.9085500224999999, -0.005629499999999999]),
        ("r_radiocarpal", Some("r_elbow"), [-0.17568, 0.7078499775, -0.001316025]),
        ("vl5", Some("sacroiliac"), [0.0, 0.9051749999999998, -0.019185749999999998]),
        ("skullbase", Some("vl5"), [0.0, 1.2921749999999999, -0.01544175]),
    ];

    /// Computed by the same script; the file has no transforms at all, so these are its
    /// `center` values, but the order and parents check the whole 94-joint tree.
    const LOA3_JOINTS: &[Expected] = &[
        ("HumanoidRoot", None, [0.0, 0.824, 0.0277]),
        ("sacroiliac", Some("HumanoidRoot"), [0.0, 0.9149, 0.0016]),
        ("l_hip", Some("sacroiliac"), [0.0961, 0.9124, -0.0001]),
        ("l_knee", Some("l_hip"), [0.104, 0.4867, 0.0308]),
        ("l_ankle", Some("l_knee"), [0.1101, 0.0656, -0.0736]),
        ("l_subtalar", Some("l_ankle"), [0.1086, 0.0001, -0.0368]),
        ("l_midtarsal", Some("l_subtalar"), [0.1086, 0.0001, 0.0368]),
        ("l_metatarsal", Some("l_midtarsal"), [0.1086, 0.0, 0.0762]),
        ("r_hip", Some("sacroiliac"), [-0.0961, 0.9124, -0.0001]),
        ("r_knee", Some("r_hip"), [-0.104, 0.4867, 0.0308]),
        ("r_ankle", Some("r_knee"), [-0.1101, 0.0656, -0.0736]),
        ("r_subtalar", Some("r_ankle"), [-0.1086, 0.0001, -0.0368]),
        ("r_midtarsal", Some("r_subtalar"), [-0.1086, 0.0001, 0.0368]),
        ("r_metatarsal", Some("r_midtarsal"), [-0.1086, 0.0, 0.0762]),
        ("vl5", Some("HumanoidRoot"), [0.0028, 1.0568, -0.0776]),
        ("vl4", Some("vl5"), [0.0035, 1.0925, -0.0787]),
        ("vl3", Some("vl4"), [0.0041, 1.1276, -0.0796]),
        ("vl2", Some("vl3"), [0.0045, 1.1546, -0.08]),
        ("vl1", Some("vl2"), [0.0048, 1.1912, -0.0805]),
        ("vt12", Some("vl1"), [0.0051, 1.2278, -0.0808]),
        ("vt11", Some("vt12"), [0.0053, 1.2679, -0.081]),
        ("vt10", Some("vt11"), [0.0056, 1.2848, -0.0822]),
        ("vt9", Some("vt10"), [0.0057, 1.3126, -0.0838]),
        ("vt8", Some("vt9"), [0.0057, 1.3382, -0.0845]),
        ("vt7", Some("vt8"), [0.0058, 1.3625, -0.0833]),
        ("vt6", Some("vt7"), [0.0059, 1.3866, -0.08]),
        ("vt5", Some("vt6"), [0.006, 1.4102, -0.0745]),
        ("vt4", Some("vt5"), [0.0061, 1.432, -0.0675]),
        ("vt3", Some("vt4"), [0.0062, 1.4583, -0.057]),
        ("vt2", Some("vt3"), [0.0063, 1.4761, -0.0484]),
        ("vt1", Some("vt2"), [0.0065, 1.4951, -0.0387]),
        ("vc7", Some("vt1"), [0.0066, 1.5132, -0.0301]),
        ("vc6", Some("vc7"), [0.0066, 1.5357, -0.0143]),
        ("vc5", Some("vc6"), [0.0066, 1.552, -0.0082]),
        ("vc4", Some("vc5"), [0.0066, 1.5662, -0.0084]),
        ("vc3", Some("vc4"), [0.0066, 1.58, -0.0103]),
        ("vc2", Some("vc3"), [0.0066, 1.5928, -0.0103]),
        ("vc1", Some("vc2"), [0.0066, 1.6144, -0.0034]),
        ("skullbase", Some("vc1"), [0.0044, 1.6209, 0.0236]),
        ("l_eyeball_joint", Some("skullbase"), [0.0336, 1.6332, 0.0502]),
        ("l_eyelid_joint", Some("skullbase"), [0.0336, 1.6332, 0.0502]),
        ("l_eyebrow_joint", Some("skullbase"), [0.0336, 1.635, 0.0506]),
        ("r_eyeball_joint", Some("skullbase"), [-0.0336, 1.6332, 0.0502]),
        ("r_eyelid_joint", Some("skullbase"), [-0.0336, 1.6332, 0.0502]),
        ("r_eyebrow_joint", Some("skullbase"), [-0.0336, 1.635, 0.0506]),
        ("temporomandibular", Some("skullbase"), [0.0, 1.63, 0.015]),
        ("l_sternoclavicular", Some("vt1"), [0.082, 1.4488, -0.0353]),
        ("l_acromioclavicular", Some("l_sternoclavicular"), [0.0962, 1.4269, -0.0424]),
        ("l_shoulder", Some("l_acromioclavicular"), [0.2029, 1.4376, -0.0387]),
        ("l_elbow", Some("l_shoulder"), [0.2014, 1.1357, -0.0682]),
        ("l_wrist", Some("l_elbow"), [0.1984, 0.8663, -0.0583]),
        ("l_thumb1", Some("l_wrist"), [0.1924, 0.8472, -0.0534]),
        ("l_thumb2", Some("l_thumb1"), [0.1951, 0.8226, 0.0246]),
        ("l_thumb3", Some("l_thumb2"), [0.1955, 0.8159, 0.0464]),
        ("l_index0", Some("l_wrist"), [0.1983, 0.8024, -0.028]),
        ("l_index1", Some("l_index0"), [0.1983, 0.7815, -0.028]),
        ("l_index2", Some("l_index1"), [0.2017, 0.7363, -0.0248]),
        ("l_index3", Some("l_index2"), [0.2028, 0.7139, -0.0236]),
        ("l_middle0", Some("l_wrist"), [0.1987, 0.8029, -0.053]),
        ("l_middle1", Some("l_middle0"), [0.1987, 0.7818, -0.053]),
        ("l_middle2", Some("l_middle1"), [0.2013, 0.7273, -0.0503]),
        ("l_middle3", Some("l_middle2"), [0.2026, 0.7011, -0.0494]),
        ("l_ring0", Some("l_wrist"), [0.1956, 0.8019, -0.0794]),
        ("l_ring1", Some("l_ring0"), [0.1956, 0.7815, -0.0794]),
        ("l_ring2", Some("l_ring1"), [0.1973, 0.7287, -0.0777]),
        ("l_ring3", Some("l_ring2"), [0.1983, 0.7045, -0.0767]),
        ("l_pinky0", Some("l_wrist"), [0.1925, 0.8066, -0.1036]),
        ("l_pinky1", Some("l_pinky0"), [0.1925, 0.7866, -0.1036]),
        ("l_pinky2", Some("l_pinky1"), [0.1938, 0.7452, -0.1024]),
        ("l_pinky3", Some("l_pinky2"), [0.1948, 0.7277, -0.1017]),
        ("r_sternoclavicular", Some("vt1"), [-0.082, 1.4488, -0.0353]),
        ("r_acromioclavicular", Some("r_sternoclavicular"), [-0.0962, 1.4269, -0.0424]),
        ("r_shoulder", Some("r_acromioclavicular"), [-0.2029, 1.4376, -0.0387]),
        ("r_elbow", Some("r_shoulder"), [-0.2014, 1.1357, -0.0682]),
        ("r_wrist", Some("r_elbow"), [-0.1984, 0.8663, -0.0583]),
        ("r_thumb1", Some("r_wrist"), [-0.1924, 0.8472, -0.0534]),
        ("r_thumb2", Some("r_thumb1"), [-0.1951, 0.8226, 0.0246]),
        ("r_thumb3", Some("r_thumb2"), [-0.1955, 0.8159, 0.0464]),
        ("r_index0", Some("r_wrist"), [-0.1983, 0.8024, -0.028]),
        ("r_index1", Some("r_index0"), [-0.1983, 0.7815, -0.028]),
        ("r_index2", Some("r_index1"), [-0.2017, 0.7363, -0.0248]),
        ("r_index3", Some("r_index2"), [-0.2028, 0.7139, -0.0236]),
        ("r_middle0", Some("r_wrist"), [-0.1987, 0.8029, -0.053]),
        ("r_middle1", Some("r_middle0"), [-0.1987, 0.7818, -0.053]),
        ("r_middle2", Some("r_middle1"), [-0.2013, 0.7273, -0.0503]),
        ("r_middle3", Some("r_middle2"), [-0.2026, 0.7011, -0.0494]),
        ("r_ring0", Some("r_wrist"), [-0.1956, 0.8019, -0.0794]),
        ("r_ring1", Some("r_ring0"), [-0.1956, 0.7815, -0.0794]),
        ("r_ring2", Some("r_ring1"), [-0.1973, 0.7287, -0.0777]),
        ("r_ring3", Some("r_ring2"), [-0.1983, 0.7045, -0.0767]),
        ("r_pinky0", Some("r_wrist"), [-0.1925, 0.8066, -0.1036]),
        ("r_pinky1", Some("r_pinky0"), [-0.1925, 0.7866, -0.1036]),
        ("r_pinky2", Some("r_pinky1"), [-0.1938, 0.7452, -0.1024]),
        ("r_pinky3", Some("r_pinky2"), [-0.1948, 0.7277, -0.1017]),
    ];

    #[test]
    fn jin_loads_with_its_own_tree_and_scale() {
        let text = read(JIN);
        let model = parse_x3d(&text).unwrap();
        assert_eq!(model.name, "Jin");
        assert_eq!(model.format, ModelFormat::X3d);
        // 18 joints: the flat `joints` list of 18 USEs adds none.
        assert_eq!(model.joints.len(), 18);
        assert_joints(&model, JIN_JOINTS);
        // Jin's own tree (not the spec's): hips under the root, shoulders and vl5 under sacroiliac.
        let parent = |name: &str| {
            let j = model.joints.iter().find(|j| j.name == name).unwrap();
            model.joints[j.parent.unwrap()].name.as_str()
        };
        assert_eq!(parent("l_hip"), "humanoid_root");
        assert_eq!(parent("l_shoulder"), "sacroiliac");
        assert_eq!(parent("vl5"), "sacroiliac");
        // `<HAnimJoint DEF='hanim_humanoid_root'` is line 37, indented six spaces.
        assert_eq!(model.joints[0].pos, at(37, 7));
        let l_hip = model.joints.iter().find(|j| j.name == "l_hip").unwrap();
        assert_eq!(l_hip.pos, at(52, 9));
    }

    #[test]
    fn loa3_loads_all_94_joints() {
        let text = read(LOA3);
        let model = parse_x3d(&text).unwrap();
        assert_eq!(model.name, "humanoid");
        assert_eq!(model.joints.len(), 94);
        assert_joints(&model, LOA3_JOINTS);
        assert_eq!(model.joints[0].pos, at(47, 7));
    }

    #[test]
    fn positions_match_roxmltree() {
        for path in [JIN, LOA3] {
            let text = read(path);
            let doc = Document::parse_with_options(
                &text,
                ParsingOptions { allow_dtd: true, ..ParsingOptions::default() },
            )
            .unwrap();
            let lines = LineIndex::new(&text);
            for node in doc.descendants().filter(|n| n.has_tag_name("HAnimJoint")) {
                let p = doc.text_pos_at(node.range().start);
                assert_eq!(lines.pos(node.range().start), at(p.row, p.col));
            }
        }
        // Columns count characters, not bytes.
        let lines = LineIndex::new("ab\nčř<x");
        assert_eq!(lines.pos("ab\nčř".len()), at(2, 3));
        assert_eq!(lines.pos(999), at(2, 5)); // clamped to the end
    }

    #[test]
    fn transforms_of_humanoid_joints_and_intermediate_transforms() {
        // Outer Transform (0 0 1) · humanoid translation (1 0 0) · scale 2: p ↦ (1 0 1) + 2p.
        // root: centre (0 1 0) → (1 2 1). Its rotation, a quarter turn about +Y about its centre,
        // carries the child: (1 1 0) + Transform (0.5 0 0) = (1.5 1 0), (1.5 0 0) from the
        // root's centre → (0 0 −1.5), so (0 1 −1.5) in the humanoid, (1 2 −2) in the world.
        let text = "<X3D><Scene><Transform translation='0 0 1'>\n\
            <HAnimHumanoid name='t' translation='1 0 0' scale='2,2,2'>\n\
              <HAnimJoint DEF='hanim_root' center='0 1 0' rotation='0 1 0 1.5707963267948966' containerField='skeleton'>\n\
                <HAnimSegment name='s'><Transform translation='0.5 0 0'>\n\
                  <HAnimJoint name='child' center='1 1 0'/>\n\
                </Transform></HAnimSegment>\n\
              </HAnimJoint>\n\
            </HAnimHumanoid></Transform></Scene></X3D>";
        let model = parse_x3d(text).unwrap();
        assert_joints(&model, &[("root", None, [1.0, 2.0, 1.0]), ("child", Some("root"), [1.0, 2.0, -2.0])]);
    }

    #[test]
    fn scale_orientation_and_centre_on_a_parent_joint() {
        // Parent centre (1 0 0), scale (1 3 1) along axes turned a quarter about +Z: the stretch
        // is along X, about x = 1. Child centre (2 0.5 0) → (1 + 3·1, 0.5, 0) = (4 0.5 0).
        let text = doc(
            "<HAnimJoint name='p' center='1 0 0' scale='1 3 1' scaleOrientation='0 0 1 1.5707963267948966'>\n\
             <HAnimJoint name='c' center='2 0.5 0' translation='0 0 0'/></HAnimJoint>",
        );
        let model = parse_x3d(&text).unwrap();
        assert_joints(&model, &[("p", None, [1.0, 0.0, 0.0]), ("c", Some("p"), [4.0, 0.5, 0.0])]);
    }

    #[test]
    fn use_in_the_skeleton_resolves_to_the_def() {
        // The joint is DEF'd in the flat `joints` list and placed by USE: it is `a`, under `r`,
        // and its position is the DEF's.
        let text = doc("<HAnimJoint DEF='a' name='a' center='0 1 0' containerField='joints'/>\n\
             <HAnimJoint DEF='r' name='r' containerField='skeleton'><HAnimJoint USE='a'/></HAnimJoint>\n\
             <HAnimJoint USE='r' containerField='joints'/>");
        let model = parse_x3d(&text).unwrap();
        assert_joints(&model, &[("r", None, [0.0; 3]), ("a", Some("r"), [0.0, 1.0, 0.0])]);
        assert_eq!(model.joints[1].pos, at(3, 1));
    }

    #[test]
    fn missing_name_falls_back_to_def() {
        let text = doc("<HAnimJoint DEF='hanim_l_hip' name=''><HAnimJoint DEF='knee'/></HAnimJoint>");
        let model = parse_x3d(&text).unwrap();
        let names: Vec<_> = model.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["l_hip", "knee"]);
        assert_eq!(
            error(&doc("<HAnimJoint center='0 0 0'/>")),
            ("Invalid", at(3, 1), "HAnimJoint has neither a name nor a DEF".into())
        );
    }

    #[test]
    fn truncated_xml_is_a_syntax_error_at_the_end() {
        let (kind, pos, message) =
            error("<X3D><Scene>\n<HAnimHumanoid name='h'>\n  <HAnimJoint name='r'/>\n");
        assert_eq!((kind, pos), ("Syntax", at(4, 1)), "{message}");
        assert_eq!(message, "the text ends before the root element is closed");
        // Cut inside an attribute value: the end of the text, just after the 21st character.
        let (kind, pos, message) = error("<X3D><Scene>\n<HAnimHumanoid name='h'>\n  <HAnimJoint name='r");
        assert_eq!((kind, pos), ("Syntax", at(3, 22)), "{message}");
    }

    #[test]
    fn mismatched_tag_is_a_syntax_error_where_roxmltree_says() {
        let (kind, pos, message) = error("<X3D><Scene>\n</X3D>");
        assert_eq!((kind, pos), ("Syntax", at(2, 1)));
        assert_eq!(message, "expected 'Scene' tag, not 'X3D'");
    }

    #[test]
    fn non_number_in_center() {
        assert_eq!(
            error(&doc("<HAnimJoint name='r'\n  center='0 1.2.3 0'/>")),
            ("Invalid", at(4, 3), "center of HAnimJoint: '1.2.3' is not a number".into())
        );
        // Rust would take "inf"; X3D does not.
        let (kind, pos, _) = error(&doc("<HAnimJoint name='r' center='inf 0 0'/>"));
        assert_eq!((kind, pos), ("Invalid", at(3, 22)));
    }

    #[test]
    fn two_element_center() {
        assert_eq!(
            error(&doc("  <HAnimJoint name='r' center='0 1'/>")),
            ("Invalid", at(3, 24), "center of HAnimJoint: expected 3 numbers, found 2".into())
        );
    }

    #[test]
    fn bad_field_of_an_intermediate_transform() {
        let text = doc(
            "<HAnimJoint name='r'><Transform rotation='0 0 0 1'>\n<HAnimJoint name='c'/></Transform></HAnimJoint>",
        );
        assert_eq!(
            error(&text),
            (
                "Invalid",
                at(3, 33),
                "rotation of Transform: the rotation axis is zero but the angle is 1".into()
            )
        );
        // A Transform with no joint below it is not read at all.
        let text = doc("<HAnimJoint name='r'><Transform rotation='0 0 0 1'/></HAnimJoint>");
        assert_eq!(parse_x3d(&text).unwrap().joints.len(), 1);
    }

    #[test]
    fn use_of_undefined_def_in_the_joints_list() {
        assert_eq!(
            error(&doc("<HAnimJoint DEF='r' name='r'/>\n  <HAnimJoint USE='nope' containerField='joints'/>")),
            ("Invalid", at(4, 3), "USE 'nope' refers to no DEF before it".into())
        );
    }

    #[test]
    fn use_of_a_later_def_or_of_its_own_def() {
        let (kind, pos, _) =
            error(&doc("<HAnimJoint name='r'><HAnimJoint USE='x'/></HAnimJoint>\n<Group DEF='x'/>"));
        assert_eq!((kind, pos), ("Invalid", at(3, 22)));
        assert_eq!(
            error(&doc("<HAnimJoint DEF='r' name='r'><HAnimJoint USE='r'/></HAnimJoint>")),
            ("Invalid", at(3, 30), "USE 'r' is inside its own DEF".into())
        );
        assert_eq!(
            error(&doc("<Group DEF='g'/><HAnimJoint name='r'><HAnimJoint USE='g'/></HAnimJoint>")),
            ("Invalid", at(3, 38), "USE 'g' on a HAnimJoint refers to a Group (DEF at 3:1)".into())
        );
    }

    #[test]
    fn duplicate_joint_name() {
        assert_eq!(
            error(&doc(
                "<HAnimJoint name='r'>\n  <HAnimJoint name='a'/>\n  <HAnimJoint name='a'/>\n</HAnimJoint>"
            )),
            ("Invalid", at(5, 3), "two joints are named 'a', the other at 4:3".into())
        );
    }

    #[test]
    fn joint_placed_twice() {
        assert_eq!(
            error(&doc(
                "<HAnimJoint name='r'>\n  <HAnimJoint DEF='a' name='a'/>\n  <Group><HAnimJoint USE='a'/></Group>\n</HAnimJoint>"
            )),
            (
                "Invalid",
                at(5, 10),
                "joint 'a' (DEF at 4:3) is placed twice in the skeleton, first at 4:3".into()
            )
        );
    }

    #[test]
    fn no_humanoid_or_no_joints() {
        let (kind, pos, _) = error("<X3D>\n<Scene><Group/></Scene></X3D>");
        assert_eq!((kind, pos), ("NoHumanoid", at(1, 1)));
        let (kind, pos, message) = error("<X3D><Scene>\n<ProtoInstance name='Humanoid'/></Scene></X3D>");
        assert_eq!((kind, pos), ("NoHumanoid", at(2, 1)), "{message}");
        let (kind, pos, _) = error(&doc("<HAnimSegment name='s'/>"));
        assert_eq!((kind, pos), ("NoHumanoid", at(2, 1)));
    }

    #[test]
    fn deep_nesting_is_reported_not_overflowed() {
        let mut body = String::from("<HAnimJoint name='r'>");
        body.push_str(&"<Group>".repeat(5000));
        body.push_str("<HAnimJoint name='c'/>");
        body.push_str(&"</Group>".repeat(5000));
        body.push_str("</HAnimJoint>");
        let (kind, _, message) = error(&doc(&body));
        assert_eq!((kind, message.as_str()), ("Invalid", "nesting deeper than 256 elements"));
    }

    #[test]
    fn exponential_use_fan_out_stays_cheap() {
        // g1 holds two USEs of g0, g2 two of g1, … : 2^60 paths, no joints. Memoised, it is instant.
        let mut body = String::from("<Group DEF='g0'/>");
        for i in 1..=60 {
            body.push_str(&format!(
                "<Group DEF='g{i}'><Group USE='g{0}'/><Group USE='g{0}'/></Group>",
                i - 1
            ));
        }
        let text = doc(&format!("<HAnimJoint name='r'><Group>{body}</Group></HAnimJoint>"));
        assert_eq!(parse_x3d(&text).unwrap().joints.len(), 1);
    }

    /// An LOA-1 humanoid in a few kilobytes, with what the real files have (segments with
    /// geometry, DEF and USE, a site, comments, both quote styles): small enough that every one
    /// of its prefixes is parsed (the real files' prefixes are sampled below).
    fn small_humanoid() -> String {
        fn joint(j: Joint, out: &mut String) {
            let c = j.default_center();
            out.push_str(&format!(
                "<HAnimJoint DEF=\"hanim_{0}\" name='{0}' center='{1} {2} {3}'>\n",
                j.name(),
                c.x,
                c.y,
                c.z
            ));
            out.push_str(&format!(
                "<HAnimSegment name='{}'><Shape USE='bone'/></HAnimSegment>\n",
                j.segment().name()
            ));
            for child in Joint::ALL.into_iter().filter(|c| c.standard_parent() == Some(j)) {
                joint(child, out);
            }
            out.push_str("</HAnimJoint>\n");
        }
        let mut body = String::from("<!-- a bone shape, used by every segment -->\n");
        body.push_str("<Shape DEF='bone'><Box size='0.02 0.1 0.02'/></Shape>\n");
        joint(Joint::HumanoidRoot, &mut body);
        body.push_str("<HAnimSite name='l_hand_tip' translation='0.2 0.8 0'/>\n");
        doc(&body)
    }

    #[test]
    fn no_panic_on_any_prefix() {
        let text = small_humanoid();
        // The whole document loads: the prefixes end in a real humanoid, not in an error.
        assert_eq!(parse_x3d(&text).unwrap().joints.len(), JOINT_COUNT);
        every_prefix(&text, parse_x3d);
    }

    /// Every 89th prefix, and every one of the last 512 (only those can be well-formed XML:
    /// `</HAnimHumanoid></Scene></X3D>` and the loader's own code run there).
    #[test]
    fn no_panic_on_sampled_prefixes() {
        for path in [JIN, LOA3] {
            let text = read(path);
            let tail = text.len().saturating_sub(512);
            let ends = (0..tail).step_by(89).chain(tail..=text.len());
            for end in ends.filter(|&e| text.is_char_boundary(e)) {
                let prefix = &text[..end];
                let result = std::panic::catch_unwind(|| parse_x3d(prefix));
                assert!(result.is_ok(), "panicked on the first {end} bytes of {path}");
            }
        }
    }

    #[test]
    fn no_panic_on_random_mutations() {
        for (seed, path) in [(0x9E37_79B9_7F4A_7C15, JIN), (0xD1B5_4A32_D192_ED03, LOA3)] {
            let text = read(path);
            let loaded = mutations(&text, &lines_with(&text, "HAnim"), seed, 1500, parse_x3d);
            // Enough mutants get past the XML parser to exercise the loader itself.
            eprintln!("{path}: {loaded} of 1500 mutants loaded");
            assert!(loaded > 150, "only {loaded} of 1500 mutants loaded");
        }
    }

    /// Per `HAnimSegment` of the file, counted from its text alone (no XML parser): its name,
    /// the triangles of its `coordIndex` polygons (a polygon of n vertices is n − 2) and the
    /// points of its `Coordinate`.
    fn independent_segment_counts(text: &str) -> Vec<(String, usize, usize)> {
        let quoted = |chunk: &str, key: &str| -> Option<String> {
            let start = chunk.find(key)? + key.len();
            Some(chunk[start..start + chunk[start..].find('\'')?].to_string())
        };
        let mut out = Vec::new();
        for chunk in text.split("<HAnimSegment ").skip(1) {
            let chunk = &chunk[..chunk.find("</HAnimSegment>").unwrap_or(chunk.len())];
            if chunk.starts_with("USE=") {
                continue;
            }
            let name = quoted(chunk, "name='").unwrap();
            let index = quoted(chunk, "coordIndex='").unwrap_or_default();
            let triangles: usize =
                index.split("-1").map(|polygon| polygon.split_whitespace().count().saturating_sub(2)).sum();
            let points = quoted(chunk, "<Coordinate point='").unwrap_or_default().split_whitespace().count();
            assert_eq!(points % 3, 0, "{name}");
            out.push((name, triangles, points / 3));
        }
        out
    }

    /// Distance from `p` to the segment `a`–`b`, and to the line through them.
    fn distances(a: DVec3, b: DVec3, p: DVec3) -> (f64, f64) {
        let d = b - a;
        let t = (p - a).dot(d) / d.length_squared();
        ((a + d * t.clamp(0.0, 1.0) - p).length(), (a + d * t - p).length())
    }

    #[test]
    fn jin_segment_geometry_is_in_the_humanoid_frame() {
        let text = read(JIN);
        let model = parse_x3d(&text).unwrap();
        let expected = independent_segment_counts(&text);
        assert_eq!(expected.len(), 18);
        let got: Vec<(String, usize, usize)> =
            model.segments.iter().map(|s| (s.name.clone(), s.triangles.len(), s.vertices.len())).collect();
        assert_eq!(got, expected);
        // Each segment hangs from the joint it is nested in; `l_thigh` is DEF'd on line 53.
        let thigh = model.segments.iter().find(|s| s.name == "l_thigh").unwrap();
        assert_eq!((thigh.joint_name.as_str(), thigh.pos), ("l_hip", at(53, 11)));
        assert_eq!(model.joints[thigh.joint].name, "l_hip");
        assert_eq!(model.segments.iter().find(|s| s.name == "skull").unwrap().joint_name, "skullbase");
        // In metres, through the humanoid's scale 0.0225 and the segment Transform: every
        // vertex of the thigh lies within 0.106 m of the hip–knee line and within 0.148 m of the
        // hip–knee segment (its top reaches 0.13 m above the hip). Unscaled, the vertices would
        // be tens of metres away; without the Transform, around the feet.
        let centre = |name: &str| model.joints.iter().find(|j| j.name == name).unwrap().center;
        let (hip, knee) = (centre("l_hip"), centre("l_knee"));
        for &v in &thigh.vertices {
            let (to_segment, to_line) = distances(hip, knee, v);
            assert!(to_segment < 0.15 && to_line < 0.11, "{v}: {to_segment} m, {to_line} m");
        }
        let (lo, hi) =
            thigh.vertices.iter().fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v.y), hi.max(v.y)));
        assert!((lo - 0.3577).abs() < 1e-3 && (hi - 0.8494).abs() < 1e-3, "{lo} {hi}");
        // The first Coordinate point of the thigh, by hand: (2.96 + 4.207, 3.738 + 32.02,
        // 0 − 0.8155) × 0.0225.
        let first = DVec3::new(7.167, 35.758, -0.8155) * 0.0225;
        assert!((thigh.vertices[0] - first).length() < 1e-12, "{}", thigh.vertices[0]);
        // Counter-clockwise seen from outside: the thigh's triangles face away from its axis.
        let outward = thigh
            .triangles
            .iter()
            .filter(|t| {
                let [a, b, c] = t.map(|i| thigh.vertices[i as usize]);
                let n = (b - a).cross(c - a);
                let centre = (a + b + c) / 3.0;
                let axis_point =
                    hip + (knee - hip) * ((centre - hip).dot(knee - hip) / (knee - hip).length_squared());
                n.dot(centre - axis_point) > 0.0
            })
            .count();
        assert!(outward * 10 > thigh.triangles.len() * 8, "{outward} of {}", thigh.triangles.len());
    }

    /// A humanoid (scale 2) whose root joint turns a quarter about +Y about its centre (0 1 0),
    /// so a point p of the root's children is at 2·(c + Ry(p − c)), Ry(x y z) = (z y −x).
    fn geometry_doc(segment: &str) -> String {
        format!(
            "<X3D><Scene>\n<HAnimHumanoid name='h' scale='2 2 2'>\n\
             <HAnimJoint name='r' center='0 1 0' rotation='0 1 0 1.5707963267948966' containerField='skeleton'>\n\
             {segment}\n</HAnimJoint>\n</HAnimHumanoid>\n</Scene></X3D>\n"
        )
    }

    #[test]
    fn segment_geometry_through_nested_transforms_and_use() {
        // Segment `s` holds, through a Transform (translation (1 0 0), a quarter turn about +Z:
        // (x y z) ↦ (1 − y, x, z)) and a Group, a Shape with a quad and a triangle (3 triangles);
        // a USE of that Shape under a Transform (0 0 5); and an IndexedTriangleSet (clockwise)
        // on a USE of the Coordinate. By hand, the point (1 0 0) of the first Shape: → (1 1 0)
        // → p − c = (1 0 0) → Ry (0 0 −1) → + c (0 1 −1) → ×2 (0 2 −2); its (0 0 0) → (1 0 0)
        // → (1 −1 0) → (0 −1 −1) → (0 0 −1) → (0 0 −2). In the USE: (0 0 0) → (0 0 5) →
        // (0 −1 5) → (5 −1 0) → (5 0 0) → (10 0 0).
        let text = geometry_doc(
            "<HAnimSegment name='s'>\n\
               <Transform translation='1 0 0' rotation='0 0 1 1.5707963267948966'><Group>\n\
                 <Shape DEF='quad'><Appearance/><IndexedFaceSet coordIndex='0 1 2 3 -1 0 2 4'>\n\
                   <Coordinate DEF='pts' point='0 0 0, 1 0 0, 1 1 0, 0 1 0, 0 0 1'/></IndexedFaceSet></Shape>\n\
               </Group></Transform>\n\
               <Transform translation='0 0 5'><Shape USE='quad'/></Transform>\n\
               <Shape><IndexedTriangleSet index='0 1 2' ccw='false'><Coordinate USE='pts'/></IndexedTriangleSet></Shape>\n\
               <Transform rotation='0 0 0 1'/>\n\
               <Shape><Box/></Shape>\n\
             </HAnimSegment>\n\
             <HAnimJoint name='c' center='0 2 0'><HAnimSegment DEF='hanim_c_seg'>\n\
               <Shape><TriangleSet><Coordinate point='0 0 0 1 0 0 0 1 0'/></TriangleSet></Shape>\n\
             </HAnimSegment></HAnimJoint>",
        );
        let model = parse_x3d(&text).unwrap();
        assert_eq!(model.segments.len(), 2);
        let s = &model.segments[0];
        assert_eq!((s.name.as_str(), s.joint, s.joint_name.as_str(), s.pos), ("s", 0, "r", at(4, 1)));
        assert_eq!(s.vertices.len(), 15);
        let near = |a: DVec3, b: [f64; 3]| (a - DVec3::from(b)).length() < 1e-12;
        assert!(near(s.vertices[0], [0.0, 0.0, -2.0]), "{}", s.vertices[0]);
        assert!(near(s.vertices[1], [0.0, 2.0, -2.0]), "{}", s.vertices[1]);
        assert!(near(s.vertices[5], [10.0, 0.0, 0.0]), "{}", s.vertices[5]);
        // The segment frame's (0 0 0) of the last Shape: → (0 −1 0) → (0 −1 0) → (0 0 0).
        assert!(near(s.vertices[10], [0.0, 0.0, 0.0]), "{}", s.vertices[10]);
        // Polygons fan from their first vertex; the clockwise triangle is turned over.
        assert_eq!(
            s.triangles,
            [[0, 1, 2], [0, 2, 3], [0, 2, 4], [5, 6, 7], [5, 7, 8], [5, 7, 9], [10, 12, 11]]
        );
        // The child joint's segment (named by its DEF): (1 0 0) is in the root's frame →
        // (1 −1 0) → (0 −1 −1) → (0 0 −1) → (0 0 −2).
        let c = &model.segments[1];
        assert_eq!(
            (c.name.as_str(), c.joint_name.as_str(), c.triangles.as_slice()),
            ("c_seg", "c", &[[0, 1, 2]][..])
        );
        assert!(near(c.vertices[1], [0.0, 0.0, -2.0]), "{}", c.vertices[1]);
    }

    #[test]
    fn malformed_segment_geometry_is_reported_where_it_is() {
        // An index past the three points: at the `7`, naming the segment.
        let text = doc("<HAnimJoint name='r'><HAnimSegment name='s'><Shape>\n\
             <IndexedFaceSet coordIndex='0 1 2 -1\n  0 7 1'><Coordinate point='0 0 0 1 0 0 0 1 0'/></IndexedFaceSet>\n\
             </Shape></HAnimSegment></HAnimJoint>");
        assert_eq!(
            fault(&text),
            (
                "Invalid",
                at(5, 5),
                "segment 's', IndexedFaceSet: coordIndex[5] = 7 is out of range: there are 3 points".into()
            )
        );
        // In a USE'd geometry node, at its DEF.
        let text = doc("<HAnimJoint name='r'><HAnimSegment name='a'/><HAnimSegment name='s'><Shape>\n\
             <IndexedTriangleSet DEF='g' index='0 1 -3'><Coordinate point='0 0 0 1 0 0 0 1 0'/></IndexedTriangleSet>\n\
             </Shape><Shape><IndexedTriangleSet USE='g'/></Shape></HAnimSegment></HAnimJoint>");
        assert_eq!(
            fault(&text),
            (
                "Invalid",
                at(4, 40),
                "segment 's', IndexedTriangleSet: index[2] = -3 is not a vertex index".into()
            )
        );
        let (kind, pos, message) = fault(&doc(
            "<HAnimJoint name='r'><HAnimSegment name='s'><Shape><IndexedTriangleSet index='0 1 2 1'>\n\
             <Coordinate point='0 0 0 1 0 0 0 1 0'/></IndexedTriangleSet></Shape></HAnimSegment></HAnimJoint>",
        ));
        assert_eq!((kind, pos), ("Invalid", at(3, 72)), "{message}");
        assert!(message.contains("index has 4 values, not a multiple of 3"), "{message}");
        // Odd coordinate counts and non-numbers.
        assert_eq!(
            fault(&doc(
                "<HAnimJoint name='r'><HAnimSegment name='s'><Shape><IndexedFaceSet coordIndex='0 1 2'>\n\
                 <Coordinate point='0 0 0 1 0 0 0 1'/></IndexedFaceSet></Shape></HAnimSegment></HAnimJoint>"
            )),
            ("Invalid", at(4, 13), "point of Coordinate: 8 numbers, not a multiple of 3".into())
        );
        assert_eq!(
            fault(&doc(
                "<HAnimJoint name='r'><HAnimSegment name='s'><Shape><IndexedFaceSet coordIndex='0 1 2.5'>\n\
                 <Coordinate point='0 0 0 1 0 0 0 1 0'/></IndexedFaceSet></Shape></HAnimSegment></HAnimJoint>"
            )),
            ("Invalid", at(3, 84), "coordIndex of IndexedFaceSet: '2.5' is not a 32-bit integer".into())
        );
        // A bad transform above a shape is read; one above no shape is not.
        let (kind, pos, _) = fault(&doc(
            "<HAnimJoint name='r'><HAnimSegment name='s'><Transform scale='1 1'><Shape>\n\
             <TriangleSet><Coordinate point='0 0 0 1 0 0 0 1 0'/></TriangleSet></Shape></Transform></HAnimSegment></HAnimJoint>",
        ));
        assert_eq!((kind, pos), ("Invalid", at(3, 56)));
    }

    #[test]
    fn exponential_use_fan_out_of_shapes_is_bounded() {
        // 2^40 placements of one triangle: the geometry budget stops it.
        let mut body = String::from(
            "<Group DEF='g0'><Shape><TriangleSet><Coordinate point='0 0 0 1 0 0 0 1 0'/></TriangleSet></Shape></Group>",
        );
        for i in 1..=40 {
            body.push_str(&format!(
                "<Group DEF='g{i}'><Group USE='g{0}'/><Group USE='g{0}'/></Group>",
                i - 1
            ));
        }
        let text =
            doc(&format!("<HAnimJoint name='r'><HAnimSegment name='s'>{body}</HAnimSegment></HAnimJoint>"));
        let (kind, _, message) = fault(&text);
        assert_eq!(kind, "Invalid");
        assert!(message.starts_with("segment geometry exceeds"), "{message}");
    }
}
