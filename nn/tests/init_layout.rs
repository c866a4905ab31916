//! Initialisation ranges, the flat layout, and the layout hash.

mod common;
use common::*;
use nn::{Activation, Mlp, MlpSpec};

#[test]
fn every_weight_and_bias_within_one_over_sqrt_fan_in_and_spread() {
    for spec in [
        MlpSpec::deep(6, Activation::Tanh),
        MlpSpec::cacla(6, Activation::Identity),
        small_spec(Activation::Relu, Activation::Tanh),
    ] {
        let net = random_mlp(spec.clone(), 5);
        for t in spec.layout() {
            let fan_in = spec.sizes[t.name[7..].split('.').next().unwrap().parse::<usize>().unwrap()];
            let bound = 1.0 / (fan_in as f32).sqrt();
            let v = &net.params()[t.offset..t.offset + t.len];
            let max = v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            assert!(max <= bound, "{}: |value| {max} > 1/sqrt({fan_in}) = {bound}", t.name);
            // Uses the range: large tensors reach near the bound, and values differ.
            if t.len >= 100 {
                assert!(max > 0.9 * bound, "{}: max {max} far below bound {bound}", t.name);
                let mean = v.iter().sum::<f32>() / t.len as f32;
                assert!(mean.abs() < 0.1 * bound, "{}: mean {mean} not centred", t.name);
            }
            assert!(v.iter().any(|&x| x != v[0]) || t.len == 1, "{}: all equal", t.name);
        }
    }
}

#[test]
fn init_is_reproducible_from_the_rng() {
    let a = random_mlp(MlpSpec::deep(6, Activation::Tanh), 9);
    let b = random_mlp(MlpSpec::deep(6, Activation::Tanh), 9);
    let c = random_mlp(MlpSpec::deep(6, Activation::Tanh), 10);
    assert_eq!(a.params(), b.params());
    assert_ne!(a.params(), c.params());
}

#[test]
fn layout_is_contiguous_and_named_as_documented() {
    let spec = MlpSpec::deep(6, Activation::Tanh);
    assert_eq!(spec.sizes, [6, 256, 256, 128, 1]);
    assert_eq!(spec.hidden, Activation::Relu);
    assert_eq!(spec.num_params(), 6 * 256 + 256 + 256 * 256 + 256 + 256 * 128 + 128 + 128 + 1);
    assert_eq!(spec.num_params(), 100_609);
    let layout = spec.layout();
    let expect = [
        ("layers.0.weight", vec![256, 6]),
        ("layers.0.bias", vec![256]),
        ("layers.1.weight", vec![256, 256]),
        ("layers.1.bias", vec![256]),
        ("layers.2.weight", vec![128, 256]),
        ("layers.2.bias", vec![128]),
        ("layers.3.weight", vec![1, 128]),
        ("layers.3.bias", vec![1]),
    ];
    assert_eq!(layout.len(), expect.len());
    let mut offset = 0;
    for (t, (name, shape)) in layout.iter().zip(expect) {
        assert_eq!((t.name.as_str(), &t.shape), (name, &shape));
        assert_eq!(t.offset, offset, "{name} starts where the previous tensor ends");
        assert_eq!(t.len, shape.iter().product::<usize>());
        offset += t.len;
    }
    assert_eq!(offset, spec.num_params());

    let cacla = MlpSpec::cacla(6, Activation::Tanh);
    assert_eq!((cacla.sizes.clone(), cacla.hidden), (vec![6, 32, 1], Activation::Tanh));
    assert_eq!(cacla.num_params(), 6 * 32 + 32 + 32 + 1);
}

#[test]
fn layout_offsets_address_the_right_weights() {
    // With all parameters zero except one weight and one bias, the output reveals which
    // entries they are: W_0[o=1][i=2] = 1 routes x[2] to hidden unit 1, whose weight in
    // the last layer is W_1[0][1] = 3.
    let spec = MlpSpec { sizes: vec![3, 2, 1], hidden: Activation::Identity, output: Activation::Identity };
    let mut p = vec![0.0f32; spec.num_params()];
    let l = spec.layout();
    p[l[0].offset + 3 + 2] = 1.0; // layers.0.weight[1][2]
    p[l[2].offset + 1] = 3.0; // layers.1.weight[0][1]
    p[l[3].offset] = 0.5; // layers.1.bias[0]
    let net = Mlp::from_params(spec, p).unwrap();
    let y = net.forward(&[10.0, 20.0, 30.0], 1, &mut nn::Workspace::new())[0];
    assert_eq!(y, 3.0 * 30.0 + 0.5);
}

#[test]
fn from_params_checks_length() {
    let spec = MlpSpec::cacla(6, Activation::Tanh);
    let err = Mlp::from_params(spec, vec![0.0; 256]).unwrap_err().to_string();
    assert!(err.contains("256") && err.contains("257"), "{err}");
    let bad = MlpSpec { sizes: vec![6], hidden: Activation::Relu, output: Activation::Relu };
    assert!(Mlp::from_params(bad, vec![]).is_err());
}

#[test]
fn layout_hash_is_stable_and_tells_specs_apart() {
    let deep = MlpSpec::deep(6, Activation::Tanh);
    // FNV-1a 64 of "sizes=6,256,256,128,1;hidden=relu;output=tanh": a fixed value, so a
    // change to the recipe (which would break version checks between processes) fails here.
    // (Checked with a five-line Python FNV-1a.)
    assert_eq!(deep.layout_hash(), 0x0b38_f993_d2e2_715c);
    assert_eq!(deep.layout_hash(), deep.clone().layout_hash());
    let others = [
        MlpSpec::deep(6, Activation::Identity),
        MlpSpec::deep(7, Activation::Tanh),
        MlpSpec::cacla(6, Activation::Tanh),
        MlpSpec { hidden: Activation::Tanh, ..deep.clone() },
        MlpSpec { sizes: vec![6, 256, 256, 128, 2], ..deep.clone() },
        MlpSpec { sizes: vec![62, 56, 256, 128, 1], ..deep.clone() },
    ];
    for (i, a) in others.iter().enumerate() {
        assert_ne!(a.layout_hash(), deep.layout_hash(), "{}", a.describe());
        for b in &others[i + 1..] {
            assert_ne!(a.layout_hash(), b.layout_hash());
        }
    }
}
