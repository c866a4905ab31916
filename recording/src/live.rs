//! The live view: a Foxglove WebSocket server of flock's own, registered on the recording's
//! [`foxglove::Context`] as one more sink beside the MCAP writer, so the one log call of a
//! recording feeds the file and the clients alike.
//!
//! Why not the SDK's `WebSocketServer`: it drops what a slow client cannot take without
//! counting it, and ignores what a client sends that it does not understand without a
//! trace; a run's summary must say both exactly. So this server ([`server`], [`hub`],
//! [`client`], [`protocol`]) speaks the part of Foxglove's WebSocket protocol a viewer
//! needs (serverInfo, advertise with each channel's schema, subscribe, unsubscribe,
//! message data, status) on std threads and the sync `tungstenite` crate (no TLS, no tokio).
//!
//! It only observes: the log call never waits on a client. Each client has a queue of at
//! most `backlog` messages (and [`MAX_QUEUED_BYTES`]); a client that falls behind loses the
//! oldest, every one counted. A client that stalls or vanishes costs the run nothing but
//! its own queue.

use std::net::SocketAddr;

#[cfg(feature = "live")]
mod client;
#[cfg(feature = "live")]
mod hub;
#[cfg(feature = "live")]
mod protocol;
#[cfg(feature = "live")]
mod server;

#[cfg(feature = "live")]
pub(crate) use server::Live;

/// Messages queued per client before the oldest are dropped.
pub const DEFAULT_BACKLOG: usize = 4096;

/// Bytes queued per client before the oldest messages are dropped, whatever the backlog
/// (a scene update is some kilobytes: 4096 of them stay well below).
pub const MAX_QUEUED_BYTES: usize = 64 << 20;

/// Clients served at once; more are refused (and counted).
pub const MAX_CLIENTS: usize = 64;

#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    pub addr: SocketAddr,
    /// Messages queued per client before the oldest are dropped.
    pub backlog: usize,
}

/// What clients sent that the server does not understand: each one ignored (a warning
/// status goes back) and counted here; the run goes on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Garbage {
    /// Text messages that are not a JSON object with a string `op`.
    pub not_json: u64,
    /// JSON with an op this server does not serve (it offers no capabilities: it takes only
    /// subscribe and unsubscribe).
    pub unknown_op: u64,
    /// Binary messages: the server takes none (no client publishing, no services), so any
    /// opcode is unknown to it.
    pub unknown_binary_opcode: u64,
    /// A subscribe or unsubscribe that is not well formed, a subscription id the client
    /// already uses, a second subscription to one channel, or an unsubscription of an id
    /// the client does not have.
    pub malformed: u64,
}

impl Garbage {
    pub fn total(&self) -> u64 {
        self.not_json + self.unknown_op + self.unknown_binary_opcode + self.malformed
    }
}

/// What the live view saw of its clients. Every message handed to a client's queue was
/// either sent or dropped: `messages_to_clients == sent + dropped` once the view stopped.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LiveSummary {
    pub addr: String,
    /// Clients that connected (a Foxglove WebSocket handshake).
    pub connections: u64,
    /// Connections refused: no Foxglove handshake within 5 s, no Foxglove subprotocol
    /// offered, or more than [`MAX_CLIENTS`] at once.
    pub refused: u64,
    /// Channel subscriptions they made (to channels that exist).
    pub subscriptions: u64,
    /// Subscriptions to a channel nobody advertised: ignored, an error status sent back.
    pub unknown_channel_subscriptions: u64,
    /// Messages handed to clients: one per message logged per client subscribed to its channel.
    pub messages_to_clients: u64,
    /// Of those, written to the clients' connections.
    pub sent: u64,
    /// Of those, dropped: the oldest of a client's full queue, and what was still queued
    /// when a client vanished or was cut at the end.
    pub dropped: u64,
    /// The most messages any one client lost.
    pub dropped_max_client: u64,
    /// What clients sent that the server does not understand, by kind.
    pub garbage: Garbage,
    /// Messages queued per client before the oldest are dropped.
    pub backlog: usize,
}

/// One line for a run's summary.
impl std::fmt::Display for LiveSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ws://{}: {} client(s)", self.addr, self.connections)?;
        if self.refused > 0 {
            write!(f, " ({} refused)", self.refused)?;
        }
        write!(
            f,
            ", {} subscription(s); {} message(s) to clients: {} sent, {} dropped (at most {} by one \
             client; each queue holds {}, a slower client loses the oldest)",
            self.subscriptions,
            self.messages_to_clients,
            self.sent,
            self.dropped,
            self.dropped_max_client,
            self.backlog
        )?;
        let g = &self.garbage;
        if g.total() + self.unknown_channel_subscriptions > 0 {
            write!(
                f,
                "; ignored: {} not JSON, {} unknown op(s), {} binary, {} malformed, {} subscription(s) to no channel",
                g.not_json, g.unknown_op, g.unknown_binary_opcode, g.malformed, self.unknown_channel_subscriptions
            )?;
        }
        Ok(())
    }
}

#[cfg(all(test, feature = "live"))]
mod tests;
