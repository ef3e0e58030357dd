//! The serial port under the Dynamixel backend, watched for the device going away.
//!
//! rustypot reports a failed write as a timeout and keeps no I/O error of a read it retried, so
//! from its errors alone an unplugged adapter looks like a servo that did not answer. This port
//! remembers whether any call since the last [`ObservedPort::take_gone`] failed the way a
//! vanished device fails (EIO, ENXIO, ENODEV, a closed pty), so the backend can report the
//! transaction as `Disconnected` — and the loop can reconnect instead of waiting for replies.

use std::cell::Cell;
use std::io::{self, Read, Write};
use std::time::Duration;

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

/// Bytes of a reply kept for [`ObservedPort::reply_fault`].
const KEPT: usize = 64;

/// A port that notes device-gone errors, and the first bytes read after each write (the reply
/// to it), so a reply rustypot only calls "not answered" can be told apart from a garbled one.
pub struct ObservedPort {
    inner: Box<dyn SerialPort>,
    gone: Cell<bool>,
    reply: [u8; KEPT],
    reply_len: usize,
}

/// What was wrong with a reply that did not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyFault {
    /// Nothing came back.
    Silent,
    /// A status packet whose CRC does not match.
    Checksum,
    /// Bytes that are not a status packet.
    Malformed,
}

impl ObservedPort {
    #[must_use]
    pub fn new(inner: Box<dyn SerialPort>) -> ObservedPort {
        ObservedPort { inner, gone: Cell::new(false), reply: [0; KEPT], reply_len: 0 }
    }

    /// What came back after the last write, for a reply that did not parse: nothing, a status
    /// packet with a bad CRC, or something else.
    #[must_use]
    pub fn reply_fault(&self) -> ReplyFault {
        let r = &self.reply[..self.reply_len];
        if r.is_empty() {
            return ReplyFault::Silent;
        }
        if r.len() >= 11 && r[..4] == [0xFF, 0xFF, 0xFD, 0x00] {
            let end = 7 + usize::from(u16::from_le_bytes([r[5], r[6]]));
            if end <= r.len() && end >= 9 {
                let crc = u16::from_le_bytes([r[end - 2], r[end - 1]]);
                if crc != crc16(&r[..end - 2]) {
                    return ReplyFault::Checksum;
                }
            }
        }
        ReplyFault::Malformed
    }

    /// Whether a call failed as a vanished device does since the last call of this; clears it.
    pub fn take_gone(&self) -> bool {
        self.gone.replace(false)
    }

    fn note_io<T>(&self, r: io::Result<T>) -> io::Result<T> {
        if let Err(e) = &r
            && io_error_is_gone(e)
        {
            self.gone.set(true);
        }
        r
    }

    fn note<T>(&self, r: serialport::Result<T>) -> serialport::Result<T> {
        if let Err(e) = &r
            && serial_error_is_gone(e)
        {
            self.gone.set(true);
        }
        r
    }
}

/// EIO: a pty whose master closed, an unplugged USB adapter; ENXIO/ENODEV: device gone.
#[must_use]
pub fn io_error_is_gone(e: &io::Error) -> bool {
    const EIO: i32 = 5;
    const ENXIO: i32 = 6;
    const ENODEV: i32 = 19;
    matches!(
        e.kind(),
        io::ErrorKind::BrokenPipe
            | io::ErrorKind::NotConnected
            | io::ErrorKind::UnexpectedEof
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    ) || matches!(e.raw_os_error(), Some(EIO | ENXIO | ENODEV))
}

/// serialport turns most errnos into `Unknown` with nix's description as the only trace, so the
/// device-gone ones are recognised by that text.
#[must_use]
pub fn serial_error_is_gone(e: &serialport::Error) -> bool {
    const GONE: [&str; 3] = ["I/O error", "No such device or address", "No such device"];
    match e.kind() {
        serialport::ErrorKind::NoDevice => true,
        serialport::ErrorKind::Io(k) => io_error_is_gone(&io::Error::from(k)),
        serialport::ErrorKind::Unknown => GONE.contains(&e.description.as_str()),
        serialport::ErrorKind::InvalidInput => false,
    }
}

/// CRC-16/BUYPASS (polynomial 0x8005), the Protocol 2.0 packet CRC.
#[must_use]
pub fn crc16(data: &[u8]) -> u16 {
    crc16_update(0, data)
}

/// [`crc16`] continued over more bytes.
#[must_use]
pub fn crc16_update(crc: u16, data: &[u8]) -> u16 {
    data.iter().fold(crc, |crc, &b| (crc << 8) ^ CRC16_TABLE[usize::from((crc >> 8) as u8 ^ b)])
}

/// [`crc16`] a byte at a time: entry `i` is the CRC register after shifting `i` through it.
const CRC16_TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x8005 } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

impl Read for ObservedPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let r = self.inner.read(buf);
        if let Ok(n) = r {
            let keep = n.min(KEPT - self.reply_len);
            self.reply[self.reply_len..self.reply_len + keep].copy_from_slice(&buf[..keep]);
            self.reply_len += keep;
        }
        self.note_io(r)
    }
}

impl Write for ObservedPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.reply_len = 0;
        let r = self.inner.write(buf);
        self.note_io(r)
    }

    fn flush(&mut self) -> io::Result<()> {
        let r = self.inner.flush();
        self.note_io(r)
    }
}

impl SerialPort for ObservedPort {
    fn name(&self) -> Option<String> {
        self.inner.name()
    }
    fn baud_rate(&self) -> serialport::Result<u32> {
        self.note(self.inner.baud_rate())
    }
    fn data_bits(&self) -> serialport::Result<DataBits> {
        self.note(self.inner.data_bits())
    }
    fn flow_control(&self) -> serialport::Result<FlowControl> {
        self.note(self.inner.flow_control())
    }
    fn parity(&self) -> serialport::Result<Parity> {
        self.note(self.inner.parity())
    }
    fn stop_bits(&self) -> serialport::Result<StopBits> {
        self.note(self.inner.stop_bits())
    }
    fn timeout(&self) -> Duration {
        self.inner.timeout()
    }
    fn set_baud_rate(&mut self, baud_rate: u32) -> serialport::Result<()> {
        let r = self.inner.set_baud_rate(baud_rate);
        self.note(r)
    }
    fn set_data_bits(&mut self, data_bits: DataBits) -> serialport::Result<()> {
        let r = self.inner.set_data_bits(data_bits);
        self.note(r)
    }
    fn set_flow_control(&mut self, flow_control: FlowControl) -> serialport::Result<()> {
        let r = self.inner.set_flow_control(flow_control);
        self.note(r)
    }
    fn set_parity(&mut self, parity: Parity) -> serialport::Result<()> {
        let r = self.inner.set_parity(parity);
        self.note(r)
    }
    fn set_stop_bits(&mut self, stop_bits: StopBits) -> serialport::Result<()> {
        let r = self.inner.set_stop_bits(stop_bits);
        self.note(r)
    }
    fn set_timeout(&mut self, timeout: Duration) -> serialport::Result<()> {
        let r = self.inner.set_timeout(timeout);
        self.note(r)
    }
    fn write_request_to_send(&mut self, level: bool) -> serialport::Result<()> {
        let r = self.inner.write_request_to_send(level);
        self.note(r)
    }
    fn write_data_terminal_ready(&mut self, level: bool) -> serialport::Result<()> {
        let r = self.inner.write_data_terminal_ready(level);
        self.note(r)
    }
    fn read_clear_to_send(&mut self) -> serialport::Result<bool> {
        let r = self.inner.read_clear_to_send();
        self.note(r)
    }
    fn read_data_set_ready(&mut self) -> serialport::Result<bool> {
        let r = self.inner.read_data_set_ready();
        self.note(r)
    }
    fn read_ring_indicator(&mut self) -> serialport::Result<bool> {
        let r = self.inner.read_ring_indicator();
        self.note(r)
    }
    fn read_carrier_detect(&mut self) -> serialport::Result<bool> {
        let r = self.inner.read_carrier_detect();
        self.note(r)
    }
    fn bytes_to_read(&self) -> serialport::Result<u32> {
        self.note(self.inner.bytes_to_read())
    }
    fn bytes_to_write(&self) -> serialport::Result<u32> {
        self.note(self.inner.bytes_to_write())
    }
    fn clear(&self, buffer_to_clear: ClearBuffer) -> serialport::Result<()> {
        self.note(self.inner.clear(buffer_to_clear))
    }
    fn try_clone(&self) -> serialport::Result<Box<dyn SerialPort>> {
        self.inner.try_clone()
    }
    fn set_break(&self) -> serialport::Result<()> {
        self.note(self.inner.set_break())
    }
    fn clear_break(&self) -> serialport::Result<()> {
        self.note(self.inner.clear_break())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_of_the_reference_check_value() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
    }
}
