//! The plant and the MDP of the CACER flocking paper (Wang et al., ACML 2019), as
//! `SPEC.md` pins them down: the kinematic fixed-wing model of Eq. 1 integrated with
//! RK4, the state z of Eq. 2, the action clamp of Eqs. 3-4, the reward of Eq. 5, the
//! leader's random policy, the episode start distribution, and a [`World`] that
//! steps one leader and N followers with reproducible random streams.

pub mod angles;
pub mod config;
pub mod dynamics;
pub mod flock;
#[cfg(feature = "vehicle")]
mod from_vehicle;
pub mod mdp;
pub mod phases;
pub mod plausible;
pub mod rng;
pub mod start;
pub mod trig;
pub mod world;

pub use config::{ConfigError, SimConfig};
pub use dynamics::{Fleet, Held, UavState};
pub use flock::SeparationStats;
pub use mdp::{Observation, RewardParams};
pub use rng::{Family, Purpose, StreamKey};
pub use start::Start;
pub use world::{EpisodeId, LEADER_ID, LeaderPolicy, RandomLeader, World};
