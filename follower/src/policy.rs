//! Follower policies: the baselines that need no learning and the trained actor.

use nn::{PolicyFile, Workspace};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use simulator::{EpisodeId, Purpose, SimConfig, mdp};
use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

/// One decision of a follower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollDecision {
    /// The roll command a_r relative to the current roll (rad): what a learned actor
    /// outputs. For policies that pick the setpoint directly, setpoint - phi.
    pub action: f64,
    /// The roll setpoint r sent to the autopilot (rad), within +-r_bd.
    pub setpoint: f64,
}

/// A follower's policy: its observation in (Eq. 2's z1..z6, then in one plane
/// SPEC-FLOCK.md's neighbour slots), roll setpoint out (Algorithm 1, lines 5-6).
pub trait FollowerPolicy {
    fn command(&mut self, z: &[f64]) -> RollDecision;
}

/// Copies the leader's roll setpoint, r_f = r_l = z6 (the paper's imitation baseline).
pub struct Imitation;

impl FollowerPolicy for Imitation {
    fn command(&mut self, z: &[f64]) -> RollDecision {
        RollDecision { action: z[5] - z[3], setpoint: z[5] }
    }
}

/// Draws a_r uniformly from A (Eq. 3) and applies Eq. 4.
pub struct RandomRoll {
    rng: ChaCha8Rng,
    action_bound: f64,
    roll_bound: f64,
}

impl FollowerPolicy for RandomRoll {
    fn command(&mut self, z: &[f64]) -> RollDecision {
        let a = -self.action_bound + 2.0 * self.action_bound * self.rng.random::<f64>();
        RollDecision { action: a, setpoint: mdp::roll_setpoint(z[3], a, self.roll_bound) }
    }
}

/// Holds one constant roll setpoint.
pub struct Hold {
    setpoint: f64,
}

impl FollowerPolicy for Hold {
    fn command(&mut self, z: &[f64]) -> RollDecision {
        RollDecision { action: self.setpoint - z[3], setpoint: self.setpoint }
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
    fn command(&mut self, z: &[f64]) -> RollDecision {
        // Clamped to the action space: a no-op for a tanh actor, the clip of a Gaussian
        // mean for an identity-output one (a PPO actor exported from Python).
        let a = self.policy.act(z, &mut self.ws).clamp(-1.0, 1.0) as f64 * self.action_bound;
        RollDecision { action: a, setpoint: mdp::roll_setpoint(z[3], a, self.roll_bound) }
    }
}

/// An actor that sees the first `sees` values of the observation (6 for SPEC-FLOCK.md's
/// "blind" baseline, all of them for a flock policy), its command corrected by the
/// separation rule if any.
pub struct Blind {
    actor: Actor,
    sees: usize,
    rule: Option<SeparationRule>,
}

impl FollowerPolicy for Blind {
    fn command(&mut self, z: &[f64]) -> RollDecision {
        let seen = &z[..self.sees.min(z.len())];
        let mut a = self.actor.policy.act(seen, &mut self.actor.ws).clamp(-1.0, 1.0) as f64 * self.actor.action_bound;
        if let Some(rule) = &self.rule {
            a = mdp::clamp_action(a + rule.correction(z), self.actor.action_bound);
        }
        RollDecision { action: a, setpoint: mdp::roll_setpoint(z[3], a, self.actor.roll_bound) }
    }
}

/// Reynolds' separation as SPEC-FLOCK.md's "blind + rule" baseline flies it: turn away from
/// every UAV within d_safe that the follower senses (the leader from z1..z3, the other
/// followers from the neighbour slots), each weighted by (1 - d / d_safe); the summed roll
/// correction bounded by the action bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeparationRule {
    /// d_safe (m).
    pub d_safe: f64,
    /// Roll command per unit of summed weight (rad).
    pub gain: f64,
    /// The action bound (rad).
    pub action_bound: f64,
}

impl SeparationRule {
    pub fn new(cfg: &SimConfig) -> Self {
        SeparationRule {
            d_safe: cfg.flock.d_safe_m,
            gain: cfg.flock.rule_gain_deg.to_radians(),
            action_bound: cfg.mdp.action_bound(),
        }
    }

    /// The roll correction (rad) for an observation with neighbour slots. A UAV to the left
    /// calls for a right turn: psi' = -(g / s) tan(phi), so a positive roll.
    pub fn correction(&self, z: &[f64]) -> f64 {
        let away = |distance: f64, left: f64| {
            let w = (1.0 - distance / self.d_safe).max(0.0);
            if left >= 0.0 { w } else { -w }
        };
        // The leader sits at -(z1, z2) in its own frame; the follower's frame is turned by
        // z3 from it, so its left component is sin(z3) z1 - cos(z3) z2.
        let (s3, c3) = z[2].sin_cos();
        let mut sum = away((z[0] * z[0] + z[1] * z[1]).sqrt(), s3 * z[0] - c3 * z[1]);
        for slot in z[6..].chunks_exact(simulator::flock::SLOT_WIDTH) {
            if slot[0] == 1.0 {
                sum += away(100.0 * (slot[1] * slot[1] + slot[2] * slot[2]).sqrt(), slot[2]);
            }
        }
        (self.gain * sum).clamp(-self.action_bound, self.action_bound)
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
    /// A 6-input actor flown in one plane seeing z1..z6 only (`blind:<file>`), with the
    /// separation rule on top when `rule` (`blind+rule:<file>`): SPEC-FLOCK.md's baselines.
    Blind {
        policy: Arc<PolicyFile>,
        rule: bool,
    },
    /// A policy of this world's layout with the separation rule on top (`rule:<file>`): a
    /// learned flock policy shielded at flight time.
    Ruled(Arc<PolicyFile>),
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
            (PolicyKind::Blind { policy: a, rule: ra }, PolicyKind::Blind { policy: b, rule: rb }) => {
                Arc::ptr_eq(a, b) && ra == rb
            }
            (PolicyKind::Ruled(a), PolicyKind::Ruled(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// A policy name that is not one of [`PolicyKind`]'s.
#[derive(Debug, thiserror::Error)]
#[error(
    "unknown follower policy '{0}': expected one of imitation, random, hold, hold:<deg>, a policy file, blind:<file>, blind+rule:<file> or rule:<file>"
)]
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
            PolicyKind::Actor(p) => write!(f, "actor({})", method_of(p)),
            PolicyKind::Blind { policy, rule: false } => write!(f, "blind actor({})", method_of(policy)),
            PolicyKind::Blind { policy, rule: true } => {
                write!(f, "blind actor({}) + separation rule", method_of(policy))
            }
            PolicyKind::Ruled(p) => write!(f, "actor({}) + separation rule", method_of(p)),
        }
    }
}

fn method_of(p: &PolicyFile) -> &str {
    p.metadata.get("method").map(String::as_str).unwrap_or("unknown method")
}

/// The metadata key of a policy file that names its observation layout.
pub const LAYOUT_KEY: &str = "observation";

/// The observation layout a run of `cfg` flies, as a policy file records it: SPEC.md's
/// `z1..z6`, or `z1..z6 + k neighbour slots` in one plane.
pub fn observation_layout(cfg: &SimConfig) -> String {
    layout_of(cfg.inputs())
}

/// What a policy file records of the environment it was trained in: the settings `flock
/// eval` and `flock fly` check (action bound, observation layout) and the rest of the run's
/// config, for whoever reads the file. The learner and flock_rl's export both write these.
pub fn environment_metadata(cfg: &SimConfig) -> Vec<(&'static str, String)> {
    vec![
        ("action_bound_deg", cfg.mdp.action_bound_deg.to_string()),
        ("roll_bound_deg", cfg.mdp.roll_bound_deg.to_string()),
        ("d1_m", cfg.mdp.d1_m.to_string()),
        ("d2_m", cfg.mdp.d2_m.to_string()),
        ("control_period_s", cfg.uav.control_period_s.to_string()),
        ("airspeed_mean_m_s", cfg.disturbance.airspeed_mean_m_s.to_string()),
        ("sim_config_toml", cfg.to_toml()),
        (LAYOUT_KEY, observation_layout(cfg)),
    ]
}

fn layout_of(inputs: usize) -> String {
    if inputs == 6 {
        "z1..z6".into()
    } else {
        format!("z1..z6 + {} neighbour slots", (inputs - 6) / simulator::flock::SLOT_WIDTH)
    }
}

impl PolicyKind {
    /// A policy name, or else the path of a policy file (checked against `cfg`), or
    /// `blind:<file>` / `blind+rule:<file>` (a 6-input policy flown in one plane), or
    /// `rule:<file>` (a policy of this world's layout with the separation rule on top).
    pub fn parse_or_load(arg: &str, cfg: &SimConfig) -> Result<PolicyKind, PolicyError> {
        if let Ok(kind) = arg.parse() {
            return Ok(kind);
        }
        let load = |file: &str| -> Result<PolicyFile, PolicyError> {
            if !Path::new(file).exists() {
                return Err(UnknownPolicy(arg.to_string()).into());
            }
            PolicyFile::load(Path::new(file)).map_err(|source| PolicyError::File { path: file.into(), source })
        };
        for (prefix, rule) in [("blind+rule:", true), ("blind:", false)] {
            if let Some(file) = arg.strip_prefix(prefix) {
                return Self::blind(load(file)?, file, cfg, rule);
            }
        }
        if let Some(file) = arg.strip_prefix("rule:") {
            return Self::ruled(load(file)?, file, cfg);
        }
        Self::from_file(load(arg)?, arg, cfg)
    }

    /// SPEC-FLOCK.md's blind baselines: a policy of SPEC.md's 6 inputs flown in one plane.
    pub fn blind(file: PolicyFile, name: &str, cfg: &SimConfig, rule: bool) -> Result<PolicyKind, PolicyError> {
        if !cfg.flock.same_altitude {
            return Err(PolicyError::Mismatch {
                path: name.into(),
                key: "flock.same_altitude",
                trained: "a blind baseline flies in one plane".into(),
                here: "false".into(),
            });
        }
        let mut six = cfg.clone();
        six.flock.same_altitude = false;
        match Self::from_file(file, name, &six)? {
            PolicyKind::Actor(policy) => Ok(PolicyKind::Blind { policy, rule }),
            _ => unreachable!("from_file gives an actor"),
        }
    }

    /// A policy of this world's layout flown with the separation rule on top (one plane only:
    /// the rule reads the neighbour slots).
    pub fn ruled(file: PolicyFile, name: &str, cfg: &SimConfig) -> Result<PolicyKind, PolicyError> {
        if !cfg.flock.same_altitude {
            return Err(PolicyError::Mismatch {
                path: name.into(),
                key: "flock.same_altitude",
                trained: "the separation rule flies in one plane".into(),
                here: "false".into(),
            });
        }
        match Self::from_file(file, name, cfg)? {
            PolicyKind::Actor(policy) => Ok(PolicyKind::Ruled(policy)),
            _ => unreachable!("from_file gives an actor"),
        }
    }

    /// Wraps a loaded policy, checking that its observation layout is this run's (6 inputs,
    /// or 6 + 5 k in one plane) and so is its action bound.
    pub fn from_file(file: PolicyFile, name: &str, cfg: &SimConfig) -> Result<PolicyKind, PolicyError> {
        let inputs = file.mlp.spec().sizes[0];
        let trained = file.metadata.get(LAYOUT_KEY).cloned().unwrap_or_else(|| layout_of(inputs));
        let here = observation_layout(cfg);
        if inputs != cfg.inputs() || trained != here {
            let hint = if inputs == 6 && cfg.flock.same_altitude {
                " (to fly it with followers that see nothing of each other, name it blind:<file>)"
            } else {
                ""
            };
            return Err(PolicyError::Mismatch {
                path: name.into(),
                key: "observation layout",
                trained: format!("{inputs} inputs, {trained}"),
                here: format!("{} inputs, {here}{hint}", cfg.inputs()),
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
            PolicyKind::Blind { policy, rule } => Box::new(Blind {
                actor: Actor {
                    policy: policy.clone(),
                    ws: Workspace::new(),
                    action_bound: cfg.mdp.action_bound(),
                    roll_bound,
                },
                sees: 6,
                rule: rule.then(|| SeparationRule::new(cfg)),
            }),
            PolicyKind::Ruled(policy) => Box::new(Blind {
                actor: Actor {
                    policy: policy.clone(),
                    ws: Workspace::new(),
                    action_bound: cfg.mdp.action_bound(),
                    roll_bound,
                },
                sees: cfg.inputs(),
                rule: Some(SeparationRule::new(cfg)),
            }),
        }
    }

    /// True for the imitation follower, which the paper starts at the leader's state
    /// (unless `episode.imitation_start = "random"` reads the paper otherwise); never in one
    /// plane, where that start is a collision (SPEC-FLOCK.md).
    pub fn starts_at_leader(&self, cfg: &SimConfig) -> bool {
        matches!(self, PolicyKind::Imitation)
            && cfg.episode.imitation_start == simulator::Start::AtLeader
            && !cfg.flock.same_altitude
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
    fn the_separation_rule_turns_away_from_what_is_near() {
        let mut cfg = SimConfig::default();
        cfg.flock.same_altitude = true;
        let rule = SeparationRule::new(&cfg);
        let a = 15f64.to_radians();
        // Leader 50 m ahead, no neighbours: nothing to do.
        let mut z = vec![0.0; 26];
        z[0] = -50.0;
        assert_eq!(rule.correction(&z), 0.0);
        // A neighbour 7.5 m to the left (dy = +0.075): weight 0.5, turn right (positive).
        z[6..11].copy_from_slice(&[1.0, 0.0, 0.075, 0.0, 0.0]);
        assert!((rule.correction(&z) - 0.5 * a).abs() < 1e-12);
        // Another at 7.5 m to the right cancels it; one more on the left wins again.
        z[11..16].copy_from_slice(&[1.0, 0.0, -0.075, 0.0, 0.0]);
        assert!(rule.correction(&z).abs() < 1e-12);
        z[16..21].copy_from_slice(&[1.0, 0.03, 0.0, 0.0, 0.0]);
        assert!((rule.correction(&z) - 0.8 * a).abs() < 1e-12);
        // Bounded by the action bound.
        z[21..26].copy_from_slice(&[1.0, 0.0, 0.01, 0.0, 0.0]);
        assert_eq!(rule.correction(&z), a);
        // The leader 5 m to the follower's right (z2 = +5 in the leader's frame, same
        // heading: the leader is at -z2 = 5 m to the right): turn left, negative.
        let mut z = vec![0.0; 26];
        z[1] = 5.0;
        assert!((rule.correction(&z) + (1.0 - 5.0 / 15.0) * a).abs() < 1e-12);
    }

    /// `rule:<file>` flies a policy of the world's own layout with the rule's correction on
    /// top, and only in one plane.
    #[test]
    fn a_ruled_policy_is_the_policy_plus_the_rule() {
        use rand::SeedableRng;
        let mut cfg = SimConfig::default();
        cfg.flock.same_altitude = true;
        let spec = nn::MlpSpec { sizes: vec![26, 8, 1], hidden: nn::Activation::Tanh, output: nn::Activation::Tanh };
        let mlp = nn::Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(3));
        let file = || PolicyFile { mlp: mlp.clone(), input_scale: vec![0.01; 26], metadata: Default::default() };
        let ep = EpisodeId::test(0);
        let mut plain = PolicyKind::from_file(file(), "p", &cfg).unwrap().build(&cfg, ep, 1);
        let ruled = PolicyKind::ruled(file(), "p", &cfg).unwrap();
        assert!(ruled.to_string().contains("separation rule"), "{ruled}");
        let mut ruled = ruled.build(&cfg, ep, 1);
        let mut z = vec![0.0; 26];
        z[0] = -50.0;
        z[6..11].copy_from_slice(&[1.0, 0.0, 0.075, 0.0, 0.0]);
        let (a, b) = (plain.command(&z).action, ruled.command(&z).action);
        let want = mdp::clamp_action(a + SeparationRule::new(&cfg).correction(&z), cfg.mdp.action_bound());
        assert!((b - want).abs() < 1e-12 && b != a, "{a} {b} {want}");
        let e = PolicyKind::ruled(file(), "p", &SimConfig::default()).unwrap_err().to_string();
        assert!(e.contains("flock.same_altitude"), "{e}");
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
