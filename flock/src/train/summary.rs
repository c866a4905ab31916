//! The end of every `flock train`: the policy evaluated, one test flight flown with it, the
//! figures drawn and summary.json written (over processes and in-process alike).

use crate::plot_cmd::PlotConfig;
use crate::rollout::RolloutOptions;
use anyhow::Result;
use follower::PolicyKind;
use learner::eval::{TEST_EPISODES, evaluate};
use simulator::Start;
use std::path::Path;

/// Evaluates the run's policy with the Table 2 protocol, writes summary.json (the given
/// fields plus the evaluation and the file list) and prints the result.
pub fn evaluate_into_summary(
    sim: &simulator::SimConfig,
    policy_path: &Path,
    dir: &Path,
    followers: usize,
    mut summary: serde_json::Value,
) -> Result<()> {
    let kind = PolicyKind::parse_or_load(&policy_path.display().to_string(), sim)?;
    // One test episode of the formation, flown with the policy: the trajectories and the
    // station keeping of Figures 5 and 6.
    let flight = RolloutOptions {
        followers,
        episodes: 1,
        seed: 0,
        family: simulator::Family::Test,
        policy: kind.clone(),
        mission: leader::MissionKind::Random,
        start: Some(simulator::Start::Random),
    };
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("flight.csv"))?);
    let mut rec = recording::Recorder::create(&dir.join("flight.mcap"), simulator_process::record::record_config(sim))?;
    crate::rollout::write_csv(sim, &flight, &mut csv, Some(&mut rec))?;
    std::io::Write::flush(&mut csv)?;
    drop(csv);
    rec.finish()?;
    let mut figures = Vec::new();
    for f in ["curve.csv", "flight.csv"] {
        figures.extend(crate::plot_cmd::plot_file(&dir.join(f), dir, PlotConfig::of(sim))?);
    }
    // In one plane the policy is measured as the flock it was trained as (SPEC-FLOCK.md's
    // protocol at the run's followers); otherwise with SPEC.md's Table 2 protocol.
    let flock_eval =
        sim.flock.same_altitude.then(|| learner::eval::evaluate_flock(sim, TEST_EPISODES, 0, followers, &kind));
    let eval = match &flock_eval {
        Some(f) => learner::eval::EvalResult {
            g_ave: f.g_ave,
            var: f.var,
            in_band: f.in_band,
            episode_means: f.episode_means.clone(),
        },
        None => {
            let mut make = |ep| kind.build(sim, ep, 1);
            evaluate(sim, TEST_EPISODES, 0, Start::Random, &mut make)
        }
    };
    summary["eval"] = match &flock_eval {
        Some(f) => serde_json::json!({
            "protocol": format!("SPEC-FLOCK.md: 100 test episodes x 120 steps, exploration off, {followers} followers in one plane"),
            "g_ave": f.g_ave, "var": f.var, "in_band_fraction": f.in_band, "flock": f }),
        None => serde_json::json!({
            "protocol": "Table 2: 100 test episodes x 120 steps, exploration off",
            "g_ave": eval.g_ave, "var": eval.var, "in_band_fraction": eval.in_band }),
    };
    summary["files"] = serde_json::json!({
        "policy": "policy.safetensors", "checkpoint": "checkpoint.safetensors",
        "curve": "curve.csv", "config": "config.toml", "flight": "flight.csv", "flight_recording": "flight.mcap",
        "figures": figures.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy()).collect::<Vec<_>>() });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    println!("run folder  {}", dir.display());
    println!("policy      {}", policy_path.display());
    let protocol = if flock_eval.is_some() { "one plane, SPEC-FLOCK.md's protocol" } else { "Table 2 protocol" };
    println!("G_Ave       {:.3}  ({protocol})", eval.g_ave);
    println!("Var         {:.3}", eval.var);
    println!("in band     {:.1} % of test steps", 100.0 * eval.in_band);
    if let Some(f) = &flock_eval {
        let c = &sim.flock;
        println!(
            "collisions  {} (pair-substeps < {} m) in {} of {} episodes, {} followers",
            f.collisions, c.d_col_m, f.episodes_with_collision, f.episodes, followers
        );
        println!("LoS         {:.2} % of follower-substeps (nearest UAV < {} m)", 100.0 * f.los, c.d_safe_m);
        println!("min sep     {:.2} m worst episode, {:.2} m mean", f.min_separation_worst, f.min_separation_mean);
    }
    println!(
        "figures     {}",
        figures.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy()).collect::<Vec<_>>().join(" ")
    );
    Ok(())
}
