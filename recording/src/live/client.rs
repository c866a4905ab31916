//! One client of the live view: its subscriptions and bounded queue (fed by the log call,
//! the oldest dropped and counted when full), and the thread that serves its connection:
//! the handshake, then in turn what is queued written out, what the client sent read.
//! Only this thread ever waits on the connection.

use super::MAX_QUEUED_BYTES;
use super::hub::{Hub, lock};
use super::protocol::{self, Bad, Request};
use std::collections::{HashMap, VecDeque};
use std::io::ErrorKind;
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{ErrorResponse, Request as HttpRequest, Response};
use tungstenite::protocol::{CloseFrame, WebSocketConfig, frame::coding::CloseCode};
use tungstenite::{HandshakeError, Message, WebSocket};

/// A client has this long to complete its handshake.
const HANDSHAKE: Duration = Duration::from_secs(5);
/// How long the thread waits for something to write before it looks at what the client
/// sent (how late a request may be answered); reads themselves never wait.
const POLL: Duration = Duration::from_millis(10);
/// Messages written between two looks at what the client sent.
const BATCH: usize = 256;
/// Status replies to garbage per client; beyond, garbage is only counted.
const STATUS_REPLIES: u64 = 32;
/// A client's requests are small: a larger message ends the connection.
const MAX_REQUEST: usize = 1 << 20;

/// A client's counts (see [`super::LiveSummary`]).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Counts {
    pub queued: u64,
    pub sent: u64,
    pub dropped: u64,
}

struct Data {
    subscription: u32,
    log_time: u64,
    payload: Arc<[u8]>,
}

#[derive(Default)]
struct Queue {
    /// Channel id -> subscription id, and back.
    by_channel: HashMap<u64, u32>,
    by_subscription: HashMap<u32, u64>,
    /// Server messages (serverInfo, advertisements, statuses): few, never dropped.
    control: VecDeque<String>,
    data: VecDeque<Data>,
    data_bytes: usize,
    counts: Counts,
    statuses: u64,
    done: bool,
}

pub(crate) struct Client {
    queue: Mutex<Queue>,
    wake: Condvar,
    /// A handle on the connection, to cut it from outside when it does not end in time.
    stream: TcpStream,
}

impl Client {
    /// From the log call: queues the message if this client is subscribed to the channel.
    pub fn offer(&self, channel: u64, log_time: u64, payload: impl FnOnce() -> Arc<[u8]>, backlog: usize) {
        let mut q = lock(&self.queue);
        let Some(&subscription) = q.by_channel.get(&channel) else { return };
        if q.done {
            return;
        }
        let payload = payload();
        q.data_bytes += payload.len();
        q.data.push_back(Data { subscription, log_time, payload });
        q.counts.queued += 1;
        while q.data.len() > backlog || (q.data_bytes > MAX_QUEUED_BYTES && q.data.len() > 1) {
            let old = q.data.pop_front().expect("the queue is not empty");
            q.data_bytes -= old.payload.len();
            q.counts.dropped += 1;
        }
        drop(q);
        self.wake.notify_one();
    }

    /// Queues a server message.
    pub fn control(&self, text: String) {
        lock(&self.queue).control.push_back(text);
        self.wake.notify_one();
    }

    /// A status reply to garbage, while this client has had fewer than [`STATUS_REPLIES`].
    fn warn(&self, message: &str) {
        let mut q = lock(&self.queue);
        if q.statuses < STATUS_REPLIES {
            q.statuses += 1;
            q.control.push_back(protocol::status(1, message));
        }
    }

    pub fn forget_channel(&self, channel: u64) {
        let mut q = lock(&self.queue);
        if let Some(s) = q.by_channel.remove(&channel) {
            q.by_subscription.remove(&s);
        }
    }

    pub fn counts(&self) -> Counts {
        lock(&self.queue).counts
    }

    /// The client is gone: what is still queued is dropped (counted), nothing more is queued.
    pub fn finish(&self) -> Counts {
        let mut q = lock(&self.queue);
        q.done = true;
        q.counts.dropped += q.data.len() as u64;
        q.data.clear();
        q.data_bytes = 0;
        q.counts
    }

    /// Cuts the connection: a thread blocked writing to a client that stopped reading
    /// returns at once.
    pub fn cut(&self) {
        let _ = self.stream.shutdown(Shutdown::Both);
        self.wake.notify_one();
    }

    fn wake_up(&self) {
        self.wake.notify_one();
    }
}

/// Wakes every client's thread (the view is stopping).
pub(crate) fn wake_all(hub: &Hub) {
    for c in hub.clients() {
        c.wake_up();
    }
}

/// The subprotocol to answer with: the first of ours the client offers.
fn pick_subprotocol(req: &HttpRequest) -> Option<&'static str> {
    let offered: Vec<String> = req
        .headers()
        .get_all("sec-websocket-protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(',').map(|s| s.trim().to_string()))
        .collect();
    protocol::SUBPROTOCOLS.into_iter().find(|p| offered.iter().any(|o| o == p))
}

fn handshake(stream: TcpStream, hub: &Hub) -> Option<WebSocket<TcpStream>> {
    let deadline = Instant::now() + HANDSHAKE;
    stream.set_read_timeout(Some(POLL)).ok()?;
    let callback = |req: &HttpRequest, mut resp: Response| -> Result<Response, ErrorResponse> {
        match pick_subprotocol(req) {
            Some(p) => {
                resp.headers_mut()
                    .insert("sec-websocket-protocol", p.parse().expect("a subprotocol is a header value"));
                Ok(resp)
            }
            None => {
                let mut e = ErrorResponse::new(Some(format!(
                    "a Foxglove WebSocket client offers the subprotocol {}\n",
                    protocol::SUBPROTOCOLS[0]
                )));
                *e.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
                Err(e)
            }
        }
    };
    let config = WebSocketConfig::default().max_message_size(Some(MAX_REQUEST)).max_frame_size(Some(MAX_REQUEST));
    let mut attempt = tungstenite::accept_hdr_with_config(stream, callback, Some(config));
    loop {
        match attempt {
            Ok(ws) => return Some(ws),
            Err(HandshakeError::Interrupted(mid)) => {
                if Instant::now() > deadline || hub.stopping.load(Ordering::Relaxed) {
                    return None;
                }
                attempt = mid.handshake();
            }
            Err(HandshakeError::Failure(_)) => return None,
        }
    }
}

/// Serves one connection until the client goes or the view stops.
pub(crate) fn serve(stream: TcpStream, hub: Arc<Hub>, session: String) {
    let Ok(handle) = stream.try_clone() else { return };
    let Some(mut ws) = handshake(stream, &hub) else {
        hub.totals.refused.fetch_add(1, Ordering::Relaxed);
        return;
    };
    let client = Arc::new(Client { queue: Mutex::default(), wake: Condvar::new(), stream: handle });
    hub.join(client.clone(), &session);
    let _ = run(&mut ws, &client, &hub);
    hub.leave(&client);
    let _ = client.stream.shutdown(Shutdown::Both);
}

/// Why a connection ended (for nobody but the loop: the client is simply gone).
struct Gone;

impl From<tungstenite::Error> for Gone {
    fn from(_: tungstenite::Error) -> Gone {
        Gone
    }
}

impl From<std::io::Error> for Gone {
    fn from(_: std::io::Error) -> Gone {
        Gone
    }
}

fn run(ws: &mut WebSocket<TcpStream>, client: &Client, hub: &Hub) -> Result<(), Gone> {
    loop {
        let (control, data, drained) = {
            let mut q = lock(&client.queue);
            if q.control.is_empty() && q.data.is_empty() && !hub.stopping.load(Ordering::Relaxed) {
                q = client.wake.wait_timeout(q, POLL).unwrap_or_else(|p| p.into_inner()).0;
            }
            let control: Vec<String> = q.control.drain(..).collect();
            let n = q.data.len().min(BATCH);
            let data: Vec<Data> = q.data.drain(..n).collect();
            q.data_bytes -= data.iter().map(|d| d.payload.len()).sum::<usize>();
            (control, data, q.data.is_empty())
        };
        for text in control {
            ws.write(Message::text(text))?;
        }
        let mut written = 0;
        let result = data.iter().try_for_each(|d| {
            ws.write(Message::binary(protocol::message_data(d.subscription, d.log_time, &d.payload)))?;
            written += 1;
            Ok::<(), tungstenite::Error>(())
        });
        {
            let mut q = lock(&client.queue);
            q.counts.sent += written;
            q.counts.dropped += data.len() as u64 - written;
        }
        result?;
        ws.flush()?;
        read_requests(ws, client, hub)?;
        if drained && hub.stopping.load(Ordering::Relaxed) && lock(&client.queue).control.is_empty() {
            return close(ws);
        }
    }
}

/// Reads and answers what the client sent, until a read would wait: the socket is
/// non-blocking for these reads only (writes wait on a client, reads never do).
fn read_requests(ws: &mut WebSocket<TcpStream>, client: &Client, hub: &Hub) -> Result<(), Gone> {
    ws.get_ref().set_nonblocking(true)?;
    let r = read_ready(ws, client, hub);
    ws.get_ref().set_nonblocking(false)?;
    r
}

fn read_ready(ws: &mut WebSocket<TcpStream>, client: &Client, hub: &Hub) -> Result<(), Gone> {
    loop {
        match ws.read() {
            Ok(Message::Text(text)) => request(text.as_str(), client, hub),
            Ok(Message::Binary(_)) => {
                hub.count_garbage(|g| g.unknown_binary_opcode += 1);
                client.warn("binary messages are not taken (no client publishing, no services)");
            }
            Ok(Message::Close(_)) => {
                // tungstenite has queued the reply; it goes out with this flush.
                let _ = ws.flush();
                return Err(Gone);
            }
            Ok(_) => {} // ping (answered by tungstenite), pong
            Err(tungstenite::Error::Io(e)) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return Ok(());
            }
            Err(e) => return Err(e.into()),
        }
    }
}

fn request(text: &str, client: &Client, hub: &Hub) {
    match protocol::parse(text) {
        Ok(Request::Subscribe(subs)) => {
            for (subscription, channel) in subs {
                if !hub.has_channel(channel) {
                    hub.totals.unknown_channel_subscriptions.fetch_add(1, Ordering::Relaxed);
                    client.warn(&format!("subscribe: no channel {channel}"));
                    continue;
                }
                let mut q = lock(&client.queue);
                if q.by_subscription.contains_key(&subscription) || q.by_channel.contains_key(&channel) {
                    drop(q);
                    hub.count_garbage(|g| g.malformed += 1);
                    client.warn(&format!("subscribe: subscription {subscription} or channel {channel} taken"));
                    continue;
                }
                q.by_channel.insert(channel, subscription);
                q.by_subscription.insert(subscription, channel);
                hub.totals.subscriptions.fetch_add(1, Ordering::Relaxed);
            }
        }
        Ok(Request::Unsubscribe(ids)) => {
            for id in ids {
                let mut q = lock(&client.queue);
                match q.by_subscription.remove(&id) {
                    Some(channel) => {
                        q.by_channel.remove(&channel);
                    }
                    None => {
                        drop(q);
                        hub.count_garbage(|g| g.malformed += 1);
                        client.warn(&format!("unsubscribe: no subscription {id}"));
                    }
                }
            }
        }
        Err(Bad::NotJson) => {
            hub.count_garbage(|g| g.not_json += 1);
            client.warn("not a JSON object with an op");
        }
        Err(Bad::UnknownOp(op)) => {
            hub.count_garbage(|g| g.unknown_op += 1);
            client.warn(&format!("op {op} is not served (capabilities: none)"));
        }
        Err(Bad::Malformed(why)) => {
            hub.count_garbage(|g| g.malformed += 1);
            client.warn(&why);
        }
    }
}

/// Tells the client the run ended and waits a moment for its reply.
fn close(ws: &mut WebSocket<TcpStream>) -> Result<(), Gone> {
    ws.close(Some(CloseFrame { code: CloseCode::Normal, reason: "the run ended".into() }))?;
    let deadline = Instant::now() + Duration::from_millis(250);
    while Instant::now() < deadline {
        match ws.read() {
            Err(tungstenite::Error::Io(e)) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(_) => return Ok(()),
            Ok(_) => {}
        }
    }
    Ok(())
}
