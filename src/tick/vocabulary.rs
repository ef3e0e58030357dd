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
    /// Main motion: holding the rest pose.
    pub const REST: Behaviors = Behaviors(1 << 0);
    /// Main motion: a keyframed clip.
    pub const CLIP: Behaviors = Behaviors(1 << 1);
    /// Main motion: the walk cycle.
    pub const WALK: Behaviors = Behaviors(1 << 2);
    /// Ramping from the measured pose to the first commanded one.
    pub const STARTUP: Behaviors = Behaviors(1 << 3);
    /// The e-stop is latched (holding, or torque off).
    pub const ESTOP: Behaviors = Behaviors(1 << 4);
    /// Ramping to rest after a signal, then torque off.
    pub const SHUTDOWN: Behaviors = Behaviors(1 << 5);
    /// Holding after repeated failed reads (fault policy).
    pub const FAULT_HOLD: Behaviors = Behaviors(1 << 6);
    /// A withdrawal reflex moves at least one limb.
    pub const REFLEX: Behaviors = Behaviors(1 << 7);
    /// The idle layer shifts the weight between the feet.
    pub const WEIGHT_SHIFT: Behaviors = Behaviors(1 << 8);
    /// The idle layer scratches a spot on the upper body.
    pub const SCRATCH: Behaviors = Behaviors(1 << 9);
    /// Main motion: a retargeted motion-capture clip.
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

    /// Whether every flag of `other` is set.
    #[must_use]
    pub const fn contains(self, other: Behaviors) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets the flags of `other`.
    pub fn insert(&mut self, other: Behaviors) {
        self.0 |= other.0;
    }

    /// Clears the flags of `other`.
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
    /// No (complete) reply within the timeout.
    Timeout,
    /// A reply whose CRC did not match.
    Checksum,
    /// A reply that is not a well-formed status packet for the request.
    Malformed,
    /// A reply whose status packet carried an error code.
    Status,
    /// The port vanished (unplugged adapter, closed pty).
    Disconnected,
    /// Another I/O error of the port.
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

    /// The kind's key in the summary's `faults` (e.g. `servo_reset`).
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
    /// The reason as the summary's `shutdown_reason` spells it (e.g. `bus_lost`).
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
    /// A behaviour layer became active.
    BehaviorStart(Behaviors),
    /// A behaviour layer ended.
    BehaviorStop(Behaviors),
    /// A fault; `id` is the servo when known, `code` the status error code for `Status`, the
    /// number of servos found for `Watchdog`, the tracking error in degrees (saturating at
    /// 255) for `Tracking`.
    Fault {
        /// What went wrong.
        kind: FaultKind,
        /// The servo, when one is known.
        id: Option<u8>,
        /// Kind-specific number (see the variant).
        code: u8,
        /// The bus whose transaction failed, on a puppet of several (counted from 0).
        bus: Option<u8>,
    },
    /// The bus answers again after an outage of `outage_ms` (the port was opened anew when
    /// `reopened`); the servos were checked and resume from where they are.
    Reconnected {
        /// How long the bus was lost, milliseconds.
        outage_ms: u32,
        /// Whether the port had to be opened anew.
        reopened: bool,
    },
    /// A servo was rebooted after an Alert (`on_alert = "reboot"`): its `attempt`-th within the
    /// window; `ok` false when the reboot or its start-up failed (it stays limp).
    AlertReboot {
        /// The servo.
        id: u8,
        /// Which reboot of this servo within the window (1-based).
        attempt: u8,
        /// Whether the reboot and its start-up succeeded.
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
        /// How late this cycle started, microseconds.
        late_us: f64,
    },
    /// The e-stop latched.
    EStop {
        /// Torque went off (`estop = "torque_off"`) rather than holding the pose.
        torque_off: bool,
    },
    /// A latched e-stop or limp servos were cleared; the puppet ramps on from where it is.
    Reset,
    /// The ramp to rest began.
    ShutdownStart {
        /// Why the run is ending.
        reason: ShutdownReason,
    },
    /// Torque went off on every servo (the run is finished).
    TorqueOff,
    /// A reflex of `limb` started, from hazard number `hazard`.
    Reflex {
        /// The withdrawing limb.
        limb: Limb,
        /// The hazard's id within the run (saturating at 65535).
        hazard: u16,
    },
}
