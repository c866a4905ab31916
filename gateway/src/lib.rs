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

mod acks;
mod checks;
mod from_network;
mod options;
mod shared;
mod to_network;

pub use acks::acks_for;
pub use checks::{BadAttachment, flyable_weights, states_of_a_run, transition_number, transition_of_a_run};
pub use config::ZenohOptions;
pub use options::{DEFAULT_OUTBOX, GatewayOptions, Side};
pub use to_network::PUT_AGAIN_EVERY;

use acks::{ACK_SENDERS_HEARD_WITHIN, subscribe_transit_acks};
use anyhow::{Result, bail};
use from_network::{Incoming, LocalWriter, subscribe_network};
use reliable::{Inbox, Outbox};
use shared::{Counters, Shared, Threads};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use to_network::spawn_senders;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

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

/// Messages from the network waiting to be written locally, at most (bounded memory: the
/// small messages are 72-112 bytes; weights keep only the newest blob).
const NETWORK_QUEUE: usize = 65_536;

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idle_time_does_not_wrap_when_traffic_is_stored_after_the_clock_was_read() {
        assert_eq!(idle_ms(1_000, 400), 600);
        assert_eq!(idle_ms(1_000, 1_000), 0);
        assert_eq!(idle_ms(1_000, 1_001), 0);
        assert_eq!(idle_ms(0, u64::MAX), 0);
    }
}
