//! Scratching (Hsu & Li §4.2.2): an arm reaches a random spot on the upper body and rubs it.
//!
//! A spot is a surface point of a segment — a random triangle of the segment's mesh (its
//! centre, with the centre-to-vertex vector as the stroke, as in the paper) or, without a mesh,
//! a random point on the segment's capsule with a random tangent stroke. The fingertips (the far
//! end of the hand capsule) are placed a small gap off the surface by iterating the wrist goal of
//! the limb IK. The path is planned in full before the arm moves: the wrist along a straight line
//! to a point off the spot, in along the surface normal, strokes back and forth, and out again,
//! each waypoint solved with the IK and checked against the body's own volumes (the trunk, head
//! and other arm; swivels off the table's are tried where the arm would go into them). A spot
//! whose path cannot be kept out of the body, or that the arm cannot reach, is rejected.

use glam::DVec3;
use rand::Rng;

use super::path::{LimbPath, LimbServos, MAX_LIMB_SERVOS, PoseCheck, obstacles};
use crate::ik::{Goal, LimbSolver};
use crate::proximity::{BodyVolumes, SegmentSet};
use crate::puppet::Puppet;
use crate::puppet::mapping::pose_from_servo_angles;
use crate::skeleton::{Frames, JOINT_COUNT, Joint, Limb, Pose, Segment};

/// Swivel offsets tried, radians, when a waypoint would take the arm into the body.
const SWIVEL_TRIES: [f64; 6] = [0.3, -0.3, 0.6, -0.6, 0.9, -0.9];
/// Placed waypoints of the move in to the skin (and out).
const IN_STEPS: usize = 4;
/// Placed points along one stroke, ends included.
const STROKE_POINTS: usize = 6;
/// Clearance the arm keeps from the rest of the body, metres (× scale), on top of the planned
/// path's own: servo tracking and rounding to ticks come to about a millimetre.
const BODY_MARGIN_M: f64 = 0.004;
/// Random draws for an exposed spot.
const SPOT_DRAWS: usize = 12;
/// Fingertip placement iterations.
const TIP_ITERATIONS: usize = 20;
/// Damping of the fingertip iteration: moving the wrist sideways also turns the forearm and the
/// hand with it, so the fingertips move up to about 1.8 times as far.
const TIP_STEP: f64 = 0.6;
/// The fingertips are placed within this of their goal, metres (× scale).
const TIP_TOLERANCE_M: f64 = 0.001;

/// How a scratch is shaped (from the personality).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScratchStyle {
    /// Back-and-forth strokes.
    pub strokes: usize,
    /// Length of a stroke on a capsule spot, metres.
    pub stroke_m: f64,
    /// One stroke out and back, seconds (at least what the servos allow).
    pub stroke_period_s: f64,
    /// Fraction of the velocity limits for the reach.
    pub reach_speed: f64,
}

/// A spot on the body surface, in the world for the pose it was chosen on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spot {
    /// The segment the spot is on.
    pub segment: Segment,
    /// The spot, world coordinates, metres.
    pub point: DVec3,
    /// Outward surface normal.
    pub normal: DVec3,
    /// One stroke: from `point` to `point + stroke`.
    pub stroke: DVec3,
    /// From the segment's mesh (else its capsule).
    pub on_mesh: bool,
}

/// Why a spot was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// No exposed point of the segment was drawn.
    Covered,
    /// Facing away from the shoulder or beyond the arm's reach.
    OutOfReach,
    /// The IK could not put the fingertips on it.
    NotPlaced,
    /// No waypoint swivel kept the arm out of the body.
    Collides,
    /// The path has no room for more waypoints.
    TooLong,
}

/// The two arms' solvers and the scratch to plan without allocating.
pub struct Scratcher {
    arms: [(LimbSolver, LimbServos); 2],
    work: Work,
    /// Gap between fingertips and skin, metres.
    gap_m: f64,
    /// How far off the spot the approach turns in along the normal, metres.
    approach_m: f64,
    /// Waypoint spacing of the reach, metres.
    spacing_m: f64,
}

impl std::fmt::Debug for Scratcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scratcher").field("gap_m", &self.gap_m).finish()
    }
}

impl Scratcher {
    /// `None` when the puppet's arms cannot be solved.
    #[must_use]
    pub fn new(config: &Puppet, volumes: BodyVolumes) -> Option<Scratcher> {
        let l = LimbSolver::new(config, Limb::LArm).ok()?;
        let r = LimbSolver::new(config, Limb::RArm).ok()?;
        let scale = config.body.scale();
        let check = PoseCheck::new(&volumes);
        let (ls, rs) = (LimbServos::of(&l), LimbServos::of(&r));
        Some(Scratcher {
            arms: [(l, ls), (r, rs)],
            work: Work {
                volumes,
                check,
                pose: Pose::rest(),
                frames: Frames::default(),
                angles: vec![0.0; config.servos.len()],
            },
            gap_m: 0.006 * scale,
            approach_m: 0.06 * scale,
            spacing_m: 0.02 * scale,
        })
    }

    /// The gap kept between fingertips and skin, metres.
    #[must_use]
    pub fn gap_m(&self) -> f64 {
        self.gap_m
    }

    /// The body's volumes the spots are chosen on and the paths checked against.
    #[must_use]
    pub fn volumes(&self) -> &BodyVolumes {
        &self.work.volumes
    }

    /// The upper-body segments an arm may scratch: the head, and the trunk from the navel to the
    /// neck (LOA-1's l5 segment). The sacrum's capsule lies inside the pelvis's and l5's, and the
    /// other arm hangs against the trunk at rest, so neither can be reached without going
    /// through the body.
    pub const CANDIDATES: [Segment; 2] = [Segment::Skull, Segment::L5];

    /// A random spot on `segment` with the body posed by `angles` (root at the origin): on the
    /// body's outer surface, at least a hand's thickness from every other segment (a point of a
    /// capsule buried in its neighbour, or in a crease, cannot be touched). `None` when a few
    /// draws found no such point.
    pub fn pick_spot(
        &mut self,
        config: &Puppet,
        angles: &[f64],
        segment: Segment,
        stroke_m: f64,
        rng: &mut impl Rng,
    ) -> Option<Spot> {
        let w = &mut self.work;
        w.check.set(&w.volumes, config, angles, DVec3::ZERO);
        // The hand, one radius off the spot, must fit there; and a hand without a wrist joint
        // does not reach the back (the top of the head it does).
        let hand = w.check.posed.capsule(Segment::LHand).radius_m;
        let torso = w.check.frames.orientation(Joint::Vl5);
        let (forward, up) = (torso * DVec3::Z, torso * DVec3::Y);
        for _ in 0..SPOT_DRAWS {
            let spot = w.draw_spot(segment, stroke_m, rng);
            let front = spot.normal.dot(forward) >= -0.3 || spot.normal.dot(up) > 0.6;
            if front && w.exposure(&spot, spot.point + spot.normal * (hand + self.gap_m)) >= hand {
                return Some(spot);
            }
        }
        None
    }

    /// Plans the whole scratch of `spot` by `arm` from the pose `start` (root at the origin)
    /// into `path`: reach, strokes, and back out to the point off the spot.
    pub fn plan(
        &mut self,
        config: &Puppet,
        start: &[f64],
        arm: Limb,
        spot: &Spot,
        style: &ScratchStyle,
        path: &mut LimbPath,
    ) -> Result<(), Reject> {
        let (solver, servos) = &self.arms[usize::from(arm == Limb::RArm)];
        let servos = *servos;
        let (gap, approach, spacing) = (self.gap_m, self.approach_m, self.spacing_m);
        let w = &mut self.work;
        let scale = config.body.scale();
        w.angles.copy_from_slice(start);
        pose_from_servo_angles(config, &w.angles, &mut w.pose);
        w.pose.root_translation = DVec3::ZERO;
        config.body.fk(&w.pose, &mut w.frames);
        w.check.set(&w.volumes, config, &w.angles, DVec3::ZERO);
        let (root, _, end) = solver.joints();
        let shoulder = w.frames.position(root);
        let hand = *w.check.posed.capsule(solver.end_segment());
        let hand_len = (hand.b - hand.a).length() + hand.radius_m;
        let to_shoulder = shoulder - spot.point;
        if to_shoulder.length() > solver.reach_m() + hand_len {
            return Err(Reject::OutOfReach);
        }
        // Arm clearance: from everything but the spot's segment as at the start (never worse
        // than touching), and from the spot's segment at least 0.6 of the gap.
        let others = without(obstacles(arm), spot.segment);
        let own = SegmentSet::EMPTY.with(spot.segment);
        // Per segment, so a hand hanging close to the pelvis does not let the arm brush the head.
        let mut allowed = [f64::INFINITY; JOINT_COUNT];
        for o in others.iter() {
            let start_clear = w.check.limb_clearance(arm, SegmentSet::EMPTY.with(o));
            allowed[o.index()] = start_clear.min(BODY_MARGIN_M * scale);
        }
        let allowed_own = if spot.on_mesh { f64::NEG_INFINITY } else { 0.6 * gap };
        let limits = Limits { others, own, allowed, allowed_own, hand_only_own: spot.on_mesh };
        let tip_tolerance = TIP_TOLERANCE_M * scale;

        path.start(&servos.gather(start));
        let fraction = style.reach_speed;
        // Off the spot, then in to it.
        let off = spot.point + spot.normal * (approach + gap);
        let off_angles =
            w.place_tip(config, solver, servos, arm, (spot.point, spot.normal, off), &limits, tip_tolerance);
        let off_angles = off_angles.ok_or(Reject::NotPlaced)?;
        let off_wrist = w.wrist_of(config, solver, servos, &off_angles);
        // The reach: the wrist along a line to where it is off the spot; if the arm would go
        // into the body on the way, through a point in front of the body and out to the side.
        let from = w.frames.position(end);
        let forward = w.frames.orientation(Joint::Vl5) * DVec3::Z;
        let outward =
            w.frames.orientation(Joint::Vl5) * if arm == Limb::LArm { DVec3::X } else { DVec3::NEG_X };
        let mid = from.lerp(off_wrist, 0.5);
        let vias = [
            None,
            Some(mid + (forward * 0.2 + outward * 0.1) * scale),
            Some(mid + (forward * 0.3 + outward * 0.05) * scale),
            Some(mid + (forward * 0.15 + outward * 0.25) * scale),
        ];
        let mut reached = false;
        for via in vias {
            path.truncate(1);
            w.angles.copy_from_slice(start);
            let mut swivel = solver.swivel_of(&w.angles);
            let legs = match via {
                None => [Some((from, off_wrist)), None],
                Some(v) => [Some((from, v)), Some((v, off_wrist))],
            };
            let mut ok = true;
            'legs: for (a, b) in legs.into_iter().flatten() {
                let steps = ((b - a).length() / spacing).ceil().max(1.0) as usize;
                for k in 1..=steps {
                    let target = a.lerp(b, k as f64 / steps as f64);
                    let previous = *path.last();
                    let Some(next) =
                        w.solve_clear(config, solver, servos, arm, target, &mut swivel, &previous, &limits)
                    else {
                        ok = false;
                        break 'legs;
                    };
                    let dt = servos.move_time(config, &previous, &next, fraction);
                    if !path.push(&next, dt) {
                        return Err(Reject::TooLong);
                    }
                }
            }
            if ok {
                reached = true;
                break;
            }
        }
        if !reached {
            return Err(Reject::Collides);
        }
        let reach_len = path.len();
        let previous = *path.last();
        let dt = servos.move_time(config, &previous, &off_angles, fraction);
        path.push(&off_angles, dt);
        // In along the normal, to the gap off the skin, each step placed (not interpolated in
        // joint space, which would swing the hand sideways into the surface).
        let mut approach_path = [off_angles; IN_STEPS];
        for (k, a) in approach_path.iter_mut().enumerate() {
            let out = approach * (1.0 - (k + 1) as f64 / IN_STEPS as f64);
            let p = spot.point + spot.normal * (out + gap);
            *a = w
                .place_tip(config, solver, servos, arm, (spot.point, spot.normal, p), &limits, tip_tolerance)
                .ok_or(Reject::NotPlaced)?;
        }
        let touch = approach_path[IN_STEPS - 1];
        for a in &approach_path {
            let previous = *path.last();
            let dt = servos.move_time(config, &previous, a, 0.5 * fraction);
            if !path.push(a, dt) {
                return Err(Reject::TooLong);
            }
        }
        // Strokes: to the stroke's end and back, through points placed on the surface (a
        // straight move in joint space between the ends would cut into a curved surface).
        let mut stroke = [touch; STROKE_POINTS];
        for (k, a) in stroke.iter_mut().enumerate().skip(1) {
            let f = k as f64 / (STROKE_POINTS - 1) as f64;
            let (p, n) = w.on_surface(spot, spot.point + spot.stroke * f);
            *a = w
                .place_tip(config, solver, servos, arm, (p, n, p + n * gap), &limits, tip_tolerance)
                .ok_or(Reject::NotPlaced)?;
        }
        let step_s = style.stroke_period_s / (2 * (STROKE_POINTS - 1)) as f64;
        for _ in 0..style.strokes {
            for k in (1..STROKE_POINTS).chain((0..STROKE_POINTS - 1).rev()) {
                let previous = *path.last();
                let dt = servos.move_time(config, &previous, &stroke[k], 0.9).max(step_s);
                if !path.push(&stroke[k], dt) {
                    return Err(Reject::TooLong);
                }
            }
        }
        // Out again, the way it came in.
        for a in approach_path.iter().rev().skip(1).chain(std::iter::once(&off_angles)) {
            let previous = *path.last();
            let dt = servos.move_time(config, &previous, a, 0.5 * fraction);
            if !path.push(a, dt) {
                return Err(Reject::TooLong);
            }
        }
        // And back the way the hand reached, to where it started (the main motion's pose when
        // the scratch began; a blend in joint space from up at the head could sweep through it).
        for k in (0..reach_len).rev() {
            let (previous, next) = (*path.last(), *path.point(k));
            let dt = servos.move_time(config, &previous, &next, fraction);
            if !path.push(&next, dt) {
                return Err(Reject::TooLong);
            }
        }
        Ok(())
    }
}

/// Planning scratch: the body volumes, the pose planned from and a pose for checks.
struct Work {
    volumes: BodyVolumes,
    check: PoseCheck,
    pose: Pose,
    frames: Frames,
    angles: Vec<f64>,
}

impl Work {
    /// A random surface point of `segment` (mesh triangle centre, or capsule point).
    fn draw_spot(&self, segment: Segment, stroke_m: f64, rng: &mut impl Rng) -> Spot {
        if let Some(mesh) = self.volumes.segment_mesh(segment).filter(|m| !m.is_empty()) {
            let n = mesh.len() as u32;
            let index = rng.random_range(0..n);
            if let Some(t) = self.volumes.segment_triangle(segment, index, &self.check.frames) {
                let centre = t.center();
                let vertex = t.vertices[rng.random_range(0..3)];
                return Spot {
                    segment,
                    point: centre,
                    normal: t.normal(),
                    stroke: vertex - centre,
                    on_mesh: true,
                };
            }
        }
        // Uniform over the capsule's surface: the cylinder or one of the two caps, by area.
        let c = *self.check.posed.capsule(segment);
        let length = (c.b - c.a).length();
        let axis = (c.b - c.a).try_normalize().unwrap_or(DVec3::Y);
        let u = axis.any_orthonormal_vector();
        let v = axis.cross(u);
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let around = u * angle.cos() + v * angle.sin();
        let cylinder = length / (length + 2.0 * c.radius_m);
        let pick: f64 = rng.random_range(0.0..1.0);
        let (centre, normal) = if pick < cylinder {
            (c.a.lerp(c.b, rng.random_range(0.0..1.0)), around)
        } else {
            // A cap: the height along the axis is uniform on a sphere (Archimedes).
            let h: f64 = rng.random_range(0.0..1.0);
            let (end, out) =
                if pick < cylinder + 0.5 * (1.0 - cylinder) { (c.b, axis) } else { (c.a, -axis) };
            (end, out * h + around * (1.0 - h * h).sqrt())
        };
        let point = centre + normal * c.radius_m;
        let turn = rng.random_range(0.0..std::f64::consts::TAU);
        let tangent = axis * turn.cos() + normal.cross(axis) * turn.sin();
        Spot { segment, point, normal, stroke: tangent * stroke_m, on_mesh: false }
    }

    /// How far `p` is from every segment's surface but the spot's own (negative: inside one).
    fn exposure(&self, spot: &Spot, p: DVec3) -> f64 {
        Segment::ALL
            .iter()
            .filter(|&&s| s != spot.segment)
            .map(|&s| {
                let c = self.check.posed.capsule(s);
                let ab = c.b - c.a;
                let t = ((p - c.a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
                (p - (c.a + ab * t)).length() - c.radius_m
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The surface point of `spot`'s segment nearest `p`, with its normal (the capsule's; a mesh
    /// spot keeps to its triangle's plane).
    fn on_surface(&self, spot: &Spot, p: DVec3) -> (DVec3, DVec3) {
        if spot.on_mesh {
            return (p - spot.normal * spot.normal.dot(p - spot.point), spot.normal);
        }
        let c = self.check.posed.capsule(spot.segment);
        let ab = c.b - c.a;
        let t = ((p - c.a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
        let core = c.a + ab * t;
        let n = (p - core).try_normalize().unwrap_or(spot.normal);
        (core + n * c.radius_m, n)
    }

    /// The wrist position with the arm's servos at `arm_angles` (the rest as planned from).
    fn wrist_of(
        &mut self,
        config: &Puppet,
        solver: &LimbSolver,
        servos: LimbServos,
        arm_angles: &[f64; MAX_LIMB_SERVOS],
    ) -> DVec3 {
        servos.scatter(arm_angles, &mut self.angles);
        // While planning only the arm moves from the pose `plan` set in full.
        self.check.set_limb(&self.volumes, config, &self.angles, solver.limb());
        self.check.frames.position(solver.joints().2)
    }

    /// Arm angles that put the hand's surface (fingertips or side) at `goal`, `goal` being
    /// the point `spot` moved out along `normal`, clear of the body; `None` if none is found.
    #[allow(clippy::too_many_arguments)]
    fn place_tip(
        &mut self,
        config: &Puppet,
        solver: &LimbSolver,
        servos: LimbServos,
        arm: Limb,
        (spot, normal, goal): (DVec3, DVec3, DVec3),
        limits: &Limits,
        tolerance: f64,
    ) -> Option<[f64; MAX_LIMB_SERVOS]> {
        let segment = solver.end_segment();
        for &offset in std::iter::once(&0.0).chain(&SWIVEL_TRIES) {
            let mut wrist = self.frames.position(solver.joints().2);
            let mut placed = false;
            let mut swivel = None;
            for _ in 0..TIP_ITERATIONS {
                // A wrist out of reach within limits gives up this swivel: its nearest pose would
                // not be used, and searching for it is most of a plan's time.
                let mut g = Goal::at(wrist).exact_only();
                if let Some(s) = swivel {
                    g = g.with_swivel(s + offset);
                }
                let sol = solver.solve(&self.frames, &g, &mut self.angles);
                swivel.get_or_insert(sol.swivel_wanted_rad());
                if sol.clamped {
                    break;
                }
                self.check.set_limb(&self.volumes, config, &self.angles, arm);
                // The hand's axis point nearest the spot should be one radius off the goal, on
                // the normal: the hand's surface (fingertips or side) touches there.
                let hand = self.check.posed.capsule(segment);
                let ab = hand.b - hand.a;
                let t = ((spot - hand.a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
                let err = goal + normal * hand.radius_m - (hand.a + ab * t);
                if err.length() < tolerance && sol.reached {
                    placed = true;
                    break;
                }
                wrist += err * TIP_STEP;
            }
            if placed && limits.clear(&self.check, arm) {
                return Some(servos.gather(&self.angles));
            }
        }
        None
    }

    /// Solves the wrist at `target` from `previous`, the swivel as before and then offsets from
    /// it, until the arm is clear of the body.
    #[allow(clippy::too_many_arguments)]
    fn solve_clear(
        &mut self,
        config: &Puppet,
        solver: &LimbSolver,
        servos: LimbServos,
        arm: Limb,
        target: DVec3,
        swivel: &mut f64,
        previous: &[f64; MAX_LIMB_SERVOS],
        limits: &Limits,
    ) -> Option<[f64; MAX_LIMB_SERVOS]> {
        for (k, &offset) in std::iter::once(&0.0).chain(&SWIVEL_TRIES).enumerate() {
            servos.scatter(previous, &mut self.angles);
            let goal = Goal::at(target).exact_only();
            let goal = if k == 0 { goal } else { goal.with_swivel(*swivel + offset) };
            let sol = solver.solve(&self.frames, &goal, &mut self.angles);
            if k == 0 {
                *swivel = sol.swivel_wanted_rad();
            }
            if !sol.reached {
                continue;
            }
            self.check.set_limb(&self.volumes, config, &self.angles, arm);
            if limits.clear(&self.check, arm) {
                return Some(servos.gather(&self.angles));
            }
        }
        None
    }
}

/// What a scratching arm must keep clear of.
struct Limits {
    others: SegmentSet,
    own: SegmentSet,
    /// Per obstacle segment, the clearance the arm keeps (its clearance at the start if less).
    allowed: [f64; JOINT_COUNT],
    allowed_own: f64,
    /// On a mesh spot only the upper arm and forearm are kept off the spot's segment capsule.
    hand_only_own: bool,
}

impl Limits {
    fn clear(&self, check: &PoseCheck, arm: Limb) -> bool {
        for s in SegmentSet::limb(arm).iter() {
            for o in self.others.iter() {
                let near = check.posed.clearance(s, SegmentSet::EMPTY.with(o));
                if near.is_some_and(|c| c.separation.distance_m < self.allowed[o.index()]) {
                    return false;
                }
            }
        }
        if self.hand_only_own {
            let (upper, fore) = match arm {
                Limb::LArm => (Segment::LUpperarm, Segment::LForearm),
                _ => (Segment::RUpperarm, Segment::RForearm),
            };
            return [upper, fore]
                .iter()
                .filter_map(|&s| check.posed.clearance(s, self.own))
                .all(|c| c.separation.distance_m >= 0.0);
        }
        check.limb_clearance(arm, self.own) >= self.allowed_own
    }
}

/// `set` without `segment`.
fn without(set: SegmentSet, segment: Segment) -> SegmentSet {
    set.iter().filter(|&s| s != segment).fold(SegmentSet::EMPTY, SegmentSet::with)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn puppet(path: Option<&str>) -> Puppet {
        crate::config::test_puppet(path)
    }

    /// Most random spots can be planned; every planned waypoint keeps the arm out of the body
    /// and the contact waypoints put the fingertips within 1 cm of the spot's surface.
    #[test]
    fn planned_scratches_touch_the_spot_and_keep_out_of_the_body() {
        for path in [None, Some("config/robotis-op3.toml")] {
            let config = puppet(path);
            let scale = config.body.scale();
            let volumes = BodyVolumes::from_puppet(&config);
            let mut scratcher = Scratcher::new(&config, volumes.clone()).unwrap();
            let rest: Vec<f64> = config.servos.iter().map(|s| s.clamp_angle(0.0)).collect();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let style =
                ScratchStyle { strokes: 3, stroke_m: 0.03 * scale, stroke_period_s: 0.4, reach_speed: 0.4 };
            let mut path_buf = LimbPath::boxed();
            let mut check = PoseCheck::new(&volumes);
            let (mut ok, mut tried) = (0u32, 0u32);
            let started = std::time::Instant::now();
            let mut by_segment = std::collections::BTreeMap::new();
            for arm in [Limb::LArm, Limb::RArm] {
                let servos = LimbServos::of(&LimbSolver::new(&config, arm).unwrap());
                for segment in Scratcher::CANDIDATES {
                    for _ in 0..30 {
                        tried += 1;
                        let Some(spot) =
                            scratcher.pick_spot(&config, &rest, segment, style.stroke_m, &mut rng)
                        else {
                            *by_segment.entry(format!("{segment} covered")).or_insert(0) += 1;
                            continue;
                        };
                        if let Err(e) = scratcher.plan(&config, &rest, arm, &spot, &style, &mut path_buf) {
                            *by_segment.entry(format!("{segment} {e:?}")).or_insert(0) += 1;
                            continue;
                        }
                        ok += 1;
                        *by_segment.entry(segment.name().to_owned()).or_insert(0) += 1;
                        let mut angles = rest.clone();
                        let mut nearest = f64::INFINITY;
                        for k in 0..path_buf.len() {
                            let mut a = [0.0; MAX_LIMB_SERVOS];
                            path_buf.at(path_buf.time(k), &mut a);
                            servos.scatter(&a, &mut angles);
                            check.set(&volumes, &config, &angles, DVec3::ZERO);
                            let c = check.limb_clearance(arm, obstacles(arm));
                            assert!(
                                c >= -1e-9,
                                "{path:?} {arm} {segment}: waypoint {k} at {c} m in the body"
                            );
                            let hand = check.posed.capsule(if arm == Limb::LArm {
                                Segment::LHand
                            } else {
                                Segment::RHand
                            });
                            let d = crate::proximity::distance::distance_capsule_capsule(
                                hand,
                                check.posed.capsule(segment),
                            );
                            nearest = nearest.min(d.distance_m);
                        }
                        assert!(
                            nearest < 0.01 * scale.max(0.5),
                            "{path:?} {arm} {segment}: hand never within 1 cm ({nearest})"
                        );
                    }
                }
            }
            let per_try = started.elapsed().as_secs_f64() / f64::from(tried) * 1e6;
            eprintln!(
                "{path:?}: {ok}/{tried} spots planned {by_segment:?}, {per_try:.0} µs a spot (debug build)"
            );
            if path.is_none() {
                // The idle layer tries up to MAX_SPOT_TRIES spots a scratch: a fifth is plenty.
                assert!(ok * 5 >= tried, "{path:?}: only {ok} of {tried} spots could be planned");
                for segment in [Segment::Skull, Segment::L5] {
                    assert!(
                        by_segment.get(segment.name()).is_some_and(|&n| n > 0),
                        "{path:?}: {segment} never planned"
                    );
                }
            }
            // The OP3's two-servo shoulders (no humeral rotation) and short arms mostly reach
            // neither its head nor its chest; whatever it plans is checked the same way.
        }
    }
}

#[cfg(test)]
mod mesh_tests {
    use super::*;
    use crate::proximity::TriMesh;
    use rand::SeedableRng;

    /// A sphere of `rings` × `sectors` quads around `centre`, wound counter-clockwise outside.
    fn sphere(centre: DVec3, radius: f64, rings: u32, sectors: u32) -> TriMesh {
        let mut v = vec![centre + DVec3::Y * radius, centre - DVec3::Y * radius];
        for i in 1..rings {
            let polar = std::f64::consts::PI * f64::from(i) / f64::from(rings);
            for j in 0..sectors {
                let az = std::f64::consts::TAU * f64::from(j) / f64::from(sectors);
                let d = DVec3::new(polar.sin() * az.cos(), polar.cos(), polar.sin() * az.sin());
                v.push(centre + d * radius);
            }
        }
        let at = |i: u32, j: u32| 2 + (i - 1) * sectors + (j % sectors);
        let mut t = Vec::new();
        for j in 0..sectors {
            t.push([0, at(1, j + 1), at(1, j)]);
            t.push([1, at(rings - 1, j), at(rings - 1, j + 1)]);
        }
        for i in 1..rings - 1 {
            for j in 0..sectors {
                t.push([at(i, j), at(i, j + 1), at(i + 1, j)]);
                t.push([at(i, j + 1), at(i + 1, j + 1), at(i + 1, j)]);
            }
        }
        TriMesh::new(v, t).unwrap()
    }

    /// With a mesh on the head, spots are its triangles' centres with a centre-to-vertex stroke
    /// (the paper's rule), and some are planned.
    #[test]
    fn mesh_spots_are_triangle_centres_with_a_vertex_stroke() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let mut volumes = BodyVolumes::from_puppet(&config);
        let rest = volumes.pose(&config.body.frames(&Pose::rest()));
        let head = rest.capsule(Segment::Skull);
        let mesh = sphere(head.a.lerp(head.b, 0.5), head.radius_m + 0.015, 10, 16);
        volumes.set_segment_mesh(Segment::Skull, &mesh).unwrap();
        let mut scratcher = Scratcher::new(&config, volumes).unwrap();
        let angles: Vec<f64> = config.servos.iter().map(|s| s.clamp_angle(0.0)).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let style = ScratchStyle { strokes: 2, stroke_m: 0.03, stroke_period_s: 0.4, reach_speed: 0.4 };
        let mut path = LimbPath::boxed();
        let (mut planned, mut drawn) = (0, 0);
        for _ in 0..80 {
            let Some(spot) = scratcher.pick_spot(&config, &angles, Segment::Skull, style.stroke_m, &mut rng)
            else {
                continue;
            };
            drawn += 1;
            assert!(spot.on_mesh);
            // The centre of one of the mesh's triangles, the stroke to one of its vertices.
            let hit = (0..mesh.len() as u32)
                .map(|i| mesh.triangle(i))
                .find(|t| (t.center() - spot.point).length() < 1e-9);
            let t = hit.expect("the spot is a triangle's centre");
            assert!(t.vertices.iter().any(|&v| (v - spot.point - spot.stroke).length() < 1e-9));
            assert!((t.normal() - spot.normal).length() < 1e-9 && spot.normal.y > -0.99);
            if scratcher.plan(&config, &angles, Limb::RArm, &spot, &style, &mut path).is_ok() {
                planned += 1;
            }
        }
        assert!(drawn > 20 && planned > 0, "{planned} of {drawn} mesh spots planned");
    }
}
