//! The fixed-rate loop around the tick: absolute deadlines, overrun skipping, one read and one
//! write per cycle, fault handling, commands and signals, and a sample to the recorder.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::clock::Clock;
use super::command::{Envelope, Outcome, Request, Status};
use super::controller::{Controller, Measured};
use crate::behavior::MainMotion;
use crate::behavior::idle::{IdleKind, IdleRecord, IdleSettings, Side};
use crate::behavior::reflex::ReflexSettings;
use crate::config::Config;
use crate::config::scenario::Scenario;
use crate::proximity::{ProximityError, ProximityModel, ProximitySettings};
use crate::record::sample::{Event, FaultKind, MAX_SERVOS, Record, RunEnd, RunInfo, Sample, ShutdownReason};
use crate::record::{self, RecordError, RunSummary};
use crate::servo::bus::{Bus, BusError, ErrorKind, Reading, retry};

/// Attempts for setup and torque transactions outside the per-cycle read and write.
const SETUP_ATTEMPTS: u32 = 4;
use crate::servo::model::rad_s_to_velocity_units;
use crate::servo::reg;
use crate::servo::startup::{Prepared, StartupError, StartupOptions, prepare};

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
    /// Extra margin for a reply beyond its wire time (USB latency, scheduling).
    pub read_margin: Duration,
    /// SCHED_FIFO, CPU pinning and mlockall for the loop thread, applied after the helper
    /// threads exist so they do not inherit them.
    pub realtime: super::rt::RtOptions,
}

impl RunOptions {
    #[must_use]
    pub fn new(duration_s: f64, log_dir: PathBuf, backend: &str) -> RunOptions {
        RunOptions {
            duration_s,
            log_dir,
            recorder_capacity: 4096,
            backend: backend.to_owned(),
            read_margin: Duration::from_micros(500),
            realtime: super::rt::RtOptions::default(),
        }
    }
}

/// Why a run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("start-up")]
    Startup(#[from] StartupError),
    #[error("bus")]
    Bus(#[from] BusError),
    #[error("recorder")]
    Record(#[from] RecordError),
    #[error("hazards")]
    Proximity(#[from] ProximityError),
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub dir: PathBuf,
    pub summary: RunSummary,
    pub reason: ShutdownReason,
    pub torque_off: bool,
    pub ticks: u64,
    pub overruns: u64,
    pub dropped_samples: u64,
    pub prepared: Prepared,
}

/// Outside inputs of a run.
pub struct Inputs {
    /// Signals received (SIGINT/SIGTERM): 1 starts the shutdown ramp, 2 turns torque off at once.
    pub signals: Arc<AtomicUsize>,
    /// Requests from the control socket.
    pub commands: Option<Receiver<Envelope>>,
    /// Set to the tick count every cycle, for a watchdog outside the loop.
    pub heartbeat: Option<Arc<AtomicU64>>,
    /// Called once the servos are up and the loop is about to start (systemd's READY=1).
    pub on_ready: Option<Box<dyn FnOnce() + Send>>,
}

impl Default for Inputs {
    fn default() -> Self {
        Inputs { signals: Arc::new(AtomicUsize::new(0)), commands: None, heartbeat: None, on_ready: None }
    }
}

/// Read timeout for a position read: the wire time of request and reply plus every servo's
/// Return Delay Time, with margin, but never more than half the period unless the transaction
/// itself is longer (then the rate is simply too high for the bus, and overruns will say so).
#[must_use]
pub fn read_timeout(config: &Config, fast_sync_read: bool, margin: Duration) -> Duration {
    let n = config.servos.len() as f64;
    // Sync Read request 14 + N bytes; Fast Sync Read reply 8N + 8, plain Sync Read 15N.
    let bytes = (14.0 + n) + if fast_sync_read { 8.0 * n + 8.0 } else { 15.0 * n };
    let wire_s =
        bytes * 10.0 / f64::from(config.bus.baud_rate) + n * f64::from(config.bus.return_delay_us) * 1e-6;
    let expected = Duration::from_secs_f64(wire_s);
    let wanted = expected.mul_f64(1.5) + margin;
    let cap = Duration::from_secs_f64(0.5 * config.period_s()).max(expected + Duration::from_micros(100));
    wanted.min(cap)
}

/// Runs a scenario on a bus until its duration ends (or a signal, a command or the fault policy
/// ends it), then ramps to rest and turns torque off.
pub fn run(
    scenario: &Scenario,
    bus: &mut dyn Bus,
    clock: &mut dyn Clock,
    options: &RunOptions,
    mut inputs: Inputs,
) -> Result<RunReport, RunError> {
    let config = Arc::new(scenario.config.clone());
    let n = config.servos.len();
    assert!(n <= MAX_SERVOS, "the config limits servos to {MAX_SERVOS}");
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();

    let prepared = prepare(bus, &config, StartupOptions::default())?;
    for w in &prepared.outside_limits {
        tracing::warn!("servo {} is at tick {}, outside its limits: walking it slowly to {}", w.0, w.1, w.2);
    }
    bus.set_read_timeout(read_timeout(&config, prepared.fast_sync_read, options.read_margin))?;
    // The guard limits speed; Profile Velocity at each servo's limit is a second fence.
    let profile: Vec<u32> =
        config.servos.iter().map(|s| rad_s_to_velocity_units(s.velocity_limit_rad_s)).collect();
    bus.sync_write_register(&ids, reg::PROFILE_VELOCITY, 4, &profile)?;
    if config.safety.watchdog_ms > 0 {
        let period = Duration::from_millis(u64::from(config.safety.watchdog_ms));
        for &id in &ids {
            retry(SETUP_ATTEMPTS, || bus.set_bus_watchdog(&[id], period))?;
        }
    }

    let reflex = ReflexSettings::from_scenario(scenario);
    let mut settings = ProximitySettings::default();
    if reflex.predictive {
        // The predictive trigger needs to see hazards coming from farther off.
        settings.near_band_m = settings.near_band_m.max(0.15 * config.body.scale());
    }
    let proximity = ProximityModel::from_scenario(scenario, settings)?;
    let (tx, recorder) = record::spawn(&options.log_dir, options.recorder_capacity)?;
    let info = RunInfo {
        puppet: config.name.clone(),
        scenario: scenario.name.clone(),
        rate_hz: config.rate_hz,
        seed: scenario.seed,
        backend: options.backend.clone(),
        simulated_clock: clock.is_simulated(),
        servo_ids: ids.clone(),
        axis_names: axis_names(&config),
        joints: config.servos.iter().map(|s| s.joint.name().to_owned()).collect(),
    };
    let _ = tx.send(Record::Start(Box::new(info)));
    let mut controller = Controller::with_layers(
        config.clone(),
        MainMotion::new(&scenario.motion, &config),
        proximity,
        reflex,
        scenario.personality.as_ref().map(|p| IdleSettings::from_personality(p, scenario.seed)),
    );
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
    if let Some(ready) = inputs.on_ready.take() {
        ready();
    }

    let mut lp = Loop {
        controller,
        config: config.clone(),
        ids,
        readings: vec![Reading::default(); n],
        goal_ids: Vec::with_capacity(n),
        goal_ticks: Vec::with_capacity(n),
        limp: vec![false; n],
        alerted: vec![false; n],
        tx,
        dropped: 0,
        overruns: 0,
        tick: 0,
        read_faults: 0,
        last_overrun_log: None,
        last_fault_log: None,
    };
    let result = lp.run(bus, clock, options, &inputs);
    // Whatever happened, the servos end limp.
    let torque_off = bus.torque_off_all().is_ok() && bus.set_torque(&lp.ids, false).is_ok();
    let reason = lp.controller.shutdown_reason().unwrap_or(ShutdownReason::Completed);
    let end = RunEnd {
        reason,
        torque_off,
        dropped_samples: lp.dropped,
        overruns: lp.overruns,
        extra: {
            let mut extra = reflex_summary(&lp.controller);
            if let Some(clip) = scenario.motion.mocap() {
                // What the clip asked beyond the limits, as loaded (a motion set over the socket
                // later is not reported here).
                extra.insert("mocap".into(), serde_json::to_value(clip.report()).unwrap_or_default());
            }
            extra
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
        ticks: lp.tick,
        overruns: lp.overruns,
        dropped_samples: lp.dropped,
        prepared,
    })
}

/// `summary.json`'s `reflexes` list.
fn reflex_summary(controller: &Controller) -> serde_json::Map<String, serde_json::Value> {
    let proximity = controller.proximity();
    let list: Vec<serde_json::Value> = controller
        .reflexes()
        .records()
        .iter()
        .map(|r| {
            let name = proximity
                .hazard(r.hazard)
                .map_or_else(|| format!("(removed hazard {})", r.hazard.0), |h| h.name.clone());
            r.to_json(&name)
        })
        .collect();
    let mut extra = serde_json::Map::new();
    extra.insert("reflexes".into(), serde_json::Value::Array(list));
    if let Some(idle) = controller.idle() {
        let list = idle.records().iter().map(IdleRecord::to_json).collect();
        extra.insert("idle".into(), serde_json::Value::Array(list));
        extra.insert("idle_spots_rejected".into(), idle.spots_rejected().into());
    }
    extra
}

/// Commanded-angle column names: `<joint>_<k>`, k the servo's place among its joint's servos.
#[must_use]
pub fn axis_names(config: &Config) -> Vec<String> {
    config
        .servos
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let k = config.joint_servos[s.joint.index()].as_slice().iter().position(|&j| j == i).unwrap_or(0);
            format!("{}_{k}", s.joint.name())
        })
        .collect()
}

struct Loop {
    controller: Controller,
    config: Arc<Config>,
    ids: Vec<u8>,
    readings: Vec<Reading>,
    goal_ids: Vec<u8>,
    goal_ticks: Vec<i32>,
    /// Torque state the bus was last told, per servo (true = off).
    limp: Vec<bool>,
    /// Servos whose Alert has been handled (until reset).
    alerted: Vec<bool>,
    tx: Sender<Record>,
    dropped: u64,
    overruns: u64,
    tick: u64,
    read_faults: u64,
    last_overrun_log: Option<Duration>,
    last_fault_log: Option<Duration>,
}

fn fault_kind(kind: ErrorKind) -> FaultKind {
    match kind {
        ErrorKind::Timeout => FaultKind::Timeout,
        ErrorKind::Checksum => FaultKind::Checksum,
        ErrorKind::Malformed => FaultKind::Malformed,
        ErrorKind::Status { .. } => FaultKind::Status,
        ErrorKind::Disconnected => FaultKind::Disconnected,
        ErrorKind::Io | ErrorKind::Invalid => FaultKind::Io,
    }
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
        bus: &mut dyn Bus,
        clock: &mut dyn Clock,
        options: &RunOptions,
        inputs: &Inputs,
    ) -> Result<(), RunError> {
        let period = Duration::from_secs_f64(self.config.period_s());
        let t0 = clock.now();
        let mut slot: u64 = 0;
        let mut sample = Sample::default();
        let mut signals_seen = 0;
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
            sample.events = [None; crate::record::sample::MAX_EVENTS];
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

            // Read.
            let r0 = clock.now();
            let read = bus.read_positions(&self.ids, &mut self.readings);
            let r1 = clock.now();
            let read_ok = match read {
                Ok(()) => true,
                Err(e) => {
                    self.read_faults += 1;
                    let kind = fault_kind(e.kind());
                    let code = if let ErrorKind::Status { code } = e.kind() { code } else { 0 };
                    sample.push_event(Event::Fault { kind, id: e.id, code });
                    if rate_limited(&mut self.last_fault_log, r1) {
                        tracing::warn!("tick {}: {e} ({} failed reads so far)", self.tick, self.read_faults);
                    }
                    false
                }
            };
            if read_ok {
                self.handle_alerts(bus, t_s, &mut sample);
            }
            self.handle_commands(bus, inputs, t_s);
            let signals = inputs.signals.load(Ordering::SeqCst);
            if signals > signals_seen {
                signals_seen = signals;
                if signals >= 2 {
                    self.controller.stop_now(ShutdownReason::SecondSignal);
                } else {
                    self.controller.begin_shutdown(t_s, ShutdownReason::Signal);
                }
            }
            if t_s >= options.duration_s && !self.controller.is_shutting_down() {
                self.controller.begin_shutdown(t_s, ShutdownReason::Completed);
            }

            // Compute.
            let c0 = clock.now();
            let out = self.controller.tick(t_s, Measured { readings: &self.readings, ok: read_ok });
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

            // Write.
            if !self.goal_ids.is_empty() {
                if let Err(e) = bus.write_goals(&self.goal_ids, &self.goal_ticks) {
                    sample.push_event(Event::Fault { kind: FaultKind::WriteFailed, id: e.id, code: 0 });
                    if rate_limited(&mut self.last_fault_log, c1) {
                        tracing::warn!("tick {}: {e}", self.tick);
                    }
                }
            }
            if newly_limp {
                self.apply_torque(bus);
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
            sample.phase_us = [us(r1 - r0), us(c1 - c0), us(w1 - c1)];
            match self.tx.try_send(Record::Sample(sample)) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.dropped += 1,
            }
            self.tick += 1;
            slot += 1;
            if let Some(h) = &inputs.heartbeat {
                h.store(self.tick, Ordering::Relaxed);
            }
            if finished {
                return Ok(());
            }
        }
    }

    /// Alert bit → read Hardware Error Status (I/O here, not in the tick) → the policy.
    fn handle_alerts(&mut self, bus: &mut dyn Bus, t_s: f64, sample: &mut Sample) {
        for i in 0..self.ids.len() {
            if !self.readings[i].alert || self.alerted[i] {
                continue;
            }
            self.alerted[i] = true;
            let id = self.ids[i];
            sample.push_event(Event::Fault { kind: FaultKind::Alert, id: Some(id), code: 0 });
            let status = bus.hardware_error_status(id).unwrap_or(0);
            tracing::error!(
                "servo {id} raised an alert: hardware error status 0x{status:02X} ({})",
                reg::hw::describe(status)
            );
            self.controller.on_hardware_error(t_s, i, status);
        }
    }

    /// Tells the bus about servos whose torque state changed.
    fn apply_torque(&mut self, bus: &mut dyn Bus) {
        for i in 0..self.ids.len() {
            let wanted = self.controller.limp()[i];
            if wanted != self.limp[i]
                && retry(SETUP_ATTEMPTS, || bus.set_torque(&[self.ids[i]], !wanted)).is_ok()
            {
                self.limp[i] = wanted;
            }
        }
    }

    fn handle_commands(&mut self, bus: &mut dyn Bus, inputs: &Inputs, t_s: f64) {
        let Some(rx) = &inputs.commands else { return };
        while let Ok(Envelope { request, reply }) = rx.try_recv() {
            let outcome = match request {
                Request::Status => Outcome::Status(self.status(t_s)),
                Request::Estop => {
                    self.controller.estop();
                    Outcome::Done
                }
                Request::Reset => {
                    // Servos that tripped an alert need a reboot before torque comes back.
                    for i in 0..self.ids.len() {
                        if self.alerted[i] {
                            let id = self.ids[i];
                            if bus.reboot(id).is_ok() {
                                self.alerted[i] = false;
                                self.limp[i] = true;
                                let _ = self.rearm(bus, i);
                            }
                        }
                    }
                    if self.controller.reset() { Outcome::Done } else { Outcome::Refused("nothing to reset") }
                }
                Request::SetMotion(motion) => {
                    let _old = self.controller.set_motion(*motion, t_s);
                    Outcome::Done
                }
                Request::AddHazard(h) => match self.controller.add_hazard(*h) {
                    Ok(()) => Outcome::Done,
                    Err(_) => Outcome::Refused("a hazard of that name exists"),
                },
                Request::MoveHazard { name, position } => {
                    match self.controller.move_hazard(&name, glam::DVec3::from_array(position)) {
                        Ok(()) => Outcome::Done,
                        Err(_) => Outcome::Refused("no such hazard"),
                    }
                }
                Request::RemoveHazard { name } => match self.controller.remove_hazard(&name) {
                    Ok(_) => Outcome::Done,
                    Err(_) => Outcome::Refused("no such hazard"),
                },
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
            };
            let _ = reply.try_send(outcome);
        }
    }

    /// Re-programs what a Reboot resets (RAM): Profile Velocity and the Bus Watchdog.
    fn rearm(&self, bus: &mut dyn Bus, i: usize) -> Result<(), BusError> {
        let s = &self.config.servos[i];
        let units = rad_s_to_velocity_units(s.velocity_limit_rad_s);
        retry(SETUP_ATTEMPTS, || bus.write_register(s.id, reg::PROFILE_VELOCITY, 4, units))?;
        if self.config.safety.watchdog_ms > 0 {
            let period = Duration::from_millis(u64::from(self.config.safety.watchdog_ms));
            retry(SETUP_ATTEMPTS, || bus.set_bus_watchdog(&[s.id], period))?;
        }
        Ok(())
    }

    fn status(&self, t_s: f64) -> Status {
        Status {
            tick: self.tick,
            t_s,
            rate_hz: self.config.rate_hz,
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

/// Where runs go by default: `runs/<UTC timestamp>` under the current directory.
#[must_use]
pub fn default_log_dir() -> PathBuf {
    record::default_run_dir(Path::new("runs"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_timeout_follows_the_wire_time_and_the_period() {
        let mut config = Config::default_puppet(None).unwrap();
        // Fast Sync Read of 23 servos at 1 Mbps: (14 + 23) + 8·23 + 8 = 229 bytes = 2.29 ms.
        let margin = Duration::from_micros(500);
        let t = read_timeout(&config, true, margin);
        assert_eq!(t, Duration::from_micros(2290).mul_f64(1.5) + margin);
        // Plain Sync Read: (14 + 23) + 15·23 = 382 bytes = 3.82 ms → 1.5× + margin, capped at
        // half the 10 ms period.
        assert_eq!(read_timeout(&config, false, margin), Duration::from_millis(5));
        // At 1 kHz the reply alone is longer than half the period: wire time + 0.1 ms.
        config.rate_hz = 1000.0;
        assert_eq!(read_timeout(&config, true, margin), Duration::from_micros(2390));
        // At 4 Mbps the reply takes 0.5725 ms, still more than half the 1 ms period: 0.6725 ms.
        config.bus.baud_rate = 4_000_000;
        assert_eq!(
            read_timeout(&config, true, margin),
            Duration::from_micros(673) - Duration::from_nanos(500)
        );
    }

    #[test]
    fn axis_names_number_each_joints_servos() {
        let config = Config::default_puppet(None).unwrap();
        let names = axis_names(&config);
        assert_eq!(&names[..4], ["l_shoulder_0", "l_shoulder_1", "l_shoulder_2", "l_elbow_0"]);
        assert_eq!(names[22], "skullbase_1");
    }
}
