//! The paper's numerical comparison (Section 4.2): train every learning method for a
//! budget of episodes on each of K seeds, evaluate each policy with the Table 2 protocol,
//! and evaluate Imitation, which needs no training. Jobs (method x seed) run on a pool of
//! worker threads, one job per thread; every job is a pure function of its method, seed
//! and budget, so the results do not depend on the number of workers.

use crate::curve::CurvePoint;
use crate::eval::{EvalResult, TEST_EPISODES, evaluate};
use crate::method::MethodKind;
use crate::run_config::RunConfig;
use crate::trainer::{Progress, TrainError, TrainOptions, Trainer};
use follower::PolicyKind;
use nn::PolicyFile;
use simulator::{SimConfig, Start};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, mpsc};
use std::time::Instant;

/// The paper's Table 2, for comparison (its environment details differ from SPEC.md's).
pub const PAPER_TABLE2: [(MethodKind, f64, f64); 6] = [
    (MethodKind::Cacla, -98.38, 3949.60),
    (MethodKind::Imitation, -65.61, 2892.08),
    (MethodKind::Ddpg, -12.90, 12.78),
    (MethodKind::Cacer, -12.05, 26.70),
    (MethodKind::CacerP, -11.37, 16.26),
    (MethodKind::CacerDp, -11.39, 12.08),
];

/// The paper's budget: 50,000 episodes of 30 steps, one update per transition.
pub const PAPER_EPISODES: u64 = 50_000;

/// What the comparison runs and where it keeps its files.
#[derive(Debug, Clone)]
pub struct ExperimentOptions {
    /// The methods to compare (Imitation is evaluated, not trained).
    pub methods: Vec<MethodKind>,
    /// Training episodes per learning method and seed.
    pub episodes: u64,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Worker threads.
    pub jobs: usize,
    /// Environments per trainer.
    pub envs: usize,
    /// Where each job keeps its files (`<method>-seed<k>/`: checkpoint while it trains;
    /// policy, curve.csv and result.json when it has finished). A job whose result.json is
    /// there is not run again, and one with a checkpoint resumes from it, so an interrupted
    /// experiment goes on where it stood. None: nothing is written.
    pub jobs_dir: Option<PathBuf>,
    /// A learning job writes its checkpoint every this many episodes (with `jobs_dir`).
    pub checkpoint_every: u64,
}

impl ExperimentOptions {
    /// Every method and seed run once, nothing written.
    pub fn new(methods: Vec<MethodKind>, episodes: u64, seeds: u64, jobs: usize) -> Self {
        ExperimentOptions { methods, episodes, seeds, jobs, envs: 1, jobs_dir: None, checkpoint_every: 1000 }
    }
}

/// One trained and evaluated (method, seed).
#[derive(Debug, Clone)]
pub struct JobResult {
    /// The method trained (or, for Imitation, only evaluated).
    pub method: MethodKind,
    /// Run seed of the training (Imitation: 0, its one job).
    pub seed: u64,
    /// The trained policy's Table 2 row.
    pub eval: EvalResult,
    /// The training curve (Figure 4); empty for Imitation.
    pub curve: Vec<CurvePoint>,
    /// Learner updates run in training.
    pub updates: u64,
    /// Seconds of training, across every resume of the job.
    pub train_seconds: f64,
    /// The job had finished in an earlier run of the experiment (its result.json was read).
    pub reused: bool,
}

/// A row of the table: one method over all seeds.
#[derive(Debug, Clone)]
pub struct MethodSummary {
    /// The method of the row.
    pub method: MethodKind,
    /// Mean of the seeds' G_Ave (Eq. 15).
    pub g_ave_mean: f64,
    /// Sample standard deviation of G_Ave over seeds (0 for one seed).
    pub g_ave_std: f64,
    /// Mean of the seeds' Var.
    pub var_mean: f64,
    /// Mean of the seeds' fraction of follower steps inside the band d1 <= rho <= d2.
    pub in_band_mean: f64,
    /// Seeds the row is over (1 for Imitation).
    pub seeds: usize,
}

/// Every job and the table over them.
#[derive(Debug, Clone)]
pub struct ExperimentResult {
    /// Every job, in Table 2's row order, then by seed.
    pub jobs: Vec<JobResult>,
    /// One row per method, in Table 2's row order.
    pub summary: Vec<MethodSummary>,
    /// Wall-clock seconds of the whole experiment.
    pub wall_seconds: f64,
}

/// What a worker reports while it trains.
pub enum Event {
    /// A worker took a job (also one whose result is already on disk).
    Started {
        /// The job's method.
        method: MethodKind,
        /// The job's seed.
        seed: u64,
    },
    /// A trainer's progress, at most every 250 ms and at the end of its budget.
    Progress {
        /// The job's method.
        method: MethodKind,
        /// The job's seed.
        seed: u64,
        /// Where its training stands.
        progress: Progress,
    },
    /// A job's result: trained and evaluated now, or read from disk.
    Finished(Box<JobResult>),
}

/// The folder of one job under `jobs_dir`.
pub fn job_dir(jobs_dir: &Path, method: MethodKind, seed: u64) -> PathBuf {
    jobs_dir.join(format!("{}-seed{seed}", method.name()))
}

fn run_job(
    cfg: &RunConfig,
    method: MethodKind,
    seed: u64,
    opts: &ExperimentOptions,
    events: &mpsc::Sender<Event>,
) -> Result<JobResult, TrainError> {
    let sim = cfg.sim();
    let _ = events.send(Event::Started { method, seed });
    if !method.learns() {
        // Imitation: the paper's protocol starts the follower at the leader's state
        // (episode.imitation_start).
        let mut make = |ep| PolicyKind::Imitation.build(&sim, ep, 1);
        let eval = evaluate(&sim, TEST_EPISODES, 0, PolicyKind::Imitation.start(&sim), &mut make);
        return Ok(JobResult { method, seed, eval, curve: Vec::new(), updates: 0, train_seconds: 0.0, reused: false });
    }
    let dir = opts.jobs_dir.as_deref().map(|d| job_dir(d, method, seed));
    let io =
        |what: &str, path: &Path, e: std::io::Error| TrainError::Options(format!("{what} {}: {e}", path.display()));
    if let Some(dir) = &dir {
        if let Some(r) = read_result(dir, method, seed, opts.episodes)? {
            return Ok(r);
        }
        std::fs::create_dir_all(dir).map_err(|e| io("cannot create", dir, e))?;
    }
    let checkpoint = dir.as_ref().map(|d| d.join("checkpoint.safetensors"));
    let mut trainer = match &checkpoint {
        Some(ck) if ck.exists() => {
            let t = Trainer::resume(ck, Some(opts.episodes))?;
            let o = t.options();
            if (o.method, o.seed, o.envs) != (method, seed, opts.envs) {
                return Err(TrainError::Options(format!(
                    "{} holds {} seed {} ({} envs), not {method} seed {seed}",
                    ck.display(),
                    o.method,
                    o.seed,
                    o.envs
                )));
            }
            t
        }
        _ => Trainer::new(sim.clone(), cfg.learner.clone(), TrainOptions::new(method, opts.episodes, opts.envs, seed))?,
    };
    let mut last_report = Instant::now();
    while !trainer.is_done() {
        let next = match &checkpoint {
            Some(_) => (trainer.episodes_done() / opts.checkpoint_every.max(1) + 1) * opts.checkpoint_every.max(1),
            None => opts.episodes,
        };
        trainer.run_until(next, &mut |p| {
            if last_report.elapsed().as_millis() >= 250 || p.episodes_done == p.episodes_total {
                last_report = Instant::now();
                let _ = events.send(Event::Progress { method, seed, progress: *p });
            }
        });
        if let Some(ck) = &checkpoint {
            trainer.save_checkpoint(ck)?;
        }
    }
    let train_seconds = trainer.elapsed_seconds();
    let policy_file = trainer.policy()?;
    let eval = evaluate_policy(&policy_file, method, &sim)?;
    let result = JobResult {
        method,
        seed,
        eval,
        curve: trainer.curve().points().to_vec(),
        updates: trainer.method().metrics().updates,
        train_seconds,
        reused: false,
    };
    if let Some(dir) = &dir {
        policy_file.save(&dir.join("policy.safetensors"))?;
        trainer.curve().write_csv(&dir.join("curve.csv"), method, seed).map_err(|e| io("cannot write", dir, e))?;
        write_result(dir, &result, opts.episodes).map_err(|e| io("cannot write", dir, e))?;
    }
    Ok(result)
}

/// The Table 2 protocol on a trained actor (100 test episodes from the random start).
pub fn evaluate_policy(file: &PolicyFile, method: MethodKind, sim: &SimConfig) -> Result<EvalResult, TrainError> {
    let policy =
        PolicyKind::from_file(file.clone(), method.name(), sim).map_err(|e| TrainError::Options(e.to_string()))?;
    let mut make = |ep| policy.build(sim, ep, 1);
    Ok(evaluate(sim, TEST_EPISODES, 0, Start::Random, &mut make))
}

/// result.json of a finished job: the evaluation (with every episode's mean), the budget,
/// updates and time; the curve is beside it in curve.csv.
fn write_result(dir: &Path, r: &JobResult, episodes: u64) -> std::io::Result<()> {
    let json = serde_json::json!({
        "method": r.method.name(),
        "seed": r.seed,
        "episodes": episodes,
        "updates": r.updates,
        "train_seconds": r.train_seconds,
        "eval": {
            "g_ave": r.eval.g_ave,
            "var": r.eval.var,
            "in_band_fraction": r.eval.in_band,
            "episode_means": r.eval.episode_means,
        },
    });
    let tmp = dir.join("result.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&json)? + "\n")?;
    std::fs::rename(tmp, dir.join("result.json"))
}

/// The result of a job that finished in an earlier run, if its folder holds one for the
/// same method, seed and budget.
fn read_result(dir: &Path, method: MethodKind, seed: u64, episodes: u64) -> Result<Option<JobResult>, TrainError> {
    let path = dir.join("result.json");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(None) };
    let bad = |m: String| TrainError::Options(format!("{}: {m}", path.display()));
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let num = |v: &serde_json::Value, k: &str| v[k].as_f64().ok_or_else(|| bad(format!("no number `{k}`")));
    if v["method"].as_str() != Some(method.name()) || v["seed"].as_u64() != Some(seed) {
        return Err(bad(format!("holds another job than {method} seed {seed}")));
    }
    if v["episodes"].as_u64() != Some(episodes) {
        return Err(bad(format!(
            "was trained for {} episodes, not {episodes}: use another --out (or the same budget)",
            v["episodes"]
        )));
    }
    let e = &v["eval"];
    let episode_means = e["episode_means"]
        .as_array()
        .ok_or_else(|| bad("no eval.episode_means".into()))?
        .iter()
        .map(|m| m.as_f64().ok_or_else(|| bad("eval.episode_means holds a non-number".into())))
        .collect::<Result<Vec<_>, _>>()?;
    let curve = crate::curve::read_csv(&dir.join("curve.csv")).map_err(|e| bad(e))?;
    Ok(Some(JobResult {
        method,
        seed,
        eval: EvalResult {
            g_ave: num(e, "g_ave")?,
            var: num(e, "var")?,
            episode_means,
            in_band: num(e, "in_band_fraction")?,
        },
        curve,
        updates: v["updates"].as_u64().ok_or_else(|| bad("no `updates`".into()))?,
        train_seconds: num(&v, "train_seconds")?,
        reused: true,
    }))
}

/// Runs the whole comparison; `on_event` sees every worker's progress (from the calling
/// thread). Imitation is evaluated once: it has no seed-dependent part.
pub fn run(
    cfg: &RunConfig,
    opts: &ExperimentOptions,
    on_event: &mut dyn FnMut(&Event),
) -> Result<ExperimentResult, TrainError> {
    cfg.validate().map_err(|e| TrainError::Options(e.to_string()))?;
    if opts.seeds == 0 || opts.episodes == 0 || opts.jobs == 0 {
        return Err(TrainError::Options("seeds, episodes and jobs must each be >= 1".into()));
    }
    let started = Instant::now();
    // Seed by seed, and within a seed the longest jobs first: an experiment stopped half
    // way has every method on its first seeds, and the pool finishes nearly together.
    let mut queue: Vec<(MethodKind, u64)> = Vec::new();
    for &m in &opts.methods {
        let seeds = if m.learns() { opts.seeds } else { 1 };
        queue.extend((0..seeds).map(|s| (m, s)));
    }
    queue.sort_by_key(|(m, s)| (*s, cost_rank(*m)));
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel();
    let failure: Mutex<Option<TrainError>> = Mutex::new(None);
    let mut results = Vec::new();
    std::thread::scope(|scope| {
        for _ in 0..opts.jobs.min(queue.len()) {
            let tx = tx.clone();
            let (queue, next, failure) = (&queue, &next, &failure);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&(m, s)) = queue.get(i) else { break };
                    match run_job(cfg, m, s, opts, &tx) {
                        Ok(r) => {
                            let _ = tx.send(Event::Finished(Box::new(r)));
                        }
                        Err(e) => {
                            *failure.lock().unwrap() = Some(e);
                            next.store(queue.len(), Ordering::SeqCst);
                            break;
                        }
                    }
                }
            });
        }
        drop(tx);
        for ev in rx {
            on_event(&ev);
            if let Event::Finished(r) = ev {
                results.push(*r);
            }
        }
    });
    if let Some(e) = failure.into_inner().unwrap() {
        return Err(e);
    }
    results.sort_by_key(|r| (table_rank(r.method), r.seed));
    let summary = summarise(&opts.methods, &results);
    Ok(ExperimentResult { jobs: results, summary, wall_seconds: started.elapsed().as_secs_f64() })
}

/// Rough cost order, most expensive first.
fn cost_rank(m: MethodKind) -> u8 {
    match m {
        MethodKind::Ddpg => 0,
        MethodKind::CacerDp => 1,
        MethodKind::CacerP => 2,
        MethodKind::Cacer => 3,
        MethodKind::Cacla => 4,
        MethodKind::Imitation => 5,
    }
}

/// The row order of the paper's Table 2.
pub fn table_rank(m: MethodKind) -> usize {
    PAPER_TABLE2.iter().position(|(k, _, _)| *k == m).unwrap_or(usize::MAX)
}

fn summarise(methods: &[MethodKind], results: &[JobResult]) -> Vec<MethodSummary> {
    let mut ms: Vec<MethodKind> = methods.to_vec();
    ms.sort_by_key(|m| table_rank(*m));
    ms.dedup();
    ms.into_iter()
        .filter_map(|m| {
            let rows: Vec<&JobResult> = results.iter().filter(|r| r.method == m).collect();
            if rows.is_empty() {
                return None;
            }
            let n = rows.len() as f64;
            let mean = rows.iter().map(|r| r.eval.g_ave).sum::<f64>() / n;
            let std = if rows.len() > 1 {
                (rows.iter().map(|r| (r.eval.g_ave - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
            } else {
                0.0
            };
            Some(MethodSummary {
                method: m,
                g_ave_mean: mean,
                g_ave_std: std,
                var_mean: rows.iter().map(|r| r.eval.var).sum::<f64>() / n,
                in_band_mean: rows.iter().map(|r| r.eval.in_band).sum::<f64>() / n,
                seeds: rows.len(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet(cfg: &RunConfig, opts: &ExperimentOptions) -> ExperimentResult {
        run(cfg, opts, &mut |_| {}).unwrap()
    }

    #[test]
    fn an_interrupted_experiment_resumes_to_the_same_result_and_finished_jobs_are_kept() {
        let dir = std::env::temp_dir().join(format!("flock-experiment-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = RunConfig::default();
        let whole = quiet(&cfg, &ExperimentOptions::new(vec![MethodKind::Cacer], 200, 1, 1));

        // The first run stops after 100 episodes (a budget of 100 leaves its checkpoint there,
        // at a whole block of the curve, as an interruption would); without its result, the
        // 200-episode run resumes from that checkpoint.
        let mut opts = ExperimentOptions {
            jobs_dir: Some(dir.clone()),
            checkpoint_every: 50,
            ..ExperimentOptions::new(vec![MethodKind::Cacer], 100, 1, 1)
        };
        quiet(&cfg, &opts);
        let job = job_dir(&dir, MethodKind::Cacer, 0);
        std::fs::remove_file(job.join("result.json")).unwrap();
        opts.episodes = 200;
        let resumed = quiet(&cfg, &opts);
        assert!(!resumed.jobs[0].reused);
        assert_eq!(resumed.jobs[0].eval, whole.jobs[0].eval, "resuming changed the result");
        assert_eq!(resumed.jobs[0].curve, whole.jobs[0].curve);
        for f in ["policy.safetensors", "curve.csv", "result.json", "checkpoint.safetensors"] {
            assert!(job.join(f).exists(), "{f} missing");
        }

        // Run again: the finished job is read back, not trained again.
        let again = quiet(&cfg, &opts);
        assert!(again.jobs[0].reused);
        assert_eq!(again.jobs[0].eval, whole.jobs[0].eval);
        assert_eq!(again.jobs[0].curve, whole.jobs[0].curve);
        // Another budget in the same folder is refused, with the reason.
        opts.episodes = 300;
        let e = run(&cfg, &opts, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("200 episodes"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
