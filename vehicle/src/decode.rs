//! Turning one UDP datagram into MAVLink messages, and telling garbage from harmless unknown messages.

use mavlink::{MavHeader, MavlinkReader, Message as _, error::MessageReadError};

use crate::dialect::MavMessage;

/// What one datagram held.
#[derive(Debug, Default)]
pub struct Decoded {
    /// Every CRC-valid message of our dialect, in order.
    pub messages: Vec<(MavHeader, MavMessage)>,
    /// Well-formed frames whose message id our dialect does not know (e.g. PX4's development dialect).
    pub unknown: usize,
    /// True when the datagram is not a clean sequence of MAVLink frames, or a frame of a known message
    /// failed its CRC or payload check.
    pub bad: bool,
}

/// Decodes every message in `datagram` (a sender may pack several frames into one datagram).
/// Never panics, whatever the bytes.
pub fn decode_datagram(datagram: &[u8]) -> Decoded {
    let mut out = Decoded::default();
    let mut reader = MavlinkReader::new(datagram);
    let mut parse_errors = 0usize;
    loop {
        match reader.read_any_message::<MavMessage>() {
            Ok(msg) => out.messages.push(msg),
            Err(MessageReadError::Parse(_)) => parse_errors += 1,
            // The reader hit the end of the datagram; nothing else can fail on a slice.
            Err(MessageReadError::Io(_)) => break,
        }
    }
    // The reader silently skips bytes it cannot use; walk the frame lengths to see if any were skipped.
    match frame_ids(datagram) {
        Some(ids) => {
            let known = ids.iter().filter(|&&id| MavMessage::default_message_from_id(id).is_some()).count();
            out.unknown = ids.len() - known;
            out.bad = parse_errors > 0 || out.messages.len() < known;
        }
        None => out.bad = true,
    }
    out
}

/// Message ids of the frames in `bytes` if it is exactly a sequence of MAVLink v1/v2 frames (by their
/// length fields; CRCs are the reader's job), else None.
fn frame_ids(bytes: &[u8]) -> Option<Vec<u32>> {
    let mut ids = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let payload_len = *rest.get(1)? as usize;
        let (frame_len, id) = match rest[0] {
            0xFE => (8 + payload_len, *rest.get(5)? as u32),
            0xFD => {
                let flags = *rest.get(2)?;
                let sysid32 = flags & 0x02 != 0;
                let signature = if flags & 0x01 != 0 { 13 } else { 0 };
                let id_at = if sysid32 { 10 } else { 7 };
                let id = u32::from_le_bytes([*rest.get(id_at)?, *rest.get(id_at + 1)?, *rest.get(id_at + 2)?, 0]);
                (12 + if sysid32 { 3 } else { 0 } + payload_len + signature, id)
            }
            _ => return None,
        };
        ids.push(id);
        rest = rest.get(frame_len..)?;
    }
    (!ids.is_empty()).then_some(ids)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA};

    fn frame(msg: &MavMessage) -> Vec<u8> {
        let mut buf = Vec::new();
        let header = MavHeader { system_id: 1, component_id: 1, sequence: 7 };
        mavlink::write_v2_msg(&mut buf, header, msg).unwrap();
        buf
    }

    fn attitude() -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: 5, roll: 0.25, ..Default::default() })
    }

    #[test]
    fn several_frames_in_one_datagram() {
        let mut d = frame(&attitude());
        d.extend(frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let out = decode_datagram(&d);
        assert_eq!(out.messages.len(), 2);
        assert!(!out.bad && out.unknown == 0);
        assert_eq!(out.messages[0].0.sequence, 7);
    }

    #[test]
    fn garbage_is_bad_and_never_panics() {
        assert!(decode_datagram(b"hello, vehicle").bad);
        assert!(decode_datagram(&[]).bad);
        assert!(decode_datagram(&[0xFD]).bad);
        assert!(decode_datagram(&[0xFE, 255, 0, 0]).bad);
        // A good frame with a flipped CRC bit.
        let mut d = frame(&attitude());
        *d.last_mut().unwrap() ^= 1;
        let out = decode_datagram(&d);
        assert!(out.bad && out.messages.is_empty());
        // A good frame followed by junk: the message still counts, the datagram is still bad.
        let mut d = frame(&attitude());
        d.extend_from_slice(b"junk");
        let out = decode_datagram(&d);
        assert!(out.bad && out.messages.len() == 1);
        // Every truncation and a pseudo-random byte soup.
        let d = frame(&attitude());
        for n in 0..d.len() {
            assert!(decode_datagram(&d[..n]).bad);
        }
        let mut x = 0x1234_5678u32;
        let soup: Vec<u8> = (0..4096)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            })
            .collect();
        for chunk in soup.chunks(97) {
            decode_datagram(chunk);
        }
    }

    #[test]
    fn unknown_message_id_is_not_bad() {
        // A well-formed v2 frame with a message id no dialect uses (CRC cannot be checked without it).
        let mut d = vec![0xFD, 2, 0, 0, 0, 1, 1, 0xAB, 0xCD, 0x0F, 0x11, 0x22, 0, 0];
        let out = decode_datagram(&d);
        assert!(!out.bad && out.unknown == 1 && out.messages.is_empty(), "{out:?}");
        d.push(0);
        assert!(decode_datagram(&d).bad, "trailing byte");
    }
}
