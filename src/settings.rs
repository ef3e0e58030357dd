//! How a puppet is run, apart from what it is: its bus, control rate, real-time settings and
//! safety policies (the puppet file's `[bus]`, `[control]` and `[safety]`). Only the control
//! loop, the hardware layer and the command line take these; every algorithm takes the
//! [`crate::puppet::Puppet`].

/// Baud rates the X-series Baud Rate register (8) can select.
pub const X_SERIES_BAUD_RATES: [u32; 8] =
    [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000];

/// One serial bus of the puppet.
#[derive(Debug, Clone, PartialEq)]
pub struct BusSettings {
    /// Serial device, e.g. `/dev/ttyUSB0`.
    pub port: String,
    /// The IDs of the servos on this bus, in the puppet's servo order.
    pub servos: Vec<u8>,
    /// Bus speed, bits per second: one of [`X_SERIES_BAUD_RATES`].
    pub baud_rate: u32,
    /// Return Delay Time to program into every servo, µs (even, 0–508).
    pub return_delay_us: u32,
}

/// What an e-stop does to the servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstopMode {
    /// Hold the last commanded pose with torque on.
    Hold,
    /// Turn torque off (the puppet goes limp).
    TorqueOff,
}

/// What repeated failed reads lead to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadFailurePolicy {
    /// Keep the last commanded pose until reads recover, then ramp on.
    Hold,
    /// Turn torque off until reads recover.
    TorqueOff,
    /// End the run (ramp to rest, torque off).
    Stop,
}

/// What a servo Alert (latched hardware error) leads to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AlertPolicy {
    /// That servo goes limp (until `reset`); the others carry on.
    ServoLimp,
    /// Every servo goes limp.
    AllLimp,
    /// End the run.
    Stop,
    /// Reboot the servo (clears the error), run its start-up again and ramp it on from where it
    /// is; after `max` reboots within `window_s`, it stays limp like `servo_limp`.
    Reboot {
        /// Reboots a servo may have within `window_s` (1–100).
        max: u32,
        /// The sliding window the reboots are counted in, seconds.
        window_s: f64,
    },
}

/// Reboots per servo within the window, by default (`alert_reboots`, `alert_reboot_window_s`).
pub const DEFAULT_ALERT_REBOOTS: u32 = 3;
/// The window those reboots are counted in, seconds, by default (`alert_reboot_window_s`).
pub const DEFAULT_ALERT_REBOOT_WINDOW_S: f64 = 300.0;

/// Safety settings (`[safety]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// Fraction of each velocity limit used while ramping from the measured pose at start.
    pub start_speed: f64,
    /// What an e-stop does to the servos.
    pub estop: EstopMode,
    /// Time allowed to ramp to rest after a signal, before torque goes off.
    pub shutdown_time_s: f64,
    /// Consecutive failed reads before `on_read_failure` applies.
    pub max_failed_reads: u32,
    /// What happens after `max_failed_reads` consecutive failed reads.
    pub on_read_failure: ReadFailurePolicy,
    /// What a servo's Alert (latched hardware error) leads to.
    pub on_alert: AlertPolicy,
    /// Bus Watchdog period programmed into the servos; 0 = off.
    pub watchdog_ms: u32,
    /// A servo with torque on this far from its last delivered goal (rad) …
    pub tracking_error_rad: f64,
    /// … for this long (s) is checked: Bus Watchdog, Hardware Error Status, Torque Enable.
    pub tracking_time_s: f64,
    /// How often a vanished port is opened again (s) …
    pub reconnect_interval_s: f64,
    /// … and for how long before the run ends with `bus_lost` (s; 0: at once).
    pub reconnect_timeout_s: f64,
}

/// Periods per Bus Watchdog the control rate must allow, so a late cycle or two never trips it.
pub const WATCHDOG_PERIODS: f64 = 3.0;

impl Default for Safety {
    fn default() -> Self {
        Safety {
            start_speed: 0.25,
            estop: EstopMode::Hold,
            shutdown_time_s: 2.0,
            max_failed_reads: 5,
            on_read_failure: ReadFailurePolicy::Hold,
            on_alert: AlertPolicy::ServoLimp,
            watchdog_ms: 200,
            tracking_error_rad: 20f64.to_radians(),
            tracking_time_s: 0.3,
            reconnect_interval_s: 0.5,
            reconnect_timeout_s: 10.0,
        }
    }
}

impl Safety {
    /// Why `rate_hz` is too slow for the Bus Watchdog (its period is not well inside it), if it is.
    #[must_use]
    pub fn rate_too_slow_for_watchdog(&self, rate_hz: f64) -> Option<String> {
        if self.watchdog_ms == 0 {
            return None;
        }
        let period_ms = 1000.0 / rate_hz;
        (f64::from(self.watchdog_ms) < WATCHDOG_PERIODS * period_ms).then(|| {
            format!(
                "at {rate_hz} Hz a cycle takes {period_ms:.1} ms, but the servos' Bus Watchdog \
                 (safety.watchdog_ms = {} ms) must span at least {WATCHDOG_PERIODS} cycles, or a late \
                 cycle makes every servo ignore its goals: use a rate of at least {:.1} Hz, or raise \
                 safety.watchdog_ms to at least {:.0} ms (0 turns the watchdog off)",
                self.watchdog_ms,
                WATCHDOG_PERIODS * 1000.0 / f64::from(self.watchdog_ms),
                (WATCHDOG_PERIODS * period_ms / 20.0).ceil() * 20.0,
            )
        })
    }
}

/// Real-time settings of the control thread (`[control]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Realtime {
    /// SCHED_FIFO priority of the control thread, 1–99; `None` leaves the normal scheduler.
    pub priority: Option<u8>,
    /// The CPU (0-based) to pin the control thread to; `None` lets it run on any.
    pub cpu: Option<usize>,
    /// Lock the process's memory (`mlockall`), so the loop never waits for a page from disk.
    pub lock_memory: bool,
}

/// Everything about running a puppet.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSettings {
    /// The serial buses (`[bus]`, or several `[[bus]]`), at least one; every servo is on
    /// exactly one.
    pub buses: Vec<BusSettings>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Real-time settings of the control thread (`[control]`).
    pub realtime: Realtime,
    /// Safety settings (`[safety]`).
    pub safety: Safety,
}

impl RunSettings {
    /// Control period, seconds.
    #[must_use]
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The bus servo `id` is on (the first bus for an ID on none).
    #[must_use]
    pub fn bus_of(&self, id: u8) -> &BusSettings {
        self.buses.iter().find(|b| b.servos.contains(&id)).unwrap_or(&self.buses[0])
    }

    /// The bus all of `ids` are on, on a puppet of several buses; `None` with one bus or when
    /// they are spread over several.
    #[must_use]
    pub fn bus_index_of_all(&self, ids: &[u8]) -> Option<u8> {
        if self.buses.len() < 2 {
            return None;
        }
        let of = |id: &u8| self.buses.iter().position(|b| b.servos.contains(id));
        let first = of(ids.first()?)?;
        ids.iter().all(|id| of(id) == Some(first)).then(|| u8::try_from(first).ok()).flatten()
    }

    /// Splits a one-bus puppet's servos over `n` buses by limb (`--buses N`). The groups — each
    /// leg, each arm, and the trunk with the head — are dealt largest first, each to the bus
    /// with the fewest servos so far (the lowest-numbered on a tie); the buses keep the first
    /// bus's baud rate and Return Delay Time, and the ports are named `<port>.<index>`.
    /// `joint_group(id)` says which group a servo belongs to (0 left leg, 1 right leg, 2 left
    /// arm, 3 right arm, 4 trunk).
    pub fn split_buses(&mut self, n: usize, joint_group: impl Fn(u8) -> usize) -> Result<(), String> {
        if self.buses.len() != 1 {
            return Err(format!("--buses splits a one-bus puppet; this one has {} buses", self.buses.len()));
        }
        if n == 0 || n > crate::servo::multi::MAX_BUSES {
            return Err(format!("--buses {n}: must be 1–{}", crate::servo::multi::MAX_BUSES));
        }
        let first = self.buses[0].clone();
        let mut groups: Vec<Vec<u8>> = vec![Vec::new(); 5];
        for &id in &first.servos {
            groups[joint_group(id).min(4)].push(id);
        }
        let mut order: Vec<usize> = (0..groups.len()).filter(|&g| !groups[g].is_empty()).collect();
        // Largest first; equal sizes keep the group order.
        order.sort_by_key(|&g| std::cmp::Reverse(groups[g].len()));
        if n > order.len() {
            return Err(format!("--buses {n}: this puppet's servos form only {} limb groups", order.len()));
        }
        let mut members: Vec<Vec<u8>> = vec![Vec::new(); n];
        for g in order {
            let bus = (0..n).min_by_key(|&b| (members[b].len(), b)).unwrap_or(0);
            members[bus].extend_from_slice(&groups[g]);
        }
        self.buses = members
            .into_iter()
            .enumerate()
            .map(|(i, mut ids)| {
                // In the puppet's servo order.
                ids.sort_by_key(|id| first.servos.iter().position(|s| s == id));
                BusSettings {
                    port: if n == 1 { first.port.clone() } else { format!("{}.{i}", first.port) },
                    servos: ids,
                    ..first.clone()
                }
            })
            .collect();
        Ok(())
    }
}
