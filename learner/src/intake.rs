//! What the learner process does with each transition it receives, apart from the bus:
//! validate it, insert it into the method's buffers, run the updates the replay ratio
//! owes (Algorithm 1, line 13), count it per follower, close episodes into the training
//! curve, and keep everything a restarted learner needs in a checkpoint.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::curve::Curve;
use crate::method::{self, Method, MethodKind};
use crate::schedule::Schedule;
use messages::reliable::{Inbox, SenderState, Verdict};
use messages::{DurableAck, FAMILY_TRAIN, TransitionMsg, check_protocol};
use replay::Transition;
use simulator::SimConfig;
use std::path::Path;

/// Why a transition was refused (never inserted, always counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Another protocol version.
    Protocol,
    /// A NaN or infinity in z, z' or the reward, or an action outside [-1, 1].
    Values,
    /// Follower id 0 (the leader) or above the run's followers.
    Follower,
    /// Not from a training episode (test seeds never train).
    Family,
}

/// Counters of a learner, kept across restarts (the checkpoint holds them).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnerReport {
    /// Transitions inserted into the buffers.
    pub transitions: u64,
    /// Transitions inserted per follower id (index 0 unused: the leader sends none).
    pub per_follower: Vec<u64>,
    pub updates: u64,
    /// Follower-episodes completed (a follower's last transition of an episode).
    pub episodes: u64,
    /// World episodes (one leader and every follower) whose last transitions all came in:
    /// a resumed run flies on from here.
    pub world_episodes: u64,
    /// The last weights version published.
    pub weights_version: u64,
    /// The newest weights version any transition was chosen with.
    pub newest_version_in_transitions: u64,
    /// Refused transitions by reason.
    pub rejected_protocol: u64,
    pub rejected_values: u64,
    pub rejected_follower: u64,
    pub rejected_family: u64,
    /// Checkpoints written by this learner process.
    pub checkpoints: u64,
    /// Follower-episodes of the checkpoint this learner resumed from (None: a fresh start).
    pub resumed_at_episodes: Option<u64>,
    /// Stopped by Ctrl-C or SIGTERM before the simulator's final state (policy, curve and
    /// checkpoint were still written).
    pub interrupted: bool,
    /// Numbered transitions that came again after they were taken (a follower's resend).
    pub duplicates: u64,
    /// Numbered transitions that came after a missing one (ignored; sent again after it).
    pub out_of_order: u64,
    /// What was taken from each follower process (sender), over the whole run.
    pub senders: Vec<SenderCount>,
}

/// Transitions taken from one follower process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SenderCount {
    pub follower: u32,
    pub sender: u64,
    /// Taken (inserted, or refused and counted), each once.
    pub taken: u64,
    /// The highest number seen + 1: how many it had made, as far as the learner knows.
    pub numbered: u64,
}

impl LearnerReport {
    pub fn rejected(&self) -> u64 {
        self.rejected_protocol + self.rejected_values + self.rejected_follower + self.rejected_family
    }
}

pub struct Intake {
    method: Box<dyn Method>,
    kind: MethodKind,
    learn: LearnerConfig,
    sim: SimConfig,
    seed: u64,
    followers: usize,
    pub report: LearnerReport,
    credit: f64,
    curve: Curve,
    /// Per follower (index id - 1): the episode in progress and its reward sum.
    sums: Vec<(u64, f64)>,
    /// Per follower (index id - 1): the newest episode whose last transition is in.
    ended: Vec<Option<u64>>,
    /// Mean reward per step of the latest follower-episode that ended.
    pub last_episode_g: f64,
    /// Each follower process's numbered transitions, in order, once.
    inbox: Inbox,
}

impl Intake {
    pub fn new(
        kind: MethodKind,
        learn: &LearnerConfig,
        sim: &SimConfig,
        seed: u64,
        followers: usize,
    ) -> Result<Intake, method::BuildError> {
        Ok(Intake {
            method: method::build(kind, learn, sim.mdp.gamma, seed)?,
            kind,
            learn: learn.clone(),
            sim: sim.clone(),
            seed,
            followers,
            report: LearnerReport { per_follower: vec![0; followers + 1], ..Default::default() },
            credit: 0.0,
            curve: Curve::default(),
            sums: vec![(u64::MAX, 0.0); followers],
            ended: vec![None; followers],
            last_episode_g: f64::NAN,
            inbox: Inbox::default(),
        })
    }

    pub fn method(&self) -> &dyn Method {
        self.method.as_ref()
    }

    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// The schedule after everything inserted so far.
    pub fn schedule(&self) -> Schedule {
        Schedule::at(&self.learn, self.report.episodes, self.report.transitions)
    }

    /// What the learner accepts: this protocol, a training episode, finite numbers, an
    /// action in the actor's range, a follower of this run.
    pub fn check(&self, t: &TransitionMsg) -> Result<(), Refusal> {
        check_protocol(&t.tick).map_err(|_| Refusal::Protocol)?;
        let finite = t.z.iter().chain(&t.z_next).all(|v| v.is_finite()) && t.reward.is_finite();
        if !finite || !(-1.0..=1.0).contains(&t.action) {
            return Err(Refusal::Values);
        }
        if t.follower == 0 || t.follower as usize > self.followers {
            return Err(Refusal::Follower);
        }
        if t.tick.family != FAMILY_TRAIN {
            return Err(Refusal::Family);
        }
        Ok(())
    }

    /// A numbered transition in the order of its sender: taken once, in order (a resend of
    /// one taken before is a duplicate; one after a missing one is out of order, and the
    /// next acknowledgement asks for the missing one). Unnumbered ones are always taken.
    pub fn offer(&mut self, t: &TransitionMsg) -> Verdict {
        let Some(h) = t.seq_header() else { return Verdict::Take };
        let v = self.inbox.offer(&h);
        let r = &mut self.report;
        let entry = match r.senders.iter().position(|s| s.sender == h.sender) {
            Some(i) => &mut r.senders[i],
            None => {
                r.senders.push(SenderCount { follower: t.follower, sender: h.sender, ..Default::default() });
                r.senders.last_mut().expect("just pushed")
            }
        };
        entry.numbered = entry.numbered.max(h.seq + 1);
        match v {
            Verdict::Take => {
                entry.taken += 1;
                self.inbox.count_taken(h.sender);
            }
            Verdict::Duplicate => r.duplicates += 1,
            Verdict::Gap => r.out_of_order += 1,
        }
        v
    }

    /// Every follower's acknowledgement now: for each follower id, its newest process's.
    pub fn acks(&mut self) -> Vec<DurableAck> {
        let mut newest: Vec<Option<u64>> = vec![None; self.followers];
        for s in &self.report.senders {
            if (1..=self.followers).contains(&(s.follower as usize)) {
                newest[s.follower as usize - 1] = Some(s.sender);
            }
        }
        let mut out = Vec::new();
        for (k, sender) in newest.into_iter().enumerate() {
            if let Some(a) = sender.and_then(|s| self.inbox.ack_of(s)) {
                out.push(DurableAck::of(k as u32 + 1, &a));
            }
        }
        out
    }

    /// Counts a refusal.
    pub fn refuse(&mut self, why: Refusal) {
        let r = &mut self.report;
        match why {
            Refusal::Protocol => r.rejected_protocol += 1,
            Refusal::Values => r.rejected_values += 1,
            Refusal::Follower => r.rejected_follower += 1,
            Refusal::Family => r.rejected_family += 1,
        }
    }

    /// Inserts a checked transition with schedule `s` and runs the updates the replay
    /// ratio owes. Returns true if it completed a world episode (every follower's last
    /// transition of it is in), the moment a checkpoint is consistent.
    pub fn ingest(&mut self, t: &TransitionMsg, s: &Schedule) -> bool {
        self.method.insert(&Transition { z: t.z, action: t.action, reward: t.reward, z_next: t.z_next }, s);
        let r = &mut self.report;
        r.transitions += 1;
        r.per_follower[t.follower as usize] += 1;
        r.newest_version_in_transitions = r.newest_version_in_transitions.max(t.weights_version);
        self.credit += self.learn.replay_ratio;
        while self.credit >= 1.0 {
            self.credit -= 1.0;
            if self.method.update(s).is_some() {
                self.report.updates += 1;
            }
        }
        let sum = &mut self.sums[t.follower as usize - 1];
        if sum.0 != t.tick.episode {
            *sum = (t.tick.episode, 0.0);
        }
        sum.1 += t.reward as f64;
        let steps = self.sim.episode.train_steps;
        if t.tick.step + 1 != steps {
            return false;
        }
        // The follower's last transition of the episode.
        self.last_episode_g = sum.1 / steps as f64;
        self.curve.push(self.last_episode_g, self.report.updates);
        self.report.episodes += 1;
        let ended = &mut self.ended[t.follower as usize - 1];
        *ended = Some(ended.map_or(t.tick.episode, |e| e.max(t.tick.episode)));
        // World episodes before the oldest follower's newest end are complete. (A receiver
        // drains one follower's queue before the next, so one follower's ends can run
        // several episodes ahead of another's.) A follower that was down for some episodes
        // rejoins at a newer one, so a gap does not hold the count back.
        let Some(oldest) = self.ended.iter().copied().min().flatten() else { return false };
        if oldest < self.report.world_episodes {
            return false;
        }
        self.report.world_episodes = oldest + 1;
        true
    }

    /// Where training stands after `t` (the transition that ended a follower-episode).
    pub fn metrics_msg(&self, t: &TransitionMsg) -> messages::LearnerMetricsMsg {
        let r = &self.report;
        let m = self.method.metrics();
        messages::LearnerMetricsMsg {
            protocol: messages::PROTOCOL_VERSION,
            _pad: 0,
            episode: t.tick.episode,
            step: t.tick.step,
            follower: t.follower,
            updates: r.updates,
            transitions: r.transitions,
            episodes: r.episodes,
            weights_version: r.weights_version,
            policy_lag: r.weights_version.saturating_sub(t.weights_version),
            rejected: r.rejected(),
            actor_buffer: m.actor_buffer as u64,
            critic_buffer: m.critic_buffer as u64,
            td_variance: m.td_variance,
            actor_loss: m.last.actor_loss,
            critic_loss: m.last.critic_loss,
            td_abs_mean: m.last.td_abs_mean,
            episode_g: self.last_episode_g as f32,
        }
    }

    /// Closes the curve's last partial block (the end of the run).
    pub fn finish(&mut self) {
        self.curve.close(self.report.updates);
    }

    /// Everything needed to resume, written atomically.
    pub fn save_checkpoint(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let mut ck = Checkpoint::new();
        ck.put_meta("mode", "processes");
        ck.put_meta("method", self.kind.name());
        ck.put_meta("seed", self.seed);
        ck.put_meta("followers", self.followers);
        ck.put_meta("sim_config", self.sim.to_toml());
        ck.put_meta("learner_config", toml::to_string(&self.learn).expect("a LearnerConfig always serialises"));
        let r = &self.report;
        ck.put_u64(
            "learner.counters",
            &[
                r.transitions,
                r.updates,
                r.episodes,
                r.world_episodes,
                r.weights_version,
                r.newest_version_in_transitions,
            ],
        );
        ck.put_u64(
            "learner.rejected",
            &[r.rejected_protocol, r.rejected_values, r.rejected_follower, r.rejected_family],
        );
        ck.put_u64("learner.per_follower", &r.per_follower);
        ck.put_f64("learner.update_credit", &[self.credit]);
        // Where each follower process stands: [sender, follower, taken, numbered] each, and
        // the next number the inbox takes (everything before it is in this checkpoint).
        let states = self.inbox.senders();
        let mut senders = Vec::new();
        for c in &self.report.senders {
            let expected = states.iter().find(|s| s.sender == c.sender).map_or(0, |s| s.expected);
            senders.extend([c.sender, c.follower as u64, c.taken, c.numbered, expected]);
        }
        ck.put_u64("learner.senders", &senders);
        ck.put_u64("learner.order", &[r.duplicates, r.out_of_order]);
        self.curve.save(&mut ck);
        self.method.save(&mut ck);
        ck.save(path)?;
        // Only now is it durable: the followers may forget it.
        self.inbox.all_processed();
        self.report.checkpoints += 1;
        Ok(())
    }

    /// A learner that goes on from a checkpoint of the learner process. The run's settings
    /// must match the checkpoint's: resuming another method or formation is refused.
    pub fn resume(
        path: &Path,
        kind: MethodKind,
        learn: &LearnerConfig,
        sim: &SimConfig,
        seed: u64,
        followers: usize,
    ) -> Result<Intake, CheckpointError> {
        let ck = Checkpoint::load(path)?;
        let bad = |name: &str, message: String| CheckpointError::Invalid { name: name.into(), message };
        if !ck.has_meta("mode") || ck.meta("mode")? != "processes" {
            return Err(bad(
                "mode",
                "a checkpoint of the in-process trainer: resume it with `flock train --in-process --resume`".into(),
            ));
        }
        let expect = |name: &str, want: String| -> Result<(), CheckpointError> {
            let have = ck.meta(name)?;
            if have != want {
                return Err(bad(name, format!("the checkpoint has {have}, this run {want}")));
            }
            Ok(())
        };
        expect("method", kind.name().into())?;
        expect("seed", seed.to_string())?;
        expect("followers", followers.to_string())?;
        let mut i = Intake::new(kind, learn, sim, seed, followers).map_err(|e| bad("method", e.to_string()))?;
        i.method.load(&ck)?;
        let r = &mut i.report;
        match ck.u64("learner.counters")? {
            [t, u, e, w, v, n] => {
                (r.transitions, r.updates, r.episodes, r.world_episodes, r.weights_version) = (*t, *u, *e, *w, *v);
                r.newest_version_in_transitions = *n;
            }
            _ => return Err(bad("learner.counters", "expected 6 values".into())),
        }
        match ck.u64("learner.rejected")? {
            [p, v, f, y] => {
                (r.rejected_protocol, r.rejected_values, r.rejected_follower, r.rejected_family) = (*p, *v, *f, *y)
            }
            _ => return Err(bad("learner.rejected", "expected 4 values".into())),
        }
        let per = ck.u64("learner.per_follower")?;
        if per.len() != followers + 1 {
            return Err(bad("learner.per_follower", format!("{} values for {followers} followers", per.len())));
        }
        r.per_follower = per.to_vec();
        r.resumed_at_episodes = Some(r.episodes);
        // (Checkpoints older than the numbered transitions have neither: nothing to restore.)
        if ck.has_array("learner.senders") {
            let v = ck.u64("learner.senders")?;
            if v.len() % 5 != 0 {
                return Err(bad("learner.senders", format!("{} values, not groups of 5", v.len())));
            }
            let mut states = Vec::new();
            for g in v.chunks_exact(5) {
                let (sender, follower, taken, numbered, expected) = (g[0], g[1] as u32, g[2], g[3], g[4]);
                r.senders.push(SenderCount { follower, sender, taken, numbered });
                states.push(SenderState { sender, expected, processed: expected, taken });
            }
            i.inbox = Inbox::restore(&states);
            if let [d, o] = ck.u64("learner.order")? {
                (i.report.duplicates, i.report.out_of_order) = (*d, *o);
            }
        }
        i.credit = ck.f64("learner.update_credit")?.first().copied().unwrap_or(0.0);
        i.curve = Curve::load(&ck, i.report.episodes)?;
        Ok(i)
    }
}

/// Where a learner-process checkpoint stands, for a launcher that resumes a run.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointInfo {
    pub method: MethodKind,
    pub seed: u64,
    pub followers: usize,
    /// Follower-episodes done.
    pub episodes: u64,
    /// World episodes complete: the next one to fly.
    pub world_episodes: u64,
    /// Transitions inserted so far.
    pub transitions: u64,
}

impl CheckpointInfo {
    pub fn read(path: &Path) -> Result<CheckpointInfo, CheckpointError> {
        let ck = Checkpoint::load(path)?;
        let bad = |name: &str, message: String| CheckpointError::Invalid { name: name.into(), message };
        if !ck.has_meta("mode") || ck.meta("mode")? != "processes" {
            return Err(bad("mode", "not a checkpoint of the learner process (see --in-process)".into()));
        }
        let counters = ck.u64("learner.counters")?;
        if counters.len() != 6 {
            return Err(bad("learner.counters", "expected 6 values".into()));
        }
        Ok(CheckpointInfo {
            method: ck.meta("method")?.parse().map_err(|e: method::UnknownMethod| bad("method", e.to_string()))?,
            seed: ck.meta_parse("seed")?,
            followers: ck.meta_parse("followers")?,
            episodes: counters[2],
            world_episodes: counters[3],
            transitions: counters[0],
        })
    }
}

/// True for a checkpoint of the in-process trainer, false for one of the learner process.
pub fn is_trainer_checkpoint(path: &Path) -> Result<bool, CheckpointError> {
    Ok(!Checkpoint::load(path)?.has_meta("mode"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use messages::{PROTOCOL_VERSION, Tick};

    fn intake(followers: usize) -> Intake {
        let learn = LearnerConfig { capacity: 500, ..Default::default() };
        Intake::new(MethodKind::CacerDp, &learn, &SimConfig::default(), 1, followers).unwrap()
    }

    fn msg(follower: u32, episode: u64, step: u32) -> TransitionMsg {
        TransitionMsg {
            tick: Tick { protocol: PROTOCOL_VERSION, family: FAMILY_TRAIN, seed: 1, episode, step, flags: 0 },
            follower,
            action: 0.25,
            reward: -2.0,
            z: [50.0, 0.1, 0.2, 0.0, 0.0, 0.0],
            z_next: [51.0, 0.1, 0.2, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn refuses_malformed_transitions_with_a_reason() {
        let i = intake(2);
        let good = msg(1, 0, 0);
        assert_eq!(i.check(&good), Ok(()));
        assert_eq!(i.check(&TransitionMsg { reward: f32::NAN, ..good }), Err(Refusal::Values));
        let mut z = good;
        z.z_next[2] = f32::INFINITY;
        assert_eq!(i.check(&z), Err(Refusal::Values));
        assert_eq!(i.check(&TransitionMsg { action: 1.5, ..good }), Err(Refusal::Values));
        assert_eq!(i.check(&TransitionMsg { follower: 0, ..good }), Err(Refusal::Follower));
        assert_eq!(i.check(&TransitionMsg { follower: 3, ..good }), Err(Refusal::Follower));
        let mut other = good;
        other.tick.protocol += 1;
        assert_eq!(i.check(&other), Err(Refusal::Protocol));
        let mut test = good;
        test.tick.family = messages::FAMILY_TEST;
        assert_eq!(i.check(&test), Err(Refusal::Family));
    }

    #[test]
    fn a_world_episode_completes_with_every_followers_last_transition() {
        let mut i = intake(2);
        let s = i.schedule();
        let last = SimConfig::default().episode.train_steps - 1;
        assert!(!i.ingest(&msg(1, 0, last), &s));
        assert_eq!((i.report.episodes, i.report.world_episodes), (1, 0));
        assert!(i.ingest(&msg(2, 0, last), &s));
        assert_eq!((i.report.episodes, i.report.world_episodes), (2, 1));
        // Follower 1 runs ahead; follower 2 was down for episode 1 and rejoins at 2.
        assert!(!i.ingest(&msg(1, 1, last), &s));
        assert!(!i.ingest(&msg(1, 2, last), &s));
        assert_eq!(i.report.world_episodes, 1);
        assert!(i.ingest(&msg(2, 2, last), &s));
        assert_eq!(i.report.world_episodes, 3);
        assert_eq!(i.report.per_follower, [0, 3, 2]);
    }

    #[test]
    fn a_checkpoint_resumes_the_counters_the_curve_and_the_method() {
        let mut a = intake(1);
        for step in 0..30 {
            let s = a.schedule();
            a.ingest(&msg(1, 0, step), &s);
        }
        let dir = std::env::temp_dir().join(format!("flock-intake-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ck.safetensors");
        a.save_checkpoint(&path).unwrap();
        let learn = LearnerConfig { capacity: 500, ..Default::default() };
        let sim = SimConfig::default();
        let b = Intake::resume(&path, MethodKind::CacerDp, &learn, &sim, 1, 1).unwrap();
        assert_eq!(b.report.resumed_at_episodes, Some(1));
        assert_eq!((b.report.transitions, b.report.episodes, b.report.updates), (30, 1, a.report.updates));
        assert_eq!(b.method().actor().params(), a.method().actor().params());
        assert_eq!(b.curve(), a.curve());
        let e = Intake::resume(&path, MethodKind::Ddpg, &learn, &sim, 1, 1).err().unwrap().to_string();
        assert!(e.contains("cacer-dp") && e.contains("ddpg"), "{e}");
        let e = Intake::resume(&path, MethodKind::CacerDp, &learn, &sim, 1, 4).err().unwrap().to_string();
        assert!(e.contains("followers"), "{e}");
    }
}
