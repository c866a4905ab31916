//! A weights blob's header and the actor's shape: the shape travels with the weights, so a
//! follower flies whatever network the learner trains.

use crate::{MAX_LAYER_WIDTHS, PROTOCOL_VERSION, WeightsHeader};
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
    // Widths near u32::MAX wrap an unchecked parameter count (to 0 for [2^32-1, 2^32-1, 1]).
    if crate::wire::weights_param_count(h).is_none() {
        return Err(format!("layer widths {:?} whose parameter count overflows", &h.sizes[..n]));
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
