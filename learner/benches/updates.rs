//! Learner updates per second of each method at batch 32 (issue 3), single thread, and
//! CACER-DP with its actor and critic halves on two threads. The buffers are first filled
//! with 20,000 transitions from random-policy episodes; each iteration is one update.
//! (CACLA has no replay: its iteration is one online update on one transition.)

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learner::{LearnerConfig, MethodKind, Schedule, build};
use rand::Rng;
use replay::Transition;
use simulator::{EpisodeId, RandomLeader, SimConfig, Start, World};

fn transitions(n: usize) -> Vec<Transition> {
    let cfg = SimConfig::default();
    let mut out = Vec::with_capacity(n);
    let mut e = 0;
    let mut rng = EpisodeId::train(99, 0).stream(1, simulator::Purpose::Exploration);
    while out.len() < n {
        let ep = EpisodeId::train(99, e);
        let mut w = World::new(&cfg, 1, ep, Start::Random);
        let mut leader = RandomLeader::new(&cfg, ep);
        while !w.is_done() && out.len() < n {
            let z = w.observe(0);
            let a: f32 = rng.random_range(-1.0..1.0);
            let r = simulator::mdp::roll_setpoint(z[3], a as f64 * 15f64.to_radians(), 30f64.to_radians());
            w.step(&[r], &mut leader);
            out.push(Transition {
                z: z.map(|v| v as f32),
                action: a,
                reward: w.reward(0) as f32,
                z_next: w.observe(0).map(|v| v as f32),
            });
        }
        e += 1;
    }
    out
}

fn bench(c: &mut Criterion) {
    let data = transitions(20_000);
    let mut group = c.benchmark_group("update");
    group.throughput(Throughput::Elements(1));
    let cases = [
        (MethodKind::Cacla, 1),
        (MethodKind::Cacer, 1),
        (MethodKind::CacerP, 1),
        (MethodKind::CacerDp, 1),
        (MethodKind::CacerDp, 2),
        (MethodKind::Ddpg, 1),
    ];
    for (kind, threads) in cases {
        let cfg = LearnerConfig { threads, ..Default::default() };
        let mut m = build(kind, &cfg, 0.95, 1).unwrap();
        let s = Schedule::at(&cfg, 0, 0);
        for t in &data {
            m.insert(t, &s);
        }
        let mut i = 0;
        group.bench_function(format!("{}_threads{threads}", kind.name()), |b| {
            b.iter(|| {
                if kind == MethodKind::Cacla {
                    m.insert(&data[i % data.len()], &s);
                    i += 1;
                } else {
                    m.update(&s).expect("buffers are full");
                }
            })
        });
    }
    group.finish();
}

criterion_group!(updates, bench);
criterion_main!(updates);
