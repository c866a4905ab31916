//! The forward pass against the f64 reference, on both kernel paths (small batches take
//! plain loops, larger ones sgemm), and workspace reuse.

mod common;
use common::*;
use nn::{Activation, MlpSpec, Workspace};

fn check(spec: MlpSpec, batch: usize, seed: u64) {
    let net = random_mlp(spec.clone(), seed);
    let x = random_vec(&mut rng(seed + 1), batch * spec.inputs(), 2.0);
    let mut ws = Workspace::new();
    let got = net.forward(&x, batch, &mut ws).to_vec();
    let want = reference_forward(&spec, &to64(net.params()), &to64(&x), batch);
    assert_eq!(got.len(), want.len());
    for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
        assert!(
            close(f64::from(g), w, 1e-5, 1e-4),
            "{} batch {batch}: output {i} is {g}, reference {w}",
            spec.describe()
        );
    }
}

#[test]
fn small_net_matches_reference_for_every_activation_and_batch() {
    for hidden in ALL {
        for output in ALL {
            for batch in [1, 2, 5, 6, 7, 33] {
                check(small_spec(hidden, output), batch, 10 + batch as u64);
            }
        }
    }
}

#[test]
fn deep_and_cacla_nets_match_reference() {
    for batch in [1, 3, 32] {
        check(MlpSpec::deep(6, Activation::Tanh), batch, 3);
        check(MlpSpec::deep(7, Activation::Identity), batch, 4);
        check(MlpSpec::cacla(6, Activation::Tanh), batch, 5);
    }
    // A row length that is not a multiple of the 32-lane blocks, on the loop path.
    let odd = MlpSpec { sizes: vec![70, 45, 3], hidden: Activation::Tanh, output: Activation::Identity };
    check(odd.clone(), 1, 6);
    check(odd, 9, 7);
}

#[test]
fn rows_are_independent_of_batch_and_workspace_reuse() {
    let spec = MlpSpec::deep(6, Activation::Tanh);
    let net = random_mlp(spec.clone(), 8);
    let other = random_mlp(MlpSpec::cacla(6, Activation::Tanh), 9);
    let x = random_vec(&mut rng(10), 32 * 6, 1.0);
    let mut ws = Workspace::new();
    let full = net.forward(&x, 32, &mut ws).to_vec();
    // Same workspace, other network and other batch sizes in between.
    other.forward(&x[..12], 2, &mut ws);
    let mut out = [0.0f32; 1];
    for r in [0, 17, 31] {
        net.predict(&x[r * 6..(r + 1) * 6], 1, &mut ws, &mut out);
        assert!((out[0] - full[r]).abs() <= 1e-5, "row {r}: batch-1 {} vs batch-32 {}", out[0], full[r]);
    }
    assert_eq!(net.forward(&x, 32, &mut ws), &full[..], "repeat forward");
}

#[test]
#[should_panic(expected = "forward: x has 5 values")]
fn wrong_input_length_panics() {
    let net = random_mlp(small_spec(Activation::Relu, Activation::Identity), 1);
    net.forward(&[0.0; 5], 2, &mut Workspace::new());
}

#[test]
fn forward_with_runs_another_parameter_buffer_in_place() {
    use rand::SeedableRng;
    let spec = MlpSpec::deep(6, Activation::Tanh);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let a = nn::Mlp::new(spec.clone(), &mut rng);
    let b = nn::Mlp::new(spec, &mut rng);
    let x = [0.5f32, -0.2, 0.1, 0.3, -0.4, 0.05, 0.0, 0.2, -0.1, 0.7, 0.3, -0.6];
    let (mut wa, mut wb) = (Workspace::new(), Workspace::new());
    let want = b.forward(&x, 2, &mut wb).to_vec();
    let got = a.forward_with(b.params(), &x, 2, &mut wa).to_vec();
    assert_eq!(got, want);
    assert_ne!(a.forward(&x, 2, &mut wa).to_vec(), want);
    // The shape alone runs it the same: no network of its own needed.
    assert_eq!(b.spec().forward_with(b.params(), &x, 2, &mut wa).to_vec(), want);
}
