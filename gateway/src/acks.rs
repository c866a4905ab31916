//! Acknowledgements across hosts: the flock side's subscriber to what the learner host wrote
//! for its learner, and which of the learner's acknowledgements are for this host's followers.

use crate::keys;
use crate::shared::Shared;
use anyhow::Result;
use messages::DurableAck;
use messages::reliable::{Ack, AckVerdict};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Flock side: the learner host's acknowledgements of what it wrote for its learner.
pub(crate) fn subscribe_transit_acks(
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

/// The learner side acknowledges a sender every 200 ms while its transitions came or were
/// written within this (15 acknowledgements after the last; a sender that still misses an
/// answer puts its outstanding transitions again, at most 8 s later, and is heard again).
pub(crate) const ACK_SENDERS_HEARD_WITHIN: Duration = Duration::from_secs(3);

#[cfg(test)]
mod tests {
    use super::*;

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
}
