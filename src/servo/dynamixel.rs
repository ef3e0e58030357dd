//! The Dynamixel Protocol 2.0 backend: `rustypot` over any `serialport::SerialPort` — a real
//! U2D2 on `/dev/ttyUSB0`, a pseudo-terminal served by `flinch sim --pty`, or the simulator's
//! in-process port. Goals are clamped to the configured limits here, so none leaves the
//! controller outside them.

use std::io::{self, Read as _};
use std::path::Path;
use std::time::Duration;

use rustypot::{
    CommunicationErrorKind, DynamixelProtocolHandler, StatusError, StatusPacketError, SyncReadError,
};
use serialport::SerialPort;

use self::cycle::Cycle;
use super::bus::{Bus, BusError, ErrorKind, Reading, ServoInfo};
use super::port::{ObservedPort, ReplyFault, io_error_is_gone, serial_error_is_gone};
use super::reg;

/// Opens the bus's port again after it vanished (the same device path, a new simulator port).
pub(crate) type Reopen = Box<dyn FnMut() -> Result<Box<dyn SerialPort>, BusError> + Send>;

/// Protocol 2.0 broadcast ID.
const BROADCAST_ID: u8 = 0xFE;
/// Consecutive Fast Sync Reads with no answer at all before trying plain Sync Read.
const FAST_READ_SILENCE_LIMIT: u32 = 3;

/// A Dynamixel bus on one serial port.
pub struct DynamixelBus {
    port: ObservedPort,
    /// How to open the port again, when it can be.
    reopen: Option<Reopen>,
    dph: DynamixelProtocolHandler,
    /// Goal limits in ticks per ID; a servo without limits gets no goal.
    limits: Box<[Option<(i32, i32)>; 253]>,
    fast_sync_read: bool,
    fast_silences: u32,
    /// Fast Sync Read was abandoned for Sync Read at runtime.
    fell_back: bool,
    /// The buffers of the goal writes and position reads.
    cycle: Cycle,
}

impl DynamixelBus {
    /// A bus over an open port.
    #[must_use]
    pub(crate) fn new(port: Box<dyn SerialPort>) -> DynamixelBus {
        DynamixelBus {
            port: ObservedPort::new(port),
            reopen: None,
            dph: DynamixelProtocolHandler::v2().with_fast_sync_read(),
            limits: Box::new([None; 253]),
            fast_sync_read: true,
            fast_silences: 0,
            fell_back: false,
            cycle: Cycle::default(),
        }
    }

    /// Opens a serial device at `baud_rate`; [`Bus::reopen`] opens the same path again.
    pub fn open(path: &str, baud_rate: u32, read_timeout: Duration) -> Result<DynamixelBus, BusError> {
        let open = move |path: &str| {
            serialport::new(path, baud_rate)
                .timeout(read_timeout)
                .open()
                .map_err(|e| classify_serial(&format!("open {path} at {baud_rate} baud"), &e))
        };
        let port = open(path)?;
        let path = path.to_owned();
        Ok(DynamixelBus::new(port).with_reopen(Box::new(move || open(&path))))
    }

    /// The same bus, able to open its port again with `reopen`.
    #[must_use]
    pub(crate) fn with_reopen(mut self, reopen: Reopen) -> DynamixelBus {
        self.reopen = Some(reopen);
        self
    }

    /// Sets the tick range goals for `id` are clamped to (inclusive, low <= high).
    pub(crate) fn set_limits(&mut self, id: u8, low: i32, high: i32) {
        if let Some(slot) = self.limits.get_mut(usize::from(id)) {
            *slot = Some((low.min(high), low.max(high)));
        }
    }

    /// The clamp range of `id`, if configured.
    #[must_use]
    pub(crate) fn limits(&self, id: u8) -> Option<(i32, i32)> {
        self.limits.get(usize::from(id)).copied().flatten()
    }

    /// Chooses Fast Sync Read (firmware v45+/v46+) or plain Sync Read for position reads.
    pub(crate) fn set_fast_sync_read(&mut self, enabled: bool) {
        self.fast_sync_read = enabled;
        self.dph.set_fast_sync_read(enabled);
    }

    /// Whether position reads use Fast Sync Read.
    #[must_use]
    pub fn fast_sync_read(&self) -> bool {
        self.fast_sync_read
    }

    /// True once Fast Sync Read went unanswered and reads moved to Sync Read.
    #[must_use]
    pub fn fell_back_to_sync_read(&self) -> bool {
        self.fell_back
    }

    /// The port, e.g. to change its baud rate.
    pub fn port_mut(&mut self) -> &mut dyn SerialPort {
        &mut self.port
    }

    /// Why a request rustypot calls unanswered (Ping, Reboot: it folds every reply error into
    /// `false`) failed: `None` when nothing came back, else the port vanishing or the garbled
    /// reply's kind. A garbled reply is drained like any other.
    fn unanswered(&mut self, op: String, id: u8) -> Option<BusError> {
        if self.port.take_gone() {
            return Some(BusError::new(ErrorKind::Disconnected, op, Some(id), "the port is gone"));
        }
        let kind = match self.port.reply_fault() {
            ReplyFault::Silent => return None,
            ReplyFault::Checksum => ErrorKind::Checksum,
            ReplyFault::Malformed => ErrorKind::Malformed,
        };
        Some(self.settle(BusError::new(kind, op, Some(id), "the reply did not parse")))
    }

    /// A failed transaction's error, as `Disconnected` when the port failed as a vanished
    /// device does meanwhile (rustypot reports those as timeouts).
    fn checked(&self, err: BusError) -> BusError {
        if self.port.take_gone() && err.kind() != ErrorKind::Disconnected {
            BusError::new(
                ErrorKind::Disconnected,
                err.op,
                err.id,
                format!("the port is gone; {}", err.detail),
            )
        } else {
            err
        }
    }

    fn read_name(&self, n: usize) -> String {
        let kind = if self.fast_sync_read { "fast sync read" } else { "sync read" };
        format!("{kind} of {n} servos")
    }
}

impl Bus for DynamixelBus {
    fn read_positions(&mut self, ids: &[u8], out: &mut [Reading]) -> Result<(), BusError> {
        debug_assert_eq!(ids.len(), out.len());
        self.port.take_gone();
        let (addr, width) = (reg::PRESENT_POSITION.addr, reg::PRESENT_POSITION.width());
        let result = if self.dph.fast_sync_read_enabled() {
            self.cycle.fast_sync_read(&mut self.port, ids, addr, width).map(|()| None)
        } else {
            self.dph.sync_read_with_error(&mut self.port, ids, addr, width).map(Some)
        };
        let replies = match result {
            Ok(r) => {
                self.fast_silences = 0;
                r
            }
            Err(e) => {
                let op = self.read_name(ids.len());
                let err = self.checked(classify(&op, e.as_ref()));
                let silent = err.kind() == ErrorKind::Timeout && err.id == ids.first().copied();
                if self.fast_sync_read && silent {
                    self.fast_silences += 1;
                    if self.fast_silences >= FAST_READ_SILENCE_LIMIT && self.try_sync_read_fallback(ids) {
                        tracing::warn!(
                            "Fast Sync Read went unanswered {FAST_READ_SILENCE_LIMIT} times but Sync Read works: \
                             reading positions with Sync Read from now on (update the servos' firmware)"
                        );
                    }
                }
                return Err(self.settle(err));
            }
        };
        let n = ids.len();
        for (i, (slot, &id)) in out.iter_mut().zip(ids).enumerate() {
            let (bytes, status) = match &replies {
                Some(replies) => match replies.get(i) {
                    Some((bytes, status)) => (&bytes[..], *status),
                    None => break,
                },
                None => (self.cycle.data(i, width), StatusError::new(self.cycle.error_byte(i, width))),
            };
            let raw: [u8; 4] = servo_data(|| self.read_name(n), id, bytes, status.v2_instruction_error())?;
            *slot = Reading { ticks: i32::from_le_bytes(raw), alert: status.v2_alert() };
        }
        Ok(())
    }

    fn write_goals(&mut self, ids: &[u8], goals: &[i32]) -> Result<(), BusError> {
        debug_assert_eq!(ids.len(), goals.len());
        for &id in ids.iter().take(goals.len()) {
            if self.limits(id).is_none() {
                return Err(BusError::new(
                    ErrorKind::Invalid,
                    "sync write goals",
                    Some(id),
                    "no limits configured",
                ));
            }
        }
        self.port.take_gone();
        let limits = &self.limits;
        let clamped = ids.iter().zip(goals).map(|(&id, &goal)| {
            let (low, high) = limits[usize::from(id)].expect("checked above");
            goal.clamp(low, high) as u32
        });
        let result = if ids.is_empty() || goals.is_empty() {
            // rustypot's own path, whatever it does with no servos.
            self.dph.sync_write(&mut self.port, ids, reg::GOAL_POSITION.addr, &[])
        } else {
            self.cycle.sync_write(
                &mut self.port,
                ids,
                reg::GOAL_POSITION.addr,
                reg::GOAL_POSITION.width(),
                clamped,
            )
        };
        result.map_err(|e| {
            self.checked(classify_write(&format!("sync write goals of {} servos", ids.len()), e.as_ref()))
        })
    }

    fn ping(&mut self, id: u8) -> Result<Option<ServoInfo>, BusError> {
        self.port.take_gone();
        let answered = self
            .dph
            .ping(&mut self.port, id)
            .map_err(|e| self.checked(with_id(classify(&format!("ping {id}"), e.as_ref()), id)))?;
        if !answered {
            return match self.unanswered(format!("ping {id}"), id) {
                Some(e) => Err(e),
                None => Ok(None),
            };
        }
        self.identify(id).map(Some)
    }

    fn scan(&mut self) -> Result<Vec<ServoInfo>, BusError> {
        self.port.take_gone();
        let ids = self
            .dph
            .broadcast_ping(&mut self.port)
            .map_err(|e| self.checked(classify("broadcast ping", e.as_ref())))?;
        let mut found = Vec::with_capacity(ids.len());
        for id in ids {
            found.push(self.identify(id)?);
        }
        found.sort_by_key(|s| s.id);
        found.dedup_by_key(|s| s.id);
        Ok(found)
    }

    fn read_register(&mut self, id: u8, addr: u8, len: u8) -> Result<u32, BusError> {
        let op = format!("read {len} bytes at {addr}");
        self.port.take_gone();
        let (bytes, status) = self
            .dph
            .read_with_error(&mut self.port, id, addr, len)
            .map_err(|e| self.checked(with_id(classify(&op, e.as_ref()), id)))
            .map_err(|e| self.settle(e))?;
        let code = status.v2_instruction_error();
        if code != 0 {
            return Err(BusError::new(ErrorKind::Status { code }, op, Some(id), ""));
        }
        if bytes.len() != usize::from(len) {
            return Err(BusError::new(
                ErrorKind::Malformed,
                op,
                Some(id),
                format!("{} data bytes", bytes.len()),
            ));
        }
        let mut raw = [0u8; 4];
        raw[..bytes.len().min(4)].copy_from_slice(&bytes[..bytes.len().min(4)]);
        Ok(u32::from_le_bytes(raw))
    }

    fn write_register(&mut self, id: u8, addr: u8, len: u8, value: u32) -> Result<(), BusError> {
        let op = format!("write {value} ({len} bytes) at {addr}");
        let bytes = &value.to_le_bytes()[..usize::from(len.min(4))];
        self.port.take_gone();
        let status = self
            .dph
            .write_with_error(&mut self.port, id, addr, bytes)
            .map_err(|e| self.checked(with_id(classify(&op, e.as_ref()), id)))
            .map_err(|e| self.settle(e))?;
        match status.v2_instruction_error() {
            0 => Ok(()),
            code => Err(BusError::new(ErrorKind::Status { code }, op, Some(id), "")),
        }
    }

    fn sync_write_register(&mut self, ids: &[u8], addr: u8, len: u8, values: &[u32]) -> Result<(), BusError> {
        let data: Vec<Vec<u8>> =
            values.iter().map(|v| v.to_le_bytes()[..usize::from(len.min(4))].to_vec()).collect();
        self.port.take_gone();
        self.dph.sync_write(&mut self.port, ids, addr, &data).map_err(|e| {
            self.checked(classify_write(&format!("sync write at {addr} to {} servos", ids.len()), e.as_ref()))
        })
    }

    fn read_u8s(&mut self, ids: &[u8], register: reg::Register<u8>, out: &mut [u8]) -> Result<(), BusError> {
        debug_assert_eq!(ids.len(), out.len());
        let addr = register.addr;
        let op = format!("{} of address {addr} from {} servos", self.read_name(ids.len()), ids.len());
        self.port.take_gone();
        let replies = self
            .dph
            .sync_read_with_error(&mut self.port, ids, addr, 1)
            .map_err(|e| self.checked(classify(&op, e.as_ref())))
            .map_err(|e| self.settle(e))?;
        for ((slot, (bytes, status)), &id) in out.iter_mut().zip(&replies).zip(ids) {
            let [byte] = servo_data(|| op.clone(), id, bytes, status.v2_instruction_error())?;
            *slot = byte;
        }
        Ok(())
    }

    fn reopen(&mut self) -> Result<(), BusError> {
        let Some(reopen) = self.reopen.as_mut() else {
            return Err(BusError::new(
                ErrorKind::Invalid,
                "reopen the port",
                None,
                "this port cannot be reopened",
            ));
        };
        let timeout = self.port.timeout();
        let mut port = reopen()?;
        port.set_timeout(timeout).map_err(|e| classify_serial("set read timeout", &e))?;
        self.port = ObservedPort::new(port);
        Ok(())
    }

    fn torque_off_all(&mut self) -> Result<(), BusError> {
        // A broadcast Write gets no status, so the read that follows it times out: that is the
        // expected outcome, not a failure.
        let timeout = self.port.timeout();
        self.port.take_gone();
        let _ = self.port.set_timeout(Duration::from_millis(1));
        let result = self.dph.write(&mut self.port, BROADCAST_ID, reg::TORQUE_ENABLE.addr, &[0]);
        let _ = self.port.set_timeout(timeout);
        match result {
            Ok(()) => Ok(()),
            Err(e) => {
                let err = self.checked(classify("broadcast torque off", e.as_ref()));
                if err.kind() == ErrorKind::Timeout { Ok(()) } else { Err(err) }
            }
        }
    }

    fn reboot(&mut self, id: u8) -> Result<(), BusError> {
        self.port.take_gone();
        match self.dph.reboot(&mut self.port, id) {
            Ok(true) => Ok(()),
            Ok(false) => Err(self
                .unanswered("reboot".into(), id)
                .unwrap_or_else(|| BusError::new(ErrorKind::Timeout, "reboot", Some(id), "no status"))),
            Err(e) => Err(self.checked(with_id(classify("reboot", e.as_ref()), id))),
        }
    }

    fn use_fast_sync_read(&mut self, enabled: bool) {
        self.set_fast_sync_read(enabled);
    }

    fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), BusError> {
        self.port.set_timeout(timeout).map_err(|e| classify_serial("set read timeout", &e))
    }
}

impl DynamixelBus {
    /// Model number and firmware of a servo that answered a ping (one Read of addresses 0–6:
    /// rustypot's ping reports only whether a status came back).
    fn identify(&mut self, id: u8) -> Result<ServoInfo, BusError> {
        let op = format!("read model of {id}");
        let (bytes, status) = self
            .dph
            .read_with_error(&mut self.port, id, reg::MODEL_NUMBER.addr, reg::IDENTITY_BYTES)
            .map_err(|e| self.checked(with_id(classify(&op, e.as_ref()), id)))
            .map_err(|e| self.settle(e))?;
        let code = status.v2_instruction_error();
        if code != 0 {
            return Err(BusError::new(ErrorKind::Status { code }, op, Some(id), ""));
        }
        if bytes.len() != usize::from(reg::IDENTITY_BYTES) {
            return Err(BusError::new(
                ErrorKind::Malformed,
                op,
                Some(id),
                format!("{} data bytes", bytes.len()),
            ));
        }
        Ok(ServoInfo {
            id,
            model_number: u16::from_le_bytes([bytes[0], bytes[1]]),
            firmware: bytes[usize::from(reg::FIRMWARE_VERSION.addr)],
        })
    }

    /// After a reply that did not parse or failed its CRC, the rest of it (and any junk) may
    /// still be arriving: wait for the line to go quiet, so the next transaction does not read
    /// the leftovers as its own reply.
    fn settle(&mut self, err: BusError) -> BusError {
        if matches!(err.kind(), ErrorKind::Malformed | ErrorKind::Checksum) {
            let timeout = self.port.timeout();
            let _ = self.port.set_timeout(Duration::from_millis(2));
            let mut junk = [0u8; 256];
            for _ in 0..64 {
                match self.port.read(&mut junk) {
                    Ok(n) if n > 0 => {}
                    _ => break,
                }
            }
            let _ = self.port.set_timeout(timeout);
        }
        err
    }

    fn try_sync_read_fallback(&mut self, ids: &[u8]) -> bool {
        self.dph.set_fast_sync_read(false);
        let ok = self
            .dph
            .sync_read_with_error(
                &mut self.port,
                ids,
                reg::PRESENT_POSITION.addr,
                reg::PRESENT_POSITION.width(),
            )
            .is_ok();
        if ok {
            self.fast_sync_read = false;
            self.fell_back = true;
        } else {
            self.dph.set_fast_sync_read(true);
        }
        self.fast_silences = 0;
        ok
    }
}

/// One servo's part of a sync read: its status error, or its `N` data bytes (`op` names the
/// read in an error).
fn servo_data<const N: usize>(
    op: impl FnOnce() -> String,
    id: u8,
    bytes: &[u8],
    code: u8,
) -> Result<[u8; N], BusError> {
    if code != 0 {
        return Err(BusError::new(ErrorKind::Status { code }, op(), Some(id), ""));
    }
    <[u8; N]>::try_from(bytes).map_err(|_| {
        BusError::new(ErrorKind::Malformed, op(), Some(id), format!("{} data bytes", bytes.len()))
    })
}

fn with_id(mut e: BusError, id: u8) -> BusError {
    e.id.get_or_insert(id);
    e
}

/// Maps a rustypot error (boxed) onto a [`BusError`].
fn classify(op: &str, err: &(dyn std::error::Error + 'static)) -> BusError {
    if let Some(e) = err.downcast_ref::<SyncReadError>() {
        return with_id(classify(op, e.cause.as_ref()), e.id);
    }
    if let Some(k) = err.downcast_ref::<CommunicationErrorKind>() {
        let kind = match k {
            CommunicationErrorKind::ChecksumError => ErrorKind::Checksum,
            CommunicationErrorKind::ParsingError | CommunicationErrorKind::IncorrectId(..) => {
                ErrorKind::Malformed
            }
            CommunicationErrorKind::TimeoutError => ErrorKind::Timeout,
            CommunicationErrorKind::Unsupported => ErrorKind::Invalid,
        };
        return BusError::new(kind, op, None, k.to_string());
    }
    if let Some(e) = err.downcast_ref::<StatusPacketError>() {
        let code = e.status.v2_instruction_error();
        return BusError::new(ErrorKind::Status { code }, op, Some(e.id), "");
    }
    if let Some(e) = err.downcast_ref::<io::Error>() {
        return BusError::new(io_kind(e), op, None, e.to_string());
    }
    if let Some(e) = err.downcast_ref::<serialport::Error>() {
        return classify_serial(op, e);
    }
    BusError::new(ErrorKind::Io, op, None, err.to_string())
}

/// rustypot reports a failed port write as a timeout; for an instruction that expects no reply
/// (Sync Write) a "timeout" can only be the port refusing the bytes.
fn classify_write(op: &str, err: &(dyn std::error::Error + 'static)) -> BusError {
    let e = classify(op, err);
    if e.kind() == ErrorKind::Timeout {
        BusError::new(ErrorKind::Disconnected, op, e.id, "the port refused the write")
    } else {
        e
    }
}

fn classify_serial(op: &str, e: &serialport::Error) -> BusError {
    let kind = match e.kind() {
        _ if serial_error_is_gone(e) => ErrorKind::Disconnected,
        serialport::ErrorKind::Io(k) => io_kind(&io::Error::from(k)),
        _ => ErrorKind::Io,
    };
    BusError::new(kind, op, None, e.to_string())
}

fn io_kind(e: &io::Error) -> ErrorKind {
    match e.kind() {
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => ErrorKind::Timeout,
        _ if io_error_is_gone(e) => ErrorKind::Disconnected,
        _ => ErrorKind::Io,
    }
}

/// The USB latency timer of the serial adapter behind `port_path`, in ms, when the kernel
/// exposes it (`/sys/bus/usb-serial/devices/<tty>/latency_timer`, FTDI adapters such as the
/// U2D2).
#[must_use]
pub(crate) fn usb_latency_timer_ms(port_path: &Path) -> Option<u32> {
    let real = std::fs::canonicalize(port_path).ok()?;
    let tty = real.file_name()?.to_str()?;
    let text = std::fs::read_to_string(format!("/sys/bus/usb-serial/devices/{tty}/latency_timer")).ok()?;
    text.trim().parse().ok()
}

/// A warning with the fix when the adapter's latency timer is above 1 ms, else `None`.
#[must_use]
pub fn latency_timer_warning(port_path: &Path) -> Option<String> {
    let ms = usb_latency_timer_ms(port_path)?;
    (ms > 1).then(|| {
        let tty = std::fs::canonicalize(port_path)
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "ttyUSB0".into());
        format!(
            "{}: the USB latency timer is {ms} ms, so every read waits up to {ms} ms; set it to 1 ms with \
             `echo 1 | sudo tee /sys/bus/usb-serial/devices/{tty}/latency_timer`, or permanently with the udev \
             rule in config/system/ (ACTION==\"add\", SUBSYSTEM==\"usb-serial\", DRIVER==\"ftdi_sio\", \
             ATTR{{latency_timer}}=\"1\")",
            port_path.display()
        )
    })
}

mod cycle;
#[cfg(test)]
mod tests;
