//! Fault injection: a spec string, its parser, and the seeded injector the bus consults.
//!
//! Spec: a comma-separated list, e.g. `timeout=0.02,crc=0.01,garbage=0.01,alert=5@3s,
//! disconnect=4s..5s`:
//!
//! - `timeout=P` drops a reply with probability P (the client times out);
//! - `crc=P` corrupts a reply's CRC with probability P;
//! - `garbage=P` puts 1–16 random bytes on the line before a reply with probability P;
//! - `alert=ID@T` makes servo ID raise an overload (Hardware Error Status bit 5) at time T: its
//!   torque goes off (Shutdown includes overload by default), its status packets carry the
//!   Alert bit, and only a Reboot clears it;
//! - `disconnect=A..B` removes the bus between A and B (the port fails, then works again);
//! - `unplug=A..B` unplugs the adapter between A and B: the port in use dies for good (every
//!   call fails as a vanished device does, ENODEV), a new one cannot be opened before B, and the
//!   servos hear nothing meanwhile (their Bus Watchdogs run out);
//! - `reboot=ID@T` makes servo ID reboot by itself at T (a brown-out): torque off, RAM items
//!   (Bus Watchdog, Profile Velocity, Goal Position…) back to their defaults;
//! - `stall=A..B` freezes the host from A to B, as SIGSTOP/SIGCONT would: its first write at
//!   or after A goes out at B, so nothing reaches the servos in between.
//!
//! Times are `3s`, `250ms`, `500us` or plain seconds (`1.5`). `alert`, `reboot`, `disconnect`,
//! `unplug` and `stall` may be given several times. Decisions come from a ChaCha8 generator
//! seeded from the sim config, three draws per reply, so a seed and the same traffic give the
//! same faults; a reply suffers at most one of them (drop before garbage before CRC), so every
//! injected fault is one thing a client can see.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Parsed fault spec.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSpec {
    /// Probability of dropping a reply.
    pub timeout: f64,
    /// Probability of corrupting a reply's CRC.
    pub crc: f64,
    /// Probability of junk bytes before a reply.
    pub garbage: f64,
    pub alerts: Vec<ScheduledAlert>,
    pub disconnects: Vec<DisconnectWindow>,
    /// `reboot=ID@T`.
    pub reboots: Vec<ScheduledAlert>,
    pub unplugs: Vec<DisconnectWindow>,
    pub stalls: Vec<DisconnectWindow>,
}

/// `alert=ID@T` (and `reboot=ID@T`): something happens to servo `id` at `at`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScheduledAlert {
    pub id: u8,
    pub at: Duration,
}

/// `disconnect=A..B` (and `unplug`, `stall`): the fault lasts for `start <= t < end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DisconnectWindow {
    pub start: Duration,
    pub end: Duration,
}

/// What is wrong with a fault spec, naming the offending item.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FaultSpecError {
    #[error("fault `{item}`: expected NAME=VALUE")]
    MissingValue { item: String },
    #[error(
        "fault `{item}`: unknown fault `{name}` (known: timeout, crc, garbage, alert, reboot, disconnect, unplug, stall)"
    )]
    UnknownFault { item: String, name: String },
    #[error("fault `{item}`: `{text}` is not a probability")]
    BadProbability { item: String, text: String },
    #[error("fault `{item}`: probability {value} is outside 0..=1")]
    ProbabilityOutOfRange { item: String, value: f64 },
    #[error("fault `{item}`: `{name}` is given twice")]
    Repeated { item: String, name: String },
    #[error("fault `{item}`: `{text}` is not a time (use 3s, 250ms, 500us or plain seconds)")]
    BadTime { item: String, text: String },
    #[error("fault `{item}`: expected {name}=ID@TIME, e.g. {name}=5@3s")]
    BadAlert { item: String, name: String },
    #[error("fault `{item}`: `{text}` is not a servo id 0..=252")]
    BadId { item: String, text: String },
    #[error("fault `{item}`: expected {name}=START..END, e.g. {name}=4s..5s")]
    BadWindow { item: String, name: String },
    #[error("fault `{item}`: window ends at {end:?}, not after its start {start:?}")]
    EmptyWindow { item: String, start: Duration, end: Duration },
}

impl FaultSpec {
    /// No faults.
    #[must_use]
    pub fn none() -> FaultSpec {
        FaultSpec::default()
    }

    /// Whether this spec injects nothing.
    #[must_use]
    pub fn is_none(&self) -> bool {
        *self == FaultSpec::none()
    }

    /// Parses a spec; the empty string is no faults.
    pub fn parse(spec: &str) -> Result<FaultSpec, FaultSpecError> {
        let mut out = FaultSpec::none();
        let mut seen: Vec<&str> = Vec::new();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let owned = || item.to_string();
            let (name, value) = item
                .split_once('=')
                .map(|(n, v)| (n.trim(), v.trim()))
                .ok_or_else(|| FaultSpecError::MissingValue { item: owned() })?;
            match name {
                "timeout" | "crc" | "garbage" => {
                    if seen.contains(&name) {
                        return Err(FaultSpecError::Repeated { item: owned(), name: name.to_string() });
                    }
                    seen.push(name);
                    let p = parse_probability(item, value)?;
                    match name {
                        "timeout" => out.timeout = p,
                        "crc" => out.crc = p,
                        _ => out.garbage = p,
                    }
                }
                "alert" | "reboot" => {
                    let (id, at) = value
                        .split_once('@')
                        .ok_or_else(|| FaultSpecError::BadAlert { item: owned(), name: name.to_string() })?;
                    let id = id.trim();
                    let id = id
                        .parse::<u8>()
                        .ok()
                        .filter(|&id| id <= 252)
                        .ok_or_else(|| FaultSpecError::BadId { item: owned(), text: id.to_string() })?;
                    let at = parse_time_in(item, at.trim())?;
                    let list = if name == "alert" { &mut out.alerts } else { &mut out.reboots };
                    list.push(ScheduledAlert { id, at });
                }
                "disconnect" | "unplug" | "stall" => {
                    let (start, end) = value
                        .split_once("..")
                        .ok_or_else(|| FaultSpecError::BadWindow { item: owned(), name: name.to_string() })?;
                    let start = parse_time_in(item, start.trim())?;
                    let end = parse_time_in(item, end.trim())?;
                    if end <= start {
                        return Err(FaultSpecError::EmptyWindow { item: owned(), start, end });
                    }
                    let list = match name {
                        "disconnect" => &mut out.disconnects,
                        "unplug" => &mut out.unplugs,
                        _ => &mut out.stalls,
                    };
                    list.push(DisconnectWindow { start, end });
                }
                _ => {
                    return Err(FaultSpecError::UnknownFault { item: owned(), name: name.to_string() });
                }
            }
        }
        Ok(out)
    }
}

impl FromStr for FaultSpec {
    type Err = FaultSpecError;

    fn from_str(s: &str) -> Result<FaultSpec, FaultSpecError> {
        FaultSpec::parse(s)
    }
}

impl fmt::Display for FaultSpec {
    /// The spec in the form [`FaultSpec::parse`] reads (times in seconds).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut items = Vec::new();
        for (name, p) in [("timeout", self.timeout), ("crc", self.crc), ("garbage", self.garbage)] {
            if p > 0.0 {
                items.push(format!("{name}={p}"));
            }
        }
        for alert in &self.alerts {
            items.push(format!("alert={}@{}s", alert.id, alert.at.as_secs_f64()));
        }
        for reboot in &self.reboots {
            items.push(format!("reboot={}@{}s", reboot.id, reboot.at.as_secs_f64()));
        }
        for (name, windows) in
            [("disconnect", &self.disconnects), ("unplug", &self.unplugs), ("stall", &self.stalls)]
        {
            for w in windows {
                items.push(format!("{name}={}s..{}s", w.start.as_secs_f64(), w.end.as_secs_f64()));
            }
        }
        f.write_str(&items.join(","))
    }
}

fn parse_probability(item: &str, text: &str) -> Result<f64, FaultSpecError> {
    let value: f64 = text
        .parse()
        .map_err(|_| FaultSpecError::BadProbability { item: item.to_string(), text: text.to_string() })?;
    if !(0.0..=1.0).contains(&value) {
        return Err(FaultSpecError::ProbabilityOutOfRange { item: item.to_string(), value });
    }
    Ok(value)
}

fn parse_time_in(item: &str, text: &str) -> Result<Duration, FaultSpecError> {
    parse_time(text).ok_or_else(|| FaultSpecError::BadTime { item: item.to_string(), text: text.to_string() })
}

/// Parses `3s`, `250ms`, `500us` or plain seconds (`1.5`).
#[must_use]
pub fn parse_time(text: &str) -> Option<Duration> {
    let text = text.trim();
    let (number, scale) = if let Some(n) = text.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = text.strip_suffix("us") {
        (n, 1e-6)
    } else if let Some(n) = text.strip_suffix('s') {
        (n, 1.0)
    } else {
        (text, 1.0)
    };
    let value: f64 = number.trim().parse().ok()?;
    if !value.is_finite() || value < 0.0 {
        return None;
    }
    Duration::try_from_secs_f64(value * scale).ok()
}

/// One injected fault, as logged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultEvent {
    pub at: Duration,
    pub kind: FaultKind,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// The reply from `id` (0xFE for a Fast Sync/Bulk Read reply) was dropped.
    DroppedReply {
        id: u8,
    },
    /// The reply from `id` went out with a wrong CRC.
    CorruptedCrc {
        id: u8,
    },
    /// `len` junk bytes went out before the reply from `id`.
    Garbage {
        id: u8,
        len: usize,
    },
    /// Servo `id` raised an overload; `applied` is false when no servo had that id.
    Alert {
        id: u8,
        applied: bool,
    },
    DisconnectStarted,
    DisconnectEnded,
    /// Servo `id` rebooted by itself; `applied` is false when no servo had that id.
    Reboot {
        id: u8,
        applied: bool,
    },
    /// The adapter was unplugged (the port in use died) …
    Unplugged,
    /// … and can be opened again.
    Replugged,
    /// The host froze for `duration` (its first write at the window's start went out at its end).
    Stall {
        duration: Duration,
    },
}

impl FaultKind {
    /// The name an injection log counts this kind under.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::DroppedReply { .. } => "dropped_reply",
            FaultKind::CorruptedCrc { .. } => "corrupted_crc",
            FaultKind::Garbage { .. } => "garbage",
            FaultKind::Alert { .. } => "alert",
            FaultKind::DisconnectStarted => "disconnect",
            FaultKind::DisconnectEnded => "disconnect_ended",
            FaultKind::Reboot { .. } => "reboot",
            FaultKind::Unplugged => "unplug",
            FaultKind::Replugged => "replug",
            FaultKind::Stall { .. } => "stall",
        }
    }
}

/// How many faults of each kind an injection log holds, by [`FaultKind::name`].
#[must_use]
pub fn injected_counts(events: &[FaultEvent]) -> std::collections::BTreeMap<&'static str, u64> {
    let mut counts = std::collections::BTreeMap::new();
    for e in events {
        *counts.entry(e.kind.name()).or_insert(0) += 1;
    }
    counts
}

/// What happens to one reply.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(crate) struct ReplyFate {
    pub drop: bool,
    pub garbage: Option<Vec<u8>>,
    pub corrupt_crc: bool,
}

/// A scheduled fault that fell due.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Due {
    Alert { id: u8 },
    Reboot { id: u8 },
    DisconnectStart,
    DisconnectEnd,
    UnplugStart,
    UnplugEnd,
}

/// The injector inside a [`crate::Sim`].
#[derive(Clone, Debug)]
pub(crate) struct FaultInjector {
    rng: ChaCha8Rng,
    drop_p: f64,
    crc_p: f64,
    garbage_p: f64,
    /// (time ns, what), sorted by time; `next` indexes the first not yet due.
    schedule: Vec<(u64, Due)>,
    next: usize,
    windows: Vec<(u64, u64)>,
    unplug_windows: Vec<(u64, u64)>,
    /// Stall windows, and how many (from the first) have been served.
    stalls: Vec<(u64, u64)>,
    stalls_served: usize,
    /// Unplugs so far: a port opened before the latest one is dead.
    unplug_generation: u64,
    manual_disconnect: bool,
    events: Vec<FaultEvent>,
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl FaultInjector {
    pub(crate) fn new(spec: &FaultSpec, seed: u64) -> FaultInjector {
        let mut schedule: Vec<(u64, Due)> =
            spec.alerts.iter().map(|a| (ns(a.at), Due::Alert { id: a.id })).collect();
        schedule.extend(spec.reboots.iter().map(|r| (ns(r.at), Due::Reboot { id: r.id })));
        for w in &spec.disconnects {
            schedule.push((ns(w.start), Due::DisconnectStart));
            schedule.push((ns(w.end), Due::DisconnectEnd));
        }
        for w in &spec.unplugs {
            schedule.push((ns(w.start), Due::UnplugStart));
            schedule.push((ns(w.end), Due::UnplugEnd));
        }
        let mut stalls: Vec<(u64, u64)> = spec.stalls.iter().map(|w| (ns(w.start), ns(w.end))).collect();
        stalls.sort_unstable();
        // A stable sort: faults due at the same time keep the spec's order.
        schedule.sort_by_key(|&(t, _)| t);
        FaultInjector {
            rng: ChaCha8Rng::seed_from_u64(seed),
            drop_p: spec.timeout,
            crc_p: spec.crc,
            garbage_p: spec.garbage,
            schedule,
            next: 0,
            windows: spec.disconnects.iter().map(|w| (ns(w.start), ns(w.end))).collect(),
            unplug_windows: spec.unplugs.iter().map(|w| (ns(w.start), ns(w.end))).collect(),
            stalls,
            stalls_served: 0,
            unplug_generation: 0,
            manual_disconnect: false,
            events: Vec::new(),
        }
    }

    /// Time of the next scheduled fault.
    pub(crate) fn next_due(&self) -> Option<u64> {
        self.schedule.get(self.next).map(|&(t, _)| t)
    }

    /// The next scheduled fault if it is due by `t_ns`.
    pub(crate) fn pop_due(&mut self, t_ns: u64) -> Option<(u64, Due)> {
        let &(at, due) = self.schedule.get(self.next)?;
        if at > t_ns {
            return None;
        }
        self.next += 1;
        Some((at, due))
    }

    pub(crate) fn disconnected(&self, t_ns: u64) -> bool {
        let within = |w: &[(u64, u64)]| w.iter().any(|&(start, end)| start <= t_ns && t_ns < end);
        self.manual_disconnect || within(&self.windows) || within(&self.unplug_windows)
    }

    /// Whether the adapter is unplugged at `t_ns` (no port can be opened).
    pub(crate) fn unplugged(&self, t_ns: u64) -> bool {
        self.unplug_windows.iter().any(|&(start, end)| start <= t_ns && t_ns < end)
    }

    pub(crate) fn unplug_generation(&self) -> u64 {
        self.unplug_generation
    }

    pub(crate) fn note_unplug(&mut self) {
        self.unplug_generation += 1;
    }

    /// A host write at `t_ns` inside a stall window not served yet: the window's end, where the
    /// write really goes out. Each window is served once (windows the host slept through are
    /// skipped: a host that was not writing did not notice its freeze).
    pub(crate) fn take_stall(&mut self, t_ns: u64) -> Option<u64> {
        while let Some(&(start, end)) = self.stalls.get(self.stalls_served) {
            if t_ns < start {
                return None;
            }
            self.stalls_served += 1;
            if t_ns < end {
                self.log(start, FaultKind::Stall { duration: Duration::from_nanos(end - start) });
                return Some(end);
            }
        }
        None
    }

    pub(crate) fn set_manual_disconnect(&mut self, on: bool) {
        self.manual_disconnect = on;
    }

    pub(crate) fn set_probabilities(&mut self, drop: f64, crc: f64, garbage: f64) {
        self.drop_p = drop.clamp(0.0, 1.0);
        self.crc_p = crc.clamp(0.0, 1.0);
        self.garbage_p = garbage.clamp(0.0, 1.0);
    }

    pub(crate) fn probabilities(&self) -> (f64, f64, f64) {
        (self.drop_p, self.crc_p, self.garbage_p)
    }

    /// Decides the fate of the next reply: three draws, always, in a fixed order; at most one
    /// fault (drop, else garbage, else a bad CRC), so each injected fault is one a client sees.
    pub(crate) fn decide(&mut self) -> ReplyFate {
        let (r_drop, r_garbage, r_crc): (f64, f64, f64) =
            (self.rng.random(), self.rng.random(), self.rng.random());
        if r_drop < self.drop_p {
            return ReplyFate { drop: true, ..ReplyFate::default() };
        }
        if r_garbage < self.garbage_p {
            let len = self.rng.random_range(1..=16);
            let garbage = (0..len).map(|_| self.rng.random::<u8>()).collect();
            return ReplyFate { garbage: Some(garbage), ..ReplyFate::default() };
        }
        ReplyFate { corrupt_crc: r_crc < self.crc_p, ..ReplyFate::default() }
    }

    pub(crate) fn log(&mut self, at_ns: u64, kind: FaultKind) {
        self.events.push(FaultEvent { at: Duration::from_nanos(at_ns), kind });
    }

    pub(crate) fn events(&self) -> &[FaultEvent] {
        &self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_example() {
        let spec =
            FaultSpec::parse("timeout=0.02,crc=0.01,garbage=0.01,alert=5@3s,disconnect=4s..5s").unwrap();
        assert_eq!(spec.timeout, 0.02);
        assert_eq!(spec.crc, 0.01);
        assert_eq!(spec.garbage, 0.01);
        assert_eq!(spec.alerts, [ScheduledAlert { id: 5, at: Duration::from_secs(3) }]);
        assert_eq!(
            spec.disconnects,
            [DisconnectWindow { start: Duration::from_secs(4), end: Duration::from_secs(5) }]
        );
        assert_eq!(FaultSpec::parse(&spec.to_string()).unwrap(), spec);
    }

    #[test]
    fn times_accept_suffixes_and_plain_seconds() {
        assert_eq!(parse_time("3s"), Some(Duration::from_secs(3)));
        assert_eq!(parse_time("250ms"), Some(Duration::from_millis(250)));
        assert_eq!(parse_time("500us"), Some(Duration::from_micros(500)));
        assert_eq!(parse_time("1.5"), Some(Duration::from_millis(1500)));
        assert_eq!(parse_time("-1"), None);
        assert_eq!(parse_time("soon"), None);
    }

    #[test]
    fn errors_name_the_offending_item() {
        let cases = [
            ("timeout", "fault `timeout`: expected NAME=VALUE"),
            ("crc=2", "fault `crc=2`: probability 2 is outside 0..=1"),
            ("crc=lots", "fault `crc=lots`: `lots` is not a probability"),
            ("flood=0.1", "fault `flood=0.1`: unknown fault `flood`"),
            ("alert=300@1s", "fault `alert=300@1s`: `300` is not a servo id 0..=252"),
            ("alert=5", "fault `alert=5`: expected alert=ID@TIME, e.g. alert=5@3s"),
            ("reboot=5", "fault `reboot=5`: expected reboot=ID@TIME, e.g. reboot=5@3s"),
            ("unplug=4s", "fault `unplug=4s`: expected unplug=START..END"),
            ("stall=2s..1s", "fault `stall=2s..1s`: window ends at 1s"),
            ("alert=5@later", "fault `alert=5@later`: `later` is not a time"),
            ("disconnect=4s", "fault `disconnect=4s`: expected disconnect=START..END"),
            ("disconnect=5s..4s", "fault `disconnect=5s..4s`: window ends at 4s"),
            ("crc=0.1,crc=0.2", "fault `crc=0.2`: `crc` is given twice"),
        ];
        for (spec, start) in cases {
            let message = FaultSpec::parse(spec).unwrap_err().to_string();
            assert!(
                message.starts_with(start),
                "{spec}: got `{message}`, expected it to start with `{start}`"
            );
        }
        assert!(FaultSpec::parse("").unwrap().is_none());
        assert!(FaultSpec::parse(" , ").unwrap().is_none());
    }

    #[test]
    fn decisions_are_reproducible_for_a_seed() {
        let spec = FaultSpec::parse("timeout=0.3,crc=0.3,garbage=0.3").unwrap();
        let fates = |seed| {
            let mut injector = FaultInjector::new(&spec, seed);
            (0..200).map(|_| injector.decide()).collect::<Vec<_>>()
        };
        assert_eq!(fates(7), fates(7));
        assert_ne!(fates(7), fates(8));
        let drops = fates(7).iter().filter(|f| f.drop).count();
        assert!((30..=90).contains(&drops), "{drops} drops of 200 at p = 0.3");
    }

    #[test]
    fn every_kind_round_trips_through_its_text() {
        let text = "timeout=0.1,crc=0.2,garbage=0.05,alert=5@3s,reboot=7@2.5s,disconnect=4s..5s,\
                    unplug=6s..7s,stall=1s..1.5s,stall=8s..8.25s";
        let spec = FaultSpec::parse(text).unwrap();
        assert_eq!(spec.reboots, [ScheduledAlert { id: 7, at: Duration::from_millis(2500) }]);
        assert_eq!(spec.unplugs.len(), 1);
        assert_eq!(spec.stalls.len(), 2);
        assert_eq!(FaultSpec::parse(&spec.to_string()).unwrap(), spec);
    }

    #[test]
    fn a_reply_suffers_at_most_one_fault() {
        let spec = FaultSpec::parse("timeout=0.5,crc=0.5,garbage=0.5").unwrap();
        let mut injector = FaultInjector::new(&spec, 3);
        let fates: Vec<ReplyFate> = (0..2000).map(|_| injector.decide()).collect();
        for f in &fates {
            let n = usize::from(f.drop) + usize::from(f.garbage.is_some()) + usize::from(f.corrupt_crc);
            assert!(n <= 1, "{f:?}");
        }
        // Drop first (p = 0.5), then garbage (0.25 of all), then CRC (0.125).
        let crcs = fates.iter().filter(|f| f.corrupt_crc).count();
        assert!((170..=330).contains(&crcs), "{crcs} bad CRCs of 2000");
    }

    #[test]
    fn stalls_are_served_once_each_and_skipped_when_slept_through() {
        let spec = FaultSpec::parse("stall=1s..2s,stall=3s..4s,stall=5s..6s").unwrap();
        let mut injector = FaultInjector::new(&spec, 0);
        let s = 1_000_000_000;
        assert_eq!(injector.take_stall(s / 2), None);
        assert_eq!(injector.take_stall(s + 1), Some(2 * s));
        assert_eq!(injector.take_stall(2 * s), None);
        // The host did not write in 3..4 s: that stall went unnoticed.
        assert_eq!(injector.take_stall(5 * s), Some(6 * s));
        assert_eq!(injector.events().len(), 2);
    }

    #[test]
    fn schedule_comes_due_in_time_order() {
        let spec = FaultSpec::parse("disconnect=4s..5s,alert=5@3s").unwrap();
        let mut injector = FaultInjector::new(&spec, 0);
        assert_eq!(injector.next_due(), Some(3_000_000_000));
        assert_eq!(injector.pop_due(2_999_999_999), None);
        assert_eq!(injector.pop_due(10_000_000_000), Some((3_000_000_000, Due::Alert { id: 5 })));
        assert_eq!(injector.pop_due(10_000_000_000), Some((4_000_000_000, Due::DisconnectStart)));
        assert!(injector.disconnected(4_500_000_000));
        assert!(!injector.disconnected(5_000_000_000));
    }
}
