//! Calibrating the environment on the rows of Table 2 that learn nothing.
//!
//! Imitation (copy the leader's setpoint) and a zero-roll follower (wings level) have no
//! learned part, so their scores measure the environment alone: the disturbances, the
//! start, the leader. Each reading of a point the paper leaves open is one configuration
//! file (`configs/readings/*.toml`); this module scores both learning-free followers under
//! each with the Table 2 protocol and says how far each reading's Imitation row is from the
//! paper's (-65.61, Var 2892.08).

use super::experiment::PAPER_TABLE2;
use crate::eval::{EvalResult, TEST_EPISODES, evaluate};
use crate::method::MethodKind;
use crate::run_config::{RunConfig, RunConfigError};
use follower::PolicyKind;
use simulator::{SimConfig, Start};
use std::path::{Path, PathBuf};

/// One reading scored.
#[derive(Debug, Clone)]
pub struct ReadingRow {
    /// The file's stem (`eta-psi-0.1-rad-s`).
    pub name: String,
    /// The file's opening comment, first sentence: what it reads.
    pub summary: String,
    /// Imitation, started as the reading says (`episode.imitation_start`).
    pub imitation: EvalResult,
    /// Wings level from the random start (`hold:0`).
    pub zero_roll: EvalResult,
}

impl ReadingRow {
    /// How far the Imitation row is from the paper's: the sum of the relative errors of
    /// G_Ave and of Var. 0 is the paper's row exactly.
    pub fn distance_to_paper(&self) -> f64 {
        let (g, v) = paper_imitation();
        ((self.imitation.g_ave - g) / g).abs() + ((self.imitation.var - v) / v).abs()
    }
}

/// The paper's Imitation row of Table 2 (G_Ave, Var).
pub fn paper_imitation() -> (f64, f64) {
    PAPER_TABLE2
        .iter()
        .find(|(m, _, _)| *m == MethodKind::Imitation)
        .map(|(_, g, v)| (*g, *v))
        .expect("Table 2 has an Imitation row")
}

/// Why the readings could not be scored.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The readings directory cannot be read.
    #[error("cannot list the readings in {path}")]
    List {
        /// The directory.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The directory holds no `*.toml` file (the directory).
    #[error("no reading (*.toml) in {0}")]
    Empty(String),
    /// A reading that does not load as a run configuration.
    #[error("reading {path}")]
    Config {
        /// The file.
        path: String,
        /// What is wrong with it (unreadable, not TOML, an invalid value).
        source: RunConfigError,
    },
}

/// The `*.toml` files of `dir`, sorted by name.
pub fn reading_files(dir: &Path) -> Result<Vec<PathBuf>, CalibrationError> {
    let list = |source| CalibrationError::List { path: dir.display().to_string(), source };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(list)? {
        let p = entry.map_err(list)?.path();
        if p.extension().is_some_and(|e| e == "toml") {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(CalibrationError::Empty(dir.display().to_string()));
    }
    Ok(files)
}

/// The first sentence of a file's opening `#` comment (without "Reading: ").
pub fn opening_comment(text: &str) -> String {
    let comment: Vec<&str> = text
        .lines()
        .take_while(|l| l.trim_start().starts_with('#'))
        .map(|l| l.trim_start().trim_start_matches('#').trim())
        .collect();
    let joined = comment.join(" ");
    let joined =
        ["Reading:", "Ablation:"].iter().fold(joined.as_str(), |t, label| t.strip_prefix(label).unwrap_or(t)).trim();
    // A sentence ends at ". " before a capital letter ("Eq. 1" does not end one).
    let b = joined.as_bytes();
    let end =
        (0..b.len().saturating_sub(2)).find(|&i| b[i] == b'.' && b[i + 1] == b' ' && b[i + 2].is_ascii_uppercase());
    match end {
        Some(i) => joined[..=i].to_string(),
        None => joined.to_string(),
    }
}

/// Scores Imitation and the zero-roll follower under one environment.
pub fn score(sim: &SimConfig) -> (EvalResult, EvalResult) {
    let imitation = PolicyKind::Imitation;
    let mut make = |ep| imitation.build(sim, ep, 1);
    let im = evaluate(sim, TEST_EPISODES, 0, imitation.start(sim), &mut make);
    let zero = PolicyKind::Hold { roll_deg: 0.0 };
    let mut make = |ep| zero.build(sim, ep, 1);
    let zr = evaluate(sim, TEST_EPISODES, 0, Start::Random, &mut make);
    (im, zr)
}

/// One configuration file of a reading or a variant: its name (the file's stem), what it
/// reads (its opening comment's first sentence) and the configuration it resolves to.
pub struct Variant {
    /// The file's stem (`eta-psi-0.1-rad-s`).
    pub name: String,
    /// The file's opening comment, first sentence: what it reads.
    pub summary: String,
    /// The run configuration it resolves to (with the files it `extends` laid under it).
    pub config: RunConfig,
}

impl Variant {
    /// Reads and resolves one file; an unreadable one is a [`CalibrationError::Config`] too.
    pub fn read(path: &Path) -> Result<Variant, CalibrationError> {
        let config = |source| CalibrationError::Config { path: path.display().to_string(), source };
        let text = std::fs::read_to_string(path)
            .map_err(|e| config(RunConfigError::Parse { path: path.display().to_string(), message: e.to_string() }))?;
        Ok(Variant {
            name: path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
            summary: opening_comment(&text),
            config: RunConfig::from_toml_file(path).map_err(config)?,
        })
    }
}

/// Scores every reading file of `dir` (see the module's comment).
pub fn calibrate(dir: &Path) -> Result<Vec<ReadingRow>, CalibrationError> {
    let mut rows = Vec::new();
    for path in reading_files(dir)? {
        let Variant { name, summary, config } = Variant::read(&path)?;
        let (imitation, zero_roll) = score(&config.sim());
        rows.push(ReadingRow { name, summary, imitation, zero_roll });
    }
    Ok(rows)
}

/// The rows as a Markdown table, the paper's row first, closest reading marked.
pub fn format_table(rows: &[ReadingRow]) -> String {
    let (pg, pv) = paper_imitation();
    let best =
        rows.iter().min_by(|a, b| a.distance_to_paper().total_cmp(&b.distance_to_paper())).map(|r| r.name.clone());
    let mut s = String::from(
        "Table 2 protocol (100 test episodes x 120 steps, test seeds 0-99) for the two followers that learn nothing.\n\
         distance = |dG/G| + |dVar/Var| of the Imitation row against the paper's.\n\n\
         | reading | Imitation G_Ave | Imitation Var | Imitation in band | zero-roll G_Ave | zero-roll Var | zero-roll in band | distance |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    s.push_str(&format!("| **paper, Table 2** | **{pg:.2}** | **{pv:.2}** | | | | | 0 |\n"));
    for r in rows {
        let mark = if Some(&r.name) == best.as_ref() { " (closest)" } else { "" };
        s.push_str(&format!(
            "| `{}`{mark} | {:.2} | {:.2} | {:.1} % | {:.2} | {:.2} | {:.1} % | {:.3} |\n",
            r.name,
            r.imitation.g_ave,
            r.imitation.var,
            100.0 * r.imitation.in_band,
            r.zero_roll.g_ave,
            r.zero_roll.var,
            100.0 * r.zero_roll.in_band,
            r.distance_to_paper()
        ));
    }
    s.push_str("\nWhat each reading reads:\n\n");
    for r in rows {
        s.push_str(&format!("- `{}`: {}\n", r.name, r.summary));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_comment_is_the_first_sentence() {
        let t = "# Reading: the heading noise of Eq. 1 in rad/s. More words\n# here.\n[disturbance]\n# not this\n";
        assert_eq!(opening_comment(t), "the heading noise of Eq. 1 in rad/s.");
        assert_eq!(opening_comment("[a]\n"), "");
    }

    #[test]
    fn every_shipped_reading_and_ablation_loads_and_says_what_it_reads() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for sub in ["readings", "ablations"] {
            let files = reading_files(&root.join(sub)).unwrap();
            assert!(files.len() >= 5, "{sub}: {files:?}");
            for f in files {
                let cfg = RunConfig::from_toml_file(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                let text = std::fs::read_to_string(&f).unwrap();
                assert!(opening_comment(&text).len() > 20, "{} opens without a comment", f.display());
                if sub == "ablations" {
                    // Every ablation runs on the calibrated environment and changes the learner.
                    assert!((cfg.disturbance.eta_psi_std_deg_s - 0.1f64.to_degrees()).abs() < 1e-12, "{}", f.display());
                    assert_ne!(cfg.learner, crate::LearnerConfig::default(), "{}", f.display());
                }
            }
        }
    }

    #[test]
    fn more_heading_noise_costs_the_imitation_follower_more() {
        // SPEC.md's reading until 2026-12-22 (1 deg/s) against the default (0.1 rad/s).
        let mut calm = SimConfig::default();
        calm.disturbance.eta_psi_std_deg_s = 1.0;
        let windy = SimConfig::default();
        let (a, _) = score(&calm);
        let (b, _) = score(&windy);
        assert!(b.g_ave < a.g_ave - 10.0, "calm {} windy {}", a.g_ave, b.g_ave);
        assert!(b.var > 3.0 * a.var, "calm {} windy {}", a.var, b.var);
    }
}
