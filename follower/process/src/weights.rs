//! The learner's weights, where the learner wrote them: a follower keeps the newest blob
//! it received (an iceoryx2 sample in shared memory) and runs its actor over it in place
//! (`MlpSpec::forward_with`), so taking new weights costs no copy of the 100k parameters. The
//! follower process and the transport benchmark both run this.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use messages::bus::{Bus, BusError, Ipc};
use messages::weights::spec_of;
use messages::{PROTOCOL_VERSION, WeightsHeader};
use nn::MlpSpec;

pub struct LiveWeights {
    sub: Subscriber<Ipc, [f32], WeightsHeader>,
    /// The newest blob taken; the publisher does not reuse its memory while we hold it.
    held: Option<Sample<Ipc, [f32], WeightsHeader>>,
    /// The actor's shape: the newest blob's (its header carries it).
    spec: Option<MlpSpec>,
    /// Follower id, for messages.
    id: u32,
    /// Blobs refused: another protocol version, or shape, layout hash and length that
    /// disagree (a peer of another build, bridged by a gateway, or a hostile one).
    pub rejected: u64,
    /// The actor's input width the follower feeds it (None: any), and one output.
    inputs: Option<usize>,
}

impl LiveWeights {
    /// Subscribes to the run's weights (history 1: the newest blob published before we
    /// joined comes too), for whatever actor the learner trains.
    pub fn subscribe(bus: &Bus, id: u32) -> Result<LiveWeights, BusError> {
        Ok(LiveWeights { sub: bus.weights_subscriber()?, held: None, spec: None, id, rejected: 0, inputs: None })
    }

    /// Takes only actors of `inputs` inputs and one output (the observation the follower
    /// builds, the roll action it needs): any other is refused and counted.
    pub fn expecting_inputs(mut self, inputs: usize) -> LiveWeights {
        self.inputs = Some(inputs);
        self
    }

    /// Takes every blob waiting: the first one, then any newer one. Returns the header of
    /// the blob now held if it changed, None if nothing was waiting. A blob of another
    /// protocol version, or one whose shape, layout hash and length disagree, is refused
    /// and counted (the first with a word on standard error): the follower flies on with
    /// the weights it holds.
    pub fn take_newest(&mut self) -> Result<Option<WeightsHeader>, BusError> {
        let mut taken = None;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive weights".into(), message: e.to_string() })?
        {
            let h = *s.user_header();
            let checked = if h.protocol != PROTOCOL_VERSION {
                Err(format!("protocol {} (this build speaks {PROTOCOL_VERSION})", h.protocol))
            } else {
                spec_of(&h).map_err(|why| why.to_string()).and_then(|spec| {
                    let (first, last) = (spec.sizes[0], spec.sizes[spec.sizes.len() - 1]);
                    if self.inputs.is_some_and(|i| i != first || last != 1) {
                        Err(format!(
                            "{} is not an actor of {} inputs and 1 output",
                            spec.describe(),
                            self.inputs.unwrap_or(0)
                        ))
                    } else if s.payload().len() == spec.num_params() {
                        Ok(spec)
                    } else {
                        Err(format!(
                            "{} has {} values, the network has {}",
                            spec.describe(),
                            s.payload().len(),
                            spec.num_params()
                        ))
                    }
                })
            };
            let spec = match checked {
                Ok(spec) => spec,
                Err(why) => {
                    if self.rejected == 0 {
                        eprintln!(
                            "follower {}: refused weights blob v{}: {why} (counted, flying on)",
                            self.id, h.version
                        );
                    }
                    self.rejected += 1;
                    continue;
                }
            };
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
