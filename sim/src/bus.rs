//! The simulated bus: servos sharing one line, instruction handling, and the wire-time model.
//!
//! The host side is two queues of timed bytes. [`Sim::write_bytes`] puts a request on the TX
//! line: with the wire model on, byte *k* of an *N*-byte request written at *t* finishes
//! arriving at `max(t, TX line free) + k·10/baud` (a byte is 1 start, 8 data and 1 stop bit).
//! A servo acts on a packet when its last byte has arrived. Its reply goes on the RX line after
//! its Return Delay Time, byte by byte at the same rate; replies of several servos (Sync Read,
//! Bulk Read, broadcast Ping) follow one another, each servo waiting its own Return Delay Time
//! after the previous reply. A Sync or Bulk Read stops at the first listed servo that does not
//! answer, as on hardware. With the model off every reply is readable the moment its request
//! was written. Between the RX line and the host sits the USB adapter ([`crate::adapter`],
//! [`SimConfig::adapter`]): a byte off the wire is readable when the adapter delivers it, and a
//! host write reaches the TX line after its USB transfer ([`Adapter::Ideal`]: at once).
//! [`Sim::read_bytes`] takes the bytes readable by a given time.
//!
//! Time only moves when a caller says so ([`Sim::advance_to`], or the time passed to a read or a
//! write); everything up to that time (byte arrivals, motion, watchdogs, scheduled faults) is
//! then run in time order.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use crate::adapter::{Adapter, AdapterRx};
use crate::clock::to_ns;
use crate::control_table::{Model, hardware_error};
use crate::crc;
use crate::faults::{Due, FaultEvent, FaultInjector, FaultKind, FaultSpec};
use crate::packet::{
    self, BROADCAST_ID, ErrorCode, Frame, Instruction, InstructionPacket, Parser, ParserStats, Request,
};
use crate::servo::{STEP_NS, Servo, ServoSetup};
use crate::truth::TruthError;

/// Largest Fast Sync/Bulk Read reply the bus builds; a request for more gets no reply.
const MAX_FAST_REPLY_BYTES: usize = 4096;
/// A UART still decodes bytes when the two ends' rates differ by up to about 3 %.
const BAUD_TOLERANCE: f64 = 0.03;

/// What the simulated bus starts with.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub servos: Vec<ServoSetup>,
    /// Line rate in bps; every servo's Baud Rate (8) register is set to match.
    pub baud_rate: u32,
    /// Model transmission time and Return Delay Time (see the module docs).
    pub wire_time: bool,
    /// The host's USB serial adapter: when reply bytes off the wire become readable, and when a
    /// write reaches the wire ([`crate::adapter`]). [`Adapter::Ideal`] is the wire alone.
    pub adapter: Adapter,
    pub faults: FaultSpec,
    /// Seed of the fault injector's random generator.
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> SimConfig {
        SimConfig {
            servos: Vec::new(),
            baud_rate: 1_000_000,
            wire_time: true,
            adapter: Adapter::Ideal,
            faults: FaultSpec::none(),
            seed: 0,
        }
    }
}

/// A configuration the simulator cannot build.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("servo id {id} is outside 0..=252")]
    BadId { id: u8 },
    #[error("servo id {id} is configured twice")]
    DuplicateId { id: u8 },
    #[error("servo {id}'s truth: {error}")]
    BadTruth { id: u8, error: TruthError },
    #[error("servo {id} cannot start at {ticks} ticks: its hard stops are at {low:.0}..={high:.0}")]
    StartBeyondStops { id: u8, ticks: i32, low: f64, high: f64 },
    #[error("baud rate {baud} bps is not a rate a {model} can be set to (it supports {supported})")]
    UnsupportedBaud { baud: u32, model: Model, supported: String },
}

/// A host-side operation the bus refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    #[error("the bus is disconnected (injected fault) at {at:?}")]
    Disconnected { at: Duration },
}

/// Traffic counters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusStats {
    by_code: [u64; 256],
    /// Packets with a bad CRC.
    pub bad_crc: u64,
    /// Replies put on the RX line (dropped ones included).
    pub replies: u64,
    /// Bytes the host wrote.
    pub tx_bytes: u64,
    /// Bytes lost because the bus was disconnected or the host flushed its output.
    pub lost_tx_bytes: u64,
}

impl Default for BusStats {
    fn default() -> BusStats {
        BusStats { by_code: [0; 256], bad_crc: 0, replies: 0, tx_bytes: 0, lost_tx_bytes: 0 }
    }
}

impl BusStats {
    /// Valid packets received with this instruction.
    #[must_use]
    pub fn instructions(&self, instruction: Instruction) -> u64 {
        self.by_code[usize::from(instruction.code())]
    }

    /// Valid packets received with this instruction code (also undefined ones).
    #[must_use]
    pub fn by_code(&self, code: u8) -> u64 {
        self.by_code[usize::from(code)]
    }

    /// Valid packets received.
    #[must_use]
    pub fn total_instructions(&self) -> u64 {
        self.by_code.iter().sum()
    }
}

/// One reply before it is put on the line.
struct Reply {
    id: u8,
    bytes: Vec<u8>,
    delay_ns: u64,
}

/// Simulated servos on one bus. See the module docs for the timing.
#[derive(Clone, Debug)]
pub struct Sim {
    servos: Vec<Servo>,
    parser: Parser,
    baud_rate: u32,
    wire_time: bool,
    baud_matching: bool,
    now_ns: u64,
    /// Host → servos: (time the byte has fully arrived, byte).
    tx: VecDeque<(u64, u8)>,
    tx_free_ns: u64,
    /// Servos → host: (time the byte becomes readable, byte).
    rx: VecDeque<(u64, u8)>,
    rx_free_ns: u64,
    /// The USB adapter between the RX line and the host.
    adapter: AdapterRx,
    faults: FaultInjector,
    stats: BusStats,
    /// The servos have been advanced through the motion step before this time.
    servos_next_step_ns: u64,
    /// A Fast Sync/Bulk Read reply being built (reused).
    reply_buf: Vec<u8>,
}

impl Sim {
    pub fn new(config: SimConfig) -> Result<Sim, SimError> {
        let mut servos: Vec<Servo> = Vec::with_capacity(config.servos.len());
        for setup in &config.servos {
            if setup.id > 252 {
                return Err(SimError::BadId { id: setup.id });
            }
            if servos.iter().any(|s| s.id() == setup.id) {
                return Err(SimError::DuplicateId { id: setup.id });
            }
            if let Some(truth) = &setup.truth {
                truth.check().map_err(|error| SimError::BadTruth { id: setup.id, error })?;
                let ticks = setup.start_ticks();
                if truth.clamp(f64::from(ticks)) != f64::from(ticks) {
                    let (low, high) = truth.stops_ticks();
                    return Err(SimError::StartBeyondStops { id: setup.id, ticks, low, high });
                }
            }
            let index =
                setup.model.baud_index(config.baud_rate).ok_or_else(|| SimError::UnsupportedBaud {
                    baud: config.baud_rate,
                    model: setup.model,
                    supported: format!("{:?}", setup.model.baud_rates()),
                })?;
            servos.push(Servo::new(setup, index, 0));
        }
        Ok(Sim {
            servos,
            parser: Parser::new(),
            baud_rate: config.baud_rate.max(1),
            wire_time: config.wire_time,
            baud_matching: true,
            now_ns: 0,
            tx: VecDeque::new(),
            tx_free_ns: 0,
            rx: VecDeque::new(),
            rx_free_ns: 0,
            adapter: AdapterRx::new(config.adapter),
            faults: FaultInjector::new(&config.faults, config.seed),
            stats: BusStats::default(),
            servos_next_step_ns: 0,
            reply_buf: Vec::new(),
        })
    }

    // ----- time -----

    /// The latest time the bus has been brought up to.
    #[must_use]
    pub fn now(&self) -> Duration {
        Duration::from_nanos(self.now_ns)
    }

    /// Runs everything due up to `t` (byte arrivals, replies, motion, watchdogs, faults).
    /// Earlier times are ignored: the simulation never runs backwards.
    pub fn advance_to(&mut self, t: Duration) {
        self.advance_to_ns(to_ns(t));
        self.advance_servos(self.now_ns);
    }

    /// The next time something happens on the bus by itself: a request byte arrives, a reply
    /// byte becomes readable or a scheduled fault falls due. Motion is continuous and not an
    /// event.
    #[must_use]
    pub fn next_event(&self) -> Option<Duration> {
        [self.tx.front().map(|&(t, _)| t), self.rx.front().map(|&(t, _)| t), self.faults.next_due()]
            .into_iter()
            .flatten()
            .min()
            .map(|t| Duration::from_nanos(t.max(self.now_ns)))
    }

    fn advance_to_ns(&mut self, t_ns: u64) {
        let t_ns = t_ns.max(self.now_ns);
        loop {
            let tx_next = self.tx.front().map(|&(at, _)| at).filter(|&at| at <= t_ns);
            let due_next = self.faults.next_due().filter(|&at| at <= t_ns);
            match (tx_next, due_next) {
                (None, None) => break,
                (Some(tx), Some(due)) if due <= tx => self.run_due(t_ns),
                (None, Some(_)) => self.run_due(t_ns),
                (Some(_), _) => {
                    let (at, byte) = self.tx.pop_front().expect("front exists");
                    self.now_ns = self.now_ns.max(at);
                    self.receive(byte, at);
                }
            }
        }
        // Motion only changes at step boundaries: between them the servos need no visit
        // (the port reads byte by byte, and this is its hot path).
        if t_ns >= self.servos_next_step_ns {
            self.advance_servos(t_ns);
        }
        self.now_ns = t_ns;
    }

    fn advance_servos(&mut self, t_ns: u64) {
        for servo in &mut self.servos {
            servo.advance_to(t_ns);
        }
        self.servos_next_step_ns = (t_ns / STEP_NS + 1) * STEP_NS;
    }

    fn run_due(&mut self, t_ns: u64) {
        let Some((at, due)) = self.faults.pop_due(t_ns) else {
            return;
        };
        self.now_ns = self.now_ns.max(at);
        self.advance_servos(at);
        match due {
            Due::Alert { id } => self.raise_alert(id, at),
            Due::DisconnectStart => {
                self.drop_line_contents(at);
                self.faults.log(at, FaultKind::DisconnectStarted);
            }
            Due::DisconnectEnd => self.faults.log(at, FaultKind::DisconnectEnded),
            Due::Reboot { id } => self.reboot_servo(id, at),
            Due::UnplugStart => {
                self.drop_line_contents(at);
                self.faults.note_unplug();
                self.faults.log(at, FaultKind::Unplugged);
            }
            Due::UnplugEnd => self.faults.log(at, FaultKind::Replugged),
        }
    }

    fn reboot_servo(&mut self, id: u8, at_ns: u64) {
        let mut applied = false;
        for servo in self.servos.iter_mut().filter(|s| s.id() == id) {
            servo.reboot(at_ns);
            applied = true;
        }
        self.faults.log(at_ns, FaultKind::Reboot { id, applied });
    }

    fn raise_alert(&mut self, id: u8, at_ns: u64) {
        let mut applied = false;
        for servo in self.servos.iter_mut().filter(|s| s.id() == id) {
            servo.raise_hardware_error(hardware_error::OVERLOAD);
            applied = true;
        }
        self.faults.log(at_ns, FaultKind::Alert { id, applied });
    }

    /// The device is gone: bytes in flight and unread are lost.
    fn drop_line_contents(&mut self, at_ns: u64) {
        self.stats.lost_tx_bytes += self.tx.len() as u64;
        self.tx.clear();
        self.rx.clear();
        self.adapter.forget_removed(&self.rx);
        self.parser.reset();
        self.tx_free_ns = self.tx_free_ns.min(at_ns);
        self.rx_free_ns = self.rx_free_ns.min(at_ns);
    }

    // ----- host side -----

    /// The host writes `bytes` at time `t` (see the module docs for when they arrive).
    pub fn write_bytes(&mut self, t: Duration, bytes: &[u8]) -> Result<(), BusError> {
        let t_ns = to_ns(t);
        self.advance_to_ns(t_ns);
        if self.is_disconnected() {
            self.stats.lost_tx_bytes += bytes.len() as u64;
            return Err(BusError::Disconnected { at: self.now() });
        }
        let t_ns = self.now_ns;
        self.stats.tx_bytes += bytes.len() as u64;
        // The bytes reach the adapter's UART after their USB transfer.
        let usb_ns = self.adapter.adapter().write_reaches_wire_ns(t_ns);
        if self.wire_time {
            let start = usb_ns.max(self.tx_free_ns);
            let mut ends = ByteEnds::new(self.baud_rate);
            for &byte in bytes {
                self.tx.push_back((start + ends.next(), byte));
            }
            self.tx_free_ns = start + self.bytes_ns(bytes.len());
        } else {
            self.tx.extend(bytes.iter().map(|&b| (usb_ns, b)));
        }
        self.advance_to_ns(t_ns);
        Ok(())
    }

    /// Moves reply bytes readable by time `t` into `buf`; returns how many.
    pub fn read_bytes(&mut self, t: Duration, buf: &mut [u8]) -> usize {
        self.advance_to_ns(to_ns(t));
        let mut n = 0;
        while n < buf.len() {
            match self.rx.front() {
                Some(&(at, byte)) if at <= self.now_ns => {
                    buf[n] = byte;
                    n += 1;
                    self.rx.pop_front();
                }
                _ => break,
            }
        }
        n
    }

    /// When the first `n` pending reply bytes will all have arrived, limited to bytes arriving by
    /// `limit`: the time of the last of them, or `None` when no reply byte arrives by `limit`.
    /// (A serial driver hands a burst of bytes to a waiting read at once.)
    #[must_use]
    pub fn rx_burst_end(&self, n: usize, limit: Duration) -> Option<Duration> {
        let limit = to_ns(limit);
        self.rx
            .iter()
            .take(n.max(1))
            .take_while(|&&(at, _)| at <= limit)
            .last()
            .map(|&(at, _)| Duration::from_nanos(at.max(self.now_ns)))
    }

    /// Reply bytes readable now.
    #[must_use]
    pub fn readable_bytes(&self) -> usize {
        self.rx.iter().take_while(|&&(at, _)| at <= self.now_ns).count()
    }

    /// Request bytes still on their way to the servos.
    #[must_use]
    pub fn unsent_bytes(&self) -> usize {
        self.tx.len()
    }

    /// When the TX line has sent everything written so far.
    #[must_use]
    pub fn tx_idle_at(&self) -> Duration {
        Duration::from_nanos(self.tx_free_ns.max(self.now_ns))
    }

    /// Discards reply bytes already readable (like flushing a port's input buffer).
    pub fn clear_input(&mut self) {
        while matches!(self.rx.front(), Some(&(at, _)) if at <= self.now_ns) {
            self.rx.pop_front();
        }
        self.adapter.forget_removed(&self.rx);
    }

    /// Discards request bytes not yet sent (like flushing a port's output buffer).
    pub fn clear_output(&mut self) {
        self.stats.lost_tx_bytes += self.tx.len() as u64;
        self.tx.clear();
        self.tx_free_ns = self.now_ns;
    }

    #[must_use]
    pub fn baud_rate(&self) -> u32 {
        self.baud_rate
    }

    /// Changes the line rate. With baud matching on (the default), servos whose Baud Rate
    /// register selects a different rate no longer hear the host.
    pub fn set_baud_rate(&mut self, baud: u32) {
        self.baud_rate = baud.max(1);
    }

    #[must_use]
    pub fn wire_time(&self) -> bool {
        self.wire_time
    }

    /// The USB adapter model in use.
    #[must_use]
    pub fn adapter(&self) -> Adapter {
        self.adapter.adapter()
    }

    pub fn set_wire_time(&mut self, on: bool) {
        self.wire_time = on;
    }

    #[must_use]
    pub fn baud_matching(&self) -> bool {
        self.baud_matching
    }

    /// Whether a servo must be set to the line's rate to hear it. The pty server turns this
    /// off: a pseudo-terminal has no real rate, so its servos answer at any.
    pub fn set_baud_matching(&mut self, on: bool) {
        self.baud_matching = on;
    }

    fn bytes_ns(&self, n: usize) -> u64 {
        // Each byte is 1 start bit, 8 data bits and 1 stop bit.
        match (n as u64).checked_mul(10 * 1_000_000_000) {
            Some(bits_ns) => bits_ns / u64::from(self.baud_rate),
            None => (n as u128 * 10 * 1_000_000_000 / u128::from(self.baud_rate)) as u64,
        }
    }

    // ----- faults -----

    /// Whether the bus is disconnected now (a `disconnect=` window or [`Sim::start_disconnect`]).
    #[must_use]
    pub fn is_disconnected(&self) -> bool {
        self.faults.disconnected(self.now_ns)
    }

    /// Whether the adapter is unplugged now (an `unplug=` window): no port can be opened.
    #[must_use]
    pub fn is_unplugged(&self) -> bool {
        self.faults.unplugged(self.now_ns)
    }

    /// How many times the adapter has been unplugged: a port opened before the latest unplug
    /// is dead for good (see [`crate::SimPort`]).
    #[must_use]
    pub fn unplug_generation(&self) -> u64 {
        self.faults.unplug_generation()
    }

    /// For a host write at `t`: when a `stall=` window holds it back, the time it really goes
    /// out (the window's end). Each window is served once; the stall is logged.
    pub fn take_stall(&mut self, t: Duration) -> Option<Duration> {
        self.faults.take_stall(to_ns(t)).map(Duration::from_nanos)
    }

    /// Servo `id` reboots by itself now (a brown-out). Returns whether a servo had that id.
    pub fn inject_reboot(&mut self, id: u8) -> bool {
        self.advance_servos(self.now_ns);
        self.reboot_servo(id, self.now_ns);
        self.servos.iter().any(|s| s.id() == id)
    }

    /// Servo `id` raises an overload now. Returns whether a servo had that id.
    pub fn inject_alert(&mut self, id: u8) -> bool {
        self.advance_servos(self.now_ns);
        self.raise_alert(id, self.now_ns);
        self.servos.iter().any(|s| s.id() == id)
    }

    /// Removes the bus until [`Sim::stop_disconnect`].
    pub fn start_disconnect(&mut self) {
        self.faults.set_manual_disconnect(true);
        self.drop_line_contents(self.now_ns);
        self.faults.log(self.now_ns, FaultKind::DisconnectStarted);
    }

    pub fn stop_disconnect(&mut self) {
        self.faults.set_manual_disconnect(false);
        self.faults.log(self.now_ns, FaultKind::DisconnectEnded);
    }

    pub fn set_drop_probability(&mut self, p: f64) {
        let (_, crc, garbage) = self.faults.probabilities();
        self.faults.set_probabilities(p, crc, garbage);
    }

    pub fn set_crc_probability(&mut self, p: f64) {
        let (drop, _, garbage) = self.faults.probabilities();
        self.faults.set_probabilities(drop, p, garbage);
    }

    pub fn set_garbage_probability(&mut self, p: f64) {
        let (drop, crc, _) = self.faults.probabilities();
        self.faults.set_probabilities(drop, crc, p);
    }

    /// Every injected fault so far, in time order.
    #[must_use]
    pub fn fault_events(&self) -> &[FaultEvent] {
        self.faults.events()
    }

    // ----- inspection -----

    /// The first servo with this id, as of [`Sim::now`].
    #[must_use]
    pub fn servo(&self, id: u8) -> Option<&Servo> {
        self.servos.iter().find(|s| s.id() == id)
    }

    /// Mutable access for tests (poke registers, move a shaft by hand).
    pub fn servo_mut(&mut self, id: u8) -> Option<&mut Servo> {
        self.advance_servos(self.now_ns);
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    /// All servos in configuration order.
    #[must_use]
    pub fn servos(&self) -> &[Servo] {
        &self.servos
    }

    #[must_use]
    pub fn stats(&self) -> &BusStats {
        &self.stats
    }

    /// Valid packets received with this instruction.
    #[must_use]
    pub fn instruction_count(&self, instruction: Instruction) -> u64 {
        self.stats.instructions(instruction)
    }

    /// What the servos' packet parser threw away.
    #[must_use]
    pub fn parser_stats(&self) -> ParserStats {
        self.parser.stats()
    }

    // ----- servo side -----

    fn hears(&self, servo: &Servo) -> bool {
        if !servo.speaks_protocol2() {
            return false;
        }
        if !self.baud_matching {
            return true;
        }
        servo.baud_rate().is_some_and(|rate| {
            let rate = f64::from(rate);
            (f64::from(self.baud_rate) - rate).abs() <= rate * BAUD_TOLERANCE
        })
    }

    /// Whether servo `i` has this id and hears the line.
    fn listens(&self, i: usize, id: u8) -> bool {
        self.servos[i].id() == id && self.hears(&self.servos[i])
    }

    /// Indices of servos that hear the line and have this id.
    fn listeners(&self, id: u8) -> Vec<usize> {
        (0..self.servos.len()).filter(|&i| self.listens(i, id)).collect()
    }

    fn receive(&mut self, byte: u8, at_ns: u64) {
        self.parser.push(byte, at_ns);
        while let Some(frame) = self.parser.next_frame() {
            self.advance_servos(at_ns);
            match frame {
                Frame::Packet(packet) => self.handle_packet(&packet, at_ns),
                Frame::BadCrc { id, instruction, .. } => self.handle_bad_crc(id, instruction, at_ns),
            }
        }
    }

    fn handle_bad_crc(&mut self, id: u8, instruction: u8, t_ns: u64) {
        self.stats.bad_crc += 1;
        if id == BROADCAST_ID {
            return;
        }
        let class = Instruction::from_code(instruction);
        let mut replies = Vec::new();
        for i in self.listeners(id) {
            let servo = &self.servos[i];
            if replies_at(class, servo.status_return_level()) {
                let error = servo.error_byte(ErrorCode::CrcError);
                replies.push(Reply {
                    id,
                    bytes: packet::encode_status(id, error, &[]),
                    delay_ns: servo.return_delay_ns(),
                });
            }
        }
        self.transmit(replies, t_ns);
    }

    fn handle_packet(&mut self, packet: &InstructionPacket, t_ns: u64) {
        self.stats.by_code[usize::from(packet.instruction)] += 1;
        let broadcast = packet.id == BROADCAST_ID;
        // Any valid instruction packet for the servo's id or the broadcast id feeds its Bus
        // Watchdog; a status packet on the host's line is not an instruction.
        let instruction = packet.instruction != Instruction::Status.code();
        for i in 0..self.servos.len() {
            if instruction && (broadcast || self.servos[i].id() == packet.id) && self.hears(&self.servos[i]) {
                self.servos[i].note_instruction(t_ns);
            }
        }
        if broadcast && self.handle_sync(packet, t_ns) {
            return;
        }
        let request = Request::parse(packet);
        let replies = match request {
            Request::Status => Vec::new(),
            Request::SyncRead { addr, len, ids } if broadcast => {
                self.read_each(ids.iter().map(|&id| (id, addr, len)))
            }
            Request::BulkRead { entries } if broadcast => {
                self.read_each(entries.iter().map(|e| (e.id, e.addr, e.len)))
            }
            Request::FastSyncRead { addr, len, ids } if broadcast => {
                self.fast_read(ids.iter().map(|&id| (id, addr, len)), t_ns);
                Vec::new()
            }
            Request::FastBulkRead { entries } if broadcast => {
                self.fast_read(entries.iter().map(|e| (e.id, e.addr, e.len)), t_ns);
                Vec::new()
            }
            Request::SyncWrite { addr, entries } if broadcast => {
                for (id, data) in &entries {
                    self.sync_write_one(*id, addr, data, t_ns);
                }
                Vec::new()
            }
            Request::BulkWrite { entries } if broadcast => {
                for entry in &entries {
                    for i in self.listeners(entry.id) {
                        let _ = self.servos[i].write(entry.addr, &entry.data, t_ns);
                    }
                }
                Vec::new()
            }
            // Sync and Bulk instructions must be sent to the broadcast ID.
            Request::SyncRead { .. }
            | Request::BulkRead { .. }
            | Request::FastSyncRead { .. }
            | Request::FastBulkRead { .. }
            | Request::SyncWrite { .. }
            | Request::BulkWrite { .. } => Vec::new(),
            _ => self.execute_each(packet, &request, t_ns),
        };
        self.transmit(replies, t_ns);
    }

    /// Unicast-style instructions, to one id or (broadcast) to every servo in id order.
    fn execute_each(&mut self, packet: &InstructionPacket, request: &Request, t_ns: u64) -> Vec<Reply> {
        let broadcast = packet.id == BROADCAST_ID;
        if broadcast && *request == (Request::FactoryReset { option: 0xFF }) {
            // X-series firmware 42+ refuses a broadcast "reset all" (it would reset every ID).
            return Vec::new();
        }
        let mut targets: Vec<usize> = if broadcast {
            (0..self.servos.len()).filter(|&i| self.hears(&self.servos[i])).collect()
        } else {
            self.listeners(packet.id)
        };
        // Broadcast Ping replies come in id order.
        targets.sort_by_key(|&i| self.servos[i].id());
        let class = Instruction::from_code(packet.instruction);
        let mut replies = Vec::new();
        for i in targets {
            let servo = &mut self.servos[i];
            let (id, level, delay_ns) = (servo.id(), servo.status_return_level(), servo.return_delay_ns());
            let outcome = servo.execute(request, t_ns);
            let answer = class == Some(Instruction::Ping) || (!broadcast && replies_at(class, level));
            if answer {
                replies.push(Reply {
                    id,
                    bytes: packet::encode_status(id, outcome.error, &outcome.params),
                    delay_ns,
                });
            }
        }
        replies
    }

    /// Sync Read and Bulk Read: one status packet per listed servo, in list order. Each servo
    /// answers after the one before it, so the chain stops at the first listed servo that is
    /// absent or silent: "if one device does not respond in the middle, all IDs do not respond
    /// after that" (ROBOTIS, DynamixelSDK#364).
    fn read_each(&mut self, entries: impl Iterator<Item = (u8, u16, u16)>) -> Vec<Reply> {
        let mut replies = Vec::new();
        for (id, address, len) in entries {
            let listeners = self.listeners(id);
            if !listeners.iter().any(|&i| self.servos[i].status_return_level() >= 1) {
                break;
            }
            for i in listeners {
                let servo = &mut self.servos[i];
                if servo.status_return_level() < 1 {
                    continue;
                }
                let delay_ns = servo.return_delay_ns();
                let bytes = match servo.read(address, len) {
                    Ok(data) => packet::encode_status(id, servo.ok_byte(), &data),
                    Err(e) => packet::encode_status(id, servo.error_byte(e), &[]),
                };
                replies.push(Reply { id, bytes, delay_ns });
            }
        }
        replies
    }

    /// The two instructions a control loop sends every cycle, Sync Write and Fast Sync Read
    /// (broadcast, well-formed), handled straight from the packet's parameters; false for any
    /// other packet, which [`Request::parse`] then decodes.
    fn handle_sync(&mut self, packet: &InstructionPacket, t_ns: u64) -> bool {
        let p = &packet.params[..];
        if p.len() < 4 {
            return false;
        }
        let (addr, len) = (u16::from_le_bytes([p[0], p[1]]), u16::from_le_bytes([p[2], p[3]]));
        let rest = &p[4..];
        if packet.instruction == Instruction::SyncWrite.code() {
            let chunk = usize::from(len) + 1;
            if !rest.len().is_multiple_of(chunk) {
                return false;
            }
            for entry in rest.chunks(chunk) {
                self.sync_write_one(entry[0], addr, &entry[1..], t_ns);
            }
            true
        } else if packet.instruction == Instruction::FastSyncRead.code() {
            self.fast_read(rest.iter().map(|&id| (id, addr, len)), t_ns);
            true
        } else {
            false
        }
    }

    /// One servo's part of a Sync Write: every servo with the id that hears it.
    fn sync_write_one(&mut self, id: u8, addr: u16, data: &[u8], t_ns: u64) {
        for i in 0..self.servos.len() {
            if self.listens(i, id) {
                // Sync Write never replies, so rejections are silent.
                let _ = self.servos[i].write(addr, data, t_ns);
            }
        }
    }

    /// Fast Sync Read and Fast Bulk Read: one packet from ID 0xFE that the listed servos build
    /// in turn, put on the line. The first servo announces LEN for all of them; a servo that is
    /// absent, too old for fast reads or at Status Return Level 0 stays silent, and the packet
    /// ends there. Its layout is [`packet::encode_fast_reply`]'s.
    fn fast_read(&mut self, entries: impl Iterator<Item = (u8, u16, u16)> + Clone, t_ns: u64) {
        let declared = packet::fast_reply_len(entries.clone().map(|e| usize::from(e.2)));
        if declared + 7 > MAX_FAST_REPLY_BYTES {
            return;
        }
        let mut out = std::mem::take(&mut self.reply_buf);
        out.clear();
        out.extend_from_slice(&packet::HEADER);
        out.push(BROADCAST_ID);
        out.extend_from_slice(&(declared as u16).to_le_bytes());
        out.push(Instruction::Status.code());
        let mut running = crc::checksum(&out);
        let mut delay_ns = None;
        for (id, address, len) in entries {
            let Some(i) = (0..self.servos.len()).find(|&i| {
                self.listens(i, id)
                    && self.servos[i].supports_fast_read()
                    && self.servos[i].status_return_level() >= 1
            }) else {
                break;
            };
            let servo = &mut self.servos[i];
            delay_ns.get_or_insert(servo.return_delay_ns());
            let start = out.len();
            out.extend_from_slice(&[0, id]);
            out[start] = match servo.read_into(address, len, &mut out) {
                Ok(()) => servo.ok_byte(),
                Err(e) => {
                    out.resize(start + 2 + usize::from(len), 0);
                    servo.error_byte(e)
                }
            };
            running = crc::update(running, &out[start..]);
            out.extend_from_slice(&running.to_le_bytes());
            running = crc::update(running, &running.to_le_bytes());
        }
        if let Some(delay_ns) = delay_ns {
            let mut cursor = t_ns;
            self.transmit_one(&mut cursor, t_ns, BROADCAST_ID, &mut out, delay_ns);
        }
        self.reply_buf = out;
    }

    /// Puts replies on the RX line one after another, through the fault injector.
    fn transmit(&mut self, replies: Vec<Reply>, t_ns: u64) {
        let mut cursor = t_ns;
        for mut reply in replies {
            self.transmit_one(&mut cursor, t_ns, reply.id, &mut reply.bytes, reply.delay_ns);
        }
    }

    /// Puts one reply on the RX line after the replies before it (`cursor`: when the previous
    /// one ended), through the fault injector.
    fn transmit_one(&mut self, cursor: &mut u64, t_ns: u64, id: u8, bytes: &mut [u8], delay_ns: u64) {
        self.stats.replies += 1;
        let fate = self.faults.decide();
        let mut start = if self.wire_time { (*cursor + delay_ns).max(self.rx_free_ns) } else { t_ns };
        if fate.drop {
            // Lost on the way: the line was busy, the host saw nothing.
            self.faults.log(start, FaultKind::DroppedReply { id });
            *cursor = start + self.bytes_ns(bytes.len());
            self.rx_free_ns = self.rx_free_ns.max(*cursor);
            return;
        }
        if let Some(garbage) = fate.garbage {
            self.faults.log(start, FaultKind::Garbage { id, len: garbage.len() });
            start = self.push_rx(start, &garbage);
        }
        if fate.corrupt_crc {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x5A;
            self.faults.log(start, FaultKind::CorruptedCrc { id });
        }
        *cursor = self.push_rx(start, bytes);
    }

    /// Queues bytes whose transmission starts at `start_ns`, through the adapter; returns when
    /// the last has come off the wire (the line is free from then).
    fn push_rx(&mut self, start_ns: u64, bytes: &[u8]) -> u64 {
        if !self.wire_time {
            for &byte in bytes {
                self.adapter.push(&mut self.rx, start_ns, byte);
            }
            return start_ns;
        }
        let mut ends = ByteEnds::new(self.baud_rate);
        for &byte in bytes {
            self.adapter.push(&mut self.rx, start_ns + ends.next(), byte);
        }
        let end = start_ns + self.bytes_ns(bytes.len());
        self.rx_free_ns = self.rx_free_ns.max(end);
        end
    }
}

/// [`Sim::bytes_ns`] of 1, 2, 3, … bytes in turn, by adding one byte's quotient and remainder
/// instead of dividing for every byte of a packet: the same floors.
struct ByteEnds {
    baud: u64,
    step: (u64, u64),
    ns: u64,
    remainder: u64,
}

impl ByteEnds {
    fn new(baud_rate: u32) -> ByteEnds {
        let baud = u64::from(baud_rate);
        let bit_ns = 10 * 1_000_000_000;
        ByteEnds { baud, step: (bit_ns / baud, bit_ns % baud), ns: 0, remainder: 0 }
    }

    /// When the next byte has come off the wire, ns after the first started.
    fn next(&mut self) -> u64 {
        self.ns += self.step.0;
        self.remainder += self.step.1;
        if self.remainder >= self.baud {
            self.remainder -= self.baud;
            self.ns += 1;
        }
        self.ns
    }
}

/// Whether a servo at this Status Return Level answers this instruction (Ping always).
fn replies_at(instruction: Option<Instruction>, level: u8) -> bool {
    match instruction {
        Some(Instruction::Ping) => true,
        Some(i) if i.is_read() => level >= 1,
        _ => level >= 2,
    }
}

/// A [`Sim`] shared between the port and the test that inspects it.
#[derive(Clone, Debug)]
pub struct SharedSim {
    inner: Arc<Mutex<Sim>>,
}

impl SharedSim {
    #[must_use]
    pub fn new(sim: Sim) -> SharedSim {
        SharedSim { inner: Arc::new(Mutex::new(sim)) }
    }

    /// Locks the sim. A panic in another holder does not poison it for the rest.
    pub fn lock(&self) -> MutexGuard<'_, Sim> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Runs `f` with the sim locked.
    pub fn with<R>(&self, f: impl FnOnce(&mut Sim) -> R) -> R {
        f(&mut self.lock())
    }
}

#[cfg(test)]
mod tests {
    use super::ByteEnds;

    #[test]
    fn byte_ends_are_the_divided_times() {
        for baud in [1, 7, 9_600, 57_600, 1_000_000, 3_000_000, 4_000_000, 4_500_000, 10_500_000, u32::MAX] {
            let mut ends = ByteEnds::new(baud);
            for n in 1..2_000u64 {
                assert_eq!(
                    ends.next(),
                    (u128::from(n) * 10_000_000_000 / u128::from(baud)) as u64,
                    "{baud} {n}"
                );
            }
        }
    }
}
