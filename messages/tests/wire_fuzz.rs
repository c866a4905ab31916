//! Fuzzing of every decoder of `messages::wire` (and of the two `reliable` records a gateway
//! reads from the network, `SeqHeader` and `Ack`): property tests, bounded for CI.
//!
//! - Arbitrary bytes of awkward lengths (0 B to 1 MiB) and mutations of valid encodings (bit
//!   flips, truncation at every length, extension, counts set to u32::MAX / u64::MAX / 2^60,
//!   splices) never panic, and decoding never allocates more than twice what it was given:
//!   no format has a length prefix, every count comes from the payload's length, and a
//!   weights header whose layer widths multiply past a `usize` is refused.
//! - Whatever decodes re-encodes to the same bytes (padding and `gap` written canonically),
//!   and valid messages round-trip bit for bit, NaN payloads included.
//! - The seed corpus `messages/fuzz-corpus/<decoder>/*.bin` (valid encodings and known
//!   awkward inputs) is read in full: every file is fed to every decoder, mutated, and the
//!   files named `valid*` must decode with their own decoder. Regenerate it with
//!   `cargo test --release -p messages --test wire_fuzz -- --ignored write_the_seed_corpus`;
//!   a hand-made file dropped into a folder is read as well.
//!
//! Case counts: each property runs `CASES` cases (the file takes under a second in release);
//! more with the env var `PROPTEST_CASES`, e.g. `PROPTEST_CASES=100000 cargo test --release
//! -p messages --test wire_fuzz`.

use messages::reliable::{Ack, SeqHeader};
use messages::wire::{self, Wire, WireError};
use messages::{
    DurableAck, LeaderBroadcast, LearnerMetricsMsg, MAX_LAYER_WIDTHS, PROTOCOL_VERSION, RollCommand, Tick,
    TransitionMsg, UavState, WeightsHeader,
};
use nn::{Activation, MlpSpec};
use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::OnceLock;

/// Cases per property unless `PROPTEST_CASES` says otherwise.
const CASES: u32 = 4096;

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(CASES);
    // No regression files written into the source tree: a failure prints its input, and a
    // known awkward input belongs in the seed corpus.
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------------------
// The largest single allocation of this thread (the test threads run side by side).

struct Counting;

thread_local! {
    static BIGGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = BIGGEST.try_with(|b| b.set(b.get().max(size)));
}

// SAFETY: every call is handed to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// `f`'s result and the largest single allocation it made.
fn biggest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    BIGGEST.with(|b| b.set(0));
    let out = f();
    (out, BIGGEST.with(|b| b.get()))
}

// ---------------------------------------------------------------------------------------
// The decoders.

/// What a decoder made of some bytes: Err, or Ok with the value's encoding.
type Outcome = Result<Vec<u8>, String>;

/// A decoder under test, by the name of its corpus folder.
struct Decoder {
    name: &'static str,
    run: fn(&[u8]) -> Outcome,
    /// The bytes a decodable input re-encodes to (padding zeroed, `gap` as 0 or 1).
    canonical: fn(&[u8]) -> Vec<u8>,
}

fn as_is(b: &[u8]) -> Vec<u8> {
    b.to_vec()
}

/// Zeroes `pad` (a byte range) of every `size`-byte record.
fn zero_pad(b: &[u8], size: usize, pad: std::ops::Range<usize>) -> Vec<u8> {
    let mut v = b.to_vec();
    for r in v.chunks_mut(size) {
        r[pad.clone()].fill(0);
    }
    v
}

/// The most a decoder may allocate at once for `b`: what it holds of it, twice over while a
/// vector grows, and a few records' worth of first capacity.
fn bound(b: &[u8]) -> usize {
    2 * b.len() + 4096
}

fn record<T: Wire>(b: &[u8], check: fn(&T)) -> Outcome {
    let (decoded, biggest) = biggest_allocation(|| T::decode(b));
    assert!(biggest <= bound(b), "{}: {biggest} bytes allocated for {} bytes", T::NAME, b.len());
    let m = decoded.map_err(|e| e.to_string())?;
    check(&m);
    Ok(m.encode())
}

fn transition_views(t: &TransitionMsg) {
    let inputs = t.inputs as usize;
    assert_eq!(t.observation().map(<[f32]>::len), (inputs <= messages::MAX_OBSERVATION).then_some(inputs));
    assert_eq!(t.next_observation().map(<[f32]>::len), t.observation().map(<[f32]>::len));
    if let Some(h) = t.seq_header() {
        assert_eq!((h.sender, h.seq, h.floor), (t.sender, t.seq, t.floor));
    }
}

/// A decoded header's shape: what the follower checks (`weights::spec_of`) agrees with the
/// checked parameter count.
fn header_shape(h: &WeightsHeader) {
    if let (Ok(spec), Some(count)) = (messages::weights::spec_of(h), wire::weights_param_count(h)) {
        assert_eq!(spec.num_params(), count);
    }
}

fn ack_records(a: &DurableAck) {
    let back = DurableAck::of(a.follower, &a.ack());
    assert_eq!((back.sender, back.durable, back.expected, back.taken), (a.sender, a.durable, a.expected, a.taken));
}

fn states(b: &[u8]) -> Outcome {
    let (decoded, biggest) = biggest_allocation(|| wire::decode_states(b));
    assert!(biggest <= bound(b), "states: {biggest} bytes allocated for {} bytes", b.len());
    let s = decoded.map_err(|e| e.to_string())?;
    assert_eq!(s.len() * UavState::SIZE, b.len());
    Ok(wire::encode_states(&s))
}

fn acks(b: &[u8]) -> Outcome {
    let (decoded, biggest) = biggest_allocation(|| wire::decode_acks(b));
    assert!(biggest <= bound(b), "acks: {biggest} bytes allocated for {} bytes", b.len());
    let a = decoded.map_err(|e| e.to_string())?;
    assert_eq!(a.len() * DurableAck::SIZE, b.len());
    Ok(wire::encode_acks(&a))
}

fn weights(b: &[u8]) -> Outcome {
    let (decoded, biggest) = biggest_allocation(|| wire::decode_weights(b));
    assert!(biggest <= bound(b), "weights: {biggest} bytes allocated for {} bytes", b.len());
    let (h, params) = decoded.map_err(|e| e.to_string())?;
    assert_eq!(WeightsHeader::SIZE + 4 * params.len(), b.len());
    header_shape(&h);
    // What decodes has a parameter count that fits (or describes no network).
    assert!(wire::weights_param_count(&h).is_some() || !(2..=MAX_LAYER_WIDTHS).contains(&(h.layers as usize)));
    Ok(wire::encode_weights(&h, &params))
}

fn seq_header(b: &[u8]) -> Outcome {
    let h = SeqHeader::decode(b).ok_or("not a SeqHeader")?;
    assert!(h.floor <= h.seq);
    Ok(h.encode().to_vec())
}

fn transit_ack(b: &[u8]) -> Outcome {
    Ok(Ack::decode(b).ok_or("not an Ack")?.encode().to_vec())
}

/// The `gap` u64 of an `Ack` decodes to a bool: any non-zero value re-encodes as 1.
fn ack_gap_canonical(b: &[u8]) -> Vec<u8> {
    let mut v = b.to_vec();
    if v.len() == Ack::LEN && v[32..40].iter().any(|&x| x != 0) {
        v[32..40].copy_from_slice(&1u64.to_le_bytes());
    }
    v
}

const DECODERS: &[Decoder] = &[
    Decoder {
        name: "uav_state",
        run: |b| record::<UavState>(b, |_| {}),
        canonical: |b| zero_pad(b, UavState::SIZE, 36..40),
    },
    Decoder { name: "leader_broadcast", run: |b| record::<LeaderBroadcast>(b, |_| {}), canonical: as_is },
    Decoder {
        name: "roll_command",
        run: |b| record::<RollCommand>(b, |_| {}),
        canonical: |b| zero_pad(b, RollCommand::SIZE, 36..40),
    },
    Decoder { name: "transition", run: |b| record::<TransitionMsg>(b, transition_views), canonical: as_is },
    Decoder { name: "durable_ack", run: |b| record::<DurableAck>(b, ack_records), canonical: as_is },
    Decoder { name: "weights_header", run: |b| record::<WeightsHeader>(b, header_shape), canonical: as_is },
    Decoder {
        name: "learner_metrics",
        run: |b| record::<LearnerMetricsMsg>(b, |_| {}),
        canonical: |b| zero_pad(b, LearnerMetricsMsg::SIZE, 4..8),
    },
    Decoder { name: "states", run: states, canonical: |b| zero_pad(b, UavState::SIZE, 36..40) },
    Decoder { name: "acks", run: acks, canonical: as_is },
    Decoder { name: "weights", run: weights, canonical: as_is },
    Decoder { name: "seq_header", run: seq_header, canonical: as_is },
    Decoder { name: "transit_ack", run: transit_ack, canonical: ack_gap_canonical },
];

/// Every decoder on `b`: none panics (the test fails if one does), none allocates more
/// than twice `b`, and what decodes re-encodes to `b` (canonically). The names of the
/// decoders that took it.
fn every_decoder(b: &[u8]) -> Vec<&'static str> {
    let mut took = Vec::new();
    for d in DECODERS {
        if let Ok(again) = (d.run)(b) {
            assert!(again == (d.canonical)(b), "{}: {} bytes decode but re-encode otherwise", d.name, b.len());
            took.push(d.name);
        }
    }
    took
}

// ---------------------------------------------------------------------------------------
// The seed corpus.

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz-corpus")
}

fn tick(flags: u32) -> Tick {
    Tick { protocol: PROTOCOL_VERSION, family: messages::FAMILY_TRAIN, seed: 7, episode: 3, step: 29, flags }
}

/// A NaN with a payload, infinities, -0 and a subnormal: floats that must survive bit for bit.
const ODD_F64: [f64; 5] = [f64::from_bits(0x7ff8_dead_beef_0001), f64::INFINITY, -0.0, 5e-324, f64::NEG_INFINITY];

fn odd_f32(i: usize) -> f32 {
    [f32::from_bits(0xffc0_1234), f32::INFINITY, -0.0, 1e-45, f32::NEG_INFINITY, f32::MAX][i % 6]
}

fn cacla() -> MlpSpec {
    MlpSpec::cacla(6, Activation::Tanh)
}

/// The seeds the corpus holds: (folder, file name, bytes). Folders are decoders' names;
/// files named `valid*` decode with their folder's decoder.
fn generated_seeds() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let mut out = Vec::new();
    // The usual awkward ones of a fixed-size record of `size` bytes, from a valid one.
    let mut fixed = |dir: &'static str, valid: Vec<u8>, odd: Vec<u8>, max: Vec<u8>| {
        let size = valid.len();
        let mut other = valid.clone();
        other[..4].copy_from_slice(&(PROTOCOL_VERSION - 1).to_le_bytes());
        out.push((dir, "valid.bin", valid.clone()));
        out.push((dir, "valid-odd-values.bin", odd));
        out.push((dir, "valid-max-fields.bin", max));
        out.push((dir, "other-protocol.bin", other));
        out.push((dir, "one-byte-short.bin", valid[..size - 1].to_vec()));
        out.push((dir, "one-byte-long.bin", [&valid[..], &[0]].concat()));
        out.push((dir, "all-ones.bin", vec![0xff; size]));
    };
    let s = UavState { tick: tick(1), uav: 2, _pad: 0, x: 120.5, y: -33.0, psi: 0.3, phi: -0.1, airspeed: 10.2 };
    let [x, y, psi, phi, airspeed] = ODD_F64;
    let max_tick = Tick {
        protocol: PROTOCOL_VERSION,
        family: u32::MAX,
        seed: u64::MAX,
        episode: u64::MAX,
        step: u32::MAX,
        flags: u32::MAX,
    };
    fixed(
        "uav_state",
        s.encode(),
        UavState { x, y, psi, phi, airspeed, ..s }.encode(),
        UavState { tick: max_tick, uav: u32::MAX, ..s }.encode(),
    );
    let b = LeaderBroadcast { tick: tick(0), x: 1.0, y: 2.0, psi: 3.0, phi: 0.1, setpoint: 0.5 };
    fixed(
        "leader_broadcast",
        b.encode(),
        LeaderBroadcast { x, y, psi, phi, setpoint: airspeed, ..b }.encode(),
        LeaderBroadcast { tick: max_tick, ..b }.encode(),
    );
    let c = RollCommand { tick: tick(0), uav: 3, _pad: 0, setpoint: 0.2, action: -0.1, weights_version: 8 };
    fixed(
        "roll_command",
        c.encode(),
        RollCommand { setpoint: x, action: y, ..c }.encode(),
        RollCommand { tick: max_tick, uav: u32::MAX, weights_version: u64::MAX, ..c }.encode(),
    );
    let mut t = TransitionMsg {
        tick: tick(8),
        follower: 4,
        action: 0.25,
        reward: -3.5,
        weights_version: 99,
        sender: 0xfeed,
        seq: 12,
        floor: 10,
        ..Default::default()
    };
    let wide: Vec<f64> = (0..26).map(|i| i as f64 * 0.5).collect();
    let next: Vec<f64> = wide.iter().map(|v| -v).collect();
    t.set_observations(&wide, &next);
    let mut odd = t;
    odd.z = std::array::from_fn(odd_f32);
    odd.z_next = std::array::from_fn(|i| odd_f32(i + 1));
    odd.inputs = 47; // one more than it holds: no observation
    let max = TransitionMsg {
        tick: max_tick,
        follower: u32::MAX,
        inputs: u32::MAX,
        weights_version: u64::MAX,
        sender: u64::MAX,
        seq: u64::MAX,
        floor: u64::MAX,
        ..t
    };
    fixed("transition", t.encode(), odd.encode(), max.encode());
    let a = DurableAck {
        protocol: PROTOCOL_VERSION,
        follower: 2,
        sender: 0xfeed,
        durable: 3,
        taken: 4,
        expected: 5,
        gap: 1,
    };
    let max_ack = DurableAck {
        follower: u32::MAX,
        sender: u64::MAX,
        durable: u64::MAX,
        taken: u64::MAX,
        expected: u64::MAX,
        gap: u64::MAX,
        ..a
    };
    fixed("durable_ack", a.encode(), DurableAck { gap: 7, durable: 9, ..a }.encode(), max_ack.encode());
    let h = messages::weights::header(&cacla(), 5, 0.2);
    let max_h = WeightsHeader {
        version: u64::MAX,
        layout_hash: u64::MAX,
        sizes: [u32::MAX; MAX_LAYER_WIDTHS],
        layers: u32::MAX,
        hidden: u32::MAX,
        output: u32::MAX,
        ..h
    };
    fixed("weights_header", h.encode(), WeightsHeader { sigma: x, ..h }.encode(), max_h.encode());
    let m = LearnerMetricsMsg {
        protocol: PROTOCOL_VERSION,
        episode: 4,
        step: 29,
        follower: 1,
        updates: 10,
        td_variance: 0.5,
        episode_g: -2.0,
        ..Default::default()
    };
    let odd_m = LearnerMetricsMsg {
        td_variance: x,
        actor_loss: odd_f32(0),
        critic_loss: odd_f32(1),
        td_abs_mean: odd_f32(2),
        episode_g: odd_f32(3),
        ..m
    };
    let max_m = LearnerMetricsMsg {
        episode: u64::MAX,
        step: u32::MAX,
        follower: u32::MAX,
        updates: u64::MAX,
        transitions: u64::MAX,
        episodes: u64::MAX,
        weights_version: u64::MAX,
        policy_lag: u64::MAX,
        rejected: u64::MAX,
        actor_buffer: u64::MAX,
        critic_buffer: u64::MAX,
        ..m
    };
    fixed("learner_metrics", m.encode(), odd_m.encode(), max_m.encode());

    let three: Vec<UavState> = (0..3).map(|uav| UavState { uav, ..s }).collect();
    let states = wire::encode_states(&three);
    let mut second_other = three.clone();
    second_other[1].tick.protocol = PROTOCOL_VERSION + 1;
    let mut pad_set = states.clone();
    pad_set[36] = 0xaa; // ignored on reading
    out.push(("states", "valid-three-uavs.bin", states.clone()));
    out.push(("states", "valid-one-uav.bin", s.encode()));
    out.push(("states", "valid-pad-set.bin", pad_set));
    out.push(("states", "second-other-protocol.bin", wire::encode_states(&second_other)));
    out.push(("states", "one-byte-short.bin", states[..states.len() - 1].to_vec()));
    out.push(("states", "empty.bin", Vec::new()));

    let two = [a, DurableAck { follower: 3, sender: 0xbeef, ..a }];
    let encoded = wire::encode_acks(&two);
    out.push(("acks", "valid-two.bin", encoded.clone()));
    out.push(("acks", "valid-max.bin", max_ack.encode()));
    out.push(("acks", "one-byte-long.bin", [&encoded[..], &[0]].concat()));
    out.push(("acks", "empty.bin", Vec::new()));

    let params: Vec<f32> = (0..cacla().num_params()).map(|i| (i as f32 * 0.37).sin()).collect();
    let blob = wire::encode_weights(&h, &params);
    out.push(("weights", "valid-cacla-6-32-1.bin", blob.clone()));
    out.push(("weights", "valid-header-only.bin", h.encode()));
    out.push(("weights", "two-bytes-long.bin", [&blob[..], &[0, 0]].concat()));
    out.push(("weights", "header-short.bin", h.encode()[..71].to_vec()));
    // Layer widths whose parameter count wraps to exactly 0 unless checked, with the layout
    // hash a follower accepts: refused.
    let huge = MlpSpec { sizes: vec![u32::MAX as usize, u32::MAX as usize, 1], ..cacla() };
    let wrap = messages::weights::header(&huge, 6, 0.2);
    out.push(("weights", "widths-overflow-to-zero.bin", wrap.encode()));
    out.push(("weights", "widths-all-max.bin", wire::encode_weights(&WeightsHeader { layers: 8, ..max_h }, &[1.0; 3])));

    let sh = SeqHeader { sender: 0xfeed, seq: 12, floor: 10 };
    out.push(("seq_header", "valid.bin", sh.encode().to_vec()));
    out.push((
        "seq_header",
        "valid-last-seq.bin",
        SeqHeader { seq: u64::MAX, floor: u64::MAX, ..sh }.encode().to_vec(),
    ));
    out.push(("seq_header", "floor-above-seq.bin", SeqHeader { seq: 1, floor: 2, ..sh }.encode().to_vec()));
    out.push(("seq_header", "one-byte-short.bin", sh.encode()[..23].to_vec()));
    let ta = Ack { sender: 0xfeed, processed: 10, taken: 9, expected: 12, gap: true };
    out.push(("transit_ack", "valid.bin", ta.encode().to_vec()));
    let mut gap2 = ta.encode();
    gap2[32] = 2; // decodes as a gap, re-encodes as 1
    out.push(("transit_ack", "valid-gap-2.bin", gap2.to_vec()));
    out.push(("transit_ack", "valid-all-max.bin", vec![0xff; Ack::LEN]));
    out.push(("transit_ack", "one-byte-long.bin", [&ta.encode()[..], &[0]].concat()));
    out
}

/// Every file of the corpus in the repository: (folder, file name, bytes), sorted.
fn corpus() -> &'static [(String, String, Vec<u8>)] {
    static CORPUS: OnceLock<Vec<(String, String, Vec<u8>)>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut out = Vec::new();
        let dirs = std::fs::read_dir(corpus_dir()).expect("messages/fuzz-corpus (see write_the_seed_corpus)");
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

/// Writes the seed corpus (run by hand after a change of the formats; see the top).
#[test]
#[ignore = "writes messages/fuzz-corpus: run by hand"]
fn write_the_seed_corpus() {
    for (dir, name, bytes) in generated_seeds() {
        let d = corpus_dir().join(dir);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(name), bytes).unwrap();
    }
}

#[test]
fn the_seed_corpus_is_up_to_date_and_its_valid_seeds_decode() {
    let corpus = corpus();
    for (dir, name, bytes) in generated_seeds() {
        let on_disk = corpus.iter().find(|(d, n, _)| d == dir && n == name).map(|(_, _, b)| b);
        assert!(
            on_disk == Some(&bytes),
            "fuzz-corpus/{dir}/{name} is missing or stale: cargo test --release -p messages --test wire_fuzz -- \
             --ignored write_the_seed_corpus"
        );
    }
    let total: usize = corpus.iter().map(|(_, _, b)| b.len()).sum();
    assert!(total < 32 * 1024, "the corpus is {total} bytes: keep it small");
    for (dir, name, bytes) in corpus {
        let decoder = DECODERS.iter().find(|d| d.name == dir).unwrap_or_else(|| panic!("no decoder {dir}"));
        let took = every_decoder(bytes);
        assert_eq!(name.starts_with("valid"), took.contains(&decoder.name), "{dir}/{name}: decoded by {took:?}");
    }
}

// ---------------------------------------------------------------------------------------
// Mutations of the seeds, exhaustive where that is cheap.

/// Values a hostile count or length field takes.
const HOSTILE_U64: [u64; 6] = [0, 1, u64::MAX, u64::MAX - 1, 1 << 60, 1 << 32];
const HOSTILE_U32: [u32; 5] = [0, 1, u32::MAX, u32::MAX - 1, 1 << 31];

#[test]
fn every_truncation_and_extension_of_every_seed_is_decoded_or_refused() {
    for (_, _, seed) in corpus() {
        for n in 0..=seed.len() {
            every_decoder(&seed[..n]);
        }
        // Extended by zeros, by itself, by the next record's worth.
        for extra in [1, 2, 3, 4, 7, 8, 24, 40, 48, 64, 72, 80, 112, 448] {
            every_decoder(&[&seed[..], &vec![0; extra]].concat());
            every_decoder(&[&seed[..], &vec![0xff; extra]].concat());
        }
        every_decoder(&seed.repeat(2));
        every_decoder(&seed.repeat(3));
    }
}

#[test]
fn every_bit_flip_and_hostile_field_of_every_seed_is_decoded_or_refused() {
    for (_, _, seed) in corpus() {
        let mut b = seed.clone();
        for bit in 0..8 * b.len() {
            b[bit / 8] ^= 1 << (bit % 8);
            every_decoder(&b);
            b[bit / 8] ^= 1 << (bit % 8);
        }
        for at in (0..b.len()).step_by(4) {
            for v in HOSTILE_U32 {
                if at + 4 <= b.len() {
                    let mut m = seed.clone();
                    m[at..at + 4].copy_from_slice(&v.to_le_bytes());
                    every_decoder(&m);
                }
            }
            for v in HOSTILE_U64 {
                if at + 8 <= b.len() {
                    let mut m = seed.clone();
                    m[at..at + 8].copy_from_slice(&v.to_le_bytes());
                    every_decoder(&m);
                }
            }
        }
    }
}

/// A few large inputs: 1 MiB of zeros, of 0xff, of noise, and of valid records.
#[test]
fn a_mebibyte_of_anything_is_decoded_or_refused_without_a_second_copy() {
    const MIB: usize = 1 << 20;
    let mut noise = vec![0u8; MIB + 1];
    fill(&mut noise, 0x5eed);
    for b in [vec![0u8; MIB], vec![0xff; MIB], noise.clone(), noise[..MIB - 1].to_vec(), noise] {
        every_decoder(&b);
    }
    let s = UavState { tick: tick(0), ..Default::default() };
    let many = wire::encode_states(&vec![s; MIB / UavState::SIZE]);
    // (As a weights blob too: a header of protocol 4 and no network, then parameters.)
    assert!(every_decoder(&many).contains(&"states"));
    let a = DurableAck { protocol: PROTOCOL_VERSION, ..Default::default() };
    assert!(every_decoder(&wire::encode_acks(&vec![a; MIB / DurableAck::SIZE])).contains(&"acks"));
    let h = WeightsHeader { protocol: PROTOCOL_VERSION, ..Default::default() };
    let blob = wire::encode_weights(&h, &vec![0.5; (MIB - WeightsHeader::SIZE) / 4]);
    assert_eq!(blob.len(), MIB);
    assert_eq!(every_decoder(&blob), ["weights"]);
}

/// Fills `b` with a deterministic stream (splitmix64).
fn fill(b: &mut [u8], seed: u64) {
    let mut x = seed;
    for chunk in b.chunks_mut(8) {
        x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        chunk.copy_from_slice(&z.to_le_bytes()[..chunk.len()]);
    }
}

// ---------------------------------------------------------------------------------------
// Properties.

/// The record sizes (and the weights blob's 4-byte step) the lengths cluster around.
const SIZES: [usize; 10] = [4, 24, 40, 48, 64, 72, 76, 80, 112, 448];

/// Lengths a decoder finds awkward: small ones, multiples of a record size give or take a
/// byte, and now and then a large one (up to 1 MiB).
fn awkward_len() -> impl Strategy<Value = usize> {
    prop_oneof![
        6 => 0usize..=600,
        6 => (0usize..=40, prop::sample::select(&SIZES[..]), -1isize..=1)
            .prop_map(|(k, size, d)| (k * size).saturating_add_signed(d)),
        1 => (1usize << 14)..=(1 << 20),
    ]
}

/// Bytes of an awkward length; often with the protocol version where a record has it, so
/// that decoding goes past the first check.
fn awkward_bytes() -> impl Strategy<Value = Vec<u8>> {
    (awkward_len(), any::<u64>(), prop::sample::select(&[0usize, 24, 32, 40, 48, 64, 72, 80, 112, 448][..])).prop_map(
        |(len, seed, stride)| {
            let mut b = vec![0u8; len];
            fill(&mut b, seed);
            if stride > 0 && seed % 3 != 0 {
                for at in (0..len.saturating_sub(3)).step_by(stride) {
                    b[at..at + 4].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
                }
            }
            b
        },
    )
}

#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize),
    SetByte(usize, u8),
    SetU32(usize, u32),
    SetU64(usize, u64),
    Truncate(usize),
    Extend(Vec<u8>),
    /// Another seed's bytes in place from a position on.
    Splice(usize, usize),
    Repeat(u8),
    Remove(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => any::<usize>().prop_map(Mutation::FlipBit),
        2 => (any::<usize>(), any::<u8>()).prop_map(|(at, v)| Mutation::SetByte(at, v)),
        3 => (any::<usize>(), prop_oneof![prop::sample::select(&HOSTILE_U32[..]), any::<u32>()])
            .prop_map(|(at, v)| Mutation::SetU32(at, v)),
        3 => (any::<usize>(), prop_oneof![prop::sample::select(&HOSTILE_U64[..]), any::<u64>()])
            .prop_map(|(at, v)| Mutation::SetU64(at, v)),
        2 => any::<usize>().prop_map(Mutation::Truncate),
        2 => prop::collection::vec(any::<u8>(), 1..200).prop_map(Mutation::Extend),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(other, at)| Mutation::Splice(other, at)),
        1 => (2u8..5).prop_map(Mutation::Repeat),
        1 => (any::<usize>(), 1usize..100).prop_map(|(at, n)| Mutation::Remove(at, n)),
    ]
}

fn mutate(b: &mut Vec<u8>, m: &Mutation, seeds: &[(String, String, Vec<u8>)]) {
    let at = |i: usize, room: usize| if b.len() > room { Some(i % (b.len() - room)) } else { None };
    match *m {
        Mutation::FlipBit(i) => {
            if let Some(i) = at(i, 0) {
                b[i] ^= 1 << (i % 8);
            }
        }
        Mutation::SetByte(i, v) => {
            if let Some(i) = at(i, 0) {
                b[i] = v;
            }
        }
        Mutation::SetU32(i, v) => {
            if let Some(i) = at(i, 3) {
                // Mostly at a field's offset (every field is 4-byte aligned).
                let i = if v % 2 == 0 { i & !3 } else { i };
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::SetU64(i, v) => {
            if let Some(i) = at(i, 7) {
                let i = if v % 2 == 0 { i & !3 } else { i };
                b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::Truncate(n) => b.truncate(n % (b.len() + 1)),
        Mutation::Extend(ref more) => b.extend_from_slice(more),
        Mutation::Splice(other, i) => {
            let other = &seeds[other % seeds.len()].2;
            let i = i % (b.len() + 1);
            b.truncate(i);
            b.extend_from_slice(other);
        }
        Mutation::Repeat(k) => {
            if b.len() < 1 << 16 {
                *b = b.repeat(k as usize);
            }
        }
        Mutation::Remove(i, n) => {
            if let Some(i) = at(i, 0) {
                b.drain(i..(i + n).min(b.len()));
            }
        }
    }
}

/// Bytes `b` with the protocol version and pads as a valid record of `size` has them.
fn as_valid_record(mut b: Vec<u8>, pad: Option<std::ops::Range<usize>>) -> Vec<u8> {
    b[..4].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    if let Some(p) = pad {
        b[p].fill(0);
    }
    b
}

fn random_bytes(len: usize) -> impl Strategy<Value = Vec<u8>> {
    any::<u64>().prop_map(move |seed| {
        let mut b = vec![0u8; len];
        fill(&mut b, seed);
        b
    })
}

/// The `#[repr(C)]` bytes of a value (PROTOCOL.md: the wire layout is the in-memory one).
fn raw<T: Copy>(v: &T) -> Vec<u8> {
    // SAFETY: reading size_of::<T>() bytes of a live value; the types have explicit padding
    // fields, so every byte is initialised.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, std::mem::size_of::<T>()) }.to_vec()
}

/// A valid record from any bytes of its size: decodes, re-encodes to the same bytes, and
/// is those bytes in memory (every field value, every float bit pattern).
fn round_trip<T: Wire + Copy>(b: Vec<u8>, pad: Option<std::ops::Range<usize>>) {
    let b = as_valid_record(b, pad);
    let m = T::decode(&b).unwrap_or_else(|e| panic!("{}: {e}", T::NAME));
    assert_eq!(m.encode(), b, "{}", T::NAME);
    #[cfg(target_endian = "little")]
    assert_eq!(raw(&m), b, "{}", T::NAME);
}

/// Small actor shapes (2-8 widths of 1-40), their activations.
fn small_spec() -> impl Strategy<Value = MlpSpec> {
    let act = || prop::sample::select(&[Activation::Relu, Activation::Tanh, Activation::Identity][..]);
    (prop::collection::vec(1usize..=40, 2..=MAX_LAYER_WIDTHS), act(), act())
        .prop_map(|(sizes, hidden, output)| MlpSpec { sizes, hidden, output })
}

proptest! {
    #![proptest_config(config())]

    /// (a) Arbitrary bytes of awkward lengths: every decoder answers, none panics or
    /// allocates more than twice the input.
    #[test]
    fn arbitrary_bytes_are_decoded_or_refused(b in awkward_bytes()) {
        every_decoder(&b);
    }

    /// (b) A seed of the corpus, mutated a few times: every decoder answers.
    #[test]
    fn mutated_seeds_are_decoded_or_refused(
        seed in any::<usize>(),
        mutations in prop::collection::vec(mutation(), 1..8),
    ) {
        let seeds = corpus();
        let mut b = seeds[seed % seeds.len()].2.clone();
        for m in &mutations {
            mutate(&mut b, m, seeds);
            every_decoder(&b);
        }
    }

    /// (c) Every valid record round-trips bit for bit (NaN payloads included).
    #[test]
    fn valid_records_round_trip_bit_for_bit(
        s in random_bytes(UavState::SIZE),
        b in random_bytes(LeaderBroadcast::SIZE),
        c in random_bytes(RollCommand::SIZE),
        t in random_bytes(TransitionMsg::SIZE),
        a in random_bytes(DurableAck::SIZE),
        h in random_bytes(WeightsHeader::SIZE),
        m in random_bytes(LearnerMetricsMsg::SIZE),
    ) {
        round_trip::<UavState>(s, Some(36..40));
        round_trip::<LeaderBroadcast>(b, None);
        round_trip::<RollCommand>(c, Some(36..40));
        round_trip::<TransitionMsg>(t, None);
        round_trip::<DurableAck>(a, None);
        // A header whose widths overflow is refused only as part of a blob: alone it decodes.
        round_trip::<WeightsHeader>(h, None);
        round_trip::<LearnerMetricsMsg>(m, Some(4..8));
    }

    /// (c) Slices of valid states and acknowledgements round-trip; one record of another
    /// protocol anywhere refuses the slice.
    #[test]
    fn valid_slices_round_trip_and_one_bad_record_refuses_them(
        n in 1usize..40,
        seed in any::<u64>(),
        bad in any::<usize>(),
    ) {
        let mut b = vec![0u8; n * UavState::SIZE];
        fill(&mut b, seed);
        let states: Vec<u8> = b.chunks(UavState::SIZE).flat_map(|r| as_valid_record(r.to_vec(), Some(36..40))).collect();
        let decoded = wire::decode_states(&states).unwrap();
        prop_assert_eq!(decoded.len(), n);
        prop_assert_eq!(wire::encode_states(&decoded), states.clone());
        let mut acks = vec![0u8; n * DurableAck::SIZE];
        fill(&mut acks, seed ^ 1);
        let acks: Vec<u8> = acks.chunks(DurableAck::SIZE).flat_map(|r| as_valid_record(r.to_vec(), None)).collect();
        prop_assert_eq!(wire::encode_acks(&wire::decode_acks(&acks).unwrap()), acks.clone());
        let (mut states, mut acks) = (states, acks);
        let i = bad % n;
        states[i * UavState::SIZE] ^= 0x40;
        acks[i * DurableAck::SIZE] ^= 0x40;
        prop_assert!(matches!(wire::decode_states(&states), Err(WireError::Protocol(..))));
        prop_assert!(matches!(wire::decode_acks(&acks), Err(WireError::Protocol(..))));
    }

    /// (c) A weights blob of any small actor round-trips bit for bit, its shape with it, and
    /// the checked parameter count is the network's.
    #[test]
    fn weights_blobs_round_trip_with_their_shape(
        spec in small_spec(),
        version in any::<u64>(),
        sigma_bits in any::<u64>(),
        seed in any::<u64>(),
    ) {
        let h = messages::weights::header(&spec, version, f64::from_bits(sigma_bits));
        prop_assert_eq!(wire::weights_param_count(&h), Some(spec.num_params()));
        let mut bytes = vec![0u8; 4 * spec.num_params()];
        fill(&mut bytes, seed);
        let params: Vec<f32> = bytes.chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        let blob = wire::encode_weights(&h, &params);
        let (h2, p2) = wire::decode_weights(&blob).unwrap();
        prop_assert_eq!(wire::encode_weights(&h2, &p2), blob);
        prop_assert_eq!(messages::weights::spec_of(&h2), Ok(spec));
    }

    /// Layer widths of any u32 values: the checked count is the exact one (computed in
    /// u128), or None when that does not fit; a blob whose count overflows is refused.
    #[test]
    fn the_parameter_count_of_any_widths_is_exact_or_refused(
        widths in prop::collection::vec(prop_oneof![any::<u32>(), prop::sample::select(&HOSTILE_U32[..]), 0u32..300], 2..=MAX_LAYER_WIDTHS),
    ) {
        let mut sizes = [0u32; MAX_LAYER_WIDTHS];
        sizes[..widths.len()].copy_from_slice(&widths);
        let h = WeightsHeader { protocol: PROTOCOL_VERSION, layers: widths.len() as u32, sizes, ..Default::default() };
        let exact: u128 = widths.windows(2).map(|w| w[1] as u128 * (w[0] as u128 + 1)).sum();
        let count = wire::weights_param_count(&h);
        prop_assert_eq!(count, usize::try_from(exact).ok());
        let decoded = wire::decode_weights(&h.encode());
        prop_assert_eq!(decoded.is_err(), count.is_none());
    }
}
