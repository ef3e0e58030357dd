//! Body volumes: one capsule per LOA-1 segment, fixed in the segment joint's frame.
//!
//! | segment | capsule axis (rest pose) |
//! |---|---|
//! | sacrum | humanoid_root → vl5 (lower trunk) |
//! | pelvis | between the hips, reaching 0.05 m × scale beyond each hip centre |
//! | l5 | vl5 → skullbase (trunk and neck) |
//! | skull | skullbase → up, so the top is 0.20 m × scale above the skull base |
//! | thigh, calf | hip → knee, knee → ankle |
//! | hindfoot | heel (below the ankle) → ball (above the toe joint), both one radius above the toe joint's height, so the sole rests at that height |
//! | middistal (toes) | toe joint (one radius up) → forward along the foot, tip 0.07 m × scale ahead |
//! | upper arm, forearm | shoulder → elbow, elbow → wrist |
//! | hand | wrist → along the forearm, tip 0.18 m × scale beyond the wrist |
//!
//! Radii are the puppet's `[body.radius_m]` (defaults scaled to the body). The ends are
//! stored in the joint's frame at rest, so posing is `p_j + R_j · local`.
//!
//! A segment may also carry a surface mesh ([`BodyVolumes::set_segment_mesh`], e.g. from an
//! OBJ file or the model file's segment geometry, see [`BodyVolumes::from_puppet_with_meshes`]):
//! distances still use the capsule, the mesh supplies surface triangles.
//!
//! Self-clearance skips *excluded* pairs: segments whose joints are parent and child (they
//! meet at the joint) and pairs already overlapping at rest (their overlap is the shape of
//! the body, not a collision). [`BodyVolumes::is_excluded`] tells which.

use glam::DVec3;

use std::path::PathBuf;
use std::sync::Arc;

use super::ProximityError;
use super::distance::{Capsule, Separation, Triangle, distance_capsule_capsule};
use super::mesh::{MeshError, TriMesh};
use crate::puppet::Puppet;
use crate::skeleton::{Body, Frames, JOINT_COUNT, Joint, Limb, Segment};

/// Hand length from the wrist to the fingertips, default body (× scale).
const HAND_LENGTH_M: f64 = 0.18;
/// Toe length from the toe joint to the tip, default body (× scale).
const TOE_LENGTH_M: f64 = 0.07;
/// How far the pelvis reaches sideways beyond each hip centre, default body (× scale).
const PELVIS_OVERHANG_M: f64 = 0.05;
/// Height of the top of the head above the skull base, default body (× scale).
const HEAD_HEIGHT_M: f64 = 0.20;

/// A set of segments, as a bit mask (no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct SegmentSet(u32);

impl SegmentSet {
    /// No segment.
    pub const EMPTY: SegmentSet = SegmentSet(0);
    /// Every segment of LOA-1.
    pub const ALL: SegmentSet = SegmentSet((1 << JOINT_COUNT) - 1);

    /// The set of the given segments.
    #[must_use]
    pub const fn of(segments: &[Segment]) -> SegmentSet {
        let mut bits = 0;
        let mut i = 0;
        while i < segments.len() {
            bits |= 1 << segments[i].index();
            i += 1;
        }
        SegmentSet(bits)
    }

    /// The segments of a limb (arm: upper arm, forearm, hand; leg: thigh, calf, hindfoot, toes).
    #[must_use]
    pub const fn limb(limb: Limb) -> SegmentSet {
        use Segment::*;
        match limb {
            Limb::LArm => SegmentSet::of(&[LUpperarm, LForearm, LHand]),
            Limb::RArm => SegmentSet::of(&[RUpperarm, RForearm, RHand]),
            Limb::LLeg => SegmentSet::of(&[LThigh, LCalf, LHindfoot, LMiddistal]),
            Limb::RLeg => SegmentSet::of(&[RThigh, RCalf, RHindfoot, RMiddistal]),
        }
    }

    /// Whether `s` is in the set.
    #[must_use]
    pub const fn contains(self, s: Segment) -> bool {
        self.0 & (1 << s.index()) != 0
    }

    /// The set with `s` added.
    #[must_use]
    pub const fn with(self, s: Segment) -> SegmentSet {
        SegmentSet(self.0 | (1 << s.index()))
    }

    #[must_use]
    pub(crate) const fn union(self, other: SegmentSet) -> SegmentSet {
        SegmentSet(self.0 | other.0)
    }

    #[must_use]
    pub(crate) const fn complement(self) -> SegmentSet {
        SegmentSet(!self.0 & SegmentSet::ALL.0)
    }

    /// Whether the set holds no segment.
    #[must_use]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The segments in the set, in [`Segment::ALL`] order.
    pub fn iter(self) -> impl Iterator<Item = Segment> {
        Segment::ALL.into_iter().filter(move |&s| self.contains(s))
    }
}

/// The closest approach between a body segment (or a query capsule) and another segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyContact {
    /// The segment queried (`None` for a free capsule).
    pub segment: Option<Segment>,
    /// The segment it comes closest to.
    pub other: Segment,
    /// Signed surface distance; points and normal (from `other` toward `segment`).
    pub separation: Separation,
}

/// The body's capsules in their joints' frames, and which pairs self-clearance skips.
#[derive(Debug, Clone)]
pub struct BodyVolumes {
    local: [Capsule; JOINT_COUNT],
    excluded: [SegmentSet; JOINT_COUNT],
    rest_center: [DVec3; JOINT_COUNT],
    /// Optional surface meshes, in the joint's frame.
    meshes: [Option<Arc<TriMesh>>; JOINT_COUNT],
}

impl BodyVolumes {
    /// The puppet's body with its configured radii.
    #[must_use]
    pub fn from_puppet(config: &Puppet) -> BodyVolumes {
        BodyVolumes::new(&config.body, &config.radius_m)
    }

    /// The puppet's body with its configured radii and surface meshes: the model file's
    /// segment geometry (`[body] segment_geometry = "model"`, [`Puppet::model_segment_meshes`])
    /// and the `[body.mesh]` OBJ files, which take precedence for their segments.
    pub fn from_puppet_with_meshes(config: &Puppet) -> Result<BodyVolumes, ProximityError> {
        let mut volumes = BodyVolumes::from_puppet(config);
        let model_file = match &config.skeleton.source {
            crate::skeleton::SkeletonSource::File(p) => p.clone(),
            crate::skeleton::SkeletonSource::Builtin => PathBuf::from("builtin"),
        };
        for g in &config.model_segment_meshes {
            TriMesh::new(g.vertices.clone(), g.triangles.clone())
                .and_then(|mesh| volumes.set_segment_mesh(g.segment, &mesh))
                .map_err(|source| ProximityError::Mesh { file: model_file.clone(), source })?;
        }
        for m in &config.segment_meshes {
            TriMesh::new(m.vertices.clone(), m.triangles.clone())
                .and_then(|mesh| volumes.set_segment_mesh(m.segment, &mesh))
                .map_err(|source| ProximityError::Mesh { file: m.file.clone(), source })?;
        }
        Ok(volumes)
    }

    /// Capsules for `body` with a radius per segment (indexed like [`Segment::ALL`]).
    #[must_use]
    pub fn new(body: &Body, radius_m: &[f64; JOINT_COUNT]) -> BodyVolumes {
        let c = |j: Joint| body.rest_center(j);
        let s = body.scale();
        let r = |seg: Segment| radius_m[seg.index()];
        let up = DVec3::Y;
        let mut rest = [Capsule::new(DVec3::ZERO, DVec3::ZERO, 0.0); JOINT_COUNT];
        for seg in Segment::ALL {
            use Joint as J;
            use Segment::*;
            let (a, b) = match seg {
                Sacrum => (c(J::HumanoidRoot), c(J::Vl5)),
                Pelvis => {
                    // Pulled in from the hip centres so the pelvis reaches PELVIS_OVERHANG_M
                    // beyond them, not a whole radius (which would swallow the hanging hands).
                    let (l, r_) = (c(J::LHip), c(J::RHip));
                    let inward = (r_ - l).try_normalize().unwrap_or(DVec3::NEG_X);
                    let pull = (r(Pelvis) - PELVIS_OVERHANG_M * s).clamp(0.0, 0.5 * (r_ - l).length());
                    (l + inward * pull, r_ - inward * pull)
                }
                L5 => (c(J::Vl5), c(J::Skullbase)),
                Skull => {
                    let base = c(J::Skullbase);
                    (base, base + up * (HEAD_HEIGHT_M * s - r(Skull)).max(0.0))
                }
                LThigh => (c(J::LHip), c(J::LKnee)),
                LCalf => (c(J::LKnee), c(J::LTalocrural)),
                RThigh => (c(J::RHip), c(J::RKnee)),
                RCalf => (c(J::RKnee), c(J::RTalocrural)),
                LHindfoot | RHindfoot => {
                    let (ankle, toe) = if seg == LHindfoot {
                        (c(J::LTalocrural), c(J::LMetatarsophalangeal2))
                    } else {
                        (c(J::RTalocrural), c(J::RMetatarsophalangeal2))
                    };
                    let y = toe.y + r(seg);
                    (DVec3::new(ankle.x, y, ankle.z), DVec3::new(toe.x, y, toe.z))
                }
                LMiddistal | RMiddistal => {
                    let (ankle, toe) = if seg == LMiddistal {
                        (c(J::LTalocrural), c(J::LMetatarsophalangeal2))
                    } else {
                        (c(J::RTalocrural), c(J::RMetatarsophalangeal2))
                    };
                    let mut forward = toe - ankle;
                    forward.y = 0.0;
                    let forward = forward.try_normalize().unwrap_or(DVec3::Z);
                    let a = toe + up * r(seg);
                    (a, a + forward * (TOE_LENGTH_M * s - r(seg)).max(0.0))
                }
                LUpperarm => (c(J::LShoulder), c(J::LElbow)),
                LForearm => (c(J::LElbow), c(J::LRadiocarpal)),
                RUpperarm => (c(J::RShoulder), c(J::RElbow)),
                RForearm => (c(J::RElbow), c(J::RRadiocarpal)),
                LHand | RHand => {
                    let (elbow, wrist) = if seg == LHand {
                        (c(J::LElbow), c(J::LRadiocarpal))
                    } else {
                        (c(J::RElbow), c(J::RRadiocarpal))
                    };
                    let along = (wrist - elbow).try_normalize().unwrap_or(-up);
                    (wrist, wrist + along * (HAND_LENGTH_M * s - r(seg)).max(0.0))
                }
            };
            rest[seg.index()] = Capsule::new(a, b, r(seg));
        }
        let mut excluded = [SegmentSet::EMPTY; JOINT_COUNT];
        for x in Segment::ALL {
            for y in Segment::ALL {
                let adjacent = x == y
                    || body.parent(x.joint()) == Some(y.joint())
                    || body.parent(y.joint()) == Some(x.joint());
                let overlapping =
                    distance_capsule_capsule(&rest[x.index()], &rest[y.index()]).distance_m < 0.0;
                if adjacent || overlapping {
                    excluded[x.index()] = excluded[x.index()].with(y);
                }
            }
        }
        let local = std::array::from_fn(|i| {
            let o = body.rest_center(Joint::ALL[i]);
            let k = rest[i];
            Capsule::new(k.a - o, k.b - o, k.radius_m)
        });
        BodyVolumes {
            local,
            excluded,
            rest_center: std::array::from_fn(|i| body.rest_center(Joint::ALL[i])),
            meshes: std::array::from_fn(|_| None),
        }
    }

    /// A segment's capsule in its joint's frame.
    #[must_use]
    pub fn local_capsule(&self, segment: Segment) -> Capsule {
        self.local[segment.index()]
    }

    /// Whether self-clearance skips the pair (adjacent, or overlapping at rest; a segment is
    /// excluded from itself).
    #[must_use]
    pub fn is_excluded(&self, a: Segment, b: Segment) -> bool {
        self.excluded[a.index()].contains(b)
    }

    /// The segments self-clearance skips for `segment`.
    #[must_use]
    pub fn excluded(&self, segment: Segment) -> SegmentSet {
        self.excluded[segment.index()]
    }

    /// Gives a segment a surface mesh, its vertices in the humanoid frame at rest (as an OBJ
    /// exported from the model is). The capsule stays the segment's volume for every distance
    /// query; the mesh gives surface triangles: the body-side triangle of a contact (the
    /// paper's triangle-centre escape) and scratch targets.
    pub fn set_segment_mesh(&mut self, segment: Segment, mesh: &TriMesh) -> Result<(), MeshError> {
        let o = self.rest_center[segment.index()];
        let vertices = mesh.vertices().iter().map(|&v| v - o).collect();
        let local = TriMesh::new(vertices, mesh.triangle_indices().to_vec())?;
        self.meshes[segment.index()] = Some(Arc::new(local));
        Ok(())
    }

    /// Reads a segment's surface mesh from an OBJ file (scaled about the origin, then
    /// translated, into the humanoid frame at rest).
    #[cfg(test)]
    pub(crate) fn load_segment_obj(
        &mut self,
        segment: Segment,
        path: &std::path::Path,
        scale: f64,
        translation: DVec3,
    ) -> Result<(), ProximityError> {
        let obj = super::obj::read_obj(path)?;
        let mesh = TriMesh::from_obj(obj, scale, translation)
            .map_err(|source| ProximityError::Mesh { file: path.to_path_buf(), source })?;
        self.set_segment_mesh(segment, &mesh)
            .map_err(|source| ProximityError::Mesh { file: path.to_path_buf(), source })
    }

    /// A segment's surface mesh, in its joint's frame.
    #[must_use]
    pub fn segment_mesh(&self, segment: Segment) -> Option<&TriMesh> {
        self.meshes[segment.index()].as_deref()
    }

    /// Triangle `index` of a segment's mesh in the world for `frames`.
    #[must_use]
    pub fn segment_triangle(&self, segment: Segment, index: u32, frames: &Frames) -> Option<Triangle> {
        let mesh = self.segment_mesh(segment)?;
        let (p, q) = (frames.position[segment.index()], frames.orientation[segment.index()]);
        let t = mesh.triangle(index);
        Some(Triangle { vertices: t.vertices.map(|v| p + q * v) })
    }

    /// The triangle of a segment's mesh nearest to a world point, with its world centre.
    /// `stack` is reused scratch space (no allocation once it has grown to the mesh's depth).
    pub(crate) fn nearest_segment_triangle(
        &self,
        segment: Segment,
        point: DVec3,
        frames: &Frames,
        stack: &mut Vec<(u32, f64)>,
    ) -> Option<(u32, DVec3)> {
        let mesh = self.segment_mesh(segment)?;
        let (p, q) = (frames.position[segment.index()], frames.orientation[segment.index()]);
        let local = q.inverse() * (point - p);
        let hit = mesh.closest_to_segment(local, local, f64::INFINITY, stack)?;
        Some((hit.triangle, p + q * mesh.triangle(hit.triangle).center()))
    }

    /// Traversal stack size the segment meshes need.
    pub(crate) fn stack_capacity(&self) -> usize {
        self.meshes.iter().flatten().map(|m| m.stack_capacity()).max().unwrap_or(0)
    }

    /// Poses the capsules with the joints' world frames.
    pub(crate) fn pose_into(&self, frames: &Frames, posed: &mut PosedBody) {
        self.pose_masked_into(frames, posed, &[true; JOINT_COUNT]);
        posed.excluded = self.excluded;
    }

    /// Like [`BodyVolumes::pose_into`] for the segments of the joints in `mask` only.
    pub(crate) fn pose_masked_into(
        &self,
        frames: &Frames,
        posed: &mut PosedBody,
        mask: &[bool; JOINT_COUNT],
    ) {
        for i in (0..JOINT_COUNT).filter(|&i| mask[i]) {
            let (p, q) = (frames.position[i], frames.orientation[i]);
            let l = self.local[i];
            posed.capsules[i] = Capsule::new(p + q * l.a, p + q * l.b, l.radius_m);
        }
    }

    /// The posed body for `frames`.
    #[must_use]
    pub fn pose(&self, frames: &Frames) -> PosedBody {
        let mut posed = PosedBody { capsules: self.local, excluded: self.excluded };
        self.pose_into(frames, &mut posed);
        posed
    }
}

/// The body's capsules in the world for one pose, with body–body queries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosedBody {
    capsules: [Capsule; JOINT_COUNT],
    excluded: [SegmentSet; JOINT_COUNT],
}

impl PosedBody {
    /// A segment's capsule in the pose.
    #[must_use]
    pub fn capsule(&self, segment: Segment) -> &Capsule {
        &self.capsules[segment.index()]
    }

    /// Every segment's capsule in the pose, indexed by [`Segment::index`].
    #[must_use]
    pub fn capsules(&self) -> &[Capsule; JOINT_COUNT] {
        &self.capsules
    }

    /// Signed distance between two segments' capsules (normal from `b` toward `a`), whether
    /// or not the pair is excluded.
    #[must_use]
    pub fn segment_distance(&self, a: Segment, b: Segment) -> Separation {
        distance_capsule_capsule(self.capsule(a), self.capsule(b))
    }

    /// The closest segment of `among` to `segment`, skipping excluded pairs.
    #[must_use]
    pub fn clearance(&self, segment: Segment, among: SegmentSet) -> Option<BodyContact> {
        let among = SegmentSet(among.0 & !self.excluded[segment.index()].0);
        self.nearest(self.capsule(segment), among).map(|(other, separation)| BodyContact {
            segment: Some(segment),
            other,
            separation,
        })
    }

    /// How close a limb comes to the rest of the body: its segments against every segment
    /// outside the limb (torso, head, pelvis, the other limbs), skipping excluded pairs.
    #[must_use]
    pub fn limb_clearance(&self, limb: Limb) -> Option<BodyContact> {
        let own = SegmentSet::limb(limb);
        let others = own.complement();
        own.iter()
            .filter_map(|s| self.clearance(s, others))
            .min_by(|x, y| x.separation.distance_m.total_cmp(&y.separation.distance_m))
    }

    /// The closest segment of `among` to a free capsule (e.g. a limb segment at a planned
    /// waypoint; leave its own and adjacent segments out of `among`).
    #[must_use]
    pub fn capsule_clearance(&self, capsule: &Capsule, among: SegmentSet) -> Option<BodyContact> {
        self.nearest(capsule, among).map(|(other, separation)| BodyContact {
            segment: None,
            other,
            separation,
        })
    }

    fn nearest(&self, capsule: &Capsule, among: SegmentSet) -> Option<(Segment, Separation)> {
        among
            .iter()
            .map(|o| (o, distance_capsule_capsule(capsule, self.capsule(o))))
            .min_by(|x, y| x.1.distance_m.total_cmp(&y.1.distance_m))
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use glam::DQuat;

    use super::*;
    use crate::skeleton::Pose;

    fn volumes() -> (Puppet, BodyVolumes) {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let v = BodyVolumes::from_puppet(&config);
        (config, v)
    }

    #[test]
    fn capsules_run_between_joint_centres_at_rest() {
        let (config, v) = volumes();
        let posed = v.pose(&config.body.frames(&Pose::rest()));
        let c = |j: Joint| config.body.rest_center(j);
        let arm = posed.capsule(Segment::LForearm);
        assert!((arm.a - c(Joint::LElbow)).length() < 1e-12);
        assert!((arm.b - c(Joint::LRadiocarpal)).length() < 1e-12);
        assert_eq!(arm.radius_m, config.radius_m[Segment::LForearm.index()]);
        // Hand: tip 0.18 m below the wrist, along the forearm.
        let hand = posed.capsule(Segment::LHand);
        let tip = (hand.b - c(Joint::LRadiocarpal)).length() + hand.radius_m;
        assert!((tip - 0.18).abs() < 1e-12, "{tip}");
        // The pelvis reaches 5 cm beyond the hip centres.
        let pelvis = posed.capsule(Segment::Pelvis);
        let reach = pelvis.a.x + pelvis.radius_m - c(Joint::LHip).x;
        assert!((reach - 0.05).abs() < 1e-3, "{reach}");
        // Head top 0.20 m above the skull base.
        let head = posed.capsule(Segment::Skull);
        assert!((head.b.y + head.radius_m - c(Joint::Skullbase).y - 0.20).abs() < 1e-12);
        // Soles rest at the toe joint's height, toes point forward.
        let foot = posed.capsule(Segment::RHindfoot);
        let floor = c(Joint::RMetatarsophalangeal2).y;
        assert!((foot.a.y - foot.radius_m - floor).abs() < 1e-12);
        assert!((foot.b.y - foot.radius_m - floor).abs() < 1e-12);
        let toes = posed.capsule(Segment::RMiddistal);
        assert!(toes.b.z > toes.a.z);
        assert!((toes.a.y - toes.radius_m - floor).abs() < 1e-12);
    }

    #[test]
    fn posed_capsules_follow_the_joints() {
        let (config, v) = volumes();
        let mut pose = Pose::rest();
        pose.set(Joint::LElbow, DQuat::from_axis_angle(DVec3::NEG_X, FRAC_PI_2));
        pose.set(Joint::LShoulder, DQuat::from_axis_angle(DVec3::Z, 0.3));
        let f = config.body.frames(&pose);
        let posed = v.pose(&f);
        let arm = posed.capsule(Segment::LForearm);
        assert!((arm.a - f.position(Joint::LElbow)).length() < 1e-12);
        assert!((arm.b - f.position(Joint::LRadiocarpal)).length() < 1e-12);
        let hand = posed.capsule(Segment::LHand);
        let dir = (hand.b - hand.a).normalize();
        assert!(dir.dot((arm.b - arm.a).normalize()) > 1.0 - 1e-12);
    }

    #[test]
    fn adjacent_and_rest_overlapping_pairs_are_excluded() {
        let (config, v) = volumes();
        use Segment::*;
        assert!(v.is_excluded(LUpperarm, L5), "shoulder joins them");
        assert!(v.is_excluded(LForearm, LUpperarm));
        assert!(v.is_excluded(LThigh, Pelvis));
        assert!(!v.is_excluded(LHand, Skull));
        assert!(!v.is_excluded(LForearm, L5));
        assert!(!v.is_excluded(LThigh, RThigh));
        // The hands hang beside the hips at rest without touching the pelvis, so they are
        // checked against it.
        assert!(!v.is_excluded(LHand, Pelvis) && !v.is_excluded(RForearm, Pelvis));
        // Excluded pairs are symmetric, and no included pair overlaps at rest.
        let posed = v.pose(&config.body.frames(&Pose::rest()));
        for a in Segment::ALL {
            for b in Segment::ALL {
                assert_eq!(v.is_excluded(a, b), v.is_excluded(b, a));
                if !v.is_excluded(a, b) {
                    assert!(posed.segment_distance(a, b).distance_m >= 0.0, "{a} {b}");
                }
            }
        }
    }

    #[test]
    fn a_hand_brought_to_the_chest_is_found_by_limb_clearance() {
        let (config, v) = volumes();
        let rest = v.pose(&config.body.frames(&Pose::rest()));
        let at_rest = rest.limb_clearance(Limb::RArm).unwrap();
        assert!(at_rest.separation.distance_m > 0.0);
        // Shoulder flexed 90° (arm forward), elbow flexed 132° about the upper arm's own +Z (world
        // up once the arm points forward), so the forearm swings across and into the chest.
        let mut pose = Pose::rest();
        pose.set(Joint::RShoulder, DQuat::from_axis_angle(DVec3::NEG_X, FRAC_PI_2));
        pose.set(Joint::RElbow, DQuat::from_axis_angle(DVec3::Z, 2.3));
        let posed = v.pose(&config.body.frames(&pose));
        let c = posed.limb_clearance(Limb::RArm).unwrap();
        assert!(c.separation.distance_m < -0.05, "the hand is in the chest: {c:?}");
        assert_eq!((c.segment, c.other), (Some(Segment::RHand), Segment::L5));
        // The free-capsule query agrees with the segment query.
        let own = posed.capsule(c.segment.unwrap());
        let free = posed.capsule_clearance(own, SegmentSet::of(&[c.other])).unwrap();
        assert_eq!(free.separation, c.separation);
    }
}
