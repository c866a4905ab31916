//! Sending: one value and its wake-up, a transition under backpressure, the weights and
//! acknowledgement slices, the start-up hello.

use super::{BusError, Ipc, iox};
use crate::types::{DurableAck, RollCommand, TransitionMsg, WeightsHeader};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// Publishes one weights blob (loaned from shared memory, written once) and wakes readers.
pub fn publish_weights(
    p: &Publisher<Ipc, [f32], WeightsHeader>,
    ev: &Notifier<Ipc>,
    header: WeightsHeader,
    params: &[f32],
) -> Result<(), BusError> {
    let mut sample = p.loan_slice_uninit(params.len()).map_err(iox("loan a weights blob"))?;
    *sample.user_header_mut() = header;
    let sample = sample.write_from_slice(params);
    sample.send().map_err(iox("send weights"))?;
    ev.notify().map_err(iox("notify weights"))?;
    Ok(())
}

/// Publishes every follower's acknowledgement as one slice.
pub fn publish_acks(p: &Publisher<Ipc, [DurableAck], ()>, acks: &[DurableAck]) -> Result<(), BusError> {
    if acks.is_empty() {
        return Ok(());
    }
    let sample = p.loan_slice_uninit(acks.len()).map_err(iox("loan an ack slice"))?;
    sample.write_from_fn(|i| acks[i]).send().map_err(iox("send acks"))?;
    Ok(())
}

/// Sends one value and wakes the topic's listeners.
pub fn send<T: std::fmt::Debug + ZeroCopySend + Copy>(
    p: &Publisher<Ipc, T, ()>,
    ev: &Notifier<Ipc>,
    value: T,
) -> Result<(), BusError> {
    p.send_copy(value).map_err(iox("send"))?;
    ev.notify().map_err(iox("notify"))?;
    Ok(())
}

/// How long a follower waits for room in the learner's buffer before it takes the learner
/// for gone (a learner killed with SIGKILL keeps its full buffer forever).
pub const LEARNER_PATIENCE: Duration = Duration::from_secs(2);

/// Delivers one transition to the learner. While the learner's buffer is full the follower
/// waits (backpressure: nothing is lost while the learner lives); after `LEARNER_PATIENCE`
/// without room it returns false, and the caller counts the transition as dropped and stops
/// waiting (`patient = false`) until a delivery succeeds again (a restarted learner).
pub fn deliver(
    p: &Publisher<Ipc, TransitionMsg, ()>,
    ev: &Notifier<Ipc>,
    t: TransitionMsg,
    patient: &mut bool,
) -> Result<bool, BusError> {
    let start = Instant::now();
    loop {
        let n = p.send_copy(t).map_err(iox("send a transition"))?;
        if n > 0 {
            ev.notify().map_err(iox("notify"))?;
            *patient = true;
            return Ok(true);
        }
        if !*patient || start.elapsed() >= LEARNER_PATIENCE {
            *patient = false;
            // Look for a (new) learner before the next try.
            refresh(p)?;
            return Ok(false);
        }
        std::thread::sleep(Duration::from_micros(100));
    }
}

/// A process's hello to the simulator (the start-up handshake). A new publisher can count
/// the simulator's subscriber before the connection is really up, and a sample sent then is
/// dropped without a word (the field notes saw it; so did our tests under load): callers
/// repeat the hello until the simulator's first message shows it was heard.
pub struct Hello {
    uav: u32,
    last: Option<Instant>,
}

/// How often an unanswered hello is repeated.
const HELLO_EVERY: Duration = Duration::from_millis(100);

impl Hello {
    /// A hello from UAV `uav` (0 the leader, 1..N a follower), not yet sent.
    pub fn new(uav: u32) -> Self {
        Hello { uav, last: None }
    }

    /// Sends the hello if it is due (the first time, then every 100 ms until `answered`).
    pub fn poke(&mut self, p: &Publisher<Ipc, RollCommand, ()>, ev: &Notifier<Ipc>) -> Result<(), BusError> {
        if self.last.is_none_or(|t| t.elapsed() >= HELLO_EVERY) {
            refresh(p)?;
            let tick = crate::types::Tick {
                protocol: crate::types::PROTOCOL_VERSION,
                flags: crate::types::flags::HELLO,
                ..Default::default()
            };
            send(p, ev, RollCommand { tick, uav: self.uav, ..Default::default() })?;
            self.last = Some(Instant::now());
        }
        Ok(())
    }
}

/// Refreshes a publisher's view of its subscribers (after a handshake: a subscriber that
/// connected since the last send would otherwise miss the next sample).
pub fn refresh<P: UpdateConnections>(p: &P) -> Result<(), BusError> {
    p.update_connections().map_err(iox("update connections"))
}
