//! Planning a withdrawal, in steps a tick can afford.
//!
//! A plan is the escape direction and length, then its waypoints (each an IK solve checked
//! against the body), then up to [`REFINE_PASSES`] passes correcting the length toward the
//! wanted clearance. Each step has a fixed cost in work units ([`PlanBudget`]), and a tick lends
//! the planners a fixed number of them, so a plan takes the same ticks on the simulated clock
//! as on the real one. A plan that does not fit its tick goes on in the next; meanwhile its
//! limb holds the pose the withdrawal starts from. At 100 Hz nearly every plan fits the tick it
//! starts in; at 1 kHz a long one takes a few ticks, and the tick stays small.

use glam::{DQuat, DVec3};

use super::{CLEARANCE_SLACK_M, EscapeStyle, LimbReflex, ReflexInput, ReflexSettings};
use crate::behavior::path::{PoseCheck, obstacles};
use crate::ik::Goal;
use crate::proximity::{BodyVolumes, Contact, ProximityModel};
use crate::puppet::Puppet;
use crate::puppet::mapping::{decompose_joint, joint_rotation, pose_from_servo_angles};
use crate::skeleton::{Frames, Joint, LimbPart, Pose};

/// Swivel offsets tried, radians, when a waypoint would take the limb into the body.
const SWIVEL_TRIES: [f64; 6] = [0.35, -0.35, 0.7, -0.7, 1.05, -1.05];
/// Plans per withdrawal: the first, then corrections toward the wanted clearance.
const REFINE_PASSES: usize = 3;
/// Most a correction may lengthen the escape, as a factor.
const MAX_ESCAPE_GROWTH: f64 = 2.5;
/// The synergy's shoulder or hip flexion and elbow or knee flexion, radians (direction only).
const SYNERGY_ROOT_RAD: f64 = 0.35;
const SYNERGY_MIDDLE_RAD: f64 = 0.5;

/// Share of the control period that planning may take in a tick.
const PLAN_SHARE: f64 = 0.08;
/// Cost of each planning step, work units: about a microsecond each on the benchmark machine
/// (the worst seen of each, docs/benchmarks.md "Reflex planning").
/// The start: the commanded pose's kinematics, the escape direction, the body check.
const COST_BEGIN: u32 = 15;
/// One IK try of a waypoint with the limb's body check.
const COST_TRY: u32 = 4;
/// One try of the middle joint (elbow, knee, moved by the root alone) that the servo limits
/// stop: the IK's search for the nearest root angles within them.
const COST_MIDDLE_NEAREST: u32 = 12;
/// One try of the end joint (wrist, ankle) that no swivel keeps within the servo limits: the
/// IK's search for the nearest limb pose within them. Such a try waits for a tick of its own.
const COST_END_NEAREST: u32 = 130;
/// A pass's end: the planned pose's clearance from the hazard (a mesh query at worst) and
/// the next pass's body check.
const COST_PASS_END: u32 = 30;

/// The planning work one tick allows, in work units (see the costs above).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanBudget {
    per_tick: u32,
}

impl PlanBudget {
    /// No bound: every plan is made in the tick it starts in.
    pub const UNLIMITED: PlanBudget = PlanBudget { per_tick: u32::MAX };

    /// 8 % of a control period `period_s`, never less than the dearest single step.
    #[must_use]
    pub fn for_period(period_s: f64) -> PlanBudget {
        let units = (PLAN_SHARE * period_s * 1e6).clamp(0.0, f64::from(u32::MAX)) as u32;
        PlanBudget { per_tick: units.max(COST_BEGIN.max(COST_PASS_END).max(COST_MIDDLE_NEAREST)) }
    }

    /// Work units per tick.
    #[must_use]
    pub fn per_tick(self) -> u32 {
        self.per_tick
    }
}

/// Where a plan has got to.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// Solving waypoint `step + 1` of `steps`, its swivel offset `offset` next (0: none).
    Waypoints,
    /// The pass's path is made; its clearance is next.
    PassEnd,
}

/// The state of a plan between ticks.
#[derive(Debug, Clone, Copy)]
struct Progress {
    contact: Contact,
    upper: bool,
    effector: Joint,
    direction: DVec3,
    /// The touching segment should end this far from the hazard.
    wanted: f64,
    length: f64,
    pass: usize,
    stage: Stage,
    step: usize,
    steps: usize,
    offset: usize,
    /// The last try needed the search for the nearest pose within limits: the next likely does.
    dear: bool,
    /// The effector's position at the commanded pose.
    start: DVec3,
    /// The limb's clearance from the body the path may not go below.
    allowed: f64,
    table_swivel: f64,
    /// A foot keeps its orientation as it withdraws.
    foot: Option<DQuat>,
    shortened: bool,
    cleared: f64,
    speed_scale: f64,
}

/// How a waypoint's try went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Try {
    Placed,
    /// Into the body: the next swivel offset is to be tried.
    Again,
    /// Into the body at every offset: the path ends before this waypoint.
    Blocked,
}

/// A finished plan, for the reflex's record.
#[derive(Debug, Clone, Copy)]
pub(super) struct Planned {
    pub escape: DVec3,
    /// Short of the escape distance: the body in the way, or the limb at its reach or limits.
    pub shortened: bool,
    pub effector: Joint,
}

/// One limb's planning scratch, sized once, and its plan in progress.
#[derive(Debug)]
pub(super) struct Planner {
    // The commanded pose being planned from (`angles`, `pose`, `frames`, `root`), a second
    // pose for checks, and the synergy's or planned pose's angles.
    angles: Vec<f64>,
    pose: Pose,
    frames: Frames,
    check: PoseCheck,
    root: DVec3,
    other: Vec<f64>,
    progress: Option<Progress>,
}

impl Planner {
    pub(super) fn new(config: &Puppet, volumes: &BodyVolumes) -> Planner {
        Planner {
            angles: vec![0.0; config.servos.len()],
            pose: Pose::rest(),
            frames: Frames::default(),
            check: PoseCheck::new(volumes),
            root: DVec3::ZERO,
            other: vec![0.0; config.servos.len()],
            progress: None,
        }
    }

    /// Drops the plan in progress.
    pub(super) fn cancel(&mut self) {
        self.progress = None;
    }
}

/// What planning reads.
pub(super) struct PlanInput<'a> {
    pub config: &'a Puppet,
    pub volumes: &'a BodyVolumes,
    pub settings: &'a ReflexSettings,
}

impl LimbReflex {
    /// Begins the plan of a withdrawal from `contact`, starting from the tick's commanded angles
    /// and root, if `budget` affords it (else the limb waits a tick). Returns whether it began.
    pub(super) fn begin_plan(
        &mut self,
        input: &PlanInput<'_>,
        contact: Contact,
        from: &ReflexInput<'_>,
        budget: &mut u32,
    ) -> bool {
        if *budget < COST_BEGIN {
            return false;
        }
        *budget -= COST_BEGIN;
        let (commanded, root, proximity, speed_scale) =
            (from.commanded, from.root_translation, &*from.proximity, from.speed_scale);
        let config = input.config;
        let p = &mut self.planner;
        p.angles.copy_from_slice(commanded);
        p.root = root;
        pose_from_servo_angles(config, &p.angles, &mut p.pose);
        p.pose.root_translation = p.root;
        config.body.fk(&p.pose, &mut p.frames);

        let upper = matches!(contact.limb, Some((_, LimbPart::Upper)));
        let (root_joint, middle, end) = self.limb.joints();
        let effector = if upper { middle } else { end };
        let direction = self.escape_direction(input, &contact, effector);
        let settings = input.settings;
        let wanted = settings.escape_m * contact.danger * settings.vigour;
        let margin = proximity.hazard(contact.hazard).map_or(0.0, |h| h.margin_m);
        // The touching point moves less than the effector when it lies between the root and the
        // effector: start from the lever ratio, then correct by the planned pose's clearance.
        let p = &self.planner;
        let start = p.frames.position(effector);
        let root = p.frames.position(root_joint);
        let reach = (start - root).length();
        let lever =
            if reach > 1e-9 { ((contact.body_point - root).length() / reach).clamp(0.3, 1.0) } else { 1.0 };
        let length = (wanted + (margin - contact.distance_m).max(0.0)) / lever;
        let mut progress = Progress {
            contact,
            upper,
            effector,
            direction,
            wanted,
            length,
            pass: 0,
            stage: Stage::Waypoints,
            step: 0,
            steps: 0,
            offset: 0,
            dear: false,
            start,
            allowed: 0.0,
            table_swivel: 0.0,
            foot: None,
            shortened: false,
            cleared: contact.distance_m,
            speed_scale,
        };
        self.begin_pass(input, &mut progress);
        self.planner.progress = Some(progress);
        true
    }

    /// Goes on with the plan in progress within `budget`. Returns the plan once it is made; its
    /// path is then in `self.plan`.
    /// `fresh` is a tick's whole budget, for a try that may need one to itself.
    pub(super) fn continue_plan(
        &mut self,
        input: &PlanInput<'_>,
        proximity: &mut ProximityModel,
        budget: &mut u32,
        fresh: u32,
    ) -> Option<Planned> {
        let mut g = self.planner.progress?;
        let done = loop {
            match g.stage {
                Stage::Waypoints => {
                    // A middle joint's try is afforded at its dearest; an end joint's search for
                    // the nearest pose waits for a fresh tick once one try has needed it.
                    let worst = if g.upper { COST_MIDDLE_NEAREST } else { COST_TRY };
                    if g.step == g.steps {
                        g.stage = Stage::PassEnd;
                    } else if *budget < worst || (g.dear && *budget < fresh.min(COST_END_NEAREST)) {
                        break false;
                    } else {
                        let (outcome, clamped) = self.try_waypoint(input, &mut g);
                        g.dear = clamped && !g.upper;
                        let cost = match (clamped, g.upper) {
                            (false, _) => COST_TRY,
                            (true, true) => COST_MIDDLE_NEAREST,
                            (true, false) => COST_END_NEAREST,
                        };
                        *budget = budget.saturating_sub(cost);
                        match outcome {
                            Try::Placed => {
                                g.step += 1;
                                g.offset = 0;
                            }
                            Try::Again => g.offset += 1,
                            Try::Blocked => {
                                g.shortened = true;
                                g.stage = Stage::PassEnd;
                            }
                        }
                    }
                }
                Stage::PassEnd => {
                    if *budget < COST_PASS_END {
                        break false;
                    }
                    *budget -= COST_PASS_END;
                    // Leave the scratch angles at the commanded pose for the next pass.
                    self.servos.scatter(self.plan.first(), &mut self.planner.angles);
                    g.cleared = self.planned_clearance(input.config, input.volumes, g.contact, proximity);
                    let c = g.contact.distance_m;
                    if g.shortened
                        || g.cleared >= g.wanted - CLEARANCE_SLACK_M
                        || g.cleared <= c
                        || g.pass + 1 == REFINE_PASSES
                    {
                        break true;
                    }
                    // Distance gained grows about linearly with the escape length near the contact.
                    let gain = (g.cleared - c) / g.length;
                    g.length = ((g.wanted - c) / gain).min(MAX_ESCAPE_GROWTH * g.length);
                    g.pass += 1;
                    self.begin_pass(input, &mut g);
                }
            }
        };
        if !done {
            self.planner.progress = Some(g);
            return None;
        }
        self.planner.progress = None;
        Some(Planned {
            escape: g.direction * g.length,
            shortened: g.shortened || g.cleared < g.wanted - CLEARANCE_SLACK_M,
            effector: g.effector,
        })
    }

    /// Starts a pass: the path from the commanded pose (in the planner's `angles` / `frames`)
    /// moving the effector by the current escape.
    fn begin_pass(&mut self, input: &PlanInput<'_>, g: &mut Progress) {
        let escape = g.direction * g.length;
        g.steps =
            ((escape.length() / input.settings.spacing_m).ceil() as usize).clamp(1, super::MAX_WAYPOINTS);
        g.step = 0;
        g.offset = 0;
        g.stage = Stage::Waypoints;
        g.shortened = false;
        // The path may not take the limb deeper into the body than it already is.
        let p = &mut self.planner;
        p.check.set(input.volumes, input.config, &p.angles, p.root);
        g.allowed = p.check.limb_clearance(self.limb, obstacles(self.limb)).min(0.0) - 1e-3;
        self.plan.start(&self.servos.gather(&p.angles));
        g.table_swivel = self.solver.swivel_of(&p.angles);
        g.foot = (!self.limb.is_arm()).then(|| p.frames.orientation(self.limb.joints().2));
    }

    /// One IK try of waypoint `g.step + 1`, at swivel offset `g.offset`: appended to the path
    /// if the limb stays out of the body. Also returns whether the try needed the search for
    /// the nearest pose within limits (the IK's `clamped`).
    fn try_waypoint(&mut self, input: &PlanInput<'_>, g: &mut Progress) -> (Try, bool) {
        let config = input.config;
        let step = g.step + 1;
        let target = g.start + g.direction * g.length * (step as f64 / g.steps as f64);
        let previous = *self.plan.last();
        let p = &mut self.planner;
        // Each try starts from the previous waypoint, so the branch stays continuous.
        self.servos.scatter(&previous, &mut p.angles);
        let sol = if g.upper {
            self.solver.solve_middle(&p.frames, target, &mut p.angles)
        } else {
            // The table's natural swivel first; offsets from it if the limb would go into the
            // body.
            let mut goal = match g.offset {
                0 => Goal::at(target),
                k => Goal::at(target).with_swivel(g.table_swivel + SWIVEL_TRIES[k - 1]),
            };
            if let Some(q) = g.foot {
                goal = goal.with_orientation(q);
            }
            let sol = self.solver.solve(&p.frames, &goal, &mut p.angles);
            if g.offset == 0 {
                g.table_swivel = sol.swivel_wanted_rad();
            }
            sol
        };
        let clamped = sol.clamped;
        // Only the limb moved since the full set at the pass's start.
        p.check.set_limb(input.volumes, config, &p.angles, self.limb);
        if p.check.limb_clearance(self.limb, obstacles(self.limb)) >= g.allowed {
            let next = self.servos.gather(&p.angles);
            let speed = input.settings.speed_fraction * g.speed_scale;
            let dt = self.servos.move_time(config, &previous, &next, speed);
            self.plan.push(&next, dt);
            return (Try::Placed, clamped);
        }
        let offsets = if g.upper { 0 } else { SWIVEL_TRIES.len() };
        (if g.offset < offsets { Try::Again } else { Try::Blocked }, clamped)
    }

    /// The touching segment's distance from the hazard at the path's last waypoint.
    fn planned_clearance(
        &mut self,
        config: &Puppet,
        volumes: &BodyVolumes,
        contact: Contact,
        proximity: &mut ProximityModel,
    ) -> f64 {
        let p = &mut self.planner;
        p.other.copy_from_slice(&p.angles);
        self.servos.scatter(self.plan.last(), &mut p.other);
        // Only the limb differs from the pose checked last.
        p.check.set_limb(volumes, config, &p.other, self.limb);
        let capsule = *p.check.posed.capsule(contact.segment);
        let near = contact.triangle.map(|t| t.index);
        proximity.capsule_separation(&capsule, contact.hazard, near).map_or(f64::INFINITY, |s| s.distance_m)
    }

    fn escape_direction(&mut self, input: &PlanInput<'_>, contact: &Contact, effector: Joint) -> DVec3 {
        let normal = contact.normal.try_normalize().unwrap_or(DVec3::Y);
        match input.settings.style {
            EscapeStyle::Normal => normal,
            EscapeStyle::TriangleCentre => {
                contact.triangle_escape().and_then(DVec3::try_normalize).unwrap_or(normal)
            }
            EscapeStyle::Synergy(w) => {
                let s = self.synergy_direction(input, effector).unwrap_or(normal);
                ((1.0 - w) * normal + w * s).try_normalize().unwrap_or(normal)
            }
        }
    }

    /// Where the effector goes under the human withdrawal synergy from the commanded pose:
    /// arms flex the elbow and raise the upper arm forward, legs flex the hip and knee.
    fn synergy_direction(&mut self, input: &PlanInput<'_>, effector: Joint) -> Option<DVec3> {
        let config = input.config;
        let (root, middle, _) = self.limb.joints();
        let p = &mut self.planner;
        p.other.copy_from_slice(&p.angles);
        // Shoulder and hip flexion are about −X; elbow flexion about −X, knee flexion about +X
        // (H-Anim frame; see behavior::walk).
        let q_root =
            DQuat::from_axis_angle(DVec3::NEG_X, SYNERGY_ROOT_RAD) * joint_rotation(config, root, &p.other);
        decompose_joint(config, root, q_root, &mut p.other);
        let axis = if self.limb.is_arm() { DVec3::NEG_X } else { DVec3::X };
        let q_mid =
            DQuat::from_axis_angle(axis, SYNERGY_MIDDLE_RAD) * joint_rotation(config, middle, &p.other);
        decompose_joint(config, middle, q_mid, &mut p.other);
        p.check.set(input.volumes, config, &p.other, p.root);
        (p.check.frames.position(effector) - p.frames.position(effector)).try_normalize()
    }
}
