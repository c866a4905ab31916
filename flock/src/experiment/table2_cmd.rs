//! `flock experiment table2`: the paper's comparison of the six methods;
//! `flock experiment readings`: the learning-free rows under every reading of the paper;
//! `flock experiment ablations`: one method under one learner-side change at a time;
//! `flock experiment td-sign` (its own file): why the CACER family trails, measured.

use crate::progress::Reporter;
use anyhow::{Context, Result};
use learner::MethodKind;
use learner::calibration::Variant;
use learner::experiment::{self, Event, ExperimentOptions, PAPER_EPISODES, PAPER_TABLE2};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Default training budget per method and seed: fits the whole default comparison in
/// under 15 minutes on 2 cores (BENCHMARKS.md has the measured rates).
pub const DEFAULT_EPISODES: u64 = 3000;
/// Default seeds per learning method: 0, 1 and 2.
pub const DEFAULT_SEEDS: u64 = 3;

/// The experiments of `flock experiment`.
#[derive(Debug, clap::Subcommand)]
pub enum Experiment {
    /// Train every method, evaluate each with the Table 2 protocol, print a table shaped like
    /// the paper's (mean and spread over seeds), write curves and results to a run folder.
    Table2(Table2Args),
    /// Score the two followers that learn nothing (Imitation, and wings level from the
    /// random start) with the Table 2 protocol under every reading of the environment in a
    /// folder of configuration files, beside the paper's Imitation row.
    Readings(ReadingsArgs),
    /// Train one method under a baseline configuration and under each variant of a folder
    /// (one change each), same seeds and budget, and print what each change moves.
    Ablations(AblationsArgs),
    /// Why the CACER family trails DDPG: train one method, and at each milestone measure how
    /// often the sign of a TD error agrees with the true advantage of the explored action
    /// (paired rollouts with common random numbers), with the correlation of a - Act(z) and
    /// delta over the actor's batches during training.
    TdSign(crate::experiment::td_sign_cmd::TdSignArgs),
    /// Many followers in one plane (SPEC-FLOCK.md): every baseline (blind, blind + the
    /// separation rule, Imitation) and every learned shared policy at every flock size, the
    /// table of in band, G_Ave, collisions, LoS and min separation, and its figures.
    Flock(crate::experiment::flock_cmd::FlockArgs),
}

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

/// The budget of an experiment: episodes and seeds per job, workers, checkpoints.
#[derive(Debug, clap::Args)]
pub struct BudgetArgs {
    /// Training episodes per method (or variant) and seed (the paper used 50,000).
    #[arg(long, default_value_t = DEFAULT_EPISODES, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seeds per learning method (or variant): 0..K-1.
    #[arg(long, default_value_t = DEFAULT_SEEDS, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub seeds: u64,
    /// Training jobs run at once [default: the number of cores].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: Option<u64>,
    /// A learning job writes its checkpoint every this many episodes.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
}

impl BudgetArgs {
    /// The options of an experiment of `methods` on this budget (nothing written yet).
    fn options(&self, methods: Vec<MethodKind>) -> ExperimentOptions {
        let jobs = self
            .jobs
            .map(|j| j as usize)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        ExperimentOptions {
            checkpoint_every: self.checkpoint_every,
            ..ExperimentOptions::new(methods, self.episodes, self.seeds, jobs)
        }
    }
}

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

/// The flags of `flock experiment table2`.
#[derive(Debug, clap::Args)]
pub struct Table2Args {
    /// Episodes, seeds, workers and checkpoints of every method.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Methods to compare (comma-separated) [default: all six].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<MethodKind>,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder [default: runs/table2-<UTC time>]. Every job keeps its files in
    /// DIR/jobs/<method>-seed<k>/ as it goes; the same command with the same --out after an
    /// interruption skips the jobs that finished and resumes the others from their checkpoints.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Runs one experiment, printing its table and writing its run folder.
pub fn run(which: Experiment) -> Result<()> {
    match which {
        Experiment::Table2(a) => table2(a),
        Experiment::Readings(a) => readings(a),
        Experiment::Ablations(a) => ablations(a),
        Experiment::TdSign(a) => crate::experiment::td_sign_cmd::run(a),
        Experiment::Flock(a) => crate::experiment::flock_cmd::run(a),
    }
}

/// A folder of configuration files the repository ships, or a clear error.
fn require_folder(dir: &Path, what: &str, shipped: &str) -> Result<()> {
    anyhow::ensure!(
        dir.is_dir(),
        "{} is not a folder of {what}: run from the repository root or give --dir (the repository ships {shipped})",
        dir.display()
    );
    Ok(())
}

fn readings(a: ReadingsArgs) -> Result<()> {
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

fn table2(a: Table2Args) -> Result<()> {
    let cfg = crate::config::load_config(a.config.as_ref())?;
    let methods: Vec<MethodKind> = if a.methods.is_empty() { MethodKind::ALL.to_vec() } else { a.methods.clone() };
    let dir = crate::run_dir::create(a.out.as_deref(), "table2")?;
    let opts = a.budget.options(methods);
    let (result, figure) = run_in_folder(&cfg, opts.clone(), &dir, "table2")?;
    let table = format_table(&result, &opts);
    print!("{table}");
    std::fs::write(dir.join("table2.md"), &table)?;
    println!("run folder: {}", dir.display());
    for f in figure {
        println!("figure 4:   {}", f.display());
    }
    Ok(())
}

/// Runs an experiment whose jobs keep their files in `dir/jobs/` (so that the same call
/// resumes it), with a progress bar; writes `curves.csv`, `results.csv` and Figure 4 into
/// `dir`. A folder that holds an experiment of another configuration is refused.
fn run_in_folder(
    cfg: &learner::RunConfig,
    opts: ExperimentOptions,
    dir: &Path,
    label: &str,
) -> Result<(experiment::ExperimentResult, Vec<PathBuf>)> {
    crate::run_dir::claim_config(dir, cfg)?;
    let opts = ExperimentOptions { jobs_dir: Some(dir.join("jobs")), ..opts };
    let learning = opts.methods.iter().filter(|m| m.learns()).count() as u64;
    let total_episodes = learning * opts.seeds * opts.episodes;
    let mut bar = Reporter::new(label, total_episodes, "episodes");
    let mut done_per_job: BTreeMap<(MethodKind, u64), u64> = BTreeMap::new();
    let mut on_event = |ev: &Event| match ev {
        Event::Started { .. } => {}
        Event::Progress { method, seed, progress } => {
            // A job's first report carries what it resumed from its checkpoint.
            if done_per_job.insert((*method, *seed), progress.episodes_done).is_none() {
                bar.carry(progress.episodes_done);
            }
            let done: u64 = done_per_job.values().sum();
            bar.update(done, &format!("{method} seed {seed} G {:.1}", progress.last_round_g));
        }
        Event::Finished(r) => {
            if r.method.learns() {
                let before = done_per_job.insert((r.method, r.seed), opts.episodes);
                if r.reused {
                    bar.carry(opts.episodes - before.unwrap_or(0));
                }
            }
            eprintln!(
                "finished {} seed {}: G_Ave {:.2}, Var {:.2}, in band {:.1} % ({} updates in {:.0} s{})",
                r.method,
                r.seed,
                r.eval.g_ave,
                r.eval.var,
                100.0 * r.eval.in_band,
                r.updates,
                r.train_seconds,
                if r.reused { ", finished in an earlier run" } else { "" }
            );
        }
    };
    let result = experiment::run(cfg, &opts, &mut on_event)?;
    bar.finish("");

    // Curves and per-job results.
    let mut curves = std::io::BufWriter::new(std::fs::File::create(dir.join("curves.csv"))?);
    writeln!(curves, "method,seed,episodes,g_ave,updates")?;
    let mut jobs_csv = std::io::BufWriter::new(std::fs::File::create(dir.join("results.csv"))?);
    writeln!(jobs_csv, "method,seed,g_ave,var,in_band_fraction,updates,train_seconds")?;
    for r in &result.jobs {
        for c in &r.curve {
            writeln!(curves, "{},{},{},{},{}", r.method, r.seed, c.episodes, c.g_ave, c.updates)?;
        }
        writeln!(
            jobs_csv,
            "{},{},{},{},{},{},{}",
            r.method, r.seed, r.eval.g_ave, r.eval.var, r.eval.in_band, r.updates, r.train_seconds
        )?;
    }
    curves.flush()?;
    jobs_csv.flush()?;
    drop(curves);
    let config = crate::plot_cmd::PlotConfig::of(&cfg.sim());
    // (No learning method, no curve: then no figure.)
    let figure = if result.jobs.iter().any(|r| !r.curve.is_empty()) {
        crate::plot_cmd::plot_file(&dir.join("curves.csv"), dir, config)?
    } else {
        Vec::new()
    };
    Ok((result, figure))
}

fn ablations(a: AblationsArgs) -> Result<()> {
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

/// The table, the budget it used, and what the paper's budget would cost at the measured rate.
fn format_table(r: &experiment::ExperimentResult, o: &ExperimentOptions) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "Table 2 protocol: 100 test episodes x 120 steps, exploration off; {} training episodes per method and seed, {} seed(s)\n\n",
        o.episodes, o.seeds
    ));
    s.push_str(
        "| method | G_Ave (mean +- std over seeds) | Var (mean) | in band | seeds | paper G_Ave | paper Var |\n",
    );
    s.push_str("| --- | --- | --- | --- | --- | --- | --- |\n");
    for m in &r.summary {
        let (pg, pv) = PAPER_TABLE2
            .iter()
            .find(|(k, _, _)| *k == m.method)
            .map(|(_, g, v)| (*g, *v))
            .unwrap_or((f64::NAN, f64::NAN));
        s.push_str(&format!(
            "| {} | {:.2} +- {:.2} | {:.2} | {:.1} % | {} | {:.2} | {:.2} |\n",
            m.method.paper_name(),
            m.g_ave_mean,
            m.g_ave_std,
            m.var_mean,
            100.0 * m.in_band_mean,
            m.seeds,
            pg,
            pv
        ));
    }
    let updates: u64 = r.jobs.iter().map(|j| j.updates).sum();
    let train_s: f64 = r.jobs.iter().map(|j| j.train_seconds).sum();
    s.push_str(&format!(
        "\nBudget: {} jobs, {updates} learner updates, {train_s:.0} s of training on {} worker(s), {:.0} s wall.\n",
        r.jobs.len(),
        o.jobs,
        r.wall_seconds
    ));
    let deep: Vec<_> = r.jobs.iter().filter(|j| j.method.learns() && j.method != MethodKind::Cacla).collect();
    if !deep.is_empty() {
        let rate =
            deep.iter().map(|j| j.updates as f64).sum::<f64>() / deep.iter().map(|j| j.train_seconds).sum::<f64>();
        let paper_updates = PAPER_EPISODES as f64 * 30.0;
        s.push_str(&format!(
            "The paper's 50,000 episodes ({paper_updates:.0} updates) would take about {:.1} h per deep method and seed at the {rate:.0} updates/s measured here.\n",
            paper_updates / rate / 3600.0
        ));
    }
    s
}
