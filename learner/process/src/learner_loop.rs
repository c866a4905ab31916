//! The learner process: receives every follower's transitions, feeds the method's buffers,
//! trains at the configured replay ratio, publishes the actor's weights (one loaned `[f32]`
//! blob with a version and the layout hash) and writes checkpoints.
//!
//! Nothing is lost silently: the transition service never overwrites (a follower waits
//! while the learner's buffer is full), malformed transitions are refused and counted by
//! reason, and the report counts every transition inserted, per follower, so that a
//! launcher can compare with what the followers sent.
//!
//! Two orders: free running (insert as transitions come, publish every K updates) and
//! deterministic (hold each control step until every follower's transition is in, insert
//! them in follower order, publish after every step): the latter trains the in-process
//! trainer's policy bit for bit.

use crate::intake::Intake;
pub use crate::intake::LearnerReport;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use learner::checkpoint::CheckpointError;
use learner::config::LearnerConfig;
use learner::method::{self, MethodKind};
use learner::schedule::Schedule;
use messages::bus::{Bus, BusError, Ipc, Topic, publish_acks, publish_weights, refresh, wait};
use messages::reliable::Verdict;
use messages::{DurableAck, LearnerMetricsMsg, TransitionMsg, UavState as UavStateMsg, WeightsHeader, flags};
use simulator::SimConfig;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How the learner process runs (built from its command line, see `cli::Args`).
#[derive(Debug, Clone)]
pub struct LearnerProcessOptions {
    /// Run id: names the services it opens.
    pub run_id: String,
    /// The method to train (not Imitation).
    pub method: MethodKind,
    /// Seed of the network initialisation and the replay sampling.
    pub seed: u64,
    /// Followers of the run (ids 1..=followers).
    pub followers: usize,
    /// Free running: publish new weights every this many updates.
    pub publish_every: u64,
    /// Insert in follower order per control step and publish after every step.
    pub deterministic: bool,
    /// How long to wait for the simulator, and then for the next transition.
    pub timeout: Duration,
    /// Where the trained policy goes at the end.
    pub policy_out: PathBuf,
    /// Where the training curve (CSV) goes at the end.
    pub curve_out: Option<PathBuf>,
    /// The checkpoint: written every `checkpoint_every` follower-episodes (at the end of a
    /// world episode) and at the end.
    pub checkpoint: Option<PathBuf>,
    /// Follower-episodes between two checkpoints.
    pub checkpoint_every: u64,
    /// Start from `checkpoint` instead of fresh networks.
    pub resume: bool,
    /// Set (by Ctrl-C or SIGTERM) to stop early: the learner inserts what is already
    /// queued (for at most [`DRAIN_LIMIT`]), then writes policy, curve and checkpoint as at
    /// the end of a run.
    pub stop: Arc<AtomicBool>,
}

/// How often the learner tells the followers where it stands with their transitions.
const ACK_EVERY: Duration = Duration::from_millis(100);

/// After the simulator's final state, the learner ends once no transition came for this
/// long (followers send what they still hold first, some of it again).
const END_QUIET: Duration = Duration::from_millis(150);

/// After the final state, how long the learner waits at most for transitions a follower
/// numbered and it has not taken (a gap a resend fills: a follower started again from its
/// outbox file resends its backlog); the followers' own flush gives up after as long.
const END_MISSING_LIMIT: Duration = Duration::from_secs(10);

/// How long a stopping learner keeps inserting transitions already queued for it.
pub const DRAIN_LIMIT: Duration = Duration::from_secs(3);

/// Why the learner process stopped without finishing its run.
#[derive(Debug, thiserror::Error)]
pub enum LearnerProcessError {
    /// The bus failed (or no simulator appeared).
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The method cannot be built.
    #[error(transparent)]
    Build(#[from] method::BuildError),
    /// The policy file cannot be written.
    #[error(transparent)]
    Policy(#[from] nn::NnError),
    /// A checkpoint cannot be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The run went wrong: no transition within the timeout, a step some follower never
    /// completed (deterministic), bad options, a file it cannot write.
    #[error("{0}")]
    Run(String),
    /// Ctrl-C or SIGTERM came before the run's simulator appeared: nothing was learned.
    #[error("stopped before the run's simulator appeared: nothing learned, nothing written")]
    StoppedBeforeStart,
}

/// How often the learner tells a launcher where it stands (one line on standard error).
const PROGRESS_EVERY: Duration = Duration::from_millis(500);

/// Where a learner process stands, as it tells a launcher: one line
/// `progress {"episodes":E,"updates":U,"transitions":T,"g":G,"version":V}` on standard error
/// (`g`: the newest curve point's G_Ave, null before the first).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    /// Follower-episodes done.
    pub episodes: u64,
    /// Learner updates run.
    pub updates: u64,
    /// Transitions inserted.
    pub transitions: u64,
    /// G_Ave of the newest curve point (Eq. 15); None before the first.
    pub g: Option<f64>,
    /// Version of the weights last published.
    pub version: u64,
}

/// The prefix of a progress line.
pub const PROGRESS_PREFIX: &str = "progress ";

impl Progress {
    /// The progress of a line of the learner's standard error, if it is one.
    pub fn parse(line: &str) -> Option<Progress> {
        serde_json::from_str(line.strip_prefix(PROGRESS_PREFIX)?).ok()
    }
}

fn progress_line(i: &Intake) {
    let r = i.core().counters();
    let p = Progress {
        episodes: r.episodes,
        updates: i.updates(),
        transitions: r.transitions,
        g: i.curve().points().last().map(|p| p.g_ave),
        version: i.weights_version(),
    };
    eprintln!("{PROGRESS_PREFIX}{}", serde_json::to_string(&p).expect("progress serialises"));
}

/// Notes a stop request (once, with a word on standard error) in `stopping`, and says
/// whether the drain that follows it is over ([`DRAIN_LIMIT`]).
fn drain_over(stopping: &mut Option<Instant>, stop: &AtomicBool) -> bool {
    if stopping.is_none() && stop.load(Ordering::SeqCst) {
        eprintln!("learner: stopping: inserting what is queued, then writing the checkpoint");
        *stopping = Some(Instant::now());
    }
    stopping.is_some_and(|t| t.elapsed() > DRAIN_LIMIT)
}

fn rx<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> BusError {
    move |e| BusError::Iceoryx { context: what.into(), message: e.to_string() }
}

/// Trains from the followers' transitions until the simulator's final state (or a stop
/// request), then writes policy, curve and checkpoint.
pub fn run(
    sim: &SimConfig,
    learn: &LearnerConfig,
    o: &LearnerProcessOptions,
) -> Result<LearnerReport, LearnerProcessError> {
    let intake = start(sim, learn, o)?;
    let bus = Bus::new(&o.run_id)?;
    if !bus.wait_for_services_unless(o.timeout, || o.stop.load(Ordering::SeqCst))? {
        return Err(LearnerProcessError::StoppedBeforeStart);
    }
    let mut l = LearnerLoop::connect(&bus, intake, o)?;
    l.train()?;
    l.finish()
}

/// A fresh learner, or one resumed from the checkpoint.
fn start(sim: &SimConfig, learn: &LearnerConfig, o: &LearnerProcessOptions) -> Result<Intake, LearnerProcessError> {
    match (&o.checkpoint, o.resume) {
        (Some(ck), true) => {
            let i = Intake::resume(ck, o.method, learn, sim, o.seed, o.followers)?;
            eprintln!(
                "learner: resumed {} at {} follower-episodes, {} updates",
                ck.display(),
                i.episodes(),
                i.updates()
            );
            Ok(i)
        }
        (None, true) => Err(LearnerProcessError::Run("--resume needs --checkpoint FILE".into())),
        _ => Ok(Intake::new(o.method, learn, sim, o.seed, o.followers)?),
    }
}

/// The learner process's ports and where its loop stands.
struct LearnerLoop<'a> {
    o: &'a LearnerProcessOptions,
    intake: Intake,
    transitions: Subscriber<Ipc, TransitionMsg, ()>,
    transition_ev: Listener<Ipc>,
    states: Subscriber<Ipc, [UavStateMsg], ()>,
    weights: Publisher<Ipc, [f32], WeightsHeader>,
    weights_ev: Notifier<Ipc>,
    metrics: Publisher<Ipc, LearnerMetricsMsg, ()>,
    acks: Publisher<Ipc, [DurableAck], ()>,
    /// The schedule of the world episode in progress (deterministic mode fixes it per
    /// episode, as the trainer fixes it per round).
    round: Schedule,
    last_checkpoint: u64,
    /// Deterministic mode: the transitions of each step, by (episode, step), until every
    /// follower's is in.
    held: BTreeMap<(u64, u32), Vec<TransitionMsg>>,
    held_since: Instant,
    /// The simulator has sent its final state.
    shutdown: bool,
    /// When the final state came.
    shutdown_at: Option<Instant>,
    last_heard: Instant,
    last_progress: Instant,
    acked_at: Instant,
    /// The followers should hear at once (a resume, a checkpoint, a gap).
    ack_due: bool,
    checkpoints_acked: u64,
    /// Since when the learner has been asked to stop.
    stopping: Option<Instant>,
}

impl<'a> LearnerLoop<'a> {
    fn connect(bus: &Bus, intake: Intake, o: &'a LearnerProcessOptions) -> Result<Self, LearnerProcessError> {
        let now = Instant::now();
        let l = LearnerLoop {
            transitions: bus.transition_subscriber()?,
            transition_ev: bus.listener(Topic::Transition)?,
            states: bus.state_subscriber()?,
            weights: bus.weights_publisher(intake.method().actor().params().len())?,
            weights_ev: bus.notifier(Topic::Weights)?,
            metrics: bus.metrics_publisher()?,
            acks: bus.ack_publisher(o.followers)?,
            round: intake.schedule(),
            last_checkpoint: intake.episodes(),
            checkpoints_acked: intake.checkpoints(),
            intake,
            o,
            held: BTreeMap::new(),
            held_since: now,
            shutdown: false,
            shutdown_at: None,
            last_heard: now,
            last_progress: now,
            acked_at: now,
            // A resumed learner says at once where its checkpoint stands.
            ack_due: true,
            stopping: None,
        };
        l.publish(&l.round)?;
        Ok(l)
    }

    /// Until the simulator's final state and quiet, or the end of a stop's drain.
    fn train(&mut self) -> Result<(), LearnerProcessError> {
        loop {
            if drain_over(&mut self.stopping, &self.o.stop) {
                return Ok(());
            }
            let got_any = self.receive_queued()?;
            if self.stopping.is_some() && !got_any {
                // Stopping, and the queue is empty.
                return Ok(());
            }
            self.ingest_complete_steps()?;
            self.check_held_steps()?;
            while let Some(s) = self.states.receive().map_err(rx("receive states"))? {
                // The run's final state: this protocol, a training episode (anything else is
                // not this run's simulator speaking).
                let of_run = |u: &UavStateMsg| {
                    messages::check_protocol(&u.tick).is_ok() && u.tick.family == messages::FAMILY_TRAIN
                };
                if s.payload().first().is_some_and(|u| of_run(u) && u.tick.flags & flags::SHUTDOWN != 0) {
                    self.shutdown = true;
                    self.shutdown_at.get_or_insert_with(Instant::now);
                }
            }
            self.tell_followers()?;
            // (What is still missing is looked at only when the run could be over.)
            let caught_up =
                |l: &Self| l.shutdown_at.is_some_and(|t| t.elapsed() >= END_MISSING_LIMIT) || l.intake.missing() == 0;
            if self.shutdown
                && !got_any
                && self.held.is_empty()
                && self.last_heard.elapsed() >= END_QUIET
                && caught_up(self)
            {
                return Ok(());
            }
            if !got_any {
                // A follower that subscribed since the last blob gets it (history 1) only once
                // the publisher looks at its connections again.
                refresh(&self.weights)?;
                wait(&self.transition_ev, self.o.timeout)?;
            }
            if self.last_heard.elapsed() > self.o.timeout {
                return Err(LearnerProcessError::Run(format!(
                    "no transition for {:?}: are the followers running with --train?",
                    self.o.timeout
                )));
            }
        }
    }

    /// Takes every transition queued now (free running: inserts it at once; deterministic:
    /// holds it by step). Says whether there was any.
    fn receive_queued(&mut self) -> Result<bool, LearnerProcessError> {
        let mut got_any = false;
        while let Some(sample) = self.transitions.receive().map_err(rx("receive transitions"))? {
            let t = *sample.payload();
            got_any = true;
            let now = Instant::now();
            // Here, not outside the loop: a busy learner may not empty its queue for a while.
            if now.duration_since(self.last_progress) >= PROGRESS_EVERY {
                self.last_progress = now;
                progress_line(&self.intake);
            }
            // A run is alive while its followers send what the learner can use: a stream of
            // refused transitions (a hostile peer's) neither keeps it waiting after the end
            // nor hides followers that went silent.
            let usable = self.intake.check(&t);
            match self.intake.offer(&t) {
                Verdict::Take => {}
                v => {
                    if usable.is_ok() {
                        self.last_heard = now;
                    }
                    // A gap: the next acknowledgement asks for what is missing.
                    self.ack_due |= v == Verdict::Gap;
                    continue;
                }
            }
            if let Err(why) = usable {
                self.intake.refuse(why);
                continue;
            }
            self.last_heard = now;
            self.intake.note_accepted(&t);
            if self.o.deterministic {
                if self.held.is_empty() {
                    self.held_since = Instant::now();
                }
                self.held.entry((t.tick.episode, t.tick.step)).or_default().push(t);
                continue;
            }
            self.ingest_free(&t)?;
            self.tell_followers()?;
            if drain_over(&mut self.stopping, &self.o.stop) {
                break;
            }
        }
        Ok(got_any)
    }

    /// Free running: one transition with the schedule of now; new weights every
    /// `publish_every` updates.
    fn ingest_free(&mut self, t: &TransitionMsg) -> Result<(), LearnerProcessError> {
        let (before, episodes) = (self.intake.updates(), self.intake.episodes());
        let s = self.intake.schedule();
        let closed = self.intake.ingest(t, &s);
        if self.intake.episodes() > episodes {
            self.send_metrics(t)?;
        }
        let every = self.o.publish_every;
        if self.intake.updates() / every > before / every {
            self.intake.next_weights_version();
            self.publish(&self.intake.schedule())?;
        }
        if closed {
            self.maybe_checkpoint()?;
        }
        Ok(())
    }

    /// Deterministic mode: every complete step, oldest first, in follower order, then new
    /// weights (after a shutdown, incomplete steps too).
    fn ingest_complete_steps(&mut self) -> Result<(), LearnerProcessError> {
        while let Some(mut entry) = self.held.first_entry() {
            if entry.get().len() < self.o.followers && !self.shutdown {
                break;
            }
            let mut step = std::mem::take(entry.get_mut());
            entry.remove();
            step.sort_by_key(|t| t.follower);
            let mut closed = false;
            for t in &step {
                let episodes = self.intake.episodes();
                closed |= self.intake.ingest(t, &self.round);
                if self.intake.episodes() > episodes {
                    self.send_metrics(t)?;
                }
            }
            self.held_since = Instant::now();
            if closed {
                self.round = self.intake.schedule();
                self.maybe_checkpoint()?;
            }
            self.intake.next_weights_version();
            self.publish(&self.round)?;
        }
        Ok(())
    }

    /// Deterministic mode: a step some follower never completes is an error, not a hang.
    fn check_held_steps(&self) -> Result<(), LearnerProcessError> {
        if let Some(((episode, step), ts)) = self.held.first_key_value()
            && self.held_since.elapsed() > self.o.timeout
        {
            let have: Vec<u32> = ts.iter().map(|t| t.follower).collect();
            return Err(LearnerProcessError::Run(format!(
                "deterministic mode: episode {episode} step {step} has transitions from followers {have:?} only after {:?}; \
                 every one of the {} followers must fly every step (a killed follower breaks determinism)",
                self.o.timeout, self.o.followers
            )));
        }
        Ok(())
    }

    /// The actor's weights with the current version and `s`'s exploration sigma.
    fn publish(&self, s: &Schedule) -> Result<(), BusError> {
        let actor = self.intake.method().actor();
        let h = messages::weights::header(actor.spec(), self.intake.weights_version(), s.sigma);
        publish_weights(&self.weights, &self.weights_ev, h, actor.params())
    }

    /// At each follower-episode's end: for recordings (lossy by design: newest wins).
    fn send_metrics(&self, t: &TransitionMsg) -> Result<(), BusError> {
        self.metrics.send_copy(self.intake.metrics_msg(t)).map(|_| ()).map_err(rx("send metrics"))
    }

    /// A checkpoint every `checkpoint_every` follower-episodes, at a world episode's end.
    fn maybe_checkpoint(&mut self) -> Result<(), CheckpointError> {
        if let Some(ck) = &self.o.checkpoint
            && self.intake.episodes() >= self.last_checkpoint + self.o.checkpoint_every
        {
            self.intake.save_checkpoint(ck)?;
            self.last_checkpoint = self.intake.episodes();
        }
        Ok(())
    }

    /// The followers hear where their transitions stand: after a checkpoint and a gap at
    /// once, otherwise every ACK_EVERY (also while a busy learner drains its queue).
    fn tell_followers(&mut self) -> Result<(), BusError> {
        if self.intake.checkpoints() > self.checkpoints_acked {
            self.checkpoints_acked = self.intake.checkpoints();
            self.ack_due = true;
        }
        if self.ack_due || self.acked_at.elapsed() >= ACK_EVERY {
            // (A follower that subscribed since the last look is connected only now.)
            refresh(&self.acks)?;
            publish_acks(&self.acks, &self.intake.acks())?;
            (self.ack_due, self.acked_at) = (false, Instant::now());
        }
        Ok(())
    }

    /// Policy, curve and checkpoint as the run ends; the followers hear that all is in.
    fn finish(mut self) -> Result<LearnerReport, LearnerProcessError> {
        let o = self.o;
        if self.stopping.is_some() {
            self.intake.set_interrupted();
        }
        self.intake.finish();
        progress_line(&self.intake);
        self.intake.core().policy().save(&o.policy_out)?;
        if let Some(path) = &o.curve_out {
            self.intake
                .curve()
                .write_csv(path, o.method, o.seed)
                .map_err(|e| LearnerProcessError::Run(format!("cannot write {}: {e}", path.display())))?;
        }
        if let Some(ck) = &o.checkpoint {
            self.intake.save_checkpoint(ck)?;
        }
        publish_acks(&self.acks, &self.intake.acks())?;
        Ok(self.intake.report())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_lines_round_trip_and_other_lines_are_not_progress() {
        let p = Progress { episodes: 40, updates: 1169, transitions: 1200, g: Some(-12.5), version: 38 };
        let line = format!("{PROGRESS_PREFIX}{}", serde_json::to_string(&p).unwrap());
        assert_eq!(Progress::parse(&line), Some(p));
        let before_any_curve_point = Progress { g: None, ..Default::default() };
        let line = format!("{PROGRESS_PREFIX}{}", serde_json::to_string(&before_any_curve_point).unwrap());
        assert_eq!(Progress::parse(&line), Some(before_any_curve_point));
        assert_eq!(Progress::parse("learner: resumed ck at 8 follower-episodes"), None);
        assert_eq!(Progress::parse("progress episodes=3"), None, "the old text form is not read");
    }
}
