//! `flock plant fly`: the formation flown on the JSBSim plant in lockstep (`plant_fly`), a
//! leader and N followers with a mission and a follower policy; leaves flight.csv,
//! recording.mcap, the figures and summary.json (with the same flight on the kinematic
//! model beside it) in a run folder.

use anyhow::{Context, Result, ensure};
use std::io::Write;
use std::path::PathBuf;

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

/// Flies the formation on the plant and leaves its run folder.
pub fn run(a: FlyArgs) -> Result<()> {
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
