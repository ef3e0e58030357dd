//! The 18 joints and segments of H-Anim LOA-1, and the four limbs.
//!
//! Joints are a closed enum indexing fixed-size arrays, so poses and frames never allocate.

use std::fmt;

use glam::DVec3;

/// An LOA-1 joint. Declaration order is a valid parent-first order of the standard LOA-1 tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Joint {
    /// humanoid_root: the root of the body, between the hips; it places and turns the whole body.
    HumanoidRoot,
    /// sacroiliac: the joint between sacrum and pelvis; it turns the pelvis (and the legs with it).
    Sacroiliac,
    /// l_hip: the left hip joint.
    LHip,
    /// l_knee: the left knee joint.
    LKnee,
    /// l_talocrural: the left ankle joint.
    LTalocrural,
    /// l_metatarsophalangeal_2: the left ball-of-foot joint, at the base of the second toe.
    LMetatarsophalangeal2,
    /// r_hip: the right hip joint.
    RHip,
    /// r_knee: the right knee joint.
    RKnee,
    /// r_talocrural: the right ankle joint.
    RTalocrural,
    /// r_metatarsophalangeal_2: the right ball-of-foot joint, at the base of the second toe.
    RMetatarsophalangeal2,
    /// vl5: the joint at the fifth lumbar vertebra, low in the back; it bends the whole upper body.
    Vl5,
    /// skullbase: the joint between neck and skull; it turns the head.
    Skullbase,
    /// l_shoulder: the left shoulder joint.
    LShoulder,
    /// l_elbow: the left elbow joint.
    LElbow,
    /// l_radiocarpal: the left wrist joint.
    LRadiocarpal,
    /// r_shoulder: the right shoulder joint.
    RShoulder,
    /// r_elbow: the right elbow joint.
    RElbow,
    /// r_radiocarpal: the right wrist joint.
    RRadiocarpal,
}

/// Number of LOA-1 joints.
pub const JOINT_COUNT: usize = 18;

impl Joint {
    /// All LOA-1 joints in declaration (parent-first) order.
    pub const ALL: [Joint; JOINT_COUNT] = [
        Joint::HumanoidRoot,
        Joint::Sacroiliac,
        Joint::LHip,
        Joint::LKnee,
        Joint::LTalocrural,
        Joint::LMetatarsophalangeal2,
        Joint::RHip,
        Joint::RKnee,
        Joint::RTalocrural,
        Joint::RMetatarsophalangeal2,
        Joint::Vl5,
        Joint::Skullbase,
        Joint::LShoulder,
        Joint::LElbow,
        Joint::LRadiocarpal,
        Joint::RShoulder,
        Joint::RElbow,
        Joint::RRadiocarpal,
    ];

    /// Index into per-joint arrays.
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The canonical HAnim 2.0 name.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Joint::HumanoidRoot => "humanoid_root",
            Joint::Sacroiliac => "sacroiliac",
            Joint::LHip => "l_hip",
            Joint::LKnee => "l_knee",
            Joint::LTalocrural => "l_talocrural",
            Joint::LMetatarsophalangeal2 => "l_metatarsophalangeal_2",
            Joint::RHip => "r_hip",
            Joint::RKnee => "r_knee",
            Joint::RTalocrural => "r_talocrural",
            Joint::RMetatarsophalangeal2 => "r_metatarsophalangeal_2",
            Joint::Vl5 => "vl5",
            Joint::Skullbase => "skullbase",
            Joint::LShoulder => "l_shoulder",
            Joint::LElbow => "l_elbow",
            Joint::LRadiocarpal => "l_radiocarpal",
            Joint::RShoulder => "r_shoulder",
            Joint::RElbow => "r_elbow",
            Joint::RRadiocarpal => "r_radiocarpal",
        }
    }

    /// The LOA-1 joint for a canonical HAnim 2.0 name.
    #[must_use]
    pub fn from_canonical(name: &str) -> Option<Joint> {
        Joint::ALL.into_iter().find(|j| j.name() == name)
    }

    /// The LOA-1 joint for any accepted spelling (canonical name or 1.x/200x alias).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Joint> {
        super::names::canonical(name).and_then(Joint::from_canonical)
    }

    /// Parent in the standard LOA-1 tree (ISO/IEC 19774-1 Figure 4.10). A model file may
    /// differ; [`super::Body`] keeps the model's own tree.
    #[must_use]
    pub const fn standard_parent(self) -> Option<Joint> {
        use Joint::*;
        match self {
            HumanoidRoot => None,
            Sacroiliac | Vl5 => Some(HumanoidRoot),
            LHip | RHip => Some(Sacroiliac),
            LKnee => Some(LHip),
            LTalocrural => Some(LKnee),
            LMetatarsophalangeal2 => Some(LTalocrural),
            RKnee => Some(RHip),
            RTalocrural => Some(RKnee),
            RMetatarsophalangeal2 => Some(RTalocrural),
            Skullbase | LShoulder | RShoulder => Some(Vl5),
            LElbow => Some(LShoulder),
            LRadiocarpal => Some(LElbow),
            RElbow => Some(RShoulder),
            RRadiocarpal => Some(RElbow),
        }
    }

    /// The segment this joint moves (the joint's child segment in H-Anim terms).
    #[must_use]
    pub const fn segment(self) -> Segment {
        Segment::ALL[self.index()]
    }

    /// Default centre from the HAnim 2.0 tables, metres.
    #[must_use]
    pub fn default_center(self) -> DVec3 {
        let c = super::names::resolve(self.name())
            .and_then(|j| j.default_center)
            .expect("every LOA-1 joint has a default centre in the HAnim 2.0 table");
        DVec3::from_array(c)
    }
}

impl fmt::Display for Joint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An LOA-1 segment: the body part a joint moves. Same indexing as [`Joint`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Segment {
    /// sacrum: the base of the spine, moved by humanoid_root; the root segment of the body.
    Sacrum,
    /// pelvis: the hip bones, moved by sacroiliac; the legs hang from it.
    Pelvis,
    /// l_thigh: the left thigh, from hip to knee.
    LThigh,
    /// l_calf: the left lower leg (shank), from knee to ankle.
    LCalf,
    /// l_hindfoot: the back of the left foot (heel and ankle bone), from ankle to ball of foot.
    LHindfoot,
    /// l_middistal: the front of the left foot: the toes beyond the ball of the foot.
    LMiddistal,
    /// r_thigh: the right thigh, from hip to knee.
    RThigh,
    /// r_calf: the right lower leg (shank), from knee to ankle.
    RCalf,
    /// r_hindfoot: the back of the right foot (heel and ankle bone), from ankle to ball of foot.
    RHindfoot,
    /// r_middistal: the front of the right foot: the toes beyond the ball of the foot.
    RMiddistal,
    /// l5: the upper body (torso, from the fifth lumbar vertebra up), moved by vl5; arms and head hang from it.
    L5,
    /// skull: the head, moved by skullbase.
    Skull,
    /// l_upperarm: the left upper arm, from shoulder to elbow.
    LUpperarm,
    /// l_forearm: the left forearm, from elbow to wrist.
    LForearm,
    /// l_hand: the left hand, from the wrist on.
    LHand,
    /// r_upperarm: the right upper arm, from shoulder to elbow.
    RUpperarm,
    /// r_forearm: the right forearm, from elbow to wrist.
    RForearm,
    /// r_hand: the right hand, from the wrist on.
    RHand,
}

impl Segment {
    /// All LOA-1 segments, indexed like [`Joint::ALL`].
    pub const ALL: [Segment; JOINT_COUNT] = [
        Segment::Sacrum,
        Segment::Pelvis,
        Segment::LThigh,
        Segment::LCalf,
        Segment::LHindfoot,
        Segment::LMiddistal,
        Segment::RThigh,
        Segment::RCalf,
        Segment::RHindfoot,
        Segment::RMiddistal,
        Segment::L5,
        Segment::Skull,
        Segment::LUpperarm,
        Segment::LForearm,
        Segment::LHand,
        Segment::RUpperarm,
        Segment::RForearm,
        Segment::RHand,
    ];

    /// Index into per-segment arrays; equal to the index of the segment's [`Joint`].
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The joint that moves this segment.
    #[must_use]
    pub const fn joint(self) -> Joint {
        Joint::ALL[self.index()]
    }

    /// The segment name of the LOA-1 hierarchy figure (ISO/IEC 19774-1 Figure 4.10).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Segment::Sacrum => "sacrum",
            Segment::Pelvis => "pelvis",
            Segment::LThigh => "l_thigh",
            Segment::LCalf => "l_calf",
            Segment::LHindfoot => "l_hindfoot",
            Segment::LMiddistal => "l_middistal",
            Segment::RThigh => "r_thigh",
            Segment::RCalf => "r_calf",
            Segment::RHindfoot => "r_hindfoot",
            Segment::RMiddistal => "r_middistal",
            Segment::L5 => "l5",
            Segment::Skull => "skull",
            Segment::LUpperarm => "l_upperarm",
            Segment::LForearm => "l_forearm",
            Segment::LHand => "l_hand",
            Segment::RUpperarm => "r_upperarm",
            Segment::RForearm => "r_forearm",
            Segment::RHand => "r_hand",
        }
    }

    /// Other accepted spellings: the HAnim 2.0 segment names of the alias table.
    #[must_use]
    pub const fn aliases(self) -> &'static [&'static str] {
        match self {
            Segment::LHindfoot => &["l_talus"],
            Segment::RHindfoot => &["r_talus"],
            Segment::LMiddistal => &["l_tarsal_proximal_phalanx_2"],
            Segment::RMiddistal => &["r_tarsal_proximal_phalanx_2"],
            Segment::Skull => &["head"],
            Segment::LHand => &["l_carpal"],
            Segment::RHand => &["r_carpal"],
            _ => &[],
        }
    }

    /// The segment for a name or alias.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Segment> {
        Segment::ALL.into_iter().find(|s| s.name() == name || s.aliases().contains(&name))
    }

    /// The limb this segment belongs to and whether it is the limb's upper part (between root
    /// and middle joint) or lower part (middle joint and beyond).
    #[must_use]
    pub const fn limb_part(self) -> Option<(Limb, LimbPart)> {
        use Segment::*;
        Some(match self {
            LUpperarm => (Limb::LArm, LimbPart::Upper),
            LForearm | LHand => (Limb::LArm, LimbPart::Lower),
            RUpperarm => (Limb::RArm, LimbPart::Upper),
            RForearm | RHand => (Limb::RArm, LimbPart::Lower),
            LThigh => (Limb::LLeg, LimbPart::Upper),
            LCalf | LHindfoot | LMiddistal => (Limb::LLeg, LimbPart::Lower),
            RThigh => (Limb::RLeg, LimbPart::Upper),
            RCalf | RHindfoot | RMiddistal => (Limb::RLeg, LimbPart::Lower),
            Sacrum | Pelvis | L5 | Skull => return None,
        })
    }
}

impl fmt::Display for Segment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A root–middle–end limb.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Limb {
    /// The left arm: l_shoulder–l_elbow–l_radiocarpal.
    LArm,
    /// The right arm: r_shoulder–r_elbow–r_radiocarpal.
    RArm,
    /// The left leg: l_hip–l_knee–l_talocrural.
    LLeg,
    /// The right leg: r_hip–r_knee–r_talocrural.
    RLeg,
}

/// Which part of a limb a segment is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LimbPart {
    /// Between the root and middle joints (upper arm, thigh).
    Upper,
    /// The middle joint and beyond (forearm, hand, shank, foot).
    Lower,
}

impl Limb {
    /// All four limbs, in declaration order (left arm, right arm, left leg, right leg).
    pub const ALL: [Limb; 4] = [Limb::LArm, Limb::RArm, Limb::LLeg, Limb::RLeg];

    /// The limb's place in [`Limb::ALL`].
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// `l_arm`, `r_arm`, `l_leg`, `r_leg`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Limb::LArm => "l_arm",
            Limb::RArm => "r_arm",
            Limb::LLeg => "l_leg",
            Limb::RLeg => "r_leg",
        }
    }

    /// The limb named `l_arm`, `r_arm`, `l_leg` or `r_leg`; `None` for any other name.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Limb> {
        Limb::ALL.into_iter().find(|l| l.name() == name)
    }

    /// (root, middle, end): shoulder–elbow–wrist or hip–knee–ankle.
    #[must_use]
    pub const fn joints(self) -> (Joint, Joint, Joint) {
        match self {
            Limb::LArm => (Joint::LShoulder, Joint::LElbow, Joint::LRadiocarpal),
            Limb::RArm => (Joint::RShoulder, Joint::RElbow, Joint::RRadiocarpal),
            Limb::LLeg => (Joint::LHip, Joint::LKnee, Joint::LTalocrural),
            Limb::RLeg => (Joint::RHip, Joint::RKnee, Joint::RTalocrural),
        }
    }

    /// Whether the limb is an arm (not a leg).
    #[must_use]
    pub const fn is_arm(self) -> bool {
        matches!(self, Limb::LArm | Limb::RArm)
    }
}

impl fmt::Display for Limb {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A set of limbs, e.g. those the main motion leaves free or those under a reflex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct LimbSet([bool; 4]);

impl LimbSet {
    /// No limb.
    pub const EMPTY: LimbSet = LimbSet([false; 4]);
    /// All four limbs.
    pub const ALL: LimbSet = LimbSet([true; 4]);
    /// Both arms.
    pub const ARMS: LimbSet = LimbSet([true, true, false, false]);
    /// Both legs.
    pub const LEGS: LimbSet = LimbSet([false, false, true, true]);

    /// The limbs for which `f` holds.
    pub fn from_fn(f: impl FnMut(Limb) -> bool) -> LimbSet {
        LimbSet(Limb::ALL.map(f))
    }

    /// Whether `limb` is in the set.
    #[must_use]
    pub const fn contains(self, limb: Limb) -> bool {
        self.0[limb.index()]
    }

    /// Whether every limb of `other` is in the set.
    #[must_use]
    pub fn contains_all(self, other: LimbSet) -> bool {
        Limb::ALL.iter().all(|&l| !other.contains(l) || self.contains(l))
    }

    /// Whether some limb of `other` is in the set.
    #[must_use]
    pub fn intersects(self, other: LimbSet) -> bool {
        Limb::ALL.iter().any(|&l| other.contains(l) && self.contains(l))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declaration_order_is_parent_first() {
        for j in Joint::ALL {
            assert_eq!(Joint::ALL[j.index()], j);
            if let Some(p) = j.standard_parent() {
                assert!(p.index() < j.index(), "{p} must precede {j}");
            }
        }
    }

    #[test]
    fn standard_parents_match_the_hanim_table() {
        // The table's parents are the full hierarchy; LOA-1's parent is the nearest LOA<=1
        // ancestor in it.
        for j in Joint::ALL {
            let mut up = super::super::names::resolve(j.name()).unwrap().parent;
            let loa1_parent = loop {
                match up {
                    None => break None,
                    Some(p) => {
                        if let Some(pj) = Joint::from_canonical(p) {
                            break Some(pj);
                        }
                        up = super::super::names::resolve(p).unwrap().parent;
                    }
                }
            };
            assert_eq!(loa1_parent, j.standard_parent(), "{j}");
        }
    }

    #[test]
    fn limb_sets_are_indexed_by_limb() {
        for (k, l) in Limb::ALL.into_iter().enumerate() {
            assert_eq!(l.index(), k);
            assert_eq!(LimbSet::ARMS.contains(l), l.is_arm());
            assert_eq!(LimbSet::LEGS.contains(l), !l.is_arm());
            assert_eq!(LimbSet::from_fn(|m| m == l), LimbSet::from_fn(|m| m.index() == k));
        }
        let left_arm = LimbSet::from_fn(|l| l == Limb::LArm);
        assert!(LimbSet::ALL.contains_all(LimbSet::LEGS) && !LimbSet::ARMS.contains_all(LimbSet::LEGS));
        assert!(left_arm.intersects(LimbSet::ARMS) && !left_arm.intersects(LimbSet::LEGS));
        assert!(LimbSet::EMPTY.contains_all(LimbSet::EMPTY) && !LimbSet::EMPTY.intersects(LimbSet::ALL));
    }

    #[test]
    fn names_round_trip_and_aliases_resolve() {
        for j in Joint::ALL {
            assert_eq!(Joint::from_canonical(j.name()), Some(j));
            assert_eq!(Joint::from_name(j.name()), Some(j));
        }
        assert_eq!(Joint::from_name("HumanoidRoot"), Some(Joint::HumanoidRoot));
        assert_eq!(Joint::from_name("r_wrist"), Some(Joint::RRadiocarpal));
        assert_eq!(Joint::from_name("l_midtarsal"), Some(Joint::LMetatarsophalangeal2));
        assert_eq!(Joint::from_name("vl1"), None, "vl1 is a real joint, but not LOA-1");
        for s in Segment::ALL {
            assert_eq!(Segment::from_name(s.name()), Some(s));
            assert_eq!(s.joint().segment(), s);
        }
        assert_eq!(Segment::from_name("l_carpal"), Some(Segment::LHand));
    }
}
