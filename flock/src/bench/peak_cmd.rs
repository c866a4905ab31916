//! `flock bench peak`: the fused multiply-add peak of one core of this machine, the figure
//! the learner's updates are measured against (BENCHMARKS.md, issue 14).

use anyhow::Result;
use std::time::Duration;

/// The flags of `flock bench peak`.
#[derive(Debug, clap::Args)]
pub struct PeakArgs {
    /// Seconds of each measurement run.
    #[arg(long, default_value_t = 1.0, value_parser = positive_seconds)]
    pub seconds: f64,
    /// Runs; the best is reported (a run can only be slowed by the machine).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub repeats: u32,
    /// Print one JSON object instead of a sentence.
    #[arg(long)]
    pub json: bool,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 60.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of seconds in (0, 60]")),
    }
}

/// Measures and prints the peak.
pub fn run(a: PeakArgs) -> Result<()> {
    let p = nn::peak::measure(Duration::from_secs_f64(a.seconds), a.repeats as usize);
    if a.json {
        println!("{}", serde_json::to_string(&p)?);
    } else {
        println!(
            "FMA peak: {:.1} GFLOP/s on one core ({} f32 lanes, {} independent chains, best of {} runs of {} s)",
            p.flops_per_second / 1e9,
            p.lanes,
            p.chains,
            a.repeats,
            a.seconds
        );
    }
    Ok(())
}
