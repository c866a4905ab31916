//! Network -> shared memory: a subscriber per key this side takes (its callback checks a
//! message and queues it, never blocking Zenoh), one thread that writes them locally.

use crate::acks::acks_for;
use crate::checks::{
    flyable_weights, known_family, states_of_a_run, traffic_for_the_end, transition_number, transition_of_a_run,
};
use crate::keys;
use crate::options::Side;
use crate::shared::{Counters, Shared};
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use messages::bus::{Bus, Ipc, Topic, deliver, publish_acks, publish_weights, refresh};
use messages::reliable::{SeqHeader, Verdict};
use messages::wire::{self, Wire};
use messages::{DurableAck, LeaderBroadcast, LearnerMetricsMsg, RollCommand, TransitionMsg, WeightsHeader, flags};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// One subscriber per topic this side takes from the network. Their callbacks never block
/// Zenoh's receiving thread (a stalled link is closed and what it carried is lost): the
/// bounded queue takes each message, or it is counted as dropped.
pub(crate) fn subscribe_network(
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

/// A message from the network on its way into shared memory.
pub(crate) struct Incoming {
    topic: Topic,
    bytes: Vec<u8>,
    /// A numbered transition's attachment, and its sender's epoch when it was taken.
    seq: Option<(SeqHeader, u64)>,
}

/// Writes what the network brings into the local services, each publisher opened when its
/// side needs it (some only when the first message comes: their size is in it).
pub(crate) struct LocalWriter {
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
    pub(crate) fn open(
        run: &str,
        side: Side,
        followers: usize,
        ready: SyncSender<Result<(), String>>,
    ) -> Result<LocalWriter> {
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

    pub(crate) fn run(mut self, rx: Receiver<Incoming>, g: &Shared, stop: &AtomicBool) -> Result<()> {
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
    /// one written last (the learner host puts its newest again every
    /// [`PUT_AGAIN_EVERY`](crate::PUT_AGAIN_EVERY)).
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
