//! The client side, used by `flinch ctl`: one command, one reply line.

use std::ffi::OsString;
use std::io::{self, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::runtime::command::MAX_LINE_BYTES;

use super::*;

/// Why `flinch ctl` got no reply.
#[derive(Debug, thiserror::Error)]
pub enum CtlError {
    /// Nothing is at the socket's path.
    #[error("no control socket at {path} (is flinch running? pass --socket or set FLINCH_SOCKET)")]
    NotFound {
        /// The socket's path.
        path: PathBuf,
    },
    /// The socket file is there but nobody listens on it.
    #[error("nothing is listening on {path} (flinch is not running; the socket is stale)")]
    Refused {
        /// The socket's path.
        path: PathBuf,
    },
    /// Connecting failed otherwise.
    #[error("cannot connect to {path}")]
    Connect {
        /// The socket's path.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The exchange took longer than its timeout.
    #[error("no reply from {path} within {} ms", timeout.as_millis())]
    Timeout {
        /// The socket's path.
        path: PathBuf,
        /// The timeout the exchange had.
        timeout: Duration,
    },
    /// The server closed the connection before a whole reply line.
    #[error("{path} closed the connection without replying")]
    Closed {
        /// The socket's path.
        path: PathBuf,
    },
    /// The reply line is longer than [`MAX_LINE_BYTES`].
    #[error("the reply from {path} is longer than {MAX_LINE_BYTES} bytes")]
    ReplyTooLong {
        /// The socket's path.
        path: PathBuf,
    },
    /// The reply line is not UTF-8.
    #[error("the reply from {path} is not valid UTF-8")]
    ReplyNotUtf8 {
        /// The socket's path.
        path: PathBuf,
    },
    /// Reading or writing the connection failed.
    #[error("talking to {path}")]
    Io {
        /// The socket's path.
        path: PathBuf,
        /// The OS's error.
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

pub(super) fn socket_path_from(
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
