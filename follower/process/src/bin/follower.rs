//! `follower`: the process as its own binary; the same as `flock follower` (see `follower_process::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    follower_process::cli::main(follower_process::cli::Args::parse())
}
