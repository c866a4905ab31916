//! `flock experiment readings`: the learning-free rows (Imitation, wings level) under every
//! reading of the paper's environment in a folder of configuration files.

use crate::experiment::table2_cmd::require_folder;
use anyhow::Result;
use std::path::PathBuf;

/// The flags of `flock experiment readings`.
#[derive(Debug, clap::Args)]
pub struct ReadingsArgs {
    /// Folder of reading files (*.toml, each opening with a comment that says what it reads).
    #[arg(long, value_name = "DIR", default_value = "configs/readings")]
    pub dir: PathBuf,
    /// Run folder for readings.md and readings.csv [default: runs/readings-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Scores the learning-free followers under every reading and writes the table.
pub fn run(a: ReadingsArgs) -> Result<()> {
    require_folder(&a.dir, "readings", "configs/readings/")?;
    let rows = learner::calibration::calibrate(&a.dir)?;
    let dir = crate::run_dir::create(a.out.as_deref(), "readings")?;
    let table = learner::calibration::format_table(&rows);
    print!("{table}");
    std::fs::write(dir.join("readings.md"), &table)?;
    let mut csv = String::from(
        "reading,imitation_g_ave,imitation_var,imitation_in_band,zero_roll_g_ave,zero_roll_var,zero_roll_in_band,distance_to_paper\n",
    );
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            r.name,
            r.imitation.g_ave,
            r.imitation.var,
            r.imitation.in_band,
            r.zero_roll.g_ave,
            r.zero_roll.var,
            r.zero_roll.in_band,
            r.distance_to_paper()
        ));
    }
    std::fs::write(dir.join("readings.csv"), csv)?;
    println!("run folder: {}", dir.display());
    Ok(())
}
