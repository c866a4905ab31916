//! `flock`: the one command for everything a user does. A thin shell over the library.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    match flock::cli::run(flock::cli::Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("flock: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
