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
