//! The shared simulated clock.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Virtual time in nanoseconds since the start of the simulation, shared by clones.
///
/// The in-process port ([`crate::SimPort`]) moves it forward while a read waits for bytes;
/// the caller moves it for everything else (sleeping to the next tick is `advance`).
#[derive(Clone, Debug, Default)]
pub struct SimClock {
    ns: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock at time zero.
    #[must_use]
    pub fn new() -> SimClock {
        SimClock::default()
    }

    #[must_use]
    pub fn now(&self) -> Duration {
        Duration::from_nanos(self.now_ns())
    }

    #[must_use]
    pub fn now_ns(&self) -> u64 {
        self.ns.load(Ordering::SeqCst)
    }

    /// Moves the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.ns.fetch_add(to_ns(d), Ordering::SeqCst);
    }

    /// Sets the clock to `t`. Setting it backwards is allowed, but the simulator never runs
    /// backwards: it treats an earlier time as the latest time it has seen.
    pub fn set(&self, t: Duration) {
        self.ns.store(to_ns(t), Ordering::SeqCst);
    }

    /// Moves the clock to `t` unless it is already later.
    pub fn advance_to(&self, t: Duration) {
        self.ns.fetch_max(to_ns(t), Ordering::SeqCst);
    }
}

pub(crate) fn to_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_time() {
        let clock = SimClock::new();
        let other = clock.clone();
        clock.advance(Duration::from_millis(3));
        assert_eq!(other.now(), Duration::from_millis(3));
        other.set(Duration::from_micros(10));
        assert_eq!(clock.now_ns(), 10_000);
        clock.advance_to(Duration::from_micros(5));
        assert_eq!(clock.now_ns(), 10_000);
        clock.advance_to(Duration::from_micros(50));
        assert_eq!(clock.now_ns(), 50_000);
    }
}
