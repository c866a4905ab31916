//! `flock train`: over processes (`processes`), or with `--in-process` in this one process
//! (`in_process`); both end in `summary` (the evaluation and summary.json).

pub mod args;
pub mod in_process;
pub mod processes;
pub mod summary;

use anyhow::Result;

/// Trains as the flags say (over processes unless `--in-process`), evaluates the policy,
/// and leaves everything in the run folder.
pub fn run(a: args::TrainArgs) -> Result<()> {
    crate::live::check_live_addr(a.live.addr)?;
    if a.in_process { in_process::run(&a) } else { processes::run(a) }
}
