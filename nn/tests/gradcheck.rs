//! Backward against central finite differences of the f64 reference, for parameter
//! gradients and dLoss/dx, on both kernel paths. The loss is L = sum_i c_i * out_i, so
//! d_out = c.

mod common;
use common::*;
use nn::{Activation, Mlp, MlpSpec, Workspace};

const H: f64 = 1e-6;

fn loss(spec: &MlpSpec, p: &[f64], x: &[f64], c: &[f64], batch: usize) -> f64 {
    let out = reference_forward(spec, p, x, batch);
    out.iter().zip(c).map(|(o, c)| o * c).sum()
}

/// Analytic gradients from the crate.
fn analytic(net: &Mlp, x: &[f32], c: &[f32], batch: usize) -> (Vec<f32>, Vec<f32>) {
    let mut ws = Workspace::new();
    net.forward(x, batch, &mut ws);
    // Garbage in the outputs: backward must overwrite, not accumulate.
    let mut grads = vec![f32::NAN; net.params().len()];
    let mut dx = vec![f32::NAN; x.len()];
    net.backward(&mut ws, c, &mut grads, Some(&mut dx));
    (grads, dx)
}

fn check_coords(net: &Mlp, batch: usize, seed: u64, coords: &[usize]) {
    let spec = net.spec().clone();
    let x = random_vec(&mut rng(seed), batch * spec.inputs(), 1.5);
    let c = random_vec(&mut rng(seed + 1), batch * spec.outputs(), 1.0);
    let (grads, dx) = analytic(net, &x, &c, batch);
    let (p, x64, c64) = (to64(net.params()), to64(&x), to64(&c));
    let tol = |a: f32, n: f64| close(f64::from(a), n, 2e-4, 2e-3);
    for &k in coords {
        let (mut up, mut down) = (p.clone(), p.clone());
        up[k] += H;
        down[k] -= H;
        let num = (loss(&spec, &up, &x64, &c64, batch) - loss(&spec, &down, &x64, &c64, batch)) / (2.0 * H);
        assert!(
            tol(grads[k], num),
            "{} batch {batch}: dL/dparam[{k}] analytic {} numeric {num}",
            spec.describe(),
            grads[k]
        );
    }
    for k in 0..x.len() {
        let (mut up, mut down) = (x64.clone(), x64.clone());
        up[k] += H;
        down[k] -= H;
        let num = (loss(&spec, &p, &up, &c64, batch) - loss(&spec, &p, &down, &c64, batch)) / (2.0 * H);
        assert!(tol(dx[k], num), "{} batch {batch}: dL/dx[{k}] analytic {} numeric {num}", spec.describe(), dx[k]);
    }
}

#[test]
fn small_net_all_parameters_every_activation() {
    for hidden in ALL {
        for output in ALL {
            let spec = small_spec(hidden, output);
            let net = random_mlp(spec.clone(), 21);
            let all: Vec<usize> = (0..spec.num_params()).collect();
            // Batch 1 and 2 take the loop kernels, 5 and 8 sgemm.
            for batch in [1, 2, 5, 8] {
                check_coords(&net, batch, 30 + batch as u64, &all);
            }
        }
    }
}

#[test]
fn deep_net_sampled_parameters() {
    for (spec, seed) in [(MlpSpec::deep(6, Activation::Tanh), 40), (MlpSpec::deep(7, Activation::Identity), 41)] {
        let net = random_mlp(spec.clone(), seed);
        // A few coordinates in every tensor, first and last included.
        let mut coords = Vec::new();
        let mut r = rng(seed);
        for t in spec.layout() {
            coords.extend([t.offset, t.offset + t.len - 1]);
            coords.extend((0..4).map(|_| t.offset + rand::Rng::random_range(&mut r, 0..t.len)));
        }
        for batch in [1, 32] {
            check_coords(&net, batch, seed + batch as u64, &coords);
        }
    }
}

#[test]
fn cacla_net_all_parameters() {
    let spec = MlpSpec::cacla(6, Activation::Tanh);
    let net = random_mlp(spec.clone(), 50);
    let all: Vec<usize> = (0..spec.num_params()).collect();
    check_coords(&net, 1, 51, &all);
}

#[test]
fn backward_without_d_input_gives_same_parameter_grads() {
    let net = random_mlp(MlpSpec::deep(6, Activation::Tanh), 60);
    let x = random_vec(&mut rng(61), 32 * 6, 1.0);
    let c = random_vec(&mut rng(62), 32, 1.0);
    let (with, _) = analytic(&net, &x, &c, 32);
    let mut ws = Workspace::new();
    net.forward(&x, 32, &mut ws);
    let mut without = vec![0.0; with.len()];
    net.backward(&mut ws, &c, &mut without, None);
    assert_eq!(with, without);
    // Twice in a row on the same forward: identical (backward leaves the cache intact).
    let mut again = vec![1.0; with.len()];
    net.backward(&mut ws, &c, &mut again, None);
    assert_eq!(with, again);
}

#[test]
#[should_panic(expected = "backward: the workspace holds a forward of another network")]
fn backward_on_another_nets_workspace_panics() {
    let a = random_mlp(MlpSpec::cacla(6, Activation::Tanh), 1);
    let b = random_mlp(MlpSpec::deep(6, Activation::Tanh), 2);
    let mut ws = Workspace::new();
    a.forward(&[0.0; 6], 1, &mut ws);
    let mut g = vec![0.0; b.params().len()];
    b.backward(&mut ws, &[1.0], &mut g, None);
}

#[test]
#[should_panic(expected = "backward: the workspace holds a forward of another network")]
fn backward_on_a_clones_workspace_panics() {
    // Same shape (a target network, say), different parameters: still refused.
    let a = random_mlp(MlpSpec::cacla(6, Activation::Tanh), 1);
    let b = a.clone();
    let mut ws = Workspace::new();
    a.forward(&[0.0; 6], 1, &mut ws);
    let mut g = vec![0.0; b.params().len()];
    b.backward(&mut ws, &[1.0], &mut g, None);
}

/// The fused backward + Adam pass leaves the same bits as backward then Adam::step, over
/// several steps (Adam's moments carry on), at the paper's batch, an odd batch and batch 1,
/// for a net with several outputs too; its input gradient is the unfused one.
#[test]
fn backward_adam_is_backward_then_adam_to_the_bit() {
    let odd = MlpSpec { sizes: vec![7, 30, 13, 3], hidden: Activation::Relu, output: Activation::Tanh };
    for (spec, batch) in
        [(MlpSpec::deep(6, Activation::Tanh), 32), (MlpSpec::deep(6, Activation::Identity), 13), (odd, 1)]
    {
        let mut fused = random_mlp(spec.clone(), 70);
        let mut plain = fused.clone();
        let (mut adam_f, mut adam_p) = (nn::Adam::new(spec.num_params()), nn::Adam::new(spec.num_params()));
        let (mut ws_f, mut ws_p) = (Workspace::new(), Workspace::new());
        let mut grads = vec![0.0; spec.num_params()];
        for step in 0..4 {
            let x = random_vec(&mut rng(71 + step), batch * spec.inputs(), 1.0);
            let c = random_vec(&mut rng(81 + step), batch * spec.outputs(), 1.0);
            let (mut dx_f, mut dx_p) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            fused.forward(&x, batch, &mut ws_f);
            fused.backward_adam(&mut ws_f, &c, &mut adam_f, 1e-3, Some(&mut dx_f));
            plain.forward(&x, batch, &mut ws_p);
            plain.backward(&mut ws_p, &c, &mut grads, Some(&mut dx_p));
            adam_p.step(plain.params_mut(), &grads, 1e-3);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(fused.params()), bits(plain.params()), "{:?} step {step}", spec.sizes);
            assert_eq!(bits(&adam_f.m), bits(&adam_p.m));
            assert_eq!(bits(&adam_f.v), bits(&adam_p.v));
            assert_eq!(bits(&dx_f), bits(&dx_p));
            assert_ne!(fused.params(), random_mlp(spec.clone(), 70).params(), "the step moved the weights");
        }
    }
}

/// The input gradient alone is the one backward gives beside the parameter gradients.
#[test]
fn backward_input_is_backwards_input_gradient() {
    let net = random_mlp(MlpSpec::deep(7, Activation::Identity), 90);
    let x = random_vec(&mut rng(91), 32 * 7, 1.0);
    let c = random_vec(&mut rng(92), 32, 1.0);
    let (_, want) = analytic(&net, &x, &c, 32);
    let mut ws = Workspace::new();
    net.forward(&x, 32, &mut ws);
    let mut got = vec![f32::NAN; x.len()];
    net.backward_input(&mut ws, &c, &mut got);
    assert_eq!(got, want);
}
