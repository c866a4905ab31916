//! Every run writes one folder, named so that runs never overwrite each other.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// UTC date and time as `YYYYMMDD-HHMMSS` (civil-from-days, proleptic Gregorian).
fn utc_stamp() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Creates `explicit` if given (it must not hold a previous run), or a fresh
/// `runs/<name>-<UTC stamp>[-k]` folder.
pub fn create(explicit: Option<&Path>, name: &str) -> Result<PathBuf> {
    if let Some(dir) = explicit {
        if dir.join("summary.json").exists() {
            anyhow::bail!("{} already holds a finished run; choose another --out", dir.display());
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        return Ok(dir.to_path_buf());
    }
    let base = PathBuf::from("runs").join(format!("{name}-{}", utc_stamp()));
    for k in 0.. {
        let dir = if k == 0 { base.clone() } else { PathBuf::from(format!("{}-{k}", base.display())) };
        std::fs::create_dir_all(dir.parent().unwrap()).with_context(|| "cannot create runs/".to_string())?;
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("cannot create {}", dir.display())),
        }
    }
    unreachable!()
}

/// Writes the experiment's configuration into `dir/config.toml`, or, if the folder holds
/// one already (an interrupted experiment), checks that it is the same configuration and
/// says so. The files are compared as configurations, not as text, so that a folder written
/// before a key was added (with that key at its default) still resumes. Returns true when
/// resuming.
pub fn claim_config(dir: &Path, cfg: &learner::RunConfig) -> Result<bool> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("config.toml");
    let Ok(old) = std::fs::read_to_string(&path) else {
        std::fs::write(&path, cfg.to_toml()).with_context(|| format!("cannot write {}", path.display()))?;
        return Ok(false);
    };
    let same = learner::RunConfig::from_toml_str(&old, &path.display().to_string()).is_ok_and(|o| o == *cfg);
    anyhow::ensure!(
        same,
        "{} holds an experiment with another configuration ({}): choose another --out",
        dir.display(),
        path.display()
    );
    std::fs::write(&path, cfg.to_toml()).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("resuming the experiment in {}", dir.display());
    Ok(true)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_folder_resumes_only_its_own_configuration() {
        let dir = std::env::temp_dir().join(format!("flock-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = learner::RunConfig::default();
        assert!(!super::claim_config(&dir, &cfg).unwrap());
        assert!(super::claim_config(&dir, &cfg).unwrap());
        // A file without a key (an older version's) is the same configuration.
        let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        let shorter: String = text.lines().filter(|l| !l.starts_with("zeta_std")).map(|l| format!("{l}\n")).collect();
        std::fs::write(dir.join("config.toml"), shorter).unwrap();
        assert!(super::claim_config(&dir, &cfg).unwrap());
        let mut other = cfg.clone();
        other.learner.batch = 64;
        let e = super::claim_config(&dir, &other).unwrap_err().to_string();
        assert!(e.contains("another configuration"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn stamp_has_the_documented_shape() {
        let s = super::utc_stamp();
        assert_eq!(s.len(), 15);
        assert!(s.starts_with("20") && s.as_bytes()[8] == b'-', "{s}");
    }
}
