//! The one configuration file of a run: the simulator's sections and the learner's.

use crate::config::LearnerConfig;
use serde::{Deserialize, Serialize};
use simulator::SimConfig;
use simulator::config::{DisturbanceConfig, EpisodeConfig, FlockConfig, MdpConfig, UavConfig};
use std::path::Path;

/// `[uav]`, `[disturbance]`, `[mdp]`, `[episode]`, `[flock]` (see `SimConfig`) and `[learner]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// `[uav]`: the RK4 step, the control period (s) and gravity.
    pub uav: UavConfig,
    /// `[disturbance]`: the stochastic terms of Eq. 1.
    pub disturbance: DisturbanceConfig,
    /// `[mdp]`: Eqs. 3 to 5 (action and roll bounds, the band d1..d2, omega) and gamma.
    pub mdp: MdpConfig,
    /// `[episode]`: control periods per training and test episode, and the starts.
    pub episode: EpisodeConfig,
    /// `[flock]`: many followers in one plane (SPEC-FLOCK.md; off by default).
    pub flock: FlockConfig,
    /// `[learner]`: the methods' hyperparameters.
    pub learner: LearnerConfig,
}

/// Why a run configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunConfigError {
    /// Not TOML, or not the keys of a run configuration.
    #[error("config file {path}: {message}")]
    Parse {
        /// The file (or the origin given for a string).
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A file cannot be read, or a simulator value is out of range.
    #[error(transparent)]
    Sim(#[from] simulator::ConfigError),
    /// A learner hyperparameter is out of range.
    #[error(transparent)]
    Learner(#[from] crate::config::InvalidHyperparameter),
}

impl RunConfig {
    /// Parses and validates `text`; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RunConfigError> {
        let cfg: RunConfig =
            toml::from_str(text).map_err(|e| RunConfigError::Parse { path: origin.into(), message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a run file, with the files it `extends` laid under it (see
    /// `simulator::config::read_layered_toml`).
    pub fn from_toml_file(path: &Path) -> Result<Self, RunConfigError> {
        let origin = path.display().to_string();
        let cfg: RunConfig = simulator::config::read_layered_toml(path)?
            .try_into()
            .map_err(|e: toml::de::Error| RunConfigError::Parse { path: origin, message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The defaults, or the defaults overridden by `path`.
    pub fn load(path: Option<&Path>) -> Result<Self, RunConfigError> {
        match path {
            Some(p) => Self::from_toml_file(p),
            None => Ok(Self::default()),
        }
    }

    /// Checks every section's ranges.
    pub fn validate(&self) -> Result<(), RunConfigError> {
        self.sim().validate()?;
        self.learner.validate()?;
        Ok(())
    }

    /// The simulator's part of the configuration.
    pub fn sim(&self) -> SimConfig {
        SimConfig {
            uav: self.uav.clone(),
            disturbance: self.disturbance.clone(),
            mdp: self.mdp.clone(),
            episode: self.episode.clone(),
            flock: self.flock.clone(),
        }
    }

    /// The configuration as TOML (every key, defaults included).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a RunConfig always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_of_both_parts_parse_and_errors_name_keys() {
        let c = RunConfig::from_toml_str("[mdp]\nd2_m = 70\n[learner]\nbatch = 64\n", "t").unwrap();
        assert_eq!((c.mdp.d2_m, c.learner.batch), (70.0, 64));
        let e = RunConfig::from_toml_str("[learner]\nbatchsize = 64\n", "t").unwrap_err().to_string();
        assert!(e.contains("batchsize"), "{e}");
        let e = RunConfig::from_toml_str("[learner]\nlambda = -1\n", "t").unwrap_err().to_string();
        assert!(e.contains("learner.lambda"), "{e}");
        let e = RunConfig::from_toml_str("[uav]\ndt_s = 0\n", "t").unwrap_err().to_string();
        assert!(e.contains("uav.dt_s"), "{e}");
        let back = RunConfig::from_toml_str(&c.to_toml(), "t").unwrap();
        assert_eq!(back, c);
        let c = RunConfig::from_toml_str("[flock]\nsame_altitude = true\nneighbours = 3\n", "t").unwrap();
        assert_eq!(c.sim().inputs(), 21);
        let e = RunConfig::from_toml_str("[flock]\nd_col_m = 20\n", "t").unwrap_err().to_string();
        assert!(e.contains("flock.d_col_m"), "{e}");
    }

    /// SPEC.md's default environment is the calibrated reading, to the bit (so runs under
    /// the default and under `--config configs/readings/eta-psi-0.1-rad-s.toml` are one
    /// experiment), and the old default stays available under its own name.
    #[test]
    fn the_default_is_the_calibrated_reading_and_one_degree_per_second_is_a_file() {
        let readings = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/readings");
        let load = |f: &str| RunConfig::load(Some(&readings.join(f))).unwrap();
        let default = RunConfig::default();
        assert_eq!(load("eta-psi-0.1-rad-s.toml").to_toml(), default.to_toml());
        assert_eq!(load("spec.toml").to_toml(), default.to_toml());
        assert!((default.disturbance.eta_psi_std_deg_s.to_radians() - 0.1).abs() < 1e-15);
        let old = load("eta-psi-1-deg-s.toml");
        assert_eq!(old.disturbance.eta_psi_std_deg_s, 1.0);
        assert_eq!(RunConfig { disturbance: default.disturbance.clone(), ..old }.to_toml(), default.to_toml());
    }
}
