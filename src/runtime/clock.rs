//! Clocks for the loop: the monotonic clock (absolute-deadline sleeps), and the simulator's
//! virtual clock, which jumps to each deadline (`--fast`: as fast as possible, deterministic).

use std::time::Duration;

use flinch_sim::{SharedSim, SimClock};

use super::rt::{monotonic_now, sleep_until_monotonic};

/// Time for the control loop: durations since the clock's own start.
pub trait Clock {
    /// Time since the clock's start.
    fn now(&self) -> Duration;
    /// Waits until `t`; returns at once when `t` has passed.
    fn sleep_until(&mut self, t: Duration);
    /// True when times are simulated rather than measured.
    fn is_simulated(&self) -> bool;
}

/// CLOCK_MONOTONIC, counted from when the clock was made.
pub struct MonotonicClock {
    epoch: Duration,
    /// In-process simulators (one per bus) to keep in step with real time, if any.
    sims: Vec<(SharedSim, SimClock)>,
}

impl MonotonicClock {
    /// A clock starting now, keeping no simulator in step.
    #[must_use]
    pub fn new() -> MonotonicClock {
        MonotonicClock { epoch: monotonic_now(), sims: Vec::new() }
    }

    /// This clock, also dragging an in-process simulator's virtual clock along so the simulated
    /// servos move in real time; give the simulator's port [`MonotonicClock::pacer`] so that
    /// wire time costs real time too.
    #[must_use]
    pub fn with_sim(self, sim: SharedSim, clock: SimClock) -> MonotonicClock {
        self.with_sims(vec![(sim, clock)])
    }

    /// Like [`MonotonicClock::with_sim`], for a simulator per bus.
    #[must_use]
    pub fn with_sims(mut self, sims: Vec<(SharedSim, SimClock)>) -> MonotonicClock {
        self.sims = sims;
        self
    }

    /// A pacer for the simulator's port: sleeps until this clock reaches the port's virtual time.
    #[must_use]
    pub fn pacer(&self) -> flinch_sim::port::Pacer {
        let epoch = self.epoch;
        std::sync::Arc::new(move |t| sleep_until_monotonic(epoch + t))
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        MonotonicClock::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        monotonic_now().saturating_sub(self.epoch)
    }

    fn sleep_until(&mut self, t: Duration) {
        sleep_until_monotonic(self.epoch + t);
        let now = self.now();
        for (sim, clock) in &self.sims {
            clock.advance_to(now);
            sim.lock().advance_to(clock.now());
        }
    }

    fn is_simulated(&self) -> bool {
        false
    }
}

/// The simulator's virtual clock: sleeping jumps to the deadline and brings the servos there.
/// With a simulator per bus, each has its own clock (the buses work at once) and the time is
/// the latest of them.
pub struct SimulatedClock {
    sims: Vec<(SharedSim, SimClock)>,
}

impl SimulatedClock {
    /// The virtual clock `clock` of the simulator `sim`.
    #[must_use]
    pub fn new(sim: SharedSim, clock: SimClock) -> SimulatedClock {
        SimulatedClock::several(vec![(sim, clock)])
    }

    /// The clocks of a simulator per bus (at least one).
    #[must_use]
    pub fn several(sims: Vec<(SharedSim, SimClock)>) -> SimulatedClock {
        assert!(!sims.is_empty(), "a simulated clock needs a simulator");
        SimulatedClock { sims }
    }
}

impl Clock for SimulatedClock {
    fn now(&self) -> Duration {
        self.sims.iter().map(|(_, c)| c.now()).max().unwrap_or_default()
    }

    fn sleep_until(&mut self, t: Duration) {
        let t = t.max(self.now());
        for (sim, clock) in &self.sims {
            clock.advance_to(t);
            sim.lock().advance_to(clock.now());
        }
    }

    fn is_simulated(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_sleep_jumps_and_never_goes_back() {
        let sim = SharedSim::new(flinch_sim::Sim::new(flinch_sim::SimConfig::default()).unwrap());
        let mut c = SimulatedClock::new(sim.clone(), SimClock::new());
        c.sleep_until(Duration::from_millis(10));
        assert_eq!(c.now(), Duration::from_millis(10));
        c.sleep_until(Duration::from_millis(5));
        assert_eq!(c.now(), Duration::from_millis(10));
        assert_eq!(sim.lock().now(), Duration::from_millis(10));
        assert!(c.is_simulated());
    }

    #[test]
    fn monotonic_sleep_reaches_its_deadline() {
        let mut c = MonotonicClock::new();
        let deadline = c.now() + Duration::from_millis(3);
        c.sleep_until(deadline);
        assert!(c.now() >= deadline);
    }
}
