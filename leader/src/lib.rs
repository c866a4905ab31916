//! The leader flies its own mission; followers only see what it broadcasts.
//! Two missions: the paper's random roll commands (the training environment) and a
//! racetrack (straight legs joined by 180-degree turns), a scripted pattern of the
//! kind a real leader flies when it searches an area.

pub mod cli;
pub mod process;
pub mod racetrack;
pub mod vehicle_flight;

pub use racetrack::Racetrack;
pub use simulator::{LeaderPolicy, RandomLeader};

use simulator::{EpisodeId, SimConfig};
use std::str::FromStr;

/// The missions a user can name on the command line (`--mission`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MissionKind {
    /// The paper's: a roll command drawn from U(-15, 15) deg every period.
    Random,
    /// A racetrack: straight legs and banked half-turns.
    Racetrack,
}

impl MissionKind {
    /// The name users type (`random`).
    pub fn name(&self) -> &'static str {
        match self {
            MissionKind::Random => "random",
            MissionKind::Racetrack => "racetrack",
        }
    }
}

impl std::fmt::Display for MissionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
#[error("unknown leader mission '{0}': expected one of random, racetrack")]
pub struct UnknownMission(pub String);

impl FromStr for MissionKind {
    type Err = UnknownMission;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "random" => Ok(MissionKind::Random),
            "racetrack" => Ok(MissionKind::Racetrack),
            other => Err(UnknownMission(other.to_string())),
        }
    }
}

impl MissionKind {
    /// The leader policy of this mission for one episode.
    pub fn build(&self, cfg: &SimConfig, episode: EpisodeId) -> Box<dyn LeaderPolicy> {
        match self {
            MissionKind::Random => Box::new(RandomLeader::new(cfg, episode)),
            MissionKind::Racetrack => {
                Box::new(Racetrack::new(cfg, Racetrack::DEFAULT_LEG_STEPS, Racetrack::DEFAULT_BANK_DEG))
            }
        }
    }
}
