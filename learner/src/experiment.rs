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
use simulator::Start;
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

#[derive(Debug, Clone)]
pub struct ExperimentOptions {
    pub methods: Vec<MethodKind>,
    /// Training episodes per learning method and seed.
    pub episodes: u64,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Worker threads.
    pub jobs: usize,
    /// Environments per trainer.
    pub envs: usize,
}

/// One trained and evaluated (method, seed).
#[derive(Debug, Clone)]
pub struct JobResult {
    pub method: MethodKind,
    pub seed: u64,
    pub eval: EvalResult,
    pub curve: Vec<CurvePoint>,
    pub updates: u64,
    pub train_seconds: f64,
}

/// A row of the table: one method over all seeds.
#[derive(Debug, Clone)]
pub struct MethodSummary {
    pub method: MethodKind,
    pub g_ave_mean: f64,
    /// Sample standard deviation of G_Ave over seeds (0 for one seed).
    pub g_ave_std: f64,
    pub var_mean: f64,
    pub in_band_mean: f64,
    pub seeds: usize,
}

#[derive(Debug, Clone)]
pub struct ExperimentResult {
    pub jobs: Vec<JobResult>,
    pub summary: Vec<MethodSummary>,
    pub wall_seconds: f64,
}

/// What a worker reports while it trains.
pub enum Event {
    Started { method: MethodKind, seed: u64 },
    Progress { method: MethodKind, seed: u64, progress: Progress },
    Finished(Box<JobResult>),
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
        // Imitation: the paper's protocol starts the follower at the leader's state.
        let mut make = |ep| PolicyKind::Imitation.build(&sim, ep, 1);
        let eval = evaluate(&sim, TEST_EPISODES, 0, Start::AtLeader, &mut make);
        return Ok(JobResult { method, seed, eval, curve: Vec::new(), updates: 0, train_seconds: 0.0 });
    }
    let started = Instant::now();
    let mut trainer =
        Trainer::new(sim.clone(), cfg.learner.clone(), TrainOptions::new(method, opts.episodes, opts.envs, seed))?;
    let mut last_report = Instant::now();
    trainer.run(&mut |p| {
        if last_report.elapsed().as_millis() >= 250 || p.episodes_done == p.episodes_total {
            last_report = Instant::now();
            let _ = events.send(Event::Progress { method, seed, progress: *p });
        }
    });
    let train_seconds = started.elapsed().as_secs_f64();
    let policy = PolicyKind::from_file(trainer.policy()?, method.name(), &sim)
        .map_err(|e| TrainError::Options(e.to_string()))?;
    let mut make = |ep| policy.build(&sim, ep, 1);
    let eval = evaluate(&sim, TEST_EPISODES, 0, Start::Random, &mut make);
    Ok(JobResult {
        method,
        seed,
        eval,
        curve: trainer.curve().points().to_vec(),
        updates: trainer.method().metrics().updates,
        train_seconds,
    })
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
    // Longest jobs first, so that the pool finishes together.
    let mut queue: Vec<(MethodKind, u64)> = Vec::new();
    for &m in &opts.methods {
        let seeds = if m.learns() { opts.seeds } else { 1 };
        queue.extend((0..seeds).map(|s| (m, s)));
    }
    queue.sort_by_key(|(m, s)| (cost_rank(*m), *s));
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
