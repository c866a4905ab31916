//! The one learner core: a method with its networks and buffers, the schedule, the
//! counters and the training curve, fed one transition at a time. The in-process trainer
//! feeds it from the worlds it flies; the learner process feeds it what the followers
//! send. Both keep it in the same checkpoint format (named fields, see [`RunRecord`] and
//! [`Counters`]); what only one feed needs goes in a section of its own.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::curve::Curve;
use crate::method::{self, BuildError, Method, MethodKind};
use crate::nets::input_scale;
use crate::schedule::Schedule;
use nn::PolicyFile;
use replay::Transition;
use serde::{Deserialize, Serialize};
use simulator::SimConfig;
use std::collections::BTreeMap;
use std::time::Instant;

/// Which loop fed a checkpoint's core: resuming needs the same one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feed {
    /// `flock train --in-process`: the trainer flies the worlds itself.
    InProcess,
    /// The learner process: transitions from follower processes.
    Processes,
}

impl Feed {
    /// The words a user reads in an error about a checkpoint of the other feed.
    pub fn describe(self) -> &'static str {
        match self {
            Feed::InProcess => "a checkpoint of the in-process trainer (`flock train --in-process --resume`)",
            Feed::Processes => "a checkpoint of the learner process (`flock train --resume`, without --in-process)",
        }
    }
}

/// What run a checkpoint belongs to (its metadata `learner.run`, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The loop that feeds the core; a resume needs the same one.
    pub feed: Feed,
    /// The method trained.
    pub method: MethodKind,
    /// Run seed: the streams of the network initialisation, the replay sampling and every
    /// episode.
    pub seed: u64,
    /// Followers per world (ids 1..=followers).
    pub followers: usize,
}

/// The counters of the core, kept across resumes (metadata `learner.counters`, JSON).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Transitions inserted into the buffers.
    pub transitions: u64,
    /// Follower-episodes completed (a follower's last transition of an episode).
    pub episodes: u64,
    /// Transitions inserted per follower id (index 0 unused: the leader sends none).
    pub per_follower: Vec<u64>,
    /// Updates owed by the replay ratio and not yet run (Algorithm 1, line 13).
    pub update_credit: f64,
    /// Seconds of training before this process (across every resume).
    pub elapsed_s: f64,
}

/// What one transition did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ingested {
    /// Updates it ran.
    pub updates: u64,
    /// The follower-episode it ended: its mean reward per step (Eq. 15's inner mean).
    pub episode_end: Option<f64>,
}

/// A transition refused by [`LearnerCore::ingest`]: its z or z' is not of the run's width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a transition of width {found}, this run's observations are {expected} wide")]
pub struct WidthMismatch {
    /// The run's width (`SimConfig::inputs()`).
    pub expected: usize,
    /// The transition's (of z', if z has the run's).
    pub found: usize,
}

/// The method, its schedule inputs, the counters and the curve.
pub struct LearnerCore {
    run: RunRecord,
    learn: LearnerConfig,
    sim: SimConfig,
    /// Values in an observation: `sim.inputs()`, the networks' input width.
    inputs: usize,
    method: Box<dyn Method>,
    counters: Counters,
    curve: Curve,
    /// Reward sums of the follower-episodes in progress, by (follower, episode). Not kept
    /// in checkpoints: both feeds resume at the start of a world episode.
    open: BTreeMap<(u32, u64), f64>,
    started: Instant,
}

impl LearnerCore {
    /// A fresh core: new networks and empty buffers.
    pub fn new(run: RunRecord, learn: &LearnerConfig, sim: &SimConfig) -> Result<LearnerCore, BuildError> {
        let inputs = sim.inputs();
        Ok(LearnerCore {
            method: method::build(run.method, learn, sim.mdp.gamma, run.seed, inputs)?,
            inputs,
            counters: Counters { per_follower: vec![0; run.followers + 1], ..Default::default() },
            run,
            learn: learn.clone(),
            sim: sim.clone(),
            curve: Curve::default(),
            open: BTreeMap::new(),
            started: Instant::now(),
        })
    }

    /// What run this core belongs to.
    pub fn run(&self) -> &RunRecord {
        &self.run
    }

    /// The simulator settings of the run (the training episode length closes follower-episodes).
    pub fn sim(&self) -> &SimConfig {
        &self.sim
    }

    /// Values in an observation, what every transition it takes holds in z and z'.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// The hyperparameters it trains with.
    pub fn learner_config(&self) -> &LearnerConfig {
        &self.learn
    }

    /// The method, with its networks and buffers.
    pub fn method(&self) -> &dyn Method {
        self.method.as_ref()
    }

    /// The method, to drive updates directly (benchmarks, tools).
    pub fn method_mut(&mut self) -> &mut dyn Method {
        self.method.as_mut()
    }

    /// Transitions, follower-episodes and update credit so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Updates run so far (the method counts them; its checkpoint keeps them).
    pub fn updates(&self) -> u64 {
        self.method.metrics().updates
    }

    /// The training curve so far (a point per 100 follower-episodes).
    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// Seconds of training so far, across every resume.
    pub fn elapsed_seconds(&self) -> f64 {
        self.counters.elapsed_s + self.started.elapsed().as_secs_f64()
    }

    /// The schedule after everything inserted so far.
    pub fn schedule(&self) -> Schedule {
        Schedule::at(&self.learn, self.counters.episodes, self.counters.transitions)
    }

    /// Inserts follower `follower`'s transition of step `step` of world episode `episode`
    /// with schedule `s`, runs the updates the replay ratio owes (Algorithm 1, line 13),
    /// and closes the follower-episode into the curve at its last step. A transition of
    /// another width than the run's is refused, and changes nothing.
    pub fn ingest(
        &mut self,
        follower: u32,
        episode: u64,
        step: u32,
        t: Transition<'_>,
        s: &Schedule,
    ) -> Result<Ingested, WidthMismatch> {
        if let Some(&found) = [t.z.len(), t.z_next.len()].iter().find(|&&w| w != self.inputs) {
            return Err(WidthMismatch { expected: self.inputs, found });
        }
        self.method.insert(t, s);
        let c = &mut self.counters;
        c.transitions += 1;
        c.per_follower[follower as usize] += 1;
        c.update_credit += self.learn.replay_ratio;
        let mut updates = 0;
        while c.update_credit >= 1.0 {
            c.update_credit -= 1.0;
            if self.method.update(s).is_some() {
                updates += 1;
            }
        }
        *self.open.entry((follower, episode)).or_insert(0.0) += t.reward as f64;
        let steps = self.sim.episode.train_steps;
        if step + 1 != steps {
            return Ok(Ingested { updates, episode_end: None });
        }
        let sum = self.open.remove(&(follower, episode)).unwrap_or(0.0);
        // A follower that died mid-episode never ends it: forget what it left open.
        self.open.retain(|&(f, e), _| f != follower || e > episode);
        let mean = sum / steps as f64;
        self.counters.episodes += 1;
        self.curve.push(mean, self.updates());
        Ok(Ingested { updates, episode_end: Some(mean) })
    }

    /// Closes the curve's last partial block (the end of the run).
    pub fn finish(&mut self) {
        let updates = self.updates();
        self.curve.close(updates);
    }

    /// The trained actor as a policy file, with the normalisation and the settings that
    /// matter to whoever flies it.
    pub fn policy(&self) -> PolicyFile {
        let (sim, m) = (&self.sim, self.method.as_ref());
        let mut metadata = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            metadata.insert(k.to_string(), v);
        };
        put("method", m.kind().name().into());
        put("seed", self.run.seed.to_string());
        put("episodes", self.counters.episodes.to_string());
        put("updates", m.metrics().updates.to_string());
        for (k, v) in follower::environment_metadata(sim) {
            put(k, v);
        }
        PolicyFile { mlp: m.actor().clone(), input_scale: input_scale(self.inputs), metadata }
    }

    /// The core's part of a checkpoint: the run, the settings, the counters, the curve and
    /// the method. A feed adds its own section (a JSON metadata entry) beside it.
    pub fn save_into(&self, ck: &mut Checkpoint) {
        ck.put_json(RUN_KEY, &self.run);
        ck.put_meta(INPUTS_KEY, self.inputs);
        ck.put_meta("sim_config", self.sim.to_toml());
        ck.put_meta("learner_config", toml::to_string(&self.learn).expect("a LearnerConfig always serialises"));
        ck.put_json(COUNTERS_KEY, &Counters { elapsed_s: self.elapsed_seconds(), ..self.counters.clone() });
        self.curve.save(ck);
        self.method.save(ck);
    }

    /// A core as a checkpoint left it, with the checkpoint's settings.
    pub fn load(ck: &Checkpoint) -> Result<LearnerCore, CheckpointError> {
        let sim =
            SimConfig::from_toml_str(ck.meta("sim_config")?).map_err(|e| CheckpointError::invalid("sim_config", e))?;
        let learn: LearnerConfig =
            toml::from_str(ck.meta("learner_config")?).map_err(|e| CheckpointError::invalid("learner_config", e))?;
        LearnerCore::restore(ck, &learn, &sim)
    }

    /// A core as a checkpoint left it, going on with the settings given (those of the run
    /// that resumes it).
    pub fn restore(ck: &Checkpoint, learn: &LearnerConfig, sim: &SimConfig) -> Result<LearnerCore, CheckpointError> {
        let run = read_run(ck)?;
        let stored = read_inputs(ck)?;
        if stored != sim.inputs() {
            return Err(CheckpointError::invalid(
                INPUTS_KEY,
                format!("the checkpoint's observations are {stored} wide, this run's {} wide", sim.inputs()),
            ));
        }
        let counters = read_counters(ck)?;
        if counters.per_follower.len() != run.followers + 1 {
            return Err(CheckpointError::invalid(
                COUNTERS_KEY,
                format!("{} per-follower counts for {} followers", counters.per_follower.len(), run.followers),
            ));
        }
        let mut core = LearnerCore::new(run, learn, sim).map_err(|e| CheckpointError::invalid("method", e))?;
        core.method.load(ck)?;
        core.curve = Curve::load(ck, counters.episodes)?;
        core.counters = counters;
        Ok(core)
    }
}

/// The metadata entries of the core.
const RUN_KEY: &str = "learner.run";
const COUNTERS_KEY: &str = "learner.counters";
const INPUTS_KEY: &str = "learner.inputs";

/// The observation width a checkpoint was trained on (6, SPEC.md's, when it does not say).
pub fn read_inputs(ck: &Checkpoint) -> Result<usize, CheckpointError> {
    if ck.has_meta(INPUTS_KEY) { ck.meta_parse(INPUTS_KEY) } else { Ok(6) }
}

/// What run a checkpoint holds, without loading its networks and buffers.
pub fn read_run(ck: &Checkpoint) -> Result<RunRecord, CheckpointError> {
    if ck.has_meta(RUN_KEY) { ck.json(RUN_KEY) } else { legacy::run(ck) }
}

/// The core's counters in a checkpoint, without loading its networks and buffers.
pub fn read_counters(ck: &Checkpoint) -> Result<Counters, CheckpointError> {
    if ck.has_meta(COUNTERS_KEY) { ck.json(COUNTERS_KEY) } else { legacy::counters(ck, &read_run(ck)?) }
}

/// Checkpoints of format version 1 (before the one core): the trainer's had no `mode`, the
/// learner process's `mode = processes`, and counters were arrays read by position. The
/// core's part is read here (each feed reads its own section's older form beside its
/// record), so that runs stopped under an older flock still resume.
pub(crate) mod legacy {
    use super::*;

    pub(crate) fn feed(ck: &Checkpoint) -> Result<Feed, CheckpointError> {
        match ck.has_meta("mode").then(|| ck.meta("mode")).transpose()? {
            None => Ok(Feed::InProcess),
            Some("processes") => Ok(Feed::Processes),
            Some(other) => Err(CheckpointError::invalid("mode", format!("unknown mode {other:?}"))),
        }
    }

    pub(crate) fn run(ck: &Checkpoint) -> Result<RunRecord, CheckpointError> {
        let feed = feed(ck)?;
        let followers = if ck.has_meta("followers") { ck.meta_parse("followers")? } else { 1 };
        Ok(RunRecord {
            feed,
            method: ck
                .meta("method")?
                .parse()
                .map_err(|e: method::UnknownMethod| CheckpointError::invalid("method", e))?,
            seed: ck.meta_parse("seed")?,
            followers,
        })
    }

    pub(crate) fn counters(ck: &Checkpoint, run: &RunRecord) -> Result<Counters, CheckpointError> {
        let first = |name: &str| -> Result<f64, CheckpointError> { Ok(ck.f64(name)?.first().copied().unwrap_or(0.0)) };
        match run.feed {
            Feed::InProcess => {
                let [episodes, transitions] = *ck.u64("trainer.counters")? else {
                    return Err(CheckpointError::invalid("trainer.counters", "expected 2 values"));
                };
                let mut per_follower = vec![0; run.followers + 1];
                if run.followers == 1 {
                    per_follower[1] = transitions;
                }
                Ok(Counters {
                    transitions,
                    episodes,
                    per_follower,
                    update_credit: first("trainer.update_credit")?,
                    elapsed_s: first("trainer.elapsed_s")?,
                })
            }
            Feed::Processes => {
                let [transitions, _updates, episodes, ..] = *ck.u64("learner.counters")? else {
                    return Err(CheckpointError::invalid("learner.counters", "expected 6 values"));
                };
                Ok(Counters {
                    transitions,
                    episodes,
                    per_follower: ck.u64("learner.per_follower")?.to_vec(),
                    update_credit: first("learner.update_credit")?,
                    elapsed_s: 0.0,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core(feed: Feed) -> LearnerCore {
        let learn = LearnerConfig { capacity: 500, ..Default::default() };
        let run = RunRecord { feed, method: MethodKind::Cacer, seed: 3, followers: 1 };
        let mut c = LearnerCore::new(run, &learn, &SimConfig::default()).unwrap();
        let t = Transition { z: &[50.0, 1.0, 0.1, 0.0, 0.0, 0.0], action: 0.5, reward: -1.0, z_next: &[51.0; 6] };
        let s = c.schedule();
        for step in 0..c.sim.episode.train_steps {
            c.ingest(1, 0, step, t, &s).unwrap();
        }
        c
    }

    #[test]
    fn counters_and_run_are_named_records_that_round_trip() {
        let a = core(Feed::InProcess);
        assert_eq!(a.counters().episodes, 1);
        assert_eq!(a.curve().episodes(), 1);
        let mut ck = Checkpoint::new();
        a.save_into(&mut ck);
        let ck = Checkpoint::from_bytes(&ck.to_bytes().unwrap()).unwrap();
        assert!(ck.meta(COUNTERS_KEY).unwrap().contains("\"transitions\":"));
        let b = LearnerCore::load(&ck).unwrap();
        assert_eq!(b.run(), a.run());
        assert_eq!((b.counters().transitions, b.counters().episodes), (a.counters().transitions, 1));
        assert_eq!(b.method().actor().params(), a.method().actor().params());
        assert_eq!(b.curve(), a.curve());
    }

    /// A checkpoint as format version 1 wrote it: the same state, arrays by position.
    fn as_version_1(c: &LearnerCore, feed: Feed) -> Checkpoint {
        let mut v1 = Checkpoint::new();
        c.curve.save(&mut v1);
        c.method.save(&mut v1);
        v1.put_meta("method", c.run.method.name());
        v1.put_meta("seed", c.run.seed);
        v1.put_meta("followers", c.run.followers);
        v1.put_meta("sim_config", c.sim.to_toml());
        v1.put_meta("learner_config", toml::to_string(&c.learn).unwrap());
        let k = &c.counters;
        match feed {
            Feed::InProcess => {
                v1.put_meta("envs", 1);
                v1.put_meta("episodes_total", 10);
                v1.put_u64("trainer.counters", &[k.episodes, k.transitions]);
                v1.put_f64("trainer.update_credit", &[k.update_credit]);
                v1.put_f64("trainer.elapsed_s", &[2.5]);
            }
            Feed::Processes => {
                v1.put_meta("mode", "processes");
                v1.put_u64("learner.counters", &[k.transitions, c.updates(), k.episodes, 1, 7, 6]);
                v1.put_u64("learner.rejected", &[0, 2, 0, 0]);
                v1.put_u64("learner.per_follower", &k.per_follower);
                v1.put_f64("learner.update_credit", &[k.update_credit]);
            }
        }
        v1
    }

    #[test]
    fn checkpoints_of_format_version_1_still_load() {
        for feed in [Feed::InProcess, Feed::Processes] {
            let a = core(feed);
            let v1 = as_version_1(&a, feed);
            assert!(!v1.has_meta(RUN_KEY) && !v1.has_meta(COUNTERS_KEY));
            let b = LearnerCore::load(&v1).unwrap();
            assert_eq!(b.run().feed, feed);
            assert_eq!(b.counters().transitions, a.counters().transitions);
            assert_eq!(b.counters().per_follower, a.counters().per_follower);
            assert_eq!(b.updates(), a.updates());
            assert_eq!(b.method().actor().params(), a.method().actor().params());
        }
    }

    #[test]
    fn a_transition_of_another_width_is_refused_naming_both() {
        let mut c = core(Feed::Processes);
        let before = (c.counters().clone(), c.updates(), c.method().metrics());
        let s = c.schedule();
        let (wide, six) = ([0.1f32; 26], [0.1f32; 6]);
        let e = c.ingest(1, 1, 0, Transition { z: &wide, action: 0.0, reward: 0.0, z_next: &wide }, &s).unwrap_err();
        assert_eq!(e, WidthMismatch { expected: 6, found: 26 });
        let text = e.to_string();
        assert!(text.contains("width 26") && text.contains("are 6 wide"), "{text}");
        // z of the run's width, z' not.
        let e = c.ingest(1, 1, 0, Transition { z: &six, action: 0.0, reward: 0.0, z_next: &wide }, &s).unwrap_err();
        assert_eq!(e.found, 26);
        assert_eq!((c.counters().clone(), c.updates(), c.method().metrics()), before);
    }

    #[test]
    fn a_checkpoint_records_its_width_and_one_of_another_is_refused_naming_both() {
        let a = core(Feed::InProcess);
        let mut ck = Checkpoint::new();
        a.save_into(&mut ck);
        assert_eq!(read_inputs(&ck).unwrap(), 6);
        ck.put_meta(INPUTS_KEY, 26);
        let e = LearnerCore::load(&ck).err().expect("26 is not the run's 6").to_string();
        assert!(e.contains("learner.inputs") && e.contains("26 wide") && e.contains("this run's 6"), "{e}");
    }
}
