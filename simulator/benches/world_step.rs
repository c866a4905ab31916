//! Control steps per second of the simulator, single thread (issue 2's bars: 300k
//! follower steps/s for one pair, 1M follower steps/s in a 64-follower world).
//! Each control step is 20 RK4 substeps per UAV plus the disturbance draws.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use simulator::{EpisodeId, RandomLeader, SimConfig, Start, World};

fn bench_world(c: &mut Criterion, followers: usize) {
    let cfg = SimConfig::default();
    let ep = EpisodeId::train(1, 0);
    let mut group = c.benchmark_group("world_step");
    // Throughput in follower control steps: one iteration flies a 30-step episode.
    group.throughput(Throughput::Elements(30 * followers as u64));
    group.bench_function(format!("{followers}_followers"), |b| {
        b.iter_batched_ref(
            || {
                let w = World::new(&cfg, followers, ep, Start::Random);
                (w, RandomLeader::new(&cfg, ep), vec![0.1; followers])
            },
            |(w, leader, setpoints)| {
                for _ in 0..30 {
                    w.step(setpoints, leader);
                }
            },
            BatchSize::SmallInput,
        );
    });
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_world(c, 1);
    bench_world(c, 64);
}

criterion_group!(world, benches);
criterion_main!(world);
