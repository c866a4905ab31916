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

pub struct Trainer {
    sim: SimConfig,
    learn: LearnerConfig,
    opts: TrainOptions,
    method: Box<dyn Method>,
    episodes_done: u64,
    transitions: u64,
    update_credit: f64,
    curve: Curve,
    ws: Workspace,
    started: Instant,
    elapsed_before: f64,
}

/// One environment of a round.
struct Env {
    world: World,
    leader: RandomLeader,
    /// Exploration stream per follower.
    explore: Vec<ChaCha8Rng>,
    /// Reward sum per follower.
    reward_sum: Vec<f64>,
}

impl Trainer {
    pub fn new(sim: SimConfig, learn: LearnerConfig, opts: TrainOptions) -> Result<Self, TrainError> {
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
        let method = method::build(opts.method, &learn, sim.mdp.gamma, opts.seed)?;
        Ok(Trainer {
            sim,
            learn,
            opts,
            method,
            episodes_done: 0,
            transitions: 0,
            update_credit: 0.0,
            curve: Curve::default(),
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

    /// Seconds of training so far, across every resume.
    pub fn elapsed_seconds(&self) -> f64 {
        self.elapsed_before + self.started.elapsed().as_secs_f64()
    }

    pub fn episodes_done(&self) -> u64 {
        self.episodes_done
    }

    pub fn is_done(&self) -> bool {
        self.episodes_done >= self.opts.episodes
    }

    pub fn curve(&self) -> &Curve {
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
        let per_env = self.opts.followers as u64;
        while self.episodes_done < stop {
            let n = (self.opts.envs as u64).min((stop - self.episodes_done).div_ceil(per_env));
            let g = self.round(n as usize);
            progress(&Progress {
                episodes_done: self.episodes_done,
                episodes_total: self.opts.episodes,
                transitions: self.transitions,
                last_round_g: g,
                schedule: self.schedule(),
                metrics: self.method.metrics(),
                elapsed_s: self.elapsed_seconds(),
            });
        }
    }

    /// Flies n environments (world episodes episodes_done / followers ..); returns the
    /// mean reward per follower step.
    fn round(&mut self, n: usize) -> f64 {
        let s = self.schedule();
        let action_bound = self.sim.mdp.action_bound_deg.to_radians();
        let f = self.opts.followers;
        let first = self.episodes_done / f as u64;
        let mut envs: Vec<Env> = (0..n)
            .map(|k| {
                let ep = EpisodeId::train(self.opts.seed, first + k as u64);
                Env {
                    world: World::new(&self.sim, f, ep, Start::Random),
                    leader: RandomLeader::new(&self.sim, ep),
                    explore: (1..=f as u32).map(|id| ep.stream(id, Purpose::Exploration)).collect(),
                    reward_sum: vec![0.0; f],
                }
            })
            .collect();
        let steps = envs[0].world.episode_steps();
        let rows = n * f;
        let mut input = vec![0.0f32; 6 * rows];
        let mut mu = vec![0.0f32; rows];
        let mut zs = Vec::with_capacity(rows);
        let mut setpoints = vec![0.0f64; f];
        for _ in 0..steps {
            // Act(z) for every follower of every environment.
            zs.clear();
            zs.extend(envs.iter().flat_map(|env| (0..f).map(|k| env.world.observe(k))));
            for (r, z) in zs.iter().enumerate() {
                for i in 0..6 {
                    input[6 * r + i] = z[i] as f32 * INPUT_SCALE[i];
                }
            }
            if f == 1 {
                self.method.actor().predict(&input, rows, &mut self.ws, &mut mu);
            } else {
                // One row at a time, as each follower process runs its actor.
                for r in 0..rows {
                    self.method.actor().predict(&input[6 * r..6 * r + 6], 1, &mut self.ws, &mut mu[r..r + 1]);
                }
            }
            for (e, env) in envs.iter_mut().enumerate() {
                let mut actions = [0.0f32; 256];
                for k in 0..f {
                    let z = zs[e * f + k];
                    // Eq. 9: Gaussian exploration around Act(z), clipped to the action range.
                    let noise: f64 = env.explore[k].sample(StandardNormal);
                    let a = (mu[e * f + k] as f64 + s.sigma * noise).clamp(-1.0, 1.0) as f32;
                    actions[k] = a;
                    // Eq. 4 from the roll command a_r = a x 15 deg.
                    setpoints[k] = mdp::roll_setpoint(z[3], a as f64 * action_bound, env.world.roll_bound());
                }
                env.world.step(&setpoints, &mut env.leader);
                for k in 0..f {
                    let z_next = env.world.observe(k);
                    let g = env.world.reward(k);
                    env.reward_sum[k] += g;
                    let t = Transition {
                        z: zs[e * f + k].map(|v| v as f32),
                        action: actions[k],
                        reward: g as f32,
                        z_next: z_next.map(|v| v as f32),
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
        }
        let means: Vec<f64> = envs.iter().flat_map(|e| e.reward_sum.iter().map(|r| r / steps as f64)).collect();
        let updates = self.method.metrics().updates;
        for m in &means {
            self.curve.push(*m, updates);
            self.episodes_done += 1;
        }
        if self.episodes_done == self.opts.episodes {
            self.curve.close(updates);
        }
        means.iter().sum::<f64>() / means.len() as f64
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
        ck.put_meta("followers", self.opts.followers);
        ck.put_meta("episodes_total", self.opts.episodes);
        ck.put_meta("sim_config", self.sim.to_toml());
        ck.put_meta("learner_config", toml::to_string(&self.learn).expect("a LearnerConfig always serialises"));
        ck.put_u64("trainer.counters", &[self.episodes_done, self.transitions]);
        ck.put_f64("trainer.update_credit", &[self.update_credit]);
        ck.put_f64("trainer.elapsed_s", &[self.elapsed_seconds()]);
        self.curve.save(&mut ck);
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
            followers: if ck.has_meta("followers") { ck.meta_parse("followers")? } else { 1 },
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
        t.curve = Curve::load(&ck, t.episodes_done)?;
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
