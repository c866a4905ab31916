//! `flock experiment table2`: the paper's comparison of the six methods; with the budget
//! flags and the resumable run of an experiment's jobs that `ablations` shares.

use crate::progress::Reporter;
use anyhow::Result;
use learner::MethodKind;
use learner::experiment::{self, Event, ExperimentOptions, PAPER_EPISODES, PAPER_TABLE2};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Default training budget per method and seed: fits the whole default comparison in
/// under 15 minutes on 2 cores (BENCHMARKS.md has the measured rates).
pub const DEFAULT_EPISODES: u64 = 3000;
/// Default seeds per learning method: 0, 1 and 2.
pub const DEFAULT_SEEDS: u64 = 3;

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
    pub fn options(&self, methods: Vec<MethodKind>) -> ExperimentOptions {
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

/// The flags of `flock experiment table2`.
#[derive(Debug, clap::Args)]
pub struct Table2Args {
    /// Episodes, seeds, workers and checkpoints of every method.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Methods to compare (comma-separated) [default: all six].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<MethodKind>,
    /// TOML file overriding any parameter (see docs/configuration.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder [default: runs/table2-<UTC time>]. Every job keeps its files in
    /// DIR/jobs/<method>-seed<k>/ as it goes; the same command with the same --out after an
    /// interruption skips the jobs that finished and resumes the others from their checkpoints.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// A folder of configuration files the repository ships, or a clear error.
pub fn require_folder(dir: &Path, what: &str, shipped: &str) -> Result<()> {
    anyhow::ensure!(
        dir.is_dir(),
        "{} is not a folder of {what}: run from the repository root or give --dir (the repository ships {shipped})",
        dir.display()
    );
    Ok(())
}

/// Trains and evaluates every method on every seed and prints the table.
pub fn run(a: Table2Args) -> Result<()> {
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
pub fn run_in_folder(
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
