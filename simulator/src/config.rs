//! Every parameter of the plant and the MDP, with the defaults of SPEC.md.
//!
//! The configuration is what a user writes, so it speaks the user's units: a key that
//! holds degrees ends in `_deg`, one that holds metres in `_m`, and so on. The simulator
//! converts to radians once, when a [`crate::World`] is built. A TOML file may override
//! any subset of keys; unknown keys and out-of-range values are rejected with a message
//! that names the key and the range it must lie in.

use crate::start::Start;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The kinematic model of one UAV (Eq. 1) and its integration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UavConfig {
    /// RK4 inner step (s).
    pub dt_s: f64,
    /// Control period T (s): a new roll setpoint once per period.
    pub control_period_s: f64,
    /// Gravitational acceleration alpha_g (m/s^2).
    pub gravity_m_s2: f64,
}

/// The stochastic terms of Eq. 1, drawn per UAV once per control period (zero-order hold).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Mean airspeed s_bar (m/s).
    pub airspeed_mean_m_s: f64,
    /// Airspeed standard deviation sigma_s (m/s).
    pub airspeed_std_m_s: f64,
    /// Standard deviation of the x-velocity disturbance eta_x (m/s).
    pub eta_x_std_m_s: f64,
    /// Standard deviation of the y-velocity disturbance eta_y (m/s).
    pub eta_y_std_m_s: f64,
    /// Standard deviation of the heading-rate disturbance eta_psi (deg/s).
    pub eta_psi_std_deg_s: f64,
    /// Standard deviation of a roll-rate disturbance eta_phi (deg/s), added to the roll
    /// response of Eq. 1 (phi' = f(phi, r) + eta_phi). Table 1 lists the third disturbance as
    /// eta_phi where Eq. 1 has eta_psi; 0 (SPEC.md) leaves it out. It has a random stream of
    /// its own, so any value leaves every other draw unchanged.
    pub eta_phi_std_deg_s: f64,
    /// How long one draw of the stochastic terms holds: `control_period` (SPEC.md: drawn
    /// once per control period, zero-order hold over its RK4 steps) or `rk4_step` (drawn
    /// anew for every RK4 step of length `uav.dt_s`).
    pub hold: DisturbanceHold,
    /// Mean undamped natural frequency of the roll loop omega_n (rad/s).
    pub omega_n_mean_rad_s: f64,
    /// Standard deviation of omega_n (rad/s).
    pub omega_n_std_rad_s: f64,
    /// Mean damping ratio zeta of the roll loop.
    pub zeta_mean: f64,
    /// Standard deviation of zeta.
    pub zeta_std: f64,
}

/// How long one draw of the disturbances of Eq. 1 is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceHold {
    /// Drawn once per control period and held over its RK4 steps (SPEC.md).
    #[default]
    ControlPeriod,
    /// Drawn anew for every RK4 step.
    Rk4Step,
}

/// Where the reward's separation term reads the distances between UAVs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeparationTerm {
    /// At the end of the control period (SPEC-FLOCK.md).
    #[default]
    PeriodEnd,
    /// At the period's RK4 substep where the term is largest.
    WorstSubstep,
}

/// The MDP of Section 2.2: action space, setpoint clamp and reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MdpConfig {
    /// Bound of the roll command a_r, A = [-bound, +bound] (Eq. 3) (deg).
    pub action_bound_deg: f64,
    /// Bound r_bd of the roll setpoint (Eq. 4) (deg).
    pub roll_bound_deg: f64,
    /// Inner radius d1 of the station-keeping band (m).
    pub d1_m: f64,
    /// Outer radius d2 of the station-keeping band (m).
    pub d2_m: f64,
    /// Tuning parameter omega of the heading term of Eq. 5 (1/m).
    pub omega_per_m: f64,
    /// Discount factor gamma.
    pub gamma: f64,
}

impl MdpConfig {
    /// The parameters of Eq. 5 in the units the reward takes.
    pub fn reward_params(&self) -> crate::mdp::RewardParams {
        crate::mdp::RewardParams { d1: self.d1_m, d2: self.d2_m, omega: self.omega_per_m }
    }

    /// The bound of the roll command a_r (Eq. 3) (rad).
    pub fn action_bound(&self) -> f64 {
        self.action_bound_deg.to_radians()
    }

    /// The bound r_bd of the roll setpoint (Eq. 4) (rad).
    pub fn roll_bound(&self) -> f64 {
        self.roll_bound_deg.to_radians()
    }
}

/// Episode length and the start distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Control periods per training episode N_s.
    pub train_steps: u32,
    /// Control periods per test episode.
    pub test_steps: u32,
    /// Followers start at an offset drawn uniformly from [-h, h]^2 around the leader (m).
    pub start_offset_half_width_m: f64,
    /// A follower's heading starts within +-this of the leader's (deg).
    pub start_heading_spread_deg: f64,
    /// Where the Imitation follower starts a test episode: `at_leader` (SPEC.md) or `random`.
    pub imitation_start: Start,
}

/// Many followers in the leader's plane (`../shared/SPEC-FLOCK.md`). Off by default:
/// SPEC.md's followers fly at different heights and cannot collide.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlockConfig {
    /// Every follower in the leader's plane: neighbour slots in the observation, the
    /// separation term of the reward, the start that keeps followers apart.
    pub same_altitude: bool,
    /// Two UAVs closer than this have collided (m).
    pub d_col_m: f64,
    /// Closer than this is a loss of separation (m); also the reach of the reward's
    /// separation term and of the separation rule.
    pub d_safe_m: f64,
    /// A follower sees the other followers within this range (m).
    pub r_sense_m: f64,
    /// Neighbour slots k in the observation (6 + 5 k network inputs).
    pub neighbours: u32,
    /// Weight c_sep of the reward's separation term.
    pub c_sep: f64,
    /// Where the separation term reads the distances: `period_end` (SPEC-FLOCK.md: at the
    /// end of the control period) or `worst_substep` (the period's RK4 substep with the
    /// largest term: two followers that cross between two decisions pay for it).
    pub separation_term: SeparationTerm,
    /// Gain of the "blind + rule" baseline's separation rule (deg of roll command per unit of
    /// summed weight (1 - d / d_safe)).
    pub rule_gain_deg: f64,
}

/// The most neighbour slots an observation may have.
pub const MAX_NEIGHBOURS: u32 = 8;

/// Values per neighbour slot: (present, dx / 100 m, dy / 100 m, dpsi / pi, phi / pi).
pub const SLOT_WIDTH: usize = 5;

impl Default for FlockConfig {
    fn default() -> Self {
        Self {
            same_altitude: false,
            d_col_m: 3.0,
            d_safe_m: 15.0,
            r_sense_m: 150.0,
            neighbours: 4,
            c_sep: 100.0,
            separation_term: SeparationTerm::PeriodEnd,
            rule_gain_deg: 15.0,
        }
    }
}

/// All parameters of the plant and the MDP.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    pub uav: UavConfig,
    pub disturbance: DisturbanceConfig,
    pub mdp: MdpConfig,
    pub episode: EpisodeConfig,
    pub flock: FlockConfig,
}

impl Default for UavConfig {
    fn default() -> Self {
        Self { dt_s: 0.05, control_period_s: 1.0, gravity_m_s2: 9.8 }
    }
}

/// SPEC.md's sigma_psi: 0.1 rad/s in degrees per second, spelled as the reading file
/// `configs/readings/eta-psi-0.1-rad-s.toml` spells it (18 / pi), so that the default and
/// that reading are the same bits.
pub const ETA_PSI_STD_DEG_S: f64 = 5.729577951308232;

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            airspeed_mean_m_s: 10.0,
            airspeed_std_m_s: 0.8,
            eta_x_std_m_s: 1.0,
            eta_y_std_m_s: 1.0,
            // SPEC.md: 0.1 rad/s, the reading that reproduces the paper's Imitation row
            // (1 deg/s until 2026-12-22: configs/readings/eta-psi-1-deg-s.toml).
            eta_psi_std_deg_s: ETA_PSI_STD_DEG_S,
            eta_phi_std_deg_s: 0.0,
            hold: DisturbanceHold::ControlPeriod,
            omega_n_mean_rad_s: 6.3,
            omega_n_std_rad_s: 0.1,
            zeta_mean: 0.5561,
            zeta_std: 0.01,
        }
    }
}

impl Default for MdpConfig {
    fn default() -> Self {
        Self { action_bound_deg: 15.0, roll_bound_deg: 30.0, d1_m: 40.0, d2_m: 65.0, omega_per_m: 0.05, gamma: 0.95 }
    }
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            train_steps: 30,
            test_steps: 120,
            start_offset_half_width_m: 100.0,
            start_heading_spread_deg: 45.0,
            imitation_start: Start::AtLeader,
        }
    }
}

/// A configuration that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}")]
    Read { path: String, source: std::io::Error },
    #[error("config file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("{key} = {value} is out of range: {allowed}")]
    OutOfRange { key: &'static str, value: String, allowed: String },
    #[error("{key} = {value}: {why}")]
    NotHere { key: &'static str, value: String, why: String },
}

/// An allowed interval for one key; `describe` is what the error message says.
struct Range {
    min: f64,
    min_inclusive: bool,
    max: f64,
    max_inclusive: bool,
}

impl Range {
    const fn at_least(min: f64) -> Self {
        Self { min, min_inclusive: true, max: f64::INFINITY, max_inclusive: false }
    }
    const fn above(min: f64) -> Self {
        Self { min, min_inclusive: false, max: f64::INFINITY, max_inclusive: false }
    }
    const fn between(min: f64, max: f64) -> Self {
        Self { min, min_inclusive: true, max, max_inclusive: true }
    }
    const fn above_to(min: f64, max: f64) -> Self {
        Self { min, min_inclusive: false, max, max_inclusive: true }
    }
    fn contains(&self, v: f64) -> bool {
        let lo = if self.min_inclusive { v >= self.min } else { v > self.min };
        let hi = if self.max_inclusive { v <= self.max } else { v < self.max };
        v.is_finite() && lo && hi
    }
    fn describe(&self) -> String {
        let lo = if self.min_inclusive { ">=" } else { ">" };
        if self.max.is_infinite() {
            format!("must be finite and {lo} {}", self.min)
        } else {
            let hi = if self.max_inclusive { "<=" } else { "<" };
            format!("must be {lo} {} and {hi} {}", self.min, self.max)
        }
    }
}

fn check(key: &'static str, value: f64, range: Range) -> Result<(), ConfigError> {
    if range.contains(value) {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange { key, value: value.to_string(), allowed: range.describe() })
    }
}

/// How deep `extends` may chain (a loop of files ends here with an error).
const MAX_EXTENDS_DEPTH: usize = 16;

/// Reads a configuration file as a TOML table, with the files it names in a top-level
/// `extends = "base.toml"` (or a list of them; paths relative to the file) read first and
/// this file's keys laid over theirs, table by table. So a variant states only what it
/// changes: `extends = "../readings/eta-psi-0.1-rad-s.toml"` plus one `[learner]` key.
pub fn read_layered_toml(path: &Path) -> Result<toml::Table, ConfigError> {
    read_layered(path, 0)
}

fn read_layered(path: &Path, depth: usize) -> Result<toml::Table, ConfigError> {
    let origin = path.display().to_string();
    if depth > MAX_EXTENDS_DEPTH {
        return Err(ConfigError::Parse {
            path: origin,
            message: format!("`extends` chains deeper than {MAX_EXTENDS_DEPTH} files (a loop?)"),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: origin.clone(), source })?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| ConfigError::Parse { path: origin.clone(), message: e.to_string() })?;
    let bases: Vec<String> = match table.remove("extends") {
        None => return Ok(table),
        Some(toml::Value::String(s)) => vec![s],
        Some(toml::Value::Array(a)) => a
            .into_iter()
            .map(|v| match v {
                toml::Value::String(s) => Ok(s),
                other => Err(other),
            })
            .collect::<Result<_, _>>()
            .map_err(|v| ConfigError::Parse {
                path: origin.clone(),
                message: format!("`extends` must name files (strings), found {v}"),
            })?,
        Some(other) => {
            return Err(ConfigError::Parse {
                path: origin,
                message: format!("`extends` must be a file name or a list of them, found {other}"),
            });
        }
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut merged = toml::Table::new();
    for base in bases {
        merge_into(&mut merged, read_layered(&dir.join(base), depth + 1)?);
    }
    merge_into(&mut merged, table);
    Ok(merged)
}

/// Lays `top` over `base`: tables merge key by key, any other value replaces.
fn merge_into(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge_into(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl SimConfig {
    /// Reads a TOML file (and what it `extends`) whose keys override the defaults, and
    /// validates the result.
    pub fn from_toml_file(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let cfg: SimConfig = read_layered_toml(path)?
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse { path: origin, message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads the simulator's sections of a whole run file (whose `[learner]` section belongs
    /// to the learner) and validates them; unknown keys are still errors.
    pub fn from_run_file(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let mut table = read_layered_toml(path)?;
        table.remove("learner");
        let cfg: SimConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse { path: origin, message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses TOML text whose keys override the defaults, and validates the result.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: "<string>".into(), message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML, every key written out (the "config used" of a run).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a SimConfig always serialises")
    }

    /// Checks every key against its allowed range.
    /// What a follower process that learns cannot do: it computes its reward from the
    /// states of control steps (the slice the simulator publishes), so the separation term
    /// read at RK4 substeps is only the in-process trainer's.
    pub fn check_learning_over_processes(&self) -> Result<(), ConfigError> {
        if self.flock.same_altitude && self.flock.separation_term == SeparationTerm::WorstSubstep {
            return Err(ConfigError::NotHere {
                key: "flock.separation_term",
                value: "\"worst_substep\"".into(),
                why: "only the in-process trainer reads the term at RK4 substeps (a follower process sees the states of control steps); train with --in-process or use \"period_end\"".into(),
            });
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let u = &self.uav;
        check("uav.control_period_s", u.control_period_s, Range::above_to(0.0, 3600.0))?;
        check("uav.dt_s", u.dt_s, Range::above_to(0.0, u.control_period_s))?;
        let substeps = u.control_period_s / u.dt_s;
        if (substeps - substeps.round()).abs() > 1e-9 * substeps.max(1.0) || substeps.round() > 1e6 {
            return Err(ConfigError::OutOfRange {
                key: "uav.dt_s",
                value: u.dt_s.to_string(),
                allowed: format!(
                    "must divide uav.control_period_s = {} into a whole number (at most 1e6) of steps",
                    u.control_period_s
                ),
            });
        }
        check("uav.gravity_m_s2", u.gravity_m_s2, Range::above(0.0))?;

        let d = &self.disturbance;
        check("disturbance.airspeed_mean_m_s", d.airspeed_mean_m_s, Range::above(0.0))?;
        // A draw below 10% of the mean is floored (see World); keep that a tail event.
        check("disturbance.airspeed_std_m_s", d.airspeed_std_m_s, Range::between(0.0, d.airspeed_mean_m_s / 3.0))?;
        check("disturbance.eta_x_std_m_s", d.eta_x_std_m_s, Range::at_least(0.0))?;
        check("disturbance.eta_y_std_m_s", d.eta_y_std_m_s, Range::at_least(0.0))?;
        check("disturbance.eta_psi_std_deg_s", d.eta_psi_std_deg_s, Range::at_least(0.0))?;
        check("disturbance.eta_phi_std_deg_s", d.eta_phi_std_deg_s, Range::at_least(0.0))?;
        check("disturbance.omega_n_mean_rad_s", d.omega_n_mean_rad_s, Range::above(0.0))?;
        check("disturbance.omega_n_std_rad_s", d.omega_n_std_rad_s, Range::between(0.0, d.omega_n_mean_rad_s / 3.0))?;
        check("disturbance.zeta_mean", d.zeta_mean, Range::above(0.0))?;
        check("disturbance.zeta_std", d.zeta_std, Range::between(0.0, d.zeta_mean / 3.0))?;
        // RK4 is stable for the roll loop only while omega_n * dt stays well inside its
        // stability region (|lambda dt| < ~2.8); demand a margin over the fastest draw.
        let fastest = d.omega_n_mean_rad_s + 4.0 * d.omega_n_std_rad_s;
        if fastest * u.dt_s > 1.0 {
            return Err(ConfigError::OutOfRange {
                key: "uav.dt_s",
                value: u.dt_s.to_string(),
                allowed: format!(
                    "must be <= 1 / (omega_n_mean + 4 omega_n_std) = {:.4} s for a stable RK4 roll loop",
                    1.0 / fastest
                ),
            });
        }

        let m = &self.mdp;
        check("mdp.action_bound_deg", m.action_bound_deg, Range::above_to(0.0, 90.0))?;
        check("mdp.roll_bound_deg", m.roll_bound_deg, Range::above_to(0.0, 75.0))?;
        check("mdp.d1_m", m.d1_m, Range::at_least(0.0))?;
        if !(m.d2_m.is_finite() && m.d2_m > m.d1_m) {
            return Err(ConfigError::OutOfRange {
                key: "mdp.d2_m",
                value: m.d2_m.to_string(),
                allowed: format!("must be finite and > mdp.d1_m = {}", m.d1_m),
            });
        }
        check("mdp.omega_per_m", m.omega_per_m, Range::at_least(0.0))?;
        check("mdp.gamma", m.gamma, Range::between(0.0, 1.0))?;

        let e = &self.episode;
        if e.train_steps == 0 {
            return Err(ConfigError::OutOfRange {
                key: "episode.train_steps",
                value: "0".into(),
                allowed: "must be >= 1".into(),
            });
        }
        if e.test_steps == 0 {
            return Err(ConfigError::OutOfRange {
                key: "episode.test_steps",
                value: "0".into(),
                allowed: "must be >= 1".into(),
            });
        }
        check("episode.start_offset_half_width_m", e.start_offset_half_width_m, Range::at_least(0.0))?;
        check("episode.start_heading_spread_deg", e.start_heading_spread_deg, Range::between(0.0, 180.0))?;

        let f = &self.flock;
        check("flock.d_col_m", f.d_col_m, Range::at_least(0.0))?;
        if !(f.d_safe_m.is_finite() && f.d_safe_m > f.d_col_m) {
            return Err(ConfigError::OutOfRange {
                key: "flock.d_col_m",
                value: f.d_col_m.to_string(),
                allowed: format!(
                    "must be < flock.d_safe_m = {} (a collision is the worst loss of separation)",
                    f.d_safe_m
                ),
            });
        }
        check("flock.r_sense_m", f.r_sense_m, Range::above(0.0))?;
        check("flock.c_sep", f.c_sep, Range::at_least(0.0))?;
        check("flock.rule_gain_deg", f.rule_gain_deg, Range::between(0.0, 90.0))?;
        if f.neighbours > MAX_NEIGHBOURS || (f.same_altitude && f.neighbours == 0) {
            return Err(ConfigError::OutOfRange {
                key: "flock.neighbours",
                value: f.neighbours.to_string(),
                allowed: format!("must be between 1 and {MAX_NEIGHBOURS} (with flock.same_altitude)"),
            });
        }
        Ok(())
    }

    /// The width of a follower's observation, the networks' input: SPEC.md's 6, or with
    /// `flock.same_altitude` 6 + 5 k (SPEC-FLOCK.md's neighbour slots).
    pub fn inputs(&self) -> usize {
        if self.flock.same_altitude { 6 + SLOT_WIDTH * self.flock.neighbours as usize } else { 6 }
    }

    /// RK4 substeps per control period.
    pub fn substeps(&self) -> u32 {
        (self.uav.control_period_s / self.uav.dt_s).round() as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        SimConfig::from_toml_str(text).unwrap_err().to_string()
    }

    #[test]
    fn defaults_are_valid_and_match_spec() {
        let c = SimConfig::default();
        c.validate().unwrap();
        assert_eq!(c.substeps(), 20);
        assert_eq!(c.mdp.d1_m, 40.0);
        assert_eq!(c.mdp.d2_m, 65.0);
        assert_eq!(c.disturbance.zeta_mean, 0.5561);
    }

    #[test]
    fn partial_override_keeps_other_defaults() {
        let c = SimConfig::from_toml_str("[mdp]\nd2_m = 70\n").unwrap();
        assert_eq!(c.mdp.d2_m, 70.0);
        assert_eq!(c.mdp.d1_m, 40.0);
        assert_eq!(c.uav, UavConfig::default());
    }

    #[test]
    fn unknown_key_is_named() {
        let m = err("[mdp]\nd3_m = 70\n");
        assert!(m.contains("d3_m"), "{m}");
        let m = err("[wind]\nspeed = 3\n");
        assert!(m.contains("wind"), "{m}");
    }

    #[test]
    fn negative_dt_is_rejected() {
        let m = err("[uav]\ndt_s = -0.05\n");
        assert!(m.contains("uav.dt_s") && m.contains("> 0"), "{m}");
    }

    #[test]
    fn dt_must_divide_the_period() {
        let m = err("[uav]\ndt_s = 0.3\n");
        assert!(m.contains("uav.dt_s") && m.contains("whole number"), "{m}");
    }

    #[test]
    fn negative_sigma_is_rejected() {
        let m = err("[disturbance]\neta_x_std_m_s = -1\n");
        assert!(m.contains("disturbance.eta_x_std_m_s") && m.contains(">= 0"), "{m}");
    }

    #[test]
    fn d1_not_below_d2_is_rejected() {
        let m = err("[mdp]\nd1_m = 65\nd2_m = 65\n");
        assert!(m.contains("mdp.d2_m") && m.contains("mdp.d1_m"), "{m}");
    }

    #[test]
    fn wrong_type_is_named() {
        let m = err("[episode]\ntrain_steps = \"thirty\"\n");
        assert!(m.contains("train_steps"), "{m}");
    }

    #[test]
    fn readings_switches_parse_and_bad_values_are_named() {
        let c = SimConfig::from_toml_str(
            "[disturbance]\nhold = \"rk4_step\"\neta_phi_std_deg_s = 1\n[episode]\nimitation_start = \"random\"\n",
        )
        .unwrap();
        assert_eq!(c.disturbance.hold, DisturbanceHold::Rk4Step);
        assert_eq!(c.episode.imitation_start, Start::Random);
        let d = SimConfig::default();
        assert_eq!((d.disturbance.hold, d.episode.imitation_start), (DisturbanceHold::ControlPeriod, Start::AtLeader));
        let m = err("[disturbance]\nhold = \"sometimes\"\n");
        assert!(m.contains("sometimes") && m.contains("rk4_step"), "{m}");
        let m = err("[disturbance]\neta_phi_std_deg_s = -1\n");
        assert!(m.contains("disturbance.eta_phi_std_deg_s"), "{m}");
    }

    #[test]
    fn a_file_extends_its_base_and_overrides_key_by_key() {
        let dir = std::env::temp_dir().join(format!("flock-extends-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("readings")).unwrap();
        std::fs::write(dir.join("readings/base.toml"), "[disturbance]\neta_psi_std_deg_s = 5.73\neta_x_std_m_s = 2\n")
            .unwrap();
        std::fs::write(
            dir.join("variant.toml"),
            "extends = \"readings/base.toml\"\n[disturbance]\neta_x_std_m_s = 3\n",
        )
        .unwrap();
        let c = SimConfig::from_toml_file(&dir.join("variant.toml")).unwrap();
        assert_eq!((c.disturbance.eta_psi_std_deg_s, c.disturbance.eta_x_std_m_s), (5.73, 3.0));
        assert_eq!(c.disturbance.eta_y_std_m_s, 1.0);
        // A loop is an error that says so, not a stack overflow.
        std::fs::write(dir.join("loop.toml"), "extends = \"loop.toml\"\n").unwrap();
        let m = SimConfig::from_toml_file(&dir.join("loop.toml")).unwrap_err().to_string();
        assert!(m.contains("extends") && m.contains("loop"), "{m}");
        std::fs::write(dir.join("missing.toml"), "extends = \"nowhere.toml\"\n").unwrap();
        let m = SimConfig::from_toml_file(&dir.join("missing.toml")).unwrap_err().to_string();
        assert!(m.contains("nowhere.toml"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_flock_section_is_off_by_default_and_its_bad_values_are_named() {
        let d = SimConfig::default();
        assert!(!d.flock.same_altitude);
        assert_eq!(d.inputs(), 6);
        let c = SimConfig::from_toml_str("[flock]\nsame_altitude = true\n").unwrap();
        assert_eq!((c.inputs(), c.flock.d_col_m, c.flock.d_safe_m, c.flock.r_sense_m), (26, 3.0, 15.0, 150.0));
        let c = SimConfig::from_toml_str("[flock]\nsame_altitude = true\nneighbours = 2\n").unwrap();
        assert_eq!(c.inputs(), 16);
        let m = err("[flock]\nsame_altitude = true\nneighbours = 0\n");
        assert!(m.contains("flock.neighbours"), "{m}");
        let m = err("[flock]\nneighbours = 9\n");
        assert!(m.contains("flock.neighbours"), "{m}");
        let m = err("[flock]\nd_col_m = 15\n");
        assert!(m.contains("flock.d_col_m") && m.contains("flock.d_safe_m"), "{m}");
        let m = err("[flock]\nd_safe_m = 2\n");
        assert!(m.contains("flock.d_col_m"), "{m}");
        let m = err("[flock]\nsame_altitud = true\n");
        assert!(m.contains("same_altitud"), "{m}");
    }

    #[test]
    fn round_trips_through_toml() {
        let c = SimConfig::default();
        let back = SimConfig::from_toml_str(&c.to_toml()).unwrap();
        assert_eq!(c, back);
    }
}
