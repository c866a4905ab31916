//! The methods and the trainer against hand-checkable facts: checkpoints resume bit for
//! bit, two threads give the same bits as one, the TD error is Eq. 7, D1 takes only
//! positive-delta transitions, and learning improves the training curve.

use learner::nets::{Batch, INPUT_SCALE, Trained, td_errors};
use learner::{LearnerConfig, MethodKind, Schedule, TrainOptions, Trainer, build};
use nn::{Activation, MlpSpec, Workspace};
use replay::Transition;
use simulator::SimConfig;

fn opts(method: MethodKind, episodes: u64, envs: usize) -> TrainOptions {
    TrainOptions::new(method, episodes, envs, 3)
}

fn small() -> LearnerConfig {
    LearnerConfig { capacity: 2000, ..Default::default() }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("flock-learner-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn checkpoint_resume_is_bit_identical_for_every_method() {
    for method in [MethodKind::Cacla, MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg] {
        let mut straight = Trainer::new(SimConfig::default(), small(), opts(method, 6, 2)).unwrap();
        straight.run(&mut |_| {});
        let mut first = Trainer::new(SimConfig::default(), small(), opts(method, 6, 2)).unwrap();
        first.run_until(4, &mut |_| {});
        let ck = tmp(method.name()).join("ck.safetensors");
        first.save_checkpoint(&ck).unwrap();
        drop(first);
        let mut resumed = Trainer::resume(&ck, None).unwrap();
        assert_eq!(resumed.episodes_done(), 4);
        resumed.run(&mut |_| {});
        assert_eq!(
            straight.method().actor().params(),
            resumed.method().actor().params(),
            "{method}: resumed run differs"
        );
        assert_eq!(straight.curve(), resumed.curve(), "{method}");
        assert_eq!(straight.method().metrics(), resumed.method().metrics(), "{method}");
    }
}

#[test]
fn a_formation_counts_follower_episodes_and_resumes_bit_identically() {
    // Two environments of three followers each: a round is 6 follower-episodes.
    let formation = TrainOptions { followers: 3, ..opts(MethodKind::CacerDp, 12, 2) };
    let mut straight = Trainer::new(SimConfig::default(), small(), formation.clone()).unwrap();
    let mut rounds = Vec::new();
    straight.run(&mut |p| rounds.push((p.episodes_done, p.transitions)));
    assert_eq!(rounds, [(6, 180), (12, 360)], "30 steps x 3 followers x 2 environments per round");
    let mut first = Trainer::new(SimConfig::default(), small(), formation).unwrap();
    first.run_until(6, &mut |_| {});
    let ck = tmp("formation").join("ck.safetensors");
    first.save_checkpoint(&ck).unwrap();
    let mut resumed = Trainer::resume(&ck, None).unwrap();
    assert_eq!(resumed.options().followers, 3);
    resumed.run(&mut |_| {});
    assert_eq!(straight.method().actor().params(), resumed.method().actor().params());
    assert_eq!(straight.curve(), resumed.curve());
    // Episodes that are no multiple of the formation are refused, naming both.
    let odd = TrainOptions { followers: 3, ..opts(MethodKind::Cacer, 10, 1) };
    let e = Trainer::new(SimConfig::default(), small(), odd).err().expect("10 is no multiple of 3").to_string();
    assert!(e.contains("10") && e.contains("(3)"), "{e}");
}

#[test]
fn resume_rejects_a_damaged_checkpoint() {
    let mut t = Trainer::new(SimConfig::default(), small(), opts(MethodKind::Cacer, 2, 1)).unwrap();
    t.run(&mut |_| {});
    let ck = tmp("damaged").join("ck.safetensors");
    t.save_checkpoint(&ck).unwrap();
    let bytes = std::fs::read(&ck).unwrap();
    std::fs::write(&ck, &bytes[..bytes.len() / 2]).unwrap();
    let e = Trainer::resume(&ck, None).err().expect("a truncated checkpoint must not load").to_string();
    assert!(e.contains("checkpoint"), "{e}");
    std::fs::write(&ck, b"not a checkpoint at all").unwrap();
    assert!(Trainer::resume(&ck, None).is_err());
}

/// Every method on two threads (CACER-DP's halves side by side, the others' passes split)
/// trains the same bits as on one.
#[test]
fn two_threads_give_the_same_bits_as_one() {
    for method in [MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg, MethodKind::Cacla] {
        let run = |threads| {
            let cfg = LearnerConfig { threads, ..small() };
            let mut t = Trainer::new(SimConfig::default(), cfg, opts(method, 8, 2)).unwrap();
            t.run(&mut |_| {});
            (t.method().actor().params().to_vec(), t.method().metrics())
        };
        let (one, two) = (run(1), run(2));
        assert!(one.1.updates > 0 || method == MethodKind::Cacla, "{method}: no update ran");
        assert_eq!(one, two, "{method}");
    }
}

/// Recording what the actor's batches relate (issue 23's diagnostic) trains the same bits,
/// and it records every actor batch of the CACER family (none for DDPG and CACLA).
#[test]
fn recording_the_actor_batches_changes_nothing() {
    for method in [MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg, MethodKind::Cacla] {
        for threads in [1, 2] {
            let run = |record: bool| {
                let cfg = LearnerConfig { threads, ..small() };
                let mut t = Trainer::new(SimConfig::default(), cfg, opts(method, 8, 2)).unwrap();
                let records = t.method_mut().record_actor_batches(record);
                t.run(&mut |_| {});
                let stats = t.method_mut().take_actor_batches();
                (t.method().actor().params().to_vec(), t.method().critic().params().to_vec(), records, stats)
            };
            let (off, on) = (run(false), run(true));
            assert_eq!((&off.0, &off.1), (&on.0, &on.1), "{method} threads {threads}");
            let family = matches!(method, MethodKind::Cacer | MethodKind::CacerP | MethodKind::CacerDp);
            assert_eq!(on.2, family, "{method}");
            if family {
                let s = on.3.unwrap();
                assert!(s.batches > 100 && s.signed.n == 32 * s.batches, "{method}: {s:?}");
                assert!(s.signed.correlation().is_some(), "{method}");
            } else {
                assert_eq!(on.3, None, "{method}");
            }
        }
    }
}

/// learner.actor_delta_threshold: with a threshold no TD error reaches, CACER-DP's actor
/// never moves (D' stays empty) while its critic learns; a moderate one moves it, but
/// elsewhere than SPEC.md's delta > 0.
#[test]
fn cacer_dp_actor_learns_only_from_tuples_above_the_threshold() {
    let run = |k: f64| {
        let cfg = LearnerConfig { actor_delta_threshold: k, ..small() };
        let mut t = Trainer::new(SimConfig::default(), cfg, opts(MethodKind::CacerDp, 6, 1)).unwrap();
        let (actor0, critic0) = (t.method().actor().params().to_vec(), t.method().critic().params().to_vec());
        t.run(&mut |_| {});
        (
            actor0 != t.method().actor().params(),
            critic0 != t.method().critic().params(),
            t.method().actor().params().to_vec(),
        )
    };
    let (never, spec, some) = (run(100.0), run(0.0), run(1.0));
    assert_eq!((never.0, never.1), (false, true));
    assert!(spec.0 && some.0);
    assert_ne!(spec.2, some.2);
}

#[test]
fn different_seeds_train_different_policies() {
    let mut a = Trainer::new(SimConfig::default(), small(), opts(MethodKind::Cacer, 3, 1)).unwrap();
    let mut b =
        Trainer::new(SimConfig::default(), small(), TrainOptions { seed: 4, ..opts(MethodKind::Cacer, 3, 1) }).unwrap();
    a.run(&mut |_| {});
    b.run(&mut |_| {});
    assert_ne!(a.method().actor().params(), b.method().actor().params());
}

/// A transition of width 6, owned; `view()` is what the learner takes.
#[derive(Clone, Copy)]
struct Tr {
    z: [f32; 6],
    action: f32,
    reward: f32,
    z_next: [f32; 6],
}

impl Tr {
    fn view(&self) -> Transition<'_> {
        Transition { z: &self.z, action: self.action, reward: self.reward, z_next: &self.z_next }
    }
}

fn transition(i: usize) -> Tr {
    let f = i as f32;
    Tr {
        z: [30.0 + f, -20.0 + 0.5 * f, 0.1, 0.05, -0.02, 0.1],
        action: (0.37 * f).sin(),
        reward: if i.is_multiple_of(3) { 0.5 } else { -(f % 7.0) * 3.0 },
        z_next: [31.0 + f, -19.0 + 0.5 * f, 0.12, 0.07, -0.01, 0.0],
    }
}

#[test]
fn td_error_is_eq7_with_normalised_inputs() {
    let mut rng = simulator::EpisodeId::train(0, 0).stream(0, simulator::Purpose::NetworkInit);
    let mut critic = Trained::new(MlpSpec::deep(6, Activation::Identity), &mut rng);
    let ts: Vec<Tr> = (0..5).map(transition).collect();
    let mut b = Batch::default();
    b.gather(ts.iter().map(|t| (t.view(), 1.0)), 1.0);
    let (mut ws, mut ws2, mut delta) = (Workspace::new(), Workspace::new(), Vec::new());
    td_errors(&critic.net, &mut critic.ws, &mut ws2, &b, 0.95, &mut delta);
    for (t, d) in ts.iter().zip(&delta) {
        let norm = |z: &[f32; 6]| -> Vec<f32> { z.iter().zip(INPUT_SCALE).map(|(v, s)| v * s).collect() };
        let v = critic.net.forward(&norm(&t.z), 1, &mut ws)[0];
        let v_next = critic.net.forward(&norm(&t.z_next), 1, &mut ws)[0];
        let want = t.reward + 0.95 * v_next - v;
        assert!((d - want).abs() <= 1e-4 * (1.0 + want.abs()), "{d} vs {want}");
    }
    // The normalisation is SPEC.md's: metres / 100, angles / pi.
    assert_eq!(INPUT_SCALE[0], 0.01);
    assert!((INPUT_SCALE[2] * std::f32::consts::PI - 1.0).abs() < 1e-7);
    let _ = &mut critic;
}

#[test]
fn cacer_dp_puts_only_positive_delta_transitions_into_d1() {
    let cfg = small();
    let mut m = build(MethodKind::CacerDp, &cfg, 0.95, 1, 6).unwrap();
    let s = Schedule::at(&cfg, 0, 0);
    for i in 0..200 {
        m.insert(transition(i).view(), &s);
    }
    let metrics = m.metrics();
    assert_eq!(metrics.critic_buffer, 200);
    // Recompute every delta with a critic initialised as the method's was, and count.
    let mut rng = simulator::EpisodeId::train(1, 0).stream(0, simulator::Purpose::NetworkInit);
    let _actor = Trained::new(MlpSpec::deep(6, Activation::Tanh), &mut rng);
    let critic = Trained::new(MlpSpec::deep(6, Activation::Identity), &mut rng);
    let mut positive = 0;
    let (mut ws, mut ws2, mut delta) = (Workspace::new(), Workspace::new(), Vec::new());
    for i in 0..200 {
        let mut b = Batch::default();
        b.gather(std::iter::once((transition(i).view(), 1.0)), 1.0);
        td_errors(&critic.net, &mut ws, &mut ws2, &b, 0.95, &mut delta);
        positive += (delta[0] > 0.0) as usize;
    }
    assert_eq!(metrics.actor_buffer, positive, "D1 {} vs positive {positive}", metrics.actor_buffer);
    assert!(positive > 0 && positive < 200);
    // The actor is not updated before D1 holds a batch; updates then run.
    assert!(m.update(&s).is_some());
    assert!(m.metrics().td_variance > 0.0);
}

#[test]
fn learning_improves_the_training_curve() {
    // 300 episodes: the last block of 100 must beat the first by a margin. DDPG (the
    // default) under the default environment; CACER-DP, which learns more slowly there
    // (README: why the CACER family trails), under the calmer 1 deg/s reading.
    let mut calm = SimConfig::default();
    calm.disturbance.eta_psi_std_deg_s = 1.0;
    for (method, sim, margin) in [(MethodKind::Ddpg, SimConfig::default(), 10.0), (MethodKind::CacerDp, calm, 5.0)] {
        let mut t = Trainer::new(sim, LearnerConfig::default(), opts(method, 300, 1)).unwrap();
        t.run(&mut |_| {});
        let c = t.curve().points();
        assert_eq!(c.len(), 3);
        eprintln!("{method}: {c:?}");
        assert!(c[2].g_ave > c[0].g_ave + margin, "{method}: no learning: {c:?}");
    }
}

#[test]
fn one_batch_update_moves_the_actor_toward_positive_delta_actions_only_and_cuts_the_td_loss() {
    use learner::nets::OneBatchUpdate;
    let mut rng = simulator::EpisodeId::train(2, 0).stream(0, simulator::Purpose::NetworkInit);
    let mut actor = Trained::new(MlpSpec::deep(6, Activation::Tanh), &mut rng);
    let mut critic = Trained::new(MlpSpec::deep(6, Activation::Identity), &mut rng);
    // Rewards far above and below what a fresh critic predicts: delta's sign is the reward's.
    let ts: Vec<Tr> = (0..32)
        .map(|i| {
            let (reward, action) = if i % 2 == 0 { (30.0, 0.8) } else { (-30.0, -0.8) };
            Tr { reward, action, ..transition(i) }
        })
        .collect();
    let mut step = OneBatchUpdate::default();
    step.batch.gather(ts.iter().map(|t| (t.view(), 1.0)), 1.0);
    let norm: Vec<f32> = step.batch.z.clone();
    let mut ws = Workspace::new();
    let before: Vec<f32> = actor.net.forward(&norm, 32, &mut ws).to_vec();
    let v_before: Vec<f32> = critic.net.forward(&norm, 32, &mut ws).to_vec();
    let next: Vec<f32> = step.batch.z_next.clone();
    let targets: Vec<f32> =
        critic.net.forward(&next, 32, &mut ws).iter().zip(&ts).map(|(v, t)| t.reward + 0.95 * v).collect();
    let s = Schedule { sigma: 0.0, alpha: 1e-4, beta: 1e-3, eta: 1.0 };
    step.run(&mut actor, &mut critic, 0.95, &s);
    for (i, d) in step.delta.iter().enumerate() {
        assert_eq!(*d > 0.0, i % 2 == 0, "delta {i} = {d}");
    }
    let after: Vec<f32> = actor.net.forward(&norm, 32, &mut ws).to_vec();
    let v_after: Vec<f32> = critic.net.forward(&norm, 32, &mut ws).to_vec();
    // Eq. 8: the actor output moves toward a = 0.8 on the delta > 0 rows (on average: one
    // shared network moves every row).
    let gap = |v: &[f32]| (0..32).step_by(2).map(|i| (0.8 - v[i]).abs()).sum::<f32>();
    assert!(gap(&after) < gap(&before), "actor did not move toward the positive-delta actions");
    // The delta < 0 rows asked for -0.8; were they used, the pulls would cancel.
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    assert!(mean(&after) > mean(&before) + 1e-3, "the actor followed delta <= 0 rows too");
    // Eq. 6: the squared TD error against the (fixed) targets g + gamma V(z') shrinks.
    let loss = |v: &[f32]| v.iter().zip(&targets).map(|(v, y)| (y - v).powi(2)).sum::<f32>();
    assert!(loss(&v_after) < loss(&v_before), "critic step did not reduce the TD loss");
}
