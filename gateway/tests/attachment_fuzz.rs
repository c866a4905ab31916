//! Fuzzing of what a gateway reads from the network besides the payloads (those are
//! `messages/tests/wire_fuzz.rs`'): a transition's Zenoh attachment
//! ([`gateway::transition_number`]) and the `learner/ack` payload ([`Ack`]), and what they
//! drive: the learner side's [`Inbox`] and the flock side's [`Outbox`].
//!
//! - Any attachment (none, or bytes of any length: 0 B to 64 KiB) is a number or refused,
//!   never a panic; a taken number re-encodes to its bytes.
//! - Mutations of the seed corpus `gateway/fuzz-corpus/<decoder>/*.bin` (bit flips,
//!   truncation at every length, extension, fields set to 0 / u64::MAX / 2^60) likewise; the
//!   files named `valid*` are taken. Regenerate it with `cargo test --release -p gateway
//!   --test attachment_fuzz -- --ignored write_the_seed_corpus`.
//! - Hostile numbers and acknowledgements, in any order, keep the inbox's and the outbox's
//!   arithmetic from wrapping: after a numbered transition is taken, the next one expected
//!   is exactly one more; an outbox holds at most its capacity and puts only numbers it holds.
//!
//! Case counts: each property runs `CASES` cases (well under a second in release); more with
//! the env var `PROPTEST_CASES`, e.g. `PROPTEST_CASES=100000 cargo test --release -p gateway
//! --test attachment_fuzz`.

use gateway::reliable::{Ack, Inbox, Outbox, SeqHeader, Verdict};
use gateway::{BadAttachment, transition_number};
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Cases per property unless `PROPTEST_CASES` says otherwise.
const CASES: u32 = 4096;

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(CASES);
    // No regression files in the source tree: a failure prints its input; a known awkward
    // input belongs in the seed corpus.
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

/// Values a hostile number takes.
const HOSTILE_U64: [u64; 7] = [0, 1, 2, u64::MAX, u64::MAX - 1, 1 << 60, 1 << 32];

/// An attachment's verdict, checked against the rules: no attachment is a third party's
/// (taken as it comes); 24 bytes with `floor <= seq < u64::MAX` a number, which re-encodes
/// to the bytes; anything else refused.
fn attachment(a: Option<&[u8]>) -> Result<Option<SeqHeader>, BadAttachment> {
    let verdict = transition_number(a);
    let Some(b) = a else {
        assert_eq!(verdict, Ok(None));
        return verdict;
    };
    let u = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap());
    let wanted = b.len() == SeqHeader::LEN && u(16) <= u(8) && u(8) < u64::MAX;
    match verdict {
        Ok(Some(h)) => {
            assert!(wanted, "{} bytes taken", b.len());
            assert_eq!(&h.encode()[..], b);
        }
        Ok(None) => panic!("bytes taken for no attachment"),
        Err(BadAttachment) => assert!(!wanted, "a valid attachment refused: {b:?}"),
    }
    verdict
}

/// A `learner/ack` payload: 40 bytes are an acknowledgement (re-encoded with `gap` 0 or 1),
/// anything else is ignored.
fn transit_ack(b: &[u8]) -> Option<Ack> {
    let a = Ack::decode(b);
    assert_eq!(a.is_some(), b.len() == Ack::LEN);
    if let Some(a) = a {
        let mut canonical = b.to_vec();
        canonical[32..40].copy_from_slice(&u64::from(b[32..40].iter().any(|&x| x != 0)).to_le_bytes());
        assert_eq!(a.encode().to_vec(), canonical);
    }
    a
}

/// Both decoders on `b`; whether each took it.
fn both(b: &[u8]) -> (bool, bool) {
    (matches!(attachment(Some(b)), Ok(Some(_))), transit_ack(b).is_some())
}

// ---------------------------------------------------------------------------------------
// The seed corpus.

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz-corpus")
}

fn generated_seeds() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let h = SeqHeader { sender: 0xfeed, seq: 12, floor: 10 };
    let seq = |s: SeqHeader| s.encode().to_vec();
    let a = Ack { sender: 0xfeed, processed: 10, taken: 9, expected: 12, gap: true };
    let mut gap2 = a.encode();
    gap2[32] = 2;
    vec![
        ("attachment", "valid.bin", seq(h)),
        ("attachment", "valid-first.bin", seq(SeqHeader { seq: 0, floor: 0, ..h })),
        ("attachment", "valid-almost-last.bin", seq(SeqHeader { seq: u64::MAX - 1, floor: 0, ..h })),
        ("attachment", "valid-sender-zero.bin", seq(SeqHeader { sender: 0, ..h })),
        ("attachment", "last-seq.bin", seq(SeqHeader { seq: u64::MAX, floor: u64::MAX, ..h })),
        ("attachment", "floor-above-seq.bin", seq(SeqHeader { seq: 1, floor: 2, ..h })),
        ("attachment", "empty.bin", Vec::new()),
        ("attachment", "one-byte-short.bin", seq(h)[..23].to_vec()),
        ("attachment", "one-byte-long.bin", [&seq(h)[..], &[0]].concat()),
        ("attachment", "twice.bin", seq(h).repeat(2)),
        ("transit_ack", "valid.bin", a.encode().to_vec()),
        ("transit_ack", "valid-gap-2.bin", gap2.to_vec()),
        ("transit_ack", "valid-all-max.bin", vec![0xff; Ack::LEN]),
        (
            "transit_ack",
            "valid-past-the-end.bin",
            Ack { processed: u64::MAX, taken: u64::MAX, expected: u64::MAX, ..a }.encode().to_vec(),
        ),
        ("transit_ack", "one-byte-short.bin", a.encode()[..39].to_vec()),
        ("transit_ack", "empty.bin", Vec::new()),
    ]
}

fn corpus() -> &'static [(String, String, Vec<u8>)] {
    static CORPUS: OnceLock<Vec<(String, String, Vec<u8>)>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut out = Vec::new();
        let dirs = std::fs::read_dir(corpus_dir()).expect("gateway/fuzz-corpus (see write_the_seed_corpus)");
        for dir in dirs.map(|d| d.expect("a corpus folder")) {
            let folder = dir.file_name().to_string_lossy().into_owned();
            for f in std::fs::read_dir(dir.path()).expect("a corpus folder").map(|f| f.expect("a corpus file")) {
                let name = f.file_name().to_string_lossy().into_owned();
                out.push((folder.clone(), name, std::fs::read(f.path()).expect("a corpus file")));
            }
        }
        out.sort();
        out
    })
}

/// Writes the seed corpus (by hand, after a change of the formats; see the top).
#[test]
#[ignore = "writes gateway/fuzz-corpus: run by hand"]
fn write_the_seed_corpus() {
    for (dir, name, bytes) in generated_seeds() {
        let d = corpus_dir().join(dir);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(name), bytes).unwrap();
    }
}

#[test]
fn the_seed_corpus_is_up_to_date_and_its_valid_seeds_are_taken() {
    let corpus = corpus();
    for (dir, name, bytes) in generated_seeds() {
        let on_disk = corpus.iter().find(|(d, n, _)| d == dir && n == name).map(|(_, _, b)| b);
        assert!(
            on_disk == Some(&bytes),
            "fuzz-corpus/{dir}/{name} is missing or stale: cargo test --release -p gateway --test attachment_fuzz -- \
             --ignored write_the_seed_corpus"
        );
    }
    for (dir, name, bytes) in corpus {
        let (number, ack) = both(bytes);
        let taken = match dir.as_str() {
            "attachment" => number,
            "transit_ack" => ack,
            other => panic!("no decoder {other}"),
        };
        assert_eq!(name.starts_with("valid"), taken, "{dir}/{name}");
    }
    assert_eq!(attachment(None), Ok(None));
}

#[test]
fn every_truncation_extension_bit_flip_and_hostile_field_of_every_seed_is_taken_or_refused() {
    for (_, _, seed) in corpus() {
        for n in 0..=seed.len() {
            both(&seed[..n]);
        }
        for extra in 1..=48 {
            both(&[&seed[..], &vec![0; extra]].concat());
            both(&[&seed[..], &vec![0xff; extra]].concat());
        }
        let mut b = seed.clone();
        for bit in 0..8 * b.len() {
            b[bit / 8] ^= 1 << (bit % 8);
            both(&b);
            b[bit / 8] ^= 1 << (bit % 8);
        }
        for at in 0..b.len().saturating_sub(7) {
            for v in HOSTILE_U64 {
                let mut m = seed.clone();
                m[at..at + 8].copy_from_slice(&v.to_le_bytes());
                both(&m);
            }
        }
    }
    // Large attachments: refused without a look at what follows the first 24 bytes.
    for len in [1 << 10, 1 << 16, (1 << 20) + 24] {
        assert_eq!(transition_number(Some(&vec![0; len])), Err(BadAttachment));
    }
}

// ---------------------------------------------------------------------------------------
// The inbox and the outbox under hostile numbers.

/// What the learner side's subscriber does with a transition's attachment (gateway's
/// `subscribe_network`): refused, or offered to the inbox; a taken one is then written (or
/// it could not be queued, and is wanted again).
fn receive(inbox: &mut Inbox, a: Option<&[u8]>, queued: bool, delivered: bool) {
    let Ok(Some(h)) = attachment(a) else { return };
    let verdict = inbox.offer(&h);
    if verdict != Verdict::Take {
        return;
    }
    // Taken: the next one wanted is exactly one more (no wrap).
    let next = inbox.ack_of(h.sender).expect("a sender just heard of").expected;
    assert_eq!(Some(next), h.seq.checked_add(1), "after {h:?}");
    if queued {
        inbox.written(&h, delivered);
        let a = inbox.ack_of(h.sender).unwrap();
        assert!(a.processed > h.seq, "written {h:?}, acknowledged {a:?}");
    } else {
        inbox.untake(&h);
        assert_eq!(inbox.ack_of(h.sender).unwrap().expected, h.seq);
    }
}

fn hostile_u64() -> impl Strategy<Value = u64> {
    prop_oneof![prop::sample::select(&HOSTILE_U64[..]), 0u64..64, any::<u64>()]
}

/// A transition's attachment from one of a few senders, or something that is none.
fn attachment_bytes() -> impl Strategy<Value = Option<Vec<u8>>> {
    let header = (prop::sample::select(&[1u64, 2, 0xfeed, u64::MAX][..]), hostile_u64(), hostile_u64())
        .prop_map(|(sender, seq, floor)| SeqHeader { sender, seq, floor }.encode().to_vec());
    prop_oneof![
        6 => header.prop_map(Some),
        1 => prop::collection::vec(any::<u8>(), 0..64).prop_map(Some),
        1 => Just(None),
    ]
}

proptest! {
    #![proptest_config(config())]

    /// Any bytes as an attachment or a `learner/ack` payload: taken or refused.
    #[test]
    fn arbitrary_attachments_are_taken_or_refused(
        b in prop_oneof![
            4 => prop::collection::vec(any::<u8>(), 0..=64),
            4 => prop::collection::vec(any::<u8>(), SeqHeader::LEN..=SeqHeader::LEN),
            2 => prop::collection::vec(any::<u8>(), Ack::LEN..=Ack::LEN),
            1 => prop::collection::vec(any::<u8>(), 0..=1 << 16),
        ],
    ) {
        both(&b);
    }

    /// A seed mutated a few times over: taken or refused.
    #[test]
    fn mutated_seeds_are_taken_or_refused(
        seed in any::<usize>(),
        edits in prop::collection::vec((any::<usize>(), hostile_u64(), 0u8..5), 1..8),
    ) {
        let seeds = corpus();
        let mut b = seeds[seed % seeds.len()].2.clone();
        for (at, v, how) in edits {
            let len = b.len();
            match how {
                0 if len > 0 => b[at % len] ^= 1 << (v % 8),
                1 if len >= 8 => b[at % (len - 7)..][..8].copy_from_slice(&v.to_le_bytes()),
                2 => b.truncate(at % (len + 1)),
                3 => b.extend_from_slice(&v.to_le_bytes()[..at % 9]),
                _ => b = seeds[at % seeds.len()].2.clone(),
            }
            both(&b);
        }
    }

    /// Hostile numbers in any order, from a few senders, some not queued: the inbox never
    /// wraps (see `receive`), and its acknowledgements stay ordered.
    #[test]
    fn hostile_numbers_never_wrap_the_inbox(
        arrivals in prop::collection::vec((attachment_bytes(), any::<bool>(), any::<bool>()), 1..64),
    ) {
        let mut inbox = Inbox::default();
        for (a, queued, delivered) in &arrivals {
            receive(&mut inbox, a.as_deref(), *queued, *delivered);
        }
        for a in inbox.acks(true) {
            prop_assert!(a.processed <= a.expected, "{:?}", a);
        }
    }

    /// Hostile acknowledgements (processed, expected past the end, u64::MAX, gaps) on an
    /// outbox that holds some: it holds at most its capacity, and puts only numbers it holds,
    /// in order.
    #[test]
    fn hostile_acknowledgements_never_wrap_the_outbox(
        cap in 1usize..64,
        steps in prop::collection::vec(
            (0usize..8, hostile_u64(), hostile_u64(), hostile_u64(), any::<bool>(), any::<bool>(), 0u64..3000),
            1..48,
        ),
    ) {
        let t0 = Instant::now();
        let mut o: Outbox<u64> = Outbox::new(7, cap);
        let mut pushed = 0u64;
        for (push, processed, taken, expected, gap, ours, ms) in steps {
            for _ in 0..push {
                o.push(pushed);
                pushed += 1;
            }
            let now = t0 + Duration::from_millis(ms);
            let sender = if ours { o.sender() } else { 8 };
            o.ack(&Ack { sender, processed, taken, expected, gap }, now);
            o.resend_if_stalled(now);
            let put = o.to_put(16, now);
            prop_assert!(o.len() <= cap);
            prop_assert_eq!(o.numbered(), pushed);
            let oldest = pushed - o.len() as u64;
            for w in put.windows(2) {
                prop_assert_eq!(w[1].0.seq, w[0].0.seq + 1);
            }
            for (h, v) in &put {
                prop_assert!(h.floor == oldest && (oldest..pushed).contains(&h.seq), "{:?} of {}..{}", h, oldest, pushed);
                prop_assert_eq!(*v, h.seq, "the transition numbered so");
            }
            if let Some((h, _)) = put.first() {
                o.unput(h.seq); // no learner host: put again later
            }
        }
    }
}

/// A sender that skips ahead (its outbox overflowed) twice by nearly 2^64: the inbox's count
/// of skipped transitions used to wrap in `reliable::Inbox::offer` (a panic in a debug
/// build, inside Zenoh's callback and with the inbox locked); it saturates. A transition
/// numbered u64::MAX is refused and counted.
#[test]
fn skipping_ahead_twice_by_nearly_2_to_the_64_does_not_wrap_the_skipped_count() {
    let mut inbox = Inbox::default();
    let far = u64::MAX - 1;
    for sender in [1, 2] {
        let h = |seq, floor| transition_number(Some(&SeqHeader { sender, seq, floor }.encode())).unwrap().unwrap();
        assert_eq!(inbox.offer(&h(0, 0)), Verdict::Take);
        assert_eq!(inbox.offer(&h(far, far)), Verdict::Take);
    }
    assert_eq!(inbox.skipped, u64::MAX);
    let max = SeqHeader { sender: 3, seq: u64::MAX, floor: u64::MAX };
    assert_eq!(inbox.offer(&max), Verdict::Gap);
    assert_eq!(inbox.refused, 1);
}
