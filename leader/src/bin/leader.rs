//! `leader`: the process as its own binary; the same as `flock leader` (see `leader::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    leader::cli::main(leader::cli::Args::parse())
}
