//! What a tick reports: the behaviours active in a cycle ([`Behaviors`]), what happened in it
//! ([`Event`], with the fault kinds of [`FaultKind`]) and why a run ended ([`ShutdownReason`]).
//! The tick and the loop around it speak these; the recorder writes them.

use std::fmt;

use crate::skeleton::Limb;

/// Most events one cycle can carry; further ones are counted in the sample's `events_lost`.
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
    /// A reflex of `limb` started, from hazard number `hazard`.
    Reflex {
        limb: Limb,
        hazard: u16,
    },
}
