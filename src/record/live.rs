//! Live viewing (`flinch run --foxglove [ADDR]`): the MCAP's channels served over the Foxglove
//! WebSocket protocol while the puppet runs, by the `foxglove` crate's server.
//!
//! The recorder thread hands each message it writes to `trajectory.mcap` to the server's channel
//! of the same topic, schema and encoding, with the same log time. The server queues a bounded
//! backlog per client and drops what a slow client cannot take, so a slow, stalled or absent
//! viewer costs the recorder a copy into a queue and the control loop nothing: it never sees the
//! server.

use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};

/// Where `--foxglove` serves by default: Foxglove's own default, on loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages queued per client before the server drops the oldest (about a second at 1 kHz on
/// every topic).
const BACKLOG: usize = 16_384;

/// Why the live server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The server could not listen at the address.
    #[error("cannot serve Foxglove's WebSocket protocol on {addr}: {message}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// The server's error.
        message: String,
    },
}

/// A running Foxglove WebSocket server.
pub struct LiveServer {
    context: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    port: u16,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer").field("port", &self.port).finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Starts serving at `addr` (port 0: any free port, see [`LiveServer::port`]).
    pub fn start(addr: SocketAddr) -> Result<LiveServer, LiveError> {
        let context = Context::new();
        let handle = context
            .websocket_server()
            .name("flinch")
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .map_err(|e| LiveError::Listen { addr, message: e.to_string() })?;
        let port = handle.port();
        Ok(LiveServer { context, handle: Some(handle), port })
    }

    /// The port it listens on.
    #[must_use]
    pub fn port(&self) -> u16 {
        self.port
    }

    /// A channel for a topic the MCAP also has (same schema and message encoding).
    pub(crate) fn channel(
        &self,
        topic: &str,
        schema: Schema,
        message_encoding: &str,
    ) -> Option<Arc<RawChannel>> {
        match self
            .context
            .channel_builder(topic)
            .message_encoding(message_encoding)
            .schema(schema)
            .build_raw()
        {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::warn!("foxglove: no live channel {topic}: {e}");
                None
            }
        }
    }
}

/// Sends one message to a live channel, logged at `ns` (the same time as in the MCAP).
pub(crate) fn log(channel: &RawChannel, data: &[u8], ns: u64) {
    channel.log_with_meta(data, PartialMetadata::with_log_time(ns));
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            // Waiting for clients to close would block the caller: let the runtime finish it.
            drop(handle.stop());
        }
    }
}
