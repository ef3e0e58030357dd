//! The tick: a pure step from measured servo ticks to safe goal ticks. No I/O, no clock, no
//! heap allocation once built: the same code runs at 1 kHz on hardware, in lock-step with the
//! simulator, and faster than real time.
//!
//! One reading takes these stages, in this order, each in its own file:
//!
//! 1. [`estimate`](Controller::tick): Present Positions → joint angles → pose → joint frames
//!    (`estimate.rs`);
//! 2. proximity: the measured body against the hazards ([`ProximityModel::update`]);
//! 3. behaviours: the main motion's targets, the idle layer's on the limbs it leaves free, the
//!    reflex layer's last, overriding the limbs it withdraws (`behaviors.rs`);
//! 4. guard: limits, velocity limits and ramps → commanded angles → goal ticks (`guard.rs`).
//!
//! The modes a run passes through (start ramp, running, fault hold, e-stop, shutdown) and the
//! requests that change them are the supervisor's (`supervisor.rs`); what a tick reports
//! ([`Behaviors`], [`Event`], [`FaultKind`], [`ShutdownReason`]) is its vocabulary
//! (`vocabulary.rs`), which the recorder writes. Reading and writing the bus and recording are
//! the runtime's, around the tick.

mod behaviors;
mod estimate;
mod guard;
mod supervisor;
mod vocabulary;

pub use vocabulary::{Behaviors, Event, FaultKind, MAX_EVENTS, ShutdownReason};

use std::sync::Arc;

use crate::behavior::MainMotion;
use crate::behavior::idle::{IdleLayer, IdleSettings};
use crate::behavior::reflex::{PlanBudget, ReflexLayer, ReflexSettings};
use crate::proximity::{HazardSet, ProximityModel, ProximitySettings};
use crate::puppet::Puppet;
use crate::servo::Reading;
use crate::settings::{RunSettings, Safety};
use crate::skeleton::{Frames, LimbSet, Pose};
use behaviors::{free_limbs, motion_flag};
use supervisor::Mode;

/// This cycle's measurement.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// Present Position per servo, config order. Ignored when `ok` is false.
    pub readings: &'a [Reading],
    /// Whether the read succeeded. A failed read never becomes a goal.
    pub ok: bool,
}

/// The tick's result.
#[derive(Debug)]
pub struct Output<'a> {
    /// Goal per servo (config order); `None` = send nothing to it this cycle.
    pub goals: &'a [Option<i32>],
    /// Commanded joint angle per servo, radians.
    pub commanded: &'a [f64],
    /// Servos that must have torque off (the runner switches them as this changes).
    pub limp: &'a [bool],
    /// Behaviour layers active in this cycle, the main motion's included.
    pub behaviors: Behaviors,
    /// Events of this cycle.
    pub events: &'a [Option<Event>],
    /// The run is over: shutdown finished, torque is to go off.
    pub finished: bool,
    /// Smallest signed distance from the (measured) body to a hazard, metres; infinite when
    /// there are no hazards in sensing range.
    pub min_hazard_distance_m: f64,
    /// The humanoid root's translation in the world, metres: the measured pose's (over the
    /// planted feet while idle behaviours stand, where a travelling mocap clip takes it; zero
    /// otherwise).
    pub root_m: [f64; 3],
}

/// The controller: configuration, behaviours and safety state, all preallocated.
pub struct Controller {
    config: Arc<Puppet>,
    motion: MainMotion,
    motion_t0: f64,
    mode: Mode,
    last_t: Option<f64>,
    period_s: f64,
    safety: Safety,
    // Per servo, config order.
    measured_ticks: Vec<i32>,
    measured: Vec<f64>,
    target: Vec<f64>,
    commanded: Vec<f64>,
    goals: Vec<Option<i32>>,
    limp: Vec<bool>,
    /// Servos made limp for an Alert: they stay limp through fault recoveries, until `reset`.
    alert_limp: Vec<bool>,
    /// Set from outside the tick (a bus recovery): the next tick with a good reading takes the
    /// measured pose as commanded, and ramps on from there when running.
    resync: bool,
    shutdown_speed: Vec<f64>,
    rest: Vec<f64>,
    pose: Pose,
    frames: Frames,
    have_measurement: bool,
    failed_reads: u32,
    good_reads_since_fault: u32,
    total_failed_reads: u64,
    /// Events since the last tick's output (pushed by the tick or by requests between ticks).
    events: [Option<Event>; MAX_EVENTS],
    /// The last tick's events, as handed out.
    emitted: [Option<Event>; MAX_EVENTS],
    events_lost: u32,
    behaviors: Behaviors,
    shutdown_reason: Option<ShutdownReason>,
    /// The body against the hazards, posed from the measurement.
    proximity: ProximityModel,
    reflex: ReflexLayer,
    /// Weight shifts and scratching (with a personality).
    idle: Option<IdleLayer>,
    /// Limbs the main motion leaves free.
    free: LimbSet,
}

impl Controller {
    /// A controller with no hazards and default reflex settings.
    #[must_use]
    pub fn new(config: Arc<Puppet>, settings: &RunSettings, motion: MainMotion) -> Controller {
        let proximity = ProximityModel::new(&config, Vec::new(), ProximitySettings::default())
            .expect("an empty proximity model always builds");
        let reflex = ReflexSettings::defaults(config.body.scale());
        Controller::with_layers(config, settings, motion, proximity, reflex, None)
    }

    /// A controller with hazards, reflex settings and (with a personality) idle behaviours.
    #[must_use]
    pub fn with_layers(
        config: Arc<Puppet>,
        settings: &RunSettings,
        motion: MainMotion,
        proximity: ProximityModel,
        reflex: ReflexSettings,
        idle: Option<IdleSettings>,
    ) -> Controller {
        // The reflexes plan within a share of the period, in steps if need be.
        let reflex =
            ReflexLayer::new(&config, reflex).with_budget(PlanBudget::for_period(settings.period_s()));
        let idle = idle.map(|s| IdleLayer::new(&config, s, proximity.volumes().clone()));
        let free = free_limbs(&motion, &config);
        let n = config.servos.len();
        let rest = config.servos.iter().map(|s| s.clamp_angle(0.0)).collect();
        let period_s = settings.period_s();
        Controller {
            safety: settings.safety,
            motion,
            motion_t0: 0.0,
            mode: Mode::WaitingForFirstRead,
            last_t: None,
            period_s,
            measured_ticks: vec![0; n],
            measured: vec![0.0; n],
            target: vec![0.0; n],
            commanded: vec![0.0; n],
            goals: vec![None; n],
            limp: vec![false; n],
            alert_limp: vec![false; n],
            resync: false,
            shutdown_speed: vec![0.0; n],
            rest,
            pose: Pose::rest(),
            frames: Frames::default(),
            have_measurement: false,
            failed_reads: 0,
            good_reads_since_fault: 0,
            total_failed_reads: 0,
            events: [None; MAX_EVENTS],
            emitted: [None; MAX_EVENTS],
            events_lost: 0,
            behaviors: Behaviors::default(),
            shutdown_reason: None,
            proximity,
            reflex,
            idle,
            free,
            config,
        }
    }

    /// One control step at scheduled time `now_s` (seconds since the run started).
    pub fn tick(&mut self, now_s: f64, measured: Measured<'_>) -> Output<'_> {
        let dt = self.last_t.map_or(self.period_s, |t| (now_s - t).clamp(0.0, 2.0 * self.period_s));
        self.last_t = Some(now_s);

        // Estimate (a failed read keeps the last estimate), and what the reading means for
        // the mode.
        let good = measured.ok && measured.readings.len() == self.measured_ticks.len();
        if good {
            self.estimate(measured.readings);
        }
        self.count_read(good);
        self.start_or_resync(now_s, measured.ok);
        // Proximity of the measured body.
        if self.have_measurement {
            self.proximity.update(&self.frames, now_s);
        }
        self.behave(now_s, dt);
        self.guard(now_s, dt);
        self.write_goals();

        let mut behaviors = self.behaviors;
        behaviors.insert(motion_flag(&self.motion));
        self.emitted = std::mem::replace(&mut self.events, [None; MAX_EVENTS]);
        Output {
            goals: &self.goals,
            commanded: &self.commanded,
            limp: &self.limp,
            behaviors,
            events: &self.emitted,
            finished: self.mode == Mode::Finished,
            min_hazard_distance_m: self.proximity.min_distance_m().unwrap_or(f64::INFINITY),
            root_m: self.pose.root_translation.to_array(),
        }
    }

    fn push(&mut self, event: Event) {
        match self.events.iter_mut().find(|e| e.is_none()) {
            Some(slot) => *slot = Some(event),
            None => self.events_lost += 1,
        }
    }

    // ---- hazards (from the control socket) ----

    /// Puts a hazard set built elsewhere in place (O(1)); hands the old one back.
    pub fn swap_hazards(&mut self, set: Box<HazardSet>) -> Box<HazardSet> {
        self.proximity.swap_hazards(set)
    }

    /// The proximity model (contacts and hazards of the last tick).
    #[must_use]
    pub fn proximity(&self) -> &ProximityModel {
        &self.proximity
    }

    /// The reflex layer (its records, for the summary).
    #[must_use]
    pub fn reflexes(&self) -> &ReflexLayer {
        &self.reflex
    }

    /// The idle layer (its records, for the summary).
    #[must_use]
    pub fn idle(&self) -> Option<&IdleLayer> {
        self.idle.as_ref()
    }

    // ---- state for status and tests ----

    /// Which servos must have torque off.
    #[must_use]
    pub(crate) fn limp(&self) -> &[bool] {
        &self.limp
    }

    #[must_use]
    pub(crate) fn is_estopped(&self) -> bool {
        self.mode == Mode::EStop
    }

    #[must_use]
    pub(crate) fn is_shutting_down(&self) -> bool {
        matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished)
    }

    #[must_use]
    pub(crate) fn is_finished(&self) -> bool {
        self.mode == Mode::Finished
    }

    #[must_use]
    pub(crate) fn shutdown_reason(&self) -> Option<ShutdownReason> {
        self.shutdown_reason
    }

    #[must_use]
    pub(crate) fn consecutive_failed_reads(&self) -> u32 {
        self.failed_reads
    }

    /// Active behaviour flags (without the main motion's).
    #[must_use]
    pub fn behaviors(&self) -> Behaviors {
        let mut b = self.behaviors;
        b.insert(motion_flag(&self.motion));
        b
    }
}

#[cfg(test)]
mod tests;
