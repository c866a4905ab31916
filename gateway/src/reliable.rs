//! Transitions cross the network without loss while the flock host's memory bound holds.
//!
//! A Zenoh `put` that returned is not delivered: a link that dies (a cut cable, a lease that
//! ran out under load, a TLS session torn down) takes what was queued on it. So the flock
//! side numbers its transitions and keeps every one in a bounded [`Outbox`] until the learner
//! side acknowledges it; the learner side takes them strictly in order ([`Inbox`]), drops
//! duplicates, and asks again from the first one it misses (go-back-N). Only when the outbox
//! is full (the learner host unreachable for a long time) is the oldest transition dropped,
//! and counted.
//!
//! Wire (PROTOCOL.md): each transition's Zenoh attachment is a [`SeqHeader`]; the learner
//! side answers on `learner/ack` with an [`Ack`] per flock host.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

/// The attachment of a transition: who sent it, its number, and the oldest number the
/// sender still holds (anything older it gave up; the receiver must not wait for it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeqHeader {
    pub sender: u64,
    pub seq: u64,
    pub floor: u64,
}

impl SeqHeader {
    pub const LEN: usize = 24;

    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[0..8].copy_from_slice(&self.sender.to_le_bytes());
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.floor.to_le_bytes());
        b
    }

    pub fn decode(b: &[u8]) -> Option<SeqHeader> {
        if b.len() != Self::LEN {
            return None;
        }
        let u = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        let h = SeqHeader { sender: u(0), seq: u(8), floor: u(16) };
        (h.floor <= h.seq).then_some(h)
    }
}

/// The learner side's word to one flock host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    pub sender: u64,
    /// Every transition numbered below this was written into the learner host's shared
    /// memory (or counted there as dropped): the sender may forget them.
    pub processed: u64,
    /// Transitions of this sender written for the learner so far.
    pub taken: u64,
    /// The next number the learner side will take.
    pub expected: u64,
    /// A later transition than `expected` arrived: `expected` was lost, send again from it.
    pub gap: bool,
}

impl Ack {
    pub const LEN: usize = 40;

    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        for (i, v) in [self.sender, self.processed, self.taken, self.expected, self.gap as u64].into_iter().enumerate()
        {
            b[i * 8..i * 8 + 8].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    pub fn decode(b: &[u8]) -> Option<Ack> {
        if b.len() != Self::LEN {
            return None;
        }
        let u = |i: usize| u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
        Some(Ack { sender: u(0), processed: u(1), taken: u(2), expected: u(3), gap: u(4) != 0 })
    }
}

/// No word from the learner side about outstanding transitions for this long: send them
/// again (the tail of a stream lost with a link has no later transition to reveal the gap).
/// Each further resend without an answer waits twice as long, up to `RESEND_AFTER_MAX` (a link
/// that is dead but not yet known for dead is not flooded).
pub const RESEND_AFTER: Duration = Duration::from_secs(1);
const RESEND_AFTER_MAX: Duration = Duration::from_secs(8);
/// A second request to resend from the same number within this time is the same loss seen
/// again (transitions already in flight when the first request came), not a new one.
const REWIND_QUIET: Duration = Duration::from_millis(500);

/// The flock side's numbered transitions, held until acknowledged.
#[derive(Debug)]
pub struct Outbox {
    sender: u64,
    cap: usize,
    /// Number of `held[0]`.
    front: u64,
    held: VecDeque<Vec<u8>>,
    /// The next number to put (`front <= next_put <= front + held.len()`).
    next_put: u64,
    /// When the learner side last showed progress (or the first outstanding put was made).
    progress_at: Instant,
    /// The silence after which everything outstanding is put again (doubles while silent).
    resend_after: Duration,
    last_rewind: Option<(u64, Instant)>,
    /// Dropped because the outbox was full (oldest first).
    pub dropped_full: u64,
    /// Puts made again after a loss.
    pub resent: u64,
}

impl Outbox {
    pub fn new(sender: u64, cap: usize) -> Outbox {
        assert!(cap > 0, "an outbox holds at least one transition");
        Outbox {
            sender,
            cap,
            front: 0,
            held: VecDeque::new(),
            next_put: 0,
            progress_at: Instant::now(),
            resend_after: RESEND_AFTER,
            last_rewind: None,
            dropped_full: 0,
            resent: 0,
        }
    }

    pub fn sender(&self) -> u64 {
        self.sender
    }

    /// Transitions held (put or not, not yet acknowledged).
    pub fn len(&self) -> usize {
        self.held.len()
    }

    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Takes one transition; when full, the oldest is dropped (and counted).
    pub fn push(&mut self, bytes: Vec<u8>) {
        if self.held.len() == self.cap {
            self.held.pop_front();
            self.front += 1;
            self.dropped_full += 1;
            self.next_put = self.next_put.max(self.front);
        }
        self.held.push_back(bytes);
    }

    /// The learner side's acknowledgement: forget what it processed; resend from what it
    /// misses.
    pub fn ack(&mut self, a: &Ack, now: Instant) {
        if a.sender != self.sender {
            return;
        }
        let end = self.front + self.held.len() as u64;
        let processed = a.processed.min(end);
        if processed > self.front {
            self.held.drain(..(processed - self.front) as usize);
            self.front = processed;
            self.next_put = self.next_put.max(self.front);
            self.progress_at = now;
            self.resend_after = RESEND_AFTER;
        }
        if a.gap && a.expected >= self.front && a.expected < self.next_put {
            let repeated = self.last_rewind.is_some_and(|(s, t)| s == a.expected && now - t < REWIND_QUIET);
            if !repeated {
                self.rewind(a.expected, now);
            }
        }
    }

    /// Resends everything outstanding if the learner side said nothing for a while
    /// (`RESEND_AFTER` at first).
    pub fn resend_if_stalled(&mut self, now: Instant) {
        if self.next_put > self.front && now - self.progress_at >= self.resend_after {
            self.rewind(self.front, now);
            self.progress_at = now;
            self.resend_after = (self.resend_after * 2).min(RESEND_AFTER_MAX);
        }
    }

    fn rewind(&mut self, to: u64, now: Instant) {
        self.resent += self.next_put - to;
        self.next_put = to;
        self.last_rewind = Some((to, now));
    }

    /// Up to `max` transitions to put now, with their attachments.
    pub fn to_put(&mut self, max: usize, now: Instant) -> Vec<(SeqHeader, Vec<u8>)> {
        if self.next_put == self.front {
            // Nothing was outstanding: the wait for an answer starts now.
            self.progress_at = now;
        }
        let end = self.front + self.held.len() as u64;
        let mut out = Vec::new();
        while self.next_put < end && out.len() < max {
            let h = SeqHeader { sender: self.sender, seq: self.next_put, floor: self.front };
            out.push((h, self.held[(self.next_put - self.front) as usize].clone()));
            self.next_put += 1;
        }
        out
    }

    /// Puts that did not happen (no learner side to put to): they go again later.
    pub fn unput(&mut self, from: u64) {
        self.next_put = self.next_put.min(from.max(self.front));
    }
}

/// What the learner side does with an arriving transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The next one in order: write it.
    Take,
    /// Taken before (a resend): ignore it.
    Duplicate,
    /// One before it is missing: ignore it, ask for the missing one.
    Gap,
}

#[derive(Debug, Default, Clone, Copy)]
struct FromSender {
    expected: u64,
    processed: u64,
    taken: u64,
    gap: bool,
}

/// The learner side's order of each flock host's transitions.
#[derive(Debug, Default)]
pub struct Inbox {
    senders: HashMap<u64, FromSender>,
    /// Transitions a sender gave up before they arrived (its outbox overflowed).
    pub skipped: u64,
    pub duplicates: u64,
    /// Transitions that came after a missing one (ignored; sent again after it).
    pub out_of_order: u64,
}

impl Inbox {
    pub fn offer(&mut self, h: &SeqHeader) -> Verdict {
        let s = self.senders.entry(h.sender).or_insert(FromSender {
            expected: h.floor,
            processed: h.floor,
            ..Default::default()
        });
        if s.expected < h.floor {
            self.skipped += h.floor - s.expected;
            s.expected = h.floor;
        }
        match h.seq.cmp(&s.expected) {
            std::cmp::Ordering::Equal => {
                s.expected += 1;
                Verdict::Take
            }
            std::cmp::Ordering::Less => {
                self.duplicates += 1;
                Verdict::Duplicate
            }
            std::cmp::Ordering::Greater => {
                s.gap = true;
                self.out_of_order += 1;
                Verdict::Gap
            }
        }
    }

    /// A taken transition that could not be queued for writing after all: it is wanted again.
    pub fn untake(&mut self, h: &SeqHeader) {
        if let Some(s) = self.senders.get_mut(&h.sender)
            && s.expected == h.seq + 1
        {
            s.expected = h.seq;
            s.gap = true;
        }
    }

    /// A taken transition left the learner host's gateway (`delivered`: into the learner's
    /// shared memory; else counted there as dropped).
    pub fn written(&mut self, h: &SeqHeader, delivered: bool) {
        if let Some(s) = self.senders.get_mut(&h.sender) {
            s.processed = s.processed.max(h.seq + 1);
            s.taken += delivered as u64;
        }
    }

    /// Acknowledgements to send: every sender's when `all`, else only those with a gap.
    /// Reading clears the gap flags.
    pub fn acks(&mut self, all: bool) -> Vec<Ack> {
        let mut out = Vec::new();
        for (&sender, s) in &mut self.senders {
            if all || s.gap {
                out.push(Ack { sender, processed: s.processed, taken: s.taken, expected: s.expected, gap: s.gap });
                s.gap = false;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn headers_and_acks_round_trip_and_bad_ones_are_refused() {
        let h = SeqHeader { sender: 7, seq: 100, floor: 90 };
        assert_eq!(SeqHeader::decode(&h.encode()), Some(h));
        assert_eq!(SeqHeader::decode(&h.encode()[..23]), None);
        assert_eq!(SeqHeader::decode(&SeqHeader { sender: 7, seq: 1, floor: 2 }.encode()), None);
        let a = Ack { sender: 7, processed: 5, taken: 4, expected: 6, gap: true };
        assert_eq!(Ack::decode(&a.encode()), Some(a));
        assert_eq!(Ack::decode(&[0; 8]), None);
    }

    #[test]
    fn a_full_outbox_drops_its_oldest_and_the_inbox_skips_past_them() {
        let t = Instant::now();
        let mut o = Outbox::new(1, 3);
        for i in 0..5u8 {
            o.push(vec![i]);
        }
        assert_eq!((o.len(), o.dropped_full), (3, 2));
        let mut inbox = Inbox::default();
        let got: Vec<u8> =
            o.to_put(10, t).into_iter().filter(|(h, _)| inbox.offer(h) == Verdict::Take).map(|(_, b)| b[0]).collect();
        assert_eq!(got, [2, 3, 4]);
        assert_eq!(inbox.skipped, 0, "a new receiver starts at the sender's floor");
    }

    #[test]
    fn an_acknowledged_outbox_forgets_and_a_silent_one_resends() {
        let t = Instant::now();
        let mut o = Outbox::new(1, 100);
        for i in 0..10u8 {
            o.push(vec![i]);
        }
        assert_eq!(o.to_put(100, t).len(), 10);
        o.ack(&Ack { sender: 1, processed: 4, taken: 4, expected: 10, gap: false }, t);
        assert_eq!(o.len(), 6);
        o.ack(&Ack { sender: 2, processed: 10, taken: 10, expected: 10, gap: false }, t);
        assert_eq!(o.len(), 6, "another host's acknowledgement");
        o.resend_if_stalled(t + RESEND_AFTER / 2);
        assert!(o.to_put(100, t).is_empty());
        o.resend_if_stalled(t + RESEND_AFTER);
        let again: Vec<u64> = o.to_put(100, t + RESEND_AFTER).iter().map(|(h, _)| h.seq).collect();
        assert_eq!(again, (4..10).collect::<Vec<_>>());
        assert_eq!(o.resent, 6);
        // Still silent: the next resend waits twice as long.
        o.resend_if_stalled(t + RESEND_AFTER * 2);
        assert!(o.to_put(100, t + RESEND_AFTER * 2).is_empty());
        o.resend_if_stalled(t + RESEND_AFTER * 3);
        assert_eq!(o.to_put(100, t + RESEND_AFTER * 3).len(), 6);
    }

    /// A link that drops 5 % at random and dies for 4 s: every transition arrives exactly
    /// once, in order, and the outbox ends empty.
    #[test]
    fn over_a_lossy_link_every_transition_arrives_once_in_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut o = Outbox::new(42, 10_000);
        let mut inbox = Inbox::default();
        let mut got = Vec::new();
        let mut t = Instant::now();
        // What was put in one step arrives in the next (10 ms later).
        let mut flight: Vec<(SeqHeader, Vec<u8>)> = Vec::new();
        let n = 5_000u32;
        for step in 0..20_000u32 {
            t += Duration::from_millis(10);
            if step < n {
                o.push(step.to_le_bytes().to_vec());
            }
            let dead = (3_000..3_400).contains(&step);
            for (h, b) in std::mem::take(&mut flight) {
                if inbox.offer(&h) == Verdict::Take {
                    inbox.written(&h, true);
                    got.push(u32::from_le_bytes(b.try_into().expect("4 bytes")));
                }
            }
            for m in o.to_put(8, t) {
                if !dead && rng.random::<f64>() > 0.05 {
                    flight.push(m);
                }
            }
            for a in inbox.acks(step % 20 == 0) {
                if !dead {
                    o.ack(&a, t);
                }
            }
            o.resend_if_stalled(t);
            if step >= n && o.is_empty() {
                break;
            }
        }
        assert_eq!(got, (0..n).collect::<Vec<_>>());
        assert!(o.is_empty(), "{} still held", o.len());
        assert!(o.resent > 0);
        assert_eq!(o.dropped_full, 0);
    }
}
