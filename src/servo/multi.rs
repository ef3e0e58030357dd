//! A puppet on several buses, driven as one [`Bus`]: each port has its own I/O thread, and the
//! per-cycle read and write go out on every port at once and are joined before they return, so
//! a cycle costs its slowest bus rather than the sum of them.
//!
//! Transactions on single servos (ping, register access, reboot) run on the caller's thread on
//! the servo's port. Nothing allocates on the per-cycle path: each port's buffers are sized for
//! a full bus when the bus is made, and the hand-over is a lock and a condition variable. A failure on one port is that port's: the others are still read and written, every
//! failing port's error is reported ([`Bus::drain_more_errors`]), and only the ports that
//! vanished are opened again.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use super::bus::{Bus, BusError, ErrorKind, Reading, ServoInfo};
use super::reg::Register;

pub use crate::settings::MAX_BUSES;

/// IDs a bus can address (0–252).
const IDS: usize = 253;
/// No port: an ID that is on none of the buses.
const NONE: u8 = u8::MAX;

/// A port's bus and its share of the cycle's transaction.
struct Port {
    bus: Box<dyn Bus + Send>,
    ids: Vec<u8>,
    readings: Vec<Reading>,
    goals: Vec<i32>,
    bytes: Vec<u8>,
    result: Result<(), BusError>,
    /// The job handed to the I/O thread, until it takes it.
    job: Option<Job>,
    /// The I/O thread finished the last job.
    done: bool,
}

#[derive(Clone, Copy)]
enum Job {
    Read,
    Write,
    ReadU8s(Register<u8>),
    /// Run at this SCHED_FIFO priority, set by this function (the runtime's).
    Priority(fn(u8) -> Result<(), i32>, u8),
    Stop,
}

/// A port and the condition its two threads wait on (a job handed over, a job done).
struct Shared {
    port: Mutex<Port>,
    changed: Condvar,
}

struct Worker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    fn port(&self) -> MutexGuard<'_, Port> {
        lock(&self.shared.port)
    }

    /// Hands `job` to the I/O thread.
    fn start(&self, mut port: MutexGuard<'_, Port>, job: Job) {
        port.job = Some(job);
        port.done = false;
        drop(port);
        self.shared.changed.notify_all();
    }

    /// Waits for the I/O thread's job and takes its result.
    fn finish(&self) -> Result<(), BusError> {
        let mut port = self.port();
        while !port.done {
            port = self.shared.changed.wait(port).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        std::mem::replace(&mut port.result, Ok(()))
    }
}

/// Called before every transaction (e.g. to bring simulated ports' clocks together, so that
/// the ports' transactions of one phase start at the same simulated time).
pub type BeforeEach = Box<dyn FnMut() + Send>;

/// Several buses as one.
pub struct MultiBus {
    workers: Vec<Worker>,
    /// The port of each ID.
    route: [u8; IDS],
    gone: [bool; MAX_BUSES],
    more: Vec<BusError>,
    before: Option<BeforeEach>,
    /// Per-port scratch for transactions run on the caller's thread.
    scratch_ids: Vec<u8>,
    scratch_values: Vec<u32>,
}

fn lock(port: &Mutex<Port>) -> MutexGuard<'_, Port> {
    // A worker that panicked left its port as it was; the next transaction reports what it finds.
    port.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn on_port(mut e: BusError, port: usize) -> BusError {
    e.bus = Some(port);
    e
}

fn worker(shared: &Shared) {
    let mut port = lock(&shared.port);
    loop {
        let Some(job) = port.job.take() else {
            port = shared.changed.wait(port).unwrap_or_else(std::sync::PoisonError::into_inner);
            continue;
        };
        let Port { bus, ids, readings, goals, bytes, result, .. } = &mut *port;
        *result = match job {
            Job::Read => bus.read_positions(ids, readings),
            Job::Write => bus.write_goals(ids, goals),
            Job::ReadU8s(register) => bus.read_u8s(ids, register, bytes),
            Job::Priority(set, p) => set(p).map_err(|errno| {
                BusError::new(
                    ErrorKind::Io,
                    "raise the I/O thread's priority",
                    None,
                    format!("SCHED_FIFO priority {p}: {}", std::io::Error::from_raw_os_error(errno)),
                )
            }),
            Job::Stop => return,
        };
        port.done = true;
        shared.changed.notify_all();
    }
}

impl MultiBus {
    /// Drives `ports`, port `i` serving the servos `servos[i]`; starts one I/O thread per port.
    /// Fails when an ID is on two ports or there are more than [`MAX_BUSES`].
    pub fn new(ports: Vec<(Box<dyn Bus + Send>, Vec<u8>)>) -> Result<MultiBus, BusError> {
        let invalid = |detail: String| BusError::new(ErrorKind::Invalid, "drive several buses", None, detail);
        if ports.is_empty() || ports.len() > MAX_BUSES {
            return Err(invalid(format!("{} buses: 1–{MAX_BUSES} are possible", ports.len())));
        }
        let mut route = [NONE; IDS];
        let mut workers = Vec::with_capacity(ports.len());
        for (i, (bus, servos)) in ports.into_iter().enumerate() {
            for &id in &servos {
                let slot = route.get_mut(usize::from(id)).ok_or_else(|| invalid(format!("servo ID {id}")))?;
                if *slot != NONE {
                    return Err(invalid(format!("servo {id} is on bus {} and bus {i}", *slot)));
                }
                *slot = i as u8;
            }
            let shared = Arc::new(Shared {
                port: Mutex::new(Port {
                    bus,
                    ids: Vec::with_capacity(IDS),
                    readings: Vec::with_capacity(IDS),
                    goals: Vec::with_capacity(IDS),
                    bytes: Vec::with_capacity(IDS),
                    result: Ok(()),
                    job: None,
                    done: false,
                }),
                changed: Condvar::new(),
            });
            let theirs = shared.clone();
            let thread = std::thread::Builder::new()
                .name(format!("flinch-bus{i}"))
                .spawn(move || worker(&theirs))
                .map_err(|e| invalid(format!("cannot start bus {i}'s I/O thread: {e}")))?;
            workers.push(Worker { shared, thread: Some(thread) });
        }
        Ok(MultiBus {
            workers,
            route,
            gone: [false; MAX_BUSES],
            more: Vec::with_capacity(MAX_BUSES),
            before: None,
            scratch_ids: Vec::with_capacity(IDS),
            scratch_values: Vec::with_capacity(IDS),
        })
    }

    /// `ports` as one bus: a single port as it is, several driven together.
    pub fn joined(mut ports: Vec<(Box<dyn Bus + Send>, Vec<u8>)>) -> Result<Box<dyn Bus + Send>, BusError> {
        if ports.len() == 1 {
            return Ok(ports.remove(0).0);
        }
        Ok(Box::new(MultiBus::new(ports)?))
    }

    /// The same buses, calling `before` ahead of every transaction.
    #[must_use]
    pub fn with_before_each(mut self, before: BeforeEach) -> MultiBus {
        self.before = Some(before);
        self
    }

    fn before(&mut self) {
        self.more.clear();
        if let Some(f) = self.before.as_mut() {
            f();
        }
    }

    fn port_of(&self, id: u8, op: &str) -> Result<usize, BusError> {
        match self.route.get(usize::from(id)) {
            Some(&p) if p != NONE => Ok(usize::from(p)),
            _ => Err(BusError::new(ErrorKind::Invalid, op, Some(id), "the servo is on none of the buses")),
        }
    }

    /// Refuses `ids` unless every one is on a bus.
    fn all_routed(&self, ids: &[u8], op: &str) -> Result<(), BusError> {
        ids.iter().try_for_each(|&id| self.port_of(id, op).map(|_| ()))
    }

    /// Notes port `p`'s outcome; an error is returned tagged with its port.
    fn settle<T>(&mut self, p: usize, result: Result<T, BusError>) -> Result<T, BusError> {
        match result {
            Ok(v) => {
                self.gone[p] = false;
                Ok(v)
            }
            Err(e) => {
                if e.kind() == ErrorKind::Disconnected {
                    self.gone[p] = true;
                }
                Err(on_port(e, p))
            }
        }
    }

    /// Runs `f` on one servo's port, on this thread.
    fn on_servo<T>(
        &mut self,
        id: u8,
        op: &str,
        f: impl FnOnce(&mut dyn Bus) -> Result<T, BusError>,
    ) -> Result<T, BusError> {
        self.before();
        let p = self.port_of(id, op)?;
        let result = f(self.workers[p].port().bus.as_mut());
        self.settle(p, result)
    }

    /// Runs `f` on every port in turn, on this thread; the first error is returned, the others
    /// kept for [`Bus::drain_more_errors`].
    fn on_each(&mut self, mut f: impl FnMut(&mut dyn Bus) -> Result<(), BusError>) -> Result<(), BusError> {
        self.before();
        let mut first = None;
        for p in 0..self.workers.len() {
            let result = f(self.workers[p].port().bus.as_mut());
            if let Err(e) = self.settle(p, result) {
                self.keep(&mut first, e);
            }
        }
        first.map_or(Ok(()), Err)
    }

    fn keep(&mut self, first: &mut Option<BusError>, e: BusError) {
        if first.is_none() {
            *first = Some(e);
        } else {
            self.more.push(e);
        }
    }

    /// Runs `f` on each port with the IDs of `ids` on it (and their values), on this thread.
    fn on_ids(
        &mut self,
        ids: &[u8],
        values: &[u32],
        op: &str,
        mut f: impl FnMut(&mut dyn Bus, &[u8], &[u32]) -> Result<(), BusError>,
    ) -> Result<(), BusError> {
        self.before();
        self.all_routed(ids, op)?;
        let mut first = None;
        for p in 0..self.workers.len() {
            self.scratch_ids.clear();
            self.scratch_values.clear();
            for (i, &id) in ids.iter().enumerate() {
                if usize::from(self.route[usize::from(id)]) == p {
                    self.scratch_ids.push(id);
                    if let Some(&v) = values.get(i) {
                        self.scratch_values.push(v);
                    }
                }
            }
            if self.scratch_ids.is_empty() {
                continue;
            }
            let result = f(self.workers[p].port().bus.as_mut(), &self.scratch_ids, &self.scratch_values);
            if let Err(e) = self.settle(p, result) {
                self.keep(&mut first, e);
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// Hands each port its IDs of `ids` (and fills its buffers with `fill`), runs `job` on every
    /// port that has some at once, and waits for all of them.
    fn parallel(
        &mut self,
        ids: &[u8],
        job: Job,
        mut fill: impl FnMut(&mut Port, usize),
    ) -> Result<(), BusError> {
        self.before();
        self.all_routed(ids, "bus transaction")?;
        let mut started = [false; MAX_BUSES];
        for (p, w) in self.workers.iter().enumerate() {
            let mut port = w.port();
            port.ids.clear();
            for (i, &id) in ids.iter().enumerate() {
                if usize::from(self.route[usize::from(id)]) == p {
                    port.ids.push(id);
                    fill(&mut port, i);
                }
            }
            if port.ids.is_empty() {
                continue;
            }
            w.start(port, job);
            started[p] = true;
        }
        let mut first = None;
        for p in (0..self.workers.len()).filter(|&p| started[p]) {
            let result = self.workers[p].finish();
            if let Err(e) = self.settle(p, result) {
                self.keep(&mut first, e);
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// Copies each port's per-ID results back into `out`, in the order of `ids`.
    fn gather<T: Copy>(&self, ids: &[u8], out: &mut [T], from: impl Fn(&Port) -> &[T]) {
        let mut cursor = [0usize; MAX_BUSES];
        let ports: [Option<MutexGuard<'_, Port>>; MAX_BUSES] =
            std::array::from_fn(|p| self.workers.get(p).map(Worker::port));
        for (slot, &id) in out.iter_mut().zip(ids) {
            let Some(p) = self.route.get(usize::from(id)).map(|&p| usize::from(p)).filter(|&p| p < MAX_BUSES)
            else {
                continue;
            };
            if let Some(port) = &ports[p]
                && let Some(&v) = from(port).get(cursor[p])
            {
                *slot = v;
            }
            cursor[p] += 1;
        }
    }
}

impl Drop for MultiBus {
    fn drop(&mut self) {
        for w in &mut self.workers {
            let port = w.port();
            w.start(port, Job::Stop);
            if let Some(t) = w.thread.take() {
                let _ = t.join();
            }
        }
    }
}

impl Bus for MultiBus {
    fn read_positions(&mut self, ids: &[u8], out: &mut [Reading]) -> Result<(), BusError> {
        let result = self.parallel(ids, Job::Read, |port, _| port.readings.push(Reading::default()));
        // The ports that answered have their readings in `out` even when another failed.
        self.gather(ids, out, |p| &p.readings);
        for w in &self.workers {
            w.port().readings.clear();
        }
        result
    }

    fn write_goals(&mut self, ids: &[u8], goals: &[i32]) -> Result<(), BusError> {
        let result =
            self.parallel(ids, Job::Write, |port, i| port.goals.push(goals.get(i).copied().unwrap_or(0)));
        for w in &self.workers {
            w.port().goals.clear();
        }
        result
    }

    fn read_u8s(&mut self, ids: &[u8], register: Register<u8>, out: &mut [u8]) -> Result<(), BusError> {
        let result = self.parallel(ids, Job::ReadU8s(register), |port, _| port.bytes.push(0));
        self.gather(ids, out, |p| &p.bytes);
        for w in &self.workers {
            w.port().bytes.clear();
        }
        result
    }

    fn ping(&mut self, id: u8) -> Result<Option<ServoInfo>, BusError> {
        self.on_servo(id, "ping", |b| b.ping(id))
    }

    fn scan(&mut self) -> Result<Vec<ServoInfo>, BusError> {
        let mut found = Vec::new();
        let result = self.on_each(|b| {
            found.extend(b.scan()?);
            Ok(())
        });
        found.sort_by_key(|s| s.id);
        result.map(|()| found)
    }

    fn read_register(&mut self, id: u8, addr: u8, len: u8) -> Result<u32, BusError> {
        self.on_servo(id, "read register", |b| b.read_register(id, addr, len))
    }

    fn write_register(&mut self, id: u8, addr: u8, len: u8, value: u32) -> Result<(), BusError> {
        self.on_servo(id, "write register", |b| b.write_register(id, addr, len, value))
    }

    fn sync_write_register(&mut self, ids: &[u8], addr: u8, len: u8, values: &[u32]) -> Result<(), BusError> {
        self.on_ids(ids, values, "sync write", |b, ids, values| b.sync_write_register(ids, addr, len, values))
    }

    fn torque_off_all(&mut self) -> Result<(), BusError> {
        self.on_each(|b| b.torque_off_all())
    }

    fn reboot(&mut self, id: u8) -> Result<(), BusError> {
        self.on_servo(id, "reboot", |b| b.reboot(id))
    }

    fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), BusError> {
        self.on_each(|b| b.set_read_timeout(timeout))
    }

    /// Opens the ports that vanished again; fails while one of them is still gone.
    fn reopen(&mut self) -> Result<(), BusError> {
        self.more.clear();
        let mut first = None;
        for p in 0..self.workers.len() {
            if !self.gone[p] {
                continue;
            }
            let result = self.workers[p].port().bus.reopen();
            match result {
                Ok(()) => self.gone[p] = false,
                Err(e) => self.keep(&mut first, on_port(e, p)),
            }
        }
        first.map_or(Ok(()), Err)
    }

    fn use_fast_sync_read(&mut self, enabled: bool) {
        for w in &self.workers {
            w.port().bus.use_fast_sync_read(enabled);
        }
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), BusError> {
        self.on_ids(ids, &[], "torque", |b, ids, _| b.set_torque(ids, on))
    }

    fn hardware_error_status(&mut self, id: u8) -> Result<u8, BusError> {
        self.on_servo(id, "read hardware error status", |b| b.hardware_error_status(id))
    }

    fn set_bus_watchdog(&mut self, ids: &[u8], period: Duration) -> Result<(), BusError> {
        self.on_ids(ids, &[], "bus watchdog", |b, ids, _| b.set_bus_watchdog(ids, period))
    }

    fn set_io_priority(&mut self, priority: u8, set: fn(u8) -> Result<(), i32>) -> Result<(), BusError> {
        let mut first = None;
        for p in 0..self.workers.len() {
            let port = self.workers[p].port();
            self.workers[p].start(port, Job::Priority(set, priority));
            if let Err(e) = self.workers[p].finish() {
                first.get_or_insert(on_port(e, p));
            }
        }
        first.map_or(Ok(()), Err)
    }

    fn port_count(&self) -> usize {
        self.workers.len()
    }

    fn port_gone(&self, port: usize) -> bool {
        self.gone.get(port).copied().unwrap_or(false)
    }

    fn drain_more_errors(&mut self, f: &mut dyn FnMut(BusError)) {
        for e in self.more.drain(..) {
            f(e);
        }
    }
}

#[cfg(test)]
mod tests;
