//! The LOA-1 kinematic body: rest centres and tree of the 18 LOA-1 joints, poses and forward
//! kinematics. Fixed-size arrays throughout, so FK never allocates.

use glam::{DQuat, DVec3};

use super::humanoid::Skeleton;
use super::loa1::{JOINT_COUNT, Joint};

/// The rest geometry of an LOA-1 body, as a tree of joint centres.
///
/// Built from a [`Skeleton`]: each LOA-1 joint's parent is its nearest LOA-1 ancestor in the
/// model (so a model's own tree is kept, e.g. hips under the root), and joints between them
/// that are not LOA-1 are passive (fixed at rest). An LOA-1 joint the model lacks is
/// *synthesized* at its default offset from its standard parent, scaled to the model; callers
/// that need a joint to be real (the puppet's actuated joints) check [`Body::is_synthesized`].
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    rest: [DVec3; JOINT_COUNT],
    parent: [Option<Joint>; JOINT_COUNT],
    order: [Joint; JOINT_COUNT],
    synthesized: [bool; JOINT_COUNT],
    scale: f64,
}

/// Why an LOA-1 body cannot be built from a skeleton.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// The skeleton has no `humanoid_root` joint (under any accepted spelling).
    #[error("the skeleton has no humanoid_root (HumanoidRoot) joint")]
    NoRoot,
    /// An LOA-1 joint of the model has no chain of parents up to `humanoid_root`.
    #[error("LOA-1 joint {joint} is not below humanoid_root in the model's tree")]
    Detached {
        /// The first LOA-1 joint found cut off from the root.
        joint: Joint,
    },
}

impl Body {
    /// The built-in body (HAnim 2.0 default centres, standard tree).
    #[must_use]
    pub fn builtin() -> Body {
        Body::from_skeleton(&Skeleton::builtin()).expect("the built-in skeleton is complete")
    }

    /// Builds the LOA-1 body of a skeleton.
    pub fn from_skeleton(skeleton: &Skeleton) -> Result<Body, BodyError> {
        let mut rest = [DVec3::ZERO; JOINT_COUNT];
        let mut parent = [None; JOINT_COUNT];
        let mut present = [false; JOINT_COUNT];
        for (i, sj) in skeleton.joints.iter().enumerate() {
            if let Some(j) = sj.loa1 {
                rest[j.index()] = sj.center;
                parent[j.index()] = skeleton.loa1_ancestor(i);
                present[j.index()] = true;
            }
        }
        if !present[Joint::HumanoidRoot.index()] {
            return Err(BodyError::NoRoot);
        }
        for j in Joint::ALL {
            if present[j.index()] && j != Joint::HumanoidRoot && parent[j.index()].is_none() {
                return Err(BodyError::Detached { joint: j });
            }
        }
        let scale = measured_scale(&rest, &present);

        let mut synthesized = [false; JOINT_COUNT];
        // Declaration order is parent-first for the standard tree, which is what synthesis uses.
        for j in Joint::ALL {
            if present[j.index()] {
                continue;
            }
            let p = j.standard_parent().expect("the root is present");
            rest[j.index()] = rest[p.index()] + (j.default_center() - p.default_center()) * scale;
            parent[j.index()] = Some(p);
            synthesized[j.index()] = true;
        }
        let order = parent_first_order(&parent)?;
        Ok(Body { rest, parent, order, synthesized, scale })
    }

    /// A body from a complete tree: every joint's rest centre and parent (as a run's
    /// `scene.json` lists them). Its scale is measured as [`Body::from_skeleton`] does.
    pub fn from_tree(
        rest: [DVec3; JOINT_COUNT],
        parent: [Option<Joint>; JOINT_COUNT],
    ) -> Result<Body, BodyError> {
        let root = Joint::HumanoidRoot;
        if parent[root.index()].is_some() {
            return Err(BodyError::NoRoot);
        }
        if let Some(&joint) = Joint::ALL.iter().find(|&&j| j != root && parent[j.index()].is_none()) {
            return Err(BodyError::Detached { joint });
        }
        let scale = measured_scale(&rest, &[true; JOINT_COUNT]);
        let order = parent_first_order(&parent)?;
        Ok(Body { rest, parent, order, synthesized: [false; JOINT_COUNT], scale })
    }

    /// World centre of a joint at rest.
    #[must_use]
    pub fn rest_center(&self, joint: Joint) -> DVec3 {
        self.rest[joint.index()]
    }

    /// The joint's parent in this body's tree.
    #[must_use]
    pub fn parent(&self, joint: Joint) -> Option<Joint> {
        self.parent[joint.index()]
    }

    /// True when the model lacked this joint and it was placed at its default offset.
    #[must_use]
    pub fn is_synthesized(&self, joint: Joint) -> bool {
        self.synthesized[joint.index()]
    }

    /// Size of the body relative to the HAnim default body (1.0 for the built-in one).
    #[must_use]
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Joints in an order where every parent precedes its children.
    #[must_use]
    pub fn order(&self) -> &[Joint; JOINT_COUNT] {
        &self.order
    }

    /// True when `ancestor` is `joint` or above it in the tree.
    #[must_use]
    pub fn is_ancestor(&self, ancestor: Joint, joint: Joint) -> bool {
        let mut j = Some(joint);
        while let Some(k) = j {
            if k == ancestor {
                return true;
            }
            j = self.parent(k);
        }
        false
    }

    /// Forward kinematics: world position and orientation of every joint for `pose`.
    pub fn fk(&self, pose: &Pose, frames: &mut Frames) {
        for &j in &self.order {
            self.fk_joint(pose, frames, j.index());
        }
    }

    /// Joint `i`'s frame from its parent's (already in `frames`) and its rotation in `pose`.
    fn fk_joint(&self, pose: &Pose, frames: &mut Frames, i: usize) {
        match self.parent[i] {
            None => {
                frames.position[i] = self.rest[i] + pose.root_translation;
                frames.orientation[i] = pose.rotation[i];
            }
            Some(p) => {
                let pi = p.index();
                let r_parent = frames.orientation[pi];
                frames.position[i] = frames.position[pi] + r_parent * (self.rest[i] - self.rest[pi]);
                frames.orientation[i] = r_parent * pose.rotation[i];
            }
        }
    }

    /// `top` and every joint below it, as a mask indexed like [`Joint::index`].
    #[must_use]
    pub fn below(&self, top: Joint) -> [bool; JOINT_COUNT] {
        let mut mask = [false; JOINT_COUNT];
        for &j in &self.order {
            let i = j.index();
            mask[i] = j == top || self.parent[i].is_some_and(|p| mask[p.index()]);
        }
        mask
    }

    /// Forward kinematics of the joints in `mask` only (a mask from [`Body::below`]: parents
    /// outside it keep the frames already in `frames`). With the rest of `pose` as it was for
    /// the last [`Body::fk`], the result equals a full `fk`.
    pub fn fk_masked(&self, pose: &Pose, frames: &mut Frames, mask: &[bool; JOINT_COUNT]) {
        for i in self.order.iter().map(|j| j.index()).filter(|&i| mask[i]) {
            self.fk_joint(pose, frames, i);
        }
    }

    /// Forward kinematics into a fresh [`Frames`].
    #[must_use]
    pub fn frames(&self, pose: &Pose) -> Frames {
        let mut frames = Frames::default();
        self.fk(pose, &mut frames);
        frames
    }
}

/// The scale of a model against the default body: the median (the upper one of an even count,
/// so one odd joint does not skew it) of the `present` joints' distances to the root over the
/// default body's; 1 when none can be measured.
fn measured_scale(rest: &[DVec3; JOINT_COUNT], present: &[bool; JOINT_COUNT]) -> f64 {
    let root = Joint::HumanoidRoot;
    let mut ratios: Vec<f64> = Joint::ALL
        .into_iter()
        .filter(|&j| j != root && present[j.index()])
        .filter_map(|j| {
            let d_default = (j.default_center() - root.default_center()).length();
            let d_model = (rest[j.index()] - rest[root.index()]).length();
            (d_default > 1e-9 && d_model > 1e-12).then_some(d_model / d_default)
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    ratios.get(ratios.len() / 2).copied().unwrap_or(1.0)
}

fn parent_first_order(parent: &[Option<Joint>; JOINT_COUNT]) -> Result<[Joint; JOINT_COUNT], BodyError> {
    let mut order = [Joint::HumanoidRoot; JOINT_COUNT];
    let mut placed = [false; JOINT_COUNT];
    let mut n = 0;
    while n < JOINT_COUNT {
        let before = n;
        for j in Joint::ALL {
            let ready = match parent[j.index()] {
                None => true,
                Some(p) => placed[p.index()],
            };
            if !placed[j.index()] && ready {
                placed[j.index()] = true;
                order[n] = j;
                n += 1;
            }
        }
        if n == before {
            let joint = Joint::ALL.into_iter().find(|j| !placed[j.index()]).expect("n < 18");
            return Err(BodyError::Detached { joint });
        }
    }
    Ok(order)
}

/// A body pose: each joint's rotation about its centre in its parent's frame, and the root's
/// translation from its rest centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Offset of `humanoid_root` from its rest centre, in metres, in the world frame.
    pub root_translation: DVec3,
    /// Each joint's rotation about its centre relative to its parent's frame (the root's:
    /// relative to the world), indexed by [`Joint::index`]; identity is the rest pose.
    pub rotation: [DQuat; JOINT_COUNT],
}

impl Default for Pose {
    fn default() -> Self {
        Pose::rest()
    }
}

impl Pose {
    /// Every joint at rest.
    #[must_use]
    pub const fn rest() -> Pose {
        Pose { root_translation: DVec3::ZERO, rotation: [DQuat::IDENTITY; JOINT_COUNT] }
    }

    /// The rotation of `joint` relative to its parent's frame.
    #[must_use]
    pub fn get(&self, joint: Joint) -> DQuat {
        self.rotation[joint.index()]
    }

    /// Sets the rotation of `joint` relative to its parent's frame.
    pub fn set(&mut self, joint: Joint, rotation: DQuat) {
        self.rotation[joint.index()] = rotation;
    }
}

/// World frames of every joint, the output of forward kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frames {
    /// Each joint's centre in world coordinates, metres, indexed by [`Joint::index`].
    pub position: [DVec3; JOINT_COUNT],
    /// Each joint's orientation relative to the world (its rest orientation is identity),
    /// indexed by [`Joint::index`].
    pub orientation: [DQuat; JOINT_COUNT],
}

impl Default for Frames {
    fn default() -> Self {
        Frames { position: [DVec3::ZERO; JOINT_COUNT], orientation: [DQuat::IDENTITY; JOINT_COUNT] }
    }
}

impl Frames {
    /// The centre of `joint` in world coordinates, metres.
    #[must_use]
    pub fn position(&self, joint: Joint) -> DVec3 {
        self.position[joint.index()]
    }

    /// The orientation of `joint` relative to the world.
    #[must_use]
    pub fn orientation(&self, joint: Joint) -> DQuat {
        self.orientation[joint.index()]
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;
    use crate::skeleton::humanoid::{SkeletonJoint, SkeletonSource};
    use crate::skeleton::model::SourcePos;

    fn assert_close(a: DVec3, b: DVec3, tol: f64) {
        assert!((a - b).length() <= tol, "{a} vs {b}: off by {:.3e} m", (a - b).length());
    }

    #[test]
    fn rest_pose_puts_every_joint_at_its_rest_centre() {
        let body = Body::builtin();
        let frames = body.frames(&Pose::rest());
        for j in Joint::ALL {
            assert_close(frames.position(j), j.default_center(), 1e-15);
        }
        assert_eq!(body.scale(), 1.0);
    }

    #[test]
    fn elbow_flexed_90_degrees_brings_the_wrist_forward() {
        // Hand-worked: the left forearm runs from the elbow (0.2014, 1.1357, -0.0682) to the
        // wrist (0.1984, 0.8663, -0.0583): d = (-0.0030, -0.2694, 0.0099). Flexion is +90° about
        // -X, i.e. R_x(-90°): (x, y, z) -> (x, z, -y), which takes "down" (0,-1,0) to "forward"
        // (0,0,1). So d' = (-0.0030, 0.0099, 0.2694).
        let body = Body::builtin();
        let mut pose = Pose::rest();
        pose.set(Joint::LElbow, DQuat::from_axis_angle(DVec3::NEG_X, FRAC_PI_2));
        let f = body.frames(&pose);
        let elbow = DVec3::new(0.2014, 1.1357, -0.0682);
        assert_close(f.position(Joint::LElbow), elbow, 1e-15);
        assert_close(f.position(Joint::LRadiocarpal), elbow + DVec3::new(-0.0030, 0.0099, 0.2694), 1e-12);
        // Nothing else moved.
        assert_close(f.position(Joint::RRadiocarpal), Joint::RRadiocarpal.default_center(), 1e-15);
    }

    #[test]
    fn shoulder_abduction_then_elbow_flexion_compose_in_parent_frames() {
        // Left shoulder abducted 90° about +Z: the arm, hanging down (-Y), points to +X. Then the
        // elbow flexes 90° about -X in the upper arm's frame; in world terms that axis is now
        // R_z(90°)·(-X) = (0, -1, 0), so the forearm (now along +X) turns toward +Z.
        let body = Body::builtin();
        let mut pose = Pose::rest();
        pose.set(Joint::LShoulder, DQuat::from_axis_angle(DVec3::Z, FRAC_PI_2));
        pose.set(Joint::LElbow, DQuat::from_axis_angle(DVec3::NEG_X, FRAC_PI_2));
        let f = body.frames(&pose);
        let s = DVec3::new(0.2029, 1.4376, -0.0387);
        // upper arm d1 = elbow - shoulder = (-0.0015, -0.3019, -0.0295) -> R_z(90)(x,y,z) = (-y, x, z)
        let e = s + DVec3::new(0.3019, -0.0015, -0.0295);
        assert_close(f.position(Joint::LElbow), e, 1e-12);
        // forearm d2 = (-0.0030, -0.2694, 0.0099): first R_x(-90°) gives (-0.0030, 0.0099,
        // 0.2694) (previous test), then R_z(90°): (x, y, z) -> (-y, x, z)
        let w = e + DVec3::new(-0.0099, -0.0030, 0.2694);
        assert_close(f.position(Joint::LRadiocarpal), w, 1e-12);
        let expected_orientation =
            DQuat::from_axis_angle(DVec3::Z, FRAC_PI_2) * DQuat::from_axis_angle(DVec3::NEG_X, FRAC_PI_2);
        assert!(f.orientation(Joint::LRadiocarpal).angle_between(expected_orientation) < 1e-12);
    }

    #[test]
    fn root_translation_and_rotation_move_everything() {
        let body = Body::builtin();
        let mut pose = Pose::rest();
        pose.root_translation = DVec3::new(0.0, 0.1, 0.0);
        pose.set(Joint::HumanoidRoot, DQuat::from_axis_angle(DVec3::Y, std::f64::consts::PI));
        let f = body.frames(&pose);
        let root = Joint::HumanoidRoot.default_center();
        for j in Joint::ALL {
            let d = j.default_center() - root;
            let expected = root + DVec3::new(0.0, 0.1, 0.0) + DVec3::new(-d.x, d.y, -d.z);
            assert_close(f.position(j), expected, 1e-12);
        }
    }

    fn sj(name: &str, j: Option<Joint>, parent: Option<usize>, c: DVec3) -> SkeletonJoint {
        SkeletonJoint {
            name: name.into(),
            canonical: j.map(Joint::name),
            parent,
            center: c,
            loa1: j,
            pos: SourcePos::default(),
        }
    }

    #[test]
    fn model_tree_is_kept_and_missing_joints_synthesized_at_scale() {
        // A half-size body with hips under the root (as in the Jin model), vl5 missing and the
        // shoulders under a non-LOA-1 vl1.
        let h = |j: Joint| j.default_center() * 0.5;
        let skeleton = Skeleton {
            name: "half".into(),
            source: SkeletonSource::Builtin,
            joints: vec![
                sj("humanoid_root", Some(Joint::HumanoidRoot), None, h(Joint::HumanoidRoot)),
                sj("l_hip", Some(Joint::LHip), Some(0), h(Joint::LHip)),
                sj("vl1", None, Some(0), DVec3::new(0.0, 0.55, 0.0)),
                sj("l_shoulder", Some(Joint::LShoulder), Some(2), h(Joint::LShoulder)),
            ],
            segments: Vec::new(),
            geometry_error: None,
        };
        let body = Body::from_skeleton(&skeleton).unwrap();
        assert!((body.scale() - 0.5).abs() < 1e-12);
        assert_eq!(body.parent(Joint::LHip), Some(Joint::HumanoidRoot));
        assert_eq!(body.parent(Joint::LShoulder), Some(Joint::HumanoidRoot));
        assert!(!body.is_synthesized(Joint::LHip));
        assert!(body.is_synthesized(Joint::Vl5));
        assert_close(body.rest_center(Joint::Vl5), h(Joint::Vl5), 1e-12);
        assert_close(body.rest_center(Joint::LKnee), h(Joint::LKnee), 1e-12);
        // FK still works through the mixed tree.
        let f = body.frames(&Pose::rest());
        assert_close(f.position(Joint::LShoulder), h(Joint::LShoulder), 1e-12);
    }

    #[test]
    fn a_skeleton_without_root_is_an_error() {
        let skeleton = Skeleton {
            name: "x".into(),
            source: SkeletonSource::Builtin,
            joints: vec![sj("l_hip", Some(Joint::LHip), None, DVec3::ZERO)],
            segments: Vec::new(),
            geometry_error: None,
        };
        assert_eq!(Body::from_skeleton(&skeleton), Err(BodyError::NoRoot));
    }
}
