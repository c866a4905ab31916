//! The in-process trainer: the simulator and one method in one process, with any number of
//! parallel environments (one leader and one follower each, as in the paper's training).
//!
//! Episodes are handed out in rounds: a round starts `envs` episodes with consecutive
//! indices, flies them in lockstep (they all last N_s steps) and feeds every transition to
//! the method in environment order, each followed by the updates the replay ratio owes
//! (Algorithm 1, line 13). Every random draw of an episode comes from that episode's own
//! streams, so a run is a pure function of its seed and settings, and a checkpoint taken
//! between rounds resumes bit-identically.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{self, BuildError, Method, MethodKind, MethodMetrics};
use crate::nets::INPUT_SCALE;
use crate::schedule::Schedule;
use nn::{PolicyFile, Workspace};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use replay::Transition;
use simulator::{EpisodeId, Purpose, RandomLeader, SimConfig, Start, World, mdp};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    pub method: MethodKind,
    /// Total training episodes.
    pub episodes: u64,
    /// Environments flown in lockstep.
    pub envs: usize,
    /// Run seed.
    pub seed: u64,
}

/// One point of the training curve (the paper's Figure 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// Episodes completed at the end of the block.
    pub episodes: u64,
    /// G_Ave over the block (Eq. 15 with N_e = block size, exploration on).
    pub g_ave: f64,
    /// Learner updates so far.
    pub updates: u64,
}

/// A snapshot for progress reports.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub episodes_done: u64,
    pub episodes_total: u64,
    pub transitions: u64,
    /// Mean reward per step of the latest round's episodes.
    pub last_round_g: f64,
    pub schedule: Schedule,
    pub metrics: MethodMetrics,
    pub elapsed_s: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("invalid training options: {0}")]
    Options(String),
    #[error(transparent)]
    Policy(#[from] nn::NnError),
}

/// Episodes per point of the training curve (N_e = 100 in the paper).
pub const CURVE_BLOCK: u64 = 100;

pub struct Trainer {
    sim: SimConfig,
    learn: LearnerConfig,
    opts: TrainOptions,
    method: Box<dyn Method>,
    episodes_done: u64,
    transitions: u64,
    update_credit: f64,
    curve: Vec<CurvePoint>,
    /// Per-episode mean rewards of the block in progress.
    block: Vec<f64>,
    ws: Workspace,
    started: Instant,
    elapsed_before: f64,
}

/// One environment of a round.
struct Env {
    world: World,
    leader: RandomLeader,
    explore: ChaCha8Rng,
    reward_sum: f64,
}

impl Trainer {
    pub fn new(sim: SimConfig, learn: LearnerConfig, opts: TrainOptions) -> Result<Self, TrainError> {
        sim.validate().map_err(|e| TrainError::Options(e.to_string()))?;
        if opts.envs == 0 || opts.envs > 4096 {
            return Err(TrainError::Options(format!("envs = {} must be between 1 and 4096", opts.envs)));
        }
        if opts.episodes == 0 {
            return Err(TrainError::Options("episodes must be >= 1".into()));
        }
        let method = method::build(opts.method, &learn, sim.mdp.gamma, opts.seed)?;
        Ok(Trainer {
            sim,
            learn,
            opts,
            method,
            episodes_done: 0,
            transitions: 0,
            update_credit: 0.0,
            curve: Vec::new(),
            block: Vec::new(),
            ws: Workspace::new(),
            started: Instant::now(),
            elapsed_before: 0.0,
        })
    }

    pub fn options(&self) -> &TrainOptions {
        &self.opts
    }

    pub fn method(&self) -> &dyn Method {
        self.method.as_ref()
    }

    /// The method, to drive updates directly (benchmarks, tools).
    pub fn method_mut(&mut self) -> &mut dyn Method {
        self.method.as_mut()
    }

    pub fn episodes_done(&self) -> u64 {
        self.episodes_done
    }

    pub fn is_done(&self) -> bool {
        self.episodes_done >= self.opts.episodes
    }

    pub fn curve(&self) -> &[CurvePoint] {
        &self.curve
    }

    pub fn schedule(&self) -> Schedule {
        Schedule::at(&self.learn, self.episodes_done, self.transitions)
    }

    /// Trains until the budget is spent, reporting after every round.
    pub fn run(&mut self, progress: &mut dyn FnMut(&Progress)) {
        self.run_until(self.opts.episodes, progress);
    }

    /// Trains until `episodes` episodes are done (at most the budget), in whole rounds.
    pub fn run_until(&mut self, episodes: u64, progress: &mut dyn FnMut(&Progress)) {
        let stop = episodes.min(self.opts.episodes);
        while self.episodes_done < stop {
            let n = (self.opts.envs as u64).min(stop - self.episodes_done);
            let g = self.round(n as usize);
            progress(&Progress {
                episodes_done: self.episodes_done,
                episodes_total: self.opts.episodes,
                transitions: self.transitions,
                last_round_g: g,
                schedule: self.schedule(),
                metrics: self.method.metrics(),
                elapsed_s: self.elapsed_before + self.started.elapsed().as_secs_f64(),
            });
        }
    }

    /// Flies episodes episodes_done .. episodes_done + n; returns their mean reward per step.
    fn round(&mut self, n: usize) -> f64 {
        let s = self.schedule();
        let action_bound = self.sim.mdp.action_bound_deg.to_radians();
        let mut envs: Vec<Env> = (0..n)
            .map(|k| {
                let ep = EpisodeId::train(self.opts.seed, self.episodes_done + k as u64);
                Env {
                    world: World::new(&self.sim, 1, ep, Start::Random),
                    leader: RandomLeader::new(&self.sim, ep),
                    explore: ep.stream(1, Purpose::Exploration),
                    reward_sum: 0.0,
                }
            })
            .collect();
        let steps = envs[0].world.episode_steps();
        let mut input = vec![0.0f32; 6 * n];
        let mut mu = vec![0.0f32; n];
        let mut zs = Vec::with_capacity(n);
        for _ in 0..steps {
            // Act(z) for every environment in one batch.
            zs.clear();
            zs.extend(envs.iter().map(|env| env.world.observe(0)));
            for (e, z) in zs.iter().enumerate() {
                for i in 0..6 {
                    input[6 * e + i] = z[i] as f32 * INPUT_SCALE[i];
                }
            }
            self.method.actor().predict(&input, n, &mut self.ws, &mut mu);
            for (e, env) in envs.iter_mut().enumerate() {
                let z = zs[e];
                // Eq. 9: Gaussian exploration around Act(z), clipped to the action range.
                let noise: f64 = env.explore.sample(StandardNormal);
                let a = (mu[e] as f64 + s.sigma * noise).clamp(-1.0, 1.0) as f32;
                // Eq. 4 from the roll command a_r = a x 15 deg.
                let r = mdp::roll_setpoint(z[3], a as f64 * action_bound, env.world.roll_bound());
                env.world.step(&[r], &mut env.leader);
                let g = env.world.reward(0);
                env.reward_sum += g;
                let t = Transition {
                    z: z.map(|v| v as f32),
                    action: a,
                    reward: g as f32,
                    z_next: env.world.observe(0).map(|v| v as f32),
                };
                self.method.insert(&t, &s);
                self.transitions += 1;
                self.update_credit += self.learn.replay_ratio;
                while self.update_credit >= 1.0 {
                    self.update_credit -= 1.0;
                    self.method.update(&s);
                }
            }
        }
        let means: Vec<f64> = envs.iter().map(|e| e.reward_sum / steps as f64).collect();
        for m in &means {
            self.block.push(*m);
            self.episodes_done += 1;
            if self.episodes_done.is_multiple_of(CURVE_BLOCK) {
                self.close_block();
            }
        }
        if self.episodes_done == self.opts.episodes && !self.block.is_empty() {
            self.close_block();
        }
        means.iter().sum::<f64>() / n as f64
    }

    fn close_block(&mut self) {
        let g_ave = self.block.iter().sum::<f64>() / self.block.len() as f64;
        self.curve.push(CurvePoint { episodes: self.episodes_done, g_ave, updates: self.method.metrics().updates });
        self.block.clear();
    }

    /// The trained actor as a policy file.
    pub fn policy(&self) -> Result<PolicyFile, TrainError> {
        Ok(policy_file(self.method.as_ref(), &self.sim, self.opts.seed, self.episodes_done))
    }

    /// Everything needed to resume, written atomically. Call between rounds (any time
    /// `run_until` has returned).
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut ck = Checkpoint::new();
        ck.put_meta("method", self.opts.method.name());
        ck.put_meta("seed", self.opts.seed);
        ck.put_meta("envs", self.opts.envs);
        ck.put_meta("episodes_total", self.opts.episodes);
        ck.put_meta("sim_config", self.sim.to_toml());
        ck.put_meta("learner_config", toml::to_string(&self.learn).expect("a LearnerConfig always serialises"));
        ck.put_u64("trainer.counters", &[self.episodes_done, self.transitions]);
        ck.put_f64("trainer.update_credit", &[self.update_credit]);
        ck.put_f64("trainer.elapsed_s", &[self.elapsed_before + self.started.elapsed().as_secs_f64()]);
        ck.put_f64("trainer.block", &self.block);
        ck.put_u64("curve.episodes", &self.curve.iter().map(|c| c.episodes).collect::<Vec<_>>());
        ck.put_u64("curve.updates", &self.curve.iter().map(|c| c.updates).collect::<Vec<_>>());
        ck.put_f64("curve.g_ave", &self.curve.iter().map(|c| c.g_ave).collect::<Vec<_>>());
        self.method.save(&mut ck);
        Ok(ck.save(path)?)
    }

    /// Rebuilds a trainer from a checkpoint; `episodes` may extend the budget.
    pub fn resume(path: &Path, episodes: Option<u64>) -> Result<Self, TrainError> {
        let ck = Checkpoint::load(path)?;
        let bad = |name: &str, message: String| CheckpointError::Invalid { name: name.into(), message };
        let method: MethodKind =
            ck.meta("method")?.parse().map_err(|e: method::UnknownMethod| bad("method", e.to_string()))?;
        let sim = SimConfig::from_toml_str(ck.meta("sim_config")?).map_err(|e| bad("sim_config", e.to_string()))?;
        let learn: LearnerConfig =
            toml::from_str(ck.meta("learner_config")?).map_err(|e| bad("learner_config", e.to_string()))?;
        let opts = TrainOptions {
            method,
            episodes: episodes.unwrap_or(ck.meta_parse("episodes_total")?),
            envs: ck.meta_parse("envs")?,
            seed: ck.meta_parse("seed")?,
        };
        let mut t = Trainer::new(sim, learn, opts)?;
        t.method.load(&ck)?;
        match ck.u64("trainer.counters")? {
            [e, tr] => (t.episodes_done, t.transitions) = (*e, *tr),
            _ => return Err(bad("trainer.counters", "expected 2 values".into()).into()),
        }
        t.update_credit = ck.f64("trainer.update_credit")?.first().copied().unwrap_or(0.0);
        t.elapsed_before = ck.f64("trainer.elapsed_s")?.first().copied().unwrap_or(0.0);
        t.block = ck.f64("trainer.block")?.to_vec();
        let (eps, ups, gs) = (ck.u64("curve.episodes")?, ck.u64("curve.updates")?, ck.f64("curve.g_ave")?);
        if eps.len() != gs.len() || ups.len() != gs.len() {
            return Err(bad("curve", "columns of different lengths".into()).into());
        }
        t.curve = (0..gs.len()).map(|i| CurvePoint { episodes: eps[i], g_ave: gs[i], updates: ups[i] }).collect();
        if t.episodes_done > t.opts.episodes {
            return Err(TrainError::Options(format!(
                "the checkpoint has {} episodes done, more than the budget of {}",
                t.episodes_done, t.opts.episodes
            )));
        }
        Ok(t)
    }
}

/// A method's actor as a policy file, with the normalisation and the settings that matter
/// to whoever flies it.
pub fn policy_file(method: &dyn Method, sim: &SimConfig, seed: u64, episodes: u64) -> PolicyFile {
    let mut metadata = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        metadata.insert(k.to_string(), v);
    };
    put("method", method.kind().name().into());
    put("seed", seed.to_string());
    put("episodes", episodes.to_string());
    put("updates", method.metrics().updates.to_string());
    put("action_bound_deg", sim.mdp.action_bound_deg.to_string());
    put("roll_bound_deg", sim.mdp.roll_bound_deg.to_string());
    put("d1_m", sim.mdp.d1_m.to_string());
    put("d2_m", sim.mdp.d2_m.to_string());
    put("control_period_s", sim.uav.control_period_s.to_string());
    put("airspeed_mean_m_s", sim.disturbance.airspeed_mean_m_s.to_string());
    put("sim_config_toml", sim.to_toml());
    PolicyFile { mlp: method.actor().clone(), input_scale: INPUT_SCALE.to_vec(), metadata }
}
