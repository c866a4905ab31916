//! The learner process: receives every follower's transitions, feeds the method's buffers,
//! trains at the configured replay ratio, and publishes the actor's weights (one loaned
//! `[f32]` blob with a version and the layout hash) every K updates.
//!
//! Nothing is lost silently: the transition service never overwrites (a follower waits
//! while the learner's buffer is full), and the report counts every transition received,
//! per follower, so that a launcher can compare with what the followers sent.

use crate::config::LearnerConfig;
use crate::method::{self, Method, MethodKind};
use crate::schedule::Schedule;
use crate::trainer::policy_file;
use messages::bus::{Bus, BusError, Topic, publish_weights, refresh, wait};
use messages::{PROTOCOL_VERSION, WeightsHeader, check_protocol, flags};
use replay::Transition;
use simulator::SimConfig;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct LearnerProcessOptions {
    pub run_id: String,
    pub method: MethodKind,
    pub seed: u64,
    /// Publish new weights every this many updates.
    pub publish_every: u64,
    /// How long to wait for the simulator, and then for the next transition.
    pub timeout: Duration,
    /// Where the trained policy goes at the end.
    pub policy_out: PathBuf,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct LearnerReport {
    pub transitions: u64,
    /// Transitions received per follower id (index 0 unused: the leader sends none).
    pub per_follower: Vec<u64>,
    pub updates: u64,
    /// Follower-episodes completed (a follower's last transition of an episode).
    pub episodes: u64,
    /// Weights versions published (the last one).
    pub weights_version: u64,
    /// The newest weights version any transition was chosen with.
    pub newest_version_in_transitions: u64,
    /// Transitions refused (not finite, action outside [-1, 1], follower id 0 or above
    /// 4096), never inserted.
    pub rejected: u64,
}

/// What the learner accepts: finite numbers, an action in the actor's range, a follower id.
pub fn is_valid(t: &messages::TransitionMsg) -> bool {
    let finite = t.z.iter().chain(&t.z_next).all(|v| v.is_finite()) && t.reward.is_finite();
    finite && (-1.0..=1.0).contains(&t.action) && (1..=4096).contains(&t.follower)
}

#[derive(Debug, thiserror::Error)]
pub enum LearnerProcessError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Build(#[from] method::BuildError),
    #[error(transparent)]
    Policy(#[from] nn::NnError),
}

pub fn run(
    sim: &SimConfig,
    learn: &LearnerConfig,
    o: &LearnerProcessOptions,
) -> Result<LearnerReport, LearnerProcessError> {
    let mut m: Box<dyn Method> = method::build(o.method, learn, sim.mdp.gamma, o.seed)?;
    let bus = Bus::new(&o.run_id)?;
    bus.wait_for_services(o.timeout)?;
    let transitions = bus.transition_subscriber()?;
    let transition_ev = bus.listener(Topic::Transition)?;
    let states = bus.state_subscriber()?;
    let layout = m.actor().spec().layout_hash();
    let weights = bus.weights_publisher(m.actor().params().len())?;
    let weights_ev = bus.notifier(Topic::Weights)?;
    let mut report = LearnerReport::default();
    let mut transitions_seen = 0u64;
    let mut credit = 0.0;
    let publish = |m: &dyn Method, version: u64, s: &Schedule| {
        let h = WeightsHeader { protocol: PROTOCOL_VERSION, _pad: 0, version, layout_hash: layout, sigma: s.sigma };
        publish_weights(&weights, &weights_ev, h, m.actor().params())
    };
    publish(m.as_ref(), 0, &Schedule::at(learn, 0, 0))?;
    let last_step = sim.episode.train_steps.max(sim.episode.test_steps);
    let mut shutdown = false;
    let mut last_heard = std::time::Instant::now();
    loop {
        // Drain everything queued, then see whether the simulator has finished.
        let mut got_any = false;
        while let Some(t) = transitions
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive transitions".into(), message: e.to_string() })?
        {
            let t = *t.payload();
            got_any = true;
            last_heard = std::time::Instant::now();
            if check_protocol(&t.tick).is_err() || !is_valid(&t) {
                report.rejected += 1;
                continue;
            }
            let s = Schedule::at(learn, report.episodes, transitions_seen);
            m.insert(&Transition { z: t.z, action: t.action, reward: t.reward, z_next: t.z_next }, &s);
            transitions_seen += 1;
            report.transitions += 1;
            let f = t.follower as usize;
            if report.per_follower.len() <= f {
                report.per_follower.resize(f + 1, 0);
            }
            report.per_follower[f] += 1;
            report.newest_version_in_transitions = report.newest_version_in_transitions.max(t.weights_version);
            // The episode's last transition: its tick is the last control step.
            let episode_steps =
                if t.tick.family == messages::FAMILY_TRAIN { sim.episode.train_steps } else { last_step };
            if t.tick.step + 1 == episode_steps {
                report.episodes += 1;
            }
            credit += learn.replay_ratio;
            while credit >= 1.0 {
                credit -= 1.0;
                if m.update(&s).is_some() {
                    report.updates += 1;
                    if report.updates % o.publish_every == 0 {
                        report.weights_version += 1;
                        publish(
                            m.as_ref(),
                            report.weights_version,
                            &Schedule::at(learn, report.episodes, transitions_seen),
                        )?;
                    }
                }
            }
        }
        while let Some(s) = states
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive states".into(), message: e.to_string() })?
        {
            if s.payload().first().is_some_and(|u| u.tick.flags & flags::SHUTDOWN != 0) {
                shutdown = true;
            }
        }
        if shutdown && !got_any {
            break;
        }
        if !got_any {
            // A follower that subscribed since the last blob gets it (history 1) only once
            // the publisher looks at its connections again.
            refresh(&weights)?;
            wait(&transition_ev, o.timeout)?;
        }
        if last_heard.elapsed() > o.timeout {
            return Err(BusError::Iceoryx {
                context: format!("no transition for {:?}", o.timeout),
                message: "are the followers running with --train?".into(),
            }
            .into());
        }
    }
    policy_file(m.as_ref(), sim, o.seed, report.episodes).save(&o.policy_out)?;
    report.updates = m.metrics().updates;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use messages::TransitionMsg;

    #[test]
    fn malformed_transitions_are_refused() {
        let good = TransitionMsg { follower: 1, action: 0.5, reward: -3.0, ..Default::default() };
        assert!(is_valid(&good));
        assert!(!is_valid(&TransitionMsg { reward: f32::NAN, ..good }));
        let mut z = good;
        z.z_next[2] = f32::INFINITY;
        assert!(!is_valid(&z));
        assert!(!is_valid(&TransitionMsg { action: 1.5, ..good }));
        assert!(!is_valid(&TransitionMsg { follower: 0, ..good }));
        assert!(!is_valid(&TransitionMsg { follower: 5000, ..good }));
    }
}
