//! `flock experiment ablations`: one method under one learner-side change at a time, the
//! same seeds and budget for each, beside the baseline.

use crate::experiment::table2_cmd::{BudgetArgs, require_folder, run_in_folder};
use anyhow::{Context, Result};
use learner::MethodKind;
use learner::calibration::Variant;
use learner::experiment;
use std::path::PathBuf;

/// The flags of `flock experiment ablations`.
#[derive(Debug, clap::Args)]
pub struct AblationsArgs {
    /// Folder of variants (*.toml, each opening with a comment that says what it changes).
    #[arg(long, value_name = "DIR", default_value = "configs/ablations")]
    pub dir: PathBuf,
    /// The configuration the variants change (the calibrated environment).
    #[arg(long, value_name = "FILE", default_value = "configs/readings/eta-psi-0.1-rad-s.toml")]
    pub baseline: PathBuf,
    /// The method to ablate.
    #[arg(long, value_enum, default_value_t = MethodKind::CacerDp)]
    pub method: MethodKind,
    /// Episodes, seeds, workers and checkpoints of every variant.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Run folder [default: runs/ablations-<UTC time>]; one sub-folder per variant, each
    /// resumable as `flock experiment table2 --out` is.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Trains the method under the baseline and under each variant, and prints what each moves.
pub fn run(a: AblationsArgs) -> Result<()> {
    let method = a.method;
    anyhow::ensure!(method.learns(), "{method} learns nothing: ablate a learning method");
    require_folder(&a.dir, "variants", "configs/ablations/")?;
    // Read every file before training anything; the baseline is the first row.
    let mut baseline = Variant::read(&a.baseline).with_context(|| format!("baseline {}", a.baseline.display()))?;
    baseline.name = "baseline".into();
    let mut configs = vec![baseline];
    for f in learner::calibration::reading_files(&a.dir)? {
        configs.push(Variant::read(&f)?);
    }
    let out = crate::run_dir::create(a.out.as_deref(), "ablations")?;
    let mut rows = Vec::new();
    let mut all_curves = String::from("method,seed,episodes,g_ave,updates\n");
    for Variant { name, summary, config } in &configs {
        eprintln!("variant {name}: {summary}");
        let (result, _) = run_in_folder(config, a.budget.options(vec![method]), &out.join(name), name)?;
        for r in &result.jobs {
            for c in &r.curve {
                // One line per variant in the shared Figure 4.
                all_curves.push_str(&format!("{name},{},{},{},{}\n", r.seed, c.episodes, c.g_ave, c.updates));
            }
        }
        rows.push((name.clone(), summary.clone(), result));
    }
    std::fs::write(out.join("curves.csv"), &all_curves)?;
    let figure = crate::plot_cmd::plot_file(
        &out.join("curves.csv"),
        &out,
        crate::plot_cmd::PlotConfig::of(&configs[0].config.sim()),
    )?;
    let table = format_ablations(method, a.budget.episodes, &rows);
    print!("{table}");
    std::fs::write(out.join("ablations.md"), &table)?;
    println!("run folder: {}", out.display());
    for f in figure {
        println!("figure 4:   {}", f.display());
    }
    Ok(())
}

/// One row per variant: G_Ave over seeds, its change against the baseline (first row), and
/// every seed's G_Ave, so that a change within the seeds' spread reads as one.
fn format_ablations(
    method: MethodKind,
    episodes: u64,
    rows: &[(String, String, experiment::ExperimentResult)],
) -> String {
    // Each variant's experiment ran one method: its one summary row.
    let summary = |r: &experiment::ExperimentResult| r.summary.first().cloned();
    let base = rows.first().and_then(|r| summary(&r.2)).map_or(f64::NAN, |m| m.g_ave_mean);
    let mut s = format!(
        "{} under one change at a time, Table 2 protocol, {episodes} training episodes per seed; the first row is the baseline.\n\n\
         | variant | G_Ave (mean +- std over seeds) | change vs baseline | Var (mean) | in band | G_Ave per seed |\n\
         | --- | --- | --- | --- | --- | --- |\n",
        method.paper_name()
    );
    for (name, _, r) in rows {
        let Some(m) = summary(r) else { continue };
        let per_seed: Vec<String> = r.jobs.iter().map(|j| format!("{:.2}", j.eval.g_ave)).collect();
        s.push_str(&format!(
            "| `{name}` | {:.2} +- {:.2} | {:+.2} | {:.2} | {:.1} % | {} |\n",
            m.g_ave_mean,
            m.g_ave_std,
            m.g_ave_mean - base,
            m.var_mean,
            100.0 * m.in_band_mean,
            per_seed.join(", ")
        ));
    }
    s.push_str("\nWhat each variant changes:\n\n");
    for (name, summary, _) in rows {
        s.push_str(&format!("- `{name}`: {summary}\n"));
    }
    s
}
