//! Hyperparameters of the learning methods, with SPEC.md's defaults.

use serde::{Deserialize, Serialize};

/// Everything a method and the trainer need beyond the simulator's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// Mini-batch size N_b.
    pub batch: usize,
    /// Replay capacity N (D and D2; D1 holds N / 2).
    pub capacity: usize,
    /// Learner updates per environment transition.
    pub replay_ratio: f64,
    /// Threads for one update: 2 splits every large product of the networks' passes
    /// between two threads (CACER-DP: its actor and critic halves side by side); the same
    /// results as 1, bit for bit.
    pub threads: usize,
    /// Rewards enter the critic multiplied by this.
    pub reward_scale: f64,
    /// Priority exponent lambda (Eq. 10).
    pub lambda: f64,
    /// Priority floor epsilon (Eqs. 11 and 13).
    pub priority_eps: f64,
    /// Importance exponent eta at the start of training (Eq. 12).
    pub eta_start: f64,
    /// Importance exponent eta after annealing.
    pub eta_end: f64,
    /// Environment transitions over which eta anneals linearly.
    pub eta_anneal_transitions: u64,
    /// tau of the running TD variance (Eq. 14).
    pub variance_tau: f64,
    /// Eq. 13 divides by the bias-corrected variance var_t / (1 - (1 - tau)^t) (SPEC.md);
    /// false reads it literally, by the raw var_t from var_0 = 0 (early priorities up to
    /// 1 / sqrt(tau)).
    pub variance_bias_correction: bool,
    /// CACER-DP's actor learns from the D1 tuples whose TD error exceeds this many running TD
    /// standard deviations (Eq. 14's variance, bias-corrected); 0 is Algorithm 3's delta > 0.
    /// Not in the paper: issue 23's test of whether noisy TD-error signs hold the actor back.
    pub actor_delta_threshold: f64,
    /// Soft-update rate of DDPG's target networks.
    pub target_tau: f64,
    /// Exploration sigma at the start, in actor-output units ([-1, 1]; 0.25 = 3.75 deg).
    pub sigma_start: f64,
    /// Actor step size alpha at the start.
    pub alpha_start: f64,
    /// Critic step size beta at the start.
    pub beta_start: f64,
    /// sigma, alpha, beta are multiplied by this every `decay_every_episodes` episodes ...
    pub decay: f64,
    /// Follower-episodes between two decays (100).
    pub decay_every_episodes: u64,
    /// ... and never fall below these.
    pub sigma_min: f64,
    /// Floor of the actor step size alpha.
    pub alpha_min: f64,
    /// Floor of the critic step size beta.
    pub beta_min: f64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            batch: 32,
            capacity: 100_000,
            replay_ratio: 1.0,
            threads: 1,
            reward_scale: 1.0,
            lambda: 0.6,
            priority_eps: 0.01,
            eta_start: 0.4,
            eta_end: 1.0,
            eta_anneal_transitions: 600_000,
            variance_tau: 0.001,
            variance_bias_correction: true,
            actor_delta_threshold: 0.0,
            target_tau: 0.001,
            sigma_start: 0.25,
            alpha_start: 0.01,
            beta_start: 0.001,
            decay: 0.99,
            decay_every_episodes: 100,
            sigma_min: 0.025,
            alpha_min: 0.001,
            beta_min: 0.0001,
        }
    }
}

/// A hyperparameter outside its allowed range.
#[derive(Debug, Clone, thiserror::Error)]
#[error("learner.{key} = {value} is out of range: {allowed}")]
pub struct InvalidHyperparameter {
    /// The key under `[learner]`.
    pub key: &'static str,
    /// The value given.
    pub value: String,
    /// The range it must be in.
    pub allowed: String,
}

fn bad(key: &'static str, value: impl ToString, allowed: impl Into<String>) -> InvalidHyperparameter {
    InvalidHyperparameter { key, value: value.to_string(), allowed: allowed.into() }
}

fn finite_in(key: &'static str, v: f64, lo: f64, hi: f64, lo_open: bool) -> Result<(), InvalidHyperparameter> {
    let lo_ok = if lo_open { v > lo } else { v >= lo };
    if v.is_finite() && lo_ok && v <= hi {
        Ok(())
    } else {
        let op = if lo_open { ">" } else { ">=" };
        Err(bad(key, v, format!("must be {op} {lo} and <= {hi}")))
    }
}

impl LearnerConfig {
    /// Checks every hyperparameter's range (and capacity >= 2 x batch, so that D1 fits a
    /// batch); methods are built only from a valid one.
    pub fn validate(&self) -> Result<(), InvalidHyperparameter> {
        if self.batch == 0 || self.batch > 65_536 {
            return Err(bad("batch", self.batch, "must be >= 1 and <= 65536"));
        }
        if self.capacity < 2 * self.batch {
            // D1 holds capacity / 2 and must fit one batch.
            return Err(bad("capacity", self.capacity, format!("must be >= 2 x batch = {}", 2 * self.batch)));
        }
        if self.capacity > 100_000_000 {
            return Err(bad("capacity", self.capacity, "must be <= 100000000"));
        }
        if !(1..=2).contains(&self.threads) {
            return Err(bad("threads", self.threads, "must be 1 or 2"));
        }
        finite_in("replay_ratio", self.replay_ratio, 0.0, 1000.0, true)?;
        finite_in("reward_scale", self.reward_scale, 0.0, 1e6, true)?;
        finite_in("lambda", self.lambda, 0.0, 10.0, false)?;
        finite_in("priority_eps", self.priority_eps, 0.0, 1e6, true)?;
        finite_in("eta_start", self.eta_start, 0.0, 1.0, false)?;
        finite_in("eta_end", self.eta_end, 0.0, 1.0, false)?;
        finite_in("variance_tau", self.variance_tau, 0.0, 1.0, true)?;
        finite_in("target_tau", self.target_tau, 0.0, 1.0, true)?;
        finite_in("actor_delta_threshold", self.actor_delta_threshold, 0.0, 100.0, false)?;
        finite_in("sigma_start", self.sigma_start, 0.0, 10.0, false)?;
        finite_in("alpha_start", self.alpha_start, 0.0, 10.0, true)?;
        finite_in("beta_start", self.beta_start, 0.0, 10.0, true)?;
        finite_in("decay", self.decay, 0.0, 1.0, true)?;
        if self.decay_every_episodes == 0 {
            return Err(bad("decay_every_episodes", 0, "must be >= 1"));
        }
        finite_in("sigma_min", self.sigma_min, 0.0, self.sigma_start, false)?;
        finite_in("alpha_min", self.alpha_min, 0.0, self.alpha_start, false)?;
        finite_in("beta_min", self.beta_min, 0.0, self.beta_start, false)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_spec_and_valid() {
        let c = LearnerConfig::default();
        c.validate().unwrap();
        assert_eq!((c.batch, c.capacity), (32, 100_000));
        assert_eq!((c.sigma_start, c.alpha_start, c.beta_start), (0.25, 0.01, 0.001));
    }

    #[test]
    fn impossible_values_are_named() {
        let cases: [(LearnerConfig, &str); 4] = [
            (LearnerConfig { batch: 0, ..Default::default() }, "learner.batch"),
            (LearnerConfig { capacity: 40, ..Default::default() }, "learner.capacity"),
            (LearnerConfig { lambda: -0.1, ..Default::default() }, "learner.lambda"),
            (LearnerConfig { replay_ratio: f64::NAN, ..Default::default() }, "learner.replay_ratio"),
        ];
        for (c, key) in cases {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(key), "{e}");
        }
    }
}
