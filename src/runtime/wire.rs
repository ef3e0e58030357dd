//! Wire time of the loop's transactions, from the bus settings and the servo count: the read
//! timeout, and whether a cycle fits the period at all.
//!
//! Packet sizes (Protocol 2.0, 4-byte Present/Goal Position, no byte stuffing): a Sync Read
//! request is 14 + N bytes; a Fast Sync Read reply 8 + 8N, plain Sync Read replies 15N; a Sync
//! Write of goals 14 + 5N. A byte is 10 bits on the line, and each servo waits its Return Delay
//! Time before answering.

use std::time::Duration;

use crate::settings::{BusSettings, RunSettings, X_SERIES_BAUD_RATES};

/// Bytes of one cycle's position read (request and replies).
fn read_bytes(n: f64, fast_sync_read: bool) -> f64 {
    (14.0 + n) + if fast_sync_read { 8.0 * n + 8.0 } else { 15.0 * n }
}

/// Bytes of one cycle's goal write.
fn write_bytes(n: f64) -> f64 {
    14.0 + 5.0 * n
}

fn seconds(bytes: f64, baud: u32) -> f64 {
    bytes * 10.0 / f64::from(baud)
}

/// One cycle's time on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleWire {
    /// The position read: Sync Read request and replies, plus every servo's Return Delay Time,
    /// seconds.
    pub read_s: f64,
    /// The Sync Write of the goals, seconds.
    pub write_s: f64,
}

impl CycleWire {
    /// For `n` servos at `baud` with `return_delay_us` each.
    #[must_use]
    pub fn of(n: usize, baud: u32, return_delay_us: u32, fast_sync_read: bool) -> CycleWire {
        let n = n as f64;
        CycleWire {
            read_s: seconds(read_bytes(n, fast_sync_read), baud) + n * f64::from(return_delay_us) * 1e-6,
            write_s: seconds(write_bytes(n), baud),
        }
    }

    /// For the servos on `bus`.
    #[must_use]
    pub fn of_bus(bus: &BusSettings, fast_sync_read: bool) -> CycleWire {
        CycleWire::of(bus.servos.len(), bus.baud_rate, bus.return_delay_us, fast_sync_read)
    }

    /// The slowest of the puppet's buses (they work at once, so it sets the cycle) and its index.
    #[must_use]
    pub fn slowest(settings: &RunSettings, fast_sync_read: bool) -> (usize, CycleWire) {
        settings
            .buses
            .iter()
            .map(|b| CycleWire::of_bus(b, fast_sync_read))
            .enumerate()
            .max_by(|a, b| a.1.total_s().total_cmp(&b.1.total_s()))
            .unwrap_or((0, CycleWire { read_s: 0.0, write_s: 0.0 }))
    }

    /// Read and write together, seconds.
    #[must_use]
    pub fn total_s(&self) -> f64 {
        self.read_s + self.write_s
    }
}

/// Wire time of reading one byte of every servo on `bus` (the periodic Torque Enable poll).
#[must_use]
pub fn poll_s(bus: &BusSettings, fast_sync_read: bool) -> f64 {
    let n = bus.servos.len() as f64;
    let reply = if fast_sync_read { 8.0 + 5.0 * n } else { 12.0 * n };
    seconds(14.0 + n + reply, bus.baud_rate) + n * f64::from(bus.return_delay_us) * 1e-6
}

/// Read timeout for a position read: the wire time of request and reply plus every servo's
/// Return Delay Time, with margin, plus the longest the USB adapter holds a reply back
/// (`adapter_delay`), but never more than half the period unless the transaction itself is
/// longer (then the rate is simply too high for the bus, and overruns will say so).
#[must_use]
pub fn read_timeout(
    settings: &RunSettings,
    fast_sync_read: bool,
    margin: Duration,
    adapter_delay: Duration,
) -> Duration {
    let read_s =
        settings.buses.iter().map(|b| CycleWire::of_bus(b, fast_sync_read).read_s).fold(0.0, f64::max);
    let expected = Duration::from_secs_f64(read_s) + adapter_delay;
    let wanted = Duration::from_secs_f64(read_s).mul_f64(1.5) + adapter_delay + margin;
    let cap = Duration::from_secs_f64(0.5 * settings.period_s()).max(expected + Duration::from_micros(100));
    wanted.min(cap)
}

/// A cycle that cannot fit its period: the numbers and the ways out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "at {rate_hz} Hz a cycle has {period_ms:.2} ms, but reading and writing {servos} servos{on} at {baud} baud \
     takes {wire_ms:.2} ms on the wire (read {read_ms:.2} ms{sync}, write {write_ms:.2} ms): {ways}; \
     --force runs anyway"
)]
pub struct TooSlow {
    /// The control rate asked for, Hz.
    pub rate_hz: f64,
    /// Its period, milliseconds.
    pub period_ms: f64,
    /// Servos on the bus.
    pub servos: usize,
    /// " on bus 1 (/dev/ttyUSB1)" on a puppet of several buses: the slowest one.
    pub on: String,
    /// The bus's baud rate.
    pub baud: u32,
    /// A cycle's read and write on the wire, milliseconds.
    pub wire_ms: f64,
    /// The read's share, milliseconds.
    pub read_ms: f64,
    /// The write's share, milliseconds.
    pub write_ms: f64,
    /// ", plain Sync Read: the firmware has no Fast Sync Read" when that is why.
    pub sync: &'static str,
    /// What would make the cycle fit (a lower rate, a higher baud rate, fewer servos per bus),
    /// joined with `, `.
    pub ways: String,
}

/// Refuses a rate whose cycle does not fit on the wire of the slowest bus.
pub fn check_rate(settings: &RunSettings, fast_sync_read: bool) -> Result<CycleWire, TooSlow> {
    let (index, wire) = CycleWire::slowest(settings, fast_sync_read);
    let bus = &settings.buses[index];
    let n = bus.servos.len();
    let period = settings.period_s();
    if wire.total_s() <= period {
        return Ok(wire);
    }
    let mut ways = vec![format!("lower the rate to at most {:.0} Hz", (1.0 / wire.total_s()).floor())];
    let delay = bus.return_delay_us;
    if let Some(&baud) = X_SERIES_BAUD_RATES
        .iter()
        .find(|&&b| b > bus.baud_rate && CycleWire::of(n, b, delay, fast_sync_read).total_s() <= period)
    {
        ways.push(format!(
            "raise {} baud_rate to {baud} ({:.2} ms a cycle)",
            if settings.buses.len() > 1 { format!("bus[{index}]") } else { "[bus]".to_owned() },
            CycleWire::of(n, baud, delay, fast_sync_read).total_s() * 1e3
        ));
    }
    let fits =
        (1..n).rev().find(|&k| CycleWire::of(k, bus.baud_rate, delay, fast_sync_read).total_s() <= period);
    ways.push(match fits {
        Some(k) => format!("or put at most {k} servos on this bus"),
        None => "or split the servos over several buses".to_owned(),
    });
    Err(TooSlow {
        rate_hz: settings.rate_hz,
        period_ms: period * 1e3,
        servos: n,
        on: if settings.buses.len() > 1 { format!(" on bus {index} ({})", bus.port) } else { String::new() },
        baud: bus.baud_rate,
        wire_ms: wire.total_s() * 1e3,
        read_ms: wire.read_s * 1e3,
        write_ms: wire.write_s * 1e3,
        sync: if fast_sync_read { "" } else { ", plain Sync Read: the firmware has no Fast Sync Read" },
        ways: ways.join(", "),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_timeout_follows_the_wire_time_and_the_period() {
        let crate::config::PuppetFile { puppet, settings: mut config } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        assert_eq!(puppet.servos.len(), 23);
        // Fast Sync Read of 23 servos at 1 Mbps: (14 + 23) + 8·23 + 8 = 229 bytes = 2.29 ms.
        let margin = Duration::from_micros(500);
        let t = read_timeout(&config, true, margin, Duration::ZERO);
        assert_eq!(t, Duration::from_micros(2290).mul_f64(1.5) + margin);
        // Plain Sync Read: (14 + 23) + 15·23 = 382 bytes = 3.82 ms → 1.5× + margin, capped at
        // half the 10 ms period.
        assert_eq!(read_timeout(&config, false, margin, Duration::ZERO), Duration::from_millis(5));
        // At 1 kHz the reply alone is longer than half the period: wire time + 0.1 ms.
        config.rate_hz = 1000.0;
        assert_eq!(read_timeout(&config, true, margin, Duration::ZERO), Duration::from_micros(2390));
        // At 4 Mbps the reply takes 0.5725 ms, still more than half the 1 ms period: 0.6725 ms.
        config.buses[0].baud_rate = 4_000_000;
        assert_eq!(
            read_timeout(&config, true, margin, Duration::ZERO),
            Duration::from_micros(673) - Duration::from_nanos(500)
        );
        // Behind a U2D2 (1 ms latency timer, two 125 µs microframes) the reply may come 1.25 ms
        // later, whatever the period: 0.5725 + 1.25 + 0.1 ms.
        assert_eq!(
            read_timeout(&config, true, margin, Duration::from_micros(1250)),
            Duration::from_micros(1923) - Duration::from_nanos(500)
        );
    }

    #[test]
    fn a_rate_the_wire_cannot_carry_is_refused_with_the_ways_out() {
        let crate::config::PuppetFile { puppet, settings: mut config } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        assert_eq!(puppet.servos.len(), 23);
        // 100 Hz at 1 Mbps: 229 + 129 = 358 bytes = 3.58 ms of a 10 ms period.
        let wire = check_rate(&config, true).unwrap();
        assert!((wire.total_s() - 3.58e-3).abs() < 1e-12, "{wire:?}");
        config.rate_hz = 1000.0;
        let e = check_rate(&config, true).unwrap_err();
        assert!((e.wire_ms - 3.58).abs() < 1e-9);
        let text = e.to_string();
        for part in [
            "at 1000 Hz a cycle has 1.00 ms",
            "23 servos at 1000000 baud takes 3.58 ms",
            "read 2.29 ms, write 1.29 ms",
            "lower the rate to at most 279 Hz",
            "raise [bus] baud_rate to 4000000 (0.90 ms a cycle)",
            "or put at most 4 servos on this bus",
            "--force runs anyway",
        ] {
            assert!(text.contains(part), "{part:?} not in {text}");
        }
        // Without Fast Sync Read it says why the read is long.
        config.rate_hz = 250.0;
        assert!(check_rate(&config, true).is_ok());
        let e = check_rate(&config, false).unwrap_err();
        assert!(e.to_string().contains("plain Sync Read"), "{e}");
    }

    #[test]
    fn several_buses_are_as_slow_as_the_slowest() {
        let crate::config::PuppetFile { puppet, settings: mut config } =
            crate::config::PuppetFile::default_puppet(None).unwrap();
        config.buses[0].baud_rate = 4_000_000;
        config.rate_hz = 1000.0;
        // 23 servos at 4 Mbps: 229 + 129 = 358 bytes = 0.895 ms, fits 1 ms.
        assert!(check_rate(&config, true).is_ok());
        config.rate_hz = 1500.0;
        assert!(check_rate(&config, true).is_err());
        config.split_buses(4, |id| puppet.bus_group(id)).unwrap();
        // Dealt largest first: legs (6 each) to buses 0 and 1, arms (4 each) to 2 and 3, the
        // trunk's 3 to bus 2: the slowest bus has 7 servos.
        let sizes: Vec<usize> = config.buses.iter().map(|b| b.servos.len()).collect();
        assert_eq!(sizes, [6, 6, 7, 4]);
        let (slowest, wire) = CycleWire::slowest(&config, true);
        assert_eq!(slowest, 2);
        // 7 servos: (14 + 7) + 8·7 + 8 = 85 bytes, 14 + 35 = 49 bytes: 134 bytes = 0.335 ms.
        assert!((wire.total_s() - 0.335e-3).abs() < 1e-12, "{wire:?}");
        assert!(check_rate(&config, true).is_ok());
        config.rate_hz = 4000.0;
        let e = check_rate(&config, true).unwrap_err().to_string();
        assert!(e.contains("7 servos on bus 2 (/dev/ttyUSB0.2) at 4000000 baud takes 0.34 ms"), "{e}");
        assert!(!e.contains("raise"), "no X-series rate fits 4000 Hz: {e}");
        // At 3000 Hz (0.333 ms) 4.5 Mbps would fit the slowest bus (0.298 ms); it is named.
        config.rate_hz = 3000.0;
        let e = check_rate(&config, true).unwrap_err().to_string();
        assert!(e.contains("raise bus[2] baud_rate to 4500000 (0.30 ms a cycle)"), "{e}");
    }
}
