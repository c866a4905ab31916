//! `flock plot RUN_DIR`: the paper's figures from a run's files, as PNG and SVG.
//!
//! - Figure 4, training curves: `curve.csv` of a `flock train` run or `curves.csv` of
//!   `flock experiment table2` (columns `method,seed,episodes,g_ave,updates`); one line per
//!   method, the mean over its seeds.
//! - Figure 5, trajectories, and Figure 6, g, rho and z3 over time per follower: a flight
//!   table in the `flock rollout` format (`flight.csv`, which `flock train` writes: one test
//!   episode flown with the trained policy); the first episode of the table.

use anyhow::{Context, Result, bail, ensure};
use plots::{Band, Chart, Figure, Line};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The flags of `flock plot`.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// A run folder (curve.csv / curves.csv, flight.csv), or one of those files.
    pub path: PathBuf,
    /// Where the figures go [default: beside the files read].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// File stem of Figure 4 (training curves), `.png` and `.svg`.
pub const FIGURE4: &str = "figure4-training-curves";
/// File stem of Figure 5 (trajectories).
pub const FIGURE5: &str = "figure5-trajectories";
/// File stem of Figure 6 (g, rho and z3 over time).
pub const FIGURE6: &str = "figure6-station-keeping";

/// What the figures need to know of the run's configuration.
#[derive(Debug, Clone, Copy)]
pub struct PlotConfig {
    /// Control period T (s): the time axis of Figures 5 and 6.
    pub control_period_s: f64,
    /// Inner radius d1 of the band (m), drawn in Figure 6.
    pub d1_m: f64,
    /// Outer radius d2 of the band (m), drawn in Figure 6.
    pub d2_m: f64,
}

impl PlotConfig {
    /// The values of a run's simulator configuration.
    pub fn of(cfg: &simulator::SimConfig) -> PlotConfig {
        PlotConfig { control_period_s: cfg.uav.control_period_s, d1_m: cfg.mdp.d1_m, d2_m: cfg.mdp.d2_m }
    }
}

/// Draws every figure the files found allow, and prints where each went.
pub fn run(a: PlotArgs) -> Result<()> {
    let (dir, files) = if a.path.is_dir() {
        let found: Vec<PathBuf> =
            ["curve.csv", "curves.csv", "flight.csv"].iter().map(|f| a.path.join(f)).filter(|p| p.exists()).collect();
        ensure!(
            !found.is_empty(),
            "{} holds none of curve.csv, curves.csv, flight.csv: is it a run folder of flock train or flock experiment?",
            a.path.display()
        );
        (a.path.clone(), found)
    } else {
        ensure!(a.path.exists(), "{} does not exist", a.path.display());
        (a.path.parent().map(Path::to_path_buf).unwrap_or_default(), vec![a.path.clone()])
    };
    // The run's config.toml, if it has one, says the control period and the band.
    let config = dir.join("config.toml");
    let cfg = crate::config::load_config(config.exists().then_some(&config))?.sim();
    let out = a.out.unwrap_or(dir);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    for f in files {
        for written in plot_file(&f, &out, PlotConfig::of(&cfg))? {
            println!("{}", written.display());
        }
    }
    Ok(())
}

/// Draws the figures one file holds (by its header) into `out`; returns the files written.
pub fn plot_file(file: &Path, out: &Path, cfg: PlotConfig) -> Result<Vec<PathBuf>> {
    let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let header = text.lines().next().unwrap_or("");
    if header == "method,seed,episodes,g_ave,updates" {
        Ok(figure4(&text).with_context(|| file.display().to_string())?.save(&out.join(FIGURE4))?)
    } else if header == crate::rollout::CSV_HEADER {
        let (f5, f6) = flight_figures(&text, cfg).with_context(|| file.display().to_string())?;
        let mut files = f5.save(&out.join(FIGURE5))?;
        files.extend(f6.save(&out.join(FIGURE6))?);
        Ok(files)
    } else {
        bail!("{}: neither a training curve nor a flight table (header {header:?})", file.display())
    }
}

/// A follower-only column: empty (no value for that step) reads as NaN, which no chart draws.
fn num_or_gap(field: &str, what: &str, line: usize) -> Result<f64> {
    if field.is_empty() { Ok(f64::NAN) } else { num(Some(field), what, line) }
}

fn num(field: Option<&str>, what: &str, line: usize) -> Result<f64> {
    let f = field.with_context(|| format!("line {line}: no {what} column"))?;
    f.parse().with_context(|| format!("line {line}: {what} {f:?} is not a number"))
}

/// Figure 4: G_Ave against training episodes, one line per method (the mean over its
/// seeds) with the spread over seeds shaded (min to max) when there are several.
pub fn figure4(csv: &str) -> Result<Figure> {
    // method -> episodes -> every seed's G_Ave there
    let mut by: BTreeMap<String, BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
    let mut seeds: BTreeMap<String, std::collections::BTreeSet<String>> = BTreeMap::new();
    for (i, row) in csv.lines().enumerate().skip(1).filter(|(_, r)| !r.is_empty()) {
        let mut f = row.split(',');
        let method = f.next().unwrap_or_default().to_string();
        let seed = f.next().unwrap_or_default().to_string();
        let episodes = num(f.next(), "episodes", i + 1)? as u64;
        let g = num(f.next(), "g_ave", i + 1)?;
        by.entry(method.clone()).or_default().entry(episodes).or_default().push(g);
        seeds.entry(method).or_default().insert(seed);
    }
    ensure!(!by.is_empty(), "no curve points");
    let mut lines = Vec::new();
    let mut spreads = Vec::new();
    for (k, (method, points)) in by.iter().enumerate() {
        let n = seeds[method].len();
        lines.push(Line {
            label: if n > 1 { format!("{method} (mean of {n} seeds, min-max shaded)") } else { method.clone() },
            points: points.iter().map(|(e, gs)| (*e as f64, gs.iter().sum::<f64>() / gs.len() as f64)).collect(),
            colour: k + 1,
        });
        if n > 1 {
            let spread = |e: u64, gs: &[f64]| {
                (e as f64, gs.iter().copied().fold(f64::MAX, f64::min), gs.iter().copied().fold(f64::MIN, f64::max))
            };
            spreads
                .push(plots::Spread { points: points.iter().map(|(e, gs)| spread(*e, gs)).collect(), colour: k + 1 });
        }
    }
    Ok(Figure::new(vec![Chart {
        title: "Training curves (Figure 4): G_Ave per block of training episodes, exploration on".into(),
        x_label: "training follower-episodes".into(),
        y_label: "G_Ave (mean reward per step)".into(),
        lines,
        spreads,
        // Training curves rise: the legend goes below them.
        legend_lower_right: true,
        ..Default::default()
    }]))
}

/// One UAV's rows of the first episode of a flight table.
#[derive(Debug, Default)]
struct Track {
    xy: Vec<(f64, f64)>,
    /// (time, g), (time, rho), (time, z3): followers only.
    g: Vec<(f64, f64)>,
    rho: Vec<(f64, f64)>,
    z3: Vec<(f64, f64)>,
}

/// An angle in (-180, 180] jumps by about 360 degrees when it wraps: a gap there instead
/// of a line across the chart.
fn break_wraps(series: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(series.len());
    for (i, p) in series.iter().enumerate() {
        if i > 0 && (p.1 - series[i - 1].1).abs() > 180.0 {
            out.push((f64::NAN, f64::NAN));
        }
        out.push(*p);
    }
    out
}

/// Figures 5 and 6 from a flight table.
pub fn flight_figures(csv: &str, cfg: PlotConfig) -> Result<(Figure, Figure)> {
    let cols: Vec<&str> = crate::rollout::CSV_HEADER.split(',').collect();
    let at = |name: &str| cols.iter().position(|c| *c == name).expect("a column of the header");
    let (c_ep, c_step, c_uav, c_x, c_y, c_z3, c_rho, c_g) =
        (at("episode"), at("step"), at("uav"), at("x_m"), at("y_m"), at("z3_deg"), at("rho_m"), at("g"));
    let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
    let mut first_episode = None;
    for (i, row) in csv.lines().enumerate().skip(1).filter(|(_, r)| !r.is_empty()) {
        let f: Vec<&str> = row.split(',').collect();
        ensure!(f.len() == cols.len(), "line {}: {} columns, expected {}", i + 1, f.len(), cols.len());
        let episode = f[c_ep];
        if *first_episode.get_or_insert(episode.to_string()) != episode {
            break;
        }
        let uav = num(Some(f[c_uav]), "uav", i + 1)? as u32;
        let t = num(Some(f[c_step]), "step", i + 1)? * cfg.control_period_s;
        let tr = tracks.entry(uav).or_default();
        tr.xy.push((num(Some(f[c_x]), "x_m", i + 1)?, num(Some(f[c_y]), "y_m", i + 1)?));
        if uav > 0 {
            tr.g.push((t, num_or_gap(f[c_g], "g", i + 1)?));
            tr.rho.push((t, num_or_gap(f[c_rho], "rho_m", i + 1)?));
            tr.z3.push((t, num_or_gap(f[c_z3], "z3_deg", i + 1)?));
        }
    }
    ensure!(tracks.len() >= 2, "a flight table needs the leader and at least one follower");
    for t in tracks.values_mut() {
        t.z3 = break_wraps(&t.z3);
    }
    let name = |uav: u32| if uav == 0 { "leader".to_string() } else { format!("follower {uav}") };
    let trajectories = Chart {
        title: "Trajectories (Figure 5)".into(),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        lines: tracks
            .iter()
            .map(|(u, t)| Line { label: name(*u), points: t.xy.clone(), colour: *u as usize })
            .collect(),
        equal_aspect: true,
        ..Default::default()
    };
    let followers = || tracks.iter().filter(|(u, _)| **u > 0);
    let series = |pick: fn(&Track) -> &Vec<(f64, f64)>| -> Vec<Line> {
        followers().map(|(u, t)| Line { label: name(*u), points: pick(t).clone(), colour: *u as usize }).collect()
    };
    let time = format!("time (s; one control step = {} s)", cfg.control_period_s);
    let panels = vec![
        Chart {
            title: "Station keeping (Figure 6): reward g per step (Eq. 5)".into(),
            x_label: time.clone(),
            y_label: "g".into(),
            lines: series(|t| &t.g),
            ..Default::default()
        },
        Chart {
            title: "Distance to the leader".into(),
            x_label: time.clone(),
            y_label: "rho (m)".into(),
            lines: series(|t| &t.rho),
            bands: vec![Band { label: format!("{:.0}-{:.0} m band", cfg.d1_m, cfg.d2_m), lo: cfg.d1_m, hi: cfg.d2_m }],
            ..Default::default()
        },
        Chart {
            title: "Heading difference to the leader".into(),
            x_label: time,
            y_label: "z3 = psi_f - psi_l (deg)".into(),
            lines: series(|t| &t.z3),
            ..Default::default()
        },
    ];
    Ok((Figure::new(vec![trajectories]).with_height(800), Figure::new(panels).with_height(330)))
}
