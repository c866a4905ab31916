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

use crate::checkpoint::CheckpointError;
use crate::config::LearnerConfig;
use crate::intake::Intake;
pub use crate::intake::LearnerReport;
use crate::method::{self, MethodKind};
use crate::schedule::Schedule;
use crate::trainer::policy_file;
use messages::bus::{Bus, BusError, Topic, publish_acks, publish_weights, refresh, wait};
use messages::reliable::Verdict;
use messages::{TransitionMsg, flags};
use simulator::SimConfig;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct LearnerProcessOptions {
    pub run_id: String,
    pub method: MethodKind,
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

/// How long a stopping learner keeps inserting transitions already queued for it.
pub const DRAIN_LIMIT: Duration = Duration::from_secs(3);

#[derive(Debug, thiserror::Error)]
pub enum LearnerProcessError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Build(#[from] method::BuildError),
    #[error(transparent)]
    Policy(#[from] nn::NnError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{0}")]
    Run(String),
}

/// How often the learner tells a launcher where it stands (one line on standard error).
const PROGRESS_EVERY: Duration = Duration::from_millis(500);

/// Where a learner process stands, as it tells a launcher: one line
/// `progress {"episodes":E,"updates":U,"transitions":T,"g":G,"version":V}` on standard error
/// (`g`: the newest curve point's G_Ave, null before the first).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    pub episodes: u64,
    pub updates: u64,
    pub transitions: u64,
    pub g: Option<f64>,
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
    let r = &i.report;
    let p = Progress {
        episodes: r.episodes,
        updates: r.updates,
        transitions: r.transitions,
        g: i.curve().points().last().map(|p| p.g_ave),
        version: r.weights_version,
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

pub fn run(
    sim: &SimConfig,
    learn: &LearnerConfig,
    o: &LearnerProcessOptions,
) -> Result<LearnerReport, LearnerProcessError> {
    let mut intake = match (&o.checkpoint, o.resume) {
        (Some(ck), true) => {
            let i = Intake::resume(ck, o.method, learn, sim, o.seed, o.followers)?;
            eprintln!(
                "learner: resumed {} at {} follower-episodes, {} updates",
                ck.display(),
                i.report.episodes,
                i.report.updates
            );
            i
        }
        (None, true) => return Err(LearnerProcessError::Run("--resume needs --checkpoint FILE".into())),
        _ => Intake::new(o.method, learn, sim, o.seed, o.followers)?,
    };
    let bus = Bus::new(&o.run_id)?;
    bus.wait_for_services(o.timeout)?;
    let transitions = bus.transition_subscriber()?;
    let transition_ev = bus.listener(Topic::Transition)?;
    let states = bus.state_subscriber()?;
    let weights = bus.weights_publisher(intake.method().actor().params().len())?;
    let weights_ev = bus.notifier(Topic::Weights)?;
    let metrics = bus.metrics_publisher()?;
    let acks = bus.ack_publisher(o.followers)?;
    let mut acked_at = Instant::now();
    // A resumed learner says at once where its checkpoint stands.
    let mut ack_due = true;
    // At each follower-episode's end: for recordings (lossy by design: newest wins).
    let send_metrics =
        |i: &Intake, t: &TransitionMsg| metrics.send_copy(i.metrics_msg(t)).map(|_| ()).map_err(rx("send metrics"));
    let publish = |i: &Intake, s: &Schedule| {
        let version = i.report.weights_version;
        let h = follower::weights::header(i.method().actor().spec(), version, s.sigma);
        publish_weights(&weights, &weights_ev, h, i.method().actor().params())
    };
    // The schedule of the world episode in progress (deterministic mode fixes it per
    // episode, as the trainer fixes it per round).
    let mut round = intake.schedule();
    publish(&intake, &round)?;
    let mut last_checkpoint = intake.report.episodes;
    let mut maybe_checkpoint = |i: &mut Intake| -> Result<(), CheckpointError> {
        if let Some(ck) = &o.checkpoint
            && i.report.episodes >= last_checkpoint + o.checkpoint_every
        {
            i.save_checkpoint(ck)?;
            last_checkpoint = i.report.episodes;
        }
        Ok(())
    };
    // Deterministic mode: the transitions of each step, by (episode, step).
    let mut held: BTreeMap<(u64, u32), Vec<TransitionMsg>> = BTreeMap::new();
    let mut held_since = Instant::now();
    let mut shutdown = false;
    let mut last_heard = Instant::now();
    let mut last_progress = Instant::now();
    let mut checkpoints_acked = intake.report.checkpoints;
    // The followers hear where their transitions stand: after a checkpoint and a gap at
    // once, otherwise every ACK_EVERY (also while a busy learner drains its queue).
    let mut tell_followers = |i: &mut Intake, due: &mut bool| -> Result<(), BusError> {
        if i.report.checkpoints > checkpoints_acked {
            checkpoints_acked = i.report.checkpoints;
            *due = true;
        }
        if *due || acked_at.elapsed() >= ACK_EVERY {
            // (A follower that subscribed since the last look is connected only now.)
            refresh(&acks)?;
            publish_acks(&acks, &i.acks())?;
            (*due, acked_at) = (false, Instant::now());
        }
        Ok(())
    };
    // Since when the learner has been asked to stop.
    let mut stopping: Option<Instant> = None;
    loop {
        if drain_over(&mut stopping, &o.stop) {
            break;
        }
        let mut got_any = false;
        while let Some(sample) = transitions.receive().map_err(rx("receive transitions"))? {
            let t = *sample.payload();
            got_any = true;
            last_heard = Instant::now();
            // Here, not outside the loop: a busy learner may not empty its queue for a while.
            if last_heard.duration_since(last_progress) >= PROGRESS_EVERY {
                last_progress = last_heard;
                progress_line(&intake);
            }
            match intake.offer(&t) {
                Verdict::Take => {}
                Verdict::Duplicate => continue,
                Verdict::Gap => {
                    ack_due = true;
                    continue;
                }
            }
            if let Err(why) = intake.check(&t) {
                intake.refuse(why);
                continue;
            }
            if o.deterministic {
                if held.is_empty() {
                    held_since = Instant::now();
                }
                held.entry((t.tick.episode, t.tick.step)).or_default().push(t);
                continue;
            }
            let (before, episodes) = (intake.report.updates, intake.report.episodes);
            let s = intake.schedule();
            let closed = intake.ingest(&t, &s);
            if intake.report.episodes > episodes {
                send_metrics(&intake, &t)?;
            }
            if intake.report.updates / o.publish_every > before / o.publish_every {
                intake.report.weights_version += 1;
                publish(&intake, &intake.schedule())?;
            }
            if closed {
                maybe_checkpoint(&mut intake)?;
            }
            tell_followers(&mut intake, &mut ack_due)?;
            if drain_over(&mut stopping, &o.stop) {
                break;
            }
        }
        if stopping.is_some() && !got_any {
            // Stopping, and the queue is empty.
            break;
        }
        // Deterministic mode: every complete step, oldest first.
        while let Some(mut entry) = held.first_entry() {
            if entry.get().len() < o.followers && !shutdown {
                break;
            }
            let step = entry.get_mut();
            step.sort_by_key(|t| t.follower);
            let mut closed = false;
            for t in step.iter() {
                let episodes = intake.report.episodes;
                closed |= intake.ingest(t, &round);
                if intake.report.episodes > episodes {
                    send_metrics(&intake, t)?;
                }
            }
            entry.remove();
            held_since = Instant::now();
            if closed {
                round = intake.schedule();
                maybe_checkpoint(&mut intake)?;
            }
            intake.report.weights_version += 1;
            publish(&intake, &round)?;
        }
        if let Some(((episode, step), ts)) = held.first_key_value()
            && held_since.elapsed() > o.timeout
        {
            let have: Vec<u32> = ts.iter().map(|t| t.follower).collect();
            return Err(LearnerProcessError::Run(format!(
                "deterministic mode: episode {episode} step {step} has transitions from followers {have:?} only after {:?}; \
                 every one of the {} followers must fly every step (a killed follower breaks determinism)",
                o.timeout, o.followers
            )));
        }
        while let Some(s) = states.receive().map_err(rx("receive states"))? {
            if s.payload().first().is_some_and(|u| u.tick.flags & flags::SHUTDOWN != 0) {
                shutdown = true;
            }
        }
        tell_followers(&mut intake, &mut ack_due)?;
        if shutdown && !got_any && held.is_empty() && last_heard.elapsed() >= END_QUIET {
            break;
        }
        if !got_any {
            // A follower that subscribed since the last blob gets it (history 1) only once
            // the publisher looks at its connections again.
            refresh(&weights)?;
            wait(&transition_ev, o.timeout)?;
        }
        if last_heard.elapsed() > o.timeout {
            return Err(LearnerProcessError::Run(format!(
                "no transition for {:?}: are the followers running with --train?",
                o.timeout
            )));
        }
    }
    intake.report.interrupted = stopping.is_some();
    intake.finish();
    progress_line(&intake);
    policy_file(intake.method(), sim, o.seed, intake.report.episodes).save(&o.policy_out)?;
    if let Some(path) = &o.curve_out {
        intake
            .curve()
            .write_csv(path, o.method, o.seed)
            .map_err(|e| LearnerProcessError::Run(format!("cannot write {}: {e}", path.display())))?;
    }
    if let Some(ck) = &o.checkpoint {
        intake.save_checkpoint(ck)?;
    }
    publish_acks(&acks, &intake.acks())?;
    Ok(intake.report.clone())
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
