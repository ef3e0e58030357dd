//! Which BVH joint drives which LOA-1 joint: name maps for the naming schemes mocap comes in.
//!
//! A name is normalised (namespace and tool prefixes such as `mixamorig:`, `DEF-`, `Bip01 `,
//! `J_Bip_L_` dropped; split at `_ . - space` and camel-case; a side token `l/left/r/right` at
//! either end, or an `l`/`r` glued to a known part as in CMU's `lhand`, taken off), then its
//! part looked up. Two words mean different things in different schemes: `Shoulder` is the
//! clavicle when the rig also has an upper-arm joint on that side (CMU MotionBuilder, Mixamo,
//! Blender, Unity) and the shoulder joint otherwise (CMU 3dsMax, SMPL, Kinect); `Leg` is the
//! shin when there is an upper-leg joint (MotionBuilder `LeftUpLeg`/`LeftLeg`) and the thigh
//! otherwise.

use std::collections::BTreeMap;

use super::bvh::Bvh;
use crate::skeleton::{JOINT_COUNT, Joint};

/// The naming scheme a rig was recognised as (informational: the mapping is per name).
#[must_use]
pub(crate) fn scheme_name(bvh: &Bvh) -> &'static str {
    let has = |f: &dyn Fn(&str) -> bool| bvh.joints.iter().any(|j| f(&j.name));
    let lower = |s: &str| s.to_ascii_lowercase();
    if has(&|n| lower(n).starts_with("mixamorig")) {
        "Mixamo"
    } else if has(&|n| lower(n).starts_with("bip01") || lower(n).starts_with("bip001")) {
        "3ds Max Biped"
    } else if has(&|n| n.starts_with("J_Bip_")) {
        "VRM"
    } else if has(&|n| n == "LeftUpLeg") && has(&|n| n == "LeftArm") {
        "CMU MotionBuilder"
    } else if has(&|n| n == "LeftHip") && has(&|n| n == "LeftCollar" || n == "LeftElbow") {
        "CMU 3dsMax"
    } else if has(&|n| n.ends_with(".L") || n.ends_with(".R")) {
        "Blender"
    } else if has(&|n| n == "upperarm_l" || n == "calf_l") {
        "Unreal"
    } else if has(&|n| n == "L_Hip" || n == "L_Knee") {
        "SMPL"
    } else if has(&|n| n == "HipLeft" || n == "KneeLeft") {
        "Kinect"
    } else if has(&|n| n == "LeftUpperLeg" || n == "LeftLowerArm") {
        "Unity Humanoid"
    } else if has(&|n| Joint::from_name(n).is_some_and(|j| j != Joint::HumanoidRoot)) {
        "H-Anim"
    } else {
        "unknown"
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// What a joint name denotes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    /// The hips; the rank orders `hips` before `pelvis` before `root` when a rig has several.
    Root(u8),
    /// Lower back to chest: vl5 takes the deepest.
    Spine,
    /// Neck joints: skullbase takes the deepest, when there is no head joint.
    Neck,
    Head,
    Clavicle,
    /// `shoulder`: clavicle or shoulder joint, by the rest of the rig.
    Shoulder,
    UpperArm,
    Forearm,
    Hand,
    /// `hip` with a side: the hip joint.
    Thigh,
    /// `leg`: shin or thigh, by the rest of the rig.
    Leg,
    Shin,
    Foot,
    Toe,
    /// Known, and not an LOA-1 joint (fingers, twist bones, the pelvis bones, end markers).
    Ignored,
    /// A name the tables know as an H-Anim joint.
    HAnim(Joint),
}

/// Tool and namespace prefixes dropped before a name is read.
const PREFIXES: [&str; 9] =
    ["mixamorig", "def-", "org-", "mch-", "bip001", "bip01", "j_bip_", "cc_base_", "character1_"];

fn part_of_word(word: &str) -> Option<Part> {
    use Part::*;
    Some(match word {
        "hips" | "hip" | "hipcenter" | "spinebase" | "humanoidroot" => Root(0),
        "pelvis" => Root(1),
        "root" => Root(2),
        "spine" | "chest" | "upperchest" | "lowerback" | "upperback" | "thorax" | "abdomen" | "torso"
        | "back" | "spinemid" | "spineshoulder" | "waist" | "spinelower" | "spineupper" => Spine,
        "neck" | "lowerneck" | "upperneck" => Neck,
        "head" | "skull" => Head,
        "clavicle" | "collar" | "collarbone" => Clavicle,
        "shoulder" => Shoulder,
        "arm" | "upperarm" | "uparm" | "humerus" => UpperArm,
        "forearm" | "lowerarm" | "elbow" | "radius" => Forearm,
        "hand" | "wrist" => Hand,
        "upleg" | "upperleg" | "thigh" | "femur" => Thigh,
        "leg" => Leg,
        "lowerleg" | "lowleg" | "shin" | "calf" | "knee" | "tibia" | "shank" => Shin,
        "foot" | "ankle" => Foot,
        "toe" | "toes" | "toebase" | "ball" => Toe,
        _ => return None,
    })
}

/// Words that mark a joint as known but not LOA-1.
fn is_ignored_word(word: &str) -> bool {
    const IGNORED: [&str; 21] = [
        "hipjoint",
        "finger",
        "fingers",
        "fingerbase",
        "thumb",
        "index",
        "middle",
        "ring",
        "pinky",
        "little",
        "twist",
        "roll",
        "end",
        "site",
        "face",
        "eye",
        "jaw",
        "nub",
        "handindex",
        "top",
        "tip",
    ];
    IGNORED.iter().any(|w| word.starts_with(w))
}

/// Splits at separators and camel-case boundaries, lower-cased.
fn tokens(name: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let chars: Vec<char> = name.chars().collect();
    let mut cur = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphanumeric() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        let prev = i.checked_sub(1).map(|k| chars[k]);
        let next = chars.get(i + 1).copied();
        let boundary = match prev {
            Some(p) if p.is_alphanumeric() => {
                // aB → a|B; ABc → A|Bc; digits stay with the word before them (`Spine1`).
                (p.is_lowercase() && c.is_uppercase())
                    || (p.is_uppercase() && c.is_uppercase() && next.is_some_and(char::is_lowercase))
                    || (p.is_ascii_digit() && c.is_alphabetic())
            }
            _ => false,
        };
        if boundary && !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
        cur.extend(c.to_lowercase());
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The side and part of a name; `None` for a name the tables do not know.
fn classify(name: &str) -> Option<(Option<Side>, Part)> {
    // H-Anim names (and 1.x aliases) first: `l_hip` is H-Anim's hip, whatever the words say.
    if let Some(j) = Joint::from_name(name) {
        return Some((None, Part::HAnim(j)));
    }
    let mut s = name.rsplit([':', '|']).next().unwrap_or(name).trim().to_owned();
    loop {
        let lower = s.to_ascii_lowercase();
        let Some(p) = PREFIXES.iter().find(|p| lower.starts_with(**p)) else { break };
        s = s[p.len()..]
            .trim_start_matches(|c: char| c.is_ascii_digit() || matches!(c, '_' | ' ' | ':'))
            .to_owned();
    }
    let mut words = tokens(&s);
    let side_of = |w: &str| match w {
        "l" | "left" => Some(Side::Left),
        "r" | "right" => Some(Side::Right),
        _ => None,
    };
    let mut side = None;
    if words.len() > 1 && matches!(words[0].as_str(), "c" | "center" | "centre" | "mid") {
        words.remove(0);
    }
    if words.len() > 1 {
        if let Some(sd) = side_of(&words[0]) {
            side = Some(sd);
            words.remove(0);
        } else if let Some(sd) = side_of(words.last().map_or("", String::as_str)) {
            side = Some(sd);
            words.pop();
        }
    }
    if words.is_empty() {
        return None;
    }
    let base: String = words.concat();
    // Trailing digits of chain joints (`Spine1`, `spine001`, `Neck01`, `Toe0`).
    let stem = base.trim_end_matches(|c: char| c.is_ascii_digit()).to_owned();
    if words.iter().any(|w| is_ignored_word(w)) || is_ignored_word(&stem) {
        return Some((side, Part::Ignored));
    }
    if let Some(part) = part_of_word(&base).or_else(|| part_of_word(&stem)) {
        return Some((side, with_side(side, part)));
    }
    // CMU's glued sides: `lhand`, `rfemur`, `LFingers` (already ignored above).
    if side.is_none() && words.len() == 1 {
        for (prefix, sd) in [("l", Side::Left), ("r", Side::Right)] {
            if let Some(rest) = stem.strip_prefix(prefix)
                && let Some(part) = part_of_word(rest)
                && !matches!(part, Part::Root(_))
            {
                return Some((Some(sd), part));
            }
            if let Some(rest) = base.strip_prefix(prefix)
                && is_ignored_word(rest)
            {
                return Some((Some(sd), Part::Ignored));
            }
        }
    }
    None
}

/// A sided `hip` is the hip joint (`LeftHip`, `L_Hip`, `HipLeft`); another sided root word is a
/// hip bone (`pelvis.L`); a limb word without a side is not a limb.
fn with_side(side: Option<Side>, part: Part) -> Part {
    match (side, part) {
        (Some(_), Part::Root(0)) => Part::Thigh,
        (Some(_), Part::Root(_)) => Part::Ignored,
        (None, p) if is_sided(p) => Part::Ignored,
        (_, p) => p,
    }
}

fn is_sided(p: Part) -> bool {
    use Part::*;
    matches!(p, Clavicle | Shoulder | UpperArm | Forearm | Hand | Thigh | Leg | Shin | Foot | Toe)
}

/// How the rig maps onto the LOA-1 joints.
#[derive(Debug, Clone, PartialEq)]
pub struct RigMap {
    /// The BVH joint driving each LOA-1 joint, indexed by [`Joint::index`].
    pub source: [Option<usize>; JOINT_COUNT],
    /// Recognised naming scheme, e.g. `CMU MotionBuilder`, or `custom` with a scenario map.
    pub scheme: String,
    /// BVH joints whose names nothing recognised (and no custom map named).
    pub unrecognised: Vec<String>,
}

/// Why a rig could not be mapped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    /// Joints the puppet actuates have no BVH joint driving them.
    #[error(
        "cannot map the rig ({scheme} naming) onto the puppet: no BVH joint for {}{}; give the scenario a `map = {{ \"<BVH joint>\" = \"<H-Anim joint>\", … }}`",
        missing.join(", "),
        if unrecognised.is_empty() { String::new() } else { format!(" (not recognised: {})", list(unrecognised)) }
    )]
    Unmapped {
        /// The naming scheme the rig was recognised as.
        scheme: String,
        /// H-Anim names of the required joints left without a BVH joint.
        missing: Vec<&'static str>,
        /// BVH joints whose names nothing recognised.
        unrecognised: Vec<String>,
    },
    /// A custom map entry names a BVH joint the file does not have.
    #[error("the BVH has no joint `{name}`")]
    NoSuchJoint {
        /// The BVH joint name given.
        name: String,
    },
    /// A custom map entry's value is not an LOA-1 joint name (nor "").
    #[error(
        "`{value}` is not an LOA-1 joint name (H-Anim names and aliases, or \"\" to ignore the BVH joint)"
    )]
    NotLoa1 {
        /// The value given.
        value: String,
    },
    /// Two custom map entries name the same LOA-1 joint.
    #[error("{joint} is mapped from both `{first}` and `{second}`")]
    Twice {
        /// The LOA-1 joint's H-Anim name.
        joint: &'static str,
        /// The BVH joint mapped onto it first.
        first: String,
        /// The BVH joint mapped onto it again.
        second: String,
    },
    /// A joint's BVH joint is not a descendant of its parent joint's BVH joint, so its local
    /// rotation would mean nothing.
    #[error("{joint}'s BVH joint `{child}` is not below {parent}'s `{parent_source}` in the BVH hierarchy")]
    NotBelow {
        /// The LOA-1 joint's H-Anim name.
        joint: &'static str,
        /// The BVH joint mapped onto it.
        child: String,
        /// H-Anim name of its nearest mapped LOA-1 ancestor.
        parent: &'static str,
        /// The BVH joint mapped onto that ancestor.
        parent_source: String,
    },
}

fn list(names: &[String]) -> String {
    const SHOWN: usize = 12;
    let mut s = names.iter().take(SHOWN).map(String::as_str).collect::<Vec<_>>().join(", ");
    if names.len() > SHOWN {
        s.push_str(&format!(" and {} more", names.len() - SHOWN));
    }
    s
}

/// Which LOA-1 joints a mapped rig must provide: the puppet's actuated limb joints (shoulders,
/// elbows, hips, knees). The root always has a source (the file's root when none is named so);
/// others with no BVH joint are held at rest.
pub(crate) const REQUIRED: [Joint; 8] = [
    Joint::LHip,
    Joint::LKnee,
    Joint::RHip,
    Joint::RKnee,
    Joint::LShoulder,
    Joint::LElbow,
    Joint::RShoulder,
    Joint::RElbow,
];

/// Maps `bvh`'s joints onto LOA-1 joints. `custom` (BVH name → H-Anim name, or "" to ignore a
/// joint) is applied first; its entries must name joints of the file. `needed(j)` tells whether
/// the puppet actuates `j`: a needed required joint (hip, knee, shoulder, elbow) left without a
/// source is an error listing every such joint and the names nobody recognised.
pub fn map_rig(
    bvh: &Bvh,
    custom: &BTreeMap<String, String>,
    needed: impl Fn(Joint) -> bool,
) -> Result<RigMap, (Option<String>, RigError)> {
    let mut source: [Option<usize>; JOINT_COUNT] = [None; JOINT_COUNT];
    let mut named = vec![false; bvh.joints.len()];
    for (name, value) in custom {
        let at = |e| (Some(name.clone()), e);
        let i = bvh.joint_index(name).ok_or_else(|| at(RigError::NoSuchJoint { name: name.clone() }))?;
        named[i] = true;
        if value.is_empty() {
            continue;
        }
        let j = Joint::from_name(value).ok_or_else(|| at(RigError::NotLoa1 { value: value.clone() }))?;
        if let Some(first) = source[j.index()] {
            return Err(at(RigError::Twice {
                joint: j.name(),
                first: bvh.joints[first].name.clone(),
                second: name.clone(),
            }));
        }
        source[j.index()] = Some(i);
    }

    let classes: Vec<Option<(Option<Side>, Part)>> =
        bvh.joints.iter().enumerate().map(|(i, j)| if named[i] { None } else { classify(&j.name) }).collect();
    let has = |side: Side, parts: &[Part]| {
        classes.iter().any(|c| matches!(c, Some((Some(s), p)) if *s == side && parts.contains(p)))
    };
    let mut unrecognised = Vec::new();
    // Candidates per LOA-1 joint, in file order.
    let mut candidates: [Vec<usize>; JOINT_COUNT] = Default::default();
    for (i, c) in classes.iter().enumerate() {
        if named[i] {
            continue;
        }
        let Some((side, part)) = *c else {
            unrecognised.push(bvh.joints[i].name.clone());
            continue;
        };
        let sided = |l: Joint, r: Joint| match side {
            Some(Side::Left) => Some(l),
            Some(Side::Right) => Some(r),
            None => None,
        };
        let s = side.unwrap_or(Side::Left);
        let joint = match part {
            Part::HAnim(j) => Some(j),
            Part::Root(_) => Some(Joint::HumanoidRoot),
            Part::Spine => Some(Joint::Vl5),
            Part::Neck | Part::Head => Some(Joint::Skullbase),
            Part::Clavicle | Part::Ignored => None,
            Part::Shoulder if has(s, &[Part::UpperArm]) => None,
            Part::Shoulder | Part::UpperArm => sided(Joint::LShoulder, Joint::RShoulder),
            Part::Forearm => sided(Joint::LElbow, Joint::RElbow),
            Part::Hand => sided(Joint::LRadiocarpal, Joint::RRadiocarpal),
            Part::Leg if has(s, &[Part::Thigh]) => sided(Joint::LKnee, Joint::RKnee),
            Part::Thigh | Part::Leg => sided(Joint::LHip, Joint::RHip),
            Part::Shin => sided(Joint::LKnee, Joint::RKnee),
            Part::Foot => sided(Joint::LTalocrural, Joint::RTalocrural),
            Part::Toe => sided(Joint::LMetatarsophalangeal2, Joint::RMetatarsophalangeal2),
        };
        if let Some(j) = joint {
            candidates[j.index()].push(i);
        }
        // `Head` beats `Neck` for skullbase: a head joint's rotation includes the neck's.
        if part == Part::Head {
            candidates[Joint::Skullbase.index()].retain(|&k| matches!(classes[k], Some((_, Part::Head))));
        }
    }
    let head_found =
        candidates[Joint::Skullbase.index()].iter().any(|&k| matches!(classes[k], Some((_, Part::Head))));
    if head_found {
        candidates[Joint::Skullbase.index()].retain(|&k| matches!(classes[k], Some((_, Part::Head))));
    }
    for j in Joint::ALL {
        if source[j.index()].is_some() {
            continue;
        }
        let c = &candidates[j.index()];
        let depth = |k: &usize| bvh.joints[*k].depth;
        let rank = |k: &usize| match classes[*k] {
            Some((_, Part::Root(r))) => (r, bvh.joints[*k].depth),
            _ => (u8::MAX, bvh.joints[*k].depth),
        };
        source[j.index()] = match j {
            Joint::HumanoidRoot => c.iter().copied().min_by_key(rank),
            // Chains: the deepest carries the whole chain's rotation.
            Joint::Vl5 | Joint::Skullbase => c.iter().copied().max_by_key(depth),
            // Limbs: the nearest the root (the wrist before the hand bone below it).
            _ => c.iter().copied().min_by_key(depth),
        };
    }
    // The root: the hips if named so, else the file's root.
    if source[Joint::HumanoidRoot.index()].is_none() {
        source[Joint::HumanoidRoot.index()] = Some(0);
    }
    if source[Joint::Sacroiliac.index()].is_none() {
        source[Joint::Sacroiliac.index()] = source[Joint::HumanoidRoot.index()];
    }
    let scheme = if custom.is_empty() {
        scheme_name(bvh).to_owned()
    } else {
        format!("custom + {}", scheme_name(bvh))
    };
    let missing: Vec<&'static str> =
        REQUIRED.iter().filter(|j| needed(**j) && source[j.index()].is_none()).map(|j| j.name()).collect();
    if !missing.is_empty() {
        return Err((None, RigError::Unmapped { scheme, missing, unrecognised }));
    }
    // A joint's source must lie below its parent's (else its local rotation means nothing).
    for j in Joint::ALL {
        let (Some(parent), Some(child)) = (j.standard_parent(), source[j.index()]) else { continue };
        let Some(ps) = nearest_mapped_ancestor(&source, parent) else { continue };
        if !bvh.is_ancestor(ps.1, child) {
            let key = bvh.joints[child].name.clone();
            let in_custom = custom.contains_key(&key);
            return Err((
                in_custom.then_some(key.clone()),
                RigError::NotBelow {
                    joint: j.name(),
                    child: key,
                    parent: ps.0.name(),
                    parent_source: bvh.joints[ps.1].name.clone(),
                },
            ));
        }
    }
    Ok(RigMap { source, scheme, unrecognised })
}

fn nearest_mapped_ancestor(source: &[Option<usize>; JOINT_COUNT], joint: Joint) -> Option<(Joint, usize)> {
    let mut j = Some(joint);
    while let Some(k) = j {
        if let Some(s) = source[k.index()] {
            return Some((k, s));
        }
        j = k.standard_parent();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn class(name: &str) -> Option<(Option<Side>, Part)> {
        classify(name)
    }

    #[test]
    fn names_of_the_common_schemes() {
        use Part::*;
        let l = Some(Side::Left);
        let r = Some(Side::Right);
        type Case = (&'static str, Option<(Option<Side>, Part)>);
        let cases: [Case; 38] = [
            ("Hips", Some((None, Root(0)))),
            ("mixamorig:Hips", Some((None, Root(0)))),
            ("mixamorig:LeftUpLeg", Some((l, Thigh))),
            ("mixamorig1:RightForeArm", Some((r, Forearm))),
            ("mixamorig_LeftLeg", Some((l, Leg))),
            ("LeftUpLeg", Some((l, Thigh))),
            ("LHipJoint", Some((l, Ignored))),
            ("LeftHandIndex1", Some((l, Ignored))),
            ("LThumb", Some((l, Ignored))),
            ("RightToeBase", Some((r, Toe))),
            ("Spine1", Some((None, Spine))),
            ("Neck1", Some((None, Neck))),
            ("LeftHip", Some((l, Thigh))),
            ("LeftKnee", Some((l, Shin))),
            ("LeftCollar", Some((l, Clavicle))),
            ("lhand", Some((l, Hand))),
            ("LFingers", Some((l, Ignored))),
            ("lowerback", Some((None, Spine))),
            ("Chest2", Some((None, Spine))),
            ("thigh.L", Some((l, Thigh))),
            ("shin.R", Some((r, Shin))),
            ("upper_arm.L", Some((l, UpperArm))),
            ("spine.001", Some((None, Spine))),
            ("pelvis.L", Some((l, Ignored))),
            ("DEF-forearm.L", Some((l, Forearm))),
            ("Bip01 L Thigh", Some((l, Thigh))),
            ("Bip01 R Calf", Some((r, Shin))),
            ("upperarm_l", Some((l, UpperArm))),
            ("calf_r", Some((r, Shin))),
            ("L_Hip", Some((l, Thigh))),
            ("KneeLeft", Some((l, Shin))),
            ("J_Bip_L_UpperLeg", Some((l, Thigh))),
            ("LeftLowerArm", Some((l, Forearm))),
            ("mixamorig:HeadTop_End", Some((None, Ignored))),
            ("l_knee", Some((None, HAnim(Joint::LKnee)))),
            ("Bone.003", None),
            ("J_Bip_C_Hips", Some((None, Root(0)))),
            ("CC_Base_Pelvis", Some((None, Root(1)))),
        ];
        for (name, want) in cases {
            assert_eq!(class(name), want, "{name}");
        }
    }

    #[test]
    fn tokens_split_camel_case_and_separators() {
        assert_eq!(tokens("LeftUpLeg"), ["left", "up", "leg"]);
        assert_eq!(tokens("LHipJoint"), ["l", "hip", "joint"]);
        assert_eq!(tokens("upper_arm.L"), ["upper", "arm", "l"]);
        assert_eq!(tokens("Spine1"), ["spine1"]);
        assert_eq!(tokens("spine.001"), ["spine", "001"]);
    }
}
