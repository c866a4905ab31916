//! `learner`: the process as its own binary; the same as `flock learner` (see `learner_process::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    learner_process::cli::main(learner_process::cli::Args::parse())
}
