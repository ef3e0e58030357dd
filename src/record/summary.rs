//! `summary.json`: statistics accumulated while samples stream, written once at the end.
//!
//! Latencies go into HdrHistograms of nanoseconds (3 significant figures, so a percentile is
//! within 0.1 % of the exact one, never below it, and at most `max`); they are reported in µs.
//! `max` and `mean` are exact.

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use super::sample::{RunEnd, RunInfo, Sample};
use crate::behavior::idle::IdleEntry;
use crate::behavior::reflex::ReflexEntry;
use crate::mocap::MocapReport;
use crate::tick::{Event, FaultKind};

/// Events kept per bounded list (`overrun_events`, `estop_events`); the rest are only counted.
pub const MAX_LISTED_EVENTS: usize = 1000;
/// Fault events kept in `fault_events`: enough for hours of a bad bus (every fault is also in
/// the MCAP `/events`, unbounded).
pub const MAX_LISTED_FAULTS: usize = 10_000;
/// Behaviour start/stop events kept in `behavior_events`.
pub const MAX_BEHAVIOR_EVENTS: usize = 10_000;

/// The contents of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The run's static facts; `None` when no `Start` arrived.
    pub run: Option<RunMeta>,
    /// Samples recorded (rows of `trajectory.csv`).
    pub ticks: u64,
    /// Scheduled time of the last recorded cycle, s.
    pub duration_s: f64,
    /// Control rate, Hz (0 when no `Start` arrived).
    pub rate_hz: f64,
    /// Samples the loop could not hand over (from `RunEnd`; 0 without one).
    pub dropped_samples: u64,
    /// Cycles skipped by overruns (from `RunEnd`; without one, the sum over overrun events).
    pub overruns: u64,
    /// Cycles whose read failed (`Sample::read_ok` false).
    pub failed_reads: u64,
    /// How late the cycles started after their scheduled times, µs.
    pub lateness_us: Percentiles,
    /// How long the cycles spent reading, computing and writing, µs.
    pub phase_us: Phases,
    /// Fault events by [`FaultKind::name`]; every kind is present.
    pub faults: BTreeMap<String, u64>,
    /// The first [`MAX_BEHAVIOR_EVENTS`] behaviour starts and stops, in order.
    pub behavior_events: Vec<BehaviorEvent>,
    /// All behaviour starts and stops, listed or not.
    pub behavior_event_count: u64,
    /// `fault`, `hardware_error`, `reconnected` and `alert_reboot` events.
    pub fault_events: EventLog,
    /// Times the bus came back after an outage (`reconnected` events).
    pub reconnects: u64,
    /// Cycles whose goals did not go out (the write failed, or the bus was lost).
    pub undelivered: u64,
    /// `overrun` events (a cycle started so late that whole periods were skipped).
    pub overrun_events: EventLog,
    /// `estop` and `reset` events.
    pub estop_events: EventLog,
    /// Events that did not fit in their sample (`Sample::events_lost`).
    pub events_lost: u64,
    /// How the run ended; `None` when the senders went away without a `RunEnd`.
    pub shutdown: Option<ShutdownRecord>,
    /// Wall-clock facts of the recorder itself (not deterministic).
    pub recorder: RecorderStats,
    /// What the layers above the loop reported in the `RunEnd` (`reflexes`, `idle`, …), at the
    /// top level.
    #[serde(flatten)]
    pub layers: LayerReports,
}

/// What the layers above the control loop report at the end of a run, for `summary.json`
/// (top-level members there; each is left out when its layer did not report).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LayerReports {
    // In the order summary.json has always had them (alphabetical).
    /// The idle behaviours, with a personality.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub idle: Option<Vec<IdleEntry>>,
    /// Scratch spots tried and rejected, with a personality.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub idle_spots_rejected: Option<u64>,
    /// Faults the in-process simulator injected, by kind (to hold the fault counts against).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<BTreeMap<String, u64>>,
    /// The mocap clip the scenario loaded: what it is, and what it wanted beyond the limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mocap: Option<MocapReport>,
    /// Every reflex of the run (`None` only when the run never started).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflexes: Option<Vec<ReflexEntry>>,
    /// What the network did, by count (`--zenoh`, `[network]`): hazard commands received,
    /// merged into later moves, dropped and refused, and samples not sent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub network: Option<BTreeMap<String, u64>>,
}

/// The static facts of a run, from [`RunInfo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    /// The puppet's name.
    pub puppet: String,
    /// The scenario's name.
    pub scenario: String,
    /// The scenario's random seed.
    pub seed: u64,
    /// `sim`, `sim-pty` or `hardware`.
    pub backend: String,
    /// Whether times came from the simulated clock (`--fast`) rather than the monotonic one.
    pub simulated_clock: bool,
    /// Servo IDs in config order.
    pub servo_ids: Vec<u8>,
}

/// Distribution of a duration, µs. All zero when `count` is 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Durations recorded (one per cycle; NaN ones are left out).
    pub count: u64,
    /// The exact mean, µs.
    pub mean: f64,
    /// The median, µs.
    pub p50: f64,
    /// The 99th percentile, µs.
    pub p99: f64,
    /// The 99.9th percentile.
    pub p99_9: f64,
    /// The exact maximum, µs.
    pub max: f64,
}

/// Per-phase durations of the cycles, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Phases {
    /// Reading the servos' Present Position.
    pub read: Percentiles,
    /// The tick: behaviours, kinematics and goals.
    pub compute: Percentiles,
    /// Writing the goals (and any torque change).
    pub write: Percentiles,
}

/// A behaviour layer starting or stopping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BehaviorEvent {
    /// The cycle's tick (executed cycles from 0).
    pub tick: u64,
    /// The cycle's scheduled time since the start of the run, s.
    pub t_s: f64,
    /// `start` or `stop`.
    pub event: String,
    /// The layer(s), joined with `+` as in the `behaviors` column.
    pub behavior: String,
}

/// A bounded list of events: the first [`MAX_LISTED_EVENTS`] (or [`MAX_LISTED_FAULTS`]) and how
/// many there were.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EventLog {
    /// Events of the run, listed or not.
    pub count: u64,
    /// The first of them, in order.
    pub events: Vec<EventRecord>,
}

impl EventLog {
    /// Counts `record`, and keeps it while fewer than `limit` are kept.
    fn push(&mut self, record: EventRecord, limit: usize) {
        self.count += 1;
        if self.events.len() < limit {
            self.events.push(record);
        }
    }
}

/// One event with the cycle it happened in. Serialized flat: `{"tick", "t_s", "type", …fields}`,
/// the same shape as the MCAP `/events` messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// The cycle's tick (executed cycles from 0).
    pub tick: u64,
    /// The cycle's scheduled time since the start of the run, s.
    pub t_s: f64,
    /// The event: its `type` and fields, flattened into this object.
    #[serde(flatten)]
    pub data: EventData,
}

/// An [`Event`] as JSON: `type` names the variant, the other members are its fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventData {
    /// A behaviour layer became active.
    BehaviorStart {
        /// The layer(s), joined with `+` as in the `behaviors` column.
        behavior: String,
    },
    /// A behaviour layer ended.
    BehaviorStop {
        /// The layer(s), joined with `+` as in the `behaviors` column.
        behavior: String,
    },
    /// A fault.
    Fault {
        /// [`FaultKind::name`], e.g. `timeout`.
        kind: String,
        /// The servo, when one is known.
        id: Option<u8>,
        /// The status error code for `status`, the number of servos found for `watchdog`, the
        /// tracking error in degrees (saturating at 255) for `tracking`; 0 otherwise.
        code: u8,
        /// The bus whose transaction failed, on a puppet of several (counted from 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        bus: Option<u8>,
    },
    /// The bus answers again after an outage.
    Reconnected {
        /// How long the bus was lost, milliseconds.
        outage_ms: u32,
        /// Whether the port had to be opened anew.
        reopened: bool,
    },
    /// A servo was rebooted after an Alert (`on_alert = "reboot"`).
    AlertReboot {
        /// The servo.
        id: u8,
        /// Which reboot of this servo within the window (1-based).
        attempt: u8,
        /// Whether the reboot and its start-up succeeded (false: it stays limp).
        ok: bool,
    },
    /// A servo's Hardware Error Status after an Alert, and what the policy did.
    HardwareError {
        /// The servo.
        id: u8,
        /// Hardware Error Status (register 70) bits.
        status: u8,
        /// Whether the servo was made limp (torque off) for it.
        limp: bool,
    },
    /// Cycles skipped because this one started late.
    Overrun {
        /// Whole periods skipped.
        skipped: u32,
        /// How late this cycle started, µs.
        late_us: f64,
    },
    /// The e-stop latched.
    Estop {
        /// Torque went off (`estop = "torque_off"`) rather than holding the pose.
        torque_off: bool,
    },
    /// A latched e-stop or limp servos were cleared.
    Reset,
    /// The ramp to rest began.
    ShutdownStart {
        /// [`ShutdownReason::name`](crate::tick::ShutdownReason::name), e.g. `signal`.
        reason: String,
    },
    /// Torque went off on every servo (the run is finished).
    TorqueOff,
    /// A withdrawal reflex started.
    Reflex {
        /// The limb's place in [`Limb::ALL`](crate::skeleton::Limb::ALL): 0 `l_arm`, 1 `r_arm`,
        /// 2 `l_leg`, 3 `r_leg`.
        limb: u8,
        /// The hazard's id within the run: the scenario's are 0, 1, … in file order, added ones
        /// count on (saturating at 65535).
        hazard: u16,
    },
    /// Events of the cycle that did not fit in its sample.
    EventsLost {
        /// How many.
        count: u16,
    },
}

impl EventData {
    /// The JSON form of `event`.
    #[must_use]
    pub fn from_event(event: &Event) -> EventData {
        match *event {
            Event::BehaviorStart(b) => EventData::BehaviorStart { behavior: b.to_string() },
            Event::BehaviorStop(b) => EventData::BehaviorStop { behavior: b.to_string() },
            Event::Fault { kind, id, code, bus } => {
                EventData::Fault { kind: kind.name().to_owned(), id, code, bus }
            }
            Event::Reconnected { outage_ms, reopened } => EventData::Reconnected { outage_ms, reopened },
            Event::AlertReboot { id, attempt, ok } => EventData::AlertReboot { id, attempt, ok },
            Event::HardwareError { id, status, limp } => EventData::HardwareError { id, status, limp },
            Event::Overrun { skipped, late_us } => EventData::Overrun { skipped, late_us },
            Event::EStop { torque_off } => EventData::Estop { torque_off },
            Event::Reset => EventData::Reset,
            Event::ShutdownStart { reason } => EventData::ShutdownStart { reason: reason.name().to_owned() },
            Event::TorqueOff => EventData::TorqueOff,
            Event::Reflex { limb, hazard } => EventData::Reflex { limb: limb.index() as u8, hazard },
        }
    }
}

/// How the run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShutdownRecord {
    /// [`ShutdownReason::name`](crate::tick::ShutdownReason::name).
    pub reason: String,
    /// Whether torque was confirmed off on every servo at the end.
    pub torque_off: bool,
    /// Servos whose torque could not be confirmed off (empty when `torque_off`).
    pub torque_unconfirmed: Vec<u8>,
    /// Why the run could not start (`startup_failed`), as flinch reported it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Tick of the first `shutdown_start` event, if any.
    pub start_tick: Option<u64>,
    /// Tick of the first `torque_off` event, if any.
    pub torque_off_tick: Option<u64>,
}

/// The recorder's own timing, from the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct RecorderStats {
    /// Time spent handling records (formatting, compressing, writing), s.
    pub busy_s: f64,
    /// Time from the thread's start to the summary, s.
    pub wall_s: f64,
}

/// A histogram of µs values, kept in ns.
struct Latency {
    hist: Histogram<u64>,
    sum_us: f64,
    max_us: f64,
}

impl Latency {
    fn new() -> Latency {
        Latency {
            // Three significant figures with auto-resize cannot fail to construct.
            hist: Histogram::new(3).expect("3 significant figures are valid"),
            sum_us: 0.0,
            max_us: 0.0,
        }
    }

    /// Records a duration; negative ones (a cycle that started early) count as 0, NaN is skipped.
    fn record(&mut self, us: f64) {
        if us.is_nan() {
            return;
        }
        let us = us.max(0.0);
        // The histogram grows up to 2⁶² − 1 ns (146 years); `as` saturates infinity.
        let ns = ((us * 1000.0).round() as u64).min((1 << 62) - 1);
        if self.hist.record(ns).is_err() {
            self.hist.saturating_record(ns);
        }
        self.sum_us += us;
        self.max_us = self.max_us.max(us);
    }

    fn percentiles(&self) -> Percentiles {
        let count = self.hist.len();
        if count == 0 {
            return Percentiles::default();
        }
        // The histogram answers with the top of a value's bucket; the exact max bounds it.
        let at = |q: f64| (self.hist.value_at_quantile(q) as f64 / 1000.0).min(self.max_us);
        Percentiles {
            count,
            mean: self.sum_us / count as f64,
            p50: at(0.5),
            p99: at(0.99),
            p99_9: at(0.999),
            max: self.max_us,
        }
    }
}

/// Accumulates a [`RunSummary`] from the records of a run.
pub struct SummaryBuilder {
    run: Option<RunMeta>,
    rate_hz: f64,
    ticks: u64,
    duration_s: f64,
    failed_reads: u64,
    skipped_by_events: u64,
    lateness: Latency,
    phases: [Latency; 3],
    faults: BTreeMap<String, u64>,
    behavior_events: Vec<BehaviorEvent>,
    behavior_event_count: u64,
    fault_events: EventLog,
    reconnects: u64,
    undelivered: u64,
    overrun_events: EventLog,
    estop_events: EventLog,
    events_lost: u64,
    shutdown_start_tick: Option<u64>,
    torque_off_tick: Option<u64>,
    /// Tick and time of the last sample.
    last: (u64, f64),
}

impl Default for SummaryBuilder {
    fn default() -> Self {
        SummaryBuilder::new()
    }
}

impl SummaryBuilder {
    /// A builder that has seen no record yet.
    #[must_use]
    pub fn new() -> SummaryBuilder {
        SummaryBuilder {
            run: None,
            rate_hz: 0.0,
            ticks: 0,
            duration_s: 0.0,
            failed_reads: 0,
            skipped_by_events: 0,
            lateness: Latency::new(),
            phases: [Latency::new(), Latency::new(), Latency::new()],
            faults: FaultKind::ALL.iter().map(|k| (k.name().to_owned(), 0)).collect(),
            behavior_events: Vec::new(),
            behavior_event_count: 0,
            fault_events: EventLog::default(),
            reconnects: 0,
            undelivered: 0,
            overrun_events: EventLog::default(),
            estop_events: EventLog::default(),
            events_lost: 0,
            shutdown_start_tick: None,
            torque_off_tick: None,
            last: (0, 0.0),
        }
    }

    /// Takes the run's static facts from its `Start` record.
    pub fn start(&mut self, info: &RunInfo) {
        self.rate_hz = info.rate_hz;
        self.run = Some(RunMeta {
            puppet: info.puppet.clone(),
            scenario: info.scenario.clone(),
            seed: info.seed,
            backend: info.backend.clone(),
            simulated_clock: info.simulated_clock,
            servo_ids: info.servo_ids.clone(),
        });
    }

    /// Counts one cycle: its read and write, latencies and events.
    pub fn sample(&mut self, s: &Sample) {
        self.ticks += 1;
        self.last = (s.tick, s.t_s);
        self.duration_s = s.t_s;
        if !s.read_ok {
            self.failed_reads += 1;
        }
        if s.delivered == Some(false) {
            self.undelivered += 1;
        }
        self.lateness.record(s.lateness_us);
        for (hist, us) in self.phases.iter_mut().zip(s.phase_us) {
            hist.record(us);
        }
        self.events_lost += u64::from(s.events_lost);
        for event in s.events() {
            self.event(s.tick, s.t_s, event);
        }
    }

    fn event(&mut self, tick: u64, t_s: f64, event: &Event) {
        let record = || EventRecord { tick, t_s, data: EventData::from_event(event) };
        match *event {
            Event::BehaviorStart(b) | Event::BehaviorStop(b) => {
                self.behavior_event_count += 1;
                if self.behavior_events.len() < MAX_BEHAVIOR_EVENTS {
                    let start = matches!(event, Event::BehaviorStart(_));
                    self.behavior_events.push(BehaviorEvent {
                        tick,
                        t_s,
                        event: if start { "start" } else { "stop" }.to_owned(),
                        behavior: b.to_string(),
                    });
                }
            }
            Event::Fault { kind, .. } => {
                *self.faults.entry(kind.name().to_owned()).or_default() += 1;
                self.fault_events.push(record(), MAX_LISTED_FAULTS);
            }
            Event::HardwareError { .. } | Event::AlertReboot { .. } => {
                self.fault_events.push(record(), MAX_LISTED_FAULTS)
            }
            Event::Reconnected { .. } => {
                self.reconnects += 1;
                self.fault_events.push(record(), MAX_LISTED_FAULTS);
            }
            Event::Overrun { skipped, .. } => {
                self.skipped_by_events += u64::from(skipped);
                self.overrun_events.push(record(), MAX_LISTED_EVENTS);
            }
            Event::EStop { .. } | Event::Reset => self.estop_events.push(record(), MAX_LISTED_EVENTS),
            Event::ShutdownStart { .. } => {
                self.shutdown_start_tick.get_or_insert(tick);
            }
            Event::TorqueOff => {
                self.torque_off_tick.get_or_insert(tick);
            }
            // Reflexes are summarised by the behaviour layer (`RunEnd::layers`).
            Event::Reflex { .. } => {}
        }
    }

    /// The summary, with `end`'s facts and layer reports when the run ended with a `RunEnd`.
    #[must_use]
    pub fn finish(mut self, end: Option<&RunEnd>, recorder: RecorderStats) -> RunSummary {
        if let Some(end) = end {
            let (tick, t_s) = self.last;
            for event in &end.events {
                self.event(tick, t_s, event);
            }
        }
        RunSummary {
            run: self.run,
            ticks: self.ticks,
            duration_s: self.duration_s,
            rate_hz: self.rate_hz,
            dropped_samples: end.map_or(0, |e| e.dropped_samples),
            overruns: end.map_or(self.skipped_by_events, |e| e.overruns),
            failed_reads: self.failed_reads,
            lateness_us: self.lateness.percentiles(),
            phase_us: Phases {
                read: self.phases[0].percentiles(),
                compute: self.phases[1].percentiles(),
                write: self.phases[2].percentiles(),
            },
            faults: self.faults,
            behavior_events: self.behavior_events,
            behavior_event_count: self.behavior_event_count,
            fault_events: self.fault_events,
            reconnects: self.reconnects,
            undelivered: self.undelivered,
            overrun_events: self.overrun_events,
            estop_events: self.estop_events,
            events_lost: self.events_lost,
            shutdown: end.map(|e| ShutdownRecord {
                reason: e.reason.name().to_owned(),
                torque_off: e.torque_off,
                torque_unconfirmed: e.torque_unconfirmed.clone(),
                error: e.error.clone(),
                start_tick: self.shutdown_start_tick,
                torque_off_tick: self.torque_off_tick,
            }),
            recorder,
            layers: end.map(|e| e.layers.clone()).unwrap_or_default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::{Behaviors, ShutdownReason};

    /// Exact nearest-rank percentile: the smallest value with at least `q` of them at or below.
    fn nearest_rank(sorted: &[f64], q: f64) -> f64 {
        let rank = ((q * sorted.len() as f64).ceil() as usize).max(1);
        sorted[rank - 1]
    }

    fn close(hdr: f64, exact: f64) -> bool {
        // 3 significant figures in ns, plus the 1 ns rounding.
        (hdr - exact).abs() <= exact.abs() * 2e-3 + 2e-3
    }

    #[test]
    fn percentiles_match_a_direct_computation() {
        let mut rng = crate::test_rng::XorShift::new(0x9E37_79B9_7F4A_7C15);
        let mut next = || rng.unit();
        let mut b = SummaryBuilder::new();
        let mut lateness = Vec::new();
        let mut compute = Vec::new();
        for tick in 0..5000u64 {
            // Mostly tens of µs with a long tail up to 20 ms.
            let late = if tick % 97 == 0 { 20_000.0 * next() } else { 5.0 + 60.0 * next() };
            let comp = 100.0 + 300.0 * next();
            lateness.push(late);
            compute.push(comp);
            b.sample(&Sample {
                tick,
                t_s: tick as f64 / 1000.0,
                lateness_us: late,
                phase_us: [10.0, comp, 20.0],
                read_ok: true,
                ..Sample::default()
            });
        }
        let s = b.finish(None, RecorderStats::default());
        lateness.sort_by(f64::total_cmp);
        compute.sort_by(f64::total_cmp);
        for (p, exact) in [
            (s.lateness_us.p50, nearest_rank(&lateness, 0.5)),
            (s.lateness_us.p99, nearest_rank(&lateness, 0.99)),
            (s.lateness_us.p99_9, nearest_rank(&lateness, 0.999)),
            (s.phase_us.compute.p50, nearest_rank(&compute, 0.5)),
            (s.phase_us.compute.p99, nearest_rank(&compute, 0.99)),
        ] {
            assert!(close(p, exact), "hdr {p} µs, exact {exact} µs");
        }
        assert_eq!(s.lateness_us.max, *lateness.last().unwrap());
        assert_eq!(s.lateness_us.count, 5000);
        let mean = lateness.iter().sum::<f64>() / 5000.0;
        assert!((s.lateness_us.mean - mean).abs() < 1e-9 * mean);
        assert_eq!(s.phase_us.read.p50, 10.0);
        assert_eq!(s.phase_us.write.max, 20.0);
        assert_eq!(s.ticks, 5000);
        assert_eq!(s.duration_s, 4.999);
    }

    #[test]
    fn negative_and_nan_durations() {
        let mut b = SummaryBuilder::new();
        for late in [-3.0, f64::NAN, 7.5] {
            b.sample(&Sample { lateness_us: late, ..Sample::default() });
        }
        let s = b.finish(None, RecorderStats::default());
        assert_eq!(s.lateness_us.count, 2, "NaN is skipped");
        assert_eq!(s.lateness_us.p50, 0.0, "early counts as 0");
        assert_eq!(s.lateness_us.max, 7.5);
        assert_eq!(s.failed_reads, 3);
    }

    #[test]
    fn empty_run_has_zero_percentiles_and_every_fault_kind() {
        let s = SummaryBuilder::new().finish(None, RecorderStats::default());
        assert_eq!(s.lateness_us, Percentiles::default());
        assert_eq!(s.faults.len(), FaultKind::ALL.len());
        assert!(s.faults.values().all(|&n| n == 0));
        assert!(s.shutdown.is_none());
        assert!(s.run.is_none());
    }

    #[test]
    fn events_are_counted_listed_and_bounded() {
        let mut b = SummaryBuilder::new();
        let mut s = Sample::default();
        s.push_event(Event::BehaviorStart(Behaviors::WALK));
        s.push_event(Event::BehaviorStop(Behaviors(Behaviors::WALK.0 | Behaviors::REFLEX.0)));
        s.push_event(Event::Fault { kind: FaultKind::Timeout, id: Some(3), code: 0, bus: None });
        s.push_event(Event::HardwareError { id: 3, status: 0x20, limp: true });
        s.push_event(Event::EStop { torque_off: false });
        s.push_event(Event::Reset);
        s.push_event(Event::ShutdownStart { reason: ShutdownReason::Signal });
        s.push_event(Event::TorqueOff);
        for hazard in 0..=(crate::tick::MAX_EVENTS - 8) as u16 {
            s.push_event(Event::Reflex { limb: crate::skeleton::Limb::LArm, hazard });
        }
        assert_eq!(s.events_lost, 1);
        b.sample(&s);
        for tick in 1..=1500u64 {
            let mut s = Sample { tick, t_s: tick as f64 * 0.002, ..Sample::default() };
            s.push_event(Event::Overrun { skipped: 1, late_us: 2100.0 });
            b.sample(&s);
        }
        let layers = LayerReports {
            idle_spots_rejected: Some(5),
            injected: Some(BTreeMap::from([("dropped_reply".to_owned(), 3)])),
            ..LayerReports::default()
        };
        let end = RunEnd {
            reason: ShutdownReason::Signal,
            torque_off: true,
            torque_unconfirmed: Vec::new(),
            error: None,
            events: Vec::new(),
            dropped_samples: 2,
            overruns: 1500,
            layers,
        };
        let sum = b.finish(Some(&end), RecorderStats::default());
        assert_eq!(sum.behavior_event_count, 2);
        assert_eq!(sum.behavior_events[1].event, "stop");
        assert_eq!(sum.behavior_events[1].behavior, "walk+reflex");
        assert_eq!(sum.faults["timeout"], 1);
        assert_eq!(sum.fault_events.count, 2);
        assert_eq!(sum.estop_events.count, 2);
        assert_eq!(sum.events_lost, 1);
        assert_eq!(sum.overrun_events.count, 1500);
        assert_eq!(sum.overrun_events.events.len(), MAX_LISTED_EVENTS);
        assert_eq!(sum.overruns, 1500);
        assert_eq!(sum.dropped_samples, 2);
        let shutdown = sum.shutdown.as_ref().unwrap();
        assert_eq!(shutdown.reason, "signal");
        assert_eq!(shutdown.start_tick, Some(0));
        assert_eq!(shutdown.torque_off_tick, Some(0));
        assert_eq!(sum.ticks, 1501);

        let json = serde_json::to_value(&sum).unwrap();
        assert_eq!(json["injected"]["dropped_reply"], 3, "layer reports at the top");
        assert_eq!(json["idle_spots_rejected"], 5);
        assert!(json.get("reflexes").is_none() && json.get("idle").is_none(), "unreported ones left out");
        assert_eq!(json["ticks"], 1501);
        assert_eq!(
            json["fault_events"]["events"][0],
            serde_json::json!({"tick": 0, "t_s": 0.0, "type": "fault", "kind": "timeout", "id": 3, "code": 0})
        );
        assert_eq!(json["estop_events"]["events"][1]["type"], "reset");
        let back: RunSummary = serde_json::from_value(json).unwrap();
        assert_eq!(back.layers, sum.layers);
        assert_eq!(back.fault_events, sum.fault_events);
    }

    #[test]
    fn overruns_fall_back_to_the_events_without_run_end() {
        let mut b = SummaryBuilder::new();
        let mut s = Sample::default();
        s.push_event(Event::Overrun { skipped: 3, late_us: 5000.0 });
        b.sample(&s);
        assert_eq!(b.finish(None, RecorderStats::default()).overruns, 3);
    }
}
