//! An in-process serial port on the simulated bus, in lock-step with a [`SimClock`].
//!
//! No threads, no sleeps: `write` hands the bytes to the bus at the clock's time; `read`
//! returns reply bytes readable at that time, or, when there are none, moves the clock to the
//! time the next byte becomes readable if that is within the port's timeout, else moves it by
//! the timeout and fails with [`io::ErrorKind::TimedOut`]. `flush` waits (moves the clock) until
//! the TX line has sent everything, as `tcdrain` does. While the bus is disconnected by fault
//! injection, `write` fails with `BrokenPipe` and `read` with `NotConnected`. Once the adapter
//! has been unplugged (`unplug=`), a port opened before is dead for good: every call fails with
//! ENODEV, as a vanished USB device's descriptor does; [`SimPort::open`] refuses while unplugged.
//! A `stall=` window holds the host's first write in it back to the window's end.

use std::io;
use std::time::Duration;

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

use crate::bus::SharedSim;
use crate::clock::SimClock;

/// Name the port reports.
pub const PORT_NAME: &str = "flinch-sim";

/// Called with the virtual time a read has moved the clock to; a real-time caller sleeps there.
pub type Pacer = std::sync::Arc<dyn Fn(Duration) + Send + Sync>;

/// errno of a vanished device.
const ENODEV: i32 = 19;
/// errno of a device path that does not exist (yet).
const ENOENT: i32 = 2;

/// A `serialport::SerialPort` whose other end is a [`crate::Sim`].
pub struct SimPort {
    sim: SharedSim,
    clock: SimClock,
    /// When set, waiting for a reply also takes real time (see [`SimPort::with_pacer`]).
    pacer: Option<Pacer>,
    timeout: Duration,
    /// The sim's unplug count when this port was opened: once it moves on, the port is dead.
    generation: u64,
    data_bits: DataBits,
    flow_control: FlowControl,
    parity: Parity,
    stop_bits: StopBits,
}

impl SimPort {
    /// A port on `sim` driven by `clock`, with a 100 ms read timeout.
    #[must_use]
    pub fn new(sim: SharedSim, clock: SimClock) -> SimPort {
        let generation = sim.lock().unplug_generation();
        SimPort {
            sim,
            clock,
            pacer: None,
            timeout: Duration::from_millis(100),
            generation,
            data_bits: DataBits::Eight,
            flow_control: FlowControl::None,
            parity: Parity::None,
            stop_bits: StopBits::One,
        }
    }

    /// Opens a port as a host reopening its device would: fails (ENOENT, the device node is
    /// gone) while the adapter is unplugged.
    pub fn open(sim: SharedSim, clock: SimClock) -> io::Result<SimPort> {
        {
            let mut s = sim.lock();
            s.advance_to(clock.now());
            if s.is_unplugged() {
                return Err(io::Error::from_raw_os_error(ENOENT));
            }
        }
        Ok(SimPort::new(sim, clock))
    }

    /// Whether the adapter has been unplugged since this port was opened.
    fn dead(&self, sim: &crate::Sim) -> bool {
        sim.unplug_generation() != self.generation
    }

    /// The same port with another read timeout.
    #[must_use]
    pub fn with_timeout(mut self, timeout: Duration) -> SimPort {
        self.timeout = timeout;
        self
    }

    /// The same port, but every read that moves the clock then calls `pacer` with the new time,
    /// so a caller running in real time can sleep until the reply would really have arrived
    /// (wire time then costs real time, as on hardware). Without a pacer the port is lock-step.
    #[must_use]
    pub fn with_pacer(mut self, pacer: Pacer) -> SimPort {
        self.pacer = Some(pacer);
        self
    }

    #[must_use]
    pub fn sim(&self) -> &SharedSim {
        &self.sim
    }

    #[must_use]
    pub fn clock(&self) -> &SimClock {
        &self.clock
    }
}

fn disconnected(kind: io::ErrorKind, what: &str, at: Duration) -> io::Error {
    io::Error::new(kind, format!("flinch-sim: {what}: bus disconnected (injected fault) at {at:?}"))
}

fn vanished() -> io::Error {
    io::Error::from_raw_os_error(ENODEV)
}

fn vanished_serial() -> serialport::Error {
    serialport::Error::new(serialport::ErrorKind::NoDevice, "flinch-sim: the adapter was unplugged")
}

fn unsupported(what: &str) -> serialport::Error {
    serialport::Error::new(
        serialport::ErrorKind::Io(io::ErrorKind::Unsupported),
        format!("flinch-sim: the simulated port cannot {what}"),
    )
}

impl io::Write for SimPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut now = self.clock.now();
        let mut sim = self.sim.lock();
        sim.advance_to(now);
        if self.dead(&sim) {
            return Err(vanished());
        }
        if let Some(end) = sim.take_stall(now) {
            // The host was frozen: this write goes out only when it thaws.
            self.clock.advance_to(end);
            now = self.clock.now();
            if let Some(pace) = &self.pacer {
                pace(now);
            }
            sim.advance_to(now);
            if self.dead(&sim) {
                return Err(vanished());
            }
        }
        sim.write_bytes(now, buf).map_err(|_| disconnected(io::ErrorKind::BrokenPipe, "write", sim.now()))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        let mut sim = self.sim.lock();
        if self.dead(&sim) {
            return Err(vanished());
        }
        sim.advance_to(self.clock.now());
        let idle = sim.tx_idle_at();
        self.clock.advance_to(idle);
        sim.advance_to(self.clock.now());
        Ok(())
    }
}

impl io::Read for SimPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let start = self.clock.now();
        let result = self.read_lockstep(buf, start);
        let now = self.clock.now();
        if now > start
            && let Some(pace) = &self.pacer
        {
            pace(now);
        }
        result
    }
}

impl SimPort {
    fn read_lockstep(&mut self, buf: &mut [u8], start: Duration) -> io::Result<usize> {
        let deadline = start + self.timeout;
        let mut sim = self.sim.lock();
        let mut now = start;
        loop {
            let n = sim.read_bytes(now, buf);
            if self.dead(&sim) {
                return Err(vanished());
            }
            if sim.is_disconnected() {
                return Err(disconnected(io::ErrorKind::NotConnected, "read", sim.now()));
            }
            if n > 0 {
                return Ok(n);
            }
            match sim.next_event() {
                Some(next) if next <= deadline => {
                    // Waiting for a reply: take the whole burst that fits the buffer at once
                    // rather than one byte per call (what a serial driver does for a blocked read).
                    let burst = sim.rx_burst_end(buf.len(), deadline).unwrap_or(next);
                    now = burst.max(next).max(now);
                    self.clock.advance_to(now);
                }
                _ => {
                    self.clock.advance_to(deadline);
                    sim.advance_to(deadline);
                    if sim.is_disconnected() {
                        return Err(disconnected(io::ErrorKind::NotConnected, "read", deadline));
                    }
                    return Err(io::Error::new(
                        io::ErrorKind::TimedOut,
                        format!(
                            "flinch-sim: no reply byte within {:?} (read started at {start:?})",
                            self.timeout
                        ),
                    ));
                }
            }
        }
    }
}

impl SerialPort for SimPort {
    fn name(&self) -> Option<String> {
        Some(PORT_NAME.to_string())
    }

    fn baud_rate(&self) -> serialport::Result<u32> {
        Ok(self.sim.lock().baud_rate())
    }

    fn data_bits(&self) -> serialport::Result<DataBits> {
        Ok(self.data_bits)
    }

    fn flow_control(&self) -> serialport::Result<FlowControl> {
        Ok(self.flow_control)
    }

    fn parity(&self) -> serialport::Result<Parity> {
        Ok(self.parity)
    }

    fn stop_bits(&self) -> serialport::Result<StopBits> {
        Ok(self.stop_bits)
    }

    fn timeout(&self) -> Duration {
        self.timeout
    }

    fn set_baud_rate(&mut self, baud_rate: u32) -> serialport::Result<()> {
        if baud_rate == 0 {
            return Err(serialport::Error::new(
                serialport::ErrorKind::InvalidInput,
                "flinch-sim: baud rate 0 bps",
            ));
        }
        let mut sim = self.sim.lock();
        sim.advance_to(self.clock.now());
        sim.set_baud_rate(baud_rate);
        Ok(())
    }

    /// Stored only: the simulated line is always 8N1.
    fn set_data_bits(&mut self, data_bits: DataBits) -> serialport::Result<()> {
        self.data_bits = data_bits;
        Ok(())
    }

    fn set_flow_control(&mut self, flow_control: FlowControl) -> serialport::Result<()> {
        self.flow_control = flow_control;
        Ok(())
    }

    fn set_parity(&mut self, parity: Parity) -> serialport::Result<()> {
        self.parity = parity;
        Ok(())
    }

    fn set_stop_bits(&mut self, stop_bits: StopBits) -> serialport::Result<()> {
        self.stop_bits = stop_bits;
        Ok(())
    }

    fn set_timeout(&mut self, timeout: Duration) -> serialport::Result<()> {
        self.timeout = timeout;
        Ok(())
    }

    /// Modem lines do nothing on the simulated bus.
    fn write_request_to_send(&mut self, _level: bool) -> serialport::Result<()> {
        Ok(())
    }

    fn write_data_terminal_ready(&mut self, _level: bool) -> serialport::Result<()> {
        Ok(())
    }

    fn read_clear_to_send(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }

    fn read_data_set_ready(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }

    fn read_ring_indicator(&mut self) -> serialport::Result<bool> {
        Ok(false)
    }

    fn read_carrier_detect(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }

    fn bytes_to_read(&self) -> serialport::Result<u32> {
        let mut sim = self.sim.lock();
        sim.advance_to(self.clock.now());
        if self.dead(&sim) {
            return Err(vanished_serial());
        }
        Ok(sim.readable_bytes() as u32)
    }

    fn bytes_to_write(&self) -> serialport::Result<u32> {
        let mut sim = self.sim.lock();
        sim.advance_to(self.clock.now());
        if self.dead(&sim) {
            return Err(vanished_serial());
        }
        Ok(sim.unsent_bytes() as u32)
    }

    fn clear(&self, buffer_to_clear: ClearBuffer) -> serialport::Result<()> {
        let mut sim = self.sim.lock();
        sim.advance_to(self.clock.now());
        if self.dead(&sim) {
            return Err(vanished_serial());
        }
        match buffer_to_clear {
            ClearBuffer::Input => sim.clear_input(),
            ClearBuffer::Output => sim.clear_output(),
            ClearBuffer::All => {
                sim.clear_input();
                sim.clear_output();
            }
        }
        Ok(())
    }

    fn try_clone(&self) -> serialport::Result<Box<dyn SerialPort>> {
        Err(unsupported("be cloned (one lock-step port per bus; share the SharedSim instead)"))
    }

    fn set_break(&self) -> serialport::Result<()> {
        Err(unsupported("send a break"))
    }

    fn clear_break(&self) -> serialport::Result<()> {
        Err(unsupported("send a break"))
    }
}
