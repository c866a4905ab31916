//! The hand-rolled `nn::PairWorker` against what a careful engineer would reach for first:
//! `rayon::join` (a pool of two) and `std::thread::scope` (a thread per call). The job is
//! the learner's kind: the two halves of the deep critic's forward pass, each half its own
//! workspace, at two sizes (the learner splits every large product, so it joins thousands
//! of times per second on jobs of tens of microseconds). Sequential is the baseline.
//!
//! `cargo bench -p nn --bench pair_join` (two free cores: pause other work).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nn::{Activation, Mlp, MlpSpec, PairWorker, Workspace};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let net = Mlp::new(MlpSpec::deep(6, Activation::Tanh), &mut rng);
    let pair = PairWorker::new();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("a pool of two");
    let mut g = c.benchmark_group("two halves of the deep critic's forward pass");
    for rows in [2usize, 16] {
        let x: Vec<f32> = (0..rows * 6).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut wa, mut wb) = (Workspace::new(), Workspace::new());
        let half = |ws: &mut Workspace| black_box(net.forward(black_box(&x), rows, ws)[0]);
        g.bench_with_input(BenchmarkId::new("sequential", rows), &rows, |b, _| {
            b.iter(|| (half(&mut wa), half(&mut wb)))
        });
        g.bench_with_input(BenchmarkId::new("nn::PairWorker", rows), &rows, |b, _| {
            b.iter(|| pair.join(|| half(&mut wa), || half(&mut wb)))
        });
        g.bench_with_input(BenchmarkId::new("rayon::join (pool of 2)", rows), &rows, |b, _| {
            b.iter(|| pool.install(|| rayon::join(|| half(&mut wa), || half(&mut wb))))
        });
        g.bench_with_input(BenchmarkId::new("std::thread::scope", rows), &rows, |b, _| {
            b.iter(|| {
                std::thread::scope(|s| {
                    let a = s.spawn(|| half(&mut wa));
                    let rb = half(&mut wb);
                    (a.join().expect("no panic"), rb)
                })
            })
        });
    }
    g.finish();
}

criterion_group!(pair_join, benches);
criterion_main!(pair_join);
