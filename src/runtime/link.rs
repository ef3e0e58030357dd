//! The loop's bus: every transaction goes through [`Link`], which turns each failure into a fault
//! event of its kind, so the run's fault counts are exact — start-up and recovery retries
//! included, each failed attempt once.
//!
//! A port that has vanished fails every transaction until it is reopened; that is one
//! `disconnected` fault, not one per attempt: the count restarts only after a transaction
//! succeeds. A ping nobody answers is a `timeout`. On a puppet of several buses each port's
//! failures are faults of their own, and the link is gone only when every port is.

use std::collections::VecDeque;
use std::time::Duration;

use crate::record::sample::Sample;

use crate::servo::bus::{Bus, BusError, ErrorKind, Reading, ServoInfo};
use crate::servo::reg::Register;
use crate::tick::{Event, FaultKind};

/// Events kept for the next samples; beyond this they are counted lost.
const QUEUE: usize = 512;

/// The fault kind of a bus error.
#[must_use]
pub fn fault_kind(kind: ErrorKind) -> FaultKind {
    match kind {
        ErrorKind::Timeout => FaultKind::Timeout,
        ErrorKind::Checksum => FaultKind::Checksum,
        ErrorKind::Malformed => FaultKind::Malformed,
        ErrorKind::Status { .. } => FaultKind::Status,
        ErrorKind::Disconnected => FaultKind::Disconnected,
        ErrorKind::Io | ErrorKind::Invalid => FaultKind::Io,
    }
}

fn port_number(e: &BusError) -> Option<u8> {
    e.bus.and_then(|b| u8::try_from(b).ok())
}

/// A bus whose failures are recorded as events for the samples.
pub struct Link<'a> {
    bus: &'a mut dyn Bus,
    queue: VecDeque<Event>,
    lost: u64,
    /// The port failed as gone, and nothing has succeeded since (with several ports: all of
    /// them).
    gone: bool,
    /// With several ports, which were gone after the last transaction.
    ports_gone: [bool; crate::settings::MAX_BUSES],
    /// With several ports, which failed in the last transaction.
    ports_failed: [bool; crate::settings::MAX_BUSES],
}

impl<'a> Link<'a> {
    /// Wraps `bus`, with no events queued.
    #[must_use]
    pub fn new(bus: &'a mut dyn Bus) -> Link<'a> {
        Link {
            bus,
            queue: VecDeque::with_capacity(QUEUE),
            lost: 0,
            gone: false,
            ports_gone: [false; crate::settings::MAX_BUSES],
            ports_failed: [false; crate::settings::MAX_BUSES],
        }
    }

    /// Whether the port has vanished (a transaction failed as `Disconnected` and none has
    /// succeeded since): transactions are pointless until [`Bus::reopen`].
    #[must_use]
    pub fn is_gone(&self) -> bool {
        self.gone
    }

    /// Whether some of several ports have vanished but not all (the others still work).
    #[must_use]
    pub fn is_partly_gone(&self) -> bool {
        !self.gone && self.ports_gone.iter().any(|&g| g)
    }

    /// " on bus 1" (" on buses 1, 3") when the last transaction failed on some of several
    /// ports; empty otherwise. For log messages.
    #[must_use]
    pub fn failed_ports(&self) -> String {
        let failed: Vec<String> =
            self.ports_failed.iter().enumerate().filter(|(_, f)| **f).map(|(p, _)| p.to_string()).collect();
        match failed.len() {
            0 => String::new(),
            1 => format!(" on bus {}", failed[0]),
            _ => format!(" on buses {}", failed.join(", ")),
        }
    }

    /// Adds an event of the loop's own (an alert, a recovery) in order with the bus's.
    pub fn push(&mut self, event: Event) {
        if self.queue.len() < QUEUE {
            self.queue.push_back(event);
        } else {
            self.lost += 1;
        }
    }

    /// Moves queued events into the sample's free slots; the rest wait for the next sample.
    pub fn drain_into(&mut self, sample: &mut Sample) {
        for slot in sample.events.iter_mut().filter(|e| e.is_none()) {
            match self.queue.pop_front() {
                Some(e) => *slot = Some(e),
                None => break,
            }
        }
        if self.lost > 0 {
            sample.events_lost =
                sample.events_lost.saturating_add(u16::try_from(self.lost).unwrap_or(u16::MAX));
            self.lost = 0;
        }
    }

    /// Every event not yet in a sample (for the run's end record).
    pub fn take_events(&mut self) -> Vec<Event> {
        self.queue.drain(..).collect()
    }

    fn fault(&mut self, e: &BusError) {
        let code = if let ErrorKind::Status { code } = e.kind() { code } else { 0 };
        self.push(Event::Fault { kind: fault_kind(e.kind()), id: e.id, code, bus: port_number(e) });
    }

    fn record<T>(&mut self, result: Result<T, BusError>) -> Result<T, BusError> {
        let ports = self.bus.port_count();
        if ports > 1 {
            return self.record_ports(result, ports);
        }
        match &result {
            Ok(_) => self.gone = false,
            Err(e) => {
                let kind = fault_kind(e.kind());
                if kind == FaultKind::Disconnected {
                    if self.gone {
                        return result;
                    }
                    self.gone = true;
                }
                self.fault(e);
            }
        }
        result
    }

    /// [`Link::record`] for a bus of several ports: each failing port's error is a fault, a
    /// vanished port once per outage of its own.
    fn record_ports<T>(&mut self, result: Result<T, BusError>, ports: usize) -> Result<T, BusError> {
        let was = self.ports_gone;
        self.ports_failed = [false; crate::settings::MAX_BUSES];
        let seen = |link: &mut Link<'_>, e: &BusError| {
            let port = e.bus.unwrap_or(0).min(ports - 1);
            link.ports_failed[port] = true;
            if !(e.kind() == ErrorKind::Disconnected && was[port]) {
                link.fault(e);
            }
        };
        if let Err(e) = &result {
            seen(self, e);
        }
        let mut more = Vec::new();
        self.bus.drain_more_errors(&mut |e| more.push(e));
        for e in &more {
            seen(self, e);
        }
        for (p, g) in self.ports_gone.iter_mut().enumerate().take(ports) {
            *g = self.bus.port_gone(p);
        }
        self.gone = self.ports_gone[..ports].iter().all(|&g| g);
        result
    }
}

impl Bus for Link<'_> {
    fn read_positions(&mut self, ids: &[u8], out: &mut [Reading]) -> Result<(), BusError> {
        let r = self.bus.read_positions(ids, out);
        self.record(r)
    }

    fn write_goals(&mut self, ids: &[u8], goals: &[i32]) -> Result<(), BusError> {
        let r = self.bus.write_goals(ids, goals);
        self.record(r)
    }

    fn ping(&mut self, id: u8) -> Result<Option<ServoInfo>, BusError> {
        let r = self.bus.ping(id);
        if let Ok(None) = r {
            self.push(Event::Fault { kind: FaultKind::Timeout, id: Some(id), code: 0, bus: None });
        }
        self.record(r)
    }

    fn scan(&mut self) -> Result<Vec<ServoInfo>, BusError> {
        let r = self.bus.scan();
        self.record(r)
    }

    fn read_register(&mut self, id: u8, addr: u8, len: u8) -> Result<u32, BusError> {
        let r = self.bus.read_register(id, addr, len);
        self.record(r)
    }

    fn write_register(&mut self, id: u8, addr: u8, len: u8, value: u32) -> Result<(), BusError> {
        let r = self.bus.write_register(id, addr, len, value);
        self.record(r)
    }

    fn sync_write_register(&mut self, ids: &[u8], addr: u8, len: u8, values: &[u32]) -> Result<(), BusError> {
        let r = self.bus.sync_write_register(ids, addr, len, values);
        self.record(r)
    }

    fn torque_off_all(&mut self) -> Result<(), BusError> {
        let r = self.bus.torque_off_all();
        self.record(r)
    }

    fn reboot(&mut self, id: u8) -> Result<(), BusError> {
        let r = self.bus.reboot(id);
        self.record(r)
    }

    fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), BusError> {
        let r = self.bus.set_read_timeout(timeout);
        self.record(r)
    }

    fn use_fast_sync_read(&mut self, enabled: bool) {
        self.bus.use_fast_sync_read(enabled);
    }

    fn set_io_priority(&mut self, priority: u8, set: fn(u8) -> Result<(), i32>) -> Result<(), BusError> {
        self.bus.set_io_priority(priority, set)
    }

    fn port_count(&self) -> usize {
        self.bus.port_count()
    }

    fn port_gone(&self, port: usize) -> bool {
        self.bus.port_gone(port)
    }

    fn read_u8s(&mut self, ids: &[u8], register: Register<u8>, out: &mut [u8]) -> Result<(), BusError> {
        let r = self.bus.read_u8s(ids, register, out);
        self.record(r)
    }

    /// A failed reopen is not a transaction: the port is still gone, nothing new is counted.
    fn reopen(&mut self) -> Result<(), BusError> {
        self.bus.reopen()
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), BusError> {
        let r = self.bus.set_torque(ids, on);
        self.record(r)
    }

    fn hardware_error_status(&mut self, id: u8) -> Result<u8, BusError> {
        let r = self.bus.hardware_error_status(id);
        self.record(r)
    }

    fn set_bus_watchdog(&mut self, ids: &[u8], period: Duration) -> Result<(), BusError> {
        let r = self.bus.set_bus_watchdog(ids, period);
        self.record(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bus whose every call fails with the kinds given, in turn, then succeeds.
    struct Failing(Vec<ErrorKind>);

    impl Failing {
        fn next(&mut self) -> Result<(), BusError> {
            if self.0.is_empty() { Ok(()) } else { Err(BusError::new(self.0.remove(0), "op", Some(3), "")) }
        }
    }

    impl Bus for Failing {
        fn read_positions(&mut self, _: &[u8], _: &mut [Reading]) -> Result<(), BusError> {
            self.next()
        }
        fn write_goals(&mut self, _: &[u8], _: &[i32]) -> Result<(), BusError> {
            self.next()
        }
        fn ping(&mut self, _: u8) -> Result<Option<ServoInfo>, BusError> {
            self.next().map(|()| None)
        }
        fn scan(&mut self) -> Result<Vec<ServoInfo>, BusError> {
            self.next().map(|()| Vec::new())
        }
        fn read_register(&mut self, _: u8, _: u8, _: u8) -> Result<u32, BusError> {
            self.next().map(|()| 0)
        }
        fn write_register(&mut self, _: u8, _: u8, _: u8, _: u32) -> Result<(), BusError> {
            self.next()
        }
        fn sync_write_register(&mut self, _: &[u8], _: u8, _: u8, _: &[u32]) -> Result<(), BusError> {
            self.next()
        }
        fn torque_off_all(&mut self) -> Result<(), BusError> {
            self.next()
        }
        fn reboot(&mut self, _: u8) -> Result<(), BusError> {
            self.next()
        }
        fn set_read_timeout(&mut self, _: Duration) -> Result<(), BusError> {
            Ok(())
        }
    }

    fn kinds(sample: &Sample) -> Vec<FaultKind> {
        sample
            .events()
            .filter_map(|e| match e {
                Event::Fault { kind, .. } => Some(*kind),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn each_failure_counts_once_and_a_gone_port_once_per_outage() {
        use ErrorKind::{Checksum, Disconnected, Timeout};
        let mut bus = Failing(vec![Timeout, Checksum, Disconnected, Disconnected, Disconnected]);
        let mut link = Link::new(&mut bus);
        let mut out = [Reading::default(); 1];
        for _ in 0..5 {
            assert!(link.read_positions(&[3], &mut out).is_err());
        }
        assert!(link.is_gone());
        assert!(link.read_positions(&[3], &mut out).is_ok());
        assert!(!link.is_gone());
        // An unanswered ping is a timeout.
        assert_eq!(link.ping(3).unwrap(), None);
        let mut s = Sample::default();
        link.drain_into(&mut s);
        assert_eq!(kinds(&s), [Timeout, Checksum, Disconnected, Timeout].map(fault_kind));
    }

    #[test]
    fn events_beyond_a_sample_wait_for_the_next() {
        let mut bus = Failing(vec![ErrorKind::Timeout; 40]);
        let mut link = Link::new(&mut bus);
        for _ in 0..40 {
            let _ = link.reboot(3);
        }
        let mut total = 0;
        while total < 40 {
            let mut s = Sample::default();
            link.drain_into(&mut s);
            assert_eq!(s.events_lost, 0);
            let n = kinds(&s).len();
            assert!(n > 0 && n <= crate::tick::MAX_EVENTS);
            total += n;
        }
        assert_eq!(total, 40);
    }
}
