//! Timing of the learner's inner loop: one training step of the deep critic at the
//! paper's mini-batch (32), forward alone, batch-1 inference of the deep actor, and the
//! CACLA net's online (batch-1) training step. Single thread.

use criterion::{Criterion, criterion_group, criterion_main};
use nn::{Activation, Adam, Mlp, MlpSpec, Workspace, weighted_mse_grad};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Everything one training step touches, allocated once.
struct Trainer {
    net: Mlp,
    adam: Adam,
    ws: Workspace,
    d_out: Vec<f32>,
    x: Vec<f32>,
    target: Vec<f32>,
    batch: usize,
}

impl Trainer {
    fn new(spec: MlpSpec, batch: usize) -> Trainer {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let inputs = spec.inputs();
        let net = Mlp::new(spec, &mut rng);
        let n = net.params().len();
        Trainer {
            adam: Adam::new(n),
            d_out: vec![0.0; batch],
            x: (0..batch * inputs).map(|_| rng.random_range(-1.0..1.0)).collect(),
            target: (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect(),
            ws: Workspace::new(),
            net,
            batch,
        }
    }

    fn step(&mut self) -> f32 {
        let pred = self.net.forward(&self.x, self.batch, &mut self.ws);
        let loss = weighted_mse_grad(pred, &self.target, None, self.batch as f32, &mut self.d_out);
        self.net.backward_adam(&mut self.ws, &self.d_out, &mut self.adam, 1e-4, None);
        loss
    }
}

fn benches(c: &mut Criterion) {
    let mut deep = Trainer::new(MlpSpec::deep(6, Activation::Tanh), 32);
    c.bench_function("deep 6-256-256-128-1 train step, batch 32", |b| b.iter(|| black_box(deep.step())));
    c.bench_function("deep 6-256-256-128-1 forward, batch 32", |b| {
        b.iter(|| black_box(deep.net.forward(black_box(&deep.x), 32, &mut deep.ws)[0]))
    });
    let mut out = [0.0f32];
    c.bench_function("deep 6-256-256-128-1 inference, batch 1", |b| {
        b.iter(|| {
            deep.net.predict(black_box(&deep.x[..6]), 1, &mut deep.ws, &mut out);
            black_box(out[0])
        })
    });
    let mut cacla = Trainer::new(MlpSpec::cacla(6, Activation::Tanh), 1);
    c.bench_function("cacla 6-32-1 train step, batch 1", |b| b.iter(|| black_box(cacla.step())));
}

criterion_group!(mlp, benches);
criterion_main!(mlp);
