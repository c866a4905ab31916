//! One gateway per host mirrors a run's iceoryx2 services to Zenoh key expressions and
//! back, so that the same simulator, leader, follower and learner binaries run on several
//! hosts: processes on one host keep talking over shared memory, and a host with 8
//! followers holds one network session (its gateway's), not 8.
//!
//! Two sides, by what runs on the host:
//! - `flock`: the host of the simulator (which created the run's services), the leader and
//!   the followers. Sends the states, the leader broadcast and the followers' transitions;
//!   takes the learner's weights and metrics.
//! - `learner`: the host of the learner. Creates the run's services locally (no simulator
//!   runs there), takes states and transitions, sends weights and metrics.
//! - `followers`: a host of followers flying vehicles whose leader flies on another host
//!   (the paper's Section 4.3: the leader sends its state to the follower over the network).
//!   Creates the run's services locally and takes the leader's broadcasts.
//!
//! Keys and byte layouts are in PROTOCOL.md (`messages::wire` writes them).

pub mod cli;
pub mod config;
pub mod keys;
/// The go-back-N scheme of the transitions (shared with the followers and the learner).
pub use messages::reliable;

use anyhow::{Result, bail};
use messages::bus::{Bus, Topic, deliver, publish_acks, publish_weights, refresh, wait};
use messages::wire::{self, Wire};
use messages::{LeaderBroadcast, LearnerMetricsMsg, TransitionMsg, flags};
use reliable::{Ack, Inbox, Outbox, SeqHeader, Verdict};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

pub use config::ZenohOptions;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// Simulator, leader and followers run here.
    Flock,
    /// The learner runs here.
    Learner,
    /// Followers flying vehicles run here; their leader on another host (whose gateway is a
    /// `flock` side: the leader process creates its run's services there).
    Followers,
}

#[derive(Debug, Clone)]
pub struct GatewayOptions {
    pub run_id: String,
    pub side: Side,
    /// Learner side: the run's followers (the services are sized for them).
    pub followers: usize,
    pub zenoh: ZenohOptions,
    /// After the simulator's final state has passed: exit once nothing has moved for this long.
    pub idle_exit: Duration,
    /// How long to wait for the local services (flock side) at start.
    pub timeout: Duration,
    /// Flock side: transitions held until the learner host acknowledges them (bounded
    /// memory: about 130 bytes each); when full, the oldest is dropped and counted.
    pub outbox: usize,
}

/// The default `outbox`: 65,536 transitions (about 8.5 MB), over a minute of a 16-follower
/// flock training at full speed.
pub const DEFAULT_OUTBOX: usize = 65_536;

/// What went through the gateway.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct GatewayReport {
    /// Messages sent to the network, per key suffix.
    pub sent: BTreeMap<String, u64>,
    /// Messages taken from the network into shared memory, per key suffix.
    pub received: BTreeMap<String, u64>,
    /// Learner side: transitions that found no learner process on this host (counted).
    pub transitions_dropped_no_learner: u64,
    /// Network messages refused (wrong length or protocol version).
    pub refused: u64,
    /// Network messages dropped because the gateway's queue was full (the local learner
    /// fell that far behind).
    pub network_queue_full: u64,
    /// Flock side: transitions the learner host acknowledged having written for its learner.
    pub transitions_acked: Option<u64>,
    /// Flock side: transitions still unacknowledged when the gateway exited (the learner
    /// host was unreachable to the end).
    pub transitions_lost_in_transit: Option<u64>,
    /// Flock side: puts made again after a loss (a cut link, a lost message).
    pub transitions_resent: Option<u64>,
    /// Flock side: the oldest transitions dropped because the outbox was full.
    pub transitions_dropped_outbox_full: Option<u64>,
    /// Learner side: resent transitions that had arrived already (ignored).
    pub transitions_duplicate: Option<u64>,
    /// Learner side: transitions that came after a missing one (ignored, sent again).
    pub transitions_out_of_order: Option<u64>,
}

/// Shared counters of the gateway's threads.
#[derive(Default)]
struct Counters {
    sent: Mutex<BTreeMap<String, u64>>,
    received: Mutex<BTreeMap<String, u64>>,
    dropped: AtomicU64,
    refused: AtomicU64,
    /// Last time anything moved (ms since start).
    last_traffic_ms: AtomicU64,
    shutdown_seen: AtomicBool,
    stop: AtomicBool,
    /// Messages taken from the network and not yet written locally (the run is not over
    /// while any is left, however long the local learner makes them wait).
    in_flight: AtomicU64,
    /// Network messages that found the gateway's queue full (counted, dropped).
    queue_full: AtomicU64,
}

/// Messages from the network waiting to be written locally, at most (bounded memory: the
/// small messages are 72-112 bytes; weights keep only the newest blob).
const NETWORK_QUEUE: usize = 65_536;

impl Counters {
    fn count(&self, map: &Mutex<BTreeMap<String, u64>>, key: &str, start: Instant) {
        if let Ok(mut m) = map.lock() {
            *m.entry(key.to_string()).or_default() += 1;
        }
        self.last_traffic_ms.store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }
}

/// Runs until the run is over (see `idle_exit`) or `stop` is set.
pub fn run(o: &GatewayOptions, stop: Arc<AtomicBool>) -> Result<GatewayReport> {
    messages::bus::check_run_id(&o.run_id)?;
    let session =
        zenoh::open(o.zenoh.to_config()?).wait().map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    let keys = keys::Keys::new(&o.run_id);
    let c = Arc::new(Counters::default());
    let start = Instant::now();
    let mut threads = Vec::new();
    // On the learner side the local writer creates the run's services (and holds them while
    // it runs); everyone else waits for them.
    let (ready_tx, ready_rx) = sync_channel::<Result<(), String>>(1);
    let (tx, rx) = sync_channel::<Incoming>(NETWORK_QUEUE);
    // The learner side's order of each flock host's numbered transitions.
    let inbox = Arc::new(Mutex::new(Inbox::default()));
    // The newest weights blob from the network (older ones are worth nothing once it is here).
    let newest_weights: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
    // Network -> shared memory: one subscriber per key, one thread that writes locally.
    let wanted: Vec<&str> = match o.side {
        Side::Flock => vec![keys::WEIGHTS, keys::METRICS, keys::DURABLE, keys::COMMAND],
        Side::Learner => vec![keys::STATE, keys::TRANSITION],
        Side::Followers => vec![keys::BROADCAST],
    };
    let mut subscribers = Vec::new();
    for suffix in wanted {
        let tx: SyncSender<Incoming> = tx.clone();
        let (cc, slot, inbox) = (c.clone(), newest_weights.clone(), inbox.clone());
        let s = session
            .declare_subscriber(keys.of(suffix))
            .callback(move |sample| {
                // Never blocks Zenoh's receiving thread (a stalled link is closed and what it
                // carried is lost): the bounded queue takes it, or it is counted as dropped.
                let mut bytes = sample.payload().to_bytes().into_owned();
                if suffix == keys::WEIGHTS {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(bytes);
                    }
                    bytes = Vec::new(); // a wake-up: the writer takes the slot
                }
                // A numbered transition is taken only in its turn (a resend fills any gap);
                // one without a number (a third party's) is taken as it comes.
                let seq = match sample.attachment().map(|a| SeqHeader::decode(&a.to_bytes())) {
                    None => None,
                    Some(Some(h)) => Some(h),
                    Some(None) => {
                        cc.refused.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                };
                let Ok(mut inbox) = inbox.lock() else { return };
                if let Some(h) = &seq
                    && inbox.offer(h) != Verdict::Take
                {
                    return;
                }
                cc.in_flight.fetch_add(1, Ordering::SeqCst);
                if tx.try_send(Incoming { suffix, bytes, seq }).is_err() {
                    cc.in_flight.fetch_sub(1, Ordering::SeqCst);
                    if let Some(h) = &seq {
                        inbox.untake(h); // wanted again: the sender resends it
                    } else if suffix != keys::WEIGHTS {
                        cc.queue_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e}", keys.of(suffix)))?;
        subscribers.push(s);
    }
    drop(tx);
    {
        let (run, side, followers, c, stop) = (o.run_id.clone(), o.side, o.followers, c.clone(), stop.clone());
        let (slot, inbox) = (newest_weights.clone(), inbox.clone());
        threads.push(std::thread::spawn(move || {
            write_local(&run, side, followers, rx, &slot, &inbox, ready_tx, &c, &stop, start)
        }));
    }
    match ready_rx.recv_timeout(o.timeout) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!("{e}"),
        Err(_) => bail!("the run's services did not come up within {:?}", o.timeout),
    }
    // Flock side: transitions go through the outbox (one thread fills it from shared memory
    // and never blocks, one puts them and may wait on the network).
    let outbox = Arc::new((Mutex::new(Outbox::new(reliable::new_sender_id(), o.outbox.max(1))), Condvar::new()));
    if o.side == Side::Flock {
        let publisher = session
            .declare_publisher(keys.of(keys::TRANSITION))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish {}: {e}", keys.of(keys::TRANSITION)))?;
        let (run, c2, stop2, ob) = (o.run_id.clone(), c.clone(), stop.clone(), outbox.clone());
        threads.push(std::thread::spawn(move || fill_outbox(&run, &ob, &c2, &stop2, start)));
        let (c2, stop2, ob) = (c.clone(), stop.clone(), outbox.clone());
        threads.push(std::thread::spawn(move || send_outbox(publisher, &ob, &c2, &stop2, start)));
    }
    // Shared memory -> network: a thread per local topic, each asleep on its event.
    let outgoing: Vec<&str> = match o.side {
        Side::Flock => vec![keys::STATE, keys::BROADCAST],
        Side::Learner => vec![keys::WEIGHTS, keys::METRICS, keys::DURABLE],
        Side::Followers => vec![keys::COMMAND],
    };
    for suffix in outgoing {
        let publisher = session
            .declare_publisher(keys.of(suffix))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish {}: {e}", keys.of(suffix)))?;
        let (run, c, stop, ob) = (o.run_id.clone(), c.clone(), stop.clone(), outbox.clone());
        threads.push(std::thread::spawn(move || read_local(&run, suffix, publisher, &ob, &c, &stop, start)));
    }
    // Acknowledgements of transitions: the learner side says what it wrote and what it
    // misses; the flock side forgets the one and sends the other again.
    let acked = Arc::new(AtomicU64::new(0));
    let ack_pub = match o.side {
        Side::Learner => Some(
            session
                .declare_publisher(keys.of(keys::ACK))
                .wait()
                .map_err(|e| anyhow::anyhow!("cannot publish {}: {e}", keys.of(keys::ACK)))?,
        ),
        Side::Flock | Side::Followers => None,
    };
    let _ack_sub = match o.side {
        Side::Flock => {
            let (acked, ob) = (acked.clone(), outbox.clone());
            Some(
                session
                    .declare_subscriber(keys.of(keys::ACK))
                    .callback(move |s| {
                        let Some(a) = Ack::decode(&s.payload().to_bytes()) else { return };
                        if let Ok(mut o) = ob.0.lock()
                            && a.sender == o.sender()
                        {
                            o.ack(&a, Instant::now());
                            acked.fetch_max(a.taken, Ordering::SeqCst);
                            ob.1.notify_one();
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e}", keys.of(keys::ACK)))?,
            )
        }
        Side::Learner | Side::Followers => None,
    };
    // Until the run is over: the final state passed and nothing moved for a while (and, on
    // the flock side, every transition sent was acknowledged, or long enough went by).
    let mut tick = 0u64;
    loop {
        std::thread::sleep(Duration::from_millis(50));
        tick += 1;
        // Every 200 ms what was written; at once (within 50 ms) what is missing.
        if let Some(p) = &ack_pub {
            let acks = inbox.lock().map(|mut i| i.acks(tick.is_multiple_of(4))).unwrap_or_default();
            for a in acks {
                p.put(a.encode().to_vec()).wait().map_err(|e| anyhow::anyhow!("put ack: {e}"))?;
            }
        }
        let idle = start.elapsed().as_millis() as u64 - c.last_traffic_ms.load(Ordering::Relaxed);
        let settled = o.side != Side::Flock
            || outbox.0.lock().map(|o| o.is_empty()).unwrap_or(true)
            || idle > 3 * o.idle_exit.as_millis() as u64;
        let over = c.shutdown_seen.load(Ordering::Relaxed)
            && idle > o.idle_exit.as_millis() as u64
            && c.in_flight.load(Ordering::SeqCst) == 0
            && settled;
        if stop.load(Ordering::Relaxed) || over {
            break;
        }
        if threads.iter().any(|t| t.is_finished()) {
            break;
        }
    }
    c.stop.store(true, Ordering::Relaxed);
    let mut first_error = None;
    drop(subscribers);
    for t in threads {
        match t.join() {
            Ok(Err(e)) => {
                first_error.get_or_insert(e);
            }
            Err(_) => {
                first_error.get_or_insert(anyhow::anyhow!("a gateway thread panicked"));
            }
            Ok(Ok(())) => {}
        }
    }
    let _ = session.close().wait();
    if let Some(e) = first_error {
        return Err(e);
    }
    let sent = c.sent.lock().map(|m| m.clone()).unwrap_or_default();
    let received = c.received.lock().map(|m| m.clone()).unwrap_or_default();
    let (flock, learner) = (o.side == Side::Flock, o.side == Side::Learner);
    let (held, resent, full) = outbox.0.lock().map(|o| (o.len() as u64, o.resent, o.dropped_full)).unwrap_or_default();
    Ok(GatewayReport {
        transitions_acked: flock.then(|| acked.load(Ordering::SeqCst)),
        transitions_lost_in_transit: flock.then_some(held),
        transitions_resent: flock.then_some(resent),
        transitions_dropped_outbox_full: flock.then_some(full),
        transitions_duplicate: learner.then(|| inbox.lock().map(|i| i.duplicates).unwrap_or(0)),
        transitions_out_of_order: learner.then(|| inbox.lock().map(|i| i.out_of_order).unwrap_or(0)),
        sent,
        received,
        transitions_dropped_no_learner: c.dropped.load(Ordering::Relaxed),
        refused: c.refused.load(Ordering::Relaxed),
        network_queue_full: c.queue_full.load(Ordering::Relaxed),
    })
}

/// A message from the network on its way into shared memory.
struct Incoming {
    suffix: &'static str,
    bytes: Vec<u8>,
    /// A numbered transition's attachment.
    seq: Option<SeqHeader>,
}

/// This gateway's identity as a sender of transitions: different for every start, so that a
/// restarted flock host's numbers are never taken for an old one's.
/// The outbox and the condition its sender sleeps on.
type SharedOutbox = (Mutex<Outbox>, Condvar);

/// Flock side: the followers' transitions from shared memory into the outbox. Never waits
/// for the network: followers keep flying while the link is down.
fn fill_outbox(run: &str, outbox: &SharedOutbox, c: &Counters, stop: &AtomicBool, start: Instant) -> Result<()> {
    let bus = Bus::new(run)?;
    let sub = bus.transition_subscriber()?;
    let ev = bus.listener(Topic::Transition)?;
    while !(stop.load(Ordering::Relaxed) || c.stop.load(Ordering::Relaxed)) {
        wait(&ev, Duration::from_millis(50))?;
        let mut took = false;
        while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive transitions: {e}"))? {
            let bytes = s.payload().encode();
            outbox.0.lock().map_err(|_| anyhow::anyhow!("the outbox lock was poisoned"))?.push(bytes);
            took = true;
        }
        if took {
            outbox.1.notify_one();
            c.last_traffic_ms.store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
        }
    }
    Ok(())
}

/// Flock side: puts the outbox's transitions, each with its number, while a learner host
/// listens; sends again what the learner host misses or leaves unacknowledged.
fn send_outbox(
    publisher: zenoh::pubsub::Publisher<'static>,
    outbox: &SharedOutbox,
    c: &Counters,
    stop: &AtomicBool,
    start: Instant,
) -> Result<()> {
    let poisoned = || anyhow::anyhow!("the outbox lock was poisoned");
    // Numbers below this were put once already (a put of one again is a resend).
    let mut first_unput = 0u64;
    // Whether a learner host subscribes, kept up to date by Zenoh (asking it before every
    // batch costs a round through its runtime on the hot path).
    let learner = Arc::new(AtomicBool::new(false));
    let _matching = {
        let learner = learner.clone();
        publisher
            .matching_listener()
            .callback(move |m| learner.store(m.matching(), Ordering::SeqCst))
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot watch the subscribers of {}: {e}", keys::TRANSITION))?
    };
    learner.fetch_or(publisher.matching_status().wait().map(|m| m.matching()).unwrap_or(false), Ordering::SeqCst);
    while !(stop.load(Ordering::Relaxed) || c.stop.load(Ordering::Relaxed)) {
        let batch = {
            let mut o = outbox.0.lock().map_err(|_| poisoned())?;
            let now = Instant::now();
            o.resend_if_stalled(now);
            let batch = o.to_put(256, now);
            if batch.is_empty() {
                drop(outbox.1.wait_timeout(o, Duration::from_millis(50)).map_err(|_| poisoned())?);
                continue;
            }
            batch
        };
        // Nobody to put to: keep them (the outbox is bounded) and look again shortly.
        if !learner.load(Ordering::SeqCst) {
            outbox.0.lock().map_err(|_| poisoned())?.unput(batch[0].0.seq);
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        for (h, bytes) in batch {
            publisher
                .put(bytes)
                .attachment(h.encode().to_vec())
                .wait()
                .map_err(|e| anyhow::anyhow!("put {}: {e}", keys::TRANSITION))?;
            if h.seq >= first_unput {
                first_unput = h.seq + 1;
                c.count(&c.sent, keys::TRANSITION, start);
            } else {
                c.last_traffic_ms.store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
            }
        }
    }
    Ok(())
}

/// Writes what the network brings into the local services.
#[allow(clippy::too_many_arguments)]
fn write_local(
    run: &str,
    side: Side,
    followers: usize,
    rx: Receiver<Incoming>,
    newest_weights: &Mutex<Option<Vec<u8>>>,
    inbox: &Mutex<Inbox>,
    ready: SyncSender<Result<(), String>>,
    c: &Counters,
    stop: &AtomicBool,
    start: Instant,
) -> Result<()> {
    let bus = Bus::new(run)?;
    let ports = match side {
        Side::Learner | Side::Followers => match bus.create_services(followers + 1) {
            Ok(p) => Some(p),
            Err(e) => {
                let _ = ready.send(Err(format!("cannot create the run's services: {e}")));
                return Err(e.into());
            }
        },
        Side::Flock => {
            if let Err(e) = bus.wait_for_services(Duration::from_secs(30)) {
                let _ = ready.send(Err(e.to_string()));
                return Err(e.into());
            }
            None
        }
    };
    let _ = ready.send(Ok(()));
    // Opened lazily: the weights publisher needs the blob's length.
    let mut weights = None;
    let weights_ev = bus.notifier(Topic::Weights)?;
    let metrics = if side == Side::Flock { Some(bus.metrics_publisher()?) } else { None };
    // Opened when the first slice comes (its length is the number of followers).
    let mut durable = None;
    let transitions = if side == Side::Learner { Some(bus.transition_publisher()?) } else { None };
    // Opened when the first one comes (only a formation's followers' host sends them).
    let mut command = None;
    let broadcast = if side == Side::Followers {
        Some((bus.broadcast_publisher()?, bus.notifier(Topic::Broadcast)?))
    } else {
        None
    };
    let transition_ev = bus.notifier(Topic::Transition)?;
    let mut patient = true;
    while !(stop.load(Ordering::Relaxed) || c.stop.load(Ordering::Relaxed)) {
        let Incoming { suffix, bytes, seq } = match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(m) => m,
            Err(RecvTimeoutError::Timeout) => {
                // A follower that subscribed since the last blob gets it (history 1) only once
                // the publisher looks at its connections again.
                if let Some((_, p)) = &weights {
                    refresh(p)?;
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let ok = match suffix {
            keys::WEIGHTS => match newest_weights.lock().ok().and_then(|mut s| s.take()) {
                // Taken already by an earlier wake-up.
                None => {
                    c.in_flight.fetch_sub(1, Ordering::SeqCst);
                    continue;
                }
                Some(bytes) => match wire::decode_weights(&bytes) {
                    Ok((h, params)) => {
                        if weights.as_ref().is_none_or(|(n, _)| *n != params.len()) {
                            weights = Some((params.len(), bus.weights_publisher(params.len())?));
                        }
                        let (_, p) = weights.as_ref().expect("opened above");
                        publish_weights(p, &weights_ev, h, &params)?;
                        true
                    }
                    Err(_) => false,
                },
            },
            keys::DURABLE => match wire::decode_acks(&bytes) {
                Ok(acks) => {
                    if durable.as_ref().is_none_or(|(n, _)| *n < acks.len()) {
                        durable = Some((acks.len(), bus.ack_publisher(acks.len())?));
                    }
                    let (_, p) = durable.as_ref().expect("opened above");
                    publish_acks(p, &acks)?;
                    true
                }
                Err(_) => false,
            },
            keys::METRICS => match LearnerMetricsMsg::decode(&bytes) {
                Ok(m) => {
                    if let Some(p) = &metrics {
                        p.send_copy(m).map_err(|e| anyhow::anyhow!("send metrics: {e}"))?;
                    }
                    true
                }
                Err(_) => false,
            },
            keys::TRANSITION => {
                let delivered = match TransitionMsg::decode(&bytes) {
                    Ok(t) => match &transitions {
                        // Backpressure while the learner lives; counted as dropped when not.
                        Some(p) => {
                            let ok = deliver(p, &transition_ev, t, &mut patient)?;
                            if !ok {
                                c.dropped.fetch_add(1, Ordering::Relaxed);
                            }
                            Some(ok)
                        }
                        None => Some(false),
                    },
                    Err(_) => None,
                };
                if let Some(h) = &seq
                    && let Ok(mut i) = inbox.lock()
                {
                    i.written(h, delivered == Some(true));
                }
                delivered.is_some()
            }
            keys::STATE => match wire::decode_states(&bytes) {
                Ok(s) => {
                    if s.first().is_some_and(|u| u.tick.flags & flags::SHUTDOWN != 0) {
                        c.shutdown_seen.store(true, Ordering::Relaxed);
                    }
                    if let Some(p) = &ports {
                        let sample =
                            p.state.loan_slice_uninit(s.len()).map_err(|e| anyhow::anyhow!("loan states: {e}"))?;
                        sample.write_from_fn(|i| s[i]).send().map_err(|e| anyhow::anyhow!("send states: {e}"))?;
                        p.state_ev.notify().map_err(|e| anyhow::anyhow!("notify states: {e}"))?;
                    }
                    true
                }
                Err(_) => false,
            },
            keys::BROADCAST => match LeaderBroadcast::decode(&bytes) {
                Ok(b) => {
                    if b.tick.flags & flags::SHUTDOWN != 0 {
                        c.shutdown_seen.store(true, Ordering::Relaxed);
                    }
                    if let Some((p, ev)) = &broadcast {
                        refresh(p)?;
                        messages::bus::send(p, ev, b)?;
                    }
                    true
                }
                Err(_) => false,
            },
            keys::COMMAND => match messages::RollCommand::decode(&bytes) {
                Ok(m) => {
                    if command.is_none() {
                        command = Some((bus.command_publisher()?, bus.notifier(Topic::Command)?));
                    }
                    let (p, ev) = command.as_ref().expect("opened above");
                    messages::bus::send(p, ev, m)?;
                    true
                }
                Err(_) => false,
            },
            other => bail!("no local writer for key {other}"),
        };
        if ok {
            c.count(&c.received, suffix, start);
        } else {
            c.refused.fetch_add(1, Ordering::Relaxed);
        }
        c.in_flight.fetch_sub(1, Ordering::SeqCst);
    }
    Ok(())
}

/// Sends one local topic to the network.
fn read_local(
    run: &str,
    suffix: &'static str,
    publisher: zenoh::pubsub::Publisher<'static>,
    outbox: &SharedOutbox,
    c: &Counters,
    stop: &AtomicBool,
    start: Instant,
) -> Result<()> {
    let bus = Bus::new(run)?;
    let done = || stop.load(Ordering::Relaxed) || c.stop.load(Ordering::Relaxed);
    let put = |bytes: Vec<u8>| -> Result<()> {
        publisher.put(bytes).wait().map_err(|e| anyhow::anyhow!("put {suffix}: {e}"))?;
        c.count(&c.sent, suffix, start);
        Ok(())
    };
    match suffix {
        keys::STATE => {
            let sub = bus.state_subscriber()?;
            let ev = bus.listener(Topic::State)?;
            while !done() {
                wait(&ev, Duration::from_millis(50))?;
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive states: {e}"))? {
                    if s.payload().first().is_some_and(|u| u.tick.flags & flags::SHUTDOWN != 0) {
                        c.shutdown_seen.store(true, Ordering::Relaxed);
                        // The final state goes once the learner host has every transition:
                        // a learner that sees it takes the run for over.
                        while !done() && !outbox.0.lock().map(|o| o.is_empty()).unwrap_or(true) {
                            std::thread::sleep(Duration::from_millis(10));
                        }
                    }
                    put(wire::encode_states(s.payload()))?;
                }
            }
        }
        keys::BROADCAST => {
            let sub = bus.broadcast_subscriber()?;
            let ev = bus.listener(Topic::Broadcast)?;
            while !done() {
                wait(&ev, Duration::from_millis(50))?;
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive broadcasts: {e}"))? {
                    let b: LeaderBroadcast = *s.payload();
                    put(b.encode())?;
                }
            }
        }
        keys::COMMAND => {
            let sub = bus.command_subscriber()?;
            let ev = bus.listener(Topic::Command)?;
            while !done() {
                wait(&ev, Duration::from_millis(50))?;
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive commands: {e}"))? {
                    let m: messages::RollCommand = *s.payload();
                    put(m.encode())?;
                }
            }
        }
        keys::WEIGHTS => {
            let sub = bus.weights_subscriber()?;
            let ev = bus.listener(Topic::Weights)?;
            // Zenoh keeps no history: a flock host that connects (or reconnects) after a blob
            // was put gets the newest one again, or its followers would wait for ever.
            let (mut last, mut matched) = (None::<Vec<u8>>, false);
            while !done() {
                wait(&ev, Duration::from_millis(50))?;
                // Only the newest blob matters: skip any older one still queued.
                let mut newest = None;
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive weights: {e}"))? {
                    newest = Some(wire::encode_weights(s.user_header(), s.payload()));
                }
                let now = publisher.matching_status().wait().map(|m| m.matching()).unwrap_or(false);
                if let Some(bytes) = newest {
                    put(bytes.clone())?;
                    last = Some(bytes);
                } else if now
                    && !matched
                    && let Some(bytes) = &last
                {
                    put(bytes.clone())?;
                }
                matched = now;
            }
        }
        keys::DURABLE => {
            // Acknowledgements have no event service either.
            let sub = bus.ack_subscriber()?;
            while !done() {
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive acks: {e}"))? {
                    put(wire::encode_acks(s.payload()))?;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        keys::METRICS => {
            // Metrics have no event service: look 20 times a second.
            let sub = bus.metrics_subscriber()?;
            while !done() {
                while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive metrics: {e}"))? {
                    put(s.payload().encode())?;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        other => bail!("no local reader for key {other}"),
    }
    Ok(())
}
