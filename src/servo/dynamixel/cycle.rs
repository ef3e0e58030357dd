//! The two transactions of every control cycle, Sync Write of the goals and Fast Sync Read of
//! the positions, done the way rustypot 1.13 does them (the same bytes on the wire, the same
//! reads and waits, the same errors), in buffers kept between cycles and with the reply's CRC
//! computed in one pass.
//!
//! rustypot's versions allocate the packet, each parameter and each servo's data, and check
//! each servo's CRC from the start of the packet again; at a few hundred cycles a second that
//! is most of the client's share of a cycle.

use std::error::Error;
use std::io;
use std::time::Duration;

use rustypot::{CommunicationErrorKind, SyncReadError};
use serialport::SerialPort;

use crate::servo::port::crc16_update;

type Result<T> = std::result::Result<T, Box<dyn Error>>;

const BROADCAST_ID: u8 = 0xFE;
const HEADER_SIZE: usize = 7;
/// Header and the status instruction 0x55 in front of a Fast Sync Read reply's blocks.
const BODY_START: usize = HEADER_SIZE + 1;
const SYNC_WRITE: u8 = 0x83;
const FAST_SYNC_READ: u8 = 0x8A;
/// rustypot drains leftover input before a request up to this many times, waiting this long
/// after each.
const MAX_FLUSH_RETRIES: usize = 3;
const FLUSH_RETRY_DELAY: Duration = Duration::from_millis(5);

/// The buffers of the two transactions, kept between cycles.
#[derive(Default)]
pub(super) struct Cycle {
    /// Parameters of the request being built, before stuffing.
    params: Vec<u8>,
    /// The request as it goes on the wire.
    packet: Vec<u8>,
    /// The reply as it came off the wire.
    reply: Vec<u8>,
}

impl Cycle {
    /// Sync Write of `values` (each `width` bytes, little-endian) at `addr` to `ids`, in pairs
    /// (the shorter of the two lists counts). At least one pair.
    pub(super) fn sync_write(
        &mut self,
        port: &mut dyn SerialPort,
        ids: &[u8],
        addr: u8,
        width: u8,
        values: impl Iterator<Item = u32>,
    ) -> Result<()> {
        self.params.clear();
        self.params.extend_from_slice(&u16::from(addr).to_le_bytes());
        self.params.extend_from_slice(&u16::from(width).to_le_bytes());
        for (&id, value) in ids.iter().zip(values) {
            self.params.push(id);
            self.params.extend_from_slice(&value.to_le_bytes()[..usize::from(width)]);
        }
        self.send(port, SYNC_WRITE)
    }

    /// Fast Sync Read of `length` bytes at `addr` from `ids`. On success `data(i)` is servo
    /// `i`'s bytes and [`Cycle::error_byte`] its status error byte.
    pub(super) fn fast_sync_read(
        &mut self,
        port: &mut dyn SerialPort,
        ids: &[u8],
        addr: u8,
        length: u8,
    ) -> Result<()> {
        self.params.clear();
        self.params.extend_from_slice(&u16::from(addr).to_le_bytes());
        self.params.extend_from_slice(&u16::from(length).to_le_bytes());
        self.params.extend_from_slice(ids);
        self.send(port, FAST_SYNC_READ)?;
        self.reply.clear();
        read_until_timeout(port, &mut self.reply, HEADER_SIZE)?;
        if self.reply.len() == HEADER_SIZE && self.reply[..4] == [0xFF, 0xFF, 0xFD, 0x00] {
            let payload = usize::from(u16::from_le_bytes([self.reply[5], self.reply[6]]));
            read_until_timeout(port, &mut self.reply, payload)?;
        }
        check_fast_reply(&self.reply, ids, length)
    }

    /// Servo `i`'s data in the last Fast Sync Read reply that checked out.
    pub(super) fn data(&self, i: usize, length: u8) -> &[u8] {
        let block = BODY_START + i * (usize::from(length) + 4);
        &self.reply[block + 2..block + 2 + usize::from(length)]
    }

    /// Servo `i`'s status error byte in the last Fast Sync Read reply that checked out.
    pub(super) fn error_byte(&self, i: usize, length: u8) -> u8 {
        self.reply[BODY_START + i * (usize::from(length) + 4)]
    }

    /// Frames the parameters as a broadcast `instruction` and sends it, after draining leftover
    /// input.
    fn send(&mut self, port: &mut dyn SerialPort, instruction: u8) -> Result<()> {
        self.packet.clear();
        self.packet.extend_from_slice(&[0xFF, 0xFF, 0xFD, 0x00, BROADCAST_ID, 0, 0, instruction]);
        stuff_into(&self.params, &mut self.packet);
        let len = (self.packet.len() - HEADER_SIZE - 1) as u16 + 3;
        self.packet[5..7].copy_from_slice(&len.to_le_bytes());
        let crc = crc16_update(0, &self.packet);
        self.packet.extend_from_slice(&crc.to_le_bytes());
        flush_if_needed(port)?;
        match port.write_all(&self.packet) {
            Ok(()) => Ok(()),
            Err(_) => Err(Box::new(CommunicationErrorKind::TimeoutError)),
        }
    }
}

/// Appends `data` with Protocol 2.0 byte stuffing: an `FD` after every `FF FF FD`.
fn stuff_into(data: &[u8], out: &mut Vec<u8>) {
    // Length of the FF FF FD prefix matched so far.
    let mut run = 0u8;
    for &b in data {
        out.push(b);
        run = match (run, b) {
            (0 | 1, 0xFF) => run + 1,
            (2, 0xFF) => 2,
            (2, 0xFD) => {
                out.push(0xFD);
                0
            }
            (_, 0xFF) => 1,
            _ => 0,
        };
    }
}

/// Input left over from an earlier reply is read and dropped, a few times if more keeps coming.
fn flush_if_needed(port: &mut dyn SerialPort) -> Result<()> {
    for _ in 0..MAX_FLUSH_RETRIES {
        let n = port.bytes_to_read()? as usize;
        if n == 0 {
            return Ok(());
        }
        let n = port.bytes_to_read()? as usize;
        if n > 0 {
            let mut junk = vec![0u8; n];
            port.read_exact(&mut junk)?;
        }
        std::thread::sleep(FLUSH_RETRY_DELAY);
    }
    if port.bytes_to_read()? == 0 { Ok(()) } else { Err(Box::new(CommunicationErrorKind::TimeoutError)) }
}

/// Appends up to `len` bytes, fewer if the port times out first.
fn read_until_timeout(port: &mut dyn SerialPort, data: &mut Vec<u8>, len: usize) -> Result<()> {
    let start = data.len();
    data.resize(start + len, 0);
    let mut filled = 0;
    while filled < len {
        match port.read(&mut data[start + filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == io::ErrorKind::TimedOut => break,
            Err(e) => {
                data.truncate(start + filled);
                return Err(Box::new(e));
            }
        }
    }
    data.truncate(start + filled);
    Ok(())
}

/// Checks a Fast Sync Read reply: `FF FF FD 00 FE LEN 55`, then per id in order
/// `ERR ID DATA(length) CRC`, each CRC the running CRC of the packet through its block.
/// A failure is pinned on the servo at that place in the packet (the header on the first).
fn check_fast_reply(data: &[u8], ids: &[u8], length: u8) -> Result<()> {
    let block_size = usize::from(length) + 4;
    let expected = BODY_START + ids.len() * block_size;
    let at = |i: usize, kind: CommunicationErrorKind| -> Box<dyn Error> {
        match ids.get(i) {
            Some(&id) => Box::new(SyncReadError { id, cause: Box::new(kind) }),
            None => Box::new(kind),
        }
    };
    if data.len() > expected {
        return Err(Box::new(CommunicationErrorKind::ParsingError));
    }
    if data.len() >= 4 && data[..4] != [0xFF, 0xFF, 0xFD, 0x00] {
        return Err(at(0, CommunicationErrorKind::ParsingError));
    }
    if data.len() < BODY_START {
        return Err(at(0, CommunicationErrorKind::TimeoutError));
    }
    let payload_length = usize::from(u16::from_le_bytes([data[5], data[6]]));
    if data[4] != BROADCAST_ID || data[7] != 0x55 || payload_length != expected - HEADER_SIZE {
        return Err(at(0, CommunicationErrorKind::ParsingError));
    }
    let mut crc = 0;
    let mut checked = 0;
    for (i, &id) in ids.iter().enumerate() {
        let block = BODY_START + i * block_size;
        let crc_at = block + 2 + usize::from(length);
        if data.len() < crc_at + 2 {
            return Err(at(i, CommunicationErrorKind::TimeoutError));
        }
        crc = crc16_update(crc, &data[checked..crc_at]);
        checked = crc_at;
        if u16::from_le_bytes([data[crc_at], data[crc_at + 1]]) != crc {
            return Err(at(i, CommunicationErrorKind::ChecksumError));
        }
        if data[block + 1] != id {
            return Err(at(i, CommunicationErrorKind::IncorrectId(id, data[block + 1])));
        }
    }
    Ok(())
}
