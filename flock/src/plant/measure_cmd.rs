//! `flock plant measure`: flies the JSBSim plant (lockstep, faster than real time) straight
//! and through roll steps, and fits the kinematic model's airspeed, omega_n and zeta to it.
//! Leaves `plant-profile.toml` (the profile), `kinematic-profile.toml` (a `--config` file that
//! trains the kinematic model matched to the plant), `roll-steps.csv` (the trace with the
//! fitted model's roll beside it) and the plant's log in the output folder.

use anyhow::{Context, Result, ensure};
use plant::{PlantOptions, PlantProfile, measure};
use simulator::SimConfig;
use std::io::Write;
use std::path::PathBuf;

/// The flags of `flock plant measure`.
#[derive(Debug, clap::Args)]
pub struct MeasureArgs {
    /// Output folder [default: runs/plant-<time>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The plant's initial airspeed (m/s); the c172x flies level from about 37 to 58.
    #[arg(long, default_value_t = 40.0)]
    pub speed_mps: f64,
    /// Altitude above the origin (m).
    #[arg(long, default_value_t = 100.0)]
    pub alt_m: f64,
    /// The Python interpreter with jsbsim and pymavlink.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// The kinematic environment the profile is matched from [default: SPEC.md's]: its
    /// disturbances, band and reward, lengths then scaled to the plant's airspeed (e.g. a
    /// reading of configs/readings/).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Measures the plant and writes the profiles and the trace into the output folder.
pub fn run(a: MeasureArgs) -> Result<()> {
    ensure!(
        a.speed_mps.is_finite() && (25.0..=70.0).contains(&a.speed_mps),
        "--speed-mps {} is outside what the c172x flies (25-70 m/s)",
        a.speed_mps
    );
    ensure!(a.alt_m.is_finite() && (30.0..=3000.0).contains(&a.alt_m), "--alt-m must be 30-3000 m");
    let base = crate::config::load_config(a.config.as_ref())?.sim();
    let out = a.out.unwrap_or_else(|| PathBuf::from("runs").join(crate::run_id::new_run_id("plant")));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let o = PlantOptions { speed_mps: a.speed_mps, alt_m: a.alt_m, python: a.python, ..PlantOptions::local(&out)? };
    eprintln!("flying the JSBSim plant in lockstep: straight, then roll steps of +-15 and +-30 deg ...");
    let (profile, trace, fit) = measure(&o)?;
    std::fs::write(out.join("plant-profile.toml"), toml::to_string(&profile)?)?;
    let matched = matched_config(&profile, &base);
    matched.validate().context("the matched kinematic profile")?;
    let k = profile.airspeed_mps / base.disturbance.airspeed_mean_m_s;
    std::fs::write(
        out.join("kinematic-profile.toml"),
        format!(
            "# The kinematic model matched to the JSBSim plant by `flock plant measure`: the plant's\n\
             # airspeed and fitted roll loop; lengths scaled by k = {k:.3} (airspeed / {:.0} m/s of\n\
             # the base environment, {}).\n\
             # Train with it: flock train --config <this file>\n{}",
            base.disturbance.airspeed_mean_m_s,
            a.config.as_ref().map_or("SPEC.md's".to_string(), |p| p.display().to_string()),
            matched.to_toml()
        ),
    )?;
    let model = plant::fit::simulate(fit.omega_n, fit.zeta, &trace);
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("roll-steps.csv"))?);
    writeln!(csv, "t_s,setpoint_deg,roll_deg,model_roll_deg")?;
    let d = f64::to_degrees;
    for (i, m) in model.iter().enumerate() {
        writeln!(csv, "{:.3},{:.4},{:.4},{:.4}", trace.t[i], d(trace.setpoint[i]), d(trace.roll[i]), d(*m))?;
    }
    csv.flush()?;
    println!("{}", serde_json::to_string(&profile)?);
    eprintln!(
        "airspeed {:.2} m/s (sd {:.2}), omega_n {:.2} rad/s, zeta {:.3}, model roll error {:.2} deg RMS -> {}",
        profile.airspeed_mps,
        profile.airspeed_sd_mps,
        profile.omega_n,
        profile.zeta,
        profile.roll_rms_deg,
        out.join("plant-profile.toml").display()
    );
    Ok(())
}

/// The kinematic model matched to the plant: the plant's airspeed and fitted roll loop, and
/// every length scaled by k = airspeed / `base`'s mean airspeed, i.e. by the distance flown
/// in one control period. The band (d1, d2), the start offsets and the wind-like velocity
/// disturbances are multiplied by k, the reward's omega (per metre) divided by it, and the
/// airspeed and roll-loop spreads keep their relative size; angles, the roll bounds and the
/// control period stay as they are. (Turn radii grow with k^2, not k: at 40 m/s a follower
/// needs more of its band to turn, which the training on this profile has to learn.)
pub fn matched_config(p: &PlantProfile, base: &SimConfig) -> SimConfig {
    let mut c = base.clone();
    let k = p.airspeed_mps / base.disturbance.airspeed_mean_m_s;
    let d = &mut c.disturbance;
    d.airspeed_std_m_s *= k;
    d.airspeed_mean_m_s = p.airspeed_mps;
    d.eta_x_std_m_s *= k;
    d.eta_y_std_m_s *= k;
    d.omega_n_std_rad_s *= p.omega_n / d.omega_n_mean_rad_s;
    d.omega_n_mean_rad_s = p.omega_n;
    d.zeta_std *= p.zeta / d.zeta_mean;
    d.zeta_mean = p.zeta;
    c.mdp.d1_m *= k;
    c.mdp.d2_m *= k;
    c.mdp.omega_per_m /= k;
    c.episode.start_offset_half_width_m *= k;
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matched_profile_scales_lengths_with_the_speed() {
        let p = PlantProfile {
            airspeed_mps: 40.0,
            airspeed_sd_mps: 0.01,
            omega_n: 2.73,
            zeta: 0.83,
            roll_rms_deg: 1.0,
            started_at_mps: 40.0,
        };
        let base = SimConfig::default();
        let c = matched_config(&p, &base);
        assert!(c.validate().is_ok());
        assert_eq!((c.mdp.d1_m, c.mdp.d2_m), (4.0 * base.mdp.d1_m, 4.0 * base.mdp.d2_m));
        assert_eq!(c.disturbance.airspeed_mean_m_s, 40.0);
        assert!((c.disturbance.airspeed_std_m_s - 4.0 * base.disturbance.airspeed_std_m_s).abs() < 1e-12);
        assert_eq!((c.disturbance.omega_n_mean_rad_s, c.disturbance.zeta_mean), (2.73, 0.83));
        assert!((c.mdp.omega_per_m * 4.0 - base.mdp.omega_per_m).abs() < 1e-12);
        assert_eq!(
            (c.mdp.roll_bound_deg, c.uav.control_period_s),
            (base.mdp.roll_bound_deg, base.uav.control_period_s)
        );
        // And it reads back as a --config file.
        assert_eq!(SimConfig::from_toml_str(&c.to_toml()).unwrap(), c);
    }
}
