//! The learner's weights, where the learner wrote them: a follower keeps the newest blob
//! it received (an iceoryx2 sample in shared memory) and runs its actor over it in place
//! (`MlpSpec::forward_with`), so taking new weights costs no copy of the 100k parameters. The
//! follower process and the transport benchmark both run this.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use messages::bus::{Bus, BusError, Ipc};
use messages::{PROTOCOL_VERSION, ProtocolMismatch, WeightsHeader};
use nn::MlpSpec;

pub struct LiveWeights {
    sub: Subscriber<Ipc, [f32], WeightsHeader>,
    /// The newest blob taken; the publisher does not reuse its memory while we hold it.
    held: Option<Sample<Ipc, [f32], WeightsHeader>>,
    spec: MlpSpec,
    /// Follower id, for error messages.
    id: u32,
}

impl LiveWeights {
    /// Subscribes to the run's weights for an actor of `spec` (history 1: the newest blob
    /// published before we joined comes too).
    pub fn subscribe(bus: &Bus, spec: MlpSpec, id: u32) -> Result<LiveWeights, BusError> {
        Ok(LiveWeights { sub: bus.weights_subscriber()?, held: None, spec, id })
    }

    /// Takes every blob waiting: the first one, then any newer one. Returns the header of
    /// the blob now held if it changed, None if nothing was waiting. A blob of another
    /// protocol version or another network layout is an error that names both sides.
    pub fn take_newest(&mut self) -> Result<Option<WeightsHeader>, BusError> {
        let mut taken = None;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive weights".into(), message: e.to_string() })?
        {
            let h = *s.user_header();
            if h.protocol != PROTOCOL_VERSION {
                return Err(ProtocolMismatch { found: h.protocol, expected: PROTOCOL_VERSION }.into());
            }
            if h.layout_hash != self.spec.layout_hash() || s.payload().len() != self.spec.num_params() {
                return Err(BusError::Iceoryx {
                    context: format!("follower {}", self.id),
                    message: format!(
                        "weights of layout {:#x} with {} values, this follower flies {} ({} values, layout {:#x})",
                        h.layout_hash,
                        s.payload().len(),
                        self.spec.describe(),
                        self.spec.num_params(),
                        self.spec.layout_hash()
                    ),
                });
            }
            if taken.is_none_or(|t: WeightsHeader| h.version > t.version) {
                // Dropping the old sample hands its memory back to the publisher.
                self.held = Some(s);
                taken = Some(h);
            }
        }
        Ok(taken)
    }

    /// The parameters of the blob held (in shared memory), if any was taken.
    pub fn params(&self) -> Option<&[f32]> {
        self.held.as_ref().map(|s| s.payload())
    }
}
