//! `flock`: the one command for everything a user does. A thin shell over the library.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = flock::cli::Cli::parse();
    match flock::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flock: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
