//! The learner's weights, where the learner wrote them: a follower keeps the newest blob
//! it received (an iceoryx2 sample in shared memory) and runs its actor over it in place
//! (`MlpSpec::forward_with`), so taking new weights costs no copy of the 100k parameters. The
//! follower process and the transport benchmark both run this.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use messages::bus::{Bus, BusError, Ipc};
use messages::weights::spec_of;
use messages::{PROTOCOL_VERSION, ProtocolMismatch, WeightsHeader};
use nn::MlpSpec;

pub struct LiveWeights {
    sub: Subscriber<Ipc, [f32], WeightsHeader>,
    /// The newest blob taken; the publisher does not reuse its memory while we hold it.
    held: Option<Sample<Ipc, [f32], WeightsHeader>>,
    /// The actor's shape: the newest blob's (its header carries it).
    spec: Option<MlpSpec>,
    /// Follower id, for error messages.
    id: u32,
}

impl LiveWeights {
    /// Subscribes to the run's weights (history 1: the newest blob published before we
    /// joined comes too), for whatever actor the learner trains.
    pub fn subscribe(bus: &Bus, id: u32) -> Result<LiveWeights, BusError> {
        Ok(LiveWeights { sub: bus.weights_subscriber()?, held: None, spec: None, id })
    }

    /// Takes every blob waiting: the first one, then any newer one. Returns the header of
    /// the blob now held if it changed, None if nothing was waiting. A blob of another
    /// protocol version, or one whose shape, layout hash and length disagree, is an error.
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
            let bad = |message: String| BusError::Iceoryx { context: format!("follower {}", self.id), message };
            let spec = spec_of(&h).map_err(|why| bad(format!("weights blob v{}: {why}", h.version)))?;
            if s.payload().len() != spec.num_params() {
                return Err(bad(format!(
                    "weights blob v{} of {} has {} values, the network has {}",
                    h.version,
                    spec.describe(),
                    s.payload().len(),
                    spec.num_params()
                )));
            }
            if taken.is_none_or(|t: WeightsHeader| h.version > t.version) {
                // Dropping the old sample hands its memory back to the publisher.
                self.held = Some(s);
                self.spec = Some(spec);
                taken = Some(h);
            }
        }
        Ok(taken)
    }

    /// The actor of the blob held: its shape and its parameters (in shared memory), if any
    /// was taken.
    pub fn actor(&self) -> Option<(&MlpSpec, &[f32])> {
        Some((self.spec.as_ref()?, self.held.as_ref()?.payload()))
    }
}
