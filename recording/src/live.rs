//! The live view: Foxglove's WebSocket server (the SDK's) on the recording's own context, so
//! every message the recording writes goes to the clients too, from the same log call.
//!
//! It only observes: the run never waits on a client. The SDK queues at most `backlog`
//! messages per client and drops the oldest of a client that falls behind; its server runs
//! on one tokio worker thread of its own.

use std::net::SocketAddr;

/// Messages queued per client before the oldest are dropped (the SDK's default is 1024).
pub const DEFAULT_BACKLOG: usize = 4096;

#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    pub addr: SocketAddr,
    /// Messages queued per client before the oldest are dropped.
    pub backlog: usize,
}

/// What the live view saw of its clients.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LiveSummary {
    pub addr: String,
    /// Clients that connected.
    pub connections: u64,
    /// Channel subscriptions they made.
    pub subscriptions: u64,
    /// Messages logged while at least one client was subscribed to their channel.
    pub messages_to_clients: u64,
    /// Messages queued per client before the oldest are dropped.
    pub backlog: usize,
}

#[cfg(feature = "live")]
pub(crate) use server::Live;

#[cfg(feature = "live")]
mod server {
    use super::{LiveOptions, LiveSummary};
    use foxglove::websocket::{ChannelView, Client, ServerListener};
    use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
    use std::net::SocketAddr;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
    use std::time::{Duration, Instant};

    #[derive(Default)]
    struct Counters {
        connections: AtomicU64,
        subscriptions: AtomicU64,
        subscribed: AtomicI64,
    }

    impl ServerListener for Counters {
        fn on_client_connect(&self) {
            self.connections.fetch_add(1, Ordering::Relaxed);
        }
        fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
            self.subscriptions.fetch_add(1, Ordering::Relaxed);
            self.subscribed.fetch_add(1, Ordering::Relaxed);
        }
        fn on_unsubscribe(&self, _client: Client, _channel: ChannelView) {
            self.subscribed.fetch_sub(1, Ordering::Relaxed);
        }
    }

    pub(crate) struct Live {
        runtime: tokio::runtime::Runtime,
        server: Option<WebSocketServerHandle>,
        counters: Arc<Counters>,
        addr: SocketAddr,
        backlog: usize,
        pub(crate) messages_to_clients: u64,
    }

    impl Live {
        /// Binds and starts the server on `context`; an address that is taken is an error here.
        pub(crate) fn start(context: &Arc<Context>, o: &LiveOptions) -> Result<Live, String> {
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .thread_name("flock-live")
                .enable_all()
                .build()
                .map_err(|e| format!("cannot start the live view's runtime: {e}"))?;
            let counters = Arc::new(Counters::default());
            let server = WebSocketServer::new()
                .name("flock")
                .context(context)
                .bind(o.addr.ip().to_string(), o.addr.port())
                .message_backlog_size(o.backlog)
                .listener(counters.clone())
                .tokio_runtime(runtime.handle())
                .start_blocking()
                .map_err(|e| format!("cannot serve the live view on {}: {e}", o.addr))?;
            let addr = SocketAddr::new(o.addr.ip(), server.port());
            Ok(Live { runtime, server: Some(server), counters, addr, backlog: o.backlog, messages_to_clients: 0 })
        }

        pub(crate) fn addr(&self) -> SocketAddr {
            self.addr
        }

        /// Whether some client is subscribed to some channel now.
        pub(crate) fn watched(&self) -> bool {
            self.counters.subscribed.load(Ordering::Relaxed) > 0
        }

        /// Waits up to `timeout` until clients have made `subscriptions` subscriptions.
        pub(crate) fn wait_for_subscriptions(&self, subscriptions: u64, timeout: Duration) -> bool {
            let deadline = Instant::now() + timeout;
            loop {
                if self.counters.subscriptions.load(Ordering::Relaxed) >= subscriptions {
                    return true;
                }
                if Instant::now() >= deadline {
                    return false;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }

        pub(crate) fn summary(&self) -> LiveSummary {
            LiveSummary {
                addr: self.addr.to_string(),
                connections: self.counters.connections.load(Ordering::Relaxed),
                subscriptions: self.counters.subscriptions.load(Ordering::Relaxed),
                messages_to_clients: self.messages_to_clients,
                backlog: self.backlog,
            }
        }

        /// Stops the server. Watched, it first gives the clients half a second to take what
        /// is queued for them (the SDK drops what is still queued when it stops); then they
        /// are told the run ended and disconnected. A client that stopped reading cannot be
        /// closed gracefully: its connection is cut a quarter of a second later, not waited for.
        pub(crate) fn stop(mut self) -> LiveSummary {
            let s = self.summary();
            if self.watched() {
                std::thread::sleep(Duration::from_millis(500));
            }
            if let Some(server) = self.server.take() {
                let handle = server.stop();
                let _ = self
                    .runtime
                    .block_on(async { tokio::time::timeout(Duration::from_millis(250), handle.wait()).await });
            }
            self.runtime.shutdown_background();
            s
        }
    }
}
