//! From the syntax tree to the model: the first humanoid (in pre-order), its joint tree with
//! world-space centres (through the transforms of humanoids, joints, sites and `Transform`s),
//! and each segment's triangle geometry from the `Shape`s below it.

use std::collections::HashMap;

use glam::{DAffine3, DQuat, DVec3};

use super::MAX_DEPTH;
use super::ast::{Ast, Field, Kind, Node, NodeRef, Value};
use super::lexer::{NumKind, Tok, Token};
use super::parser::{Parsed, Parser};
use super::proto::{Base, FieldType};
use crate::skeleton::geometry::{
    Collected, GeometryKind, MAX_GEOMETRY_WORK, NODE_WORK, too_much_geometry, triangles,
};
use crate::skeleton::model::{GeometryError, ModelError, ModelJoint, ModelSegment, SourcePos};
use crate::skeleton::transform::{TransformFields, rotation_from_axis_angle};

pub(super) struct Walk<'a, 't> {
    pub(super) ast: &'a Ast<'t>,
    /// The tokens, to find a value's position inside a field.
    pub(super) tokens: &'a [Token<'t>],
    pub(super) joints: Vec<ModelJoint>,
    pub(super) segments: Vec<ModelSegment>,
    /// The first fault in a segment's geometry (the rest of the geometry is then not read).
    pub(super) geometry_error: Option<GeometryError>,
    /// Vertices and geometry nodes collected so far (bounded by `MAX_GEOMETRY_WORK`).
    pub(super) work: usize,
    /// Joint node → where it was placed in the skeleton.
    pub(super) placed: HashMap<usize, SourcePos>,
    /// Joint name → the joint's position.
    pub(super) names: HashMap<String, SourcePos>,
}

impl<'a, 't> Walk<'a, 't> {
    /// The first humanoid in pre-order below `nodes`, with its world matrix (its own included).
    pub(super) fn find_humanoid(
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
    pub(super) fn visit(
        &mut self,
        r: NodeRef,
        world: DAffine3,
        parent: Option<usize>,
        depth: usize,
    ) -> Parsed<()> {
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
