//! `gateway`: the process as its own binary; the same as `flock gateway` (see `gateway::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    gateway::cli::dispatch(gateway::cli::Gateway::parse())
}
