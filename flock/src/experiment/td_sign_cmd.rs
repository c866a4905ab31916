//! `flock experiment td-sign`: why the CACER family trails DDPG, measured (issue 23).
//!
//! Trains one method in-process (the Table 2 job of that method and seed: the same bits),
//! recording a - Act(z) against delta over its actor's batches per block of 100 episodes
//! (`correlation.csv`), and at each milestone measures how often the actor's signal (the
//! sign of delta; for DDPG, Q(z, a) - Q(z, Act(z))) agrees with the true advantage of the
//! explored action, estimated by paired rollouts (`learner::td_sign`). Resumable: the same
//! command with the same --out goes on from the last checkpoint.

use crate::progress::Reporter;
use anyhow::{Context, Result};
use learner::diagnostics::ActorBatchStats;
use learner::td_sign::{CriticKind, Proportion, SignOptions, SignReport};
use learner::{CURVE_BLOCK, MethodKind, TrainOptions, Trainer};
use simulator::SimConfig;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The flags of `flock experiment td-sign`.
#[derive(Debug, clap::Args)]
pub struct TdSignArgs {
    /// The method to measure: cacer-dp (the paper's), cacer, cacer-p, or ddpg for comparison.
    #[arg(long, default_value = "cacer-dp")]
    pub method: MethodKind,
    /// Run seed of the training (seed 0 is the Table 2 job of seed 0).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training episodes at which to measure (comma-separated, multiples of 100).
    #[arg(long, value_delimiter = ',', default_values_t = [300u64, 3000, 50000])]
    pub milestones: Vec<u64>,
    /// Explored actions measured per milestone.
    #[arg(long, default_value_t = SignOptions::default().samples as u64, value_parser = clap::value_parser!(u64).range(10..=1_000_000))]
    pub samples: u64,
    /// Paired rollouts per explored action for its true advantage (even).
    #[arg(long, default_value_t = SignOptions::default().pairs as u64, value_parser = clap::value_parser!(u64).range(2..=256))]
    pub pairs: u64,
    /// Control steps of each rollout.
    #[arg(long, default_value_t = SignOptions::default().horizon as u64, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub horizon: u64,
    /// TOML file overriding any parameter (see docs/configuration.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A checkpoint every this many episodes (a multiple of 100).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(100..))]
    pub checkpoint_every: u64,
    /// Run folder [default: runs/td-sign-<UTC time>]; the same --out resumes.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// One milestone's result, as `milestone-<episodes>.json` holds it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Milestone {
    method: MethodKind,
    seed: u64,
    episodes: u64,
    g_ave: f64,
    var: f64,
    in_band_fraction: f64,
    sign: SignReport,
}

const CORRELATION_HEADER: &str = "method,seed,episodes,batches,rows,positive_fraction,r_signed,r_signed_lo,r_signed_hi,r_distance,r_distance_lo,r_distance_hi";

/// Runs the experiment as the flags say.
pub fn run(a: TdSignArgs) -> Result<()> {
    let milestones = checked_milestones(&a)?;
    let last = *milestones.last().unwrap();
    let cfg = crate::config::load_config(a.config.as_ref())?;
    let dir = crate::run_dir::create(a.out.as_deref(), &format!("td-sign-{}", a.method))?;
    crate::run_dir::claim_config(&dir, &cfg)?;
    // Checkpoints stay out of the repository (results are committed, checkpoints never).
    let ck_dir = dir.join("checkpoints");
    std::fs::create_dir_all(&ck_dir)?;
    std::fs::write(ck_dir.join(".gitignore"), "*\n")?;
    let sim = cfg.sim();
    let opts =
        SignOptions { samples: a.samples as usize, pairs: a.pairs as usize, horizon: a.horizon as u32, seed: a.seed };
    let mut training = Training::open(&a, &cfg, &dir, &ck_dir, last)?;
    let mut results = Vec::new();
    for &m in &milestones {
        let json = dir.join(format!("milestone-{m}.json"));
        if let Ok(text) = std::fs::read_to_string(&json) {
            let r: Milestone =
                serde_json::from_str(&text).with_context(|| format!("cannot read {}", json.display()))?;
            results.push(r);
            continue;
        }
        let saved = ck_dir.join(format!("milestone-{m}.safetensors"));
        // Passed this milestone in an earlier run but not measured: measure its checkpoint.
        let measured_trainer;
        let at: &Trainer = if training.trainer.episodes_done() > m {
            measured_trainer = Trainer::resume(&saved, Some(m))
                .with_context(|| format!("cannot read the milestone checkpoint {}", saved.display()))?;
            &measured_trainer
        } else {
            training.train_to(m)?;
            training.trainer.save_checkpoint(&saved)?;
            &training.trainer
        };
        let r = measure(&a, at, m, &sim, &opts, &dir)?;
        let tmp = json.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&r)? + "\n")?;
        std::fs::rename(&tmp, &json)?;
        results.push(r);
    }
    training.bar.finish("");
    let table = format_table(&results, &training.rows);
    print!("{table}");
    std::fs::write(dir.join("td-sign.md"), &table)?;
    println!("run folder: {}", dir.display());
    Ok(())
}

/// The flags' milestones, sorted and checked (with the other flags the run needs).
fn checked_milestones(a: &TdSignArgs) -> Result<Vec<u64>> {
    anyhow::ensure!(a.method.learns(), "imitation learns nothing: choose cacer-dp, cacer, cacer-p or ddpg");
    anyhow::ensure!(
        a.method != MethodKind::Cacla,
        "cacla has no replay batches; choose cacer-dp, cacer, cacer-p or ddpg"
    );
    anyhow::ensure!(a.pairs % 2 == 0, "--pairs must be even (the two halves of the pairs are compared)");
    anyhow::ensure!(a.checkpoint_every % CURVE_BLOCK == 0, "--checkpoint-every must be a multiple of {CURVE_BLOCK}");
    let mut milestones = a.milestones.clone();
    milestones.sort_unstable();
    milestones.dedup();
    anyhow::ensure!(
        !milestones.is_empty() && milestones.iter().all(|m| *m > 0 && m % CURVE_BLOCK == 0),
        "--milestones must be positive multiples of {CURVE_BLOCK}"
    );
    Ok(milestones)
}

/// The training the milestones are measured on, with the files it keeps going.
struct Training<'a> {
    a: &'a TdSignArgs,
    trainer: Trainer,
    /// Whether the method records its actor's batches (correlation.csv).
    records: bool,
    rows: Vec<String>,
    csv_path: PathBuf,
    checkpoint: PathBuf,
    bar: Reporter,
}

impl<'a> Training<'a> {
    /// Resumes the run folder's checkpoint, or starts the training toward `last` episodes.
    fn open(a: &'a TdSignArgs, cfg: &learner::RunConfig, dir: &Path, ck_dir: &Path, last: u64) -> Result<Self> {
        let checkpoint = ck_dir.join("checkpoint.safetensors");
        let mut trainer = if checkpoint.exists() {
            let t = Trainer::resume(&checkpoint, Some(last))
                .with_context(|| format!("cannot resume {}", checkpoint.display()))?;
            let o = t.options();
            anyhow::ensure!(
                (o.method, o.seed, o.envs, o.followers) == (a.method, a.seed, 1, 1),
                "{} holds {} seed {}, not {} seed {}: choose another --out",
                checkpoint.display(),
                o.method,
                o.seed,
                a.method,
                a.seed
            );
            t
        } else {
            Trainer::new(cfg.sim(), cfg.learner.clone(), TrainOptions::new(a.method, last, 1, a.seed))?
        };
        let records = trainer.method_mut().record_actor_batches(true);
        let csv_path = dir.join("correlation.csv");
        let rows = keep_rows(&csv_path, trainer.episodes_done())?;
        let mut bar = Reporter::new(&format!("td-sign {}", a.method), last, "episodes");
        bar.carry(trainer.episodes_done());
        Ok(Training { a, trainer, records, rows, csv_path, checkpoint, bar })
    }

    /// Trains up to milestone `m` a block of 100 episodes at a time: a correlation row per
    /// block, the rows and a checkpoint every --checkpoint-every episodes and at `m`.
    fn train_to(&mut self, m: u64) -> Result<()> {
        let (a, bar) = (self.a, &mut self.bar);
        while self.trainer.episodes_done() < m {
            let done = self.trainer.episodes_done();
            let next = (done / CURVE_BLOCK + 1) * CURVE_BLOCK;
            self.trainer.run_until(next.min(m), &mut |p| {
                bar.update(p.episodes_done, &format!("G {:.1}", p.last_round_g));
            });
            let done = self.trainer.episodes_done();
            if self.records && done % CURVE_BLOCK == 0 {
                let s = self.trainer.method_mut().take_actor_batches().unwrap_or_default();
                self.rows.push(correlation_row(a.method, a.seed, done, &s));
            }
            if done % a.checkpoint_every == 0 || done == m {
                write_rows(&self.csv_path, &self.rows)?;
                self.trainer.save_checkpoint(&self.checkpoint)?;
            }
        }
        Ok(())
    }
}

/// Milestone `m` of the policy and critic of `at`: its Table 2 evaluation and the sign
/// agreement (every sample into samples-<m>.csv).
fn measure(a: &TdSignArgs, at: &Trainer, m: u64, sim: &SimConfig, opts: &SignOptions, dir: &Path) -> Result<Milestone> {
    let kind = if a.method == MethodKind::Ddpg { CriticKind::ActionValue } else { CriticKind::StateValue };
    eprintln!(
        "measuring {} seed {} at {m} episodes ({} samples x {} pairs)",
        a.method, a.seed, opts.samples, opts.pairs
    );
    let started = std::time::Instant::now();
    let eval = learner::experiment::evaluate_policy(&at.policy()?, a.method, sim)?;
    let (sign, samples) =
        learner::td_sign::measure(sim, at.method().actor(), at.method().critic(), kind, at.schedule().sigma, opts);
    write_samples(&dir.join(format!("samples-{m}.csv")), &samples)?;
    eprintln!("measured in {:.0} s", started.elapsed().as_secs_f64());
    Ok(Milestone {
        method: a.method,
        seed: a.seed,
        episodes: m,
        g_ave: eval.g_ave,
        var: eval.var,
        in_band_fraction: eval.in_band,
        sign,
    })
}

/// The rows of an earlier run's correlation.csv up to `episodes` (what its checkpoint holds).
fn keep_rows(path: &Path, episodes: u64) -> Result<Vec<String>> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(Vec::new()) };
    let mut rows = Vec::new();
    for line in text.lines().skip(1) {
        let ep: u64 = line
            .split(',')
            .nth(2)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("{}: a row without its episodes: {line}", path.display()))?;
        if ep <= episodes {
            rows.push(line.to_string());
        }
    }
    Ok(rows)
}

fn write_rows(path: &Path, rows: &[String]) -> Result<()> {
    let tmp = path.with_extension("csv.tmp");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
    writeln!(f, "{CORRELATION_HEADER}")?;
    for r in rows {
        writeln!(f, "{r}")?;
    }
    f.flush()?;
    drop(f);
    std::fs::rename(tmp, path)?;
    Ok(())
}

/// Every measured sample (4 significant digits), for analyses beyond the table.
fn write_samples(path: &Path, samples: &[learner::td_sign::SampleRecord]) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "deviation,signal,advantage,advantage_se,own_draw,critic_paired")?;
    for r in samples {
        writeln!(
            f,
            "{:.4e},{:.4e},{:.4e},{:.4e},{:.4e},{:.4e}",
            r.deviation, r.signal, r.advantage, r.advantage_se, r.own_draw, r.critic_paired
        )?;
    }
    f.flush()?;
    Ok(())
}

fn correlation_row(method: MethodKind, seed: u64, episodes: u64, s: &ActorBatchStats) -> String {
    let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.5}"));
    let (slo, shi) = s.signed.interval95().unzip();
    let (dlo, dhi) = s.distance.interval95().unzip();
    format!(
        "{method},{seed},{episodes},{},{},{},{},{},{},{},{},{}",
        s.batches,
        s.signed.n,
        if s.signed.n > 0 { format!("{:.5}", s.positive as f64 / s.signed.n as f64) } else { String::new() },
        num(s.signed.correlation()),
        num(slo),
        num(shi),
        num(s.distance.correlation()),
        num(dlo),
        num(dhi)
    )
}

fn pct(p: &Proportion) -> String {
    let (lo, hi) = p.interval95();
    format!("{:.1} % [{:.1}, {:.1}] (n {})", 100.0 * p.fraction(), 100.0 * lo, 100.0 * hi, p.n)
}

fn format_table(results: &[Milestone], rows: &[String]) -> String {
    let mut out = String::new();
    let signal = |m: &Milestone| if m.method == MethodKind::Ddpg { "Q(z,a) - Q(z,mu)" } else { "delta" };
    out.push_str("| method | episodes | G_Ave | in band | sigma | signal > 0 | A > 0 (base rate) | sign agreement | A > 0 given signal > 0 | A > 0 given signal <= 0 | agreement where abs(A) > 2 SE | agreement with the own draw | critic, paired on the own draw | ceiling (half vs half) | action's share of Var(delta) |\n");
    out.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for m in results {
        let s = &m.sign;
        out.push_str(&format!(
            "| {} ({}) | {} | {:.2} | {:.1} % | {:.4} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            m.method.paper_name(),
            signal(m),
            m.episodes,
            m.g_ave,
            100.0 * m.in_band_fraction,
            s.sigma,
            pct(&s.signal_positive),
            pct(&s.better),
            pct(&s.agreement),
            pct(&s.precision),
            pct(&s.better_when_negative),
            pct(&s.decisive_agreement),
            pct(&s.own_draw_agreement),
            pct(&s.critic_paired_agreement),
            pct(&s.ceiling),
            if m.method == MethodKind::Ddpg {
                "-".to_string()
            } else {
                format!("{:.3}", s.action_share_of_td_variance)
            },
        ));
    }
    out.push_str("\nWhich way the update moves Act(z) (CACLA's rule: toward a when delta > 0; DDPG: along Q's slope in the action) against the way the true return rises (paired rollouts of Act(z) +- 0.1):\n\n");
    out.push_str("| method | episodes | direction agreement | ceiling (half vs half) |\n| --- | --- | --- | --- |\n");
    for m in results {
        if m.sign.direction_agreement.n > 0 {
            out.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                m.method.paper_name(),
                m.episodes,
                pct(&m.sign.direction_agreement),
                pct(&m.sign.slope_ceiling)
            ));
        }
    }
    out.push_str("\nA > 0 among the samples whose signal is above a quantile of the positive signals (does a larger TD error point more often to a better action?):\n\n");
    out.push_str("| method | episodes | signal > 0 | above its median | above its 75th percentile | above its 90th percentile |\n| --- | --- | --- | --- | --- | --- |\n");
    for m in results {
        let cells: Vec<String> = m.sign.precision_above_quantile.iter().map(|(_, p)| pct(p)).collect();
        if !cells.is_empty() {
            out.push_str(&format!("| {} | {} | {} |\n", m.method.paper_name(), m.episodes, cells.join(" | ")));
        }
    }
    if !rows.is_empty() {
        out.push_str("\nCorrelation of (a - Act(z)) and of |a - Act(z)| with delta over the actor's batches, pooled over ranges of training (correlation.csv has every block of 100 episodes):\n\n");
        out.push_str("| episodes | rows | delta > 0 | r(a - Act(z), delta) | r(abs(a - Act(z)), delta) |\n| --- | --- | --- | --- | --- |\n");
        for (lo, hi, text) in pooled_ranges(rows) {
            out.push_str(&format!("| {lo}-{hi} | {text} |\n"));
        }
    }
    out
}

/// The blocks of correlation.csv pooled into ranges (0-300, 300-3000, 3000-10000, ...):
/// the mean of the blocks' correlations and the blocks' 2.5-97.5 % spread.
fn pooled_ranges(rows: &[String]) -> Vec<(u64, u64, String)> {
    let parsed: Vec<Vec<String>> = rows.iter().map(|r| r.split(',').map(str::to_string).collect()).collect();
    let bounds = [0u64, 300, 3000, 10_000, 25_000, 50_000, u64::MAX];
    let mut out = Vec::new();
    for w in bounds.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let block: Vec<&Vec<String>> = parsed
            .iter()
            .filter(|r| r[2].parse::<u64>().is_ok_and(|e| e > lo && e <= hi) && !r[6].is_empty())
            .collect();
        if block.is_empty() {
            continue;
        }
        let col = |i: usize| -> Vec<f64> { block.iter().filter_map(|r| r[i].parse().ok()).collect() };
        let rows_n: u64 = block.iter().filter_map(|r| r[4].parse::<u64>().ok()).sum();
        let positive = col(5);
        let summary = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
            format!("{mean:+.3} (blocks {:+.3} .. {:+.3})", q(0.025), q(0.975))
        };
        let top = block.iter().filter_map(|r| r[2].parse::<u64>().ok()).max().unwrap_or(hi);
        out.push((
            lo,
            top,
            format!(
                "{rows_n} | {:.1} % | {} | {}",
                100.0 * positive.iter().sum::<f64>() / positive.len().max(1) as f64,
                summary(&col(6)),
                summary(&col(9))
            ),
        ));
    }
    out
}
