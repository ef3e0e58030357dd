//! BVH frames → per-servo joint angles of the puppet, computed once at load.
//!
//! For every frame: the source's world orientations by forward kinematics of its channels; each
//! mapped LOA-1 joint's target orientation in the humanoid frame, `W_root⁻¹ · W_src · C`. The
//! rest correction `C` turns the puppet's rest upper arm and thigh onto the source's (the
//! shortest arc between the bones), so a T-pose rig and H-Anim's arms-down rest, or CMU's
//! 20°-splayed legs, agree; forearm, hand and shin take their limb's correction, the feet none
//! (flat in both rests), trunk and head none (upright in both). Each joint's servos then make as
//! much of its target as they can, relative to what the parent's servos made (so a trunk without
//! a lean servo leaves the arms pointing where the source's do, and the ankle keeps the foot
//! flat whatever the knee could do). A one-servo elbow or knee takes the source's bend instead:
//! the signed angle between the source's two bones about the puppet's hinge axis, less the
//! source's rest bend, so a straight source leg is a straight puppet knee even though H-Anim's
//! rest knee is not geometrically straight. Finally every angle is soft-clamped into its limits
//! and the excess recorded.

use glam::{DQuat, DVec3};

use super::bvh::Bvh;
use super::rig::RigMap;
use crate::puppet::Puppet;
use crate::puppet::decompose::wrap;
use crate::puppet::mapping::{decompose_joint, joint_rotation};
use crate::skeleton::{JOINT_COUNT, Joint};

/// Bones whose rest direction is matched between the rigs: (joint, the joint at its far end).
const ALIGNED: [(Joint, Joint); 4] = [
    (Joint::LShoulder, Joint::LElbow),
    (Joint::RShoulder, Joint::RElbow),
    (Joint::LHip, Joint::LKnee),
    (Joint::RHip, Joint::RKnee),
];

/// Hinges retargeted by their bend: (joint, its parent's joint, the far end of its bone).
const HINGES: [(Joint, Joint, Joint); 4] = [
    (Joint::LElbow, Joint::LShoulder, Joint::LRadiocarpal),
    (Joint::RElbow, Joint::RShoulder, Joint::RRadiocarpal),
    (Joint::LKnee, Joint::LHip, Joint::LTalocrural),
    (Joint::RKnee, Joint::RHip, Joint::RTalocrural),
];

/// Joints whose rest is the same in every rig (feet flat): no correction, whatever the leg's.
const UNCORRECTED: [Joint; 4] =
    [Joint::LTalocrural, Joint::LMetatarsophalangeal2, Joint::RTalocrural, Joint::RMetatarsophalangeal2];

/// Width of the soft limit: within this of a limit, angles bend smoothly (tanh) toward it.
pub(crate) const SOFT_LIMIT_RAD: f64 = 0.087_266_462_599_716_48; // 5°

/// The clamp: the identity inside `[lo + w, hi − w]`, `tanh` toward the limit beyond, with
/// continuous slope; never reaches the limit. `w` is 5° or a quarter of the range if smaller.
#[must_use]
pub(crate) fn soft_clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let w = SOFT_LIMIT_RAD.min((hi - lo) / 4.0);
    if w <= 0.0 {
        return lo;
    }
    if x > hi - w {
        hi - w + w * ((x - (hi - w)) / w).tanh()
    } else if x < lo + w {
        lo + w - w * ((lo + w - x) / w).tanh()
    } else {
        x
    }
}

/// How far a servo's wanted angle went beyond its limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Excess {
    /// Largest excess beyond either limit, radians (0 when never beyond).
    pub max_rad: f64,
    /// Frame of the largest excess.
    pub frame: usize,
    /// Frames beyond a limit.
    pub frames: usize,
}

/// The retargeted clip.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Retargeted {
    /// `frames × servos` joint angles, radians, within limits.
    pub angles: Vec<f64>,
    /// Per servo.
    pub excess: Vec<Excess>,
    /// Root translation from the first frame, puppet metres (zero when in place).
    pub root_translation: Vec<DVec3>,
    /// The source root's orientation per frame (not actuated).
    pub root_rotation: Vec<DQuat>,
    /// Actuated LOA-1 joints the rig has no joint for: held at rest.
    pub held_at_rest: Vec<Joint>,
    /// Length of the source's leg at rest (hip to ankle), metres.
    pub source_leg_m: f64,
}

/// Rest-pose geometry shared by every frame.
pub(crate) struct Rest {
    /// Rest correction per LOA-1 joint (humanoid frame).
    correction: [DQuat; JOINT_COUNT],
    /// Per hinge of [`HINGES`]: the source's rest bone directions (upper, lower; file frame)
    /// and its rest bend, when the source has both bones.
    hinge: [Option<(DVec3, DVec3, f64)>; 4],
}

/// The source joint whose position ends `joint`'s bone: its mapped child if that lies below
/// it, else its End Site, else its first child with a non-zero offset.
fn bone_end(bvh: &Bvh, map: &RigMap, joint: Joint, end: Joint) -> Option<(usize, Option<usize>)> {
    let src = map.source[joint.index()]?;
    if let Some(c) = map.source[end.index()]
        && c != src
        && bvh.is_ancestor(src, c)
    {
        return Some((src, Some(c)));
    }
    Some((src, None))
}

/// The source's rest direction of `joint`'s bone (file frame), if it has one.
fn rest_bone(bvh: &Bvh, rest: &[DVec3], map: &RigMap, joint: Joint, end: Joint) -> Option<DVec3> {
    let (src, child) = bone_end(bvh, map, joint, end)?;
    let d = match child {
        Some(c) => rest[c] - rest[src],
        None => bvh.joints[src].end_site.or_else(|| {
            bvh.joints.iter().find(|j| j.parent == Some(src) && j.offset.length() > 0.0).map(|j| j.offset)
        })?,
    };
    (d.length() > 1e-9).then(|| d.normalize())
}

impl Rest {
    #[must_use]
    pub(crate) fn new(bvh: &Bvh, map: &RigMap, config: &Puppet) -> Rest {
        let rest = bvh.rest_positions();
        let mut own: [Option<DQuat>; JOINT_COUNT] = [None; JOINT_COUNT];
        for (j, end) in ALIGNED {
            let Some(src) = rest_bone(bvh, &rest, map, j, end) else { continue };
            let h = config.body.rest_center(end) - config.body.rest_center(j);
            if h.length() > 1e-9 {
                own[j.index()] = Some(DQuat::from_rotation_arc(h.normalize(), src));
            }
        }
        let mut correction = [DQuat::IDENTITY; JOINT_COUNT];
        for &j in config.body.order() {
            correction[j.index()] = if UNCORRECTED.contains(&j) {
                DQuat::IDENTITY
            } else {
                own[j.index()].unwrap_or_else(|| {
                    config.body.parent(j).map_or(DQuat::IDENTITY, |p| correction[p.index()])
                })
            };
        }
        let mut hinge = [None; 4];
        for (k, (j, parent, end)) in HINGES.into_iter().enumerate() {
            let servos = config.joint_servos[j.index()].as_slice();
            let (Some(upper), Some(lower)) =
                (rest_bone(bvh, &rest, map, parent, j), rest_bone(bvh, &rest, map, j, end))
            else {
                continue;
            };
            if servos.len() == 1 {
                let axis = correction[parent.index()] * config.servos[servos[0]].axis;
                hinge[k] = Some((upper, lower, bend(upper, lower, axis)));
            }
        }
        Rest { correction, hinge }
    }
}

/// The signed angle from `upper` to `lower` about `axis`.
fn bend(upper: DVec3, lower: DVec3, axis: DVec3) -> f64 {
    upper.cross(lower).dot(axis).atan2(upper.dot(lower))
}

/// The source's bone direction of `joint` (to `end`) in frame `f`, in the source root's frame:
/// from joint positions, for checking a retarget.
#[must_use]
pub fn source_bone_direction(bvh: &Bvh, map: &RigMap, f: usize, joint: Joint, end: Joint) -> Option<DVec3> {
    let (src, child) = bone_end(bvh, map, joint, end)?;
    let n = bvh.joints.len();
    let (mut p, mut q) = (vec![DVec3::ZERO; n], vec![DQuat::IDENTITY; n]);
    bvh.world(f, &mut p, &mut q);
    let tip = match child {
        Some(c) => p[c],
        None => p[src] + q[src] * bvh.joints[src].end_site?,
    };
    let root = map.source[Joint::HumanoidRoot.index()]?;
    let d = q[root].inverse() * (tip - p[src]);
    (d.length() > 1e-12).then(|| d.normalize())
}

/// Retargets frames `first..end` of `bvh`. `unit_m` is metres per file unit.
#[must_use]
pub(crate) fn retarget(
    bvh: &Bvh,
    map: &RigMap,
    config: &Puppet,
    frames: std::ops::Range<usize>,
    in_place: bool,
    unit_m: f64,
) -> Retargeted {
    let rest = Rest::new(bvh, map, config);
    let n_servos = config.servos.len();
    let n_frames = frames.len();
    let mut angles = Vec::with_capacity(n_frames * n_servos);
    let mut raw = vec![0.0; n_servos];
    let mut excess = vec![Excess::default(); n_servos];
    let mut root_translation = Vec::with_capacity(n_frames);
    let mut root_rotation = Vec::with_capacity(n_frames);
    let n = bvh.joints.len();
    let (mut p, mut q) = (vec![DVec3::ZERO; n], vec![DQuat::IDENTITY; n]);
    let root_src = map.source[Joint::HumanoidRoot.index()].unwrap_or(0);
    let source_leg_m = leg_length(bvh, map) * unit_m;
    let puppet_leg_m = (config.body.rest_center(Joint::LKnee) - config.body.rest_center(Joint::LHip))
        .length()
        + (config.body.rest_center(Joint::LTalocrural) - config.body.rest_center(Joint::LKnee)).length();
    let to_puppet = if source_leg_m > 0.0 { unit_m * puppet_leg_m / source_leg_m } else { unit_m };
    let mut root0 = None;
    let held_at_rest: Vec<Joint> = Joint::ALL
        .into_iter()
        .filter(|j| !config.joint_servos[j.index()].is_empty() && map.source[j.index()].is_none())
        .collect();
    for f in frames {
        bvh.world(f, &mut p, &mut q);
        let root_q = q[root_src];
        let root_inv = root_q.inverse();
        let p0 = *root0.get_or_insert(p[root_src]);
        root_translation.push(if in_place { DVec3::ZERO } else { (p[root_src] - p0) * to_puppet });
        root_rotation.push(root_q);
        // Target orientations in the humanoid frame; unmapped joints keep their parent's.
        let mut target = [DQuat::IDENTITY; JOINT_COUNT];
        let mut made = [DQuat::IDENTITY; JOINT_COUNT];
        for &j in config.body.order() {
            let i = j.index();
            let parent = config.body.parent(j);
            let parent_target = parent.map_or(DQuat::IDENTITY, |p| target[p.index()]);
            let parent_made = parent.map_or(DQuat::IDENTITY, |p| made[p.index()]);
            let Some(src) = map.source[i].filter(|_| j != Joint::HumanoidRoot) else {
                target[i] = parent_target;
                made[i] = parent_made;
                continue;
            };
            target[i] = (root_inv * q[src] * rest.correction[i]).normalize();
            let servos = config.joint_servos[i].as_slice();
            if servos.is_empty() {
                // Passive: the puppet keeps this joint at rest.
                made[i] = parent_made;
                continue;
            }
            let hinge = HINGES.iter().position(|h| h.0 == j).and_then(|h| rest.hinge[h].map(|r| (h, r)));
            if let Some((h, (upper, lower, rest_bend))) = hinge {
                let parent_src = map.source[HINGES[h].1.index()].unwrap_or(src);
                let axis =
                    q[parent_src] * rest.correction[HINGES[h].1.index()] * config.servos[servos[0]].axis;
                raw[servos[0]] = wrap(bend(q[parent_src] * upper, q[src] * lower, axis) - rest_bend);
            } else if servos.len() == 2
                && let Some(&(_, end)) = ALIGNED.iter().find(|a| a.0 == j)
            {
                // Two servos cannot make the whole rotation; they can point the bone exactly.
                let bone = (config.body.rest_center(end) - config.body.rest_center(j)).normalize();
                let want = parent_made.inverse() * (target[i] * bone);
                point_two_servos(config, j, bone, want, &mut raw);
            } else {
                // A one-servo joint other than a hinge (a trunk twist) takes the source's own
                // local rotation; the others make up for what the parent could not do.
                let local = if servos.len() == 1 {
                    parent_target.inverse() * target[i]
                } else {
                    parent_made.inverse() * target[i]
                };
                decompose_within_limits(config, j, local, &mut raw);
            }
            made[i] = parent_made * joint_rotation(config, j, &raw);
        }
        for (s, spec) in config.servos.iter().enumerate() {
            let x = raw[s];
            let over = (spec.min_rad - x).max(x - spec.max_rad).max(0.0);
            if over > 0.0 {
                let e = &mut excess[s];
                e.frames += 1;
                if over > e.max_rad {
                    e.max_rad = over;
                    e.frame = root_rotation.len() - 1;
                }
            }
            angles.push(soft_clamp(x, spec.min_rad, spec.max_rad));
        }
    }
    Retargeted { angles, excess, root_translation, root_rotation, held_at_rest, source_leg_m }
}

/// Decomposes `local` onto `joint`'s servos, choosing among the Euler branches (the one nearest
/// the previous frame's angles, the one nearest zero, the one nearest the middle of the limits)
/// the one that goes least beyond the limits; the previous frame's on a tie. Both branches make
/// the same rotation (for two servos, the same bone direction), but one can be far outside the
/// limits: a source upper arm twisted ~180° would otherwise put the shoulder's flexion there.
fn decompose_within_limits(config: &Puppet, joint: Joint, local: DQuat, raw: &mut [f64]) {
    let servos = config.joint_servos[joint.index()].as_slice();
    let excess = |a: &[f64]| -> f64 {
        servos
            .iter()
            .map(|&x| (config.servos[x].min_rad - a[x]).max(a[x] - config.servos[x].max_rad).max(0.0))
            .sum()
    };
    let mut best = raw.to_vec();
    decompose_joint(config, joint, local, &mut best);
    let mut best_excess = excess(&best);
    for hint in [0, 1] {
        if best_excess == 0.0 {
            break;
        }
        let mut cand = raw.to_vec();
        for &x in servos {
            let s = &config.servos[x];
            cand[x] = if hint == 0 { 0.0 } else { 0.5 * (s.min_rad + s.max_rad) };
        }
        decompose_joint(config, joint, local, &mut cand);
        let e = excess(&cand);
        if e < best_excess - 1e-12 {
            best_excess = e;
            best = cand;
        }
    }
    for &x in servos {
        raw[x] = best[x];
    }
}

/// Angles of a two-servo joint (axes `a₁ ⊥ a₂`) that turn the rest bone `bone` onto `want`
/// (both in the joint's rest frame): `R(a₁, θ₁) · R(a₂, θ₂) · bone = want`. The component along
/// `a₁` is unchanged by the first rotation, so `θ₂` solves `A cos θ₂ + B sin θ₂ = a₁ · want`
/// (two solutions, or the nearest when out of reach), then `θ₁` turns the result about `a₁`. Of
/// the two, the one least beyond the limits, then the one nearest the previous angles.
fn point_two_servos(config: &Puppet, joint: Joint, bone: DVec3, want: DVec3, raw: &mut [f64]) {
    let servos = config.joint_servos[joint.index()].as_slice();
    let (i1, i2) = (servos[0], servos[1]);
    let (a1, a2) = (config.servos[i1].axis, config.servos[i2].axis);
    let (a, b) = (a1.dot(bone), a1.dot(a2.cross(bone)));
    let r = a.hypot(b);
    if r < 1e-12 {
        return; // the bone lies along a₁: only θ₁ would matter, and it cannot point it
    }
    let phase = b.atan2(a);
    let spread = (a1.dot(want) / r).clamp(-1.0, 1.0).acos();
    let excess = |x: usize, v: f64| {
        let s = &config.servos[x];
        (s.min_rad - v).max(v - s.max_rad).max(0.0)
    };
    let mut best: Option<(f64, f64, [f64; 2])> = None;
    for theta2 in [wrap(phase + spread), wrap(phase - spread)] {
        let v = DQuat::from_axis_angle(a2, theta2) * bone;
        let (vp, wp) = (v - a1 * a1.dot(v), want - a1 * a1.dot(want));
        let theta1 = a1.dot(vp.cross(wp)).atan2(vp.dot(wp));
        let cand = [theta1, theta2];
        let e = excess(i1, cand[0]) + excess(i2, cand[1]);
        let d = wrap(cand[0] - raw[i1]).abs() + wrap(cand[1] - raw[i2]).abs();
        if best.is_none_or(|(be, bd, _)| e < be - 1e-12 || (e <= be + 1e-12 && d < bd)) {
            best = Some((e, d, cand));
        }
    }
    if let Some((_, _, [t1, t2])) = best {
        raw[i1] = t1;
        raw[i2] = t2;
    }
}

/// The source's leg at rest, hip to knee to ankle (file units; either side, the longer).
#[must_use]
pub(crate) fn leg_length(bvh: &Bvh, map: &RigMap) -> f64 {
    let rest = bvh.rest_positions();
    let at = |j: Joint| map.source[j.index()].map(|s| rest[s]);
    let side = |hip, knee, ankle| match (at(hip), at(knee), at(ankle)) {
        (Some(h), Some(k), Some(a)) => (k - h).length() + (a - k).length(),
        _ => 0.0,
    };
    side(Joint::LHip, Joint::LKnee, Joint::LTalocrural).max(side(
        Joint::RHip,
        Joint::RKnee,
        Joint::RTalocrural,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn soft_clamp_is_smooth_monotonic_and_inside() {
        let (lo, hi) = (0.0, 2.0);
        let mut last = f64::NEG_INFINITY;
        for k in -4000..=6000 {
            let x = f64::from(k) * 1e-3;
            let y = soft_clamp(x, lo, hi);
            assert!(y >= lo && y <= hi, "{x} → {y}");
            if (lo - 0.2..=hi + 0.2).contains(&x) {
                assert!(y > lo && y < hi, "{x} → {y}: a modest excess stays off the limit");
            }
            assert!(y >= last, "monotonic at {x}");
            last = y;
        }
        // Identity well inside; continuous slope at the start of the soft band.
        assert_eq!(soft_clamp(1.0, lo, hi), 1.0);
        let edge = hi - SOFT_LIMIT_RAD;
        let h = 1e-7;
        let slope = (soft_clamp(edge + h, lo, hi) - soft_clamp(edge, lo, hi)) / h;
        assert!((slope - 1.0).abs() < 1e-5, "{slope}");
        // A narrow range uses a quarter of it.
        assert!(soft_clamp(0.11, 0.0, 0.1) < 0.1 && soft_clamp(10.0, 0.0, 0.1) <= 0.1);
    }
}
