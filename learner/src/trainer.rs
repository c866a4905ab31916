//! The in-process trainer: the simulator and one method in one process, with any number of
//! parallel environments (one leader and one follower each, as in the paper's training).
//!
//! Episodes are handed out in rounds: a round starts `envs` episodes with consecutive
//! indices, flies them in lockstep (they all last N_s steps) and feeds every transition to
//! the method in environment order, each followed by the updates the replay ratio owes
//! (Algorithm 1, line 13). An environment is one leader and `followers` followers (the
//! paper trains with one; several fly the formation the multi-process runtime flies, and
//! their transitions go in follower order, so `flock train --deterministic` over processes
//! gives the same bits). Episodes count follower-episodes. Every random draw of an episode comes from that episode's own
//! streams, so a run is a pure function of its seed and settings, and a checkpoint taken
//! between rounds resumes bit-identically.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::curve::Curve;
use crate::episodes::{Flight, Pilot, fly};
use crate::learner_core::{Feed, LearnerCore, RunRecord, read_run};
use crate::method::{BuildError, Method, MethodKind, MethodMetrics};
use crate::nets::normalise;
use crate::schedule::Schedule;
use nn::{PolicyFile, Workspace};
use rand_chacha::ChaCha8Rng;
use replay::Transition;
use simulator::{EpisodeId, Purpose, RandomLeader, SimConfig, Start, World, mdp};
use std::ops::ControlFlow;
use std::path::Path;

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// The method to train (not Imitation).
    pub method: MethodKind,
    /// Total training episodes.
    pub episodes: u64,
    /// Environments flown in lockstep.
    pub envs: usize,
    /// Followers per environment, behind its one leader (1 in the paper).
    pub followers: usize,
    /// Run seed.
    pub seed: u64,
}

impl TrainOptions {
    /// The paper's shape: one follower per environment.
    pub fn new(method: MethodKind, episodes: u64, envs: usize, seed: u64) -> TrainOptions {
        TrainOptions { method, episodes, envs, followers: 1, seed }
    }
}

/// A snapshot for progress reports.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Follower-episodes done.
    pub episodes_done: u64,
    /// Follower-episodes of the budget.
    pub episodes_total: u64,
    /// Transitions inserted so far.
    pub transitions: u64,
    /// Mean reward per step of the latest round's episodes.
    pub last_round_g: f64,
    /// Sigma, alpha, beta and eta in force.
    pub schedule: Schedule,
    /// The method's counters and its latest update.
    pub metrics: MethodMetrics,
    /// Seconds of training, across every resume.
    pub elapsed_s: f64,
}

/// Why training cannot start or go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The method cannot be built.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// A checkpoint cannot be read, written or resumed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Options out of range, or a checkpoint of another run or feed.
    #[error("invalid training options: {0}")]
    Options(String),
    /// A policy file cannot be written or read.
    #[error(transparent)]
    Policy(#[from] nn::NnError),
}

/// The in-process feed of the learner core: the worlds, flown in rounds.
pub struct Trainer {
    core: LearnerCore,
    opts: TrainOptions,
}

/// The trainer's section of a checkpoint (metadata `trainer`, JSON).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct TrainerRecord {
    envs: usize,
    episodes_total: u64,
}

const TRAINER_KEY: &str = "trainer";

impl Trainer {
    /// A fresh trainer; checks the options (1-4096 environments, 1-256 followers, a budget
    /// that is a multiple of the followers).
    pub fn new(sim: SimConfig, learn: LearnerConfig, opts: TrainOptions) -> Result<Self, TrainError> {
        Self::check(&sim, &opts)?;
        let run = RunRecord { feed: Feed::InProcess, method: opts.method, seed: opts.seed, followers: opts.followers };
        Ok(Trainer { core: LearnerCore::new(run, &learn, &sim)?, opts })
    }

    fn check(sim: &SimConfig, opts: &TrainOptions) -> Result<(), TrainError> {
        sim.validate().map_err(|e| TrainError::Options(e.to_string()))?;
        if opts.envs == 0 || opts.envs > 4096 {
            return Err(TrainError::Options(format!("envs = {} must be between 1 and 4096", opts.envs)));
        }
        if opts.followers == 0 || opts.followers > 256 {
            return Err(TrainError::Options(format!("followers = {} must be between 1 and 256", opts.followers)));
        }
        if opts.episodes == 0 || !opts.episodes.is_multiple_of(opts.followers as u64) {
            return Err(TrainError::Options(format!(
                "episodes = {} must be a positive multiple of the followers per environment ({})",
                opts.episodes, opts.followers
            )));
        }
        Ok(())
    }

    /// What it trains (a resumed trainer's are the checkpoint's, with any new budget).
    pub fn options(&self) -> &TrainOptions {
        &self.opts
    }

    /// The learner core this trainer feeds.
    pub fn core(&self) -> &LearnerCore {
        &self.core
    }

    /// The method it trains.
    pub fn method(&self) -> &dyn Method {
        self.core.method()
    }

    /// The method, to drive updates directly (benchmarks, tools).
    pub fn method_mut(&mut self) -> &mut dyn Method {
        self.core.method_mut()
    }

    /// Seconds of training so far, across every resume.
    pub fn elapsed_seconds(&self) -> f64 {
        self.core.elapsed_seconds()
    }

    /// Follower-episodes done so far.
    pub fn episodes_done(&self) -> u64 {
        self.core.counters().episodes
    }

    /// Whether the budget of follower-episodes is spent.
    pub fn is_done(&self) -> bool {
        self.episodes_done() >= self.opts.episodes
    }

    /// The training curve so far.
    pub fn curve(&self) -> &Curve {
        self.core.curve()
    }

    /// The schedule in force now (what the next round flies with).
    pub fn schedule(&self) -> Schedule {
        self.core.schedule()
    }

    /// Trains until the budget is spent, reporting after every round.
    pub fn run(&mut self, progress: &mut dyn FnMut(&Progress)) {
        self.run_until(self.opts.episodes, progress);
    }

    /// Trains until `episodes` episodes are done (at most the budget), in whole rounds.
    pub fn run_until(&mut self, episodes: u64, progress: &mut dyn FnMut(&Progress)) {
        let stop = episodes.min(self.opts.episodes);
        let per_env = self.opts.followers as u64;
        while self.episodes_done() < stop {
            let n = (self.opts.envs as u64).min((stop - self.episodes_done()).div_ceil(per_env));
            let g = self.round(n as usize);
            progress(&Progress {
                episodes_done: self.episodes_done(),
                episodes_total: self.opts.episodes,
                transitions: self.core.counters().transitions,
                last_round_g: g,
                schedule: self.schedule(),
                metrics: self.method().metrics(),
                elapsed_s: self.elapsed_seconds(),
            });
        }
    }

    /// Flies n environments (world episodes episodes_done / followers ..); returns the
    /// mean reward per follower step.
    fn round(&mut self, n: usize) -> f64 {
        // One schedule per round: every environment of it flies with the same sigma.
        let schedule = self.schedule();
        let f = self.opts.followers;
        let first = self.episodes_done() / f as u64;
        let sim = self.core.sim().clone();
        let mut envs = Vec::with_capacity(n);
        let mut explore = Vec::with_capacity(n * f);
        for k in 0..n {
            let ep = EpisodeId::train(self.opts.seed, first + k as u64);
            envs.push(Flight::random(&sim, f, ep, Start::Random));
            explore.extend((1..=f as u32).map(|id| ep.stream(id, Purpose::Exploration)));
        }
        let mut pilot = Explorer::new(&mut self.core, &sim, f, n, first, schedule, explore);
        fly(&mut envs, u32::MAX, &mut pilot);
        let g = pilot.mean_episode_reward();
        if self.is_done() {
            self.core.finish();
        }
        g
    }

    /// The trained actor as a policy file.
    pub fn policy(&self) -> Result<PolicyFile, TrainError> {
        Ok(self.core.policy())
    }

    /// Everything needed to resume, written atomically. Call between rounds (any time
    /// `run_until` has returned).
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut ck = Checkpoint::new();
        self.core.save_into(&mut ck);
        ck.put_json(TRAINER_KEY, &TrainerRecord { envs: self.opts.envs, episodes_total: self.opts.episodes });
        Ok(ck.save(path)?)
    }

    /// Rebuilds a trainer from a checkpoint; `episodes` may extend the budget.
    pub fn resume(path: &Path, episodes: Option<u64>) -> Result<Self, TrainError> {
        let ck = Checkpoint::load(path)?;
        let run = read_run(&ck)?;
        if run.feed != Feed::InProcess {
            return Err(TrainError::Options(format!("{} is {}", path.display(), run.feed.describe())));
        }
        let record: TrainerRecord = if ck.has_meta(TRAINER_KEY) {
            ck.json(TRAINER_KEY)?
        } else {
            // Format version 1.
            TrainerRecord { envs: ck.meta_parse("envs")?, episodes_total: ck.meta_parse("episodes_total")? }
        };
        let core = LearnerCore::load(&ck)?;
        let opts = TrainOptions {
            method: run.method,
            episodes: episodes.unwrap_or(record.episodes_total),
            envs: record.envs,
            followers: run.followers,
            seed: run.seed,
        };
        Self::check(core.sim(), &opts)?;
        let t = Trainer { core, opts };
        if t.episodes_done() > t.opts.episodes {
            return Err(TrainError::Options(format!(
                "the checkpoint has {} episodes done, more than the budget of {}",
                t.episodes_done(),
                t.opts.episodes
            )));
        }
        Ok(t)
    }
}

/// The trainer's pilot: every follower of every environment flies the method's actor with
/// the schedule's exploration (Eq. 9), and every transition goes to the learner core in
/// environment order, then follower order.
struct Explorer<'a> {
    core: &'a mut LearnerCore,
    schedule: Schedule,
    followers: usize,
    /// Values per observation.
    width: usize,
    /// World episode of the round's first environment.
    first: u64,
    action_bound: f64,
    /// Exploration stream per follower row (environment-major).
    explore: Vec<ChaCha8Rng>,
    /// Every follower's observation (SPEC.md's z, then its neighbour slots in one plane),
    /// as f64 for the setpoint and f32 for the replay, and the actor's normalised input.
    z64: Vec<f64>,
    z32: Vec<f32>,
    input: Vec<f32>,
    /// Act(z) and the explored action of every row.
    mu: Vec<f32>,
    actions: Vec<f32>,
    z_next: Vec<f32>,
    z_next64: Vec<f64>,
    ws: Workspace,
    /// Sum of the mean rewards of the episodes ended, and their count.
    g_sum: f64,
    ended: usize,
}

impl<'a> Explorer<'a> {
    fn new(
        core: &'a mut LearnerCore,
        sim: &SimConfig,
        followers: usize,
        envs: usize,
        first: u64,
        schedule: Schedule,
        explore: Vec<ChaCha8Rng>,
    ) -> Self {
        let (w, rows) = (sim.inputs(), envs * followers);
        Explorer {
            core,
            schedule,
            followers,
            width: w,
            first,
            action_bound: sim.mdp.action_bound(),
            explore,
            z64: vec![0.0; w * rows],
            z32: vec![0.0; w * rows],
            input: vec![0.0; w * rows],
            mu: vec![0.0; rows],
            actions: vec![0.0; rows],
            z_next: vec![0.0; w],
            z_next64: vec![0.0; w],
            ws: Workspace::new(),
            g_sum: 0.0,
            ended: 0,
        }
    }

    /// Mean reward per follower step of the episodes ended.
    fn mean_episode_reward(&self) -> f64 {
        self.g_sum / self.ended.max(1) as f64
    }

    /// Act(z) of every row: one batch, or one row at a time as each follower process runs
    /// its actor.
    fn act(&mut self, flights: &[Flight]) {
        let (w, f) = (self.width, self.followers);
        for (e, env) in flights.iter().enumerate() {
            for k in 0..f {
                let r = e * f + k;
                env.world().observe_into(k, &mut self.z64[w * r..w * (r + 1)]);
            }
        }
        for (d, v) in self.z32.iter_mut().zip(&self.z64) {
            *d = *v as f32;
        }
        for (z, out) in self.z32.chunks_exact(w).zip(self.input.chunks_exact_mut(w)) {
            normalise(z, out);
        }
        let actor = self.core.method().actor();
        let rows = self.mu.len();
        if f == 1 {
            actor.predict(&self.input, rows, &mut self.ws, &mut self.mu);
        } else {
            for r in 0..rows {
                actor.predict(&self.input[w * r..w * (r + 1)], 1, &mut self.ws, &mut self.mu[r..r + 1]);
            }
        }
    }
}

impl Pilot<World, RandomLeader> for Explorer<'_> {
    fn decide(&mut self, _step: u32, flights: &mut [Flight]) {
        self.act(flights);
        let (w, f) = (self.width, self.followers);
        for (e, env) in flights.iter_mut().enumerate() {
            let roll_bound = env.world().roll_bound();
            for k in 0..f {
                let r = e * f + k;
                let c = mdp::explore(self.mu[r], self.schedule.sigma, &mut self.explore[r]);
                self.actions[r] = c.action;
                env.setpoints_mut()[k] = c.setpoint(self.z64[w * r + 3], self.action_bound, roll_bound);
            }
        }
    }

    fn flown(&mut self, step: u32, e: usize, env: &Flight) -> ControlFlow<()> {
        let (w, f) = (self.width, self.followers);
        for k in 0..f {
            let r = e * f + k;
            env.world().observe_into(k, &mut self.z_next64);
            for (d, v) in self.z_next.iter_mut().zip(&self.z_next64) {
                *d = *v as f32;
            }
            let t = Transition {
                z: &self.z32[w * r..w * (r + 1)],
                action: self.actions[r],
                reward: env.world().reward(k) as f32,
                z_next: &self.z_next,
            };
            let episode = self.first + e as u64;
            let ingested = self.core.ingest(k as u32 + 1, episode, step, t, &self.schedule);
            // The core was built for this configuration's width.
            if let Some(g) = ingested.expect("the trainer flies its configuration's observations").episode_end {
                (self.g_sum, self.ended) = (self.g_sum + g, self.ended + 1);
            }
        }
        ControlFlow::Continue(())
    }
}
