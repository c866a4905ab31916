//! `follower`: the process as its own binary; the same as `flock follower` (see `follower::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    follower::cli::main(follower::cli::Args::parse())
}
