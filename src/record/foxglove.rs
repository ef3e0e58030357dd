//! The run in Foxglove's own schemas, for its 3D panel: the body's frames on `/tf`
//! (`foxglove.FrameTransforms`, one message per sample) and what is drawn among them on
//! `/scene` (`foxglove.SceneUpdate`).
//!
//! - `/tf`: a transform per LOA-1 joint, the frame named after the joint; a joint's parent frame
//!   is its parent joint's, the root's is `world` (the humanoid frame: +Y up, metres).
//!   `world → humanoid_root` is the root's rest centre plus the sample's root translation; the
//!   others are the rest offsets from the parent. Rotations are the joints' local rotations
//!   from the sample's present positions ([`ScenePoser`]). A first transform sets `world` under
//!   `base_link`, ROS's axes (+Z up, +X the humanoid's front), as `flinch export urdf` does, so
//!   a 3D view in `base_link` shows the puppet standing.
//! - `/scene`: the body's capsules as entities locked to their joints' frames (`body/<segment>`),
//!   the hazards in `world` coloured by danger, yellow to red (`hazard/<name>`), at the start,
//!   whenever they move and every second (so a viewer that seeks finds them), and each contact
//!   within a hazard's margin as an arrow along its escape normal while it lasts
//!   (`contact/<segment>/<hazard>`, deleted when it ends).

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Point3, Pose,
    Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, Timestamp,
    TriangleListPrimitive, Vector3, scene_entity_deletion,
};
use glam::{DQuat, DVec3};

use super::sample::{ContactSample, Sample};
use super::scene::{Scene, SceneError, ScenePoser, SceneShape};
use crate::skeleton::{Frames, JOINT_COUNT, Joint};

/// The frame of the humanoid (the world the puppet stands in).
pub const WORLD_FRAME: &str = "world";
/// The Z-up frame above it.
pub const BASE_FRAME: &str = "base_link";

/// How often `/scene` repeats the body and still hazards, ns of run time.
const REPEAT_NS: u64 = 1_000_000_000;

/// The body's grey, light enough to set off the hazards' yellows and reds in greyscale too.
const BODY: Color = Color { r: 0.72, g: 0.76, b: 0.84, a: 1.0 };
/// Contacts' arrows: dark, so they read against both body and hazard.
const CONTACT: Color = Color { r: 0.1, g: 0.1, b: 0.45, a: 1.0 };

/// Builds `/tf` and `/scene` messages from samples.
pub(crate) struct Foxglove {
    scene: Scene,
    poser: ScenePoser,
    frames: Frames,
    /// Reused every sample: only numbers change.
    tf: FrameTransforms,
    /// The root's rest centre.
    root_rest: DVec3,
    /// The joints in the transforms' order (parents first), each with its offset from its
    /// parent at rest.
    joints: [(Joint, DVec3); JOINT_COUNT],
    /// When the body and the still hazards were last sent.
    last_repeat_ns: Option<u64>,
    /// Hazard offsets last sent.
    hazard_offsets: Vec<Option<DVec3>>,
    /// Contact entity ids sent with the last sample.
    contacts: Vec<String>,
}

fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX), (ns % 1_000_000_000) as u32)
}

fn v3(v: DVec3) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn quat(q: DQuat) -> Quaternion {
    Quaternion { x: q.x, y: q.y, z: q.z, w: q.w }
}

fn pose(at: DVec3, q: DQuat) -> Option<Pose> {
    Some(Pose { position: Some(v3(at)), orientation: Some(quat(q)) })
}

/// Yellow for danger 0 to red for danger 1, half transparent; darker as it gets more dangerous,
/// so the order survives greyscale.
fn danger_color(danger: f64) -> Color {
    let d = danger.clamp(0.0, 1.0);
    Color { r: 1.0 - 0.25 * d, g: 0.85 * (1.0 - d) + 0.1 * d, b: 0.2 * (1.0 - d) + 0.1 * d, a: 0.55 }
}

/// A capsule as a cylinder between `a` and `b` and a sphere at each end.
fn capsule(entity: &mut SceneEntity, a: DVec3, b: DVec3, radius_m: f64, color: Color) {
    let d = radius_m * 2.0;
    let axis = b - a;
    if axis.length() > 0.0 {
        entity.cylinders.push(CylinderPrimitive {
            pose: pose((a + b) * 0.5, DQuat::from_rotation_arc(DVec3::Z, axis.normalize())),
            size: Some(Vector3 { x: d, y: d, z: axis.length() }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(color),
        });
    }
    for end in [a, b] {
        entity.spheres.push(SpherePrimitive {
            pose: pose(end, DQuat::IDENTITY),
            size: Some(Vector3 { x: d, y: d, z: d }),
            color: Some(color),
        });
    }
}

impl Foxglove {
    pub(crate) fn new(scene: &Scene) -> Result<Foxglove, SceneError> {
        let poser = scene.poser()?;
        let body = poser.body();
        let order = *body.order();
        let joints = order.map(|j| {
            let offset = body.parent(j).map_or(DVec3::ZERO, |p| body.rest_center(j) - body.rest_center(p));
            (j, offset)
        });
        // Columns: the humanoid's +X (left), +Y (up), +Z (front) in the X-forward, Z-up frame.
        let world_in_base = DQuat::from_mat3(&glam::DMat3::from_cols(DVec3::Y, DVec3::Z, DVec3::X));
        let base = FrameTransform {
            timestamp: None,
            parent_frame_id: BASE_FRAME.to_owned(),
            child_frame_id: WORLD_FRAME.to_owned(),
            translation: Some(v3(DVec3::ZERO)),
            rotation: Some(quat(world_in_base)),
        };
        let tf = FrameTransforms {
            transforms: std::iter::once(base)
                .chain(order.iter().map(|&j| FrameTransform {
                    timestamp: None,
                    parent_frame_id: body.parent(j).map_or(WORLD_FRAME, Joint::name).to_owned(),
                    child_frame_id: j.name().to_owned(),
                    translation: None,
                    rotation: None,
                }))
                .collect(),
        };
        Ok(Foxglove {
            root_rest: body.rest_center(Joint::HumanoidRoot),
            scene: scene.clone(),
            poser,
            frames: Frames::default(),
            tf,
            joints,
            last_repeat_ns: None,
            hazard_offsets: vec![None; scene.hazards.len()],
            contacts: Vec::new(),
        })
    }

    /// The `/tf` message of a sample logged at `ns`.
    pub(crate) fn transforms(&mut self, s: &Sample, ns: u64) -> &FrameTransforms {
        let n = usize::from(s.n_servos);
        let root = DVec3::from_array(s.root_m);
        let pose = self.poser.pose(&s.present[..n], root, &mut self.frames);
        let stamp = Some(timestamp(ns));
        self.tf.transforms[0].timestamp = stamp;
        for (t, &(j, offset)) in self.tf.transforms[1..].iter_mut().zip(&self.joints) {
            let translation = if j == Joint::HumanoidRoot { self.root_rest + root } else { offset };
            t.timestamp = stamp;
            t.translation = Some(v3(translation));
            t.rotation = Some(quat(pose.get(j)));
        }
        &self.tf
    }

    /// The `/scene` update of a sample logged at `ns`, if anything is to be drawn anew.
    pub(crate) fn scene_update(&mut self, s: &Sample, ns: u64) -> Option<SceneUpdate> {
        let mut update = SceneUpdate::default();
        let stamp = Some(timestamp(ns));
        let repeat = self.last_repeat_ns.is_none_or(|last| ns >= last.saturating_add(REPEAT_NS));
        if repeat {
            self.last_repeat_ns = Some(ns);
            for seg in &self.scene.segments {
                let mut e = SceneEntity {
                    timestamp: stamp,
                    frame_id: seg.joint.clone(),
                    id: format!("body/{}", seg.name),
                    frame_locked: true,
                    ..SceneEntity::default()
                };
                capsule(&mut e, DVec3::from_array(seg.a), DVec3::from_array(seg.b), seg.radius_m, BODY);
                update.entities.push(e);
            }
        }
        let t_s = ns as f64 * 1e-9;
        for (h, last) in self.scene.hazards.iter().zip(&mut self.hazard_offsets) {
            let offset = h.offset_at(t_s);
            if !repeat && *last == Some(offset) {
                continue;
            }
            *last = Some(offset);
            let mut e = SceneEntity {
                timestamp: stamp,
                frame_id: WORLD_FRAME.to_owned(),
                id: format!("hazard/{}", h.name),
                ..SceneEntity::default()
            };
            let color = danger_color(h.danger);
            let at = |p: [f64; 3]| DVec3::from_array(p) + offset;
            match &h.shape {
                SceneShape::Sphere { center, radius_m } => {
                    let d = 2.0 * radius_m;
                    e.spheres.push(SpherePrimitive {
                        pose: pose(at(*center), DQuat::IDENTITY),
                        size: Some(Vector3 { x: d, y: d, z: d }),
                        color: Some(color),
                    });
                }
                SceneShape::Box { center, half_extents_m, rotation } => e.cubes.push(CubePrimitive {
                    pose: pose(at(*center), DQuat::from_array(*rotation)),
                    size: Some(v3(DVec3::from_array(*half_extents_m) * 2.0)),
                    color: Some(color),
                }),
                SceneShape::Capsule { a, b, radius_m } => capsule(&mut e, at(*a), at(*b), *radius_m, color),
                SceneShape::Mesh { vertices, triangles } => e.triangles.push(TriangleListPrimitive {
                    pose: pose(offset, DQuat::IDENTITY),
                    points: vertices.iter().map(|v| Point3 { x: v[0], y: v[1], z: v[2] }).collect(),
                    color: Some(color),
                    colors: Vec::new(),
                    indices: triangles.iter().flatten().copied().collect(),
                }),
            }
            update.entities.push(e);
        }
        self.contact_arrows(s, stamp, &mut update);
        (!update.entities.is_empty() || !update.deletions.is_empty()).then_some(update)
    }

    fn contact_arrows(&mut self, s: &Sample, stamp: Option<Timestamp>, update: &mut SceneUpdate) {
        let now: Vec<(String, &ContactSample)> = s
            .contacts
            .iter()
            .flatten()
            .map(|c| {
                let hazard =
                    self.scene.hazards.iter().find(|h| h.id == c.hazard).map_or("?", |h| h.name.as_str());
                (format!("contact/{}/{hazard}", c.segment.name()), c)
            })
            .collect();
        for gone in self.contacts.iter().filter(|id| now.iter().all(|(n, _)| n != *id)) {
            update.deletions.push(SceneEntityDeletion {
                timestamp: stamp,
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id: gone.clone(),
            });
        }
        let length = 0.15 * self.poser.body().scale();
        for (id, c) in &now {
            let normal = DVec3::from_array(c.normal);
            let mut e = SceneEntity {
                timestamp: stamp,
                frame_id: WORLD_FRAME.to_owned(),
                id: id.clone(),
                ..SceneEntity::default()
            };
            e.arrows.push(ArrowPrimitive {
                // Arrows point along their pose's +X.
                pose: pose(DVec3::from_array(c.hazard_point), DQuat::from_rotation_arc(DVec3::X, normal)),
                shaft_length: 0.7 * length,
                shaft_diameter: 0.01 * self.poser.body().scale(),
                head_length: 0.3 * length,
                head_diameter: 0.03 * self.poser.body().scale(),
                color: Some(CONTACT),
            });
            update.entities.push(e);
        }
        self.contacts = now.into_iter().map(|(id, _)| id).collect();
    }
}

/// `tf` in protobuf, the bytes prost gives it (fields in tag order, proto3 defaults left out),
/// with each nested message's length worked out once rather than again at every level: `/tf`
/// is the largest message of every sample.
pub(crate) fn encode_transforms(tf: &FrameTransforms, out: &mut Vec<u8>) {
    for t in &tf.transforms {
        let stamp = t.timestamp.map(|s| [(0x08, s.sec()), (0x10, s.nsec())]);
        let translation = t.translation.map(|v| [(0x09, v.x), (0x11, v.y), (0x19, v.z)]);
        let rotation = t.rotation.map(|q| [(0x09, q.x), (0x11, q.y), (0x19, q.z), (0x21, q.w)]);
        let stamp_len = stamp.as_ref().map(|f| varints_len(f));
        let translation_len = translation.as_ref().map(|f| doubles_len(f));
        let rotation_len = rotation.as_ref().map(|f| doubles_len(f));
        let len = stamp_len.map_or(0, nested_len)
            + string_len(&t.parent_frame_id)
            + string_len(&t.child_frame_id)
            + translation_len.map_or(0, nested_len)
            + rotation_len.map_or(0, nested_len);
        out.push(0x0A);
        put_varint(out, len as u64);
        if let (Some(fields), Some(len)) = (stamp, stamp_len) {
            out.push(0x0A);
            put_varint(out, len as u64);
            for (key, v) in fields.into_iter().filter(|&(_, v)| v != 0) {
                out.push(key);
                put_varint(out, u64::from(v));
            }
        }
        put_string(out, 0x12, &t.parent_frame_id);
        put_string(out, 0x1A, &t.child_frame_id);
        if let (Some(fields), Some(len)) = (translation, translation_len) {
            put_doubles(out, 0x22, len, &fields);
        }
        if let (Some(fields), Some(len)) = (rotation, rotation_len) {
            put_doubles(out, 0x2A, len, &fields);
        }
    }
}

fn varint_len(v: u64) -> usize {
    (64 - (v | 1).leading_zeros() as usize).div_ceil(7)
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v as u8 | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field's size, key and length included.
fn nested_len(len: usize) -> usize {
    1 + varint_len(len as u64) + len
}

fn string_len(s: &str) -> usize {
    if s.is_empty() { 0 } else { nested_len(s.len()) }
}

fn put_string(out: &mut Vec<u8>, key: u8, s: &str) {
    if !s.is_empty() {
        out.push(key);
        put_varint(out, s.len() as u64);
        out.extend_from_slice(s.as_bytes());
    }
}

fn varints_len(fields: &[(u8, u32)]) -> usize {
    fields.iter().filter(|&&(_, v)| v != 0).map(|&(_, v)| 1 + varint_len(u64::from(v))).sum()
}

/// `double` fields at 0 (either sign) are left out, as prost does.
fn doubles_len(fields: &[(u8, f64)]) -> usize {
    fields.iter().filter(|&&(_, v)| v != 0.0).count() * 9
}

fn put_doubles(out: &mut Vec<u8>, key: u8, len: usize, fields: &[(u8, f64)]) {
    out.push(key);
    put_varint(out, len as u64);
    for &(key, v) in fields.iter().filter(|&&(_, v)| v != 0.0) {
        out.push(key);
        out.extend_from_slice(&v.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use foxglove::Encode as _;

    use super::*;

    fn prost(tf: &FrameTransforms) -> Vec<u8> {
        let mut out = Vec::new();
        tf.encode(&mut out).unwrap();
        out
    }

    fn ours(tf: &FrameTransforms) -> Vec<u8> {
        let mut out = Vec::new();
        encode_transforms(tf, &mut out);
        out
    }

    #[test]
    fn transforms_encode_as_prost_does() {
        let mut rng = crate::test_rng::XorShift::new(3);
        let values = [0.0, -0.0, 1.0, -2.5, f64::NAN, f64::INFINITY, 1e-300];
        let pick = |rng: &mut crate::test_rng::XorShift| {
            if rng.below(3) == 0 { values[rng.below(values.len())] } else { rng.range(-2.0, 2.0) }
        };
        let names = ["", "world", "l_hip", &"x".repeat(200)];
        for _ in 0..2_000 {
            let transforms = (0..rng.below(30))
                .map(|_| FrameTransform {
                    timestamp: (rng.below(4) != 0).then(|| {
                        let sec = [0, 1, 127, 128, 300_000, u32::MAX][rng.below(6)];
                        Timestamp::new(sec, [0, 5, 999_999_999][rng.below(3)])
                    }),
                    parent_frame_id: names[rng.below(names.len())].to_owned(),
                    child_frame_id: names[rng.below(names.len())].to_owned(),
                    translation: (rng.below(4) != 0).then(|| Vector3 {
                        x: pick(&mut rng),
                        y: pick(&mut rng),
                        z: pick(&mut rng),
                    }),
                    rotation: (rng.below(4) != 0).then(|| Quaternion {
                        x: pick(&mut rng),
                        y: pick(&mut rng),
                        z: pick(&mut rng),
                        w: pick(&mut rng),
                    }),
                })
                .collect();
            let tf = FrameTransforms { transforms };
            assert_eq!(ours(&tf), prost(&tf));
        }
    }
}
