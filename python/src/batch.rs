//! B independent worlds of N followers each, stepped in one call: the engine under
//! `FlockEnv` (B = 1, N = 1), `FlockVectorEnv` (B worlds of one follower) and the
//! PettingZoo env (one world of N). Each world flies the episodes of `flock rollout`:
//! seed s, episodes 0, 1, 2, ... (train family), or test seeds s, s + 1, ... (test family),
//! with the paper's random leader, so a Python rollout and `flock rollout` give the same bits.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use simulator::{EpisodeId, Family, RandomLeader, SimConfig, Start, World, mdp};
use std::path::PathBuf;

/// What every world of a batch shares.
struct Setup {
    cfg: SimConfig,
    followers: usize,
    family: Family,
    start: Start,
    inputs: usize,
    autoreset: bool,
}

impl Setup {
    /// The `episode`-th episode of run seed `seed`, as `flock rollout` numbers them.
    fn episode_id(&self, seed: u64, episode: u64) -> Result<EpisodeId, String> {
        match self.family {
            Family::Train => Ok(EpisodeId::train(seed, episode)),
            Family::Test => seed
                .checked_add(episode)
                .map(EpisodeId::test)
                .ok_or_else(|| format!("test seed {seed} + episode {episode} is past 2^64 - 1")),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Never reset: no episode to step.
    Unstarted,
    Running,
    /// The episode reached N_s: the next step (autoreset) or reset starts the next one.
    Ended,
}

struct Slot {
    world: World,
    leader: RandomLeader,
    seed: u64,
    episode: u64,
    phase: Phase,
    /// Scratch: the followers' setpoints of a step.
    setpoints: Vec<f64>,
}

impl Slot {
    fn new(setup: &Setup, seed: u64, episode: u64) -> Result<Slot, String> {
        let id = setup.episode_id(seed, episode)?;
        Ok(Slot {
            world: World::new(&setup.cfg, setup.followers, id, setup.start),
            leader: RandomLeader::new(&setup.cfg, id),
            seed,
            episode,
            phase: Phase::Running,
            setpoints: vec![0.0; setup.followers],
        })
    }

    fn observe(&self, setup: &Setup, obs: &mut [f64]) {
        for (f, z) in obs.chunks_exact_mut(setup.inputs).enumerate() {
            self.world.observe_into(f, z);
        }
    }

    /// Eq. 3 and Eq. 4 for actions `a` in [-1, 1]: a_r = a x the action bound, r =
    /// clamp(phi + a_r), as `flock rollout` flies a policy file's actor.
    fn set_setpoints(&mut self, setup: &Setup, a: &[f64]) {
        let (bound, roll_bound) = (setup.cfg.mdp.action_bound(), setup.cfg.mdp.roll_bound());
        for (f, (sp, &a)) in self.setpoints.iter_mut().zip(a).enumerate() {
            *sp = mdp::roll_setpoint(self.world.follower(f).phi, a * bound, roll_bound);
        }
    }

    /// The outputs of a step: after the period flown (`flew`), rewards, observations and
    /// whether N_s is reached; after an autoreset, the new episode's first observation
    /// and reward 0.
    fn finish_step(&mut self, setup: &Setup, flew: bool, out: Row<'_>) {
        self.observe(setup, out.obs);
        *out.reset = !flew;
        if !flew {
            out.reward.fill(0.0);
            out.g.fill(0.0);
            *out.truncated = false;
            return;
        }
        let params = setup.cfg.mdp.reward_params();
        for (f, z) in out.obs.chunks_exact(setup.inputs).enumerate() {
            // Eq. 5 from the z just observed (what `World::station_reward` computes); in
            // one plane the reward also carries the separation term.
            let z6: &simulator::Observation = z[..6].try_into().expect("an observation starts with z1..z6");
            out.g[f] = mdp::reward(z6, &params);
            out.reward[f] = if setup.cfg.flock.same_altitude { self.world.reward(f) } else { out.g[f] };
        }
        *out.truncated = self.world.is_done();
        if self.world.is_done() {
            self.phase = Phase::Ended;
        }
    }
}

/// One world's share of a step's outputs.
struct Row<'a> {
    obs: &'a mut [f64],
    reward: &'a mut [f64],
    g: &'a mut [f64],
    truncated: &'a mut bool,
    reset: &'a mut bool,
}

/// A step's outputs for the whole batch, in the layout handed to numpy.
struct Outputs {
    obs: Vec<f64>,
    reward: Vec<f64>,
    g: Vec<f64>,
    truncated: Vec<bool>,
    reset: Vec<bool>,
}

/// Steps a chunk of worlds: those that start their next episode (autoreset) do so, the
/// others fly their period together (`World::step_together`: their UAVs share SIMD lanes,
/// with the bits each world's own step gives), then every output is written.
fn step_chunk(setup: &Setup, slots: &mut [Slot], actions: &[f64], o: ChunkOut<'_>) -> Result<(), String> {
    let (n, k) = (setup.followers, setup.inputs);
    let mut flying = Vec::with_capacity(slots.len());
    for (slot, a) in slots.iter_mut().zip(actions.chunks_exact(n)) {
        if slot.phase == Phase::Ended {
            // Autoreset NEXT_STEP: this step starts the next episode; its reward is 0.
            let next = slot.episode.checked_add(1).ok_or("episode counter past 2^64 - 1")?;
            *slot = Slot::new(setup, slot.seed, next)?;
            flying.push(false);
        } else {
            slot.set_setpoints(setup, a);
            flying.push(true);
        }
    }
    {
        let (mut worlds, mut leaders, mut setpoints) = (Vec::new(), Vec::new(), Vec::new());
        for (Slot { world, leader, setpoints: sp, .. }, _) in slots.iter_mut().zip(&flying).filter(|(_, f)| **f) {
            worlds.push(world);
            leaders.push(leader as &mut dyn simulator::LeaderPolicy);
            setpoints.push(sp.as_slice());
        }
        World::step_together(&mut worlds, &setpoints, &mut leaders);
    }
    let rows = o.obs.chunks_exact_mut(n * k).zip(o.reward.chunks_exact_mut(n)).zip(o.g.chunks_exact_mut(n));
    let flags = o.truncated.iter_mut().zip(o.reset.iter_mut());
    for (((slot, &flew), ((obs, reward), g)), (truncated, reset)) in slots.iter_mut().zip(&flying).zip(rows).zip(flags)
    {
        slot.finish_step(setup, flew, Row { obs, reward, g, truncated, reset });
    }
    Ok(())
}

struct ChunkOut<'a> {
    obs: &'a mut [f64],
    reward: &'a mut [f64],
    g: &'a mut [f64],
    truncated: &'a mut [bool],
    reset: &'a mut [bool],
}

/// B worlds of N followers, stepped together.
#[pyclass(module = "flock_rl._native")]
pub struct Batch {
    setup: Setup,
    slots: Vec<Slot>,
    threads: usize,
    /// For two threads: the learner's helper thread (nn::PairWorker), which stays awake
    /// between back-to-back steps instead of a thread started per call.
    pair: Option<nn::PairWorker>,
}

fn parse_family(s: &str) -> PyResult<Family> {
    match s {
        "train" => Ok(Family::Train),
        "test" => Ok(Family::Test),
        _ => Err(PyValueError::new_err(format!("family must be \"train\" or \"test\", not {s:?}"))),
    }
}

fn parse_start(s: &str) -> PyResult<Start> {
    match s {
        "random" => Ok(Start::Random),
        "at-leader" => Ok(Start::AtLeader),
        _ => Err(PyValueError::new_err(format!("start must be \"random\" or \"at-leader\", not {s:?}"))),
    }
}

#[pymethods]
impl Batch {
    #[new]
    #[pyo3(signature = (num_worlds=1, followers=1, family="train", start="random", config=None, overrides=None, autoreset=false, threads=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_worlds: usize,
        followers: usize,
        family: &str,
        start: &str,
        config: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
        autoreset: bool,
        threads: usize,
    ) -> PyResult<Batch> {
        if num_worlds == 0 || num_worlds > 1 << 20 {
            return Err(PyValueError::new_err(format!("num_worlds must be in 1..=1048576, not {num_worlds}")));
        }
        if followers == 0 || followers > 100_000 {
            return Err(PyValueError::new_err(format!("followers must be in 1..=100000, not {followers}")));
        }
        if threads == 0 || threads > 256 {
            return Err(PyValueError::new_err(format!("threads must be in 1..=256, not {threads}")));
        }
        let cfg = crate::config::load(config, overrides)?;
        let inputs = cfg.inputs();
        let setup =
            Setup { cfg, followers, family: parse_family(family)?, start: parse_start(start)?, inputs, autoreset };
        let mut slots = Vec::with_capacity(num_worlds);
        for _ in 0..num_worlds {
            let mut s = Slot::new(&setup, 0, 0).map_err(PyValueError::new_err)?;
            s.phase = Phase::Unstarted;
            slots.push(s);
        }
        let pair = (threads == 2 && num_worlds > 1).then(nn::PairWorker::new);
        Ok(Batch { setup, slots, threads, pair })
    }

    #[getter]
    fn num_worlds(&self) -> usize {
        self.slots.len()
    }

    #[getter]
    fn followers(&self) -> usize {
        self.setup.followers
    }

    /// Values per follower observation: 6 (Eq. 2's z), or 6 + 5 k in one plane.
    #[getter]
    fn inputs(&self) -> usize {
        self.setup.inputs
    }

    /// N_s: control steps per episode of this family.
    #[getter]
    fn episode_steps(&self) -> u32 {
        match self.setup.family {
            Family::Train => self.setup.cfg.episode.train_steps,
            Family::Test => self.setup.cfg.episode.test_steps,
        }
    }

    #[getter]
    fn same_altitude(&self) -> bool {
        self.setup.cfg.flock.same_altitude
    }

    #[getter]
    fn control_period_s(&self) -> f64 {
        self.setup.cfg.uav.control_period_s
    }

    /// The band of Eq. 5 (m).
    #[getter]
    fn band_m(&self) -> (f64, f64) {
        (self.setup.cfg.mdp.d1_m, self.setup.cfg.mdp.d2_m)
    }

    /// The observation's bounds, (low, high): z1, z2 within 10^6 m (past any reach of an
    /// episode), angles within +-pi, z6 within +-r_bd (Eq. 4 clamps it); in one plane each
    /// slot's flag in [0, 1], offsets within R_sense / 100, angles / pi within +-1.
    fn observation_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        use std::f64::consts::PI;
        let c = &self.setup.cfg;
        let r_bd = c.mdp.roll_bound();
        let mut high = vec![1e6, 1e6, PI, PI, PI, r_bd];
        let mut low: Vec<f64> = high.iter().map(|v| -v).collect();
        if c.flock.same_altitude {
            let r = c.flock.r_sense_m / 100.0;
            for _ in 0..c.flock.neighbours {
                low.extend([0.0, -r, -r, -1.0, -1.0]);
                high.extend([1.0, r, r, 1.0, 1.0]);
            }
        }
        debug_assert_eq!(low.len(), self.setup.inputs);
        (low, high)
    }

    /// Every key of the configuration flown, as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.setup.cfg.to_toml()
    }

    /// What flock writes into a policy file about the environment it was trained in (the
    /// keys `flock eval` and `flock fly` check against theirs).
    fn policy_metadata(&self) -> Vec<(&'static str, String)> {
        follower::environment_metadata(&self.setup.cfg)
    }

    /// Starts an episode in every world: episode 0 of run seed `seeds[i]`, or (without
    /// seeds) each world's next episode. Returns the observations, (B, N, inputs).
    #[pyo3(signature = (seeds=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Option<Vec<u64>>) -> PyResult<Bound<'py, PyAny>> {
        if let Some(s) = &seeds
            && s.len() != self.slots.len()
        {
            return Err(PyValueError::new_err(format!("{} seeds for {} worlds", s.len(), self.slots.len())));
        }
        for i in 0..self.slots.len() {
            self.reset_slot(i, seeds.as_ref().map(|s| s[i]))?;
        }
        let (b, n, k) = (self.slots.len(), self.setup.followers, self.setup.inputs);
        let mut obs = vec![0.0; b * n * k];
        for (slot, o) in self.slots.iter().zip(obs.chunks_exact_mut(n * k)) {
            slot.observe(&self.setup, o);
        }
        Ok(PyArray1::from_vec(py, obs).reshape([b, n, k])?.into_any())
    }

    /// Starts world `index`'s episode 0 of `seed`, or its next episode; returns its
    /// observations, (N, inputs).
    #[pyo3(signature = (index, seed=None))]
    fn reset_one<'py>(&mut self, py: Python<'py>, index: usize, seed: Option<u64>) -> PyResult<Bound<'py, PyAny>> {
        if index >= self.slots.len() {
            return Err(PyValueError::new_err(format!("no world {index} in a batch of {}", self.slots.len())));
        }
        self.reset_slot(index, seed)?;
        let (n, k) = (self.setup.followers, self.setup.inputs);
        let mut obs = vec![0.0; n * k];
        self.slots[index].observe(&self.setup, &mut obs);
        Ok(PyArray1::from_vec(py, obs).reshape([n, k])?.into_any())
    }

    /// One control step of every world. `actions` is (B, N) in [-1, 1]. Returns
    /// (observations (B, N, inputs), rewards (B, N), g (B, N): Eq. 5 alone, truncated (B,),
    /// reset (B,): the worlds whose step started their next episode, autoreset only).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (b, n, k) = (self.slots.len(), self.setup.followers, self.setup.inputs);
        if actions.shape() != [b, n] {
            return Err(PyValueError::new_err(format!(
                "actions of shape {:?}: this batch needs ({b}, {n}), one per world and follower",
                actions.shape()
            )));
        }
        let a: Vec<f64> = actions.as_array().iter().copied().collect();
        if let Some((i, v)) = a.iter().enumerate().find(|(_, v)| !(-1.0..=1.0).contains(*v)) {
            return Err(PyValueError::new_err(format!(
                "action {v} (world {}, follower {}) is outside the action space [-1, 1]",
                i / n,
                i % n
            )));
        }
        for (i, s) in self.slots.iter().enumerate() {
            match s.phase {
                Phase::Unstarted => {
                    return Err(PyRuntimeError::new_err(format!("world {i} was never reset: call reset() first")));
                }
                Phase::Ended if !self.setup.autoreset => {
                    return Err(PyRuntimeError::new_err(format!(
                        "world {i}'s episode ended (truncated at N_s): call reset() before stepping again"
                    )));
                }
                _ => {}
            }
        }
        let mut o = Outputs {
            obs: vec![0.0; b * n * k],
            reward: vec![0.0; b * n],
            g: vec![0.0; b * n],
            truncated: vec![false; b],
            reset: vec![false; b],
        };
        let (setup, slots, threads, pair) = (&self.setup, &mut self.slots, self.threads.min(b), self.pair.as_ref());
        let result = py.detach(|| step_all(setup, slots, &a, &mut o, threads, pair));
        result.map_err(PyRuntimeError::new_err)?;
        Ok((
            PyArray1::from_vec(py, o.obs).reshape([b, n, k])?.into_any(),
            PyArray1::from_vec(py, o.reward).reshape([b, n])?.into_any(),
            PyArray1::from_vec(py, o.g).reshape([b, n])?.into_any(),
            PyArray1::from_vec(py, o.truncated).into_any(),
            PyArray1::from_vec(py, o.reset).into_any(),
        ))
    }

    /// Every UAV's (x, y, psi, phi) now, (B, N + 1, 4), the leader first (m, rad).
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (b, u) = (self.slots.len(), self.setup.followers + 1);
        let mut out = Vec::with_capacity(b * u * 4);
        for s in &self.slots {
            for id in 0..u {
                let st = s.world.uav(id);
                out.extend([st.x, st.y, st.psi, st.phi]);
            }
        }
        Ok(PyArray1::from_vec(py, out).reshape([b, u, 4])?.into_any())
    }

    /// Each world's (run seed, episode) now.
    fn episodes(&self) -> Vec<(u64, u64)> {
        self.slots.iter().map(|s| (s.seed, s.episode)).collect()
    }

    /// World `index`'s separation figures so far this episode, in one plane: collisions
    /// (pair-substeps under d_col), follower-substeps in a loss of separation (under
    /// d_safe), follower-substeps checked, and the smallest pair distance (m). None in
    /// SPEC.md's model.
    fn separation(&self, index: usize) -> PyResult<Option<(u64, u64, u64, f64)>> {
        let s = self.slots.get(index).ok_or_else(|| PyValueError::new_err(format!("no world {index}")))?;
        Ok(s.world
            .separation_stats()
            .map(|t| (t.collisions, t.los_follower_substeps, t.follower_substeps, t.min_separation)))
    }
}

impl Batch {
    fn reset_slot(&mut self, i: usize, seed: Option<u64>) -> PyResult<()> {
        let s = &self.slots[i];
        let (seed, episode) = match (seed, s.phase) {
            (Some(seed), _) => (seed, 0),
            (None, Phase::Unstarted) => (s.seed, 0),
            (None, _) => (
                s.seed,
                s.episode.checked_add(1).ok_or_else(|| PyValueError::new_err("episode counter past 2^64 - 1"))?,
            ),
        };
        self.slots[i] = Slot::new(&self.setup, seed, episode).map_err(PyValueError::new_err)?;
        Ok(())
    }
}

/// Steps every world, split over `threads` (each world is independent: the bits do not
/// depend on the split).
fn step_all(
    setup: &Setup,
    slots: &mut [Slot],
    a: &[f64],
    o: &mut Outputs,
    threads: usize,
    pair: Option<&nn::PairWorker>,
) -> Result<(), String> {
    let (n, k) = (setup.followers, setup.inputs);
    let per = slots.len().div_ceil(threads.max(1));
    if threads <= 1 {
        let out = ChunkOut {
            obs: &mut o.obs,
            reward: &mut o.reward,
            g: &mut o.g,
            truncated: &mut o.truncated,
            reset: &mut o.reset,
        };
        return step_chunk(setup, slots, a, out);
    }
    if let (2, Some(pair)) = (threads, pair) {
        let (s1, s2) = slots.split_at_mut(per);
        let (a1, a2) = a.split_at(per * n);
        let (obs1, obs2) = o.obs.split_at_mut(per * n * k);
        let (r1, r2) = o.reward.split_at_mut(per * n);
        let (g1, g2) = o.g.split_at_mut(per * n);
        let (t1, t2) = o.truncated.split_at_mut(per);
        let (x1, x2) = o.reset.split_at_mut(per);
        let (second, first) = pair.join(
            || step_chunk(setup, s2, a2, ChunkOut { obs: obs2, reward: r2, g: g2, truncated: t2, reset: x2 }),
            || step_chunk(setup, s1, a1, ChunkOut { obs: obs1, reward: r1, g: g1, truncated: t1, reset: x1 }),
        );
        return first.and(second);
    }
    std::thread::scope(|scope| {
        let chunks = slots
            .chunks_mut(per)
            .zip(a.chunks(per * n))
            .zip(o.obs.chunks_mut(per * n * k))
            .zip(o.reward.chunks_mut(per * n))
            .zip(o.g.chunks_mut(per * n))
            .zip(o.truncated.chunks_mut(per))
            .zip(o.reset.chunks_mut(per));
        let mut chunks = chunks.map(|((((((slots, a), obs), reward), g), truncated), reset)| {
            move || step_chunk(setup, slots, a, ChunkOut { obs, reward, g, truncated, reset })
        });
        // The calling thread steps the first chunk itself: one thread fewer to start.
        let mut mine = chunks.next().expect("at least one world");
        let handles: Vec<_> = chunks.map(|job| scope.spawn(job)).collect();
        let first = mine();
        handles.into_iter().try_fold((), |(), h| h.join().map_err(|_| "a stepping thread panicked".to_string())?)?;
        first
    })
}
