//! `simulator`: the process as its own binary; the same as `flock simulator` (see `simulator::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    simulator::cli::main(simulator::cli::Args::parse())
}
