//! `learner`: the process as its own binary; the same as `flock learner` (see `learner::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    learner::cli::main(learner::cli::Args::parse())
}
