//! Between the model's types and the bus messages: ticks and episodes, the kinematic
//! state a message carries, and the phase bits of a tick's flags.

use messages::{FAMILY_TEST, FAMILY_TRAIN, LeaderBroadcast, PROTOCOL_VERSION, Tick, UavState, flags};
use simulator::phases::Phase;
use simulator::{EpisodeId, Family};

/// The tick of step `step` of episode `ep`.
pub fn tick_of(ep: EpisodeId, step: u32, flags: u32) -> Tick {
    Tick {
        protocol: PROTOCOL_VERSION,
        family: match ep.family {
            Family::Train => FAMILY_TRAIN,
            Family::Test => FAMILY_TEST,
        },
        seed: ep.seed,
        episode: ep.episode,
        step,
        flags,
    }
}

/// The kinematic state a state message carries (the bus does not carry the roll rate:
/// Eq. 2 does not need it).
pub fn kinematic(m: &UavState) -> simulator::UavState {
    simulator::UavState { x: m.x, y: m.y, psi: m.psi, phi: m.phi, phi_dot: 0.0 }
}

/// The leader's kinematic state its broadcast carries.
pub fn leader_kinematic(b: &LeaderBroadcast) -> simulator::UavState {
    simulator::UavState { x: b.x, y: b.y, psi: b.psi, phi: b.phi, phi_dot: 0.0 }
}

/// The episode a tick names.
pub fn episode_of(t: &Tick) -> Option<EpisodeId> {
    let family = match t.family {
        FAMILY_TRAIN => Family::Train,
        FAMILY_TEST => Family::Test,
        _ => return None,
    };
    Some(EpisodeId { family, seed: t.seed, episode: t.episode })
}

/// The phase of a flight (Section 4.3) as the leader's broadcast carries it in its flags.
pub trait PhaseFlags {
    /// The phase a tick's flags say.
    fn of_flags(f: u32) -> Phase;
    /// The flag bits of the phase.
    fn flag(self) -> u32;
}

impl PhaseFlags for Phase {
    fn of_flags(f: u32) -> Phase {
        if f & flags::PHASE_MISSION != 0 {
            Phase::Mission
        } else if f & flags::PHASE_RETURN != 0 {
            Phase::Return
        } else {
            Phase::Offboard
        }
    }

    fn flag(self) -> u32 {
        match self {
            Phase::Mission => flags::PHASE_MISSION,
            Phase::Offboard => 0,
            Phase::Return => flags::PHASE_RETURN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_round_trip_through_flags() {
        for ph in [Phase::Mission, Phase::Offboard, Phase::Return] {
            assert_eq!(Phase::of_flags(ph.flag()), ph);
            assert_eq!(Phase::of_flags(ph.flag() | flags::EPISODE_START), ph);
        }
    }

    #[test]
    fn a_tick_names_its_episode() {
        let ep = EpisodeId::train(7, 12);
        assert_eq!(episode_of(&tick_of(ep, 3, 0)), Some(ep));
        assert_eq!(episode_of(&Tick { family: 99, ..tick_of(ep, 3, 0) }), None);
    }
}
