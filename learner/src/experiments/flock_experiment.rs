//! SPEC-FLOCK.md's experiment: followers in the leader's plane, at every flock size N, for
//! every baseline (blind, blind + the separation rule, Imitation) and every learned shared
//! policy (trained with N_train followers in one plane), K seeds each.
//!
//! Its folder holds one sub-folder per training job (`train/<kind>-<method>-seed<k>/`:
//! checkpoint while it trains, then policy, curve and result.json) and one JSON file per
//! evaluation (`evals/<row>-n<N>-seed<k>.json`). Whatever is there is not done again, so an
//! interrupted experiment goes on where it stood.

use crate::eval::{FlockEval, TEST_EPISODES, evaluate_flock};
use crate::method::MethodKind;
use crate::run_config::RunConfig;
use crate::trainer::{Progress, TrainError, TrainOptions, Trainer};
use follower::PolicyKind;
use nn::PolicyFile;
use serde::{Deserialize, Serialize};
use simulator::SimConfig;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What the experiment runs and where it keeps its files.
#[derive(Debug, Clone)]
pub struct FlockExperimentOptions {
    /// The learning methods: each trains a blind single-follower policy and a flock policy.
    pub methods: Vec<MethodKind>,
    /// The flock sizes N every row is measured at.
    pub followers: Vec<usize>,
    /// Followers a flock policy trains with (SPEC-FLOCK.md's N_train).
    pub train_followers: usize,
    /// Follower-episodes of a flock policy's training (a multiple of `train_followers`).
    pub flock_episodes: u64,
    /// Episodes of a blind (single-follower, SPEC.md's model) policy's training.
    pub single_episodes: u64,
    /// Seeds 0..seeds of every learned row.
    pub seeds: u64,
    /// Worker threads.
    pub jobs: usize,
    /// Test episodes per evaluation (the protocol's 100).
    pub test_episodes: u64,
    /// The experiment's folder.
    pub dir: PathBuf,
    /// A training job writes its checkpoint every this many episodes.
    pub checkpoint_every: u64,
}

/// The policies a row of the table flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum RowKind {
    /// A single-follower policy of SPEC.md's model flown by every follower.
    Blind(MethodKind),
    /// The same, its roll command corrected by the separation rule.
    BlindRule(MethodKind),
    /// Copies the leader's setpoint.
    Imitation,
    /// A shared policy trained in one plane.
    Learned(MethodKind),
    /// The same, its roll command corrected by the separation rule at flight time.
    LearnedRule(MethodKind),
}

impl RowKind {
    /// The name of the row in files and tables.
    pub fn name(&self) -> String {
        match self {
            RowKind::Blind(m) => format!("blind-{}", m.name()),
            RowKind::BlindRule(m) => format!("blind+rule-{}", m.name()),
            RowKind::Imitation => "imitation".into(),
            RowKind::Learned(m) => format!("learned-{}", m.name()),
            RowKind::LearnedRule(m) => format!("learned+rule-{}", m.name()),
        }
    }

    /// What the row is, for a reader of the table.
    pub fn describe(&self) -> String {
        match self {
            RowKind::Blind(m) => format!("blind ({} policy of one follower)", m.paper_name()),
            RowKind::BlindRule(m) => format!("blind + separation rule ({})", m.paper_name()),
            RowKind::Imitation => "Imitation".into(),
            RowKind::Learned(m) => format!("learned flock ({})", m.paper_name()),
            RowKind::LearnedRule(m) => format!("learned flock + separation rule ({})", m.paper_name()),
        }
    }

    fn seeded(&self) -> bool {
        !matches!(self, RowKind::Imitation)
    }
}

/// One evaluation: a row's policy of one seed at one flock size.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FlockEvalRecord {
    /// The row (its name).
    pub row: String,
    /// The training seed of its policy (0 for Imitation).
    pub seed: u64,
    /// The measures.
    pub eval: FlockEval,
}

/// A row of the table at one N: means over seeds, collisions summed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FlockSummary {
    /// The row's name.
    pub row: String,
    /// What it is.
    pub describe: String,
    /// Followers.
    pub followers: usize,
    /// Seeds it is over.
    pub seeds: usize,
    /// Mean in-band fraction.
    pub in_band: f64,
    /// Mean G_Ave (Eq. 15 of SPEC.md's g).
    pub g_ave: f64,
    /// Collisions (pair, substep), summed over seeds.
    pub collisions: u64,
    /// Episodes with a collision, summed over seeds.
    pub episodes_with_collision: u64,
    /// Episodes flown, summed over seeds.
    pub episodes: u64,
    /// Mean LoS fraction of follower-substeps.
    pub los: f64,
    /// The worst episode's min separation over every seed (m).
    pub min_separation_worst: f64,
    /// Mean over seeds of the mean per-episode min separation (m).
    pub min_separation_mean: f64,
}

/// Every evaluation and the table over them.
#[derive(Debug, Clone)]
pub struct FlockExperimentResult {
    /// Every evaluation, by row, N and seed.
    pub evals: Vec<FlockEvalRecord>,
    /// The table: by N, then row.
    pub summary: Vec<FlockSummary>,
    /// Wall-clock seconds of this run of it.
    pub wall_seconds: f64,
}

/// One training job: a blind single-follower policy, or a flock policy in one plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TrainJob {
    method: MethodKind,
    seed: u64,
    flock: bool,
}

impl TrainJob {
    fn dir(&self, root: &Path) -> PathBuf {
        let kind = if self.flock { "flock" } else { "single" };
        root.join("train").join(format!("{kind}-{}-seed{}", self.method.name(), self.seed))
    }
}

/// The finished training job's record (result.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainRecord {
    method: String,
    seed: u64,
    followers: usize,
    same_altitude: bool,
    episodes: u64,
    updates: u64,
    train_seconds: f64,
}

/// The environment a row is measured in, and a flock policy trained in: `sim` in one plane.
pub fn one_plane(sim: &SimConfig) -> SimConfig {
    let mut s = sim.clone();
    s.flock.same_altitude = true;
    s
}

fn blind_sim(sim: &SimConfig) -> SimConfig {
    let mut s = sim.clone();
    s.flock.same_altitude = false;
    s
}

fn io_err(what: &str, path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Options(format!("{what} {}: {e}", path.display()))
}

/// Trains one job to its folder (or reads the policy it left there).
fn train(
    cfg: &RunConfig,
    job: TrainJob,
    opts: &FlockExperimentOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<PolicyFile, TrainError> {
    let dir = job.dir(&opts.dir);
    let (sim, followers, episodes) = if job.flock {
        (one_plane(&cfg.sim()), opts.train_followers, opts.flock_episodes)
    } else {
        (blind_sim(&cfg.sim()), 1, opts.single_episodes)
    };
    let want = |updates, train_seconds| TrainRecord {
        method: job.method.name().into(),
        seed: job.seed,
        followers,
        same_altitude: job.flock,
        episodes,
        updates,
        train_seconds,
    };
    let result = dir.join("result.json");
    if let Ok(text) = std::fs::read_to_string(&result) {
        let r: TrainRecord = serde_json::from_str(&text).map_err(|e| io_err("cannot read", &result, e))?;
        if r != want(r.updates, r.train_seconds) {
            return Err(io_err("holds another job:", &result, "use another --out (or the same budget)"));
        }
        return Ok(PolicyFile::load(&dir.join("policy.safetensors"))?);
    }
    std::fs::create_dir_all(&dir).map_err(|e| io_err("cannot create", &dir, e))?;
    let ck = dir.join("checkpoint.safetensors");
    let mut trainer = if ck.exists() {
        Trainer::resume(&ck, Some(episodes))?
    } else {
        let o = TrainOptions { followers, ..TrainOptions::new(job.method, episodes, 1, job.seed) };
        Trainer::new(sim, cfg.learner.clone(), o)?
    };
    let every = (opts.checkpoint_every.max(1)).div_ceil(followers as u64) * followers as u64;
    while !trainer.is_done() {
        trainer.run_until((trainer.episodes_done() / every + 1) * every, progress);
        trainer.save_checkpoint(&ck)?;
    }
    let policy = trainer.policy()?;
    policy.save(&dir.join("policy.safetensors"))?;
    trainer
        .curve()
        .write_csv(&dir.join("curve.csv"), job.method, job.seed)
        .map_err(|e| io_err("cannot write", &dir, e))?;
    let record = want(trainer.method().metrics().updates, trainer.elapsed_seconds());
    let json = serde_json::to_string_pretty(&record).expect("a record serialises") + "\n";
    std::fs::write(&result, json).map_err(|e| io_err("cannot write", &result, e))?;
    Ok(policy)
}

/// The rows of the table, in its order.
pub fn rows(methods: &[MethodKind]) -> Vec<RowKind> {
    let mut rows = vec![RowKind::Imitation];
    rows.extend(methods.iter().map(|&m| RowKind::Blind(m)));
    rows.extend(methods.iter().map(|&m| RowKind::BlindRule(m)));
    rows.extend(methods.iter().map(|&m| RowKind::Learned(m)));
    rows.extend(methods.iter().map(|&m| RowKind::LearnedRule(m)));
    rows
}

/// The policy a row flies for one seed, from the trained policies.
fn policy_of(
    row: RowKind,
    seed: u64,
    sim: &SimConfig,
    trained: &[(TrainJob, Arc<PolicyFile>)],
) -> Result<PolicyKind, TrainError> {
    let find = |method, flock| {
        trained
            .iter()
            .find(|(j, _)| j.method == method && j.seed == seed && j.flock == flock)
            .map(|(_, p)| (**p).clone())
            .expect("every job was trained before the evaluations")
    };
    let bad = |e: follower::PolicyError| TrainError::Options(e.to_string());
    Ok(match row {
        RowKind::Imitation => PolicyKind::Imitation,
        RowKind::Blind(m) => PolicyKind::blind(find(m, false), m.name(), sim, false).map_err(bad)?,
        RowKind::BlindRule(m) => PolicyKind::blind(find(m, false), m.name(), sim, true).map_err(bad)?,
        RowKind::Learned(m) => PolicyKind::from_file(find(m, true), m.name(), sim).map_err(bad)?,
        RowKind::LearnedRule(m) => PolicyKind::ruled(find(m, true), m.name(), sim).map_err(bad)?,
    })
}

/// Runs every job on a pool of `jobs` threads, stopping at the first error.
fn pool<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    work: &(dyn Fn(&T) -> Result<R, TrainError> + Sync),
) -> Result<Vec<R>, TrainError> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<(usize, R)>> = Mutex::new(Vec::new());
    let failure: Mutex<Option<TrainError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(item) = items.get(i) else { break };
                    match work(item) {
                        Ok(r) => out.lock().unwrap().push((i, r)),
                        Err(e) => {
                            *failure.lock().unwrap() = Some(e);
                            next.store(items.len(), Ordering::SeqCst);
                            break;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap() {
        return Err(e);
    }
    let mut out = out.into_inner().unwrap();
    out.sort_by_key(|(i, _)| *i);
    Ok(out.into_iter().map(|(_, r)| r).collect())
}

/// Trains what is missing, evaluates every row at every N and seed, and tabulates.
/// `report` gets a line for each job started and finished (from the worker threads).
pub fn run(
    cfg: &RunConfig,
    opts: &FlockExperimentOptions,
    report: &(dyn Fn(&str) + Sync),
) -> Result<FlockExperimentResult, TrainError> {
    check_options(cfg, opts)?;
    let started = Instant::now();
    let trained = train_all(cfg, opts, report)?;
    let sim = one_plane(&cfg.sim());
    let evals_dir = opts.dir.join("evals");
    std::fs::create_dir_all(&evals_dir).map_err(|e| io_err("cannot create", &evals_dir, e))?;
    let rows_of = RowEvaluation { sim: &sim, trained: &trained, opts, report };
    let records = pool(&eval_jobs(opts), opts.jobs, &|&(row, n, seed)| {
        let path = evals_dir.join(format!("{}-n{n}-seed{seed}.json", row.name()));
        rows_of.evaluate(&path, row, n, seed)
    })?;
    let summary = summarise(&opts.followers, &rows(&opts.methods), &records);
    Ok(FlockExperimentResult { evals: records, summary, wall_seconds: started.elapsed().as_secs_f64() })
}

fn check_options(cfg: &RunConfig, opts: &FlockExperimentOptions) -> Result<(), TrainError> {
    cfg.validate().map_err(|e| TrainError::Options(e.to_string()))?;
    if opts.seeds == 0 || opts.followers.is_empty() || opts.followers.contains(&0) || opts.train_followers == 0 {
        return Err(TrainError::Options("seeds, followers and train followers must each be >= 1".into()));
    }
    if !opts.flock_episodes.is_multiple_of(opts.train_followers as u64) || opts.flock_episodes == 0 {
        return Err(TrainError::Options(format!(
            "flock episodes = {} must be a positive multiple of the {} training followers",
            opts.flock_episodes, opts.train_followers
        )));
    }
    Ok(())
}

/// Every method's flock and single-follower policy of every seed, trained (or read back).
fn train_all(
    cfg: &RunConfig,
    opts: &FlockExperimentOptions,
    report: &(dyn Fn(&str) + Sync),
) -> Result<Vec<(TrainJob, Arc<PolicyFile>)>, TrainError> {
    let mut jobs = Vec::new();
    for seed in 0..opts.seeds {
        for &method in &opts.methods {
            jobs.push(TrainJob { method, seed, flock: true });
            jobs.push(TrainJob { method, seed, flock: false });
        }
    }
    pool(&jobs, opts.jobs, &|job| {
        let kind = if job.flock { "flock" } else { "single" };
        let name = format!("{kind} {} seed {}", job.method, job.seed);
        report(&format!("train {name}"));
        let mut last = Instant::now();
        let policy = train(cfg, *job, opts, &mut |p| {
            if last.elapsed().as_secs() >= 30 {
                last = Instant::now();
                report(&format!("  {name}: {} / {} episodes", p.episodes_done, p.episodes_total));
            }
        })?;
        report(&format!("trained {name}"));
        Ok((*job, Arc::new(policy)))
    })
}

/// Every (row, N, seed) to evaluate, the biggest flocks first: the pool then finishes
/// nearly together.
fn eval_jobs(opts: &FlockExperimentOptions) -> Vec<(RowKind, usize, u64)> {
    let mut evals = Vec::new();
    for &n in &opts.followers {
        for row in rows(&opts.methods) {
            for seed in 0..if row.seeded() { opts.seeds } else { 1 } {
                evals.push((row, n, seed));
            }
        }
    }
    evals.sort_by_key(|&(_, n, _)| std::cmp::Reverse(n));
    evals
}

/// What evaluating a row needs: the one-plane world, the trained policies, the options and
/// the progress lines.
struct RowEvaluation<'a> {
    sim: &'a SimConfig,
    trained: &'a [(TrainJob, Arc<PolicyFile>)],
    opts: &'a FlockExperimentOptions,
    report: &'a (dyn Fn(&str) + Sync),
}

impl RowEvaluation<'_> {
    /// One row at N followers and one seed: the record at `path` if it holds as many test
    /// episodes, else evaluated and written there.
    fn evaluate(&self, path: &Path, row: RowKind, n: usize, seed: u64) -> Result<FlockEvalRecord, TrainError> {
        let (sim, opts, report) = (self.sim, self.opts, self.report);
        if let Ok(text) = std::fs::read_to_string(path) {
            let r: FlockEvalRecord = serde_json::from_str(&text).map_err(|e| io_err("cannot read", path, e))?;
            if r.eval.episodes == opts.test_episodes {
                return Ok(r);
            }
        }
        let policy = policy_of(row, seed, sim, self.trained)?;
        let t = Instant::now();
        let eval = evaluate_flock(sim, opts.test_episodes, 0, n, &policy);
        report(&format!(
            "{} N={n} seed {seed}: in band {:.1} %, LoS {:.2} %, collisions {} ({:.0} s)",
            row.name(),
            100.0 * eval.in_band,
            100.0 * eval.los,
            eval.collisions,
            t.elapsed().as_secs_f64()
        ));
        let r = FlockEvalRecord { row: row.name(), seed, eval };
        let json = serde_json::to_string_pretty(&r).expect("a record serialises") + "\n";
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, json)
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| io_err("cannot write", path, e))?;
        Ok(r)
    }
}

/// The policies of a finished (or partly finished) experiment's folder, by row, for one seed:
/// what its figures fly.
pub fn trained_policy(dir: &Path, row: RowKind, seed: u64, sim: &SimConfig) -> Result<PolicyKind, TrainError> {
    let job = |method, flock| TrainJob { method, seed, flock };
    let load = |j: TrainJob| -> Result<(TrainJob, Arc<PolicyFile>), TrainError> {
        Ok((j, Arc::new(PolicyFile::load(&j.dir(dir).join("policy.safetensors"))?)))
    };
    let trained = match row {
        RowKind::Imitation => vec![],
        RowKind::Blind(m) | RowKind::BlindRule(m) => vec![load(job(m, false))?],
        RowKind::Learned(m) | RowKind::LearnedRule(m) => vec![load(job(m, true))?],
    };
    policy_of(row, seed, &one_plane(sim), &trained)
}

fn summarise(followers: &[usize], rows: &[RowKind], records: &[FlockEvalRecord]) -> Vec<FlockSummary> {
    let mut out = Vec::new();
    for &n in followers {
        for row in rows {
            let name = row.name();
            let e: Vec<&FlockEval> =
                records.iter().filter(|r| r.row == name && r.eval.followers == n).map(|r| &r.eval).collect();
            if e.is_empty() {
                continue;
            }
            let k = e.len() as f64;
            let mean = |f: &dyn Fn(&FlockEval) -> f64| e.iter().map(|x| f(x)).sum::<f64>() / k;
            out.push(FlockSummary {
                row: name,
                describe: row.describe(),
                followers: n,
                seeds: e.len(),
                in_band: mean(&|x| x.in_band),
                g_ave: mean(&|x| x.g_ave),
                collisions: e.iter().map(|x| x.collisions).sum(),
                episodes_with_collision: e.iter().map(|x| x.episodes_with_collision).sum(),
                episodes: e.iter().map(|x| x.episodes).sum(),
                los: mean(&|x| x.los),
                min_separation_worst: e.iter().map(|x| x.min_separation_worst).fold(f64::INFINITY, f64::min),
                min_separation_mean: mean(&|x| x.min_separation_mean),
            });
        }
    }
    out
}

/// The protocol's test episodes.
pub const DEFAULT_TEST_EPISODES: u64 = TEST_EPISODES;
