//! The live view's sink on the recording's context: it keeps the channels (their
//! advertisements) and the connected clients, and hands every message logged to the queue
//! of each client subscribed to its channel. The log call takes two short locks and never
//! waits on a connection.

use super::client::{Client, Counts};
use super::protocol;
use super::{Garbage, LiveSummary};
use foxglove::{ChannelId, FoxgloveError, Metadata, RawChannel, Sink, SinkId};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};

/// Locks, taking over a lock a panicked thread left (the state stays consistent: every
/// critical section here is a few field updates).
pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[derive(Default)]
struct State {
    /// Channel id -> its advertise entry.
    channels: BTreeMap<u64, Value>,
    clients: Vec<Arc<Client>>,
}

/// What the live view counts beside each client's own counts.
#[derive(Default)]
pub(crate) struct Totals {
    pub connections: AtomicU64,
    pub refused: AtomicU64,
    pub subscriptions: AtomicU64,
    pub unknown_channel_subscriptions: AtomicU64,
    pub garbage: Mutex<Garbage>,
    /// The counts of clients that are gone.
    pub gone: Mutex<Vec<Counts>>,
}

pub(crate) struct Hub {
    id: SinkId,
    state: RwLock<State>,
    pub totals: Totals,
    pub backlog: usize,
    /// Set when the view stops: clients take what is queued, then close.
    pub stopping: AtomicBool,
}

impl Hub {
    pub fn new(backlog: usize) -> Hub {
        Hub {
            id: SinkId::next(),
            state: RwLock::default(),
            totals: Totals::default(),
            backlog: backlog.max(1),
            stopping: AtomicBool::new(false),
        }
    }

    pub fn sink_id(&self) -> SinkId {
        self.id
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, State> {
        self.state.read().unwrap_or_else(|p| p.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, State> {
        self.state.write().unwrap_or_else(|p| p.into_inner())
    }

    /// A client after its handshake: it gets serverInfo and every channel there is, then
    /// whatever is advertised after (one lock: none missed, none twice).
    pub fn join(&self, client: Arc<Client>, session: &str) {
        let mut s = self.write();
        client.control(protocol::server_info(session));
        if !s.channels.is_empty() {
            client.control(protocol::advertise(s.channels.values()));
        }
        s.clients.push(client);
        self.totals.connections.fetch_add(1, Ordering::Relaxed);
    }

    /// A client that is done: its counts are kept, its queue is no longer fed.
    pub fn leave(&self, client: &Arc<Client>) {
        let mut s = self.write();
        s.clients.retain(|c| !Arc::ptr_eq(c, client));
        lock(&self.totals.gone).push(client.finish());
    }

    pub fn has_channel(&self, id: u64) -> bool {
        self.read().channels.contains_key(&id)
    }

    pub fn clients(&self) -> Vec<Arc<Client>> {
        self.read().clients.clone()
    }

    pub fn count_garbage(&self, f: impl FnOnce(&mut Garbage)) {
        f(&mut lock(&self.totals.garbage));
    }

    pub fn summary(&self, addr: String) -> LiveSummary {
        let mut counts = lock(&self.totals.gone).clone();
        counts.extend(self.read().clients.iter().map(|c| c.counts()));
        let t = &self.totals;
        LiveSummary {
            addr,
            connections: t.connections.load(Ordering::Relaxed),
            refused: t.refused.load(Ordering::Relaxed),
            subscriptions: t.subscriptions.load(Ordering::Relaxed),
            unknown_channel_subscriptions: t.unknown_channel_subscriptions.load(Ordering::Relaxed),
            messages_to_clients: counts.iter().map(|c| c.queued).sum(),
            sent: counts.iter().map(|c| c.sent).sum(),
            dropped: counts.iter().map(|c| c.dropped).sum(),
            dropped_max_client: counts.iter().map(|c| c.dropped).max().unwrap_or(0),
            garbage: *lock(&t.garbage),
            backlog: self.backlog,
        }
    }
}

/// The sink on the context. Its trait is `#[doc(hidden)]` in the SDK (public, outside its
/// semver promise): recording/Cargo.toml pins the SDK's version for it.
pub(crate) struct HubSink(pub Arc<Hub>);

impl Sink for HubSink {
    fn id(&self) -> SinkId {
        self.0.id
    }

    fn log(&self, channel: &RawChannel, msg: &[u8], metadata: &Metadata) -> Result<(), FoxgloveError> {
        let id = u64::from(channel.id());
        let s = self.0.read();
        // The payload is copied once, and only when some client is subscribed.
        let mut payload: Option<Arc<[u8]>> = None;
        for c in &s.clients {
            c.offer(id, metadata.log_time, || payload.get_or_insert_with(|| Arc::from(msg)).clone(), self.0.backlog);
        }
        Ok(())
    }

    /// Called under the context's lock: only our own state is touched here.
    fn add_channels(&self, channels: &[&Arc<RawChannel>]) -> Option<Vec<ChannelId>> {
        let mut s = self.0.write();
        let new: Vec<Value> = channels
            .iter()
            .filter(|c| !s.channels.contains_key(&u64::from(c.id())))
            .map(|c| protocol::advertisement(c))
            .collect();
        if !new.is_empty() {
            let text = protocol::advertise(&new);
            for c in &s.clients {
                c.control(text.clone());
            }
            for entry in new {
                let id = entry["id"].as_u64().expect("an advertisement has its id");
                s.channels.insert(id, entry);
            }
        }
        // Auto-subscribed to every channel (below): the return value is not used.
        None
    }

    fn remove_channel(&self, channel: &RawChannel) {
        let id = u64::from(channel.id());
        let mut s = self.0.write();
        if s.channels.remove(&id).is_some() {
            for c in &s.clients {
                c.forget_channel(id);
                c.control(protocol::unadvertise(id));
            }
        }
    }

    /// Every message comes here; the clients' subscriptions are kept per client.
    fn auto_subscribe(&self) -> bool {
        true
    }
}
