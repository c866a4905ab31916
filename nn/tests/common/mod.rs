//! Shared test helpers: an f64 reference MLP written from the documented layout with
//! plain loops (independent of `MlpSpec::layout`), and small builders.
#![allow(dead_code)]

use nn::{Activation, Mlp, MlpSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn act64(a: Activation, x: f64) -> f64 {
    match a {
        Activation::Relu => x.max(0.0),
        Activation::Tanh => x.tanh(),
        Activation::Identity => x,
    }
}

/// Forward pass in f64, reading weights as `[out, in]` row-major followed by the bias,
/// layer after layer, exactly as the mlp.rs module docs describe.
pub fn reference_forward(spec: &MlpSpec, params: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
    let mut a = x.to_vec();
    let mut offset = 0;
    let layers = spec.sizes.len() - 1;
    for l in 0..layers {
        let (n_in, n_out) = (spec.sizes[l], spec.sizes[l + 1]);
        let w = &params[offset..offset + n_out * n_in];
        let b = &params[offset + n_out * n_in..offset + n_out * n_in + n_out];
        offset += n_out * n_in + n_out;
        let f = if l + 1 == layers { spec.output } else { spec.hidden };
        let mut next = vec![0.0; batch * n_out];
        for r in 0..batch {
            for o in 0..n_out {
                let mut s = b[o];
                for i in 0..n_in {
                    s += w[o * n_in + i] * a[r * n_in + i];
                }
                next[r * n_out + o] = act64(f, s);
            }
        }
        a = next;
    }
    assert_eq!(offset, params.len(), "reference consumed every parameter");
    a
}

pub fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

pub fn random_vec(rng: &mut impl Rng, n: usize, half_width: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-half_width..half_width)).collect()
}

pub fn random_mlp(spec: MlpSpec, seed: u64) -> Mlp {
    Mlp::new(spec, &mut rng(seed))
}

pub fn small_spec(hidden: Activation, output: Activation) -> MlpSpec {
    MlpSpec { sizes: vec![3, 5, 4, 2], hidden, output }
}

pub const ALL: [Activation; 3] = [Activation::Relu, Activation::Tanh, Activation::Identity];

/// |a - b| within atol + rtol * |b|.
pub fn close(a: f64, b: f64, atol: f64, rtol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}
