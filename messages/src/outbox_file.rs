//! A follower's outbox that outlives its process: every transition is written to a file
//! before it is sent, so a follower killed with SIGKILL and started again resumes with the
//! same sender number and everything the learner had not made durable (nothing is lost with
//! it, and the learner takes each transition once: it knows the numbers).
//!
//! What survives is what reached the kernel: each record is one `write` of the whole record,
//! done before the transition goes to the learner, so a killed process leaves every record it
//! sent (a crash of the machine is out of scope: no `fsync`).
//!
//! Layout (little-endian): a 64-byte header, then records of [`RECORD_LEN`] bytes.
//! - header: magic `FLOCKOB1`, protocol u32, follower u32, run-id hash u64 (FNV-1a of the run
//!   id), sender u64, front u64 (every number below it is durable at the learner),
//!   record length u32, CRC-32 of the 44 bytes before it, 12 bytes zero;
//! - record: seq u64, CRC-32 u32 of seq and payload, payload length u32, the transition as
//!   PROTOCOL.md's `learner/transition` record.
//!
//! Reopened, a file of another run, protocol, follower or record length is refused with a
//! message and the follower starts empty (what it held is counted as dropped); a record
//! whose checksum fails, or that is cut short, is counted and never replayed, and neither is
//! anything before it (a sender's numbers must have no hole).

use crate::TransitionMsg;
use crate::wire::Wire;
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"FLOCKOB1";
const HEADER_LEN: usize = 64;
/// One record: seq, checksum, length, and the transition.
pub const RECORD_LEN: usize = 16 + TransitionMsg::SIZE;
/// Records forgotten (durable) before the file is written anew without them, at least.
const COMPACT_AFTER: u64 = 8192;

/// Whose outbox a file is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutboxOwner {
    /// The run's id (only its hash is kept).
    pub run_id: String,
    /// The follower's UAV id.
    pub follower: u32,
    /// The protocol version its transitions are of.
    pub protocol: u32,
}

/// What a reopened file gave back.
#[derive(Debug, Default)]
pub struct Restored {
    /// The sender number to go on with (None: nothing to resume, a new one is drawn).
    pub sender: Option<u64>,
    /// The number of the first transition in `held`.
    pub front: u64,
    /// Every transition not yet durable, in order.
    pub held: VecDeque<TransitionMsg>,
    /// Why a file that was there was not taken (another run, protocol, follower), if so.
    pub refused: Option<String>,
    /// Transitions of the file not replayed: a refused file's, and those before (and at) a
    /// record that failed its checksum or was cut short.
    pub dropped: u64,
    /// Records that failed their checksum or were cut short.
    pub corrupt: u64,
}

/// The open file of one follower's outbox.
#[derive(Debug)]
pub struct OutboxFile {
    path: PathBuf,
    file: File,
    header: Header,
    /// The number of the file's first record.
    first: u64,
    /// The number the next record gets.
    next: u64,
}

#[derive(Debug, Clone, Copy)]
struct Header {
    protocol: u32,
    follower: u32,
    run: u64,
    sender: u64,
    front: u64,
}

/// An outbox file could not be opened or written.
#[derive(Debug, thiserror::Error)]
#[error("the outbox file {path}: {source}")]
pub struct OutboxFileError {
    path: PathBuf,
    source: std::io::Error,
}

fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

impl Header {
    fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(MAGIC);
        b[8..12].copy_from_slice(&self.protocol.to_le_bytes());
        b[12..16].copy_from_slice(&self.follower.to_le_bytes());
        b[16..24].copy_from_slice(&self.run.to_le_bytes());
        b[24..32].copy_from_slice(&self.sender.to_le_bytes());
        b[32..40].copy_from_slice(&self.front.to_le_bytes());
        b[40..44].copy_from_slice(&(RECORD_LEN as u32).to_le_bytes());
        let crc = crc32fast::hash(&b[..44]);
        b[44..48].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// The header, or why it is none of this layout's.
    fn decode(b: &[u8]) -> Result<Header, String> {
        if b.len() < HEADER_LEN || &b[0..8] != MAGIC {
            return Err("not a flock outbox file".into());
        }
        let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        if crc32fast::hash(&b[..44]) != u32_at(44) {
            return Err("its header fails its checksum".into());
        }
        if u32_at(40) as usize != RECORD_LEN {
            return Err(format!("records of {} bytes, not {RECORD_LEN}", u32_at(40)));
        }
        Ok(Header { protocol: u32_at(8), follower: u32_at(12), run: u64_at(16), sender: u64_at(24), front: u64_at(32) })
    }
}

fn record(seq: u64, t: &TransitionMsg) -> Vec<u8> {
    let payload = t.encode();
    let mut r = Vec::with_capacity(RECORD_LEN);
    r.extend_from_slice(&seq.to_le_bytes());
    let mut h = crc32fast::Hasher::new();
    h.update(&seq.to_le_bytes());
    h.update(&payload);
    r.extend_from_slice(&h.finalize().to_le_bytes());
    r.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    r.extend_from_slice(&payload);
    r
}

/// One record read back: its number and transition, or None if it fails its checksum.
fn read_record(r: &[u8]) -> Option<(u64, TransitionMsg)> {
    let seq = u64::from_le_bytes(r[0..8].try_into().ok()?);
    let crc = u32::from_le_bytes(r[8..12].try_into().ok()?);
    let len = u32::from_le_bytes(r[12..16].try_into().ok()?) as usize;
    let payload = r.get(16..16 + len)?;
    let mut h = crc32fast::Hasher::new();
    h.update(&seq.to_le_bytes());
    h.update(payload);
    (h.finalize() == crc).then_some(())?;
    Some((seq, TransitionMsg::decode(payload).ok()?))
}

impl OutboxFile {
    /// Opens (or creates) the outbox file at `path` for `owner`, and gives back what a
    /// follower killed before held. `cap`: the outbox's bound (the newest `cap` are kept).
    pub fn open(path: &Path, owner: &OutboxOwner, cap: usize) -> Result<(OutboxFile, Restored), OutboxFileError> {
        let err = |source| OutboxFileError { path: path.to_path_buf(), source };
        let mut restored = Restored::default();
        let mut bytes = Vec::new();
        if path.exists() {
            File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(err)?;
        }
        let run = fnv1a(&owner.run_id);
        let mine = |h: &Header| h.run == run && h.follower == owner.follower && h.protocol == owner.protocol;
        match (bytes.is_empty(), Header::decode(&bytes)) {
            (true, _) => {}
            (false, Ok(h)) if mine(&h) => restore(&bytes[HEADER_LEN..], h, cap, &mut restored),
            (false, found) => {
                let why = match found {
                    Ok(h) if h.protocol != owner.protocol => format!("protocol {}, not {}", h.protocol, owner.protocol),
                    Ok(h) if h.follower != owner.follower => format!("follower {}'s", h.follower),
                    Ok(_) => "another run's".to_string(),
                    Err(e) => e,
                };
                restored.dropped = (bytes.len().saturating_sub(HEADER_LEN) / RECORD_LEN) as u64;
                restored.refused = Some(why);
            }
        }
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let header = Header {
            protocol: owner.protocol,
            follower: owner.follower,
            run,
            sender: restored.sender.unwrap_or(0),
            front: restored.front,
        };
        let mut f = OutboxFile {
            path: path.to_path_buf(),
            file: File::create(path).map_err(err)?,
            header,
            first: restored.front,
            next: restored.front,
        };
        // Written anew: the header, then what is replayed (a refused file's content is gone).
        f.rewrite(restored.held.iter()).map_err(err)?;
        Ok((f, restored))
    }

    /// The sender number the outbox numbers with (set once, when a new one was drawn).
    pub fn set_sender(&mut self, sender: u64) -> Result<(), OutboxFileError> {
        self.header.sender = sender;
        self.write_header()
    }

    /// Appends the transition numbered `seq` (the next number: records have no hole).
    pub fn append(&mut self, seq: u64, t: &TransitionMsg) -> Result<(), OutboxFileError> {
        debug_assert_eq!(seq, self.next, "an outbox numbers without holes");
        let r = record(seq, t);
        self.file.write_all(&r).map_err(|source| OutboxFileError { path: self.path.clone(), source })?;
        self.next = seq + 1;
        Ok(())
    }

    /// Everything numbered below `front` is durable at the learner: forgotten (the header
    /// says so; the file is written anew once enough is forgotten). `held`: what the outbox
    /// still holds, from `front` on.
    pub fn forget_below<'a>(
        &mut self,
        front: u64,
        held: impl Iterator<Item = &'a TransitionMsg>,
    ) -> Result<(), OutboxFileError> {
        if front <= self.header.front {
            return Ok(());
        }
        self.header.front = front;
        let forgotten = front.saturating_sub(self.first);
        let live = self.next.saturating_sub(front);
        let r = if forgotten >= COMPACT_AFTER.max(live) { self.rewrite(held) } else { self.write_header_io() };
        r.map_err(|source| OutboxFileError { path: self.path.clone(), source })
    }

    /// The run ended with everything durable: the file goes.
    pub fn remove(self) -> Result<(), OutboxFileError> {
        std::fs::remove_file(&self.path).map_err(|source| OutboxFileError { path: self.path.clone(), source })
    }

    fn write_header(&mut self) -> Result<(), OutboxFileError> {
        self.write_header_io().map_err(|source| OutboxFileError { path: self.path.clone(), source })
    }

    fn write_header_io(&mut self) -> std::io::Result<()> {
        self.file.write_all_at(&self.header.encode(), 0)
    }

    /// The file written anew (beside it, then renamed over it): the header and `held`,
    /// numbered from the header's front.
    fn rewrite<'a>(&mut self, held: impl Iterator<Item = &'a TransitionMsg>) -> std::io::Result<()> {
        let tmp = self.path.with_extension("rewrite");
        let mut out = std::io::BufWriter::new(File::create(&tmp)?);
        out.write_all(&self.header.encode())?;
        let mut seq = self.header.front;
        for t in held {
            out.write_all(&record(seq, t))?;
            seq += 1;
        }
        out.flush()?;
        drop(out);
        std::fs::rename(&tmp, &self.path)?;
        self.file = OpenOptions::new().write(true).open(&self.path)?;
        self.file.seek(SeekFrom::End(0))?;
        (self.first, self.next) = (self.header.front, seq);
        Ok(())
    }
}

/// What a file of this owner holds: its records from the header's front on, the longest run
/// without a hole that ends at its last good record, the newest `cap`.
fn restore(records: &[u8], h: Header, cap: usize, out: &mut Restored) {
    let mut held: VecDeque<(u64, TransitionMsg)> = VecDeque::new();
    // The number after the last good record (numbering goes on from it if nothing is held).
    let mut after_last = None;
    let mut chunks = records.chunks(RECORD_LEN);
    for c in chunks.by_ref() {
        let good = (c.len() == RECORD_LEN).then(|| read_record(c)).flatten();
        let Some((seq, t)) = good else {
            // A record that fails, and everything before it: never replayed.
            out.corrupt += 1;
            out.dropped += held.len() as u64 + 1;
            held.clear();
            continue;
        };
        after_last = Some(seq + 1);
        if seq < h.front {
            continue; // durable already
        }
        if held.back().is_some_and(|(s, _)| seq != s + 1) {
            out.dropped += held.len() as u64;
            held.clear();
        }
        held.push_back((seq, t));
    }
    while held.len() > cap {
        held.pop_front();
        out.dropped += 1;
    }
    out.sender = (h.sender != 0).then_some(h.sender);
    out.front = held.front().map_or(h.front, |(s, _)| *s);
    // A front past the last record: nothing held, numbering goes on after the last one.
    if held.is_empty() {
        out.front = after_last.unwrap_or(h.front).max(h.front);
    }
    out.held = held.into_iter().map(|(_, t)| t).collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn owner() -> OutboxOwner {
        OutboxOwner { run_id: "run1".into(), follower: 2, protocol: crate::PROTOCOL_VERSION }
    }

    fn t(i: u64) -> TransitionMsg {
        let tick = crate::Tick { protocol: crate::PROTOCOL_VERSION, ..Default::default() };
        TransitionMsg { tick, follower: 2, reward: -(i as f32), seq: i, ..Default::default() }
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("flock-outbox-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A follower killed after appending 10 and having 4 made durable: the next one resumes
    /// with its sender number and the 6 it held, numbered 4..10.
    #[test]
    fn a_reopened_file_gives_back_what_was_not_durable_with_the_same_sender() {
        let path = dir("resume").join("f2.outbox");
        let (mut f, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!((r.sender, r.held.len(), r.refused.is_none()), (None, 0, true));
        f.set_sender(77).unwrap();
        let all: Vec<TransitionMsg> = (0..10).map(t).collect();
        for (i, x) in all.iter().enumerate() {
            f.append(i as u64, x).unwrap();
        }
        f.forget_below(4, all[4..].iter()).unwrap();
        drop(f); // (as SIGKILL leaves it: nothing flushed beyond the writes)
        let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!((r.sender, r.front, r.dropped, r.corrupt), (Some(77), 4, 0, 0));
        assert_eq!(r.held.iter().copied().collect::<Vec<_>>(), all[4..]);
    }

    /// Compaction keeps only what is held, and numbering goes on after it.
    #[test]
    fn a_file_written_anew_keeps_what_is_held_and_numbering_goes_on() {
        let path = dir("compact").join("f2.outbox");
        let (mut f, _) = OutboxFile::open(&path, &owner(), 100_000).unwrap();
        f.set_sender(5).unwrap();
        let all: Vec<TransitionMsg> = (0..9000).map(t).collect();
        for (i, x) in all.iter().enumerate() {
            f.append(i as u64, x).unwrap();
        }
        f.forget_below(8500, all[8500..].iter()).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len() as usize, HEADER_LEN + 500 * RECORD_LEN);
        f.append(9000, &t(9000)).unwrap();
        let (_, r) = OutboxFile::open(&path, &owner(), 100_000).unwrap();
        assert_eq!((r.front, r.held.len()), (8500, 501));
        assert_eq!(r.held.back().unwrap().reward, -9000.0);
        // Everything durable: nothing held, the next number after the last.
        let (mut f, _) = OutboxFile::open(&path, &owner(), 100_000).unwrap();
        f.forget_below(9001, std::iter::empty()).unwrap();
        let (_, r) = OutboxFile::open(&path, &owner(), 100_000).unwrap();
        assert_eq!((r.front, r.held.len(), r.sender), (9001, 0, Some(5)));
    }

    /// Another run's, follower's or protocol's file is refused with a reason, its content
    /// counted as dropped; garbage too.
    #[test]
    fn a_file_of_another_run_follower_or_protocol_is_refused_and_counted() {
        let d = dir("refuse");
        let path = d.join("f.outbox");
        let write = |o: &OutboxOwner| {
            let (mut f, _) = OutboxFile::open(&path, o, 100).unwrap();
            f.set_sender(9).unwrap();
            for i in 0..3 {
                f.append(i, &t(i)).unwrap();
            }
        };
        let others = [
            (OutboxOwner { run_id: "run0".into(), ..owner() }, "another run's"),
            (OutboxOwner { follower: 3, ..owner() }, "follower 3's"),
            (OutboxOwner { protocol: 3, ..owner() }, "protocol 3, not"),
        ];
        for (other, why) in others {
            write(&other);
            let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
            assert!(r.refused.as_deref().is_some_and(|w| w.contains(why)), "{:?} {why}", r.refused);
            assert_eq!((r.dropped, r.held.len(), r.sender), (3, 0, None));
        }
        std::fs::write(&path, [0xabu8; 1000]).unwrap();
        let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!(r.refused.as_deref(), Some("not a flock outbox file"));
        // Refused files are gone: the next open finds this follower's own, empty.
        let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!((r.refused, r.dropped), (None, 0));
    }

    /// Bit flips and a cut-off tail are detected and counted; nothing before a bad record
    /// is replayed (numbers must have no hole), what comes after it is.
    #[test]
    fn a_corrupt_or_truncated_file_is_detected_and_never_replayed() {
        let path = dir("corrupt").join("f2.outbox");
        let (mut f, _) = OutboxFile::open(&path, &owner(), 100).unwrap();
        f.set_sender(3).unwrap();
        for i in 0..10 {
            f.append(i, &t(i)).unwrap();
        }
        drop(f);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[HEADER_LEN + 3 * RECORD_LEN + 100] ^= 0x10; // record 3's payload
        bytes.truncate(bytes.len() - 7); // record 9 cut short
        std::fs::write(&path, &bytes).unwrap();
        let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!(r.corrupt, 2);
        assert!(r.held.is_empty(), "record 9 is cut: nothing after the last bad record");
        assert_eq!(r.dropped, 10);
        // A bit flip alone: what follows the bad record is replayed.
        std::fs::remove_file(&path).unwrap();
        let (mut f, _) = OutboxFile::open(&path, &owner(), 100).unwrap();
        f.set_sender(3).unwrap();
        for i in 0..10 {
            f.append(i, &t(i)).unwrap();
        }
        drop(f);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[HEADER_LEN + 3 * RECORD_LEN + 2] ^= 0x01; // record 3's seq
        std::fs::write(&path, &bytes).unwrap();
        let (_, r) = OutboxFile::open(&path, &owner(), 100).unwrap();
        assert_eq!((r.corrupt, r.dropped, r.front, r.held.len()), (1, 4, 4, 6));
    }
}
