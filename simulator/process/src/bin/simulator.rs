//! `simulator`: the process as its own binary; the same as `flock simulator` (see `simulator_process::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    simulator_process::cli::main(simulator_process::cli::Args::parse())
}
