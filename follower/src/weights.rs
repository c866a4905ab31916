//! The learner's weights, where the learner wrote them: a follower keeps the newest blob
//! it received (an iceoryx2 sample in shared memory) and runs its actor over it in place
//! (`MlpSpec::forward_with`), so taking new weights costs no copy of the 100k parameters. The
//! follower process and the transport benchmark both run this.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use messages::bus::{Bus, BusError, Ipc};
use messages::{MAX_LAYER_WIDTHS, PROTOCOL_VERSION, ProtocolMismatch, WeightsHeader};
use nn::{Activation, MlpSpec};

/// The header of a weights blob of an actor of shape `spec`: the shape travels with it.
pub fn header(spec: &MlpSpec, version: u64, sigma: f64) -> WeightsHeader {
    let mut sizes = [0u32; MAX_LAYER_WIDTHS];
    for (s, w) in sizes.iter_mut().zip(&spec.sizes) {
        *s = *w as u32;
    }
    WeightsHeader {
        protocol: PROTOCOL_VERSION,
        layers: spec.sizes.len().min(MAX_LAYER_WIDTHS) as u32,
        version,
        layout_hash: spec.layout_hash(),
        sigma,
        sizes,
        hidden: activation_code(spec.hidden),
        output: activation_code(spec.output),
    }
}

fn activation_code(a: Activation) -> u32 {
    match a {
        Activation::Relu => 0,
        Activation::Tanh => 1,
        Activation::Identity => 2,
    }
}

/// The actor's shape a header describes, checked against its layout hash.
pub fn spec_of(h: &WeightsHeader) -> Result<MlpSpec, String> {
    let activation = |c: u32| match c {
        0 => Ok(Activation::Relu),
        1 => Ok(Activation::Tanh),
        2 => Ok(Activation::Identity),
        other => Err(format!("unknown activation code {other}")),
    };
    let n = h.layers as usize;
    if !(2..=MAX_LAYER_WIDTHS).contains(&n) || h.sizes[..n].contains(&0) {
        return Err(format!("a network of {n} layer widths {:?}", &h.sizes[..n.min(MAX_LAYER_WIDTHS)]));
    }
    let spec = MlpSpec {
        sizes: h.sizes[..n].iter().map(|w| *w as usize).collect(),
        hidden: activation(h.hidden)?,
        output: activation(h.output)?,
    };
    if spec.layout_hash() != h.layout_hash {
        return Err(format!(
            "{} has layout {:#x}, the header says {:#x}",
            spec.describe(),
            spec.layout_hash(),
            h.layout_hash
        ));
    }
    Ok(spec)
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_actor_shape_travels_in_the_header_and_a_bad_one_is_refused() {
        for spec in [MlpSpec::deep(6, Activation::Tanh), MlpSpec::cacla(6, Activation::Tanh)] {
            let h = header(&spec, 3, 0.2);
            assert_eq!((h.version, h.sigma), (3, 0.2));
            assert_eq!(spec_of(&h).unwrap(), spec);
        }
        let good = header(&MlpSpec::cacla(6, Activation::Tanh), 1, 0.1);
        let e = spec_of(&WeightsHeader { layout_hash: 7, ..good }).unwrap_err();
        assert!(e.contains("6-32-1") && e.contains("0x7"), "{e}");
        assert!(spec_of(&WeightsHeader { layers: 1, ..good }).is_err());
        assert!(spec_of(&WeightsHeader { layers: 9, ..good }).is_err());
        assert!(spec_of(&WeightsHeader { output: 9, ..good }).unwrap_err().contains("activation"));
        assert!(spec_of(&WeightsHeader::default()).is_err(), "an empty header is no network");
    }
}
