//! One leader and N followers flying one episode: the environment of Algorithm 1.
//!
//! A control step (Algorithm 1, lines 5-12) is, in this order:
//! 1. every follower observes z ([`World::observe`]) and chooses its setpoint r_f;
//! 2. [`World::advance`] draws each UAV's disturbances for the period and flies it
//!    with r_f (followers) and the leader's current setpoint r_l;
//! 3. the reward g of each follower comes from the state reached ([`World::reward`]);
//! 4. the leader chooses its next setpoint r_l' from its new state
//!    ([`World::set_leader_setpoint`], or [`World::step`] with a [`LeaderPolicy`]),
//!    which is what z' (and the next observation) carries as z6.

use crate::angles::wrap;
use crate::config::{DisturbanceHold, SeparationTerm, SimConfig};
use crate::dynamics::{Fleet, Held, UavState};
use crate::flock::{FlockParams, Neighbourhood, SeparationCheck, SeparationStats, Uavs};
use crate::mdp::{self, Observation, RewardParams};
use crate::rng::{Family, Purpose, StreamKey};
use crate::start::Start;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// UAV id of the leader; follower k (1-based) has UAV id k.
pub const LEADER_ID: u32 = 0;

/// Which episode of which seed family a world flies: it fixes every random draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EpisodeId {
    pub family: Family,
    pub seed: u64,
    pub episode: u64,
}

impl EpisodeId {
    /// Training episode `episode` of run seed `seed`.
    pub fn train(seed: u64, episode: u64) -> Self {
        EpisodeId { family: Family::Train, seed, episode }
    }

    /// Test episode of the Table 2 protocol: test seed `seed` (0..99 there).
    pub fn test(seed: u64) -> Self {
        EpisodeId { family: Family::Test, seed, episode: 0 }
    }

    /// The stream of one purpose for one UAV in this episode.
    pub fn stream(&self, uav: u32, purpose: Purpose) -> ChaCha8Rng {
        StreamKey { family: self.family, seed: self.seed, episode: self.episode, uav, purpose }.rng()
    }
}

/// The leader's side of the environment: it picks the roll setpoint for the next period.
pub trait LeaderPolicy {
    /// The setpoint r_l for the coming period, given the leader's state and the index of
    /// the coming control step.
    fn setpoint(&mut self, leader: &UavState, step: u32) -> f64;
}

/// The paper's leader: `a_l ~ U(-15 deg, 15 deg)`, `r_l = clamp(phi_l + a_l)`
/// (Algorithm 1, lines 10-11).
#[derive(Clone)]
pub struct RandomLeader {
    rng: ChaCha8Rng,
    action_bound: f64,
    roll_bound: f64,
}

impl RandomLeader {
    pub fn new(cfg: &SimConfig, episode: EpisodeId) -> Self {
        RandomLeader {
            rng: episode.stream(LEADER_ID, Purpose::LeaderCommand),
            action_bound: cfg.mdp.action_bound(),
            roll_bound: cfg.mdp.roll_bound(),
        }
    }
}

/// A uniform draw in [lo, hi) from one f64 in [0, 1): fixed arithmetic, stable across
/// versions of `rand`.
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

impl LeaderPolicy for RandomLeader {
    fn setpoint(&mut self, leader: &UavState, _step: u32) -> f64 {
        let a_l = uniform(&mut self.rng, -self.action_bound, self.action_bound);
        mdp::roll_setpoint(leader.phi, a_l, self.roll_bound)
    }
}

/// The configuration in the units the model computes in.
#[derive(Debug, Clone)]
struct Params {
    dt: f64,
    substeps: u32,
    gravity: f64,
    airspeed_mean: f64,
    airspeed_std: f64,
    eta_x_std: f64,
    eta_y_std: f64,
    eta_psi_std: f64,
    eta_phi_std: f64,
    hold: DisturbanceHold,
    omega_n_mean: f64,
    omega_n_std: f64,
    zeta_mean: f64,
    zeta_std: f64,
    roll_bound: f64,
    reward: RewardParams,
    steps: u32,
    start_half_width: f64,
    start_heading_spread: f64,
    /// SPEC-FLOCK.md's model, when `flock.same_altitude` is on.
    flock: Option<FlockParams>,
    /// SPEC-FLOCK.md's distances, for the separation measures of any world.
    separation: FlockParams,
}

impl Params {
    fn new(cfg: &SimConfig, family: Family) -> Self {
        let d = &cfg.disturbance;
        Params {
            dt: cfg.uav.dt_s,
            substeps: cfg.substeps(),
            gravity: cfg.uav.gravity_m_s2,
            airspeed_mean: d.airspeed_mean_m_s,
            airspeed_std: d.airspeed_std_m_s,
            eta_x_std: d.eta_x_std_m_s,
            eta_y_std: d.eta_y_std_m_s,
            eta_psi_std: d.eta_psi_std_deg_s.to_radians(),
            eta_phi_std: d.eta_phi_std_deg_s.to_radians(),
            hold: d.hold,
            omega_n_mean: d.omega_n_mean_rad_s,
            omega_n_std: d.omega_n_std_rad_s,
            zeta_mean: d.zeta_mean,
            zeta_std: d.zeta_std,
            roll_bound: cfg.mdp.roll_bound(),
            reward: cfg.mdp.reward_params(),
            steps: match family {
                Family::Train => cfg.episode.train_steps,
                Family::Test => cfg.episode.test_steps,
            },
            start_half_width: cfg.episode.start_offset_half_width_m,
            start_heading_spread: cfg.episode.start_heading_spread_deg.to_radians(),
            flock: cfg.flock.same_altitude.then(|| FlockParams::new(&cfg.flock)),
            separation: FlockParams::new(&cfg.flock),
        }
    }

    /// One draw of the disturbances for one UAV. Always six standard-normal draws from
    /// `rng` in a fixed order, scaled afterwards, so that setting one sigma to zero shifts no
    /// other draw; the roll-rate disturbance eta_phi comes from its own stream `roll_rng`,
    /// and only when it is on (so SPEC.md's runs draw exactly what they drew before it).
    fn draw(&self, rng: &mut ChaCha8Rng, roll_rng: &mut ChaCha8Rng, setpoint: f64) -> Held {
        let mut n = || rng.sample::<f64, _>(StandardNormal);
        let (a, ex, ey, ep, w, z) = (n(), n(), n(), n(), n(), n());
        let eta_phi =
            if self.eta_phi_std > 0.0 { self.eta_phi_std * roll_rng.sample::<f64, _>(StandardNormal) } else { 0.0 };
        Held {
            // Floored at 10% of the mean so that g / s stays finite (a > 11-sigma event
            // at the defaults).
            airspeed: (self.airspeed_mean + self.airspeed_std * a).max(0.1 * self.airspeed_mean),
            eta_x: self.eta_x_std * ex,
            eta_y: self.eta_y_std * ey,
            eta_psi: self.eta_psi_std * ep,
            eta_phi,
            omega_n: (self.omega_n_mean + self.omega_n_std * w).max(0.1 * self.omega_n_mean),
            zeta: (self.zeta_mean + self.zeta_std * z).max(0.1 * self.zeta_mean),
            setpoint,
        }
    }
}

/// One leader (UAV 0) and `followers` followers (UAVs 1..=N) flying one episode.
#[derive(Clone)]
pub struct World {
    params: Params,
    episode: EpisodeId,
    fleet: Fleet,
    held: Vec<Held>,
    disturbance_rngs: Vec<ChaCha8Rng>,
    roll_disturbance_rngs: Vec<ChaCha8Rng>,
    /// Scratch: every UAV's setpoint of the period being flown (no allocation per step).
    setpoints: Vec<f64>,
    leader_setpoint: f64,
    step: u32,
    /// The separation check of every RK4 substep: on with `flock.same_altitude`, or asked
    /// for ([`World::track_separation`]).
    separation: Option<SeparationCheck>,
    /// In one plane: every follower's neighbours and separation term at the current state,
    /// found once per state for every follower's observation and reward.
    neighbourhood: Option<Neighbourhood>,
}

impl World {
    /// The start of an episode (SPEC.md): leader at the origin with `psi_l ~ U(-pi, pi)`,
    /// wings level, `r_l = 0`; followers as `start` says. `cfg` must be validated.
    pub fn new(cfg: &SimConfig, followers: usize, episode: EpisodeId, start: Start) -> Self {
        let params = Params::new(cfg, episode.family);
        let n = followers + 1;
        let mut fleet = Fleet::new(n, params.gravity);

        let mut rng = episode.stream(LEADER_ID, Purpose::InitialState);
        let leader = UavState { psi: uniform(&mut rng, -PI, PI), ..Default::default() };
        fleet.set_state(0, leader);
        match params.flock {
            None => {
                for k in 1..n {
                    let mut rng = episode.stream(k as u32, Purpose::InitialState);
                    let s = Self::start_draw(&params, &mut rng, &leader, params.start_half_width);
                    fleet.set_state(k, if start == Start::AtLeader { leader } else { s });
                }
            }
            // SPEC-FLOCK.md: every policy (Imitation too) starts apart: each follower drawn
            // again from its own start stream until d_safe from the leader and every
            // follower placed before it, in a square of half-side max(h, d_safe sqrt(N))
            // (SPEC-FLOCK.md's max(100 m, 15 m sqrt(N)) at the defaults: the same share of
            // the square covered whatever d_safe is).
            Some(fp) => {
                let h = params.start_half_width.max(fp.d_safe * (followers as f64).sqrt());
                for k in 1..n {
                    let mut rng = episode.stream(k as u32, Purpose::InitialState);
                    let mut tries = 0u32;
                    let s = loop {
                        let s = Self::start_draw(&params, &mut rng, &leader, h);
                        let apart = (0..k).all(|j| {
                            let o = fleet.state(j);
                            (s.x - o.x).powi(2) + (s.y - o.y).powi(2) >= fp.d_safe * fp.d_safe
                        });
                        if apart {
                            break s;
                        }
                        tries += 1;
                        // Covering under a fifth of the square, a draw is apart with
                        // probability > 0.2: this is a bug, not bad luck.
                        assert!(tries < 1_000_000, "no start for follower {k} of {followers} after {tries} draws");
                    };
                    fleet.set_state(k, s);
                }
            }
        }
        let disturbance_rngs = (0..n).map(|k| episode.stream(k as u32, Purpose::Disturbance)).collect();
        let roll_disturbance_rngs = (0..n).map(|k| episode.stream(k as u32, Purpose::RollDisturbance)).collect();
        let separation = params.flock.map(|_| {
            let mut check = SeparationCheck::new(n);
            if cfg.flock.separation_term == SeparationTerm::WorstSubstep {
                check.track_terms();
            }
            check
        });
        let neighbourhood = params.flock.map(|_| Neighbourhood::default());
        let mut world = World {
            held: vec![Held::default(); n],
            params,
            episode,
            fleet,
            disturbance_rngs,
            roll_disturbance_rngs,
            setpoints: Vec::with_capacity(n),
            leader_setpoint: 0.0,
            step: 0,
            separation,
            neighbourhood,
        };
        world.find_neighbours();
        world
    }

    /// Finds every follower's neighbours at the current state (one plane only).
    fn find_neighbours(&mut self) {
        if let (Some(nb), Some(p)) = (&mut self.neighbourhood, &self.params.flock) {
            let (x, y) = self.fleet.positions();
            nb.find(x, y, p);
        }
    }

    /// One follower's start as SPEC.md draws it: offset uniform in [-h, h]^2 around the
    /// leader, heading within the spread of the leader's, wings level.
    fn start_draw(params: &Params, rng: &mut ChaCha8Rng, leader: &UavState, h: f64) -> UavState {
        let (dx, dy) = (uniform(rng, -h, h), uniform(rng, -h, h));
        let spread = params.start_heading_spread;
        let dpsi = uniform(rng, -spread, spread);
        UavState { x: leader.x + dx, y: leader.y + dy, psi: wrap(leader.psi + dpsi), phi: 0.0, phi_dot: 0.0 }
    }

    /// Whether SPEC-FLOCK.md's model is on (`flock.same_altitude`).
    pub fn same_altitude(&self) -> bool {
        self.params.flock.is_some()
    }

    /// Checks separation at every RK4 substep from now on (always on with
    /// `flock.same_altitude`): the measures of a flock in a world of SPEC.md's model, whose
    /// followers would share one plane. Flies the same bits.
    pub fn track_separation(&mut self) {
        if self.separation.is_none() {
            self.separation = Some(SeparationCheck::new(self.fleet.len()));
        }
    }

    /// What the separation check counted since the episode started (None if it is off).
    pub fn separation_stats(&self) -> Option<SeparationStats> {
        self.separation.as_ref().map(|c| c.stats())
    }

    /// The smallest pair distance over the RK4 substeps of the last period flown (m; None
    /// if the separation check is off).
    pub fn period_min_separation(&self) -> Option<f64> {
        self.separation.as_ref().map(|c| c.period_min())
    }

    /// Distance from follower `f` (0-based) to the nearest other UAV, leader included (m).
    pub fn nearest_distance(&self, f: usize) -> f64 {
        let (x, y) = self.fleet.positions();
        crate::flock::nearest_distance(x, y, f + 1)
    }

    /// The width of an observation ([`World::observe_into`]): 6, or 6 + 5 k in one plane.
    pub fn inputs(&self) -> usize {
        6 + self.params.flock.map_or(0, |p| crate::flock::SLOT_WIDTH * p.neighbours)
    }

    /// Follower `f`'s whole observation into `out` ([`World::inputs`] values): Eq. 2's z,
    /// then, in one plane, SPEC-FLOCK.md's neighbour slots.
    pub fn observe_into(&self, f: usize, out: &mut [f64]) {
        assert_eq!(out.len(), self.inputs(), "an observation of this world has {} values", self.inputs());
        out[..6].copy_from_slice(&self.observe(f));
        if let Some(nb) = &self.neighbourhood {
            let (x, y) = self.fleet.positions();
            let (psi, phi) = self.fleet.attitudes();
            nb.slots(Uavs { x, y, psi, phi }, f + 1, &mut out[6..]);
        }
    }

    /// Puts UAV `id` (0 = the leader) into `state` before the episode's first step: a start
    /// other than SPEC.md's (e.g. the one another plant flew from, for a comparison).
    pub fn set_state(&mut self, id: usize, state: UavState) {
        assert!(id <= self.followers(), "no UAV {id} in a world of {} followers", self.followers());
        self.fleet.set_state(id, state);
        self.find_neighbours();
    }

    /// The same UAVs in the same state at the same step, drawing their disturbances from the
    /// streams of `episode` from now on instead of their own: a rollout from this state under
    /// other draws (the paired rollouts of `learner::td_sign`). `episode()` names the draws.
    pub fn with_draws_of(&self, episode: EpisodeId) -> World {
        let n = self.fleet.len();
        World {
            episode,
            disturbance_rngs: (0..n).map(|k| episode.stream(k as u32, Purpose::Disturbance)).collect(),
            roll_disturbance_rngs: (0..n).map(|k| episode.stream(k as u32, Purpose::RollDisturbance)).collect(),
            ..self.clone()
        }
    }

    pub fn episode(&self) -> EpisodeId {
        self.episode
    }

    pub fn followers(&self) -> usize {
        self.fleet.len() - 1
    }

    /// Control steps flown so far in this episode.
    pub fn step_index(&self) -> u32 {
        self.step
    }

    /// Control steps in the whole episode (N_s for training, 120 for testing by default).
    pub fn episode_steps(&self) -> u32 {
        self.params.steps
    }

    /// True once the episode has flown all its steps (it never ends early).
    pub fn is_done(&self) -> bool {
        self.step >= self.params.steps
    }

    pub fn leader(&self) -> UavState {
        self.fleet.state(0)
    }

    /// Follower `f`, 0-based (UAV id f + 1).
    pub fn follower(&self, f: usize) -> UavState {
        self.fleet.state(f + 1)
    }

    /// UAV by id (0 = leader).
    pub fn uav(&self, id: usize) -> UavState {
        self.fleet.state(id)
    }

    /// What UAV `id` held over the last period flown (disturbances drawn and setpoint).
    pub fn held(&self, id: usize) -> &Held {
        &self.held[id]
    }

    /// The leader's setpoint for the coming period (z6).
    pub fn leader_setpoint(&self) -> f64 {
        self.leader_setpoint
    }

    /// The roll setpoint bound r_bd (rad).
    pub fn roll_bound(&self) -> f64 {
        self.params.roll_bound
    }

    /// Sets the leader's setpoint for the coming period, clamped to +-r_bd.
    pub fn set_leader_setpoint(&mut self, r: f64) {
        self.leader_setpoint = r.clamp(-self.params.roll_bound, self.params.roll_bound);
    }

    /// Eq. 2 for follower `f` (0-based).
    pub fn observe(&self, f: usize) -> Observation {
        mdp::observe(&self.fleet.state(0), self.leader_setpoint, &self.fleet.state(f + 1))
    }

    /// The reward follower `f` learns from at the current state: Eq. 5, less SPEC-FLOCK.md's
    /// separation term in one plane.
    pub fn reward(&self, f: usize) -> f64 {
        let g = self.station_reward(f);
        let Some(nb) = &self.neighbourhood else { return g };
        // The worst substep's term once a period has been flown (the start is d_safe apart).
        match self.separation.as_ref().and_then(|c| c.period_worst_term(f + 1)) {
            Some(worst) if self.step > 0 => g - self.params.separation.c_sep * worst,
            _ => g - nb.penalty(f + 1),
        }
    }

    /// Eq. 5 alone (SPEC.md's g, what G_Ave measures in every model).
    pub fn station_reward(&self, f: usize) -> f64 {
        mdp::reward(&self.observe(f), &self.params.reward)
    }

    /// Flies one control period: follower f holds `follower_setpoints[f]` (clamped to
    /// +-r_bd), the leader its current setpoint; every UAV draws its disturbances.
    pub fn advance(&mut self, follower_setpoints: &[f64]) {
        let setpoints = self.begin_period(follower_setpoints);
        match self.params.hold {
            // SPEC.md: one draw per period, held over its RK4 steps.
            DisturbanceHold::ControlPeriod if self.separation.is_none() => {
                self.draw_all(&setpoints);
                self.fleet.fly(self.params.dt, self.params.substeps);
            }
            // RK4 step by step (the same bits as the whole period in one call), with the
            // separation check after each.
            DisturbanceHold::ControlPeriod => {
                self.draw_all(&setpoints);
                let (check, p) = (&mut self.separation, &self.params.separation);
                self.fleet.fly_each(self.params.dt, self.params.substeps, &mut |x, y| {
                    if let Some(c) = check.as_mut() {
                        c.check(x, y, p);
                    }
                });
            }
            // The other reading: a new draw before every RK4 step (`held` keeps the last).
            DisturbanceHold::Rk4Step => {
                for _ in 0..self.params.substeps {
                    self.draw_all(&setpoints);
                    self.fleet.fly(self.params.dt, 1);
                    self.check_separation();
                }
            }
        }
        self.end_period(setpoints);
    }

    /// Every UAV's setpoint of the period (the leader's, then the followers' clamped to
    /// +-r_bd), in the world's scratch vector, which [`World::end_period`] gives back.
    fn begin_period(&mut self, follower_setpoints: &[f64]) -> Vec<f64> {
        assert_eq!(follower_setpoints.len(), self.followers(), "one setpoint per follower is needed");
        let bd = self.params.roll_bound;
        let mut setpoints = std::mem::take(&mut self.setpoints);
        setpoints.clear();
        setpoints.push(self.leader_setpoint);
        setpoints.extend(follower_setpoints.iter().map(|r| r.clamp(-bd, bd)));
        if let Some(c) = &mut self.separation {
            c.start_period();
        }
        setpoints
    }

    fn end_period(&mut self, setpoints: Vec<f64>) {
        self.setpoints = setpoints;
        self.fleet.wrap_headings();
        self.step += 1;
        self.find_neighbours();
    }

    fn check_separation(&mut self) {
        if let Some(c) = &mut self.separation {
            let (x, y) = self.fleet.positions();
            c.check(x, y, &self.params.separation);
        }
    }

    /// Draws every UAV's disturbances and sets what it holds, with its setpoint.
    fn draw_all(&mut self, setpoints: &[f64]) {
        for (id, &r) in setpoints.iter().enumerate() {
            let h = self.params.draw(&mut self.disturbance_rngs[id], &mut self.roll_disturbance_rngs[id], r);
            self.fleet.set_held(id, &h, self.params.gravity);
            self.held[id] = h;
        }
    }

    /// [`World::step`] for several worlds at once (each with its followers' setpoints and
    /// its leader): where the period is flown in one piece (SPEC.md's hold, no separation
    /// check per substep) their UAVs share the SIMD lanes ([`Fleet::fly_together`]), so a
    /// batch of pair worlds flies at the rate of one large world; every world ends with
    /// the bits its own `step` gives it.
    pub fn step_together(
        worlds: &mut [&mut World],
        follower_setpoints: &[&[f64]],
        leaders: &mut [&mut dyn LeaderPolicy],
    ) {
        assert!(
            worlds.len() == follower_setpoints.len() && worlds.len() == leaders.len(),
            "one setpoint list and one leader per world"
        );
        let Some(first) = worlds.first() else { return };
        let (dt, substeps) = (first.params.dt, first.params.substeps);
        // Worlds of another period length, or that check or redraw per substep, fly alone.
        let joins = |w: &World| {
            w.separation.is_none()
                && w.params.hold == DisturbanceHold::ControlPeriod
                && w.params.dt == dt
                && w.params.substeps == substeps
        };
        let mut open = Vec::with_capacity(worlds.len());
        for (w, sp) in worlds.iter_mut().zip(follower_setpoints) {
            if joins(w) {
                let setpoints = w.begin_period(sp);
                w.draw_all(&setpoints);
                open.push(Some(setpoints));
            } else {
                w.advance(sp);
                open.push(None);
            }
        }
        let mut fleets: Vec<&mut Fleet> =
            worlds.iter_mut().zip(&open).filter(|(_, o)| o.is_some()).map(|(w, _)| &mut w.fleet).collect();
        Fleet::fly_together(&mut fleets, dt, substeps);
        for ((w, leader), o) in worlds.iter_mut().zip(leaders.iter_mut()).zip(open) {
            if let Some(setpoints) = o {
                w.end_period(setpoints);
            }
            let r = leader.setpoint(&w.leader(), w.step);
            w.set_leader_setpoint(r);
        }
    }

    /// [`World::advance`], then the leader chooses its next setpoint from its new state.
    pub fn step(&mut self, follower_setpoints: &[f64], leader: &mut dyn LeaderPolicy) {
        self.advance(follower_setpoints);
        let r = leader.setpoint(&self.leader(), self.step);
        self.set_leader_setpoint(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_world_with_other_draws_starts_where_this_one_stands() {
        let cfg = SimConfig::default();
        let ep = EpisodeId::train(3, 7);
        let mut w = World::new(&cfg, 1, ep, Start::Random);
        let mut leader = RandomLeader::new(&cfg, ep);
        w.step(&[0.1], &mut leader);
        let (mut same, mut other) = (w.clone(), w.with_draws_of(EpisodeId::train(99, 0)));
        assert_eq!((other.uav(0), other.uav(1), other.step_index()), (w.uav(0), w.uav(1), 1));
        assert_eq!(other.leader_setpoint(), w.leader_setpoint());
        // The clone flies the world's own draws, the branch another sequence.
        w.advance(&[0.0]);
        same.advance(&[0.0]);
        other.advance(&[0.0]);
        assert_eq!(same.uav(1), w.uav(1));
        assert_ne!(other.uav(1), w.uav(1));
        assert_eq!(other.episode(), EpisodeId::train(99, 0));
    }

    #[test]
    fn worlds_stepped_together_end_with_the_bits_each_own_step_gives() {
        let cfg = SimConfig::default();
        let mut plane = cfg.clone();
        plane.flock.same_altitude = true;
        // Pairs, a world of three, and a one-plane world (which flies alone).
        let setups = [(&cfg, 1), (&cfg, 1), (&cfg, 3), (&plane, 2), (&cfg, 1)];
        let make = |k: usize| {
            let (c, n) = setups[k];
            let ep = EpisodeId::train(9, k as u64);
            (World::new(c, n, ep, Start::Random), RandomLeader::new(c, ep))
        };
        let (mut alone, mut together): (Vec<_>, Vec<_>) = (0..setups.len()).map(|k| (make(k), make(k))).unzip();
        for t in 0..12 {
            let sps: Vec<Vec<f64>> = (0..setups.len())
                .map(|k| (0..setups[k].1).map(|f| 0.05 * (t + k + f) as f64 - 0.3).collect())
                .collect();
            for ((w, l), sp) in alone.iter_mut().zip(&sps) {
                w.step(sp, l);
            }
            let (mut ws, mut ls): (Vec<&mut World>, Vec<&mut dyn LeaderPolicy>) =
                together.iter_mut().map(|(w, l)| (w, l as &mut dyn LeaderPolicy)).unzip();
            let refs: Vec<&[f64]> = sps.iter().map(|v| v.as_slice()).collect();
            World::step_together(&mut ws, &refs, &mut ls);
            for ((a, _), (b, _)) in alone.iter().zip(&together) {
                assert_eq!(a.step_index(), b.step_index());
                assert_eq!(a.leader_setpoint(), b.leader_setpoint());
                for id in 0..=a.followers() {
                    assert_eq!(a.uav(id), b.uav(id), "step {t}, UAV {id}");
                }
            }
        }
    }

    fn fly(cfg: &SimConfig, followers: usize, ep: EpisodeId, start: Start) -> Vec<Vec<UavState>> {
        let mut w = World::new(cfg, followers, ep, start);
        let mut leader = RandomLeader::new(cfg, ep);
        let mut out = vec![];
        while !w.is_done() {
            let r: Vec<f64> = (0..followers).map(|f| w.observe(f)[5] + 0.01 * f as f64).collect();
            w.step(&r, &mut leader);
            out.push((0..=followers).map(|i| w.uav(i)).collect());
        }
        out
    }

    #[test]
    fn same_episode_is_bit_identical() {
        let cfg = SimConfig::default();
        let ep = EpisodeId::train(42, 7);
        assert_eq!(fly(&cfg, 3, ep, Start::Random), fly(&cfg, 3, ep, Start::Random));
        assert_ne!(fly(&cfg, 3, ep, Start::Random), fly(&cfg, 3, EpisodeId::train(42, 8), Start::Random));
    }

    #[test]
    fn start_distribution_follows_spec() {
        let cfg = SimConfig::default();
        for e in 0..50 {
            let w = World::new(&cfg, 4, EpisodeId::train(1, e), Start::Random);
            let l = w.leader();
            assert_eq!((l.x, l.y, l.phi, l.phi_dot, w.leader_setpoint()), (0.0, 0.0, 0.0, 0.0, 0.0));
            assert!((-PI..PI).contains(&l.psi));
            for f in 0..4 {
                let s = w.follower(f);
                assert!(s.x.abs() <= 100.0 && s.y.abs() <= 100.0);
                assert!(wrap(s.psi - l.psi).abs() <= PI / 4.0);
                assert_eq!((s.phi, s.phi_dot), (0.0, 0.0));
            }
        }
        let w = World::new(&cfg, 2, EpisodeId::test(3), Start::AtLeader);
        assert_eq!(w.follower(0), w.leader());
        assert_eq!(w.follower(1), w.leader());
        assert_eq!(w.episode_steps(), 120);
    }

    fn one_plane() -> SimConfig {
        let mut cfg = SimConfig::default();
        cfg.flock.same_altitude = true;
        cfg
    }

    #[test]
    fn in_one_plane_followers_start_apart_imitation_included() {
        let cfg = one_plane();
        for (n, start) in [(8usize, Start::Random), (64, Start::Random), (8, Start::AtLeader)] {
            let h = 100f64.max(15.0 * (n as f64).sqrt());
            for e in 0..20 {
                let w = World::new(&cfg, n, EpisodeId::test(e), start);
                for i in 0..=n {
                    let a = w.uav(i);
                    if i > 0 {
                        assert!(a.x.abs() <= h && a.y.abs() <= h);
                    }
                    for j in 0..i {
                        let b = w.uav(j);
                        assert!(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() >= 15.0, "{i} {j} of {n}");
                    }
                }
            }
        }
        // Off, the start is SPEC.md's, bit for bit (the first follower's draw is the same
        // whenever it was apart already).
        let (on, off) = (
            World::new(&cfg, 1, EpisodeId::test(3), Start::Random),
            World::new(&SimConfig::default(), 1, EpisodeId::test(3), Start::Random),
        );
        if ((off.follower(0).x).powi(2) + (off.follower(0).y).powi(2)).sqrt() >= 15.0 {
            assert_eq!(on.follower(0), off.follower(0));
        }
    }

    #[test]
    fn checking_separation_every_substep_flies_the_same_bits() {
        let cfg = SimConfig::default();
        let ep = EpisodeId::train(42, 7);
        let mut tracked = World::new(&cfg, 3, ep, Start::Random);
        tracked.track_separation();
        let mut plain = World::new(&cfg, 3, ep, Start::Random);
        let (mut l1, mut l2) = (RandomLeader::new(&cfg, ep), RandomLeader::new(&cfg, ep));
        while !plain.is_done() {
            plain.step(&[0.1, -0.2, 0.3], &mut l1);
            tracked.step(&[0.1, -0.2, 0.3], &mut l2);
            for i in 0..=3 {
                assert_eq!(plain.uav(i), tracked.uav(i));
            }
        }
        let s = tracked.separation_stats().unwrap();
        assert_eq!(s.follower_substeps, 3 * 30 * 20);
        assert!(plain.separation_stats().is_none());
    }

    #[test]
    fn in_one_plane_the_observation_has_the_slots_and_the_reward_the_separation_term() {
        let cfg = one_plane();
        let mut w = World::new(&cfg, 3, EpisodeId::test(0), Start::Random);
        assert_eq!(w.inputs(), 26);
        // Followers 1 and 2 at 7.5 m from each other, 3 and the leader far off.
        let l = w.leader();
        w.set_state(1, UavState { x: 50.0, y: 0.0, psi: l.psi, ..Default::default() });
        w.set_state(2, UavState { x: 57.5, y: 0.0, psi: l.psi, ..Default::default() });
        w.set_state(3, UavState { x: -50.0, y: 0.0, psi: l.psi, ..Default::default() });
        let mut z = vec![0.0; 26];
        w.observe_into(0, &mut z);
        assert_eq!(&z[..6], &w.observe(0));
        assert_eq!(z[6], 1.0);
        assert!(((z[7] * z[7] + z[8] * z[8]).sqrt() - 0.075).abs() < 1e-12);
        assert_eq!(z[11], 1.0, "follower 3, 100 m away, is within R_sense");
        assert_eq!(&z[16..], &[0.0; 10]);
        assert_eq!(w.reward(0), w.station_reward(0) - 25.0);
        assert_eq!(w.reward(2), w.station_reward(2));
        let off = World::new(&SimConfig::default(), 3, EpisodeId::test(0), Start::Random);
        assert_eq!(off.inputs(), 6);
        assert_eq!(off.reward(0), off.station_reward(0));
    }

    #[test]
    fn the_worst_substep_reading_makes_followers_that_cross_between_decisions_pay() {
        // Followers 1 and 2 10 m apart head-on (closing at about 20 m/s): they pass within
        // 0.5 m half way through the period and end about 10 m apart again.
        let mut cfg = one_plane();
        let place = |w: &mut World| {
            let l = w.leader();
            w.set_state(1, UavState { x: l.x + 100.0, y: 0.0, psi: 0.0, ..Default::default() });
            w.set_state(2, UavState { x: l.x + 110.0, y: 0.5, psi: PI, ..Default::default() });
        };
        let mut end = World::new(&cfg, 2, EpisodeId::test(3), Start::Random);
        cfg.flock.separation_term = SeparationTerm::WorstSubstep;
        let mut worst = World::new(&cfg, 2, EpisodeId::test(3), Start::Random);
        place(&mut end);
        place(&mut worst);
        // Before any period is flown both read the start.
        assert_eq!(worst.reward(0), end.reward(0));
        end.advance(&[0.0, 0.0]);
        worst.advance(&[0.0, 0.0]);
        assert_eq!(worst.uav(1), end.uav(1), "the reading changes the reward, not the flight");
        let d_end = (end.uav(1).x - end.uav(2).x).hypot(end.uav(1).y - end.uav(2).y);
        assert!(d_end > 8.0 && d_end < 15.0, "{d_end}");
        let term = |w: &World| w.station_reward(0) - w.reward(0);
        let at_end = 100.0 * (1.0 - d_end / 15.0).powi(2);
        assert!((term(&end) - at_end).abs() < 1e-9, "{} {at_end}", term(&end));
        // The closest substep is within a metre or so: a term near c_sep.
        assert!(term(&worst) > 80.0 && term(&worst) <= 100.0, "{}", term(&worst));
        assert_eq!(term(&worst), term(&worst.clone()));
        // The term of the follower's partner is the same pair's.
        assert_eq!(worst.station_reward(1) - worst.reward(1), term(&worst));
    }

    #[test]
    fn episode_lengths_come_from_the_family() {
        let cfg = SimConfig::default();
        let w = World::new(&cfg, 1, EpisodeId::train(0, 0), Start::Random);
        assert_eq!(w.episode_steps(), 30);
    }

    #[test]
    fn random_leader_stays_within_the_action_and_roll_bounds() {
        let cfg = SimConfig::default();
        let ep = EpisodeId::train(5, 0);
        let mut w = World::new(&cfg, 0, ep, Start::Random);
        let mut leader = RandomLeader::new(&cfg, ep);
        let (a, bd) = (15f64.to_radians(), 30f64.to_radians());
        for _ in 0..30 {
            w.step(&[], &mut leader);
            let (phi, r) = (w.leader().phi, w.leader_setpoint());
            assert!(r.abs() <= bd + 1e-15);
            assert!(r - phi <= a + 1e-12 && phi - r <= a + 1e-12 || r.abs() == bd);
        }
    }

    /// Heading change over one period of a UAV flying wings level with only eta_psi on.
    fn heading_steps(hold: DisturbanceHold, periods: u64) -> Vec<f64> {
        let mut cfg = SimConfig::default();
        let d = &mut cfg.disturbance;
        (d.airspeed_std_m_s, d.eta_x_std_m_s, d.eta_y_std_m_s, d.eta_psi_std_deg_s, d.hold) =
            (0.0, 0.0, 0.0, 5.0, hold);
        let mut out = Vec::new();
        for e in 0..periods / 30 {
            let mut w = World::new(&cfg, 1, EpisodeId::train(3, e), Start::Random);
            let mut psi = w.follower(0).psi;
            while !w.is_done() {
                w.advance(&[0.0]);
                out.push(wrap(w.follower(0).psi - psi));
                psi = w.follower(0).psi;
            }
        }
        out
    }

    #[test]
    fn disturbances_drawn_every_rk4_step_average_out_over_the_period() {
        let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let sigma = 5f64.to_radians();
        let held = std(&heading_steps(DisturbanceHold::ControlPeriod, 6000));
        let redrawn = std(&heading_steps(DisturbanceHold::Rk4Step, 6000));
        // Held: sigma x 1 s. Redrawn every 0.05 s: 20 independent steps of sigma x 0.05 s.
        assert!((held - sigma).abs() < 0.05 * sigma, "held {held} want {sigma}");
        let want = sigma * 0.05 * 20f64.sqrt();
        assert!((redrawn - want).abs() < 0.05 * want, "redrawn {redrawn} want {want}");
    }

    #[test]
    fn the_roll_disturbance_shifts_no_other_draw() {
        let mut on = SimConfig::default();
        on.disturbance.eta_phi_std_deg_s = 10.0;
        let ep = EpisodeId::train(4, 2);
        let (mut a, mut b) =
            (World::new(&SimConfig::default(), 2, ep, Start::Random), World::new(&on, 2, ep, Start::Random));
        let mut rolled = 0.0f64;
        for _ in 0..30 {
            a.advance(&[0.1, -0.1]);
            b.advance(&[0.1, -0.1]);
            for id in 0..3 {
                let (ha, hb) = (*a.held(id), *b.held(id));
                assert_eq!(ha.eta_phi, 0.0);
                rolled = rolled.max(hb.eta_phi.abs());
                assert_eq!(Held { eta_phi: 0.0, ..hb }, ha);
            }
        }
        assert!(rolled > 0.05, "eta_phi never drawn: max {rolled}");
        assert_ne!(a.follower(0).phi, b.follower(0).phi);
    }

    #[test]
    fn disturbances_have_the_configured_moments() {
        let cfg = SimConfig::default();
        let p = Params::new(&cfg, Family::Train);
        let mut rng = EpisodeId::train(9, 0).stream(1, Purpose::Disturbance);
        let mut roll_rng = EpisodeId::train(9, 0).stream(1, Purpose::RollDisturbance);
        let n = 20_000;
        let draws: Vec<Held> = (0..n).map(|_| p.draw(&mut rng, &mut roll_rng, 0.0)).collect();
        let mean_std = |f: &dyn Fn(&Held) -> f64| {
            let m = draws.iter().map(f).sum::<f64>() / n as f64;
            let v = draws.iter().map(|h| (f(h) - m).powi(2)).sum::<f64>() / n as f64;
            (m, v.sqrt())
        };
        let close = |(m, s): (f64, f64), (wm, ws): (f64, f64)| {
            assert!((m - wm).abs() < 4.0 * ws / (n as f64).sqrt() + 1e-12, "mean {m} want {wm}");
            assert!((s - ws).abs() < 0.03 * ws, "std {s} want {ws}");
        };
        close(mean_std(&|h| h.airspeed), (10.0, 0.8));
        close(mean_std(&|h| h.eta_x), (0.0, 1.0));
        close(mean_std(&|h| h.eta_y), (0.0, 1.0));
        close(mean_std(&|h| h.eta_psi), (0.0, 0.1)); // SPEC.md: 0.1 rad/s
        close(mean_std(&|h| h.omega_n), (6.3, 0.1));
        close(mean_std(&|h| h.zeta), (0.5561, 0.01));
    }
}
