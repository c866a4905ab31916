//! The six methods of the paper behind one trait; one file each in `methods/`.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::diagnostics::ActorBatchStats;
use crate::schedule::Schedule;
use nn::Mlp;
use replay::Transition;
use std::fmt;
use std::str::FromStr;

/// Which method: the names users type.
// With the `cli` feature a clap ValueEnum: every command line takes `cacer-dp` (the name) or
// `CACER-DP` (the paper's), and `--help` lists them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum MethodKind {
    /// CACLA (Van Hasselt and Wiering): one tanh hidden layer of 32, no replay, one online
    /// update per transition.
    #[cfg_attr(feature = "cli", value(alias = "CACLA"))]
    Cacla,
    /// CACER: Algorithm 1 + Algorithm 2, uniform replay D.
    #[cfg_attr(feature = "cli", value(alias = "CACER"))]
    Cacer,
    /// CACER-P: CACER with proportional PER on one buffer (Eqs. 10 to 12).
    #[cfg_attr(feature = "cli", value(alias = "CACER-P"))]
    CacerP,
    /// CACER-DP: Algorithm 1 + Algorithm 3, the double prioritised replay D1 and D2.
    #[cfg_attr(feature = "cli", value(alias = "CACER-DP"))]
    CacerDp,
    /// DDPG (Lillicrap et al.): critic Q(z, a), target networks, uniform replay.
    #[cfg_attr(feature = "cli", value(alias = "DDPG"))]
    Ddpg,
    /// Imitation: copies the leader's roll setpoint; learns nothing.
    #[cfg_attr(feature = "cli", value(alias = "Imitation"))]
    Imitation,
}

/// The method `flock train` and the learner process train when none is given: the one that
/// ranks first in the project's own Table 2 under SPEC.md's default environment (README,
/// "Reproducing the paper": DDPG -4.18 and 79.6 % of test steps in the band at 3,000
/// episodes, 5 seeds; CACER-DP, the paper's method, -24.06 and 28.1 %). `--method cacer-dp`
/// trains the paper's.
pub const DEFAULT_METHOD: MethodKind = MethodKind::Ddpg;

impl MethodKind {
    /// Every method, in the row order of Table 2.
    pub const ALL: [MethodKind; 6] = [
        MethodKind::Cacla,
        MethodKind::Imitation,
        MethodKind::Ddpg,
        MethodKind::Cacer,
        MethodKind::CacerP,
        MethodKind::CacerDp,
    ];

    /// The name users type and files carry (`cacer-dp`).
    pub fn name(&self) -> &'static str {
        match self {
            MethodKind::Cacla => "cacla",
            MethodKind::Cacer => "cacer",
            MethodKind::CacerP => "cacer-p",
            MethodKind::CacerDp => "cacer-dp",
            MethodKind::Ddpg => "ddpg",
            MethodKind::Imitation => "imitation",
        }
    }

    /// The name as the paper prints it.
    pub fn paper_name(&self) -> &'static str {
        match self {
            MethodKind::Cacla => "CACLA",
            MethodKind::Cacer => "CACER",
            MethodKind::CacerP => "CACER-P",
            MethodKind::CacerDp => "CACER-DP",
            MethodKind::Ddpg => "DDPG",
            MethodKind::Imitation => "Imitation",
        }
    }

    /// False only for Imitation, which copies the leader and has nothing to train.
    pub fn learns(&self) -> bool {
        !matches!(self, MethodKind::Imitation)
    }
}

impl fmt::Display for MethodKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A method name that is none of [`MethodKind::ALL`] (the name given).
#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown method '{0}': expected one of cacla, cacer, cacer-p, cacer-dp, ddpg, imitation")]
pub struct UnknownMethod(pub String);

// As its name ("cacer-dp"), in checkpoints and reports.
impl serde::Serialize for MethodKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for MethodKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl FromStr for MethodKind {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MethodKind::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s) || m.paper_name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownMethod(s.to_string()))
    }
}

/// What one learner update did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Actor loss of the update: Eq. 8's squared error (DDPG: -mean Q); 0 when no actor step ran.
    pub actor_loss: f32,
    /// Critic loss: mean of w_i delta_i^2 over the batch (w = 1 without prioritised replay).
    pub critic_loss: f32,
    /// Mean |delta| of the critic's batch.
    pub td_abs_mean: f32,
}

/// The learner's counters and buffer fill levels, for progress lines and metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MethodMetrics {
    /// Learner updates run so far.
    pub updates: u64,
    /// Transitions in the actor's buffer (D1 of CACER-DP; the one buffer otherwise).
    pub actor_buffer: usize,
    /// Transitions in the critic's buffer (D2 of CACER-DP; the one buffer otherwise).
    pub critic_buffer: usize,
    /// Bias-corrected running TD variance of Eq. 14 (CACER-DP), 0 otherwise.
    pub td_variance: f64,
    /// What the latest update did.
    pub last: UpdateStats,
}

/// A learning method: the actor it trains, where transitions go, what one update does.
pub trait Method: Send {
    /// Which method this is.
    fn kind(&self) -> MethodKind;
    /// The deterministic actor Act(z) (tanh output in [-1, 1]; times the action bound it
    /// is the roll command a_r).
    fn actor(&self) -> &Mlp;
    /// The critic: V(z) for CACLA and the CACER family, Q(z, a) for DDPG (the action is its
    /// last input, after z, in the actor's range).
    fn critic(&self) -> &Mlp;
    /// Stores one transition (CACLA, which has no replay, learns from it here).
    fn insert(&mut self, t: Transition<'_>, s: &Schedule);
    /// One learner update; None while the buffers hold less than a batch.
    fn update(&mut self, s: &Schedule) -> Option<UpdateStats>;
    /// Counters and fill levels now.
    fn metrics(&self) -> MethodMetrics;
    /// Writes everything the method needs to resume (networks, Adam state, buffers, RNGs).
    fn save(&self, ck: &mut Checkpoint);
    /// Restores what [`Method::save`] wrote, into a method built with the same settings.
    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError>;
    /// Starts (or stops) recording what the actor's batches relate (a - Act(z) against
    /// delta: [`crate::diagnostics`]) from the next update on. False for a method whose
    /// actor does not learn from TD-error signs (DDPG, CACLA). Training is unchanged.
    fn record_actor_batches(&mut self, _on: bool) -> bool {
        false
    }
    /// What the actor's batches held since the last call (None while not recording).
    fn take_actor_batches(&mut self) -> Option<ActorBatchStats> {
        None
    }
}

/// Why a method cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// Imitation has no learner.
    #[error("imitation copies the leader's setpoint and has nothing to train")]
    NothingToTrain,
    /// A hyperparameter out of range.
    #[error(transparent)]
    Hyperparameter(#[from] crate::config::InvalidHyperparameter),
    /// A setting only one method reads, given to another.
    #[error("learner.{key} applies to {applies_to} only, not to {method}")]
    NotForThisMethod {
        /// The key under `[learner]`.
        key: &'static str,
        /// The method(s) that read it.
        applies_to: &'static str,
        /// The method being built.
        method: MethodKind,
    },
    /// A replay buffer cannot be made with these settings.
    #[error(transparent)]
    Replay(#[from] replay::ReplayError),
    /// Observations narrower than SPEC.md's z (the value given).
    #[error("observations of {0} values: the networks take at least SPEC.md's {n}", n = crate::nets::RAW_INPUTS)]
    TooFewInputs(usize),
}

/// Builds a fresh learner of `kind` for observations of `inputs` values (the run's
/// `SimConfig::inputs()`). `seed` fixes the network initialisation and the replay sampling
/// (streams NetworkInit, ActorReplay and CriticReplay of the run seed).
pub fn build(
    kind: MethodKind,
    cfg: &LearnerConfig,
    gamma: f64,
    seed: u64,
    inputs: usize,
) -> Result<Box<dyn Method>, BuildError> {
    cfg.validate()?;
    if inputs < crate::nets::RAW_INPUTS {
        return Err(BuildError::TooFewInputs(inputs));
    }
    if cfg.actor_delta_threshold != 0.0 && kind != MethodKind::CacerDp {
        return Err(BuildError::NotForThisMethod {
            key: "actor_delta_threshold",
            applies_to: "cacer-dp",
            method: kind,
        });
    }
    use crate::methods::cacer::{Cacer, PrioritizedReplay, UniformReplay};
    let rngs = crate::methods::Rngs::new(seed);
    Ok(match kind {
        MethodKind::Imitation => return Err(BuildError::NothingToTrain),
        MethodKind::Cacla => Box::new(crate::methods::cacla::Cacla::new(cfg, gamma, rngs, inputs)),
        MethodKind::Cacer => Box::new(Cacer::<UniformReplay>::new(cfg, gamma, rngs, inputs)?),
        MethodKind::CacerP => Box::new(Cacer::<PrioritizedReplay>::new(cfg, gamma, rngs, inputs)?),
        MethodKind::CacerDp => Box::new(crate::methods::cacer_dp::CacerDp::new(cfg, gamma, rngs, inputs)?),
        MethodKind::Ddpg => Box::new(crate::methods::ddpg::Ddpg::new(cfg, gamma, rngs, inputs)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_an_error() {
        for m in MethodKind::ALL {
            assert_eq!(m.name().parse::<MethodKind>().unwrap(), m);
            assert_eq!(m.paper_name().parse::<MethodKind>().unwrap(), m);
        }
        let e = "cacer-q".parse::<MethodKind>().unwrap_err().to_string();
        assert!(e.contains("cacer-q") && e.contains("cacer-dp"), "{e}");
    }

    #[test]
    fn imitation_and_bad_hyperparameters_do_not_build() {
        let cfg = LearnerConfig::default();
        assert!(matches!(build(MethodKind::Imitation, &cfg, 0.95, 0, 6), Err(BuildError::NothingToTrain)));
        let bad = LearnerConfig { batch: 0, ..Default::default() };
        let e = build(MethodKind::CacerDp, &bad, 0.95, 0, 6).err().unwrap().to_string();
        assert!(e.contains("learner.batch"), "{e}");
        let cacer_dp_only = LearnerConfig { actor_delta_threshold: 1.0, ..Default::default() };
        assert!(build(MethodKind::CacerDp, &cacer_dp_only, 0.95, 0, 6).is_ok());
        let e = build(MethodKind::Cacer, &cacer_dp_only, 0.95, 0, 6).err().unwrap().to_string();
        assert!(e.contains("actor_delta_threshold") && e.contains("cacer-dp only"), "{e}");
        let e = build(MethodKind::Ddpg, &cfg, 0.95, 0, 5).err().unwrap().to_string();
        assert!(e.contains("observations of 5 values") && e.contains("at least SPEC.md's 6"), "{e}");
    }
}
