//! The tick: a pure step from measured servo ticks to safe goal ticks.
//!
//! `measured ticks → joint angles → pose → behaviours → target angles → guard → goals`. No I/O,
//! no clock, no heap allocation once built: the same code runs at 1 kHz on hardware, in
//! lock-step with the simulator, and faster than real time.

use std::sync::Arc;

use glam::DVec3;

use crate::behavior::MainMotion;
use crate::behavior::idle::{IdleInput, IdleKind, IdleLayer, IdleSettings, Side};
use crate::behavior::reflex::{ReflexInput, ReflexLayer, ReflexSettings};
use crate::behavior::weight_shift::translate;
use crate::proximity::{Hazard, HazardSet, ProximityError, ProximityModel, ProximitySettings};
use crate::puppet::Puppet;
use crate::puppet::mapping::{angles_from_ticks, pose_from_servo_angles};
use crate::record::sample::{Behaviors, Event, MAX_EVENTS, ShutdownReason};
use crate::servo::Reading;
use crate::settings::{AlertPolicy, EstopMode, ReadFailurePolicy, RunSettings, Safety};
use crate::skeleton::{Frames, Limb, LimbSet, Pose};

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

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// No good reading yet: nothing is commanded.
    WaitingForFirstRead,
    /// Ramping from the measured pose toward the behaviour targets at reduced speed.
    Startup,
    Running,
    /// Reads keep failing: holding (or limp) until they recover.
    FaultHold,
    EStop,
    /// Ramping to rest; torque off at `deadline_s`.
    Shutdown {
        deadline_s: f64,
    },
    Finished,
}

/// Events a layer raises during one tick, before they join the controller's.
#[derive(Default)]
struct Pending {
    events: [Option<Event>; 4],
    len: usize,
}

impl Pending {
    fn push(&mut self, e: Event) {
        if self.len < self.events.len() {
            self.events[self.len] = Some(e);
            self.len += 1;
        }
    }
}

/// Consecutive good reads after a fault hold before the puppet ramps on again.
const RECOVER_READS: u32 = 10;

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

/// Which limbs idle behaviours may take from the main motion: every one at rest, none in the
/// walk, those of no keyframed joint in a clip. Over a mocap clip the arms (scratching overrides
/// the clip's arm and blends back into it) but not the legs (a weight shift needs the feet
/// planted, and the clip moves them).
fn free_limbs(motion: &MainMotion, config: &Puppet) -> LimbSet {
    LimbSet::from_fn(|limb| match motion {
        MainMotion::Rest => true,
        MainMotion::Mocap(_) => limb.is_arm(),
        MainMotion::Clip(clip) => {
            let (a, b, c) = limb.joints();
            [a, b, c]
                .iter()
                .all(|j| config.joint_servos[j.index()].as_slice().iter().all(|&i| !clip.drives(i)))
        }
        _ => false,
    })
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
        let reflex = ReflexLayer::new(&config, reflex);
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

    /// The puppet.
    #[must_use]
    pub fn config(&self) -> &Puppet {
        &self.config
    }

    /// One control step at scheduled time `now_s` (seconds since the run started).
    pub fn tick(&mut self, now_s: f64, measured: Measured<'_>) -> Output<'_> {
        let dt = self.last_t.map_or(self.period_s, |t| (now_s - t).clamp(0.0, 2.0 * self.period_s));
        self.last_t = Some(now_s);

        self.estimate(measured);
        if self.resync && measured.ok && self.have_measurement {
            self.resync = false;
            self.take_measured_pose();
        }
        if self.mode == Mode::WaitingForFirstRead && self.have_measurement {
            // Start from where the puppet is, clamped into its limits.
            for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
                *c = s.clamp_angle(*m);
            }
            self.set_mode(Mode::Startup);
            self.motion_t0 = now_s;
        }

        // Behaviours: the main motion (idle and reflex layers will modify the targets here). Its
        // clock waits at 0 while the start ramp brings the puppet to the motion's first pose.
        if self.mode == Mode::Startup {
            self.motion_t0 = now_s;
        }
        self.motion.sample(&self.config, now_s - self.motion_t0, &mut self.target);
        if self.have_measurement {
            self.proximity.update(&self.frames, now_s);
        }
        if self.mode == Mode::Running
            && let Some(idle) = self.idle.as_mut()
        {
            let reflexing = LimbSet::from_fn(|l| self.reflex.is_busy(l));
            idle.update(IdleInput {
                now_s,
                config: &self.config,
                targets: &mut self.target,
                commanded: &self.commanded,
                free: self.free,
                reflexing,
            });
        }
        if matches!(self.mode, Mode::Running | Mode::Startup) {
            let mut pending = Pending::default();
            // During the start ramp the guard allows only a fraction of each velocity limit, and
            // a withdrawal planned for more would be clipped off its path.
            let speed_scale = if self.mode == Mode::Startup { self.safety.start_speed } else { 1.0 };
            let input = ReflexInput {
                now_s,
                config: &self.config,
                proximity: &mut self.proximity,
                commanded: &self.commanded,
                targets: &mut self.target,
                speed_scale,
                root_translation: self.idle.as_ref().map_or(DVec3::ZERO, IdleLayer::root_translation),
            };
            self.reflex.update(input, dt, |e| pending.push(e));
            for e in pending.events.into_iter().flatten() {
                self.push(e);
            }
        }
        self.update_reflex_flag();
        self.update_idle_flags();
        self.guard(now_s, dt);
        self.write_goals();

        let mut behaviors = self.behaviors;
        behaviors.insert(self.motion.flag());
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

    /// Keeps the `reflex` behaviour flag and its start/stop events in step with the layer.
    fn update_reflex_flag(&mut self) {
        let active = self.reflex.is_active();
        if active != self.behaviors.contains(Behaviors::REFLEX) {
            if active {
                self.behaviors.insert(Behaviors::REFLEX);
                self.push(Event::BehaviorStart(Behaviors::REFLEX));
            } else {
                self.behaviors.remove(Behaviors::REFLEX);
                self.push(Event::BehaviorStop(Behaviors::REFLEX));
            }
        }
    }

    /// Keeps the `weight_shift` and `scratch` flags and their events in step with the idle layer.
    fn update_idle_flags(&mut self) {
        let now = self.idle.as_ref().map_or(Behaviors::default(), IdleLayer::flags);
        for flag in [Behaviors::WEIGHT_SHIFT, Behaviors::SCRATCH] {
            let (was, is) = (self.behaviors.contains(flag), now.contains(flag));
            if is && !was {
                self.behaviors.insert(flag);
                self.push(Event::BehaviorStart(flag));
            } else if was && !is {
                self.behaviors.remove(flag);
                self.push(Event::BehaviorStop(flag));
            }
        }
    }

    /// With the feet planted (idle behaviours on, legs free of the main motion), where the root
    /// is: the pelvis moves over the feet, not the feet under the pelvis. A foot under a reflex
    /// is not planted. A mocap clip that travels (not `in_place`) takes the root where the
    /// source root went; the servos never see it, proximity and the log do.
    fn place_root(&mut self) {
        let root = match self.idle.as_ref().and_then(IdleLayer::stance) {
            Some(stance) if self.free.contains_all(LimbSet::LEGS) => {
                let planted = [!self.reflex.is_busy(Limb::LLeg), !self.reflex.is_busy(Limb::RLeg)];
                stance.root_from(&self.frames, planted).unwrap_or(self.pose.root_translation)
            }
            _ => match &self.motion {
                MainMotion::Mocap(clip) if !clip.report().in_place && self.mode != Mode::Startup => {
                    // The motion clock of this tick (it starts once the start ramp is done).
                    let t = self.last_t.map_or(0.0, |now| (now - self.motion_t0).max(0.0));
                    clip.root_at(t).0
                }
                _ => DVec3::ZERO,
            },
        };
        self.pose.root_translation = root;
        translate(&mut self.frames, root);
    }

    fn estimate(&mut self, measured: Measured<'_>) {
        if measured.ok && measured.readings.len() == self.measured_ticks.len() {
            for (t, r) in self.measured_ticks.iter_mut().zip(measured.readings) {
                *t = r.ticks;
            }
            angles_from_ticks(&self.config, &self.measured_ticks, &mut self.measured);
            let root = self.pose.root_translation;
            pose_from_servo_angles(&self.config, &self.measured, &mut self.pose);
            self.pose.root_translation = DVec3::ZERO;
            self.config.body.fk(&self.pose, &mut self.frames);
            self.pose.root_translation = root;
            self.place_root();
            self.have_measurement = true;
            self.failed_reads = 0;
            if self.mode == Mode::FaultHold {
                self.good_reads_since_fault += 1;
                if self.good_reads_since_fault >= RECOVER_READS {
                    self.release_limp_all();
                    self.restart_from_measured();
                }
            }
        } else {
            self.failed_reads = self.failed_reads.saturating_add(1);
            self.total_failed_reads += 1;
            self.good_reads_since_fault = 0;
            let max = self.safety.max_failed_reads;
            // Each failed read is already a fault of its own kind (the runner's); what happens
            // here shows as the fault_hold or shutdown it starts.
            if self.failed_reads == max && self.is_active() {
                match self.safety.on_read_failure {
                    ReadFailurePolicy::Hold => self.set_mode(Mode::FaultHold),
                    ReadFailurePolicy::TorqueOff => {
                        self.limp.fill(true);
                        self.set_mode(Mode::FaultHold);
                    }
                    ReadFailurePolicy::Stop => {
                        self.begin_shutdown(self.last_t.unwrap_or(0.0), ShutdownReason::Fault)
                    }
                }
            }
        }
    }

    /// Limits, velocity limits, start ramp, e-stop and shutdown: from targets to commanded angles.
    fn guard(&mut self, now_s: f64, dt: f64) {
        let servos = &self.config.servos;
        match self.mode {
            Mode::WaitingForFirstRead | Mode::FaultHold | Mode::EStop | Mode::Finished => {}
            Mode::Startup | Mode::Running => {
                let fraction = if self.mode == Mode::Startup { self.safety.start_speed } else { 1.0 };
                let mut converged = true;
                for ((c, &t), s) in self.commanded.iter_mut().zip(&self.target).zip(servos) {
                    let goal = if t.is_finite() { s.clamp_angle(t) } else { *c };
                    let step = s.velocity_limit_rad_s * fraction * dt;
                    let delta = (goal - *c).clamp(-step, step);
                    if (goal - *c).abs() > step {
                        converged = false;
                    }
                    *c = s.clamp_angle(*c + delta);
                }
                if self.mode == Mode::Startup && converged {
                    self.set_mode(Mode::Running);
                }
            }
            Mode::Shutdown { deadline_s } => {
                let mut done = true;
                for (((c, &r), &v), s) in
                    self.commanded.iter_mut().zip(&self.rest).zip(&self.shutdown_speed).zip(servos)
                {
                    let step = v * dt;
                    let delta = (r - *c).clamp(-step, step);
                    *c = s.clamp_angle(*c + delta);
                    if (r - *c).abs() > 1e-12 {
                        done = false;
                    }
                }
                if done || now_s >= deadline_s {
                    self.finish();
                }
            }
        }
    }

    fn write_goals(&mut self) {
        let send = self.mode != Mode::WaitingForFirstRead && self.mode != Mode::Finished;
        for (i, (g, s)) in self.goals.iter_mut().zip(&self.config.servos).enumerate() {
            *g = if send && !self.limp[i] {
                let (low, high) = s.limit_ticks();
                Some(s.ticks_from_angle(self.commanded[i]).clamp(low, high) as i32)
            } else {
                None
            };
        }
    }

    fn is_active(&self) -> bool {
        matches!(self.mode, Mode::Startup | Mode::Running)
    }

    fn set_mode(&mut self, mode: Mode) {
        let flag = |m: Mode| match m {
            Mode::Startup => Behaviors::STARTUP,
            Mode::FaultHold => Behaviors::FAULT_HOLD,
            Mode::EStop => Behaviors::ESTOP,
            Mode::Shutdown { .. } | Mode::Finished => Behaviors::SHUTDOWN,
            Mode::WaitingForFirstRead | Mode::Running => Behaviors::default(),
        };
        let (old, new) = (flag(self.mode), flag(mode));
        if old != new {
            if old != Behaviors::default() {
                self.behaviors.remove(old);
                self.push(Event::BehaviorStop(old));
            }
            if new != Behaviors::default() {
                self.behaviors.insert(new);
                self.push(Event::BehaviorStart(new));
            }
        }
        if !matches!(mode, Mode::Running | Mode::Startup) {
            // Reflexes live only while running (or ramping on); an e-stop, fault hold or shutdown
            // drops them.
            self.reflex.cancel(&mut self.proximity);
            if let Some(idle) = self.idle.as_mut() {
                idle.cancel(self.last_t.unwrap_or(0.0));
            }
        }
        self.mode = mode;
    }

    fn push(&mut self, event: Event) {
        match self.events.iter_mut().find(|e| e.is_none()) {
            Some(slot) => *slot = Some(event),
            None => self.events_lost += 1,
        }
    }

    fn restart_from_measured(&mut self) {
        for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
            *c = s.clamp_angle(*m);
        }
        self.set_mode(Mode::Startup);
    }

    /// Torque back on everywhere but on servos limp for an Alert (those wait for `reset`).
    fn release_limp_all(&mut self) {
        for (l, &a) in self.limp.iter_mut().zip(&self.alert_limp) {
            *l = a;
        }
    }

    /// Commanded := measured (clamped into the limits): goals start where the puppet is. While
    /// running, ramps on from there (the main motion's clock waits), as after `reset`.
    fn take_measured_pose(&mut self) {
        for (c, (m, s)) in self.commanded.iter_mut().zip(self.measured.iter().zip(&self.config.servos)) {
            *c = s.clamp_angle(*m);
        }
        if self.mode == Mode::Running {
            self.set_mode(Mode::Startup);
        }
    }

    fn finish(&mut self) {
        self.limp.fill(true);
        self.set_mode(Mode::Finished);
        self.push(Event::TorqueOff);
    }

    // ---- requests from outside the tick (socket, signals, the runner's fault handling) ----

    // ---- hazards (from the control socket) ----

    /// Puts a hazard set built elsewhere in place (O(1)); hands the old one back.
    pub fn swap_hazards(&mut self, set: Box<HazardSet>) -> Box<HazardSet> {
        self.proximity.swap_hazards(set)
    }

    /// Adds a hazard at run time (rebuilds the hazard BVH: not for the loop, which swaps in
    /// sets the control socket built).
    pub fn add_hazard(&mut self, hazard: Hazard) -> Result<(), ProximityError> {
        self.proximity.add_hazard(hazard).map(|_| ())
    }

    /// Moves a hazard's reference point to `position` (metres, humanoid frame).
    pub fn move_hazard(&mut self, name: &str, position: glam::DVec3) -> Result<(), ProximityError> {
        self.proximity.move_hazard(name, position)
    }

    /// Removes a hazard; hands it back so the caller decides where it is dropped.
    pub fn remove_hazard(&mut self, name: &str) -> Result<Hazard, ProximityError> {
        self.proximity.remove_hazard(name)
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

    /// Latches the e-stop.
    pub fn estop(&mut self) {
        if matches!(self.mode, Mode::EStop | Mode::Shutdown { .. } | Mode::Finished) {
            return;
        }
        let torque_off = self.safety.estop == EstopMode::TorqueOff;
        if torque_off {
            self.limp.fill(true);
        }
        self.push(Event::EStop { torque_off });
        self.set_mode(Mode::EStop);
    }

    /// Clears a latched e-stop or a limp servo: ramps on from the measured pose. Returns false
    /// when there was nothing to reset or the run is shutting down.
    pub fn reset(&mut self) -> bool {
        if matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished | Mode::WaitingForFirstRead) {
            return false;
        }
        let had_limp = self.limp.iter().any(|&l| l);
        if self.mode != Mode::EStop && !had_limp {
            return false;
        }
        self.alert_limp.fill(false);
        self.release_limp_all();
        self.push(Event::Reset);
        self.restart_from_measured();
        true
    }

    /// Starts the ramp to rest; torque goes off when it ends or after the configured time.
    pub fn begin_shutdown(&mut self, now_s: f64, reason: ShutdownReason) {
        if matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished) {
            return;
        }
        self.shutdown_reason = Some(reason);
        self.push(Event::ShutdownStart { reason });
        if self.mode == Mode::WaitingForFirstRead || self.limp.iter().all(|&l| l) {
            self.finish();
            return;
        }
        let t = self.safety.shutdown_time_s;
        for (((v, &c), &r), s) in
            self.shutdown_speed.iter_mut().zip(&self.commanded).zip(&self.rest).zip(&self.config.servos)
        {
            // Cover the distance in ~80 % of the time allowed, never faster than the limit.
            let needed = if t > 0.0 { (r - c).abs() / (0.8 * t) } else { f64::INFINITY };
            *v = needed.max(0.05 * s.velocity_limit_rad_s).min(s.velocity_limit_rad_s);
        }
        self.set_mode(Mode::Shutdown { deadline_s: now_s + t });
    }

    /// Ends at once: torque off (a second signal).
    pub fn stop_now(&mut self, reason: ShutdownReason) {
        self.shutdown_reason = Some(reason);
        if self.mode != Mode::Finished {
            self.finish();
        }
    }

    /// A servo reported a latched hardware error (read after its Alert bit); applies the policy.
    /// Returns true when the servo was made limp. Under `reboot` nothing happens here: the runner
    /// reboots the servo, or calls [`Controller::limp_for_alert`] once the reboots are used up.
    pub fn on_hardware_error(&mut self, now_s: f64, index: usize, status: u8) -> bool {
        let id = self.config.servos[index].id;
        let limp = match self.safety.on_alert {
            AlertPolicy::ServoLimp => {
                self.limp_for_alert(index);
                true
            }
            AlertPolicy::AllLimp => {
                self.limp.fill(true);
                self.alert_limp.fill(true);
                true
            }
            AlertPolicy::Stop => {
                self.begin_shutdown(now_s, ShutdownReason::Fault);
                false
            }
            AlertPolicy::Reboot { .. } => false,
        };
        self.push(Event::HardwareError { id, status, limp });
        limp
    }

    /// Servo `index` goes limp for an Alert and stays limp until `reset`.
    pub fn limp_for_alert(&mut self, index: usize) {
        self.limp[index] = true;
        self.alert_limp[index] = true;
    }

    /// The next tick with a good reading starts from the measured pose (after a bus recovery:
    /// a cleared Bus Watchdog, a rebooted servo, a reconnected port), ramping on when running.
    pub fn resync_to_measured(&mut self) {
        self.resync = true;
    }

    /// Replaces the main motion; it starts from its beginning at `now_s`, reached through the
    /// velocity guard.
    pub fn set_motion(&mut self, motion: MainMotion, now_s: f64) -> MainMotion {
        self.motion_t0 = now_s;
        self.free = free_limbs(&motion, &self.config);
        std::mem::replace(&mut self.motion, motion)
    }

    /// Starts an idle behaviour on demand (the control socket's `trigger`).
    pub fn trigger_idle(&mut self, kind: IdleKind, side: Option<Side>) -> Result<(), &'static str> {
        let Some(idle) = self.idle.as_mut() else {
            return Err("this scenario has no [personality]: no idle behaviours");
        };
        if self.mode != Mode::Running {
            return Err("idle behaviours run only while the puppet runs its main motion");
        }
        let needs = match kind {
            IdleKind::WeightShift => self.free.contains_all(LimbSet::LEGS),
            IdleKind::Scratch => match side {
                Some(Side::Left) => self.free.contains(Limb::LArm),
                Some(Side::Right) => self.free.contains(Limb::RArm),
                None => self.free.intersects(LimbSet::ARMS),
            },
        };
        if !needs {
            return Err("the main motion drives the limbs it needs");
        }
        idle.trigger(kind, side)
    }

    /// Plans idle behaviours on a worker thread, so no tick waits for a plan (for the real clock;
    /// with the simulated clock planning stays in the tick, deterministic). Spawns the thread:
    /// call it before the loop thread takes a real-time priority, which threads inherit.
    pub fn plan_in_background(&mut self) -> std::io::Result<()> {
        match self.idle.as_mut() {
            Some(idle) => idle.plan_in_background(self.config.clone()),
            None => Ok(()),
        }
    }

    /// The idle layer (its records, for the summary).
    #[must_use]
    pub fn idle(&self) -> Option<&IdleLayer> {
        self.idle.as_ref()
    }

    /// Adds an event from outside the tick (bus faults seen by the runner) to the next output.
    pub fn note(&mut self, event: Event) {
        self.push(event);
    }

    // ---- state for status and tests ----

    /// Which servos must have torque off.
    #[must_use]
    pub fn limp(&self) -> &[bool] {
        &self.limp
    }

    #[must_use]
    pub fn is_estopped(&self) -> bool {
        self.mode == Mode::EStop
    }

    #[must_use]
    pub fn is_shutting_down(&self) -> bool {
        matches!(self.mode, Mode::Shutdown { .. } | Mode::Finished)
    }

    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.mode == Mode::Finished
    }

    #[must_use]
    pub fn shutdown_reason(&self) -> Option<ShutdownReason> {
        self.shutdown_reason
    }

    #[must_use]
    pub fn consecutive_failed_reads(&self) -> u32 {
        self.failed_reads
    }

    #[must_use]
    pub fn total_failed_reads(&self) -> u64 {
        self.total_failed_reads
    }

    /// Forward kinematics of the last good measurement.
    #[must_use]
    pub fn measured_frames(&self) -> &Frames {
        &self.frames
    }

    /// Active behaviour flags (without the main motion's).
    #[must_use]
    pub fn behaviors(&self) -> Behaviors {
        let mut b = self.behaviors;
        b.insert(self.motion.flag());
        b
    }
}

#[cfg(test)]
mod tests;
