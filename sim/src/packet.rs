//! Protocol 2.0 framing, servo side: an instruction-packet parser working on a byte stream and
//! the status-packet encoders.
//!
//! Wire format (ROBOTIS e-manual, Protocol 2.0):
//! `FF FF FD 00 | ID | LEN_L LEN_H | INST | params… | CRC_L CRC_H`, LEN = params + 3.
//! Wherever `FF FF FD` appears from INST to the last parameter the sender inserts a `FD`; LEN and
//! the CRC cover the stuffed bytes. Fast Sync/Bulk Read replies are not stuffed.

use crate::crc;

/// Header and reserved byte that open every packet.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Packet ID addressing every servo.
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest whole packet (header to CRC) the parser accepts. The ROBOTIS SDK's buffers are this
/// size; a LEN claiming more is garbage, and waiting for it would stall the bus.
pub const MAX_PACKET_BYTES: usize = 1024;
/// A servo drops a partly received packet when two bytes arrive more than 1.5 ms apart.
pub const INTER_BYTE_TIMEOUT_NS: u64 = 1_500_000;
/// Bit 7 of a status packet's ERR byte: the servo has a hardware error (read Hardware Error
/// Status, address 70). The instruction was still executed, so it is not a communication error.
pub const ALERT: u8 = 0x80;

/// Bytes of header, ID and LEN in front of INST.
const PREFIX_BYTES: usize = 7;
/// Smallest legal LEN: INST and the two CRC bytes.
const MIN_LEN: usize = 3;

/// Instruction codes of Protocol 2.0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Instruction {
    Ping = 0x01,
    Read = 0x02,
    Write = 0x03,
    RegWrite = 0x04,
    Action = 0x05,
    FactoryReset = 0x06,
    Reboot = 0x08,
    Clear = 0x10,
    ControlTableBackup = 0x20,
    Status = 0x55,
    SyncRead = 0x82,
    SyncWrite = 0x83,
    FastSyncRead = 0x8A,
    BulkRead = 0x92,
    BulkWrite = 0x93,
    FastBulkRead = 0x9A,
}

impl Instruction {
    /// Every instruction, in code order.
    pub const ALL: [Instruction; 16] = [
        Instruction::Ping,
        Instruction::Read,
        Instruction::Write,
        Instruction::RegWrite,
        Instruction::Action,
        Instruction::FactoryReset,
        Instruction::Reboot,
        Instruction::Clear,
        Instruction::ControlTableBackup,
        Instruction::Status,
        Instruction::SyncRead,
        Instruction::SyncWrite,
        Instruction::FastSyncRead,
        Instruction::BulkRead,
        Instruction::BulkWrite,
        Instruction::FastBulkRead,
    ];

    /// The instruction with this code, if Protocol 2.0 defines one.
    #[must_use]
    pub fn from_code(code: u8) -> Option<Instruction> {
        Instruction::ALL.into_iter().find(|i| i.code() == code)
    }

    #[must_use]
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Instructions answered at Status Return Level 1 (besides Ping, which is always answered).
    #[must_use]
    pub fn is_read(self) -> bool {
        matches!(
            self,
            Instruction::Read
                | Instruction::SyncRead
                | Instruction::BulkRead
                | Instruction::FastSyncRead
                | Instruction::FastBulkRead
        )
    }
}

/// Error numbers of a status packet's ERR byte (bits 0–6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ErrorCode {
    ResultFail = 0x01,
    InstructionError = 0x02,
    CrcError = 0x03,
    DataRangeError = 0x04,
    DataLengthError = 0x05,
    DataLimitError = 0x06,
    AccessError = 0x07,
}

impl ErrorCode {
    #[must_use]
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The error number in an ERR byte, ignoring the Alert bit.
    #[must_use]
    pub fn from_err_byte(err: u8) -> Option<ErrorCode> {
        match err & !ALERT {
            0x01 => Some(ErrorCode::ResultFail),
            0x02 => Some(ErrorCode::InstructionError),
            0x03 => Some(ErrorCode::CrcError),
            0x04 => Some(ErrorCode::DataRangeError),
            0x05 => Some(ErrorCode::DataLengthError),
            0x06 => Some(ErrorCode::DataLimitError),
            0x07 => Some(ErrorCode::AccessError),
            _ => None,
        }
    }
}

/// A received instruction packet with its CRC checked and its byte stuffing removed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstructionPacket {
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

/// What the parser found in the byte stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Frame {
    Packet(InstructionPacket),
    /// A well-formed packet whose CRC does not match; a servo with this ID answers CRC Error.
    BadCrc {
        id: u8,
        instruction: u8,
        received: u16,
        computed: u16,
    },
}

/// Counters of what the parser threw away.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParserStats {
    /// Bytes skipped while hunting for a header.
    pub skipped_bytes: u64,
    /// Packets with a bad CRC.
    pub bad_crc: u64,
    /// Headers with an impossible ID or LEN.
    pub bad_headers: u64,
    /// Partial packets dropped by the 1.5 ms inter-byte timeout.
    pub timeouts: u64,
}

/// Incremental instruction-packet parser: feed bytes with their arrival times, take frames.
///
/// It hunts for `FF FF FD 00`, rejects impossible IDs (`FD`, `FF`) and LEN values (< 3 or a
/// packet larger than [`MAX_PACKET_BYTES`]), checks the CRC over the stuffed bytes and only then
/// removes the stuffing. After a bad header or CRC it resumes hunting one byte after the false
/// header, so a valid packet hidden behind garbage is still found. A partial packet is dropped
/// when the next byte arrives more than [`INTER_BYTE_TIMEOUT_NS`] after the previous one.
#[derive(Clone, Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
    last_byte_ns: Option<u64>,
    stats: ParserStats,
    /// The buffer starts with a valid header of a packet this long, still arriving (0: not
    /// known): until then [`Parser::next_frame`] has nothing to look at anew.
    awaiting: usize,
}

impl Parser {
    #[must_use]
    pub fn new() -> Parser {
        Parser::default()
    }

    /// Appends one byte that finished arriving at `at_ns`.
    pub fn push(&mut self, byte: u8, at_ns: u64) {
        if let Some(last) = self.last_byte_ns
            && at_ns.saturating_sub(last) > INTER_BYTE_TIMEOUT_NS
            && !self.buf.is_empty()
        {
            self.stats.timeouts += 1;
            self.buf.clear();
            self.awaiting = 0;
        }
        self.last_byte_ns = Some(at_ns);
        self.buf.push(byte);
    }

    /// Appends bytes that all finished arriving at `at_ns`.
    pub fn push_slice(&mut self, bytes: &[u8], at_ns: u64) {
        for &byte in bytes {
            self.push(byte, at_ns);
        }
    }

    /// The next complete frame in the buffer, if any.
    pub fn next_frame(&mut self) -> Option<Frame> {
        if self.buf.len() < self.awaiting {
            return None;
        }
        self.awaiting = 0;
        loop {
            let Some(start) = find_header(&self.buf) else {
                // Keep a tail that could be the start of a header.
                let keep = header_prefix_len(&self.buf);
                let drop = self.buf.len() - keep;
                self.skip(drop);
                return None;
            };
            self.skip(start);
            if self.buf.len() < PREFIX_BYTES {
                return None;
            }
            let id = self.buf[4];
            let len = usize::from(u16::from_le_bytes([self.buf[5], self.buf[6]]));
            if id == 0xFD || id == 0xFF || len < MIN_LEN || PREFIX_BYTES + len > MAX_PACKET_BYTES {
                self.stats.bad_headers += 1;
                self.skip(1);
                continue;
            }
            let total = PREFIX_BYTES + len;
            if self.buf.len() < total {
                self.awaiting = total;
                return None;
            }
            let computed = crc::checksum(&self.buf[..total - 2]);
            let received = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
            let instruction = self.buf[PREFIX_BYTES];
            if computed != received {
                self.stats.bad_crc += 1;
                self.skip(1);
                return Some(Frame::BadCrc { id, instruction, received, computed });
            }
            let params = destuff(&self.buf[PREFIX_BYTES + 1..total - 2]);
            self.buf.drain(..total);
            return Some(Frame::Packet(InstructionPacket { id, instruction, params }));
        }
    }

    /// Drops everything buffered (a port flush, a disconnect).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.awaiting = 0;
        self.last_byte_ns = None;
    }

    /// Bytes buffered but not yet part of a frame.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    #[must_use]
    pub fn stats(&self) -> ParserStats {
        self.stats
    }

    fn skip(&mut self, n: usize) {
        if n > 0 {
            self.stats.skipped_bytes += n as u64;
            self.buf.drain(..n);
        }
    }
}

fn find_header(buf: &[u8]) -> Option<usize> {
    // A packet being received already starts with its header: no scan per byte.
    if buf.starts_with(&HEADER) {
        return Some(0);
    }
    buf.windows(HEADER.len()).position(|w| w == HEADER)
}

/// Length of the longest suffix of `buf` that is a proper prefix of the header.
fn header_prefix_len(buf: &[u8]) -> usize {
    (1..HEADER.len()).rev().find(|&n| buf.len() >= n && buf[buf.len() - n..] == HEADER[..n]).unwrap_or(0)
}

/// Inserts a `FD` after every `FF FF FD` in `raw` (INST through the last parameter).
#[must_use]
pub fn stuff(raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(raw.len() + raw.len() / 3);
    for (i, &byte) in raw.iter().enumerate() {
        out.push(byte);
        if i >= 2 && raw[i - 2] == 0xFF && raw[i - 1] == 0xFF && byte == 0xFD {
            out.push(0xFD);
        }
    }
    out
}

/// Removes the `FD` that follows every `FF FF FD` in stuffed bytes.
#[must_use]
pub fn destuff(stuffed: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(stuffed.len());
    let mut i = 0;
    while i < stuffed.len() {
        out.push(stuffed[i]);
        let pattern = i >= 2 && stuffed[i - 2..=i] == [0xFF, 0xFF, 0xFD];
        if pattern && stuffed.get(i + 1) == Some(&0xFD) {
            i += 2;
        } else {
            i += 1;
        }
    }
    out
}

/// Frames `body` (INST and parameters, unstuffed) for `id`: stuffing, LEN, CRC.
fn frame(id: u8, body: &[u8]) -> Vec<u8> {
    let stuffed = stuff(body);
    let len = u16::try_from(stuffed.len() + 2).expect("packet body fits in LEN");
    let mut out = Vec::with_capacity(PREFIX_BYTES + stuffed.len() + 2);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&stuffed);
    let crc = crc::checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// An instruction packet as a host would send it (tests and tools use this).
#[must_use]
pub fn encode_instruction(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(params.len() + 1);
    body.push(instruction);
    body.extend_from_slice(params);
    frame(id, &body)
}

/// A status packet: INST `0x55`, the ERR byte, then `params`, stuffed.
#[must_use]
pub fn encode_status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(params.len() + 2);
    body.push(Instruction::Status.code());
    body.push(error);
    body.extend_from_slice(params);
    frame(id, &body)
}

/// One servo's slot in a Fast Sync Read or Fast Bulk Read reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FastSlot<'a> {
    pub error: u8,
    pub id: u8,
    pub data: &'a [u8],
}

/// LEN of a Fast Sync/Bulk Read reply carrying slots of these data lengths: Σ(n + 4) + 1
/// (per slot ERR, ID, data and a CRC; plus INST).
#[must_use]
pub fn fast_reply_len(data_lens: impl IntoIterator<Item = usize>) -> usize {
    data_lens.into_iter().map(|n| n + 4).sum::<usize>() + 1
}

/// The single reply (from ID `0xFE`) to Fast Sync Read or Fast Bulk Read:
/// `FF FF FD 00 FE LEN 55 ERR1 ID1 D1 CRC1 ERR2 ID2 D2 CRC2 …`, not stuffed. Each CRCi is the
/// running CRC of every byte from the header through Di; the last one is the packet CRC.
///
/// `declared_len` is written as LEN. It normally equals [`fast_reply_len`] of the slots; a chain
/// broken by a silent servo sends fewer slots than the first servo announced.
#[must_use]
pub fn encode_fast_reply(declared_len: u16, slots: &[FastSlot<'_>]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&HEADER);
    out.push(BROADCAST_ID);
    out.extend_from_slice(&declared_len.to_le_bytes());
    out.push(Instruction::Status.code());
    let mut running = crc::checksum(&out);
    for slot in slots {
        let start = out.len();
        out.push(slot.error);
        out.push(slot.id);
        out.extend_from_slice(slot.data);
        running = crc::update(running, &out[start..]);
        out.extend_from_slice(&running.to_le_bytes());
        running = crc::update(running, &running.to_le_bytes());
    }
    out
}

/// One entry of a Bulk Read or Fast Bulk Read request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BulkReadEntry {
    pub id: u8,
    pub addr: u16,
    pub len: u16,
}

/// One entry of a Bulk Write request.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BulkWriteEntry {
    pub id: u8,
    pub addr: u16,
    pub data: Vec<u8>,
}

/// An instruction packet's parameters, decoded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Request {
    Ping,
    Read {
        addr: u16,
        len: u16,
    },
    Write {
        addr: u16,
        data: Vec<u8>,
    },
    RegWrite {
        addr: u16,
        data: Vec<u8>,
    },
    Action,
    FactoryReset {
        option: u8,
    },
    Reboot,
    /// Clear (0x10); `key_ok` when P2–P5 are the fixed `44 58 4C 22`.
    Clear {
        option: u8,
        key_ok: bool,
    },
    /// Control Table Backup (0x20); `key_ok` when P2–P5 are the fixed `43 54 52 4C` ("CTRL").
    Backup {
        option: u8,
        key_ok: bool,
    },
    SyncRead {
        addr: u16,
        len: u16,
        ids: Vec<u8>,
    },
    FastSyncRead {
        addr: u16,
        len: u16,
        ids: Vec<u8>,
    },
    SyncWrite {
        addr: u16,
        entries: Vec<(u8, Vec<u8>)>,
    },
    BulkRead {
        entries: Vec<BulkReadEntry>,
    },
    FastBulkRead {
        entries: Vec<BulkReadEntry>,
    },
    BulkWrite {
        entries: Vec<BulkWriteEntry>,
    },
    /// A status packet on the host's line (another master talking); servos ignore it.
    Status,
    /// A known instruction whose parameters do not fit its layout.
    Malformed {
        instruction: Instruction,
    },
    /// An instruction code Protocol 2.0 does not define.
    Unknown {
        code: u8,
    },
}

const CLEAR_KEY: [u8; 4] = [0x44, 0x58, 0x4C, 0x22];
const BACKUP_KEY: [u8; 4] = [0x43, 0x54, 0x52, 0x4C];

fn u16_at(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

impl Request {
    /// Decodes a packet's parameters according to its instruction.
    #[must_use]
    pub fn parse(packet: &InstructionPacket) -> Request {
        let Some(instruction) = Instruction::from_code(packet.instruction) else {
            return Request::Unknown { code: packet.instruction };
        };
        Request::parse_params(instruction, &packet.params).unwrap_or(Request::Malformed { instruction })
    }

    fn parse_params(instruction: Instruction, p: &[u8]) -> Option<Request> {
        let request = match instruction {
            Instruction::Ping => Request::Ping,
            Instruction::Read if p.len() == 4 => Request::Read { addr: u16_at(p, 0), len: u16_at(p, 2) },
            Instruction::Write if p.len() >= 2 => {
                Request::Write { addr: u16_at(p, 0), data: p[2..].to_vec() }
            }
            Instruction::RegWrite if p.len() >= 2 => {
                Request::RegWrite { addr: u16_at(p, 0), data: p[2..].to_vec() }
            }
            Instruction::Action if p.is_empty() => Request::Action,
            Instruction::FactoryReset if p.len() == 1 => Request::FactoryReset { option: p[0] },
            Instruction::Reboot if p.is_empty() => Request::Reboot,
            Instruction::Clear if p.len() == 5 => {
                Request::Clear { option: p[0], key_ok: p[1..] == CLEAR_KEY }
            }
            Instruction::ControlTableBackup if p.len() == 5 => {
                Request::Backup { option: p[0], key_ok: p[1..] == BACKUP_KEY }
            }
            Instruction::SyncRead | Instruction::FastSyncRead if p.len() >= 4 => {
                let (addr, len, ids) = (u16_at(p, 0), u16_at(p, 2), p[4..].to_vec());
                if instruction == Instruction::SyncRead {
                    Request::SyncRead { addr, len, ids }
                } else {
                    Request::FastSyncRead { addr, len, ids }
                }
            }
            Instruction::SyncWrite if p.len() >= 4 => {
                let (addr, len) = (u16_at(p, 0), usize::from(u16_at(p, 2)));
                let rest = &p[4..];
                if !rest.len().is_multiple_of(len + 1) {
                    return None;
                }
                let entries = rest.chunks(len + 1).map(|chunk| (chunk[0], chunk[1..].to_vec())).collect();
                Request::SyncWrite { addr, entries }
            }
            Instruction::BulkRead | Instruction::FastBulkRead if p.len().is_multiple_of(5) => {
                let entries = p
                    .chunks(5)
                    .map(|c| BulkReadEntry { id: c[0], addr: u16_at(c, 1), len: u16_at(c, 3) })
                    .collect();
                if instruction == Instruction::BulkRead {
                    Request::BulkRead { entries }
                } else {
                    Request::FastBulkRead { entries }
                }
            }
            Instruction::BulkWrite => {
                let mut entries = Vec::new();
                let mut rest = p;
                while !rest.is_empty() {
                    if rest.len() < 5 {
                        return None;
                    }
                    let len = usize::from(u16_at(rest, 3));
                    if rest.len() < 5 + len {
                        return None;
                    }
                    entries.push(BulkWriteEntry {
                        id: rest[0],
                        addr: u16_at(rest, 1),
                        data: rest[5..5 + len].to_vec(),
                    });
                    rest = &rest[5 + len..];
                }
                Request::BulkWrite { entries }
            }
            Instruction::Status => Request::Status,
            _ => return None,
        };
        Some(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
    }

    fn parse_all(bytes: &[u8]) -> Vec<Frame> {
        let mut parser = Parser::new();
        parser.push_slice(bytes, 0);
        std::iter::from_fn(|| parser.next_frame()).collect()
    }

    fn parse_one(bytes: &[u8]) -> InstructionPacket {
        match parse_all(bytes).as_slice() {
            [Frame::Packet(p)] => p.clone(),
            other => panic!("expected one packet from {bytes:02X?}, got {other:?}"),
        }
    }

    // Conformance vectors from the reference (the e-manual's examples, CRCs recomputed).

    #[test]
    fn ping_vectors() {
        let p = parse_one(&hex("FF FF FD 00 01 03 00 01 19 4E"));
        assert_eq!((p.id, p.instruction, p.params.len()), (1, 0x01, 0));
        assert_eq!(Request::parse(&p), Request::Ping);
        let p = parse_one(&hex("FF FF FD 00 FE 03 00 01 31 42"));
        assert_eq!(p.id, BROADCAST_ID);
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]),
            hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
        );
        assert_eq!(
            encode_status(2, 0, &[0x06, 0x04, 0x26]),
            hex("FF FF FD 00 02 07 00 55 00 06 04 26 6F 6D")
        );
    }

    #[test]
    fn read_and_write_vectors() {
        let p = parse_one(&hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"));
        assert_eq!(Request::parse(&p), Request::Read { addr: 132, len: 4 });
        assert_eq!(
            encode_status(1, 0, &166u32.to_le_bytes()),
            hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")
        );
        let p = parse_one(&hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"));
        assert_eq!(Request::parse(&p), Request::Write { addr: 116, data: 512u32.to_le_bytes().to_vec() });
        assert_eq!(encode_status(1, 0, &[]), hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
        let p = parse_one(&hex("FF FF FD 00 FE 06 00 03 40 00 00 2E 16"));
        assert_eq!(p.id, BROADCAST_ID);
        assert_eq!(Request::parse(&p), Request::Write { addr: 64, data: vec![0] });
    }

    #[test]
    fn sync_vectors() {
        let p = parse_one(&hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"));
        assert_eq!(
            Request::parse(&p),
            Request::SyncWrite {
                addr: 116,
                entries: vec![(1, 150u32.to_le_bytes().to_vec()), (2, 170u32.to_le_bytes().to_vec())]
            }
        );
        let p = parse_one(&hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
        assert_eq!(Request::parse(&p), Request::SyncRead { addr: 132, len: 4, ids: vec![1, 2] });
        assert_eq!(
            encode_status(2, 0, &2079u32.to_le_bytes()),
            hex("FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE")
        );
    }

    #[test]
    fn fast_sync_read_vectors() {
        let p = parse_one(&hex("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2"));
        assert_eq!(Request::parse(&p), Request::FastSyncRead { addr: 132, len: 4, ids: vec![3, 7, 4] });
        let (a, b, c) = (166u32.to_le_bytes(), 2079u32.to_le_bytes(), 1023u32.to_le_bytes());
        let slots = [
            FastSlot { error: 0, id: 3, data: &a },
            FastSlot { error: 0, id: 7, data: &b },
            FastSlot { error: 0, id: 4, data: &c },
        ];
        let len = fast_reply_len([4, 4, 4]);
        assert_eq!(len, 0x19);
        let reply = encode_fast_reply(len as u16, &slots);
        assert_eq!(
            reply,
            hex(
                "FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08 00 07 1F 08 00 00 16 CA 00 04 FF 03 00 00 D1 9E"
            )
        );
        // N·(n+4)+8 bytes on the wire.
        assert_eq!(reply.len(), 3 * (4 + 4) + 8);
        // The last inner CRC is the ordinary packet CRC.
        assert_eq!(crc::checksum(&reply[..reply.len() - 2]), 0x9ED1);
    }

    #[test]
    fn fast_bulk_read_reply_matches_the_e_manual_example() {
        let (a, b, c) = (166u32.to_le_bytes(), 421u16.to_le_bytes(), [31u8]);
        let slots = [
            FastSlot { error: 0, id: 3, data: &a },
            FastSlot { error: 0, id: 7, data: &b },
            FastSlot { error: 0, id: 4, data: &c },
        ];
        let len = fast_reply_len([4, 2, 1]);
        assert_eq!(len, 0x14);
        assert_eq!(
            encode_fast_reply(len as u16, &slots),
            hex("FF FF FD 00 FE 14 00 55 00 03 A6 00 00 00 67 A4 00 07 A5 01 24 74 00 04 1F D9 C1")
        );
    }

    #[test]
    fn bulk_vectors() {
        let p = parse_one(&hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05"));
        assert_eq!(
            Request::parse(&p),
            Request::BulkRead {
                entries: vec![
                    BulkReadEntry { id: 1, addr: 144, len: 2 },
                    BulkReadEntry { id: 2, addr: 146, len: 1 }
                ]
            }
        );
        assert_eq!(encode_status(1, 0, &[0x77, 0x00]), hex("FF FF FD 00 01 06 00 55 00 77 00 C3 69"));
        assert_eq!(encode_status(2, 0, &[0x24]), hex("FF FF FD 00 02 05 00 55 00 24 8B A9"));
        let p = parse_one(&hex("FF FF FD 00 FE 10 00 93 01 20 00 02 00 A0 00 02 1F 00 01 00 50 B7 68"));
        assert_eq!(
            Request::parse(&p),
            Request::BulkWrite {
                entries: vec![
                    BulkWriteEntry { id: 1, addr: 32, data: vec![0xA0, 0x00] },
                    BulkWriteEntry { id: 2, addr: 31, data: vec![0x50] }
                ]
            }
        );
    }

    #[test]
    fn reboot_action_clear_vectors() {
        let p = parse_one(&hex("FF FF FD 00 01 03 00 08 2F 4E"));
        assert_eq!(Request::parse(&p), Request::Reboot);
        let p = parse_one(&hex("FF FF FD 00 01 03 00 05 02 CE"));
        assert_eq!(Request::parse(&p), Request::Action);
        let p = parse_one(&hex("FF FF FD 00 01 08 00 10 01 44 58 4C 22 B1 DC"));
        assert_eq!(Request::parse(&p), Request::Clear { option: 1, key_ok: true });
        let p = parse_one(&hex("FF FF FD 00 01 04 00 06 01 A1 E6"));
        assert_eq!(Request::parse(&p), Request::FactoryReset { option: 1 });
    }

    #[test]
    fn stuffed_write_is_destuffed_after_the_crc_check() {
        let wire = hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7");
        let p = parse_one(&wire);
        assert_eq!(Request::parse(&p), Request::Write { addr: 116, data: vec![0xFF, 0xFF, 0xFD, 0x00] });
        // Our encoder produces the same stuffed bytes.
        assert_eq!(encode_instruction(1, 0x03, &[0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]), wire);
    }

    #[test]
    fn e_manual_errata_are_corrected() {
        // Control Table Restore: the manual prints CRC 92 F5; the correct CRC is 9E F5.
        let restore = hex("FF FF FD 00 01 08 00 20 02 43 54 52 4C 9E F5");
        let p = parse_one(&restore);
        assert_eq!(Request::parse(&p), Request::Backup { option: 2, key_ok: true });
        let misprint = hex("FF FF FD 00 01 08 00 20 02 43 54 52 4C 92 F5");
        assert!(matches!(
            parse_all(&misprint).as_slice(),
            [Frame::BadCrc { received: 0xF592, computed: 0xF59E, .. }]
        ));
        // Backup (store) example, printed correctly: 16 F5.
        let p = parse_one(&hex("FF FF FD 00 01 08 00 20 01 43 54 52 4C 16 F5"));
        assert_eq!(Request::parse(&p), Request::Backup { option: 1, key_ok: true });
        // Fast Bulk Read: the manual prints 20 F2 (the Fast Sync Read CRC); correct is DA 2D.
        let body = "FF FF FD 00 FE 12 00 9A 03 84 00 04 00 07 7C 00 02 00 04 92 00 01 00";
        let p = parse_one(&hex(&format!("{body} DA 2D")));
        assert_eq!(
            Request::parse(&p),
            Request::FastBulkRead {
                entries: vec![
                    BulkReadEntry { id: 3, addr: 132, len: 4 },
                    BulkReadEntry { id: 7, addr: 124, len: 2 },
                    BulkReadEntry { id: 4, addr: 146, len: 1 }
                ]
            }
        );
        assert!(matches!(parse_all(&hex(&format!("{body} 20 F2"))).as_slice(), [Frame::BadCrc { .. }]));
    }

    #[test]
    fn stuffing_round_trips() {
        let cases: [&[u8]; 6] = [
            &[],
            &[0xFF, 0xFF, 0xFD],
            &[0xFF, 0xFF, 0xFD, 0xFD],
            &[0xFF, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD, 0x00],
            &[0xFD, 0xFF, 0xFF, 0xFD, 0xFD, 0xFD],
            &[0x01, 0x02, 0x03],
        ];
        for raw in cases {
            let stuffed = stuff(raw);
            assert!(
                !stuffed.windows(4).any(|w| w == HEADER),
                "{raw:02X?} stuffed to {stuffed:02X?} contains a header"
            );
            assert_eq!(destuff(&stuffed), raw, "round trip of {raw:02X?}");
        }
        assert_eq!(
            stuff(&[0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]),
            [0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD]
        );
    }

    #[test]
    fn garbage_before_a_packet_is_skipped() {
        let mut bytes = hex("00 FF 13 FF FF FD 12 FF FF");
        bytes.extend(hex("FF FF FD 00 01 03 00 01 19 4E"));
        let p = parse_one(&bytes);
        assert_eq!((p.id, p.instruction), (1, 1));
    }

    #[test]
    fn packet_hidden_inside_a_false_header_is_found() {
        // A header claiming LEN 10 swallows the ping and fails its CRC; the parser resumes
        // one byte later and finds the ping.
        let mut bytes = hex("FF FF FD 00 05 0A 00");
        bytes.extend(hex("FF FF FD 00 01 03 00 01 19 4E"));
        let frames = parse_all(&bytes);
        assert!(matches!(frames[0], Frame::BadCrc { id: 5, .. }), "{frames:?}");
        assert!(matches!(&frames[1], Frame::Packet(p) if p.id == 1 && p.instruction == 1));
    }

    #[test]
    fn impossible_len_and_id_are_rejected_without_waiting() {
        for prefix in ["FF FF FD 00 01 FF FF", "FF FF FD 00 01 02 00", "FF FF FD 00 FD 03 00"] {
            let mut bytes = hex(prefix);
            bytes.extend(hex("FF FF FD 00 01 03 00 01 19 4E"));
            let p = parse_one(&bytes);
            assert_eq!((p.id, p.instruction), (1, 1), "after {prefix}");
        }
    }

    #[test]
    fn partial_packet_is_dropped_after_the_inter_byte_timeout() {
        let mut parser = Parser::new();
        parser.push_slice(&hex("FF FF FD 00 01 07 00 02 84"), 0);
        assert_eq!(parser.next_frame(), None);
        // 1.5 ms later would still continue the packet; 1.5 ms + 1 ns starts afresh.
        let ping = hex("FF FF FD 00 01 03 00 01 19 4E");
        parser.push_slice(&ping, INTER_BYTE_TIMEOUT_NS + 1);
        assert!(matches!(parser.next_frame(), Some(Frame::Packet(p)) if p.instruction == 1));
        assert_eq!(parser.stats().timeouts, 1);
    }

    #[test]
    fn malformed_parameters_are_reported() {
        let packet = InstructionPacket { id: 1, instruction: 0x02, params: vec![0x84, 0x00, 0x04] };
        assert_eq!(Request::parse(&packet), Request::Malformed { instruction: Instruction::Read });
        let packet = InstructionPacket { id: 1, instruction: 0x77, params: vec![] };
        assert_eq!(Request::parse(&packet), Request::Unknown { code: 0x77 });
        // Sync Write whose entries do not divide evenly.
        let packet = InstructionPacket {
            id: BROADCAST_ID,
            instruction: 0x83,
            params: vec![0x74, 0x00, 0x04, 0x00, 0x01, 0x00],
        };
        assert_eq!(Request::parse(&packet), Request::Malformed { instruction: Instruction::SyncWrite });
    }
}
