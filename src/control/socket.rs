//! The control socket: a Unix domain socket speaking JSON lines ([`super::command`]).
//!
//! The socket lives in a directory only its owner can enter, so the socket's own mode (0600) is
//! not the only guard: flinch makes the directory 0700, or checks an existing one and refuses it
//! if others can enter it. It never changes an existing directory's mode.
//!
//! One thread accepts, one thread serves each of up to [`MAX_CONNECTIONS`] connections. A line
//! is parsed and validated on the thread that read it; only a validated
//! [`Request`](super::command::Request) reaches the control loop, through a `try_send` that
//! never blocks either side.
//!
//! An e-stop must get through however many clients hold connections open: a connection that
//! sends no complete line for [`IDLE_TIMEOUT`] is closed, and beyond the limit one overflow
//! thread waits on every extra connection at once (each for at most [`OVERFLOW_READ_TIMEOUT`]),
//! reads its one line and serves `estop`, `status` and `shutdown` from it, refusing the rest.
//!
//! [`request`] and [`socket_path`] are the client side, used by `flinch ctl`.

use std::collections::{HashMap, VecDeque};
use std::ffi::OsString;
use std::fs;
use std::io::{self, Read, Write};
use std::net::Shutdown;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{DirBuilderExt, FileTypeExt, MetadataExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::command::{Command, CommandError, Envelope, MAX_LINE_BYTES, Reply, Request, RequestContext};

/// The socket's file name inside its directory.
pub const SOCKET_NAME: &str = "flinch.sock";
/// Connections served at once; further ones get one line each (see [`OVERFLOW_READ_TIMEOUT`]).
pub const MAX_CONNECTIONS: usize = 16;
/// How long a connection waits for the control loop's answer before replying NoAnswer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);
/// A connection that sends no complete line for this long is closed with an error line, so
/// clients that connect and forget cannot hold the [`MAX_CONNECTIONS`] slots.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a connection beyond [`MAX_CONNECTIONS`] has to send its one line. `flinch ctl`
/// writes at once; this only bounds what a silent client costs.
pub const OVERFLOW_READ_TIMEOUT: Duration = Duration::from_secs(2);
/// Connections beyond the limit waiting for their line at once; a newer one pushes out the
/// oldest, so a flood of silent clients cannot keep a new `estop` from being read.
const MAX_OVERFLOW: usize = 64;
/// A client that stops reading its replies is dropped after this long.
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// Bytes read from a connection at a time.
const READ_CHUNK: usize = 8 * 1024;
/// Stack of the socket's threads. serde_json stops at 128 levels of nesting; this is ample for
/// that in a debug build, and small because `mlockall(MCL_FUTURE)` locks every thread's stack.
const THREAD_STACK_BYTES: usize = 512 * 1024;
const DIR_MODE: u32 = 0o700;
const SOCKET_MODE: u32 = 0o600;

/// How the server treats slow and surplus clients; [`spawn`] uses the defaults. Tests shorten
/// the timeouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SocketOptions {
    /// See [`IDLE_TIMEOUT`].
    pub idle_timeout: Duration,
    /// See [`OVERFLOW_READ_TIMEOUT`].
    pub overflow_read_timeout: Duration,
}

impl Default for SocketOptions {
    fn default() -> Self {
        SocketOptions { idle_timeout: IDLE_TIMEOUT, overflow_read_timeout: OVERFLOW_READ_TIMEOUT }
    }
}

/// Why the control socket could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    #[error("cannot create the control socket directory {path}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{path} is not a directory")]
    NotADirectory { path: PathBuf },
    #[error("the control socket directory {path} belongs to uid {owner}, not to this user (uid {uid})")]
    ForeignDir { path: PathBuf, owner: u32, uid: u32 },
    #[error(
        "{path} has mode {mode:04o} (group/others can {access}): the control socket needs a directory \
         only you can enter; choose another --socket-dir or chmod 700 it"
    )]
    OpenDir { path: PathBuf, mode: u32, access: &'static str },
    #[error("cannot set the mode of {path} to {mode:o}")]
    Chmod {
        path: PathBuf,
        mode: u32,
        #[source]
        source: io::Error,
    },
    #[error("another flinch{} is running: it answers on {path}", pid_note(*pid))]
    AlreadyRunning { path: PathBuf, pid: Option<u32> },
    #[error("{path} exists and is not a socket; not replacing it")]
    NotASocket { path: PathBuf },
    #[error("cannot remove the stale socket {path}")]
    RemoveStale {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot listen on {path}")]
    Bind {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot start the control socket's thread for {path}")]
    Thread {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// " (pid 4242)", or nothing when the kernel did not say.
fn pid_note(pid: Option<u32>) -> String {
    pid.map(|pid| format!(" (pid {pid})")).unwrap_or_default()
}

/// Why the server closes a connection of its own accord (sent as the connection's last line).
#[derive(Debug, thiserror::Error)]
enum Refusal {
    #[error(
        "too many control connections ({MAX_CONNECTIONS} open): only estop, status and shutdown are \
         served until one closes; try again later"
    )]
    TooMany,
    #[error("no complete line for {} s: closing the connection", .0.as_secs_f64())]
    Idle(Duration),
    #[error("cannot serve this connection")]
    CannotServe,
}

impl Refusal {
    fn reply(&self) -> Reply {
        Reply { ok: false, error: Some(self.to_string()), status: None }
    }
}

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
struct Shared {
    context: Arc<RequestContext>,
    to_loop: Sender<Envelope>,
    options: SocketOptions,
    stopping: AtomicBool,
    /// Open connections (a clone of each stream, to shut it down on stop).
    connections: Mutex<HashMap<u64, UnixStream>>,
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
                super::rt::demote_current_thread();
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

/// `$XDG_RUNTIME_DIR/flinch` when that variable is set and the directory exists, else `run_dir`.
#[must_use]
pub fn default_dir(run_dir: &Path) -> PathBuf {
    runtime_dir().unwrap_or_else(|| run_dir.to_path_buf())
}

/// `$XDG_RUNTIME_DIR/flinch` when that variable is set and the directory exists: the socket's
/// directory unless `--socket-dir` says otherwise; without it, the run directory is.
#[must_use]
pub fn runtime_dir() -> Option<PathBuf> {
    runtime_dir_from(std::env::var_os("XDG_RUNTIME_DIR"))
}

fn runtime_dir_from(xdg_runtime_dir: Option<OsString>) -> Option<PathBuf> {
    let xdg = PathBuf::from(xdg_runtime_dir?);
    (xdg.is_absolute() && xdg.is_dir()).then(|| xdg.join("flinch"))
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
        if ours.is_some() && ours == self.identity {
            if let Err(e) = fs::remove_file(&self.path) {
                tracing::warn!("cannot remove {}: {e}", self.path.display());
            }
        }
    }
}

impl Drop for SocketServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Makes `dir` (0700; missing parents as usual) or checks that the existing one is this user's
/// and closed to everyone else. An existing directory's mode is its owner's choice: it is never
/// changed (pointed at /tmp, a chmod would lock every other user out of it).
fn prepare_dir(dir: &Path) -> Result<(), SocketError> {
    let create_err = |source| SocketError::CreateDir { path: dir.to_path_buf(), source };
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(create_err)?;
    }
    match fs::DirBuilder::new().mode(DIR_MODE).create(dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(create_err(e)),
    }
    let meta = fs::metadata(dir).map_err(create_err)?;
    if !meta.is_dir() {
        return Err(SocketError::NotADirectory { path: dir.to_path_buf() });
    }
    // SAFETY: geteuid cannot fail and touches no memory.
    let uid = unsafe { libc::geteuid() };
    if meta.uid() != uid {
        return Err(SocketError::ForeignDir { path: dir.to_path_buf(), owner: meta.uid(), uid });
    }
    let mode = meta.permissions().mode() & 0o7777;
    let access = if mode & 0o022 != 0 {
        "write"
    } else if mode & 0o011 != 0 {
        "enter"
    } else if mode & 0o044 != 0 {
        "list it"
    } else {
        return Ok(());
    };
    Err(SocketError::OpenDir { path: dir.to_path_buf(), mode, access })
}

fn set_mode(path: &Path, mode: u32) -> Result<(), SocketError> {
    fs::set_permissions(path, fs::Permissions::from_mode(mode)).map_err(|source| SocketError::Chmod {
        path: path.to_path_buf(),
        mode,
        source,
    })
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
fn refuse(mut stream: &UnixStream, refusal: &Refusal) {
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
            super::rt::demote_current_thread();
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
enum After {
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

fn send(mut stream: &UnixStream, reply: &Reply) -> io::Result<()> {
    stream.write_all(reply.to_line().as_bytes())
}

/// One complete line (without its newline) as a command; `None` for a blank line.
fn parse_line(line: &[u8]) -> Option<Result<Command, CommandError>> {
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
fn ask_loop(request: Request, shared: &Shared, stop_rx: &Receiver<()>) -> (Reply, After) {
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

/// The accept thread's side of the overflow thread, which serves connections beyond
/// [`MAX_CONNECTIONS`].
struct Overflow {
    to_thread: Sender<UnixStream>,
    /// One byte per connection handed over wakes the thread's poll(2); closing it stops the
    /// thread.
    wake: UnixStream,
    thread: JoinHandle<()>,
}

impl Overflow {
    fn spawn(shared: &Arc<Shared>, stop_rx: &Receiver<()>) -> io::Result<Overflow> {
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
                super::rt::demote_current_thread();
                overflow_loop(&incoming, &woken, &shared, &stop_rx);
            })?;
        Ok(Overflow { to_thread, wake, thread })
    }

    /// Passes a connection beyond the limit to the overflow thread. Never blocks.
    fn hand(&self, stream: UnixStream) {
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

    fn close(self) {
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

/// Why `flinch ctl` got no reply.
#[derive(Debug, thiserror::Error)]
pub enum CtlError {
    #[error("no control socket at {path} (is flinch running? pass --socket or set FLINCH_SOCKET)")]
    NotFound { path: PathBuf },
    #[error("nothing is listening on {path} (flinch is not running; the socket is stale)")]
    Refused { path: PathBuf },
    #[error("cannot connect to {path}")]
    Connect {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("no reply from {path} within {} ms", timeout.as_millis())]
    Timeout { path: PathBuf, timeout: Duration },
    #[error("{path} closed the connection without replying")]
    Closed { path: PathBuf },
    #[error("the reply from {path} is longer than {MAX_LINE_BYTES} bytes")]
    ReplyTooLong { path: PathBuf },
    #[error("the reply from {path} is not valid UTF-8")]
    ReplyNotUtf8 { path: PathBuf },
    #[error("talking to {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// Sends one command line to the socket and returns the reply line, with its newline (as
/// [`Reply::to_line`] wrote it).
///
/// Newlines in `line` are sent as spaces: outside strings they are JSON whitespace, and inside
/// strings they are not valid JSON anyway, so pretty-printed JSON works as one command.
/// `timeout` bounds the whole exchange after connecting.
pub fn request(socket: &Path, line: &str, timeout: Duration) -> Result<String, CtlError> {
    let path = || socket.to_path_buf();
    let mut stream = UnixStream::connect(socket).map_err(|source| match source.kind() {
        io::ErrorKind::NotFound => CtlError::NotFound { path: path() },
        io::ErrorKind::ConnectionRefused => CtlError::Refused { path: path() },
        _ => CtlError::Connect { path: path(), source },
    })?;
    let deadline = Instant::now() + timeout;
    let io_err = |source: io::Error| {
        if matches!(source.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) {
            CtlError::Timeout { path: path(), timeout }
        } else {
            CtlError::Io { path: path(), source }
        }
    };
    let remaining = || {
        deadline
            .checked_duration_since(Instant::now())
            .filter(|d| !d.is_zero())
            .ok_or(CtlError::Timeout { path: path(), timeout })
    };
    let mut out: String = line
        .trim_end_matches(['\r', '\n'])
        .chars()
        .map(|c| if c == '\n' || c == '\r' { ' ' } else { c })
        .collect();
    out.push('\n');
    stream.set_write_timeout(Some(remaining()?)).map_err(io_err)?;
    match stream.write_all(out.as_bytes()) {
        Ok(()) => {}
        // A server that refuses writes its reason and closes without reading: the reason is
        // still there to read, and is the answer.
        Err(e) if matches!(e.kind(), io::ErrorKind::BrokenPipe | io::ErrorKind::ConnectionReset) => {}
        Err(e) => return Err(io_err(e)),
    }
    let mut reply = Vec::new();
    let mut chunk = [0u8; 1024];
    loop {
        stream.set_read_timeout(Some(remaining()?)).map_err(io_err)?;
        let n = match stream.read(&mut chunk) {
            Ok(0) => return Err(CtlError::Closed { path: path() }),
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) if e.kind() == io::ErrorKind::ConnectionReset => {
                return Err(CtlError::Closed { path: path() });
            }
            Err(e) => return Err(io_err(e)),
        };
        let got = &chunk[..n];
        let end = got.iter().position(|&b| b == b'\n');
        reply.extend_from_slice(&got[..end.map_or(n, |i| i + 1)]);
        if reply.len() > MAX_LINE_BYTES + 1 {
            return Err(CtlError::ReplyTooLong { path: path() });
        }
        if end.is_some() {
            return String::from_utf8(reply).map_err(|_| CtlError::ReplyNotUtf8 { path: path() });
        }
    }
}

/// Whether a reply line says `"ok": true`.
#[must_use]
pub fn reply_ok(line: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(line)
        .ok()
        .and_then(|v| v.get("ok").and_then(serde_json::Value::as_bool))
        .unwrap_or(false)
}

/// The `"error"` of a reply line, if it has one.
#[must_use]
pub fn reply_error(line: &str) -> Option<String> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    v.get("error").and_then(serde_json::Value::as_str).map(str::to_owned)
}

/// The socket a client should use: `explicit`, else `$FLINCH_SOCKET`, else
/// `$XDG_RUNTIME_DIR/flinch/flinch.sock` if it exists.
#[must_use]
pub fn socket_path(explicit: Option<&Path>) -> Option<PathBuf> {
    socket_path_from(explicit, std::env::var_os("FLINCH_SOCKET"), std::env::var_os("XDG_RUNTIME_DIR"))
}

fn socket_path_from(
    explicit: Option<&Path>,
    flinch_socket: Option<OsString>,
    xdg_runtime_dir: Option<OsString>,
) -> Option<PathBuf> {
    if let Some(path) = explicit {
        return Some(path.to_path_buf());
    }
    if let Some(path) = flinch_socket.filter(|s| !s.is_empty()) {
        return Some(PathBuf::from(path));
    }
    let path = PathBuf::from(xdg_runtime_dir.filter(|s| !s.is_empty())?).join("flinch").join(SOCKET_NAME);
    path.exists().then_some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::sync::atomic::AtomicUsize;

    use crate::control::command::{Outcome, Request, Status};
    use crate::record::sample::Behaviors;

    const STATUS: Status = Status {
        tick: 42,
        t_s: 0.042,
        rate_hz: 1000.0,
        behaviors: Behaviors(Behaviors::WALK.0 | Behaviors::REFLEX.0),
        estop: false,
        shutting_down: false,
        overruns: 1,
        dropped_samples: 0,
        read_faults: 3,
        consecutive_read_faults: 0,
        hazards: 1,
        min_hazard_distance_m: Some(0.25),
    };
    /// Generous bound for anything that should happen "at once".
    const PATIENCE: Duration = Duration::from_secs(10);

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> TempDir {
            static NEXT: AtomicUsize = AtomicUsize::new(0);
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let path = std::env::temp_dir().join(format!("flinch-sock-{}-{n}-{name}", std::process::id()));
            let _ = fs::remove_dir_all(&path);
            TempDir(path)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn config() -> Arc<RequestContext> {
        Arc::new(RequestContext::new(
            crate::config::Config::default_puppet(None).unwrap(),
            std::path::PathBuf::from("."),
        ))
    }

    /// Answers as the control loop would (Status, Done, or Refused for an unknown hazard) and
    /// passes on every request it got.
    fn fake_loop(capacity: usize) -> (Sender<Envelope>, Receiver<Request>) {
        let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(capacity);
        let (seen_tx, seen_rx) = crossbeam_channel::unbounded();
        thread::spawn(move || {
            for envelope in from_socket {
                let outcome = match &envelope.request {
                    Request::Status => Outcome::Status(STATUS),
                    _ => Outcome::Done,
                };
                let _ = seen_tx.send(envelope.request.clone());
                let _ = envelope.reply.try_send(outcome);
            }
        });
        (to_loop, seen_rx)
    }

    fn serve_fake(dir: &Path) -> (SocketServer, Receiver<Request>) {
        serve_fake_with(dir, SocketOptions::default())
    }

    fn serve_fake_with(dir: &Path, options: SocketOptions) -> (SocketServer, Receiver<Request>) {
        let (to_loop, seen) = fake_loop(32);
        (spawn_with(dir, config(), to_loop, options).unwrap(), seen)
    }

    const TOO_MANY: &str = "too many control connections (16 open): only estop, status and shutdown are \
                            served until one closes; try again later";

    struct Client {
        stream: UnixStream,
        pending: Vec<u8>,
    }

    impl Client {
        fn connect(path: &Path) -> Client {
            let stream = UnixStream::connect(path).unwrap();
            stream.set_read_timeout(Some(PATIENCE)).unwrap();
            stream.set_write_timeout(Some(PATIENCE)).unwrap();
            Client { stream, pending: Vec::new() }
        }

        fn send(&mut self, bytes: &[u8]) {
            self.stream.write_all(bytes).unwrap();
        }

        /// The next reply line, without its newline; `None` at EOF.
        fn try_line(&mut self) -> Option<String> {
            loop {
                if let Some(i) = self.pending.iter().position(|&b| b == b'\n') {
                    let line: Vec<u8> = self.pending.drain(..=i).collect();
                    return Some(String::from_utf8(line[..i].to_vec()).unwrap());
                }
                let mut chunk = [0u8; 4096];
                match self.stream.read(&mut chunk) {
                    Ok(0) => return None,
                    Ok(n) => self.pending.extend_from_slice(&chunk[..n]),
                    Err(e) if e.kind() == io::ErrorKind::ConnectionReset => return None,
                    Err(e) => panic!("reading a reply: {e}"),
                }
            }
        }

        fn line(&mut self) -> String {
            self.try_line().expect("the server closed the connection")
        }

        fn ask(&mut self, line: &str) -> String {
            self.send(format!("{line}\n").as_bytes());
            self.line()
        }

        fn assert_status_works(&mut self) {
            let reply = self.ask(r#"{"cmd":"status"}"#);
            assert!(reply.starts_with(r#"{"ok":true,"status":{"tick":42,"#), "{reply}");
        }
    }

    fn error_line(e: &CommandError) -> String {
        Reply::from_error(e).to_line().trim_end().to_owned()
    }

    fn error_of(reply: &str) -> String {
        let v: serde_json::Value = serde_json::from_str(reply).unwrap();
        assert_eq!(v["ok"], false, "{reply}");
        v["error"].as_str().unwrap().to_owned()
    }

    fn mode(path: &Path) -> u32 {
        fs::metadata(path).unwrap().permissions().mode() & 0o7777
    }

    #[test]
    fn directory_is_0700_and_socket_0600() {
        let tmp = TempDir::new("modes");
        let dir = tmp.0.join("a").join("ctl");
        let (server, _seen) = serve_fake(&dir);
        assert_eq!(server.path(), dir.join(SOCKET_NAME));
        assert_eq!(mode(&dir), 0o700);
        assert_eq!(mode(server.path()), 0o600);
        assert!(fs::symlink_metadata(server.path()).unwrap().file_type().is_socket());
        server.stop();

        // Served again from the directory it made: the directory is the same, the socket new.
        let (server, _seen) = serve_fake(&dir);
        assert_eq!(mode(&dir), 0o700);
        assert_eq!(mode(server.path()), 0o600);
    }

    #[test]
    fn existing_directories_keep_their_mode_and_open_ones_are_refused() {
        let tmp = TempDir::new("existing");
        for (mode_bits, why) in [
            (0o1777, "group/others can write"),
            (0o770, "group/others can write"),
            (0o755, "group/others can enter"),
            (0o701, "group/others can enter"),
            (0o740, "group/others can list it"),
        ] {
            let dir = tmp.0.join(format!("d{mode_bits:o}"));
            fs::create_dir_all(&dir).unwrap();
            fs::set_permissions(&dir, fs::Permissions::from_mode(mode_bits)).unwrap();
            let (to_loop, _seen) = fake_loop(1);
            let e = spawn(&dir, config(), to_loop).map(|s| s.path().to_path_buf()).unwrap_err();
            assert_eq!(
                e.to_string(),
                format!(
                    "{} has mode {mode_bits:04o} ({why}): the control socket needs a directory only you \
                     can enter; choose another --socket-dir or chmod 700 it",
                    dir.display()
                )
            );
            assert_eq!(mode(&dir), mode_bits, "the refused directory's mode is unchanged");
            assert!(!dir.join(SOCKET_NAME).exists());
        }
        // A private existing directory is used as it is.
        let private = tmp.0.join("private");
        fs::create_dir_all(&private).unwrap();
        fs::set_permissions(&private, fs::Permissions::from_mode(0o700)).unwrap();
        let (server, _seen) = serve_fake(&private);
        Client::connect(server.path()).assert_status_works();
        assert_eq!(mode(&private), 0o700);
    }

    #[test]
    fn estop_status_and_shutdown_get_through_when_every_slot_is_held() {
        let tmp = TempDir::new("held");
        // Long enough that, were silent clients served one after another, the requests below
        // would time out behind them.
        let options = SocketOptions { overflow_read_timeout: 4 * PATIENCE, ..SocketOptions::default() };
        let (server, seen) = serve_fake_with(&tmp.0, options);
        let _held: Vec<Client> = (0..MAX_CONNECTIONS)
            .map(|_| {
                let mut c = Client::connect(server.path());
                c.assert_status_works();
                c
            })
            .collect();
        assert_eq!(seen.try_iter().count(), MAX_CONNECTIONS);
        // More silent clients beyond the limit than it keeps waiting: the oldest are pushed out.
        let _silent: Vec<Client> = (0..MAX_OVERFLOW + 8).map(|_| Client::connect(server.path())).collect();

        assert_eq!(request(server.path(), r#"{"cmd":"estop"}"#, PATIENCE).unwrap(), "{\"ok\":true}\n");
        assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Estop)));
        let status = request(server.path(), r#"{"cmd":"status"}"#, PATIENCE).unwrap();
        assert!(status.starts_with(r#"{"ok":true,"status":{"tick":42,"#), "{status}");
        assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Status)));
        assert_eq!(request(server.path(), r#"{"cmd":"shutdown"}"#, PATIENCE).unwrap(), "{\"ok\":true}\n");
        assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Shutdown)));

        // Anything else from beyond the limit is refused, and never reaches the loop.
        let mut extra = Client::connect(server.path());
        let e = error_of(&extra.ask(r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5}}"#));
        assert_eq!(e, TOO_MANY);
        assert_eq!(extra.try_line(), None, "closed after its one line");
        assert!(seen.try_recv().is_err());
    }

    #[test]
    fn client_reads_the_refusal_of_a_server_that_closes_without_reading() {
        let tmp = TempDir::new("refuser");
        fs::create_dir_all(&tmp.0).unwrap();
        let path = tmp.0.join(SOCKET_NAME);
        let listener = UnixListener::bind(&path).unwrap();
        let refusal = r#"{"ok":false,"error":"too many control connections (16 open)"}"#;
        let server = thread::spawn(move || {
            let (mut stream, _) = listener.accept().unwrap();
            stream.write_all(format!("{refusal}\n").as_bytes()).unwrap();
            // Closed unread: the client's write of more than a socket buffer then fails (EPIPE).
        });
        let padded = format!(r#"{{"cmd":"estop","pad":"{}"}}"#, "x".repeat(4 << 20));
        let reply = request(&path, &padded, PATIENCE).unwrap();
        assert_eq!(reply, format!("{refusal}\n"));
        server.join().unwrap();
    }

    #[test]
    fn every_command_kind_round_trips() {
        let tmp = TempDir::new("kinds");
        let (server, seen) = serve_fake(&tmp.0);
        let mut client = Client::connect(server.path());
        let ok = r#"{"ok":true}"#;
        let stove = r#"{"name":"stove","kind":"heat","danger":0.8,
            "shape":{"type":"sphere","center":[0.3,1.0,0.3],"radius_m":0.1}}"#
            .replace('\n', " ");
        let cases: [(String, &str); 10] = [
            (r#"{"cmd":"estop"}"#.into(), ok),
            (r#"{"cmd":"reset"}"#.into(), ok),
            (r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5}}"#.into(), ok),
            (format!(r#"{{"cmd":"add_hazard","hazard":{stove}}}"#), ok),
            (r#"{"cmd":"move_hazard","name":"stove","position":[0.2,1.1,0.4]}"#.into(), ok),
            (r#"{"cmd":"remove_hazard","name":"stove"}"#.into(), ok),
            (r#"{"cmd":"remove_hazard","name":"kettle"}"#.into(), r#"{"ok":false,"error":"no such hazard"}"#),
            (r#"{"cmd":"trigger","behavior":"scratch","side":"left"}"#.into(), ok),
            (r#"{"cmd":"trigger","behavior":"weight_shift"}"#.into(), ok),
            (r#"{"cmd":"shutdown"}"#.into(), ok),
        ];
        for (line, expected) in &cases {
            assert_eq!(client.ask(line), *expected, "{line}");
        }
        let status: serde_json::Value = serde_json::from_str(&client.ask(r#"{"cmd":"status"}"#)).unwrap();
        assert_eq!(status["ok"], true);
        assert_eq!(status["status"]["tick"], 42);
        assert_eq!(status["status"]["behaviors"], "walk+reflex");
        assert_eq!(status["status"]["min_hazard_distance_m"], 0.25);

        // Hazard commands are carried out on the socket's thread: the loop never sees them.
        let seen: Vec<Request> = seen.try_iter().collect();
        assert_eq!(seen.len(), cases.len() + 1 - 4, "{seen:?}");
        assert!(matches!(seen[0], Request::Estop));
        assert!(matches!(seen[1], Request::Reset));
        assert!(matches!(seen[2], Request::SetMotion(_)));
        assert!(matches!(
            seen[3],
            Request::Trigger {
                behavior: crate::control::command::IdleKind::Scratch,
                side: Some(crate::control::command::Side::Left)
            }
        ));
        assert!(matches!(
            seen[4],
            Request::Trigger { behavior: crate::control::command::IdleKind::WeightShift, side: None }
        ));
        assert!(matches!(seen[5], Request::Shutdown));
        assert!(matches!(seen[6], Request::Status));
    }

    #[test]
    fn bad_lines_get_errors_and_the_connection_keeps_working() {
        let tmp = TempDir::new("bad");
        let (server, seen) = serve_fake(&tmp.0);
        let mut client = Client::connect(server.path());

        let e = error_of(&client.ask("{"));
        assert!(e.starts_with("not valid JSON for a command: "), "{e}");
        client.assert_status_works();

        let e = error_of(&client.ask(r#"{"cmd":"dance"}"#));
        assert!(e.starts_with("not valid JSON for a command: "), "{e}");
        assert!(e.contains("dance"), "{e}");
        client.assert_status_works();

        let hazard = r#"{"cmd":"add_hazard","hazard":{"name":"stove","kind":"heat","danger":2.0,"shape":{"type":"sphere","center":[0.3,1.0,0.3],"radius_m":0.1}}}"#;
        let e = error_of(&client.ask(hazard));
        assert!(e.starts_with("hazard.danger:"), "{e}");
        let e = error_of(&client.ask(r#"{"cmd":"trigger","behavior":"dance"}"#));
        assert!(e.starts_with("behavior:"), "{e}");
        client.assert_status_works();

        client.send(b"{\"cmd\":\"st\xff\xfeatus\"}\n");
        assert_eq!(error_of(&client.line()), "not valid JSON for a command: not valid UTF-8 (at byte 10)");
        client.assert_status_works();

        // 70 KiB without a newline until the end: answered, discarded, never buffered whole.
        let mut long = vec![b'x'; 70 * 1024];
        long.push(b'\n');
        client.send(&long);
        assert_eq!(client.line(), error_line(&CommandError::TooLong));
        client.assert_status_works();

        // The limit itself: MAX_LINE_BYTES is accepted, one more byte is not.
        let command = r#"{"cmd":"status"}"#;
        let at_limit = format!("{command}{}", " ".repeat(MAX_LINE_BYTES - command.len()));
        assert_eq!(at_limit.len(), MAX_LINE_BYTES);
        assert!(client.ask(&at_limit).starts_with(r#"{"ok":true,"status""#));
        assert_eq!(client.ask(&format!("{at_limit} ")), error_line(&CommandError::TooLong));
        client.assert_status_works();

        // A line in many small writes, then two lines in one write.
        for b in br#"{"cmd": "estop"}"#.iter().chain(b"\n") {
            client.send(std::slice::from_ref(b));
        }
        assert_eq!(client.line(), r#"{"ok":true}"#);
        client.send(b"{\"cmd\":\"reset\"}\n{\"cmd\":\"status\"}\n");
        assert_eq!(client.line(), r#"{"ok":true}"#);
        assert!(client.line().starts_with(r#"{"ok":true,"status""#));

        // Blank lines get no reply.
        client.send(b"\n  \r\n\t\n");
        client.assert_status_works();

        // Deep nesting is a parse error, not a stack overflow of the connection's thread.
        for depth in [127, 5000] {
            let nested = format!(r#"{{"cmd":"status","x":{}{}}}"#, "[".repeat(depth), "]".repeat(depth));
            let e = error_of(&client.ask(&nested));
            assert!(e.starts_with("not valid JSON for a command: "), "{e}");
        }
        client.assert_status_works();

        // None of the bad lines reached the loop.
        let seen: Vec<Request> = seen.try_iter().collect();
        assert!(
            seen.iter().all(|r| matches!(r, Request::Status | Request::Estop | Request::Reset)),
            "{seen:?}"
        );
    }

    #[test]
    fn unanswered_request_gives_no_answer_after_the_timeout() {
        let tmp = TempDir::new("mute");
        let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
        // Keeps every envelope (and so its reply sender) but never answers.
        let mute = thread::spawn(move || from_socket.iter().collect::<Vec<_>>());
        let server = spawn(&tmp.0, config(), to_loop).unwrap();
        let mut client = Client::connect(server.path());
        let start = Instant::now();
        assert_eq!(client.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::NoAnswer));
        let waited = start.elapsed();
        assert!(waited >= ANSWER_TIMEOUT, "{waited:?}");
        assert!(waited < ANSWER_TIMEOUT + PATIENCE, "{waited:?}");
        server.stop();
        assert_eq!(mute.join().unwrap().len(), 1);
    }

    #[test]
    fn dropped_request_gives_no_answer_at_once() {
        let tmp = TempDir::new("drop");
        let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
        thread::spawn(move || from_socket.iter().for_each(drop));
        let server = spawn(&tmp.0, config(), to_loop).unwrap();
        let mut client = Client::connect(server.path());
        assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
        assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
    }

    #[test]
    fn full_loop_channel_gives_busy() {
        let tmp = TempDir::new("busy");
        let (to_loop, _from_socket) = crossbeam_channel::bounded::<Envelope>(1);
        let (reply, _) = crossbeam_channel::bounded(1);
        to_loop.try_send(Envelope { request: Request::Status, reply }).unwrap();
        let server = spawn(&tmp.0, config(), to_loop).unwrap();
        let mut client = Client::connect(server.path());
        for _ in 0..3 {
            assert_eq!(client.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::Busy));
        }
    }

    #[test]
    fn gone_loop_gives_no_answer_and_closes() {
        let tmp = TempDir::new("gone");
        let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(1);
        drop(from_socket);
        let server = spawn(&tmp.0, config(), to_loop).unwrap();
        let mut client = Client::connect(server.path());
        assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
        assert_eq!(client.try_line(), None);
    }

    #[test]
    fn stale_socket_is_replaced_and_a_live_one_refused() {
        let tmp = TempDir::new("stale");
        fs::create_dir_all(&tmp.0).unwrap();
        fs::set_permissions(&tmp.0, fs::Permissions::from_mode(0o700)).unwrap();
        let path = tmp.0.join(SOCKET_NAME);
        drop(UnixListener::bind(&path).unwrap());
        assert!(path.exists());
        let (server, _seen) = serve_fake(&tmp.0);
        Client::connect(server.path()).assert_status_works();

        let (to_loop, _seen2) = fake_loop(1);
        match spawn(&tmp.0, config(), to_loop) {
            Err(e @ SocketError::AlreadyRunning { .. }) => {
                assert_eq!(
                    e.to_string(),
                    format!(
                        "another flinch (pid {}) is running: it answers on {}",
                        std::process::id(),
                        path.display()
                    )
                );
            }
            other => panic!("{other:?}"),
        }
        // The refused attempt left the running one alone.
        Client::connect(server.path()).assert_status_works();
        server.stop();

        fs::write(&path, "not a socket").unwrap();
        let (to_loop, _seen3) = fake_loop(1);
        assert!(matches!(spawn(&tmp.0, config(), to_loop), Err(SocketError::NotASocket { .. })));
    }

    #[test]
    fn a_live_socket_names_the_pid_that_serves_it() {
        let tmp = TempDir::new("peer");
        fs::create_dir_all(&tmp.0).unwrap();
        fs::set_permissions(&tmp.0, fs::Permissions::from_mode(0o700)).unwrap();
        let path = tmp.0.join(SOCKET_NAME);
        // Served by this process: the message must name this process's pid.
        let _listener = UnixListener::bind(&path).unwrap();
        let (to_loop, _seen) = fake_loop(1);
        let e = spawn(&tmp.0, config(), to_loop).map(|s| s.path().to_path_buf()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "another flinch (pid {}) is running: it answers on {}",
                std::process::id(),
                path.display()
            )
        );
    }

    #[test]
    fn directory_of_another_user_is_refused() {
        // SAFETY: geteuid touches no memory.
        if unsafe { libc::geteuid() } != 0 {
            // Only root can make a directory that belongs to someone else.
            return;
        }
        let tmp = TempDir::new("foreign");
        fs::create_dir_all(&tmp.0).unwrap();
        std::os::unix::fs::chown(&tmp.0, Some(65534), Some(65534)).unwrap();
        let (to_loop, _seen) = fake_loop(1);
        match spawn(&tmp.0, config(), to_loop) {
            Err(SocketError::ForeignDir { owner: 65534, .. }) => {}
            other => panic!("{other:?}"),
        }
        assert!(!tmp.0.join(SOCKET_NAME).exists());
    }

    #[test]
    fn stop_removes_the_socket_and_closes_connections() {
        let tmp = TempDir::new("stop");
        let (server, _seen) = serve_fake(&tmp.0);
        let path = server.path().to_path_buf();
        let mut client = Client::connect(&path);
        client.assert_status_works();
        let mut idle = Client::connect(&path);
        server.stop();
        assert!(!path.exists());
        assert_eq!(client.try_line(), None);
        assert_eq!(idle.try_line(), None);
        assert!(UnixStream::connect(&path).is_err());

        // Dropping does the same, and the directory can be served again.
        let (server, _seen) = serve_fake(&tmp.0);
        Client::connect(&path).assert_status_works();
        drop(server);
        assert!(!path.exists());
    }

    #[test]
    fn many_concurrent_clients() {
        let tmp = TempDir::new("many");
        let (server, seen) = serve_fake(&tmp.0);
        let clients: Vec<_> = (0..MAX_CONNECTIONS)
            .map(|i| {
                let path = server.path().to_path_buf();
                thread::spawn(move || {
                    let mut client = Client::connect(&path);
                    for j in 0..25 {
                        if (i + j) % 2 == 0 {
                            client.assert_status_works();
                        } else {
                            let reply =
                                client.ask(&format!(r#"{{"cmd":"remove_hazard","name":"h{i}-{j}"}}"#));
                            assert_eq!(reply, r#"{"ok":false,"error":"no such hazard"}"#);
                        }
                    }
                })
            })
            .collect();
        for c in clients {
            c.join().unwrap();
        }
        // The status requests reached the loop; the hazard removals were answered here.
        let statuses: usize =
            (0..MAX_CONNECTIONS).map(|i| (0..25).filter(|j| (i + j) % 2 == 0).count()).sum();
        assert_eq!(seen.try_iter().count(), statuses);
    }

    #[test]
    fn connections_beyond_the_limit_get_one_line_and_a_silent_one_is_refused_in_time() {
        let tmp = TempDir::new("limit");
        let wait = Duration::from_millis(200);
        let options = SocketOptions { overflow_read_timeout: wait, ..SocketOptions::default() };
        let (server, seen) = serve_fake_with(&tmp.0, options);
        let mut open: Vec<Client> = (0..MAX_CONNECTIONS)
            .map(|_| {
                let mut c = Client::connect(server.path());
                c.assert_status_works();
                c
            })
            .collect();
        let start = Instant::now();
        let mut silent = Client::connect(server.path());
        assert_eq!(error_of(&silent.line()), TOO_MANY);
        assert!(start.elapsed() >= wait, "refused after {:?}, before its time", start.elapsed());
        assert_eq!(silent.try_line(), None);
        // One line each, then closed; status is served, other commands are not.
        let mut extra = Client::connect(server.path());
        extra.assert_status_works();
        assert_eq!(extra.try_line(), None);
        let mut extra = Client::connect(server.path());
        assert_eq!(error_of(&extra.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#)), TOO_MANY);
        assert_eq!(extra.try_line(), None);
        // A bad line gets its own error, a blank one is skipped.
        let mut extra = Client::connect(server.path());
        extra.send(b"\n\r\n");
        assert!(error_of(&extra.ask("{")).starts_with("not valid JSON for a command: "));
        for c in &mut open {
            c.assert_status_works();
        }
        assert_eq!(seen.try_iter().count(), 2 * MAX_CONNECTIONS + 1);

        // A closed connection frees its slot (once its thread has seen the close).
        drop(open.pop());
        let start = Instant::now();
        loop {
            let mut c = Client::connect(server.path());
            let reply = c.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#);
            if reply == r#"{"ok":false,"error":"no such hazard"}"# {
                break;
            }
            assert_eq!(error_of(&reply), TOO_MANY);
            assert!(start.elapsed() < PATIENCE, "the slot was never freed");
            thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn idle_connections_are_closed_and_free_their_slots() {
        let tmp = TempDir::new("idle");
        let idle = Duration::from_millis(300);
        let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
        // Answers nothing: the e-stop below waits the whole ANSWER_TIMEOUT.
        thread::spawn(move || {
            let kept: Vec<Envelope> = from_socket.iter().collect();
            drop(kept);
        });
        let options = SocketOptions { idle_timeout: idle, ..SocketOptions::default() };
        let server = spawn_with(&tmp.0, config(), to_loop, options).unwrap();
        let idle_line = "no complete line for 0.3 s: closing the connection";

        let start = Instant::now();
        let mut silent: Vec<Client> =
            (0..MAX_CONNECTIONS - 2).map(|_| Client::connect(server.path())).collect();
        // Half a line is not a line.
        let mut partial = Client::connect(server.path());
        partial.send(br#"{"cmd":"#);
        // Time spent waiting for the loop's answer does not count as idle.
        let mut waiting = Client::connect(server.path());
        let asked = Instant::now();
        assert_eq!(waiting.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::NoAnswer));
        for c in silent.iter_mut().chain([&mut partial]) {
            assert_eq!(error_of(&c.line()), idle_line);
            assert_eq!(c.try_line(), None);
        }
        assert!(start.elapsed() >= idle, "closed after {:?}", start.elapsed());
        assert_eq!(error_of(&waiting.line()), idle_line);
        assert_eq!(waiting.try_line(), None);
        let waited = asked.elapsed();
        assert!(waited >= ANSWER_TIMEOUT + idle, "closed {waited:?} after asking");

        // Every slot is free again: a hazard command is served (the socket's own thread answers
        // it), not refused as beyond the limit.
        let mut c = Client::connect(server.path());
        assert_eq!(
            c.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#),
            r#"{"ok":false,"error":"no such hazard"}"#
        );
    }

    #[test]
    fn client_request_gets_the_reply_line() {
        let tmp = TempDir::new("client");
        let (server, seen) = serve_fake(&tmp.0);
        let reply = request(server.path(), r#"{"cmd":"estop"}"#, PATIENCE).unwrap();
        assert_eq!(reply, "{\"ok\":true}\n");
        assert!(reply_ok(&reply));
        // Pretty-printed JSON is one command.
        let pretty = "{\n  \"cmd\": \"remove_hazard\",\n  \"name\": \"kettle\"\n}\n";
        let reply = request(server.path(), pretty, PATIENCE).unwrap();
        assert_eq!(reply, "{\"ok\":false,\"error\":\"no such hazard\"}\n");
        assert!(!reply_ok(&reply));
        assert!(!reply_ok("not json"));
        assert_eq!(seen.try_iter().count(), 1, "the hazard removal is answered on the socket's thread");
        let path = server.path().to_path_buf();
        server.stop();

        assert!(matches!(request(&path, r#"{"cmd":"status"}"#, PATIENCE), Err(CtlError::NotFound { .. })));
        drop(UnixListener::bind(&path).unwrap());
        assert!(matches!(request(&path, r#"{"cmd":"status"}"#, PATIENCE), Err(CtlError::Refused { .. })));
    }

    #[test]
    fn client_times_out_on_a_silent_server() {
        let tmp = TempDir::new("silent");
        fs::create_dir_all(&tmp.0).unwrap();
        let path = tmp.0.join(SOCKET_NAME);
        // Accepts (by backlog) but never replies.
        let _listener = UnixListener::bind(&path).unwrap();
        match request(&path, r#"{"cmd":"status"}"#, Duration::from_millis(50)) {
            Err(e @ CtlError::Timeout { .. }) => {
                assert_eq!(e.to_string(), format!("no reply from {} within 50 ms", path.display()));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn default_dir_and_socket_path_fallbacks() {
        let tmp = TempDir::new("paths");
        fs::create_dir_all(&tmp.0).unwrap();
        let xdg = || Some(tmp.0.clone().into_os_string());
        assert_eq!(runtime_dir_from(xdg()), Some(tmp.0.join("flinch")));
        assert_eq!(runtime_dir_from(None), None);
        assert_eq!(runtime_dir_from(Some("".into())), None);
        assert_eq!(runtime_dir_from(Some("relative".into())), None);
        let missing = tmp.0.join("missing").into_os_string();
        assert_eq!(runtime_dir_from(Some(missing)), None);

        let explicit = Path::new("/x/explicit.sock");
        assert_eq!(
            socket_path_from(Some(explicit), Some("/y/env.sock".into()), xdg()),
            Some(explicit.to_path_buf())
        );
        assert_eq!(
            socket_path_from(None, Some("/y/env.sock".into()), xdg()),
            Some(PathBuf::from("/y/env.sock"))
        );
        // The runtime directory's socket only when it exists.
        assert_eq!(socket_path_from(None, Some("".into()), xdg()), None);
        assert_eq!(socket_path_from(None, None, None), None);
        let (server, _seen) = serve_fake(&tmp.0.join("flinch"));
        assert_eq!(socket_path_from(None, None, xdg()), Some(server.path().to_path_buf()));
    }
}
