//! The live view's listener: binds the address (a taken one is an error at once), registers
//! the [`Hub`] on the recording's context, and gives every connection a thread of its own.

use super::client::{self, wake_all};
use super::hub::{Hub, HubSink, lock};
use super::{LiveOptions, LiveSummary, MAX_CLIENTS};
use foxglove::Context;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the listener looks for a new connection or the stop.
const ACCEPT_POLL: Duration = Duration::from_millis(10);
/// At the end, watched: how long the clients have to take what is queued and close.
const GRACE: Duration = Duration::from_millis(750);

pub(crate) struct Live {
    context: Arc<Context>,
    hub: Arc<Hub>,
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    listener: Option<JoinHandle<()>>,
    connections: Arc<Mutex<Vec<JoinHandle<()>>>>,
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new().name(name.into()).spawn(f)
}

impl Live {
    /// Binds and starts serving `context`; an address that is taken is an error here.
    pub(crate) fn start(context: &Arc<Context>, o: &LiveOptions) -> Result<Live, String> {
        let listener =
            TcpListener::bind(o.addr).map_err(|e| format!("cannot serve the live view on {}: {e}", o.addr))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        listener.set_nonblocking(true).map_err(|e| e.to_string())?;
        let hub = Arc::new(Hub::new(o.backlog));
        let stop = Arc::new(AtomicBool::new(false));
        let connections = Arc::new(Mutex::new(Vec::new()));
        let session = format!("{}-{}", std::process::id(), addr.port());
        let (h, s, c) = (hub.clone(), stop.clone(), connections.clone());
        let thread = spawn("flock-live", move || accept(listener, h, s, c, session))
            .map_err(|e| format!("cannot start the live view: {e}"))?;
        context.add_sink(Arc::new(HubSink(hub.clone())));
        Ok(Live { context: context.clone(), hub, addr, stop, listener: Some(thread), connections })
    }

    pub(crate) fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Waits up to `timeout` until clients have made `subscriptions` subscriptions.
    pub(crate) fn wait_for_subscriptions(&self, subscriptions: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.hub.totals.subscriptions.load(Ordering::Relaxed) >= subscriptions {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Stops serving: nothing more is queued; the clients get [`GRACE`] to take what is
    /// queued for them and be told the run ended; a client that has not by then (one that
    /// stopped reading) is cut, what it had queued counted as dropped.
    pub(crate) fn stop(mut self) -> LiveSummary {
        self.context.remove_sink(self.hub.sink_id());
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.listener.take() {
            let _ = t.join();
        }
        self.hub.stopping.store(true, Ordering::SeqCst);
        wake_all(&self.hub);
        let threads: Vec<JoinHandle<()>> = std::mem::take(&mut *lock(&self.connections));
        let deadline = Instant::now() + GRACE;
        while Instant::now() < deadline && threads.iter().any(|t| !t.is_finished()) {
            std::thread::sleep(Duration::from_millis(5));
        }
        for c in self.hub.clients() {
            c.cut();
        }
        for t in threads {
            let _ = t.join();
        }
        self.hub.summary(self.addr.to_string())
    }
}

impl Drop for Live {
    /// A recorder dropped without finishing (an error): the threads still end.
    fn drop(&mut self) {
        if let Some(t) = self.listener.take() {
            self.context.remove_sink(self.hub.sink_id());
            self.stop.store(true, Ordering::SeqCst);
            let _ = t.join();
            self.hub.stopping.store(true, Ordering::SeqCst);
            for c in self.hub.clients() {
                c.cut();
            }
        }
    }
}

fn accept(
    listener: TcpListener,
    hub: Arc<Hub>,
    stop: Arc<AtomicBool>,
    connections: Arc<Mutex<Vec<JoinHandle<()>>>>,
    session: String,
) {
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let mut threads = lock(&connections);
                threads.retain(|t| !t.is_finished());
                let _ = stream.set_nodelay(true);
                if threads.len() >= MAX_CLIENTS || stream.set_nonblocking(false).is_err() {
                    hub.totals.refused.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let (h, s) = (hub.clone(), session.clone());
                match spawn("flock-live-client", move || client::serve(stream, h, s)) {
                    Ok(t) => threads.push(t),
                    Err(_) => {
                        hub.totals.refused.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(ACCEPT_POLL),
            // A connection that failed before it was accepted: try the next.
            Err(_) => std::thread::sleep(ACCEPT_POLL),
        }
    }
}
