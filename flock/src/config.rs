//! Configuration loading: `--config FILE` over the defaults. Every command reads its
//! parameters through here (and imports no command).

use anyhow::Result;
use learner::RunConfig;
use std::path::PathBuf;

/// Loads `--config FILE` over the defaults, or the defaults alone.
pub fn load_config(path: Option<&PathBuf>) -> Result<RunConfig> {
    Ok(RunConfig::load(path.map(PathBuf::as_path))?)
}
