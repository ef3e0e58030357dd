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

mod client;
mod dir;
mod overflow;
mod server;

use std::io;
use std::path::PathBuf;
use std::time::Duration;

use super::command::Reply;

pub use client::{CtlError, reply_error, reply_ok, request, socket_path};
pub use dir::{default_dir, runtime_dir};
pub use server::{SocketServer, spawn, spawn_with};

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
    /// The socket's directory (or a parent of it) could not be made or looked at.
    #[error("cannot create the control socket directory {path}")]
    CreateDir {
        /// The socket's directory.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The socket's directory path names something that is not a directory.
    #[error("{path} is not a directory")]
    NotADirectory {
        /// The path given for the directory.
        path: PathBuf,
    },
    /// The existing socket directory belongs to another user.
    #[error("the control socket directory {path} belongs to uid {owner}, not to this user (uid {uid})")]
    ForeignDir {
        /// The socket's directory.
        path: PathBuf,
        /// The directory's owner.
        owner: u32,
        /// This process's effective uid.
        uid: u32,
    },
    /// The existing socket directory lets group or others in (flinch does not change its mode).
    #[error(
        "{path} has mode {mode:04o} (group/others can {access}): the control socket needs a directory \
         only you can enter; choose another --socket-dir or chmod 700 it"
    )]
    OpenDir {
        /// The socket's directory.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
        /// What group or others can do there: `write`, `enter` or `list it`.
        access: &'static str,
    },
    /// The socket file's mode could not be set.
    #[error("cannot set the mode of {path} to {mode:o}")]
    Chmod {
        /// The file.
        path: PathBuf,
        /// The permission bits asked for.
        mode: u32,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// Another process answers on the socket.
    #[error("another flinch{} is running: it answers on {path}", pid_note(*pid))]
    AlreadyRunning {
        /// The socket.
        path: PathBuf,
        /// The listening process, when the kernel says (`SO_PEERCRED`).
        pid: Option<u32>,
    },
    /// Something other than a socket is at the socket's path.
    #[error("{path} exists and is not a socket; not replacing it")]
    NotASocket {
        /// The socket's path.
        path: PathBuf,
    },
    /// A socket file nobody listens on could not be removed.
    #[error("cannot remove the stale socket {path}")]
    RemoveStale {
        /// The stale socket.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The socket could not be bound.
    #[error("cannot listen on {path}")]
    Bind {
        /// The socket's path.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The socket's threads could not be started.
    #[error("cannot start the control socket's thread for {path}")]
    Thread {
        /// The socket's path.
        path: PathBuf,
        /// The OS's error.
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

#[cfg(test)]
mod tests;
