//! The fixed-rate loop around the tick: absolute deadlines, overrun skipping, one read and one
//! write per cycle, fault handling and recovery, commands and signals, and a sample to the
//! recorder.
//!
//! Every bus transaction goes through a [`Link`], so each failure is a fault event with its
//! tick. Beyond the tick itself the loop watches the servos (see [`super::health`]): a gap near
//! the Bus Watchdog, a servo that stops following its goals, or a poll that finds torque off
//! leads to a check and, where needed, a recovery (`run/recovery.rs`); a bus that stays silent past
//! the read-failure limit is an outage, reconnected (the port reopened when it vanished) until
//! `reconnect_timeout_s`, then the run ends with `bus_lost`.

mod recovery;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::clock::Clock;
use super::command::{Envelope, Outcome, Request, Status};
use super::hazards::HazardWorld;
use super::health::{Tracking, gap_needs_check};
use super::link::Link;
use super::wire::{self, TooSlow};
use crate::behavior::MainMotion;
use crate::behavior::idle::{IdleKind, IdleRecord, IdleSettings, Side};
use crate::config::scenario::Scenario;
use crate::proximity::{Contact, HazardId, HazardSet, ProximityError, ProximitySettings};
use crate::puppet::MAX_SERVOS;
use crate::puppet::Puppet;
use crate::puppet::rad_s_to_velocity_units;
use crate::record::live::LiveServer;
use crate::record::sample::{ContactSample, MAX_CONTACTS, Record, RunEnd, RunInfo, Sample};
use crate::record::scene::Scene;
use crate::record::{self, RecordError, RunSummary, error_chain};
use crate::servo::bus::{Bus, BusError, Reading, Registers, retry};
use crate::servo::reg;
use crate::servo::startup::{Prepared, StartupError, StartupOptions, prepare, rearm_watchdog};
use crate::settings::RunSettings;
use crate::tick::{Controller, Measured};
use crate::tick::{Event, ShutdownReason};

/// Attempts for setup and torque transactions outside the per-cycle read and write.
const SETUP_ATTEMPTS: u32 = 4;
/// Requests from the control socket applied per cycle at most …
const MAX_COMMANDS_PER_CYCLE: usize = 8;
/// … and for at most this fraction of the period (the rest wait for the next cycle).
const COMMAND_BUDGET: f64 = 0.1;
/// The periodic check of Torque Enable, when the bus has time for it.
const POLL_INTERVAL: Duration = Duration::from_secs(1);
/// Time allowed at the end to confirm torque off on every servo.
const TORQUE_OFF_BUDGET: Duration = Duration::from_secs(1);

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Seconds of main motion before the shutdown ramp.
    pub duration_s: f64,
    /// The run directory.
    pub log_dir: PathBuf,
    /// Recorder channel capacity, in samples.
    pub recorder_capacity: usize,
    /// `sim`, `sim-pty` or `hardware`, for the records.
    pub backend: String,
    /// Extra margin for a reply beyond its wire time (scheduling).
    pub read_margin: Duration,
    /// The longest the USB adapter holds a reply back (an FTDI latency timer, a CDC board's
    /// next frame): a read waits this long on top of the wire, whatever the period.
    pub adapter_delay: Duration,
    /// SCHED_FIFO, CPU pinning and mlockall for the loop thread, applied after the helper
    /// threads exist so they do not inherit them.
    pub realtime: super::rt::RtOptions,
    /// Run even when a cycle cannot fit its period on the wire.
    pub force: bool,
    /// A Foxglove WebSocket server the recorder also serves every channel on (`--foxglove`).
    pub live: Option<Arc<LiveServer>>,
    /// Where the recorder also hands the run (the network).
    pub outlets: Vec<Arc<dyn crate::record::Outlet>>,
}

impl RunOptions {
    /// Options for `duration_s` seconds of motion recorded in `log_dir` on `backend`; the rest
    /// are the defaults (4096 samples of recorder capacity, 0.5 ms read margin, no real-time
    /// setup, no `force`).
    #[must_use]
    pub fn new(duration_s: f64, log_dir: PathBuf, backend: &str) -> RunOptions {
        RunOptions {
            duration_s,
            log_dir,
            recorder_capacity: 4096,
            backend: backend.to_owned(),
            read_margin: Duration::from_micros(500),
            adapter_delay: Duration::ZERO,
            realtime: super::rt::RtOptions::default(),
            force: false,
            live: None,
            outlets: Vec::new(),
        }
    }
}

/// Why a run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Preparing the servos failed.
    #[error("start-up")]
    Startup(#[from] StartupError),
    /// A bus transaction outside the cycle's read and write failed.
    #[error("bus")]
    Bus(#[from] BusError),
    /// The recorder failed.
    #[error("recorder")]
    Record(#[from] RecordError),
    /// The scenario's hazards or the body's volumes could not be built.
    #[error("hazards")]
    Proximity(#[from] ProximityError),
    /// The rate cannot fit on the bus with the firmware found (and `force` was not set).
    #[error(transparent)]
    TooSlow(#[from] TooSlow),
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The run directory.
    pub dir: PathBuf,
    /// What the recorder wrote to `summary.json`.
    pub summary: RunSummary,
    /// Why the run ended.
    pub reason: ShutdownReason,
    /// Torque confirmed off on every servo.
    pub torque_off: bool,
    /// Servos whose torque could not be confirmed off.
    pub torque_unconfirmed: Vec<u8>,
    /// Cycles executed.
    pub ticks: u64,
    /// Cycles skipped by overruns.
    pub overruns: u64,
    /// Samples the loop could not hand to the recorder (channel full).
    pub dropped_samples: u64,
    /// What start-up found and did.
    pub prepared: Prepared,
}

impl RunReport {
    /// Whether the run did what was asked and left every servo limp (exit status 0).
    #[must_use]
    pub fn succeeded(&self) -> bool {
        self.reason.is_success() && self.torque_off
    }
}

/// Outside inputs of a run.
pub struct Inputs {
    /// Signals received (SIGINT/SIGTERM): 1 starts the shutdown ramp, 2 turns torque off at once.
    pub signals: Arc<AtomicUsize>,
    /// E-stop signals received (SIGUSR1): each latches the e-stop.
    pub estop_signals: Arc<AtomicUsize>,
    /// Requests from the control socket.
    pub commands: Option<Receiver<Envelope>>,
    /// Set to the tick count every cycle while the loop controls the puppet (or is reconnecting
    /// within its timeout), for a watchdog outside the loop.
    pub heartbeat: Option<Arc<AtomicU64>>,
    /// Called once the servos are up and the loop is about to start (systemd's READY=1).
    pub on_ready: Option<Box<dyn FnOnce() + Send>>,
    /// For the in-process simulator: its injection log's counts, for `summary.json`'s
    /// `injected` (what was done to the run, to hold its fault counts against).
    pub injected: Option<Box<dyn FnOnce() -> std::collections::BTreeMap<String, u64> + Send>>,
    /// The hazards the control socket changes: each new set is swapped in, ready built.
    pub hazards: Option<Arc<HazardWorld>>,
}

impl Default for Inputs {
    fn default() -> Self {
        Inputs {
            signals: Arc::new(AtomicUsize::new(0)),
            estop_signals: Arc::new(AtomicUsize::new(0)),
            commands: None,
            heartbeat: None,
            on_ready: None,
            injected: None,
            hazards: None,
        }
    }
}

/// Brings the bus up for the loop: [`prepare`], the read timeout for this rate, Profile
/// Velocity at each servo's limit, the Bus Watchdog; refuses a rate the wire cannot carry.
fn start(
    bus: &mut dyn Bus,
    config: &Puppet,
    settings: &RunSettings,
    options: &RunOptions,
) -> Result<Prepared, RunError> {
    let prepared = prepare(bus, &config.servos, &settings.buses, StartupOptions::default())?;
    for w in &prepared.outside_limits {
        tracing::warn!("servo {} is at tick {}, outside its limits: walking it slowly to {}", w.0, w.1, w.2);
    }
    match wire::check_rate(settings, prepared.fast_sync_read) {
        Ok(_) => {}
        Err(e) if options.force => tracing::warn!("{e}"),
        Err(e) => return Err(e.into()),
    }
    bus.set_read_timeout(wire::read_timeout(
        settings,
        prepared.fast_sync_read,
        options.read_margin,
        options.adapter_delay,
    ))?;
    // The guard limits speed; Profile Velocity at each servo's limit is a second fence.
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
    let profile: Vec<u32> =
        config.servos.iter().map(|s| rad_s_to_velocity_units(s.velocity_limit_rad_s)).collect();
    retry(SETUP_ATTEMPTS, || bus.sync_write(&ids, reg::PROFILE_VELOCITY, &profile))?;
    for &id in &ids {
        rearm_watchdog(bus, id, settings.safety.watchdog_ms)?;
    }
    Ok(prepared)
}

/// The contacts within their hazard's margin, closest first, as many as a sample holds.
fn fill_contacts(slots: &mut [Option<ContactSample>; MAX_CONTACTS], contacts: &[Contact]) {
    *slots = [None; MAX_CONTACTS];
    for c in contacts.iter().filter(|c| c.within_margin) {
        let new = ContactSample {
            segment: c.segment,
            hazard: c.hazard.0,
            distance_m: c.distance_m,
            hazard_point: c.hazard_point.to_array(),
            normal: c.normal.to_array(),
        };
        // Insertion into a short sorted array: no allocation, the farthest falls off the end.
        let at = slots.iter().position(|s| s.is_none_or(|s| new.distance_m < s.distance_m));
        if let Some(at) = at {
            slots[at..].rotate_right(1);
            slots[at] = Some(new);
        }
    }
}

/// The static facts of a run, for the recorder; `scene` is the puppet among the run's hazards.
fn run_info(
    scenario: &Scenario,
    options: &RunOptions,
    simulated_clock: bool,
    scene: Option<Scene>,
) -> RunInfo {
    let config = &scenario.puppet;
    RunInfo {
        puppet: config.name.clone(),
        scenario: scenario.name.clone(),
        rate_hz: scenario.settings.rate_hz,
        seed: scenario.seed,
        backend: options.backend.clone(),
        simulated_clock,
        servo_ids: config.servos.iter().map(|s| s.id).collect(),
        axis_names: config.axis_names(),
        joints: config.servos.iter().map(|s| s.joint.name().to_owned()).collect(),
        scene,
    }
}

/// For a run that could not even open its bus: the run directory gets a summary saying so
/// (`startup_failed` and `error`), like a run whose start-up failed later.
pub fn record_startup_failure(
    scenario: &Scenario,
    options: &RunOptions,
    simulated_clock: bool,
    error: &dyn std::error::Error,
) -> Result<(), RecordError> {
    let (tx, recorder) = record::spawn(&options.log_dir, options.recorder_capacity)?;
    // The hazards as far as they can be built (a start-up failure may be a hazard's).
    let hazards = scenario.build_hazards().unwrap_or_default();
    let ids = (0u32..).map(HazardId);
    let scene = Scene::new(&scenario.puppet, ids.zip(hazards.iter()));
    let _ = tx.send(Record::Start(Box::new(run_info(scenario, options, simulated_clock, Some(scene)))));
    let end = RunEnd {
        reason: ShutdownReason::StartupFailed,
        torque_off: false,
        torque_unconfirmed: scenario.puppet.servos.iter().map(|s| s.id).collect(),
        error: Some(error_chain(error)),
        dropped_samples: 0,
        overruns: 0,
        events: Vec::new(),
        layers: record::LayerReports::default(),
    };
    let _ = tx.send(Record::End(Box::new(end)));
    drop(tx);
    recorder.finish().map(|_| ())
}

/// The controller a run of `scenario` uses: its puppet, settings and main motion, its hazards,
/// reflex settings and (with a personality) idle behaviours.
pub fn controller_for(scenario: &Scenario) -> Result<Controller, ProximityError> {
    let config = Arc::new(scenario.puppet.clone());
    let reflex = scenario.reflex_settings();
    let mut sensing = ProximitySettings::default();
    if reflex.predictive {
        // The predictive trigger needs to see hazards coming from farther off.
        sensing.near_band_m = sensing.near_band_m.max(0.15 * config.body.scale());
    }
    let proximity = scenario.proximity_model(sensing)?;
    Ok(Controller::with_layers(
        config.clone(),
        &scenario.settings,
        MainMotion::new(&scenario.motion, &config),
        proximity,
        reflex,
        scenario.personality.as_ref().map(|p| IdleSettings::from_personality(p, scenario.seed)),
    ))
}

/// Runs a scenario on a bus until its duration ends (or a signal, a command, the fault policy or
/// a lost bus ends it), then ramps to rest and turns torque off.
pub fn run(
    scenario: &Scenario,
    bus: &mut dyn Bus,
    clock: &mut dyn Clock,
    options: &RunOptions,
    mut inputs: Inputs,
) -> Result<RunReport, RunError> {
    let config = Arc::new(scenario.puppet.clone());
    let settings = scenario.settings.clone();
    let n = config.servos.len();
    assert!(n <= MAX_SERVOS, "the config limits servos to {MAX_SERVOS}");
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();

    let mut controller = controller_for(scenario)?;
    // The run directory before the bus: a start-up that fails leaves its reason there.
    let (tx, recorder) = record::spawn_serving(
        &options.log_dir,
        options.recorder_capacity,
        options.live.clone(),
        options.outlets.clone(),
    )?;
    let scene = Scene::new(&scenario.puppet, controller.proximity().hazards());
    let _ = tx.send(Record::Start(Box::new(run_info(scenario, options, clock.is_simulated(), Some(scene)))));
    let mut link = Link::new(bus);

    let prepared = match start(&mut link, &config, &settings, options) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("start-up failed: {}", error_chain(&e));
            let unconfirmed = confirm_torque_off(&mut link, &ids, clock);
            let end = RunEnd {
                reason: ShutdownReason::StartupFailed,
                torque_off: unconfirmed.is_empty(),
                torque_unconfirmed: unconfirmed,
                error: Some(error_chain(&e)),
                dropped_samples: 0,
                overruns: 0,
                events: link.take_events(),
                layers: record::LayerReports::default(),
            };
            let _ = tx.send(Record::End(Box::new(end)));
            drop(tx);
            recorder.finish()?;
            return Err(e);
        }
    };

    // On the real clock no tick may wait for a scratch plan: a worker thread makes them. Spawned
    // before the loop thread goes real-time (threads inherit the scheduling policy).
    if !clock.is_simulated()
        && let Err(e) = controller.plan_in_background()
    {
        tracing::warn!("no planning thread ({e}): idle behaviours are planned in the tick");
    }
    let rt_report = super::rt::apply(&options.realtime);
    for w in &rt_report.warnings {
        tracing::warn!("{w}");
    }
    // The buses' I/O threads (several buses) are waited for every cycle: they run as the loop.
    if let Some(priority) = options.realtime.priority
        && rt_report.applied.contains(&super::rt::RtStep::Priority(priority))
        && let Err(e) = link.set_io_priority(priority, super::rt::set_fifo_priority)
    {
        tracing::warn!("{e}; the bus I/O threads continue without");
    }
    if let Some(ready) = inputs.on_ready.take() {
        ready();
    }

    // Every bus must have time for the poll (the buses work at once), the adapter's hold on
    // both replies (the read's and the poll's) included.
    let poll_fits = settings.buses.iter().all(|b| {
        wire::CycleWire::of_bus(b, prepared.fast_sync_read).total_s()
            + wire::poll_s(b, prepared.fast_sync_read)
            + 2.0 * options.adapter_delay.as_secs_f64()
            <= 0.8 * settings.period_s()
    });
    let ticks_per_rad: Vec<f64> = config.servos.iter().map(|s| 1.0 / s.rad_per_tick()).collect();
    let safety = settings.safety;
    let mut lp = Loop {
        controller,
        config: config.clone(),
        settings,
        ids,
        readings: vec![Reading::default(); n],
        present: vec![0; n],
        goal_ids: Vec::with_capacity(n),
        goal_ticks: Vec::with_capacity(n),
        limp: vec![false; n],
        alerted: vec![false; n],
        reboots: vec![Vec::new(); n],
        delivered_goal: vec![None; n],
        tracking: Tracking::new(
            &ticks_per_rad,
            safety.tracking_error_rad,
            Duration::from_secs_f64(safety.tracking_time_s),
        ),
        due: vec![false; n],
        check: [vec![0; n], vec![0; n], vec![0; n]],
        check_pending: false,
        last_contact: None,
        failing_since: None,
        outage: None,
        poll_fits,
        retiring: None,
        next_poll: POLL_INTERVAL,
        tx,
        dropped: 0,
        overruns: 0,
        tick: 0,
        read_faults: 0,
        last_overrun_log: None,
        last_fault_log: None,
    };
    let result = lp.run(&mut link, clock, options, &inputs);
    // Whatever happened, the servos end limp.
    let unconfirmed = confirm_torque_off(&mut link, &lp.ids, clock);
    let torque_off = unconfirmed.is_empty();
    if !torque_off {
        tracing::error!(
            "torque could not be confirmed off on servo {}: they may still hold their pose",
            join_ids(&unconfirmed)
        );
    }
    let reason = lp.controller.shutdown_reason().unwrap_or(ShutdownReason::Completed);
    let end = RunEnd {
        reason,
        torque_off,
        torque_unconfirmed: unconfirmed.clone(),
        error: None,
        dropped_samples: lp.dropped,
        overruns: lp.overruns,
        events: link.take_events(),
        layers: record::LayerReports {
            // What the clip asked beyond the limits, as loaded (a motion set over the socket
            // later is not reported here).
            mocap: scenario.motion.mocap().map(|clip| clip.report().clone()),
            injected: inputs.injected.take().map(|injected| injected()),
            ..reflex_summary(&lp.controller)
        },
    };
    let _ = lp.tx.send(Record::End(Box::new(end)));
    drop(lp.tx);
    let summary = recorder.finish()?;
    result?;
    Ok(RunReport {
        dir: options.log_dir.clone(),
        summary,
        reason,
        torque_off,
        torque_unconfirmed: unconfirmed,
        ticks: lp.tick,
        overruns: lp.overruns,
        dropped_samples: lp.dropped,
        prepared,
    })
}

/// `1, 2, 5`.
fn join_ids(ids: &[u8]) -> String {
    ids.iter().map(u8::to_string).collect::<Vec<_>>().join(", ")
}

/// Torque off on every servo, confirmed: a broadcast, then each servo's own write answered by
/// its status, retried within [`TORQUE_OFF_BUDGET`]. Returns the servos not confirmed.
fn confirm_torque_off(link: &mut Link<'_>, ids: &[u8], clock: &dyn Clock) -> Vec<u8> {
    if link.is_gone() && link.reopen().is_err() {
        return ids.to_vec();
    }
    let _ = link.torque_off_all();
    let deadline = clock.now() + TORQUE_OFF_BUDGET;
    let mut left = ids.to_vec();
    for _ in 0..20 {
        left.retain(|&id| link.write(id, reg::TORQUE_ENABLE, 0).is_err());
        if left.is_empty() || link.is_gone() || clock.now() >= deadline {
            break;
        }
    }
    left
}

/// `summary.json`'s `reflexes` list, and with idle behaviours `idle` and `idle_spots_rejected`.
fn reflex_summary(controller: &Controller) -> record::LayerReports {
    let proximity = controller.proximity();
    let reflexes = controller
        .reflexes()
        .records()
        .iter()
        .map(|r| {
            let name = proximity
                .hazard(r.hazard)
                .map_or_else(|| format!("(removed hazard {})", r.hazard.0), |h| h.name.clone());
            r.entry(&name)
        })
        .collect();
    let idle = controller.idle();
    record::LayerReports {
        reflexes: Some(reflexes),
        idle: idle.map(|idle| idle.records().iter().map(IdleRecord::entry).collect()),
        idle_spots_rejected: idle.map(|idle| idle.spots_rejected()),
        ..record::LayerReports::default()
    }
}

/// The bus not answering, from the read-failure limit on.
#[derive(Debug, Clone, Copy)]
struct Outage {
    /// Clock time of the first failed read.
    since: Duration,
    /// When the port was last opened again (it had vanished), if it was.
    last_reopen: Option<Duration>,
    /// Whether the port was opened anew during this outage.
    reopened: bool,
    /// Clock time of the last failed recheck (the bus answered, a servo did not).
    last_recheck: Option<Duration>,
}

struct Loop {
    controller: Controller,
    config: Arc<Puppet>,
    settings: RunSettings,
    ids: Vec<u8>,
    readings: Vec<Reading>,
    /// This cycle's Present Position ticks, for the tracking monitor.
    present: Vec<i32>,
    goal_ids: Vec<u8>,
    goal_ticks: Vec<i32>,
    /// Torque state the bus was last told, per servo (true = off).
    limp: Vec<bool>,
    /// Servos whose Alert has been handled (until reset).
    alerted: Vec<bool>,
    /// Times (s) of each servo's reboots after an Alert (`on_alert = "reboot"`).
    reboots: Vec<Vec<f64>>,
    /// The goal each servo last received (`None`: none since its torque went off).
    delivered_goal: Vec<Option<i32>>,
    tracking: Tracking,
    /// Servos the tracking monitor flagged this cycle.
    due: Vec<bool>,
    /// Torque Enable, Hardware Error Status, Bus Watchdog of every servo, from a check.
    check: [Vec<u8>; 3],
    /// A check is wanted (the last one could not read the servos).
    check_pending: bool,
    /// Clock time of the last good read: the servos' last sure contact.
    last_contact: Option<Duration>,
    /// Clock time of the first failed read of the current run of failures.
    failing_since: Option<Duration>,
    outage: Option<Outage>,
    /// The bus has time for the periodic Torque Enable poll at this rate.
    poll_fits: bool,
    /// A hazard set swapped out that the hazard world could not take back yet.
    retiring: Option<Box<HazardSet>>,
    next_poll: Duration,
    tx: Sender<Record>,
    dropped: u64,
    overruns: u64,
    tick: u64,
    read_faults: u64,
    last_overrun_log: Option<Duration>,
    last_fault_log: Option<Duration>,
}

/// Logs at most once a second (the loop must not flood the log at 1 kHz).
fn rate_limited(last: &mut Option<Duration>, now: Duration) -> bool {
    if last.is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(1)) {
        *last = Some(now);
        true
    } else {
        false
    }
}

impl Loop {
    fn run(
        &mut self,
        link: &mut Link<'_>,
        clock: &mut dyn Clock,
        options: &RunOptions,
        inputs: &Inputs,
    ) -> Result<(), RunError> {
        let period = Duration::from_secs_f64(self.settings.period_s());
        let t0 = clock.now();
        let mut slot: u64 = 0;
        let mut sample = Sample::default();
        let mut signals_seen = 0;
        let mut estops_seen = 0;
        loop {
            let deadline = t0 + period.mul_f64(slot as f64);
            clock.sleep_until(deadline);
            let start = clock.now();
            let mut late = start.saturating_sub(deadline);
            let mut skipped = 0u32;
            if late >= period {
                // Missed whole cycles: skip them rather than run a burst to catch up.
                let missed = (late.as_nanos() / period.as_nanos()) as u64;
                slot += missed;
                skipped = missed as u32;
                late = start.saturating_sub(t0 + period.mul_f64(slot as f64));
                self.overruns += missed;
            }
            let t_s = period.as_secs_f64() * slot as f64;
            sample.events = [None; crate::tick::MAX_EVENTS];
            sample.events_lost = 0;
            if skipped > 0 {
                sample.push_event(Event::Overrun {
                    skipped,
                    late_us: late.as_secs_f64() * 1e6 + f64::from(skipped) * period.as_secs_f64() * 1e6,
                });
                if rate_limited(&mut self.last_overrun_log, start) {
                    tracing::warn!(
                        "tick {}: {skipped} cycle(s) skipped, {} overruns so far",
                        self.tick,
                        self.overruns
                    );
                }
            }

            // Read (not while the port is gone and could not be opened again).
            let r0 = clock.now();
            let read_ok =
                self.port_usable(link, r0) && link.read_positions(&self.ids, &mut self.readings).is_ok();
            let r1 = clock.now();
            if read_ok {
                self.after_good_read(link, r0, t_s);
            } else {
                self.after_failed_read(link, r0, r1);
            }
            // During an outage a reading is not trusted until the servos have been rechecked.
            let trusted = read_ok && self.outage.is_none();
            self.handle_commands(link, inputs, t_s, clock, period);
            if let Some(world) = &inputs.hazards {
                self.take_hazards(world);
            }
            let signals = inputs.signals.load(Ordering::SeqCst);
            if signals > signals_seen {
                signals_seen = signals;
                if signals >= 2 {
                    self.controller.stop_now(ShutdownReason::SecondSignal);
                } else {
                    self.controller.begin_shutdown(t_s, ShutdownReason::Signal);
                }
            }
            let estops = inputs.estop_signals.load(Ordering::SeqCst);
            if estops > estops_seen {
                estops_seen = estops;
                tracing::warn!("tick {}: SIGUSR1: e-stop latched", self.tick);
                self.controller.estop();
            }
            if t_s >= options.duration_s && !self.controller.is_shutting_down() {
                if self.outage.is_some() {
                    tracing::error!("the run's time is up while the bus is lost");
                    self.controller.stop_now(ShutdownReason::BusLost);
                } else {
                    self.controller.begin_shutdown(t_s, ShutdownReason::Completed);
                }
            }

            // Compute.
            let c0 = clock.now();
            let out = self.controller.tick(t_s, Measured { readings: &self.readings, ok: trusted });
            let finished = out.finished;
            let min_hazard_distance = out.min_hazard_distance_m;
            let root_m = out.root_m;
            self.goal_ids.clear();
            self.goal_ticks.clear();
            for (i, g) in out.goals.iter().enumerate() {
                if let Some(g) = g {
                    self.goal_ids.push(self.ids[i]);
                    self.goal_ticks.push(*g);
                }
            }
            sample.tick = self.tick;
            sample.t_s = t_s;
            sample.lateness_us = late.as_secs_f64() * 1e6;
            sample.n_servos = self.ids.len() as u16;
            sample.commanded_rad[..self.ids.len()].copy_from_slice(out.commanded);
            sample.goal[..self.ids.len()].copy_from_slice(out.goals);
            sample.behaviors = out.behaviors;
            for e in out.events.iter().flatten() {
                sample.push_event(*e);
            }
            let newly_limp: bool = out.limp.iter().zip(&self.limp).any(|(a, b)| a != b);
            let c1 = clock.now();

            // Write: goals go out only on a bus that is there.
            sample.delivered = if self.goal_ids.is_empty() {
                None
            } else if link.is_gone() {
                Some(false)
            } else {
                let ok = link.write_goals(&self.goal_ids, &self.goal_ticks).is_ok();
                if !ok && rate_limited(&mut self.last_fault_log, c1) {
                    tracing::warn!("tick {}: the goals did not go out{}", self.tick, link.failed_ports());
                }
                Some(ok)
            };
            for (d, g) in self.delivered_goal.iter_mut().zip(&sample.goal[..self.ids.len()]) {
                if g.is_none() {
                    // No goal (limp, e-stop torque off): nothing for the servo to follow.
                    *d = None;
                } else if sample.delivered == Some(true) {
                    *d = *g;
                }
            }
            if newly_limp && !link.is_gone() {
                self.apply_torque(link);
            }
            let w1 = clock.now();

            for (p, r) in sample.present.iter_mut().zip(&self.readings) {
                if read_ok {
                    *p = r.ticks;
                }
            }
            sample.read_ok = read_ok;
            sample.min_hazard_distance_m = min_hazard_distance;
            sample.root_m = root_m;
            fill_contacts(&mut sample.contacts, self.controller.proximity().contacts());
            sample.phase_us = [us(r1 - r0), us(c1 - c0), us(w1 - c1)];
            link.drain_into(&mut sample);
            match self.tx.try_send(Record::Sample(sample)) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.dropped += 1,
            }
            self.tick += 1;
            slot += 1;
            if let Some(h) = &inputs.heartbeat
                && !self.outage_expired(w1)
            {
                h.store(self.tick, Ordering::Relaxed);
            }
            if finished {
                return Ok(());
            }
        }
    }

    /// Whether the outage has lasted past `reconnect_timeout_s`.
    fn outage_expired(&self, now: Duration) -> bool {
        self.outage.is_some_and(|o| {
            now.saturating_sub(o.since).as_secs_f64() > self.settings.safety.reconnect_timeout_s
        })
    }

    /// Whether a read is worth trying: the port is there, or has just been opened again.
    fn port_usable(&mut self, link: &mut Link<'_>, now: Duration) -> bool {
        if !link.is_gone() {
            // Of several ports some vanished: the others go on being read and written while
            // the gone ones are opened again, as a whole bus would be.
            if link.is_partly_gone() {
                let _ = self.try_reopen(link, now);
            }
            return true;
        }
        self.try_reopen(link, now)
    }

    /// During an outage, opens the vanished port(s) again at most once a reconnect interval;
    /// whether the bus is usable now.
    fn try_reopen(&mut self, link: &mut Link<'_>, now: Duration) -> bool {
        let Some(outage) = self.outage.as_mut() else {
            // Gone but not yet an outage: the read-failure limit counts these reads too.
            return true;
        };
        let interval = Duration::from_secs_f64(self.settings.safety.reconnect_interval_s);
        if outage.last_reopen.is_some_and(|t| now.saturating_sub(t) < interval) {
            return false;
        }
        outage.last_reopen = Some(now);
        match link.reopen() {
            Ok(()) => {
                outage.reopened = true;
                tracing::info!("tick {}: the port is back; checking the servos", self.tick);
                true
            }
            Err(e) => {
                tracing::debug!("tick {}: reopen failed: {e}", self.tick);
                false
            }
        }
    }

    fn after_failed_read(&mut self, link: &mut Link<'_>, r0: Duration, r1: Duration) {
        self.read_faults += 1;
        let since = *self.failing_since.get_or_insert(r0);
        if rate_limited(&mut self.last_fault_log, r1) {
            tracing::warn!(
                "tick {}: read failed{}{} ({} failed reads so far)",
                self.tick,
                link.failed_ports(),
                if link.is_gone() { ": the port is gone" } else { "" },
                self.read_faults
            );
        }
        let limit = self.settings.safety.max_failed_reads;
        if self.outage.is_none() && self.controller.consecutive_failed_reads() + 1 >= limit {
            // "bus 1" on a puppet of several buses when only some failed.
            let ports = link.failed_ports();
            tracing::error!(
                "tick {}: {} has not answered {limit} times in a row{}: {}",
                self.tick,
                ports.strip_prefix(" on ").unwrap_or("the bus"),
                if link.is_gone() { " (the port is gone)" } else { "" },
                if self.settings.safety.reconnect_timeout_s > 0.0 {
                    format!("reconnecting for up to {} s", self.settings.safety.reconnect_timeout_s)
                } else {
                    "reconnect_timeout_s = 0: stopping".to_owned()
                }
            );
            self.outage = Some(Outage { since, last_reopen: None, reopened: false, last_recheck: None });
        }
        if self.outage_expired(r1) && !self.controller.is_finished() {
            tracing::error!(
                "the bus did not come back within reconnect_timeout_s = {} s: stopping (bus_lost)",
                self.settings.safety.reconnect_timeout_s
            );
            self.controller.stop_now(ShutdownReason::BusLost);
        }
    }

    fn after_good_read(&mut self, link: &mut Link<'_>, r0: Duration, t_s: f64) {
        self.failing_since = None;
        let gap = self.last_contact.map(|t| r0.saturating_sub(t));
        self.last_contact = Some(r0);
        if let Some(outage) = self.outage {
            let interval = Duration::from_secs_f64(self.settings.safety.reconnect_interval_s);
            if outage.last_recheck.is_some_and(|t| r0.saturating_sub(t) < interval) {
                return;
            }
            if self.recheck_after_outage(link, t_s, r0) {
                self.outage = None;
            } else if let Some(o) = self.outage.as_mut() {
                o.last_recheck = Some(r0);
            }
            return;
        }
        self.handle_alerts(link, t_s);
        if gap.is_some_and(|g| gap_needs_check(g, self.settings.safety.watchdog_ms)) {
            tracing::warn!(
                "tick {}: {:.0} ms since the servos last answered (Bus Watchdog {} ms): checking them",
                self.tick,
                gap.unwrap_or_default().as_secs_f64() * 1e3,
                self.settings.safety.watchdog_ms
            );
            self.check_pending = true;
        }
        for (p, r) in self.present.iter_mut().zip(&self.readings) {
            *p = r.ticks;
        }
        let tracked = self.tracking.update(r0, &self.present, &self.delivered_goal, &mut self.due);
        if self.poll_fits && r0 >= self.next_poll && !self.check_pending && !tracked {
            self.next_poll = r0 + POLL_INTERVAL;
            self.poll_torque(link);
        }
        if self.check_pending || tracked {
            let suspects = tracked.then(|| self.due.clone());
            self.check_servos(link, t_s, suspects.as_deref());
        }
    }

    /// Alert bit → read Hardware Error Status (I/O here, not in the tick) → the policy.
    fn handle_alerts(&mut self, link: &mut Link<'_>, t_s: f64) {
        for i in 0..self.ids.len() {
            if !self.readings[i].alert || self.alerted[i] {
                continue;
            }
            let id = self.ids[i];
            link.push(Event::Fault { kind: crate::tick::FaultKind::Alert, id: Some(id), code: 0, bus: None });
            let status = retry(SETUP_ATTEMPTS, || link.hardware_error_status(id)).unwrap_or(0);
            self.on_alert(link, i, status, t_s);
        }
    }

    /// Tells the bus about servos whose torque state changed.
    fn apply_torque(&mut self, link: &mut Link<'_>) {
        for i in 0..self.ids.len() {
            let wanted = self.controller.limp()[i];
            if wanted != self.limp[i]
                && retry(SETUP_ATTEMPTS, || link.set_torque(&[self.ids[i]], !wanted)).is_ok()
            {
                self.limp[i] = wanted;
            }
        }
    }

    fn handle_commands(
        &mut self,
        link: &mut Link<'_>,
        inputs: &Inputs,
        t_s: f64,
        clock: &dyn Clock,
        period: Duration,
    ) {
        let Some(rx) = &inputs.commands else { return };
        let until = clock.now() + period.mul_f64(COMMAND_BUDGET);
        for _ in 0..MAX_COMMANDS_PER_CYCLE {
            let Ok(Envelope { request, reply }) = rx.try_recv() else { break };
            let outcome = self.apply(link, request, t_s);
            let _ = reply.try_send(outcome);
            if clock.now() >= until {
                break;
            }
        }
    }

    /// Swaps in the hazard set the control socket built last, if there is a new one, and hands
    /// the old one back to be dropped off the loop: two pointer swaps, nothing built here.
    fn take_hazards(&mut self, world: &HazardWorld) {
        if let Some(old) = self.retiring.take()
            && let Err(old) = world.retire(old)
        {
            self.retiring = Some(old);
            return;
        }
        if let Some(set) = world.take() {
            let old = self.controller.swap_hazards(set);
            if let Err(old) = world.retire(old) {
                self.retiring = Some(old);
            }
        }
    }

    fn apply(&mut self, link: &mut Link<'_>, request: Request, t_s: f64) -> Outcome {
        match request {
            Request::Status => Outcome::Status(self.status(t_s)),
            Request::Estop => {
                self.controller.estop();
                Outcome::Done
            }
            Request::Reset => {
                // Servos that tripped an alert need a reboot before torque comes back.
                for i in 0..self.ids.len() {
                    if self.alerted[i] && self.reboot_servo(link, i) {
                        self.alerted[i] = false;
                    }
                }
                if self.controller.reset() { Outcome::Done } else { Outcome::Refused("nothing to reset") }
            }
            Request::SetMotion(motion) => {
                let _old = self.controller.set_motion(*motion, t_s);
                Outcome::Done
            }
            // Hazard changes were carried out on the socket's thread; the set they built comes
            // through the hazard world (see `take_hazards`).
            Request::Answered(outcome) => outcome,
            Request::Trigger { behavior, side } => {
                let kind = match behavior {
                    super::command::IdleKind::WeightShift => IdleKind::WeightShift,
                    super::command::IdleKind::Scratch => IdleKind::Scratch,
                };
                let side = side.map(|s| match s {
                    super::command::Side::Left => Side::Left,
                    super::command::Side::Right => Side::Right,
                });
                match self.controller.trigger_idle(kind, side) {
                    Ok(()) => Outcome::Done,
                    Err(why) => Outcome::Refused(why),
                }
            }
            Request::Shutdown => {
                self.controller.begin_shutdown(t_s, ShutdownReason::Requested);
                Outcome::Done
            }
        }
    }

    fn status(&self, t_s: f64) -> Status {
        Status {
            tick: self.tick,
            t_s,
            rate_hz: self.settings.rate_hz,
            behaviors: self.controller.behaviors(),
            estop: self.controller.is_estopped(),
            shutting_down: self.controller.is_shutting_down(),
            overruns: self.overruns,
            dropped_samples: self.dropped,
            read_faults: self.read_faults,
            consecutive_read_faults: self.controller.consecutive_failed_reads(),
            hazards: self.controller.proximity().hazards().count(),
            min_hazard_distance_m: self.controller.proximity().min_distance_m(),
        }
    }
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_applies_a_bounded_number_of_requests_per_cycle() {
        use crate::runtime::clock::SimulatedClock;
        use crate::servo::sim::{SimOptions, sim_backend};
        let scenario = Scenario::default_scenario(None).unwrap();
        let mut b = sim_backend(&scenario.puppet.servos, &scenario.settings.buses[0], &SimOptions::default())
            .unwrap();
        let mut clock = SimulatedClock::new(b.sim.clone(), b.clock.clone());
        // 40 requests queued before the loop starts, as a burst of clients would leave them.
        let (tx, rx) = crossbeam_channel::bounded(64);
        let mut replies = Vec::new();
        for _ in 0..40 {
            let (reply, answer) = crossbeam_channel::bounded(1);
            tx.send(Envelope { request: Request::Status, reply }).unwrap();
            replies.push(answer);
        }
        let dir = std::env::temp_dir().join(format!("flinch-run-bounded-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let options = RunOptions::new(0.3, dir.clone(), "sim");
        let inputs = Inputs { commands: Some(rx), ..Inputs::default() };
        run(&scenario, &mut b.bus, &mut clock, &options, inputs).unwrap();
        let mut per_tick = std::collections::BTreeMap::new();
        for answer in replies {
            let Ok(Outcome::Status(status)) = answer.try_recv() else { panic!("every request answered") };
            *per_tick.entry(status.tick).or_insert(0) += 1;
        }
        assert!(per_tick.values().all(|&n| n <= MAX_COMMANDS_PER_CYCLE), "{per_tick:?}");
        assert_eq!(per_tick.len(), 40usize.div_ceil(MAX_COMMANDS_PER_CYCLE), "{per_tick:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_heartbeat_stops_once_the_bus_is_lost_for_good() {
        use crate::runtime::clock::SimulatedClock;
        use crate::servo::sim::{SimOptions, sim_backend};
        let mut scenario = Scenario::default_scenario(None).unwrap();
        scenario.settings.safety.reconnect_timeout_s = 0.5;
        let faults = flinch_sim::FaultSpec::parse("unplug=1s..60s").unwrap();
        let mut b = sim_backend(
            &scenario.puppet.servos,
            &scenario.settings.buses[0],
            &SimOptions { faults, ..SimOptions::default() },
        )
        .unwrap();
        let mut clock = SimulatedClock::new(b.sim.clone(), b.clock.clone());
        let heartbeat = Arc::new(AtomicU64::new(0));
        let dir = std::env::temp_dir().join(format!("flinch-run-heartbeat-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let options = RunOptions::new(30.0, dir.clone(), "sim");
        let inputs = Inputs { heartbeat: Some(heartbeat.clone()), ..Inputs::default() };
        let report = run(&scenario, &mut b.bus, &mut clock, &options, inputs).unwrap();
        assert_eq!(report.reason, ShutdownReason::BusLost);
        let fed = heartbeat.load(Ordering::Relaxed);
        // Fed through the outage while reconnecting was still possible, not after.
        assert!(fed > 100 && fed < report.ticks, "fed up to tick {fed} of {}", report.ticks);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn axis_names_number_each_joints_servos() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let names = config.axis_names();
        assert_eq!(&names[..4], ["l_shoulder_0", "l_shoulder_1", "l_shoulder_2", "l_elbow_0"]);
        assert_eq!(names[22], "skullbase_1");
    }
}
