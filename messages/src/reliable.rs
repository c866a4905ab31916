//! Transitions reach the learner without loss while the sender's memory bound holds: the
//! one scheme of two hops.
//!
//! - **Follower -> learner (one host).** A learner killed with SIGKILL takes what it had
//!   inserted since its last checkpoint. So every follower numbers its transitions and keeps
//!   each in a bounded [`Outbox`] until the learner says it is in a checkpoint (`processed`
//!   of the [`Ack`]: durable); a restarted learner resumes its [`Inbox`] from that checkpoint
//!   and asks for the rest again.
//! - **Flock host -> learner host (Zenoh).** A `put` that returned is not delivered: a link
//!   that dies takes what was queued on it. So the flock host's gateway numbers what it puts
//!   and holds it until the learner host's gateway has written it into its shared memory.
//!
//! Either way the receiver takes each sender's transitions strictly in order ([`Inbox`]),
//! drops duplicates, and asks again from the first one it misses (go-back-N); a sender that
//! hears nothing about outstanding ones for a while sends them again. Only when an outbox is
//! full (the learner unreachable for a long time) is its oldest transition dropped, and
//! counted.
//!
//! Wire (PROTOCOL.md): a follower's numbers travel in the transition itself (`sender`,
//! `seq`, `floor`), the learner's answers on the `learner/durable` service ([`crate::DurableAck`]);
//! a gateway's as a Zenoh attachment ([`SeqHeader`]) and on the `learner/ack` key.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

/// A sender number no other process is likely to have (never 0: 0 means "not numbered").
pub fn new_sender_id() -> u64 {
    use std::hash::BuildHasher;
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    std::collections::hash_map::RandomState::new().hash_one((std::process::id(), t)).max(1)
}

/// The attachment of a transition: who sent it, its number, and the oldest number the
/// sender still holds (anything older it gave up; the receiver must not wait for it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeqHeader {
    /// The sending process: a random non-zero number, new at every start.
    pub sender: u64,
    /// The transition's number: 0, 1, 2, ... per sender.
    pub seq: u64,
    /// The oldest number the sender still holds (`floor <= seq`).
    pub floor: u64,
}

impl SeqHeader {
    /// Encoded length, bytes (three little-endian u64: sender, seq, floor).
    pub const LEN: usize = 24;

    /// The attachment's bytes (PROTOCOL.md, "Transitions without loss").
    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[0..8].copy_from_slice(&self.sender.to_le_bytes());
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.floor.to_le_bytes());
        b
    }

    /// None unless `b` is [`SeqHeader::LEN`] bytes with `floor <= seq`.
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
    /// The sender it answers.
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
    /// Encoded length, bytes (five little-endian u64; `gap` as 0 or 1).
    pub const LEN: usize = 40;

    /// The `learner/ack` payload (PROTOCOL.md).
    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        for (i, v) in [self.sender, self.processed, self.taken, self.expected, self.gap as u64].into_iter().enumerate()
        {
            b[i * 8..i * 8 + 8].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// None unless `b` is [`Ack::LEN`] bytes.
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

/// A sender's numbered transitions, held until acknowledged.
#[derive(Debug)]
pub struct Outbox<T = Vec<u8>> {
    sender: u64,
    cap: usize,
    /// Number of `held[0]`.
    front: u64,
    held: VecDeque<T>,
    /// The next number to put (`front <= next_put <= front + held.len()`).
    next_put: u64,
    /// Everything below this the receiver has taken (its latest `expected`).
    taken_upto: u64,
    /// When the learner side last showed progress (or the first outstanding put was made).
    progress_at: Instant,
    /// The silence after which everything outstanding is put again (doubles while silent).
    resend_after: Duration,
    last_rewind: Option<(u64, Instant)>,
    /// Dropped because the outbox was full (oldest first).
    pub dropped_full: u64,
    /// Puts made again after a loss.
    pub resent: u64,
    /// Acknowledgements of its sender number refused: they claimed numbers it never gave.
    pub acks_refused: u64,
}

/// What an outbox made of an acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckVerdict {
    /// Its sender's, and within what it numbered: applied.
    Taken,
    /// Another sender's: ignored (not an error: several outboxes share a channel).
    NotMine,
    /// Its sender's, but claiming numbers it never gave: refused and counted.
    Refused,
}

impl<T: Clone> Outbox<T> {
    /// An empty outbox of sender `sender` that holds at most `cap` transitions (panics on 0).
    pub fn new(sender: u64, cap: usize) -> Outbox<T> {
        assert!(cap > 0, "an outbox holds at least one transition");
        Outbox {
            sender,
            cap,
            front: 0,
            held: VecDeque::new(),
            next_put: 0,
            taken_upto: 0,
            progress_at: Instant::now(),
            resend_after: RESEND_AFTER,
            last_rewind: None,
            dropped_full: 0,
            resent: 0,
            acks_refused: 0,
        }
    }

    /// An outbox that goes on from what a killed process held ([`crate::outbox_file`]):
    /// sender `sender`, `held` numbered from `front` on, all of it to be put again (the
    /// receiver ignores what it took already).
    pub fn restore(sender: u64, cap: usize, front: u64, held: impl IntoIterator<Item = T>) -> Outbox<T> {
        let mut o = Outbox::new(sender, cap);
        (o.front, o.next_put, o.taken_upto) = (front, front, front);
        o.held.extend(held);
        while o.held.len() > cap {
            o.held.pop_front();
            o.front += 1;
            o.dropped_full += 1;
        }
        o.next_put = o.front;
        o
    }

    /// The number of the oldest transition held (everything below it is durable or dropped).
    pub fn front(&self) -> u64 {
        self.front
    }

    /// What it holds, oldest first.
    pub fn held(&self) -> impl Iterator<Item = &T> {
        self.held.iter()
    }

    /// The sender number it puts in every [`SeqHeader`].
    pub fn sender(&self) -> u64 {
        self.sender
    }

    /// Transitions held (put or not, not yet acknowledged).
    pub fn len(&self) -> usize {
        self.held.len()
    }

    /// Whether nothing is held (everything pushed was acknowledged or dropped).
    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Numbers given so far (the next transition pushed gets this one).
    pub fn numbered(&self) -> u64 {
        self.front + self.held.len() as u64
    }

    /// Transitions the receiver has not taken.
    pub fn untaken(&self) -> u64 {
        self.numbered().saturating_sub(self.taken_upto.max(self.front))
    }

    /// Whether the receiver has taken everything pushed (durable or not).
    pub fn all_taken(&self) -> bool {
        self.untaken() == 0
    }

    /// Takes one transition; when full, the oldest is dropped (and counted).
    pub fn push(&mut self, bytes: T) {
        if self.held.len() == self.cap {
            self.held.pop_front();
            self.front += 1;
            self.dropped_full += 1;
            self.next_put = self.next_put.max(self.front);
        }
        self.held.push_back(bytes);
    }

    /// The receiver's acknowledgement: forget what it processed; resend from what it
    /// misses. One of another sender is not for it ([`AckVerdict::NotMine`]); one that
    /// claims more than this outbox ever numbered (`processed`, `expected` or `taken`
    /// beyond [`Outbox::numbered`]) is no receiver's: a forgery or a stale sender's, refused
    /// whole ([`AckVerdict::Refused`]), so no forged u64::MAX empties the outbox.
    pub fn ack(&mut self, a: &Ack, now: Instant) -> AckVerdict {
        if a.sender != self.sender {
            return AckVerdict::NotMine;
        }
        let end = self.numbered();
        if a.processed > end || a.expected > end || a.taken > end || a.processed > a.expected {
            self.acks_refused += 1;
            return AckVerdict::Refused;
        }
        let processed = a.processed;
        if processed > self.front {
            self.held.drain(..(processed - self.front) as usize);
            self.front = processed;
            self.next_put = self.next_put.max(self.front);
        }
        // Progress: the receiver took more. A gap (or a receiver that started again from a
        // checkpoint) may also move it back.
        let expected = a.expected;
        if expected > self.taken_upto || a.gap {
            if expected > self.taken_upto {
                self.progress_at = now;
                self.resend_after = RESEND_AFTER;
            }
            self.taken_upto = expected;
        }
        if a.gap && a.expected >= self.front && a.expected < self.next_put {
            let repeated = self.last_rewind.is_some_and(|(s, t)| s == a.expected && now - t < REWIND_QUIET);
            if !repeated {
                self.rewind(a.expected, now);
            }
        }
        AckVerdict::Taken
    }

    /// Resends everything outstanding if the learner side said nothing for a while
    /// (`RESEND_AFTER` at first).
    pub fn resend_if_stalled(&mut self, now: Instant) {
        let taken = self.taken_upto.clamp(self.front, self.next_put);
        if self.next_put > taken && now - self.progress_at >= self.resend_after {
            self.rewind(taken, now);
            self.progress_at = now;
            self.resend_after = (self.resend_after * 2).min(RESEND_AFTER_MAX);
        }
    }

    fn rewind(&mut self, to: u64, now: Instant) {
        self.resent += self.next_put - to;
        self.next_put = to;
        self.last_rewind = Some((to, now));
    }

    /// Up to `max` transitions to put now, with their numbers.
    pub fn to_put(&mut self, max: usize, now: Instant) -> Vec<(SeqHeader, T)> {
        if self.next_put <= self.taken_upto.max(self.front) {
            // Nothing was outstanding: the wait for an answer starts now.
            self.progress_at = now;
        }
        let end = self.numbered();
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

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct FromSender {
    expected: u64,
    processed: u64,
    taken: u64,
    gap: bool,
    /// Counts the rewinds ([`Inbox::rewind`]): what was taken in an older epoch and not yet
    /// written is no longer wanted in that order.
    epoch: u64,
}

/// What a receiver knows of one sender, as a checkpoint keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SenderState {
    /// The sender's number ([`SeqHeader::sender`]).
    pub sender: u64,
    /// The next number it takes.
    pub expected: u64,
    /// Every number below this is processed (durable, for a learner).
    pub processed: u64,
    /// Transitions of this sender taken.
    pub taken: u64,
}

/// The receiver's order of each sender's transitions.
#[derive(Debug, Default)]
pub struct Inbox {
    senders: HashMap<u64, FromSender>,
    /// Transitions a sender gave up before they arrived (its outbox overflowed).
    pub skipped: u64,
    /// Transitions taken before (resends), ignored.
    pub duplicates: u64,
    /// Transitions that came after a missing one (ignored; sent again after it).
    pub out_of_order: u64,
    /// Transitions numbered u64::MAX (no sender gets there: a hostile or broken one),
    /// refused (as a gap that asks for nothing) and counted.
    pub refused: u64,
}

impl Inbox {
    /// The verdict on one arriving transition; a sender seen for the first time starts at its
    /// `floor`.
    pub fn offer(&mut self, h: &SeqHeader) -> Verdict {
        let s = self.senders.entry(h.sender).or_insert(FromSender {
            expected: h.floor,
            processed: h.floor,
            ..Default::default()
        });
        // (Numbers from the network: nothing may wrap.)
        if h.seq == u64::MAX {
            self.refused += 1;
            return Verdict::Gap;
        }
        if s.expected < h.floor {
            self.skipped = self.skipped.saturating_add(h.floor - s.expected);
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

    /// A taken transition that could not be written (the learner's buffer stayed full): it
    /// and everything taken after it are wanted again, in order, from the sender's next
    /// resend. Nothing is processed without being written, so the sender forgets none of
    /// them; what was taken after it is stale ([`Inbox::epoch`] moved on).
    pub fn rewind(&mut self, h: &SeqHeader) {
        if let Some(s) = self.senders.get_mut(&h.sender)
            && s.expected > h.seq
        {
            s.expected = h.seq;
            s.epoch += 1;
        }
    }

    /// The epoch of a sender's order (0 for one never heard of): a transition taken in an
    /// epoch that has passed is not written.
    pub fn epoch(&self, sender: u64) -> u64 {
        self.senders.get(&sender).map_or(0, |s| s.epoch)
    }

    /// A taken transition left the learner host's gateway (`delivered`: into the learner's
    /// shared memory; else counted there as dropped).
    pub fn written(&mut self, h: &SeqHeader, delivered: bool) {
        if let Some(s) = self.senders.get_mut(&h.sender) {
            s.processed = s.processed.max(h.seq + 1);
            s.taken += delivered as u64;
        }
    }

    /// A learner that wrote a checkpoint: everything taken so far is durable.
    pub fn all_processed(&mut self) {
        for s in self.senders.values_mut() {
            s.processed = s.expected;
        }
    }

    /// What it knows of every sender (for a checkpoint), by sender.
    pub fn senders(&self) -> Vec<SenderState> {
        let mut v: Vec<SenderState> = self
            .senders
            .iter()
            .map(|(&sender, s)| SenderState { sender, expected: s.expected, processed: s.processed, taken: s.taken })
            .collect();
        v.sort_by_key(|s| s.sender);
        v
    }

    /// A receiver that goes on from a checkpoint's [`Inbox::senders`]: what it had taken
    /// since is wanted again.
    pub fn restore(states: &[SenderState]) -> Inbox {
        let senders = states
            .iter()
            .map(|s| {
                (
                    s.sender,
                    FromSender { expected: s.processed, processed: s.processed, taken: s.taken, gap: false, epoch: 0 },
                )
            })
            .collect();
        Inbox { senders, ..Default::default() }
    }

    /// The acknowledgement of one sender now (None: never heard of it).
    pub fn ack_of(&mut self, sender: u64) -> Option<Ack> {
        let s = self.senders.get_mut(&sender)?;
        let a = Ack { sender, processed: s.processed, taken: s.taken, expected: s.expected, gap: s.gap };
        s.gap = false;
        Some(a)
    }

    /// A transition it took is in (for a learner: inserted, or refused and counted).
    pub fn count_taken(&mut self, sender: u64) {
        if let Some(s) = self.senders.get_mut(&sender) {
            s.taken += 1;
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
        o.ack(&Ack { sender: 1, processed: 4, taken: 4, expected: 6, gap: false }, t);
        assert_eq!(o.len(), 6);
        o.ack(&Ack { sender: 2, processed: 10, taken: 10, expected: 10, gap: false }, t);
        assert_eq!(o.len(), 6, "another host's acknowledgement");
        o.resend_if_stalled(t + RESEND_AFTER / 2);
        assert!(o.to_put(100, t).is_empty());
        o.resend_if_stalled(t + RESEND_AFTER);
        // Only what the receiver has not taken (it took 4 and 5; they are not yet processed).
        let again: Vec<u64> = o.to_put(100, t + RESEND_AFTER).iter().map(|(h, _)| h.seq).collect();
        assert_eq!(again, (6..10).collect::<Vec<_>>());
        assert_eq!(o.resent, 4);
        // Still silent: the next resend waits twice as long.
        o.resend_if_stalled(t + RESEND_AFTER * 2);
        assert!(o.to_put(100, t + RESEND_AFTER * 2).is_empty());
        o.resend_if_stalled(t + RESEND_AFTER * 3);
        assert_eq!(o.to_put(100, t + RESEND_AFTER * 3).len(), 4);
    }

    /// An acknowledgement of its own sender number that claims more than it numbered (one
    /// forged u64::MAX used to empty it): refused whole and counted; nothing is forgotten.
    #[test]
    fn an_acknowledgement_beyond_what_was_numbered_is_refused_and_forgets_nothing() {
        let t = Instant::now();
        let mut o = Outbox::new(1, 100);
        for i in 0..10u8 {
            o.push(vec![i]);
        }
        assert_eq!(o.to_put(100, t).len(), 10);
        let forged = [
            Ack { sender: 1, processed: u64::MAX, taken: u64::MAX, expected: u64::MAX, gap: false },
            Ack { sender: 1, processed: 11, taken: 10, expected: 11, gap: false },
            Ack { sender: 1, processed: 5, taken: 11, expected: 5, gap: true },
            Ack { sender: 1, processed: 6, taken: 5, expected: 5, gap: false },
        ];
        for a in forged {
            assert_eq!(o.ack(&a, t), AckVerdict::Refused, "{a:?}");
        }
        assert_eq!((o.len(), o.acks_refused, o.untaken()), (10, 4, 10));
        assert_eq!(
            o.ack(&Ack { sender: 2, processed: 10, taken: 10, expected: 10, gap: false }, t),
            AckVerdict::NotMine
        );
        // The receiver's own, up to what was numbered: taken.
        let real = Ack { sender: 1, processed: 10, taken: 10, expected: 10, gap: false };
        assert_eq!(o.ack(&real, t), AckVerdict::Taken);
        assert!(o.is_empty());
    }

    /// A learner killed after its checkpoint: the restarted one resumes the inbox of the
    /// checkpoint, finds a gap, and the sender sends again what the dead one had taken.
    #[test]
    fn a_receiver_restored_from_a_checkpoint_gets_everything_after_it_once() {
        let t = Instant::now();
        let mut o: Outbox<u32> = Outbox::new(9, 1000);
        let mut inbox = Inbox::default();
        let mut durable = Vec::new();
        for i in 0..10 {
            o.push(i);
        }
        for (h, v) in o.to_put(100, t) {
            assert_eq!(inbox.offer(&h), Verdict::Take);
            durable.push(v);
        }
        inbox.all_processed();
        let checkpoint = inbox.senders();
        o.ack(&inbox.ack_of(9).unwrap(), t);
        assert_eq!(o.len(), 0, "everything durable is forgotten");
        // Five more are taken by the learner that then dies before its next checkpoint.
        for i in 10..15 {
            o.push(i);
        }
        for (h, _) in o.to_put(100, t) {
            assert_eq!(inbox.offer(&h), Verdict::Take);
        }
        let mut restarted = Inbox::restore(&checkpoint);
        o.push(15);
        let mut got = durable.clone();
        for step in 0..4 {
            for (h, v) in o.to_put(100, t) {
                if restarted.offer(&h) == Verdict::Take {
                    got.push(v);
                }
            }
            if let Some(a) = restarted.ack_of(9) {
                o.ack(&a, t + Duration::from_millis(step));
            }
        }
        assert_eq!(got, (0..16).collect::<Vec<_>>());
        assert!(o.all_taken());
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
