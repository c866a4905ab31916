//! Observations wider than SPEC.md's 6 (a follower's z and its neighbour slots, 6 + 5 k
//! values): every method trains on them, checkpoints them and resumes bit for bit, and a
//! checkpoint of another width is refused, naming both.

use learner::checkpoint::Checkpoint;
use learner::{LearnerConfig, Method, MethodKind, Schedule, build};
use replay::Transition;

/// 6 + 5 k for k = 4 neighbours.
const WIDE: usize = 26;

const LEARNING: [MethodKind; 5] =
    [MethodKind::Cacla, MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg];

fn small() -> LearnerConfig {
    LearnerConfig { capacity: 2000, ..Default::default() }
}

/// Transition `i` of `width` values: SPEC.md's raw z first (metres, radians), then
/// neighbour slots at network scale.
fn wide(i: usize, width: usize) -> (Vec<f32>, f32, f32, Vec<f32>) {
    let f = i as f32;
    let raw = |d: f32| [30.0 + f + d, -20.0 + 0.5 * f + d, 0.1, 0.05 + 0.01 * d, -0.02, 0.1 - 0.1 * d];
    let slots = |d: f32| (6..width).map(move |k| ((k as f32 + f) * 0.37 + d).sin());
    let z = raw(0.0).into_iter().chain(slots(0.0)).collect();
    let z_next = raw(1.0).into_iter().chain(slots(0.1)).collect();
    let reward = if i.is_multiple_of(3) { 0.5 } else { -(f % 7.0) * 3.0 };
    (z, (0.37 * f).sin(), reward, z_next)
}

fn insert(m: &mut dyn Method, i: usize, width: usize, s: &Schedule) {
    let (z, action, reward, z_next) = wide(i, width);
    m.insert(Transition { z: &z, action, reward, z_next: &z_next }, s);
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[test]
fn every_method_trains_on_wide_observations() {
    let cfg = small();
    let s = Schedule::at(&cfg, 0, 0);
    for kind in LEARNING {
        let mut m = build(kind, &cfg, 0.95, 7, WIDE).unwrap();
        assert_eq!(m.actor().spec().inputs(), WIDE, "{kind}");
        let critic_inputs = if kind == MethodKind::Ddpg { WIDE + 1 } else { WIDE };
        assert_eq!(m.critic().spec().inputs(), critic_inputs, "{kind}");
        let actor0 = m.actor().params().to_vec();
        for i in 0..300 {
            insert(m.as_mut(), i, WIDE, &s);
        }
        let mut updates = 0;
        for _ in 0..100 {
            if let Some(u) = m.update(&s) {
                updates += 1;
                assert!(u.actor_loss.is_finite() && u.critic_loss.is_finite() && u.td_abs_mean.is_finite(), "{kind}");
            }
        }
        let metrics = m.metrics();
        if kind == MethodKind::Cacla {
            assert_eq!((updates, metrics.updates), (0, 300), "CACLA learns online, on insert");
        } else {
            assert_eq!(updates, 100, "{kind}");
            assert_eq!(metrics.critic_buffer, 300, "{kind}");
        }
        let l = metrics.last;
        assert!(l.actor_loss.is_finite() && l.critic_loss.is_finite() && l.td_abs_mean.is_finite(), "{kind}");
        assert!(finite(m.actor().params()) && finite(m.critic().params()), "{kind}");
        assert_ne!(m.actor().params(), &actor0[..], "{kind}: the actor never moved");
        let z = learner::nets::input_scale(WIDE);
        let mut ws = nn::Workspace::new();
        let a = m.actor().forward(&z, 1, &mut ws)[0];
        assert!(a.is_finite() && (-1.0..=1.0).contains(&a), "{kind}: {a}");
    }
}

/// A method at `width`, `inserted` transitions in, `updates` updates run.
fn trained(kind: MethodKind, width: usize, inserted: usize, updates: usize) -> Box<dyn Method> {
    let cfg = small();
    let s = Schedule::at(&cfg, 0, 0);
    let mut m = build(kind, &cfg, 0.95, 11, width).unwrap();
    for i in 0..inserted {
        insert(m.as_mut(), i, width, &s);
    }
    for _ in 0..updates {
        m.update(&s);
    }
    m
}

fn through_bytes(m: &dyn Method) -> Checkpoint {
    let mut ck = Checkpoint::new();
    m.save(&mut ck);
    Checkpoint::from_bytes(&ck.to_bytes().unwrap()).unwrap()
}

#[test]
fn wide_checkpoints_resume_bit_identically() {
    let cfg = small();
    let s = Schedule::at(&cfg, 0, 0);
    for kind in LEARNING {
        let mut straight = trained(kind, WIDE, 300, 40);
        let ck = through_bytes(straight.as_ref());
        let mut resumed = build(kind, &cfg, 0.95, 11, WIDE).unwrap();
        resumed.load(&ck).unwrap();
        assert_eq!(resumed.metrics().updates, straight.metrics().updates, "{kind}");
        // Going on, both draw and learn the same: same batches, same bits.
        for i in 300..360 {
            insert(straight.as_mut(), i, WIDE, &s);
            insert(resumed.as_mut(), i, WIDE, &s);
            assert_eq!(straight.update(&s), resumed.update(&s), "{kind}");
        }
        assert_eq!(straight.actor().params(), resumed.actor().params(), "{kind}: resumed run differs");
        assert_eq!(straight.critic().params(), resumed.critic().params(), "{kind}");
        assert_eq!(straight.metrics(), resumed.metrics(), "{kind}");
        // The checkpoint holds rows of 2 w + 2 values and says its width.
        if kind != MethodKind::Cacla {
            let ring = if kind == MethodKind::CacerDp { "d2" } else { "buffer" };
            assert_eq!(ck.u64(&format!("{ring}.width")).unwrap(), [WIDE as u64]);
            assert_eq!(ck.f32(&format!("{ring}.transitions")).unwrap().len(), 300 * (2 * WIDE + 2), "{kind}");
        }
    }
}

#[test]
fn a_checkpoint_of_another_width_is_refused_naming_both() {
    let cfg = small();
    for kind in [MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg] {
        let ck = through_bytes(trained(kind, WIDE, 100, 0).as_ref());
        let e = build(kind, &cfg, 0.95, 11, 6).unwrap().load(&ck).err().expect("26 into 6").to_string();
        assert!(e.contains("width 26") && e.contains("this run's observations are 6 wide"), "{kind}: {e}");
        let ck = through_bytes(trained(kind, 6, 100, 0).as_ref());
        let e = build(kind, &cfg, 0.95, 11, WIDE).unwrap().load(&ck).err().expect("6 into 26").to_string();
        assert!(e.contains("width 6") && e.contains("are 26 wide"), "{kind}: {e}");
    }
}

#[test]
#[should_panic(expected = "the buffer stores width 26")]
fn a_method_panics_on_a_transition_of_another_width() {
    // The learner core refuses these before they reach a method (`LearnerCore::ingest`).
    let cfg = small();
    let mut m = build(MethodKind::Ddpg, &cfg, 0.95, 1, WIDE).unwrap();
    insert(m.as_mut(), 0, 6, &Schedule::at(&cfg, 0, 0));
}
