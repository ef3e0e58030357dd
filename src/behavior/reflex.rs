//! The withdrawal reflex (Hsu & Li, "Procedural Animation for Human Subconscious Motions").
//!
//! A limb segment whose signed distance to a dangerous hazard falls below the hazard's margin
//! (or, with the predictive trigger, would fall below it within the reflex latency plus the bus
//! delay at its closing speed) triggers a reflex of that limb:
//!
//! 1. **Latency**: the main motion goes on for the reflex latency ([`super::latency`]).
//! 2. **Plan**: the escape vector is the contact's normal (hazard → body; or the paper's
//!    triangle-centre variant; or the `synergy` blend with the human withdrawal pattern), its
//!    length the escape distance × danger × reflex vigour plus any penetration. A contact on the
//!    upper segment (upper arm, thigh) moves the middle joint (elbow, knee) by the root alone;
//!    on the lower segment (forearm, hand, shank, foot) it moves the end joint (wrist, ankle).
//!    Waypoints along the escape, one per `spacing_m`, are each solved with the limb IK,
//!    with the swivel table's natural swivel (offsets from it are tried when a waypoint would take
//!    the limb into the trunk, the head or its twin limb — [`obstacles`]; the path stops before a
//!    waypoint that cannot be kept out), and timed so
//!    the fastest servo moves at `speed_fraction` of its velocity limit: the guard never has to
//!    clip the path.
//! 3. **Withdraw, hold, blend back** to the main motion, then a refractory period.
//!
//! Each limb has its own reflex (two limbs touching at once both withdraw); the others keep
//! the main motion. Nothing here allocates after construction.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use super::latency::{Latency, latency_ms};
pub use super::path::obstacles;
use super::path::{LimbPath, LimbServos, MAX_LIMB_SERVOS, PoseCheck};
use crate::ik::{Goal, LimbSolver};
use crate::proximity::{BodyVolumes, Contact, HazardId, ProximityModel};
use crate::puppet::Puppet;
use crate::puppet::mapping::{decompose_joint, joint_rotation, pose_from_servo_angles};
use crate::skeleton::{Frames, Joint, Limb, LimbPart, Pose, Segment};

/// A reflex started: which limb, from which hazard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReflexStart {
    /// The limb that withdraws.
    pub limb: Limb,
    /// The hazard it touched (or was about to).
    pub hazard: HazardId,
}

/// Most waypoints of one withdrawal.
pub const MAX_WAYPOINTS: usize = 64;
/// Most reflexes a run records (further ones are counted).
const MAX_RECORDS: usize = 1024;
/// Swivel offsets tried, radians, when a waypoint would take the limb into the body.
const SWIVEL_TRIES: [f64; 6] = [0.35, -0.35, 0.7, -0.7, 1.05, -1.05];
/// Plans per withdrawal: the first, then corrections toward the wanted clearance.
const REFINE_PASSES: usize = 3;
/// Clearance a plan may fall short of the wanted one, metres.
const CLEARANCE_SLACK_M: f64 = 0.0005;
/// Most a correction may lengthen the escape, as a factor.
const MAX_ESCAPE_GROWTH: f64 = 2.5;
/// The synergy's shoulder or hip flexion and elbow or knee flexion, radians (direction only).
const SYNERGY_ROOT_RAD: f64 = 0.35;
const SYNERGY_MIDDLE_RAD: f64 = 0.5;

/// How the escape direction is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EscapeStyle {
    /// The contact normal, perpendicular to the hazard (the paper).
    Normal,
    /// For mesh hazards, body point minus the hazard triangle's centre (the paper's variant);
    /// the normal for other shapes.
    TriangleCentre,
    /// The normal blended (weight `w` in 0–1) with the direction the effector takes under the
    /// human withdrawal synergy: elbow flexion and shoulder forward flexion for arms (Serrao et
    /// al.: with wrist adduction, > 90 % of trials), hip and knee flexion for legs.
    Synergy(f64),
}

/// Reflex settings (scenario `[reflex]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflexSettings {
    /// Delay from contact to the start of the withdrawal.
    pub latency: Latency,
    /// Escape distance at danger 1, metres.
    pub escape_m: f64,
    /// Distance between waypoints, metres.
    pub spacing_m: f64,
    /// Seconds the withdrawn pose is held.
    pub hold_s: f64,
    /// Seconds of the blend from the withdrawn pose back to the main motion.
    pub blend_s: f64,
    /// Seconds after the blend during which only a real contact (not a prediction) triggers
    /// the limb again.
    pub refractory_s: f64,
    /// How the escape direction is chosen.
    pub style: EscapeStyle,
    /// Trigger on the predicted distance (closing speed × (latency + bus delay)).
    pub predictive: bool,
    /// Time from a reading to its goal reaching the servos, for the predictive trigger, s.
    pub bus_delay_s: f64,
    /// Scales the escape distance (the personality's reflex vigour).
    pub vigour: f64,
    /// Fraction of each servo's velocity limit the fastest servo of a withdrawal uses.
    pub speed_fraction: f64,
}

impl ReflexSettings {
    /// Defaults for a body of the given scale (1 = the 1.75 m default body).
    #[must_use]
    pub fn defaults(scale: f64) -> ReflexSettings {
        ReflexSettings {
            latency: Latency::Fixed(0.0),
            escape_m: 0.15 * scale,
            spacing_m: 0.01 * scale,
            hold_s: 0.5,
            blend_s: 0.8,
            refractory_s: 1.0,
            style: EscapeStyle::Normal,
            predictive: false,
            bus_delay_s: 0.02,
            vigour: 1.0,
            speed_fraction: 0.95,
        }
    }
}

impl ReflexRecord {
    /// The record as `summary.json` lists it, with the hazard's name.
    #[must_use]
    pub fn entry(&self, hazard_name: &str) -> ReflexEntry {
        ReflexEntry {
            t_s: self.t_s,
            limb: self.limb.name().to_owned(),
            segment: self.segment.name().to_owned(),
            effector: self.effector.name().to_owned(),
            hazard: hazard_name.to_owned(),
            escape: self.escape.to_array(),
            latency_ms: self.latency_ms,
            duration_ms: finite(self.duration_ms),
            min_distance_m: finite(self.min_distance_m),
            clearance_m: finite(self.clearance_m),
            limb_clearance_m: finite(self.limb_clearance_m),
            shortened: self.shortened,
            contact_point: Some(self.contact_point.to_array()),
            hazard_point: Some(self.hazard_point.to_array()),
            normal: Some(self.normal.to_array()),
        }
    }
}

/// `None` (JSON `null`) for a value not measured (NaN) or unbounded.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// One reflex as `summary.json`'s `reflexes` lists it: a [`ReflexRecord`] with names for its
/// limb, segment, joint and hazard, and `null` for what was not measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReflexEntry {
    /// When the contact triggered it, run time in seconds.
    pub t_s: f64,
    /// [`Limb::name`].
    pub limb: String,
    /// [`Segment::name`] of the touching segment.
    pub segment: String,
    /// [`Joint::name`] of the joint the withdrawal moves: the elbow or knee for a contact on the
    /// upper arm or thigh, the wrist or ankle otherwise.
    pub effector: String,
    /// The hazard's name (`(removed hazard N)` for one removed since).
    pub hazard: String,
    /// The planned escape vector, metres.
    pub escape: [f64; 3],
    /// Delay from contact to the start of the withdrawal, ms.
    pub latency_ms: f64,
    /// Trigger to the withdrawn pose (latency + movement), without hold and blend, ms.
    pub duration_ms: Option<f64>,
    /// Smallest signed distance between the limb and the hazard from trigger to the end of the
    /// withdrawal (negative = deepest penetration), metres.
    pub min_distance_m: Option<f64>,
    /// Distance between the touching segment and the hazard at the end of the hold, metres.
    pub clearance_m: Option<f64>,
    /// The same for the whole limb (its closest segment), metres.
    pub limb_clearance_m: Option<f64>,
    /// The withdrawal stopped early to keep out of the body.
    pub shortened: bool,
    /// The touching segment's surface point at the trigger, metres (humanoid frame); `None` in
    /// summaries written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_point: Option<[f64; 3]>,
    /// The hazard's surface point nearest it at the trigger, metres (humanoid frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hazard_point: Option<[f64; 3]>,
    /// The contact normal at the trigger: unit vector from the hazard toward the body.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
}

/// One reflex, as `summary.json` lists it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflexRecord {
    /// When the contact triggered it.
    pub t_s: f64,
    /// The limb that withdrew.
    pub limb: Limb,
    /// The limb segment that touched the hazard.
    pub segment: Segment,
    /// The joint the withdrawal moves: the middle joint (elbow, knee) for a contact on the
    /// upper segment, else the end joint (wrist, ankle).
    pub effector: Joint,
    /// The hazard touched.
    pub hazard: HazardId,
    /// The planned escape vector, metres.
    pub escape: DVec3,
    /// Delay from contact to the start of the withdrawal, ms.
    pub latency_ms: f64,
    /// Trigger to the withdrawn pose (latency + movement), without hold and blend.
    pub duration_ms: f64,
    /// Smallest signed distance between the limb and the hazard from trigger to the end of the
    /// withdrawal (negative = deepest penetration).
    pub min_distance_m: f64,
    /// Distance between the touching segment and the hazard at the end of the hold (measured
    /// pose).
    pub clearance_m: f64,
    /// The same for the whole limb (its closest segment).
    pub limb_clearance_m: f64,
    /// The withdrawal stopped early to keep out of the body.
    pub shortened: bool,
    /// The touching segment's surface point at the trigger ([`Contact::body_point`]).
    pub contact_point: DVec3,
    /// The hazard's surface point nearest it ([`Contact::hazard_point`]).
    pub hazard_point: DVec3,
    /// The contact normal, hazard → body ([`Contact::normal`]).
    pub normal: DVec3,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    /// Contact felt; the withdrawal starts at `start_s`. A contact while blending back keeps
    /// the blend (`start`, `until`) going through the latency, so the targets stay continuous.
    Latent {
        start_s: f64,
        blend: Option<(f64, f64)>,
    },
    Withdrawing {
        start_s: f64,
    },
    Holding {
        until_s: f64,
    },
    Blending {
        start_s: f64,
        until_s: f64,
    },
    Refractory {
        until_s: f64,
    },
}

struct LimbReflex {
    limb: Limb,
    solver: LimbSolver,
    servos: LimbServos,
    phase: Phase,
    trigger: Option<Contact>,
    plan: Box<LimbPath>,
    /// Index of this reflex's record.
    record: Option<usize>,
    /// Previous tick's closest (hazard, distance), for the closing speed.
    previous: Option<(HazardId, f64)>,
}

/// The reflex layer of every limb.
pub struct ReflexLayer {
    settings: ReflexSettings,
    limbs: Vec<LimbReflex>,
    volumes: BodyVolumes,
    // Scratch, sized once: the commanded pose being planned from (`angles`, `pose`, `frames`),
    // a second pose for checks, and the synergy's angles.
    angles: Vec<f64>,
    pose: Pose,
    frames: Frames,
    check: PoseCheck,
    /// Root translation of the pose being planned from.
    root: DVec3,
    synergy: Vec<f64>,
    records: Vec<ReflexRecord>,
    records_lost: u64,
}

impl std::fmt::Debug for ReflexLayer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReflexLayer")
            .field("settings", &self.settings)
            .field("records", &self.records.len())
            .finish()
    }
}

/// What the reflex layer reads and writes each tick.
pub struct ReflexInput<'a> {
    /// Run time, seconds.
    pub now_s: f64,
    /// The puppet.
    pub config: &'a Puppet,
    /// Contacts and hazards of this tick (from the measured pose).
    pub proximity: &'a mut ProximityModel,
    /// Last commanded angle per servo: where the withdrawal starts.
    pub commanded: &'a [f64],
    /// Target angle per servo from the layers below; the reflexing limbs' servos are replaced.
    pub targets: &'a mut [f64],
    /// Fraction of the velocity limits the guard allows now (below 1 during the start ramp).
    pub speed_scale: f64,
    /// Where the humanoid root is (it moves when the pelvis shifts over planted feet).
    pub root_translation: DVec3,
}

impl ReflexLayer {
    /// Reflexes for every limb the IK can solve on this puppet.
    #[must_use]
    pub fn new(config: &Puppet, settings: ReflexSettings) -> ReflexLayer {
        let limbs = Limb::ALL
            .into_iter()
            .filter_map(|limb| {
                let solver = LimbSolver::new(config, limb).ok()?;
                let servos = LimbServos::of(&solver);
                Some(LimbReflex {
                    limb,
                    solver,
                    servos,
                    phase: Phase::Idle,
                    trigger: None,
                    plan: LimbPath::boxed(),
                    record: None,
                    previous: None,
                })
            })
            .collect();
        let volumes = BodyVolumes::from_puppet(config);
        let check = PoseCheck::new(&volumes);
        ReflexLayer {
            settings,
            limbs,
            volumes,
            angles: vec![0.0; config.servos.len()],
            pose: Pose::rest(),
            frames: Frames::default(),
            check,
            root: DVec3::ZERO,
            synergy: vec![0.0; config.servos.len()],
            records: Vec::with_capacity(MAX_RECORDS),
            records_lost: 0,
        }
    }

    /// The settings the layer was built with.
    #[must_use]
    pub fn settings(&self) -> &ReflexSettings {
        &self.settings
    }

    /// Whether any limb is withdrawing, holding or blending back.
    #[must_use]
    pub fn is_active(&self) -> bool {
        self.limbs.iter().any(|l| {
            matches!(l.phase, Phase::Withdrawing { .. } | Phase::Holding { .. } | Phase::Blending { .. })
        })
    }

    /// Whether `limb` is under a reflex (including its latency), so idle layers leave it alone.
    #[must_use]
    pub fn is_busy(&self, limb: Limb) -> bool {
        self.limbs
            .iter()
            .any(|l| l.limb == limb && !matches!(l.phase, Phase::Idle | Phase::Refractory { .. }))
    }

    /// The reflexes so far.
    #[must_use]
    pub fn records(&self) -> &[ReflexRecord] {
        &self.records
    }

    /// Reflexes not recorded because the list was full.
    #[must_use]
    pub fn records_lost(&self) -> u64 {
        self.records_lost
    }

    /// Drops every reflex in progress (e-stop, shutdown): the limbs go back to the main motion.
    pub fn cancel(&mut self, proximity: &mut ProximityModel) {
        for li in 0..self.limbs.len() {
            // A limb already at its withdrawn pose still reports its clearance.
            if matches!(self.limbs[li].phase, Phase::Holding { .. }) {
                self.measure_clearance(li, proximity);
            }
            let l = &mut self.limbs[li];
            l.phase = Phase::Idle;
            l.trigger = None;
            l.record = None;
        }
    }

    /// One tick: triggers, plans, and overrides the reflexing limbs' targets. Events (reflex
    /// starts) are passed to `emit`.
    pub fn update(&mut self, mut input: ReflexInput<'_>, dt: f64, mut emit: impl FnMut(ReflexStart)) {
        let now = input.now_s;
        for li in 0..self.limbs.len() {
            self.track_min_distance(li, input.proximity);
            let phase = self.limbs[li].phase;
            match phase {
                Phase::Idle | Phase::Refractory { .. } | Phase::Blending { .. } => {
                    if let Phase::Blending { until_s, .. } = phase
                        && now >= until_s
                    {
                        let l = &mut self.limbs[li];
                        l.phase = Phase::Refractory { until_s: now + self.settings.refractory_s };
                        l.trigger = None;
                        l.record = None;
                    }
                    if let Phase::Refractory { until_s } = self.limbs[li].phase
                        && now >= until_s
                    {
                        self.limbs[li].phase = Phase::Idle;
                    }
                    // Blending back or refractory, only a real contact triggers again: the limb
                    // must never rest on a hazard, but a prediction may not re-fire at once.
                    let contact_only = self.limbs[li].phase != Phase::Idle;
                    if let Some(c) = self.triggering_contact(li, input.proximity, dt, contact_only) {
                        self.trigger(li, c, &mut input, now, &mut emit);
                    }
                    self.limbs[li].previous = closest(input.proximity.contacts(), self.limbs[li].limb);
                }
                Phase::Latent { start_s, .. } => {
                    if now >= start_s {
                        self.start_withdrawal(li, &mut input, now);
                    }
                }
                Phase::Withdrawing { start_s } => {
                    if now - start_s >= self.limbs[li].plan.duration() {
                        self.limbs[li].phase = Phase::Holding { until_s: now + self.settings.hold_s };
                        if let Some(r) = self.limbs[li].record {
                            self.records[r].duration_ms = (now - self.records[r].t_s) * 1000.0;
                        }
                    }
                }
                Phase::Holding { until_s } => {
                    if now >= until_s {
                        self.measure_clearance(li, input.proximity);
                        self.limbs[li].phase =
                            Phase::Blending { start_s: now, until_s: now + self.settings.blend_s };
                    }
                }
            }
            self.apply(li, now, input.targets);
        }
    }

    /// Starts a reflex of limb `li` from contact `c`: records it, and after the latency (at once
    /// for none) plans the withdrawal from the commanded pose.
    fn trigger(
        &mut self,
        li: usize,
        c: Contact,
        input: &mut ReflexInput<'_>,
        now: f64,
        emit: &mut impl FnMut(ReflexStart),
    ) {
        let hazard = input.proximity.hazard(c.hazard);
        let temperature = hazard.and_then(|h| h.temperature_c);
        let latency_s = latency_ms(self.settings.latency, c.kind, temperature, c.segment) / 1000.0;
        let l = &mut self.limbs[li];
        l.trigger = Some(c);
        let blend = match l.phase {
            Phase::Blending { start_s, until_s } => Some((start_s, until_s)),
            _ => None,
        };
        l.phase = Phase::Latent { start_s: now + latency_s, blend };
        l.record = if self.records.len() < MAX_RECORDS {
            let (_, middle, end) = l.limb.joints();
            let effector = match c.limb.map(|(_, p)| p) {
                Some(LimbPart::Upper) => middle,
                _ => end,
            };
            self.records.push(ReflexRecord {
                t_s: now,
                limb: l.limb,
                segment: c.segment,
                effector,
                hazard: c.hazard,
                escape: DVec3::ZERO,
                latency_ms: latency_s * 1000.0,
                duration_ms: f64::NAN,
                min_distance_m: c.distance_m,
                clearance_m: f64::NAN,
                limb_clearance_m: f64::NAN,
                shortened: false,
                contact_point: c.body_point,
                hazard_point: c.hazard_point,
                normal: c.normal,
            });
            Some(self.records.len() - 1)
        } else {
            self.records_lost += 1;
            None
        };
        emit(ReflexStart { limb: l.limb, hazard: c.hazard });
        // A zero latency withdraws in this very tick.
        if latency_s <= 0.0 {
            self.start_withdrawal(li, input, now);
        }
    }

    /// The contact that triggers a reflex of limb `li` this tick, if any: the closest one within
    /// the margin of a dangerous hazard (or predicted to be within it, with the predictive trigger).
    fn triggering_contact(
        &self,
        li: usize,
        proximity: &ProximityModel,
        dt: f64,
        contact_only: bool,
    ) -> Option<Contact> {
        let l = &self.limbs[li];
        let mut best: Option<Contact> = None;
        for c in proximity.contacts() {
            let Some((limb, _)) = c.limb else { continue };
            if limb != l.limb || c.danger <= 0.0 {
                continue;
            }
            let margin = proximity.hazard(c.hazard).map_or(0.0, |h| h.margin_m);
            let triggers = c.within_margin
                || (self.settings.predictive && !contact_only && {
                    let closing = match l.previous {
                        Some((h, d)) if h == c.hazard && dt > 0.0 => ((d - c.distance_m) / dt).max(0.0),
                        _ => 0.0,
                    };
                    let temperature = proximity.hazard(c.hazard).and_then(|h| h.temperature_c);
                    let lead = latency_ms(self.settings.latency, c.kind, temperature, c.segment) / 1000.0
                        + self.settings.bus_delay_s;
                    c.distance_m - closing * lead <= margin
                });
            if triggers && best.is_none_or(|b| c.distance_m < b.distance_m) {
                best = Some(*c);
            }
        }
        best
    }

    fn track_min_distance(&mut self, li: usize, proximity: &ProximityModel) {
        let l = &self.limbs[li];
        let (Some(r), Some(t)) = (l.record, l.trigger) else { return };
        if !matches!(l.phase, Phase::Latent { .. } | Phase::Withdrawing { .. }) {
            return;
        }
        for c in proximity.contacts() {
            if c.hazard == t.hazard && c.limb.is_some_and(|(limb, _)| limb == l.limb) {
                let m = &mut self.records[r].min_distance_m;
                *m = m.min(c.distance_m);
            }
        }
    }

    /// The touching segment's distance from the hazard at the withdrawn pose (measured), and the
    /// whole limb's.
    fn measure_clearance(&mut self, li: usize, proximity: &mut ProximityModel) {
        let l = &self.limbs[li];
        let (Some(r), Some(t)) = (l.record, l.trigger) else { return };
        let mut limb_clearance = f64::INFINITY;
        for segment in Segment::ALL {
            if segment.limb_part().is_some_and(|(limb, _)| limb == l.limb)
                && let Some(sep) = proximity.segment_separation(segment, t.hazard)
            {
                limb_clearance = limb_clearance.min(sep.distance_m);
            }
        }
        let rec = &mut self.records[r];
        rec.clearance_m =
            proximity.segment_separation(t.segment, t.hazard).map_or(f64::NAN, |s| s.distance_m);
        rec.limb_clearance_m = limb_clearance;
    }

    /// Plans the withdrawal of limb `li` from its trigger contact, starting from the commanded
    /// angles, and starts it.
    fn start_withdrawal(&mut self, li: usize, input: &mut ReflexInput<'_>, now: f64) {
        let config = input.config;
        let Some(trigger) = self.limbs[li].trigger else { return };
        // The contact as it is now (the limb moved during the latency), else as it was.
        let limb = self.limbs[li].limb;
        let contact = input
            .proximity
            .contacts()
            .iter()
            .filter(|c| c.hazard == trigger.hazard && c.limb.is_some_and(|(l, _)| l == limb))
            .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
            .copied()
            .unwrap_or(trigger);
        // The commanded pose: where the withdrawal starts, and the frame the IK works in.
        self.angles.copy_from_slice(input.commanded);
        self.root = input.root_translation;
        pose_from_servo_angles(config, &self.angles, &mut self.pose);
        self.pose.root_translation = self.root;
        config.body.fk(&self.pose, &mut self.frames);

        let upper = matches!(contact.limb, Some((_, LimbPart::Upper)));
        let (_, middle, end) = limb.joints();
        let effector = if upper { middle } else { end };
        let direction = self.escape_direction(li, &contact, config, effector);
        // The touching segment should end this far from the hazard.
        let wanted = self.settings.escape_m * contact.danger * self.settings.vigour;
        let margin = input.proximity.hazard(contact.hazard).map_or(0.0, |h| h.margin_m);
        // The touching point moves less than the effector when it lies between the root and the
        // effector: start from the lever ratio, then correct by the planned pose's clearance.
        let start = self.frames.position(effector);
        let root = self.frames.position(limb.joints().0);
        let reach = (start - root).length();
        let lever =
            if reach > 1e-9 { ((contact.body_point - root).length() / reach).clamp(0.3, 1.0) } else { 1.0 };
        let mut length = (wanted + (margin - contact.distance_m).max(0.0)) / lever;
        let mut shortened = false;
        let mut cleared = contact.distance_m;
        for _ in 0..REFINE_PASSES {
            shortened = self.plan_path(li, config, direction * length, upper, input.speed_scale);
            cleared = self.planned_clearance(li, config, contact, input.proximity);
            if shortened || cleared >= wanted - CLEARANCE_SLACK_M || cleared <= contact.distance_m {
                break;
            }
            // Distance gained grows about linearly with the escape length near the contact.
            let gain = (cleared - contact.distance_m) / length;
            length = ((wanted - contact.distance_m) / gain).min(MAX_ESCAPE_GROWTH * length);
        }
        let l = &mut self.limbs[li];
        l.phase = Phase::Withdrawing { start_s: now };
        if let Some(r) = l.record {
            let rec = &mut self.records[r];
            rec.escape = direction * length;
            // Short of the escape distance: the body in the way, or the limb at its reach or limits.
            rec.shortened = shortened || cleared < wanted - CLEARANCE_SLACK_M;
            rec.effector = effector;
        }
    }

    /// Fills limb `li`'s plan with waypoints moving its effector by `escape` from the commanded
    /// pose (in `self.angles` / `self.frames`). Returns true when the path had to stop early to
    /// keep the limb out of the body.
    fn plan_path(
        &mut self,
        li: usize,
        config: &Puppet,
        escape: DVec3,
        upper: bool,
        speed_scale: f64,
    ) -> bool {
        let limb = self.limbs[li].limb;
        let (_, middle, end) = limb.joints();
        let start = self.frames.position(if upper { middle } else { end });
        let steps = ((escape.length() / self.settings.spacing_m).ceil() as usize).clamp(1, MAX_WAYPOINTS);
        // The path may not take the limb deeper into the body than it already is.
        let allowed = self.check_clearance(limb, config).min(0.0) - 1e-3;
        let among = obstacles(limb);
        let l = &mut self.limbs[li];
        let servos = l.servos;
        l.plan.start(&servos.gather(&self.angles));
        let mut table_swivel = l.solver.swivel_of(&self.angles);
        // A foot keeps its orientation as it withdraws.
        let foot = (!limb.is_arm()).then(|| self.frames.orientation(end));
        let mut shortened = false;
        for step in 1..=steps {
            let target = start + escape * (step as f64 / steps as f64);
            let previous = *l.plan.last();
            let mut placed = false;
            let tries = if upper { &SWIVEL_TRIES[..0] } else { &SWIVEL_TRIES[..] };
            for &offset in std::iter::once(&0.0).chain(tries) {
                // Each try starts from the previous waypoint, so the branch stays continuous.
                servos.scatter(&previous, &mut self.angles);
                if upper {
                    l.solver.solve_middle(&self.frames, target, &mut self.angles);
                } else {
                    // The table's natural swivel first; offsets from it if the limb would go
                    // into the body.
                    let mut goal = if offset == 0.0 {
                        Goal::at(target)
                    } else {
                        Goal::at(target).with_swivel(table_swivel + offset)
                    };
                    if let Some(q) = foot {
                        goal = goal.with_orientation(q);
                    }
                    let sol = l.solver.solve(&self.frames, &goal, &mut self.angles);
                    if offset == 0.0 {
                        table_swivel = sol.swivel_wanted_rad();
                    }
                }
                // Only the limb moved since the full set in `check_clearance` above.
                self.check.set_limb(&self.volumes, config, &self.angles, limb);
                if self.check.limb_clearance(limb, among) >= allowed {
                    placed = true;
                    break;
                }
            }
            if !placed {
                shortened = true;
                break;
            }
            let next = servos.gather(&self.angles);
            let dt = servos.move_time(config, &previous, &next, self.settings.speed_fraction * speed_scale);
            l.plan.push(&next, dt);
        }
        // Leave the scratch angles at the commanded pose for the next pass.
        servos.scatter(l.plan.first(), &mut self.angles);
        shortened
    }

    /// The touching segment's distance from the hazard at the plan's last waypoint.
    fn planned_clearance(
        &mut self,
        li: usize,
        config: &Puppet,
        contact: Contact,
        proximity: &mut ProximityModel,
    ) -> f64 {
        let l = &self.limbs[li];
        self.synergy.copy_from_slice(&self.angles);
        l.servos.scatter(l.plan.last(), &mut self.synergy);
        // Right after `plan_path`: only the limb differs from the pose checked last.
        self.check.set_limb(&self.volumes, config, &self.synergy, l.limb);
        let capsule = *self.check.posed.capsule(contact.segment);
        let near = contact.triangle.map(|t| t.index);
        proximity.capsule_separation(&capsule, contact.hazard, near).map_or(f64::INFINITY, |s| s.distance_m)
    }

    /// The limb's clearance from the rest of the body at the scratch angles.
    fn check_clearance(&mut self, limb: Limb, config: &Puppet) -> f64 {
        self.check.set(&self.volumes, config, &self.angles, self.root);
        self.check.limb_clearance(limb, obstacles(limb))
    }

    fn escape_direction(&mut self, li: usize, contact: &Contact, config: &Puppet, effector: Joint) -> DVec3 {
        let normal = contact.normal.try_normalize().unwrap_or(DVec3::Y);
        match self.settings.style {
            EscapeStyle::Normal => normal,
            EscapeStyle::TriangleCentre => {
                contact.triangle_escape().and_then(DVec3::try_normalize).unwrap_or(normal)
            }
            EscapeStyle::Synergy(w) => {
                let s = self.synergy_direction(li, config, effector).unwrap_or(normal);
                ((1.0 - w) * normal + w * s).try_normalize().unwrap_or(normal)
            }
        }
    }

    /// Where the effector goes under the human withdrawal synergy from the commanded pose (in
    /// `self.angles` / `self.frames`): arms flex the elbow and raise the upper arm forward, legs
    /// flex the hip and knee.
    fn synergy_direction(&mut self, li: usize, config: &Puppet, effector: Joint) -> Option<DVec3> {
        let limb = self.limbs[li].limb;
        let (root, middle, _) = limb.joints();
        self.synergy.copy_from_slice(&self.angles);
        // Shoulder and hip flexion are about −X; elbow flexion about −X, knee flexion about +X
        // (H-Anim frame; see behavior::walk).
        let q_root = DQuat::from_axis_angle(DVec3::NEG_X, SYNERGY_ROOT_RAD)
            * joint_rotation(config, root, &self.synergy);
        decompose_joint(config, root, q_root, &mut self.synergy);
        let axis = if limb.is_arm() { DVec3::NEG_X } else { DVec3::X };
        let q_mid =
            DQuat::from_axis_angle(axis, SYNERGY_MIDDLE_RAD) * joint_rotation(config, middle, &self.synergy);
        decompose_joint(config, middle, q_mid, &mut self.synergy);
        self.check.set(&self.volumes, config, &self.synergy, self.root);
        (self.check.frames.position(effector) - self.frames.position(effector)).try_normalize()
    }

    /// Writes this limb's reflex targets.
    fn apply(&self, li: usize, now: f64, targets: &mut [f64]) {
        let l = &self.limbs[li];
        let mut a = [0.0; MAX_LIMB_SERVOS];
        match l.phase {
            Phase::Withdrawing { start_s } => l.plan.at(now - start_s, &mut a),
            Phase::Holding { .. } => a = *l.plan.last(),
            Phase::Blending { start_s, until_s } | Phase::Latent { blend: Some((start_s, until_s)), .. } => {
                let u = if until_s > start_s {
                    ((now - start_s) / (until_s - start_s)).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let s = u * u * (3.0 - 2.0 * u);
                let last = l.plan.last();
                for k in 0..l.servos.n {
                    let main = targets[l.servos.index[k]];
                    a[k] = last[k] + (main - last[k]) * s;
                }
            }
            _ => return,
        }
        l.servos.scatter(&a, targets);
    }
}

/// The closest contact of a limb, as (hazard, distance).
fn closest(contacts: &[Contact], limb: Limb) -> Option<(HazardId, f64)> {
    contacts
        .iter()
        .filter(|c| c.limb.is_some_and(|(l, _)| l == limb))
        .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
        .map(|c| (c.hazard, c.distance_m))
}

#[cfg(test)]
mod tests;
