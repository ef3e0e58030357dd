//! Weight shift (Hsu & Li §4.2.1): the feet are planted, the pelvis moves.
//!
//! The puppet stands on its feet, so the ankles are the fixed points: their world positions and
//! orientations at rest are the [`Stance`]. A shift moves the humanoid root (the pelvis) toward
//! one foot in small steps and re-solves both legs with the limb IK so each ankle stays on its
//! anchor with its sole level. The pelvis only translates, so in the pelvis frame the
//! ankle-to-ankle vector never changes. The root also drops a little, as a person softens the
//! knees, so that both legs keep within reach.
//!
//! Two sizes: a sway moves the centre of mass a few centimetres toward the foot; a full
//! transfer brings it over that foot's sole. Plans are checked to keep the centre of mass inside
//! the support polygon and every leg servo within its limits.

use glam::{DQuat, DVec3};

use super::balance::{Foot, centre_of_mass, footprint, ground, support_polygon};
use super::path::{LimbServos, MAX_LIMB_SERVOS, PoseCheck};
use crate::ik::{Goal, LimbSolver, OrientationOutcome};
use crate::proximity::BodyVolumes;
use crate::puppet::Puppet;
use crate::puppet::mapping::pose_from_servo_angles;
use crate::skeleton::{Frames, Joint, Limb, Pose};

/// The legs may stretch to this fraction of their reach (a straight knee is a singularity).
const REACH_FRACTION: f64 = 0.985;
/// Bisection steps when planning a shift.
const PLAN_STEPS: usize = 24;
/// The centre of mass stays this far inside the support polygon, metres (× body scale).
const SUPPORT_MARGIN_M: f64 = 0.01;
/// How far the ankles may move from their anchors in a solve, metres.
const ANCHOR_TOLERANCE_M: f64 = 1e-6;

/// Where the feet are planted: each ankle's world position and orientation with the body at
/// rest and the root at the origin. Index 0 is the left foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stance {
    /// Each ankle's centre, metres.
    pub anchors: [DVec3; 2],
    /// Each ankle's frame orientation (level soles at rest).
    pub orientations: [DQuat; 2],
}

impl Stance {
    /// The feet as they stand at rest.
    #[must_use]
    pub fn rest(config: &Puppet) -> Stance {
        let frames = config.body.frames(&Pose::rest());
        let ankles = [Joint::LTalocrural, Joint::RTalocrural];
        Stance {
            anchors: ankles.map(|j| frames.position(j)),
            orientations: ankles.map(|j| frames.orientation(j)),
        }
    }

    /// The root translation that puts the `planted` feet of `frames` (forward kinematics with
    /// the root at the origin) back on their anchors: the mean over the planted feet. `None`
    /// when no foot is planted.
    #[must_use]
    pub fn root_from(&self, frames: &Frames, planted: [bool; 2]) -> Option<DVec3> {
        let ankles = [Joint::LTalocrural, Joint::RTalocrural];
        let (mut sum, mut n) = (DVec3::ZERO, 0.0);
        for k in 0..2 {
            if planted[k] {
                sum += self.anchors[k] - frames.position(ankles[k]);
                n += 1.0;
            }
        }
        (n > 0.0).then(|| sum / n)
    }
}

/// Moves every joint of `frames` by `d` (a root translation).
pub fn translate(frames: &mut Frames, d: DVec3) {
    for p in &mut frames.position {
        *p += d;
    }
}

/// What a shift is to reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShiftGoal {
    /// Move the centre of mass this far toward the foot, metres.
    Sway(f64),
    /// Bring the centre of mass over the foot's sole.
    Transfer,
}

/// A planned shift: where the root goes and what that does to the centre of mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftPlan {
    /// The foot the weight shifts toward.
    pub foot: Foot,
    /// What the shift was to reach.
    pub goal: ShiftGoal,
    /// The root translation at the shifted pose, metres (from the pose with the root at the
    /// origin).
    pub root: DVec3,
    /// Horizontal displacement of the centre of mass, metres.
    pub com_shift_m: f64,
    /// Whether the centre of mass ends over the foot's sole.
    pub over_foot: bool,
}

/// The two legs' solvers and the scratch to plan and follow shifts without allocating.
pub struct WeightShifter {
    legs: [(LimbSolver, LimbServos); 2],
    stance: Stance,
    /// Hip centres at rest with the root at the origin.
    hips: [DVec3; 2],
    volumes: BodyVolumes,
    check: PoseCheck,
    pose: Pose,
    frames: Frames,
    angles: Vec<f64>,
    /// The last solution of each leg: the hint that keeps consecutive solves on one branch.
    last: [Option<[f64; MAX_LIMB_SERVOS]>; 2],
}

impl std::fmt::Debug for WeightShifter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WeightShifter").field("stance", &self.stance).finish()
    }
}

impl WeightShifter {
    /// `None` when a leg cannot keep its foot flat (an ankle with fewer than two servos).
    #[must_use]
    pub fn new(config: &Puppet) -> Option<WeightShifter> {
        let solve = |limb| LimbSolver::new(config, limb).ok();
        let (l, r) = (solve(Limb::LLeg)?, solve(Limb::RLeg)?);
        for leg in [&l, &r] {
            let (_, _, ankle) = leg.joints();
            if config.joint_servos[ankle.index()].as_slice().len() < 2 {
                return None;
            }
        }
        let frames = config.body.frames(&Pose::rest());
        let hips = [frames.position(Joint::LHip), frames.position(Joint::RHip)];
        let volumes = BodyVolumes::from_puppet(config);
        let check = PoseCheck::new(&volumes);
        let (ls, rs) = (LimbServos::of(&l), LimbServos::of(&r));
        Some(WeightShifter {
            legs: [(l, ls), (r, rs)],
            stance: Stance::rest(config),
            hips,
            volumes,
            check,
            pose: Pose::rest(),
            frames: Frames::default(),
            angles: vec![0.0; config.servos.len()],
            last: [None; 2],
        })
    }

    /// Where the feet are planted.
    #[must_use]
    pub fn stance(&self) -> &Stance {
        &self.stance
    }

    /// Forgets the solve hints (after the legs were moved by something else).
    pub fn reset_hints(&mut self) {
        self.last = [None; 2];
    }

    /// Solves both legs for the root at `root` with the feet on their anchors and level,
    /// writing the legs' entries of `angles` (the other entries give the rest of the pose).
    /// True when both feet are met.
    pub fn solve(&mut self, config: &Puppet, root: DVec3, angles: &mut [f64]) -> bool {
        for (k, (_, servos)) in self.legs.iter().enumerate() {
            if let Some(hint) = &self.last[k] {
                servos.scatter(hint, angles);
            }
        }
        pose_from_servo_angles(config, angles, &mut self.pose);
        self.pose.root_translation = root;
        config.body.fk(&self.pose, &mut self.frames);
        let mut ok = true;
        for k in 0..2 {
            let (solver, servos) = &self.legs[k];
            let goal = Goal::at(self.stance.anchors[k]).with_orientation(self.stance.orientations[k]);
            let s = solver.solve(&self.frames, &goal, angles);
            ok &= s.position_error_m <= ANCHOR_TOLERANCE_M
                && matches!(s.orientation, OrientationOutcome::Met)
                && !s.clamped;
            self.last[k] = Some(servos.gather(angles));
        }
        ok
    }

    /// The root translation for a lateral pelvis offset `dx`: lowered just enough that both legs
    /// stay within `REACH_FRACTION` (0.985) of their reach.
    #[must_use]
    pub fn root_for(&self, dx: f64) -> DVec3 {
        let mut dy = 0.0f64;
        for k in 0..2 {
            let reach = self.legs[k].0.reach_m() * REACH_FRACTION;
            let (h, a) = (self.hips[k] + DVec3::new(dx, 0.0, 0.0), self.stance.anchors[k]);
            let e2 = (h.x - a.x).powi(2) + (h.z - a.z).powi(2);
            let v = (reach * reach - e2).max(0.0).sqrt();
            dy = dy.min(v - (h.y - a.y));
        }
        DVec3::new(dx, dy, 0.0)
    }

    /// The centre of mass and the support margin with the root at `root` (legs solved on a copy
    /// of `base`), or `None` when the legs cannot keep the feet.
    fn balance_at(&mut self, config: &Puppet, base: &[f64], root: DVec3) -> Option<(DVec3, f64)> {
        let mut angles = std::mem::take(&mut self.angles);
        angles.copy_from_slice(base);
        let hints = self.last;
        let ok = self.solve(config, root, &mut angles);
        self.last = hints;
        self.check.set(&self.volumes, config, &angles, root);
        self.angles = angles;
        if !ok {
            return None;
        }
        let com = centre_of_mass(&self.check.posed);
        let support = support_polygon(&self.check.posed).margin(ground(com));
        Some((com, support))
    }

    /// Plans a shift toward `foot` from the pose `base` (root at the origin): a bisection on the
    /// pelvis's lateral offset for the wanted centre-of-mass position, kept where both legs are
    /// solvable and the centre of mass stays inside the support polygon. `None` if even a tiny
    /// shift is impossible.
    pub fn plan(&mut self, config: &Puppet, base: &[f64], foot: Foot, goal: ShiftGoal) -> Option<ShiftPlan> {
        let scale = config.body.scale();
        let (com0, _) = self.balance_at(config, base, DVec3::ZERO)?;
        let side = match foot {
            Foot::Left => 1.0,
            Foot::Right => -1.0,
        };
        // The chosen sole, fixed on the ground.
        self.check.set(&self.volumes, config, base, DVec3::ZERO);
        let sole = footprint(&self.check.posed, foot);
        let wanted_x = match goal {
            ShiftGoal::Sway(m) => com0.x + side * m.abs(),
            ShiftGoal::Transfer => sole.centroid().x,
        };
        let stance_width = (self.stance.anchors[0].x - self.stance.anchors[1].x).abs();
        let (mut lo, mut hi) = (0.0, 1.5 * stance_width);
        let mut best: Option<(f64, DVec3)> = None;
        for _ in 0..PLAN_STEPS {
            let dx = 0.5 * (lo + hi);
            let root = self.root_for(side * dx);
            match self.balance_at(config, base, root) {
                Some((com, support)) if support >= SUPPORT_MARGIN_M * scale => {
                    best = Some((dx, com));
                    if side * (com.x - wanted_x) < 0.0 {
                        lo = dx;
                    } else {
                        hi = dx;
                    }
                }
                _ => hi = dx,
            }
        }
        let (dx, com) = best?;
        let root = self.root_for(side * dx);
        self.check.set(&self.volumes, config, base, DVec3::ZERO);
        let over_foot = sole.contains(ground(com));
        Some(ShiftPlan { foot, goal, root, com_shift_m: (ground(com) - ground(com0)).length(), over_foot })
    }
}

/// Minimum-jerk blend 0 → 1 over u ∈ [0, 1].
#[must_use]
pub fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// A sequence of root positions with holds, min-jerk between keys: (time since start, root).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RootTrack {
    keys: [(f64, DVec3); 8],
    len: usize,
}

impl RootTrack {
    /// Starts at `root` at time 0.
    #[must_use]
    pub fn starting_at(root: DVec3) -> RootTrack {
        let mut keys = [(0.0, DVec3::ZERO); 8];
        keys[0] = (0.0, root);
        RootTrack { keys, len: 1 }
    }

    /// Moves to `root` over `move_s`, then holds it for `hold_s`.
    pub fn then(&mut self, root: DVec3, move_s: f64, hold_s: f64) {
        if self.len + 2 > self.keys.len() {
            return;
        }
        let t = self.keys[self.len - 1].0;
        self.keys[self.len] = (t + move_s.max(0.0), root);
        self.keys[self.len + 1] = (t + move_s.max(0.0) + hold_s.max(0.0), root);
        self.len += 2;
    }

    /// Time of the last key, seconds since the start.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.keys[self.len - 1].0
    }

    /// The root at time `t` since the start.
    #[must_use]
    pub fn at(&self, t: f64) -> DVec3 {
        let keys = &self.keys[..self.len];
        let k = keys.partition_point(|&(kt, _)| kt <= t);
        if k == 0 {
            return keys[0].1;
        }
        if k >= keys.len() {
            return keys[keys.len() - 1].1;
        }
        let ((t0, a), (t1, b)) = (keys[k - 1], keys[k]);
        if t1 <= t0 {
            return b;
        }
        a.lerp(b, min_jerk((t - t0) / (t1 - t0)))
    }

    /// The keyed roots (for reporting).
    pub fn roots(&self) -> impl Iterator<Item = DVec3> + '_ {
        self.keys[..self.len].iter().map(|k| k.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(path: Option<&str>) -> (Puppet, WeightShifter, Vec<f64>) {
        let config = crate::config::test_puppet(path);
        let shifter = WeightShifter::new(&config).expect("both shipped puppets have 2-servo ankles");
        let base = config.servos.iter().map(|s| s.clamp_angle(0.0)).collect();
        (config, shifter, base)
    }

    #[test]
    fn feet_stay_on_their_anchors_and_level_while_the_pelvis_moves() {
        for path in [None, Some("config/robotis-op3.toml")] {
            let (config, mut shifter, base) = setup(path);
            let scale = config.body.scale();
            for dx in [-0.1, -0.05, 0.0, 0.03, 0.08, 0.1] {
                let root = shifter.root_for(dx * scale);
                let mut angles = base.clone();
                assert!(shifter.solve(&config, root, &mut angles), "dx {dx}");
                let mut pose = Pose::rest();
                pose_from_servo_angles(&config, &angles, &mut pose);
                pose.root_translation = root;
                let frames = config.body.frames(&pose);
                for (k, j) in [Joint::LTalocrural, Joint::RTalocrural].into_iter().enumerate() {
                    let e = (frames.position(j) - shifter.stance.anchors[k]).length();
                    assert!(e < 1e-6, "{path:?} dx {dx}: ankle {j} off by {e}");
                    let tilt = frames.orientation(j).angle_between(shifter.stance.orientations[k]);
                    assert!(tilt < 1e-6, "{path:?} dx {dx}: foot tilted {tilt}");
                }
                for (i, s) in config.servos.iter().enumerate() {
                    assert!((s.clamp_angle(angles[i]) - angles[i]).abs() < 1e-12, "servo {} at limit", s.id);
                }
                // The stance recovers the root from the feet.
                let mut at_zero = pose;
                at_zero.root_translation = DVec3::ZERO;
                let f0 = config.body.frames(&at_zero);
                let r = shifter.stance.root_from(&f0, [true, true]).unwrap();
                assert!((r - root).length() < 1e-9, "{r} vs {root}");
            }
        }
    }

    #[test]
    fn a_transfer_brings_the_centre_of_mass_over_the_foot() {
        for path in [None, Some("config/robotis-op3.toml")] {
            let (config, mut shifter, base) = setup(path);
            for foot in [Foot::Left, Foot::Right] {
                let plan = shifter.plan(&config, &base, foot, ShiftGoal::Transfer).unwrap();
                assert!(plan.over_foot, "{path:?} {foot:?}: {plan:?}");
                let width = (shifter.stance.anchors[0].x - shifter.stance.anchors[1].x).abs();
                // About half the stance width.
                assert!(
                    (0.35 * width..0.75 * width).contains(&plan.com_shift_m),
                    "{path:?}: shift {} of stance {width}",
                    plan.com_shift_m
                );
                let toward = match foot {
                    Foot::Left => 1.0,
                    Foot::Right => -1.0,
                };
                assert!(plan.root.x * toward > 0.0);
            }
            let sway = shifter
                .plan(&config, &base, Foot::Left, ShiftGoal::Sway(0.02 * config.body.scale()))
                .unwrap();
            assert!(
                (sway.com_shift_m - 0.02 * config.body.scale()).abs() < 1e-3 * config.body.scale(),
                "{sway:?}"
            );
            assert!(!sway.over_foot);
        }
    }

    #[test]
    fn root_track_holds_and_blends() {
        let mut t = RootTrack::starting_at(DVec3::ZERO);
        t.then(DVec3::X, 1.0, 0.5);
        t.then(DVec3::ZERO, 2.0, 0.0);
        assert_eq!(t.duration(), 3.5);
        assert_eq!(t.at(-1.0), DVec3::ZERO);
        assert!((t.at(0.5) - DVec3::X * 0.5).length() < 1e-12);
        assert_eq!(t.at(1.2), DVec3::X);
        assert!((t.at(2.5) - DVec3::X * 0.5).length() < 1e-12);
        assert_eq!(t.at(9.0), DVec3::ZERO);
    }
}
