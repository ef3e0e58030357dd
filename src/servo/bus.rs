//! The servo bus: one transaction per tick in each direction (read present positions, write
//! goals), plus the setup and recovery operations. Implemented by the Dynamixel backend, which
//! runs over a real serial port or the simulator's in-process port alike.

use std::fmt;
use std::time::Duration;

use super::reg::{self, Register, Value};

/// What went wrong on the bus, for code that reacts to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// No (complete) reply within the read timeout.
    Timeout,
    /// A reply whose CRC did not match.
    Checksum,
    /// Bytes that do not frame a status packet (bad header, length, ID, instruction).
    Malformed,
    /// The servo answered with an error code in bits 0–6 of its status (1 Result Fail,
    /// 2 Instruction, 3 CRC, 4 Data Range, 5 Data Length, 6 Data Limit, 7 Access).
    Status {
        /// The error code (bits 0–6 of ERR).
        code: u8,
    },
    /// The port is gone (unplugged adapter, closed pty).
    Disconnected,
    /// Any other I/O error of the port.
    Io,
    /// The request itself is not possible (unknown servo, no limits configured for it).
    Invalid,
}

impl ErrorKind {
    /// A short lower-case name, used as a key in fault counts.
    #[must_use]
    pub(crate) const fn name(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "timeout",
            ErrorKind::Checksum => "checksum",
            ErrorKind::Malformed => "malformed",
            ErrorKind::Status { .. } => "status",
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::Io => "io",
            ErrorKind::Invalid => "invalid",
        }
    }
}

/// A status error code's name (Protocol 2.0 status packet, bits 0–6 of ERR).
#[must_use]
pub(crate) const fn status_code_name(code: u8) -> &'static str {
    match code {
        1 => "result fail",
        2 => "instruction error",
        3 => "CRC error",
        4 => "data range error",
        5 => "data length error",
        6 => "data limit error",
        7 => "access error",
        _ => "unknown status error",
    }
}

/// A failed bus operation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusError {
    kind: ErrorKind,
    /// The operation, e.g. "fast sync read of 23 servos".
    pub op: String,
    /// The servo it concerns, when known.
    pub id: Option<u8>,
    /// Lower-level detail (the I/O error text, the bytes' problem).
    pub detail: String,
    /// Which of several buses it happened on (counted from 0); `None` on a puppet's only bus.
    pub bus: Option<usize>,
}

impl BusError {
    /// An error of `kind` in operation `op` (e.g. `sync read`), for servo `id` when one is known.
    #[must_use]
    pub fn new(
        kind: ErrorKind,
        op: impl Into<String>,
        id: Option<u8>,
        detail: impl Into<String>,
    ) -> BusError {
        BusError { kind, op: op.into(), id, detail: detail.into(), bus: None }
    }

    /// What went wrong.
    #[must_use]
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(bus) = self.bus {
            write!(f, "bus {bus}: ")?;
        }
        write!(f, "{}", self.op)?;
        if let Some(id) = self.id {
            write!(f, ": servo {id}")?;
        }
        match self.kind {
            ErrorKind::Status { code } => write!(f, ": {} (status 0x{code:02X})", status_code_name(code))?,
            k => write!(f, ": {}", k.name())?,
        }
        if !self.detail.is_empty() {
            write!(f, " ({})", self.detail)?;
        }
        Ok(())
    }
}

impl std::error::Error for BusError {}

/// One servo's Present Position reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Reading {
    /// Present Position, ticks.
    pub ticks: i32,
    /// The status packet's Alert bit: a hardware error is latched (read Hardware Error Status).
    /// Not a communication error: the reading is valid.
    pub alert: bool,
}

/// What a servo says about itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ServoInfo {
    /// Its ID on the bus.
    pub id: u8,
    /// Model Number (register 0), e.g. 1020 for the XM430-W350.
    pub model_number: u16,
    /// Firmware Version (register 6).
    pub firmware: u8,
}

/// A Dynamixel Protocol 2.0 bus.
pub trait Bus {
    /// Present Position of `ids` in one transaction (Fast Sync Read, or Sync Read on firmware
    /// without it); `out[i]` receives `ids[i]`'s reading. On error `out` is unspecified and
    /// must not be used.
    fn read_positions(&mut self, ids: &[u8], out: &mut [Reading]) -> Result<(), BusError>;

    /// Goal Position of `ids` in one Sync Write. Goals are clamped to the servo's configured
    /// limits by the implementation, whatever the caller passes.
    fn write_goals(&mut self, ids: &[u8], goals: &[i32]) -> Result<(), BusError>;

    /// Pings one servo: `None` when nothing answers.
    fn ping(&mut self, id: u8) -> Result<Option<ServoInfo>, BusError>;

    /// Every servo that answers a Broadcast Ping, in ID order.
    fn scan(&mut self) -> Result<Vec<ServoInfo>, BusError>;

    /// Reads a little-endian register of `len` (1, 2 or 4) bytes: the wire-level form of
    /// [`Registers::read`], which callers use.
    fn read_register(&mut self, id: u8, addr: u8, len: u8) -> Result<u32, BusError>;

    /// Writes a little-endian register of `len` bytes and waits for the servo's status (see
    /// [`Registers::write`]).
    fn write_register(&mut self, id: u8, addr: u8, len: u8, value: u32) -> Result<(), BusError>;

    /// Writes one register of several servos in one Sync Write, no reply (see
    /// [`Registers::sync_write`]).
    fn sync_write_register(&mut self, ids: &[u8], addr: u8, len: u8, values: &[u32]) -> Result<(), BusError>;

    /// Turns torque off on every servo at once (broadcast Write; no reply expected).
    fn torque_off_all(&mut self) -> Result<(), BusError>;

    /// Reboots a servo (clears a latched hardware error; torque comes back off).
    fn reboot(&mut self, id: u8) -> Result<(), BusError>;

    /// Sets the time a read waits for a reply.
    fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), BusError>;

    /// A one-byte register of each of `ids` in one transaction (as [`Bus::read_positions`]
    /// reads); `out[i]` receives `ids[i]`'s. On error `out` is unspecified.
    fn read_u8s(&mut self, ids: &[u8], register: Register<u8>, out: &mut [u8]) -> Result<(), BusError> {
        for (slot, &id) in out.iter_mut().zip(ids) {
            *slot = self.read(id, register)?;
        }
        Ok(())
    }

    /// Opens the port again after it vanished (an unplugged adapter, a restarted simulator):
    /// the same device, the same settings. Buses that cannot say `Invalid`.
    fn reopen(&mut self) -> Result<(), BusError> {
        Err(BusError::new(ErrorKind::Invalid, "reopen the port", None, "this bus cannot be reopened"))
    }

    /// The ports this bus drives: more than one for a puppet on several buses.
    fn port_count(&self) -> usize {
        1
    }

    /// Whether port `port` has vanished (a transaction on it failed as `Disconnected`, and none
    /// has succeeded since). Only buses of several ports track it per port.
    fn port_gone(&self, _port: usize) -> bool {
        false
    }

    /// The failures of the last transaction beyond the error it returned (on a bus of several
    /// ports, the other ports that failed), handed to `f` in port order.
    fn drain_more_errors(&mut self, _f: &mut dyn FnMut(BusError)) {}

    /// Runs the bus's own I/O threads (a bus of several ports has one per port) at
    /// `SCHED_FIFO` priority `priority`, as the control thread that waits for them. A bus
    /// without threads of its own has nothing to do.
    fn set_io_priority(&mut self, _priority: u8) -> Result<(), BusError> {
        Ok(())
    }

    /// Chooses Fast Sync Read (when every servo's firmware has it) or Sync Read for
    /// [`Bus::read_positions`]. Buses with only one way of reading ignore it.
    fn use_fast_sync_read(&mut self, _enabled: bool) {}

    /// Torque on or off for each of `ids`.
    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), BusError> {
        for &id in ids {
            self.write(id, reg::TORQUE_ENABLE, u8::from(on))?;
        }
        Ok(())
    }

    /// Hardware Error Status of a servo.
    fn hardware_error_status(&mut self, id: u8) -> Result<u8, BusError> {
        self.read(id, reg::HARDWARE_ERROR_STATUS)
    }

    /// Arms (or, with zero, disarms) the Bus Watchdog of `ids`: each stops by itself when no
    /// packet reaches it for `period` (rounded up to 20 ms units, at most 127 units).
    fn set_bus_watchdog(&mut self, ids: &[u8], period: Duration) -> Result<(), BusError> {
        let units = watchdog_units(period);
        for &id in ids {
            self.write(id, reg::BUS_WATCHDOG, units)?;
        }
        Ok(())
    }
}

/// Typed access to [`Register`]s on any bus: the register's type gives the width.
pub trait Registers {
    /// Reads a register of one servo.
    fn read<T: Value>(&mut self, id: u8, register: Register<T>) -> Result<T, BusError>;
    /// Writes a register of one servo and waits for its status.
    fn write<T: Value>(&mut self, id: u8, register: Register<T>, value: T) -> Result<(), BusError>;
    /// Writes a register of several servos in one Sync Write (no reply).
    fn sync_write<T: Value>(
        &mut self,
        ids: &[u8],
        register: Register<T>,
        values: &[T],
    ) -> Result<(), BusError>;
}

impl<B: Bus + ?Sized> Registers for B {
    fn read<T: Value>(&mut self, id: u8, register: Register<T>) -> Result<T, BusError> {
        self.read_register(id, register.addr, register.width()).map(T::from_wire)
    }

    fn write<T: Value>(&mut self, id: u8, register: Register<T>, value: T) -> Result<(), BusError> {
        self.write_register(id, register.addr, register.width(), value.to_wire())
    }

    fn sync_write<T: Value>(
        &mut self,
        ids: &[u8],
        register: Register<T>,
        values: &[T],
    ) -> Result<(), BusError> {
        let wire: Vec<u32> = values.iter().map(|v| v.to_wire()).collect();
        self.sync_write_register(ids, register.addr, register.width(), &wire)
    }
}

/// Whether an error may go away by itself on a second try (a dropped or corrupted reply).
#[must_use]
pub(crate) fn is_transient(e: &BusError) -> bool {
    matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Checksum | ErrorKind::Malformed)
}

/// Runs `f` until it succeeds, fails with a non-transient error, or `attempts` are used up.
pub(crate) fn retry<T>(attempts: u32, mut f: impl FnMut() -> Result<T, BusError>) -> Result<T, BusError> {
    let mut n = 1;
    loop {
        match f() {
            Err(e) if is_transient(&e) && n < attempts => n += 1,
            other => return other,
        }
    }
}

/// Bus Watchdog register value for a period: 20 ms units, rounded up, 1–127 (0 for zero).
#[must_use]
pub(crate) fn watchdog_units(period: Duration) -> u8 {
    if period.is_zero() {
        return 0;
    }
    let ms = period.as_secs_f64() * 1000.0;
    ((ms / f64::from(reg::BUS_WATCHDOG_UNIT_MS)).ceil() as u8).clamp(1, 127)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_read_with_their_numbers() {
        let e = BusError::new(ErrorKind::Status { code: 6 }, "write goal", Some(5), "");
        assert_eq!(e.to_string(), "write goal: servo 5: data limit error (status 0x06)");
        assert_eq!(e.kind(), ErrorKind::Status { code: 6 });
        let t = BusError::new(ErrorKind::Timeout, "fast sync read of 23 servos", Some(7), "2.10 ms");
        assert_eq!(t.to_string(), "fast sync read of 23 servos: servo 7: timeout (2.10 ms)");
    }

    #[test]
    fn watchdog_units_round_up() {
        assert_eq!(watchdog_units(Duration::ZERO), 0);
        assert_eq!(watchdog_units(Duration::from_millis(1)), 1);
        assert_eq!(watchdog_units(Duration::from_millis(100)), 5);
        assert_eq!(watchdog_units(Duration::from_millis(101)), 6);
        assert_eq!(watchdog_units(Duration::from_secs(10)), 127);
    }
}
