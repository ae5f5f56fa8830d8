//! The live view: the recorder's Foxglove (JSON) channels served over the Foxglove WebSocket
//! protocol by the Foxglove SDK's own server (crate `foxglove` 0.30), so that the Foxglove app
//! shows the running stack (`recorder run --foxglove 127.0.0.1:8765`, `hil run --foxglove`).
//! The SDK negotiates the protocol as the subprotocol `foxglove.sdk.v1` (every SDK release from
//! 0.8 to 0.30 does; `foxglove.websocket.v1` is the same protocol's older name, which the SDK's
//! server does not accept): the Foxglove app offers it.
//! The writer thread hands it every message it writes to the file; the server queues per
//! client and drops a slow client's oldest messages, so the view never slows the recording.
//! The raw channels (`#[repr(C)]` bytes, 12-byte CAN records) are not served: the app cannot
//! decode them, and their decoded forms are.

use crate::sink::{ChannelDescription, ChannelId};
use std::sync::Arc;

/// The server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address is not `HOST:PORT`.
    #[error("--foxglove {0:?}: give HOST:PORT, e.g. 127.0.0.1:8765 (port 0: any free port)")]
    Address(String),
    /// A channel or the server failed.
    #[error("the Foxglove WebSocket server: {0}")]
    Server(String),
}

/// The running server and its channels.
pub struct LiveView {
    // indexed by the sink's ChannelId; None for a channel not served
    channels: Vec<Option<Arc<foxglove::RawChannel>>>,
    server: foxglove::WebSocketServerHandle,
    // the channels are closed when their context goes
    _context: Arc<foxglove::Context>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("port", &self.server.port())
            .field(
                "served",
                &self.channels.iter().filter(|c| c.is_some()).count(),
            )
            .finish()
    }
}

/// `HOST:PORT` split.
pub fn parse_address(addr: &str) -> Result<(String, u16), LiveError> {
    let (host, port) = addr
        .rsplit_once(':')
        .ok_or_else(|| LiveError::Address(addr.into()))?;
    let port = port
        .parse::<u16>()
        .map_err(|_| LiveError::Address(addr.into()))?;
    if host.is_empty() {
        return Err(LiveError::Address(addr.into()));
    }
    Ok((host.to_string(), port))
}

impl LiveView {
    /// Serves the JSON channels of `channels` (the sink's, in its order) on `addr`.
    pub fn start(addr: &str, channels: &[ChannelDescription]) -> Result<Self, LiveError> {
        let (host, port) = parse_address(addr)?;
        let ctx = foxglove::Context::new();
        let mut served = Vec::with_capacity(channels.len());
        for c in channels {
            if c.message_encoding != "json" {
                served.push(None);
                continue;
            }
            let ch = ctx
                .channel_builder(c.topic.clone())
                .message_encoding("json")
                .schema(foxglove::Schema::new(
                    c.schema_name.clone(),
                    c.schema_encoding.clone(),
                    c.schema.clone(),
                ))
                .build_raw()
                .map_err(|e| LiveError::Server(format!("channel {}: {e}", c.topic)))?;
            served.push(Some(ch));
        }
        let server = ctx
            .websocket_server()
            .name("excavator stack (recorder)")
            .bind(host, port)
            .start_blocking()
            .map_err(|e| LiveError::Server(e.to_string()))?;
        Ok(Self {
            channels: served,
            server,
            _context: ctx,
        })
    }

    /// The port it listens on (the one chosen when 0 was given).
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Sends one message to the clients subscribed to its channel (nothing if none).
    pub fn log(&self, channel: ChannelId, log_time_ns: u64, data: &[u8]) {
        if let Some(Some(ch)) = self.channels.get(channel.index()) {
            ch.log_with_meta(
                data,
                foxglove::PartialMetadata {
                    log_time: Some(log_time_ns),
                },
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_checked() {
        assert_eq!(
            parse_address("127.0.0.1:8765").expect("ok"),
            ("127.0.0.1".into(), 8765)
        );
        for bad in ["8765", ":8765", "localhost:x", "h:70000"] {
            assert!(parse_address(bad).is_err(), "{bad}");
        }
    }
}
