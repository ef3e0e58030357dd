//! The validated puppet: its skeleton and body, its servos and which joint axis each drives, its
//! body radii and meshes, and its swivel tables. Every algorithm takes a [`Puppet`]; how it is
//! run (bus, rate, safety) is the `settings` module's, and reading it from a file is `config`'s.
//! This module imports nothing above the skeleton.

use std::path::PathBuf;

use glam::DVec3;

pub mod decompose;
pub mod mapping;
mod servo;
mod servo_model;
mod swivel;

pub use servo::ServoSpec;
pub use servo_model::{ServoModel, UnknownModel, VELOCITY_UNIT_RPM, rad_s_to_velocity_units, rpm_to_rad_s};
pub use swivel::{NATURAL_ARM_CUBE_M, NATURAL_LEG_CUBE_M, SwivelTable, SwivelTables};

use crate::skeleton::{Body, JOINT_COUNT, Joint, Segment, SegmentGeometry, Skeleton};

/// Most servos one puppet can have (the recorder's samples are sized for them).
pub const MAX_SERVOS: usize = 64;

/// A segment's surface mesh (`[body.mesh]`), read from its OBJ file once, when the puppet is
/// loaded: vertices in the humanoid frame at rest (the file's scaled, then translated).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentMesh {
    /// The segment the mesh covers.
    pub segment: Segment,
    /// The OBJ file it was read from.
    pub file: PathBuf,
    /// Vertex positions, metres, humanoid frame at rest.
    pub vertices: Vec<DVec3>,
    /// Triangles as indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// Up to three servos driving one joint, proximal-first (indices into [`Puppet::servos`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JointServos {
    idx: [usize; 3],
    len: usize,
}

impl JointServos {
    /// The servos' indices, proximal-first.
    #[must_use]
    pub fn as_slice(&self) -> &[usize] {
        &self.idx[..self.len]
    }

    /// Whether no servo drives the joint (it is passive).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether the joint has its three servos (a rotation needs no more).
    #[must_use]
    pub fn is_full(&self) -> bool {
        self.len == self.idx.len()
    }

    /// Adds servo `index` as the joint's next (more distal) one.
    ///
    /// # Panics
    /// When the joint is full ([`JointServos::is_full`]).
    pub fn push(&mut self, index: usize) {
        self.idx[self.len] = index;
        self.len += 1;
    }
}

/// A validated puppet: what it is, apart from how it is run.
#[derive(Debug, Clone)]
pub struct Puppet {
    /// The file it was read from.
    pub file: PathBuf,
    /// The puppet's name (`name` in its file).
    pub name: String,
    /// The humanoid's joints and segments (from the model file, or the built-in one).
    pub skeleton: Skeleton,
    /// The kinematic body built from the skeleton (rest centres, parents, FK).
    pub body: Body,
    /// Servos in file order.
    pub servos: Vec<ServoSpec>,
    /// Per LOA-1 joint, its servos proximal-first; empty for passive joints.
    pub joint_servos: [JointServos; JOINT_COUNT],
    /// Capsule radius per LOA-1 segment, metres.
    pub radius_m: [f64; JOINT_COUNT],
    /// Optional surface meshes of segments (scratch targets, the triangle-centre escape).
    pub segment_meshes: Vec<SegmentMesh>,
    /// With `[body] segment_geometry = "model"`: surface meshes from the model file's segment
    /// geometry (humanoid frame at rest, scaled with the skeleton), one per LOA-1 segment that
    /// has some and no `[body.mesh]` entry.
    pub model_segment_meshes: Vec<SegmentGeometry>,
    /// Limb IK swivel tables (`[ik.<limb>]`), natural defaults scaled with the body.
    pub swivel: SwivelTables,
}

impl Puppet {
    /// The limb group servo `id` belongs to, for splitting a bus by limb
    /// ([`crate::settings::RunSettings::split_buses`]): 0 left leg, 1 right leg, 2 left arm,
    /// 3 right arm, 4 the trunk and head (and an unknown ID).
    #[must_use]
    pub fn bus_group(&self, id: u8) -> usize {
        use crate::skeleton::Limb;
        let limb = self.servos.iter().find(|s| s.id == id).and_then(|s| s.joint.segment().limb_part());
        match limb.map(|(l, _)| l) {
            Some(Limb::LLeg) => 0,
            Some(Limb::RLeg) => 1,
            Some(Limb::LArm) => 2,
            Some(Limb::RArm) => 3,
            None => 4,
        }
    }

    /// One name per servo, in servo order: its joint and its place among the joint's servos
    /// (`l_shoulder_0`, `l_shoulder_1`, …), as the trajectory logs name their columns.
    #[must_use]
    pub fn axis_names(&self) -> Vec<String> {
        self.servos
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let k =
                    self.joint_servos[s.joint.index()].as_slice().iter().position(|&j| j == i).unwrap_or(0);
                format!("{}_{k}", s.joint.name())
            })
            .collect()
    }

    /// The servos of a joint, proximal-first.
    pub fn servos_of(&self, joint: Joint) -> impl Iterator<Item = &ServoSpec> {
        self.joint_servos[joint.index()].as_slice().iter().map(|&i| &self.servos[i])
    }

    /// Joints with no servo (kept at rest).
    #[must_use]
    pub fn passive_joints(&self) -> Vec<Joint> {
        Joint::ALL.into_iter().filter(|j| self.joint_servos[j.index()].is_empty()).collect()
    }

    /// The servo with this ID.
    #[must_use]
    pub fn servo(&self, id: u8) -> Option<&ServoSpec> {
        self.servos.iter().find(|s| s.id == id)
    }
}
