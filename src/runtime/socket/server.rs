//! The server: accepting, one thread per connection, lines in, replies out.

use std::collections::HashMap;
use std::fs;
use std::io::{self, Read, Write};
use std::net::Shutdown;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::runtime::command::{
    Command, CommandError, Envelope, MAX_LINE_BYTES, Reply, Request, RequestContext,
};

use super::dir::{prepare_dir, set_mode};
use super::overflow::Overflow;
use super::*;

/// The running control socket. [`SocketServer::stop`] (or dropping it) stops accepting, closes
/// every connection and removes the socket file.
#[derive(Debug)]
pub struct SocketServer {
    path: PathBuf,
    /// (device, inode) of the socket file we bound, so we only ever remove our own.
    identity: Option<(u64, u64)>,
    listener: Arc<UnixListener>,
    shared: Arc<Shared>,
    /// Dropped on stop: wakes connections waiting for the loop.
    stop_tx: Option<Sender<()>>,
    accept: Option<JoinHandle<()>>,
}

#[derive(Debug)]
pub(super) struct Shared {
    pub(super) context: Arc<RequestContext>,
    pub(super) to_loop: Sender<Envelope>,
    pub(super) options: SocketOptions,
    pub(super) stopping: AtomicBool,
    /// Open connections (a clone of each stream, to shut it down on stop).
    pub(super) connections: Mutex<HashMap<u64, UnixStream>>,
}

impl Shared {
    fn connections(&self) -> MutexGuard<'_, HashMap<u64, UnixStream>> {
        // A map of streams cannot be left inconsistent by a panic; keep using it.
        self.connections.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Creates `dir` (0700) or checks the existing one, binds `dir/flinch.sock` (0600) and serves it
/// on background threads; commands are validated against `context` (the puppet, and where
/// hazard meshes are found).
pub fn spawn(
    dir: &Path,
    context: Arc<RequestContext>,
    to_loop: Sender<Envelope>,
) -> Result<SocketServer, SocketError> {
    spawn_with(dir, context, to_loop, SocketOptions::default())
}

/// [`spawn`] with other timeouts.
pub fn spawn_with(
    dir: &Path,
    context: Arc<RequestContext>,
    to_loop: Sender<Envelope>,
    options: SocketOptions,
) -> Result<SocketServer, SocketError> {
    prepare_dir(dir)?;
    let path = dir.join(SOCKET_NAME);
    let listener = bind(&path)?;
    // The directory already keeps others out; this closes the gap for a directory shared
    // with other processes of the same user that might have loosened it.
    set_mode(&path, SOCKET_MODE)?;
    let identity = fs::symlink_metadata(&path).ok().map(|m| (m.dev(), m.ino()));
    let listener = Arc::new(listener);
    let shared = Arc::new(Shared {
        context,
        to_loop,
        options,
        stopping: AtomicBool::new(false),
        connections: Mutex::new(HashMap::new()),
    });
    let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(0);
    let threads = Overflow::spawn(&shared, &stop_rx).and_then(|overflow| {
        let listener = Arc::clone(&listener);
        let shared = Arc::clone(&shared);
        thread::Builder::new().name("flinch-ctl-accept".into()).stack_size(THREAD_STACK_BYTES).spawn(
            move || {
                crate::runtime::rt::demote_current_thread();
                accept_loop(&listener, &shared, &stop_rx, overflow);
            },
        )
    });
    let accept = match threads {
        Ok(handle) => handle,
        Err(source) => {
            let _ = fs::remove_file(&path);
            return Err(SocketError::Thread { path, source });
        }
    };
    Ok(SocketServer { path, identity, listener, shared, stop_tx: Some(stop_tx), accept: Some(accept) })
}

impl SocketServer {
    /// The socket file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Stops accepting, closes every connection and removes the socket file.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        let Some(accept) = self.accept.take() else {
            return;
        };
        self.shared.stopping.store(true, Ordering::SeqCst);
        self.stop_tx = None;
        // On Linux, shutting down a listening socket makes a blocked accept() fail (EINVAL).
        // SAFETY: the descriptor stays open while `self.listener` lives; shutdown(2) only
        // changes the socket's state.
        let rc = unsafe { libc::shutdown(self.listener.as_raw_fd(), libc::SHUT_RDWR) };
        if rc != 0 {
            // Wake accept() the portable way instead.
            let _ = UnixStream::connect(&self.path);
        }
        if accept.join().is_err() {
            tracing::warn!("the control socket's accept thread panicked");
        }
        let ours = fs::symlink_metadata(&self.path).ok().map(|m| (m.dev(), m.ino()));
        if ours.is_some()
            && ours == self.identity
            && let Err(e) = fs::remove_file(&self.path)
        {
            tracing::warn!("cannot remove {}: {e}", self.path.display());
        }
    }
}

impl Drop for SocketServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Binds `path`, replacing a socket file that nobody listens on.
fn bind(path: &Path) -> Result<UnixListener, SocketError> {
    let bind_err = |source| SocketError::Bind { path: path.to_path_buf(), source };
    match UnixListener::bind(path) {
        Ok(listener) => return Ok(listener),
        Err(e) if e.kind() == io::ErrorKind::AddrInUse => {}
        Err(e) => return Err(bind_err(e)),
    }
    let meta = fs::symlink_metadata(path).map_err(bind_err)?;
    if !meta.file_type().is_socket() {
        return Err(SocketError::NotASocket { path: path.to_path_buf() });
    }
    match UnixStream::connect(path) {
        Ok(stream) => Err(SocketError::AlreadyRunning { path: path.to_path_buf(), pid: peer_pid(&stream) }),
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
            fs::remove_file(path)
                .map_err(|source| SocketError::RemoveStale { path: path.to_path_buf(), source })?;
            UnixListener::bind(path).map_err(bind_err)
        }
        Err(e) => Err(bind_err(e)),
    }
}

/// The pid of the process that listens at the other end of `stream` (`SO_PEERCRED`).
fn peer_pid(stream: &UnixStream) -> Option<u32> {
    let mut cred = libc::ucred { pid: 0, uid: 0, gid: 0 };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` and `len` are valid for writes of the sizes given, and the descriptor stays
    // open (owned by `stream`) for the call.
    let rc = unsafe {
        libc::getsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&raw mut cred).cast(),
            &raw mut len,
        )
    };
    if rc != 0 {
        return None;
    }
    u32::try_from(cred.pid).ok().filter(|&pid| pid != 0)
}

fn accept_loop(listener: &UnixListener, shared: &Arc<Shared>, stop_rx: &Receiver<()>, overflow: Overflow) {
    let mut workers: Vec<JoinHandle<()>> = Vec::new();
    let mut next_id: u64 = 0;
    loop {
        let accepted = listener.accept();
        if shared.stopping.load(Ordering::SeqCst) {
            break;
        }
        match accepted {
            Ok((stream, _)) => {
                workers.retain(|w| !w.is_finished());
                if let Some(worker) = admit(stream, next_id, shared, stop_rx, &overflow) {
                    workers.push(worker);
                }
                next_id += 1;
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                // EMFILE and the like: back off rather than spin.
                tracing::warn!("control socket: accept failed: {e}");
                thread::sleep(Duration::from_millis(50));
            }
        }
    }
    for stream in shared.connections().values() {
        let _ = stream.shutdown(Shutdown::Both);
    }
    for worker in workers {
        let _ = worker.join();
    }
    overflow.close();
}

/// Sends `refusal` as the connection's last line.
pub(super) fn refuse(mut stream: &UnixStream, refusal: &Refusal) {
    let _ = stream.write_all(refusal.reply().to_line().as_bytes());
}

/// Starts serving a connection, or hands it to the overflow thread when [`MAX_CONNECTIONS`]
/// are open.
fn admit(
    stream: UnixStream,
    id: u64,
    shared: &Arc<Shared>,
    stop_rx: &Receiver<()>,
    overflow: &Overflow,
) -> Option<JoinHandle<()>> {
    if stream.set_write_timeout(Some(WRITE_TIMEOUT)).is_err() {
        return None;
    }
    {
        let mut connections = shared.connections();
        if connections.len() >= MAX_CONNECTIONS {
            drop(connections);
            overflow.hand(stream);
            return None;
        }
        let Ok(clone) = stream.try_clone() else {
            drop(connections);
            refuse(&stream, &Refusal::CannotServe);
            return None;
        };
        // Registered before the thread starts, so its removal always comes after.
        connections.insert(id, clone);
    }
    let worker = {
        let shared = Arc::clone(shared);
        let stop_rx = stop_rx.clone();
        thread::Builder::new().name("flinch-ctl".into()).stack_size(THREAD_STACK_BYTES).spawn(move || {
            // Inherited from the accept thread, which has already left any real-time
            // priority; cheap, and keeps this true however the thread came to be.
            crate::runtime::rt::demote_current_thread();
            let _registered = Registered { shared: &shared, id };
            serve(&stream, &shared, &stop_rx);
        })
    };
    match worker {
        Ok(worker) => Some(worker),
        Err(e) => {
            tracing::warn!("control socket: cannot start a connection thread: {e}");
            if let Some(stream) = shared.connections().remove(&id) {
                refuse(&stream, &Refusal::CannotServe);
            }
            None
        }
    }
}

/// Removes a connection from the registry when its thread ends, however it ends.
struct Registered<'a> {
    shared: &'a Shared,
    id: u64,
}

impl Drop for Registered<'_> {
    fn drop(&mut self) {
        self.shared.connections().remove(&self.id);
    }
}

/// What to do with a connection after replying.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum After {
    Continue,
    Close,
}

/// Reads lines (at most [`MAX_LINE_BYTES`] buffered) and answers each, until EOF, an error, or
/// no complete line for the idle timeout.
fn serve(mut stream: &UnixStream, shared: &Shared, stop_rx: &Receiver<()>) {
    let idle = shared.options.idle_timeout;
    let mut chunk = [0u8; READ_CHUNK];
    let mut line: Vec<u8> = Vec::with_capacity(MAX_LINE_BYTES);
    // Inside an oversized line, already answered: drop bytes up to the next newline.
    let mut discarding = false;
    // Restarted after each complete line is answered: waiting for the loop is not idling.
    let mut quiet_since = Instant::now();
    loop {
        let left = idle.saturating_sub(quiet_since.elapsed());
        if left.is_zero() {
            refuse(stream, &Refusal::Idle(idle));
            return;
        }
        if stream.set_read_timeout(Some(left)).is_err() {
            return;
        }
        let n = match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            // The read timeout: checked (and the line sent) at the top of the loop.
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => continue,
            Err(_) => return,
        };
        let mut rest = &chunk[..n];
        while !rest.is_empty() {
            let Some(newline) = rest.iter().position(|&b| b == b'\n') else {
                if !discarding {
                    if line.len() + rest.len() > MAX_LINE_BYTES {
                        line.clear();
                        discarding = true;
                        if send(stream, &Reply::from_error(&CommandError::TooLong)).is_err() {
                            return;
                        }
                    } else {
                        line.extend_from_slice(rest);
                    }
                }
                break;
            };
            let head = &rest[..newline];
            rest = &rest[newline + 1..];
            if discarding {
                discarding = false;
                quiet_since = Instant::now();
                continue;
            }
            let answer = if line.len() + head.len() > MAX_LINE_BYTES {
                Some((Reply::from_error(&CommandError::TooLong), After::Continue))
            } else {
                line.extend_from_slice(head);
                answer(&line, shared, stop_rx)
            };
            line.clear();
            if let Some((r, after)) = answer
                && (send(stream, &r).is_err() || after == After::Close)
            {
                return;
            }
            quiet_since = Instant::now();
        }
    }
}

pub(super) fn send(mut stream: &UnixStream, reply: &Reply) -> io::Result<()> {
    stream.write_all(reply.to_line().as_bytes())
}

/// One complete line (without its newline) as a command; `None` for a blank line.
pub(super) fn parse_line(line: &[u8]) -> Option<Result<Command, CommandError>> {
    if line.trim_ascii().is_empty() {
        return None;
    }
    Some(match std::str::from_utf8(line) {
        Ok(text) => Command::parse(text),
        Err(e) => Err(CommandError::Parse(format!("not valid UTF-8 (at byte {})", e.valid_up_to()))),
    })
}

/// The reply to one complete line (without its newline); `None` for a blank line.
fn answer(line: &[u8], shared: &Shared, stop_rx: &Receiver<()>) -> Option<(Reply, After)> {
    let request = parse_line(line)?.and_then(|c| c.into_request(&shared.context));
    Some(match request {
        // Carried out here already (hazard changes): the loop is not asked.
        Ok(Request::Answered(outcome)) => (Reply::from_outcome(outcome), After::Continue),
        Ok(request) => ask_loop(request, shared, stop_rx),
        Err(e) => (Reply::from_error(&e), After::Continue),
    })
}

/// Passes a validated request to the control loop and waits (at most [`ANSWER_TIMEOUT`]) for
/// its answer.
pub(super) fn ask_loop(request: Request, shared: &Shared, stop_rx: &Receiver<()>) -> (Reply, After) {
    let refused = |e: CommandError, after| (Reply::from_error(&e), after);
    let (reply_tx, reply_rx) = crossbeam_channel::bounded(1);
    match shared.to_loop.try_send(Envelope { request, reply: reply_tx }) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => return refused(CommandError::Busy, After::Continue),
        Err(TrySendError::Disconnected(_)) => return refused(CommandError::NoAnswer, After::Close),
    }
    crossbeam_channel::select! {
        recv(reply_rx) -> outcome => match outcome {
            Ok(outcome) => (Reply::from_outcome(outcome), After::Continue),
            // The loop dropped the request without answering.
            Err(_) => refused(CommandError::NoAnswer, After::Continue),
        },
        recv(stop_rx) -> _ => refused(CommandError::NoAnswer, After::Close),
        default(ANSWER_TIMEOUT) => refused(CommandError::NoAnswer, After::Continue),
    }
}
