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

/// The subcommands of `flock plant`.
#[derive(Debug, clap::Subcommand)]
pub enum PlantCommand {
    /// Measure the plant's straight-flight airspeed and roll step response; fit the model.
    Measure(MeasureArgs),
    /// Fly the formation on the plant: a leader and N followers, each a JSBSim c172x over
    /// MAVLink, in lockstep, with a mission and a follower policy; leaves flight.csv,
    /// recording.mcap, the figures and summary.json in a run folder.
    Fly(FlyArgs),
    /// The paper's Section 4.3 experiment: the leader and follower processes fly a plant
    /// each over MAVLink, real-time paced (or --speedup); MISSION, OFFBOARD 120 s, RETURN;
    /// the leader on another host with --role leader|followers (its broadcast over Zenoh).
    Formation(crate::plant::formation_cmd::FormationArgs),
}

/// The flags of `flock plant fly`.
#[derive(Debug, clap::Args)]
pub struct FlyArgs {
    /// Follower policy: a policy file, or imitation, random, hold:<deg>.
    #[arg(long, default_value = "imitation")]
    pub policy: String,
    /// Leader mission: random (the paper's random roll commands) or racetrack.
    #[arg(long, value_enum, default_value_t = leader::MissionKind::Random)]
    pub mission: leader::MissionKind,
    /// Followers, one plant each (UAV ids 1..=N).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub followers: u32,
    /// Control steps (one control period each).
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub steps: u32,
    /// The kinematic profile the policy was trained on (`kinematic-profile.toml` of `flock
    /// plant measure`): its airspeed, band and control period [default: SPEC.md's, 10 m/s].
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How far behind the leader the followers start, in outer band radii.
    #[arg(long, default_value_t = 1.5)]
    pub start_behind: f64,
    /// Test seed of the flight: the leader's random roll commands, a random policy's draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder [default: runs/plant-fly-<time>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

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

/// Runs one plant subcommand.
pub fn run(c: PlantCommand) -> Result<()> {
    // Ctrl-C or SIGTERM stops the plants with flock (they end with their parent).
    crate::interrupt::install(false);
    match c {
        PlantCommand::Measure(a) => measure_cmd(a),
        PlantCommand::Fly(a) => fly_cmd(a),
        PlantCommand::Formation(a) => crate::plant::formation_cmd::run(a),
    }
}

fn measure_cmd(a: MeasureArgs) -> Result<()> {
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

fn fly_cmd(a: FlyArgs) -> Result<()> {
    let cfg = crate::config::load_config(a.config.as_ref())?.sim();
    ensure!(
        (25.0..=70.0).contains(&cfg.disturbance.airspeed_mean_m_s),
        "the profile's airspeed {} m/s is not one the c172x flies (25-70 m/s): give the \
         kinematic-profile.toml of flock plant measure with --config",
        cfg.disturbance.airspeed_mean_m_s
    );
    ensure!(a.start_behind.is_finite() && (0.0..=20.0).contains(&a.start_behind), "--start-behind must be 0-20");
    let policy = follower::PolicyKind::parse_or_load(&a.policy, &cfg)?;
    let mission = a.mission;
    let out = a.out.unwrap_or_else(|| PathBuf::from("runs").join(crate::run_id::new_run_id("plant-fly")));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("config.toml"), cfg.to_toml())?;
    let flight = crate::plant::plant_fly::PlantFlight {
        followers: a.followers as usize,
        steps: a.steps,
        policy,
        mission,
        seed: a.seed,
        start_behind_d2: a.start_behind,
    };
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("flight.csv"))?);
    writeln!(csv, "{}", crate::rollout::CSV_HEADER)?;
    let mut rec =
        recording::Recorder::create(&out.join("recording.mcap"), simulator_process::record::record_config(&cfg))?;
    let mut score = crate::plant::plant_fly::StationScore::default();
    let mut separation = crate::plant::plant_fly::PlantSeparation::default();
    eprintln!("flying {} follower(s) and the leader on the JSBSim plant for {} steps ...", a.followers, a.steps);
    let start = crate::plant::plant_fly::fly(&cfg, &flight, &out.join("plant"), &mut |f| {
        crate::rollout::write_frame(&mut csv, f)?;
        // In one plane: each follower's nearest UAV in the recording, and the measures.
        let mut f = f.clone();
        if cfg.flock.same_altitude {
            separation.add(&cfg, &mut f, true);
        }
        let f = &f;
        rec.frame(f)?;
        score.add(&cfg, f);
        Ok(())
    })?;
    csv.flush()?;
    drop(csv);
    rec.finish()?;
    let figures = crate::plot_cmd::plot_file(&out.join("flight.csv"), &out, crate::plot_cmd::PlotConfig::of(&cfg))?;
    let twin = crate::plant::plant_fly::kinematic_twin(&cfg, &flight, &start);
    let summary = serde_json::json!({
        "plant": "JSBSim c172x over MAVLink, lockstep",
        "policy": a.policy,
        "mission": a.mission.name(),
        "followers": a.followers,
        "steps": a.steps,
        "band_m": [cfg.mdp.d1_m, cfg.mdp.d2_m],
        "in_band_fraction": score.in_band_fraction,
        "mean_cost_per_step": score.mean_cost_per_step,
        "final_rho_m": score.final_rho_m,
        "kinematic_model_same_start": twin,
        "one_plane": cfg.flock.same_altitude.then(|| separation.to_json(&cfg)),
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    println!("{summary}");
    eprintln!("-> {} ({} figures)", out.display(), figures.len());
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
