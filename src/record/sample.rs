//! What the control loop sends the recorder: one [`Sample`] per executed cycle (fixed-size, so
//! sending it never allocates), bracketed by a [`RunInfo`] and a [`RunEnd`].

use std::fmt;

/// Most servos one run can record (the config rejects more).
pub const MAX_SERVOS: usize = 64;
/// Most events one cycle can carry; further ones are counted in [`Sample::events_lost`].
pub const MAX_EVENTS: usize = 16;

/// Behaviour layers active in a cycle, as bit flags (the `behaviors` column joins their names
/// with `+`, e.g. `walk+reflex`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Behaviors(pub u32);

impl Behaviors {
    pub const REST: Behaviors = Behaviors(1 << 0);
    pub const CLIP: Behaviors = Behaviors(1 << 1);
    pub const WALK: Behaviors = Behaviors(1 << 2);
    /// Ramping from the measured pose to the first commanded one.
    pub const STARTUP: Behaviors = Behaviors(1 << 3);
    pub const ESTOP: Behaviors = Behaviors(1 << 4);
    /// Ramping to rest after a signal, then torque off.
    pub const SHUTDOWN: Behaviors = Behaviors(1 << 5);
    /// Holding after repeated failed reads (fault policy).
    pub const FAULT_HOLD: Behaviors = Behaviors(1 << 6);
    pub const REFLEX: Behaviors = Behaviors(1 << 7);
    pub const WEIGHT_SHIFT: Behaviors = Behaviors(1 << 8);
    pub const SCRATCH: Behaviors = Behaviors(1 << 9);
    pub const MOCAP: Behaviors = Behaviors(1 << 10);

    const NAMES: [(Behaviors, &'static str); 11] = [
        (Behaviors::REST, "rest"),
        (Behaviors::CLIP, "clip"),
        (Behaviors::WALK, "walk"),
        (Behaviors::MOCAP, "mocap"),
        (Behaviors::STARTUP, "startup"),
        (Behaviors::WEIGHT_SHIFT, "weight_shift"),
        (Behaviors::SCRATCH, "scratch"),
        (Behaviors::REFLEX, "reflex"),
        (Behaviors::FAULT_HOLD, "fault_hold"),
        (Behaviors::ESTOP, "estop"),
        (Behaviors::SHUTDOWN, "shutdown"),
    ];

    #[must_use]
    pub const fn contains(self, other: Behaviors) -> bool {
        self.0 & other.0 == other.0
    }

    pub fn insert(&mut self, other: Behaviors) {
        self.0 |= other.0;
    }

    pub fn remove(&mut self, other: Behaviors) {
        self.0 &= !other.0;
    }

    /// The name of a single flag.
    #[must_use]
    pub fn name(self) -> &'static str {
        Behaviors::NAMES.iter().find(|(b, _)| *b == self).map_or("?", |(_, n)| n)
    }

    /// Each flag set, in a fixed order.
    pub fn iter(self) -> impl Iterator<Item = Behaviors> {
        Behaviors::NAMES.iter().map(|(b, _)| *b).filter(move |b| self.contains(*b))
    }
}

impl fmt::Display for Behaviors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for b in self.iter() {
            if !first {
                f.write_str("+")?;
            }
            f.write_str(b.name())?;
            first = false;
        }
        Ok(())
    }
}

/// Kinds of fault, counted by kind in the summary. The first six are failed bus transactions
/// (each failed attempt counts, retries included; a port that is gone counts once until a
/// transaction succeeds again); the others are what the servos were found doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    Timeout,
    Checksum,
    Malformed,
    Status,
    /// The port vanished (unplugged adapter, closed pty).
    Disconnected,
    Io,
    /// A servo's status carried the Alert bit.
    Alert,
    /// Servos found with their Bus Watchdog expired (they ignore goals until it is cleared).
    Watchdog,
    /// A servo found with its RAM settings lost (torque off, Bus Watchdog 0): it rebooted or
    /// lost power.
    ServoReset,
    /// A servo with torque on that stopped following its goals, with nothing else found wrong.
    Tracking,
}

impl FaultKind {
    /// Every kind, in the order of the summary.
    pub const ALL: [FaultKind; 10] = [
        FaultKind::Timeout,
        FaultKind::Checksum,
        FaultKind::Malformed,
        FaultKind::Status,
        FaultKind::Disconnected,
        FaultKind::Io,
        FaultKind::Alert,
        FaultKind::Watchdog,
        FaultKind::ServoReset,
        FaultKind::Tracking,
    ];

    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::Timeout => "timeout",
            FaultKind::Checksum => "checksum",
            FaultKind::Malformed => "malformed",
            FaultKind::Status => "status",
            FaultKind::Disconnected => "disconnected",
            FaultKind::Io => "io",
            FaultKind::Alert => "alert",
            FaultKind::Watchdog => "watchdog",
            FaultKind::ServoReset => "servo_reset",
            FaultKind::Tracking => "tracking",
        }
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShutdownReason {
    /// The duration elapsed.
    Completed,
    /// SIGINT or SIGTERM.
    Signal,
    /// A second signal: torque off at once.
    SecondSignal,
    /// The fault policy stopped the run.
    Fault,
    /// `ctl` asked for it.
    Requested,
    /// The bus stayed lost past `reconnect_timeout_s` (or was still lost when the run ended).
    BusLost,
    /// Start-up failed (the summary holds the error).
    StartupFailed,
}

impl ShutdownReason {
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            ShutdownReason::Completed => "completed",
            ShutdownReason::Signal => "signal",
            ShutdownReason::SecondSignal => "second_signal",
            ShutdownReason::Fault => "fault",
            ShutdownReason::Requested => "requested",
            ShutdownReason::BusLost => "bus_lost",
            ShutdownReason::StartupFailed => "startup_failed",
        }
    }

    /// Whether a run ending this way did what was asked (exit status 0).
    #[must_use]
    pub const fn is_success(self) -> bool {
        matches!(
            self,
            ShutdownReason::Completed
                | ShutdownReason::Signal
                | ShutdownReason::SecondSignal
                | ShutdownReason::Requested
        )
    }
}

/// Something that happened in a cycle. Plain data, no heap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    BehaviorStart(Behaviors),
    BehaviorStop(Behaviors),
    /// A fault; `id` is the servo when known, `code` the status error code for `Status`, the
    /// number of servos found for `Watchdog`, the tracking error in degrees (saturating at
    /// 255) for `Tracking`.
    Fault {
        kind: FaultKind,
        id: Option<u8>,
        code: u8,
    },
    /// The bus answers again after an outage of `outage_ms` (the port was opened anew when
    /// `reopened`); the servos were checked and resume from where they are.
    Reconnected {
        outage_ms: u32,
        reopened: bool,
    },
    /// A servo was rebooted after an Alert (`on_alert = "reboot"`): its `attempt`-th within the
    /// window; `ok` false when the reboot or its start-up failed (it stays limp).
    AlertReboot {
        id: u8,
        attempt: u8,
        ok: bool,
    },
    /// A servo's Hardware Error Status after an Alert, and what the policy did.
    HardwareError {
        id: u8,
        status: u8,
        limp: bool,
    },
    /// Cycles skipped because this one started late.
    Overrun {
        skipped: u32,
        late_us: f64,
    },
    EStop {
        torque_off: bool,
    },
    Reset,
    ShutdownStart {
        reason: ShutdownReason,
    },
    TorqueOff,
    /// A reflex started: limb index (0 l_arm, 1 r_arm, 2 l_leg, 3 r_leg) and hazard index.
    Reflex {
        limb: u8,
        hazard: u16,
    },
}

/// One executed control cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Executed cycles so far, from 0; never skips.
    pub tick: u64,
    /// The cycle's scheduled time since the start of the run, seconds (an overrun shows as a gap).
    pub t_s: f64,
    /// How late the cycle started, µs.
    pub lateness_us: f64,
    /// Number of servos; the arrays below are valid up to it, in config order.
    pub n_servos: u16,
    /// Commanded joint angle per servo axis, radians.
    pub commanded_rad: [f64; MAX_SERVOS],
    /// Goal written per servo (ticks); `None` when the servo got no goal (torque off, e-stop).
    pub goal: [Option<i32>; MAX_SERVOS],
    /// Whether this cycle's goals went out on the bus: `Some(false)` when the write failed or was
    /// not attempted (the bus is lost), `None` when there were no goals to send.
    pub delivered: Option<bool>,
    /// Present Position per servo (ticks): the last good reading.
    pub present: [i32; MAX_SERVOS],
    /// Whether this cycle's read succeeded (false: `present` holds older values).
    pub read_ok: bool,
    pub behaviors: Behaviors,
    /// Smallest signed distance from the body to any hazard, metres (infinite without hazards).
    pub min_hazard_distance_m: f64,
    /// The humanoid root's translation in the world, metres: where the controller placed the
    /// pelvis this tick (over the planted feet during a weight shift, where a travelling mocap
    /// clip takes it; zero when it stays put).
    pub root_m: [f64; 3],
    /// Time spent reading, computing and writing, µs (from the loop's clock).
    pub phase_us: [f64; 3],
    pub events: [Option<Event>; MAX_EVENTS],
    /// Events that did not fit.
    pub events_lost: u16,
}

impl Default for Sample {
    fn default() -> Self {
        Sample {
            tick: 0,
            t_s: 0.0,
            lateness_us: 0.0,
            n_servos: 0,
            commanded_rad: [0.0; MAX_SERVOS],
            goal: [None; MAX_SERVOS],
            delivered: None,
            present: [0; MAX_SERVOS],
            read_ok: false,
            behaviors: Behaviors::default(),
            min_hazard_distance_m: f64::INFINITY,
            root_m: [0.0; 3],
            phase_us: [0.0; 3],
            events: [None; MAX_EVENTS],
            events_lost: 0,
        }
    }
}

impl Sample {
    /// Adds an event, or counts it lost when the cycle's slots are full.
    pub fn push_event(&mut self, event: Event) {
        match self.events.iter_mut().find(|e| e.is_none()) {
            Some(slot) => *slot = Some(event),
            None => self.events_lost = self.events_lost.saturating_add(1),
        }
    }

    /// The events of this cycle.
    pub fn events(&self) -> impl Iterator<Item = &Event> {
        self.events.iter().flatten()
    }
}

/// Static facts of a run, sent once before the first sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    pub puppet: String,
    pub scenario: String,
    pub rate_hz: f64,
    pub seed: u64,
    /// `sim`, `sim-pty` or `hardware`.
    pub backend: String,
    /// Whether times come from the simulated clock (`--fast`).
    pub simulated_clock: bool,
    /// Servo IDs in config order.
    pub servo_ids: Vec<u8>,
    /// Name of each servo's commanded-angle column, in config order: `<joint>_<k>` with k the
    /// servo's place among its joint's servos (e.g. `l_shoulder_0`).
    pub axis_names: Vec<String>,
    /// Canonical joint name of each servo, in config order.
    pub joints: Vec<String>,
}

/// Sent once after the last sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    pub reason: ShutdownReason,
    /// Whether torque was confirmed off at the end, on every servo.
    pub torque_off: bool,
    /// Servos whose torque could not be confirmed off.
    pub torque_unconfirmed: Vec<u8>,
    /// Why the run could not start, for `startup_failed`.
    pub error: Option<String>,
    /// Samples the loop could not hand to the recorder (channel full).
    pub dropped_samples: u64,
    /// Cycles skipped by overruns.
    pub overruns: u64,
    /// Events after the last sample (faults while turning torque off, or of a failed start-up),
    /// counted with the last sample's tick.
    pub events: Vec<Event>,
    /// What the layers above the loop report, for `summary.json` (`reflexes`, `idle`, …).
    pub layers: super::summary::LayerReports,
}

/// A message to the recorder thread. Samples travel by value: a bounded channel's slots are
/// allocated once, so sending one never touches the heap.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Record {
    Start(Box<RunInfo>),
    Sample(Sample),
    End(Box<RunEnd>),
}
