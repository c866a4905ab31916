//! Follower policies: the baselines that need no learning and the trained actor.

use nn::{PolicyFile, Workspace};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use simulator::config::ImitationStart;
use simulator::{EpisodeId, Observation, Purpose, SimConfig, mdp};
use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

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
        Command { action: z[5] - z[3], setpoint: z[5] }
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
        Command { action: a, setpoint: mdp::roll_setpoint(z[3], a, self.roll_bound) }
    }
}

/// Holds one constant roll setpoint.
pub struct Hold {
    setpoint: f64,
}

impl FollowerPolicy for Hold {
    fn command(&mut self, z: &Observation) -> Command {
        Command { action: self.setpoint - z[3], setpoint: self.setpoint }
    }
}

/// The trained actor of a policy file: a_r = Act(z) x action bound, then Eq. 4.
pub struct Actor {
    policy: Arc<PolicyFile>,
    ws: Workspace,
    action_bound: f64,
    roll_bound: f64,
}

impl FollowerPolicy for Actor {
    fn command(&mut self, z: &Observation) -> Command {
        let a = self.policy.act(z, &mut self.ws) as f64 * self.action_bound;
        Command { action: a, setpoint: mdp::roll_setpoint(z[3], a, self.roll_bound) }
    }
}

/// The policies a user can name on the command line.
#[derive(Clone)]
pub enum PolicyKind {
    Imitation,
    Random,
    /// Constant setpoint, in degrees as the user gave it.
    Hold {
        roll_deg: f64,
    },
    /// A trained actor loaded from a policy file.
    Actor(Arc<PolicyFile>),
}

impl fmt::Debug for PolicyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

impl PartialEq for PolicyKind {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (PolicyKind::Imitation, PolicyKind::Imitation) | (PolicyKind::Random, PolicyKind::Random) => true,
            (PolicyKind::Hold { roll_deg: a }, PolicyKind::Hold { roll_deg: b }) => a == b,
            (PolicyKind::Actor(a), PolicyKind::Actor(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// A policy name that is not one of [`PolicyKind`]'s.
#[derive(Debug, thiserror::Error)]
#[error("unknown follower policy '{0}': expected one of imitation, random, hold, hold:<deg>, or a policy file")]
pub struct UnknownPolicy(pub String);

/// Why a policy argument could not be used.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Unknown(#[from] UnknownPolicy),
    #[error("policy file {path}")]
    File { path: String, source: nn::NnError },
    #[error("policy file {path} was trained with {key} = {trained}, but this run has {here}")]
    Mismatch { path: String, key: &'static str, trained: String, here: String },
}

impl FromStr for PolicyKind {
    type Err = UnknownPolicy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "imitation" => Ok(PolicyKind::Imitation),
            "random" => Ok(PolicyKind::Random),
            "hold" => Ok(PolicyKind::Hold { roll_deg: 0.0 }),
            // hold:<deg>, a constant roll setpoint of at most 90 deg either way.
            other => match other.strip_prefix("hold:").map(str::parse::<f64>) {
                Some(Ok(d)) if d.is_finite() && d.abs() <= 90.0 => Ok(PolicyKind::Hold { roll_deg: d }),
                _ => Err(UnknownPolicy(other.to_string())),
            },
        }
    }
}

impl fmt::Display for PolicyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyKind::Imitation => write!(f, "imitation"),
            PolicyKind::Random => write!(f, "random"),
            PolicyKind::Hold { roll_deg } => write!(f, "hold({roll_deg} deg)"),
            PolicyKind::Actor(p) => {
                write!(f, "actor({})", p.metadata.get("method").map(String::as_str).unwrap_or("unknown method"))
            }
        }
    }
}

impl PolicyKind {
    /// A policy name, or else the path of a policy file (checked against `cfg`).
    pub fn parse_or_load(arg: &str, cfg: &SimConfig) -> Result<PolicyKind, PolicyError> {
        if let Ok(kind) = arg.parse() {
            return Ok(kind);
        }
        let path = Path::new(arg);
        if !path.exists() {
            return Err(UnknownPolicy(arg.to_string()).into());
        }
        let file = PolicyFile::load(path).map_err(|source| PolicyError::File { path: arg.into(), source })?;
        Self::from_file(file, arg, cfg)
    }

    /// Wraps a loaded policy, checking that it expects 6 inputs and this run's action bound.
    pub fn from_file(file: PolicyFile, name: &str, cfg: &SimConfig) -> Result<PolicyKind, PolicyError> {
        let inputs = file.mlp.spec().sizes[0];
        if inputs != 6 {
            return Err(PolicyError::Mismatch {
                path: name.into(),
                key: "network inputs",
                trained: inputs.to_string(),
                here: "6 (z1..z6)".into(),
            });
        }
        if let Some(trained) = file.metadata.get("action_bound_deg")
            && trained.parse::<f64>().ok() != Some(cfg.mdp.action_bound_deg)
        {
            return Err(PolicyError::Mismatch {
                path: name.into(),
                key: "mdp.action_bound_deg",
                trained: trained.clone(),
                here: cfg.mdp.action_bound_deg.to_string(),
            });
        }
        Ok(PolicyKind::Actor(Arc::new(file)))
    }

    /// The policy of follower `uav` (its UAV id, 1-based) for one episode. Random draws
    /// come from that follower's exploration stream of the episode.
    pub fn build(&self, cfg: &SimConfig, episode: EpisodeId, uav: u32) -> Box<dyn FollowerPolicy> {
        let roll_bound = cfg.mdp.roll_bound();
        match self {
            PolicyKind::Imitation => Box::new(Imitation),
            PolicyKind::Random => Box::new(RandomRoll {
                rng: episode.stream(uav, Purpose::Exploration),
                action_bound: cfg.mdp.action_bound(),
                roll_bound,
            }),
            PolicyKind::Hold { roll_deg } => {
                Box::new(Hold { setpoint: roll_deg.to_radians().clamp(-roll_bound, roll_bound) })
            }
            PolicyKind::Actor(p) => Box::new(Actor {
                policy: p.clone(),
                ws: Workspace::new(),
                action_bound: cfg.mdp.action_bound(),
                roll_bound,
            }),
        }
    }

    /// True for the imitation follower, which the paper starts at the leader's state
    /// (unless `episode.imitation_start = "random"` reads the paper otherwise).
    pub fn starts_at_leader(&self, cfg: &SimConfig) -> bool {
        matches!(self, PolicyKind::Imitation) && cfg.episode.imitation_start == ImitationStart::AtLeader
    }

    /// Where this policy's followers start a test episode (`starts_at_leader`).
    pub fn start(&self, cfg: &SimConfig) -> simulator::Start {
        if self.starts_at_leader(cfg) { simulator::Start::AtLeader } else { simulator::Start::Random }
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
        assert_eq!("imitation".parse::<PolicyKind>().unwrap(), PolicyKind::Imitation);
        assert_eq!("random".parse::<PolicyKind>().unwrap(), PolicyKind::Random);
        let e = "cacer".parse::<PolicyKind>().unwrap_err().to_string();
        assert!(e.contains("cacer") && e.contains("imitation"), "{e}");
        assert_eq!("hold:-12.5".parse::<PolicyKind>().unwrap(), PolicyKind::Hold { roll_deg: -12.5 });
        for bad in ["hold:", "hold:x", "hold:91", "hold:NaN"] {
            assert!(bad.parse::<PolicyKind>().is_err(), "{bad}");
        }
    }
}
