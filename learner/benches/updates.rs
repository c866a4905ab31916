//! Learner updates per second of each method at batch 32 (issue 3), single thread, and
//! CACER-DP with its actor and critic halves on two threads.
//!
//! Each method is first trained in-process for 200 episodes (6,000 transitions), so that
//! its buffers, priorities and networks are in a state training really meets (D1 of
//! CACER-DP holds the positive-delta transitions, the actor batches D' are their real
//! size); then each iteration is one update. CACLA has no replay: its iteration is one
//! online update on one transition.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learner::{LearnerConfig, MethodKind, TrainOptions, Trainer};
use simulator::SimConfig;

fn bench(c: &mut Criterion) {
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
        let opts = TrainOptions::new(kind, 200, 1, 1);
        let mut trainer = Trainer::new(SimConfig::default(), cfg, opts).unwrap();
        trainer.run(&mut |_| {});
        let s = trainer.schedule();
        let m = trainer.method_mut();
        let metrics = m.metrics();
        eprintln!(
            "{kind}: actor buffer {}, critic buffer {}, updates so far {}",
            metrics.actor_buffer, metrics.critic_buffer, metrics.updates
        );
        let sample = replay::Transition {
            z: [50.0, 10.0, 0.1, 0.05, 0.0, 0.1],
            action: 0.2,
            reward: -3.0,
            z_next: [51.0, 9.0, 0.1, 0.1, 0.0, 0.0],
        };
        group.bench_function(format!("{}_threads{threads}", kind.name()), |b| {
            b.iter(|| {
                if kind == MethodKind::Cacla {
                    m.insert(&sample, &s);
                } else {
                    m.update(&s).expect("buffers hold a batch");
                }
            })
        });
    }
    group.finish();
}

criterion_group!(updates, bench);
criterion_main!(updates);
