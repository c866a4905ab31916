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

pub mod certs;
pub mod cli;
pub mod config;
pub mod keys;
/// The go-back-N scheme of the transitions (shared with the followers and the learner).
pub use messages::reliable;

use anyhow::{Result, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use messages::bus::{Bus, Ipc, Topic, deliver, publish_acks, publish_weights, refresh, wait};
use messages::wire::{self, Wire};
use messages::{DurableAck, LeaderBroadcast, LearnerMetricsMsg, RollCommand, TransitionMsg, WeightsHeader, flags};
use reliable::{Ack, AckVerdict, Inbox, Outbox, SeqHeader, Verdict};
use std::collections::{BTreeMap, HashMap, HashSet};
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
    /// Followers run here (flying vehicles, or the simulator's UAVs), their leader on another
    /// host (whose gateway is a `flock` side: the simulator or the leader process creates
    /// the run's services there).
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
    /// Learner side: take transitions put without a number (a third party's, no
    /// attachment); otherwise they are refused and counted.
    pub accept_unnumbered: bool,
}

/// The default `outbox`: 65,536 transitions (at most about 29 MB), over a minute of a 16-follower
/// flock training at full speed.
pub const DEFAULT_OUTBOX: usize = 65_536;

/// What went through the gateway.
#[derive(Debug, Default, Clone, serde::Serialize, serde::Deserialize)]
pub struct GatewayReport {
    /// Stopped by SIGINT or SIGTERM (set by the process, `cli::main`): what went through
    /// until then.
    #[serde(default)]
    pub interrupted: bool,
    /// Messages sent to the network, per key suffix.
    pub sent: BTreeMap<String, u64>,
    /// Messages taken from the network into shared memory, per key suffix.
    pub received: BTreeMap<String, u64>,
    /// Learner side: transitions that found no learner process on this host (counted).
    pub transitions_dropped_no_learner: u64,
    /// Network messages refused (wrong length or protocol version; a transition's attachment
    /// that is no number; a weights blob that is no whole actor of finite parameters; a state
    /// or broadcast of no seed family; an acknowledgement that is none).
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
    /// Learner side: transitions put without a number (no attachment: not a flock
    /// gateway's), refused because the gateway was not given `--accept-unnumbered`.
    #[serde(default)]
    pub transitions_unnumbered_refused: Option<u64>,
    /// Learner side: numbered transitions the local learner did not take in time (its
    /// buffer stayed full): not acknowledged, so the flock host put them again.
    #[serde(default)]
    pub transitions_rewound: Option<u64>,
    /// Flock side: acknowledgements that claimed transitions never numbered (forged): of
    /// this gateway's sender number (`learner/ack`), and records for this host's followers
    /// (`learner/durable`) beyond what they sent through it. Refused, nothing forgotten.
    #[serde(default)]
    pub acks_refused: Option<u64>,
    /// Messages put again that are no traffic (the newest weights blob every
    /// [`PUT_AGAIN_EVERY`], the final state and broadcast until the gateway ends), per key
    /// suffix: what a reader lost under congestion (every publisher drops rather than
    /// blocks) it gets again.
    #[serde(default)]
    pub put_again: BTreeMap<String, u64>,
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
    /// Transitions without a number, refused (no `--accept-unnumbered`).
    unnumbered_refused: AtomicU64,
    /// Numbered transitions the local learner did not take (see `Inbox::rewind`).
    rewound: AtomicU64,
    /// Messages put again (not traffic), per key suffix.
    put_again: Mutex<BTreeMap<String, u64>>,
    /// Flock side: acknowledgement records for this host's followers claiming numbers they
    /// never gave (forged), left out.
    acks_refused: AtomicU64,
}

/// Messages from the network waiting to be written locally, at most (bounded memory: the
/// small messages are 72-112 bytes; weights keep only the newest blob).
const NETWORK_QUEUE: usize = 65_536;

impl Counters {
    fn count(&self, map: &Mutex<BTreeMap<String, u64>>, key: &str, start: Instant) {
        Self::tally(map, key);
        self.last_traffic_ms.store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    /// Counts a message without taking it for traffic (the run's end does not wait for it).
    fn tally(map: &Mutex<BTreeMap<String, u64>>, key: &str) {
        if let Ok(mut m) = map.lock() {
            *m.entry(key.to_string()).or_default() += 1;
        }
    }
}

/// Whether a message from the network of `topic` that was written locally is traffic the
/// end of the run waits for (the gateway exits once the final state passed and nothing moved
/// for `idle_exit`). After the final state only what can still matter is: the flock host's
/// transitions sent again, the learner's weights and its acknowledgements for this host's
/// followers. States, broadcasts, commands and metrics then go to nobody who flies, and a peer
/// putting them without end would keep the gateway from ever exiting.
fn traffic_for_the_end(topic: Topic, after_the_final_state: bool) -> bool {
    !after_the_final_state || matches!(topic, Topic::Transition | Topic::Weights | Topic::Ack)
}

impl Side {
    /// The topics this side takes from the network into shared memory.
    fn from_network(self) -> &'static [Topic] {
        match self {
            Side::Flock => &[Topic::Weights, Topic::Metrics, Topic::Ack, Topic::Command],
            Side::Learner => &[Topic::State, Topic::Transition],
            // The states too: a follower in one plane (SPEC-FLOCK.md) sees its neighbours,
            // and a simulated follower on this host its own state.
            Side::Followers => &[Topic::Broadcast, Topic::State],
        }
    }

    /// The topics this side sends from shared memory to the network (besides the flock
    /// side's transitions, which go through the outbox).
    fn to_network(self) -> &'static [Topic] {
        match self {
            Side::Flock => &[Topic::State, Topic::Broadcast],
            Side::Learner => &[Topic::Weights, Topic::Metrics, Topic::Ack],
            Side::Followers => &[Topic::Command],
        }
    }
}

/// What the gateway's threads share.
struct Shared {
    c: Counters,
    /// The learner side's order of each flock host's numbered transitions.
    inbox: Mutex<Inbox>,
    /// The newest weights blob from the network that is a whole actor (older ones are worth
    /// nothing once it is here), decoded.
    newest_weights: Mutex<Option<(WeightsHeader, Vec<f32>)>>,
    /// Flock side: transitions until the learner host has them.
    outbox: SharedOutbox,
    /// Flock side: transitions the learner host acknowledged.
    acked: AtomicU64,
    /// Learner side: whether a transition without a number is taken (`--accept-unnumbered`).
    accept_unnumbered: bool,
    /// Flock side: the follower processes of this host (the senders of the transitions it
    /// sent); only their records of the learner's acknowledgements are written for them.
    /// With the next number each one gave (what the learner can have taken of it at most).
    local_senders: Mutex<HashMap<u64, u64>>,
    /// Learner side: the run's followers (a transition of any other id is refused).
    followers: usize,
    /// Learner side: when each sender's numbered transitions last came or were written (only
    /// senders heard lately are acknowledged every 200 ms).
    heard: Mutex<HashMap<u64, Instant>>,
    /// Learner side: every sender of numbered transitions before the run's final state
    /// (after it, no other is taken).
    senders: Mutex<HashSet<u64>>,
    start: Instant,
}

impl Shared {
    fn done(&self, stop: &AtomicBool) -> bool {
        stop.load(Ordering::Relaxed) || self.c.stop.load(Ordering::Relaxed)
    }

    fn count(&self, map: &Mutex<BTreeMap<String, u64>>, key: &str) {
        self.c.count(map, key, self.start);
    }

    fn touch(&self) {
        self.c.last_traffic_ms.store(self.start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }
}

type Threads = Vec<std::thread::JoinHandle<Result<()>>>;

/// Runs until the run is over (see `idle_exit`) or `stop` is set.
pub fn run(o: &GatewayOptions, stop: Arc<AtomicBool>) -> Result<GatewayReport> {
    messages::bus::check_run_id(&o.run_id)?;
    let session =
        zenoh::open(o.zenoh.to_config()?).wait().map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    let keys = keys::Keys::new(&o.run_id);
    let g = Arc::new(Shared {
        c: Counters::default(),
        inbox: Mutex::new(Inbox::default()),
        newest_weights: Mutex::new(None),
        outbox: (Mutex::new(Outbox::new(reliable::new_sender_id(), o.outbox.max(1))), Condvar::new()),
        acked: AtomicU64::new(0),
        accept_unnumbered: o.accept_unnumbered,
        local_senders: Mutex::new(HashMap::new()),
        followers: o.followers,
        heard: Mutex::new(HashMap::new()),
        senders: Mutex::new(HashSet::new()),
        start: Instant::now(),
    });
    let mut threads = Threads::new();
    // Network -> shared memory: one subscriber per key, one thread that writes locally.
    let (tx, rx) = sync_channel::<Incoming>(NETWORK_QUEUE);
    let subscribers = subscribe_network(&session, &keys, o.side, tx, &g)?;
    // On the learner side the local writer creates the run's services (and holds them while
    // it runs); everyone else waits for them.
    let (ready_tx, ready_rx) = sync_channel::<Result<(), String>>(1);
    {
        let (run, side, followers, g, stop) = (o.run_id.clone(), o.side, o.followers, g.clone(), stop.clone());
        threads.push(std::thread::spawn(move || {
            let w = LocalWriter::open(&run, side, followers, ready_tx)?;
            w.run(rx, &g, &stop)
        }));
    }
    // A stop while waiting ends the wait: what went through (nothing) is the report; the
    // writer still waiting for the services ends by itself (it sees the stop).
    loop {
        match ready_rx.recv_timeout(Duration::from_millis(50)) {
            Ok(Ok(())) => break,
            Ok(Err(e)) => bail!("{e}"),
            Err(RecvTimeoutError::Timeout) if stop.load(Ordering::Relaxed) => {
                drop(subscribers);
                let _ = session.close().wait();
                return Ok(report(o.side, &g));
            }
            Err(RecvTimeoutError::Timeout) if g.start.elapsed() < o.timeout => {}
            Err(_) => bail!("the run's services did not come up within {:?}", o.timeout),
        }
    }
    spawn_senders(&session, &keys, o, &g, &stop, &mut threads)?;
    // Acknowledgements of transitions: the learner side says what it wrote and what it
    // misses; the flock side forgets the one and sends the other again.
    let ack_pub = match o.side {
        Side::Learner => Some(
            session
                .declare_publisher(keys.of(keys::TRANSIT_ACK))
                .congestion_control(CongestionControl::Drop)
                .wait()
                .map_err(|e| anyhow::anyhow!("cannot publish {}: {e}", keys.of(keys::TRANSIT_ACK)))?,
        ),
        Side::Flock | Side::Followers => None,
    };
    let _ack_sub = match o.side {
        Side::Flock => Some(subscribe_transit_acks(&session, &keys, &g)?),
        Side::Learner | Side::Followers => None,
    };
    wait_until_over(o, &g, &stop, ack_pub.as_ref(), &threads)?;
    g.c.stop.store(true, Ordering::Relaxed);
    drop(subscribers);
    let first_error = join(threads);
    let _ = session.close().wait();
    if let Some(e) = first_error {
        return Err(e);
    }
    Ok(report(o.side, &g))
}

/// One subscriber per topic this side takes from the network. Their callbacks never block
/// Zenoh's receiving thread (a stalled link is closed and what it carried is lost): the
/// bounded queue takes each message, or it is counted as dropped.
fn subscribe_network(
    session: &zenoh::Session,
    keys: &keys::Keys,
    side: Side,
    tx: SyncSender<Incoming>,
    g: &Arc<Shared>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let mut subscribers = Vec::new();
    for &topic in side.from_network() {
        let (tx, g) = (tx.clone(), g.clone());
        let s = session
            .declare_subscriber(keys.topic(topic))
            .callback(move |sample| {
                let mut bytes = sample.payload().to_bytes().into_owned();
                if topic == Topic::Weights {
                    // Only a blob a follower could fly takes the slot: garbage put after the
                    // learner's newest blob must not replace it before the writer took it (a
                    // deterministic follower waits for every version).
                    let Some(blob) = flyable_weights(&bytes) else {
                        g.c.refused.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if let Ok(mut s) = g.newest_weights.lock() {
                        *s = Some(blob);
                    }
                    bytes = Vec::new(); // a wake-up: the writer takes the slot
                }
                // A numbered transition is taken only in its turn (a resend fills any gap);
                // one without a number (a third party's) only where the learner's host
                // opted in (`--accept-unnumbered`), as it comes.
                let attachment = sample.attachment().map(|a| a.to_bytes());
                let Ok(seq) = transition_number(attachment.as_deref()) else {
                    g.c.refused.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                if topic == Topic::Transition {
                    if seq.is_none() && !g.accept_unnumbered {
                        g.c.unnumbered_refused.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    // Refused before the inbox: garbage neither starts a sender of its own
                    // (each one acknowledged) nor takes room in the learner's buffer.
                    if transition_of_a_run(&bytes, g.followers).is_none() {
                        g.c.refused.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    if let Some(h) = &seq {
                        // After the run's final state no flock gateway starts numbering: a
                        // sender first heard of then is no part of the run (and a stream of
                        // them would keep the learner from ever finding the run quiet).
                        if let Ok(mut senders) = g.senders.lock() {
                            if !g.c.shutdown_seen.load(Ordering::Relaxed) {
                                senders.insert(h.sender);
                            } else if !senders.contains(&h.sender) {
                                g.c.refused.fetch_add(1, Ordering::Relaxed);
                                return;
                            }
                        }
                        if let Ok(mut heard) = g.heard.lock() {
                            heard.insert(h.sender, Instant::now());
                        }
                    }
                }
                let Ok(mut inbox) = g.inbox.lock() else { return };
                if let Some(h) = &seq
                    && inbox.offer(h) != Verdict::Take
                {
                    return;
                }
                g.c.in_flight.fetch_add(1, Ordering::SeqCst);
                let seq = seq.map(|h| (h, inbox.epoch(h.sender)));
                if tx.try_send(Incoming { topic, bytes, seq }).is_err() {
                    g.c.in_flight.fetch_sub(1, Ordering::SeqCst);
                    if let Some((h, _)) = &seq {
                        inbox.untake(h); // wanted again: the sender resends it
                    } else if topic != Topic::Weights {
                        g.c.queue_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e}", keys.topic(topic)))?;
        subscribers.push(s);
    }
    Ok(subscribers)
}

/// A Zenoh attachment that is not a transition's number (PROTOCOL.md: refused, counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadAttachment;

/// The number a transition from the network travels with: none without an attachment (a
/// third party's, taken as it comes), else its [`SeqHeader`]. Refused: any other length,
/// `floor > seq`, and `seq` u64::MAX (no sender counts that far, and the inbox's `seq + 1`
/// would wrap).
pub fn transition_number(attachment: Option<&[u8]>) -> Result<Option<SeqHeader>, BadAttachment> {
    match attachment {
        None => Ok(None),
        Some(b) => match SeqHeader::decode(b) {
            Some(h) if h.seq < u64::MAX => Ok(Some(h)),
            _ => Err(BadAttachment),
        },
    }
}

/// Whether a tick is of a seed family runs fly (training or test episodes).
fn known_family(t: &messages::Tick) -> bool {
    t.family == messages::FAMILY_TRAIN || t.family == messages::FAMILY_TEST
}

/// A transition from the network, if it is one a follower of a run of `followers` could
/// have made: decodable (this protocol), an observation's width (6, or 6 + 5 k up to 46),
/// finite numbers, an action in [-1, 1], a follower id 1..=followers, a seed family runs fly,
/// and numbers a follower process gives (none, or `seq` below u64::MAX and `floor <= seq`).
/// Whether its values are within the world's reach is the learner's to say.
pub fn transition_of_a_run(bytes: &[u8], followers: usize) -> Option<TransitionMsg> {
    let t = TransitionMsg::decode(bytes).ok()?;
    let (z, z_next) = (t.observation()?, t.next_observation()?);
    let observation = z.len() >= 6 && (z.len() - 6).is_multiple_of(5);
    let finite = z.iter().chain(z_next).all(|v| v.is_finite()) && t.reward.is_finite();
    let numbers = t.sender == 0 || (t.seq < u64::MAX && t.floor <= t.seq);
    let ok = observation
        && finite
        && (-1.0..=1.0).contains(&t.action)
        && (1..=followers).contains(&(t.follower as usize))
        && known_family(&t.tick)
        && numbers;
    ok.then_some(t)
}

/// A state slice from the network, if it is one a run could have sent: decodable, and of a
/// seed family runs fly (a leader or follower refuses any other, and the shutdown flag of
/// one must not end a learner's run).
pub fn states_of_a_run(bytes: &[u8]) -> Option<Vec<messages::UavState>> {
    wire::decode_states(bytes).ok().filter(|s| s.iter().all(|u| known_family(&u.tick)))
}

/// The records of the learner's acknowledgements that are for follower processes of this
/// host (`senders`: those whose transitions it sent, with the next number each gave). A slice
/// of anyone else's, put after the learner's, would push the learner's out of the followers'
/// two-slice buffer: they would send again, and end the run unsure of what the learner took.
/// A record of a follower here that claims more than it numbered (a forgery: no learner took
/// what never passed this gateway) is left out and counted (the second value).
pub fn acks_for(mut acks: Vec<DurableAck>, senders: &HashMap<u64, u64>) -> (Vec<DurableAck>, u64) {
    let mut forged = 0;
    acks.retain(|a| match senders.get(&a.sender) {
        None => false,
        Some(&next) => {
            let plausible = a.durable <= next && a.taken <= next && a.expected <= next;
            forged += u64::from(!plausible);
            plausible
        }
    });
    (acks, forged)
}

/// A weights blob from the network that is a whole actor, decoded: this protocol, a shape
/// its layout hash confirms, of an observation's inputs and one output, one finite parameter
/// per weight and bias of it. Anything else (a follower would refuse it, or fly NaN) is None.
pub fn flyable_weights(bytes: &[u8]) -> Option<(WeightsHeader, Vec<f32>)> {
    let (h, params) = wire::decode_weights(bytes).ok()?;
    let spec = messages::weights::spec_of(&h).ok()?;
    let (inputs, outputs) = (spec.sizes[0], spec.sizes[spec.sizes.len() - 1]);
    // An observation of a run is 6 values, or 6 + 5 k (k <= 8) in one plane; the action is one.
    let observation = (6..=messages::MAX_OBSERVATION).contains(&inputs) && (inputs - 6).is_multiple_of(5);
    let whole = params.len() == spec.num_params() && params.iter().all(|v| v.is_finite());
    (observation && outputs == 1 && whole).then_some((h, params))
}

/// Shared memory -> network: a thread per local topic, each asleep on its event; on the
/// flock side the transitions go through the outbox (one thread fills it from shared
/// memory and never blocks, one puts them and may wait on the network).
fn spawn_senders(
    session: &zenoh::Session,
    keys: &keys::Keys,
    o: &GatewayOptions,
    g: &Arc<Shared>,
    stop: &Arc<AtomicBool>,
    threads: &mut Threads,
) -> Result<()> {
    let publisher = |topic: Topic| {
        session
            .declare_publisher(keys.topic(topic))
            .congestion_control(congestion_control(topic))
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot publish {}: {e}", keys.topic(topic)))
    };
    if o.side == Side::Flock {
        let p = publisher(Topic::Transition)?;
        let (run, g2, stop2) = (o.run_id.clone(), g.clone(), stop.clone());
        threads.push(std::thread::spawn(move || unless_stopping(fill_outbox(&run, &g2, &stop2), &g2, &stop2)));
        let (g2, stop2) = (g.clone(), stop.clone());
        threads.push(std::thread::spawn(move || unless_stopping(send_outbox(p, &g2, &stop2), &g2, &stop2)));
    }
    for &topic in o.side.to_network() {
        let p = publisher(topic)?;
        let (run, g, stop) = (o.run_id.clone(), g.clone(), stop.clone());
        threads.push(std::thread::spawn(move || unless_stopping(read_local(&run, topic, p, &g, &stop), &g, &stop)));
    }
    Ok(())
}

/// What a reader that cannot keep up gets on each channel: never a blocked writer. Zenoh's
/// `Block` waits while any one reader's link queue is full (a slow or hostile peer stalls
/// every process of the run behind the gateway) and closes that link after 5 s, taking what
/// it carried; `Drop` drops for that reader alone, after 1 ms. What is dropped is made good:
/// - transitions: the go-back-N of the outbox puts again whatever was not acknowledged;
/// - weights: superseded by the next blob, and the newest put again every
///   [`PUT_AGAIN_EVERY`] (a deterministic follower waits for one exact version);
/// - states and broadcasts: superseded at the next step; the final one (which ends the run
///   on the other host) put again until the gateway ends;
/// - commands: a missed one is a step the simulator counts as missed (its command timeout);
/// - acknowledgements (both kinds) and metrics: sent again every 50-200 ms anyway.
fn congestion_control(topic: Topic) -> CongestionControl {
    match topic {
        Topic::Transition | Topic::Weights | Topic::State | Topic::Broadcast => CongestionControl::Drop,
        Topic::Command | Topic::Ack | Topic::Metrics => CongestionControl::Drop,
    }
}

/// How often the newest weights blob (and a final state or broadcast) is put again while
/// nothing newer came: the longest a reader that lost one under congestion waits for it.
pub const PUT_AGAIN_EVERY: Duration = Duration::from_millis(500);

/// A sender's end: an error once the gateway is stopping is the stop's, not the run's (a
/// stop just after the start ends the local writer, and the services it made go with it,
/// before a sender may have opened its port: "does not exist").
fn unless_stopping(r: Result<()>, g: &Shared, stop: &AtomicBool) -> Result<()> {
    if r.is_err() && g.done(stop) { Ok(()) } else { r }
}

/// Flock side: the learner host's acknowledgements of what it wrote for its learner.
fn subscribe_transit_acks(
    session: &zenoh::Session,
    keys: &keys::Keys,
    g: &Arc<Shared>,
) -> Result<zenoh::pubsub::Subscriber<()>> {
    let g = g.clone();
    session
        .declare_subscriber(keys.of(keys::TRANSIT_ACK))
        .callback(move |s| {
            let Some(a) = Ack::decode(&s.payload().to_bytes()) else {
                g.c.refused.fetch_add(1, Ordering::Relaxed);
                return;
            };
            let Ok(mut o) = g.outbox.0.lock() else { return };
            match o.ack(&a, Instant::now()) {
                AckVerdict::Taken => {
                    g.acked.fetch_max(a.taken, Ordering::SeqCst);
                    g.outbox.1.notify_one();
                }
                AckVerdict::Refused => {}
                AckVerdict::NotMine => {}
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e}", keys.of(keys::TRANSIT_ACK)))
}

/// Until the run is over: the final state passed and nothing moved for a while (and, on
/// the flock side, every transition sent was acknowledged, or long enough went by), a stop
/// request, or a thread that ended. The learner side acknowledges meanwhile.
fn wait_until_over(
    o: &GatewayOptions,
    g: &Shared,
    stop: &AtomicBool,
    ack_pub: Option<&zenoh::pubsub::Publisher<'_>>,
    threads: &Threads,
) -> Result<()> {
    let mut tick = 0u64;
    loop {
        std::thread::sleep(Duration::from_millis(50));
        tick += 1;
        // Every 200 ms what was written; at once (within 50 ms) what is missing.
        if let Some(p) = ack_pub {
            let mut acks = g.inbox.lock().map(|mut i| i.acks(tick.is_multiple_of(4))).unwrap_or_default();
            // Only senders heard lately (ACK_SENDERS_HEARD_WITHIN): a peer that made up a
            // sender per put would otherwise have each one acknowledged 5 times a second for
            // ever, thousands of puts a second after a minute.
            if let Ok(mut heard) = g.heard.lock() {
                heard.retain(|_, at| at.elapsed() < ACK_SENDERS_HEARD_WITHIN);
                acks.retain(|a| heard.contains_key(&a.sender));
            }
            for a in acks {
                p.put(a.encode().to_vec()).wait().map_err(|e| anyhow::anyhow!("put ack: {e}"))?;
            }
        }
        let idle = idle_ms(g.start.elapsed().as_millis() as u64, g.c.last_traffic_ms.load(Ordering::Relaxed));
        let settled = o.side != Side::Flock
            || g.outbox.0.lock().map(|o| o.is_empty()).unwrap_or(true)
            || idle > 3 * o.idle_exit.as_millis() as u64;
        let over = g.c.shutdown_seen.load(Ordering::Relaxed)
            && idle > o.idle_exit.as_millis() as u64
            && g.c.in_flight.load(Ordering::SeqCst) == 0
            && settled;
        if stop.load(Ordering::Relaxed) || over || threads.iter().any(|t| t.is_finished()) {
            return Ok(());
        }
    }
}

/// The learner side acknowledges a sender every 200 ms while its transitions came or were
/// written within this (15 acknowledgements after the last; a sender that still misses an
/// answer puts its outstanding transitions again, at most 8 s later, and is heard again).
const ACK_SENDERS_HEARD_WITHIN: Duration = Duration::from_secs(3);

/// Milliseconds since the last traffic. Another thread may store a `last` later than the
/// `now` read just before it: that is no traffic for 0 ms, not a wrap to 584 million years
/// (which took the run for over, and its outbox for settled).
fn idle_ms(now: u64, last: u64) -> u64 {
    now.saturating_sub(last)
}

/// Joins every thread; the first error (or panic) wins.
fn join(threads: Threads) -> Option<anyhow::Error> {
    let mut first_error = None;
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
    first_error
}

fn report(side: Side, g: &Shared) -> GatewayReport {
    let c = &g.c;
    let sent = c.sent.lock().map(|m| m.clone()).unwrap_or_default();
    let received = c.received.lock().map(|m| m.clone()).unwrap_or_default();
    let (flock, learner) = (side == Side::Flock, side == Side::Learner);
    let (held, resent, full) =
        g.outbox.0.lock().map(|o| (o.len() as u64, o.resent, o.dropped_full)).unwrap_or_default();
    GatewayReport {
        transitions_acked: flock.then(|| g.acked.load(Ordering::SeqCst)),
        transitions_lost_in_transit: flock.then_some(held),
        transitions_resent: flock.then_some(resent),
        transitions_dropped_outbox_full: flock.then_some(full),
        transitions_duplicate: learner.then(|| g.inbox.lock().map(|i| i.duplicates).unwrap_or(0)),
        transitions_out_of_order: learner.then(|| g.inbox.lock().map(|i| i.out_of_order).unwrap_or(0)),
        transitions_unnumbered_refused: learner.then(|| c.unnumbered_refused.load(Ordering::Relaxed)),
        transitions_rewound: learner.then(|| c.rewound.load(Ordering::Relaxed)),
        acks_refused: flock
            .then(|| g.outbox.0.lock().map(|o| o.acks_refused).unwrap_or(0) + c.acks_refused.load(Ordering::Relaxed)),
        put_again: c.put_again.lock().map(|m| m.clone()).unwrap_or_default(),
        interrupted: false,
        sent,
        received,
        transitions_dropped_no_learner: c.dropped.load(Ordering::Relaxed),
        refused: c.refused.load(Ordering::Relaxed),
        network_queue_full: c.queue_full.load(Ordering::Relaxed),
    }
}

/// A message from the network on its way into shared memory.
struct Incoming {
    topic: Topic,
    bytes: Vec<u8>,
    /// A numbered transition's attachment, and its sender's epoch when it was taken.
    seq: Option<(SeqHeader, u64)>,
}

/// The outbox and the condition its sender sleeps on.
type SharedOutbox = (Mutex<Outbox>, Condvar);

/// Flock side: the followers' transitions from shared memory into the outbox. Never waits
/// for the network: followers keep flying while the link is down.
fn fill_outbox(run: &str, g: &Shared, stop: &AtomicBool) -> Result<()> {
    let bus = Bus::new(run)?;
    let sub = bus.transition_subscriber()?;
    let ev = bus.listener(Topic::Transition)?;
    while !g.done(stop) {
        wait(&ev, Duration::from_millis(50))?;
        let mut took = false;
        while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive transitions: {e}"))? {
            let t = s.payload();
            if t.sender != 0
                && let Ok(mut senders) = g.local_senders.lock()
            {
                let next = senders.entry(t.sender).or_default();
                *next = (*next).max(t.seq.saturating_add(1));
            }
            let bytes = s.payload().encode();
            g.outbox.0.lock().map_err(|_| anyhow::anyhow!("the outbox lock was poisoned"))?.push(bytes);
            took = true;
        }
        if took {
            g.outbox.1.notify_one();
            g.touch();
        }
    }
    Ok(())
}

/// Flock side: puts the outbox's transitions, each with its number, while a learner host
/// listens; sends again what the learner host misses or leaves unacknowledged.
fn send_outbox(publisher: zenoh::pubsub::Publisher<'static>, g: &Shared, stop: &AtomicBool) -> Result<()> {
    let poisoned = || anyhow::anyhow!("the outbox lock was poisoned");
    let name = Topic::Transition.name();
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
            .map_err(|e| anyhow::anyhow!("cannot watch the subscribers of {name}: {e}"))?
    };
    learner.fetch_or(publisher.matching_status().wait().map(|m| m.matching()).unwrap_or(false), Ordering::SeqCst);
    while !g.done(stop) {
        let batch = {
            let mut o = g.outbox.0.lock().map_err(|_| poisoned())?;
            let now = Instant::now();
            o.resend_if_stalled(now);
            let batch = o.to_put(256, now);
            if batch.is_empty() {
                drop(g.outbox.1.wait_timeout(o, Duration::from_millis(50)).map_err(|_| poisoned())?);
                continue;
            }
            batch
        };
        // Nobody to put to: keep them (the outbox is bounded) and look again shortly.
        if !learner.load(Ordering::SeqCst) {
            g.outbox.0.lock().map_err(|_| poisoned())?.unput(batch[0].0.seq);
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        for (h, bytes) in batch {
            publisher
                .put(bytes)
                .attachment(h.encode().to_vec())
                .wait()
                .map_err(|e| anyhow::anyhow!("put {name}: {e}"))?;
            if h.seq >= first_unput {
                first_unput = h.seq + 1;
                g.count(&g.c.sent, name);
            } else {
                g.touch();
            }
        }
    }
    Ok(())
}

/// Writes what the network brings into the local services, each publisher opened when its
/// side needs it (some only when the first message comes: their size is in it).
struct LocalWriter {
    bus: Bus,
    /// Learner and followers sides: the run's services, created here.
    ports: Option<messages::bus::SimulatorPorts>,
    /// With `ports`: the run's UAVs (followers + 1), the longest state slice they hold.
    uavs: usize,
    /// Opened lazily: the publisher needs the blob's length.
    weights: Option<(usize, Publisher<Ipc, [f32], WeightsHeader>)>,
    /// The blob written last (the same one put again is not written twice).
    last_weights: Option<(WeightsHeader, Vec<f32>)>,
    weights_ev: Notifier<Ipc>,
    metrics: Option<Publisher<Ipc, LearnerMetricsMsg, ()>>,
    /// Opened when the first slice comes (its length is the number of followers).
    durable: Option<(usize, Publisher<Ipc, [DurableAck], ()>)>,
    transitions: Option<Publisher<Ipc, TransitionMsg, ()>>,
    transition_ev: Notifier<Ipc>,
    /// Opened when the first one comes (only a formation's followers' host sends them).
    command: Option<(Publisher<Ipc, RollCommand, ()>, Notifier<Ipc>)>,
    broadcast: Option<(Publisher<Ipc, LeaderBroadcast, ()>, Notifier<Ipc>)>,
    /// Whether the local learner is taken to be alive (see `deliver`).
    patient: bool,
}

impl LocalWriter {
    /// Creates (learner, followers side) or waits for (flock side) the run's services and
    /// says so on `ready`.
    fn open(run: &str, side: Side, followers: usize, ready: SyncSender<Result<(), String>>) -> Result<LocalWriter> {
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
        Ok(LocalWriter {
            weights_ev: bus.notifier(Topic::Weights)?,
            metrics: if side == Side::Flock { Some(bus.metrics_publisher()?) } else { None },
            transitions: if side == Side::Learner { Some(bus.transition_publisher()?) } else { None },
            transition_ev: bus.notifier(Topic::Transition)?,
            broadcast: if side == Side::Followers {
                Some((bus.broadcast_publisher()?, bus.notifier(Topic::Broadcast)?))
            } else {
                None
            },
            weights: None,
            last_weights: None,
            durable: None,
            command: None,
            ports,
            uavs: followers + 1,
            bus,
            patient: true,
        })
    }

    fn run(mut self, rx: Receiver<Incoming>, g: &Shared, stop: &AtomicBool) -> Result<()> {
        let mut refreshed = Instant::now();
        while !g.done(stop) {
            // A follower that subscribed since the last blob gets it (history 1) only once the
            // publisher looks at its connections again: every 50 ms, however busy the queue
            // (a flood of messages from the network never leaves it idle).
            if refreshed.elapsed() >= Duration::from_millis(50) {
                refreshed = Instant::now();
                if let Some((_, p)) = &self.weights {
                    refresh(p)?;
                }
                // A blob whose wake-up found the queue full still waits in the slot.
                if let Written::Yes = self.write_weights(g)? {
                    g.count(&g.c.received, Topic::Weights.name());
                }
            }
            let m = match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let topic = m.topic;
            // (Before the write: the final state itself is traffic.)
            let traffic = traffic_for_the_end(topic, g.c.shutdown_seen.load(Ordering::Relaxed));
            match self.write(m, g)? {
                Written::Yes if traffic => g.count(&g.c.received, topic.name()),
                Written::Yes => Counters::tally(&g.c.received, topic.name()),
                Written::Refused => {
                    g.c.refused.fetch_add(1, Ordering::Relaxed);
                }
                Written::Stale => {}
            }
            g.c.in_flight.fetch_sub(1, Ordering::SeqCst);
        }
        Ok(())
    }

    /// One message into its local service.
    fn write(&mut self, m: Incoming, g: &Shared) -> Result<Written> {
        let bytes = &m.bytes;
        Ok(match m.topic {
            Topic::Weights => self.write_weights(g)?,
            Topic::Ack => {
                let Ok(acks) = wire::decode_acks(bytes) else { return Ok(Written::Refused) };
                let Ok(senders) = g.local_senders.lock() else { return Ok(Written::Stale) };
                let (acks, forged) = acks_for(acks, &senders);
                drop(senders);
                g.c.acks_refused.fetch_add(forged, Ordering::Relaxed);
                if acks.is_empty() {
                    return Ok(Written::Stale);
                }
                if self.durable.as_ref().is_none_or(|(n, _)| *n < acks.len()) {
                    self.durable = Some((acks.len(), self.bus.ack_publisher(acks.len())?));
                }
                let (_, p) = self.durable.as_ref().expect("opened above");
                publish_acks(p, &acks)?;
                Written::Yes
            }
            Topic::Metrics => {
                let Ok(msg) = LearnerMetricsMsg::decode(bytes) else { return Ok(Written::Refused) };
                if let Some(p) = &self.metrics {
                    p.send_copy(msg).map_err(|e| anyhow::anyhow!("send metrics: {e}"))?;
                }
                Written::Yes
            }
            Topic::Transition => self.write_transition(bytes, m.seq, g)?,
            Topic::State => {
                let Some(s) = states_of_a_run(bytes) else { return Ok(Written::Refused) };
                if s.first().is_some_and(|u| u.tick.flags & flags::SHUTDOWN != 0) {
                    g.c.shutdown_seen.store(true, Ordering::Relaxed);
                }
                if let Some(p) = &self.ports {
                    // A decodable slice of more UAVs than the services here were made for
                    // would fail the loan (and stop this writer): refused and counted.
                    if s.len() > self.uavs {
                        return Ok(Written::Refused);
                    }
                    let sample = p.state.loan_slice_uninit(s.len()).map_err(|e| anyhow::anyhow!("loan states: {e}"))?;
                    sample.write_from_fn(|i| s[i]).send().map_err(|e| anyhow::anyhow!("send states: {e}"))?;
                    p.state_ev.notify().map_err(|e| anyhow::anyhow!("notify states: {e}"))?;
                }
                Written::Yes
            }
            Topic::Broadcast => {
                let Ok(b) = LeaderBroadcast::decode(bytes) else { return Ok(Written::Refused) };
                if !known_family(&b.tick) {
                    return Ok(Written::Refused);
                }
                if b.tick.flags & flags::SHUTDOWN != 0 {
                    g.c.shutdown_seen.store(true, Ordering::Relaxed);
                }
                if let Some((p, ev)) = &self.broadcast {
                    refresh(p)?;
                    messages::bus::send(p, ev, b)?;
                }
                Written::Yes
            }
            Topic::Command => {
                let Ok(msg) = RollCommand::decode(bytes) else { return Ok(Written::Refused) };
                if self.command.is_none() {
                    self.command = Some((self.bus.command_publisher()?, self.bus.notifier(Topic::Command)?));
                }
                let (p, ev) = self.command.as_ref().expect("opened above");
                messages::bus::send(p, ev, msg)?;
                Written::Yes
            }
        })
    }

    /// The newest weights blob from the network, if one waits in the slot and it is not the
    /// one written last (the learner host puts its newest again every [`PUT_AGAIN_EVERY`]).
    fn write_weights(&mut self, g: &Shared) -> Result<Written> {
        // Taken already (by an earlier wake-up, or the writer's own look): nothing to write.
        let Some((h, params)) = g.newest_weights.lock().ok().and_then(|mut s| s.take()) else {
            return Ok(Written::Stale);
        };
        if self.last_weights.as_ref().is_some_and(|(lh, lp)| *lh == h && *lp == params) {
            return Ok(Written::Stale);
        }
        if self.weights.as_ref().is_none_or(|(n, _)| *n != params.len()) {
            self.weights = Some((params.len(), self.bus.weights_publisher(params.len())?));
        }
        let (_, p) = self.weights.as_ref().expect("opened above");
        publish_weights(p, &self.weights_ev, h, &params)?;
        self.last_weights = Some((h, params));
        Ok(Written::Yes)
    }

    /// A transition for the local learner, with backpressure while it lives.
    fn write_transition(&mut self, bytes: &[u8], seq: Option<(SeqHeader, u64)>, g: &Shared) -> Result<Written> {
        let (Some(p), Ok(t)) = (&self.transitions, TransitionMsg::decode(bytes)) else {
            // (Checked before the inbox: no side without a learner's port takes transitions.)
            if let Some((h, _)) = seq
                && let Ok(mut i) = g.inbox.lock()
            {
                i.written(&h, false);
            }
            return Ok(Written::Refused);
        };
        let Some((h, epoch)) = seq else {
            // A third party's (`--accept-unnumbered`): nobody puts it again.
            if !deliver(p, &self.transition_ev, t, &mut self.patient)? {
                g.c.dropped.fetch_add(1, Ordering::Relaxed);
            }
            return Ok(Written::Yes);
        };
        // Taken before a rewind: the sender puts it again, in its turn.
        if g.inbox.lock().is_ok_and(|i| i.epoch(h.sender) != epoch) {
            return Ok(Written::Stale);
        }
        let ok = deliver(p, &self.transition_ev, t, &mut self.patient)?;
        if let Ok(mut i) = g.inbox.lock() {
            if ok {
                i.written(&h, true);
            } else {
                // The learner's buffer stayed full: nothing of it is processed, so the flock
                // host forgets none and puts it again (with what came after it).
                i.rewind(&h);
                g.c.rewound.fetch_add(1, Ordering::Relaxed);
            }
        }
        // Its acknowledgement is news: the sender is acknowledged for a while from now (it
        // waits for it, and has nothing to put again to be heard: what it put was taken).
        if let Ok(mut heard) = g.heard.lock() {
            heard.insert(h.sender, Instant::now());
        }
        Ok(if ok { Written::Yes } else { Written::Stale })
    }
}

/// What became of a message from the network.
enum Written {
    /// In its local service (or read, where the side has no use for it).
    Yes,
    /// Malformed: counted as refused.
    Refused,
    /// An older weights blob already replaced by a newer one; acknowledgements of no
    /// follower on this host.
    Stale,
}

/// The error of a failed receive of `what`.
fn rx<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("receive {what}: {e}")
}

/// One local topic's reader: the next message waiting, encoded for the wire, and whether
/// it is a final one (the simulator's shutdown); None when nothing waits.
type NextLocal = Box<dyn FnMut() -> Result<Option<(Vec<u8>, bool)>>>;

/// The reader of one local topic and the event it sleeps on (None: looked at every 50 ms).
fn local_reader(bus: &Bus, topic: Topic) -> Result<(NextLocal, Option<Listener<Ipc>>)> {
    let shutdown = |t: &messages::Tick| t.flags & flags::SHUTDOWN != 0;
    let next: NextLocal = match topic {
        Topic::State => {
            let sub = bus.state_subscriber()?;
            Box::new(move || {
                Ok(sub.receive().map_err(rx("states"))?.map(|s| {
                    let last = s.payload().first().is_some_and(|u| shutdown(&u.tick));
                    (wire::encode_states(s.payload()), last)
                }))
            })
        }
        Topic::Broadcast => {
            let sub = bus.broadcast_subscriber()?;
            Box::new(move || {
                Ok(sub
                    .receive()
                    .map_err(rx("broadcasts"))?
                    .map(|s| (s.payload().encode(), shutdown(&s.payload().tick))))
            })
        }
        Topic::Command => {
            let sub = bus.command_subscriber()?;
            Box::new(move || Ok(sub.receive().map_err(rx("commands"))?.map(|s| (s.payload().encode(), false))))
        }
        Topic::Weights => {
            let sub = bus.weights_subscriber()?;
            Box::new(move || {
                let s = sub.receive().map_err(rx("weights"))?;
                Ok(s.map(|s| (wire::encode_weights(s.user_header(), s.payload()), false)))
            })
        }
        Topic::Ack => {
            let sub = bus.ack_subscriber()?;
            Box::new(move || Ok(sub.receive().map_err(rx("acks"))?.map(|s| (wire::encode_acks(s.payload()), false))))
        }
        Topic::Metrics => {
            let sub = bus.metrics_subscriber()?;
            Box::new(move || Ok(sub.receive().map_err(rx("metrics"))?.map(|s| (s.payload().encode(), false))))
        }
        Topic::Transition => bail!("transitions go to the network through the outbox"),
    };
    // Acknowledgements and metrics have no event service.
    let ev = match topic {
        Topic::Ack | Topic::Metrics => None,
        _ => Some(bus.listener(topic)?),
    };
    Ok((next, ev))
}

/// The one message of a channel that is put again while nothing newer came: the newest
/// weights blob, a final state or broadcast (see [`congestion_control`]).
struct PutAgain {
    held: Option<Vec<u8>>,
    at: Instant,
}

impl PutAgain {
    fn hold(&mut self, bytes: Vec<u8>) {
        (self.held, self.at) = (Some(bytes), Instant::now());
    }

    /// What to put again now: every [`PUT_AGAIN_EVERY`], or at once with `now`.
    fn due(&mut self, now: bool) -> Option<&[u8]> {
        if !now && self.at.elapsed() < PUT_AGAIN_EVERY {
            return None;
        }
        self.at = Instant::now();
        self.held.as_deref()
    }
}

/// Sends one local topic to the network.
fn read_local(
    run: &str,
    topic: Topic,
    publisher: zenoh::pubsub::Publisher<'static>,
    g: &Shared,
    stop: &AtomicBool,
) -> Result<()> {
    let bus = Bus::new(run)?;
    let (mut next, ev) = local_reader(&bus, topic)?;
    let name = topic.name();
    let put = |bytes: &[u8]| -> Result<()> {
        publisher.put(bytes.to_vec()).wait().map_err(|e| anyhow::anyhow!("put {name}: {e}"))
    };
    let mut again = PutAgain { held: None, at: Instant::now() };
    // Whether a reader of the weights showed at the last look (Zenoh keeps no history: a
    // flock host that connects, or reconnects, gets the newest blob again at once).
    let mut matched = false;
    while !g.done(stop) {
        match &ev {
            Some(ev) => {
                wait(ev, Duration::from_millis(50))?;
            }
            None => std::thread::sleep(Duration::from_millis(50)),
        }
        // Only the newest weights blob matters: any older one still queued is skipped.
        let mut newest = None;
        while let Some((bytes, last)) = next()? {
            if topic == Topic::Weights {
                newest = Some(bytes);
                continue;
            }
            if last && topic == Topic::State {
                g.c.shutdown_seen.store(true, Ordering::Relaxed);
                // The final state goes once the learner host has every transition: a
                // learner that sees it takes the run for over.
                while !g.done(stop) && !g.outbox.0.lock().map(|o| o.is_empty()).unwrap_or(true) {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            put(&bytes)?;
            g.count(&g.c.sent, name);
            if last {
                again.hold(bytes);
            }
        }
        if let Some(bytes) = newest {
            put(&bytes)?;
            g.count(&g.c.sent, name);
            again.hold(bytes);
        }
        let reader_came = topic == Topic::Weights && {
            let now = publisher.matching_status().wait().map(|m| m.matching()).unwrap_or(false);
            std::mem::replace(&mut matched, now) != now && now
        };
        if let Some(bytes) = again.due(reader_came) {
            put(bytes)?;
            Counters::tally(&g.c.put_again, name);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transition_number_is_its_seq_header_and_anything_else_is_refused() {
        let h = SeqHeader { sender: 7, seq: 100, floor: 90 };
        assert_eq!(transition_number(None), Ok(None), "a third party's: taken as it comes");
        assert_eq!(transition_number(Some(&h.encode())), Ok(Some(h)));
        assert_eq!(transition_number(Some(&[])), Err(BadAttachment));
        assert_eq!(transition_number(Some(&h.encode()[..23])), Err(BadAttachment));
        assert_eq!(transition_number(Some(&[h.encode(), h.encode()].concat())), Err(BadAttachment));
        let backwards = SeqHeader { sender: 7, seq: 1, floor: 2 };
        assert_eq!(transition_number(Some(&backwards.encode())), Err(BadAttachment));
        // The last number: refused, or the inbox's expected (seq + 1) would wrap to 0.
        let last = SeqHeader { sender: 7, seq: u64::MAX, floor: u64::MAX };
        assert_eq!(transition_number(Some(&last.encode())), Err(BadAttachment));
        let almost = SeqHeader { sender: 7, seq: u64::MAX - 1, floor: 0 };
        assert_eq!(transition_number(Some(&almost.encode())), Ok(Some(almost)));
    }

    /// What the flock host's gateway takes into the slot its followers' weights come from:
    /// only a whole actor a follower could fly. Garbage put after the learner's blob must
    /// not replace it (a deterministic follower waits for every version), nor NaN reach a
    /// follower (it would fly it).
    #[test]
    fn only_a_whole_actor_of_finite_parameters_is_taken_as_weights() {
        // A blob as PROTOCOL.md writes it: the header (the layout hash of the shape's text)
        // and `extra` parameters more than the shape has, each `value`.
        let blob = |sizes: &[u32], hidden: u32, value: f32, extra: isize| {
            let names = ["relu", "tanh", "identity"];
            let widths: Vec<String> = sizes.iter().map(|w| w.to_string()).collect();
            let text = format!("sizes={};hidden={};output=tanh", widths.join(","), names[hidden as usize]);
            let layout_hash =
                text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
            let mut widths = [0; messages::MAX_LAYER_WIDTHS];
            widths[..sizes.len()].copy_from_slice(sizes);
            let h = WeightsHeader {
                protocol: messages::PROTOCOL_VERSION,
                layers: sizes.len() as u32,
                version: 7,
                layout_hash,
                sigma: 0.1,
                sizes: widths,
                hidden,
                output: 1,
            };
            let n: usize = sizes.windows(2).map(|w| (w[1] * (w[0] + 1)) as usize).sum();
            wire::encode_weights(&h, &vec![value; (n as isize + extra) as usize])
        };
        for (sizes, hidden) in [(&[6, 256, 256, 128, 1][..], 0), (&[6, 32, 1], 1), (&[26, 32, 1], 1)] {
            let (h, params) = flyable_weights(&blob(sizes, hidden, 0.5, 0)).expect("the learner's blob");
            assert_eq!(
                (h.version, h.sizes[0], params.len() * 4 + 72),
                (7, sizes[0], blob(sizes, hidden, 0.5, 0).len())
            );
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                assert_eq!(flyable_weights(&blob(sizes, hidden, bad, 0)), None, "{bad}");
            }
            assert_eq!(flyable_weights(&blob(sizes, hidden, 0.5, -1)), None, "one parameter short");
            assert_eq!(flyable_weights(&blob(sizes, hidden, 0.5, 1)), None, "one too many");
        }
        let mut other_protocol = blob(&[6, 32, 1], 1, 0.5, 0);
        other_protocol[0] = 3;
        assert_eq!(flyable_weights(&other_protocol), None);
        let mut wrong_hash = blob(&[6, 32, 1], 1, 0.5, 0);
        wrong_hash[16] ^= 1;
        assert_eq!(flyable_weights(&wrong_hash), None);
        // No observation's width (6, or 6 + 5 k up to 46), or not one action.
        for sizes in [&[7, 32, 1][..], &[51, 32, 1], &[6, 32, 2]] {
            assert_eq!(flyable_weights(&blob(sizes, 1, 0.5, 0)), None, "{sizes:?}");
        }
        assert_eq!(flyable_weights(&[]), None);
        assert_eq!(flyable_weights(&[0xab; 1000]), None);
    }

    /// What the learner host's gateway lets through to its learner: transitions a follower of
    /// the run could have made. Refused before the inbox: garbage starts no sender (each one
    /// acknowledged) and takes no room in the learner's buffer.
    #[test]
    fn only_transitions_a_follower_of_the_run_could_make_are_taken() {
        let mut good = TransitionMsg {
            tick: messages::Tick {
                protocol: messages::PROTOCOL_VERSION,
                family: messages::FAMILY_TRAIN,
                ..Default::default()
            },
            follower: 2,
            action: -1.0,
            reward: -3.0,
            sender: 9,
            seq: 4,
            floor: 2,
            ..Default::default()
        };
        good.set_observations(&[20.0, 5.0, 0.1, 0.0, 0.05, 0.0], &[19.0, 5.0, 0.1, 0.0, 0.05, 0.0]);
        assert_eq!(transition_of_a_run(&good.encode(), 2), Some(good));
        let wide = {
            let mut t = good;
            t.set_observations(&[0.5; 26], &[0.5; 26]);
            t
        };
        assert_eq!(transition_of_a_run(&wide.encode(), 2), Some(wide), "one plane, 4 neighbour slots");
        let unnumbered = TransitionMsg { sender: 0, seq: u64::MAX, floor: u64::MAX, ..good };
        assert_eq!(transition_of_a_run(&unnumbered.encode(), 2), Some(unnumbered));
        let bad: Vec<(&str, TransitionMsg)> = vec![
            ("another protocol", TransitionMsg { tick: messages::Tick { protocol: 3, ..good.tick }, ..good }),
            ("action 2", TransitionMsg { action: 2.0, ..good }),
            ("action NaN", TransitionMsg { action: f32::NAN, ..good }),
            ("reward -inf", TransitionMsg { reward: f32::NEG_INFINITY, ..good }),
            ("follower 0", TransitionMsg { follower: 0, ..good }),
            ("follower 3 of 2", TransitionMsg { follower: 3, ..good }),
            ("no family", TransitionMsg { tick: messages::Tick { family: 7, ..good.tick }, ..good }),
            ("width 0", TransitionMsg { inputs: 0, ..good }),
            ("width 7", TransitionMsg { inputs: 7, ..good }),
            ("width 47", TransitionMsg { inputs: 47, ..good }),
            ("seq u64::MAX", TransitionMsg { seq: u64::MAX, floor: 0, ..good }),
            ("floor > seq", TransitionMsg { seq: 3, floor: 9, ..good }),
        ];
        for (why, t) in bad {
            assert_eq!(transition_of_a_run(&t.encode(), 2), None, "{why}");
        }
        let mut nan = good;
        nan.z[1] = f32::NAN;
        assert_eq!(transition_of_a_run(&nan.encode(), 2), None, "NaN in z");
        let mut inf = good;
        inf.z_next[0] = f32::INFINITY;
        assert_eq!(transition_of_a_run(&inf.encode(), 2), None, "inf in z'");
        assert_eq!(transition_of_a_run(&good.encode()[..447], 2), None);
        assert_eq!(transition_of_a_run(&[], 2), None);
    }

    /// After the run's final state a peer putting states, broadcasts, commands or metrics
    /// without end (written, they are well-formed) no longer keeps a gateway from exiting;
    /// transitions sent again, weights and acknowledgements still do.
    #[test]
    fn after_the_final_state_only_what_can_still_matter_holds_the_end() {
        for t in Topic::ALL {
            assert!(traffic_for_the_end(t, false), "{t:?}");
        }
        let after: Vec<Topic> = Topic::ALL.into_iter().filter(|&t| traffic_for_the_end(t, true)).collect();
        assert_eq!(after, [Topic::Transition, Topic::Weights, Topic::Ack]);
    }

    /// A state of no seed family (with the shutdown flag, it ended a learner's deterministic
    /// order: it took the run for over and inserted incomplete steps) is refused.
    #[test]
    fn a_state_slice_of_no_seed_family_is_refused() {
        let state = |family| messages::UavState {
            tick: messages::Tick {
                protocol: messages::PROTOCOL_VERSION,
                family,
                flags: flags::SHUTDOWN,
                ..Default::default()
            },
            ..Default::default()
        };
        for family in [messages::FAMILY_TRAIN, messages::FAMILY_TEST] {
            let s = vec![state(family), state(family)];
            assert_eq!(states_of_a_run(&wire::encode_states(&s)), Some(s));
        }
        for family in [0, 3, 7, u32::MAX] {
            assert_eq!(states_of_a_run(&wire::encode_states(&[state(family)])), None, "{family}");
            let mixed = [state(messages::FAMILY_TRAIN), state(family)];
            assert_eq!(states_of_a_run(&wire::encode_states(&mixed)), None, "{family}");
        }
        assert_eq!(states_of_a_run(&[0; 81]), None);
    }

    /// Only this host's followers get the learner's acknowledgements: records of anyone
    /// else's are left out, and a slice of no one's is nothing to write.
    #[test]
    fn acknowledgements_are_written_only_for_this_hosts_followers() {
        let ack = |follower, sender| DurableAck {
            protocol: messages::PROTOCOL_VERSION,
            follower,
            sender,
            ..Default::default()
        };
        let senders: HashMap<u64, u64> = [(11, 40), (12, 7)].into();
        let learners = vec![ack(1, 11), ack(2, 12), ack(3, 99)];
        assert_eq!(acks_for(learners, &senders), (vec![ack(1, 11), ack(2, 12)], 0));
        let hostile = (0..2000).map(|k| ack(1, u64::MAX - k)).collect();
        assert_eq!(acks_for(hostile, &senders), (vec![], 0));
        assert_eq!(acks_for(vec![ack(1, 11)], &HashMap::new()), (vec![], 0));
        // Forged for a follower here: more than it numbered (40 and 7), left out and counted.
        let within = DurableAck { durable: 40, taken: 40, expected: 40, ..ack(1, 11) };
        let beyond = [
            DurableAck { durable: u64::MAX, ..ack(1, 11) },
            DurableAck { expected: 41, ..ack(1, 11) },
            DurableAck { taken: 8, ..ack(2, 12) },
        ];
        assert_eq!(acks_for([&[within][..], &beyond].concat(), &senders), (vec![within], 3));
    }

    #[test]
    fn idle_time_does_not_wrap_when_traffic_is_stored_after_the_clock_was_read() {
        assert_eq!(idle_ms(1_000, 400), 600);
        assert_eq!(idle_ms(1_000, 1_000), 0);
        assert_eq!(idle_ms(1_000, 1_001), 0);
        assert_eq!(idle_ms(0, u64::MAX), 0);
    }
}
