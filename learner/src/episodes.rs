//! The one episode driver: worlds flown in-process, one control step at a time, by a pilot
//! that chooses the followers' setpoints and takes what it needs of each period flown.
//!
//! A [`Flight`] is one episode in the air: its `World`, the leader it flies behind and the
//! followers' setpoints for the coming period. [`fly`] flies any number of them in lockstep
//! (all episodes last N_s steps): at every step the [`Pilot`] decides for every flight at
//! once (so a trainer can batch its actor over them), then each flight flies the period and
//! the pilot sees it, in flight order. The Table 2 evaluation, the flock evaluation, the
//! TD-sign measurement, the trainer and `flock rollout` all fly their episodes with it;
//! [`Policies`] is the pilot of followers that each fly their own `FollowerPolicy` (the
//! evaluations' and the rollout's).

use follower::FollowerPolicy;
use simulator::{EpisodeId, LeaderPolicy, RandomLeader, SimConfig, Start, World};
use std::borrow::BorrowMut;
use std::ops::ControlFlow;

/// What a flight flies behind: SPEC.md's random leader, or any mission as a box.
pub trait Leader {
    /// The leader's policy, for the world's step.
    fn policy(&mut self) -> &mut dyn LeaderPolicy;
}

impl Leader for RandomLeader {
    fn policy(&mut self) -> &mut dyn LeaderPolicy {
        self
    }
}

impl Leader for Box<dyn LeaderPolicy> {
    fn policy(&mut self) -> &mut dyn LeaderPolicy {
        self.as_mut()
    }
}

/// One episode in flight: its world (owned, or borrowed from a caller that keeps it), its
/// leader, and every follower's roll setpoint for the coming period.
#[derive(Clone)]
pub struct Flight<W = World, L = RandomLeader> {
    world: W,
    leader: L,
    setpoints: Vec<f64>,
    /// One follower's observation, for [`Flight::decide_each`].
    z: Vec<f64>,
}

impl Flight {
    /// Episode `ep` of `sim` with `followers` followers starting as `start`, behind the
    /// paper's random leader (SPEC.md's training and test episodes).
    pub fn random(sim: &SimConfig, followers: usize, ep: EpisodeId, start: Start) -> Self {
        Flight::new(World::new(sim, followers, ep, start), RandomLeader::new(sim, ep))
    }
}

impl<W: BorrowMut<World>, L: Leader> Flight<W, L> {
    /// `world`, set up for its episode, flown behind `leader`.
    pub fn new(world: W, leader: L) -> Self {
        let (followers, inputs) = (world.borrow().followers(), world.borrow().inputs());
        Flight { world, leader, setpoints: vec![0.0; followers], z: vec![0.0; inputs] }
    }

    /// The world now.
    pub fn world(&self) -> &World {
        self.world.borrow()
    }

    /// The leader it flies behind.
    pub fn leader(&self) -> &L {
        &self.leader
    }

    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.world().is_done()
    }

    /// Every follower's setpoint for the coming period (follower order).
    pub fn setpoints(&self) -> &[f64] {
        &self.setpoints
    }

    /// The setpoints to choose.
    pub fn setpoints_mut(&mut self) -> &mut [f64] {
        &mut self.setpoints
    }

    /// Chooses each follower's setpoint from its own observation: `choose(f, z_f)`.
    pub fn decide_each(&mut self, mut choose: impl FnMut(usize, &[f64]) -> f64) {
        let world: &World = self.world.borrow();
        for (f, r) in self.setpoints.iter_mut().enumerate() {
            world.observe_into(f, &mut self.z);
            *r = choose(f, &self.z);
        }
    }

    /// Flies the coming period with the setpoints chosen, then the leader picks its next.
    pub fn advance(&mut self) {
        self.world.borrow_mut().step(&self.setpoints, self.leader.policy());
    }
}

/// What flies the followers of a set of flights.
pub trait Pilot<W, L> {
    /// Chooses every follower's setpoint of every flight ([`Flight::setpoints_mut`]) for
    /// control step `step` (0 for an episode's first).
    fn decide(&mut self, step: u32, flights: &mut [Flight<W, L>]);
    /// Flight `e` has flown the period of `step`; `Break` stops every flight here.
    fn flown(&mut self, step: u32, e: usize, flight: &Flight<W, L>) -> ControlFlow<()>;
}

/// Flies `flights` in lockstep until one ends (they all last N_s steps), `max_steps` steps
/// have flown or the pilot says stop; returns the steps flown.
pub fn fly<W: BorrowMut<World>, L: Leader>(
    flights: &mut [Flight<W, L>],
    max_steps: u32,
    pilot: &mut impl Pilot<W, L>,
) -> u32 {
    drive(flights, max_steps, true, pilot)
}

/// Flies `flights` in lockstep for `steps` steps, on past the episode's end if the steps
/// outlast it (the world flies on as before: a rollout's horizon, as `td_sign`'s), unless
/// the pilot says stop; returns the steps flown.
pub fn fly_steps<W: BorrowMut<World>, L: Leader>(
    flights: &mut [Flight<W, L>],
    steps: u32,
    pilot: &mut impl Pilot<W, L>,
) -> u32 {
    drive(flights, steps, false, pilot)
}

fn drive<W: BorrowMut<World>, L: Leader>(
    flights: &mut [Flight<W, L>],
    max_steps: u32,
    stop_at_end: bool,
    pilot: &mut impl Pilot<W, L>,
) -> u32 {
    for step in 0..max_steps {
        if stop_at_end && flights.iter().any(Flight::is_done) {
            return step;
        }
        pilot.decide(step, flights);
        for (e, flight) in flights.iter_mut().enumerate() {
            flight.advance();
            if pilot.flown(step, e, flight).is_break() {
                return step + 1;
            }
        }
    }
    max_steps
}

/// What [`Policies`] shows of a step: the world at the decision with the followers'
/// setpoints chosen, then the world once the period is flown.
pub enum Moment<'a> {
    /// Before the period: the world and every follower's setpoint (follower order).
    Decided {
        /// The world at the decision.
        world: &'a World,
        /// The setpoints chosen.
        setpoints: &'a [f64],
    },
    /// After the period.
    Flown(&'a World),
}

/// The pilot of one flight whose followers each fly their own policy (the evaluations'
/// and `flock rollout`'s); `on_step` sees every step at both moments, and `Break` from it
/// stops the flight.
pub struct Policies<F> {
    policies: Vec<Box<dyn FollowerPolicy>>,
    on_step: F,
}

impl<F: FnMut(Moment<'_>) -> ControlFlow<()>> Policies<F> {
    /// Follower f flies `policies[f]`.
    pub fn new(policies: Vec<Box<dyn FollowerPolicy>>, on_step: F) -> Self {
        Policies { policies, on_step }
    }
}

impl<W: BorrowMut<World>, L: Leader, F: FnMut(Moment<'_>) -> ControlFlow<()>> Pilot<W, L> for Policies<F> {
    fn decide(&mut self, _step: u32, flights: &mut [Flight<W, L>]) {
        assert_eq!(flights.len(), 1, "one flight, its followers flying their own policies");
        let flight = &mut flights[0];
        let policies = &mut self.policies;
        flight.decide_each(|f, z| policies[f].command(z).setpoint);
        // What the step's decision saw and chose (a rollout's frame); nothing stops here.
        let _ = (self.on_step)(Moment::Decided { world: flight.world(), setpoints: flight.setpoints() });
    }

    fn flown(&mut self, _step: u32, _e: usize, flight: &Flight<W, L>) -> ControlFlow<()> {
        (self.on_step)(Moment::Flown(flight.world()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts what it sees and holds a constant setpoint.
    struct Hold {
        decided: u32,
        flown: Vec<(u32, usize)>,
        stop_after: Option<u32>,
    }

    impl<W: BorrowMut<World>, L: Leader> Pilot<W, L> for Hold {
        fn decide(&mut self, _step: u32, flights: &mut [Flight<W, L>]) {
            self.decided += 1;
            for f in flights {
                f.decide_each(|_, _| 0.05);
            }
        }

        fn flown(&mut self, step: u32, e: usize, _flight: &Flight<W, L>) -> ControlFlow<()> {
            self.flown.push((step, e));
            match self.stop_after {
                Some(s) if step == s => ControlFlow::Break(()),
                _ => ControlFlow::Continue(()),
            }
        }
    }

    #[test]
    fn flies_every_flight_to_the_end_in_lockstep_and_as_the_world_would() {
        let sim = SimConfig::default();
        let mut flights: Vec<_> = (0..2).map(|i| Flight::random(&sim, 1, EpisodeId::test(i), Start::Random)).collect();
        let steps = flights[0].world().episode_steps();
        let mut pilot = Hold { decided: 0, flown: Vec::new(), stop_after: None };
        assert_eq!(fly(&mut flights, u32::MAX, &mut pilot), steps);
        assert_eq!(pilot.decided, steps);
        assert_eq!(&pilot.flown[..3], &[(0, 0), (0, 1), (1, 0)]);
        assert!(flights.iter().all(Flight::is_done));
        // The same episode flown by hand.
        let ep = EpisodeId::test(1);
        let mut world = World::new(&sim, 1, ep, Start::Random);
        let mut leader = RandomLeader::new(&sim, ep);
        while !world.is_done() {
            world.step(&[0.05], &mut leader);
        }
        assert_eq!(world.observe(0), flights[1].world().observe(0));
    }

    #[test]
    fn stops_where_the_pilot_or_the_step_limit_says() {
        let sim = SimConfig::default();
        let mut world = World::new(&sim, 2, EpisodeId::test(0), Start::Random);
        {
            let leader: Box<dyn LeaderPolicy> = Box::new(RandomLeader::new(&sim, EpisodeId::test(0)));
            let mut flights = [Flight::new(&mut world, leader)];
            let mut pilot = Hold { decided: 0, flown: Vec::new(), stop_after: Some(4) };
            assert_eq!(fly(&mut flights, u32::MAX, &mut pilot), 5);
            assert_eq!(fly(&mut flights, 3, &mut Hold { decided: 0, flown: Vec::new(), stop_after: None }), 3);
        }
        assert_eq!(world.step_index(), 8);
        // Past the episode's end only when asked.
        let mut flights = [Flight::random(&sim, 1, EpisodeId::test(0), Start::Random)];
        let steps = flights[0].world().episode_steps();
        assert_eq!(
            fly_steps(&mut flights, steps + 3, &mut Hold { decided: 0, flown: Vec::new(), stop_after: None }),
            steps + 3
        );
        assert_eq!(fly(&mut flights, 3, &mut Hold { decided: 0, flown: Vec::new(), stop_after: None }), 0);
    }
}
