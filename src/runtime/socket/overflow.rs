//! Connections beyond the limit: one thread waits on them all, reads one line from each, and
//! serves `estop`, `status` and `shutdown` from it.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::runtime::command::{Command, CommandError, MAX_LINE_BYTES, Reply};

use super::server::{Shared, ask_loop, parse_line, refuse, send};
use super::*;

/// The accept thread's side of the overflow thread, which serves connections beyond
/// [`MAX_CONNECTIONS`].
pub(super) struct Overflow {
    to_thread: Sender<UnixStream>,
    /// One byte per connection handed over wakes the thread's poll(2); closing it stops the
    /// thread.
    wake: UnixStream,
    thread: JoinHandle<()>,
}

impl Overflow {
    pub(super) fn spawn(shared: &Arc<Shared>, stop_rx: &Receiver<()>) -> io::Result<Overflow> {
        let (wake, woken) = UnixStream::pair()?;
        wake.set_nonblocking(true)?;
        woken.set_nonblocking(true)?;
        // Unbounded: the thread takes everything each time round and pushes out the oldest, so a
        // new connection (the e-stop) is never the one refused. Only this user can connect.
        let (to_thread, incoming) = crossbeam_channel::unbounded();
        let shared = Arc::clone(shared);
        let stop_rx = stop_rx.clone();
        let thread = thread::Builder::new()
            .name("flinch-ctl-overflow".into())
            .stack_size(THREAD_STACK_BYTES)
            .spawn(move || {
                crate::runtime::rt::demote_current_thread();
                overflow_loop(&incoming, &woken, &shared, &stop_rx);
            })?;
        Ok(Overflow { to_thread, wake, thread })
    }

    /// Passes a connection beyond the limit to the overflow thread. Never blocks.
    pub(super) fn hand(&self, stream: UnixStream) {
        match self.to_thread.try_send(stream) {
            Ok(()) => {
                // A full wake buffer already has the thread on its way.
                let _ = (&self.wake).write(&[1]);
            }
            Err(TrySendError::Full(stream) | TrySendError::Disconnected(stream)) => {
                refuse(&stream, &Refusal::TooMany);
            }
        }
    }

    pub(super) fn close(self) {
        let Overflow { to_thread, wake, thread } = self;
        drop(to_thread);
        drop(wake);
        if thread.join().is_err() {
            tracing::warn!("the control socket's overflow thread panicked");
        }
    }
}

/// A connection beyond the limit, waiting for its one line.
struct Waiting {
    stream: UnixStream,
    line: Vec<u8>,
    deadline: Instant,
}

/// Waits on every connection beyond the limit at once, so a silent one never delays another;
/// each gets one line served (or refused) and is closed.
fn overflow_loop(
    incoming: &Receiver<UnixStream>,
    woken: &UnixStream,
    shared: &Shared,
    stop_rx: &Receiver<()>,
) {
    let mut waiting: VecDeque<Waiting> = VecDeque::new();
    let mut fds: Vec<libc::pollfd> = Vec::new();
    let poll_fd = |fd: i32| libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    loop {
        let now = Instant::now();
        waiting.retain(|w| {
            let in_time = w.deadline > now;
            if !in_time {
                refuse(&w.stream, &Refusal::TooMany);
            }
            in_time
        });
        let timeout_ms = waiting.iter().map(|w| w.deadline).min().map_or(-1, |d| {
            // Rounded up, so the deadline has passed when poll returns.
            let ms = d.saturating_duration_since(now).as_micros().div_ceil(1000);
            i32::try_from(ms).unwrap_or(i32::MAX)
        });
        fds.clear();
        fds.push(poll_fd(woken.as_raw_fd()));
        fds.extend(waiting.iter().map(|w| poll_fd(w.stream.as_raw_fd())));
        // SAFETY: `fds` holds `fds.len()` initialised pollfds whose descriptors stay open
        // (owned by `woken` and `waiting`) for the call.
        let rc = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, timeout_ms) };
        if rc < 0 {
            let e = io::Error::last_os_error();
            if e.kind() != io::ErrorKind::Interrupted {
                tracing::warn!("control socket: poll failed: {e}");
                thread::sleep(Duration::from_millis(50));
            }
            continue;
        }
        if fds[0].revents != 0 && !drain(woken) {
            // The accept thread has gone: the server is stopping.
            return;
        }
        // `fds[1..]` follows `waiting` as it was when polled.
        let ready: Vec<bool> = fds[1..].iter().map(|f| f.revents != 0).collect();
        waiting = waiting
            .into_iter()
            .zip(ready)
            .filter_map(|(w, ready)| if ready { read_one_line(w, shared, stop_rx) } else { Some(w) })
            .collect();
        let deadline = Instant::now() + shared.options.overflow_read_timeout;
        while let Ok(stream) = incoming.try_recv() {
            if stream.set_nonblocking(true).is_err() {
                continue;
            }
            // `flinch ctl` has usually written its line by now: serve it without waiting.
            let w = Waiting { stream, line: Vec::new(), deadline };
            if let Some(w) = read_one_line(w, shared, stop_rx) {
                waiting.push_back(w);
            }
            if waiting.len() > MAX_OVERFLOW
                && let Some(oldest) = waiting.pop_front()
            {
                refuse(&oldest.stream, &Refusal::TooMany);
            }
        }
    }
}

/// Reads what the wake socket holds; false once the accept thread has closed it.
fn drain(mut woken: &UnixStream) -> bool {
    let mut buf = [0u8; 64];
    loop {
        match woken.read(&mut buf) {
            Ok(0) => return false,
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return true,
            Err(_) => return false,
        }
    }
}

/// Reads what has arrived on a waiting connection; once its first non-blank line is complete,
/// answers it and closes (`None`). `Some` while the line is still incomplete.
fn read_one_line(mut w: Waiting, shared: &Shared, stop_rx: &Receiver<()>) -> Option<Waiting> {
    let mut chunk = [0u8; READ_CHUNK];
    loop {
        let n = match (&w.stream).read(&mut chunk) {
            Ok(0) => return None,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Some(w),
            Err(_) => return None,
        };
        w.line.extend_from_slice(&chunk[..n]);
        while let Some(newline) = w.line.iter().position(|&b| b == b'\n') {
            if newline > MAX_LINE_BYTES {
                break;
            }
            let Some(command) = parse_line(&w.line[..newline]) else {
                w.line.drain(..=newline);
                continue;
            };
            // A small line on a fresh connection: the socket buffer takes it without blocking.
            let _ = send(&w.stream, &answer_overflow(command, shared, stop_rx));
            return None;
        }
        if w.line.len() > MAX_LINE_BYTES {
            let _ = send(&w.stream, &Reply::from_error(&CommandError::TooLong));
            return None;
        }
    }
}

/// Beyond the connection limit only what an operator needs in an emergency is served.
fn answer_overflow(command: Result<Command, CommandError>, shared: &Shared, stop_rx: &Receiver<()>) -> Reply {
    match command {
        Ok(command @ (Command::Estop {} | Command::Status {} | Command::Shutdown {})) => {
            match command.into_request(&shared.context) {
                Ok(request) => ask_loop(request, shared, stop_rx).0,
                Err(e) => Reply::from_error(&e),
            }
        }
        Ok(_) => Refusal::TooMany.reply(),
        Err(e) => Reply::from_error(&e),
    }
}
