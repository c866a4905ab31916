//! What the learner process does with each transition it receives, apart from the bus:
//! validate it, insert it into the method's buffers, run the updates the replay ratio
//! owes (Algorithm 1, line 13), count it per follower, close episodes into the training
//! curve, and keep everything a restarted learner needs in a checkpoint.

use learner::checkpoint::{Checkpoint, CheckpointError};
use learner::config::LearnerConfig;
use learner::curve::Curve;
use learner::learner_core::{Feed, LearnerCore, RunRecord, read_counters, read_run};
use learner::method::{self, Method, MethodKind};
use learner::schedule::Schedule;
use messages::reliable::{Inbox, SenderState, Verdict};
use messages::{DurableAck, FAMILY_TRAIN, TransitionMsg, check_protocol};
use replay::Transition;
use simulator::SimConfig;
use simulator::plausible::TransitionBounds;
use std::path::Path;

/// Why a transition was refused (never inserted, always counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Another protocol version.
    Protocol,
    /// A NaN or infinity in z, z' or the reward, an action outside [-1, 1], or z of
    /// another width than the run's observations.
    Values,
    /// Follower id 0 (the leader) or above the run's followers.
    Follower,
    /// Not from a training episode (test seeds never train).
    Family,
    /// Finite, but beyond what any world of this run makes (|z1| = 1e30, a roll of 40 rad,
    /// a positive reward): [`simulator::plausible::TransitionBounds`].
    Implausible,
}

/// Counters of a learner, kept across restarts (the checkpoint holds them).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnerReport {
    /// Transitions inserted into the buffers.
    pub transitions: u64,
    /// Transitions inserted per follower id (index 0 unused: the leader sends none).
    pub per_follower: Vec<u64>,
    /// Learner updates run so far.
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
    /// Refused: a NaN or infinity, an action outside [-1, 1], or z of another width.
    pub rejected_values: u64,
    /// Refused: follower id 0 or above the run's followers.
    pub rejected_follower: u64,
    /// Refused: not from a training episode.
    pub rejected_family: u64,
    /// Refused: finite values beyond what the run's world makes.
    #[serde(default)]
    pub rejected_implausible: u64,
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
    /// Follower id of the sender, 1..N.
    pub follower: u32,
    /// The follower process's number (`TransitionMsg::sender`).
    pub sender: u64,
    /// Taken (inserted, or refused and counted), each once.
    pub taken: u64,
    /// The highest number seen + 1: how many it had made, as far as the learner knows.
    pub numbered: u64,
}

impl LearnerReport {
    /// Transitions refused so far, every reason.
    pub fn rejected(&self) -> u64 {
        self.rejected_protocol
            + self.rejected_values
            + self.rejected_follower
            + self.rejected_family
            + self.rejected_implausible
    }
}

/// The learner process's section of a checkpoint (metadata `intake`, JSON): what only
/// the transitions from follower processes need beside the core.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
struct IntakeRecord {
    world_episodes: u64,
    weights_version: u64,
    newest_version_in_transitions: u64,
    rejected: Rejected,
    duplicates: u64,
    out_of_order: u64,
    senders: Vec<SenderRecord>,
}

/// Refused transitions by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
struct Rejected {
    protocol: u64,
    values: u64,
    follower: u64,
    family: u64,
    #[serde(default)]
    implausible: u64,
}

/// Where one follower process stands: what it took, and the next number its inbox takes
/// (everything before it is in the checkpoint).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct SenderRecord {
    #[serde(flatten)]
    count: SenderCount,
    expected: u64,
    /// When it last sent a transition the learner accepted (the intake's running count;
    /// 0: never). A follower id's acknowledgement goes to its sender that did so last, so
    /// that refused transitions under a made-up sender number cannot take over a
    /// follower's acknowledgements.
    #[serde(default)]
    last_accepted: u64,
}

impl Rejected {
    fn total(&self) -> u64 {
        self.protocol + self.values + self.follower + self.family + self.implausible
    }
}

const INTAKE_KEY: &str = "intake";

/// The learner process's feed of the learner core: checks, orders and counts what the
/// followers send, tracks world episodes, and acknowledges what is durable.
pub struct Intake {
    core: LearnerCore,
    record: IntakeRecord,
    /// Checkpoints written by this process.
    checkpoints: u64,
    /// Follower-episodes of the checkpoint this process resumed from.
    resumed_at_episodes: Option<u64>,
    interrupted: bool,
    /// Per follower (index id - 1): the newest episode whose last transition is in.
    ended: Vec<Option<u64>>,
    /// Mean reward per step of the latest follower-episode that ended.
    last_episode_g: f64,
    /// Each follower process's numbered transitions, in order, once.
    inbox: Inbox,
    /// What a transition of the run's world can hold.
    bounds: TransitionBounds,
    /// Numbered transitions accepted by this process so far ([`Intake::note_accepted`]).
    accepted_count: u64,
}

impl Intake {
    /// A fresh intake: new networks and empty buffers for `followers` followers (ids 1..=N).
    pub fn new(
        kind: MethodKind,
        learn: &LearnerConfig,
        sim: &SimConfig,
        seed: u64,
        followers: usize,
    ) -> Result<Intake, method::BuildError> {
        let run = RunRecord { feed: Feed::Processes, method: kind, seed, followers };
        Ok(Intake::around(LearnerCore::new(run, learn, sim)?, IntakeRecord::default()))
    }

    fn around(core: LearnerCore, record: IntakeRecord) -> Intake {
        let followers = core.run().followers;
        let bounds = TransitionBounds::new(core.sim(), followers);
        Intake {
            bounds,
            accepted_count: record.senders.iter().map(|s| s.last_accepted).max().unwrap_or(0),
            core,
            record,
            checkpoints: 0,
            resumed_at_episodes: None,
            interrupted: false,
            ended: vec![None; followers],
            last_episode_g: f64::NAN,
            inbox: Inbox::default(),
        }
    }

    /// The learner core this intake feeds.
    pub fn core(&self) -> &LearnerCore {
        &self.core
    }

    /// The method, with its networks and buffers.
    pub fn method(&self) -> &dyn Method {
        self.core.method()
    }

    /// The training curve so far (a point per 100 follower-episodes).
    pub fn curve(&self) -> &Curve {
        self.core.curve()
    }

    /// The schedule after everything inserted so far.
    pub fn schedule(&self) -> Schedule {
        self.core.schedule()
    }

    /// Follower-episodes completed.
    pub fn episodes(&self) -> u64 {
        self.core.counters().episodes
    }

    /// Updates run so far.
    pub fn updates(&self) -> u64 {
        self.core.updates()
    }

    /// Checkpoints written by this process.
    pub fn checkpoints(&self) -> u64 {
        self.checkpoints
    }

    /// The version of the weights last published.
    pub fn weights_version(&self) -> u64 {
        self.record.weights_version
    }

    /// The version for the next weights to publish.
    pub fn next_weights_version(&mut self) -> u64 {
        self.record.weights_version += 1;
        self.record.weights_version
    }

    /// Notes that the run was stopped by a signal (the report says so).
    pub fn set_interrupted(&mut self) {
        self.interrupted = true;
    }

    /// Everything counted so far.
    pub fn report(&self) -> LearnerReport {
        let (c, r) = (self.core.counters(), &self.record);
        LearnerReport {
            transitions: c.transitions,
            per_follower: c.per_follower.clone(),
            updates: self.core.updates(),
            episodes: c.episodes,
            world_episodes: r.world_episodes,
            weights_version: r.weights_version,
            newest_version_in_transitions: r.newest_version_in_transitions,
            rejected_protocol: r.rejected.protocol,
            rejected_values: r.rejected.values,
            rejected_implausible: r.rejected.implausible,
            rejected_follower: r.rejected.follower,
            rejected_family: r.rejected.family,
            checkpoints: self.checkpoints,
            resumed_at_episodes: self.resumed_at_episodes,
            interrupted: self.interrupted,
            duplicates: r.duplicates,
            out_of_order: r.out_of_order,
            senders: r.senders.iter().map(|s| s.count).collect(),
        }
    }

    /// What the learner accepts: this protocol, a training episode, finite numbers, an
    /// action in the actor's range, a follower of this run, values the run's world makes.
    pub fn check(&self, t: &TransitionMsg) -> Result<(), Refusal> {
        check_protocol(&t.tick).map_err(|_| Refusal::Protocol)?;
        let (Some(z), Some(z_next)) = (t.observation(), t.next_observation()) else {
            return Err(Refusal::Values);
        };
        let finite = z.iter().chain(z_next).all(|v| v.is_finite()) && t.reward.is_finite();
        if !finite || !(-1.0..=1.0).contains(&t.action) || z.len() != self.core.inputs() {
            return Err(Refusal::Values);
        }
        if t.follower == 0 || t.follower as usize > self.core.run().followers {
            return Err(Refusal::Follower);
        }
        if t.tick.family != FAMILY_TRAIN {
            return Err(Refusal::Family);
        }
        let b = &self.bounds;
        if b.check_observation(z).is_err() || b.check_observation(z_next).is_err() || b.check_reward(t.reward).is_err()
        {
            return Err(Refusal::Implausible);
        }
        Ok(())
    }

    /// A numbered transition in the order of its sender: taken once, in order (a resend of
    /// one taken before is a duplicate; one after a missing one is out of order, and the
    /// next acknowledgement asks for the missing one). Unnumbered ones are always taken.
    pub fn offer(&mut self, t: &TransitionMsg) -> Verdict {
        let Some(h) = t.seq_header() else { return Verdict::Take };
        let v = self.inbox.offer(&h);
        let r = &mut self.record;
        let entry = match r.senders.iter().position(|s| s.count.sender == h.sender) {
            Some(i) => &mut r.senders[i].count,
            None => {
                let count = SenderCount { follower: t.follower, sender: h.sender, ..Default::default() };
                r.senders.push(SenderRecord { count, expected: 0, last_accepted: 0 });
                &mut r.senders.last_mut().expect("just pushed").count
            }
        };
        // (A sequence number from the network may be u64::MAX: no overflow.)
        entry.numbered = entry.numbered.max(h.seq.saturating_add(1));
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

    /// Transitions some follower process numbered (a later one of it arrived) that are not
    /// taken yet: what a resend must still bring before the run is over.
    pub fn missing(&self) -> u64 {
        let expected: std::collections::HashMap<u64, u64> =
            self.inbox.senders().into_iter().map(|s| (s.sender, s.expected)).collect();
        let missing = |s: &SenderRecord| s.count.numbered.saturating_sub(*expected.get(&s.count.sender).unwrap_or(&0));
        self.record.senders.iter().map(missing).sum()
    }

    /// A checked transition was accepted (it passed [`Intake::check`]): its sender is now
    /// the one its follower id's acknowledgement goes to.
    pub fn note_accepted(&mut self, t: &TransitionMsg) {
        let Some(h) = t.seq_header() else { return };
        self.accepted_count += 1;
        if let Some(s) = self.record.senders.iter_mut().find(|s| s.count.sender == h.sender) {
            s.last_accepted = self.accepted_count;
        }
    }

    /// Every follower's acknowledgement now: for each follower id, the process whose
    /// transition was accepted last (before any was: its newest process's).
    pub fn acks(&mut self) -> Vec<DurableAck> {
        let followers = self.core.run().followers;
        let mut newest: Vec<Option<(u64, u64)>> = vec![None; followers];
        for s in &self.record.senders {
            let f = s.count.follower as usize;
            if (1..=followers).contains(&f) && newest[f - 1].is_none_or(|(last, _)| s.last_accepted >= last) {
                newest[f - 1] = Some((s.last_accepted, s.count.sender));
            }
        }
        let newest: Vec<Option<u64>> = newest.into_iter().map(|n| n.map(|(_, sender)| sender)).collect();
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
        let r = &mut self.record.rejected;
        match why {
            Refusal::Protocol => r.protocol += 1,
            Refusal::Values => r.values += 1,
            Refusal::Follower => r.follower += 1,
            Refusal::Family => r.family += 1,
            Refusal::Implausible => r.implausible += 1,
        }
    }

    /// Inserts a checked transition with schedule `s` into the core. Returns true if it
    /// completed a world episode (every follower's last transition of it is in), the
    /// moment a checkpoint is consistent.
    pub fn ingest(&mut self, t: &TransitionMsg, s: &Schedule) -> bool {
        let (z, z_next) = t.observation().zip(t.next_observation()).expect("check() refuses a width out of range");
        let transition = Transition { z, action: t.action, reward: t.reward, z_next };
        let done = self
            .core
            .ingest(t.follower, t.tick.episode, t.tick.step, transition, s)
            .expect("check() refuses transitions of another width than the run's");
        let r = &mut self.record;
        r.newest_version_in_transitions = r.newest_version_in_transitions.max(t.weights_version);
        let Some(g) = done.episode_end else { return false };
        self.last_episode_g = g;
        let ended = &mut self.ended[t.follower as usize - 1];
        *ended = Some(ended.map_or(t.tick.episode, |e| e.max(t.tick.episode)));
        // World episodes before the oldest follower's newest end are complete. (A receiver
        // drains one follower's queue before the next, so one follower's ends can run
        // several episodes ahead of another's.) A follower that was down for some episodes
        // rejoins at a newer one, so a gap does not hold the count back.
        let Some(oldest) = self.ended.iter().copied().min().flatten() else { return false };
        if oldest < r.world_episodes {
            return false;
        }
        r.world_episodes = oldest + 1;
        true
    }

    /// Where training stands after `t` (the transition that ended a follower-episode).
    pub fn metrics_msg(&self, t: &TransitionMsg) -> messages::LearnerMetricsMsg {
        let (c, r) = (self.core.counters(), &self.record);
        let m = self.method().metrics();
        messages::LearnerMetricsMsg {
            protocol: messages::PROTOCOL_VERSION,
            _pad: 0,
            episode: t.tick.episode,
            step: t.tick.step,
            follower: t.follower,
            updates: m.updates,
            transitions: c.transitions,
            episodes: c.episodes,
            weights_version: r.weights_version,
            policy_lag: r.weights_version.saturating_sub(t.weights_version),
            rejected: r.rejected.total(),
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
        self.core.finish();
    }

    /// Everything needed to resume, written atomically.
    pub fn save_checkpoint(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let mut ck = Checkpoint::new();
        self.core.save_into(&mut ck);
        let states = self.inbox.senders();
        for s in &mut self.record.senders {
            s.expected = states.iter().find(|st| st.sender == s.count.sender).map_or(0, |st| st.expected);
        }
        ck.put_json(INTAKE_KEY, &self.record);
        ck.save(path)?;
        // Only now is it durable: the followers may forget it.
        self.inbox.all_processed();
        self.checkpoints += 1;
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
        let run = read_run(&ck)?;
        if run.feed != Feed::Processes {
            return Err(CheckpointError::invalid("learner.run", run.feed.describe()));
        }
        let want = RunRecord { feed: Feed::Processes, method: kind, seed, followers };
        for (name, have, want) in [
            ("method", run.method.to_string(), want.method.to_string()),
            ("seed", run.seed.to_string(), want.seed.to_string()),
            ("followers", run.followers.to_string(), want.followers.to_string()),
        ] {
            if have != want {
                return Err(CheckpointError::invalid(name, format!("the checkpoint has {have}, this run {want}")));
            }
        }
        let record = read_record(&ck)?;
        // The run's settings, as the simulator and the followers fly them.
        let mut i = Intake::around(LearnerCore::restore(&ck, learn, sim)?, record);
        let states: Vec<SenderState> = i
            .record
            .senders
            .iter()
            .map(|s| SenderState {
                sender: s.count.sender,
                expected: s.expected,
                processed: s.expected,
                taken: s.count.taken,
            })
            .collect();
        i.inbox = Inbox::restore(&states);
        i.resumed_at_episodes = Some(i.episodes());
        Ok(i)
    }
}

/// The learner process's section of a checkpoint, of either format.
fn read_record(ck: &Checkpoint) -> Result<IntakeRecord, CheckpointError> {
    if ck.has_meta(INTAKE_KEY) { ck.json(INTAKE_KEY) } else { legacy_record(ck) }
}

/// The learner process's section of a format-1 checkpoint: arrays read by position.
fn legacy_record(ck: &Checkpoint) -> Result<IntakeRecord, CheckpointError> {
    let [_, _, _, world_episodes, weights_version, newest_version_in_transitions] = *ck.u64("learner.counters")? else {
        return Err(CheckpointError::invalid("learner.counters", "expected 6 values"));
    };
    let [protocol, values, follower, family] = *ck.u64("learner.rejected")? else {
        return Err(CheckpointError::invalid("learner.rejected", "expected 4 values"));
    };
    let mut r = IntakeRecord {
        world_episodes,
        weights_version,
        newest_version_in_transitions,
        rejected: Rejected { protocol, values, follower, family, implausible: 0 },
        ..Default::default()
    };
    // (Checkpoints older than the numbered transitions have neither: nothing to restore.)
    if ck.has_array("learner.senders") {
        let v = ck.u64("learner.senders")?;
        if v.len() % 5 != 0 {
            return Err(CheckpointError::invalid("learner.senders", format!("{} values, not groups of 5", v.len())));
        }
        for g in v.chunks_exact(5) {
            let count = SenderCount { sender: g[0], follower: g[1] as u32, taken: g[2], numbered: g[3] };
            r.senders.push(SenderRecord { count, expected: g[4], last_accepted: 0 });
        }
        if let [d, o] = *ck.u64("learner.order")? {
            (r.duplicates, r.out_of_order) = (d, o);
        }
    }
    Ok(r)
}

/// Where a learner-process checkpoint stands, for a launcher that resumes a run.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointInfo {
    /// Which loop wrote it.
    pub feed: Feed,
    /// The method the checkpoint trains.
    pub method: MethodKind,
    /// Its run seed.
    pub seed: u64,
    /// Followers per world episode (ids 1..=followers).
    pub followers: usize,
    /// Follower-episodes done.
    pub episodes: u64,
    /// World episodes complete: the next one to fly (the learner process's checkpoints).
    pub world_episodes: u64,
    /// Transitions inserted so far.
    pub transitions: u64,
}

impl CheckpointInfo {
    /// Reads where a checkpoint of either feed stands, without loading its networks.
    pub fn read(path: &Path) -> Result<CheckpointInfo, CheckpointError> {
        let ck = Checkpoint::load(path)?;
        let run = read_run(&ck)?;
        let counters = read_counters(&ck)?;
        let world_episodes = match run.feed {
            Feed::Processes => read_record(&ck)?.world_episodes,
            Feed::InProcess => counters.episodes / run.followers as u64,
        };
        Ok(CheckpointInfo {
            feed: run.feed,
            method: run.method,
            seed: run.seed,
            followers: run.followers,
            episodes: counters.episodes,
            world_episodes,
            transitions: counters.transitions,
        })
    }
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
        let mut t = TransitionMsg {
            tick: Tick { protocol: PROTOCOL_VERSION, family: FAMILY_TRAIN, seed: 1, episode, step, flags: 0 },
            follower,
            action: 0.25,
            reward: -2.0,
            ..Default::default()
        };
        t.set_observations(&[50.0, 0.1, 0.2, 0.0, 0.0, 0.0], &[51.0, 0.1, 0.2, 0.0, 0.0, 0.0]);
        t
    }

    /// A refused transition under a made-up sender number and follower 1's id does not take
    /// over follower 1's acknowledgement (it used to: the newest sender of an id got it).
    #[test]
    fn a_refused_sender_does_not_take_over_a_followers_acknowledgements() {
        let mut i = intake(1);
        let s = i.schedule();
        let mut real = msg(1, 0, 0);
        (real.sender, real.seq, real.floor) = (77, 0, 0);
        assert_eq!(i.offer(&real), Verdict::Take);
        assert_eq!(i.check(&real), Ok(()));
        i.note_accepted(&real);
        i.ingest(&real, &s);
        let mut rogue = msg(1, 0, 1);
        (rogue.sender, rogue.seq, rogue.floor, rogue.z[0]) = (666, 0, 0, 1e30);
        assert_eq!(i.offer(&rogue), Verdict::Take);
        assert_eq!(i.check(&rogue), Err(Refusal::Implausible));
        let acks = i.acks();
        assert_eq!(acks.len(), 1);
        assert_eq!(acks[0].sender, 77, "the follower's own process keeps its acknowledgement");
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
        // An observation of another width than the run's, or a width out of range.
        let mut wide = good;
        wide.set_observations(&[0.5; 26], &[0.5; 26]);
        assert_eq!(i.check(&wide), Err(Refusal::Values));
        let mut broken = good;
        broken.inputs = 1000;
        assert_eq!(i.check(&broken), Err(Refusal::Values));
        // Finite but beyond any world of the run: refused as implausible.
        let mut far = good;
        far.z[0] = 1e30;
        assert_eq!(i.check(&far), Err(Refusal::Implausible));
        let mut spun = good;
        spun.z_next[3] = 40.0;
        assert_eq!(i.check(&spun), Err(Refusal::Implausible));
        assert_eq!(i.check(&TransitionMsg { reward: 0.5, ..good }), Err(Refusal::Implausible));
        assert_eq!(i.check(&TransitionMsg { reward: -1e9, ..good }), Err(Refusal::Implausible));
    }

    #[test]
    fn a_world_episode_completes_with_every_followers_last_transition() {
        let mut i = intake(2);
        let s = i.schedule();
        let last = SimConfig::default().episode.train_steps - 1;
        assert!(!i.ingest(&msg(1, 0, last), &s));
        assert_eq!((i.report().episodes, i.report().world_episodes), (1, 0));
        assert!(i.ingest(&msg(2, 0, last), &s));
        assert_eq!((i.report().episodes, i.report().world_episodes), (2, 1));
        // Follower 1 runs ahead; follower 2 was down for episode 1 and rejoins at 2.
        assert!(!i.ingest(&msg(1, 1, last), &s));
        assert!(!i.ingest(&msg(1, 2, last), &s));
        assert_eq!(i.report().world_episodes, 1);
        assert!(i.ingest(&msg(2, 2, last), &s));
        assert_eq!(i.report().world_episodes, 3);
        assert_eq!(i.report().per_follower, [0, 3, 2]);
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
        assert_eq!(b.report().resumed_at_episodes, Some(1));
        assert_eq!((b.report().transitions, b.report().episodes, b.report().updates), (30, 1, a.report().updates));
        assert_eq!(b.method().actor().params(), a.method().actor().params());
        assert_eq!(b.curve(), a.curve());
        let e = Intake::resume(&path, MethodKind::Ddpg, &learn, &sim, 1, 1).err().unwrap().to_string();
        assert!(e.contains("cacer-dp") && e.contains("ddpg"), "{e}");
        let e = Intake::resume(&path, MethodKind::CacerDp, &learn, &sim, 1, 4).err().unwrap().to_string();
        assert!(e.contains("followers"), "{e}");
    }
}
