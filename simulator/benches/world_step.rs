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

/// A whole control step as training flies it: every follower observes, the world flies
/// the period, every follower's reward; SPEC.md's model against one plane (SPEC-FLOCK.md:
/// neighbour slots, the separation term, the check at every RK4 substep). Issue 24's bar:
/// one plane within 1.5x of the step without.
fn bench_flock_step(c: &mut Criterion, followers: usize, same_altitude: bool) {
    let mut cfg = SimConfig::default();
    cfg.flock.same_altitude = same_altitude;
    let ep = EpisodeId::train(1, 0);
    let mut group = c.benchmark_group("control_step");
    group.throughput(Throughput::Elements(30 * followers as u64));
    let name = if same_altitude { "one_plane" } else { "spec" };
    group.bench_function(format!("{followers}_followers_{name}"), |b| {
        b.iter_batched_ref(
            || {
                let w = World::new(&cfg, followers, ep, Start::Random);
                let z = vec![0.0; w.inputs()];
                (w, RandomLeader::new(&cfg, ep), vec![0.1; followers], z)
            },
            |(w, leader, setpoints, z)| {
                let mut sum = 0.0;
                for _ in 0..30 {
                    for f in 0..followers {
                        w.observe_into(f, z);
                        sum += z[0];
                    }
                    w.step(setpoints, leader);
                    for f in 0..followers {
                        sum += w.reward(f);
                    }
                }
                std::hint::black_box(sum)
            },
            BatchSize::SmallInput,
        );
    });
    group.finish();
}

/// B pair worlds (one leader, one follower each) stepped together, as flock_rl's
/// FlockVectorEnv steps them (`World::step_together`: their UAVs share the SIMD lanes),
/// single thread: the Rust rate issue 25's Python figures stand beside.
fn bench_pairs_together(c: &mut Criterion, worlds: usize) {
    let cfg = SimConfig::default();
    let mut group = c.benchmark_group("pairs_together");
    group.throughput(Throughput::Elements(30 * worlds as u64));
    group.bench_function(format!("{worlds}_worlds"), |b| {
        b.iter_batched_ref(
            || {
                (0..worlds as u64)
                    .map(|k| {
                        let ep = EpisodeId::train(1, k);
                        (World::new(&cfg, 1, ep, Start::Random), RandomLeader::new(&cfg, ep))
                    })
                    .collect::<Vec<_>>()
            },
            |pairs| {
                let setpoints = [0.1];
                let sps: Vec<&[f64]> = vec![&setpoints; worlds];
                for _ in 0..30 {
                    let (mut ws, mut ls): (Vec<&mut World>, Vec<&mut dyn simulator::LeaderPolicy>) =
                        pairs.iter_mut().map(|(w, l)| (w, l as &mut dyn simulator::LeaderPolicy)).unzip();
                    World::step_together(&mut ws, &sps, &mut ls);
                }
            },
            BatchSize::LargeInput,
        );
    });
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_pairs_together(c, 1024);
    bench_world(c, 1);
    bench_world(c, 64);
    for n in [8, 64] {
        bench_flock_step(c, n, false);
        bench_flock_step(c, n, true);
    }
}

criterion_group!(world, benches);
criterion_main!(world);
