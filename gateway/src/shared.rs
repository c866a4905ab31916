//! What the gateway's threads share: the counters of what went through, the learner side's
//! inbox, the flock side's outbox.

use anyhow::Result;
use messages::WeightsHeader;
use messages::reliable::{Inbox, Outbox};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

/// Shared counters of the gateway's threads.
#[derive(Default)]
pub(crate) struct Counters {
    pub(crate) sent: Mutex<BTreeMap<String, u64>>,
    pub(crate) received: Mutex<BTreeMap<String, u64>>,
    pub(crate) dropped: AtomicU64,
    pub(crate) refused: AtomicU64,
    /// Last time anything moved (ms since start).
    pub(crate) last_traffic_ms: AtomicU64,
    pub(crate) shutdown_seen: AtomicBool,
    pub(crate) stop: AtomicBool,
    /// Messages taken from the network and not yet written locally (the run is not over
    /// while any is left, however long the local learner makes them wait).
    pub(crate) in_flight: AtomicU64,
    /// Network messages that found the gateway's queue full (counted, dropped).
    pub(crate) queue_full: AtomicU64,
    /// Transitions without a number, refused (no `--accept-unnumbered`).
    pub(crate) unnumbered_refused: AtomicU64,
    /// Numbered transitions the local learner did not take (see `Inbox::rewind`).
    pub(crate) rewound: AtomicU64,
    /// Messages put again (not traffic), per key suffix.
    pub(crate) put_again: Mutex<BTreeMap<String, u64>>,
    /// Flock side: acknowledgement records for this host's followers claiming numbers they
    /// never gave (forged), left out.
    pub(crate) acks_refused: AtomicU64,
}

impl Counters {
    pub(crate) fn count(&self, map: &Mutex<BTreeMap<String, u64>>, key: &str, start: Instant) {
        Self::tally(map, key);
        self.last_traffic_ms.store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    /// Counts a message without taking it for traffic (the run's end does not wait for it).
    pub(crate) fn tally(map: &Mutex<BTreeMap<String, u64>>, key: &str) {
        if let Ok(mut m) = map.lock() {
            *m.entry(key.to_string()).or_default() += 1;
        }
    }
}

/// What the gateway's threads share.
pub(crate) struct Shared {
    pub(crate) c: Counters,
    /// The learner side's order of each flock host's numbered transitions.
    pub(crate) inbox: Mutex<Inbox>,
    /// The newest weights blob from the network that is a whole actor (older ones are worth
    /// nothing once it is here), decoded.
    pub(crate) newest_weights: Mutex<Option<(WeightsHeader, Vec<f32>)>>,
    /// Flock side: transitions until the learner host has them.
    pub(crate) outbox: SharedOutbox,
    /// Flock side: transitions the learner host acknowledged.
    pub(crate) acked: AtomicU64,
    /// Learner side: whether a transition without a number is taken (`--accept-unnumbered`).
    pub(crate) accept_unnumbered: bool,
    /// Flock side: the follower processes of this host (the senders of the transitions it
    /// sent); only their records of the learner's acknowledgements are written for them.
    /// With the next number each one gave (what the learner can have taken of it at most).
    pub(crate) local_senders: Mutex<HashMap<u64, u64>>,
    /// Learner side: the run's followers (a transition of any other id is refused).
    pub(crate) followers: usize,
    /// Learner side: when each sender's numbered transitions last came or were written (only
    /// senders heard lately are acknowledged every 200 ms).
    pub(crate) heard: Mutex<HashMap<u64, Instant>>,
    /// Learner side: every sender of numbered transitions before the run's final state
    /// (after it, no other is taken).
    pub(crate) senders: Mutex<HashSet<u64>>,
    pub(crate) start: Instant,
}

impl Shared {
    pub(crate) fn done(&self, stop: &AtomicBool) -> bool {
        stop.load(Ordering::Relaxed) || self.c.stop.load(Ordering::Relaxed)
    }

    pub(crate) fn count(&self, map: &Mutex<BTreeMap<String, u64>>, key: &str) {
        self.c.count(map, key, self.start);
    }

    pub(crate) fn touch(&self) {
        self.c.last_traffic_ms.store(self.start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }
}

/// The outbox and the condition its sender sleeps on.
pub(crate) type SharedOutbox = (Mutex<Outbox>, Condvar);

/// The gateway's threads, each ending with its error.
pub(crate) type Threads = Vec<std::thread::JoinHandle<Result<()>>>;
