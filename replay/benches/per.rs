//! Cost of one learner step's replay work at the paper's capacity
//! N = 100000: sample 32 with weights, then 32 priority updates; plus push.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, Transition, UniformBuffer};

const N: usize = 100_000;

/// A transition of SPEC.md's width 6, all zeros.
const ZERO: Transition<'static> = Transition { z: &[0.0; 6], action: 0.0, reward: 0.0, z_next: &[0.0; 6] };

fn full_buffer(rng: &mut ChaCha8Rng) -> PrioritizedBuffer {
    let mut buf = PrioritizedBuffer::new(N, 6, 0.6).unwrap();
    for _ in 0..N {
        let s = buf.push(ZERO);
        buf.update_priority(s, rng.random_range(0.01..3.0));
    }
    buf
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut buf = full_buffer(&mut rng);
    let mut out = Vec::with_capacity(32);
    c.bench_function("per sample(32) + 32 updates, N=1e5", |b| {
        b.iter(|| {
            buf.sample(32, 0.5, &mut rng, &mut out);
            for s in &out {
                let p = 0.01 + rng.random::<f64>() * 3.0;
                buf.update_priority(s.slot, p);
            }
            black_box(&out);
        })
    });
    c.bench_function("per push, N=1e5 (full, evicting)", |b| b.iter(|| black_box(buf.push(ZERO))));
    let mut uni = UniformBuffer::new(N, 6).unwrap();
    for _ in 0..N {
        uni.push(ZERO);
    }
    let mut slots = Vec::with_capacity(32);
    c.bench_function("uniform sample(32), N=1e5", |b| {
        b.iter(|| {
            uni.sample(32, &mut rng, &mut slots);
            black_box(&slots);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
