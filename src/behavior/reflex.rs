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
//!    clip the path. The plan is made in steps within a share of each tick ([`PlanBudget`]); one that
//!    does not fit its tick goes on in the next, the limb holding still.
//! 3. **Withdraw, hold, blend back** to the main motion, then a refractory period.
//!
//! Each limb has its own reflex (two limbs touching at once both withdraw); the others keep
//! the main motion. Nothing here allocates after construction.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::latency::{Latency, latency_ms};
pub use super::path::obstacles;
use super::path::{LimbPath, LimbServos, MAX_LIMB_SERVOS};
use crate::ik::LimbSolver;
use crate::proximity::{BodyVolumes, Contact, HazardId, ProximityModel};
use crate::puppet::Puppet;
use crate::skeleton::{Joint, Limb, LimbPart, Segment};

mod plan;
pub use plan::PlanBudget;
use plan::{PlanInput, Planner};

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
/// Clearance a plan may fall short of the wanted one, metres.
const CLEARANCE_SLACK_M: f64 = 0.0005;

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
            plan_ms: finite(self.plan_ms),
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
    /// Time the plan took after the latency, ms (0 for a plan made in the tick it began);
    /// `null` for a plan not finished; missing in summaries written before it was recorded.
    #[serde(default)]
    pub plan_ms: Option<f64>,
    /// Trigger to the withdrawn pose (latency + plan + movement), without hold and blend, ms.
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
    /// Time the plan took after the latency (the limb held still), ms: 0 for a plan made in
    /// the tick it began.
    pub plan_ms: f64,
    /// Trigger to the withdrawn pose (latency + plan + movement), without hold and blend.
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
    /// The withdrawal's plan, begun at `began_s`, did not fit one tick: the limb holds the
    /// pose it starts from until the plan is made.
    Planning {
        began_s: f64,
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
    planner: Box<Planner>,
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
    /// Planning work a tick allows, shared by the limbs in order.
    budget: PlanBudget,
    /// Planning work done in the last tick.
    spent: u32,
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
        let volumes = BodyVolumes::from_puppet(config);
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
                    planner: Box::new(Planner::new(config, &volumes)),
                    record: None,
                    previous: None,
                })
            })
            .collect();
        ReflexLayer {
            settings,
            limbs,
            volumes,
            budget: PlanBudget::UNLIMITED,
            spent: 0,
            records: Vec::with_capacity(MAX_RECORDS),
            records_lost: 0,
        }
    }

    /// The same layer with a bound on the planning work of a tick (the controller gives its
    /// period's, [`PlanBudget::for_period`]; a layer is [`PlanBudget::UNLIMITED`] otherwise).
    #[must_use]
    pub fn with_budget(mut self, budget: PlanBudget) -> ReflexLayer {
        self.budget = budget;
        self
    }

    /// The settings the layer was built with.
    #[must_use]
    pub fn settings(&self) -> &ReflexSettings {
        &self.settings
    }

    /// Whether any limb is planning (holding still for it), withdrawing, holding or blending back.
    #[must_use]
    pub fn is_active(&self) -> bool {
        self.limbs.iter().any(|l| {
            matches!(
                l.phase,
                Phase::Planning { .. }
                    | Phase::Withdrawing { .. }
                    | Phase::Holding { .. }
                    | Phase::Blending { .. }
            )
        })
    }

    /// Planning work done in the last tick, in the units of [`PlanBudget`].
    #[must_use]
    pub fn last_plan_work(&self) -> u32 {
        self.spent
    }

    /// Whether a limb's withdrawal is being planned: begun in an earlier tick and not yet made.
    #[must_use]
    pub fn is_planning(&self) -> bool {
        self.limbs.iter().any(|l| matches!(l.phase, Phase::Planning { .. }))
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
            l.planner.cancel();
        }
    }

    /// One tick: triggers, plans, and overrides the reflexing limbs' targets. Events (reflex
    /// starts) are passed to `emit`.
    pub fn update(&mut self, mut input: ReflexInput<'_>, dt: f64, mut emit: impl FnMut(ReflexStart)) {
        let now = input.now_s;
        let mut budget = self.budget.per_tick();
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
                        self.trigger(li, c, &mut input, now, &mut budget, &mut emit);
                    }
                    self.limbs[li].previous = closest(input.proximity.contacts(), self.limbs[li].limb);
                }
                Phase::Latent { start_s, .. } => {
                    if now >= start_s {
                        self.start_withdrawal(li, &mut input, now, &mut budget);
                    }
                }
                Phase::Planning { began_s } => self.plan(li, &mut input, now, began_s, &mut budget),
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
        self.spent = self.budget.per_tick() - budget;
    }

    /// Starts a reflex of limb `li` from contact `c`: records it, and after the latency (at once
    /// for none) plans the withdrawal from the commanded pose.
    fn trigger(
        &mut self,
        li: usize,
        c: Contact,
        input: &mut ReflexInput<'_>,
        now: f64,
        budget: &mut u32,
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
                plan_ms: f64::NAN,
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
        // A zero latency withdraws in this very tick (if its plan fits the tick).
        if latency_s <= 0.0 {
            self.start_withdrawal(li, input, now, budget);
        }
    }

    /// Begins planning the withdrawal of limb `li` from its trigger contact, from the commanded
    /// pose, and goes on with it in this tick. With no budget left to begin, the limb stays
    /// latent a tick longer, following the layers below.
    fn start_withdrawal(&mut self, li: usize, input: &mut ReflexInput<'_>, now: f64, budget: &mut u32) {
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
        let plan = PlanInput { config: input.config, volumes: &self.volumes, settings: &self.settings };
        let begun = self.limbs[li].begin_plan(&plan, contact, input, budget);
        if begun {
            self.limbs[li].phase = Phase::Planning { began_s: now };
            self.plan(li, input, now, now, budget);
        }
    }

    /// Goes on with limb `li`'s plan; once it is made, the withdrawal starts.
    fn plan(&mut self, li: usize, input: &mut ReflexInput<'_>, now: f64, began_s: f64, budget: &mut u32) {
        let plan = PlanInput { config: input.config, volumes: &self.volumes, settings: &self.settings };
        let l = &mut self.limbs[li];
        let fresh = self.budget.per_tick();
        let Some(planned) = l.continue_plan(&plan, input.proximity, budget, fresh) else { return };
        l.phase = Phase::Withdrawing { start_s: now };
        if let Some(r) = l.record {
            let rec = &mut self.records[r];
            rec.escape = planned.escape;
            rec.shortened = planned.shortened;
            rec.effector = planned.effector;
            rec.plan_ms = (now - began_s) * 1000.0;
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
        if !matches!(l.phase, Phase::Latent { .. } | Phase::Planning { .. } | Phase::Withdrawing { .. }) {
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

    /// Writes this limb's reflex targets.
    fn apply(&self, li: usize, now: f64, targets: &mut [f64]) {
        let l = &self.limbs[li];
        let mut a = [0.0; MAX_LIMB_SERVOS];
        match l.phase {
            Phase::Planning { .. } => a = *l.plan.first(),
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
