//! What a run's pictures need besides its samples: the puppet's kinematics and body, and the
//! hazards. Written once per run as `scene.json`, so a run directory can be drawn (`flinch
//! report`) or shown in 3D (the MCAP's `/tf` and `/scene`) with nothing else at hand.
//!
//! Poses are rebuilt from a sample's present ticks exactly as the controller estimates them:
//! each servo's joint angle `sign × (ticks − offset_ticks) × 2π / ticks_per_rev`, a joint's
//! rotation the product of its servos' rotations proximal-first, forward kinematics over the
//! body's tree with the root moved by the logged root translation.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::proximity::{Hazard, HazardId, HazardKind, HazardMotion, HazardShape, PathPoint};
use crate::puppet::Puppet;
use crate::skeleton::{Body, BodyError, Frames, JOINT_COUNT, Joint, Pose, Segment};

/// The file name in a run directory.
pub const SCENE_FILE: &str = "scene.json";

/// The puppet and the hazards of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The 18 LOA-1 joints, parents first.
    pub joints: Vec<SceneJoint>,
    /// The servos, in config order (the order of the logs' columns).
    pub servos: Vec<SceneServo>,
    /// The 18 LOA-1 segments' capsules, in [`Segment::ALL`] order.
    pub segments: Vec<SceneSegment>,
    /// The hazards at the start of the run.
    pub hazards: Vec<SceneHazard>,
}

/// One joint of the body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneJoint {
    /// Canonical HAnim 2.0 name.
    pub name: String,
    /// The parent joint's name; `None` for `humanoid_root`.
    pub parent: Option<String>,
    /// World centre at rest, metres (humanoid frame).
    pub center: [f64; 3],
}

/// One servo: which joint axis it turns, and its tick conversion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneServo {
    /// Dynamixel ID.
    pub id: u8,
    /// The joint it drives (canonical name).
    pub joint: String,
    /// Rotation axis in the joint's frame (aligned with the humanoid frame at rest), unit length.
    pub axis: [f64; 3],
    /// +1 when increasing ticks turn the joint positively about `axis`, −1 otherwise.
    pub sign: i8,
    /// Tick reading at which the joint angle is zero.
    pub offset_ticks: i32,
    /// Ticks in one full turn.
    pub ticks_per_rev: u32,
    /// Lower joint angle limit, radians.
    pub min_rad: f64,
    /// Upper joint angle limit, radians.
    pub max_rad: f64,
}

/// One segment's capsule, in its joint's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneSegment {
    /// The segment's name.
    pub name: String,
    /// The joint whose frame it moves with.
    pub joint: String,
    /// One end of the capsule's core, metres from the joint centre (joint frame).
    pub a: [f64; 3],
    /// The other end, metres from the joint centre (joint frame).
    pub b: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
}

/// One hazard, with its shape at rest and how it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneHazard {
    /// The hazard's id in the run (the `hazard` of reflex events).
    pub id: u32,
    /// Its name.
    pub name: String,
    /// What it is.
    pub kind: HazardKind,
    /// 0 (harmless) to 1.
    pub danger: f64,
    /// Contact is declared when the signed distance falls below this, metres.
    pub margin_m: f64,
    /// Surface temperature of a heat hazard, °C.
    pub temperature_c: Option<f64>,
    /// The shape at rest (humanoid frame, metres).
    pub shape: SceneShape,
    /// Offsets of the shape over time (seconds since the start), linear between points.
    pub path: Vec<PathPoint>,
    /// Whether the path repeats.
    pub looping: bool,
    /// A fixed offset instead of a path (a hazard moved at run time before the start).
    pub fixed_offset: Option<[f64; 3]>,
}

/// A hazard's shape at rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SceneShape {
    /// A sphere.
    Sphere {
        /// Centre, metres.
        center: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An oriented box: `center + rotation · p` for `|p_i| ≤ half_extents_m_i`.
    Box {
        /// Centre, metres.
        center: [f64; 3],
        /// Half the size along each of the box's axes, metres.
        half_extents_m: [f64; 3],
        /// The box's axes as a unit quaternion `[x, y, z, w]`.
        rotation: [f64; 4],
    },
    /// The points within `radius_m` of the segment `a`–`b`.
    Capsule {
        /// One end of the axis, metres.
        a: [f64; 3],
        /// The other end, metres.
        b: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// A closed triangle mesh.
    Mesh {
        /// Vertex positions, metres.
        vertices: Vec<[f64; 3]>,
        /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
        triangles: Vec<[u32; 3]>,
    },
}

/// Why a scene's puppet cannot be posed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// A joint or segment name that is not LOA-1's.
    #[error("scene: unknown joint or segment {0:?}")]
    UnknownName(String),
    /// The joints do not form an LOA-1 tree.
    #[error("scene: {0}")]
    Body(#[from] BodyError),
    /// Not every LOA-1 joint is listed.
    #[error("scene: {found} joints listed, LOA-1 has {JOINT_COUNT}")]
    Incomplete {
        /// How many were listed.
        found: usize,
    },
}

impl Scene {
    /// The scene of a puppet among hazards.
    #[must_use]
    pub fn new<'a>(puppet: &Puppet, hazards: impl Iterator<Item = (HazardId, &'a Hazard)>) -> Scene {
        let body = &puppet.body;
        let volumes = crate::proximity::BodyVolumes::from_puppet(puppet);
        Scene {
            joints: body
                .order()
                .iter()
                .map(|&j| SceneJoint {
                    name: j.name().to_owned(),
                    parent: body.parent(j).map(|p| p.name().to_owned()),
                    center: body.rest_center(j).to_array(),
                })
                .collect(),
            servos: puppet
                .servos
                .iter()
                .map(|s| SceneServo {
                    id: s.id,
                    joint: s.joint.name().to_owned(),
                    axis: s.axis.to_array(),
                    sign: s.sign,
                    offset_ticks: s.offset_ticks,
                    ticks_per_rev: s.model.ticks_per_rev(),
                    min_rad: s.min_rad,
                    max_rad: s.max_rad,
                })
                .collect(),
            segments: Segment::ALL
                .iter()
                .map(|&s| {
                    let c = volumes.local_capsule(s);
                    SceneSegment {
                        name: s.name().to_owned(),
                        joint: s.joint().name().to_owned(),
                        a: c.a.to_array(),
                        b: c.b.to_array(),
                        radius_m: c.radius_m,
                    }
                })
                .collect(),
            hazards: hazards.map(|(id, h)| SceneHazard::new(id, h)).collect(),
        }
    }

    /// The poser of this scene's puppet.
    pub fn poser(&self) -> Result<ScenePoser, SceneError> {
        ScenePoser::new(self)
    }
}

impl SceneHazard {
    fn new(id: HazardId, h: &Hazard) -> SceneHazard {
        let shape = match &h.shape {
            HazardShape::Sphere(s) => {
                SceneShape::Sphere { center: s.center.to_array(), radius_m: s.radius_m }
            }
            HazardShape::Box(b) => SceneShape::Box {
                center: b.center.to_array(),
                half_extents_m: b.half_extents_m.to_array(),
                rotation: b.rotation.to_array(),
            },
            HazardShape::Capsule(c) => {
                SceneShape::Capsule { a: c.a.to_array(), b: c.b.to_array(), radius_m: c.radius_m }
            }
            HazardShape::Mesh(m) => SceneShape::Mesh {
                vertices: m.vertices().iter().map(|v| v.to_array()).collect(),
                triangles: m.triangle_indices().to_vec(),
            },
        };
        let (path, looping, fixed_offset) = match &h.motion {
            HazardMotion::Path { points, looping } => (points.clone(), *looping, None),
            HazardMotion::Fixed(o) => (Vec::new(), false, Some(o.to_array())),
        };
        SceneHazard {
            id: id.0,
            name: h.name.clone(),
            kind: h.kind,
            danger: h.danger,
            margin_m: h.margin_m,
            temperature_c: h.temperature_c,
            shape,
            path,
            looping,
            fixed_offset,
        }
    }

    /// The shape's offset from rest at `t_s` seconds into the run.
    #[must_use]
    pub fn offset_at(&self, t_s: f64) -> DVec3 {
        match self.fixed_offset {
            Some(o) => DVec3::from_array(o),
            None => crate::proximity::path_offset(&self.path, self.looping, t_s),
        }
    }
}

/// Poses a scene's puppet from present ticks (no allocation after it is built).
#[derive(Debug, Clone)]
pub struct ScenePoser {
    body: Body,
    /// Per servo: its joint, axis, sign, offset and radians per tick.
    servos: Vec<(Joint, DVec3, f64, i32, f64)>,
    pose: Pose,
}

impl ScenePoser {
    fn new(scene: &Scene) -> Result<ScenePoser, SceneError> {
        let joint =
            |name: &str| Joint::from_canonical(name).ok_or_else(|| SceneError::UnknownName(name.to_owned()));
        if scene.joints.len() != JOINT_COUNT {
            return Err(SceneError::Incomplete { found: scene.joints.len() });
        }
        let mut rest = [DVec3::ZERO; JOINT_COUNT];
        let mut parent = [None; JOINT_COUNT];
        for j in &scene.joints {
            let i = joint(&j.name)?.index();
            rest[i] = DVec3::from_array(j.center);
            parent[i] = j.parent.as_deref().map(joint).transpose()?;
        }
        let body = Body::from_tree(rest, parent)?;
        let servos = scene
            .servos
            .iter()
            .map(|s| {
                let tau = std::f64::consts::TAU / f64::from(s.ticks_per_rev);
                Ok((joint(&s.joint)?, DVec3::from_array(s.axis), f64::from(s.sign), s.offset_ticks, tau))
            })
            .collect::<Result<_, SceneError>>()?;
        Ok(ScenePoser { body, servos, pose: Pose::rest() })
    }

    /// The body's frames for present ticks (config order) and a root translation, metres.
    pub fn frames(&mut self, ticks: &[i32], root_m: DVec3, frames: &mut Frames) {
        self.pose(ticks, root_m, frames);
    }

    /// Like [`ScenePoser::frames`], also handing back the pose: each joint's local rotation.
    pub fn pose(&mut self, ticks: &[i32], root_m: DVec3, frames: &mut Frames) -> &Pose {
        self.pose = Pose::rest();
        self.pose.root_translation = root_m;
        // Servos are listed proximal-first within a joint, so right-multiplying composes them
        // in the order the mapping defines.
        for (&(j, axis, sign, offset, per_tick), &t) in self.servos.iter().zip(ticks) {
            let angle = sign * f64::from(t - offset) * per_tick;
            let q = self.pose.get(j) * DQuat::from_axis_angle(axis, angle);
            self.pose.set(j, q);
        }
        self.body.fk(&self.pose, frames);
        &self.pose
    }

    /// The body (rest centres and tree).
    #[must_use]
    pub fn body(&self) -> &Body {
        &self.body
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PuppetFile;
    use crate::puppet::mapping::{angles_from_ticks, pose_from_servo_angles};

    #[test]
    fn a_scene_poses_the_puppet_as_the_controller_does_and_reads_back() {
        let puppet = PuppetFile::default_puppet(None).unwrap().puppet;
        let scene = Scene::new(&puppet, std::iter::empty());
        let text = serde_json::to_string(&scene).unwrap();
        let back: Scene = serde_json::from_str(&text).unwrap();
        assert_eq!(back, scene);
        let mut poser = back.poser().unwrap();
        assert_eq!(poser.body(), &puppet.body);

        let mut rng = crate::test_rng::XorShift::new(5);
        let (mut angles, mut pose) = (vec![0.0; puppet.servos.len()], Pose::rest());
        let mut frames = Frames::default();
        for _ in 0..50 {
            let ticks: Vec<i32> = puppet
                .servos
                .iter()
                .map(|s| {
                    let (lo, hi) = s.limit_ticks();
                    rng.range(lo as f64, hi as f64).round() as i32
                })
                .collect();
            let root = DVec3::new(rng.unit() - 0.5, rng.unit() * 0.1, rng.unit() - 0.5);
            angles_from_ticks(&puppet, &ticks, &mut angles);
            pose_from_servo_angles(&puppet, &angles, &mut pose);
            pose.root_translation = root;
            let want = puppet.body.frames(&pose);
            poser.frames(&ticks, root, &mut frames);
            for j in Joint::ALL {
                assert!((frames.position(j) - want.position(j)).length() < 1e-12, "{j:?}");
                assert!(frames.orientation(j).dot(want.orientation(j)).abs() > 1.0 - 1e-12, "{j:?}");
            }
        }
    }
}
