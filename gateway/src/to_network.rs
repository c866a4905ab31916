//! Shared memory -> network: a thread per local topic this side sends, and on the flock side
//! the followers' transitions through the outbox (one thread fills it, one puts them).

use crate::keys;
use crate::options::{GatewayOptions, Side};
use crate::shared::{Counters, Shared, Threads};
use anyhow::{Result, bail};
use iceoryx2::port::listener::Listener;
use messages::bus::{Bus, Ipc, Topic, wait};
use messages::flags;
use messages::wire::{self, Wire};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// Shared memory -> network: a thread per local topic, each asleep on its event; on the
/// flock side the transitions go through the outbox (one thread fills it from shared
/// memory and never blocks, one puts them and may wait on the network).
pub(crate) fn spawn_senders(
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
    let put =
        |bytes: Vec<u8>| -> Result<()> { publisher.put(bytes).wait().map_err(|e| anyhow::anyhow!("put {name}: {e}")) };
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
            // (Only a final one is kept to be put again: no copy of every state.)
            if last {
                put(bytes.clone())?;
                again.hold(bytes);
            } else {
                put(bytes)?;
            }
            g.count(&g.c.sent, name);
        }
        if let Some(bytes) = newest {
            put(bytes.clone())?;
            g.count(&g.c.sent, name);
            again.hold(bytes);
        }
        let reader_came = topic == Topic::Weights && {
            let now = publisher.matching_status().wait().map(|m| m.matching()).unwrap_or(false);
            std::mem::replace(&mut matched, now) != now && now
        };
        if let Some(bytes) = again.due(reader_came) {
            put(bytes.to_vec())?;
            Counters::tally(&g.c.put_again, name);
        }
    }
    Ok(())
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
