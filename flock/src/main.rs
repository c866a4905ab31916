//! `flock`: the one command for everything a user does. A thin shell over the library.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = flock::cli::Cli::parse();
    // `flock simulator|leader|follower|learner|gateway ...`: the launchers start their
    // processes as this same binary, so building `flock` builds everything it starts.
    let command = match cli.command.run_as_process() {
        Ok(code) => return code,
        Err(command) => command,
    };
    match flock::cli::run(flock::cli::Cli { command }) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flock: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
