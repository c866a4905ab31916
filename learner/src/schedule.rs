//! The schedules of SPEC.md: sigma, alpha, beta decay by 0.99 every 100 episodes down to
//! their floors; eta anneals linearly over transitions.

use crate::config::LearnerConfig;

/// The values in force at one moment of training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Exploration sigma (actor-output units).
    pub sigma: f64,
    /// Actor step size.
    pub alpha: f64,
    /// Critic step size.
    pub beta: f64,
    /// Importance exponent (Eq. 12).
    pub eta: f64,
}

impl Schedule {
    /// After `episodes` completed training episodes and `transitions` environment transitions.
    pub fn at(cfg: &LearnerConfig, episodes: u64, transitions: u64) -> Schedule {
        let k = (episodes / cfg.decay_every_episodes) as i32;
        let f = cfg.decay.powi(k);
        let frac = (transitions as f64 / cfg.eta_anneal_transitions.max(1) as f64).min(1.0);
        Schedule {
            sigma: (cfg.sigma_start * f).max(cfg.sigma_min),
            alpha: (cfg.alpha_start * f).max(cfg.alpha_min),
            beta: (cfg.beta_start * f).max(cfg.beta_min),
            eta: cfg.eta_start + (cfg.eta_end - cfg.eta_start) * frac,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decays_every_hundred_episodes_to_the_floor() {
        let c = LearnerConfig::default();
        let s0 = Schedule::at(&c, 0, 0);
        assert_eq!((s0.sigma, s0.alpha, s0.beta, s0.eta), (0.25, 0.01, 0.001, 0.4));
        assert_eq!(Schedule::at(&c, 99, 0).sigma, 0.25);
        assert!((Schedule::at(&c, 100, 0).sigma - 0.2475).abs() < 1e-15);
        assert!((Schedule::at(&c, 250, 0).alpha - 0.01 * 0.99f64.powi(2)).abs() < 1e-15);
        // 0.99^k reaches 0.1 after k = 230 blocks (23,000 episodes).
        let late = Schedule::at(&c, 50_000, 0);
        assert_eq!((late.sigma, late.alpha, late.beta), (0.025, 0.001, 0.0001));
    }

    #[test]
    fn eta_anneals_linearly_then_holds() {
        let c = LearnerConfig::default();
        assert!((Schedule::at(&c, 0, 300_000).eta - 0.7).abs() < 1e-12);
        assert_eq!(Schedule::at(&c, 0, 600_000).eta, 1.0);
        assert_eq!(Schedule::at(&c, 0, 6_000_000).eta, 1.0);
    }
}
