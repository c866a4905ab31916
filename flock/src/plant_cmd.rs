//! `flock plant measure`: flies the JSBSim plant (lockstep, faster than real time) straight
//! and through roll steps, and fits the kinematic model's airspeed, omega_n and zeta to it.
//! Leaves `plant-profile.toml` (the profile), `roll-steps.csv` (the trace with the fitted
//! model's roll beside it) and the plant's log in the output folder.

use anyhow::{Context, Result, ensure};
use plant::{PlantOptions, measure};
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, clap::Subcommand)]
pub enum PlantCommand {
    /// Measure the plant's straight-flight airspeed and roll step response; fit the model.
    Measure(MeasureArgs),
}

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
}

pub fn run(c: PlantCommand) -> Result<()> {
    match c {
        PlantCommand::Measure(a) => measure_cmd(a),
    }
}

fn measure_cmd(a: MeasureArgs) -> Result<()> {
    ensure!(
        a.speed_mps.is_finite() && (25.0..=70.0).contains(&a.speed_mps),
        "--speed-mps {} is outside what the c172x flies (25-70 m/s)",
        a.speed_mps
    );
    ensure!(a.alt_m.is_finite() && (30.0..=3000.0).contains(&a.alt_m), "--alt-m must be 30-3000 m");
    let out = a.out.unwrap_or_else(|| PathBuf::from("runs").join(crate::fly_cmd::new_run_id("plant")));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let o = PlantOptions { speed_mps: a.speed_mps, alt_m: a.alt_m, python: a.python, ..PlantOptions::local(&out)? };
    eprintln!("flying the JSBSim plant in lockstep: straight, then roll steps of +-15 and +-30 deg ...");
    let (profile, trace, fit) = measure(&o)?;
    std::fs::write(out.join("plant-profile.toml"), toml::to_string(&profile)?)?;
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
