//! `flock experiment flock`: SPEC-FLOCK.md's experiment (issue 24). Every baseline (blind,
//! blind + the separation rule, Imitation) and every learned shared policy at every flock
//! size N in one plane, K seeds; the table, and the figures: trajectories of an 8-follower
//! episode, the smallest pair distance over time with d_safe and d_col drawn, in band and
//! LoS against N. Resumable: the same command with the same --out goes on where it stood.

use anyhow::{Context, Result};
use learner::MethodKind;
use learner::flock_experiment::{self, FlockExperimentOptions, FlockSummary, RowKind, one_plane};
use plots::{Band, Chart, Figure, Line};
use simulator::{EpisodeId, RandomLeader, SimConfig, World};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The flags of `flock experiment flock`.
#[derive(Debug, clap::Args)]
pub struct FlockArgs {
    /// Flock sizes N to measure every row at (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 4, 8, 16, 32, 64])]
    pub followers: Vec<usize>,
    /// Seeds of every learned row: 0..K-1.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
    /// Learning methods (comma-separated): each gives a blind row, a blind + rule row and a
    /// learned row.
    #[arg(long, value_delimiter = ',', default_values_t = [MethodKind::Ddpg, MethodKind::CacerDp])]
    pub methods: Vec<MethodKind>,
    /// Followers a flock policy trains with (N_train).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub train_followers: u64,
    /// Follower-episodes of a flock policy's training (a multiple of --train-followers).
    #[arg(long, default_value_t = DEFAULT_FLOCK_EPISODES, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Episodes of a blind policy's training (one follower, SPEC.md's model).
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..))]
    pub single_episodes: u64,
    /// Test episodes of every evaluation (the protocol's 100).
    #[arg(long, default_value_t = flock_experiment::DEFAULT_TEST_EPISODES, value_parser = clap::value_parser!(u64).range(1..))]
    pub test_episodes: u64,
    /// Jobs at once [default: the number of cores].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: Option<u64>,
    /// TOML file overriding any parameter (its `[flock]` section included).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A training job writes its checkpoint every this many episodes.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Run folder [default: runs/flock-<UTC time>]; the same --out resumes.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Default training budget of a flock policy, in follower-episodes.
pub const DEFAULT_FLOCK_EPISODES: u64 = 16_000;

/// Runs the experiment as the flags say.
pub fn run(a: FlockArgs) -> Result<()> {
    anyhow::ensure!(
        a.methods.iter().all(|m| m.learns()),
        "--methods names learning methods (Imitation is a row of its own)"
    );
    anyhow::ensure!(!a.followers.is_empty() && !a.followers.contains(&0), "--followers must be >= 1 each");
    let cfg = crate::config::load_config(a.config.as_ref())?;
    // An --out folder that holds this experiment already is resumed, finished or not
    // (claim_config refuses one of another configuration).
    let dir = match &a.out {
        Some(dir) => dir.clone(),
        None => crate::run_dir::create(None, "flock")?,
    };
    crate::run_dir::claim_config(&dir, &cfg)?;
    let jobs =
        a.jobs.map(|j| j as usize).unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut followers = a.followers.clone();
    followers.sort_unstable();
    followers.dedup();
    let opts = FlockExperimentOptions {
        methods: a.methods.clone(),
        followers: followers.clone(),
        train_followers: a.train_followers as usize,
        flock_episodes: a.episodes,
        single_episodes: a.single_episodes,
        seeds: a.seeds,
        jobs,
        test_episodes: a.test_episodes,
        dir: dir.clone(),
        checkpoint_every: a.checkpoint_every,
    };
    eprintln!("flock experiment in {} ({jobs} jobs at once)", dir.display());
    let r = flock_experiment::run(&cfg, &opts, &|line| eprintln!("{line}"))?;
    let table = table(&r.summary, &cfg.sim());
    print!("{table}");
    std::fs::write(dir.join("table.md"), &table).context("cannot write table.md")?;
    let json = serde_json::json!({ "summary": r.summary, "evals": r.evals });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&json)? + "\n")
        .context("cannot write summary.json")?;
    figures(&dir, &cfg.sim(), &a.methods, &followers, &r.summary)?;
    eprintln!("wrote {} ({:.0} s)", dir.display(), r.wall_seconds);
    Ok(())
}

/// The table of every row at every N, as markdown.
pub fn table(summary: &[FlockSummary], sim: &SimConfig) -> String {
    let f = &sim.flock;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| N | policy | seeds | in band | G_Ave | collisions (pair-substeps < {} m) | episodes with a collision | LoS (< {} m) | min separation: worst / mean (m) |",
        f.d_col_m, f.d_safe_m
    );
    let _ = writeln!(s, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in summary {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} % | {:.2} | {} | {} of {} | {:.2} % | {:.2} / {:.2} |",
            r.followers,
            r.describe,
            r.seeds,
            100.0 * r.in_band,
            r.g_ave,
            r.collisions,
            r.episodes_with_collision,
            r.episodes,
            100.0 * r.los,
            r.min_separation_worst,
            r.min_separation_mean
        );
    }
    s
}

/// One episode flown for the figures: every UAV's track and the smallest pair distance of
/// every control period.
struct Trace {
    tracks: Vec<Vec<(f64, f64)>>,
    period_min: Vec<(f64, f64)>,
}

fn trace(sim: &SimConfig, followers: usize, policy: &follower::PolicyKind, seed: u64) -> Trace {
    let ep = EpisodeId::test(seed);
    let mut world = World::new(sim, followers, ep, policy.start(sim));
    world.track_separation();
    let mut leader = RandomLeader::new(sim, ep);
    let mut policies: Vec<_> = (0..followers).map(|f| policy.build(sim, ep, f as u32 + 1)).collect();
    let mut z = vec![0.0; world.inputs()];
    let mut setpoints = vec![0.0; followers];
    let at = |w: &World| (0..=followers).map(|i| (w.uav(i).x, w.uav(i).y)).collect::<Vec<_>>();
    let mut tracks: Vec<Vec<(f64, f64)>> = at(&world).into_iter().map(|p| vec![p]).collect();
    let mut period_min = Vec::new();
    while !world.is_done() {
        for (f, p) in policies.iter_mut().enumerate() {
            world.observe_into(f, &mut z);
            setpoints[f] = p.command(&z).setpoint;
        }
        world.step(&setpoints, &mut leader);
        for (t, p) in tracks.iter_mut().zip(at(&world)) {
            t.push(p);
        }
        let t = world.step_index() as f64 * sim.uav.control_period_s;
        period_min.push((t, world.period_min_separation().expect("tracked")));
    }
    Trace { tracks, period_min }
}

/// The experiment's figures, from its folder's policies (seed 0) and its table.
fn figures(
    dir: &Path,
    sim: &SimConfig,
    methods: &[MethodKind],
    followers: &[usize],
    summary: &[FlockSummary],
) -> Result<()> {
    let plane = one_plane(sim);
    let rows = flock_experiment::rows(methods);
    let n = 8;
    // Trajectories of an 8-follower episode (the paper's Figure 5 with 8): the first
    // method's learned flock beside its blind baseline.
    let mut panels = Vec::new();
    for row in [RowKind::Learned(methods[0]), RowKind::Blind(methods[0])] {
        let policy = flock_experiment::trained_policy(dir, row, 0, sim)?;
        let t = trace(&plane, n, &policy, 0);
        let name = |u: usize| if u == 0 { "leader".to_string() } else { format!("follower {u}") };
        panels.push(Chart {
            title: format!("{}: {n} followers in one plane, test seed 0", row.describe()),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            lines: t
                .tracks
                .iter()
                .enumerate()
                .map(|(u, p)| Line { label: name(u), points: p.clone(), colour: u })
                .collect(),
            equal_aspect: true,
            ..Default::default()
        });
    }
    Figure::new(panels).with_height(800).save(&dir.join("trajectories-8"))?;

    let f = &sim.flock;
    // The first method's rows and Imitation (every row would crowd the chart).
    let lines = rows
        .iter()
        .enumerate()
        .filter(|(_, row)| match row {
            RowKind::Imitation => true,
            RowKind::Blind(m) | RowKind::BlindRule(m) | RowKind::Learned(m) | RowKind::LearnedRule(m) => {
                *m == methods[0]
            }
        })
        .map(|(k, &row)| {
            let policy = flock_experiment::trained_policy(dir, row, 0, sim)?;
            Ok(Line { label: row.describe(), points: trace(&plane, n, &policy, 0).period_min, colour: k })
        })
        .collect::<Result<Vec<_>>>()?;
    Figure::new(vec![Chart {
        title: format!("Smallest pair distance in each control period, {n} followers in one plane, test seed 0"),
        x_label: format!("time (s; one control step = {} s)", sim.uav.control_period_s),
        y_label: "min pair distance (m)".into(),
        lines,
        bands: vec![
            Band { label: format!("loss of separation (< d_safe = {} m)", f.d_safe_m), lo: f.d_col_m, hi: f.d_safe_m },
            Band { label: format!("collision (< d_col = {} m)", f.d_col_m), lo: 0.0, hi: f.d_col_m },
        ],
        ..Default::default()
    }])
    .save(&dir.join("min-separation-8"))?;

    let against_n = |pick: fn(&FlockSummary) -> f64| -> Vec<Line> {
        rows.iter()
            .enumerate()
            .map(|(k, row)| Line {
                label: row.describe(),
                points: followers
                    .iter()
                    .filter_map(|&n| summary.iter().find(|s| s.row == row.name() && s.followers == n))
                    .map(|s| (s.followers as f64, pick(s)))
                    .collect(),
                colour: k,
            })
            .collect()
    };
    Figure::new(vec![
        Chart {
            title: "In band against flock size (mean over seeds)".into(),
            x_label: "followers N".into(),
            y_label: "follower-steps in the 40-65 m band (%)".into(),
            lines: against_n(|s| 100.0 * s.in_band),
            ..Default::default()
        },
        Chart {
            title: "Loss of separation against flock size (mean over seeds)".into(),
            x_label: "followers N".into(),
            y_label: format!("follower-substeps with a UAV < {} m (%)", f.d_safe_m),
            lines: against_n(|s| 100.0 * s.los),
            ..Default::default()
        },
    ])
    .with_height(380)
    .save(&dir.join("against-n"))?;
    Ok(())
}
