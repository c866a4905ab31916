//! Follower policies that need no learning.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use simulator::{EpisodeId, Observation, Purpose, SimConfig, mdp};
use std::fmt;
use std::str::FromStr;

/// One decision of a follower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The roll command a_r relative to the current roll (rad): what a learned actor
    /// outputs. For policies that pick the setpoint directly, setpoint - phi.
    pub action: f64,
    /// The roll setpoint r sent to the autopilot (rad), within +-r_bd.
    pub setpoint: f64,
}

/// A follower's policy: z in, roll setpoint out (Algorithm 1, lines 5-6).
pub trait FollowerPolicy {
    fn command(&mut self, z: &Observation) -> Command;
}

/// Copies the leader's roll setpoint, r_f = r_l = z6 (the paper's imitation baseline).
pub struct Imitation;

impl FollowerPolicy for Imitation {
    fn command(&mut self, z: &Observation) -> Command {
        Command {
            action: z[5] - z[3],
            setpoint: z[5],
        }
    }
}

/// Draws a_r uniformly from A (Eq. 3) and applies Eq. 4.
pub struct RandomRoll {
    rng: ChaCha8Rng,
    action_bound: f64,
    roll_bound: f64,
}

impl FollowerPolicy for RandomRoll {
    fn command(&mut self, z: &Observation) -> Command {
        let a = -self.action_bound + 2.0 * self.action_bound * self.rng.random::<f64>();
        Command {
            action: a,
            setpoint: mdp::roll_setpoint(z[3], a, self.roll_bound),
        }
    }
}

/// Holds one constant roll setpoint.
pub struct Hold {
    setpoint: f64,
}

impl FollowerPolicy for Hold {
    fn command(&mut self, z: &Observation) -> Command {
        Command {
            action: self.setpoint - z[3],
            setpoint: self.setpoint,
        }
    }
}

/// The policies a user can name on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyKind {
    Imitation,
    Random,
    /// Constant setpoint, in degrees as the user gave it.
    Hold {
        roll_deg: f64,
    },
}

/// A policy name that is not one of [`PolicyKind`]'s.
#[derive(Debug, thiserror::Error)]
#[error("unknown follower policy '{0}': expected one of imitation, random, hold")]
pub struct UnknownPolicy(pub String);

impl FromStr for PolicyKind {
    type Err = UnknownPolicy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "imitation" => Ok(PolicyKind::Imitation),
            "random" => Ok(PolicyKind::Random),
            "hold" => Ok(PolicyKind::Hold { roll_deg: 0.0 }),
            other => Err(UnknownPolicy(other.to_string())),
        }
    }
}

impl fmt::Display for PolicyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyKind::Imitation => write!(f, "imitation"),
            PolicyKind::Random => write!(f, "random"),
            PolicyKind::Hold { roll_deg } => write!(f, "hold({roll_deg} deg)"),
        }
    }
}

impl PolicyKind {
    /// The policy of follower `uav` (its UAV id, 1-based) for one episode. Random draws
    /// come from that follower's exploration stream of the episode.
    pub fn build(&self, cfg: &SimConfig, episode: EpisodeId, uav: u32) -> Box<dyn FollowerPolicy> {
        let roll_bound = cfg.mdp.roll_bound_deg.to_radians();
        match *self {
            PolicyKind::Imitation => Box::new(Imitation),
            PolicyKind::Random => Box::new(RandomRoll {
                rng: episode.stream(uav, Purpose::Exploration),
                action_bound: cfg.mdp.action_bound_deg.to_radians(),
                roll_bound,
            }),
            PolicyKind::Hold { roll_deg } => Box::new(Hold {
                setpoint: roll_deg.to_radians().clamp(-roll_bound, roll_bound),
            }),
        }
    }

    /// True for the imitation follower, which the paper starts at the leader's state.
    pub fn starts_at_leader(&self) -> bool {
        matches!(self, PolicyKind::Imitation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imitation_copies_the_leader_setpoint() {
        let mut p = Imitation;
        let c = p.command(&[10.0, 20.0, 0.1, 0.05, -0.1, 0.3]);
        assert_eq!(c.setpoint, 0.3);
        assert!((c.action - 0.25).abs() < 1e-15);
    }

    #[test]
    fn random_stays_in_a_and_respects_eq4() {
        let cfg = SimConfig::default();
        let mut p = PolicyKind::Random.build(&cfg, EpisodeId::train(1, 0), 1);
        let (a, bd) = (15f64.to_radians(), 30f64.to_radians());
        let mut seen_pos = false;
        let mut seen_neg = false;
        for i in 0..1000 {
            let phi = (i as f64 / 1000.0 - 0.5) * 2.0 * bd;
            let c = p.command(&[0.0, 0.0, 0.0, phi, 0.0, 0.0]);
            assert!(c.action.abs() <= a);
            assert_eq!(c.setpoint, mdp::roll_setpoint(phi, c.action, bd));
            seen_pos |= c.action > 0.5 * a;
            seen_neg |= c.action < -0.5 * a;
        }
        assert!(seen_pos && seen_neg);
    }

    #[test]
    fn hold_is_clamped_to_the_roll_bound() {
        let cfg = SimConfig::default();
        let mut p = PolicyKind::Hold { roll_deg: 50.0 }.build(&cfg, EpisodeId::train(1, 0), 1);
        assert_eq!(p.command(&[0.0; 6]).setpoint, 30f64.to_radians());
    }

    #[test]
    fn names_parse_and_unknown_names_are_errors() {
        assert_eq!(
            "imitation".parse::<PolicyKind>().unwrap(),
            PolicyKind::Imitation
        );
        assert_eq!("random".parse::<PolicyKind>().unwrap(), PolicyKind::Random);
        let e = "cacer".parse::<PolicyKind>().unwrap_err().to_string();
        assert!(e.contains("cacer") && e.contains("imitation"), "{e}");
    }
}
