//! A humanoid with resolved names: every joint of a model file (or the built-in body), its
//! canonical HAnim 2.0 name and whether it belongs to LOA-1.

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::loa1::{Joint, Segment};
use super::model::{
    GeometryError, ModelError, ModelFile, ModelFileError, ModelJoint, ModelSegment, SourcePos,
    load_model_file,
};
use super::names;

/// Where a skeleton came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SkeletonSource {
    /// The built-in LOA-1 body from the HAnim 2.0 default joint centres.
    Builtin,
    /// A model file.
    File(PathBuf),
}

/// One joint of a skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonJoint {
    /// As spelled in the source.
    pub name: String,
    /// Canonical HAnim 2.0 name, when the name is a known joint name or alias.
    pub canonical: Option<&'static str>,
    /// Index of the parent in [`Skeleton::joints`].
    pub parent: Option<usize>,
    /// World centre at rest, metres.
    pub center: DVec3,
    /// The LOA-1 joint this is, if any.
    pub loa1: Option<Joint>,
    /// Position in the source file (0:0 for the built-in body).
    pub pos: SourcePos,
}

impl SkeletonJoint {
    /// The canonical name when known, else the name as spelled.
    #[must_use]
    pub fn display_name(&self) -> &str {
        self.canonical.unwrap_or(&self.name)
    }
}

/// A humanoid's joints with resolved names, parents first.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    /// The humanoid's name from the model file (may be empty; `builtin LOA-1` for the built-in body).
    pub name: String,
    /// Where the skeleton was read from.
    pub source: SkeletonSource,
    /// Every joint of the model, LOA-1 or not, parents before children.
    pub joints: Vec<SkeletonJoint>,
    /// The model file's segments that carry triangle geometry (humanoid frame at rest); their
    /// `joint` indexes [`Skeleton::joints`]. Empty for the built-in body.
    pub segments: Vec<ModelSegment>,
    /// A fault in the model's segment geometry (then `segments` is empty): reported only when
    /// the meshes are asked for.
    pub geometry_error: Option<GeometryError>,
}

/// The surface of one LOA-1 body segment merged from the model's segments that move with it
/// (humanoid frame at rest, counter-clockwise triangles).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentGeometry {
    /// The LOA-1 segment this surface moves with.
    pub segment: Segment,
    /// The model segments merged into it, as named in the file, in file order.
    pub parts: Vec<String>,
    /// Vertex positions in metres, in the humanoid frame at rest.
    pub vertices: Vec<DVec3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
}

impl Skeleton {
    /// The built-in LOA-1 body: the 18 LOA-1 joints at the HAnim 2.0 default centres, in the
    /// standard LOA-1 tree.
    #[must_use]
    pub fn builtin() -> Skeleton {
        let joints = Joint::ALL
            .into_iter()
            .map(|j| SkeletonJoint {
                name: j.name().to_owned(),
                canonical: Some(j.name()),
                parent: j.standard_parent().map(Joint::index),
                center: j.default_center(),
                loa1: Some(j),
                pos: SourcePos::default(),
            })
            .collect();
        Skeleton {
            name: "builtin LOA-1".to_owned(),
            source: SkeletonSource::Builtin,
            joints,
            segments: Vec::new(),
            geometry_error: None,
        }
    }

    /// Loads a model file and resolves its joint names.
    pub fn from_file(path: &Path) -> Result<Skeleton, ModelFileError> {
        let model = load_model_file(path)?;
        Skeleton::from_model(model, SkeletonSource::File(path.to_path_buf()))
            .map_err(|err| ModelFileError { path: path.to_path_buf(), err })
    }

    /// Resolves the names of a parsed model. Two joints that name the same H-Anim joint (say
    /// `l_ankle` and `l_talocrural`) are an error.
    pub fn from_model(model: ModelFile, source: SkeletonSource) -> Result<Skeleton, ModelError> {
        let mut joints: Vec<SkeletonJoint> = Vec::with_capacity(model.joints.len());
        for ModelJoint { name, parent, center, pos } in model.joints {
            let canonical = names::canonical(&name);
            if let Some(c) = canonical
                && let Some(prev) = joints.iter().find(|j| j.canonical == Some(c))
            {
                return Err(ModelError::Invalid {
                    pos,
                    message: format!(
                        "joint `{name}` is the same H-Anim joint ({c}) as `{}` at {}",
                        prev.name, prev.pos
                    ),
                });
            }
            let loa1 = canonical.and_then(Joint::from_canonical);
            joints.push(SkeletonJoint { name, canonical, parent, center, loa1, pos });
        }
        Ok(Skeleton {
            name: model.name,
            source,
            joints,
            segments: model.segments,
            geometry_error: model.geometry_error,
        })
    }

    /// The same skeleton with every centre and segment vertex multiplied by `factor` (about the
    /// origin).
    #[must_use]
    pub fn scaled(mut self, factor: f64) -> Skeleton {
        if factor != 1.0 {
            for j in &mut self.joints {
                j.center *= factor;
            }
            for s in &mut self.segments {
                for v in &mut s.vertices {
                    *v *= factor;
                }
            }
        }
        self
    }

    /// The LOA-1 body segment a model segment moves with: that of its joint when the joint is
    /// an LOA-1 joint, else that of the joint's nearest LOA-1 ancestor (so finger segments join
    /// the hand, an `l1` segment on `vl1` the segment of the LOA-1 joint above `vl1`, since
    /// joints that are not LOA-1 stay at rest).
    #[must_use]
    pub fn loa1_segment(&self, segment: &ModelSegment) -> Option<Segment> {
        let joint = self.joints.get(segment.joint)?;
        joint.loa1.or_else(|| self.loa1_ancestor(segment.joint)).map(Joint::segment)
    }

    /// The model's segment geometry merged per LOA-1 body segment (see
    /// [`Skeleton::loa1_segment`]), in [`Segment::ALL`] order; segments without geometry are
    /// left out.
    #[must_use]
    pub fn segment_geometry(&self) -> Vec<SegmentGeometry> {
        let mut merged: Vec<Option<SegmentGeometry>> = Segment::ALL.iter().map(|_| None).collect();
        for part in &self.segments {
            let Some(segment) = self.loa1_segment(part) else { continue };
            let m = merged[segment.index()].get_or_insert_with(|| SegmentGeometry {
                segment,
                parts: Vec::new(),
                vertices: Vec::new(),
                triangles: Vec::new(),
            });
            // The loaders bound a model's geometry far below 2³² vertices.
            let offset = u32::try_from(m.vertices.len()).expect("fewer than 2³² vertices");
            m.parts.push(part.name.clone());
            m.vertices.extend_from_slice(&part.vertices);
            m.triangles.extend(part.triangles.iter().map(|t| t.map(|i| i + offset)));
        }
        merged.into_iter().flatten().collect()
    }

    /// The joint of this skeleton that is the given LOA-1 joint.
    #[must_use]
    pub fn find(&self, joint: Joint) -> Option<&SkeletonJoint> {
        self.joints.iter().find(|j| j.loa1 == Some(joint))
    }

    /// The LOA-1 joints this skeleton lacks.
    #[must_use]
    pub fn missing_loa1(&self) -> Vec<Joint> {
        Joint::ALL.into_iter().filter(|&j| self.find(j).is_none()).collect()
    }

    /// The nearest ancestor of joint `index` that is an LOA-1 joint.
    #[must_use]
    pub fn loa1_ancestor(&self, index: usize) -> Option<Joint> {
        let mut up = self.joints[index].parent;
        while let Some(p) = up {
            if let Some(j) = self.joints[p].loa1 {
                return Some(j);
            }
            up = self.joints[p].parent;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::model::ModelFormat;

    fn joint(name: &str, parent: Option<usize>, y: f64) -> ModelJoint {
        ModelJoint {
            name: name.to_owned(),
            parent,
            center: DVec3::new(0.0, y, 0.0),
            pos: SourcePos { line: 3, column: 7 },
        }
    }

    #[test]
    fn builtin_has_the_18_loa1_joints_at_default_centres() {
        let s = Skeleton::builtin();
        assert_eq!(s.joints.len(), 18);
        assert!(s.missing_loa1().is_empty());
        let ankle = s.find(Joint::LTalocrural).unwrap();
        assert_eq!(ankle.center, DVec3::new(0.1101, 0.0656, -0.0736));
        assert_eq!(s.joints[ankle.parent.unwrap()].loa1, Some(Joint::LKnee));
    }

    #[test]
    fn aliases_and_extra_joints_are_resolved_and_kept() {
        let model = ModelFile {
            name: "m".into(),
            format: ModelFormat::Vrml97,
            joints: vec![
                joint("HumanoidRoot", None, 0.8),
                joint("vl1", Some(0), 1.0),
                joint("l_shoulder", Some(1), 1.4),
                joint("my_prop", Some(2), 1.3),
            ],
            segments: Vec::new(),
            geometry_error: None,
        };
        let s = Skeleton::from_model(model, SkeletonSource::Builtin).unwrap();
        assert_eq!(s.joints[0].canonical, Some("humanoid_root"));
        assert_eq!(s.joints[0].loa1, Some(Joint::HumanoidRoot));
        assert_eq!(s.joints[1].canonical, Some("vl1"));
        assert_eq!(s.joints[1].loa1, None);
        assert_eq!(s.joints[3].canonical, None);
        assert_eq!(s.joints[3].display_name(), "my_prop");
        assert_eq!(s.loa1_ancestor(2), Some(Joint::HumanoidRoot));
        assert!(s.missing_loa1().contains(&Joint::Vl5));
    }

    #[test]
    fn two_spellings_of_one_joint_are_an_error() {
        let model = ModelFile {
            name: "m".into(),
            format: ModelFormat::X3d,
            joints: vec![
                joint("humanoid_root", None, 0.8),
                joint("l_ankle", Some(0), 0.1),
                joint("l_talocrural", Some(0), 0.1),
            ],
            segments: Vec::new(),
            geometry_error: None,
        };
        let err = Skeleton::from_model(model, SkeletonSource::Builtin).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("l_talocrural") && text.contains("l_ankle"), "{text}");
        assert_eq!(err.pos(), Some(SourcePos { line: 3, column: 7 }));
    }

    #[test]
    fn segments_beyond_loa1_join_their_nearest_loa1_ancestor() {
        let part = |name: &str, joint: usize, x: f64| ModelSegment {
            name: name.into(),
            joint,
            joint_name: String::new(),
            vertices: vec![DVec3::new(x, 0.0, 0.0), DVec3::new(x, 1.0, 0.0), DVec3::new(x, 0.0, 1.0)],
            triangles: vec![[0, 1, 2]],
            pos: SourcePos::default(),
        };
        let model = ModelFile {
            name: "m".into(),
            format: ModelFormat::X3d,
            joints: vec![
                joint("HumanoidRoot", None, 0.8),
                joint("vl1", Some(0), 1.0),
                joint("l_wrist", Some(1), 0.8),
                joint("l_index1", Some(2), 0.7),
                joint("l_index2", Some(3), 0.65),
            ],
            segments: vec![
                part("l1", 1, 0.0),
                part("l_hand", 2, 1.0),
                part("l_index_proximal", 3, 2.0),
                part("l_index_middle", 4, 3.0),
            ],
            geometry_error: None,
        };
        let s = Skeleton::from_model(model, SkeletonSource::Builtin).unwrap();
        let mapped: Vec<_> = s.segments.iter().map(|p| s.loa1_segment(p)).collect();
        use Segment::*;
        assert_eq!(mapped, [Some(Sacrum), Some(LHand), Some(LHand), Some(LHand)]);
        let merged = s.segment_geometry();
        assert_eq!(merged.iter().map(|g| g.segment).collect::<Vec<_>>(), [Sacrum, LHand]);
        let hand = &merged[1];
        assert_eq!(hand.parts, ["l_hand", "l_index_proximal", "l_index_middle"]);
        assert_eq!(hand.triangles, [[0, 1, 2], [3, 4, 5], [6, 7, 8]]);
        assert_eq!(hand.vertices[6], DVec3::new(3.0, 0.0, 0.0));
        // Scaling the skeleton scales the geometry with the centres.
        let half = s.scaled(0.5);
        assert_eq!(half.segments[3].vertices[1], DVec3::new(1.5, 0.5, 0.0));
    }
}
